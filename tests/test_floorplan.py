"""Floor plans (docs/model.md §8 "Floor plans"): polygon areas with obstacles,
exits on any edge, their checks, inside(), spawn, guards and the navigation fields."""
from __future__ import annotations

import hashlib
import math
import os

import numpy as np
import pytest

from conftest import CROSSROAD, TSCENES
from evac.model import floorplan as fp
from evac.model.behaviour import nav_floor, nav_needs
from evac.model.geometry import Exit, Rect
from evac.model.guards import Guards
from evac.model.navigation import _cache_key, build_navigation
from evac.model.population import place_evacuees
from evac.model.scene import Scene, SceneError, load_scene

PENTAGON = os.path.join(TSCENES, "pentagon.toml")
R = 0.215   # the default evacuee radius, m


def _text():
    with open(PENTAGON) as f:
        return f.read()


def _load(tmp_path, text, name="plan.toml"):
    p = tmp_path / name
    p.write_text(text)
    return load_scene(p)


# ---------------------------------------------------------------- loading

def test_pentagon_loads():
    s = load_scene(PENTAGON)
    assert s.floor_plan and s.floor is not None
    # 12 x 10 minus the cut corner (4 x 4 / 2) minus the 1 m^2 pillar
    assert s.walkable_area == pytest.approx(120 - 8 - 1, abs=1e-9)
    assert s.bounds == Rect(0.0, 12.0, 0.0, 10.0)
    slant, west = s.exits
    assert (slant.x, slant.y) == (10.0, 8.0)
    assert slant.width == pytest.approx(math.sqrt(2), abs=1e-12)
    assert slant.normal == pytest.approx((math.sqrt(0.5), math.sqrt(0.5)), abs=1e-12)
    assert (west.x, west.y, west.width, west.normal) == (0.0, 7.0, 1.2, (-1.0, 0.0))
    assert np.allclose(s.exit_segments()[0], ((10.5, 7.5), (9.5, 8.5)), atol=1e-12, rtol=0)
    # a centre past the slanted exit line counts as out, one before it does not
    assert slant.crossed([[10.1, 8.1], [9.9, 7.9]]).tolist() == [True, False]
    assert len(s.signs) == 1 and len(s.walkable_rings()) == 2   # exterior + the pillar's hole
    poly = s.walkable_polygon()
    assert poly.geom_type == "Polygon" and poly.area == pytest.approx(111.0)
    assert len(poly.interiors) == 1
    # canonical rings (as Scene.walkable_polygon, geometry.wkt): from the smallest vertex,
    # the shell counter-clockwise, the hole clockwise
    assert list(poly.exterior.coords) == [(0, 0), (12, 0), (12, 6), (8, 10), (0, 10), (0, 0)]
    assert list(poly.interiors[0].coords) == [(5, 4), (5, 5), (6, 5), (6, 4), (5, 4)]


def test_pentagon_round_trips_through_to_dict():
    s = load_scene(PENTAGON)
    d = s.to_dict()
    assert d["areas"] == [{"polygon": [[0.0, 0.0], [12.0, 0.0], [12.0, 6.0], [8.0, 10.0], [0.0, 10.0]]}]
    assert d["obstacles"] == [{"polygon": [[5.0, 4.0], [6.0, 4.0], [6.0, 5.0], [5.0, 5.0]]}]
    assert d["exits"][0]["segment"] == [[10.5, 7.5], [9.5, 8.5]]
    s2 = Scene.from_dict(d)
    assert s2 == s and s2.to_dict() == d


def test_rectangle_scene_data_has_no_floor_keys():
    d = load_scene(CROSSROAD).to_dict()
    assert "areas" not in d and "obstacles" not in d
    assert all("segment" not in e for e in d["exits"])


def test_wkt_and_holes_equal_polygon_and_obstacle(tmp_path):
    text = _text().replace(
        "polygon = [[0, 0], [12, 0], [12, 6], [8, 10], [0, 10]]",
        'wkt = "POLYGON ((0 0, 12 0, 12 6, 8 10, 0 10, 0 0))"')
    a = _load(tmp_path, text)
    b = load_scene(PENTAGON)
    assert a.walkable_rings() == b.walkable_rings() and a.exits == b.exits
    # a WKT area with the pillar as its own hole is the same walkable area
    text = _text().replace(
        "polygon = [[0, 0], [12, 0], [12, 6], [8, 10], [0, 10]]",
        'wkt = "POLYGON ((0 0, 12 0, 12 6, 8 10, 0 10, 0 0), (5 4, 6 4, 6 5, 5 5, 5 4))"')
    text = text.replace('[[obstacles]]\nname = "pillar"\npolygon = [[5, 4], [6, 4], [6, 5], [5, 5]]\n', "")
    c = _load(tmp_path, text, "holes.toml")
    assert c.walkable_area == pytest.approx(111.0) and not c.obstacles
    assert Scene.from_dict(c.to_dict()) == c     # an area with holes is written as wkt


def test_polygon_union_with_passages(tmp_path):
    # a rectangle passage joined to the pentagon's west wall widens the walkable area
    text = _text().replace("[[obstacles]]", "[[passages]]\nx = [-3.0, 0.0]\ny = [0.0, 5.0]\n\n[[obstacles]]")
    s = _load(tmp_path, text)
    assert s.walkable_area == pytest.approx(111.0 + 15.0)
    assert s.inside([[-1.5, 2.5], [-1.5, 6.0]]).tolist() == [True, False]


# ---------------------------------------------------------------- refusals

AREA = "polygon = [[0, 0], [12, 0], [12, 6], [8, 10], [0, 10]]"
PILLAR = "polygon = [[5, 4], [6, 4], [6, 5], [5, 5]]"
SLANT = "segment = [[10.5, 7.5], [9.5, 8.5]]"

REFUSALS = [
    ("self_intersecting", AREA, "polygon = [[0, 0], [12, 0], [0, 10], [12, 10]]",
     r"areas\[0\]\.polygon: is not a simple polygon: Self-intersection"),
    ("wkt_self_intersecting", AREA, 'wkt = "POLYGON ((0 0, 12 0, 0 10, 12 10, 0 0))"',
     r"areas\[0\]\.wkt: is not a simple polygon"),
    ("both_keys", AREA, AREA + '\nwkt = "POLYGON ((0 0, 1 0, 1 1, 0 0))"',
     r"areas\[0\]: needs exactly one of 'polygon' and 'wkt', got polygon and wkt"),
    ("too_few_vertices", AREA, "polygon = [[0, 0], [12, 0]]",
     r"areas\[0\]\.polygon: must be a list of at least three \[x, y\] vertices"),
    ("obstacle_outside", PILLAR, "polygon = [[11, 4], [13, 4], [13, 5], [11, 5]]",
     r"obstacles\[0\]: the obstacle is not inside the walkable area \(1 m\^2 of it outside"),
    ("obstacle_self_intersecting", PILLAR, "polygon = [[5, 4], [6, 5], [6, 4], [5, 5]]",
     r"obstacles\[0\]\.polygon: is not a simple polygon"),
    ("exit_inside", SLANT, "segment = [[10.0, 7.0], [9.0, 8.0]]",
     r"exits\[0\]\.segment: the opening is not on the boundary of the walkable area"),
    ("exit_across_corner", SLANT, "segment = [[12.0, 5.0], [11.5, 6.5]]",
     r"exits\[0\]\.segment: the opening does not lie on one straight edge"),
    ("exit_on_obstacle", SLANT, "segment = [[5.0, 4.0], [6.0, 4.0]]",
     r"exits\[0\]\.segment: the opening lies on an obstacle's outline"),
    ("exit_narrow", SLANT, "segment = [[10.1, 7.9], [9.9, 8.1]]",
     r"exits\[0\]\.segment: 0\.2828\d* m is narrower than one evacuee \(diameter 0\.43 m\)"),
    ("exit_segment_and_at", SLANT, SLANT + "\nat = [10.0, 8.0]",
     r"exits\[0\]\.at: an exit has either 'segment' or 'at' and 'width', not both"),
    ("exit_at_off_boundary", "at = [0.0, 7.0]", "at = [0.5, 7.0]",
     r"exits\[1\]\.at: the opening \(0\.5, 7\) is not on the outer boundary"),
    ("gap_to_wall", PILLAR, "polygon = [[5, 0.2], [6, 0.2], [6, 1], [5, 1]]",
     r"obstacles\[0\]: the gap of 0\.2 m at \(5.*, 0\.2\) between this obstacle and a wall or "
     r"another obstacle is narrower than an evacuee \(diameter 0\.43 m\)"),
    ("spawn_outside", "x = [1.0, 11.0]", "x = [1.0, 13.0]",
     r"spawn\[0\]: spawn region x = \[1, 13\], y = \[1, 5\.5\] is not inside the walkable area"),
]


@pytest.mark.parametrize("name, old, new, pattern", REFUSALS, ids=[c[0] for c in REFUSALS])
def test_refusals_name_the_key_and_the_fix(tmp_path, name, old, new, pattern):
    text = _text()
    assert old in text
    p = tmp_path / f"{name}.toml"
    p.write_text(text.replace(old, new, 1))
    with pytest.raises(SceneError, match=pattern) as info:
        load_scene(p)
    assert str(info.value).startswith(str(p)) and "Fix:" in str(info.value)


def test_gap_between_two_obstacles_and_a_neck(tmp_path):
    two = _text().replace("[[exits]]", "[[obstacles]]\npolygon = [[6.3, 4], [7, 4], [7, 5], [6.3, 5]]\n\n[[exits]]", 1)
    with pytest.raises(SceneError, match=r"obstacles\[0\]: the gap of 0\.3 m"):
        _load(tmp_path, two)
    touching = _text().replace("[[exits]]", "[[obstacles]]\npolygon = [[6, 4], [7, 4], [7, 5], [6, 5]]\n\n[[exits]]", 1)
    assert _load(tmp_path, touching, "touch.toml").walkable_area == pytest.approx(110.0)
    # two rooms joined by a 0.3 m slot: a neck no evacuee passes
    neck = _text().replace(AREA, "polygon = [[0, 0], [5, 0], [5, 5], [7, 5], [7, 0], [12, 0], [12, 6], "
                                 "[8, 10], [7, 10], [7, 5.3], [5, 5.3], [5, 10], [0, 10]]")
    neck = neck.replace('[[obstacles]]\nname = "pillar"\n' + PILLAR + "\n", "")
    with pytest.raises(SceneError, match=r"areas: the walkable area has a neck narrower than an evacuee "
                                         r"\(diameter 0\.43 m\): the part near"):
        _load(tmp_path, neck, "neck.toml")


def test_disconnected_areas(tmp_path):
    text = _text().replace("[[obstacles]]", "[[areas]]\npolygon = [[20, 0], [22, 0], [22, 2]]\n\n[[obstacles]]")
    with pytest.raises(SceneError, match=r"areas: the walkable area falls into 2 separate parts"):
        _load(tmp_path, text)


# ---------------------------------------------------------------- inside, spawn, guards

def test_inside_with_the_obstacle_as_a_hole():
    s = load_scene(PENTAGON)
    pts = [[5.5, 4.5],     # in the pillar
           [5.5, 5.1],     # 0.1 m above it
           [3.0, 3.0],     # open floor
           [10.9, 7.0],    # just inside the slanted wall (x + y = 18)
           [11.1, 7.0],    # just outside it
           [-0.1, 5.0]]
    assert s.inside(pts).tolist() == [False, True, True, True, False, False]
    assert s.inside(pts, margin=0.2).tolist() == [False, False, True, False, False, False]
    assert s.inside([[5.5, 5.25]], margin=0.2).tolist() == [True]


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_spawn_never_in_the_obstacle_nor_within_r_of_a_wall(seed):
    s = load_scene(PENTAGON)
    xy, v0 = place_evacuees(s, seed)
    assert xy.shape == (40, 2) and len(v0) == 40
    p0, p1 = s.boundary_segments()
    d_wall = fp.segment_distance(p0, p1, xy[:, 0], xy[:, 1])
    assert s.inside(xy).all()
    assert d_wall.min() >= R - 1e-9
    pillar = fp.polygon(s.obstacles[0])
    from shapely.geometry import Point
    assert min(pillar.distance(Point(*p)) for p in xy) >= R - 1e-9
    # every centre inside the spawn rectangle x = [1, 11], y = [1, 5.5], at least r inside it
    assert (xy[:, 0] >= 1 + R - 1e-9).all() and (xy[:, 1] <= 5.5 - R + 1e-9).all()
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    assert d[np.triu_indices(40, 1)].min() >= 2 * R - 1e-9
    again, _ = place_evacuees(s, seed)
    assert np.array_equal(again, xy)


def test_polygon_spawn_groups(tmp_path):
    text = _text().replace('x = [1.0, 11.0]\ny = [1.0, 5.5]', 'polygon = [[1, 1], [9, 1], [1, 9]]\ncount = 25')
    text = text.replace("[[signs]]",
                        "[[spawn]]\nwkt = \"POLYGON ((6 1, 11 1, 11 5, 6 5, 6 1))\"\ncount = 15\n\n[[signs]]")
    text = text.replace("[population]\ncount = 40\n", "")
    s = _load(tmp_path, text)
    assert [g.count for g in s.groups] == [25, 15] and s.groups[0].shape is not None
    xy, _ = place_evacuees(s, 4)
    a, b = xy[:25], xy[25:]
    assert (a[:, 0] + a[:, 1] <= 10 - R * math.sqrt(2) + 1e-9).all()     # inside the triangle, r from its hypotenuse
    assert s.inside(xy, R - 1e-9).all()
    assert (b[:, 0] >= 6 + R - 1e-9).all() and (b[:, 1] <= 5 - R + 1e-9).all()
    assert Scene.from_dict(s.to_dict()) == s
    too_many = text.replace("count = 25", "count = 200")
    with pytest.raises(SceneError, match=r"spawn\[0\]\.count: 200 evacuees do not fit in this spawn region "
                                         r"\(polygon\): at most \d+ discs"):
        _load(tmp_path, too_many, "many.toml")


def test_capacity_counts_the_obstacle_out(tmp_path):
    s = load_scene(PENTAGON)
    with_pillar = fp.hex_capacity(s.spawn_floor(), R)
    text = _text().replace('[[obstacles]]\nname = "pillar"\n' + PILLAR + "\n", "")
    without = fp.hex_capacity(_load(tmp_path, text).spawn_floor(), R)
    # 10 x 4.5 m less r at each side: rows of 23 / 22 discs at 0.372 m apart, 11 rows
    assert 230 <= without <= 260
    assert 0 < without - with_pillar <= 16     # the pillar's metre square and its ring of r


def test_guard_sees_a_centre_in_the_obstacle():
    s = load_scene(PENTAGON)
    g = Guards(s, s.model, 0.01)
    ok = np.array([[3.0, 3.0], [10.1, 8.1]])    # on the floor; just through the slanted exit
    assert g.check(0.0, ok, np.zeros((2, 2))) is None
    g = Guards(s, s.model, 0.01)
    bad = np.array([[3.0, 3.0], [5.5, 4.5]])
    assert "(5.500, 4.500) outside the walkable area" in g.check(0.0, bad, np.zeros((2, 2)))
    g = Guards(s, s.model, 0.01)
    assert "outside the walkable area" in g.check(0.0, np.array([[11.2, 7.0]]), np.zeros((1, 2)))


# ---------------------------------------------------------------- navigation

BOX_ROOM = """
[scene]
name = "box room"
[population]
count = 1
[[areas]]
polygon = [[0, 0], [10, 0], [10, 6], [0, 6]]
[[obstacles]]
polygon = [[4, 2], [6, 2], [6, 4], [4, 4]]
[[exits]]
name = "east"
segment = [[10, 0], [10, 6]]
[[spawn]]
x = [0.5, 2.5]
y = [0.5, 5.5]
"""


def _box_field(tmp_path):
    s = _load(tmp_path, BOX_ROOM, "box.toml")
    m = s.model
    return s, build_navigation(s.passages, s.exits, m.radius, m.nav_spacing, None, floor=nav_floor(s))


def test_distance_behind_the_obstacle_is_the_geodesic_round_it(tmp_path):
    s, f = _box_field(tmp_path)
    r, h = s.model.radius, s.model.nav_spacing
    # from P behind the 2 m square, the shortest disc-centre path to the exit line x = 10:
    # the tangent to the clearance circle round corner (4, 4), its arc up to the top
    # y = 4 + r, then straight to the line (closed form; paths keep r from the obstacle)
    for px, py in ((2.0, 3.3), (1.0, 3.6), (3.0, 3.1)):
        cx, cy = 4.0, 4.0
        d = math.hypot(cx - px, cy - py)
        tangent = math.sqrt(d * d - r * r)
        theta = math.atan2(cy - py, cx - px) + math.asin(r / d)   # heading of the tangent
        exact = tangent + r * theta + (10.0 - cx)
        got = float(f.distance([[px, py]])[0, 0])
        assert exact - 2 * h <= got <= exact * 1.0075 + 2 * h, (px, py, got, exact)
        # the direction points along the tangent, up round the obstacle's corner (within
        # the stencil's quantisation: its neighbouring directions are up to 14 degrees apart)
        e = f.direction([[px, py]], [0])[0]
        assert math.degrees(abs(math.atan2(e[1], e[0]) - theta)) < 8.0, (px, py, e, theta)
        assert e[1] > 0.1
    # straight ahead where nothing is in the way: the distance to the line
    assert float(f.distance([[3.0, 5.5]])[0, 0]) == pytest.approx(7.0, abs=2 * h)
    # above the obstacle the way is straight on (+x); below it too
    for y in (4.6, 1.4):
        e = f.direction([[5.0, y]], [0])[0]
        assert e[0] > 0.99
    # at the obstacle's back wall the direction turns round it, not into it
    e = f.direction([[3.6, 3.05]], [0])[0]
    assert e[1] > 0.5 and e[0] > 0


def test_nodes_in_and_near_the_obstacle_are_invalid(tmp_path):
    s, f = _box_field(tmp_path)
    r, h = s.model.radius, s.model.nav_spacing
    ny, nx = f.shape
    X = f.origin[0] + h * np.arange(nx)[None, :] + np.zeros((ny, 1))
    Y = f.origin[1] + h * np.arange(ny)[:, None] + np.zeros((1, nx))
    dx = np.maximum(np.maximum(4 - X, X - 6), 0)
    dy = np.maximum(np.maximum(2 - Y, Y - 4), 0)
    d_obstacle = np.hypot(dx, dy)
    assert not f.valid[d_obstacle < r - 1e-6].any()
    room = (X > r + 1e-6) & (X < 10 - 1e-6) & (Y > r + 1e-6) & (Y < 6 - r - 1e-6)
    assert f.valid[room & (d_obstacle > r + 1e-6)].all()


def test_floor_field_equals_the_rectangle_field_with_a_hole(tmp_path):
    # the same room as a passage with the square as a block hole (§12): the same algorithm
    s, f = _box_field(tmp_path)
    m = s.model
    ex = Exit("east", "", 10.0, 3.0, 6.0, (1.0, 0.0))
    g = build_navigation((Rect(0, 10, 0, 6),), (ex,), m.radius, m.nav_spacing, None,
                         holes=(Rect(4, 6, 2, 4),))
    assert f.shape == g.shape and f.origin == g.origin
    both = f.valid & g.valid
    assert (f.valid != g.valid).sum() <= 4          # round-off at the erosion's edge only
    assert np.abs(f.dist_grid[0][both] - g.dist_grid[0][both]).max() < 1e-6


def test_windowed_floor_fields_equal_whole_within_reach(tmp_path):
    s = load_scene(PENTAGON)
    m = s.model
    whole = build_navigation(s.passages, s.exits, m.radius, m.nav_spacing, None,
                             needs=nav_needs(s), floor=nav_floor(s))
    win = build_navigation(s.passages, s.exits, m.radius, m.nav_spacing, None, reach=10.0,
                           needs=nav_needs(s), floor=nav_floor(s))
    assert whole.whole and not win.whole
    D = win.dist_grid
    for k in range(len(s.exits)):
        ok = np.isfinite(D[k]) & (D[k] <= win.reach) & whole.valid
        assert ok.sum() > 1000
        assert np.array_equal(D[k][ok], whole.dist_grid[k][ok])


def test_rectangle_scene_fields_and_cache_key_unchanged():
    # recorded before the floor-plan code existed (commit 06493f3): the crossroad's fields,
    # bit for bit, and its cache key (the cache format evac-nav-3 stays for such scenes)
    s = load_scene(CROSSROAD)
    m = s.model
    f = build_navigation(s.passages, s.exits, m.radius, m.nav_spacing, None, needs=nav_needs(s))
    assert nav_floor(s) is None
    key = _cache_key(s.passages, s.exits, m.radius, m.nav_spacing, 48, 0.0, nav_needs(s), ())
    assert key == "9342e2ff85d3041996a559d3"
    digest = hashlib.sha256(f.dist_flat.tobytes() + f.dir_flat.tobytes() + f.valid.tobytes()
                            + f.windows.tobytes()).hexdigest()
    assert digest == "1c97ffe8eaed7a4cf968629cd23d59c3cbeabc451fd52049e678019e10ab1197"


def test_floor_cache_key_differs_from_the_rectangle_scene():
    s = load_scene(PENTAGON)
    m = s.model
    a = _cache_key(s.passages, s.exits, m.radius, m.nav_spacing, 48, 0.0, (), (), nav_floor(s))
    b = _cache_key(s.passages, s.exits, m.radius, m.nav_spacing, 48, 0.0, (), ())
    assert a != b


# ---------------------------------------------------------------- signs

def test_polygon_arm_counts_only_inside_the_polygon():
    from evac.model.signs import SignSystem, route_counts
    s = load_scene(PENTAGON)
    sign = s.signs[0]
    arm = sign.routes[0].arm
    assert isinstance(arm, fp.Region) and (arm.x0, arm.x1, arm.y0, arm.y1) == (8.0, 11.5, 5.5, 8.5)
    # (11.0, 6.8) is in the arm's box and on the floor, but beyond its slanted side
    pts = np.array([[9.0, 6.5], [11.0, 6.8], [9.5, 7.5], [2.0, 7.0], [6.0, 6.0]])
    assert arm.contains(pts).tolist() == [True, False, True, False, False]
    alive = np.ones(5, dtype=bool)
    target = np.array([0, 0, 0, 1, 1])
    counts = route_counts("in_arm", pts, alive, sign, target, np.full(5, -1), 0, np.array([0, 1]))
    assert counts.tolist() == [2, 1]
    ss = SignSystem(s.signs, list(s.exit_names), "A", math.inf, "in_arm", 1.0,
                    np.random.default_rng(0), 5)
    _, m = ss.arms.inside(pts)
    assert m.sum(axis=0).tolist() == [2, 1]
    assert ss.areas.first(pts).tolist() == [-1, -1, -1, -1, 0]
    d = s.to_dict()
    assert d["signs"][0]["routes"][0]["arm"] == {"polygon": [[8.0, 5.5], [11.5, 5.5], [10.5, 7.5],
                                                             [9.5, 8.5], [8.0, 8.0]]}
    assert Scene.from_dict(d) == s


def test_polygon_arm_outside_is_refused(tmp_path):
    text = _text().replace("[11.5, 5.5], [10.5, 7.5]", "[12.5, 5.5], [10.5, 7.5]")
    with pytest.raises(SceneError, match=r"signs\[0\]\.routes\[0\]\.arm: arm \(polygon, box x = \[8, 12\.5\].* "
                                         r"not inside the walkable area"):
        _load(tmp_path, text)


# ---------------------------------------------------------------- end to end (needs the oriented walls)

@pytest.mark.yade
@pytest.mark.skipif(not hasattr(__import__("evac.model.geometry", fromlist=["x"]), "polygon_wall_boxes"),
                    reason="needs geometry.polygon_wall_boxes (the oriented walls, branch walls)")
def test_pentagon_runs_and_nobody_leaves_the_walkable_area(tmp_path):
    import pandas as pd
    from evac import columns as C
    from evac.model.geometry import ExitLines
    from evac.model.params import RunParams
    from evac.run.simulation import simulate
    s = load_scene(PENTAGON)
    meta = simulate(s, RunParams(seed=1, trajectories_every=0.1), str(tmp_path))
    assert meta["status"] == "completed" and meta["evacuated"] == 40
    ex = pd.read_csv(tmp_path / C.EXITS_CSV, dtype={C.EXIT: str}).set_index(C.EXIT)[C.EVACUATED]
    assert ex["slant"] > 0 and ex["west"] > 0 and ex.sum() == 40
    tr = pd.read_csv(tmp_path / C.TRAJECTORIES_CSV)
    xy = tr[[C.X, C.Y]].to_numpy()
    ok = s.inside(xy) | (ExitLines(s.exits).first_crossed(xy) >= 0)
    assert ok.all(), xy[~ok][:5]
    from shapely.geometry import Point
    pillar = fp.polygon(s.obstacles[0])
    assert min(pillar.distance(Point(*p)) for p in xy) > 0.5 * R   # discs press on it, centres stay out


def test_blocks_in_a_floor_plan(tmp_path):
    text = _text() + "\n[[events]]\nat = 2.0\nblock = { x = [2.0, 3.0], y = [0.0, 4.0] }\n"
    s = _load(tmp_path, text)
    assert len(s.blocks) == 1
    m = s.model
    f = build_navigation(s.passages, s.exits, m.radius, m.nav_spacing, None, needs=nav_needs(s),
                         holes=(s.blocks[0].rect,), floor=nav_floor(s))
    g = build_navigation(s.passages, s.exits, m.radius, m.nav_spacing, None, needs=nav_needs(s),
                         floor=nav_floor(s))
    assert not f.is_valid([[2.5, 2.0]])[0] and g.is_valid([[2.5, 2.0]])[0]
    # from (3.5, 1), east of the block, the way to the west exit goes round its corner (3, 4)
    assert f.distance([[3.5, 1.0]])[0, 1] > g.distance([[3.5, 1.0]])[0, 1] + 0.4
    over = _text() + "\n[[events]]\nat = 2.0\nblock = { x = [4.5, 5.5], y = [3.0, 4.5] }\n"
    with pytest.raises(SceneError, match=r"events\[0\]\.block: block x = \[4\.5, 5\.5\].* not entirely inside"):
        _load(tmp_path, over, "over.toml")


@pytest.mark.yade
@pytest.mark.skipif(not hasattr(__import__("evac.model.geometry", fromlist=["x"]), "segment_box"),
                    reason="needs geometry.segment_box (the oriented walls, branch walls)")
def test_closing_the_slanted_exit_puts_an_oriented_box_in_it(tmp_path):
    import pandas as pd
    from evac import columns as C
    from evac.model.geometry import Box
    from evac.model.params import RunParams
    from evac.run.simulation import simulate
    s = _load(tmp_path, _text() + '\n[[events]]\nat = 3.0\nclose_exit = "slant"\n')
    box = s.exit_box(0)
    assert isinstance(box, Box)
    assert math.cos(box.angle) * math.sin(box.angle) == pytest.approx(-0.5)   # along the slanted edge
    assert (box.hx, box.hy) == pytest.approx((0.5 * math.sqrt(2), 0.25))      # the opening x half the wall
    # the box lies outside the opening: its centre half a wall thickness out along the normal
    assert np.allclose(box.centre, (10 + 0.25 * math.sqrt(0.5), 8 + 0.25 * math.sqrt(0.5)))
    assert s.exit_box(1) == Rect(-0.5, 0.0, 6.4, 7.6)   # the west exit: the axis-aligned strip
    meta = simulate(s, RunParams(seed=1), str(tmp_path / "run"))
    assert meta["status"] == "completed"
    a = pd.read_csv(tmp_path / "run" / C.AGENTS_CSV, dtype={C.EXIT: str})
    late = a[(a[C.EXIT] == "slant") & (a[C.T_EXIT] > 3.0 + 0.01 + 1e-9)]
    assert len(late) == 0 and (a[C.EXIT] == "west").sum() > 30


def test_peer_input_of_a_floor_plan():
    """The JuPedSim input (evac/workflows/peer.py) of a floor plan: the polygon with its
    obstacle as a hole, of the scene's walkable area; our 40 evacuees."""
    from shapely.geometry import Polygon
    from evac.workflows.peer import scene_for_peer
    scene = load_scene(os.path.join(TSCENES, "pentagon.toml"))
    d = scene_for_peer(scene, 1)
    poly = Polygon(d["walkable"]["shell"], d["walkable"]["holes"])
    assert len(d["walkable"]["holes"]) == 1 and poly.is_valid
    assert poly.area == pytest.approx(scene.walkable_area, rel=1e-12) and len(d["agents"]["xy"]) == scene.count
