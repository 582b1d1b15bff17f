"""Time-to-collision avoidance (docs/model.md §16, evac/model/forces.py avoidance_forces and
kernels_forces.avoidance_ttc): the force on two evacuees on a collision course against
−∇ of the hand-written energy, its direction, nothing when diverging or out of sight, the
side bias that breaks a head-on symmetry, the cap, the stable-dt entry, and the compiled
kernel bit-identical to the numpy reference."""
import dataclasses
import math

import numpy as np
import pytest

from evac.model.forces import AvoidanceTerm, StepState, avoidance_forces, force_terms
from evac.model.params import ModelParams, ParameterError
from evac.model.stability import stable_dt

P = dataclasses.replace(ModelParams(), avoidance="ttc").validate()
R2 = 2 * P.radius


def energy(xi, xj, vi, vj, p=P):
    """E = m k τ^-2 exp(−τ/τ0) of the pair, τ the time the two discs (radius sum 2r) first
    touch on their straight lines (smallest root of |w − v t| = 2r), by hand."""
    w = np.subtract(xj, xi) + p.avoid_side * np.array([0.0, 0.0])
    v = np.subtract(vi, vj)
    # |w - v t|² = R² : a t² − 2 b t + c = 0
    a, b, c = v @ v, w @ v, w @ w - R2 ** 2
    tau = (b - math.sqrt(b * b - a * c)) / a
    return p.mass * p.avoid_k * tau ** -2 * math.exp(-tau / p.avoid_tau0), tau


def test_force_is_minus_gradient_of_the_energy():
    """i at the origin walking east, j 2.5 m ahead and 0.2 m to the left walking west:
    a = 4, b = 5, c = 6.29 − 0.43², τ = (5 − √(25 − 4c))/4 = 1.0597 s; the force equals
    −∂E/∂x_i (central differences)."""
    xi, xj, vi, vj = np.array([0.0, 0.0]), np.array([2.5, 0.2]), np.array([1.0, 0.0]), np.array([-1.0, 0.0])
    E, tau = energy(xi, xj, vi, vj)
    assert tau == pytest.approx((5 - math.sqrt(25 - 4 * (6.29 - R2 ** 2))) / 4, rel=1e-12)
    assert tau == pytest.approx(1.0597, abs=1e-4)
    f = avoidance_forces(np.array([xi, xj]), np.array([vi, vj]), np.array([[1.0, 0.0], [-1.0, 0.0]]), P)
    h = 1e-6
    grad = [(energy(xi + h * u, xj, vi, vj)[0] - energy(xi - h * u, xj, vi, vj)[0]) / (2 * h)
            for u in (np.array([1.0, 0.0]), np.array([0.0, 1.0]))]
    assert f[0] == pytest.approx(-np.array(grad), rel=1e-6)
    # backwards and to the right (away from j), well below the cap
    assert f[0, 0] < 0 and f[0, 1] < 0 and np.hypot(*f[0]) < P.avoid_force_max
    # and j, by symmetry, the mirror image
    assert f[1] == pytest.approx(-f[0], rel=1e-12)


def test_no_force_when_diverging_out_of_sight_or_out_of_view():
    e = np.array([[1.0, 0.0], [-1.0, 0.0]])
    xy = np.array([[0.0, 0.0], [2.0, 0.2]])
    apart = avoidance_forces(xy, np.array([[-1.0, 0.0], [1.0, 0.0]]), e, P)       # walking apart
    assert not apart.any()
    miss = avoidance_forces(xy, np.array([[1.0, 0.0], [1.0, 0.0]]), e, P)         # same velocity
    assert not miss.any()
    clear = avoidance_forces(np.array([[0.0, 0.0], [2.0, 1.0]]), np.array([[1.0, 0.0], [-1.0, 0.0]]), e, P)
    assert not clear.any()                                                        # passes 1 m apart > 2r
    far = avoidance_forces(np.array([[0.0, 0.0], [P.avoid_sight + 0.01, 0.0]]),
                           np.array([[1.0, 0.0], [-1.0, 0.0]]), e, P)
    assert not far.any()
    # a half-circle of view: j comes from behind i, i does not see it; j sees i
    p = dataclasses.replace(P, avoid_view=180.0)
    f = avoidance_forces(np.array([[0.0, 0.0], [-2.0, 0.1]]), np.array([[0.5, 0.0], [1.5, 0.0]]),
                         np.array([[1.0, 0.0], [1.0, 0.0]]), p)
    assert not f[0].any() and f[1, 0] < 0


def test_side_bias_breaks_head_on_symmetry_to_the_right():
    xy = np.array([[0.0, 1.0], [2.5, 1.0]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    e = np.array([[1.0, 0.0], [-1.0, 0.0]])
    f0 = avoidance_forces(xy, vel, e, P)
    assert f0[0, 1] == 0 and f0[1, 1] == 0 and f0[0, 0] < 0                       # on the line only
    f = avoidance_forces(xy, vel, e, dataclasses.replace(P, avoid_side=0.1))
    assert f[0, 1] < 0 and f[1, 1] > 0                                              # both to their right
    # the biased force is the plain one with j seen 0.1 m to i's left
    g = avoidance_forces(np.array([[0.0, 1.0], [2.5, 1.1]]), vel, e, P)
    assert f[0] == pytest.approx(g[0], rel=1e-12)


def test_lateral_rule_turns_each_pair_force_to_the_side():
    """"ttc_lateral" (eq. 16.4): each pair's force keeps its size and is turned along ±e_i^⊥,
    to the side its lateral part points to (the right on a tie): the offset pair of
    test_force_is_minus_gradient_of_the_energy steps to the right without braking."""
    xy = np.array([[0.0, 0.0], [2.5, 0.2]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    e = np.array([[1.0, 0.0], [-1.0, 0.0]])
    f = avoidance_forces(xy, vel, e, P)
    g = avoidance_forces(xy, vel, e, dataclasses.replace(P, avoidance="ttc_lateral"))
    assert g[0, 0] == 0 and g[0, 1] == pytest.approx(-np.hypot(*f[0]), rel=1e-12)
    assert g[1, 0] == 0 and g[1, 1] == pytest.approx(np.hypot(*f[1]), rel=1e-12)
    # exactly head-on, no side bias: the tie goes to the right
    h = avoidance_forces(np.array([[0.0, 0.0], [2.5, 0.0]]), vel, e,
                         dataclasses.replace(P, avoidance="ttc_lateral"))
    assert h[0, 1] < 0 and h[1, 1] > 0


def test_cap_on_the_summed_force():
    xy = np.array([[0.0, 0.0], [0.6, 0.0], [0.6, 0.3], [0.6, -0.3]])
    vel = np.array([[1.5, 0.0], [-1.5, 0.0], [-1.5, 0.0], [-1.5, 0.0]])
    e = np.array([[1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]])
    p = dataclasses.replace(P, avoid_force_max=50.0)
    f = avoidance_forces(xy, vel, e, p)
    assert np.hypot(*f[0]) == pytest.approx(50.0, rel=1e-12)
    free = avoidance_forces(xy, vel, e, dataclasses.replace(P, avoid_force_max=1e9))
    assert np.hypot(*free[0]) > 50.0
    assert f[0] == pytest.approx(free[0] * 50.0 / np.hypot(*free[0]), rel=1e-12)


def test_stable_dt_has_the_avoidance_stiffness():
    lim = stable_dt(P)
    k = P.avoid_force_max / (2 * P.radius)
    assert lim["avoidance"] == pytest.approx(2.0 / math.sqrt(k / P.mass))
    assert "avoidance" not in stable_dt(ModelParams())


def test_defaults_off_and_validation():
    assert ModelParams().avoidance == "none"
    assert [t.name for t in force_terms(ModelParams(), np.ones(3), [])] == ["thrust", "pseudo-forces"]
    assert [t.name for t in force_terms(P, np.ones(3), [])][-1] == "avoidance"
    with pytest.raises(ParameterError, match="avoidance"):
        dataclasses.replace(ModelParams(), avoidance="magnets").validate()
    with pytest.raises(ParameterError, match="avoid_tau0"):
        dataclasses.replace(P, avoid_tau0=0.0).validate()


def same(a, b):
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.tobytes() == b.tobytes()


@pytest.mark.parametrize("seed", [1, 2])
@pytest.mark.parametrize("view,side,rule,desired", [
    (360.0, 0.0, "ttc", False), (200.0, 0.1, "ttc", True), (360.0, 0.1, "ttc_lateral", True)])
def test_compiled_kernel_bit_identical(seed, view, side, rule, desired):
    """A dense moving crowd over 20 steps (some dying, some e = 0): the compiled term's force
    equals the numpy reference's bit for bit, written (first) and added."""
    pytest.importorskip("numba")
    p = dataclasses.replace(P, avoid_view=view, avoid_side=side, avoidance=rule, avoid_desired=desired)
    rng = np.random.default_rng(seed)
    n = 200
    xy = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 6, n)])
    vel = rng.normal(0, 0.8, (n, 2))
    ang = rng.uniform(0, 2 * math.pi, n)
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    e[:4] = 0.0
    alive = rng.random(n) > 0.1
    v0 = rng.uniform(0.8, 1.8, n)
    ref, com = AvoidanceTerm(p, "numpy", v0), AvoidanceTerm(p, "compiled", v0)
    assert (ref.kernel, com.kernel) == ("numpy", "compiled")
    nonzero = 0
    for step in range(20):
        if step == 10:
            alive[rng.choice(np.flatnonzero(alive), 20, replace=False)] = False
        idx = np.flatnonzero(alive)
        s = StepState(0.01 * step, idx, xy[idx], vel[idx], e[idx], alive, 0.01)
        a, b = ref(s), com(s)
        assert same(a, b), step
        base = rng.normal(0, 10, (len(idx), 2))
        fa, fb = base.copy(), base.copy()
        ref.add(s, fa, False)
        com.add(s, fb, False)
        assert same(fa, fb), step
        nonzero += int(np.count_nonzero(np.hypot(a[:, 0], a[:, 1]) > 0))
        xy += 0.01 * vel
    assert nonzero > 100


def test_relaxed_avoidance_shifts_the_thrust_target():
    """avoid_relax = ξ > 0 (eq. 16.5): no force term of its own; the thrust drives toward
    v0 e + ξ F_av/m, so from rest (h = 0.01 s) the thrust is min(F_g, m|u|/h) along u."""
    from evac.model.forces import ThrustTerm
    p = dataclasses.replace(P, avoid_relax=0.5)
    assert [t.name for t in force_terms(p, np.ones(2), [])] == ["thrust", "pseudo-forces"]
    xy = np.array([[0.0, 0.0], [2.5, 0.2]])
    vel = np.array([[1.0, 0.0], [-1.0, 0.0]])
    e = np.array([[1.0, 0.0], [-1.0, 0.0]])
    v0 = np.array([1.3, 1.1])
    s = StepState(0.0, np.arange(2), xy, vel, e, np.ones(2, dtype=bool), 0.01)
    fa = avoidance_forces(xy, vel, e, P)
    u = v0[:, None] * e + 0.5 * fa / P.mass
    for kernel in ("numpy", "compiled"):
        term = ThrustTerm(p, v0, kernel)
        speed, heading = term.target(s)
        assert speed == pytest.approx(np.hypot(u[:, 0], u[:, 1]), rel=1e-12)
        assert heading == pytest.approx(u / np.hypot(u[:, 0], u[:, 1])[:, None], rel=1e-12)
        gap = u - vel
        g = np.hypot(gap[:, 0], gap[:, 1])
        want = gap * np.minimum(P.thrust_max / g, P.mass / 0.01)[:, None]
        assert term(s) == pytest.approx(want, rel=1e-9)
    a, b = ThrustTerm(p, v0, "numpy"), ThrustTerm(p, v0, "compiled")
    fa_, fb_ = np.zeros((2, 2)), np.zeros((2, 2))
    a.add(s, fa_, True)
    b.add(s, fb_, True)
    assert same(fa_, fb_)


def test_desired_velocity_lets_a_blocked_follower_sidestep():
    """avoid_desired: τ from v0_i e_i − v_j. Two evacuees at rest 2 m apart on a line, the
    back one heading at the front one: no force from the velocities (a = 0), a force from
    the desired velocity (τ = (2 − 0.43)/1.2 s), sideways with ttc_lateral."""
    xy = np.array([[0.0, 0.0], [2.0, 0.0]])
    vel = np.zeros((2, 2))
    e = np.array([[1.0, 0.0], [1.0, 0.0]])
    v0 = np.array([1.2, 1.2])
    assert not avoidance_forces(xy, vel, e, P).any()
    p = dataclasses.replace(P, avoid_desired=True)
    f = avoidance_forces(xy, vel, e, p, v0)
    tau = (2.0 - R2) / 1.2
    want = -P.mass * P.avoid_k * math.exp(-tau / 3.0) * (2 / tau + 1 / 3.0) / (1.44 * tau * tau) * 1.2
    assert f[0] == pytest.approx([want, 0.0], rel=1e-9) and not f[1].any()
    g = avoidance_forces(xy, vel, e, dataclasses.replace(p, avoidance="ttc_lateral"), v0)
    assert g[0, 0] == 0 and g[0, 1] == pytest.approx(-abs(want), rel=1e-9)
    for kernel in ("numpy", "compiled"):
        t = AvoidanceTerm(dataclasses.replace(p, avoidance="ttc_lateral"), kernel, v0)
        s = StepState(0.0, np.arange(2), xy, vel, e, np.ones(2, dtype=bool), 0.01)
        assert same(t(s), g)
