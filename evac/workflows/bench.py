"""``./run.sh bench``: where the time of a step goes, at N = 250 and beyond (docs/performance.md).

Each case runs in its own process (clean peak memory, one YADE build): the paper's
corridor scene made k/3 times longer (k crossroads 28/3 m apart, 250 evacuees per three
crossroads: the same density), policy B with its signs. From a state 1 s into the
evacuation it measures

- the whole step: YADE's engines + the behaviour layer (PyRunner), µs per evacuee-step,
  and the split of the behaviour layer (the parts of Behaviour.timing: read state, guards,
  exits and recording, route choice and signs, navigation, one part per force term by its
  name - thrust, pseudo-forces, wall pseudo-forces when on - and write forces; older
  checkouts measured "navigation and thrust" as one part);
- YADE's engines alone from the same state (the PyRunner removed: no behaviour forces);
- set-up time (scene, navigation fields, placement, YADE world) and peak RSS.

Every case runs under each behaviour kernel (run option ``kernel``, docs/model.md §14:
``numpy``, the reference, and ``compiled``, the default), side by side; the compile time of
the compiled kernels is measured by two short runs, the first with an empty cache (run.json
``compile_s``). ``--peer`` adds JuPedSim on the same scenes; the targets table
(:data:`TARGETS`) says for each target met or missed and, for a miss, the parts that limit it.

``--repo DIR`` measures another checkout's ``evac`` package with this script (for the
before/after table of docs/performance.md). Wall times are for a quiet machine: the
command prints the load average it saw.
"""
from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time

from ..model.params import RunParams
from ..run import machine
from ..paths import REPO as HERE
from postprocess.tables import fmt, markdown_table
PITCH = 28.0 / 3.0   # m between crossroads (the paper's corridor)
KERNELS = ("numpy", "compiled")       # run option kernel (docs/model.md §14)
DEFAULT_KERNEL = RunParams().kernel   # what runs and the reproduction use
# the targets (docs/performance.md "Targets"): whole step per evacuee-step at N (µs), at most this many times YADE's
# engines alone at N, the paper's reproduction (Table 2 + Fig. 6 sweep) on 2 cores (s), and
# the speed-up over JuPedSim's social force model aimed at (N = 2,500)
TARGETS = {"step_us": {250: 1.5, 2500: 1.2}, "engines_ratio": {25000: 2.5}, "reproduction_s": 180.0,
           "peer_speedup": {2500: 3.0}}


def corridor_toml(k: int) -> str:
    """The paper's corridor with k crossroads (k = 3: scenes/corridor.toml), 250 k / 3 evacuees."""
    length = PITCH * k
    out = ["[scene]", f'name = "corridor_{k}"', f'description = "corridor with {k} crossroads"',
           "wall_thickness = 0.5", "t_max = 120.0", "", "[population]", f"count = {round(250 * k / 3)}", "",
           "[[passages]]", 'name = "main"', f"x = [0.0, {length:.6f}]", "y = [0.0, 3.0]", "",
           "[[spawn]]", f"x = [0.0, {length:.6f}]", "y = [0.0, 3.0]", ""]
    for i in range(k):
        c = PITCH * (i + 0.5)
        x0, x1 = c - 1.25, c + 1.25
        up, lo = str(2 * i + 1), str(2 * i + 2)
        out += ["[[passages]]", f"x = [{x0:.6f}, {x1:.6f}]", "y = [-3.5, 6.5]", "",
                "[[exits]]", f'name = "{up}"', f"at = [{c:.6f}, 6.5]", "width = 1.3", "",
                "[[exits]]", f'name = "{lo}"', f"at = [{c:.6f}, -3.5]", "width = 1.3", "",
                "[[signs]]", f'name = "s{i + 1}"', f"area = {{ x = [{x0:.6f}, {x1:.6f}], y = [0.0, 3.0] }}",
                f'routes = [ {{ exit = "{up}", arm = {{ x = [{x0:.6f}, {x1:.6f}], y = [3.0, 6.5] }} }},'
                f' {{ exit = "{lo}", arm = {{ x = [{x0:.6f}, {x1:.6f}], y = [-3.5, 0.0] }} }} ]', ""]
    return "\n".join(out)


CASE = r'''
import json, os, resource, sys, time
import numpy as np
from evac.model.scene import load_scene
from evac.model.params import RunParams
from evac.model.population import place_evacuees
from evac.model.streams import Streams
from evac.model.behaviour import Behaviour
from evac.engine import yade_bridge
scene_path, warm_s, measure_steps, engine_steps = sys.argv[1], float(sys.argv[2]), int(sys.argv[3]), int(sys.argv[4])
every = int(sys.argv[5]) if len(sys.argv) > 5 else 1
kernel = sys.argv[6] if len(sys.argv) > 6 else None
t0 = time.perf_counter()
preset = os.environ.get("EVAC_BENCH_PRESET")   # --preset (evac/model/presets.py); unset: the scene's
scene = load_scene(scene_path, {"preset": preset} if preset else None)
kw = dict(seed=1, policy="B", threshold=16.0, t_max=1e9, behaviour_every=every)
run = RunParams(**kw)
if kernel is not None and "kernel" in RunParams.__dataclass_fields__:   # older checkouts: numpy only
    run = RunParams(**kw, kernel=kernel)
xy0, v0 = place_evacuees(scene, 1)
t1 = time.perf_counter()
b = Behaviour(scene, run, xy0, v0, Streams(1).rng("compliance"))
compile_s = None
if getattr(run, "kernel", "numpy") == "compiled":
    try:   # the kernels' warm-ups (docs/model.md §14); none registered: nothing compiled
        from evac.model import compiled
        compile_s = compiled.compile_all()
    except (ImportError, AttributeError):
        pass
t2 = time.perf_counter()
w = yade_bridge.World(scene.model, run.dt, b.walls, xy0, scene.wall_thickness)
t3 = time.perf_counter()
warm = int(round(warm_s / run.dt))
w.run(b, warm)
for k in b.timing:
    b.timing[k] = 0.0
b.alive_steps, b.hook_s = 0, 0.0
n0 = int(w.alive.sum())
c0, p0 = time.perf_counter(), time.process_time()
steps = w.run(b, measure_steps)
whole, whole_cpu = time.perf_counter() - c0, time.process_time() - p0
evac_steps = b.alive_steps
n1 = int(w.alive.sum())
p1 = time.process_time()
eng = w.time_engines_only(engine_steps)
eng_cpu = time.process_time() - p1
n2 = int(w.alive.sum())
print(json.dumps({
    "n": len(xy0), "kernel": getattr(run, "kernel", "numpy"), "compile_s": compile_s,
    "alive_measured": [n0, n1], "steps": steps, "engine_steps": engine_steps,
    "us_per_evacuee_step": 1e6 * whole / evac_steps,
    "cpu_us_per_evacuee_step": 1e6 * whole_cpu / evac_steps,
    "behaviour_us_per_evacuee_step": 1e6 * b.hook_s / evac_steps,
    "engine_us_per_evacuee_step": 1e6 * eng / (engine_steps * n1),
    "engine_cpu_us_per_evacuee_step": 1e6 * eng_cpu / (engine_steps * n1),
    "split_us_per_evacuee_step": {k: 1e6 * v / evac_steps for k, v in b.timing.items()},
    "steps_per_s": steps / whole,
    "setup_s": t3 - t0, "setup_split_s": {"scene and placement": t1 - t0, "navigation, walls, behaviour": t2 - t1,
                                          "YADE world": t3 - t2},
    "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
}))
'''


def write_corridor(folder: str, k: int) -> str:
    """Write :func:`corridor_toml` (k crossroads) into ``folder``; return the file's path."""
    path = os.path.join(folder, f"corridor_{k}.toml")
    with open(path, "w") as f:
        f.write(corridor_toml(k))
    return path


def run_case(k: int, repo: str, steps: int, engine_steps: int, warm_s: float = 1.0, every: int = 1,
             kernel: str | None = None, cache: str | None = None, preset: str | None = None) -> dict:
    """One case in a fresh process using ``repo``'s evac package (``every``: behaviour_every,
    ``kernel``: run option kernel, None: the checkout's default; ``cache``: EVAC_CACHE_DIR,
    navigation fields and compiled kernels, default a new empty folder)."""
    with tempfile.TemporaryDirectory() as tmp:
        scene = write_corridor(tmp, k)
        env = {**os.environ, "PYTHONPATH": f"{repo}:/usr/lib/python3/dist-packages", "OMP_NUM_THREADS": "1",
               "EVAC_CACHE_DIR": cache or os.path.join(tmp, "cache")}
        env.pop("NUMBA_CACHE_DIR", None)   # the user's compiled kernels (evac.model.compiled.cache_dir)
        env.pop("EVAC_BENCH_PRESET", None)
        if preset:
            env["EVAC_BENCH_PRESET"] = preset
        argv = [scene, str(warm_s), str(steps), str(engine_steps), str(every)] + ([kernel] if kernel else [])
        p = subprocess.run([sys.executable, "-s", "-c", CASE, *argv],
                           capture_output=True, text=True, env=env, cwd=repo)
        if p.returncode != 0:
            raise RuntimeError(f"bench case k={k} failed:\n{p.stderr[-3000:]}")
        return json.loads(p.stdout.strip().splitlines()[-1])


def run_peers(cases, steps: int) -> dict:
    """JuPedSim (evac.workflows.peer, its own virtual environment) on the same corridor scenes, N <= 2,500."""
    from .peer import PEER_VERSION, PeerError, run_peer
    res = {"version": PEER_VERSION, "cases": []}
    for k in [k for k in cases if k <= 30]:
        with tempfile.TemporaryDirectory() as tmp:
            scene = write_corridor(tmp, k)
            try:
                r = run_peer(scene, steps)
            except PeerError as exc:
                print(f"bench: peer: {exc}", file=sys.stderr)
                res["error"] = str(exc)[:500]
                break
        r["n"] = round(250 * k / 3)
        res["cases"].append(r)
        for name, m in r.get("models", {}).items():
            if "us_per_agent_step" in m:
                print(f"bench: peer JuPedSim {PEER_VERSION} {name}, N = {r['n']}: "
                      f"{m['us_per_agent_step']:.2f} us/agent-step", file=sys.stderr)
    return res


def _peer_rows(after: dict) -> list[str]:
    """The peer's table: µs per agent-step per model, and ours at the same N."""
    peer = after.get("peer")
    if not peer or not peer.get("cases"):
        return [f"Peer (`--peer`): not measured ({peer['error']})", ""] if peer and "error" in peer else []
    ours = {n: c for (n, k), c in _ok_cases(after).items() if k == _main_kernel(after)}
    rows = [f"## Side by side with a peer (`--peer`: JuPedSim {peer['version']}, its own virtual environment)", "",
            "The same corridor scenes, the same start positions and free speeds, dt = 0.01 s, measured from 1 s "
            "into the evacuation; JuPedSim's agents walk to the nearest exit (no signs). Agents its model pushed out "
            "of the walkable area are removed and counted.", ""]
    table = []
    for r in peer["cases"]:
        for name, m in r.get("models", {}).items():
            if "us_per_agent_step" not in m:
                table.append([r["n"], name, f"failed: {m.get('error', '?')[:120]}"])
                continue
            o = ours.get(r["n"])
            table.append([r["n"], name, fmt(m["us_per_agent_step"]),
                          fmt(o["us_per_evacuee_step"]) if o else "",
                          fmt(o["us_per_evacuee_step"] / m["us_per_agent_step"]) if o else "",
                          m.get("agents_lost", 0)])
    return rows + [markdown_table(table, ["N", "model", "µs per agent-step",
                                          f"this project's whole step ({_main_kernel(after)} kernel)",
                                          "ratio (ours / peer)", "agents lost"]), ""]


def _machine() -> dict:
    return {"description": machine.line(), "cores": os.cpu_count(), "load_before": os.getloadavg()}


def timed(cmd: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, cwd=HERE, stdout=subprocess.DEVNULL)
    return time.perf_counter() - t0


def _simulate_corridor(repo: str, run_dir: str, env: dict, extra: list[str]):
    """``./run.sh simulate scenes/corridor.toml --out run_dir EXTRA`` in ``env``: (the whole
    command's wall time, its run.json or None if it failed, the finished process)."""
    t0 = time.perf_counter()
    p = subprocess.run([os.path.join(repo, "run.sh"), "simulate", os.path.join(repo, "scenes", "corridor.toml"),
                        "--out", run_dir, *extra], cwd=repo, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode != 0:
        return wall, None, p
    with open(os.path.join(run_dir, "run.json")) as f:
        return wall, json.load(f), p


def measure_compile(repo: str) -> dict:
    """The compiled kernels' compile time: the paper's corridor for 2 s, twice, with one empty
    cache (EVAC_CACHE_DIR and NUMBA_CACHE_DIR): the first run compiles, the second loads the
    machine code from the disk cache. run.json ``compile_s`` when the run records it, and each command's wall time."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "EVAC_CACHE_DIR": os.path.join(tmp, "cache"),
               "NUMBA_CACHE_DIR": os.path.join(tmp, "cache", "numba"),
               "EVAC_COLD_KERNELS": "compile"}   # compile before the first step (not the fast first run)
        for name in ("cold", "cached"):
            wall, meta, p = _simulate_corridor(repo, os.path.join(tmp, name), env,
                                               ["--policy", "B", "--t-max", "2", "--set", "kernel=compiled"])
            if meta is None:
                out["error"] = (p.stderr.strip().splitlines() or ["failed"])[-1][:300]
                return out
            out[name] = {"compile_s": meta.get("compile_s"), "wall_s": wall, "setup_s": meta.get("setup_s")}
    return out


def _wait_compiler(cache: str, timeout: float = 1800.0) -> float:
    """Wait until no process holds the kernel cache's compile lock (evac/model/compiled.py);
    seconds waited."""
    import fcntl
    t0 = time.perf_counter()
    os.makedirs(cache, exist_ok=True)
    fd = os.open(os.path.join(cache, "compile.lock"), os.O_RDWR | os.O_CREAT, 0o644)
    try:
        while time.perf_counter() - t0 < timeout:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                break
            except OSError:
                time.sleep(0.5)
    finally:
        os.close(fd)
    return time.perf_counter() - t0


def measure_first_run(repo: str) -> dict:
    """A new user's first run (docs/model.md §14 "Compilation"): ``./run.sh simulate
    scenes/corridor.toml --out D`` with an empty kernel cache (NUMBA_CACHE_DIR) and an empty
    navigation cache (EVAC_CACHE_DIR), whole command's wall time; then, once the background
    compiler has finished, the same command warm; and whether the two runs' CSV files are
    byte-identical."""
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        numba_dir = os.path.join(tmp, "numba")
        env = {**os.environ, "EVAC_CACHE_DIR": os.path.join(tmp, "cache"), "NUMBA_CACHE_DIR": numba_dir}
        env.pop("EVAC_COLD_KERNELS", None)
        for name in ("cold", "warm"):
            if name == "warm":
                out["background_compile_wait_s"] = _wait_compiler(numba_dir)
            wall, meta, p = _simulate_corridor(repo, os.path.join(tmp, name), env, [])
            if meta is None:
                out["error"] = (p.stderr.strip().splitlines() or ["failed"])[-1][:300]
                return out
            parts = meta.get("kernel_parts") or {}
            out[name] = {"wall_s": wall, "run_wall_s": meta.get("wall_s"), "setup_s": meta.get("setup_s"),
                         "compile_s": meta.get("compile_s"),
                         "numpy_parts": sorted(k for k, v in parts.items() if v == "numpy"),
                         "note": next((ln for ln in p.stderr.splitlines() if ln.startswith("note:")), None)}
        csvs = sorted(f for f in os.listdir(os.path.join(tmp, "warm")) if f.endswith(".csv"))
        out["identical_csv"] = all(open(os.path.join(tmp, "cold", f), "rb").read()
                                   == open(os.path.join(tmp, "warm", f), "rb").read() for f in csvs)
        out["csv_files"] = csvs
        _wait_compiler(numba_dir)   # nothing left writing into the folder being removed
    return out


def cmd_bench(args) -> int:
    cases = [3, 30] if args.quick else [3, 30, 300]
    if args.cases:
        cases = [int(c) for c in args.cases.split(",")]
    kernels = [k.strip() for k in args.kernels.split(",") if k.strip()]
    bad = [k for k in kernels if k not in KERNELS]
    if bad:
        print(f"bench: unknown kernel {bad[0]!r} (choose from {', '.join(KERNELS)})", file=sys.stderr)
        return 2
    if getattr(args, "first_run_only", False):
        r = measure_first_run(args.repo)
        print(f"bench: first run: {first_run_line(r)}", file=sys.stderr)
        print(json.dumps(r, indent=2))
        return 0 if "error" not in r else 1
    if args.from_json:
        if not args.doc:
            print("bench: --from-json only writes a report: give --doc FILE as well", file=sys.stderr)
            return 2
        with open(args.from_json) as f:
            return write_doc(json.load(f), args)
    preset = getattr(args, "preset", None)   # every case and the Table 2 timing (the Fig. 6 sweep: the paper's)
    out = {"machine": _machine(), "repo": os.path.abspath(args.repo), "commit": _commit(args.repo),
           "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
           "command": "./run.sh bench " + " ".join(sys.argv[2:]), "kernels": kernels,
           "default_kernel": DEFAULT_KERNEL, "preset": preset or "paper", "cases": []}
    print(f"bench: {out['machine']['description']}; load average {out['machine']['load_before']}", file=sys.stderr)
    with tempfile.TemporaryDirectory() as cache:   # one cache: the second kernel's set-up reads the fields
        for k in cases:
            steps = args.steps if k <= 30 else max(50, args.steps // 3)
            for kernel in kernels:
                try:
                    r = run_case(k, args.repo, steps, steps, kernel=kernel, cache=cache, preset=preset)
                except RuntimeError as exc:
                    r = {"n": round(250 * k / 3), "kernel": kernel, "error": str(exc).splitlines()[-1][:300]}
                r.setdefault("kernel", kernel)
                if "error" not in r and k <= 30 and args.repo == HERE and kernel == DEFAULT_KERNEL:
                    # the speed/accuracy study's recommended setting for large studies (docs/speed_accuracy.md)
                    try:
                        r2 = run_case(k, args.repo, steps, 10, every=2, kernel=kernel, cache=cache, preset=preset)
                        r["us_per_evacuee_step_every2"] = r2["us_per_evacuee_step"]
                    except RuntimeError as exc:
                        print(f"bench: behaviour_every=2 case failed: {str(exc).splitlines()[-1][:300]}",
                              file=sys.stderr)
                out["cases"].append(r)
                if "error" in r:
                    print(f"bench: N = {r['n']}, kernel {kernel}: {r['error']}", file=sys.stderr)
                else:
                    print(f"bench: N = {r['n']:6d}, kernel {kernel:8s}: whole step {r['us_per_evacuee_step']:.2f} "
                          f"us/evacuee-step (engines alone {r['engine_us_per_evacuee_step']:.2f}), "
                          f"{r['steps_per_s']:.0f} steps/s, set-up {r['setup_s']:.1f} s, "
                          f"peak {r['peak_rss_mb']:.0f} MB", file=sys.stderr)
    if "compiled" in kernels and args.repo == HERE and not args.no_compile_time:
        out["compile"] = measure_compile(args.repo)
        print(f"bench: compile time: {json.dumps(out['compile'])}", file=sys.stderr)
        out["first_run"] = measure_first_run(args.repo)
        print(f"bench: first run: {first_run_line(out['first_run'])}", file=sys.stderr)
    if args.peer:
        out["peer"] = run_peers(cases if not args.quick else [3], args.steps)
    if not args.quick and not args.no_reproduction:
        with tempfile.TemporaryDirectory(dir=os.path.join(HERE, "runs") if os.path.isdir(
                os.path.join(HERE, "runs")) else None) as tmp:
            # no --set: the default kernel, as a user reproducing the paper runs it
            t2 = timed(["./run.sh", "table2", "--out", os.path.join(tmp, "t2"), "--results", os.path.join(tmp, "r")]
                       + (["--preset", preset] if preset else []))
            f6 = timed(["./run.sh", "sweep", "--out", os.path.join(tmp, "sweep")])
        out["reproduction_wall_s"] = t2 + f6
        out["reproduction_split_s"] = {"table2": t2, "fig6_sweep": f6}
        out["reproduction_kernel"] = DEFAULT_KERNEL
        print(f"bench: reproduction: Table 2 {t2:.0f} s + Fig. 6 sweep {f6:.0f} s", file=sys.stderr)
    out["machine"]["load_after"] = os.getloadavg()
    path = args.json
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    with open(path, "w") as f:
        json.dump(out, f, indent=2)
        f.write("\n")
    print(f"bench: wrote {path}", file=sys.stderr)
    return write_doc(out, args)


def first_run_line(r: dict) -> str:
    """One line: a new user's first run (empty caches) and the warm run after it."""
    if "error" in r:
        return f"not measured ({r['error']})"
    return (f"empty caches {r['cold']['wall_s']:.1f} s (numpy parts: {', '.join(r['cold']['numpy_parts']) or 'none'}), "
            f"warm {r['warm']['wall_s']:.1f} s, CSV files {'byte-identical' if r['identical_csv'] else 'DIFFERENT'} "
            f"({len(r['csv_files'])}); the background compile ended {r['background_compile_wait_s']:.0f} s after "
            "the first run")


def write_doc(out: dict, args) -> int:
    """--doc: the Markdown report from this run's JSON (and --before's), plus --notes."""
    if args.doc:
        before = None
        if args.before:
            with open(args.before) as f:
                before = json.load(f)
        text = format_performance(out, before)
        if args.notes and os.path.exists(args.notes):
            with open(args.notes) as f:
                text += "\n" + f.read()
        with open(args.doc, "w") as f:
            f.write(text + "\n")
        print(f"bench: wrote {args.doc}", file=sys.stderr)
    return 0


def _commit(repo: str) -> str | None:
    """The checkout's commit (for the report), None outside git."""
    p = subprocess.run(["git", "-C", repo, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return p.stdout.strip() or None if p.returncode == 0 else None


CASE_HEADERS = ["N", "whole step, µs/evacuee-step", "CPU µs/evacuee-step", "YADE engines alone", "ratio",
                "whole step at behaviour_every=2", "steps/s", "set-up s", "peak RSS MB"]


def _kernel(c: dict) -> str:
    """A case's behaviour kernel (bench JSON from before the kernel option: numpy)."""
    return c.get("kernel") or "numpy"


def _ok_cases(out: dict) -> dict:
    """(N, kernel) -> case, the cases that ran."""
    return {(c["n"], _kernel(c)): c for c in out["cases"] if "error" not in c}


def _main_kernel(out: dict) -> str:
    """The kernel the targets are judged on: the default kernel if it was measured."""
    kernels = {_kernel(c) for c in out["cases"]}
    default = out.get("default_kernel", DEFAULT_KERNEL)
    return default if default in kernels or not kernels else sorted(kernels)[0]


def _case_table(cases) -> str:
    """The table of the cases: cost of a step, set-up, memory (a kernel column when the
    cases name their kernel)."""
    with_kernel = any("kernel" in c for c in cases)
    rows = []
    for c in cases:
        head = [c["n"]] + ([_kernel(c)] if with_kernel else [])
        if "error" in c:
            rows.append(head + [f"failed: {c['error']}"])
            continue
        rows.append(head + [fmt(c["us_per_evacuee_step"]), fmt(c["cpu_us_per_evacuee_step"]),
                            fmt(c["engine_us_per_evacuee_step"]),
                            fmt(c["us_per_evacuee_step"] / c["engine_us_per_evacuee_step"], 1),
                            fmt(c.get("us_per_evacuee_step_every2"), missing_as=""),
                            fmt(c["steps_per_s"], 0), fmt(c["setup_s"], 1), fmt(c["peak_rss_mb"], 0)])
    headers = CASE_HEADERS[:1] + (["kernel"] if with_kernel else []) + CASE_HEADERS[1:]
    return markdown_table(rows, headers)


def _split_rows(cases) -> list[str]:
    """The split of the behaviour layer per case (one line: the table), or nothing. Parts
    are the union over the cases, in order of appearance (a kernel may name other parts)."""
    ok = [c for c in cases if "error" not in c]
    if not ok:
        return []
    with_kernel = any("kernel" in c for c in ok)
    parts = []
    for c in ok:
        parts += [k for k in c["split_us_per_evacuee_step"] if k not in parts]
    rows = []
    for c in ok:
        sp = c["split_us_per_evacuee_step"]
        rest = c["behaviour_us_per_evacuee_step"] - sum(sp.values())
        rows.append([c["n"]] + ([_kernel(c)] if with_kernel else [])
                    + [fmt(sp.get(k), missing_as="") for k in parts] + [fmt(rest)])
    return [markdown_table(rows, ["N"] + (["kernel"] if with_kernel else []) + parts + ["rest of the hook"])]


def _peer_us(out: dict) -> dict:
    """(N, JuPedSim model) -> µs per agent-step."""
    res = {}
    for r in (out.get("peer") or {}).get("cases", []):
        for name, m in r.get("models", {}).items():
            if "us_per_agent_step" in m:
                res[(r["n"], name)] = m["us_per_agent_step"]
    return res


def _side_by_side(out: dict) -> list[str]:
    """One line per N: the whole step under each kernel, YADE's engines alone, the peer."""
    ok, peer = _ok_cases(out), _peer_us(out)
    kernels = [k for k in KERNELS if any(kk == k for _, kk in ok)] + sorted(
        {k for _, k in ok} - set(KERNELS))
    if not kernels:
        return []
    main = _main_kernel(out)
    models = sorted({m for _, m in peer})
    rows = []
    for n in sorted({n for n, _ in ok}):
        row = [n] + [fmt(ok[(n, k)]["us_per_evacuee_step"]) if (n, k) in ok else "" for k in kernels]
        if "numpy" in kernels and "compiled" in kernels:
            a, b = ok.get((n, "numpy")), ok.get((n, "compiled"))
            row.append(fmt(a["us_per_evacuee_step"] / b["us_per_evacuee_step"], 1) + "×" if a and b else "")
        c = ok.get((n, main))
        eng = c["engine_us_per_evacuee_step"] if c else None
        row += [fmt(eng, missing_as=""), fmt(c["us_per_evacuee_step"] / eng, 1) if c else ""]
        row += [fmt(peer.get((n, m)), missing_as="") for m in models]
        rows.append(row)
    headers = (["N"] + [f"whole step, {k} kernel" for k in kernels]
               + (["numpy / compiled"] if "numpy" in kernels and "compiled" in kernels else [])
               + ["YADE engines alone", f"ratio ({main} / engines)"] + [f"JuPedSim {m}" for m in models])
    return ["## Side by side (µs per evacuee-step)", "",
            f"The whole step under each behaviour kernel (run option `kernel`, docs/model.md §14; the default is "
            f"`{out.get('default_kernel', DEFAULT_KERNEL)}`), YADE's engines alone from the same state, and "
            "JuPedSim on the same scenes (`--peer`, µs per agent-step).", "",
            markdown_table(rows, headers), ""]


def _compile_rows(out: dict) -> list[str]:
    """The compile time of the compiled kernels: a first run with an empty cache, a second from it."""
    c = out.get("compile")
    in_case = [x["compile_s"] for x in out["cases"] if x.get("compile_s") is not None]
    if not c and not in_case:
        return []
    text = "Compile time of the compiled kernels: "
    if c and "error" in c:
        text += f"not measured ({c['error']})"
    elif c:
        def one(name):
            r = c[name]
            cs = f"compile_s {r['compile_s']:.2f} s" if r.get("compile_s") is not None else "compile_s not recorded"
            return f"{name} {cs}, whole command {r['wall_s']:.1f} s"
        text += ("the paper's corridor for 2 s, twice with one empty cache (run.json `compile_s`; the cold "
                 "command also builds the navigation fields): "
                 f"{one('cold')}; {one('cached')}")
    if in_case:
        text += ("; inside the bench's cases (the first compiles, the others load the cache): "
                 + ", ".join(f"{v:.2f}" for v in in_case) + " s")
    rows = [text + ".", ""]
    if out.get("first_run"):
        rows += [f"A new user's first run (`./run.sh simulate scenes/corridor.toml`, empty kernel and navigation "
                 f"caches): {first_run_line(out['first_run'])}.", ""]
    return rows


def _limits(c: dict, k: int = 3) -> str:
    """The largest parts of a case's whole step (behaviour parts, YADE's engines, the
    PyRunner and stepping outside the hook), µs per evacuee-step."""
    parts = dict(c["split_us_per_evacuee_step"])
    parts["rest of the hook"] = c["behaviour_us_per_evacuee_step"] - sum(parts.values())
    parts["YADE engines"] = c["engine_us_per_evacuee_step"]
    parts["PyRunner and stepping"] = (c["us_per_evacuee_step"] - c["behaviour_us_per_evacuee_step"]
                                      - c["engine_us_per_evacuee_step"])
    top = sorted(parts.items(), key=lambda kv: -kv[1])[:k]
    return "limited by " + ", ".join(f"{name} {fmt(v)}" for name, v in top)


def _met(ok: bool) -> str:
    return "**met**" if ok else "**missed**"


def targets_rows(out: dict, targets: dict = TARGETS) -> list[list[str]]:
    """[target, result] per target of :data:`TARGETS`: met or missed with the measured value
    (the default kernel's cases) and, for a miss, the parts that limit it."""
    ok, main, rows = _ok_cases(out), _main_kernel(out), []
    for n, lim in targets["step_us"].items():
        c = ok.get((n, main))
        name = f"whole step ≤ {lim} µs per evacuee-step at N = {n:,}"
        if c is None:
            rows.append([name, "not measured"])
            continue
        v = c["us_per_evacuee_step"]
        rows.append([name, f"{_met(v <= lim)}: {fmt(v)} µs ({main} kernel)" + ("" if v <= lim else f"; {_limits(c)}")])
    peer = _peer_us(out)
    for n, aim in targets.get("peer_speedup", {}).items():
        c, p = ok.get((n, main)), peer.get((n, "social_force"))
        name = f"about {aim:g}× faster than JuPedSim's social force model at N = {n:,}"
        if c is None or p is None:
            rows.append([name, "not measured (`--peer`)" if p is None else "not measured"])
            continue
        x = p / c["us_per_evacuee_step"]
        rows.append([name, f"{_met(x >= aim)}: {x:.1f}× ({fmt(p)} against {fmt(c['us_per_evacuee_step'])} µs)"])
    for n, lim in targets["engines_ratio"].items():
        c = ok.get((n, main))
        name = f"N = {n:,}: at most {lim:g}× YADE's engines alone"
        if c is None:
            rows.append([name, "not measured"])
            continue
        x = c["us_per_evacuee_step"] / c["engine_us_per_evacuee_step"]
        rows.append([name, f"{_met(x <= lim)}: {fmt(c['us_per_evacuee_step'])} µs against "
                           f"{fmt(c['engine_us_per_evacuee_step'])} for the engines, {x:.1f}×"
                     + ("" if x <= lim else f"; {_limits(c)}")])
    lim = targets["reproduction_s"]
    name = f"whole reproduction (Table 2 + Fig. 6 sweep) under {lim / 60:g} minutes on 2 cores"
    if "reproduction_wall_s" in out:
        r, t = out["reproduction_split_s"], out["reproduction_wall_s"]
        big = max(r, key=r.get)
        rows.append([name, f"{_met(t <= lim)}: {r['table2']:.0f} s + {r['fig6_sweep']:.0f} s = {t:.0f} s "
                           f"({out.get('reproduction_kernel', 'numpy')} kernel)"
                     + ("" if t <= lim
                        else f"; the larger part: {'Table 2' if big == 'table2' else 'the Fig. 6 sweep'}")])
    else:
        rows.append([name, "not measured (`--quick` or `--no-reproduction`)"])
    rows.append(["no accuracy lost", "not measured by the bench: the compiled kernels against the numpy reference "
                                     "(docs/model.md §14) and the four baseline runs byte for byte"])
    return rows


def format_performance(after: dict, before: dict | None = None) -> str:
    """docs/performance.md from bench JSON files (this code, and optionally an older checkout)."""
    m = after["machine"]
    out = ["# Performance: where the time of a step goes", "",
           f"Measured with `{after['command']}` on {m['description']} (load average before "
           f"{m['load_before'][0]:.2f}, after {m['load_after'][0]:.2f}); JSON: `results/bench.json`. "
           "Scene: the paper's corridor (N = 250), made 10x longer for N = 2,500 (30 crossroads, 60 exits, "
           "the same density) and 100x for N = 25,000 (300 crossroads, 600 exits), policy B with its signs, "
           "dt = 0.01 s, measured from the state 1 s into the evacuation. 'YADE engines alone': the same "
           "state stepped without the PyRunner; ratio = whole step / engines alone. 'behaviour_every=2': the "
           "behaviour forces recomputed every second step, whose accuracy cost `docs/speed_accuracy.md` "
           "measures (the default is 1, the paper's). Set-up: the first kernel's case builds the navigation "
           "fields, the next one reads them from the cache.", ""]
    out += _side_by_side(after)
    if before is not None:
        at = f" at commit {before['commit']}" if before.get("commit") else ""
        out += [f"## Before (`{before['repo']}`{at}, the code before the optimisation)", "",
                f"Measured with `{before['command']}` on {before['machine']['description']}"
                f"{' on ' + before['date'] if before.get('date') else ''}.",
                "", _case_table(before["cases"]), ""] + _split_rows(before["cases"]) + [""]
    at = f", commit {after['commit']}" if after.get("commit") else ""
    out += [f"## After (this code{at})" if before is not None else f"## This code{at}", "",
            _case_table(after["cases"]), "", "Split of the behaviour layer (µs per evacuee-step):", ""]
    out += _split_rows(after["cases"]) + [""]
    out += _compile_rows(after)
    out += _peer_rows(after)
    if "reproduction_wall_s" in after:
        r = after["reproduction_split_s"]
        out += [f"Whole reproduction on all cores ({after.get('reproduction_kernel', 'numpy')} kernel): Table 2 "
                f"(10 trials per policy) {r['table2']:.0f} s + Fig. 6 "
                f"sweep (310 runs) {r['fig6_sweep']:.0f} s = {after['reproduction_wall_s']:.0f} s.", ""]
    out += ["## Targets", "", markdown_table(targets_rows(after), ["target", "result"]), ""]
    return "\n".join(out)


def register(sub) -> None:
    from .options import preset_option
    p = sub.add_parser("bench", help="measure the cost of a step (N = 250, 2,500, 25,000) and of the reproduction",
                       parents=[preset_option()])
    p.add_argument("--quick", action="store_true", help="N = 250 and 2,500 only, no reproduction timing")
    p.add_argument("--json", default=os.path.join(HERE, "results", "bench.json"), help="where to write the JSON")
    p.add_argument("--repo", default=HERE, help="checkout whose evac package is measured (default: this one)")
    p.add_argument("--steps", type=int, default=300, help="measured steps per case (default 300)")
    p.add_argument("--cases", default=None, help="comma-separated crossroad counts (3 = the paper's corridor)")
    p.add_argument("--no-reproduction", action="store_true", help="skip timing Table 2 and the Fig. 6 sweep")
    p.add_argument("--kernels", default=",".join(KERNELS),
                   help=f"behaviour kernels to measure, comma-separated (default {','.join(KERNELS)})")
    p.add_argument("--first-run-only", action="store_true",
                   help="only time a new user's first run (empty caches: the kernels compile in the background) "
                        "and the warm run after it, and compare their files")
    p.add_argument("--no-compile-time", action="store_true",
                   help="skip the two short runs that time compiling the kernels (cold, then cached)")
    p.add_argument("--from-json", default=None, metavar="JSON",
                   help="measure nothing: write --doc from this bench JSON (with --before, --notes)")
    p.add_argument("--peer", action="store_true",
                   help="also run JuPedSim (pinned, in its own virtual environment, made on first use) on the "
                        "same scenes, N <= 2,500")
    p.add_argument("--doc", default=None, help="also write this Markdown report (e.g. docs/performance.md)")
    p.add_argument("--before", default=None, help="bench JSON of an older checkout, shown as 'before' in --doc")
    p.add_argument("--notes", default=os.path.join(HERE, "docs", "performance_notes.md"),
                   help="hand-written analysis appended to --doc (default docs/performance_notes.md)")
    p.set_defaults(func=cmd_bench)
