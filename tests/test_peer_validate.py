"""./run.sh validate --peer (evac/workflows/peer_validate.py, peer/jupedsim_run.py): the peer's
scene has our population, its result becomes a run directory the same checks accept, a finished
peer run is not redone, and (with the peer's venv, slow) RiMEA 1 in JuPedSim."""
from __future__ import annotations

import dataclasses
import json
import os
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from evac.model.population import place_evacuees
from evac.model.scene import load_scene
from evac.model.streams import Streams
from evac.run import rundir
from evac.workflows import peer
from evac.workflows import peer_validate as PV
from evac.workflows import validate as VA
from postprocess import validation as V


def _test(name):
    return next(t for t in VA.TESTS if t.name == name)


def _job(name, seed=1, root="/tmp/unused"):
    return [j for j in VA.jobs_of(_test(name), seed, root) if j.run.seed == seed][0]


def test_peer_tests_are_marked():
    assert {t.name for t in VA.TESTS if t.peer} >= {"rimea01", "rimea06", "flow_width"}


@pytest.mark.parametrize("seed", [1, 4])
def test_peer_scene_has_our_population(seed):
    job = _job("rimea06", seed)
    scene = load_scene(job.scene_path)
    desc = PV.peer_input(scene, job.run.seed, job.run.t_max, job.run.trajectories_every)
    xy, v0 = place_evacuees(scene, Streams(seed))       # what evac.run.simulation places
    assert len(desc["agents"]["v0"]) == 20
    np.testing.assert_array_equal(np.asarray(desc["agents"]["xy"]), xy)
    np.testing.assert_array_equal(np.asarray(desc["agents"]["v0"]), v0)
    assert desc["model"]["radius"] == scene.model.radius
    assert desc["run"] == {"model": PV.PEER_MODEL, "t_max": 120.0, "trajectories_every": 0.1}
    # each exit's stage is the doorway strip outside its line: from the line to DOOR_DEPTH out
    for e, ex in zip(desc["exits"], scene.exits):
        p = np.asarray(e["polygon"]) - np.array([ex.x, ex.y])
        along_n = p @ np.asarray(ex.normal)
        assert along_n.min() == pytest.approx(0.0, abs=1e-12)
        assert along_n.max() == pytest.approx(PV.DOOR_DEPTH)
        assert np.abs(p @ np.array([-ex.normal[1], ex.normal[0]])).max() == pytest.approx(ex.width / 2)


def test_seeds_differ():
    scene = load_scene(_job("rimea06").scene_path)
    a = PV.peer_input(scene, 1, 120.0)["agents"]["xy"]
    b = PV.peer_input(scene, 2, 120.0)["agents"]["xy"]
    assert not np.allclose(a, b)


def _result(n, t_exit, status="completed", traj=(), lost=()):
    return {"status": status, "reason": "", "model": PV.PEER_MODEL, "t_end": 1.0, "steps": 100, "dt": 0.01,
            "wall_s": 0.1, "versions": {"jupedsim": "fake"}, "lost": list(lost), "trajectories": list(traj),
            "agents": [{"exit": None if t is None else 0, "t_exit": t, "x_end": None if t is not None else 1.0,
                        "y_end": None if t is not None else 1.0} for t in t_exit]}


def _write(tmp_path, name, seed, result, sub="r"):
    job = _job(name, seed)
    scene = load_scene(job.scene_path)
    desc = PV.peer_input(scene, seed, job.run.t_max, job.run.trajectories_every)
    out = str(tmp_path / sub)
    PV.write_peer_run(out, scene, desc, result, "digest")
    return out, desc


def test_fake_rimea01_result_is_checked_as_ours(tmp_path):
    d, desc = _write(tmp_path, "rimea01", 1, _result(1, [30.1]))
    a = pd.read_csv(os.path.join(d, "agents.csv"))
    assert list(a.columns) == ["agent", "x0", "y0", "v0", "exit", "t_exit", "x_end", "y_end", "sign", "redirected"]
    assert a.loc[0, "x0"] == desc["agents"]["xy"][0][0] and a.loc[0, "v0"] == 1.33
    assert a.loc[0, "exit"] == "end"
    meta = rundir.read_run_json(d)
    assert meta["status"] == "completed" and meta["evacuated"] == 1 and meta["peer"]["input_sha256"] == "digest"
    assert V.check_rimea01([d]) == V.Verdict("30.10 s", True, "")
    slow, _ = _write(tmp_path, "rimea01", 1, _result(1, [35.0]), "slow")
    assert V.check_rimea01([slow]).passed is False
    stuck, _ = _write(tmp_path, "rimea01", 1, _result(1, [None], status="timeout"), "stuck")
    v = V.check_rimea01([stuck])
    assert v.passed is False and "not every run" in v.value
    assert rundir.read_run_json(stuck)["inside"] == 1


def test_fake_rimea06_result_is_checked_as_ours(tmp_path):
    inside = [[0.1 * k, i, 1.0 + 0.2 * i, 1.0] for k in range(3) for i in range(20)]
    d, _ = _write(tmp_path, "rimea06", 1, _result(20, [20.0 + i for i in range(20)], traj=inside))
    tr = pd.read_csv(os.path.join(d, "trajectories.csv"))
    assert list(tr.columns) == ["t", "agent", "x", "y", "vx", "vy", "target"] and len(tr) == 60
    assert set(tr["target"]) == {"end"}
    assert V.check_rimea06([d]) == V.Verdict("all out, 60 recorded centres inside", True, "")
    out, _ = _write(tmp_path, "rimea06", 1, _result(20, [20.0] * 20, traj=inside + [[0.3, 0, 6.0, 5.0]]), "out")
    assert V.check_rimea06([out]).passed is False
    lost = [{"agent": 3, "t": 0.5, "x": 6.0, "y": -0.01}]
    bad, _ = _write(tmp_path, "rimea06", 1, _result(20, [20.0] * 19 + [None], "failed", inside, lost), "lost")
    v = V.check_rimea06([bad])
    assert v.passed is False and v.value.startswith("a run ended failed")
    assert rundir.read_run_json(bad)["agents_lost"] == 1


def test_fake_flow_width_results_are_checked_as_ours(tmp_path):
    dirs = {}
    for w in (0.9, 1.3, 1.8, 2.4):
        job = next(j for j in VA.jobs_of(_test("flow_width"), 1, "/tmp/unused")
                   if j.name.startswith(f"flow_width.{w:g}."))
        scene = load_scene(job.scene_path)
        desc = PV.peer_input(scene, 1, job.run.t_max)
        n = len(desc["agents"]["v0"])
        t = [1.0 + i / (1.8 * w) for i in range(n)]          # 1.8 persons/(m s)
        out = str(tmp_path / f"w{w:g}")
        PV.write_peer_run(out, scene, desc, _result(n, t), "d")
        dirs[w] = [out]
    df = V.compute_flow_width(dirs)
    np.testing.assert_allclose(df["specific_flow"], 1.8, rtol=1e-9)
    assert V.check_flow_width(dirs).passed is True


def test_finished_peer_run_is_not_redone(tmp_path):
    job = dataclasses.replace(_job("rimea01"), out_dir=str(tmp_path / "rimea01.s01"))
    scene = load_scene(job.scene_path)
    desc = PV.peer_input(scene, 1, job.run.t_max, job.run.trajectories_every)
    digest = PV.input_digest(desc)
    PV.write_peer_run(job.out_dir, scene, desc, _result(1, [30.0]), digest)
    assert PV.is_done(job.out_dir, digest) and not PV.is_done(job.out_dir, "other")
    # the python does not exist: a run would fail, a finished one is skipped
    r = PV.run_peer_job(job, "/nonexistent/python")
    assert r == {"name": "rimea01.s01", "status": "completed", "reason": "", "skipped": True}
    other = PV.input_digest(PV.peer_input(scene, 2, job.run.t_max))
    assert other != digest


def test_peer_validate_imports_neither_jupedsim_nor_yade():
    import subprocess
    import sys
    code = ("import sys, evac.workflows.peer_validate; "
            "print(sorted(m for m in sys.modules if 'jupedsim' in m or 'yade' in m))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert p.stdout.strip() == "[]"


def _venv() -> str:
    for d in (peer.default_venv(),
              os.path.join(Path.home(), ".cache", "evac", f"peer-venv-jupedsim-{peer.PEER_VERSION}")):
        if os.path.isfile(os.path.join(d, "pyvenv.cfg")) and os.access(os.path.join(d, "bin", "python"), os.X_OK):
            return d
    pytest.skip("the peer's virtual environment is absent (./run.sh validate --peer makes it)")


@pytest.mark.slow
@pytest.mark.parametrize("model", PV.PEER_MODELS)
def test_rimea01_in_jupedsim(tmp_path, model):
    python = peer.ensure_venv(_venv())
    job = dataclasses.replace(_job("rimea01"), out_dir=str(tmp_path / model / "rimea01.s01"))
    r = PV.run_peer_job(job, python, model)
    assert r["status"] == "completed" and not r["skipped"]
    v = V.check_rimea01([job.out_dir])
    assert v.passed is True
    t = float(pd.read_csv(os.path.join(job.out_dir, "agents.csv"))["t_exit"].iloc[0])
    assert 26.0 <= t <= 34.0
    # 40 m from x0 at 1.33 m/s, plus what the model needs to reach its free speed
    x0 = rundir.read_table(job.out_dir, "agents.csv")["x0"].iloc[0]
    assert t >= (40.5 - x0) / 1.33 - 0.02
    meta = rundir.read_run_json(job.out_dir)
    assert meta["peer"]["model"] == model and meta["peer"]["versions"]["jupedsim"] == peer.PEER_VERSION
    assert json.load(open(os.path.join(job.out_dir, PV.INPUT_JSON)))["run"]["model"] == model
    assert PV.run_peer_job(job, python, model)["skipped"] is True


def test_a_peer_script_that_cannot_start_is_a_failed_run(tmp_path):
    job = dataclasses.replace(_job("rimea01"), out_dir=str(tmp_path / "rimea01.s01"))
    r = PV.run_peer_job(job, "/nonexistent/python")
    assert r["status"] == "failed" and "could not start" in r["reason"] and not r["skipped"]
    assert V.check_rimea01([job.out_dir]).passed is False
    meta = rundir.read_run_json(job.out_dir)
    assert meta["evacuated"] == 0 and not PV.is_done(job.out_dir, PV.input_digest(
        PV.peer_input(load_scene(job.scene_path), 1, job.run.t_max)))


def _validate(tmp_path, *extra):
    import subprocess
    from conftest import RUN_SH
    env = dict(os.environ, EVAC_CACHE_DIR=str(tmp_path / "cache"))
    return subprocess.run([RUN_SH, "validate", "--only", "rimea01", "--runs", str(tmp_path / "runs"),
                           "--doc", str(tmp_path / "validation.md"), "--figures", str(tmp_path / "figures"), *extra],
                          capture_output=True, text=True, env=env, timeout=600)


@pytest.mark.yade
def test_validate_peer_fails_clearly_without_a_venv(tmp_path):
    p = _validate(tmp_path, "--peer", "--peer-venv", "/proc/evac-peer-venv")
    assert p.returncode == 2
    assert "validate: error: --peer:" in p.stderr and "/proc/evac-peer-venv" in p.stderr
    assert not (tmp_path / "validation.md").exists() and not (tmp_path / "runs").exists()


@pytest.mark.yade
def test_validate_peer_adds_the_columns(tmp_path):
    """Our run and the peer's (hand-made, finished: nothing is simulated) give the table
    its JuPedSim columns; without --peer there are none."""
    venv = _venv()
    root = tmp_path / "runs"
    job = VA.jobs_of(_test("rimea01"), 1, str(root))[0]
    scene = load_scene(job.scene_path)
    desc = PV.peer_input(scene, 1, job.run.t_max, job.run.trajectories_every)
    PV.write_peer_run(job.out_dir, scene, desc, _result(1, [30.3]), "ours")        # stands for our run
    for model, t in zip(PV.PEER_MODELS, (30.08, 35.5)):
        d = PV.peer_input(scene, 1, job.run.t_max, job.run.trajectories_every, model)
        PV.write_peer_run(str(root / "peer" / model / job.name), scene, d, _result(1, [t]), PV.input_digest(d))
    p = _validate(tmp_path, "--peer", "--peer-venv", venv)
    assert p.returncode == 0, p.stderr
    doc = (tmp_path / "validation.md").read_text()
    side = doc.split("## Side by side with JuPedSim", 1)[1]
    header = next(ln for ln in side.splitlines() if ln.startswith("| test |"))
    assert header == ("| test | criterion | ours | JuPedSim 1.4.2, collision-free speed model | "
                      "JuPedSim 1.4.2, social force model |")
    row = next(ln for ln in side.splitlines() if ln.startswith("| RiMEA 1 |"))
    assert row.endswith("| 30.30 s (pass) | 30.08 s (pass) | 35.50 s (**fail**) |")
    assert "- **RiMEA 1, JuPedSim 1.4.2, social force model** (fail): outside [26, 34] s" in side
    assert "doorway 0.5 m deep outside the exit line" in doc and "--peer --only rimea01" in doc
    assert "(done before)" in p.stderr
    p = _validate(tmp_path)
    assert p.returncode == 0, p.stderr
    doc = (tmp_path / "validation.md").read_text()
    assert "JuPedSim" not in doc and "| 30.30 s | pass | `./run.sh validate --only rimea01` |" in doc


def test_counterflow_and_corner_run_in_three_peer_models():
    assert set(PV.COLUMN_LABELS) == set(PV.ALL_PEER_MODELS)
    for name in ("counterflow", "corner"):
        assert set(_test(name).peer_models) == set(PV.ALL_PEER_MODELS) and _test(name).peer
    assert "anticipation velocity model" in PV.setup_note(PV.ALL_PEER_MODELS)
    assert "anticipation velocity" not in PV.setup_note()


@pytest.mark.slow
@pytest.mark.parametrize("model", ["collision_free_speed", "social_force", "anticipation_velocity"])
def test_reduced_counterflow_in_jupedsim(tmp_path, model):
    """A 12 m corridor, 6 + 6 evacuees from opposite ends: in each of the peer's models
    everyone leaves by its group's assigned exit (not the nearest one at the start)."""
    from evac.model.params import RunParams
    from evac.workflows.trials import Job
    python = peer.ensure_venv(_venv())
    text = open(os.path.join(VA.VSCENES, "counterflow_1_2.toml")).read()
    text = (text.replace("x = [0.0, 38.0]", "x = [0.0, 12.0]").replace("at = [38.0, 1.5]", "at = [12.0, 1.5]")
            .replace("x = [0.5, 19.0]", "x = [0.5, 4.0]").replace("x = [19.0, 37.5]", "x = [8.0, 11.5]")
            .replace("count = 27", "count = 6").replace("t_max = 120.0", "t_max = 40.0"))
    (tmp_path / "cf.toml").write_text(text)
    job = Job("cf", str(tmp_path / "cf.toml"), RunParams(seed=1, t_max=40.0, trajectories_every=0.1),
              str(tmp_path / model / "counterflow.1_2.s01"))
    r = PV.run_peer_job(job, python, model)
    assert r["status"] == "completed", r
    a = rundir.read_table(job.out_dir, "agents.csv")
    assert list(a["exit"]) == ["east"] * 6 + ["west"] * 6
    from postprocess import validation_movement as M
    df = M.compute_counterflow({"1_2": [job.out_dir]}, area=(4.0, 8.0, 0.0, 3.0))
    assert df["samples"].iloc[0] > 0 and 0.0 <= df["phi"].iloc[0] <= 1.0


def test_anticipation_velocity_doorways_are_deeper():
    scene = load_scene(os.path.join(VA.VSCENES, "counterflow_0.toml"))
    for model, depth in (("collision_free_speed", 0.5), ("social_force", 0.5), ("anticipation_velocity", 1.0)):
        desc = PV.peer_input(scene, 1, 120.0, 0.0, model)
        assert desc["exit_depth"] == -depth
        for e, ex in zip(desc["exits"], scene.exits):
            along = (np.asarray(e["polygon"]) - np.array([ex.x, ex.y])) @ np.asarray(ex.normal)
            assert along.max() == pytest.approx(depth) and along.min() == pytest.approx(0.0, abs=1e-12)
