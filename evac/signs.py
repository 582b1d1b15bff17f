"""Guide signs: counts, display rule, route decisions (MODEL.md §7; the paper's §3).

Pure numpy/pandas, vectorised over all evacuees (loops run over the few signs only).

A sign stands at a crossroad and watches its two routes (sub-passage arms to two
exits). Every behaviour step it counts the evacuees on each route (rule ``count``:
"in_arm", "route" or "assigned", see :func:`route_counts`) and sets its display with
:func:`display_rule`. An evacuee that has not decided yet heads for its nearest exit;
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
from typing import Sequence

import numpy as np
import pandas as pd

from . import columns as C
from .geometry import Sign

BOTH = -1
COUNT_RULES = ("in_arm", "route", "assigned")
POLICIES = ("A", "B")


def display_rule(counts, threshold: float) -> np.ndarray:
    """Display of a sign from its two route counts (MODEL.md §7, policy B).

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
    over = c > threshold
    o0, o1 = over[..., 0], over[..., 1]
    c0, c1 = c[..., 0], c[..., 1]
    out = np.full(c.shape[:-1], BOTH, dtype=int)
    out = np.where(o0 & ~o1, 1, out)
    out = np.where(o1 & ~o0, 0, out)
    both = o0 & o1
    out = np.where(both & (c0 < c1), 0, out)
    out = np.where(both & (c1 < c0), 1, out)
    return np.asarray(out, dtype=int)


def route_counts(rule: str, xy, alive, sign: Sign, target, assigned_by_sign,
                 sign_index: int, route_exits) -> np.ndarray:
    """Counts (2,) of evacuees on a sign's two routes (MODEL.md §7 "Counts").

    xy (N, 2) centres; alive (N,) bool (still inside); target (N,) int exit index each
    evacuee heads for; assigned_by_sign (N,) int index of the sign at which the
    evacuee decided (-1 = not decided yet); sign_index = this sign's index;
    route_exits (2,) int exit indices of ``sign.routes``.

    * "in_arm": alive evacuees whose centre is inside the route's arm rectangle;
    * "route": "in_arm" plus alive evacuees inside the recognition area that have
      already decided (at any sign) for that arm's exit (each counted once);
    * "assigned": alive evacuees that decided at this sign for that exit (all who
      decided there, compliers or not: the load the sign let into the route).
    """
    if rule not in COUNT_RULES:
        raise ValueError(f"count rule must be one of {COUNT_RULES}, got {rule!r}")
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    in_arm = np.column_stack([r.arm.contains(xy) for r in sign.routes]) if rule != "assigned" else None
    in_area = sign.area.contains(xy) if rule == "route" else None
    return _counts(rule, in_arm, in_area, np.asarray(alive, dtype=bool), np.asarray(target),
                   np.asarray(assigned_by_sign), sign_index, route_exits)


def _counts(rule, in_arm, in_area, alive, target, assigned_by_sign, sign_index, route_exits):
    """route_counts from precomputed masks: in_arm (N, 2) centre inside each route's arm,
    in_area (N,) inside the recognition area (used by rule "route" only)."""
    out = np.zeros(len(route_exits), dtype=int)
    if rule == "assigned":
        mine = alive & (assigned_by_sign == sign_index)
        for k, e in enumerate(route_exits):
            out[k] = np.count_nonzero(mine & (target == e))
        return out
    if rule == "route":
        committed = alive & (assigned_by_sign >= 0) & in_area
    for k, e in enumerate(route_exits):
        m = alive & in_arm[:, k]
        if rule == "route":
            m |= committed & (target == e)
        out[k] = np.count_nonzero(m)
    return out


def _inside(xy, bounds) -> np.ndarray:
    """(N, R) mask: centre inside each of R rectangles (x0, x1, y0, y1), edges included
    (as Rect.contains)."""
    x, y = xy[:, 0:1], xy[:, 1:2]
    return (x >= bounds[:, 0]) & (x <= bounds[:, 1]) & (y >= bounds[:, 2]) & (y <= bounds[:, 3])


class SignSystem:
    """All per-run sign state; ``update`` once per behaviour step (MODEL.md §7).

    signs: the scene's signs (each with exactly two routes); exit_names: the scene's
    exits (indices into this list are exit indices); policy "A" (static, threshold
    inf) or "B" (adaptive, ``threshold``); count_rule: "in_arm" | "route" | "assigned";
    compliance: share of evacuees that follow the display; rng: numpy Generator;
    n: number of evacuees.

    Random stream: the constructor draws exactly ``n`` uniforms ``rng.random(n)``
    (whatever the compliance, even 1; nothing else is ever drawn) and evacuee i
    complies when its draw is < compliance. So the stream use does not depend on the
    options, and compliers at a lower compliance are a subset of those at a higher one.
    Pass a generator of its own (e.g. spawned from the run's seed) so that the
    population draws do not depend on whether the scene has signs.
    """

    def __init__(self, signs: Sequence[Sign], exit_names: Sequence[str], policy: str,
                 threshold: float, count_rule: str, compliance: float,
                 rng: np.random.Generator, n: int):
        if policy not in POLICIES:
            raise ValueError(f"policy must be one of {POLICIES}, got {policy!r}")
        if count_rule not in COUNT_RULES:
            raise ValueError(f"count rule must be one of {COUNT_RULES}, got {count_rule!r}")
        if not 0.0 <= compliance <= 1.0:
            raise ValueError(f"compliance must be in [0, 1], got {compliance}")
        self.signs = tuple(signs)
        self.exit_names = [str(e) for e in exit_names]
        self.policy = policy
        self.threshold = math.inf if policy == "A" else float(threshold)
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
        draws = rng.random(self.n) if rng is not None else np.zeros(self.n)
        if rng is None and self.compliance < 1.0:
            raise ValueError("an rng is needed when compliance < 1")
        self.complier = draws < self.compliance                          # (N,) bool
        S = len(self.signs)
        self.decided_at = np.full(self.n, -1, dtype=int)   # sign index of the decision
        self.target = np.full(self.n, -1, dtype=int)       # fixed target once decided
        self.redirected = np.zeros(self.n, dtype=bool)
        self.display = np.full(S, BOTH, dtype=int)
        self.counts = np.zeros((S, 2), dtype=int)
        self._started = False
        self._events: list[dict] = []
        self._steps = 0
        self._switches = np.zeros(S, dtype=int)
        self._sum = np.zeros((S, 2), dtype=float)
        self._max = np.zeros((S, 2), dtype=int)
        self._above = np.zeros((S, 2), dtype=int)
        self._hist = [[np.zeros(0, dtype=np.int64) for _ in range(2)] for _ in range(S)]
        self._showing = np.zeros((S, 3), dtype=int)        # steps showing route 0, 1, both
        rect = lambda r: (r.x0, r.x1, r.y0, r.y1)  # noqa: E731
        self._arm_bounds = np.array([rect(r.arm) for sg in self.signs for r in sg.routes],
                                    dtype=float).reshape(-1, 4)              # (2S, 4)
        self._area_bounds = np.array([rect(sg.area) for sg in self.signs], dtype=float).reshape(-1, 4)

    # ------------------------------------------------------------------ step
    def update(self, t: float, xy, alive, dist, nearest=None) -> np.ndarray:
        """Counts -> displays -> decisions of new entrants; returns target (N,) exit index.

        dist (N, E): walking distance of each evacuee to each exit, now (with option
        choice="at_start": from the start position). nearest (N,) int, optional:
        exit headed for by undecided evacuees (default argmin of dist). A deciding
        evacuee compares only the two exits of the sign it entered, by ``dist``.
        Dead (not alive) evacuees are not counted and never decide.
        """
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        alive = np.asarray(alive, dtype=bool)
        dist = np.asarray(dist, dtype=float)
        if dist.shape != (self.n, len(self.exit_names)):
            raise ValueError(f"dist must have shape {(self.n, len(self.exit_names))}, "
                             f"got {dist.shape}")
        if nearest is None:
            nearest = np.argmin(np.where(np.isnan(dist), np.inf, dist), axis=1)
        nearest = np.asarray(nearest, dtype=int)
        decided = self.decided_at >= 0
        current = np.where(decided, self.target, nearest)

        # 1. counts and displays of all signs, before this step's decisions
        S = len(self.signs)
        in_area = _inside(xy, self._area_bounds)                          # (N, S)
        in_arm = _inside(xy, self._arm_bounds) if self.count_rule != "assigned" else None
        for s in range(S):
            self.counts[s] = _counts(self.count_rule, None if in_arm is None else in_arm[:, 2 * s:2 * s + 2],
                                     in_area[:, s], alive, current, self.decided_at, s,
                                     self.route_exits[s])
        new_display = display_rule(self.counts, self.threshold).reshape(S)
        for s, sign in enumerate(self.signs):
            if not self._started or new_display[s] != self.display[s]:
                if self._started:
                    self._switches[s] += 1
                self._events.append(self._event_row(t, s, new_display[s]))
        self.display = new_display
        self._started = True
        self._record_stats()

        # 2. decisions of evacuees entering an area for the first time (first sign wins)
        undecided = alive & ~decided
        rows = np.arange(self.n)
        for s, sign in enumerate(self.signs):
            enter = undecided & in_area[:, s]
            if not enter.any():
                continue
            idx = rows[enter]
            e0, e1 = self.route_exits[s]
            nearer = np.where(dist[idx, e1] < dist[idx, e0], e1, e0)
            d = self.display[s]
            chosen = nearer.copy()
            if d != BOTH:
                chosen[self.complier[idx]] = self.route_exits[s, d]
            self.target[idx] = chosen
            self.decided_at[idx] = s
            self.redirected[idx] = chosen != nearer
            undecided &= ~enter
        decided = self.decided_at >= 0
        return np.where(decided, self.target, nearest)

    def _event_row(self, t: float, s: int, d: int) -> dict:
        row = {C.T: float(t), C.SIGN: self.signs[s].name,
               C.DISPLAY: "both" if d == BOTH else self.signs[s].routes[d].exit}
        for k, r in enumerate(self.signs[s].routes):
            row[C.COUNT_PREFIX + r.exit] = int(self.counts[s, k])
        return row

    def _record_stats(self) -> None:
        self._steps += 1
        self._sum += self.counts
        np.maximum(self._max, self.counts, out=self._max)
        self._above += self.counts > self.threshold
        self._showing[np.arange(len(self.signs)), np.where(self.display == BOTH, 2,
                                                           self.display)] += 1
        for s in range(len(self.signs)):
            for k in range(2):
                h = self._hist[s][k]
                c = int(self.counts[s, k])
                if c >= h.size:
                    h = np.concatenate([h, np.zeros(c + 1 - h.size, dtype=np.int64)])
                    self._hist[s][k] = h
                h[c] += 1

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
        cols = C.SIGN_COLUMNS + self.count_columns()
        df = pd.DataFrame(self._events, columns=cols)
        for c in self.count_columns():
            df[c] = df[c].astype("Int64")
        df[C.T] = df[C.T].astype(float)
        return df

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
                    "max": int(self._max[s, k]),
                    "mean": float(self._sum[s, k] / steps),
                    "share_above_threshold": float(self._above[s, k] / steps),
                    "histogram": [int(v) for v in self._hist[s][k]],
                }
            out["signs"][sign.name] = {
                "switches": int(self._switches[s]),
                "decided": int(mine.sum()),
                "redirected": int((mine & self.redirected).sum()),
                "steps_showing": {sign.routes[0].exit: int(self._showing[s, 0]),
                                  sign.routes[1].exit: int(self._showing[s, 1]),
                                  "both": int(self._showing[s, 2])},
                "routes": routes,
            }
        return out
