"""Plane geometry of a scene: axis-aligned rectangles, exits, signs (docs/model.md §6-§8),
and oriented boxes for the walls of polygon areas (docs/model.md §2, thick walls).

Pure data and numpy; no YADE. The walkable area is a union of axis-aligned rectangles
(passages). x runs along the main passage, y across; units are metres.

Wall boxes are :class:`Rect` (axis-aligned, :func:`wall_boxes`) or :class:`Box` (any
angle, :func:`polygon_wall_boxes`); both have ``centre``, ``contains(xy, margin)``,
``nearest(xy)`` and ``corners()``, which is all the consumers of wall boxes use.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Rect:
    """Axis-aligned rectangle [x0, x1] x [y0, y1], m."""

    x0: float
    x1: float
    y0: float
    y1: float

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def height(self) -> float:
        return self.y1 - self.y0

    @property
    def area(self) -> float:
        return self.width * self.height

    @property
    def centre(self) -> tuple[float, float]:
        return (0.5 * (self.x0 + self.x1), 0.5 * (self.y0 + self.y1))

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of points (N, 2) inside the rectangle shrunk by ``margin``."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return ((xy[:, 0] >= self.x0 + margin) & (xy[:, 0] <= self.x1 - margin)
                & (xy[:, 1] >= self.y0 + margin) & (xy[:, 1] <= self.y1 - margin))

    def nearest(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) point of the rectangle nearest to each point (N, 2) (the point itself
        inside)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return np.column_stack([np.clip(xy[:, 0], self.x0, self.x1), np.clip(xy[:, 1], self.y0, self.y1)])

    def corners(self) -> np.ndarray:
        """(4, 2) corners, counter-clockwise from (x0, y0)."""
        return np.array([(self.x0, self.y0), (self.x1, self.y0), (self.x1, self.y1), (self.x0, self.y1)])


@dataclass(frozen=True)
class Box:
    """Oriented rectangle, a wall box at any angle (docs/model.md §2, thick walls).

    Centre (``cx``, ``cy``), m; half-length ``hx`` along its axis u = (cos a, sin a) and
    ``hy`` across it, along v = (−sin a, cos a), m; ``angle`` a, rad, counter-clockwise
    from +x. The points are c + s u + w v with |s| <= hx, |w| <= hy. YADE makes it a
    ``utils.box`` with extents (hx, hy, ·) turned about z by a (evac/engine/yade_bridge.py).
    """

    cx: float
    cy: float
    hx: float
    hy: float
    angle: float = 0.0

    @classmethod
    def from_rect(cls, r: Rect) -> "Box":
        """The same rectangle as a Box (angle 0)."""
        cx, cy = r.centre
        return cls(cx, cy, 0.5 * r.width, 0.5 * r.height, 0.0)

    @property
    def centre(self) -> tuple[float, float]:
        return (self.cx, self.cy)

    @property
    def u(self) -> np.ndarray:
        return np.array([np.cos(self.angle), np.sin(self.angle)])

    @property
    def v(self) -> np.ndarray:
        return np.array([-np.sin(self.angle), np.cos(self.angle)])

    @property
    def area(self) -> float:
        return 4.0 * self.hx * self.hy

    def local(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) coordinates (s, w) of points (N, 2) along u and v from the centre."""
        d = np.asarray(xy, dtype=float).reshape(-1, 2) - np.array([self.cx, self.cy])
        return np.column_stack([d @ self.u, d @ self.v])

    def contains(self, xy: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Boolean mask of points (N, 2) inside the box shrunk by ``margin`` (edges count)."""
        q = self.local(xy)
        return (np.abs(q[:, 0]) <= self.hx - margin) & (np.abs(q[:, 1]) <= self.hy - margin)

    def nearest(self, xy: np.ndarray) -> np.ndarray:
        """(N, 2) point of the box nearest to each point (N, 2) (the point itself, exactly,
        inside): the local coordinates clamped to the half-lengths."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        q = self.local(xy)
        s = np.clip(q[:, 0], -self.hx, self.hx)
        w = np.clip(q[:, 1], -self.hy, self.hy)
        near = np.array([self.cx, self.cy]) + s[:, None] * self.u + w[:, None] * self.v
        inside = (s == q[:, 0]) & (w == q[:, 1])
        return np.where(inside[:, None], xy, near)

    def distance(self, xy: np.ndarray) -> np.ndarray:
        """(N,) distance from each point to the box (0 inside)."""
        q = self.local(xy)
        ds = np.maximum(np.abs(q[:, 0]) - self.hx, 0.0)
        dw = np.maximum(np.abs(q[:, 1]) - self.hy, 0.0)
        return np.hypot(ds, dw)

    def corners(self) -> np.ndarray:
        """(4, 2) corners, counter-clockwise (for a positive hx, hy)."""
        c, u, v = np.array([self.cx, self.cy]), self.u, self.v
        return np.array([c + a * self.hx * u + b * self.hy * v
                         for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))])


@dataclass(frozen=True)
class Exit:
    """An opening of ``width`` m in the boundary wall, centred at (x, y).

    ``normal`` is the outward unit normal (one of (±1, 0), (0, ±1) in a scene of
    rectangles; any direction on a floor plan's slanted edge, docs/model.md §8); the exit line is
    the segment of the boundary from ``centre - width/2 * tangent`` to
    ``centre + width/2 * tangent`` with tangent = (-normal[1], normal[0]). An evacuee
    whose centre crosses the line outwards has evacuated (docs/model.md §6).
    """

    name: str
    label: str
    x: float
    y: float
    width: float
    normal: tuple[float, float]

    @property
    def tangent(self) -> tuple[float, float]:
        return (-self.normal[1], self.normal[0])

    def crossed(self, xy: np.ndarray) -> np.ndarray:
        """Mask of centres (N, 2) beyond the exit line (by at most EXIT_DEPTH), within its
        span (+ slack)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        d = xy - np.array([self.x, self.y])
        along = d @ np.array(self.tangent)
        out = d @ np.array(self.normal)
        return (out > 0.0) & (out <= EXIT_DEPTH) & (np.abs(along) <= 0.5 * self.width + 1e-9)

    def zone(self) -> "Rect":
        """The rectangle in which :meth:`crossed` can be true (line to EXIT_DEPTH beyond)."""
        n, t = np.array(self.normal, dtype=float), np.array(self.tangent, dtype=float)
        c = np.array([self.x, self.y])
        pts = np.array([c + s * n + u * t for s in (0.0, EXIT_DEPTH)
                        for u in (-0.5 * self.width - 1e-9, 0.5 * self.width + 1e-9)])
        return Rect(float(pts[:, 0].min()), float(pts[:, 0].max()),
                    float(pts[:, 1].min()), float(pts[:, 1].max()))


class RectIndex:
    """Which of R axis-aligned rectangles (x0, x1, y0, y1) contain each of N points, in
    O(N) for any R: a uniform grid of cells over the rectangles' bounding box, each cell
    listing (in rectangle order) the rectangles that touch it, padded with -1.

    With few rectangles (R < ``DENSE_BELOW``) every point simply tests them all. Edges
    count as inside (as :meth:`Rect.contains`).
    """

    DENSE_BELOW = 9

    def __init__(self, bounds, cell: float | None = None):
        b = np.asarray(bounds, dtype=float).reshape(-1, 4)
        self.bounds = b
        self.n = len(b)
        self.table = None
        if self.n < self.DENSE_BELOW:
            return
        side = np.maximum(b[:, 1] - b[:, 0], b[:, 3] - b[:, 2])
        self.cell = float(cell) if cell else max(float(np.median(side)), 1e-6)
        self.x0, self.y0 = float(b[:, 0].min()), float(b[:, 2].min())
        span = max(float(b[:, 1].max()) - self.x0, float(b[:, 3].max()) - self.y0, 1e-6)
        self.cell = max(self.cell, span / 4096.0)     # at most 4096 x 4096 cells
        self.nx = int((b[:, 1].max() - self.x0) // self.cell) + 1
        self.ny = int((b[:, 3].max() - self.y0) // self.cell) + 1
        eps = 1e-9 * max(1.0, float(np.abs(b).max()))
        ix0, ix1 = self._cell_x(b[:, 0] - eps), self._cell_x(b[:, 1] + eps)
        iy0, iy1 = self._cell_y(b[:, 2] - eps), self._cell_y(b[:, 3] + eps)
        lists: dict[int, list[int]] = {}
        for r in range(self.n):
            for iy in range(iy0[r], iy1[r] + 1):
                for ix in range(ix0[r], ix1[r] + 1):
                    lists.setdefault(iy * self.nx + ix, []).append(r)
        k = max(len(v) for v in lists.values())
        self.table = np.full((self.ny * self.nx, k), -1, dtype=np.intp)
        for c, v in lists.items():
            self.table[c, :len(v)] = v

    def _cell_x(self, x):
        c = np.floor((np.asarray(x) - self.x0) / self.cell)
        return np.minimum(np.fmax(c, 0.0), self.nx - 1).astype(np.intp)   # (np.clip is slower)

    def _cell_y(self, y):
        c = np.floor((np.asarray(y) - self.y0) / self.cell)
        return np.minimum(np.fmax(c, 0.0), self.ny - 1).astype(np.intp)

    def candidates(self, xy: np.ndarray) -> np.ndarray | None:
        """(N, K) rectangle indices that may contain each point (-1 = none), ascending;
        None when every point is to test every rectangle (few rectangles)."""
        if self.table is None:
            return None
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        return self.table[self._cell_y(xy[:, 1]) * self.nx + self._cell_x(xy[:, 0])]

    def inside(self, xy: np.ndarray):
        """(cand, mask): cand (N, K) as :meth:`candidates` (None: all R rectangles, K = R)
        and mask (N, K) True where the point is inside that rectangle."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        cand = self.candidates(xy)
        x, y = xy[:, 0:1], xy[:, 1:2]
        if cand is None:
            b = self.bounds
            return None, (x >= b[:, 0]) & (x <= b[:, 1]) & (y >= b[:, 2]) & (y <= b[:, 3])
        b = self.bounds[cand]                                             # (N, K, 4)
        m = (x >= b[..., 0]) & (x <= b[..., 1]) & (y >= b[..., 2]) & (y <= b[..., 3])
        return cand, m & (cand >= 0)

    def first(self, xy: np.ndarray) -> np.ndarray:
        """(N,) index of the first rectangle (in order) containing each point, -1 = none."""
        cand, m = self.inside(xy)
        return _first(cand, m)

    def pairs(self, xy: np.ndarray):
        """(point index, rectangle index) of every point inside a rectangle, point-major."""
        cand, m = self.inside(xy)
        i, j = np.nonzero(m)
        return i, (j if cand is None else cand[i, j])


def _first(cand, m) -> np.ndarray:
    """First True column's rectangle per row of mask m (-1 for none); cand None = identity."""
    any_ = m.any(axis=1)
    j = np.argmax(m, axis=1)
    k = j if cand is None else cand[np.arange(len(j)), j]
    return np.where(any_, k, -1)


# EXIT_DEPTH: m beyond an exit line within which a centre counts as through it (a centre moves
# at most a few cm per step, so a real crossing is always found; the bound keeps an
# exit's zone from reaching into walkable parts of the scene beyond it)
EXIT_DEPTH = 2.0


class ExitLines:
    """All exit lines of a scene at once, with the arithmetic of :meth:`Exit.crossed`;
    O(N) for any number of exits (each point tests only the exits near it). ``kernel``
    "compiled": :meth:`first_crossed` by evac/model/kernels_step.py (docs/model.md §14)."""

    def __init__(self, exits, kernel: str = "numpy"):
        self.kernel = kernel
        self.centre = np.array([(e.x, e.y) for e in exits], dtype=float)      # (E, 2)
        self.normal = np.array([e.normal for e in exits], dtype=float)
        self.tangent = np.array([e.tangent for e in exits], dtype=float)
        self.half = np.array([0.5 * e.width + 1e-9 for e in exits])
        z = [e.zone() for e in exits]
        self.zones = RectIndex([(r.x0, r.x1, r.y0, r.y1) for r in z])

    @cached_property
    def tables(self) -> tuple:
        """The arrays of the compiled first_crossed (kernels_step.exits_first), after xy and out."""
        z = self.zones
        table = z.table if z.table is not None else np.zeros((0, 1), dtype=np.intp)
        grid = np.array([z.x0, z.y0, z.cell]) if z.table is not None else np.zeros(3)
        c = np.ascontiguousarray
        return (c(self.centre), c(self.normal), c(self.tangent), c(self.half, dtype=float), float(EXIT_DEPTH),
                c(table, dtype=np.intp), grid, int(z.nx) if z.table is not None else 0,
                int(z.ny) if z.table is not None else 0)

    def first_crossed(self, xy: np.ndarray) -> np.ndarray:
        """(N,) index of the first exit (scene order) whose line the centre has crossed
        outwards (docs/model.md §6), -1 for none."""
        if self.kernel == "compiled":
            from .kernels_step import exits_first
            xy = np.ascontiguousarray(xy, dtype=float).reshape(-1, 2)
            out = np.empty(len(xy), dtype=np.intp)
            exits_first(xy, *self.tables, out)
            return out
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        cand = self.zones.candidates(xy)
        if cand is None:
            d = xy[:, None, :] - self.centre[None]                          # (N, E, 2)
            s = np.einsum("nek,ek->ne", d, self.normal)
            out = s > 0.0
            if not out.any():
                return np.full(len(xy), -1)
            out &= (s <= EXIT_DEPTH) & (np.abs(np.einsum("nek,ek->ne", d, self.tangent)) <= self.half)
            return _first(None, out)
        c = np.maximum(cand, 0)
        d = xy[:, None, :] - self.centre[c]                                 # (N, K, 2)
        s = np.einsum("nek,nek->ne", d, self.normal[c])
        out = (s > 0.0) & (cand >= 0)
        if not out.any():
            return np.full(len(xy), -1)
        out &= (s <= EXIT_DEPTH) & (np.abs(np.einsum("nek,nek->ne", d, self.tangent[c])) <= self.half[c])
        return _first(cand, out)


@dataclass(frozen=True)
class Route:
    """One route watched by a sign: the arm (sub-passage part) leading to ``exit``."""

    exit: str
    arm: Rect


@dataclass(frozen=True)
class Sign:
    """A guide sign at a crossroad (docs/model.md §7): recognition ``area`` and its routes."""

    name: str
    area: Rect
    routes: tuple[Route, ...]


@dataclass(frozen=True)
class SpawnRegion:
    """Rectangle in which evacuees are placed at random at t = 0.

    A scene's evacuees are spread uniformly over the union of its spawn regions.
    ``shape``: a polygon region of a floor-plan scene (evac/model/floorplan.py rings;
    ``rect`` is then its bounding box), None for a rectangle.
    """

    rect: Rect
    shape: tuple | None = None


# ---------------------------------------------------------------------------
# Union of rectangles: boundary, area, distances, walls (docs/model.md §2 walls, §6 exits).
# Geometry functions; every one works on a grid whose lines are the
# rectangles' edges (plus extra lines), so all cells are either fully inside or fully
# outside the union and each result is exact (up to round-off).
# ---------------------------------------------------------------------------

_ROUND = 9  # grid lines closer than 1e-9 m are merged (no sliver cells)


@dataclass(frozen=True)
class BoundaryEdge:
    """A straight, maximal piece of the union's boundary from (x0, y0) to (x1, y1).

    Axis-aligned, with x0 <= x1 and y0 <= y1; ``normal`` is the outward unit normal,
    one of (±1, 0) (vertical edge) or (0, ±1) (horizontal edge).
    """

    x0: float
    y0: float
    x1: float
    y1: float
    normal: tuple[float, float]

    @property
    def length(self) -> float:
        return (self.x1 - self.x0) + (self.y1 - self.y0)

    @property
    def horizontal(self) -> bool:
        return self.normal[0] == 0.0


def _lines(values) -> np.ndarray:
    return np.unique(np.round(np.asarray(list(values), dtype=float), _ROUND))


def _cell_grid(rects, extra_x=(), extra_y=()):
    """Grid lines xs, ys and mask walk[j, i] of cells (row j = y band) inside the union."""
    xs = _lines([r.x0 for r in rects] + [r.x1 for r in rects] + list(extra_x))
    ys = _lines([r.y0 for r in rects] + [r.y1 for r in rects] + list(extra_y))
    cx = 0.5 * (xs[:-1] + xs[1:])
    cy = 0.5 * (ys[:-1] + ys[1:])
    return xs, ys, _cells_in(rects, cx, cy)


def _cells_in(rects, cx, cy) -> np.ndarray:
    m = np.zeros((len(cy), len(cx)), dtype=bool)
    for r in rects:
        m |= (((cy > r.y0) & (cy < r.y1))[:, None] & ((cx > r.x0) & (cx < r.x1))[None, :])
    return m


def union_area(rects) -> float:
    """Area (m^2) of the union of rectangles (overlaps counted once)."""
    xs, ys, walk = _cell_grid(rects)
    return float((np.diff(ys)[:, None] * np.diff(xs)[None, :] * walk).sum())


def union_contains(rects, xy) -> np.ndarray:
    """Mask of points (N, 2) in the closed union of ``rects``."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    m = np.zeros(len(xy), dtype=bool)
    for r in rects:
        m |= r.contains(xy)
    return m


def rect_covered(rect: Rect, rects) -> bool:
    """True if ``rect`` lies entirely inside the union of ``rects``."""
    xs, ys, walk = _cell_grid(rects, (rect.x0, rect.x1), (rect.y0, rect.y1))
    cx = 0.5 * (xs[:-1] + xs[1:])
    cy = 0.5 * (ys[:-1] + ys[1:])
    inside = _cells_in([rect], cx, cy)
    return bool(np.all(walk[inside]))


def connected_parts(rects) -> int:
    """Number of connected parts of the union (touching at a corner only: not connected)."""
    from scipy import ndimage

    _, _, walk = _cell_grid(rects)
    _, n = ndimage.label(walk)  # default structure: 4-connectivity
    return int(n)


def boundary_edges(rects) -> list[BoundaryEdge]:
    """Maximal straight pieces of the boundary of the union of ``rects``, outward normals.

    Exits are openings in these edges (an exit lies on exactly one of them).
    """
    xs, ys, walk = _cell_grid(rects)
    ny, nx = walk.shape
    pad = np.zeros((ny + 2, nx + 2), dtype=bool)
    pad[1:-1, 1:-1] = walk
    edges: list[BoundaryEdge] = []
    # vertical grid lines x = xs[k]: left cell pad[:, k], right cell pad[:, k + 1]
    for k in range(nx + 1):
        left, right = pad[1:-1, k], pad[1:-1, k + 1]
        for mask, n in ((left & ~right, (1.0, 0.0)), (right & ~left, (-1.0, 0.0))):
            for a, b in _runs(mask):
                edges.append(BoundaryEdge(float(xs[k]), float(ys[a]), float(xs[k]),
                                          float(ys[b]), n))
    # horizontal grid lines y = ys[k]: cell below pad[k], above pad[k + 1]
    for k in range(ny + 1):
        below, above = pad[k, 1:-1], pad[k + 1, 1:-1]
        for mask, n in ((below & ~above, (0.0, 1.0)), (above & ~below, (0.0, -1.0))):
            for a, b in _runs(mask):
                edges.append(BoundaryEdge(float(xs[a]), float(ys[k]), float(xs[b]),
                                          float(ys[k]), n))
    return edges


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index runs [a, b) of True values in a 1-D boolean array."""
    d = np.diff(np.concatenate(([0], mask.astype(np.int8), [0])))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist()))


def distance_to_edges(edges, xy, chunk: int = 20000) -> np.ndarray:
    """Euclidean distance (N,) from points (N, 2) to the nearest of the segments ``edges``.

    For a point inside the union this is its exact distance to the non-walkable region.
    """
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    if not edges:
        return np.full(len(xy), np.inf)
    e = np.array([(g.x0, g.y0, g.x1, g.y1) for g in edges])
    out = np.empty(len(xy))
    for s in range(0, len(xy), chunk):
        p = xy[s:s + chunk]
        # segments are axis-aligned: clamp each coordinate to the segment's box
        qx = np.clip(p[:, :1], e[None, :, 0], e[None, :, 2])
        qy = np.clip(p[:, 1:], e[None, :, 1], e[None, :, 3])
        out[s:s + chunk] = np.sqrt(((p[:, :1] - qx) ** 2 + (p[:, 1:] - qy) ** 2).min(axis=1))
    return out


def exit_strip(ex: Exit, depth: float) -> Rect:
    """The rectangle of depth ``depth`` straight outward from an exit opening."""
    h = 0.5 * ex.width
    nx, ny = ex.normal
    if nx == 0.0:
        y_out = ex.y + ny * depth
        return Rect(ex.x - h, ex.x + h, min(ex.y, y_out), max(ex.y, y_out))
    x_out = ex.x + nx * depth
    return Rect(min(ex.x, x_out), max(ex.x, x_out), ex.y - h, ex.y + h)


def wall_boxes(rects, exits, thickness: float) -> list[Rect]:
    """Thick wall rectangles around the union of ``rects`` (docs/model.md §2: thick walls).

    Together they cover the band of width ``thickness`` outside the union (square
    dilation, so every corner, convex or concave, is filled), except a strip of depth
    ``thickness`` straight outward from each exit opening. They never overlap the
    union. Wall cells of a grid are merged along rows, then identical row runs upward.
    """
    t = float(thickness)
    strips = [exit_strip(ex, t) for ex in exits]
    grown = [Rect(r.x0 - t, r.x1 + t, r.y0 - t, r.y1 + t) for r in rects]
    xs = _lines([v for r in grown + list(rects) + strips for v in (r.x0, r.x1)])
    ys = _lines([v for r in grown + list(rects) + strips for v in (r.y0, r.y1)])
    cx = 0.5 * (xs[:-1] + xs[1:])
    cy = 0.5 * (ys[:-1] + ys[1:])
    wall = _cells_in(grown, cx, cy) & ~_cells_in(rects, cx, cy)
    if strips:
        wall &= ~_cells_in(strips, cx, cy)
    boxes: list[Rect] = []
    open_runs: dict[tuple[int, int], int] = {}
    for j in range(len(cy) + 1):
        runs = set(_runs(wall[j])) if j < len(cy) else set()
        for run in [r for r in open_runs if r not in runs]:
            j0 = open_runs.pop(run)
            boxes.append(Rect(float(xs[run[0]]), float(xs[run[1]]), float(ys[j0]), float(ys[j])))
        for run in runs:
            open_runs.setdefault(run, j)
    boxes.sort(key=lambda b: (b.y0, b.x0))
    return boxes


# ---------------------------------------------------------------------------
# Polygon walkable areas: thick walls as oriented boxes (docs/model.md §2, thick walls).
# A walkable area is given as rings: the exterior ring, then the rings of its holes, each
# an (n, 2) array of vertices (any orientation; a closing vertex equal to the first is
# dropped). orient_rings normalises them: exterior counter-clockwise, holes clockwise, so
# the walkable area is on the left of every edge p -> q and its outward normal is
# (dy, -dx) / |q - p|.
# ---------------------------------------------------------------------------

# SPIKE_TIP, m: at a reflex corner sharper than 90° (a wall spike into the walkable
# area) the boxes stop this far from the tip (see polygon_wall_boxes)
SPIKE_TIP = 0.01
MIN_DEPTH = 1e-3   # m: thinner boxes (depth cut by nearby walkable area) are left out


def signed_area(ring) -> float:
    """Signed area (m^2) of a ring (n, 2): positive when counter-clockwise (shoelace)."""
    r = np.asarray(ring, dtype=float).reshape(-1, 2)
    x, y = r[:, 0], r[:, 1]
    return 0.5 * float(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y))


def _clean_ring(ring, tol: float) -> np.ndarray:
    """Drop a closing vertex, repeated vertices and vertices where the ring goes straight on."""
    pts = [np.asarray(p, dtype=float) for p in np.asarray(ring, dtype=float).reshape(-1, 2)]
    if len(pts) > 1 and np.all(np.abs(pts[0] - pts[-1]) <= tol):
        pts.pop()
    changed = True
    while changed and len(pts) >= 3:
        changed = False
        i = 0
        while i < len(pts) and len(pts) >= 3:
            a, b, c = pts[i - 1], pts[i], pts[(i + 1) % len(pts)]
            ab, bc = b - a, c - b
            lab, lbc = float(np.hypot(*ab)), float(np.hypot(*bc))
            cross = float(ab[0] * bc[1] - ab[1] * bc[0])
            if lab <= tol or (lbc > tol and abs(cross) <= 1e-12 * lab * lbc):
                if lab > tol and float(ab @ bc) < 0.0:
                    raise ValueError(f"ring turns back on itself at vertex {tuple(b.tolist())}")
                del pts[i]
                changed = True
                continue
            i += 1
    if len(pts) < 3:
        raise ValueError("a ring needs at least 3 distinct, not collinear vertices")
    return np.array(pts)


def orient_rings(rings, tol: float = 1e-9) -> list[np.ndarray]:
    """The rings of a walkable area (exterior first, then holes; (n, 2) vertices each, m)
    with repeated and collinear vertices dropped, the exterior counter-clockwise and the
    holes clockwise: the walkable area lies on the left of every edge."""
    out = []
    for k, ring in enumerate(rings):
        r = _clean_ring(ring, tol)
        a = signed_area(r)
        if (k == 0) != (a > 0.0):
            r = r[::-1].copy()
        out.append(r)
    if not out:
        raise ValueError("no ring given")
    return out


def ring_edges(rings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges of the oriented rings (:func:`orient_rings`), ring after ring: start points
    P0 (E, 2), end points P1 (E, 2) and outward unit normals (E, 2) (away from the
    walkable area)."""
    rings = orient_rings(rings)
    p0 = np.concatenate([r for r in rings])
    p1 = np.concatenate([np.roll(r, -1, axis=0) for r in rings])
    d = p1 - p0
    u = d / np.hypot(d[:, 0], d[:, 1])[:, None]
    return p0, p1, np.column_stack([u[:, 1], -u[:, 0]])


def _depth_limit(o, u, n, lo, hi, depth, p0, p1, tol) -> float:
    """Largest h <= depth such that no boundary segment (p0, p1) (E, 2) has a point with
    lo < s < hi and 0 < w < h, (s, w) the coordinates from o along u and n (Liang-Barsky
    clipping of every segment to lo + tol <= s <= hi - tol, w >= tol; the shrunk range
    keeps the edges meeting at a vertex out, the slope correction keeps the box clear)."""
    s0, w0 = (p0 - o) @ u, (p0 - o) @ n
    ds, dw = (p1 - o) @ u - s0, (p1 - o) @ n - w0
    lam0, lam1 = np.zeros(len(p0)), np.ones(len(p0))
    ok = np.ones(len(p0), dtype=bool)
    for c0, dc in ((s0 - (lo + tol), ds), ((hi - tol) - s0, -ds), (w0 - tol, dw)):
        # c0 + lam dc >= 0
        with np.errstate(divide="ignore", invalid="ignore"):
            r = -c0 / dc
        lam0 = np.where(dc > 0, np.maximum(lam0, r), lam0)
        lam1 = np.where(dc < 0, np.minimum(lam1, r), lam1)
        ok &= (dc != 0) | (c0 >= 0)
    ok &= lam0 <= lam1
    if not ok.any():
        return depth
    w = np.minimum(w0 + lam0 * dw, w0 + lam1 * dw)
    # the s-range was shrunk by tol: lower w by what a sloping segment gains over tol
    with np.errstate(divide="ignore", invalid="ignore"):
        w -= np.where(ds != 0, tol * np.abs(dw) / np.abs(ds), 0.0)
    return float(min(depth, w[ok].min()))


def locate_openings(rings, openings, tol: float = 1e-6) -> list[tuple[int, float, float]]:
    """For each opening ((x0, y0), (x1, y1)): (edge index in :func:`ring_edges` order, s0,
    s1), the opening spanning s0 < s1 m from the edge's start along it (clipped to the
    edge). ValueError for an opening not on one boundary edge (within ``tol`` m); its
    outward normal is ``ring_edges(rings)[2][edge]``."""
    P0, P1, N = ring_edges(rings)
    D = P1 - P0
    L = np.hypot(D[:, 0], D[:, 1])
    U = D / L[:, None]
    out = []
    for q0, q1 in openings:
        q0, q1 = np.asarray(q0, dtype=float), np.asarray(q1, dtype=float)
        sa, sb = np.einsum("ij,ij->i", q0 - P0, U), np.einsum("ij,ij->i", q1 - P0, U)
        wa, wb = np.einsum("ij,ij->i", q0 - P0, N), np.einsum("ij,ij->i", q1 - P0, N)
        on = ((np.abs(wa) <= tol) & (np.abs(wb) <= tol) & (np.minimum(sa, sb) >= -tol)
              & (np.maximum(sa, sb) <= L + tol))
        if not on.any():
            raise ValueError(f"opening {tuple(q0.tolist())}-{tuple(q1.tolist())} lies on no boundary edge")
        j = int(np.flatnonzero(on)[0])
        out.append((j, max(0.0, float(min(sa[j], sb[j]))), min(float(L[j]), float(max(sa[j], sb[j])))))
    return out


def segment_box(p0, p1, normal, depth: float) -> Box:
    """The box of depth ``depth`` (m) on the ``normal`` side of the segment p0 -> p1 (m),
    as long as the segment: e.g. the wall body that closes an exit opening of a polygon
    area (normal: the opening's outward normal; docs/model.md §12)."""
    p0, p1, n = (np.asarray(v, dtype=float) for v in (p0, p1, normal))
    d = p1 - p0
    length = float(np.hypot(*d))
    n = n - (n @ d) / (length * length) * d          # across the segment, unit
    n = n / np.hypot(*n)
    c = 0.5 * (p0 + p1) + 0.5 * depth * n
    return Box(float(c[0]), float(c[1]), 0.5 * length, 0.5 * float(depth), math.atan2(float(d[1]), float(d[0])))


def polygon_wall_boxes(rings, openings=(), thickness: float = 0.5, tol: float = 1e-6) -> list[Box]:
    """Thick walls (docs/model.md §2) of a polygon walkable area as oriented boxes.

    ``rings``: exterior ring, then hole rings ((n, 2) vertices, m, any orientation;
    :func:`orient_rings`). ``openings``: exit segments ((x0, y0), (x1, y1)), each on one
    boundary edge (within ``tol`` m; ValueError otherwise). ``thickness`` t, m.

    Along every boundary edge, one box of depth t lies outside the walkable area (for a
    hole: inside the hole), except along the openings, which stay open straight outward.
    Convex corners are closed by extending both boxes past the vertex (a mitre: by
    t tan(α/2) for a turning angle α <= 90°, by t for sharper corners; together they
    cover the corner's whole sector of radius t). At reflex corners the boxes of the two edges
    overlap each other, outside the walkable area. No box overlaps the walkable area: a
    box is made thinner where other walkable area is nearer than t (a hole thinner than t:
    its boxes fill it), and at a reflex corner sharper than 90° (a wall spike pointing into
    the walkable area) the boxes near the tip are cut into pieces that step down, leaving
    only the last SPIKE_TIP m of the tip uncovered. A corner next to an opening is not
    extended into it. Boxes thinner than MIN_DEPTH are left out.

    Returns the boxes ring by ring, edge by edge (from each edge's start vertex).
    """
    t = float(thickness)
    rings = orient_rings(rings)
    P0, P1, N = ring_edges(rings)
    D = P1 - P0
    L = np.hypot(D[:, 0], D[:, 1])
    U = D / L[:, None]
    E = len(P0)
    prev, nxt = np.empty(E, dtype=int), np.empty(E, dtype=int)
    k = 0
    for r in rings:
        idx = np.arange(k, k + len(r))
        prev[idx], nxt[idx] = np.roll(idx, 1), np.roll(idx, -1)
        k += len(r)
    # turning angle at the start vertex of each edge (> 0 convex, < 0 reflex)
    a, b = U[prev], U
    turn = np.arctan2(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0], np.einsum("ij,ij->i", a, b))

    gaps: list[list[tuple[float, float]]] = [[] for _ in range(E)]
    for j, g0, g1 in locate_openings(rings, openings, tol):
        gaps[j].append((g0, g1))

    pieces: list[list[tuple[float, float]]] = []
    for j in range(E):
        cur, out = 0.0, []
        for g0, g1 in sorted(gaps[j]):
            if g0 > cur + tol:
                out.append((cur, g0))
            cur = max(cur, g1)
        if L[j] > cur + tol:
            out.append((cur, float(L[j])))
        pieces.append(out)

    def closed_start(j):   # (closed at its start vertex, length of that piece if it ends at an opening)
        p = pieces[j]
        if not p or p[0][0] > tol:
            return False, math.inf
        return True, (p[0][1] if p[0][1] < L[j] - tol else math.inf)

    def closed_end(j):
        p = pieces[j]
        if not p or p[-1][1] < L[j] - tol:
            return False, math.inf
        return True, (L[j] - p[-1][0] if p[-1][0] > tol else math.inf)

    def mitre(alpha, cap):
        e = t * math.tan(0.5 * alpha) if alpha <= 0.5 * math.pi else t
        return min(e, cap)

    def spike_cuts(alpha):   # distances from a reflex vertex sharper than 90° where boxes step
        phi = math.pi - abs(alpha)
        z = t / math.tan(phi)
        cuts = []
        while z > SPIKE_TIP:
            cuts.append(z)
            z *= 0.5
        return cuts + [SPIKE_TIP]

    boxes: list[Box] = []
    for j in range(E):
        a_start, a_end = float(turn[j]), float(turn[nxt[j]])
        for s0, s1 in pieces[j]:
            cuts = {s0, s1}
            if a_start < -0.5 * math.pi:
                cuts.update(c for c in spike_cuts(a_start) if s0 < c < s1)
            if a_end < -0.5 * math.pi:
                cuts.update(L[j] - c for c in spike_cuts(a_end) if s0 < L[j] - c < s1)
            cuts = sorted(cuts)
            for c0, c1 in zip(cuts[:-1], cuts[1:]):
                lo, hi = c0, c1
                if c0 <= tol and a_start > 1e-12:
                    ok, cap = closed_end(int(prev[j]))
                    if ok:
                        lo = -mitre(a_start, cap)
                if c1 >= L[j] - tol and a_end > 1e-12:
                    ok, cap = closed_start(int(nxt[j]))
                    if ok:
                        hi = L[j] + mitre(a_end, cap)
                h = _depth_limit(P0[j], U[j], N[j], lo, hi, t, P0, P1, tol)
                if h < MIN_DEPTH:
                    continue
                boxes.append(segment_box(P0[j] + lo * U[j], P0[j] + hi * U[j], N[j], h))
    return boxes
