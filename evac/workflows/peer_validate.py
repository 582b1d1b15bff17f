"""``./run.sh validate --peer``: a validation test's runs in JuPedSim too, judged by the same
check (docs/validation.md, column "JuPedSim 1.4.2").

For each of our runs (a test's variant and seed, a :class:`evac.workflows.trials.Job`)
:func:`peer_input` describes the same scene with the same evacuees (start positions and
free speeds of that seed: :func:`evac.workflows.peer.scene_for_peer`), ``peer/jupedsim_run.py``
simulates it in the peer's virtual environment (:func:`evac.workflows.peer.ensure_venv`),
and :func:`write_peer_run` writes the result as a run directory of ours (run.json with
status and scene_data, agents.csv, exits.csv, trajectories.csv) under runs/validate/peer/,
so postprocess/validation.py reads both models alike. A finished peer run is not redone
(same input, run.json present).

What differs from our runs: JuPedSim's own model (:data:`PEER_MODEL`, its defaults but
our radius and free speeds); each exit is a doorway :data:`DOOR_DEPTH` deep outside the
exit line (JuPedSim needs the exit as a polygon inside its walkable area), and an agent
is out when its centre crosses the exit line, as ours; each agent heads for its nearest
exit (straight line), our signs and exit choice are not modelled.
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from ..run import recorder, rundir
from .peer import DT, HERE, PEER_VERSION, PeerError, clean_env, ensure_venv, exit_polygon, scene_for_peer

RUN_SCRIPT = HERE / "peer" / "jupedsim_run.py"
# JuPedSim's recommended default model (Tordeux et al. 2016): first order, no agent
# pushed out of the walkable area at our starting densities (the social force model,
# ./run.sh bench --peer, loses agents there: peer/jupedsim_bench.py).
PEER_MODEL = "collision_free_speed"
PEER_LABEL = f"JuPedSim {PEER_VERSION}"
DOOR_DEPTH = 0.5      # m, depth of the doorway strip outside each exit line (the exit stage)
# The anticipation velocity model's agents stop short of a 0.5 m doorway's end wall before
# their centre crosses the exit line (measured: 15 of 54 left inside the one-way
# counterflow_0 corridor at 120 s; all out with 1 m), so its doorway is deeper.
DOOR_DEPTHS = {"anticipation_velocity": 1.0}


def door_depth(model: str) -> float:
    """The doorway depth (m) for the peer's ``model``: DOOR_DEPTHS, else DOOR_DEPTH."""
    return DOOR_DEPTHS.get(model, DOOR_DEPTH)


INPUT_JSON = "peer_scene.json"
RESULT_JSON = "peer_result.json"
PEER_TIMEOUT = 3600.0  # s, one peer run


def peer_input(scene, seed: int, t_max: float, trajectories_every: float = 0.0,
               model: str = PEER_MODEL) -> dict:
    """The scene description for peer/jupedsim_run.py: :func:`scene_for_peer` (walkable
    polygon, our evacuees of ``seed``), each exit's polygon replaced by its doorway strip
    outside the exit line, and ``run`` (model, t_max s, trajectories_every s)."""
    desc = scene_for_peer(scene, seed=seed)
    for e, ex in zip(desc["exits"], scene.exits):
        e["polygon"] = exit_polygon(ex, -door_depth(model))   # negative depth: outside the line
    desc["exit_depth"] = -door_depth(model)
    if any(g.exit for g in scene.groups):   # spawn groups' assigned exits (docs/model.md §8), else nearest
        desc["agents"]["exit"] = assigned_exit_indices(scene)
    desc["run"] = {"model": model, "t_max": float(t_max), "trajectories_every": float(trajectories_every)}
    return desc


def assigned_exit_indices(scene) -> list[int]:
    """Per evacuee (indices group by group in file order, docs/model.md §8): the index of
    its group's assigned exit in scene.exits, or -1 (the nearest exit)."""
    index = {e.name: k for k, e in enumerate(scene.exits)}
    return [index[g.exit] if g.exit else -1 for g in scene.groups for _ in range(g.count)]


def input_digest(desc: dict) -> str:
    """SHA-256 of the peer's input (with the peer script's text): a run made from the same
    input is not redone."""
    h = hashlib.sha256(json.dumps(desc, sort_keys=True).encode())
    h.update(RUN_SCRIPT.read_bytes())
    return h.hexdigest()


def write_peer_run(out_dir: str, scene, desc: dict, result: dict, digest: str = "") -> dict:
    """Write the peer's result as a run directory of ours (recorder.write_run): agents.csv
    (our start positions and free speeds, the peer's exit and exit time, or its last
    position), exits.csv, trajectories.csv (if sampled; vx, vy empty), run.json (status,
    reason, scene_data, counts, the peer's model and versions, agents lost); run.json's
    content."""
    xy0 = np.asarray(desc["agents"]["xy"], dtype=float).reshape(-1, 2)
    v0 = np.asarray(desc["agents"]["v0"], dtype=float)
    agents = result["agents"]
    if len(agents) != len(v0):
        raise PeerError(f"the peer returned {len(agents)} agents for {len(v0)}")
    names = [e["name"] for e in desc["exits"]]
    exit_idx = np.array([-1 if a["exit"] is None else int(a["exit"]) for a in agents], dtype=int)
    t_exit = np.array([np.nan if a["t_exit"] is None else float(a["t_exit"]) for a in agents])
    xy_end = np.array([[np.nan if a["x_end"] is None else a["x_end"], np.nan if a["y_end"] is None else a["y_end"]]
                       for a in agents], dtype=float).reshape(-1, 2)
    traj = None
    if desc["run"].get("trajectories_every"):
        target = {i: names[k] for i, k in enumerate(_targets(desc))}
        traj = [(t, i, x, y, None, None, target[i]) for t, i, x, y in result.get("trajectories", [])]
    evacuated = int((exit_idx >= 0).sum())
    meta = {
        "status": result["status"], "reason": result.get("reason", ""),
        "scene": scene.name, "scene_path": scene.path, "scene_data": scene.to_dict(),
        "seed": desc["seed"], "dt": result.get("dt", desc["dt"]),
        "peer": {"name": PEER_LABEL, "model": result.get("model"), "versions": result.get("versions"),
                 "door_depth": door_depth(result.get("model") or desc["run"]["model"]),
                 "input_sha256": digest, "input": INPUT_JSON},
        "n_evacuees": int(len(v0)), "evacuated": evacuated, "inside": int(len(v0)) - evacuated,
        "completion_time": float(np.nanmax(t_exit)) if evacuated else None,
        "agents_lost": len(result.get("lost", [])), "lost": result.get("lost", [])[:100],
        "t_end": result.get("t_end"), "steps": result.get("steps"), "wall_s": result.get("wall_s"),
    }
    recorder.write_run(out_dir, exit_names=names, xy0=xy0, v0=v0, exit_idx=exit_idx, t_exit=t_exit,
                       xy_end=xy_end, agent_extra={}, trajectories=traj, meta=meta)
    return meta


def _targets(desc: dict) -> list[int]:
    """The exit each agent heads for in the peer: its assigned exit (``agents.exit`` >= 0),
    else the nearest exit centre (as jupedsim_run.py)."""
    xy = np.asarray(desc["agents"]["xy"], dtype=float).reshape(-1, 2)
    c = np.array([e["centre"] for e in desc["exits"]], dtype=float)
    near = np.argmin(((xy[:, None, :] - c[None, :, :]) ** 2).sum(axis=2), axis=1) if len(xy) else np.zeros(0, int)
    given = np.asarray(desc["agents"].get("exit", [-1] * len(xy)), dtype=int)
    return np.where(given >= 0, given, near).tolist()


def peer_job(job, root: str):
    """Our job's peer twin: the same scene, run parameters and name, run directory under ``root``."""
    return dataclasses.replace(job, out_dir=os.path.join(root, job.name))


def is_done(out_dir: str, digest: str) -> bool:
    """A finished peer run (any status but interrupted) made from the same input (a run
    whose script failed has no input digest: it is redone)."""
    meta = rundir.read_run_json(out_dir) or {}
    return (meta.get("status") in (rundir.COMPLETED, rundir.TIMEOUT, rundir.FAILED)
            and (meta.get("peer") or {}).get("input_sha256") == digest)


def run_peer_job(job, python: str, model: str = PEER_MODEL) -> dict:
    """One peer run (resumable): {name, status, reason, skipped}. When the peer's script
    fails (an exception in JuPedSim, a time-out), the run directory says so: status failed,
    the error as its reason, nobody out; such a run is redone next time."""
    from ..model.scene import load_scene
    scene = load_scene(job.scene_path, job.model_overrides)
    desc = peer_input(scene, job.run.seed, job.run.t_max, job.run.trajectories_every, model)
    digest = input_digest(desc)
    if is_done(job.out_dir, digest):
        meta = rundir.read_run_json(job.out_dir)
        return {"name": job.name, "status": meta["status"], "reason": meta.get("reason", ""), "skipped": True}
    os.makedirs(job.out_dir, exist_ok=True)
    marker = os.path.join(job.out_dir, rundir.RUN_JSON)
    if os.path.exists(marker):
        os.remove(marker)
    inp, res = os.path.join(job.out_dir, INPUT_JSON), os.path.join(job.out_dir, RESULT_JSON)
    with open(inp, "w") as f:
        json.dump(desc, f)
    cmd = [python, "-s", str(RUN_SCRIPT), inp, res]
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, env=clean_env(), cwd=job.out_dir,
                           timeout=PEER_TIMEOUT)
        error = "" if p.returncode == 0 and os.path.isfile(res) else (
            f"the peer's script failed (exit {p.returncode}): {_last_line(p.stderr)}")
    except subprocess.TimeoutExpired:
        error = f"the peer run took more than {PEER_TIMEOUT:.0f} s"
    except OSError as exc:
        error = f"the peer's script could not start: {exc}"
    if error:   # the peer's result: a failed run (redone next time, see is_done)
        n = len(desc["agents"]["v0"])
        result = {"status": rundir.FAILED, "reason": error, "model": model,
                  "agents": [{"exit": None, "t_exit": None, "x_end": x, "y_end": y} for x, y in desc["agents"]["xy"]]
                  if n else []}
        meta = write_peer_run(job.out_dir, scene, desc, result, "")
    else:
        with open(res) as f:
            result = json.load(f)
        meta = write_peer_run(job.out_dir, scene, desc, result, digest)
        os.remove(res)   # its content is in the run directory now
    return {"name": job.name, "status": meta["status"], "reason": meta["reason"], "skipped": False}


def _last_line(text: str) -> str:
    lines = [ln for ln in (text or "").strip().splitlines() if ln.strip()]
    return lines[-1].strip() if lines else "no message"


def run_peer_jobs(jobs: list, venv: str | None = None, workers: int | None = None,
                  model: str = PEER_MODEL, stream=None) -> list[dict]:
    """Run the peer twins of ``jobs`` (already pointing into the peer's folder) on
    ``workers`` threads (each a subprocess in the venv); PeerError if the venv cannot
    be made."""
    stream = sys.stderr if stream is None else stream
    if not jobs:
        return []
    python = ensure_venv(venv)
    workers = max(1, min(len(jobs), workers or os.cpu_count() or 1))
    out = []
    with ThreadPoolExecutor(workers) as pool:
        for k, r in enumerate(pool.map(lambda j: run_peer_job(j, python, model), jobs), 1):
            out.append(r)
            print(f"[{PEER_LABEL} {model} {k}/{len(jobs)}] {r['name']}: {r['status']}"
                  + (" (done before)" if r["skipped"] else "") + (f": {r['reason']}" if r["reason"] else ""),
                  file=stream, flush=True)
    return out


# ---------------------------------------------------------------- ./run.sh validate --peer

PEER_MODELS = ("collision_free_speed", "social_force")   # a test's peer models unless it names others
ALL_PEER_MODELS = PEER_MODELS + ("anticipation_velocity",)   # in the side-by-side table's order
COLUMN_LABELS = {"collision_free_speed": f"{PEER_LABEL}, collision-free speed model",
                 "social_force": f"{PEER_LABEL}, social force model",
                 "anticipation_velocity": f"{PEER_LABEL}, anticipation velocity model"}
PEER_FOLDER = "peer"   # under the validation runs' folder: peer/<model>/<run name>


def run_all(jobs: list, root: str, venv: str | None = None, workers: int | None = None,
            models=PEER_MODELS) -> dict:
    """The peer twins of our validation ``jobs`` in each of ``models``, run directories
    root/peer/<model>/<run name> (the folder locked meanwhile); {model: its folder}."""
    out = {}
    folder = os.path.join(root, PEER_FOLDER)
    with rundir.locked(folder, "./run.sh validate --peer"):
        for m in models:
            out[m] = os.path.join(folder, m)
            run_peer_jobs([peer_job(j, out[m]) for j in jobs], venv, workers, m)
    return out


def setup_note(models=PEER_MODELS) -> str:
    """How the peer was set up, for docs/validation.md (``models``: those that ran)."""
    from ..model.params import ModelParams
    avm = ("" if "anticipation_velocity" not in models else
           " The counterflow and corner tests also run in its anticipation velocity model (Xu, Chraibi and "
           "Seyfried 2021; its defaults: time gap 1.06 s, neighbour repulsion 8 over 0.1 m, anticipation time 1 s, "
           f"reaction time 0.3 s, wall buffer 0.1 m), with doorways {door_depth('anticipation_velocity'):g} m deep "
           "(its agents stop short of the end wall of a 0.5 m one, inside the exit line).")
    return (f"The {PEER_LABEL} columns (`./run.sh validate --peer`): the same scenes and the same evacuees (start "
            "positions and free speeds of each seed) in JuPedSim (evac/workflows/peer_validate.py, "
            "peer/jupedsim_run.py, its own virtual environment), judged by the same checks. Its collision-free "
            "speed model (Tordeux et al. 2016; JuPedSim's recommended model) and its social force model "
            "(Helbing, Farkas and Vicsek 2000; the one `./run.sh bench --peer` times), each with JuPedSim's default "
            "parameters (collision-free speed: time gap 1 s, neighbour repulsion 8 over 0.1 m, wall repulsion 5 "
            "over 0.02 m; social force: mass 80 kg, reaction time 0.5 s, repulsion 2000 N over 0.08 m, "
            "body force 1.2e5 kg/s², friction 2.4e5 kg/(m s)) except our radius "
            f"({ModelParams().radius:g} m) and free speeds; time step {DT:g} s. What differs from our runs: "
            f"each exit is a doorway {DOOR_DEPTH:g} m deep outside the exit line (JuPedSim needs an exit as a "
            "polygon inside its walkable area); an agent is out when its centre crosses the exit line, "
            "as ours (a trajectory sample "
            "leaves out the agents already beyond it); "
            "each agent heads for its nearest exit (or its spawn group's assigned exit); an agent the model "
            "pushes out of the walkable area is "
            "removed and fails the run."
            + avm + " Run directories: runs/validate/peer/MODEL/.")
