"""The heading-steering rule (docs/model.md §18, steering = "lateral"): two evacuees on a
collision course each turn to their right by the hand-worked angle, those behind or beside
do not count, a corner keeps the clearance eq. 18.3 gives, the stable-dt entry, the thrust
follows the steered heading, and the compiled kernel is bit-identical to the numpy reference."""
import dataclasses
import math

import numpy as np
import pytest

from evac.model.forces import StepState, ThrustTerm, force_terms, steered_headings
from evac.model.geometry import Rect
from evac.model.params import ModelParams, ParameterError, with_overrides
from evac.model.stability import stable_dt
from _crowds import random_crowd

P = dataclasses.replace(ModelParams(), steering="lateral", steer_k=1.0, steer_range=0.5,
                        steer_oncoming_range=1.5, steer_side=0.8, steer_sight=3.0, steer_max=1.0,
                        steer_wall_k=2.0, steer_wall_range=0.2, steer_wall_sight=1.0).validate()


def same(a, b):
    return np.asarray(a).tobytes() == np.asarray(b).tobytes()


def test_head_on_pair_turns_each_to_its_right_by_the_hand_worked_angle():
    d = 1.2
    xy = np.array([[0.0, 2.0], [d, 2.0]])
    e = np.array([[1.0, 0.0], [-1.0, 0.0]])
    out = steered_headings(xy, e, P)
    # a = d (straight ahead), y = 0 + b > 0 (j seen on the left), oncoming: D_o
    L = 1.0 * 1.0 * math.exp((0.43 - d) / 1.5)
    assert out[0] == pytest.approx([1 / math.hypot(1, L), -L / math.hypot(1, L)], abs=1e-11)   # east: to -y
    assert out[1] == pytest.approx([-1 / math.hypot(1, L), L / math.hypot(1, L)], abs=1e-11)   # west: to +y
    # the turn: tan = L = 0.598 (31 degrees) each, both to their right: they pass
    assert math.degrees(math.atan(L)) == pytest.approx(30.9, abs=0.1)


def test_oncoming_far_to_the_right_is_passed_on_the_left_and_co_moving_side_by_geometry():
    e = np.array([[1.0, 0.0], [-1.0, 0.0]])
    # j 1 m to i's right (y = -1 + b = -0.2 < 0): i steers left (+y)
    out = steered_headings(np.array([[0.0, 2.0], [1.0, 1.0]]), e, P)
    assert out[0, 1] > 0
    # co-moving j ahead, 0.1 m to the left: no side bias, i steers right by k (a/d) exp((2r - d)/D)
    s = np.array([1.0, 0.1])
    out = steered_headings(np.array([[0.0, 2.0], [1.0, 2.1]]), np.array([[1.0, 0.0], [1.0, 0.0]]), P)
    d = math.hypot(*s)
    L = (1.0 / d) * math.exp((0.43 - d) / 0.5)
    assert out[0, 1] == pytest.approx(-L / math.hypot(1, L), abs=1e-11)   # the sum's fixed point: 2^-40
    assert same(out[1], [1.0, 0.0])                       # the one in front sees nobody ahead


def test_behind_out_of_sight_zero_heading_and_cap():
    e = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 0.0]])
    xy = np.array([[0.0, 2.0], [-1.0, 2.0], [0.5, 2.0]])
    out = steered_headings(xy, e, P)
    # 1 is behind 0 and 0 behind 1 (a < 0); 2 has no heading and keeps it; 0 sees 2 ahead (a > 0) but
    # 2 has e = 0 (not oncoming): side by geometry (y = 0: to the right)
    assert same(out[1], [-1.0, 0.0]) and same(out[2], [0.0, 0.0])
    far = steered_headings(np.array([[0.0, 2.0], [3.5, 2.0]]), e[:2], P)
    assert same(far, e[:2])
    # many straight ahead: |L| capped at steer_max = 1 (45 degrees)
    xy = np.array([[0.0, 2.0]] + [[0.5 + 0.05 * k, 2.0] for k in range(6)])
    e = np.array([[1.0, 0.0]] + [[-1.0, 0.0]] * 6)
    out = steered_headings(xy, e, P)
    assert out[0] == pytest.approx([math.sqrt(0.5), -math.sqrt(0.5)], abs=1e-15)


def test_wall_corner_keeps_the_clearance_of_eq_18_3():
    # a corner of two walls, x < 0 and y < 0; the route points into it at 45 degrees.
    walls = [Rect(-1.0, 0.0, -1.0, 5.0), Rect(-1.0, 5.0, -1.0, 0.0)]
    e0 = np.array([[-math.sqrt(0.5), -math.sqrt(0.5)]])
    x = np.array([[2.0, 2.0]])
    v0, dt = 1.3, 0.01
    dmin = np.inf
    for _ in range(400):                                   # kinematic walk x += v0 e* dt
        es = steered_headings(x, e0, P, walls)
        x = x + v0 * dt * es
        dmin = min(dmin, x[0, 0], x[0, 1])
    # the walk stops where each wall's term k_w exp((r - d)/D_w) equals the route's 1/sqrt(2) into it:
    # d* = r + D_w ln(sqrt(2) k_w) = 0.215 + 0.2 ln(2.83) = 0.423 m, give or take one step v0 dt
    dstar = 0.215 + 0.2 * math.log(math.sqrt(2) * 2.0)
    assert dmin >= dstar - v0 * dt - 1e-9
    assert abs(x[0, 0] - dstar) <= v0 * dt and abs(x[0, 1] - dstar) <= v0 * dt
    assert dmin > P.radius + 0.19                          # never pressed into the corner (d >= r)


def test_thrust_follows_the_steered_heading():
    xy = np.array([[0.0, 2.0], [1.2, 2.0]])
    e = np.array([[1.0, 0.0], [-1.0, 0.0]])
    s = StepState(0.0, np.arange(2), xy, np.zeros((2, 2)), e, np.ones(2, dtype=bool), 0.01)
    term = ThrustTerm(P, np.array([1.3, 1.3]), "numpy")
    f = term(s)
    es = steered_headings(xy, e, P)
    # from rest the velocity gap is v0 e*, so F = F_g e*
    assert f == pytest.approx(P.thrust_max * es, abs=1e-12)
    paper = ThrustTerm(ModelParams(), np.array([1.3, 1.3]), "numpy")
    assert not paper.steer and paper(s) == pytest.approx(P.thrust_max * e, abs=1e-12)


def test_stable_dt_entry_defaults_and_validation():
    lim = stable_dt(P)
    g = P.v0_max * max(1.0 / 0.5, 2.0 / 0.2)
    assert lim["steering"] == pytest.approx(2.0 / g)
    assert "steering" not in stable_dt(ModelParams())
    assert ModelParams().steering == "none"
    with pytest.raises(ParameterError, match="steer_range"):
        dataclasses.replace(P, steer_range=0.0).validate()
    with pytest.raises(ParameterError, match="steering"):
        dataclasses.replace(P, steering="sideways").validate()


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_compiled_kernel_bit_identical(seed):
    pytest.importorskip("numba")
    p = dataclasses.replace(P, speed_rule=["free", "headway", "headway"][seed - 1], headway_reach=1.9,
                            headway_heading=90.0, steer_sight=[1.5, 3.0, 2.0][seed - 1],
                            steer_max=[1.0, 0.5, 3.0][seed - 1], avoidance=["none", "none", "ttc_lateral"][seed - 1],
                            avoid_relax=0.5)
    rng = np.random.default_rng(seed)
    n = 250
    walls = [Rect(-1.0, 0.0, -1.0, 7.0), Rect(10.0, 11.0, -1.0, 7.0), Rect(0.0, 10.0, -1.0, 0.0),
             Rect(4.0, 5.0, 2.0, 3.0)]
    xy, vel, e, v0, alive = random_crowd(rng, n)
    ref, com = ThrustTerm(p, v0, "numpy", walls), ThrustTerm(p, v0, "compiled", walls)
    assert com.kernel == "compiled"
    turned = 0
    for step in range(12):
        idx = np.flatnonzero(alive)
        s = StepState(0.01 * step, idx, xy[idx], vel[idx], e[idx], alive, 0.01)
        a, b = ref.steered(s), com.steered(s)
        assert same(a, b), step
        turned += int(np.count_nonzero(np.abs(a - e[idx]).max(axis=1) > 1e-3))
        fa, fb = np.zeros((len(idx), 2)), np.zeros((len(idx), 2))
        ref.add(s, fa, True)
        com.add(s, fb, True)
        assert same(fa, fb), step
        assert same(ref(s), com(s))
        xy = xy + 0.05 * vel
        vel = vel + rng.normal(0, 0.05, (n, 2))
        alive &= rng.random(n) > 0.02
    assert turned > 100                                    # the steering did act


@pytest.mark.parametrize("case", ["corridor", "lattice"])
def test_compiled_kernel_bit_identical_calibrated_many_walls(case):
    """The calibrated values (time gaps shortened near the exit, eq. 15.3) in a long corridor with
    a wall box every 0.5 m on both sides (the kernel's wall grid, §18) far from the origin, or on
    a lattice whose spacing divides the kernel's cell side and the sight (neighbours on cell edges
    and at exactly the sight; §14 kernels bit-identical)."""
    pytest.importorskip("numba")
    from evac.model.presets import preset_overrides
    p = with_overrides(ModelParams(), preset_overrides("calibrated"), "calibrated").validate()
    rng = np.random.default_rng(7)
    x0 = 5000.0
    walls = [Rect(x0 + 0.5 * i, x0 + 0.5 * i + 0.5, y, y + 0.5) for i in range(120) for y in (-0.5, 3.0)]
    if case == "corridor":
        n = 400
        xy = np.column_stack([x0 + rng.uniform(0, 60, n), rng.uniform(0.1, 2.9, n)])
    else:
        g = np.arange(0.0, 30.0, 0.75)
        xy = np.array([(x0 + a, b) for a in g for b in (0.0, 0.75, 1.5, 2.25, 3.0)])
        n = len(xy)
    ang = rng.choice([0.0, math.pi, 0.5 * math.pi], n) + rng.normal(0, 0.3, n) * (case == "corridor")
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    v0 = rng.uniform(0.8, 1.8, n)
    alive = np.ones(n, dtype=bool)
    ref, com = ThrustTerm(p, v0, "numpy", walls), ThrustTerm(p, v0, "compiled", walls)
    slowed = 0
    for step in range(4):
        idx = np.flatnonzero(alive)
        dist = np.abs(x0 + 60.0 - xy[idx, 0])
        s = StepState(0.01 * step, idx, xy[idx], np.zeros((len(idx), 2)), e[idx], alive, 0.01, dist)
        (va, ea), (vb, eb) = ref.target(s), com.target(s)
        assert same(ea, eb) and same(va, vb), step
        slowed += int(np.count_nonzero(va < v0[idx] - 1e-9))
        xy = xy + 0.1 * e
        alive &= rng.random(n) > 0.05
    assert slowed > 20                                     # the headway did act


def test_force_terms_give_the_thrust_the_walls():
    walls = [Rect(-1.0, 0.0, -1.0, 5.0)]
    t = force_terms(P, np.array([1.3]), walls, "numpy")[0]
    assert t.walls is walls and t.steer


def test_compiled_without_walls_uses_the_kernel():
    pytest.importorskip("numba")
    t = ThrustTerm(P, np.array([1.3, 1.3]), "compiled", [])
    assert t._wall_table() is not None and t._wall_table().shape == (0, 4)


def test_wall_slide_removes_only_the_part_into_the_wall():
    # eq. 18.4: a wall y < 0; the route at 45 degrees into it
    ps = dataclasses.replace(P, steer_wall_slide=True, steer_wall_range=0.05).validate()
    wall = [Rect(-5.0, 5.0, -1.0, 0.0)]
    e = np.array([[math.sqrt(0.5), -math.sqrt(0.5)]] * 3 + [[math.sqrt(0.5), math.sqrt(0.5)]])
    # at d = r + 0.01 (k_w exp(-0.2) = 1.64 >= 1: all of it removed), at d = r + 0.05 ln 4 (k_w e^.. = 0.5),
    # far (0.9 m: 2 e^-13.7, nothing), and one walking away from the wall (untouched); 4 m apart,
    # beyond each other's sight (3 m)
    d2 = 0.215 + 0.05 * math.log(4.0)
    xy = np.array([[0.0, 0.225], [4.0, d2], [-4.0, 0.9], [8.0, 0.225]])
    out = steered_headings(xy, e, ps, wall)
    assert same(out[0], [1.0, 0.0])                        # slides along the wall
    u = np.array([math.sqrt(0.5), -0.5 * math.sqrt(0.5)])
    assert out[1] == pytest.approx(u / np.hypot(*u), abs=1e-12)
    assert out[2] == pytest.approx(e[2], abs=1e-5) and same(out[3], e[3])
    # the eq. 18.2 push at the first point turns it away from the wall (e*_y > 0): slide never does
    push = steered_headings(xy, e, dataclasses.replace(ps, steer_wall_slide=False), wall)
    assert push[0, 1] > 0.5 and (out[:3, 1] <= 0).all()


def test_wall_slide_at_a_door_jamb_keeps_walking_through():
    # a 0.7 m door in the wall x = 20 (jambs y < 3.65 and y > 4.35); an evacuee in its mouth
    # touching the lower jamb's corner, its route toward the door's middle (the measured case of
    # docs/model.md §17, bottleneck 0.7 m)
    walls = [Rect(20.0, 20.5, 0.0, 3.65), Rect(20.0, 20.5, 4.35, 8.0)]
    ps = dataclasses.replace(P, steer_wall_range=0.05)
    xy = np.array([[19.844, 3.805]])
    e = np.array([[0.875, 0.483]]) / math.hypot(0.875, 0.483)
    push = steered_headings(xy, e, ps, walls)
    slide = steered_headings(xy, e, dataclasses.replace(ps, steer_wall_slide=True), walls)
    assert push[0, 0] < 0.0                                # eq. 18.2: turned back, into the door's middle
    assert slide[0, 0] > 0.6 and slide[0, 1] > 0.6         # eq. 18.4: along the jamb's corner, out


def test_compiled_kernel_bit_identical_with_slide():
    pytest.importorskip("numba")
    p = dataclasses.replace(P, speed_rule="headway", headway_reach=1.9, headway_heading=90.0,
                            steer_wall_slide=True, steer_wall_range=0.05)
    off = dataclasses.replace(p, steer_wall_slide=False)
    assert _compiled_as_numpy(p, off, 7) > 10               # the walls did act, differently from eq. 18.2


def _compiled_as_numpy(p, off, seed, steps=8):
    """A random crowd in a walled 10 m x 6 m box with a pillar, moved ``steps`` times: at each, the compiled
    steered headings and headway speeds bit-identical to numpy's; returns how many headings differ from
    those under ``off`` (numpy) by more than 1e-3."""
    rng = np.random.default_rng(seed)
    walls = [Rect(-1.0, 0.0, -1.0, 7.0), Rect(10.0, 11.0, -1.0, 7.0), Rect(0.0, 10.0, -1.0, 0.0),
             Rect(4.0, 5.0, 2.0, 3.0)]
    xy, vel, e, v0, alive = random_crowd(rng, 250)
    ref, com = ThrustTerm(p, v0, "numpy", walls), ThrustTerm(p, v0, "compiled", walls)
    other = ThrustTerm(off, v0, "numpy", walls)
    changed = 0
    for step in range(steps):
        idx = np.flatnonzero(alive)
        s = StepState(0.01 * step, idx, xy[idx], vel[idx], e[idx], alive, 0.01)
        a, b = ref.steered(s, True), com.steered(s, True)
        assert same(a[0], b[0]) and same(a[1], b[1]), step
        changed += int(np.count_nonzero(np.abs(a[0] - other.steered(s)).max(axis=1) > 1e-3))
        xy = xy + 0.05 * vel
    return changed


H = dataclasses.replace(P, steer_headon_range=0.75, steer_headon_angle=45.0).validate()


def test_head_on_range_for_pairs_within_the_angle_of_head_on_only():
    """Eq. 18.1 with D_h: a head-on pair decays over D_h, one crossing at 120 degrees over D_o."""
    d = 1.2
    xy = np.array([[0.0, 2.0], [d, 2.0]])
    head_on = steered_headings(xy, np.array([[1.0, 0.0], [-1.0, 0.0]]), H)
    L = math.exp((0.43 - d) / 0.75)                       # a = d, y = b > 0, e_i·e_j = -1 < -cos 45°
    assert head_on[0] == pytest.approx([1 / math.hypot(1, L), -L / math.hypot(1, L)], abs=1e-11)
    c, s = math.cos(math.radians(120.0)), math.sin(math.radians(120.0))
    e = np.array([[1.0, 0.0], [c, s]])                    # e_i·e_j = -0.5: coming the other way, not head-on
    crossing = steered_headings(xy, e, H)
    L = math.exp((0.43 - d) / 1.5)
    assert crossing[0] == pytest.approx([1 / math.hypot(1, L), -L / math.hypot(1, L)], abs=1e-11)
    assert same(crossing[0], steered_headings(xy, e, P)[0])
    # at 50 degrees off head-on (e_i·e_j = -0.643 > -cos 45° = -0.707) D_o, at 40 degrees D_h
    for off, D in ((50.0, 1.5), (40.0, 0.75)):
        a = math.radians(180.0 - off)
        out = steered_headings(xy, np.array([[1.0, 0.0], [math.cos(a), math.sin(a)]]), H)
        L = math.exp((0.43 - d) / D)
        assert out[0, 1] == pytest.approx(-L / math.hypot(1, L), abs=1e-11), off


def test_head_on_range_off_or_equal_to_d_o_changes_no_bit():
    rng = np.random.default_rng(3)
    xy, vel, e, v0, alive = random_crowd(rng, 200)
    ref = steered_headings(xy, e, P)
    assert same(ref, steered_headings(xy, e, dataclasses.replace(P, steer_headon_range=1.5)))
    assert not same(ref, steered_headings(xy, e, H))


def test_head_on_range_checked_and_in_the_stable_step():
    with pytest.raises(ParameterError, match="steer_headon_angle"):
        dataclasses.replace(H, steer_headon_angle=90.0).validate()
    with pytest.raises(ParameterError, match="steer_headon_range"):
        dataclasses.replace(H, steer_headon_range=-0.1).validate()
    short = dataclasses.replace(H, steer_headon_range=0.1, steer_wall_k=0.1)
    assert stable_dt(short)["steering"] == pytest.approx(2.0 / (short.v0_max * 1.0 / 0.1))


@pytest.mark.parametrize("seed", [1, 2])
def test_compiled_kernel_bit_identical_with_head_on_range(seed):
    pytest.importorskip("numba")
    p = dataclasses.replace(H, speed_rule="headway", headway_reach=1.9, headway_heading=90.0,
                            steer_headon_angle=[45.0, 70.0][seed - 1])
    assert _compiled_as_numpy(p, dataclasses.replace(p, steer_headon_range=0.0), seed) > 10   # D_h did act
