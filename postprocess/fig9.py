"""The paper's Fig. 9: the corridor at t = 6 s under policy A and under policy B.

Reads run directories only, through evac.run.rundir (``trajectories.csv``: t, agent, x, y, vx, vy, target;
``signs.csv``: t, sign, display, count_<exit>; ``agents.csv``: t_exit, exit;
``run.json``: scene_data / scene_path, model radius, policy, threshold, seed;
``events.csv``: t, event, target, for scenes with exit events, docs/model.md §12).
``compute_*`` functions take and return DataFrames; ``draw_*`` / ``plot_*`` draw.
The drawing helpers are shared with :mod:`postprocess.animate`.

What a panel shows: walls filled dark grey, the walkable floor light, each exit as a
coloured bar in the wall with its number (the paper's Table 2 numbering, from the
scene) and how many have left through it by then, evacuees as discs to scale coloured
by the exit they head for (grey: no target yet), each sign's display as arrows in its
crossroad (solid arrow: direction shown; dashed outline: direction switched off), and
beside each sub-passage arm the number of evacuees whose centre is inside it (the
signs' "in_arm" count, docs/model.md §7). Blocks avoided at the snapshot time (§12) are
hatched grey rectangles (pale, dashed: wall body pending). An exit closed at the snapshot time (§12)
gets a red bar with a cross over its opening.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pandas as pd

from evac import columns as C
from evac.model.geometry import Box, Exit
from evac.run import rundir

NO_TARGET = "#b0b0b0"      # evacuees without a target yet (t = 0 samples)
WALL = "#3a3a3a"
FLOOR = "#f4f1ea"
AREA_EDGE = "#8c8c8c"
LEGEND_COLUMNS = 8         # target legend entries per row (more exits: more rows)
CLOSED = "#e00000"         # an exit closed at the snapshot time (docs/model.md §12)
# exit colours in scene order: tab10 without its grey (index 7)
_PALETTE = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b",
            "#e377c2", "#bcbd22", "#17becf"]
_PALETTE_LIGHT = ["#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94",
                  "#f7b6d2", "#dbdb8d", "#9edae5"]


# ------------------------------------------------------------------ loading
@dataclass
class RunData:
    """One run directory, read (through evac.run.rundir; ``scene``: rundir.scene_of)."""

    path: str
    meta: dict
    scene: object
    traj: pd.DataFrame
    signs: pd.DataFrame
    agents: pd.DataFrame | None
    events: pd.DataFrame | None = None   # events.csv (None: a scene without exit events)

    @property
    def radius(self) -> float:
        return float((self.meta.get("model") or {}).get("radius", self.scene.model.radius))

    @property
    def n_evacuees(self) -> int:
        n = self.meta.get("n_evacuees")
        if n is not None:
            return int(n)
        if self.agents is not None:
            return len(self.agents)
        return int(self.traj[C.AGENT].nunique())

    def title(self) -> str:
        return run_title(self.meta)


def load_run(run_dir) -> RunData:
    """Read a run directory that has trajectories (``simulate ... --trajectories S``)."""
    r = rundir.read_run(run_dir)
    if not r.has(rundir.TRAJECTORIES_CSV):
        raise FileNotFoundError(f"{run_dir}: no {rundir.TRAJECTORIES_CSV}. Fix: simulate with "
                                "--trajectories 0.1 to record positions")
    signs = r.signs if r.has(rundir.SIGNS_CSV) else pd.DataFrame(columns=[C.T, C.SIGN, C.DISPLAY])
    return RunData(str(run_dir), r.meta, r.scene, r.trajectories, signs,
                   r.agents if r.has(rundir.AGENTS_CSV) else None,
                   r.events if r.has(rundir.EVENTS_CSV) else None)


def run_title(meta: dict) -> str:
    """'Policy A (static sign)' / 'Policy B (adaptive sign, T = 16)', seed."""
    pol = str(meta.get("policy", "?"))
    what = {"A": "static sign", "B": "adaptive sign"}.get(pol, "")
    if pol == "B" and meta.get("threshold") is not None:
        what += f", T = {float(meta['threshold']):g}"
    seed = meta.get("seed")
    s = f"Policy {pol}" + (f" ({what})" if what else "")
    return s + (f", seed {seed}" if seed is not None else "")


# ------------------------------------------------------------------ compute
def sample_times(traj_df: pd.DataFrame) -> np.ndarray:
    """Sorted distinct sample times of a trajectories table."""
    return np.unique(pd.to_numeric(traj_df[C.T]).to_numpy(float))


def sample_interval(times: np.ndarray) -> float:
    """Sampling interval: the median gap between distinct sample times (NaN if one)."""
    return float(np.median(np.diff(times))) if len(times) > 1 else math.nan


def compute_snapshot(traj_df: pd.DataFrame, t: float) -> pd.DataFrame:
    """Rows of the sample nearest to ``t`` (at most half a sample interval away;
    with a single sample it must be at ``t``). Index reset; ``target`` a string, ""
    for no target. ValueError when no sample is that close."""
    times = sample_times(traj_df)
    if len(times) == 0:
        raise ValueError("no trajectory samples")
    k = int(np.argmin(np.abs(times - t)))
    dt = sample_interval(times)
    tol = 0.5 * dt + 1e-9 if math.isfinite(dt) else 1e-9
    if abs(times[k] - t) > tol:
        raise ValueError(f"no trajectory sample within {tol:.3g} s of t = {t:g} s "
                         f"(samples from {times[0]:g} to {times[-1]:g} s)")
    snap = traj_df[np.isclose(traj_df[C.T].to_numpy(float), times[k], rtol=0, atol=1e-9)].copy()
    if C.TARGET in snap:
        snap[C.TARGET] = snap[C.TARGET].fillna("").astype(str).str.strip()
    else:
        snap[C.TARGET] = ""
    return snap.reset_index(drop=True)


def compute_sign_state(signs_df: pd.DataFrame, t: float) -> pd.DataFrame:
    """Per sign the display in force at ``t``: its last change at or before ``t``.

    Columns: sign, display ("both" or an exit name), t_change (time of that change),
    then the signs.csv count columns of that row. A sign with no change yet is left out.
    """
    cols = [C.SIGN, C.DISPLAY, "t_change"]
    extra = [c for c in signs_df.columns if c.startswith(C.COUNT_PREFIX)]
    if signs_df.empty:
        return pd.DataFrame(columns=cols + extra)
    df = signs_df.copy()
    df["_t"] = pd.to_numeric(df[C.T])
    df["_row"] = np.arange(len(df))
    df = df[df["_t"] <= t + 1e-9].sort_values(["_t", "_row"], kind="stable")
    last = df.groupby(C.SIGN, sort=False).tail(1)
    out = pd.DataFrame({C.SIGN: last[C.SIGN].astype(str).to_numpy(),
                        C.DISPLAY: last[C.DISPLAY].astype(str).str.strip().to_numpy(),
                        "t_change": last["_t"].to_numpy(float)})
    for c in extra:
        out[c] = last[c].to_numpy()
    return out.reset_index(drop=True)


def compute_closed_exits(events_df: pd.DataFrame | None, t: float) -> dict[str, float]:
    """Exits closed at time ``t`` and since when: {exit: time it last closed} for those
    whose last event at or before ``t`` in events.csv (docs/model.md §12) is
    ``close_exit``, in the order they closed."""
    if events_df is None or events_df.empty:
        return {}
    df = events_df[pd.to_numeric(events_df[C.T]) <= t + 1e-9]
    df = df[df[C.EVENT].astype(str).isin(["close_exit", "open_exit"])]
    state: dict[str, float | None] = {}
    for tt, ev, target in zip(pd.to_numeric(df[C.T]), df[C.EVENT].astype(str), df[C.EVENT_TARGET].astype(str)):
        state.pop(target, None)
        state[target] = float(tt) if ev == "close_exit" else None
    return {e: since for e, since in state.items() if since is not None}


def compute_blocks(events_df: pd.DataFrame | None, t: float) -> list[tuple[tuple, bool]]:
    """Blocks (docs/model.md §12) avoided at time ``t`` by events.csv: ((x0, x1, y0, y1),
    whether its wall body is in the scene by then), in the order they were avoided."""
    if events_df is None or events_df.empty:
        return []
    df = events_df[pd.to_numeric(events_df[C.T]) <= t + 1e-9]
    out: dict[tuple, bool] = {}
    for ev, target in zip(df[C.EVENT].astype(str), df[C.EVENT_TARGET].astype(str)):
        if ev in ("avoid", "block"):
            key = tuple(float(v) for v in target.split(","))
            out[key] = out.get(key, False) or ev == "block"
    return list(out.items())


def draw_blocks(ax, blocks) -> list:
    """A hatched grey rectangle per block of :func:`compute_blocks` (pale and dashed while
    its wall body is pending); returns the artists."""
    from matplotlib.patches import Rectangle
    arts = []
    for (x0, x1, y0, y1), placed in blocks:
        p = Rectangle((x0, y0), x1 - x0, y1 - y0, facecolor="#9a9a9a" if placed else "#d8d8d8",
                      edgecolor="#404040", hatch="xx", linewidth=1.2,
                      linestyle="-" if placed else "--", zorder=6)
        ax.add_patch(p)
        arts.append(p)
    return arts


def draw_closed_exits(ax, scene, closed) -> list:
    """A red bar with a cross over the opening of each exit in ``closed`` (names, or
    :func:`compute_closed_exits`' {name: time closed}, then labelled with the time it
    closed); returns the artists."""
    arts = []
    for e in scene.exits:
        if e.name not in closed:
            continue
        tx, ty = e.tangent
        h = 0.5 * e.width
        wx, wy = e.normal[0] * 0.5 * scene.wall_thickness, e.normal[1] * 0.5 * scene.wall_thickness
        arts += ax.plot([e.x - tx * h + wx, e.x + tx * h + wx], [e.y - ty * h + wy, e.y + ty * h + wy],
                        color=CLOSED, linewidth=7, solid_capstyle="butt", zorder=7)
        arts += ax.plot([e.x + wx], [e.y + wy], marker="x", markersize=9, markeredgewidth=2.5,
                        color="white", zorder=8)
        if isinstance(closed, dict):
            ox, oy = -e.normal[0] * 0.4, -e.normal[1] * 0.4          # just inside the opening
            arts.append(ax.text(e.x + ox, e.y + oy, f"closed at {closed[e.name]:g} s", color=CLOSED,
                                fontsize=8, ha="center", va="center", zorder=9,
                                bbox=dict(facecolor="white", edgecolor=CLOSED, pad=1.5, alpha=0.9)))
    return arts


def compute_arm_counts(snapshot: pd.DataFrame, scene) -> pd.DataFrame:
    """Per sign route: evacuees whose centre is inside the route's arm (the "in_arm"
    count of docs/model.md §7). Columns: sign, exit, count."""
    xy = snapshot[[C.X, C.Y]].to_numpy(float)
    rows = [{C.SIGN: s.name, C.EXIT: r.exit, "count": int(r.arm.contains(xy).sum())}
            for s in scene.signs for r in s.routes]
    return pd.DataFrame(rows, columns=[C.SIGN, C.EXIT, "count"])


def compute_target_counts(snapshot: pd.DataFrame, exit_names: Sequence[str]) -> pd.DataFrame:
    """Evacuees inside heading for each exit ("" = no target yet). Columns: target, count;
    one row per exit in ``exit_names`` order, then "" ."""
    vc = snapshot[C.TARGET].fillna("").astype(str).value_counts()
    names = list(exit_names) + [""]
    return pd.DataFrame({C.TARGET: names, "count": [int(vc.get(n, 0)) for n in names]})


def compute_exit_counts(agents_df: pd.DataFrame | None, t: float,
                        exit_names: Sequence[str]) -> pd.DataFrame:
    """Evacuees that have left through each exit by time ``t`` (t_exit <= t).
    Columns: exit, evacuated (one row per name in ``exit_names``)."""
    if agents_df is None or agents_df.empty:
        return pd.DataFrame({C.EXIT: list(exit_names), C.EVACUATED: [0] * len(exit_names)})
    te = pd.to_numeric(agents_df[C.T_EXIT], errors="coerce")
    out = agents_df.loc[te <= t + 1e-9, C.EXIT].astype(str).str.strip().value_counts()
    return pd.DataFrame({C.EXIT: list(exit_names),
                         C.EVACUATED: [int(out.get(e, 0)) for e in exit_names]})


# ------------------------------------------------------------------ drawing
def exit_colours(scene) -> dict[str, str]:
    """Exit name -> colour, in scene order (more than 9 exits: the 9 colours, then their
    light tab20 partners, so that up to 18 exits get colours of their own)."""
    pal = _PALETTE if len(scene.exits) <= len(_PALETTE) else _PALETTE + _PALETTE_LIGHT
    return {e.name: pal[i % len(pal)] for i, e in enumerate(scene.exits)}


def _label_pos(scene, e: Exit, gap: float = 0.5) -> tuple[float, float]:
    d = scene.wall_thickness + gap
    return e.x + e.normal[0] * d, e.y + e.normal[1] * d


def view_limits(scene, margin: float = 1.05) -> tuple[tuple[float, float], tuple[float, float]]:
    """Axis limits: the walls plus room for the exit numbers."""
    b = scene.bounds
    m = scene.wall_thickness + margin
    return (b.x0 - m, b.x1 + m), (b.y0 - m, b.y1 + m)


def draw_scene(ax, scene, exit_counts: pd.DataFrame | None = None) -> list:
    """Static layer: floor, walls (filled), sign areas, exits numbered. Returns the
    exit-count text artists (updated by :func:`set_exit_counts`)."""
    from matplotlib.patches import Polygon, Rectangle

    for r in scene.passages:
        ax.add_patch(Rectangle((r.x0, r.y0), r.width, r.height, facecolor=FLOOR,
                               edgecolor="none", zorder=0))
    if getattr(scene, "floor", None) is not None:   # a floor plan (§8): polygon, obstacles
        draw_floor(ax, scene)
    for s in [s for s in scene.signs if not getattr(s.area, "shape", None)]:   # rectangles (polygons: draw_floor)
        a = s.area
        ax.add_patch(Rectangle((a.x0, a.y0), a.width, a.height, facecolor="none",
                               edgecolor=AREA_EDGE, linestyle=(0, (3, 3)), linewidth=0.8, zorder=1))
    for w in scene.walls():   # Rect, or an oriented Box (drawn from its corners)
        ax.add_patch(Polygon(w.corners(), closed=True, facecolor=WALL, edgecolor="none", zorder=4)
                     if isinstance(w, Box) else
                     Rectangle((w.x0, w.y0), w.width, w.height, facecolor=WALL, edgecolor="none", zorder=4))
    cols = exit_colours(scene)
    texts = []
    for e in scene.exits:
        tx, ty = e.tangent
        h = 0.5 * e.width
        # the opening: a coloured bar across the gap in the wall
        wx, wy = e.normal[0] * 0.5 * scene.wall_thickness, e.normal[1] * 0.5 * scene.wall_thickness
        ax.plot([e.x - tx * h + wx, e.x + tx * h + wx], [e.y - ty * h + wy, e.y + ty * h + wy],
                color=cols[e.name], linewidth=4, solid_capstyle="butt", zorder=5)
        lx, ly = _label_pos(scene, e)
        ax.text(lx, ly, e.name, ha="center", va="center", fontsize=10, fontweight="bold",
                color="white", zorder=6,
                bbox=dict(boxstyle="circle,pad=0.25", facecolor=cols[e.name], edgecolor="black",
                          linewidth=0.8))
        # label + evacuated count beside the number, along the wall
        off = 0.75
        ha = "left" if e.normal[1] != 0 else "center"
        px, py = (lx + off, ly) if e.normal[1] != 0 else (lx, ly + (off if e.normal[0] else 0))
        if e.normal[0] != 0:
            px, py = lx, ly - 0.9
        texts.append(ax.text(px, py, "", ha=ha, va="center", fontsize=8, color="#222222", zorder=6))
    set_exit_counts(texts, scene, exit_counts)
    (x0, x1), (y0, y1) = view_limits(scene)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.tick_params(labelsize=8)
    return texts


def draw_floor(ax, scene) -> None:
    """A floor plan's walkable polygon (holes left out) as floor, its obstacles filled as
    walls (docs/model.md §8 "Floor plans")."""
    from matplotlib.patches import PathPatch, Polygon as MplPolygon
    from matplotlib.path import Path

    rings = scene.walkable_rings()
    verts, codes = [], []
    for ring in rings:
        verts += list(ring) + [ring[0]]
        codes += [Path.MOVETO] + [Path.LINETO] * (len(ring) - 1) + [Path.CLOSEPOLY]
    ax.add_patch(PathPatch(Path(verts, codes), facecolor=FLOOR, edgecolor="none", zorder=0))
    for o in scene.obstacles:
        ax.add_patch(MplPolygon(o[0], closed=True, facecolor=WALL, edgecolor="none", zorder=4))
    for s in scene.signs:   # polygon sign areas (rectangles: draw_scene)
        if getattr(s.area, "shape", None):
            ax.add_patch(MplPolygon(s.area.shape[0], closed=True, facecolor="none", edgecolor=AREA_EDGE,
                                    linestyle=(0, (3, 3)), linewidth=0.8, zorder=1))


def set_exit_counts(texts, scene, exit_counts: pd.DataFrame | None) -> None:
    n = {} if exit_counts is None else dict(zip(exit_counts[C.EXIT].astype(str),
                                                exit_counts[C.EVACUATED]))
    for txt, e in zip(texts, scene.exits):
        lab = e.label or f"exit {e.name}"
        txt.set_text(f"{lab}: {int(n[e.name])} out" if e.name in n else lab)


def draw_evacuees(ax, scene, snapshot: pd.DataFrame, radius: float):
    """Discs to scale (diameter 2 r in data units) coloured by target exit."""
    from matplotlib.collections import EllipseCollection

    cols = exit_colours(scene)
    tg = snapshot[C.TARGET].fillna("").astype(str).to_numpy()
    face = [cols.get(t, NO_TARGET) for t in tg]
    n = len(snapshot)
    coll = EllipseCollection(np.full(n, 2 * radius), np.full(n, 2 * radius), np.zeros(n),
                             units="xy", offsets=snapshot[[C.X, C.Y]].to_numpy(float),
                             offset_transform=ax.transData, facecolors=face,
                             edgecolors="#202020", linewidths=0.4, zorder=3)
    ax.add_collection(coll)
    return coll


def sign_anchor(area) -> tuple[float, float]:
    """Where a sign's arrows start: a rectangle's centre; a polygon area's centroid, even
    when it lies outside a non-convex area (a half ring round a corridor mouth: its centre
    of curvature side, in front of the mouth), docs/model.md §8 "Floor plans"."""
    shape = getattr(area, "shape", None)
    if not shape:
        return area.centre
    ring = np.asarray(shape[0], dtype=float)
    x, y = ring[:, 0], ring[:, 1]
    xn, yn = np.roll(x, -1), np.roll(y, -1)
    cross = x * yn - xn * y
    a = 0.5 * cross.sum()
    if abs(a) < 1e-12:
        return area.centre
    return (float(((x + xn) * cross).sum() / (6 * a)), float(((y + yn) * cross).sum() / (6 * a)))


def _unit(dx, dy):
    n = math.hypot(dx, dy)
    return (dx / n, dy / n) if n > 0 else (0.0, 0.0)


def draw_signs(ax, scene, sign_state: pd.DataFrame | None, arm_counts: pd.DataFrame | None,
               threshold: float | None = None) -> list:
    """Each sign's display as arrows from its crossroad centre toward its routes' arms
    (solid, exit colour: shown; dashed outline: switched off), the display in words
    above the crossroad, and each arm's count beside it. Returns the artists."""
    from matplotlib.patches import FancyArrow

    cols = exit_colours(scene)
    state = {} if sign_state is None else dict(zip(sign_state[C.SIGN].astype(str),
                                                   sign_state[C.DISPLAY].astype(str)))
    counts = {} if arm_counts is None else {(str(s), str(e)): int(c) for s, e, c in
                                            arm_counts[[C.SIGN, C.EXIT, "count"]].itertuples(index=False)}
    arts = []
    for s in scene.signs:
        cx, cy = sign_anchor(s.area)
        disp = state.get(s.name)
        half = 0.5 * min(s.area.width, s.area.height)
        for r in s.routes:
            ux, uy = _unit(r.arm.centre[0] - cx, r.arm.centre[1] - cy)
            shown = disp is not None and (disp == "both" or disp == r.exit)
            L = 0.92 * half + 0.4
            a = FancyArrow(cx + ux * 0.15, cy + uy * 0.15, ux * L, uy * L, width=0.32,
                           head_width=0.85, head_length=0.55, length_includes_head=True,
                           facecolor=cols.get(r.exit, "k") if shown else "none",
                           edgecolor="black" if shown else "#555555",
                           linestyle="-" if shown else (0, (2, 2)),
                           linewidth=1.2, alpha=0.8 if shown else 0.9, zorder=7)
            ax.add_patch(a)
            arts.append(a)
            # arm count beside the arm, outside its wall (to the right of a vertical arm,
            # above a horizontal one)
            if (s.name, r.exit) in counts:
                arm = r.arm
                n = counts[(s.name, r.exit)]
                label = f"in arm to {r.exit}: {n}"
                if threshold is not None and math.isfinite(threshold) and n > threshold:
                    label += " > T"
                if arm.height >= arm.width:
                    pos = (arm.x1 + scene.wall_thickness + 0.15, arm.centre[1])
                    kw = dict(ha="left", va="center")
                else:
                    pos = (arm.centre[0], arm.y1 + scene.wall_thickness + 0.15)
                    kw = dict(ha="center", va="bottom")
                arts.append(ax.text(*pos, label, fontsize=8, zorder=7,
                                    color=cols.get(r.exit, "k"), fontweight="bold", **kw))
        words = ("no display" if disp is None else "shows both" if disp == "both"
                 else f"shows only {disp}")
        if getattr(s.area, "shape", None):
            # a polygon area (floor plans): name and display on the side away from the arms
            arm_y = np.mean([r.arm.centre[1] for r in s.routes])
            below = arm_y > cy
            arts.append(ax.text(cx, s.area.y0 - 0.3 if below else s.area.y1 + 0.3,
                                f"sign {s.name}: {words}", ha="center",
                                va="top" if below else "bottom", fontsize=8, zorder=7, color="black",
                                bbox=dict(facecolor="white", edgecolor="none", pad=1.0, alpha=0.8)))
            continue
        # sign name and display: left of the crossroad, just outside the top wall
        arts.append(ax.text(s.area.x0 - scene.wall_thickness - 0.15,
                            s.area.y1 + scene.wall_thickness + 0.2,
                            f"sign {s.name}:\n{words}", ha="right", va="bottom", fontsize=8,
                            zorder=7, color="black"))
    return arts


def target_legend(ax, scene, snapshot: pd.DataFrame, loc="upper center",
                  bbox_to_anchor=(0.5, -0.13), **kw):
    """Legend below the axes: one entry per exit colour with the number heading there."""
    from matplotlib.lines import Line2D

    cols = exit_colours(scene)
    tc = compute_target_counts(snapshot, scene.exit_names)
    handles = []
    for name, n in zip(tc[C.TARGET], tc["count"]):
        if name == "":
            if n == 0:
                continue
            label, c = f"no target yet: {n}", NO_TARGET
        else:
            label, c = f"to exit {name}: {n}", cols[name]
        handles.append(Line2D([], [], marker="o", linestyle="none", markersize=8,
                              markerfacecolor=c, markeredgecolor="#202020", label=label))
    return ax.legend(handles=handles, loc=loc, bbox_to_anchor=bbox_to_anchor,
                     ncol=min(len(handles), LEGEND_COLUMNS), fontsize=8, frameon=False, handletextpad=0.3,
                     columnspacing=1.2, **kw)


def panel_title(title: str, snapshot: pd.DataFrame) -> str:
    t = float(snapshot[C.T].iloc[0]) if len(snapshot) else math.nan
    return f"{title}   |   t = {t:.1f} s   |   {len(snapshot)} evacuees inside"


def draw_panel(ax, scene, title, snapshot, sign_state, radius, exit_counts=None,
               threshold=None, closed=(), blocks=()) -> None:
    draw_scene(ax, scene, exit_counts)
    draw_closed_exits(ax, scene, closed)
    draw_blocks(ax, blocks)
    draw_evacuees(ax, scene, snapshot, radius)
    draw_signs(ax, scene, sign_state, compute_arm_counts(snapshot, scene), threshold)
    target_legend(ax, scene, snapshot)
    ax.set_title(panel_title(title, snapshot), fontsize=11, loc="left")


def figure_size(scene, panels: int, width: float | None = None) -> tuple[float, float]:
    """Inches: ``width`` (default 13, and 1 inch per 6 m beyond 78 m of scene, at most 24,
    so that a large floor plan's discs stay visible), panels one above the other."""
    (x0, x1), (y0, y1) = view_limits(scene)
    if width is None:
        width = min(24.0, max(13.0, (x1 - x0) / 6.0))
    h = width * 0.9 * (y1 - y0) / (x1 - x0) + 1.3
    return width, panels * h + 0.5


def plot_fig9(scene, snapshots: Sequence[tuple], path, radius: float,
              exit_counts: Sequence[pd.DataFrame | None] | None = None,
              thresholds: Sequence[float | None] | None = None, suptitle: str | None = None,
              dpi: int = 130, closed_exits: Sequence[Sequence[str]] | None = None,
              blocks: Sequence | None = None):
    """Panels one above the other, one per ``(title, snapshot_df, sign_state_df)``.

    ``exit_counts`` (optional, per panel): :func:`compute_exit_counts` output shown by
    the exits. ``thresholds`` (optional, per panel): a policy-B threshold shown with
    the arm counts. ``closed_exits`` (optional, per panel): exits drawn closed
    (:func:`compute_closed_exits`). ``blocks`` (optional, per panel): blocks drawn
    (:func:`compute_blocks`). Writes ``path`` (PNG) and returns it.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(snapshots)
    if n == 0:
        raise ValueError("plot_fig9 needs at least one snapshot")
    fig, axes = plt.subplots(n, 1, figsize=figure_size(scene, n), squeeze=False)
    for i, (ax, (title, snap, st)) in enumerate(zip(axes[:, 0], snapshots)):
        ec = exit_counts[i] if exit_counts is not None else None
        th = thresholds[i] if thresholds is not None else None
        cl = closed_exits[i] if closed_exits is not None else ()
        bl = blocks[i] if blocks is not None else ()
        draw_panel(ax, scene, title, snap, st, radius, ec, th, cl, bl)
    top = 1.0
    if suptitle:
        fig.suptitle(suptitle, fontsize=12)
        top = 1.0 - 0.45 / fig.get_figheight()
    fig.tight_layout(h_pad=4.0, rect=(0, 0, 1, top))
    path = str(path)
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight", pad_inches=0.15)
    plt.close(fig)
    return path


def threshold_of(meta: dict) -> float | None:
    """The sign threshold of a policy-B run (None for policy A)."""
    if str(meta.get("policy")) != "B" or meta.get("threshold") is None:
        return None
    return float(meta["threshold"])


def make_fig9(run_dirs: Sequence, t: float = 6.0, out="results/fig9_t6.png") -> str:
    """Fig. 9 from run directories (one panel each, in the given order) at time ``t``."""
    runs = [load_run(d) for d in run_dirs]
    scene = runs[0].scene
    panels, ecs, ths, cls, bls = [], [], [], [], []
    for r in runs:
        snap = compute_snapshot(r.traj, t)
        ts = float(snap[C.T].iloc[0]) if len(snap) else t
        ec = compute_exit_counts(r.agents, ts, scene.exit_names) if r.agents is not None else None
        out_n = int(ec[C.EVACUATED].sum()) if ec is not None else r.n_evacuees - len(snap)
        panels.append((f"{r.title()}: {out_n} of {r.n_evacuees} out",
                       snap, compute_sign_state(r.signs, ts)))
        ecs.append(ec)
        ths.append(threshold_of(r.meta))
        cls.append(compute_closed_exits(r.events, ts))
        bls.append(compute_blocks(r.events, ts))
    return plot_fig9(scene, panels, out, runs[0].radius, exit_counts=ecs, thresholds=ths,
                     closed_exits=cls, blocks=bls,
                     suptitle=f"Fig. 9: {scene.name} at t = {t:g} s (colour: exit each evacuee "
                              "heads for; arrows: what each sign shows)")
