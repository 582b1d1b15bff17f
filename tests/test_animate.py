"""Animation (postprocess/animate.py, ./run.sh animate) on a tiny hand-written run (no YADE)."""
import os

import numpy as np
import pandas as pd
import pytest
from PIL import Image

from conftest import CROSSROAD, write_run
from evac.cli import main
from evac.model.scene import load_scene
from evac.run import rundir
from postprocess import animate as A
from postprocess import fig9 as F


TIMES = [0.0, 0.1, 0.2, 0.30000000000000004, 0.4, 0.5]   # as the recorder writes them


def tiny_traj():
    """Three evacuees walking up the crossroad's sub-passage; agent 2 leaves after 0.25 s."""
    rows = []
    for t in TIMES:
        for a, (x, y) in enumerate([(6.0, 1.0), (6.5, 2.0), (7.0, 6.2)]):
            if a == 2 and t > 0.25:
                continue
            rows.append({"t": t, "agent": a, "x": x, "y": y + t, "vx": 0.0, "vy": 1.0,
                         "target": "" if t == 0 else "1"})
    return pd.DataFrame(rows)


def tiny_run(d):
    scene = load_scene(CROSSROAD)
    agents = pd.DataFrame({"agent": [0, 1, 2], "x0": [6, 6.5, 7], "y0": [1, 2, 6.2], "v0": 1.0,
                           "exit": ["", "", scene.exit_names[0]], "t_exit": [None, None, 0.25]})
    sign = scene.signs[0].name if scene.signs else "s"
    signs = pd.DataFrame({"t": [0.0, 0.2], "sign": [sign, sign],
                          "display": ["both", scene.exit_names[0]]})
    meta = {"status": "completed", "scene_path": CROSSROAD, "scene_data": scene.to_dict(),
            "policy": "B", "threshold": 16.0, "seed": 1, "model": {"radius": 0.215},
            "n_evacuees": 3}
    return write_run(d, meta, trajectories=tiny_traj(), agents=agents, signs=signs)


def test_compute_frames_times_inside_evacuated():
    traj = tiny_traj()
    agents = pd.DataFrame({"agent": [0, 1, 2], "exit": ["", "", "1"], "t_exit": [np.nan, np.nan, 0.25]})
    f = A.compute_frames(traj, None, agents)
    np.testing.assert_allclose(f["t"], TIMES)
    assert list(f["frame"]) == [0, 1, 2, 3, 4, 5]
    assert list(f["inside"]) == [3, 3, 3, 2, 2, 2]
    assert list(f["evacuated"]) == [0, 0, 0, 1, 1, 1]
    f2 = A.compute_frames(traj, 0.2)                    # every second sample
    np.testing.assert_allclose(f2["t"], [0.0, 0.2, 0.4])
    assert f2["evacuated"].isna().all()                 # no agents table given
    assert len(A.compute_frames(traj, 0.05)) == 6       # finer than the samples: all of them
    np.testing.assert_allclose(A.compute_frames(traj, 0.26)["t"], [0.0, 0.30000000000000004])
    with pytest.raises(ValueError):
        A.compute_frames(traj, 0.0)


def test_gif_palette_holds_the_exit_colours_exactly():
    scene = load_scene(CROSSROAD)
    cols = F.exit_colours(scene).values()
    pal = A.gif_palette(cols)
    assert len(pal) <= 256 and len(set(pal)) == len(pal)
    for c in cols:
        rgb = tuple(int(c[i:i + 2], 16) for i in (1, 3, 5))
        assert rgb in pal


def test_animate_command_writes_one_gif_frame_per_sample(tmp_path):
    run = tiny_run(tmp_path / "run")
    assert main(["animate", str(run)]) == 0             # default RUN_DIR/animation.gif
    im = Image.open(run / "animation.gif")
    assert im.format == "GIF" and im.n_frames == len(TIMES)
    assert im.info["duration"] == 100                   # 10 fps
    assert os.path.getsize(run / "animation.gif") < 2e6
    out = tmp_path / "coarse.gif"
    assert main(["animate", str(run), "--out", str(out), "--every", "0.2", "--fps", "5"]) == 0
    im = Image.open(out)
    assert im.n_frames == 3 and im.info["duration"] == 200


def test_animate_refuses_what_it_cannot_write(tmp_path):
    run = tiny_run(tmp_path / "run")
    with pytest.raises(ValueError, match="unknown animation format"):
        A.animate_run(run, tmp_path / "x.avi")
    from matplotlib import animation
    if not animation.writers.is_available("ffmpeg"):
        assert main(["animate", str(run), "--out", str(tmp_path / "x.mp4")]) == 2
        assert not (tmp_path / "x.mp4").exists()
    (run / rundir.TRAJECTORIES_CSV).unlink()
    assert main(["animate", str(run)]) == 2             # no trajectories: error, not a traceback
