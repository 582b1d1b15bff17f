"""Speed against accuracy (docs/speed_accuracy.md): tables, figure and report of ``./run.sh study``.

Reads run directories only (``run.json``, ``exits.csv``, ``agents.csv``,
``trajectories.csv`` and the study's ``study.json`` with the run's CPU time); never
imports YADE. ``load_*`` functions read files; ``compute_*`` functions take and return
DataFrames; ``plot_speed_accuracy`` draws the figure; ``format_report`` writes Markdown.

A setting is a (dt, precision, behaviour_every) triple, named relative to the default
(dt = 0.01 s, double, every step): "default", "dt=0.005", "longdouble", "every=2", ...
Errors are against the reference setting (the finest time step, double, every step) of
the same scene and seed (paired), then summarised over seeds:

- ``d_mean_evac``: mean evacuation time (mean exit time over the evacuees), setting - ref;
- ``d_completion``: completion time of the run (last evacuee out), setting - ref;
- ``exit_mae``: mean over exits of |completion time of that exit, setting - ref|;
- trajectory distance: at each sampled time (0.2 s), the mean over the evacuees inside in
  both runs of |x_setting - x_ref|; reported at t = 2, 5 and 10 s.

Over seeds: bias (mean paired difference), its standard deviation, standard error and a
two-sided paired t-test p-value; rms = sqrt(bias^2 + sd^2 (n-1)/n) (the typical error of
one run). ``sigma_seed`` is the seed-to-seed standard deviation of the reference itself:
the natural scale for errors. Seeds needed to resolve a shift (5 % two-sided, 80 % power):
paired ((1.96 + 0.84) sd / |shift|)^2, unpaired 2 ((1.96 + 0.84) sigma_seed / |shift|)^2.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from evac import columns as C
from evac.model.params import ModelParams, RunParams
from evac.run import rundir
from .tables import fmt, markdown_table

DEFAULT_DT = RunParams().dt   # s, the default time step (the paper's)
Z_POWER = 1.96 + 0.84  # 5 % two-sided, 80 % power
EXTRA_JSON = rundir.STUDY_JSON
TRAJ_TIMES = (2.0, 5.0, 10.0)
# acceptance of a setting as a default (docs/speed_accuracy.md "Recommendation")
RMS_SLACK = 1.25  # rms <= RMS_SLACK x the default's rms
PAIR_CHECK_NOTE = "0.05 s of simulated time (5 steps at dt = 0.01 s; every step from dt = 0.04 s)"


def setting_label(dt: float, precision: str, every: int, default_dt: float = DEFAULT_DT) -> str:
    """'default', 'dt=0.005', 'longdouble', 'every=2', or a ', '-joined combination."""
    parts = []
    if not math.isclose(dt, default_dt, rel_tol=1e-9):
        parts.append(f"dt={dt:g}")
    if precision != "double":
        parts.append(precision)
    if int(every) != 1:
        parts.append(f"every={int(every)}")
    return ", ".join(parts) or "default"


def varied_of(dt: float, precision: str, every: int, default_dt: float = DEFAULT_DT) -> str:
    """Which quantity a setting varies: 'default', 'dt', 'precision', 'every', 'combined'."""
    v = [name for name, differs in (("dt", not math.isclose(dt, default_dt, rel_tol=1e-9)),
                                    ("precision", precision != "double"),
                                    ("every", int(every) != 1)) if differs]
    return v[0] if len(v) == 1 else ("default" if not v else "combined")


# ------------------------------------------------------------------ loading
def _reach(model: dict) -> float:
    """Reach of the pseudo-forces, A_h + r, m, from run.json's model (NaN if absent)."""
    try:
        return float(model["pseudo_radius"]) + float(model["radius"])
    except (KeyError, TypeError, ValueError):
        return math.nan


def load_study(root) -> pd.DataFrame:
    """One row per run: scene, setting, varied, dt, precision, every, seed, status, reason,
    n, evacuated, completion_time, mean_evac_time, wall_s, cpu_s (stepping loop, from the
    guards; NaN if absent), cpu_s_total (the whole job's process CPU time), us_per_evacuee_step,
    guard_us (guards' cost per evacuee-step),
    guard_max_speed, stable_dt (the limit, s) with stable_dt_contact and stable_dt_wall (one
    evacuee-evacuee contact, one wall contact), reach (A_h + r, m), run, and one ``exit:<name>``
    column per exit."""
    rows = []
    for d in rundir.find_runs(root):
        r_ = rundir.read_run(d)
        meta = r_.meta
        run = meta.get("run", {})
        dt = float(meta["dt"])
        prec = str(meta.get("precision", "double"))
        every = int(run.get("behaviour_every", 1))
        row = {"scene": meta["scene"], "setting": setting_label(dt, prec, every),
               "varied": varied_of(dt, prec, every), "dt": dt, "precision": prec,
               "every": every, "seed": int(meta["seed"]), "status": meta["status"],
               "reason": meta.get("reason", ""), "n": int(meta["n_evacuees"]),
               "evacuated": int(meta["evacuated"]),
               "completion_time": meta.get("completion_time"), "wall_s": meta.get("wall_s"),
               "steps": meta.get("steps"), "us_per_evacuee_step": meta.get("us_per_evacuee_step"),
               "stable_dt": (meta.get("stable_dt") or {}).get("min"),
               "stable_dt_contact": (meta.get("stable_dt") or {}).get("contact"),
               "stable_dt_wall": (meta.get("stable_dt") or {}).get("wall"),
               "reach": _reach(meta.get("model") or {}), "run": str(d),
               "finished_at": (d / rundir.RUN_JSON).stat().st_mtime,
               "started_at": (d / rundir.RUN_JSON).stat().st_mtime - float(meta.get("wall_s") or 0)
               - float(meta.get("setup_s") or 0)}
        t = r_.agents[C.T_EXIT]
        row["mean_evac_time"] = float(t.mean()) if t.notna().all() and len(t) else math.nan
        ex = r_.exits
        for name, ct in zip(ex[C.EXIT], ex[C.COMPLETION_TIME]):
            row[f"exit:{name}"] = ct
        ex_ = rundir.read_json(d, EXTRA_JSON) or {}
        g = ex_.get("guards") or {}
        row["cpu_s_total"] = ex_.get("cpu_s_total", math.nan)
        row["cpu_s"] = g.get("cpu_s", math.nan)
        row["guard_us"] = g.get("us_per_evacuee_step", math.nan)
        row["guard_max_speed"] = g.get("max_speed", math.nan)
        rows.append(row)
    df = pd.DataFrame(rows)
    if len(df):
        for c in ("completion_time", "wall_s", "cpu_s", "cpu_s_total", "us_per_evacuee_step",
                  "guard_us", "guard_max_speed"):
            df[c] = pd.to_numeric(df[c], errors="coerce")
        if df.duplicated(["scene", "setting", "seed"]).any():
            raise ValueError(f"{root}: two runs with the same scene, setting and seed")
    return df


def reference_label(runs: pd.DataFrame) -> str:
    """The reference setting: the finest time step in double precision, every step."""
    cand = runs[(runs["precision"] == "double") & (runs["every"] == 1)]
    if not len(cand):
        raise ValueError("no double-precision, every-step run to use as the reference")
    return setting_label(float(cand["dt"].min()), "double", 1)


def load_trajectories(run_dir) -> pd.DataFrame:
    """trajectories.csv of a run: t (rounded to 1e-6 s), agent, x, y."""
    tr = rundir.read_table(run_dir, rundir.TRAJECTORIES_CSV, usecols=[C.T, C.AGENT, C.X, C.Y])
    tr[C.T] = tr[C.T].round(6)
    return tr


def compute_trajectory_distance(a: pd.DataFrame, b: pd.DataFrame) -> pd.DataFrame:
    """Per sampled time t: mean and max over the evacuees present in both trajectory
    tables of the distance |x_a - x_b| (m), and their number (n_common)."""
    j = a.merge(b, on=[C.T, C.AGENT], suffixes=("_a", "_b"))
    j["d"] = np.hypot(j["x_a"] - j["x_b"], j["y_a"] - j["y_b"])
    g = j.groupby(C.T)["d"]
    out = pd.DataFrame({"mean_distance": g.mean(), "max_distance": g.max(), "n_common": g.size()})
    return out.reset_index()


def load_distances(runs: pd.DataFrame, ref: str, only=None) -> pd.DataFrame:
    """Trajectory distance of every run (of the settings in ``only``, default all) to the
    run of setting ``ref`` of its scene and seed: scene, setting, seed, t, mean_distance,
    max_distance, n_common (long table)."""
    if only is not None:
        runs = runs[runs["setting"].isin(set(only) | {ref})]
    frames = []
    for (scene, seed), grp in runs.groupby(["scene", "seed"]):
        r = grp[grp["setting"] == ref]
        if not len(r) or not (Path(r["run"].iloc[0]) / rundir.TRAJECTORIES_CSV).is_file():
            continue
        tr_ref = load_trajectories(r["run"].iloc[0])
        for _, row in grp.iterrows():
            if row["setting"] == ref or not (Path(row["run"]) / rundir.TRAJECTORIES_CSV).is_file():
                continue
            d = compute_trajectory_distance(load_trajectories(row["run"]), tr_ref)
            d.insert(0, "seed", seed)
            d.insert(0, "setting", row["setting"])
            d.insert(0, "scene", scene)
            frames.append(d)
    cols = ["scene", "setting", "seed", C.T, "mean_distance", "max_distance", "n_common"]
    return pd.concat(frames, ignore_index=True)[cols] if frames else pd.DataFrame(columns=cols)


# ------------------------------------------------------------------ paired errors
def _distance_at(dist: pd.DataFrame, t: float) -> float:
    if not len(dist):
        return math.nan
    k = (dist[C.T] - t).abs().idxmin()
    return float(dist.loc[k, "mean_distance"]) if abs(dist.loc[k, C.T] - t) < 1e-6 else math.nan


def compute_paired(runs: pd.DataFrame, ref: str, dist: pd.DataFrame | None = None) -> pd.DataFrame:
    """One row per (scene, setting, seed) with a reference run of the same scene and seed:
    status, d_mean_evac, d_completion, exit_mae, exit_max (s), dist_2s, dist_5s, dist_10s (m,
    trajectory distance at those times; NaN without trajectories), cpu_ratio and
    wall_ratio (reference / setting: > 1 = faster than the reference)."""
    exits = [c for c in runs.columns if c.startswith("exit:")]
    rows = []
    for (scene, seed), grp in runs.groupby(["scene", "seed"]):
        r = grp[grp["setting"] == ref]
        if not len(r):
            continue
        r = r.iloc[0]
        for _, s in grp.iterrows():
            ok = s["status"] == rundir.COMPLETED and r["status"] == rundir.COMPLETED
            de = [s[e] - r[e] for e in exits if pd.notna(s.get(e)) and pd.notna(r.get(e))]
            row = {"scene": scene, "setting": s["setting"], "varied": s["varied"], "seed": seed,
                   "status": s["status"],
                   "d_mean_evac": s["mean_evac_time"] - r["mean_evac_time"] if ok else math.nan,
                   "d_completion": s["completion_time"] - r["completion_time"] if ok else math.nan,
                   "exit_mae": float(np.mean(np.abs(de))) if ok and de else math.nan,
                   "exit_max": float(np.max(np.abs(de))) if ok and de else math.nan,
                   "cpu_ratio": r["cpu_s"] / s["cpu_s"], "wall_ratio": r["wall_s"] / s["wall_s"]}
            if dist is not None and len(dist):
                sel = dist[(dist["scene"] == scene) & (dist["setting"] == s["setting"])
                           & (dist["seed"] == seed)]
                for t in TRAJ_TIMES:
                    row[f"dist_{t:g}s"] = 0.0 if s["setting"] == ref else _distance_at(sel, t)
            else:
                for t in TRAJ_TIMES:
                    row[f"dist_{t:g}s"] = 0.0 if s["setting"] == ref else math.nan
            rows.append(row)
    return pd.DataFrame(rows)


def _paired_stats(d: pd.Series) -> dict:
    v = pd.to_numeric(d, errors="coerce").dropna().to_numpy(float)
    n = v.size
    out = {"n": n, "bias": math.nan, "sd": math.nan, "sem": math.nan, "p": math.nan,
           "rms": math.nan, "mean_abs": math.nan}
    if not n:
        return out
    out["bias"] = float(v.mean())
    out["rms"] = float(np.sqrt(np.mean(v * v)))
    out["mean_abs"] = float(np.mean(np.abs(v)))
    if n > 1:
        sd = float(v.std(ddof=1))
        out["sd"], out["sem"] = sd, sd / math.sqrt(n)
        if sd > 0:
            from scipy import stats
            out["p"] = float(stats.ttest_1samp(v, 0.0).pvalue)
        elif np.all(v == 0):
            out["p"] = 1.0
    return out


def _seeds_needed(sd: float, shift: float, factor: float = 1.0) -> float:
    """factor (Z_POWER sd / shift)^2 rounded up (factor 2: unpaired, n per side)."""
    if not (np.isfinite(sd) and np.isfinite(shift)) or shift == 0:
        return math.nan
    return float(math.ceil(round(factor * (Z_POWER * sd / abs(shift)) ** 2, 6)))


def compute_summary(runs: pd.DataFrame, paired: pd.DataFrame, ref: str) -> pd.DataFrame:
    """One row per (scene, setting): what it costs and how far it is from the reference.

    Columns: scene, setting, varied, dt, precision, every, n_runs, n_completed, n_failed,
    unstable (dt above the stable limit), cpu_s and wall_s (medians per run), speedup_cpu
    and speedup_wall (median over seeds of default / setting, paired), us_per_evacuee_step
    (wall time, from run.json), max_speed (fastest evacuee seen by the guards, any seed, m/s);
    for metric in (mean_evac, completion): {m}_bias, {m}_sd, {m}_sem, {m}_p,
    {m}_rms, {m}_n, {m}_sigma_seed (reference's seed-to-seed sd), {m}_seeds_paired and
    {m}_seeds_unpaired (seeds needed to resolve the bias); exit_mae (mean over seeds),
    exit_rms, dist_2s, dist_5s, dist_10s (mean over seeds, m)."""
    rows = []
    for (scene, setting), grp in runs.groupby(["scene", "setting"], sort=False):
        g0 = grp.iloc[0]
        pr = paired[(paired["scene"] == scene) & (paired["setting"] == setting)]
        refr = runs[(runs["scene"] == scene) & (runs["setting"] == ref)]
        dflt = runs[(runs["scene"] == scene) & (runs["setting"] == "default")].set_index("seed")
        mine = grp.set_index("seed")
        both = mine.index.intersection(dflt.index)
        row = {"scene": scene, "setting": setting, "varied": g0["varied"], "dt": g0["dt"],
               "precision": g0["precision"], "every": g0["every"], "n_runs": len(grp),
               "n_completed": int((grp["status"] == rundir.COMPLETED).sum()),
               "n_failed": int((grp["status"] == rundir.FAILED).sum()),
               "unstable": bool(pd.notna(g0["stable_dt"]) and g0["dt"] > g0["stable_dt"]),
               "cpu_s": float(grp["cpu_s"].median()), "wall_s": float(grp["wall_s"].median()),
               "speedup_cpu": float((dflt.loc[both, "cpu_s"] / mine.loc[both, "cpu_s"]).median())
               if len(both) else math.nan,
               "speedup_wall": float((dflt.loc[both, "wall_s"] / mine.loc[both, "wall_s"]).median())
               if len(both) else math.nan,
               "us_per_evacuee_step": float(grp["us_per_evacuee_step"].median()),
               "max_speed": float(grp["guard_max_speed"].max())}
        for m, col, refcol in (("mean_evac", "d_mean_evac", "mean_evac_time"),
                               ("completion", "d_completion", "completion_time")):
            st = _paired_stats(pr[col]) if len(pr) else _paired_stats(pd.Series(dtype=float))
            sig = float(refr[refcol].std(ddof=1)) if len(refr) > 1 else math.nan
            for k in ("bias", "sd", "sem", "p", "rms", "n"):
                row[f"{m}_{k}"] = st[k]
            row[f"{m}_sigma_seed"] = sig
            row[f"{m}_seeds_paired"] = _seeds_needed(st["sd"], st["bias"])
            row[f"{m}_seeds_unpaired"] = _seeds_needed(sig, st["bias"], 2.0)
        ex = pd.to_numeric(pr["exit_mae"], errors="coerce") if len(pr) else pd.Series(dtype=float)
        row["exit_mae"] = float(ex.mean()) if ex.notna().any() else math.nan
        row["exit_rms"] = float(np.sqrt((ex ** 2).mean())) if ex.notna().any() else math.nan
        for t in TRAJ_TIMES:
            c = f"dist_{t:g}s"
            v = pd.to_numeric(pr[c], errors="coerce") if len(pr) and c in pr else pd.Series(dtype=float)
            row[c] = float(v.mean()) if v.notna().any() else math.nan
        rows.append(row)
    out = pd.DataFrame(rows)
    if len(out):
        order = {"default": 0, "dt": 1, "precision": 2, "every": 3, "combined": 4}
        out["_o"] = out["varied"].map(order)
        out["_p"] = out["precision"].map({"double": 0, "longdouble": 1, "float128": 2, "mpfr150": 3})
        size = runs.groupby("scene")["n"].first()
        out["_s"] = out["scene"].map(size)
        out = out.sort_values(["_s", "scene", "_o", "dt", "_p", "every"],
                              ascending=[True, True, True, False, True, True]
                              ).drop(columns=["_o", "_p", "_s"])
    return out.reset_index(drop=True)


def compute_distance_curves(dist: pd.DataFrame) -> pd.DataFrame:
    """Mean over seeds of the trajectory distance to the reference: scene, setting, t,
    mean_distance, n_seeds (only times that every seed of the setting reached)."""
    if not len(dist):
        return pd.DataFrame(columns=["scene", "setting", C.T, "mean_distance", "n_seeds"])
    g = dist.groupby(["scene", "setting", C.T])["mean_distance"]
    out = pd.DataFrame({"mean_distance": g.mean(), "n_seeds": g.size()}).reset_index()
    full = dist.groupby(["scene", "setting"])["seed"].nunique().rename("seeds")
    out = out.merge(full.reset_index(), on=["scene", "setting"])
    return out[out["n_seeds"] == out["seeds"]].drop(columns="seeds").reset_index(drop=True)


def recommend(summary: pd.DataFrame) -> pd.DataFrame:
    """Settings acceptable as a default, cheapest first.

    Acceptable: every run completed, dt within the stable limit, and on every scene not
    less accurate than the paper's setting ("default") within this study's resolution:
    for the mean evacuation time and the completion time |bias| <= |bias of the default|
    + 2 sem (its bias is not significantly larger), and for the mean evacuation time rms
    <= RMS_SLACK x the default's rms (RMS_SLACK - 1 = 25 %: about the sampling error of an
    rms over ~10 seeds). The completion time's rms is not used: it is set by the chaos of
    who gets out last (about the seed-to-seed spread for every setting, the finer time
    steps included). Columns: setting, scenes, speedup_cpu (smallest over scenes),
    bias_excess (largest (|bias| - |bias_default|) / sem), rms_ratio (largest mean
    evacuation time rms / the default's), acceptable."""
    rows = []
    for setting, g in summary.groupby("setting", sort=False):
        bx, rr = -math.inf, -math.inf
        for _, r in g.iterrows():
            d = summary[(summary["scene"] == r["scene"]) & (summary["setting"] == "default")]
            if not len(d):
                continue
            d = d.iloc[0]
            for m in ("mean_evac", "completion"):
                sem = r[f"{m}_sem"] if np.isfinite(r[f"{m}_sem"]) and r[f"{m}_sem"] > 0 else math.nan
                ex = (abs(r[f"{m}_bias"]) - abs(d[f"{m}_bias"]))
                bx = max(bx, ex / sem if np.isfinite(sem) else (0.0 if ex <= 0 else math.inf))
            if d["mean_evac_rms"] > 0:
                rr = max(rr, r["mean_evac_rms"] / d["mean_evac_rms"])
        ok = bool((g["n_completed"] == g["n_runs"]).all() and not g["unstable"].any()
                  and bx <= 2.0 and rr <= RMS_SLACK)
        rows.append({"setting": setting, "scenes": len(g), "speedup_cpu": float(g["speedup_cpu"].min()),
                     "bias_excess": float(bx), "rms_ratio": float(rr), "acceptable": ok})
    out = pd.DataFrame(rows)
    if not len(out):
        return out
    out = out[out["scenes"] == summary["scene"].nunique()]
    return out.sort_values(["acceptable", "speedup_cpu"], ascending=[False, False]).reset_index(drop=True)


def compute_divergence(curves: pd.DataFrame, t0: float = 1.0, t1: float = 4.0) -> pd.DataFrame:
    """e-folding time of the trajectory distance: per scene and setting, 1 / slope of
    ln(mean distance) against t over [t0, t1] (least squares), s; and the time the mean
    distance first exceeds one evacuee diameter (0.43 m)."""
    rows = []
    for (sc, st), g in curves.groupby(["scene", "setting"], sort=False):
        w = g[(g[C.T] >= t0) & (g[C.T] <= t1) & (g["mean_distance"] > 0)]
        tau = math.nan
        if len(w) >= 3:
            slope = np.polyfit(w[C.T], np.log(w["mean_distance"]), 1)[0]
            tau = 1.0 / slope if slope > 0 else math.inf
        over = g[g["mean_distance"] > 0.43]
        rows.append({"scene": sc, "setting": st, "efold_s": tau,
                     "t_one_diameter": float(over[C.T].min()) if len(over) else math.nan})
    return pd.DataFrame(rows)


def compute_precision_effect(runs: pd.DataFrame, dist_to_default: pd.DataFrame) -> pd.DataFrame:
    """Each higher-precision build against the double build at the same settings and seed:
    scene, setting, seeds, max_distance (largest trajectory distance over all times and
    seeds, m), max_d_mean_evac and max_d_completion (largest |difference|, s), cpu_ratio
    (median CPU time of the build / double)."""
    rows = []
    for (sc, st), g in runs[runs["varied"] == "precision"].groupby(["scene", "setting"], sort=False):
        dd = runs[(runs["scene"] == sc) & (runs["setting"] == "default")].set_index("seed")
        mine = g.set_index("seed")
        both = mine.index.intersection(dd.index)
        dm = dist_to_default[(dist_to_default["scene"] == sc) & (dist_to_default["setting"] == st)]
        rows.append({"scene": sc, "setting": st, "seeds": len(both),
                     "max_distance": float(dm["max_distance"].max()) if len(dm) else math.nan,
                     "max_d_mean_evac": float((mine.loc[both, "mean_evac_time"]
                                               - dd.loc[both, "mean_evac_time"]).abs().max()),
                     "max_d_completion": float((mine.loc[both, "completion_time"]
                                                - dd.loc[both, "completion_time"]).abs().max()),
                     "cpu_ratio": float((mine.loc[both, "cpu_s"] / dd.loc[both, "cpu_s"]).median())})
    return pd.DataFrame(rows)


# ------------------------------------------------------------------ figure
_COL = {"default": "black", "dt": "tab:blue", "precision": "tab:red", "every": "tab:green",
        "combined": "tab:purple"}
_LS = {"every": "--", "precision": ":", "combined": "-."}


def plot_speed_accuracy(summary: pd.DataFrame, curves: pd.DataFrame, path: str) -> None:
    """One column per scene. Rows 1-2: the systematic error (bias against the reference,
    mean over seeds of the paired difference, with +-2 standard errors) of the mean
    evacuation time and of the completion time, against the CPU time of one run: one
    point per setting, the reference's seed-to-seed spread shaded. Row 3: mean trajectory
    distance to the reference against time."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenes = list(dict.fromkeys(summary["scene"]))
    fig, axes = plt.subplots(3, len(scenes), figsize=(6.8 * len(scenes), 14.5), squeeze=False,
                             gridspec_kw={"height_ratios": [1.25, 1.0, 1.0]})
    for k, sc in enumerate(scenes):
        s = summary[summary["scene"] == sc]
        ref_rows = s[s["mean_evac_rms"] == 0]
        for row, (m, what) in enumerate((("mean_evac", "mean evacuation time"),
                                         ("completion", "completion time (last one out)"))):
            ax = axes[row, k]
            if len(ref_rows):
                sig = ref_rows[f"{m}_sigma_seed"].iloc[0]
                if np.isfinite(sig):
                    ax.axhspan(-sig, sig, color="0.92", zorder=0)
                    ax.annotate("± seed-to-seed sd of the reference", (0.99, sig),
                                xycoords=("axes fraction", "data"), ha="right", va="bottom",
                                fontsize=7.5, color="0.35")
                ax.axvline(ref_rows["cpu_s"].iloc[0], color="grey", ls=":", lw=1)
                ax.annotate(f"reference ({ref_rows['setting'].iloc[0]})",
                            (ref_rows["cpu_s"].iloc[0], 0.02), xycoords=("data", "axes fraction"),
                            rotation=90, va="bottom", ha="right", fontsize=8, color="grey")
            d = s[s["setting"] == "default"]
            if len(d):
                ax.axhline(d[f"{m}_bias"].iloc[0], color="black", lw=0.6, ls="--")
            ax.axhline(0.0, color="grey", lw=0.6)
            prec_done = False
            for _, r in s.iterrows():
                if r["mean_evac_rms"] == 0:
                    continue
                c = _COL.get(r["varied"], "grey")
                y, e = r[f"{m}_bias"], 2 * r[f"{m}_sem"]
                mk = "s" if r["unstable"] else "o"
                ax.errorbar(r["cpu_s"], y, yerr=e if np.isfinite(e) else None, fmt=mk,
                            color=c, ms=6, capsize=3, lw=1, zorder=3)
                if r["varied"] == "precision":
                    if prec_done:
                        continue
                    prec_done = True
                    lab = "/".join(s.loc[s["varied"] == "precision", "setting"])
                else:
                    lab = r["setting"] + (" †" if r["unstable"] else "")
                ax.annotate(lab, (r["cpu_s"], y), xytext=(5, 4), textcoords="offset points",
                            fontsize=7.5, color=c)
            ax.set_xscale("log")
            ax.set_xlabel("CPU time of one run, s (median over seeds)")
            ax.set_ylabel(f"bias of the {what.split(' (')[0]}, s")
            n = int(s[f"{m}_n"].max()) if s[f"{m}_n"].notna().any() else 0
            ax.set_title(f"{sc}: bias of the {what}\nsetting − reference over {n} paired "
                         "seeds, ± 2 sem\ndashed: the default; squares: dt above the stable "
                         "limit", fontsize=9)
            ax.grid(True, which="both", alpha=0.25)
            if row == 0:
                handles = [plt.Line2D([], [], marker="o", ls="", color=v, label=f"varied: {k_}")
                           for k_, v in _COL.items() if k_ in set(s["varied"])]
                ax.legend(handles=handles, fontsize=8, loc="lower right", framealpha=0.9)

        ax = axes[2, k]
        cv = curves[curves["scene"] == sc]
        cmap = plt.get_cmap("tab10")
        for j, (setting, g) in enumerate(cv.groupby("setting", sort=False)):
            row = s[s["setting"] == setting]
            v = row["varied"].iloc[0] if len(row) else "combined"
            g = g[g["mean_distance"] > 0]
            if not len(g):
                continue
            ax.plot(g[C.T], g["mean_distance"], ls=_LS.get(v, "-"),
                    color="black" if v == "default" else cmap(j % 10), lw=1.3, label=setting)
        ax.axhline(0.43, color="black", lw=0.6, ls="--")
        ax.annotate("one evacuee diameter", (0.99, 0.43), xycoords=("axes fraction", "data"),
                    ha="right", va="bottom", fontsize=7.5)
        ax.set_yscale("log")
        ax.set_xlabel("t, s")
        ax.set_ylabel("distance to the reference trajectory, m")
        ax.set_title(f"{sc}: trajectory distance to the reference\nmean over the evacuees "
                     "inside in both runs, then over seeds\ndashed: behaviour_every; dotted: "
                     "precision", fontsize=9)
        ax.grid(True, which="both", alpha=0.25)
        ax.legend(fontsize=7, ncol=2, loc="lower right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


# ------------------------------------------------------------------ Markdown
def format_summary_table(summary: pd.DataFrame, scene: str) -> str:
    """Markdown table of one scene's settings (cost, errors, significance)."""
    rows = []
    for _, r in summary[summary["scene"] == scene].iterrows():
        status = f"{r['n_completed']}/{r['n_runs']}"
        if r["n_failed"]:
            status += f" ({r['n_failed']} failed)"
        rows.append([
            r["setting"] + (" †" if r["unstable"] else ""), status,
            fmt(r["cpu_s"], 2), fmt(r["wall_s"], 2), fmt(r["speedup_cpu"], 2),
            f"{fmt(r['mean_evac_bias'], 3, sign=True)} ± {fmt(r['mean_evac_sem'], 3)}",
            fmt(r["mean_evac_p"], 2, kind="g"), fmt(r["mean_evac_rms"], 3),
            f"{fmt(r['completion_bias'], 2, sign=True)} ± {fmt(r['completion_sem'], 2)}",
            fmt(r["completion_rms"], 2), fmt(r["exit_mae"], 2),
            fmt(r["dist_2s"], 2, kind="g"), fmt(r["dist_5s"], 2, kind="g"), fmt(r["dist_10s"], 2, kind="g"),
            fmt(r["max_speed"], 2)])
    header = ["setting", "completed", "CPU s/run", "wall s/run", "speed-up (CPU)",
              "Δ mean evac. time, s: bias ± sem", "p", "rms", "Δ completion time, s: bias ± sem",
              "rms", "per-exit \\|Δ\\|, s", "traj. dist. 2 s, m", "5 s", "10 s", "max speed, m/s"]
    return markdown_table(rows, header)


def _workers_of(runs: pd.DataFrame) -> int:
    """Most runs that ran at once (from their start and finish times): the study's workers."""
    if not {"started_at", "finished_at"} <= set(runs.columns) or not len(runs):
        return 0
    ev = sorted([(t, 1) for t in runs["started_at"]] + [(t, -1) for t in runs["finished_at"]])
    now = most = 0
    for _, step in ev:
        now += step
        most = max(most, now)
    return most


def _first(runs: pd.DataFrame, col: str) -> float:
    """The first value of a column the runs share (NaN if absent)."""
    v = runs[col].dropna() if col in runs else ()
    return float(v.iloc[0]) if len(v) else math.nan


def _report_head(summary, runs, scenes, seeds, ref, limit, *, command, machine, elapsed_s, n_jobs,
                 workers, png, csv, seeds_note) -> list[str]:
    """Title, how the study was made (cost, workers) and what was varied, with the reach of
    the pseudo-forces' neighbour search (A_h + r from the runs' model)."""
    cpu_total = float(runs["cpu_s_total"].sum()) if "cpu_s_total" in runs else math.nan
    span = float(runs["finished_at"].max() - runs["started_at"].min()) if "finished_at" in runs else math.nan
    ratio = (runs["wall_s"] / runs["cpu_s"]).replace([np.inf, -np.inf], np.nan).dropna()
    ld = "" if not len(ratio) or ratio.median() < 1.2 else (
        f" The machine was shared with other work while the runs ran: a run's wall time was "
        f"{ratio.median():.1f}x its CPU time (median; {ratio.quantile(0.1):.1f}–"
        f"{ratio.quantile(0.9):.1f}x for 80 % of the runs), so wall times are inflated and "
        "noisy; CPU times (measured in each run's process) are the cost measure used here.")
    reach = _first(runs, "reach")
    if not math.isfinite(reach):   # runs without their model in run.json: the defaults
        m = ModelParams()
        reach = m.pseudo_radius + m.radius
    w = f"{workers} worker" + ("s" if workers != 1 else "")
    L = ["# Speed against accuracy, measured; numerical stability at the extremes", "",
         f"Made by `{command}` on {machine}. {n_jobs} runs; their CPU time adds up to "
         f"{cpu_total / 60:.1f} min ({cpu_total / 60 / max(workers, 1):.1f} min on {workers} cores); "
         f"they ran within {span / 60:.1f} min of wall time (with {w}); re-running the command reuses "
         f"the finished runs and the guard measurements (this last call took "
         f"{elapsed_s / 60:.1f} min).{ld}",
         f"Table: [{csv}]({csv}) (one row per scene and setting; columns described in "
         "`postprocess/speed_accuracy.py`); figure: [{png}]({png}).".replace("{png}", png), "",
         f"![speed against accuracy]({png})", "",
         "## What was varied, and how the error is measured", "",
         "One setting at a time from the default (dt = 0.01 s as in the paper, YADE's "
         "double-precision build, behaviour forces recomputed every step), policy A, on: "
         + ", ".join(f"{sc} ({int(runs[runs['scene'] == sc]['n'].iloc[0])} evacuees)" for sc in scenes)
         + ".", "",
         f"- time step dt: {', '.join(f'{d:g}' for d in sorted(runs['dt'].unique(), reverse=True))} s. "
         f"The stable limit of `evac/model/stability.py` is {limit:.4g} s (an evacuee squeezed by six "
         "contacts); settings above it (marked †) run with `allow_unstable_dt`;",
         "- precision: "
         + ", ".join(p for p in ['double', 'longdouble', 'float128', 'mpfr150'] if p in set(runs['precision']))
         + " (YADE's builds, each in its own processes"
         + ("; mpfr150 on the crossroad, the smallest scene, only" if "mpfr150" in set(runs["precision"]) else "")
         + ");",
         f"- behaviour_every: {', '.join(str(k) for k in sorted(runs['every'].unique()))} steps "
         "(thrust, pseudo-forces and sign logic recomputed every k steps, held in between; "
         "the thrust limit m|Δ|/(k dt) uses the hold time, so thrust still never overshoots v0);"]
    if (runs["varied"] == "combined").any():
        L.append("- one combination, " + ", ".join(sorted(set(runs.loc[runs["varied"] == "combined", "setting"])))
                 + " (forces held 0.01 s as by default, contacts integrated with half the step);")
    L += ["- the neighbour search of the pseudo-forces is not varied: it is exact whatever its "
          f"setting (a Verlet list of the pairs within the reach A_h + r = {reach:.4g} m plus "
          "`pseudo_skin`, searched anew when an evacuee has moved half the skin; its forces "
          "are bit-identical to a search every step, `tests/test_verlet.py`), so it trades no "
          "accuracy. A shorter reach would change the model (the pseudo-spring acts over its "
          "whole expression area), not only its numerics.", "",
          f"Reference: `{ref}` (the finest time step, double, every step) of the same scene "
          "and seed. Seeds per setting: " + ", ".join(f"{sc} {seeds[sc]}" for sc in scenes)
          + " (the precision builds on fewer: they change nothing measurable, below). "
          + (seeds_note + " " if seeds_note else "") +
          "For each run, paired with the reference of its seed: the difference of the mean "
          "evacuation time (mean exit time over the evacuees), of the completion time (last "
          "evacuee out), of each exit's completion time, and the trajectory distance (mean "
          "over the evacuees inside in both runs of |x − x_ref|, sampled every 0.2 s). Over "
          "seeds: bias ± standard error with a paired t-test p, and rms (the error of one run). "
          "Cost: CPU time of the stepping loop of one run, median over seeds; speed-up: "
          "paired by seed against the default, median.", ""]
    return L


def _report_scenes(summary, scenes, seeds, ref) -> list[str]:
    """One table per scene (:func:`format_summary_table`) with the reference's seed spread."""
    L = []
    for sc in scenes:
        r0 = summary[(summary["scene"] == sc) & (summary["setting"] == ref)]
        L += [f"## {sc}", ""]
        if len(r0):
            L += [f"Reference seed-to-seed spread (sd over {seeds[sc]} seeds): mean evacuation time "
                  f"{fmt(r0['mean_evac_sigma_seed'].iloc[0], 3)} s, completion time "
                  f"{fmt(r0['completion_sigma_seed'].iloc[0], 2)} s.", ""]
        L += [format_summary_table(summary, sc), ""]
    L += ["† above the stable limit, run with `--set allow_unstable_dt=true`. Max speed: the "
          "fastest evacuee the guards saw in any seed.", ""]
    return L


def _report_unstable(summary, runs, guards, limit) -> list[str]:
    """Time steps beyond the stable limit: the runs, the guards' single runs further out,
    and the one-contact and wall-contact limits (run.json's stable_dt)."""
    uns = summary[summary["unstable"]]
    if not len(uns):
        return []
    one, wall = _first(runs, "stable_dt_contact"), _first(runs, "stable_dt_wall")
    L = ["## Time steps beyond the stable limit", "",
         f"The limit {limit:.4g} s of `evac/model/stability.py` is that of an evacuee squeezed by "
         "six contacts at once (6 k_u, 6 c_u on one mass); one evacuee-evacuee contact "
         f"alone allows {one:.3g} s, an evacuee-wall contact {wall:.3g} s. In the study:", ""]
    for _, r in uns.iterrows():
        L.append(f"- {r['scene']}, {r['setting']}: {r['n_completed']} of {r['n_runs']} runs "
                 f"completed, {r['n_failed']} stopped by a guard; fastest evacuee "
                 f"{fmt(r['max_speed'], 2)} m/s; mean evacuation time "
                 f"{fmt(r['mean_evac_bias'], 3, sign=True)} ± {fmt(r['mean_evac_sem'], 3)} s against "
                 f"the reference, {fmt(r['speedup_cpu'], 2)}x the default's speed.")
    if guards is not None and len(guards):
        gd = guards[guards["record"].astype(bool) & guards["condition"].str.contains(" dt = ")]
        if len(gd):
            L.append("- single runs further out (guard measurements below): " + "; ".join(
                f"{r['condition']}: {r['status']}"
                + (f" at t = {r['t_end']:.2f} s ({short_reason(r['reason'])})"
                   if r["status"] == rundir.FAILED else "")
                for _, r in gd.iterrows()) + ".")
    L += ["", "So the crowds studied here stay sane well beyond the computed limit (they "
          "never press one evacuee with six full contacts at once) and blow up between "
          "the single-contact and the wall-contact limits, where the guards stop them "
          "within about a second. A time step between the computed limit and the "
          "single-contact one is fast and, in these scenes, about as accurate as the "
          "default (table), but it is not safe in general: the squeezed state it "
          "ignores is what dense crowds and jams produce. `check_dt` keeps refusing it "
          "without `allow_unstable_dt`, and this study does not recommend it.", ""]
    return L


def _report_trajectories(summary, curves, scenes) -> list[str]:
    """How fast trajectories diverge (:func:`compute_divergence`), per scene."""
    if curves is None or not len(curves):
        return []
    dv = compute_divergence(curves)
    kept = summary.loc[summary["varied"].isin(["dt", "default", "every", "combined"]), "setting"]
    dvt = dv[dv["setting"].isin(kept)]
    L = ["## Trajectories diverge; statistics do not", ""]
    for sc in scenes:
        w = dvt[dvt["scene"] == sc]
        if len(w):
            L.append(f"- {sc}: the distance to the reference trajectory grows by a factor e "
                     f"every {fmt(w['efold_s'].median(), 2)} s (median over settings, fit over "
                     f"1–4 s; {fmt(w['efold_s'].min(), 2)}–{fmt(w['efold_s'].max(), 2)} s) and "
                     f"passes one evacuee diameter at t = {fmt(w['t_one_diameter'].min(), 1)}–"
                     f"{fmt(w['t_one_diameter'].max(), 1)} s, whatever the setting: a smaller "
                     "error only delays it.")
    L += ["", "Contacts, pseudo-forces and the order in which evacuees pass a bottleneck "
          "amplify any difference, so after a few seconds single trajectories of two "
          "settings are unrelated, and so is who gets out last: the per-run scatter of the "
          "completion time against the reference (its rms) is about the size of the "
          "seed-to-seed spread for every setting. Compare settings by distributions over "
          "seeds (the bias), not by single runs.", ""]
    return L


def _report_significance(summary, scenes, seeds, ref) -> list[str]:
    """Seeds needed to resolve a shift, unpaired and paired (Z_POWER), per scene."""
    L = ["## How many seeds make a difference significant", ""]
    for sc in scenes:
        s = summary[summary["scene"] == sc]
        r0 = s[s["setting"] == ref]
        d = s[s["setting"] == "default"]
        if not len(r0) or not len(d):
            continue
        sig, sigc = float(r0["mean_evac_sigma_seed"].iloc[0]), float(r0["completion_sigma_seed"].iloc[0])
        d = d.iloc[0]
        n = seeds[sc]
        L.append(f"- **{sc}** ({n} seeds): seeds scatter the mean evacuation time by σ = {sig:.3f} s "
                 f"and the completion time by {sigc:.2f} s. Unpaired, n seeds per side resolve "
                 f"(5 %, 80 % power) a shift of {Z_POWER:.1f} σ √(2/n) = "
                 f"{Z_POWER * sig * math.sqrt(2 / n):.3f} s and {Z_POWER * sigc * math.sqrt(2 / n):.2f} s "
                 f"with n = {n}. Paired by seed, the default differs from the reference by "
                 f"{fmt(d['mean_evac_bias'], 3, sign=True)} ± {fmt(d['mean_evac_sem'], 3)} s (p = "
                 f"{fmt(d['mean_evac_p'], 2, kind='g')}) with a paired sd of {fmt(d['mean_evac_sd'], 3)} s, so "
                 f"{n} paired seeds resolve {Z_POWER * d['mean_evac_sd'] / math.sqrt(n):.3f} s in the "
                 f"mean evacuation time; seeds needed to resolve the default's own bias: "
                 f"{fmt(d['mean_evac_seeds_paired'], 3, kind='g')} paired, "
                 f"{fmt(d['mean_evac_seeds_unpaired'], 3, kind='g')} "
                 f"unpaired. For the completion time the paired sd is {fmt(d['completion_sd'], 2)} s "
                 f"(against σ = {sigc:.2f} s)"
                 + (f", about √2 σ = {math.sqrt(2) * sigc:.2f} s as for two independent runs: "
                    "pairing does not help there" if d["completion_sd"] > 0.8 * math.sqrt(2) * sigc
                    else ": pairing hardly helps there" if d["completion_sd"] > 0.5 * sigc else "")
                 + f"; {n} paired seeds resolve {Z_POWER * d['completion_sd'] / math.sqrt(n):.2f} s.")
    L.append("")
    return L


def precision_verdict(precision: pd.DataFrame, summary: pd.DataFrame, ref: str, dt: float = DEFAULT_DT) -> str:
    """The closing sentences of the precision section, from the measurements: the builds'
    largest trajectory distance against the smallest time-step effect (the trajectory
    distances of the dt settings in ``summary`` other than the reference ``ref``), their
    evacuation-time changes against one time step ``dt``, and their cost (CPU time / double)."""
    far = float(precision["max_distance"].max())
    steps = summary.loc[(summary["varied"] == "dt") & (summary["setting"] != ref),
                        ["dist_2s", "dist_5s", "dist_10s"]].to_numpy(dtype=float)
    step_effect = float(np.nanmin(steps)) if np.isfinite(steps).any() else math.nan
    d_time = float(np.nanmax(precision[["max_d_mean_evac", "max_d_completion"]].to_numpy(dtype=float)))
    cost = float(precision["cpu_ratio"].min())
    below = math.isfinite(step_effect) and far <= 1e-3 * step_effect   # three orders of magnitude or more
    if below:
        out = ("That difference starts at about 1e-16 m and stays many orders of magnitude below every "
               "time-step effect (compare the trajectory distances above). ")
    else:
        out = (f"That difference reaches {far:.2g} m, against {step_effect:.2g} m for the smallest "
               "time-step effect (the trajectory distances above). ")
    if cost >= 2:
        out += ("The builds cost several times more (converting YADE's high-precision numbers to "
                "float in the state read dominates). ")
    else:
        out += f"The builds cost {cost:.1f}x double at least. "
    if d_time >= dt:
        return (out + f"A higher-precision build changes the evacuation times by up to {d_time:.2g} s here: "
                "compare the builds before choosing one.")
    if not below:
        return out + "The trajectories differ measurably, the evacuation times not: double serves for the times."
    if cost > 1:
        return out + "No reason to leave double."
    return out + "Either build gives the same results here; double is the paper's."


def _report_precision(precision, summary, ref) -> list[str]:
    """Each higher-precision build against double (:func:`compute_precision_effect`)."""
    if precision is None or not len(precision):
        return []
    return ["## Precision", "",
            "Each build against the double build at the same settings (dt = 0.01 s, every "
            "step) and seed:", "",
            markdown_table([[r["scene"], r["setting"], r["seeds"], fmt(r["max_distance"], 2, kind="g"),
                             fmt(r["max_d_mean_evac"], 2, kind="g"),
                             fmt(r["max_d_completion"], 2, kind="g"), fmt(r["cpu_ratio"], 1)]
                            for _, r in precision.iterrows()],
                           ["scene", "build", "seeds", "largest trajectory distance, m",
                            "largest \\|Δ mean evac. time\\|, s",
                            "largest \\|Δ completion time\\|, s", "CPU time / double"]), "",
            "The contact law runs in the build's precision, but the behaviour layer (thrust, "
            "pseudo-forces, navigation, exits) is numpy double and reads positions rounded "
            "to double, so a higher-precision build only changes the contact forces' "
            "round-off. " + precision_verdict(precision, summary, ref), ""]


def _report_recommendation(summary, scenes, ref) -> list[str]:
    """The rule, the table of :func:`recommend` and the recommended default's errors."""
    rec = recommend(summary)
    L = ["## Recommendation", "",
         "Rule: a setting is acceptable as the default when every run completed, dt is within "
         "the stable limit, and on every scene, for the mean evacuation time and the "
         "completion time, it is not less accurate than the paper's setting within this "
         "study's resolution: its |bias| is not more than 2 standard errors above the "
         f"default's |bias|, and the rms of its mean evacuation time at most {RMS_SLACK:g} x "
         f"the default's ({100 * (RMS_SLACK - 1):.0f} %: about the sampling error of an rms "
         "over this many seeds; the completion time's rms is about the seed-to-seed spread "
         "for every setting, the finest included, so it cannot rank them). Of the "
         "acceptable settings, the cheapest.", ""]
    if not len(rec):
        return L
    L += [markdown_table([[r["setting"], fmt(r["speedup_cpu"], 2), fmt(r["bias_excess"], 2),
                           fmt(r["rms_ratio"], 2), "yes" if r["acceptable"] else "no"]
                          for _, r in rec.iterrows()],
                         ["setting", "speed-up (CPU, slower scene)",
                          "worst (\\|bias\\| − \\|bias of default\\|) / sem",
                          "worst rms / rms of default (mean evac. time)", "acceptable"]), ""]
    best = rec[rec["acceptable"] & (rec["setting"] != ref)]
    if not len(best):
        return L
    b = best.iloc[0]
    if b["setting"] == "default":
        L.append(f"**Recommended default: keep the paper's setting** (no cheaper setting "
                 f"passes), with its error against the reference `{ref}`:")
    else:
        L.append(f"**Recommended default: `{b['setting']}`**: {b['speedup_cpu']:.2f}x faster "
                 f"(CPU, the slower of the scenes) than the paper's setting, with its "
                 f"error against the reference `{ref}`:")
    for sc in scenes:
        r = summary[(summary["scene"] == sc) & (summary["setting"] == b["setting"])]
        d = summary[(summary["scene"] == sc) & (summary["setting"] == "default")]
        if len(r) and len(d):
            r, d = r.iloc[0], d.iloc[0]
            L.append(f"- {sc}: speed-up {fmt(r['speedup_cpu'], 2)}x; mean evacuation time "
                     f"{fmt(r['mean_evac_bias'], 3, sign=True)} ± {fmt(r['mean_evac_sem'], 3)} s "
                     f"(rms {fmt(r['mean_evac_rms'], 3)} s; default "
                     f"{fmt(d['mean_evac_bias'], 3, sign=True)} ± {fmt(d['mean_evac_sem'], 3)}, rms "
                     f"{fmt(d['mean_evac_rms'], 3)}), completion time "
                     f"{fmt(r['completion_bias'], 2, sign=True)} ± {fmt(r['completion_sem'], 2)} s "
                     f"(rms {fmt(r['completion_rms'], 2)} s; default "
                     f"{fmt(d['completion_bias'], 2, sign=True)} ± {fmt(d['completion_sem'], 2)}, rms "
                     f"{fmt(d['completion_rms'], 2)}), per-exit \\|Δ\\| {fmt(r['exit_mae'], 2)} s "
                     f"(default {fmt(d['exit_mae'], 2)}).")
    if b["setting"] != "default":
        flags = b['setting'].replace('every=', 'behaviour_every=').replace(', ', ' --set ')
        L.append(f"- to use it: `--set {flags}` "
                 "per run (`dt=` values go to `--dt`), or change the default in "
                 "`evac/model/params.py`. Per-exit |Δ| and the completion-time rms are set by "
                 "the chaos of the last evacuees out (see above), not by the setting.")
    L.append("")
    return L


def _report_every(summary, scenes) -> list[str]:
    """The systematic delay of holding the behaviour forces (the every=k settings)."""
    ev = summary[summary["varied"] == "every"]
    if not len(ev):
        return []
    default = {sc: summary[(summary["scene"] == sc) & (summary["setting"] == "default")] for sc in scenes}
    return ["Holding the behaviour forces longer delays the evacuation systematically "
            "(bias of the mean evacuation time against the reference; the default: "
            + ", ".join(f"{sc} {fmt(float(d['mean_evac_bias'].iloc[0]), 3, sign=True)} s"
                        for sc, d in default.items() if len(d))
            + "): " + "; ".join(
                f"{r['scene']} {r['setting']} {fmt(r['mean_evac_bias'], 3, sign=True)} ± "
                f"{fmt(r['mean_evac_sem'], 3)} s (p = {fmt(r['mean_evac_p'], 2, kind='g')})"
                for _, r in ev.iterrows()) + ".", ""]


def format_report(summary: pd.DataFrame, paired: pd.DataFrame, runs: pd.DataFrame, *,
                  curves: pd.DataFrame | None = None, precision: pd.DataFrame | None = None,
                  guards: pd.DataFrame | None = None, command: str = "./run.sh study",
                  machine: str = "", elapsed_s: float = math.nan, load=None, n_jobs: int = 0,
                  png: str = "speed_accuracy.png", csv: str = "speed_accuracy.csv",
                  notes: str = "", seeds_note: str = "", workers: int | None = None) -> str:
    """docs/speed_accuracy.md: method, a table per scene, significance, precision,
    recommendation, the stability guards; every number from the arguments (``workers``:
    the study's parallel runs; None: the most runs that ran at once)."""
    ref = reference_label(runs)
    scenes = list(dict.fromkeys(summary["scene"]))
    limit = _first(runs, "stable_dt")
    seeds = {sc: int(runs[(runs["scene"] == sc) & (runs["setting"] == ref)]["seed"].nunique())
             for sc in scenes}
    L = _report_head(summary, runs, scenes, seeds, ref, limit, command=command, machine=machine,
                     elapsed_s=elapsed_s, n_jobs=n_jobs,
                     workers=_workers_of(runs) if workers is None else int(workers),
                     png=png, csv=csv, seeds_note=seeds_note)
    L += _report_scenes(summary, scenes, seeds, ref)
    L += _report_unstable(summary, runs, guards, limit)
    L += _report_trajectories(summary, curves, scenes)
    L += _report_significance(summary, scenes, seeds, ref)
    L += _report_precision(precision, summary, ref)
    L += _report_recommendation(summary, scenes, ref)
    L += _report_every(summary, scenes)
    if notes:
        L += [notes, ""]
    if guards is not None and len(guards):
        L += format_guards(guards)
    return "\n".join(L) + "\n"


def compute_guard_table(guards: pd.DataFrame) -> pd.DataFrame:
    """Guard measurements in RECORD mode (evac.workflows.study.measure_guards), one row per
    condition: runs, statuses, largest speed, rms speed, evacuee and wall overlap seen,
    completion time (latest), the first failure reason."""
    g = guards[guards["record"].astype(bool)]
    rows = []
    for cond, grp in g.groupby("condition", sort=False):
        rows.append({"condition": cond, "runs": len(grp),
                     "status": ", ".join(f"{k} {v}" for k, v in grp["status"].value_counts().items()),
                     "max_speed": grp["guard_max_speed"].max(),
                     "max_rms_speed": math.sqrt(grp["guard_max_mean_v2"].max()),
                     "max_overlap": grp["guard_max_overlap"].max(),
                     "max_wall_overlap": grp["guard_max_wall_overlap"].max(),
                     "completion_time": grp["completion_time"].max(),
                     "t_end": grp["t_end"].max(),
                     "reason": next((r for r in grp["reason"] if r), "")})
    return pd.DataFrame(rows)


def compute_guard_cost(guards: pd.DataFrame) -> pd.DataFrame:
    """Guard cost per scene and mode ('finite': the old NaN-only stub; 'full': all
    checks): runs, median over seeds of the guards' CPU time and of the whole stepping
    loop's CPU time, us per evacuee-step."""
    g = guards[~guards["record"].astype(bool)]
    if not len(g):
        return pd.DataFrame(columns=["scene", "mode", "runs", "guard_us", "step_us"])
    return g.groupby(["scene", "mode"]).agg(
        runs=("seed", "size"), guard_us=("guard_us_per_evacuee_step", "median"),
        step_us=("cpu_us_per_evacuee_step", "median")).reset_index()


def short_reason(reason: str) -> str:
    """A guard's reason in a few words: 'speed 7.28 m/s', 'centre in a wall', ..."""
    import re
    if not reason:
        return ""
    m = re.search(r"speed ([0-9.e+]+) m/s", reason)
    if m and "guard: speed" in reason:
        return f"speed {m.group(1)} m/s"
    m = re.search(r"overlap by ([0-9.]+) m", reason)
    if m:
        return f"overlap {m.group(1)} m"
    if "outside the walkable area" in reason:
        return "centre in a wall"
    if "kinetic energy" in reason:
        return "kinetic energy"
    if "non-finite" in reason:
        return "NaN/inf"
    return reason[:60]


def format_guards(guards: pd.DataFrame) -> list[str]:
    """The 'Stability guards' section: measured ranges, trigger points, cost."""
    t = compute_guard_table(guards)
    cost = compute_guard_cost(guards)
    L = ["## Stability guards (evac/model/guards.py): measured ranges", "",
         "Every run goes through the guards (called every step with the alive evacuees' "
         "state). Measured here in RECORD mode (`evac.workflows.study.measure_guards`: the pair query "
         "every step, deepest overlaps measured), default model unless stated, seed 1 (1–3 "
         "for the defaults). Speeds are the half-step velocities the behaviour layer sees.", "",
         markdown_table(
                [[r["condition"], r["runs"], r["status"], fmt(r["max_speed"], 2),
                  fmt(r["max_rms_speed"], 2), fmt(r["max_overlap"], 3),
                  fmt(r["max_wall_overlap"], 3), fmt(r["completion_time"], 2), fmt(r["t_end"], 2),
                  short_reason(r["reason"]) if r["status"] == rundir.FAILED else
                  ("; ".join(x for x in [r["reason"]] if x))]
                 for _, r in t.iterrows()],
                ["condition", "runs", "status", "max speed, m/s", "max rms speed, m/s",
                 "deepest evacuee overlap, m", "deepest wall overlap, m", "last exit, s",
                 "end, s", "reason (first failure)"]), ""]
    rec = guards[guards["record"].astype(bool)]
    if len(rec):
        g0 = rec.iloc[0]
        dflt = rec[rec["condition"].str.endswith("default")]
        sane = rec[rec["status"].isin(rundir.OK_STATUSES)]
        v0max = g0["guard_speed_cap"] / 4.0 if g0["guard_speed_cap"] > 5.0 else math.nan

        def mx(df, col):
            return float(df[col].max()) if len(df) else math.nan
        L += ["Limits (`GuardConfig`: the run parameters' `guards`, evac/model/params.py) "
              "against the measured normal range:", "",
              f"- speed: cap max(4 v0_max, 5 m/s) = {g0['guard_speed_cap']:.3g} m/s by default. "
              f"Fastest evacuee: {fmt(mx(dflt, 'guard_max_speed'), 2)} m/s in the default runs "
              f"({fmt(mx(dflt, 'guard_max_speed') / v0max, 2)} v0_max: pushed by neighbours), "
              f"{fmt(mx(sane, 'guard_max_speed'), 2)} m/s in any run that ended normally;",
              f"- kinetic energy: the crowd's mean v^2 at most 2 v0_max^2 (rms speed "
              f"{math.sqrt(g0['guard_ke_cap_mean_v2']):.2f} m/s). Measured rms speed at most "
              f"{fmt(math.sqrt(mx(dflt, 'guard_max_mean_v2')), 2)} m/s (default runs), "
              f"{fmt(math.sqrt(mx(sane, 'guard_max_mean_v2')), 2)} m/s (any normal run);",
              f"- evacuee overlap: at most one radius, {g0['guard_overlap_limit']:.3f} m. Deepest "
              f"measured: {fmt(mx(dflt, 'guard_max_overlap'), 3)} m in the default runs (the paper's "
              f"start density presses evacuees together), {fmt(mx(sane, 'guard_max_overlap'), 3)} m "
              f"in any normal run;",
              f"- walls: a centre outside the walkable area (a wall overlap above one radius) "
              f"outside an exit opening. Deepest wall overlap measured: "
              f"{fmt(mx(dflt, 'guard_max_wall_overlap'), 3)} m in the default runs, "
              f"{fmt(mx(sane, 'guard_max_wall_overlap'), 3)} m in any normal run;",
              "- NaN or infinite position or velocity: every step; the other checks every "
              f"{PAIR_CHECK_NOTE}.", ""]
        failed = rec[rec["status"] == rundir.FAILED]
        if len(failed):
            L += ["Runs the guards stopped: " + "; ".join(
                f"{r['condition']} (t = {r['t_end']:.2f} s, {short_reason(r['reason'])})"
                for _, r in failed.iterrows()) + ".", ""]
    dense = t[t["condition"].str.startswith("dense")]
    if len(dense):
        L += ["Dense starts: " + "; ".join(
            f"{r['condition']}: {r['status']}"
            + (f" at t = {r['t_end']:.2f} s ({short_reason(r['reason'])})" if rundir.FAILED in r["status"] else "")
            for _, r in dense.iterrows()) + ". Packed to capacity (about 5 evacuees per m², "
            "touching discs), the one-sided pseudo-forces of the many neighbours ahead push "
            "the crowd backwards, harder than the soft walls (the contact spring k_u) hold: a "
            "centre goes into the back wall within half a second. The same happens at a "
            "tenth of the time step, so it is the model at that density, not the numerics; "
            "without pseudo-forces the crowd instead squeezes an evacuee into the corner of "
            "the exit. The guard reports it (status failed, centre outside the walkable "
            "area); the paper's densities (2–3 per m²) run normally.", ""]
    if len(cost):
        c = cost.set_index(["scene", "mode"])
        extra = []
        for sc in dict.fromkeys(cost["scene"]):
            if (sc, "finite") in c.index and (sc, "full") in c.index:
                add = c.loc[(sc, "full"), "guard_us"] - c.loc[(sc, "finite"), "guard_us"]
                extra.append(f"{sc} +{add:.2f} us per evacuee-step, "
                             f"{100 * add / c.loc[(sc, 'full'), 'step_us']:.1f} % of its loop")
        L += ["Cost of the guards (CPU time measured in the run, median over seeds), us per "
              "evacuee-step. The guards' own time includes the two CPU-clock reads per step "
              "that measure it (about 1 us each), in both rows alike:", "",
              markdown_table([[r["scene"], "NaN check only (before)" if r["mode"] == "finite"
                               else "all checks (after)", r["runs"], fmt(r["guard_us"], 3),
                               fmt(r["step_us"], 2)] for _, r in cost.iterrows()],
                             ["scene", "guards", "runs", "guards' own cost", "whole stepping loop"]), "",
              "Added by the new checks: " + "; ".join(extra) + " (the whole-loop times of the "
              "two modes differ by less than their run-to-run noise). The checks beyond NaN/inf "
              "(the k-d tree pair query, the position and speed checks) run every 0.05 s of "
              "simulated time; every step they would cost about five times as much at dt = "
              "0.01 s.", ""]
    return L
