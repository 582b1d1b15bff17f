"""Driving yade-batch (docs/sweep.md "How to run", "Resume, failures, hangs", "Security"):
the private network namespace it runs in (:func:`isolation_prefix`), the command it runs
per job (:func:`job_command`, also what a Dask task runs), and the run of a sweep's
missing lines through it (:func:`run_batch`).

Each line runs ``yade_scripts/evacuate.py`` (:func:`.chunks.run_job`) through the wrapper
``yade_scripts/evac-python``, which imports YADE as a module (no network console).
:func:`run_batch` stages the table in a private folder with plain names, gives yade-batch
the missing lines (``--lines``) or a chunk table, watches the run directories appear,
and stops yade-batch when it would hang.
"""
from __future__ import annotations

import os
import re
import shutil
import signal
import subprocess
import tempfile
import time

from ...paths import REPO
from ...run import machine
from .chunks import (CHUNK_LOGS, CHUNK_TABLE, auto_chunk, chunk_name, chunk_table_text,
                     plan_chunks)
from .jobs import LOGS, LineJob, run_state
from .summary import plan_lines, write_summary, write_sweep_json
from .table import line_list
from .watch import Stop, hms, log_ended, sigterm_raises_stop, tail

SCRIPTS = os.path.join(REPO, "yade_scripts")
EVACUATE_PY = os.path.join(SCRIPTS, "evacuate.py")
WRAPPER = os.path.join(SCRIPTS, "evac-python")
_SAFE_PATH = re.compile(r"^[A-Za-z0-9_./+-]+$")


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


def job_command(table: str, line: int, threads: int = 1, nice: int = 10) -> tuple[list[str], dict]:
    """The command yade-batch runs for one table line, as (argv, environment additions).

    yade-batch 2023.02a runs each job through the shell as
    ``YADE_BATCH=table:line DISPLAY= <executable> --threads=N --nice=10 -x <script>``
    (docs/yade_notes.md "yade-batch and parameter tables"); with ``--executable
    yade_scripts/evac-python`` and ``yade_scripts/evacuate.py`` this is the argv below.
    ``table`` is the table file as the job sees it (yade-batch passes the path it was
    given; :func:`run_batch` gives a private copy named ``table``), or a chunk table
    (:func:`.chunks.chunk_table_text`, then ``line`` is a chunk's line). The Dask workers of
    ``--scheduler`` (evac/workflows/cluster.py) run exactly this command.
    """
    argv = [WRAPPER, f"--threads={int(threads)}", f"--nice={int(nice)}", "-x", EVACUATE_PY]
    return argv, {"YADE_BATCH": f"{table}:{int(line)}", "DISPLAY": ""}


def _say_isolation(prefix: list[str], iso: str, stream) -> None:
    """Tell where yade-batch's status page can be reached from (docs/sweep.md "Security")."""
    if prefix:
        print(f"sweep: yade-batch runs in a {iso}: its HTTP status page is unreachable "
              "from any other host", file=stream)
    else:
        print(f"sweep: WARNING: no private network namespace ({iso}); yade-batch's status page "
              "(unauthenticated HTTP, first free port from 9080, every interface) is reachable "
              "from the network while the sweep runs. The jobs themselves open no port.",
              file=stream)


def _stage(table: str, out: str, todo: list[LineJob]) -> str:
    """Staging folder with plain names (yade-batch pastes table, script and executable paths
    unquoted into a shell command, and '$', '%', '@' in --log are placeholders): the table,
    links to the script, the wrapper and the logs; the lines' old logs removed. Its path."""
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
    return stage


def _batch_command(prefix: list[str], batch: str, stage: str, out: str, todo: list[LineJob], jobs: int,
                   chunks: list[list[LineJob]], size: int) -> tuple[list[str], str, dict[int, str]]:
    """yade-batch's command line, the words saying how the lines run, and each line's chunk
    (empty when every line runs in a process of its own); writes the chunk table to the
    staging folder and makes the chunk logs' folder (the old one removed)."""
    chunk_logs = os.path.join(out, LOGS, CHUNK_LOGS)
    shutil.rmtree(chunk_logs, ignore_errors=True)       # of an earlier invocation
    if not any(len(c) > 1 for c in chunks):
        cmd = prefix + [batch, "--jobs", str(jobs), "--log", f"{LOGS}/%.log", "--executable",
                        "./evac-python", "--lines", line_list([j.line.line for j in todo]),
                        "--disable-pynotify", "--plot-update", "0", "table", "evacuate.py"]
        return cmd, "one process each", {}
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
    return cmd, how, chunk_of


def _collect(out: str, pending: dict[int, LineJob], result: dict[int, str], crashed: dict[str, int],
             chunk_of: dict[int, str], stream) -> None:
    """Move the lines that ended from ``pending`` to ``result`` (complete, or its failure),
    noting in ``crashed`` a chunk's process that ended before its lines did."""
    chunk_logs = os.path.join(out, LOGS, CHUNK_LOGS)
    for ln, j in list(pending.items()):
        d = os.path.join(out, j.line.name)
        st = run_state(d, j)
        if st == "complete":
            result[ln] = "complete"
        else:
            log = os.path.join(out, LOGS, f"{ln}.log")
            if log_ended(log) is not None:
                st = run_state(d, j)        # run.json is written before the log ends
                result[ln] = st if st not in ("missing",) else "error"
            elif ln in chunk_of:
                # a chunk's process that ended before this line did (a crash)
                c = chunk_of[ln]
                ended = log_ended(os.path.join(chunk_logs, f"{c}.log"))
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


def _watch(proc: subprocess.Popen, out: str, batch_log: str, pending: dict[int, LineJob],
           result: dict[int, str], crashed: dict[str, int], chunk_of: dict[int, str], stream,
           t0: float, poll: float, exit_grace: float) -> tuple[int | None, bool]:
    """Follow yade-batch until it exits, printing progress; stop it when it reports a dead
    job thread or outlives its jobs by ``exit_grace`` s. Returns (exit status, stopped)."""
    last, last_t, t_all_done = None, 0.0, None
    while True:
        rc = proc.poll()
        _collect(out, pending, result, crashed, chunk_of, stream)
        now = time.time()
        n_ok = sum(v == "complete" for v in result.values())
        n_bad = len(result) - n_ok
        state = (n_ok, n_bad)
        if state != last or (stream.isatty() and now - last_t >= 1) or now - last_t >= 60:
            el = now - t0
            eta = el / len(result) * len(pending) if result else float("nan")
            end = "\r" if stream.isatty() else "\n"
            print(f"sweep: {n_ok} done, {n_bad} failed, {len(pending)} remaining; "
                  f"{hms(el)} elapsed, ~{hms(eta)} left   ", end=end, file=stream, flush=True)
            last, last_t = state, now
        if rc is not None:
            return rc, False
        if _batch_crashed(batch_log):
            print("\nsweep: yade-batch reported an exception in a job thread (it would "
                  "wait forever); stopping it", file=stream)
            _kill(proc)
            return proc.wait(), True
        if not pending:
            t_all_done = t_all_done or now
            if now - t_all_done > exit_grace:
                print(f"\nsweep: every job ended but yade-batch did not exit within "
                      f"{exit_grace:.0f} s; stopping it", file=stream)
                _kill(proc)
                return proc.wait(), True
        time.sleep(poll)


def _report_failures(out: str, todo: list[LineJob], bad: dict[int, str], crashed: dict[str, int],
                     chunk_of: dict[int, str], stream) -> None:
    """Each failed line with the tail of its log; each chunk that ended early with its lost lines."""
    chunk_logs = os.path.join(out, LOGS, CHUNK_LOGS)
    for ln, v in sorted(bad.items()):
        if v in ("interrupted", "not run"):
            continue
        j = next(x for x in todo if x.line.line == ln)
        log = os.path.join(out, LOGS, f"{ln}.log")
        print(f"sweep: FAILED line {ln} ({j.line.description}): {v}; log {log}:", file=stream)
        for t in tail(log):
            print(f"    {t}", file=stream)
    for c, status in sorted(crashed.items()):
        lost = [ln for ln, name in chunk_of.items() if name == c and bad.get(ln)]
        clog = os.path.join(chunk_logs, f"{c}.log")
        print(f"sweep: the process of {c} ended (exit status {status}) before lines "
              f"{line_list(lost)} finished; re-run the same command to run them; its log {clog}:",
              file=stream)
        for t in tail(clog):
            print(f"    {t}", file=stream)


def run_batch(table: str, out: str, jobs: int, all_jobs: list[LineJob], lock: int, stream,
              poll: float = 1.0, exit_grace: float = 60.0, chunk: int | None = None) -> int:
    """The yade-batch part of ``./run.sh sweep`` (table checked, sweep directory locked,
    ``lock`` its descriptor, which yade-batch and its jobs inherit): run the lines not
    complete yet, ``jobs`` at a time, up to ``chunk`` lines per job (None:
    :func:`.chunks.auto_chunk`), watch their run directories appear, write summary.csv and
    sweep.json, report failures. Returns 0 (every line complete), 1 (some failed or did
    not run), 2 (no yade-batch), 130 (interrupted)."""
    states, todo, n_done_before = plan_lines(out, all_jobs, stream)
    if not todo:
        return 0
    batch = shutil.which("yade-batch")
    if batch is None:
        print("error: yade-batch not found; install YADE (sudo apt-get install yade)", file=stream)
        return 2
    prefix, iso = isolation_prefix()
    _say_isolation(prefix, iso, stream)
    size = chunk or auto_chunk(len(todo), jobs)
    chunks = plan_chunks(todo, size)
    chunked = any(len(c) > 1 for c in chunks)
    stage = _stage(table, out, todo)
    cmd, how, chunk_of = _batch_command(prefix, batch, stage, out, todo, jobs, chunks, size)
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
    try:
        with sigterm_raises_stop(), open(batch_log, "w") as blog:
            proc = subprocess.Popen(cmd, cwd=stage, env=env, stdout=blog, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True, pass_fds=(lock,))
            try:
                rc, hung = _watch(proc, out, batch_log, pending, result, crashed, chunk_of, stream,
                                  t0, poll, exit_grace)
            except (KeyboardInterrupt, Stop):
                interrupted = True   # one line below, once yade-batch and its jobs are stopped
                _kill(proc)
                rc = proc.wait()
    finally:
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
    info = {"table": table, "out": out, "jobs": jobs, "started": started, "wall_s": wall,
            "lines": len(all_jobs), "skipped_complete": n_done_before, "ran": len(todo),
            "complete": n_ok, "not_complete": len(bad), "interrupted": interrupted,
            "chunk_size": size if chunked else 1, "processes": len(chunks) if chunked else len(todo),
            "chunks_ended_early": crashed,
            "yade_batch_rc": rc, "yade_batch_stopped": hung, "isolation": iso if prefix else f"none: {iso}",
            "command": cmd, "machine": machine.describe()}
    write_sweep_json(out, info)
    if interrupted:   # Ctrl-C: one line
        print(f"\nsweep: interrupted: {n_ok} of {len(todo)} lines run this time are complete ({n_done_before} "
              f"were before), {len(bad)} not finished; summary {path}; re-run the same command to resume",
              file=stream)
        return 130
    print(f"sweep: {n_ok} of {len(todo)} lines run this time are complete ({n_done_before} were "
          f"before), {len(bad)} not; wall {wall:.0f} s; summary {path}", file=stream)
    _report_failures(out, todo, bad, crashed, chunk_of, stream)
    if bad:
        return 1
    print(f"sweep: next: ./run.sh fig6 {out}", file=stream)
    return 0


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
