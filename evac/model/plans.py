"""Plans that evacuees can walk (docs/model.md §7 eq. 7.2, 7.3): the oracle's and the
joint re-assignment's exit per evacuee.

A min-makespan assignment (§13) is far from unique: any one that meets the latest exit
time will do for the bound, and many of them send evacuees past each other along a
passage, where discs walking head-on jam. A plan therefore takes only the makespan T from
the min-makespan program and then, of all assignments that give no exit more evacuees
than it passes by T, the one of least squared walking distances (:func:`plan`): everyone to the
nearest exit unless that exit is full, and the flows monotone (no two evacuees swap
sides: the cost is the squared walking distance). The flows are the model's measured mean
exit flows (:func:`exit_flow`), not the
bound's envelope: a plan is what should happen, the bound what cannot be beaten.
"""
from __future__ import annotations

import math

import numpy as np
from scipy.optimize import linear_sum_assignment

from .bound import earliest_pass, min_makespan

# Mean exit flow (evacuees/s) by exit width (m): bottleneck runs of ./run.sh capacity
# (results/capacity.md, column "flow"); tests/test_shared_signs.py checks them against
# results/capacity.json.
FLOW_BY_WIDTH = ((0.9, 1.874), (1.3, 2.911), (1.8, 3.946), (2.4, 5.132))
CLOSE_MARGIN = 2.0   # s: a plan sends nobody to an exit it would reach less than this before it closes


def exit_flow(width_m: float) -> float:
    """Mean flow (1/s) through an exit of this width: FLOW_BY_WIDTH interpolated, and
    proportional to the width beyond its ends (docs/model.md §7)."""
    w, f = (np.array(a, dtype=float) for a in zip(*FLOW_BY_WIDTH))
    if width_m <= w[0]:
        return float(f[0] * width_m / w[0])
    if width_m >= w[-1]:
        return float(f[-1] * width_m / w[-1])
    return float(np.interp(width_m, w, f))


def match_loads(cost: np.ndarray, exits: np.ndarray) -> np.ndarray:
    """(n,) an exit per evacuee with as many evacuees at each exit as ``exits`` (n,) gives (a
    plan's exit loads), of least total ``cost`` (n, E) (docs/model.md §7 eq. 7.2, the plan of
    the bound: its flow's loads, each evacuee matched to an exit by a min-cost assignment)."""
    exits = np.asarray(exits, dtype=int)
    slots = np.sort(exits)
    c = np.nan_to_num(np.asarray(cost, dtype=float)[:, slots], nan=1e12, posinf=1e12)
    rows, cols = linear_sum_assignment(c)
    out = np.empty(len(exits), dtype=int)
    out[rows] = slots[cols]
    return out


def open_time(wins, t0: float, t1: float) -> float:
    """Seconds of [t0, t1] during which an exit with open windows ``wins`` is open."""
    return float(sum(max(0.0, min(v, t1) - max(u, t0)) for u, v in wins))


def plan(arrival: np.ndarray, flow: np.ndarray, windows, fixed=None, t0: float = 0.0,
         distance: np.ndarray | None = None) -> np.ndarray:
    """(N,) exit per evacuee (docs/model.md §7 eq. 7.2): T from the min-makespan program
    (§13) with flows ``flow`` (E,) 1/s and a burst of one; exit e takes at most
    K_e = 1 + flow_e x (time open in [t0, T]) evacuees, the ``fixed`` (N,) >= 0 first
    (an exit's window ends CLOSE_MARGIN before it closes);
    the free evacuees are dealt to the least sum of squared walking distances
    (``distance`` (N, E) m; default: ``arrival``) within those places (:func:`linear_sum_assignment`, exact), an
    exit they would reach after T (``arrival`` (N, E) s, absolute) only if nothing else
    is left (or it is closed by then). Distance, not time: with unequal free speeds the least total time sends the
    fast walkers far and the slow near, across each other's way."""
    arrival = np.asarray(arrival, dtype=float)
    N, E = arrival.shape
    # an exit that closes takes only those who reach it CLOSE_MARGIN before it closes
    windows = [[(u, v - CLOSE_MARGIN) for u, v in wins if v - CLOSE_MARGIN > u] for wins in windows]
    fixed = np.full(N, -1) if fixed is None else np.asarray(fixed, dtype=int)
    out = fixed.copy()
    free = np.flatnonzero(fixed < 0)
    if len(free) == 0:
        return out
    T = min_makespan(arrival, flow, windows, fixed=np.where(fixed >= 0, fixed, -1)).feasible_s
    taken = np.bincount(fixed[fixed >= 0], minlength=E)
    while True:
        K = np.array([0 if not windows[e] else 1 + math.floor(flow[e] * open_time(windows[e], t0, T))
                      for e in range(E)]) - taken
        K = np.clip(K, 0, len(free))
        if K.sum() >= len(free):
            break
        T += 0.5
    slots = np.repeat(np.arange(E), K)
    cost = (arrival if distance is None else np.asarray(distance, dtype=float))[free][:, slots] ** 2
    late = ~np.isfinite(cost) | ~(earliest_pass(arrival[free], windows)[:, slots] <= T)
    if late.any():
        cost = np.where(late, 1e6 + np.max(np.where(late, 0.0, cost)), cost)
    rows, cols = linear_sum_assignment(cost)
    out[free[rows]] = slots[cols]
    return out
