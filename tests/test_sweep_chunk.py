"""Several table lines per job (./run.sh sweep --chunk K): the chunk table, the default
chunk size; with YADE: lines run in one process write the same files, byte for byte, as
lines run one process each; a failing line does not stop its chunk; resume per line; a
chunk whose process dies loses only its unfinished lines; no job listens on a port."""
import os
import signal
import subprocess
import time

import pandas as pd
import pytest

from evac import cli
from evac.run.rundir import read_run_json
from evac.workflows.sweep.chunks import (CHUNK_HEADINGS, CHUNK_MAX, CHUNKS_PER_SLOT, auto_chunk,
                                         chunk_line, chunk_table_text, is_chunk_table,
                                         plan_chunks, read_chunk)
from evac.workflows.sweep.jobs import build_job
from evac.workflows.sweep.table import TableError, line_list, load_table, parse_line_list, read_table
from evac.workflows.sweep.yade_batch import isolation_prefix
from _procnet import env_of, finish, listening, ppid, state

from conftest import ROOT, RUN_SH, SMALL
FILES = ("agents.csv", "exits.csv", "signs.csv", "trajectories.csv", "table_line.json")


def write(path, text):
    path.write_text(text)
    return str(path)


def _alive(pid: int) -> bool:
    return state(pid) not in ("Z", "X")


def _jobs(out) -> list[int]:
    """The Python processes of the sweep into ``out`` with YADE loaded, yade-batch aside:
    the chunks' processes and the children they fork."""
    pids = []
    for p in os.listdir("/proc"):
        if not p.isdigit() or int(p) == os.getpid():
            continue
        if env_of(int(p)).get("EVAC_SWEEP_DIR") != str(out):
            continue
        try:
            cmd = open(f"/proc/{p}/cmdline", "rb").read().split(b"\0")
            maps = open(f"/proc/{p}/maps").read()
        except OSError:
            continue
        if any(b"yade-batch" in c for c in cmd):
            continue
        if cmd and b"/usr/bin/python3" in cmd[0] and "yade-double" in maps:
            pids.append(int(p))
    return pids


def _sweep(table, out, *options):
    return subprocess.Popen([RUN_SH, "sweep", table, "--out", str(out), *options],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _same(a, b, names, files=FILES):
    for n in names:
        for f in files:
            with open(os.path.join(a, n, f), "rb") as x, open(os.path.join(b, n, f), "rb") as y:
                assert x.read() == y.read(), (n, f)


# ------------------------------------------------------------------ without YADE
def test_line_lists_round_trip():
    assert parse_line_list("2-4,6-7,9") == [2, 3, 4, 6, 7, 9]
    assert parse_line_list(line_list([12, 3, 4, 5, 20])) == [3, 4, 5, 12, 20]
    for bad in ("", "3-", "a", "3,,4", "-2"):
        with pytest.raises(ValueError, match="not a list of line numbers"):
            parse_line_list(bad)


def test_default_chunk_size():
    # about CHUNKS_PER_SLOT chunks per job slot, at most CHUNK_MAX lines, at least 1
    assert (CHUNKS_PER_SLOT, CHUNK_MAX) == (2, 10)
    assert auto_chunk(310, 2) == 10 and auto_chunk(40, 2) == 10
    assert auto_chunk(40, 4) == 5 and auto_chunk(15, 2) == 3
    assert auto_chunk(7, 2) == 1 and auto_chunk(6, 2) == 1 and auto_chunk(1, 8) == 1
    assert auto_chunk(100, 0) == 10                 # no slot known: as one slot


@pytest.mark.yade
def test_chunks_follow_the_table_and_split_at_other_threads(tmp_path):
    t = write(tmp_path / "t.table", "description scene seed !THREADS\n"
              f"a '{SMALL}' 1 1\nb = 2 1\nc = 3 1\nd = 4 2\ne = 5 2\nf = 6 1\ng = 7 1\n")
    jobs = [build_job(tl) for tl in load_table(t)]

    def lines(chunks):
        return [[j.line.line for j in c] for c in chunks]
    assert lines(plan_chunks(jobs, 2)) == [[2, 3], [4], [5, 6], [7, 8]]
    assert lines(plan_chunks(jobs, 10)) == [[2, 3, 4], [5, 6], [7, 8]]
    assert lines(plan_chunks(jobs, 1)) == [[n] for n in range(2, 9)]
    assert lines(plan_chunks(jobs[1:2] + jobs[5:], 3)) == [[3, 7, 8]]    # lines still to run
    with pytest.raises(ValueError, match=">= 1"):
        plan_chunks(jobs, 0)


def test_chunk_table_is_a_yade_table_naming_its_lines(tmp_path):
    text = chunk_table_text([([3, 4, 5, 9], 1), ([10], 2)])
    p = write(tmp_path / "chunks", text)
    _, heads, rows = read_table(p)                  # read as YADE reads it
    assert heads == list(CHUNK_HEADINGS)
    assert rows[chunk_line(1)] == {"description": "chunk001", "table": "'table'",
                                   "lines": "'3-5,9'", "!THREADS": "1"}
    assert read_chunk(f"{p}:{chunk_line(1)}") == ("chunk001", "table", [3, 4, 5, 9], 1)
    assert read_chunk(f"{p}:{chunk_line(2)}") == ("chunk002", "table", [10], 2)
    with pytest.raises(TableError, match="no such line in the chunk table"):
        read_chunk(f"{p}:9")
    assert is_chunk_table(p)
    param = write(tmp_path / "t.table", f"description scene seed\na '{SMALL}' 1\n")
    assert not is_chunk_table(param) and not is_chunk_table(str(tmp_path / "none"))
    broken = write(tmp_path / "broken", text.replace("'3-5,9'", "'3-x'"))
    with pytest.raises(TableError, match="broken chunk line"):
        read_chunk(f"{broken}:{chunk_line(1)}")


def test_chunk_size_is_checked(tmp_path, capsys):
    t = write(tmp_path / "t.table", f"description scene seed\na '{SMALL}' 1\n")
    out = tmp_path / "out"
    assert cli.main(["sweep", t, "--chunk", "0", "--out", str(out)]) == 2
    assert "--chunk must be >= 1" in capsys.readouterr().err
    assert not out.exists()


@pytest.mark.yade
def test_yade_reads_the_chunk_table_as_we_do(tmp_path):
    from evac.engine import yade_bridge
    p = write(tmp_path / "chunks", chunk_table_text([([3, 4, 5, 9], 1), ([10, 12], 2)]))
    assert yade_bridge.table_param_dict(p) == read_table(p)[2]


# ------------------------------------------------------------------ with YADE
FIVE = ("# three good lines, one whose run directory cannot be made, one unstable\n"
        "description scene policy threshold seed dt allow_unstable_dt trajectories_every\n"
        f"a '{SMALL}' 'B' 3 1 0.01 False 0.5\n"
        "broken = = = 2 = = =\n"
        "unstable = 'A' inf 4 0.15 True =\n"   # seed 4: the speed guard fires first
        "b = 'B' 3 4 0.01 False =\n"
        "c = 'A' inf 5 = = =\n")


@pytest.mark.slow   # over 25 s (./run.sh test --all runs it)
@pytest.mark.yade
def test_lines_in_one_process_equal_lines_one_process_each(tmp_path):
    """The five lines in one chunk (one job) against one process per line: the same files
    byte for byte (trajectories too); the failures stay with their lines."""
    t = write(tmp_path / "five.table", FIVE)
    single, chunked = tmp_path / "single", tmp_path / "chunked"
    for out in (single, chunked):
        out.mkdir()
        (out / "broken").write_text("a file where the run directory should be\n")
    p = subprocess.run([RUN_SH, "sweep", t, "--chunk", "1", "--jobs", "2", "--out", str(single)],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 1, p.stderr
    assert "one process each" in p.stderr
    seen: dict[int, set] = {}
    proc = _sweep(t, chunked, "--chunk", "5", "--jobs", "1")
    while proc.poll() is None:                        # watch the jobs while they run
        for pid in _jobs(chunked):
            seen.setdefault(pid, set()).update(listening(pid))
        time.sleep(0.05)
    _, err = finish(proc)
    assert proc.returncode == 1, err
    assert "5 lines to run, in 1 job of up to 5 lines" in err
    assert "FAILED line 4 (broken): error" in err and "exists and is not a directory" in err
    assert "FAILED line 5 (unstable): failed" in err
    assert len(seen) >= 2 and all(not ports for ports in seen.values()), seen   # no port
    for out in (single, chunked):
        s = pd.read_csv(out / "summary.csv")
        assert list(s["description"]) == ["a", "broken", "unstable", "b", "c"]
        assert list(s["status"]) == ["completed", "error", "failed", "completed", "completed"]
        assert (s.loc[[0, 3, 4], "evacuated"] == 20).all()
        assert list(s["log"]) == [f"logs/{n}.log" for n in range(3, 8)]
    # the same files, byte for byte: the guard-stopped run's too
    _same(single, chunked, ["a", "unstable", "b", "c"])
    assert (chunked / "a" / "trajectories.csv").stat().st_size > 1000
    # one process ran them all, each line in a child of its own, each with its own log
    chunk_log = (chunked / "logs" / "chunks" / "chunk001.log").read_text()
    assert "lines 3-7 of table, one after the other in process" in chunk_log
    assert "YADE (double) imported once" in chunk_log
    assert "kernels compiled once" in chunk_log        # docs/model.md §14, before the forks
    assert "3 of 5 lines ended with exit status 0; not: 4-5" in chunk_log
    parents, children = set(), set()
    for n in range(3, 8):
        log = (chunked / "logs" / f"{n}.log").read_text()
        assert log.count("JOB SUMMARY") == 1 and f"YADE_BATCH=table:{n} in process" in log
        tail = log.split("JOB SUMMARY", 1)[1]
        child, parent = tail.split("in process ", 1)[1].split(" (", 1)[0].split(", forked from ")
        children.add(int(child))
        parents.add(int(parent))
        assert f"status  : {1 if n in (4, 5) else 0} (" in tail
    assert len(parents) == 1 and len(children) == 5
    assert "exists and is not a directory" in (chunked / "logs" / "4.log").read_text()
    assert "guard: speed" in (chunked / "logs" / "5.log").read_text()
    assert read_run_json(str(chunked / "unstable"))["reason"].startswith("guard: speed")


@pytest.mark.slow   # over 25 s (./run.sh test --all runs it)
@pytest.mark.yade
def test_interrupted_chunk_keeps_its_finished_lines_and_resumes(tmp_path):
    t = write(tmp_path / "four.table", "description scene seed\n"
              f"s1 '{SMALL}' 1\ns2 = 2\ns3 = 3\ns4 = 4\n")
    out = tmp_path / "sweep"
    proc = _sweep(t, out, "--chunk", "4", "--jobs", "1")
    first = out / "s1" / "run.json"
    deadline = time.time() + 300
    while not first.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert first.exists()
    running = _jobs(out)
    os.killpg(proc.pid, signal.SIGINT)            # as Ctrl-C in a terminal: the process group
    _, err = finish(proc, 120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    assert err.strip().splitlines()[-1].endswith("re-run the same command to resume"), err
    time.sleep(0.5)
    assert running and not [p for p in running if _alive(p)]         # chunk and child gone
    done = [d for d in ("s1", "s2", "s3", "s4") if (out / d / "run.json").exists()]
    assert "s1" in done and len(done) < 4
    m1 = first.stat().st_mtime_ns
    p = subprocess.run([RUN_SH, "sweep", t, "--out", str(out), "--chunk", "4", "--jobs", "1"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert f"{len(done)} of 4 lines already complete" in p.stderr
    assert f"{4 - len(done)} lines to run" in p.stderr
    assert first.stat().st_mtime_ns == m1                            # not run again
    assert list(pd.read_csv(out / "summary.csv")["status"]) == ["completed"] * 4
    t0 = time.time()                                                 # finished: skipped
    p = subprocess.run([RUN_SH, "sweep", t, "--out", str(out), "--chunk", "4"],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and "all 4 lines complete, nothing to run" in p.stderr, p.stderr
    assert time.time() - t0 < 15 and first.stat().st_mtime_ns == m1


@pytest.mark.slow   # over 25 s (./run.sh test --all runs it)
@pytest.mark.yade
def test_a_chunk_whose_process_dies_loses_only_its_unfinished_lines(tmp_path):
    """The chunk's process killed while its second line runs: that line's child dies with
    it, the first line stays complete, the sweep names the unfinished lines; a re-run
    completes them."""
    t = write(tmp_path / "three.table", "description scene seed\n"
              f"s1 '{SMALL}' 1\ns2 = 2\ns3 = 3\n")
    out = tmp_path / "sweep"
    proc = _sweep(t, out, "--chunk", "3", "--jobs", "1")
    killed = None
    deadline = time.time() + 300
    while killed is None and proc.poll() is None and time.time() < deadline:
        if (out / "s1" / "run.json").exists():
            pids = _jobs(out)
            kids = [p for p in pids if ppid(p) in pids]
            if kids:
                parent = ppid(kids[0])
                os.kill(parent, signal.SIGKILL)
                killed = (parent, kids[0])
        time.sleep(0.02)
    _, err = finish(proc)
    assert killed is not None, err
    assert proc.returncode == 1, err
    time.sleep(0.5)
    assert not _alive(killed[1])                           # the line's child died with it
    s = pd.read_csv(out / "summary.csv").set_index("description")
    assert s.loc["s1", "status"] == "completed"
    lost = [d for d in ("s2", "s3") if s.loc[d, "status"] != "completed"]
    assert lost and s.loc["s3", "status"] in ("not run", "error", "completed")
    assert all(not (out / d / "run.json").exists() for d in lost)
    assert "the process of chunk001 ended (exit status" in err
    assert f"before lines {line_list([{'s2': 3, 's3': 4}[d] for d in lost])} finished" in err
    m1 = (out / "s1" / "run.json").stat().st_mtime_ns
    p = subprocess.run([RUN_SH, "sweep", t, "--out", str(out), "--chunk", "3", "--jobs", "1"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert f"{len(lost)} lines to run" in p.stderr
    assert (out / "s1" / "run.json").stat().st_mtime_ns == m1
    assert list(pd.read_csv(out / "summary.csv")["status"]) == ["completed"] * 3


@pytest.mark.yade
def test_plain_yade_batch_still_runs_one_line_per_job(tmp_path):
    """The documented command by hand (docs/sweep.md "How to run"): one job per line."""
    t = write(tmp_path / "two.table", f"description scene seed\np1 '{SMALL}' 1\np2 = 2\n")
    out = tmp_path / "plain"
    (out / "logs").mkdir(parents=True)
    prefix = isolation_prefix()[0]
    p = subprocess.run(prefix + ["yade-batch", "--jobs", "2", "--log", f"{out}/logs/%.log",
                                 "--executable", "yade_scripts/evac-python", t,
                                 "yade_scripts/evacuate.py"],
                       cwd=ROOT, env={**os.environ, "EVAC_SWEEP_DIR": str(out)},
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    jobs = [ln for ln in p.stdout.splitlines() if ln.startswith("   #")]
    assert len(jobs) == 2 and f"YADE_BATCH={t}:2 " in jobs[0] and f"YADE_BATCH={t}:3 " in jobs[1]
    for name, ln in (("p1", 2), ("p2", 3)):
        assert read_run_json(str(out / name))["status"] == "completed"
        log = (out / "logs" / f"{ln}.log").read_text()
        assert f"line {ln} ({name}): status completed, 20/20 out" in log
        assert "JOB SUMMARY ================" in log and "line of a chunk" not in log
