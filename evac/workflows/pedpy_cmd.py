"""``./run.sh pedpy RUN_DIR``: PedPy's analysis of one of our runs, next to our own numbers
(docs/pedpy.md).

A run written with ``--trajectories EVERY_S`` holds trajectories.txt (PedPy's text format)
and geometry.wkt (the walkable area). PedPy (pinned to ``PEDPY_VERSION``) is installed
with pip into its own virtual environment made from Debian's Python
(:func:`evac.workflows.venv.ensure`, as the peer's), never into the system Python; this
module never imports PedPy. ``peer/pedpy_analysis.py`` runs inside that environment on
the measurement setup written by :func:`measurement_setup`: per exit a measurement line
``OFFSET`` m inside the exit line (our evacuees leave when their centre crosses the exit
line, so no recorded point lies beyond it: a line on the exit line itself is never
crossed in the data) and a measurement area behind it. :func:`ours` computes the same
quantities from our own files (exits.csv, agents.csv, trajectories.csv) and
:func:`agreement` compares them.
"""
from __future__ import annotations

import json
import math
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from ..paths import REPO
from ..run import rundir
from .venv import VenvError, cache_dir, clean_env, ensure

PEDPY_VERSION = "1.5.1"   # needs Python >= 3.11 (Debian 12's is 3.11.2)
SCRIPT = Path(REPO) / "peer" / "pedpy_analysis.py"
PEDPY_JSON = rundir.PEDPY_JSON   # default output, in the run directory
OFFSET = 0.5       # m, measurement line inside the exit line (> one sample's walk, 0.15 m)
DEPTH = 2.0        # m, depth of the measurement area behind the line
QUANTILES = (0.1, 0.9)   # of the steady flow (postprocess/flows.py steady_flow)
DELTA_FRAME = 50   # frames, window of PedPy's compute_flow
SPEED_FRAME_STEP = 5   # frames, of PedPy's compute_individual_speed
# agreement asserted by tests/test_pedpy.py and reported by the command (docs/pedpy.md)
FLOW_TOLERANCE = 0.05      # relative, steady flow at the line vs at the exit line
DENSITY_TOLERANCE = 1e-9   # 1/m^2, PedPy's classic density vs our count / area


class PedPyError(VenvError):
    """PedPy's environment could not be made, or the analysis failed; the message says why."""


def default_venv() -> str:
    """Default place of PedPy's virtual environment."""
    return os.path.join(cache_dir(), f"pedpy-venv-{PEDPY_VERSION}")


def ensure_venv(path: str | None = None) -> str:
    """The python of a virtual environment at ``path`` (default :func:`default_venv`)
    holding pedpy ``PEDPY_VERSION`` (with the requirements pip resolves within PedPy's
    own pinned ranges); made if it is not there yet. Raises :class:`PedPyError`."""
    return ensure(path or default_venv(), module="pedpy", version=PEDPY_VERSION, who="PedPy",
                  installs=[[f"pedpy=={PEDPY_VERSION}"]], error=PedPyError)


# ---------------------------------------------------------------- measurement setup

def _piece_through(line, p, polygon):
    """The piece of ``line`` inside ``polygon`` that passes through the point ``p``."""
    from shapely.geometry import Point
    cut = line.intersection(polygon)
    parts = getattr(cut, "geoms", [cut])
    pt = Point(p)
    best = min((g for g in parts if g.geom_type == "LineString"), key=lambda g: g.distance(pt))
    if best.distance(pt) > 1e-9:
        raise ValueError(f"the measurement line at {p} is outside the walkable area")
    return best


def exit_measurement(polygon, ex, offset: float = OFFSET, depth: float = DEPTH) -> dict:
    """Measurement line and area of one exit: the line parallel to the exit line,
    ``offset`` m inside it, across the walkable ``polygon`` there; the area the rectangle
    from the line to ``offset + depth`` m inside (depth halved until the rectangle lies in
    the walkable area, as PedPy needs a convex area), counter-clockwise."""
    from shapely.geometry import LineString, Polygon
    n = np.asarray(ex.normal, dtype=float)
    tan = np.array([-n[1], n[0]])
    p = np.array([ex.x, ex.y]) - offset * n
    minx, miny, maxx, maxy = polygon.bounds
    big = 2.0 * math.hypot(maxx - minx, maxy - miny)
    piece = _piece_through(LineString([p - big * tan, p + big * tan]), p, polygon)
    a, b = (np.asarray(c, dtype=float) for c in list(piece.coords)[:2])
    d = depth
    while True:
        ring = [a, b, b - d * n, a - d * n]
        rect = Polygon([tuple(map(float, q)) for q in ring])
        if polygon.buffer(1e-9).contains(rect) or d < 0.05:
            break
        d *= 0.5
    coords = [[float(x), float(y)] for x, y in list(rect.exterior.coords)[:-1]]
    if Polygon(coords).exterior.is_ccw is False:
        coords.reverse()
    return {"name": ex.name, "line": [[float(v) for v in a], [float(v) for v in b]],
            "area": coords, "offset_m": offset, "depth_m": d}


def measurement_setup(run_dir, offset: float = OFFSET, depth: float = DEPTH) -> dict:
    """The setup the venv script reads: the run's trajectories.txt and geometry.wkt and
    per exit :func:`exit_measurement` (from the scene's walkable polygon, the same one
    geometry.wkt was written from). FileNotFoundError without those files."""
    run = rundir.read_run(run_dir)
    for name in (rundir.TRAJECTORIES_TXT, rundir.GEOMETRY_WKT):
        if not run.has(name):
            raise FileNotFoundError(f"{run_dir}: no {name}; run the scene with --trajectories 0.1 "
                                    "(./run.sh simulate SCENE --out DIR --trajectories 0.1)")
        run.file(name)   # the run's own (rundir.check_file): StaleFile if an earlier run's
    scene = run.scene
    polygon = scene.walkable_polygon()
    return {"trajectories": str(run.path.resolve() / rundir.TRAJECTORIES_TXT),
            "geometry": str(run.path.resolve() / rundir.GEOMETRY_WKT),
            "exits": [exit_measurement(polygon, ex, offset, depth) for ex in scene.exits],
            "quantiles": list(QUANTILES), "delta_frame": DELTA_FRAME,
            "speed_frame_step": SPEED_FRAME_STEP,
            "title": f"PedPy {PEDPY_VERSION} on our run {run.path.name}: scene {scene.name}, "
                     f"policy {run.meta.get('policy')}, seed {run.meta.get('seed')}"}


def run_pedpy(run_dir, figure: str | None = None, venv: str | None = None, setup: dict | None = None,
              timeout: float | None = 1800) -> dict:
    """Run peer/pedpy_analysis.py on a run directory in PedPy's venv (made if missing);
    its JSON result (per exit: crossings, N-t flow, classic density; see the script)."""
    python = ensure_venv(venv)
    setup = measurement_setup(run_dir) if setup is None else setup
    with tempfile.TemporaryDirectory(prefix="evac-pedpy-") as tmp:
        sp, op = os.path.join(tmp, "setup.json"), os.path.join(tmp, "out.json")
        with open(sp, "w") as f:
            json.dump(setup, f)
        cmd = [python, "-s", str(SCRIPT), sp, op] + (["--figure", os.path.abspath(figure)] if figure else [])
        t0 = time.perf_counter()
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), cwd=tmp, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise PedPyError(f"the PedPy analysis took more than {timeout:.0f} s: {' '.join(cmd)}") from None
        if p.returncode != 0:
            raise PedPyError(f"the PedPy analysis failed (exit {p.returncode}): {' '.join(cmd)}\n"
                             f"{p.stderr[-3000:]}")
        with open(op) as f:
            out = json.load(f)
    out["analysis_s"] = time.perf_counter() - t0
    out["venv"] = os.path.dirname(os.path.dirname(python))
    return out


# ---------------------------------------------------------------- our own numbers

def ours(run_dir, setup: dict) -> dict:
    """Our numbers for the same setup, per exit: ``evacuated`` (exits.csv), the
    evacuees who got out there (agents.csv), ``steady_flow_per_s`` of their exit times
    (postprocess/flows.py), and ``density`` (per frame of trajectories.txt: our samples
    strictly inside the measurement area / its area, from trajectories.csv)."""
    from shapely.geometry import Point, Polygon
    from shapely.prepared import prep

    from postprocess.flows import steady_flow

    run = rundir.read_run(run_dir)
    agents, exits, tr = run.agents, run.exits, run.trajectories
    frame_s = float(run.meta["run"]["trajectories_every"])
    steps = max(1, int(round(frame_s / float(run.meta["dt"]))))
    frame_s = steps * float(run.meta["dt"])          # the sampling interval the run used
    frame = np.rint(tr["t"].to_numpy(dtype=float) / frame_s).astype(int)
    frames = np.arange(frame.min(), frame.max() + 1)
    out = {}
    for ex in setup["exits"]:
        name = ex["name"]
        poly = Polygon(ex["area"])
        inside = prep(poly)
        m = np.fromiter((inside.contains(Point(x, y)) for x, y in zip(tr["x"], tr["y"])), bool, len(tr))
        counts = np.bincount(frame[m] - frames[0], minlength=len(frames))
        got = agents[agents["exit"] == name]
        out[name] = {
            "evacuated": int(exits.loc[exits["exit"] == name, "evacuated"].iloc[0]),
            "agents": sorted(got["agent"].astype(int).tolist()),
            "steady_flow_per_s": steady_flow(got["t_exit"].to_numpy(dtype=float), *QUANTILES),
            "first_exit_s": float(got["t_exit"].min()) if len(got) else None,
            "last_exit_s": float(got["t_exit"].max()) if len(got) else None,
            "density": {"frame": frames.tolist(), "per_m2": (counts / poly.area).tolist()},
        }
    return out


def agreement(ped: dict, own: dict) -> dict:
    """Per exit: PedPy's crossings against our evacuees (count, and who), the relative
    difference of the steady flows, the largest difference of the densities per frame."""
    out = {}
    for name, p in ped["exits"].items():
        o = own[name]
        crossed = set(p["crossing"]["id"])
        left = set(o["agents"])
        fp, fo = p["steady_flow_per_s"], o["steady_flow_per_s"]
        dp = dict(zip(p["density"]["frame"], p["density"]["per_m2"]))
        do = dict(zip(o["density"]["frame"], o["density"]["per_m2"]))
        out[name] = {
            "crossed": len(crossed), "evacuated": o["evacuated"],
            "crossed_not_evacuated": sorted(crossed - left), "evacuated_not_crossed": sorted(left - crossed),
            "steady_flow_pedpy": fp, "steady_flow_ours": fo,
            "flow_rel_diff": (abs(fp - fo) / fo if fp is not None and fo and math.isfinite(fo) else None),
            "density_frames": len(set(dp) | set(do)),
            "density_max_abs_diff": max(abs(dp.get(k, 0.0) - do.get(k, 0.0)) for k in set(dp) | set(do)),
            "mean_density_occupied_pedpy": p["mean_density_occupied_per_m2"],
        }
    return out


def report_lines(ped: dict, agree: dict) -> list[str]:
    lines = [f"PedPy {ped['pedpy_version']}: {ped['agents']} evacuees, frames {ped['frames'][0]}-"
             f"{ped['frames'][1]} at {ped['frame_rate']:g} /s, walkable area {ped['walkable_area_m2']:.2f} m^2 "
             f"({ped['holes']} holes), points outside it: {ped['points_outside_walkable_area']}"]
    lines.append(f"{'exit':>6} {'crossed':>8} {'evacuated':>9} {'flow PedPy':>11} {'flow ours':>10} "
                 f"{'rel diff':>9} {'density max |diff|':>18} {'mean density':>13}")
    for name, a in agree.items():
        def f(v, fmt):
            return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)
        lines.append(f"{name:>6} {a['crossed']:>8d} {a['evacuated']:>9d} {f(a['steady_flow_pedpy'], '.3f'):>11} "
                     f"{f(a['steady_flow_ours'], '.3f'):>10} {f(a['flow_rel_diff'], '.2%'):>9} "
                     f"{f(a['density_max_abs_diff'], '.2g'):>18} {f(a['mean_density_occupied_pedpy'], '.3f'):>13}")
    return lines


def cmd_pedpy(args) -> int:
    if not os.path.isdir(args.run_dir):
        print(f"error: {args.run_dir} is not a directory", flush=True)
        return 2
    try:
        setup = measurement_setup(args.run_dir, args.offset, args.depth)
        mine = ours(args.run_dir, setup)
        ped = run_pedpy(args.run_dir, figure=args.figure, venv=args.venv, setup=setup)
    except (PedPyError, FileNotFoundError, rundir.StaleFile) as exc:
        print(f"error: {exc}")
        return 2
    agree = agreement(ped, mine)
    out = args.out or os.path.join(args.run_dir, PEDPY_JSON)
    with open(out, "w") as f:
        json.dump({"run_dir": os.path.abspath(args.run_dir), "setup": setup, "pedpy": ped,
                   "agreement": agree}, f, indent=1)
        f.write("\n")
    print("\n".join(report_lines(ped, agree)))
    print(f"wrote {out}" + (f" and {args.figure}" if args.figure else ""))
    return 0


def register(sub) -> None:
    p = sub.add_parser("pedpy", help="PedPy's analysis of a run with trajectories (its own venv, made once)")
    p.add_argument("run_dir", metavar="RUN_DIR", help="run directory written with --trajectories EVERY_S")
    p.add_argument("--out", default=None, help=f"JSON to write (default RUN_DIR/{PEDPY_JSON})")
    p.add_argument("--figure", default=None, metavar="PNG", help="also draw PedPy's plots into PNG")
    p.add_argument("--offset", type=float, default=OFFSET,
                   help=f"m, measurement line inside each exit line (default {OFFSET})")
    p.add_argument("--depth", type=float, default=DEPTH,
                   help=f"m, depth of the measurement area behind the line (default {DEPTH})")
    p.add_argument("--venv", default=None, help="PedPy's virtual environment (default: "
                                                "$EVAC_CACHE_DIR/pedpy-venv-VERSION, made if missing)")
    p.set_defaults(func=cmd_pedpy)
