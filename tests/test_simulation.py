"""End-to-end runs through YADE: walk times, navigation, bookkeeping, determinism."""
import json
import os

import numpy as np
import pandas as pd
import pytest

from evac import columns as C
from evac.model.params import ParameterError, RunParams
from evac.model.scene import load_scene
from _procnet import listening

from evac.run.simulation import simulate

from conftest import SCENES, TSCENES

pytestmark = pytest.mark.yade


def read(run_dir):
    agents = pd.read_csv(os.path.join(run_dir, C.AGENTS_CSV), dtype={C.EXIT: str})
    exits = pd.read_csv(os.path.join(run_dir, C.EXITS_CSV), dtype={C.EXIT: str})
    with open(os.path.join(run_dir, C.RUN_JSON)) as f:
        meta = json.load(f)
    traj = None
    if os.path.exists(os.path.join(run_dir, C.TRAJECTORIES_CSV)):
        traj = pd.read_csv(os.path.join(run_dir, C.TRAJECTORIES_CSV))
    return agents, exits, meta, traj


def check_bookkeeping(scene, agents, exits, meta, traj=None):
    """evacuated + still inside = N; exit times inside the run; removed bodies never come back."""
    n = scene.count
    assert len(agents) == n and sorted(agents[C.AGENT]) == list(range(n))
    out = agents[C.T_EXIT].notna()
    assert (out == agents[C.EXIT].notna()).all()
    inside = agents[C.X_END].notna()
    assert (out ^ inside).all()                       # each evacuee is either out or still inside
    assert out.sum() == meta["evacuated"] == exits[C.EVACUATED].sum()
    assert meta["evacuated"] + meta["inside"] == n
    assert (agents.loc[out, C.T_EXIT] > 0).all() and (agents.loc[out, C.T_EXIT] <= meta["t_end"]).all()
    for name, grp in agents[out].groupby(C.EXIT):
        row = exits[exits[C.EXIT] == name].iloc[0]
        assert row[C.EVACUATED] == len(grp)
        assert row[C.COMPLETION_TIME] == pytest.approx(grp[C.T_EXIT].max(), abs=1e-12)
    if traj is not None:
        last_seen = traj.groupby(C.AGENT)[C.T].max()
        t_out = agents.set_index(C.AGENT)[C.T_EXIT]
        gone = t_out.notna()
        assert (last_seen[gone[gone].index] < t_out[gone] + 1e-9).all()   # never seen after leaving
        xy = traj[[C.X, C.Y]].to_numpy()
        assert scene.inside(xy).all(), "an evacuee centre left the walkable area"


def test_lone_walker_follows_closed_form(tmp_path):
    """Thrust (docs/model.md §3): a = F_g/m from rest until v0, then constant speed; exit time within 1 %."""
    v0 = 1.5
    scene = load_scene(os.path.join(TSCENES, "straight.toml"), {"v0_min": v0, "v0_max": v0})
    run = RunParams(seed=3, t_max=30.0, trajectories_every=0.1)
    meta = simulate(scene, run, str(tmp_path))
    agents, exits, meta, traj = read(tmp_path)
    m = scene.model
    a = m.thrust_max / m.mass                       # 2.9 m/s^2
    x0 = agents[C.X0][0]
    t1 = v0 / a
    L = 22.0 - x0

    def x_closed(t):
        return np.where(t < t1, x0 + 0.5 * a * t ** 2, x0 + 0.5 * a * t1 ** 2 + v0 * (t - t1))
    t_pred = t1 + (L - 0.5 * a * t1 ** 2) / v0
    assert agents[C.T_EXIT][0] == pytest.approx(t_pred, rel=0.01)
    assert abs(agents[C.T_EXIT][0] - t_pred) <= 2 * run.dt
    # the trajectory itself: within one step's travel of the closed form, straight along x
    np.testing.assert_allclose(traj[C.X], x_closed(traj[C.T].to_numpy()), atol=v0 * run.dt)
    np.testing.assert_allclose(traj[C.Y], agents[C.Y0][0], atol=1e-9)
    late = traj[traj[C.T] > t1 + 0.05]
    np.testing.assert_allclose(late[C.VX], v0, rtol=1e-9)
    assert meta["status"] == "completed" and exits[C.EVACUATED][0] == 1


def test_lshape_everyone_turns_the_corner(tmp_path):
    scene = load_scene(os.path.join(TSCENES, "lshape.toml"))
    meta = simulate(scene, RunParams(seed=2, t_max=60.0, trajectories_every=0.05), str(tmp_path))
    agents, exits, meta, traj = read(tmp_path)
    assert meta["status"] == "completed" and meta["evacuated"] == scene.count
    check_bookkeeping(scene, agents, exits, meta, traj)
    # they did go round: every evacuee was seen in leg 2 above the corner before it left
    above = traj[traj[C.Y] > 5.0].groupby(C.AGENT).size()
    assert len(above) == scene.count


def test_timeout_lists_those_still_inside(tmp_path):
    scene = load_scene(os.path.join(SCENES, "crossroad.toml"))
    meta = simulate(scene, RunParams(seed=1, t_max=4.0, trajectories_every=0.5), str(tmp_path))
    agents, exits, meta, traj = read(tmp_path)
    assert meta["status"] == "timeout" and 0 < meta["inside"] < scene.count
    assert f"{meta['inside']} evacuees still inside" in meta["reason"]
    check_bookkeeping(scene, agents, exits, meta, traj)
    inside = agents[agents[C.X_END].notna()]
    assert scene.inside(inside[[C.X_END, C.Y_END]].to_numpy()).all()


def test_crossroad_seed1_all_out_and_deterministic(tmp_path):
    scene = load_scene(os.path.join(SCENES, "crossroad.toml"))
    a, b = tmp_path / "a", tmp_path / "b"
    for d in (a, b):
        simulate(scene, RunParams(seed=1, trajectories_every=0.5), str(d))
    agents, exits, meta, traj = read(a)
    assert meta["status"] == "completed" and meta["evacuated"] == 75
    check_bookkeeping(scene, agents, exits, meta, traj)
    for name in (C.AGENTS_CSV, C.EXITS_CSV, C.SIGNS_CSV, C.TRAJECTORIES_CSV):
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    # another seed is another crowd
    simulate(scene, RunParams(seed=2, t_max=1.0), str(tmp_path / "c"))
    other, _, _, _ = read(tmp_path / "c")
    assert not np.allclose(other[C.X0], agents[C.X0])


def test_unstable_dt_refused_before_any_work(tmp_path):
    scene = load_scene(os.path.join(SCENES, "crossroad.toml"))
    with pytest.raises(ParameterError, match=r"--dt"):
        simulate(scene, RunParams(dt=0.2), str(tmp_path / "x"))
    assert not (tmp_path / "x").exists()


def test_a_run_opens_no_network_port(tmp_path):
    scene = load_scene(os.path.join(TSCENES, "lshape.toml"))
    seen = []

    def progress(t, inside, n):
        seen.append(listening("self"))
    simulate(scene, RunParams(seed=1, t_max=3.0), str(tmp_path), progress=progress)
    assert seen and all(not s for s in seen)
    assert not listening("self")


def test_a_registered_toy_policy_runs_end_to_end(tmp_path):
    """docs/model.md §11: a policy is one registered class. A toy one that always shows the
    route with the higher index sends every evacuee (all pass the sign's area) to exit "2";
    the run records its name, and no threshold (it uses none)."""
    from evac.model.strategies import POLICIES, SignPolicy

    @POLICIES.register
    class HigherRoute(SignPolicy):
        """Toy policy: always route 1."""
        name = "toy_higher"
        uses_threshold = False

        def display(self, counts):
            return np.ones(len(counts), dtype=int)
    try:
        scene = load_scene(os.path.join(TSCENES, "crossroad_small.toml"))
        meta = simulate(scene, RunParams(seed=1, policy="toy_higher"), str(tmp_path / "toy"))
        simulate(scene, RunParams(seed=1, policy="A"), str(tmp_path / "a"))
    finally:
        POLICIES.unregister("toy_higher")
    agents, exits, meta, _ = read(tmp_path / "toy")
    assert meta["status"] == "completed" and meta["evacuated"] == scene.count == 20
    check_bookkeeping(scene, agents, exits, meta)
    assert (agents[C.EXIT] == "2").all() and (agents[C.FIRST_SIGN] == "centre").all()
    assert meta["policy"] == "toy_higher" and meta["threshold"] is None
    assert meta["signs"]["signs"]["centre"]["steps_showing"]["2"] == meta["signs"]["steps"]
    a_agents, _, _, _ = read(tmp_path / "a")
    assert set(a_agents[C.EXIT]) == {"1", "2"}                    # the static sign uses both
    with pytest.raises(ParameterError, match="got 'toy_higher'"):  # unregistered: unknown again
        RunParams(policy="toy_higher").validate()
