"""Peer comparison: the same scene in JuPedSim, in its own virtual environment.

``./run.sh bench --peer`` measures a peer simulator's cost per agent-step on our scene,
on the same machine, next to ours. JuPedSim (pinned to ``PEER_VERSION``) is installed
with pip into a virtual environment made from Debian's Python (``/usr/bin/python3 -m
venv``), never into the system Python; this module runs in the system Python and never
imports JuPedSim (nor YADE). ``peer/jupedsim_bench.py`` runs inside that environment
and reads the JSON scene description written by :func:`scene_for_peer`.

Only the simulation library is installed (``jupedsim`` with ``--no-deps``, then the
libraries ``import jupedsim`` needs: numpy, shapely, deprecated); its visualizer's
dependencies (PySide6, VTK, about 1.3 GB) are left out.
"""
from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import tempfile
from pathlib import Path

import numpy as np

from ..model.geometry import signed_area
from ..paths import REPO
from .venv import VenvError, cache_dir, clean_env, ensure

PEER_VERSION = "1.4.2"
# What `import jupedsim` needs (the ranges of jupedsim 1.4.2's own requirements).
PEER_REQUIREMENTS = ("numpy~=2.2", "shapely~=2.0", "deprecated~=1.2.18")
HERE = Path(REPO)
BENCH_SCRIPT = HERE / "peer" / "jupedsim_bench.py"
DT = 0.01              # s, the peer's time step
# m, depth of an exit polygon inside the exit line. JuPedSim removes an agent when its
# centre enters the polygon, and the exit line is a wall there: with the social force
# model's default wall repulsion (2000 N, range 0.08 m) an agent alone stops about
# r + 0.08 ln(2000 N tau / (m v0)) = 0.44 m from the wall (v0 = 0.8 m/s, m = 80 kg, tau =
# 0.5 s), so a 0.3 m strip keeps the last agents in the scene forever; 0.6 m removes them.
EXIT_DEPTH = 0.6


class PeerError(VenvError):
    """The peer's environment could not be made, or its run failed; the message says why."""


def default_venv() -> str:
    """Default place of the peer's virtual environment."""
    return os.path.join(cache_dir(), f"peer-venv-jupedsim-{PEER_VERSION}")


def ensure_venv(path: str | None = None) -> str:
    """The python of a virtual environment at ``path`` (default :func:`default_venv`)
    holding jupedsim ``PEER_VERSION``; made with /usr/bin/python3 -m venv and pip if it
    is not there yet (:func:`evac.workflows.venv.ensure`: jupedsim with ``--no-deps``,
    then ``PEER_REQUIREMENTS``). Raises :class:`PeerError` saying what is missing."""
    return ensure(path or default_venv(), module="jupedsim", version=PEER_VERSION, who="the peer",
                  installs=[["--no-deps", f"jupedsim=={PEER_VERSION}"], list(PEER_REQUIREMENTS)],
                  error=PeerError)


# ---------------------------------------------------------------- scene description

def _rings(edges) -> list[list[tuple[float, float]]]:
    """Closed rings (walkable area on the left) chained from the union's boundary edges."""
    starts: dict[tuple[float, float], list[int]] = {}
    segs = []
    for g in edges:
        tx, ty = -g.normal[1], g.normal[0]          # walkable on the left of (tx, ty)
        a, b = (g.x0, g.y0), (g.x1, g.y1)
        if tx + ty < 0:
            a, b = b, a
        starts.setdefault(a, []).append(len(segs))
        segs.append((a, b))
    if any(len(v) > 1 for v in starts.values()):
        raise ValueError("the walkable area has a corner where passages touch only at a point; "
                         "the peer's polygon cannot be made")
    used = [False] * len(segs)
    rings = []
    for i in range(len(segs)):
        if used[i]:
            continue
        ring, j = [], i
        while not used[j]:
            used[j] = True
            ring.append(segs[j][0])
            nxt = starts.get(segs[j][1])
            if not nxt:
                raise ValueError(f"boundary of the walkable area is not closed at {segs[j][1]}")
            j = nxt[0]
        rings.append(ring)
    return rings


def walkable_polygon(passages) -> dict:
    """Union of the passage rectangles as {'shell': ring, 'holes': [ring, ...]}.

    Rings are lists of [x, y] without the closing point; the shell counter-clockwise,
    holes clockwise."""
    from ..model.geometry import boundary_edges
    rings = _rings(boundary_edges(passages))
    outer = [r for r in rings if signed_area(r) > 0]
    if len(outer) != 1:
        raise ValueError(f"the walkable area has {len(outer)} outer boundaries; one connected area is needed")
    holes = [r for r in rings if signed_area(r) < 0]
    return {"shell": [list(p) for p in outer[0]], "holes": [[list(p) for p in h] for h in holes]}


def walkable_of(scene) -> dict:
    """The scene's walkable area as {'shell', 'holes'} (see walkable_polygon): the union of
    its passages, or a floor plan's polygon with its obstacles as holes (docs/model.md §8)."""
    if not getattr(scene, "floor_plan", False):
        return walkable_polygon(scene.passages)
    poly = scene.walkable_polygon()

    def ring(r):
        return [[float(x), float(y)] for x, y in list(r.coords)[:-1]]
    return {"shell": ring(poly.exterior), "holes": [ring(h) for h in poly.interiors]}


def exit_polygon(ex, depth: float = EXIT_DEPTH) -> list[list[float]]:
    """The exit opening extended ``depth`` m inside: a width x depth rectangle (counter-
    clockwise) with one side on the exit line."""
    nx, ny = ex.normal
    tx, ty = -ny, nx
    h = 0.5 * ex.width
    a = (ex.x - h * tx, ex.y - h * ty)
    b = (ex.x + h * tx, ex.y + h * ty)
    c = (b[0] - depth * nx, b[1] - depth * ny)
    d = (a[0] - depth * nx, a[1] - depth * ny)
    pts = [a, b, c, d]
    if signed_area(pts) < 0:
        pts.reverse()
    return [[float(x), float(y)] for x, y in pts]


def scene_for_peer(scene, seed: int = 1) -> dict:
    """JSON-able description of a loaded scene for the peer: walkable polygon (union of
    the passages), exits as polygons just inside the exit lines, our evacuees' start
    positions and free speeds (``place_evacuees`` with the same seed) and the
    model parameters that have a peer counterpart (radius, mass; the peer uses the radius)."""
    from ..model.population import place_evacuees
    xy0, v0 = place_evacuees(scene, seed)
    r = float(scene.model.radius)
    depth = max(EXIT_DEPTH, 2.0 * r)   # agents' centres (>= r from walls) must enter it
    exits = []
    for ex in scene.exits:
        nx, ny = ex.normal
        tx, ty = -ny, nx
        h = 0.5 * ex.width
        exits.append({"name": ex.name, "label": ex.label, "centre": [ex.x, ex.y], "width": ex.width,
                      "normal": list(ex.normal),
                      "line": [[ex.x - h * tx, ex.y - h * ty], [ex.x + h * tx, ex.y + h * ty]],
                      "polygon": exit_polygon(ex, depth)})
    return {
        "format": 1,
        "scene": scene.name,
        "path": scene.path,
        "walkable": walkable_of(scene),
        "walkable_area": float(scene.walkable_area),
        "passages": [[p.x0, p.x1, p.y0, p.y1] for p in scene.passages],
        "exits": exits,
        "exit_depth": depth,
        "agents": {"xy": np.asarray(xy0, dtype=float).tolist(), "v0": np.asarray(v0, dtype=float).tolist()},
        "model": {"radius": r, "mass": float(scene.model.mass)},
        "seed": seed,
        "dt": DT,
    }


# ---------------------------------------------------------------- running the peer

def machine() -> dict:
    """CPU, cores and load of this machine (the peer runs on it too)."""
    cpu = ""
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True, timeout=30).stdout
        cpu = next((ln.split(":", 1)[1].strip() for ln in out.splitlines() if ln.startswith("Model name")), "")
    except (OSError, subprocess.TimeoutExpired):
        pass
    if not cpu:
        try:
            with open("/proc/cpuinfo") as f:
                cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), "")
        except OSError:
            pass
    return {"description": f"{cpu or platform.processor() or 'unknown CPU'}, {os.cpu_count()} cores, "
                           f"{platform.machine()}", "cores": os.cpu_count(), "load_before": os.getloadavg()}


def run_peer(scene_path: str, steps: int, warm_s: float = 1.0,
             models=("social_force", "collision_free_speed"), seed: int = 1, venv: str | None = None,
             timeout: float | None = None) -> dict:
    """Run ``peer/jupedsim_bench.py`` on the scene in the peer's venv; its JSON result.

    Per model: ``us_per_agent_step`` (wall time of ``steps`` iterations after
    ``warm_s`` s, divided by the agents inside summed over those steps),
    ``cpu_us_per_agent_step``, ``steps``, ``agents_measured`` [start, end], ``setup_s``;
    plus ``version`` and ``machine``. ``venv`` is the venv's directory (default
    :func:`default_venv`; made if missing)."""
    from ..model.scene import load_scene
    if steps < 1:
        raise ValueError(f"steps must be >= 1 (got {steps})")
    python = ensure_venv(venv)
    desc = scene_for_peer(load_scene(scene_path), seed=seed)
    mach = machine()
    with tempfile.TemporaryDirectory(prefix="evac-peer-") as tmp:
        inp = os.path.join(tmp, "scene.json")
        with open(inp, "w") as f:
            json.dump(desc, f)
        cmd = [python, "-s", str(BENCH_SCRIPT), inp, "--steps", str(steps), "--warm-s", repr(float(warm_s)),
               "--models", ",".join(models)]
        try:
            p = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), cwd=tmp, timeout=timeout)
        except subprocess.TimeoutExpired:
            raise PeerError(f"the peer run took more than {timeout:.0f} s: {' '.join(cmd)}") from None
    if p.returncode != 0:
        raise PeerError(f"the peer run failed (exit {p.returncode}): {' '.join(cmd)}\n{p.stderr[-3000:]}")
    lines = p.stdout.strip().splitlines()
    try:
        out = json.loads(lines[-1])
    except (IndexError, json.JSONDecodeError):
        raise PeerError(f"the peer run printed no JSON result:\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}") from None
    mach["load_after"] = os.getloadavg()
    out["machine"] = mach
    out["scene_path"] = os.path.abspath(scene_path)
    out["agents"] = len(desc["agents"]["v0"])
    out["venv"] = os.path.dirname(os.path.dirname(python))
    for m in out.get("models", {}).values():
        if not (isinstance(m.get("us_per_agent_step"), (int, float)) and math.isfinite(m["us_per_agent_step"])):
            m.setdefault("error", "no finite timing")
    return out
