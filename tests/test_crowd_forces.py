"""Crowd forces (docs/crowd_forces.md): contact loads read back from YADE in bulk (World.contact_loads),
contacts.csv and run.json's crowd_forces (evac/model/crowd_forces.py)."""
import os

import numpy as np
import pandas as pd
import pytest

from conftest import TSCENES
from evac import columns as C
from evac.model.crowd_forces import CrowdPressure, crowd_forces_summary, wall_window_peak
from evac.model.forces import contact_force_reference
from evac.model.geometry import Rect
from evac.model.params import ModelParams, RunParams

from evac.engine import yade_bridge

DT = 0.01


@pytest.mark.yade
def test_file_thrusting_against_a_closed_end_loads_the_wall_with_n_thrusts():
    """N = 5 evacuees in a closed corridor 0.5 m wide (no side contact), each pushed with the
    thrust at rest F_g = 174 N (docs/model.md §3) toward the end wall (face at x = 0.5 m). At rest the
    front one's f_wall is N F_g (the whole file's thrust, read back from YADE) and each
    contact carries the thrust of those behind it. From a touching file at rest the front
    wall load rings (1,189 N at 1 s, 755 N at 2 s) and settles: 870.43 N at 10 s, 870.07 N
    at 12 s (measured); asserted to 0.1 % at 12 s."""
    m = ModelParams()
    n, r = 5, m.radius
    fg = m.thrust_max
    walls = [Rect(0.0, 0.5, -1.0, 1.0),          # the closed end, its face at x = 0.5
             Rect(0.5, 4.0, 0.25, 0.75), Rect(0.5, 4.0, -0.75, -0.25)]   # the sides
    xy = np.array([[0.5 + r + 2 * r * k, 0.0] for k in range(n)])   # in a touching file
    w = yade_bridge.World(m, DT, walls, xy)
    loads = []

    def hook(world):
        world.apply_forces(np.tile([-fg, 0.0], (n, 1)))
        if world.iteration % 100 == 0:
            loads.append(world.contact_loads())
    w.run(hook, 1201)
    last = loads[-1]
    assert last["f_wall"][0] == pytest.approx(n * fg, rel=1e-3)          # 870 N
    np.testing.assert_array_equal(last["f_wall"][1:], 0.0)
    # each contact carries the thrust of those behind: f_contact of the k-th = (n-k+1 + n-k) F_g
    behind = np.arange(n, 0, -1) * fg
    expect = behind + np.append(behind[1:], 0.0)
    np.testing.assert_allclose(last["f_contact"], expect, rtol=5e-3)
    np.testing.assert_array_equal(last["n_contacts"], [2, 2, 2, 2, 1])
    assert last["overlap_max"][0] == pytest.approx(n * fg / m.kn, rel=1e-3)   # 0.095 m into the wall
    # the one wall contact, on the end box, at the front evacuee
    assert last["wall_id"].tolist() == [0] and last["wall_agent"].tolist() == [0]
    # YADE's contact point lies halfway into the overlap: at the face minus δ/2
    assert last["wall_x"][0] == pytest.approx(0.5 - 0.5 * last["overlap_max"][0], abs=1e-9)
    assert last["wall_s"][0] == pytest.approx(0.0, abs=1e-9)   # along the end box's long side (y)
    assert last["wall_length"][0] == pytest.approx(2.0)
    # the wall per metre: the whole load on the end box lies within one metre of it
    per_m, body, px, py = wall_window_peak(last["wall_id"], last["wall_s"], last["wall_fn"],
                                           last["wall_x"], last["wall_y"])
    assert (body, py) == (0, 0.0) and per_m == pytest.approx(n * fg, rel=1e-3)
    # it was not at rest early on: the transient is there and decays
    early = abs(loads[2]["f_wall"][0] - n * fg)
    assert early > abs(last["f_wall"][0] - n * fg)


@pytest.mark.yade
def test_head_on_pair_f_contact_is_the_spring_dashpot_formula():
    """Two evacuees pressed head-on (0.5 and -0.3 m/s, 3 cm overlap): per step, f_contact of
    both equals k_u δ + c_u δ̇ (docs/model.md §2) with the state YADE used, to 1e-9."""
    m = ModelParams()
    w = yade_bridge.World(m, DT, [], np.array([[0.0, 0.0], [0.40, 0.0]]))
    w.set_velocity(0, (0.5, 0.0))
    w.set_velocity(1, (-0.3, 0.0))
    rows = []

    peeks = []

    def hook(world):
        rows.append((world.body_state(0), world.body_state(1), world.contact_loads()))
        peek = world.peek_state()
        peeks.append((peek, world.read_state()))
    w.run(hook, 8)
    for (px, pv), (rx, rv) in peeks:      # peek_state: read_state's values, without moving the refs
        np.testing.assert_array_equal(px, rx)
        np.testing.assert_array_equal(pv, rv)
    np.testing.assert_allclose(peeks[3][0][1], [rows[3][0][1], rows[3][1][1]], rtol=1e-9, atol=1e-9)
    first = rows[0][2]
    np.testing.assert_allclose(first["f_contact"], [1155.4, 1155.4], rtol=1e-12)  # 9180*0.03 + 1100*0.8
    X1 = np.array([r[0][0] for r in rows])
    V1 = np.array([r[0][1] for r in rows])
    X2 = np.array([r[1][0] for r in rows])
    V2 = np.array([r[1][1] for r in rows])
    ref = contact_force_reference(X1, X2, V1, V2, m.radius, m.radius, kn=m.kn, cn=m.cn, ks=m.ks,
                                  cs=m.cs, mu=m.friction_coefficient, dt=DT)
    fn = np.linalg.norm(ref["fn"], axis=1)
    hand = np.maximum(0.0, m.kn * ref["delta"] + m.cn * (V1[:, 0] - V2[:, 0]))
    np.testing.assert_allclose(fn, hand, rtol=1e-12)
    inside = ref["delta"] > 0
    assert inside.sum() >= 5
    got = np.array([r[2]["f_contact"] for r in rows])
    np.testing.assert_allclose(got[inside, 0], fn[inside], rtol=1e-9)
    np.testing.assert_allclose(got[inside, 1], fn[inside], rtol=1e-9)
    np.testing.assert_array_equal(np.array([r[2]["f_wall"] for r in rows]), 0.0)
    np.testing.assert_array_equal([r[2]["n_contacts"][0] for r in rows], inside.astype(int))
    np.testing.assert_allclose([r[2]["overlap_max"][0] for r in rows[:3]], ref["delta"][:3], rtol=1e-9)


def test_summary_of_a_hand_made_contacts_table():
    every = 0.5
    rows = [  # t, agent, f_contact, f_wall, n_contacts, overlap_max
        (0.0, 0, 100.0, 0.0, 1, 0.01), (0.0, 1, 700.0, 300.0, 3, 0.05),
        (0.5, 0, 1200.0, 0.0, 4, 0.08), (0.5, 1, 650.0, 650.0, 1, 0.07),
        (1.0, 1, 1100.0, 0.0, 2, 0.06)]     # 1100 is not above 1100
    xy = [(1, 1), (2, 1), (3, 1), (4, 1), (5, 1)]
    peaks = [(0.0, 300.0, 2, 9.0, 0.0), (0.5, 950.0, 3, 8.0, 1.0)]   # t, N/m, body, x, y
    s = crowd_forces_summary(rows, every, xy, peaks)
    assert s["samples"] == 3 and s["rows"] == 5
    assert s["peak_contact"] == {"f_contact_N": 1200.0, "f_wall_N": 0.0, "agent": 0, "t": 0.5,
                                 "x": 3.0, "y": 1.0}
    assert s["evacuee_s_above_600N"] == pytest.approx(4 * every)
    assert s["evacuee_s_above_1100N"] == pytest.approx(1 * every)
    assert s["peak_wall_force_per_m"] == {"N_per_m": 950.0, "wall_body": 3, "t": 0.5, "x": 8.0,
                                          "y": 1.0, "window_m": 1.0}
    assert s["peak_pressure"] is None       # none given
    empty = crowd_forces_summary([], every)
    assert empty["peak_contact"] is None and empty["evacuee_s_above_600N"] == 0.0
    assert empty["peak_wall_force_per_m"] is None


def test_wall_window_peak_takes_the_densest_metre():
    # wall 0: loads at s = 0, 0.6, 1.5 (the window [0, 1] holds 300 + 200, [0.6, 1.6] 200 + 400)
    # wall 1: one contact of 550 N
    ids = [0, 0, 0, 1]
    s = [0.0, 0.6, 1.5, 3.0]
    f = [300.0, 200.0, 400.0, 550.0]
    x = [0.0, 0.6, 1.5, 3.0]
    y = [0.0, 0.0, 0.0, 2.0]
    load, body, px, py = wall_window_peak(ids, s, f, x, y)
    assert (load, body) == (600.0, 0)
    assert px == pytest.approx((0.6 * 200 + 1.5 * 400) / 600) and py == 0.0
    assert wall_window_peak(ids[3:], s[3:], [700.0], x[3:], y[3:])[:2] == (700.0, 1)
    assert wall_window_peak([], [], [], [], []) is None


@pytest.mark.yade
def test_forces_option_writes_contacts_and_changes_nothing_else(tmp_path):
    """--forces only reads: every other file is byte-identical to the run without it."""
    from evac.model.scene import load_scene
    from evac.run.simulation import simulate
    scene = load_scene(os.path.join(TSCENES, "crossroad_small.toml"))
    base = RunParams(seed=2, t_max=6.0, trajectories_every=0.5)
    a = simulate(scene, base, str(tmp_path / "a"))
    b = simulate(scene, RunParams(seed=2, t_max=6.0, trajectories_every=0.5, forces_every=0.2),
                 str(tmp_path / "b"))
    assert "crowd_forces" not in a and not (tmp_path / "a" / C.CONTACTS_CSV).exists()
    for name in sorted(os.listdir(tmp_path / "a")):
        if name.endswith((".csv", ".txt", ".wkt")):
            assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    from evac.run import rundir
    ct = rundir.Run(tmp_path / "b", b).contacts
    assert list(ct.columns) == C.CONTACT_COLUMNS
    tr = pd.read_csv(tmp_path / "b" / C.TRAJECTORIES_CSV)
    # the same evacuees inside at the common sample times
    for t in (0.0, 1.0, 2.0):
        assert sorted(ct[np.isclose(ct[C.T], t)][C.AGENT]) == sorted(tr[np.isclose(tr[C.T], t)][C.AGENT])
    assert (ct[C.F_WALL] <= ct[C.F_CONTACT] + 1e-9).all() and (ct[C.N_CONTACTS] >= 0).all()
    assert ((ct[C.N_CONTACTS] == 0) == (ct[C.OVERLAP_MAX] == 0)).all()
    cf = b["crowd_forces"]
    assert cf["every_s"] == 0.2 and cf["rows"] == len(ct)
    assert cf["peak_contact"]["f_contact_N"] == pytest.approx(ct[C.F_CONTACT].max())
    assert cf["evacuee_s_above_600N"] == pytest.approx((ct[C.F_CONTACT] > 600).sum() * 0.2)
    pp = cf["peak_pressure"]
    assert pp is None or pp["P_per_s2"] == pytest.approx(pp["density_per_m2"] * pp["velocity_variance_m2_per_s2"])


def test_cli_forces_option_sets_forces_every():
    from evac.cli import build_run, parser
    from conftest import CORRIDOR
    args = parser().parse_args(["simulate", CORRIDOR, "--out", "x", "--forces", "0.25"])
    assert build_run(args.scene, args)[1].forces_every == 0.25
    args = parser().parse_args(["simulate", CORRIDOR, "--out", "x"])
    assert build_run(args.scene, args)[1].forces_every == 0.0
    from evac.model.params import ParameterError
    with pytest.raises(ParameterError, match="forces_every"):
        RunParams(forces_every=-1.0).validate()


def test_crowd_pressure_is_density_times_velocity_variance():
    """A dense block (0.4 m apart, ρ ≈ 6.25 /m² inside) moving as one: its local velocity
    V(r, t) alternates between (1, 0) and (0, 0) m/s, Var_t(V) = 0.25 m²/s², so at the
    block's centre P = ρ × 0.25; the same block at a steady velocity has no pressure."""
    g = np.arange(-2.0, 2.01, 0.4)
    X, Y = np.meshgrid(g, g)
    xy = np.column_stack((X.ravel(), Y.ravel()))
    p = CrowdPressure((-3.0, 3.0, -3.0, 3.0), every_s=0.5, window_s=1.0)
    assert p.window == 2
    for k in range(4):
        p.add(0.5 * k, xy, np.tile([1.0 if k % 2 == 0 else 0.0, 0.0], (len(xy), 1)))
    rho, _ = p.fields(xy, np.zeros_like(xy))
    c = int(np.argmin(np.hypot(*(p.grid - [0.25, 0.25]).T)))
    best = p.best
    assert best["velocity_variance_m2_per_s2"] == pytest.approx(0.25, rel=1e-12)
    assert best["P_per_s2"] == pytest.approx(0.25 * best["density_per_m2"], rel=1e-12)
    assert best["density_per_m2"] == pytest.approx(rho.max(), rel=1e-12)
    assert 5.5 < rho[c] < 7.0 and abs(best["x"]) < 1.0 and abs(best["y"]) < 1.0
    steady = CrowdPressure((-3.0, 3.0, -3.0, 3.0), every_s=0.5, window_s=1.0)
    for k in range(4):
        steady.add(0.5 * k, xy, np.tile([1.2, 0.3], (len(xy), 1)))
    assert steady.best is None
    # the same velocities with a crowd arriving (nobody there before): no pressure
    front = CrowdPressure((-3.0, 3.0, -3.0, 3.0), every_s=0.5, window_s=1.0)
    front.add(0.0, np.zeros((0, 2)), np.zeros((0, 2)))
    front.add(0.5, xy, np.tile([1.0, 0.0], (len(xy), 1)))
    assert front.best is None
