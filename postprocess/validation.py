"""Validation checks (issue 14; docs/validation.md): each test's criterion, with its source,
checked on the run directories of its scene (scenes/validation/). Reads runs only through
evac/run/rundir.py; no workflow, no YADE.

A check takes the test's run directories and returns a :class:`Verdict`: our value, the
criterion, pass (True), fail (False) or documented (None, with the reason).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from evac import columns as C
from evac.model.scene import Scene
from evac.run import rundir


@dataclass(frozen=True)
class Verdict:
    value: str        # our value, as shown in docs/validation.md
    passed: bool | None
    note: str = ""    # why a failed or documented test is so


def _finished(run_dirs) -> list:
    return [d for d in run_dirs if (rundir.read_run_json(d) or {}).get("status") in rundir.OK_STATUSES]


def exit_times(run_dirs) -> np.ndarray:
    """Every evacuee's exit time over the runs (s; NaN: still inside)."""
    out = [rundir.read_table(d, rundir.AGENTS_CSV, usecols=[C.T_EXIT])[C.T_EXIT].to_numpy(float)
           for d in _finished(run_dirs)]
    return np.concatenate(out) if out else np.array([])


def check_travel_time(run_dirs, low: float, high: float) -> Verdict:
    """Every evacuee of every run out within [low, high] s (RiMEA 1; NIST 2.1)."""
    t = exit_times(run_dirs)
    if len(_finished(run_dirs)) < len(run_dirs) or len(t) == 0 or np.isnan(t).any():
        return Verdict("not every run finished with everyone out", False)
    ok = bool(((t >= low) & (t <= high)).all())
    value = f"{t.min():.2f} s" if t.min() == t.max() else f"{t.min():.2f}-{t.max():.2f} s"
    return Verdict(value, ok, "" if ok else f"outside [{low:g}, {high:g}] s")


def check_rimea01(run_dirs) -> Verdict:
    """RiMEA test 1: 40 m at 1.33 m/s, arrival after 26-34 s (RiMEA guideline, test 1)."""
    return check_travel_time(run_dirs, 26.0, 34.0)


def check_nist2_1(run_dirs) -> Verdict:
    """NIST TN 1822 verification 2.1: 40 m at 1 m/s takes 40 s. TN 1822 leaves the
    tolerance to the user; ours is 1 s (the start from rest costs a few tenths)."""
    return check_travel_time(run_dirs, 39.0, 41.0)


def check_inside(run_dirs) -> Verdict:
    """Nobody's centre leaves the walkable area (RiMEA 6): every run completed (a centre
    outside the walkable area stops a run by its guard, docs/model.md §9) with everyone out,
    and every recorded trajectory point inside the scene's passages."""
    n_pts = 0
    for d in run_dirs:
        meta = rundir.read_run_json(d) or {}
        if meta.get("status") != rundir.COMPLETED:
            return Verdict(f"a run ended {meta.get('status', 'without run.json')}: {meta.get('reason', '')}", False)
        scene = Scene.from_dict(meta["scene_data"])
        tr = rundir.read_table(d, rundir.TRAJECTORIES_CSV, usecols=[C.X, C.Y])
        x, y = tr[C.X].to_numpy(), tr[C.Y].to_numpy()
        inside = np.zeros(len(x), dtype=bool)
        for p in scene.passages:
            inside |= (x >= p.x0) & (x <= p.x1) & (y >= p.y0) & (y <= p.y1)
        n_pts += len(x)
        if not inside.all():
            return Verdict(f"{int((~inside).sum())} of {len(x)} recorded centres outside the corridor", False)
    return Verdict(f"all out, {n_pts} recorded centres inside", True)


def check_rimea06(run_dirs) -> Verdict:
    """RiMEA test 6: 20 evacuees round a left corner, nobody's centre outside."""
    return check_inside(run_dirs)
