"""The compiled kernels of the behaviour layer's per-step work besides the forces
(evac/model/kernels_step.py, docs/model.md §14) against the numpy reference: navigation
lookups, exit crossings, sign areas, counts, displays and decisions, route choice, guards
(verdicts and messages), and a short corridor run with policy B whose run files are
byte-identical under both kernels."""
import dataclasses
import math
import os

import numpy as np
import pytest

from evac.model import kernels_step as K
from evac.model.behaviour import Behaviour, nav_needs
from evac.model.geometry import ExitLines
from evac.model.guards import Guards
from evac.model.navigation import build_navigation
from evac.model.params import GuardConfig, RunParams
from evac.model.population import place_evacuees
from evac.model.scene import load_scene
from evac.model.signs import RegionIndex
from evac.model.strategies import display_rule
from evac.model.streams import Streams
from evac.workflows.bench import corridor_toml

from conftest import CORRIDOR, SCENES, TSCENES

KERNELS = ("numpy", "compiled")


@pytest.fixture(scope="module")
def corridor():
    return load_scene(CORRIDOR)


@pytest.fixture(scope="module")
def long_corridor(tmp_path_factory):
    """The bench's corridor with 12 crossroads: 24 exits and 12 signs (grid-indexed lookups)."""
    p = tmp_path_factory.mktemp("long") / "corridor_12.toml"
    p.write_text(corridor_toml(12))
    return load_scene(str(p))


@pytest.fixture(scope="module")
def fields(corridor):
    m = corridor.model
    whole = build_navigation(corridor.passages, corridor.exits, m.radius, m.nav_spacing, cache_dir=None)
    win = build_navigation(corridor.passages, corridor.exits, m.radius, m.nav_spacing, reach=9.0,
                           needs=nav_needs(corridor), cache_dir=None)
    assert whole.whole and not win.whole
    return whole, win


def points(n, box, seed, margin=2.0):
    """n random points over box (x0, x1, y0, y1) widened by margin (some off the grid)."""
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = box
    return np.column_stack([rng.uniform(x0 - margin, x1 + margin, n), rng.uniform(y0 - margin, y1 + margin, n)])


def same(a, b):
    """Bit for bit: equal arrays of one dtype kind (NaN where NaN)."""
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.dtype.kind == b.dtype.kind
    assert np.array_equal(a.view(np.uint8) if a.dtype.kind == "f" else a,
                          b.view(np.uint8) if b.dtype.kind == "f" else b) or np.array_equal(a, b, equal_nan=True)
    if a.dtype.kind == "f":   # the same bits, not merely close
        assert np.array_equal(a.view(np.int64), b.view(np.int64))


def box_of(scene):
    if scene.floor_plan:
        return scene.floor.bounds
    return (min(p.x0 for p in scene.passages), max(p.x1 for p in scene.passages),
            min(p.y0 for p in scene.passages), max(p.y1 for p in scene.passages))


@pytest.mark.parametrize("which", ["whole", "windowed"])
def test_navigation_lookups_are_bit_identical(fields, corridor, which):
    nav = fields[0 if which == "whole" else 1]
    cnav = nav.with_kernel("compiled")
    assert cnav.kernel == "compiled" and nav.kernel == "numpy" and nav.with_kernel("numpy") is nav
    xy = points(3000, box_of(corridor), 1)
    xy[0] = (np.nan, 1.0)     # NaN is clamped to the grid's edge by both
    for a, b in zip(nav.locate(xy), cnav.locate(xy)):
        same(a, b)
    xy = xy[1:]
    E = nav.n_exits
    k = np.random.default_rng(2).integers(0, E, len(xy))
    same(nav.distance(xy), cnav.distance(xy))
    same(nav.distance_to(xy, k), cnav.distance_to(xy, k))
    same(nav.distance_to(xy, 3), cnav.distance_to(xy, 3))
    near = nav.nearest(xy)
    same(near, cnav.nearest(xy))
    assert len(np.unique(near)) == E          # every exit is somebody's nearest
    d = nav.direction(xy, k)
    same(d, cnav.direction(xy, k, loc=cnav.locate(xy)))
    assert np.allclose(np.hypot(d[:, 0], d[:, 1]), 1.0)
    if which == "windowed":
        assert np.isinf(nav.distance_to(xy, k)).any()   # beyond the reach: inf under both


def test_direction_where_the_corner_vectors_cancel(fields):
    """The nearest node's direction where the bilinear vector vanishes: the same under both."""
    nav = fields[0]
    dirs = nav.dir_flat.copy()
    o = nav.offsets[0] + 40 * nav.shape[1] + 40
    row = nav.shape[1]
    dirs[[o, o + 1, o + row, o + row + 1]] = [(1.0, 0.0), (-1.0, 0.0), (1.0, 0.0), (-1.0, 0.0)]
    f = dataclasses.replace(nav, dir_flat=dirs)
    xy = np.array([[nav.origin[0] + (40 + tx) * nav.spacing, nav.origin[1] + (40 + ty) * nav.spacing]
                   for tx, ty in ((0.5, 0.2), (0.5, 0.7), (0.5, 0.5))])
    d0 = f.direction(xy, np.zeros(3, dtype=int))
    same(d0, f.with_kernel("compiled").direction(xy, np.zeros(3, dtype=int)))
    assert np.array_equal(np.abs(d0), [[1.0, 0.0]] * 3)   # a corner's vector, not 0/0


@pytest.mark.parametrize("name", ["corridor", "long_corridor"])
def test_exit_crossings_are_identical(name, request):
    scene = request.getfixturevalue(name)
    lines = ExitLines(scene.exits)
    clines = ExitLines(scene.exits, "compiled")
    assert (lines.zones.table is None) == (name == "corridor")
    xy = points(20000, box_of(scene), 3, margin=3.0)
    k = lines.first_crossed(xy)
    same(k, clines.first_crossed(xy))
    assert (k >= 0).sum() > 100 and len(np.unique(k[k >= 0])) == len(scene.exits)


def test_pairwise_sum_is_numpys():
    rng = np.random.default_rng(4)
    for n in list(range(0, 300)) + [1000, 1023, 4097, 25000]:
        a = rng.uniform(0.0, 3.0, n) ** 3
        s = K.pairwise_sum(a, n)
        assert s == np.sum(a) and s == float(np.add.reduce(a)), n
    a = rng.uniform(0, 1, 1000)
    assert K.pairwise_sum(a, 1000) == a.sum()


def test_displays_of_threshold_policies():
    rng = np.random.default_rng(5)
    counts = rng.integers(0, 30, (500, 2))
    counts[:50, 1] = counts[:50, 0]           # ties
    for T in (0.0, 3.0, 16.0, 16.5, math.inf):
        out = np.empty(len(counts), dtype=np.intp)
        K.display_threshold(counts, T, out)
        same(out, display_rule(counts, T))
    assert set(display_rule(counts, 16.0).tolist()) == {-1, 0, 1}


def region_sets():
    """Sign areas and arms: the corridor's rectangles, the long corridor's (a grid index),
    the pentagon's and the concourse's with polygons."""
    out = {}
    for name, path in (("corridor", CORRIDOR), ("pentagon", os.path.join(TSCENES, "pentagon.toml")),
                       ("concourse", os.path.join(SCENES, "examples", "concourse.toml"))):
        sc = load_scene(path)
        out[name] = (sc, [s.area for s in sc.signs], [r.arm for s in sc.signs for r in s.routes])
    return out


@pytest.mark.parametrize("name", ["corridor", "pentagon", "concourse", "long"])
def test_sign_areas_and_counts_are_identical(name, long_corridor):
    if name == "long":
        sc = long_corridor
        areas, arms = [s.area for s in sc.signs], [r.arm for s in sc.signs for r in s.routes]
    else:
        sc, areas, arms = region_sets()[name]
    rb = np.array([(r.x0, r.x1, r.y0, r.y1) for r in areas + arms])
    xy = points(20000, (rb[:, 0].min(), rb[:, 1].max(), rb[:, 2].min(), rb[:, 3].max()), 6, 1.0)
    polygons = 0
    for regions in (areas, arms):
        a, b = RegionIndex(regions), RegionIndex(regions, "compiled")
        f = a.first(xy)
        same(f, b.first(xy))
        c = a.count(xy)
        same(c, b.count(xy))
        assert (f >= 0).sum() > 50 and c.sum() >= (f >= 0).sum()
        if name == "long":
            assert a.table is not None
        polygons += len(a.polygons)
    assert (polygons > 0) == (name in ("pentagon", "concourse"))


def behaviours(scene, policy="B", threshold=3.0, **model):
    """The same Behaviour under both kernels (one navigation build), compliance 0.7."""
    m = dataclasses.replace(scene.model, compliance=0.7, **model)
    scene = dataclasses.replace(scene, model=m)
    nav = build_navigation(scene.passages, scene.exits, m.radius, m.nav_spacing, needs=nav_needs(scene),
                           cache_dir=os.environ.get("EVAC_CACHE_DIR") or None)
    xy0, v0 = place_evacuees(scene, Streams(7))
    out = []
    for kernel in KERNELS:
        run = RunParams(seed=7, policy=policy, threshold=threshold, kernel=kernel)
        out.append(Behaviour(scene, run, xy0, v0, Streams(7).rng("compliance"), nav=nav))
    return out, xy0


@pytest.mark.parametrize("case", ["B", "A", "at_start", "groups", "route", "assigned"])
def test_route_choice_and_signs_are_identical(corridor, case):
    """Random walks through the corridor: the same targets, counts, displays, decisions and
    sign events at every step under both kernels, and the same directions."""
    if case == "groups":
        scene = load_scene(os.path.join(TSCENES, "crossroad_groups.toml"))
        (bn, bc), xy0 = behaviours(scene)
    else:
        model = {"at_start": {"choice": "at_start"}, "route": {"count": "route"},
                 "assigned": {"count": "assigned"}}.get(case, {})
        (bn, bc), xy0 = behaviours(corridor, policy="A" if case == "A" else "B", **model)
    # one compiled kernel for the whole step with the "in_arm" counts, else kernel by kernel
    assert not bn.route_fused and bc.route_fused == (case not in ("route", "assigned"))
    rng = np.random.default_rng(8)
    n = len(xy0)
    xy = xy0.copy()
    alive = np.ones(n, dtype=bool)
    for step in range(60):
        xy = xy + rng.normal(0.0, 0.25, xy.shape) + (0.0, 0.05 * np.sign(np.sin(step / 7.0)))
        alive &= rng.random(n) > 0.01
        idx = np.flatnonzero(alive)
        res = []
        for b in (bn, bc):
            b._alive[:] = False
            b._alive[idx] = True
            b.xy_last[idx] = xy[idx]
            loc = b.nav.locate(xy[idx])
            tg = b.choose_targets(0.01 * step, idx, xy[idx], loc)
            res.append((tg, b.nav.direction(xy[idx], tg, loc=loc)))
        same(res[0][0], res[1][0])
        same(res[0][1], res[1][1])
        if bn.signs is not None:
            for attr in ("counts", "display", "shown", "decided_at", "target", "redirected"):
                same(getattr(bn.signs, attr), getattr(bc.signs, attr))
    assert bn.signs.kernel == "numpy" and bc.signs.kernel == "compiled"
    assert bn.signs._events == bc.signs._events
    assert bn.signs.summary() == bc.signs.summary()
    decided = (bn.signs.decided_at >= 0).sum()
    assert decided > (2 if case == "groups" else 20), decided
    if case == "B":
        assert bn.signs.redirected.sum() > 0 and len(bn.signs._events) > len(corridor.signs)


def guard_pair(scene, **config):
    return [Guards(scene, scene.model, 0.01, GuardConfig(**config), kernel=k) for k in KERNELS]


def crowd(scene, n, seed):
    xy0, v0 = place_evacuees(scene, Streams(seed))
    rng = np.random.default_rng(seed)
    return xy0[:n].copy(), rng.normal(0.0, 0.6, (min(n, len(xy0)), 2))


@pytest.mark.parametrize("path", [CORRIDOR, os.path.join(TSCENES, "pentagon.toml")])
def test_guards_give_the_same_verdicts_and_messages(path):
    scene = load_scene(path)
    xy, vel = crowd(scene, 200, 9)
    n = len(xy)
    cases = {"sane": (xy, vel)}
    v = vel.copy()
    v[17] = (9.0, 1.0)
    cases["speed"] = (xy, v)
    cases["energy"] = (xy, np.tile([3.2, 2.0], (n, 1)) * np.where(np.arange(n) % 2, 1.0, -1.0)[:, None])
    p = xy.copy()
    p[5] = (box_of(scene)[0] - 0.3, p[5, 1])   # in the wall behind the start
    p[n - 2] = (box_of(scene)[0] - 0.4, p[n - 2, 1])
    cases["outside"] = (p, vel)
    p = xy.copy()
    p[n - 5] = p[12] + (0.05, 0.1)
    p[n - 9] = p[3] + (0.2, 0.0)
    cases["overlap"] = (p, vel)
    v = vel.copy()
    v[3, 1] = np.nan
    cases["non-finite"] = (xy, v)
    verdicts = {}
    for name, (a, b) in cases.items():
        g = guard_pair(scene)
        r = [gk.check(0.0, a, b) for gk in g]
        assert r[0] == r[1], (name, r)
        verdicts[name] = r[0]
        for key in ("max_speed", "max_mean_v2", "position_checks", "steps", "reason"):
            assert g[0].summary()[key] == g[1].summary()[key], (name, key)
    assert verdicts["sane"] is None
    for name, word in (("speed", "speed"), ("energy", "kinetic energy"), ("outside", "outside the walkable"),
                       ("overlap", "overlap by"), ("non-finite", "non-finite")):
        assert verdicts[name] is not None and word in verdicts[name], (name, verdicts[name])
    assert "(2 evacuees)" in verdicts["outside"] and f"(1 of {n} evacuees)" in verdicts["non-finite"]
    assert "overlap by 0.318 m" in verdicts["overlap"]   # 2 r - hypot(0.05, 0.1): the deeper pair


def test_guards_between_pair_checks_and_along_a_crowd(corridor):
    """Steps between the periodic checks test finiteness only; a random crowd over many
    steps gets the same summary (extremes seen) from both."""
    g = guard_pair(corridor)
    rng = np.random.default_rng(10)
    xy, vel = crowd(corridor, 250, 10)
    for step in range(40):
        xy = xy + 0.01 * vel
        vel = vel + rng.normal(0, 0.05, vel.shape)
        r = [gk.check(0.01 * step, xy, vel) for gk in g]
        assert r[0] == r[1]
    s0, s1 = (gk.summary() for gk in g)
    for key in ("max_speed", "max_mean_v2", "position_checks", "steps", "evacuee_steps", "reason"):
        assert s0[key] == s1[key], key
    assert s0["position_checks"] == 8 and s0["max_speed"] > 1.0


def test_pairs_kernel_finds_every_close_pair():
    """The cell list's deepest pair equals the brute-force one on random crowds."""
    rng = np.random.default_rng(11)
    for n, side, dmin in ((2, 1.0, 0.3), (50, 5.0, 0.3), (400, 40.0, 0.35), (1000, 10.0, 0.2), (30, 1000.0, 0.3)):
        xy = rng.uniform(0, side, (n, 2))
        d = np.hypot(xy[:, None, 0] - xy[None, :, 0], xy[:, None, 1] - xy[None, :, 1])
        d[np.tril_indices(n)] = np.inf
        got = K.guard_pairs(xy, dmin)
        if d.min() < dmin:
            i, j = np.unravel_index(np.argmin(d), d.shape)
            assert got == (d[i, j], i, j)
        else:
            assert got == (math.inf, -1, -1)


@pytest.mark.yade
def test_corridor_run_files_are_byte_identical(tmp_path, corridor):
    """A short corridor run with policy B (signs switching, evacuees getting out) writes the
    same agents, exits, signs and trajectories files under both kernels."""
    from evac.run.simulation import simulate
    sc = dataclasses.replace(corridor, count=120)
    out = {}
    for kernel in KERNELS:
        run = RunParams(seed=5, policy="B", threshold=6.0, t_max=9.0, trajectories_every=0.5, kernel=kernel)
        out[kernel] = simulate(sc, run, str(tmp_path / kernel))
    files = ("agents.csv", "exits.csv", "signs.csv", "trajectories.csv")
    for f in files:
        a = (tmp_path / "numpy" / f).read_bytes()
        assert a == (tmp_path / "compiled" / f).read_bytes(), f
    exits = [line.split(",") for line in (tmp_path / "numpy" / "exits.csv").read_text().splitlines()[1:]]
    signs = (tmp_path / "numpy" / "signs.csv").read_text().splitlines()
    assert sum(int(e[1]) for e in exits) > 50 and len(signs) > 4   # people got out, signs switched


@pytest.mark.parametrize("path", [os.path.join(TSCENES, "pentagon.toml"),
                                  os.path.join(SCENES, "examples", "concourse.toml"), CORRIDOR])
def test_outside_guard_on_random_points(path):
    """Random centres over a floor plan (its outline, holes and pillars) or a scene of
    rectangles: the same first centre outside and the same count in the guard's message."""
    scene = load_scene(path)
    x0, x1, y0, y1 = box_of(scene)
    rng = np.random.default_rng(12)
    seen = set()
    for trial in range(30):
        n = 40
        xy = np.column_stack([rng.uniform(x0 - 1, x1 + 1, n), rng.uniform(y0 - 1, y1 + 1, n)])
        g = guard_pair(scene)
        r = [gk.check(0.0, xy, np.zeros((n, 2))) for gk in g]
        assert r[0] == r[1]
        seen.add(r[0].split(" at t")[0].split("(")[0] if r[0] else None)
    assert "guard: evacuee centre " in seen


@pytest.mark.parametrize("which", ["whole", "windowed"])
def test_nearest_by_the_cell_table_is_the_nearest_of_all_exits(fields, corridor, which):
    """near_cells (docs/model.md §14): most cells have their only possible nearest exit in
    the table, some (the watersheds between exits) have none; the compiled nearest exit is
    the numpy one's at many points, including on grid lines and nodes and the cells'
    far edges (tx, ty = 0 and 1)."""
    nav = fields[0 if which == "whole" else 1]
    cnav = nav.with_kernel("compiled")
    near = cnav.near_cells
    assert near.shape == (nav.shape[0] * nav.shape[1],) and near.dtype == np.int32
    resolved = np.mean(near >= 0)
    assert 0.5 < resolved < 1.0
    assert near.max() == nav.n_exits - 1 and near.min() == -1
    xy = points(100_000, box_of(corridor), 7)
    sp, o = float(nav.spacing), np.asarray(nav.origin, dtype=float)
    xy[:20_000] = o + sp * np.round((xy[:20_000] - o) / sp)              # nodes and grid lines
    xy[20_000:30_000, 0] = o[0] + sp * np.round((xy[20_000:30_000, 0] - o[0]) / sp)
    same(nav.nearest(xy), cnav.nearest(xy))
    loc = cnav.locate(xy)
    hit = near[loc[1] * nav.shape[1] + loc[0]] >= 0
    assert 0.3 < hit.mean() < 1.0                # both paths of the lookup were taken
