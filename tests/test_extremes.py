"""Runs at the extremes (docs/speed_accuracy.md, docs/model.md §9): time step at and beyond the
stable limit, the densest packing, one evacuee, uniform v0 at both bounds, thresholds 1 and 30, pseudo-forces off,
friction 0 and very large, double against long double. Each run completes or ends with the
status documented in docs/speed_accuracy.md; nobody leaves through a wall; the
bookkeeping adds up; each switch changes what it controls (the signs' switching, the force
terms, the tangential contact force read back from YADE)."""
import json
import os
import subprocess
import warnings

import numpy as np
import pandas as pd
import pytest

from evac import columns as C
from evac.model.behaviour import Behaviour
from evac.model.params import ParameterError, RunParams
from evac.model.population import capacity, place_evacuees
from evac.model.scene import load_scene
from evac.model.stability import stable_dt
from evac.model.streams import Streams

from evac.engine import yade_bridge
from evac.run.simulation import simulate

from conftest import CROSSROAD, ROOT, STUDY_SCENES as STUDY, TSCENES as TS

pytestmark = pytest.mark.yade

# Long double against double, same run. Measured by ./run.sh study (docs/speed_accuracy.md,
# "Precision"): trajectories at most 7e-11 m apart over whole runs, every exit time identical
# (7 seeds, both scenes). Tolerances: 10x that distance; one step for a time (an exit
# crossing that falls within 1e-10 m of a step boundary could move by one step).
LD_TRAJ_TOL = 1e-9      # m
LD_TIME_TOL = 0.0105    # s: one step at dt = 0.01 s


def run(tmp_path, scene_path, model=None, name="run", **run_kw):
    """One run into tmp_path/name: (scene, run.json content, run directory, guards' summary)."""
    scene = load_scene(scene_path, model)
    kw = {"t_max": scene.t_max, "trajectories_every": 0.2, **run_kw}
    rp = RunParams(**kw)
    out = str(tmp_path / name)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)   # allow_unstable_dt warns
        meta = simulate(scene, rp, out)
    return scene, meta, out, meta["guards"]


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


def _sign(meta):
    return meta["signs"]["signs"]["centre"]       # the crossroad's one sign


def test_sign_thresholds_1_and_30(tmp_path):
    """T = 1: route counts reach 10-13, far above T, so the sign switches and redirects
    evacuees (measured, seed 1: 30 switches, 25 redirected). T = 30: the counts never exceed
    it, so the sign always shows both and the run is the static sign's, file for file."""
    runs = {}
    for key, kw in (("T1", dict(policy="B", threshold=1.0)), ("T30", dict(policy="B", threshold=30.0)),
                    ("A", dict(policy="A"))):
        scene, meta, out, g = run(tmp_path, CROSSROAD, name=key, seed=1, **kw)
        assert meta["status"] == "completed", meta["reason"]
        check_sane(scene, meta, out)
        runs[key] = (meta, out)
    s1, s30 = _sign(runs["T1"][0]), _sign(runs["T30"][0])
    assert max(r["max"] for r in s1["routes"].values()) > 1
    assert s1["switches"] > 10 and s1["redirected"] > 10
    assert s1["steps_showing"]["1"] > 0 and s1["steps_showing"]["2"] > 0
    assert all(r["share_above_threshold"] > 0 for r in s1["routes"].values())
    assert max(r["max"] for r in s30["routes"].values()) <= 30
    assert s30["switches"] == 0 and s30["redirected"] == 0
    assert s30["steps_showing"]["both"] == runs["T30"][0]["signs"]["steps"]
    for name in (C.AGENTS_CSV, C.EXITS_CSV, C.TRAJECTORIES_CSV):
        a30 = open(os.path.join(runs["T30"][1], name), "rb").read()
        assert a30 == open(os.path.join(runs["A"][1], name), "rb").read(), name
        assert a30 != open(os.path.join(runs["T1"][1], name), "rb").read(), name
    assert runs["A"][0]["threshold"] is None          # policy A has no threshold


def _terms(model=None):
    scene = load_scene(CROSSROAD, model)
    xy0, v0 = place_evacuees(scene, Streams(1))
    b = Behaviour(scene, RunParams(seed=1), xy0, v0, np.random.default_rng(1))
    return [t.name for t in b.terms]


def test_pseudo_forces_off(tmp_path):
    """pseudo = false removes the pseudo-force terms (and with them their timing part and the
    neighbour search); the crowd then walks off at once (measured, seed 1: mean speed along e
    over the first 0.5 s 0.66 m/s against 0.12 m/s with pseudo-forces) and gets out sooner."""
    assert _terms() == ["thrust", "pseudo-forces"]
    assert _terms({"pseudo_walls": True}) == ["thrust", "pseudo-forces", "wall pseudo-forces"]
    assert _terms({"pseudo": False}) == ["thrust"]
    assert _terms({"pseudo": False, "pseudo_walls": True}) == ["thrust"]
    scene, meta, out, g = run(tmp_path, CROSSROAD, {"pseudo": False}, name="off", seed=1)
    assert meta["status"] == "completed", meta["reason"]
    check_sane(scene, meta, out)
    _, on, _, _ = run(tmp_path, CROSSROAD, name="on", seed=1)
    split_off, split_on = meta["hook_split_us_per_evacuee_step"], on["hook_split_us_per_evacuee_step"]
    assert "pseudo-forces" not in split_off and split_on["pseudo-forces"] > 0
    assert split_off["thrust"] > 0 and split_on["thrust"] > 0
    early_off = meta["early_mean_speed_along_e"]["mean_0_0.5s"]
    early_on = on["early_mean_speed_along_e"]["mean_0_0.5s"]
    assert early_off > 0.5 > 0.2 > early_on
    assert meta["completion_time"] < on["completion_time"]


def contact_readback(mu: float, steps: int = 800, every: int = 20) -> dict:
    """A crossroad run (seed 1, 8 s: queues at both exits) with friction coefficient ``mu``,
    reading YADE's contacts every ``every`` steps inside the hook (after the contact law,
    before the behaviour forces are added): the largest elastic shear force |F_s| of an
    interaction (i.phys.shearForce), the largest normal force, and the largest tangential
    part of an evacuee's total contact force (O.forces minus the sum of its interactions'
    normal forces: the elastic and the viscous shear together)."""
    scene = load_scene(CROSSROAD, {"friction_coefficient": mu})
    rp = RunParams(seed=1, t_max=scene.t_max)
    streams = Streams(rp.seed)
    xy0, v0 = place_evacuees(scene, streams)
    b = Behaviour(scene, rp, xy0, v0, streams.rng("compliance"))
    w = yade_bridge.World(scene.model, rp.dt, b.walls, xy0, scene.wall_thickness)
    seen = {"contacts": 0, "max_shear": 0.0, "max_normal": 0.0, "max_tangential": 0.0}

    def vec(v):
        return np.array([float(v[0]), float(v[1])])

    def hook(world):
        if world.iteration % every == 0:
            normal_sum = {}
            for i in world.O.interactions:
                if not i.isReal:
                    continue
                fn = vec(i.phys.normalForce)
                seen["contacts"] += 1
                seen["max_shear"] = max(seen["max_shear"], float(np.hypot(*vec(i.phys.shearForce))))
                seen["max_normal"] = max(seen["max_normal"], float(np.hypot(*fn)))
                normal_sum[i.id2] = normal_sum.get(i.id2, 0.0) + fn      # body 2 gets +F
                normal_sum[i.id1] = normal_sum.get(i.id1, 0.0) - fn
            for k in np.flatnonzero(world.alive):
                bid = int(world.ids[k])
                if bid in normal_sum:
                    rest = world.contact_forces(k) - normal_sum[bid]
                    seen["max_tangential"] = max(seen["max_tangential"], float(np.hypot(*rest)))
        return b(world)
    w.run(hook, steps)
    return seen


def test_friction_zero_leaves_no_tangential_contact_force():
    """mu = 0: YADE's contacts carry normal forces only, exactly (the Coulomb limit 0 scales
    the elastic shear to 0 and drops the viscous one); mu = 0.5 (the default): the same
    crowd's contacts carry shear (measured: up to 140 N elastic, 700 N in all)."""
    free = contact_readback(0.0)
    assert free["contacts"] > 100 and free["max_normal"] > 500.0
    assert free["max_shear"] == 0.0 and free["max_tangential"] == 0.0
    rough = contact_readback(0.5)
    assert rough["contacts"] > 100
    assert rough["max_shear"] > 50.0 and rough["max_tangential"] > 100.0


def test_friction_zero_run_is_sane(tmp_path):
    scene, meta, out, g = run(tmp_path, CROSSROAD, {"friction_coefficient": 0.0}, seed=1)
    assert meta["status"] == "completed", meta["reason"]
    check_sane(scene, meta, out)


@pytest.mark.slow
def test_friction_very_large_jams(tmp_path):
    """mu = 100 (no Coulomb limit in effect): tangential springs glue the crowd into arches
    at the exits (docs/yade_notes.md "Contact law"), the run times out with evacuees inside;
    still sane. (Whether an arch forms depends on the start: with seed 2 one does, with
    seed 1 the crowd still gets out, in 23.0 s against 18.2 s at mu = 0.5.)"""
    scene, meta, out, g = run(tmp_path, CROSSROAD, {"friction_coefficient": 100.0}, seed=2, t_max=30.0)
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
