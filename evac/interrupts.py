"""Ctrl-C while Python imports modules (docs/architecture.md "Contracts": one line and exit 130
at any moment). A SIGINT inside importlib's machinery can print a stray traceback, and inside a
C extension's import (numpy's) it comes out as an ImportError; held (blocked) while the modules
load, it arrives as KeyboardInterrupt once they have, where the command line answers it."""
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
