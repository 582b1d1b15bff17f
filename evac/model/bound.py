"""A proven lower bound on the completion time and the mean exit time (docs/model.md §13).

Three relaxations of a run, each in the bound's favour:

* **walking**: evacuee i cannot cross exit e's line before
  a_ie = t0 + d_ie / (SPEED_FACTOR v0_i), with d_ie a lower bound on its walking
  distance (the navigation field corrected for its discretisation, never less than the
  straight line to the exit segment; blocks only lengthen paths and are left out);
* **exits**: exit e, of width w, passes at most n(s, t) <= b_e + c_e |open ∩ [s, t]|
  evacuees in any interval [s, t], with c_e = SPECIFIC_FLOW w and b_e = max(1,
  BURST_PER_M w) per open window (a token bucket: the first passes on arrival, the rest
  at the flow c_e), the envelope of every bottleneck run measured by ``./run.sh capacity``
  (results/capacity.md);
* **assignment**: each evacuee goes to the exit that suits the bound best, chosen jointly
  (:func:`min_makespan`: binary search on T with a maximum flow; :func:`mean_bound`: a
  linear program on a time-expanded network).

Pure numpy/scipy, layer "model".
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse import coo_matrix, csr_matrix
from scipy.sparse.csgraph import maximum_flow

# The model's measured exit envelope (results/capacity.md, ./run.sh capacity; default
# model, dt = 0.01 s). tests/test_bound.py checks them against results/capacity.json.
SPECIFIC_FLOW = 2.3419      # 1/(m s): the largest steady flow per metre of exit width of any run
BURST_PER_M = 4.5577        # evacuees per metre of width: the largest token-bucket depth b(J w)/w
# Allowed ratio of the speed averaged over a whole walk to the free speed v0: pushing from
# behind carries evacuees above v0 (docs/model.md §3, §13). Largest measured ratio of the
# free walk d/v0 to the actual exit time: 1.011 (corridor seed 9, a 0.81 m/s evacuee pushed
# 3.9 m straight to exit 2); 10 % on top. tests/test_bound.py checks every evacuee.
SPEED_FACTOR = 1.1
STENCIL_ERROR = 0.0075   # the 48-neighbour stencil overestimates lengths by at most 0.75 % (§5)
NAV_SLACK_SPACINGS = 2.0  # interpolation and source error of a field lookup, in grid spacings
NAV_SLACK_M = 0.05       # m: a disc pressed into a wall can cut a corner by its overlap
RESOLUTION = 0.01        # s: the binary search's final bracket
MEAN_STEP = 0.05         # s: the time bucket of the mean bound's linear program


def exit_capacity(width_m: float, model=None) -> float:
    """c = SPECIFIC_FLOW w, evacuees per second through an exit of width w (§13; the
    envelope measured for the default model, results/capacity.md)."""
    return SPECIFIC_FLOW * float(width_m)


def exit_burst(width_m: float, model=None) -> float:
    """b = max(1, BURST_PER_M w): evacuees an exit may pass at once beyond its flow (§13)."""
    return max(1.0, BURST_PER_M * float(width_m))


def segment_distance(xy: np.ndarray, exit) -> np.ndarray:
    """(N,) straight-line distance from points to an exit's line segment (§6)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    t = np.array(exit.tangent)
    d = xy - np.array([exit.x, exit.y])
    along = np.clip(d @ t, -0.5 * exit.width, 0.5 * exit.width)
    return np.hypot(d[:, 0] - along * t[0], d[:, 1] - along * t[1])


def walk_lower_bound(scene, xy, nav) -> np.ndarray:
    """(N, E) lower bound on the walking distance (m) from ``xy`` to each exit line (§13):
    the field's distance shrunk by the stencil error, less NAV_SLACK_SPACINGS spacings and
    NAV_SLACK_M, never below the straight line to the segment (also where the field is
    beyond its reach)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    eu = np.column_stack([segment_distance(xy, e) for e in scene.exits]) if len(xy) else \
        np.zeros((0, len(scene.exits)))
    if nav is None or not len(xy):
        return eu
    d = nav.distance(xy)
    d = np.where(np.isfinite(d) & (d < 1e8), d / (1 + STENCIL_ERROR)
                 - NAV_SLACK_SPACINGS * nav.spacing - NAV_SLACK_M, 0.0)
    return np.maximum(d, eu)


def arrival_times(scene, xy0, v0, nav, t0: float = 0.0) -> np.ndarray:
    """(N, E) s: lower bound on when evacuee i can reach exit e's line, t0 + its free walk
    d_ie / (SPEED_FACTOR v0_i) (§13); inf never (no speed)."""
    d = walk_lower_bound(scene, xy0, nav)
    v = SPEED_FACTOR * np.asarray(v0, dtype=float).reshape(-1, 1)
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(v > 0, d / v, np.inf)
    return t0 + a


def exit_windows(scene, slack: float = 0.0) -> list[list[tuple[float, float]]]:
    """Per exit, the time intervals (s) it is open (§12): closed at the start by
    ``open = false``, closed and opened by ``at`` events. Relaxed in the bound's favour:
    each window grows by ``slack`` on both sides (an event fires within dt/2 of its time
    and a closing exit can still be crossed one step later), and an exit driven by
    ``after_evacuated`` events counts as open all the time."""
    out = []
    for e in scene.exits:
        evs = [ev for ev in scene.events if ev.exit == e.name]
        if any(ev.at is None for ev in evs):
            out.append([(0.0, math.inf)])
            continue
        wins, start = [], (None if e.name in scene.closed_at_start else 0.0)
        for ev in evs:
            if ev.action == "close" and start is not None:
                wins.append((start, ev.at + slack))
                start = None
            elif ev.action == "open" and start is None:
                start = max(0.0, ev.at - slack)
        if start is not None:
            wins.append((start, math.inf))
        out.append(wins)
    return out


def earliest_pass(arrival: np.ndarray, windows) -> np.ndarray:
    """(N, E) the earliest time >= arrival at which exit e is open (inf: never)."""
    p = np.full(arrival.shape, np.inf)
    for e, wins in enumerate(windows):
        a = arrival[:, e]
        for u, v in sorted(wins, reverse=True):   # the earliest window wins (written last)
            ok = a <= v
            p[ok, e] = np.maximum(a[ok], u)
    return p


def suffix_capacity(s: np.ndarray, T: float, c: float, b: float, wins) -> np.ndarray:
    """G(s, T) = sum over open windows [u, v] meeting [s, T] of b + c |[s, T] ∩ [u, v]|."""
    g = np.zeros(len(s))
    for u, v in wins:
        lo, hi = np.maximum(s, u), min(T, v)
        meet = lo <= hi
        g += np.where(meet, b + c * np.maximum(hi - lo, 0.0), 0.0)
    return g


@dataclass(frozen=True)
class Makespan:
    """The min-makespan relaxation's answer (§13): no schedule of the relaxation finishes
    before ``completion_s`` (so no run does); ``assignment`` (N,) exit per evacuee is a
    schedule of the relaxation finishing by ``feasible_s`` <= completion_s + resolution."""

    completion_s: float
    assignment: np.ndarray
    feasible_s: float = math.nan
    solves: int = 0
    solve_s: float = 0.0


class _Network:
    """Time-expanded network of the makespan relaxation at a given T (§13): source ->
    evacuee (1) -> (exit, its arrival point) -> next arrival point of that exit (waiting,
    unbounded) ... and (exit, point k) -> sink with floor(G(p_k)) - floor(G(p_k+1)), so
    that the evacuees arriving at or after p_k pass at most floor(G(p_k, T))."""

    def __init__(self, arrival, capacity, burst, windows, fixed, resolution):
        self.n, self.E = arrival.shape
        # arrival points rounded down to the resolution (in the bound's favour)
        self.a = np.floor(arrival / resolution) * resolution
        self.p = earliest_pass(arrival, windows)
        self.c, self.b, self.windows = capacity, burst, windows
        allowed = np.isfinite(self.p)
        if fixed is not None:
            fx = np.asarray(fixed) >= 0
            allowed[fx] = False
            allowed[np.flatnonzero(fx), np.asarray(fixed)[fx]] = np.isfinite(
                self.p[np.flatnonzero(fx), np.asarray(fixed)[fx]])
        self.allowed = allowed

    def solve(self, T: float, want_flow: bool = False):
        n, E = self.n, self.E
        ok = self.allowed & (self.p <= T)
        if not ok.any(axis=1).all():
            return False, None
        rows, cols, caps = [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)], [np.zeros(0, dtype=np.int64)]
        SRC, SNK = 0, 1
        ev = 2 + np.arange(n)
        rows.append(np.full(n, SRC)), cols.append(ev), caps.append(np.ones(n, dtype=np.int64))
        base = 2 + n
        edge_i, edge_e, edge_node = [], [], []
        for e in range(E):
            i = np.flatnonzero(ok[:, e])
            if not len(i):
                continue
            pts, inv = np.unique(self.a[i, e], return_inverse=True)
            m = len(pts)
            S = np.floor(suffix_capacity(pts, T, self.c[e], self.b[e], self.windows[e]) + 1e-9).astype(np.int64)
            S = np.minimum(np.maximum.accumulate(S[::-1])[::-1], n)   # non-increasing in s
            sink_cap = S - np.append(S[1:], 0)
            nodes = base + np.arange(m)
            rows.append(ev[i]), cols.append(nodes[inv]), caps.append(np.ones(len(i), dtype=np.int64))
            edge_i.append(i), edge_e.append(np.full(len(i), e)), edge_node.append(nodes[inv])
            if m > 1:
                rows.append(nodes[:-1]), cols.append(nodes[1:]), caps.append(np.full(m - 1, n, dtype=np.int64))
            pos = sink_cap > 0
            rows.append(nodes[pos]), cols.append(np.full(int(pos.sum()), SNK)), caps.append(sink_cap[pos])
            base += m
        r, c_, k = np.concatenate(rows), np.concatenate(cols), np.concatenate(caps)
        g = csr_matrix((k.astype(np.int32), (r, c_)), shape=(base, base))
        res = maximum_flow(g, SRC, SNK, method="dinic")
        feasible = res.flow_value >= n
        if not (feasible and want_flow):
            return feasible, None
        f = res.flow.tocsr()
        ei, ee, en = np.concatenate(edge_i), np.concatenate(edge_e), np.concatenate(edge_node)
        used = np.asarray(f[ev[ei], en]).ravel() > 0
        assign = np.full(n, -1, dtype=int)
        assign[ei[used]] = ee[used]
        return feasible, assign


def pooled_makespan(earliest: np.ndarray, capacity, burst) -> float:
    """A quick lower bound on the makespan: all exits pooled into one of capacity sum c_e
    and burst sum b_e, each evacuee at its earliest pass anywhere (``earliest`` (N,)): the
    evacuees arriving at or after s need T >= s + (their number - B) / C."""
    C, Bt = float(np.sum(capacity)), float(np.sum(burst))
    q = np.sort(earliest)[::-1]                 # latest first
    k = np.arange(1, len(q) + 1)               # evacuees arriving at or after q[k-1]
    return float(np.max(q + np.maximum(k - Bt, 0.0) / C)) if C > 0 else math.inf


def greedy_makespan(p: np.ndarray, allowed: np.ndarray, capacity, burst) -> float:
    """An upper bracket for the binary search: evacuees in order of their earliest pass,
    each to the exit where it would pass first behind those already sent (token bucket
    of rate c_e and depth b_e, ignoring closures after the first pass; checked by the
    flow afterwards)."""
    n, E = p.shape
    P = np.where(allowed, p, np.inf)
    order = np.argsort(P.min(axis=1), kind="stable")
    level = np.asarray(burst, dtype=float).copy()
    t_last = np.full(E, -np.inf)
    c = np.asarray(capacity, dtype=float)
    worst = 0.0
    with np.errstate(invalid="ignore", divide="ignore"):
        for i in order.tolist():
            t0 = np.maximum(P[i], t_last)
            lev = np.minimum(np.asarray(burst), level + c * np.where(np.isfinite(t_last), t0 - t_last, np.inf))
            t = np.where(lev >= 1.0, t0, t0 + (1.0 - lev) / np.where(c > 0, c, np.nan))
            t = np.where(np.isfinite(t), t, np.inf)
            e = int(np.argmin(t))
            dt_ = t[e] - t_last[e] if np.isfinite(t_last[e]) else np.inf
            level[e] = min(burst[e], level[e] + c[e] * dt_) - 1.0
            t_last[e] = t[e]
            worst = max(worst, float(t[e]))
    return worst


def bisect_horizon(feasible, lo: float, hi: float, resolution: float) -> tuple[float, float, int]:
    """Smallest feasible horizon between lo (infeasible) and hi (feasible), to ``resolution``
    (§13): (lower end, upper end, number of ``feasible`` calls)."""
    calls = 0
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        calls += 1
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return lo, hi, calls


def min_makespan(arrival, capacity, windows, fixed=None, resolution: float = RESOLUTION,
                 burst=None) -> Makespan:
    """The smallest T such that every evacuee can pass some exit by T (§13): evacuee i at
    exit e no earlier than arrival[i, e] (absolute times, inf never) and while e is open
    (``windows[e]``, intervals), exit e passing at most burst[e] + capacity[e] |open ∩ [s, T]|
    of those arriving at or after s (``burst`` default 1 per window: the first passes on
    arrival); ``fixed`` (N,) exit index or -1: those evacuees must use that exit.

    Binary search on T with a maximum flow (:class:`_Network`) down to ``resolution`` s:
    ``completion_s`` is the bracket's lower end (T* > completion_s, or T* = completion_s
    when the first lower bound is feasible), ``assignment`` meets ``feasible_s``."""
    t0 = time.perf_counter()
    arrival = np.asarray(arrival, dtype=float)
    n, E = arrival.shape
    capacity = np.asarray(capacity, dtype=float).reshape(E)
    burst = np.ones(E) if burst is None else np.asarray(burst, dtype=float).reshape(E)
    if n == 0:
        return Makespan(0.0, np.zeros(0, dtype=int), 0.0, 0, time.perf_counter() - t0)
    net = _Network(arrival, capacity, burst, windows, fixed, resolution)
    best = np.where(net.allowed, net.p, np.inf).min(axis=1)
    if not np.isfinite(best).all():
        raise ValueError(f"{int((~np.isfinite(best)).sum())} evacuees can reach no open exit")
    lo = float(best.max())
    solves = 1
    ok, assign = net.solve(lo, want_flow=True)
    if ok:
        return Makespan(lo, assign, lo, solves, time.perf_counter() - t0)
    lo = max(lo, pooled_makespan(best, capacity, burst) - resolution)
    hi = max(greedy_makespan(net.p, net.allowed, capacity, burst), lo + resolution)
    step = hi - lo
    while True:
        solves += 1
        if net.solve(hi)[0]:
            break
        lo, hi = hi, hi + 2 * step
        step *= 2
        if hi > 1e7:
            raise ValueError("no feasible schedule found (capacity zero?)")
    lo, hi, k = bisect_horizon(lambda T: net.solve(T)[0], lo, hi, resolution)
    solves += k + 1
    _, assign = net.solve(hi, want_flow=True)
    return Makespan(lo, assign, hi, solves, time.perf_counter() - t0)


def pooled_mean(earliest: np.ndarray, capacity, burst) -> float:
    """A quick lower bound (s) on the mean exit time: all exits pooled into one of capacity
    C = sum c_e and burst B = sum b_e (closures ignored, in the bound's favour), each
    evacuee at its earliest pass anywhere (``earliest`` (N,)), served in that order as
    early as the token bucket (B, C) allows: for identical evacuees this earliest
    schedule minimises every order statistic, so also their sum."""
    q = np.sort(np.asarray(earliest, dtype=float))
    C, Bt = float(np.sum(capacity)), float(np.sum(burst))
    if not len(q):
        return 0.0
    if C <= 0:
        return math.inf
    level, t_prev, total = Bt, -math.inf, 0.0
    for a in q.tolist():
        t = max(a, t_prev)
        lev = min(Bt, level + C * (t - t_prev)) if t_prev > -math.inf else Bt
        if lev < 1.0:
            t += (1.0 - lev) / C
            lev = 1.0
        level, t_prev = lev - 1.0, t
        total += t
    return total / len(q)


def mean_bound(arrival, capacity, windows, horizon: float, fixed=None, step: float = MEAN_STEP,
               burst=None) -> float:
    """Lower bound (s) on the mean exit time (§13): a linear program (HiGHS) on the time
    grid tau_k = tau_0 + k step up to ``horizon``, per exit passings x_k (cost tau_k, the
    bucket's start), queue q_k and token level L_k of the exit's token bucket
    (0 <= L <= b, L_k+1 <= L_k + c |open ∩ bucket k| - x_k, refilled to b where a window
    opens; nothing passes in a closed bucket), the evacuees' arrivals rounded down to
    their bucket, and a last bucket at ``horizon`` without limit; relaxed assignment
    y_ie >= 0, sum_e y_ie = 1. Never above the mean of the free walks' earliest pass."""
    arrival = np.asarray(arrival, dtype=float)
    n, E = arrival.shape
    if n == 0:
        return 0.0
    capacity = np.asarray(capacity, dtype=float).reshape(E)
    burst = np.ones(E) if burst is None else np.asarray(burst, dtype=float).reshape(E)
    p = earliest_pass(arrival, windows)
    allowed = np.isfinite(p)
    if fixed is not None:
        fx = np.asarray(fixed) >= 0
        keep = allowed[np.flatnonzero(fx), np.asarray(fixed)[fx]]
        allowed[fx] = False
        allowed[np.flatnonzero(fx), np.asarray(fixed)[fx]] = keep
    free = float(np.where(allowed, p, np.inf).min(axis=1).mean())
    tau0 = math.floor(float(np.min(p[allowed])) / step) * step
    K = max(1, int(math.ceil((horizon - tau0) / step)))
    tau = tau0 + step * np.arange(K + 1)            # bucket k = [tau_k, tau_k+1), k = K: overflow
    # variables: y (allowed pairs), then per exit: x_0..x_K, q_0..q_K-1, L_0..L_K
    ii, ee = np.nonzero(allowed)
    ny = len(ii)
    per = (K + 1) + K + (K + 1)
    ox = ny + per * np.arange(E)
    oq, oL = ox + K + 1, ox + 2 * K + 1
    nv = ny + per * E
    cost = np.zeros(nv)
    bounds = np.zeros((nv, 2))
    bounds[:, 1] = np.inf
    eq_r, eq_c, eq_v, beq = [], [], [], []
    ub_r, ub_c, ub_v, bub = [], [], [], []
    # each evacuee exactly once
    eq_r.append(ii), eq_c.append(np.arange(ny)), eq_v.append(np.ones(ny))
    beq.append(np.ones(n))
    row = n
    kb = np.minimum(np.floor((p[ii, ee] - tau0) / step + 1e-9).astype(int), K)   # arrival bucket
    uprow = 0
    for e in range(E):
        c, b = capacity[e], burst[e]
        lo_b, hi_b = tau[:-1], tau[1:]
        open_len = np.zeros(K)
        opens = np.zeros(K, dtype=bool)
        for u, v in windows[e]:
            open_len += np.maximum(np.minimum(hi_b, v) - np.maximum(lo_b, u), 0.0)
            opens |= (lo_b <= u) & (u < hi_b) & (u > tau0)
        cost[ox[e]:ox[e] + K + 1] = tau
        # conservation at bucket k: arrivals + q_{k-1} - x_k - q_k = 0 (k = K: no q_K)
        sel = ee == e
        eq_r.append(row + kb[sel]), eq_c.append(np.flatnonzero(sel)), eq_v.append(np.ones(int(sel.sum())))
        k = np.arange(K + 1)
        eq_r.append(row + k), eq_c.append(ox[e] + k), eq_v.append(-np.ones(K + 1))
        k = np.arange(K)
        eq_r.append(row + k), eq_c.append(oq[e] + k), eq_v.append(-np.ones(K))
        eq_r.append(row + k + 1), eq_c.append(oq[e] + k), eq_v.append(np.ones(K))
        beq.append(np.zeros(K + 1))
        row += K + 1
        # tokens: L_k+1 - L_k + x_k <= c open_k; where a window opens, L_k is refilled to b:
        # L_k+1 + x_k <= b + c open_k
        k = np.flatnonzero(~opens)
        m = len(k)
        ub_r += [uprow + np.arange(m)] * 3
        ub_c += [oL[e] + k + 1, oL[e] + k, ox[e] + k]
        ub_v += [np.ones(m), -np.ones(m), np.ones(m)]
        bub.append(c * open_len[k])
        uprow += m
        k = np.flatnonzero(opens)
        m = len(k)
        ub_r += [uprow + np.arange(m)] * 2
        ub_c += [oL[e] + k + 1, ox[e] + k]
        ub_v += [np.ones(m), np.ones(m)]
        bub.append(b + c * open_len[k])
        uprow += m
        bounds[oL[e]:oL[e] + K + 1, 1] = b
        closed = open_len <= 0
        bounds[ox[e] + np.flatnonzero(closed), 1] = 0.0
        if not any(v == math.inf or v > horizon for _, v in windows[e]):
            bounds[ox[e] + K, 1] = 0.0       # the exit is shut for good before the overflow bucket
    A_eq = coo_matrix((np.concatenate(eq_v), (np.concatenate(eq_r), np.concatenate(eq_c))), shape=(row, nv))
    A_ub = coo_matrix((np.concatenate(ub_v), (np.concatenate(ub_r), np.concatenate(ub_c))), shape=(uprow, nv))
    from scipy.optimize import linprog   # here: importing scipy.optimize costs ~0.3 s a run
    res = linprog(cost, A_ub=A_ub.tocsr(), b_ub=np.concatenate(bub), A_eq=A_eq.tocsr(),
                  b_eq=np.concatenate(beq), bounds=bounds, method="highs")
    if res.status != 0:
        return free
    # HiGHS's optimum is within its tolerances: take it down by them (in the bound's favour)
    lp = (res.fun - 1e-6 * (abs(res.fun) + n)) / n
    return max(lp, free)


@dataclass(frozen=True)
class Bound:
    """Lower bounds for a scene and its start state (§13) and how they were made."""

    completion_s: float
    mean_s: float
    assignment: np.ndarray
    capacity: np.ndarray
    burst: np.ndarray
    exit_names: tuple[str, ...]
    feasible_s: float = math.nan
    solve_s: float = 0.0
    mean_solve_s: float = 0.0
    solves: int = 0
    windows: list = field(default_factory=list)

    def summary(self) -> dict:
        """run.json's ``bound`` (JSON-ready)."""
        counts = np.bincount(self.assignment[self.assignment >= 0], minlength=len(self.exit_names))
        return {
            "completion_s": self.completion_s, "mean_s": self.mean_s,
            "specific_flow": SPECIFIC_FLOW, "specific_flow_unit": "1/(m s)",
            "burst_per_m": BURST_PER_M, "speed_factor": SPEED_FACTOR,
            "source": "results/capacity.md (./run.sh capacity)",
            "capacity": {x: float(c) for x, c in zip(self.exit_names, self.capacity)},
            "burst": {x: float(b) for x, b in zip(self.exit_names, self.burst)},
            "assigned": {x: int(k) for x, k in zip(self.exit_names, counts)},
            "windows": {x: [[u, (None if v == math.inf else v)] for u, v in w]
                        for x, w in zip(self.exit_names, self.windows)},
            "feasible_s": self.feasible_s, "solves": self.solves,
            "solve_s": self.solve_s, "mean_solve_s": self.mean_solve_s,
        }


def completion_bound(scene, xy0, v0, nav, fixed=None, dt: float = 0.01, mean=True) -> Bound:
    """Lower bounds on the completion time and on the mean exit time of any run of any
    policy from start positions ``xy0`` and free speeds ``v0`` (§13); ``fixed`` (N,) the
    spawn groups' assigned exits (-1 free); ``dt`` the run's time step (the windows'
    slack, two steps); ``mean``: True the pooled mean bound (:func:`pooled_mean`, quick),
    "lp" the linear program (:func:`mean_bound`, tighter, slower), False none."""
    cap = np.array([exit_capacity(e.width, scene.model) for e in scene.exits])
    burst = np.array([exit_burst(e.width, scene.model) for e in scene.exits])
    wins = exit_windows(scene, slack=2 * dt)
    a = arrival_times(scene, xy0, v0, nav)
    if fixed is not None:   # an assigned exit that is ever closed: its group re-routes (§12), so free
        fixed = np.asarray(fixed).copy()
        shut = np.array([w != [(0.0, math.inf)] for w in wins])
        fixed[(fixed >= 0) & shut[np.maximum(fixed, 0)]] = -1
    ms = min_makespan(a, cap, wins, fixed=fixed, burst=burst)
    t1 = time.perf_counter()
    if mean == "lp":
        m = mean_bound(a, cap, wins, horizon=ms.feasible_s + 5.0, fixed=fixed, burst=burst)
    elif mean:
        allowed = np.isfinite(earliest_pass(a, wins))
        if fixed is not None:
            fx = np.asarray(fixed) >= 0
            keep = allowed[np.flatnonzero(fx), np.asarray(fixed)[fx]]
            allowed[fx] = False
            allowed[np.flatnonzero(fx), np.asarray(fixed)[fx]] = keep
        m = pooled_mean(np.where(allowed, earliest_pass(a, wins), np.inf).min(axis=1), cap, burst)
    else:
        m = math.nan
    return Bound(ms.completion_s, m, ms.assignment, cap, burst, tuple(scene.exit_names),
                 ms.feasible_s, ms.solve_s, time.perf_counter() - t1 if mean else 0.0, ms.solves, wins)
