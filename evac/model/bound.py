"""TEMPORARY stub (replaced by the bound branch): the lower bound of docs/model.md §13."""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def exit_capacity(width_m: float, model) -> float:
    return 1.97 * float(width_m)


def exit_windows(scene):
    out = []
    for e in scene.exits:
        w = [(0.0, np.inf)] if getattr(e, "open", True) else []
        out.append(w)
    for ev in getattr(scene, "events", ()):
        pass
    return out


@dataclass(frozen=True)
class Makespan:
    completion_s: float
    assignment: np.ndarray


def min_makespan(arrival, capacity, windows, fixed=None, resolution=0.05):
    """Greedy stand-in: evacuees in arrival order to the exit where they would finish first."""
    arrival = np.asarray(arrival, float)
    N, E = arrival.shape
    free_at = np.zeros(E)
    out = np.full(N, -1, int)
    order = np.argsort(np.min(arrival, axis=1))
    T = 0.0
    for i in order:
        fin = np.maximum(arrival[i], free_at) + 1.0 / capacity
        if fixed is not None and fixed[i] >= 0:
            e = int(fixed[i])
        else:
            e = int(np.argmin(fin))
        out[i] = e
        free_at[e] = fin[e]
        T = max(T, fin[e])
    return Makespan(T, out)


@dataclass(frozen=True)
class Bound:
    completion_s: float
    assignment: np.ndarray


def completion_bound(scene, xy0, v0, nav, fixed=None):
    d = nav.distance(xy0)
    mk = min_makespan(d / np.asarray(v0)[:, None], np.array([exit_capacity(e.width, None) for e in scene.exits]),
                      exit_windows(scene), fixed)
    return Bound(mk.completion_s, mk.assignment)
