"""``./run.sh calibrate`` (evac/workflows/calibrate.py) without long runs: the optimiser finds
a known parameter of a toy objective and resumes after an interruption without evaluating
again what was done; the fit and data files are checked; a point's measurement, residual
and loss; where a parameter set's runs go; the preset file it writes."""
from __future__ import annotations

import math
import os

import numpy as np
import pandas as pd
import pytest

from conftest import write_run
from evac.cli import main
from evac.model import params, presets
from evac.workflows import calibrate as K
from postprocess import calibration as PC

FREE = (K.Free("a", 0.0, 3.0), K.Free("b", -1.0, 1.0))


def toy(calls: list, stop_after: int | None = None):
    """A batch objective with its minimum at a = 1.7, b = -0.4; records each batch's size;
    raises KeyboardInterrupt on batch number ``stop_after`` (counting from 1)."""
    def evaluate(sets):
        calls.append(len(sets))
        if stop_after is not None and len(calls) == stop_after:
            raise KeyboardInterrupt
        return [(s["a"] - 1.7) ** 2 + 4 * (s["b"] + 0.4) ** 2 for s in sets]
    return evaluate


def test_the_optimiser_finds_the_known_minimum_of_a_toy_objective(tmp_path):
    calls = []
    h = K.History(str(tmp_path / "history.csv"), ["a", "b"], "toy")
    best, loss = K.optimise(FREE, toy(calls), h, popsize=8, maxiter=30, seed=3)
    assert abs(best["a"] - 1.7) < 0.05 and abs(best["b"] + 0.4) < 0.03 and loss < 3e-3
    assert len(calls) == 31                       # the first population, then one batch per generation
    assert calls[0] == 16 and len(h.rows) == sum(calls)
    df = pd.read_csv(tmp_path / "history.csv")
    assert list(df.columns) == ["eval", "fit", "hash", "a", "b", "loss", "utc"] and len(df) == len(h.rows)
    assert df["loss"].min() == loss and list(df["eval"]) == list(range(1, len(df) + 1))


def test_an_interrupted_fit_resumes_where_it_stopped(tmp_path):
    full = []
    ref = K.optimise(FREE, toy(full), K.History(str(tmp_path / "ref.csv"), ["a", "b"]), 5, 6, seed=1)
    path = str(tmp_path / "history.csv")
    first = []
    with pytest.raises(KeyboardInterrupt):
        K.optimise(FREE, toy(first, stop_after=4), K.History(path, ["a", "b"]), 5, 6, seed=1)
    done = len(K.History(path, ["a", "b"]).rows)
    assert done == sum(full[:3]) > 0              # the three finished batches are kept
    again = []
    res = K.optimise(FREE, toy(again), K.History(path, ["a", "b"]), 5, 6, seed=1)
    assert res == ref                             # the same result as without the interruption
    assert sum(again) == sum(full) - done         # only what was not done is evaluated
    assert len(K.History(path, ["a", "b"]).rows) == sum(full)
    assert K.History(path, ["a", "b"], fit="another fit").rows == {}   # another fit starts afresh


def test_the_repositorys_fit_and_data_files_load():
    spec = K.load_fit()
    assert [f.name for f in spec.free] and all(f.low < f.high for f in spec.free)
    names = [t.name for t in spec.targets]
    assert "bottleneck_seyfried2009" in names and "speed_density_weidmann1993" in names
    sey = next(t for t in spec.targets if t.name == "bottleneck_seyfried2009")
    assert [(p.x, p.y) for p in sey.points] == [(0.8, 1.61), (0.9, 1.86), (1.0, 1.90), (1.1, 1.93), (1.2, 1.97)]
    assert any(p.held_out for t in spec.targets for p in t.points)          # a validation remains
    assert all(t.source for t in spec.targets)
    q = K.load_fit(quick=True)
    assert q.seeds == (1,) and 0 < len(q.free) <= len(spec.free) and all(f.quick for f in q.free)
    assert all(p.quick for t in q.targets for p in t.points)
    fitted = [p for t in q.targets for p in K.usable(t, t.points)[0] if not p.held_out]
    assert 2 <= len(fitted) <= 6


@pytest.mark.parametrize("text, why", [
    ('[[free]]\nname = "radiuss"\nlow = 0.1\nhigh = 0.3\n', "'name' 'radiuss' is not a float field"),
    ('[[free]]\nname = "pseudo"\nlow = 0.1\nhigh = 0.3\n', "'name' 'pseudo' is not a float field"),
    ('[[free]]\nname = "pseudo_kn"\nlow = 5.0\nhigh = 1.0\n', "needs low < high"),
    ('[[free]]\nname = "pseudo_kn"\nlow = -5.0\nhigh = 1.0\n', "'pseudo_kn' must be >= 0"),
    ('[[free]]\nname = "pseudo_kn"\nhigh = 1.0\n', "free[0].'low' is missing"),
    ('[[free]]\nname = "pseudo_kn"\nlow = 1.0\nhigh = 2.0\n[[fixed]]\nname = "pseudo_cn"\nvalue = "x"\n',
     "'pseudo_cn' needs a float"),
])
def test_a_bad_fit_file_is_refused_naming_the_file_and_the_key(tmp_path, text, why):
    p = tmp_path / "bad.fit.toml"
    p.write_text('targets = ["bottleneck_seyfried2009"]\n' + text)
    with pytest.raises(K.CalibrationError) as e:
        K.load_fit(str(p))
    assert str(p) in str(e.value) and why in str(e.value)


def test_an_unknown_target_or_a_bad_point_is_refused(tmp_path):
    p = tmp_path / "f.toml"
    p.write_text('targets = ["nope"]\n[[free]]\nname = "pseudo_kn"\nlow = 1.0\nhigh = 2.0\n')
    with pytest.raises(K.CalibrationError, match="'targets': 'nope' not in"):
        K.load_fit(str(p))
    d = tmp_path / "d.toml"
    d.write_text('[[target]]\nname = "t"\nkind = "specific_flow"\nscene = "x"\nsigma = 0.1\n'
                 'points = [{ x = 1.0, y = 2.0, low = 1.0, high = 3.0 }]\n')
    with pytest.raises(K.CalibrationError, match=r"points\[0\].give either y or low and high"):
        K.load_targets(str(d))
    d.write_text('[[target]]\nname = "t"\nkind = "speedy"\nscene = "x"\nsigma = 0.1\npoints = []\n')
    with pytest.raises(K.CalibrationError, match="'kind' 'speedy' unknown; known: specific_flow"):
        K.load_targets(str(d))


def test_calibrate_refuses_a_bad_fit_file_before_any_work(tmp_path, capsys):
    p = tmp_path / "f.toml"
    p.write_text('targets = ["bottleneck_seyfried2009"]\n[[free]]\nname = "nope"\nlow = 1.0\nhigh = 2.0\n')
    assert main(["calibrate", "--fit", str(p), "--runs", str(tmp_path / "runs"),
                 "--results", str(tmp_path / "res")]) == 2
    assert "'name' 'nope' is not a float field" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists() and not (tmp_path / "res").exists()


def test_residuals_bands_and_the_loss():
    p, b = K.Point(1.0, y=2.0), K.Point(2.4, low=2.39, high=2.76)
    assert p.residual(2.25) == 0.25 and b.residual(2.5) == 0.0
    assert b.residual(2.0) == pytest.approx(-0.39) and b.residual(3.0) == pytest.approx(0.24)
    rows = [{"z": 1.0, "held_out": False}, {"z": -3.0, "held_out": False}, {"z": 50.0, "held_out": True},
            {"z": math.nan, "held_out": False}]
    assert K.loss_of(rows, penalty=25.0) == pytest.approx((1 + 9 + 25) / 3)


def _passings(d, times, width_meta=None):
    """A finished run directory whose evacuees left at ``times`` (agents.csv t_exit)."""
    n = len(times)
    agents = pd.DataFrame({"agent": range(n), "exit": ["exit"] * n, "t_exit": times})
    return str(write_run(d, {"status": "completed", "reason": ""}, agents=agents))


def test_a_specific_flow_point_is_measured_with_the_projects_flow(tmp_path):
    """Passings every 0.5 s through a 1.0 m exit: 2 /s, 2 /(m s); with the data 1.90 the
    residual is 0.10, z = 1 at sigma 0.1."""
    t = K.Target("bn", "specific_flow", "calibration/fit_bottleneck_w{x}.toml", 0.1, "src", (K.Point(1.0, y=1.9),))
    dirs = [_passings(tmp_path / f"r{s}", np.arange(40) * 0.5 + s) for s in (1, 2)]
    assert K.measure_specific_flow(t, t.points[0], {"1": dirs}) == pytest.approx(2.0)
    spec = K.FitSpec((K.Free("pseudo_kn", 1.0, 2.0),), {}, {}, (t,), (1, 2), 3, 1, 1, 25.0)
    rows = K.measure_points(spec, {("bn", t.points[0]): {"1": dirs}})
    assert rows[0]["model"] == pytest.approx(2.0) and rows[0]["residual"] == pytest.approx(0.1)
    assert rows[0]["z"] == pytest.approx(1.0)
    res = PC.compute_residuals(pd.DataFrame(rows))
    assert res["within"].iloc[0] == 1.0 and res["data"].iloc[0] == 1.9


def test_a_parameter_sets_runs_go_into_a_folder_named_by_its_hash(tmp_path):
    spec = K.load_fit(quick=True)
    vals = {f.name: (f.low + f.high) / 2 for f in spec.free}
    over = K.overrides_of(spec, vals)
    assert over["preset"] == "paper" and all(over[k] == v for k, v in spec.fixed.items())
    scenes = {}
    jobs, where = K.point_jobs(spec, over, str(tmp_path), False, scenes)
    h = K.param_hash(over)
    assert jobs and all(os.path.dirname(j.out_dir) == str(tmp_path / h) for j in jobs)
    assert all(j.model_overrides == over and j.run.seed in spec.seeds for j in jobs)
    assert len({j.out_dir for j in jobs}) == len(jobs)
    assert all(s.model.preset == "paper" for s in scenes.values())
    assert all(getattr(s.model, k) == v for s in scenes.values() for k, v in vals.items())
    other = K.overrides_of(spec, {k: v * 1.01 for k, v in vals.items()})
    assert K.param_hash(other) != h and K.param_hash(dict(reversed(list(over.items())))) == h


def test_the_preset_it_writes_is_a_checked_preset_naming_its_data(tmp_path, monkeypatch):
    spec = K.load_fit()
    best = {f.name: (f.low + 2 * f.high) / 3 for f in spec.free}
    rows = [{"target": "bottleneck_seyfried2009", "x": "0.8", "held_out": False},
            {"target": "bottleneck_seyfried2009", "x": "1", "held_out": True}]
    monkeypatch.setattr(params, "PRESET_DIR", tmp_path)
    path = str(tmp_path / "calibrated.toml")
    K.write_preset(path, spec, best, 0.5, "./run.sh calibrate", 12, rows)
    assert presets.preset_overrides("calibrated") == {**spec.fixed, **best}
    text = open(path).read()
    assert "Seyfried" in text and "Held out (validation, not fitted): bottleneck_seyfried2009 1" in text
    for f in spec.free:
        line = next(ln for ln in text.splitlines() if ln.startswith(f.name + " ="))
        assert "fitted in" in line and "Seyfried et al. 2009" in line


def test_a_clogged_bottleneck_run_is_not_measured_as_a_flow(tmp_path):
    """A run that timed out with evacuees inside (a jam) has a few quick passings: its
    'flow' would be nonsense, so the point is not measured (the loss counts the penalty)."""
    t = K.Target("bn", "specific_flow", "calibration/fit_bottleneck_w{x}.toml", 0.1, "src", (K.Point(0.8, y=1.61),))
    ok = _passings(tmp_path / "ok", np.arange(40) * 0.5)
    jam = str(write_run(tmp_path / "jam", {"status": "timeout", "reason": "94 evacuees still inside"},
                        agents=pd.DataFrame({"agent": range(6), "exit": ["exit"] * 3 + [""] * 3,
                                             "t_exit": [1.0, 1.05, 1.1, np.nan, np.nan, np.nan]})))
    assert K.measure_specific_flow(t, t.points[0], {"0.8": [ok]}) == pytest.approx(2.0 / 0.8)
    assert math.isnan(K.measure_specific_flow(t, t.points[0], {"0.8": [ok, jam]}))
    spec = K.FitSpec((K.Free("pseudo_kn", 1.0, 2.0),), {}, {}, (t,), (1,), 3, 1, 1, 25.0)
    rows = K.measure_points(spec, {("bn", t.points[0]): {"0.8": [ok, jam]}})
    assert K.loss_of(rows, spec.penalty) == 25.0


def test_a_run_a_guard_stopped_is_not_run_again_on_resume(tmp_path):
    from evac.model.params import RunParams
    from evac.workflows.trials import Job
    jobs = [Job(n, "s.toml", RunParams(), str(tmp_path / n)) for n in ("failed", "done", "new", "broken")]
    write_run(tmp_path / "failed", {"status": "failed", "reason": "guard: ..."})
    write_run(tmp_path / "done", {"status": "completed", "reason": ""})
    os.makedirs(tmp_path / "broken")           # interrupted: no run.json
    assert [j.name for j in K.not_failed(jobs)] == ["done", "new", "broken"]


def test_the_command_end_to_end_on_stand_in_runs_and_its_resume(tmp_path, monkeypatch, capsys):
    """./run.sh calibrate with the runs stood in for (each 'run' writes the passings of a
    specific flow 2.6 − k'_u / 500 /(m s), so the data's 1.9 is met at k'_u = 350): it
    finds that value, writes the preset (checked, naming the data), residuals with the
    held-out point, the figures and the page; run again, it evaluates nothing new."""
    data = tmp_path / "data.toml"
    data.write_text('[[target]]\nname = "bn"\ncite = "Seyfried et al. 2009"\nkind = "specific_flow"\n'
                    'scene = "calibration/fit_bottleneck_w{x}.toml"\nsigma = 0.1\nsource = "the source"\n'
                    'points = [{ x = 0.8, y = 1.9 }, { x = 1.2, y = 1.9 }, { x = 1, y = 1.9, held_out = true }]\n')
    fit = tmp_path / "fit.toml"
    fit.write_text('targets = ["bn"]\nseeds = [1]\npopsize = 6\nmaxiter = 12\n'
                   '[[fixed]]\nname = "pseudo_cn"\nvalue = 339.0\nnote = "fixed"\n'
                   '[[free]]\nname = "pseudo_kn"\nlow = 100.0\nhigh = 800.0\n')
    made = []

    def stand_in(jobs, workers=None, label="", folder=None, **kw):
        for j in jobs:
            if os.path.exists(os.path.join(j.out_dir, "run.json")):
                continue
            made.append(j.out_dir)
            width = float(os.path.basename(j.scene_path).split("_w")[1][:-5])
            q = (2.6 - j.model_overrides["pseudo_kn"] / 500.0) * width
            _passings(j.out_dir, np.arange(50) / q)
        return []
    monkeypatch.setattr(K, "run_jobs", stand_in)
    monkeypatch.setattr(params, "PRESET_DIR", tmp_path / "presets")
    (tmp_path / "presets").mkdir()
    argv = ["calibrate", "--fit", str(fit), "--data", str(data), "--runs", str(tmp_path / "runs"),
            "--results", str(tmp_path / "res"), "--doc", str(tmp_path / "calibration.md")]
    assert main(argv) == 0
    n_first = len(made)
    assert n_first > 0
    best = presets.preset_overrides("calibrated")
    assert best["pseudo_cn"] == 339.0 and abs(best["pseudo_kn"] - 350.0) < 10.0
    assert "Seyfried et al. 2009" in open(presets.preset_path("calibrated")).read()
    res = pd.read_csv(tmp_path / "res" / "residuals.csv")
    assert list(res["held_out"]) == [False, False, True]
    assert (res["residual"].abs() < 0.05).all()             # the held-out width agrees too
    for f in ("history.csv", "points.csv", "bn.png", "history.png"):
        assert (tmp_path / "res" / f).exists()
    doc = (tmp_path / "calibration.md").read_text()
    assert "the source" in doc and "held out" in doc and "pseudo_kn" in doc
    hist = pd.read_csv(tmp_path / "res" / "history.csv")
    assert n_first == 2 * len(hist) + 1     # two fitted widths per set, then the held-out one of the best
    assert main(argv) == 0                                   # again: everything replayed
    assert len(made) == n_first
    assert pd.read_csv(tmp_path / "res" / "history.csv").equals(hist)
