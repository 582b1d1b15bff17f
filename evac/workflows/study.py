"""``./run.sh study [--quick]``: speed against accuracy, measured (docs/speed_accuracy.md).

Varies one setting at a time from the default (dt = 0.01 s, double precision, behaviour
forces recomputed every step) and measures, over the same seeds, the CPU and wall time
and the error against a reference run (the finest time step, double, every step):

- time step dt: 0.04, 0.02, 0.01 (paper), 0.005, 0.0025, 0.001 s; those beyond the stable
  limit of evac/model/stability.py run with allow_unstable_dt (the guards stop a blow-up);
- floating-point precision: YADE's double, long double, float128 builds (mpfr150 on the
  smallest scene, the crossroad), each build in its own processes;
- behaviour_every: the behaviour layer (thrust, pseudo-forces, signs) recomputes its
  forces every 1, 2, 5, 10 steps and holds them in between;
- one combination (dt = 0.005 s with behaviour_every = 2: forces held 0.01 s as by
  default, contacts integrated at half the step);
- the pseudo-force neighbour search is exact whatever its skin (a Verlet list of the pairs
  within A_h + r + pseudo_skin, bit-identical to a search every step), so it is not varied
  (docs/speed_accuracy.md).

Runs go through evac.workflows.trials.run_jobs (resumable: a finished run directory is skipped),
one job per call in ``--workers`` child processes per YADE build (a process can load one
build only), which also record each run's CPU time and guard summary in ``study.json``;
one run directory per scene / setting / seed under ``--root``; every run
samples its trajectories every 0.2 s (a multiple of every dt studied). The study also
measures the stability guards (evac/model/guards.py): the normal range of what they watch,
where they stop a run, and their cost. Then postprocess/speed_accuracy.py makes the
table, the figure and the Markdown report (docs/speed_accuracy.md by default).

``--quick``: 2 seeds, crossroad only, reference dt = 0.0025 s, double and long double,
no guard measurement; writes its report into the run root (not docs/), for CI/tests.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import json
import math
import multiprocessing as mp
import os
import sys
import time
from dataclasses import dataclass, replace

from ..run import machine
from ..run.rundir import FAILED, STUDY_JSON, Interrupted, is_complete, locked, read_run_json
from ..model.params import RunParams
from ..paths import REPO as HERE
from ..paths import SCENES as SCENE_DIR
from .trials import Job, default_workers, run_jobs, runs_folder
from postprocess.speed_accuracy import setting_label  # one definition, shared with the tables

DEFAULT_DT = RunParams().dt   # s, the default time step (the paper's)
SCENES = {"crossroad": os.path.join(SCENE_DIR, "crossroad.toml"),
          "corridor": os.path.join(SCENE_DIR, "corridor.toml")}
STUDY_SCENES = os.path.join(SCENE_DIR, "study")   # the guard measurements' dense starts

DTS = (0.04, 0.02, 0.01, 0.005, 0.0025, 0.001)
EVERY = (1, 2, 5, 10)
PRECISIONS = ("double", "longdouble", "float128", "mpfr150")
COMBOS = ((0.005, 2),)
TRAJ_EVERY = 0.2   # s, trajectory sampling: a whole number of steps for every dt above

# Seeds, chosen for the ~25 min (2 cores) budget of the full study (docs/speed_accuracy.md):
# dt / behaviour_every settings cost ~40 s (crossroad) and ~65 s (corridor) of CPU per
# seed, the precision builds ~35 s and ~40 s per seed but change the results by less than
# 1e-10 m, so fewer seeds suffice for them.
FULL = {"crossroad": {"seeds": 12, "precision_seeds": 4,
                      "precisions": ("double", "longdouble", "float128", "mpfr150")},
        "corridor": {"seeds": 10, "precision_seeds": 3,
                     "precisions": ("double", "longdouble", "float128")}}
SEEDS_NOTE = ("Why these seeds: the issue's budget is about 25 min on 2 cores. All the "
              "time-step and behaviour-interval settings of one seed cost about 40 s of CPU "
              "(crossroad) and 65 s (corridor), the precision builds 3-6x the double build's "
              "time per run; 12 and 10 seeds put the study at about 18 min of CPU, and resolve "
              "(paired) about 0.15 s in the mean evacuation time, below the seed-to-seed "
              "spread. The builds get 4 and 3 seeds: their effect is below 1e-10 m, more seeds "
              "would resolve nothing.")
QUICK = {"crossroad": {"seeds": 2, "precision_seeds": 2, "precisions": ("double", "longdouble")}}
QUICK_DTS = (0.04, 0.02, 0.01, 0.005, 0.0025)


@dataclass(frozen=True)
class Setting:
    """One numerical setting of a run: time step, YADE build, behaviour interval."""

    dt: float = DEFAULT_DT
    precision: str = "double"
    every: int = 1

    @property
    def label(self) -> str:
        return setting_label(self.dt, self.precision, self.every)

    @property
    def dirname(self) -> str:
        return self.label.replace("=", "").replace(", ", "_")


def study_settings(dts=DTS, precisions=PRECISIONS, every=EVERY, combos=COMBOS) -> list[Setting]:
    """The settings varied one at a time from the default (plus the combinations)."""
    out = [Setting()]
    out += [Setting(dt=d) for d in dts if not math.isclose(d, DEFAULT_DT)]
    out += [Setting(precision=p) for p in precisions if p != "double"]
    out += [Setting(every=int(k)) for k in every if int(k) != 1]
    out += [Setting(dt=d, every=int(k)) for d, k in combos]
    return list(dict.fromkeys(out))  # without repeats, in order


def plan(root: str, scenes: dict, dts=DTS, every=EVERY, combos=COMBOS,
         available=None) -> list[Job]:
    """Jobs of the study: for each scene ``{key: {path?, seeds, precision_seeds, precisions}}``.

    Seed-major order (seed 1's settings, then seed 2's ...), the costly ones first within
    a seed: a change of load on the machine (other work) spreads over all settings.
    """
    from ..model.scene import load_scene
    from ..model.stability import stable_dt

    jobs = []
    for key, cfg in scenes.items():
        path = cfg.get("path", SCENES.get(key))
        scene = load_scene(path)
        limit = stable_dt(scene.model)["min"]
        precs = [p for p in cfg["precisions"] if available is None or p in available]
        sets = study_settings(dts, precs, every, combos)

        def cost(s):
            return (s.dt ** -1) * {"double": 1, "longdouble": 5, "float128": 6,
                                   "mpfr150": 8}[s.precision] / s.every ** 0.5
        sets.sort(key=cost, reverse=True)
        for seed in range(1, int(cfg["seeds"]) + 1):
            for s in sets:
                if s.precision != "double" and seed > int(cfg["precision_seeds"]):
                    continue
                run = RunParams(seed=seed, dt=s.dt, t_max=scene.t_max, behaviour_every=s.every,
                                trajectories_every=TRAJ_EVERY, allow_unstable_dt=s.dt > limit)
                out = os.path.join(root, key, s.dirname, f"seed{seed:02d}")
                jobs.append(Job(name=f"{key}/{s.label}/seed {seed}", scene_path=path, run=run,
                                out_dir=out, precision=s.precision))
    jobs.sort(key=lambda j: j.run.seed)  # stable: scenes interleaved seed by seed
    return jobs


EXTRA_JSON = STUDY_JSON  # beside run.json: CPU time and guard summary of the run


def _worker(todo, done, label: str) -> None:
    """Child process: run jobs from the queue ``todo``, one at a time, through run_jobs.

    run_jobs with one job runs it in this process, so this process's CPU time can be read
    afterwards; it goes to ``study.json`` with the guards' summary of the run (run.json's).
    """
    import io
    import signal
    import warnings

    from ..run.recorder import write_json
    signal.signal(signal.SIGINT, signal.SIG_IGN)   # Ctrl-C: the parent stops this process
    warnings.filterwarnings("ignore", category=RuntimeWarning, message="time step dt")
    for job in iter(todo.get, None):
        c0 = time.process_time()
        r = run_jobs([job], 1, label=label, stream=io.StringIO(), lock=False)[0]   # locked above
        meta = read_run_json(job.out_dir) or {}
        extra = {"cpu_s_total": time.process_time() - c0, "guards": meta.get("guards")}
        if os.path.isdir(job.out_dir):
            write_json(os.path.join(job.out_dir, EXTRA_JSON), extra)
        done.put(r)


def run_study_jobs(jobs: list[Job], workers: int, stream=sys.stderr) -> list[dict]:
    """Run the jobs (skipping complete ones), one YADE build at a time, on ``workers``
    child processes per build.

    A process can load one YADE build only, so each build gets fresh processes; each
    child takes jobs from a queue and runs them with evac.workflows.trials.run_jobs (one job per
    call, in the child), then records its CPU time and guard summary (``study.json``).
    This process never imports YADE. The folder of the runs is locked meanwhile.
    """
    if not jobs:
        return []
    with locked(runs_folder(jobs), "./run.sh study"):
        return _run_study_jobs(jobs, workers, stream)


def _run_study_jobs(jobs: list[Job], workers: int, stream) -> list[dict]:
    todo = [j for j in jobs if not is_complete(j.out_dir)]
    if len(todo) < len(jobs):
        print(f"study: {len(jobs) - len(todo)} of {len(jobs)} runs already complete, skipped",
              file=stream)
    ctx = mp.get_context("spawn")
    results = []
    t0 = time.perf_counter()
    n_done = n_failed = 0
    for prec in [p for p in PRECISIONS if any(j.precision == p for j in todo)]:
        group = [j for j in todo if j.precision == prec]
        q_todo, q_done = ctx.Queue(), ctx.Queue()
        for j in group:
            q_todo.put(j)
        procs = [ctx.Process(target=_worker, args=(q_todo, q_done, f"study [{prec}]"))
                 for _ in range(max(1, min(workers, len(group))))]
        for _ in procs:
            q_todo.put(None)
        for p in procs:
            p.start()
        try:
            import queue
            left = len(group)
            while left:
                try:
                    r = q_done.get(timeout=2.0)
                except queue.Empty:
                    if any(p.is_alive() for p in procs):
                        continue
                    print(f"\nstudy: the {prec} workers died; {left} runs not done (re-run to "
                          "resume)", file=stream)
                    break
                left -= 1
                results.append(r)
                n_done += 1
                n_failed += r["status"] == FAILED
                el = time.perf_counter() - t0
                print(f"study: {n_done}/{len(todo)} done ({n_failed} failed), {el:.0f} s, "
                      f"last: {r['name']} {r['status']}", file=stream,
                      end="\r" if stream.isatty() else "\n", flush=True)
        except KeyboardInterrupt:
            for p in procs:
                p.terminate()
            n_ok = sum(is_complete(j.out_dir) for j in jobs)
            raise Interrupted(f"{n_ok} of {len(jobs)} runs finished in {runs_folder(jobs)}; "
                              "re-run the same command to resume") from None
        for p in procs:
            p.join()
    if stream.isatty():
        print(file=stream)
    return results


# ---------------------------------------------------------------------- guard measurements
def guard_conditions() -> list[dict]:
    """Runs that measure the guards' normal range, their trigger point and the extremes."""
    cr, co = SCENES["crossroad"], SCENES["corridor"]
    c = []
    for seed in (1, 2, 3):
        c.append(dict(label="crossroad default", scene=cr, seed=seed))
        c.append(dict(label="corridor default", scene=co, seed=seed))
    c.append(dict(label="corridor policy B, T = 16", scene=co, seed=1, run={"policy": "B"}))
    for dt in (0.02, 0.04, 0.05, 0.06, 0.07, 0.08):
        c.append(dict(label=f"crossroad dt = {dt:g} s", scene=cr, seed=1, run={"dt": dt}))
    for dt in (0.04, 0.06, 0.08):
        c.append(dict(label=f"corridor dt = {dt:g} s", scene=co, seed=1, run={"dt": dt}))
    c += [
        dict(label="dense room (60 = capacity)", scene=os.path.join(STUDY_SCENES, "dense_room.toml"), seed=1),
        dict(label="dense room, dt = 0.001 s", scene=os.path.join(STUDY_SCENES, "dense_room.toml"), seed=1,
             run={"dt": 0.001}),
        dict(label="dense room, pseudo-forces off", scene=os.path.join(STUDY_SCENES, "dense_room.toml"),
             seed=1, model={"pseudo": False}),
        dict(label="dense room at half capacity (30)",
             scene=os.path.join(STUDY_SCENES, "dense_room_half.toml"), seed=1),
        dict(label="dense crossroad (207 = capacity)",
             scene=os.path.join(STUDY_SCENES, "dense_crossroad.toml"), seed=1),
        dict(label="crossroad v0 = 0.8 for all", scene=cr, seed=1, model={"v0_min": 0.8, "v0_max": 0.8}),
        dict(label="crossroad v0 = 1.8 for all", scene=cr, seed=1, model={"v0_min": 1.8, "v0_max": 1.8}),
        dict(label="crossroad friction 0", scene=cr, seed=1, model={"friction_coefficient": 0.0}),
        dict(label="crossroad friction 100", scene=cr, seed=1, model={"friction_coefficient": 100.0},
             run={"t_max": 60.0}),
        dict(label="crossroad pseudo-forces off", scene=cr, seed=1, model={"pseudo": False}),
        dict(label="crossroad policy B, T = 1", scene=cr, seed=1, run={"policy": "B", "threshold": 1.0}),
        dict(label="crossroad policy B, T = 30", scene=cr, seed=1, run={"policy": "B", "threshold": 30.0}),
    ]
    return c


def _guard_job(cond: dict, mode: str, record: bool) -> dict:
    """One run in this (fresh) process with the guards measuring; returns their summary."""
    import warnings

    from ..model.params import GuardConfig
    from ..model.scene import load_scene
    from ..run.simulation import simulate
    from ..model.stability import stable_dt
    warnings.filterwarnings("ignore", category=RuntimeWarning)
    # cost runs (not recording): CPU time (wall time is unreliable on a shared machine)
    config = GuardConfig(record=record, mode=mode, clock="perf_counter" if record else "process_time")
    scene = load_scene(cond["scene"], cond.get("model") or None)
    run = replace(RunParams(t_max=scene.t_max), seed=cond["seed"], guards=config, **cond.get("run", {}))
    run = replace(run, allow_unstable_dt=run.dt > stable_dt(scene.model)["min"]).validate()
    meta = simulate(scene, run, None)
    g = meta["guards"]
    return {"condition": cond["label"], "scene": scene.name, "seed": cond["seed"], "mode": mode,
            "record": record, "dt": run.dt, "n": meta["n_evacuees"], "status": meta["status"],
            "reason": meta["reason"], "evacuated": meta["evacuated"], "inside": meta["inside"],
            "t_end": meta["t_end"], "completion_time": meta["completion_time"],
            "wall_s": meta["wall_s"], "us_per_evacuee_step": meta["us_per_evacuee_step"],
            "cpu_us_per_evacuee_step": (1e6 * g["cpu_s"] / max(g["evacuee_steps"], 1)
                                        if g["cpu_s"] is not None else None),
            **{f"guard_{k}": v for k, v in g.items() if k != "reason"}}


def measure_guards(workers: int, path: str) -> list[dict]:
    """Guard ranges (RECORD mode) and cost (full against finite-only); cached in ``path``."""
    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    tasks = [(c, "full", True) for c in guard_conditions()]
    for seed in (1, 2, 3):  # cost: the same run with the old stub (finite only) and all checks
        for key in ("crossroad", "corridor"):
            c = dict(label=f"{key} default", scene=SCENES[key], seed=seed)
            tasks += [(c, "finite", False), (c, "full", False)]
    ctx = mp.get_context("spawn")
    out = []
    t0 = time.perf_counter()
    with cf.ProcessPoolExecutor(max_workers=workers, mp_context=ctx, max_tasks_per_child=1) as pool:
        futs = [pool.submit(_guard_job, *t) for t in tasks]
        for k, fut in enumerate(cf.as_completed(futs), 1):
            out.append(fut.result())
            print(f"study guards: {k}/{len(tasks)} done, {time.perf_counter() - t0:.0f} s",
                  file=sys.stderr, end="\r" if sys.stderr.isatty() else "\n")
    os.makedirs(os.path.dirname(path) or ".", exist_ok=True)
    with open(path, "w") as f:
        json.dump(out, f, indent=1)
    return out


# ---------------------------------------------------------------------- command line
def _floats(text: str) -> tuple[float, ...]:
    return tuple(float(v) for v in text.split(",") if v.strip())


def _command(args) -> str:
    """The command line that reproduces this study (non-default options only)."""
    parts = ["./run.sh study"]
    if args.quick:
        parts.append("--quick")
    for p in args.scene:
        parts.append(f"--scene {os.path.relpath(p, HERE) if os.path.isabs(p) else p}")
    for opt in ("seeds", "dts", "every", "precisions", "workers"):
        v = getattr(args, opt)
        if v:
            parts.append(f"--{opt} {v}")
    for opt in ("no_guards", "no_combos"):
        if getattr(args, opt):
            parts.append("--" + opt.replace("_", "-"))
    return " ".join(parts)


def cmd_study(args) -> int:
    from ..engine.yadeenv import available_precisions
    sys.path.insert(0, HERE)
    from postprocess import speed_accuracy as sa

    t0 = time.perf_counter()
    load0 = os.getloadavg()
    workers = args.workers or default_workers()
    avail = available_precisions()
    if args.scene:
        cfg = {os.path.splitext(os.path.basename(p))[0]: {
            "path": os.path.abspath(p), "seeds": args.seeds or 2, "precision_seeds": args.seeds or 2,
            "precisions": tuple(args.precisions.split(",")) if args.precisions else ("double",)}
            for p in args.scene}
        root = args.root or os.path.join(HERE, "runs", "study-custom")
    elif args.quick:
        cfg = {k: dict(v) for k, v in QUICK.items()}
        root = args.root or os.path.join(HERE, "runs", "study-quick")
    else:
        cfg = {k: dict(v) for k, v in FULL.items()}
        root = args.root or os.path.join(HERE, "runs", "study")
    if args.seeds and not args.scene:
        for v in cfg.values():
            v["seeds"] = args.seeds
            v["precision_seeds"] = min(v["precision_seeds"], args.seeds)
    if args.precisions and not args.scene:
        for v in cfg.values():
            v["precisions"] = tuple(args.precisions.split(","))
    dts = _floats(args.dts) if args.dts else (QUICK_DTS if args.quick else DTS)
    every = tuple(int(v) for v in _floats(args.every)) if args.every else EVERY
    combos = () if (args.quick or args.scene or args.no_combos) else COMBOS
    missing = sorted({p for v in cfg.values() for p in v["precisions"]} - set(avail))
    if missing:
        print(f"study: YADE builds not installed, skipped: {', '.join(missing)}", file=sys.stderr)
    jobs = plan(root, cfg, dts=dts, every=every, combos=combos, available=avail)
    print(f"study: {len(jobs)} runs under {root} on {workers} workers", file=sys.stderr)
    run_study_jobs(jobs, workers)
    guards = None
    if not (args.quick or args.scene or args.no_guards):
        guards = measure_guards(workers, os.path.join(root, "guards.json"))

    runs = sa.load_study(root)
    ref = sa.reference_label(runs)
    dist = sa.load_distances(runs, ref)
    paired = sa.compute_paired(runs, ref, dist)
    summary = sa.compute_summary(runs, paired, ref)
    curves = sa.compute_distance_curves(dist)
    prec_settings = sorted(set(runs.loc[runs["varied"] == "precision", "setting"]))
    precision = None
    if prec_settings:
        precision = sa.compute_precision_effect(
            runs, sa.load_distances(runs, "default", only=prec_settings))
    if args.quick or args.scene:
        out_dir = args.results or root
        doc = args.doc or os.path.join(root, "speed_accuracy.md")
    else:
        out_dir = args.results or os.path.join(HERE, "results")
        doc = args.doc or os.path.join(HERE, "docs", "speed_accuracy.md")
    os.makedirs(out_dir, exist_ok=True)
    os.makedirs(os.path.dirname(doc) or ".", exist_ok=True)
    csv_path = os.path.join(out_dir, "speed_accuracy.csv")
    png_path = os.path.join(out_dir, "speed_accuracy.png")
    summary.to_csv(csv_path, index=False, float_format="%.6g")
    sa.plot_speed_accuracy(summary, curves, png_path)
    import pandas as pd

    def rel(p):
        return os.path.relpath(p, os.path.dirname(os.path.abspath(doc)))
    text = sa.format_report(
        summary, paired, runs, curves=curves, precision=precision,
        guards=pd.DataFrame(guards) if guards else None, command=_command(args),
        machine=machine.line(python=True), elapsed_s=time.perf_counter() - t0,
        load=(load0, os.getloadavg()), n_jobs=len(jobs), workers=workers, png=rel(png_path), csv=rel(csv_path),
        seeds_note=SEEDS_NOTE if not (args.quick or args.scene or args.seeds) else "")
    with open(doc, "w") as f:
        f.write(text)
    print(f"study: {len(jobs)} runs, {time.perf_counter() - t0:.0f} s; wrote {doc}, {csv_path}, "
          f"{png_path}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("study", help="speed against accuracy: time step, precision, "
                                     "behaviour interval (docs/speed_accuracy.md)",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="small version: 2 seeds, crossroad only, reference dt 0.0025 s")
    p.add_argument("--workers", type=int, default=None, help="parallel runs (default: all cores)")
    p.add_argument("--root", default=None, help="run directories (default runs/study[-quick])")
    p.add_argument("--seeds", type=int, default=None, help="seeds per scene (overrides the plan)")
    p.add_argument("--scene", action="append", default=[],
                   help="study this scene file instead (repeatable; a custom, small study)")
    p.add_argument("--dts", default=None, help="comma-separated time steps, s (finest = reference)")
    p.add_argument("--every", default=None, help="comma-separated behaviour_every values")
    p.add_argument("--precisions", default=None, help="comma-separated YADE builds")
    p.add_argument("--no-guards", action="store_true", help="skip the guard measurements")
    p.add_argument("--no-combos", action="store_true", help="skip the combined setting")
    p.add_argument("--doc", default=None, help="Markdown report to write")
    p.add_argument("--results", default=None, help="folder for speed_accuracy.csv and .png")
    p.set_defaults(func=cmd_study)
