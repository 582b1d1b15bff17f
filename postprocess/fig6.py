"""The paper's Fig. 6: completion time against the sign threshold T (docs/model.md §7-§8).

Reads run directories only (``run.json``: policy, threshold, seed, status,
completion_time, signs), e.g. a sweep directory of ``./run.sh sweep``. DataFrame in,
DataFrame out (``compute_*``); the figure is drawn apart (``plot_fig6``).

Per condition (policy A = static sign; policy B with threshold T): mean, sample
standard deviation (ddof 1), n and standard error (std / sqrt(n)) of the completion
time (time the last evacuee got out) over the trials (seeds) whose run completed;
runs that timed out or failed are counted apart (their times are not completion times).
Best threshold: the T with the lowest mean, with its uncertainty: every T whose mean
is within one standard error (of the best) of the best mean. Gain against the static
sign: paired by seed (every condition uses the same seeds).
"""
from __future__ import annotations

import json
import math
import os
import time
from pathlib import Path

import numpy as np
import pandas as pd

from evac import columns as C
from evac.run import rundir
from .tables import fmt, fmt_pm, markdown_table

PAPER_BEST_T = 16.0
"""The paper's best threshold (its Fig. 6, whose values are lost)."""

POLICY, THRESHOLD, SEED, STATUS, RUN = "policy", "threshold", "seed", "status", "run"
SWITCHES = "switches"
COUNT_MAX = "count_max"   # the highest count any route of the sign reached in the run
STATIC = "A"
ADAPTIVE = "B"


# ------------------------------------------------------------------ loading
def _signature(meta: dict) -> str:
    """What must be equal between runs of one sweep: scene content and every parameter
    except policy, threshold and seed."""
    sd = dict(meta.get("scene_data") or {})
    sd.pop("path", None)
    run = {k: v for k, v in (meta.get("run") or {}).items() if k not in (POLICY, THRESHOLD, SEED)}
    return json.dumps({"scene": sd, "model": meta.get("model"), "run": run,
                       "precision": meta.get("precision")}, sort_keys=True)


def load_sweep(root) -> pd.DataFrame:
    """One row per run: run, scene, policy, threshold (inf for the static sign), seed,
    status, completion_time, evacuated, n_evacuees, switches (display changes summed over
    the scene's signs), wall_s, signature."""
    rows = []
    for d in rundir.find_runs(root):
        meta = rundir.read_run_json(d)
        if meta is None:
            continue
        pol = str(meta.get("policy"))
        thr = meta.get(THRESHOLD)
        signs = ((meta.get("signs") or {}).get("signs")) or {}
        counts = [int(r.get("max", 0)) for sg in signs.values() for r in (sg.get("routes") or {}).values()]
        rows.append({
            RUN: str(d), "scene": meta.get("scene"), POLICY: pol,
            THRESHOLD: math.inf if (pol == STATIC or thr is None) else float(thr),
            SEED: int(meta["seed"]), STATUS: str(meta.get("status", "")),
            C.COMPLETION_TIME: (float(meta["completion_time"])
                                if meta.get("completion_time") is not None else math.nan),
            C.EVACUATED: meta.get("evacuated"), "n_evacuees": meta.get("n_evacuees"),
            SWITCHES: int(sum(int(s.get("switches", 0)) for s in signs.values())),
            COUNT_MAX: max(counts) if counts else math.nan,
            "wall_s": meta.get("wall_s"), "machine": (meta.get("machine") or {}).get("cpu", ""),
            "cores": (meta.get("machine") or {}).get("cores"),
            "host": (meta.get("machine") or {}).get("host", ""),
            "count_rule": (meta.get("model") or {}).get("count", ""),
            "signature": _signature(meta)})
    cols = [RUN, "scene", POLICY, THRESHOLD, SEED, STATUS, C.COMPLETION_TIME, C.EVACUATED,
            "n_evacuees", SWITCHES, COUNT_MAX, "wall_s", "machine", "cores", "host", "count_rule",
            "signature"]
    return pd.DataFrame(rows, columns=cols)


def check_one_setup(runs: pd.DataFrame) -> None:
    """ValueError when the runs mix scenes or parameters other than policy/threshold/seed,
    or repeat a (policy, threshold, seed)."""
    sigs = runs["signature"].unique() if "signature" in runs else []
    if len(sigs) > 1:
        scenes = sorted(set(map(str, runs["scene"])))
        raise ValueError(f"the runs differ in more than policy, threshold and seed ({len(sigs)} "
                         f"different scene/parameter sets; scenes {scenes}): give one sweep directory")
    dup = runs.duplicated([POLICY, THRESHOLD, SEED])
    if dup.any():
        r = runs.loc[dup].iloc[0]
        raise ValueError(f"two runs with policy {r[POLICY]}, threshold {r[THRESHOLD]}, seed {r[SEED]}")


# ------------------------------------------------------------------ statistics
def _stats(v) -> tuple[float, float, int, float]:
    v = pd.to_numeric(pd.Series(v), errors="coerce").dropna().to_numpy(float)
    n = v.size
    mean = float(v.mean()) if n else math.nan
    std = float(v.std(ddof=1)) if n > 1 else math.nan
    sem = std / math.sqrt(n) if n > 1 else math.nan
    return mean, std, n, sem


def _conditions(runs: pd.DataFrame) -> list[tuple[str, float]]:
    keys = runs[[POLICY, THRESHOLD]].drop_duplicates()
    order = {STATIC: 0, ADAPTIVE: 1}
    return sorted(((str(p), float(t)) for p, t in keys.itertuples(index=False)),
                  key=lambda k: (order.get(k[0], 2), k[0], k[1]))


def compute_fig6_summary(runs: pd.DataFrame, statuses=(rundir.COMPLETED,)) -> pd.DataFrame:
    """Per condition (policy, threshold): n_runs, n (runs whose status is in
    ``statuses``, the ones the statistics use), n_excluded, mean, std, sem, min, max of
    the completion time (s); switches_mean (sign display changes per run, all runs),
    switched_share (share of runs in which a sign switched at least once), and the
    highest route count a sign saw: count_max_mean (per run, averaged) and count_max
    (over all runs): a threshold at or above count_max never switches (docs/model.md §7)."""
    rows = []
    for pol, thr in _conditions(runs):
        sel = runs[(runs[POLICY] == pol) & (runs[THRESHOLD] == thr)]
        ok = sel[sel[STATUS].isin(statuses)]
        mean, std, n, sem = _stats(ok[C.COMPLETION_TIME])
        t = ok[C.COMPLETION_TIME].dropna()
        sw = pd.to_numeric(sel[SWITCHES], errors="coerce")
        cm = pd.to_numeric(sel[COUNT_MAX], errors="coerce") if COUNT_MAX in sel else pd.Series(dtype=float)
        rows.append({
            POLICY: pol, THRESHOLD: thr,
            "label": "static" if pol == STATIC else f"T = {thr:g}",
            "n_runs": int(len(sel)), "n": n, "n_excluded": int(len(sel) - len(ok)),
            "mean": mean, "std": std, "sem": sem,
            "min": float(t.min()) if len(t) else math.nan,
            "max": float(t.max()) if len(t) else math.nan,
            "switches_mean": float(sw.mean()) if len(sw) else math.nan,
            "switched_share": float((sw > 0).mean()) if len(sw) else math.nan,
            "count_max_mean": float(cm.mean()) if cm.notna().any() else math.nan,
            "count_max": float(cm.max()) if cm.notna().any() else math.nan,
        })
    cols = [POLICY, THRESHOLD, "label", "n_runs", "n", "n_excluded", "mean", "std", "sem",
            "min", "max", "switches_mean", "switched_share", "count_max_mean", "count_max"]
    return pd.DataFrame(rows, columns=cols)


def compute_paired_vs_static(runs: pd.DataFrame, statuses=(rundir.COMPLETED,)) -> pd.DataFrame:
    """Per threshold T of policy B: the per-seed difference B(T) - A of completion time
    (negative = the adaptive sign is faster) over the seeds both completed: mean, std, n,
    sem, two-sided paired t-test p-value (NaN without scipy or with n < 2, or when every
    difference is 0), and n_identical (seeds where B(T) gave exactly A's time)."""
    ok = runs[runs[STATUS].isin(statuses)]
    a = ok[ok[POLICY] == STATIC].set_index(SEED)[C.COMPLETION_TIME]
    rows = []
    for pol, thr in _conditions(runs):
        if pol != ADAPTIVE:
            continue
        b = ok[(ok[POLICY] == pol) & (ok[THRESHOLD] == thr)].set_index(SEED)[C.COMPLETION_TIME]
        both = a.index.intersection(b.index)
        d = (b.loc[both] - a.loc[both]).dropna()
        mean, std, n, sem = _stats(d)
        p = math.nan
        if n > 1 and std > 0:
            try:
                from scipy import stats as st
                p = float(st.ttest_rel(b.loc[d.index].to_numpy(float),
                                       a.loc[d.index].to_numpy(float)).pvalue)
            except ImportError:  # pragma: no cover
                pass
        rows.append({THRESHOLD: thr, "mean": mean, "std": std, "n": n, "sem": sem,
                     "p_value": p, "n_identical": int((d == 0).sum())})
    return pd.DataFrame(rows, columns=[THRESHOLD, "mean", "std", "n", "sem", "p_value", "n_identical"])


def ranges(values) -> str:
    """'1, 3–5, 9' for sorted whole numbers (others listed one by one)."""
    v = sorted(float(x) for x in values)
    if not all(x.is_integer() for x in v):
        return ", ".join(f"{x:g}" for x in v)
    out, k = [], 0
    while k < len(v):
        j = k
        while j + 1 < len(v) and v[j + 1] == v[j] + 1:
            j += 1
        out.append(f"{v[k]:g}" if j == k else (f"{v[k]:g}, {v[j]:g}" if j == k + 1 else f"{v[k]:g}–{v[j]:g}"))
        k = j + 1
    return ", ".join(out)


def compute_best(summary: pd.DataFrame) -> pd.DataFrame:
    """One row: best_threshold (lowest mean of policy B; the smallest T of a tie), its
    mean, std, sem, n; tied (every T with exactly that mean, as '13–30') and n_tied;
    within_one_se (every T with mean <= best mean + best sem, e.g. '12–30'); static mean,
    std, sem, n; gain = static mean - best mean (s, > 0 = faster than the static sign)."""
    b = summary[(summary[POLICY] == ADAPTIVE) & summary["mean"].notna()]
    a = summary[summary[POLICY] == STATIC]
    row = {"best_threshold": math.nan, "best_mean": math.nan, "best_std": math.nan,
           "best_sem": math.nan, "best_n": 0, "tied": "", "n_tied": 0, "within_one_se": "",
           "static_mean": math.nan, "static_std": math.nan, "static_sem": math.nan, "static_n": 0,
           "gain": math.nan}
    if len(a):
        r = a.iloc[0]
        row.update(static_mean=r["mean"], static_std=r["std"], static_sem=r["sem"], static_n=int(r["n"]))
    if len(b):
        low = b["mean"].min()
        tied = b[np.isclose(b["mean"], low, rtol=0, atol=1e-9)].sort_values(THRESHOLD)
        r = tied.iloc[0]
        row.update(best_threshold=float(r[THRESHOLD]), best_mean=float(r["mean"]),
                   best_std=float(r["std"]), best_sem=float(r["sem"]), best_n=int(r["n"]),
                   tied=ranges(tied[THRESHOLD]), n_tied=int(len(tied)))
        lim = r["mean"] + (r["sem"] if math.isfinite(r["sem"]) else 0.0)
        row["within_one_se"] = ranges(b.loc[b["mean"] <= lim + 1e-9, THRESHOLD])
        row["gain"] = row["static_mean"] - row["best_mean"]
    return pd.DataFrame([row])


def _within(best_row) -> list[float]:
    out = []
    for part in str(best_row["within_one_se"]).split(","):
        part = part.strip()
        if "–" in part:
            lo, hi = part.split("–")
            out += [float(t) for t in range(int(float(lo)), int(float(hi)) + 1)]
        elif part:
            out.append(float(part))
    return out


# ------------------------------------------------------------------ figure
def plot_fig6(summary: pd.DataFrame, best: pd.DataFrame, path, runs: pd.DataFrame | None = None,
              title: str = "Completion time against the sign threshold (the paper's Fig. 6)",
              note: str = "", count_rule: str = "") -> str:
    """Two panels: completion time (mean ± std over trials; the static sign on the left;
    each trial as a small dot) against T; below, how often the sign switched."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    a = summary[summary[POLICY] == STATIC]
    b = summary[summary[POLICY] == ADAPTIVE].sort_values(THRESHOLD)
    x_static = 0.0 if b.empty else float(b[THRESHOLD].min()) - 1.5
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(10, 7.5), sharex=True,
                                  gridspec_kw={"height_ratios": [2.3, 1]})
    if runs is not None and len(runs):
        ok = runs[runs[STATUS] == rundir.COMPLETED]
        rng = np.random.default_rng(0)
        xs = np.where(ok[POLICY] == STATIC, x_static, ok[THRESHOLD].to_numpy(float))
        ax.scatter(xs + rng.uniform(-0.18, 0.18, len(xs)), ok[C.COMPLETION_TIME], s=7,
                   color="0.65", alpha=0.7, lw=0, label="one trial", zorder=1)
    if len(b):
        ax.errorbar(b[THRESHOLD], b["mean"], yerr=b["std"], fmt="o-", color="tab:blue", ms=5,
                    capsize=3, lw=1.2, label=f"adaptive sign (policy B): mean ± std over {_n_text(b)} trials", zorder=3)
    if len(a):
        r = a.iloc[0]
        ax.errorbar([x_static], [r["mean"]], yerr=[r["std"]], fmt="s", color="tab:red", ms=8,
                    capsize=4, label=f"static sign (policy A): mean ± std over {_n_text(a)} trials", zorder=4)
        ax.axhline(r["mean"], color="tab:red", ls=":", lw=1, zorder=2, label="static sign's mean")
    br = best.iloc[0] if len(best) else None
    if br is not None and math.isfinite(br["best_threshold"]):
        nb = b[b[THRESHOLD].isin(_within(br))]
        ax.scatter(nb[THRESHOLD], nb["mean"], s=110, facecolors="none", edgecolors="tab:green",
                   lw=1.5, zorder=5, label="within one standard error of the best")
        which = (f"T = {br['tied']} (a tie)" if br["n_tied"] > 1 else f"T = {br['best_threshold']:g}")
        ax.scatter([br["best_threshold"]], [br["best_mean"]], marker="*", s=260, color="tab:green",
                   zorder=6, label=f"lowest mean: {which}: {br['best_mean']:.2f} ± {br['best_sem']:.2f} s "
                                   "(mean ± s.e.)")
    for axx in (ax, ax2):
        axx.axvline(PAPER_BEST_T, color="0.3", ls="--", lw=1, zorder=0)
    ax.text(PAPER_BEST_T + 0.2, 0.02, "paper's best T = 16", transform=ax.get_xaxis_transform(),
            va="bottom", ha="left", fontsize=8, color="0.3")
    ax.set_ylabel("completion time of evacuation (s)")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="best", framealpha=0.9)
    # switching panel: the static sign on its own, left
    xb = b[THRESHOLD].to_numpy(float)
    ax2.bar(xb, b["switches_mean"], width=0.7, color="tab:blue", alpha=0.55,
            label="sign display changes per trial (mean)")
    if len(a):
        ax2.bar([x_static], a["switches_mean"], width=0.7, color="tab:red", alpha=0.55)
    ax2.set_ylabel("display changes\nper trial")
    ax2.grid(alpha=0.3, axis="y")
    ax3 = ax2.twinx()
    ax3.plot(xb, 100 * b["switched_share"], "k.-", lw=0.8, ms=5,
             label="trials in which the sign switched at least once (%)")
    if len(a):
        ax3.plot([x_static], 100 * a["switched_share"], "k.", ms=5)
    ax3.set_ylabel("trials with a switch (%)")
    ax3.set_ylim(-5, 105)
    h1, l1 = ax2.get_legend_handles_labels()
    h2, l2 = ax3.get_legend_handles_labels()
    ax2.legend(h1 + h2, l1 + l2, fontsize=8, loc="center right", framealpha=0.9)
    ax2.set_title("How often the sign switched (policy B; the static sign never does)", fontsize=10)
    ticks = [x_static] + (list(b[THRESHOLD]) if len(b) else [])
    labels = ["static"] + [f"{t:g}" if (t % 2 == 0 or t == 1) else "" for t in b[THRESHOLD]]
    ax2.set_xticks(ticks)
    ax2.set_xticklabels(labels)
    rule = f"; count rule '{count_rule}'" if count_rule else ""
    ax2.set_xlabel(f"sign threshold T (evacuees counted on a route{rule})")
    if note:
        fig.text(0.01, 0.005, note, fontsize=7, color="0.35", ha="left", va="bottom")
    fig.tight_layout(rect=(0, 0.03 if note else 0, 1, 1))
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return str(path)


def _n_text(s: pd.DataFrame) -> str:
    ns = sorted(set(int(n) for n in s["n"]))
    return str(ns[0]) if len(ns) == 1 else f"{ns[0]}-{ns[-1]}"


# ------------------------------------------------------------------ report
def format_markdown(summary: pd.DataFrame, best: pd.DataFrame, paired: pd.DataFrame,
                    provenance: dict) -> str:
    """fig6_best.md: best threshold with its uncertainty, gain, paired differences."""
    r = best.iloc[0]
    out = ["# Fig. 6: best sign threshold", ""]
    for k, v in provenance.items():
        out.append(f"- {k}: {v}")
    out.append("")
    tie = (f" It is a tie: T = {r['tied']} all give exactly this mean." if r["n_tied"] > 1 else "")
    out += [f"**Best threshold: T = {r['best_threshold']:g}**, completion time "
            f"{fmt_pm(r['best_mean'], r['best_sem'])} s (mean ± standard error, n = "
            f"{int(r['best_n'])}; std {fmt(r['best_std'])} s).{tie}", "",
            f"Thresholds whose mean is within one standard error of the best: "
            f"T = {r['within_one_se']}.", "",
            f"Static sign (policy A): {fmt_pm(r['static_mean'], r['static_sem'])} s "
            f"(n = {int(r['static_n'])}; std {fmt(r['static_std'])} s). "
            f"Gain of the best threshold against the static sign: {fmt(r['gain'])} s "
            f"(the lowest of {int((summary[POLICY] == ADAPTIVE).sum())} means is biased low by the "
            "choice itself; the paired differences below are the fair comparison).", ""]
    if math.isfinite(r["gain"]) and r["gain"] <= 1e-9:
        out += ["**No threshold is faster than the static sign.**", ""]
    sa = summary[summary[POLICY] == STATIC]
    if len(sa) and math.isfinite(sa.iloc[0]["count_max"]):
        q = sa.iloc[0]
        out += [f"Under the static sign the fullest route held at most {q['count_max']:g} evacuees "
                f"(per trial maximum, mean {q['count_max_mean']:.1f}): the sign switches only when "
                f"a count exceeds T, so a threshold T >= {q['count_max']:g} behaves as the static sign "
                "unless switching itself fills a route more.", ""]
    p16 = paired[paired[THRESHOLD] == PAPER_BEST_T]
    pb = paired[paired[THRESHOLD] == r["best_threshold"]]
    for lab, p in (("best T", pb), ("paper's T = 16", p16)):
        if len(p):
            q = p.iloc[0]
            out.append(f"- Paired by seed, B({lab}) − A: {fmt_pm(q['mean'], q['sem'])} s "
                       f"(mean ± s.e., n = {int(q['n'])}, p = {fmt(q['p_value'], 3)}; "
                       f"{int(q['n_identical'])} seeds with exactly A's time).")
    s16 = summary[(summary[POLICY] == ADAPTIVE) & (summary[THRESHOLD] == PAPER_BEST_T)]
    if len(s16):
        q = s16.iloc[0]
        out.append(f"- T = 16 (the paper's choice): {fmt_pm(q['mean'], q['sem'])} s; the "
                   f"sign switched in {100 * q['switched_share']:.0f} % of its trials "
                   f"({fmt(q['switches_mean'], 1)} display changes per trial).")
    out += ["", "## Per condition", "",
            "Completion time (s) over the trials that completed; display changes of the sign "
            "per trial; paired difference to the static sign with the same seed (negative = faster).", "",
            markdown_table(_condition_rows(summary, paired),
                           ["condition", "n", "mean", "std", "s.e.", "min", "max", "switches / trial",
                            "trials with a switch", "max count (mean / max)",
                            "B − A paired (mean ± s.e.)", "p"])]
    return "\n".join(out) + "\n"


def _condition_rows(summary: pd.DataFrame, paired: pd.DataFrame) -> list[list[str]]:
    """Rows of fig6_best.md's per-condition table."""
    pi = paired.set_index(THRESHOLD) if len(paired) else None
    rows = []
    for _, q in summary.iterrows():
        pr = ""
        pv = ""
        if q[POLICY] == ADAPTIVE and pi is not None and q[THRESHOLD] in pi.index:
            z = pi.loc[q[THRESHOLD]]
            pr, pv = fmt_pm(z["mean"], z["sem"]), fmt(z["p_value"], 3)
        excl = f" (+{int(q['n_excluded'])} not completed)" if q["n_excluded"] else ""
        rows.append([q["label"], f"{int(q['n'])}{excl}", fmt(q["mean"]), fmt(q["std"]),
                     fmt(q["sem"]), fmt(q["min"]), fmt(q["max"]), fmt(q["switches_mean"], 1),
                     f"{100 * q['switched_share']:.0f} %",
                     f"{fmt(q['count_max_mean'], 1)} / {fmt(q['count_max'], 0)}", pr, pv])
    return rows


def _provenance(root, runs: pd.DataFrame, command: str) -> dict:
    prov = {"made by": f"`{command}`" if command else "postprocess.fig6",
            "date": time.strftime("%Y-%m-%d %H:%M %Z"),
            "sweep directory": str(root), "runs": str(len(runs)),
            "scene": ", ".join(sorted(set(map(str, runs["scene"])))),
            "sign count rule": ", ".join(sorted(set(map(str, runs["count_rule"]))))}
    machines = sorted(set(f"{h} ({m}, {c} cores)" for h, m, c in
                          zip(runs["host"], runs["machine"], runs["cores"])))
    if machines:
        prov["machine (from run.json)"] = "; ".join(machines)
    sj = Path(root) / "sweep.json"
    if sj.is_file():
        try:
            info = json.loads(sj.read_text())
            prov["last sweep invocation"] = (
                f"{info.get('ran')} lines run with --jobs {info.get('jobs')} in "
                f"{info.get('wall_s', float('nan')):.0f} s wall ({info.get('skipped_complete')} "
                f"already complete), started {info.get('started')}")
        except (OSError, ValueError):
            pass
    return prov


def main(root, out_dir, command: str = "") -> int:
    """``./run.sh fig6 SWEEP_DIR``: write fig6.png, fig6_summary.csv, fig6_best.md."""
    import sys
    runs = load_sweep(root)
    if runs.empty:
        print(f"error: no run directories (run.json) under {root}", file=sys.stderr)
        return 2
    try:
        check_one_setup(runs)
    except ValueError as e:
        print(f"error: {root}: {e}", file=sys.stderr)
        return 2
    summary = compute_fig6_summary(runs)
    best = compute_best(summary)
    paired = compute_paired_vs_static(runs)
    os.makedirs(out_dir, exist_ok=True)
    csv_path = os.path.join(out_dir, "fig6_summary.csv")
    out = summary.copy()
    out[THRESHOLD] = out[THRESHOLD].map(lambda t: "inf" if math.isinf(t) else f"{t:g}")
    pi = paired.set_index(THRESHOLD)
    for c in ("mean", "sem", "p_value", "n_identical"):
        out[f"paired_{c}"] = [pi.loc[t, c] if p == ADAPTIVE and t in pi.index else math.nan
                              for p, t in zip(summary[POLICY], summary[THRESHOLD])]
    out.to_csv(csv_path, index=False, float_format="%.6g")
    prov = _provenance(root, runs, command)
    r = best.iloc[0]
    scene = ", ".join(sorted(set(map(str, runs["scene"]))))
    note = (f"{scene}; {len(runs)} runs; made by {command or 'postprocess.fig6'} on "
            f"{prov.get('machine (from run.json)', '?')}, {prov['date']}")
    png = plot_fig6(summary, best, os.path.join(out_dir, "fig6.png"), runs=runs,
                    title=f"Completion time against the sign threshold T ({scene}; the paper's Fig. 6)",
                    note=note, count_rule=", ".join(sorted(set(map(str, runs["count_rule"])))))
    md_path = os.path.join(out_dir, "fig6_best.md")
    with open(md_path, "w") as f:
        f.write(format_markdown(summary, best, paired, prov))
    tie = f" (tie: T = {r['tied']})" if r["n_tied"] > 1 else ""
    print(f"fig6: best T = {r['best_threshold']:g}{tie}: {fmt_pm(r['best_mean'], r['best_sem'])} s "
          f"(within one s.e.: T = {r['within_one_se']}); static "
          f"{fmt_pm(r['static_mean'], r['static_sem'])} s; gain {fmt(r['gain'])} s")
    print(f"fig6: wrote {png}, {csv_path}, {md_path}")
    return 0
