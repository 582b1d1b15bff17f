"""Every bulk way YADE 2023.02a's Python API offers to read the evacuees' state and write
their forces, timed per body (the table "YADE's side of a step" of docs/performance.md).

The scene is the bench's corridor (evac.workflows.bench.corridor_toml: N = 250, 2,500,
25,000 with 34, 304, 3,004 wall boxes), the discs at their start positions as
evac.engine.yade_bridge.World makes them, stepped 100 steps with a constant push so the
state is not trivial. Each method is called ``reps`` times; the table gives the fastest
call (the machine is shared: the minimum is the least disturbed), in µs per body.
Also: the PyRunner's own cost per step, and whether blockedDOFs change the engines' cost.

    PYTHONPATH=. OMP_NUM_THREADS=1 /usr/bin/python3 -s bench/yade_io.py [--n 250,2500,25000] [--json FILE]
"""
from __future__ import annotations

import argparse
import json
import os
import re
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, HERE)

from evac.engine import yade_bridge  # noqa: E402
from evac.model.population import place_evacuees  # noqa: E402
from evac.model.scene import load_scene  # noqa: E402
from evac.workflows.bench import write_corridor  # noqa: E402

_k = {250: 3, 2500: 30, 25000: 300}


def best(fn, reps: int) -> float:
    """Fastest of ``reps`` calls of fn(), seconds."""
    out = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return min(out)


def make_world(n: int, tmp: str, blocked: str = "zXYZ"):
    scene = load_scene(write_corridor(tmp, _k[n]))
    xy, _ = place_evacuees(scene, 1)
    w = yade_bridge.World(scene.model, 0.01, scene.walls(), xy, scene.wall_thickness)
    if blocked != "zXYZ":
        for i in w.ids.tolist():
            w.O.bodies[i].state.blockedDOFs = blocked
    push = np.tile([60.0, 0.0], (n, 1))

    def hook(world):
        world.read_state()
        world.apply_forces(push)
    w.run(hook, 100)
    return w


def read_methods(w, y) -> dict:
    """name -> zero-argument function reading x, y, vx, vy of the alive evacuees."""
    O, _utils, wr = w.O, y["_utils"], y["w"]
    cad, setref = _utils.coordsAndDisplacements, _utils.setRefSe3
    nw, ids = w.n_walls, w.ids.tolist()
    states = [O.bodies[i].state for i in ids]
    sub = wr.Subdomain()
    m = {}
    m["World.peek_state (2 coordsAndDisplacements, np.fromiter into columns)"] = w.peek_state

    def before():   # the earlier World.read_state: np.asarray per list, column_stack
        cx, dx = cad(0)
        cy, dy = cad(1)
        conv = lambda a: np.asarray(a[nw:], dtype=float)  # noqa: E731
        return np.column_stack((conv(cx), conv(cy))), np.column_stack((conv(dx), conv(dy))) / w.dt
    m["the earlier read (np.asarray per list, column_stack)"] = before
    m["coordsAndDisplacements(0), the call alone (one axis)"] = lambda: cad(0)
    m["setRefSe3(), the call alone"] = setref
    cx, _ = cad(0)
    m["np.asarray(list[nw:]) of one axis's list"] = lambda: np.asarray(cx[nw:], dtype=float)
    m["np.fromiter(list[nw:]) of one axis's list"] = lambda: np.fromiter(cx[nw:], float, len(cx) - nw)
    m["np.array(list) + slice of the array, one axis"] = lambda: np.array(cx, dtype=float)[nw:]

    def cad_array():   # one call per axis, arrays sliced afterwards
        a = np.array(cad(0), dtype=float)
        b = np.array(cad(1), dtype=float)
        setref()
        return a[:, nw:], b[:, nw:]
    m["2 coordsAndDisplacements as one np.array each + setRefSe3"] = cad_array
    m["cached state objects: s.pos[0], s.pos[1], s.vel[0], s.vel[1]"] = lambda: [
        (s.pos[0], s.pos[1], s.vel[0], s.vel[1]) for s in states]

    def cached_vec():
        out = []
        for s in states:
            p, v = s.pos, s.vel
            out.append((p[0], p[1], v[0], v[1]))
        return out
    m["cached states, one pos and one vel Vector3 each"] = cached_vec
    m["np.array([s.pos for s]) + np.array([s.vel for s])"] = lambda: (
        np.array([s.pos for s in states]), np.array([s.vel for s in states]))
    m["O.bodies[id].state.pos/vel per id"] = lambda: [
        (O.bodies[i].state.pos, O.bodies[i].state.vel) for i in ids]

    def iterate():
        return [(b.state.pos, b.state.vel) for b in O.bodies if b is not None and b.dynamic]
    m["for b in O.bodies: b.state.pos, b.state.vel"] = iterate
    m["Subdomain().getStateValuesFromIds(ids) (pos, vel, angVel, ori)"] = lambda: sub.getStateValuesFromIds(ids)
    m["getStateValuesFromIds + np.asarray"] = lambda: np.asarray(sub.getStateValuesFromIds(ids), dtype=float)
    return m


def write_methods(w, y, forces: np.ndarray) -> dict:
    """name -> zero-argument function giving every alive evacuee the force (fx, fy, 0)."""
    O, V, _utils, wr = w.O, y["Vector3"], y["_utils"], y["w"]
    add, perm = O.forces.addF, O.forces.setPermF
    ids = w.ids.tolist()
    fx, fy = forces[:, 0].tolist(), forces[:, 1].tolist()
    f3 = np.column_stack((forces, np.zeros(len(forces))))
    states = [O.bodies[i].state for i in ids]
    m = {}
    m["World.apply_forces (map(addF, ids, zip(fx, fy, 0)), cached ids)"] = lambda: w.apply_forces(forces)

    def loop_tuple():
        for i, a, b in zip(ids, forces[:, 0].tolist(), forces[:, 1].tolist()):
            add(i, (a, b, 0.0))
    m["addF loop, tuple (the earlier write)"] = loop_tuple

    def map_tuple():
        z = [0.0] * len(ids)
        list(map(add, ids, zip(forces[:, 0].tolist(), forces[:, 1].tolist(), z)))
    m["list(map(addF, ids, zip(fx, fy, 0)))"] = map_tuple

    def map_tuple_rows():
        list(map(add, ids, map(tuple, f3.tolist())))
    m["map(addF, ids, rows of an (n, 3) array as tuples)"] = map_tuple_rows

    def map_lists():
        list(map(add, ids, f3.tolist()))
    m["map(addF, ids, rows of an (n, 3) array as lists)"] = map_lists
    m["addF loop, Vector3 made in Python"] = lambda: [add(i, V(a, b, 0.0)) for i, a, b in zip(ids, fx, fy)]
    m["addF loop, numpy row (3,)"] = lambda: [add(i, f3[k]) for k, i in enumerate(ids)]
    m["setPermF loop, tuple"] = lambda: [perm(i, (a, b, 0.0)) for i, a, b in zip(ids, fx, fy)]
    m["state.vel = Vector3 per body (a state field)"] = lambda: [
        setattr(s, "vel", V(a, b, 0.0)) for s, a, b in zip(states, fx, fy)]
    m["_utils.setBodyVelocity(id, tuple, 'xy') per body"] = lambda: [
        _utils.setBodyVelocity(i, (a, b, 0.0), "xy") for i, a, b in zip(ids, fx, fy)]
    engines = [wr.ForceEngine(ids=[i], force=(0, 0, 0)) for i in ids[:min(len(ids), 2500)]]
    ne = len(engines)

    def force_engines():   # one ForceEngine per body: set its force (not run)
        for e, a, b in zip(engines, fx[:ne], fy[:ne]):
            e.force = (a, b, 0.0)
    m["one ForceEngine per body: e.force = tuple"] = (force_engines, ne)
    sub = wr.Subdomain()
    vals = sub.getStateValuesFromIds(ids)
    m["Subdomain().setStateValuesFromIds(ids, values) (pos, vel, angVel, ori)"] = lambda: sub.setStateValuesFromIds(
        ids, vals)
    O.forces.reset()   # drop the permanent forces set above
    return m


def _steps(O, steps: int) -> float:
    """Wall seconds of ``steps`` calls of O.step()."""
    step = O.step
    t0 = time.perf_counter()
    for _ in range(steps):
        step()
    return time.perf_counter() - t0


def engine_costs(n: int, tmp: str, steps: int, rounds: int = 5) -> dict:
    """µs per disc-step of the engines alone stepped by ``O.step()`` with the bridge's
    blockedDOFs 'zXYZ', with 'z' (rotations integrated) and '' (nothing blocked), and by one
    ``O.run(steps, True)``. The configurations alternate (the state evolves), ``rounds``
    rounds, the fastest of each counts."""
    w = make_world(n, tmp)
    O, ids = w.O, w.ids.tolist()
    eng = list(O.engines)
    O.engines = [e for e in eng if e.label != "evac_behaviour"]
    names = {"zXYZ": "engines alone, blockedDOFs 'zXYZ' (the bridge's), O.step() loop",
             "z": "engines alone, blockedDOFs 'z' (rotations integrated)",
             "": "engines alone, blockedDOFs '' (nothing blocked)",
             "run": "engines alone, one O.run(n, True) (polls every 40 ms)"}
    times = {k: [] for k in names}
    for _ in range(rounds):
        for k in names:
            for i in ids:
                O.bodies[i].state.blockedDOFs = "zXYZ" if k == "run" else k
            times[k].append(_time_run(O, steps) if k == "run" else _steps(O, steps))
    for i in ids:
        O.bodies[i].state.blockedDOFs = "zXYZ"
    O.engines = eng
    return {names[k]: 1e6 * min(v) / (steps * n) for k, v in times.items()}


def pyrunner_costs(steps: int = 2000, rounds: int = 8) -> dict:
    """The PyRunner's own cost, µs per step (independent of N): N = 250 stepped with and
    without it, alternating, the fastest of ``rounds`` rounds; and one O.run(1, True), ms."""
    y = yade_bridge.load()
    wr = y["w"]
    with tempfile.TemporaryDirectory() as tmp:
        w = make_world(250, tmp)
        O = w.O
        eng = list(O.engines)
        base = [e for e in eng if e.label != "evac_behaviour"]
        import __main__
        __main__.__dict__["_yade_io_noop"] = lambda: None

        def runner(cmd, ug):
            return base[:3] + [wr.PyRunner(command=cmd, iterPeriod=1, initRun=True, updateGlobals=ug)] + base[3:]
        cfg = {"none": base,
               "PyRunner 'pass', updateGlobals=True (the default)": runner("pass", True),
               "PyRunner 'pass', updateGlobals=False": runner("pass", False),
               "PyRunner calling a no-op function, updateGlobals=True": runner("_yade_io_noop()", True),
               "PyRunner calling a no-op function, updateGlobals=False": runner("_yade_io_noop()", False),
               "the bridge's PyRunner and hook, no behaviour (updateGlobals=False)": eng}
        times = {k: [] for k in cfg}
        for _ in range(rounds):
            for k, e in cfg.items():
                O.engines = e
                times[k].append(_steps(O, steps))
        O.engines = base
        out = {k: 1e6 * (min(v) - min(times["none"])) / steps for k, v in times.items() if k != "none"}
        out["one O.run(1, True), ms"] = 1e3 * min(_time_run(O, 1) for _ in range(5))
        O.engines = eng
    return out


def _time_run(O, steps: int) -> float:
    t0 = time.perf_counter()
    O.run(steps, True)
    return time.perf_counter() - t0


def measure(n: int, reps: int, steps: int) -> dict:
    y = yade_bridge.load()
    with tempfile.TemporaryDirectory() as tmp:
        w = make_world(n, tmp)
        res = {"n": n, "n_walls": w.n_walls, "read": {}, "write": {}}
        for name, fn in read_methods(w, y).items():
            res["read"][name] = 1e6 * best(fn, reps) / n
        forces = np.random.default_rng(1).normal(0.0, 50.0, (n, 2))
        for name, fn in write_methods(w, y, forces).items():
            count = n
            if isinstance(fn, tuple):
                fn, count = fn
            res["write"][name] = 1e6 * best(fn, reps) / count
        w.O.forces.reset()
        res["engines"] = engine_costs(n, tmp, steps)
    return res


def check_equal(n: int = 250) -> dict:
    """The fastest read and the read now used give the same arrays (bit for bit)."""
    y = yade_bridge.load()
    with tempfile.TemporaryDirectory() as tmp:
        w = make_world(n, tmp)
        cad, nw = y["_utils"].coordsAndDisplacements, w.n_walls
        xy, vel = w.peek_state()
        a, b = np.array(cad(0), dtype=float)[:, nw:], np.array(cad(1), dtype=float)[:, nw:]
        return {"pos": bool(np.array_equal(xy, np.column_stack((a[0], b[0])))),
                "vel": bool(np.array_equal(vel, np.column_stack((a[1], b[1])) / w.dt))}


def markdown(out: dict) -> str:
    """The tables of docs/performance.md: µs per body per method and N; the PyRunner."""
    ns = [c["n"] for c in out["cases"]]
    for c in out["cases"]:   # JSON written before the O.run row had one name for every N
        c["engines"] = {re.sub(r"O\.run\(\d+,", "O.run(n,", k): v for k, v in c["engines"].items()}
    lines = []
    for group, title in (("read", "read x, y, vx, vy"), ("write", "write (fx, fy, 0)"),
                         ("engines", "YADE's engines alone, µs per disc-step")):
        names = list(out["cases"][0][group])
        lines += ["", f"| {title} | " + " | ".join(f"N = {n:,}" for n in ns) + " |",
                  "|---" * (len(ns) + 1) + "|"]
        for name in names:
            lines.append(f"| {name} | " + " | ".join(f"{c[group].get(name, float('nan')):.3f}"
                                                     for c in out["cases"]) + " |")
    lines += ["", "| the PyRunner's own cost (N = 250) | µs per step |", "|---|---|"]
    lines += [f"| {k} | {v:.1f} |" for k, v in out["pyrunner"].items() if not k.endswith("ms")]
    lines += [f"| {k} | {v:.1f} ms |" for k, v in out["pyrunner"].items() if k.endswith("ms")]
    load = f"load average {out['load_before'][0]:.2f} before, {out['load_after'][0]:.2f} after"
    same = "bit-identical" if all(out["equal"].values()) else "DIFFERENT"
    return "\n".join([f"Fastest of repeated calls, µs per body ({load}). The bridge's read and one numpy array "
                      f"per axis gave {same} positions and velocities."] + lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", default="250,2500,25000")
    ap.add_argument("--reps", type=int, default=20)
    ap.add_argument("--steps", type=int, default=500_000, help="disc-steps per engine timing")
    ap.add_argument("--json", default=None)
    ap.add_argument("--markdown", default=None, metavar="JSON",
                    help="measure nothing: print the Markdown tables of an earlier --json")
    a = ap.parse_args()
    if a.markdown:
        with open(a.markdown) as f:
            print(markdown(json.load(f)))
        return 0
    out = {"load_before": os.getloadavg(), "cases": [], "equal": check_equal(), "pyrunner": pyrunner_costs()}
    for name, v in out["pyrunner"].items():
        print(f"  pyrunner {v:9.3f}  {name}", file=sys.stderr)
    for n in [int(v) for v in a.n.split(",")]:
        reps = a.reps if n <= 2500 else max(3, a.reps // 4)
        r = measure(n, reps, max(20, a.steps // n))
        out["cases"].append(r)
        print(f"N = {n}", file=sys.stderr)
        for group in ("read", "write", "engines"):
            for name, v in r[group].items():
                print(f"  {group:7s} {v:9.3f}  {name}", file=sys.stderr)
    out["load_after"] = os.getloadavg()
    text = json.dumps(out, indent=2)
    if a.json:
        with open(a.json, "w") as f:
            f.write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
