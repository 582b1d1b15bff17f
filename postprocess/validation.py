"""Validation checks (docs/validation.md): each test's criterion, with its source,
checked on the run directories of its scene (scenes/validation/). Reads runs only through
evac/run/rundir.py; no workflow, no YADE.

A check takes the test's run directories and returns a :class:`Verdict`: our value, the
criterion, pass (True), fail (False) or documented (None, with the reason).
"""
from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
import pandas as pd

from evac import columns as C
from evac.model.scene import Scene
from evac.run import rundir

from . import flows


@dataclass(frozen=True)
class Verdict:
    value: str        # our value, as shown in docs/validation.md
    passed: bool | None
    note: str = ""    # why a failed or documented test is so


def _finished(run_dirs) -> list:
    return [d for d in run_dirs if (rundir.read_run_json(d) or {}).get("status") in rundir.OK_STATUSES]


def exit_times(run_dirs) -> np.ndarray:
    """Every evacuee's exit time over the finished runs, in agents.csv order (s; NaN: still
    inside; flows.exit_times gives one run's sorted times of those out)."""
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
    and every recorded trajectory point inside the scene's walkable area (Scene.inside)."""
    n_pts = 0
    for d in run_dirs:
        meta = rundir.read_run_json(d) or {}
        if meta.get("status") != rundir.COMPLETED:
            return Verdict(f"a run ended {meta.get('status', 'without run.json')}: {meta.get('reason', '')}", False)
        scene = Scene.from_dict(meta["scene_data"])
        tr = rundir.read_table(d, rundir.TRAJECTORIES_CSV, usecols=[C.X, C.Y])
        x, y = tr[C.X].to_numpy(), tr[C.Y].to_numpy()
        inside = scene.inside(np.column_stack([x, y]))   # closed passages, or a floor plan's polygon
        n_pts += len(x)
        if not inside.all():
            return Verdict(f"{int((~inside).sum())} of {len(x)} recorded centres outside the corridor", False)
    return Verdict(f"all out, {n_pts} recorded centres inside", True)


def check_rimea06(run_dirs) -> Verdict:
    """RiMEA test 6: 20 evacuees round a left corner, nobody's centre outside."""
    return check_inside(run_dirs)


def check_closed_exit_unused(run_dirs, exit_name: str = "west", dt: float = 0.01) -> Verdict:
    """NIST TN 1822 verification 4.1: an exit that closes is no longer used: nobody leaves
    by it later than one time step after its close_exit event (events.csv), and everyone
    gets out."""
    late, n = 0, 0
    for d in run_dirs:
        meta = rundir.read_run_json(d) or {}
        if meta.get("status") != rundir.COMPLETED:
            return Verdict(f"a run ended {meta.get('status', 'without run.json')}", False)
        ev = rundir.read_table(d, rundir.EVENTS_CSV)
        shut = ev[(ev[C.EVENT] == "close_exit") & (ev[C.EVENT_TARGET] == exit_name)][C.T]
        if shut.empty:
            return Verdict(f"exit {exit_name} never closed", False)
        a = rundir.read_table(d, rundir.AGENTS_CSV, usecols=[C.EXIT, C.T_EXIT])
        used = a[a[C.EXIT].astype(str) == exit_name][C.T_EXIT]
        late += int((used > float(shut.iloc[0]) + dt + 1e-9).sum())
        n += int(len(used))
    ok = late == 0
    return Verdict(f"{n} out by {exit_name} before it closed, {late} after", ok,
                   "" if ok else "evacuees used the exit after it closed")


SPECIFIC_FLOW_BAND = (1.6, 2.0)   # persons/(m s): Seyfried et al. 2009, Kretz et al. 2006, Liddle et al. 2011


def compute_flow_width(run_dirs_by_width: dict) -> pd.DataFrame:
    """Per exit width (m): finished runs, runs that did not finish (left out), mean steady
    flow and its standard deviation over the runs (1/s, postprocess/flows.py) and specific
    flow (1/(m s))."""
    rows = []
    for w, dirs in sorted(run_dirs_by_width.items()):
        done = _finished(dirs)
        f = [flows.steady_flow(flows.exit_times(d)) for d in done]
        rows.append({"width": w, "runs": len(f), "stopped": len(dirs) - len(done),
                     "flow": float(np.nanmean(f)) if f else np.nan,
                     "flow_sd": float(np.std(f, ddof=1)) if len(f) > 1 else np.nan})
    df = pd.DataFrame(rows, columns=["width", "runs", "stopped", "flow", "flow_sd"])
    df["specific_flow"] = df["flow"] / df["width"]
    return df


def _widths(w) -> str:
    return ", ".join(f"{x:g}" for x in w) + " m"


FLOW_HINT = ("to pass, the model's specific flow would have to be lower at every width (e.g. a wider "
             "personal space or more damping at the exit; the damped pseudo-spring alone is the next row)")


def check_flow_width(run_dirs_by_width: dict, hint: str = FLOW_HINT) -> Verdict:
    """Flow against exit width: the flow rises about linearly with the width (a straight
    line through the points explains >= 95 % of their variance, and the flow grows with
    every width step), and the specific flow sits in the measured band
    SPECIFIC_FLOW_BAND (about 1.6-2.0 persons per metre per second; Seyfried et al. 2009,
    Kretz et al. 2006, Liddle et al. 2011)."""
    df = compute_flow_width(run_dirs_by_width)
    if df["flow"].isna().any() or len(df) < 2:
        return Verdict("not every width has a finished run", False)
    w, f = df["width"].to_numpy(), df["flow"].to_numpy()
    grows = bool((np.diff(f) > 0).all())
    r2 = 1.0 if len(w) < 3 else float(np.corrcoef(w, f)[0, 1] ** 2)
    lo, hi = SPECIFIC_FLOW_BAND
    js = df["specific_flow"].to_numpy()
    in_band = bool(((js >= lo) & (js <= hi)).all())
    value = ", ".join(f"{a:g} m: {b:.2f} /s ({c:.2f} /(m s))" for a, b, c in zip(w, f, js)) + f"; R² {r2:.3f}"
    stopped = df[df["stopped"] > 0]
    if not stopped.empty:
        value += " (left out, not finished: " + ", ".join(
            f"{int(r.stopped)} of {int(r.stopped + r.runs)} runs at {r.width:g} m" for r in stopped.itertuples()) + ")"
    ok = grows and r2 >= 0.95 and in_band
    note = "" if ok else "; ".join(
        ([] if grows and r2 >= 0.95 else ["the flow is not about linear in the width"])
        + ([] if in_band else [f"the specific flow is outside {lo:g}-{hi:g} /(m s)"
                               + (f": above it at {_widths(w[js > hi])} (faster than "
                                  f"measured crowds; the highest, {js.max():.2f} /(m s), would have to fall by "
                                  f"{100 * (1 - hi / js.max()):.0f} % to reach the band)" if (js > hi).any() else "")
                               + (f": below it at {_widths(w[js < lo])} (slower than measured crowds)"
                                  if (js < lo).any() else "")
                               + (f"; {hint}" if hint else "")]))
    return Verdict(value, ok, note)


def check_flow_width_bare(run_dirs_by_width: dict) -> Verdict:
    """check_flow_width without the advice to our model (for the runs with the damped
    pseudo-spring, c'_u = 339 N s/m, and for the peer's runs)."""
    return check_flow_width(run_dirs_by_width, hint="")


RIMEA9_RATIO = (1.6, 2.4)   # RiMEA test 9: closing two of four exits about doubles the time


def compute_completion(run_dirs_by_key: dict) -> pd.DataFrame:
    """Per variant and run: status, completion time (s; NaN unless completed), reason."""
    rows = []
    for key, dirs in run_dirs_by_key.items():
        for d in dirs:
            m = rundir.read_run_json(d) or {}
            done = m.get("status") == rundir.COMPLETED
            rows.append({"variant": key, "run": d, "status": m.get("status", "missing"),
                         "completion": float(m["completion_time"]) if done else np.nan,
                         "reason": m.get("reason", "")})
    return pd.DataFrame(rows, columns=["variant", "run", "status", "completion", "reason"])


def check_rimea09(run_dirs_by_key: dict) -> Verdict:
    """RiMEA test 9 (large public room): with exits 1 and 2 of four closed ("two") the
    evacuation takes RIMEA9_RATIO = 1.6-2.4 times as long as with all four ("four"), the
    ratio of the mean completion times over the seeds; every run must complete with no
    stability guard fired (run.json guards.reason empty; a guard stops its run,
    docs/model.md §9)."""
    df = compute_completion(run_dirs_by_key)
    bad = df[df["status"] != rundir.COMPLETED]
    if not bad.empty:
        r = bad.iloc[0]
        return Verdict(f"{len(bad)} of {len(df)} runs did not complete", False,
                       f"{os.path.basename(r['run'])}: {r['status']}: {r['reason']}")
    fired = [d for d in df["run"] if ((rundir.read_run_json(d) or {}).get("guards") or {}).get("reason")]
    if fired:
        g = (rundir.read_run_json(fired[0]) or {})["guards"]["reason"]
        return Verdict(f"a guard fired in {len(fired)} of {len(df)} runs", False,
                       f"{os.path.basename(fired[0])}: guard: {g}")
    t = df.groupby("variant")["completion"].agg(["mean", "std"])
    ratio = t.loc["two", "mean"] / t.loc["four", "mean"]
    lo, hi = RIMEA9_RATIO
    ok = bool(lo <= ratio <= hi)

    def pm(k):
        return f"{t.loc[k, 'mean']:.1f}" + (f" ± {t.loc[k, 'std']:.1f}" if np.isfinite(t.loc[k, "std"]) else "")
    value = f"four exits {pm('four')} s, two {pm('two')} s: ratio {ratio:.2f}"
    return Verdict(value, ok, "" if ok else f"ratio outside {lo:g}-{hi:g}")


def check_rimea09_printed(run_dirs_by_key: dict) -> Verdict:
    """RiMEA test 9 under the printed c'_u = 3.39 N s/m (docs/model.md §4): check_rimea09;
    a run stopped by a stability guard is explained (the undamped one-sided pseudo-spring
    throws the back rows of the dense crowd backwards, docs/validation.md)."""
    v = check_rimea09(run_dirs_by_key)
    if v.passed is False and "guard" in v.note:
        vmax = max(((rundir.read_run_json(d) or {}).get("guards") or {}).get("max_speed") or 0.0
                   for dirs in run_dirs_by_key.values() for d in dirs)
        v = Verdict(v.value, False, v.note + ". Cause: with the printed c'_u the pseudo-spring is almost "
                    "undamped (damping ratio 0.01); in the 2 /m² crowd each evacuee sees several others "
                    "inside 1.015 m and is pushed back harder than its 174 N thrust pushes it on: the back "
                    f"rows are thrown backwards (fastest evacuee {vmax:.1f} m/s; free speeds at most 1.8) and "
                    "collide. To pass, the model needs the damped reading c'_u = 339 N s/m (the next row)")
    return v


def check_rimea07(run_dirs_by_key: dict) -> Verdict:
    """RiMEA test 7 (allocation of demographic parameters): the free speeds a population is
    given follow the distribution asked for. RiMEA asks for Weidmann's age-dependent speeds;
    the model draws the paper's U(v0_min, v0_max) (docs/model.md §1), so the test is
    documented, and what is checked is that draw: the free speeds of the RiMEA 9 runs
    (variant "four", one population per seed; agents.csv v0) lie within [v0_min, v0_max]
    and pass a Kolmogorov-Smirnov test against the uniform distribution at the 1 % level."""
    from scipy import stats
    v0, lo, hi = [], None, None
    for d in run_dirs_by_key.get("four", []):
        m = rundir.read_run_json(d) or {}
        if not m:
            continue
        lo, hi = m["model"]["v0_min"], m["model"]["v0_max"]
        v0.append(rundir.read_table(d, rundir.AGENTS_CSV, usecols=[C.V0])[C.V0].to_numpy(float))
    if not v0:
        return Verdict("no run", False)
    v = np.concatenate(v0)
    p = float(stats.kstest(v, "uniform", args=(lo, hi - lo)).pvalue)
    ok = bool(v.min() >= lo and v.max() <= hi and p >= 0.01)
    value = (f"{len(v)} free speeds in {v.min():.3f}-{v.max():.3f} m/s, mean {v.mean():.3f}; "
             f"against U({lo:g}, {hi:g}): KS p = {p:.2f}")
    if not ok:
        return Verdict(value, False, f"the free speeds do not follow U({lo:g}, {hi:g})")
    return Verdict(value, None, "the paper's uniform free speeds, not RiMEA's age-dependent ones "
                   "(Weidmann); a population with those would need a speed-distribution option, not built")


def check_rimea08(run_dirs) -> Verdict:
    """RiMEA test 8 (parameter analysis): a study of how the result depends on the model's
    parameters. It is the open-readings report (docs/reproduction.md, "How much each open
    reading moves the result": every reading of the paper's gaps, its effect on Table 2)
    and the speed/accuracy study (docs/speed_accuracy.md: time step, precision, behaviour
    interval); nothing is run here."""
    return Verdict("docs/reproduction.md (open readings), docs/speed_accuracy.md (numerical knobs)", None,
                   "the parameter study is the reproduction report's open readings and the speed/accuracy study")
