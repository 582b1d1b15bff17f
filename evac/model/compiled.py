"""Support for the behaviour layer's compiled kernels (docs/model.md §14, run option
``kernel``): numba from Debian's ``python3-numba``, compiled on first use and cached on disk
(``$NUMBA_CACHE_DIR``, else ``~/.cache/evac/numba``), so that a run or a sweep's chunk
compiles once and a second process loads the machine code.

Kernel modules do ``from .compiled import njit`` and are imported only when a run asks for
``kernel = "compiled"``; the numpy implementation stays the reference. A kernel module
registers a warm-up with :func:`warmup` (a function calling its kernels on tiny inputs), and
:func:`compile_all` runs them all before the first timed step and returns the seconds spent.
"""
from __future__ import annotations

import importlib
import os
import time

__all__ = ["KernelUnavailable", "cache_dir", "njit", "warmup", "compile_all", "version"]


class KernelUnavailable(ImportError):
    """kernel = "compiled" was asked for but numba cannot be imported."""


def cache_dir() -> str:
    """Where numba keeps compiled kernels: $NUMBA_CACHE_DIR if set, else ~/.cache/evac/numba.
    Not under $EVAC_CACHE_DIR (the navigation fields'), so that runs with a private
    navigation cache (tests, the bench's cases) share one compiled copy; numba keys it on
    each kernel module's path and modification time."""
    return os.environ.get("NUMBA_CACHE_DIR") or os.path.join(os.path.expanduser("~"), ".cache", "evac", "numba")


def _numba():
    os.environ.setdefault("NUMBA_CACHE_DIR", cache_dir())   # read by numba at import time
    try:
        import numba
    except ImportError as exc:   # pragma: no cover - run.sh installs python3-numba
        raise KernelUnavailable(
            "run option 'kernel' = \"compiled\" needs numba (Debian's python3-numba): ./run.sh "
            "installs it, or run with --set kernel=numpy (the numpy reference)") from exc
    return numba


def version() -> str:
    """numba's version string (run.json)."""
    return _numba().__version__


def njit(fn=None, **kw):
    """numba.njit with the project's options: cached on disk, no fastmath (the same
    floating-point operations in the same order as the numpy reference)."""
    opts = dict(cache=True, nogil=True, fastmath=False, error_model="numpy")
    opts.update(kw)
    jit = _numba().njit(**opts)
    return jit if fn is None else jit(fn)


_WARMUPS: list = []

# the kernel modules of evac.model: compile_all imports them (registering their warm-ups),
# so that a process that has built no run yet (a sweep's chunk before it forks its lines)
# compiles every kernel
MODULES = ("kernels_forces", "kernels_step")


def warmup(fn):
    """Register ``fn`` (no arguments) that calls a module's kernels once on tiny inputs."""
    _WARMUPS.append(fn)
    return fn


def compile_all() -> float:
    """Import the kernel modules (:data:`MODULES`) and run every registered warm-up
    (compiling, or loading from the disk cache); seconds. A second call in the same
    process (or in a child forked after the first) finds everything compiled."""
    t0 = time.perf_counter()
    for name in MODULES:
        importlib.import_module(f"{__package__}.{name}")
    for fn in list(_WARMUPS):
        fn()
    return time.perf_counter() - t0
