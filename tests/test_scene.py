"""Scene loader, checks, boundary and wall boxes (evac/model/scene.py, evac/model/geometry.py)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from evac.model import geometry as geo
from evac.model.geometry import Exit, Rect
from evac.model.scene import SceneError, load_scene

import conftest

ROOT, SCENES, TEST_SCENES = Path(conftest.ROOT), Path(conftest.SCENES), Path(conftest.TSCENES)
BAD = TEST_SCENES / "bad"


# ---------------------------------------------------------------- paper scenes

def test_crossroad_exits_areas_and_signs():
    s = load_scene(SCENES / "crossroad.toml")
    assert s.name == "crossroad" and s.count == 75
    assert s.walkable_area == pytest.approx(13 * 3 + 2.5 * 7)
    assert [(e.name, e.label, e.x, e.y, e.width, e.normal) for e in s.exits] == [
        ("1", "upper", 6.5, 6.5, 1.3, (0.0, 1.0)),
        ("2", "lower", 6.5, -3.5, 1.3, (0.0, -1.0))]
    assert s.bounds == Rect(0.0, 13.0, -3.5, 6.5)
    assert s.exit_index("2") == 1
    with pytest.raises(KeyError, match="no exit '7'"):
        s.exit_index("7")
    (sign,) = s.signs
    assert sign.name == "centre" and sign.area == Rect(5.25, 7.75, 0.0, 3.0)
    assert [(r.exit, r.arm) for r in sign.routes] == [
        ("1", Rect(5.25, 7.75, 3.0, 6.5)), ("2", Rect(5.25, 7.75, -3.5, 0.0))]
    assert s.spawns[0].rect == Rect(0.0, 13.0, 0.0, 3.0)
    assert s.model.radius == 0.215 and s.wall_thickness == 0.5 and s.t_max == 120.0


def test_corridor_exits_and_area():
    s = load_scene(SCENES / "corridor.toml")
    assert s.count == 250
    assert s.walkable_area == pytest.approx(28 * 3 + 3 * 2.5 * 7, abs=1e-6)
    xs = [28 / 6, 14.0, 5 * 28 / 6]
    want = [("1", "upper left", xs[0], 6.5, (0.0, 1.0)), ("2", "lower left", xs[0], -3.5, (0.0, -1.0)),
            ("3", "upper centre", xs[1], 6.5, (0.0, 1.0)), ("4", "lower centre", xs[1], -3.5, (0.0, -1.0)),
            ("5", "upper right", xs[2], 6.5, (0.0, 1.0)), ("6", "lower right", xs[2], -3.5, (0.0, -1.0))]
    assert len(s.exits) == 6
    for e, (n, label, x, y, normal) in zip(s.exits, want):
        assert (e.name, e.label, e.y, e.normal, e.width) == (n, label, y, normal, 1.3)
        assert e.x == pytest.approx(x, abs=1e-6)
    assert [g.name for g in s.signs] == ["left", "centre", "right"]
    for g, x in zip(s.signs, xs):
        assert g.area.centre == pytest.approx((x, 1.5), abs=1e-6)
        assert g.area.width == pytest.approx(2.5)
        assert [r.exit for r in g.routes] == [str(2 * s.signs.index(g) + 1),
                                              str(2 * s.signs.index(g) + 2)]


@pytest.mark.parametrize("name, area, y_top", [("crossroad_long_arms", 39 + 2.5 * 20, 13.0),
                                               ("corridor_long_arms", 84 + 3 * 2.5 * 20, 13.0)])
def test_long_arm_scenes(name, area, y_top):
    s = load_scene(SCENES / f"{name}.toml")
    assert s.walkable_area == pytest.approx(area, abs=1e-6)
    assert {e.y for e in s.exits} == {y_top, -10.0}
    assert all(r.arm.height == 10.0 for g in s.signs for r in g.routes)


def test_test_scenes():
    st = load_scene(TEST_SCENES / "straight.toml")
    (e,) = st.exits
    assert (e.x, e.y, e.normal) == (22.0, 1.5, (1.0, 0.0))
    assert st.count == 1 and st.walkable_area == pytest.approx(66.0)
    ls = load_scene(TEST_SCENES / "lshape.toml")
    assert ls.walkable_area == pytest.approx(10 * 2.5 + 2.5 * 7.5)
    assert ls.exits[0].normal == (0.0, 1.0) and ls.count == 10


def test_model_overrides_and_to_dict():
    s = load_scene(SCENES / "crossroad.toml", {"radius": "0.2", "friction_coefficient": 0.3})
    assert s.model.radius == 0.2 and s.model.friction_coefficient == 0.3
    d = s.to_dict()
    assert d["exits"][0] == {"name": "1", "label": "upper", "at": [6.5, 6.5], "width": 1.3,
                             "normal": [0.0, 1.0]}
    assert d["model"]["radius"] == 0.2 and d["count"] == 75
    assert d["walkable_area"] == pytest.approx(56.5)
    import json
    json.dumps(d)  # plain data only
    with pytest.raises(SceneError, match="'mass' must be > 0"):
        load_scene(SCENES / "crossroad.toml", {"mass": -1})


def test_inside_with_margin_is_exact_at_junction():
    s = load_scene(SCENES / "crossroad.toml")
    pts = np.array([[2.0, 1.5],      # main passage, 1.5 m from the long walls
                    [6.5, 3.2],      # crossroad mouth: inside, 1.25 m from the arm walls
                    [5.1, 3.1],      # outside (beyond the concave corner)
                    [5.0, 2.9],      # inside, 0.1 m from the top wall
                    [5.35, 3.05],    # inside the arm, 0.1 m from its side wall
                    [5.15, 2.9]])    # near the concave corner (5.25, 3): 0.1 m from the wall
    assert s.inside(pts).tolist() == [True, True, False, True, True, True]
    assert s.inside(pts, margin=0.2).tolist() == [True, True, False, False, False, False]
    assert s.inside(pts, margin=1.25).tolist() == [True, True, False, False, False, False]
    assert s.inside(pts, margin=1.26).tolist() == [True, False, False, False, False, False]
    # distance to the corner point (5.25, 3) from (5.15, 2.9) is 0.1 * sqrt 2
    d = geo.distance_to_edges(s.edges, [[5.15, 2.9]])[0]
    assert d == pytest.approx(0.1)  # nearest is the top wall y = 3 (x < 5.25)
    d = geo.distance_to_edges(s.edges, [[5.35, 2.9]])[0]
    assert d == pytest.approx(math.hypot(0.1, 0.1))  # nearest is the concave corner


# ---------------------------------------------------------------- boundary, walls

def test_boundary_edges_of_lshape():
    edges = geo.boundary_edges([Rect(0, 10, 0, 2.5), Rect(7.5, 10, 0, 10)])
    got = sorted((g.x0, g.y0, g.x1, g.y1, g.normal) for g in edges)
    assert got == sorted([(0.0, 0.0, 10.0, 0.0, (0.0, -1.0)), (10.0, 0.0, 10.0, 10.0, (1.0, 0.0)),
                          (7.5, 10.0, 10.0, 10.0, (0.0, 1.0)), (7.5, 2.5, 7.5, 10.0, (-1.0, 0.0)),
                          (0.0, 2.5, 7.5, 2.5, (0.0, 1.0)), (0.0, 0.0, 0.0, 2.5, (-1.0, 0.0))])
    assert sum(g.length for g in edges) == pytest.approx(2 * (10 + 10))


def _overlap_area(a: Rect, b: Rect) -> float:
    return max(0.0, min(a.x1, b.x1) - max(a.x0, b.x0)) * max(0.0, min(a.y1, b.y1) - max(a.y0, b.y0))


def _covered(boxes, pts):
    return geo.union_contains(boxes, pts)


def _check_walls(scene):
    t = scene.wall_thickness
    boxes = scene.walls()
    assert boxes
    # never overlapping the walkable area (nor each other)
    for b in boxes:
        for p in scene.passages:
            assert _overlap_area(b, p) == 0.0, (b, p)
    for i, a in enumerate(boxes):
        for b in boxes[i + 1:]:
            assert _overlap_area(a, b) == 0.0
    # band area = Chebyshev dilation minus walkable minus exit strips (exact)
    grown = [Rect(r.x0 - t, r.x1 + t, r.y0 - t, r.y1 + t) for r in scene.passages]
    band = geo.union_area(grown) - scene.walkable_area - sum(e.width * t for e in scene.exits)
    assert sum(b.area for b in boxes) == pytest.approx(band, abs=1e-6)
    # every boundary point just outside (and deeper in the band) is covered, except exits
    rng = np.random.default_rng(0)
    exits_seen = set()
    for g in scene.edges:
        s = np.linspace(0.0, 1.0, 401)[1:-1]  # the ends: see the corner checks below
        base = np.column_stack((g.x0 + s * (g.x1 - g.x0), g.y0 + s * (g.y1 - g.y0)))
        n = np.array(g.normal)
        at_exit = np.zeros(len(base), dtype=bool)
        at_end = np.zeros(len(base), dtype=bool)  # an opening's end: either is right
        for e in scene.exits:
            if e.normal == g.normal:
                tan = np.array(e.tangent)
                d = base - [e.x, e.y]
                on = np.abs(d @ n) < 1e-9
                along = np.abs(d @ tan)
                hit = on & (along < 0.5 * e.width - 1e-6)
                if hit.sum() > 10:
                    exits_seen.add(e.name)
                at_exit |= hit
                at_end |= on & (np.abs(along - 0.5 * e.width) <= 1e-6)
        for depth in (1e-6, 0.5 * t, t - 1e-6):
            p = base + depth * n
            cov = _covered(boxes, p)
            wall = ~at_exit & ~at_end
            assert cov[wall].all(), (g, depth, p[wall & ~cov][:3])
            assert not cov[at_exit].any(), (g, depth)  # exit strip is free
            assert not scene.inside(p).any()  # these points really are outside
    assert exits_seen == set(scene.exit_names)  # every opening was sampled
    # corners: square dilation fills the diagonal corner squares
    for g in scene.edges:
        for cx, cy in ((g.x0, g.y0), (g.x1, g.y1)):
            for dx in (-1, 1):
                for dy in (-1, 1):
                    p = np.array([[cx + dx * 0.7 * t, cy + dy * 0.7 * t]])
                    if not scene.inside(p)[0]:
                        assert _covered(boxes, p)[0], (cx, cy, dx, dy)
    # random points in the band: covered unless in an exit strip
    b = scene.bounds
    p = rng.uniform([b.x0 - t, b.y0 - t], [b.x1 + t, b.y1 + t], size=(20000, 2))
    in_band = geo.union_contains(grown, p) & ~scene.inside(p)
    strips = [geo.exit_strip(e, t) for e in scene.exits]
    free = geo.union_contains(strips, p)
    cov = _covered(boxes, p)
    assert cov[in_band & ~free].all()
    assert not cov[~in_band].any()  # no box outside the band
    assert not cov[free].any()  # nor in an exit strip
    return boxes


@pytest.mark.parametrize("path", [SCENES / "crossroad.toml", SCENES / "corridor.toml",
                                  TEST_SCENES / "lshape.toml", TEST_SCENES / "straight.toml"])
def test_wall_boxes_cover_boundary_and_spare_walkable(path):
    boxes = _check_walls(load_scene(path))
    assert len(boxes) <= 40


def test_wall_boxes_exact_for_crossroad():
    s = load_scene(SCENES / "crossroad.toml")
    boxes = s.walls()
    assert len(boxes) == 14
    # top exit: walls beside the 1.3 m opening, opening x in [5.85, 7.15] free
    top = sorted((b.x0, b.x1) for b in boxes if b.y0 == 6.5)
    assert top == [(4.75, 5.85), (7.15, 8.25)]
    assert all(b.y1 == 7.0 for b in boxes if b.y0 == 6.5)


def test_wall_boxes_fill_concave_and_convex_corners():
    rects = [Rect(0, 10, 0, 2.5), Rect(7.5, 10, 0, 10)]
    exits = [Exit("top", "", 8.75, 10.0, 1.3, (0.0, 1.0))]
    boxes = geo.wall_boxes(rects, exits, 0.5)
    pts = np.array([[-0.25, -0.25], [10.25, -0.25], [10.25, 10.25], [7.25, 10.25],
                    [7.25, 2.75], [7.4, 2.6]])  # convex corners, concave corner (7.5, 2.5)
    assert geo.union_contains(boxes, pts).all()
    assert not geo.union_contains(boxes, [[8.75, 10.25], [8.2, 10.49]]).any()


# ---------------------------------------------------------------- checks (bad files)

BAD_CASES = [
    ("syntax", r"TOML syntax error.*line 2\d"),
    ("unknown_key", r"exits\[0\]\.widht: unknown key.*did you mean 'width'"),
    ("unknown_key_nested", r"signs\[0\]\.routes\[1\]\.arm\.z: unknown key"),
    ("unknown_section", r"popluation: unknown key.*'population'"),
    ("missing_key", r"exits\[1\]\.width: missing required key"),
    ("missing_count", r"population\.count: missing required key"),
    ("wrong_type", r"exits\[0\]\.width: must be a finite number, got '1\.3' \(string\)"),
    ("wrong_type_count", r"population\.count: must be a whole number"),
    ("rect_reversed", r"passages\[1\]\.x: \[7\.75, 5\.25\] is empty or reversed"),
    ("disconnected", r"passages: the walkable area falls into 2 separate parts"),
    ("no_exits", r"exits: missing required section"),
    ("exit_off_boundary", r"exits\[1\]\.at: \(6\.5, -3\) is not on the boundary"),
    ("exit_across_corner", r"exits\[0\]\.at: the 1\.3 m opening .* not lie on one straight"),
    ("exit_overlap", r"exits\[2\]\.at: exit '3' overlaps exit exits\[0\]"),
    ("exit_duplicate", r"exits\[1\]\.name: duplicate exit name '1'"),
    ("exit_narrow", r"exits\[0\]\.width: 0\.3 m is narrower than one evacuee"),
    ("spawn_outside", r"spawn\[0\]: spawn region .* not inside the walkable area"),
    ("sign_area_outside", r"signs\[0\]\.area: recognition area .* not inside"),
    ("sign_arm_outside", r"signs\[0\]\.routes\[0\]\.arm: arm .* not inside"),
    ("sign_unknown_exit", r"signs\[0\]\.routes\[1\]\.exit: unknown exit '3'.*: 1, 2"),
    ("sign_one_route", r"signs\[0\]\.routes: must be an array of exactly two routes"),
    ("count_zero", r"population\.count: must be >= 1, got 0"),
    ("count_too_many", r"population\.count: 500 evacuees do not fit.*at most 207 discs"),
    ("wall_thin", r"scene\.wall_thickness: 0\.1 m is thinner than the evacuee radius 0\.215"),
    ("model_bad", r"model: 'radius' must be > 0"),
    ("model_unknown", r"model: unknown parameter 'raduis'"),
    ("t_max_bad", r"scene\.t_max: must be > 0"),
    ("spawn_count_sum", r"population\.count: 30 is not the sum 25 of the \[\[spawn\]\] counts \(10 \+ 15\)"),
    ("spawn_count_some", r"spawn\[1\]\.count: missing, while spawn\[0\] has a count"),
    ("spawn_count_too_many", r"spawn\[0\]\.count: 100 evacuees do not fit in this spawn region.*at most 78 "
                             r"discs.*lower spawn\[0\]\.count to <= 78"),
    ("spawn_count_zero", r"spawn\[0\]\.count: must be >= 1, got 0"),
    ("spawn_v0_reversed", r"spawn\[0\]\.v0: \[1\.5, 1\] is not a free-speed range with 0 < min <= max"),
    ("spawn_exit_unknown", r"spawn\[1\]\.exit: unknown exit '7'.*: 1, 2"),
    ("spawn_exit_no_count", r"spawn\[0\]\.exit: belongs to a spawn group, but the \[\[spawn\]\] entries have no count"),
    # scene events (docs/model.md §12)
    ("event_unknown_exit", r"events\[0\]\.close_exit: unknown exit '3'.*: 1, 2"),
    ("event_close_closed", r"events\[1\]\.close_exit: exit '1' is already closed"),
    ("event_close_at_start_closed", r"events\[0\]\.close_exit: exit '1' is already closed.*open = false"),
    ("event_open_open", r"events\[0\]\.open_exit: exit '2' is already open"),
    ("event_order", r"events\[1\]\.at: 2\.0 comes before the previous event's at = 5\.0"),
    ("event_after_t_max", r"events\[0\]\.at: 90\.0 s is outside the run \[0, t_max = 60\.0\]"),
    ("event_both_triggers", r"events\[0\]: needs exactly one of 'at' .* got at and after_evacuated"),
    ("event_no_trigger", r"events\[0\]: needs exactly one of 'at' .* got neither"),
    ("event_count_too_big", r"events\[0\]\.after_evacuated: 20 is outside \[1, count - 1 = 19\]"),
    ("event_all_closed", r"events: the events leave no exit open .*every evacuee cut off"),
    ("event_all_closed_mixed", r"events: the events leave no exit open"),
    ("exits_all_closed", r"events: the events leave no exit open"),
    # blocks (docs/model.md §12)
    ("block_outside", r"events\[0\]\.block: block x = \[14, 15\].*not entirely inside the walkable"),
    ("block_reversed", r"events\[0\]\.block\.x: \[3\.0, 2\.0\] is empty or reversed"),
    ("block_after_evacuated", r"events\[0\]\.after_evacuated: a block event takes only 'at' and 'block'"),
    ("block_cuts_off", r"events\[1\]\.block: .*spawn region 0 .* cut off from every exit open at t = 8 s"),
    ("block_on_exit", r"events\[0\]\.block: .* of the opening of exit '1'"),
]


@pytest.mark.parametrize("name, pattern", BAD_CASES, ids=[c[0] for c in BAD_CASES])
def test_bad_scene_raises_scene_error_naming_file_and_key(name, pattern):
    path = BAD / f"{name}.toml"
    with pytest.raises(SceneError, match=pattern) as info:
        load_scene(path)
    msg = str(info.value)
    assert msg.startswith(str(path))
    assert "Fix:" in msg
    assert isinstance(info.value, ValueError)


def test_every_bad_file_has_a_case():
    assert sorted(p.stem for p in BAD.glob("*.toml")) == sorted(c[0] for c in BAD_CASES)


def test_bad_files_differ_from_a_valid_base_only_in_the_fault(tmp_path):
    # The base of the bad files is valid: undo the fault of one and it loads.
    text = (BAD / "count_zero.toml").read_text().replace("count = 0", "count = 20")
    p = tmp_path / "ok.toml"
    p.write_text(text)
    s = load_scene(p)
    assert s.count == 20 and len(s.exits) == 2


def test_missing_file():
    with pytest.raises(SceneError, match="cannot read the scene file"):
        load_scene(TEST_SCENES / "no_such_scene.toml")
