"""``./run.sh calibrate [--quick]``: fit the "calibrated" movement preset's free parameters
to measured movement data (docs/calibration.md).

What is fitted is data, not code: the free ModelParams fields, their ranges, the fixed ones
and the optimiser's budget in evac/model/presets/calibrated.fit.toml; the measured points,
each with its source, in data/movement_data.toml (points marked ``held_out`` are not
fitted and are reported as validation). The model's value of a point is measured on its
runs with the project's measuring functions (MEASURES: postprocess/flows.py via
postprocess/validation.py, postprocess/fundamental.py).

Optimiser: scipy.optimize.differential_evolution (deterministic for a seed), whose
population of each generation is run as one batch of runs on the cores
(evac/workflows/trials.py). Resumable: each parameter set's runs go into
runs/calibration/<hash of the parameters>/ (a finished run is skipped) and each evaluated
set is appended to results/calibration/history.csv, which a re-run reads back, so the same
command replays what was done at no cost and goes on where it stopped.

Writes: evac/model/presets/calibrated.toml (comments naming the data of each value),
results/calibration/ (history.csv, residuals.csv, one figure per target, history.png) and
docs/calibration.md. ``--quick``: the few parameters and points marked ``quick``, its own
budget, one seed, everything under runs/calibration_quick/ (no preset, no document).
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import os
import sys
import time
import tomllib
from dataclasses import dataclass
from typing import Callable

from ..model import presets
from ..model.params import ModelParams, ParameterError, RunParams, with_overrides
from ..paths import DOCS, REPO, RESULTS, RUNS, SCENES
from ..run import machine
from .trials import Job, run_jobs

FIT = os.path.join(os.path.dirname(presets.preset_path("paper")), "calibrated.fit.toml")
DATA = os.path.join(REPO, "data", "movement_data.toml")
PRESET = "calibrated"
CRUNS = os.path.join(RUNS, "calibration")
QUICK_RUNS = os.path.join(RUNS, "calibration_quick")
CRESULTS = os.path.join(RESULTS, "calibration")
DOC = os.path.join(DOCS, "calibration.md")
HISTORY = "history.csv"


class CalibrationError(ValueError):
    """A broken fit or data file (the message names the file and the key)."""


# ------------------------------------------------------------------ the data files
@dataclass(frozen=True)
class Free:
    name: str
    low: float
    high: float
    quick: bool = False
    note: str = ""


@dataclass(frozen=True)
class Point:
    x: object                  # float, or a str naming a scene part
    y: float | None = None     # a measured value, or
    low: float | None = None   # a band low-high
    high: float | None = None
    held_out: bool = False
    quick: bool = False

    def residual(self, value: float) -> float:
        """model − data (a band: 0 inside, the distance to its nearer end outside)."""
        if self.y is not None:
            return value - self.y
        return value - self.low if value < self.low else (value - self.high if value > self.high else 0.0)

    def label(self) -> str:
        return f"{self.x:g}" if isinstance(self.x, (int, float)) else str(self.x)


@dataclass(frozen=True)
class Target:
    name: str
    kind: str
    scene: str
    sigma: float
    source: str
    points: tuple
    x: str = "x"
    y: str = "y"
    cite: str = ""

    def scene_of(self, part: str) -> str:
        return os.path.join(SCENES, self.scene.replace("{x}", part))


@dataclass(frozen=True)
class FitSpec:
    free: tuple
    fixed: dict
    fixed_notes: dict
    targets: tuple
    seeds: tuple
    popsize: int
    maxiter: int
    optimiser_seed: int
    penalty: float
    path: str = FIT
    notes: tuple = ()


def _read(path: str) -> dict:
    try:
        with open(path, "rb") as f:
            return tomllib.load(f)
    except OSError as e:
        raise CalibrationError(f"{path}: cannot read it ({e.strerror})") from None
    except tomllib.TOMLDecodeError as e:
        raise CalibrationError(f"{path}: TOML syntax error: {e}") from None


def _need(path: str, d: dict, key: str, kind, where: str = ""):
    if key not in d:
        raise CalibrationError(f"{path}: {where}'{key}' is missing")
    v = d[key]
    if kind is float and isinstance(v, int) and not isinstance(v, bool):
        v = float(v)
    if not isinstance(v, kind) or isinstance(v, bool) and kind is not bool:
        raise CalibrationError(f"{path}: {where}'{key}' must be a {kind.__name__}, got {v!r}")
    return v


def load_targets(path: str = DATA) -> dict:
    """{name: Target} of a data file (checked: keys, kinds, points)."""
    doc = _read(path)
    out = {}
    for i, t in enumerate(doc.get("target", [])):
        w = f"target[{i}]."
        name = _need(path, t, "name", str, w)
        kind = _need(path, t, "kind", str, w)
        if kind not in MEASURES:
            raise CalibrationError(f"{path}: {w}'kind' {kind!r} unknown; known: {', '.join(MEASURES)}")
        sigma = _need(path, t, "sigma", float, w)
        if not sigma > 0:
            raise CalibrationError(f"{path}: {w}'sigma' must be > 0")
        pts = []
        for j, p in enumerate(_need(path, t, "points", list, w)):
            pw = f"{w}points[{j}]."
            unknown = set(p) - {"x", "y", "low", "high", "held_out", "quick"}
            if unknown:
                raise CalibrationError(f"{path}: {pw}unknown key {sorted(unknown)[0]!r}")
            has_y, has_band = "y" in p, "low" in p and "high" in p
            if has_y == has_band:
                raise CalibrationError(f"{path}: {pw}give either y or low and high")
            vals = {k: float(p[k]) for k in ("y", "low", "high") if k in p}
            if has_band and vals["low"] > vals["high"]:
                raise CalibrationError(f"{path}: {pw}'low' > 'high'")
            pts.append(Point(p["x"], held_out=bool(p.get("held_out", False)), quick=bool(p.get("quick", False)),
                             **vals))
        out[name] = Target(name, kind, _need(path, t, "scene", str, w), sigma, t.get("source", ""),
                           tuple(pts), t.get("x", "x"), t.get("y", "y"), t.get("cite", name))
    return out


def load_fit(path: str = FIT, data: str = DATA, quick: bool = False) -> FitSpec:
    """The fit of ``path`` (checked: free fields are float fields of ModelParams with
    low < high, fixed values pass ModelParams' checks, targets exist in ``data``);
    ``quick``: its [quick] budget, only the free parameters and points marked quick."""
    doc = _read(path)
    kinds = {f.name: f.type for f in dataclasses.fields(ModelParams)}
    free = []
    for i, f in enumerate(doc.get("free", [])):
        w = f"free[{i}]."
        name = _need(path, f, "name", str, w)
        if kinds.get(name) != "float":
            raise CalibrationError(f"{path}: {w}'name' {name!r} is not a float field of ModelParams "
                                   "(./run.sh params lists them)")
        lo, hi = _need(path, f, "low", float, w), _need(path, f, "high", float, w)
        if not lo < hi:
            raise CalibrationError(f"{path}: {w}needs low < high (got {lo:g}, {hi:g})")
        for v in (lo, hi):   # both ends must be possible values
            try:
                with_overrides(ModelParams(), {name: v}, f"{path}: {w}").validate(f"{path}: {w}range")
            except ParameterError as e:
                raise CalibrationError(str(e)) from None
        free.append(Free(name, lo, hi, bool(f.get("quick", False)), f.get("note", "")))
    fixed, notes = {}, {}
    for i, f in enumerate(doc.get("fixed", [])):
        name = _need(path, f, "name", str, f"fixed[{i}].")
        fixed[name], notes[name] = f.get("value"), f.get("note", "")
    try:
        obj = with_overrides(ModelParams(), fixed, f"{path}: fixed").validate(f"{path}: fixed")
    except ParameterError as e:
        raise CalibrationError(str(e)) from None
    fixed = {k: getattr(obj, k) for k in fixed}
    if set(fixed) & {f.name for f in free}:
        raise CalibrationError(f"{path}: a parameter is both fixed and free")
    known = load_targets(data)
    names = _need(path, doc, "targets", list)
    missing = [n for n in names if n not in known]
    if missing:
        raise CalibrationError(f"{path}: 'targets': {missing[0]!r} not in {data} ({', '.join(known)})")
    budget = {**doc, **(doc.get("quick", {}) if quick else {})}
    targets = [known[n] for n in names]
    if quick:
        free = [f for f in free if f.quick]
        targets = [dataclasses.replace(t, points=tuple(p for p in t.points if p.quick)) for t in targets]
        targets = [t for t in targets if t.points]
    if not free:
        raise CalibrationError(f"{path}: no free parameter" + (" marked quick" if quick else ""))
    return FitSpec(tuple(free), fixed, notes, tuple(targets), tuple(int(s) for s in budget.get("seeds", [1])),
                   int(budget.get("popsize", 4)), int(budget.get("maxiter", 4)),
                   int(doc.get("optimiser_seed", 1)), float(doc.get("penalty", 25.0)), path)


# ------------------------------------------------------------------ measuring
def _flows_by_part(dirs_by_part: dict) -> dict:
    from postprocess import validation as V
    return {k: float(V.compute_flow_width({1.0: d})["flow"].iloc[0]) for k, d in dirs_by_part.items()}


def all_completed(dirs) -> bool:
    """Every run completed (everyone out): a flow is measured only then; a run that timed
    out with evacuees inside clogged, and its few passings say nothing about the flow."""
    from ..run import rundir
    return all((rundir.read_run_json(d) or {}).get("status") == rundir.COMPLETED for d in dirs)


def measure_specific_flow(target: Target, point: Point, dirs_by_part: dict) -> float:
    """Steady exit flow (postprocess/flows.py, mean over the runs) / exit width = x; NaN
    unless every run completed (:func:`all_completed`)."""
    from postprocess import validation as V
    dirs = dirs_by_part[point.label()]
    if not all_completed(dirs):
        return math.nan
    df = V.compute_flow_width({float(point.x): dirs})
    return float(df["specific_flow"].iloc[0])


def measure_speed_density(target: Target, point: Point, dirs_by_part: dict) -> float:
    """Mean steady speed in the measuring area at density x (postprocess/fundamental.py:
    the samples of every density scene of the target, binned, interpolated at x)."""
    from postprocess import fundamental as FD
    binned = FD.compute_binned(FD.compute_fundamental(dirs_by_part))
    return FD.speed_at(binned, float(point.x))


def measure_flow_ratio(target: Target, point: Point, dirs_by_part: dict) -> float:
    """Steady flow of the first scene over that of the second (x = "first/second")."""
    a, b = point.label().split("/")
    if not all_completed(dirs_by_part[a] + dirs_by_part[b]):
        return math.nan
    f = _flows_by_part({a: dirs_by_part[a], b: dirs_by_part[b]})
    return f[a] / f[b] if f[b] > 0 else math.nan


def measure_all_out(target: Target, point: Point, dirs_by_part: dict) -> float:
    """Share of the evacuees out by the end of the runs (agents.csv)."""
    from postprocess import validation as V
    t = V.exit_times(dirs_by_part[point.label()])
    return float((~(t != t)).mean()) if len(t) else math.nan


# kind: (function, the scene parts of a point, trajectory sampling s)
MEASURES: dict = {
    "specific_flow": (measure_specific_flow, lambda t, p: [p.label()], 0.0),
    "speed_density": (measure_speed_density, lambda t, p: [q.label() for q in t.points], 0.1),
    "flow_ratio": (measure_flow_ratio, lambda t, p: p.label().split("/"), 0.0),
    "all_out": (measure_all_out, lambda t, p: [p.label()], 0.0),
}


# ------------------------------------------------------------------ one parameter set
def param_hash(values: dict) -> str:
    """The name of a parameter set's folder: a hash of its values (exact floats)."""
    text = json.dumps({k: repr(float(v)) if isinstance(v, float) else v for k, v in sorted(values.items())})
    return hashlib.sha1(text.encode()).hexdigest()[:12]


def usable(target: Target, points) -> tuple[list, list]:
    """(points whose scenes exist, notes on those skipped)."""
    fn, parts, _ = MEASURES[target.kind]
    ok, notes = [], []
    for p in points:
        missing = [s for s in parts(target, p) if not os.path.isfile(target.scene_of(s))]
        if missing:
            scene = os.path.relpath(target.scene_of(missing[0]), REPO)
            notes.append(f"{target.name} {p.label()}: skipped, no scene {scene}")
        else:
            ok.append(p)
    return ok, notes


def point_jobs(spec: FitSpec, overrides: dict, root: str, held_out: bool, scenes: dict) -> tuple[list, dict]:
    """The jobs of one parameter set (each scene checked once) and {(target, point): {part: dirs}}."""
    from ..model.scene import load_scene
    h = param_hash(overrides)
    jobs, where = {}, {}
    for t in spec.targets:
        _, parts, traj = MEASURES[t.kind]
        pts, _ = usable(t, [p for p in t.points if p.held_out == held_out or held_out is None])
        for p in pts:
            dirs = {}
            for part in parts(t, p):
                path = t.scene_of(part)
                key = (path, tuple(sorted(overrides.items())))
                if key not in scenes:
                    scenes[key] = load_scene(path, overrides)
                base = RunParams(t_max=scenes[key].t_max, trajectories_every=traj)
                dirs[part] = []
                for s in spec.seeds:
                    name = f"{os.path.splitext(os.path.basename(path))[0]}.s{s:02d}"
                    out = os.path.join(root, h, name)
                    jobs.setdefault(out, Job(name, path, dataclasses.replace(base, seed=s).validate(),
                                             out, model_overrides=dict(overrides)))
                    dirs[part].append(out)
            where[(t.name, p)] = dirs
    return list(jobs.values()), where


def measure_points(spec: FitSpec, where: dict) -> list[dict]:
    """One row per point: target, x, data (y or band), the model's value, residual, z."""
    rows = []
    by_name = {t.name: t for t in spec.targets}
    for (tn, p), dirs in where.items():
        t = by_name[tn]
        try:
            v = float(MEASURES[t.kind][0](t, p, dirs))
        except (KeyError, ValueError, IndexError, FileNotFoundError, ZeroDivisionError):
            v = math.nan
        r = p.residual(v) if math.isfinite(v) else math.nan
        rows.append({"target": tn, "x": p.label(), "y": p.y, "low": p.low, "high": p.high,
                     "held_out": p.held_out, "model": v, "residual": r, "z": r / t.sigma})
    return rows


def loss_of(rows: list[dict], penalty: float) -> float:
    """Mean over the fitted points of z² (residual / sigma), ``penalty`` for an unmeasured one."""
    z = [(r["z"] ** 2 if math.isfinite(r["z"]) else penalty) for r in rows if not r["held_out"]]
    return float(sum(z) / len(z)) if z else math.nan


# ------------------------------------------------------------------ the optimiser
class History:
    """results/calibration/history.csv: one row per evaluated parameter set (hash, the free
    values, loss, when), appended as each batch finishes; floats written exactly (repr)."""

    def __init__(self, path: str, names: list[str], fit: str = ""):
        """``fit``: a key of the fit (its free parameters, ranges, fixed values, points,
        seeds); rows of another fit in the same file are kept there and ignored."""
        self.path, self.names, self.fit = path, list(names), fit
        self.rows: dict = {}
        if os.path.exists(path):
            with open(path, newline="") as f:
                for r in csv.DictReader(f):
                    if r.get("fit", "") == fit:
                        self.rows[r["hash"]] = {**r, "loss": float(r["loss"]),
                                                **{n: float(r[n]) for n in self.names}}

    def add(self, h: str, values: dict, loss: float) -> None:
        cols = ["eval", "fit", "hash"] + self.names + ["loss", "utc"]
        row = {"eval": len(self.rows) + 1, "fit": self.fit, "hash": h,
               **{n: repr(float(values[n])) for n in self.names},
               "loss": repr(float(loss)), "utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}
        if os.path.exists(self.path):   # another fit's file: start a new one beside it
            with open(self.path, newline="") as f:
                head = next(csv.reader(f), [])
            if head != cols:
                os.replace(self.path, self.path + f".{int(time.time())}.old")
        new = not os.path.exists(self.path)
        os.makedirs(os.path.dirname(os.path.abspath(self.path)), exist_ok=True)
        with open(self.path, "a", newline="") as f:
            w = csv.DictWriter(f, fieldnames=cols)
            if new:
                w.writeheader()
            w.writerow(row)
        self.rows[h] = {**row, "loss": float(loss), **{n: float(values[n]) for n in self.names}}


def optimise(free, evaluate: Callable[[list[dict]], list[float]], history: History, popsize: int,
             maxiter: int, seed: int, key: Callable[[dict], str] = param_hash, stream=None) -> tuple[dict, float]:
    """Minimise ``evaluate`` (a batch of parameter dicts -> their losses) over the box of
    ``free`` with differential evolution; every generation is one batch. Sets already in
    ``history`` are not evaluated again (a re-run replays them), new ones are appended as
    their batch finishes. Returns (best values, best loss) over the whole history."""
    import numpy as np
    from scipy.optimize import differential_evolution
    names = [f.name for f in free]
    stream = sys.stderr if stream is None else stream

    def batch(_func, population):
        sets = [dict(zip(names, map(float, x))) for x in population]
        todo = {key(s): s for s in sets if key(s) not in history.rows}
        if todo:
            for (h, s), loss in zip(todo.items(), evaluate(list(todo.values()))):
                history.add(h, s, loss)
            best = min(history.rows.values(), key=lambda r: r["loss"])
            print(f"calibrate: {len(history.rows)} parameter sets evaluated, best loss {best['loss']:.4g}",
                  file=stream)
        return [history.rows[key(s)]["loss"] for s in sets]

    def unused(x):   # differential_evolution's func: every call goes through batch()
        raise AssertionError("evaluated through the batch map")

    differential_evolution(unused, [(f.low, f.high) for f in free], workers=batch, updating="deferred",
                           popsize=popsize, maxiter=maxiter, seed=seed, polish=False, init="latinhypercube",
                           tol=0.0, atol=0.0)
    ok = [r for r in history.rows.values() if all(n in r for n in names) and np.isfinite(r["loss"])]
    best = min(ok, key=lambda r: r["loss"]) if ok else None
    if best is None:
        return {}, math.nan
    return {n: float(best[n]) for n in names}, float(best["loss"])


def fit_key(spec: FitSpec) -> str:
    """A key of what a history row belongs to (free ranges, fixed values, points, seeds)."""
    what = {"free": [dataclasses.astuple(f)[:3] for f in spec.free], "fixed": spec.fixed,
            "seeds": list(spec.seeds), "points": [(t.name, [p.label() for p in t.points if not p.held_out])
                                                  for t in spec.targets]}
    return hashlib.sha1(json.dumps(what, sort_keys=True, default=repr).encode()).hexdigest()[:10]


def overrides_of(spec: FitSpec, values: dict) -> dict:
    """The model overrides of one parameter set: the paper preset, the fixed values, the
    free ones (over the scenes' own [model] keys)."""
    return {"preset": "paper", **spec.fixed, **values}


def real_evaluator(spec: FitSpec, root: str, workers: int | None, scenes: dict,
                   points_csv: str | None = None) -> Callable:
    """``evaluate`` of :func:`optimise`: the batch's runs (one run_jobs call, skipping
    finished ones), then each set's loss over its fitted points; each point's value is
    appended to ``points_csv`` (hash, target, x, model, residual, z)."""
    def evaluate(sets: list[dict]) -> list[float]:
        plans = [point_jobs(spec, overrides_of(spec, s), root, False, scenes) for s in sets]
        jobs = list({j.out_dir: j for js, _ in plans for j in js}.values())
        run_jobs(not_failed(jobs), workers=workers, label="calibrate", folder=root)
        losses = []
        for s, (_, where) in zip(sets, plans):
            rows = measure_points(spec, where)
            losses.append(loss_of(rows, spec.penalty))
            if points_csv:
                _append_points(points_csv, param_hash(overrides_of(spec, s)), rows)
        return losses
    return evaluate


def not_failed(jobs: list[Job]) -> list[Job]:
    """The jobs whose run directory does not hold a run a guard stopped: such a run is
    deterministic (same seed, same parameters), so a resume does not redo it; its point
    counts the penalty."""
    from ..run import rundir
    return [j for j in jobs if (rundir.read_run_json(j.out_dir) or {}).get("status") != rundir.FAILED]


def _append_points(path: str, h: str, rows: list[dict]) -> None:
    cols = ["hash", "target", "x", "model", "residual", "z"]
    new = not os.path.exists(path)
    with open(path, "a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols, extrasaction="ignore")
        if new:
            w.writeheader()
        for r in rows:
            w.writerow({**r, "hash": h})


def _toml_value(v) -> str:
    """A preset value as TOML writes it (true/false, a double-quoted string, a number)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    return json.dumps(v) if isinstance(v, str) else repr(v)


def write_preset(path: str, spec: FitSpec, best: dict, loss: float, command: str, n_evals: int,
                 rows: list[dict]) -> None:
    """The preset file: a header, the fixed values, the fitted ones, each with a comment
    naming the data it was fitted to (and what was held out)."""
    fitted = sorted({r["target"] for r in rows if not r["held_out"]})
    held = sorted({f"{r['target']} {r['x']}" for r in rows if r["held_out"]})
    by_name = {t.name: t for t in spec.targets}
    lines = ['# Movement preset "calibrated" (evac/model/presets.py; docs/calibration.md): ModelParams',
             "# overrides fitted to measured movement data (data/movement_data.toml) by",
             f"# `{command}` on {machine.line()}, {time.strftime('%Y-%m-%d', time.gmtime())}:",
             f"# {n_evals} parameter sets, loss {loss:.4g} (mean squared residual / sigma over the fitted points).",
             "# Free parameters and ranges: calibrated.fit.toml. Fitted to:"]
    for n in fitted:
        pts = ", ".join(r["x"] for r in rows if r["target"] == n and not r["held_out"])
        lines.append(f"#   {n} ({pts}): {by_name[n].cite}")
    if held:
        lines.append("# Held out (validation, not fitted): " + "; ".join(held))
    lines.append("")
    for k, v in spec.fixed.items():
        lines.append(f"{k} = {_toml_value(v)}   # fixed: {spec.fixed_notes.get(k, '')}")
    for f in spec.free:
        cites = "; ".join(by_name[n].cite for n in fitted)
        lines.append(f"{f.name} = {_toml_value(best[f.name])}   # fitted in [{f.low:g}, {f.high:g}] to {cites}"
                     + (f" ({f.note})" if f.note else ""))
    with open(path, "w") as fh:
        fh.write("\n".join(lines) + "\n")
    with open(path, "rb") as fh:    # what was written passes a preset's checks
        with_overrides(ModelParams(), tomllib.load(fh), path).validate(path)


def document(spec: FitSpec, best: dict, loss: float, rows: list[dict], command: str, n_evals: int,
             figures: list[str], notes: list[str], doc: str) -> str:
    """docs/calibration.md: what was fitted, to what (with sources), the values, the
    residuals of the fitted and of the held-out points."""
    from postprocess.tables import markdown_table
    out = ["# Calibration of the movement model", "",
           f"Made by `{command}` on {machine.line()}. The free parameters, their ranges and the fixed "
           "values are in `evac/model/presets/calibrated.fit.toml`; the measured points and their sources in "
           "`data/movement_data.toml`; the result is the `calibrated` preset, "
           "`evac/model/presets/calibrated.toml` (`--preset calibrated`). The paper preset is unchanged.", "",
           f"Method: differential evolution (scipy, seed {spec.optimiser_seed}, population {spec.popsize} x "
           f"parameters, {spec.maxiter} generations after the first), each parameter set run with seeds "
           f"{', '.join(map(str, spec.seeds))}; loss = mean over the fitted points of (model − data)² / sigma² "
           f"(a band: the distance outside it); {n_evals} parameter sets evaluated, best loss {loss:.4g}. "
           "Points marked held out were not fitted: they are the validation.", "",
           "## Values", "",
           markdown_table([[f.name, f"{best[f.name]:.4g}", f"{f.low:g}-{f.high:g}", f.note] for f in spec.free]
                          + [[k, f"{v!r}", "fixed", spec.fixed_notes.get(k, "")] for k, v in spec.fixed.items()],
                          ["parameter", "value", "range", "meaning"]), "",
           "## Fitted and held-out points", ""]
    fmt = (lambda v: "" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.3f}")
    table = [[r["target"], r["x"], fmt(r["y"]) if r["y"] is not None else f"{r['low']:g}-{r['high']:g}",
              fmt(r["model"]) or "not measured", fmt(r["residual"]), "held out" if r["held_out"] else "fitted"]
             for r in rows]
    out += [markdown_table(table, ["target", "x", "data", "model", "residual", "use"]), "", "## Sources", ""]
    for t in spec.targets:
        out.append(f"- **{t.name}** ({t.y} against {t.x}): {' '.join(t.source.split())}")
    if notes:
        out += ["", "## Notes", ""] + [f"- {n}" for n in notes]
    if figures:
        out += ["", "## Figures", ""] + [f"![{os.path.basename(f)}]({os.path.relpath(f, os.path.dirname(doc))})"
                                         for f in figures]
    return "\n".join(out) + "\n"


def cmd_calibrate(args) -> int:
    from postprocess import calibration as PC
    try:
        spec = load_fit(args.fit, args.data, args.quick)
        notes = []
        for t in spec.targets:
            notes += usable(t, t.points)[1]
        root = os.path.abspath(args.runs or (QUICK_RUNS if args.quick else CRUNS))
        res = os.path.abspath(args.results or (os.path.join(root, "results") if args.quick else CRESULTS))
        if args.seeds:
            spec = dataclasses.replace(spec, seeds=tuple(int(s) for s in args.seeds.split(",")))
        scenes: dict = {}
        # every scene with the range's two ends checked before any run
        for corner in ({f.name: f.low for f in spec.free}, {f.name: f.high for f in spec.free}):
            point_jobs(spec, overrides_of(spec, corner), root, None, scenes)
    except (CalibrationError, ParameterError) as e:
        print(f"calibrate: error: {e}", file=sys.stderr)
        return 2
    command = "./run.sh calibrate" + (" --quick" if args.quick else "")
    n_pts = sum(len(usable(t, [p for p in t.points if not p.held_out])[0]) for t in spec.targets)
    print(f"calibrate: {len(spec.free)} free parameters ({', '.join(f.name for f in spec.free)}), {n_pts} "
          f"fitted points, seeds {list(spec.seeds)}; runs in {root}, history in {res}", file=sys.stderr)
    history = History(os.path.join(res, HISTORY), [f.name for f in spec.free], fit_key(spec))
    os.makedirs(res, exist_ok=True)
    evaluate = real_evaluator(spec, root, args.jobs, scenes, os.path.join(res, "points.csv"))
    best, loss = optimise(spec.free, evaluate, history, spec.popsize, spec.maxiter, spec.optimiser_seed,
                          key=lambda s: param_hash(overrides_of(spec, s)))   # hash = the set's run folder
    if not best:
        print("calibrate: no parameter set could be evaluated", file=sys.stderr)
        return 1
    jobs, where = point_jobs(spec, overrides_of(spec, best), root, None, scenes)   # fitted and held out
    run_jobs(not_failed(jobs), workers=args.jobs, label="calibrate (best, held-out points)", folder=root)
    rows = measure_points(spec, where)
    os.makedirs(res, exist_ok=True)
    import pandas as pd
    resid = PC.compute_residuals(pd.DataFrame(rows))
    resid.to_csv(os.path.join(res, "residuals.csv"), index=False)
    figs = [PC.plot_target(resid, t.name, t.x, t.y, os.path.join(res, f"{t.name}.png")) for t in spec.targets
            if (resid["target"] == t.name).any()]
    figs.append(PC.plot_history(PC.compute_history(history_frame(history)), os.path.join(res, "history.png")))
    # --quick: the preset it would write and its document beside its results, not in the repository's
    preset = os.path.join(res, "calibrated.toml") if args.quick else presets.preset_path(PRESET)
    write_preset(preset, spec, best, loss, command, len(history.rows), rows)
    doc = os.path.join(res, "calibration.md") if args.quick else os.path.abspath(args.doc or DOC)
    text = document(spec, best, loss, rows, command, len(history.rows), figs, notes, doc)
    with open(doc, "w") as f:
        f.write(text)
    print(text)
    print(f"calibrate: wrote {preset}, {doc}, {res}/residuals.csv, history.csv and {len(figs)} figures",
          file=sys.stderr)
    return 0


def history_frame(history: History):
    import pandas as pd
    return pd.DataFrame([{"eval": int(r["eval"]), "loss": r["loss"]} for r in history.rows.values()])


def register(sub) -> None:
    from .options import jobs_option
    p = sub.add_parser("calibrate", parents=[jobs_option()],
                       help="fit the calibrated movement preset to measured data: evac/model/presets/calibrated.toml, "
                            "results/calibration/, docs/calibration.md")
    p.add_argument("--quick", action="store_true",
                   help="the parameters and points marked quick, one seed, the [quick] budget (minutes); "
                        "runs and results under runs/calibration_quick/ (no preset, no document)")
    p.add_argument("--fit", default=FIT, help="the fit file (default evac/model/presets/calibrated.fit.toml)")
    p.add_argument("--data", default=DATA, help="the measured data (default data/movement_data.toml)")
    p.add_argument("--seeds", default=None, metavar="1,2", help="seeds of every point (default: the fit file's)")
    p.add_argument("--runs", default=None, help="run directories (default runs/calibration)")
    p.add_argument("--results", default=None, help="history, residuals, figures (default results/calibration)")
    p.add_argument("--doc", default=None, help="the document to write (default docs/calibration.md)")
    p.set_defaults(func=cmd_calibrate)
