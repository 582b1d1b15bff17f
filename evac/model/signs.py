"""Guide signs: counts, display rule, route decisions (docs/model.md §7; the paper's §3).

Pure numpy/pandas, vectorised over all evacuees (loops run over the few signs only).

A sign stands at a crossroad and watches its two routes (sub-passage arms to two
exits). Every behaviour step it counts the evacuees on each route (count rule ``count``:
"in_arm", "route" or "assigned", see :func:`route_counts`) and sets its display by its
policy (A static, B adaptive: :func:`display_rule`). Policies and count rules are
registered classes (evac/model/strategies.py, docs/model.md §11). An evacuee that has not
decided yet heads for its nearest exit;
on first entering a sign's recognition area it decides once and for all:

* a non-complier (share ``1 - compliance``) takes the nearer of that sign's two exits;
* a complier reads the display: "both" -> the nearer of the two exits, one direction
  -> that exit.

Policy "A" (static sign) is policy "B" with an infinite threshold, so the display
always reads "both" and A against B isolates the effect of switching.

Display codes: ``BOTH = -1`` shows both directions; ``0``/``1`` shows only the
direction of route 0/1 of the sign (``sign.routes[k]``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Callable, Sequence

import numpy as np

if TYPE_CHECKING:   # pandas is imported by events_frame only (~0.5 s off every command's start)
    import pandas as pd

from .. import columns as C
from .geometry import RectIndex, Sign
from .registry import declared
from .strategies import BOTH, COUNT_RULES, POLICIES, PolicyView, SignPolicy, display_rule, read_only

__all__ = ["BOTH", "OTHER", "display_rule", "route_counts", "Situation", "SignSystem"]

OTHER = -2   # display code of a sign showing an exit that is not one of its two routes (policy C)


@dataclass
class Situation:
    """What the shared sign policies sense (docs/model.md §7 "Shared policies"), built by
    the behaviour layer: S signs, E exits, N evacuees.

    sign_dist (S, E) m: walking distance from each sign area's centre to each exit (inf:
    beyond the fields' reach); capacity (E,) evacuees/s; speed m/s: the crowd's mean
    free speed; v0 (N,) m/s free speeds; exit_sign (E,) int: the first sign one of whose
    routes leads to the exit (-1 none); distance(idx) -> (len(idx), E) m and
    distance_to(idx, e) -> (len(idx),) m: walking distances from where the evacuees are
    now; plan(arrival (M, E) s, fixed (M,) int, t0 s) -> (M,) exit per evacuee from time t0
    (evac/model/plans.py ``plan``, fixed >= 0 kept); capacity: the mean exit flows
    (plans.exit_flow); noise(counts) -> the counts as seen (model ``count_noise``, identity without);
    flow(t, queue) -> (E,) exit flows 1/s as observed at time t (policy C; None: capacity).
    """

    sign_dist: np.ndarray
    capacity: np.ndarray
    speed: float
    v0: np.ndarray
    exit_sign: np.ndarray
    distance: Callable
    distance_to: Callable
    plan: Callable
    noise: Callable = lambda c: c
    flow: Callable | None = None


def route_counts(rule: str, xy, alive, sign: Sign, target, assigned_by_sign,
                 sign_index: int, route_exits) -> np.ndarray:
    """Counts (2,) of evacuees on a sign's two routes by count rule ``rule`` (docs/model.md
    §7 "Counts"; the rules: evac/model/strategies.py COUNT_RULES), one sign by the
    definition (the reference of the SignSystem's all-signs count).

    xy (N, 2) centres; alive (N,) bool (still inside); target (N,) int exit index each
    evacuee heads for; assigned_by_sign (N,) int index of the sign at which the
    evacuee decided (-1 = not decided yet); sign_index = this sign's index;
    route_exits (2,) int exit indices of ``sign.routes``.
    """
    counter = COUNT_RULES.get(rule, "route_counts")()
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    in_arm = np.column_stack([r.arm.contains(xy) for r in sign.routes])
    return counter.one_sign(in_arm, sign.area.contains(xy), np.asarray(alive, dtype=bool),
                            np.asarray(target), np.asarray(assigned_by_sign), sign_index,
                            route_exits)


class RegionIndex(RectIndex):
    """A RectIndex over sign areas or arms, some of which may be polygons (floor plans,
    docs/model.md §8; anything with a ``shape``): their bounding boxes are indexed, then a
    point in a polygon's box is tested against the polygon itself. Without polygons it is
    the RectIndex of the rectangles. ``kernel`` "compiled": :meth:`first` and :meth:`count`
    by evac/model/kernels_step.py (docs/model.md §14)."""

    def __init__(self, regions, kernel: str = "numpy"):
        regions = list(regions)
        super().__init__([(r.x0, r.x1, r.y0, r.y1) for r in regions])
        self.regions = regions
        self.polygons = [j for j, r in enumerate(regions) if getattr(r, "shape", None)]
        self.kernel = kernel
        self.tables = None
        if kernel == "compiled":
            from . import kernels_step as K
            self.tables = (K, self.kernel_tables())

    def kernel_tables(self) -> tuple:
        """The arrays of kernels_step.region_first and region_count (module docstring there):
        the rectangle grid of the RectIndex and the polygons' edges."""
        from .floorplan import ring_segments
        grid = self.table is not None
        eo = np.zeros(self.n + 1, dtype=np.intp)
        segs = []
        for j, r in enumerate(self.regions):
            p0 = np.zeros((0, 2))
            if j in self.polygons:
                p0, p1 = ring_segments(r.shape)
                segs.append(np.column_stack([p0, p1]))
            eo[j + 1] = eo[j] + len(p0)
        c = np.ascontiguousarray
        return (c(self.bounds, dtype=float), c(self.table if grid else np.zeros((0, 1)), dtype=np.intp),
                np.array([self.x0, self.y0, self.cell]) if grid else np.zeros(3),
                int(self.nx) if grid else 0, int(self.ny) if grid else 0, eo,
                c(np.concatenate(segs) if segs else np.zeros((0, 4)), dtype=float))

    def first(self, xy: np.ndarray) -> np.ndarray:
        """(N,) index of the first region (in order) containing each point, -1 = none."""
        if self.tables is None:
            return super().first(xy)
        K, tab = self.tables
        xy = np.ascontiguousarray(xy, dtype=float).reshape(-1, 2)
        out = np.empty(len(xy), dtype=np.intp)
        K.region_first(xy, *tab, out)
        return out

    def count(self, xy: np.ndarray) -> np.ndarray:
        """(R,) how many of the points each region contains (the "in_arm" counts, §7)."""
        if self.tables is None:
            if self.table is None:      # few regions: one column sum
                return self.inside(xy)[1].sum(axis=0)
            _, j = self.pairs(xy)
            return np.bincount(j, minlength=self.n)
        K, tab = self.tables
        out = np.empty(self.n, dtype=np.intp)
        K.region_count(np.ascontiguousarray(xy, dtype=float).reshape(-1, 2), *tab, out)
        return out

    def inside(self, xy: np.ndarray):
        cand, m = super().inside(xy)
        if not self.polygons:
            return cand, m
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        for j in self.polygons:
            rows, cols = (np.flatnonzero(m[:, j]), j) if cand is None else np.nonzero(m & (cand == j))
            if len(rows):
                m[rows, cols] = self.regions[j].contains(xy[rows])
        return cand, m


class SignSystem:
    """All per-run sign state; ``update`` once per behaviour step (docs/model.md §7).

    signs: the scene's signs (each with exactly two routes); exit_names: the scene's
    exits (indices into this list are exit indices); policy: a name in POLICIES ("A"
    static, threshold inf; "B" adaptive, ``threshold``) or a SignPolicy; count_rule: a
    name in COUNT_RULES ("in_arm" | "route" | "assigned");
    compliance: share of evacuees that follow the display; rng: numpy Generator;
    n: number of evacuees.

    Random stream: the constructor draws exactly ``n`` uniforms ``rng.random(n)``
    (whatever the compliance, even 1; nothing else is ever drawn) and evacuee i
    complies when its draw is < compliance. So the stream use does not depend on the
    options, and compliers at a lower compliance are a subset of those at a higher one.
    Pass a generator of its own (e.g. spawned from the run's seed) so that the
    population draws do not depend on whether the scene has signs.

    fixed: optional (N,) bool, evacuees with an assigned exit (a spawn group's ``exit``,
    docs/model.md §8): counted like the others but they never decide at a sign (the
    caller passes their exit in ``nearest``). params_of: strategy class -> its parameters
    (ModelParams.params_of, docs/model.md §11; default: the class's defaults).

    Compiled paths (kernel "compiled", §14) only for what the classes declare in their own
    bodies (registry.declared): the policy's ``kernel = "threshold"`` (display_rule by
    kernels_step), the count rule's ``kernel = "arms"`` (the whole route step fused).
    """

    def __init__(self, signs: Sequence[Sign], exit_names: Sequence[str], policy,
                 threshold: float, count_rule: str, compliance: float,
                 rng: np.random.Generator, n: int, fixed=None, kernel: str = "numpy", params_of=None):
        self.kernel = kernel
        params_of = params_of or (lambda cls: None)
        if isinstance(policy, SignPolicy):
            self.rule = policy
        else:
            cls = POLICIES.get(policy, "signs")
            self.rule = cls(threshold, params_of(cls))
        cls = COUNT_RULES.get(count_rule, "signs")
        self.counter = cls(params_of(cls))
        if not 0.0 <= compliance <= 1.0:
            raise ValueError(f"compliance must be in [0, 1], got {compliance}")
        self.signs = tuple(signs)
        self.exit_names = [str(e) for e in exit_names]
        self.policy = self.rule.name               # its name (run.json's signs.policy)
        self.threshold = self.rule.threshold       # inf for a policy without a threshold
        if not self.threshold >= 0:
            raise ValueError(f"threshold must be >= 0 (inf = static), got {threshold}")
        self.count_rule = count_rule
        self.compliance = float(compliance)
        self.n = int(n)
        index = {e: i for i, e in enumerate(self.exit_names)}
        routes = []
        for s in self.signs:
            if len(s.routes) != 2:
                raise ValueError(f"sign {s.name!r}: needs exactly 2 routes, has {len(s.routes)}")
            for r in s.routes:
                if r.exit not in index:
                    raise ValueError(f"sign {s.name!r}: route exit {r.exit!r} is not an exit "
                                     f"of the scene ({', '.join(self.exit_names)})")
            routes.append([index[r.exit] for r in s.routes])
        self.route_exits = np.array(routes, dtype=int).reshape(-1, 2)   # (S, 2)
        self.own_exits = np.zeros((len(self.route_exits), len(self.exit_names)), dtype=bool)   # (S, E)
        self.own_exits[np.arange(len(self.route_exits))[:, None], self.route_exits] = True
        draws = rng.random(self.n) if rng is not None else np.zeros(self.n)
        if rng is None and self.compliance < 1.0:
            raise ValueError("an rng is needed when compliance < 1")
        self.complier = draws < self.compliance                          # (N,) bool
        self.fixed = None if fixed is None else np.asarray(fixed, dtype=bool).reshape(self.n)
        S = len(self.signs)
        self.decided_at = np.full(self.n, -1, dtype=int)   # sign index of the decision
        self.target = np.full(self.n, -1, dtype=int)       # fixed target once decided
        self.redirected = np.zeros(self.n, dtype=bool)
        self.closed: np.ndarray | None = None   # (E,) closed exits (docs/model.md §12), set by the behaviour layer
        self.knows: np.ndarray | None = None    # (N, E) who knows of which closure (None: everyone)
        self.display = np.full(S, BOTH, dtype=int)   # BOTH, route 0/1, or OTHER (a shared policy's)
        self.shown = np.full(S, BOTH, dtype=int)     # the exit shown (BOTH: both directions)
        self.situation: Situation | None = None      # shared policies' view, set by the behaviour layer
        self.seen: Callable = lambda c: c            # counts as the signs see them (count_noise)
        self.xa: np.ndarray | None = None            # this step's alive centres (for clear_way)
        self.counts = np.zeros((S, 2), dtype=int)
        self._started = False
        self._events: list[dict] = []
        self._steps = 0
        self._log_counts: list[np.ndarray] = []   # (S, 2) counts of the steps not reduced yet
        self._log_display: list[np.ndarray] = []  # (S,) display of every step
        self._acc: dict | None = None              # statistics of the steps reduced so far
        self._switches = np.zeros(S, dtype=int)
        self.arms = RegionIndex([r.arm for sg in self.signs for r in sg.routes], kernel)   # 2s + k
        self.areas = RegionIndex([sg.area for sg in self.signs], kernel)
        # compiled display of a policy declaring kernel "threshold" (A, B): kernels_step.display_threshold
        self._display_k = None
        self.fusable = False
        if kernel == "compiled" and declared(self.rule, "kernel") == "threshold":
            from . import kernels_step
            from .kernels_step import display_threshold
            self._kernels = kernels_step
            self._display_k = display_threshold
            self._no_fixed = np.zeros(self.n, dtype=bool)
            self._no_start = np.zeros(self.n, dtype=np.intp)
        # the whole step of route choice in one kernel (route_step): threshold policy, arm counts
        self.fusable = self._display_k is not None and declared(self.counter, "kernel") == "arms"

    # ------------------------------------------------------------------ step
    def update(self, t: float, xy, alive, dist=None, nearest=None, dist_to=None) -> np.ndarray:
        """Counts -> displays -> decisions of new entrants; returns target (N,) exit index.

        Either ``dist`` (N, E): walking distance of each evacuee to each exit, now (with
        option choice="at_start": from the start position); or ``nearest`` (N,) int, the
        exit headed for by undecided evacuees, with ``dist_to(i, e)``: walking distances
        (array) of evacuees ``i`` to exits ``e`` (arrays), asked only for evacuees that
        decide this step. With ``dist``, nearest defaults to its argmin. A deciding
        evacuee compares only the two exits of the sign it entered. Dead (not alive)
        evacuees are not counted and never decide. Work per step: O(N) for any number of
        signs (each evacuee tests only the sign areas and arms near it).
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        alive = np.asarray(alive, dtype=bool)
        if dist is not None:
            dist = np.asarray(dist, dtype=float)
            if dist.shape != (self.n, len(self.exit_names)):
                raise ValueError(f"dist must have shape {(self.n, len(self.exit_names))}, "
                                 f"got {dist.shape}")
            if nearest is None:
                nearest = np.argmin(np.where(np.isnan(dist), np.inf, dist), axis=1)
            dist_to = lambda i, e: dist[i, e]  # noqa: E731
        elif nearest is None or dist_to is None:
            raise ValueError("update needs dist, or nearest and dist_to")
        nearest = np.asarray(nearest, dtype=int)
        if self._display_k is not None and (self.closed is None or not self.closed.any()):
            return self._update_compiled(t, xy, alive, nearest, dist_to)
        decided = self.decided_at >= 0
        current = np.where(decided, self.target, nearest)

        # 1. counts and displays of all signs, before this step's decisions
        S = len(self.signs)
        ia = np.flatnonzero(alive)
        xa = self.xa = xy[ia]
        self.counts = self.counter.counts(self, xa, ia, current)
        shut = self.closed is not None and self.closed.any()
        rows = np.arange(S)
        if self.rule.shares:   # §7 shared policies: any exit of the scene, never a closed one
            new_shown = np.asarray(self.rule.show(self.view(t, ia, current)), dtype=int).reshape(S)
            if shut:
                new_shown = np.where((new_shown >= 0) & self.closed[np.maximum(new_shown, 0)], BOTH, new_shown)
            new_display = np.where(new_shown == BOTH, BOTH,
                                   np.where(new_shown == self.route_exits[:, 0], 0,
                                            np.where(new_shown == self.route_exits[:, 1], 1, OTHER)))
        else:
            if self._display_k is not None:
                new_display = np.empty(S, dtype=int)
                self._display_k(np.ascontiguousarray(self.seen(self.counts), dtype=np.intp), self.threshold,
                                new_display)
            else:
                new_display = np.asarray(self.rule.display(read_only(self.seen(self.counts))), dtype=int).reshape(S)
            new_shown = None
        if shut:   # §12: never show a closed exit; one closed: the other; both: both
            rc = self.closed[self.route_exits]
            forced = np.where(rc[:, 0] & ~rc[:, 1], 1, np.where(rc[:, 1] & ~rc[:, 0], 0,
                              np.where(rc[:, 0] & rc[:, 1], BOTH, new_display)))
            new_display = np.where(new_display == BOTH, forced, new_display) if self.rule.shares else forced
        if new_shown is None or shut:
            new_shown = np.where(new_display >= 0, self.route_exits[rows, np.maximum(new_display, 0)],
                                 new_shown if new_shown is not None else BOTH)
        self._displays(t, new_display, new_shown, True)

        # 2. decisions of evacuees entering an area for the first time (first sign wins)
        open_ = ~decided[ia]
        if self.fixed is not None:
            open_ &= ~self.fixed[ia]
        if open_.any():
            io = ia[open_]
            s_in = self.areas.first(xa[open_])
            enter = s_in >= 0
            if enter.any():
                self._decide(io[enter], s_in[enter], dist_to)
        decided = self.decided_at >= 0
        if shut:   # §12: a decided evacuee whose exit is closed takes the sign's other
            tg = np.maximum(self.target, 0)
            known = self.closed[tg] if self.knows is None else self.knows[np.arange(self.n), tg] & self.closed[tg]
            stuck = np.flatnonzero(decided & alive & known)
            if len(stuck):   # exit if open, else the nearest open exit (given in nearest)
                sg = self.decided_at[stuck]
                other = np.where(self.route_exits[sg, 0] == self.target[stuck],
                                 self.route_exits[sg, 1], self.route_exits[sg, 0])
                self.target[stuck] = np.where(self.closed[other], nearest[stuck], other)
        return np.where(decided, self.target, nearest)

    def route_step(self, t: float, idx: np.ndarray, xy: np.ndarray, loc, nav, start_nearest, fixed,
                   assigned, dist_to) -> np.ndarray:
        """The behaviour layer's route choice with these signs (docs/model.md §5, §7) in one
        compiled kernel (kernels_step.route_signs, §14): the nearest exit of every alive
        evacuee ``idx`` at ``xy`` (cells ``loc`` of NavField ``nav``; ``start_nearest``
        (N,) for choice "at_start", else None), the assigned exit where ``fixed`` (N,), the
        counts, displays, events and decisions of :meth:`update`; returns the targets of
        ``idx``. Only when ``fusable``, no exit is closed and the counts are seen as they are."""
        K = self._kernels
        _, by_node, dist, _, win, off, whole, nx, reach, b, nbx, bx = nav.kernel_arrays
        n, S = len(idx), len(self.signs)
        xy = self.xa = np.ascontiguousarray(xy, dtype=float)
        counts = np.empty((S, 2), dtype=np.intp)
        new_display, new_shown = np.empty(S, dtype=int), np.empty(S, dtype=int)
        out, ent_q, ent_s = np.empty(n, dtype=np.intp), np.empty(n, dtype=np.intp), np.empty(n, dtype=np.intp)
        mode = 0 if start_nearest is None else 1
        changed, m = K.route_signs(
            *loc, idx, xy, mode, self._no_start if start_nearest is None else start_nearest, by_node,
            nav.near_cells, dist, win,
            off, whole, nx, b, nbx, bx, reach, fixed, assigned, self.decided_at, self.target,
            *self.areas.tables[1], *self.arms.tables[1], self.route_exits, self.threshold, self.shown,
            counts, new_display, new_shown, out, ent_q, ent_s)
        self.counts = counts
        self._displays(t, new_display, new_shown, changed)
        if m:
            q = ent_q[:m]
            self._decide(idx[q], ent_s[:m], dist_to)
            out[q] = self.target[idx[q]]
        return out

    def _displays(self, t, new_display, new_shown, changed) -> None:
        """Keep this step's displays (events of the changed ones) and statistics."""
        if changed or not self._started:
            for s in (range(len(self.signs)) if not self._started
                      else np.flatnonzero(new_shown != self.shown).tolist()):
                if self._started:
                    self._switches[s] += 1
                self._events.append(self._event_row(t, s, new_shown[s]))
        self.display, self.shown = new_display, new_shown
        self._started = True
        self._record_stats()

    def _update_compiled(self, t, xy, alive, nearest, dist_to) -> np.ndarray:
        """:meth:`update` of a threshold policy (A, B) without closed exits by the compiled
        kernels (docs/model.md §14): the same counts, displays, events and decisions."""
        K = self._kernels
        ia = np.flatnonzero(alive)
        xa = self.xa = np.ascontiguousarray(xy[ia])
        current = np.where(self.decided_at >= 0, self.target, nearest)
        self.counts = self.counter.counts(self, xa, ia, current)
        S = len(self.signs)
        new_display, new_shown = np.empty(S, dtype=int), np.empty(S, dtype=int)
        changed = K.display_step(np.ascontiguousarray(self.seen(self.counts), dtype=np.intp), self.threshold,
                                 self.route_exits, self.shown, new_display, new_shown)
        self._displays(t, new_display, new_shown, changed)
        out_i, out_s = np.empty(len(ia), dtype=np.intp), np.empty(len(ia), dtype=np.intp)
        fixed = self._no_fixed if self.fixed is None else np.ascontiguousarray(self.fixed, dtype=bool)
        m = K.entrants(ia, xa, self.decided_at, fixed, *self.areas.tables[1], out_i, out_s)
        if m:
            self._decide(out_i[:m], out_s[:m], dist_to)
        return np.where(self.decided_at >= 0, self.target, nearest)

    def _decide(self, idx: np.ndarray, sg: np.ndarray, dist_to) -> None:
        """Decisions of evacuees ``idx`` entering sign areas ``sg`` for the first time (§7):
        the nearer of the sign's two exits, or what it shows for a complier."""
        e0, e1 = self.route_exits[sg, 0], self.route_exits[sg, 1]
        nearer = np.where(dist_to(idx, e1) < dist_to(idx, e0), e1, e0)
        d = self.shown[sg]
        chosen = nearer.copy()
        follow = (d != BOTH) & self.complier[idx]
        if self.rule.shares:   # §7: another crossroad's exit only for those walking on towards it
            far = follow & (d != e0) & (d != e1)
            if far.any():
                on = dist_to(idx[far], d[far]) > self.situation.sign_dist[sg[far], d[far]]
                follow[np.flatnonzero(far)[~on]] = False
        chosen[follow] = d[follow]
        if self.rule.shares and follow.any():
            self.rule.sent(sg[follow], chosen[follow], nearer[follow])
        self.target[idx] = chosen
        self.decided_at[idx] = sg
        self.redirected[idx] = chosen != nearer

    def view(self, t: float, ia: np.ndarray, current: np.ndarray) -> PolicyView:
        """The step's read-only view of a shared policy (docs/model.md §11): alive evacuees
        ``ia``, ``current`` (N,) the exit each heads for; its queries call back here."""
        sit = self.situation
        return PolicyView(t, lambda: self.seen(self.counts), ia, current, decided_at=self.decided_at,
                          complier=self.complier, fixed=self.fixed, closed=self.closed, v0=sit.v0,
                          routes=self.route_exits, own=self.own_exits, sign_dist=sit.sign_dist,
                          exit_sign=sit.exit_sign, capacity=sit.capacity, speed=sit.speed, noise=sit.noise,
                          flow=sit.flow, clear_way=lambda: self.clear_way(ia, current), walking=sit.distance,
                          plan=sit.plan)

    def clear_way(self, ia: np.ndarray, current: np.ndarray) -> np.ndarray:
        """(S, E) bool: sign s may send its entrants to exit e (docs/model.md §7 "Shared
        policies"): e is one of its own two exits, or nobody alive heading for one of its
        own exits, outside its area and arms, is nearer to e than the sign is, i.e. nobody walks from
        e's side towards this crossroad, whom the redirected would meet head-on (discs walking head-on
        along a passage jam)."""
        sit = self.situation
        ok = self.own_exits.copy()
        cur = current[ia]
        xa = self.xa if self.xa is not None and len(self.xa) == len(ia) else None
        at = self.areas.first(xa) if xa is not None else np.full(len(ia), -1)
        arm = self.arms.first(xa) if xa is not None else np.full(len(ia), -1)
        arm = np.where(arm >= 0, arm // 2, -1)
        D = None
        for s in range(len(ok)):
            mine = ((cur == self.route_exits[s, 0]) | (cur == self.route_exits[s, 1])) & (at != s) & (arm != s)
            if not mine.any():
                ok[s] = True
                continue
            if D is None:
                D = sit.distance(ia)
            ok[s] |= ~(D[mine] < sit.sign_dist[s][None, :]).any(axis=0)
        return ok

    def _event_row(self, t: float, s: int, shown: int) -> dict:
        row = {C.T: float(t), C.SIGN: self.signs[s].name,
               C.DISPLAY: "both" if shown == BOTH else self.exit_names[shown]}
        for k, r in enumerate(self.signs[s].routes):
            row[C.COUNT_PREFIX + r.exit] = int(self.counts[s, k])
        return row

    def _record_stats(self) -> None:
        """Keep this step's counts and displays; reduced every FLUSH steps (bounded memory)."""
        self._steps += 1
        self._log_counts.append(self.counts)      # a new array every step, never changed after
        self._log_display.append(self.shown)
        if len(self._log_counts) >= self.FLUSH:
            self._flush()

    FLUSH = 256   # steps of counts kept before they are reduced into the statistics

    def _flush(self) -> None:
        """Reduce the kept steps into the running statistics of :meth:`_stats`."""
        if not self._log_counts:
            return
        S, E = len(self.signs), len(self.exit_names)
        c = np.array(self._log_counts, dtype=np.int64).reshape(-1, S, 2)      # (T, S, 2)
        d = np.array(self._log_display, dtype=np.int64).reshape(-1, S)        # (T, S)
        self._log_counts, self._log_display = [], []
        st = self._acc
        if st is None:
            st = self._acc = {"max": np.zeros((S, 2), dtype=np.int64), "sum": np.zeros((S, 2), dtype=np.int64),
                              "above": np.zeros((S, 2), dtype=np.int64),
                              "showing": np.zeros((S, E + 1), dtype=np.int64),
                              "hist": np.zeros((S, 2, 1), dtype=np.int64)}
        np.maximum(st["max"], c.max(0), out=st["max"])
        st["sum"] += c.sum(0)
        st["above"] += (c > self.threshold).sum(0)
        st["showing"] += np.stack([(d == e).sum(0) for e in range(E)] + [(d == BOTH).sum(0)], axis=1)
        top = int(c.max()) + 1
        if top > st["hist"].shape[2]:
            grown = np.zeros((S, 2, top), dtype=np.int64)
            grown[:, :, :st["hist"].shape[2]] = st["hist"]
            st["hist"] = grown
        for s in range(S):
            for k in range(2):
                st["hist"][s, k] += np.bincount(c[:, s, k], minlength=st["hist"].shape[2])

    def _stats(self) -> dict:
        """Per sign and route over the steps so far: max, sum and steps above T of the count,
        its histogram (steps with count 0, 1, ..., up to the max), and steps showing route 0,
        1 or both."""
        S = len(self.signs)
        self._flush()
        if self._acc is None:
            z = np.zeros((S, 2), dtype=np.int64)
            return {"max": z, "sum": z, "above": z, "showing": np.zeros((S, len(self.exit_names) + 1), dtype=np.int64),
                    "hist": [[[] for _ in range(2)] for _ in range(S)]}
        st = self._acc
        hist = [[st["hist"][s, k, :st["max"][s, k] + 1].tolist() for k in range(2)] for s in range(S)]
        return {**st, "hist": hist}

    def _showing(self, s: int, row: np.ndarray) -> dict:
        """Steps sign s showed each display: its two exits, "both", then any other exit shown
        (a shared policy's, §7)."""
        r0, r1 = (int(e) for e in self.route_exits[s])
        out = {self.exit_names[r0]: int(row[r0]), self.exit_names[r1]: int(row[r1]), "both": int(row[-1])}
        for e in np.flatnonzero(row[:-1]).tolist():
            out.setdefault(self.exit_names[e], int(row[e]))
        return out

    # --------------------------------------------------------------- outputs
    def count_columns(self) -> list[str]:
        """count_<exit> columns of signs.csv: the signs' exits in scene exit order."""
        used = {r.exit for s in self.signs for r in s.routes}
        return [C.COUNT_PREFIX + e for e in self.exit_names if e in used]

    def events_frame(self) -> pd.DataFrame:
        """signs.csv rows: initial display (first update) and every display change.

        Columns t, sign, display ("both" or the exit name), count_<exit> for every
        exit watched by some sign (nullable Int64: empty for the other signs' exits).
        """
        import pandas as pd
        cols = C.SIGN_COLUMNS + self.count_columns()
        df = pd.DataFrame(self._events, columns=cols)
        for c in self.count_columns():
            df[c] = df[c].astype("Int64")
        df[C.T] = df[C.T].astype(float)
        return df

    def events_table(self) -> tuple[list[str], list[list]]:
        """events_frame's columns and rows as plain values, for the run's signs.csv without
        pandas: t a float, sign and display strings, the counts ints (None where the frame
        has an empty cell). The recorder writes the same bytes from either."""
        cols = C.SIGN_COLUMNS + self.count_columns()
        return cols, [[row.get(c) for c in cols] for row in self._events]

    def agent_columns(self) -> dict:
        """agents.csv columns: first sign entered (name or "") and redirected (0/1)."""
        names = np.array([s.name for s in self.signs] + [""], dtype=object)
        return {C.FIRST_SIGN: names[self.decided_at],   # index -1 -> ""
                C.REDIRECTED: self.redirected.astype(int)}

    def summary(self) -> dict:
        """Run-summary numbers per sign (JSON-ready; threshold None = infinite).

        Per sign: switches (display changes after the initial one), decided,
        redirected, steps showing each display, and per route the count's max, mean,
        share of steps above T and histogram (list: steps with count 0, 1, 2 ...).
        """
        steps = max(self._steps, 1)
        st = self._stats()
        out = {"policy": self.policy,
               "threshold": None if math.isinf(self.threshold) else self.threshold,
               "count_rule": self.count_rule, "compliance": self.compliance,
               "compliers": int(self.complier.sum()), "steps": int(self._steps),
               "signs": {}}
        for s, sign in enumerate(self.signs):
            mine = self.decided_at == s
            routes = {}
            for k, r in enumerate(sign.routes):
                routes[r.exit] = {
                    "max": int(st["max"][s, k]),
                    "mean": float(int(st["sum"][s, k]) / steps),
                    "share_above_threshold": float(int(st["above"][s, k]) / steps),
                    "histogram": st["hist"][s][k],
                }
            out["signs"][sign.name] = {
                "switches": int(self._switches[s]),
                "decided": int(mine.sum()),
                "redirected": int((mine & self.redirected).sum()),
                "steps_showing": self._showing(s, st["showing"][s]),
                "routes": routes,
            }
        return out
