"""Validation tests (docs/validation.md): the checks of postprocess/validation.py
fail on their criteria, and ./run.sh validate runs RiMEA 1, RiMEA 6 and NIST 2.1 and
passes them (the cheap ones, in the default suite)."""
import json
import os
import subprocess

import pandas as pd
import pytest

from conftest import RUN_SH
from evac.run import rundir
from postprocess import validation as V

CHEAP = "rimea01,rimea04,rimea06,nist2_1,nist4_1,flow_width"   # the tests the default suite runs (--quick)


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


def fake_flow_runs(root, flows_by_width, n=100):
    """Runs whose evacuees leave at a steady flow f (1/s): {width: [run dir]}."""
    import numpy as np
    return {w: [fake_run(root / f"w{w}", list(np.arange(n) / f + 5.0))] for w, f in flows_by_width.items()}


def test_flow_width_criterion(tmp_path):
    ok = V.check_flow_width(fake_flow_runs(tmp_path / "a", {0.9: 1.6, 1.3: 2.3, 1.8: 3.2, 2.4: 4.3}))
    assert ok.passed is True, ok
    high = V.check_flow_width(fake_flow_runs(tmp_path / "b", {0.9: 2.0, 1.3: 2.9, 1.8: 4.0, 2.4: 5.3}))
    assert high.passed is False and "outside 1.6-2" in high.note      # 2.2 /(m s): above the band
    flat = V.check_flow_width(fake_flow_runs(tmp_path / "c", {0.9: 1.6, 1.3: 2.6, 1.8: 2.0, 2.4: 4.3}))
    assert flat.passed is False and "not about linear" in flat.note   # falls from 1.3 to 1.8 m


def test_closed_exit_criterion(tmp_path):
    def run(path, exits, times, close_at=2.0):
        d = fake_run(path, times)
        pd.DataFrame({"agent": range(len(times)), "exit": exits, "t_exit": times}).to_csv(
            os.path.join(d, "agents.csv"), index=False)
        pd.DataFrame({"t": [close_at], "event": ["close_exit"], "target": ["west"]}).to_csv(
            os.path.join(d, "events.csv"), index=False)
        return d
    assert V.check_closed_exit_unused([run(tmp_path / "a", ["west", "east"], [1.5, 9.0])]).passed is True
    assert V.check_closed_exit_unused([run(tmp_path / "b", ["west", "east"], [2.5, 9.0])]).passed is False


@pytest.mark.slow   # over 25 s (./run.sh test --all runs it)
@pytest.mark.yade
def test_validate_runs_the_cheap_tests(tmp_path):
    """--quick on the cheap tests (CHEAP): RiMEA 1 and 6, NIST 2.1 and 4.1 pass; RiMEA 4 (three of its variants) is
    documented, with its figure; the flow-width test (two widths, one seed) fails on the
    measured band (the model's specific flow is above it, docs/validation.md) and the
    command says so by its exit code."""
    doc, runs = tmp_path / "validation.md", tmp_path / "runs"
    p = subprocess.run([str(RUN_SH), "validate", "--quick", "--only", CHEAP, "--doc", str(doc), "--runs", str(runs),
                        "--figures", str(tmp_path / "figures")],
                       capture_output=True, text=True)
    assert p.returncode == 1, p.stderr
    text = doc.read_text()
    for title in ("RiMEA 1", "RiMEA 6", "NIST 2.1", "NIST 4.1"):
        row = next(line for line in text.splitlines() if line.startswith(f"| {title} |"))
        assert "| pass | `./run.sh validate --only " in row, row
    row = next(line for line in text.splitlines() if line.startswith("| Flow against width |"))
    assert "**fail**" in row and "0.9 m:" in row and "1.8 m:" in row and "1.3 m:" not in row
    row = next(line for line in text.splitlines() if line.startswith("| RiMEA 4 |"))
    assert row.rstrip().endswith("| documented | `./run.sh validate --only rimea04` |"), row
    assert "steady densities" in row, row
    assert "- **RiMEA 4** (documented): RiMEA 4 has no numeric criterion" in text      # its note
    assert "- **Flow against width** (fail): the specific flow is outside" in text
    for png in ("rimea04.png", "flow_width.png"):
        assert (tmp_path / "figures" / png).stat().st_size > 10_000
    # RiMEA 6: a recorded centre moved outside the corridor makes the check fail
    tr = os.path.join(runs, "rimea06.s01", "trajectories.csv")
    df = pd.read_csv(tr)
    df.loc[0, "y"] = -0.1
    df.to_csv(tr, index=False)
    meta_path = os.path.join(runs, "rimea06.s01", "run.json")   # the edit made on purpose, recorded
    meta = json.loads(open(meta_path).read())
    meta["files"]["trajectories.csv"] = rundir.file_entry(tr)
    open(meta_path, "w").write(json.dumps(meta))
    assert V.check_rimea06([os.path.join(runs, "rimea06.s01")]).passed is False


@pytest.mark.yade
def test_validate_refuses_an_unknown_test(tmp_path):
    p = subprocess.run([str(RUN_SH), "validate", "--only", "rimea99", "--runs", str(tmp_path / "r")],
                       capture_output=True, text=True)
    assert p.returncode == 2 and "--only: unknown test rimea99" in p.stderr
    assert not (tmp_path / "r").exists()


def test_steady_flow_closed_form():
    """postprocess/flows.py: n passings at a steady 2.5 /s give 2.5 /s whatever their order;
    the 10 % at each end are left out (a start-up gap there does not count)."""
    import numpy as np
    from postprocess.flows import steady_flow
    t = np.arange(101) / 2.5 + 3.0
    assert steady_flow(t[::-1]) == pytest.approx(2.5)
    t2 = t.copy()
    t2[:5] -= 10.0                       # the first 5 of 101 much earlier: below the 10th percentile
    assert steady_flow(t2) == pytest.approx(2.5)
    assert np.isnan(steady_flow([4.0])) and np.isnan(steady_flow([4.0, 4.0]))


def fake_completed(path, completion, status="completed", v0=None, reason=""):
    """A run directory with run.json (status, completion time, the model's v0 range) and
    agents.csv (free speeds v0)."""
    v0 = [1.0] if v0 is None else v0
    d = fake_run(path, [completion] * len(v0), status)
    pd.DataFrame({"agent": range(len(v0)), "v0": v0, "t_exit": [completion] * len(v0)}).to_csv(
        os.path.join(d, "agents.csv"), index=False)
    with open(os.path.join(d, "run.json"), "w") as f:
        json.dump({"status": status, "completion_time": completion, "reason": reason,
                   "model": {"v0_min": 0.8, "v0_max": 1.8}, "guards": {"max_speed": 5.1}}, f)
    return d


def test_rimea09_criterion(tmp_path):
    """RiMEA 9: the ratio of mean completion times (two exits / four) must be 1.6-2.4;
    a run that did not complete fails the test, and under the printed c'_u the note says why."""
    def runs(tag, four, two, status="completed", reason=""):
        return {"four": [fake_completed(tmp_path / f"{tag}f{i}", t) for i, t in enumerate(four)],
                "two": [fake_completed(tmp_path / f"{tag}t{i}", t, status, reason=reason) for i, t in enumerate(two)]}
    ok = V.check_rimea09(runs("a", [140.0, 150.0], [270.0, 290.0]))
    assert ok.passed is True and "ratio 1.93" in ok.value, ok
    assert V.check_rimea09(runs("b", [140.0, 150.0], [200.0, 220.0])).passed is False   # ratio 1.45
    assert V.check_rimea09(runs("c", [100.0], [250.0])).passed is False                 # ratio 2.5
    stopped = V.check_rimea09_printed(runs("d", [140.0], [7.4], status="failed", reason="guard: two evacuees overlap"))
    assert stopped.passed is False and "c'_u = 339" in stopped.note and "5.1 m/s" in stopped.note


def test_rimea07_free_speeds(tmp_path):
    """RiMEA 7: uniform free speeds in [0.8, 1.8] are documented (the paper's draw, not
    RiMEA's age-dependent one); speeds outside the range, or not uniform, fail."""
    import numpy as np
    rng = np.random.default_rng(3)
    good = V.check_rimea07({"four": [fake_completed(tmp_path / "a", 100.0, v0=list(rng.uniform(0.8, 1.8, 2000)))]})
    assert good.passed is None and "KS p" in good.value, good
    skewed = V.check_rimea07({"four": [fake_completed(tmp_path / "b", 100.0, v0=list(0.8 + rng.beta(4, 1, 2000)))]})
    assert skewed.passed is False
    v0 = [0.7] + list(rng.uniform(0.8, 1.8, 99))
    outside = V.check_rimea07({"four": [fake_completed(tmp_path / "c", 100.0, v0=v0)]})
    assert outside.passed is False
