"""Walls at any angle (docs/model.md §2, thick walls): oriented boxes (geometry.Box), the walls
of a polygon area (geometry.polygon_wall_boxes), and their contact forces read back from YADE."""
import math

import numpy as np
import pytest

from evac.model.forces import pseudo_wall_forces, wall_contact_force_reference
from evac.model.geometry import (Box, Rect, locate_openings, orient_rings, polygon_wall_boxes, ring_edges,
                                 segment_box, signed_area)
from evac.model.params import ModelParams

T = 0.5          # wall thickness, m
R = 0.215        # evacuee radius, m


def rot(pts, deg, about=(0.0, 0.0)):
    a = math.radians(deg)
    m = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
    p = np.asarray(pts, dtype=float) - about
    return p @ m.T + about


def on_edge(p0, p1, f0, f1):
    """The segment from fraction f0 to f1 of the edge p0 -> p1."""
    p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
    return (tuple(p0 + f0 * (p1 - p0)), tuple(p0 + f1 * (p1 - p0)))


SQUARE = [np.array([(0, 0), (4, 0), (4, 4), (0, 4)], float)]
ROT30 = [rot([(0, 0), (4, 0), (4, 3), (0, 3)], 30.0)]                      # a 4 x 3 room turned by 30°
SLANT = [np.array([(0, 0), (5, 0), (5 + 3 * math.tan(math.radians(30)), 3), (0, 3)])]   # one side 30° off vertical
TRIANGLE = [rot([(0, 0), (6, 0), (1, 4)], 30.0)]                             # acute corners, no edge axis-aligned
LSHAPE = [np.array([(0, 0), (4, 0), (4, 2), (2, 2), (2, 4), (0, 4)], float)[::-1]]   # given clockwise
HOLED = [np.array([(0, 0), (8, 0), (8, 6), (0, 6)], float),
         np.array([(3, 2), (5, 2), (5, 4), (3, 4)], float)]                  # given counter-clockwise
THIN = [np.array([(0, 0), (8, 0), (8, 6), (0, 6)], float),
        np.array([(3, 1), (3.2, 1), (3.2, 5), (3, 5)], float)]               # a 0.2 m partition wall
SPIKE = [np.array([(0, 0), (6, 0), (6, 4), (3.5, 4), (3, 1.5), (2.5, 4), (0, 4)], float)]

CASES = {
    "square": (SQUARE, [((1.0, 0.0), (2.2, 0.0))]),
    "rot30": (ROT30, [on_edge(*ROT30[0][[1, 2]], 0.3, 0.7)]),
    "slant": (SLANT, [on_edge(*SLANT[0][[1, 2]], 0.25, 0.75)]),
    "triangle": (TRIANGLE, [on_edge(*TRIANGLE[0][[2, 0]], 0.4, 0.6)]),
    "slant_door_at_corner": (SLANT, [on_edge(*SLANT[0][[1, 2]], 0.0, 0.4)]),   # no mitre into the door
    "lshape": (LSHAPE, [((4.0, 0.6), (4.0, 1.6))]),
    "holed": (HOLED, [((8.0, 2.0), (8.0, 3.5))]),
    "thin": (THIN, []),
    "spike": (SPIKE, []),
}


def inside_polygon(rings, xy):
    """Even-odd rule over all rings: True strictly inside the walkable area (up to round-off)."""
    xy = np.asarray(xy, float)
    inside = np.zeros(len(xy), dtype=bool)
    for r in rings:
        a, b = np.asarray(r, float), np.roll(np.asarray(r, float), -1, axis=0)
        for (x0, y0), (x1, y1) in zip(a, b):
            cross = (y0 > xy[:, 1]) != (y1 > xy[:, 1])
            with np.errstate(divide="ignore", invalid="ignore"):
                xc = x0 + (xy[:, 1] - y0) * (x1 - x0) / (y1 - y0)
            inside ^= cross & (xy[:, 0] < xc)
    return inside


def seg_distance(xy, segs):
    """(N,) distance from points to the nearest of the segments ((x0, y0), (x1, y1))."""
    xy = np.asarray(xy, float)
    out = np.full(len(xy), np.inf)
    for p0, p1 in segs:
        p0, p1 = np.asarray(p0, float), np.asarray(p1, float)
        d = p1 - p0
        lam = np.clip((xy - p0) @ d / (d @ d), 0.0, 1.0)
        out = np.minimum(out, np.hypot(*(xy - (p0 + lam[:, None] * d)).T))
    return out


def in_any(boxes, xy, margin=0.0):
    m = np.zeros(len(xy), dtype=bool)
    for b in boxes:
        m |= b.contains(xy, margin)
    return m


def grid(rings, pad, h):
    pts = np.concatenate([np.asarray(r, float) for r in rings])
    lo, hi = pts.min(axis=0) - pad, pts.max(axis=0) + pad
    gx, gy = np.meshgrid(np.arange(lo[0], hi[0], h) + 0.5 * h * 0.37, np.arange(lo[1], hi[1], h) + 0.5 * h * 0.61)
    return np.column_stack([gx.ravel(), gy.ravel()])


def boundary(rings):
    p0, p1, _ = ring_edges(rings)
    return list(zip(p0, p1))


# ------------------------------------------------------------------- Box
def test_box_matches_rect_and_rotates():
    r = Rect(1.0, 3.0, -1.0, 0.5)
    b = Box.from_rect(r)
    assert (b.cx, b.cy, b.hx, b.hy, b.angle) == (2.0, -0.25, 1.0, 0.75, 0.0)
    rng = np.random.default_rng(1)
    xy = rng.uniform(-2, 6, size=(500, 2))
    np.testing.assert_array_equal(b.contains(xy), r.contains(xy))
    np.testing.assert_array_equal(b.contains(xy, 0.2), r.contains(xy, 0.2))
    np.testing.assert_allclose(b.nearest(xy), r.nearest(xy), atol=1e-15)
    np.testing.assert_allclose(b.corners(), r.corners(), atol=1e-15)
    # turned by 30°: the same box in its own frame
    t = Box(1.0, 2.0, 1.5, 0.25, math.radians(30))
    u = np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    v = np.array([-0.5, math.cos(math.radians(30))])
    q = np.array([[1.0, 2.0]]) + np.array([[1.4, 0.2], [1.6, 0.0], [0.0, 0.3], [-2.0, -1.0]]) @ np.array([u, v])
    np.testing.assert_array_equal(t.contains(q), [True, False, False, False])
    near = t.nearest(q)
    own = np.array([[1.4, 0.2], [1.5, 0.0], [0.0, 0.25], [-1.5, -0.25]])   # the nearest points in the box's frame
    np.testing.assert_allclose(near, np.array([[1.0, 2.0]]) + own @ np.array([u, v]), atol=1e-14)
    np.testing.assert_allclose(t.distance(q), [0.0, 0.1, 0.05, math.hypot(0.5, 0.75)], atol=1e-14)
    assert signed_area(t.corners()) == pytest.approx(t.area, rel=1e-12)


def test_orient_rings_normalises():
    ext, hole = orient_rings([LSHAPE[0], HOLED[1]])   # a clockwise exterior, a counter-clockwise hole
    assert signed_area(ext) > 0 and signed_area(hole) < 0
    # closing vertex, a repeated vertex and a collinear one are dropped
    r, = orient_rings([[(0, 0), (2, 0), (2, 0), (4, 0), (4, 3), (0, 3), (0, 0)]])
    np.testing.assert_array_equal(r, [(0, 0), (4, 0), (4, 3), (0, 3)])
    _, _, n = ring_edges(SQUARE)
    np.testing.assert_array_equal(n, [(0, -1), (1, 0), (0, 1), (-1, 0)])


# ---------------------------------------------------------- polygon_wall_boxes
@pytest.mark.parametrize("name", list(CASES))
def test_polygon_walls_never_overlap_the_walkable_area(name):
    rings, ops = CASES[name]
    boxes = polygon_wall_boxes(rings, ops, T)
    xy = grid(rings, 0.0, 0.02)
    inner = xy[inside_polygon(rings, xy) & (seg_distance(xy, boundary(rings)) > 1e-9)]
    assert len(inner) > 10000
    assert not in_any(boxes, inner).any()
    for b in boxes:                     # and no box corner reaches into it
        assert not (inside_polygon(rings, b.corners()) & (seg_distance(b.corners(), boundary(rings)) > 1e-9)).any()


@pytest.mark.parametrize("name", [n for n in CASES if n not in ("spike", "thin")])
def test_polygon_walls_cover_the_band_outside_closing_every_corner(name):
    """Every point outside the area nearer than t to its boundary is in a box (the corners
    included), except near the openings; a disc of radius r cannot pass anywhere."""
    rings, ops = CASES[name]
    boxes = polygon_wall_boxes(rings, ops, T)
    xy = grid(rings, T, 0.01)
    d = seg_distance(xy, boundary(rings))
    band = ~inside_polygon(rings, xy) & (d > 1e-6) & (d < T - 1e-6)
    if ops:
        band &= seg_distance(xy, ops) > T
    assert band.sum() > 5000
    assert in_any(boxes, xy[band]).all()


@pytest.mark.parametrize("name", list(CASES))
def test_polygon_walls_just_beyond_each_edge_and_beyond_openings(name):
    rings, ops = CASES[name]
    boxes = polygon_wall_boxes(rings, ops, T)
    p0, p1, n = ring_edges(rings)
    for a, b, nn in zip(p0, p1, n):
        f = np.linspace(0.0, 1.0, 201)[:, None]
        pts = a + f * (b - a) + 0.1 * nn
        keep = ~inside_polygon(rings, pts) & (seg_distance(pts, boundary(rings)) > 0.099)
        if ops:
            keep &= seg_distance(pts, ops) > 0.1 + 1e-6
        if name == "spike":            # the spike's last 0.5 m (0.1 m of the wall is narrower there)
            keep &= np.hypot(*(pts - (3.0, 1.5)).T) > 0.5
        assert keep.any()
        assert in_any(boxes, pts[keep]).all(), (name, a, b)
    for q0, q1 in ops:                 # beyond an opening: the strip straight outward stays open
        q0, q1 = np.asarray(q0), np.asarray(q1)
        k = int(np.argmin([seg_distance([0.5 * (q0 + q1)], [(a, b)])[0] for a, b in zip(p0, p1)]))
        along = q0 + np.linspace(0.02, 0.98, 49)[:, None] * (q1 - q0)
        for depth in (0.01, 0.1, 0.25, 0.45, 0.6):
            assert not in_any(boxes, along + depth * n[k], 1e-9).any(), (name, depth)
        # and the wall on either side of it reaches its ends (an end at a corner: that corner
        # is left open beyond the door)
        for end, away in ((q0, q0 - q1), (q1, q1 - q0)):
            if min(np.hypot(*(end - p0[k])), np.hypot(*(end - p1[k]))) < 1e-9:
                continue
            p = end + 0.01 * away / np.hypot(*away) + 0.1 * n[k]
            assert in_any(boxes, p[None]).all()


def test_polygon_walls_details():
    # the square: mitred corners (each box runs t past a 90° corner), the opening cuts the bottom wall
    b = polygon_wall_boxes(SQUARE, [((1.0, 0.0), (2.2, 0.0))], T)
    assert len(b) == 5
    assert (b[0].cx, b[0].hx, b[0].hy) == pytest.approx((0.25, 0.75, 0.25))     # x in [-0.5, 1]
    assert (b[1].cx, b[1].hx) == pytest.approx((3.35, 1.15))                    # x in [2.2, 4.5]
    assert all(x.area == pytest.approx(x.hx * x.hy * 4) for x in b)
    # the 30° room: every box turned by a multiple of 90° from 30°
    for x in polygon_wall_boxes(ROT30, [], T):
        assert (math.degrees(x.angle) - 30.0) % 90.0 == pytest.approx(0.0, abs=1e-9) or \
            (math.degrees(x.angle) - 30.0) % 90.0 == pytest.approx(90.0, abs=1e-9)
        assert x.hy == pytest.approx(0.5 * T)
    # a 0.2 m partition: its long sides' boxes are 0.2 m deep (they fill it), not t
    hy = sorted(x.hy for x in polygon_wall_boxes(THIN, [], T))
    assert hy[:2] == pytest.approx([0.1, 0.1]) and hy[2:] == pytest.approx([0.25] * 6)
    with pytest.raises(ValueError, match="no boundary edge"):
        polygon_wall_boxes(SQUARE, [((1.0, 0.5), (2.0, 0.5))], T)


def test_openings_located_and_closed_by_a_segment_box():
    """locate_openings finds an opening's edge and span; segment_box over it with the edge's
    outward normal (a closed exit, §12) fills the gap the walls left open."""
    rings, ops = CASES["rot30"]
    (j, s0, s1), = locate_openings(rings, ops)
    p0, p1, n = ring_edges(rings)
    length = np.hypot(*(p1[j] - p0[j]))
    assert j == 1 and (s0, s1) == pytest.approx((0.3 * length, 0.7 * length), abs=1e-12)
    walls = polygon_wall_boxes(rings, ops, T)
    door = segment_box(*ops[0], n[j], T)
    assert (door.hx, door.hy, door.angle) == pytest.approx((0.2 * length, 0.5 * T, math.radians(120.0)))
    q0, q1 = np.asarray(ops[0][0]), np.asarray(ops[0][1])
    beyond = q0 + np.linspace(0.01, 0.99, 51)[:, None] * (q1 - q0) + 0.2 * n[j]
    assert not in_any(walls, beyond).any() and door.contains(beyond).all()
    xy = grid(rings, 0.0, 0.02)
    assert not door.contains(xy[inside_polygon(rings, xy) & (seg_distance(xy, boundary(rings)) > 1e-9)]).any()


# ------------------------------------------------------- pseudo-forces from walls (§4)
def test_pseudo_wall_forces_with_oriented_boxes():
    m = ModelParams(pseudo_walls=True)
    rng = np.random.default_rng(4)
    pos = rng.uniform(-1.5, 1.5, size=(300, 2))
    vel = rng.normal(0, 0.5, size=(300, 2))
    ang = rng.uniform(0, 2 * np.pi, 300)
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    rect = Rect(-0.4, 0.6, -0.3, 0.2)
    f_rect = pseudo_wall_forces(pos, vel, e, [rect], m)
    assert (np.hypot(*f_rect.T) > 1.0).sum() > 30                 # many evacuees feel the wall
    # an axis-aligned Box: the Rect result
    np.testing.assert_allclose(pseudo_wall_forces(pos, vel, e, [Box.from_rect(rect)], m), f_rect,
                               rtol=1e-12, atol=1e-9)
    # the box turned by 30° about a point: the Rect result in the turned frame
    a = math.radians(30.0)
    c0 = np.array([0.7, -0.2])

    def turn(p):                                                 # vectors
        return rot(p, 30.0, about=(0.0, 0.0))
    box = Box(*(turn(np.array([rect.centre]))[0] + c0), 0.5 * rect.width, 0.5 * rect.height, a)
    f_box = pseudo_wall_forces(turn(pos) + c0, turn(vel), turn(e), [box], m)
    np.testing.assert_allclose(f_box, turn(f_rect), rtol=1e-9, atol=1e-9 * np.abs(f_rect).max())


# ------------------------------------------------------- YADE: contact forces on oriented walls
DT = 0.01


def law(m: ModelParams):
    return dict(kn=m.kn, cn=m.cn, ks=m.ks, cs=m.cs, mu=m.friction_coefficient, dt=DT)


def record(world, steps, force=None):
    """Per step, the exact state YADE's contact law used and the contact force it made; with
    ``force`` (2,), that force is applied to evacuee 0 every step (the thrust)."""
    rows = []

    def hook(w):
        rows.append((*w.body_state(0), w.contact_forces(0)))
        if force is not None:
            w.apply_forces(np.array([force], dtype=float))
    world.run(hook, steps)
    return [np.array(c) for c in zip(*rows)]


@pytest.fixture
def yade_bridge():
    from evac.engine import yade_bridge as bridge
    return bridge


@pytest.mark.yade
def test_yade_force_on_a_wall_turned_by_30_degrees(yade_bridge):
    m = ModelParams()
    a = math.radians(30.0)
    wall = Box(1.0, 0.5, 2.0, 0.25, a)
    nrm, tan = wall.v, wall.u                      # the face at w = +hy, its outward normal
    delta = 0.02
    x0 = np.array([wall.cx, wall.cy]) + 0.3 * tan + (wall.hy + m.radius - delta) * nrm
    w = yade_bridge.World(m, DT, [wall], x0[None])
    X, V, F = record(w, 1)                          # at rest: k_u δ along the turned normal
    np.testing.assert_allclose(F[0], m.kn * delta * nrm, rtol=1e-9, atol=1e-9 * m.kn * delta)
    assert np.hypot(*F[0]) == pytest.approx(183.6, rel=1e-9)
    # approaching at 0.5 m/s and sliding along the wall at 0.4 m/s: the whole law (§2), step by step
    w = yade_bridge.World(m, DT, [wall], (x0 + 0.01 * nrm)[None])
    w.set_velocity(0, -0.5 * nrm + 0.4 * tan)
    X, V, F = record(w, 8)
    ref = wall_contact_force_reference(X, V, m.radius, wall, **law(m))
    assert (ref["delta"] > 0).sum() >= 5
    fn0 = m.kn * (delta - 0.01) + m.cn * 0.5        # step 0 by hand, in the wall's frame
    ft0 = m.ks * DT * 0.4 + m.cs * 0.4
    np.testing.assert_allclose(F[0], fn0 * nrm - ft0 * tan, rtol=1e-9)
    np.testing.assert_allclose(F, ref["f"], rtol=1e-9, atol=1e-9 * np.abs(ref["f"]).max())


CORNER_ROOM = [rot([(0, 0), (4, 0), (4, 4), (0, 4)], 30.0)]   # a square room turned by 30°


@pytest.mark.yade
def test_yade_corner_force_is_the_sum_over_its_boxes_and_holds_a_push(yade_bridge):
    m = ModelParams()
    walls = polygon_wall_boxes(CORNER_ROOM, [], T)
    ring = orient_rings(CORNER_ROOM)[0]
    vtx = ring[1]                                  # the corner at the turned (4, 0)
    inward = ring[0] + ring[2] - 2 * vtx
    inward /= np.hypot(*inward)                    # along the bisector, into the room
    # a disc in the corner, 0.03 m into both walls: at rest, the sum of k_u δ n over the boxes it touches
    x0 = vtx + (m.radius - 0.03) * math.sqrt(2.0) * inward
    touching = [b for b in walls if b.distance(x0[None])[0] < m.radius]
    assert len(touching) == 2
    w = yade_bridge.World(m, DT, walls, x0[None])
    X, V, F = record(w, 1)
    ref = sum(wall_contact_force_reference(X, V, m.radius, b, **law(m))["f"][0] for b in touching)
    np.testing.assert_allclose(F[0], ref, rtol=1e-9)
    np.testing.assert_allclose(F[0], 2 * m.kn * 0.03 / math.sqrt(2.0) * inward, rtol=1e-9)
    # pushed into the corner with 2,000 N for 3 s: it settles inside the room, each wall taking
    # 2,000 / sqrt(2) N (overlap 0.154 m < r), and never gets out through the corner
    # (μ = 0: with friction the tangential springs keep part of the load, and the rest state
    # depends on the way in)
    m = ModelParams(friction_coefficient=0.0)
    push = -2000.0 * inward
    w = yade_bridge.World(m, DT, walls, (vtx + 0.5 * inward)[None])
    X, V, F = record(w, 300, force=push)
    assert inside_polygon(CORNER_ROOM, X).all()
    depth = (X - vtx) @ inward                     # centre's distance from the corner along the bisector
    assert depth.min() > 0.05
    d_eq = 2000.0 / math.sqrt(2.0) / m.kn
    assert depth[-1] == pytest.approx((m.radius - d_eq) * math.sqrt(2.0), rel=1e-3)
    np.testing.assert_allclose(F[-1], -push, rtol=1e-3)
    ref = sum(wall_contact_force_reference(X[-1:], V[-1:], m.radius, b, **law(m))["fn"][0] for b in touching)
    np.testing.assert_allclose(F[-1], ref, rtol=1e-3)


@pytest.mark.yade
def test_yade_closed_corner_holds_where_open_boxes_let_through(yade_bridge):
    """At 4,000 N into the corner (each wall would take 2,830 N, overlap 0.31 m > r: past the
    soft walls' limit) the centre goes past the corner point: the mitred boxes still stop
    it there, the edge boxes alone (the same boxes without the corner closure) let it out."""
    m = ModelParams(friction_coefficient=0.0)
    ring = orient_rings(CORNER_ROOM)[0]
    vtx = ring[1]
    inward = ring[0] + ring[2] - 2 * vtx
    inward /= np.hypot(*inward)
    p0, p1, n = ring_edges(CORNER_ROOM)
    open_corner = [Box(*(0.5 * (a + b) + 0.5 * T * nn), 0.5 * np.hypot(*(b - a)), 0.5 * T,
                       math.atan2(*(b - a)[::-1])) for a, b, nn in zip(p0, p1, n)]
    push = -4000.0 * inward
    depth = {}
    for name, walls in (("closed", polygon_wall_boxes(CORNER_ROOM, [], T)), ("open", open_corner)):
        w = yade_bridge.World(m, DT, walls, (vtx + 0.5 * inward)[None])
        X, V, F = record(w, 300, force=push)
        depth[name] = (X - vtx) @ inward
        if name == "closed":
            np.testing.assert_allclose(F[-1], -push, rtol=1e-3)    # held at rest
    assert depth["closed"].min() > -0.2
    assert depth["open"][-1] < -1.0                              # gone through the corner


# ------------------------------------------------------- guards (record): overlap with oriented walls
class _WallsAs:
    """A scene whose walls() are other boxes (the rest is the real scene's)."""

    def __init__(self, scene, walls):
        self._scene, self._walls = scene, walls

    def walls(self):
        return self._walls

    def __getattr__(self, name):
        return getattr(self._scene, name)


def test_guards_record_wall_overlap_of_oriented_boxes():
    from evac.model.guards import Guards
    from evac.model.params import GuardConfig
    from evac.model.scene import load_scene
    from conftest import CROSSROAD
    sc = load_scene(CROSSROAD)
    xy = np.array([(1.0 + 0.6 * i, 1.5) for i in range(10)])
    xy[5] = [8.0, 0.15]                                   # 0.065 m into the lower wall
    vel = np.tile([1.2, 0.0], (len(xy), 1))

    def overlap(walls):
        g = Guards(_WallsAs(sc, walls), sc.model, 0.01, GuardConfig(record=True))
        assert g.check(0.0, xy, vel) is None
        return g.summary()["max_wall_overlap"]
    rects = sc.walls()
    assert overlap(rects) == pytest.approx(0.065, abs=1e-9)
    assert overlap([Box.from_rect(r) for r in rects]) == pytest.approx(0.065, abs=1e-9)
    # a box turned by 30° whose face passes 0.1 m from the evacuee at (3.4, 1.5): overlap r - 0.1
    tilt = Box(3.4, 1.5, 0.2, 0.25, math.radians(30.0))
    tilt = Box(*(np.array([3.4, 1.5]) - (0.25 + 0.1) * tilt.v), 0.2, 0.25, tilt.angle)
    assert overlap(rects + [tilt]) == pytest.approx(R - 0.1, abs=1e-9)
