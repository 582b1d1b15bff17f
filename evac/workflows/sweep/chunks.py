"""Several table lines per job (``./run.sh sweep --chunk K``; docs/sweep.md "Several lines
per job"): cutting the lines into chunks, the chunk table, and the job that runs a chunk.

A fresh process and YADE's import cost about a second per job, as much as a small run.
:func:`plan_chunks` cuts the lines to run into chunks; the sweep gives yade-batch a chunk
table (:func:`chunk_table_text`, one line per chunk) instead of the table, and each job
(evacuate.py, :func:`run_job` -> :func:`run_chunk`) imports YADE once and runs its
chunk's lines in forked children, one after the other, each into its own run directory
and ``logs/<line>.log`` exactly as a job of its own would (:func:`.jobs.run_batch_line`).
:func:`auto_chunk` chooses K when it is not given; K = 1 runs one process per line.
"""
from __future__ import annotations

import importlib
import os
import re
import signal
import sys
import time

from .jobs import LOGS, LineJob, default_out, run_batch_line
from .table import DESCRIPTION, TableError, eval_value, line_list, load_table, parse_line_list, read_table
from .watch import JOB_SUMMARY

CHUNK_TABLE = "chunks"            # the chunk table's name in a job's folder
CHUNK_HEADINGS = ("description", "table", "lines", "!THREADS")
CHUNK_LOGS = "chunks"             # logs/chunks/<chunk>.log: the output of a chunk's process
CHUNK_MAX = 10                    # default lines per job at most (docs/sweep.md)
CHUNKS_PER_SLOT = 2               # default: about this many chunks per job slot (docs/sweep.md)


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
    rows = [f"{chunk_name(k)}  '{table}'  '{line_list(lines)}'  {int(threads)}"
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
        table, lines = eval_value(row["table"]), parse_line_list(eval_value(row["lines"]))
        threads = int(row["!THREADS"])
    except Exception as e:  # any error of a hand-edited chunk table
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
    print(f"{name} ({spec}): lines {line_list(lines)} of {table}, one after the other in process "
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
          + (f"; not: {line_list(bad)}" if bad else ""), file=stream, flush=True)
    return 1 if bad else 0


def _preload(table: str, lines: list[int]) -> tuple[dict, str]:
    """Import YADE (the lines' precision build) and the modules a run uses, before the
    children are forked. Returns (line -> description, a note for the chunk's log)."""
    try:
        tls = {tl.line: tl for tl in load_table(table)}
    except TableError:
        return {}, "nothing preloaded: the table does not load (each line reports why)"
    names = {ln: tls[ln].description for ln in lines if ln in tls}
    precisions = {tls[ln].values.get("precision") or "double" for ln in lines if ln in tls}
    if len(precisions) != 1:
        return names, "YADE not preloaded: the lines ask for several precision builds"
    precision = precisions.pop()
    try:
        for name in ("...run.recorder", "...run.simulation", "...model.signs"):   # imported for the lines
            importlib.import_module(name, __package__)
        from ...engine import yade_bridge
        yade_bridge.load(precision)
    except Exception as e:  # any error: each line then reports it itself
        return names, f"YADE not preloaded ({type(e).__name__}: {e})"
    note = f"YADE ({precision}) imported once"
    if any((tls[ln].values.get("kernel") or "compiled") == "compiled" for ln in names):
        try:   # docs/model.md §14: the compiled kernels, once for the chunk's lines
            from ...model import compiled
            note += f", kernels compiled once ({compiled.compile_all():.2f} s)"
        except Exception as e:  # each line then reports it itself
            note += f", kernels not compiled ({type(e).__name__}: {e})"
    return names, note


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
        except BaseException:  # report anything, then end the child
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
