"""Movement validation (postprocess/validation_movement.py, docs/validation.md): the lane order
parameter on hand-made lanes, the counterflow samples' Edie flow, the bottleneck MAE against a
hand-computed case, the corner ratio, RiMEA 4's speed bands; the presets' plumbing of ./run.sh
validate (evac/workflows/validate.py). Pure functions on DataFrames, no YADE, except the one
yade-marked run of a reduced counterflow scene."""
import json
import os

import numpy as np
import pandas as pd
import pytest

from evac.model.scene import load_scene
from evac.workflows import peer_validate as PV
from evac.workflows import validate as VA
from postprocess import validation_movement as M


# ------------------------------------------------------------------ lane order parameter

def test_perfect_lanes_give_one():
    y = [0.1, 0.3, 0.6, 0.9, 1.2, 1.4]         # bins of 0.5 m: 0, 0, 1, 1, 2, 2
    d = [1, 1, -1, -1, 1, 1]
    assert M.lane_order(y, d) == 1.0
    assert M.lane_order([0.2], [1]) == 1.0          # one evacuee alone in its bin


def test_mixed_lanes_give_the_known_value():
    # one bin of 3 east and 1 west: each evacuee's ((3 - 1) / 4)² or ((1 - 3) / 4)² = 0.25
    assert M.lane_order([0.1, 0.2, 0.3, 0.4], [1, 1, 1, -1]) == pytest.approx(0.25)
    # two bins of 1 + 1: 0 in each
    assert M.lane_order([0.1, 0.2, 0.7, 0.8], [1, -1, 1, -1]) == 0.0
    # one bin of 2 + 0 (φ_j = 1 for both) and one of 1 + 1 (0 for both): the mean over evacuees, 0.5
    assert M.lane_order([0.1, 0.2, 0.7, 0.8], [1, 1, 1, -1]) == pytest.approx(0.5)
    # the bin width counts: 0.25 m bins split the first example into 0.1, 0.2 | 0.3, 0.4
    assert M.lane_order([0.1, 0.2, 0.3, 0.4], [1, 1, 1, -1], width=0.25) == pytest.approx(0.5)
    assert np.isnan(M.lane_order([], []))


def _traj(rows):
    return pd.DataFrame(rows, columns=["t", "agent", "x", "y"])


def test_counterflow_samples_count_the_flow_and_the_lanes():
    """Two evacuees walk east at 1 m/s in the lane y = 0.25, one west at 2 m/s at y = 2.75,
    inside the 8 m area: Edie's flow is (1 + 1 + 2) / 8 = 0.5 /s, the lanes are perfect."""
    rows = []
    for t in (0.0, 0.1, 0.2):
        rows += [(t, 0, 16.0 + t, 0.25), (t, 1, 17.0 + t, 0.3), (t, 2, 20.0 - 2 * t, 2.75)]
    s = M.compute_counterflow_samples(_traj(rows), np.array([1, 1, -1]))
    assert list(s["n_east"]) == [2, 2, 2] and list(s["n_west"]) == [1, 1, 1] and s["both"].all()
    np.testing.assert_allclose(s["flow"], 0.5)
    np.testing.assert_allclose(s["density"], 3 / 24)
    np.testing.assert_allclose(s["phi"], 1.0)


def test_counterflow_verdict_on_a_table():
    def table(phi, flow_even, done=True):
        return pd.DataFrame({"share": [0.0, 0.5], "run": ["a", "b"], "completed": [True, done],
                             "samples": [10, 10], "phi": [np.nan, phi], "density": [0.5, 0.5],
                             "flow": [1.0, flow_even]})
    assert M.counterflow_verdict(table(0.8, 0.9), 2).passed is True
    low = M.counterflow_verdict(table(0.6, 0.9), 2)
    assert low.passed is False and "lane order 0.60 < 0.7" in low.note
    slow = M.counterflow_verdict(table(0.8, 0.75), 2)
    assert slow.passed is False and "0.75 x the one-way flow at the same density" in slow.note
    assert M.counterflow_verdict(table(0.8, 0.9, done=False), 2).passed is False
    assert "flow at the same density, 1/2 against 0: 0.90" in M.counterflow_verdict(table(0.8, 0.9), 2).value


def test_flow_ratio_at_the_same_density():
    # 1.9 /s at 1.16 /m² against 1.13 /s at 0.32 /m²: (1.9 / 1.16) / (1.13 / 0.32) = 0.4638
    assert M.flow_ratio(1.9, 1.16, 1.13, 0.32) == pytest.approx(0.46384, abs=1e-5)
    assert M.flow_ratio(2.0, 1.0, 1.0, 0.5) == pytest.approx(1.0)
    assert np.isnan(M.flow_ratio(1.0, 0.0, 1.0, 1.0))


def test_directions_from_the_groups_assigned_exits():
    scene = load_scene(os.path.join(VA.VSCENES, "counterflow_1_6.toml"))
    d = M.directions({"scene_data": scene.to_dict()}, 54)
    assert (d[:45] == 1).all() and (d[45:] == -1).all()


# ------------------------------------------------------------------ corner

def test_corner_ratio():
    assert M.corner_ratio([1.7, 1.9], [2.0, 2.0]) == pytest.approx(0.9)
    assert M.corner_ratio([1.6, np.nan], [2.0]) == pytest.approx(0.8)
    assert np.isnan(M.corner_ratio([], [2.0])) and np.isnan(M.corner_ratio([1.0], [0.0]))


def _run(path, t_exit, status="completed"):
    os.makedirs(path, exist_ok=True)
    pd.DataFrame({"agent": range(len(t_exit)), "t_exit": t_exit}).to_csv(os.path.join(path, "agents.csv"), index=False)
    with open(os.path.join(path, "run.json"), "w") as f:
        json.dump({"status": status, "model": {"radius": 0.215}}, f)
    return str(path)


def test_corner_check_on_steady_flows(tmp_path):
    straight = [_run(tmp_path / "s", list(np.arange(100) / 2.0 + 5))]      # 2.0 /s
    turn = [_run(tmp_path / "t", list(np.arange(100) / 1.8 + 5))]          # 1.8 /s: 0.9 of it
    v = M.check_corner({"straight": straight, "turn": turn})
    assert v.passed is True and "ratio 0.90" in v.value
    slow = [_run(tmp_path / "u", list(np.arange(100) / 1.6 + 5))]          # 0.8 of it
    assert M.check_corner({"straight": straight, "turn": slow}).passed is False
    stuck = [_run(tmp_path / "v", [5.0, np.nan], status="timeout")]
    assert M.check_corner({"straight": straight, "turn": stuck}).passed is False


# ------------------------------------------------------------------ bottleneck against data

DATA = pd.DataFrame({"source": ["P", "R"], "width_min": [1.0, 2.0], "width_max": [1.0, 3.0],
                     "flow_min": [1.9, 2.0], "flow_max": [1.9, 2.5]})


def test_bottleneck_mae_by_hand():
    """Point 1.9 /(m s) at 1 m, ours 2.0 /s: 0.1; range 2.0-2.5 /(m s) over 2-3 m: at 2 m the
    band is 4.0-5.0 /s, ours 5.5: 0.5; at 3 m 6.0-7.5, ours 7.0: inside, 0. MAE 0.6 / 3 = 0.2.
    The data's own spread: 0 at 1 m, 1.0 at 2 m, 1.5 at 3 m."""
    ours = {1.0: 2.0, 2.0: 5.5, 3.0: 7.0}
    e = M.compute_bottleneck_errors(ours, DATA)
    np.testing.assert_allclose(e["error"], [0.1, 0.5, 0.0], atol=1e-12)
    sp = M.data_spread(DATA)
    np.testing.assert_allclose(sp["spread"], [0.0, 1.0, 1.5], atol=1e-12)
    v = M.bottleneck_verdict(ours, DATA)
    assert v.passed is True and v.value.startswith("MAE 0.20 /s over 3 data") and "spread 0.83 /s" in v.value
    worse = M.bottleneck_verdict({1.0: 2.5, 2.0: 5.5, 3.0: 7.0}, DATA)        # (0.6 + 0.5) / 3 = 0.37
    assert worse.passed is False and "MAE 0.37" in worse.value
    missing = M.bottleneck_verdict({1.0: 2.0}, DATA)
    assert missing.passed is False and "2, 3 m" in missing.value
    quick = M.bottleneck_verdict({1.0: 2.0}, DATA, not_run=[2.0, 3.0])      # --quick left them out
    assert quick.passed is True and "MAE 0.10 /s over 1 data" in quick.value and "not run: 2, 3 m" in quick.value


def test_bottleneck_data_file_has_the_sources_points():
    d = M.load_bottleneck_data()
    sey = d[d["source"] == "Seyfried et al. 2009"]
    assert list(sey["width_min"]) == [0.8, 0.9, 1.0, 1.1, 1.2]
    assert list(sey["flow_min"]) == [1.61, 1.86, 1.90, 1.93, 1.97]
    assert set(d["source"]) == {"Seyfried et al. 2009", "Kretz et al. 2006", "Liddle et al. 2011", "Liao et al. 2014"}
    # the 0.4 m of Kretz et al. is narrower than a disc (2 r = 0.43 m): listed, left out of the MAE
    e = M.compute_bottleneck_errors({}, d)
    assert e.loc[e["too_narrow"], "width"].tolist() == [0.4]
    # every data width the MAE uses has a scene of the bottleneck test
    widths = {float(v.key) for v in VA.variants_of(next(t for t in VA.TESTS if t.name == "bottleneck"))}
    assert set(M.data_widths(d)) - {0.4} <= widths


# ------------------------------------------------------------------ RiMEA 4 bands

def _samples(points):
    """Steady samples: (density, speed, n) -> n rows."""
    rows = [(rho, v, True) for rho, v, n in points for _ in range(n)]
    return pd.DataFrame(rows, columns=["density", "speed", "steady"])


def test_rimea04_bands():
    good = _samples([(1.0, 1.0, 30), (2.1, 0.6, 30), (2.9, 0.3, 30), (4.0, 0.1, 30)])
    v = M.rimea04_speeds_verdict(good)
    assert v.passed is True and "1 /m²: 1.00 m/s (band 0.9-1.2" in v.value and "band > 0.05" in v.value
    fast = _samples([(1.0, 1.33, 30), (2.0, 0.95, 30), (3.0, 0.3, 30), (4.0, 0.1, 30)])
    f = M.rimea04_speeds_verdict(fast)
    assert f.passed is False and "1.33 m/s at 1 /m² outside 0.9-1.2" in f.note and "0.95 m/s at 2" in f.note
    stopped = M.rimea04_speeds_verdict(_samples([(1.0, 1.0, 30), (2.0, 0.6, 30), (3.0, 0.3, 30), (4.0, 0.02, 30)]))
    assert stopped.passed is False and "0.02 m/s at 4 /m² outside > 0.05" in stopped.note
    short = M.rimea04_speeds_verdict(_samples([(1.0, 1.0, 30), (2.0, 0.6, 30), (3.0, 0.3, 30), (4.0, 0.1, 5)]))
    assert short.passed is False and "4 /m² not reached" in short.note
    # samples more than 0.25 /m² from a band's density do not count for it; unsteady ones never
    b = M.rimea04_band_speeds(pd.concat([good, _samples([(1.3, 0.2, 50)]),
                                         pd.DataFrame({"density": [1.0] * 50, "speed": [0.0] * 50,
                                                       "steady": [False] * 50})]))
    assert b.loc[0, "n"] == 30 and b.loc[0, "speed"] == pytest.approx(1.0)


# ------------------------------------------------------------------ presets' plumbing

def _t(name):
    return next(t for t in VA.TESTS if t.name == name)


def test_paper_preset_runs_stay_where_they_were(tmp_path):
    jobs = VA.jobs_of(_t("corner"), 2, str(tmp_path))
    assert [os.path.basename(j.out_dir) for j in jobs] == ["corner.straight.s01", "corner.straight.s02",
                                                           "corner.turn.s01", "corner.turn.s02"]
    assert all(os.path.dirname(j.out_dir) == str(tmp_path) and j.model_overrides == {} for j in jobs)
    assert VA.preset_overrides("paper") == {} and VA.preset_root("/r", "paper") == "/r"
    assert VA.preset_root("/r", "calibrated") == "/r/calibrated"


def test_another_preset_goes_apart_with_its_overrides(tmp_path, monkeypatch):
    """A fake preset (its overrides by --set, until the presets mechanism is merged): run
    directories under RUNS/<preset>/, the preset's overrides, then the variant's on top."""
    monkeypatch.setattr(VA, "preset_overrides", lambda p: {} if p == "paper" else {"pseudo_cn": 339.0, "mass": 70.0})
    jobs = VA.jobs_of(_t("flow_width_cn339"), 1, str(tmp_path), quick=True, preset="fake")
    assert [j.out_dir for j in jobs] == [str(tmp_path / "fake" / f"flow_width_cn339.{w}.s01") for w in ("0.9", "1.8")]
    assert all(j.model_overrides == {"pseudo_cn": 339.0, "mass": 70.0} for j in jobs)
    cf = VA.jobs_of(_t("counterflow"), 1, str(tmp_path), quick=True, preset="fake")
    assert len(cf) == 4
    assert cf[0].model_overrides == {"pseudo_cn": 339.0, "mass": 70.0}
    dirs = VA.run_dirs_of(_t("counterflow"), 1, VA.preset_root(str(tmp_path), "fake"), quick=True)
    assert dirs["0"] == [str(tmp_path / "fake" / "counterflow.0.s01")]
    assert dirs["1_2"] == [str(tmp_path / "fake" / "counterflow.1_2.s01")]
    assert M.share_of("1_6") == pytest.approx(1 / 6) and M.share_of("0") == 0.0 and M.share_of(0.5) == 0.5


def test_presets_are_parsed_and_checked():
    assert VA.parse_presets(None) == ["paper"] and VA.parse_presets("paper, calibrated") == ["paper", "calibrated"]
    for bad in ("paper,paper", "peer", "a/b", ","):
        with pytest.raises(ValueError):
            VA.parse_presets(bad)
    if "preset" not in {f.name for f in __import__("dataclasses").fields(VA.ModelParams)}:
        with pytest.raises(ValueError, match="no movement-model presets"):
            VA.preset_overrides("calibrated")
    else:
        assert VA.preset_overrides("calibrated") == {"preset": "calibrated"}


def test_document_puts_the_presets_side_by_side():
    one = VA.document([["T", "w", "c (s)", "1.0 s", "pass", "`cmd`"]], "./run.sh validate", [], [])
    assert "| test | what it checks | criterion (source) | our value | result | command |" in one
    two = VA.document([["T", "w", "c (s)", "1.0 s", "pass", "2.0 s", "**fail**", "`cmd`"]],
                      "./run.sh validate --preset paper,fake", [], [], presets=["paper", "fake"])
    assert ("| test | what it checks | criterion (source) | our value, paper | result, paper | "
            "our value, fake | result, fake | command |") in two
    assert "`runs/validate/NAME/`" in two and "`paper`, `fake`" in two


def test_uses_with_variants_adds_them_under_the_source_name(tmp_path):
    jobs = VA.jobs_of(_t("rimea04_speeds"), 1, str(tmp_path), quick=True)
    assert sorted(os.path.basename(j.out_dir) for j in jobs) == sorted(
        f"rimea04.{k}.s01" for k in ("d1", "d2", "d3", "d4", "w1.2"))
    assert len(VA.variants_of(_t("rimea04"))) == 12          # rimea04 itself: today's variants, no d4
    assert {v.key for v in VA.variants_of(_t("bottleneck"))} == {0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.8, 2.4, 2.5, 5.0}


def test_rimea09_criterion_names_the_guards():
    assert "no guard fired" in _t("rimea09").criterion and "no guard fired" in _t("rimea09_printed").criterion


# ------------------------------------------------------------------ peer: assigned exits

def test_peer_agents_head_for_their_groups_exits():
    scene = load_scene(os.path.join(VA.VSCENES, "counterflow_1_3.toml"))
    desc = PV.peer_input(scene, 1, 120.0, 0.1, "anticipation_velocity")
    names = [e["name"] for e in desc["exits"]]
    ex = desc["agents"]["exit"]
    assert len(ex) == 54 and [names[k] for k in ex] == ["east"] * 36 + ["west"] * 18
    assert PV._targets(desc) == ex
    assert "exit" not in PV.peer_input(load_scene(os.path.join(VA.VSCENES, "corner_turn.toml")), 1, 200.0)["agents"]


# ------------------------------------------------------------------ one small run (YADE)

@pytest.mark.yade
def test_reduced_counterflow_run(tmp_path):
    """A 12 m x 3 m corridor, 6 east-bound and 6 west-bound evacuees from opposite ends:
    the run ends, its trajectories give the counterflow table one row with samples of both
    streams in the middle, a lane order parameter in [0, 1], and the directions from the
    groups' exits."""
    from evac.model.params import RunParams
    from evac.workflows.trials import Job, run_jobs
    text = open(os.path.join(VA.VSCENES, "counterflow_1_2.toml")).read()
    text = (text.replace("x = [0.0, 38.0]", "x = [0.0, 12.0]").replace("at = [38.0, 1.5]", "at = [12.0, 1.5]")
            .replace("x = [0.5, 19.0]", "x = [0.5, 4.0]").replace("x = [19.0, 37.5]", "x = [8.0, 11.5]")
            .replace("count = 27", "count = 6").replace("t_max = 120.0", "t_max = 40.0"))
    scene = tmp_path / "cf.toml"
    scene.write_text(text)
    out = str(tmp_path / "counterflow.1_2.s01")
    run_jobs([Job("cf", str(scene), RunParams(seed=1, t_max=40.0, trajectories_every=0.1), out)], workers=1)
    df = M.compute_counterflow({"1_2": [out]}, area=(4.0, 8.0, 0.0, 3.0))
    assert len(df) == 1 and df["samples"].iloc[0] > 0
    assert 0.0 <= df["phi"].iloc[0] <= 1.0
    meta = json.load(open(os.path.join(out, "run.json")))
    assert list(M.directions(meta, 12)) == [1.0] * 6 + [-1.0] * 6


def test_rimea09_fails_when_a_guard_fired(tmp_path):
    from postprocess import validation as V

    def run(name, t, guard=None):
        d = _run(tmp_path / name, [t])
        with open(os.path.join(d, "run.json"), "w") as f:
            json.dump({"status": "completed", "completion_time": t, "guards": {"reason": guard}}, f)
        return d
    ok = {"four": [run("f", 140.0)], "two": [run("t", 270.0)]}
    assert V.check_rimea09(ok).passed is True
    fired = {"four": [run("f2", 140.0)], "two": [run("t2", 270.0, guard="speed above the cap")]}
    v = V.check_rimea09(fired)
    assert v.passed is False and "a guard fired in 1 of 2 runs" in v.value and "speed above the cap" in v.note


def test_bottleneck_figure(tmp_path):
    runs = {w: [_run(tmp_path / f"w{w}", list(np.arange(100) / (1.9 * w) + 5))] for w in (0.8, 1.0, 2.5)}
    png = tmp_path / "b.png"
    M.plot_bottleneck(runs, str(png))
    assert png.stat().st_size > 10_000
    assert M.check_bottleneck(runs).value.startswith("MAE ")


@pytest.mark.yade   # loading a sweep table / run.sh checks the YADE build
def test_validate_refuses_a_bad_preset_before_any_run(tmp_path):
    import subprocess
    from conftest import RUN_SH
    for bad, msg in (("paper,peer", "'peer' cannot name a preset"), ("paper,paper", "a preset is named twice")):
        p = subprocess.run([str(RUN_SH), "validate", "--only", "corner", "--preset", bad, "--runs", str(tmp_path / "r"),
                            "--doc", str(tmp_path / "v.md")], capture_output=True, text=True)
        assert p.returncode == 2 and msg in p.stderr, p.stderr
    assert not (tmp_path / "r").exists() and not (tmp_path / "v.md").exists()


def test_validate_puts_a_fake_preset_beside_the_paper(tmp_path, monkeypatch):
    """./run.sh validate --only corner --preset paper,fake with finished runs (hand-made, so
    nothing is simulated): the paper's under RUNS/, the fake preset's under RUNS/fake/; the
    table gets a value and a result column per preset; the fake preset's fail sets the exit code."""
    import argparse
    monkeypatch.setattr(VA, "preset_overrides", lambda p: {} if p == "paper" else {"mass": 70.0})
    root = tmp_path / "runs"
    for sub, turn in (("", 1.8), ("fake", 1.2)):            # turn against straight 2.0 /s: 0.9 and 0.6
        for s in (1, 2, 3):
            _run(root / sub / f"corner.straight.s{s:02d}", list(np.arange(100) / 2.0 + 5))
            _run(root / sub / f"corner.turn.s{s:02d}", list(np.arange(100) / turn + 5))
    doc = tmp_path / "v.md"
    args = argparse.Namespace(only="corner", quick=False, runs=str(root), doc=str(doc), figures=str(tmp_path / "f"),
                              peer=False, peer_venv=None, jobs=1, preset="paper,fake")
    assert VA.cmd_validate(args) == 1
    row = next(ln for ln in doc.read_text().splitlines() if ln.startswith("| Corner |"))
    assert "| straight 2.00 /s, turn 1.80 /s: ratio 0.90 (3 runs each) | pass |" in row
    assert "| straight 2.00 /s, turn 1.20 /s: ratio 0.60 (3 runs each) | **fail** |" in row
    assert row.endswith("| `./run.sh validate --only corner --preset paper,fake` |")
    assert "- **Corner, preset fake** (fail): the turn keeps 0.60" in doc.read_text()
    args.preset = "paper"
    assert VA.cmd_validate(args) == 0
    text = doc.read_text()
    assert "| test | what it checks | criterion (source) | our value | result | command |" in text
    assert "turn 1.80 /s: ratio 0.90 (3 runs each) | pass | `./run.sh validate --only corner` |" in text
