"""Tests of evac/model/forces.py: thrust (docs/model.md §3), pseudo-forces (§4), contact reference (§2).

Expected numbers are hand-computed (derivations in the comments), default ModelParams:
A_h = 0.8, r = 0.215, θ = 100°, k'_u = 450, c'_u = 3.39, k'_v = 2.71, c'_v = 26.3.
"""
import dataclasses
import math

import numpy as np
import pytest

from evac.model.forces import (PseudoForces, PseudoTerm, StepState, ThrustTerm, WallPseudoTerm,
                               contact_coefficients, contact_force_reference, force_terms,
                               integrate_pair_reference, pseudo_reach, pseudo_wall_forces, thrust,
                               wall_contact_force_reference)
from evac.model.geometry import Rect
from evac.model.params import ModelParams, ParameterError
from evac.model.strategies import PSEUDO_OVERLAPS, THRUST_RULES, ThrustRule

P = ModelParams()
DT = 0.01
LAW = dict(kn=9180.0, cn=1100.0, ks=409.0, cs=247.0, mu=0.5, dt=DT)


# ------------------------------------------------------------------------------ thrust
def test_thrust_from_rest_closed_form():
    # v0 = 1.2, dv per full step F_g dt/m = 174*0.01/60 = 0.029 -> 41 full steps
    # (v = 1.189, gap 0.011 < 0.029), then F = 60*0.011/0.01 = 66 N lands exactly on v0.
    v = np.zeros((1, 2))
    e = np.array([[1.0, 0.0]])
    mags = []
    for _ in range(60):
        f = thrust(v, e, np.array([1.2]), 60.0, 174.0, DT)
        mags.append(np.hypot(*f[0]))
        v = v + f / 60.0 * DT
        assert v[0, 0] <= 1.2 + 1e-12 and abs(v[0, 1]) == 0.0
    mags = np.array(mags)
    np.testing.assert_allclose(mags[:41], 174.0, rtol=1e-12)
    assert mags[41] == pytest.approx(66.0, rel=1e-9)
    np.testing.assert_allclose(mags[42:], 0.0, atol=1e-9)
    assert v[0, 0] == pytest.approx(1.2, abs=1e-12)


def test_thrust_direction_small_gap_zero_gap():
    vel = np.array([[0.5, 0.5], [0.0, 0.0], [1.0, 0.0]])
    e = np.array([[0.0, 1.0], [1.0, 0.0], [1.0, 0.0]])
    v0 = np.array([1.0, 0.0, 1.001])
    f = thrust(vel, e, v0, 60.0, 174.0, DT)
    # gap (-0.5, 0.5): m|gap|/dt = 4243 > 174 -> 174 (-1, 1)/sqrt 2
    np.testing.assert_allclose(f[0], [-123.03657992645927, 123.03657992645927], rtol=1e-12)
    assert np.all(f[1] == 0.0)                      # zero gap: zero, not NaN
    np.testing.assert_allclose(f[2], [6.0, 0.0], rtol=1e-9)   # 60 * 0.001 / 0.01
    # per-evacuee mass: 120 kg -> 12 N for the 0.001 gap
    f2 = thrust(vel, e, v0, np.array([60.0, 60.0, 120.0]), 174.0, DT)
    np.testing.assert_allclose(f2[2], [12.0, 0.0], rtol=1e-9)


def test_thrust_along_heading():
    vel = np.array([[1.0, 5.0], [1.0, 5.0]])
    e = np.array([[1.0, 0.0], [0.6, 0.8]])
    f = thrust(vel, e, np.array([1.2, 1.2]), 60.0, 174.0, DT, rule="along_heading")
    np.testing.assert_allclose(f[0], [174.0, 0.0])   # v.e = 1.0 < 1.2
    np.testing.assert_allclose(f[1], [0.0, 0.0])     # v.e = 4.6 >= 1.2
    with pytest.raises(ParameterError, match="'thrust' must be one of velocity_gap, along_heading; got 'nope'"):
        thrust(vel, e, 1.0, 60.0, 174.0, DT, rule="nope")


# ------------------------------------------------------------------------ pseudo-forces
def _pair(xj, vi=(1.0, 0.3), vj=(0.2, -0.1), ei=(1.0, 0.0), ej=(1.0, 0.0)):
    pos = np.array([[0.0, 0.0], xj], dtype=float)
    vel = np.array([vi, vj], dtype=float)
    e = np.array([ei, ej], dtype=float)
    return pos, vel, e, np.ones(2, dtype=bool)


def test_pseudo_one_step_and_history_three_steps():
    pf = PseudoForces(P, 2)
    # step 1: d = 0.6, delta' = 1.015 - 0.6 = 0.415, n = (-1, 0), v_rel = (0.8, 0.4),
    # ddelta' = 0.8 -> F_n = 450*0.415 + 3.39*0.8 = 189.462 along (-1, 0);
    # v_t = (0, 0.4), xi = v_t dt = (0, 0.004): F_t = -(2.71*0.004 + 26.3*0.4) = -10.53084
    f = pf(*_pair((0.6, 0.0)), DT)
    np.testing.assert_allclose(f[0], [-189.462, -10.53084], rtol=1e-12)
    np.testing.assert_array_equal(f[1], [0.0, 0.0])   # i is behind j: no reaction
    assert pf.n_pairs == 1
    # step 2: x_j = (0.48, 0.36), d = 0.6, n = (-0.8, -0.6), vn = -0.88,
    # F_n = 186.75 + 3.39*0.88 = 189.7332 -> (-151.78656, -113.83992);
    # v_t = (0.096, -0.128); xi_old (0, 0.004) projected: (-0.00192, 0.00256),
    # + v_t dt -> xi = (-0.00096, 0.00128); F_t = -(2.71 xi + 26.3 v_t)
    #   = (-2.5221984, 3.3629312)
    f = pf(*_pair((0.48, 0.36)), DT)
    np.testing.assert_allclose(f[0], [-154.3087584, -110.4769888], rtol=1e-12)
    np.testing.assert_allclose(pf.xi[0], [-0.00096, 0.00128], rtol=1e-12)
    # step 3 (same state): xi.n = 0, xi + v_t dt = (0, 0): F_t = -26.3 v_t = (-2.5248, 3.3664)
    f = pf(*_pair((0.48, 0.36)), DT)
    np.testing.assert_allclose(f[0], [-154.31136, -110.47352], rtol=1e-12)
    np.testing.assert_allclose(pf.xi[0], [0.0, 0.0], atol=1e-15)


def test_pseudo_history_accumulates_and_resets_when_j_leaves():
    # fixed geometry, j straight ahead, tangential v_rel = (0, 0.4): xi grows 0.004/step
    def fy(f):
        return f[0, 1]
    pf = PseudoForces(P, 2)
    for k in (1, 2, 3):
        f = pf(*_pair((0.6, 0.0)), DT)
        assert fy(f) == pytest.approx(-(2.71 * 0.004 * k + 26.3 * 0.4), rel=1e-12)
    f = pf(*_pair((1.1, 0.0)), DT)          # out of reach 1.015: forgotten
    np.testing.assert_array_equal(f, 0.0)
    assert pf.n_pairs == 0
    f = pf(*_pair((0.6, 0.0)), DT)          # re-enters: starts again at v_t dt
    assert fy(f) == pytest.approx(-10.53084, rel=1e-12)
    # leaving through the viewing angle (j moves behind i) also resets
    pf(*_pair((0.6, 0.0)), DT)
    f = pf(*_pair((-0.6, 0.0)), DT)
    np.testing.assert_array_equal(f[0], 0.0)
    f = pf(*_pair((0.6, 0.0)), DT)
    assert fy(f) == pytest.approx(-10.53084, rel=1e-12)


def test_pseudo_viewing_angle_boundary():
    # theta/2 = 50 deg; j at distance 0.6, zero velocities: F = 450*0.415 = 186.75 or 0
    half = math.radians(50.0)
    for ang, expect in ((half - 1e-6, 186.75), (half + 1e-6, 0.0),
                        (-(half - 1e-6), 186.75), (-(half + 1e-6), 0.0)):
        pf = PseudoForces(P, 2)
        xj = (0.6 * math.cos(ang), 0.6 * math.sin(ang))
        f = pf(*_pair(xj, vi=(0, 0), vj=(0, 0)), DT)
        assert np.hypot(*f[0]) == pytest.approx(expect, abs=1e-9)
    # the force pushes i away from j: along -(x_j - x_i)/d
    pf = PseudoForces(P, 2)
    ang = half - 1e-6
    f = pf(*_pair((0.6 * math.cos(ang), 0.6 * math.sin(ang)), vi=(0, 0), vj=(0, 0)), DT)
    np.testing.assert_allclose(f[0], -186.75 * np.array([math.cos(ang), math.sin(ang)]),
                               rtol=1e-12)


def test_pseudo_reach_boundary_and_never_pulling():
    assert pseudo_reach(P) == pytest.approx(1.015)
    pf = PseudoForces(P, 2)
    f = pf(*_pair((1.015 + 1e-9, 0.0), vi=(0, 0), vj=(0, 0)), DT)
    np.testing.assert_array_equal(f, 0.0)
    f = pf(*_pair((1.015 - 1e-6, 0.0), vi=(0, 0), vj=(0, 0)), DT)
    assert f[0, 0] == pytest.approx(-450.0 * 1e-6, rel=1e-6)
    # receding at 1 m/s with delta' = 0.001: 450*0.001 - 3.39*1 < 0 -> no pull; v_t = 0
    pf = PseudoForces(P, 2)
    f = pf(*_pair((1.014, 0.0), vi=(-1.0, 0.0), vj=(0.0, 0.0)), DT)
    np.testing.assert_allclose(f, 0.0, atol=1e-15)


def test_pseudo_overlap_rules_dead_and_disabled():
    # zero velocities, d = 0.6: body 450*0.415, pseudo_pseudo 450*(1.6-0.6), gap 450*(1.23-0.6)
    for rule, expect, reach in (("body", 186.75, 1.015), ("pseudo_pseudo", 450.0, 1.6),
                                ("gap", 283.5, 1.23)):
        p = dataclasses.replace(P, pseudo_overlap=rule)
        assert pseudo_reach(p) == pytest.approx(reach)
        f = PseudoForces(p, 2)(*_pair((0.6, 0.0), vi=(0, 0), vj=(0, 0)), DT)
        assert f[0, 0] == pytest.approx(-expect, rel=1e-12)
    # d = 1.5 counts only for pseudo_pseudo: 450*0.1 = 45
    p = dataclasses.replace(P, pseudo_overlap="pseudo_pseudo")
    f = PseudoForces(p, 2)(*_pair((1.5, 0.0), vi=(0, 0), vj=(0, 0)), DT)
    assert f[0, 0] == pytest.approx(-45.0, rel=1e-9)
    f = PseudoForces(P, 2)(*_pair((1.5, 0.0), vi=(0, 0), vj=(0, 0)), DT)
    np.testing.assert_array_equal(f, 0.0)
    # a dead neighbour exerts nothing, a dead evacuee feels nothing
    pos, vel, e, alive = _pair((0.6, 0.0))
    alive[1] = False
    np.testing.assert_array_equal(PseudoForces(P, 2)(pos, vel, e, alive, DT), 0.0)
    # pseudo off: zeros
    p = dataclasses.replace(P, pseudo=False)
    np.testing.assert_array_equal(PseudoForces(p, 2)(*_pair((0.6, 0.0)), DT), 0.0)


def _slow_reference(params, pos, vel, e, alive, dt, hist):
    """Double loop over ordered pairs with a dict history (docs/model.md §4), for comparison."""
    n = len(pos)
    out = np.zeros((n, 2))
    new_hist = {}
    a = {"body": params.pseudo_radius + params.radius,
         "pseudo_pseudo": 2 * params.pseudo_radius,
         "gap": 2 * params.radius + params.pseudo_radius}[params.pseudo_overlap]
    cos_half = math.cos(math.radians(params.viewing_angle / 2))
    for i in range(n):
        for j in range(n):
            if i == j or not alive[i] or not alive[j]:
                continue
            sx, sy = pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1]
            d = math.hypot(sx, sy)
            dp = a - d
            if dp <= 0:
                continue
            en = math.hypot(e[i, 0], e[i, 1])
            if en == 0 or e[i, 0] * sx + e[i, 1] * sy < cos_half * en * d:
                continue
            nx, ny = -sx / d, -sy / d
            rx, ry = vel[i, 0] - vel[j, 0], vel[i, 1] - vel[j, 1]
            vn = nx * rx + ny * ry
            fn = max(0.0, params.pseudo_kn * dp + params.pseudo_cn * (-vn))
            tx, ty = rx - vn * nx, ry - vn * ny
            xx, xy = hist.get((i, j), (0.0, 0.0))
            xn = xx * nx + xy * ny
            xx, xy = xx - xn * nx + tx * dt, xy - xn * ny + ty * dt
            new_hist[(i, j)] = (xx, xy)
            out[i, 0] += fn * nx - (params.pseudo_ks * xx + params.pseudo_cs * tx)
            out[i, 1] += fn * ny - (params.pseudo_ks * xy + params.pseudo_cs * ty)
    return out, new_hist


@pytest.mark.parametrize("rule", ["body", "gap"])
def test_pseudo_vectorised_equals_double_loop(rule):
    rng = np.random.default_rng(7)
    n = 90
    p = dataclasses.replace(P, pseudo_overlap=rule, pseudo_cn=339.0)
    pos = np.column_stack([rng.uniform(0, 8, n), rng.uniform(0, 3, n)])
    ang = rng.uniform(-math.pi, math.pi, n)
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    e[3] = 0.0                                   # no direction: sees nothing
    alive = np.ones(n, dtype=bool)
    pf = PseudoForces(p, n)
    hist = {}
    total_pairs = 0
    for step in range(8):
        vel = rng.normal(0, 0.6, (n, 2))
        if step == 4:
            alive[rng.choice(n, 15, replace=False)] = False
        ang += rng.normal(0, 0.3, n)
        e[4:] = np.column_stack([np.cos(ang[4:]), np.sin(ang[4:])])
        f = pf(pos, vel, e, alive, DT)
        ref, hist = _slow_reference(p, pos, vel, e, alive, DT, hist)
        np.testing.assert_allclose(f, ref, rtol=0, atol=1e-12)
        assert pf.n_pairs == len(hist)
        total_pairs += len(hist)
        pos = pos + vel * 0.05                   # pairs come and go between steps
    assert total_pairs > 300                     # the comparison saw many pairs


def test_pseudo_wall_forces():
    box = Rect(-1.0, 1.0, 1.0, 2.0)              # wall above, nearest point (0, 1)
    pos = np.array([[0.0, 0.5], [0.0, 0.5], [0.0, 0.1]])
    vel = np.array([[0.0, 0.0], [0.0, 0.0], [0.0, 0.5]])
    e = np.array([[0.0, 1.0], [1.0, 0.0], [0.0, 1.0]])
    f = pseudo_wall_forces(pos, vel, e, [box], P)
    np.testing.assert_allclose(f[0], [0.0, -135.0], rtol=1e-12)   # 450*(0.8-0.5)
    np.testing.assert_array_equal(f[1], 0.0)                      # wall at 90 deg
    # d = 0.9 > A_h: nothing for "body"; "gap": 450*(1.015-0.9) + 3.39*0.5 = 53.445
    assert f[2, 1] == 0.0
    g = pseudo_wall_forces(pos, vel, e, [box], dataclasses.replace(P, pseudo_overlap="gap"))
    assert g[2, 1] == pytest.approx(-53.445, rel=1e-12)
    assert g[0, 1] == pytest.approx(-450.0 * 0.515, rel=1e-12)


# ------------------------------------------------------------------ force terms (§11)
def _state(n=30, seed=4):
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(0.3, 4.0, n), rng.uniform(0.3, 2.7, n)])
    vel = rng.normal(0.0, 0.5, (n, 2))
    ang = rng.uniform(0, 2 * math.pi, n)
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    alive = rng.random(n) < 0.8
    idx = np.flatnonzero(alive)
    return StepState(0.5, idx, pos[idx], vel[idx], e[idx], alive, DT), pos, vel, e, rng.uniform(0.8, 1.8, n)


def test_force_terms_are_the_forces_they_name():
    """Each term gives the force of its function on the alive evacuees; the terms of a run
    are thrust, pseudo-forces (unless off) and wall pseudo-forces (with pseudo_walls)."""
    s, pos, vel, e, v0 = _state()
    walls = [Rect(-1.0, 5.0, -0.5, 0.0), Rect(-1.0, 5.0, 3.0, 3.5)]
    p = dataclasses.replace(P, pseudo_walls=True)
    terms = force_terms(p, v0, walls)
    assert [t.name for t in terms] == ["thrust", "pseudo-forces", "wall pseudo-forces"]
    assert [type(t) for t in terms] == [ThrustTerm, PseudoTerm, WallPseudoTerm]
    np.testing.assert_array_equal(terms[0](s), thrust(s.vel, s.e, v0[s.idx], P.mass, P.thrust_max, DT))
    fp = PseudoForces(p, len(v0))(pos, vel, np.where(s.alive[:, None], e, 0.0), s.alive, DT)
    np.testing.assert_array_equal(terms[1](s), fp[s.idx])
    np.testing.assert_array_equal(terms[2](s), pseudo_wall_forces(s.xy, s.vel, s.e, walls, p))
    assert np.abs(terms[1](s)).max() > 0 and np.abs(terms[2](s)).max() > 0   # the state has both
    assert [t.name for t in force_terms(dataclasses.replace(P, pseudo=False), v0, walls)] == ["thrust"]
    assert [t.name for t in force_terms(P, v0, walls)] == ["thrust", "pseudo-forces"]
    along = force_terms(dataclasses.replace(P, thrust="along_heading"), v0, walls)[0]
    np.testing.assert_array_equal(along(s), thrust(s.vel, s.e, v0[s.idx], P.mass, P.thrust_max, DT,
                                                   rule="along_heading"))


def test_a_new_thrust_rule_is_one_registered_class():
    @THRUST_RULES.register
    class Constant(ThrustRule):
        """Toy rule: F_g along e, always."""
        name = "toy_constant"

        def force(self, vel, e, v0, mass, thrust_max, dt):
            return thrust_max * e
    try:
        p = dataclasses.replace(P, thrust="toy_constant").validate()
        s, pos, vel, e, v0 = _state()
        np.testing.assert_allclose(ThrustTerm(p, v0)(s), 174.0 * s.e)
    finally:
        THRUST_RULES.unregister("toy_constant")
    with pytest.raises(ParameterError, match="got 'toy_constant'"):
        p.validate()


def test_pseudo_overlap_rules_are_registered_with_their_reaches():
    assert PSEUDO_OVERLAPS.names() == ("body", "pseudo_pseudo", "gap")
    ah, r = 0.8, 0.215
    reach = {k: (PSEUDO_OVERLAPS.get(k)().pair_reach(ah, r), PSEUDO_OVERLAPS.get(k)().wall_reach(ah, r))
             for k in PSEUDO_OVERLAPS.names()}
    assert reach == {"body": (ah + r, ah), "pseudo_pseudo": (2 * ah, ah), "gap": (2 * r + ah, ah + r)}
    with pytest.raises(ParameterError, match="'pseudo_overlap' must be one of body, pseudo_pseudo, gap"):
        pseudo_reach(dataclasses.replace(P, pseudo_overlap="sideways"))


# ----------------------------------------------------------------- contact reference
def test_contact_reference_one_pair_three_steps():
    # step 1: delta = 0.43 - 0.42 = 0.01, n = (1, 0), v_rel = v1 - v2 = (0.2, 0.05):
    # Fn = 9180*0.01 + 1100*0.2 = 311.8; Fs = 409*0.01*(0, 0.05) = (0, 0.2045);
    # |Fs| < 0.5*311.8 -> + 247*0.05 = 12.35 -> F2 = (311.8, 12.5545), F1 = -F2.
    # step 2: x2 = (0.336, 0.252), n = (0.8, 0.6), s = n_old x n = 0.6,
    # rotated Fs = (-0.1227, 0.2045); vn = 0.19, vs = (0.048, -0.064);
    # Fs = (0.07362, -0.05726); Fn = 91.8 + 209 = 300.8 n = (240.64, 180.48);
    # visc = (11.856, -15.808) -> F2 = (252.56962, 164.61474).
    # step 3 (same state): s = 0, Fs = (0.26994, -0.31902) -> F2 = (252.76594, 164.35298).
    x1 = [[0, 0]] * 3
    x2 = [[0.42, 0.0], [0.336, 0.252], [0.336, 0.252]]
    r = contact_force_reference(x1, x2, [[0.1, 0.05]] * 3, [[-0.1, 0.0]] * 3, 0.215, 0.215,
                                **LAW)
    np.testing.assert_allclose(r["f2"], [[311.8, 12.5545], [252.56962, 164.61474],
                                         [252.76594, 164.35298]], rtol=1e-12)
    np.testing.assert_array_equal(r["f1"], -r["f2"])
    np.testing.assert_allclose(r["fs"][2], [0.26994, -0.31902], rtol=1e-12)
    assert not r["sliding"].any()


def test_contact_reference_coulomb_separation_and_reset():
    # mu = 0.0005: limit 0.0005*311.8 = 0.1559 < |Fs| = 0.2045 -> Fs scaled, no viscous part
    law = dict(LAW, mu=0.0005)
    r = contact_force_reference([[0, 0]], [[0.42, 0.0]], [[0.1, 0.05]], [[-0.1, 0.0]],
                                0.215, 0.215, **law)
    np.testing.assert_allclose(r["f2"][0], [311.8, 0.1559], rtol=1e-12)
    assert r["sliding"][0]
    # mu = 0: no tangential force at all
    r = contact_force_reference([[0, 0]], [[0.42, 0.0]], [[0.1, 0.05]], [[-0.1, 0.0]],
                                0.215, 0.215, **dict(LAW, mu=0.0))
    np.testing.assert_allclose(r["f2"][0], [311.8, 0.0], atol=1e-15)
    # separating fast: kn*0.01 - 1100*1 < 0 -> Fn = 0 and then Fs is limited to 0 too
    r = contact_force_reference([[0, 0]], [[0.42, 0.0]], [[-0.5, 0.05]], [[0.5, 0.0]],
                                0.215, 0.215, **LAW)
    np.testing.assert_array_equal(r["f2"][0], [0.0, 0.0])
    # contact, gap (delta < 0: history deleted), contact again: Fs restarts at ks dt vs
    x2 = [[0.42, 0.0], [0.42, 0.0], [0.44, 0.0], [0.42, 0.0]]
    r = contact_force_reference([[0, 0]] * 4, x2, [[0.0, 0.05]] * 4, [[0.0, 0.0]] * 4,
                                0.215, 0.215, **LAW)
    # vn = 0: Fn = 91.8; Fs = 0.2045 per contact step, cs vs = 12.35
    np.testing.assert_allclose(r["f2"][:, 1], [12.5545, 12.759, 0.0, 12.5545], rtol=1e-12)
    np.testing.assert_allclose(r["f2"][:, 0], [91.8, 91.8, 0.0, 91.8], rtol=1e-12)


def test_wall_contact_reference():
    # floor box below y = 0, disc at y = 0.2: delta = 0.015, n = (0, 1), v = (0.3, -0.1):
    # v_rel = v_wall - v = (-0.3, 0.1), vn = 0.1 (approaching), vs = (-0.3, 0);
    # Fn = 137.7 + 110 = 247.7; Fs = 4.09*(-0.3) = -1.227; visc = 247*(-0.3) = -74.1
    box = Rect(-1.0, 1.0, -1.0, 0.0)
    r = wall_contact_force_reference([[0.0, 0.2]], [[0.3, -0.1]], 0.215, box, **LAW)
    np.testing.assert_allclose(r["f"][0], [-75.327, 247.7], rtol=1e-12)
    assert r["delta"][0] == pytest.approx(0.015)


def test_integrate_pair_reference_momentum_and_consistency():
    law = contact_coefficients(P)
    law["dt"] = 1e-3
    out = integrate_pair_reference([0, 0], [0.45, 0.02], [1.0, 0.0], [-0.5, 0.1], 0.215,
                                   0.215, 60.0, 60.0, 400, **law)
    mom = out["v1"] + out["v2"]                  # equal masses
    np.testing.assert_allclose(mom, np.tile([0.5, 0.1], (401, 1)), atol=1e-12)
    assert np.abs(out["f2"]).max() > 50         # they did collide
    r = contact_force_reference(out["x1"][:-1], out["x2"][:-1], out["v1"][:-1],
                                out["v2"][:-1], 0.215, 0.215, **law)
    np.testing.assert_allclose(r["f2"], out["f2"], rtol=0, atol=1e-12)
