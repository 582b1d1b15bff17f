"""Validation checks of rooms and routes (docs/validation.md): NIST TN 1822
verification 5.2 (exit flow of a crowd), RiMEA tests 10 (assigned exits), 11 (route
choice) and 12 (bottlenecks). Each check takes the test's run directories (or
{policy: run directories}) and returns a :class:`postprocess.validation.Verdict`; the
compute_* functions give the numbers as DataFrames, the plot_* functions the figures
under results/validation/. Reads runs only through evac/run/rundir.py; no workflow, no YADE.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from evac import columns as C
from evac.run import rundir

from . import flows
from .validation import Verdict

# ------------------------------------------------------------------ shared


def finished(run_dirs) -> list:
    """The run directories of ``run_dirs`` that hold a finished run (completed or timeout)."""
    return [d for d in run_dirs if rundir.is_complete(d)]


def completed(run_dirs) -> bool:
    """Every run finished with everyone out (status completed)."""
    return bool(run_dirs) and all((rundir.read_run_json(d) or {}).get("status") == rundir.COMPLETED
                                  for d in run_dirs)


def _figure():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


# ------------------------------------------------------------------ NIST 5.2

NIST5_2_DESIGN_FLOW = 1.33   # persons/s through the 1 m exit (NIST TN 1822, verification 5.2)


def compute_nist5_2(run_dirs) -> pd.DataFrame:
    """Per finished run: evacuees, those out and the steady flow (1/s, postprocess/flows.py
    steady_flow: passings between the 10th and 90th percentile of the exit times)."""
    rows = []
    for d in finished(run_dirs):
        t = rundir.read_table(d, rundir.AGENTS_CSV, usecols=[C.T_EXIT])[C.T_EXIT].to_numpy(float)
        rows.append({"run": str(d), "evacuees": len(t), "out": int(np.isfinite(t).sum()),
                     "flow": flows.steady_flow(t[np.isfinite(t)])})
    return pd.DataFrame(rows, columns=["run", "evacuees", "out", "flow"])


def check_nist5_2(run_dirs) -> Verdict:
    """NIST TN 1822 verification 5.2 (exit flow, crowd): 100 evacuees leave an 8 m x 5 m
    room by one 1 m exit; the flow is compared with the design value of 1.33 persons/s,
    with no tolerance, so this test is documented (None): our steady flow,
    mean ± standard deviation over the seeds, and its ratio to 1.33 /s. It fails only when
    a run did not finish with everyone out."""
    df = compute_nist5_2(run_dirs)
    if not completed(run_dirs) or df.empty or df["flow"].isna().any():
        return Verdict("not every run finished with everyone out", False)
    f = df["flow"].to_numpy(float)
    sd = float(f.std(ddof=1)) if len(f) > 1 else float("nan")
    value = (f"{f.mean():.2f} ± {sd:.2f} /s over {len(f)} runs" if len(f) > 1 else f"{f.mean():.2f} /s (1 run)") \
        + f" (design value {NIST5_2_DESIGN_FLOW:g} /s; ratio {f.mean() / NIST5_2_DESIGN_FLOW:.2f})"
    return Verdict(value, None, "reported beside TN 1822's 1.33 /s design value, no pass/fail band; "
                   "the discs pass a 1 m exit faster (see Flow against width)")


def plot_nist5_2(run_dirs, png: str) -> None:
    """Cumulative evacuees out against time, one line per run, and the 1.33 /s design flow
    from the first run's first passing."""
    plt = _figure()
    fig, ax = plt.subplots(figsize=(6, 4))
    t0 = None
    for k, d in enumerate(finished(run_dirs)):
        t = flows.exit_times(d)
        if len(t) == 0:
            continue
        t0 = t[0] if t0 is None else t0
        ax.step(t, np.arange(1, len(t) + 1), where="post", lw=1, label=f"seed {k + 1}")
    if t0 is not None:
        tt = np.array([t0, t0 + 100 / NIST5_2_DESIGN_FLOW])
        ax.plot(tt, NIST5_2_DESIGN_FLOW * (tt - t0), "k--", lw=1, label=f"{NIST5_2_DESIGN_FLOW:g} /s (design)")
    ax.set(xlabel="time (s)", ylabel="evacuees out", title="NIST TN 1822 5.2: 100 evacuees, one 1 m exit")
    ax.set_ylim(0, 105)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------ RiMEA 10


def assigned_exits(meta: dict) -> dict:
    """{group (name, or index as text when unnamed): assigned exit name or ""} from
    run.json's scene_data.spawn (docs/model.md §8)."""
    out = {}
    for k, g in enumerate((meta.get("scene_data") or {}).get("spawn") or []):
        out[str(g.get("name", k)) if g.get("name") is not None else str(k)] = str(g.get("exit") or "")
    return out


def compute_assigned_exits(run_dirs) -> pd.DataFrame:
    """Per finished run, group and exit used: the number of evacuees (exit "" = still
    inside), with the group's assigned exit."""
    rows = []
    for d in finished(run_dirs):
        assigned = assigned_exits(rundir.read_run_json(d))
        a = rundir.read_table(d, rundir.AGENTS_CSV, usecols=[C.GROUP, C.EXIT])
        a[C.GROUP] = a[C.GROUP].astype(str)
        for (g, e), n in a.groupby([C.GROUP, C.EXIT]).size().items():
            rows.append({"run": str(d), "group": g, "assigned": assigned.get(g, ""), "exit": e, "evacuees": int(n)})
    return pd.DataFrame(rows, columns=["run", "group", "assigned", "exit", "evacuees"])


def check_rimea10(run_dirs) -> Verdict:
    """RiMEA test 10 (allocation of routes): the evacuees of rooms along a corridor, each
    room a spawn group assigned to one of two exits, use exactly those. Passes when every
    run completed with everyone out, every group has an assigned exit, and every evacuee
    left by its group's assigned exit."""
    df = compute_assigned_exits(run_dirs)
    if not completed(run_dirs) or df.empty:
        return Verdict("not every run finished with everyone out", False)
    if (df["assigned"] == "").any():
        return Verdict("a group has no assigned exit", False, "the scene must give every group an exit")
    wrong = int(df.loc[df["exit"] != df["assigned"], "evacuees"].sum())
    n = int(df["evacuees"].sum())
    plan = df.drop_duplicates("group").sort_values("group")
    value = (f"{n - wrong} of {n} out by their assigned exit over {len(run_dirs)} runs ("
             + ", ".join(f"{g} → {e}" for g, e in zip(plan["group"], plan["assigned"])) + ")")
    return Verdict(value, wrong == 0, "" if wrong == 0 else f"{wrong} left by another exit than their group's")


def plot_rimea10(run_dirs, png: str) -> None:
    """Per room (spawn group): evacuees out by each exit, summed over the runs."""
    plt = _figure()
    df = compute_assigned_exits(run_dirs)
    tab = df.pivot_table(index="group", columns="exit", values="evacuees", aggfunc="sum", fill_value=0)
    assigned = df.drop_duplicates("group").set_index("group")["assigned"]
    fig, ax = plt.subplots(figsize=(6, 4))
    x = np.arange(len(tab.index))
    w = 0.8 / max(1, len(tab.columns))
    for j, e in enumerate(tab.columns):
        ax.bar(x + (j - (len(tab.columns) - 1) / 2) * w, tab[e].to_numpy(), w, label=f"out by {e or '(inside)'}")
    ax.set_xticks(x, [f"{g}\n(assigned {assigned.get(g, '?')})" for g in tab.index])
    ax.set(ylabel="evacuees (all runs)", title="RiMEA 10: rooms with assigned exits")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------ RiMEA 12

# Measuring areas (m, x0 x1 y0 y1) of scenes/validation/rimea12.toml: 2 m deep and 3 m
# wide, in front of the corridor's entrance (room 1's east wall at x = 10 m) and of the
# final exit (room 2's east wall at x = 22 m), both centred on y = 5 m.
JAM_AREAS = {"corridor entrance": (8.0, 10.0, 3.5, 6.5), "final exit": (20.0, 22.0, 3.5, 6.5)}
JAM_SLOW = 0.5      # waiting: speed below this fraction of the evacuee's free speed v0
JAM_COUNT = 5       # a jam: at least this many waiting in the area ...
JAM_HOLD = 2.0      # ... in samples adding up to at least this long (s)


def compute_waiting(run_dirs, areas: dict = JAM_AREAS) -> pd.DataFrame:
    """Per finished run, trajectory sample time and measuring area: the number of
    evacuees waiting there, i.e. with their centre in the area and a speed below JAM_SLOW
    times their free speed (trajectories.csv, v0 from agents.csv)."""
    rows = []
    for d in finished(run_dirs):
        tr = rundir.read_table(d, rundir.TRAJECTORIES_CSV, usecols=[C.T, C.AGENT, C.X, C.Y, C.VX, C.VY])
        v0 = rundir.read_table(d, rundir.AGENTS_CSV, usecols=[C.AGENT, C.V0]).set_index(C.AGENT)[C.V0]
        slow = np.hypot(tr[C.VX], tr[C.VY]).to_numpy() < JAM_SLOW * v0.reindex(tr[C.AGENT]).to_numpy()
        times = np.unique(tr[C.T].to_numpy(float))
        for place, (x0, x1, y0, y1) in areas.items():
            inside = (tr[C.X] >= x0) & (tr[C.X] <= x1) & (tr[C.Y] >= y0) & (tr[C.Y] <= y1)
            n = tr[inside.to_numpy() & slow].groupby(C.T).size().reindex(times, fill_value=0)
            rows += [{"run": str(d), "t": t, "place": place, "waiting": int(k)} for t, k in n.items()]
    return pd.DataFrame(rows, columns=["run", "t", "place", "waiting"])


def jam_duration(w: pd.DataFrame) -> float:
    """Of one run's waiting counts at one place (columns t, waiting; regular samples): the
    time (s) with at least JAM_COUNT waiting, as samples x the sampling interval."""
    t = np.sort(w["t"].to_numpy(float))
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return float((w["waiting"] >= JAM_COUNT).sum()) * dt


def compute_jams(run_dirs, areas: dict = JAM_AREAS) -> pd.DataFrame:
    """Per finished run and measuring area: the peak waiting count and the jam duration (s)."""
    w = compute_waiting(run_dirs, areas)
    rows = [{"run": r, "place": p, "peak": int(g["waiting"].max()), "jam_s": jam_duration(g)}
            for (r, p), g in w.groupby(["run", "place"], sort=False)]
    return pd.DataFrame(rows, columns=["run", "place", "peak", "jam_s"])


def check_rimea12(run_dirs) -> Verdict:
    """RiMEA test 12 (bottlenecks): room - narrow corridor - room - exit; a jam forms at
    the corridor's entrance and none at the final exit. An evacuee *waits* at a place when
    its centre is in the place's measuring area (JAM_AREAS: 2 m deep, 3 m wide, in front of
    the opening) and its speed is below JAM_SLOW = 0.5 of its free speed (trajectories.csv).
    A *jam* is at least JAM_COUNT = 5 waiting at once, in samples adding up to JAM_HOLD =
    2 s or more. Passes when every run completed with everyone out, with a jam at the
    corridor entrance and never JAM_COUNT waiting at the final exit."""
    if not completed(run_dirs):
        return Verdict("not every run finished with everyone out", False)
    df = compute_jams(run_dirs)
    entr, fin = (df[df["place"] == p] for p in JAM_AREAS)
    if len(entr) < len(run_dirs) or len(fin) < len(run_dirs):
        return Verdict("a run has no trajectories", False)
    jam_in = bool((entr["jam_s"] >= JAM_HOLD).all())
    none_out = bool((fin["peak"] < JAM_COUNT).all())
    value = (f"corridor entrance: {JAM_COUNT}+ waiting for {entr['jam_s'].min():.1f}-{entr['jam_s'].max():.1f} s "
             f"(peak {entr['peak'].max()}); final exit: peak {fin['peak'].max()} waiting, "
             f"{JAM_COUNT}+ for {fin['jam_s'].max():.1f} s ({len(run_dirs)} runs)")
    note = "; ".join(([] if jam_in else ["no jam at the corridor entrance in some run"])
                     + ([] if none_out else [f"{JAM_COUNT} or more waited at the final exit"]))
    return Verdict(value, jam_in and none_out, note)


def plot_rimea12(run_dirs, png: str) -> None:
    """The number waiting against time at the corridor entrance and at the final exit."""
    plt = _figure()
    w = compute_waiting(run_dirs)
    fig, ax = plt.subplots(figsize=(6, 4))
    for (place, color) in zip(JAM_AREAS, ("C3", "C0")):
        for k, (r, g) in enumerate(w[w["place"] == place].groupby("run", sort=False)):
            ax.plot(g["t"], g["waiting"], color=color, lw=1, alpha=0.8, label=place if k == 0 else None)
    ax.axhline(JAM_COUNT, color="k", ls="--", lw=0.8, label=f"jam: {JAM_COUNT} waiting")
    ax.set(xlabel="time (s)", ylabel=f"evacuees waiting (speed < {JAM_SLOW:g} v0)",
           title="RiMEA 12: room - corridor - room - exit")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


# ------------------------------------------------------------------ RiMEA 11

RIMEA11_SOME = 0.05   # "some switch": at least this share of the evacuees
# Why a policy that fails does (added to the note when it fails that half).
RIMEA11_WHY = {
    ("A", "switch"): "policy A has no congestion response: an evacuee heads for its nearest exit by "
                     "walking distance, re-chosen every step whatever the queue there, and the sign "
                     "shows both ways (docs/model.md §5, §7); to pass, the route choice would need a "
                     "congestion term (e.g. walking time plus queue over flow, as policy C predicts)",
    ("B", "nearer"): "policy B sends every entrant to the far exit while the near doorway's count "
                     "exceeds T, whatever the detour, so it balances the two doorways' counts",
}


def start_nearest(run_dir) -> np.ndarray:
    """Each evacuee's nearest exit from its start position (x0, y0 of agents.csv) by the
    model's own walking distance (docs/model.md §5, navigation fields of the run's scene)."""
    from evac.model.behaviour import nav_cache_dir, nav_floor, nav_needs
    from evac.model.navigation import build_navigation
    scene = rundir.scene_of(run_dir)
    m = scene.model
    nav = build_navigation(scene.passages, scene.exits, clearance=m.radius, spacing=m.nav_spacing,
                           cache_dir=nav_cache_dir(), reach=m.nav_reach, needs=nav_needs(scene),
                           floor=nav_floor(scene))
    a = rundir.read_table(run_dir, rundir.AGENTS_CSV, usecols=[C.X0, C.Y0])
    idx = nav.nearest_exit(a[[C.X0, C.Y0]].to_numpy(float))
    names = np.array([e.name for e in scene.exits])
    return names[np.asarray(idx, dtype=int)]


def compute_route_choice(run_dirs_by_policy: dict) -> pd.DataFrame:
    """Per policy over its finished runs: evacuees, those out, those out by their
    start-nearest exit (``nearer``, :func:`start_nearest`) and by another (``switched``),
    and ``share_nearer`` = nearer / out."""
    rows = []
    for pol, dirs in run_dirs_by_policy.items():
        n = out = nearer = 0
        for d in finished(dirs):
            e = rundir.read_table(d, rundir.AGENTS_CSV, usecols=[C.EXIT])[C.EXIT].to_numpy(str)
            near = start_nearest(d)
            n += len(e)
            out += int((e != "").sum())
            nearer += int(((e != "") & (e == near)).sum())
        rows.append({"policy": pol, "runs": len(finished(dirs)), "evacuees": n, "out": out,
                     "nearer": nearer, "switched": out - nearer})
    df = pd.DataFrame(rows, columns=["policy", "runs", "evacuees", "out", "nearer", "switched"])
    df["share_nearer"] = df["nearer"] / df["out"].where(df["out"] > 0)
    return df


def check_rimea11(run_dirs_by_policy: dict) -> Verdict:
    """RiMEA test 11 (choice of route): a room with two exits, the evacuees start nearer
    one; most use it and some switch to the other once it congests. Per policy over its
    runs: the share out by the start-nearest exit (by walking distance, §5) and the number
    who *switched* (out by the other exit). A policy passes when every run completed with
    everyone out, more than half used the nearer exit and at least RIMEA11_SOME = 5 % of
    the evacuees switched; the test passes when every policy does (the failing ones are
    named in the note)."""
    df = compute_route_choice(run_dirs_by_policy)
    bad = []
    for r in df.itertuples():
        why = []
        if not completed(run_dirs_by_policy[r.policy]):
            why.append("not everyone out")
        if not r.share_nearer > 0.5:
            why.append(f"only {r.share_nearer:.0%} by the nearer exit")
            why += [RIMEA11_WHY[(r.policy, "nearer")]] if (r.policy, "nearer") in RIMEA11_WHY else []
        if not r.switched >= RIMEA11_SOME * r.evacuees:
            why.append(f"{r.switched} switched")
            why += [RIMEA11_WHY[(r.policy, "switch")]] if (r.policy, "switch") in RIMEA11_WHY else []
        if why:
            bad.append(f"{r.policy}: " + ", ".join(why))
    value = "; ".join(f"{r.policy}: {r.share_nearer:.0%} nearer, {r.switched} of {r.evacuees} switched"
                      for r in df.itertuples())
    note = "" if not bad else "fails " + "; ".join(bad)
    return Verdict(value, not bad, note)


def plot_rimea11(run_dirs_by_policy: dict, png: str) -> None:
    """Per policy: evacuees out by the start-nearest exit and by the other (all runs)."""
    plt = _figure()
    df = compute_route_choice(run_dirs_by_policy)
    fig, ax = plt.subplots(figsize=(6, 4))
    x = np.arange(len(df))
    ax.bar(x - 0.2, df["nearer"], 0.4, label="out by the start-nearest exit")
    ax.bar(x + 0.2, df["switched"], 0.4, label="switched to the other exit")
    ax.set_xticks(x, [f"policy {p}" for p in df["policy"]])
    ax.set(ylabel="evacuees (all runs)", title="RiMEA 11: route choice in a room with two exits")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
