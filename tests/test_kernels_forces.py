"""The compiled force kernels (docs/model.md §14, evac/model/kernels_forces.py) against the
numpy reference: bit-identical thrust, pseudo-forces and tangential history over many
steps, the cell-list Verlet search against the k-d tree, the fallbacks to numpy, the
on-disk cache, and run files byte-identical under kernel=numpy and kernel=compiled."""
import dataclasses
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from scipy.spatial import cKDTree


from evac.model import compiled
from evac.model import kernels_forces as K
from evac.model.forces import (PseudoForces, StepState, ThrustTerm, force_terms,
                               pseudo_wall_forces)
from evac.model.geometry import Box, Rect
from evac.model.params import ModelParams, RunParams
from evac.model.strategies import THRUST_RULES, ThrustRule
from conftest import CORRIDOR, ROOT, TSCENES

P = ModelParams()
DT = 0.01


def same(a, b) -> bool:
    """Bit for bit (a −0.0 against 0.0 or another NaN counts as a difference)."""
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


def _crowd(seed, n=160, zero_e=5):
    """A dense crowd (about 6.7 per m²) with random velocities and headings, some e = 0."""
    rng = np.random.default_rng(seed)
    xy = np.column_stack([rng.uniform(0, 8, n), rng.uniform(0, 3, n)])
    vel = rng.normal(0, 0.6, (n, 2))
    ang = rng.uniform(0, 2 * math.pi, n)
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    e[rng.choice(n, zero_e, replace=False)] = 0.0
    alive = rng.random(n) > 0.1                           # dead from the start
    return rng, xy, vel, e, alive, rng.uniform(0.8, 1.8, n)


@pytest.mark.parametrize("seed", [1, 2, 3])
@pytest.mark.parametrize("theta", [100.0, 360.0])
@pytest.mark.parametrize("thrust", ["velocity_gap", "along_heading"])
def test_compiled_terms_equal_numpy_over_50_steps(seed, theta, thrust):
    """Thrust, pseudo-forces, wall pseudo-forces, their sum and the tangential history
    (keys, ξ') are bit-identical under both kernels for 50 consecutive steps of a moving
    dense crowd whose members die along the way; the history carries over (pairs
    persist) and the neighbour list is searched anew several times."""
    p = dataclasses.replace(P, viewing_angle=theta, thrust=thrust, pseudo_walls=True)
    rng, xy, vel, e, alive, v0 = _crowd(seed)
    n = len(v0)
    walls = [Rect(-1.0, 9.0, -0.5, 0.0), Rect(-1.0, 9.0, 3.0, 3.5), Rect(-0.5, 0.0, 0.0, 3.0),
             Rect(3.0, 3.4, 1.2, 1.6)]   # a pillar among them
    ref, com = force_terms(p, v0, walls, "numpy"), force_terms(p, v0, walls, "compiled")
    assert [t.kernel for t in ref] == ["numpy"] * 3
    assert [t.kernel for t in com] == ["compiled"] * 3
    fr, fc = np.zeros((n, 2)), np.zeros((n, 2))
    persisted, prev_keys = 0, None
    for step in range(50):
        if step in (12, 31):
            alive[rng.choice(np.flatnonzero(alive), 12, replace=False)] = False
        idx = np.flatnonzero(alive)
        m = len(idx)
        s = StepState(0.01 * step, idx, xy[idx], vel[idx], e[idx], alive, DT)
        for terms, f in ((ref, fr[:m]), (com, fc[:m])):
            for k, t in enumerate(terms):
                t.add(s, f, k == 0)
        for a, b in zip(ref, com):   # each term alone, by __call__
            assert same(a(s), b(s)), (step, a.name)
        assert same(fr[:m], fc[:m]), step
        pr, pc = ref[1].forces, com[1].forces
        assert same(pr.keys, pc.keys) and same(pr.xi, pc.xi), step
        assert pr.n_pairs == pc.n_pairs > 0
        if prev_keys is not None:
            persisted += np.intersect1d(prev_keys, pr.keys).size
        prev_keys = pr.keys.copy()
        # move the crowd: the forces divided by the mass, some noise
        vel[idx] += fr[:m] / p.mass * DT * 4 + rng.normal(0, 0.05, (m, 2))
        xy[idx] += vel[idx] * DT * 4
        e[idx] = np.where(np.abs(e[idx]).sum(axis=1, keepdims=True) > 0,
                          np.column_stack([np.cos(np.arctan2(e[idx, 1], e[idx, 0]) + 0.05),
                                           np.sin(np.arctan2(e[idx, 1], e[idx, 0]) + 0.05)]), 0.0)
    assert persisted > 200                                  # ξ' was carried, not restarted
    assert np.abs(pr.xi).max() > 1e-3
    assert 3 <= pr.rebuilds == pc.rebuilds < 50
    assert np.abs(fr[:m]).max() > 1.0 and np.abs(ref[2](s)).max() > 1.0


def test_compiled_pseudo_forces_class_equals_numpy_with_skin_zero_and_few_alive():
    """PseudoForces(..., "compiled") called as the reference is: a search every step
    (pseudo_skin 0), one and then no evacuee alive (history forgotten, force 0)."""
    p = dataclasses.replace(P, pseudo_skin=0.0)
    rng, xy, vel, e, alive, _ = _crowd(4, n=60)
    a, b = PseudoForces(p, 60), PseudoForces(p, 60, "compiled")
    for step in range(8):
        if step == 5:
            alive[:] = False
            alive[7] = True
        if step == 7:
            alive[:] = False
        fa, fb = a(xy, vel, e, alive, DT), b(xy, vel, e, alive, DT)
        assert same(fa, fb) and same(a.keys, b.keys) and same(a.xi, b.xi), step
        if step < 5:
            assert np.abs(fa).max() > 0 and a.n_pairs > 0
        else:
            assert not fa.any() and b.n_pairs == 0
        xy += vel * DT
    assert a.rebuilds == b.rebuilds == 5


def _tree_pairs(pos, idx, r):
    pr = cKDTree(pos[idx]).query_pairs(r=r, output_type="ndarray")
    a, b = idx[pr[:, 0]], idx[pr[:, 1]]
    oi, oj = np.concatenate([a, b]), np.concatenate([b, a])
    o = np.argsort(oi * (idx.max() + 1) + oj)
    return oi[o], oj[o]


@pytest.mark.parametrize("spread", [1.0, 400.0])
def test_cell_list_finds_the_k_d_tree_pairs(spread):
    """kernels_forces.verlet_candidates gives the ordered pairs within r of cKDTree's
    query_pairs, sorted by key, for a dense and a sparse crowd (coarser cells); with too
    little room it says how much it needs and writes nothing past the end."""
    rng = np.random.default_rng(11)
    n = 400
    pos = np.column_stack([rng.uniform(0, 10 * spread, n), rng.uniform(-2, 3, n)])
    idx = np.flatnonzero(rng.random(n) > 0.2)
    oi, oj = _tree_pairs(pos, idx, 1.315)
    small = np.full(10, -7, dtype=np.int64), np.full(11, -7, dtype=np.int64)
    m = K.verlet_candidates(pos, idx, 1.315, *small)
    assert m == oi.size and (m > 5000 if spread == 1.0 else m > 10)
    assert (small[1][10:] == -7).all()
    big = np.full(m + 5, -7, dtype=np.int64), np.full(m + 5, -7, dtype=np.int64)
    assert K.verlet_candidates(pos, idx, 1.315, *big) == m
    assert same(big[0][:m], oi) and same(big[1][:m], oj)
    assert (big[0][m:] == -7).all() and (big[1][m:] == -7).all()


def test_fallbacks_to_numpy_are_per_term_and_recorded():
    """A thrust rule without a compiled kernel, and the wall pseudo-forces once an oriented
    wall box is among the walls, are numpy under kernel "compiled" (the term's
    ``kernel``); the sum is still the reference's."""
    @THRUST_RULES.register
    class Constant(ThrustRule):
        """Toy rule: F_g along e, always."""
        name = "toy_constant_k"

        def force(self, vel, e, v0, mass, thrust_max, dt):
            return thrust_max * e
    try:
        rng, xy, vel, e, alive, v0 = _crowd(5)
        walls = [Rect(-1.0, 9.0, -0.5, 0.0), Rect(-1.0, 9.0, 3.0, 3.5)]
        p = dataclasses.replace(P, thrust="toy_constant_k", pseudo_walls=True)
        com = force_terms(p, v0, walls, "compiled")
        assert [(t.name, t.kernel) for t in com] == [
            ("thrust", "numpy"), ("pseudo-forces", "compiled"), ("wall pseudo-forces", "compiled")]
        ref = force_terms(p, v0, walls, "numpy")
        idx = np.flatnonzero(alive)
        s = StepState(0.0, idx, xy[idx], vel[idx], e[idx], alive, DT)
        fr, fc = np.empty((len(idx), 2)), np.empty((len(idx), 2))
        for step in range(2):
            if step:   # the wall list changes during a run (§12): an oriented box appears
                walls.append(Box(4.0, 1.5, 0.8, 0.1, 0.6))
            for terms, f in ((ref, fr), (com, fc)):
                for k, t in enumerate(terms):
                    t.add(s, f, k == 0)
            assert same(fr, fc) and np.abs(ref[2](s)).max() > 0
        assert com[2].kernel == "numpy"
        assert not same(ref[2](s), pseudo_wall_forces(s.xy, s.vel, s.e, walls[:2], p))
        np.testing.assert_allclose(com[0](s), 174.0 * s.e)
        assert force_terms(p, v0, walls, "compiled")[2].kernel == "numpy"
    finally:
        THRUST_RULES.unregister("toy_constant_k")
    with pytest.raises(ValueError, match="kernel must be"):
        ThrustTerm(P, np.ones(3), "fortran")


_CACHE_PROBE = """
import json, time
t0 = time.perf_counter()
from evac.model import compiled
s = compiled.compile_all()
from evac.model import kernels_forces as K
print(json.dumps(dict(compile_s=s, hits=[sum(k.stats.cache_hits.values()) for k in K.KERNELS],
                      misses=[sum(k.stats.cache_misses.values()) for k in K.KERNELS])))
"""


@pytest.mark.slow     # over 30 s: compiles every kernel in a fresh process
def test_compile_all_is_cached_on_disk_for_the_next_process(tmp_path):
    """A first process compiles every kernel (cache misses, files under
    $NUMBA_CACHE_DIR); a second one loads them all from there (hits, no miss)."""
    env = dict(os.environ, EVAC_CACHE_DIR=str(tmp_path), NUMBA_CACHE_DIR=str(tmp_path / "numba"),
               PYTHONPATH=ROOT)
    runs = [json.loads(subprocess.run([sys.executable, "-s", "-c", _CACHE_PROBE], env=env, cwd=ROOT,
                                      check=True, capture_output=True, text=True).stdout)
            for _ in range(2)]
    n = len(K.KERNELS)
    assert runs[0]["misses"] == [1] * n and runs[0]["hits"] == [0] * n
    assert runs[1]["hits"] == [1] * n and runs[1]["misses"] == [0] * n
    files = [f.name for f in (tmp_path / "numba").glob("*/kernels_forces.*.nbc")]   # numba's folder per module dir
    cached = [f.split(".")[1].split("-")[0] for f in files]
    for k in K.KERNELS:   # one compiled copy each (the kernels' njit helpers have theirs besides)
        assert cached.count(k.py_func.__name__) == 1, (k.py_func.__name__, cached)


# ------------------------------------------------------------------ whole runs (YADE)
def _run(tmp_path, scene_path, kernel, **kw):
    from evac.model.scene import load_scene
    from evac.run.simulation import simulate
    out = tmp_path / kernel
    meta = simulate(load_scene(scene_path), RunParams(kernel=kernel, **kw), str(out))
    return out, meta


@pytest.mark.yade
@pytest.mark.parametrize("scene, kw, model", [
    (CORRIDOR, dict(seed=3, policy="B", threshold=8.0, t_max=4.0, trajectories_every=0.5), {}),
    (os.path.join(TSCENES, "crossroad_small.toml"), dict(seed=2, trajectories_every=0.5),
     dict(pseudo_walls=True, viewing_angle=360.0)),
])
def test_run_files_byte_identical_under_both_kernels(tmp_path, scene, kw, model):
    """A corridor run (4 s, policy B, trajectories) and a whole small crossroad run
    (wall pseudo-forces, 360° view, signs) write the same CSV files under kernel=numpy and
    kernel=compiled; run.json says which kernel each part used, numba's version and the
    compile time; the run compiled nothing after compile_all (one signature each)."""
    if model:
        import shutil
        src = scene
        scene = str(tmp_path / os.path.basename(src))
        shutil.copy(src, scene)
        with open(scene, "a") as f:
            f.write("\n[model]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in model.items()))
    a, ma = _run(tmp_path, scene, "numpy", **kw)
    b, mb = _run(tmp_path, scene, "compiled", **kw)
    csvs = sorted(f for f in os.listdir(a) if f.endswith(".csv"))
    assert "trajectories.csv" in csvs and "agents.csv" in csvs
    for name in csvs:
        assert (a / name).read_bytes() == (b / name).read_bytes(), name
    assert ma["kernel"] == "numpy" and ma["numba"] is None and ma["compile_s"] is None
    assert mb["kernel"] == "compiled" and mb["numba"] == compiled.version() and mb["compile_s"] > 0
    parts = {"thrust": "compiled", "pseudo-forces": "compiled", "navigation": "compiled", "exits": "compiled",
             "guards": "compiled", "route choice and signs": "compiled"}
    if model:
        parts["wall pseudo-forces"] = "compiled"
        assert ma["status"] == mb["status"] == "completed"
    assert mb["kernel_parts"] == parts
    assert set(ma["kernel_parts"].values()) == {"numpy"}
    assert all(len(k.signatures) == 1 for k in K.KERNELS)
