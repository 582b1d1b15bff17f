"""Shared test constants and fixtures.

Constants (import them: ``from conftest import ROOT, SCENES, TSCENES``): the repository
and its scene folders, as strings for os.path.join. Fixtures: ``make_run``, which writes
a hand-made run directory (run.json and the CSVs) for postprocess tests.

A test that needs YADE carries ``@pytest.mark.yade`` (or its module ``pytestmark``); the
guard below fails any other test that loads YADE (``evac.engine.yade_bridge.load``) or
starts ``run.sh`` (which needs YADE installed), and points its subprocesses at no YADE,
so that ``-m "not yade"`` runs on a machine without YADE.
"""
from __future__ import annotations

import faulthandler
import json
import os
import subprocess
import tempfile

import pytest

from evac.engine import yade_bridge
from evac.run import rundir

# Tests compile the kernels before a run's first step on a cold cache, as before the fast
# first run (evac/model/compiled.py COLD_ENV); tests of the fast first run unset it.
os.environ.setdefault("EVAC_COLD_KERNELS", "compile")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENES = os.path.join(ROOT, "scenes")                 # the paper's scenes
STUDY_SCENES = os.path.join(SCENES, "study")          # ./run.sh study's dense starts
SCENARIOS = os.path.join(SCENES, "scenarios")         # the scenario suite (./run.sh compare)
TSCENES = os.path.join(ROOT, "tests", "scenes")       # small scenes of the tests
CORRIDOR = os.path.join(SCENES, "corridor.toml")
CROSSROAD = os.path.join(SCENES, "crossroad.toml")
LSHAPE = os.path.join(TSCENES, "lshape.toml")
RUN_SH = os.path.join(ROOT, "run.sh")                 # the user's entry point
SMALL = "tests/scenes/crossroad_small.toml"           # as parameter tables name it (from ROOT)


def write_run(d, meta: dict, *, agents=None, exits=None, signs=None, trajectories=None):
    """Write a run directory ``d``: the DataFrames given (agents.csv, exits.csv, signs.csv,
    trajectories.csv; a str is written as the file's text), then run.json; returns ``d``."""
    os.makedirs(d, exist_ok=True)
    for name, df in ((rundir.AGENTS_CSV, agents), (rundir.EXITS_CSV, exits),
                     (rundir.SIGNS_CSV, signs), (rundir.TRAJECTORIES_CSV, trajectories)):
        if df is None:
            continue
        path = os.path.join(d, name)
        if isinstance(df, str):
            with open(path, "w") as f:
                f.write(df)
        else:
            df.to_csv(path, index=False)
    with open(os.path.join(d, rundir.RUN_JSON), "w") as f:
        json.dump(meta, f)
    return d


@pytest.fixture
def make_run(tmp_path):
    """``make_run(name, meta, agents=..., exits=..., signs=..., trajectories=...)``: a run
    directory ``tmp_path / name`` written by :func:`write_run`; returns its Path."""
    def make(name, meta, **tables):
        return write_run(tmp_path / name, meta, **tables)
    return make


# ---- the yade marker guard -------------------------------------------------------------
NO_YADE_DIR = os.path.join(ROOT, "tests", "no-yade-here")   # no such folder: yadeenv.module_dir fails
_unmarked = []          # the node id of the running test when it lacks the yade marker
_real_load = yade_bridge.load
_RealPopen = subprocess.Popen


class UnmarkedYade(AssertionError):
    """A test without ``@pytest.mark.yade`` reached YADE."""


def _refuse(what: str):
    raise UnmarkedYade(f"{_unmarked[0]} {what} but is not marked @pytest.mark.yade; "
                       "add the marker (tests/conftest.py)")


def _guarded_load(*args, **kwargs):
    if _unmarked:
        _refuse("loads YADE")
    return _real_load(*args, **kwargs)


class _GuardedPopen(_RealPopen):
    def __init__(self, args, *a, **kw):
        argv = [args] if isinstance(args, (str, bytes, os.PathLike)) else list(args)
        if _unmarked and any("run.sh" in os.fsdecode(a) for a in argv):
            _refuse("starts run.sh (which needs YADE)")
        super().__init__(args, *a, **kw)


def pytest_configure(config):
    yade_bridge.load = _guarded_load
    subprocess.Popen = _GuardedPopen


# ---- the watchdog ----------------------------------------------------------------------
# A test that hangs ends its process after TEST_TIMEOUT_S seconds (EVAC_TEST_TIMEOUT), with
# every thread's traceback appended to WATCHDOG_LOG: under pytest-xdist the controller then
# reports the test as failed ("worker crashed") and starts a new worker, so a hang costs one
# test, not the CI run.
TEST_TIMEOUT_S = float(os.environ.get("EVAC_TEST_TIMEOUT", "1200"))
WATCHDOG_LOG = os.path.join(tempfile.gettempdir(), "evac-test-watchdog.log")


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_protocol(item, nextitem):
    """Setup, call and teardown of a test under the watchdog; those of a test without the
    yade marker with YADE refused: in this process by the guards above, in its subprocesses
    by EVAC_YADE_PY pointing at a folder without YADE."""
    with open(WATCHDOG_LOG, "a") as log:
        faulthandler.dump_traceback_later(TEST_TIMEOUT_S, exit=True, file=log)
        try:
            if item.get_closest_marker("yade") is not None:
                yield
            else:
                yield from _without_yade(item)
        finally:
            faulthandler.cancel_dump_traceback_later()


def _without_yade(item):
    before = os.environ.get("EVAC_YADE_PY")
    os.environ["EVAC_YADE_PY"] = NO_YADE_DIR
    _unmarked.append(item.nodeid)
    try:
        yield
    finally:
        _unmarked.clear()
        if before is None:
            os.environ.pop("EVAC_YADE_PY", None)
        else:
            os.environ["EVAC_YADE_PY"] = before
