"""Fig. 9 (postprocess/fig9.py): snapshot, sign state, counts and drawing, on hand-made
tables and run directories (no YADE)."""

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
import pytest
from matplotlib.colors import to_rgba
from matplotlib.patches import FancyArrow

from conftest import CORRIDOR, write_run as write_run_dir
from evac.cli import main
from evac.model.scene import load_scene
from evac.run import rundir
from postprocess import fig9 as F


def traj(times, per_t):
    """per_t: list of (agent, x, y, target) rows repeated at each time."""
    rows = [{"t": t, "agent": a, "x": x + t, "y": y, "vx": 1.0, "vy": 0.0, "target": tg}
            for t in times for (a, x, y, tg) in per_t]
    return pd.DataFrame(rows)


# ------------------------------------------------------------------ compute_snapshot
def test_snapshot_picks_the_nearest_sample_within_half_an_interval():
    # recorder-like times with round-off (0.30000000000000004)
    df = traj([0.0, 0.1, 0.2, 0.1 * 3], [(0, 1.0, 1.0, "1"), (1, 2.0, 2.0, "")])
    s = F.compute_snapshot(df, 0.14)
    assert list(s["t"].unique()) == [0.1] and list(s["agent"]) == [0, 1]
    np.testing.assert_allclose(s["x"], [1.1, 2.1])
    assert list(s.index) == [0, 1]                       # index reset
    assert list(F.compute_snapshot(df, 0.16)["t"].unique()) == [0.2]
    assert F.compute_snapshot(df, 0.3)["t"].iloc[0] == pytest.approx(0.3)
    assert F.compute_snapshot(df, 0.34)["t"].iloc[0] == pytest.approx(0.3)
    with pytest.raises(ValueError, match="no trajectory sample within"):
        F.compute_snapshot(df, 0.36)                     # 0.06 s past the last sample
    with pytest.raises(ValueError):
        F.compute_snapshot(df, -0.06)


def test_snapshot_target_as_text_and_single_sample():
    df = pd.read_csv(__import__("io").StringIO(
        "t,agent,x,y,vx,vy,target\n0.0,0,1,1,0,0,\n0.0,1,2,2,0,0,3\n"), dtype={"target": str})
    s = F.compute_snapshot(df, 0.0)
    assert list(s["target"]) == ["", "3"]
    with pytest.raises(ValueError):
        F.compute_snapshot(df, 0.01)                     # one sample: must be at t
    with pytest.raises(ValueError, match="no trajectory samples"):
        F.compute_snapshot(df.iloc[0:0], 0.0)


# ------------------------------------------------------------------ compute_sign_state
SIGNS = pd.DataFrame({
    "t": [0.0, 0.0, 1.5, 2.0, 2.0, 2.0],
    "sign": ["left", "right", "left", "left", "right", "right"],
    "display": ["both", "both", "1", "both", "6", "5"],
    "count_1": [0, None, 17, 9, None, None],
})


def test_sign_state_is_the_last_change_at_or_before_t():
    s = F.compute_sign_state(SIGNS, 1.0).set_index("sign")
    assert s["display"].to_dict() == {"left": "both", "right": "both"}
    s = F.compute_sign_state(SIGNS, 1.5).set_index("sign")
    assert s.loc["left", "display"] == "1" and s.loc["left", "t_change"] == 1.5
    assert s.loc["left", "count_1"] == 17
    s = F.compute_sign_state(SIGNS, 1.99).set_index("sign")
    assert s.loc["left", "display"] == "1" and s.loc["right", "display"] == "both"
    # two changes at the same time: the later row wins
    s = F.compute_sign_state(SIGNS, 2.0).set_index("sign")
    assert s["display"].to_dict() == {"left": "both", "right": "5"}
    assert F.compute_sign_state(SIGNS, -0.5).empty


def test_sign_state_reads_exit_names_as_text(tmp_path):
    SIGNS.to_csv(tmp_path / rundir.SIGNS_CSV, index=False)
    s = F.compute_sign_state(rundir.read_table(tmp_path, rundir.SIGNS_CSV), 1.6)
    assert s.set_index("sign").loc["left", "display"] == "1"   # the string, not 1


# ------------------------------------------------------------------ counts
def test_arm_target_and_exit_counts():
    scene = load_scene(CORRIDOR)
    snap = pd.DataFrame({
        "t": 6.0, "agent": range(6),
        "x": [4.6, 4.7, 4.6, 14.0, 14.0, 23.3],
        "y": [5.0, 4.0, -2.0, 1.5, -3.0, 10.0],     # arm 1, arm 1, arm 2, centre area, arm 4, outside
        "target": ["1", "1", "2", "3", "4", ""],
    })
    ac = F.compute_arm_counts(snap, scene).set_index("exit")
    assert ac["count"].to_dict() == {"1": 2, "2": 1, "3": 0, "4": 1, "5": 0, "6": 0}
    assert ac.loc["3", "sign"] == "centre"
    tc = F.compute_target_counts(snap, scene.exit_names).set_index("target")["count"].to_dict()
    assert tc == {"1": 2, "2": 1, "3": 1, "4": 1, "5": 0, "6": 0, "": 1}
    agents = pd.DataFrame({"agent": range(5), "exit": ["1", "1", "4", "", "2"],
                           "t_exit": [2.0, 6.0, 5.5, np.nan, 6.2]})
    ec = F.compute_exit_counts(agents, 6.0, scene.exit_names).set_index("exit")["evacuated"]
    assert ec.to_dict() == {"1": 2, "2": 0, "3": 0, "4": 1, "5": 0, "6": 0}


# ------------------------------------------------------------------ run directories
def write_run(d, scene_path, policy, traj_df, signs_df, agents_df, scene_data=True):
    scene = load_scene(scene_path)
    meta = {"status": "completed", "scene": scene.name, "scene_path": str(scene_path),
            "policy": policy, "threshold": 16.0 if policy == "B" else None, "seed": 3,
            "model": {"radius": 0.215}, "n_evacuees": len(agents_df)}
    if scene_data:
        meta["scene_data"] = scene.to_dict()
    return write_run_dir(d, meta, trajectories=traj_df, signs=signs_df, agents=agents_df)


def test_load_run_reads_the_run_and_its_scene(tmp_path):
    t = traj([0.0, 0.5], [(0, 4.0, 5.0, "1"), (1, 13.0, 1.0, "")])
    agents = pd.DataFrame({"agent": [0, 1], "exit": ["", "2"], "t_exit": [np.nan, 3.0]})
    r = F.load_run(write_run(tmp_path / "A", CORRIDOR, "B", t, SIGNS, agents))
    assert r.scene == load_scene(CORRIDOR) and r.radius == 0.215 and r.n_evacuees == 2
    assert list(r.traj["target"]) == ["1", "", "1", ""] and list(r.agents["exit"]) == ["", "2"]
    assert list(r.signs["display"][:3]) == ["both", "both", "1"]
    assert r.title() == "Policy B (adaptive sign, T = 16), seed 3"
    (tmp_path / "A" / rundir.TRAJECTORIES_CSV).unlink()
    with pytest.raises(FileNotFoundError, match="--trajectories"):
        F.load_run(tmp_path / "A")


def test_draw_evacuees_and_signs_show_the_data():
    scene = load_scene(CORRIDOR)
    snap = pd.DataFrame({"t": 6.0, "agent": [0, 1], "x": [4.6, 10.0], "y": [5.0, 1.0],
                         "target": ["1", ""]})
    fig, ax = plt.subplots()
    F.draw_scene(ax, scene)
    coll = F.draw_evacuees(ax, scene, snap, 0.215)
    np.testing.assert_allclose(coll.get_offsets(), [[4.6, 5.0], [10.0, 1.0]])
    cols = F.exit_colours(scene)
    np.testing.assert_allclose(coll.get_facecolors()[0], to_rgba(cols["1"]))
    np.testing.assert_allclose(coll.get_facecolors()[1], to_rgba(F.NO_TARGET))
    np.testing.assert_allclose(coll._widths, 0.215)       # half-widths: radius, to scale
    state = pd.DataFrame({"sign": ["left", "centre"], "display": ["1", "both"]})
    arts = F.draw_signs(ax, scene, state, F.compute_arm_counts(snap, scene))
    arrows = [a for a in arts if isinstance(a, FancyArrow)]
    assert len(arrows) == 6                                # one per route
    filled = [a.get_facecolor()[3] > 0 for a in arrows]    # right: no state -> hollow
    assert filled == [True, False, True, True, False, False]
    texts = [a.get_text() for a in arts if hasattr(a, "get_text")]
    assert "in arm to 1: 1" in texts and "sign left:\nshows only 1" in texts
    assert "sign centre:\nshows both" in texts and "sign right:\nno display" in texts
    plt.close(fig)


def test_fig9_command_writes_two_panels(tmp_path):
    t = traj([5.9, 6.0, 6.1], [(0, 4.0, 5.0, "1"), (1, 13.0, 1.0, "4"), (2, 20.0, 2.0, "")])
    agents = pd.DataFrame({"agent": [0, 1, 2, 3], "exit": ["", "", "", "2"],
                           "t_exit": [np.nan, np.nan, np.nan, 3.0]})
    ra = write_run(tmp_path / "A", CORRIDOR, "A", t, SIGNS.iloc[:2], agents)
    rb = write_run(tmp_path / "B", CORRIDOR, "B", t, SIGNS, agents, scene_data=False)
    out = tmp_path / "fig" / "fig9.png"
    assert main(["fig9", str(ra), str(rb), "--t", "6", "--out", str(out)]) == 0
    from PIL import Image
    w, h = Image.open(out).size
    assert w > 1000 and 0.8 < h / w < 1.3                   # two wide panels, one above the other
    assert main(["fig9", str(ra), str(rb), "--t", "7", "--out", str(out)]) == 2   # no sample near 7 s
