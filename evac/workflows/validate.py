"""``./run.sh validate [--quick] [--only NAMES]``: the validation tests (issue 14), each a
scene under scenes/validation/ and a check in postprocess/validation.py with its criterion
and source; runs through :func:`evac.workflows.trials.run_jobs` (resumable, all cores,
run directories under runs/validate/), then docs/validation.md: one row per test.

Built so far: RiMEA 1 and 6, NIST TN 1822 2.1 and 4.1, flow against width. The issue's
other tests are listed in the document as not built yet.
"""
from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from typing import Callable

from ..model.params import RunParams
from ..paths import DOCS, RUNS, SCENES
from ..run import machine
from .trials import Job, run_jobs
from postprocess import validation as V
from postprocess.tables import markdown_table

VSCENES = os.path.join(SCENES, "validation")
VRUNS = os.path.join(RUNS, "validate")
DOC = os.path.join(DOCS, "validation.md")


@dataclass(frozen=True)
class Test:
    """One validation test: its scene(s) (file names under scenes/validation/, or paths
    relative to scenes/; ``variants``: {key: scene} for a test over several scenes, whose
    check gets {key: run directories}), the check (postprocess/validation.py), seeds."""

    name: str
    title: str
    what: str
    criterion: str
    source: str
    scene: str
    check: Callable
    seeds: int = 1
    trajectories: float = 0.0
    variants: tuple = ()          # ((key, scene), ...): a test over several scenes
    quick_variants: tuple = ()    # the variants --quick runs (default: all)


TESTS = (
    Test("rimea01", "RiMEA 1", "one evacuee walks 40 m along a 2 m corridor at 1.33 m/s",
         "arrives after 26-34 s", "RiMEA guideline, test 1", "rimea01.toml", V.check_rimea01),
    Test("rimea06", "RiMEA 6", "20 evacuees round a left-hand corner of a 2 m corridor",
         "nobody's centre leaves the walkable area", "RiMEA guideline, test 6", "rimea06.toml",
         V.check_rimea06, seeds=5, trajectories=0.1),
    Test("nist2_1", "NIST 2.1", "one evacuee walks 40 m along a corridor at 1 m/s",
         "takes 40 s (our tolerance: ±1 s)", "NIST TN 1822, verification 2.1", "nist2_1.toml",
         V.check_nist2_1),
    Test("nist4_1", "NIST 4.1", "30 evacuees in a corridor with an exit at each end; the west one "
         "closes at 2 s", "nobody uses the exit after it closed, everyone gets out",
         "NIST TN 1822, verification 4.1", "nist4_1.toml", V.check_closed_exit_unused, seeds=3),
    Test("flow_width", "Flow against width", "one 20 m x 8 m room, one exit of 0.9-2.4 m, "
         "100-200 evacuees (the bottlenecks of ./run.sh capacity)",
         "flow about linear in the width (R² >= 0.95); specific flow 1.6-2.0 /(m s)",
         "Seyfried et al. 2009, Kretz et al. 2006, Liddle et al. 2011", "", V.check_flow_width, seeds=3,
         variants=tuple((w, f"study/bottleneck_w{w:g}.toml") for w in (0.9, 1.3, 1.8, 2.4)),
         quick_variants=(0.9, 1.8)),
)
NOT_BUILT = ("RiMEA 4 (fundamental diagram)", "RiMEA 7/8", "RiMEA 9", "RiMEA 10", "RiMEA 11",
             "RiMEA 12", "NIST 5.2", "side by side with JuPedSim")


def variants_of(test: Test, quick: bool = False) -> tuple:
    """((key, scene path), ...) of the test (key None for a one-scene test)."""
    if not test.variants:
        return ((None, os.path.join(VSCENES, test.scene)),)
    keep = set(test.quick_variants) if quick and test.quick_variants else None
    return tuple((k, os.path.join(SCENES, f)) for k, f in test.variants if keep is None or k in keep)


def jobs_of(test: Test, seeds: int, root: str = VRUNS, quick: bool = False) -> list[Job]:
    """The test's runs: per scene, seeds 1..seeds, run directories root/<test>[.<key>].sNN."""
    out = []
    for key, scene in variants_of(test, quick):
        stem = test.name if key is None else f"{test.name}.{key:g}"
        out += [Job(f"{stem}.s{s:02d}", scene, RunParams(seed=s, trajectories_every=test.trajectories).validate(),
                    os.path.join(root, f"{stem}.s{s:02d}")) for s in range(1, seeds + 1)]
    return out


def run_dirs_of(test: Test, seeds: int, root: str, quick: bool = False):
    """What the test's check gets: its run directories, or {key: run directories}."""
    jobs = jobs_of(test, seeds, root, quick)
    if not test.variants:
        return [j.out_dir for j in jobs]
    out: dict = {}
    for (key, _), j in zip([kv for kv in variants_of(test, quick) for _ in range(seeds)], jobs):
        out.setdefault(key, []).append(j.out_dir)
    return out


def document(rows: list[list], command: str) -> str:
    """docs/validation.md: one row per test."""
    out = ["# Validation", "",
           f"Made by `{command}` on {machine.line()}. Each test is a scene under "
           "`scenes/validation/` and a check in `postprocess/validation.py`, whose docstring names "
           "the criterion's source.", "",
           markdown_table(rows, ["test", "what it checks", "criterion (source)", "our value", "result"]), "",
           "Not built yet (issue 14): " + ", ".join(NOT_BUILT) + ".", ""]
    return "\n".join(out)


def cmd_validate(args) -> int:
    names = [t.name for t in TESTS]
    only = [n for n in (args.only or "").replace(",", " ").split() if n]
    bad = [n for n in only if n not in names]
    if bad:
        print(f"validate: error: --only: unknown test {', '.join(bad)}; the tests are {', '.join(names)}",
              file=sys.stderr)
        return 2
    tests = [t for t in TESTS if not only or t.name in only]
    seeds = {t.name: (1 if args.quick else t.seeds) for t in tests}
    root = os.path.abspath(args.runs or VRUNS)
    jobs = [j for t in tests for j in jobs_of(t, seeds[t.name], root, args.quick)]
    run_jobs(jobs, workers=args.jobs, label="validation runs")
    rows, failed = [], 0
    for t in tests:
        v = t.check(run_dirs_of(t, seeds[t.name], root, args.quick))
        result = {True: "pass", False: "**fail**", None: "documented"}[v.passed]
        failed += v.passed is False
        rows.append([t.title, t.what, f"{t.criterion} ({t.source})", v.value,
                     result + (f": {v.note}" if v.note else "")])
    command = "./run.sh validate" + (" --quick" if args.quick else "") + (f" --only {','.join(only)}" if only else "")
    doc = args.doc or DOC
    os.makedirs(os.path.dirname(os.path.abspath(doc)), exist_ok=True)
    with open(doc, "w") as f:
        f.write(document(rows, command))
    print(markdown_table(rows, ["test", "what it checks", "criterion (source)", "our value", "result"]))
    print(f"wrote {doc}", file=sys.stderr)
    return 1 if failed else 0


def register(sub) -> None:
    from .options import jobs_option
    p = sub.add_parser("validate", parents=[jobs_option()],
                       help="validation tests (RiMEA, NIST TN 1822): docs/validation.md")
    p.add_argument("--quick", action="store_true", help="one seed per test")
    p.add_argument("--only", default=None, metavar="NAMES",
                   help=f"comma-separated tests ({', '.join(t.name for t in TESTS)})")
    p.add_argument("--doc", default=None, help="where validation.md goes (default docs/validation.md)")
    p.add_argument("--runs", default=None, help="run directories (default runs/validate)")
    p.set_defaults(func=cmd_validate)
