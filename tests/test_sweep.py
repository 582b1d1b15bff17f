"""Parameter tables and ./run.sh sweep (docs/sweep.md): checks before yade-batch starts, runs
through yade-batch equal ./run.sh simulate, failures reported, resume, no open port."""
import json
import math
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

from evac.model.strategies import POLICIES
from evac.workflows.sweep.command import DEFAULT_TABLE, run_sweep
from evac.workflows.sweep.jobs import build_job, expected_meta, load_jobs, run_state
from evac.workflows.sweep.table import (DEFAULT_SCENE, TableError, column_defaults, line_list,
                                        load_table, read_table)
from evac.workflows.sweep.yade_batch import WRAPPER, isolation_prefix
from _procnet import listening

from conftest import ROOT, RUN_SH, SMALL


def write(path, text):
    path.write_text(text)
    return str(path)


# ------------------------------------------------------------------ the paper's table
@pytest.mark.yade
def test_threshold_table_is_the_papers_sweep():
    lines = [j.line for j in load_jobs(DEFAULT_TABLE)]   # also checks every scene and value
    assert len(lines) == 310
    conds = {}
    for tl in lines:
        v = tl.values
        assert v["scene"] == "scenes/crossroad.toml"
        conds.setdefault((v["policy"], v["threshold"]), []).append(v["seed"])
    assert len(conds) == 31
    assert sorted(t for p, t in conds if p == "B") == list(range(1, 31))
    assert conds[("A", math.inf)] == list(range(1, 11))
    assert all(seeds == list(range(1, 11)) for seeds in conds.values())   # same seeds everywhere
    assert len({tl.name for tl in lines}) == 310
    text = open(DEFAULT_TABLE).read()
    assert "./run.sh sweep yade_scripts/threshold_sweep.table --jobs 2" in text
    assert "--executable yade_scripts/evac-python" in text
    # the generator and the committed table agree
    sys.path.insert(0, os.path.join(ROOT, "yade_scripts"))
    try:
        import make_tables
    finally:
        sys.path.pop(0)
    assert make_tables.table_text() == text


@pytest.mark.yade
def test_calibrated_threshold_table_is_the_same_sweep_under_the_calibrated_preset():
    """Fig. 6 under the calibrated movement preset (docs/model.md §17): the paper's 310 lines,
    each with the column preset = 'calibrated', written by make_tables.py --preset."""
    path = os.path.join(ROOT, "yade_scripts", "threshold_sweep_calibrated.table")
    paper = [j.line for j in load_jobs(DEFAULT_TABLE)]
    jobs = load_jobs(path)
    assert [j.line.description for j in jobs] == [tl.description for tl in paper]
    assert all(j.line.values["preset"] == "calibrated" for j in jobs)
    assert {j.line.values["seed"] for j in jobs} == set(range(1, 11))
    job = jobs[10 + 15 * 10 + 2]                          # B, T = 16, seed 3
    assert job.scene.model.preset == "calibrated" and job.run.threshold == 16.0
    assert job.scene.model.speed_rule == "headway"              # a value of calibrated.toml
    sys.path.insert(0, os.path.join(ROOT, "yade_scripts"))
    try:
        import make_tables
    finally:
        sys.path.pop(0)
    assert make_tables.table_text(preset="calibrated") == open(path).read()


@pytest.mark.yade
def test_a_line_becomes_the_run_of_simulate():
    lines = load_table(DEFAULT_TABLE)
    j = build_job(lines[10 + 15 * 10 + 2])                 # B, T = 16, seed 3
    assert j.line.description == "B_T16_s03"
    assert (j.run.policy, j.run.threshold, j.run.seed) == ("B", 16.0, 3)
    assert j.run.t_max == j.scene.t_max == 120.0 and j.run.dt == 0.01
    assert j.scene.count == 75 and j.precision == "double"


# ------------------------------------------------------------------ checks before any run
BAD = [
    ("description seed policy frobnicate\na 1 'A' 2\n", 1, "unknown column 'frobnicate'"),
    ("description seed policy\na 1 'A'\nb 1.5 'A'\n", 3, "'seed' needs an int"),
    ("description seed policy\na 1 'A'\nb 2 A\n", 3, "'A' does not evaluate (NameError"),
    ("description seed policy\na 1 'A'\nb 2 'A\n", 3, "does not evaluate (SyntaxError"),
    ("description seed threshold\na 1 16\nb 2 '16'\n", 3, "'threshold' needs a number"),
    ("description seed pseudo\na 1 1\n", 2, "'pseudo' needs True or False"),
    ("description scene seed\na 'scenes/crossroad.toml' 1\nb 'no/such.toml' 2\n", 3,
     "scene file 'no/such.toml' not found"),
    ("description seed policy\na 1 'A'\nb 2 'Z'\n", 3, f"'policy' must be one of {', '.join(POLICIES.names())}"),
    ("description seed radius\na 1 -0.2\n", 2, "'radius' must be > 0"),
    ("description seed dt\na 1 0.5\n", 2, "exceeds the stable explicit limit"),
    ("description seed precision\na 1 'octuple'\n", 2, "unknown precision 'octuple'"),
    ("description seed\na 1\nb *\n", 3, "'*' (the default) is broken"),
    ("description seed\na =\n", 2, "'=' on the first line"),
    ("description seed\na 1\nb 2 3\n", 3, "3 values for 2 columns"),
    ("description seed\na 1\na 2\n", 3, "already used by line 2"),
    ("description seed !EXEC\na 1 'yade'\n", 1, "'!EXEC' is refused"),
    ("description seed !NICE\na 1 5\n", 1, "crashes on batch controls"),
    ("description seed!\na 1\n", 1, "write 'seed'"),
    ("description seed\na 1\nb 2", 3, "no newline"),
    ("description seed policy\na 1 'A#B'\n", 2, "'#' inside a quoted value"),
]


@pytest.mark.parametrize("text, line, needle", BAD)
def test_broken_table_is_refused_naming_the_line(tmp_path, text, line, needle):
    t = write(tmp_path / "bad.table", text)
    with pytest.raises(TableError) as e:
        load_jobs(t)
    assert f"{t}:{line}: " in str(e.value) and needle in str(e.value), str(e.value)


def test_sweep_refuses_a_broken_table_before_yade_batch(tmp_path, capsys):
    t = write(tmp_path / "bad.table", f"description scene seed\na '{SMALL}' 1\nb 'nope.toml' 2\n")
    rc = run_sweep(t, str(tmp_path / "out"), jobs=2)
    err = capsys.readouterr().err
    assert rc == 2 and f"{t}:3: scene file 'nope.toml' not found" in err
    assert not (tmp_path / "out").exists()            # nothing started, nothing written


def test_table_read_like_yade_eq_and_synthesised_description(tmp_path):
    t = write(tmp_path / "t.table", "# a comment\n\nseed! policy threshold   # headings\n"
              "1 'A' inf\n\n2 'B' 4    # two\n= = 5\n")
    hl, heads, rows = read_table(t)
    assert hl == 3 and heads == ["seed", "policy", "threshold"] and sorted(rows) == [4, 6, 7]
    assert rows[7] == {"seed": "2", "policy": "'B'", "threshold": "5", "description": "seed=2__line=7__"}
    assert rows[4]["description"] == "seed=1" and rows[6]["description"] == "seed=2"
    lines = load_table(t)
    assert [tl.values["threshold"] for tl in lines] == [math.inf, 4, 5]
    assert [tl.name for tl in lines] == ["seed=1", "seed=2", "seed=2__line=7__"]


@pytest.mark.yade
def test_our_reader_agrees_with_yades(tmp_path):
    from evac.engine import yade_bridge
    t = write(tmp_path / "t.table", "# c\nseed! policy threshold friction_coefficient\n"
              "1 'A' inf 0.3\n\n2 'B' 4 =   # x\n= = 2*3 None\n")
    _, _, mine = read_table(t)
    assert yade_bridge.table_param_dict(t) == mine
    got = yade_bridge.read_params_from_table(column_defaults(), table_line=f"{t}:6")
    assert got["line"] == 6 and got["description"] == "seed=2__line=6__"
    assert sorted(got["given"]) == ["friction_coefficient", "policy", "seed", "threshold"]
    assert got["values"]["threshold"] == 6 and got["values"]["friction_coefficient"] is None
    assert got["values"]["scene"] == DEFAULT_SCENE and got["values"]["dt"] == 0.01
    with pytest.raises(NameError):      # YADE itself refuses an unknown column
        yade_bridge.read_params_from_table({"seed": 1}, table_line=f"{t}:3")


@pytest.mark.yade
def test_a_strategy_parameter_column_is_its_name_with_a_double_underscore(tmp_path):
    """docs/model.md §11: C.margin is the column C__margin (YADE's columns are keyword
    arguments); the old flat name sign_margin still works; compare's tables write it so."""
    from evac.engine import yade_bridge
    from evac.workflows.sweep.table import model_column, model_key
    assert (model_column("C.margin"), model_key("C__margin"), model_key("seed")) == ("C__margin", "C.margin", "seed")
    t = write(tmp_path / "t.table", "description policy seed C__margin sign_margin J__plan_every\n"
              "a 'C' 1 8.0 None None\nb 'C' 2 None 3.5 None\nc 'J' 3 None None 2.0\n")
    a, b, c = load_jobs(t)
    assert a.model_overrides == {"C.margin": 8.0} and b.model_overrides == {"sign_margin": 3.5}
    assert c.model_overrides == {"J.plan_every": 2.0}
    assert a.scene.model.sign_margin == 8.0 and b.scene.model.sign_margin == 3.5
    assert c.scene.model.plan_every == 2.0
    got = yade_bridge.read_params_from_table(column_defaults(), table_line=f"{t}:2")
    assert got["values"]["C__margin"] == 8.0


@pytest.mark.yade
def test_complete_run_directories_are_recognised(tmp_path):
    from evac.run.recorder import write_json
    t = write(tmp_path / "t.table", f"description scene policy threshold seed\n"
              f"a '{SMALL}' 'B' 3 1\nb = = = 2\n")
    a, b = [build_job(tl) for tl in load_table(t)]
    d = tmp_path / "a"
    assert run_state(str(d), a) == "missing"
    d.mkdir()
    meta = {"status": "completed", **expected_meta(a)}
    meta["scene_data"]["path"] = "/somewhere/else.toml"       # the path does not matter
    write_json(str(d / "run.json"), meta)
    assert run_state(str(d), a) == "complete"
    assert run_state(str(d), b) == "stale"                    # another seed
    write_json(str(d / "run.json"), {**meta, "status": "failed"})
    assert run_state(str(d), a) == "failed"


def test_line_list_for_yade_batch():
    assert line_list([9, 2, 3, 4, 6, 7]) == "2-4,6-7,9"
    assert line_list([5]) == "5"


def test_wrapper_sets_threads_and_python_like_run_sh(tmp_path):
    script = write(tmp_path / "s.py", "import json, os, sys\nprint(json.dumps({'omp': os.environ"
                   "['OMP_NUM_THREADS'], 'pp': os.environ['PYTHONPATH'], 'exe': sys.executable, "
                   "'argv': sys.argv[1:], 'nouser': os.environ.get('PYTHONNOUSERSITE')}))\n")
    p = subprocess.run([WRAPPER, "--threads=3", "--nice=10", "-x", script, "x"],
                       capture_output=True, text=True, timeout=60, env={**os.environ, "PYTHONPATH": "/bad"})
    assert p.returncode == 0, p.stderr
    got = json.loads(p.stdout)
    assert got == {"omp": "3", "pp": f"{ROOT}:/usr/lib/python3/dist-packages",
                   "exe": "/usr/bin/python3", "argv": ["x"], "nouser": "1"}
    p = subprocess.run([WRAPPER, "--threads=1", "--frobnicate", script], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and "unsupported option '--frobnicate'" in p.stderr


# ------------------------------------------------------------------ real sweeps
def _procs_with_env(needle: bytes) -> list[int]:
    out = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            with open(f"/proc/{pid}/environ", "rb") as f:
                if needle in f.read():
                    out.append(int(pid))
        except OSError:
            pass
    return out


def _listening_ports(pid: int) -> set[int]:
    """TCP ports on which process ``pid`` owns a LISTEN socket (in its network namespace)."""
    return {port for _, port in listening(pid)}


def _read(path, name):
    with open(os.path.join(path, name)) as f:
        return f.read()


def _sweep(table, out, jobs=2, **kw):
    return subprocess.Popen([RUN_SH, "sweep", table, "--jobs", str(jobs), "--out", out],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


@pytest.mark.slow   # over 25 s (./run.sh test --all runs it)
@pytest.mark.yade
def test_sweep_through_yade_batch_equals_simulate_reports_failures_opens_no_port(tmp_path):
    """Three good lines and one whose job fails (its run directory cannot be made)."""
    t = write(tmp_path / "four.table",
              "# three runs of the small crossroad, and one that fails\n"
              "description scene policy threshold seed friction_coefficient\n"
              f"a '{SMALL}' 'A' inf 1 None\n"
              "broken = = = 9 =\n"
              "b = 'B' 3 2 =\n"
              "c = 'B' 3 3 0.3\n")
    out = str(tmp_path / "sweep")
    os.makedirs(out)
    with open(os.path.join(out, "broken"), "w") as f:
        f.write("a file where the run directory should be\n")
    seen = {"jobs": {}, "batch": {}}
    isolated = bool(isolation_prefix()[0])
    my_ns = os.readlink("/proc/self/ns/net")
    needle = f"EVAC_SWEEP_DIR={out}\0".encode()
    proc = _sweep(t, out)
    while proc.poll() is None:                      # watch the processes while it runs
        for pid in _procs_with_env(needle):
            try:
                cmd = open(f"/proc/{pid}/cmdline", "rb").read().split(b"\0")
                maps = open(f"/proc/{pid}/maps").read()
                ns = os.readlink(f"/proc/{pid}/ns/net")
            except OSError:
                continue
            ports = _listening_ports(pid)
            if any(b"yade-batch" in c for c in cmd):
                seen["batch"].setdefault(pid, set()).update(ports)
                seen.setdefault("batch_ns", ns)
            elif b"/usr/bin/python3" in cmd[0] and "yade-double" in maps:   # a job, YADE loaded
                seen["jobs"].setdefault(pid, set()).update(ports)
        time.sleep(0.05)
    stdout, stderr = proc.communicate()
    assert proc.returncode == 1, stderr                         # one line failed ...
    assert "FAILED line 4 (broken): error" in stderr
    assert "exists and is not a directory" in stderr            # ... with its log quoted
    assert len(seen["jobs"]) >= 2, seen                         # jobs were seen with YADE loaded
    assert all(not p for p in seen["jobs"].values()), seen     # and none listened on a port
    assert any(p & set(range(9080, 11000)) for p in seen["batch"].values()), seen  # the check works
    if isolated:
        assert "private network namespace" in stderr and seen["batch_ns"] != my_ns
    # the others finished: three run directories, and the summary
    summary = pd.read_csv(os.path.join(out, "summary.csv"))
    assert list(summary["line"]) == [3, 4, 5, 6]
    assert list(summary["description"]) == ["a", "broken", "b", "c"]
    assert list(summary["status"]) == ["completed", "error", "completed", "completed"]
    assert summary.loc[1, "log"] == "logs/4.log" and math.isnan(summary.loc[1, "completion_time"])
    summary = summary.drop(index=1).reset_index(drop=True)
    assert list(summary["policy"]) == ["A", "B", "B"] and list(summary["seed"]) == [1, 2, 3]
    assert (summary["completion_time"] > 3).all() and (summary["evacuated"] == 20).all()
    assert summary.loc[1, "sign_switches"] > 0
    # same files as ./run.sh simulate with the same values
    args = {"a": ["--seed", "1", "--policy", "A"],
            "b": ["--seed", "2", "--policy", "B", "--threshold", "3"],
            "c": ["--seed", "3", "--policy", "B", "--threshold", "3", "--set", "friction_coefficient=0.3"]}
    sims = {k: subprocess.Popen([RUN_SH, "simulate", SMALL, "--out", str(tmp_path / f"sim_{k}"), *a],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE)
            for k, a in args.items()}
    for k, s in sims.items():
        assert s.wait(timeout=300) == 0, s.stderr.read()
        for name in ("agents.csv", "exits.csv", "signs.csv"):
            assert _read(tmp_path / f"sim_{k}", name) == _read(os.path.join(out, k), name), (k, name)
        line = json.loads(_read(os.path.join(out, k), "table_line.json"))
        assert line["table"] == t and line["description"] == k
    # a finished sweep costs nothing
    os.remove(os.path.join(out, "broken"))
    # (the same table without the failing line: every line is done)
    t2 = write(tmp_path / "three.table", open(t).read().replace("broken = = = 9 =", "# broken"))
    mtimes = [os.path.getmtime(os.path.join(out, k, "run.json")) for k in "abc"]
    p = subprocess.run([RUN_SH, "sweep", t2, "--out", out], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and "all 3 lines complete, nothing to run" in p.stderr, p.stderr
    assert mtimes == [os.path.getmtime(os.path.join(out, k, "run.json")) for k in "abc"]


@pytest.mark.slow   # over 25 s (./run.sh test --all runs it)
@pytest.mark.yade
def test_interrupted_sweep_resumes_with_only_the_rest(tmp_path):
    t = write(tmp_path / "four.table", "description scene seed\n"
              f"s1 '{SMALL}' 1\ns2 = 2\ns3 = 3\n")
    out = tmp_path / "sweep"
    proc = _sweep(t, str(out), jobs=1)
    first = out / "s1" / "run.json"
    deadline = time.time() + 300
    while not first.exists() and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    assert first.exists()
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "re-run the same command to resume" in err
    assert len([ln for ln in err.splitlines() if ln.startswith("sweep: interrupted") or "re-run" in ln]) == 1, err
    done = [d for d in ("s1", "s2", "s3") if (out / d / "run.json").exists()]
    assert "s1" in done and len(done) < 3
    time.sleep(0.5)
    assert not _procs_with_env(f"EVAC_SWEEP_DIR={out}\0".encode())   # no job left behind
    for d in ("s2", "s3"):
        if d not in done and (out / d).exists():                      # in flight: no result
            assert not (out / d / "run.json").exists()
    s = pd.read_csv(out / "summary.csv").set_index("description")
    assert s.loc["s1", "status"] == "completed" and s.loc["s3", "status"] in ("interrupted", "completed")
    m1 = first.stat().st_mtime
    p = subprocess.run([RUN_SH, "sweep", t, "--out", str(out), "--jobs", "2"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    assert f"{len(done)} of 3 lines already complete" in p.stderr
    assert f"{3 - len(done)} lines to run" in p.stderr
    assert first.stat().st_mtime == m1                               # not run again
    s = pd.read_csv(out / "summary.csv")
    assert list(s["status"]) == ["completed"] * 3
