"""Peer comparison with JuPedSim (evac/workflows/peer.py, peer/jupedsim_bench.py).

The default tests need neither the network nor JuPedSim; the slow one makes the peer's
virtual environment (network access for pip) and runs it.
"""
from __future__ import annotations

import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from evac.workflows import peer
from evac.model.geometry import Rect
from evac.workflows.peer import PeerError, ensure_venv, run_peer, scene_for_peer, walkable_polygon
from evac.model.scene import load_scene

import conftest

ROOT, CORRIDOR = Path(conftest.ROOT), Path(conftest.CORRIDOR)


@pytest.fixture(scope="module")
def corridor():
    scene = load_scene(CORRIDOR)
    return scene, scene_for_peer(scene)


def _shoelace(ring) -> float:
    p = np.asarray(ring, dtype=float)
    return 0.5 * float(np.dot(p[:, 0], np.roll(p[:, 1], -1)) - np.dot(np.roll(p[:, 0], -1), p[:, 1]))


def _polygon_area(w) -> float:
    return _shoelace(w["shell"]) + sum(_shoelace(h) for h in w["holes"])  # holes are clockwise


def _union_area(rects) -> float:
    """Area of a union of rectangles by inclusion-exclusion."""
    total = 0.0
    for k in range(1, len(rects) + 1):
        for sub in itertools.combinations(rects, k):
            w = min(r.x1 for r in sub) - max(r.x0 for r in sub)
            h = min(r.y1 for r in sub) - max(r.y0 for r in sub)
            if w > 0 and h > 0:
                total += (-1) ** (k + 1) * w * h
    return total


def _segments(w):
    for ring in [w["shell"], *w["holes"]]:
        for a, b in zip(ring, ring[1:] + ring[:1]):
            yield np.asarray(a, float), np.asarray(b, float)


def _dist_to_boundary(w, xy: np.ndarray) -> np.ndarray:
    d = np.full(len(xy), np.inf)
    for a, b in _segments(w):
        ab = b - a
        t = np.clip(((xy - a) @ ab) / (ab @ ab), 0.0, 1.0)
        d = np.minimum(d, np.linalg.norm(xy - (a + t[:, None] * ab), axis=1))
    return d


def _inside(w, xy: np.ndarray) -> np.ndarray:
    """Even-odd ray casting over all rings."""
    inside = np.zeros(len(xy), dtype=bool)
    x, y = xy[:, 0], xy[:, 1]
    for a, b in _segments(w):
        crosses = (a[1] > y) != (b[1] > y)
        with np.errstate(divide="ignore", invalid="ignore"):
            xc = a[0] + (y - a[1]) * (b[0] - a[0]) / (b[1] - a[1])
        inside ^= crosses & (x < xc)
    return inside


def _on_boundary(w, p, tol=1e-9) -> bool:
    return bool(_dist_to_boundary(w, np.asarray([p], float))[0] <= tol)


def test_polygon_is_the_union_of_the_passages(corridor):
    scene, d = corridor
    area = _union_area(scene.passages)
    assert area == pytest.approx(28 * 3 + 3 * 2.5 * 7, abs=1e-5)   # 84 + 52.5 = 136.5 m^2
    assert _polygon_area(d["walkable"]) == pytest.approx(area, abs=1e-9)
    assert d["walkable"]["holes"] == []
    assert _shoelace(d["walkable"]["shell"]) > 0                      # counter-clockwise shell
    xs = {v for r in scene.passages for v in (r.x0, r.x1)}
    ys = {v for r in scene.passages for v in (r.y0, r.y1)}
    assert all(x in xs and y in ys for x, y in d["walkable"]["shell"])  # vertices on the passages' sides
    assert len(d["walkable"]["shell"]) == 4 + 8 * 3                     # a rectangle + 3 crossing arms


def test_polygon_with_a_hole():
    ring = [Rect(0, 10, 0, 1), Rect(0, 10, 9, 10), Rect(0, 1, 0, 10), Rect(9, 10, 0, 10)]
    w = walkable_polygon(ring)
    assert len(w["holes"]) == 1
    assert _shoelace(w["shell"]) == pytest.approx(100.0)
    assert _shoelace(w["holes"][0]) == pytest.approx(-64.0)
    assert _polygon_area(w) == pytest.approx(_union_area(ring)) == pytest.approx(36.0)


def test_exits_lie_on_the_boundary(corridor):
    scene, d = corridor
    w = d["walkable"]
    assert [e["name"] for e in d["exits"]] == ["1", "2", "3", "4", "5", "6"]
    for e, ex in zip(d["exits"], scene.exits):
        a, b = (np.asarray(p) for p in e["line"])
        assert np.linalg.norm(b - a) == pytest.approx(ex.width)
        for t in np.linspace(0.0, 1.0, 11):
            assert _on_boundary(w, a + t * (b - a)), (e["name"], t)
        poly = np.asarray(e["polygon"])
        assert abs(_shoelace(poly)) == pytest.approx(ex.width * d["exit_depth"])
        assert d["exit_depth"] > d["model"]["radius"]             # agents' centres can enter it
        centre = poly.mean(axis=0)
        assert _inside(w, centre[None])[0]
        assert _dist_to_boundary(w, centre[None])[0] == pytest.approx(d["exit_depth"] / 2)
        # two corners on the exit line, two inside the walkable area
        on = [_on_boundary(w, p) for p in poly]
        assert sum(on) == 2
        assert _inside(w, poly[~np.array(on)]).all()


def test_agents_inside_at_least_a_radius_from_the_walls(corridor):
    scene, d = corridor
    xy = np.asarray(d["agents"]["xy"])
    v0 = np.asarray(d["agents"]["v0"])
    r = d["model"]["radius"]
    assert r == scene.model.radius and d["model"]["mass"] == scene.model.mass
    assert xy.shape == (250, 2) and v0.shape == (250,)
    assert _inside(d["walkable"], xy).all()
    assert (_dist_to_boundary(d["walkable"], xy) >= r - 1e-9).all()
    assert ((v0 >= scene.model.v0_min) & (v0 <= scene.model.v0_max)).all()
    assert d["dt"] == 0.01
    json.dumps(d)  # JSON-able


def test_same_seed_same_agents(corridor):
    scene, d = corridor
    assert scene_for_peer(scene, seed=1)["agents"] == d["agents"]
    assert scene_for_peer(scene, seed=2)["agents"] != d["agents"]


def test_default_venv_path(monkeypatch, tmp_path):
    monkeypatch.setenv("EVAC_CACHE_DIR", str(tmp_path))
    assert peer.default_venv() == str(tmp_path / "peer-venv-jupedsim-1.4.2")
    monkeypatch.delenv("EVAC_CACHE_DIR")
    assert peer.default_venv() == str(Path.home() / ".cache" / "evac" / "peer-venv-jupedsim-1.4.2")
    assert peer.PEER_VERSION == "1.4.2"


def test_ensure_venv_impossible_path():
    with pytest.raises(PeerError, match="cannot make the peer's virtual environment at /proc/"):
        ensure_venv("/proc/evac-peer-venv")


def test_ensure_venv_refuses_a_non_venv_directory(tmp_path):
    (tmp_path / "something").write_text("x")
    with pytest.raises(PeerError, match="not a virtual environment"):
        ensure_venv(str(tmp_path))


def test_peer_module_imports_neither_jupedsim_nor_yade():
    code = "import sys, evac.workflows.peer; print(sorted(m for m in sys.modules if 'jupedsim' in m or 'yade' in m))"
    p = subprocess.run([sys.executable, "-s", "-c", code], capture_output=True, text=True, cwd=ROOT, check=True)
    assert p.stdout.strip() == "[]"


@pytest.mark.slow
def test_run_peer_both_models():
    try:
        ensure_venv()
    except PeerError as exc:
        pytest.skip(f"the peer's virtual environment cannot be made (network access needed?): {exc}")
    r = run_peer(str(CORRIDOR), 50)
    assert r["version"] == "1.4.2" and r["agents"] == 250
    for name in ("social_force", "collision_free_speed"):
        m = r["models"][name]
        assert "error" not in m, m
        assert m["steps"] == 50
        assert math.isfinite(m["us_per_agent_step"]) and m["us_per_agent_step"] > 0
    # after 30 s of simulated time agents have left through the exits
    r = run_peer(str(CORRIDOR), 50, warm_s=30.0)
    for name in ("social_force", "collision_free_speed"):
        m = r["models"][name]
        assert m["agents_start"] == 250
        assert m["agents_measured"][0] < m["agents_start"] - m["agents_lost"], m   # removed at exits
