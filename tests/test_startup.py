"""A command's start-up (docs/model.md §14 "A fast first run"): the command line loads only
the chosen command's module, ./run.sh's package check imports nothing, YADE's start-up
skips IPython, and the run writes signs.csv without pandas, with the same bytes."""
import argparse
import importlib
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest

from evac import cli
from evac.model.geometry import Rect, Route, Sign
from evac.model.signs import SignSystem
from evac.run import recorder

from conftest import ROOT, RUN_SH

ENV = {**os.environ, "PYTHONPATH": ROOT}


def _choices(p: argparse.ArgumentParser) -> dict:
    """The subcommands of parser ``p``: name -> help."""
    sub = p._subparsers._group_actions[0]
    return {a.dest: a.help for a in sub._choices_actions}


def test_the_command_table_matches_what_each_module_registers():
    """cli.COMMANDS (the stubs ./run.sh --help lists without importing the modules) names
    exactly the commands, with the same help, that each module's register() adds."""
    assert list(cli.COMMANDS) == cli.COMMAND_MODULES
    for name in cli.COMMAND_MODULES:
        p = argparse.ArgumentParser()
        sub = p.add_subparsers()
        importlib.import_module(name).register(sub)
        assert _choices(p) == cli.COMMANDS[name], name


def test_the_lazy_parser_lists_every_command_as_the_complete_one():
    full = _choices(cli.parser())
    assert _choices(cli.parser(None)) == full
    for cmd in ("simulate", "sweep", "fig6", "view", "crowd-study"):
        assert _choices(cli.parser(cmd)) == full, cmd
    assert list(full)[:3] == ["simulate", "params", "test"] and len(full) == 3 + sum(map(len, cli.COMMANDS.values()))


def test_a_command_imports_only_its_own_module():
    code = ("import sys; from evac import cli; cli.parser(sys.argv[1]); "
            "print(sorted(m for m in cli.COMMAND_MODULES if m in sys.modules))")
    for cmd, want in (("simulate", []), ("params", []), ("fig6", ["evac.workflows.sweep.command"]),
                      ("bench", ["evac.workflows.bench"])):
        p = subprocess.run([sys.executable, "-c", code, cmd], capture_output=True, text=True, cwd=ROOT, env=ENV)
        assert p.returncode == 0, p.stderr
        assert json.loads(p.stdout.replace("'", '"')) == want, cmd


def test_help_of_a_command_is_its_own_parser():
    """./run.sh CMD --help: the command's real options, not a stub's."""
    p = subprocess.run([sys.executable, "-m", "evac", "fig6", "--help"], capture_output=True, text=True,
                       cwd=ROOT, env=ENV)
    assert p.returncode == 0 and "--out" in p.stdout, p.stdout
    p = subprocess.run([sys.executable, "-m", "evac", "--help"], capture_output=True, text=True, cwd=ROOT, env=ENV)
    assert p.returncode == 0
    listed = re.findall(r"^ {4}(\S+)", p.stdout, re.M)
    assert listed == list(_choices(cli.parser())), listed


@pytest.mark.parametrize("command", [None, "simulate", "table2"])
def test_a_missing_command_module_is_an_error_with_the_lazy_parser(monkeypatch, command):
    """A module of the table that is not there stops even ./run.sh --help and a command of
    another module, naming the module (the complete parser: tests/test_cli.py)."""
    monkeypatch.setattr(cli, "COMMAND_MODULES", cli.COMMAND_MODULES + ["evac.workflows.no_such_command"])
    monkeypatch.setitem(cli.COMMANDS, "evac.workflows.no_such_command", {"nope": "not there"})
    with pytest.raises(ModuleNotFoundError, match="evac.workflows.no_such_command"):
        cli.parser(command)


def test_run_sh_package_check_finds_modules_without_importing_them():
    """run.sh's have_all looks the packages up (importlib.util.find_spec): the check of a
    missing one still fails, and the check imports none of them."""
    text = open(RUN_SH).read()
    start = text.index("\n", text.index("<<'PYEOF'")) + 1
    check = text[start:text.index("\nPYEOF", start)]
    assert "find_spec" in check and "import numpy" not in check
    probe = check.replace('"xdist")', '"xdist", "no_such_package_here")')
    env = {**ENV, "EVAC_NEED_YADE": "0"}
    p = subprocess.run([sys.executable, "-s", "-c", probe], capture_output=True, text=True, env=env)
    assert p.returncode != 0 and "no_such_package_here" in p.stderr
    listed = check + "\nimport sys; print(sorted(m for m in ('numpy', 'pandas', 'scipy', 'numba') if m in sys.modules))"
    p = subprocess.run([sys.executable, "-s", "-c", listed], capture_output=True, text=True, env=env)
    assert p.returncode == 0 and p.stdout.strip() == "[]", p.stderr


@pytest.mark.yade
def test_yade_starts_without_importing_ipython():
    """YADE's runtime reads IPython's version only: it gets the installed one from the
    placeholder, and a later ``import IPython`` gets the real module."""
    code = ("import sys; from evac.engine import yade_bridge; yade_bridge.load(); import yade.runtime as r; "
            "was = 'IPython' in sys.modules; import IPython; v = IPython.__version__.split('.'); "
            "print(was, r.ipython_version == int(v[0]) * 100 + int(v[1]), hasattr(IPython, 'get_ipython'))")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT,
                       env={**os.environ, "PYTHONPATH": ROOT + ":/usr/lib/python3/dist-packages"}, timeout=120)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["False", "True", "True"]


def test_signs_csv_from_the_table_equals_the_frame(tmp_path):
    """SignSystem.events_table gives signs.csv the bytes events_frame gives (empty cells
    for the exits another sign watches, ints, float times)."""
    s1 = Sign("S", Rect(5.25, 7.75, 0.0, 3.0),
              (Route("1", Rect(5.25, 7.75, 3, 6.5)), Route("2", Rect(5.25, 7.75, -3.5, 0))))
    s2 = Sign("S2", Rect(15.25, 17.75, 0.0, 3.0),
              (Route("3", Rect(15.25, 17.75, 3, 6.5)), Route("4", Rect(15.25, 17.75, -3.5, 0))))
    ss = SignSystem((s1, s2), ["1", "2", "3", "4"], "B", 1.0, "in_arm", 1.0, np.random.default_rng(0), 3)
    alive = np.ones(3, bool)
    for k in range(6):   # all three in an upper arm, then all in a lower one: the displays switch
        xy = np.array([[6.5, 5.0], [16.5, 5.0], [6.5, 4.0]] if k % 2 else [[6.5, -2.0], [16.5, -2.0], [6.5, -1.0]])
        ss.update(0.1 * k, xy, alive, np.full((3, 4), 5.0))
    frame = ss.events_frame()
    assert len(frame) >= 4 and frame["count_3"].isna().any() and frame["count_1"].max() >= 2, frame
    recorder.write_csv(str(tmp_path / "frame.csv"), list(frame.columns), frame.itertuples(index=False, name=None))
    cols, rows = ss.events_table()
    recorder.write_csv(str(tmp_path / "table.csv"), cols, rows)
    assert (tmp_path / "frame.csv").read_bytes() == (tmp_path / "table.csv").read_bytes()


def test_numba_version_is_read_without_importing_numba():
    """compiled.version() (run.json's numba, the stamp's key) is numba.__version__, read
    from the installed distribution: a first run on the numpy reference never imports numba."""
    code = ("import sys; from evac.model import compiled; v = compiled.version(); was = 'numba' in sys.modules; "
            "import numba; print(was, v == numba.__version__)")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, env=ENV)
    assert p.returncode == 0, p.stderr
    assert p.stdout.split() == ["False", "True"]
