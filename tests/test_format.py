"""The formatting of every report's tables and numbers (postprocess/tables.py)."""
import math

import numpy as np
import pandas as pd
import pytest

from postprocess.tables import DASH, fmt, fmt_pm, markdown_table, missing


def test_missing_values_are_a_dash():
    assert DASH == "–"
    for x in (None, math.nan, np.nan, np.float32("nan"), math.inf, -np.inf, pd.NA):
        assert missing(x) and fmt(x) == "–" and fmt(x, 3, sign=True, kind="g") == "–"
    assert fmt(None, missing_as="") == "" and fmt(math.nan, 1, missing_as="n/a") == "n/a"
    for x in (0, 0.0, -1.5, np.int64(3), np.float64(2.0), "text"):
        assert not missing(x)


def test_numbers_fixed_signed_and_significant():
    assert fmt(3.14159) == "3.14" and fmt(3.14159, 3) == "3.142" and fmt(2.5, 0) == "2"
    assert fmt(np.float64(0.125), 1) == "0.1" and fmt(np.int64(7), 1) == "7.0" and fmt(250, 0) == "250"
    assert fmt(0.5, 2, sign=True) == "+0.50" and fmt(-0.5, 3, sign=True) == "-0.500"
    assert fmt(0.0, 1, sign=True) == "+0.0"
    assert fmt(0.012345, 2, kind="g") == "0.012" and fmt(1234.0, 3, kind="g") == "1.23e+03"
    assert fmt(1e-16, 2, kind="g") == "1e-16"


def test_mean_plus_minus_std():
    assert fmt_pm(11.0, 1.41421) == "11.00 ± 1.41"
    assert fmt_pm(11.0, 1.41421, 2) == "11.00 ± 1.41 (2)"
    assert fmt_pm(-2.5, 0.7071, 2, digits=3, sign=True) == "-2.500 ± 0.707 (2)"
    assert fmt_pm(0.25, 0.1, digits=3, sign=True) == "+0.250 ± 0.100"
    assert fmt_pm(3.0, math.nan, 1) == "3.00 ± – (1)"            # one trial: no std
    assert fmt_pm(math.nan, math.nan, 0) == "– (0)"
    assert fmt_pm(5.0, 1.0, 0) == "– (0)"                        # nothing to average
    assert fmt_pm(5.0, 1.0, math.nan) == "– (0)"
    assert fmt_pm(math.nan, 1.0) == "– ± 1.00"                    # without n: both shown
    assert fmt_pm(np.float64(1.0), np.float64(0.5), np.int64(3)) == "1.00 ± 0.50 (3)"


def test_a_known_table_exactly():
    rows = [["A", 10, fmt(20.0), fmt_pm(20.0, 2.0, 3)],
            ["B", 2, fmt(math.nan), ""]]
    assert markdown_table(rows, ["policy", "n", "mean", "mean ± std (n)"]) == (
        "| policy | n | mean | mean ± std (n) |\n"
        "|---|---|---|---|\n"
        "| A | 10 | 20.00 | 20.00 ± 2.00 (3) |\n"
        "| B | 2 | – |  |")


def test_alignment_escaping_and_row_length():
    t = markdown_table([[1, 2, 3]], ["a", "b", "c"], align=[None, "r", "c"])
    assert t.splitlines()[1] == "|---|---:|:---:|"
    assert markdown_table([], ["a", "b"], align=["l", "right"]).splitlines() == [
        "| a | b |", "|:---|---:|"]                               # no rows: header only
    # a '|' in a cell is escaped; an escaped one is kept as it is
    assert markdown_table([["|Δ|", "\\|x\\|"]], ["a|b", "c"]).splitlines() == [
        "| a\\|b | c |", "|---|---|", "| \\|Δ\\| | \\|x\\| |"]
    assert markdown_table([[2500, "failed: MemoryError"]], ["N", "us", "ratio"]).splitlines()[2] \
        == "| 2500 | failed: MemoryError |  |"                  # short rows: empty cells
    with pytest.raises(ValueError, match="row 0 has 3 cells for 2 columns"):
        markdown_table([[1, 2, 3]], ["a", "b"])
    with pytest.raises(ValueError, match="align has 1 entries for 2 columns"):
        markdown_table([], ["a", "b"], align=["r"])
    with pytest.raises(ValueError, match="unknown alignment 'x'"):
        markdown_table([], ["a"], align=["x"])


def test_the_reports_use_it():
    """Tables of the reports come out of markdown_table (the same header and rule lines)."""
    from evac.workflows.report import format_variations
    from postprocess.sign_activity import format_sign_activity
    act = pd.DataFrame([{"policy": "B", "sign": "left", "trials": 2, "switches_mean": 1.5,
                         "switched_share": 0.5, "redirected_mean": math.nan, "route_max": 17,
                         "route_mean": 5.0}])
    assert format_sign_activity(act) == (
        "| policy | sign | trials | switches (mean) | trials with a switch | redirected (mean) | "
        "largest route count | mean route count |\n"
        "|---|---|---|---|---|---|---|---|\n"
        "| B | left | 2 | 1.5 | 50 % | – | 17 | 5.0 |")
    var = pd.DataFrame([{"variation": "default", "what": "defaults", "A_mean": 30.0, "A_std": 1.0,
                         "B_mean": 29.5, "B_std": 2.0, "gain_mean": -0.5, "gain_sem": 0.25,
                         "gain_p": math.nan, "diff_A": 1.0, "diff_B": 0.5, "switches_B": 0.0,
                         "redirected_B": 3.0, "route_max": 16.0}])
    assert format_variations(var).splitlines()[2] == (
        "| default: defaults | 30.00 ± 1.00 | 29.50 ± 2.00 | -0.50 ± 0.25 | – | 1.00 / 0.50 | "
        "0.00 | 0.0 | 3.0 | 16 |")
