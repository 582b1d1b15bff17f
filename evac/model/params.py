"""Model and run parameters (docs/model.md; the paper's Table 1), as frozen dataclasses.

Every field is in SI units, stated in its comment. A scene file's ``[model]`` table
and the command line's ``--set KEY=VALUE`` override fields of :class:`ModelParams`;
``--seed``, ``--dt`` ... set :class:`RunParams`. Both are checked by ``validate()``
before YADE sees them (YADE aborts the whole process on some bad values).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field, fields


class ParameterError(ValueError):
    """A parameter is impossible or unknown; the message says how to fix it."""


# Choices for the string options (docs/model.md names them).
THRUST_RULES = ("velocity_gap", "along_heading")
PSEUDO_OVERLAPS = ("body", "pseudo_pseudo", "gap")
CHOICE_RULES = ("nearest", "at_start")
COUNT_RULES = ("in_arm", "route", "assigned")
POLICIES = ("A", "B")


@dataclass(frozen=True)
class ModelParams:
    """Physical and behavioural parameters (Table 1 of the paper; docs/model.md §1-§7)."""

    # §1 evacuee
    radius: float = 0.215          # disc radius r, m
    mass: float = 60.0             # mass m, kg
    v0_min: float = 0.8            # lower bound of the free speed U(v0_min, v0_max), m/s
    v0_max: float = 1.8            # upper bound of the free speed, m/s
    # §2 physical contact (pair values: evacuee-evacuee and evacuee-wall)
    kn: float = 9.18e3             # normal spring k_u, N/m
    cn: float = 1.10e3             # normal dashpot c_u, N s/m
    ks: float = 4.09e2             # tangential spring k_v, N/m
    cs: float = 2.47e2             # tangential dashpot c_v, N s/m
    friction_coefficient: float = 0.5  # Coulomb limit |F_t| <= mu |F_n|, 1; 0 = no tangential force
    # §3 thrust
    thrust_max: float = 174.0      # F_g, N
    thrust: str = "velocity_gap"   # rule: "velocity_gap" (default) or "along_heading"
    # §4 pseudo-spring (personal space)
    pseudo: bool = True            # False switches pseudo-forces off (no neighbour search)
    pseudo_radius: float = 0.8     # A_h, m
    viewing_angle: float = 100.0   # theta, degrees (full angle, centred on e_i)
    pseudo_kn: float = 4.50e2      # k'_u, N/m
    pseudo_ks: float = 2.71        # k'_v, N/m
    pseudo_cn: float = 3.39        # c'_u, N s/m (printed value; 339 is the alternative)
    pseudo_cs: float = 26.3        # c'_v, N s/m
    pseudo_overlap: str = "body"   # "body" | "pseudo_pseudo" | "gap" (docs/model.md §4)
    pseudo_walls: bool = False     # pseudo-forces from walls (docs/model.md §4), off by default
    pseudo_skin: float = 0.3       # Verlet skin of the pseudo-force neighbour list, m (0 = new search every step; exact either way)
    # §5 navigation
    nav_spacing: float = 0.05      # grid spacing of the geodesic distance fields, m
    nav_reach: float = 0.0         # walking distance each exit's field covers, m (0 = automatic; exact either way)
    # §7 route choice and signs
    choice: str = "nearest"        # "nearest" (re-chosen as it moves) or "at_start"
    count: str = "in_arm"          # sign count rule: "in_arm" | "route" | "assigned"
    compliance: float = 1.0        # share of evacuees that follow signs, 1

    def validate(self, where: str = "parameters") -> "ModelParams":
        """Raise ParameterError naming the field and the fix for non-physical values."""
        positive = ("radius", "mass", "kn", "thrust_max", "pseudo_radius", "nav_spacing")
        for name in positive:
            _require(where, name, getattr(self, name) > 0, "must be > 0")
        for name in ("cn", "ks", "cs", "friction_coefficient", "pseudo_kn", "pseudo_ks",
                     "pseudo_cn", "pseudo_cs", "pseudo_skin", "nav_reach"):
            _require(where, name, getattr(self, name) >= 0, "must be >= 0")
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, float):
                _require(where, f.name, math.isfinite(v), "must be a finite number")
        _require(where, "v0_min", 0 < self.v0_min <= self.v0_max,
                 f"needs 0 < v0_min <= v0_max (got {self.v0_min}, {self.v0_max})")
        _require(where, "viewing_angle", 0 < self.viewing_angle <= 360,
                 "must be in (0, 360] degrees")
        _require(where, "compliance", 0 <= self.compliance <= 1, "must be in [0, 1]")
        _require(where, "nav_spacing", self.nav_spacing <= self.radius,
                 f"must be <= radius ({self.radius} m) to resolve exits and passages")
        for name, allowed in (("thrust", THRUST_RULES), ("pseudo_overlap", PSEUDO_OVERLAPS),
                              ("choice", CHOICE_RULES), ("count", COUNT_RULES)):
            _require(where, name, getattr(self, name) in allowed,
                     f"must be one of {', '.join(map(repr, allowed))}")
        return self


@dataclass(frozen=True)
class RunParams:
    """How one run is carried out (not the model)."""

    seed: int = 1                  # seed of the run's numpy Generator
    dt: float = 0.01               # time step, s (the paper's Table 1)
    t_max: float = 120.0           # time limit, s; the run ends with status "timeout"
    policy: str = "A"              # "A" static sign / nearest exit, "B" adaptive
    threshold: float = 16.0        # sign threshold T, evacuees (policy B)
    behaviour_every: int = 1       # behaviour layer recomputes forces every N steps
    trajectories_every: float = 0.0  # trajectory sampling interval, s; 0 = none
    allow_unstable_dt: bool = False  # run even if dt exceeds the stable limit

    def validate(self, where: str = "run options") -> "RunParams":
        _require(where, "dt", math.isfinite(self.dt) and self.dt > 0, "must be > 0")
        _require(where, "t_max", math.isfinite(self.t_max) and self.t_max > self.dt,
                 "must be larger than dt")
        _require(where, "policy", self.policy in POLICIES,
                 f"must be one of {', '.join(POLICIES)}")
        _require(where, "threshold", self.threshold >= 0, "must be >= 0 (math.inf = static)")
        _require(where, "behaviour_every", int(self.behaviour_every) == self.behaviour_every
                 and self.behaviour_every >= 1, "must be a whole number >= 1")
        _require(where, "trajectories_every", self.trajectories_every >= 0, "must be >= 0")
        return self


def _require(where: str, name: str, ok: bool, why: str) -> None:
    if not ok:
        raise ParameterError(f"{where}: '{name}' {why}")


def _coerce(cls, name: str, text_or_value, where: str):
    """Convert a --set string (or a TOML value) to the type of field ``name``."""
    kinds = {f.name: f.type for f in fields(cls)}
    if name not in kinds:
        raise ParameterError(
            f"{where}: unknown parameter '{name}'; known: {', '.join(sorted(kinds))}")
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
        raise ParameterError(f"{where}: '{name}' needs a {kind}, got {v!r}") from None


def with_overrides(obj, overrides: dict, where: str):
    """Return a copy of a params dataclass with ``overrides`` (str or typed values)."""
    cls = type(obj)
    changes = {k: _coerce(cls, k, v, where) for k, v in overrides.items()}
    return dataclasses.replace(obj, **changes)


def split_overrides(pairs: list[str]) -> tuple[dict, dict]:
    """Split ``KEY=VALUE`` strings into ModelParams and RunParams overrides."""
    model_keys = {f.name for f in fields(ModelParams)}
    run_keys = {f.name for f in fields(RunParams)}
    model, run = {}, {}
    for p in pairs:
        if "=" not in p:
            raise ParameterError(f"--set '{p}': write KEY=VALUE, e.g. --set friction_coefficient=0.3")
        k, v = p.split("=", 1)
        k = k.strip()
        if k in model_keys:
            model[k] = v
        elif k in run_keys:
            run[k] = v
        else:
            raise ParameterError(
                f"--set: unknown parameter '{k}'; known: {', '.join(sorted(model_keys | run_keys))}")
    return model, run


def as_dict(obj) -> dict:
    return dataclasses.asdict(obj)
