"""Figures of the validation tests (docs/validation.md, results/validation/<test>.png).
Each ``plot_*`` takes the test's run directories (as its check does) and a PNG path;
the ``compute_*`` functions take run directories and return DataFrames. Runs are read
through evac.run.rundir only."""
from __future__ import annotations

import numpy as np
import pandas as pd

from evac import columns as C
from evac.model.scene import Scene
from evac.run import rundir

from . import fig9
from .validation import RIMEA9_RATIO, compute_completion


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def compute_out_curve(run_dir) -> pd.DataFrame:
    """One run's evacuation curve: t (s) at which the k-th evacuee got out, k = 1..n out."""
    t = np.sort(rundir.read_table(run_dir, rundir.AGENTS_CSV, usecols=[C.T_EXIT])[C.T_EXIT].dropna().to_numpy(float))
    return pd.DataFrame({C.T: t, "out": np.arange(1, len(t) + 1)})


def plot_travel(run_dirs, path, speed: float, window: tuple) -> str:
    """RiMEA 1 / NIST 2.1: the evacuee's distance walked against time (from its
    trajectory) beside walking at ``speed`` from t = 0, and the criterion's arrival window."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    for d in run_dirs:
        try:
            tr = rundir.read_table(d, rundir.TRAJECTORIES_CSV, usecols=[C.T, C.X])
        except FileNotFoundError:
            continue
        if tr.empty:
            continue
        t_exit = float(rundir.read_table(d, rundir.AGENTS_CSV, usecols=[C.T_EXIT])[C.T_EXIT].iloc[0])
        ax.plot(tr[C.T], tr[C.X] - tr[C.X].iloc[0], lw=2, label=f"our evacuee (out at {t_exit:.2f} s)")
    t = np.linspace(0, window[1] + 4, 50)
    ax.plot(t, speed * t, "k--", lw=1, label=f"{speed:g} m/s from t = 0")
    ax.axvspan(*window, color="tab:green", alpha=0.15, label=f"criterion: {window[0]:g}-{window[1]:g} s")
    ax.axhline(40.0, color="grey", lw=0.8)
    ax.set(xlabel="time (s)", ylabel="distance walked (m)", xlim=(0, t[-1]), ylim=(0, 44))
    ax.legend(loc="upper left", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_rimea01(run_dirs, path):
    """RiMEA 1: 40 m at 1.33 m/s, arrival in 26-34 s."""
    return plot_travel(run_dirs, path, 1.33, (26.0, 34.0))


def plot_nist2_1(run_dirs, path):
    """NIST TN 1822 2.1: 40 m at 1 m/s takes 40 s (our tolerance ±1 s)."""
    return plot_travel(run_dirs, path, 1.0, (39.0, 41.0))


def plot_corner(run_dirs, path) -> str:
    """RiMEA 6: every recorded centre of every run over the corridor's floor plan."""
    plt = _plt()
    meta = rundir.read_run_json(run_dirs[0]) or {}
    scene = Scene.from_dict(meta["scene_data"])
    fig, ax = plt.subplots(figsize=(6.0, 6.0))
    fig9.draw_scene(ax, scene)
    for d in run_dirs:
        tr = rundir.read_table(d, rundir.TRAJECTORIES_CSV, usecols=[C.AGENT, C.X, C.Y])
        for _, g in tr.groupby(C.AGENT):
            ax.plot(g[C.X], g[C.Y], lw=0.5, alpha=0.5)
    ax.set(xlabel="x (m)", ylabel="y (m)", aspect="equal",
           title=f"RiMEA 6: centres of 20 evacuees round the corner, {len(run_dirs)} seed"
           + ("s" if len(run_dirs) > 1 else ""))
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_rimea09(run_dirs_by_key: dict, path) -> str:
    """RiMEA 9: evacuees out against time, four exits and two, every seed; the time range
    RIMEA9_RATIO allows for two exits given the mean four-exit time is shaded. A run a
    guard stopped ends in a cross at the time it stopped."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7.0, 4.2))
    colours = {"four": "tab:blue", "two": "tab:red"}
    comp = compute_completion(run_dirs_by_key)
    for key, dirs in run_dirs_by_key.items():
        for i, d in enumerate(dirs):
            c = compute_out_curve(d)
            if c.empty:
                continue
            st = comp[comp["run"] == d]["status"].iloc[0]
            ax.step(c[C.T], c["out"], where="post", color=colours.get(key), lw=1,
                    label=f"{key} exits open" if i == 0 else None)
            if st != rundir.COMPLETED:
                t_end = float((rundir.read_run_json(d) or {}).get("t_end", c[C.T].iloc[-1]))
                ax.plot(t_end, c["out"].iloc[-1], "x", color="k", ms=8,
                        label="run stopped by a guard" if key == "four" and i == 0 else None)
    four = comp[(comp["variant"] == "four")]["completion"].mean()
    if np.isfinite(four):
        ax.axvspan(RIMEA9_RATIO[0] * four, RIMEA9_RATIO[1] * four, color="tab:red", alpha=0.1,
                   label=f"two exits: {RIMEA9_RATIO[0]:g}-{RIMEA9_RATIO[1]:g} x the four-exit time")
    meta = next((rundir.read_run_json(d) for dirs in run_dirs_by_key.values() for d in dirs
                 if rundir.read_run_json(d)), {})
    cn = (meta.get("model") or {}).get("pseudo_cn")
    ax.set(xlabel="time (s)", ylabel="evacuees out",
           title="RiMEA 9: 1,000 evacuees, 30 m x 20 m room" + (f", c'_u = {cn:g} N s/m" if cn else ""))
    ax.legend(loc="lower right", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def plot_exit_use(run_dirs, path, closed: str = "west") -> str:
    """NIST 4.1: evacuees out by each exit against time, every seed, and when ``closed``
    closed (events.csv)."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    colours = {}
    for i, d in enumerate(run_dirs):
        a = rundir.read_table(d, rundir.AGENTS_CSV, usecols=[C.EXIT, C.T_EXIT]).dropna()
        for name, g in a.groupby(a[C.EXIT].astype(str)):
            t = np.sort(g[C.T_EXIT].to_numpy(float))
            line = ax.step(t, np.arange(1, len(t) + 1), where="post", lw=1, color=colours.get(name),
                           label=f"exit {name}" if name not in colours else None)
            colours.setdefault(name, line[0].get_color())
        ev = rundir.read_table(d, rundir.EVENTS_CSV)
        shut = ev[(ev[C.EVENT] == "close_exit") & (ev[C.EVENT_TARGET] == closed)][C.T]
        if i == 0 and not shut.empty:
            ax.axvline(float(shut.iloc[0]), color="k", ls="--", lw=1, label=f"exit {closed} closes")
    ax.set(xlabel="time (s)", ylabel="evacuees out by the exit", title="NIST 4.1: an exit that closes")
    ax.legend(fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
