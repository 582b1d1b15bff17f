"""The Verlet neighbour list of the pseudo-forces is exact: same forces as a new search every step."""
import dataclasses

import numpy as np

from evac.model.forces import PseudoForces
from evac.model.params import ModelParams


def _crowd(n, rng):
    xy = np.column_stack([rng.uniform(0, 12, n), rng.uniform(0, 3, n)])
    return xy


def test_skin_gives_identical_forces_and_fewer_searches():
    rng = np.random.default_rng(7)
    n, dt = 150, 0.01
    xy = _crowd(n, rng)
    vel = rng.normal(0, 0.8, (n, 2))
    e = np.column_stack([np.ones(n), rng.normal(0, 0.3, n)])
    e /= np.linalg.norm(e, axis=1)[:, None]
    alive = np.ones(n, dtype=bool)
    base = ModelParams()
    fresh = PseudoForces(dataclasses.replace(base, pseudo_skin=0.0), n)
    verlet = PseudoForces(dataclasses.replace(base, pseudo_skin=0.3), n)
    for step in range(200):
        if step in (50, 120):
            alive[rng.choice(np.flatnonzero(alive), 10, replace=False)] = False
        f0 = fresh(xy, vel, e, alive, dt)
        f1 = verlet(xy, vel, e, alive, dt)
        assert np.array_equal(f0, f1), step                  # bit-identical
        assert np.array_equal(fresh.keys, verlet.keys) and np.array_equal(fresh.xi, verlet.xi)
        vel += rng.normal(0, 0.5, (n, 2)) * dt * 10
        xy += vel * dt
    assert fresh.rebuilds == 200
    # speeds ~1 m/s, skin/2 = 0.15 m: a new search only every several steps
    assert verlet.rebuilds < 200 / 4
