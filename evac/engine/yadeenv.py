"""Find YADE's Python module folder at run time (Debian 12 and 13, any architecture).

Nothing here imports YADE; ``evac.engine.yade_bridge`` calls :func:`prepare` before it does.
Debian installs one folder per floating-point build, e.g.
``/usr/lib/x86_64-linux-gnu/yade-double/py`` (also ``-longdouble``, ``-float128``,
``-mpfr150``); the ``dist-packages/yade`` link is dangling (docs/yade_notes.md).
"""
from __future__ import annotations

import glob
import os
import sys
import sysconfig

PRECISIONS = ("double", "longdouble", "float128", "mpfr150")


class YadeNotFound(RuntimeError):
    """YADE (or the requested precision build) is not installed."""


def _multiarch_dirs() -> list[str]:
    dirs = []
    ma = sysconfig.get_config_var("MULTIARCH")
    if ma:
        dirs.append(os.path.join("/usr/lib", ma))
    dirs += sorted(d for d in glob.glob("/usr/lib/*-linux-gnu*") if os.path.isdir(d))
    return list(dict.fromkeys(dirs))  # without repeats, in order


def available_precisions() -> list[str]:
    """Precision builds of YADE found on this machine, in PRECISIONS order."""
    found = []
    for p in PRECISIONS:
        try:
            module_dir(p)
            found.append(p)
        except YadeNotFound:
            pass
    return found


def module_dir(precision: str = "double") -> str:
    """Folder to put on sys.path so that ``import yade`` loads the ``precision`` build."""
    if precision not in PRECISIONS:
        raise YadeNotFound(f"unknown precision {precision!r}; choose one of {', '.join(PRECISIONS)}")
    env = os.environ.get("EVAC_YADE_PY")
    if env and precision == "double":
        if os.path.isfile(os.path.join(env, "yade", "__init__.py")):
            return env
        raise YadeNotFound(f"EVAC_YADE_PY={env} holds no yade/__init__.py")
    names = [f"yade-{precision}"] + (["yade"] if precision == "double" else [])
    for base in _multiarch_dirs():
        for name in names:
            d = os.path.join(base, name, "py")
            if os.path.isfile(os.path.join(d, "yade", "__init__.py")):
                return d
    raise YadeNotFound(
        f"YADE's {precision} build is not installed (looked for /usr/lib/<multiarch>/yade-{precision}/py). "
        "Install it with: sudo apt-get install yade  (or run ./run.sh, which installs it)")


def prepare(precision: str = "double", threads: int = 1) -> str:
    """Set OMP_NUM_THREADS and sys.path before the first ``import yade``; return the folder."""
    if "yade" in sys.modules:
        return os.path.dirname(os.path.dirname(sys.modules["yade"].__file__))
    os.environ["OMP_NUM_THREADS"] = str(int(threads))
    d = module_dir(precision)
    if d not in sys.path:
        sys.path.insert(0, d)
    return d
