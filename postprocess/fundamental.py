"""The fundamental diagram (RiMEA test 4) and the flow-against-width figure (docs/validation.md,
docs/validation.md). Reads runs only through evac/run/rundir.py; no workflow, no YADE.

RiMEA 4, measured classically in a fixed measuring area (MEASURING_AREA) of the
scenes/validation/rimea04_*.toml corridor, from trajectories sampled every 0.1 s:

- density ρ(t) = evacuees whose centre is inside the area / its area (1/m²);
- speed v(t) = mean, over those inside, of the velocity component along the corridor
  (+x, the component that carries the flow), each from its successive sampled positions
  (central difference; one-sided at a trajectory's ends);
- a sample counts when it is **steady**: t >= STEADY_T_MIN, the crowd covers the area
  (someone at least COVER_MARGIN behind it and someone at least COVER_MARGIN ahead of it),
  and the means of ρ and v over the STEADY_WINDOW centred on t change slowly
  (|dρ̄/dt| <= STEADY_DRHO, |dv̄/dt| <= STEADY_DV).

Compared with Weidmann (1993), v(ρ) = 1.34 (1 − exp(−1.913 (1/ρ − 1/5.4))) m/s, and the
SFPE handbook's corridor line v = 1.4 (1 − 0.266 ρ) m/s for 0.54-3.8 /m² (Nelson and
Mowrer). ``compute_*`` take and return DataFrames; ``plot_*`` draw the figures.
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from evac import columns as C
from evac.run import rundir

from . import flows
from .validation import SPECIFIC_FLOW_BAND, Verdict

MEASURING_AREA = (30.0, 34.0, 0.5, 3.5)   # x0, x1, y0, y1 (m): 12 m², 6-10 m before the exit at x = 40
SAMPLE_DT = 0.1          # s, the test's trajectory sampling
STEADY_T_MIN = 2.0       # s: after the start from rest and the release of the initial pseudo-overlaps
COVER_MARGIN = 1.0       # m
STEADY_WINDOW = 2.0      # s
STEADY_DRHO = 0.2        # 1/(m² s)
STEADY_DV = 0.1          # m/s²
DEPARTURE = 0.2          # m/s: |ours − Weidmann| beyond this is reported as a departure
BIN_WIDTH = 0.25         # 1/m²
MIN_BIN = 20             # steady samples a density bin needs to be shown and used


def weidmann(rho):
    """Weidmann (1993): v = 1.34 (1 − exp(−1.913 (1/ρ − 1/5.4))) m/s (0 at and above 5.4 /m²)."""
    rho = np.asarray(rho, dtype=float)
    with np.errstate(divide="ignore"):
        v = 1.34 * (1.0 - np.exp(-1.913 * (1.0 / rho - 1.0 / 5.4)))
    return np.clip(v, 0.0, None)


def sfpe(rho):
    """SFPE handbook (Nelson and Mowrer), corridors: v = 1.4 (1 − 0.266 ρ) m/s, stated for
    0.54-3.8 /m² (NaN outside)."""
    rho = np.asarray(rho, dtype=float)
    return np.where((rho >= 0.54) & (rho <= 3.8), 1.4 * (1.0 - 0.266 * rho), np.nan)


def compute_area_samples(traj: pd.DataFrame, area=MEASURING_AREA) -> pd.DataFrame:
    """Per sample time of a run's trajectories (columns t, agent, x, y): evacuees inside
    the area ``n``, ``density`` (1/m²), ``speed`` (mean x-velocity of those inside, m/s, from
    successive positions; NaN with nobody inside) and ``covered`` (the crowd extends at
    least COVER_MARGIN behind and ahead of the area)."""
    x0, x1, y0, y1 = area
    tr = traj[[C.T, C.AGENT, C.X, C.Y]].copy()
    tr[C.T] = np.round(tr[C.T].to_numpy(float), 6)
    tr = tr.sort_values([C.AGENT, C.T], kind="stable")
    t, x = tr[C.T].to_numpy(float), tr[C.X].to_numpy(float)
    a = tr[C.AGENT].to_numpy()
    same_prev = np.r_[False, a[1:] == a[:-1]]
    same_next = np.r_[a[:-1] == a[1:], False]
    ip = np.where(same_prev, np.arange(len(t)) - 1, np.arange(len(t)))
    inx = np.where(same_next, np.arange(len(t)) + 1, np.arange(len(t)))
    span = t[inx] - t[ip]
    with np.errstate(invalid="ignore", divide="ignore"):
        tr["u"] = np.where(span > 0, (x[inx] - x[ip]) / span, np.nan)
    tr["inside"] = (tr[C.X] >= x0) & (tr[C.X] < x1) & (tr[C.Y] >= y0) & (tr[C.Y] < y1)
    g = tr.groupby(C.T)
    out = pd.DataFrame({
        "n": g["inside"].sum().astype(int),
        "rear": g[C.X].min(),
        "front": g[C.X].max(),
    })
    out["speed"] = tr[tr["inside"]].groupby(C.T)["u"].mean().reindex(out.index)
    out["density"] = out["n"] / ((x1 - x0) * (y1 - y0))
    out["covered"] = (out["rear"] <= x0 - COVER_MARGIN) & (out["front"] >= x1 + COVER_MARGIN)
    return out.reset_index()[[C.T, "n", "density", "speed", "covered"]]


def compute_steady(samples: pd.DataFrame, dt: float = SAMPLE_DT) -> pd.DataFrame:
    """The samples with ``steady`` (module docstring): t >= STEADY_T_MIN, covered, and the
    STEADY_WINDOW centred means of density and speed changing by at most STEADY_DRHO and
    STEADY_DV per second."""
    s = samples.sort_values(C.T).reset_index(drop=True).copy()
    k = max(1, int(round(STEADY_WINDOW / dt)) + 1)
    rho = s["density"].rolling(k, center=True, min_periods=k).mean()
    v = s["speed"].rolling(k, center=True, min_periods=k).mean()
    t = s[C.T].to_numpy(float)
    drho = np.gradient(rho.to_numpy(float), t) if len(s) > 1 else np.full(len(s), np.nan)
    dv = np.gradient(v.to_numpy(float), t) if len(s) > 1 else np.full(len(s), np.nan)
    s["steady"] = ((s[C.T] >= STEADY_T_MIN) & s["covered"] & s["speed"].notna()
                   & (np.abs(drho) <= STEADY_DRHO) & (np.abs(dv) <= STEADY_DV))
    return s


def finished(run_dirs) -> list:
    """The run directories that finished (completed or timeout)."""
    return [d for d in run_dirs if rundir.is_ok(rundir.read_run_json(d))]


def compute_fundamental(run_dirs_by_key: dict) -> pd.DataFrame:
    """Every sample of every finished run (:func:`compute_steady`), with its ``key`` and
    ``run`` (the run directory's name)."""
    parts = []
    for key, dirs in run_dirs_by_key.items():
        for d in finished(dirs):
            tr = rundir.read_table(d, rundir.TRAJECTORIES_CSV, usecols=[C.T, C.AGENT, C.X, C.Y])
            s = compute_steady(compute_area_samples(tr))
            s.insert(0, "run", str(d).rstrip("/").rsplit("/", 1)[-1])
            s.insert(0, "key", str(key))
            parts.append(s)
    cols = ["key", "run", C.T, "n", "density", "speed", "covered", "steady"]
    return pd.concat(parts, ignore_index=True)[cols] if parts else pd.DataFrame(columns=cols)


def compute_binned(samples: pd.DataFrame, width: float = BIN_WIDTH, min_n: int = MIN_BIN) -> pd.DataFrame:
    """The steady samples in density bins of ``width`` (bins with >= ``min_n`` samples):
    bin centre ``density``, ``n``, mean ``speed``, its standard deviation ``sd``, the 10th
    and 90th percentiles ``p10``/``p90``, Weidmann's speed at the bin's mean density
    ``weidmann`` and the difference ``diff`` = speed − weidmann."""
    s = samples[samples["steady"].astype(bool)]
    cols = ["density", "n", "mean_density", "speed", "sd", "p10", "p90", "weidmann", "diff"]
    if s.empty:
        return pd.DataFrame(columns=cols)
    b = np.floor(s["density"].to_numpy(float) / width + 1e-9).astype(int)
    rows = []
    for i in np.unique(b):
        sp = s["speed"].to_numpy(float)[b == i]
        de = s["density"].to_numpy(float)[b == i]
        if len(sp) < min_n:
            continue
        md = float(de.mean())
        w = float(weidmann(md))
        rows.append([(i + 0.5) * width, len(sp), md, float(sp.mean()), float(sp.std()),
                     float(np.percentile(sp, 10)), float(np.percentile(sp, 90)), w, float(sp.mean()) - w])
    return pd.DataFrame(rows, columns=cols)


def speed_at(binned: pd.DataFrame, rho: float) -> float:
    """Our binned mean speed interpolated at density ``rho`` (NaN outside the bins)."""
    if binned.empty or rho < binned["mean_density"].min() or rho > binned["mean_density"].max():
        return float("nan")
    return float(np.interp(rho, binned["mean_density"], binned["speed"]))


BRANCHES = {"d": "free start", "w": "queue"}   # variant key prefix: crowds placed at a density, queues before an exit


def branch_of(samples: pd.DataFrame) -> pd.Series:
    """Each sample's branch (BRANCHES, by its variant key's first letter; "" otherwise)."""
    return samples["key"].astype(str).str[:1].map(BRANCHES).fillna("")


def check_rimea04_samples(samples: pd.DataFrame) -> Verdict:
    """RiMEA test 4 (fundamental diagram) on the samples of :func:`compute_fundamental`.
    RiMEA gives no numeric criterion: documented (passed None) with the steady densities
    reached, our speed at 1, 2 and 3 /m² (all steady samples binned) beside Weidmann's, the
    densities where the binned mean departs from Weidmann by more than DEPARTURE, and each
    branch's steady densities and speeds; a fail if there are fewer than two bins or the
    speed does not fall with density (the binned means' rank correlation with density is
    not negative)."""
    b = compute_binned(samples)
    if len(b) < 2:
        return Verdict(f"{len(b)} density bins with >= {MIN_BIN} steady samples", False,
                       "too few steady measurements")
    rank = pd.Series(b["speed"].to_numpy()).corr(pd.Series(b["mean_density"].to_numpy()), method="spearman")
    s = samples[samples["steady"].astype(bool)]
    parts = [f"steady densities {s['density'].min():.2f}-{s['density'].max():.2f} /m² ({len(s)} samples)"]
    at = []
    for r in (1.0, 2.0, 3.0):
        v = speed_at(b, r)
        at.append(f"{r:g} /m²: {v:.2f} (Weidmann {float(weidmann(r)):.2f})" if np.isfinite(v)
                  else f"{r:g} /m²: not reached (Weidmann {float(weidmann(r)):.2f})")
    parts.append("speed m/s at " + ", ".join(at))
    off = b[np.abs(b["diff"]) > DEPARTURE]
    parts.append((f"departs by > {DEPARTURE:g} m/s in the bins at "
                  + ", ".join(f"{d:.2f} ({x:+.2f})" for d, x in zip(off["mean_density"], off["diff"])) + " /m²")
                 if len(off) else f"within {DEPARTURE:g} m/s of Weidmann in every bin")
    br = branch_of(s)
    for name in BRANCHES.values():
        bs = s[br == name]
        if len(bs):
            q = np.percentile(bs["density"], [5, 95])
            parts.append(f"{name}: density {q[0]:.2f}-{q[1]:.2f} /m² (5-95 %), speed "
                         f"{np.percentile(bs['speed'], 5):.2f}-{np.percentile(bs['speed'], 95):.2f} m/s")
    value = "; ".join(parts)
    if not rank < 0:
        return Verdict(value, False, "the speed does not fall with density")
    return Verdict(value, None, "RiMEA 4 has no numeric criterion. The model departs from Weidmann's curve: "
                   "it keeps its free speed to about 2 /m² and stops at about 3 /m², where Weidmann's crowd still "
                   "walks at 0.33 m/s and jams only at 5.4 /m². The one-sided pseudo-spring (reach 1.015 m) "
                   "against the 174 N thrust holds evacuees about 0.6 m apart; denser crowds form only under "
                   "compression from behind, and a crowd placed above about 3 /m² is blown apart at the start. "
                   "Every variant runs with c'_u = 339 N s/m: with the printed 3.39 even a 2 /m² queue is stopped "
                   "by the kinetic-energy guard (docs/model.md §4)")


def check_rimea04(run_dirs_by_key: dict):
    """RiMEA test 4 (RiMEA guideline, test 4; Weidmann 1993): classical measurement in
    MEASURING_AREA (12 m² of the 4 m corridor, 6-10 m before its end) every 0.1 s of each
    finished run: density = evacuees inside / area, speed = their mean x-velocity from
    successive positions; steady samples only (t >= 2 s, the crowd covering the area, the
    2 s means of density and speed changing by at most 0.2 /(m² s) and 0.1 m/s²); then
    :func:`check_rimea04_samples` (documented, or a fail if the speed does not fall)."""
    return check_rimea04_samples(compute_fundamental(run_dirs_by_key))


def plot_rimea04(run_dirs_by_key: dict, png: str) -> None:
    """results/validation/rimea04.png: speed against density: our steady samples (faint)
    and their binned means with the 10-90 % band, per branch (BRANCHES), Weidmann's curve
    and the SFPE line."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    s = compute_fundamental(run_dirs_by_key)
    st = s[s["steady"].astype(bool)]
    fig, ax = plt.subplots(figsize=(8, 5.2))
    styles = {"free start": ("crowd placed at 0.5-3 /m², open end", "tab:blue", "o"),
              "queue": ("queue before a 0.6-2.4 m exit", "tab:orange", "s")}
    br = branch_of(st)
    for name, (label, colour, marker) in styles.items():
        sel = st[br == name]
        if not len(sel):
            continue
        ax.scatter(sel["density"], sel["speed"], s=5, alpha=0.2, color=colour, lw=0,
                   label=f"our steady samples, {label} ({len(sel)})")
        bb = compute_binned(sel)
        if len(bb):
            bars = np.vstack([(bb["speed"] - bb["p10"]).to_numpy(float), (bb["p90"] - bb["speed"]).to_numpy(float)])
            ax.errorbar(bb["mean_density"], bb["speed"], yerr=bars,   # arrays: no float() of a one-row Series
                        fmt=marker, color=colour, mec="black", ms=6, capsize=3, ecolor=colour,
                        label=f"our mean per {BIN_WIDTH:g} /m² bin, {name} (bars: 10-90 %)")
    r = np.linspace(0.2, 5.4, 300)
    ax.plot(r, weidmann(r), color="tab:red", lw=2, label="Weidmann 1993: 1.34 (1 − e^(−1.913 (1/ρ − 1/5.4)))")
    r2 = np.linspace(0.54, 3.8, 100)
    ax.plot(r2, sfpe(r2), color="tab:green", lw=1.5, ls="--",
            label="SFPE handbook (Nelson & Mowrer): 1.4 (1 − 0.266 ρ), 0.54-3.8 /m²")
    ax.set_xlim(0, 6)
    ax.set_ylim(-0.1, 1.6)
    if len(st):
        top = float(st["density"].max())
        ax.axvspan(top, 6.0, color="0.5", alpha=0.12, lw=0)
        ax.text((top + 6.0) / 2, 1.0, f"no steady sample\nabove {top:.2f} /m²", ha="center", va="center",
                fontsize=9, color="0.3")
    ax.set_xlabel("density in the measuring area ρ (persons/m²)")
    ax.set_ylabel("speed along the corridor v (m/s)")
    x0, x1, y0, y1 = MEASURING_AREA
    ax.set_title(f"RiMEA 4, fundamental diagram: classical measurement in a {x1 - x0:g} m × {y1 - y0:g} m "
                 "area of a 4 m corridor\n(free speed 1.34 m/s for all; pseudo-spring damping c'_u = 339 N s/m, "
                 "docs/model.md §4)", fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper right")
    fig.tight_layout()
    fig.savefig(png, dpi=130)
    plt.close(fig)


def compute_run_flows(run_dirs_by_width: dict) -> pd.DataFrame:
    """One row per finished run: exit ``width`` (m), ``run`` and its steady ``flow`` (1/s,
    postprocess/flows.py)."""
    rows = [{"width": float(w), "run": str(d), "flow": flows.steady_flow(flows.exit_times(d))}
            for w, dirs in sorted(run_dirs_by_width.items()) for d in finished(dirs)]
    return pd.DataFrame(rows, columns=["width", "run", "flow"])


def plot_flow_width(run_dirs_by_width: dict, png: str) -> None:
    """results/validation/flow_width.png: flow against exit width, our runs and their mean
    ± standard deviation per width, the least-squares line, and the measured specific-flow
    band (SPECIFIC_FLOW_BAND of postprocess/validation.py) as the wedge J w."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    f = compute_run_flows(run_dirs_by_width).dropna()
    fig, ax = plt.subplots(figsize=(7, 5))
    w = np.linspace(0.0, max(2.6, float(f["width"].max()) + 0.2 if len(f) else 2.6), 50)
    lo, hi = SPECIFIC_FLOW_BAND
    ax.fill_between(w, lo * w, hi * w, color="tab:green", alpha=0.2,
                    label=f"measured specific flow {lo:g}-{hi:g} /(m s) × width\n"
                          "(Seyfried 2009, Kretz 2006, Liddle 2011)")
    if len(f):
        total = sum(len(d) for d in run_dirs_by_width.values())
        left = "" if len(f) == total else f"; {total - len(f)} stopped by a guard or without a flow, left out"
        ax.scatter(f["width"], f["flow"], s=14, color="tab:blue", alpha=0.5,
                   label=f"our runs ({len(f)} of {total}{left})")
        g = f.groupby("width")["flow"]
        m, sd = g.mean(), g.std().fillna(0.0)
        ax.errorbar(m.index, m.to_numpy(), yerr=sd.to_numpy(), fmt="o", color="black", capsize=4, ms=6,
                    label="our mean ± sd per width")
        if len(m) >= 2:
            slope, icpt = np.polyfit(m.index.to_numpy(float), m.to_numpy(float), 1)
            r2 = float(np.corrcoef(m.index.to_numpy(float), m.to_numpy(float))[0, 1] ** 2) if len(m) >= 3 else 1.0
            ax.plot(w, slope * w + icpt, color="black", lw=1, ls="--",
                    label=f"fit: {slope:.2f} w {icpt:+.2f} /s (R² {r2:.3f})")
    ax.set_xlim(0, w[-1])
    ax.set_ylim(0, None)
    ax.set_xlabel("exit width w (m)")
    ax.set_ylabel("steady flow through the exit (persons/s)")
    meta = next((m for dirs in run_dirs_by_width.values() for d in dirs
                 for m in [rundir.read_run_json(d)] if m), {})
    cn = (meta.get("model") or {}).get("pseudo_cn")
    ax.set_title("Flow against exit width: 20 m × 8 m room, one exit"
                 + (f" (c'_u = {cn:g} N s/m)" if cn else ""), fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    fig.savefig(png, dpi=130)
    plt.close(fig)
