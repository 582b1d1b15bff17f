"""The run viewer: one self-contained HTML page (no network: scripts, styles and data
inlined) replaying one or more run directories in a browser (``./run.sh view``,
docs/architecture.md "Run viewer").

Reads run directories through evac.run.rundir (column names from evac.columns):
trajectories.csv (required), agents.csv, exits.csv, signs.csv, events.csv, contacts.csv
and crowd_fields.csv where present, run.json (scene_data, radius, policy, t_end).
``compute_*`` functions turn DataFrames (or a Scene) into the parts of the page's
payload and are testable without a browser; :func:`build_payload` joins them per run;
:func:`render_html` inlines the assets of postprocess/viewer/ (viewer.html, viewer.css,
viewer.js) and the payload into one page.

Packing (the page decodes it with typed arrays): per run a dense frames x evacuees
layout, one frame per trajectory sample time, evacuees in agents.csv order:
positions as Int16 (x - cx) / q, (y - cy) / q about the view's centre, ``q`` m a unit
(1 mm, or coarser for plans over 65 m across), -32768 where the evacuee is not inside
at that sample; speed |v| as Uint8 in units of SPEED_Q m/s; the target exit as Uint8
(its index in the scene's exits, 255: none yet); contact force (contacts.csv's
f_contact, the sample at or before the frame's time) as Uint16 in N. Each array is
base64 of its little-endian bytes.
"""
from __future__ import annotations

import base64
import json
import math
import re
from html import escape as html_escape
from pathlib import Path

import numpy as np
import pandas as pd

from evac import columns as C
from evac.model.floorplan import region_shape
from evac.run import rundir

from . import fig9 as F

ASSETS = Path(__file__).resolve().parent / "viewer"
ABSENT = -32768          # Int16 position of an evacuee not inside at a sample
NO_TARGET = 255          # Uint8 target of an evacuee without one
SPEED_Q = 0.02           # m/s per Uint8 unit of speed (up to 5.1 m/s)
FORCE_MAX = 65535        # N, Uint16 ceiling of the contact force
INT16_SPAN = 32000       # largest |quantised coordinate|
TIME_DIGITS = 6          # sample times are matched rounded to this many decimals
CONTACT_FORCE = "f_contact"
NEEDS_TRAJECTORIES = ("re-run with --trajectories 0.5 (e.g. ./run.sh simulate SCENE "
                      "--trajectories 0.5 --out DIR)")


class ViewError(ValueError):
    """Input the viewer cannot show, with the fix in the message."""


# ------------------------------------------------------------------ packing
def pack(arr: np.ndarray) -> dict:
    """An array as {"dtype", "shape", "b64"}: base64 of its little-endian bytes."""
    a = np.ascontiguousarray(arr)
    le = a.astype(a.dtype.newbyteorder("<"), copy=False)
    return {"dtype": a.dtype.name, "shape": list(a.shape),
            "b64": base64.b64encode(le.tobytes()).decode("ascii")}


def unpack(d: dict) -> np.ndarray:
    """The array of :func:`pack` (the page does the same with typed arrays)."""
    raw = base64.b64decode(d["b64"])
    return np.frombuffer(raw, dtype=np.dtype(d["dtype"]).newbyteorder("<")).reshape(d["shape"])


# ------------------------------------------------------------------ compute
def _ring(points) -> list:
    return [[round(float(x), 4), round(float(y), 4)] for x, y in points]


def _shape_rings(r) -> list:
    """Rings of a Rect or a polygon Region (floor plans), as lists of [x, y]."""
    return [_ring(ring) for ring in region_shape(r)]


def compute_geometry(scene) -> dict:
    """The floor plan to draw (docs/model.md §8): the walkable rings (exterior, holes),
    the wall boxes' corners, the obstacles, the exits (centre, width, outward normal,
    colour of fig9.exit_colours, the wall box filling a closed one, §12) and the signs
    (recognition area, anchor of the arrows, each route's arm), the view limits, m."""
    cols = F.exit_colours(scene)
    (x0, x1), (y0, y1) = F.view_limits(scene)
    exits = []
    for k, e in enumerate(scene.exits):
        exits.append({"name": e.name, "label": e.label or f"exit {e.name}", "x": float(e.x),
                      "y": float(e.y), "width": float(e.width),
                      "normal": [float(e.normal[0]), float(e.normal[1])], "colour": cols[e.name],
                      "box": _ring(scene.exit_box(k).corners())})
    signs = []
    for s in scene.signs:
        ax, ay = F.sign_anchor(s.area)
        signs.append({"name": s.name, "area": _shape_rings(s.area), "anchor": [float(ax), float(ay)],
                      "routes": [{"exit": r.exit, "arm": _shape_rings(r.arm),
                                  "centre": [float(r.arm.centre[0]), float(r.arm.centre[1])]}
                                 for r in s.routes]})
    return {"scene": scene.name, "view": [float(x0), float(x1), float(y0), float(y1)],
            "wall_thickness": float(scene.wall_thickness),
            "floor": [_ring(r) for r in scene.walkable_rings()],
            "walls": [_ring(w.corners()) for w in scene.walls()],
            "obstacles": [_ring(o[0]) for o in scene.obstacles],
            "exits": exits, "signs": signs}


def compute_sample_times(traj_df: pd.DataFrame) -> np.ndarray:
    """The distinct sample times of trajectories.csv, sorted, s."""
    t = np.round(traj_df[C.T].to_numpy(float), TIME_DIGITS)
    return np.unique(t)


def quantum(view) -> float:
    """Metres per Int16 unit for a view [x0, x1, y0, y1]: 1 mm, or coarser so that the
    half extent fits in INT16_SPAN units."""
    half = 0.5 * max(view[1] - view[0], view[3] - view[2])
    return max(1e-3, math.ceil(half / INT16_SPAN * 1e4) / 1e4)


def compute_frames(traj_df: pd.DataFrame, agent_ids, exit_names, view) -> dict:
    """Dense frames x evacuees arrays from trajectories.csv: ``times`` (s), ``x``, ``y``
    (Int16 about the view centre in units of ``q`` m, ABSENT when not inside), ``speed``
    (Uint8, SPEED_Q m/s), ``target`` (Uint8 exit index, NO_TARGET), and ``q``, ``cx``, ``cy``.
    ``agent_ids``: the evacuees' ids in column order (agents.csv's order)."""
    times = compute_sample_times(traj_df)
    ids = np.asarray(agent_ids)
    col_of = pd.Series(np.arange(len(ids)), index=ids)
    fr = np.searchsorted(times, np.round(traj_df[C.T].to_numpy(float), TIME_DIGITS))
    ag = traj_df[C.AGENT].to_numpy()
    known = np.isin(ag, ids)
    if not known.all():
        raise ViewError(f"trajectories.csv names evacuees not in agents.csv (e.g. {ag[~known][0]}); "
                        "the run directory is inconsistent: " + NEEDS_TRAJECTORIES)
    col = col_of.loc[ag].to_numpy()
    q = quantum(view)
    cx, cy = 0.5 * (view[0] + view[1]), 0.5 * (view[2] + view[3])
    shape = (len(times), len(ids))
    x = np.full(shape, ABSENT, np.int16)
    y = np.full(shape, ABSENT, np.int16)
    lim = INT16_SPAN + 700
    x[fr, col] = np.clip(np.round((traj_df[C.X].to_numpy(float) - cx) / q), -lim, lim)
    y[fr, col] = np.clip(np.round((traj_df[C.Y].to_numpy(float) - cy) / q), -lim, lim)
    sp = np.hypot(traj_df[C.VX].to_numpy(float), traj_df[C.VY].to_numpy(float))
    speed = np.zeros(shape, np.uint8)
    speed[fr, col] = np.clip(np.round(np.nan_to_num(sp) / SPEED_Q), 0, 255)
    index = {n: i for i, n in enumerate(exit_names)}
    tg = traj_df[C.TARGET].fillna("").astype(str).str.strip() if C.TARGET in traj_df else \
        pd.Series([""] * len(traj_df))
    target = np.full(shape, NO_TARGET, np.uint8)
    target[fr, col] = np.array([index.get(v, NO_TARGET) for v in tg], dtype=np.uint8)
    return {"times": times, "x": x, "y": y, "speed": speed, "target": target,
            "q": q, "cx": cx, "cy": cy}


def compute_contact_frames(contacts_df: pd.DataFrame, agent_ids, times) -> np.ndarray:
    """Frames x evacuees Uint16 contact force (N, contacts.csv's f_contact rounded, at the
    contacts sample at or before each frame time; 0 where none)."""
    ids = np.asarray(agent_ids)
    out = np.zeros((len(times), len(ids)), np.uint16)
    if contacts_df is None or contacts_df.empty:
        return out
    ct = np.round(contacts_df[C.T].to_numpy(float), TIME_DIGITS)
    cts = np.unique(ct)
    k = np.searchsorted(cts, np.asarray(times) + 1e-9, side="right") - 1   # contact sample per frame
    col_of = pd.Series(np.arange(len(ids)), index=ids)
    ag = contacts_df[C.AGENT].to_numpy()
    ok = np.isin(ag, ids)
    f = np.clip(np.round(np.nan_to_num(contacts_df[CONTACT_FORCE].to_numpy(float))), 0, FORCE_MAX)
    by_sample = np.zeros((len(cts), len(ids)), np.uint16)
    by_sample[np.searchsorted(cts, ct[ok]), col_of.loc[ag[ok]].to_numpy()] = f[ok]
    has = k >= 0
    out[has] = by_sample[k[has]]
    return out


def compute_exit_times(agents_df: pd.DataFrame | None) -> list:
    """The sorted exit times (agents.csv t_exit, s) of those who got out."""
    if agents_df is None or agents_df.empty:
        return []
    te = pd.to_numeric(agents_df[C.T_EXIT], errors="coerce").to_numpy(float)
    return [round(float(v), 6) for v in np.sort(te[np.isfinite(te)])]


def compute_agent_exit_times(agents_df: pd.DataFrame | None, agent_ids) -> np.ndarray:
    """Float64 exit time per evacuee in ``agent_ids`` order (inf: never out), s."""
    out = np.full(len(agent_ids), np.inf)
    if agents_df is None or agents_df.empty:
        return out
    te = pd.Series(pd.to_numeric(agents_df[C.T_EXIT], errors="coerce").to_numpy(float),
                   index=agents_df[C.AGENT].to_numpy())
    v = te.reindex(np.asarray(agent_ids)).to_numpy(float)
    return np.where(np.isfinite(v), v, np.inf)


def scale_max(values, floor: float = 1.0) -> float:
    """Top of a colour scale: the 99th percentile of ``values`` to 2 significant digits
    (at least ``floor``)."""
    v = np.asarray(values, dtype=float)
    if v.size == 0:
        return floor
    p = float(np.percentile(v, 99))
    if p <= floor:
        return floor
    mag = 10 ** math.floor(math.log10(p) - 1)
    return float(math.ceil(p / mag) * mag)


def compute_exit_log(agents_df: pd.DataFrame | None, exit_names) -> dict:
    """Per exit, the sorted times evacuees left through it (agents.csv exit, t_exit)."""
    out = {n: [] for n in exit_names}
    if agents_df is None or agents_df.empty:
        return out
    te = pd.to_numeric(agents_df[C.T_EXIT], errors="coerce")
    ex = agents_df[C.EXIT].fillna("").astype(str).str.strip()
    for n in exit_names:
        v = te[(ex == n) & te.notna()].to_numpy(float)
        out[n] = [round(float(t), 6) for t in np.sort(v)]
    return out


def compute_closed_intervals(events_df: pd.DataFrame | None, exit_names,
                             closed_at_start=()) -> dict:
    """Per exit, the intervals [t0, t1] it was closed (events.csv close_exit / open_exit,
    docs/model.md §12; t0 = 0 for an exit closed at the start, t1 None: closed to the end)."""
    state = {n: (0.0 if n in closed_at_start else None) for n in exit_names}
    out = {n: [] for n in exit_names}
    if events_df is not None and not events_df.empty:
        df = events_df[events_df[C.EVENT].astype(str).isin(["close_exit", "open_exit"])]
        df = df.assign(_t=pd.to_numeric(df[C.T])).sort_values("_t", kind="stable")
        for t, ev, name in zip(df["_t"], df[C.EVENT].astype(str), df[C.EVENT_TARGET].astype(str)):
            if name not in state:
                continue
            if ev == "close_exit" and state[name] is None:
                state[name] = float(t)
            elif ev == "open_exit" and state[name] is not None:
                out[name].append([state[name], float(t)])
                state[name] = None
    for n, t0 in state.items():
        if t0 is not None:
            out[n].append([t0, None])
    return out


def compute_block_log(events_df: pd.DataFrame | None) -> list:
    """The blocks of events.csv (§12): rectangle [x0, x1, y0, y1] (m), the time it was first
    avoided and the time its wall body was placed (``block`` row; None: not placed)."""
    if events_df is None or events_df.empty:
        return []
    out: dict[tuple, dict] = {}
    for t, ev, target in zip(pd.to_numeric(events_df[C.T]), events_df[C.EVENT].astype(str),
                             events_df[C.EVENT_TARGET].astype(str)):
        if ev not in ("avoid", "block"):
            continue
        key = tuple(float(v) for v in target.split(","))
        b = out.setdefault(key, {"rect": list(key), "avoid": float(t), "block": None})
        b["avoid"] = min(b["avoid"], float(t))
        if ev == "block" and b["block"] is None:
            b["block"] = float(t)
    return list(out.values())


def compute_sign_log(signs_df: pd.DataFrame | None) -> dict:
    """Per sign, its display changes from signs.csv: [{t, display, counts {exit: n}}] in
    time order (counts: the count_<exit> columns it saw, where not empty)."""
    if signs_df is None or signs_df.empty:
        return {}
    cnt = [c for c in signs_df.columns if str(c).startswith(C.COUNT_PREFIX)]
    out: dict[str, list] = {}
    df = signs_df.assign(_t=pd.to_numeric(signs_df[C.T])).sort_values("_t", kind="stable")
    for _, row in df.iterrows():
        counts = {c[len(C.COUNT_PREFIX):]: int(row[c]) for c in cnt
                  if pd.notna(row[c]) and str(row[c]).strip() != ""}
        out.setdefault(str(row[C.SIGN]), []).append({"t": float(row["_t"]),
                                                     "display": str(row[C.DISPLAY]), "counts": counts})
    return out


def compute_field_grid(fields_df: pd.DataFrame | None) -> dict | None:
    """crowd_fields.csv (each field's maximum per cell over the run) as a grid: cell side
    (m, from the spacing of the cell centres), centres x, y and, per field, values (None
    for NaN); None without the file."""
    if fields_df is None or fields_df.empty:
        return None
    xs = np.unique(np.round(fields_df[C.X].to_numpy(float), 6))
    ys = np.unique(np.round(fields_df[C.Y].to_numpy(float), 6))
    steps = np.concatenate([np.diff(xs), np.diff(ys)])
    steps = steps[steps > 1e-9]
    cell = float(steps.min()) if len(steps) else 0.5
    out = {"cell": round(cell, 6), "x": [round(float(v), 4) for v in fields_df[C.X]],
           "y": [round(float(v), 4) for v in fields_df[C.Y]], "fields": {}}
    for f in C.FIELDS:
        if f in fields_df:
            v = pd.to_numeric(fields_df[f], errors="coerce").to_numpy(float)
            out["fields"][f] = [None if not np.isfinite(a) else float(f"{a:.5g}") for a in v]
    return out


def geometry_key(geometry: dict) -> str:
    """What two runs must share to be shown on one clock: the scene's drawn geometry."""
    g = {k: geometry[k] for k in ("floor", "walls", "obstacles", "view")}
    g["exits"] = [(e["name"], e["x"], e["y"], e["width"]) for e in geometry["exits"]]
    return json.dumps(g, sort_keys=True)


# ------------------------------------------------------------------ runs
def _run_label(meta: dict, path: Path) -> str:
    preset = (meta.get("model") or {}).get("preset") or meta.get("preset")
    label = f"{path.name}: {F.run_title(meta)}"
    return label + (f", preset {preset}" if preset and preset != "paper" else "")


def run_payload(run_dir) -> dict:
    """The payload of one run directory (ViewError naming the fix when it cannot be shown)."""
    path = Path(run_dir)
    try:
        r = rundir.read_run(path)
    except FileNotFoundError as exc:
        raise ViewError(f"{exc}. Fix: give a run directory written by ./run.sh simulate") from None
    if not r.has(rundir.TRAJECTORIES_CSV):
        raise ViewError(f"{path}: no {rundir.TRAJECTORIES_CSV} (positions were not recorded). "
                        f"Fix: {NEEDS_TRAJECTORIES}")
    scene = r.scene
    geo = compute_geometry(scene)
    traj = r.trajectories
    if traj.empty:
        raise ViewError(f"{path}: {rundir.TRAJECTORIES_CSV} has no samples. Fix: {NEEDS_TRAJECTORIES}")
    agents = r.agents if r.has(rundir.AGENTS_CSV) else None
    ids = (agents[C.AGENT].to_numpy() if agents is not None else np.unique(traj[C.AGENT].to_numpy()))
    fr = compute_frames(traj, ids, scene.exit_names, geo["view"])
    contacts = r.contacts if r.has(rundir.CONTACTS_CSV) else None
    events = r.events if r.has(rundir.EVENTS_CSV) else None
    meta = r.meta
    n = int(meta.get("n_evacuees", len(ids)))
    exit_times = compute_exit_times(agents)
    t_end = max([float(fr["times"][-1])] + exit_times[-1:] +
                ([float(meta["t_end"])] if meta.get("t_end") is not None else []))
    radius = float((meta.get("model") or {}).get("radius", scene.model.radius))
    arrays = {"x": pack(fr["x"]), "y": pack(fr["y"]), "speed": pack(fr["speed"]),
              "target": pack(fr["target"])}
    arrays["t_exit"] = pack(compute_agent_exit_times(agents, ids))
    force_max = None
    if contacts is not None:
        force = compute_contact_frames(contacts, ids, fr["times"])
        arrays["force"] = pack(force)
        force_max = scale_max(force[force > 0])
    fields = (compute_field_grid(r.table(rundir.CROWD_FIELDS_CSV))
              if r.has(rundir.CROWD_FIELDS_CSV) else None)
    return {"label": _run_label(meta, path), "dir": str(path), "status": r.status,
            "policy": meta.get("policy"), "threshold": meta.get("threshold"), "seed": meta.get("seed"),
            "n": n, "radius": radius, "t_end": t_end, "times": [float(t) for t in fr["times"]],
            "q": fr["q"], "cx": fr["cx"], "cy": fr["cy"], "speed_q": SPEED_Q,
            "speed_max": scale_max(fr["speed"][fr["x"] != ABSENT] * SPEED_Q, floor=0.5), "force_max": force_max,
            "arrays": arrays, "exit_times": exit_times,
            "exit_log": compute_exit_log(agents, scene.exit_names),
            "closed": compute_closed_intervals(events, scene.exit_names, scene.closed_at_start),
            "blocks": compute_block_log(events),
            "signs": compute_sign_log(r.signs if r.has(rundir.SIGNS_CSV) else None),
            "fields": fields, "geometry": geo}


def build_payload(run_dirs) -> dict:
    """The page's payload: the shared geometry and one entry per run (command-line order);
    ViewError when runs are of different scenes."""
    if not run_dirs:
        raise ViewError("no run directory given. Fix: ./run.sh view RUN_DIR [RUN_DIR ...]")
    runs = [run_payload(d) for d in run_dirs]
    key = geometry_key(runs[0]["geometry"])
    for r in runs[1:]:
        if geometry_key(r["geometry"]) != key:
            raise ViewError(f"{r['dir']} is of scene '{r['geometry']['scene']}' (or a different floor "
                            f"plan) and {runs[0]['dir']} of '{runs[0]['geometry']['scene']}': runs on one "
                            "clock must share the scene. Fix: view them with separate ./run.sh view "
                            "commands")
    geometry = runs[0]["geometry"]
    for r in runs:
        del r["geometry"]
    return {"format": 1, "geometry": geometry, "runs": runs,
            "t_end": max(r["t_end"] for r in runs)}


# ------------------------------------------------------------------ page
def _script_safe(text: str) -> str:
    return text.replace("</", "<\\/")


def render_html(payload: dict, title: str = "") -> str:
    """The page: viewer.html with viewer.css, viewer.js and the payload (JSON in a
    non-executed script element) inlined."""
    html = (ASSETS / "viewer.html").read_text(encoding="utf-8")
    css = (ASSETS / "viewer.css").read_text(encoding="utf-8")
    js = (ASSETS / "viewer.js").read_text(encoding="utf-8")
    data = _script_safe(json.dumps(payload, separators=(",", ":"), allow_nan=False))
    title = html_escape(title or f"{payload['geometry']['scene']}: run viewer")
    parts = {"/*__CSS__*/": css, "/*__JS__*/": _script_safe(js), "__DATA__": data, "__TITLE__": title}
    missing = [k for k in parts if k not in html]
    if missing:
        raise RuntimeError(f"{ASSETS / 'viewer.html'}: placeholder {missing[0]} missing")
    # one pass: inserted text is never searched again for placeholders
    html = re.sub("|".join(re.escape(k) for k in parts), lambda m: parts[m.group(0)], html)
    return html


def write_view(run_dirs, out) -> str:
    """Build the page of ``run_dirs`` and write it to ``out``; returns the path."""
    payload = build_payload([str(d) for d in run_dirs])
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".part")
    tmp.write_text(render_html(payload), encoding="utf-8")
    tmp.replace(out)
    return str(out)
