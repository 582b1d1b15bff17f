"""Compiled kernels of the behaviour layer's per-step work besides the forces (docs/model.md
§14): navigation lookups (§5), exit crossings (§6), sign areas and counts (§7), the
stability guards (§9). Imported only when a run asks for ``kernel = "compiled"``
(numba, evac/model/compiled.py); the numpy code of navigation.py, geometry.py, signs.py
and guards.py is the reference, and each kernel does the same floating-point operations
in the same order, so both give bit-identical results (tests/test_kernels_step.py).

Each kernel does one part's whole work in one call (a loop over the points), writing into
arrays the caller passes. Lookup tables (fields, rectangle grids, polygon edges) are the
numpy objects' own arrays; a region table (signs.RegionIndex.kernel_tables) is (bounds,
table, grid (x0, y0, cell), nx, ny, edge offsets (R + 1,), edges (M, 4) ax ay bx by): region
j is its box, and the even-odd rule of edges eo[j]:eo[j + 1] when it has any (a polygon).
"""
from __future__ import annotations

import math

import numpy as np

from .compiled import njit, warmup

__all__ = ["locate", "nearest_whole", "nearest_windowed", "distance_to", "distance_all", "direction",
           "region_first", "region_count", "exits_first", "display_threshold", "display_step",
           "entrants", "route_signs", "near_cells_whole", "near_cells_windowed",
           "guard_state", "guard_outside", "guard_pairs", "pairwise_sum"]


# ------------------------------------------------------------------ §5 navigation lookups
@njit
def locate(xy, ox, oy, sp, nx, ny, ix, iy, tx, ty):
    """NavField.locate into ix, iy (intp) and tx, ty (float) of len(xy)."""
    hx, hy = nx - 1.0, ny - 1.0
    for i in range(xy.shape[0]):
        fx = (xy[i, 0] - ox) / sp
        fy = (xy[i, 1] - oy) / sp
        if not fx >= 0.0:          # np.fmax(f, 0): NaN -> 0, -0.0 kept
            fx = 0.0
        if not fy >= 0.0:
            fy = 0.0
        if fx > hx:
            fx = hx
        if fy > hy:
            fy = hy
        jx = min(int(fx), nx - 2)
        jy = min(int(fy), ny - 2)
        ix[i] = jx
        iy[i] = jy
        tx[i] = fx - jx
        ty[i] = fy - jy


@njit(inline="always")
def _base(ix, iy, k, windows, offsets, whole, nx):
    """NavField._base for one point: flat index, row length, inside the window."""
    if whole:
        return offsets[k] + (iy * nx + ix), nx, True
    jx = ix - windows[k, 1]
    jy = iy - windows[k, 0]
    cx = min(max(jx, 0), windows[k, 3] - 2)
    cy = min(max(jy, 0), windows[k, 2] - 2)
    row = windows[k, 3]
    return offsets[k] + cy * row + cx, row, (cx == jx) and (cy == jy)


@njit(inline="always")
def _bilinear(g, o, row, tx, ty):
    return (g[o] * (1 - tx) + g[o + 1] * tx) * (1 - ty) + (g[o + row] * (1 - tx) + g[o + row + 1] * tx) * ty


@njit(inline="always")
def _nearest_whole_at(ix, iy, a, b, by_node, nx, near):
    """NavField.nearest of one point on whole fields: the cell's only possible exit
    ``near`` (:func:`near_cells_whole`) if it has one, else _nearest_all_at."""
    k = near[iy * nx + ix]
    if k >= 0:
        return k
    return _nearest_all_at(ix, iy, a, b, by_node, nx)


@njit(inline="always")
def _corner_range(g, o, row):
    """(lo, hi, finite): bounds on max(bilinear, 0) at any point of the cell with corners
    g[o], g[o + 1], g[o + row], g[o + row + 1] (tx, ty in [0, 1], as locate gives): the
    corners' least and greatest widened by e = 1e-12 max(|lo|, |hi|), far above the
    rounding of the bilinear's few operations, then clamped at 0; finite False for a
    corner not finite (or near overflow), whose products can be NaN."""
    v0, v1, v2, v3 = g[o], g[o + 1], g[o + row], g[o + row + 1]
    if not (abs(v0) < 1e300 and abs(v1) < 1e300 and abs(v2) < 1e300 and abs(v3) < 1e300):
        return 0.0, 0.0, False
    mn = min(min(v0, v1), min(v2, v3))
    mx = max(max(v0, v1), max(v2, v3))
    e = 1e-12 * max(abs(mn), abs(mx))
    return max(mn - e, 0.0), max(mx + e, 0.0), True


@njit
def near_cells_whole(by_node, nx, near):
    """The nearest exit of each grid cell where only one exit can be it (docs/model.md §5,
    §14): exit k whose greatest distance over the cell (_corner_range) is below every
    other exit's least, so that at any point of the cell k is the argmin of the clamped
    bilinear distances and no other ties with it; -1 elsewhere (the lookup tries all
    exits). near (ny * nx,): by the cell's lower-left node."""
    E = by_node.shape[1]
    ny = by_node.shape[0] // nx
    near[:] = -1
    col = np.empty(4)
    lo = np.empty(E)
    hi = np.empty(E)
    for iy in range(ny - 1):
        for ix in range(nx - 1):
            o = iy * nx + ix
            ok = True
            bound = np.inf
            for k in range(E):
                v0, v1, v2, v3 = by_node[o, k], by_node[o + 1, k], by_node[o + nx, k], by_node[o + nx + 1, k]
                col[0], col[1], col[2], col[3] = v0, v1, v2, v3
                lo[k], hi[k], fin = _corner_range(col, 0, 2)
                if not fin:
                    ok = False
                    break
                bound = min(bound, hi[k])
            if ok:
                near[o] = _only(lo, hi, bound, E)


@njit(inline="always")
def _only(lo, hi, bound, n):
    """The one q of n with lo[q] <= bound (the least hi) if there is one, else -1."""
    j = -1
    for q in range(n):
        if lo[q] <= bound:
            if j >= 0:
                return -1
            j = q
    return j


@njit
def near_cells_windowed(dist, windows, offsets, block, nbx, block_exits, reach, nx, ny, near):
    """:func:`near_cells_whole` for windowed fields (_nearest_windowed_at): among the
    block's candidate exits whose window holds the cell, exit k whose greatest distance
    over the cell is within the reach and below every other one's least (then its core
    distance is the only least one, finite); -1 elsewhere."""
    K = block_exits.shape[1]
    near[:] = -1
    lo = np.empty(K)
    hi = np.empty(K)
    for iy in range(ny - 1):
        for ix in range(nx - 1):
            blk = (iy // block) * nbx + ix // block
            ok = True
            bound = np.inf
            for q in range(K):
                cand = block_exits[blk, q]
                if cand < 0:
                    lo[q], hi[q] = np.inf, np.inf
                    continue
                o, row, inside = _base(ix, iy, cand, windows, offsets, False, 0)
                if not inside:
                    lo[q], hi[q] = np.inf, np.inf
                    continue
                lo[q], hi[q], fin = _corner_range(dist, o, row)
                if not fin:
                    ok = False
                    break
                if hi[q] <= reach:
                    bound = min(bound, hi[q])
            if ok and bound <= reach:
                q = _only(lo, hi, bound, K)
                if q >= 0:
                    near[iy * nx + ix] = block_exits[blk, q]


@njit(inline="always")
def _nearest_all_at(ix, iy, a, b, by_node, nx):
    """NavField.nearest of one point on whole fields: argmin over exits of max(bilinear
    distance, 0), the first on ties, the first NaN as np.argmin. by_node (ny * nx, E): the
    distances node-major (NavField._dist_by_node), so the point's corners are four rows."""
    o = iy * nx + ix
    ux, uy = 1 - a, 1 - b
    best, j = 0.0, -1
    for k in range(by_node.shape[1]):
        d = ((by_node[o, k] * ux + by_node[o + 1, k] * a) * uy
             + (by_node[o + nx, k] * ux + by_node[o + nx + 1, k] * a) * b)
        if d < 0.0:
            d = 0.0
        if math.isnan(d):
            return k
        if j < 0 or d < best:
            best, j = d, k
    return j


@njit(inline="always")
def _nearest_windowed_at(ix, iy, a, b, dist, windows, offsets, block, nbx, block_exits, reach, nx, near):
    """NavField.nearest of one point on windowed fields: the cell's only possible exit
    ``near`` (:func:`near_cells_windowed`) if it has one, else the block's candidate
    exits, the least distance within the reach, else the least distance (a blow-up)."""
    k = near[iy * nx + ix]
    if k >= 0:
        return k
    blk = (iy // block) * nbx + ix // block
    best_core, j_core, best_d, j_d = 0.0, -1, 0.0, -1
    for q in range(block_exits.shape[1]):
        cand = block_exits[blk, q]
        c = max(cand, 0)
        o, row, inside = _base(ix, iy, c, windows, offsets, False, 0)
        d = _bilinear(dist, o, row, a, b)
        if inside and cand >= 0:
            if d < 0.0:
                d = 0.0
        else:
            d = np.inf
        core = d if d <= reach else np.inf
        if j_core < 0 or core < best_core:
            best_core, j_core = core, q
        if j_d < 0 or d < best_d:
            best_d, j_d = d, q
    q = j_core if math.isfinite(best_core) else j_d
    return max(block_exits[blk, q], 0)


@njit
def nearest_whole(ix, iy, tx, ty, by_node, nx, cand, out):
    """NavField.nearest on whole fields (_nearest_whole_at per point)."""
    for i in range(ix.shape[0]):
        out[i] = _nearest_whole_at(ix[i], iy[i], tx[i], ty[i], by_node, nx, cand)


@njit
def nearest_windowed(ix, iy, tx, ty, dist, windows, offsets, block, nbx, block_exits, reach, nx, cand, out):
    """NavField.nearest on windowed fields (_nearest_windowed_at per point)."""
    for i in range(ix.shape[0]):
        out[i] = _nearest_windowed_at(ix[i], iy[i], tx[i], ty[i], dist, windows, offsets, block, nbx,
                                      block_exits, reach, nx, cand)


@njit
def distance_to(ix, iy, tx, ty, k, dist, windows, offsets, whole, nx, reach, out):
    """NavField.distance_to: out[i] = distance of point i to exit k[i] (inf beyond a
    window's reach)."""
    for i in range(ix.shape[0]):
        o, row, inside = _base(ix[i], iy[i], k[i], windows, offsets, whole, nx)
        d = _bilinear(dist, o, row, tx[i], ty[i])
        if d < 0.0:
            d = 0.0
        if not whole and (not inside or d > reach):
            d = np.inf
        out[i] = d


@njit
def distance_all(ix, iy, tx, ty, dist, windows, offsets, whole, nx, reach, out):
    """NavField.distance: out (N, E) distances of every point to every exit."""
    E = offsets.shape[0]
    for i in range(ix.shape[0]):
        for k in range(E):
            o, row, inside = _base(ix[i], iy[i], k, windows, offsets, whole, nx)
            ux = 1 - tx[i]
            d = (dist[o] * ux + dist[o + 1] * tx[i]) * (1 - ty[i]) \
                + (dist[o + row] * ux + dist[o + row + 1] * tx[i]) * ty[i]
            if d < 0.0:
                d = 0.0
            if not whole and (not inside or d > reach):
                d = np.inf
            out[i, k] = d


@njit
def direction(ix, iy, tx, ty, k, dirs, windows, offsets, whole, nx, out):
    """NavField.direction: bilinear unit vector down exit k[i]'s field; where the corner
    vectors cancel (norm < 1e-9), the nearest node's."""
    for i in range(ix.shape[0]):
        o, row, inside = _base(ix[i], iy[i], k[i], windows, offsets, whole, nx)
        a, b = tx[i], ty[i]
        ux, uy = 1 - a, 1 - b
        vx = (dirs[o, 0] * ux + dirs[o + 1, 0] * a) * uy + (dirs[o + row, 0] * ux + dirs[o + row + 1, 0] * a) * b
        vy = (dirs[o, 1] * ux + dirs[o + 1, 1] * a) * uy + (dirs[o + row, 1] * ux + dirs[o + row + 1, 1] * a) * b
        n = math.hypot(vx, vy)
        if n < 1e-9:
            ob = o + (1 if a >= 0.5 else 0) + (row if b >= 0.5 else 0)
            vx, vy, n = dirs[ob, 0], dirs[ob, 1], 1.0
        out[i, 0] = vx / n
        out[i, 1] = vy / n


# ------------------------------------------------------------------ §7 sign areas and arms
@njit(inline="always")
def _cell(v, v0, cell, n):
    c = math.floor((v - v0) / cell)
    if not c >= 0.0:
        c = 0.0
    return int(min(c, n - 1.0))


@njit(inline="always")
def _in_region(x, y, j, bounds, eo, edges):
    """Inside region j: its box (edges inside), then its polygon's even-odd rule if any
    (_in_polygon, not inlined: compiling it into every caller took most of the cold compile)."""
    if not (x >= bounds[j, 0] and x <= bounds[j, 1] and y >= bounds[j, 2] and y <= bounds[j, 3]):
        return False
    if eo[j + 1] > eo[j]:
        return _in_polygon(x, y, eo[j], eo[j + 1], edges)
    return True


@njit
def _in_polygon(x, y, s0, s1, edges):
    """The even-odd rule over edges s0:s1."""
    inside = False
    for s in range(s0, s1):
        ax, ay, bx, by = edges[s, 0], edges[s, 1], edges[s, 2], edges[s, 3]
        if ay == by:
            continue
        if ((ay <= y) != (by <= y)) and x < ax + (y - ay) * (bx - ax) / (by - ay):
            inside = not inside
    return inside


@njit(inline="always")
def _first_region(x, y, bounds, table, grid, nx, ny, eo, edges):
    """The first region (in order) containing (x, y), -1 none."""
    if table.shape[0] == 0:
        for j in range(bounds.shape[0]):
            if _in_region(x, y, j, bounds, eo, edges):
                return j
        return -1
    c = _cell(y, grid[1], grid[2], ny) * nx + _cell(x, grid[0], grid[2], nx)
    for q in range(table.shape[1]):
        j = table[c, q]
        if j >= 0 and _in_region(x, y, j, bounds, eo, edges):
            return j
    return -1


@njit
def region_first(xy, bounds, table, grid, nx, ny, eo, edges, out):
    """RegionIndex.first: the first region (in order) containing each point, -1 none."""
    for i in range(xy.shape[0]):
        out[i] = _first_region(xy[i, 0], xy[i, 1], bounds, table, grid, nx, ny, eo, edges)


@njit
def region_count(xy, bounds, table, grid, nx, ny, eo, edges, out):
    """Points inside each region (out (R,), zeroed here): the "in_arm" counts (§7)."""
    out[:] = 0
    R = bounds.shape[0]
    for i in range(xy.shape[0]):
        x, y = xy[i, 0], xy[i, 1]
        if table.shape[0] == 0:
            for j in range(R):
                if _in_region(x, y, j, bounds, eo, edges):
                    out[j] += 1
        else:
            c = _cell(y, grid[1], grid[2], ny) * nx + _cell(x, grid[0], grid[2], nx)
            for q in range(table.shape[1]):
                j = table[c, q]
                if j >= 0 and _in_region(x, y, j, bounds, eo, edges):
                    out[j] += 1


@njit
def display_threshold(counts, threshold, out):
    """strategies.display_rule (policy B, §7) for (S, 2) counts; threshold inf: both."""
    for s in range(counts.shape[0]):
        c0, c1 = float(counts[s, 0]), float(counts[s, 1])
        o0, o1 = c0 > threshold, c1 > threshold
        if math.isinf(threshold) and threshold > 0:
            out[s] = -1
        elif o0 and o1:
            out[s] = 0 if c0 < c1 else (1 if c1 < c0 else -1)
        elif o0:
            out[s] = 1
        elif o1:
            out[s] = 0
        else:
            out[s] = -1


@njit
def display_step(counts, threshold, route_exits, shown_prev, display, shown):
    """One step of threshold signs (A, B; §7): display (display_threshold), the exit shown
    (BOTH = -1: both directions), and whether any sign shows something else than before."""
    display_threshold(counts, threshold, display)
    changed = False
    for s in range(counts.shape[0]):
        shown[s] = route_exits[s, display[s]] if display[s] >= 0 else -1
        changed |= shown[s] != shown_prev[s]
    return changed


@njit
def entrants(ia, xa, decided_at, fixed, bounds, table, grid, nx, ny, eo, edges, out_i, out_s):
    """Evacuees ia (at xa) not decided yet (decided_at < 0) and not ``fixed`` that are in
    a sign area (region_first): their indices and signs into out_i, out_s; returns how many."""
    m = 0
    for q in range(ia.shape[0]):
        i = ia[q]
        if decided_at[i] >= 0 or fixed[i]:
            continue
        j = _first_region(xa[q, 0], xa[q, 1], bounds, table, grid, nx, ny, eo, edges)
        if j >= 0:
            out_i[m] = i
            out_s[m] = j
            m += 1
    return m


@njit
def route_signs(ix, iy, tx, ty, idx, xy, mode, start_nearest, by_node, cand, dist, windows, offsets, whole, nx,
                block, nbx, block_exits, reach, fixed, assigned, decided_at, target,
                a_bounds, a_table, a_grid, a_nx, a_ny, a_eo, a_edges,
                r_bounds, r_table, r_grid, r_nx, r_ny, r_eo, r_edges,
                route_exits, threshold, shown_prev, counts, display, shown, out, ent_q, ent_s):
    """One step of route choice with threshold signs (A, B; docs/model.md §5, §7), all
    alive evacuees ``idx`` at ``xy`` (cells ix, iy, tx, ty) in one call: each one's nearest
    exit (mode 0 "nearest": from the fields; 1 "at_start": start_nearest), its assigned exit
    if ``fixed``; the "in_arm" counts (r_*: the arms' region table); the displays and exits
    shown; the target of each (out: decided_at >= 0: target, else the nearest) and the
    undecided, not fixed evacuees in a sign area (a_*: the areas' table; their positions
    in idx and their signs into ent_q, ent_s). Returns (any display changed, entrants)."""
    S2 = r_bounds.shape[0]
    for j in range(S2):
        counts[j // 2, j % 2] = 0
    m = 0
    for q in range(idx.shape[0]):
        i = idx[q]
        x, y = xy[q, 0], xy[q, 1]
        if fixed[i]:
            near = assigned[i]
        elif mode == 1:
            near = start_nearest[i]
        elif whole:
            near = _nearest_whole_at(ix[q], iy[q], tx[q], ty[q], by_node, nx, cand)
        else:
            near = _nearest_windowed_at(ix[q], iy[q], tx[q], ty[q], dist, windows, offsets, block, nbx,
                                        block_exits, reach, nx, cand)
        out[q] = target[i] if decided_at[i] >= 0 else near
        if r_table.shape[0] == 0:
            for j in range(S2):
                if _in_region(x, y, j, r_bounds, r_eo, r_edges):
                    counts[j // 2, j % 2] += 1
        else:
            c = _cell(y, r_grid[1], r_grid[2], r_ny) * r_nx + _cell(x, r_grid[0], r_grid[2], r_nx)
            for p in range(r_table.shape[1]):
                j = r_table[c, p]
                if j >= 0 and _in_region(x, y, j, r_bounds, r_eo, r_edges):
                    counts[j // 2, j % 2] += 1
        if decided_at[i] < 0 and not fixed[i]:
            s = _first_region(x, y, a_bounds, a_table, a_grid, a_nx, a_ny, a_eo, a_edges)
            if s >= 0:
                ent_q[m] = q
                ent_s[m] = s
                m += 1
    changed = display_step(counts, threshold, route_exits, shown_prev, display, shown)
    return changed, m


# ------------------------------------------------------------------ §6 exit lines
@njit(inline="always")
def _first_exit(x, y, centre, normal, tangent, half, depth, table, grid, nx, ny):
    """The first exit (scene order) whose line (x, y) has crossed outwards, -1 none."""
    if table.shape[0] == 0:
        K, c = centre.shape[0], 0
    else:
        K = table.shape[1]
        c = _cell(y, grid[1], grid[2], ny) * nx + _cell(x, grid[0], grid[2], nx)
    for q in range(K):
        k = q if table.shape[0] == 0 else table[c, q]
        if k < 0:
            continue
        dx, dy = x - centre[k, 0], y - centre[k, 1]
        s = dx * normal[k, 0] + dy * normal[k, 1]
        if s > 0.0 and s <= depth and abs(dx * tangent[k, 0] + dy * tangent[k, 1]) <= half[k]:
            return k
    return -1


@njit
def exits_first(xy, centre, normal, tangent, half, depth, table, grid, nx, ny, out):
    """ExitLines.first_crossed: the first exit (scene order) whose line the centre has
    crossed outwards, 0 < s <= depth along the normal and |t| <= half; -1 none."""
    for i in range(xy.shape[0]):
        out[i] = _first_exit(xy[i, 0], xy[i, 1], centre, normal, tangent, half, depth, table, grid, nx, ny)


# ------------------------------------------------------------------ §9 guards
@njit
def _pairwise_block(a, lo, n):
    """numpy's pairwise summation of a block of n <= 128 elements from lo."""
    if n < 8:
        s = -0.0
        for i in range(lo, lo + n):
            s += a[i]
        return s
    r0, r1, r2, r3 = a[lo], a[lo + 1], a[lo + 2], a[lo + 3]
    r4, r5, r6, r7 = a[lo + 4], a[lo + 5], a[lo + 6], a[lo + 7]
    i = 8
    while i < n - (n % 8):
        r0 += a[lo + i]
        r1 += a[lo + i + 1]
        r2 += a[lo + i + 2]
        r3 += a[lo + i + 3]
        r4 += a[lo + i + 4]
        r5 += a[lo + i + 5]
        r6 += a[lo + i + 6]
        r7 += a[lo + i + 7]
        i += 8
    s = ((r0 + r1) + (r2 + r3)) + ((r4 + r5) + (r6 + r7))
    while i < n:
        s += a[lo + i]
        i += 1
    return s


@njit
def pairwise_sum(a, n):
    """numpy's pairwise summation of a[:n] (contiguous float64), bit for bit: blocks of at
    most 128 summed with 8 accumulators, halves (multiples of 8) added up the tree. The
    recursion unrolled on an explicit stack (numba's disk cache and recursion do not mix)."""
    if n <= 128:
        return _pairwise_block(a, 0, n)
    # post-order walk of the split tree: (lo, n, state), partial sums on a value stack
    los = np.empty(128, dtype=np.intp)
    ns = np.empty(128, dtype=np.intp)
    st = np.zeros(128, dtype=np.intp)
    vals = np.empty(128)
    top, nv = 0, 0
    los[0], ns[0], st[0] = 0, n, 0
    while top >= 0:
        lo, m = los[top], ns[top]
        if m <= 128:
            vals[nv] = _pairwise_block(a, lo, m)
            nv += 1
            top -= 1
        elif st[top] == 0:
            st[top] = 1
            m2 = m // 2
            m2 -= m2 % 8
            los[top + 1], ns[top + 1], st[top + 1] = lo + m2, m - m2, 0   # right, done second
            los[top + 2], ns[top + 2], st[top + 2] = lo, m2, 0            # left, done first
            top += 2
        else:
            nv -= 1
            right = vals[nv]
            left = vals[nv - 1]
            vals[nv - 1] = left + right
            top -= 1
    return vals[0]


@njit
def guard_state(xy, vel, full, v2):
    """The guards' every-step and periodic state checks (§9): returns (finite, vm2,
    mean_v2, i of the fastest); ``full`` False: the finite check only. v2 (N,) scratch."""
    n = xy.shape[0]
    finite = True
    for i in range(n):
        if not (math.isfinite(xy[i, 0]) and math.isfinite(xy[i, 1])
                and math.isfinite(vel[i, 0]) and math.isfinite(vel[i, 1])):
            finite = False
            break
    if not finite or not full:
        return finite, 0.0, 0.0, -1
    vm2, im = -np.inf, 0
    for i in range(n):
        w = vel[i, 0] * vel[i, 0] + vel[i, 1] * vel[i, 1]
        v2[i] = w
        if w > vm2:
            vm2, im = w, i
    return True, vm2, pairwise_sum(v2, n) / n, im


@njit
def _in_rings(x, y, roff, rbox, edges):
    """floorplan.even_odd for one point over rings (edges roff[r]:roff[r + 1] of ring r),
    skipping a ring that cannot change the parity: the point at or above its top or below
    its bottom (no edge straddles y), or farther than rbox's margin right of it (no
    crossing) or left of it (crossings in pairs)."""
    inside = False
    for r in range(roff.shape[0] - 1):
        if y < rbox[r, 2] or y >= rbox[r, 3] or x > rbox[r, 1] or x < rbox[r, 0]:
            continue
        if _in_polygon(x, y, roff[r], roff[r + 1], edges):   # parity over all rings: XOR
            inside = not inside
    return inside


@njit
def guard_outside(xy, rects, roff, rbox, edges, centre, normal, tangent, half, depth, table, grid, nx, ny,
                  out):
    """Guards._outside: indices (into out; returns how many) of centres outside the
    walkable area and beyond no exit line. The walkable area: a floor plan's rings (roff,
    rbox: each ring's box widened by a margin, edges ax ay bx by; when it has rings), else
    the union of ``rects``."""
    m = 0
    floor = roff.shape[0] > 1
    for i in range(xy.shape[0]):
        x, y = xy[i, 0], xy[i, 1]
        inside = False
        if floor:
            inside = _in_rings(x, y, roff, rbox, edges)
        else:
            for r in range(rects.shape[0]):
                if not ((x < rects[r, 0]) or (x > rects[r, 1]) or (y < rects[r, 2]) or (y > rects[r, 3])):
                    inside = True
                    break
        if inside:
            continue
        if _first_exit(x, y, centre, normal, tangent, half, depth, table, grid, nx, ny) < 0:
            out[m] = i
            m += 1
    return m


@njit
def guard_pairs(xy, d_min):
    """The deepest pair of centres closer than ``d_min`` (§9 overlap guard): (d, a, b)
    with a < b and d = hypot of their offset (the least d; on a tie the least (a, b));
    (inf, -1, -1) if none. A cell list of side >= d_min, O(N)."""
    n = xy.shape[0]
    best, ba, bb = np.inf, -1, -1
    if n < 2:
        return best, ba, bb
    lo_x, lo_y, hi_x, hi_y = xy[0, 0], xy[0, 1], xy[0, 0], xy[0, 1]
    for i in range(n):
        lo_x, hi_x = min(lo_x, xy[i, 0]), max(hi_x, xy[i, 0])
        lo_y, hi_y = min(lo_y, xy[i, 1]), max(hi_y, xy[i, 1])
    h = max(d_min, 1e-9)
    # no more cells than about 4 per point (a sparse crowd): larger cells, still >= d_min
    h = max(h, math.sqrt((hi_x - lo_x + h) * (hi_y - lo_y + h) / (4.0 * n)))
    cx_n = int((hi_x - lo_x) / h) + 1
    cy_n = int((hi_y - lo_y) / h) + 1
    nc = cx_n * cy_n
    cell_of = np.empty(n, dtype=np.intp)
    start = np.zeros(nc + 1, dtype=np.intp)
    for i in range(n):
        c = min(int((xy[i, 1] - lo_y) / h), cy_n - 1) * cx_n + min(int((xy[i, 0] - lo_x) / h), cx_n - 1)
        cell_of[i] = c
        start[c + 1] += 1
    for c in range(nc):
        start[c + 1] += start[c]
    fill = start.copy()
    order = np.empty(n, dtype=np.intp)
    for i in range(n):
        c = cell_of[i]
        order[fill[c]] = i
        fill[c] += 1
    for i in range(n):
        c = cell_of[i]
        ci, cj = c % cx_n, c // cx_n
        for y in range(max(cj - 1, 0), min(cj + 2, cy_n)):
            for x in range(max(ci - 1, 0), min(ci + 2, cx_n)):
                cc = y * cx_n + x
                for p in range(start[cc], start[cc + 1]):
                    j = order[p]
                    if j <= i:
                        continue
                    d = math.hypot(xy[i, 0] - xy[j, 0], xy[i, 1] - xy[j, 1])
                    if d < d_min and (d < best or (d == best and (i < ba or (i == ba and j < bb)))):
                        best, ba, bb = d, i, j
    return best, ba, bb


@warmup
def _warm():
    """Compile (or load from the disk cache) every kernel of this module on tiny inputs."""
    xy = np.array([[0.3, 0.4], [1.2, 0.7], [0.31, 0.41]])
    n = len(xy)
    ix, iy = np.empty(n, dtype=np.intp), np.empty(n, dtype=np.intp)
    tx, ty = np.empty(n), np.empty(n)
    locate(xy, 0.0, 0.0, 0.5, 4, 4, ix, iy, tx, ty)
    dist = np.linspace(0.0, 1.0, 32)
    dirs = np.ones((32, 2))
    offsets = np.array([0, 16], dtype=np.intp)
    windows = np.array([[0, 0, 4, 4], [0, 0, 4, 4]], dtype=np.intp)
    k = np.zeros(n, dtype=np.intp)
    out_i, out_f, out_2 = np.empty(n, dtype=np.intp), np.empty(n), np.empty((n, 2))
    cand = np.empty(16, dtype=np.int32)
    near_cells_whole(dist.reshape(16, 2), 4, cand)
    nearest_whole(ix, iy, tx, ty, dist.reshape(16, 2), 4, cand, out_i)
    near_cells_windowed(dist, windows, offsets, 2, 2, np.zeros((4, 2), dtype=np.intp), 10.0, 4, 4, cand)
    nearest_windowed(ix, iy, tx, ty, dist, windows, offsets, 2, 2, np.zeros((4, 2), dtype=np.intp), 10.0, 4, cand,
                     out_i)
    distance_to(ix, iy, tx, ty, k, dist, windows, offsets, True, 4, np.inf, out_f)
    distance_all(ix, iy, tx, ty, dist, windows, offsets, True, 4, np.inf, np.empty((n, 2)))
    direction(ix, iy, tx, ty, k, dirs, windows, offsets, True, 4, out_2)
    bounds = np.array([[0.0, 1.0, 0.0, 1.0]])
    tab, grid = np.zeros((0, 1), dtype=np.intp), np.zeros(3)
    eo, edges = np.zeros(2, dtype=np.intp), np.zeros((0, 4))
    region_first(xy, bounds, tab, grid, 0, 0, eo, edges, out_i)
    region_count(xy, bounds, tab, grid, 0, 0, eo, edges, np.empty(1, dtype=np.intp))
    one = np.empty(1, dtype=np.intp)
    display_threshold(np.zeros((1, 2), dtype=np.intp), 16.0, one)
    display_step(np.zeros((1, 2), dtype=np.intp), 16.0, np.zeros((1, 2), dtype=np.intp), one, one, one.copy())
    entrants(np.arange(n), xy, np.full(n, -1), np.zeros(n, dtype=np.bool_), bounds, tab, grid, 0, 0, eo, edges,
             out_i, out_i.copy())
    z = np.zeros(n, dtype=np.intp)
    route_signs(ix, iy, tx, ty, np.arange(n), xy, 0, z, dist.reshape(16, 2), cand, dist, windows, offsets,
                True, 4, 2, 2,
                np.zeros((4, 2), dtype=np.intp), 10.0, np.zeros(n, dtype=np.bool_), z, np.full(n, -1), z,
                bounds, tab, grid, 0, 0, eo, edges, np.vstack([bounds, bounds]), tab, grid, 0, 0,
                np.zeros(3, dtype=np.intp), edges, np.zeros((1, 2), dtype=np.intp), 16.0, one,
                np.zeros((1, 2), dtype=np.intp), one.copy(), one.copy(), out_i, z.copy(), z.copy())
    c2 = np.zeros((1, 2))
    exits_first(xy, c2, c2 + 1.0, c2, np.ones(1), 2.0, tab, grid, 0, 0, out_i)
    guard_state(xy, xy, True, np.empty(n))
    guard_outside(xy, bounds, np.zeros(1, dtype=np.intp), bounds, edges, c2, c2 + 1.0, c2, np.ones(1), 2.0,
                  tab, grid, 0, 0, out_i)
    guard_pairs(xy, 0.3)
