"""Command-line options shared by several subcommands, each defined once (argparse parent
parsers: ``sub.add_parser(..., parents=[set_option()])``)."""
from __future__ import annotations

import argparse
import os

from ..model.params import ParameterError, RunParams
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


def _preset_arg(name: str) -> str:
    """argparse type of ``--preset``: a known preset (checked before any work)."""
    from ..model.presets import check_name
    try:
        return check_name(name, "--preset")
    except ParameterError as e:
        raise argparse.ArgumentTypeError(str(e)) from None


def preset_option() -> argparse.ArgumentParser:
    """``--preset NAME``: the movement preset (evac/model/presets/NAME.toml) of every run;
    sugar for ``--set preset=NAME`` (which wins if both are given), applied under the
    scene's other [model] keys and --set."""
    from ..model.presets import preset_names
    p = _parent()
    p.add_argument("--preset", default=None, type=_preset_arg, metavar="NAME",
                   help=f"movement preset: {', '.join(preset_names())} (default: the scene's [model] preset, "
                        "else paper, the paper's Table 1; ./run.sh params lists what each sets)")
    return p


def with_preset(model_over: dict, args) -> dict:
    """``model_over`` (from --set) with ``--preset`` under it."""
    name = getattr(args, "preset", None)
    return {"preset": name, **model_over} if name else dict(model_over)


def preset_runs(path: str, preset: str | None) -> str:
    """Where a workflow's runs of ``preset`` go: ``path`` for the paper (and None: no
    preset asked for), ``path.<preset>`` beside it for any other, so both resume apart."""
    return path if preset in (None, "paper") else f"{path.rstrip(os.sep)}.{preset}"


def preset_results(path: str, preset: str | None) -> str:
    """Where a workflow's results of ``preset`` go: ``path`` for the paper, ``path/<preset>``
    for any other (the paper's results are never overwritten)."""
    return path if preset in (None, "paper") else os.path.join(path, preset)
