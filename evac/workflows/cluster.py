"""Parameter sweeps on a Dask distributed cluster: ``./run.sh sweep TABLE --scheduler ADDRESS``
(docs/sweep.md "On a Dask cluster").

Everything before the run is :func:`evac.workflows.sweep.command.run_sweep`'s: the table is
checked, the sweep directory locked; the lines already complete are skipped
(:func:`evac.workflows.sweep.summary.plan_lines`). The other lines are cut into chunks as for
yade-batch (:func:`evac.workflows.sweep.chunks.plan_chunks`, the cluster's worker threads
being the slots) and each chunk becomes one task. The task of one line (:func:`run_line`,
on a worker) runs exactly the command yade-batch runs for the line
(:func:`evac.workflows.sweep.yade_batch.job_command`: ``YADE_BATCH=table:LINE DISPLAY=
yade_scripts/evac-python --threads=N --nice=10 -x yade_scripts/evacuate.py``) in a private
temporary folder holding a copy of the table named ``table``, as ``./run.sh sweep`` stages
it for yade-batch; the task of several lines (:func:`run_chunk`) runs the same command for a
chunk table ``chunks`` beside it, whose job runs the lines one after the other
(:func:`evac.workflows.sweep.chunks.run_chunk`) and leaves one log per line. A line
therefore writes the same files, byte for byte, whichever way it runs. This module never
imports YADE, nor the sweep command (:mod:`evac.workflows.sweep.command` imports this one).

Files. The client writes a random sweep id to ``<sweep dir>/.cluster/id``. A worker that
reads that id at the same path shares the client's file system: its job writes the run
directory in place (holding the lock ``.cluster/<line>.lock`` while it runs). Any other
worker (every worker with ``--no-shared-fs``) lets the job write into the temporary folder
and sends the run directory's files back with the result; the client writes them into
place, run.json last. Either way the job's output comes back with the result, and the
client writes it to ``logs/<line>.log``, ended by a JOB SUMMARY block (exit status,
worker, mode, attempt, duration, command).

Faults.
- A worker that dies mid-task: the scheduler gives the task to another worker (up to
  ``distributed.scheduler.allowed-failures`` deaths, default 3; then the line is reported
  failed). The job's process gets SIGKILL when its worker dies (parent-death signal, via
  ``setpriv --pdeathsig``), and so does the child running a line of a chunk, so no line is
  written after it was given to another worker. A chunk's lines already complete in a
  shared sweep directory are skipped at once by the rerun.
- A job that fails (exit status not 0, or no complete run directory afterwards) is run
  once more (a line of a chunk alone); after ``ATTEMPTS`` failures the line is reported
  failed with its log (``logs/<line>.log``; the first attempt's in
  ``logs/<line>.try1.log``). Other lines go on.
- Interrupted (Ctrl-C, SIGTERM): the client cancels its tasks, kills the jobs of this
  sweep on every worker (:func:`stop_sweep`), writes the summary and returns 130. The same
  command resumes: lines complete on disk are not submitted again, and a job also exits
  at once for a line already complete (evacuate.py).
- A worker whose code differs from the client's (:func:`code_fingerprint`) refuses the
  task: a failed attempt, unless the client's own code now has the worker's fingerprint
  (the repository was edited during the sweep): then the client warns once and runs the
  remaining lines with the new code, as yade-batch would (silently). A run directory
  that comes back with other parameters than the line's (e.g. another scene file on that
  machine) counts as a failed attempt.

Security: a Dask scheduler runs any Python function sent to it, on every worker, as the
workers' user, for anyone who can connect to its port (there is no authentication unless
TLS with certificates is configured). ``local:N`` (:func:`start_local`) binds the
scheduler, the workers and their HTTP servers to 127.0.0.1 and makes the scheduler and
workers speak TLS only, with a key and self-signed certificate made in memory for this
sweep (``Security.temporary()``): a process of another user of the machine can reach the
ports but, without the certificate, cannot connect. For a cluster of one's own,
``--scheduler tls://HOST:PORT`` with the client's certificate files (:class:`TlsFiles`:
options, else Dask's configuration). The client itself listens on no port.
"""
from __future__ import annotations

import fcntl
import hashlib
import importlib
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import traceback
import uuid
from dataclasses import dataclass

from .. import columns as C
from ..paths import REPO
from .sweep import yade_batch
from .sweep.chunks import CHUNK_TABLE, auto_chunk, chunk_line, chunk_table_text, plan_chunks
from .sweep.jobs import LOGS, run_state
from .sweep.summary import plan_lines, write_summary, write_sweep_json
from .sweep.table import line_list
from .sweep.watch import JOB_SUMMARY, Stop, hms, in_main_thread, log_ended, sigterm_raises_stop, tail

LOCAL_PREFIX = "local:"
LOOPBACK = "127.0.0.1"
ATTEMPTS = 2                    # a line that fails this many times is reported failed
CLUSTER_DIR = ".cluster"        # in the sweep directory: the sweep id, per-line locks
ID_FILE = "id"
CONNECT_TIMEOUT_S = 20.0        # reaching the scheduler
WAIT_WORKERS_S = 60.0           # for a first worker
CALL_TIMEOUT_S = 20.0           # cancel / stop / close calls at the end
LOST_SCHEDULER_S = 60.0         # connection to the scheduler down this long: give up
MAX_RETURN_BYTES = 256 * 2**20  # a run directory sent back with its task, at most


class SchedulerError(ValueError):
    """A --scheduler value that is neither local:N nor a scheduler address."""


def parse_scheduler(text: str) -> tuple[str, object]:
    """``("local", N)`` for ``local:N``; ``("address", "tcp://HOST:PORT")`` for an address
    (``HOST:PORT`` means tcp; ``tls://`` is passed on). Raises SchedulerError."""
    t = (text or "").strip()
    if t == "local" or t.startswith(LOCAL_PREFIX):
        n = t[len(LOCAL_PREFIX):]
        if not n.isdigit() or int(n) < 1:
            raise SchedulerError(f"{text!r}: local:N needs a whole number of workers N >= 1, "
                                 "e.g. local:2")
        return "local", int(n)
    if not t:
        raise SchedulerError("empty address; give tcp://HOST:PORT, or local:N")
    proto, sep, rest = t.partition("://")
    if not sep:
        proto, rest = "tcp", t
    if proto not in ("tcp", "tls"):
        raise SchedulerError(f"{text!r}: protocol {proto!r} is not supported (tcp:// or tls://)")
    host, _, port = rest.rpartition(":")
    if not host.strip("[]") or not port.isdigit() or not 0 < int(port) < 65536:
        raise SchedulerError(f"{text!r} is not HOST:PORT (e.g. tcp://192.168.1.10:8786), nor "
                             "local:N")
    return "address", f"{proto}://{rest}"


# Dask's own configuration of a client's TLS files, as environment variables (docs/sweep.md)
TLS_ENV = {"ca_file": "DASK_DISTRIBUTED__COMM__TLS__CA_FILE",
           "cert": "DASK_DISTRIBUTED__COMM__TLS__CLIENT__CERT",
           "key": "DASK_DISTRIBUTED__COMM__TLS__CLIENT__KEY"}
_TLS_CONFIG = {"ca_file": "distributed.comm.tls.ca-file",
               "cert": "distributed.comm.tls.client.cert",
               "key": "distributed.comm.tls.client.key"}
_TLS_OPTION = {"ca_file": "--tls-ca-file", "cert": "--tls-cert", "key": "--tls-key"}


@dataclass(frozen=True)
class TlsFiles:
    """The client's TLS files for ``--scheduler tls://...`` (PEM paths; None: not given)."""

    ca_file: str | None = None     # the CA certificate the cluster's certificates are signed with
    cert: str | None = None        # this client's certificate
    key: str | None = None         # its private key (None: in the cert file)

    def given(self) -> bool:
        return any((self.ca_file, self.cert, self.key))


def tls_files(tls: TlsFiles | None) -> dict:
    """The client's TLS files: each option given, else Dask's configuration (its YAML files
    or :data:`TLS_ENV`); None where neither names one."""
    tls = tls or TlsFiles()
    try:
        import dask.config
        config = {k: dask.config.get(name, None) for k, name in _TLS_CONFIG.items()}
    except ImportError:
        config = {k: None for k in _TLS_CONFIG}
    return {k: getattr(tls, k) or config[k] for k in _TLS_CONFIG}


def check_tls(scheduler: str, tls: TlsFiles | None) -> dict | None:
    """The TLS files a --scheduler value needs (:func:`tls_files`), checked before anything
    runs: for tls://, a CA file and a certificate that can be read; for local:N (which
    makes its own) and tcp://, no --tls-* option. None for local:N and tcp://. Raises
    SchedulerError."""
    kind, where = parse_scheduler(scheduler)
    given = tls is not None and tls.given()
    if kind == "local":
        if given:
            raise SchedulerError("local:N makes its own TLS certificate for the sweep; the --tls-* "
                                 "options are for a tls:// scheduler address")
        return None
    if not where.startswith("tls://"):
        if given:
            raise SchedulerError(f"{where}: the --tls-* options need a tls:// scheduler address "
                                 f"(e.g. {where.replace('tcp://', 'tls://', 1)})")
        return None
    files = tls_files(tls)
    for k in ("ca_file", "cert"):
        if not files[k]:
            raise SchedulerError(f"{where} needs the client's TLS files: {_TLS_OPTION['ca_file']} "
                                 f"CA.pem {_TLS_OPTION['cert']} CERT.pem [{_TLS_OPTION['key']} "
                                 f"KEY.pem], or Dask's configuration ({', '.join(TLS_ENV.values())}); "
                                 f"{_TLS_OPTION[k]} is missing (docs/sweep.md, 'On a Dask cluster')")
    for k, path in files.items():
        if path and not os.access(path, os.R_OK):
            raise SchedulerError(f"{_TLS_OPTION[k]} {path}: cannot read the file")
    return files


def client_security(scheduler: str, tls: TlsFiles | None):
    """The ``distributed.Security`` of the client for a --scheduler address: TLS required,
    with the files of :func:`check_tls` for tls://; None (Dask's default) for tcp://."""
    files = check_tls(scheduler, tls)
    if files is None:
        return None
    from distributed.security import Security
    return Security(require_encryption=True, tls_ca_file=files["ca_file"],
                    tls_client_cert=files["cert"], tls_client_key=files["key"])


# ------------------------------------------------------------------ worker side
def code_files() -> list[str]:
    """The files a line's result depends on besides the table and scene: evac/**/*.py, the
    job script and its wrapper (of the repository this module was imported from)."""
    ev = os.path.join(REPO, "evac")
    return sorted(os.path.join(d, f) for d, _, files in os.walk(ev) for f in files
                  if f.endswith(".py")) + [yade_batch.EVACUATE_PY, yade_batch.WRAPPER]


def code_fingerprint() -> str:
    """A hash of :func:`code_files` (names relative to the repository, and contents)."""
    h = hashlib.sha256()
    for p in code_files():
        h.update(os.path.relpath(p, REPO).encode() + b"\0")
        with open(p, "rb") as f:
            h.update(f.read())
        h.update(b"\0")
    return h.hexdigest()[:16]


def probe() -> dict:
    """What the client checks on every worker before it submits anything."""
    return {"host": socket.gethostname(), "pid": os.getpid(), "repo": REPO,
            "fingerprint": code_fingerprint(), "python": sys.version.split()[0],
            "wrapper_ok": os.access(yade_batch.WRAPPER, os.X_OK),
            "death_signal": bool(_death_prefix()) or _libc() is not None}


_RUNNING: dict[str, set] = {}      # sweep id -> Popen of the jobs running in this process
_STOPPED: set[str] = set()         # sweep ids stopped here (stop_sweep)
_REG = threading.Lock()
_DEATH: list | None = None
_LIBC = None


def stop_sweep(sweep_id: str) -> int:
    """Kill the jobs this worker runs for ``sweep_id`` and refuse its later tasks (the
    client calls it on every worker when interrupted). Returns how many it killed."""
    with _REG:
        _STOPPED.add(sweep_id)
        procs = list(_RUNNING.get(sweep_id, ()))
    for p in procs:
        try:
            os.killpg(p.pid, signal.SIGKILL)      # its own session: pgid = pid
        except (ProcessLookupError, PermissionError):
            pass
    return len(procs)


def _death_prefix() -> list[str]:
    """``setpriv --pdeathsig KILL`` when it works here (util-linux), else []."""
    global _DEATH
    if _DEATH is None:
        _DEATH = []
        sp = shutil.which("setpriv")
        if sp:
            try:
                r = subprocess.run([sp, "--pdeathsig", "KILL", "true"], capture_output=True,
                                   timeout=20)
                if r.returncode == 0:
                    _DEATH = [sp, "--pdeathsig", "KILL"]
            except (OSError, subprocess.TimeoutExpired):
                pass
    return _DEATH


def _libc():
    global _LIBC
    if _LIBC is None:
        try:
            import ctypes
            _LIBC = ctypes.CDLL(None, use_errno=True)
            _LIBC.prctl.restype = ctypes.c_int        # resolves the symbol now (AttributeError if none)
        except (OSError, AttributeError):
            _LIBC = False
    return _LIBC or None


def _set_pdeathsig():               # in the child, between fork and exec: no imports
    _LIBC.prctl(1, int(signal.SIGKILL))          # PR_SET_PDEATHSIG = 1


def _worker_address() -> str:
    try:
        from distributed import get_worker
        return get_worker().address
    except Exception:  # not in a worker (tests call run_line directly)
        return "-"


def _sees_sweep(out: str, sweep_id: str) -> bool:
    try:
        with open(os.path.join(out, CLUSTER_DIR, ID_FILE)) as f:
            return f.read().strip() == sweep_id
    except OSError:
        return False


def _line_lock(out: str, line: int, sweep_id: str, poll: float = 0.5) -> int | None:
    """Exclusive flock on <out>/.cluster/<line>.lock, waiting while another job of the same
    line holds it (e.g. one of a killed client). None if the sweep was stopped meanwhile."""
    fd = os.open(os.path.join(out, CLUSTER_DIR, f"{line}.lock"), os.O_RDWR | os.O_CREAT, 0o644)
    while True:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return fd
        except OSError:
            if sweep_id in _STOPPED:
                os.close(fd)
                return None
            time.sleep(poll)


def collect_files(run_dir: str, limit: int = MAX_RETURN_BYTES) -> dict[str, bytes]:
    """Every file under run_dir (relative path -> content), half-written temporaries
    excluded. Raises ValueError above ``limit`` bytes in total."""
    files, total = {}, 0
    for root, _dirs, names in os.walk(run_dir):
        for n in sorted(names):
            if ".tmp" in n:
                continue
            p = os.path.join(root, n)
            total += os.path.getsize(p)
            if total > limit:
                raise ValueError(f"the run directory is larger than {limit / 2**20:.0f} MiB, too "
                                 "large to send back with the task; use a shared file system")
            with open(p, "rb") as f:
                files[os.path.relpath(p, run_dir)] = f.read()
    return files


def install_files(run_dir: str, files: dict[str, bytes]) -> None:
    """Write a run directory sent back by a worker: each file atomically (temporary name,
    then rename), run.json last and only then (the directory is incomplete until it is)."""
    if os.path.exists(run_dir) and not os.path.isdir(run_dir):
        raise OSError(f"{run_dir} exists and is not a directory")
    os.makedirs(run_dir, exist_ok=True)
    marker = os.path.join(run_dir, C.RUN_JSON)
    if os.path.exists(marker):
        os.remove(marker)
    for rel in sorted(files, key=lambda r: r == C.RUN_JSON):
        if os.path.isabs(rel) or ".." in rel.split(os.sep):
            raise OSError(f"refused file name {rel!r} in a worker's result")
        p = os.path.join(run_dir, rel)
        os.makedirs(os.path.dirname(p), exist_ok=True)
        tmp = f"{p}.tmp{os.getpid()}"
        with open(tmp, "wb") as f:
            f.write(files[rel])
        os.replace(tmp, p)


def _run_job(sid: str, argv: list[str], env: dict, cwd: str, log_path: str,
             pass_fds: tuple = ()) -> int | None:
    """Run a job's process (its own session; it dies with this worker), output to
    ``log_path``. Its exit status; None when the sweep was stopped before it started."""
    prefix = _death_prefix()
    preexec = None if prefix or _libc() is None else _set_pdeathsig
    with open(log_path, "wb") as logf:
        with _REG:
            if sid in _STOPPED:
                return None
            proc = subprocess.Popen(prefix + argv, cwd=cwd, env=env, stdin=subprocess.DEVNULL,
                                    stdout=logf, stderr=subprocess.STDOUT,
                                    start_new_session=True, preexec_fn=preexec,
                                    pass_fds=pass_fds)
            _RUNNING.setdefault(sid, set()).add(proc)
        try:
            return proc.wait()
        finally:
            with _REG:
                _RUNNING[sid].discard(proc)


def _summary(spec: dict, res: dict, chunk: str = "") -> str:
    """The JOB SUMMARY (Dask task) block ending a line's log."""
    mode = {"shared": "run directory written in place",
            "returned": "run directory sent back with the result"}.get(res["mode"], "-")
    rc, reason = res["rc"], res["reason"]
    return (f"\n{JOB_SUMMARY} (Dask task) ================\n"
            f"id      : {res['description']}\n"
            f"status  : {-1 if rc is None else rc}" + (f" ({reason})" if reason else "") +
            f"\nworker  : {res['worker']} (host {res['host']}, pid {res['pid']})\n"
            f"mode    : {mode}\n"
            f"attempt : {spec['attempt']} of {ATTEMPTS}\n" +
            (f"chunk   : {chunk}\n" if chunk else "") +
            f"duration: {res['duration']:.2f} s\n"
            f"command : {res['command']}\n")


def run_line(spec: dict) -> dict:
    """The task: run one table line (``spec`` from the client) with yade-batch's command.

    Returns line, attempt, rc (the job's exit status; None when it did not run), reason,
    log (the job's output and a JOB SUMMARY block), worker, host, pid, mode ("shared": run
    directory written in place; "returned": its files are in ``files``), duration.
    """
    t0 = time.time()
    sid, line = spec["sweep_id"], int(spec["line"])
    res = {"line": line, "attempt": spec["attempt"], "rc": None, "reason": "", "log": "",
           "worker": _worker_address(), "host": socket.gethostname(), "pid": os.getpid(),
           "mode": None, "files": None, "duration": 0.0, "command": "", "fingerprint": None,
           "code_differs": False, "description": spec["description"]}

    def finish(rc, reason, log=""):
        res.update(rc=rc, reason=reason, duration=time.time() - t0)
        res["log"] = log + ("" if not log or log.endswith("\n") else "\n") + _summary(spec, res)
        return res

    if sid in _STOPPED:
        return finish(None, "the sweep was interrupted")
    fp = code_fingerprint()
    res["fingerprint"] = fp
    if fp != spec["fingerprint"]:
        res["code_differs"] = True
        return finish(None, _differs(fp, spec))
    shared = bool(spec["shared"]) and _sees_sweep(spec["out"], sid)
    res["mode"] = "shared" if shared else "returned"
    tmp = tempfile.mkdtemp(prefix="evac-task-")
    lock = None
    try:
        with open(os.path.join(tmp, "table"), "w") as f:
            f.write(spec["table_text"])
        root = spec["out"] if shared else os.path.join(tmp, "runs")
        if shared:
            lock = _line_lock(spec["out"], line, sid)
            if lock is None:
                return finish(None, "the sweep was interrupted")
        argv, extra = yade_batch.job_command("table", line, spec["threads"])
        env = {**os.environ, **extra, "EVAC_SWEEP_DIR": root, "EVAC_SWEEP_TABLE": spec["table"]}
        env.pop("EVAC_CHUNK_LOGS", None)
        res["command"] = " ".join([f"{k}={v}" for k, v in extra.items()] + argv)
        log_path = os.path.join(tmp, "job.log")
        rc = _run_job(sid, argv, env, tmp, log_path, () if lock is None else (lock,))
        if rc is None:
            return finish(None, "the sweep was interrupted")
        with open(log_path, "rb") as f:
            log = f.read().decode(errors="replace")
        if sid in _STOPPED:
            return finish(None, "the sweep was interrupted", log)
        reason = "" if rc == 0 else f"exit status {rc}"
        if not shared:
            d = os.path.join(root, spec["name"])
            if os.path.isdir(d):
                try:
                    res["files"] = collect_files(d)
                except ValueError as e:
                    rc, reason = rc or 1, str(e)
        return finish(rc, reason, log)
    finally:
        if lock is not None:
            os.close(lock)
        shutil.rmtree(tmp, ignore_errors=True)


def _differs(fp: str, spec: dict) -> str:
    return (f"the code on this worker (repository {REPO}, fingerprint {fp}) differs from the "
            f"client's (fingerprint {spec['fingerprint']}): install the same version of the "
            "repository on every machine")


def run_chunk(spec: dict) -> dict:
    """The task for several lines (``spec["lines"]``: line, name, description each): one
    job runs them one after the other, YADE imported once (evacuate.py with a chunk table:
    :func:`evac.workflows.sweep.chunks.run_chunk`). Returns {"lines": {line: a result as :func:`run_line`'s},
    "worker", "duration"}. A line the job did not finish (its process died) comes back
    with rc None; the lines it finished come back as they are."""
    t0 = time.time()
    sid = spec["sweep_id"]
    items = [dict(x) for x in spec["lines"]]
    worker, host = _worker_address(), socket.gethostname()
    out = {"lines": {}, "worker": worker, "duration": 0.0}
    per = {int(x["line"]): {"line": int(x["line"]), "attempt": spec["attempt"], "rc": None,
                            "reason": "", "log": "", "worker": worker, "host": host,
                            "pid": os.getpid(), "mode": None, "files": None, "duration": 0.0,
                            "command": "", "fingerprint": None, "code_differs": False,
                            "description": x["description"]} for x in items}
    lines = sorted(per)
    name_of = {int(x["line"]): x["name"] for x in items}
    what = f"lines {line_list(lines)}, run one after the other by one process"

    def finish_all(reason):
        for res in per.values():
            res.update(rc=None, reason=reason, duration=time.time() - t0)
            res["log"] = _summary(spec, res, what)
        out.update(lines=per, duration=time.time() - t0)
        return out

    if sid in _STOPPED:
        return finish_all("the sweep was interrupted")
    fp = code_fingerprint()
    for res in per.values():
        res["fingerprint"] = fp
    if fp != spec["fingerprint"]:
        for res in per.values():
            res["code_differs"] = True
        return finish_all(_differs(fp, spec))
    shared = bool(spec["shared"]) and _sees_sweep(spec["out"], sid)
    for res in per.values():
        res["mode"] = "shared" if shared else "returned"
    tmp = tempfile.mkdtemp(prefix="evac-task-")
    locks: list[int] = []
    try:
        with open(os.path.join(tmp, "table"), "w") as f:
            f.write(spec["table_text"])
        with open(os.path.join(tmp, CHUNK_TABLE), "w") as f:
            f.write(chunk_table_text([(lines, spec["threads"])]))
        root = spec["out"] if shared else os.path.join(tmp, "runs")
        logs = os.path.join(tmp, "logs")
        os.makedirs(logs)
        if shared:
            for ln in lines:
                fd = _line_lock(spec["out"], ln, sid)
                if fd is None:
                    return finish_all("the sweep was interrupted")
                locks.append(fd)
        argv, extra = yade_batch.job_command(CHUNK_TABLE, chunk_line(1), spec["threads"])
        env = {**os.environ, **extra, "EVAC_SWEEP_DIR": root, "EVAC_SWEEP_TABLE": spec["table"],
               "EVAC_CHUNK_LOGS": logs}
        command = " ".join([f"{k}={v}" for k, v in extra.items()] + argv)
        job_log = os.path.join(tmp, "job.log")
        rc = _run_job(sid, argv, env, tmp, job_log, tuple(locks))
        if rc is None:
            return finish_all("the sweep was interrupted")
        with open(job_log, "rb") as f:
            chunk_out = f.read().decode(errors="replace")
        if sid in _STOPPED:
            return finish_all("the sweep was interrupted")
        for k, ln in enumerate(lines, 1):
            res = per[ln]
            try:
                with open(os.path.join(logs, f"{ln}.log"), "rb") as f:
                    text = f.read().decode(errors="replace")
            except OSError:
                text = None
            status = log_ended(os.path.join(logs, f"{ln}.log")) if text is not None else None
            body = (text or "").split(f"\n{JOB_SUMMARY}", 1)[0]
            m = re.search(r"^duration:.*\(([0-9.]+) s\)", text or "", re.M)
            res["duration"] = float(m.group(1)) if m else 0.0
            res["command"] = f"{command} (line {k} of {len(lines)}: YADE_BATCH=table:{ln})"
            if status is None:
                res["rc"] = None
                res["reason"] = (f"the chunk's process ended (exit status {rc}) before this line "
                                 f"{'finished' if text is not None else 'started'}")
                body += f"\noutput of the chunk's process:\n{chunk_out}"
            else:
                res["rc"], res["reason"] = status, "" if status == 0 else f"exit status {status}"
                if not shared:
                    d = os.path.join(root, name_of[ln])
                    if os.path.isdir(d):
                        try:
                            res["files"] = collect_files(d)
                        except ValueError as e:
                            res["rc"], res["reason"] = status or 1, str(e)
            res["log"] = body + ("" if not body or body.endswith("\n") else "\n") + \
                _summary(spec, res, what)
        out.update(lines=per, duration=time.time() - t0)
        return out
    finally:
        for fd in locks:
            os.close(fd)
        shutil.rmtree(tmp, ignore_errors=True)


# ------------------------------------------------------------------ client side
def _bounded(fn, timeout: float = CALL_TIMEOUT_S):
    """fn() in a thread, at most ``timeout`` s (end-of-sweep calls to a cluster that may be
    gone must not hang the client). Returns fn's value or None."""
    box = []
    t = threading.Thread(target=lambda: box.append(fn()), daemon=True)
    t.start()
    t.join(timeout)
    return box[0] if box else None


def start_local(n: int):
    """A scheduler and ``n`` worker processes (one thread each) on 127.0.0.1 only, HTTP
    servers included (Dask's default for those is every interface), speaking TLS only with
    a key and self-signed certificate made in memory for this cluster
    (``distributed.Security.temporary()``, needs python3-cryptography): only a client
    holding ``cluster.security`` can connect. ``Client(cluster)`` takes it from there.

    Dask's HTTP servers (dashboards, /info, /json, metrics) speak plain HTTP, not TLS: they
    are turned off here. Dask starts the servers anyway (no option to skip them), so they
    listen on 127.0.0.1, a free port, with no route at all (every request is answered 404);
    the scheduler's dashboard is not started (``dashboard_address=None`` would bind 8787)."""
    import logging

    import dask
    from distributed import LocalCluster
    from distributed.security import Security
    security = Security.temporary()
    addr = f"{LOOPBACK}:0"
    # The worker processes ignore SIGINT (inherited): Ctrl-C in a terminal reaches the whole
    # process group, and the client, not each worker, stops the sweep and the cluster.
    old = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main_thread() else None
    no_http = {f"distributed.{k}.http.routes": [] for k in ("scheduler", "worker", "nanny")}
    try:
        with dask.config.set(no_http):   # the worker processes take the configuration along
            return LocalCluster(n_workers=n, threads_per_worker=1, processes=True, host=LOOPBACK,
                                scheduler_port=0, dashboard_address=addr,
                                scheduler_kwargs={"dashboard": False}, worker_dashboard_address=addr, protocol="tls://",
                                security=security, memory_limit=0, silence_logs=logging.ERROR)
    finally:
        if old is not None:
            signal.signal(signal.SIGINT, old)


class ClusterSweep:
    """One cluster run of a sweep's missing lines (client side)."""

    def __init__(self, table, out, scheduler, all_jobs, todo, states, n_done_before, stream,
                 shared_fs, poll, chunk=None, tls=None):
        self.table, self.out, self.scheduler = table, out, scheduler
        self.tls = tls                     # TlsFiles for a tls:// address
        self.chunk = chunk                 # lines per task; None: auto_chunk
        self.all_jobs, self.todo, self.states = all_jobs, todo, states
        self.n_done_before, self.stream, self.shared_fs, self.poll = (
            n_done_before, stream, shared_fs, poll)
        self.sweep_id = uuid.uuid4().hex
        self.cluster = self.client = None
        self.pending: dict = {}            # future -> (jobs of its lines, attempt)
        self.size = 1                      # lines per task at most
        self.seq = 0                       # tasks submitted (unique keys)
        self.code_changes: list[str] = []  # fingerprints the code changed to during the sweep
        self.result: dict[int, str] = {}   # line -> final state
        self.attempts: dict[int, int] = {}
        self.modes: dict[str, int] = {}
        self.workers_used: dict[str, int] = {}    # worker -> tasks it ran
        self.lines_used: dict[str, int] = {}      # worker -> lines it ran
        self.retried: list[int] = []
        self.reasons: dict[int, list[str]] = {}
        self.workers: dict = {}

    def say(self, msg, **kw):
        print(msg, file=self.stream, flush=True, **kw)

    # ---------------------------------------------------------------- set-up
    def connect(self) -> str | None:
        """Start or reach the cluster, check its workers; an error message, or None."""
        from distributed import Client
        kind, where = parse_scheduler(self.scheduler)
        if kind == "local":
            self.say(f"sweep: starting a local Dask cluster: scheduler and {where} workers on "
                     f"{LOOPBACK} only, TLS with a certificate made for this sweep")
            self.cluster = start_local(where)
            self.client = Client(self.cluster, set_as_default=False)   # with its security
        else:
            try:
                self.client = Client(where, timeout=CONNECT_TIMEOUT_S, set_as_default=False,
                                     security=client_security(self.scheduler, self.tls))
            except (OSError, TimeoutError) as e:
                tls = ("; over TLS the client's certificate (--tls-cert) must be signed by the CA "
                       "of the cluster's, and --tls-ca-file be that CA"
                       if where.startswith("tls://") else "")
                return (f"cannot reach the Dask scheduler at {where} within "
                        f"{CONNECT_TIMEOUT_S:.0f} s ({type(e).__name__}: {e}); start one "
                        f"(docs/sweep.md, 'On a Dask cluster') or use --scheduler local:N{tls}")
        self.address = self.client.scheduler.address
        try:
            self.client.wait_for_workers(1, timeout=WAIT_WORKERS_S)
        except (TimeoutError, OSError):
            return (f"the scheduler {self.address} has had no worker for {WAIT_WORKERS_S:.0f} s; "
                    "start workers (docs/sweep.md, 'On a Dask cluster')")
        infos = self.client.run(probe, on_error="return")
        mine = code_fingerprint()
        bad = []
        for addr, info in sorted(infos.items()):
            if isinstance(info, BaseException):
                bad.append(f"  {addr}: {type(info).__name__}: {info} (start the worker with "
                           f"PYTHONPATH=<the repository>, see docs/sweep.md)")
            elif info["fingerprint"] != mine:
                bad.append(f"  {addr} (host {info['host']}): its repository {info['repo']} has other "
                           f"code (fingerprint {info['fingerprint']}, here {mine}); install the same "
                           "version on every machine")
            elif not info["wrapper_ok"]:
                bad.append(f"  {addr}: {info['repo']}/yade_scripts/evac-python is not executable")
        if bad:
            return "these workers cannot run the sweep's lines:\n" + "\n".join(bad)
        self.workers = infos
        nthreads = self.client.nthreads()
        hosts = sorted({i["host"] for i in infos.values()})
        self.say(f"sweep: Dask scheduler {self.address}: {len(infos)} workers, "
                 f"{sum(nthreads.values())} threads, on {', '.join(hosts)}")
        return None

    # ---------------------------------------------------------------- tasks
    def submit(self, jobs, attempt: int) -> None:
        """One task for ``jobs`` (a LineJob, or a list of them: a chunk, one process)."""
        jobs = list(jobs) if isinstance(jobs, (list, tuple)) else [jobs]
        spec = {"sweep_id": self.sweep_id, "threads": jobs[0].line.threads,
                "table": self.table, "table_text": self.table_text, "out": self.out,
                "shared": self.shared_fs, "fingerprint": self.fingerprint, "attempt": attempt}
        self.seq += 1
        lines = [j.line.line for j in jobs]
        if len(jobs) == 1:
            j = jobs[0]
            spec.update(line=j.line.line, name=j.line.name, description=j.line.description)
            key = f"evac-line-{lines[0]}-try{attempt}-{self.seq}-{self.sweep_id[:12]}"
            fut = self.client.submit(run_line, spec, key=key, pure=False, retries=0)
        else:
            spec["lines"] = [{"line": j.line.line, "name": j.line.name,
                              "description": j.line.description} for j in jobs]
            key = (f"evac-lines-{lines[0]}-{lines[-1]}-try{attempt}-{self.seq}-"
                   f"{self.sweep_id[:12]}")
            fut = self.client.submit(run_chunk, spec, key=key, pure=False, retries=0)
        self.pending[fut] = (jobs, attempt)
        for ln in lines:
            self.attempts[ln] = attempt

    def n_pending(self) -> int:
        """Lines in the tasks not finished yet."""
        return sum(len(jobs) for jobs, _a in self.pending.values())

    def log_path(self, ln: int, attempt: int | None = None) -> str:
        return os.path.join(self.out, LOGS, f"{ln}.log" if attempt is None else
                            f"{ln}.try{attempt}.log")

    def write_log(self, ln: int, attempt: int, text: str) -> None:
        p = self.log_path(ln)
        if attempt > 1 and os.path.exists(p):
            os.replace(p, self.log_path(ln, attempt - 1))
        tmp = f"{p}.tmp{os.getpid()}"
        with open(tmp, "w") as f:
            f.write(text)
        os.replace(tmp, p)

    def outcomes(self, fut, jobs, attempt) -> list[tuple]:
        """(job, state, reason, final) for each line of a finished task (:meth:`outcome`)."""
        if len(jobs) == 1:
            return [(jobs[0], *self.outcome(fut, jobs[0], attempt))]
        failed = self.task_failed(fut, jobs, attempt)
        if failed is not None:
            return [(j, *failed) for j in jobs]
        res = fut.result()
        self.workers_used[res["worker"]] = self.workers_used.get(res["worker"], 0) + 1
        return [(j, *self.line_outcome(res["lines"][j.line.line], j, attempt)) for j in jobs]

    def task_failed(self, fut, jobs, attempt) -> tuple[str, str, bool] | None:
        """(state, reason, final) of a task that was cancelled or raised (its lines' logs
        written); None for a task that returned."""
        if fut.status == "cancelled":
            for j in jobs:
                self.write_log(j.line.line, attempt, "the task was cancelled by the cluster\n")
            return "error", "the task was cancelled by the cluster", False
        if fut.status == "error":
            exc = fut.exception()
            tb = "".join(traceback.format_exception(type(exc), exc, fut.traceback()))
            name = type(exc).__name__
            for j in jobs:
                self.write_log(j.line.line, attempt, f"the task raised {name} on the cluster:\n{tb}")
            if name == "KilledWorker":
                return "error", (f"its worker died during the task more than the scheduler's "
                                 f"allowed-failures times ({exc})"), True
            return "error", f"the task raised {name}: {exc}", False
        return None

    def outcome(self, fut, job, attempt) -> tuple[str, str, bool]:
        """(state, reason, final) of a finished one-line task; state 'complete' when done.
        Writes the log and, for a result that carries them, the run directory's files."""
        failed = self.task_failed(fut, [job], attempt)
        if failed is not None:
            return failed
        res = fut.result()
        self.workers_used[res["worker"]] = self.workers_used.get(res["worker"], 0) + 1
        return self.line_outcome(res, job, attempt)

    def line_outcome(self, res: dict, job, attempt) -> tuple[str, str, bool]:
        """(state, reason, final) of one line's result (a task's, or one line of a chunk's)."""
        ln = job.line.line
        run_dir = os.path.join(self.out, job.line.name)
        self.write_log(ln, attempt, res["log"])
        self.lines_used[res["worker"]] = self.lines_used.get(res["worker"], 0) + 1
        if res["mode"]:
            self.modes[res["mode"]] = self.modes.get(res["mode"], 0) + 1
        if res.get("code_differs"):
            now = code_fingerprint()
            if now == res["fingerprint"]:
                # the repository was edited during the sweep, here as on the worker: go on
                # with the new code (as yade-batch would, but say so), not a failed attempt
                if now != self.fingerprint:
                    self.say(f"\nsweep: WARNING: the repository's code changed during the sweep "
                             f"(fingerprint {self.fingerprint} -> {now}); the lines from now on "
                             "run with the new code")
                    self.fingerprint = now
                    self.code_changes.append(now)
                return "resubmit", res["reason"], False
        if res["rc"] is None:
            return "error", res["reason"], False
        if res["files"] is not None:
            try:
                install_files(run_dir, res["files"])
            except OSError as e:
                return "error", f"cannot write the run directory: {e}", False
        st = run_state(run_dir, job)
        if res["rc"] == 0 and st == "complete":
            return "complete", "", False
        if st == "stale":
            return "stale", ("the run directory holds a run of other parameters (does the scene "
                             f"file differ on {res['host']}?)"), False
        reason = res["reason"] or "the job ended without a complete run directory"
        return (st if st != "missing" else "error"), reason, False

    # ---------------------------------------------------------------- the run
    def run(self) -> int:
        stream, out = self.stream, self.out
        self.table_text = open(self.table).read()
        self.fingerprint = code_fingerprint()
        cdir = os.path.join(out, CLUSTER_DIR)
        os.makedirs(cdir, exist_ok=True)
        idp = os.path.join(cdir, ID_FILE)
        if self.shared_fs:
            with open(idp + ".tmp", "w") as f:
                f.write(self.sweep_id + "\n")
            os.replace(idp + ".tmp", idp)
        elif os.path.exists(idp):
            os.remove(idp)
        for j in self.todo:
            ln = j.line.line
            for p in [self.log_path(ln)] + [self.log_path(ln, a) for a in range(1, ATTEMPTS)]:
                if os.path.exists(p):
                    os.remove(p)
        t0 = time.time()
        started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
        interrupted = lost = False
        error = None
        try:
            with sigterm_raises_stop():
                try:
                    error = self.connect()
                except Exception as e:  # any failure to start or reach the cluster
                    error = f"the Dask cluster failed: {type(e).__name__}: {e}"
                if error is None:
                    slots = sum(self.client.nthreads().values())
                    self.size = self.chunk or auto_chunk(len(self.todo), slots)
                    chunks = plan_chunks(self.todo, self.size)
                    how = ("one task per line" if all(len(c) == 1 for c in chunks) else
                           f"{len(chunks)} tasks of up to {self.size} lines, one process each")
                    self.say(f"sweep: {len(self.todo)} lines to run as Dask tasks ({how}) -> {out}")
                    for c in chunks:
                        self.submit(c, 1)
                    lost = self.loop(t0)
        except (KeyboardInterrupt, Stop):
            interrupted = True   # one line below, once the tasks and this sweep's jobs are stopped
        finally:
            self.shutdown()
        if error is not None:
            self.say(f"error: {error}")
            return 2
        if stream.isatty():
            self.say("")
        wall = time.time() - t0
        for job in [j for jobs, _a in self.pending.values() for j in jobs]:
            ln = job.line.line
            st = run_state(os.path.join(out, job.line.name), job)
            self.result[ln] = "complete" if st == "complete" else (
                "interrupted" if interrupted else "not run")
        self.pending.clear()
        self.states.update(self.result)
        path = write_summary(self.all_jobs, out, self.states)
        n_ok = sum(v == "complete" for v in self.result.values())
        bad = {ln: v for ln, v in self.result.items() if v != "complete"}
        from ..run import machine
        info = {"table": self.table, "out": out, "scheduler": self.scheduler,
                "scheduler_address": getattr(self, "address", None), "started": started,
                "wall_s": wall, "lines": len(self.all_jobs),
                "skipped_complete": self.n_done_before, "ran": len(self.todo), "complete": n_ok,
                "not_complete": len(bad), "interrupted": interrupted, "lost_scheduler": lost,
                "retried_lines": sorted(set(self.retried)), "run_directories": self.modes,
                "code_changed_to": self.code_changes,
                "chunk_size": self.size, "tasks": self.seq,
                "tasks_per_worker": self.workers_used, "lines_per_worker": self.lines_used,
                "workers": {a: {k: i.get(k) for k in ("host", "pid", "repo", "fingerprint")}
                            for a, i in self.workers.items()},
                "command": "YADE_BATCH=table:LINE DISPLAY= " + " ".join(yade_batch.job_command("table", 0)[0]),
                "machine": machine.describe()}
        write_sweep_json(out, info)
        modes = ", ".join(f"{n} {m}" for m, n in sorted(self.modes.items())) or "none"
        if interrupted:   # Ctrl-C: one line
            self.say(f"\nsweep: interrupted: {n_ok} of {len(self.todo)} lines run this time are complete "
                     f"({self.n_done_before} were before), {len(bad)} not finished; summary {path}; re-run the "
                     "same command to resume")
            return 130
        self.say(f"sweep: {n_ok} of {len(self.todo)} lines run this time are complete "
                 f"({self.n_done_before} were before), {len(bad)} not; wall {wall:.0f} s; "
                 f"run directories: {modes}; summary {path}")
        for ln, v in sorted(bad.items()):
            if v in ("interrupted", "not run"):
                continue
            j = next(x for x in self.todo if x.line.line == ln)
            why = "; ".join(self.reasons.get(ln, [])) or v
            log = self.log_path(ln)
            self.say(f"sweep: FAILED line {ln} ({j.line.description}): {v} after "
                     f"{self.attempts.get(ln, 0)} attempts ({why}); log {log}:")
            for t in tail(log, stop_at=JOB_SUMMARY):
                self.say(f"    {t}")
        if bad:
            return 1
        self.say(f"sweep: next: ./run.sh fig6 {out}")
        return 0

    def loop(self, t0: float) -> bool:
        """Collect results until no task is pending; True if the scheduler was lost."""
        last, last_t, no_workers_since, down_since = None, 0.0, None, None
        tty = self.stream.isatty()
        while self.pending:
            done = [f for f in self.pending if f.done()]
            for f in done:
                jobs, attempt = self.pending.pop(f)
                results = self.outcomes(f, jobs, attempt)
                f.release()
                again = []
                for job, st, reason, final in results:
                    ln = job.line.line
                    if st == "complete":
                        self.result[ln] = "complete"
                        continue
                    if st == "resubmit":
                        again.append(job)
                        continue
                    self.reasons.setdefault(ln, []).append(f"attempt {attempt}: {reason}")
                    if final or attempt >= ATTEMPTS:
                        self.result[ln] = st
                        self.say(f"sweep: line {ln} ({job.line.description}) FAILED: {st} "
                                 f"({reason})")
                    else:
                        self.retried.append(ln)
                        self.say(f"sweep: line {ln} ({job.line.description}) attempt {attempt} "
                                 f"failed ({reason}); running it once more")
                        self.submit(job, attempt + 1)     # alone: it may be what broke its chunk
                if again:
                    self.submit(again, attempt)
            now = time.time()
            n_ok = sum(v == "complete" for v in self.result.values())
            n_bad = len(self.result) - n_ok
            n_workers = len((self.client.scheduler_info() or {}).get("workers", {}))
            state = (n_ok, n_bad, n_workers)
            if state != last or (tty and now - last_t >= 1) or now - last_t >= 60:
                el = now - t0
                left = self.n_pending()
                eta = el / len(self.result) * left if self.result else float("nan")
                self.say(f"sweep: {n_ok} done, {n_bad} failed, {left} remaining; "
                         f"{hms(el)} elapsed, ~{hms(eta)} left; {n_workers} workers   ",
                         end="\r" if tty else "\n")
                last, last_t = state, now
            if n_workers == 0 and self.pending:
                no_workers_since = no_workers_since or now
                if now - no_workers_since >= 60:
                    self.say("\nsweep: the cluster has had no worker for 60 s; waiting (start "
                             "workers, or Ctrl-C: the same command resumes later)")
                    no_workers_since = now
            else:
                no_workers_since = None
            if self.client.status != "running":
                down_since = down_since or now
                if now - down_since > LOST_SCHEDULER_S:
                    self.say(f"\nsweep: lost the connection to the scheduler for "
                             f"{LOST_SCHEDULER_S:.0f} s; stopping (re-run the command to resume)")
                    return True
            else:
                down_since = None
            if not done:
                time.sleep(self.poll)
        return False

    def shutdown(self) -> None:
        """Cancel what is left, kill this sweep's jobs on every worker, disconnect, and stop
        a local cluster; each step bounded in time."""
        c = self.client
        if c is not None:
            if self.pending:
                _bounded(lambda: c.cancel(list(self.pending), force=True))
            _bounded(lambda: c.run(stop_sweep, self.sweep_id, on_error="ignore"))
            _bounded(lambda: c.close(timeout=CALL_TIMEOUT_S))
        if self.cluster is not None:
            _bounded(lambda: self.cluster.close(timeout=CALL_TIMEOUT_S), CALL_TIMEOUT_S + 10)


def run_cluster(table: str, out: str, scheduler: str, all_jobs: list, stream,
                shared_fs: bool = True, poll: float = 0.2, chunk: int | None = None,
                tls: TlsFiles | None = None) -> int:
    """The cluster part of :func:`evac.workflows.sweep.command.run_sweep` (table checked,
    sweep directory locked): run the lines not complete yet as Dask tasks (up to ``chunk``
    lines per task; None: :func:`evac.workflows.sweep.chunks.auto_chunk` of the cluster's
    threads), write summary.csv and sweep.json, report failures. ``tls``: the client's
    files for a tls:// address. Exit codes as run_sweep's."""
    states, todo, n_done_before = plan_lines(out, all_jobs, stream)
    if not todo:
        return 0
    try:
        importlib.import_module("distributed")
    except ImportError:
        print("error: --scheduler needs Dask distributed from Debian: sudo apt-get install "
              "python3-distributed", file=stream)
        return 2
    if parse_scheduler(scheduler)[0] == "local":
        try:
            importlib.import_module("cryptography")   # Security.temporary() makes the certificate with it
        except ImportError:
            print("error: --scheduler local:N needs python3-cryptography for its TLS certificate: "
                  "sudo apt-get install python3-cryptography", file=stream)
            return 2
    return ClusterSweep(table, out, scheduler, all_jobs, todo, states, n_done_before, stream,
                        shared_fs, poll, chunk, tls).run()
