"""``./run.sh table2`` (the main job) and ``./run.sh report``: the paper's Table 2 and
the reproduction report (docs/reproduction.md).

table2: the corridor scene under policies A (static sign) and B (adaptive, T = 16),
N trials each with the same seeds 1..N, in parallel on the cores; prints Table 2 beside
the paper's values and writes results/table2.csv and results/table2.md.
"""
from __future__ import annotations

import dataclasses
import os
import sys
import time

from ..run import machine
from ..run.rundir import OK_STATUSES
from ..model.params import RunParams, split_overrides, with_overrides
from .options import (TRIALS, jobs_option, preset_option, preset_results, preset_runs, set_option,
                      trials_option, with_preset)
from .trials import Job, default_workers, run_jobs

from ..paths import REPO as HERE
CORRIDOR = os.path.join(HERE, "scenes", "corridor.toml")
CORRIDOR_LONG = os.path.join(HERE, "scenes", "corridor_long_arms.toml")
RESULTS = os.path.join(HERE, "results")
RUNS = os.path.join(HERE, "runs")


def table2_jobs(scene_path: str, out: str, trials: int, threshold: float, model_over: dict,
                run_over: dict, trajectories: float = 0.1) -> list[Job]:
    """Policies A and B x seeds 1..trials (the same seeds for both policies)."""
    from ..model.scene import load_scene
    scene = load_scene(scene_path, model_over)  # checked once, before any run starts
    jobs = []
    for policy in ("A", "B"):
        for seed in range(1, trials + 1):
            run = with_overrides(RunParams(t_max=scene.t_max), run_over, "run options")
            run = dataclasses.replace(run, policy=policy, seed=seed, threshold=threshold,
                                      trajectories_every=trajectories).validate()
            jobs.append(Job(name=f"{policy}_seed{seed:02d}", scene_path=scene_path, run=run,
                            out_dir=os.path.join(out, f"{policy}_seed{seed:02d}"),
                            model_overrides=dict(model_over)))
    return jobs


def table2_text(run_dirs, title: str) -> tuple[str, "object"]:
    """Markdown of Table 2 + differences + overall + sign activity for these runs."""
    from postprocess.sign_activity import compute_sign_activity, format_sign_activity, load_sign_summaries
    from postprocess.table2 import (compute_differences, compute_overall, compute_table2,
                                    format_markdown, load_exits, not_completed)
    long_df = load_exits(run_dirs)
    t2, diff, overall = compute_table2(long_df), compute_differences(long_df), compute_overall(long_df)
    text = format_markdown(t2, diff, overall, title=title) + not_completed(long_df)
    act = compute_sign_activity(load_sign_summaries(run_dirs))
    text += "\n### Sign activity (docs/model.md §7: how often each sign switched, how full its routes got)\n\n"
    text += format_sign_activity(act) + "\n"
    return text, (t2, diff, overall, act)


def cmd_table2(args) -> int:
    model_over, run_over = split_overrides(args.set)
    model_over = with_preset(model_over, args)
    preset = model_over.get("preset")   # asked for: the paper's runs stay in runs/table2, others beside
    out = args.out or preset_runs(os.path.join(RUNS, "table2"), preset)
    jobs = table2_jobs(args.scene, out, args.trials, args.threshold, model_over, run_over)
    print(f"Table 2: {args.scene}, policies A and B, T = {args.threshold:g}, {args.trials} trials each, "
          f"{args.jobs or default_workers()} parallel runs; run directories in {out}", file=sys.stderr)
    t0 = time.perf_counter()
    res = run_jobs(jobs, workers=args.jobs, label="table2")
    wall = time.perf_counter() - t0
    ok = [j.out_dir for j, r in zip(jobs, res) if r["status"] in OK_STATUSES]
    failed = [r for r in res if r["status"] not in OK_STATUSES]
    if not ok:
        print("table2: no run finished; nothing to tabulate", file=sys.stderr)
        return 1
    cmd = ("./run.sh table2" + (f" --trials {args.trials}" if args.trials != TRIALS else "")
           + (f" --preset {args.preset}" if args.preset else ""))
    text, (t2, diff, overall, act) = table2_text(ok, "Table 2: completion time per exit (s), this model vs the paper")
    new = len(jobs) - sum(bool(r.get("skipped")) for r in res)
    cpu = sum(r["wall_s"] or 0.0 for r in res)
    text += (f"\nMade by `{cmd}` on {machine.line()}: {len(ok)} runs, {cpu:.0f} s of run time in all "
             f"(sum over runs); this call made {new} of them in {wall:.0f} s of wall time.\n")
    print(text)
    results = args.results or preset_results(RESULTS, preset)
    os.makedirs(results, exist_ok=True)
    t2.to_csv(os.path.join(results, "table2.csv"), index=False)
    diff.to_csv(os.path.join(results, "table2_differences.csv"), index=False)
    overall.to_csv(os.path.join(results, "table2_overall.csv"), index=False)
    with open(os.path.join(results, "table2.md"), "w") as f:
        f.write(text)
    fig = ""
    seed1 = [next((j.out_dir for j in jobs if j.run.policy == p and j.run.seed == 1 and j.out_dir in ok), None)
             for p in "AB"]
    if all(seed1):
        from postprocess.fig9 import make_fig9
        fig = ", " + make_fig9(seed1, 6.0, os.path.join(results, "fig9_t6.png"))
    print(f"wrote {results}/table2.csv, table2.md{fig}", file=sys.stderr)
    from .view_cmd import view_hint
    hint = view_hint([j for j in jobs if j.run.seed == 1 and j.out_dir in ok])
    if hint:
        print(hint, file=sys.stderr)
    return 1 if failed else 0


def register(sub) -> None:
    p = sub.add_parser("table2", help="the main job: the paper's Table 2 (policies A and B on the corridor)",
                       parents=[trials_option(), jobs_option(), set_option(), preset_option()])
    p.add_argument("--out", default=None, help="folder for the run directories (default runs/table2)")
    p.add_argument("--threshold", type=float, default=16.0, help="sign threshold T of policy B (default 16)")
    p.add_argument("--scene", default=CORRIDOR, help="scene file (default scenes/corridor.toml)")
    p.add_argument("--results", default=None, help="where table2.csv/.md go (default results/; "
                                                   "another preset than paper: results/<preset>/)")
    p.set_defaults(func=cmd_table2)
