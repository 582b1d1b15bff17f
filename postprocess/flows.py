"""Exit flows from exit times: the one definition of a run's steady flow, used by the
capacity measurement (results/capacity.md), the strategy comparison (results/compare.md)
and the flow-against-width validation test (docs/validation.md)."""
from __future__ import annotations

import numpy as np

from evac import columns as C
from evac.run import rundir


def exit_times(run_dir) -> np.ndarray:
    """Sorted exit times (s) of a run directory's evacuees who got out (agents.csv)."""
    t = rundir.read_table(run_dir, rundir.AGENTS_CSV, usecols=[C.T_EXIT])[C.T_EXIT].dropna()
    return np.sort(t.to_numpy(dtype=float))


def steady_flow(t, lo: float = 0.1, hi: float = 0.9) -> float:
    """Passings per second between the ``lo`` and ``hi`` quantiles of the exit times ``t``
    (sorted here): the i0-th to the i1-th passing, i = int(q (n - 1)). NaN for fewer than
    two passings or none of them apart."""
    t = np.sort(np.asarray(t, dtype=float))
    n = len(t)
    if n < 2:
        return float("nan")
    i0, i1 = int(lo * (n - 1)), int(hi * (n - 1))
    return (i1 - i0) / (t[i1] - t[i0]) if t[i1] > t[i0] else float("nan")
