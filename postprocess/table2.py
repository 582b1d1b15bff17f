"""The paper's Table 2 (completion time per exit, policies A and B; docs/model.md §8).

Reads run directories only (``exits.csv``: exit, evacuated, completion_time;
``run.json``: policy, seed, status). DataFrame in, DataFrame out; no plotting.

Statistics over trials (one trial = one seed): mean, sample standard deviation
(ddof = 1) and n (trials with a value). Trials are paired by seed between policies.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Sequence

import pandas as pd

from evac import columns as C
from evac.run import rundir
from .tables import fmt, fmt_pm, markdown_table

# ------------------------------------------------------------------ paper values
PAPER_TABLE2 = pd.DataFrame({
    "exit": ["1", "2", "3", "4", "5", "6"],
    "label": ["upper left", "lower left", "upper centre", "lower centre",
              "upper right", "lower right"],
    "A": [10.83, 14.37, 7.31, 10.83, 10.33, 12.77],
    "B": [12.12, 11.87, 9.36, 10.06, 11.21, 11.57],
})
"""Paper's Table 2: completion time (s) of each exit under policies A and B."""

DEFAULT_PAIRS = (("1", "2"), ("3", "4"), ("5", "6"))
CROSSROAD_LABELS = {("1", "2"): "left", ("3", "4"): "centre", ("5", "6"): "right"}

PAPER_DIFFERENCES = pd.DataFrame({
    "crossroad": ["left", "centre", "right"],
    "upper": ["1", "3", "5"],
    "lower": ["2", "4", "6"],
    "A": [3.54, 3.52, 2.44],
    "B": [0.25, 0.70, 0.36],
})
"""Paper's |upper - lower| completion-time differences per crossroad (s), as printed."""

PAPER_OVERALL = {"A": 14.37, "B": 12.12}
"""Overall completion time (latest exit) implied by the paper's Table 2, s."""

POLICY, SEED, STATUS, RUN = "policy", "seed", "status", "run"


def _policies(df: pd.DataFrame) -> list[str]:
    found = [str(p) for p in pd.unique(df[POLICY])]
    return [p for p in ("A", "B") if p in found] + sorted(p for p in found if p not in ("A", "B"))


def _exit_order(exits: Iterable[str]) -> list[str]:
    exits = [str(e) for e in pd.unique(pd.Series(list(exits), dtype=object))]
    paper = [e for e in PAPER_TABLE2["exit"] if e in exits]

    def key(e):
        return (0, int(e), e) if e.isdigit() else (1, 0, e)
    return paper + sorted((e for e in exits if e not in paper), key=key)


def _paper(exit_: str, policy: str) -> float:
    row = PAPER_TABLE2[PAPER_TABLE2["exit"] == exit_]
    return float(row[policy].iloc[0]) if len(row) and policy in row else math.nan


# ------------------------------------------------------------------ loading
def find_runs(root) -> list[Path]:
    """Run directories with run.json and exits.csv at or below ``root``, sorted."""
    return rundir.find_runs(root, need=(rundir.EXITS_CSV,))


def load_exits(run_dirs, statuses: Sequence[str] | None = None) -> pd.DataFrame:
    """Long table, one row per run and exit: policy, seed, exit, completion_time,
    evacuated, status, run.

    ``run_dirs``: iterable of run directories, or one directory searched with
    :func:`find_runs`. ``statuses``: keep only runs whose run.json status is in it
    (default: keep all; the status column says which ran to completion).
    An empty completion_time (exit nobody used) is NaN.
    """
    if isinstance(run_dirs, (str, Path)):
        run_dirs = find_runs(run_dirs)
    frames = []
    for d in run_dirs:
        r = rundir.read_run(d)
        if statuses is not None and r.status not in statuses:
            continue
        ex = r.exits
        frames.append(pd.DataFrame({
            POLICY: str(r.meta["policy"]),
            SEED: int(r.meta["seed"]),
            C.EXIT: ex[C.EXIT],
            C.COMPLETION_TIME: ex[C.COMPLETION_TIME],
            C.EVACUATED: ex[C.EVACUATED],
            STATUS: r.status,
            RUN: str(d),
        }))
    cols = [POLICY, SEED, C.EXIT, C.COMPLETION_TIME, C.EVACUATED, STATUS, RUN]
    if not frames:
        return pd.DataFrame(columns=cols)
    return pd.concat(frames, ignore_index=True)[cols]


def _per_trial(long_df: pd.DataFrame) -> pd.DataFrame:
    """Completion times wide: index (policy, seed), one column per exit."""
    dup = long_df.duplicated([POLICY, SEED, C.EXIT])
    if dup.any():
        bad = long_df.loc[dup, [POLICY, SEED, C.EXIT]].iloc[0].tolist()
        raise ValueError(f"two runs with the same policy, seed and exit {bad}: "
                         "select one condition (scene, threshold ...) before tabulating")
    wide = long_df.pivot(index=[POLICY, SEED], columns=C.EXIT, values=C.COMPLETION_TIME)
    wide.columns = [str(c) for c in wide.columns]
    return wide.astype(float)


def _stats(values: pd.Series) -> tuple[float, float, int]:
    v = pd.to_numeric(values, errors="coerce").dropna().to_numpy(float)
    n = v.size
    mean = float(v.mean()) if n else math.nan
    std = float(v.std(ddof=1)) if n > 1 else math.nan
    return mean, std, n


# ------------------------------------------------------------------ tables
def compute_table2(long_df: pd.DataFrame) -> pd.DataFrame:
    """Per exit: mean, std (ddof 1), n of the completion time for each policy, side
    by side (``A_mean, A_std, A_n, B_mean ...``), and the paper's ``paper_A, paper_B``."""
    rows = []
    pols = _policies(long_df)
    for e in _exit_order(long_df[C.EXIT]):
        lab = PAPER_TABLE2.loc[PAPER_TABLE2["exit"] == e, "label"]
        row = {"exit": e, "label": lab.iloc[0] if len(lab) else ""}
        for p in pols:
            sel = long_df[(long_df[POLICY] == p) & (long_df[C.EXIT].astype(str) == e)]
            row[f"{p}_mean"], row[f"{p}_std"], row[f"{p}_n"] = _stats(sel[C.COMPLETION_TIME])
        row["paper_A"], row["paper_B"] = _paper(e, "A"), _paper(e, "B")
        rows.append(row)
    return pd.DataFrame(rows)


def compute_differences(long_df: pd.DataFrame, pairs=DEFAULT_PAIRS) -> pd.DataFrame:
    """Per crossroad (upper, lower) and policy the |upper - lower| completion-time gap.

    ``{p}_mean, {p}_std, {p}_n``: the gap computed per trial, then mean and std over
    trials (how unbalanced one evacuation is). ``{p}_diff_of_means``: |mean upper -
    mean lower| (the gap of the averaged table, which is what the paper's numbers
    are computed from its Table 2). ``paper_A, paper_B``: the paper's gaps.
    """
    wide = _per_trial(long_df)
    pols = _policies(long_df)
    rows = []
    for up, lo in pairs:
        up, lo = str(up), str(lo)
        row = {"crossroad": CROSSROAD_LABELS.get((up, lo), f"{up}-{lo}"),
               "upper": up, "lower": lo}
        for p in pols:
            if up in wide.columns and lo in wide.columns and p in wide.index.get_level_values(0):
                w = wide.loc[p]
                gap = (w[up] - w[lo]).abs()
                row[f"{p}_mean"], row[f"{p}_std"], row[f"{p}_n"] = _stats(gap)
                mu, ml = _stats(w[up])[0], _stats(w[lo])[0]
                row[f"{p}_diff_of_means"] = abs(mu - ml)
            else:
                row[f"{p}_mean"] = row[f"{p}_std"] = row[f"{p}_diff_of_means"] = math.nan
                row[f"{p}_n"] = 0
        pd_row = PAPER_DIFFERENCES[(PAPER_DIFFERENCES["upper"] == up)
                                   & (PAPER_DIFFERENCES["lower"] == lo)]
        row["paper_A"] = float(pd_row["A"].iloc[0]) if len(pd_row) else math.nan
        row["paper_B"] = float(pd_row["B"].iloc[0]) if len(pd_row) else math.nan
        rows.append(row)
    cols = ["crossroad", "upper", "lower"]
    for p in pols:
        cols += [f"{p}_mean", f"{p}_std", f"{p}_n", f"{p}_diff_of_means"]
    return pd.DataFrame(rows, columns=cols + ["paper_A", "paper_B"])


def overall_per_trial(long_df: pd.DataFrame) -> pd.DataFrame:
    """Overall completion time per (policy, seed): the latest exit (NaN exits skipped)."""
    wide = _per_trial(long_df)
    out = wide.max(axis=1, skipna=True).rename("overall").reset_index()
    return out


def compute_overall(long_df: pd.DataFrame, base: str = "A", other: str = "B") -> pd.DataFrame:
    """Overall completion time (max over exits) per trial, then per policy mean, std,
    n, sem; and a row ``"B - A (paired)"``: the paired difference other - base over the
    seeds both have (mean, std, n, sem = std/sqrt(n), two-sided paired t-test p-value
    when scipy is available, else NaN). Negative = ``other`` evacuates faster.
    Column ``paper``: the overall time implied by the paper's Table 2 (and its gap).
    """
    per = overall_per_trial(long_df)
    rows = []
    for p in _policies(long_df):
        mean, std, n = _stats(per.loc[per[POLICY] == p, "overall"])
        rows.append({"quantity": p, "mean": mean, "std": std, "n": n,
                     "sem": std / math.sqrt(n) if n > 1 else math.nan,
                     "p_value": math.nan, "paper": PAPER_OVERALL.get(p, math.nan)})
    a = per[per[POLICY] == base].set_index(SEED)["overall"]
    b = per[per[POLICY] == other].set_index(SEED)["overall"]
    both = a.index.intersection(b.index)
    d = (b.loc[both] - a.loc[both]).dropna()
    mean, std, n = _stats(d)
    sem = std / math.sqrt(n) if n > 1 else math.nan
    pval = math.nan
    if n > 1:
        try:
            from scipy import stats as _st
            pval = float(_st.ttest_rel(b.loc[d.index].to_numpy(float),
                                       a.loc[d.index].to_numpy(float)).pvalue)
        except ImportError:
            pass
    paper_gap = PAPER_OVERALL.get(other, math.nan) - PAPER_OVERALL.get(base, math.nan)
    rows.append({"quantity": f"{other} - {base} (paired)", "mean": mean, "std": std, "n": n,
                 "sem": sem, "p_value": pval, "paper": paper_gap})
    return pd.DataFrame(rows, columns=["quantity", "mean", "std", "n", "sem", "p_value", "paper"])


# ------------------------------------------------------------------ Markdown
def _pols_of(df: pd.DataFrame) -> list[str]:
    return [c[:-5] for c in df.columns if c.endswith("_mean")]


def format_markdown(table2: pd.DataFrame, differences: pd.DataFrame | None = None,
                    overall: pd.DataFrame | None = None,
                    title: str = "Table 2: completion time per exit (s)") -> str:
    """Markdown report of :func:`compute_table2`, :func:`compute_differences` and
    :func:`compute_overall` outputs; cells 'mean ± std (n)' with the paper beside."""
    out = [f"## {title}", ""]
    pols = _pols_of(table2)
    header = ["exit"] + [f"{p} (this)" for p in pols] + ["A (paper)", "B (paper)"]
    rows = []
    for _, r in table2.iterrows():
        name = f"{r['exit']} {r['label']}".strip()
        rows.append([name] + [fmt_pm(r[f"{p}_mean"], r[f"{p}_std"], r[f"{p}_n"]) for p in pols]
                    + [fmt(r["paper_A"]), fmt(r["paper_B"])])
    out += [markdown_table(rows, header), ""]
    if differences is not None:
        pols = _pols_of(differences)
        out += ["### |upper − lower| completion-time difference per crossroad (s)", "",
                "Per trial, then mean ± std (n) over trials; in brackets the difference "
                "of the mean times (the paper's numbers are of that kind).", ""]
        header = ["crossroad"] + [f"{p} (this)" for p in pols] + ["A (paper)", "B (paper)"]
        rows = []
        for _, r in differences.iterrows():
            rows.append([f"{r['crossroad']} ({r['upper']}/{r['lower']})"]
                        + [f"{fmt_pm(r[f'{p}_mean'], r[f'{p}_std'], r[f'{p}_n'])} "
                           f"[{fmt(r[f'{p}_diff_of_means'])}]" for p in pols]
                        + [fmt(r["paper_A"]), fmt(r["paper_B"])])
        out += [markdown_table(rows, header), ""]
    if overall is not None:
        out += ["### Overall completion time (latest exit, s)", "",
                "Policies: mean ± std (n) over trials. Paired row: per-seed difference, "
                "mean ± std (n), standard error and paired t-test p-value "
                "(negative = faster).", ""]
        rows = []
        for _, r in overall.iterrows():
            rows.append([str(r["quantity"]), fmt_pm(r["mean"], r["std"], r["n"]),
                         fmt(r["sem"]), fmt(r["p_value"], 3), fmt(r["paper"])])
        out += [markdown_table(rows, ["", "this", "sem", "p", "paper"]), ""]
    return "\n".join(out)


def not_completed(long_df: pd.DataFrame) -> str:
    """The note on runs that did not complete ("" when every run completed)."""
    if STATUS not in long_df:
        return ""
    bad = long_df.loc[long_df[STATUS] != rundir.COMPLETED, [POLICY, SEED, STATUS]].drop_duplicates()
    if not len(bad):
        return ""
    return ("\nRuns not completed (their times are lower bounds): "
            + ", ".join(f"{r[POLICY]}/seed {r[SEED]}: {r[STATUS]}" for _, r in bad.iterrows()) + "\n")


def report(long_df: pd.DataFrame, title: str = "Table 2: completion time per exit (s)") -> str:
    """All three tables of ``long_df`` as one Markdown text (notes runs not completed)."""
    return format_markdown(compute_table2(long_df), compute_differences(long_df),
                           compute_overall(long_df), title=title) + not_completed(long_df)
