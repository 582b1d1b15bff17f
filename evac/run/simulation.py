"""One run end to end: scene -> population -> YADE world -> behaviour layer -> run directory.

The behaviour layer (:class:`evac.model.behaviour.Behaviour`, pure numpy) is called every
step from inside YADE by the engine (``evac.engine.yade_bridge``).
"""
from __future__ import annotations

import dataclasses
import math
import os
import time

import numpy as np

from . import machine, recorder, rundir
from .. import columns as C
from ..model.behaviour import Behaviour, GuardStop
from ..model.crowd_forces import ContactSampler
from ..model.network_bound import run_bound
from ..model.params import RunParams, as_dict, strategy_record
from ..model.population import group_labels, place_evacuees
from ..model.scene import Scene
from ..model.stability import check_dt
from ..model.strategies import POLICIES
from ..model.streams import Streams


COLD_NOTE = ("the compiled kernels are not in the cache yet: this run uses the numpy reference "
             "(bit-identical results, docs/model.md §14), and they compile in the background "
             "once it ends, for the next runs")


def simulate(scene: Scene, run: RunParams, out_dir: str | None = None, precision: str = "double",
             progress=None, finish=None, say=None) -> dict:
    """Run one simulation and write its run directory (if out_dir); return run.json's content.
    ``finish(out_dir, meta)``: writes files derived from the run's (e.g. the crowd fields)
    before run.json, returning their names (recorder.write_run); not for an interrupted run.
    ``say(line)``: one line for the user (the kernels compiling in the background)."""
    run.validate()
    limits = check_dt(run.dt, scene.model, allow_unstable=run.allow_unstable_dt)
    asked, cold = run, None
    if run.kernel == "compiled":   # docs/model.md §14: without numba, stop before any work
        from ..model import compiled
        numba_version = compiled.version()
        if os.environ.get(compiled.COLD_ENV, "background") != "compile" and not compiled.ready():
            # a fast first run: this one the numpy reference (the same bits), compile for the next
            started = compiled.compile_in_background(after_pid=os.getpid())
            cold = COLD_NOTE if started else COLD_NOTE.replace(
                "and they compile in the background once it ends,", "while another process compiles them")
            run = dataclasses.replace(run, kernel="numpy")
            if say is not None:
                say(f"note: {cold}")
    from ..engine import yade_bridge  # the only module that imports YADE

    t_setup = time.perf_counter()
    streams = Streams(run.seed)
    xy0, v0 = place_evacuees(scene, streams)
    behaviour = Behaviour(scene, run, xy0, v0, streams.rng("compliance"), noise_rng=streams.rng("count_noise"))
    world = yade_bridge.World(scene.model, run.dt, behaviour.walls, xy0, scene.wall_thickness, precision)
    setup_s = time.perf_counter() - t_setup
    compile_s = None
    if run.kernel == "compiled":   # docs/model.md §14: compiled (or loaded) before the first step
        compile_s = compiled.compile_all()
    max_steps = int(math.ceil(run.t_max / run.dt)) + 1
    status, reason = rundir.COMPLETED, ""
    t_run, cpu_run = time.perf_counter(), time.process_time()

    def on_chunk(w):
        if progress is not None:
            progress(w.time, int(w.alive.sum()), behaviour.n)

    hook, sampler = behaviour, None
    if run.forces_every > 0:   # only then: a run without --forces steps exactly as before
        b = scene.bounds
        sampler = ContactSampler(run.forces_every, (b.x0, b.x1, b.y0, b.y1))
        hook = _sampling_hook(behaviour, sampler, max(1, int(round(run.forces_every / run.dt))))
    try:
        steps = world.run(hook, max_steps, on_chunk=on_chunk)
    except KeyboardInterrupt:
        status, reason, steps = rundir.INTERRUPTED, "interrupted by the user", world.iteration
    except GuardStop as exc:
        status, reason, steps = rundir.FAILED, str(exc), world.iteration
    wall_s = time.perf_counter() - t_run
    cpu_s = time.process_time() - cpu_run
    n_in = int(world.alive.sum())
    if status == rundir.COMPLETED and n_in > 0:
        status, reason = rundir.TIMEOUT, f"{n_in} evacuees still inside at t_max = {run.t_max} s"
    if n_in:
        xy, _ = world.read_state()
        behaviour.xy_last[world.alive] = xy
    evacuated = int((behaviour.exit_idx >= 0).sum())
    assert evacuated + n_in == behaviour.n
    alive_steps = max(behaviour.alive_steps, 1)
    bound = behaviour.lower_bound()   # docs/model.md §13 (cached if a policy asked for it)
    bound_s, bound_summary = run_bound(scene, behaviour.xy0, behaviour.v0, bound, dt=run.dt)   # §13 network bound
    meta = {
        "status": status, "reason": reason,
        "scene": scene.name, "scene_path": scene.path, "scene_data": scene.to_dict(),
        "policy": run.policy, "threshold": run.threshold if POLICIES.get(run.policy).uses_threshold else None,
        "seed": run.seed, "dt": run.dt,
        "model": as_dict(scene.model), "preset": scene.model.preset, "run": as_dict(asked),
        "strategy_params": strategy_record(scene.model),   # docs/model.md §11: NAME.FIELD, defaults included
        **yade_bridge.yade_info(precision),
        "n_evacuees": behaviour.n, "evacuated": evacuated, "inside": n_in,
        "completion_time": float(np.nanmax(behaviour.t_exit)) if evacuated else None,
        "completion_bound_s": bound_s, "mean_bound_s": bound.mean_s, "bound": bound_summary,
        "t_end": world.time, "steps": int(steps), "wall_s": wall_s, "cpu_s": cpu_s, "setup_s": setup_s,
        "kernel": asked.kernel, "numba": numba_version if asked.kernel == "compiled" else None,
        "compile_s": compile_s, "kernel_parts": behaviour.kernel_parts(),
        **({"kernel_cold_cache": cold} if cold is not None else {}),
        "us_per_evacuee_step": 1e6 * wall_s / alive_steps,
        "behaviour_us_per_evacuee_step": 1e6 * behaviour.hook_s / alive_steps,
        "engines_us_per_evacuee_step": 1e6 * (wall_s - behaviour.hook_s) / alive_steps,
        "hook_split_us_per_evacuee_step": {k: 1e6 * v / alive_steps for k, v in behaviour.timing.items()},
        "stable_dt": limits,
        "guards": behaviour.guards.summary(),
        "early_mean_speed_along_e": _early_summary(behaviour.early_speed),
        "signs": behaviour.signs.summary() if behaviour.signs is not None else None,
        **({"events": behaviour.events.summary()} if behaviour.events is not None else {}),
        **({"oracle_plan": behaviour.plan_summary} if behaviour.plan_summary is not None else {}),
        **({"crowd_forces": sampler.summary()} if sampler is not None else {}),
        "machine": machine.describe(),
    }
    if out_dir is not None:
        extra = behaviour.signs.agent_columns() if behaviour.signs is not None else {}
        groups = group_labels(scene)
        if groups is not None:
            extra[C.GROUP] = groups
        recorder.write_run(
            out_dir, exit_names=behaviour.exit_names, xy0=xy0, v0=v0, exit_idx=behaviour.exit_idx,
            t_exit=behaviour.t_exit, xy_end=behaviour.xy_last, agent_extra=extra,
            sign_events=behaviour.signs.events_table() if behaviour.signs is not None else None,
            trajectories=behaviour.trajectories,
            exit_events=behaviour.events.rows if behaviour.events is not None else None, meta=meta,
            frame_s=behaviour.traj_every * run.dt if behaviour.trajectories is not None else None,
            walkable=scene.walkable_polygon() if behaviour.trajectories is not None else None,
            contacts=sampler.rows if sampler is not None else None,
            finish=finish if status != rundir.INTERRUPTED else None)
    if status == rundir.INTERRUPTED:
        raise KeyboardInterrupt
    return recorder.clean_json(meta)


def late_events(scene: Scene, run: RunParams) -> list[str]:
    """One line per scene event timed after the run's t_max (docs/model.md §12): it never
    fires (e.g. --t-max shorter than the scene's)."""
    out = []
    for i, ev in enumerate(tuple(scene.events) + tuple(scene.blocks)):
        at = getattr(ev, "at", None)
        if at is not None and at > run.t_max:
            what = f"{ev.name} '{ev.exit}'" if hasattr(ev, "exit") else f"block {ev.target}"
            out.append(f"warning: the event {what} at {at:g} s comes after t_max = {run.t_max:g} s "
                       "and will not happen (raise --t-max to see it)")
    return out


def _sampling_hook(behaviour: Behaviour, sampler: ContactSampler, every: int):
    """The behaviour hook with contact sampling every ``every`` steps (``--forces``): the
    loads and velocities are read in bulk before the behaviour layer removes anyone
    (removal deletes contacts), the rows kept for those still inside after it, at the
    positions it read. Reading changes nothing in YADE."""
    def hook(w):
        if w.iteration % every:
            return behaviour(w)
        loads = w.contact_loads()
        vel = np.zeros((w.n, 2))
        vel[w.alive] = w.peek_state()[1]   # the velocities the behaviour layer reads next
        go = behaviour(w)
        sampler.add(w.time, w.alive, loads, behaviour.xy_last, vel)
        return go
    return hook


def _early_summary(samples: list[tuple[float, float]]) -> dict | None:
    """Mean velocity along e over the first seconds (docs/model.md §8: the crowd may drift back)."""
    if not samples:
        return None
    a = np.array(samples)
    out = {}
    for t_end in (0.5, 1.0, 2.0, 3.0):
        m = a[:, 0] <= t_end
        if m.any():
            out[f"mean_0_{t_end:g}s"] = float(a[m, 1].mean())
    out["min"] = float(a[:, 1].min())
    return out
