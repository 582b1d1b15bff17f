"""The text of ``./run.sh compare``: results/compare.md (the tables) and docs/strategies.md
(what each strategy does, then a reading of the results written from the numbers, so a
re-run with other results says what those results show)."""
from __future__ import annotations

import inspect

import numpy as np

from ..model.strategies import POLICIES
from postprocess import compare as P


def _doc(name: str) -> tuple[str, str]:
    """A policy's docstring: (first paragraph on one line, the rest)."""
    doc = inspect.cleandoc(POLICIES.get(name).__doc__ or "(no description yet)")
    head, _, rest = doc.partition("\n\n")
    return " ".join(head.split()), rest.strip()


def _notes(info: dict) -> list[str]:
    return [f"- {n}" for n in info.get("notes", [])]


def compare_md(results, paired, targets, rob, info) -> str:
    """results/compare.md: the command, the machine, per scenario x policy results, paired
    differences to A, the targets, the robustness table, the figure."""
    out = ["# Guide strategies compared on every scenario", "",
           f"Made by `{info['command']}` on {info['machine']}: {info['n_ok']} of {info['n_runs']} runs "
           f"finished ({info['trials']} seeds per scenario and policy, the same seeds for every policy), "
           f"{info['cpu_s']:.0f} s of run time in all (sum over runs); this call made {info['done']} of them "
           f"in {info['wall_s']:.0f} s of wall time. Run directories: `{info['runs_dir']}`.", "",
           "![completion and mean evacuation time per scenario and policy](compare.png)", "",
           "## Per scenario and policy", "",
           "Mean ± standard deviation over the seeds. Completion: the latest exit time; mean "
           "evacuation time: the mean exit time of the evacuees who got out. Bounds: the lower bounds of "
           "docs/model.md §13 (run.json `completion_bound_s`, `mean_bound_s`; n/a where the run "
           "has none); gap to bound: mean over the seeds of completion / bound − 1. Sign switches: "
           "display changes of all signs per run. `*`: some runs hit their time limit "
           "(counted with their end time, a value below the true one).", "",
           P.format_results(results), "",
           "## Paired differences to A", "",
           "Per seed X − A (negative: X is faster), mean with its 95 % confidence interval "
           "(t distribution); p-values of the paired t-test and of Wilcoxon's signed-rank test; "
           "p (Holm): the t-test's p corrected by Holm's method over every comparison of the "
           "metric (all scenarios and policies), significant if below 0.05. A's gap closed: "
           "(A − X) / (A − bound).", "",
           P.format_paired(paired), "",
           "## The issue's targets", "",
           P.format_targets(targets), ""]
    if len(rob):
        out += ["## Robustness of the ranking", "",
                "The best real strategy of each scenario against A under other conditions: "
                "`main` is the main runs (compliance 1, exact counts); compliance c: a share c of "
                "the evacuees follows the signs; count noise: every count a sign sees is off by a "
                "random amount up to the stated share.", "",
                P.format_robustness(rob), ""]
    if info.get("notes"):
        out += ["Notes:", ""] + _notes(info) + [""]
    return "\n".join(out)


def reading(results, paired, targets, rob) -> list[str]:
    """Paragraphs read off the numbers: per scenario the best real strategy and its gain,
    the targets, the robustness."""
    comp = paired[paired["metric"] == "completion"]
    out = []
    for sc in dict.fromkeys(results["scenario"]):
        r = results[results["scenario"] == sc].set_index("policy")
        if P.BASELINE not in r.index:
            continue
        a = r.loc[P.BASELINE]
        best = P.best_real(results, sc)
        bound = "" if not np.isfinite(a["bound"]) else (
            f" (the bound is {a['bound']:.2f} s; A is {100 * a['gap']:.1f} % above it)")
        text = f"**{sc}.** A finishes in {a['completion_mean']:.2f} ± {a['completion_std']:.2f} s{bound}."
        if best is not None:
            p = comp[(comp["scenario"] == sc) & (comp["policy"] == best)].iloc[0]
            sig = "significant" if p["significant"] else "not significant"
            closed = "" if not np.isfinite(p["gap_closed"]) else f", closing {100 * p['gap_closed']:.0f} % of A's gap"
            if p["diff_mean"] == 0 and not p["diff_std"]:
                text += f" The best real strategy, {best}, finishes exactly as A in every seed."
            else:
                text += (f" The best real strategy is {best}: {r.loc[best, 'completion_mean']:.2f} s, "
                         f"{p['diff_mean']:+.2f} s against A [{p['ci_low']:+.2f}, {p['ci_high']:+.2f}] "
                         f"({sig} after Holm's correction, p = {P.fmt(p['p_holm'], 3)}){closed}.")
        slower = comp[(comp["scenario"] == sc) & comp["significant"] & (comp["diff_mean"] > 0)]
        if len(slower):
            text += " Significantly slower than A: " + ", ".join(
                f"{q['policy']} ({q['diff_mean']:+.2f} s)" for _, q in slower.iterrows()) + "."
        for o in P.ORACLES:
            if o in r.index and np.isfinite(r.loc[o, "gap"]):
                text += f" The oracle {o} is {100 * r.loc[o, 'gap']:.1f} % above the bound."
        out += [text, ""]
    met = targets[targets["met"] == True]    # noqa: E712 - met is True / False / None
    missed = targets[targets["met"] == False]  # noqa: E712
    out.append(f"**Targets.** {len(met)} met, {len(missed)} missed, {len(targets) - len(met) - len(missed)} "
               "not applicable or not measurable here.")
    for _, t in missed.iterrows():
        out.append(f"Missed: {t['target']} on {t['scope']}: {t['detail']}.")
    out.append("")
    if len(rob):
        for sc, g in rob.groupby("scenario", sort=False):
            parts = [f"{r['condition']}: {r['diff_mean']:+.2f} s [{r['ci_low']:+.2f}, {r['ci_high']:+.2f}]"
                     for _, r in g.iterrows()]
            keeps = all(np.isfinite(r["ci_high"]) and r["ci_high"] < 0 for _, r in g.iterrows())
            out += [f"**Robustness on {sc}** ({g['policy'].iloc[0]} − A): " + "; ".join(parts) + ". "
                    + ("The gain holds under every condition (every interval below 0)." if keeps else
                       "The gain does not hold under every condition (some interval reaches 0 or above)."), ""]
    return out


def strategies_md(results, paired, targets, rob, info, results_rel: str = "../results") -> str:
    """docs/strategies.md: a section per registered policy (its class's docstring, so a new
    policy appears by itself), then the reading of the results of ./run.sh compare."""
    out = ["# Guide strategies", "",
           "The sign policies of the simulator (docs/model.md §7, §11), what each one does, and "
           "how they compare on the scenario suite. The strategy sections come from the policy "
           "classes' docstrings (evac/model/strategies.py); the results part is written by "
           f"`{info['command']}` from its runs.", ""]
    for name in POLICIES.names():
        head, rest = _doc(name)
        kind = " (oracle: sees what no real sign sees; it checks the bound from above)" if name in P.ORACLES else ""
        out += [f"## {name}{kind}", "", head, ""] + ([rest, ""] if rest else [])
    out += ["## What the results show", "",
            f"{info['trials']} seeds per scenario and policy, made on {info['machine']}; the tables are in "
            f"[compare.md]({results_rel}/compare.md).", "",
            f"![strategies per scenario]({results_rel}/compare.png)", ""]
    out += reading(results, paired, targets, rob)
    out += ["### The targets", "", P.format_targets(targets), ""]
    if info.get("notes"):
        out += ["Notes:", ""] + _notes(info) + [""]
    return "\n".join(out)

