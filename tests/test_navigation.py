"""Geodesic navigation fields (docs/model.md §5): distances against closed forms, directions."""
import math
import time

import numpy as np
import pytest

from evac.model.geometry import Exit, Rect
from evac.model.navigation import NavField, build_navigation

R = 0.215     # evacuee radius = clearance
H = 0.05      # project default nav_spacing


def taut_length(p, c1, c2, c):
    """Closed-form taut string: from p, around the disc (radius c) at corner c1 kept on the
    left, along the outer tangent to the disc at c2 (also on the left), then around c2 until
    the path heads straight up (+y, reaching the exit line y = c2[1])."""
    p, c1, c2 = (np.asarray(v, float) for v in (p, c1, c2))
    lp = math.hypot(*(c1 - p))
    phi1 = math.atan2(c1[1] - p[1], c1[0] - p[0]) - math.asin(c / lp)
    phi12 = math.atan2(c2[1] - c1[1], c2[0] - c1[0])
    return (math.sqrt(lp * lp - c * c) + c * (phi12 - phi1) + math.hypot(*(c2 - c1))
            + c * (math.pi / 2 - phi12))


def in_union(rects, xy, margin=0.0):
    m = np.zeros(len(xy), dtype=bool)
    for r in rects:
        m |= r.contains(xy, margin)
    return m


# ------------------------------------------------------------------------- scenes

STRAIGHT = (Rect(0.0, 10.0, 0.0, 2.0),)
STRAIGHT_EXITS = (Exit("E", "end", 10.0, 1.0, 2.0, (1.0, 0.0)),)   # open end, full width

L_PASS = (Rect(0.0, 10.0, 0.0, 2.5), Rect(7.5, 10.0, 0.0, 10.0))
L_EXITS = (Exit("E", "top", 8.75, 10.0, 1.3, (0.0, 1.0)),)

CX = (28.0 / 6, 14.0, 5 * 28.0 / 6)
CORR_PASS = (Rect(0.0, 28.0, 0.0, 3.0),) + tuple(Rect(c - 1.25, c + 1.25, -3.5, 6.5) for c in CX)
CORR_EXITS = tuple(e for i, c in enumerate(CX) for e in (
    Exit(str(2 * i + 1), "upper", c, 6.5, 1.3, (0.0, 1.0)),
    Exit(str(2 * i + 2), "lower", c, -3.5, 1.3, (0.0, -1.0))))


@pytest.fixture(scope="module")
def straight():
    return build_navigation(STRAIGHT, STRAIGHT_EXITS, R, H)


@pytest.fixture(scope="module")
def lshape():
    return build_navigation(L_PASS, L_EXITS, R, H)


@pytest.fixture(scope="module")
def corridor():
    return build_navigation(CORR_PASS, CORR_EXITS, R, H)


# ------------------------------------------------------------------------- straight

def test_straight_corridor_distance_is_straight_line(straight):
    x = np.linspace(0.3, 9.7, 40)
    for y in (1.0, 0.5, 1.6):
        d = straight.distance(np.c_[x, np.full_like(x, y)])[:, 0]
        np.testing.assert_allclose(d, 10.0 - x, rtol=0.01)
        np.testing.assert_allclose(d, 10.0 - x, atol=1e-6)   # planar front: exact


def test_straight_corridor_direction_along_axis(straight):
    x = np.linspace(0.3, 9.9, 50)
    e = straight.direction(np.c_[x, np.ones_like(x)], np.zeros(x.size, dtype=int))
    np.testing.assert_allclose(e, np.tile([1.0, 0.0], (x.size, 1)), atol=1e-6)


def test_beyond_exit_line_and_outside_grid(straight):
    # past the exit line: distance clipped to 0, direction still outwards
    assert straight.distance_to([[10.1, 1.0]], [0])[0] == 0.0
    np.testing.assert_allclose(straight.direction([[10.1, 1.0]], [0]), [[1.0, 0.0]], atol=1e-6)
    # far outside the grid: clamped, finite, unit
    xy = np.array([[-50.0, 1.0], [5.0, 40.0], [5.0, -40.0], [60.0, 60.0]])
    e = straight.direction(xy, np.zeros(4, dtype=int))
    np.testing.assert_allclose(np.hypot(e[:, 0], e[:, 1]), 1.0, atol=1e-12)
    d = straight.distance(xy)[:, 0]
    assert np.all(np.isfinite(d))
    assert d[0] > 10.0                       # behind the start wall: further than x = 0


def test_pushed_against_wall_turns_back_into_domain(straight):
    # centre 0.1 m from the lower wall (inside the eroded band): along the corridor
    # towards the exit, and back up into the domain; distance ~ nearest valid + gap
    xy = np.array([[5.0, 0.1], [5.0, 1.9], [0.1, 1.0]])
    e = straight.direction(xy, np.zeros(3, dtype=int))
    assert e[0, 0] > 0.8 and e[0, 1] > 0.2
    assert e[1, 0] > 0.8 and e[1, 1] < -0.2
    assert e[2, 0] > 0.99
    np.testing.assert_allclose(np.hypot(e[:, 0], e[:, 1]), 1.0, atol=1e-12)
    d = straight.distance(xy)[:, 0]
    np.testing.assert_allclose(d[:2], 5.0 + (R - 0.1), atol=0.03)
    np.testing.assert_allclose(d[2], 10.0 - 0.1, atol=0.03)


# ------------------------------------------------------------------------- L shape

@pytest.mark.parametrize("p", [(2.0, 1.25), (0.5, 0.5), (5.0, 2.0), (0.5, 2.2), (6.5, 0.4)])
def test_lshape_taut_string_around_eroded_corner(lshape, p):
    # inner corner (7.5, 2.5), exit jamb (8.1, 10): both eroded to discs of radius R
    ref = taut_length(p, (7.5, 2.5), (8.75 - 0.65, 10.0), R)
    d = lshape.distance([p])[0, 0]
    assert d == pytest.approx(ref, rel=0.02)
    assert d >= ref * (1 - 1e-3)             # a grid path cannot beat the taut string


def test_lshape_vertical_leg_is_straight(lshape):
    y = np.linspace(3.0, 9.5, 20)
    d = lshape.distance(np.c_[np.full_like(y, 8.75), y])[:, 0]
    np.testing.assert_allclose(d, 10.0 - y, atol=1e-6)
    e = lshape.direction(np.c_[np.full_like(y, 8.75), y], np.zeros(y.size, dtype=int))
    np.testing.assert_allclose(e, np.tile([0.0, 1.0], (y.size, 1)), atol=1e-6)


def follow(field, exits, rects, starts, k, step=0.02, max_steps=3000):
    """Explicit Euler along the direction field; returns (reached mask, min wall margin)."""
    xy = np.array(starts, float)
    done = np.zeros(len(xy), dtype=bool)
    kk = np.full(len(xy), k)
    for _ in range(max_steps):
        act = ~done
        if not act.any():
            break
        xy[act] += step * field.direction(xy[act], kk[act])
        assert np.all(in_union(rects, xy[act]) | exits[k].crossed(xy[act])), "left the walkable area"
        done |= exits[k].crossed(xy)
    return done


def test_lshape_following_direction_reaches_exit(lshape):
    g = np.mgrid[0.3:10:0.45, 0.3:10:0.45].reshape(2, -1).T
    pts = g[in_union(L_PASS, g, margin=R)]
    assert len(pts) > 100
    # keep at least half a radius from the walls all the way (paths keep the clearance)
    reached = follow(lshape, L_EXITS, tuple(Rect(r.x0 + R / 2, r.x1 - R / 2, r.y0 + R / 2,
                                                 r.y1 - R / 2) for r in L_PASS)
                     + (Rect(8.1, 9.4, 9.0, 11.0),), pts, 0)
    assert reached.all()


# ------------------------------------------------------------------------- corridor

def test_corridor_grid_is_finite_and_unit(corridor):
    assert corridor.dist_grid.shape[0] == 6 and corridor.dir_grid.shape[-1] == 2
    assert np.isfinite(corridor.dist_grid).all() and np.isfinite(corridor.dir_grid).all()
    n = np.linalg.norm(corridor.dir_grid, axis=-1)
    np.testing.assert_allclose(n, 1.0, atol=1e-9)


def test_corridor_nearest_exit(corridor):
    d = corridor.distance([[1.0, 1.5], [14.0, 1.5], [27.0, 1.5], [14.0, 5.0], [4.6667, -2.0]])
    assert d.shape == (5, 6)
    assert set(np.argsort(d[0])[:2]) == {0, 1} and abs(d[0, 0] - d[0, 1]) < 0.02
    assert set(np.argsort(d[1])[:2]) == {2, 3} and abs(d[1, 2] - d[1, 3]) < 0.02
    assert set(np.argsort(d[2])[:2]) == {4, 5} and abs(d[2, 4] - d[2, 5]) < 0.02
    assert np.argmin(d[3]) == 2 and d[3, 2] == pytest.approx(1.5, abs=0.01)
    assert np.argmin(d[4]) == 1 and d[4, 1] == pytest.approx(1.5, abs=0.01)
    np.testing.assert_array_equal(corridor.nearest_exit([[1.0, 2.5], [14.0, 0.5]]), [0, 3])


def test_corridor_closed_forms_and_symmetry(corridor):
    # straight up/down from a crossroad centre: 5 m
    d = corridor.distance([[14.0, 1.5]])[0]
    assert d[2] == pytest.approx(5.0, rel=0.01) and d[3] == pytest.approx(5.0, rel=0.01)
    # from x = 1 round the corner (3.4167, 3) and the jamb (4.0167, 6.5) to exit 1
    c = CX[0]
    assert d[0] == pytest.approx(taut_length((2 * c - 14.0, 1.5), (c - 1.25, 3.0),
                                             (c - 0.65, 6.5), R), rel=0.02)
    assert corridor.distance([[1.0, 1.5]])[0, 0] == pytest.approx(
        taut_length((1.0, 1.5), (c - 1.25, 3.0), (c - 0.65, 6.5), R), rel=0.02)
    # upper/lower symmetry along the centre line
    x = np.linspace(0.5, 27.5, 28)
    dd = corridor.distance(np.c_[x, np.full_like(x, 1.5)])
    for k in range(3):
        np.testing.assert_allclose(dd[:, 2 * k], dd[:, 2 * k + 1], rtol=0.01)


def test_corridor_distance_to_and_direction_consistent(corridor):
    rng = np.random.default_rng(3)
    xy = np.c_[rng.uniform(0, 28, 500), rng.uniform(0, 3, 500)]
    k = rng.integers(0, 6, 500)
    np.testing.assert_allclose(corridor.distance_to(xy, k), corridor.distance(xy)[np.arange(500), k])
    e = corridor.direction(xy, k)
    np.testing.assert_allclose(np.hypot(e[:, 0], e[:, 1]), 1.0, atol=1e-12)
    # a small step along e lowers the distance by about the step (|grad d| = 1)
    step = 0.05
    dd = corridor.distance_to(xy + step * e, k) - corridor.distance_to(xy, k)
    inner = corridor.is_valid(xy) & corridor.is_valid(xy + step * e)
    assert inner.sum() > 300
    assert np.median(dd[inner]) == pytest.approx(-step, rel=0.05)
    assert np.all(dd[inner] < -0.5 * step)


def test_corridor_following_reaches_each_exit(corridor):
    g = np.mgrid[0.4:27.6:1.1, 0.4:2.7:0.55].reshape(2, -1).T
    inner = tuple(Rect(r.x0 + R / 2, r.x1 - R / 2, r.y0 + R / 2, r.y1 - R / 2) for r in CORR_PASS)
    for k, ex in enumerate(CORR_EXITS):
        strip = Rect(ex.x - 0.65, ex.x + 0.65, ex.y - 1.0, ex.y + 1.0)
        assert follow(corridor, CORR_EXITS, inner + (strip,), g, k, step=0.04,
                      max_steps=1500).all()


def test_lookup_is_vectorised_and_fast(corridor):
    rng = np.random.default_rng(0)
    xy = np.c_[rng.uniform(0, 28, 25000), rng.uniform(0, 3, 25000)]
    k = rng.integers(0, 6, 25000)
    t = time.perf_counter()
    for _ in range(5):
        corridor.direction(xy, k)
        corridor.distance(xy)
    assert (time.perf_counter() - t) / 5 < 0.1


def test_cache_roundtrip(tmp_path):
    a = build_navigation(L_PASS, L_EXITS, R, 0.1, cache_dir=str(tmp_path))
    files = list(tmp_path.glob("nav_*.npz"))
    assert len(files) == 1 and not list(tmp_path.glob("*.tmp"))
    b = build_navigation(L_PASS, L_EXITS, R, 0.1, cache_dir=str(tmp_path))
    assert isinstance(b, NavField) and b.shape == a.shape and b.origin == a.origin
    np.testing.assert_array_equal(a.dist_grid, b.dist_grid)
    np.testing.assert_array_equal(a.dir_grid, b.dir_grid)
    assert b.exit_names == ("E",)
    build_navigation(L_PASS, L_EXITS, R, 0.05, cache_dir=str(tmp_path))   # other key
    assert len(list(tmp_path.glob("nav_*.npz"))) == 2


def test_unreachable_exit_is_an_error():
    with pytest.raises(ValueError, match="not reachable"):
        build_navigation(STRAIGHT, (Exit("E", "narrow", 10.0, 1.0, 0.3, (1.0, 0.0)),), R, H)


def test_walkable_area_beyond_an_exit_line_is_not_the_exit():
    """Two rooms side by side with a 3 m gap, joined by a passage at the top; room A's exit
    in its right wall faces room B. Room B lies beyond A's exit line along its normal: its
    walking distance to that exit goes round by the passage (docs/model.md §5), it is not
    0 (a field that gave every point beyond the line minus its distance past it did)."""
    rooms = (Rect(0.0, 4.0, 0.0, 4.0), Rect(7.0, 11.0, 0.0, 4.0), Rect(0.0, 11.0, 4.0, 6.0))
    exits = (Exit("A", "room A", 4.0, 1.0, 1.0, (1.0, 0.0)), Exit("B", "room B", 11.0, 1.0, 1.0, (1.0, 0.0)))
    nav = build_navigation(rooms, exits, R, H)
    d = nav.distance(np.array([[9.0, 1.0], [2.0, 1.0]]))
    # from (9, 1) in room B to A's exit: up to the passage, across, down room A: > 8 m
    assert d[0, 0] > 8.0
    assert d[1, 0] == pytest.approx(2.0, abs=0.05)      # in room A: the straight 2 m
    assert d[0, 1] == pytest.approx(2.0, abs=0.05)
