"""The contact-stiffness study of ``./run.sh crowd-study`` (docs/crowd_forces.md "How the
figures depend on the contact stiffness"), from run directories only.

- :func:`overlap_stats` the overlaps and loads of one run from contacts.csv: over the
  evacuee-samples in contact (``n_contacts`` > 0), the largest, 99th percentile and median
  of ``overlap_max`` (m and as a fraction of the radius), the median, mean and 99th
  percentile of ``f_contact``; the mean total contact and wall load over the samples;
- :func:`load_study` one row per run: scene, stiffness factor, seed, status, completion
  time, the overlaps, the exposure (postprocess/compare.py :func:`exposure_of`) and the
  time of the peak contact force;
- :func:`summarize` per scene x factor: mean and spread over the seeds;
- :func:`format_study` its Markdown tables, :func:`plot_study` the figure.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pandas as pd

from evac import columns as C
from evac.run import rundir
from .compare import completion_of, exposure_of
from .tables import DASH, fmt, markdown_table

PERCENTILE = 99.0
# per-run figures summarised over the seeds: column -> (heading, digits)
FIGURES = {"overlap_max": ("max overlap (m)", 4), "overlap_p99": ("p99 overlap (m)", 4),
           "overlap_median": ("median overlap (m)", 4),
           "overlap_max_frac": ("max overlap / r", 2), "overlap_p99_frac": ("p99 overlap / r", 2),
           "f_contact_median": ("median f_contact (N)", 0), "f_contact_mean": ("mean f_contact (N)", 0),
           "f_contact_p99": ("p99 f_contact (N)", 0), "load_mean": ("mean total load (N)", 0),
           "wall_load_mean": ("mean wall load (N)", 0),
           "peak_contact": ("peak contact force (N)", 0), "t_peak_contact": ("peak at (s)", 1),
           "above_600": ("evacuee-s above 600 N", 1),
           "above_1100": ("evacuee-s above 1,100 N", 1), "peak_wall": ("peak wall force (N/m)", 0),
           "peak_pressure": ("peak pressure (1/s²)", 2), "completion": ("completion (s)", 2)}
OVERLAPS = ["overlap_max", "overlap_p99", "overlap_median", "overlap_max_frac", "overlap_p99_frac",
            "f_contact_median", "f_contact_mean", "f_contact_p99", "load_mean", "wall_load_mean"]
EXPOSURE_FIGURES = ["peak_contact", "above_600", "above_1100", "peak_wall", "peak_pressure"]
STUDY_COLUMNS = ["scene", "factor", "seed", "status", "kn", "cn", "dt", "behaviour_every", "n_evacuees",
                 "evacuated", "completion", "t_peak_contact", *OVERLAPS, *EXPOSURE_FIGURES, "run"]
# the two tables of the study: how deep and how loaded; the exposure and the time
LOAD_TABLE = ["overlap_max", "overlap_p99", "overlap_median", "f_contact_median", "f_contact_mean",
              "f_contact_p99", "load_mean", "wall_load_mean"]
EXPOSURE_TABLE = ["peak_contact", "t_peak_contact", "above_600", "above_1100", "peak_wall", "peak_pressure",
                  "completion"]


def overlap_stats(contacts: pd.DataFrame, radius: float, q: float = PERCENTILE) -> dict:
    """From contacts.csv: over the rows with n_contacts > 0 (the evacuee-samples in
    contact), the largest, the q-th percentile and the median of overlap_max (m; the first
    two also / radius), the median, mean and q-th percentile of f_contact (N); over the
    samples, the mean of the sum of f_contact over the evacuees (``load_mean``, N: every
    evacuee-evacuee contact counted on both) and of the sum of f_wall (``wall_load_mean``,
    N). NaN without rows in contact."""
    c = contacts[contacts[C.N_CONTACTS] > 0]
    if not len(c):
        return {k: math.nan for k in OVERLAPS}
    d = c[C.OVERLAP_MAX].to_numpy(float)
    f = c[C.F_CONTACT].to_numpy(float)
    mx, pq = float(d.max()), float(np.percentile(d, q))
    per_t = contacts.groupby(C.T)[[C.F_CONTACT, C.F_WALL]].sum()
    return {"overlap_max": mx, "overlap_p99": pq, "overlap_median": float(np.median(d)),
            "overlap_max_frac": mx / radius, "overlap_p99_frac": pq / radius,
            "f_contact_median": float(np.median(f)), "f_contact_mean": float(f.mean()),
            "f_contact_p99": float(np.percentile(f, q)), "load_mean": float(per_t[C.F_CONTACT].mean()),
            "wall_load_mean": float(per_t[C.F_WALL].mean())}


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
        r = rundir.Run(d, meta)
        ov = overlap_stats(r.contacts, float(model.get("radius", 0.215))) \
            if (Path(d) / rundir.CONTACTS_CSV).is_file() else overlap_stats(
                pd.DataFrame(columns=C.CONTACT_COLUMNS), 1.0)
        exposure = exposure_of(meta)
        rows.append({"scene": lab.get("scene", meta.get("scene")), "factor": lab.get("factor"),
                     "seed": int(meta.get("seed", 0)), "status": status, "kn": model.get("kn"),
                     "cn": model.get("cn"), "dt": meta.get("dt"), "behaviour_every": run.get("behaviour_every"),
                     "n_evacuees": meta.get("n_evacuees"), "evacuated": meta.get("evacuated"),
                     "completion": completion_of(meta), "t_peak_contact": exposure["peak_contact_t"], **ov,
                     **{k: v for k, v in exposure.items() if k in EXPOSURE_FIGURES}, "run": str(d)})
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
               "failed": int((~g["status"].isin(rundir.OK_STATUSES)).sum())}
        for f in FIGURES:
            v = ok[f].dropna()
            row[f], row[f + "_lo"], row[f + "_hi"] = (v.mean(), v.min(), v.max()) if len(v) else (math.nan,) * 3
        rows.append(row)
    return pd.DataFrame(rows)


def _cell(r, f) -> str:
    d = FIGURES[f][1]
    if not np.isfinite(r[f]):
        return DASH
    out = fmt(r[f], d)
    if r["n"] > 1 and r[f + "_hi"] > r[f + "_lo"]:
        out += f" ({fmt(r[f + '_lo'], d)}–{fmt(r[f + '_hi'], d)})"
    if f + "_frac" in r and np.isfinite(r[f + "_frac"]):
        out += f", {fmt(r[f + '_frac'], 2)} r"
    return out


def _sci(x) -> str:
    """9180.0 -> '9.18e3'."""
    if not np.isfinite(x) or x <= 0:
        return fmt(x)
    e = int(math.floor(math.log10(x)))
    return f"{x / 10 ** e:.3g}e{e}"


def format_study(summary: pd.DataFrame, figures=None) -> str:
    """Markdown table of :func:`summarize`: per scene x k_u the ``figures`` (default
    :data:`LOAD_TABLE`), mean over the seeds with (min–max) when they differ, overlaps also
    as a fraction of the radius r; ``*`` on the completion time: some runs timed out."""
    figures = list(figures or LOAD_TABLE)
    rows = []
    for _, r in summary.iterrows():
        comp = [(_cell(r, f) + (" *" if f == "completion" and r["timeouts"] else "")) for f in figures]
        rows.append([r["scene"], f"×{r['factor']:g}", _sci(r["kn"]), f"{r['dt']:g}", r["n"], *comp])
    return markdown_table(rows, ["scene", "k_u", "k_u (N/m)", "dt (s)", "runs", *(FIGURES[f][0] for f in figures)],
                          align=["l", "r", "r", "r", "r"] + ["r"] * len(figures))


def plot_study(study: pd.DataFrame, path) -> str:
    """Six panels against the stiffness factor (log axes), one colour per scene (mean over
    the seeds, each seed a dot): the overlaps as a fraction of the radius (max solid, p99
    dashed, median dotted), f_contact of the evacuees in contact (median dotted, mean
    solid, p99 dashed), the peak contact force, the peak wall force per metre, the
    evacuee-seconds above 600 N (solid) and 1,100 N (dotted), the completion time.
    Returns path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    ok = study[study["status"].isin(rundir.OK_STATUSES)].copy()
    ok["overlap_median_frac"] = ok["overlap_median"] / (ok["overlap_max"] / ok["overlap_max_frac"])
    fig, axes = plt.subplots(2, 3, figsize=(14, 7.5))
    panels = [(axes[0, 0], [("overlap_max_frac", "-"), ("overlap_p99_frac", "--"), ("overlap_median_frac", ":")],
               "overlap / radius (max, p99, median)", True),
              (axes[0, 1], [("f_contact_mean", "-"), ("f_contact_p99", "--"), ("f_contact_median", ":")],
               "f_contact in contact, N (mean, p99, median)", True),
              (axes[0, 2], [("peak_contact", "-")], "peak contact force (N)", True),
              (axes[1, 0], [("peak_wall", "-")], "peak wall force (N/m)", True),
              (axes[1, 1], [("above_600", "-"), ("above_1100", ":")], "evacuee-seconds above 600 N, 1,100 N", False),
              (axes[1, 2], [("completion", "-")], "completion time (s)", False)]
    scenes = list(dict.fromkeys(ok["scene"]))
    for ax, cols, ylabel, logy in panels:
        for i, sc in enumerate(scenes):
            g = ok[ok["scene"] == sc]
            for j, (col, ls) in enumerate(cols):
                m = g.groupby("factor")[col].mean().sort_index()
                ax.plot(m.index, m.to_numpy(), ls=ls, marker="o", ms=3, color=f"C{i}",
                        label=sc if j == 0 else None)
                ax.scatter(g["factor"], g[col], s=8, color=f"C{i}", alpha=0.4)
        ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
        else:
            ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_xlabel("k_u / 9.18e3 N/m")
        ax.set_title(ylabel, fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle("Crowd forces against contact stiffness (c_u scaled to keep the damping ratio, dt / ⌈√s⌉)",
                 fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
