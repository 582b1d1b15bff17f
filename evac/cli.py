"""Command line: ``./run.sh [SUBCOMMAND] ...`` (docs/architecture.md "Contracts")."""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import os
import sys

from .model.params import ParameterError, RunParams, split_overrides, with_overrides

# Modules that add subcommands: each has register(subparsers), adding parsers whose
# defaults set func=...; a module that is not there yet is skipped.
COMMAND_MODULES = ["evac.workflows.table2", "evac.workflows.report", "evac.workflows.sweep.command", "evac.workflows.study", "evac.workflows.bench", "evac.workflows.animate_cmd"]

from .paths import REPO as HERE
DEFAULT_SCENE = os.path.join(HERE, "scenes", "corridor.toml")


def _add_run_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--policy", default=None, help="A (static sign, nearest exit) or B (adaptive sign)")
    p.add_argument("--threshold", type=float, default=None, help="sign threshold T, evacuees (policy B)")
    p.add_argument("--seed", type=int, default=None, help="seed of the run's random generator")
    p.add_argument("--dt", type=float, default=None, help="time step, s (default 0.01, the paper's)")
    p.add_argument("--t-max", type=float, default=None, help="time limit, s (default: the scene's)")
    p.add_argument("--precision", default="double",
                   help="YADE build: double, longdouble, float128, mpfr150")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a model or run parameter, e.g. --set friction_coefficient=0.3 "
                        "(repeatable; ./run.sh params lists them)")


def build_run(scene_path: str, args) -> tuple:
    """Load the scene with --set overrides and build the RunParams (all checked)."""
    from .model.scene import load_scene
    model_over, run_over = split_overrides(args.set)
    scene = load_scene(scene_path, model_over)
    run = RunParams(t_max=scene.t_max)
    direct = {k: v for k, v in (("policy", args.policy), ("threshold", args.threshold),
                                ("seed", args.seed), ("dt", args.dt), ("t_max", args.t_max))
              if v is not None}
    if getattr(args, "trajectories", None) is not None:
        direct["trajectories_every"] = args.trajectories
    run = with_overrides(run, {**run_over, **direct}, "run options").validate()
    return scene, run


def cmd_simulate(args) -> int:
    from .run.simulation import simulate
    scene, run = build_run(args.scene, args)

    def progress(t, inside, n):
        if sys.stderr.isatty():
            print(f"\r  t = {t:6.2f} s   inside {inside:5d} / {n}", end="", file=sys.stderr, flush=True)

    meta = simulate(scene, run, args.out, precision=args.precision, progress=progress)
    if sys.stderr.isatty():
        print(file=sys.stderr)
    ct = meta["completion_time"]
    print(f"{meta['scene']}: status {meta['status']}, {meta['evacuated']}/{meta['n_evacuees']} out, "
          f"completion {ct if ct is None else round(ct, 2)} s, {meta['steps']} steps, "
          f"wall {meta['wall_s']:.2f} s ({meta['us_per_evacuee_step']:.2f} us/evacuee-step) -> {args.out}")
    return 0 if meta["status"] in ("completed", "timeout") else 1


def cmd_params(args) -> int:
    """List every parameter with its default, unit and meaning (from evac/model/params.py)."""
    import inspect
    import re
    from .model.params import ModelParams
    for cls in (ModelParams, RunParams):
        print(f"[{cls.__name__}]  ({'scene [model] table or --set' if cls is ModelParams else '--set or options'})")
        for line in inspect.getsource(cls).splitlines():
            m = re.match(r"\s+(\w+): \w+ = (.+?)\s+# (.*)$", line)
            if m:
                print(f"  {m.group(1):22s} = {m.group(2):16s} {m.group(3)}")
    return 0


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="./run.sh",
        description="DEM crowd-evacuation simulator (Horii et al., adaptive evacuation guide sign). "
                    "Without a subcommand: reproduce the paper's Table 2 (same as 'table2').")
    sub = p.add_subparsers(dest="command", metavar="SUBCOMMAND")
    s = sub.add_parser("simulate", help="one run of a scene into a run directory")
    s.add_argument("scene", help="scene file (TOML), e.g. scenes/crossroad.toml")
    s.add_argument("--out", required=True, help="run directory to write")
    s.add_argument("--trajectories", type=float, default=None, metavar="EVERY_S",
                   help="also write trajectories.csv, sampled every EVERY_S seconds")
    _add_run_options(s)
    s.set_defaults(func=cmd_simulate)
    s = sub.add_parser("params", help="list every parameter with its default")
    s.set_defaults(func=cmd_params)
    sub.add_parser("test", help="run the test suite (handled by run.sh)")
    for name in COMMAND_MODULES:
        if importlib.util.find_spec(name) is not None:
            importlib.import_module(name).register(sub)
    return p


def main(argv=None) -> int:
    p = parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:  # the main job: reproduce Table 2 on the default scene
        argv = ["table2"]
    args = p.parse_args(argv)
    if not getattr(args, "func", None):
        p.print_help()
        return 0
    from .model.scene import SceneError
    from .run.rundir import FolderBusy, Interrupted
    try:
        return args.func(args)
    except (SceneError, ParameterError, FolderBusy) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Interrupted as exc:      # Ctrl-C, with what finished and how to resume
        print(f"\ninterrupted: {exc}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(f"\ninterrupted: finished runs are kept; re-run the same command "
              f"(./run.sh {' '.join(argv)}) to resume", file=sys.stderr)
        return 130
