"""Polygon floor plans: walkable areas, obstacles, exits on any edge (docs/model.md §8
"Floor plans").

A *shape* is plain data: a tuple of rings, the exterior first, then its holes, each ring
a tuple of (x, y) vertices in m (no closing vertex; the exterior counter-clockwise, the
holes clockwise, repeated and collinear vertices dropped), so a Scene holding shapes stays
frozen, hashable and serialisable. :class:`Floor` is the walkable area of a floor-plan
scene, the union of its ``[[areas]]`` polygons and ``[[passages]]`` rectangles minus its
``[[obstacles]]``, with the vectorised numpy lookups the run needs every step (even-odd
point in polygon, exact distance to the boundary segments); shapely (Debian's
python3-shapely, 1.8 or 2.x: only the API common to both is used) does the set
operations and the validity checks when the scene is loaded.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .geometry import Rect, signed_area

ON_TOL = 1e-3      # m: an exit segment's ends may lie this far off a boundary edge (snapped onto it)
_CLEAN = 1e-9      # m: vertices closer than this are merged; collinear within it dropped


def _shapely():
    """shapely's geometry, ops, wkt and validation modules (imported on first use)."""
    import shapely.geometry as g
    import shapely.ops as o
    import shapely.validation as v
    import shapely.wkt as w
    return g, o, w, v


# ----------------------------------------------------------------------------- shapes

def clean_ring(ring) -> tuple:
    """A ring's vertices without a closing vertex, repeated or collinear vertices."""
    pts = [(float(x), float(y)) for x, y in ring]
    if len(pts) > 1 and math.dist(pts[0], pts[-1]) <= _CLEAN:
        pts.pop()
    changed = True
    while changed and len(pts) >= 3:
        changed = False
        for i in range(len(pts)):
            a, b, c = pts[i - 1], pts[i], pts[(i + 1) % len(pts)]
            ab = (b[0] - a[0], b[1] - a[1])
            bc = (c[0] - b[0], c[1] - b[1])
            lab, lbc = math.hypot(*ab), math.hypot(*bc)
            cross = ab[0] * bc[1] - ab[1] * bc[0]
            if lab <= _CLEAN or (lbc > _CLEAN and abs(cross) <= _CLEAN * max(lab, lbc)
                                 and ab[0] * bc[0] + ab[1] * bc[1] > 0):
                del pts[i]
                changed = True
                break
    return tuple(pts)


def shape_of_polygon(poly) -> tuple:
    """The shape (rings tuple, oriented: exterior counter-clockwise, holes clockwise) of a
    shapely Polygon."""
    rings = []
    for k, ring in enumerate([poly.exterior] + list(poly.interiors)):
        r = clean_ring(list(ring.coords))
        if (signed_area(r) > 0) != (k == 0):
            r = r[::-1]
        rings.append(r)
    return tuple(rings)


def canonical_polygon(shape):
    """The shapely Polygon of a shape with canonical rings: each from its smallest (x, y)
    vertex, holes sorted (Scene.walkable_polygon, geometry.wkt), so the same floor
    plan gives the same vertex lists, and the same WKT, whatever the GEOS version."""
    def start(ring):
        k = ring.index(min(ring))
        return list(ring[k:] + ring[:k])
    g = _shapely()[0]
    return g.Polygon(start(shape[0]), sorted(start(r) for r in shape[1:]))


def polygon(shape):
    """The shapely Polygon of a shape."""
    g = _shapely()[0]
    return g.Polygon(shape[0], list(shape[1:]))


def rect_shape(r) -> tuple:
    """The shape of an axis-aligned Rect (counter-clockwise from (x0, y0))."""
    return (((r.x0, r.y0), (r.x1, r.y0), (r.x1, r.y1), (r.x0, r.y1)),)


def shape_bounds(shape) -> tuple:
    """(x0, x1, y0, y1) of a shape's exterior, m."""
    e = np.asarray(shape[0], dtype=float)
    return (float(e[:, 0].min()), float(e[:, 0].max()), float(e[:, 1].min()), float(e[:, 1].max()))


def shape_dict(shape) -> dict:
    """The scene-file keys of a shape: ``polygon`` (one ring) or ``wkt`` (with holes)."""
    if len(shape) == 1:
        return {"polygon": [list(p) for p in shape[0]]}
    return {"wkt": polygon(shape).wkt}


def parse_shape(t: dict, key: str, fail) -> tuple:
    """The shape of a table with ``polygon = [[x, y], ...]`` or ``wkt = "POLYGON ((...))"``
    (exactly one), checked: at least 3 vertices, finite numbers, a positive area, no self-
    intersection. ``fail(key, problem, fix)`` raises the scene error."""
    g, _, wkt, validation = _shapely()
    given = [k for k in ("polygon", "wkt") if k in t]
    if len(given) != 1:
        fail(key, "needs exactly one of 'polygon' and 'wkt', got "
             + (" and ".join(given) if given else "neither"),
             'write polygon = [[x0, y0], [x1, y1], [x2, y2], ...] or wkt = "POLYGON ((x0 y0, x1 y1, ...))"')
    k = f"{key}.{given[0]}"
    if given[0] == "polygon":
        v = t["polygon"]
        if not isinstance(v, list) or len(v) < 3 or not all(
                isinstance(p, list) and len(p) == 2 and all(
                    isinstance(c, (int, float)) and not isinstance(c, bool) for c in p) for p in v):
            fail(k, f"must be a list of at least three [x, y] vertices (m), got {v!r}",
                 "write polygon = [[0, 0], [10, 0], [10, 5], [0, 5]] (no need to repeat the first vertex)")
        bad = [i for i, p in enumerate(v) if not all(math.isfinite(c) for c in p)]
        if bad:
            fail(f"{k}[{bad[0]}]", f"{v[bad[0]]!r} is not a finite number (nan or inf)",
                 "give every vertex two finite coordinates in m")
        poly = g.Polygon([(float(x), float(y)) for x, y in v])
    else:
        v = t["wkt"]
        if not isinstance(v, str):
            fail(k, f"must be a string, got {v!r}", 'write wkt = "POLYGON ((0 0, 10 0, 10 5, 0 5, 0 0))"')
        try:
            poly = wkt.loads(v)
        except Exception as e:   # shapely raises its own WKT error types (1.8 and 2.x differ)
            fail(k, f"is not well-known text ({e})", 'write wkt = "POLYGON ((0 0, 10 0, 10 5, 0 5, 0 0))"')
        if poly.geom_type != "Polygon":
            fail(k, f"must be one POLYGON, got a {poly.geom_type}",
                 "give one polygon per entry (one [[areas]] or [[obstacles]] entry each)")
        if not all(math.isfinite(b) for b in poly.bounds):
            fail(k, "has a coordinate that is not a finite number (nan or inf)",
                 "give every vertex two finite coordinates in m")
    if poly.is_empty or not poly.is_valid:
        why = validation.explain_validity(poly) if not poly.is_empty else "empty"
        fail(k, f"is not a simple polygon: {why} (its edges cross or touch each other)",
             "list the vertices in order round the outline so that no two edges cross "
             "(a figure-eight must be two entries)")
    shape = shape_of_polygon(poly)
    if any(len(r) < 3 for r in shape) or poly.area <= 1e-12:
        fail(k, "has no area (fewer than three vertices not on one line)",
             "give at least three vertices that are not collinear")
    return shape


# ----------------------------------------------------------------------------- numpy lookups

@dataclass(frozen=True)
class Region(Rect):
    """A polygon sign area or route arm (docs/model.md §7, §8 "Floor plans"): a Rect (its
    bounding box, x0 x1 y0 y1, for whatever only needs the box) whose ``contains`` and
    ``area`` are the polygon's; ``shape`` its rings (module docstring)."""

    shape: tuple = ()

    @cached_property
    def _segments(self):
        return ring_segments(self.shape)

    @property
    def area(self) -> float:
        return float(polygon(self.shape).area)

    @property
    def centre(self) -> tuple[float, float]:
        """The centroid, or a point inside when the centroid is not (a non-convex area)."""
        p = polygon(self.shape)
        c = p.centroid
        if not p.contains(c):
            c = p.representative_point()
        return (float(c.x), float(c.y))

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Mask of points (N, 2) inside the polygon at least ``margin`` m from its edges."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        m = even_odd(*self._segments, xy[:, 0], xy[:, 1])
        if margin > 0 and m.any():
            m[m] = segment_distance(*self._segments, xy[m, 0], xy[m, 1]) >= margin
        return m


def region(shape) -> Region:
    """The Region of a shape."""
    return Region(*shape_bounds(shape), shape=shape)


def region_shape(r) -> tuple:
    """The shape of a Rect or a Region."""
    return r.shape if isinstance(r, Region) else rect_shape(r)


def ring_segments(rings) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points (S, 2) of every edge of ``rings``, ring after ring."""
    p0 = np.concatenate([np.asarray(r, dtype=float) for r in rings])
    p1 = np.concatenate([np.roll(np.asarray(r, dtype=float), -1, axis=0) for r in rings])
    return p0, p1


def even_odd(p0, p1, x, y) -> np.ndarray:
    """Mask of points (arrays x, y of one shape) inside the rings whose edges are (p0, p1):
    the even-odd rule (a point in a hole is outside), vectorised over the points."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
    for (ax, ay), (bx, by) in zip(p0.tolist(), p1.tolist()):
        if ay == by:
            continue
        up = (ay <= y) != (by <= y)
        xc = ax + (y - ay) * (bx - ax) / (by - ay)
        inside ^= up & (x < xc)
    return inside


def segment_distance(p0, p1, x, y) -> np.ndarray:
    """Euclidean distance from points (arrays x, y) to the nearest segment (p0, p1)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    d = np.full(np.broadcast(x, y).shape, np.inf)
    for (ax, ay), (bx, by) in zip(p0.tolist(), p1.tolist()):
        ex, ey = bx - ax, by - ay
        L2 = ex * ex + ey * ey
        t = np.clip(((x - ax) * ex + (y - ay) * ey) / L2, 0.0, 1.0) if L2 > 0 else 0.0
        np.minimum(d, np.hypot(x - (ax + t * ex), y - (ay + t * ey)), out=d)
    return d


@dataclass(frozen=True, eq=False)
class Floor:
    """The walkable area of a floor-plan scene: one polygon with holes, ``shape`` (rings
    tuple, module docstring). Lookups are numpy (no shapely per point)."""

    shape: tuple

    @cached_property
    def polygon(self):
        """The shapely Polygon."""
        return polygon(self.shape)

    @cached_property
    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """(p0, p1) of every boundary edge, exterior first (walkable on the left)."""
        return ring_segments(self.shape)

    @property
    def exterior_edges(self) -> int:
        """How many of :attr:`segments` are the exterior ring's (the rest: holes)."""
        return len(self.shape[0])

    @cached_property
    def area(self) -> float:
        return float(self.polygon.area)

    @property
    def bounds(self) -> tuple:
        """(x0, x1, y0, y1), m."""
        return shape_bounds(self.shape)

    def contains(self, xy) -> np.ndarray:
        """Mask of points (N, 2) in the walkable area (boundary points either way)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return even_odd(*self.segments, xy[:, 0], xy[:, 1])

    def distance(self, xy) -> np.ndarray:
        """(N,) distance from points to the area's boundary (walls, obstacles, openings)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return segment_distance(*self.segments, xy[:, 0], xy[:, 1])

    def inside(self, xy, margin: float = 0.0) -> np.ndarray:
        """Mask of points in the area at least ``margin`` m from its boundary."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        m = self.contains(xy)
        if margin > 0 and m.any():
            m[m] = self.distance(xy[m]) >= margin
        return m

    def covers(self, shape, tol: float = 1e-9) -> bool:
        """True if ``shape`` lies inside the walkable area (up to ``tol`` m^2)."""
        return polygon(shape).difference(self.polygon).area <= tol


def walkable(areas, rects, obstacles):
    """shapely geometry of the union of ``areas`` (shapes) and ``rects`` (Rects) minus
    ``obstacles`` (shapes): a Polygon, or a MultiPolygon when it falls apart."""
    g, ops, _, _ = _shapely()
    parts = [polygon(s) for s in areas] + [g.box(r.x0, r.y0, r.x1, r.y1) for r in rects]
    u = ops.unary_union(parts)
    if obstacles:
        u = u.difference(ops.unary_union([polygon(s) for s in obstacles]))
    return u


def parts_of(geom) -> list:
    """The polygons of a Polygon or MultiPolygon (largest first)."""
    ps = [geom] if geom.geom_type == "Polygon" else [p for p in getattr(geom, "geoms", []) if p.area > 0]
    return sorted(ps, key=lambda p: -p.area)


# ----------------------------------------------------------------------------- exits

def exit_on_boundary(floor: Floor, p0, p1, tol: float = ON_TOL):
    """Locate an exit segment p0-p1 on the exterior ring of ``floor``: (centre (x, y),
    width, outward unit normal) with both ends snapped onto the edge, or a string saying
    why not (not on the boundary within ``tol`` m, not on one straight edge)."""
    P0, P1 = floor.segments
    ne = floor.exterior_edges
    a, b = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    D = P1 - P0
    L = np.hypot(D[:, 0], D[:, 1])
    U = D / L[:, None]
    N = np.column_stack([U[:, 1], -U[:, 0]])     # walkable on the left: outward is the right
    sa, sb = np.einsum("ij,ij->i", a - P0, U), np.einsum("ij,ij->i", b - P0, U)
    wa, wb = np.einsum("ij,ij->i", a - P0, N), np.einsum("ij,ij->i", b - P0, N)
    near = lambda s, w: (np.abs(w) <= tol) & (s >= -tol) & (s <= L + tol)  # noqa: E731
    on = near(sa, wa) & near(sb, wb)
    on[ne:] = False
    if not on.any():
        da = segment_distance(P0, P1, a[0], a[1])
        db = segment_distance(P0, P1, b[0], b[1])
        if (near(sa, wa) | near(sb, wb))[ne:].any() and not (near(sa, wa) | near(sb, wb))[:ne].any():
            return "lies on an obstacle's outline, not on the outer boundary"
        if (near(sa, wa)[:ne].any()) and (near(sb, wb)[:ne].any()):
            return "does not lie on one straight edge of the boundary (it spans a corner)"
        return (f"is not on the boundary of the walkable area (its ends are {float(da):.3g} m and "
                f"{float(db):.3g} m from the nearest wall, tolerance {tol:g} m)")
    j = int(np.flatnonzero(on)[0])
    # snapped onto the edge (a point already on its line, to round-off, is kept as given)
    q0 = a if abs(wa[j]) <= 1e-12 else a - wa[j] * N[j]
    q1 = b if abs(wb[j]) <= 1e-12 else b - wb[j] * N[j]
    c = 0.5 * (q0 + q1)
    n = N[j] + 0.0   # no -0.0
    return (float(c[0]), float(c[1])), float(np.hypot(*(q1 - q0))), (float(n[0]), float(n[1]))


def exit_at(floor: Floor, at, width: float, tol: float = ON_TOL):
    """An ``at``/``width`` exit of a floor-plan scene: the opening of length ``width``
    centred at ``at`` (snapped onto the exterior edge through it) along that edge; as
    :func:`exit_on_boundary`, the width kept as given."""
    P0, P1 = floor.segments
    ne = floor.exterior_edges
    c = np.asarray(at, dtype=float)
    d = np.array([float(segment_distance(P0[i:i + 1], P1[i:i + 1], c[0], c[1])) for i in range(ne)])
    j = int(np.argmin(d))
    if d[j] > tol:
        return (f"({c[0]:g}, {c[1]:g}) is not on the outer boundary of the walkable area (nearest "
                f"wall {float(d[j]):.3g} m away)")
    D = P1[j] - P0[j]
    L = float(np.hypot(*D))
    u = D / L
    n = np.array([u[1], -u[0]]) + 0.0
    w = float((c - P0[j]) @ n)
    q = c if abs(w) <= 1e-12 else c - w * n
    s = float((q - P0[j]) @ u)
    if s - 0.5 * width < -tol or s + 0.5 * width > L + tol:
        return (f"of {width:g} m centred at ({c[0]:g}, {c[1]:g}) does not lie on one straight edge "
                f"of the boundary (edge from ({P0[j][0]:g}, {P0[j][1]:g}) to ({P1[j][0]:g}, {P1[j][1]:g}))")
    return (float(q[0]), float(q[1])), float(width), (float(n[0]), float(n[1]))


def exit_segment(ex) -> tuple:
    """The exit line of an Exit as ((x0, y0), (x1, y1)), m (any angle)."""
    t = np.array(ex.tangent, dtype=float)
    c = np.array([ex.x, ex.y])
    a, b = c - 0.5 * ex.width * t, c + 0.5 * ex.width * t
    return (float(a[0]), float(a[1])), (float(b[0]), float(b[1]))


def exit_strip_shape(ex, inward: float, outward: float) -> tuple:
    """The oriented rectangle across an exit opening, ``inward`` m inside the line to
    ``outward`` m beyond it (the navigation domain's strip, docs/model.md §5)."""
    n = np.asarray(ex.normal, dtype=float)
    n = n / np.hypot(*n)
    t = np.array([-n[1], n[0]])
    c = np.array([ex.x, ex.y])
    h = 0.5 * ex.width
    pts = [c - inward * n - h * t, c - inward * n + h * t, c + outward * n + h * t, c + outward * n - h * t]
    r = tuple((float(p[0]), float(p[1])) for p in pts)
    return (r if signed_area(r) > 0 else r[::-1],)


# ----------------------------------------------------------------------------- checks

def narrow_gaps(geom, obstacles, radius: float):
    """Where the walkable area ``geom`` (shapely) is narrower than an evacuee (2 ``radius``):
    (index of the obstacle or -1 for the area itself, distance m, point (x, y)) of the
    first gap found, or None. A gap between an obstacle and a wall or another obstacle
    narrower than 2r (but open), and any neck of the area that eroding it by r cuts apart."""
    g, ops, _, _ = _shapely()
    polys = [polygon(s) for s in obstacles]
    outer = parts_of(geom)[0]
    outline = g.Polygon(outer.exterior).boundary
    for i, p in enumerate(polys):
        others = [outline] + [q.boundary for j, q in enumerate(polys) if j != i]
        for o in others:
            d = p.distance(o)
            if 1e-9 < d < 2.0 * radius:
                a, _ = ops.nearest_points(p, o)
                return i, float(d), (float(a.x), float(a.y))
    eroded = geom.buffer(-radius * (1 - 1e-9))
    pieces = parts_of(eroded) if not eroded.is_empty else []
    if len(pieces) > 1:
        c = pieces[1].representative_point()
        return -1, float("nan"), (float(c.x), float(c.y))
    return None


def hex_capacity(region, radius: float) -> int:
    """Discs of ``radius`` a hexagonal packing fits inside ``region`` (a Floor: centres at
    least r from its boundary): rows along x or y, anchored at r inside each vertex of the
    exterior (the best of these; docs/model.md §8 capacity)."""
    x0, x1, y0, y1 = region.bounds
    a = 2.0 * radius
    h = a * math.sqrt(3.0) / 2.0
    best = 0
    ext = np.asarray(region.shape[0], dtype=float)
    cx, cy = ext.mean(axis=0)
    for vx, vy in ext.tolist():
        d = np.array([cx - vx, cy - vy])
        o = np.array([vx, vy]) + radius * d / max(np.hypot(*d), 1e-12)
        for vertical in (False, True):
            if vertical:
                i = np.arange(math.floor((x0 - o[0]) / h) - 1, math.ceil((x1 - o[0]) / h) + 2)
                j = np.arange(math.floor((y0 - o[1]) / a) - 2, math.ceil((y1 - o[1]) / a) + 2)
                ii, jj = np.meshgrid(i, j, indexing="ij")
                px, py = o[0] + h * ii, o[1] + a * (jj + 0.5 * (ii % 2))
            else:
                j = np.arange(math.floor((y0 - o[1]) / h) - 1, math.ceil((y1 - o[1]) / h) + 2)
                i = np.arange(math.floor((x0 - o[0]) / a) - 2, math.ceil((x1 - o[0]) / a) + 2)
                jj, ii = np.meshgrid(j, i, indexing="ij")
                px, py = o[0] + a * (ii + 0.5 * (jj % 2)), o[1] + h * jj
            p = np.column_stack([px.ravel(), py.ravel()])
            best = max(best, int(region.inside(p, radius - 1e-9).sum()))
    return best


def region_floor(walk: Floor, shapes) -> Floor | None:
    """The part of the walkable area ``walk`` inside the union of ``shapes`` (spawn regions)
    as a Floor (its largest piece if it falls apart), None if empty."""
    _, ops, _, _ = _shapely()
    g = ops.unary_union([polygon(s) for s in shapes]).intersection(walk.polygon)
    ps = parts_of(g) if not g.is_empty else []
    if not ps:
        return None
    if len(ps) == 1:
        return Floor(shape_of_polygon(ps[0]))
    return MultiFloor(tuple(shape_of_polygon(p) for p in ps))


class MultiFloor(Floor):
    """Several disjoint polygons (a spawn union that falls apart): ``shape`` is the first
    (largest), ``shapes`` all; lookups use every ring (even-odd over disjoint parts)."""

    def __init__(self, shapes):
        object.__setattr__(self, "shape", shapes[0])
        object.__setattr__(self, "shapes", shapes)

    @cached_property
    def polygon(self):
        g = _shapely()[0]
        return g.MultiPolygon([polygon(s) for s in self.shapes])

    @cached_property
    def segments(self):
        return ring_segments([r for s in self.shapes for r in s])

    @property
    def bounds(self):
        b = np.array([shape_bounds(s) for s in self.shapes])
        return (float(b[:, 0].min()), float(b[:, 1].max()), float(b[:, 2].min()), float(b[:, 3].max()))
