"""Many runs in parallel on this machine's cores (one process per run, YADE single-threaded).

Each job writes its own run directory; a job whose directory is already complete
(run.json with status completed/timeout) is skipped, so an interrupted batch resumes
where it stopped and a finished one costs nothing. Interrupting (Ctrl-C) stops the runs
in flight (their directories have no run.json and are redone next time) and ends with
one line: how many runs are finished and how to resume (:class:`Interrupted`). The
folder of the run directories is locked while the runs go on
(:func:`evac.run.rundir.locked`): a second command writing into it refuses at once.
"""
from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import os
import signal
import sys
import time
import traceback
from dataclasses import dataclass, field

from ..model.params import RunParams
from ..run.rundir import FAILED, Interrupted, is_complete, locked, read_run_json


@dataclass(frozen=True)
class Job:
    """One simulation: scene file, model overrides, run parameters, run directory."""

    name: str
    scene_path: str
    run: RunParams
    out_dir: str
    model_overrides: dict = field(default_factory=dict)
    precision: str = "double"


def run_job(job: Job) -> dict:
    """Run one job in this process; return a short summary (never raises for a failed run)."""
    from ..model.scene import load_scene
    from ..run.simulation import simulate
    try:
        scene = load_scene(job.scene_path, job.model_overrides)
        meta = simulate(scene, job.run, job.out_dir, precision=job.precision)
        return {"name": job.name, "status": meta["status"], "reason": meta["reason"],
                "completion_time": meta["completion_time"], "wall_s": meta["wall_s"]}
    except KeyboardInterrupt:
        raise
    except Exception as exc:  # a failed job is reported, the others go on
        os.makedirs(job.out_dir, exist_ok=True)
        with open(os.path.join(job.out_dir, "error.txt"), "w") as f:
            f.write(traceback.format_exc())
        return {"name": job.name, "status": FAILED, "reason": f"{type(exc).__name__}: {exc}",
                "completion_time": None, "wall_s": None}


def _summary_of_done(job: Job) -> dict:
    meta = read_run_json(job.out_dir) or {}
    return {"name": job.name, "status": meta["status"], "reason": meta.get("reason", ""),
            "completion_time": meta.get("completion_time"), "wall_s": meta.get("wall_s"), "skipped": True}


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)


def runs_folder(jobs: list[Job]) -> str:
    """The folder holding the jobs' run directories (their parents' common folder): the
    one :func:`run_jobs` locks."""
    return os.path.commonpath([os.path.dirname(os.path.abspath(j.out_dir)) for j in jobs])


def run_jobs(jobs: list[Job], workers: int | None = None, label: str = "runs",
             stream=None, lock: bool = True, folder: str | None = None) -> list[dict]:
    """Run jobs (skipping complete ones) on ``workers`` processes, showing progress.

    Holds the lock on ``folder`` (default :func:`runs_folder`) meanwhile (``lock=False``:
    the caller holds it); FolderBusy at once when another command writes runs there.
    Ctrl-C stops the runs in flight and raises :class:`Interrupted` saying how many runs
    are finished.
    """
    stream = sys.stderr if stream is None else stream
    if not jobs:
        return []
    folder = folder or runs_folder(jobs)
    with locked(folder, f"./run.sh {label}") if lock else contextlib.nullcontext():
        try:
            return _run_jobs(jobs, workers, label, stream)
        except KeyboardInterrupt:
            n_ok = sum(is_complete(j.out_dir) for j in jobs)
            raise Interrupted(f"{n_ok} of {len(jobs)} runs finished in {folder}; re-run the same "
                              "command to resume") from None


def _ignore_sigint() -> None:
    """In a worker process: Ctrl-C in a terminal reaches the whole process group; the
    parent alone handles it and stops the workers."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _run_jobs(jobs: list[Job], workers: int | None, label: str, stream) -> list[dict]:
    from ..engine.yade_bridge import loaded_precision
    todo = [j for j in jobs if not is_complete(j.out_dir)]
    results = {j.out_dir: _summary_of_done(j) for j in jobs if j not in todo}   # by folder: names repeat
    n_total, n_skip = len(jobs), len(jobs) - len(todo)
    if n_skip:
        print(f"{label}: {n_skip} of {n_total} already complete, skipped", file=stream)
    if not todo:
        return [results[j.out_dir] for j in jobs]
    workers = min(workers or default_workers(), len(todo))
    precisions = sorted({j.precision for j in todo})
    loaded = loaded_precision()
    # one YADE build per process: mixed builds, or another build than this process has
    # loaded, always run in worker processes grouped by build
    in_process = workers == 1 and len(precisions) == 1 and loaded in (None, precisions[0])
    t0 = time.perf_counter()
    done = failed = 0

    def report():
        el = time.perf_counter() - t0
        left = len(todo) - done
        eta = el / done * left / 1.0 if done else float("nan")
        end = "\r" if stream.isatty() else "\n"
        print(f"{label}: {done}/{len(todo)} done, {failed} failed, {left} remaining, "
              f"{el:.0f} s elapsed, ~{eta:.0f} s left", end=end, file=stream, flush=True)

    if in_process:
        for j in todo:
            results[j.out_dir] = r = run_job(j)
            done += 1
            failed += r["status"] == FAILED
            report()
    else:
        ctx = mp.get_context("spawn")  # fresh interpreters: YADE is never forked
        for prec in precisions:        # one pool per YADE build, one build after the other
            group = [j for j in todo if j.precision == prec]
            before = set(mp.active_children())
            pool = cf.ProcessPoolExecutor(max_workers=min(workers, len(group)), mp_context=ctx,
                                          initializer=_ignore_sigint)
            try:
                futs = {pool.submit(run_job, j): j for j in group}
                for fut in cf.as_completed(futs):
                    j = futs[fut]
                    try:
                        r = fut.result()
                    except Exception as exc:  # the worker process died
                        r = {"name": j.name, "status": FAILED, "reason": f"worker died: {exc}",
                             "completion_time": None, "wall_s": None}
                    results[j.out_dir] = r
                    done += 1
                    failed += r["status"] == FAILED
                    report()
            except BaseException:
                _stop_pool(pool, [p for p in mp.active_children() if p not in before])
                raise
            pool.shutdown()
    if stream.isatty():
        print(file=stream)
    for out_dir, r in results.items():
        if r["status"] == FAILED:
            print(f"{label}: FAILED {out_dir}: {r['reason']}", file=stream)
    return [results[j.out_dir] for j in jobs]


def _stop_pool(pool: cf.ProcessPoolExecutor, procs: list) -> None:
    """Cancel what has not started and end the pool's worker processes (``procs``) at once:
    the runs in flight are lost (no run.json), the finished ones stay."""
    pool.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(timeout=10)
        if p.is_alive():
            p.kill()
            p.join(timeout=10)
