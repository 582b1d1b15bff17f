"""The command line: bad input gives a clear error (exit 2) before any work; simulate writes a run."""
import json
import os
import subprocess
import sys

import pytest

from evac.cli import main
from evac.model.strategies import CHOICE_RULES, POLICIES

from conftest import CROSSROAD, ROOT

POLICY_NAMES = ", ".join(POLICIES.names())   # every registered policy, in registration order


@pytest.mark.parametrize("argv, needle", [
    (["--set", "no_such_key=1"], "unknown parameter 'no_such_key'"),
    (["--set", "friction_coefficient=abc"], "'friction_coefficient' needs a float"),
    (["--set", "radius=-0.2"], "'radius' must be > 0"),
    (["--set", "friction_coefficient"], "write KEY=VALUE"),
    (["--dt", "0.1"], "--dt <="),
    (["--policy", "Z"], f"'policy' must be one of {POLICY_NAMES}; got 'Z'"),
    (["--set", "policy=Z"], f"'policy' must be one of {POLICY_NAMES}; got 'Z'"),
    (["--set", "pseudo_overlap=sideways"], "'pseudo_overlap' must be one of body, pseudo_pseudo, gap; got 'sideways'"),
    (["--set", "pseudo_overlap=zzz"], "'pseudo_overlap' must be one of body, pseudo_pseudo, gap; got 'zzz'"),
    (["--set", "count=zzz"], "'count' must be one of in_arm, route, assigned; got 'zzz'"),
    (["--set", "thrust=zzz"], "'thrust' must be one of velocity_gap, along_heading; got 'zzz'"),
    (["--set", "choice=zzz"], f"'choice' must be one of {', '.join(CHOICE_RULES.names())}; got 'zzz'"),
    (["--set", "guards.mode=zzz"], "'guards.mode' must be one of full, finite; got 'zzz'"),
    (["--set", "guards.clock=wall"], "'guards.clock' must be one of perf_counter, process_time"),
    (["--set", "guards.record=maybe"], "'guards.record' needs a bool"),
    (["--set", "guards.nope=1"], "unknown parameter 'guards.nope'"),
    (["--set", "guards.overlap_limit=-1"], "'guards.overlap_limit' must be > 0"),
])
def test_bad_parameters_exit_2_with_the_fix(tmp_path, capsys, argv, needle):
    out = tmp_path / "run"
    rc = main(["simulate", CROSSROAD, "--out", str(out), *argv])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.startswith("error: ")
    assert not out.exists()                      # refused before any work


@pytest.mark.parametrize("key, value, needle", [
    ("count", '"zzz"', "'count' must be one of in_arm, route, assigned; got 'zzz'"),
    ("thrust", '"zzz"', "'thrust' must be one of velocity_gap, along_heading; got 'zzz'"),
    ("pseudo_overlap", '"zzz"', "'pseudo_overlap' must be one of body, pseudo_pseudo, gap; got 'zzz'"),
])
def test_unknown_strategy_in_a_scene_model_table(tmp_path, capsys, key, value, needle):
    scene = tmp_path / "bad.toml"
    scene.write_text(open(CROSSROAD).read() + f"\n[model]\n{key} = {value}\n")
    out = tmp_path / "run"
    rc = main(["simulate", str(scene), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err, err
    assert not out.exists()


@pytest.mark.yade
def test_run_sh_refuses_an_unknown_policy_before_any_work(tmp_path):
    out = tmp_path / "x"
    p = subprocess.run([os.path.join(ROOT, "run.sh"), "simulate", CROSSROAD, "--out", str(out),
                        "--policy", "Z"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2 and not out.exists()
    assert f"'policy' must be one of {POLICY_NAMES}; got 'Z'" in p.stderr


def test_guards_set_on_the_command_line_reach_the_run_parameters():
    from types import SimpleNamespace
    from evac.cli import build_run
    args = SimpleNamespace(set=["guards.record=true", "guards.speed_cap_factor=3", "count=route"],
                           policy="B", threshold=None, seed=None, dt=None, t_max=None)
    scene, run = build_run(CROSSROAD, args)
    assert run.guards.record is True and run.guards.speed_cap_factor == 3.0
    assert run.guards.mode == "full" and run.policy == "B" and scene.model.count == "route"


def test_params_lists_units_help_and_known_names(capsys):
    assert main(["params"]) == 0
    out = capsys.readouterr().out
    lines = {ln.split()[0]: ln for ln in out.splitlines() if ln.startswith("  ") and ln.split()}
    assert "m" in lines["radius"].split() and "disc radius r" in lines["radius"]
    assert "0.215" in lines["radius"]
    assert "N s/m" in lines["cn"] and "evacuees" in lines["threshold"].split()
    from evac.model.registry import REGISTRIES
    names = [repr(n) for reg in REGISTRIES for n in reg.names()]
    assert {"'A'", "'B'", "'in_arm'", "'velocity_gap'", "'body'", "'nearest'"} <= set(names)
    for name in names:
        assert name in lines, name                              # each known name on a line of its own
    assert "static sign" in lines["'A'"] and "adaptive sign" in lines["'B'"]
    assert "guards.speed_cap_factor" in lines and "m/s" in lines["guards.speed_cap_min"].split()
    assert "'perf_counter', 'process_time'" in out


def test_params_lists_a_registered_policy(capsys):
    from evac.model.strategies import POLICIES, SignPolicy

    @POLICIES.register
    class Toy(SignPolicy):
        """Toy policy of the test."""
        name = "toy_cli"
    try:
        assert main(["params"]) == 0
    finally:
        POLICIES.unregister("toy_cli")
    assert "Toy policy of the test." in capsys.readouterr().out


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


def test_a_missing_command_module_is_an_error(monkeypatch):
    """Every module of COMMAND_MODULES must be there: a missing one stops the parser with
    its name instead of silently dropping its subcommands."""
    from evac import cli
    every = {a for p in (cli.parser(),) for a in p._subparsers._group_actions[0].choices}
    assert {"simulate", "sweep", "study", "compare", "validate", "crowd-study"} <= every
    monkeypatch.setattr(cli, "COMMAND_MODULES", cli.COMMAND_MODULES + ["evac.workflows.no_such_command"])
    with pytest.raises(ModuleNotFoundError, match="evac.workflows.no_such_command"):
        cli.parser()
