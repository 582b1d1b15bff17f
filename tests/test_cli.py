"""The command line: bad input gives a clear error (exit 2) before any work; simulate writes a run."""
import json
import os
import subprocess
import sys

import pytest

from evac.cli import main

ROOT = os.path.dirname(os.path.dirname(__file__))
CROSSROAD = os.path.join(ROOT, "scenes", "crossroad.toml")


@pytest.mark.parametrize("argv, needle", [
    (["--set", "no_such_key=1"], "unknown parameter 'no_such_key'"),
    (["--set", "friction_coefficient=abc"], "'friction_coefficient' needs a float"),
    (["--set", "radius=-0.2"], "'radius' must be > 0"),
    (["--set", "friction_coefficient"], "write KEY=VALUE"),
    (["--dt", "0.1"], "--dt <="),
    (["--policy", "C"], "'policy' must be one of A, B"),
    (["--set", "pseudo_overlap=sideways"], "'pseudo_overlap' must be one of"),
])
def test_bad_parameters_exit_2_with_the_fix(tmp_path, capsys, argv, needle):
    out = tmp_path / "run"
    rc = main(["simulate", CROSSROAD, "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.startswith("error: ")
    assert not out.exists()                      # refused before any work


def test_missing_scene_file(tmp_path, capsys):
    rc = main(["simulate", str(tmp_path / "nope.toml"), "--out", str(tmp_path / "r")])
    err = capsys.readouterr().err
    assert rc == 2 and "nope.toml" in err


@pytest.mark.yade
def test_run_sh_simulate_writes_a_run_directory(tmp_path):
    out = tmp_path / "run"
    p = subprocess.run([os.path.join(ROOT, "run.sh"), "simulate", os.path.join(ROOT, "tests", "scenes", "lshape.toml"),
                        "--out", str(out), "--seed", "4", "--trajectories", "0.5"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "status completed, 10/10 out" in p.stdout
    meta = json.loads((out / "run.json").read_text())
    assert meta["seed"] == 4 and meta["status"] == "completed" and meta["precision"] == "double"
    for name in ("agents.csv", "exits.csv", "trajectories.csv"):
        assert (out / name).exists()
    assert not (out / "signs.csv").exists()      # a scene without signs models no signs


def test_help_lists_subcommands():
    p = subprocess.run([sys.executable, "-m", "evac", "--help"], capture_output=True, text=True,
                       cwd=ROOT, env={**os.environ, "PYTHONPATH": ROOT})
    assert p.returncode == 0 and "simulate" in p.stdout
