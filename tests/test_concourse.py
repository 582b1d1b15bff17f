"""The real-size floor-plan example: scenes/examples/concourse.toml, an
underground concourse of about 120 m x 40 m with pillars, side corridors, 14 exits,
8 signs and 2,000 evacuees (docs/model.md §8 "Floor plans"; docs/performance.md,
"A real-size floor plan")."""
from __future__ import annotations

import math
import os

import numpy as np
import pytest

from conftest import SCENES
from evac.model import floorplan as fp
from evac.model.population import place_evacuees
from evac.model.scene import load_scene

CONCOURSE = os.path.join(SCENES, "examples", "concourse.toml")


@pytest.fixture(scope="module")
def scene():
    return load_scene(CONCOURSE)


def test_the_issue_counts(scene):
    assert scene.floor_plan
    assert scene.count == 2000 and scene.t_max == 300.0
    assert len(scene.exits) == 14            # the issue asks for at least 12
    assert len(scene.signs) == 8
    assert all(len(s.routes) == 2 for s in scene.signs)
    # every route's exit is an exit of the scene, and 12 of the 14 exits are on some route
    routed = {r.exit for s in scene.signs for r in s.routes}
    assert routed <= set(scene.exit_names) and len(routed) == 12
    # four exits on the slanted corner walls (normal at 45 degrees), 2.40 m wide
    slanted = [e for e in scene.exits if abs(abs(e.normal[0]) - math.sqrt(0.5)) < 1e-9]
    assert sorted(e.name for e in slanted) == ["NE", "NW", "SE", "SW"]
    assert all(abs(e.width - 1.7 * math.sqrt(2)) < 1e-9 for e in slanted)


def test_the_hall_is_120_by_40_with_chamfered_corners_and_44_pillars(scene):
    hall = fp.polygon(scene.areas[0])
    assert hall.bounds == (0.0, 0.0, 120.0, 40.0)
    assert hall.area == pytest.approx(120 * 40 - 4 * 18)          # four 6 m chamfers
    b = scene.bounds                                                # with the corridors
    assert (b.x0, b.x1, b.y0, b.y1) == (0.0, 120.0, -10.0, 50.0)
    assert len(scene.obstacles) == 44
    pillars = [fp.polygon(o) for o in scene.obstacles]
    assert all(p.area == pytest.approx(1.0) for p in pillars)
    assert all(hall.contains(p) for p in pillars)
    # walkable: hall + 8 corridors of 4 m x 10 m - pillars
    assert scene.walkable_area == pytest.approx(4728 + 8 * 40 - 44)


def test_spawn_places_2000_in_the_hall_none_in_a_pillar(scene):
    from scipy.spatial import cKDTree
    from shapely.geometry import Point
    r = scene.model.radius
    xy, v0 = place_evacuees(scene, 1)
    assert xy.shape == (2000, 2) and len(v0) == 2000
    assert scene.inside(xy, margin=r - 1e-9).all()
    assert ((xy[:, 1] > r - 1e-9) & (xy[:, 1] < 40 - r + 1e-9)).all()   # nobody in a corridor
    # no centre within r of a pillar (so no disc overlaps one)
    for o in scene.obstacles:
        x0, y0 = np.min(o[0], axis=0)
        x1, y1 = np.max(o[0], axis=0)
        near = (xy[:, 0] > x0 - r) & (xy[:, 0] < x1 + r) & (xy[:, 1] > y0 - r) & (xy[:, 1] < y1 + r)
        p = fp.polygon(o)
        assert all(p.distance(Point(*q)) >= r - 1e-9 for q in xy[near])
    pairs = cKDTree(xy).query_pairs(2 * r - 1e-9)
    assert not pairs


@pytest.mark.slow    # the navigation build alone takes about 100 s on a fresh clone (no cache)
@pytest.mark.yade
def test_concourse_runs_5_s_with_all_2000(tmp_path):
    import pandas as pd
    from evac import columns as C
    from evac.model.geometry import ExitLines
    from evac.model.params import RunParams
    from evac.run.simulation import simulate
    s = load_scene(CONCOURSE)
    meta = simulate(s, RunParams(seed=1, t_max=5.0, policy="B"), str(tmp_path))
    assert meta["status"] == "timeout" and meta["n_evacuees"] == 2000
    ex = pd.read_csv(tmp_path / C.EXITS_CSV, dtype={C.EXIT: str}).set_index(C.EXIT)[C.EVACUATED]
    # in 5 s nobody reaches a stair: 10.2 m or more from any start, at most 1.8 m/s
    assert ex[[f"{side}{k}" for side in "NS" for k in range(1, 5)]].sum() == 0
    assert ex[["W", "E", "NW", "NE", "SW", "SE"]].sum() == meta["evacuated"] > 0
    ag = pd.read_csv(tmp_path / C.AGENTS_CSV)
    left = ag[ag[C.T_EXIT].isna()]
    assert len(left) == 2000 - meta["evacuated"]
    # every centre still inside is in the walkable area (in no pillar, no wall) or in an exit's
    # opening (on its line, not yet counted out)
    xy = left[[C.X_END, C.Y_END]].to_numpy(float)
    ok = s.inside(xy) | (ExitLines(s.exits).first_crossed(xy) >= 0)
    assert ok.all(), xy[~ok][:5]


def test_fig9_colours_and_sign_arrows_for_the_floor_plan(scene):
    from postprocess import fig9 as F
    cols = F.exit_colours(scene)
    assert len(set(cols.values())) == 14                      # 14 exits, 14 colours
    n1 = next(s for s in scene.signs if s.name == "N1")
    # the arrows of a half-ring area start at its centroid, in front of the mouth (25, 40):
    # 4 (R^3 - r^3) / (3 pi (R^2 - r^2)) = 6.10 m from it for r = 8, R = 11
    ax, ay = F.sign_anchor(n1.area)
    d = 4 * (11 ** 3 - 8 ** 3) / (3 * math.pi * (11 ** 2 - 8 ** 2))
    assert ax == pytest.approx(25.0, abs=0.01) and ay == pytest.approx(40.0 - d, abs=0.1)
    assert not n1.area.contains(np.array([[ax, ay]]))[0]         # in the ring's hollow
    rect = scene.signs[0].routes[0].arm                          # a rectangle: its centre
    assert F.sign_anchor(rect) == rect.centre
