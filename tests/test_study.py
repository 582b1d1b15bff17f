"""The speed/accuracy study (docs/speed_accuracy.md): its plan, the paired statistics of
postprocess/speed_accuracy.py on hand-made data, and a small study end to end."""
import json
import math
import os

import numpy as np
import pandas as pd
import pytest

from conftest import LSHAPE, ROOT, STUDY_SCENES
from evac.workflows import study
from evac.model.params import RunParams
from postprocess import speed_accuracy as sa


# ------------------------------------------------------------------ plan
def test_settings_vary_one_thing_at_a_time():
    sets = study.study_settings()
    labels = [s.label for s in sets]
    assert labels[0] == "default"
    assert len(labels) == len(set(labels)) == 1 + 5 + 3 + 3 + 1
    for s in sets:
        assert s.label == sa.setting_label(s.dt, s.precision, s.every)
        n_changed = (s.dt != 0.01) + (s.precision != "double") + (s.every != 1)
        assert n_changed <= 1 or (s.dt, s.every) in study.COMBOS
    assert "dt=0.001" in labels and "mpfr150" in labels and "every=10" in labels
    assert sa.varied_of(0.005, "double", 2) == "combined" and sa.varied_of(0.01, "double", 1) == "default"


def test_default_dt_and_scenes_come_from_the_model_and_scenes():
    assert study.DEFAULT_DT == sa.DEFAULT_DT == RunParams().dt == 0.01
    paths = {c["scene"] for c in study.guard_conditions()}
    assert all(os.path.isfile(p) for p in paths)
    assert not any(os.path.abspath(p).startswith(os.path.join(ROOT, "tests")) for p in paths)
    assert {os.path.join(STUDY_SCENES, f) for f in ("dense_room.toml", "dense_room_half.toml",
                                                    "dense_crossroad.toml")} <= paths


def test_trajectory_sampling_is_a_whole_number_of_steps():
    for dt in study.DTS:
        k = study.TRAJ_EVERY / dt
        assert abs(k - round(k)) < 1e-9


def test_full_plan(tmp_path):
    jobs = study.plan(str(tmp_path), study.FULL,
                      available=["double", "longdouble", "float128", "mpfr150"])
    by = {}
    for j in jobs:
        scene, setting, _ = j.name.split("/")
        by.setdefault((scene, setting), []).append(j)
    # crossroad: 10 settings x 12 seeds + 3 builds x 4 seeds; corridor 10 x 10 + 2 x 3
    assert len(jobs) == 10 * 12 + 3 * 4 + 10 * 10 + 2 * 3
    assert ("corridor", "mpfr150") not in by and len(by[("crossroad", "mpfr150")]) == 4
    assert len({j.out_dir for j in jobs}) == len(jobs)
    for j in jobs:
        assert isinstance(j.run, RunParams) and j.run.trajectories_every == study.TRAJ_EVERY
        # beyond the stable limit (0.01698 s) only with the explicit override
        assert j.run.allow_unstable_dt == (j.run.dt > 0.017)
    assert [j.run.seed for j in jobs] == sorted(j.run.seed for j in jobs)   # seed-major
    assert study.plan(str(tmp_path), study.FULL, available=["double"])[0].precision == "double"


# ------------------------------------------------------------------ statistics
def _runs():
    """Two seeds' worth of hand-made runs: reference, default and a 'dt=0.02' setting."""
    rows = []
    ref_evac = {1: 10.0, 2: 11.0, 3: 12.0}
    shift = {"dt=0.001": [0.0, 0.0, 0.0], "default": [0.1, 0.3, 0.2], "dt=0.02": [0.5, 0.4, 0.6]}
    dts = {"dt=0.001": 0.001, "default": 0.01, "dt=0.02": 0.02}
    cpu = {"dt=0.001": 10.0, "default": 1.0, "dt=0.02": 0.5}
    for setting, sh in shift.items():
        for k, seed in enumerate((1, 2, 3)):
            rows.append({"scene": "s", "setting": setting, "varied": sa.varied_of(dts[setting], "double", 1),
                         "dt": dts[setting], "precision": "double", "every": 1, "seed": seed,
                         "status": "completed", "reason": "", "n": 10, "evacuated": 10,
                         "completion_time": 20.0 + seed + 2 * sh[k], "wall_s": 2 * cpu[setting],
                         "steps": 1, "us_per_evacuee_step": 1.0, "stable_dt": 0.017,
                         "mean_evac_time": ref_evac[seed] + sh[k],
                         "exit:1": 15.0 + sh[k], "exit:2": 16.0 - sh[k],
                         "cpu_s": cpu[setting] * (1 + 0.1 * k), "guard_us": 0.1,
                         "guard_max_speed": 2.0, "run": ""})
    return pd.DataFrame(rows)


def test_paired_errors_and_summary_by_hand():
    runs = _runs()
    ref = sa.reference_label(runs)
    assert ref == "dt=0.001"
    paired = sa.compute_paired(runs, ref)
    d = paired[paired["setting"] == "default"].sort_values("seed")
    assert d["d_mean_evac"].tolist() == pytest.approx([0.1, 0.3, 0.2])
    assert d["d_completion"].tolist() == pytest.approx([0.2, 0.6, 0.4])
    assert d["exit_mae"].tolist() == pytest.approx([0.1, 0.3, 0.2])     # |+s| and |-s|
    assert d["cpu_ratio"].tolist() == pytest.approx([10.0, 10.0, 10.0])
    summ = sa.compute_summary(runs, paired, ref).set_index("setting")
    r = summ.loc["default"]
    assert r["mean_evac_bias"] == pytest.approx(0.2)
    assert r["mean_evac_sd"] == pytest.approx(0.1)
    assert r["mean_evac_sem"] == pytest.approx(0.1 / math.sqrt(3))
    assert r["mean_evac_rms"] == pytest.approx(math.sqrt((0.01 + 0.09 + 0.04) / 3))
    # t = 0.2 / (0.1 / sqrt 3) = 3.464 with 2 degrees of freedom: p = 0.0742
    assert r["mean_evac_p"] == pytest.approx(0.0742, abs=2e-4)
    assert r["mean_evac_sigma_seed"] == pytest.approx(1.0)          # reference 10, 11, 12
    assert r["mean_evac_seeds_paired"] == math.ceil((2.8 * 0.1 / 0.2) ** 2) == 2
    assert r["mean_evac_seeds_unpaired"] == 392            # 2 (2.8 x 1.0 / 0.2)^2
    assert r["completion_bias"] == pytest.approx(0.4)
    assert r["speedup_cpu"] == pytest.approx(1.0)
    assert summ.loc["dt=0.02", "speedup_cpu"] == pytest.approx(2.0)
    assert summ.loc["dt=0.02", "unstable"] and not summ.loc["default", "unstable"]
    assert summ.loc["dt=0.001", "mean_evac_rms"] == 0.0
    assert summ.loc["default", "cpu_s"] == pytest.approx(1.1)       # median of 1.0, 1.1, 1.2


def test_failed_runs_are_counted_not_compared():
    runs = _runs()
    runs.loc[(runs["setting"] == "dt=0.02") & (runs["seed"] == 2), "status"] = "failed"
    ref = sa.reference_label(runs)
    paired = sa.compute_paired(runs, ref)
    summ = sa.compute_summary(runs, paired, ref).set_index("setting")
    assert summ.loc["dt=0.02", "n_failed"] == 1 and summ.loc["dt=0.02", "mean_evac_n"] == 2
    assert summ.loc["dt=0.02", "mean_evac_bias"] == pytest.approx(0.55)
    rec = sa.recommend(summ.reset_index()).set_index("setting")
    assert not rec.loc["dt=0.02", "acceptable"]


def test_trajectory_distance():
    a = pd.DataFrame({"t": [0.0, 0.0, 0.2, 0.2, 0.4], "agent": [0, 1, 0, 1, 0],
                      "x": [0.0, 1.0, 0.0, 1.0, 0.0], "y": [0.0, 0.0, 0.0, 0.0, 0.0]})
    b = pd.DataFrame({"t": [0.0, 0.0, 0.2, 0.4, 0.4], "agent": [0, 1, 0, 0, 1],
                      "x": [0.0, 1.0, 0.3, 3.0, 9.0], "y": [0.0, 0.0, 0.4, 4.0, 9.0]})
    d = sa.compute_trajectory_distance(a, b).set_index("t")
    assert d.loc[0.0, "mean_distance"] == 0.0 and d.loc[0.0, "n_common"] == 2
    assert d.loc[0.2, "mean_distance"] == pytest.approx(0.5) and d.loc[0.2, "n_common"] == 1
    assert d.loc[0.4, "max_distance"] == pytest.approx(5.0) and d.loc[0.4, "n_common"] == 1


def test_recommend_picks_the_cheapest_acceptable():
    runs = _runs()
    ref = sa.reference_label(runs)
    summ = sa.compute_summary(runs, sa.compute_paired(runs, ref), ref)
    rec = sa.recommend(summ)
    assert rec["acceptable"].iloc[0]
    ok = rec[rec["acceptable"]]
    assert list(ok["speedup_cpu"]) == sorted(ok["speedup_cpu"], reverse=True)
    assert "dt=0.02" not in set(ok["setting"])          # above the stable limit


def test_report_numbers_come_from_the_runs():
    """Workers, cores, the pseudo-forces' reach and the one-contact and wall limits are
    read from the runs (run.json's model and stable_dt), not written into the text."""
    runs = _runs()
    runs["cpu_s_total"] = 20.0                       # 9 runs: 180 s = 3 min of CPU time
    runs["started_at"] = [float(k // 3) for k in range(len(runs))]     # three at a time
    runs["finished_at"] = runs["started_at"] + 0.5
    runs["stable_dt_contact"], runs["stable_dt_wall"], runs["reach"] = 0.0321, 0.0654, 1.25
    ref = sa.reference_label(runs)
    paired = sa.compute_paired(runs, ref)
    summ = sa.compute_summary(runs, paired, ref)
    text = sa.format_report(summ, paired, runs, n_jobs=9)
    assert "(with 3 workers)" in text and "3.0 min (1.0 min on 3 cores)" in text
    assert "A_h + r = 1.25 m" in text
    assert "one evacuee-evacuee contact alone allows 0.0321 s, an evacuee-wall contact 0.0654 s" in text
    text = sa.format_report(summ, paired, runs, n_jobs=9, workers=1)
    assert "(with 1 worker)" in text and "3.0 min on 1 cores" in text


def test_precision_verdict_follows_the_measurements():
    summary = pd.DataFrame({"setting": ["dt=0.001", "dt=0.02"], "varied": ["dt", "dt"],
                            "dist_2s": [0.0, 0.1], "dist_5s": [0.0, 0.5], "dist_10s": [0.0, 1.0]})

    def verdict(distance, d_time, cost):
        prec = pd.DataFrame({"max_distance": [distance], "max_d_mean_evac": [d_time],
                             "max_d_completion": [0.0], "cpu_ratio": [cost]})
        return sa.precision_verdict(prec, summary, ref="dt=0.001")
    v = verdict(1e-10, 0.0, 13.0)       # the reference's own zero distance is not a time-step effect
    assert "many orders of magnitude below" in v and v.endswith("No reason to leave double.")
    assert "several times more" in v
    v = verdict(1e-3, 0.0, 13.0)        # within three orders of magnitude of dt = 0.02's 0.1 m
    assert "reaches 0.001 m, against 0.1 m" in v and "No reason" not in v
    v = verdict(1e-10, 0.05, 13.0)      # evacuation times move by more than a step
    assert "changes the evacuation times by up to 0.05 s" in v and "No reason" not in v
    v = verdict(1e-10, 0.0, 1.0)
    assert "cost 1.0x double" in v and "No reason" not in v


# ------------------------------------------------------------------ end to end
@pytest.mark.yade
def test_small_study_end_to_end(tmp_path):
    """A custom study on the 10-evacuee L-shaped scene: 2 seeds, dt 0.01 and 0.005 s
    (reference), behaviour_every 1 and 2; report, table and figure written; a second
    call resumes (skips every run)."""
    from evac.cli import main
    root = tmp_path / "runs"
    argv = ["study", "--scene", LSHAPE,
            "--seeds", "2", "--dts", "0.01,0.005", "--every", "1,2", "--root", str(root),
            "--workers", "2"]
    assert main(argv) == 0
    summ = pd.read_csv(root / "speed_accuracy.csv")
    assert set(summ["setting"]) == {"default", "dt=0.005", "every=2"}
    assert (summ["n_completed"] == 2).all()
    s = summ.set_index("setting")
    assert s.loc["dt=0.005", "mean_evac_rms"] == 0.0            # the reference itself
    assert s.loc["default", "mean_evac_n"] == 2
    assert np.isfinite(s.loc["default", "mean_evac_bias"])
    assert (s["cpu_s"] > 0).all()
    assert s.loc["default", "cpu_s"] < s.loc["dt=0.005", "cpu_s"]   # half the steps
    text = (root / "speed_accuracy.md").read_text()
    assert "./run.sh study --scene tests/scenes/lshape.toml --seeds 2" in text
    assert "| default |" in text and "Recommendation" in text
    assert (root / "speed_accuracy.png").stat().st_size > 20000
    extra = json.loads(next(root.rglob("study.json")).read_text())
    assert extra["guards"]["reason"] is None and extra["guards"]["cpu_s"] > 0
    mtime = (root / "lshape" / "default" / "seed01" / "run.json").stat().st_mtime
    assert main(argv) == 0                                      # resumes: nothing re-run
    assert (root / "lshape" / "default" / "seed01" / "run.json").stat().st_mtime == mtime


@pytest.mark.slow
@pytest.mark.yade
def test_quick_study(tmp_path):
    from evac.cli import main
    root = tmp_path / "q"
    assert main(["study", "--quick", "--root", str(root)]) == 0
    summ = pd.read_csv(root / "speed_accuracy.csv").set_index("setting")
    assert "longdouble" in summ.index and "dt=0.04" in summ.index
    assert summ.loc["dt=0.0025", "mean_evac_rms"] == 0.0
    # round-off of the precision build is far below any time-step effect
    assert abs(summ.loc["longdouble", "mean_evac_bias"] - summ.loc["default", "mean_evac_bias"]) < 0.011
