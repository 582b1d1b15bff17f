"""Parameter sweeps through yade-batch: ``./run.sh sweep`` and ``./run.sh fig6`` (issue 4).

A parameter table is YADE's format (YADE_NOTES.md "yade-batch and parameter tables"):
whitespace-separated columns, ``#`` comments, the headings on the first non-empty
line, one run per further line, ``=`` repeats the previous line's value. Values are
``eval()``'d by YADE (with ``math``'s names, so ``inf`` works; strings need quotes):
**a table is code**, run only tables you trust. Columns (each has a default, see
:func:`column_defaults`): ``description`` (the run directory's name), ``scene`` (path
relative to the repository), ``precision``, every field of :class:`RunParams` and of
:class:`ModelParams`, and the batch control ``!THREADS``.

Each line runs ``yade_scripts/evacuate.py`` (:func:`run_batch_line`) through the
wrapper ``yade_scripts/evac-python``, which imports YADE as a module (no network
console). :func:`run_sweep` checks the whole table first (:func:`load_table`), runs the
missing lines with yade-batch in a private network namespace, watches the run
directories appear, and writes ``summary.csv``.

Several lines per job (``--chunk K``): a fresh process and YADE's import cost about a
second per job, as much as a small run. :func:`plan_chunks` cuts the lines to run into
chunks; the sweep gives yade-batch a chunk table (:func:`chunk_table_text`, one line per
chunk) instead of the table, and each job (evacuate.py, :func:`run_chunk`) imports YADE
once and runs its chunk's lines in forked children, one after the other, each into its
own run directory and ``logs/<line>.log`` exactly as a job of its own would.
:func:`auto_chunk` chooses K when it is not given; K = 1 runs one process per line.

Resume: a line whose run directory is complete (run.json, written last, with status
completed/timeout) AND holds the same scene, model and run parameters is skipped;
``run_sweep`` passes only the other lines to yade-batch (``--lines``, or the chunks), and
evacuate.py also exits at once for such a line, so plain yade-batch resumes as well.

``--scheduler ADDRESS`` runs the same per-job command (:func:`job_command`) as tasks on
a Dask distributed cluster instead of yade-batch, one task per chunk: :mod:`evac.workflows.cluster`
(issue 7).
"""
from __future__ import annotations

import difflib
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import warnings
from dataclasses import dataclass, fields, is_dataclass

from .. import columns as C
from ..model.params import ModelParams, ParameterError, RunParams, as_dict, with_overrides
from ..run.rundir import OK_STATUSES, read_run_json, try_lock

from ..paths import REPO
SCRIPTS = os.path.join(REPO, "yade_scripts")
DEFAULT_TABLE = os.path.join(SCRIPTS, "threshold_sweep.table")
EVACUATE_PY = os.path.join(SCRIPTS, "evacuate.py")
WRAPPER = os.path.join(SCRIPTS, "evac-python")
DEFAULT_SCENE = "scenes/crossroad.toml"
RUNS_DIR = os.path.join(REPO, "runs")

DESCRIPTION = "description"
THREAD_COLUMNS = ("!THREADS", "!OMP_NUM_THREADS")
REFUSED_BANG = {
    "!EXEC": "would run jobs with another executable (the yade launcher opens a network "
             "console on every interface); the sweep always uses yade_scripts/evac-python",
    "!SCRIPT": "the sweep always runs yade_scripts/evacuate.py",
    "!COUNT": "repeats a line into the same run directory; give each repetition its own "
              "line (another seed)",
    "!AFFINITY": "CPU affinity is not supported by the sweep",
}
SUMMARY_CSV = "summary.csv"
SWEEP_JSON = "sweep.json"
LINE_JSON = "table_line.json"
LOGS = "logs"
JOB_SUMMARY = "=================== JOB SUMMARY"
CHUNK_TABLE = "chunks"            # the chunk table's name in a job's folder
CHUNK_HEADINGS = ("description", "table", "lines", "!THREADS")
CHUNK_LOGS = "chunks"             # logs/chunks/<chunk>.log: the output of a chunk's process
CHUNK_MAX = 10                    # default lines per job at most (docs/sweep.md)
CHUNKS_PER_SLOT = 2               # default: about this many chunks per job slot (docs/sweep.md)
_SAFE_PATH = re.compile(r"^[A-Za-z0-9_./+-]+$")


class TableError(ValueError):
    """A parameter table is broken; the message names the file and line (file:line: ...)."""


# ------------------------------------------------------------------ columns
def _run_fields() -> list:
    """RunParams fields a table sets: the scalar ones (not the nested GuardConfig ``guards``,
    which runs at its defaults)."""
    return [f for f in fields(RunParams) if not is_dataclass(f.default)]


def _run_kinds() -> dict:
    return {f.name: f.type for f in _run_fields()}


def _model_kinds() -> dict:
    return {f.name: f.type for f in fields(ModelParams)}


def column_kinds() -> dict:
    """Parameter column -> type name ("str", "float", "int", "bool")."""
    run, model = _run_kinds(), _model_kinds()
    assert not (set(run) & set(model)) and not ({"scene", "precision"} & (set(run) | set(model)))
    return {"scene": "str", "precision": "str", **run, **model}


def column_defaults() -> dict:
    """Every parameter column with its default (what readParamsFromTable gets).

    ``scene``: the crossroad; run fields: RunParams' defaults, except ``t_max`` = None
    (the scene's, as ``./run.sh simulate``); model fields: None = the scene's value.
    A table value ``None`` also means the default.
    """
    d = {"scene": DEFAULT_SCENE, "precision": "double"}
    for f in _run_fields():
        d[f.name] = f.default
    d["t_max"] = None
    for f in fields(ModelParams):
        d[f.name] = None
    return d


def _type_ok(kind: str, v) -> bool:
    if kind == "float":
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if kind == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    if kind == "bool":
        return isinstance(v, bool)
    return isinstance(v, str)


def _a(kind: str) -> str:
    return {"int": "an int (whole number)", "float": "a number", "bool": "True or False",
            "str": "a string (in quotes)"}.get(kind, kind)


def _eval(text: str):
    """Evaluate a table value as readParamsFromTable does: eval(text, math.__dict__)."""
    return eval(text, dict(math.__dict__))  # noqa: S307 - a table is code (module docstring)


def safe_name(description: str) -> str:
    """Run directory name for a description: characters other than letters, digits and
    ``._,=+-`` become ``_``."""
    name = re.sub(r"[^A-Za-z0-9._,=+-]", "_", description).lstrip(".")
    return name or "_"


# ------------------------------------------------------------------ reading a table
@dataclass(frozen=True)
class TableLine:
    """One line of a table, checked: given values only (defaults are not filled in)."""

    table: str
    line: int                 # physical line number (yade-batch's job number)
    description: str
    name: str                 # run directory name
    text: dict                # column -> value text (after '=')
    values: dict              # parameter column -> evaluated value, None = default
    threads: int = 1


def read_table(path: str) -> tuple[int, list[str], dict[int, dict]]:
    """Read a table exactly as YADE's ``TableParamReader``: (heading line, headings, rows).

    rows: physical line -> {column: text}, '=' resolved, ``description`` synthesised
    (YADE's rule) when there is no such column. Raises TableError where YADE would
    crash, hang, or silently read something else.
    """
    try:
        with open(path) as f:           # as YADE: default encoding, readlines()
            raw = f.readlines()
    except OSError as e:
        raise TableError(f"{path}: cannot read the table ({e.strerror})") from None
    except UnicodeDecodeError:
        raise TableError(f"{path}: not text in this system's encoding; save it as UTF-8") from None
    if raw and not raw[-1].endswith("\n"):
        raise TableError(f"{path}:{len(raw)}: the last line has no newline at its end; YADE cuts "
                         "the last character of every line, so it would read a different value. "
                         "Fix: end the file with a newline")
    ll = [""] + [re.sub(r"\s*#.*", "", line[:-1]) for line in raw]
    usable = [i for i in range(len(ll)) if not re.match(r"^\s*(#.*)?$", ll[i])]
    if not usable:
        raise TableError(f"{path}: no headings (the first non-empty line names the columns)")
    errors = []
    for i in usable:
        before = raw[i - 1].split("#", 1)[0]
        if "#" in raw[i - 1] and (before.count("'") % 2 or before.count('"') % 2):
            errors.append(f"{path}:{i}: '#' inside a quoted value: YADE's reader starts a comment "
                          "at every '#', even inside quotes; remove it")
    if errors:
        raise TableError(_join(errors))
    hl = usable[0]
    headings = ll[hl].split()
    has_desc = DESCRIPTION in headings
    bang = headings
    if not has_desc:
        bang = [h[:-1] for h in headings if h.endswith("!")] or headings
        headings = [h[:-1] if h.endswith("!") else h for h in headings]
    dup = sorted({h for h in headings if headings.count(h) > 1})
    if dup:
        raise TableError(f"{path}:{hl}: column {dup[0]!r} appears twice")
    rows: dict[int, dict] = {}
    for i in usable[1:]:
        parts = ll[i].split()
        if len(parts) != len(headings):
            errors.append(f"{path}:{i}: {len(parts)} values for {len(headings)} columns "
                          f"({' '.join(headings)})")
            continue
        rows[i] = dict(zip(headings, parts))
    if errors:
        raise TableError(_join(errors))
    lines = sorted(rows)
    for k, i in enumerate(lines):
        for col, v in rows[i].items():
            if v == "=":
                if k == 0:
                    raise TableError(f"{path}:{i}: column {col!r}: '=' on the first line has no "
                                     "previous value (YADE would take the LAST line's)")
                rows[i][col] = rows[lines[k - 1]][col]
    if not has_desc:
        seen = set()
        for i in lines:
            dd = ",".join(h.replace("!", "") + "=" + str(rows[i][h]) for h in bang)
            dd = dd.replace("'", "").replace('"', "")
            if dd in seen:
                dd += "__line=%d__" % i
            rows[i][DESCRIPTION] = dd
            seen.add(dd)
    return hl, headings, rows


def _join(errors: list[str], limit: int = 20) -> str:
    more = f"\n... and {len(errors) - limit} more" if len(errors) > limit else ""
    return "\n".join(errors[:limit]) + more


def _check_headings(path: str, hl: int, headings: list[str]) -> list[str]:
    kinds = column_kinds()
    has_desc = DESCRIPTION in headings
    errors = []
    for h in headings:
        if h == DESCRIPTION or h in THREAD_COLUMNS:
            continue
        if h in REFUSED_BANG:
            errors.append(f"{path}:{hl}: column {h!r} is refused: {REFUSED_BANG[h]}")
        elif h.startswith("!"):
            errors.append(f"{path}:{hl}: column {h!r}: yade-batch 2023.02a crashes on batch "
                          f"controls other than !SCRIPT, !THREADS, !EXEC, !AFFINITY, !COUNT; "
                          f"the sweep accepts only {', '.join(THREAD_COLUMNS)}")
        elif h.endswith("!") and has_desc and h[:-1] in kinds:
            errors.append(f"{path}:{hl}: column {h!r}: with a description column YADE keeps the "
                          f"'!' in the name; write {h[:-1]!r}")
        elif h not in kinds:
            near = difflib.get_close_matches(h, list(kinds), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            errors.append(f"{path}:{hl}: unknown column {h!r}{hint}; known columns: description, "
                          f"{', '.join(kinds)}, !THREADS")
    return errors


def load_table(path: str, check_jobs: bool = True) -> list[TableLine]:
    """Read and check a table: headings, every value (evaluates, has the right type),
    unique run directory names; with ``check_jobs`` also every line's scene and
    parameters (:func:`build_job`: what the run would refuse). Raises TableError naming
    each bad line as ``file:line: ...``."""
    path = os.path.abspath(path)
    hl, headings, rows = read_table(path)
    errors = _check_headings(path, hl, headings)
    if errors:
        raise TableError(_join(errors))
    if not rows:
        raise TableError(f"{path}: the table has headings but no lines")
    kinds = column_kinds()
    out, names = [], {}
    for i in sorted(rows):
        text = rows[i]
        values, threads = {}, 1
        for col, t in text.items():
            if col == DESCRIPTION:
                continue
            if t == "*":
                errors.append(f"{path}:{i}: column {col!r}: the value '*' (the default) is broken "
                              "in yade-batch 2023.02a; write the value itself")
                continue
            if col in THREAD_COLUMNS:
                try:
                    threads = int(t)
                    if threads < 1:
                        raise ValueError
                except ValueError:
                    errors.append(f"{path}:{i}: column {col!r} needs a whole number >= 1, got {t!r}")
                continue
            try:
                v = _eval(t)
            except Exception as e:  # noqa: BLE001 - any error of the user's expression
                errors.append(f"{path}:{i}: column {col!r}: {t!r} does not evaluate "
                              f"({type(e).__name__}: {e}); strings need quotes, e.g. 'A'")
                continue
            if v is not None and not _type_ok(kinds[col], v):
                errors.append(f"{path}:{i}: column {col!r} needs {_a(kinds[col])}, got {v!r} "
                              f"({type(v).__name__})")
                continue
            values[col] = v
        desc = text[DESCRIPTION]
        name = safe_name(desc)
        if name in names:
            errors.append(f"{path}:{i}: run directory name {name!r} (description {desc!r}) is "
                          f"already used by line {names[name]}; descriptions must differ")
        names.setdefault(name, i)
        out.append(TableLine(path, i, desc, name, dict(text), values, threads))
    if errors:
        raise TableError(_join(errors))
    if check_jobs:
        cache: dict = {}
        for tl in out:
            try:
                build_job(tl, cache)
            except (ParameterError, ValueError, RuntimeError) as e:
                errors.append(f"{path}:{tl.line}: {e}")
        if errors:
            raise TableError(_join(errors))
    return out


# ------------------------------------------------------------------ one line -> one run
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
    from ..model.scene import SceneError, load_scene
    from ..model.stability import check_dt
    from ..engine.yadeenv import module_dir
    v = column_defaults()
    v.update({k: x for k, x in tl.values.items() if x is not None})
    path = resolve_scene(v["scene"])
    if not os.path.isfile(path):
        raise SceneError(f"scene file {v['scene']!r} not found (looked for {path}; a relative "
                         f"path is relative to the repository {REPO})")
    model_over = {k: v[k] for k in _model_kinds() if v[k] is not None}
    key = (path, tuple(sorted(model_over.items())))
    if cache is not None and key in cache:
        scene = cache[key]
    else:
        scene = load_scene(path, model_over)
        if cache is not None:
            cache[key] = scene
    run_over = {k: v[k] for k in _run_kinds() if v[k] is not None}
    run = with_overrides(RunParams(t_max=scene.t_max), run_over, "table").validate()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # allow_unstable_dt: warned at run time
        check_dt(run.dt, scene.model, allow_unstable=run.allow_unstable_dt)
    module_dir(v["precision"])
    return LineJob(tl, path, scene, run, model_over, v["precision"])


def _jsonish(x):
    from ..run.recorder import clean_json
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
    from ..model.params import ModelParams, RunParams
    for key, cls in (("model", ModelParams), ("run", RunParams)):
        if isinstance(got.get(key), dict):
            defaults = _jsonish(as_dict(cls()))
            got[key] = {**{k: v for k, v in exp[key].items()
                           if k not in got[key] and v == defaults.get(k)}, **got[key]}
    if any(got.get(k) != exp[k] for k in exp):
        return "stale"
    return "complete"


def default_out(table: str) -> str:
    """A table's default sweep directory: runs/<table name without .table>."""
    stem = os.path.basename(table)
    stem = stem[:-len(".table")] if stem.endswith(".table") else stem
    return os.path.join(RUNS_DIR, stem)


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
        lines = {tl.line: tl for tl in load_table(table, check_jobs=False)}
        if line_no not in lines:
            raise TableError(f"{table}:{line_no}: no such line in the table (lines: "
                             f"{', '.join(map(str, sorted(lines)))})")
        tl = lines[line_no]
        job = build_job(tl)
    except (TableError, ParameterError, ValueError, RuntimeError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    from ..engine import yade_bridge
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
    from ..run.recorder import write_json
    write_json(os.path.join(run_dir, LINE_JSON), {
        "table": os.path.abspath(env.get("EVAC_SWEEP_TABLE") or table), "line": line_no,
        "description": tl.description, "columns": tl.text, "yade_batch": spec,
        "previous_state": state})
    from ..run.simulation import simulate
    meta = simulate(job.scene, job.run, run_dir, precision=job.precision)
    ct = meta["completion_time"]
    print(f"line {line_no} ({tl.description}): status {meta['status']}, {meta['evacuated']}/"
          f"{meta['n_evacuees']} out, completion {ct if ct is None else round(ct, 2)} s, "
          f"wall {meta['wall_s']:.2f} s -> {run_dir}", file=stream)
    if meta["status"] not in OK_STATUSES:
        print(f"line {line_no}: run {meta['status']}: {meta.get('reason', '')}", file=sys.stderr)
        return 1
    return 0


# ------------------------------------------------------------------ the sweep
def isolation_prefix() -> tuple[list[str], str]:
    """Command prefix that runs yade-batch in a private network namespace, and a note.

    Tries ``unshare -n`` (root), then ``unshare -rn`` (a user namespace); [] when the
    system allows neither (then yade-batch's status page is reachable from the network).
    """
    unshare = shutil.which("unshare")
    if unshare is None:
        return [], "unshare not found (package util-linux)"
    notes = []
    for pre in ([unshare, "-n"], [unshare, "-rn"]):
        try:
            r = subprocess.run(pre + ["true"], capture_output=True, text=True, timeout=20)
        except (OSError, subprocess.TimeoutExpired) as e:
            notes.append(f"{' '.join(pre[1:])}: {e}")
            continue
        if r.returncode == 0:
            return pre, f"private network namespace ({os.path.basename(pre[0])} {' '.join(pre[1:])})"
        notes.append(f"unshare {' '.join(pre[1:])}: {r.stderr.strip() or 'exit %d' % r.returncode}")
    return [], "; ".join(notes)


def _line_list(lines: list[int]) -> str:
    """'2,4-7,9' for yade-batch --lines (a range a-b only with b > a: YADE's parser
    fails on 'a-a')."""
    out, k, s = [], 0, sorted(lines)
    while k < len(s):
        j = k
        while j + 1 < len(s) and s[j + 1] == s[j] + 1:
            j += 1
        out.append(str(s[k]) if j == k else f"{s[k]}-{s[j]}")
        k = j + 1
    return ",".join(out)


def job_command(table: str, line: int, threads: int = 1, nice: int = 10) -> tuple[list[str], dict]:
    """The command yade-batch runs for one table line, as (argv, environment additions).

    yade-batch 2023.02a runs each job through the shell as
    ``YADE_BATCH=table:line DISPLAY= <executable> --threads=N --nice=10 -x <script>``
    (YADE_NOTES.md "yade-batch and parameter tables"); with ``--executable
    yade_scripts/evac-python`` and ``yade_scripts/evacuate.py`` this is the argv below.
    ``table`` is the table file as the job sees it (yade-batch passes the path it was
    given; :func:`run_sweep` gives a private copy named ``table``), or a chunk table
    (:func:`chunk_table_text`, then ``line`` is a chunk's line). The Dask workers of
    ``--scheduler`` (evac/workflows/cluster.py) run exactly this command.
    """
    argv = [WRAPPER, f"--threads={int(threads)}", f"--nice={int(nice)}", "-x", EVACUATE_PY]
    return argv, {"YADE_BATCH": f"{table}:{int(line)}", "DISPLAY": ""}


# ------------------------------------------------------------------ chunks: several lines per job
def parse_line_list(text: str) -> list[int]:
    """Inverse of :func:`_line_list`: '2-4,9' -> [2, 3, 4, 9]. Raises ValueError."""
    out: list[int] = []
    for part in str(text).split(","):
        a, sep, b = part.strip().partition("-")
        if not a.isdigit() or (sep and not b.isdigit()):
            raise ValueError(f"{text!r} is not a list of line numbers such as '3-7,9'")
        out.extend(range(int(a), int(b) + 1) if sep else [int(a)])
    return out


def auto_chunk(n_lines: int, slots: int) -> int:
    """Default lines per job: each of the ``slots`` jobs running at a time gets about
    CHUNKS_PER_SLOT chunks (load balance at the end of a sweep), at most CHUNK_MAX lines
    each (docs/sweep.md "Several lines per job": the measurements behind both)."""
    return max(1, min(CHUNK_MAX, n_lines // (CHUNKS_PER_SLOT * max(1, int(slots)))))


def plan_chunks(jobs: list[LineJob], size: int) -> list[list[LineJob]]:
    """The lines to run, in table order, cut into chunks of at most ``size`` lines; lines of
    another !THREADS or precision start a new chunk (one process runs one YADE build)."""
    if size < 1:
        raise ValueError("the chunk size must be >= 1")
    chunks: list[list[LineJob]] = []
    for j in jobs:
        key = (j.line.threads, j.precision)
        last = chunks[-1] if chunks else None
        if last and len(last) < size and (last[0].line.threads, last[0].precision) == key:
            last.append(j)
        else:
            chunks.append([j])
    return chunks


def chunk_name(k: int) -> str:
    """The description (job name) of the k-th chunk of a chunk table, k from 1."""
    return f"chunk{k:03d}"


def chunk_table_text(chunks: list[tuple[list[int], int]], table: str = "table") -> str:
    """A chunk table (YADE's table format, for yade-batch) of chunks given as (lines,
    threads): one line per chunk naming the parameter table and the lines one job runs;
    evacuate.py recognises it by its headings (:data:`CHUNK_HEADINGS`). Chunk k (from 1)
    is on physical line :func:`chunk_line` (k)."""
    rows = [f"{chunk_name(k)}  '{table}'  '{_line_list(lines)}'  {int(threads)}"
            for k, (lines, threads) in enumerate(chunks, 1)]
    return ("# Chunks of a sweep (./run.sh sweep): each line is one job running these lines of "
            "the table in one process\n" + "  ".join(CHUNK_HEADINGS) + "\n" + "\n".join(rows) + "\n")


def chunk_line(k: int) -> int:
    """Physical line of chunk k (from 1) in :func:`chunk_table_text`."""
    return k + 2


def is_chunk_table(path: str) -> bool:
    """True for a chunk table (:func:`chunk_table_text`), False for any other file."""
    try:
        with open(path) as f:
            for raw in f:
                text = re.sub(r"\s*#.*", "", raw.rstrip("\n"))
                if text.strip():
                    return tuple(text.split()) == CHUNK_HEADINGS
    except (OSError, UnicodeDecodeError):
        pass
    return False


def read_chunk(spec: str) -> tuple[str, str, list[int], int]:
    """(name, parameter table, its lines, threads) of the chunk named by 'chunktable:line'."""
    path, _, ln = spec.rpartition(":")
    _, _, rows = read_table(path)
    if not ln.isdigit() or int(ln) not in rows:
        raise TableError(f"{path}:{ln}: no such line in the chunk table (lines: "
                         f"{', '.join(map(str, sorted(rows)))})")
    row = rows[int(ln)]
    try:
        table, lines = _eval(row["table"]), parse_line_list(_eval(row["lines"]))
        threads = int(row["!THREADS"])
    except Exception as e:  # noqa: BLE001 - any error of a hand-edited chunk table
        raise TableError(f"{path}:{ln}: broken chunk line ({type(e).__name__}: {e})") from None
    if not isinstance(table, str) or not lines:
        raise TableError(f"{path}:{ln}: a chunk line names a table (a string) and its lines")
    return row[DESCRIPTION], table, lines, threads


def run_job(environ=None, stream=None) -> int:
    """What evacuate.py runs: the line named by $YADE_BATCH (:func:`run_batch_line`), or,
    when $YADE_BATCH names a line of a chunk table, that chunk's lines (:func:`run_chunk`)."""
    env = os.environ if environ is None else environ
    table = env.get("YADE_BATCH", "").rpartition(":")[0]
    if table and is_chunk_table(table):
        return run_chunk(environ, stream)
    return run_batch_line(environ, stream)


def run_chunk(environ=None, stream=None) -> int:
    """Run the lines of one chunk ($YADE_BATCH = chunktable:line) one after the other.

    YADE and evac are imported once, here; each line then runs in a child process forked
    from this one, so every line starts from the state a fresh job has after its imports
    (nothing a line does in YADE, numpy or evac's modules reaches the next) and a line
    that crashes its process takes no other line with it. A line's output goes to
    ``<logs>/<line>.log`` ($EVAC_CHUNK_LOGS, default the sweep directory's ``logs``),
    ended by a JOB SUMMARY block like yade-batch's; its run directory is the one
    :func:`run_batch_line` writes. Exit code 0: every line completed or timed out; 1: some
    line did not; 2: the chunk line is broken.
    """
    env = dict(os.environ if environ is None else environ)
    stream = stream or sys.stdout
    spec = env.get("YADE_BATCH", "")
    try:
        name, table, lines, _threads = read_chunk(spec)
    except TableError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    out_root = env.get("EVAC_SWEEP_DIR") or default_out(env.get("EVAC_SWEEP_TABLE") or table)
    log_dir = env.get("EVAC_CHUNK_LOGS") or os.path.join(out_root, LOGS)
    os.makedirs(log_dir, exist_ok=True)
    t0 = time.perf_counter()
    names, note = _preload(table, lines)
    print(f"{name} ({spec}): lines {_line_list(lines)} of {table}, one after the other in process "
          f"{os.getpid()}; {note} ({time.perf_counter() - t0:.2f} s)", file=stream, flush=True)
    bad = []
    for k, ln in enumerate(lines, 1):
        log = os.path.join(log_dir, f"{ln}.log")
        rc, seconds = _run_forked(table, ln, log, env, names.get(ln, f"line {ln}"),
                                  f"line {k} of {len(lines)} of {name}")
        print(f"line {ln} ({names.get(ln, '?')}): exit status {rc}, {seconds:.2f} s, log {log}",
              file=stream, flush=True)
        if rc != 0:
            bad.append(ln)
    print(f"{name}: {len(lines) - len(bad)} of {len(lines)} lines ended with exit status 0"
          + (f"; not: {_line_list(bad)}" if bad else ""), file=stream, flush=True)
    return 1 if bad else 0


def _preload(table: str, lines: list[int]) -> tuple[dict, str]:
    """Import YADE (the lines' precision build) and the modules a run uses, before the
    children are forked. Returns (line -> description, a note for the chunk's log)."""
    try:
        tls = {tl.line: tl for tl in load_table(table, check_jobs=False)}
    except TableError:
        return {}, "nothing preloaded: the table does not load (each line reports why)"
    names = {ln: tls[ln].description for ln in lines if ln in tls}
    precisions = {tls[ln].values.get("precision") or "double" for ln in lines if ln in tls}
    if len(precisions) != 1:
        return names, "YADE not preloaded: the lines ask for several precision builds"
    precision = precisions.pop()
    try:
        from ..run import recorder, simulation
        from ..model import signs
        from ..engine import yade_bridge  # noqa: F401 - the imports are the point
        yade_bridge._load(precision)
    except Exception as e:  # noqa: BLE001 - each line then reports it itself
        return names, f"YADE not preloaded ({type(e).__name__}: {e})"
    return names, f"YADE ({precision}) imported once"


def _run_forked(table: str, line: int, log: str, env: dict, description: str,
                where: str) -> tuple[int, float]:
    """Run one line in a forked child (:func:`run_chunk`), output to ``log``; append the
    JOB SUMMARY block. Returns (exit status, negative for a signal; seconds)."""
    sys.stdout.flush()
    sys.stderr.flush()
    parent, started = os.getpid(), time.time()
    spec = f"{table}:{int(line)}"
    pid = os.fork()
    if pid == 0:                                   # the child: never returns
        code = 1
        try:
            _die_with_parent(parent)
            fd = os.open(log, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
            os.dup2(fd, 1)
            os.dup2(fd, 2)
            os.close(fd)
            os.environ["YADE_BATCH"] = spec        # YADE's readParamsFromTable reads it
            code = run_batch_line({**env, "YADE_BATCH": spec})
        except SystemExit as e:
            code = e.code if isinstance(e.code, int) else 1
        except BaseException:  # noqa: BLE001 - report anything, then end the child
            import traceback
            traceback.print_exc()
        finally:
            try:
                sys.stdout.flush()
                sys.stderr.flush()
            finally:
                os._exit(code)
    _, status = os.waitpid(pid, 0)
    rc = os.waitstatus_to_exitcode(status)
    finished = time.time()
    if rc == 0:
        what = "OK"
    elif rc < 0:
        what = f"FAILED: killed by signal {signal.Signals(-rc).name}"
    else:
        what = "FAILED"
    with open(log, "a") as f:
        f.write(f"\n{JOB_SUMMARY} (line of a chunk) ================\n"
                f"id      : {description}\n"
                f"status  : {rc} ({what})\n"
                f"duration: {time.strftime('%H:%M:%S', time.gmtime(finished - started))} "
                f"({finished - started:.2f} s)\n"
                f"command : YADE_BATCH={spec} in process {pid}, forked from {parent} ({where})\n"
                f"started : {time.asctime(time.localtime(started))}\n"
                f"finished: {time.asctime(time.localtime(finished))}\n")
    return rc, finished - started


def _die_with_parent(parent: int) -> None:
    """In a forked child: SIGKILL when the chunk's process dies (a Dask worker killed
    mid-chunk takes its job, and so every line of it, along); exit if it is gone already."""
    import ctypes
    try:
        ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL))   # PR_SET_PDEATHSIG
    except (OSError, AttributeError):
        pass
    if os.getppid() != parent:
        os._exit(1)


def _tail(path: str, n: int = 12, stop_at: str | None = JOB_SUMMARY) -> list[str]:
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


def _log_ended(path: str) -> int | None:
    """Exit status yade-batch wrote in a job's log summary, None while the job runs."""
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


def write_summary(jobs, out, states) -> str:
    from ..run.recorder import write_csv
    header, rows = summary_rows(jobs, out, states)
    path = os.path.join(out, SUMMARY_CSV)
    write_csv(path, header, rows)
    return path


class _Stop(Exception):
    pass


def run_sweep(table: str | None = None, out: str | None = None, jobs: int = 2,
              check_only: bool = False, stream=None, poll: float = 1.0,
              exit_grace: float = 60.0, scheduler: str | None = None,
              shared_fs: bool = True, chunk: int | None = None) -> int:
    """``./run.sh sweep``: check the table, run its missing lines with yade-batch, report.

    With ``scheduler`` (an address ``tcp://host:port``, or ``local:N``) the lines run as
    tasks on a Dask distributed cluster instead (:mod:`evac.workflows.cluster`); ``shared_fs=False``
    makes every worker send its run directories back with the results. ``chunk``: lines
    per job (one process, YADE imported once: :func:`run_chunk`); None: :func:`auto_chunk`;
    1: one process per line.
    Returns 0 when every line is complete, 1 when some failed or did not run, 2 for a
    broken table, 130 when interrupted (re-run the same command to resume).
    """
    stream = stream or sys.stderr
    table = os.path.abspath(table or DEFAULT_TABLE)
    t_check = time.time()
    if chunk is not None and chunk < 1:
        print("error: --chunk must be >= 1 (lines per job; 1 = one process per line)", file=stream)
        return 2
    try:
        lines = load_table(table)
    except TableError as e:
        print(f"error: {e}", file=stream)
        return 2
    cache: dict = {}
    all_jobs = [build_job(tl, cache) for tl in lines]
    out = os.path.abspath(out or default_out(table))
    print(f"sweep: {table}: {len(lines)} lines checked in {time.time() - t_check:.1f} s "
          f"(every value, scene and parameter)", file=stream)
    if scheduler is not None:
        from . import cluster
        try:
            cluster.parse_scheduler(scheduler)
        except cluster.SchedulerError as e:
            print(f"error: --scheduler: {e}", file=stream)
            return 2
    if check_only:
        return 0
    if scheduler is None and jobs < 1:
        print("error: --jobs must be >= 1", file=stream)
        return 2
    os.makedirs(os.path.join(out, LOGS), exist_ok=True)
    lock = try_lock(out)
    if lock is None:
        print(f"error: another sweep (or the yade-batch of a killed one) is still running in {out}; "
              "wait for it or stop it first", file=stream)
        return 2
    try:
        if scheduler is not None:
            from . import cluster
            return cluster.run_locked(table, out, scheduler, all_jobs, stream,
                                      shared_fs=shared_fs, poll=min(poll, 0.2), chunk=chunk)
        return _run_locked(table, out, jobs, lines, all_jobs, lock, stream, poll, exit_grace, chunk)
    finally:
        os.close(lock)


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
              f"(lines {_line_list(stale)})", file=stream)
    if not todo:
        path = write_summary(all_jobs, out, states)
        print(f"sweep: all {len(all_jobs)} lines complete, nothing to run; summary {path}", file=stream)
    return states, todo, n_done_before


def _run_locked(table, out, jobs, lines, all_jobs, lock, stream, poll, exit_grace,
                chunk=None) -> int:
    states, todo, n_done_before = plan_lines(out, all_jobs, stream)
    if not todo:
        return 0
    batch = shutil.which("yade-batch")
    if batch is None:
        print("error: yade-batch not found; install YADE (sudo apt-get install yade)", file=stream)
        return 2
    prefix, iso = isolation_prefix()
    if prefix:
        print(f"sweep: yade-batch runs in a {iso}: its HTTP status page is unreachable "
              "from any other host", file=stream)
    else:
        print(f"sweep: WARNING: no private network namespace ({iso}); yade-batch's status page "
              "(unauthenticated HTTP, first free port from 9080, every interface) is reachable "
              "from the network while the sweep runs. The jobs themselves open no port.",
              file=stream)
    size = chunk or auto_chunk(len(todo), jobs)
    chunks = plan_chunks(todo, size)
    chunked = any(len(c) > 1 for c in chunks)
    # Staging folder with plain names: yade-batch pastes table, script and executable
    # paths unquoted into a shell command, and '$', '%', '@' in --log are placeholders.
    stage = tempfile.mkdtemp(prefix="evac-sweep-")
    if not _SAFE_PATH.match(stage):
        stage_new = tempfile.mkdtemp(prefix="evac-sweep-", dir="/tmp")
        shutil.rmtree(stage, ignore_errors=True)
        stage = stage_new
    shutil.copyfile(table, os.path.join(stage, "table"))
    os.symlink(EVACUATE_PY, os.path.join(stage, "evacuate.py"))
    os.symlink(WRAPPER, os.path.join(stage, "evac-python"))
    os.symlink(os.path.join(out, LOGS), os.path.join(stage, LOGS))
    for j in todo:
        log = os.path.join(out, LOGS, f"{j.line.line}.log")
        if os.path.exists(log):
            os.remove(log)
    chunk_logs = os.path.join(out, LOGS, CHUNK_LOGS)
    shutil.rmtree(chunk_logs, ignore_errors=True)       # of an earlier invocation
    chunk_of: dict[int, str] = {}
    if chunked:
        with open(os.path.join(stage, CHUNK_TABLE), "w") as f:
            f.write(chunk_table_text([([j.line.line for j in c], c[0].line.threads)
                                      for c in chunks]))
        os.makedirs(chunk_logs)
        chunk_of = {j.line.line: chunk_name(k) for k, c in enumerate(chunks, 1) for j in c}
        cmd = prefix + [batch, "--jobs", str(jobs), "--log", f"{LOGS}/{CHUNK_LOGS}/@.log",
                        "--executable", "./evac-python", "--disable-pynotify", "--plot-update",
                        "0", CHUNK_TABLE, "evacuate.py"]
        how = (f"in {len(chunks)} job{'s' if len(chunks) > 1 else ''} of up to {size} lines "
               f"(one process each; chunk logs {chunk_logs})")
    else:
        cmd = prefix + [batch, "--jobs", str(jobs), "--log", f"{LOGS}/%.log", "--executable",
                        "./evac-python", "--lines", _line_list([j.line.line for j in todo]),
                        "--disable-pynotify", "--plot-update", "0", "table", "evacuate.py"]
        how = "one process each"
    env = {**os.environ, "EVAC_SWEEP_DIR": out, "EVAC_SWEEP_TABLE": table}
    env.pop("EVAC_CHUNK_LOGS", None)
    batch_log = os.path.join(out, "batch.log")
    print(f"sweep: {len(todo)} lines to run, {how}, {jobs} at a time -> {out}  (yade-batch "
          f"output: {batch_log})", file=stream)
    t0 = time.time()
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    pending = {j.line.line: j for j in todo}
    result: dict[int, str] = {}
    crashed: dict[str, int] = {}       # chunk -> exit status, when it ended before its lines
    interrupted = hung = False
    rc = None
    old = signal.signal(signal.SIGTERM, _raise_stop) if _main_thread() else None
    with open(batch_log, "w") as blog:
        proc = subprocess.Popen(cmd, cwd=stage, env=env, stdout=blog, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True, pass_fds=(lock,))
        last, last_t, t_all_done = None, 0.0, None
        try:
            while True:
                rc = proc.poll()
                for ln, j in list(pending.items()):
                    d = os.path.join(out, j.line.name)
                    st = run_state(d, j)
                    if st == "complete":
                        result[ln] = "complete"
                    else:
                        log = os.path.join(out, LOGS, f"{ln}.log")
                        if _log_ended(log) is not None:
                            st = run_state(d, j)        # run.json is written before the log ends
                            result[ln] = st if st not in ("missing",) else "error"
                        elif ln in chunk_of:
                            # a chunk's process that ended before this line did (a crash)
                            c = chunk_of[ln]
                            ended = _log_ended(os.path.join(chunk_logs, f"{c}.log"))
                            if ended is None:
                                continue
                            crashed[c] = ended
                            result[ln] = "error" if os.path.exists(log) else "not run"
                        else:
                            continue
                    del pending[ln]
                    if result[ln] != "complete":
                        print(f"sweep: line {ln} ({j.line.description}) FAILED: {result[ln]}",
                              file=stream)
                now = time.time()
                n_ok = sum(v == "complete" for v in result.values())
                n_bad = len(result) - n_ok
                state = (n_ok, n_bad)
                if state != last or (stream.isatty() and now - last_t >= 1) or now - last_t >= 60:
                    el = now - t0
                    eta = el / len(result) * len(pending) if result else float("nan")
                    end = "\r" if stream.isatty() else "\n"
                    print(f"sweep: {n_ok} done, {n_bad} failed, {len(pending)} remaining; "
                          f"{_hms(el)} elapsed, ~{_hms(eta)} left   ", end=end, file=stream, flush=True)
                    last, last_t = state, now
                if rc is not None:
                    break
                if _batch_crashed(batch_log):
                    hung = True
                    print("\nsweep: yade-batch reported an exception in a job thread (it would "
                          "wait forever); stopping it", file=stream)
                    _kill(proc)
                    rc = proc.wait()
                    break
                if not pending:
                    t_all_done = t_all_done or now
                    if now - t_all_done > exit_grace:
                        hung = True
                        print(f"\nsweep: every job ended but yade-batch did not exit within "
                              f"{exit_grace:.0f} s; stopping it", file=stream)
                        _kill(proc)
                        rc = proc.wait()
                        break
                time.sleep(poll)
        except (KeyboardInterrupt, _Stop):
            interrupted = True
            print("\nsweep: interrupted; stopping yade-batch and its jobs", file=stream)
            _kill(proc)
            rc = proc.wait()
        finally:
            if old is not None:
                signal.signal(signal.SIGTERM, old)
            shutil.rmtree(stage, ignore_errors=True)
    if stream.isatty():
        print(file=stream)
    wall = time.time() - t0
    for ln, j in list(pending.items()):        # yade-batch ended without running them
        st = run_state(os.path.join(out, j.line.name), j)
        result[ln] = "complete" if st == "complete" else ("interrupted" if interrupted else "not run")
    states.update(result)
    path = write_summary(all_jobs, out, states)
    n_ok = sum(v == "complete" for v in result.values())
    bad = {ln: v for ln, v in result.items() if v != "complete"}
    from ..run import machine
    info = {"table": table, "out": out, "jobs": jobs, "started": started, "wall_s": wall,
            "lines": len(all_jobs), "skipped_complete": n_done_before, "ran": len(todo),
            "complete": n_ok, "not_complete": len(bad), "interrupted": interrupted,
            "chunk_size": size if chunked else 1, "processes": len(chunks) if chunked else len(todo),
            "chunks_ended_early": crashed,
            "yade_batch_rc": rc, "yade_batch_stopped": hung, "isolation": iso if prefix else f"none: {iso}",
            "command": cmd, "machine": machine.describe()}
    from ..run.recorder import write_json
    write_json(os.path.join(out, SWEEP_JSON), info)
    print(f"sweep: {n_ok} of {len(todo)} lines run this time are complete ({n_done_before} were "
          f"before), {len(bad)} not; wall {wall:.0f} s; summary {path}", file=stream)
    for ln, v in sorted(bad.items()):
        if v in ("interrupted", "not run"):
            continue
        j = next(x for x in todo if x.line.line == ln)
        log = os.path.join(out, LOGS, f"{ln}.log")
        print(f"sweep: FAILED line {ln} ({j.line.description}): {v}; log {log}:", file=stream)
        for t in _tail(log):
            print(f"    {t}", file=stream)
    for c, status in sorted(crashed.items()):
        lost = [ln for ln, name in chunk_of.items() if name == c and bad.get(ln)]
        clog = os.path.join(chunk_logs, f"{c}.log")
        print(f"sweep: the process of {c} ended (exit status {status}) before lines "
              f"{_line_list(lost)} finished; re-run the same command to run them; its log {clog}:",
              file=stream)
        for t in _tail(clog):
            print(f"    {t}", file=stream)
    if interrupted:
        print(f"sweep: {len(bad)} lines not finished; re-run the same command to resume", file=stream)
        return 130
    if bad:
        return 1
    print(f"sweep: next: ./run.sh fig6 {out}", file=stream)
    return 0


def _main_thread() -> bool:
    import threading
    return threading.current_thread() is threading.main_thread()


def _raise_stop(signum, frame):
    raise _Stop()


def _kill(proc: subprocess.Popen) -> None:
    """Stop yade-batch and every job it started (its own process group)."""
    for sig, wait in ((signal.SIGTERM, 10.0), (signal.SIGKILL, 10.0)):
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return
        try:
            proc.wait(timeout=wait)
            # the jobs may outlive yade-batch for a moment: make sure the group is gone
            time.sleep(0.2)
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            return
        except subprocess.TimeoutExpired:
            continue
        return


def _batch_crashed(batch_log: str) -> bool:
    try:
        with open(batch_log, errors="replace") as f:
            text = f.read()
    except OSError:
        return False
    return "Unhandled exception in thread" in text or "Traceback (most recent call last)" in text


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}" if s >= 3600 else f"{s // 60}:{s % 60:02d}"


# ------------------------------------------------------------------ command line
def cmd_sweep(args) -> int:
    if args.scheduler is not None and args.jobs is not None:
        print("error: --jobs is for yade-batch; with --scheduler the cluster's worker threads set "
              "how many lines run at a time (local:N starts N workers)", file=sys.stderr)
        return 2
    if args.no_shared_fs and args.scheduler is None:
        print("error: --no-shared-fs only applies with --scheduler", file=sys.stderr)
        return 2
    return run_sweep(args.table, args.out, 2 if args.jobs is None else args.jobs,
                     check_only=args.check, scheduler=args.scheduler,
                     shared_fs=not args.no_shared_fs, chunk=args.chunk)


def cmd_fig6(args) -> int:
    from postprocess import fig6
    command = f"./run.sh fig6 {args.sweep_dir}" + (f" --out {args.out}" if args.out else "")
    return fig6.main(args.sweep_dir, args.out or os.path.join(REPO, "results"), command=command)


def register(sub) -> None:
    s = sub.add_parser(
        "sweep", help="run a parameter table through yade-batch or on a Dask cluster (default: the "
                      "paper's Fig. 6 sweep)",
        description="Run every line of a YADE parameter table (yade_scripts/*.table) as one "
                    "simulation, through yade-batch with the yade_scripts/evac-python wrapper, in a "
                    "private network namespace when possible. Lines whose run directory is already "
                    "complete are skipped, so an interrupted sweep resumes. Each job runs up to --chunk "
                    "lines in one process. With --scheduler the jobs run as tasks on a Dask "
                    "distributed cluster (the same command per job). "
                    "Table values are eval()'d: a table is code, run only tables you trust.")
    s.add_argument("table", nargs="?", default=None,
                   help="parameter table (default: yade_scripts/threshold_sweep.table)")
    s.add_argument("--jobs", "-j", type=int, default=None,
                   help="runs at a time with yade-batch (default 2)")
    s.add_argument("--out", default=None,
                   help="sweep directory (default: runs/<table name>); one run directory per line")
    s.add_argument("--chunk", type=int, default=None, metavar="K",
                   help="lines per job: each job imports YADE once and runs up to K lines one "
                        "after the other, each into its own run directory and log (default: "
                        f"lines / ({CHUNKS_PER_SLOT} x jobs at a time), at most {CHUNK_MAX}; 1: one "
                        "process per line)")
    s.add_argument("--check", action="store_true", help="only check the table, run nothing")
    s.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the lines as tasks on a Dask distributed cluster instead of yade-batch: "
                        "the scheduler's address (tcp://HOST:PORT), or local:N to start a scheduler "
                        "and N workers on 127.0.0.1 (docs/sweep.md, 'On a Dask cluster')")
    s.add_argument("--no-shared-fs", action="store_true",
                   help="with --scheduler: workers write into their own temporary folders and send "
                        "each run directory back with the result (automatic for a worker that does "
                        "not see the sweep directory)")
    s.set_defaults(func=cmd_sweep)
    s = sub.add_parser("fig6", help="the paper's Fig. 6 from a threshold sweep directory",
                       description="Completion time (mean ± std over seeds) against the sign "
                                   "threshold T, the static sign on the left, sign switches, "
                                   "and the best threshold with its uncertainty.")
    s.add_argument("sweep_dir", help="sweep directory (e.g. runs/threshold_sweep)")
    s.add_argument("--out", default=None,
                   help="folder for fig6.png, fig6_summary.csv, fig6_best.md (default: results/)")
    s.set_defaults(func=cmd_fig6)
