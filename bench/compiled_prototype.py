"""How fast would a compiled behaviour layer be? A measured prototype (docs/performance.md).

Not part of the simulator (its stack is numpy): this script times the pseudo-force kernel
of docs/model.md §4 written as one compiled loop over the Verlet candidate pairs (Debian's
python3-numba, if installed) against evac.model.forces.PseudoForces on the same state: the
paper's corridor, 250 evacuees, 1 s into the evacuation. It checks that both give the
same forces (first call, no tangential history yet) before timing them.

    PYTHONPATH=. /usr/bin/python3 -s bench/compiled_prototype.py
"""
import math
import os
import sys
import time

import numpy as np

try:
    import numba
except ImportError:
    sys.exit("compiled_prototype: needs python3-numba (apt-get install python3-numba)")

from evac.engine import yade_bridge
from evac.model.params import RunParams
from evac.model.population import place_evacuees
from evac.model.streams import Streams
from evac.model.scene import load_scene
from evac.model.behaviour import Behaviour

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@numba.njit
def pseudo_kernel(pos, vel, e, alive, a, b, pidx, oi, oj, sgn, xi, reach, ch, kn, cn, ks, cs, dt, out):
    """docs/model.md §4 on each ordered candidate pair q (j in i's area), ξ' kept per pair slot."""
    out[:] = 0.0
    for q in range(oi.size):
        u, i, j = pidx[q], oi[q], oj[q]
        dx = pos[b[u], 0] - pos[a[u], 0]
        dy = pos[b[u], 1] - pos[a[u], 1]
        d = math.sqrt(dx * dx + dy * dy)
        en = math.sqrt(e[i, 0] ** 2 + e[i, 1] ** 2)
        if not (alive[i] and alive[j] and d > 0 and d < reach and en > 0
                and sgn[q] * (e[i, 0] * dx + e[i, 1] * dy) >= ch * en * d):
            xi[q, 0] = 0.0
            xi[q, 1] = 0.0
            continue
        nx, ny = -sgn[q] * dx / d, -sgn[q] * dy / d
        rx, ry = vel[i, 0] - vel[j, 0], vel[i, 1] - vel[j, 1]
        vn = nx * rx + ny * ry
        fn = max(0.0, kn * (reach - d) - cn * vn)
        tx, ty = rx - vn * nx, ry - vn * ny
        xn = xi[q, 0] * nx + xi[q, 1] * ny
        xx = xi[q, 0] - xn * nx + tx * dt
        xy = xi[q, 1] - xn * ny + ty * dt
        xi[q, 0], xi[q, 1] = xx, xy
        out[i, 0] += fn * nx - (ks * xx + cs * tx)
        out[i, 1] += fn * ny - (ks * xy + cs * ty)


def main() -> int:
    scene = load_scene(os.path.join(HERE, "scenes", "corridor.toml"))
    run = RunParams(seed=1, policy="B", threshold=16.0, t_max=1e9)
    xy0, v0 = place_evacuees(scene, 1)
    beh = Behaviour(scene, run, xy0, v0, Streams(1).rng("compliance"))
    world = yade_bridge.World(scene.model, run.dt, beh.walls, xy0, scene.wall_thickness)
    world.run(beh, 100)                                   # 1 s into the evacuation
    idx = np.flatnonzero(world.alive)
    xy, vel = world.read_state()
    alive = np.zeros(beh.n, dtype=bool)
    alive[idx] = True
    pos, v, e = (np.zeros((beh.n, 2)) for _ in range(3))
    pos[idx], v[idx] = xy, vel
    e[idx] = beh.nav.direction(xy, beh.nav.nearest(xy))
    pf, m, h = beh.pseudo, scene.model, run.dt
    pf.reset()
    ref = pf(pos, v, e, alive, h)                         # numpy, no history yet
    c = pf._cand
    xi = np.zeros((c["oi"].size, 2))
    ch = math.cos(math.radians(0.5 * m.viewing_angle))
    args = (pos, v, e, alive, c["a"], c["b"], c["pidx"], c["oi"], c["oj"], c["sgn"], xi, pf.reach, ch,
            m.pseudo_kn, m.pseudo_cn, m.pseudo_ks, m.pseudo_cs, h)
    out = np.zeros_like(pos)
    t0 = time.perf_counter()
    pseudo_kernel(*args, out)
    compile_s = time.perf_counter() - t0
    err = float(np.abs(out - ref).max() / max(np.abs(ref).max(), 1e-300))
    reps = 2000
    t0 = time.perf_counter()
    for _ in range(reps):
        pseudo_kernel(*args, out)
    t_c = (time.perf_counter() - t0) / reps
    t0 = time.perf_counter()
    for _ in range(reps):
        pf(pos, v, e, alive, h)
    t_n = (time.perf_counter() - t0) / reps
    n = len(idx)
    print(f"N = {n}, {c['oi'].size} ordered candidate pairs; same forces to {err:.1e} (relative)")
    print(f"pseudo-forces, numpy (evac.model.forces):  {1e6 * t_n:7.1f} us per step = {1e6 * t_n / n:.3f} us per evacuee-step")
    print(f"pseudo-forces, compiled (numba {numba.__version__}): {1e6 * t_c:7.1f} us per step = "
          f"{1e6 * t_c / n:.3f} us per evacuee-step; compiling took {compile_s:.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
