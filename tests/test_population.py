"""Population placement and capacity (evac/model/population.py; docs/model.md §1, §8)."""
from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from evac.model import geometry as geo
from evac.model.geometry import Rect, SpawnRegion
from evac.model.population import capacity, place_evacuees
from evac.model.scene import load_scene

import conftest

ROOT = Path(conftest.ROOT)
R = 0.215


def _check(scene, xy, v0):
    n, r = scene.count, scene.model.radius
    assert xy.shape == (n, 2) and v0.shape == (n,)
    if n > 1:
        assert pdist(xy).min() >= 2 * r - 1e-9
    rects = [s.rect for s in scene.spawns]
    assert geo.union_contains(rects, xy).all()
    assert (geo.distance_to_edges(geo.boundary_edges(rects), xy) >= r - 1e-9).all()
    assert scene.inside(xy, margin=r - 1e-9).all()
    assert (v0 >= scene.model.v0_min).all() and (v0 <= scene.model.v0_max).all()


def test_capacity_hand_counts():
    # 2 m x 1 m, r = 0.25: rows along x: 2 rows of 4 and 3 -> 7 (rows along y: 6)
    assert capacity([Rect(0, 2, 0, 1)], 0.25) == 7
    # 28 m x 3 m, r = 0.215: 7 rows (4 x 65 + 3 x 64 = 452; rows along y give 75 x 6 = 450)
    assert capacity([SpawnRegion(Rect(0, 28, 0, 3))], R) == 452
    # 1 m x 0.43 m: one row of floor(0.57 / 0.43) + 1 = 2 discs
    assert capacity([Rect(0, 1, 0, 0.43)], R) == 2
    assert capacity([Rect(0, 1, 0, 0.42)], R) == 0  # narrower than a disc
    # two overlapping spawn rectangles count their union once
    assert capacity([Rect(0, 2, 0, 1), Rect(0, 2, 0, 1)], 0.25) == 7
    assert capacity([Rect(0, 2, 0, 1), Rect(2, 4, 0, 1)], 0.25) == capacity([Rect(0, 4, 0, 1)], 0.25)


def test_paper_corridor_placement_fast_valid_and_seeded():
    scene = load_scene(ROOT / "scenes" / "corridor.toml")
    t = time.perf_counter()
    xy, v0 = place_evacuees(scene, 7)
    assert time.perf_counter() - t < 0.5
    _check(scene, xy, v0)
    xy2, v02 = place_evacuees(scene, 7)
    assert np.array_equal(xy, xy2) and np.array_equal(v0, v02)
    xy3, v03 = place_evacuees(scene, 8)
    assert not np.allclose(xy, xy3) and not np.allclose(v0, v03)
    assert xy[:, 1].min() >= R - 1e-9 and xy[:, 1].max() <= 3 - R + 1e-9


def test_uniform_over_spawn_union():
    # 250 evacuees over 28 m x 3 m, 40 seeds: each fifth of the length gets ~1/5
    scene = load_scene(ROOT / "scenes" / "corridor.toml")
    xs = np.concatenate([place_evacuees(scene, s)[0][:, 0]
                         for s in range(40)])
    share = np.histogram(xs, bins=5, range=(0, 28))[0] / len(xs)
    assert np.allclose(share, 0.2, atol=0.02)
    v0 = np.concatenate([place_evacuees(scene, s)[1] for s in range(4)])
    assert v0.mean() == pytest.approx(1.3, abs=0.05)
    assert v0.min() < 0.85 and v0.max() > 1.75


def test_overlapping_spawn_rects_sampled_uniformly():
    # L-shaped spawn union from two overlapping rectangles: density equal in all parts
    base = load_scene(ROOT / "tests" / "scenes" / "lshape.toml")
    spawns = (SpawnRegion(Rect(0, 10, 0, 2.5)), SpawnRegion(Rect(7.5, 10, 0, 10)))
    scene = dataclasses.replace(base, spawns=spawns, count=20)
    pts = np.concatenate([place_evacuees(scene, s)[0] for s in range(100)])
    overlap = (pts[:, 0] > 7.5) & (pts[:, 1] < 2.5)
    # valid-centre areas: leg 1 without overlap (7.5 - 0.215) x 2.07, overlap ~2.285 x 2.07,
    # leg 2 above the overlap 2.07 x 7.5 - 0.215 (the union's boundary only)
    frac = overlap.mean()
    a_over = 2.285 * 2.07
    a_tot = 7.285 * 2.07 + a_over + 2.07 * 7.285
    assert frac == pytest.approx(a_over / a_tot, abs=0.03)


def test_lshape_and_single_evacuee():
    for name in ("lshape", "straight"):
        scene = load_scene(ROOT / "tests" / "scenes" / f"{name}.toml")
        xy, v0 = place_evacuees(scene, 3)
        _check(scene, xy, v0)
    assert np.allclose(xy[0], [1.5, 1.5], atol=0.0051)  # straight: spawn square 0.44 m


def test_dense_population_falls_back_to_lattice():
    # 400 of at most 452 discs: beyond RSA jamming, the jittered lattice places them
    scene = dataclasses.replace(load_scene(ROOT / "scenes" / "corridor.toml"), count=400)
    xy, v0 = place_evacuees(scene, 1)
    _check(scene, xy, v0)
    xy2, _ = place_evacuees(scene, 1)
    assert np.array_equal(xy, xy2)
    # at the full capacity too
    full = dataclasses.replace(scene, count=452)
    _check(full, *place_evacuees(full, 2))


def test_forced_fallback_is_random_and_valid():
    scene = load_scene(ROOT / "scenes" / "crossroad.toml")
    a, _ = place_evacuees(scene, 1, max_candidates=0)
    b, _ = place_evacuees(scene, 2, max_candidates=0)
    c, _ = place_evacuees(scene, 1, max_candidates=0)
    _check(scene, a, np.full(75, 1.0))
    assert np.array_equal(a, c) and not np.allclose(a, b)
    # jittered: not all on one lattice row height
    assert len(np.unique(np.round(a[:, 1], 6))) > 20


def test_radius_from_model_is_used():
    scene = load_scene(ROOT / "scenes" / "crossroad.toml", {"radius": 0.3})
    xy, v0 = place_evacuees(scene, 0)
    assert pdist(xy).min() >= 0.6 - 1e-9
    assert xy[:, 1].min() >= 0.3 - 1e-9 and xy[:, 1].max() <= 2.7 + 1e-9
