"""The model's named strategies (docs/model.md §11), each a small class in a registry.

Five parameters choose a strategy by name; each has a registry (:class:`Registry`) and the
parameters are checked against it (evac/model/params.py), so an unknown name is refused
before any work with the known ones:

* run ``policy`` (§7): POLICIES, :class:`SignPolicy` - StaticSign "A", AdaptiveSign "B",
  CooperativeSign "C" (eq. 7.1), Oracle "O" (eq. 7.2), JointPlan "J" (eq. 7.3);
* model ``count`` (§7): COUNT_RULES, :class:`CountRule` - InArm "in_arm", OnRoute "route",
  Assigned "assigned";
* model ``thrust`` (§3): THRUST_RULES, :class:`ThrustRule` - VelocityGap "velocity_gap",
  AlongHeading "along_heading";
* model ``pseudo_overlap`` (§4): PSEUDO_OVERLAPS, :class:`PseudoOverlap` - Body "body",
  PseudoPseudo "pseudo_pseudo", Gap "gap";
* model ``choice`` (§5, §7): CHOICE_RULES, :class:`ChoiceRule` - Nearest "nearest",
  AtStart "at_start", QueueChoice "queue" (eq. 7.4);
* model ``speed_rule`` (§15): SPEED_RULES, :class:`SpeedRule` - FreeSpeed "free" (default),
  Headway "headway";
* model ``avoidance`` (§16): AVOIDANCE, :class:`AvoidanceRule` - NoAvoidance "none" (default),
  TimeToCollision "ttc", LateralTimeToCollision "ttc_lateral";
* model ``steering`` (§18): STEERING, :class:`SteeringRule` - NoSteering "none" (default),
  LateralSteering "lateral".

Adding one is one class: subclass the kind's base class, give it a ``name`` and the
method(s) of the base, and decorate it with the registry's ``register``, e.g. a policy::

    @POLICIES.register
    class AlwaysRoute1(SignPolicy):
        '''Always shows route 1.'''
        name = "always_1"
        def display(self, counts):
            return np.ones(len(counts), dtype=int)

Pure numpy; no import from the rest of the model (the parameters import this module).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable, ClassVar

import numpy as np

from .registry import Registry, param, require

POLICIES = Registry("policy", "sign policy")
COUNT_RULES = Registry("count", "sign count rule")
THRUST_RULES = Registry("thrust", "thrust rule")
PSEUDO_OVERLAPS = Registry("pseudo_overlap", "pseudo-overlap rule")
CHOICE_RULES = Registry("choice", "route choice rule")
SPEED_RULES = Registry("speed_rule", "target-speed rule")
AVOIDANCE = Registry("avoidance", "avoidance rule")
STEERING = Registry("steering", "heading-steering rule")

BOTH = -1   # display code: both directions; 0 / 1: only route 0's / route 1's direction


# ------------------------------------------------------------------ §7 sign policies
def read_only(a) -> np.ndarray:
    """A read-only view of array ``a`` (a policy can read it, not change it; ``a`` stays writable)."""
    v = np.asarray(a).view()
    v.setflags(write=False)
    return v


class PolicyView:
    """What a sign policy sees at one behaviour step (docs/model.md §11): S signs, E exits,
    M alive evacuees (in index order). Arrays are read-only (the per-evacuee ones copies made
    at the step's start); ``counts`` and the queries are computed on first use and kept, and
    are answered for the step while :meth:`SignPolicy.show` runs. A policy gets this, never
    the sign system or the behaviour layer.

    t s; counts (S, 2): each sign's two route counts as the signs see them (count noise:
    drawn on first use);
    targets (M,): the exit each alive evacuee heads for now; decided (M,) bool: it has
    decided at a sign; complier (M,) bool; fixed (M,) bool: it has an assigned exit (§8);
    v0 (M,) m/s free speeds; open (E,) bool: exits not closed (§12); routes (S, 2): each
    sign's two exits; own (S, E) bool: e is one of sign s's exits; sign_dist (S, E) m:
    walking distance from each sign area's centre to each exit; exit_sign (E,): the first
    sign one of whose routes leads to the exit (-1 none); capacity (E,) 1/s: the measured
    mean exit flows; speed m/s: the crowd's mean free speed.

    Queries: :meth:`heading` (E,) evacuees heading for each exit as the signs see them;
    :meth:`flows` (E,) 1/s exit flows as observed now; :meth:`clear_way` (S, E) bool, sign
    s may send entrants to exit e (§7 "Shared policies"); :meth:`walking` (M, E) m from
    where each alive evacuee is now; :meth:`plan` the min-makespan plan from now (§7 eq. 7.2).
    """

    def __init__(self, t: float, counts: Callable, alive, current, *, decided_at, complier, fixed, closed, v0,
                 routes, own, sign_dist, exit_sign, capacity, speed, noise, flow, clear_way, walking, plan):
        self.t = float(t)
        self.targets = read_only(current[alive])
        self.decided = read_only(decided_at[alive] >= 0)
        self.complier = read_only(complier[alive])
        self.fixed = read_only(np.zeros(len(alive), dtype=bool) if fixed is None else fixed[alive])
        self.v0 = read_only(v0[alive])
        self.routes, self.own = read_only(routes), read_only(own)
        self.sign_dist, self.exit_sign, self.capacity = read_only(sign_dist), read_only(exit_sign), read_only(capacity)
        self.speed = float(speed)
        self._closed, self._alive, self._counts = closed, alive, counts
        self._fn = {"noise": noise, "flow": flow, "clear_way": clear_way, "walking": walking, "plan": plan}
        self._kept: dict = {}

    def _keep(self, key, make):
        if key not in self._kept:
            self._kept[key] = make()
        return self._kept[key]

    @property
    def counts(self) -> np.ndarray:
        return self._keep("counts", lambda: read_only(self._counts()))

    @property
    def open(self) -> np.ndarray:
        c = self._closed
        return self._keep("open", lambda: read_only(np.ones(len(self.capacity), dtype=bool) if c is None else ~c))

    def heading(self) -> np.ndarray:
        """(E,) evacuees heading for each exit, as the signs see them (model ``count_noise``)."""
        return self._keep("heading", lambda: read_only(self._fn["noise"](
            np.bincount(self.targets, minlength=len(self.capacity)).astype(float))))

    def flows(self) -> np.ndarray:
        """(E,) exit flows 1/s as observed now (at an exit with a queue), else ``capacity``."""
        f = self._fn["flow"]
        return self._keep("flows", lambda: self.capacity if f is None else read_only(f(self.t, self.heading())))

    def clear_way(self) -> np.ndarray:
        """(S, E) bool: sign s may send its entrants to exit e (docs/model.md §7 "Shared policies")."""
        return self._keep("clear_way", lambda: read_only(self._fn["clear_way"]()))

    def walking(self) -> np.ndarray:
        """(M, E) m: walking distances from where each alive evacuee is now to each exit."""
        return self._keep("walking", lambda: read_only(self._fn["walking"](self._alive)))

    def plan(self, arrival: np.ndarray, fixed: np.ndarray, walk: np.ndarray | None = None) -> np.ndarray:
        """(M,) exit per alive evacuee from now (evac/model/plans.py ``plan``): ``arrival`` (M, E)
        s absolute, ``fixed`` (M,) exit kept (>= 0) or -1 free, ``walk`` (M, E) m the costs."""
        return self._fn["plan"](arrival, fixed, self.t, walk)


class SignPolicy:
    """A sign's display (docs/model.md §7, §11).

    ``threshold`` T (evacuees) is the run's ``threshold``; a policy with
    ``uses_threshold = False`` ignores it (its threshold is inf, run.json's None).
    ``params``: the defaults of its own parameters (a frozen dataclass of
    evac.model.registry.param fields, set as ``NAME.FIELD``; None: it has none); an
    instance's ``params`` are the run's values.

    A policy reads its own two counts (:meth:`display`), or, with ``shares = True``, the
    step's :class:`PolicyView` (:meth:`show`): the exit each sign shows (any exit of the
    scene, or BOTH, §7 "Shared policies"). ``plans_at_start = True``: the compliers follow
    the lower bound's assignment from the start (§7, the oracle O). ``senses`` says what
    the policy has to sense (docs/strategies.md's table). ``kernel = "threshold"``, declared
    in the class's own body (never inherited): its display is display_rule(counts, T) and
    the compiled kernels compute it (§14); without, its own ``display`` runs.
    """

    name: ClassVar[str] = ""
    uses_threshold: ClassVar[bool] = True
    shares: ClassVar[bool] = False
    plans_at_start: ClassVar[bool] = False
    senses: ClassVar[str] = ""
    params: ClassVar[object] = None

    def __init__(self, threshold: float = math.inf, params=None):
        self.threshold = float(threshold) if self.uses_threshold else math.inf
        self.params = type(self).params if params is None else params

    def display(self, counts: np.ndarray) -> np.ndarray:
        """counts (S, 2) int (read-only), route 0 and 1 of each sign -> display (S,) int: BOTH or
        the route shown. Called by SignSystem.update every behaviour step (hot path)."""
        raise NotImplementedError

    def show(self, view: PolicyView) -> np.ndarray:
        """``shares = True``: (S,) exit index each sign shows (BOTH: both directions) from the
        step's :class:`PolicyView`. Never a closed exit."""
        raise NotImplementedError

    def sent(self, signs: np.ndarray, chosen: np.ndarray, nearer: np.ndarray) -> None:
        """``shares = True``: told which exits ``chosen`` the evacuees that followed a
        one-exit display at signs ``signs`` took (``nearer``: the nearer of that sign's two
        exits, which they would have taken under "both")."""


_SHOW = np.array([BOTH, 1, 0, BOTH])   # display_rule by (route 0 over) + 2 (route 1 over)


def display_rule(counts, threshold: float) -> np.ndarray:
    """Display of a sign from its two route counts (docs/model.md §7, policy B).

    ``counts``: shape (2,) or (S, 2). Returns int array of shape ``counts.shape[:-1]``
    (0-d for one sign): ``-1`` = both directions, ``k`` = only route k's direction.

    * neither count exceeds T (``count > T``, strictly): both;
    * exactly one exceeds T: the other route;
    * both exceed T: the emptier route; on a tie neither is emptier, so the sign
      shows both (each evacuee then takes its nearer exit, as without a sign).

    ``threshold = inf`` is the static sign (policy A): always both.
    """
    c = np.asarray(counts, dtype=float)
    if c.shape[-1:] != (2,):
        raise ValueError(f"counts must have shape (2,) or (S, 2), got {c.shape}")
    if math.isinf(threshold) and threshold > 0:
        return np.full(c.shape[:-1], BOTH, dtype=int)
    over = c > threshold
    code = over[..., 0] + 2 * over[..., 1].astype(int)     # which routes exceed T
    out = _SHOW[code]
    both = code == 3
    if both.any():
        c0, c1 = c[..., 0], c[..., 1]
        out = np.where(both, np.where(c0 < c1, 0, np.where(c1 < c0, 1, BOTH)), out)
    return np.asarray(out, dtype=int)


@POLICIES.register
class StaticSign(SignPolicy):
    """Policy A: the static sign, always both directions (policy B with T = inf, §7)."""

    name = "A"
    uses_threshold = False
    senses = "nothing"
    kernel = "threshold"   # display_rule with T = inf

    def display(self, counts):
        return np.full(np.shape(counts)[:-1], BOTH, dtype=int)


@POLICIES.register
class AdaptiveSign(SignPolicy):
    """Policy B: the adaptive sign (§7, :func:`display_rule`): both directions while neither
    route's count exceeds T; only the other route when one does; the emptier when both do."""

    name = "B"
    senses = "the counts on its own two routes"
    kernel = "threshold"

    def display(self, counts):
        return display_rule(counts, self.threshold)


@dataclass(frozen=True)
class CooperativeParams:
    """Policy C's parameters (docs/model.md §7 eq. 7.1)."""

    margin: float = param(8.0, "s", "predicted times within this of the best count as equal", old="sign_margin")
    predict: str = param("max", "", "predicted time out as the later of walking and queueing (max) or "
                                    "their sum", ("max", "sum"), old="sign_predict")

    def validate(self, where: str, prefix: str) -> None:
        require(where, prefix + "margin", self.margin >= 0, "must be >= 0 s")


@POLICIES.register
class CooperativeSign(SignPolicy):
    """Policy C, cooperative signs (docs/model.md §7 eq. 7.1): the signs share what they see.
    For sign s and open exit e the predicted time out is
    tau_se = max(d_se / v, (q_e + 1) / c_e) (``C.predict`` = "max"; "sum": their
    sum): d_se the walking distance from the sign's centre, v the crowd's mean free speed,
    q_e the queue of exit e (the evacuees heading for it), c_e its flow (as observed at the
    exit while it has a queue, else the measured mean flow of its width). Another
    crossroad's exit only while its way is clear (PolicyView.clear_way). Of the exits
    within ``C.margin`` of the least tau: both directions when both of the sign's own
    exits are among them, else the one own exit that is, else the best exit (maybe another
    crossroad's)."""

    name = "C"
    uses_threshold = False
    shares = True
    senses = "how many evacuees head for each exit and how fast each exit passes them (shared by all signs)"
    params = CooperativeParams()

    def show(self, view):
        S, E = view.sign_dist.shape
        queue = view.heading()
        walk, wait = view.sign_dist / view.speed, ((queue + 1.0) / view.flows())[None, :]
        tau = walk + wait if self.params.predict == "sum" else np.maximum(walk, wait)
        tau[:, ~view.open] = np.inf
        rows = np.arange(S)
        best = np.argmin(tau, axis=1)
        if not view.own[rows, best].all():
            # another crossroad's exit is best somewhere: only then ask whether its way is
            # clear (a sign whose best is its own exit does not depend on the others)
            tau[~view.clear_way()] = np.inf
            best = np.argmin(tau, axis=1)
        tb = tau[rows, best]
        near = tau <= (tb + self.params.margin)[:, None]
        own = near[rows[:, None], view.routes]                       # (S, 2)
        shown = np.where(own[:, 0] & own[:, 1], BOTH,
                         np.where(own[:, 0], view.routes[:, 0],
                                  np.where(own[:, 1], view.routes[:, 1], best)))
        return np.where(np.isfinite(tb), shown, BOTH)


@dataclass(frozen=True)
class OracleParams:
    """Policy O's parameters (docs/model.md §7 eq. 7.2)."""

    plan: str = param("network", "", "the plan followed: the network bound's flow (network, §13 exit_plan) or "
                                     "the measured-flow min-makespan plan of least squared walks (plans)",
                      ("network", "plans"))


@POLICIES.register
class Oracle(SignPolicy):
    """Policy O, the oracle (docs/model.md §7 eq. 7.2): the plan of the bound, simulated: each
    evacuee's exit in the network bound's flow at its feasible horizon (§13,
    evac/model/network_bound.py exit_plan; ``O.plan`` = "plans" and floor plans: the measured-flow
    min-makespan plan of evac/model/plans.py). The compliers it sends elsewhere than their nearest exit head there
    from the start; everyone else behaves as with A (the signs show both directions). O
    against the bound is what the movement model loses, A against O what a strategy loses:
    an upper reference for any real strategy, and a check of the bound from above."""

    name = "O"
    uses_threshold = False
    plans_at_start = True
    params = OracleParams()
    senses = "every evacuee's position and free speed at the start (perfect knowledge)"

    def display(self, counts):
        return np.full(np.shape(counts)[:-1], BOTH, dtype=int)


@dataclass(frozen=True)
class JointPlanParams:
    """Policy J's parameters (docs/model.md §7 eq. 7.3)."""

    plan_every: float = param(2.0, "s", "time between joint re-assignments", old="plan_every")

    def validate(self, where: str, prefix: str) -> None:
        require(where, prefix + "plan_every", self.plan_every > 0, "must be > 0 s")


@POLICIES.register
class JointPlan(SignPolicy):
    """Policy J, periodic joint re-assignment (docs/model.md §7 eq. 7.3): every
    ``J.plan_every`` seconds a controller makes the oracle's plan (evac/model/plans.py) from
    where everyone is now, the undecided compliers free and the others at their exits. Each sign
    gets a quota per exit: how many of its coming entrants (those whose nearest exit is one
    of its own) the plan sends elsewhere than their nearest exit. It shows the exit with the
    largest quota left whose way is clear (PolicyView.clear_way), both directions when none
    is; every follower it redirects takes one from that quota."""

    name = "J"
    uses_threshold = False
    shares = True
    senses = "every evacuee's position, every few seconds (a central controller)"
    params = JointPlanParams()

    def __init__(self, threshold: float = math.inf, params=None):
        super().__init__(threshold, params)
        self.next_plan = -math.inf
        self.quota: np.ndarray | None = None
        self.plans = 0

    def show(self, view):
        t = view.t
        if t >= self.next_plan - 1e-9:
            self.next_plan = t + self.params.plan_every
            self.quota = self.replan(view)
            self.plans += 1
        q = self.quota
        q[:, ~view.open] = 0
        if (q[~view.own] > 0).any():   # a quota for another crossroad's exit: is its way clear?
            q = np.where(view.clear_way(), q, 0)
        best = np.argmax(q, axis=1)
        return np.where(q[np.arange(len(q)), best] > 0, best, BOTH)

    def replan(self, view) -> np.ndarray:
        """(S, E) quotas from a new min-makespan plan at the view's time."""
        S, E = view.sign_dist.shape
        q = np.zeros((S, E))
        cur = view.targets
        catch = view.exit_sign[cur]
        free = ~view.decided & view.complier & (catch >= 0) & ~view.fixed
        if not free.any():
            return q
        walk = view.walking()
        plan = view.plan(view.t + walk / view.v0[:, None], np.where(free, -1, cur), walk)
        moved = free & (plan != cur) & (plan >= 0)
        np.add.at(q, (catch[moved], plan[moved]), 1.0)
        return q

    def sent(self, signs, chosen, nearer):
        red = chosen != nearer
        if self.quota is not None and red.any():
            np.subtract.at(self.quota, (signs[red], chosen[red]), 1.0)
            np.maximum(self.quota, 0.0, out=self.quota)


# ------------------------------------------------------------------ §7 count rules
class CountRule:
    """How a sign counts the evacuees on its two routes (docs/model.md §7 "Counts").

    Two methods that must agree (tests/test_windowed.py checks they do): ``counts``, all
    signs at once (the SignSystem's hot path), and ``one_sign``, one sign by the
    definition (the reference). ``kernel = "arms"``, declared in the class's own body
    (never inherited): the counts are the arms' region counts, which the compiled route
    step computes itself (docs/model.md §14). ``params``: as a policy's (§11).
    """

    name: ClassVar[str] = ""
    params: ClassVar[object] = None

    def __init__(self, params=None):
        self.params = type(self).params if params is None else params

    def counts(self, ss, xa: np.ndarray, ia: np.ndarray, current: np.ndarray) -> np.ndarray:
        """(S, 2) counts of all signs of SignSystem ``ss`` (its ``arms``, ``areas``,
        ``decided_at``, ``route_exits``), from the alive evacuees' centres xa (M, 2) and
        indices ia (M,); ``current`` (N,): the exit each evacuee heads for."""
        raise NotImplementedError

    def one_sign(self, in_arm, in_area, alive, target, assigned_by_sign, sign_index,
                 route_exits) -> np.ndarray:
        """(2,) counts of one sign: in_arm (N, 2) centre inside each route's arm, in_area (N,)
        inside the recognition area, alive (N,), target (N,) exit headed for,
        assigned_by_sign (N,) sign of the decision (-1 none), this sign's index and its
        two exits."""
        raise NotImplementedError


@COUNT_RULES.register
class InArm(CountRule):
    """"in_arm": alive evacuees whose centre is inside the route's arm rectangle."""

    name = "in_arm"
    kernel = "arms"

    def counts(self, ss, xa, ia, current):
        return ss.arms.count(xa).reshape(-1, 2)   # RegionIndex.count: numpy or compiled

    def one_sign(self, in_arm, in_area, alive, target, assigned_by_sign, sign_index, route_exits):
        return np.array([np.count_nonzero(alive & in_arm[:, k]) for k in range(len(route_exits))])


@COUNT_RULES.register
class OnRoute(CountRule):
    """"route": "in_arm" plus alive evacuees inside the recognition area that have already
    decided (at any sign) for that arm's exit (each counted once)."""

    name = "route"

    def counts(self, ss, xa, ia, current):
        S2 = 2 * len(ss.signs)
        i, arm = ss.arms.pairs(xa)
        committed = ss.decided_at[ia] >= 0
        j, s = ss.areas.pairs(xa)
        keep = committed[j]
        j, s = j[keep], s[keep]
        cur = current[ia[j]]
        extra_i = [j[cur == ss.route_exits[s, k]] for k in (0, 1)]
        extra_a = [2 * s[cur == ss.route_exits[s, k]] + k for k in (0, 1)]
        key = np.unique(np.concatenate([i * S2 + arm] + [a + b * S2 for a, b in zip(extra_a, extra_i)]))
        return np.bincount(key % S2, minlength=S2).reshape(-1, 2)

    def one_sign(self, in_arm, in_area, alive, target, assigned_by_sign, sign_index, route_exits):
        committed = alive & (assigned_by_sign >= 0) & in_area
        return np.array([np.count_nonzero((alive & in_arm[:, k]) | (committed & (target == e)))
                         for k, e in enumerate(route_exits)])


@COUNT_RULES.register
class Assigned(CountRule):
    """"assigned": alive evacuees that decided at this sign for that exit (all who decided
    there, compliers or not: the load the sign let into the route)."""

    name = "assigned"

    def counts(self, ss, xa, ia, current):
        at = ss.decided_at[ia]
        mine = at >= 0
        at, cur = at[mine], current[ia][mine]
        arm = np.concatenate([2 * at[cur == ss.route_exits[at, k]] + k for k in (0, 1)])
        return np.bincount(arm, minlength=2 * len(ss.signs)).reshape(-1, 2)

    def one_sign(self, in_arm, in_area, alive, target, assigned_by_sign, sign_index, route_exits):
        mine = alive & (assigned_by_sign == sign_index)
        return np.array([np.count_nonzero(mine & (target == e)) for e in route_exits])


# ------------------------------------------------------------------ §3 thrust rules
class ThrustRule:
    """The thrust force of docs/model.md §3 (``force``: arrays in, (N, 2) N out)."""

    name: ClassVar[str] = ""

    def force(self, vel: np.ndarray, e: np.ndarray, v0: np.ndarray, mass, thrust_max: float,
              dt: float) -> np.ndarray:
        """vel, e (N, 2); v0 (N,) or 0-d, m/s; mass kg (scalar or (N,)); thrust_max F_g, N;
        dt: the time the force is held for, s."""
        raise NotImplementedError


@THRUST_RULES.register
class VelocityGap(ThrustRule):
    """"velocity_gap": Δ = v0 e − v, F = min(F_g, m|Δ|/dt) Δ/|Δ| (0 where |Δ| = 0), so one
    step v += F/m dt never overshoots v0 e (§3)."""

    name = "velocity_gap"

    def force(self, vel, e, v0, mass, thrust_max, dt):
        m = np.asarray(mass, dtype=float)
        gap = v0.reshape(-1, 1) * e - vel if v0.ndim else v0 * e - vel
        g = np.hypot(gap[:, 0], gap[:, 1])
        # min(F_g, m|Δ|/dt)/|Δ| = min(F_g/|Δ|, m/dt); Δ = 0 gives F = 0 without 0/0.
        scale = np.minimum(np.where(g > 0, thrust_max / np.where(g > 0, g, 1.0), np.inf),
                           m / dt)
        return gap * scale[:, None]


@THRUST_RULES.register
class AlongHeading(ThrustRule):
    """"along_heading": F = F_g e where v·e < v0, else 0 (§3)."""

    name = "along_heading"

    def force(self, vel, e, v0, mass, thrust_max, dt):
        ve = np.einsum("ij,ij->i", vel, e)
        on = ve < v0
        return np.where(on[:, None], thrust_max * e, 0.0)


# ------------------------------------------------------------------ §4 pseudo-overlap rules
class PseudoOverlap:
    """The pseudo-overlap δ' = a − d of docs/model.md §4 (d: centre distance, m)."""

    name: ClassVar[str] = ""

    def pair_reach(self, ah: float, r: float) -> float:
        """a for a pair of evacuees (A_h pseudo-radius, r disc radius), m."""
        raise NotImplementedError

    def wall_reach(self, ah: float, r: float) -> float:
        """a for a wall point: a neighbour with r_j = 0 and no pseudo-radius of its own, m."""
        raise NotImplementedError


@PSEUDO_OVERLAPS.register
class Body(PseudoOverlap):
    """"body": δ' = A_h + r_j − d (i's personal space against j's body); walls A_h − d."""

    name = "body"

    def pair_reach(self, ah, r):
        return ah + r

    def wall_reach(self, ah, r):
        return ah


@PSEUDO_OVERLAPS.register
class PseudoPseudo(PseudoOverlap):
    """"pseudo_pseudo": δ' = 2 A_h − d (the two personal spaces); walls A_h − d."""

    name = "pseudo_pseudo"

    def pair_reach(self, ah, r):
        return 2.0 * ah

    def wall_reach(self, ah, r):
        return ah


@PSEUDO_OVERLAPS.register
class Gap(PseudoOverlap):
    """"gap": δ' = 2 r + A_h − d (A_h of free gap between the bodies); walls r + A_h − d."""

    name = "gap"

    def pair_reach(self, ah, r):
        return 2.0 * r + ah

    def wall_reach(self, ah, r):
        return ah + r


# ------------------------------------------------------------------ §5/§7 route choice rules
class ChoiceRule:
    """Which exit is "nearest" and how far exits are, for route choice (docs/model.md §5, §7).

    ``b`` is the behaviour layer (evac.model.behaviour.Behaviour: its ``nav``,
    ``start_nearest``, ``xy0`` start and ``xy_last`` current positions). ``kernel``,
    declared in the class's own body (never inherited): the compiled route step's nearest
    exit (docs/model.md §14), "nearest" from where the evacuee is now or "start_nearest"
    (``b.start_nearest``); without, the rule's own methods run. ``params``: as a policy's (§11).
    """

    name: ClassVar[str] = ""
    params: ClassVar[object] = None

    def __init__(self, params=None):
        self.params = type(self).params if params is None else params

    def nearest(self, b, idx: np.ndarray, xy: np.ndarray, loc=None) -> np.ndarray:
        """Exit index headed for by evacuees ``idx`` (at ``xy``; ``loc`` = b.nav.locate(xy)
        or None) while no sign decides for them."""
        raise NotImplementedError

    def distance(self, b, i: np.ndarray, e: np.ndarray) -> np.ndarray:
        """Walking distances of evacuees ``i`` to exits ``e`` (arrays) compared at a sign."""
        raise NotImplementedError


@CHOICE_RULES.register
class Nearest(ChoiceRule):
    """"nearest": the nearest exit by walking distance from where the evacuee is now,
    re-chosen as it moves."""

    name = "nearest"
    kernel = "nearest"

    def nearest(self, b, idx, xy, loc=None):
        return b.nav.nearest(xy, loc=loc)

    def distance(self, b, i, e):
        return b.nav.distance_to(b.xy_last[i], e)


@CHOICE_RULES.register
class AtStart(ChoiceRule):
    """"at_start": distances from the start position, the nearest exit fixed there."""

    name = "at_start"
    kernel = "start_nearest"

    def nearest(self, b, idx, xy, loc=None):
        return b.start_nearest[idx]

    def distance(self, b, i, e):
        """With windowed fields a start beyond an exit's reach ranks after every start
        within it, and such exits among themselves by the distance from where the evacuee
        is now (which the signs' areas always have within reach)."""
        d = b.nav.distance_to(b.xy0[i], e)
        far = ~np.isfinite(d)
        if far.any():
            d[far] = b.nav.reach + b.nav.distance_to(b.xy_last[i[far]], e[far])
        return d


def queue_costs(walk: np.ndarray, v0: np.ndarray, heading: np.ndarray, flow: np.ndarray,
                predict: str = "sum") -> tuple[np.ndarray, np.ndarray]:
    """Predicted times out (docs/model.md §7 "Route choice", choice "queue", eq. 7.4) of M
    evacuees over E exits: ``walk`` (M, E) m walking distances, ``v0`` (M,) m/s, ``heading``
    (M,) the exit each heads for now (-1 none), ``flow`` (E,) 1/s. The queue of i at e,
    q_ie, is the number of evacuees heading for e that are nearer to it than i (ahead of i);
    tau_ie = d_ie / v0_i + q_ie / c_e ("sum") or max(d_ie / v0_i, q_ie / c_e) ("max").
    Returns (tau (M, E) s, q (M, E))."""
    walk = np.asarray(walk, dtype=float)
    M, E = walk.shape
    q = np.zeros((M, E))
    for e in range(E):
        ahead = np.sort(walk[heading == e, e])
        if len(ahead):
            q[:, e] = np.searchsorted(ahead, walk[:, e], side="left")
    t_walk, t_queue = walk / np.asarray(v0, dtype=float)[:, None], q / np.asarray(flow, dtype=float)[None, :]
    tau = t_walk + t_queue if predict == "sum" else np.maximum(t_walk, t_queue)
    return tau, q


def hysteresis(tau: np.ndarray, current: np.ndarray, since: np.ndarray, t: float, gain: float,
               dwell: float) -> tuple[np.ndarray, np.ndarray]:
    """The exits chosen from predicted times ``tau`` (M, E) s (docs/model.md §7, choice "queue"):
    an evacuee without a choice yet (``current`` -1, or its exit impossible, tau inf) takes the
    best exit; one with a choice switches to the best only when that gains more than ``gain`` s
    and it has kept its choice ``dwell`` s or more (``since``: the time of its last choice).
    Returns (choice (M,), since (M,))."""
    rows = np.arange(len(tau))
    best = np.argmin(tau, axis=1)
    cur = np.asarray(current, dtype=int)
    t_cur = np.where(cur >= 0, tau[rows, np.maximum(cur, 0)], np.inf)
    fresh = ~np.isfinite(t_cur)
    switch = ~fresh & (t_cur - tau[rows, best] > gain) & (t - np.asarray(since) >= dwell - 1e-9)
    new = fresh | switch
    return np.where(new, best, cur), np.where(new, t, since)


@dataclass(frozen=True)
class QueueChoiceParams:
    """Choice "queue"'s parameters (docs/model.md §7 eq. 7.4)."""

    gain: float = param(3.0, "s", "switch exits only for a predicted gain above this (hysteresis)")
    dwell: float = param(3.0, "s", "keep a choice at least this long before switching again")
    flow: str = param("observed", "", "the exit flow c_e: observed over the last 5 s at an exit with a "
                                      "queue, else its width's measured mean flow (observed, as policy C); "
                                      "that mean flow always (width); specific_flow x width (capacity)",
                      ("observed", "width", "capacity"))
    specific_flow: float = param(1.3, "1/(m s)", "flow per metre of exit width for flow = capacity "
                                                 "(the SFPE/IMO design specific flow)")
    predict: str = param("sum", "", "walking time plus queue over flow (sum) or the later of both (max)",
                         ("sum", "max"))

    def validate(self, where: str, prefix: str) -> None:
        require(where, prefix + "gain", self.gain >= 0, "must be >= 0 s")
        require(where, prefix + "dwell", self.dwell >= 0, "must be >= 0 s")
        require(where, prefix + "specific_flow", self.specific_flow > 0, "must be > 0 /(m s)")


@CHOICE_RULES.register
class QueueChoice(ChoiceRule):
    """"queue": route choice that sees queues (docs/model.md §7 eq. 7.4; people choose exits by
    the queues they see, Bode, Kemloh Wagoum and Codling 2015, R. Soc. Open Sci. 2:140410):
    every behaviour step each evacuee free to choose predicts, per exit, its walking time plus
    the queue ahead of it (those heading for that exit nearer to it) over the exit's flow
    (:func:`queue_costs`), and keeps its exit unless another gains more than ``queue.gain`` s
    and it has kept its choice ``queue.dwell`` s (:func:`hysteresis`). At a sign under "both"
    it takes the sign's exit of least predicted time, its own exit's lowered by the gain."""

    name = "queue"
    params = QueueChoiceParams()

    def __init__(self, params=None):
        super().__init__(params)
        self.step_key = None
        self.choice: np.ndarray | None = None
        self.since: np.ndarray | None = None
        self.tau: np.ndarray | None = None

    def flows(self, b, t: float, heading: np.ndarray) -> np.ndarray:
        """(E,) 1/s: the exit flows c_e by ``queue.flow``."""
        p = self.params
        if p.flow == "capacity":
            return p.specific_flow * np.array([e.width for e in b.scene.exits], dtype=float)
        prior = b.plan_inputs()[0]
        if p.flow == "width":
            return prior
        return b.observed_flow(t, np.bincount(heading[heading >= 0], minlength=len(prior)), prior)

    def costs(self, b) -> np.ndarray:
        """(N, E) predicted times out of every alive evacuee this behaviour step (kept for the
        step; inf for the dead and for exits known to be closed, §12)."""
        key = (b.k, int(np.count_nonzero(b._alive)))
        if self.step_key == key:
            return self.tau
        if self.choice is None:
            self.choice = np.full(b.n, -1, dtype=int)
            self.since = np.full(b.n, -np.inf)
        alive = np.flatnonzero(b._alive)
        t = b.k * b.run.dt
        heading = b.target[alive]
        tau, _ = queue_costs(b.walking(alive), b.v0[alive], heading, self.flows(b, t, heading),
                             self.params.predict)
        if b.events is not None and b.events.closed.any():
            tau[b.avoid(alive)] = np.inf
        self.tau = np.full((b.n, tau.shape[1]), np.inf)
        self.tau[alive] = tau
        self.step_key = key
        return self.tau

    def nearest(self, b, idx, xy, loc=None):
        tau = self.costs(b)[idx]
        self.choice[idx], self.since[idx] = hysteresis(tau, self.choice[idx], self.since[idx], b.k * b.run.dt,
                                                       self.params.gain, self.params.dwell)
        return self.choice[idx]

    def distance(self, b, i, e):
        """The predicted time (s) compared at a sign, the evacuee's own choice's lowered by the gain."""
        tau = self.costs(b)[i, e]
        return tau - np.where(self.choice[i] == e, self.params.gain, 0.0)


# ------------------------------------------------------------------ §15 target-speed rules
class SpeedRule:
    """The target speed v_des of the thrust (docs/model.md §15) from the free speed v0 and the
    headway s, the distance to the nearest evacuee ahead (inf when there is none)."""

    name: ClassVar[str] = ""
    needs_headway: ClassVar[bool] = False

    def speed(self, v0: np.ndarray, s: np.ndarray, length: float, time_gap) -> np.ndarray:
        """v0, s (M,) m/s and m; ``length`` l, m; ``time_gap`` T, s (a number or (M,), eq. 15.3)
        -> v_des (M,), m/s."""
        raise NotImplementedError


@SPEED_RULES.register
class FreeSpeed(SpeedRule):
    """"free" (default, the paper): v_des = v0."""

    name = "free"

    def speed(self, v0, s, length, time_gap):
        return v0


@SPEED_RULES.register
class Headway(SpeedRule):
    """"headway" (§15, eq. 15.1; Tordeux, Chraibi and Seyfried's collision-free speed model):
    v_des = min(v0, max(0, (s − l)/T))."""

    name = "headway"
    needs_headway = True

    def speed(self, v0, s, length, time_gap):
        return np.minimum(v0, np.maximum(0.0, (s - length) / time_gap))


# ------------------------------------------------------------------ §16 avoidance rules
class AvoidanceRule:
    """An anticipatory avoidance force (docs/model.md §16)."""

    name: ClassVar[str] = ""
    active: ClassVar[bool] = False


@AVOIDANCE.register
class NoAvoidance(AvoidanceRule):
    """"none" (default, the paper): no avoidance force."""

    name = "none"


@AVOIDANCE.register
class TimeToCollision(AvoidanceRule):
    """"ttc" (§16, eq. 16.1-16.3; Karamouzas, Skinner and Guy 2014): E = k τ^-2 exp(−τ/τ0)
    with τ the time to collision of the straight-line extrapolation, F = −m ∇E, capped.
    Implemented in evac/model/forces.py (avoidance_forces)."""

    name = "ttc"
    active = True
    lateral: ClassVar[bool] = False


@AVOIDANCE.register
class LateralTimeToCollision(TimeToCollision):
    """"ttc_lateral" (§16, eq. 16.4): the force of "ttc" of each pair turned to i's side,
    F'_ij = |F_ij| σ e_i^⊥, σ = +1 if F_ij·e_i^⊥ > 0 else −1 (to the right on a tie): a
    sidestep without braking, as the anticipation velocity model (Xu, Chraibi and Seyfried
    2021) turns its repulsion perpendicular to the desired direction."""

    name = "ttc_lateral"
    lateral = True


# ------------------------------------------------------------------ §18 heading-steering rules
class SteeringRule:
    """A rule that turns the thrust's heading away from the route direction e_i (docs/model.md §18)."""

    name: ClassVar[str] = ""
    active: ClassVar[bool] = False


@STEERING.register
class NoSteering(SteeringRule):
    """"none" (default, the paper): the thrust follows the route direction e_i of §5."""

    name = "none"


@STEERING.register
class LateralSteering(SteeringRule):
    """"lateral" (§18, eq. 18.1-18.3; the anticipation velocity model's sideways repulsion, Xu,
    Chraibi and Seyfried 2021, and the collision-free speed model's wall term, Tordeux et al.):
    e*_i = normalize(e_i + L_i e_i^perp + W_i), L_i the sideways steering away from those ahead
    (keep right for oncoming ones), W_i the push off walls. Implemented in evac/model/forces.py
    (steered_headings)."""

    name = "lateral"
    active = True
