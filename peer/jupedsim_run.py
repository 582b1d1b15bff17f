"""One evacuation of one of our scenes in JuPedSim, to its end (the peer of ./run.sh validate --peer).

Runs inside the peer's own virtual environment (made by evac.workflows.peer.ensure_venv), never in
the system Python; needs only the standard library, numpy, shapely and jupedsim:

    VENV/bin/python peer/jupedsim_run.py SCENE.json RESULT.json

SCENE.json is written by evac.workflows.peer_validate.peer_input: the walkable polygon
(the union of our passages), per exit its line, its outward normal and the stage polygon
(a strip just *outside* the exit line, of the exit's width, added to the walkable area
as a short doorway), our evacuees' start positions and free speeds, their radius, and
``run``: {"model", "t_max" (s), "trajectories_every" (s, 0: none)}; ``dt`` (s).

Each agent is sent to its assigned exit (``agents.exit``, an index per agent, -1 none: a
spawn group's exit) or else its nearest exit (straight line from its start to the exit
line's centre); JuPedSim routes it there on its navigation mesh. Models: collision-free
speed, social force, anticipation velocity, each with JuPedSim's defaults but the radius
and desired speed. JuPedSim flags an agent whose
centre lies in an exit stage's polygon and removes it at the start of the next step; the
exit time written is the end of the step in which its centre first lay beyond the exit
line (the removal time minus one step), as our own runs count it. A trajectory sample
leaves out agents already beyond their exit line (they are out).

An agent the model pushes out of the walkable area makes Simulation.iterate() fail
("... outside of accessible area"); it is removed, the step repeated, and the agent
reported in ``lost`` (with the time and its last position); the run's status is then
"failed". The simulation ends when every agent is out (status "completed") or at t_max
("timeout"). RESULT.json: status, reason, t_end, steps, per agent exit (index or null),
t_exit (null if not out), x_end/y_end (last position of those not out), the lost agents,
the trajectory samples [t, agent, x, y] and versions.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import jupedsim as jps
import numpy as np
import shapely
from shapely.geometry import Polygon

from jupedsim_bench import walkable   # the same directory: the walkable area, checked

MODELS = ("collision_free_speed", "social_force", "anticipation_velocity")


def geometry(desc: dict) -> Polygon:
    """The walkable area (our passages' union) plus each exit's doorway strip."""
    poly = walkable(desc)
    doors = [Polygon(e["polygon"]) for e in desc["exits"]]
    geo = shapely.union_all([poly] + doors)
    if geo.geom_type != "Polygon":
        raise ValueError(f"walkable area with the doorways is a {geo.geom_type}, not one polygon")
    return shapely.normalize(geo)


def nearest_exits(xy: np.ndarray, exits: list[dict]) -> np.ndarray:
    """Index of the exit whose centre is nearest (straight line) to each start."""
    c = np.array([e["centre"] for e in exits], dtype=float)
    return np.argmin(((xy[:, None, :] - c[None, :, :]) ** 2).sum(axis=2), axis=1)


def targets(desc: dict, xy: np.ndarray) -> np.ndarray:
    """Each agent's exit: its assigned one (``agents.exit`` >= 0, a spawn group's exit),
    else the nearest (:func:`nearest_exits`)."""
    if not len(xy):
        return np.zeros(0, dtype=int)
    near = nearest_exits(xy, desc["exits"])
    given = np.asarray(desc["agents"].get("exit", [-1] * len(xy)), dtype=int)
    return np.where(given >= 0, given, near)


def model_and_agent(name: str, radius: float):
    """(model, function (position, journey, stage, v0) -> agent parameters), JuPedSim's
    defaults but the radius and desired speed."""
    if name == "collision_free_speed":
        def agent(pos, journey, stage, v0):
            return jps.CollisionFreeSpeedModelAgentParameters(position=pos, journey_id=journey,
                                                              stage_id=stage, desired_speed=v0, radius=radius)
        return jps.CollisionFreeSpeedModel(), agent
    if name == "social_force":
        def agent(pos, journey, stage, v0):
            return jps.SocialForceModelAgentParameters(position=pos, journey_id=journey, stage_id=stage,
                                                       desired_speed=v0, radius=radius)
        return jps.SocialForceModel(), agent
    if name == "anticipation_velocity":
        def agent(pos, journey, stage, v0):
            return jps.AnticipationVelocityModelAgentParameters(position=pos, journey_id=journey, stage_id=stage,
                                                                desired_speed=v0, radius=radius)
        return jps.AnticipationVelocityModel(), agent
    raise ValueError(f"unknown model {name!r}; known: {', '.join(MODELS)}")


def simulate(desc: dict) -> dict:
    """Build the scene and run it to the end; the result (module docstring)."""
    run = desc["run"]
    geo = geometry(desc)
    exits = desc["exits"]
    model, agent = model_and_agent(run["model"], float(desc["model"]["radius"]))
    dt = float(desc["dt"])
    sim = jps.Simulation(model=model, geometry=geo, dt=dt)
    stage_polys = [Polygon(e["polygon"]) for e in exits]
    stages, journeys = [], []
    for p in stage_polys:
        s = sim.add_exit_stage(p)
        stages.append(s)
        journeys.append(sim.add_journey(jps.JourneyDescription([s])))
    xy = np.asarray(desc["agents"]["xy"], dtype=float).reshape(-1, 2)
    v0 = np.asarray(desc["agents"]["v0"], dtype=float)
    n = len(v0)
    target = targets(desc, xy)
    index = {}   # JuPedSim id -> our agent index
    for i, ((x, y), v, k) in enumerate(zip(xy.tolist(), v0.tolist(), target.tolist())):
        try:
            index[sim.add_agent(agent((x, y), journeys[k], stages[k], v))] = i
        except Exception as exc:
            raise RuntimeError(f"adding agent {i} at ({x:.4f}, {y:.4f}) failed: {exc}") from exc
    t_exit = [None] * n
    last = {i: (float(x), float(y)) for i, (x, y) in enumerate(xy.tolist())}
    lost = []
    every = float(run.get("trajectories_every") or 0.0)
    sample_k = int(round(every / dt)) if every > 0 else 0
    traj = []
    doors = shapely.union_all(stage_polys)
    t_max = float(run["t_max"])
    max_steps = int(math.ceil(t_max / dt - 1e-9))

    def sample():
        agents = list(sim.agents())
        if not agents:
            return
        pos = [a.position for a in agents]
        out = shapely.covers(doors, shapely.points(pos))
        t = round(sim.elapsed_time(), 9)
        for a, p, beyond in zip(agents, pos, out):
            i = index[a.id]
            last[i] = (p[0], p[1])
            if not beyond:
                traj.append([t, i, p[0], p[1]])

    wall0 = time.perf_counter()
    if sample_k:
        sample()
    inside = set(index)
    while sim.iteration_count() < max_steps and sim.agent_count() > 0:
        t_before = sim.elapsed_time()
        try:
            sim.iterate()
        except RuntimeError as exc:
            if "outside of accessible area" not in str(exc):
                raise
            agents = list(sim.agents())
            ok = shapely.covers(geo, shapely.points([a.position for a in agents]))
            bad = [a for a, good in zip(agents, ok) if not good]
            if not bad:
                raise
            for a in bad:
                i = index[a.id]
                lost.append({"agent": i, "t": round(t_before, 9), "x": a.position[0], "y": a.position[1]})
                last[i] = (a.position[0], a.position[1])
                inside.discard(a.id)
                sim.mark_agent_for_removal(a.id)
            continue
        if sim.agent_count() < len(inside):
            now = {a.id for a in sim.agents()}
            for jid in inside - now:
                t_exit[index[jid]] = round(t_before - dt, 9)   # its centre crossed in the step before
            inside &= now
        if sample_k and sim.iteration_count() % sample_k == 0:
            sample()
    wall = time.perf_counter() - wall0
    for a in sim.agents():
        last[index[a.id]] = (a.position[0], a.position[1])
    n_in = sim.agent_count()
    if lost:
        status, reason = "failed", (f"{len(lost)} agents pushed out of the walkable area by the model "
                                    f"(first at {lost[0]['t']:g} s) and removed")
    elif n_in:
        status, reason = "timeout", f"{n_in} evacuees still inside at t_max = {t_max:g} s"
    else:
        status, reason = "completed", ""
    agents_out = []
    for i in range(n):
        out = t_exit[i] is not None
        agents_out.append({"exit": int(target[i]) if out else None, "t_exit": t_exit[i],
                           "x_end": None if out else last[i][0], "y_end": None if out else last[i][1]})
    return {"status": status, "reason": reason, "model": run["model"], "t_end": sim.elapsed_time(),
            "steps": sim.iteration_count(), "dt": dt, "wall_s": wall, "agents": agents_out, "lost": lost,
            "trajectories": traj, "versions": versions()}


def versions() -> dict:
    b = jps.get_build_info()
    return {"jupedsim": jps.__version__, "library_version": b.library_version,
            "git_commit_hash": b.git_commit_hash, "python": platform.python_version(),
            "numpy": np.__version__, "shapely": shapely.__version__}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scene_json")
    ap.add_argument("result_json")
    a = ap.parse_args(argv)
    with open(a.scene_json) as f:
        desc = json.load(f)
    out = simulate(desc)
    tmp = a.result_json + ".tmp"
    with open(tmp, "w") as f:
        json.dump(out, f)
    os.replace(tmp, a.result_json)
    print(f"jupedsim {jps.__version__} {out['model']}: {out['status']} at t = {out['t_end']:.2f} s "
          f"({out['steps']} steps, {out['wall_s']:.1f} s wall) {out['reason']}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
