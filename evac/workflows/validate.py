"""``./run.sh validate [--quick] [--only NAMES]``: the validation tests (docs/validation.md), each a
scene under scenes/validation/ and a check in postprocess/validation.py with its criterion
and source; runs through :func:`evac.workflows.trials.run_jobs` (resumable, all cores,
run directories under runs/validate/), then docs/validation.md (one row per test) and the
tests' figures under results/validation/.

A test is a :class:`Test`: one or more :class:`Variant` (a scene and its run and model
overrides, e.g. a policy or an exit width), seeds 1..n of each, a check (postprocess/
validation.py; rooms and routes: postprocess/validation_rooms.py; RiMEA 4: postprocess/fundamental.py)
and optionally a figure (postprocess/validation_figures.py, validation_rooms.py, fundamental.py).
"""
from __future__ import annotations

import dataclasses
import os
import sys
from dataclasses import dataclass, field
from typing import Callable

from ..model.params import ModelParams, RunParams, with_overrides
from ..paths import DOCS, RESULTS, RUNS, SCENES
from ..run import machine
from .trials import Job, run_jobs
from postprocess import fundamental as FD
from postprocess import validation as V
from postprocess import validation_figures as F
from postprocess import validation_movement as M
from postprocess import validation_rooms as R
from postprocess.tables import markdown_table

VSCENES = os.path.join(SCENES, "validation")
VRUNS = os.path.join(RUNS, "validate")
DOC = os.path.join(DOCS, "validation.md")
FIGURES = os.path.join(RESULTS, "validation")
COLUMNS = ["test", "what it checks", "criterion (source)", "our value", "result", "command"]


@dataclass(frozen=True)
class Variant:
    """One scene of a test: ``scene`` a file under scenes/validation/ (or a path relative to
    scenes/ when it holds a '/'), ``run``: RunParams overrides (policy, dt, ...), ``model``:
    ModelParams overrides. ``key`` names the variant in the check's {key: run dirs} (None:
    the test's only scene, whose check gets a list of run directories)."""

    key: object
    scene: str
    run: dict = field(default_factory=dict)
    model: dict = field(default_factory=dict)

    def stem(self, test: str) -> str:
        if self.key is None:
            return test
        k = f"{self.key:g}" if isinstance(self.key, (int, float)) else str(self.key)
        return f"{test}.{k}"

    def path(self) -> str:
        return os.path.join(SCENES if "/" in self.scene else VSCENES, self.scene)


@dataclass(frozen=True)
class Test:
    """One validation test: what it checks, its criterion and source (shown in
    docs/validation.md), its variants, the check (run dirs -> V.Verdict), seeds per variant,
    trajectory sampling (s; 0 none), and the figure it draws (run dirs, png path) if any.
    ``quick_variants``: the variant keys --quick runs (default all); ``uses``: the name of
    another test whose runs this one checks (its own variants are then ignored); a test with
    neither variants nor ``uses`` runs nothing (its check gets an empty list); ``peer``:
    --peer runs it in JuPedSim too (same scenes and evacuees, the same check, or
    ``peer_check`` where the check's advice names our model)."""

    name: str
    title: str
    what: str
    criterion: str
    source: str
    variants: tuple
    check: Callable
    seeds: int = 1
    trajectories: float = 0.0
    plot: Callable | None = None
    quick_variants: tuple = ()
    uses: str = ""
    peer: bool = False   # also run in JuPedSim with --peer (evac/workflows/peer_validate.py)
    peer_check: Callable | None = None   # the check of the peer's runs (default: check)
    peer_models: tuple = ()   # the peer's models it runs in (default peer_validate.PEER_MODELS)

    def single(self) -> bool:
        return len(self.variants) == 1 and self.variants[0].key is None


def one(scene: str, **run) -> tuple:
    """The variants of a one-scene test."""
    return (Variant(None, scene, run),)


RIMEA9 = (Variant("four", "rimea09.toml"), Variant("two", "rimea09_two_closed.toml"))
RIMEA9_CRITERION = "closing two exits multiplies the time by 1.6-2.4; every run completes, no guard fired"
COUNTERFLOW = tuple(Variant(tag, f"counterflow_{tag}.toml") for tag in ("0", "1_6", "1_3", "1_2"))   # minority share
PEER_ALL = ("collision_free_speed", "social_force", "anticipation_velocity")   # JuPedSim's models
BOTTLENECK_EXTRA = (0.7, 0.8, 1.0, 1.1, 1.2, 2.5, 5.0)   # data widths beyond flow_width's (bottleneck_data.csv)

TESTS = (
    Test("rimea01", "RiMEA 1", "one evacuee walks 40 m along a 2 m corridor at 1.33 m/s",
         "arrives after 26-34 s", "RiMEA guideline, test 1", one("rimea01.toml"), V.check_rimea01,
         trajectories=0.1, plot=F.plot_rimea01, peer=True),
    Test("rimea06", "RiMEA 6", "20 evacuees round a left-hand corner of a 2 m corridor",
         "nobody's centre leaves the walkable area", "RiMEA guideline, test 6", one("rimea06.toml"),
         V.check_rimea06, seeds=5, trajectories=0.1, plot=F.plot_corner, peer=True),
    Test("nist2_1", "NIST 2.1", "one evacuee walks 40 m along a corridor at 1 m/s",
         "takes 40 s (our tolerance: ±1 s)", "NIST TN 1822, verification 2.1", one("nist2_1.toml"),
         V.check_nist2_1, trajectories=0.1, plot=F.plot_nist2_1),
    Test("nist4_1", "NIST 4.1", "30 evacuees in a corridor with an exit at each end; the west one "
         "closes at 2 s", "nobody uses the exit after it closed, everyone gets out",
         "NIST TN 1822, verification 4.1", one("nist4_1.toml"), V.check_closed_exit_unused, seeds=3,
         plot=F.plot_exit_use),
    Test("flow_width", "Flow against width", "one 20 m x 8 m room, one exit of 0.9-2.4 m, "
         "100-200 evacuees (the bottlenecks of ./run.sh capacity)",
         "flow about linear in the width (R² >= 0.95); specific flow 1.6-2.0 /(m s)",
         "Seyfried et al. 2009, Kretz et al. 2006, Liddle et al. 2011",
         tuple(Variant(w, f"study/bottleneck_w{w:g}.toml") for w in (0.9, 1.3, 1.8, 2.4)),
         V.check_flow_width, seeds=3, quick_variants=(0.9, 1.8), peer=True,
         peer_check=V.check_flow_width_bare, plot=FD.plot_flow_width),
    Test("flow_width_cn339", "Flow against width (c'_u = 339)", "the same with the damped reading "
         "c'_u = 339 N s/m (docs/model.md §4)",
         "flow about linear in the width (R² >= 0.95); specific flow 1.6-2.0 /(m s)",
         "Seyfried et al. 2009, Kretz et al. 2006, Liddle et al. 2011",
         tuple(Variant(w, f"study/bottleneck_w{w:g}.toml", model={"pseudo_cn": 339.0}) for w in (0.9, 1.3, 1.8, 2.4)),
         V.check_flow_width_bare, seeds=3, quick_variants=(0.9, 1.8), plot=FD.plot_flow_width),
    Test("rimea09_printed", "RiMEA 9 (printed c'_u)", "1,000 evacuees in a 30 m x 20 m room with four "
         "1 m exits, then with two of them closed; the pseudo-spring's normal damping as printed, "
         "c'_u = 3.39 N s/m (the default)", RIMEA9_CRITERION,
         "RiMEA guideline, test 9", RIMEA9, V.check_rimea09_printed, seeds=3, plot=F.plot_rimea09),
    Test("rimea09", "RiMEA 9 (c'_u = 339)", "the same with the damped reading c'_u = 339 N s/m "
         "(docs/model.md §4)", RIMEA9_CRITERION,
         "RiMEA guideline, test 9", tuple(dataclasses.replace(v, model={"pseudo_cn": 339.0}) for v in RIMEA9),
         V.check_rimea09, seeds=3, plot=F.plot_rimea09),
    Test("rimea07", "RiMEA 7", "the free speeds a population is given (RiMEA 9's 1,000 evacuees a seed)",
         "they follow the distribution asked for (RiMEA: Weidmann's age-dependent speeds; the paper's: "
         "U(0.8, 1.8) m/s)", "RiMEA guideline, test 7", (), V.check_rimea07, uses="rimea09"),
    Test("rimea08", "RiMEA 8", "how the results depend on the model's parameters",
         "a parameter study is made and reported", "RiMEA guideline, test 8", (), V.check_rimea08),
    Test("nist5_2", "NIST 5.2", "100 evacuees leave an 8 m x 5 m room by one 1 m exit",
         "the flow beside the 1.33 persons/s design value (no tolerance given: documented)",
         "NIST TN 1822, verification 5.2", one("nist5_2.toml"), R.check_nist5_2, seeds=3,
         plot=R.plot_nist5_2),
    Test("rimea10", "RiMEA 10", "40 evacuees in four rooms on a corridor, each room assigned to "
         "one of two exits (two rooms to the farther one)",
         "everyone out, each by exactly its room's assigned exit", "RiMEA guideline, test 10",
         one("rimea10.toml"), R.check_rimea10, seeds=3, plot=R.plot_rimea10),
    Test("rimea11", "RiMEA 11", "100 evacuees in a room with two exits, all nearer one; a sign in "
         "front of the doorways; policies A, B, C, O, J",
         "per policy: most (> 50 %) use the nearer exit and some (>= 5 %) switch to the other",
         "RiMEA guideline, test 11",
         tuple(Variant(p, "rimea11.toml", {"policy": p}) for p in ("A", "B", "C", "O", "J")),
         R.check_rimea11, seeds=3, plot=R.plot_rimea11, quick_variants=("A", "B")),
    Test("rimea11_queue", "RiMEA 11, choice queue", "RiMEA 11's room under the route choice that sees queues "
         "(model choice = \"queue\", docs/model.md §7 eq. 7.4); policies A, B, C, O, J",
         "per policy: most (> 50 %) use the nearer exit and some (>= 5 %) switch to the other",
         "RiMEA guideline, test 11; Bode et al. 2015 (exits chosen by the queues seen)",
         tuple(Variant(p, "rimea11.toml", {"policy": p}, {"choice": "queue"}) for p in ("A", "B", "C", "O", "J")),
         R.check_rimea11, seeds=3, plot=R.plot_rimea11, quick_variants=("A", "B")),
    Test("rimea12", "RiMEA 12", "100 evacuees: room, 1 m x 4 m corridor, room, 2 m exit",
         f"a jam ({R.JAM_COUNT}+ evacuees below {R.JAM_SLOW:g} v0 in a 2 m x 3 m area, {R.JAM_HOLD:g} s "
         "or more) at the corridor entrance, none at the final exit", "RiMEA guideline, test 12",
         one("rimea12.toml"), R.check_rimea12, seeds=3, trajectories=0.5, plot=R.plot_rimea12),
    Test("rimea04", "RiMEA 4", "speed against density in a 4 m corridor: crowds starting at 0.5-3 /m² "
         "(open end) and queues before exits of 0.6-2.4 m; classical measurement in a 12 m² area, "
         "steady samples (postprocess/fundamental.py)",
         "none numeric: compared with Weidmann's curve (1.34 m/s, 5.4 /m²) and the SFPE line",
         "RiMEA guideline, test 4; Weidmann 1993; SFPE handbook (Nelson and Mowrer)",
         tuple(Variant(f"d{r:g}", f"rimea04_d{r:g}.toml") for r in (0.5, 1.0, 1.5, 2.0, 2.5, 3.0))
         + tuple(Variant(f"w{w:g}", f"rimea04_w{w:g}.toml") for w in (0.6, 0.8, 1.0, 1.2, 1.6, 2.4)),
         FD.check_rimea04, seeds=3, trajectories=0.1, plot=FD.plot_rimea04,
         quick_variants=("d1", "d2", "w1.2")),
    Test("rimea04_speeds", "RiMEA 4 speeds", "RiMEA 4's runs (and a crowd starting at 4 /m²): the mean speed "
         "of the steady samples within 0.25 /m² of 1, 2, 3 and 4 /m²",
         "0.9-1.2 m/s at 1 /m², 0.5-0.7 at 2, 0.2-0.45 at 3, still moving (> 0.05 m/s) at 4",
         "around Weidmann 1993 (1.06, 0.61, 0.33, 0.16 m/s) and the SFPE handbook's line",
         (Variant("d4", "rimea04_d4.toml"),), M.check_rimea04_speeds, uses="rimea04",
         quick_variants=("d1", "d2", "d3", "d4", "w1.2")),
    Test("counterflow", "Counterflow", "38 m x 3 m corridor, 54 evacuees, two groups from opposite ends to the "
         "far end's exit, minority shares 0, 1/6, 1/3, 1/2; measured in the middle 8 m while both streams pass",
         f"everyone arrives; lane order parameter φ (lateral bins of {M.LANE_BIN:g} m) >= {M.LANE_MIN:g} at the "
         f"even split; its total flow within {100 * M.FLOW_TOLERANCE:.0f} % of the one-way flow (share 0) at the "
         "same density (flow / density, i.e. the mean speed along the corridor)",
         "Feliciani and Nishinari 2016, PRE 94 032304; Rex and Löwen 2007, PRE 75 051402", COUNTERFLOW,
         M.check_counterflow, seeds=3, trajectories=0.1, peer=True,
         peer_models=PEER_ALL),
    Test("corner", "Corner", "a 10 m x 8 m room of 100 evacuees empties into a 2.4 m corridor with a 1.2 m exit "
         "at its end, straight on or with a 90° turn",
         f"steady exit flow (postprocess/flows.py) after the turn >= {M.CORNER_MIN:g} x straight; everyone out",
         "our criterion; Zhang and Seyfried 2014 (the corner has the lowest flow)",
         (Variant("straight", "corner_straight.toml"), Variant("turn", "corner_turn.toml")),
         M.check_corner, seeds=3, peer=True, peer_models=PEER_ALL),
    Test("bottleneck", "Bottleneck against data", "flow against exit width (0.7-5 m, the room of Flow against "
         "width) at the widths of the measured data (scenes/validation/bottleneck_data.csv)",
         f"mean absolute error of the total flow at the data widths <= {M.BOTTLENECK_MAE:g} persons/s "
         "(JuPedSim's old test: 0.5), beside the data's own spread",
         "Seyfried et al. 2009; Kretz et al. 2006; Liddle et al. 2011; Liao et al. 2014",
         tuple(Variant(w, f"bottleneck_w{w:g}.toml") for w in BOTTLENECK_EXTRA), M.check_bottleneck, uses="flow_width",
         quick_variants=(0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 2.4, 2.5, 5.0), plot=M.plot_bottleneck),
)
ORDER = ("rimea01", "rimea04", "rimea04_speeds", "rimea06", "rimea07", "rimea08", "rimea09_printed", "rimea09",
         "rimea10", "rimea11", "rimea11_queue", "rimea12", "nist2_1", "nist4_1", "nist5_2", "flow_width",
         "flow_width_cn339", "bottleneck", "counterflow", "corner")
TESTS = tuple(sorted(TESTS, key=lambda t: ORDER.index(t.name)))   # the order of docs/validation.md
NOT_BUILT = ()


def source_of(test: Test) -> Test:
    """The test whose runs ``test`` checks: itself, or the one named by ``uses`` (with
    ``test``'s own variants added, filed under that test's name, and its quick variants)."""
    if not test.uses:
        return test
    src = next(t for t in TESTS if t.name == test.uses)
    if not test.variants:
        return src
    return dataclasses.replace(src, variants=src.variants + test.variants,
                               quick_variants=test.quick_variants or src.quick_variants)


# ---------------------------------------------------------------- presets

PAPER = "paper"   # the paper's model (today's defaults): its runs stay where they were


def preset_overrides(preset: str) -> dict:
    """The model overrides that run a test under movement-model ``preset`` (the presets
    contract: ModelParams field ``preset``, as ``--set preset=NAME``; evac/model/presets/
    NAME.toml, docs/model.md): none for the paper preset (its runs are the ones made before
    presets existed, resumed as they are), else {"preset": NAME}. The one place that
    knows how a preset reaches a run."""
    if preset == PAPER:
        return {}
    if "preset" not in {f.name for f in dataclasses.fields(ModelParams)}:
        raise ValueError(f"--preset {preset}: this build has no movement-model presets (ModelParams has no "
                         f"field 'preset'); use --preset {PAPER}")
    return {"preset": preset}


def preset_root(root: str, preset: str) -> str:
    """Where a preset's run directories go: ``root`` itself for the paper preset
    (runs/validate/<test>...), root/<preset>/ for any other."""
    return root if preset == PAPER else os.path.join(root, preset)


def parse_presets(text: str | None) -> list[str]:
    """--preset: a comma list of preset names (default the paper's), checked: no repeats,
    no name that is a folder of the validation runs (peer)."""
    names = [n.strip() for n in (text or PAPER).split(",") if n.strip()]
    if not names:
        raise ValueError(f"--preset: give at least one preset name (e.g. --preset {PAPER})")
    if len(set(names)) < len(names):
        raise ValueError(f"--preset {text}: a preset is named twice")
    bad = [n for n in names if n == "peer" or not n.replace("_", "").replace("-", "").isalnum()]
    if bad:
        raise ValueError(f"--preset: {bad[0]!r} cannot name a preset (letters, digits, - and _; not 'peer')")
    return names


def variants_of(test: Test, quick: bool = False) -> tuple:
    """The variants a run of the test uses (--quick: ``quick_variants`` if set)."""
    test = source_of(test)
    keep = set(test.quick_variants) if quick and test.quick_variants else None
    return tuple(v for v in test.variants if keep is None or v.key in keep)


def jobs_of(test: Test, seeds: int, root: str = VRUNS, quick: bool = False, scenes: dict | None = None,
            preset: str = PAPER) -> list[Job]:
    """The test's runs under ``preset``: per variant, seeds 1..seeds, run directories
    preset_root(root, preset)/<test>[.<key>].sNN; each run's time limit is its scene's
    ``t_max`` unless the variant sets one; the model overrides are the preset's
    (:func:`preset_overrides`), then the variant's. Every scene and override is checked
    here, before any run."""
    from ..model.scene import load_scene
    scenes = {} if scenes is None else scenes
    test = source_of(test)
    root = preset_root(root, preset)
    out = []
    for v in variants_of(test, quick):
        over = {**preset_overrides(preset), **v.model}
        model = {k: getattr(with_overrides(ModelParams(), over, f"{test.name}: model"), k) for k in over}
        key = (v.path(), tuple(sorted(model.items())))
        if key not in scenes:
            scenes[key] = load_scene(v.path(), model)
        base = with_overrides(RunParams(t_max=scenes[key].t_max, trajectories_every=test.trajectories),
                              v.run, f"{test.name}: run")
        for s in range(1, seeds + 1):
            name = f"{v.stem(test.name)}.s{s:02d}"
            out.append(Job(name, v.path(), dataclasses.replace(base, seed=s).validate(f"{test.name}: run"),
                           os.path.join(root, name), model_overrides=dict(model)))
    return out


def run_dirs_of(test: Test, seeds: int, root: str, quick: bool = False):
    """What the test's check gets: its run directories, or {key: run directories}."""
    test = source_of(test)
    if not test.variants:
        return []
    if test.single():
        return [os.path.join(root, f"{test.name}.s{s:02d}") for s in range(1, seeds + 1)]
    return {v.key: [os.path.join(root, f"{v.stem(test.name)}.s{s:02d}") for s in range(1, seeds + 1)]
            for v in variants_of(test, quick)}


RESULT = {True: "pass", False: "**fail**", None: "documented"}
PEER_COLUMNS = ["test", "criterion", "ours"]   # with the paper preset alone


def note_lines(verdicts: list[tuple[str, object]]) -> list[str]:
    """One bullet per verdict with a note: "- **title** (result): note"."""
    word = {True: "pass", False: "fail", None: "documented"}
    return [f"- **{t}** ({word[v.passed]}): {v.note}" for t, v in verdicts if v.note]


def columns_of(presets: list[str]) -> list[str]:
    """The table's columns: today's (COLUMNS) for the paper preset alone; with several
    presets, a value and a result column per preset."""
    if presets == [PAPER]:
        return list(COLUMNS)
    return COLUMNS[:3] + [f"{c}, {p}" for p in presets for c in ("our value", "result")] + COLUMNS[-1:]


def document(rows: list[list], command: str, figures: list[tuple[str, str]], notes: list[str],
             peer_rows: list[list] | None = None, peer_columns: list | None = None,
             peer_notes: list[str] = (), peer_setup: str = "", yade: str = "",
             presets: list[str] = (PAPER,)) -> str:
    """docs/validation.md: one row per test (result pass, **fail** or documented; a value
    and a result per preset when there are several), the notes (why a test fails and what
    the model would need, why one is documented), the side-by-side table with the peer if
    it ran (--peer), then the figures ((title, path relative to the document), ...)."""
    presets = list(presets)
    where = "the runs are under `runs/validate/`" + (
        "" if presets == [PAPER] else
        " (the paper preset's; preset NAME's under `runs/validate/NAME/`)")
    out = ["# Validation", "",
           f"Made by `{command}` on {machine.line()}, {machine.os_name()}"
           + (f", YADE {yade}" if yade else "") + ". Each test is a scene under "
           "`scenes/validation/` and a check in `postprocess/validation.py` (or the module it names), "
           f"whose docstring names the criterion's source; {where} "
           "(resumable: a finished run is not redone).", ""]
    if presets != [PAPER]:
        out += ["Movement-model presets side by side: " + ", ".join(f"`{p}`" for p in presets)
                + f" (`--preset {','.join(presets)}`; `{PAPER}` is the paper's model, today's defaults).", ""]
    out += ["**pass**: the criterion is met; **fail**: it is not, and the note says what the model would "
            "need; **documented**: the test has no numeric criterion, or asks for what the model does not "
            "model, and the note says which.", "",
            markdown_table(rows, columns_of(presets)), ""]
    if NOT_BUILT:
        out += ["Not built yet: " + ", ".join(NOT_BUILT) + ".", ""]
    if notes:
        out += ["## Notes", ""] + list(notes) + [""]
    if peer_rows:
        out += ["## Side by side with JuPedSim", "", markdown_table(peer_rows, peer_columns), "",
                peer_setup, ""]
        if peer_notes:
            out += list(peer_notes) + [""]
    if figures:
        out += ["## Figures", ""]
        for title, f in figures:
            out += [f"### {title}", "", f"![{title}]({f})", ""]
    return "\n".join(out)


def yade_of(jobs) -> str:
    """The YADE version the first finished run of ``jobs`` ran with (run.json), or ""."""
    from ..run import rundir
    for j in jobs:
        m = rundir.read_run_json(j.out_dir) or {}
        if m.get("yade_version"):
            return f"{m['yade_version']} ({m.get('precision', 'double')})"
    return ""


def _peer_models(t: Test) -> tuple:
    from . import peer_validate as P
    return t.peer_models or P.PEER_MODELS


def _run_peer(args, tests, seeds, root, scenes, preset) -> dict:
    """The peer twins of the peer tests' runs (under ``preset``'s evacuees), each in its
    models; {model: its run folder}."""
    from . import peer_validate as P
    dirs = {}
    models = [m for m in P.ALL_PEER_MODELS if any(m in _peer_models(t) for t in tests if t.peer)]
    for m in models:
        jobs = [j for t in tests if t.peer and m in _peer_models(t)
                for j in jobs_of(t, seeds[t.name], root, args.quick, scenes, preset)]
        dirs.update(P.run_all(jobs, preset_root(root, preset), args.peer_venv, args.jobs, models=(m,)))
    return dirs


def _peer_row(t: Test, verdicts: list, peer_dirs: dict, seeds: int, quick: bool, peer_verdicts: list) -> list:
    """One row of the side-by-side table: the test, its criterion, ours per preset, the
    peer's per model (— where the test does not run in it)."""
    from . import peer_validate as P
    row = [t.title, t.criterion] + [f"{x.value} ({RESULT[x.passed]})" for x in verdicts]
    for m in peer_dirs:
        if m not in _peer_models(t):
            row.append("—")
            continue
        pv = (t.peer_check or t.check)(run_dirs_of(t, seeds, peer_dirs[m], quick))
        row.append(f"{pv.value} ({RESULT[pv.passed]})")
        peer_verdicts.append((f"{t.title}, {P.COLUMN_LABELS[m]}", pv))
    return row


def cmd_validate(args) -> int:
    names = [t.name for t in TESTS]
    only = [n for n in (args.only or "").replace(",", " ").split() if n]
    bad = [n for n in only if n not in names]
    if bad:
        print(f"validate: error: --only: unknown test {', '.join(bad)}; the tests are {', '.join(names)}",
              file=sys.stderr)
        return 2
    tests = [t for t in TESTS if not only or t.name in only]
    seeds = {t.name: (1 if args.quick else source_of(t).seeds) for t in tests}
    root = os.path.abspath(args.runs or VRUNS)
    scenes: dict = {}
    try:
        presets = parse_presets(getattr(args, "preset", None))
        jobs = list({j.out_dir: j for p in presets for t in tests
                     for j in jobs_of(t, seeds[t.name], root, args.quick, scenes, p)}.values())
    except ValueError as exc:   # a bad preset, scene or override: before any run
        print(f"validate: error: {exc}", file=sys.stderr)
        return 2
    if args.peer:   # the peer's venv first: a missing one fails before our runs
        from . import peer_validate as P
        try:
            P.ensure_venv(args.peer_venv)
        except P.PeerError as exc:
            print(f"validate: error: --peer: {exc}", file=sys.stderr)
            return 2
    run_jobs(jobs, workers=args.jobs, label="validation runs", folder=root)
    peer_dirs = {}
    if args.peer:
        try:
            peer_dirs = _run_peer(args, tests, seeds, root, scenes, presets[0])
        except P.PeerError as exc:
            print(f"validate: error: --peer: {exc}", file=sys.stderr)
            return 2
    doc = os.path.abspath(args.doc or DOC)
    fig_dir = os.path.abspath(args.figures or FIGURES)
    rows, failed, figures, notes = [], 0, [], []
    peer_rows, peer_verdicts = [], []
    for t in tests:
        verdicts = []
        for p in presets:
            dirs = run_dirs_of(t, seeds[t.name], preset_root(root, p), args.quick)
            v = t.check(dirs)
            failed += v.passed is False
            verdicts.append(v)
            notes.append((t.title if p == PAPER else f"{t.title}, preset {p}", v))
            if t.plot is not None:
                pdir = fig_dir if p == PAPER else os.path.join(fig_dir, p)
                os.makedirs(pdir, exist_ok=True)
                png = os.path.join(pdir, f"{t.name}.png")
                t.plot(dirs, png)
                figures.append((t.title if p == PAPER else f"{t.title}, preset {p}",
                                os.path.relpath(png, os.path.dirname(doc))))
        also = "" if presets == [PAPER] else f" --preset {','.join(presets)}"
        rows.append([t.title, t.what, f"{t.criterion} ({t.source})"]
                    + [x for v in verdicts for x in (v.value, RESULT[v.passed])]
                    + [f"`./run.sh validate --only {t.name}{also}`"])
        if args.peer and t.peer:
            peer_rows.append(_peer_row(t, verdicts, peer_dirs, seeds[t.name], args.quick, peer_verdicts))
    command = ("./run.sh validate" + (" --quick" if args.quick else "") + (" --peer" if args.peer else "")
               + (f" --only {','.join(only)}" if only else "")
               + ("" if presets == [PAPER] else f" --preset {','.join(presets)}"))
    os.makedirs(os.path.dirname(doc), exist_ok=True)
    peer_columns = ["test", "criterion"] + (["ours"] if presets == [PAPER] else [f"ours, {p}" for p in presets])
    if args.peer:
        from . import peer_validate as P
        peer_columns += [P.COLUMN_LABELS[m] for m in peer_dirs]
    with open(doc, "w") as f:
        f.write(document(rows, command, figures, note_lines(notes), peer_rows, peer_columns,
                         note_lines(peer_verdicts), P.setup_note(list(peer_dirs)) if args.peer else "",
                         yade_of(jobs), presets))
    print(markdown_table(rows, columns_of(presets)))
    if peer_rows:
        print(markdown_table(peer_rows, peer_columns))
    print(f"wrote {doc}" + (f" and {len(figures)} figures in {fig_dir}" if figures else ""), file=sys.stderr)
    return 1 if failed else 0


def register(sub) -> None:
    from .options import jobs_option
    p = sub.add_parser("validate", parents=[jobs_option()],
                       help="validation tests (RiMEA, NIST TN 1822): docs/validation.md")
    p.add_argument("--quick", action="store_true", help="one seed per test")
    p.add_argument("--only", default=None, metavar="NAMES",
                   help=f"comma-separated tests ({', '.join(t.name for t in TESTS)})")
    p.add_argument("--doc", default=None, help="where validation.md goes (default docs/validation.md)")
    p.add_argument("--figures", default=None, help="where the figures go (default results/validation)")
    p.add_argument("--runs", default=None, help="run directories (default runs/validate)")
    p.add_argument("--peer", action="store_true",
                   help="also run the tests marked peer in JuPedSim (its own venv, made if missing; "
                        "run directories under RUNS/peer/) and add its columns")
    p.add_argument("--preset", default=None, metavar="NAMES",
                   help=f"comma-separated movement-model presets to run every test under, side by side "
                        f"(default {PAPER}; another preset's runs go to RUNS/NAME/)")
    p.add_argument("--peer-venv", default=None, metavar="DIR",
                   help="the peer's virtual environment (default ~/.cache/evac/peer-venv-jupedsim-VERSION)")
    p.set_defaults(func=cmd_validate)
