"""Model and run parameters (docs/model.md; the paper's Table 1), as frozen dataclasses.

Every field is in SI units, stated with its meaning in the field's metadata (``param``;
``./run.sh params`` prints them). A scene file's ``[model]`` table
and the command line's ``--set KEY=VALUE`` override fields of :class:`ModelParams`;
``--seed``, ``--dt`` ... set :class:`RunParams`. Both are checked by ``validate()``
before YADE sees them (YADE aborts the whole process on some bad values). A parameter
that names a strategy (policy, count, thrust, pseudo_overlap, choice) is checked against
its registry (evac/model/strategies.py): an unknown name is refused with the known ones.
:class:`GuardConfig` (``RunParams.guards``, ``--set guards.KEY=VALUE``) sets the guards.
"""
from __future__ import annotations

import dataclasses
import functools
import math
import typing
from dataclasses import dataclass, field, fields
from pathlib import Path

from .registry import ParameterError, Registry
from .strategies import AVOIDANCE, CHOICE_RULES, COUNT_RULES, POLICIES, PSEUDO_OVERLAPS, SPEED_RULES, THRUST_RULES
from .strategies import STEERING

__all__ = ["ParameterError", "ModelParams", "RunParams", "GuardConfig", "param", "choice_names",
           "with_overrides", "split_overrides", "as_dict", "param_fields", "PRESET_DIR", "PresetNames"]

PRESET_DIR = Path(__file__).with_name("presets")   # movement presets: NAME.toml (evac/model/presets.py)


class PresetNames:
    """The known movement presets: the ``NAME.toml`` files of PRESET_DIR (evac/model/presets.py),
    listed when asked, so a preset file added is known without code changes; "paper" (the
    defaults, ModelParams' default ``preset``) always."""

    def __iter__(self):
        return iter(sorted({p.stem for p in PRESET_DIR.glob("*.toml") if "." not in p.stem} | {"paper"}))

    def __contains__(self, name) -> bool:
        return name in tuple(self)


def param(default, unit: str, help: str, choices=None, **kw):
    """A parameter field: its default, unit ("1" dimensionless, "" none) and meaning in the
    field's metadata (``./run.sh params`` prints them); ``choices``: the registry (or tuple
    of names) its value must be in."""
    meta = {"unit": unit, "help": help}
    if choices is not None:
        meta["choices"] = choices
    return field(default=default, metadata=meta, **kw)


def choice_names(choices) -> tuple[str, ...]:
    """Known names of a field's ``choices`` (a Registry or a tuple)."""
    return choices.names() if isinstance(choices, Registry) else tuple(choices)


def _check_choices(obj, where: str, prefix: str = "") -> None:
    """Every field with ``choices`` holds a known name (ParameterError with the known ones)."""
    for f in fields(obj):
        choices = f.metadata.get("choices")
        if choices is None:
            continue
        v = getattr(obj, f.name)
        if isinstance(choices, Registry):
            if v not in choices:
                choices.get(v, where)           # raises, naming the known names
        elif v not in choices:
            raise ParameterError(f"{where}: '{prefix}{f.name}' must be one of {', '.join(choices)}; "
                                 f"got {v!r}")


@dataclass(frozen=True)
class ModelParams:
    """Physical and behavioural parameters (Table 1 of the paper; docs/model.md §1-§7)."""

    # §1 evacuee
    radius: float = param(0.215, "m", "disc radius r")
    mass: float = param(60.0, "kg", "mass m")
    v0_min: float = param(0.8, "m/s", "lower bound of the free speed U(v0_min, v0_max)")
    v0_max: float = param(1.8, "m/s", "upper bound of the free speed")
    # §2 physical contact (pair values: evacuee-evacuee and evacuee-wall)
    kn: float = param(9.18e3, "N/m", "normal spring k_u")
    cn: float = param(1.10e3, "N s/m", "normal dashpot c_u")
    ks: float = param(4.09e2, "N/m", "tangential spring k_v")
    cs: float = param(2.47e2, "N s/m", "tangential dashpot c_v")
    friction_coefficient: float = param(0.5, "1", "Coulomb limit mu |F_n| on the elastic tangential force "
                                        "(docs/model.md §2); 0 = no tangential force")
    # §3 thrust
    thrust_max: float = param(174.0, "N", "F_g")
    thrust: str = param("velocity_gap", "", "thrust rule (docs/model.md §3)", THRUST_RULES)
    # §4 pseudo-spring (personal space)
    pseudo: bool = param(True, "", "False switches pseudo-forces off (no neighbour search)")
    pseudo_radius: float = param(0.8, "m", "A_h")
    viewing_angle: float = param(100.0, "degree", "theta (full angle, centred on e_i)")
    pseudo_kn: float = param(4.50e2, "N/m", "k'_u")
    pseudo_ks: float = param(2.71, "N/m", "k'_v")
    pseudo_cn: float = param(3.39, "N s/m", "c'_u (printed value; 339 is the alternative)")
    pseudo_cs: float = param(26.3, "N s/m", "c'_v")
    pseudo_overlap: str = param("body", "", "pseudo-overlap rule (docs/model.md §4)", PSEUDO_OVERLAPS)
    pseudo_walls: bool = param(False, "", "pseudo-forces from walls (docs/model.md §4), off by default")
    pseudo_skin: float = param(0.3, "m", "Verlet skin of the pseudo-force neighbour list "
                                         "(0 = new search every step; exact either way)")
    # §5 navigation
    nav_spacing: float = param(0.05, "m", "grid spacing of the geodesic distance fields")
    nav_reach: float = param(0.0, "m", "walking distance each exit's field covers "
                                       "(0 = automatic; exact either way)")
    # §7 route choice and signs
    choice: str = param("nearest", "", "route choice rule (docs/model.md §5, §7)", CHOICE_RULES)
    count: str = param("in_arm", "", "sign count rule (docs/model.md §7)", COUNT_RULES)
    compliance: float = param(1.0, "1", "share of evacuees that follow signs")
    count_noise: float = param(0.0, "1", "each count a sign sees is off by a random factor in "
                                         "[1 - x, 1 + x], drawn every behaviour step (docs/model.md §7)")
    # §12 scene events
    closure_knowledge: str = param("everyone", "", "who learns that an exit closed (docs/model.md "
                                                   "§12): everyone at once, or on_sight (within "
                                                   "closure_sight of it, or in a sign area)",
                                   ("everyone", "on_sight"))
    closure_sight: float = param(2.0, "m", "closure_knowledge = on_sight: straight-line distance from "
                                           "a closed exit's centre at which an evacuee sees it closed")
    # movement preset (evac/model/presets.py): the data file of overrides these values started from
    preset: str = param("paper", "", "movement preset: evac/model/presets/NAME.toml applied under the scene's "
                                     "[model] and --set (paper = Table 1, the defaults)", PresetNames())
    # §15 target speed by the headway (off by default: the paper's v_des = v0)
    speed_rule: str = param("free", "", "target-speed rule (docs/model.md §15): free (v0) or headway",
                            SPEED_RULES)
    headway_time: float = param(0.6, "s", "speed_rule = headway: time gap T of v_des = (s - l)/T")
    headway_length: float = param(0.43, "m", "speed_rule = headway: l, the centre distance at which "
                                             "v_des = 0 (a body diameter)")
    headway_angle: float = param(60.0, "degree", "speed_rule = headway: full angle of the cone ahead "
                                                 "(centred on e_i) in which the headway s is measured")
    headway_reach: float = param(3.0, "m", "speed_rule = headway: farthest neighbour that counts "
                                           "(beyond: s = inf, v_des = v0)")
    headway_heading: float = param(180.0, "degree", "speed_rule = headway: only neighbours whose heading is "
                                                    "within this angle of e_i count (180 = all; 90: not "
                                                    "those coming the other way)")
    headway_exit_time: float = param(0.0, "s", "speed_rule = headway: time gap T_e at the exit; T rises linearly "
                                               "from T_e there to headway_time at headway_exit_reach (0 = T "
                                               "everywhere; docs/model.md §15 eq. 15.3)")
    headway_exit_reach: float = param(3.0, "m", "speed_rule = headway, headway_exit_time > 0: walking distance "
                                                "to the exit beyond which the time gap is headway_time")
    # §16 anticipatory avoidance (off by default)
    avoidance: str = param("none", "", "avoidance rule (docs/model.md §16): none or ttc", AVOIDANCE)
    avoid_k: float = param(1.5, "m^2", "avoidance = ttc: k of E = k tau^-2 exp(-tau/tau0) (energy per mass "
                                       "times s^2)")
    avoid_tau0: float = param(3.0, "s", "avoidance = ttc: tau0, the horizon of E")
    avoid_sight: float = param(3.0, "m", "avoidance = ttc: neighbours farther than this are ignored")
    avoid_force_max: float = param(120.0, "N", "avoidance = ttc: cap on the summed avoidance force")
    avoid_side: float = param(0.0, "m", "avoidance = ttc: each evacuee sees the others shifted this far "
                                        "to its left, so it passes them on its right (0 = none)")
    avoid_relax: float = param(0.0, "s", "avoidance: 0 = a force added to the others; > 0 = xi of "
                                         "Karamouzas et al.'s goal force: the thrust's target velocity "
                                         "becomes v_des e + xi F/m (docs/model.md §16 eq. 16.5)")
    avoid_desired: bool = param(False, "", "avoidance: tau from i's desired velocity v0 e_i instead of its "
                                           "velocity (a blocked follower sidesteps; docs/model.md §16)")
    avoid_view: float = param(360.0, "degree", "avoidance = ttc: full angle (centred on e_i) in which "
                                               "others are seen")
    # §18 heading steering (off by default: the thrust follows the route direction of §5)
    steering: str = param("none", "", "heading-steering rule (docs/model.md §18): none or lateral", STEERING)
    steer_k: float = param(1.0, "1", "steering = lateral: weight k of a neighbour straight ahead at contact "
                                     "distance 2r (tan of the turn it alone gives)")
    steer_range: float = param(0.3, "m", "steering = lateral: decay length D of exp((2r - d)/D)")
    steer_sight: float = param(1.5, "m", "steering = lateral: neighbours farther than this are ignored")
    steer_side: float = param(0.1, "m", "steering = lateral: an oncoming neighbour is seen shifted this far to "
                                        "the left, so it is passed on the right (keep right)")
    steer_oncoming_range: float = param(0.3, "m", "steering = lateral: decay length D_o for those coming the "
                                                  "other way (seen earlier: they close at twice the speed)")
    steer_headon_range: float = param(0.0, "m", "steering = lateral: decay length D_h for those coming head-on, "
                                                "their route within steer_headon_angle of the opposite one "
                                                "(docs/model.md §18 eq. 18.1); 0 = D_o for them too")
    steer_headon_angle: float = param(45.0, "degree", "steering = lateral, steer_headon_range > 0: the largest angle "
                                                      "between -e_i and e_j of a head-on pair")
    steer_max: float = param(1.0, "1", "steering = lateral: cap on |L_i|, the sideways part of the turn "
                                       "(1 = at most 45 degrees off e_i from the neighbours)")
    steer_wall_k: float = param(1.0, "1", "steering = lateral: weight of the push off a wall at distance r")
    steer_wall_range: float = param(0.2, "m", "steering = lateral: decay length of the wall term")
    steer_wall_sight: float = param(1.0, "m", "steering = lateral: walls farther than this are ignored")
    steer_wall_slide: bool = param(False, "", "steering = lateral: the wall term only removes the heading's part "
                                              "into a wall (docs/model.md §18 eq. 18.4), never turns it away")
    # §5 navigation: keep a margin from walls beyond the body radius (off by default)
    nav_wall_margin: float = param(0.0, "m", "direction fields avoid a band of this width beyond the "
                                             "body radius along walls (docs/model.md §5 'Wall margin'); "
                                             "0 = none")
    nav_wall_cost: float = param(4.0, "1", "nav_wall_margin > 0: extra cost factor of a move at the wall "
                                           "(falls linearly to 0 at the band's edge)")
    nav_wall_exit_reach: float = param(0.0, "m", "nav_wall_margin > 0: no margin within this walking distance of the "
                                                 "exit line, the whole margin from twice it (docs/model.md §5 "
                                                 "eq. 5.2); 0 = none")
    nav_wall_turn_max: float = param(180.0, "degree", "nav_wall_margin > 0: the margin's route direction turns at most "
                                                      "this from the shortest path's (docs/model.md §5 eq. 5.3); "
                                                      "180 = no limit")

    def validate(self, where: str = "parameters") -> "ModelParams":
        """Raise ParameterError naming the field and the fix for non-physical values."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float):
                _require(where, f.name, math.isfinite(v), "is not a finite number (nan or inf)")
        positive = ("radius", "mass", "kn", "thrust_max", "pseudo_radius", "nav_spacing")
        for name in positive:
            _require(where, name, getattr(self, name) > 0, "must be > 0")
        for name in ("cn", "ks", "cs", "friction_coefficient", "pseudo_kn", "pseudo_ks",
                     "pseudo_cn", "pseudo_cs", "pseudo_skin", "nav_reach"):
            _require(where, name, getattr(self, name) >= 0, "must be >= 0")
        _require(where, "v0_min", 0 < self.v0_min <= self.v0_max,
                 f"needs 0 < v0_min <= v0_max (got {self.v0_min}, {self.v0_max})")
        _require(where, "viewing_angle", 0 < self.viewing_angle <= 360,
                 "must be in (0, 360] degrees")
        _require(where, "compliance", 0 <= self.compliance <= 1, "must be in [0, 1]")
        _require(where, "nav_spacing", self.nav_spacing <= self.radius,
                 f"must be <= radius ({self.radius} m) to resolve exits and passages")
        _check_choices(self, where)
        _check_strategies(self.strategies, where)
        _require(where, "closure_sight", self.closure_sight > 0, "must be > 0")
        _require(where, "count_noise", 0 <= self.count_noise < 1, "must be in [0, 1)")
        _require(where, "headway_exit_time", self.headway_exit_time >= 0, "must be >= 0 (0 = off)")
        _require(where, "headway_exit_reach", self.headway_exit_reach > 0, "must be > 0")
        for name in ("steer_range", "steer_oncoming_range", "steer_sight", "steer_wall_range", "steer_wall_sight"):
            _require(where, name, getattr(self, name) > 0, "must be > 0")
        for name in ("steer_k", "steer_side", "steer_max", "steer_wall_k", "steer_headon_range"):
            _require(where, name, getattr(self, name) >= 0, "must be >= 0")
        _require(where, "steer_headon_angle", 0 < self.steer_headon_angle < 90,
                 "must be in (0, 90) degrees (pairs coming the other way within this of head-on)")
        for name in ("headway_time", "headway_reach", "avoid_tau0", "avoid_sight"):
            _require(where, name, getattr(self, name) > 0, "must be > 0")
        for name in ("headway_length", "avoid_k", "avoid_relax", "avoid_force_max", "nav_wall_margin", "nav_wall_cost",
                     "nav_wall_exit_reach"):
            _require(where, name, getattr(self, name) >= 0, "must be >= 0")
        _require(where, "nav_wall_turn_max", 0 <= self.nav_wall_turn_max <= 180, "must be in [0, 180] degrees")
        _require(where, "headway_angle", 0 < self.headway_angle <= 360, "must be in (0, 360] degrees")
        _require(where, "avoid_view", 0 < self.avoid_view <= 360, "must be in (0, 360] degrees")
        _require(where, "headway_heading", 0 < self.headway_heading <= 180, "must be in (0, 180] degrees")
        _require(where, "headway_reach", self.headway_reach > self.headway_length,
                 f"must be > headway_length ({self.headway_length} m)")
        return self

    # §11 each strategy's own parameters (C.margin, J.plan_every, ...): the values set away from
    # the defaults of the strategies' ``params``; sign_margin, sign_predict, plan_every are their old names
    strategies: "StrategyValues" = field(default_factory=lambda: StrategyValues(), metadata={
        "unit": "", "help": "strategy parameters NAME.FIELD (docs/model.md §11)", "listed": False})

    def steer_headon(self) -> tuple[float, float]:
        """D_h and −cos φ_h of eq. 18.1 (docs/model.md §18): a pair with e_i·e_j below the second is head-on
        and decays over the first; with ``steer_headon_range`` 0, D_o (every pair coming the other way alike)."""
        if self.steer_headon_range > 0:
            return self.steer_headon_range, -math.cos(math.radians(self.steer_headon_angle))
        return self.steer_oncoming_range, -1.0

    def params_of(self, strategy):
        """A strategy's own parameters in this model (docs/model.md §11): its class's ``params``
        with the NAME.FIELD values set here; None for a strategy without parameters."""
        return strategy_params(self.strategies, strategy)

    def __getattr__(self, name: str):
        """A strategy parameter by its dotted or old flat name (model.sign_margin, getattr(model, "C.margin"))."""
        where = None if name.startswith("_") else strategy_keys().get(name)
        if where is None:
            raise AttributeError(f"'ModelParams' object has no attribute {name!r}")
        return getattr(self.params_of(Registry.with_params(where[0])[0]), where[1])


@dataclass(frozen=True)
class GuardConfig:
    """Limits and modes of the run-time stability guards (docs/model.md §9; evac/model/guards.py)."""

    speed_cap_factor: float = param(4.0, "1", "speed limit / v0_max")
    speed_cap_min: float = param(5.0, "m/s", "speed limit at least this")
    ke_cap_factor: float = param(2.0, "1", "limit of the crowd's mean v^2 / v0_max^2")
    overlap_limit: float = param(1.0, "1", "evacuee-evacuee overlap limit / radius")
    pair_check_interval: float = param(0.05, "s", "simulated time between the checks beyond NaN/inf")
    record: bool = param(False, "", "check every step and measure the deepest overlaps too "
                                    "(slower; for measuring the normal range)")
    mode: str = param("full", "", "\"finite\": the non-finite check only (to measure what the "
                                  "others cost)", ("full", "finite"))
    clock: str = param("perf_counter", "", "clock of the guards' cost (time.<clock>; process_time "
                                           "for CPU time)", ("perf_counter", "process_time"))

    def validate(self, where: str = "guards") -> "GuardConfig":
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float):
                _require(where, f"guards.{f.name}", math.isfinite(v) and v > 0, "must be > 0")
        _check_choices(self, where, "guards.")
        return self


@dataclass(frozen=True)
class RunParams:
    """How one run is carried out (not the model)."""

    seed: int = param(1, "", "seed of the run's random streams (docs/model.md §10)")
    dt: float = param(0.01, "s", "time step (the paper's Table 1)")
    t_max: float = param(120.0, "s", "time limit; the run ends with status \"timeout\"")
    policy: str = param("A", "", "sign policy (docs/model.md §7)", POLICIES)
    threshold: float = param(16.0, "evacuees", "sign threshold T (policy B)")
    behaviour_every: int = param(1, "", "behaviour layer recomputes forces every N steps")
    trajectories_every: float = param(0.0, "s", "trajectory sampling interval; 0 = none")
    forces_every: float = param(0.0, "s", "contact-force sampling interval (contacts.csv); 0 = none")
    kernel: str = param("compiled", "", "behaviour layer's per-step kernels: compiled (numba, "
                                        "docs/model.md §14) or the numpy reference", ("compiled", "numpy"))
    allow_unstable_dt: bool = param(False, "", "run even if dt exceeds the stable limit")
    guards: GuardConfig = param(GuardConfig(), "", "stability guards (--set guards.KEY=VALUE)")

    def validate(self, where: str = "run options") -> "RunParams":
        _require(where, "dt", math.isfinite(self.dt) and self.dt > 0, "must be > 0")
        _require(where, "t_max", math.isfinite(self.t_max) and self.t_max > self.dt,
                 "must be larger than dt")
        _check_choices(self, where)
        _require(where, "threshold", self.threshold >= 0, "must be >= 0 (math.inf = static)")
        _require(where, "behaviour_every", int(self.behaviour_every) == self.behaviour_every
                 and self.behaviour_every >= 1, "must be a whole number >= 1")
        _require(where, "trajectories_every", self.trajectories_every >= 0, "must be >= 0")
        _require(where, "forces_every", math.isfinite(self.forces_every) and self.forces_every >= 0,
                 "must be >= 0")
        _require(where, "guards", isinstance(self.guards, GuardConfig), "must be a GuardConfig")
        self.guards.validate(where)
        return self


def _require(where: str, name: str, ok: bool, why: str) -> None:
    if not ok:
        raise ParameterError(f"{where}: '{name}' {why}")


@functools.lru_cache(maxsize=None)
def _nested(cls) -> dict:
    """Fields of ``cls`` holding a params dataclass of their own (RunParams.guards: GuardConfig)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in fields(cls) if dataclasses.is_dataclass(hints[f.name])}


def param_fields(cls, prefix: str = "") -> list:
    """(name, field) of every parameter of ``cls``, nested ones by dotted name ("guards.record")."""
    nested = _nested(cls)
    out = []
    for f in fields(cls):
        if f.metadata.get("listed") is False:   # ModelParams.strategies: listed under each strategy
            continue
        if f.name in nested:
            out += param_fields(nested[f.name], f"{prefix}{f.name}.")
        else:
            out.append((prefix + f.name, f))
    return out


def _coerce(cls, name: str, text_or_value, where: str, prefix: str = ""):
    """Convert a --set string (or a TOML value) to the type of field ``name``."""
    kinds = {f.name: f.type for f in fields(cls)}
    if name not in kinds:
        known = [n for n, _ in param_fields(cls, prefix)]
        raise ParameterError(
            f"{where}: unknown parameter '{prefix}{name}'; known: {', '.join(sorted(known))}")
    kind = kinds[name]
    v = text_or_value
    try:
        if kind == "bool":
            if isinstance(v, bool):
                return v
            s = str(v).strip().lower()
            if s in ("1", "true", "yes", "on"):
                return True
            if s in ("0", "false", "no", "off"):
                return False
            raise ValueError(v)
        if kind == "int":
            if isinstance(v, bool) or (isinstance(v, float) and not v.is_integer()):
                raise ValueError(v)
            return int(v)
        if kind == "float":
            if isinstance(v, bool):
                raise ValueError(v)
            return float(v)
        if not isinstance(v, str):
            raise ValueError(v)
        return v
    except ValueError:
        raise ParameterError(f"{where}: '{prefix}{name}' needs a {kind}, got {v!r}") from None


def with_overrides(obj, overrides: dict, where: str, prefix: str = ""):
    """Return a copy of a params dataclass with ``overrides`` (str or typed values); a nested
    parameter by its dotted name ("guards.record": "true") or as a whole (a GuardConfig)."""
    cls = type(obj)
    nested = _nested(cls)
    changes, inner = {}, {}
    if isinstance(obj, ModelParams):   # §11: NAME.FIELD and the old flat names of strategy parameters
        overrides, strategy = _strategy_overrides(overrides, where)
        if strategy:
            changes["strategies"] = obj.strategies.merged(strategy, where)
    for k, v in overrides.items():
        head, dot, rest = k.partition(".")
        if dot and head in nested:
            inner.setdefault(head, {})[rest] = v
        elif k in nested and isinstance(v, nested[k]):
            changes[k] = v
        else:
            changes[k] = _coerce(cls, k, v, where, prefix)
    for head, over in inner.items():
        changes[head] = with_overrides(changes.get(head, getattr(obj, head)), over, where,
                                       f"{prefix}{head}.")
    return dataclasses.replace(obj, **changes)


def split_overrides(pairs: list[str]) -> tuple[dict, dict]:
    """Split ``KEY=VALUE`` strings into ModelParams and RunParams overrides."""
    model_keys = {n for n, _ in param_fields(ModelParams)}
    run_keys = {n for n, _ in param_fields(RunParams)}
    model, run = {}, {}
    for p in pairs:
        if "=" not in p:
            raise ParameterError(f"--set '{p}': write KEY=VALUE, e.g. --set friction_coefficient=0.3")
        k, v = p.split("=", 1)
        k = k.strip()
        if k in model_keys or _is_strategy_key(k):
            model[k] = v
        elif k in run_keys:
            run[k] = v
        else:
            raise ParameterError(
                f"--set: unknown parameter '{k}'; known: "
                f"{', '.join(sorted(model_keys | run_keys | set(strategy_keys())))}")
    return model, run


def as_dict(obj) -> dict:
    """``obj`` as a JSON-ready dict; ModelParams also with the old flat names of strategy
    parameters (sign_margin, ...: run.json's ``model`` keeps them, docs/model.md §11)."""
    d = dataclasses.asdict(obj)
    if isinstance(obj, ModelParams):
        d["strategies"] = dict(d["strategies"])
        d.update({k: getattr(obj, k) for k in strategy_keys() if "." not in k})
    return d


# ------------------------------------------------------------------ §11 strategy parameters
class StrategyValues(dict):
    """ModelParams.strategies: the strategy parameters set away from their defaults, by
    dotted name ("C.margin": 4.0), typed and checked (docs/model.md §11). Read-only and
    hashable (ModelParams is frozen); JSON as a plain dict."""

    def __init__(self, items=()):
        super().__init__(sorted(dict(items).items()))

    def _refuse(self, *a, **kw):
        raise TypeError("StrategyValues is read-only: use with_overrides")

    __setitem__ = __delitem__ = update = pop = popitem = clear = setdefault = _refuse

    def __hash__(self):
        return hash(tuple(self.items()))

    def __reduce__(self):
        return (StrategyValues, (dict(self),))

    def merged(self, values: dict, where: str) -> "StrategyValues":
        """These values with ``values`` (typed, by dotted name) over them, checked."""
        out = StrategyValues({**self, **values})
        _check_strategies(out, where)
        return out


def strategy_keys() -> dict:
    """Every strategy parameter's keys: {"C.margin": ("C", "margin"), "sign_margin": ("C", "margin"), ...}
    (the dotted name, and the old flat ModelParams name where it had one)."""
    return {k: (name, f.name) for k, (name, f) in strategy_fields().items()}


def _is_strategy_key(key: str) -> bool:
    """``key`` names a strategy parameter (NAME.FIELD of a strategy with parameters, known
    field or not: an unknown one is refused with the known ones) or an old flat name."""
    return key in strategy_keys() or bool(Registry.with_params(key.partition(".")[0]) and "." in key)


def _strategy_overrides(overrides: dict, where: str) -> tuple[dict, dict]:
    """Split ModelParams overrides into the others and the strategy parameters' typed values
    by dotted name: "C.margin", an old flat name ("sign_margin"), a table of a strategy
    (a scene's ``C.margin = 4`` is {"C": {"margin": 4}}) or ``strategies`` (as written by
    as_dict). An unknown field of a strategy: ParameterError with the known ones."""
    keys = strategy_keys()
    rest, raw = {}, {}
    for k, v in overrides.items():
        if k == "strategies" and isinstance(v, dict):
            raw.update(v)
        elif k in keys:
            raw[".".join(keys[k])] = v
        elif isinstance(v, dict) and Registry.with_params(k):
            raw.update({f"{k}.{f}": x for f, x in v.items()})
        elif "." in k and Registry.with_params(k.partition(".")[0]):
            raw[k] = v
        else:
            rest[k] = v
    typed = {}
    for k, v in raw.items():
        name, _, f = k.partition(".")
        found = Registry.with_params(name)
        if not found:
            raise ParameterError(f"{where}: unknown parameter '{k}' (no strategy {name!r} with parameters); "
                                 f"known: {', '.join(sorted(keys))}")
        typed[k] = _coerce(type(found[0].params), f, v, where, f"{name}.")
    return rest, typed


def strategy_params(values: dict, strategy):
    """The ``params`` of ``strategy`` (a class or instance) with the dotted ``values`` of its
    name over them; None for a strategy without parameters."""
    cls = strategy if isinstance(strategy, type) else type(strategy)
    if getattr(cls, "params", None) is None:
        return None
    mine = {k.partition(".")[2]: v for k, v in values.items() if k.partition(".")[0] == cls.name}
    return dataclasses.replace(cls.params, **mine) if mine else cls.params


def _check_strategies(values: dict, where: str) -> None:
    """Every set strategy parameter is known, of its type, finite, in its choices and passes its
    class's ``validate(where, prefix)`` (ParameterError naming the key and the fix)."""
    for name in sorted({k.partition(".")[0] for k in values}):
        found = Registry.with_params(name)
        if not found:
            raise ParameterError(f"{where}: unknown parameter '{name}.*' (no strategy {name!r} with parameters); "
                                 f"known: {', '.join(sorted(strategy_keys()))}")
        p = strategy_params(values, found[0])
        for f in fields(p):
            v = getattr(p, f.name)
            _require(where, f"{name}.{f.name}", not isinstance(v, float) or math.isfinite(v), "must be a finite number")
        _check_choices(p, where, f"{name}.")
        if hasattr(p, "validate"):
            p.validate(where, f"{name}.")


def strategy_record(model: ModelParams) -> dict:
    """run.json ``strategy_params``: every registered strategy parameter's value in ``model``
    by dotted name (defaults included)."""
    out = {}
    for _, name, cls in Registry.all_with_params():
        p = model.params_of(cls)
        out.update({f"{name}.{f.name}": getattr(p, f.name) for f in fields(p)})
    return out


def strategy_fields() -> dict:
    """Every strategy parameter by its keys, {key: (strategy name, field)}: the dotted name
    ("C.margin") and the old flat name where it had one ("sign_margin"; a parameter table's
    column, docs/model.md §11)."""
    out = {}
    for _, name, cls in Registry.all_with_params():
        for f in fields(cls.params):
            out[f"{name}.{f.name}"] = (name, f)
            if f.metadata.get("old"):
                out[f.metadata["old"]] = (name, f)
    return out
