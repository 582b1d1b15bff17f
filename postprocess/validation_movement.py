"""Validation checks of movement against measured crowds (docs/validation.md): counterflow
(lanes and flow), flow round a corner, bottleneck flow against width against the measured
points (scenes/validation/bottleneck_data.csv), and RiMEA 4's speeds at 1-4 /m² against
numeric bands. ``compute_*`` take DataFrames (or run directories) and return DataFrames or
numbers; ``check_*`` take the test's run directories and return a
:class:`postprocess.validation.Verdict`. Reads runs only through evac/run/rundir.py; no
workflow, no YADE.
"""
from __future__ import annotations

import os

import numpy as np
import pandas as pd

from evac import columns as C
from evac.model.scene import Scene
from evac.paths import SCENES
from evac.run import rundir

from . import flows
from . import fundamental as FD
from .validation import Verdict

# ------------------------------------------------------------------ shared


def _meta(d) -> dict:
    return rundir.read_run_json(d) or {}


def _completed(dirs) -> bool:
    return bool(dirs) and all(_meta(d).get("status") == rundir.COMPLETED for d in dirs)


def _status_note(dirs) -> str:
    bad = [(os.path.basename(str(d).rstrip("/")), _meta(d)) for d in dirs if _meta(d).get("status") != rundir.COMPLETED]
    return "; ".join(f"{n}: {m.get('status', 'missing')}" + (f" ({m.get('reason')})" if m.get("reason") else "")
                     for n, m in bad[:3])


def velocities(traj: pd.DataFrame) -> pd.DataFrame:
    """Trajectory samples (t, agent, x, y) with ``u``, ``w``: each evacuee's velocity (m/s)
    from its successive sampled positions (central difference, one-sided at a trajectory's
    ends; NaN for a single sample), as postprocess/fundamental.py measures speeds (the
    peer's trajectories have no recorded velocities)."""
    tr = traj[[C.T, C.AGENT, C.X, C.Y]].copy()
    tr[C.T] = np.round(tr[C.T].to_numpy(float), 6)
    tr = tr.sort_values([C.AGENT, C.T], kind="stable").reset_index(drop=True)
    t, a = tr[C.T].to_numpy(float), tr[C.AGENT].to_numpy()
    idx = np.arange(len(t))
    ip = np.where(np.r_[False, a[1:] == a[:-1]], idx - 1, idx)
    inx = np.where(np.r_[a[:-1] == a[1:], False], idx + 1, idx)
    span = t[inx] - t[ip]
    with np.errstate(invalid="ignore", divide="ignore"):
        for col, src in (("u", C.X), ("w", C.Y)):
            v = tr[src].to_numpy(float)
            tr[col] = np.where(span > 0, (v[inx] - v[ip]) / span, np.nan)
    return tr


# ------------------------------------------------------------------ counterflow

# Measuring area of scenes/validation/counterflow_*.toml: the middle 8 m of the 38 m x 3 m
# corridor (x0, x1, y0, y1, m), and the lateral bin width of the lane order parameter.
COUNTERFLOW_AREA = (15.0, 23.0, 0.0, 3.0)
LANE_BIN = 0.5          # m: lateral bins about one evacuee wide (2 r = 0.43 m), 6 across 3 m
LANE_MIN = 0.7          # the lane order parameter at the even split must reach this
FLOW_TOLERANCE = 0.2    # the total counterflow within 20 % of the one-way flow


def lane_order(y, direction, y0: float = 0.0, width: float = LANE_BIN) -> float:
    """Lane order parameter of one sample (Rex and Löwen 2007, PRE 75 051402): the
    evacuees are sorted into lateral bins of ``width`` (m, from ``y0``); for each evacuee j,
    φ_j = ((n_same − n_opp) / (n_same + n_opp))², the counts of its bin (itself included)
    walking its way and the other way; φ = the mean of φ_j over the evacuees (NaN with
    none). 1 for perfect lanes; 0 for bins of equal counts."""
    y, d = np.asarray(y, dtype=float), np.asarray(direction)
    if len(y) == 0:
        return float("nan")
    b = np.floor((y - y0) / width + 1e-9).astype(int)
    phi = np.empty(len(y))
    for k in np.unique(b):
        sel = b == k
        for s in np.unique(d[sel]):
            same = int((d[sel] == s).sum())
            opp = int(sel.sum()) - same
            phi[sel & (d == s)] = ((same - opp) / (same + opp)) ** 2
    return float(phi.mean())


def directions(meta: dict, n: int) -> np.ndarray:
    """Each evacuee's walking direction along x (+1 east, −1 west) from its spawn group's
    assigned exit (run.json scene_data; evacuee indices run group by group in file order,
    docs/model.md §8): the sign of the exit's outward normal's x; 0 without an exit."""
    scene = Scene.from_dict(meta["scene_data"])
    sign = {e.name: float(np.sign(e.normal[0])) for e in scene.exits}
    out = np.zeros(n)
    k = 0
    for g in scene.groups:
        out[k:k + g.count] = sign.get(g.exit, 0.0) if g.exit else 0.0
        k += g.count
    return out


def compute_counterflow_samples(traj: pd.DataFrame, direction: np.ndarray, area=COUNTERFLOW_AREA,
                                bin_width: float = LANE_BIN) -> pd.DataFrame:
    """Per sample time of one run (trajectories t, agent, x, y; ``direction`` per agent
    index, ±1): in ``area``, the evacuees walking east ``n_east`` and west ``n_west``, the
    ``density`` (1/m²), the total flow through the area's cross-sections ``flow`` (Edie:
    Σ |u| / the area's length, persons/s), the lane order parameter ``phi`` (:func:`lane_order`)
    and ``both`` (someone of each direction inside)."""
    x0, x1, y0, y1 = area
    tr = velocities(traj)
    tr["dir"] = np.asarray(direction, dtype=float)[tr[C.AGENT].to_numpy(int)]
    inside = tr[(tr[C.X] >= x0) & (tr[C.X] < x1) & (tr[C.Y] >= y0) & (tr[C.Y] <= y1)]
    rows = []
    for t, g in inside.groupby(C.T):
        ne, nw = int((g["dir"] > 0).sum()), int((g["dir"] < 0).sum())
        rows.append({C.T: t, "n_east": ne, "n_west": nw, "density": len(g) / ((x1 - x0) * (y1 - y0)),
                     "flow": float(np.nansum(np.abs(g["u"]))) / (x1 - x0),
                     "phi": lane_order(g[C.Y], g["dir"], y0, bin_width), "both": ne > 0 and nw > 0})
    return pd.DataFrame(rows, columns=[C.T, "n_east", "n_west", "density", "flow", "phi", "both"])


def share_of(key) -> float:
    """A counterflow variant's minority share from its key: a number, or "a_b" for a/b."""
    a, _, b = str(key).partition("_")
    return float(a) / float(b) if b else float(a)


def compute_counterflow(run_dirs_by_share: dict, area=COUNTERFLOW_AREA) -> pd.DataFrame:
    """Per minority share (the keys, :func:`share_of`) and finished run: runs completed (everyone out), the samples
    counted (both streams in the area; one-way: anyone in it), their mean lane order
    parameter ``phi``, mean ``density`` and mean total ``flow`` (persons/s)."""
    rows = []
    for key, dirs in sorted(run_dirs_by_share.items(), key=lambda kv: share_of(kv[0])):
        share = share_of(key)
        for d in dirs:
            m = _meta(d)
            if m.get("status") not in rundir.OK_STATUSES and m.get("status") != rundir.FAILED:
                continue
            n = int(m.get("n_evacuees") or 0)
            try:
                traj = rundir.read_table(d, rundir.TRAJECTORIES_CSV, usecols=[C.T, C.AGENT, C.X, C.Y])
            except (FileNotFoundError, ValueError):
                continue
            s = compute_counterflow_samples(traj, directions(m, n), area)
            keep = s[s["both"]] if share > 0 else s
            rows.append({"share": share, "run": str(d), "completed": m.get("status") == rundir.COMPLETED,
                         "samples": len(keep), "phi": float(keep["phi"].mean()) if len(keep) else np.nan,
                         "density": float(keep["density"].mean()) if len(keep) else np.nan,
                         "flow": float(keep["flow"].mean()) if len(keep) else np.nan})
    return pd.DataFrame(rows, columns=["share", "run", "completed", "samples", "phi", "density", "flow"])


def counterflow_verdict(df: pd.DataFrame, n_runs: int) -> Verdict:
    """The counterflow criteria on :func:`compute_counterflow`'s table: every run completed
    (everyone arrives at the far end); at the even split (share 0.5) the mean lane order
    parameter >= LANE_MIN; at the even split the total flow within FLOW_TOLERANCE of the
    one-way flow (share 0) at the same density (:func:`flow_ratio`)."""
    if df.empty:
        return Verdict("no finished run with trajectories", False)
    g = df.groupby("share").agg(phi=("phi", "mean"), flow=("flow", "mean"), density=("density", "mean"),
                                done=("completed", "all"), runs=("run", "size"))
    parts = [f"{_share(s)}: " + ("" if s == 0 else f"φ {r.phi:.2f}, ") + f"flow {r.flow:.2f} /s at {r.density:.2f} /m²"
             + ("" if r.done else " (not everyone out)") for s, r in g.iterrows()]
    why = []
    everyone = bool(g["done"].all()) and int(g["runs"].sum()) == n_runs
    if not everyone:
        why.append("not everyone arrived in every run")
    ratio = np.nan
    if 0.5 in g.index and 0.0 in g.index:
        even, one = g.loc[0.5], g.loc[0.0]
        ratio = flow_ratio(even.flow, even.density, one.flow, one.density)
        if not even.phi >= LANE_MIN:
            why.append(f"lane order {even.phi:.2f} < {LANE_MIN:g} at the even split")
        if not abs(ratio - 1.0) <= FLOW_TOLERANCE:
            why.append(f"even-split flow {ratio:.2f} x the one-way flow at the same density "
                       f"(outside 1 ± {FLOW_TOLERANCE:g})")
        parts.append(f"flow at the same density, 1/2 against 0: {ratio:.2f} (raw flows: {even.flow / one.flow:.2f})")
    else:
        why.append("the even split and the one-way case are both needed")
    return Verdict("; ".join(parts), not why, "; ".join(why))


def flow_ratio(flow, density, flow_one_way, density_one_way) -> float:
    """The total flow against the one-way flow at the same density: (J / ρ) / (J_1 / ρ_1),
    each flow scaled to the density it was measured at (J = ρ v W: the ratio of the mean
    speeds along the corridor). The open corridor stretches a one-way stream out and
    compresses two meeting ones, so the raw flows are measured at different densities."""
    if not (density > 0 and density_one_way > 0 and flow_one_way > 0):
        return float("nan")
    return float((flow / density) / (flow_one_way / density_one_way))


def _share(s: float) -> str:
    for k, txt in ((0.0, "0"), (1 / 6, "1/6"), (1 / 3, "1/3"), (0.5, "1/2")):
        if abs(s - k) < 1e-6:
            return txt
    return f"{s:g}"


def check_counterflow(run_dirs_by_share: dict) -> Verdict:
    """Counterflow after Feliciani and Nishinari 2016 (PRE 94 032304; 38 m x 3 m, 54
    evacuees, minority shares 0, 1/6, 1/3, 1/2), two groups from opposite ends each to the
    far end's exit: everyone arrives; the lane order parameter (Rex and Löwen 2007, lateral
    bins of LANE_BIN = 0.5 m) in the middle 8 m (COUNTERFLOW_AREA), over the samples with
    both streams there, is >= 0.7 at the even split; its total flow (Edie) is within 20 %
    of the one-way flow (share 0) in the same area at the same density (:func:`flow_ratio`)."""
    n = sum(len(v) for v in run_dirs_by_share.values())
    v = counterflow_verdict(compute_counterflow(run_dirs_by_share), n)
    if v.passed is False and not v.note.startswith("no finished"):
        stopped = _status_note([d for dirs in run_dirs_by_share.values() for d in dirs])
        return Verdict(v.value, False, v.note + (f" ({stopped})" if stopped else ""))
    return v


# ------------------------------------------------------------------ corner

CORNER_MIN = 0.85     # flow after the 90° turn over the straight corridor's


def corner_ratio(flow_turn, flow_straight) -> float:
    """The mean steady flow after the turn over the straight corridor's (NaN if either is
    missing or the straight one is not positive)."""
    def mean(f):
        f = np.asarray(f, float)
        return float(f[np.isfinite(f)].mean()) if np.isfinite(f).any() else float("nan")
    a, b = mean(flow_turn), mean(flow_straight)
    return float(a / b) if np.isfinite(a) and np.isfinite(b) and b > 0 else float("nan")


def compute_corner(run_dirs_by_key: dict) -> pd.DataFrame:
    """Per variant ("straight", "turn") and run: status and the steady exit flow (1/s,
    postprocess/flows.py steady_flow; NaN unless completed)."""
    rows = []
    for key, dirs in run_dirs_by_key.items():
        for d in dirs:
            st = _meta(d).get("status", "missing")
            f = flows.steady_flow(flows.exit_times(d)) if st == rundir.COMPLETED else np.nan
            rows.append({"variant": str(key), "run": str(d), "status": st, "flow": f})
    return pd.DataFrame(rows, columns=["variant", "run", "status", "flow"])


def check_corner(run_dirs_by_key: dict) -> Verdict:
    """Flow round a corner: a room empties into a 2.4 m corridor ending in a 1.2 m exit;
    the steady exit flow (postprocess/flows.py) with a 90° turn is at least CORNER_MIN =
    0.85 of the straight corridor's (our criterion; the corner is the facility of lowest
    flow, Zhang and Seyfried 2014, Transp. Res. Procedia 2:51); every run completes."""
    df = compute_corner(run_dirs_by_key)
    if not _completed(df["run"].tolist()):
        return Verdict("not every run finished with everyone out", False, _status_note(df["run"].tolist()))
    by = {k: g["flow"].to_numpy(float) for k, g in df.groupby("variant")}
    r = corner_ratio(by.get("turn", []), by.get("straight", []))
    value = (f"straight {np.nanmean(by['straight']):.2f} /s, turn {np.nanmean(by['turn']):.2f} /s: ratio {r:.2f}"
             f" ({len(by['turn'])} runs each)")
    ok = bool(r >= CORNER_MIN)
    return Verdict(value, ok, "" if ok else f"the turn keeps {r:.2f} of the straight flow, below {CORNER_MIN:g}")


# ------------------------------------------------------------------ bottleneck against the data

BOTTLENECK_DATA = os.path.join(SCENES, "validation", "bottleneck_data.csv")
BOTTLENECK_MAE = 0.3   # persons/s (JuPedSim's old test accepted 0.5)


def load_bottleneck_data(path: str = BOTTLENECK_DATA) -> pd.DataFrame:
    """scenes/validation/bottleneck_data.csv: source, width_min, width_max, flow_min,
    flow_max (specific flows, persons/(m s)); a point has equal min and max."""
    return pd.read_csv(path, comment="#")


def data_widths(data: pd.DataFrame) -> list[float]:
    """The widths the data speak of: every point's width and each range's two ends."""
    return sorted({round(float(w), 6) for w in pd.concat([data["width_min"], data["width_max"]])})


def compute_bottleneck_errors(flow_by_width: dict, data: pd.DataFrame, r: float = 0.215) -> pd.DataFrame:
    """Per data row and data width it covers (a point: its width; a range: its ends) at
    which our mean total flow is known (``flow_by_width``, persons/s): the measured total
    flow band [flow_min w, flow_max w] (persons/s), ours, and ``error`` = our distance to
    the band (0 inside; a point's band is one value, so |ours − measured|). Widths below
    an evacuee's diameter 2 ``r`` (no disc passes) are listed with ``error`` NaN."""
    rows = []
    for s in data.itertuples():
        for w in sorted({float(s.width_min), float(s.width_max)}):
            lo, hi = s.flow_min * w, s.flow_max * w
            ours = flow_by_width.get(round(w, 6), np.nan)
            err = float(max(lo - ours, ours - hi, 0.0)) if np.isfinite(ours) else np.nan
            rows.append({"source": s.source, "width": w, "data_lo": lo, "data_hi": hi, "ours": ours,
                         "error": err, "too_narrow": w < 2.0 * r})
    return pd.DataFrame(rows, columns=["source", "width", "data_lo", "data_hi", "ours", "error", "too_narrow"])


def data_spread(data: pd.DataFrame) -> pd.DataFrame:
    """The data's own spread per data width: the lowest and highest measured total flow
    (persons/s) of the rows covering that width (points at it, ranges over it) and their
    difference ``spread``."""
    rows = []
    for w in data_widths(data):
        cov = data[(data["width_min"] <= w + 1e-9) & (data["width_max"] >= w - 1e-9)]
        lo, hi = float((cov["flow_min"] * w).min()), float((cov["flow_max"] * w).max())
        rows.append({"width": w, "rows": len(cov), "lo": lo, "hi": hi, "spread": hi - lo})
    return pd.DataFrame(rows, columns=["width", "rows", "lo", "hi", "spread"])


def bottleneck_verdict(flow_by_width: dict, data: pd.DataFrame, r: float = 0.215, not_run=()) -> Verdict:
    """Mean absolute error (persons/s) of our total flow at the data widths
    (:func:`compute_bottleneck_errors`, the widths below 2 r left out, and those ``not_run``)
    against BOTTLENECK_MAE; reported with the data's own mean spread at the same widths. A
    data width that was run without a flow (a run that did not finish) fails the test."""
    e = compute_bottleneck_errors(flow_by_width, data, r)
    skip = {round(float(w), 6) for w in not_run}
    use = e[~e["too_narrow"] & ~e["width"].round(6).isin(skip)]
    missing = sorted(set(use.loc[use["ours"].isna(), "width"]))
    if use.empty or missing:
        return Verdict("no flow at the data widths " + ", ".join(f"{w:g}" for w in missing) + " m", False,
                       "every data width needs a finished run")
    mae = float(use["error"].mean())
    sp = data_spread(data)
    sp = sp[sp["width"].isin(use["width"])]
    worst = use.loc[use["error"].idxmax()]
    ours = ", ".join(f"{w:g} m: {f:.2f}" for w, f in sorted(flow_by_width.items()))
    widths = ", ".join(f"{w:g}" for w in sorted(set(use["width"])))
    value = (f"MAE {mae:.2f} /s over {len(use)} data (widths {widths} m;"
             f" the data's own spread {sp['spread'].mean():.2f} /s); largest {worst.error:.2f} /s at {worst.width:g} m"
             f" ({worst.source}); our flows /s: {ours}")
    narrow = sorted(set(e.loc[e["too_narrow"], "width"]))
    if narrow:
        value += f" ({', '.join(f'{w:g}' for w in narrow)} m left out: narrower than an evacuee)"
    if skip & set(e["width"].round(6)):
        value += f" (not run: {', '.join(f'{w:g}' for w in sorted(skip & set(e['width'].round(6))))} m)"
    ok = mae <= BOTTLENECK_MAE
    return Verdict(value, ok, "" if ok else f"MAE {mae:.2f} /s above {BOTTLENECK_MAE:g} /s")


def check_bottleneck(run_dirs_by_width: dict) -> Verdict:
    """Bottleneck flow against width against the measured data of
    scenes/validation/bottleneck_data.csv (Seyfried et al. 2009, Kretz et al. 2006, Liddle
    et al. 2011, Liao et al. 2014): mean absolute error of the total flow (persons/s; mean
    steady flow over the finished runs of a width, postprocess/flows.py) at the data widths
    <= BOTTLENECK_MAE = 0.3 persons/s (JuPedSim's old test accepted 0.5)."""
    flows_w = {}
    radius = 0.215
    for w, dirs in run_dirs_by_width.items():
        done = [d for d in dirs if _meta(d).get("status") in rundir.OK_STATUSES]
        f = [flows.steady_flow(flows.exit_times(d)) for d in done]
        if done:
            radius = float((_meta(done[0]).get("model") or {}).get("radius", radius))
        if f and np.isfinite(f).any():
            flows_w[round(float(w), 6)] = float(np.nanmean(f))
    data = load_bottleneck_data()
    ran = {round(float(w), 6) for w in run_dirs_by_width}
    return bottleneck_verdict(flows_w, data, radius, [w for w in data_widths(data) if w not in ran and w >= 2 * radius])


# ------------------------------------------------------------------ RiMEA 4 speeds

# Speed bands (m/s) at 1, 2, 3 /m² and "still moving" at 4 /m²: around Weidmann's curve
# (1.06, 0.61, 0.33, 0.16 m/s; Weidmann 1993) and the SFPE line (1.03, 0.65, 0.28 m/s).
RIMEA4_BANDS = {1.0: (0.9, 1.2), 2.0: (0.5, 0.7), 3.0: (0.2, 0.45), 4.0: (0.05, np.inf)}
RIMEA4_HALF_BIN = 0.25   # 1/m²: the steady samples within this of a band's density


def rimea04_band_speeds(samples: pd.DataFrame, half: float = RIMEA4_HALF_BIN) -> pd.DataFrame:
    """Per band density ρ of RIMEA4_BANDS: the steady samples (postprocess/fundamental.py)
    with density within ``half`` of ρ, their mean speed, the band and whether it is in."""
    s = samples[samples["steady"].astype(bool)]
    rows = []
    for rho, (lo, hi) in RIMEA4_BANDS.items():
        sel = s[(s["density"] - rho).abs() <= half]
        v = float(sel["speed"].mean()) if len(sel) else np.nan
        rows.append({"density": rho, "n": len(sel), "speed": v, "lo": lo, "hi": hi,
                     "passed": bool(np.isfinite(v) and lo <= v <= hi)})
    return pd.DataFrame(rows, columns=["density", "n", "speed", "lo", "hi", "passed"])


def rimea04_speeds_verdict(samples: pd.DataFrame) -> Verdict:
    """The bands' verdict: every band density reached (>= FD.MIN_BIN steady samples) with
    its mean speed in the band."""
    b = rimea04_band_speeds(samples)
    parts, why = [], []
    for r in b.itertuples():
        band = f"> {r.lo:g}" if not np.isfinite(r.hi) else f"{r.lo:g}-{r.hi:g}"
        if r.n < FD.MIN_BIN:
            parts.append(f"{r.density:g} /m²: not reached ({r.n} samples; band {band})")
            why.append(f"{r.density:g} /m² not reached")
            continue
        parts.append(f"{r.density:g} /m²: {r.speed:.2f} m/s (band {band}, {r.n} samples)")
        if not r.passed:
            why.append(f"{r.speed:.2f} m/s at {r.density:g} /m² outside {band}")
    return Verdict("; ".join(parts), not why, "; ".join(why))


def check_rimea04_speeds(run_dirs_by_key: dict) -> Verdict:
    """RiMEA test 4 with numbers: the classical measurement of postprocess/fundamental.py
    (steady samples in the 12 m² area), the mean speed of the samples within 0.25 /m² of
    1, 2, 3 and 4 /m² in 0.9-1.2, 0.5-0.7, 0.2-0.45 m/s and above 0.05 m/s (around
    Weidmann 1993 and the SFPE handbook's line)."""
    return rimea04_speeds_verdict(FD.compute_fundamental(run_dirs_by_key))


def plot_bottleneck(run_dirs_by_width: dict, png: str) -> None:
    """results/validation/bottleneck.png: our mean steady flow against the exit width beside
    the measured data of scenes/validation/bottleneck_data.csv (points, and each range as
    the band flow_min w-flow_max w over its widths)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    data = load_bottleneck_data()
    fig, ax = plt.subplots(figsize=(7, 5))
    for k, (src, g) in enumerate(data.groupby("source", sort=False)):
        c = f"C{k + 1}"
        pts, rng = g[g["width_min"] == g["width_max"]], g[g["width_min"] < g["width_max"]]
        if len(pts):
            ax.scatter(pts["width_min"], pts["flow_min"] * pts["width_min"], color=c, marker="s", s=25, label=src)
        for r in rng.itertuples():
            w = np.array([r.width_min, r.width_max])
            ax.fill_between(w, r.flow_min * w, r.flow_max * w, color=c, alpha=0.25,
                            label=f"{src} ({r.width_min:g}-{r.width_max:g} m)")
    rows = [(float(w), flows.steady_flow(flows.exit_times(d))) for w, dirs in run_dirs_by_width.items()
            for d in dirs if _meta(d).get("status") in rundir.OK_STATUSES]
    if rows:
        f = pd.DataFrame(rows, columns=["width", "flow"]).dropna()
        m = f.groupby("width")["flow"].mean()
        ax.scatter(f["width"], f["flow"], color="k", s=8, alpha=0.4)
        ax.plot(m.index, m.to_numpy(), "ko-", ms=5, lw=1, label="ours (mean over the runs)")
    ax.set(xlabel="exit width (m)", ylabel="flow (persons/s)", title="Bottleneck flow against width, against the data")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7.5, loc="upper left")
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)
