"""What a sweep directory holds and what it still needs (docs/sweep.md "The sweep
directory"): which lines are complete (:func:`plan_lines`), ``summary.csv`` (one row per
line) and ``sweep.json`` (the last invocation). Both runners (yade-batch and Dask) write
them the same way.
"""
from __future__ import annotations

import math
import os

from ...run.rundir import read_run_json
from .jobs import LOGS, LineJob, run_state
from .table import line_list

SUMMARY_CSV = "summary.csv"
SWEEP_JSON = "sweep.json"


def _fmt_value(v):
    if isinstance(v, float) and not math.isfinite(v):
        return repr(v)            # 'inf' (the recorder would write an empty cell)
    return v


def _switches(meta: dict) -> int | None:
    signs = (meta.get("signs") or {}).get("signs")
    if not signs:
        return None
    return int(sum(int(s.get("switches", 0)) for s in signs.values()))


def summary_rows(jobs: list[LineJob], out: str, states: dict) -> tuple[list[str], list[list]]:
    """summary.csv: one row per line: line, description, the table's parameter columns,
    status, completion_time, evacuated, n_evacuees, sign_switches, wall_s, run_dir, log."""
    cols: list[str] = []
    for j in jobs:
        for c in j.line.values:
            if c not in cols:
                cols.append(c)
    header = ["line", "description", *cols, "status", "completion_time", "evacuated",
              "n_evacuees", "sign_switches", "wall_s", "run_dir", "log"]
    rows = []
    for j in jobs:
        d = os.path.join(out, j.line.name)
        meta = read_run_json(d) or {}
        st = states.get(j.line.line) or run_state(d, j, meta or None)
        status = meta.get("status") if st == "complete" else st
        log = os.path.join(out, LOGS, f"{j.line.line}.log")
        rows.append([j.line.line, j.line.description,
                     *[_fmt_value(j.line.values.get(c, "")) for c in cols],
                     status, meta.get("completion_time") if st == "complete" else None,
                     meta.get("evacuated") if st == "complete" else None,
                     meta.get("n_evacuees") if st == "complete" else None,
                     _switches(meta) if st == "complete" else None,
                     meta.get("wall_s") if st == "complete" else None,
                     os.path.relpath(d, out), os.path.relpath(log, out) if os.path.exists(log) else ""])
    return header, rows


def write_summary(jobs: list[LineJob], out: str, states: dict) -> str:
    """Write ``<out>/summary.csv`` (:func:`summary_rows`); its path."""
    from ...run.recorder import write_csv
    header, rows = summary_rows(jobs, out, states)
    path = os.path.join(out, SUMMARY_CSV)
    write_csv(path, header, rows)
    return path


def plan_lines(out: str, all_jobs: list[LineJob], stream) -> tuple[dict, list[LineJob], int]:
    """Which lines still have to run: (states by line, the jobs to run, how many are
    complete already). Says so on ``stream``; with nothing to run writes the summary."""
    states = {j.line.line: run_state(os.path.join(out, j.line.name), j) for j in all_jobs}
    todo = [j for j in all_jobs if states[j.line.line] != "complete"]
    n_done_before = len(all_jobs) - len(todo)
    stale = [j.line.line for j in todo if states[j.line.line] == "stale"]
    if n_done_before:
        print(f"sweep: {n_done_before} of {len(all_jobs)} lines already complete in {out}, skipped",
              file=stream)
    if stale:
        print(f"sweep: {len(stale)} run directories hold runs of other parameters, redone "
              f"(lines {line_list(stale)})", file=stream)
    if not todo:
        path = write_summary(all_jobs, out, states)
        print(f"sweep: all {len(all_jobs)} lines complete, nothing to run; summary {path}", file=stream)
    return states, todo, n_done_before


def write_sweep_json(out: str, info: dict) -> str:
    """Write ``<out>/sweep.json``: what the last invocation did; its path."""
    from ...run.recorder import write_json
    path = os.path.join(out, SWEEP_JSON)
    write_json(path, info)
    return path
