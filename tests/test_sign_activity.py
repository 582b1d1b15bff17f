"""Sign activity and exit-flow summaries (postprocess), on hand-made data."""
import numpy as np
import pandas as pd
import pytest

from conftest import write_run
from postprocess.sign_activity import compute_sign_activity, format_sign_activity, load_sign_summaries


def _run(tmp_path, name, policy, seed, switches, routes):
    signs = {"signs": {"left": {"switches": switches, "redirected": 2 * switches, "decided": 40,
                                "routes": {"1": routes[0], "2": routes[1]}}}}
    return write_run(tmp_path / name, {"policy": policy, "seed": seed, "signs": signs})


def test_sign_activity_by_hand(tmp_path):
    def r(mx, mean):
        return {"max": mx, "mean": mean, "share_above_threshold": 0.0}
    dirs = [_run(tmp_path, "b1", "B", 1, 0, [r(10, 4.0), r(12, 6.0)]),
            _run(tmp_path, "b2", "B", 2, 3, [r(17, 8.0), r(9, 2.0)]),
            _run(tmp_path, "a1", "A", 1, 0, [r(11, 5.0), r(13, 7.0)])]
    df = load_sign_summaries(dirs)
    assert len(df) == 6 and set(df["route"]) == {"1", "2"}
    act = compute_sign_activity(df).set_index("policy")
    b = act.loc["B"]
    assert b["trials"] == 2
    assert b["switches_mean"] == pytest.approx(1.5)
    assert b["switched_share"] == pytest.approx(0.5)
    assert b["redirected_mean"] == pytest.approx(3.0)
    assert b["route_max"] == 17
    assert b["route_mean"] == pytest.approx((4 + 6 + 8 + 2) / 4)
    assert act.loc["A", "switches_mean"] == 0 and act.loc["A", "route_max"] == 13
    text = format_sign_activity(compute_sign_activity(df))
    assert "| B | left | 2 | 1.5 | 50 % | 3.0 | 17 | 5.0 |" in text
    assert text.splitlines()[:2] == [
        "| policy | sign | trials | switches (mean) | trials with a switch | redirected (mean) "
        "| largest route count | mean route count |", "|---|---|---|---|---|---|---|---|"]


def test_exit_flow_by_hand(make_run):
    from evac.workflows.report import compute_exit_flow
    d = make_run("r", {"policy": "A", "seed": 1},
                 agents=pd.DataFrame({"agent": range(6), "exit": ["1", "1", "1", "1", "2", None],
                                      "t_exit": [2.0, 3.0, 4.0, 6.0, 5.0, np.nan]}))
    flow = compute_exit_flow([str(d)])
    assert list(flow["exit"]) == ["1"]            # exit 2 has a single evacuee: no flow
    assert flow["flow"][0] == pytest.approx(3 / 4.0)
