"""The reading of the numbers in docs/reproduction.md, written from the numbers themselves
(so that a re-run with other results says what those results show)."""
from __future__ import annotations

import math

import pandas as pd

PAPER_GAIN = 12.12 - 14.37        # s, B - A overall in the paper's Table 2
PAPER_FLOW = 250 / 6 / (12.12 - 1.0)  # 1/s per exit implied by the paper at least (about 3.7)
MEASURED_FLOW = (2.3, 2.6)        # 1/s through a 1.3 m bottleneck (docs/model.md §8)


def _sig(r) -> str:
    p = r["gain_p"]
    if not isinstance(p, float) or math.isnan(p):
        return "no test possible (B identical to A or too few trials)"
    return f"p = {p:.3f}"


def interpretation(table: pd.DataFrame, flow: pd.DataFrame, early_df: pd.DataFrame) -> str:
    t = table.set_index("variation")
    d = t.loc["default"]
    out = ["## What matches, what does not, and why", ""]
    # 1. the headline
    gain = d["gain_mean"]
    if abs(gain) < 1e-9 and d["switches_B"] == 0:
        head = ("Under the default reading, policy B is **identical** to policy A at T = 16: no sign ever "
                f"switched in any trial, because no route count exceeded 16 (the largest count seen was "
                f"{d['route_max']:.0f}). A 3.5 m × 2.5 m arm holds only about that many evacuees when they keep "
                "their personal space, so the paper's threshold is never reached with the `in_arm` count.")
    else:
        sign = "faster" if gain < 0 else "slower"
        head = (f"Under the default reading, policy B is {abs(gain):.2f} ± {d['gain_sem']:.2f} s {sign} than A "
                f"overall ({_sig(d)}; the paper: {abs(PAPER_GAIN):.2f} s faster). The signs switched "
                f"{d['switches_B']:.1f} times per sign and trial on average, in {100 * d['switched_share_B']:.0f} % "
                f"of sign-trials; the largest route count seen was {d['route_max']:.0f} (T = 16).")
    out += [head, ""]
    # 2. readings that make the threshold bite
    helps = [(n, r) for n, r in t.iterrows()
             if isinstance(r["gain_p"], float) and not math.isnan(r["gain_p"]) and r["gain_p"] < 0.05
             and r["gain_mean"] < 0]
    hurts = [(n, r) for n, r in t.iterrows()
             if isinstance(r["gain_p"], float) and not math.isnan(r["gain_p"]) and r["gain_p"] < 0.05
             and r["gain_mean"] > 0]
    switching = [n for n, r in t.iterrows() if r["switches_B"] > 0]
    out.append("**Where the paper's mechanism (a threshold that helps) appears.** "
               + ("Signs switched at least once under: " + ", ".join(f"`{n}`" for n in switching) + ". "
                  if switching else "Signs never switched under any reading. ")
               + ("B was significantly faster than A (paired test, p < 0.05) under: "
                  + ", ".join(f"`{n}` ({r['gain_mean']:.2f} s)" for n, r in helps) + ". "
                  if helps else "Under no reading was B significantly faster than A (paired test, p < 0.05). ")
               + ("B was significantly slower under: "
                  + ", ".join(f"`{n}` (+{r['gain_mean']:.2f} s)" for n, r in hurts) + "."
                  if hurts else ""))
    out.append("")
    # 3. balance
    out.append("**Upper/lower balance.** The paper's A has 2.4–3.5 s between the upper and lower exit of a "
               "crossroad and its B 0.25–0.70 s. Here (mean over the three crossroads of the per-trial "
               f"|upper − lower|): A {d['diff_A']:.2f} s, B {d['diff_B']:.2f} s under the default reading. "
               "Our evacuees start uniformly over the main passage and choose the nearer exit by walking "
               "distance, so under A the two exits of a crossroad get statistically the same load: the "
               "imbalance the paper reports for A is not a property of the nearest-exit rule, and B has "
               "little to correct.")
    out.append("")
    # 4. absolute times
    if len(flow):
        f = flow["flow"].mean()
        out.append(f"**Absolute times.** Our exits pass {f:.2f} evacuees per second (default reading), close to "
                   f"measured bottleneck flows ({MEASURED_FLOW[0]}–{MEASURED_FLOW[1]} per second for 1.3 m). "
                   "The paper's Table 2 needs at least about "
                   f"{PAPER_FLOW:.1f} per second per exit (about 42 evacuees through each exit within 12 s), "
                   "so our completion times are longer than the paper's for a physical reason: the "
                   "contact law with these stiffnesses and a finite exit width cannot pass people faster. We "
                   "expect the pattern, not the paper's seconds.")
        out.append("")
    # 5. readings whose runs do not finish
    dead = [(n, r) for n, r in t.iterrows()
            if r.get("runs", 0) and r["not_completed"] >= r["runs"] and r.get("first_failure")]
    if dead:
        out.append("**Readings whose runs do not finish.** "
                   + " ".join(f"Under `{n}` every run was stopped by a stability guard "
                              f"(docs/model.md §9), e.g. \"{r['first_failure']}\"." for n, r in dead)
                   + (" These pseudo-overlap readings make the pseudo-spring reach farther (δ' larger "
                      "at every distance, §4), so the crowd packed at the paper's start density pushes "
                      "its outer evacuees into the end walls (or two of them into each other) within "
                      "the first second, harder than "
                      "the soft walls hold."
                      if all(n.startswith("overlap_") for n, _ in dead) else "")
                   + " The guards stop such a run instead of letting it report the times of a crowd "
                   "that has passed through a wall, so these readings give no completion times.")
        out.append("")
    # 6. readings
    big = t.assign(shift=(t["A_mean"] - d["A_mean"]).abs()).sort_values("shift", ascending=False)
    top = [f"`{n}` ({r['A_mean'] - d['A_mean']:+.2f} s)" for n, r in big.head(3).iterrows() if n != "default"]
    out.append("**Which open reading matters most.** For policy A's overall completion time the largest shifts "
               "against the default come from " + ", ".join(top) + ". See the table above for every reading.")
    out.append("")
    if len(early_df) and "min" in early_df:
        out.append("**The start.** The pseudo-forces are one-sided, so at the paper's start density (about 3 per m²) "
                   "an evacuee is pushed back by several neighbours at once. The mean velocity along the desired "
                   f"direction over the first 0.5 s is {early_df.iloc[:, 0].mean():.3f} m/s; its lowest value in a "
                   f"run averages {early_df['min'].mean():.3f} m/s"
                   + (" (negative: the crowd first drifts backwards)." if early_df["min"].mean() < 0 else
                      " (the crowd does not drift backwards on average at this density)."))
        out.append("")
    return "\n".join(out)
