"""Run directory writer (docs/architecture.md "Run directory"); columns from evac.columns.

Every file is written to a temporary name and moved into place, and run.json (which
carries the status) is written last: a run directory with a run.json is complete,
one without is not.
"""
from __future__ import annotations

import contextlib
import csv
import json
import math
import os
from typing import Iterable, Sequence

import numpy as np

from . import rundir
from .. import columns as C


def _fmt(v) -> str:
    if v is None or type(v).__name__ == "NAType":  # pandas.NA: an empty cell
        return ""
    if isinstance(v, (float, np.floating)):
        if not math.isfinite(v):
            return ""
        return repr(float(v))
    return str(v)


@contextlib.contextmanager
def atomic(path: str, newline: str | None = None):
    """A text file to write, moved to ``path`` when the block ends; the partial temporary
    file (rundir.tmp_name) is removed when the block raises (an error or Ctrl-C)."""
    tmp = rundir.tmp_name(path)
    try:
        with open(tmp, "w", newline=newline) as f:
            yield f
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def write_csv(path: str, header: Sequence[str], rows: Iterable[Sequence]) -> None:
    """Write a CSV atomically (tmp file + rename); empty cells for None/NaN."""
    with atomic(path, newline="") as f:
        w = csv.writer(f, lineterminator="\n")
        w.writerow(header)
        for row in rows:
            w.writerow([_fmt(v) for v in row])


def write_json(path: str, data: dict) -> None:
    with atomic(path) as f:
        json.dump(data, f, indent=2, sort_keys=False, default=_json_default)
        f.write("\n")


def _json_default(o):
    if isinstance(o, np.integer):
        return int(o)
    if isinstance(o, np.floating):
        return None if not math.isfinite(o) else float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, float) and not math.isfinite(o):
        return None
    raise TypeError(f"not JSON serialisable: {type(o)}")


def clean_json(obj):
    """Replace non-finite floats by None (JSON has no inf/NaN)."""
    if isinstance(obj, dict):
        return {k: clean_json(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [clean_json(v) for v in obj]
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    if isinstance(obj, np.integer):
        return int(obj)
    return obj


def exit_summary(exit_names: Sequence[str], exit_idx: np.ndarray, t_exit: np.ndarray) -> list[list]:
    """exits.csv rows: evacuated count and completion time (last one out) per exit (docs/model.md §6)."""
    rows = []
    for k, name in enumerate(exit_names):
        m = exit_idx == k
        rows.append([name, int(m.sum()), float(t_exit[m].max()) if m.any() else None])
    return rows


def polygon_wkt(polygon) -> str:
    """WKT of a shapely Polygon with its holes, ``POLYGON ((x y, ...), (x y, ...))``,
    the vertices in the polygon's order (closing vertex repeated) and each coordinate
    written as ``repr(float)`` (exact, and the same text with shapely 1.8 or 2)."""
    def ring(coords) -> str:
        p = [(float(x), float(y)) for x, y in coords]
        if p[0] != p[-1]:
            p.append(p[0])
        return "(" + ", ".join(f"{x!r} {y!r}" for x, y in p) + ")"
    rings = [polygon.exterior.coords] + [h.coords for h in polygon.interiors]
    return "POLYGON (" + ", ".join(ring(r) for r in rings) + ")"


def pedpy_lines(trajectories, frame_s: float, description: str = "") -> list[str]:
    """trajectories.txt (docs/architecture.md "Run directory"): PedPy's text format
    (``pedpy.load_trajectory_from_txt``), the samples of trajectories.csv as rows
    ``id frame x y z``: id = the agent index of agents.csv (from 0), frame = the sample
    index round(t / frame_s) (t = frame / framerate), x and y in m, z = 0. The header
    (lines starting with #) gives the frame rate 1 / frame_s and the unit (``x/m``)."""
    out = [f"# description: {description}" if description else "# description: evac run",
           f"# framerate: {float(f'{1.0 / frame_s:.12g}')!r}",
           "# geometry: geometry.wkt",
           "# id: agent index (agents.csv); frame: sample index, t = frame / frame rate, s; z = 0",
           "# id frame x/m y/m z/m"]
    for t, agent, x, y, *_ in trajectories:
        out.append(f"{int(agent)} {int(round(float(t) / frame_s))} {float(x)!r} {float(y)!r} 0.0")
    return out


def write_text(path: str, lines: Sequence[str]) -> None:
    """Write lines of text atomically (tmp file + rename), each ended by a newline."""
    with atomic(path) as f:
        for ln in lines:
            f.write(ln)
            f.write("\n")


def clear_run_dir(out_dir: str) -> list[str]:
    """Remove an earlier run's files from ``out_dir`` (rundir.stale_files: run.json first,
    then the files of the run-directory format and partial temporary files; nothing
    else); the names removed."""
    gone = []
    names = rundir.stale_files(out_dir)
    for name in sorted(names, key=lambda n: n != C.RUN_JSON):   # the directory is incomplete first
        with contextlib.suppress(FileNotFoundError):
            os.remove(os.path.join(out_dir, name))
            gone.append(name)
    return gone


def add_files(run_dir: str, names: Sequence[str]) -> None:
    """Record files a command added to a finished run directory (e.g. ./run.sh crowd) in
    its run.json's "files" (rundir.check_file), rewriting run.json atomically."""
    meta = rundir.read_run_json(run_dir)
    if meta is None or not isinstance(meta.get(rundir.FILES), dict):
        return
    meta[rundir.FILES].update({n: rundir.file_entry(os.path.join(run_dir, n)) for n in names})
    write_json(os.path.join(run_dir, C.RUN_JSON), meta)


def write_run(out_dir: str, *, exit_names, xy0, v0, exit_idx, t_exit, xy_end, agent_extra: dict,
              sign_events=None, trajectories=None, exit_events=None, meta: dict,
              frame_s: float | None = None, walkable=None, contacts=None, finish=None) -> None:
    """Write agents.csv, exits.csv, [signs.csv: ``sign_events`` a DataFrame or (columns, rows)],
    [trajectories.csv, and with ``frame_s``
    (the sampling interval, s) trajectories.txt (:func:`pedpy_lines`), with ``walkable``
    (the scene's walkable Polygon) geometry.wkt (:func:`polygon_wkt`)], [events.csv: rows
    (t, event, target), docs/model.md §12], [contacts.csv: rows of C.CONTACT_COLUMNS,
    --forces], then ``finish(out_dir, meta)`` if given (files derived from those, e.g. the
    crowd fields; it returns their names), then run.json, last, with "files" (each file's
    size and SHA-256, rundir.check_file). An earlier run's files in ``out_dir`` are removed
    first (:func:`clear_run_dir`): the directory holds this run's files only."""
    os.makedirs(out_dir, exist_ok=True)
    marker = os.path.join(out_dir, C.RUN_JSON)
    clear_run_dir(out_dir)   # the directory is incomplete until run.json is written again
    written = []
    n = len(xy0)
    names = np.array(list(exit_names) + [""], dtype=object)
    ex = names[np.where(exit_idx >= 0, exit_idx, len(exit_names))]
    sign_col = agent_extra.get(C.FIRST_SIGN, [""] * n)
    red_col = agent_extra.get(C.REDIRECTED, [""] * n)
    group_col = agent_extra.get(C.GROUP)      # only scenes with spawn groups have the column
    rows = []
    for i in range(n):
        out = exit_idx[i] >= 0
        rows.append([i, xy0[i, 0], xy0[i, 1], v0[i], ex[i], t_exit[i] if out else None,
                     None if out else xy_end[i, 0], None if out else xy_end[i, 1],
                     sign_col[i], red_col[i]] + ([] if group_col is None else [group_col[i]]))

    def put(name, write, *args):
        write(os.path.join(out_dir, name), *args)
        written.append(name)
    put(C.AGENTS_CSV, write_csv, C.AGENT_COLUMNS_NO_GROUPS if group_col is None else C.AGENT_COLUMNS, rows)
    put(C.EXITS_CSV, write_csv, C.EXIT_COLUMNS, exit_summary(exit_names, exit_idx, t_exit))
    if sign_events is not None:
        header, sign_rows = (sign_events if isinstance(sign_events, tuple)   # SignSystem.events_table
                             else (list(sign_events.columns), sign_events.itertuples(index=False, name=None)))
        put(C.SIGNS_CSV, write_csv, header, sign_rows)
    if trajectories is not None:
        put(C.TRAJECTORIES_CSV, write_csv, C.TRAJECTORY_COLUMNS, trajectories)
        if frame_s is not None:
            desc = (f"evac run, scene {meta.get('scene', '')}, policy {meta.get('policy', '')}, "
                    f"seed {meta.get('seed', '')}")
            put(rundir.TRAJECTORIES_TXT, write_text, pedpy_lines(trajectories, frame_s, desc))
        if walkable is not None:
            put(rundir.GEOMETRY_WKT, write_text, [polygon_wkt(walkable)])
    if exit_events is not None:
        put(C.EVENTS_CSV, write_csv, C.EVENT_COLUMNS, exit_events)
    if contacts is not None:
        put(C.CONTACTS_CSV, write_csv, C.CONTACT_COLUMNS, contacts)
    meta[rundir.FILES] = {n: rundir.file_entry(os.path.join(out_dir, n)) for n in written}
    if finish is not None:
        written += list(finish(out_dir, clean_json(meta)) or ())
        meta[rundir.FILES] = {n: rundir.file_entry(os.path.join(out_dir, n)) for n in written}
    write_json(marker, clean_json(meta))
