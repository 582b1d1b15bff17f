"""Exposure beside the times in ./run.sh compare (docs/crowd_forces.md): the exposure columns of
postprocess/compare.py from hand-made run directories with known values, missing
crowd_forces shown as missing (never 0), the paired differences, and compare's handling
of run directories made without force sampling."""
from __future__ import annotations

import math
import os

import numpy as np
import pandas as pd
import pytest

from conftest import TSCENES
from evac.workflows import compare as W
from evac.workflows import compare_text as T
from postprocess import compare as P


def forces(peak, above600, above1100, wall, pressure):
    """A run.json crowd_forces with these figures (None: a null peak)."""
    return {"every_s": 0.1, "samples": 10, "rows": 100,
            "peak_contact": None if peak is None else {"f_contact_N": peak, "f_wall_N": 0.0, "agent": 3,
                                                       "t": 1.0, "x": 1.0, "y": 1.0},
            "evacuee_s_above_600N": above600, "evacuee_s_above_1100N": above1100,
            "peak_wall_force_per_m": None if wall is None else {"N_per_m": wall, "wall_body": 1, "t": 2.0,
                                                                "x": 0.0, "y": 0.0, "window_m": 1.0},
            "peak_pressure": None if pressure is None else {"P_per_s2": pressure, "t": 3.0, "x": 0.0, "y": 0.0,
                                                            "density_per_m2": 2.0,
                                                            "velocity_variance_m2_per_s2": pressure / 2}}


def hand_runs(make_run):
    """scenario s: A seeds 1, 2 and B seeds 1, 2 with forces; scenario old: A seeds 1, 2
    without crowd_forces; scenario mixed: A seed 1 with, seed 2 without."""
    agents = pd.DataFrame({"agent": [0, 1], "t_exit": [5.0, 10.0]})
    spec = [("s", "A", 1, 10.0, forces(1000.0, 2.0, 0.5, 800.0, 1.0)),
            ("s", "A", 2, 12.0, forces(1400.0, 4.0, 0.0, 1200.0, 3.0)),
            ("s", "B", 1, 9.0, forces(1500.0, 5.0, 1.0, 900.0, None)),     # no dense point: P = 0
            ("s", "B", 2, 11.0, forces(1700.0, 6.5, 1.5, None, 2.0)),      # no wall contact: 0 N/m
            ("old", "A", 1, 10.0, None), ("old", "A", 2, 11.0, None),
            ("mixed", "A", 1, 10.0, forces(900.0, 1.0, 0.0, 500.0, 0.5)), ("mixed", "A", 2, 10.0, None)]
    dirs, labels = [], {}
    for sc, pol, seed, comp, cf in spec:
        meta = {"status": "completed", "policy": pol, "seed": seed, "scene_path": f"{sc}.toml",
                "completion_time": comp, "model": {}}
        if cf is not None:
            meta["crowd_forces"] = cf
        d = make_run(f"{sc}.{pol}.s{seed:02d}", meta, agents=agents)
        dirs.append(d)
        labels[str(d)] = {"scenario": sc, "condition": P.MAIN}
    return P.load_runs(dirs, labels)


def test_exposure_columns_from_hand_made_runs(make_run):
    runs = hand_runs(make_run)
    r = runs.set_index(["scenario", "policy", "seed"])
    assert r.loc[("s", "A", 1), ["peak_contact", "above_600", "above_1100", "peak_wall", "peak_pressure"]
                 ].tolist() == [1000.0, 2.0, 0.5, 800.0, 1.0]
    assert bool(r.loc[("s", "A", 1), "forces"])
    assert r.loc[("s", "B", 1), "peak_pressure"] == 0.0 and r.loc[("s", "B", 2), "peak_wall"] == 0.0
    old = r.loc[("old", "A", 1)]          # without crowd_forces: missing, not 0
    assert not bool(old["forces"])
    assert all(math.isnan(old[k]) for k in P.EXPOSURE)
    res = P.compute_results(runs).set_index(["scenario", "policy"])
    a = res.loc[("s", "A")]
    assert a["forces_n"] == 2
    assert a["peak_contact_mean"] == pytest.approx(1200.0)
    assert a["peak_contact_std"] == pytest.approx(math.sqrt(2) * 200.0)   # sample std of 1000, 1400
    assert a["above_600_mean"] == pytest.approx(3.0) and a["above_1100_mean"] == pytest.approx(0.25)
    assert a["peak_wall_mean"] == pytest.approx(1000.0) and a["peak_pressure_mean"] == pytest.approx(2.0)
    b = res.loc[("s", "B")]
    assert b["peak_wall_mean"] == pytest.approx(450.0) and b["peak_pressure_mean"] == pytest.approx(1.0)
    assert res.loc[("old", "A"), "forces_n"] == 0 and math.isnan(res.loc[("old", "A"), "above_600_mean"])
    m = res.loc[("mixed", "A")]           # the mean over the runs that have forces only
    assert m["forces_n"] == 1 and m["n"] == 2 and m["peak_contact_mean"] == 900.0
    assert m["completion_mean"] == 10.0


def test_missing_crowd_forces_is_shown_as_missing(make_run):
    runs = hand_runs(make_run)
    table = P.format_exposure(P.compute_results(runs))
    lines = {tuple(c.strip() for c in ln.strip("|").split("|")[:2]): ln for ln in table.splitlines()[2:]}
    assert "| s | A | 2 of 2 | 11.00 ± 1.41 | 1200 ± 283 | 3.0 ± 1.4 | 0.2 ± 0.4 | 1000 ± 283 | 2.00 ± 1.41 | 1.0 |" \
        in table
    old = lines[("old", "A")]
    cells = [c.strip() for c in old.strip("|").split("|")]
    assert cells[2:4] == ["0 of 2", "10.50 ± 0.71"] and cells[4:] == ["missing"] * (len(P.EXPOSURE) + 1)
    assert "| mixed | A | 1 of 2 | 10.00 ± 0.00 | 900 ± – |" in lines[("mixed", "A")] + " "
    # the reading says so too, and gives A's figures where they exist
    paired = P.compute_paired(runs)
    ep = P.compute_paired(runs, metrics=P.EXPOSURE_PAIRED)
    assert "missing" in T.exposure_reading(P.compute_results(runs), paired, ep, "old")
    text = T.exposure_reading(P.compute_results(runs), paired, ep, "s")
    assert "peak contact force 1200 ± 283 N" in text and "3.0 ± 1.4 evacuee-s above 600 N" in text


def test_paired_exposure_differences_and_the_faster_but_harder_flag(make_run):
    runs = hand_runs(make_run)
    ep = P.compute_paired(runs, metrics=P.EXPOSURE_PAIRED)
    b = ep[(ep["scenario"] == "s") & (ep["policy"] == "B")].set_index("metric")
    assert b.loc["peak_contact", "diff_mean"] == pytest.approx(400.0)       # +500, +300
    assert b.loc["above_600", "diff_mean"] == pytest.approx(2.75)           # +3, +2.5
    assert b.loc["peak_wall", "diff_mean"] == pytest.approx(-550.0)         # +100, -1200
    assert b.loc["above_600", "n_pairs"] == 2 and math.isnan(b.loc["above_600", "gap_closed"])
    # the old scenario has no B and its A no forces: no rows; a policy with missing forces no pairs
    assert ep[ep["scenario"] == "old"].empty
    txt = P.format_paired_exposure(ep, P.EXPOSURE_PAIRED)
    assert "| s | B | +400 [" in txt and "(2)" in txt
    # faster (CI of the completion difference below 0) and harder: B is 1 s faster in both seeds
    rows = []
    for k, (ta, tb, ea, eb) in enumerate([(10, 9, 2.0, 5.0), (12, 11, 4.0, 6.5), (11, 10.1, 3.0, 6.1)]):
        for pol, t, e in (("A", ta, ea), ("B", tb, eb)):
            rows.append({"scenario": "s", "condition": P.MAIN, "policy": pol, "seed": k + 1,
                         "status": "completed", "completion": t, "mean_exit": t / 2,
                         "completion_bound": np.nan, "mean_bound": np.nan, "switches": 0.0,
                         "n_evacuees": 2, "evacuated": 2, "run": f"{pol}{k}", "forces": True,
                         "peak_contact": 1000.0, "above_600": e, "above_1100": 0.0, "peak_wall": 1.0,
                         "peak_pressure": 1.0, "peak_contact_t": 2.0})
    fr = pd.DataFrame(rows, columns=P.RUN_COLUMNS)
    text = T.exposure_reading(P.compute_results(fr), P.compute_paired(fr),
                              P.compute_paired(fr, metrics=P.EXPOSURE_PAIRED), "s")
    assert "Faster than A but squeezing harder: B (-0.97 s, +2.9 evacuee-s above 600 N [" in text
    # the same times with exposure differences +1, -1, 0: no measurable change, said so
    fr.loc[fr["policy"] == "B", "above_600"] = fr.loc[fr["policy"] == "A", "above_600"].to_numpy() + [1.0, -1.0, 0.0]
    text = T.exposure_reading(P.compute_results(fr), P.compute_paired(fr),
                              P.compute_paired(fr, metrics=P.EXPOSURE_PAIRED), "s")
    assert "squeezing" not in text and "no measurable change" in text and "B (-0.97 s)" in text


@pytest.mark.yade
def test_runs_without_forces_are_stale_refused_or_rerun(tmp_path):
    """A compare run directory made without force sampling is stale for compare (which
    samples forces): refused with a message naming the fix, and with --rerun-stale removed
    so that it is run again; with --set forces_every=0 it is complete as it is."""
    from evac.model.scene import load_scene
    from evac.run.simulation import simulate
    scene_path = os.path.join(TSCENES, "crossroad_small.toml")
    root = str(tmp_path / "runs")
    jobs0, _ = W.build_jobs([scene_path], ["A"], 1, root, run_over={"forces_every": 0.0}, t_max=0.5)
    simulate(load_scene(scene_path), jobs0[0].run, jobs0[0].out_dir)
    assert W.stale_runs(jobs0, {}) == []                  # forces_every=0: complete, exposure missing
    jobs, _ = W.build_jobs([scene_path], ["A"], 1, root, run_over={"forces_every": W.FORCES_EVERY}, t_max=0.5)
    assert jobs[0].out_dir == jobs0[0].out_dir and jobs[0].run.forces_every == 0.1
    assert W.stale_runs(jobs, {}) == [jobs[0].out_dir] and W.without_forces(jobs[0].out_dir, jobs[0])
    with pytest.raises(W.UsageError, match="without force sampling.*--rerun-stale"):
        W.check_not_stale(jobs, {}, root)
    assert os.path.isdir(jobs[0].out_dir)
    W.check_not_stale(jobs, {}, root, rerun=True)
    assert not os.path.exists(jobs[0].out_dir)


def test_compare_samples_forces_unless_told_otherwise():
    from evac.cli import parser
    args = parser().parse_args(["compare", "--quick"])
    assert W.check_args(args)["run_over"] == {"forces_every": W.FORCES_EVERY}
    args = parser().parse_args(["compare", "--quick", "--set", "forces_every=0"])
    assert W.check_args(args)["run_over"] == {"forces_every": "0"}
