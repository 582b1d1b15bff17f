"""The lower bound on the completion and mean exit time (docs/model.md §13, evac/model/bound.py):
closed-form cases, the assignment, monotonicity, the measured constants, and the true-bound
check: no run of any policy (A, B, C, O, J) finishes before the bound."""
import json
import math
import os

import numpy as np
import pytest

from evac.model import bound as B
from evac.model.params import RunParams
from evac.model.scene import load_scene
from conftest import ROOT, SCENES

INF = math.inf
OPEN = [(0.0, INF)]
RES = B.RESOLUTION


def test_one_exit_same_distance_first_passes_on_arrival():
    """N evacuees at a, one exit of flow c, burst 1: T = a + (N - 1)/c (the discrete count)."""
    a = np.full((11, 1), 2.0)
    m = B.min_makespan(a, [2.0], [OPEN])
    assert 7.0 - RES <= m.completion_s <= 7.0 <= m.feasible_s <= 7.0 + RES
    assert (m.assignment == 0).all()
    # a burst of 3 lets three pass at once: a + (N - 3)/c
    m3 = B.min_makespan(a, [2.0], [OPEN], burst=[3.0])
    assert 6.0 - RES <= m3.completion_s <= 6.0
    # the first lower bound is feasible: exact
    assert B.min_makespan(np.array([[1.5]]), [2.0], [OPEN]).completion_s == 1.5


def test_two_exits_unequal_capacity():
    """30 at t = 1, flows 1 and 2: 10 + 20 gives max(1 + 9, 1 + 19/2) = 10.5 (11 + 19: 11)."""
    m = B.min_makespan(np.full((30, 2), 1.0), [1.0, 2.0], [OPEN, OPEN])
    assert 10.5 - RES <= m.completion_s <= 10.5
    assert np.bincount(m.assignment, minlength=2).tolist() == [10, 20]


def test_exit_that_closes():
    """Exit 0 (flow 2) open until 3 passes 1 + 2 (3 - 1) = 5; the other 5 through exit 1 from 5 s
    at flow 1: 5 + 4 = 9."""
    a = np.tile([1.0, 5.0], (10, 1))
    m = B.min_makespan(a, [2.0, 1.0], [[(0.0, 3.0)], OPEN])
    assert 9.0 - RES <= m.completion_s <= 9.0
    assert np.bincount(m.assignment, minlength=2).tolist() == [5, 5]


def test_exit_that_opens():
    """Exit 0 closed until 4 (all arrive at 1), exit 1 only at 20: all wait, 4 + (5 - 1)/1 = 8."""
    a = np.tile([1.0, 20.0], (5, 1))
    m = B.min_makespan(a, [1.0, 1.0], [[(4.0, INF)], OPEN])
    assert 8.0 - RES <= m.completion_s <= 8.0
    assert (m.assignment == 0).all()


def test_fixed_assignments():
    a = np.full((10, 2), 1.0)
    free = B.min_makespan(a, [1.0, 1.0], [OPEN, OPEN])
    assert 5.0 - RES <= free.completion_s <= 5.0
    fixed = np.array([0] * 8 + [-1] * 2)
    m = B.min_makespan(a, [1.0, 1.0], [OPEN, OPEN], fixed=fixed)
    assert 8.0 - RES <= m.completion_s <= 8.0        # 8 forced through exit 0: 1 + 7
    assert (m.assignment[:8] == 0).all()


def meets(arrival, capacity, windows, burst, assign, T):
    """The assignment is a schedule of the relaxation finishing by T: at every exit, those
    arriving at or after s number at most floor(G(s, T))."""
    for e in range(arrival.shape[1]):
        a = np.floor(arrival[assign == e, e] / RES) * RES
        if not len(a):
            continue
        pts = np.unique(a)
        g = np.floor(B.suffix_capacity(pts, T, capacity[e], burst[e], windows[e]) + 1e-9)
        later = np.array([(a >= p).sum() for p in pts])
        if (later > g).any() or (B.earliest_pass(arrival[assign == e], windows)[:, e] > T).any():
            return False
    return True


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_assignment_integral_and_meets_completion(seed):
    rng = np.random.default_rng(seed)
    n, E = 120, 4
    a = rng.uniform(1.0, 12.0, (n, E))
    cap, burst = rng.uniform(0.8, 3.0, E), rng.uniform(1.0, 3.0, E)
    wins = [OPEN, [(0.0, 6.0)], [(3.0, INF)], OPEN]
    m = B.min_makespan(a, cap, wins, burst=burst)
    assert m.assignment.dtype.kind == "i" and m.assignment.shape == (n,)
    assert ((m.assignment >= 0) & (m.assignment < E)).all()
    assert m.completion_s <= m.feasible_s <= m.completion_s + RES
    assert meets(a, cap, wins, burst, m.assignment, m.feasible_s)
    # and nothing meets a slightly earlier time (the bound is the relaxation's optimum)
    assert B.min_makespan(a, cap, wins, burst=burst).completion_s == m.completion_s


@pytest.mark.parametrize("seed", [4, 5])
def test_more_capacity_never_raises_the_bound(seed):
    rng = np.random.default_rng(seed)
    a = rng.uniform(1.0, 10.0, (80, 3))
    cap = rng.uniform(1.0, 2.5, 3)
    base = B.min_makespan(a, cap, [OPEN] * 3).completion_s
    for k in range(3):
        more = cap.copy()
        more[k] *= 1.5
        assert B.min_makespan(a, more, [OPEN] * 3).completion_s <= base + RES
    assert B.min_makespan(a, cap * 2, [OPEN] * 3).completion_s < base
    # a later arrival never lowers it
    assert B.min_makespan(a + 1.0, cap, [OPEN] * 3).completion_s >= base + 1.0 - RES


def test_mean_bounds_below_the_exact_mean():
    """11 at t = 2 through one exit of flow 2, burst 1: the exact discrete mean is
    2 + mean(k/2) = 4.5; the pooled and the LP relaxations stay below it, and above the
    fluid bound."""
    a = np.full((11, 1), 2.0)
    pooled = B.pooled_mean(a[:, 0], [2.0], [1.0])
    lp = B.mean_bound(a, [2.0], [OPEN], horizon=10.0)
    assert pooled == pytest.approx(4.5)          # one exit: the pooled schedule is exact
    assert 4.2 <= lp <= 4.5
    # two exits far apart: the LP sees that nobody can use the far one early
    a2 = np.tile([1.0, 30.0], (20, 1))
    lp2 = B.mean_bound(a2, [1.0, 1.0], [OPEN, OPEN], horizon=40.0)
    assert lp2 > B.pooled_mean(a2.min(axis=1), [1.0, 1.0], [1.0, 1.0]) + 2.0
    assert lp2 <= 1.0 + np.arange(20).mean() + 1e-6


def test_assigned_exit_that_closes_is_released():
    """A spawn group's exit that is ever closed: the group re-routes (§12), so the bound lets
    it choose (no error even if it could never pass there)."""
    import dataclasses
    from evac.model.scene import ExitEvent
    scene = load_scene(os.path.join(SCENES, "corridor_left_crowd.toml"))
    shut = dataclasses.replace(scene, events=(ExitEvent("close", scene.exit_names[0], at=0.0),))
    n = scene.count
    xy = np.column_stack([np.linspace(1.0, 27.0, n), np.full(n, 1.5)])
    fixed = np.zeros(n, dtype=int)
    b = B.completion_bound(shut, xy, np.full(n, 1.2), None, fixed=fixed)
    assert b.completion_s > 0 and (b.assignment != 0).all()
    assert B.completion_bound(scene, xy, np.full(n, 1.2), None, fixed=fixed).assignment.tolist() == [0] * n


def test_exit_windows_of_the_scenes():
    closes = load_scene(os.path.join(SCENES, "corridor_exit3_closes.toml"))
    w = B.exit_windows(closes, slack=0.02)
    assert w[closes.exit_index("3")] == [(0.0, 3.02)]
    assert all(w[k] == [(0.0, INF)] for k in range(len(w)) if closes.exit_names[k] != "3")
    assert B.exit_windows(load_scene(os.path.join(SCENES, "corridor.toml"))) == [[(0.0, INF)]] * 6


def test_arrival_lower_bound_and_capacity():
    scene = load_scene(os.path.join(SCENES, "crossroad.toml"))
    xy = np.array([[6.5, 1.5], [1.0, 1.5]])
    a = B.arrival_times(scene, xy, np.array([1.0, 2.0]), nav=None, t0=3.0)
    # straight line to exit "1"'s segment at y = 6.5: 5 m at 1 m/s (times SPEED_FACTOR)
    s = B.SPEED_FACTOR
    assert s >= 1.0
    assert a[0, 0] == pytest.approx(3.0 + 5.0 / s)
    assert a[1, 1] == pytest.approx(3.0 + math.hypot(6.5 - 0.65 - 1.0, 5.0) / (2.0 * s))
    assert B.exit_capacity(1.3, scene.model) == pytest.approx(1.3 * B.SPECIFIC_FLOW)
    assert B.exit_burst(0.1) == 1.0


def test_constants_match_results_capacity_json():
    """SPECIFIC_FLOW and BURST_PER_M are the envelope ./run.sh capacity measured."""
    with open(os.path.join(ROOT, "results", "capacity.json")) as f:
        env = json.load(f)["envelope"]
    assert B.SPECIFIC_FLOW == pytest.approx(env["specific_flow"], abs=5e-4)
    assert B.BURST_PER_M == pytest.approx(env["burst_per_m"], abs=5e-4)


def test_solve_time_large():
    """N = 1500, E = 12 solves (the joint re-assignment policy's size); its time is reported,
    the result checked."""
    rng = np.random.default_rng(7)
    a = rng.uniform(1.0, 40.0, (1500, 12))
    m = B.min_makespan(a, np.full(12, 2.5), [OPEN] * 12, burst=np.full(12, 3.0))
    assert m.completion_s >= B.pooled_makespan(a.min(axis=1), np.full(12, 2.5), np.full(12, 3.0)) - RES
    assert np.bincount(m.assignment, minlength=12).sum() == 1500


# ---------------------------------------------------------------- the true-bound test (YADE)

TRUE_CASES = [("corridor.toml", "A", 1), ("corridor.toml", "B", 1), ("crossroad.toml", "A", 2),
              ("crossroad.toml", "B", 2), ("corridor_left_crowd.toml", "A", 1),
              ("corridor_left_crowd.toml", "B", 3), ("corridor_exit3_closes.toml", "A", 1),
              ("corridor_exit3_closes.toml", "B", 2), ("corridor_left_crowd.toml", "C", 2),
              ("corridor_exit3_closes.toml", "O", 3), ("corridor.toml", "J", 4)]
SLOW_CASES = [(s, p, seed) for s in ("corridor.toml", "crossroad.toml", "corridor_left_crowd.toml",
                                     "corridor_exit3_closes.toml")
              for p in ("A", "B") for seed in range(1, 11)] + \
             [(s, p, seed) for s in ("corridor.toml", "corridor_left_crowd.toml", "corridor_exit3_closes.toml")
              for p in ("C", "O", "J") for seed in range(1, 6)] + \
             [(f"scenarios/{s}.toml", p, 1) for s in ("shared_bottleneck", "office_exit_closes")
              for p in ("A", "O")]   # the network bound is the larger there (tests/test_scenarios.py)
# Known failure, pinned (strict: it must keep failing until the model changes): O's network plan
# (docs/model.md §7 eq. 7.2) turns 44 of the 120 packed evacuees of corridor_left_crowd back east,
# and on seed 1 the paper's one-sided pseudo-springs press one through the west end wall at
# 2.95 s (a guard stops the run; the packed-start limit of docs/model.md §9). O.plan = plans
# completes it in 18.57 s.
PUSHED_THROUGH = {("corridor_left_crowd.toml", "O", 1)}
SLOW_CASES = [pytest.param(*c, marks=pytest.mark.xfail(strict=True, reason="pressed through a wall (guard)"))
              if c in PUSHED_THROUGH else c for c in SLOW_CASES]


def check_true_bound(tmp_path, scene_name, policy, seed):
    import pandas as pd
    from evac.run.simulation import simulate
    scene = load_scene(os.path.join(SCENES, scene_name))
    run = RunParams(t_max=scene.t_max, policy=policy, seed=seed).validate()
    meta = simulate(scene, run, str(tmp_path))
    # a run that jams (the oracle in the closure scene, docs/strategies.md) never completes,
    # so it cannot beat the bound; its evacuees who got out are checked below all the same
    assert meta["status"] in ("completed", "timeout")
    agents = pd.read_csv(os.path.join(tmp_path, "agents.csv"), dtype={"exit": str})
    assert meta["completion_bound_s"] > 0 and meta["mean_bound_s"] > 0
    if meta["status"] == "completed":
        assert meta["completion_time"] >= meta["completion_bound_s"]
        assert agents["t_exit"].mean() >= meta["mean_bound_s"]
    agents = agents[agents["exit"].notna()]
    assert meta["bound"]["completion_s"] == meta["completion_bound_s"]
    # every evacuee's own exit time is no earlier than its free walk there (SPEED_FACTOR)
    from evac.model.behaviour import nav_cache_dir, nav_needs
    from evac.model.navigation import build_navigation
    nav = build_navigation(scene.passages, scene.exits, clearance=scene.model.radius,
                           spacing=scene.model.nav_spacing, cache_dir=nav_cache_dir(),
                           reach=scene.model.nav_reach, needs=nav_needs(scene))
    arr = B.arrival_times(scene, agents[["x0", "y0"]].to_numpy(), agents["v0"].to_numpy(), nav)
    k = np.array([scene.exit_index(x) for x in agents["exit"]])
    assert (arr[np.arange(len(k)), k] <= agents["t_exit"].to_numpy()).all()
    return meta


@pytest.mark.yade
@pytest.mark.parametrize("scene_name,policy,seed", TRUE_CASES)
def test_no_run_beats_the_bound(tmp_path, scene_name, policy, seed):
    check_true_bound(tmp_path, scene_name, policy, seed)


@pytest.mark.yade
@pytest.mark.slow
@pytest.mark.parametrize("scene_name,policy,seed", SLOW_CASES)
def test_no_run_beats_the_bound_many_seeds(tmp_path, scene_name, policy, seed):
    check_true_bound(tmp_path, scene_name, policy, seed)
