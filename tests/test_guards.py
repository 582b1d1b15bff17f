"""Stability guards (evac/model/guards.py) on synthetic states: each check fires exactly when it
should, with a reason that says what happened; no YADE needed."""
import math
import time

import numpy as np
import pytest

from evac.model.guards import Guards
from evac.model.params import GuardConfig, ParameterError
from evac.model.population import place_evacuees
from evac.model.scene import load_scene

from conftest import CORRIDOR, CROSSROAD
R = 0.215


@pytest.fixture(scope="module")
def scene():
    return load_scene(CROSSROAD)


def crowd(n=40, seed=0):
    """A sane crowd: a hexagonal-ish grid in the crossroad's main passage, 0.6 m apart,
    walking at 1.2 m/s along +x."""
    xs = np.arange(0.5, 12.5, 0.6)
    ys = np.arange(0.5, 2.6, 0.6)
    xy = np.array([(x, y) for y in ys for x in xs])[:n]
    vel = np.tile([1.2, 0.0], (len(xy), 1))
    return xy, vel


def fresh(scene, dt=0.01, **config):
    return Guards(scene, scene.model, dt, GuardConfig(**config))


def test_sane_state_passes_and_limits_follow_the_model(scene):
    g = fresh(scene)
    xy, vel = crowd()
    for k in range(20):
        assert g.check(0.01 * k, xy, vel) is None
    assert g.v_cap == pytest.approx(4.0 * 1.8)            # 4 x v0_max
    assert g.overlap_limit == pytest.approx(R)
    assert g.pair_every == 5                               # 0.05 s at dt = 0.01 s
    assert g.position_checks == 4                          # steps 0, 5, 10, 15
    s = g.summary()
    assert s["reason"] is None and s["steps"] == 20
    assert s["max_speed"] == pytest.approx(1.2)
    assert s["max_mean_v2"] == pytest.approx(1.44)


@pytest.mark.parametrize("where", ["xy", "vel"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_state(scene, where, bad):
    xy, vel = crowd()
    (xy if where == "xy" else vel)[3, 1] = bad
    reason = fresh(scene).check(1.5, xy, vel)
    assert reason.startswith("guard: non-finite") and "t = 1.500 s" in reason
    assert "(1 of 40 evacuees)" in reason


def test_speed_cap(scene):
    xy, vel = crowd()
    vel[7] = [0.0, 7.1]                                    # below the 7.2 m/s cap
    assert fresh(scene).check(0.0, xy, vel) is None
    vel[7] = [0.0, 7.3]
    reason = fresh(scene).check(2.0, xy, vel)
    assert reason.startswith("guard: speed 7.3 m/s") and "cap 7.2 m/s" in reason
    assert f"({xy[7, 0]:.3f}, {xy[7, 1]:.3f})" in reason


def test_kinetic_energy_cap(scene):
    """Everyone at 2.6 m/s: each below the speed cap, but mean v^2 = 6.76 > 2 v0_max^2 = 6.48."""
    xy, vel = crowd()
    vel[:] = [2.6, 0.0]
    reason = fresh(scene).check(3.0, xy, vel)
    assert reason is not None and reason.startswith("guard: crowd kinetic energy")
    assert "mean v^2 = 6.76" in reason
    vel[:] = [2.5, 0.0]                                    # 6.25 < 6.48
    assert fresh(scene).check(3.0, xy, vel) is None


def test_centre_outside_the_walkable_area(scene):
    xy, vel = crowd()
    xy[0] = [3.0, -0.01]                                   # 1 cm into the lower wall of the main passage
    reason = fresh(scene).check(0.0, xy, vel)
    assert reason.startswith("guard: evacuee centre (3.000, -0.010) outside the walkable area")
    xy[0] = [3.0, 0.0]                                     # on the wall line: still walkable
    assert fresh(scene).check(0.0, xy, vel) is None
    xy[0] = [5.3, -0.5]                                    # in the lower sub-passage: walkable
    assert fresh(scene).check(0.0, xy, vel) is None
    xy[0] = [5.2, -0.5]                                    # 5 cm into its left wall
    assert "outside the walkable area" in fresh(scene).check(0.0, xy, vel)


def test_beyond_an_exit_line_is_not_outside(scene):
    """An evacuee that crossed the exit line this step is removed after the guards run."""
    xy, vel = crowd()
    xy[0] = [6.5 + 0.6, 6.5 + 0.03]                       # beyond upper exit, inside its span
    assert fresh(scene).check(0.0, xy, vel) is None
    xy[0] = [6.5 + 0.7, 6.5 + 0.03]                       # beyond the end wall, outside the span
    assert "outside the walkable area" in fresh(scene).check(0.0, xy, vel)


def test_overlap_deeper_than_the_radius(scene):
    xy, vel = crowd()
    xy[1] = xy[0] + [0.22, 0.0]                            # overlap 0.21 m < r: a deep but normal contact
    assert fresh(scene).check(0.0, xy, vel) is None
    xy[1] = xy[0] + [0.20, 0.0]                            # overlap 0.23 m > r
    reason = fresh(scene).check(0.0, xy, vel)
    assert reason.startswith("guard: two evacuees overlap by 0.230 m")
    assert "1 x radius = 0.215 m" in reason


def test_pair_check_every_interval(scene):
    """All checks but NaN/inf run every 0.05 s of simulated time: caught within that."""
    g = fresh(scene, dt=0.01)
    xy, vel = crowd()
    assert g.check(0.0, xy, vel) is None                   # step 0: checked, fine
    bad = xy.copy()
    bad[1] = bad[0] + [0.1, 0.0]
    caught = [g.check(0.01 * k, bad, vel) for k in range(1, 6)]
    assert caught[:4] == [None] * 4 and caught[4] is not None   # steps 1-4 skip, step 5 checks
    fast = vel.copy()
    fast[2] = [9.0, 0.0]                                   # speed and energy: same schedule
    g1 = fresh(scene)
    assert [g1.check(0.01 * k, xy, fast if k else vel) for k in range(5)] == [None] * 5
    assert g1.check(0.05, xy, fast).startswith("guard: speed 9 m/s")
    g2 = fresh(scene, dt=0.001)
    assert g2.pair_every == 50
    assert fresh(scene, dt=0.08).pair_every == 1           # never less than every step


def test_finite_mode_is_the_old_stub(scene):
    xy, vel = crowd()
    vel[0] = [50.0, 0.0]
    xy[1] = [-5.0, -5.0]
    assert fresh(scene).check(0.0, xy, vel).startswith("guard: speed")   # full mode: caught
    g = fresh(scene, mode="finite")
    assert g.check(0.0, xy, vel) is None
    vel[0, 0] = math.nan
    assert g.check(0.01, xy, vel).startswith("guard: non-finite")


def test_record_mode_measures_deepest_overlaps(scene):
    xy, vel = crowd()
    xy[1] = xy[0] + [0.40, 0.0]                            # overlap 0.03 m
    xy[5] = [8.0, 0.15]                                    # 0.065 m into the lower wall
    g = fresh(scene, record=True)
    assert g.pair_every == 1
    assert g.check(0.0, xy, vel) is None
    s = g.summary()
    assert s["max_overlap"] == pytest.approx(0.03, abs=1e-9)
    assert s["max_wall_overlap"] == pytest.approx(0.065, abs=1e-9)
    s0 = fresh(scene).summary()                            # not recording: not measured
    assert s0["max_overlap"] is None and s0["max_wall_overlap"] is None


def test_limits_come_from_the_config(scene):
    """Each limit of GuardConfig moves the check it sets; the defaults are those documented."""
    xy, vel = crowd()
    vel[7] = [0.0, 6.0]                                    # below the default cap 7.2 m/s
    assert fresh(scene).check(0.0, xy, vel) is None
    g = fresh(scene, speed_cap_factor=3.0)                 # cap max(3 x 1.8, 5) = 5.4 m/s
    assert g.v_cap == pytest.approx(5.4)
    assert "(3 x v0_max)" in g.check(0.0, xy, vel)
    assert fresh(scene, speed_cap_factor=1.0, speed_cap_min=6.5).v_cap == 6.5
    vel[:] = [2.5, 0.0]                                    # mean v^2 6.25 < 2 x 1.8^2
    assert fresh(scene).check(0.0, xy, vel) is None
    assert "1.5 x what thrust drives" in fresh(scene, ke_cap_factor=1.5).check(0.0, xy, vel)
    xy, vel = crowd()
    xy[1] = xy[0] + [0.30, 0.0]                            # overlap 0.13 m = 0.6 r
    assert fresh(scene).check(0.0, xy, vel) is None
    assert fresh(scene, overlap_limit=0.5).check(0.0, xy, vel).startswith("guard: two evacuees")
    assert fresh(scene, pair_check_interval=0.1).pair_every == 10


def test_config_is_checked_and_clock_is_named(scene):
    assert fresh(scene).clock is time.perf_counter
    assert fresh(scene, clock="process_time").clock is time.process_time
    with pytest.raises(ParameterError, match="'guards.clock' must be one of perf_counter, process_time"):
        fresh(scene, clock="wall")
    with pytest.raises(ParameterError, match="'guards.mode' must be one of full, finite"):
        fresh(scene, mode="none")
    with pytest.raises(ParameterError, match="'guards.overlap_limit' must be > 0"):
        fresh(scene, overlap_limit=0.0)


def test_position_checks_are_spaced_out():
    """What keeps the guards cheap (measured 0.11 us per evacuee-step, docs/speed_accuracy.md):
    beyond two sums per step, the checks and the pair query run every 0.05 s only."""
    sc = load_scene(CORRIDOR)
    rng = np.random.default_rng(1)
    xy, _ = place_evacuees(sc, 1)                         # the corridor's 250, no overlaps
    vel = rng.normal(0.0, 0.7, (250, 2))
    g = Guards(sc, sc.model, 0.01)
    steps = 2000
    for k in range(steps):
        g.check(0.01 * k, xy, vel)
    s = g.summary()
    assert g.reason is None and s["steps"] == steps and s["evacuee_steps"] == steps * 250
    assert s["position_checks"] == steps // 5
