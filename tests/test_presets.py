"""Movement presets (evac/model/presets.py): the resolution order defaults < preset < the
scene's [model] keys < --set, the refusals (unknown preset, bad preset file), the paper
preset byte-identical to no preset, run.json's fields and where the workflows put another
preset's runs."""
from __future__ import annotations

import filecmp
import json
import os

import pytest

from conftest import ROOT, SMALL, TSCENES
from evac.cli import main
from evac.model import params, presets
from evac.model.params import ModelParams, ParameterError
from evac.model.scene import Scene, SceneError, load_scene

STRAIGHT = os.path.join(TSCENES, "straight.toml")


@pytest.fixture
def preset_dir(tmp_path, monkeypatch):
    """A presets folder of the test's own: paper (empty), soft (pseudo_cn, v0_max), and
    whatever the test writes with ``write(name, text)``."""
    d = tmp_path / "presets"
    d.mkdir()
    (d / "paper.toml").write_text("# the defaults\n")
    (d / "soft.toml").write_text("pseudo_cn = 339.0   # N s/m\nv0_max = 1.5\nfriction_coefficient = 0.3\n")
    monkeypatch.setattr(params, "PRESET_DIR", d)

    def write(name, text):
        (d / f"{name}.toml").write_text(text)
        return str(d / f"{name}.toml")
    return write


def scene_file(tmp_path, model: str) -> str:
    """tests/scenes/straight.toml with ``model`` as its [model] table."""
    text = open(STRAIGHT).read()
    assert "[model]" not in text
    p = tmp_path / "scene.toml"
    p.write_text(text + "\n[model]\n" + model + "\n")
    return str(p)


def test_the_repository_has_the_paper_and_calibrated_presets_and_paper_is_empty():
    assert {"paper", "calibrated"} <= set(presets.preset_names())
    assert presets.preset_overrides("paper") == {}
    assert "Table 1" in open(presets.preset_path("paper")).read()
    assert "preset" in {f.name for f in __import__("dataclasses").fields(ModelParams)}
    assert ModelParams().preset == "paper"
    for name in presets.preset_names():      # every shipped preset passes its checks
        presets.preset_overrides(name)


def test_resolution_order_defaults_preset_scene_set(tmp_path, preset_dir):
    d = ModelParams()
    m = presets.resolve_model({}, {})
    assert m == d and m.preset == "paper"
    m = presets.resolve_model({"preset": "soft"})                         # preset over defaults
    assert (m.pseudo_cn, m.v0_max, m.friction_coefficient, m.preset) == (339.0, 1.5, 0.3, "soft")
    assert m.radius == d.radius
    m = presets.resolve_model({"preset": "soft", "pseudo_cn": 100.0})     # scene key over preset
    assert (m.pseudo_cn, m.v0_max) == (100.0, 1.5)
    m = presets.resolve_model({"preset": "soft", "pseudo_cn": 100.0}, {"pseudo_cn": "7", "v0_max": "1.6"})
    assert (m.pseudo_cn, m.v0_max, m.friction_coefficient) == (7.0, 1.6, 0.3)   # --set over all
    m = presets.resolve_model({"pseudo_cn": 100.0}, {"preset": "soft"})   # --preset: the scene has none
    assert (m.pseudo_cn, m.v0_max, m.preset) == (100.0, 1.5, "soft")
    m = presets.resolve_model({"preset": "soft"}, {"preset": "paper"})    # --preset over the scene's
    assert m == d
    # the same through a scene file and load_scene's overrides
    path = scene_file(tmp_path, 'preset = "soft"\nv0_max = 1.7')
    s = load_scene(path)
    assert (s.model.preset, s.model.pseudo_cn, s.model.v0_max) == ("soft", 339.0, 1.7)
    s = load_scene(path, {"v0_max": "1.2", "friction_coefficient": "0.1"})
    assert (s.model.v0_max, s.model.friction_coefficient, s.model.pseudo_cn) == (1.2, 0.1, 339.0)
    s = load_scene(path, {"preset": "paper"})
    assert s.model == ModelParams(v0_max=1.7)


def test_a_scene_round_trips_through_run_json_with_its_preset(tmp_path, preset_dir):
    s = load_scene(scene_file(tmp_path, 'preset = "soft"\nradius = 0.2'))
    back = Scene.from_dict(json.loads(json.dumps(s.to_dict())))
    assert back.model == s.model and back.model.preset == "soft" and back.model.pseudo_cn == 339.0


def test_an_unknown_preset_is_refused_with_the_known_names(tmp_path, preset_dir):
    with pytest.raises(ParameterError, match=r"unknown movement preset 'fast'; known: paper, soft"):
        presets.resolve_model({}, {"preset": "fast"})
    with pytest.raises(SceneError, match=r"scene.toml: model: 'preset': unknown movement preset 'fast'; "
                                         r"known: paper, soft"):
        load_scene(scene_file(tmp_path, 'preset = "fast"'))
    with pytest.raises(SceneError, match="unknown movement preset 3; known: paper, soft"):
        load_scene(scene_file(tmp_path, "preset = 3"))
    with pytest.raises(ParameterError, match="'preset' must be one of paper, soft; got 'fast'"):
        ModelParams(preset="fast").validate()      # the field's own check (choices)


@pytest.mark.parametrize("argv", [
    ["simulate", SMALL, "--preset", "nope", "--out", "{out}"],
    ["table2", "--preset", "nope", "--out", "{out}", "--trials", "1"],
    ["compare", "--quick", "--preset", "nope", "--runs", "{out}"],
    ["validate", "--quick", "--preset", "nope", "--runs", "{out}"],
    ["bench", "--quick", "--preset", "nope", "--json", "{out}/b.json"],
    ["simulate", SMALL, "--set", "preset=nope", "--out", "{out}"],
])
def test_commands_refuse_an_unknown_preset_before_any_work(tmp_path, capsys, argv):
    out = tmp_path / "runs"
    argv = [a.replace("{out}", str(out)) for a in argv]
    try:
        rc = main(argv)
    except SystemExit as e:      # argparse: the option's check
        rc = e.code
    assert rc == 2
    err = capsys.readouterr().err
    assert "unknown movement preset 'nope'; known: " in err
    assert all(n in err.split("known: ")[1] for n in ("calibrated", "paper"))
    assert not out.exists()


@pytest.mark.parametrize("text, key, why", [
    ("pseudo_cnn = 3.0\n", "pseudo_cnn", "unknown parameter 'pseudo_cnn'"),
    ('pseudo_cn = "soft"\n', "pseudo_cn", "'pseudo_cn' needs a float"),
    ("pseudo_cn = -1.0\n", "pseudo_cn", "'pseudo_cn' must be >= 0"),
    ("v0_min = 2.0\n", "v0_min", "'v0_min' needs 0 < v0_min <= v0_max"),
    ("[pseudo]\nkn = 1.0\n", "pseudo", "'pseudo' is a table"),
    ('preset = "soft"\n', "preset", "'preset' cannot be set inside a preset file"),
    ("pseudo_cn = \n", "", "TOML syntax error"),
])
def test_a_bad_preset_file_is_refused_naming_the_file_and_the_key(tmp_path, preset_dir, text, key, why):
    path = preset_dir("broken", text)
    with pytest.raises(ParameterError) as e:
        presets.preset_overrides("broken")
    assert str(e.value).startswith(path) and why in str(e.value)
    with pytest.raises(SceneError) as e:          # and so is a scene asking for it
        load_scene(scene_file(tmp_path, 'preset = "broken"'))
    assert path in str(e.value) and why in str(e.value)
    presets.preset_overrides("soft")               # the others are still fine


def test_params_lists_the_presets_and_what_each_sets(capsys, preset_dir):
    assert main(["params"]) == 0
    out = capsys.readouterr().out.split("[presets]")[1]
    lines = {ln.split()[0]: ln for ln in out.splitlines()[1:] if ln.strip()}
    assert "sets nothing" in lines["paper"]
    assert "pseudo_cn = 339.0, v0_max = 1.5, friction_coefficient = 0.3" in lines["soft"]


def test_old_runs_without_the_preset_field_still_count_as_done(tmp_path):
    """A run made before ModelParams had ``preset`` (run.json's model and scene_data.model
    without it) is the paper preset's run: the sweep/compare resume takes it as done."""
    from evac.workflows.sweep.jobs import LineJob, expected_meta, run_state
    scene = load_scene(os.path.join(ROOT, SMALL))
    from evac.model.params import RunParams
    job = LineJob(None, scene.path, scene, RunParams(t_max=scene.t_max), {}, "double")
    meta = {**expected_meta(job), "status": "completed"}
    meta["model"].pop("preset")
    meta["scene_data"]["model"].pop("preset")
    assert run_state(str(tmp_path), job, meta) == "complete"
    meta["model"]["preset"] = meta["scene_data"]["model"]["preset"] = "calibrated"
    assert run_state(str(tmp_path), job, meta) == "stale"


def test_workflows_put_another_presets_runs_and_results_apart():
    from evac.cli import parser
    from evac.workflows import compare, table2, validate
    from evac.workflows.options import preset_results, preset_runs
    assert preset_runs("/r/compare", None) == preset_runs("/r/compare", "paper") == "/r/compare"
    assert preset_runs("/r/compare", "calibrated") == "/r/compare.calibrated"
    assert preset_results("/r/results", "calibrated") == "/r/results/calibrated"
    cfg = compare.check_args(parser().parse_args(["compare"]))
    assert (cfg["runs"], cfg["out"], cfg["doc"]) == (compare.RUNS, compare.RESULTS, compare.DOC)
    assert "preset" not in cfg["model_over"]
    cfg = compare.check_args(parser().parse_args(["compare", "--preset", "calibrated"]))
    assert cfg["runs"] == compare.RUNS + ".calibrated"
    assert cfg["out"] == os.path.join(compare.RESULTS, "calibrated")
    assert cfg["doc"] == os.path.join(compare.RESULTS, "calibrated", "strategies.md")
    assert cfg["model_over"]["preset"] == "calibrated"
    cfg = compare.check_args(parser().parse_args(["compare", "--quick", "--preset", "calibrated"]))
    assert cfg["runs"] == compare.QUICK_RUNS + ".calibrated"
    assert cfg["out"] == os.path.join(compare.QUICK_RUNS + ".calibrated", "results")
    # validate: the preset reaches every run, under the variant's own model keys
    t = next(t for t in validate.TESTS if t.name == "flow_width_cn339")
    jobs = validate.jobs_of(t, 1, "/r/v", quick=True, preset="calibrated")
    assert jobs and all(j.model_overrides["preset"] == "calibrated" for j in jobs)
    assert all(j.model_overrides["pseudo_cn"] == 339.0 for j in jobs)
    assert all("preset" not in j.model_overrides for j in validate.jobs_of(t, 1, "/r/v", quick=True))
    args = parser().parse_args(["table2", "--preset", "calibrated", "--set", "compliance=0.5"])
    assert args.preset == "calibrated"
    jobs = table2.table2_jobs(table2.CORRIDOR, "/r/t", 1, 16.0, {"preset": "calibrated"}, {})
    assert all(j.model_overrides == {"preset": "calibrated"} for j in jobs)


@pytest.mark.yade   # loading a sweep table / run.sh checks the YADE build
def test_a_sweep_table_has_a_preset_column(tmp_path):
    from evac.workflows.sweep.jobs import load_jobs
    table = tmp_path / "p.table"
    table.write_text(f"description scene preset t_max\npaper '{SMALL}' 'paper' 1.0\n"
                     f"cal '{SMALL}' 'calibrated' 1.0\nnone '{SMALL}' None 1.0\n")
    jobs = load_jobs(str(table))
    assert [j.scene.model.preset for j in jobs] == ["paper", "calibrated", "paper"]
    assert jobs[0].scene.model == jobs[2].scene.model == ModelParams()
    assert jobs[1].scene.model == presets.resolve_model({}, {"preset": "calibrated"})


def _run(argv):
    assert main(argv) == 0


@pytest.mark.yade
def test_the_paper_preset_is_byte_identical_to_no_preset(tmp_path):
    """A small run three ways (no preset, --preset paper, --set preset=paper): every CSV
    byte-identical; run.json records the preset and every resolved parameter."""
    base = ["simulate", SMALL, "--t-max", "3", "--trajectories", "0.5", "--policy", "B"]
    dirs = [tmp_path / n for n in ("none", "paper", "set")]
    _run(base + ["--out", str(dirs[0])])
    _run(base + ["--out", str(dirs[1]), "--preset", "paper"])
    _run(base + ["--out", str(dirs[2]), "--set", "preset=paper"])
    csvs = sorted(p.name for p in dirs[0].glob("*.csv"))
    assert "trajectories.csv" in csvs and "agents.csv" in csvs
    for d in dirs[1:]:
        assert sorted(p.name for p in d.glob("*.csv")) == csvs
        match, mismatch, errors = filecmp.cmpfiles(dirs[0], d, csvs, shallow=False)
        assert mismatch == [] and errors == [] and match == csvs
    metas = [json.loads((d / "run.json").read_text()) for d in dirs]
    for m in metas:
        assert m["preset"] == "paper" and m["model"]["preset"] == "paper"
        assert m["model"] == metas[0]["model"] == json.loads(json.dumps(params.as_dict(ModelParams())))


@pytest.mark.yade
def test_run_json_records_another_preset_and_its_resolved_values(tmp_path, preset_dir):
    from evac.model.params import RunParams
    from evac.run.simulation import simulate
    scene = load_scene(os.path.join(ROOT, SMALL), {"preset": "soft", "v0_max": "1.6"})
    meta = simulate(scene, RunParams(t_max=1.0, seed=2), str(tmp_path / "r"))
    on_disk = json.loads((tmp_path / "r" / "run.json").read_text())
    for m in (meta, on_disk):
        assert m["preset"] == "soft"
        assert (m["model"]["pseudo_cn"], m["model"]["v0_max"], m["model"]["friction_coefficient"]) == (339.0, 1.6, 0.3)
        assert m["model"]["preset"] == "soft"
        # run.json's model also keeps the strategy parameters' old flat names (docs/model.md §11)
        flat = {k for k in m["model"] if k not in m["scene_data"]["model"]}
        assert flat == {"sign_margin", "sign_predict", "plan_every"}
        assert m["scene_data"]["model"] == {k: v for k, v in m["model"].items() if k not in flat}
    assert Scene.from_dict(on_disk["scene_data"]).model == scene.model
