"""The scenario suite, scenes/scenarios/ (docs/scenarios.md): six scenes, each
file opening with a comment on what it tests, each consistent with the sign model
(docs/model.md §7: two routes per sign, arms from its crossroad to their exits) and each
with the property it is there for. No simulation: loading and placement only."""
from __future__ import annotations

import os

import pytest

from evac.model.population import place_evacuees
from evac.model.scene import load_scene

from conftest import CORRIDOR, SCENARIOS, SCENES

SUITE = ["corridor", "corridor_left_crowd", "corridor_exit3_closes",
         "corridor_unequal_widths", "long_hall", "large_layout"]
# scenarios of the published kind (docs/scenarios.md), not of the corridor's sign layout
PUBLISHED = ["shared_bottleneck", "supermarket", "office_exit_closes"]
ALL = SUITE + PUBLISHED


def path(name: str) -> str:
    return os.path.join(SCENARIOS, name + ".toml")


def scene(name: str):
    return load_scene(path(name))


def layout(s) -> dict:
    """The scene's geometry and signs as plain data (no names, path, population)."""
    d = s.to_dict()
    return {k: d[k] for k in ("passages", "signs", "walkable_area", "wall_thickness")}


def same_but_path(a, b) -> bool:
    """The two scenes are the same scene (their whole data but the file path)."""
    da, db = a.to_dict(), b.to_dict()
    da.pop("path"), db.pop("path")
    return da == db


def exits_without_width(s) -> list:
    return [{k: v for k, v in e.items() if k != "width"} for e in s.to_dict()["exits"]]


def test_suite_is_exactly_the_nine_scenes():
    found = sorted(f[:-5] for f in os.listdir(SCENARIOS) if f.endswith(".toml"))
    assert found == sorted(ALL)
    assert sorted(os.listdir(SCENARIOS)) == sorted(n + ".toml" for n in ALL)


@pytest.mark.parametrize("name", ALL)
def test_file_opens_with_a_comment_on_what_it_tests(name):
    with open(path(name), encoding="utf-8") as f:
        lines = f.read().splitlines()
    head = []
    for line in lines:
        if not line.startswith("#"):
            break
        head.append(line)
    assert lines[0].startswith("# Scenario suite (docs/scenarios.md)")
    assert len(head) >= 5, "the opening comment says what the scene tests and why"
    assert "Tests:" in " ".join(head)


@pytest.mark.parametrize("name", SUITE)
def test_loads_and_fits_the_sign_model(name):
    s = scene(name)
    assert s.name == name
    exits = {e.name: e for e in s.exits}
    assert s.signs, "every scenario has signs (they are what the strategies drive)"
    watched = []
    for sign in s.signs:
        assert len(sign.routes) == 2
        a = sign.area
        for r in sign.routes:
            arm, e = r.arm, exits[r.exit]
            # the arm spans the crossroad's width and starts at the area's upper or lower edge
            assert (arm.x0, arm.x1) == pytest.approx((a.x0, a.x1))
            assert arm.y0 == pytest.approx(a.y1) or arm.y1 == pytest.approx(a.y0)
            # its exit is centred in the arm's far end wall
            far = arm.y1 if arm.y0 == pytest.approx(a.y1) else arm.y0
            assert (e.x, e.y) == pytest.approx((0.5 * (arm.x0 + arm.x1), far))
            assert e.width <= arm.width
            watched.append(r.exit)
    assert sorted(watched) == sorted(exits), "each exit is watched by exactly one sign"


@pytest.mark.parametrize("name", ALL)
def test_random_placement_puts_everyone_inside(name):
    s = scene(name)
    xy, v0 = place_evacuees(s, 1)
    assert len(xy) == s.count == len(v0)
    assert s.inside(xy, margin=s.model.radius - 1e-9).all()


def test_corridor_is_the_papers_corridor():
    """The control: scenes/corridor.toml unchanged but for its comment."""
    s, paper = scene("corridor"), load_scene(CORRIDOR)
    assert same_but_path(s, paper)
    assert s.count == 250 and len(s.exits) == 6 and not s.events


def test_closure_scene_closes_exit_3_at_3_s():
    s = scene("corridor_exit3_closes")
    assert [(ev.action, ev.exit, ev.at, ev.after_evacuated) for ev in s.events] == \
        [("close", "3", 3.0, None)]
    assert not s.closed_at_start and not s.blocks
    paper = load_scene(os.path.join(SCENES, "corridor_exit3_closes.toml"))
    assert same_but_path(s, paper)
    assert layout(s) == layout(load_scene(CORRIDOR)) and s.count == 250


def test_left_crowd_has_70_percent_in_the_left_third():
    s = scene("corridor_left_crowd")
    third = 28.0 / 3.0
    assert layout(s) == layout(load_scene(CORRIDOR))
    assert s.to_dict()["exits"] == load_scene(CORRIDOR).to_dict()["exits"]
    assert s.groups and sum(g.count for g in s.groups) == s.count == 150
    left = [g for g in s.groups if g.rect.x1 <= third + 1e-6]
    right = [g for g in s.groups if g.rect.x0 >= third - 1e-6]
    assert len(left) + len(right) == len(s.groups)
    n_left = sum(g.count for g in left)
    assert 10 * n_left == 7 * s.count                 # exactly 70 %
    # the placed evacuees too (seed 1): 70 % of the centres left of x = 28/3
    xy, _ = place_evacuees(s, 1)
    assert (xy[:, 0] < third).sum() == n_left


def test_unequal_widths_narrow_upper_wide_lower():
    s = scene("corridor_unequal_widths")
    widths = {e.name: e.width for e in s.exits}
    assert widths == {"1": 0.9, "2": 1.8, "3": 0.9, "4": 1.8, "5": 0.9, "6": 1.8}
    # every sign chooses between a narrow and a wide exit
    for sign in s.signs:
        assert sorted(widths[r.exit] for r in sign.routes) == [0.9, 1.8]
    paper = load_scene(CORRIDOR)
    assert layout(s) == layout(paper) and exits_without_width(s) == exits_without_width(paper)
    assert s.count == 250 and not s.groups


def demand_per_sign(s) -> dict:
    """Spawn-group evacuees per crossroad: a group counts for the sign whose area's centre
    lies inside the group's rectangle's x range and nearest its y range."""
    demand = {sign.name: 0 for sign in s.signs}
    for g in s.groups:
        r = g.rect
        mine = [sign for sign in s.signs
                if r.x0 <= 0.5 * (sign.area.x0 + sign.area.x1) <= r.x1
                and sign.area.y0 <= r.y1 and r.y0 <= sign.area.y1]
        for sign in mine:
            demand[sign.name] += g.count / len(mine)
    return demand


def test_long_hall_crossroads_serve_unequal_crowds():
    s = scene("long_hall")
    assert len(s.signs) >= 4 and len(s.exits) == 2 * len(s.signs)
    assert s.groups and sum(g.count for g in s.groups) == s.count
    d = demand_per_sign(s)
    assert sum(d.values()) == pytest.approx(s.count)     # every group belongs to crossroads
    assert all(v > 0 for v in d.values())
    assert max(d.values()) >= 2 * min(d.values())
    assert d == pytest.approx({"c1": 90, "c2": 60, "c3": 30, "c4": 15, "c5": 15})


def test_large_layout_size_and_unbalanced_demand():
    s = scene("large_layout")
    assert s.count >= 1000 and len(s.exits) >= 10 and len(s.signs) >= 3
    assert s.groups and sum(g.count for g in s.groups) == s.count
    dens = [g.count / (g.rect.width * g.rect.height) for g in s.groups]
    assert max(dens) >= 2 * min(dens)
    d = demand_per_sign(s)                   # the halls' groups (not the connecting passage's)
    assert max(d.values()) >= 2 * min(d.values())
    assert s.t_max >= 120.0


# ------------------------------------------------------------------ the published kind
def start(name, seed=1):
    from evac.model.streams import Streams
    s = scene(name)
    xy, v0 = place_evacuees(s, Streams(seed))
    return s, xy, v0


@pytest.mark.parametrize("name", PUBLISHED)
def test_published_scene_has_two_route_signs_on_its_exits(name):
    """Loads; every sign has two routes to distinct exits, arms inside the walkable area
    (the loader checks that), and every exit is watched by exactly one sign."""
    s = scene(name)
    assert s.name == name and s.signs
    watched = [r.exit for sign in s.signs for r in sign.routes]
    assert sorted(watched) == sorted(e.name for e in s.exits)


# (scene, exit bound, network bound) at seed 1, from the run's start state (docs/model.md §13)
BOUNDS = {"shared_bottleneck": (22.27, 28.71), "office_exit_closes": (18.35, 25.23),
          "supermarket": (67.58, 67.12)}


@pytest.mark.parametrize("name", PUBLISHED)
def test_published_scene_bounds_order(name):
    """The network bound and the exit bound of the seed-1 start (§13), and their order: the
    network bound is tighter (larger) where an internal opening is the bottleneck, the
    shared door (Dressler et al. 2010) and the offices' doors, by a quarter or more; in the supermarket
    the checkouts (ten 0.9 m lanes, 25 /s) carry more than its four exits (5.6 m, about 13 /s), so
    the exit bound stays the larger there and completion_bound_s is the max of both."""
    from evac.model import bound as B
    from evac.model import network_bound as NB
    from evac.model.behaviour import nav_cache_dir, nav_needs
    from evac.model.navigation import build_navigation
    s, xy, v0 = start(name)
    m = s.model
    nav = build_navigation(s.passages, s.exits, clearance=m.radius, spacing=m.nav_spacing,
                           cache_dir=nav_cache_dir(), reach=m.nav_reach, needs=nav_needs(s))
    eb = B.completion_bound(s, xy, v0, nav, mean=False)
    total, summary = NB.run_bound(s, xy, v0, eb)
    exits_s, network_s = BOUNDS[name]
    assert summary["exits_s"] == pytest.approx(exits_s, abs=0.01)
    assert summary["network_s"] == pytest.approx(network_s, abs=0.06)
    assert total == max(summary["exits_s"], summary["network_s"])
    if name != "supermarket":
        assert summary["network_s"] > 1.25 * summary["exits_s"]
