"""O(N) at any scene size: windowed navigation fields, rectangle index, exits and signs
with many exits (docs/performance.md). Each faster path is checked against the direct one."""
import dataclasses
import math
import os

import numpy as np
import pytest

from evac.model import navigation
from evac.workflows.bench import corridor_toml
from evac.model.geometry import Exit, ExitLines, Rect, RectIndex, Route, Sign
from evac.model.navigation import build_navigation
from evac.model.scene import load_scene
from evac.model.signs import SignSystem, route_counts
from evac.model.behaviour import nav_needs

from conftest import ROOT


@pytest.fixture(scope="module")
def corridor():
    return load_scene(os.path.join(ROOT, "scenes", "corridor.toml"))


@pytest.fixture(scope="module")
def fields(corridor):
    m = corridor.model
    whole = build_navigation(corridor.passages, corridor.exits, m.radius, m.nav_spacing)
    win = build_navigation(corridor.passages, corridor.exits, m.radius, m.nav_spacing, reach=9.0,
                           needs=nav_needs(corridor))
    return whole, win


def test_windowed_fields_equal_whole_fields_within_reach(fields):
    whole, win = fields
    assert whole.whole and not win.whole and win.reach == 9.0
    sizes = win.windows[:, 2] * win.windows[:, 3]
    assert sizes.max() < 0.6 * whole.shape[0] * whole.shape[1]     # windows, not the scene
    rng = np.random.default_rng(1)
    xy = np.column_stack([rng.uniform(0, 28, 60000), rng.uniform(-3.5, 6.5, 60000)])
    xy = xy[whole.is_valid(xy)]
    dw, dv = whole.distance(xy), win.distance(xy)
    core = dw <= win.reach
    assert core.mean() > 0.3
    np.testing.assert_array_equal(dv[core], dw[core])              # bit for bit
    assert np.all(np.isinf(dv[~core]))           # beyond the reach: unknown, never a guess
    k = whole.nearest(xy)
    np.testing.assert_array_equal(win.nearest(xy), k)
    np.testing.assert_array_equal(np.argmin(dw, axis=1), k)
    np.testing.assert_array_equal(win.direction(xy, k), whole.direction(xy, k))
    j = rng.integers(0, 6, len(xy))
    ok = dw[np.arange(len(xy)), j] <= win.reach - 1.0
    np.testing.assert_array_equal(win.distance_to(xy[ok], j[ok]), whole.distance_to(xy[ok], j[ok]))
    np.testing.assert_array_equal(win.direction(xy[ok], j[ok]), whole.direction(xy[ok], j[ok]))


def test_too_short_reach_says_what_is_needed(corridor):
    m = corridor.model
    with pytest.raises(ValueError, match=r"too short.*set nav_reach .*or to 0 \(automatic\)"):
        build_navigation(corridor.passages, corridor.exits, m.radius, m.nav_spacing, reach=4.0)


def test_automatic_reach_on_a_long_corridor(tmp_path, monkeypatch):
    """Whole fields would not fit (budget lowered): windows whose reach holds every point's
    nearest exit and every sign's route exits, memory growing with the area, not exits x area."""
    p = tmp_path / "c8.toml"
    p.write_text(corridor_toml(8))
    sc = load_scene(str(p))
    m = sc.model
    monkeypatch.setattr(navigation, "WHOLE_BYTES", 1)
    f = build_navigation(sc.passages, sc.exits, m.radius, m.nav_spacing, needs=nav_needs(sc))
    assert not f.whole and math.isfinite(f.reach)
    need = navigation._needed_reach(f, sc.passages, nav_needs(sc), m.radius)
    assert 5.0 < need and need + navigation.REACH_SLACK <= f.reach < 2.5 * need
    nodes = f.shape[0] * f.shape[1]
    assert f.dist_flat.size < 0.5 * len(sc.exits) * nodes        # 16 exits: far below E x grid
    assert f.block_exits.shape[1] <= 6                            # few candidates per block
    # the nearest exit of points all along the corridor: the crossroad's own exits
    x = np.linspace(0.5, 8 * 28 / 3 - 0.5, 400)
    xy = np.column_stack([x, np.full_like(x, 1.5)])
    k = f.nearest(xy)
    cross = np.floor(x / (28 / 3)).astype(int)
    assert set(np.unique(k // 2 - cross)) <= {-1, 0, 1}
    mid = np.abs(x - (cross + 0.5) * 28 / 3) < 1.0                # inside a crossroad: its own
    np.testing.assert_array_equal(k[mid] // 2, cross[mid])


def test_rect_index_equals_testing_every_rectangle():
    rng = np.random.default_rng(3)
    x0 = rng.uniform(0, 50, 40)
    y0 = rng.uniform(0, 20, 40)
    b = np.column_stack([x0, x0 + rng.uniform(0.5, 4, 40), y0, y0 + rng.uniform(0.5, 4, 40)])
    idx = RectIndex(b)
    assert idx.table is not None and idx.table.shape[1] < 40
    xy = np.column_stack([rng.uniform(-2, 56, 20000), rng.uniform(-2, 26, 20000)])
    xy[:40] = b[:, [1, 3]]                                        # corners: edges count as inside
    full = np.column_stack([Rect(*r).contains(xy) for r in b])    # (N, R)
    first = np.where(full.any(axis=1), np.argmax(full, axis=1), -1)
    np.testing.assert_array_equal(idx.first(xy), first)
    i, j = idx.pairs(xy)
    fi, fj = np.nonzero(full)
    np.testing.assert_array_equal(np.sort(i * 40 + j), fi * 40 + fj)
    assert np.all(idx.first(xy[:40]) >= 0)


def test_exit_lines_with_many_exits_equal_exit_crossed():
    normals = [(0.0, 1.0), (0.0, -1.0), (1.0, 0.0), (-1.0, 0.0)]
    sc_exits = [Exit(str(k), "", 2.0 * k, 6.5 if k % 2 else -3.5, 1.3, (0.0, 1.0) if k % 2 else (0.0, -1.0))
                for k in range(60)]
    rng0 = np.random.default_rng(9)                               # and 30 overlapping ones, any side
    sc_exits += [Exit(f"o{k}", "", float(rng0.uniform(0, 118)), float(rng0.uniform(-4, 7)),
                      float(rng0.uniform(0.5, 3)), normals[k % 4]) for k in range(30)]
    lines = ExitLines(sc_exits)
    assert lines.zones.table is not None
    rng = np.random.default_rng(4)
    xy = np.column_stack([rng.uniform(-1, 120, 40000), rng.uniform(-6, 9, 40000)])
    masks = np.array([e.crossed(xy) for e in sc_exits])           # (E, N)
    expect = np.where(masks.any(axis=0), np.argmax(masks, axis=0), -1)
    assert (expect >= 0).sum() > 100 and (masks.sum(axis=0) > 1).sum() > 20   # overlaps tested
    np.testing.assert_array_equal(lines.first_crossed(xy), expect)


def _reference_update(ss, xy, alive, dist):
    """The sign step of docs/model.md §7 sign by sign (route_counts, then decisions in sign order)."""
    nearest = np.argmin(dist, axis=1)
    decided = ss.decided_at >= 0
    current = np.where(decided, ss.target, nearest)
    counts = np.array([route_counts(ss.count_rule, xy, alive, s, current, ss.decided_at, k, ss.route_exits[k])
                       for k, s in enumerate(ss.signs)])
    return counts


@pytest.mark.parametrize("rule", ["in_arm", "route", "assigned"])
def test_many_signs_count_and_decide_as_sign_by_sign(rule):
    """24 crossroads (grid index): counts equal route_counts per sign at every step, and each
    evacuee decides at the first sign area it enters, for the nearer of its two exits or,
    complying, for the displayed one."""
    S, pitch = 24, 28.0 / 3
    signs, exits = [], []
    for s in range(S):
        c = pitch * (s + 0.5)
        x = (c - 1.25, c + 1.25)
        exits += [f"{2 * s + 1}", f"{2 * s + 2}"]
        signs.append(Sign(f"s{s}", Rect(*x, 0.0, 3.0), (Route(exits[-2], Rect(*x, 3.0, 6.5)),
                                                        Route(exits[-1], Rect(*x, -3.5, 0.0)))))
    exy = np.array([(pitch * (k // 2 + 0.5), 6.5 if k % 2 == 0 else -3.5) for k in range(2 * S)])
    n = 3000
    rng = np.random.default_rng(5)
    ss = SignSystem(signs, exits, "B", 3.0, rule, 0.6, np.random.default_rng(6), n)
    assert ss.areas.table is not None
    xy = np.column_stack([rng.uniform(0, pitch * S, n), rng.uniform(-3.5, 6.5, n)])
    alive = rng.random(n) < 0.9
    for t in range(6):
        dist = np.linalg.norm(xy[:, None, :] - exy[None], axis=2)
        counts = _reference_update(ss, xy, alive, dist)
        before = ss.decided_at.copy()
        target = ss.update(0.1 * t, xy, alive, dist)
        np.testing.assert_array_equal(ss.counts, counts)
        new = (before < 0) & (ss.decided_at >= 0)
        assert np.all(alive[new])
        for i in np.flatnonzero(new):
            s = ss.decided_at[i]
            inside = [k for k, sg in enumerate(signs) if sg.area.contains(xy[i:i + 1])[0]]
            assert s == inside[0]
            e0, e1 = ss.route_exits[s]
            nearer = e1 if dist[i, e1] < dist[i, e0] else e0
            d = ss.display[s]
            assert target[i] == (ss.route_exits[s, d] if d >= 0 and ss.complier[i] else nearer)
        undecided = alive & (ss.decided_at < 0)
        np.testing.assert_array_equal(target[undecided], np.argmin(dist, axis=1)[undecided])
        xy = xy + rng.normal(0, 0.4, xy.shape)
        alive &= rng.random(n) < 0.97
    assert (ss.decided_at >= 0).sum() > 300 and ss.summary()["steps"] == 6


@pytest.mark.yade
def test_windowed_run_equals_whole_field_run(tmp_path, corridor):
    """The corridor with fields on windows of 9 m reach: the same run, file for file."""
    from evac.model.params import RunParams
    from evac.run.simulation import simulate
    run = RunParams(seed=3, policy="B", threshold=8.0, t_max=6.0, trajectories_every=0.5)
    win = dataclasses.replace(corridor, model=dataclasses.replace(corridor.model, nav_reach=9.0))
    simulate(corridor, run, str(tmp_path / "whole"))
    simulate(win, run, str(tmp_path / "win"))
    for f in ("agents.csv", "exits.csv", "signs.csv", "trajectories.csv"):
        a = (tmp_path / "whole" / f).read_bytes()
        assert a == (tmp_path / "win" / f).read_bytes(), f
    assert len(a) > 1000


def test_windowed_lookups_beyond_the_reach(fields):
    """Beyond an exit's reach a windowed distance is unknown (inf), never a clamped guess; a
    direction there is still a unit vector (the window's edge leads back to the exit)."""
    whole, win = fields
    far = np.array([[27.0, 1.5], [26.0, 0.5]])                   # > 20 m from exit "1"
    assert np.all(whole.distance_to(far, [0, 0]) > 20.0)
    assert np.all(np.isinf(win.distance_to(far, [0, 0])))
    np.testing.assert_allclose(np.linalg.norm(win.direction(far, [0, 0]), axis=1), 1.0)
    np.testing.assert_array_equal(win.nearest(far), whole.nearest(far))


def test_windowed_at_start_sign_decisions(corridor):
    """choice "at_start" with windowed fields: a decision compares the start distances to the
    sign's two exits exactly when one of them is within the reach of the start, else (both
    beyond) the distances from where the evacuee is; the same as whole fields wherever they agree."""
    from evac.model.params import RunParams
    from evac.model.behaviour import Behaviour
    rng = np.random.default_rng(8)
    n = 400
    m = dataclasses.replace(corridor.model, choice="at_start")
    xy0 = np.column_stack([rng.uniform(0.3, 27.7, n), rng.uniform(0.3, 2.7, n)])
    run = RunParams(seed=1, policy="B", threshold=8.0)
    sc_w = dataclasses.replace(corridor, model=m)
    sc_v = dataclasses.replace(corridor, model=dataclasses.replace(m, nav_reach=9.0))
    bw = Behaviour(sc_w, run, xy0, np.ones(n), np.random.default_rng(2))
    bv = Behaviour(sc_v, run, xy0, np.ones(n), np.random.default_rng(2))
    assert bw.nav.whole and not bv.nav.whole
    np.testing.assert_array_equal(bv.start_nearest, bw.start_nearest)
    # everyone now stands in a sign area (the crossroad squares of the three signs)
    area = [s.area for s in corridor.signs]
    k = rng.integers(0, 3, n)
    xy = np.column_stack([[area[j].x0 + 0.3 + rng.random() * (area[j].width - 0.6) for j in k],
                          rng.uniform(0.3, 2.7, n)])
    idx = np.arange(n)
    for b in (bw, bv):
        b._alive[:] = True
        b.xy_last[:] = xy
    tw, tv = bw.choose_targets(0.0, idx, xy), bv.choose_targets(0.0, idx, xy)
    assert (bw.signs.decided_at >= 0).all() and (bv.signs.decided_at == bw.signs.decided_at).all()
    ex = bw.signs.route_exits[bw.signs.decided_at]                   # (n, 2)
    d0 = bv.nav.distance_to(xy0, ex[:, 0])
    d1 = bv.nav.distance_to(xy0, ex[:, 1])
    known = np.isfinite(d0) | np.isfinite(d1)
    assert 0.2 < known.mean() < 1.0                               # both cases occur
    np.testing.assert_array_equal(tv[known], tw[known])
    now0, now1 = (bw.nav.distance_to(xy, ex[:, c]) for c in (0, 1))
    np.testing.assert_array_equal(tv[~known], np.where(now1 < now0, ex[:, 1], ex[:, 0])[~known])
