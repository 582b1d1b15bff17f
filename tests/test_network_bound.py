"""The network bound (docs/model.md §13, evac/model/network_bound.py): hand-worked cases (a
door between two rooms, Dressler's shared bottleneck in front of two exit groups, an exit
closing mid-run), the cell graph, the run.json fields, and the true-bound check against the
scenario runs of results/compare_results.csv."""
import math
import os

import numpy as np
import pytest

from evac.model import bound as B
from evac.model import network_bound as NB
from evac.model.scene import load_scene
from conftest import ROOT

STEP, RES = NB.STEP, NB.RESOLUTION
J = NB.INTERNAL_FLOW

TWO_ROOMS = """
[scene]
name = "two_rooms"
description = "room A, a 1 m door 0.4 m deep, room B, {exits}"
t_max = 200.0

[population]
count = {n}

[[passages]]
name = "A"
x = [0.0, 6.0]
y = [0.0, 6.0]

[[passages]]
name = "door"
x = [6.0, 6.4]
y = [2.5, 3.5]

[[passages]]
name = "B"
x = [6.4, 10.4]
y = [0.0, 6.0]

[[spawn]]
x = [0.5, 5.5]
y = [0.5, 5.5]
"""

ONE_EXIT = """
[[exits]]
name = "E"
at = [10.4, 3.0]
width = 2.4
"""

TWO_GROUPS = """
[[exits]]
name = "N1"
at = [7.5, 6.0]
width = 1.3

[[exits]]
name = "N2"
at = [9.5, 6.0]
width = 1.3

[[exits]]
name = "S1"
at = [7.5, 0.0]
width = 1.3

[[exits]]
name = "S2"
at = [9.5, 0.0]
width = 1.3
"""


def scene_of(tmp_path, text, name="s.toml"):
    p = tmp_path / name
    p.write_text(text)
    return load_scene(str(p))


def at_door(n):
    """n evacuees 0.1 m in front of the door (overlapping: a bound takes any start), v0 = 1."""
    return np.tile([5.9, 3.0], (n, 1)), np.ones(n)


def test_cell_graph_of_two_rooms(tmp_path):
    """The arrangement of the passages' edges: room A and B in 3 rows each, the door one
    cell; the door's two cut lines 1 m wide; the exit on the three cells of B's end wall."""
    sc = scene_of(tmp_path, TWO_ROOMS.format(n=10, exits="one exit") + ONE_EXIT)
    cg = NB.cell_graph(sc, pieces=False)
    assert len(cg.cells) == 7
    w = sorted(np.round(cg.iface_w, 6).tolist())
    assert w == [1.0, 1.0, 4.0, 4.0, 6.0, 6.0]
    assert len(cg.exit_cells[0]) == 3
    # the graph: A's rows - door - B's rows, one component
    import networkx as nx
    assert nx.is_connected(cg.graph) and cg.graph.number_of_edges() == 6


def test_door_then_one_exit_by_hand(tmp_path):
    """N at the door, which passes c = J w (w = 1 m) and lends a credit b/c (b = BURST_PER_M w)
    to the walk after it, then L = 4 m to a wide exit at SPEED_FACTOR v0: the last one passes
    the door's server at (N - 1)/c, so T = (N - 1)/c - b/c + L/(1.1 v0), rounded down to the
    step (twice at most); the exit-only bound, blind to the door, is far lower."""
    n = 60
    sc = scene_of(tmp_path, TWO_ROOMS.format(n=n, exits="one 2.4 m exit") + ONE_EXIT)
    xy, v0 = at_door(n)
    c = J * 1.0
    hand = (n - 1) / c - max(1.0, B.BURST_PER_M * 1.0) / c + 4.0 / (B.SPEED_FACTOR * 1.0)
    nb = NB.network_bound(sc, xy, v0)
    assert hand - 2 * STEP - RES <= nb.completion_s <= hand + RES
    assert nb.completion_s < nb.feasible_s <= nb.completion_s + RES
    exit_only = B.completion_bound(sc, xy, v0, None, mean=False).completion_s
    # the exit alone: (N - b_e)/c_e + the 4.5 m walk
    ce, be = B.SPECIFIC_FLOW * 2.4, B.BURST_PER_M * 2.4
    assert exit_only == pytest.approx((n - be) / ce + 4.5 / 1.1, abs=0.05)
    assert nb.completion_s > 1.5 * exit_only


def test_dressler_shared_bottleneck_before_two_exit_groups(tmp_path):
    """Dressler et al. 2010: four exits behind one door (two north, two south). The exit-only
    assignment spreads the crowd over 4 x 3.04 /s and finishes in (N - 4 b_e)/(4 c_e) plus
    the walk; the network knows that everyone crosses the 1 m door: (N - 1)/c - b/c plus the
    walk from the door to the nearest exit (the straight line from the door's cut line to the
    exit segment)."""
    n = 80
    sc = scene_of(tmp_path, TWO_ROOMS.format(n=n, exits="two exit groups") + TWO_GROUPS)
    xy, v0 = at_door(n)
    nb = NB.network_bound(sc, xy, v0)
    exit_only = B.completion_bound(sc, xy, v0, None, mean=False).completion_s
    c = J * 1.0
    # nearest exit segment from the door's far cut line (x = 6.4, y in [2.5, 3.5]): exit N1 spans
    # x in [6.85, 8.15] at y = 6: distance hypot(0.45, 2.5)
    L = math.hypot(0.45, 2.5) / B.SPEED_FACTOR
    hand = (n - 1) / c - max(1.0, B.BURST_PER_M) / c + L
    assert hand - 2 * STEP - RES <= nb.completion_s <= hand + RES
    ce, be = B.SPECIFIC_FLOW * 1.3, B.BURST_PER_M * 1.3
    assert exit_only < (n - 4 * be) / (4 * ce) + 6.0
    assert nb.completion_s > 2.5 * exit_only
    # the flow still uses all four exits
    assert nb.exit_flows.sum() == n and (nb.exit_flows > 0).sum() >= 2


def test_exit_closing_mid_run_by_hand(tmp_path):
    """One room, one exit (a single cell: the network is the exit's token bucket), closed
    from 3 s to 6 s: the first window passes b + c (3 + 2 dt), the second opens at 6 - 2 dt
    with a new burst b: T = 6 - 2 dt + (N - 2 b - c (3 + 2 dt))/c. Closed for good at 3 s, the
    evacuees beyond the first window must take the far exit."""
    n, w, dt = 40, 1.3, 0.01
    text = """
[scene]
name = "closing"
t_max = 200.0
[population]
count = {n}
[[passages]]
name = "room"
x = [0.0, 10.0]
y = [0.0, 4.0]
[[spawn]]
x = [0.5, 9.5]
y = [0.5, 3.5]
[[exits]]
name = "W"
at = [0.0, 2.0]
width = 1.3
[[exits]]
name = "E"
at = [10.0, 2.0]
width = 1.3
[[events]]
at = 3.0
close_exit = "W"
{reopen}
"""
    reopen = '[[events]]\nat = 6.0\nopen_exit = "W"\n'
    c, b = B.SPECIFIC_FLOW * w, B.BURST_PER_M * w
    xy, v0 = np.tile([0.0, 2.0], (n, 1)), np.ones(n)
    # the far exit E is 10 m away: 10/1.1 = 9.1 s; with W reopening, W alone is quicker
    sc = scene_of(tmp_path, text.format(n=n, reopen=reopen), "reopen.toml")
    hand_w = 6.0 - 2 * dt + (n - 2 * b - c * (3.0 + 2 * dt)) / c
    t_far = 10.0 / 1.1
    nb = NB.network_bound(sc, xy, v0, dt=dt)
    # E takes those W cannot: the bound is the best split, no later than W alone
    assert nb.completion_s <= hand_w + RES
    # W passes floor(b + c (T - ...)) by T; E from 9.09 s on, b + c (T - 9.09): solve for T

    def passes(T):
        w_first = math.floor(b + c * (3.0 + 2 * dt))
        w_second = math.floor(b + c * (T - (6.0 - 2 * dt))) if T >= 6.0 - 2 * dt else 0
        e = math.floor(b + c * (T - t_far)) if T >= t_far else 0
        return w_first + w_second + e
    T = min(t for t in np.arange(0, 40, 0.001) if passes(t) >= n)
    assert T - STEP - RES <= nb.completion_s <= T + RES
    # closed for good: only the first window and the far exit
    sc2 = scene_of(tmp_path, text.format(n=n, reopen=""), "closed.toml")
    nb2 = NB.network_bound(sc2, xy, v0, dt=dt)
    w_first = math.floor(b + c * (3.0 + 2 * dt))
    T2 = t_far + max(0.0, n - w_first - b) / c
    assert T2 - STEP - RES - 1.0 / c <= nb2.completion_s <= T2 + RES
    assert nb2.completion_s > nb.completion_s


def test_run_bound_is_the_larger(tmp_path):
    """run.json's completion_bound_s is the larger of the exit and the network bound, both
    recorded, with the graph's size."""
    n = 60
    sc = scene_of(tmp_path, TWO_ROOMS.format(n=n, exits="one exit") + ONE_EXIT)
    xy, v0 = at_door(n)
    eb = B.completion_bound(sc, xy, v0, None)
    best, summ = NB.run_bound(sc, xy, v0, eb)
    assert best == summ["completion_s"] == summ["network_s"] > summ["exits_s"] == eb.completion_s
    # the winning network: the passages' pieces (A, door, B) joined by the door's two cut lines
    assert summ["network"]["cells"] == 3 and summ["network"]["interfaces"] == 2
    assert summ["network"]["internal_flow"] == J >= B.SPECIFIC_FLOW


def compare_rows():
    import pandas as pd
    path = os.path.join(ROOT, "results", "compare_results.csv")
    return pd.read_csv(path)


def network_bounds(scenario, seeds):
    from evac.model.population import place_evacuees
    sc = load_scene(os.path.join(ROOT, "scenes", "scenarios", f"{scenario}.toml"))
    out = []
    for seed in seeds:
        xy, v0 = place_evacuees(sc, seed)
        out.append(NB.network_bound(sc, xy, v0).completion_s)
    return np.array(out)


def check_against_compare(scenario, seeds):
    """results/compare_results.csv holds per scenario and policy the mean and sd of the
    completion time over seeds 1-20 (not each run's): no start state's network bound may
    exceed any policy's mean less two sd (a bound above it would be beaten by some of
    those runs; policies whose runs sometimes jam, sd above a quarter of the mean, are left
    out). Each run's own check is tests/test_bound.py's true-bound runs (run.json's
    completion_bound_s, now the larger of both bounds) and the door run below."""
    df = compare_rows()
    rows = df[df["scenario"] == scenario]
    assert len(rows)
    nb = network_bounds(scenario, seeds)
    ok = rows[rows["completion_std"] < 0.25 * rows["completion_mean"]]   # not the jamming policies
    low = float((ok["completion_mean"] - 2 * ok["completion_std"]).min())
    assert nb.max() <= low, (scenario, nb.max(), low)
    return nb


@pytest.mark.parametrize("scenario", ["corridor", "corridor_left_crowd"])
def test_below_the_compare_runs_fast(scenario):
    check_against_compare(scenario, [1])


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["corridor", "corridor_exit3_closes", "corridor_left_crowd",
                                      "corridor_unequal_widths", "long_hall", "large_layout"])
def test_below_the_compare_runs_every_seed(scenario):
    check_against_compare(scenario, range(1, 21))


@pytest.mark.yade
@pytest.mark.slow
def test_true_bound_behind_a_door(tmp_path):
    """Simulated (policy A): the two rooms with a 1 m door, 60 evacuees spread in room A, one
    2.4 m exit; the run finishes no earlier than the network bound, which is here the larger
    one (the door, not the exit, is the bottleneck)."""
    pytest.importorskip("evac.engine.yade_bridge")
    from evac.model.params import RunParams
    from evac.run.simulation import simulate
    sc = scene_of(tmp_path, TWO_ROOMS.format(n=60, exits="one exit") + ONE_EXIT)
    run = RunParams(t_max=sc.t_max, policy="A", seed=1).validate()
    meta = simulate(sc, run, str(tmp_path / "run"))
    assert meta["status"] == "completed"
    b = meta["bound"]
    assert b["network_s"] > b["exits_s"] and meta["completion_bound_s"] == b["network_s"]
    assert meta["completion_time"] >= meta["completion_bound_s"]


def test_exit_plan_follows_the_flow(tmp_path):
    """The plan of the bound (§13): every evacuee gets an exit, the counts are the flow's at
    its feasible horizon; behind the door to four exits the flow uses the two nearest."""
    n = 80
    sc = scene_of(tmp_path, TWO_ROOMS.format(n=n, exits="two exit groups") + TWO_GROUPS)
    xy, v0 = at_door(n)
    plan = NB.network_bound(sc, xy, v0)
    p = NB.exit_plan(sc, xy, v0, least_time=False)
    assert (p >= 0).all() and len(p) == n
    assert np.bincount(p, minlength=4).tolist() == plan.exit_flows.tolist()
    q = NB.exit_plan(sc, xy, v0)        # the least-time flow at the same horizon: everyone planned too
    assert (q >= 0).all() and len(q) == n
