"""The run directory (docs/architecture.md "Run directory"): its files, its statuses, how
to tell a finished run, find and read runs, the scene a run used, and the lock on a
folder of runs.

Every module that reads or writes run directories goes through this one (file names
from evac.columns, re-exported here).
"""
from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import re
from functools import cached_property
from pathlib import Path

from .. import columns as C
from ..paths import REPO

# ------------------------------------------------------------------ files
RUN_JSON = C.RUN_JSON                  # metadata and status, written last
AGENTS_CSV = C.AGENTS_CSV              # one row per evacuee
EXITS_CSV = C.EXITS_CSV                # one row per exit
SIGNS_CSV = C.SIGNS_CSV                # one row per display change (scenes with signs)
TRAJECTORIES_CSV = C.TRAJECTORIES_CSV  # sampled positions (--trajectories S)
TRAJECTORIES_TXT = "trajectories.txt"  # the same samples in PedPy's text format (--trajectories S)
GEOMETRY_WKT = "geometry.wkt"          # the walkable area (with holes) as WKT (--trajectories S)
CONTACTS_CSV = C.CONTACTS_CSV          # sampled contact forces per evacuee (--forces S)
CROWD_FIELDS_CSV = "crowd_fields.csv"          # ./run.sh crowd (and simulate --forces): each field's maximum per cell
CROWD_WORST_CELL_CSV = "crowd_worst_cell.csv"  # the time series of each field's worst cell
CROWD_FIELDS_PNG = "crowd_fields.png"          # heat maps of the maxima over the floor plan
CROWD_WORST_CELL_PNG = "crowd_worst_cell.png"  # the worst cells' time series
EVENTS_CSV = C.EVENTS_CSV              # exits closed / opened (scenes with events, docs/model.md §12)
STUDY_JSON = "study.json"              # ./run.sh study: CPU time and guard summary of the run
ERROR_TXT = "error.txt"                # traceback of a run that raised (evac.workflows.trials)
LOCK_FILE = ".lock"                    # in a folder of runs: the lock of the command writing it
ANIMATION_GIF = "animation.gif"        # ./run.sh animate RUN_DIR's default output
PEDPY_JSON = "pedpy.json"              # ./run.sh pedpy RUN_DIR's default output
# Every file a run (and the commands that add to its directory: crowd, study, trials) writes
# into a run directory: the files a new run into the same directory clears first
# (recorder.write_run), so that none of an earlier run's files stays beside the new run's.
RUN_FILES = (AGENTS_CSV, EXITS_CSV, SIGNS_CSV, TRAJECTORIES_CSV, TRAJECTORIES_TXT, GEOMETRY_WKT,
             CONTACTS_CSV, CROWD_FIELDS_CSV, CROWD_WORST_CELL_CSV, CROWD_FIELDS_PNG,
             CROWD_WORST_CELL_PNG, EVENTS_CSV, STUDY_JSON, ERROR_TXT, ANIMATION_GIF, PEDPY_JSON)
# run.json's "files": {name: {"bytes": size, "sha256": hex digest}} of every file the run
# wrote; readers check a file against it before reading (check_file).
FILES = "files"

# ------------------------------------------------------------------ statuses
COMPLETED = "completed"        # every evacuee out
TIMEOUT = "timeout"            # t_max reached with evacuees inside (listed in run.json)
FAILED = "failed"              # stopped by a guard or an error
INTERRUPTED = "interrupted"    # Ctrl-C
# A finished run: run.json present with one of these statuses (a run that hit its time
# limit is finished too, with the evacuees still inside listed).
OK_STATUSES = (COMPLETED, TIMEOUT)
STATUSES = OK_STATUSES + (FAILED, INTERRUPTED)

# CSV columns read as text ("" for an empty cell): exit and sign names are text even
# when they look like numbers ("1").
_TEXT = (C.EXIT, C.TARGET, C.SIGN, C.DISPLAY, C.EVENT)
# CSV columns read as numbers (NaN for an empty cell).
_NUMBERS = (C.T_EXIT, C.X_END, C.Y_END, C.COMPLETION_TIME, C.EVACUATED)


def read_json(run_dir, name: str) -> dict | None:
    """The JSON file ``name`` of a run directory (e.g. STUDY_JSON), or None where there
    is none (or it is unreadable)."""
    try:
        with open(os.path.join(run_dir, name)) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def read_run_json(run_dir) -> dict | None:
    """run.json of a run directory, or None where there is none (or it is unreadable)."""
    return read_json(run_dir, RUN_JSON)


def is_ok(meta: dict | None) -> bool:
    """True for the run.json of a finished run (status completed or timeout)."""
    return bool(meta) and meta.get("status") in OK_STATUSES


def is_complete(run_dir) -> bool:
    """True when run_dir holds a finished run (run.json present, status completed/timeout)."""
    return is_ok(read_run_json(run_dir))


def find_runs(root, need: tuple[str, ...] = ()) -> list[Path]:
    """Run directories (holding run.json, and every file named in ``need``) at or below
    ``root``, sorted; ``root`` itself when it is one. Any status: see :func:`is_ok`."""
    root = Path(root)

    def has(d: Path) -> bool:
        return all((d / f).is_file() for f in need)
    if (root / RUN_JSON).is_file():
        return [root] if has(root) else []
    return sorted(p.parent for p in root.rglob(RUN_JSON) if has(p.parent))


def read_table(run_dir, name: str, usecols=None):
    """One CSV of a run directory as a DataFrame (``name``: AGENTS_CSV, EXITS_CSV, ...):
    exit, target, sign and display as text ("" for empty), exit times, end positions,
    completion times and counts as numbers (NaN for empty). FileNotFoundError if absent."""
    path = Path(run_dir) / name
    if not path.is_file():
        raise FileNotFoundError(f"{run_dir}: no {name}")
    check_file(run_dir, name, read_run_json(run_dir))
    return _read_csv(path, usecols)


def _read_csv(path: Path, usecols=None):
    """The CSV at ``path`` read as :func:`read_table` describes."""
    import pandas as pd

    df = pd.read_csv(path, dtype={c: str for c in _TEXT}, usecols=usecols)
    for c in _TEXT:
        if c in df:
            df[c] = df[c].fillna("").astype(str).str.strip()
    for c in _NUMBERS:
        if c in df:
            df[c] = pd.to_numeric(df[c], errors="coerce")
    return df


# ------------------------------------------------------------------ whose files
class StaleFile(ValueError):
    """A file in a run directory that the run in its run.json did not write (an earlier
    run's, or changed since)."""


def tmp_name(path) -> str:
    """The temporary name a file is written under before it is moved to ``path``."""
    return f"{path}.tmp{os.getpid()}"


_TMP = re.compile(r"\.tmp\d+$")


def file_entry(path) -> dict:
    """run.json's record of one written file: its size and SHA-256."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return {"bytes": os.path.getsize(path), "sha256": h.hexdigest()}


def check_file(run_dir, name: str, meta: dict | None) -> None:
    """Refuse (StaleFile) a file ``name`` of ``run_dir`` that is not the one the run in
    run.json wrote: absent from run.json's "files", or of another size or hash. A run.json
    without "files" (written before they were recorded) is trusted."""
    files = (meta or {}).get(FILES)
    if not isinstance(files, dict):
        return
    rec = files.get(name)
    fix = ("re-run the simulate command into an empty --out folder (a re-run into the same "
           "folder replaces every file of the earlier run)")
    if not isinstance(rec, dict):
        raise StaleFile(f"{run_dir}: {name} was not written by the run in {RUN_JSON} (run.json "
                        f"lists {', '.join(sorted(files)) or 'no files'}): it is an earlier run's or "
                        f"put there by hand. Fix: {fix}, or remove {name}")
    got = file_entry(Path(run_dir) / name)
    if got != {k: rec.get(k) for k in got}:
        raise StaleFile(f"{run_dir}: {name} is not the file the run in {RUN_JSON} wrote ({got['bytes']} "
                        f"bytes now, {rec.get('bytes')} bytes and another SHA-256 recorded): it was "
                        f"changed or replaced since. Fix: {fix}")


def stale_files(run_dir) -> list[str]:
    """The files of ``run_dir`` a new run into it clears (recorder.write_run): those of
    RUN_FILES and run.json, and partial ``NAME.tmp<PID>`` files left by a killed writer."""
    names = set(RUN_FILES) | {RUN_JSON}
    try:
        entries = os.listdir(run_dir)
    except OSError:
        return []
    return sorted(e for e in entries if e in names or (_TMP.search(e) and _TMP.sub("", e) in names))


class Run:
    """One run directory, read on demand: ``meta`` (run.json), the CSVs as DataFrames
    (``agents``, ``exits``, ``signs``, ``trajectories``, ``contacts``, read once when first used, or
    ``table(name)``), ``scene`` (:func:`scene_of`)."""

    def __init__(self, path, meta: dict):
        self.path = Path(path)
        self.meta = meta
        self._checked: set[str] = set()

    def __repr__(self) -> str:
        return f"Run({str(self.path)!r}, status={self.status!r})"

    @property
    def status(self) -> str:
        return str(self.meta.get("status", ""))

    @property
    def ok(self) -> bool:
        """Finished (status completed or timeout)."""
        return is_ok(self.meta)

    def has(self, name: str) -> bool:
        """Whether the run directory holds the file ``name`` (e.g. TRAJECTORIES_CSV)."""
        return (self.path / name).is_file()

    def file(self, name: str) -> Path:
        """The path of the file ``name``, checked to be the run's own (:func:`check_file`;
        StaleFile if not, FileNotFoundError if absent)."""
        path = self.path / name
        if not path.is_file():
            raise FileNotFoundError(f"{self.path}: no {name}")
        if name not in self._checked:
            check_file(self.path, name, self.meta)
            self._checked.add(name)
        return path

    def table(self, name: str, usecols=None):
        """The CSV ``name`` as a DataFrame (:func:`read_table`), read each call."""
        return _read_csv(self.file(name), usecols)

    @cached_property
    def agents(self):
        return self.table(AGENTS_CSV)

    @cached_property
    def exits(self):
        return self.table(EXITS_CSV)

    @cached_property
    def signs(self):
        return self.table(SIGNS_CSV)

    @cached_property
    def trajectories(self):
        return self.table(TRAJECTORIES_CSV)

    @cached_property
    def contacts(self):
        """contacts.csv (t, agent, f_contact, f_wall, n_contacts, overlap_max; --forces)."""
        return self.table(CONTACTS_CSV)

    @cached_property
    def events(self):
        """events.csv (t, event, target); empty without one (a scene without events)."""
        if not self.has(EVENTS_CSV):
            import pandas as pd
            return pd.DataFrame(columns=C.EVENT_COLUMNS)
        return self.table(EVENTS_CSV)

    @cached_property
    def scene(self):
        return scene_of(self.path, self.meta)


def read_run(run_dir) -> Run:
    """The run directory ``run_dir`` (:class:`Run`); FileNotFoundError without a
    readable run.json (not a finished run directory)."""
    meta = read_run_json(run_dir)
    if meta is None:
        raise FileNotFoundError(f"{run_dir}: no readable {RUN_JSON}; not a (finished) run "
                                "directory")
    return Run(run_dir, meta)


def scene_of(run_dir, meta: dict | None = None):
    """The Scene a run used: ``Scene.from_dict`` of run.json's ``scene_data`` (so a run
    directory from another machine needs no scene file), checked as a loaded scene; for
    a run.json without usable scene_data, the file ``scene_path`` (as given, relative to
    the run directory, or to the repository)."""
    from ..model.scene import Scene, SceneError, load_scene

    meta = read_run_json(run_dir) if meta is None else meta
    if meta is None:
        raise FileNotFoundError(f"{run_dir}: no readable {RUN_JSON}")
    data = meta.get("scene_data")
    err = None
    if isinstance(data, dict):
        try:
            return Scene.from_dict(data, where=f"{os.path.join(str(run_dir), RUN_JSON)}: scene_data")
        except SceneError as exc:   # an older or foreign run.json: the scene file instead
            err = exc
    sp = meta.get("scene_path")
    if not sp:
        if err is not None:
            raise err
        raise ValueError(f"{run_dir}: run.json has neither usable 'scene_data' nor 'scene_path'")
    cands = [Path(sp), Path(run_dir) / sp, Path(REPO) / sp]
    for c in cands:
        if c.is_file():
            return load_scene(c)
    raise FileNotFoundError(f"scene file '{sp}' of the run not found (looked in the current "
                            f"folder, the run directory and {REPO})")


# ------------------------------------------------------------------ the folder lock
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
