"""Runs at the extremes (issue 5): time step at and beyond the stable limit, the densest
packing, one evacuee, uniform v0 at both bounds, thresholds 1 and 30, pseudo-forces off,
friction 0 and very large, double against long double. Each run completes or ends with the
status documented in docs/speed_accuracy.md; nobody leaves through a wall; the
bookkeeping adds up."""
import json
import math
import os
import subprocess
import warnings

import numpy as np
import pandas as pd
import pytest

from evac import columns as C
from evac.model.params import ParameterError, RunParams
from evac.model.population import capacity
from evac.model.scene import load_scene
from evac.model.stability import stable_dt

pytest.importorskip("evac.engine.yade_bridge")
from evac.model.guards import Guards  # noqa: E402
from evac.run.simulation import simulate  # noqa: E402

pytestmark = pytest.mark.yade
ROOT = os.path.dirname(os.path.dirname(__file__))
CROSSROAD = os.path.join(ROOT, "scenes", "crossroad.toml")
TS = os.path.join(ROOT, "tests", "scenes")
STUDY = os.path.join(ROOT, "scenes", "study")   # scenes of the study's guard measurements

# Long double against double, same run. Measured by ./run.sh study (docs/speed_accuracy.md,
# "Precision"): trajectories at most 7e-11 m apart over whole runs, every exit time identical
# (7 seeds, both scenes). Tolerances: 10x that distance; one step for a time (an exit
# crossing that falls within 1e-10 m of a step boundary could move by one step).
LD_TRAJ_TOL = 1e-9      # m
LD_TIME_TOL = 0.0105    # s: one step at dt = 0.01 s


def run(tmp_path, scene_path, model=None, **run_kw):
    scene = load_scene(scene_path, model)
    kw = {"t_max": scene.t_max, "trajectories_every": 0.2, **run_kw}
    rp = RunParams(**kw)
    out = str(tmp_path / "run")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # allow_unstable_dt warns
        meta = simulate(scene, rp, out)
    return scene, meta, out, Guards.last.summary()


def check_sane(scene, meta, out):
    """Bookkeeping adds up, exit times inside the run, nobody outside the walkable area."""
    agents = pd.read_csv(os.path.join(out, C.AGENTS_CSV), dtype={C.EXIT: str})
    exits = pd.read_csv(os.path.join(out, C.EXITS_CSV), dtype={C.EXIT: str})
    on_disk = json.loads(open(os.path.join(out, C.RUN_JSON)).read())
    assert on_disk["status"] == meta["status"] and on_disk["reason"] == meta["reason"]
    n = scene.count
    assert len(agents) == n == meta["n_evacuees"]
    out_ = agents[C.T_EXIT].notna()
    assert meta["evacuated"] + meta["inside"] == n
    assert out_.sum() == meta["evacuated"] == exits[C.EVACUATED].sum()
    assert (agents.loc[~out_, C.X_END].notna()).all()
    assert set(agents.loc[out_, C.EXIT]) <= set(scene.exit_names)
    assert (agents.loc[out_, C.T_EXIT] <= meta["t_end"] + 1e-9).all()
    tr = pd.read_csv(os.path.join(out, C.TRAJECTORIES_CSV))
    if meta["status"] != "failed":
        assert scene.inside(tr[[C.X, C.Y]].to_numpy()).all(), "a centre left the walkable area"
    return agents, tr


def test_dt_at_the_stable_limit_is_sane(tmp_path):
    lim = stable_dt(load_scene(CROSSROAD).model)["min"]
    scene, meta, out, g = run(tmp_path, CROSSROAD, seed=1, dt=lim)
    assert meta["status"] == "completed", meta["reason"]
    check_sane(scene, meta, out)
    assert g["max_speed"] < 1.5 * scene.model.v0_max
    assert 15.0 < meta["completion_time"] < 30.0


def test_dt_above_the_limit_is_refused():
    scene = load_scene(CROSSROAD)
    lim = stable_dt(scene.model)["min"]
    with pytest.raises(ParameterError, match="exceeds the stable explicit limit"):
        simulate(scene, RunParams(dt=1.05 * lim), None)


def test_blow_up_is_stopped_by_a_guard(tmp_path):
    """dt = 0.08 s (4.7x the limit, beyond the 0.046 s of a single contact): speeds grow
    until the speed guard stops the run within about a second; run directory valid. (Which
    guard fires first depends on the start: seed 5 is one whose speed guard does.)"""
    scene, meta, out, g = run(tmp_path, CROSSROAD, seed=5, dt=0.08, allow_unstable_dt=True)
    assert meta["status"] == "failed"
    assert meta["reason"].startswith("guard: speed") and "time step 0.08 s" in meta["reason"]
    assert meta["t_end"] < 3.0
    check_sane(scene, meta, out)


def test_dt_0_04_beyond_the_limit_still_runs(tmp_path):
    """The limit is conservative (six simultaneous contacts): dt = 0.04 s completes sanely."""
    scene, meta, out, g = run(tmp_path, CROSSROAD, seed=1, dt=0.04, allow_unstable_dt=True)
    assert meta["status"] == "completed", meta["reason"]
    check_sane(scene, meta, out)


def test_densest_packing_ends_with_a_documented_failure(tmp_path):
    """count = capacity (5 per m^2, touching discs): the one-sided pseudo-forces push the
    packed crowd backwards harder than the soft back wall holds; a centre goes into the
    wall within the first second and the guard stops the run (docs/speed_accuracy.md)."""
    path = os.path.join(STUDY, "dense_room.toml")
    sc = load_scene(path)
    assert sc.count == capacity(sc.spawns, sc.model.radius) == 60
    scene, meta, out, g = run(tmp_path, path, seed=1)
    assert meta["status"] == "failed"
    assert "outside the walkable area" in meta["reason"]
    assert meta["t_end"] < 1.0
    assert meta["early_mean_speed_along_e"]["mean_0_0.5s"] < -0.5   # pushed backwards
    check_sane(scene, meta, out)


def test_half_capacity_completes(tmp_path):
    scene, meta, out, g = run(tmp_path, os.path.join(STUDY, "dense_room_half.toml"), seed=1)
    assert meta["status"] == "completed", meta["reason"]
    check_sane(scene, meta, out)


def test_single_evacuee(tmp_path):
    scene, meta, out, g = run(tmp_path, os.path.join(TS, "straight.toml"), seed=1)
    assert meta["status"] == "completed" and meta["evacuated"] == 1
    check_sane(scene, meta, out)
    assert g["max_speed"] <= scene.model.v0_max + 1e-9


@pytest.mark.parametrize("v0", [0.8, 1.8])
def test_uniform_free_speed(tmp_path, v0):
    scene, meta, out, g = run(tmp_path, CROSSROAD, {"v0_min": v0, "v0_max": v0}, seed=1)
    assert meta["status"] == "completed", meta["reason"]
    agents, _ = check_sane(scene, meta, out)
    assert np.allclose(agents[C.V0], v0)
    # walking 3-10 m at v0 plus queueing: slower crowd, later completion
    assert {0.8: (20.0, 40.0), 1.8: (9.0, 20.0)}[v0][0] < meta["completion_time"] < \
        {0.8: (20.0, 40.0), 1.8: (9.0, 20.0)}[v0][1]
    # pushes by neighbours reach about 2.2 m/s (measured) even at v0 = 0.8 m/s: far below
    # the 5 m/s speed cap of the guards (max(4 v0_max, 5 m/s))
    assert g["max_speed"] < 2.5 and g["speed_cap"] == max(4 * v0, 5.0)


@pytest.mark.parametrize("threshold", [1.0, 30.0])
def test_sign_thresholds(tmp_path, threshold):
    scene, meta, out, g = run(tmp_path, CROSSROAD, seed=1, policy="B", threshold=threshold)
    assert meta["status"] == "completed", meta["reason"]
    check_sane(scene, meta, out)
    assert meta["threshold"] == threshold


def test_pseudo_forces_off(tmp_path):
    scene, meta, out, g = run(tmp_path, CROSSROAD, {"pseudo": False}, seed=1)
    assert meta["status"] == "completed", meta["reason"]
    check_sane(scene, meta, out)


def test_friction_zero(tmp_path):
    scene, meta, out, g = run(tmp_path, CROSSROAD, {"friction_coefficient": 0.0}, seed=1)
    assert meta["status"] == "completed", meta["reason"]
    check_sane(scene, meta, out)


@pytest.mark.slow
def test_friction_very_large_jams(tmp_path):
    """mu = 100 (no Coulomb limit in effect): tangential springs glue the crowd into arches
    at the exits (YADE_NOTES.md), the run times out with evacuees inside; still sane."""
    scene, meta, out, g = run(tmp_path, CROSSROAD, {"friction_coefficient": 100.0}, seed=1, t_max=30.0)
    assert meta["status"] == "timeout" and meta["inside"] > 0
    assert "still inside at t_max" in meta["reason"]
    check_sane(scene, meta, out)


def _ld_run(tmp_path, scene_path, seed):
    out = tmp_path / "ld"
    p = subprocess.run([os.path.join(ROOT, "run.sh"), "simulate", scene_path, "--out", str(out),
                        "--seed", str(seed), "--precision", "longdouble", "--trajectories", "0.2"],
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return str(out)


@pytest.mark.parametrize("scene_path", [
    os.path.join(STUDY, "dense_room_half.toml"),
    pytest.param(CROSSROAD, marks=pytest.mark.slow)])
def test_double_and_long_double_agree(tmp_path, scene_path):
    from evac.engine import yadeenv
    if "longdouble" not in yadeenv.available_precisions():
        pytest.skip("YADE's long double build is not installed")
    scene, meta, out, _ = run(tmp_path, scene_path, seed=2)
    ld = _ld_run(tmp_path, scene_path, 2)
    m2 = json.loads(open(os.path.join(ld, C.RUN_JSON)).read())
    assert m2["precision"] == "longdouble" and m2["digits10"] == 18
    assert meta["status"] == m2["status"] == "completed"
    assert abs(meta["completion_time"] - m2["completion_time"]) <= LD_TIME_TOL
    a1 = pd.read_csv(os.path.join(out, C.AGENTS_CSV))
    a2 = pd.read_csv(os.path.join(ld, C.AGENTS_CSV))
    assert (a1[C.EXIT] == a2[C.EXIT]).all()
    assert np.abs(a1[C.T_EXIT] - a2[C.T_EXIT]).max() <= LD_TIME_TOL
    assert abs(a1[C.T_EXIT].mean() - a2[C.T_EXIT].mean()) <= LD_TIME_TOL
    t1 = pd.read_csv(os.path.join(out, C.TRAJECTORIES_CSV))
    t2 = pd.read_csv(os.path.join(ld, C.TRAJECTORIES_CSV))
    j = t1.merge(t2, on=[C.T, C.AGENT])
    assert len(j) == len(t1) == len(t2)
    d = np.hypot(j["x_x"] - j["x_y"], j["y_x"] - j["y_y"])
    assert d.max() < LD_TRAJ_TOL
    assert d.max() > 0.0          # the builds really differ (not the same binary twice)
