"""Parallel runs: resume, failures reported, mixed YADE builds in separate processes."""
import dataclasses
import os

import pytest

from evac.model.params import RunParams
from evac.workflows.trials import Job, run_jobs

pytest.importorskip("evac.engine.yade_bridge")
pytestmark = pytest.mark.yade
LSHAPE = os.path.join(os.path.dirname(__file__), "scenes", "lshape.toml")


def test_resume_failure_and_mixed_precisions(tmp_path, capsys):
    run = RunParams(seed=1, t_max=2.0)
    jobs = [Job("d1", LSHAPE, run, str(tmp_path / "d1")),
            Job("d2", LSHAPE, dataclasses.replace(run, seed=2), str(tmp_path / "d2")),
            Job("ld", LSHAPE, run, str(tmp_path / "ld"), precision="longdouble"),
            Job("bad", LSHAPE, run, str(tmp_path / "bad"), model_overrides={"radius": -1.0})]
    res = {r["name"]: r for r in run_jobs(jobs, workers=2, label="t")}
    assert [res[n]["status"] for n in ("d1", "d2", "ld")] == ["timeout"] * 3
    assert res["bad"]["status"] == "failed" and "radius" in res["bad"]["reason"]
    assert (tmp_path / "bad" / "error.txt").exists()
    assert "FAILED bad" in capsys.readouterr().err
    import json
    assert json.load(open(tmp_path / "ld" / "run.json"))["precision"] == "longdouble"
    # a second call redoes only the failed job
    res2 = {r["name"]: r for r in run_jobs(jobs, workers=2, label="t")}
    assert all(res2[n].get("skipped") for n in ("d1", "d2", "ld"))
    assert res2["bad"]["status"] == "failed" and not res2["bad"].get("skipped")
