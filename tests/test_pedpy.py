"""PedPy export and analysis (trajectories.txt, geometry.wkt; evac/workflows/pedpy_cmd.py,
peer/pedpy_analysis.py; docs/pedpy.md).

The default tests check the files' format with our own code and shapely (no PedPy); the
slow one makes PedPy's virtual environment (network access for pip), runs PedPy on a
small run and compares its crossings, flow and density with ours.
"""
from __future__ import annotations

import ast
import math
import os
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from evac.model.params import RunParams
from evac.model.scene import load_scene
from evac.run import recorder, rundir
from evac.workflows import pedpy_cmd
from evac.workflows.pedpy_cmd import PedPyError

import conftest

BOTTLENECK = os.path.join(conftest.TSCENES, "pedpy_bottleneck.toml")
EVERY = 0.1   # s, trajectory sampling of the run
BOTTLENECK_WKT = ("POLYGON ((0.0 0.0, 6.0 0.0, 6.0 1.9, 9.0 1.9, 9.0 3.1, 6.0 3.1, 6.0 5.0, 0.0 5.0, "
                  "0.0 0.0), (0.5 2.0, 0.5 3.0, 1.5 3.0, 1.5 2.0, 0.5 2.0))")


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    """A run of the 40-evacuee bottleneck with trajectories every 0.1 s."""
    from evac.run.simulation import simulate
    d = tmp_path_factory.mktemp("pedpy") / "run"
    meta = simulate(load_scene(BOTTLENECK), RunParams(seed=1, trajectories_every=EVERY), str(d))
    assert meta["status"] == rundir.COMPLETED and meta["evacuated"] == 40
    return d


def test_walkable_polygon_of_the_passages_with_a_hole():
    scene = load_scene(BOTTLENECK)
    poly = scene.walkable_polygon()
    assert poly.is_valid and len(poly.interiors) == 1
    assert math.isclose(poly.area, scene.walkable_area, rel_tol=1e-12)
    assert math.isclose(poly.area, 6 * 5 - 1 + 3 * 1.2, rel_tol=1e-12)   # room - pillar + corridor
    # canonical rings: shell counter-clockwise from its smallest vertex, no collinear vertex
    # (the passages' shared edges are gone), the hole clockwise; exact text
    assert recorder.polygon_wkt(poly) == BOTTLENECK_WKT


def test_wkt_of_the_corridor_parses_back_to_the_union():
    from shapely import wkt
    from shapely.geometry import box
    from shapely.ops import unary_union
    scene = load_scene(conftest.CORRIDOR)
    text = recorder.polygon_wkt(scene.walkable_polygon())
    back = wkt.loads(text)
    union = unary_union([box(r.x0, r.y0, r.x1, r.y1) for r in scene.passages])
    assert back.geom_type == "Polygon" and not back.interiors
    assert back.symmetric_difference(union).area < 1e-9
    assert math.isclose(back.area, 28 * 3 + 3 * 2.5 * 7, rel_tol=1e-9)
    assert len(back.exterior.coords) == 4 + 3 * 4 * 2 + 1   # 4 corners, 4 per arm on each side


@pytest.mark.yade
def test_trajectories_txt_is_pedpy_text_format(run_dir):
    with open(run_dir / rundir.TRAJECTORIES_TXT) as f:
        lines = f.read().splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    assert lines[:len(header)] == header      # the header comes first (PedPy reads it until a row)
    assert header == ["# description: evac run, scene pedpy_bottleneck, policy A, seed 1",
                      "# framerate: 10.0",
                      "# geometry: geometry.wkt",
                      "# id: agent index (agents.csv); frame: sample index, t = frame / frame rate, s; z = 0",
                      "# id frame x/m y/m z/m"]
    # as PedPy's loader reads it: the first number on the line naming the frame rate,
    # the unit from "x/m", whitespace-separated rows id frame x y (z ignored)
    assert [ln for ln in header if "framerate" in ln] == ["# framerate: 10.0"]
    assert not any("x/cm" in ln.lower() or "in cm" in ln.lower() for ln in header)
    rows = pd.read_csv(run_dir / rundir.TRAJECTORIES_TXT, sep=r"\s+", comment="#", header=None,
                       names=["id", "frame", "x", "y", "z"])
    tr = pd.read_csv(run_dir / rundir.TRAJECTORIES_CSV)
    assert len(rows) == len(tr) == len(lines) - len(header)
    assert rows["id"].dtype.kind == "i" and rows["frame"].dtype.kind == "i"
    assert (rows["id"].to_numpy() == tr["agent"].to_numpy()).all()          # id = agent index, from 0
    assert (rows["frame"].to_numpy() == np.rint(tr["t"].to_numpy() / EVERY)).all()
    assert np.allclose(rows["frame"].to_numpy() / 10.0, tr["t"].to_numpy(), atol=1e-9)
    frames = np.unique(rows["frame"].to_numpy())
    assert frames[0] == 0 and (np.diff(frames) == 1).all()                  # every sample, from 0
    assert (rows["x"].to_numpy() == tr["x"].to_numpy()).all() and (rows["y"].to_numpy() == tr["y"].to_numpy()).all()
    assert (rows["z"] == 0.0).all()
    assert not rows.duplicated(["id", "frame"]).any()
    agents = pd.read_csv(run_dir / rundir.AGENTS_CSV)
    assert set(rows.loc[rows["frame"] == 0, "id"]) == set(agents["agent"])   # all 40 at frame 0


@pytest.mark.yade
def test_geometry_wkt_holds_every_recorded_point(run_dir):
    from shapely import wkt
    from shapely.geometry import Point
    with open(run_dir / rundir.GEOMETRY_WKT) as f:
        text = f.read()
    assert text == BOTTLENECK_WKT + "\n"
    poly = wkt.loads(text)
    tr = pd.read_csv(run_dir / rundir.TRAJECTORIES_CSV)
    # strictly inside (PedPy's is_trajectory_valid: within): no point on or beyond a wall, or
    # in the pillar; and none beyond the exit line x = 9, where evacuees are removed
    assert all(Point(x, y).within(poly) for x, y in zip(tr["x"], tr["y"]))
    assert tr["x"].max() < 9.0
    # the last recorded point of each evacuee is within one sample's walk of the exit line
    last = tr.sort_values("t").groupby("agent").tail(1)
    assert (last["x"] > 9.0 - 0.2).all(), last["x"].min()


@pytest.mark.yade
def test_measurement_setup_of_the_bottleneck(run_dir):
    s = pedpy_cmd.measurement_setup(run_dir)
    assert s["trajectories"].endswith(rundir.TRAJECTORIES_TXT) and s["geometry"].endswith(rundir.GEOMETRY_WKT)
    (ex,) = s["exits"]
    assert ex["name"] == "exit"
    # 0.5 m inside the exit line x = 9, across the corridor (y 1.9-3.1), not just the 1 m exit
    assert sorted(map(tuple, ex["line"])) == [(8.5, 1.9), (8.5, 3.1)]
    xs, ys = zip(*ex["area"])
    assert (min(xs), max(xs), min(ys), max(ys)) == (6.5, 8.5, 1.9, 3.1) and ex["depth_m"] == 2.0
    own = pedpy_cmd.ours(run_dir, s)["exit"]
    assert own["evacuated"] == 40 and own["agents"] == list(range(40))
    assert 1.0 < own["steady_flow_per_s"] < 3.0
    assert max(own["density"]["per_m2"]) > 1.0          # a queue stands in the corridor


def test_exit_measurement_in_a_wide_wall_spans_the_room():
    scene = load_scene(os.path.join(conftest.STUDY_SCENES, "bottleneck_w1.3.toml"))
    m = pedpy_cmd.exit_measurement(scene.walkable_polygon(), scene.exits[0])
    assert sorted(map(tuple, m["line"])) == [(19.5, 0.0), (19.5, 8.0)]
    assert m["depth_m"] == 2.0


def test_workflow_imports_no_pedpy_and_the_script_no_evac():
    code = ("import sys, evac.workflows.pedpy_cmd; "
            "print(sorted(m for m in sys.modules if m.split('.')[0] in ('pedpy', 'yade')))")
    p = subprocess.run([sys.executable, "-s", "-c", code], capture_output=True, text=True,
                       cwd=conftest.ROOT, check=True)
    assert p.stdout.strip() == "[]"
    tree = ast.parse(open(pedpy_cmd.SCRIPT).read())
    mods = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert "pedpy" in mods and not mods & {"evac", "postprocess", "yade"}


def test_default_venv_path(monkeypatch, tmp_path):
    monkeypatch.setenv("EVAC_CACHE_DIR", str(tmp_path))
    assert pedpy_cmd.default_venv() == str(tmp_path / "pedpy-venv-1.5.1")
    with pytest.raises(PedPyError, match="cannot make PedPy's virtual environment at /proc/"):
        pedpy_cmd.ensure_venv("/proc/evac-pedpy-venv")


@pytest.mark.slow
@pytest.mark.yade
def test_pedpy_agrees_with_our_exits_flow_and_density(run_dir):
    try:
        pedpy_cmd.ensure_venv()
    except PedPyError as exc:
        pytest.skip(f"PedPy's virtual environment cannot be made (network access needed?): {exc}")
    setup = pedpy_cmd.measurement_setup(run_dir)
    ped = pedpy_cmd.run_pedpy(run_dir, setup=setup)
    assert ped["pedpy_version"] == "1.5.1"
    assert ped["frame_rate"] == 10.0 and ped["agents"] == 40 and ped["holes"] == 1
    assert math.isclose(ped["walkable_area_m2"], 32.6, rel_tol=1e-12)
    assert ped["points_outside_walkable_area"] == 0
    a = pedpy_cmd.agreement(ped, pedpy_cmd.ours(run_dir, setup))["exit"]
    # every evacuee who left by the exit crossed PedPy's line, and nobody else
    assert a["crossed"] == a["evacuated"] == 40
    assert a["crossed_not_evacuated"] == [] and a["evacuated_not_crossed"] == []
    # steady flows (10-90 % of the passings) at the line 0.5 m inside and at the exit line
    assert a["flow_rel_diff"] < pedpy_cmd.FLOW_TOLERANCE, a
    # classic density: the same samples counted in the same area, every frame
    assert a["density_frames"] == ped["frames"][1] + 1
    assert a["density_max_abs_diff"] < pedpy_cmd.DENSITY_TOLERANCE
    assert a["mean_density_occupied_pedpy"] > 1.0
