"""A lower bound on the completion time that knows the building (docs/model.md §13,
"Network bound"): a quickest transshipment on a time-expanded network of the walkable area.

The walkable area is cut into cells (a scene of rectangles: the arrangement of its
passages' edges; a floor plan: a square grid clipped to the floor); the cut lines between
cells are the network's interfaces, each crossed in either direction, the exits its sinks.
A run maps to a flow: each evacuee's loop-erased sequence of cells (a cell visited twice:
the loop between cut out) crosses interfaces at increasing times, each crossing at least
the straight distance between the two interfaces after the one before, at most
SPEED_FACTOR times the fastest free speed. Per interface and direction, the crossings
obey the token bucket (b, c) of §13 with c = INTERNAL_FLOW w and b = max(1, BURST_PER_M w):
such a sequence, delayed to the ticks j/c of a server of rate c, is late by at most b/c
(the credit ``delta``), so the network has, per step, at most the ticks of that step and
the transit after an interface shortened by its credit. Exits keep the exit bound's
token bucket on the real times (suffix capacity G(s, T), evac/model/bound.py). Times are
rounded down to the step, capacities up (whole ticks): every simplification is in the
bound's favour. The bound is the smallest horizon T whose maximum flow carries everyone.

networkx holds the cell graph (cells, interfaces, their lengths); the max flows of the
binary search run on scipy's compiled Dinic (the same as bound.py): networkx's pure-Python
max flow is some 100 times slower on these networks.
"""
from __future__ import annotations

import hashlib
import math
import time
from dataclasses import dataclass, field

import networkx as nx
import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import maximum_flow

from . import floorplan as fp
from .bound import (BURST_PER_M, SPECIFIC_FLOW, SPEED_FACTOR, bisect_horizon, exit_windows, segment_distance,
                    suffix_capacity)

# Specific flow assumed through an internal cut line: the larger of the model's own exit
# envelope (SPECIFIC_FLOW, results/capacity.md) and the highest measured specific flow of
# wide bottlenecks, 2.76 /(m s) (Liao et al. 2014, Transp. Res. Procedia 2:26, widths
# 2.4-5.0 m; /work data notes "movement anchors"): an internal cut is not a measured exit,
# so it gets the larger of the two.
LIAO_MAX_FLOW = 2.76
INTERNAL_FLOW = max(LIAO_MAX_FLOW, SPECIFIC_FLOW)   # 1/(m s)
STEP = 0.25            # s: the time step of the expansion
GRID = 2.0             # m: the cell size of a floor plan's grid (at least)
MAX_HORIZON = 2000.0   # s: no feasible horizon below this: the network bound is given up (exit bound kept)
MAX_GRID_CELLS = 120   # a floor plan's grid is coarsened to about this many cells (solve time)
RESOLUTION = 0.05      # s: the binary search's final bracket
_TOL = 1e-7
LEAST_TIME_LIMIT_S = 20.0   # s: the least-time flow's LP is given up after this (the maximum flow kept)


@dataclass
class CellGraph:
    """Cells (shapely polygons), directed interfaces and exits of a scene (§13).

    ``iface``: (I,) list of (S, 2, 2) segment arrays, ``iface_w`` (I,) their widths (m),
    ``iface_cells`` (I, 2) the two cells; directed interface d = 2 i + k goes from
    iface_cells[i, k] to iface_cells[i, 1 - k]. ``exit_cells[e]``: cells touching exit e."""

    cells: list
    iface: list
    iface_w: np.ndarray
    iface_cells: np.ndarray
    exit_cells: list
    graph: nx.MultiGraph = field(default=None)

    @property
    def n_dir(self) -> int:
        return 2 * len(self.iface)

    def dir_from(self, d: int) -> int:
        return int(self.iface_cells[d // 2, d % 2])

    def dir_to(self, d: int) -> int:
        return int(self.iface_cells[d // 2, 1 - d % 2])


def _seg_dist(S: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """(N,) distance from points to the nearest of segments S (M, 2, 2)."""
    return fp.segment_distance(S[:, 0], S[:, 1], xy[:, 0], xy[:, 1])


def _segs_dist(A: np.ndarray, B: np.ndarray) -> float:
    """Smallest distance between two sets of segments (M, 2, 2) (0 where they cross)."""
    best = min(float(_seg_dist(B, A.reshape(-1, 2)).min()), float(_seg_dist(A, B.reshape(-1, 2)).min()))
    for a0, a1 in A:
        for b0, b1 in B:
            d1, d2 = a1 - a0, b1 - b0
            den = d1[0] * d2[1] - d1[1] * d2[0]
            if abs(den) < 1e-12:
                continue
            r = b0 - a0
            s = (r[0] * d2[1] - r[1] * d2[0]) / den
            t = (r[0] * d1[1] - r[1] * d1[0]) / den
            if -1e-12 <= s <= 1 + 1e-12 and -1e-12 <= t <= 1 + 1e-12:
                return 0.0
    return best


def _line_segments(geom) -> np.ndarray:
    """(S, 2, 2) straight pieces of a (Multi)LineString or GeometryCollection's lines."""
    out = []
    parts = getattr(geom, "geoms", [geom])
    for g in parts:
        if g.geom_type == "LineString":
            c = np.asarray(g.coords)
            out += [(c[k], c[k + 1]) for k in range(len(c) - 1)]
        elif g.geom_type in ("MultiLineString", "GeometryCollection"):
            s = _line_segments(g)
            out += list(s)
    return np.array(out, dtype=float).reshape(-1, 2, 2)


def scene_cells(scene, grid: float = GRID, pieces: bool = True) -> list:
    """The cells of the walkable area (§13). A scene of rectangles: the arrangement of its
    passages' edges (rectangles), with ``pieces`` merged into the pieces of the passages
    (each arrangement cell to the first passage holding it; a passage's cells, connected,
    one cell: fewer cut lines on the way). A floor plan: a square grid of ``grid`` m
    clipped to the floor (its parts)."""
    from shapely import geometry as g
    from shapely.ops import unary_union
    if scene.floor is None:
        xs = np.unique([v for r in scene.passages for v in (r.x0, r.x1)])
        ys = np.unique([v for r in scene.passages for v in (r.y0, r.y1)])
        cells, owner = [], []
        for i in range(len(xs) - 1):
            for j in range(len(ys) - 1):
                c = np.array([[0.5 * (xs[i] + xs[i + 1]), 0.5 * (ys[j] + ys[j + 1])]])
                held = [k for k, r in enumerate(scene.passages) if r.contains(c)[0]]
                if held:
                    cells.append(g.box(xs[i], ys[j], xs[i + 1], ys[j + 1]))
                    owner.append(held[0])
        if not pieces:
            return cells
        out = []
        for k in sorted(set(owner)):
            u = unary_union([c for c, o in zip(cells, owner) if o == k])
            out += fp.parts_of(u)
        return out
    floor = fp.polygon(scene.floor.shape)
    grid = max(grid, math.sqrt(floor.area / MAX_GRID_CELLS))   # a large floor: coarser cells
    x0, y0, x1, y1 = floor.bounds
    cells = []
    for x in np.arange(x0, x1, grid):
        for y in np.arange(y0, y1, grid):
            piece = floor.intersection(g.box(x, y, min(x + grid, x1), min(y + grid, y1)))
            if piece.is_empty:
                continue
            cells += [p for p in fp.parts_of(piece) if p.area > 1e-6]
    return cells


def cell_graph(scene, grid: float = GRID, pieces: bool = True) -> CellGraph:
    """Cells (:func:`scene_cells`), interfaces (shared boundary pieces of positive length)
    and exit cells (§13)."""
    cells = scene_cells(scene, grid, pieces)
    bb = np.array([c.bounds for c in cells])
    iface, widths, pairs = [], [], []
    G = nx.MultiGraph()
    G.add_nodes_from(range(len(cells)))
    for a in range(len(cells)):
        near = np.flatnonzero((bb[:, 0] <= bb[a, 2] + _TOL) & (bb[:, 2] >= bb[a, 0] - _TOL)
                              & (bb[:, 1] <= bb[a, 3] + _TOL) & (bb[:, 3] >= bb[a, 1] - _TOL))
        for b in near[near > a].tolist():
            shared = cells[a].intersection(cells[b])
            S = _line_segments(shared)
            w = float(np.hypot(*(S[:, 1] - S[:, 0]).T).sum()) if len(S) else 0.0
            if w > 1e-6:
                G.add_edge(a, b, key=len(iface), width=w)
                iface.append(S)
                widths.append(w)
                pairs.append((a, b))
    exit_cells = []
    for e in scene.exits:
        line = _line(np.array(fp.exit_segment(e)))
        band = line.buffer(1e-7)
        # every cell whose boundary holds a piece of the exit line (an exit may span several)
        touch = [k for k, c in enumerate(cells)
                 if c.distance(line) < 1e-6 and c.boundary.intersection(band).length > 1e-6]
        if not touch:
            touch = [int(np.argmin([c.distance(line) for c in cells]))]
        exit_cells.append(touch)
    return CellGraph(cells, iface, np.array(widths), np.array(pairs, dtype=int).reshape(-1, 2), exit_cells, G)


def _point(xy):
    from shapely import geometry as g
    return g.Point(float(xy[0]), float(xy[1]))


def _line(seg):
    from shapely import geometry as g
    return g.LineString([tuple(seg[0]), tuple(seg[1])])


def locate(cg: CellGraph, xy: np.ndarray) -> np.ndarray:
    """(N,) the cell of each point (on a cut line: the first; outside every cell: the nearest)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    out = np.full(len(xy), -1, dtype=int)
    bb = np.array([c.bounds for c in cg.cells])
    for k, c in enumerate(cg.cells):
        m = (out < 0) & (xy[:, 0] >= bb[k, 0] - _TOL) & (xy[:, 0] <= bb[k, 2] + _TOL) \
            & (xy[:, 1] >= bb[k, 1] - _TOL) & (xy[:, 1] <= bb[k, 3] + _TOL)
        (x0, y0, x1, y1) = bb[k]
        if abs(c.area - (x1 - x0) * (y1 - y0)) < 1e-9:     # a rectangle: its box is the cell
            out[m] = k
            continue
        from shapely.prepared import prep
        pc = prep(c.buffer(1e-9))
        for i in np.flatnonzero(m).tolist():
            if pc.contains(_point(xy[i])):
                out[i] = k
    for i in np.flatnonzero(out < 0).tolist():
        out[i] = int(np.argmin([c.distance(_point(xy[i])) for c in cg.cells]))
    return out


@dataclass(frozen=True)
class NetworkBound:
    """The network bound's answer (§13): no run finishes before ``completion_s``."""

    completion_s: float
    feasible_s: float
    cells: int
    interfaces: int
    nodes: int
    arcs: int
    step_s: float
    solves: int
    solve_s: float
    build_s: float
    internal_flow: float = INTERNAL_FLOW
    exit_flows: np.ndarray | None = None   # (E,) evacuees per exit in the flow at feasible_s
    cpu_s: float = 0.0
    limited: int = 0      # interfaces with a capacity in the winning network
    expansion: tuple | None = field(default=None, repr=False, compare=False)   # (_Expansion, limited set)
    left_out: int = 0     # evacuees in cells joined to no exit (left out: a relaxation)

    def summary(self) -> dict:
        """run.json's ``bound.network`` (JSON-ready)."""
        return {"completion_s": self.completion_s, "feasible_s": self.feasible_s, "cells": self.cells,
                "interfaces": self.interfaces, "nodes": self.nodes, "arcs": self.arcs,
                "step_s": self.step_s, "solves": self.solves, "solve_s": self.solve_s,
                "build_s": self.build_s, "cpu_s": self.cpu_s, "limited": self.limited,
                "left_out": self.left_out,
                "internal_flow": self.internal_flow,
                "internal_flow_unit": "1/(m s)",
                "internal_flow_source": "max(Liao et al. 2014 2.76 /(m s), results/capacity.md)"}


class _Expansion:
    """The time-expanded network (§13) of one start state: the transit lengths and start
    groups (computed once), the limited interfaces (:meth:`limit`), the network at a
    horizon (:meth:`solve`)."""

    def __init__(self, scene, cg: CellGraph, xy0, v0, dt, step, internal_flow, blocks=True, vmax=None):
        self.cg, self.step = cg, step
        n = len(xy0)
        self.n = n
        E = len(scene.exits)
        self.E = E
        D = cg.n_dir
        self.w = np.repeat(cg.iface_w, 2)
        self.c = internal_flow * self.w                        # per directed interface, 1/s
        self.ce = np.array([SPECIFIC_FLOW * e.width for e in scene.exits])
        self.be = np.array([max(1.0, BURST_PER_M * e.width) for e in scene.exits])
        self.wins = exit_windows(scene, slack=2 * dt)
        vfast = SPEED_FACTOR * float(np.max(v0) if vmax is None else vmax) if n else 1.0
        # transit arcs: directed d -> directed d' (d' leaves the cell d enters, not back)
        out_of = [[] for _ in cg.cells]
        for d in range(D):
            out_of[cg.dir_from(d)].append(d)
        exits_of = [[] for _ in cg.cells]
        for e, cs in enumerate(cg.exit_cells):
            for k in cs:
                exits_of[k].append(e)
        seg_e = [np.array(fp.exit_segment(e)).reshape(1, 2, 2) for e in scene.exits]
        src, dst, ln, xsrc, xdst, xln = [], [], [], [], [], []
        for d in range(D):
            cell = cg.dir_to(d)
            S = cg.iface[d // 2]
            for d2 in out_of[cell]:
                if d2 // 2 != d // 2:
                    src.append(d), dst.append(d2), ln.append(_segs_dist(S, cg.iface[d2 // 2]) / vfast)
            for e in exits_of[cell]:
                xsrc.append(d), xdst.append(e), xln.append(_segs_dist(S, seg_e[e]) / vfast)
        self.tr = (np.array(src, dtype=np.int64), np.array(dst, dtype=np.int64), np.array(ln))
        self.tx = (np.array(xsrc, dtype=np.int64), np.array(xdst, dtype=np.int64), np.array(xln))
        self._start_groups(scene, xy0, v0, out_of, exits_of)
        # blocks (§12): an interface lying wholly in a block is closed from its time (+ the credit)
        self.block_at = np.full(D, np.inf)
        if blocks:
            for b in scene.blocks:
                r = b.rect
                for i, S in enumerate(cg.iface):
                    P = S.reshape(-1, 2)
                    if ((P[:, 0] >= r.x0 - _TOL) & (P[:, 0] <= r.x1 + _TOL)
                            & (P[:, 1] >= r.y0 - _TOL) & (P[:, 1] <= r.y1 + _TOL)).all():
                        self.block_at[2 * i:2 * i + 2] = np.minimum(self.block_at[2 * i:2 * i + 2], b.at + 2 * dt)
        self.limit(None)

    def _start_groups(self, scene, xy0, v0, out_of, exits_of):
        """Evacuees grouped by start cell and their first arrival steps at its interfaces
        and exits (straight line at their own SPEED_FACTOR v0, rounded down to the step)."""
        cg, step = self.cg, self.step
        cell0 = locate(cg, xy0)
        # a start cell the cell graph does not join to any exit (a piece of a clipped grid
        # touching the rest only at a point): its evacuees are left out, which only relaxes
        sinks = {k for cs in cg.exit_cells for k in cs}
        linked = {k for comp in nx.connected_components(cg.graph) if comp & sinks for k in comp}
        keep = np.isin(cell0, sorted(linked))
        self.left_out = int((~keep).sum())
        cell0 = np.where(keep, cell0, -1)
        v = SPEED_FACTOR * np.asarray(v0, dtype=float)
        self.groups = []
        self.member = np.full(len(xy0), -1, dtype=np.int64)   # each evacuee's start group
        for k in np.unique(cell0[cell0 >= 0]).tolist():
            idx = np.flatnonzero(cell0 == k)
            cols = [np.floor(_seg_dist(cg.iface[d // 2], xy0[idx]) / v[idx] / step) for d in out_of[k]]
            cols += [np.floor(segment_distance(xy0[idx], scene.exits[e]) / v[idx] / step) for e in exits_of[k]]
            tgt = [("d", d) for d in out_of[k]] + [("x", e) for e in exits_of[k]]
            if not cols:
                continue
            M = np.column_stack(cols).astype(np.int64)
            rows, inv, cnt = np.unique(M, axis=0, return_inverse=True, return_counts=True)
            self.member[idx] = len(self.groups) + inv.reshape(-1)
            self.groups += [(int(c), list(zip(tgt, r.tolist()))) for r, c in zip(rows, cnt)]
        # the same as arrays: (group, is exit, target, step) per start arc
        arcs = [(g, kind == "x", j, st) for g, (_, tg) in enumerate(self.groups) for (kind, j), st in tg]
        a = np.array(arcs, dtype=np.int64).reshape(-1, 4)
        self.g_arc = a
        self.g_cnt = np.array([c for c, _ in self.groups], dtype=np.int64)

    def limit(self, limited):
        """Give the interfaces ``limited`` (I,) bool a capacity (None: all); the others only
        a transit, no credit."""
        D = self.cg.n_dir
        self.limited = np.ones(D, dtype=bool) if limited is None else np.repeat(np.asarray(limited, dtype=bool), 2)
        self.delta = np.where(self.limited, np.maximum(1.0, BURST_PER_M * self.w) / self.c, 0.0)   # b/c, s
        s_, t_, L = self.tr
        self.tr_off = np.floor((L - self.delta[s_]) / self.step).astype(np.int64)
        s_, t_, L = self.tx
        self.tx_off = np.floor((L - self.delta[s_]) / self.step).astype(np.int64)
        return self

    def solve(self, T: float, want_flow: bool = False, least_time: bool = False):
        """Whether everyone can be out by T; (feasible, nodes, arcs, per-exit flow). ``least_time``
        (with ``want_flow``): the flow kept is, of all flows carrying everyone by T, one of least
        total exit time (:func:`least_time_flow`), not the maximum flow's arbitrary one."""
        step, n, E = self.step, self.n, self.E
        D = self.cg.n_dir
        KT = int(math.floor(T / step + 1e-9))                       # last exit step
        KI = int(math.floor((T + float(self.delta.max(initial=0.0))) / step + 1e-9))   # last interface step
        K1 = KI + 1
        SRC, SNK = 0, 1
        G0 = 2
        P0 = G0 + len(self.groups)
        Q0 = P0 + D * K1
        X0 = Q0 + D * K1
        nn = X0 + E * K1
        R, C, U = [], [], []
        k = np.arange(K1)
        big = n + 1
        # groups: the source, then each group's first arrivals
        G = len(self.groups)
        R.append(np.zeros(G, dtype=np.int64)), C.append(G0 + np.arange(G)), U.append(self.g_cnt)
        g_, isx, j_, st = self.g_arc.T
        ok_d = (isx == 0) & (st <= KI)
        ok_d[ok_d] = self.block_at[j_[ok_d]] > st[ok_d] * step
        ok_x = (isx == 1) & (st <= KT)
        R.append(G0 + g_[ok_d]), C.append(P0 + j_[ok_d] * K1 + st[ok_d]), U.append(self.g_cnt[g_[ok_d]])
        R.append(G0 + g_[ok_x]), C.append(X0 + j_[ok_x] * K1 + st[ok_x]), U.append(self.g_cnt[g_[ok_x]])
        # waiting before an interface, and the server's ticks j/c
        dd = np.repeat(np.arange(D), K1)
        kk = np.tile(k, D)
        hold = kk < KI
        R.append(P0 + dd[hold] * K1 + kk[hold]), C.append(P0 + dd[hold] * K1 + kk[hold] + 1)
        U.append(np.full(int(hold.sum()), big))
        ticks = np.ceil(self.c[dd] * (kk + 1) * step - 1e-9) - np.ceil(self.c[dd] * kk * step - 1e-9)
        ticks = np.where(self.limited[dd], ticks, big)
        ok = (ticks > 0) & (kk * step < self.block_at[dd] + self.delta[dd])
        R.append(P0 + dd[ok] * K1 + kk[ok]), C.append(Q0 + dd[ok] * K1 + kk[ok]), U.append(ticks[ok])
        # transit: post(d, k) -> pre(d', max(0, k + off))
        for (s_, t_, _), o_, last, base in ((self.tr, self.tr_off, KI, P0), (self.tx, self.tx_off, KT, X0)):
            if len(s_):
                S = np.repeat(s_, K1)
                Tt = np.repeat(t_, K1)
                kk2 = np.tile(k, len(s_))
                tgt = np.maximum(0, kk2 + np.repeat(o_, K1))
                m = tgt <= last
                R.append(Q0 + S[m] * K1 + kk2[m]), C.append(base + Tt[m] * K1 + tgt[m])
                U.append(np.full(int(m.sum()), big))
        # exits: the exit bound's token bucket on the real arrival step (bound.py _Network)
        sink_rows = []
        for e in range(E):
            pts = np.arange(KT + 1) * step
            Sg = np.floor(suffix_capacity(pts, T, self.ce[e], self.be[e], self.wins[e]) + 1e-9).astype(np.int64)
            Sg = np.minimum(np.maximum.accumulate(Sg[::-1])[::-1], n)
            cap = Sg - np.append(Sg[1:], 0)
            nodes = X0 + e * K1 + np.arange(KT + 1)
            R.append(nodes[:-1]), C.append(nodes[1:]), U.append(np.full(KT, big))
            pos = cap > 0
            R.append(nodes[pos]), C.append(np.full(int(pos.sum()), SNK)), U.append(cap[pos])
            sink_rows.append((e, nodes[pos]))
        r = np.concatenate([np.asarray(x, dtype=np.int64) for x in R])
        c = np.concatenate([np.asarray(x, dtype=np.int64) for x in C])
        u = np.concatenate([np.asarray(x, dtype=np.int64) for x in U])
        keep = r != c
        g = csr_matrix((np.minimum(u[keep], big).astype(np.int32), (r[keep], c[keep])), shape=(nn, nn))
        g.sum_duplicates()
        res = maximum_flow(g, SRC, SNK, method="dinic")
        feasible = res.flow_value >= n - self.left_out
        per_exit = None
        if want_flow:
            f = res.flow.tocsr()
            if least_time and feasible:
                lt = least_time_flow(g, SRC, SNK, int(res.flow_value), X0, K1, step)
                f = f if lt is None else lt
            per_exit = np.array([int(f[rows, SNK].sum()) if len(rows) else 0 for _, rows in sink_rows])
            self.last = (f, G0, X0, K1, SNK)
        return feasible, nn, int(g.nnz), per_exit

    def group_exits(self) -> np.ndarray:
        """(groups, E) evacuees of each start group per exit in the last flow solved with
        ``want_flow`` (a decomposition of the flow into paths from each group to the sink)."""
        f, G0, X0, K1, SNK = self.last
        f = f.tocsr()
        f.data[f.data < 0] = 0
        f.eliminate_zeros()
        rest = {}
        for r in range(f.shape[0]):
            a, b = f.indptr[r], f.indptr[r + 1]
            if b > a:
                rest[r] = dict(zip(f.indices[a:b].tolist(), f.data[a:b].tolist()))
        out = np.zeros((len(self.groups), self.E), dtype=np.int64)
        for gi in range(len(self.groups)):
            while rest.get(G0 + gi):
                path, seen, node = [G0 + gi], {G0 + gi}, G0 + gi
                while node != SNK:          # depth first along positive flow, never twice through a node
                    nxt = next((v for v, x in rest.get(node, {}).items() if x > 0 and v not in seen), None)
                    if nxt is None:         # a dead end (a cycle's remains): drop that arc
                        if len(path) == 1:
                            rest[node] = {}
                            break
                        prev = path[-2]
                        rest[prev].pop(node, None)
                        path.pop()
                        node = prev
                        continue
                    path.append(nxt), seen.add(nxt)
                    node = nxt
                if node != SNK:
                    break
                amt = min(rest[u][v] for u, v in zip(path[:-1], path[1:]))
                for u, v in zip(path[:-1], path[1:]):
                    rest[u][v] -= amt
                e = (path[-2] - X0) // K1
                out[gi, e] += amt
        return out


def least_time_flow(g, src: int, snk: int, value: int, x0: int, k1: int, step: float):
    """A flow of ``value`` from ``src`` to ``snk`` in the capacity graph ``g`` (CSR) of least
    total exit time: the arcs into the sink from exit node (e, k) (node x0 + e k1 + k) cost
    k step, every other arc a tiny cost per step of the path (its length, so no loops); a
    linear program (scipy's HiGHS), whose vertex solutions of a network matrix are whole
    numbers. Returns the flow as a CSR matrix like maximum_flow's, or None if it fails or takes
    longer than LEAST_TIME_LIMIT_S (the supermarket scene's network: over 4 min; the caller then
    keeps the maximum flow)."""
    from scipy.optimize import linprog
    from scipy.sparse import coo_matrix
    a = g.tocoo()
    r, c, u = a.row, a.col, a.data.astype(float)
    m, nn = len(r), g.shape[0]
    cost = np.full(m, 1e-4)
    into = c == snk
    cost[into] = ((r[into] - x0) % k1) * step + 1e-4
    inner = np.flatnonzero(~np.isin(np.arange(nn), (src, snk)))
    row_of = np.full(nn, -1)
    row_of[inner] = np.arange(len(inner))
    rows = np.concatenate([row_of[c], row_of[r]])
    cols = np.concatenate([np.arange(m), np.arange(m)])
    vals = np.concatenate([np.ones(m), -np.ones(m)])
    ok = rows >= 0
    A = coo_matrix((vals[ok], (rows[ok], cols[ok])), shape=(len(inner) + 1, m)).tocsr()
    last = coo_matrix((np.ones(int(into.sum())), (np.zeros(int(into.sum()), dtype=int), np.flatnonzero(into))),
                      shape=(1, m)).tocsr()
    from scipy.sparse import vstack
    A = vstack([A[:len(inner)], last]).tocsr()
    b = np.zeros(len(inner) + 1)
    b[-1] = value
    res = linprog(cost, A_eq=A, b_eq=b, bounds=np.column_stack([np.zeros(m), u]), method="highs",
                  options={"time_limit": LEAST_TIME_LIMIT_S})
    if res.status != 0:
        return None
    x = np.rint(res.x)
    pos = x > 0
    return csr_matrix((x[pos], (r[pos], c[pos])), shape=g.shape)


def _search(ex: _Expansion, lo: float, hi: float, resolution: float) -> tuple[float, float, int]:
    """Smallest feasible horizon of ``ex`` between lo (infeasible or 0) and hi (feasible),
    to ``resolution``: (lower end, upper end, solves)."""
    return bisect_horizon(lambda T: ex.solve(T)[0], lo, hi, resolution)


def candidate_sets(cg: CellGraph, most: int = 3) -> list[np.ndarray]:
    """The sets of interfaces given a capacity (§13): those no wider than each of the
    ``most`` - 1 narrowest widths, and all of them. Every set gives a true bound (leaving
    an interface unlimited only relaxes); fewer limited interfaces, fewer credits."""
    w = np.round(cg.iface_w, 6)
    levels = np.unique(w)
    if not len(levels):
        return [np.zeros(0, dtype=bool)]
    picks = list(levels[:most - 1]) + [levels[-1]]
    return [w <= x for x in sorted(set(picks))]


def network_bound(scene, xy0, v0, dt: float = 0.01, step: float = STEP, grid: float = GRID,
                  internal_flow: float = INTERNAL_FLOW, hint: float | None = None,
                  resolution: float = RESOLUTION, sets: int = 3) -> NetworkBound:
    """Lower bound (s) on the completion time of any run from start positions ``xy0`` and
    free speeds ``v0`` (§13, network bound): for each decomposition into cells (a scene of
    rectangles: its passages' pieces, and the finer arrangement; a floor plan: its grid)
    and each candidate set of limited interfaces (:func:`candidate_sets`), the smallest
    horizon T whose time-expanded network (:class:`_Expansion`) carries everyone (binary
    search on T to ``resolution`` s); the largest of them, each a true bound. ``hint``: a
    first guess (e.g. the exit bound). The size reported is the winning network's."""
    t0, c0 = time.perf_counter(), time.process_time()
    xy0 = np.asarray(xy0, dtype=float).reshape(-1, 2)
    v0 = np.asarray(v0, dtype=float).reshape(-1)
    n = len(xy0)
    graphs = [cell_graph(scene, grid, pieces=True)] + ([cell_graph(scene, grid, pieces=False)]
                                                       if scene.floor is None else [])
    build = time.perf_counter() - t0
    if n == 0:
        cg = graphs[0]
        return NetworkBound(0.0, 0.0, len(cg.cells), len(cg.iface), 0, 0, step, 0, 0.0, build, internal_flow)
    best = None        # (lo, hi, expansion, limited, cell graph)
    solves = 0
    for cg in graphs:
        tb = time.perf_counter()
        base = _Expansion(scene, cg, xy0, v0, dt, step, internal_flow)
        build += time.perf_counter() - tb
        for limited in candidate_sets(cg, sets):
            ex = base.limit(limited)
            if best is not None:
                solves += 1
                if ex.solve(best[1])[0]:     # no better than the best so far: its exact value is not needed
                    continue
                lo, hi = best[1], 2 * best[1]
            else:
                lo, hi = 0.0, max(float(hint or 0.0), 1.0)
            while True:
                solves += 1
                if ex.solve(hi)[0]:
                    break
                lo, hi = hi, 2 * hi
                if hi > 1e5:
                    raise ValueError("the network bound found no feasible horizon (a cell without a way out?)")
            lo2, hi2, k = _search(ex, lo, hi, resolution)
            solves += k
            if best is None or lo2 > best[0]:
                best = (lo2, hi2, base, limited, cg)
    lo, hi, base, limited, cg = best
    solves += 1
    _, nodes, arcs, per_exit = base.limit(limited).solve(hi, want_flow=True)
    return NetworkBound(lo, hi, len(cg.cells), len(cg.iface), nodes, arcs, step, solves,
                        time.perf_counter() - t0 - build, build, internal_flow, per_exit,
                        cpu_s=time.process_time() - c0, limited=int(np.sum(limited)), expansion=(base, limited),
                        left_out=base.left_out)


def start_hash(scene, xy0, v0) -> str:
    """A key of a scene's content and start state (for caching the bound)."""
    h = hashlib.sha256(repr(scene.to_dict()).encode())
    h.update(np.ascontiguousarray(xy0, dtype=float).tobytes())
    h.update(np.ascontiguousarray(v0, dtype=float).tobytes())
    return h.hexdigest()[:16]


def run_bound(scene, xy0, v0, exit_bound, dt: float = 0.01) -> tuple[float, dict]:
    """run.json's ``completion_bound_s`` and ``bound`` (§13): the larger of the exit bound
    (``exit_bound``, bound.py ``completion_bound``) and the network bound, both recorded
    (``exits_s``, ``network_s``; ``network``: the graph's size and solve time). A scene the
    network cannot be built for keeps the exit bound (``network_error`` says why)."""
    summary = exit_bound.summary()
    exits_s = float(exit_bound.completion_s)
    if scene.floor_plan:   # its grid's cells are not checked yet (docs/model.md §13): the exit bound alone
        summary.update(exits_s=exits_s, network_s=None,
                       network_error="floor plans: the network bound's grid is not validated yet")
        return exits_s, summary
    try:
        nb = network_bound(scene, xy0, v0, dt=dt, hint=exits_s)
    except (ValueError, AttributeError, TypeError, IndexError) as exc:   # shapely's odd geometry
        summary.update(exits_s=exits_s, network_s=None, network_error=f"{type(exc).__name__}: {exc}")
        return exits_s, summary
    best = max(exits_s, nb.completion_s)
    summary.update(completion_s=best, exits_s=exits_s, network_s=nb.completion_s, network=nb.summary())
    return best, summary


def exit_plan(scene, xy0, v0, dt: float = 0.01, least_time: bool = True, **kw) -> np.ndarray:
    """(N,) the exit index each evacuee takes in the network bound's flow (§13, "the plan of
    the bound"): the flow of the winning network at its feasible horizon, decomposed into
    paths per start group, the group's evacuees given those paths' exits in index order
    (-1: none, which a feasible flow never leaves). ``least_time`` (default): of the flows
    carrying everyone by that horizon, one of least total exit time (:func:`least_time_flow`);
    else the maximum flow's own, one of many and often a poor plan to walk. For the oracle O
    to follow the flow's exit assignment, as ZET simulates its flows' plans."""
    xy0 = np.asarray(xy0, dtype=float).reshape(-1, 2)
    v0 = np.asarray(v0, dtype=float).reshape(-1)
    nb = network_bound(scene, xy0, v0, dt=dt, **kw)
    ex, limited = nb.expansion
    ex.limit(limited).solve(nb.feasible_s, want_flow=True, least_time=least_time)
    per = ex.group_exits()
    plan = np.full(len(xy0), -1, dtype=int)
    for gi in range(len(ex.groups)):
        who = np.flatnonzero(ex.member == gi)
        exits = np.repeat(np.arange(ex.E), per[gi])[:len(who)]
        plan[who[:len(exits)]] = exits
    return plan
