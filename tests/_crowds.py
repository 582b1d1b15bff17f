"""A random moving crowd for the kernel bit-identity tests (tests/test_headway.py,
tests/test_steering.py): the same draws, in the same order, for both."""
import math

import numpy as np


def random_crowd(rng, n: int = 250):
    """(xy, vel, e, v0, alive) of n evacuees in a 10 m x 6 m box: velocities N(0, 0.6) m/s,
    headings at random (the first five e = 0), free speeds U(0.8, 1.8) m/s, about 10 % dead."""
    xy = np.column_stack([rng.uniform(0, 10, n), rng.uniform(0, 6, n)])
    vel = rng.normal(0, 0.6, (n, 2))
    ang = rng.uniform(0, 2 * math.pi, n)
    e = np.column_stack([np.cos(ang), np.sin(ang)])
    e[:5] = 0.0
    v0 = rng.uniform(0.8, 1.8, n)
    alive = rng.random(n) > 0.1
    return xy, vel, e, v0, alive
