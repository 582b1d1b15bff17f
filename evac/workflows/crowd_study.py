"""``./run.sh crowd-study``: the model's limit, measured (docs/crowd_forces.md "How the
figures depend on the contact stiffness"): how deep the
soft contacts of the paper (k_u = 9.18e3 N/m) let a pushing crowd compress, and how the
exposure figures change with stiffer contacts. Writes results/crowd_forces/ (study.md,
study.csv, summary.csv, stiffness.png) and the study's section of docs/crowd_forces.md
(between its markers).

Dense scenes (:data:`SCENES`) x stiffness factors s (:data:`FACTORS`) x seeds; a factor
sets the normal contact k_u' = s k_u and c_u' = √s c_u, which keeps the damping ratio
ζ = c_u / (2 √(k_u m)) of every normal contact (docs/model.md §2), and, since the stable
time step of every normal spring-dashpot then shrinks by √s (docs/model.md §9), the time
step dt' = dt / n with n = ⌈√s⌉ and ``behaviour_every`` = n, so that the behaviour layer
still recomputes its forces every 0.01 s (hold time h = n dt' = dt, §3). The tangential
contact (k_v, c_v) stays. Every run samples its forces every 0.1 s. Resumable: finished
run directories (runs/crowd_study/<scene>.k<s>.s<seed>) are skipped (trials.run_jobs).
"""
from __future__ import annotations

import dataclasses
import math
import os
import sys
import time
from dataclasses import dataclass, field

from ..model.params import ModelParams, RunParams
from ..model.stability import check_dt
from ..paths import REPO
from ..run import machine, rundir
from .compare import run_wall_s
from .compare_text import run_time_of
from .options import jobs_option
from .trials import Job, default_workers, run_jobs

RUNS = os.path.join(REPO, "runs", "crowd_study")
RESULTS = os.path.join(REPO, "results", "crowd_forces")
DOC = os.path.join(REPO, "docs", "crowd_forces.md")
FACTORS = (1.0, 10.0, 100.0)        # k_u / 9.18e3 N/m
FORCES_EVERY = 0.1                  # s
BEGIN, END = "<!-- crowd-study:begin -->", "<!-- crowd-study:end -->"


@dataclass(frozen=True)
class StudyScene:
    """One dense scene of the study: key, scene file (from the repository), model
    overrides, time limit (None: the scene's), seeds."""
    key: str
    path: str
    model: dict = field(default_factory=dict)
    t_max: float | None = None
    seeds: int = 2
    note: str = ""


SCENES = (
    StudyScene("bottleneck_w1.3", "scenes/study/bottleneck_w1.3.toml", seeds=2,
               note="130 evacuees queueing at one 1.3 m exit (results/capacity.md)"),
    StudyScene("corridor", "scenes/corridor.toml", seeds=2,
               note="the paper's corridor, 250 evacuees, four exits"),
    StudyScene("rimea09", "scenes/validation/rimea09.toml", {"pseudo_cn": 339.0}, t_max=30.0, seeds=1,
               note="RiMEA 9 room, 1,000 evacuees at about 2 /m², four 1 m exits, with the damped "
                    "pseudo-dashpot c'_u = 339 N s/m (docs/model.md §4)"),
)


def stiffness(factor: float, base: ModelParams, dt: float = RunParams().dt) -> tuple[dict, float, int]:
    """(model overrides, dt, behaviour_every) of stiffness factor s: k_u s, c_u √s (the same
    damping ratio), dt / n and behaviour_every n with n = ⌈√s⌉ (h = dt kept)."""
    n = max(1, math.ceil(math.sqrt(factor) - 1e-9))
    return ({"kn": base.kn * factor, "cn": base.cn * math.sqrt(factor)}, dt / n, n)


def run_name(key: str, factor: float, seed: int) -> str:
    return f"{key}.k{factor:g}.s{seed:02d}"


def build_jobs(scenes=SCENES, factors=FACTORS, root: str = RUNS, seeds: int | None = None,
               t_max: float | None = None) -> tuple[list[Job], dict]:
    """The study's jobs and labels {run_dir: {"scene", "factor"}}; every scene loaded and
    every dt checked against the stable limit (ParameterError) before any run."""
    from ..model.scene import load_scene
    jobs, labels = [], {}
    for sc in scenes:
        path = os.path.join(REPO, sc.path)
        base = load_scene(path, sc.model)
        for k in factors:
            over, dt, every = stiffness(k, base.model)
            scene = load_scene(path, {**sc.model, **over})
            check_dt(dt, scene.model)          # refuses an unstable dt (docs/model.md §9)
            limit = t_max if t_max is not None else (sc.t_max if sc.t_max is not None else scene.t_max)
            for seed in range(1, (seeds or sc.seeds) + 1):
                run = dataclasses.replace(RunParams(), seed=seed, dt=dt, behaviour_every=every, t_max=limit,
                                          forces_every=FORCES_EVERY).validate("run options")
                out = os.path.join(root, run_name(sc.key, k, seed))
                jobs.append(Job(name=os.path.basename(out), scene_path=path, run=run, out_dir=out,
                                model_overrides={**sc.model, **over}))
                labels[out] = {"scene": sc.key, "factor": k}
    return jobs, labels


def replace_section(doc: str, text: str) -> str:
    """``doc`` with the text between :data:`BEGIN` and :data:`END` replaced by ``text``
    (both markers appended when missing)."""
    block = f"{BEGIN}\n{text.rstrip()}\n{END}"
    if BEGIN in doc and END in doc:
        head, _, rest = doc.partition(BEGIN)
        _, _, tail = rest.partition(END)
        return head + block + tail
    return doc.rstrip() + "\n\n" + block + "\n"


def _seeds(n: int) -> str:
    return f"{n} seed{'s' if n > 1 else ''}"


def study_md(summary, info, fig_rel: str) -> str:
    """The study's text: command, machine, scenes, the stiffness settings, the table."""
    from postprocess.crowd_study import EXPOSURE_TABLE, LOAD_TABLE, format_study
    made = (f"this call made {info['done']} of them in {info['wall_s']:.0f} s of wall time" if info["done"]
            else "all of them made by an earlier call (this one only tabulated them)")
    lines = [f"Made by `{info['command']}` on {info['machine']}: {info['n_ok']} of {info['n_runs']} runs "
             f"finished, {run_time_of(info):.0f} s of run time in all (sum over runs); {made}. Scenes:", ""]
    lines += [f"- `{sc.key}` ({sc.path}"
              f"{', ' + ', '.join(f'{k} = {v:g}' for k, v in sc.model.items()) if sc.model else ''}): "
              f"{sc.note}; {_seeds(info.get('seeds') or sc.seeds)}, time limit {info['t_max'][sc.key]:g} s"
              for sc in info["scenes"]]
    lines += ["", "Stiffness ×s: k_u' = s · 9.18e3 N/m and c_u' = √s · 1.10e3 N s/m (the same damping "
              "ratio), dt' = 0.01 s / ⌈√s⌉ with behaviour_every = ⌈√s⌉ (the behaviour layer's forces "
              "still every 0.01 s); forces sampled every 0.1 s. Each cell: mean over the seeds "
              "(min–max when they differ).", "",
              "**How deep, how loaded.** Over the evacuee-samples in contact (contacts.csv rows with "
              "n_contacts > 0): the largest, the 99th percentile (p99) and the median of `overlap_max` "
              "(m, and as a fraction of the radius r = 0.215 m), and the median, mean and p99 of "
              "`f_contact`; over the samples, the mean total load (the sum of f_contact over the "
              "evacuees inside, each evacuee-evacuee contact counted on both) and the mean wall load "
              "(the sum of f_wall).", "",
              format_study(summary, LOAD_TABLE), "",
              "**Exposure and time.** run.json `crowd_forces` (docs/crowd_forces.md) and the "
              "completion time; `peak at`: the time of the peak contact force; `*`: some runs hit "
              "the time limit (their end time).", "",
              format_study(summary, EXPOSURE_TABLE), "",
              f"![crowd forces against contact stiffness]({fig_rel})", ""]
    return "\n".join(lines)


def cmd_crowd_study(args) -> int:
    from postprocess import crowd_study as S
    quick = args.quick
    factors = FACTORS[:2] if quick else FACTORS
    runs = os.path.abspath(args.runs or (RUNS + "_quick" if quick else RUNS))
    out = os.path.abspath(args.out or (os.path.join(runs, "results") if quick else RESULTS))
    doc = os.path.abspath(args.doc or (os.path.join(out, "crowd_forces.md") if quick else DOC))
    try:
        jobs, labels = build_jobs(SCENES, factors, runs, seeds=1 if quick else None,
                                  t_max=10.0 if quick else None)
    except ValueError as e:        # ParameterError is a ValueError
        print(f"crowd-study: error: {e}", file=sys.stderr)
        return 2
    print(f"crowd-study: {len(SCENES)} scenes x {len(factors)} stiffnesses = {len(jobs)} runs, "
          f"{args.jobs or default_workers()} parallel; run directories in {runs}", file=sys.stderr)
    from .compare import stale_runs
    stale = stale_runs(jobs, {})
    if stale:
        print(f"crowd-study: error: {len(stale)} run directories in {runs} hold runs made with other "
              f"parameters (e.g. {stale[0]}); remove them, or give --runs another folder", file=sys.stderr)
        return 2
    before = {j.out_dir for j in jobs if rundir.is_complete(j.out_dir)}
    t0 = time.perf_counter()
    res = run_jobs(jobs, workers=args.jobs, label="crowd-study", folder=runs)
    wall = time.perf_counter() - t0
    study = S.load_study([j.out_dir for j in jobs], labels)
    summary = S.summarize(study)
    os.makedirs(out, exist_ok=True)
    study.assign(run=[os.path.relpath(r, REPO) for r in study["run"]]).to_csv(
        os.path.join(out, "study.csv"), index=False)
    summary.to_csv(os.path.join(out, "summary.csv"), index=False)
    png = S.plot_study(study, os.path.join(out, "stiffness.png"))
    info = {"command": "./run.sh crowd-study" + (" --quick" if quick else ""), "machine": machine.line(),
            "n_runs": len(jobs), "n_ok": int(study["status"].isin(rundir.OK_STATUSES).sum()),
            "run_wall_s": run_wall_s(jobs),
            "done": sum(1 for j in jobs if j.out_dir not in before and rundir.is_complete(j.out_dir)),
            "wall_s": wall, "scenes": SCENES, "seeds": 1 if quick else None,
            "t_max": {labels[j.out_dir]["scene"]: j.run.t_max for j in jobs}}
    md = study_md(summary, info, os.path.relpath(png, os.path.dirname(doc)))
    with open(os.path.join(out, "study.md"), "w") as f:
        f.write("# Crowd forces against contact stiffness\n\n" + study_md(summary, info, os.path.basename(png)))
    os.makedirs(os.path.dirname(doc), exist_ok=True)
    old = open(doc).read() if os.path.isfile(doc) else "# Crowd forces\n"
    with open(doc, "w") as f:
        f.write(replace_section(old, md))
    print(md)
    print(f"wrote {out}/study.md, study.csv, summary.csv, {png}, {doc}", file=sys.stderr)
    return 0 if all(r["status"] in rundir.OK_STATUSES for r in res) else 1


def register(sub) -> None:
    p = sub.add_parser("crowd-study", parents=[jobs_option()],
                       help="crowd forces against contact stiffness (k_u x1, x10, x100): "
                            "results/crowd_forces/, docs/crowd_forces.md")
    p.add_argument("--quick", action="store_true",
                   help="smoke version: one seed, k_u x1 and x10, runs stopped at 10 s; in "
                        "runs/crowd_study_quick (results and the document in its results/)")
    p.add_argument("--runs", default=None, help="folder of the run directories (default runs/crowd_study)")
    p.add_argument("--out", default=None, help="results folder (default results/crowd_forces)")
    p.add_argument("--doc", default=None, help="document whose study section is rewritten "
                                               "(default docs/crowd_forces.md)")
    p.set_defaults(func=cmd_crowd_study)
