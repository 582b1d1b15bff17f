"""Table 2 postprocessing (docs/model.md §8), checked number by number on a hand-made table."""
import math

import numpy as np
import pandas as pd
import pytest

from postprocess import table2 as T2
from postprocess.tables import fmt_pm

S2 = math.sqrt(2.0)
# completion times of exits 1..6 per (policy, seed)
TIMES = {
    ("A", 1): [10, 14, 7, 11, 10, 13],
    ("A", 2): [12, 16, 9, 8, 11, 12],
    ("B", 1): [12, 12, 9, 10, 11, 11],
    ("B", 2): [13, 11, 10, 10, 12, 12],
}


def long_df():
    rows = []
    for (p, s), ts in TIMES.items():
        for k, t in enumerate(ts):
            rows.append({"policy": p, "seed": s, "exit": str(k + 1),
                         "completion_time": float(t), "evacuated": 40})
    return pd.DataFrame(rows)


def test_paper_values():
    p = T2.PAPER_TABLE2.set_index("exit")
    assert p.loc["2", "A"] == 14.37 and p.loc["3", "B"] == 9.36
    # the printed differences follow from the printed table
    for _, r in T2.PAPER_DIFFERENCES.iterrows():
        for pol in "AB":
            assert abs(p.loc[r["upper"], pol] - p.loc[r["lower"], pol]) == pytest.approx(r[pol])
    assert T2.PAPER_OVERALL == {"A": 14.37, "B": 12.12}


def test_table2_means_stds_n():
    t = T2.compute_table2(long_df()).set_index("exit")
    assert list(t.index) == ["1", "2", "3", "4", "5", "6"]
    np.testing.assert_allclose(t["A_mean"], [11, 15, 8, 9.5, 10.5, 12.5])
    np.testing.assert_allclose(t["A_std"], [S2, S2, S2, 3 / S2, 1 / S2, 1 / S2])
    np.testing.assert_allclose(t["B_mean"], [12.5, 11.5, 9.5, 10, 11.5, 11.5])
    np.testing.assert_allclose(t["B_std"], [1 / S2, 1 / S2, 1 / S2, 0, 1 / S2, 1 / S2])
    assert list(t["A_n"]) == [2] * 6 and list(t["B_n"]) == [2] * 6
    assert t.loc["4", "label"] == "lower centre"
    assert t.loc["1", "paper_A"] == 10.83 and t.loc["6", "paper_B"] == 11.57


def test_differences_per_trial_and_of_means():
    d = T2.compute_differences(long_df()).set_index("crossroad")
    assert list(d.index) == ["left", "centre", "right"]
    # A per trial: left |10-14|=4, |12-16|=4; centre |7-11|=4, |9-8|=1; right 3, 1
    np.testing.assert_allclose(d["A_mean"], [4, 2.5, 2])
    np.testing.assert_allclose(d["A_std"], [0, 3 / S2, 2 / S2])
    np.testing.assert_allclose(d["A_diff_of_means"], [4, 1.5, 2])
    # B per trial: left 0, 2; centre 1, 0; right 0, 0
    np.testing.assert_allclose(d["B_mean"], [1, 0.5, 0])
    np.testing.assert_allclose(d["B_std"], [S2, 1 / S2, 0])
    np.testing.assert_allclose(d["B_diff_of_means"], [1, 0.5, 0])
    assert list(d["A_n"]) == [2, 2, 2]
    np.testing.assert_allclose(d["paper_A"], [3.54, 3.52, 2.44])
    np.testing.assert_allclose(d["paper_B"], [0.25, 0.70, 0.36])


def test_overall_and_paired_gain():
    per = T2.overall_per_trial(long_df()).set_index(["policy", "seed"])["overall"]
    assert per.to_dict() == {("A", 1): 14, ("A", 2): 16, ("B", 1): 12, ("B", 2): 13}
    o = T2.compute_overall(long_df()).set_index("quantity")
    assert o.loc["A", "mean"] == 15 and o.loc["A", "std"] == pytest.approx(S2)
    assert o.loc["B", "mean"] == 12.5 and o.loc["B", "std"] == pytest.approx(1 / S2)
    g = o.loc["B - A (paired)"]
    # paired: seed 1: 12-14 = -2; seed 2: 13-16 = -3
    assert g["mean"] == pytest.approx(-2.5)
    assert g["std"] == pytest.approx(1 / S2)
    assert g["sem"] == pytest.approx(0.5)
    assert g["n"] == 2
    # t = -2.5/0.5 = -5 with 1 degree of freedom (Cauchy): p = 1 - 2 atan(5)/pi
    pytest.importorskip("scipy")
    assert g["p_value"] == pytest.approx(1 - 2 * math.atan(5) / math.pi, rel=1e-9)
    assert g["paper"] == pytest.approx(12.12 - 14.37)
    assert o.loc["A", "paper"] == 14.37


def test_pairing_uses_common_seeds_and_skips_missing_exit():
    df = long_df()
    extra = df[(df.policy == "A") & (df.seed == 1)].assign(seed=3, completion_time=100.0)
    df = pd.concat([df, extra], ignore_index=True)
    # an exit nobody used: NaN, skipped in max and in its own statistics
    df.loc[(df.policy == "B") & (df.seed == 2) & (df.exit == "2"), "completion_time"] = np.nan
    o = T2.compute_overall(df).set_index("quantity")
    assert o.loc["A", "n"] == 3 and o.loc["A", "mean"] == pytest.approx(130 / 3)
    assert o.loc["B - A (paired)", "n"] == 2
    assert o.loc["B - A (paired)", "mean"] == pytest.approx(-2.5)
    t = T2.compute_table2(df).set_index("exit")
    assert t.loc["2", "B_n"] == 1 and t.loc["2", "B_mean"] == 12 and math.isnan(t.loc["2", "B_std"])
    d = T2.compute_differences(df).set_index("crossroad")
    assert d.loc["left", "B_n"] == 1 and d.loc["left", "B_mean"] == 0
    with pytest.raises(ValueError, match="same policy, seed"):
        T2.compute_differences(pd.concat([df, df]))


def test_load_exits_from_run_dirs(tmp_path, make_run):
    for (p, s), ts in TIMES.items():
        ct = ["" if (p, s, k) == ("B", 2, 5) else str(t) for k, t in enumerate(ts)]
        lines = ["exit,evacuated,completion_time"] + [
            f"{k + 1},{0 if c == '' else 40},{c}" for k, c in enumerate(ct)]
        status = "timeout" if (p, s) == ("A", 2) else "completed"
        make_run(f"sweep/{p}_{s}", {"policy": p, "seed": s, "status": status},
                 exits="\n".join(lines) + "\n")
    make_run("sweep/no_exits", {"policy": "A", "seed": 9, "status": "failed"})  # not a table run
    df = T2.load_exits(tmp_path / "sweep")
    assert len(df) == 24
    assert set(df["exit"]) == {"1", "2", "3", "4", "5", "6"}
    r = df[(df.policy == "A") & (df.seed == 2) & (df.exit == "4")].iloc[0]
    assert r["completion_time"] == 8 and r["status"] == "timeout" and r["evacuated"] == 40
    r = df[(df.policy == "B") & (df.seed == 2) & (df.exit == "6")].iloc[0]
    assert math.isnan(r["completion_time"]) and r["evacuated"] == 0
    only = T2.load_exits(T2.find_runs(tmp_path), statuses=("completed",))
    assert len(only) == 18 and not ((only.policy == "A") & (only.seed == 2)).any()
    text = T2.report(df)
    assert "A/seed 2: timeout" in text


def test_markdown_cells():
    df = long_df()
    md = T2.format_markdown(T2.compute_table2(df), T2.compute_differences(df),
                            T2.compute_overall(df))
    assert "| 1 upper left | 11.00 ± 1.41 (2) | 12.50 ± 0.71 (2) | 10.83 | 12.12 |" in md
    assert "| centre (3/4) | 2.50 ± 2.12 (2) [1.50] | 0.50 ± 0.71 (2) [0.50] | 3.52 | 0.70 |" in md
    p = "0.126" if T2.compute_overall(df)["p_value"].notna().any() else "–"
    assert f"| B - A (paired) | -2.50 ± 0.71 (2) | 0.50 | {p} | -2.25 |" in md
    assert fmt_pm(float("nan"), float("nan"), 0) == "– (0)"
    assert fmt_pm(3.0, float("nan"), 1) == "3.00 ± – (1)"


def test_shared_options_are_defined_once():
    """--set, --jobs, --trials come from evac/workflows/options.py: one help text and
    default wherever they appear, and repeated --set never leaks into the next parse."""
    from evac.cli import parser
    p = parser()
    a = p.parse_args(["table2", "--set", "friction_coefficient=0.3", "--set", "count=route",
                      "--jobs", "3"])
    assert a.set == ["friction_coefficient=0.3", "count=route"] and a.jobs == 3 and a.trials == 10
    assert p.parse_args(["table2"]).set == [] and p.parse_args(["report"]).jobs is None
    assert p.parse_args(["simulate", "s.toml", "--out", "o", "--set", "seed=2"]).set == ["seed=2"]
    assert p.parse_args(["report", "--trials", "4"]).trials == 4
    subs = next(a for a in p._actions if a.dest == "command").choices

    def option(cmd, flag):
        return next(x for x in subs[cmd]._actions if flag in x.option_strings)
    for flag, cmds in (("--set", ("simulate", "table2")), ("--jobs", ("table2", "report")),
                       ("--trials", ("table2", "report"))):
        helps = {(option(c, flag).help, repr(option(c, flag).default)) for c in cmds}
        assert len(helps) == 1, (flag, helps)
