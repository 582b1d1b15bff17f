"""The headway target-speed rule (docs/model.md §15, speed_rule = "headway"): a file of
evacuees at spacing s gets v_des = min(v0, max(0, (s − l)/T)) (the front one v0), the cone
ahead, the thrust it drives, the stable-dt entry, and the compiled kernel bit-identical to
the numpy reference."""
import dataclasses
import math

import numpy as np
import pytest

from evac.model.forces import StepState, ThrustTerm, headway_distances
from evac.model.params import ModelParams, ParameterError
from evac.model.stability import stable_dt
from evac.model.strategies import Headway
from _crowds import random_crowd

P = dataclasses.replace(ModelParams(), speed_rule="headway").validate()


def file_state(s, n=6, v=None):
    """n evacuees on the line y = 1, spacing s, all heading +x (index 0 at the back)."""
    xy = np.column_stack([s * np.arange(n), np.ones(n)])
    e = np.tile([1.0, 0.0], (n, 1))
    vel = np.zeros((n, 2)) if v is None else np.tile([v, 0.0], (n, 1))
    idx = np.arange(n)
    return StepState(0.0, idx, xy, vel, e, np.ones(n, dtype=bool), 0.01)


@pytest.mark.parametrize("s", [0.5, 0.7, 1.0, 1.2, 1.5])
def test_file_at_spacing_s_closed_form(s):
    n = 6
    st = file_state(s, n)
    v0 = np.full(n, 1.34)
    hw = headway_distances(st.xy, st.e, P.headway_reach, P.headway_angle)
    assert np.allclose(hw[:-1], s, rtol=0, atol=1e-15) and math.isinf(hw[-1])
    term = ThrustTerm(P, v0, "numpy")
    want = min(1.34, max(0.0, (s - 0.43) / 0.6))
    got = term.desired(st)
    assert got[:-1] == pytest.approx(want, abs=1e-15) and got[-1] == 1.34
    # the thrust drives each toward its v_des: from rest F = min(F_g, m v_des/h) along +x
    f = term(st)
    fx = np.minimum(P.thrust_max, P.mass * got / 0.01)
    assert f[:, 0] == pytest.approx(fx, rel=1e-12) and not f[:, 1].any()


def test_closed_form_speeds_at_the_weidmann_densities():
    """Hexagonal spacing a = sqrt(2/(√3 ρ)) at 1-4 /m²: v_des = (a − 0.43)/0.6 against
    Weidmann's 1.06, 0.61, 0.33, 0.16 m/s (within 0.11 m/s)."""
    rule = Headway()
    for rho, w in ((1, 1.06), (2, 0.61), (3, 0.33), (4, 0.16)):
        a = math.sqrt(2 / (math.sqrt(3) * rho))
        v = float(rule.speed(np.array([1.34]), np.array([a]), 0.43, 0.6)[0])
        assert v == pytest.approx((a - 0.43) / 0.6)
        assert abs(v - w) < 0.11, (rho, v, w)


def test_cone_reach_and_zero_heading():
    xy = np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 0.5], [-0.5, 0.0], [0.0, 4.0]])
    e = np.array([[1.0, 0.0], [1.0, 0.0], [1.0, 0.0], [0.0, 0.0], [1.0, 0.0]])
    # from 0: j=1 at 45° (out of a 60° cone), j=2 at 14° (in, d = √4.25), j=3 behind
    hw = headway_distances(xy, e, 3.0, 60.0)
    assert hw[0] == pytest.approx(math.sqrt(4.25))
    wide = headway_distances(xy, e, 3.0, 100.0)
    assert wide[0] == pytest.approx(math.sqrt(2.0))
    assert math.isinf(hw[3])                                    # e = 0 sees nothing
    assert math.isinf(headway_distances(xy, e, 2.0, 60.0)[0])   # beyond the reach
    assert math.isinf(hw[4])


def test_heading_filter_ignores_those_coming_the_other_way():
    """headway_heading = 90°: an oncoming evacuee straight ahead does not count, one walking
    the same way behind it does."""
    xy = np.array([[0.0, 0.0], [0.8, 0.0], [1.5, 0.0]])
    e = np.array([[1.0, 0.0], [-1.0, 0.0], [1.0, 0.0]])
    assert headway_distances(xy, e, 3.0, 60.0)[0] == pytest.approx(0.8)
    assert headway_distances(xy, e, 3.0, 60.0, 90.0)[0] == pytest.approx(1.5)
    assert headway_distances(xy, e, 3.0, 60.0, 90.0)[1] == np.inf   # nobody ahead of 1 walks its way


def test_stable_dt_entry_and_defaults():
    lim = stable_dt(P)
    assert lim["headway"] == pytest.approx(2 * P.headway_time)
    assert "headway" not in stable_dt(ModelParams())
    assert ModelParams().speed_rule == "free"
    with pytest.raises(ParameterError, match="headway_reach"):
        dataclasses.replace(P, headway_reach=0.4).validate()
    with pytest.raises(ParameterError, match="speed_rule"):
        dataclasses.replace(P, speed_rule="fast").validate()


def same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("thrust", ["velocity_gap", "along_heading"])
def test_compiled_kernel_bit_identical(seed, thrust):
    pytest.importorskip("numba")
    p = dataclasses.replace(P, thrust=thrust, headway_angle=[60.0, 100.0, 360.0][seed - 1],
                            headway_heading=[180.0, 90.0, 120.0][seed - 1],
                            avoidance=["none", "ttc", "ttc_lateral"][seed - 1], avoid_relax=0.5, avoid_side=0.1)
    rng = np.random.default_rng(seed)
    n = 250
    xy, vel, e, v0, alive = random_crowd(rng, n)
    ref, com = ThrustTerm(p, v0, "numpy"), ThrustTerm(p, v0, "compiled")
    assert com.kernel == "compiled"
    slowed = 0
    for step in range(15):
        idx = np.flatnonzero(alive)
        s = StepState(0.01 * step, idx, xy[idx], vel[idx], e[idx], alive, 0.01)
        a, b = ref.desired(s), com.desired(s)
        assert same(a, b), step
        slowed += int(np.count_nonzero(a < v0[idx]))
        fa, fb = np.zeros((len(idx), 2)), np.zeros((len(idx), 2))
        ref.add(s, fa, True)
        com.add(s, fb, True)
        assert same(fa, fb), step
        assert same(ref(s), com(s))
        xy += 0.01 * vel
        if step == 7:
            alive[rng.choice(np.flatnonzero(alive), 15, replace=False)] = False
    assert slowed > 100


def test_time_gap_ramp_near_the_exit_eq_15_3():
    p = dataclasses.replace(P, headway_time=0.8, headway_exit_time=0.4, headway_exit_reach=2.0).validate()
    st = file_state(1.0, 4)
    st = dataclasses.replace(st, exit_dist=np.array([0.0, 1.0, 2.0, 5.0]))
    term = ThrustTerm(p, np.full(4, 1.34), "numpy")
    assert term.time_gaps(st) == pytest.approx([0.4, 0.6, 0.8, 0.8], abs=1e-15)
    got = term.desired(st)
    # v_des = (s - l)/T_i with s = 1 m (the last one sees nobody ahead: v0)
    # (the first capped at v0: 0.57/0.4 = 1.43 > 1.34)
    assert got[:3] == pytest.approx([1.34, (1.0 - 0.43) / 0.6, (1.0 - 0.43) / 0.8], abs=1e-15)
    assert got[3] == 1.34
    with pytest.raises(ValueError, match="exit_dist"):
        term.desired(file_state(1.0, 4))
    assert ThrustTerm(P, np.full(4, 1.34), "numpy").time_gaps(file_state(1.0, 4)) == pytest.approx([0.6] * 4)
    with pytest.raises(ParameterError, match="headway_exit_time"):
        dataclasses.replace(P, headway_exit_time=-1.0).validate()


def test_time_gap_ramp_compiled_bit_identical():
    pytest.importorskip("numba")
    p = dataclasses.replace(P, headway_time=0.8, headway_exit_time=0.35, headway_exit_reach=3.0)
    rng = np.random.default_rng(7)
    n = 200
    xy = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 6, n)])
    ang = rng.uniform(0, 2 * math.pi, n)
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    idx = np.arange(n)
    s = StepState(0.0, idx, xy, np.zeros((n, 2)), e, np.ones(n, dtype=bool), 0.01, rng.uniform(0, 6, n))
    a = ThrustTerm(p, np.full(n, 1.3), "numpy").desired(s)
    b = ThrustTerm(p, np.full(n, 1.3), "compiled").desired(s)
    assert a.tobytes() == b.tobytes() and np.count_nonzero(a < 1.3) > 50
