"""Cost per agent-step of JuPedSim on one of our scenes (the peer of ./run.sh bench --peer).

Runs inside the peer's own virtual environment (made by evac.workflows.peer.ensure_venv), never in
the system Python:

    VENV/bin/python peer/jupedsim_bench.py SCENE.json [--steps 300] [--warm-s 1.0]
        [--models social_force,collision_free_speed]

SCENE.json is written by evac.workflows.peer.scene_for_peer: the walkable polygon, the exits as
polygons just inside the exit lines, the agents' start positions and desired speeds and
their radius (and our mass, not used: see below). For each model the scene is built
afresh: walkable area from the polygon, one exit stage per exit (an agent whose centre
enters it is removed), one journey per exit, each agent sent to its nearest exit by
straight-line distance from its start to the exit's centre (JuPedSim then routes it
there on its own navigation mesh; our signs and exit choice are not modelled), dt from
the file (0.01 s). After warm_s of simulated time, ``steps`` calls of
Simulation.iterate() are timed; the cost is the wall time divided by the agents inside
summed over those steps (as ./run.sh bench does).

An agent the model pushes out of the walkable area makes the next iterate() fail
("Point ... is outside of accessible area", before any agent moves); such agents are
removed and the step repeated, and reported as ``agents_lost`` with the simulated times
(``lost_at_s``). JuPedSim's social force model at dt = 0.01 s does this now and then at
our starting density (about 3 agents/m^2, discs touching): in trials on the corridor,
none of 12 seeds with 250 agents but 3 of 4 with 2,500 lost agents (0-3 %), all
within the first second. A smaller dt does not help (more are lost).

Models: jupedsim.SocialForceModel (agent parameters SocialForceModelAgentParameters)
and jupedsim.CollisionFreeSpeedModel (CollisionFreeSpeedModelAgentParameters), each
with JuPedSim's defaults except the radius and desired speed from our scene; the social
force model keeps its default mass of 80 kg (with our 60 kg, 2 of 12 seeds with 250
agents lost 50 and 104 agents; with 80 kg none did). Prints one JSON line on stdout.
"""
from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
import traceback

import jupedsim as jps
import numpy as np
import shapely
from shapely.geometry import Polygon

MODELS = ("social_force", "collision_free_speed")


def walkable(desc: dict) -> Polygon:
    """The walkable area as a shapely polygon, checked against the scene's area."""
    w = desc["walkable"]
    poly = Polygon(w["shell"], w.get("holes") or [])
    if not poly.is_valid:
        raise ValueError(f"walkable polygon is not valid: {shapely.is_valid_reason(poly)}")
    if abs(poly.area - desc["walkable_area"]) > 1e-6 * max(1.0, desc["walkable_area"]):
        raise ValueError(f"walkable polygon area {poly.area} != scene area {desc['walkable_area']}")
    return poly


def nearest_exits(xy: np.ndarray, exits: list[dict]) -> np.ndarray:
    """Index of the exit whose centre is nearest (straight line) to each start."""
    c = np.array([e["centre"] for e in exits], dtype=float)
    return np.argmin(((xy[:, None, :] - c[None, :, :]) ** 2).sum(axis=2), axis=1)


def model_and_agent(name: str, radius: float):
    """(model, function (position, journey, stage, v0) -> agent parameters) for ``name``."""
    if name == "social_force":
        def agent(pos, journey, stage, v0):
            return jps.SocialForceModelAgentParameters(position=pos, journey_id=journey, stage_id=stage,
                                                       desired_speed=v0, radius=radius)
        return jps.SocialForceModel(), agent
    if name == "collision_free_speed":
        def agent(pos, journey, stage, v0):
            return jps.CollisionFreeSpeedModelAgentParameters(position=pos, journey_id=journey,
                                                              stage_id=stage, desired_speed=v0, radius=radius)
        return jps.CollisionFreeSpeedModel(), agent
    raise ValueError(f"unknown model {name!r}; known: {', '.join(MODELS)}")


def build(desc: dict, name: str):
    """A fresh jupedsim.Simulation of the scene with ``name``'s model and all agents."""
    geometry = walkable(desc)
    exits = desc["exits"]
    model, agent = model_and_agent(name, desc["model"]["radius"])
    sim = jps.Simulation(model=model, geometry=geometry, dt=desc["dt"])
    stages, journeys = [], []
    for e in exits:
        poly = Polygon(e["polygon"])
        if not geometry.covers(poly):
            raise ValueError(f"exit {e['name']}'s polygon is not inside the walkable area")
        s = sim.add_exit_stage(poly)
        stages.append(s)
        journeys.append(sim.add_journey(jps.JourneyDescription([s])))
    xy = np.asarray(desc["agents"]["xy"], dtype=float).reshape(-1, 2)
    v0 = np.asarray(desc["agents"]["v0"], dtype=float)
    target = nearest_exits(xy, exits)
    for (x, y), v, k in zip(xy.tolist(), v0.tolist(), target.tolist()):
        try:
            sim.add_agent(agent((x, y), journeys[k], stages[k], v))
        except Exception as exc:
            raise RuntimeError(f"adding the agent at ({x:.4f}, {y:.4f}) failed: {exc}") from exc
    return sim, np.bincount(target, minlength=len(exits)).tolist()


class Stepper:
    """Simulation.iterate() that removes agents pushed out of the walkable area."""

    def __init__(self, sim, geometry: Polygon):
        self.sim, self.geometry = sim, geometry
        self.lost_at: list[float] = []

    def _remove_outside(self, exc: Exception) -> None:
        agents = list(self.sim.agents())
        pts = shapely.points([a.position for a in agents]) if agents else []
        out = [a.id for a, ok in zip(agents, shapely.covers(self.geometry, pts)) if not ok]
        if not out:
            raise exc
        for i in out:
            self.sim.mark_agent_for_removal(i)
        self.lost_at += [round(self.sim.elapsed_time(), 6)] * len(out)

    def iterate(self, count: int = 1) -> None:
        end = self.sim.iteration_count() + count
        while self.sim.iteration_count() < end:
            try:
                self.sim.iterate(end - self.sim.iteration_count())
            except RuntimeError as exc:
                if "outside of accessible area" not in str(exc):
                    raise
                self._remove_outside(exc)


def measure(desc: dict, name: str, steps: int, warm_s: float) -> dict:
    """Build, warm up and time ``steps`` iterations of one model."""
    t0 = time.perf_counter()
    sim, chosen = build(desc, name)
    setup = time.perf_counter() - t0
    stepper = Stepper(sim, walkable(desc))
    n_start = sim.agent_count()
    warm = int(round(warm_s / sim.delta_time()))
    if warm:
        stepper.iterate(warm)
    n0 = sim.agent_count()
    agent_steps, done = 0, 0
    c0, p0 = time.perf_counter(), time.process_time()
    for _ in range(steps):
        n = sim.agent_count()
        if n == 0:
            break
        agent_steps += n
        stepper.iterate()
        done += 1
    wall, cpu = time.perf_counter() - c0, time.process_time() - p0
    n1 = sim.agent_count()
    out = {"steps": done, "warm_steps": warm, "agents_start": n_start, "agents_measured": [n0, n1],
           "agent_steps": agent_steps, "wall_s": wall, "setup_s": setup,
           "elapsed_time_s": sim.elapsed_time(), "agents_lost": len(stepper.lost_at),
           "lost_at_s": stepper.lost_at[:50], "agents_per_exit_at_start": chosen}
    if stepper.lost_at:
        out["warning"] = (f"{len(stepper.lost_at)} agents ({100 * len(stepper.lost_at) / n_start:.1f} %) pushed out "
                          f"of the walkable area by the model (first at {stepper.lost_at[0]} s) and removed")
    if agent_steps:
        out["us_per_agent_step"] = 1e6 * wall / agent_steps
        out["cpu_us_per_agent_step"] = 1e6 * cpu / agent_steps
        out["steps_per_s"] = done / wall if wall > 0 else math.inf
    else:
        out["error"] = f"no agents left to time after {warm_s} s of warm-up"
    return out


def versions() -> dict:
    b = jps.get_build_info()
    return {"jupedsim": jps.__version__, "library_version": b.library_version,
            "git_commit_hash": b.git_commit_hash, "compiler": f"{b.compiler} {b.compiler_version}",
            "python": platform.python_version(), "numpy": np.__version__, "shapely": shapely.__version__}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene_json")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--warm-s", type=float, default=1.0)
    ap.add_argument("--models", default=",".join(MODELS))
    a = ap.parse_args(argv)
    with open(a.scene_json) as f:
        desc = json.load(f)
    out = {"peer": "jupedsim", "version": jps.__version__, "versions": versions(), "dt": desc["dt"],
           "scene": desc.get("scene"), "steps_requested": a.steps, "warm_s": a.warm_s,
           "agents": len(desc["agents"]["v0"]), "models": {}}
    for name in [m.strip() for m in a.models.split(",") if m.strip()]:
        try:
            r = measure(desc, name, a.steps, a.warm_s)
        except Exception as exc:
            traceback.print_exc()
            r = {"error": f"{type(exc).__name__}: {exc}"}
        out["models"][name] = r
        msg = r.get("error") or (f"{r['us_per_agent_step']:.2f} us/agent-step over {r['steps']} steps, "
                                 f"agents {r['agents_measured'][0]} -> {r['agents_measured'][1]} "
                                 f"({r['agents_lost']} pushed out of the walkable area and removed), "
                                 f"set-up {r['setup_s']:.2f} s")
        print(f"jupedsim {jps.__version__} {name}: {msg}", file=sys.stderr)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
