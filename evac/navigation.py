"""Geodesic distance fields per exit and desired directions e_i (MODEL.md §5).

Built once per scene (pure numpy/scipy, no YADE). How it works:

1. The walkable union of rectangles is extended by a short strip through each exit
   opening (width = exit width), then eroded by ``clearance`` (the disc radius): a grid
   node is valid when a disc of that radius centred on it lies in the extended union.
   The erosion is exact at the nodes (distance to the union's boundary segments).
2. Walking distance to each exit line: Dijkstra (scipy.sparse.csgraph) on the valid
   nodes with a long stencil (default 48 neighbours: every primitive move (a, b) with
   max(|a|, |b|) <= 4, largest metric error 0.75 %); an edge is allowed only if the
   interpolated wall clearance stays >= clearance along it (no corner cutting). The
   source is the row of nodes within one spacing inside the exit line, started at their
   exact distance to the line; nodes of the strip beyond the line get minus their
   distance past it, so the field keeps descending through the opening.
3. e = -grad(distance), normalised (central differences, one-sided next to invalid
   nodes), then extended to every grid node outside the eroded domain: the nearest valid
   node's direction, turned back towards the domain by the depth/clearance ratio; the
   distance there is the nearest valid node's distance plus the distance to it.

Lookups (every time step, all evacuees) are array indexing + bilinear interpolation;
points outside the grid are clamped to it.
"""
from __future__ import annotations

import hashlib
import math
import os
import tempfile
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from .geometry import Exit, Rect

_FORMAT = "evac-nav-1"          # bump when the algorithm changes (cache key)
_STENCIL_REACH = {8: 1, 16: 2, 32: 3, 48: 4, 80: 5}   # neighbours -> max |move|


@dataclass(frozen=True, eq=False)
class NavField:
    """Geodesic distance and direction grids for all exits of a scene (MODEL.md §5).

    Node (iy, ix) sits at ``origin + (ix, iy) * spacing``. ``dist_grid[k]`` is the walking
    distance (m) to exit k's line (negative beyond it), defined on every node;
    ``dir_grid[k]`` the unit desired direction; ``valid`` the eroded walkable domain.
    """

    origin: tuple[float, float]      # (x, y) of node (0, 0), m
    spacing: float                   # grid spacing, m
    shape: tuple[int, int]           # (ny, nx)
    dist_grid: np.ndarray            # (E, ny, nx) float64, m
    dir_grid: np.ndarray             # (E, ny, nx, 2) float64, unit vectors
    valid: np.ndarray                # (ny, nx) bool, eroded walkable domain (+ exit strips)
    exit_names: tuple[str, ...] = ()

    @property
    def n_exits(self) -> int:
        return int(self.dist_grid.shape[0])

    def locate(self, xy):
        """Grid cell (ix, iy) and offsets (tx, ty) in [0, 1] of points (N, 2), clamped to
        the grid; pass it as ``loc=`` to the lookups to locate a set of points once."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        ny, nx = self.shape
        fx = (xy[:, 0] - self.origin[0]) / self.spacing
        fy = (xy[:, 1] - self.origin[1]) / self.spacing
        for f, hi in ((fx, nx - 1.0), (fy, ny - 1.0)):   # clip (np.clip is slow on scalars)
            np.maximum(f, 0.0, out=f)
            np.minimum(f, hi, out=f)
            np.nan_to_num(f, copy=False)
        ix = np.minimum(fx.astype(np.intp), nx - 2)
        iy = np.minimum(fy.astype(np.intp), ny - 2)
        return ix, iy, fx - ix, fy - iy


    @cached_property
    def _dist_by_node(self) -> np.ndarray:
        """dist_grid as (ny, nx, E), C-contiguous: one gather fetches all exits of a node."""
        return np.ascontiguousarray(np.moveaxis(self.dist_grid, 0, -1))

    def distance(self, xy, loc=None) -> np.ndarray:
        """(N, E) walking distance (m, >= 0) from each point to each exit (MODEL.md §5)."""
        ix, iy, tx, ty = self.locate(xy) if loc is None else loc
        g = self._dist_by_node
        tx, ty = tx[:, None], ty[:, None]
        d = ((g[iy, ix] * (1 - tx) + g[iy, ix + 1] * tx) * (1 - ty)
             + (g[iy + 1, ix] * (1 - tx) + g[iy + 1, ix + 1] * tx) * ty)
        return np.maximum(d, 0.0)

    def distance_to(self, xy, exit_idx) -> np.ndarray:
        """(N,) walking distance (m, >= 0) from point i to exit ``exit_idx[i]``."""
        ix, iy, tx, ty = self.locate(xy)
        k = np.broadcast_to(np.asarray(exit_idx, dtype=np.intp), ix.shape)
        g = self.dist_grid
        d = ((g[k, iy, ix] * (1 - tx) + g[k, iy, ix + 1] * tx) * (1 - ty)
             + (g[k, iy + 1, ix] * (1 - tx) + g[k, iy + 1, ix + 1] * tx) * ty)
        return np.maximum(d, 0.0)

    def direction(self, xy, exit_idx, loc=None) -> np.ndarray:
        """(N, 2) unit desired directions e_i down the field of exit ``exit_idx[i]`` (§5)."""
        ix, iy, tx, ty = self.locate(xy) if loc is None else loc
        k = np.broadcast_to(np.asarray(exit_idx, dtype=np.intp), ix.shape)
        g = self.dir_grid
        tx2, ty2 = tx[:, None], ty[:, None]
        v = ((g[k, iy, ix] * (1 - tx2) + g[k, iy, ix + 1] * tx2) * (1 - ty2)
             + (g[k, iy + 1, ix] * (1 - tx2) + g[k, iy + 1, ix + 1] * tx2) * ty2)
        n = np.hypot(v[:, 0], v[:, 1])
        bad = n < 1e-9
        if np.any(bad):   # opposite corner vectors cancelled: take the nearest node's
            jx = ix[bad] + (tx[bad] >= 0.5)
            jy = iy[bad] + (ty[bad] >= 0.5)
            v[bad] = g[k[bad], jy, jx]
            n[bad] = 1.0
        return v / n[:, None]

    def nearest_exit(self, xy) -> np.ndarray:
        """(N,) index of the exit with the smallest walking distance."""
        return np.argmin(self.distance(xy), axis=1)

    def is_valid(self, xy) -> np.ndarray:
        """(N,) True where the nearest grid node lies in the eroded walkable domain."""
        ix, iy, tx, ty = self.locate(xy)
        return self.valid[iy + (ty >= 0.5), ix + (tx >= 0.5)]


# ----------------------------------------------------------------------------- geometry

def _inside_union(rects, x, y, eps=0.0):
    inside = np.zeros(np.broadcast(x, y).shape, dtype=bool)
    for r in rects:
        inside |= (x >= r.x0 - eps) & (x <= r.x1 + eps) & (y >= r.y0 - eps) & (y <= r.y1 + eps)
    return inside


def _boundary_segments(rects):
    """Boundary of the union of rectangles as axis-aligned segments (horiz, vert lists).

    Each rectangle edge is split at every other rectangle's coordinates; a piece is kept
    when exactly one side of it (probed at a small offset) is inside the union.
    """
    xs = sorted({v for r in rects for v in (r.x0, r.x1)})
    ys = sorted({v for r in rects for v in (r.y0, r.y1)})
    scale = max(max(abs(v) for v in xs + ys), 1.0)
    eps = 1e-7 * scale
    horiz, vert = [], []
    for r in rects:
        for yv in (r.y0, r.y1):
            cuts = [r.x0] + [v for v in xs if r.x0 < v < r.x1] + [r.x1]
            for a, b in zip(cuts[:-1], cuts[1:]):
                m = 0.5 * (a + b)
                if _inside_union(rects, m, yv + 2 * eps) != _inside_union(rects, m, yv - 2 * eps):
                    horiz.append((a, b, yv))
        for xv in (r.x0, r.x1):
            cuts = [r.y0] + [v for v in ys if r.y0 < v < r.y1] + [r.y1]
            for a, b in zip(cuts[:-1], cuts[1:]):
                m = 0.5 * (a + b)
                if _inside_union(rects, xv + 2 * eps, m) != _inside_union(rects, xv - 2 * eps, m):
                    vert.append((a, b, xv))
    return sorted(set(horiz)), sorted(set(vert))


def _wall_distance(rects, X, Y):
    """Distance (m) from grid points to the boundary of the union of ``rects``."""
    horiz, vert = _boundary_segments(rects)
    d = np.full(X.shape, np.inf)
    for a, b, yv in horiz:
        dx = np.maximum(np.maximum(a - X, X - b), 0.0)
        d = np.minimum(d, np.hypot(dx, Y - yv))
    for a, b, xv in vert:
        dy = np.maximum(np.maximum(a - Y, Y - b), 0.0)
        d = np.minimum(d, np.hypot(X - xv, dy))
    return d


def _exit_frame(ex: Exit):
    n = np.asarray(ex.normal, dtype=float)
    n = n / np.linalg.norm(n)
    return n, np.array([-n[1], n[0]])


def _exit_strip(ex: Exit, inward: float, outward: float) -> Rect:
    n, t = _exit_frame(ex)
    c = np.array([ex.x, ex.y])
    pts = [c + s * n + u * t for s in (-inward, outward) for u in (-0.5 * ex.width, 0.5 * ex.width)]
    pts = np.array(pts)
    return Rect(float(pts[:, 0].min()), float(pts[:, 0].max()),
                float(pts[:, 1].min()), float(pts[:, 1].max()))


# ----------------------------------------------------------------------------- graph

def _moves(reach: int):
    """Undirected primitive grid moves (a, b) with max(|a|,|b|) <= reach."""
    out = []
    for a in range(0, reach + 1):
        for b in range(-reach, reach + 1):
            if (a == 0 and b <= 0) or math.gcd(a, abs(b)) != 1:
                continue
            out.append((a, b))
    return out


def _samples(a: int, b: int):
    """Fractional points along the move (0,0)->(a,b) where its clearance is checked:
    every crossing of a grid line and the midpoints between consecutive crossings."""
    ts = {k / abs(a) for k in range(abs(a) + 1)} if a else set()
    ts |= {k / abs(b) for k in range(abs(b) + 1)} if b else set()
    ts = sorted(ts)
    pts = ts[1:-1] + [0.5 * (t0 + t1) for t0, t1 in zip(ts[:-1], ts[1:])]
    return [(t * a, t * b) for t in pts]


def _grid_edges(valid: np.ndarray, clear: np.ndarray, spacing: float, reach: int, tol: float):
    """Edges (src, dst, weight) of the Dijkstra graph over flat node indices.

    An edge needs both endpoints valid and the segment's clearance (bilinear interpolation
    of ``clear`` = signed wall distance - clearance) >= 0 at every sample point; segments
    from a node with ``clear`` >= their length need no check (distance is 1-Lipschitz).
    """
    ny, nx = valid.shape
    p = reach + 1
    NX = nx + 2 * p
    vflat = np.pad(valid, p, constant_values=False).ravel()
    cflat = np.pad(clear, p, constant_values=-1e9).ravel()
    pidx = np.flatnonzero(vflat)                       # padded flat index of valid nodes
    iy, ix = np.divmod(pidx, NX)
    nidx = (iy - p) * nx + (ix - p)                    # unpadded flat index
    cvalid = cflat[pidx]
    src, dst, w = [], [], []
    for a, b in _moves(reach):
        length = math.hypot(a, b)
        step = b * NX + a
        ok = vflat[pidx + step]
        near = np.flatnonzero(ok & (cvalid < length * spacing))
        if near.size:
            bad = np.zeros(near.size, dtype=bool)
            base = pidx[near]
            for fx, fy in _samples(a, b):
                cx, cy = math.floor(fx + 1e-12), math.floor(fy + 1e-12)
                tx, ty = fx - cx, fy - cy
                o = base + cy * NX + cx
                val = ((cflat[o] * (1 - tx) + cflat[o + 1] * tx) * (1 - ty)
                       + (cflat[o + NX] * (1 - tx) + cflat[o + NX + 1] * tx) * ty)
                bad |= val < -tol
            ok[near[bad]] = False
        s = nidx[ok]
        d = s + b * nx + a
        src += [s, d]
        dst += [d, s]
        w.append(np.full(2 * s.size, spacing * length))
    return src, dst, w


# ----------------------------------------------------------------------------- fields

def _gradient_dir(D: np.ndarray, M: np.ndarray):
    """-grad(D)/|.| on mask M: central differences, one-sided where a neighbour is off M.
    Returns (direction (ny,nx,2), ok mask where the gradient was non-zero)."""
    def axis_grad(Dd, Mm):
        fwd = np.zeros_like(Dd)
        bwd = np.zeros_like(Dd)
        fm = np.zeros_like(Mm)
        bm = np.zeros_like(Mm)
        fwd[:, :-1] = Dd[:, 1:] - Dd[:, :-1]
        fm[:, :-1] = Mm[:, 1:] & Mm[:, :-1]
        bwd[:, 1:] = fwd[:, :-1]
        bm[:, 1:] = fm[:, :-1]
        g = np.where(fm & bm, 0.5 * (fwd + bwd), np.where(fm, fwd, np.where(bm, bwd, 0.0)))
        return g
    Dz = np.where(M, D, 0.0)
    gx = axis_grad(Dz, M)
    gy = axis_grad(Dz.T, M.T).T
    v = np.stack([-gx, -gy], axis=-1)
    n = np.hypot(v[..., 0], v[..., 1])
    ok = M & (n > 1e-12)
    v = np.where(ok[..., None], v / np.where(ok, n, 1.0)[..., None], 0.0)
    return v, ok


def _field_for_exit(D, reach_mask, spacing, clearance):
    """Extend one exit's distance and direction to every grid node (MODEL.md §5)."""
    v, ok = _gradient_dir(D, reach_mask)
    if not ok.any():
        raise ValueError("navigation: distance field has no gradient (degenerate domain)")
    # direction: nearest node with a defined gradient
    _, gi = ndimage.distance_transform_edt(~ok, return_indices=True)
    dirs = v[gi[0], gi[1]]
    # distance and 'back into the domain' outside the reachable domain
    dist, fi = ndimage.distance_transform_edt(~reach_mask, sampling=spacing, return_indices=True)
    Dext = np.where(reach_mask, D, D[fi[0], fi[1]] + dist)
    out = ~reach_mask
    if out.any():
        iy, ix = np.nonzero(out)
        back = np.stack([fi[1][out] - ix, fi[0][out] - iy], axis=-1).astype(float)
        bl = np.hypot(back[:, 0], back[:, 1])
        back /= np.maximum(bl, 1e-12)[:, None]
        depth = dist[out]
        w = np.minimum(1.0, depth / clearance) if clearance > 0 else np.ones_like(depth)
        e = dirs[out] + w[:, None] * back
        en = np.hypot(e[:, 0], e[:, 1])
        good = en > 1e-6
        e[good] /= en[good][:, None]
        e[~good] = dirs[out][~good]
        dirs[out] = e
    return Dext, dirs


def _cache_key(passages, exits, clearance, spacing, stencil) -> str:
    text = repr((_FORMAT, tuple(passages), tuple(exits), float(clearance), float(spacing), stencil))
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def build_navigation(passages: tuple[Rect, ...], exits: tuple[Exit, ...], clearance: float,
                     spacing: float, cache_dir: str | None = None,
                     stencil: int = 48) -> NavField:
    """Geodesic distance/direction grids for every exit (MODEL.md §5).

    ``passages``: walkable union of rectangles; ``exits``: openings in its boundary;
    ``clearance``: disc radius the paths keep from walls (m); ``spacing``: grid step (m);
    ``stencil``: Dijkstra neighbours 8, 16, 32, 48 or 80 (largest metric error of the
    stencil 8 %, 2.7 %, 1.3 %, 0.75 %, 0.5 %; 48 keeps the corridor build near 0.5 s);
    ``cache_dir``: optional directory of npz caches keyed by a hash of the inputs.
    """
    passages, exits = tuple(passages), tuple(exits)
    if not passages or not exits:
        raise ValueError("navigation: need at least one passage and one exit")
    if not (spacing > 0 and clearance >= 0):
        raise ValueError("navigation: spacing must be > 0 and clearance >= 0")
    if stencil not in _STENCIL_REACH:
        raise ValueError(f"navigation: stencil must be one of {sorted(_STENCIL_REACH)}")
    path = None
    if cache_dir is not None:
        path = os.path.join(cache_dir, f"nav_{_cache_key(passages, exits, clearance, spacing, stencil)}.npz")
        if os.path.exists(path):
            try:
                with np.load(path, allow_pickle=False) as z:
                    return NavField(origin=tuple(float(v) for v in z["origin"]),
                                    spacing=float(z["spacing"]),
                                    shape=tuple(int(v) for v in z["shape"]),
                                    dist_grid=z["dist_grid"], dir_grid=z["dir_grid"],
                                    valid=z["valid"],
                                    exit_names=tuple(str(s) for s in z["exit_names"]))
            except (OSError, KeyError, ValueError):
                pass  # unreadable cache: rebuild and overwrite
    field = _build(passages, exits, float(clearance), float(spacing), _STENCIL_REACH[stencil])
    if path is not None:
        os.makedirs(cache_dir, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=cache_dir, suffix=".npz.tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez(f, origin=np.array(field.origin), spacing=np.array(field.spacing),
                         shape=np.array(field.shape), dist_grid=field.dist_grid,
                         dir_grid=field.dir_grid, valid=field.valid,
                         exit_names=np.array(field.exit_names, dtype=str))
            os.replace(tmp, path)
        except BaseException:
            if os.path.exists(tmp):
                os.remove(tmp)
            raise
    return field


def _build(passages, exits, clearance, h, reach) -> NavField:
    outward = 2.0 * clearance + 4.0 * h
    strips = tuple(_exit_strip(ex, inward=h, outward=outward) for ex in exits)
    rects = passages + strips
    pad = clearance + 3.0 * h
    x0 = min(r.x0 for r in rects) - pad
    y0 = min(r.y0 for r in rects) - pad
    nx = int(math.ceil((max(r.x1 for r in rects) + pad - x0) / h)) + 1
    ny = int(math.ceil((max(r.y1 for r in rects) + pad - y0) / h)) + 1
    X = x0 + h * np.arange(nx)[None, :] + np.zeros((ny, 1))
    Y = y0 + h * np.arange(ny)[:, None] + np.zeros((1, nx))
    tol = 1e-9 * max(1.0, h)
    inside = _inside_union(rects, X, Y)
    signed = np.where(inside, 1.0, -1.0) * _wall_distance(rects, X, Y)
    clear = signed - clearance            # >= 0 on the eroded domain
    valid = clear >= -tol

    nn = ny * nx
    src, dst, w = _grid_edges(valid, clear, h, reach, tol)
    # one super-source per exit: edges to the node row just inside the exit line, weight =
    # distance to the line (+1 so no weight is an explicit zero; subtracted afterwards)
    beyond = []
    for k, ex in enumerate(exits):
        n, t = _exit_frame(ex)
        s = (X - ex.x) * n[0] + (Y - ex.y) * n[1]
        u = (X - ex.x) * t[0] + (Y - ex.y) * t[1]
        span = np.abs(u) <= 0.5 * ex.width + tol
        row = valid & span & (s > -h - tol) & (s <= tol)
        if not row.any():
            raise ValueError(f"navigation: exit {ex.name!r} at ({ex.x}, {ex.y}) is not reachable: "
                             f"its opening ({ex.width} m) is too narrow for clearance {clearance} m "
                             f"or it does not lie on the boundary of a passage")
        ids = np.flatnonzero(row)
        src.append(np.full(ids.size, nn + k))
        dst.append(ids)
        w.append(1.0 + np.maximum(-s.ravel()[ids], 0.0))
        beyond.append((valid & span & (s > tol), s))
    graph = coo_matrix((np.concatenate(w), (np.concatenate(src), np.concatenate(dst))),
                       shape=(nn + len(exits),) * 2).tocsr()
    D_all = dijkstra(graph, directed=True, indices=np.arange(nn, nn + len(exits)))

    dist_grid = np.empty((len(exits), ny, nx))
    dir_grid = np.empty((len(exits), ny, nx, 2))
    for k, ex in enumerate(exits):
        D = D_all[k, :nn].reshape(ny, nx) - 1.0
        bmask, s = beyond[k]
        D[bmask] = -s[bmask]
        reach_mask = valid & np.isfinite(D)
        dist_grid[k], dir_grid[k] = _field_for_exit(np.where(reach_mask, D, 0.0), reach_mask,
                                                    h, clearance)
    return NavField(origin=(float(x0), float(y0)), spacing=float(h), shape=(ny, nx),
                    dist_grid=dist_grid, dir_grid=dir_grid, valid=valid,
                    exit_names=tuple(ex.name for ex in exits))
