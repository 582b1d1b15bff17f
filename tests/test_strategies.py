"""The strategy interface (docs/model.md §11): a policy reads a read-only per-step view, never
the sign system; compiled paths only for a kernel a class declares in its own body; each
strategy's parameters live with it (NAME.FIELD, the old flat names still accepted), checked
before any work, listed by ``./run.sh params`` and recorded in run.json; a new policy with a
parameter is one module (tests/strategies_example.py), run end to end."""
import dataclasses
import importlib
import json
import os
import sys
from dataclasses import dataclass

import numpy as np
import pytest

from evac.cli import main
from evac.model.geometry import Rect, Route, Sign
from evac.model.params import (ModelParams, ParameterError, as_dict, split_overrides, strategy_record,
                               with_overrides)
from evac.model.registry import Registry, declared, param
from evac.model.scene import Scene, load_scene
from evac.model.signs import BOTH, Situation, SignSystem
from evac.model.strategies import (COUNT_RULES, POLICIES, AdaptiveSign, AtStart, CooperativeSign, CountRule,
                                   InArm, JointPlan, Nearest, PolicyView, display_rule)

from conftest import CROSSROAD, SMALL, ROOT

# one crossroad (docs/model.md §7): area, upper arm to exit "1", lower arm to exit "2"
AREA, UP, LOW = Rect(5.25, 7.75, 0.0, 3.0), Rect(5.25, 7.75, 3.0, 6.5), Rect(5.25, 7.75, -3.5, 0.0)
SIGN = Sign("S", AREA, (Route("1", UP), Route("2", LOW)))
EXIT_XY = np.array([[6.5, 6.5], [6.5, -3.5]])
IN_UP, AREA_NEAR_UP, OUTSIDE = (6.5, 5.0), (6.5, 2.0), (1.0, 1.5)


def dist_of(xy):
    return np.linalg.norm(np.asarray(xy, float).reshape(-1, 2)[:, None] - EXIT_XY[None], axis=2)


# ---------------------------------------------------------------- compiled paths: declared, not inherited
class Inverted(AdaptiveSign):
    """Toy: policy B's display with its two routes swapped (a subclass of the adaptive sign)."""

    name = "toy_inverted"

    def display(self, counts):
        d = display_rule(counts, self.threshold)
        return np.where(d == BOTH, BOTH, 1 - d)


def test_kernels_are_declared_in_the_class_body_never_inherited():
    assert declared(AdaptiveSign, "kernel") == "threshold" and declared(AdaptiveSign(1.0), "kernel") == "threshold"
    assert declared(Inverted, "kernel") is None and Inverted.kernel == "threshold"   # inherited, not declared
    assert declared(InArm, "kernel") == "arms" and declared(type("Sub", (InArm,), {}), "kernel") is None
    assert declared(Nearest, "kernel") == "nearest" and declared(AtStart, "kernel") == "start_nearest"
    assert declared(CooperativeSign, "kernel") is None


@pytest.mark.parametrize("kernel", ["numpy", "compiled"])
def test_a_subclass_of_the_adaptive_sign_runs_its_own_display_under_either_kernel(kernel):
    """Three evacuees in the upper arm (3 > T = 1): B shows route 1 (exit "2"), the subclass
    route 0 (exit "1"), and its follower takes exit "1": the subclass never runs as B."""
    xy = np.array([IN_UP, IN_UP, IN_UP, AREA_NEAR_UP, OUTSIDE])
    got = {}
    for rule in (AdaptiveSign(1.0), Inverted(1.0)):
        ss = SignSystem((SIGN,), ["1", "2"], rule, 1.0, "in_arm", 1.0, np.random.default_rng(0), len(xy),
                        kernel=kernel)
        compiled = kernel == "compiled" and rule.name == "B"
        assert (ss._display_k is not None) == compiled and ss.fusable == compiled
        tgt = ss.update(0.0, xy, np.ones(len(xy), bool), dist_of(xy))
        got[rule.name] = (int(ss.display[0]), int(tgt[3]))
    assert got == {"B": (1, 1), "toy_inverted": (0, 0)}


# ---------------------------------------------------------------- the view
class Spy(CooperativeSign):
    """Policy C that keeps the view it was shown."""

    name = "toy_spy"

    def show(self, view):
        self.seen = view
        self.got = {"counts": view.counts, "targets": view.targets, "decided": view.decided,
                    "complier": view.complier, "fixed": view.fixed, "v0": view.v0, "open": view.open,
                    "routes": view.routes, "own": view.own, "sign_dist": view.sign_dist,
                    "exit_sign": view.exit_sign, "capacity": view.capacity, "heading": view.heading(),
                    "flows": view.flows(), "clear_way": view.clear_way(), "walking": view.walking(),
                    "plan": view.plan(np.array([[1.0, 2.0]] * len(view.targets)), np.full(len(view.targets), -1))}
        return super().show(view)


def test_a_shared_policy_reads_a_read_only_view_and_never_the_sign_system():
    xy = np.array([IN_UP, IN_UP, AREA_NEAR_UP, OUTSIDE])
    n = len(xy)
    spy = Spy()
    ss = SignSystem((SIGN,), ["1", "2"], spy, np.inf, "in_arm", 1.0, np.random.default_rng(0), n)
    centre = np.array([[6.5, 1.5]])
    ss.situation = Situation(sign_dist=dist_of(centre), capacity=np.array([2.0, 3.0]), speed=1.0, v0=np.full(n, 1.2),
                             exit_sign=np.array([0, 0]), distance=lambda i: dist_of(xy[i]),
                             distance_to=lambda i, e: dist_of(xy[i])[np.arange(len(i)), e],
                             plan=lambda a, f, t0, walk=None: np.argmin(a, axis=1))
    alive = np.array([True, True, True, False])
    ss.update(0.5, xy, alive, dist_of(xy))
    v = spy.seen
    assert type(v) is PolicyView and v.t == 0.5
    got = spy.got
    for name, a in got.items():
        if name == "plan":
            continue
        assert not a.flags.writeable, name
        with pytest.raises(ValueError, match="read-only"):
            a.flat[0] = a.flat[0]
    # what it holds: the alive three (index order), their targets (nearest: "1", "1", "1")
    assert got["counts"].tolist() == [[2, 0]] and got["targets"].tolist() == [0, 0, 0]
    assert got["heading"].tolist() == [3.0, 0.0] and got["flows"].tolist() == [2.0, 3.0]
    assert got["walking"].shape == (3, 2) and got["v0"].tolist() == [1.2] * 3 and got["open"].tolist() == [True, True]
    assert not got["decided"].any() and got["complier"].all() and not got["fixed"].any()   # before the decisions
    assert got["clear_way"].tolist() == [[True, True]] and got["plan"].tolist() == [0, 0, 0]
    assert v.decided is got["decided"] and ss.decided_at[2] == 0          # a snapshot: decided later, still False
    assert ss.counts.flags.writeable and ss.situation.sign_dist.flags.writeable   # the originals stay writable
    public = [getattr(v, a) for a in dir(v) if not a.startswith("_")]
    assert not any(isinstance(x, (SignSystem, Situation)) or isinstance(getattr(x, "__self__", None), SignSystem)
                   for x in public)


def test_a_display_policy_gets_read_only_counts():
    class Writer(AdaptiveSign):
        """Toy: tries to change the counts it is given."""
        name = "toy_writer"

        def display(self, counts):
            counts[0, 0] = 99
            return super().display(counts)
    ss = SignSystem((SIGN,), ["1", "2"], Writer(1.0), 1.0, "in_arm", 1.0, np.random.default_rng(0), 1)
    with pytest.raises(ValueError, match="read-only"):
        ss.update(0.0, np.array([IN_UP]), np.ones(1, bool), dist_of([IN_UP]))


# ---------------------------------------------------------------- parameters live with their strategy
def test_strategy_parameters_by_dotted_and_old_names_and_tables():
    m = ModelParams()
    c, j = m.params_of(CooperativeSign), m.params_of(JointPlan)
    assert (c.margin, c.predict, j.plan_every) == (8.0, "max", 2.0) and m.params_of(AdaptiveSign) is None
    m2 = with_overrides(m, {"C.margin": "4", "sign_predict": "sum", "J": {"plan_every": 3}}, "test")
    assert m2.params_of(CooperativeSign) == dataclasses.replace(CooperativeSign.params, margin=4.0, predict="sum")
    assert m2.params_of(JointPlan).plan_every == 3.0 and m2 != m
    assert (m2.sign_margin, m2.sign_predict, m2.plan_every, getattr(m2, "C.margin")) == (4.0, "sum", 3.0, 4.0)
    assert with_overrides(m, {"sign_margin": 4.0, "C.predict": "sum", "plan_every": 3.0}, "test") == m2
    d = as_dict(m2)   # run.json's model: the old flat names too
    assert (d["sign_margin"], d["sign_predict"], d["plan_every"]) == (4.0, "sum", 3.0)
    assert d["strategies"] == {"C.margin": 4.0, "C.predict": "sum", "J.plan_every": 3.0}
    assert with_overrides(ModelParams(), d, "round trip") == m2
    expected = {f"{name}.{f.name}" for _, name, cls in Registry.all_with_params()
                for f in dataclasses.fields(cls.params)}
    rec = strategy_record(m2)
    assert set(rec) == expected and {"C.margin", "C.predict", "J.plan_every"} <= expected
    assert rec["C.margin"] == 4.0 and rec["J.plan_every"] == 3.0
    assert split_overrides(["C.margin=4", "plan_every=3", "seed=2"]) == ({"C.margin": "4", "plan_every": "3"},
                                                                         {"seed": "2"})
    hash(m2)


def test_a_scene_model_table_sets_strategy_parameters_and_scene_data_keeps_them(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(open(CROSSROAD).read() + '\n[model]\nC.margin = 5\nJ.plan_every = 1.5\nsign_predict = "sum"\n')
    scene = load_scene(str(p))
    c = scene.model.params_of(CooperativeSign)
    assert (c.margin, c.predict, scene.model.params_of(JointPlan).plan_every) == (5.0, "sum", 1.5)
    again = Scene.from_dict(json.loads(json.dumps(scene.to_dict())))
    assert again.model == scene.model


@pytest.mark.parametrize("argv, needle", [
    (["--set", "C.nope=1"], "unknown parameter 'C.nope'; known: C.margin, C.predict"),
    (["--set", "C.margin=abc"], "'C.margin' needs a float, got 'abc'"),
    (["--set", "C.margin=-1"], "'C.margin' must be >= 0 s"),
    (["--set", "sign_margin=-1"], "'C.margin' must be >= 0 s"),
    (["--set", "C.predict=min"], "'C.predict' must be one of max, sum; got 'min'"),
    (["--set", "J.plan_every=0"], "'J.plan_every' must be > 0 s"),
    (["--set", "J.plan_every=inf"], "'J.plan_every' must be a finite number"),
    (["--set", "Q.margin=1"], "unknown parameter 'Q.margin'"),
])
def test_bad_strategy_parameters_exit_2_before_any_work(tmp_path, capsys, argv, needle):
    out = tmp_path / "run"
    rc = main(["simulate", CROSSROAD, "--out", str(out), "--policy", "C", *argv])
    err = capsys.readouterr().err
    assert rc == 2 and needle in err and err.startswith("error: "), err
    assert not out.exists()


def test_bad_strategy_parameter_in_a_scene_model_table(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text(open(CROSSROAD).read() + '\n[model]\nC.predict = 3\n')
    rc = main(["simulate", str(p), "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert rc == 2 and "'C.predict' needs a str, got 3" in err, err


def test_registry_refuses_ambiguous_or_malformed_parameters():
    @dataclass(frozen=True)
    class P:
        x: float = param(1.0, "s", "toy")

    class SameName(CountRule):
        """Toy count rule named like policy C, with parameters."""
        name = "C"
        params = P()
    with pytest.raises(ValueError, match="ambiguous"):
        COUNT_RULES.register(SameName)

    class NotFrozen(CountRule):
        """Toy with a class, not an instance, as params."""
        name = "toy_params"
        params = P
    with pytest.raises(TypeError, match="frozen dataclass"):
        COUNT_RULES.register(NotFrozen)
    assert "C" not in COUNT_RULES and "toy_params" not in COUNT_RULES


def test_params_lists_each_strategy_parameter_under_its_strategy(capsys):
    assert main(["params"]) == 0
    out = capsys.readouterr().out.splitlines()
    at = {ln.split()[0]: k for k, ln in enumerate(out) if ln.startswith("  ") and ln.split()}
    for key in strategy_record(ModelParams()):
        name = key.partition(".")[0]
        assert key in at and at[f"'{name}'"] < at[key], key          # listed after its strategy's line
    assert "s" in out[at["C.margin"]].split() and "sign_margin" in out[at["C.margin"]]
    assert "'max', 'sum'" in out[at["C.predict"]] and "plan_every" in out[at["J.plan_every"]]


# ---------------------------------------------------------------- a new policy: one module
@pytest.fixture
def example():
    sys.modules.pop("strategies_example", None)
    mod = importlib.import_module("strategies_example")   # registers "fixed_route"
    yield mod
    POLICIES.unregister(mod.FixedRoute.name)
    sys.modules.pop("strategies_example", None)


@pytest.mark.yade
def test_a_policy_with_a_parameter_from_one_module_runs_end_to_end(tmp_path, capsys, example):
    """tests/strategies_example.py's policy, run by its name with its parameter: every evacuee
    (all pass the sign) takes the route set (route 0: exit "1", route 1: exit "2"); run.json
    records the value; a bad value is refused before any work; unregistered, both are unknown."""
    import pandas as pd
    scene = os.path.join(ROOT, SMALL)
    for route, exit_ in ((0, 1), (1, 2)):
        d = tmp_path / f"r{route}"
        assert main(["simulate", scene, "--out", str(d), "--policy", "fixed_route",
                     "--set", f"fixed_route.route={route}"]) == 0
        agents = pd.read_csv(d / "agents.csv")
        meta = json.load(open(d / "run.json"))
        assert meta["status"] == "completed" and len(agents) == 20 and (agents["exit"] == exit_).all()
        assert meta["policy"] == "fixed_route" and meta["strategy_params"]["fixed_route.route"] == route
        assert meta["model"]["strategies"] == {"fixed_route.route": route}
        assert meta["strategy_params"]["C.margin"] == 8.0 and meta["model"]["sign_margin"] == 8.0
    assert main(["params"]) == 0
    assert "fixed_route.route" in capsys.readouterr().out
    assert main(["simulate", scene, "--out", str(tmp_path / "bad"), "--policy", "fixed_route",
                 "--set", "fixed_route.route=2"]) == 2
    assert "'fixed_route.route' must be 0 or 1" in capsys.readouterr().err and not (tmp_path / "bad").exists()
    POLICIES.unregister("fixed_route")
    with pytest.raises(ParameterError, match="unknown parameter 'fixed_route.route'"):
        with_overrides(ModelParams(), {"fixed_route.route": 0}, "test")
    assert main(["simulate", scene, "--out", str(tmp_path / "gone"), "--policy", "fixed_route"]) == 2
    POLICIES.register(example.FixedRoute)   # for the fixture's teardown


@pytest.mark.yade   # loading a sweep table / run.sh checks the YADE build
def test_a_parameter_table_sets_strategy_parameters_by_their_old_names(tmp_path):
    """A sweep table's column is a Python name (no '.'): the old flat names still work there."""
    from evac.workflows.sweep.jobs import load_jobs
    t = tmp_path / "c.table"
    t.write_text(f"description scene policy sign_margin sign_predict plan_every\n"
                 f"a '{SMALL}' 'C' 3.5 'sum' 1.5\nb '{SMALL}' 'C' 8 'max' 2\n")
    a, b = load_jobs(str(t))
    c = a.scene.model.params_of(CooperativeSign)
    assert (c.margin, c.predict, a.scene.model.params_of(JointPlan).plan_every) == (3.5, "sum", 1.5)
    assert b.scene.model.params_of(CooperativeSign) == CooperativeSign.params
    t.write_text(f"description scene sign_margin\na '{SMALL}' -1.0\n")
    with pytest.raises(Exception, match="'C.margin' must be >= 0 s"):
        load_jobs(str(t))
