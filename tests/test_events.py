"""Scene events (docs/model.md §12): exits that close or open during a run.

Loader and round trip (no YADE), the sign display with closed exits (no YADE), then real
runs: a closed exit is never crossed, an opening one not before it opens, an evacuee
heading to an exit that closes turns round, after_evacuated fires after exactly that many,
events.csv and run.json, and RiMEA test 9 (two of four exits closed).
"""
import json
import os

import numpy as np
import pandas as pd
import pytest

from evac import columns as C
from evac.model.params import RunParams
from evac.model.scene import ExitEvent, Scene, SceneError, load_scene
from evac.model.signs import SignSystem
from evac.model.strategies import BOTH

from conftest import CORRIDOR, CROSSROAD, SCENES, TSCENES

CLOSES3 = os.path.join(SCENES, "corridor_exit3_closes.toml")
ONE_CLOSED = os.path.join(SCENES, "crossroad_one_closed.toml")
DT = 0.01


# ---------------------------------------------------------------- scene files (no YADE)

def test_example_scenes_load_with_their_events():
    s = load_scene(CLOSES3)
    assert s.events == (ExitEvent("close", "3", at=3.0),) and s.closed_at_start == ()
    base = load_scene(CORRIDOR)
    assert (s.exits, s.passages, s.signs, s.count) == (base.exits, base.passages, base.signs, base.count)
    x = load_scene(ONE_CLOSED)
    assert x.closed_at_start == ("2",) and x.events == ()
    assert load_scene(os.path.join(TSCENES, "two_ends_count.toml")).events == (
        ExitEvent("close", "east", after_evacuated=5),)


def test_scenes_without_events_have_none_and_their_data_is_unchanged():
    for path in (CORRIDOR, CROSSROAD):
        s = load_scene(path)
        assert s.events == () and s.closed_at_start == ()
        d = s.to_dict()
        assert "events" not in d and all("open" not in e for e in d["exits"])


@pytest.mark.parametrize("path", [CLOSES3, ONE_CLOSED, os.path.join(TSCENES, "two_ends_opens.toml"),
                                  os.path.join(TSCENES, "two_ends_count.toml")])
def test_to_dict_from_dict_round_trip_keeps_events_and_closed_exits(path):
    s = load_scene(path)
    d = s.to_dict()
    back = Scene.from_dict(json.loads(json.dumps(d)))
    assert back.events == s.events and back.closed_at_start == s.closed_at_start
    assert back.to_dict() == d


def test_from_dict_checks_events_like_the_file():
    d = load_scene(CLOSES3).to_dict()
    d["events"] = [{"at": 3.0, "close_exit": "9"}]
    with pytest.raises(SceneError, match=r"events\[0\]\.close_exit: unknown exit '9'"):
        Scene.from_dict(d)


def test_exit_open_must_be_a_boolean(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(open(ONE_CLOSED).read().replace("open = false", 'open = "no"'))
    with pytest.raises(SceneError, match=r"exits\[1\]\.open: must be true or false"):
        load_scene(p)


def test_closure_knowledge_is_checked():
    with pytest.raises(SceneError, match=r"closure_knowledge.*must be one of everyone, on_sight"):
        load_scene(CLOSES3, {"closure_knowledge": "telepathy"})
    with pytest.raises(SceneError, match=r"closure_sight' must be > 0"):
        load_scene(CLOSES3, {"closure_knowledge": "on_sight", "closure_sight": 0.0})
    m = load_scene(CLOSES3).model
    assert (m.closure_knowledge, m.closure_sight) == ("everyone", 2.0)


# ---------------------------------------------------------------- signs with closed exits (no YADE)

def _corridor_signs(policy="B", threshold=0.0):
    s = load_scene(CORRIDOR)
    ss = SignSystem(s.signs, s.exit_names, policy, threshold, "in_arm", 1.0, None, 4)
    return s, ss


def test_a_sign_never_shows_a_closed_exit():
    s, ss = _corridor_signs()
    xy = np.array([[1.0, 1.5], [14.0, 1.5], [20.0, 1.5], [27.0, 1.5]])   # 1: inside the centre sign
    alive = np.ones(4, dtype=bool)
    closed = np.zeros(6, dtype=bool)
    ss.closed = closed

    def dist_to(i, e):
        return np.where(closed[e], np.inf, np.zeros(len(i)))
    closed[2] = True                                    # exit "3" (centre sign's route 0)
    t = ss.update(0.0, xy, alive, nearest=np.array([0, 3, 4, 5]), dist_to=dist_to)
    assert ss.display.tolist() == [BOTH, 1, BOTH]       # the centre sign shows exit "4" only
    assert t[1] == 3                                   # who enters it is sent to "4"
    closed[3] = True                                    # now "3" and "4" are both closed
    t = ss.update(0.1, xy, alive, nearest=np.array([0, 1, 4, 5]), dist_to=dist_to)
    assert ss.display.tolist() == [BOTH, BOTH, BOTH]
    assert t[1] == 1                                   # the decided one goes to the nearest open exit
    assert ss.target[1] == 1


def test_a_decided_evacuee_whose_exit_closes_takes_the_signs_other_exit():
    s, ss = _corridor_signs("A")
    xy = np.array([[4.6, 1.5], [1.0, 1.5], [20.0, 1.5], [27.0, 1.5]])
    alive = np.ones(4, dtype=bool)
    d = np.array([1.0, 2.0, 9.0, 9.0, 9.0, 9.0])
    t = ss.update(0.0, xy, alive, nearest=np.zeros(4, dtype=int), dist_to=lambda i, e: d[e])
    assert t[0] == 0 and ss.decided_at[0] == 0          # decided at the left sign for exit "1"
    ss.closed = np.array([True, False, False, False, False, False])
    t = ss.update(0.1, xy, alive, nearest=np.full(4, 4), dist_to=lambda i, e: d[e])
    assert t[0] == 1 and ss.display[0] == 1             # the sign's other exit, "2"


# ---------------------------------------------------------------- runs (YADE)

def _run(path, tmp_path, seed=1, t_max=None, **over):
    from evac.run.simulation import simulate
    scene = load_scene(path, over or None)
    meta = simulate(scene, RunParams(seed=seed, t_max=t_max or scene.t_max), str(tmp_path))
    agents = pd.read_csv(tmp_path / C.AGENTS_CSV, dtype={C.EXIT: str})
    ev = (pd.read_csv(tmp_path / C.EVENTS_CSV, dtype={C.EVENT_TARGET: str})
          if (tmp_path / C.EVENTS_CSV).exists() else None)
    return scene, meta, agents, ev


@pytest.mark.yade
def test_closed_exit_is_never_crossed_after_it_closes_and_everyone_gets_out(tmp_path):
    scene, meta, agents, ev = _run(CLOSES3, tmp_path, seed=1)
    assert meta["status"] == "completed" and meta["evacuated"] == 250
    through3 = agents[agents[C.EXIT] == "3"][C.T_EXIT]
    assert len(through3) >= 1 and through3.max() <= 3.0 + DT + 1e-9
    assert agents[C.EXIT].isin(["1", "2", "4", "5", "6"]).sum() == 250 - len(through3)
    assert ev.values.tolist() == [[3.0, "close_exit", "3"]]
    assert meta["events"] == [{"t": 3.0, "event": "close_exit", "target": "3"}]
    assert meta["scene_data"]["events"] == [{"at": 3.0, "close_exit": "3"}]


@pytest.mark.yade
def test_exit_closed_from_the_start_is_never_crossed_and_the_sign_never_shows_it(tmp_path):
    scene, meta, agents, ev = _run(ONE_CLOSED, tmp_path, seed=2)
    assert meta["status"] == "completed" and (agents[C.EXIT] == "1").all()
    signs = pd.read_csv(tmp_path / C.SIGNS_CSV, dtype={C.DISPLAY: str})
    assert set(signs[C.DISPLAY]) == {"1"}
    assert ev.values.tolist() == [[0.0, "close_exit", "2"]]


@pytest.mark.yade
def test_exit_that_opens_is_never_crossed_before(tmp_path):
    scene, meta, agents, ev = _run(os.path.join(TSCENES, "two_ends_opens.toml"), tmp_path)
    assert meta["status"] == "completed"
    east = agents[agents[C.EXIT] == "east"][C.T_EXIT]
    assert len(east) >= 5 and east.min() > 2.0         # used, but only once open
    assert ev.values.tolist() == [[0.0, "close_exit", "east"], [2.0, "open_exit", "east"]]


@pytest.mark.yade
def test_evacuee_heading_to_an_exit_that_closes_turns_round(tmp_path):
    scene, meta, agents, ev = _run(os.path.join(TSCENES, "two_ends_closes.toml"), tmp_path)
    (a,) = agents.itertuples()
    assert a.exit == "west" and meta["status"] == "completed"
    # it walked towards "east" for 1 s (x0 -> about x0 + 0.7 v0), then all the way back
    assert a.t_exit > 1.0 + (a.x0 + 0.5 * a.v0) / a.v0
    assert a.t_exit < 1.0 + (a.x0 + 1.0 * a.v0) / a.v0 + 1.5


@pytest.mark.yade
def test_on_sight_evacuee_walks_on_until_it_sees_the_closed_exit(tmp_path):
    """closure_knowledge = "on_sight": it learns of the closure only within closure_sight
    (0.5 m) of exit "east", so it walks on for about 1.5 m more and back (docs/model.md §12)."""
    path = os.path.join(TSCENES, "two_ends_closes.toml")
    _, _, now, _ = _run(path, tmp_path / "everyone")
    _, meta, seen, ev = _run(path, tmp_path / "on_sight", closure_knowledge="on_sight", closure_sight=0.5)
    (a,), (b,) = now.itertuples(), seen.itertuples()
    assert a.exit == b.exit == "west" and meta["status"] == "completed"
    assert (b.x0, b.v0) == (a.x0, a.v0)
    # from x(1 s) = x0 + 0.71 v0 s on: on to x = 11.5 - r-ish and back, at v0
    extra = 2 * (12.0 - 0.5 - (a.x0 + 0.71 * a.v0)) / a.v0
    assert b.t_exit - a.t_exit == pytest.approx(extra, abs=0.6)
    assert ev.values.tolist() == [[1.0, "close_exit", "east"]]


@pytest.mark.yade
def test_after_evacuated_fires_after_exactly_that_many(tmp_path):
    scene, meta, agents, ev = _run(os.path.join(TSCENES, "two_ends_count.toml"), tmp_path)
    assert meta["status"] == "completed" and meta["evacuated"] == 20
    ((t_ev, name, target),) = ev.values.tolist()
    assert (name, target) == ("close_exit", "east")
    t = np.sort(agents[C.T_EXIT].to_numpy())
    assert t_ev == t[4]                                 # the step the fifth one got out
    assert (t < t_ev).sum() < 5 <= (t <= t_ev).sum()
    east = agents[agents[C.EXIT] == "east"][C.T_EXIT]
    assert len(east) >= 5 and east.max() <= t_ev + DT + 1e-9
    assert (agents[C.EXIT] == "west").sum() == 20 - len(east)


@pytest.mark.yade
def test_no_events_csv_without_events(tmp_path):
    scene, meta, agents, ev = _run(os.path.join(TSCENES, "straight.toml"), tmp_path, t_max=20.0)
    assert ev is None and "events" not in meta
    assert sorted(os.listdir(tmp_path)) == [C.AGENTS_CSV, C.EXITS_CSV, C.RUN_JSON]


@pytest.mark.yade
def test_closed_exit_box_stops_a_pushed_evacuee_and_opening_lets_it_through():
    """World.close_exit puts a wall box in the opening (docs/model.md §12); open_exit erases it."""
    from evac.engine.yade_bridge import World
    from evac.model.events import ExitEvents
    scene = load_scene(os.path.join(TSCENES, "two_ends_closes.toml"))
    m = scene.model
    w = World(m, DT, scene.walls(), np.array([[11.0, 1.5]]), scene.wall_thickness)
    east = scene.exit_index("east")
    w.close_exit(east, ExitEvents(scene, DT).box(east))

    def push(world):
        world.read_state()
        world.apply_forces(np.array([[m.thrust_max, 0.0]]))
    w.run(push, 300)                                     # 3 s of full thrust against the box
    (x, y), _ = w.body_state(0)
    assert 12.0 - m.radius - 0.02 < x < 12.0 - m.radius + 0.02 and y == pytest.approx(1.5)
    xy, _ = w.read_state()
    assert xy.shape == (1, 2) and xy[0, 0] == pytest.approx(x)   # the box is not read as an evacuee
    w.open_exit(east)
    w.run(push, 100)
    (x, _), _ = w.body_state(0)
    assert x > 12.0 + m.radius                          # through the opening


@pytest.mark.yade
def test_rimea_9_two_of_four_exits_closed_takes_about_twice_as_long(tmp_path):
    """RiMEA test 9 (30 m x 20 m room, four 1 m exits; 300 evacuees here, not 1000):
    with exits 1 and 2 closed from the start the evacuation takes 1.6-2.4 times as long."""
    _, m4, a4, _ = _run(os.path.join(TSCENES, "rimea9.toml"), tmp_path / "four")
    _, m2, a2, ev = _run(os.path.join(TSCENES, "rimea9_two_closed.toml"), tmp_path / "two")
    assert m4["status"] == m2["status"] == "completed"
    assert set(a2[C.EXIT]) == {"3", "4"} and set(a4[C.EXIT]) == {"1", "2", "3", "4"}
    ratio = m2["completion_time"] / m4["completion_time"]
    assert 1.6 <= ratio <= 2.4, ratio


# ---------------------------------------------------------------- fig. 9 (no YADE)

def test_fig9_closed_exits_at_a_time():
    from postprocess.fig9 import compute_closed_exits
    ev = pd.DataFrame({C.T: [0.0, 3.0, 5.0, 8.0], C.EVENT: ["close_exit", "close_exit", "open_exit", "close_exit"],
                       C.EVENT_TARGET: ["2", "3", "2", "2"]})
    assert list(compute_closed_exits(ev, 0.0)) == ["2"]
    assert list(compute_closed_exits(ev, 4.0)) == ["2", "3"]
    assert list(compute_closed_exits(ev, 6.0)) == ["3"]
    assert list(compute_closed_exits(ev, 9.0)) == ["3", "2"]
    assert compute_closed_exits(ev, 9.0) == {"3": 3.0, "2": 8.0}   # since when (the figures' label)
    assert list(compute_closed_exits(None, 9.0)) == [] and list(compute_closed_exits(ev.iloc[:0], 9.0)) == []


def test_a_decided_evacuee_unaware_of_the_closure_keeps_its_exit():
    """closure_knowledge = "on_sight": only those who know (SignSystem.knows) re-route."""
    s, ss = _corridor_signs("A")
    xy = np.array([[4.6, 1.5], [4.7, 1.5], [20.0, 1.5], [27.0, 1.5]])
    alive = np.ones(4, dtype=bool)
    d = np.array([1.0, 2.0, 9.0, 9.0, 9.0, 9.0])
    ss.update(0.0, xy, alive, nearest=np.zeros(4, dtype=int), dist_to=lambda i, e: d[e])
    assert ss.target[:2].tolist() == [0, 0]
    xy[:2, 1] = 5.0                                     # both walked up the arm to exit "1"
    ss.closed = np.array([True, False, False, False, False, False])
    ss.knows = np.zeros((4, 6), dtype=bool)
    ss.knows[1, 0] = True                               # only evacuee 1 has seen it closed
    t = ss.update(0.1, xy, alive, nearest=np.full(4, 4), dist_to=lambda i, e: d[e])
    assert t[:2].tolist() == [0, 1]
