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
  AtStart "at_start".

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
from typing import ClassVar

import numpy as np

from .registry import Registry

POLICIES = Registry("policy", "sign policy")
COUNT_RULES = Registry("count", "sign count rule")
THRUST_RULES = Registry("thrust", "thrust rule")
PSEUDO_OVERLAPS = Registry("pseudo_overlap", "pseudo-overlap rule")
CHOICE_RULES = Registry("choice", "route choice rule")

BOTH = -1   # display code: both directions; 0 / 1: only route 0's / route 1's direction


# ------------------------------------------------------------------ §7 sign policies
class SignPolicy:
    """A sign's display from its two route counts (docs/model.md §7).

    ``threshold`` T (evacuees) is the run's ``threshold``; a policy with
    ``uses_threshold = False`` ignores it (its threshold is inf, run.json's None).

    A policy that reads more than its own two counts sets ``shares = True`` and gives
    :meth:`show` instead of :meth:`display`: the exit each sign shows (any exit of the
    scene, or BOTH), from the shared situation of evac.model.signs.Situation (§7 "Shared
    policies"). ``plans_at_start = True``: the compliers follow the lower bound's
    assignment from the start (§7, the oracle O). ``senses`` says what the policy has to
    sense (docs/strategies.md's table).
    """

    name: ClassVar[str] = ""
    uses_threshold: ClassVar[bool] = True
    shares: ClassVar[bool] = False
    plans_at_start: ClassVar[bool] = False
    senses: ClassVar[str] = ""
    threshold_rule: ClassVar[bool] = False   # display is display_rule(counts, threshold) (compiled, §14)

    def __init__(self, threshold: float = math.inf):
        self.threshold = float(threshold) if self.uses_threshold else math.inf

    def display(self, counts: np.ndarray) -> np.ndarray:
        """counts (S, 2) int, route 0 and 1 of each sign -> display (S,) int: BOTH or
        the route shown. Called by SignSystem.update every behaviour step (hot path)."""
        raise NotImplementedError

    def show(self, ss, t: float, ia: np.ndarray, current: np.ndarray) -> np.ndarray:
        """``shares = True``: (S,) exit index each sign shows (BOTH: both directions) at
        time t, from SignSystem ``ss`` (its ``situation``, ``counts``, ``decided_at``,
        ``complier``, ``closed``), the alive evacuees ``ia`` and ``current`` (N,), the exit
        each evacuee heads for. Never a closed exit."""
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
    threshold_rule = True   # display_rule with T = inf

    def display(self, counts):
        return np.full(np.shape(counts)[:-1], BOTH, dtype=int)


@POLICIES.register
class AdaptiveSign(SignPolicy):
    """Policy B: the adaptive sign (§7, :func:`display_rule`): both directions while neither
    route's count exceeds T; only the other route when one does; the emptier when both do."""

    name = "B"
    senses = "the counts on its own two routes"
    threshold_rule = True

    def display(self, counts):
        return display_rule(counts, self.threshold)


@POLICIES.register
class CooperativeSign(SignPolicy):
    """Policy C, cooperative signs (docs/model.md §7 eq. 7.1): the signs share what they see.
    For sign s and open exit e the predicted time out is
    tau_se = max(d_se / v, (q_e + 1) / c_e) (model ``sign_predict`` = "max"; "sum": their
    sum): d_se the walking distance from the sign's centre, v the crowd's mean free speed,
    q_e the queue of exit e (the evacuees heading for it), c_e its flow (as observed at the
    exit while it has a queue, else the measured mean flow of its width). Another
    crossroad's exit only while its way is clear (SignSystem.clear_way). Of the exits
    within ``margin`` of the least tau: both directions when both of the sign's own
    exits are among them, else the one own exit that is, else the best exit (maybe another
    crossroad's)."""

    name = "C"
    uses_threshold = False
    shares = True
    senses = "how many evacuees head for each exit and how fast each exit passes them (shared by all signs)"

    def show(self, ss, t, ia, current):
        sit = ss.situation
        S, E = sit.sign_dist.shape
        queue = sit.noise(np.bincount(current[ia], minlength=E).astype(float))
        flow = sit.capacity if sit.flow is None else sit.flow(t, queue)
        walk, wait = sit.sign_dist / sit.speed, ((queue + 1.0) / flow)[None, :]
        tau = walk + wait if sit.predict == "sum" else np.maximum(walk, wait)
        if ss.closed is not None:
            tau[:, ss.closed] = np.inf
        rows = np.arange(S)
        best = np.argmin(tau, axis=1)
        if not ss.own_exits[rows, best].all():
            # another crossroad's exit is best somewhere: only then ask whether its way is
            # clear (a sign whose best is its own exit does not depend on the others)
            tau[~ss.clear_way(ia, current)] = np.inf
            best = np.argmin(tau, axis=1)
        tb = tau[rows, best]
        near = tau <= (tb + sit.margin)[:, None]
        own = near[rows[:, None], ss.route_exits]                       # (S, 2)
        shown = np.where(own[:, 0] & own[:, 1], BOTH,
                         np.where(own[:, 0], ss.route_exits[:, 0],
                                  np.where(own[:, 1], ss.route_exits[:, 1], best)))
        return np.where(np.isfinite(tb), shown, BOTH)


@POLICIES.register
class Oracle(SignPolicy):
    """Policy O, the oracle (docs/model.md §7 eq. 7.2): a plan from the start: the lower
    bound's min-makespan program (§13) solved with the measured mean exit flows gives the
    latest exit time T, and the evacuees are dealt to the places each exit has by T at
    least sum of squared walking distances (evac/model/plans.py). The compliers it sends
    elsewhere than their nearest exit head there from the start; everyone else behaves as
    with A (the signs show both directions). The best a perfect sign could do: an
    upper reference for any real strategy, and a check of the bound from above."""

    name = "O"
    uses_threshold = False
    plans_at_start = True
    senses = "every evacuee's position and free speed at the start (perfect knowledge)"

    def display(self, counts):
        return np.full(np.shape(counts)[:-1], BOTH, dtype=int)


@POLICIES.register
class JointPlan(SignPolicy):
    """Policy J, periodic joint re-assignment (docs/model.md §7 eq. 7.3): every
    ``plan_every`` seconds a controller makes the oracle's plan (evac/model/plans.py) from
    where everyone is now, the undecided compliers free and the others at their exits. Each sign
    gets a quota per exit: how many of its coming entrants (those whose nearest exit is one
    of its own) the plan sends elsewhere than their nearest exit. It shows the exit with the
    largest quota left whose way is clear (SignSystem.clear_way), both directions when none
    is; every follower it redirects takes one from that quota."""

    name = "J"
    uses_threshold = False
    shares = True
    senses = "every evacuee's position, every few seconds (a central controller)"

    def __init__(self, threshold: float = math.inf):
        super().__init__(threshold)
        self.next_plan = -math.inf
        self.quota: np.ndarray | None = None
        self.plans = 0

    def show(self, ss, t, ia, current):
        sit = ss.situation
        if t >= self.next_plan - 1e-9:
            self.next_plan = t + sit.plan_every
            self.quota = self.replan(ss, t, ia, current)
            self.plans += 1
        q = self.quota
        if ss.closed is not None:
            q[:, ss.closed] = 0
        if (q[~ss.own_exits] > 0).any():   # a quota for another crossroad's exit: is its way clear?
            q = np.where(ss.clear_way(ia, current), q, 0)
        best = np.argmax(q, axis=1)
        return np.where(q[np.arange(len(q)), best] > 0, best, BOTH)

    def replan(self, ss, t, ia, current) -> np.ndarray:
        """(S, E) quotas from a new min-makespan plan at time t."""
        sit = ss.situation
        S, E = sit.sign_dist.shape
        q = np.zeros((S, E))
        cur = current[ia]
        catch = sit.exit_sign[cur]
        free = (ss.decided_at[ia] < 0) & ss.complier[ia] & (catch >= 0)
        if ss.fixed is not None:
            free &= ~ss.fixed[ia]
        if not free.any():
            return q
        walk = sit.distance(ia)
        plan = sit.plan(t + walk / sit.v0[ia][:, None], np.where(free, -1, cur), t, walk)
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
    definition (the reference).
    """

    name: ClassVar[str] = ""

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
    ``start_nearest``, ``xy0`` start and ``xy_last`` current positions).
    """

    name: ClassVar[str] = ""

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

    def nearest(self, b, idx, xy, loc=None):
        return b.nav.nearest(xy, loc=loc)

    def distance(self, b, i, e):
        return b.nav.distance_to(b.xy_last[i], e)


@CHOICE_RULES.register
class AtStart(ChoiceRule):
    """"at_start": distances from the start position, the nearest exit fixed there."""

    name = "at_start"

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
