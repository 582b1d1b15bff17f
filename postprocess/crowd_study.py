"""The contact-stiffness study of ``./run.sh crowd-study`` (issue 16, item 5;
docs/crowd_forces.md), from run directories only.

- :func:`overlap_stats` the overlaps of one run from contacts.csv: over the evacuee-samples
  in contact (``n_contacts`` > 0), the largest and the 99th percentile of ``overlap_max``
  (m and as a fraction of the radius), and the mean ``f_contact`` over them;
- :func:`load_study` one row per run: scene, stiffness factor, seed, status, completion
  time, the overlaps, the exposure (postprocess/compare.py :func:`exposure_of`) and the
  time of the peak contact force;
- :func:`summarize` per scene x factor: mean and spread over the seeds;
- :func:`format_study` its Markdown table, :func:`plot_study` the figure.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from evac import columns as C
from evac.run import rundir
from .compare import exposure_of
from .tables import DASH, fmt, markdown_table

PERCENTILE = 99.0
# per-run figures summarised over the seeds: column -> (heading, digits)
FIGURES = {"overlap_max": ("max overlap (m)", 3), "overlap_p99": ("p99 overlap (m)", 3),
           "overlap_max_frac": ("max overlap / r", 2), "overlap_p99_frac": ("p99 overlap / r", 2),
           "f_contact_mean": ("mean f_contact in contact (N)", 0),
           "peak_contact": ("peak contact force (N)", 0), "above_600": ("evacuee-s above 600 N", 1),
           "above_1100": ("evacuee-s above 1,100 N", 1), "peak_wall": ("peak wall force (N/m)", 0),
           "peak_pressure": ("peak pressure (1/s²)", 2), "completion": ("completion (s)", 2)}
OVERLAPS = ["overlap_max", "overlap_p99", "overlap_max_frac", "overlap_p99_frac", "f_contact_mean"]
EXPOSURE_FIGURES = ["peak_contact", "above_600", "above_1100", "peak_wall", "peak_pressure"]
STUDY_COLUMNS = ["scene", "factor", "seed", "status", "kn", "cn", "dt", "behaviour_every", "n_evacuees",
                 "evacuated", "completion", "t_peak_contact", *OVERLAPS, *EXPOSURE_FIGURES, "run"]


def overlap_stats(contacts: pd.DataFrame, radius: float, q: float = PERCENTILE) -> dict:
    """Over the rows of contacts.csv with n_contacts > 0: the largest and the q-th
    percentile of overlap_max (m, and / radius) and the mean f_contact (N); NaN without
    such rows."""
    c = contacts[contacts[C.N_CONTACTS] > 0]
    if not len(c):
        return {"overlap_max": math.nan, "overlap_p99": math.nan, "overlap_max_frac": math.nan,
                "overlap_p99_frac": math.nan, "f_contact_mean": math.nan}
    d = c[C.OVERLAP_MAX].to_numpy(float)
    mx, pq = float(d.max()), float(np.percentile(d, q))
    return {"overlap_max": mx, "overlap_p99": pq, "overlap_max_frac": mx / radius,
            "overlap_p99_frac": pq / radius, "f_contact_mean": float(c[C.F_CONTACT].mean())}


def load_study(run_dirs, labels: dict) -> pd.DataFrame:
    """One row per run directory with a run.json (:data:`STUDY_COLUMNS`); ``labels``
    {run_dir: {"scene": ..., "factor": ...}}. A run without contacts.csv has its overlaps
    and exposure missing (NaN)."""
    rows = []
    for d in run_dirs:
        meta = rundir.read_run_json(d)
        if meta is None:
            continue
        lab = labels.get(str(d), {})
        model, run = meta.get("model") or {}, meta.get("run") or {}
        status = str(meta.get("status", ""))
        comp = meta.get("completion_time")
        if status == rundir.TIMEOUT:
            comp = meta.get("t_end", comp)
        r = rundir.Run(d, meta)
        ov = overlap_stats(r.contacts, float(model.get("radius", 0.215))) \
            if (Path(d) / rundir.CONTACTS_CSV).is_file() else overlap_stats(
                pd.DataFrame(columns=C.CONTACT_COLUMNS), 1.0)
        peak = (meta.get("crowd_forces") or {}).get("peak_contact") or {}
        rows.append({"scene": lab.get("scene", meta.get("scene")), "factor": lab.get("factor"),
                     "seed": int(meta.get("seed", 0)), "status": status, "kn": model.get("kn"),
                     "cn": model.get("cn"), "dt": meta.get("dt"), "behaviour_every": run.get("behaviour_every"),
                     "n_evacuees": meta.get("n_evacuees"), "evacuated": meta.get("evacuated"),
                     "completion": math.nan if comp is None else float(comp),
                     "t_peak_contact": peak.get("t", math.nan), **ov,
                     **{k: v for k, v in exposure_of(meta).items() if k in EXPOSURE_FIGURES}, "run": str(d)})
    return pd.DataFrame(rows, columns=STUDY_COLUMNS)


def summarize(study: pd.DataFrame) -> pd.DataFrame:
    """Per scene x factor (finished runs): n, timeouts, failed, and per figure of
    :data:`FIGURES` the mean, min and max over the seeds (``<figure>``, ``<figure>_lo``,
    ``<figure>_hi``)."""
    rows = []
    for (sc, k), g in study.groupby(["scene", "factor"], sort=False):
        ok = g[g["status"].isin(rundir.OK_STATUSES)]
        row = {"scene": sc, "factor": k, "kn": g["kn"].iloc[0], "cn": g["cn"].iloc[0], "dt": g["dt"].iloc[0],
               "n": len(ok), "timeouts": int((g["status"] == rundir.TIMEOUT).sum()),
               "failed": int((~g["status"].isin(rundir.OK_STATUSES)).sum()),
               "t_peak_contact": ok["t_peak_contact"].median()}
        for f in FIGURES:
            v = ok[f].dropna()
            row[f], row[f + "_lo"], row[f + "_hi"] = (v.mean(), v.min(), v.max()) if len(v) else (math.nan,) * 3
        rows.append(row)
    return pd.DataFrame(rows)


def _cell(r, f) -> str:
    d = FIGURES[f][1]
    if not np.isfinite(r[f]):
        return DASH
    if r["n"] > 1 and r[f + "_hi"] > r[f + "_lo"]:
        return f"{fmt(r[f], d)} ({fmt(r[f + '_lo'], d)}–{fmt(r[f + '_hi'], d)})"
    return fmt(r[f], d)


def format_study(summary: pd.DataFrame, figures=None) -> str:
    """Markdown table of :func:`summarize`: per scene x k_u the figures, mean over the seeds
    with (min–max) when they differ; ``*`` on the completion time: some runs timed out."""
    figures = list(figures or FIGURES)
    rows = []
    for _, r in summary.iterrows():
        comp = [(_cell(r, f) + (" *" if f == "completion" and r["timeouts"] else "")) for f in figures]
        rows.append([r["scene"], f"×{r['factor']:g}", f"{r['kn']:.4g}", f"{r['dt']:g}", r["n"], *comp])
    return markdown_table(rows, ["scene", "k_u", "k_u (N/m)", "dt (s)", "runs", *(FIGURES[f][0] for f in figures)],
                          align=["l", "r", "r", "r", "r"] + ["r"] * len(figures))


def plot_study(study: pd.DataFrame, path) -> str:
    """Four panels against the stiffness factor (log axis), one line per scene (mean over
    the seeds, each seed a dot): the overlaps as a fraction of the radius (max solid, p99
    dashed), the peak contact force, the evacuee-seconds above 600 N, the completion
    time. Returns path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = study[study["status"].isin(rundir.OK_STATUSES)]
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5))
    panels = [(axes[0, 0], [("overlap_max_frac", "-", "max"), ("overlap_p99_frac", "--", "p99")],
               "overlap / radius"),
              (axes[0, 1], [("peak_contact", "-", None)], "peak contact force (N)"),
              (axes[1, 0], [("above_600", "-", ">600 N"), ("above_1100", ":", ">1,100 N")], "evacuee-seconds"),
              (axes[1, 1], [("completion", "-", None)], "completion time (s)")]
    scenes = list(dict.fromkeys(ok["scene"]))
    for ax, cols, ylabel in panels:
        for i, sc in enumerate(scenes):
            g = ok[ok["scene"] == sc]
            for col, ls, tag in cols:
                m = g.groupby("factor")[col].mean().sort_index()
                ax.plot(m.index, m.to_numpy(), ls=ls, marker="o", color=f"C{i}",
                        label=sc if tag is None else f"{sc} ({tag})")
                ax.scatter(g["factor"], g[col], s=10, color=f"C{i}", alpha=0.4)
        ax.set_xscale("log")
        ax.set_xlabel("contact stiffness k_u / 9.18e3 N/m")
        ax.set_ylabel(ylabel)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Crowd forces against contact stiffness (c_u scaled to keep the damping ratio)", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return str(path)
