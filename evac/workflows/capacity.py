"""``./run.sh capacity``: the model's own specific flow through an exit (docs/model.md §13).

Bottleneck runs (scenes/study/bottleneck_w*.toml: a 20 m x 8 m room, one exit of width
0.9, 1.3, 1.8 or 2.4 m, a crowd large enough for a standing queue), several seeds
each, through :func:`evac.workflows.trials.run_jobs` (resumable run directories under
runs/capacity/). Per run, from the sorted exit times t_1 <= ... <= t_n:

* the steady flow: passings between the 10th and the 90th percentile over their time;
* the peak flow: the most passings in any window of ``PEAK_WINDOW`` s, per second;
* the burst at a flow c: b(c) = max over i <= j of (j - i + 1) - c (t_j - t_i), the
  smallest b with n(s, t) <= b + c (t - s) for every interval of the run (a token bucket
  of rate c and depth b that no passing of the run exceeds).

Writes results/capacity.json and results/capacity.md: per width the mean, std and largest
steady flow, the peak, and the envelope the lower bound (evac/model/bound.py) uses: the
specific flow J (the largest steady flow per metre of any run) and the burst per metre
beta (the largest b(J w)/w of any run), so that every measured run stays within
n(s, t) <= beta w + J w (t - s).
"""
from __future__ import annotations

import dataclasses
import json
import os
import sys

import numpy as np

from ..model.params import RunParams
from ..paths import REPO
from .trials import Job, run_jobs
from postprocess.flows import exit_times, steady_flow

WIDTHS = (0.9, 1.3, 1.8, 2.4)   # m (0.6 m: below two discs abreast, clogs: 18 of 80 out in 300 s)
SEEDS = 6
PEAK_WINDOW = 5.0                    # s
SCENES = os.path.join(REPO, "scenes", "study")
RUNS = os.path.join(REPO, "runs", "capacity")
RESULTS = os.path.join(REPO, "results")


def scene_path(width: float) -> str:
    return os.path.join(SCENES, f"bottleneck_w{width:g}.toml")


def capacity_jobs(out: str, seeds: int, widths=WIDTHS) -> list[Job]:
    """One job per width and seed 1..seeds (policy A: the room has no sign)."""
    from ..model.scene import load_scene
    jobs = []
    for w in widths:
        path = scene_path(w)
        scene = load_scene(path)
        for s in range(1, seeds + 1):
            run = dataclasses.replace(RunParams(t_max=scene.t_max), seed=s).validate()
            name = f"w{w:g}_seed{s:02d}"
            jobs.append(Job(name=name, scene_path=path, run=run, out_dir=os.path.join(out, name)))
    return jobs


def peak_flow(t: np.ndarray, window: float = PEAK_WINDOW) -> float:
    """The most passings in any closed window of ``window`` s, per second."""
    j = np.searchsorted(t, t + window, side="right")
    return float((j - np.arange(len(t))).max()) / window


def burst(t: np.ndarray, c: float) -> float:
    """b(c) = max over i <= j of (j - i + 1) - c (t_j - t_i): the token-bucket depth at rate
    c that the run's passings never exceed (n(s, t) <= b + c (t - s) for every interval)."""
    # max_j [ (j + 1 - c t_j) + max_{i<=j} (c t_i - i) ]
    k = np.arange(len(t))
    return float(np.max(k + 1 - c * t + np.maximum.accumulate(c * t - k)))


def analyse(run_dirs: dict[float, list[str]]) -> dict:
    """Per width: steady flows, peaks; the envelope (J, beta) over all runs (module doc)."""
    times = {w: [exit_times(d) for d in dirs] for w, dirs in run_dirs.items()}
    rows = {}
    for w, ts in times.items():
        f = np.array([steady_flow(t) for t in ts])
        p = np.array([peak_flow(t) for t in ts])
        rows[w] = {"width_m": w, "runs": len(ts), "evacuees": int(len(ts[0])),
                   "flow_mean": float(f.mean()), "flow_std": float(f.std(ddof=1)) if len(f) > 1 else 0.0,
                   "flow_max": float(f.max()), "peak_mean": float(p.mean()), "peak_max": float(p.max()),
                   "specific_flow_mean": float(f.mean() / w), "specific_flow_max": float(f.max() / w)}
    J = max(r["specific_flow_max"] for r in rows.values())
    for w, ts in times.items():
        b = [burst(t, J * w) for t in ts]
        rows[w]["burst_at_envelope"] = float(max(b))
        rows[w]["burst_per_m"] = float(max(b) / w)
    beta = max(r["burst_per_m"] for r in rows.values())
    return {"widths": [rows[w] for w in sorted(rows)],
            "envelope": {"specific_flow": J, "burst_per_m": beta,
                         "statistic": "largest steady flow (10th-90th percentile) per metre of any run; "
                                      "burst: largest b(J w)/w of any run"},
            "peak_window_s": PEAK_WINDOW, "quantiles": [0.1, 0.9]}


def markdown(res: dict, cmd: str) -> str:
    env = res["envelope"]
    lines = ["# Specific flow of the model (docs/model.md §13)", "",
             f"Made by `{cmd}`: bottleneck runs (scenes/study/bottleneck_w*.toml, a 20 m x 8 m room with "
             "one exit), default model, dt = 0.01 s. Flow: passings between the 10th and 90th percentile "
             f"of the exit times over their time; peak: the most passings in any {res['peak_window_s']:g} s "
             "window; burst b(c): the smallest b with n(s, t) <= b + c (t - s) over every interval of a run.",
             "",
             "| width (m) | runs | evacuees | flow (1/s) | std | largest | per metre mean (1/(m s)) "
             "| per metre largest | peak (1/s) | burst at J w |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in res["widths"]:
        lines.append(f"| {r['width_m']:g} | {r['runs']} | {r['evacuees']} | {r['flow_mean']:.3f} | "
                     f"{r['flow_std']:.3f} | {r['flow_max']:.3f} | {r['specific_flow_mean']:.3f} | "
                     f"{r['specific_flow_max']:.3f} | {r['peak_max']:.2f} | {r['burst_at_envelope']:.2f} |")
    lines += ["", f"Envelope used by the lower bound (evac/model/bound.py `SPECIFIC_FLOW`, `BURST_PER_M`): "
              f"specific flow J = {env['specific_flow']:.4f} 1/(m s) (the largest steady flow per metre of "
              f"any run), burst beta = {env['burst_per_m']:.4f} per metre of width (the largest b(J w)/w of "
              "any run). Every measured run satisfies n(s, t) <= beta w + J w (t - s) on every interval.", ""]
    if res.get("left_out"):
        lines += ["Left out (did not complete): " + "; ".join(f"{k}: {v}" for k, v in res["left_out"].items()), ""]
    return "\n".join(lines)


def cmd_capacity(args) -> int:
    out = args.out or RUNS
    jobs = capacity_jobs(out, args.seeds)
    res = run_jobs(jobs, workers=args.jobs, label="capacity")
    bad = [r for r in res if r["status"] != "completed"]
    if bad:   # e.g. a guard stop (the crowd's early backward drift into the back wall, §8)
        print(f"capacity: {len(bad)} runs did not complete, left out: {[r['name'] for r in bad]}",
              file=sys.stderr)
    ok = {r["name"] for r in res if r["status"] == "completed"}
    dirs: dict[float, list[str]] = {}
    for w in WIDTHS:
        dirs[w] = [j.out_dir for j in jobs if j.name.startswith(f"w{w:g}_") and j.name in ok]
        if not dirs[w]:
            print(f"capacity: no completed run of width {w:g} m", file=sys.stderr)
            return 1
    result = analyse(dirs)
    result["left_out"] = {r["name"]: r["reason"] for r in bad}
    cmd = "./run.sh capacity" + (f" --seeds {args.seeds}" if args.seeds != SEEDS else "")
    result["command"] = cmd
    os.makedirs(args.results, exist_ok=True)
    with open(os.path.join(args.results, "capacity.json"), "w") as f:
        json.dump(result, f, indent=1)
        f.write("\n")
    text = markdown(result, cmd)
    with open(os.path.join(args.results, "capacity.md"), "w") as f:
        f.write(text)
    print(text)
    return 0


def register(sub) -> None:
    from .options import jobs_option
    p = sub.add_parser("capacity", parents=[jobs_option()],
                       help="measure the model's specific flow through exits of several widths "
                            "(results/capacity.md; docs/model.md §13)")
    p.add_argument("--seeds", type=int, default=SEEDS, help=f"seeds per width (default {SEEDS})")
    p.add_argument("--out", default=None, help="run directories (default runs/capacity)")
    p.add_argument("--results", default=RESULTS, help="where capacity.md and capacity.json go (results/)")
    p.set_defaults(func=cmd_capacity)
