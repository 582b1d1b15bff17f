"""The run-directory module (evac/run/rundir.py): statuses, finding and reading runs, the
scene of a run (Scene.from_dict, the inverse of Scene.to_dict)."""
import glob
import json
import math
import os

import numpy as np
import pandas as pd
import pytest

from conftest import CORRIDOR, CROSSROAD, ROOT, SCENES, TSCENES, write_run
from evac import columns as C
from evac.model.scene import Scene, SceneError, load_scene
from evac.run import recorder, rundir

ALL_SCENES = sorted(glob.glob(os.path.join(SCENES, "**", "*.toml"), recursive=True)
                    + glob.glob(os.path.join(TSCENES, "*.toml")))


# ------------------------------------------------------------------ statuses, files
def test_statuses_and_file_names():
    assert rundir.OK_STATUSES == ("completed", "timeout")
    assert rundir.STATUSES == ("completed", "timeout", "failed", "interrupted")
    assert (rundir.COMPLETED, rundir.TIMEOUT, rundir.FAILED) == ("completed", "timeout", "failed")
    assert rundir.is_ok({"status": "timeout"}) and not rundir.is_ok({"status": "failed"})
    assert not rundir.is_ok(None) and not rundir.is_ok({})
    assert (rundir.RUN_JSON, rundir.AGENTS_CSV, rundir.EXITS_CSV) == (C.RUN_JSON, C.AGENTS_CSV,
                                                                      C.EXITS_CSV)
    assert (rundir.SIGNS_CSV, rundir.TRAJECTORIES_CSV) == ("signs.csv", "trajectories.csv")


def test_find_runs_any_status_sorted_and_with_the_files_asked_for(tmp_path):
    ex = "exit,evacuated,completion_time\n1,3,4.5\n"
    write_run(tmp_path / "b" / "seed02", {"status": "completed"}, exits=ex)
    write_run(tmp_path / "a", {"status": "failed"})
    write_run(tmp_path / "b" / "seed01", {"status": "timeout"}, exits=ex)
    (tmp_path / "c").mkdir()                                   # no run.json: not a run
    (tmp_path / "c" / rundir.AGENTS_CSV).write_text("agent\n0\n")
    assert rundir.find_runs(tmp_path) == [tmp_path / "a", tmp_path / "b" / "seed01",
                                          tmp_path / "b" / "seed02"]
    assert rundir.find_runs(tmp_path, need=(rundir.EXITS_CSV,)) == [
        tmp_path / "b" / "seed01", tmp_path / "b" / "seed02"]
    assert rundir.find_runs(tmp_path / "a") == [tmp_path / "a"]          # root is a run
    assert rundir.find_runs(tmp_path / "a", need=(rundir.EXITS_CSV,)) == []
    assert rundir.find_runs(tmp_path / "c") == []
    assert [rundir.is_complete(d) for d in rundir.find_runs(tmp_path)] == [False, True, True]


# ------------------------------------------------------------------ reading a run
def _recorded_run(d):
    """A run directory written by the recorder itself (what simulate writes)."""
    exit_idx = np.array([1, -1, 0])
    recorder.write_run(
        str(d), exit_names=["1", "2"], xy0=np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]]),
        v0=np.array([1.2, 1.3, 1.4]), exit_idx=exit_idx, t_exit=np.array([7.5, np.nan, 9.25]),
        xy_end=np.array([[0.0, 0.0], [3.5, 4.5], [0.0, 0.0]]),
        agent_extra={C.FIRST_SIGN: ["left", "", "left"], C.REDIRECTED: [1, "", 0]},
        sign_events=pd.DataFrame({C.T: [0.0, 2.5], C.SIGN: ["left", "left"],
                                  C.DISPLAY: ["both", "2"], "count_1": [0, 17]}),
        meta={"status": "timeout", "policy": "B", "seed": 4})
    return d


def test_read_run_types_the_columns_and_reads_each_table_once(tmp_path):
    r = rundir.read_run(_recorded_run(tmp_path / "r"))
    assert r.status == "timeout" and r.ok and r.meta["seed"] == 4
    a = r.agents
    assert list(a[C.EXIT]) == ["2", "", "1"]                    # text, "" for not out
    assert a[C.T_EXIT].tolist()[0] == 7.5 and math.isnan(a[C.T_EXIT][1])
    assert a[C.X_END].tolist()[1] == 3.5 and math.isnan(a[C.X_END][0])
    assert list(a[C.FIRST_SIGN]) == ["left", "", "left"]
    assert r.agents is a                                        # read once
    ex = r.exits.set_index(C.EXIT)
    assert ex.loc["1", C.EVACUATED] == 1 and ex.loc["2", C.COMPLETION_TIME] == 7.5
    assert list(r.signs[C.DISPLAY]) == ["both", "2"] and list(r.signs["count_1"]) == [0, 17]
    assert r.has(rundir.SIGNS_CSV) and not r.has(rundir.TRAJECTORIES_CSV)
    with pytest.raises(FileNotFoundError, match="trajectories.csv"):
        r.trajectories
    t = r.table(rundir.AGENTS_CSV, usecols=[C.AGENT, C.EXIT])
    assert list(t.columns) == [C.AGENT, C.EXIT] and list(t[C.EXIT]) == ["2", "", "1"]


def test_read_run_needs_a_run_json(tmp_path):
    with pytest.raises(FileNotFoundError, match="run.json"):
        rundir.read_run(tmp_path)
    (tmp_path / rundir.RUN_JSON).write_text("{not json")
    assert rundir.read_run_json(tmp_path) is None
    with pytest.raises(FileNotFoundError):
        rundir.read_run(tmp_path)


# ------------------------------------------------------------------ the scene of a run
@pytest.mark.parametrize("path", ALL_SCENES, ids=lambda p: os.path.relpath(p, ROOT))
def test_scene_from_dict_is_the_inverse_of_to_dict(path, tmp_path):
    scene = load_scene(path)
    recorder.write_json(str(tmp_path / "run.json"), recorder.clean_json(
        {"scene_data": scene.to_dict()}))                       # as run.json holds it
    data = json.loads((tmp_path / "run.json").read_text())["scene_data"]
    back = Scene.from_dict(data)
    assert back == scene
    assert back.to_dict() == scene.to_dict() and back.walls() == scene.walls()
    assert back.walkable_area == scene.walkable_area


def test_every_scene_is_round_tripped():
    names = {os.path.relpath(p, ROOT) for p in ALL_SCENES}
    assert {"scenes/corridor.toml", "scenes/study/dense_room.toml",
            "tests/scenes/lshape.toml"} <= names and len(names) >= 10


def test_scene_from_dict_checks_like_the_loader():
    d = load_scene(CORRIDOR).to_dict()
    where = "runs/x/run.json: scene_data"

    def broken(**change):
        b = json.loads(json.dumps(d))
        for k, v in change.items():
            b[k] = v
        return b
    with pytest.raises(SceneError, match=r"^runs/x/run.json: scene_data: colour: unknown key"):
        Scene.from_dict(broken(colour="red"), where=where)
    with pytest.raises(SceneError, match=r"radius' must be > 0"):
        Scene.from_dict(broken(model={**d["model"], "radius": -1.0}))
    with pytest.raises(SceneError, match=r"exits\[0\].at: .* not on the boundary"):
        Scene.from_dict(broken(exits=[{**d["exits"][0], "at": [4.0, 3.2]}] + d["exits"][1:]))
    with pytest.raises(SceneError, match=r"exits\[1\].normal: .* not the outward normal"):
        Scene.from_dict(broken(exits=[d["exits"][0], {**d["exits"][1], "normal": [0.0, 1.0]}]
                               + d["exits"][2:]))
    with pytest.raises(SceneError, match="passages: missing required"):
        Scene.from_dict({k: v for k, v in d.items() if k != "passages"})
    with pytest.raises(SceneError, match="must be a table"):
        Scene.from_dict([1, 2])
    # the derived values may be left out; the scene's path is kept as given
    lean = broken(path="/elsewhere/corridor.toml")
    del lean["walkable_area"]
    for e in lean["exits"]:
        del e["normal"]
    s = Scene.from_dict(lean)
    assert s.path == "/elsewhere/corridor.toml" and s.exits == load_scene(CORRIDOR).exits


def test_scene_of_a_run_from_its_data_else_its_file(tmp_path):
    scene = load_scene(CROSSROAD)
    d = write_run(tmp_path / "a", {"scene_path": "/no/such.toml", "scene_data": scene.to_dict()})
    assert rundir.scene_of(d) == scene                          # no file needed
    assert rundir.read_run(d).scene == scene
    # an unusable scene_data: the scene file, as given, in the run directory, or the repository
    bad = {**scene.to_dict(), "count": 0}
    d = write_run(tmp_path / "b", {"scene_path": "scenes/crossroad.toml", "scene_data": bad})
    assert rundir.scene_of(d).exits == scene.exits
    (tmp_path / "b" / "here.toml").write_text(open(CROSSROAD).read())
    assert rundir.scene_of(d, {"scene_path": "here.toml"}).path == str(tmp_path / "b" / "here.toml")
    with pytest.raises(SceneError, match="population.count: must be >= 1"):
        rundir.scene_of(d, {"scene_data": bad})
    with pytest.raises(FileNotFoundError, match="no/such.toml"):
        rundir.scene_of(d, {"scene_path": "no/such.toml"})
    with pytest.raises(ValueError, match="neither"):
        rundir.scene_of(d, {})
