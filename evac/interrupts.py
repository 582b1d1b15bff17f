"""Ctrl-C while Python imports modules or numba compiles a kernel (docs/architecture.md
"Contracts": one line and exit 130 at any moment). A SIGINT inside importlib's machinery can
print a stray traceback, inside a C extension's import (numpy's) it comes out as an
ImportError, and inside llvmlite's callbacks numba ignores it and fails with a RuntimeError;
held (blocked) meanwhile, it arrives as KeyboardInterrupt once they are done, where the command
line answers it."""
from __future__ import annotations

import contextlib
import signal
import threading


@contextlib.contextmanager
def sigint_held():
    """SIGINT blocked in this thread for the block (a signal that comes stays pending and is
    delivered when the block ends); nothing outside the main thread. Start no subprocess in
    the block: it would inherit the mask."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


_compiling: dict = {"depth": 0, "handler": None, "pending": []}


def hold_sigint_while_compiling() -> None:
    """Ctrl-C while numba compiles (its "numba:compile" events, nested: from the outermost start
    to its end), in the main thread: noted by a stand-in Python handler, and the real one run
    once the compile is done (a blocked signal would not do: a thread that does not block it,
    such as YADE's, lets Python run the handler inside the compile). Once per process."""
    from numba.core import event

    if getattr(hold_sigint_while_compiling, "done", False):
        return

    class _Held(event.Listener):
        def on_start(self, ev):
            if threading.current_thread() is not threading.main_thread():
                return
            if _compiling["depth"] == 0:
                h = signal.getsignal(signal.SIGINT)
                _compiling["handler"] = h if callable(h) else None
                if callable(h):
                    signal.signal(signal.SIGINT, lambda signum, frame: _compiling["pending"].append(signum))
            _compiling["depth"] += 1

        def on_end(self, ev):
            if threading.current_thread() is not threading.main_thread() or _compiling["depth"] == 0:
                return
            _compiling["depth"] -= 1
            h = _compiling["handler"]
            if _compiling["depth"] == 0 and h is not None:
                signal.signal(signal.SIGINT, h)
                if _compiling["pending"]:
                    _compiling["pending"].clear()
                    h(signal.SIGINT, None)          # KeyboardInterrupt here, after the compile

    event.register("numba:compile", _Held())
    hold_sigint_while_compiling.done = True
