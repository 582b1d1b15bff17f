"""Spawn groups (docs/model.md §8 "Spawn groups", §10): counts, free-speed ranges, assigned
exits, one random stream per group, the old format unchanged (evac/model/population.py,
evac/model/scene.py, evac/model/behaviour.py)."""
from __future__ import annotations

import os
import re

import numpy as np
import pandas as pd
import pytest
from scipy.spatial.distance import pdist

from evac import columns as C
from evac.model.behaviour import Behaviour, nav_needs
from evac.model.params import RunParams
from evac.model.population import (assigned_exits, group_labels, group_of, place_evacuees,
                                   place_group)
from evac.model.scene import Scene, SceneError, load_scene
from evac.model.streams import Streams

from conftest import CORRIDOR, SCENES, TSCENES

GROUPS = os.path.join(TSCENES, "crossroad_groups.toml")
LEFT_CROWD = os.path.join(SCENES, "corridor_left_crowd.toml")


def _inside_rect(xy, rect, r):
    """Every disc of radius r centred at xy lies inside rect."""
    return ((xy[:, 0] >= rect.x0 + r - 1e-9) & (xy[:, 0] <= rect.x1 - r + 1e-9)
            & (xy[:, 1] >= rect.y0 + r - 1e-9) & (xy[:, 1] <= rect.y1 - r + 1e-9)).all()


def test_groups_load_counts_names_exits():
    s = load_scene(GROUPS)
    assert s.count == 20   # no [population]: the sum 5 + 5 + 10
    assert [(g.name, g.count, g.v0, g.exit) for g in s.groups] == [
        ("staff", 5, (0.9, 1.0), "2"), ("tour", 5, None, "1"), ("free", 10, None, None)]
    assert group_of(s).tolist() == [0] * 5 + [1] * 5 + [2] * 10
    assert group_labels(s) == ["staff"] * 5 + ["tour"] * 5 + ["free"] * 10
    assert assigned_exits(s).tolist() == [1] * 5 + [0] * 5 + [-1] * 10   # exit "2" is index 1
    # the old format has no groups and no group column
    old = load_scene(CORRIDOR)
    assert old.groups == () and group_labels(old) is None
    assert assigned_exits(old).tolist() == [-1] * 250


def test_population_count_equal_to_the_sum_is_accepted(tmp_path):
    text = open(GROUPS).read().replace("[[passages]]", "[population]\ncount = 20\n\n[[passages]]", 1)
    p = tmp_path / "with_count.toml"
    p.write_text(text)
    assert load_scene(p).groups == load_scene(GROUPS).groups
    p.write_text(text.replace("count = 20", "count = 19"))
    with pytest.raises(SceneError, match=r"population\.count: 19 is not the sum 20 .*\(5 \+ 5 \+ 10\)"):
        load_scene(p)


def test_v0_above_the_model_top_speed_is_refused(tmp_path):
    p = tmp_path / "fast.toml"
    p.write_text(open(GROUPS).read().replace("v0 = [0.9, 1.0]", "v0 = [1.0, 2.5]"))
    with pytest.raises(SceneError, match=r"spawn\[0\]\.v0: \[1, 2\.5\] .*v0_max = 1\.8 m/s"):
        load_scene(p)
    p.write_text(open(GROUPS).read().replace("v0 = [0.9, 1.0]", "v0 = [1.0, 2.5]")
                 .replace("[[passages]]", "[model]\nv0_max = 2.5\n\n[[passages]]", 1))
    assert load_scene(p).groups[0].v0 == (1.0, 2.5)


def test_group_positions_in_their_regions_without_overlap_in_file_order():
    s = load_scene(GROUPS)
    r = s.model.radius
    xy, v0 = place_evacuees(s, 3)
    assert xy.shape == (20, 2) and v0.shape == (20,)
    assert pdist(xy).min() >= 2 * r - 1e-9          # no group overlaps an earlier one
    for k, sl in enumerate((slice(0, 5), slice(5, 10), slice(10, 20))):
        assert _inside_rect(xy[sl], s.groups[k].rect, r)
    assert s.inside(xy, margin=r - 1e-9).all()
    # the groups' own streams: group 0 alone is what the whole placement gives it
    xy0, _ = place_group(s, 0, Streams(3))
    assert xy0.tobytes() == xy[:5].tobytes()
    again, v_again = place_evacuees(s, 3)
    assert again.tobytes() == xy.tobytes() and v_again.tobytes() == v0.tobytes()


def test_speed_ranges_are_the_groups_uniform_streams_mapped_to_their_range():
    s = load_scene(GROUPS)
    m = s.model
    _, v0 = place_evacuees(s, 11)
    st = Streams(11)
    assert (v0[:5] >= 0.9).all() and (v0[:5] <= 1.0).all()
    assert (v0[5:] >= m.v0_min).all() and (v0[5:] <= m.v0_max).all()
    # group k's draws: its ("free_speed", k) uniforms, mapped to [min, max]
    u0 = st.rng("free_speed", 0).random(5)
    np.testing.assert_allclose(v0[:5], 0.9 + 0.1 * u0, rtol=0, atol=1e-15)
    u1 = st.rng("free_speed", 1).random(5)
    np.testing.assert_allclose(v0[5:10], m.v0_min + (m.v0_max - m.v0_min) * u1, rtol=0, atol=1e-15)
    u2 = st.rng("free_speed", 2).random(10)
    np.testing.assert_allclose(v0[10:], m.v0_min + (m.v0_max - m.v0_min) * u2, rtol=0, atol=1e-15)
    assert not np.allclose(u0, u1[:5])               # the groups' streams differ


def _three_groups(tmp_path, extra: str = "") -> Scene:
    text = open(GROUPS).read() + extra
    p = tmp_path / f"g{len(extra)}.toml"
    p.write_text(text)
    return load_scene(p)


def test_adding_a_group_leaves_the_other_groups_byte_identical(tmp_path):
    base = _three_groups(tmp_path)
    more = _three_groups(tmp_path, '\n[[spawn]]\nname = "late"\nx = [0.0, 13.0]\ny = [0.0, 3.0]\n'
                                   'count = 7\nv0 = [1.1, 1.3]\n')
    assert more.count == 27 and group_labels(more)[-7:] == ["late"] * 7
    for seed in (1, 5):
        xy_a, v_a = place_evacuees(base, seed)
        xy_b, v_b = place_evacuees(more, seed)
        assert xy_b[:20].tobytes() == xy_a.tobytes()
        assert v_b[:20].tobytes() == v_a.tobytes()
        # the new group, placed last, goes around every earlier disc
        assert pdist(xy_b).min() >= 2 * more.model.radius - 1e-9
        assert ((v_b[20:] >= 1.1) & (v_b[20:] <= 1.3)).all()


def test_a_group_placed_by_the_lattice_fallback_avoids_the_earlier_discs(tmp_path):
    s = _three_groups(tmp_path)
    placed, _ = place_group(s, 1, Streams(2))
    # max_candidates 0: RSA gives up at once, the lattice places group 2 around group 1
    xy, _ = place_group(s, 2, Streams(2), placed, max_candidates=0)
    both = np.vstack((placed, xy))
    assert len(xy) == 10 and pdist(both).min() >= 2 * s.model.radius - 1e-9
    assert _inside_rect(xy, s.groups[2].rect, s.model.radius)


def test_old_format_placement_is_the_union_rsa_on_the_component_streams():
    # a scene without counts still draws from the streams "placement" and "free_speed"
    # themselves (no grandchild): the free speeds are exactly U(v0_min, v0_max) of it
    s = load_scene(CORRIDOR)
    _, v0 = place_evacuees(s, 4)
    m = s.model
    assert v0.tobytes() == Streams(4).rng("free_speed").uniform(m.v0_min, m.v0_max, 250).tobytes()


def test_scene_data_round_trips_the_group_keys():
    s = load_scene(GROUPS)
    d = s.to_dict()
    assert d["count"] == 20
    assert d["spawn"][0] == {"name": "staff", "x": [0.0, 3.0], "y": [0.0, 3.0], "count": 5,
                             "v0": [0.9, 1.0], "exit": "2"}
    assert d["spawn"][2] == {"name": "free", "x": [0.0, 13.0], "y": [0.0, 3.0], "count": 10}
    back = Scene.from_dict(d)
    assert back.groups == s.groups and back.count == 20 and back.to_dict() == d
    # the old format's scene_data is unchanged: rectangles only
    assert load_scene(CORRIDOR).to_dict()["spawn"] == [{"x": [0.0, 28.0], "y": [0.0, 3.0]}]


def test_left_crowd_scene():
    s = load_scene(LEFT_CROWD)
    c = load_scene(CORRIDOR)
    assert (s.passages, s.exits, s.signs) == (c.passages, c.exits, c.signs)
    assert s.count == 120 and [g.count for g in s.groups] == [84, 36]
    xy, _ = place_evacuees(s, 1)
    assert (xy[:84, 0] <= 28 / 3).all() and (xy[84:, 0] >= 28 / 3).all()
    assert s.groups[0].count / s.count == pytest.approx(0.7, abs=1e-12)
    # 70 % of the paper's 250 would not fit in the left third (the comment's reason)
    assert re.search(r"175 discs .* do not fit", open(LEFT_CROWD).read().replace("\n#", ""))


def test_navigation_needs_the_assigned_exits_from_the_group_regions():
    s = load_scene(GROUPS)
    needs = nav_needs(s)
    assert (s.groups[0].rect, 1) in needs and (s.groups[1].rect, 0) in needs
    assert len(needs) == 2 + 2      # the sign's two routes, the two assigned groups
    assert nav_needs(load_scene(CORRIDOR)) == tuple(
        (sg.area, load_scene(CORRIDOR).exit_index(r.exit)) for sg in load_scene(CORRIDOR).signs
        for r in sg.routes)


def test_compliance_draws_do_not_depend_on_the_assigned_exits():
    s = load_scene(GROUPS)
    xy, v0 = place_evacuees(s, 1)
    b = Behaviour(s, RunParams(seed=1, policy="B", threshold=1.0), xy, v0, Streams(1).rng("compliance"))
    draws = Streams(1).rng("compliance").random(20)
    assert (b.signs.complier == (draws < s.model.compliance)).all()
    assert b.signs.fixed.tolist() == [True] * 10 + [False] * 10
    with pytest.raises(ValueError, match="20 evacuees in its spawn groups, got 3"):
        Behaviour(s, RunParams(), xy[:3], v0[:3], None)


@pytest.mark.yade
def test_assigned_groups_leave_through_their_exits_and_never_decide_at_a_sign(tmp_path):
    from evac.run.simulation import simulate
    s = load_scene(GROUPS)
    meta = simulate(s, RunParams(seed=1, policy="B", threshold=1.0, trajectories_every=0.5),
                    str(tmp_path))
    assert meta["status"] == "completed" and meta["evacuated"] == 20
    agents = pd.read_csv(tmp_path / C.AGENTS_CSV, dtype={C.EXIT: str, C.GROUP: str},
                         keep_default_na=False)
    assert list(agents.columns) == C.AGENT_COLUMNS and C.AGENT_COLUMNS[-1] == C.GROUP
    assert agents[C.GROUP].tolist() == ["staff"] * 5 + ["tour"] * 5 + ["free"] * 10
    staff, tour, free = agents[:5], agents[5:10], agents[10:]
    assert (staff[C.EXIT] == "2").all() and (tour[C.EXIT] == "1").all()
    assert ((staff[C.V0] >= 0.9) & (staff[C.V0] <= 1.0)).all()
    # assigned evacuees never decide at the sign; every free one does (the sign area is
    # the only way to the exits)
    assert (agents[C.FIRST_SIGN][:10] == "").all() and (agents[C.REDIRECTED][:10] == 0).all()
    assert (free[C.FIRST_SIGN] == "centre").all()
    assert meta["signs"]["signs"]["centre"]["decided"] == 10
    # from the start to the end they head for their exit (the sample at t = 0 is taken
    # before the first choice, its target is empty for everyone)
    traj = pd.read_csv(tmp_path / C.TRAJECTORIES_CSV, dtype={C.TARGET: str}, keep_default_na=False)
    assert (traj[C.TARGET][traj[C.T] == 0.0] == "").all()
    for i in range(10):
        tt = traj[(traj[C.AGENT] == i) & (traj[C.T] > 0.0)]
        assert len(tt) >= 2 and tt[C.T].min() == 0.5
        assert (tt[C.TARGET] == ("2" if i < 5 else "1")).all(), i


@pytest.mark.yade
def test_a_scene_without_groups_has_no_group_column(tmp_path):
    from evac.run.simulation import simulate
    s = load_scene(os.path.join(TSCENES, "crossroad_small.toml"))
    simulate(s, RunParams(seed=1, t_max=0.3), str(tmp_path))
    header = (tmp_path / C.AGENTS_CSV).read_text().splitlines()[0]
    assert header.split(",") == C.AGENT_COLUMNS_NO_GROUPS
    assert C.GROUP not in header


def test_unnamed_groups_are_labelled_by_their_index(tmp_path):
    text = open(GROUPS).read()
    for name in ("staff", "tour", "free"):
        text = text.replace(f'name = "{name}"\n', "")
    p = tmp_path / "unnamed.toml"
    p.write_text(text)
    s = load_scene(p)
    assert [g.name for g in s.groups] == ["", "", ""]
    assert group_labels(s) == ["0"] * 5 + ["1"] * 5 + ["2"] * 10
    assert "name" not in s.to_dict()["spawn"][0] and Scene.from_dict(s.to_dict()).groups == s.groups


def test_placement_refuses_a_scene_whose_count_is_not_its_groups_sum():
    import dataclasses
    s = load_scene(GROUPS)
    with pytest.raises(ValueError, match="spawn groups hold 20 evacuees, its count is 21"):
        place_evacuees(dataclasses.replace(s, count=21), 1)
