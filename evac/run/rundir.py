"""The run directory (docs/architecture.md "Run directory"): its files, its statuses, how
to tell a finished run, read it, and the lock on a folder of runs.

Every module that reads or writes run directories goes through this one.
"""
from __future__ import annotations

import contextlib
import fcntl
import json
import os

from .. import columns as C

# A finished run: run.json present with one of these statuses (a run that hit its time
# limit is finished too, with the evacuees still inside listed).
OK_STATUSES = ("completed", "timeout")
STATUSES = OK_STATUSES + ("failed", "interrupted")
LOCK_FILE = ".lock"


def read_run_json(run_dir: str) -> dict | None:
    """run.json of a run directory, or None where there is none (or it is unreadable)."""
    try:
        with open(os.path.join(run_dir, C.RUN_JSON)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def is_ok(meta: dict | None) -> bool:
    """True for the run.json of a finished run (status completed or timeout)."""
    return bool(meta) and meta.get("status") in OK_STATUSES


def is_complete(run_dir: str) -> bool:
    """True when run_dir holds a finished run (run.json present, status completed/timeout)."""
    return is_ok(read_run_json(run_dir))


class FolderBusy(RuntimeError):
    """Another command holds the lock on this folder of runs."""


def try_lock(folder: str) -> int | None:
    """An exclusive flock on <folder>/.lock (the folder is made if missing): its file
    descriptor, or None when another process holds it. Child processes that inherit the
    descriptor keep the lock while they run, even if this process is killed."""
    os.makedirs(folder, exist_ok=True)
    fd = os.open(os.path.join(folder, LOCK_FILE), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


@contextlib.contextmanager
def locked(folder: str, command: str = "this command"):
    """Hold the folder's lock for the block; refuse at once (FolderBusy, with the fix)
    when another command writes runs into the same folder."""
    fd = try_lock(folder)
    if fd is None:
        raise FolderBusy(f"{folder} is in use by another command writing runs into it "
                         f"(lock {os.path.join(folder, LOCK_FILE)}); wait for it to finish, "
                         f"or give {command} another output folder")
    try:
        yield fd
    finally:
        os.close(fd)


class Interrupted(KeyboardInterrupt):
    """Ctrl-C, with the one line to show the user: what finished and how to resume."""
