"""Command-line options shared by several subcommands, each defined once (argparse parent
parsers: ``sub.add_parser(..., parents=[set_option()])``)."""
from __future__ import annotations

import argparse

from ..model.params import RunParams
from ..model.strategies import POLICIES

TRIALS = 10   # trials (seeds 1..N) per policy of table2 and report


def _parent() -> argparse.ArgumentParser:
    return argparse.ArgumentParser(add_help=False)


def set_option() -> argparse.ArgumentParser:
    """``--set KEY=VALUE`` (repeatable): model or run parameter overrides
    (evac.model.params.split_overrides reads them)."""
    p = _parent()
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="override a model or run parameter (for every run), e.g. --set "
                        "friction_coefficient=0.3 or --set guards.record=true (repeatable; ./run.sh params "
                        "lists them)")
    return p


def jobs_option() -> argparse.ArgumentParser:
    """``--jobs N``: parallel runs on this machine (None: all cores)."""
    p = _parent()
    p.add_argument("--jobs", type=int, default=None, help="parallel runs (default: all cores)")
    return p


def trials_option() -> argparse.ArgumentParser:
    """``--trials N``: trials (seeds 1..N) per policy."""
    p = _parent()
    p.add_argument("--trials", type=int, default=TRIALS,
                   help=f"trials (seeds 1..N) per policy (default {TRIALS})")
    return p


def run_options() -> argparse.ArgumentParser:
    """The options of one run (``simulate``, with :func:`set_option`): policy, threshold,
    seed, dt, t_max, YADE build; None = the default (evac.model.params.RunParams, the
    scene's t_max)."""
    p = _parent()
    p.add_argument("--policy", default=None,
                   help=f"sign policy: {', '.join(POLICIES.names())} (A static sign, nearest exit; "
                        "B adaptive sign; ./run.sh params lists them)")
    p.add_argument("--threshold", type=float, default=None, help="sign threshold T, evacuees (policy B)")
    p.add_argument("--seed", type=int, default=None, help="seed of the run's random generator")
    p.add_argument("--dt", type=float, default=None, help=f"time step, s (default {RunParams().dt:g}, the paper's)")
    p.add_argument("--t-max", type=float, default=None, help="time limit, s (default: the scene's)")
    p.add_argument("--precision", default="double",
                   help="YADE build: double, longdouble, float128, mpfr150")
    return p
