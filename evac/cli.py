"""Command line: ``./run.sh [SUBCOMMAND] ...`` (docs/architecture.md "Contracts")."""
from __future__ import annotations

import argparse
import importlib
import importlib.util
import os
import sys

from .interrupts import sigint_held
from .model.crowd_forces import PRESSURE_GRID
from .paths import REPO as HERE
from .model.params import ParameterError, RunParams, split_overrides, with_overrides
from .run.rundir import OK_STATUSES
from .workflows.options import preset_option, run_options, set_option, with_preset

# Modules that add subcommands: each has register(subparsers), adding parsers whose
# defaults set func=...; a module that is missing is an error (ImportError names it).
COMMAND_MODULES = ["evac.workflows.table2", "evac.workflows.report", "evac.workflows.sweep.command",
                   "evac.workflows.study", "evac.workflows.bench", "evac.workflows.animate_cmd",
                   "evac.workflows.compare", "evac.workflows.capacity", "evac.workflows.validate",
                   "evac.workflows.pedpy_cmd", "evac.workflows.import_dxf", "evac.workflows.crowd_cmd",
                   "evac.workflows.crowd_study", "evac.workflows.calibrate", "evac.workflows.view_cmd"]

# Each module's commands and their one-line help, so that a command loads only its own module
# (importing all of them costs ~1.4 s) and ./run.sh --help still lists every command. It must
# match what the modules register (tests/test_cli.py checks); a module of COMMAND_MODULES not
# listed here is imported whatever the command.
COMMANDS = {
    "evac.workflows.table2": {"table2": "the main job: the paper's Table 2 (policies A and B on the corridor)"},
    "evac.workflows.report": {"report": "the reproduction report docs/reproduction.md (Table 2 under every "
                                        "open reading of the paper)"},
    "evac.workflows.sweep.command": {
        "sweep": "run a parameter table through yade-batch or on a Dask cluster (default: the paper's Fig. 6 sweep)",
        "fig6": "the paper's Fig. 6 from a threshold sweep directory"},
    "evac.workflows.study": {"study": "speed against accuracy: time step, precision, behaviour interval "
                                      "(docs/speed_accuracy.md)"},
    "evac.workflows.bench": {"bench": "measure the cost of a step (N = 250, 2,500, 25,000) and of the reproduction"},
    "evac.workflows.animate_cmd": {"fig9": "the paper's Fig. 9: two runs (policy A, policy B) at one time",
                                   "animate": "animation (GIF) of one run with trajectories"},
    "evac.workflows.compare": {"compare": "every scenario x guide strategy x seed: results/compare.md, compare.png, "
                                          "docs/strategies.md"},
    "evac.workflows.capacity": {"capacity": "measure the model's specific flow through exits of several widths "
                                            "(results/capacity.md; docs/model.md §13)"},
    "evac.workflows.validate": {"validate": "validation tests (RiMEA, NIST TN 1822): docs/validation.md"},
    "evac.workflows.pedpy_cmd": {"pedpy": "PedPy's analysis of a run with trajectories (its own venv, made once)"},
    "evac.workflows.import_dxf": {"import-dxf": "a CAD floor plan (DXF) to a scene file you then edit"},
    "evac.workflows.crowd_cmd": {"crowd": "crowd fields of a run (density, speed, crowd pressure, contact force "
                                          "per area): heat maps and the worst cell"},
    "evac.workflows.crowd_study": {"crowd-study": "crowd forces against contact stiffness (k_u x1, x10, x100): "
                                                  "results/crowd_forces/, docs/crowd_forces.md"},
    "evac.workflows.calibrate": {"calibrate": "fit the calibrated movement preset to measured data: "
                                              "evac/model/presets/calibrated.toml, results/calibration/, "
                                              "docs/calibration.md"},
    "evac.workflows.view_cmd": {"view": "the run viewer: one self-contained HTML page replaying runs (floor plan, "
                                        "evacuees, signs, exits, crowd fields) on one clock"},
}
ALL = object()   # parser(ALL): every command module imported (the complete parser)

DEFAULT_SCENE = os.path.join(HERE, "scenes", "corridor.toml")


def build_run(scene_path: str, args) -> tuple:
    """Load the scene with --set overrides and build the RunParams (all checked)."""
    from .model.scene import load_scene
    model_over, run_over = split_overrides(args.set)
    scene = load_scene(scene_path, with_preset(model_over, args))
    run = RunParams(t_max=scene.t_max)
    direct = {k: v for k, v in (("policy", args.policy), ("threshold", args.threshold),
                                ("seed", args.seed), ("dt", args.dt), ("t_max", args.t_max))
              if v is not None}
    if getattr(args, "trajectories", None) is not None:
        direct["trajectories_every"] = args.trajectories
    if getattr(args, "forces", None) is not None:
        direct["forces_every"] = args.forces
        if getattr(args, "trajectories", None) is None and "trajectories_every" not in run_over:
            direct["trajectories_every"] = args.forces   # the crowd fields need positions
    run = with_overrides(run, {**run_over, **direct}, "run options").validate()
    return scene, run


def cmd_simulate(args) -> int:
    from .run.simulation import late_events, simulate
    scene, run = build_run(args.scene, args)
    for line in late_events(scene, run):
        print(line, file=sys.stderr)

    def progress(t, inside, n):
        if sys.stderr.isatty():
            print(f"\r  t = {t:6.2f} s   inside {inside:5d} / {n}", end="", file=sys.stderr, flush=True)

    lines = []

    def crowd_fields(out_dir, meta):   # --forces: the crowd fields, before run.json (written last)
        from .workflows.crowd_cmd import summary_line, write_crowd_fields
        try:
            res = write_crowd_fields(out_dir, args.cell, meta=meta)
        except (FileNotFoundError, ValueError) as exc:
            lines.append((f"note: no crowd fields: {exc}", sys.stderr))
            return ()
        lines.append((summary_line(res), sys.stdout))
        return list(res["files"])

    meta = simulate(scene, run, args.out, precision=args.precision, progress=progress,
                    finish=crowd_fields if run.forces_every > 0 else None,
                    say=lambda line: print(line, file=sys.stderr, flush=True))
    if sys.stderr.isatty():
        print(file=sys.stderr)
    ct = meta["completion_time"]
    print(f"{meta['scene']}: status {meta['status']}, {meta['evacuated']}/{meta['n_evacuees']} out, "
          f"completion {ct if ct is None else round(ct, 2)} s, {meta['steps']} steps, "
          f"wall {meta['wall_s']:.2f} s ({meta['us_per_evacuee_step']:.2f} us/evacuee-step) -> {args.out}")
    for line, stream in lines:   # --forces: the crowd fields (evac.workflows.crowd_cmd)
        print(line, file=stream)
    return 0 if meta["status"] in OK_STATUSES else 1


def cmd_params(args) -> int:
    """List every parameter with its default, unit and meaning (the fields' metadata in
    evac/model/params.py), and the known names of those that name a strategy."""
    from .model.params import ModelParams, choice_names, param_fields
    from .model.registry import Registry
    for cls, how in ((ModelParams, "scene [model] table or --set"), (RunParams, "--set or options")):
        print(f"[{cls.__name__}]  ({how})")
        for name, f in param_fields(cls):
            unit = f.metadata.get("unit", "")
            print(f"  {name:28s} = {f.default!r:16} {unit:9s} {f.metadata.get('help', '')}")
            choices = f.metadata.get("choices")
            if choices is None:
                continue
            if not isinstance(choices, Registry):
                print(f"  {'':28s}   one of {', '.join(map(repr, choice_names(choices)))}")
                continue
            for known in choices.names():   # each with the first paragraph of its docstring
                doc = " ".join((choices.get(known).__doc__ or "").strip().split("\n\n")[0].split())
                print(f"  {'':28s}   {known!r:16} {doc}")
                print_strategy_params(choices.get(known))
    from .model.presets import preset_path, preset_table
    print("[presets]  (scene [model] preset = NAME, --preset NAME or --set preset=NAME; "
          "under the scene's other [model] keys and --set)")
    for name, over in preset_table():
        sets = ", ".join(f"{k} = {v!r}" for k, v in over.items()) or "nothing (ModelParams' defaults)"
        print(f"  {name:28s}   {os.path.relpath(preset_path(name), HERE)}: sets {sets}")
    return 0


def print_strategy_params(cls) -> None:
    """A strategy's own parameters (docs/model.md §11), under its name in ``./run.sh params``:
    NAME.FIELD, default, unit, meaning (and the old flat name, still accepted)."""
    import dataclasses
    p = getattr(cls, "params", None)
    if p is None:
        return
    for f in dataclasses.fields(p):
        old = f" (old name {f.metadata['old']})" if f.metadata.get("old") else ""
        one_of = f"; one of {', '.join(map(repr, f.metadata['choices']))}" if f.metadata.get("choices") else ""
        print(f"  {'':30s} {cls.name + '.' + f.name:22s} = {f.default!r:10} {f.metadata.get('unit', ''):6s} "
              f"{f.metadata.get('help', '')}{one_of}{old}")


def parser(command=ALL) -> argparse.ArgumentParser:
    """The command line's parser. ``command``: ALL (default) imports every command module;
    a command's name imports only the module that registers it, the others' commands are
    stubs with their help (COMMANDS); None (no command chosen, e.g. --help) imports none.
    A command module that is not installed is an error either way (ModuleNotFoundError)."""
    p = argparse.ArgumentParser(
        prog="./run.sh",
        description="DEM crowd-evacuation simulator (Horii et al., adaptive evacuation guide sign). "
                    "Without a subcommand: reproduce the paper's Table 2 (same as 'table2').")
    sub = p.add_subparsers(dest="command", metavar="SUBCOMMAND")
    s = sub.add_parser("simulate", help="one run of a scene into a run directory",
                       parents=[run_options(), set_option(), preset_option()])
    s.add_argument("scene", help="scene file (TOML), e.g. scenes/crossroad.toml")
    s.add_argument("--out", required=True, help="run directory to write")
    s.add_argument("--trajectories", type=float, default=None, metavar="EVERY_S",
                   help="also write trajectories.csv (and, for PedPy, trajectories.txt and geometry.wkt), "
                        "sampled every EVERY_S seconds")
    s.add_argument("--forces", type=float, default=None, metavar="EVERY_S",
                   help="also write contacts.csv (contact forces per evacuee) and run.json's crowd_forces, "
                        "sampled every EVERY_S seconds, "
                        "and the crowd fields (crowd_fields.png/.csv, crowd_worst_cell.png/.csv, as ./run.sh crowd); "
                        "without --trajectories, trajectories are recorded at the same interval")
    s.add_argument("--cell", type=float, default=PRESSURE_GRID, metavar="M",
                   help=f"with --forces: side of the crowd fields' grid cells, m (default {PRESSURE_GRID:g})")
    s.set_defaults(func=cmd_simulate)
    s = sub.add_parser("params", help="list every parameter with its default")
    s.set_defaults(func=cmd_params)
    sub.add_parser("test", help="run the test suite (handled by run.sh)")
    for name in COMMAND_MODULES:
        stubs = COMMANDS.get(name)
        if command is ALL or stubs is None or command in stubs:
            importlib.import_module(name).register(sub)
            continue
        if importlib.util.find_spec(name) is None:   # found, not imported
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        for cmd, help_text in stubs.items():
            sub.add_parser(cmd, help=help_text)
    return p


def chosen_command(argv: list[str]) -> str | None:
    """The subcommand named by the command line (its first argument), or None."""
    return argv[0] if argv and not argv[0].startswith("-") else None


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:  # the main job: reproduce Table 2 on the default scene
        argv = ["table2"]
    with sigint_held():   # Ctrl-C while the command's modules load: answered once they have
        p = parser(chosen_command(argv))
        args = p.parse_args(argv)
        from .model.scene import SceneError
        from .run.rundir import FolderBusy, Interrupted
    if not getattr(args, "func", None):
        p.print_help()
        return 0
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
