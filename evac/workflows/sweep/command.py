"""The commands ``./run.sh sweep`` and ``./run.sh fig6`` (docs/sweep.md).

:func:`run_sweep` checks the whole table first (:func:`.jobs.load_jobs`), locks the sweep
directory (:func:`evac.run.rundir.try_lock`), and runs the missing lines with yade-batch
(:func:`.yade_batch.run_batch`) or, with ``--scheduler``, as tasks on a Dask cluster
(:func:`evac.workflows.cluster.run_cluster`). This is the only sweep module that imports
the cluster module; the cluster module imports the lower sweep modules, never this one.
"""
from __future__ import annotations

import os
import sys
import time

from ...paths import REPO
from ...run.rundir import try_lock
from .. import cluster
from .chunks import CHUNK_MAX, CHUNKS_PER_SLOT
from .jobs import LOGS, default_out, load_jobs
from .table import TableError
from .yade_batch import SCRIPTS, run_batch

DEFAULT_TABLE = os.path.join(SCRIPTS, "threshold_sweep.table")


def run_sweep(table: str | None = None, out: str | None = None, jobs: int = 2,
              check_only: bool = False, stream=None, poll: float = 1.0,
              exit_grace: float = 60.0, scheduler: str | None = None,
              shared_fs: bool = True, chunk: int | None = None,
              tls: cluster.TlsFiles | None = None) -> int:
    """``./run.sh sweep``: check the table, run its missing lines with yade-batch, report.

    With ``scheduler`` (an address ``tcp://host:port`` or ``tls://host:port``, or
    ``local:N``) the lines run as tasks on a Dask distributed cluster instead
    (:mod:`evac.workflows.cluster`; ``tls``: the client's certificate files for a tls://
    address); ``shared_fs=False`` makes every worker send its run directories back with
    the results. ``chunk``: lines per job (one process, YADE imported once:
    :func:`.chunks.run_chunk`); None: :func:`.chunks.auto_chunk`; 1: one process per line.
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
        all_jobs = load_jobs(table)
    except TableError as e:
        print(f"error: {e}", file=stream)
        return 2
    out = os.path.abspath(out or default_out(table))
    print(f"sweep: {table}: {len(all_jobs)} lines checked in {time.time() - t_check:.1f} s "
          f"(every value, scene and parameter)", file=stream)
    if scheduler is not None:
        try:
            cluster.parse_scheduler(scheduler)
            cluster.check_tls(scheduler, tls)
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
            return cluster.run_cluster(table, out, scheduler, all_jobs, stream,
                                       shared_fs=shared_fs, poll=min(poll, 0.2), chunk=chunk,
                                       tls=tls)
        return run_batch(table, out, jobs, all_jobs, lock, stream, poll, exit_grace, chunk)
    finally:
        os.close(lock)


# ------------------------------------------------------------------ command line
def cmd_sweep(args) -> int:
    if args.scheduler is not None and args.jobs is not None:
        print("error: --jobs is for yade-batch; with --scheduler the cluster's worker threads set "
              "how many lines run at a time (local:N starts N workers)", file=sys.stderr)
        return 2
    if args.no_shared_fs and args.scheduler is None:
        print("error: --no-shared-fs only applies with --scheduler", file=sys.stderr)
        return 2
    tls = cluster.TlsFiles(args.tls_ca_file, args.tls_cert, args.tls_key)
    if tls.given() and args.scheduler is None:
        print("error: --tls-ca-file, --tls-cert, --tls-key only apply with --scheduler tls://...",
              file=sys.stderr)
        return 2
    return run_sweep(args.table, args.out, 2 if args.jobs is None else args.jobs,
                     check_only=args.check, scheduler=args.scheduler,
                     shared_fs=not args.no_shared_fs, chunk=args.chunk, tls=tls)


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
                        "the scheduler's address (tls://HOST:PORT with the --tls-* files, or "
                        "tcp://HOST:PORT), or local:N to start a scheduler and N workers on "
                        "127.0.0.1, TLS with certificates made for the sweep (docs/sweep.md, "
                        "'On a Dask cluster')")
    s.add_argument("--no-shared-fs", action="store_true",
                   help="with --scheduler: workers write into their own temporary folders and send "
                        "each run directory back with the result (automatic for a worker that does "
                        "not see the sweep directory)")
    s.add_argument("--tls-ca-file", default=None, metavar="PEM",
                   help="with --scheduler tls://...: the CA certificate the cluster's certificates "
                        "are signed with (default: Dask's config, e.g. "
                        f"{cluster.TLS_ENV['ca_file']})")
    s.add_argument("--tls-cert", default=None, metavar="PEM",
                   help="with --scheduler tls://...: this client's certificate (default: "
                        f"{cluster.TLS_ENV['cert']})")
    s.add_argument("--tls-key", default=None, metavar="PEM",
                   help="with --scheduler tls://...: this client's private key, unless it is in "
                        f"the --tls-cert file (default: {cluster.TLS_ENV['key']})")
    s.set_defaults(func=cmd_sweep)
    s = sub.add_parser("fig6", help="the paper's Fig. 6 from a threshold sweep directory",
                       description="Completion time (mean ± std over seeds) against the sign "
                                   "threshold T, the static sign on the left, sign switches, "
                                   "and the best threshold with its uncertainty.")
    s.add_argument("sweep_dir", help="sweep directory (e.g. runs/threshold_sweep)")
    s.add_argument("--out", default=None,
                   help="folder for fig6.png, fig6_summary.csv, fig6_best.md (default: results/)")
    s.set_defaults(func=cmd_fig6)
