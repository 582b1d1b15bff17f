"""The plan of the bound simulated (docs/model.md §7 eq. 7.2: O follows the network bound's
exit plan, §13) and the queue-seeing route choice rule (§7 "Route choice", choice "queue").
No YADE: the behaviour layer alone."""
from __future__ import annotations

import os

import numpy as np

from evac.model import network_bound as NB
from evac.model.behaviour import Behaviour
from evac.model.params import RunParams
from evac.model.population import place_evacuees
from evac.model.scene import load_scene
from evac.model.streams import Streams

from conftest import SCENARIOS


def oracle(path, seed=1):
    scene = load_scene(path)
    rp = RunParams(seed=seed, policy="O", t_max=scene.t_max)
    streams = Streams(rp.seed)
    xy0, v0 = place_evacuees(scene, streams)
    return scene, xy0, v0, Behaviour(scene, rp, xy0, v0, streams.rng("compliance"))


def test_oracle_follows_the_network_plan():
    """O's plan is network_bound.exit_plan's (the least-time flow at the bound's horizon): the
    counts per exit match (every evacuee planned, as many as the bound's flow carries), and
    exactly the compliers planned elsewhere than their start-nearest exit are told (the
    follow mask, §7); the others keep choosing."""
    scene, xy0, v0, b = oracle(os.path.join(SCENARIOS, "corridor_left_crowd.toml"))
    plan = NB.exit_plan(scene, xy0, v0, dt=b.run.dt)
    flow = NB.network_bound(scene, xy0, v0, dt=b.run.dt).exit_flows
    assert (plan >= 0).all() and len(plan) == scene.count == sum(flow)
    counts = np.bincount(plan, minlength=len(scene.exits)).tolist()
    s = b.plan_summary
    assert s["source"] == "network"
    assert list(s["per_exit"].values()) == counts
    # the flow's loads, each evacuee matched to an exit by least total walking time (plans.match_loads)
    walk = b.walking(np.arange(b.n)) / b.v0[:, None]
    matched = b.matched(plan, np.full(b.n, -1))
    assert np.bincount(matched, minlength=len(scene.exits)).tolist() == counts
    rows = np.arange(b.n)
    assert walk[rows, matched].sum() <= walk[rows, plan].sum() - 1.0    # the raw decomposition crosses
    told = (matched != b.start_nearest) & b.signs.complier
    assert s["told"] == int(told.sum()) > 0
    assert (b.assigned[told] == matched[told]).all() and (b.assigned[~told] == -1).all()
    assert b.fixed.tolist() == told.tolist()


def test_match_loads_by_hand():
    """Loads {0: 1, 1: 2}; evacuee 0 is near exit 1, evacuees 1 and 2 near exit 0: the least-cost
    matching with those loads sends one of the near-0 pair to 0 (the nearer), the rest to 1."""
    from evac.model.plans import match_loads
    cost = np.array([[9.0, 1.0], [1.0, 5.0], [2.0, 3.0]])
    out = match_loads(cost, np.array([1, 0, 1]))
    assert out.tolist() == [1, 0, 1]                           # total 1 + 1 + 3 = 5 (the least)
    assert match_loads(cost, np.array([0, 1, 1])).tolist() == [1, 0, 1]   # only the loads matter
    assert match_loads(cost[:, :1], np.array([0, 0, 0])).tolist() == [0, 0, 0]


# ------------------------------------------------------------------ choice "queue" (§7 eq. 7.4)
def test_queue_costs_by_hand():
    """Two exits, flow 2 /s each; four evacuees at 2, 4, 6, 8 m from exit 0 (20 m from exit
    1), v0 = 1 m/s, all heading for exit 0. The one at 8 m has 3 ahead: tau = 8 + 3/2 = 9.5 s
    at exit 0, 20 + 0 = 20 s at exit 1; the one at 2 m has none ahead."""
    from evac.model.strategies import queue_costs
    walk = np.array([[2.0, 20.0], [4.0, 20.0], [6.0, 20.0], [8.0, 20.0]])
    tau, q = queue_costs(walk, np.ones(4), np.zeros(4, dtype=int), np.array([2.0, 2.0]))
    assert q[:, 0].tolist() == [0, 1, 2, 3] and q[:, 1].tolist() == [0, 0, 0, 0]
    assert tau[:, 0].tolist() == [2.0, 4.5, 7.0, 9.5] and tau[:, 1].tolist() == [20.0] * 4
    tau, _ = queue_costs(walk, np.ones(4), np.zeros(4, dtype=int), np.array([0.5, 2.0]), predict="max")
    assert tau[:, 0].tolist() == [2.0, 4.0, 6.0, 8.0]   # max(d/v, q/c): 3/0.5 = 6 < 8


def test_queue_choice_switches_with_hysteresis():
    """A known queue: an evacuee 5 m from exit 0 behind 30 others (flow 2 /s: 15 s of queue,
    tau_0 = 5 + 15 = 20 s) and 12 m from exit 1 with nobody ahead (tau_1 = 12 s; gain 8 s).
    With gain 3 s and dwell 3 s: its first choice is the best (exit 1). Chosen exit 0 at
    t = 0, it switches at the first step with t >= 3 s; with gain 10 s (> 8 s) never; as
    the queue shrinks to 19 ahead (tau_0 = 14.5 s, gain 2.5 s < 3 s) it stays."""
    from evac.model.strategies import hysteresis, queue_costs
    walk = np.vstack([np.column_stack([np.linspace(0.1, 4.9, 30), np.full(30, 30.0)]), [[5.0, 12.0]]])
    heading = np.zeros(31, dtype=int)
    tau, q = queue_costs(walk, np.ones(31), heading, np.array([2.0, 2.0]))
    me = tau[-1:]
    assert q[-1].tolist() == [30, 0] and me.tolist() == [[20.0, 12.0]]
    assert hysteresis(me, np.array([-1]), np.array([-np.inf]), 0.0, 3.0, 3.0)[0].tolist() == [1]
    cur, since = np.array([0]), np.array([0.0])
    for t in (0.5, 1.0, 2.5, 2.99):
        assert hysteresis(me, cur, since, t, 3.0, 3.0)[0].tolist() == [0]     # dwell not over
    choice, when = hysteresis(me, cur, since, 3.0, 3.0, 3.0)
    assert choice.tolist() == [1] and when.tolist() == [3.0]
    assert hysteresis(me, cur, since, 9.0, 10.0, 3.0)[0].tolist() == [0]      # gain 8 s < 10 s
    tau, _ = queue_costs(walk[11:], np.ones(20), heading[11:], np.array([2.0, 2.0]))
    assert tau[-1].tolist() == [14.5, 12.0]
    assert hysteresis(tau[-1:], cur, since, 9.0, 3.0, 3.0)[0].tolist() == [0]   # 2.5 s < 3 s: stays


class _B:
    """The parts of the behaviour layer choice "queue" reads (evac/model/behaviour.py)."""

    def __init__(self, walk, target, width=1.0, dt=0.01):
        from types import SimpleNamespace
        self.n, self._walk = len(walk), np.asarray(walk, dtype=float)
        self._alive = np.ones(self.n, dtype=bool)
        self.target, self.v0, self.k, self.events = np.asarray(target), np.ones(self.n), 0, None
        self.run = SimpleNamespace(dt=dt)
        self.scene = SimpleNamespace(exits=[SimpleNamespace(width=width)] * self._walk.shape[1])

    def walking(self, idx):
        return self._walk[idx]


def test_queue_rule_through_the_registry():
    """The registered rule on the case above, flow = capacity (1.3 /(m s) x 2 m = 2.6 /s): the
    last evacuee (tau_0 = 5 + 30/2.6 = 16.5 s, tau_1 = 12 s) first takes exit 1; told it heads
    for exit 0 (its choice reset), it keeps exit 0 until the dwell is over, then switches."""
    from evac.model.params import ModelParams, with_overrides
    from evac.model.strategies import CHOICE_RULES
    m = with_overrides(ModelParams(), {"choice": "queue", "queue.flow": "capacity"}, "test")
    cls = CHOICE_RULES.get("queue")
    rule = cls(m.params_of(cls))
    walk = np.vstack([np.column_stack([np.linspace(0.1, 4.9, 30), np.full(30, 30.0)]), [[5.0, 12.0]]])
    b = _B(walk, np.zeros(31, dtype=int), width=2.0)
    idx = np.arange(31)
    assert rule.nearest(b, idx, None)[-1] == 1
    assert np.isclose(rule.distance(b, idx[-1:], np.array([0]))[0], 5 + 30 / 2.6)
    assert np.isclose(rule.distance(b, idx[-1:], np.array([1]))[0], 12 - 3.0)   # its own choice, minus the gain
    rule.choice[-1], rule.since[-1] = 0, 0.0
    for k, want in ((100, 0), (299, 0), (300, 1)):      # dt 0.01 s: t = 1, 2.99, 3 s
        b.k = k
        assert rule.nearest(b, idx, None)[-1] == want


def test_oracle_plan_parameter_picks_the_measured_flow_plan():
    """O.plan = "plans": the older measured-flow min-makespan plan (evac/model/plans.py),
    every evacuee planned; the default is the network bound's (run.json oracle_plan source)."""
    scene = load_scene(os.path.join(SCENARIOS, "corridor_left_crowd.toml"), {"O.plan": "plans"})
    rp = RunParams(seed=1, policy="O", t_max=scene.t_max)
    streams = Streams(1)
    xy0, v0 = place_evacuees(scene, streams)
    b = Behaviour(scene, rp, xy0, v0, streams.rng("compliance"))
    assert b.plan_summary["source"] == "plans" and sum(b.plan_summary["per_exit"].values()) == scene.count


def test_least_time_plan_keeps_a_shared_door_to_the_near_exits():
    """Behind the shared door (scenes/scenarios/shared_bottleneck.toml, seed 1) the door passes
    at most 4.4 /s and the near exit group (1, 2) 6 /s, so the flow of least total exit time
    sends nobody on to the far group (3, 4); the maximum flow's arbitrary decomposition did
    (docs/model.md §7 eq. 7.2)."""
    scene = load_scene(os.path.join(SCENARIOS, "shared_bottleneck.toml"))
    xy0, v0 = place_evacuees(scene, Streams(1))
    q = NB.exit_plan(scene, xy0, v0)
    counts = np.bincount(q, minlength=4)
    assert counts.sum() == scene.count and counts[2] == counts[3] == 0 and min(counts[:2]) > 0.4 * scene.count
    p = NB.exit_plan(scene, xy0, v0, least_time=False)
    assert np.bincount(p, minlength=4)[2:].sum() > 0
