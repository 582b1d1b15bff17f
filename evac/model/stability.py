"""Largest stable explicit time step for the model's spring-dashpots (docs/model.md §9; the springs of §2, §4).

YADE's NewtonIntegrator is leapfrog with the damping force computed from the lagged
half-step velocity: v(t+dt/2) = v(t−dt/2) + F(x(t), v(t−dt/2))/m dt, x += v dt.
For m ẍ = −k x − c ẋ this map on (x, dt·v) has trace 2 − a − b and determinant 1 − b,
a = ω²dt², b = c dt/m; it is stable (Jury) iff a + 2b < 4 and b < 2, i.e.

    dt < (2/ω)(sqrt(1 + ζ²) − ζ),   ω = sqrt(k/m), ζ = c / (2 sqrt(k m)),
    dt < 2 m / c                    (viscous-only limit; the binding one when k = 0).

The "squeezed" entry (n springs k, c in parallel on mass m) is also the highest mode of
a hexagonal crowd with 6 contacts each: its central-force dynamical matrix peaks at
ω² = 6 k/m (zone-boundary M point), with damping of the same structure.
"""
from __future__ import annotations

import math
import warnings

from .params import ModelParams, ParameterError

__all__ = ["oscillator_limits", "leapfrog_limit", "stable_dt", "check_dt"]


def oscillator_limits(k: float, c: float, m: float) -> tuple[float, float]:
    """(spring limit (2/ω)(sqrt(1+ζ²) − ζ), viscous limit 2m/c), s; inf where absent."""
    if k > 0:
        w = math.sqrt(k / m)
        z = c / (2.0 * math.sqrt(k * m))
        # (sqrt(1+z²) − z) written as 1/(sqrt(1+z²) + z): no cancellation for large ζ
        spring = 2.0 / (w * (math.sqrt(1.0 + z * z) + z))
    else:
        spring = math.inf
    viscous = 2.0 * m / c if c > 0 else math.inf
    return spring, viscous


def leapfrog_limit(k: float, c: float, m: float) -> float:
    """Largest stable leapfrog dt for m ẍ = −k x − c ẋ (both conditions), s."""
    return min(oscillator_limits(k, c, m))


def _springs(params: ModelParams, n_contacts: int) -> dict:
    """name -> (k, c, m, description) of every spring-dashpot of the model."""
    p = params
    m = p.mass
    s = {
        "contact": (p.kn, p.cn, 0.5 * m, "evacuee-evacuee contact normal (k_u, c_u, m/2)"),
        "wall": (p.kn, p.cn, m, "evacuee-wall contact normal (k_u, c_u, m)"),
        "squeezed": (n_contacts * p.kn, n_contacts * p.cn, m,
                     f"evacuee squeezed by {n_contacts} contacts ({n_contacts} k_u, "
                     f"{n_contacts} c_u, m)"),
    }
    if p.friction_coefficient > 0:
        s["contact_tangential"] = (p.ks, p.cs, 0.5 * m,
                                   "evacuee-evacuee contact tangential (k_v, c_v, m/2)")
        s["wall_tangential"] = (p.ks, p.cs, m, "evacuee-wall contact tangential (k_v, c_v, m)")
    if p.pseudo:
        s["pseudo"] = (p.pseudo_kn, p.pseudo_cn, m, "pseudo-spring normal (k'_u, c'_u, m)")
        s["pseudo_tangential"] = (p.pseudo_ks, p.pseudo_cs, m,
                                  "pseudo-spring tangential (k'_v, c'_v, m)")
    if p.speed_rule == "headway":
        # §15: v_des = (s − l)/T relaxes the headway at rate 1/T, like a dashpot c = m/T
        s["headway"] = (0.0, m / p.headway_time, m, f"headway speed rule (c = m/T, T = {p.headway_time:g} s)")
    if p.avoidance != "none" and p.avoid_force_max > 0:
        # §16: the avoidance force is capped at F_max and acts from contact distance 2r on, so its
        # stiffness is at most F_max/(2r) (a spring that reaches F_max over a body diameter)
        s["avoidance"] = (p.avoid_force_max / (2.0 * p.radius), 0.0, m,
                          "avoidance force (k = F_max/(2r), m)")
    if p.steering != "none":
        # §18: the steered heading turns the velocity (through the thrust) at a rate of at most
        # v0_max times the steepest slope of its terms, k/D, like a dashpot c = m v0_max k/D
        g = p.v0_max * max(p.steer_k / min(p.steer_range, p.steer_oncoming_range, p.steer_headon()[0]),
                           p.steer_wall_k / p.steer_wall_range)
        if g > 0:
            s["steering"] = (0.0, m * g, m, f"heading steering (c = m v0_max k/D, {g:g} /s)")
    return s


def stable_dt(params: ModelParams, n_contacts: int = 6) -> dict:
    """Stable leapfrog time step of each spring-dashpot, s, and the overall minimum.

    Keys: "contact", "wall", "squeezed", "contact_tangential" and "wall_tangential" (if
    friction_coefficient > 0), "pseudo" and "pseudo_tangential" (if pseudo) -> float
    limit (min of spring and viscous conditions); "min" -> float; "governing" -> name of
    the spring setting "min"; "describe" -> {name: text with k, c, m}.
    """
    springs = _springs(params, n_contacts)
    out: dict = {}
    for name, (k, c, m, _) in springs.items():
        out[name] = leapfrog_limit(k, c, m)
    governing = min(springs, key=lambda nm: out[nm])
    out["min"] = out[governing]
    out["governing"] = governing
    out["describe"] = {nm: v[3] for nm, v in springs.items()}
    return out


def _round_down(x: float, digits: int = 2) -> float:
    """x rounded down to ``digits`` significant figures (a safe --dt suggestion)."""
    if not math.isfinite(x) or x <= 0:
        return x
    e = math.floor(math.log10(x)) - digits + 1
    return math.floor(x / 10.0 ** e) * 10.0 ** e


def check_dt(dt: float, params: ModelParams, allow_unstable: bool = False,
             n_contacts: int = 6) -> dict:
    """Raise ParameterError if dt exceeds the smallest stable limit (unless allowed).

    Returns the :func:`stable_dt` dict. With ``allow_unstable`` a too large dt only
    warns (RuntimeWarning).
    """
    lim = stable_dt(params, n_contacts)
    if dt > lim["min"]:
        name = lim["governing"]
        k, c, m, text = _springs(params, n_contacts)[name]
        sug = _round_down(lim["min"])
        shown = _round_down(lim["min"], 4)   # rounded down: the value printed passes itself
        msg = (f"time step dt = {dt:g} s exceeds the stable explicit limit {shown:g} s "
               f"set by the '{name}' spring-dashpot: {text}, k = {k:g} N/m, c = {c:g} N s/m, "
               f"m = {m:g} kg; use --dt <= {sug:g}, or --set allow_unstable_dt=true for "
               f"experiments")
        if not allow_unstable:
            raise ParameterError(msg)
        warnings.warn(msg, RuntimeWarning, stacklevel=2)
    return lim
