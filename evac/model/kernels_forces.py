"""Compiled kernels of the force terms (docs/model.md §3 thrust, §4 pseudo-forces, §14):
numba (evac/model/compiled.py ``njit``), in place on preallocated arrays.

Imported only when a run asks for ``kernel = "compiled"`` (evac/model/forces.py chooses).
Each kernel does the floating-point operations of the numpy reference in forces.py and
strategies.py in the same order, so both give bit-identical forces and tangential history
(tests/test_kernels_forces.py): ``math.hypot`` is libm's hypot as ``np.hypot``;
``np.minimum``/``np.maximum`` are written out with their NaN and signed-zero results
(numpy 1.24: np.maximum(0.0, -0.0) is -0.0);
``np.bincount`` adds the weights in pair order from 0, as the loops do.

A kernel that adds a term takes ``f`` (M, 2), the force on the alive evacuees ``idx`` (M,),
and ``first``: True to write the term into ``f``, False to add it (f + term, as
Behaviour.compute_forces sums the terms in order).
"""
from __future__ import annotations

import math

import numpy as np

from .compiled import njit, warmup
from .strategies import AlongHeading, VelocityGap

__all__ = ["thrust_velocity_gap", "thrust_along_heading", "THRUST_KERNELS",
           "pseudo_scatter", "verlet_candidates", "pseudo_pairs", "wall_pseudo_rects",
           "headway_speeds", "avoidance_ttc", "wall_grid", "steer_headway", "STEER_SCALE", "KERNELS"]


@njit(inline="always")
def _nearest_on_box(px, py, rects, k):
    """The point of wall box k (rects[k] = x0, x1, y0, y1) nearest to (px, py): np.clip of each
    coordinate to the box's range, NaN kept (the numpy reference's clip, the same bits)."""
    qx = px
    if qx < rects[k, 0]:
        qx = rects[k, 0]
    elif qx > rects[k, 1]:
        qx = rects[k, 1]
    qy = py
    if qy < rects[k, 2]:
        qy = rects[k, 2]
    elif qy > rects[k, 3]:
        qy = rects[k, 3]
    return qx, qy


# ----------------------------------------------------------------------------- §3 thrust
@njit(inline="always")
def _put(f, r, fx, fy, first):
    """Row r of the step's force array: written by the first term, added to by the others
    (ForceTerm.add)."""
    if first:
        f[r, 0] = fx
        f[r, 1] = fy
    else:
        f[r, 0] += fx
        f[r, 1] += fy


@njit
def thrust_velocity_gap(vel, e, v0, idx, mass_dt, thrust_max, f, first):
    """"velocity_gap" (§3, strategies.VelocityGap): Δ = v0 e − v,
    F = min(F_g/|Δ|, m/dt) Δ (F_g/|Δ| = ∞ where |Δ| = 0); v0 (N,) by evacuee, row r is
    evacuee idx[r]; mass_dt = m/dt."""
    for r in range(idx.size):
        v = v0[idx[r]]
        gx = v * e[r, 0] - vel[r, 0]
        gy = v * e[r, 1] - vel[r, 1]
        g = math.hypot(gx, gy)
        s = thrust_max / g if g > 0 else np.inf
        if not (s <= mass_dt or s != s):      # np.minimum(s, m/dt), NaN kept
            s = mass_dt
        _put(f, r, gx * s, gy * s, first)


@njit
def thrust_along_heading(vel, e, v0, idx, mass_dt, thrust_max, f, first):
    """"along_heading" (§3, strategies.AlongHeading): F = F_g e where v·e < v0, else 0."""
    for r in range(idx.size):
        ve = vel[r, 0] * e[r, 0] + vel[r, 1] * e[r, 1]
        if ve < v0[idx[r]]:
            fx = thrust_max * e[r, 0]
            fy = thrust_max * e[r, 1]
        else:
            fx = 0.0
            fy = 0.0
        _put(f, r, fx, fy, first)


# the thrust rules with a compiled kernel, by their class (another rule: numpy, recorded)
THRUST_KERNELS = {VelocityGap: thrust_velocity_gap, AlongHeading: thrust_along_heading}


# ---------------------------------------------------------------------- §4 pseudo-spring
@njit
def pseudo_scatter(idx, xy, vel, e, pos_f, vel_f, e_f, check, alive, ref, built_alive, limit2):
    """Rows r of xy, vel, e into rows idx[r] of the full (N, 2) arrays; with ``check``,
    whether the Verlet list must be searched anew (forces.PseudoForces._need_build): an
    alive evacuee absent at the last search, or (no NaN) one that moved more than
    ``limit2`` = (skin/2)² since it."""
    for r in range(idx.size):
        i = idx[r]
        pos_f[i, 0] = xy[r, 0]
        pos_f[i, 1] = xy[r, 1]
        vel_f[i, 0] = vel[r, 0]
        vel_f[i, 1] = vel[r, 1]
        e_f[i, 0] = e[r, 0]
        e_f[i, 1] = e[r, 1]
    if not check:
        return True
    for i in range(alive.size):
        if alive[i] and not built_alive[i]:
            return True
    far = False
    for i in range(alive.size):
        if alive[i]:
            dx = pos_f[i, 0] - ref[i, 0]
            dy = pos_f[i, 1] - ref[i, 1]
            q = dx * dx + dy * dy
            if q != q:                        # np.max is NaN: no new search
                return False
            if q > limit2:
                far = True
    return far


@njit
def verlet_candidates(pos, idx, r, oi, oj):
    """The Verlet candidates of forces.PseudoForces._build by a cell list instead of a
    k-d tree: every ordered pair (i, j), i ≠ j of ``idx`` (ascending), with
    |x_j − x_i|² <= r², sorted by key i*n + j (i ascending, then j), into oi, oj.
    Returns their number; more than oi.size: nothing written past it, call again with
    room for that many. Positions must be finite. (cKDTree may differ on pairs at
    distance r to a rounding, beyond reach until the next search: the same forces.)"""
    M = idx.size
    cap = oi.size
    r2 = r * r
    x0 = np.inf
    x1 = -np.inf
    y0 = np.inf
    y1 = -np.inf
    for t in range(M):
        x = pos[idx[t], 0]
        y = pos[idx[t], 1]
        x0 = min(x0, x)
        x1 = max(x1, x)
        y0 = min(y0, y)
        y1 = max(y1, y)
    cell = r
    gx = int((x1 - x0) / cell) + 1
    gy = int((y1 - y0) / cell) + 1
    while gx * gy > 4 * M + 64:               # a sparse crowd: coarser cells
        cell *= 2.0
        gx = int((x1 - x0) / cell) + 1
        gy = int((y1 - y0) / cell) + 1
    cx = np.empty(M, dtype=np.int64)
    cy = np.empty(M, dtype=np.int64)
    start = np.zeros(gx * gy + 1, dtype=np.int64)
    for t in range(M):
        u = min(max(int((pos[idx[t], 0] - x0) / cell), 0), gx - 1)
        v = min(max(int((pos[idx[t], 1] - y0) / cell), 0), gy - 1)
        cx[t] = u
        cy[t] = v
        start[v * gx + u + 1] += 1
    for c in range(gx * gy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(M, dtype=np.int64)       # rows of idx by cell, ascending within a cell
    for t in range(M):
        c = cy[t] * gx + cx[t]
        items[fill[c]] = t
        fill[c] += 1
    m = 0
    for t in range(M):
        i = idx[t]
        px = pos[i, 0]
        py = pos[i, 1]
        m0 = m
        for v in range(max(cy[t] - 1, 0), min(cy[t] + 2, gy)):
            for u in range(max(cx[t] - 1, 0), min(cx[t] + 2, gx)):
                c = v * gx + u
                for w in range(start[c], start[c + 1]):
                    s = items[w]
                    if s == t:
                        continue
                    j = idx[s]
                    dx = pos[j, 0] - px
                    dy = pos[j, 1] - py
                    if dx * dx + dy * dy <= r2:
                        if m < cap:
                            oi[m] = i
                            oj[m] = j
                        m += 1
        if m <= cap:
            for k in range(m0 + 1, m):        # i's neighbours ascending (a few)
                j = oj[k]
                w = k - 1
                while w >= m0 and oj[w] > j:
                    oj[w + 1] = oj[w]
                    w -= 1
                oj[w + 1] = j
    return m


@njit
def pseudo_pairs(pos, vel, e, alive, oi, oj, n, reach, view, ch,
                 kn, cn, ks, cs, dt, prev_keys, prev_xi, n_prev, keys, xi, acc, idx, f, first):
    """Pseudo-forces of docs/model.md §4 over the ordered Verlet candidates (oi, oj),
    sorted by key oi*n + oj: the pairs with j in i's expression area, their ξ'
    (the previous ξ' of the same key, found by a merge of the two sorted key lists,
    projected onto the tangent, plus v_t dt) into keys/xi, the force on i added in pair
    order into acc (N, 2), then acc's rows idx into f. Returns the number of pairs.

    With (a, b) the pair in index order and dx = x_b − x_a as forces.PseudoForces.pairs
    has them, sx = x_j − x_i is ±dx exactly and (−sx)/d = s dx/d: the same numbers."""
    for r in range(idx.size):
        acc[idx[r], 0] = 0.0
        acc[idx[r], 1] = 0.0
    p = 0
    m = 0
    # q >= far2 gives sqrt(q) >= reach (sqrt is correctly rounded; the margin 1e-12 is far
    # above far2's rounding): such a pair is skipped without its square root
    far2 = reach * reach * (1.0 + 1e-12)
    last = -1
    ex = 0.0
    ey = 0.0
    en = 0.0
    for q in range(oi.size):
        i = oi[q]
        j = oj[q]
        if not (alive[i] and alive[j]):
            continue
        sx = pos[j, 0] - pos[i, 0]            # x_j − x_i
        sy = pos[j, 1] - pos[i, 1]
        d2 = sx * sx + sy * sy
        if not d2 < far2:                     # NaN as before: skipped
            continue
        d = math.sqrt(d2)
        if not (d > 0 and d < reach):         # δ' = reach − d > 0
            continue
        if view:
            if i != last:                     # |e_i| once per evacuee (pairs sorted by i)
                ex = e[i, 0]
                ey = e[i, 1]
                en = math.sqrt(ex * ex + ey * ey)
                last = i
            if not (en > 0 and ex * sx + ey * sy >= ch * en * d):
                continue
        nx = -sx / d                          # n = (x_i − x_j)/d
        ny = -sy / d
        rx = vel[i, 0] - vel[j, 0]            # v_rel = v_i − v_j
        ry = vel[i, 1] - vel[j, 1]
        vn = nx * rx + ny * ry
        fn = kn * (reach - d) - cn * vn       # δ̇' = −vn
        if fn < 0.0:                          # np.maximum(0, fn): NaN and −0 kept
            fn = 0.0
        tx = rx - vn * nx
        ty = ry - vn * ny
        key = i * n + j
        xx = 0.0
        xy = 0.0
        if n_prev > 0:
            while p < n_prev and prev_keys[p] < key:
                p += 1
            if p < n_prev and prev_keys[p] == key:
                xx = prev_xi[p, 0]
                xy = prev_xi[p, 1]
            xn = xx * nx + xy * ny            # onto the current tangent
            xx -= xn * nx
            xy -= xn * ny
        xx += tx * dt
        xy += ty * dt
        keys[m] = key
        xi[m, 0] = xx
        xi[m, 1] = xy
        m += 1
        acc[i, 0] += fn * nx - (ks * xx + cs * tx)
        acc[i, 1] += fn * ny - (ks * xy + cs * ty)
    for r in range(idx.size):
        i = idx[r]
        _put(f, r, acc[i, 0], acc[i, 1], first)
    return m


@njit
def wall_pseudo_rects(xy, vel, e, rects, a, view, ch, kn, cn, f, first):
    """Pseudo-forces from axis-aligned wall boxes (docs/model.md §4, forces.pseudo_wall_forces)
    on the alive evacuees (rows of xy, vel, e): rects (K, 4) rows x0, x1, y0, y1, the
    nearest point np.clip'ed, δ' = a − d, the boxes added in order from 0; into f or
    added to it (``first``)."""
    for r in range(xy.shape[0]):
        px = xy[r, 0]
        py = xy[r, 1]
        ox = 0.0
        oy = 0.0
        for k in range(rects.shape[0]):
            qx, qy = _nearest_on_box(px, py, rects, k)
            sx = qx - px                          # x_j − x_i
            sy = qy - py
            if abs(sx) >= a or abs(sy) >= a:      # then d >= a (hypot is faithfully rounded)
                continue
            d = math.hypot(sx, sy)
            dp = a - d
            if not (d > 0 and dp > 0):
                continue
            if view:
                ex = e[r, 0]
                ey = e[r, 1]
                en = math.hypot(ex, ey)
                if not (en > 0 and ex * sx + ey * sy >= ch * en * d):
                    continue
            nx = -sx / d
            ny = -sy / d
            fn = kn * dp - cn * (nx * vel[r, 0] + ny * vel[r, 1])
            if fn < 0.0:                          # np.maximum(0, fn)
                fn = 0.0
            ox += fn * nx
            oy += fn * ny
        _put(f, r, ox, oy, first)


# ------------------------------------------------------------ §15 headway, §16 avoidance
@njit
def headway_speeds(xy, e, v0, idx, oi, oj, m, r2, ch, follow, cf, length, time_gap, out):
    """v_des (M,) of speed_rule "headway" (docs/model.md §15, forces.headway_distances and
    strategies.Headway): over the first m ordered candidates (oi, oj) of rows of xy (sorted,
    any order works for a minimum), s_i = min d over j with d² < r², d > 0 and
    e_i·(x_j − x_i) >= ch |e_i| d (and, with ``follow``, e_i·e_j > cf |e_i| |e_j|);
    v_des = min(v0, max(0, (s − l)/T_r)), T_r = time_gap[r] (M,), s = inf if none."""
    M = xy.shape[0]
    s = np.full(M, np.inf)
    for q in range(m):
        i = oi[q]
        j = oj[q]
        sx = xy[j, 0] - xy[i, 0]
        sy = xy[j, 1] - xy[i, 1]
        d2 = sx * sx + sy * sy
        if not d2 < r2:
            continue
        d = math.sqrt(d2)
        ex = e[i, 0]
        ey = e[i, 1]
        en = math.sqrt(ex * ex + ey * ey)
        if en > 0 and ex * sx + ey * sy >= ch * en * d and d > 0:
            if follow:
                fx = e[j, 0]
                fy = e[j, 1]
                if not ex * fx + ey * fy > cf * en * math.sqrt(fx * fx + fy * fy):
                    continue
            if d < s[i]:
                s[i] = d
    for r in range(M):
        u = (s[r] - length) / time_gap[r]
        if u < 0.0:                           # np.maximum(0, u)
            u = 0.0
        v = v0[idx[r]]
        out[r] = u if u < v else v            # np.minimum(v0, u)


@njit
def avoidance_ttc(xy, vel, own, e, oi, oj, m, r2, view, ch, side, R, mk, tau0, fmax, lateral, f, first):
    """Time-to-collision avoidance (docs/model.md §16, forces.avoidance_forces) over the first m
    ordered candidates (oi, oj) of rows of xy, sorted by i then j: the pair forces summed in
    that order per evacuee, then capped at fmax; into f or added to it (``first``)."""
    M = xy.shape[0]
    acc = np.zeros((M, 2))
    for q in range(m):
        i = oi[q]
        j = oj[q]
        sx = xy[j, 0] - xy[i, 0]
        sy = xy[j, 1] - xy[i, 1]
        if not sx * sx + sy * sy < r2:
            continue
        ex = e[i, 0]
        ey = e[i, 1]
        if view:
            d = math.sqrt(sx * sx + sy * sy)
            en = math.sqrt(ex * ex + ey * ey)
            if not (en > 0 and ex * sx + ey * sy >= ch * en * d):
                continue
        wx = sx - side * ey
        wy = sy + side * ex
        vx = own[i, 0] - vel[j, 0]            # own: i's velocity (or v0 e, avoid_desired)
        vy = own[i, 1] - vel[j, 1]
        a = vx * vx + vy * vy
        beta = wx * vx + wy * vy
        c = wx * wx + wy * wy - R * R
        disc = beta * beta - a * c
        if not (c > 0 and disc > 0 and a > 0):
            continue
        sd = math.sqrt(disc)
        tau = (beta - sd) / a
        if not tau > 0:
            continue
        coef = -mk * math.exp(-tau / tau0) * (2.0 / tau + 1.0 / tau0) / (a * (tau * tau))
        fx = coef * (vx - (beta * vx - a * wx) / sd)
        fy = coef * (vy - (beta * vy - a * wy) / sd)
        if lateral:                           # "ttc_lateral": turned to i's side
            px = -ey
            py = ex
            mag = math.hypot(fx, fy)
            sg = 1.0 if fx * px + fy * py > 0 else -1.0
            fx = sg * mag * px
            fy = sg * mag * py
        acc[i, 0] += fx
        acc[i, 1] += fy
    for r in range(M):
        fx = acc[r, 0]
        fy = acc[r, 1]
        fm = math.hypot(fx, fy)
        if fm > fmax:
            sc = fmax / fm
            fx *= sc
            fy *= sc
        _put(f, r, fx, fy, first)


STEER_SCALE = 2.0 ** 40   # §18: the sideways terms are summed in fixed point (integers): any order, same bits


@njit
def _cells(xy, cell):
    """A cell list of the rows of xy (M, 2) with cells of side >= ``cell`` (coarser for a sparse
    crowd): (gx, gy, cx, cy, start, items, cell, x0, y0), items the rows by cell, ascending,
    (x0, y0) the grid's corner (the least coordinates)."""
    M = xy.shape[0]
    x0 = np.inf
    x1 = -np.inf
    y0 = np.inf
    y1 = -np.inf
    for t in range(M):
        x0 = min(x0, xy[t, 0])
        x1 = max(x1, xy[t, 0])
        y0 = min(y0, xy[t, 1])
        y1 = max(y1, xy[t, 1])
    gx = int((x1 - x0) / cell) + 1
    gy = int((y1 - y0) / cell) + 1
    while gx * gy > 4 * M + 64:
        cell *= 2.0
        gx = int((x1 - x0) / cell) + 1
        gy = int((y1 - y0) / cell) + 1
    cx = np.empty(M, dtype=np.int64)
    cy = np.empty(M, dtype=np.int64)
    start = np.zeros(gx * gy + 1, dtype=np.int64)
    for t in range(M):
        u = min(max(int((xy[t, 0] - x0) / cell), 0), gx - 1)
        v = min(max(int((xy[t, 1] - y0) / cell), 0), gy - 1)
        cx[t] = u
        cy[t] = v
        start[v * gx + u + 1] += 1
    for c in range(gx * gy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    items = np.empty(M, dtype=np.int64)
    for t in range(M):
        c = cy[t] * gx + cx[t]
        items[fill[c]] = t
        fill[c] += 1
    return gx, gy, cx, cy, start, items, cell, x0, y0


@njit(inline="always")
def _slot(f, g):
    """int(f) clamped to 0 .. g − 1 (NaN: 0), for a cell index f = (x − x0)/cell."""
    if not f >= 0.0:
        return 0
    if f >= g:
        return g - 1
    return int(f)


@njit
def wall_grid(rects, sight):
    """The wall boxes near each cell of a grid, for the steering's wall term (§18 eq. 18.2):
    (geo, start, boxes), geo = (x0, y0, cell, gx, gy), the boxes of cell c (ascending) in
    boxes[start[c]:start[c + 1]]. A box is listed in every cell within one cell of its bounds
    grown by ``sight``, so a box not listed in a point's cell (:func:`_slot` of it) is farther
    than ``sight`` from the point along x or y and adds nothing (steer_headway skips it too).
    Boxes with a coordinate that is not finite: one cell with every box."""
    K = rects.shape[0]
    x0 = np.inf
    x1 = -np.inf
    y0 = np.inf
    y1 = -np.inf
    for b in range(K):
        x0 = min(x0, rects[b, 0] - sight)
        x1 = max(x1, rects[b, 1] + sight)
        y0 = min(y0, rects[b, 2] - sight)
        y1 = max(y1, rects[b, 3] + sight)
    if not (K > 0 and abs(x0) < np.inf and abs(x1) < np.inf and abs(y0) < np.inf and abs(y1) < np.inf
            and sight > 0 and sight < np.inf):
        return (np.array([0.0, 0.0, np.inf, 1.0, 1.0]), np.array([0, K], dtype=np.int64),
                np.arange(K, dtype=np.int64))
    mg = 1e-6 + 1e-9 * max(max(abs(x0), abs(x1)), max(abs(y0), abs(y1)))
    x0 -= mg
    y0 -= mg
    cell = sight
    gx = int((x1 - x0) / cell) + 1
    gy = int((y1 - y0) / cell) + 1
    while gx * gy > 1 << 20:
        cell *= 2.0
        gx = int((x1 - x0) / cell) + 1
        gy = int((y1 - y0) / cell) + 1
    span = np.empty((K, 4), dtype=np.int64)
    start = np.zeros(gx * gy + 1, dtype=np.int64)
    for b in range(K):
        span[b, 0] = max(int((rects[b, 0] - sight - mg - x0) / cell) - 1, 0)
        span[b, 1] = min(int((rects[b, 1] + sight + mg - x0) / cell) + 1, gx - 1)
        span[b, 2] = max(int((rects[b, 2] - sight - mg - y0) / cell) - 1, 0)
        span[b, 3] = min(int((rects[b, 3] + sight + mg - y0) / cell) + 1, gy - 1)
        for v in range(span[b, 2], span[b, 3] + 1):
            for u in range(span[b, 0], span[b, 1] + 1):
                start[v * gx + u + 1] += 1
    for c in range(gx * gy):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    boxes = np.empty(start[gx * gy], dtype=np.int64)
    for b in range(K):                                    # ascending within each cell
        for v in range(span[b, 2], span[b, 3] + 1):
            for u in range(span[b, 0], span[b, 1] + 1):
                c = v * gx + u
                boxes[fill[c]] = b
                fill[c] += 1
    return np.array([x0, y0, cell, float(gx), float(gy)]), start, boxes


@njit(inline="always")
def _run(px, py, ex, ey, v, x0, y0, cs, gx, rs, rh, mg):
    """The cells u_lo .. u_hi of row v of the cell list that may hold a neighbour s = x_j − x_i
    of the evacuee at (px, py) with |s| < rs and e·s > 0 (e = (ex, ey) finite; otherwise any
    direction), or with |s| < rh: (u_lo, u_hi), u_lo > u_hi if none. The bounds are widened by
    mg, far above the rounding of a cell's index, and e·s by 1e-9 (a float e·s > 0 has an exact
    one above −1e-9), so no neighbour that counts is left out."""
    yb = y0 + v * cs
    dya = yb - py - mg                                    # the row's band about py, widened
    dyb = yb + cs - py + mg
    dy = max(max(dya, -dyb), 0.0)
    lo = np.inf                                           # the run: px + lo .. px + hi
    hi = -np.inf
    if dy < rs:
        hx = math.sqrt(rs * rs - dy * dy) + mg
        lo = -hx
        hi = hx
        if abs(ex) < np.inf and abs(ey) < np.inf:         # e·s > −1e-9 somewhere in the band
            c = -1e-9 - max(ey * dya, ey * dyb)
            if ex > 0:
                lo = max(lo, c / ex - mg)
            elif ex < 0:
                hi = min(hi, c / ex + mg)
            elif c >= 0:
                lo = np.inf
    if dy < rh:
        hh = math.sqrt(rh * rh - dy * dy) + mg
        lo = min(lo, -hh)
        hi = max(hi, hh)
    if not lo <= hi:
        return 1, 0
    return _slot((px + lo - x0) / cs, gx), _slot((px + hi - x0) / cs, gx)


@njit(inline="always")
def _wall_push(px, py, ux, uy, rects, wgeo, wstart, wboxes, kw, r, Dw, sw, slide):
    """u_i of §18 eq. 18.3 at (px, py) from u = e_i + L_i e_i^⊥ (ux, uy): u + W_i (eq. 18.2) or, with
    ``slide``, u with its part into each wall removed (eq. 18.4); the boxes of its cell of
    :func:`wall_grid`, in order (the boxes left out change nothing)."""
    wx = 0.0
    wy = 0.0
    c = _slot((py - wgeo[1]) / wgeo[2], int(wgeo[4])) * int(wgeo[3]) + _slot((px - wgeo[0]) / wgeo[2], int(wgeo[3]))
    for bb in range(wstart[c], wstart[c + 1]):
        b = wboxes[bb]
        qx, qy = _nearest_on_box(px, py, rects, b)
        gx_ = px - qx
        gy_ = py - qy
        if abs(gx_) >= sw or abs(gy_) >= sw:                # then d_w >= sight
            continue
        dw = math.hypot(gx_, gy_)
        if not (dw > 0 and dw < sw):
            continue
        ww = kw * math.exp((r - dw) / Dw)
        if slide:                                         # eq. 18.4: only the part into the wall, removed
            nx_ = gx_ / dw
            ny_ = gy_ / dw
            cu = ux * nx_ + uy * ny_
            if cu < 0:
                fw = ww if ww < 1.0 else 1.0
                ux -= fw * cu * nx_
                uy -= fw * cu * ny_
            continue
        wx += ww * gx_ / dw
        wy += ww * gy_ / dw
    if slide:
        return ux, uy
    return ux + wx, uy + wy


@njit
def _headway_pass(items, X, Y, S0, S1, SN, seg, pw, v0, idx, ch, follow, cf, length, tg, vdes):
    """v_des of §15 along e* (S0, S1; |e*| SN, rows in cell order) over each evacuee's kept
    neighbours pw[seg[w]:seg[w + 1]] (cell-list rows): eq. 15.1-15.2 as
    headway_speeds, the same tests in the same order."""
    for wt in range(items.size):
        t = items[wt]
        ex = S0[wt]
        ey = S1[wt]
        en = SN[wt]
        best = np.inf
        if en > 0:
            px = X[wt]
            py = Y[wt]
            for p in range(seg[wt], seg[wt + 1]):
                w = pw[p]
                sx = X[w] - px                            # the search's numbers again
                sy = Y[w] - py
                d = math.sqrt(sx * sx + sy * sy)
                if ex * sx + ey * sy >= ch * en * d and d > 0:
                    if follow and not ex * S0[w] + ey * S1[w] > cf * en * SN[w]:
                        continue
                    if d < best:
                        best = d
        q = (best - length) / tg[t]
        if q < 0.0:                                       # np.maximum(0, u)
            q = 0.0
        vv = v0[idx[t]]
        vdes[t] = q if q < vv else vv                     # np.minimum(v0, u)


@njit
def steer_headway(xy, e, v0, idx, cell, sr2, side, R, r, k, D, Do, Dh, hc, lmax, rects, wgeo, wstart, wboxes, kw, Dw,
                  sw, slide, hw, hr2, ch, follow, cf, length, tg, es, vdes, pw):
    """Steered headings (docs/model.md §18, forces.steered_headings) into es (M, 2) and, with ``hw``,
    the headway speeds along them (§15, forces.headway_distances / strategies.Headway, time gaps
    tg (M,)) into vdes (M,). One cell list (cells of half ``cell``, the larger of the two reaches,
    or coarser for a sparse crowd); each evacuee visits, row by row, the run of cells that may
    hold a neighbour ahead within the sight or one the headway may count (:func:`_run`). Those
    the headway may count (within its reach and nearer than l + v0 T: a farther one cannot lower
    v_des below v0) are kept in pw (their cell-list rows) for the headway's pass
    along e*; the wall boxes come from the grid of :func:`wall_grid` (wgeo, wstart, wboxes). Each
    term is computed with the reference's operations in its order, its exp in a loop of its own
    (few live values across the call). The sideways terms are summed as integers (fixed point,
    STEER_SCALE), so the visiting order does not change a bit; the headway is a minimum. ``slide``:
    the walls by eq. 18.4 (steer_wall_slide) instead of eq. 18.2. ``Dh``, ``hc``: the decay length of a
    head-on pair, e_i·e_j < hc (ModelParams.steer_headon; Do and −1 when off). Returns the number of kept
    neighbours: more than pw.size, vdes not written (call again with room for that many)."""
    M = xy.shape[0]
    if M == 0:
        return 0
    gx, gy, cx, cy, start, items, cs, x0, y0 = _cells(xy, 0.5 * cell)
    mg = 1e-6 + 1e-12 * (abs(x0) + abs(y0) + (gx + gy) * cs)    # far above the cells' rounding
    rs = math.sqrt(sr2) * (1.0 + 1e-9) + mg
    X = np.empty(M)                                       # rows in cell order: neighbours in runs
    Y = np.empty(M)
    EX = np.empty(M)
    EY = np.empty(M)
    for w in range(M):
        X[w] = xy[items[w], 0]
        Y[w] = xy[items[w], 1]
        EX[w] = e[items[w], 0]
        EY[w] = e[items[w], 1]
    S0 = np.empty(M)                                      # e* and |e*| in cell order
    S1 = np.empty(M)
    SN = np.empty(M)
    seg = np.empty(M + 1, dtype=np.int64)
    near = np.empty(M, dtype=np.int64)                    # one evacuee's neighbours ahead within S
    TS = np.empty(M)                                      # and their terms' parts
    TK = np.empty(M)
    TX = np.empty(M)
    TD = np.empty(M)
    cap = pw.size
    m = 0
    for wt in range(M):
        t = items[wt]
        px = X[wt]
        py = Y[wt]
        ex = EX[wt]
        ey = EY[wt]
        hc2 = -1.0                                        # the headway keeps q < hc2
        if hw:
            hc2 = hr2
            vv = v0[idx[t]]
            T = tg[t]
            if vv >= 0 and vv < np.inf and T > 0 and T < np.inf and length >= 0 and length < np.inf:
                lim = (length + vv * T) * (1.0 + 1e-9) + 1e-9    # d >= lim: (d − l)/T >= v0
                if lim * lim < hc2:
                    hc2 = lim * lim
        seg[wt] = m
        n = 0
        rh = math.sqrt(hc2) * (1.0 + 1e-9) + mg if hc2 > 0 else -1.0
        rr = max(rs, rh)
        for v in range(_slot((py - rr - y0) / cs, gy), _slot((py + rr - y0) / cs, gy) + 1):
            if start[v * gx] == start[v * gx + gx]:       # an empty row
                continue
            u_lo, u_hi = _run(px, py, ex, ey, v, x0, y0, cs, gx, rs, rh, mg)
            if u_lo > u_hi:
                continue
            for w in range(start[v * gx + u_lo], start[v * gx + u_hi + 1]):
                sx = X[w] - px                            # itself: q = 0, a = 0, kept by neither
                sy = Y[w] - py
                q = sx * sx + sy * sy
                if m < cap:                               # written always, counted if kept (no branch)
                    pw[m] = w
                m += (q < hc2) & (w != wt)
                near[n] = w
                n += (q < sr2) & (ex * sx + ey * sy > 0)
        for z in range(n):                                # the terms' parts, then their exps
            w = near[z]
            sx = X[w] - px                                # the same numbers again
            sy = Y[w] - py
            d = math.sqrt(sx * sx + sy * sy)
            a = ex * sx + ey * sy
            y = -ey * sx + ex * sy
            Dij = D
            dot = ex * EX[w] + ey * EY[w]
            if dot < 0:                                   # coming the other way: keep right
                y = y + side
                Dij = Dh if dot < hc else Do              # head-on (ModelParams.steer_headon)
            TS[z] = -1.0 if y >= 0 else 1.0               # −σ
            TK[z] = k * (a / d)
            TX[z] = (R - d) / Dij
            TD[z] = d
        acc = np.int64(0)
        for z in range(n):
            if TD[z] > 0:
                acc += np.int64(math.floor(TS[z] * (TK[z] * math.exp(TX[z])) * STEER_SCALE + 0.5))
        L = acc / STEER_SCALE
        if L < -lmax:                                     # np.clip
            L = -lmax
        elif L > lmax:
            L = lmax
        ux, uy = _wall_push(px, py, ex + L * -ey, ey + L * ex, rects, wgeo, wstart, wboxes, kw, r, Dw, sw, slide)
        nu = math.hypot(ux, uy)
        if (ex == 0 and ey == 0) or nu == 0:
            fx = ex
            fy = ey
        else:
            fx = ux / nu
            fy = uy / nu
        es[t, 0] = fx
        es[t, 1] = fy
        S0[wt] = fx
        S1[wt] = fy
        SN[wt] = math.sqrt(fx * fx + fy * fy)
    seg[M] = m
    if hw and m <= cap:
        _headway_pass(items, X, Y, S0, S1, SN, seg, pw, v0, idx, ch, follow, cf, length, tg, vdes)
    return m


KERNELS = (thrust_velocity_gap, thrust_along_heading, pseudo_scatter, verlet_candidates, pseudo_pairs,
           wall_pseudo_rects, headway_speeds, avoidance_ttc, wall_grid, steer_headway)


@warmup
def _warm() -> None:
    """Each kernel once on a pair of evacuees, with the argument types a run passes."""
    n = 2
    xy = np.array([[0.0, 0.0], [0.5, 0.0]])
    vel = np.array([[0.5, 0.0], [0.0, 0.1]])
    e = np.array([[1.0, 0.0], [-1.0, 0.0]])
    v0 = np.array([1.0, 1.2])
    idx = np.arange(n, dtype=np.int64)
    f = np.zeros((n, 2))
    for k in (thrust_velocity_gap, thrust_along_heading):
        k(vel, e, v0, idx, 6000.0, 174.0, f, True)
        k(vel, e, v0, idx, 6000.0, 174.0, f, False)
    full = [np.zeros((n, 2)) for _ in range(4)]
    alive = np.ones(n, dtype=bool)
    pseudo_scatter(idx, xy, vel, e, full[0], full[1], full[2], True, alive, full[3], alive, 0.0225)
    oi, oj = np.zeros(2, dtype=np.int64), np.zeros(2, dtype=np.int64)
    verlet_candidates(full[0], idx, 1.315, oi, oj)
    keys = np.zeros(2, dtype=np.int64)
    xi = np.zeros((2, 2))
    pseudo_pairs(full[0], full[1], full[2], alive, oi, oj, n, 1.015, True, 0.64, 450.0, 3.39, 2.71, 26.3,
                 0.01, keys.copy(), xi.copy(), 0, keys, xi, full[3], idx, f, False)
    wall_pseudo_rects(xy, vel, e, np.array([[-1.0, 1.0, -1.0, -0.5]]), 0.8, True, 0.64, 450.0, 3.39, f, False)
    out = np.zeros(n)
    headway_speeds(xy, e, v0, idx, oi, oj, 0, 9.0, 0.5, True, 0.0, 0.43, np.full(n, 0.6), out)
    for lateral in (False, True):
        avoidance_ttc(xy, vel, vel, e, oi, oj, 0, 9.0, True, 0.5, 0.1, 0.43, 90.0, 3.0, 120.0, lateral, f, False)
    rects = np.array([[-1.0, 1.0, -1.0, -0.5]])
    grid = wall_grid(rects, 1.0)
    for hw in (False, True):
        steer_headway(xy, e, v0, idx, 3.0, 2.25, 0.8, 0.43, 0.215, 1.0, 0.5, 1.5, 0.75, -0.7, 1.0, rects, *grid,
                      2.0, 0.05, 1.0, hw, hw, 3.61, 0.5, True, 0.0, 0.43, np.full(n, 0.5), np.zeros((n, 2)),
                      np.zeros(n), np.zeros(4, dtype=np.int64))
