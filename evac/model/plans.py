"""Plans that evacuees can walk: the min-makespan assignment's exit counts, given to the
evacuees so that the total walking time is least (docs/model.md §7 eq. 7.2, 7.3).

A min-makespan assignment (§13) is far from unique: any one that meets the latest exit
time will do for the bound, and many of them send evacuees past each other along a
passage, where discs walking head-on jam. Keeping its count per exit and re-dealing the
evacuees to least total walking time makes the flows monotone (no two evacuees swap
sides), which is what a crowd can follow.
"""
from __future__ import annotations

import numpy as np
from scipy.optimize import linear_sum_assignment


def least_walk(arrival: np.ndarray, assignment: np.ndarray, fixed=None) -> np.ndarray:
    """(N,) exit per evacuee with the same count per exit as ``assignment`` and the least
    total of ``arrival`` (N, E) s (inf: cannot reach). ``fixed`` (N,) >= 0: kept as they are.
    Exact (linear_sum_assignment on the evacuees x exit slots), O(N^3) worst case: fine for
    a few thousand evacuees."""
    arrival = np.asarray(arrival, dtype=float)
    assignment = np.asarray(assignment, dtype=int)
    N, E = arrival.shape
    keep = np.zeros(N, dtype=bool) if fixed is None else np.asarray(fixed) >= 0
    keep |= assignment < 0
    free = np.flatnonzero(~keep)
    out = assignment.copy()
    if len(free) < 2:
        return out
    counts = np.bincount(assignment[free], minlength=E)
    slots = np.repeat(np.arange(E), counts)                     # one column per place at an exit
    cost = arrival[free][:, slots]
    big = 1e6 + np.nanmax(np.where(np.isfinite(cost), cost, 0.0))
    cost = np.where(np.isfinite(cost), cost, big)
    rows, cols = linear_sum_assignment(cost)
    out[free[rows]] = slots[cols]
    return out
