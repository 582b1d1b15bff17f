"""One table line, one run (docs/sweep.md "The sweep directory", "Resume"): the checked job
of a line (:class:`LineJob`, :func:`build_job`), whether its run directory already holds
its finished run (:func:`run_state`), and the run of one line as a yade-batch job
(:func:`run_batch_line`, what ``yade_scripts/evacuate.py`` runs).

Resume: a line whose run directory is complete (run.json, written last, with status
completed/timeout) AND holds the same scene, model and run parameters is skipped; the
sweep passes only the other lines to yade-batch or the cluster, and a job also exits at
once for such a line, so plain yade-batch resumes as well.
"""
from __future__ import annotations

import json
import os
import sys
import warnings
from dataclasses import dataclass

from ... import columns as C
from ...model.params import ModelParams, ParameterError, RunParams, as_dict, with_overrides
from ...paths import REPO, RUNS
from ...run.rundir import OK_STATUSES, read_run_json
from .table import (TableError, TableLine, column_defaults, join_errors, load_table,
                    model_key, model_kinds, run_kinds)

LINE_JSON = "table_line.json"     # in a line's run directory: table, line, values
LOGS = "logs"                     # in the sweep directory: logs/<line>.log


@dataclass(frozen=True)
class LineJob:
    """Everything one table line runs (checked)."""

    line: TableLine
    scene_path: str
    scene: object            # evac.model.scene.Scene
    run: RunParams
    model_overrides: dict
    precision: str


def resolve_scene(text: str) -> str:
    """A table's scene path: absolute, or relative to the repository."""
    return text if os.path.isabs(text) else os.path.normpath(os.path.join(REPO, text))


def build_job(tl: TableLine, cache: dict | None = None) -> LineJob:
    """The scene and RunParams of one line, checked exactly as ``./run.sh simulate`` checks
    the same values (SceneError / ParameterError / YadeNotFound otherwise)."""
    from ...model.scene import SceneError, load_scene
    from ...model.stability import check_dt
    from ...engine.yadeenv import module_dir
    v = column_defaults()
    v.update({k: x for k, x in tl.values.items() if x is not None})
    path = resolve_scene(v["scene"])
    if not os.path.isfile(path):
        raise SceneError(f"scene file {v['scene']!r} not found (looked for {path}; a relative "
                         f"path is relative to the repository {REPO})")
    model_over = {model_key(k): v[k] for k in model_kinds() if v[k] is not None}
    key = (path, tuple(sorted(model_over.items())))
    if cache is not None and key in cache:
        scene = cache[key]
    else:
        scene = load_scene(path, model_over)
        if cache is not None:
            cache[key] = scene
    run_over = {k: v[k] for k in run_kinds() if v[k] is not None}
    run = with_overrides(RunParams(t_max=scene.t_max), run_over, "table").validate()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # allow_unstable_dt: warned at run time
        check_dt(run.dt, scene.model, allow_unstable=run.allow_unstable_dt)
    module_dir(v["precision"])
    return LineJob(tl, path, scene, run, model_over, v["precision"])


def load_jobs(path: str) -> list[LineJob]:
    """Read and check a table (:func:`load_table`) and every line's scene and parameters
    (:func:`build_job`: what the run would refuse): the table's runs, in table order.
    Raises TableError naming each bad line as ``file:line: ...``."""
    cache: dict = {}
    jobs, errors = [], []
    for tl in load_table(path):
        try:
            jobs.append(build_job(tl, cache))
        except (ParameterError, ValueError, RuntimeError) as e:
            errors.append(f"{tl.table}:{tl.line}: {e}")
    if errors:
        raise TableError(join_errors(errors))
    return jobs


def _jsonish(x):
    from ...run.recorder import clean_json
    return json.loads(json.dumps(clean_json(x)))


def expected_meta(job: LineJob) -> dict:
    """What run.json must hold for the run of ``job`` to count as done (scene content
    without its path, model, run parameters, precision)."""
    sd = dict(job.scene.to_dict())
    sd.pop("path", None)
    return _jsonish({"scene_data": sd, "model": as_dict(job.scene.model),
                     "run": as_dict(job.run), "precision": job.precision})


def run_state(run_dir: str, job: LineJob, meta: dict | None = None) -> str:
    """'complete' (finished run of exactly these parameters), 'stale' (finished, other
    parameters), 'missing' (no run.json), or run.json's status ('failed', ...)."""
    meta = meta if meta is not None else read_run_json(run_dir)
    if meta is None:
        return "missing"
    status = str(meta.get("status", ""))
    if status not in OK_STATUSES:
        return status or "missing"
    exp = expected_meta(job)
    got = dict(meta)
    sd = dict(got.get("scene_data") or {})
    sd.pop("path", None)
    got["scene_data"] = sd
    # a parameter added to the code after the run was made counts as matching when the
    # line uses its default (a new field's default keeps the old behaviour)
    for key, cls in (("model", ModelParams), ("run", RunParams)):
        if isinstance(got.get(key), dict):
            got[key] = _with_new_defaults(got[key], exp[key], cls)
    if isinstance(sd.get("model"), dict) and isinstance(exp["scene_data"].get("model"), dict):
        sd["model"] = _with_new_defaults(sd["model"], exp["scene_data"]["model"], ModelParams)
    if any(got.get(k) != exp[k] for k in exp):
        return "stale"
    return "complete"


def _with_new_defaults(got: dict, exp: dict, cls) -> dict:
    """``got`` (a run.json parameter table) with the fields it lacks taken from ``exp`` where
    ``exp`` holds ``cls``'s default (a field added after the run was made)."""
    defaults = _jsonish(as_dict(cls()))
    return {**{k: v for k, v in exp.items() if k not in got and v == defaults.get(k)}, **got}


def default_out(table: str) -> str:
    """A table's default sweep directory: runs/<table name without .table>."""
    stem = os.path.basename(table)
    stem = stem[:-len(".table")] if stem.endswith(".table") else stem
    return os.path.join(RUNS, stem)


def run_batch_line(environ=None, stream=None) -> int:
    """Run the table line named by $YADE_BATCH ('table:line'); what evacuate.py does.

    Reads the line with YADE's readParamsFromTable (unknown columns are an error) and
    checks that it agrees with :func:`load_table`; writes the run directory
    ``$EVAC_SWEEP_DIR/<name>`` (default runs/<table>/<name>); exits at once when that
    directory already holds this line's finished run. Exit code 0: completed or
    timeout; 1: the run failed; 2: the line is broken.
    """
    env = os.environ if environ is None else environ
    stream = stream or sys.stdout
    spec = env.get("YADE_BATCH", "")
    if ":" not in spec:
        print("evacuate.py runs one line of a parameter table: YADE_BATCH=TABLE:LINE must be set "
              "(yade-batch sets it). Run a table with ./run.sh sweep TABLE", file=sys.stderr)
        return 2
    table, _, ln = spec.rpartition(":")
    try:
        line_no = int(ln)
        lines = {tl.line: tl for tl in load_table(table)}
        if line_no not in lines:
            raise TableError(f"{table}:{line_no}: no such line in the table (lines: "
                             f"{', '.join(map(str, sorted(lines)))})")
        tl = lines[line_no]
        job = build_job(tl)
    except (TableError, ParameterError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from ...engine import yade_bridge
    got = yade_bridge.read_params_from_table(column_defaults(), precision=job.precision)
    mine = {**column_defaults(), **tl.values}
    diff = [k for k in mine if _jsonish(got["values"].get(k)) != _jsonish(mine[k])]
    if diff or got["line"] != line_no or set(got["given"]) != set(tl.values):
        print(f"error: {table}:{line_no}: YADE's readParamsFromTable read this line differently "
              f"(columns {diff or sorted(set(got['given']) ^ set(tl.values))}): report this table",
              file=sys.stderr)
        return 2
    out_root = env.get("EVAC_SWEEP_DIR") or default_out(env.get("EVAC_SWEEP_TABLE") or table)
    run_dir = os.path.join(out_root, tl.name)
    state = run_state(run_dir, job)
    if state == "complete":
        print(f"line {line_no} ({tl.description}): already complete in {run_dir}, skipped", file=stream)
        return 0
    if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        print(f"error: {run_dir} exists and is not a directory", file=sys.stderr)
        return 1
    os.makedirs(run_dir, exist_ok=True)
    marker = os.path.join(run_dir, C.RUN_JSON)
    if os.path.exists(marker):
        os.remove(marker)          # incomplete until this run writes it again
    from ...run.recorder import write_json
    write_json(os.path.join(run_dir, LINE_JSON), {
        "table": os.path.abspath(env.get("EVAC_SWEEP_TABLE") or table), "line": line_no,
        "description": tl.description, "columns": tl.text, "yade_batch": spec,
        "previous_state": state})
    from ...run.simulation import simulate
    meta = simulate(job.scene, job.run, run_dir, precision=job.precision)
    ct = meta["completion_time"]
    print(f"line {line_no} ({tl.description}): status {meta['status']}, {meta['evacuated']}/"
          f"{meta['n_evacuees']} out, completion {ct if ct is None else round(ct, 2)} s, "
          f"wall {meta['wall_s']:.2f} s -> {run_dir}", file=stream)
    if meta["status"] not in OK_STATUSES:
        print(f"line {line_no}: run {meta['status']}: {meta.get('reason', '')}", file=sys.stderr)
        return 1
    return 0
