"""``./run.sh crowd RUN_DIR [--cell M]``: the crowd fields of one run (density, speed,
Helbing's crowd pressure, contact force per area on a grid; postprocess/crowd_fields.py),
written into the run directory: crowd_fields.csv, crowd_worst_cell.csv, crowd_fields.png,
crowd_worst_cell.png. ``simulate ... --forces EVERY_S`` writes them too (evac/cli.py).
Needs trajectories.csv and contacts.csv (``simulate --forces EVERY_S``; no YADE needed).
"""
from __future__ import annotations

import sys

from ..model.crowd_forces import PRESSURE_GRID
from ..run import rundir


def write_crowd_fields(run_dir, cell: float, meta: dict | None = None) -> dict:
    """The four files of the crowd fields in ``run_dir`` (postprocess.crowd_fields.crowd_fields_run;
    ``meta``: run.json's content of a run being written, whose run.json comes after them)."""
    from postprocess.crowd_fields import crowd_fields_run
    return crowd_fields_run(run_dir, cell=cell, meta=meta)


def summary_line(result: dict) -> str:
    """One line: the largest value of each field, where."""
    from postprocess.crowd_fields import UNITS
    parts = [f"{f} {v:.3g} {UNITS[f]} at ({x:.2f}, {y:.2f})" for f, (v, x, y) in result["max"].items()]
    return "crowd fields, max over the run: " + "; ".join(parts)


def cmd_crowd(args) -> int:
    if not args.cell > 0:
        print("error: --cell must be > 0 m", file=sys.stderr)
        return 2
    try:
        res = write_crowd_fields(args.run_dir, args.cell)
    except (FileNotFoundError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(summary_line(res))
    for path in res["files"].values():
        print(f"wrote {path}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("crowd", help="crowd fields of a run (density, speed, crowd pressure, contact "
                                     "force per area): heat maps and the worst cell")
    p.add_argument("run_dir", metavar="RUN_DIR",
                   help=f"run directory with {rundir.TRAJECTORIES_CSV} and {rundir.CONTACTS_CSV} "
                        "(simulate --forces EVERY_S)")
    p.add_argument("--cell", type=float, default=PRESSURE_GRID, metavar="M",
                   help=f"side of a grid cell, m (default {PRESSURE_GRID:g}: the grid of run.json's peak pressure)")
    p.set_defaults(func=cmd_crowd)
