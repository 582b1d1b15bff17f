"""More of ``./run.sh compare``'s metrics (docs/strategies.md), each ``compute_*`` a DataFrame in
and out, apart from its ``format_*`` (Markdown) and ``plot_*``:

- :func:`compute_gap_split` the gap to the lower bound split in two (per seed, then the mean):
  what the movement model loses, O against the bound (O follows the plan of the bound,
  docs/model.md §7 eq. 7.2, §13), and what a strategy loses, A (and the best real strategy)
  against O;
- :func:`compute_congestion` IMO MSC.1/Circ.1533's congestion criterion (local density above
  4 /m² for more than 10 % of the evacuation time; run.json ``crowd_forces.congestion``,
  evac/model/crowd_forces.py);
- :func:`compute_exit_balance` exit-use balance per run: the Gini coefficient of the exits'
  counts (0: every exit the same load, 1 - 1/E: everyone through one) and the busiest exit's
  share over the mean share E / sum (1: balanced; E: one exit takes all);
- :func:`compute_egress_curve` evacuees out against time, the mean over the seeds with its
  95 % confidence interval (t distribution), and :func:`plot_egress_curves`.

:func:`load_passings` reads what they need from the run directories (agents.csv, run.json).
"""
from __future__ import annotations

import math

import numpy as np
import pandas as pd

from evac import columns as C
from evac.model.crowd_forces import CONGESTED_DENSITY, CONGESTED_SHARE
from evac.run import rundir
from .tables import fmt, fmt_pm, markdown_table

ORACLE = "O"
BASELINE = "A"
CONFIDENCE = 0.95
KEYS = ["scenario", "condition", "policy", "seed"]


# ------------------------------------------------------------------ loading
def load_passings(runs: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """From the finished runs of ``runs`` (postprocess/compare.py load_runs): ``passings`` one
    row per evacuee out (KEYS, exit, t_exit), ``exit_use`` one row per run and exit of its
    scene (KEYS, exit, evacuated; unused exits 0), ``congestion`` one row per run (KEYS,
    max_share, area_m2; NaN without run.json ``crowd_forces.congestion``)."""
    ok = runs[runs["status"].isin(rundir.OK_STATUSES)]
    pas, use, con = [], [], []
    for _, r in ok.iterrows():
        key = {k: r[k] for k in KEYS}
        meta = rundir.read_run_json(r["run"]) or {}
        a = rundir.read_table(r["run"], rundir.AGENTS_CSV, usecols=[C.EXIT, C.T_EXIT]).dropna()
        names = [str(e["name"]) for e in (meta.get("scene_data") or {}).get("exits", [])]
        exits = a[C.EXIT].astype(str).to_numpy()
        pas.append(pd.DataFrame({**key, "exit": exits, "t_exit": a[C.T_EXIT].to_numpy(float)}))
        counts = pd.Series(exits).value_counts()
        for e in dict.fromkeys(names + list(counts.index)):
            use.append({**key, "exit": e, "evacuated": int(counts.get(e, 0))})
        cg = (meta.get("crowd_forces") or {}).get("congestion")
        con.append({**key, "max_share": math.nan if not cg else float(cg["max_share"]),
                    "area_m2": math.nan if not cg else float(cg["area_m2_over_limit"])})
    passings = pd.concat(pas, ignore_index=True) if pas else pd.DataFrame(columns=KEYS + ["exit", "t_exit"])
    return (passings, pd.DataFrame(use, columns=KEYS + ["exit", "evacuated"]),
            pd.DataFrame(con, columns=KEYS + ["max_share", "area_m2"]))


def _t_half(v: np.ndarray) -> float:
    """Half width of the CONFIDENCE interval of the mean of ``v`` (t distribution; 0 for one value)."""
    from scipy import stats
    n = len(v)
    return float(stats.t.ppf(0.5 + CONFIDENCE / 2, n - 1) * np.std(v, ddof=1) / math.sqrt(n)) if n > 1 else 0.0


# ------------------------------------------------------------------ gap split
def compute_gap_split(runs: pd.DataFrame, best: dict | None = None, condition: str = "main") -> pd.DataFrame:
    """Per scenario, from the finished runs of ``condition`` (columns of load_runs): the mean
    completion bound, O's and A's mean completion, and, per seed then averaged over the seeds
    that have both: ``movement`` = O / bound − 1 (what the movement model loses against the
    bound while following its plan), ``strategy`` = A / O − 1 (what nearest-exit routing loses
    against the plan), and for ``best`` {scenario: policy} the best real strategy's X / O − 1
    (``best_strategy``). NaN where O or A was not run."""
    ok = runs[(runs["condition"] == condition) & runs["status"].isin(rundir.OK_STATUSES)]
    rows = []
    for sc, g in ok.groupby("scenario", sort=False):
        comp = g.pivot_table(index="seed", columns="policy", values="completion", aggfunc="first")
        bound = g.groupby("seed")["completion_bound"].first()
        col = (lambda p: comp[p] if p in comp else pd.Series(np.nan, index=comp.index))  # noqa: E731
        o, a = col(ORACLE), col(BASELINE)
        b = (best or {}).get(sc)
        x = col(b) if b else pd.Series(np.nan, index=comp.index)
        rows.append({"scenario": sc, "bound": bound.mean(), "O": o.mean(), "A": a.mean(),
                     "movement": (o / bound - 1).mean(), "strategy": (a / o - 1).mean(),
                     "best": b or "", "best_strategy": (x / o - 1).mean(),
                     "pairs": int((o.notna() & a.notna()).sum())})
    return pd.DataFrame(rows, columns=["scenario", "bound", "O", "A", "movement", "strategy", "best",
                                       "best_strategy", "pairs"])


def format_gap_split(split: pd.DataFrame) -> str:
    def pct(x):
        return fmt(100 * x, 0) + " %" if np.isfinite(x) else fmt(x)
    return markdown_table(
        [[r["scenario"], fmt(r["bound"], 2), fmt(r["O"], 2), fmt(r["A"], 2), pct(r["movement"]),
          pct(r["strategy"]), (f"{r['best']}: {pct(r['best_strategy'])}" if r["best"] else fmt(math.nan)),
          int(r["pairs"])] for _, r in split.iterrows()],
        ["scenario", "bound (s)", "O (s)", "A (s)", "movement: O / bound − 1", "strategy: A / O − 1",
         "best real / O − 1", "seeds"])


# ------------------------------------------------------------------ congestion (IMO)
def compute_congestion(congestion: pd.DataFrame, condition: str = "main") -> pd.DataFrame:
    """Per scenario x policy (runs of ``condition``; rows of load_passings' ``congestion``):
    the runs with the data (``n``), the mean and largest over the runs of the largest share of
    the evacuation time a point spent above CONGESTED_DENSITY = 4 /m², the runs that are
    congested by IMO MSC.1/Circ.1533 (that share above CONGESTED_SHARE = 10 %) and the mean
    area of such points (m²)."""
    sel = congestion[congestion["condition"] == condition]
    rows = []
    for (sc, pol), g in sel.groupby(["scenario", "policy"], sort=False):
        h = g[g["max_share"].notna()]
        rows.append({"scenario": sc, "policy": pol, "n": len(h), "share_mean": h["max_share"].mean(),
                     "share_max": h["max_share"].max(), "congested": int((h["max_share"] > CONGESTED_SHARE).sum()),
                     "area_mean": h["area_m2"].mean()})
    return pd.DataFrame(rows, columns=["scenario", "policy", "n", "share_mean", "share_max", "congested",
                                       "area_mean"])


def format_congestion(cong: pd.DataFrame) -> str:
    return markdown_table(
        [[r["scenario"], r["policy"], int(r["n"]), fmt(100 * r["share_mean"], 0) + " %" if r["n"] else fmt(math.nan),
          f"{int(r['congested'])} of {int(r['n'])}", fmt(r["area_mean"], 1)] for _, r in cong.iterrows()],
        ["scenario", "policy", "runs", f"time above {CONGESTED_DENSITY:g} /m² at the worst point (mean)",
         f"runs congested (> {100 * CONGESTED_SHARE:.0f} % of the time)", "area over the limit (m², mean)"])


# ------------------------------------------------------------------ exit-use balance
def gini(counts) -> float:
    """The Gini coefficient of ``counts`` (mean absolute difference over twice the mean):
    0 when all are equal, 1 − 1/E when one holds everything; NaN for no count or a zero sum."""
    x = np.asarray(counts, dtype=float)
    if len(x) == 0 or x.sum() <= 0:
        return math.nan
    return float(np.abs(x[:, None] - x[None, :]).sum() / (2 * len(x) * x.sum()))


def compute_exit_balance(exit_use: pd.DataFrame, condition: str = "main") -> pd.DataFrame:
    """Per scenario x policy (rows of load_passings' ``exit_use`` of ``condition``): the mean
    and std over the runs of the Gini coefficient of the exits' counts (:func:`gini`) and of
    the busiest exit's share over the mean share (``peak``: max count x E / sum)."""
    u = exit_use[exit_use["condition"] == condition]
    per = []
    for (sc, pol, seed), g in u.groupby(["scenario", "policy", "seed"], sort=False):
        n = g["evacuated"].to_numpy(float)
        per.append({"scenario": sc, "policy": pol, "seed": seed, "gini": gini(n),
                    "peak": float(n.max() * len(n) / n.sum()) if n.sum() > 0 else math.nan, "exits": len(n)})
    per = pd.DataFrame(per, columns=["scenario", "policy", "seed", "gini", "peak", "exits"])
    out = per.groupby(["scenario", "policy"], sort=False).agg(
        n=("gini", "size"), exits=("exits", "max"), gini_mean=("gini", "mean"), gini_std=("gini", "std"),
        peak_mean=("peak", "mean"), peak_std=("peak", "std")).reset_index()
    return out


def format_exit_balance(bal: pd.DataFrame) -> str:
    return markdown_table(
        [[r["scenario"], r["policy"], int(r["exits"]), fmt_pm(r["gini_mean"], r["gini_std"], digits=2),
          fmt_pm(r["peak_mean"], r["peak_std"], digits=2)] for _, r in bal.iterrows()],
        ["scenario", "policy", "exits", "Gini of the exits' counts", "busiest exit / mean exit"])


# ------------------------------------------------------------------ egress curve
def compute_egress_curve(passings: pd.DataFrame, runs: pd.DataFrame, step: float = 1.0,
                         condition: str = "main") -> pd.DataFrame:
    """Per scenario x policy: evacuees out by time t (t = 0, step, ... up to the last exit
    time), the mean over the finished runs of ``condition`` (``runs``, each counted, also one
    whose evacuees are all still inside) with the 95 % CI of the mean (t distribution)."""
    ok = runs[(runs["condition"] == condition) & runs["status"].isin(rundir.OK_STATUSES)]
    p = passings[passings["condition"] == condition]
    rows = []
    for (sc, pol), g in ok.groupby(["scenario", "policy"], sort=False):
        q = p[(p["scenario"] == sc) & (p["policy"] == pol)]
        t_end = float(q["t_exit"].max()) if len(q) else 0.0
        grid = np.arange(0.0, t_end + step, step)
        curves = np.array([np.searchsorted(np.sort(q.loc[q["seed"] == s, "t_exit"].to_numpy(float)), grid,
                                           side="right") for s in g["seed"]], dtype=float)
        mean = curves.mean(axis=0)
        half = np.array([_t_half(curves[:, k]) for k in range(len(grid))])
        rows.append(pd.DataFrame({"scenario": sc, "policy": pol, "t": grid, "runs": len(curves), "mean": mean,
                                  "ci_low": mean - half, "ci_high": mean + half}))
    cols = ["scenario", "policy", "t", "runs", "mean", "ci_low", "ci_high"]
    return pd.concat(rows, ignore_index=True)[cols] if rows else pd.DataFrame(columns=cols)


def plot_egress_curves(curves: pd.DataFrame, path) -> str:
    """One panel per scenario: evacuees out against time per policy (mean over the seeds,
    the 95 % CI shaded). Returns path."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    scen = list(dict.fromkeys(curves["scenario"]))
    ncol = min(3, max(1, len(scen)))
    nrow = max(1, math.ceil(len(scen) / ncol))
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 3.4 * nrow), squeeze=False)
    for k, ax in enumerate(axes.flat):
        if k >= len(scen):
            ax.axis("off")
            continue
        g = curves[curves["scenario"] == scen[k]]
        for i, (pol, h) in enumerate(g.groupby("policy", sort=False)):
            ax.plot(h["t"], h["mean"], color=f"C{i}", lw=1.2, label=pol)
            ax.fill_between(h["t"], h["ci_low"], h["ci_high"], color=f"C{i}", alpha=0.2, lw=0)
        ax.set(title=scen[k], xlabel="time (s)", ylabel="evacuees out")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle("Egress curves: mean over the seeds, 95 % CI shaded", fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return str(path)
