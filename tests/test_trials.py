"""Parallel runs: resume, failures reported, mixed YADE builds in separate processes."""
import dataclasses
import os
import signal
import subprocess
import time

import pytest

from _procnet import finish, ppid, state
from conftest import LSHAPE, RUN_SH, SMALL
from evac.model.params import RunParams
from evac.workflows.trials import Job, run_jobs

pytestmark = pytest.mark.yade


def test_results_follow_their_run_directory_when_names_repeat(tmp_path):
    """The report's variations hold jobs of the same name (A_seed01 ...) in different folders:
    each result is that folder's run (two finished runs here, so nothing runs)."""
    import json
    jobs = []
    for k, folder in enumerate(("reading_a", "reading_b")):
        d = tmp_path / folder / "A_seed01"
        d.mkdir(parents=True)
        (d / "run.json").write_text(json.dumps({"status": "completed", "completion_time": 10.0 + k}))
        jobs.append(Job("A_seed01", LSHAPE, RunParams(seed=1), str(d)))
    res = run_jobs(jobs, workers=1, label="t", folder=str(tmp_path))
    assert [r["completion_time"] for r in res] == [10.0, 11.0]
    assert all(r["skipped"] for r in res)


def test_resume_failure_and_mixed_precisions(tmp_path, capsys):
    run = RunParams(seed=1, t_max=2.0)
    jobs = [Job("d1", LSHAPE, run, str(tmp_path / "d1")),
            Job("d2", LSHAPE, dataclasses.replace(run, seed=2), str(tmp_path / "d2")),
            Job("ld", LSHAPE, run, str(tmp_path / "ld"), precision="longdouble"),
            Job("bad", LSHAPE, run, str(tmp_path / "bad"), model_overrides={"radius": -1.0})]
    res = {r["name"]: r for r in run_jobs(jobs, workers=2, label="t")}
    assert [res[n]["status"] for n in ("d1", "d2", "ld")] == ["timeout"] * 3
    assert res["bad"]["status"] == "failed" and "radius" in res["bad"]["reason"]
    assert (tmp_path / "bad" / "error.txt").exists()
    assert f"FAILED {tmp_path / 'bad'}:" in capsys.readouterr().err
    import json
    assert json.load(open(tmp_path / "ld" / "run.json"))["precision"] == "longdouble"
    # a second call redoes only the failed job
    res2 = {r["name"]: r for r in run_jobs(jobs, workers=2, label="t")}
    assert all(res2[n].get("skipped") for n in ("d1", "d2", "ld"))
    assert res2["bad"]["status"] == "failed" and not res2["bad"].get("skipped")


# ------------------------------------------------------------------ the commands built on run_jobs


def _table2(out, results, trials):
    return [RUN_SH, "table2", "--trials", str(trials), "--scene", SMALL, "--out", str(out),
            "--results", str(results)]


def _complete(out) -> list[str]:
    return sorted(d.name for d in out.iterdir() if (d / "run.json").exists()) if out.exists() else []


def _wait_first_run(proc, out, timeout=300.0) -> None:
    """Until the first run directory of ``out`` is complete (the runs are under way)."""
    deadline = time.time() + timeout
    while not _complete(out) and proc.poll() is None and time.time() < deadline:
        time.sleep(0.02)
    assert _complete(out) and proc.poll() is None, proc.poll()


def _children(pid: int) -> list[int]:
    return [int(p) for p in os.listdir("/proc") if p.isdigit() and ppid(int(p)) == pid]


@pytest.mark.slow   # over 25 s (./run.sh test --all runs it)
def test_ctrl_c_ends_with_one_line_and_the_same_command_resumes(tmp_path):
    """./run.sh table2 interrupted (SIGINT to its process group, as Ctrl-C in a terminal)
    once a run is done: exit 130, one line saying how many runs are finished and how to
    resume, no traceback, the worker processes gone; the same command then runs only the
    others."""
    out, results = tmp_path / "runs", tmp_path / "results"
    cmd = _table2(out, results, 3)                          # 6 runs, 2 at a time
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    _wait_first_run(proc, out)
    workers = _children(proc.pid)
    os.killpg(proc.pid, signal.SIGINT)                      # as Ctrl-C in a terminal: the group
    _, err = finish(proc, 120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err, err
    said = [ln for ln in err.splitlines() if ln.startswith("interrupted:")]
    done = _complete(out)
    assert said == [f"interrupted: {len(done)} of 6 runs finished in {out}; re-run the same "
                    "command to resume"], err
    assert 1 <= len(done) < 6, done
    assert not (results / "table2.csv").exists()            # nothing tabulated
    assert workers
    deadline = time.time() + 15
    while any(state(p) not in ("Z", "X") for p in workers) and time.time() < deadline:
        time.sleep(0.1)
    assert all(state(p) in ("Z", "X") for p in workers), workers   # no run left behind
    mtimes = {d: (out / d / "run.json").stat().st_mtime_ns for d in done}
    p = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert f"table2: {len(done)} of 6 already complete, skipped" in p.stderr
    assert _complete(out) == sorted(f"{a}_seed{s:02d}" for a in "AB" for s in (1, 2, 3))
    assert mtimes == {d: (out / d / "run.json").stat().st_mtime_ns for d in done}
    assert (results / "table2.csv").exists()


@pytest.mark.slow   # over 25 s (./run.sh test --all runs it)
def test_a_second_command_into_the_same_folder_is_refused_at_once(tmp_path):
    """Two ./run.sh table2 --out SAME: the second refuses (exit 2, the folder named) while
    the first runs; the first completes undisturbed."""
    out = tmp_path / "runs"
    # 40 runs: long enough (about 10 s with the compiled kernels) for the second command to
    # start while the first still runs
    first = subprocess.Popen(_table2(out, tmp_path / "results1", 20), stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        _wait_first_run(first, out)
        second = subprocess.run(_table2(out, tmp_path / "results2", 4), capture_output=True,
                                text=True, timeout=300)
    finally:
        _, err = finish(first, 600)
    assert second.returncode == 2, second.stderr          # (0 if the first ended before)
    assert f"error: {out} is in use by another command writing runs into it" in second.stderr
    assert "give ./run.sh table2 another output folder" in second.stderr
    assert not (tmp_path / "results2").exists()
    assert first.returncode == 0, err
    assert len(_complete(out)) == 40 and (tmp_path / "results1" / "table2.csv").exists()
