"""``./run.sh report``: the reproduction report docs/reproduction.md (Table 2).

Runs Table 2 (policies A and B, the same seeds) under the default reading of the
paper and under each open reading of docs/model.md (pseudo-overlap rule, pseudo normal
damping, friction, wall pseudo-forces, count rule, arm length, threshold), then writes
how much each moves the overall completion time, the upper/lower differences and the
sign activity. Every run directory is kept under runs/report/, so re-running only
redoes what is missing.
"""
from __future__ import annotations

import os
import sys
import time
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from ..run import machine, rundir
from .options import TRIALS, jobs_option, trials_option
from .table2 import CORRIDOR, CORRIDOR_LONG, HERE, RESULTS, RUNS, table2_jobs, table2_text
from .trials import run_jobs
from postprocess.tables import fmt, fmt_pm, markdown_table


@dataclass(frozen=True)
class Variation:
    name: str
    what: str
    scene: str = CORRIDOR
    model: dict = field(default_factory=dict)
    threshold: float = 16.0
    a_shared: bool = False  # policy A is unaffected (threshold / count rule): reuse default's A runs


VARIATIONS = [
    Variation("default", "docs/model.md defaults (body overlap, c'_u = 3.39, mu = 0.5, no wall pseudo-forces, "
                         "count in_arm, 3.5 m arms, T = 16)"),
    Variation("overlap_pseudo_pseudo", "pseudo_overlap = pseudo_pseudo (delta' = 2 A_h - d)",
              model={"pseudo_overlap": "pseudo_pseudo"}),
    Variation("overlap_gap", "pseudo_overlap = gap (delta' = 2 r + A_h - d)", model={"pseudo_overlap": "gap"}),
    Variation("pseudo_cn_339", "pseudo normal damping c'_u = 339 N s/m (the misprint reading)",
              model={"pseudo_cn": 339.0}),
    Variation("friction_0", "friction coefficient mu = 0 (no tangential contact force)",
              model={"friction_coefficient": 0.0}),
    Variation("friction_0.3", "friction coefficient mu = 0.3", model={"friction_coefficient": 0.3}),
    Variation("friction_1", "friction coefficient mu = 1", model={"friction_coefficient": 1.0}),
    Variation("pseudo_walls", "pseudo-forces from walls on", model={"pseudo_walls": True}),
    Variation("count_route", "count = route (arm + those in the area committed to it)",
              model={"count": "route"}, a_shared=True),
    Variation("count_assigned", "count = assigned (sent that way by the sign, not yet out)",
              model={"count": "assigned"}, a_shared=True),
    Variation("long_arms", "10 m arms (sub-passage 23 m long in total)", scene=CORRIDOR_LONG),
    Variation("T8", "threshold T = 8 (default reading)", threshold=8.0, a_shared=True),
    Variation("T4", "threshold T = 4 (default reading)", threshold=4.0, a_shared=True),
    Variation("calibrated", "movement preset calibrated (evac/model/presets/calibrated.toml, docs/model.md §17): "
                            "speed by the headway, heading steering, wall margin", model={"preset": "calibrated"}),
    Variation("calibrated_T8", "movement preset calibrated, threshold T = 8", model={"preset": "calibrated"},
              threshold=8.0),
]
CALIBRATED = "calibrated"          # the variation whose Table 2 gets its own section


def variation_jobs(v: Variation, trials: int, root: str):
    jobs = table2_jobs(v.scene, os.path.join(root, v.name), trials, v.threshold, v.model, {})
    if v.a_shared:
        jobs = [j if j.run.policy == "B" else
                type(j)(**{**j.__dict__, "out_dir": os.path.join(root, "default", os.path.basename(j.out_dir)),
                           "model_overrides": {}})
                for j in jobs]
    return jobs


def compute_variation_row(name: str, what: str, run_dirs: list[str]) -> dict:
    """Overall completion A, B, paired gain, mean |upper-lower| differences, switches."""
    from postprocess.sign_activity import compute_sign_activity, load_sign_summaries
    from postprocess.table2 import compute_differences, compute_overall, load_exits
    long_df = load_exits(run_dirs)
    ov = compute_overall(long_df).set_index("quantity")
    diff = compute_differences(long_df)
    act = compute_sign_activity(load_sign_summaries(run_dirs))
    b = act[act["policy"] == "B"]
    return {"variation": name, "what": what,
            "A_mean": ov.loc["A", "mean"], "A_std": ov.loc["A", "std"],
            "B_mean": ov.loc["B", "mean"], "B_std": ov.loc["B", "std"],
            "gain_mean": ov.loc["B - A (paired)", "mean"], "gain_sem": ov.loc["B - A (paired)", "sem"],
            "gain_p": ov.loc["B - A (paired)", "p_value"],
            "diff_A": diff["A_mean"].mean(), "diff_B": diff["B_mean"].mean(),
            "switches_B": b["switches_mean"].mean() if len(b) else np.nan,
            "switched_share_B": b["switched_share"].mean() if len(b) else np.nan,
            "redirected_B": b["redirected_mean"].sum() if len(b) else np.nan,
            "route_max": act["route_max"].max() if len(act) else np.nan,
            "route_mean": act["route_mean"].mean() if len(act) else np.nan,
            "not_completed": int((long_df.drop_duplicates("run")["status"] != rundir.COMPLETED).sum()),
            "runs": len(run_dirs), "first_failure": first_failure(run_dirs)}


def first_failure(run_dirs: list[str]) -> str:
    """The reason of the first failed run among run_dirs (its guard's message up to the
    explanation in brackets), or "" when none failed."""
    for d in run_dirs:
        meta = rundir.read_run_json(d) or {}
        if meta.get("status") == rundir.FAILED:
            return str(meta.get("reason", "")).split(" (")[0]
    return ""


def compute_exit_flow(run_dirs: list[str]) -> pd.DataFrame:
    """Per run and exit: evacuees per second through the exit between its first and
    last evacuee, (n - 1) / (t_last - t_first), to compare with measured bottleneck flows."""
    from evac import columns as C
    rows = []
    for d in run_dirs:
        r = rundir.read_run(d)
        meta, ag = r.meta, r.agents
        for ex, g in ag.dropna(subset=[C.T_EXIT]).groupby(C.EXIT):
            t = np.sort(g[C.T_EXIT].to_numpy())
            if len(t) > 2 and t[-1] > t[0]:
                rows.append({"policy": meta["policy"], "seed": meta["seed"], "exit": ex,
                             "n": len(t), "flow": (len(t) - 1) / (t[-1] - t[0])})
    return pd.DataFrame(rows)


def format_variations(df: pd.DataFrame) -> str:
    """The table of docs/reproduction.md "How much each open reading moves the result"."""
    base = df.set_index("variation").loc["default"]
    rows = [[f"{r['variation']}: {r['what']}", fmt_pm(r["A_mean"], r["A_std"]),
             fmt_pm(r["B_mean"], r["B_std"]), fmt_pm(r["gain_mean"], r["gain_sem"]),
             fmt(r["gain_p"], 3), f"{fmt(r['diff_A'])} / {fmt(r['diff_B'])}",
             fmt(r["A_mean"] - base["A_mean"]), fmt(r["switches_B"], 1), fmt(r["redirected_B"], 1),
             fmt(r["route_max"], 0)] for _, r in df.iterrows()]
    return markdown_table(rows, ["reading", "A overall (s)", "B overall (s)", "B − A paired (s)", "p",
                                 "mean abs(upper − lower) A / B (s)", "Δ A vs default (s)",
                                 "B: switches per sign", "B: evacuees redirected",
                                 "largest route count"])


def cmd_report(args) -> int:
    root = args.out or os.path.join(RUNS, "report")
    names = [v.name for v in VARIATIONS]
    chosen = [v for v in VARIATIONS if not args.only or v.name in args.only.split(",")]
    if args.only and len(chosen) != len(args.only.split(",")):
        print(f"report: --only takes names from {', '.join(names)}", file=sys.stderr)
        return 2
    if "default" not in [v.name for v in chosen]:
        chosen = [VARIATIONS[0]] + chosen
    all_jobs, by_var = [], {}
    for v in chosen:
        jobs = variation_jobs(v, args.trials, root)
        by_var[v.name] = jobs
        all_jobs += [j for j in jobs if j.out_dir not in {x.out_dir for x in all_jobs}]
    t0 = time.perf_counter()
    res = run_jobs(all_jobs, workers=args.jobs, label="report", folder=root)   # one lock for the root
    wall = time.perf_counter() - t0
    status = {j.out_dir: r["status"] for j, r in zip(all_jobs, res)}
    rows = []
    for v in chosen:
        dirs = [j.out_dir for j in by_var[v.name] if status.get(j.out_dir) in rundir.OK_STATUSES]
        if dirs:
            rows.append(compute_variation_row(v.name, v.what, dirs))
    table = pd.DataFrame(rows)
    os.makedirs(RESULTS, exist_ok=True)
    table.to_csv(os.path.join(RESULTS, "reproduction_variations.csv"), index=False)
    default_dirs = [j.out_dir for j in by_var["default"]]
    t2_text, _ = table2_text(default_dirs, "Table 2 under the default reading (T = 16)")
    flow = compute_exit_flow(default_dirs)
    early = []
    for d in default_dirs:
        m = rundir.read_run(d).meta
        if m.get("early_mean_speed_along_e"):
            early.append(m["early_mean_speed_along_e"])
    early_df = pd.DataFrame(early)
    from postprocess.fig9 import make_fig9
    figs = {}
    for v, fname in (("default", "fig9_t6.png"), ("T8", "fig9_t6_T8.png")):
        if v in by_var:
            a, b = (next(j.out_dir for j in by_var[v] if j.run.policy == p and j.run.seed == 1) for p in "AB")
            if status.get(a) in rundir.OK_STATUSES and status.get(b) in rundir.OK_STATUSES:
                figs[v] = make_fig9([a, b], 6.0, os.path.join(RESULTS, fname))
    cal_text = ""
    if CALIBRATED in by_var:
        cal_dirs = [j.out_dir for j in by_var[CALIBRATED] if status.get(j.out_dir) in rundir.OK_STATUSES]
        if cal_dirs:
            cal_text, _ = table2_text(cal_dirs, "Table 2 under the calibrated movement preset (T = 16)")
    doc = render_report(args, t2_text, table, flow, early_df, wall, len(all_jobs), cal_text)
    path = args.doc
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        f.write(doc)
    print(doc)
    print(f"wrote {path} and results/reproduction_variations.csv", file=sys.stderr)
    return 0


def calibrated_section(t2_text: str, fig6_dir: str = os.path.join(RESULTS, "calibrated")) -> list[str]:
    """docs/reproduction.md's section on the paper's results under the calibrated movement
    preset (docs/model.md §17): its Table 2 (this report's runs) and its Fig. 6 (the sweep
    yade_scripts/threshold_sweep_calibrated.table and ``./run.sh fig6 ... --out results/calibrated``)."""
    out = ["## The paper's results under the calibrated movement preset", "",
           "The same scenes and seeds with `--preset calibrated` (docs/model.md §17-§18: the target speed "
           "falls with the headway, evacuees steer round each other and keep right, routes keep off walls). "
           "Does the adaptive sign help once the crowd slows with density and can pass itself?", "",
           ("\n" + t2_text).replace("\n## ", "\n### ").lstrip("\n"), ""]
    best = os.path.join(fig6_dir, "fig6_best.md")
    if os.path.isfile(best):
        lines = [ln for ln in open(best).read().splitlines()
                 if ln.startswith(("**", "Static sign", "- Paired by seed"))]
        out += ["### Fig. 6 under the calibrated preset", "",
                "From `./run.sh sweep yade_scripts/threshold_sweep_calibrated.table` and "
                "`./run.sh fig6 runs/threshold_sweep_calibrated --out results/calibrated` "
                "(results/calibrated/fig6_best.md):", ""] + [ln + "\n" for ln in lines]
        out += ["![Fig. 6 under the calibrated preset](../results/calibrated/fig6.png)", ""]
    else:
        out += ["Fig. 6 under the calibrated preset: not made yet (`./run.sh sweep "
                "yade_scripts/threshold_sweep_calibrated.table`, then `./run.sh fig6 "
                "runs/threshold_sweep_calibrated --out results/calibrated`).", ""]
    return out


def render_report(args, t2_text, table, flow, early_df, wall, n_jobs, cal_text: str = "") -> str:
    from .report_text import interpretation
    cmd = "./run.sh report" + (f" --trials {args.trials}" if args.trials != TRIALS else "")
    out = ["# Reproduction report: Horii et al., Table 2 and its open readings", "",
           f"Regenerate with `{cmd}` (all runs: {n_jobs} run directories under runs/report/; "
           f"this text was made on {machine.line()}, {wall:.0f} s of wall time for the runs "
           "not already on disk). It also draws the paper's Fig. 9 (both policies at t = 6 s, seed 1): "
           "`results/fig9_t6.png` for T = 16 and `results/fig9_t6_T8.png` for T = 8, where the signs do "
           "switch.", "",
           "![Fig. 9 at T = 16](../results/fig9_t6.png)", "",
           t2_text, "",
           "## How much each open reading moves the result", "",
           f"{args.trials} trials (seeds 1..{args.trials}) per policy and reading, the same seeds everywhere. "
           "Overall = latest exit. B − A paired: mean of the per-seed differences ± its standard error, "
           "and the paired t-test p-value. Readings that change only the sign (count rule, threshold) "
           "share the default's policy-A runs.", "",
           format_variations(table), ""]
    if len(flow):
        fl = flow.groupby("policy")["flow"].agg(["mean", "std", "count"])
        out += ["## Exit flow", "",
                "Evacuees per second through one 1.3 m exit, (n − 1)/(t_last − t_first), over all exits "
                "and trials of the default reading:", "",
                markdown_table([[p, fmt_pm(r["mean"], r["std"]), int(r["count"])] for p, r in fl.iterrows()],
                               ["policy", "flow (1/s)", "exits × trials"]), ""]
    if len(early_df):
        out += ["## Start: does the crowd drift backwards?", "",
                "Mean velocity along the desired direction e over the first seconds (m/s; negative = backwards), "
                "mean over the default runs of both policies:", "",
                markdown_table([[fmt(early_df[c].mean(), 3) for c in early_df.columns]], list(early_df.columns)), ""]
    out += [interpretation(table, flow, early_df), "",
            "![Fig. 9 at T = 8: the signs switch](../results/fig9_t6_T8.png)", ""]
    if cal_text:
        out += calibrated_section(cal_text)
    return "\n".join(out)


def register(sub) -> None:
    p = sub.add_parser("report", help="the reproduction report docs/reproduction.md (Table 2 under every "
                                      "open reading of the paper)",
                       parents=[trials_option(), jobs_option()])
    p.add_argument("--out", default=None, help="folder for run directories (default runs/report)")
    p.add_argument("--only", default=None, help="comma-separated variation names (default: all)")
    p.add_argument("--doc", default=os.path.join(HERE, "docs", "reproduction.md"), help="report file to write")
    p.set_defaults(func=cmd_report)
