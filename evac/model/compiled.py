"""Support for the behaviour layer's compiled kernels (docs/model.md §14, run option
``kernel``): numba from Debian's ``python3-numba``, compiled on first use and cached on disk
(``$NUMBA_CACHE_DIR``, else ``~/.cache/evac/numba``), so that a run or a sweep's chunk
compiles once and a second process loads the machine code.

Kernel modules do ``from .compiled import njit`` and are imported only when a run asks for
``kernel = "compiled"``; the numpy implementation stays the reference. A kernel module
registers a warm-up with :func:`warmup` (a function calling its kernels on tiny inputs), and
:func:`compile_all` runs them all before the first timed step and returns the seconds spent.

A fast first run (docs/model.md §14 "Compilation"): :func:`ready` tells whether this
process or an earlier one compiled the kernels of these sources (a stamp in the cache,
keyed on numba's and Python's versions and each kernel module's path and modification
time, as numba keys its cache). When not, ``simulate`` runs that run with the numpy
reference (bit-identical) and starts ``python3 -m evac.model.compiled`` detached, which
compiles them for the next runs. One compiler at a time per cache: :func:`compile_all`
holds an exclusive lock on ``<cache>/compile.lock`` (a second waits, then loads).
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import importlib
import os
import sys
import time

from ..interrupts import hold_sigint_while_compiling

__all__ = ["KernelUnavailable", "cache_dir", "njit", "warmup", "compile_all", "version", "ready",
           "COLD_ENV"]

# What a run with kernel = "compiled" does when the kernels are not compiled yet: "background"
# (the default: this run numpy, compile detached for the next ones) or "compile" (compile
# now, before the first step, as a sweep's chunk does)
COLD_ENV = "EVAC_COLD_KERNELS"
LOCK = "compile.lock"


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
    hold_sigint_while_compiling()   # Ctrl-C during a compile: answered once it is done
    return numba


def version() -> str:
    """numba's version string (run.json and the stamp's key), read from its installed
    distribution without importing it (numba.__version__; importing numba costs ~0.5 s, which
    a first run on the numpy reference does not need); KernelUnavailable without numba."""
    from importlib import metadata
    try:
        return metadata.version("numba")
    except metadata.PackageNotFoundError:
        _numba()   # raises KernelUnavailable (or numba is importable without its metadata)
        return sys.modules["numba"].__version__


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


_DONE = False   # compile_all finished in this process (or in the parent it was forked from)


def _stamp() -> str:
    """The stamp file of these kernel sources in the cache (module docstring)."""
    here = os.path.dirname(os.path.abspath(__file__))
    key = [sys.version, version()]
    for name in ("compiled",) + MODULES:
        path = os.path.join(here, f"{name}.py")
        st = os.stat(path)
        key.append(f"{path}:{st.st_mtime_ns}:{st.st_size}")
    digest = hashlib.sha256("\n".join(key).encode()).hexdigest()[:20]
    return os.path.join(cache_dir(), f"evac_kernels_{digest}.ready")


def ready() -> bool:
    """Whether the kernels are compiled: in this process, or in the disk cache (the stamp
    of an earlier :func:`compile_all` on these sources)."""
    return _DONE or os.path.exists(_stamp())


@contextlib.contextmanager
def _lock(block: bool = True):
    """The cache's compile lock (exclusive flock); yields False when ``block`` is False and
    another process holds it."""
    os.makedirs(cache_dir(), exist_ok=True)
    fd = os.open(os.path.join(cache_dir(), LOCK), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if block else fcntl.LOCK_NB))
        except OSError:
            yield False
            return
        yield True
    finally:
        os.close(fd)


def compile_all() -> float:
    """Import the kernel modules (:data:`MODULES`) and run every registered warm-up
    (compiling, or loading from the disk cache), holding the cache's compile lock, and
    leave the stamp (:func:`ready`); seconds. A second call in the same process (or in a
    child forked after the first) finds everything compiled."""
    global _DONE
    t0 = time.perf_counter()
    if _DONE:
        return time.perf_counter() - t0
    with _lock():
        for name in MODULES:
            importlib.import_module(f"{__package__}.{name}")
        for fn in list(_WARMUPS):
            fn()
        stamp = _stamp()
        if not os.path.exists(stamp):
            with open(stamp + f".tmp{os.getpid()}", "w") as f:
                f.write(f"compiled by process {os.getpid()} in {time.perf_counter() - t0:.1f} s\n")
            os.replace(stamp + f".tmp{os.getpid()}", stamp)
    _DONE = True
    return time.perf_counter() - t0


def compile_in_background(after_pid: int | None = None) -> bool:
    """Start ``python3 -m evac.model.compiled`` detached (its own session, niced, output in
    ``<cache>/compile.log``) unless another process compiles already; True if started.
    ``after_pid``: the compiler takes the lock at once but compiles only once that process
    has ended (at most AFTER_WAIT_S later), so that a first run has the machine to itself."""
    import subprocess
    with _lock(block=False) as free:
        if not free:
            return False
    os.makedirs(cache_dir(), exist_ok=True)
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))   # evac's parent
    env = {**os.environ, "NUMBA_CACHE_DIR": cache_dir(),
           "PYTHONPATH": os.pathsep.join([root] + [p for p in [os.environ.get("PYTHONPATH")] if p])}
    argv = [sys.executable, "-s", "-m", "evac.model.compiled"] + ([str(after_pid)] if after_pid else [])
    with open(os.path.join(cache_dir(), "compile.log"), "ab") as log:
        subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=log, stderr=log, start_new_session=True, env=env)
    return True


# How long the background compiler waits for the run that started it (compile_in_background)
AFTER_WAIT_S = 60.0


def _wait_for(pid: int, limit_s: float = AFTER_WAIT_S) -> float:
    """Until process ``pid`` has ended, or ``limit_s`` seconds; returns the seconds waited."""
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < limit_s:
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            break
        except PermissionError:   # pragma: no cover - another user's process of that number
            break
        time.sleep(0.1)
    return time.perf_counter() - t0


def _main(argv: list[str]) -> int:
    """``python3 -m evac.model.compiled [PID]``: compile the kernels into the cache, unless
    another process does (then nothing) or they are there; with PID, once that process has
    ended (compile_in_background)."""
    with contextlib.suppress(OSError):
        os.nice(10)
    with _lock(block=False) as free:
        if not free:
            return 0
        if argv:
            waited = _wait_for(int(argv[0]))
            print(f"waited {waited:.1f} s for the run of process {argv[0]} ({time.strftime('%Y-%m-%d %H:%M:%S')})",
                  flush=True)
    if not ready():
        print(f"compiled the kernels in {compile_all():.1f} s ({time.strftime('%Y-%m-%d %H:%M:%S')})", flush=True)
    return 0


if __name__ == "__main__":   # the kernel modules register with evac.model.compiled, not __main__
    from evac.model import compiled as _compiled
    sys.exit(_compiled._main(sys.argv[1:]))
