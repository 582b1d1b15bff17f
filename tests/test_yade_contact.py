"""Contact forces read back from YADE equal docs/model.md §2's formula (YADE's Law2 convention)."""
import numpy as np
import pytest

from evac.model.forces import contact_force_reference, integrate_pair_reference, wall_contact_force_reference
from evac.model.geometry import Rect
from evac.model.params import ModelParams

from evac.engine import yade_bridge
pytestmark = pytest.mark.yade

DT = 0.01


def law(m: ModelParams):
    return dict(kn=m.kn, cn=m.cn, ks=m.ks, cs=m.cs, mu=m.friction_coefficient, dt=DT)


def record(world, steps):
    """Per step, the exact state YADE's contact law used and the contact forces it made."""
    rows = []

    def hook(w):
        # PyRunner runs after the InteractionLoop: forces of this step, state before integration
        rows.append([(w.body_state(i), w.contact_forces(i)) for i in range(w.n)])
    world.run(hook, steps)
    return rows


def two_discs(m, x1, x2, v1, v2):
    w = yade_bridge.World(m, DT, [], np.array([x1, x2]))
    w.set_velocity(0, v1)
    w.set_velocity(1, v2)
    return w


def test_pair_one_step_normal_and_tangential_by_hand():
    m = ModelParams()
    w = two_discs(m, (0.0, 0.0), (0.40, 0.0), (0.5, 0.2), (-0.3, 0.0))
    rows = record(w, 1)
    f1 = rows[0][0][1]
    delta, vn, vs = 2 * 0.215 - 0.40, 0.8, 0.2
    fn = m.kn * delta + m.cn * vn            # 1155.4 N
    ft = m.ks * DT * vs + m.cs * vs           # 50.218 N, below mu |Fn|
    assert fn == pytest.approx(1155.4, rel=1e-12)
    np.testing.assert_allclose(f1, [-fn, -ft], rtol=1e-9)
    np.testing.assert_allclose(rows[0][1][1], [fn, ft], rtol=1e-9)


@pytest.mark.parametrize("mu", [0.5, 0.0])
def test_pair_several_steps_follow_the_formula(mu):
    m = ModelParams(friction_coefficient=mu)
    x1, x2, v1, v2 = (0.0, 0.0), (0.40, 0.05), (0.6, 0.3), (-0.2, -0.1)
    w = two_discs(m, x1, x2, v1, v2)
    rows = record(w, 12)
    X1 = np.array([r[0][0][0] for r in rows])
    V1 = np.array([r[0][0][1] for r in rows])
    X2 = np.array([r[1][0][0] for r in rows])
    V2 = np.array([r[1][0][1] for r in rows])
    F1 = np.array([r[0][1] for r in rows])
    ref = contact_force_reference(X1, X2, V1, V2, m.radius, m.radius, **law(m))
    assert (ref["delta"] > 0).sum() >= 5           # the contact lasts several steps
    scale = np.abs(ref["f1"]).max()
    np.testing.assert_allclose(F1, ref["f1"], rtol=1e-9, atol=1e-9 * scale)
    # and the trajectory itself equals the leapfrog closed loop of the same law
    tr = integrate_pair_reference(x1, x2, v1, v2, m.radius, m.radius, m.mass, m.mass, 12, **law(m))
    np.testing.assert_allclose(X2, tr["x2"][:12], rtol=0, atol=1e-12)
    if mu == 0.0:
        # no tangential force at all: force parallel to the line of centres
        n = (X2 - X1) / np.linalg.norm(X2 - X1, axis=1)[:, None]
        cross = F1[:, 0] * n[:, 1] - F1[:, 1] * n[:, 0]
        np.testing.assert_allclose(cross, 0.0, atol=1e-9 * scale)


def test_coulomb_limit_scales_shear_and_drops_viscous_part():
    m = ModelParams(friction_coefficient=0.5)
    # shallow overlap (small Fn), fast tangential slip: elastic shear k_v dt v_s above mu |Fn|
    w = two_discs(m, (0.0, 0.0), (0.4295, 0.0), (0.0, 3.0), (0.0, 0.0))
    rows = record(w, 1)
    f1 = rows[0][0][1]
    fn = m.kn * (0.43 - 0.4295)
    assert m.ks * DT * 3.0 > 0.5 * fn               # the limit is active
    np.testing.assert_allclose(f1, [-fn, -0.5 * fn], rtol=1e-9)


def test_disc_against_wall():
    m = ModelParams()
    wall = Rect(-1.0, 1.0, -0.5, 0.0)                # top face at y = 0
    w = yade_bridge.World(m, DT, [wall], np.array([[0.1, 0.2]]))
    w.set_velocity(0, (0.4, -0.5))
    rows = record(w, 8)
    X = np.array([r[0][0][0] for r in rows])
    V = np.array([r[0][0][1] for r in rows])
    F = np.array([r[0][1] for r in rows])
    ref = wall_contact_force_reference(X, V, m.radius, wall, **law(m))
    # step 0 by hand: delta = 0.015, approaching at 0.5 m/s, sliding along +x at 0.4 m/s
    fn0 = m.kn * 0.015 + m.cn * 0.5
    ft0 = m.ks * DT * 0.4 + m.cs * 0.4
    np.testing.assert_allclose(F[0], [-ft0, fn0], rtol=1e-9)
    np.testing.assert_allclose(F, ref["f"], rtol=1e-9, atol=1e-9 * np.abs(ref["f"]).max())


def test_bulk_read_matches_state_and_velocity():
    m = ModelParams()
    w = yade_bridge.World(m, DT, [Rect(-5, 5, -1.5, -1.0)], np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]))
    for i, v in enumerate([(0.3, 0.0), (0.0, 0.2), (-0.1, 0.1)]):
        w.set_velocity(i, v)
    seen = []

    def hook(world):
        xy, vel = world.read_state()
        if world.iteration > 0:  # velocity = displacement since the previous read / dt
            seen.append((xy.copy(), vel.copy(), [world.body_state(i) for i in range(3)]))
    w.run(hook, 3)
    for xy, vel, exact in seen:
        np.testing.assert_allclose(xy, [e[0] for e in exact], atol=1e-14)
        np.testing.assert_allclose(vel, [e[1] for e in exact], atol=1e-12)
