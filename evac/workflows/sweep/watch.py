"""What both runners of a sweep (yade-batch: :mod:`.yade_batch`; Dask:
:mod:`evac.workflows.cluster`) share while jobs run: a job log's exit status and its end
for a failure report, the progress line's time format, and SIGTERM as an exception, so
that a stopped sweep cleans up as after Ctrl-C.

A job's log (``logs/<line>.log``) ends with a JOB SUMMARY block once the job is over:
yade-batch writes it; a line of a chunk (:mod:`.chunks`) and a Dask task
(:mod:`evac.workflows.cluster`) write one of the same form.
"""
from __future__ import annotations

import contextlib
import math
import os
import re
import signal
import threading

JOB_SUMMARY = "=================== JOB SUMMARY"


def log_ended(path: str) -> int | None:
    """Exit status written in a job log's JOB SUMMARY block, None while the job runs
    (-1 for a block without a status)."""
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            tail = f.read().decode(errors="replace")
    except OSError:
        return None
    if JOB_SUMMARY not in tail:
        return None
    m = re.search(r"^status\s*:\s*(-?\d+)", tail.split(JOB_SUMMARY, 1)[1], re.M)
    return int(m.group(1)) if m else -1


def tail(path: str, n: int = 12, stop_at: str | None = JOB_SUMMARY) -> list[str]:
    """The last ``n`` non-blank lines of a log before ``stop_at`` ([] if unreadable)."""
    try:
        with open(path, errors="replace") as f:
            lines = f.read().splitlines()
    except OSError:
        return []
    if stop_at:
        for k, line in enumerate(lines):
            if line.startswith(stop_at):
                lines = lines[:k]
                break
    lines = [line for line in lines if line.strip()]
    return lines[-n:]


def hms(s: float) -> str:
    """Seconds as m:ss, or h:mm:ss from an hour on ('?' when not finite)."""
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


class Stop(Exception):
    """SIGTERM arrived (:func:`sigterm_raises_stop`): stop as after Ctrl-C."""


def in_main_thread() -> bool:
    """True in the main thread (the only one that may set signal handlers)."""
    return threading.current_thread() is threading.main_thread()


def _raise_stop(signum, frame):
    raise Stop()


@contextlib.contextmanager
def sigterm_raises_stop():
    """Within the block SIGTERM raises :class:`Stop` (in the main thread; elsewhere
    nothing changes); the previous handler comes back after it."""
    old = signal.signal(signal.SIGTERM, _raise_stop) if in_main_thread() else None
    try:
        yield
    finally:
        if old is not None:
            signal.signal(signal.SIGTERM, old)
