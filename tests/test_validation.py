"""Validation tests (issue 14, docs/validation.md): the checks of postprocess/validation.py
fail on their criteria, and ./run.sh validate runs RiMEA 1, RiMEA 6 and NIST 2.1 and
passes them (the cheap ones, in the default suite)."""
import json
import os
import subprocess

import pandas as pd
import pytest

from conftest import RUN_SH
from postprocess import validation as V


def fake_run(path, t_exit, status="completed"):
    os.makedirs(path, exist_ok=True)
    pd.DataFrame({"agent": range(len(t_exit)), "t_exit": t_exit}).to_csv(os.path.join(path, "agents.csv"), index=False)
    with open(os.path.join(path, "run.json"), "w") as f:
        json.dump({"status": status}, f)
    return str(path)


@pytest.mark.parametrize("t, ok", [(30.3, True), (26.0, True), (34.0, True), (25.9, False), (34.2, False)])
def test_rimea01_criterion(tmp_path, t, ok):
    assert V.check_rimea01([fake_run(tmp_path / "r", [t])]).passed is ok


@pytest.mark.parametrize("t, ok", [(40.17, True), (39.0, True), (41.2, False), (38.5, False)])
def test_nist2_1_criterion(tmp_path, t, ok):
    assert V.check_nist2_1([fake_run(tmp_path / "r", [t])]).passed is ok


def test_travel_time_fails_when_someone_is_still_inside(tmp_path):
    assert V.check_rimea01([fake_run(tmp_path / "r", [float("nan")], status="timeout")]).passed is False


def test_validate_runs_and_passes_the_cheap_tests(tmp_path):
    doc, runs = tmp_path / "validation.md", tmp_path / "runs"
    p = subprocess.run([str(RUN_SH), "validate", "--quick", "--doc", str(doc), "--runs", str(runs)],
                       capture_output=True, text=True)
    assert p.returncode == 0, p.stderr
    text = doc.read_text()
    for title in ("RiMEA 1", "RiMEA 6", "NIST 2.1"):
        row = next(line for line in text.splitlines() if line.startswith(f"| {title} |"))
        assert row.rstrip().endswith("| pass |"), row
    # RiMEA 6: a recorded centre moved outside the corridor makes the check fail
    tr = os.path.join(runs, "rimea06.s01", "trajectories.csv")
    df = pd.read_csv(tr)
    df.loc[0, "y"] = -0.1
    df.to_csv(tr, index=False)
    assert V.check_rimea06([os.path.join(runs, "rimea06.s01")]).passed is False


def test_validate_refuses_an_unknown_test(tmp_path):
    p = subprocess.run([str(RUN_SH), "validate", "--only", "rimea99", "--runs", str(tmp_path / "r")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "--only: unknown test rimea99" in p.stderr
    assert not (tmp_path / "r").exists()
