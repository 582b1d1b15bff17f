"""How often signs switched and how full their routes got (docs/model.md §7, "Counts").

Reads run.json's ``signs`` summary of each run directory. DataFrame in, DataFrame out.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from evac.run import rundir
from .tables import fmt, markdown_table


def load_sign_summaries(run_dirs) -> pd.DataFrame:
    """One row per run, sign and route: policy, seed, sign, route exit, switches,
    redirected, decided, route_max, route_mean, share_above (of behaviour steps)."""
    rows = []
    for d in run_dirs:
        meta = rundir.read_run(d).meta
        s = meta.get("signs") or {}
        for sign, info in (s.get("signs") or {}).items():
            for exit_, r in info.get("routes", {}).items():
                rows.append({"policy": meta["policy"], "seed": int(meta["seed"]), "sign": sign,
                             "route": str(exit_), "switches": info["switches"],
                             "redirected": info["redirected"], "decided": info["decided"],
                             "route_max": r["max"], "route_mean": r["mean"],
                             "share_above": r["share_above_threshold"]})
    cols = ["policy", "seed", "sign", "route", "switches", "redirected", "decided",
            "route_max", "route_mean", "share_above"]
    return pd.DataFrame(rows, columns=cols)


def compute_sign_activity(df: pd.DataFrame) -> pd.DataFrame:
    """Per policy and sign, over trials: mean switches, mean redirected evacuees, the
    largest route count seen and the mean route count, and the share of trials in
    which the sign switched at least once."""
    if df.empty:
        return pd.DataFrame(columns=["policy", "sign", "trials", "switches_mean", "switched_share",
                                     "redirected_mean", "route_max", "route_mean"])
    per_sign = df.groupby(["policy", "seed", "sign"], sort=False).agg(
        switches=("switches", "first"), redirected=("redirected", "first"),
        route_max=("route_max", "max"), route_mean=("route_mean", "mean")).reset_index()
    out = per_sign.groupby(["policy", "sign"], sort=False).agg(
        trials=("seed", "nunique"), switches_mean=("switches", "mean"),
        switched_share=("switches", lambda s: float(np.mean(np.asarray(s) > 0))),
        redirected_mean=("redirected", "mean"), route_max=("route_max", "max"),
        route_mean=("route_mean", "mean")).reset_index()
    return out


def format_sign_activity(act: pd.DataFrame) -> str:
    """Markdown table of :func:`compute_sign_activity`."""
    rows = [[r["policy"], r["sign"], r["trials"], fmt(r["switches_mean"], 1),
             f"{100 * r['switched_share']:.0f} %", fmt(r["redirected_mean"], 1),
             int(r["route_max"]), fmt(r["route_mean"], 1)] for _, r in act.iterrows()]
    return markdown_table(rows, ["policy", "sign", "trials", "switches (mean)", "trials with a switch",
                                 "redirected (mean)", "largest route count", "mean route count"])
