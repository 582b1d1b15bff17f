"""Shared sign policies (docs/model.md §7 "Shared policies"): C cooperative signs (eq. 7.1),
J joint re-assignment (eq. 7.3), the clear-way rule, count noise; O the oracle (eq. 7.2)
through a run. Synthetic two-crossroad layout, straight-line distances as the geodesic."""
import dataclasses
import json

import numpy as np
import pandas as pd
import pytest

from evac.model.geometry import Rect, Route, Sign
from evac.model.signs import BOTH, OTHER, Situation, SignSystem
from evac.model.strategies import POLICIES

from conftest import CORRIDOR, RUN_SH
import subprocess

# main passage y in [0, 3]; crossroad L at x in [0, 2.5], crossroad R at x in [10, 12.5];
# exits "1"/"2" above/below L, "3"/"4" above/below R, each 3.5 m from the passage
L_AREA, R_AREA = Rect(0.0, 2.5, 0.0, 3.0), Rect(10.0, 12.5, 0.0, 3.0)
SIGNS = (Sign("L", L_AREA, (Route("1", Rect(0.0, 2.5, 3.0, 6.5)), Route("2", Rect(0.0, 2.5, -3.5, 0.0)))),
         Sign("R", R_AREA, (Route("3", Rect(10.0, 12.5, 3.0, 6.5)), Route("4", Rect(10.0, 12.5, -3.5, 0.0)))))
EXITS = ["1", "2", "3", "4"]
EXIT_XY = np.array([[1.25, 6.5], [1.25, -3.5], [11.25, 6.5], [11.25, -3.5]])
CENTRES = np.array([[1.25, 1.5], [11.25, 1.5]])
CAP = np.array([2.0, 2.0, 2.0, 2.0])
SPEED = 1.0


def dist(xy):
    return np.linalg.norm(np.asarray(xy, float).reshape(-1, 2)[:, None] - EXIT_XY[None], axis=2)


def system(xy, policy="C", compliance=1.0, margin=1.0, predict="max", plan=None, noise=None):
    xy = np.asarray(xy, float)
    n = len(xy)
    cls = POLICIES.get(policy)
    mine = {"margin": margin, "predict": predict} if policy == "C" else {}   # C's own parameters (§11)
    rule = cls(np.inf, dataclasses.replace(cls.params, **mine) if cls.params is not None else None)
    ss = SignSystem(SIGNS, EXITS, rule, np.inf, "in_arm", compliance, np.random.default_rng(0), n)
    ss.situation = Situation(
        sign_dist=dist(CENTRES), capacity=CAP, speed=SPEED, v0=np.full(n, SPEED),
        exit_sign=np.array([0, 0, 1, 1]), distance=lambda i: dist(state["xy"][i]),
        distance_to=lambda i, e: dist(state["xy"][i])[np.arange(len(i)), e],
        plan=plan or (lambda a, f, t0, walk=None: np.argmin(a, axis=1)), noise=noise or (lambda c: c))
    state = {"xy": xy}
    return ss, state


def step(ss, state, t, xy):
    state["xy"] = xy = np.asarray(xy, float)
    return ss.update(t, xy, np.ones(len(xy), bool), dist(xy))


def crowd_at_left(n_queue, entrant=(0.3, 1.5)):
    """n_queue evacuees in L's upper and lower arms (heading for 1 and 2), one entrant
    coming from the left into L's area."""
    up = [(0.4 + 0.15 * (k % 12), 3.3 + 0.25 * (k // 12)) for k in range(n_queue // 2)]
    low = [(0.4 + 0.15 * (k % 12), -0.3 - 0.25 * (k // 12)) for k in range(n_queue - n_queue // 2)]
    return np.array(up + low + [entrant])


def tau_by_hand(q, sign, predict="max"):
    """eq. 7.1 for sign ``sign``: max (or sum) of walk d_se / v and (q_e + 1) / c_e."""
    walk = dist(CENTRES)[sign] / SPEED
    wait = (np.asarray(q, float) + 1) / CAP
    return np.maximum(walk, wait) if predict == "max" else walk + wait


def test_registered_with_what_they_sense():
    for name in ("C", "O", "J"):
        cls = POLICIES.get(name)
        assert cls.senses and not cls.uses_threshold
    assert POLICIES.get("C").shares and POLICIES.get("J").shares and POLICIES.get("O").plans_at_start


def test_c_balanced_shows_both():
    """Few evacuees: walking dominates, the own exits tie: both directions (as A)."""
    xy = crowd_at_left(4)
    ss, st = system(xy)
    tgt = step(ss, st, 0.0, xy)
    assert ss.shown.tolist() == [BOTH, BOTH]
    assert tgt[-1] in (0, 1)                      # the entrant takes its nearer own exit


def test_c_sends_to_the_other_crossroad_when_faster():
    """40 queue at L's exits: tau = (20 + 1)/2 = 10.5 s each against walking 10 + 5 = ~11.2 s
    to R's exits... with 60 in the queue: 15.5 s > 11.2 s: L shows exit 3 (R's upper)."""
    xy = crowd_at_left(60)
    ss, st = system(xy)
    q = np.bincount(np.argmin(dist(xy), axis=1), minlength=4)
    tau = tau_by_hand(q, 0)
    assert tau[2] + 1.0 < min(tau[0], tau[1])     # by hand: exit 3 (index 2) is faster
    tgt = step(ss, st, 0.0, xy)
    assert ss.shown[0] == 2 and ss.display[0] == OTHER
    assert tgt[-1] == 2 and ss.redirected[-1]     # the entrant from the left walks on to R


def test_c_entrant_walking_away_is_not_turned_back():
    """An entrant coming into L from R's side (nearer exit 3 than L's centre is) would walk
    back head-on into the crowd: it takes its nearer own exit instead."""
    xy = crowd_at_left(60, entrant=(2.3, 1.5))
    ss, st = system(xy)
    tgt = step(ss, st, 0.0, xy)
    assert ss.shown[0] == 2 and tgt[-1] in (0, 1)


def test_c_way_not_clear_no_remote_exit():
    """Someone between the crossroads walking to L's exits: L may not send anyone to R."""
    xy = np.vstack([crowd_at_left(60), [(6.0, 1.5)]])
    ss, st = system(xy)
    step(ss, st, 0.0, xy)
    assert ss.shown[0] != 2 and ss.shown[0] != 3
    assert not ss.clear_way(np.arange(len(xy)), np.argmin(dist(xy), axis=1))[0, 2:].any()


def test_c_one_own_exit_overloaded_shows_the_other():
    xy = np.vstack([[(0.4 + 0.1 * k, 3.5 + 0.2 * (k % 5)) for k in range(30)], [(0.3, 1.5)]])
    ss, st = system(xy, margin=1.0)
    step(ss, st, 0.0, xy)
    q = np.bincount(np.argmin(dist(xy), axis=1), minlength=4)
    tau = tau_by_hand(q, 0)
    assert tau[0] > tau[1] + 1.0
    assert ss.shown[0] == 1                       # L's lower exit


def test_c_sum_reading_and_closed_exit():
    xy = crowd_at_left(60)
    ss, st = system(xy, predict="sum")
    step(ss, st, 0.0, xy)
    q = np.bincount(np.argmin(dist(xy), axis=1), minlength=4)
    tau = tau_by_hand(q, 0, "sum")
    best = int(np.argmin(tau))
    assert ss.shown[0] == (best if tau[best] + 1 < min(tau[:2]) else BOTH)
    ss, st = system(xy)
    ss.closed = np.array([False, False, True, False])
    step(ss, st, 0.0, xy)
    assert ss.shown[0] == 3                       # exit 3 closed: R's lower exit 4


def test_c_non_compliers_take_their_nearer():
    xy = crowd_at_left(60)
    ss, st = system(xy, compliance=0.0)
    tgt = step(ss, st, 0.0, xy)
    assert ss.shown[0] == 2 and tgt[-1] in (0, 1)


def test_j_quota_redirects_exactly_the_planned_number():
    """The plan sends 3 of L's coming entrants to exit 3: L shows exit 3 until 3 followers
    were redirected there, then both directions."""
    xy = np.array([(-3.0 - k, 2.0) for k in range(8)])          # all walking in from the left, nearer exit 1
    planned = np.array([2, 2, 2, 0, 0, 0, 0, 0])

    def plan(arrival, fixed, t0, walk=None):
        assert arrival.shape == (8, 4) and (fixed == -1).all() and t0 == 0.0
        return planned

    ss, st = system(xy, policy="J", plan=plan)
    step(ss, st, 0.0, xy)
    assert ss.rule.quota[0].tolist() == [0, 0, 3, 0] and ss.shown[0] == 2
    inside = xy.copy()
    inside[:2] = [(0.3, 1.5), (0.3, 1.2)]                       # two enter L
    step(ss, st, 0.1, inside)
    assert ss.target[:2].tolist() == [2, 2] and ss.rule.quota[0, 2] == 1
    inside[2] = (0.3, 1.8)
    step(ss, st, 0.2, inside)
    assert ss.target[2] == 2 and ss.rule.quota[0, 2] == 0
    inside[3] = (0.3, 1.4)
    step(ss, st, 0.3, inside)
    assert ss.shown[0] == BOTH and ss.target[3] in (0, 1)
    assert ss.rule.plans == 1


def test_count_noise_changes_what_b_sees_only():
    ss = SignSystem(SIGNS, EXITS, "B", 1.0, "in_arm", 1.0, np.random.default_rng(0), 3)
    rng = np.random.default_rng(5)
    ss.seen = lambda c: np.rint(c * rng.uniform(0.8, 1.2, c.shape)).astype(int)
    xy = np.array([(1.0, 4.0), (1.2, 4.5), (1.0, -1.0)])
    ss.update(0.0, xy, np.ones(3, bool), dist(xy))
    assert ss.counts[0].tolist() == [2, 1]         # the true counts are recorded


@pytest.mark.yade
@pytest.mark.parametrize("policy", ["C", "J"])
def test_shared_policies_run_on_the_corridor(tmp_path, policy):
    """A whole run: counts add up, every display row names an exit of the scene."""
    out = tmp_path / policy
    subprocess.run([str(RUN_SH), "simulate", str(CORRIDOR), "--out", str(out), "--policy", policy,
                    "--seed", "2", "--t-max", "40"], check=True, capture_output=True)
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "completed" and meta["evacuated"] == 250
    signs = pd.read_csv(out / "signs.csv", dtype={"display": str})
    assert set(signs.display) <= {"both", "1", "2", "3", "4", "5", "6"}
    agents = pd.read_csv(out / "agents.csv")
    assert agents.exit.notna().all()


@pytest.mark.yade
def test_oracle_compliers_follow_the_plan(tmp_path):
    """O (eq. 7.2) on the unequal-width corridor: the plan moves some evacuees off their
    nearest exit; each of them leaves by its planned exit and never decides at a sign; the
    others choose as with A (a sign shows both directions: nobody is redirected)."""
    from conftest import SCENARIOS
    import os
    from evac.model.behaviour import Behaviour
    from evac.model.params import RunParams
    from evac.model.population import place_evacuees
    from evac.model.scene import load_scene
    from evac.model.streams import Streams
    path = os.path.join(SCENARIOS, "corridor_unequal_widths.toml")
    scene = load_scene(path)
    streams = Streams(2)
    xy0, v0 = place_evacuees(scene, streams)
    b = Behaviour(scene, RunParams(policy="O", seed=2).validate(), xy0, v0, streams.rng("compliance"))
    told = b.assigned >= 0
    assert 0 < told.sum() < len(told)
    assert (b.assigned[told] != b.start_nearest[told]).all()
    out = tmp_path / "O"
    subprocess.run([str(RUN_SH), "simulate", path, "--out", str(out), "--policy", "O",
                    "--seed", "2", "--t-max", "60"], check=True, capture_output=True)
    meta = json.loads((out / "run.json").read_text())
    assert meta["status"] == "completed"
    agents = pd.read_csv(out / "agents.csv", dtype={"exit": str, "sign": str})
    names = np.array([e.name for e in scene.exits])
    assert (agents.exit.to_numpy()[told] == names[b.assigned[told]]).all()
    assert agents.sign[told].isna().all()               # never decided at a sign
    assert agents.redirected.sum() == 0                 # the signs showed both directions


# ---------------------------------------------------------------- plans (eq. 7.2, 7.3)
def test_flow_by_width_is_the_measured_mean_flow():
    """evac/model/plans.py FLOW_BY_WIDTH: the mean flows of results/capacity.json."""
    from conftest import ROOT
    from evac.model.plans import FLOW_BY_WIDTH, exit_flow
    import os
    with open(os.path.join(ROOT, "results", "capacity.json")) as f:
        measured = {round(w["width_m"], 3): w["flow_mean"] for w in json.load(f)["widths"]}
    assert {w: pytest.approx(f, abs=5e-4) for w, f in FLOW_BY_WIDTH} == measured
    assert exit_flow(1.3) == pytest.approx(measured[1.3], abs=5e-4)
    assert exit_flow(1.55) == pytest.approx((measured[1.3] + measured[1.8]) / 2, abs=5e-4)
    assert exit_flow(0.45) == pytest.approx(measured[0.9] / 2, abs=5e-4)   # proportional beyond


def test_plan_nearest_unless_full_and_no_crossing():
    """Two exits 10 m apart on a line, 10 evacuees between them at 1 m/s, flow 1/s each: T
    from the min-makespan program; exit 0 is nearest to 8 of them but passes at most 1 + T
    of them; the plan keeps the nearest at exit 0 and moves the ones nearest the boundary,
    so no two swap sides (the exits' evacuees are contiguous along the line)."""
    from evac.model.bound import min_makespan
    from evac.model.plans import plan
    x = np.array([0.5, 1, 1.5, 2, 2.5, 3, 3.5, 4, 8, 9])
    walk = np.column_stack([x, 10 - x])
    arrival = walk / 1.0
    flow = np.array([1.0, 1.0])
    wins = [[(0.0, np.inf)], [(0.0, np.inf)]]
    got = plan(arrival, flow, wins, distance=walk)
    T = min_makespan(arrival, flow, wins).feasible_s
    K = 1 + np.floor(flow * T)
    assert np.bincount(got, minlength=2).tolist()[0] <= K[0] and np.bincount(got, minlength=2)[1] <= K[1]
    order = got[np.argsort(x)]
    assert (np.diff(order) >= 0).all()            # exit 0 for a left block, exit 1 for the rest
    assert got[0] == 0 and got[-1] == 1


def test_plan_keeps_fixed_and_avoids_an_exit_about_to_close():
    from evac.model.plans import CLOSE_MARGIN, plan
    walk = np.array([[1.0, 5.0], [1.5, 5.0], [2.0, 5.0]])
    wins = [[(0.0, 1.0 + CLOSE_MARGIN)], [(0.0, np.inf)]]     # exit 0 closes at 1 + margin
    got = plan(walk, np.array([5.0, 5.0]), wins, fixed=np.array([-1, 1, -1]), distance=walk)
    assert got[1] == 1                            # fixed
    assert got[0] == 0                            # reaches exit 0 at 1 s, CLOSE_MARGIN before it closes
    assert got[2] == 1                            # at 2 s: too late for exit 0
