"""Fig. 6 postprocessing (postprocess/fig6.py), checked number by number on hand-made runs."""
import math

import numpy as np
import pandas as pd
import pytest

from conftest import write_run
from evac.cli import main
from postprocess import fig6 as F

INF = math.inf
# (policy, threshold, seed, completion time, sign switches, status)
RUNS = [
    ("A", INF, 1, 20.0, 0, "completed"), ("A", INF, 2, 22.0, 0, "completed"),
    ("A", INF, 3, 24.0, 0, "completed"),
    ("B", 2, 1, 25.0, 5, "completed"), ("B", 2, 2, 27.0, 3, "completed"), ("B", 2, 3, 29.0, 4, "completed"),
    ("B", 5, 1, 19.0, 1, "completed"), ("B", 5, 2, 21.0, 0, "completed"), ("B", 5, 3, 20.0, 2, "completed"),
    ("B", 8, 1, 20.0, 0, "completed"), ("B", 8, 2, 21.0, 0, "completed"), ("B", 8, 3, 20.5, 0, "completed"),
    ("B", 9, 1, 21.0, 1, "completed"), ("B", 9, 2, 22.0, 0, "completed"), ("B", 9, 3, 20.0, 0, "completed"),
    ("B", 9, 4, 40.0, 9, "timeout"),
]


def runs_df():
    return pd.DataFrame([{"run": f"r{k}", "scene": "crossroad", "policy": p, "threshold": float(t),
                          "seed": s, "status": st, "completion_time": ct, "switches": sw,
                          "signature": "x"} for k, (p, t, s, ct, sw, st) in enumerate(RUNS)])


def test_summary_per_condition():
    s = F.compute_fig6_summary(runs_df())
    assert list(s["label"]) == ["static", "T = 2", "T = 5", "T = 8", "T = 9"]
    s = s.set_index("label")
    assert s.loc["static", "mean"] == 22 and s.loc["static", "std"] == pytest.approx(2)
    assert s.loc["static", "sem"] == pytest.approx(2 / math.sqrt(3))
    assert s.loc["T = 5", "mean"] == 20 and s.loc["T = 5", "std"] == pytest.approx(1)
    assert s.loc["T = 5", "sem"] == pytest.approx(1 / math.sqrt(3))
    assert (s.loc["T = 2", "min"], s.loc["T = 2", "max"]) == (25, 29)
    # the timed-out run is not a completion time: counted apart, not averaged
    assert s.loc["T = 9", "n_runs"] == 4 and s.loc["T = 9", "n"] == 3 and s.loc["T = 9", "n_excluded"] == 1
    assert s.loc["T = 9", "mean"] == 21 and s.loc["T = 9", "max"] == 22
    # switching: per trial (all runs) and share of trials with a switch
    assert s.loc["T = 2", "switches_mean"] == 4 and s.loc["T = 2", "switched_share"] == 1
    assert s.loc["T = 5", "switches_mean"] == 1 and s.loc["T = 5", "switched_share"] == pytest.approx(2 / 3)
    assert s.loc["T = 8", "switched_share"] == 0 and s.loc["static", "switches_mean"] == 0
    assert s.loc["T = 9", "switches_mean"] == 2.5 and s.loc["T = 9", "switched_share"] == 0.5


def test_best_threshold_with_its_uncertainty():
    b = F.compute_best(F.compute_fig6_summary(runs_df())).iloc[0]
    assert b["best_threshold"] == 5 and b["best_mean"] == 20
    assert b["best_sem"] == pytest.approx(1 / math.sqrt(3))
    # T = 8 (mean 20.5 <= 20 + 0.577) is as good within one standard error; T = 9 (21) is not
    assert b["within_one_se"] == "5, 8"
    assert b["static_mean"] == 22 and b["gain"] == 2 and b["static_n"] == 3


def test_paired_difference_to_the_static_sign():
    p = F.compute_paired_vs_static(runs_df()).set_index("threshold")
    assert list(p.index) == [2, 5, 8, 9]
    # T = 5: per seed 19-20, 21-22, 20-24 = -1, -1, -4
    assert p.loc[5, "mean"] == -2 and p.loc[5, "std"] == pytest.approx(math.sqrt(3))
    assert p.loc[5, "sem"] == pytest.approx(1) and p.loc[5, "n"] == 3
    assert p.loc[5, "p_value"] == pytest.approx(1 - 2 / math.sqrt(6))   # t = -2, 2 d.o.f.
    assert p.loc[8, "n_identical"] == 1 and p.loc[5, "n_identical"] == 0
    assert p.loc[9, "n"] == 3                    # seed 4 timed out (and A has no seed 4)


def test_identical_runs_give_no_p_value():
    r = runs_df()
    a = r[r["policy"] == "A"].assign(policy="B", threshold=30.0, switches=0)
    p = F.compute_paired_vs_static(pd.concat([r, a])).set_index("threshold")
    assert p.loc[30, "mean"] == 0 and p.loc[30, "n_identical"] == 3 and math.isnan(p.loc[30, "p_value"])


def _write_runs(root, rows, scene="crossroad", friction=0.5):
    for k, (p, t, s, ct, sw, st) in enumerate(rows):
        meta = {"status": st, "scene": scene, "policy": p, "threshold": None if p == "A" else t,
                "seed": s, "completion_time": ct, "evacuated": 75, "n_evacuees": 75,
                "scene_data": {"name": scene, "path": f"/x/{k}.toml"},
                "model": {"friction_coefficient": friction},
                "run": {"seed": s, "policy": p, "threshold": None if p == "A" else t, "dt": 0.01},
                "precision": "double", "wall_s": 1.0, "machine": {"host": "h", "cpu": "c"},
                "signs": {"signs": {"centre": {"switches": sw, "routes": {"1": {"max": 10 + k % 3},
                                                                          "2": {"max": 9}}}}}}
        write_run(root / f"run{k:02d}", meta)


def test_load_sweep_from_run_directories(tmp_path):
    _write_runs(tmp_path, RUNS)
    r = F.load_sweep(tmp_path)
    assert len(r) == len(RUNS)
    a = r[r["policy"] == "A"]
    assert (a["threshold"] == INF).all() and sorted(a["seed"]) == [1, 2, 3]
    F.check_one_setup(r)
    s = F.compute_fig6_summary(r).set_index("label")
    assert s.loc["T = 5", "mean"] == 20 and s.loc["T = 2", "switches_mean"] == 4
    # highest route count per run: 10, 11, 12 for the static runs (k = 0, 1, 2)
    assert s.loc["static", "count_max"] == 12 and s.loc["static", "count_max_mean"] == 11


def test_mixed_setups_are_refused(tmp_path):
    _write_runs(tmp_path / "a", RUNS[:3])
    _write_runs(tmp_path / "b", RUNS[3:6], friction=0.3)
    with pytest.raises(ValueError, match="differ in more than policy, threshold and seed"):
        F.check_one_setup(F.load_sweep(tmp_path))
    _write_runs(tmp_path / "c", RUNS[:1])
    r = F.load_sweep(tmp_path / "a")
    with pytest.raises(ValueError, match="two runs with policy A"):
        F.check_one_setup(pd.concat([r, r.iloc[:1]]))


def test_fig6_command_writes_figure_summary_and_best(tmp_path, capsys):
    _write_runs(tmp_path / "sweep", RUNS)
    out = tmp_path / "res"
    assert main(["fig6", str(tmp_path / "sweep"), "--out", str(out)]) == 0
    assert "best T = 5: 20.00 ± 0.58 s (within one s.e.: T = 5, 8)" in capsys.readouterr().out
    csv = pd.read_csv(out / "fig6_summary.csv", dtype={"threshold": str})
    assert list(csv["threshold"]) == ["inf", "2", "5", "8", "9"]
    assert csv.loc[2, "mean"] == 20 and csv.loc[2, "paired_mean"] == -2
    assert math.isnan(csv.loc[0, "paired_mean"])
    md = (out / "fig6_best.md").read_text()
    assert "**Best threshold: T = 5**" in md and "T = 5, 8." in md
    assert f"`./run.sh fig6 {tmp_path / 'sweep'} --out {out}`" in md
    assert "| T = 9 | 3 (+1 not completed) | 21.00 |" in md
    assert "the fullest route held at most 12 evacuees" in md
    png = (out / "fig6.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 30_000
    from matplotlib import image
    img = image.imread(str(out / "fig6.png"))
    assert img.shape[0] > 800 and img.shape[1] > 1200 and np.std(img[..., :3]) > 0.05


def test_fig6_command_without_runs(tmp_path, capsys):
    assert main(["fig6", str(tmp_path), "--out", str(tmp_path / "o")]) == 2
    assert "no run directories" in capsys.readouterr().err


def test_a_tie_is_reported_as_a_tie():
    r = runs_df()
    t5 = r[r["threshold"] == 5].assign(threshold=6.0)         # T = 6 gives exactly T = 5's times
    t7 = r[r["threshold"] == 5].assign(threshold=7.0)
    b = F.compute_best(F.compute_fig6_summary(pd.concat([r, t5, t7]))).iloc[0]
    assert b["best_threshold"] == 5 and b["n_tied"] == 3 and b["tied"] == "5–7"
    assert b["within_one_se"] == "5–8"


def test_ranges():
    assert F.ranges([30, 12, 13, 14]) == "12–14, 30"
    assert F.ranges([1, 2, 5]) == "1, 2, 5"
    assert F.ranges([1.5, 2]) == "1.5, 2"
