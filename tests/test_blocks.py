"""Blocks of passage (docs/model.md §12): a rectangle that becomes impassable at time ``at``.

Loader (no YADE): parsed, round trip, a block that leaves a way out loads; the refusals
are files in tests/scenes/bad/ (tests/test_scene.py BAD_CASES). Navigation (no YADE): the
fields with the block as a hole give no way through it, windowed fields agree with whole
ones. Runs (YADE): the wall body appears only once nobody's disc overlaps the block and
nobody's centre is inside it afterwards; evacuees re-route to the far exit; events.csv;
Fig. 9 and the animation draw the blocks.
"""
import json
import os

import numpy as np
import pandas as pd
import pytest

from evac import columns as C
from evac.model.events import disc_overlaps
from evac.model.geometry import Rect
from evac.model.navigation import UNREACHED, build_navigation
from evac.model.params import RunParams
from evac.model.scene import BlockEvent, Scene, SceneError, load_scene

from conftest import CORRIDOR, TSCENES

TWO_ENDS = os.path.join(TSCENES, "two_ends_block.toml")
OCCUPIED = os.path.join(TSCENES, "block_occupied.toml")
BAD = os.path.join(TSCENES, "bad")
DT = 0.01


# ---------------------------------------------------------------- scene files (no YADE)

def test_block_events_load_and_round_trip():
    s = load_scene(TWO_ENDS)
    assert s.blocks == (BlockEvent(Rect(10.0, 10.6, 0.0, 3.0), 0.5),) and s.events == ()
    assert s.blocks[0].target == "10,10.6,0,3"
    d = s.to_dict()
    assert d["events"] == [{"at": 0.5, "block": {"x": [10.0, 10.6], "y": [0.0, 3.0]}}]
    back = Scene.from_dict(json.loads(json.dumps(d)))
    assert back.blocks == s.blocks and back.to_dict() == d


def test_scenes_without_blocks_have_none():
    s = load_scene(CORRIDOR)
    assert s.blocks == () and "events" not in s.to_dict()


def test_a_block_of_one_arm_loads_but_both_arms_are_refused(tmp_path):
    text = open(os.path.join(BAD, "block_cuts_off.toml")).read()
    one = text[:text.rindex("[[events]]")]        # only the block of the upper arm
    p = tmp_path / "one.toml"
    p.write_text(one)
    assert load_scene(p).blocks == (BlockEvent(Rect(5.25, 7.75, 4.0, 5.0), 5.0),)
    with pytest.raises(SceneError, match=r"events\[1\]\.block: .*cut off"):
        load_scene(os.path.join(BAD, "block_cuts_off.toml"))


def test_a_gap_narrower_than_a_disc_cuts_off(tmp_path):
    """A block across the corridor leaving 0.4 m (< 2 r = 0.43 m) at the side: evacuees west
    of it are cut off from the only exit "east"."""
    text = open(TWO_ENDS).read().replace(
        '[[exits]]\nname = "west"\nat = [0.0, 1.5]\nwidth = 1.3\n\n', "")
    ok = text.replace("y = [0.0, 3.0] }", "y = [0.0, 2.5] }")          # a 0.5 m gap: passable
    p = tmp_path / "ok.toml"
    p.write_text(ok)
    assert load_scene(p).blocks[0].rect == Rect(10.0, 10.6, 0.0, 2.5)
    p.write_text(text.replace("y = [0.0, 3.0] }", "y = [0.0, 2.6] }"))
    with pytest.raises(SceneError, match=r"events\[0\]\.block: .*spawn region 0 .*cut off from every "
                                         r"exit open at t = 0\.5 s"):
        load_scene(p)


def test_a_block_where_only_a_closed_exit_remains_is_refused(tmp_path):
    """The block cuts the way to "east"; "west" is closed from t = 0.2 s: no way out."""
    p = tmp_path / "s.toml"
    p.write_text(open(TWO_ENDS).read().replace("[[events]]\nat = 0.5",
                                               '[[events]]\nat = 0.2\nclose_exit = "west"\n\n[[events]]\nat = 0.5'))
    with pytest.raises(SceneError, match=r"events\[1\]\.block: .*cut off"):
        load_scene(p)


def test_disc_overlap_of_a_rectangle():
    r = Rect(6.0, 7.0, 0.0, 2.0)
    xy = np.array([[5.8, 1.0], [5.78, 1.0], [6.5, 2.2], [6.5, 2.22], [7.15, 2.15], [7.16, 2.16], [6.5, 1.0]])
    assert disc_overlaps(r, xy, 0.215).tolist() == [True, False, True, False, True, False, True]


# ---------------------------------------------------------------- navigation (no YADE)

def _nav(scene, holes=(), reach=0.0):
    m = scene.model
    return build_navigation(scene.passages, scene.exits, clearance=m.radius, spacing=m.nav_spacing,
                            reach=reach, holes=holes)


def test_field_with_the_block_gives_no_way_through_it():
    s = load_scene(TWO_ENDS)
    block = s.blocks[0].rect
    free, held = _nav(s), _nav(s, holes=(block,))
    west, east = 0, 1
    p = np.array([[8.0, 1.5], [9.5, 1.2], [4.0, 1.8]])   # west of the block
    d0, d1 = free.distance(p), held.distance(p)
    np.testing.assert_allclose(d0[:, east], 12.0 - p[:, 0], rtol=0.01)
    assert (d1[:, east] >= 0.5 * UNREACHED).all()          # cut off from "east"
    np.testing.assert_allclose(d1[:, west], d0[:, west], rtol=1e-9)
    assert (held.nearest(p) == west).all() and free.nearest(p).tolist() == [east, east, west]
    q = np.array([[11.2, 1.5]])                             # east of the block: still "east"
    assert held.nearest(q).tolist() == [east] and held.distance(q)[0, east] < 1.0
    # the heading west of the block points west
    e = held.direction(p[:2], np.array([east, west]))
    assert e[1, 0] < -0.9


def test_field_with_a_partial_block_goes_round_it():
    """Block x = [6, 7], y = [0, 2] in a 3 m corridor: from (8, 0.5) to exit "west" the way
    goes up through the 1 m gap, longer than straight on."""
    s = load_scene(OCCUPIED)
    block = s.blocks[0].rect
    p = np.array([[8.0, 0.5], [8.0, 1.0]])
    d0 = _nav(s).distance(p)[:, 0]
    d1 = _nav(s, holes=(block,)).distance(p)[:, 0]
    np.testing.assert_allclose(d0, p[:, 0], rtol=0.01)
    assert (d1 > d0 + 0.5).all() and (d1 < d0 + 1.5).all()
    # the detour: over the block's corners kept one radius off (y = 2 + r), then to the
    # exit line (x = 0, y up to 2.15): 8.99 and 8.57 m against 9.08 and 8.65 m on the grid
    c = 2.0 + s.model.radius
    detour = np.hypot(8.0 - 7.0, c - p[:, 1]) + 1.0 + np.hypot(6.0, c - 2.15)
    assert (d1 > detour).all() and (d1 < detour + 0.2).all()


def test_windowed_fields_with_a_block_agree_with_whole_fields(tmp_path):
    """A 40 m corridor with exits at both ends and a block x = [19, 20], y = [0, 2]:
    fields on windows of reach 25 m equal the whole-scene fields within the reach."""
    text = open(OCCUPIED).read().replace("x = [0.0, 12.0]", "x = [0.0, 40.0]").replace(
        "[[spawn]]", '[[exits]]\nname = "east"\nat = [40.0, 1.5]\nwidth = 1.3\n\n[[spawn]]').replace(
        "x = [6.0, 7.0]", "x = [19.0, 20.0]")
    p = tmp_path / "long.toml"
    p.write_text(text)
    s = load_scene(p)
    block = s.blocks[0].rect
    whole = _nav(s, holes=(block,))
    win = _nav(s, holes=(block,), reach=25.0)
    assert whole.whole and not win.whole
    rng = np.random.default_rng(3)
    q = np.column_stack([rng.uniform(0.3, 39.7, 600), rng.uniform(0.3, 2.7, 600)])
    q = q[~disc_overlaps(block, q, s.model.radius + 0.1)]
    dw, dv = whole.distance(q), win.distance(q)
    ok = np.isfinite(dv)
    assert ok.sum() > 600 and (~ok).sum() > 100
    np.testing.assert_allclose(dv[ok], dw[ok], rtol=1e-12, atol=1e-12)
    assert (whole.nearest(q) == win.nearest(q)).all()
    # the block lengthens the way round: points just east of it, to "west"
    e = np.array([[20.5, 0.5]])
    assert win.distance(e)[0, 0] > _nav(s).distance(e)[0, 0] + 0.5


# ---------------------------------------------------------------- runs (YADE)

def _run(path, tmp_path, seed=1):
    from evac.run.simulation import simulate
    scene = load_scene(path)
    meta = simulate(scene, RunParams(seed=seed, t_max=scene.t_max, trajectories_every=DT), str(tmp_path))
    agents = pd.read_csv(tmp_path / C.AGENTS_CSV, dtype={C.EXIT: str})
    ev = pd.read_csv(tmp_path / C.EVENTS_CSV, dtype={C.EVENT_TARGET: str})
    traj = pd.read_csv(tmp_path / C.TRAJECTORIES_CSV)
    return scene, meta, agents, ev, traj


@pytest.mark.yade
def test_block_appears_only_when_empty_and_nobody_is_inside_it_afterwards(tmp_path):
    scene, meta, agents, ev, traj = _run(OCCUPIED, tmp_path)
    assert meta["status"] == "completed" and meta["evacuated"] == 20
    assert ev[C.EVENT].tolist() == ["avoid", "block"] and set(ev[C.EVENT_TARGET]) == {"6,7,0,2"}
    t_avoid, t_block = ev[C.T].tolist()
    assert t_avoid == 0.5 and t_block > t_avoid + 1.0        # people stood in it at 0.5 s
    block, r = scene.blocks[0].rect, scene.model.radius
    xy = traj[[C.X, C.Y]].to_numpy()
    over = disc_overlaps(block, xy, r)
    t = traj[C.T].to_numpy()
    # every step from t_avoid until the body appeared some disc overlapped the block
    busy = set(np.round(t[over], 6))
    steps = np.round(np.arange(t_avoid, t_block - 0.5 * DT, DT), 6)
    assert all(s in busy for s in steps)
    # none at the step it appeared (the step's positions are those read before the body)
    assert not over[np.isclose(t, t_block)].any()
    # afterwards nobody's centre is ever inside it
    after = t > t_block + 0.5 * DT
    inside = ((xy[:, 0] > block.x0) & (xy[:, 0] < block.x1) & (xy[:, 1] > block.y0) & (xy[:, 1] < block.y1))
    assert after.sum() > 1000 and not inside[after].any()
    assert meta["events"] == [{"t": 0.5, "event": "avoid", "target": "6,7,0,2"},
                              {"t": t_block, "event": "block", "target": "6,7,0,2"}]


@pytest.mark.yade
def test_evacuees_re_route_around_a_block_to_the_far_exit(tmp_path):
    scene, meta, agents, ev, traj = _run(TWO_ENDS, tmp_path)
    assert meta["status"] == "completed" and meta["evacuated"] == 6
    assert (agents[C.EXIT] == "west").all()
    # before the block they headed east (nearest), then west
    early = traj[traj[C.T] < 0.5 - 0.5 * DT]
    assert (early[C.TARGET].dropna() == "east").all() and len(early[C.TARGET].dropna()) > 0
    late = traj[traj[C.T] > 0.5 + 0.5 * DT]
    assert (late[C.TARGET] == "west").all()
    assert ev[C.EVENT].tolist() == ["avoid", "block"] and ev[C.T].tolist()[0] == 0.5
    # nobody was near the block at 0.5 s: its body appeared at once
    assert ev[C.T].tolist()[1] == 0.5
    # leaving 8 m behind them takes longer than the 3.5 m ahead would have
    assert (agents[C.T_EXIT] > (agents[C.X0] / agents[C.V0])).all()
    assert traj[C.X].max() < 10.0 - scene.model.radius + 0.05


@pytest.mark.yade
def test_fig9_and_animation_draw_the_blocks(tmp_path):
    from postprocess import fig9 as F
    scene, meta, agents, ev, traj = _run(OCCUPIED, tmp_path)
    t_block = float(ev[C.T].iloc[1])
    assert F.compute_blocks(ev, 0.3) == []
    assert F.compute_blocks(ev, 1.0) == [((6.0, 7.0, 0.0, 2.0), False)]
    assert F.compute_blocks(ev, t_block) == [((6.0, 7.0, 0.0, 2.0), True)]
    assert list(F.compute_closed_exits(ev, 10.0)) == []
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots()
    arts = F.draw_blocks(ax, F.compute_blocks(ev, t_block))
    assert len(arts) == 1 and arts[0].get_hatch() == "xx"
    assert arts[0].get_xy() == (6.0, 0.0) and arts[0].get_width() == 1.0
    plt.close(fig)
    out = F.make_fig9([tmp_path], t=6.0, out=str(tmp_path / "fig9.png"))
    assert os.path.getsize(out) > 10000


@pytest.mark.yade
def test_animation_draws_blocks_and_closed_exits_frame_by_frame(tmp_path, monkeypatch):
    from postprocess import animate as A
    from postprocess import fig9 as F
    scene, meta, agents, ev, traj = _run(OCCUPIED, tmp_path)
    t_block = float(ev[C.T].iloc[1])
    seen = []
    draw = F.draw_blocks
    monkeypatch.setattr(F, "draw_blocks", lambda ax, blocks: seen.append(list(blocks)) or draw(ax, blocks))
    out = A.animate_run(tmp_path, out=tmp_path / "a.gif", every=1.0)
    assert os.path.getsize(out) > 1000
    frames = A.compute_frames(traj, 1.0, agents)
    ts = frames[C.T].tolist()
    assert len(seen) == len(ts) and ts[0] == 0.0 and len(ts) >= 15
    rect = (6.0, 7.0, 0.0, 2.0)
    for t, b in zip(ts, seen):
        want = [] if t < 0.5 else [(rect, t >= t_block - 1e-9)]
        assert b == want, t
