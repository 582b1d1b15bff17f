"""Run-time stability guards: stop a run that has gone numerically wrong (docs/model.md §9).

``Guards.check`` is called by the behaviour layer on every step with the alive
evacuees' positions and velocities (in index order); it returns None, or the reason the
run must stop. The run then ends with status ``failed`` and the reason in run.json; the
files written so far stay valid (simulate() writes the run directory as usual).

Checks (docs/speed_accuracy.md "Stability guards" gives the measured normal ranges
behind each limit and what the guards cost):

every step (cheap: two sums)
  - non-finite state: a NaN or infinite coordinate or velocity component;
every ``pair_check_interval`` s of simulated time (every step from dt = 0.04 s on)
  - speed: an evacuee faster than ``speed_cap_factor`` x v0_max (and at least
    ``speed_cap_min``). Thrust never drives anyone beyond its own v0 <= v0_max; contact
    and pseudo-forces of a healthy crowd push evacuees to 2.3 m/s at most (measured; 2.7
    v0 when everyone has v0 = 0.8 m/s), a numerical blow-up grows without bound;
  - kinetic energy: the crowd's mean v^2 above ``ke_cap_factor`` x v0_max^2, i.e. its
    kinetic energy above that many times the most thrust can drive (everyone at v0_max);
  - centre outside the walkable area (as Scene.inside), except beyond an exit line within
    the opening (an evacuee that has just got out and is removed later in this step);
  - overlap deeper than ``overlap_limit`` x radius between two evacuees (discs passing
    through each other: centre distance below (2 - overlap_limit) r; a k-d tree pair query).

The limits and modes are a :class:`evac.model.params.GuardConfig`, part of the run's
parameters (``RunParams.guards``; ``--set guards.speed_cap_factor=...``), so an experiment
loosens or tightens them per run. ``summary()`` reports the extremes seen, the number of
checks and their cost (simulate() returns it as run.json's ``guards``); mode ``"finite"``
keeps only the non-finite check (to measure what the others cost); with ``record`` the
pair query runs every step and also measures the deepest evacuee-evacuee and wall overlap
(slower; for measuring the normal range only); ``clock`` names the ``time`` function that
times the guards ("process_time" for CPU time).
"""
from __future__ import annotations

import math
import time

import numpy as np
from scipy.spatial import cKDTree

from .geometry import Box, ExitLines
from .params import GuardConfig


class Guards:
    """Stability guards of one run (module docstring); check() every step.

    ``config``: the limits and modes (a GuardConfig, default the run parameters' default).
    ``kernel`` "compiled": the checks by evac/model/kernels_step.py (docs/model.md §14; the
    same verdicts and messages; ``record`` stays numpy).
    """

    def __init__(self, scene, model, dt: float, config: GuardConfig | None = None, kernel: str = "numpy"):
        self.scene, self.model, self.dt = scene, model, float(dt)
        self.config = c = (config if config is not None else GuardConfig()).validate()
        r = float(model.radius)
        self.radius = r
        self.v_cap = max(c.speed_cap_factor * model.v0_max, c.speed_cap_min)
        self._v_cap2 = self.v_cap ** 2
        self._ke_cap = c.ke_cap_factor * model.v0_max ** 2
        self.overlap_limit = c.overlap_limit * r
        self._d_min = 2.0 * r - self.overlap_limit  # centre distance below: too deep
        self.record = bool(c.record)
        self.finite_only = c.mode == "finite"
        # clock of cost_s (process_time costs ~1 us a call; wall time is unreliable on a busy machine)
        self.clock = getattr(time, c.clock)
        self.pair_every = 1 if self.record else max(1, int(round(c.pair_check_interval / self.dt)))
        # rectangles by area, largest first: most evacuees are decided by the first one
        rects = sorted(scene.passages, key=lambda q: -q.area)
        self._rects = np.array([(q.x0, q.x1, q.y0, q.y1) for q in rects], dtype=float)
        # a floor plan: the walkable polygon with holes (even-odd test, numpy, all centres at once)
        self._floor = getattr(scene, "floor", None)
        self._exit_lines = ExitLines(scene.exits, kernel)
        walls = scene.walls() if self.record else []
        self._walls = (np.array([(q.x0, q.x1, q.y0, q.y1) for q in walls if not isinstance(q, Box)],
                                dtype=float) if self.record else None)
        self._boxes = [q for q in walls if isinstance(q, Box)]   # oriented wall boxes (polygon areas)
        self.k = 0
        self.cost_s = 0.0
        self.evacuee_steps = 0
        self.max_speed2 = 0.0
        self.position_checks = 0
        self.max_mean_v2 = 0.0
        self.max_overlap = 0.0       # deepest evacuee-evacuee overlap seen (record only)
        self.max_wall_overlap = 0.0  # deepest wall overlap seen (record only)
        self.reason: str | None = None
        self._cpu0 = self._cpu1 = None  # process CPU time at the first and last pair check
        self.kernel = kernel
        self._k = None
        if kernel == "compiled" and not self.record:
            from . import kernels_step as K
            from .floorplan import ring_segments
            if self._floor is not None:   # its rings, each with its box widened by a margin
                rings = [np.asarray(r, dtype=float) for r in self._floor.shape]
                p0, p1 = ring_segments(self._floor.shape)
                roff = np.concatenate([[0], np.cumsum([len(r) for r in rings])]).astype(np.intp)
                eps = 1e-9 * max(1.0, max(float(np.abs(r).max()) for r in rings))
                rbox = np.array([(r[:, 0].min() - eps, r[:, 0].max() + eps, r[:, 1].min(), r[:, 1].max())
                                 for r in rings])
                floor = (roff, rbox, np.ascontiguousarray(np.column_stack([p0, p1]), dtype=float))
            else:
                floor = (np.zeros(1, dtype=np.intp), np.zeros((0, 4)), np.zeros((0, 4)))
            self._k = (K, np.ascontiguousarray(self._rects).reshape(-1, 4), floor)

    # ------------------------------------------------------------------ checks
    def check(self, t: float, xy: np.ndarray, vel: np.ndarray) -> str | None:
        """None if the state is sane, else the reason the run must stop."""
        clock = self.clock
        t0 = clock()
        if self.k % self.pair_every == 0:
            self._cpu1 = time.process_time()
            if self._cpu0 is None:
                self._cpu0 = self._cpu1
        try:
            reason = self._check(t, xy, vel)
        finally:
            self.k += 1
            self.evacuee_steps += len(xy)
            self.cost_s += clock() - t0
        if reason is not None:
            self.reason = reason
        return reason

    def _check(self, t: float, xy: np.ndarray, vel: np.ndarray) -> str | None:
        n = len(xy)
        if n == 0:
            return None
        if self._k is not None:
            return self._check_compiled(t, xy, vel)
        # a sum is NaN/inf as soon as one term is (or when it overflows: a blow-up too)
        if not math.isfinite(float(xy.sum()) + float(vel.sum())):
            return self._non_finite(t, xy, vel)
        if self.finite_only or self.k % self.pair_every:
            return None
        # every pair_every steps (0.05 s): speed, energy and position checks. A blow-up
        # grows over several steps and a centre moves at most speed cap x 0.05 s = 0.36 m
        # between two checks; one that went into or through a wall is still outside at the
        # next check (nothing walkable there brings it back).
        self.position_checks += 1
        v2 = np.einsum("ij,ij->i", vel, vel)
        vm2 = float(v2.max())
        mean_v2 = float(v2.mean())
        reason = self._speeds(t, xy, n, vm2, mean_v2, lambda: int(np.argmax(v2)))
        if reason is not None:
            return reason
        out = self._outside(xy)
        if out is not None:
            return self._outside_reason(t, xy, int(out[0]), len(out))
        if n >= 2:
            return self._pairs(t, xy)
        return None

    def _check_compiled(self, t: float, xy: np.ndarray, vel: np.ndarray) -> str | None:
        """_check by the compiled kernels (kernels_step.guard_*): each component tested for
        finiteness (the numpy reference: their sum), the rest the same arithmetic."""
        K, rects, floor = self._k
        n = len(xy)
        xy = np.ascontiguousarray(xy, dtype=float)
        vel = np.ascontiguousarray(vel, dtype=float)
        full = not (self.finite_only or self.k % self.pair_every)
        v2 = np.empty(n)
        finite, vm2, mean_v2, im = K.guard_state(xy, vel, full, v2)
        if not finite:
            return self._non_finite(t, xy, vel)
        if not full:
            return None
        self.position_checks += 1
        reason = self._speeds(t, xy, n, vm2, mean_v2, lambda: int(im))
        if reason is not None:
            return reason
        out = np.empty(n, dtype=np.intp)
        m = K.guard_outside(xy, rects, *floor, *self._exit_lines.tables, out)
        if m:
            return self._outside_reason(t, xy, int(out[0]), int(m))
        if n >= 2:
            d, a, b = K.guard_pairs(xy, self._d_min)
            if a >= 0:
                self.max_overlap = max(self.max_overlap, 2.0 * self.radius - float(d))
                return self._overlap_reason(t, xy, float(d), int(a), int(b))
        return None

    @staticmethod
    def _non_finite(t, xy, vel) -> str:
        bad = ~(np.isfinite(xy).all(axis=1) & np.isfinite(vel).all(axis=1))
        return (f"guard: non-finite evacuee state (NaN or inf) at t = {t:.3f} s "
                f"({int(bad.sum())} of {len(xy)} evacuees)")

    def _speeds(self, t, xy, n, vm2, mean_v2, fastest) -> str | None:
        """The speed and kinetic-energy checks on the largest and mean v^2 (``fastest()``:
        the index of the fastest evacuee)."""
        if vm2 > self.max_speed2:
            self.max_speed2 = vm2
        if mean_v2 > self.max_mean_v2:
            self.max_mean_v2 = mean_v2
        if vm2 > self._v_cap2:
            i = fastest()
            return (f"guard: speed {math.sqrt(vm2):.3g} m/s of the evacuee at "
                    f"({xy[i, 0]:.3f}, {xy[i, 1]:.3f}) at t = {t:.3f} s exceeds the cap "
                    f"{self.v_cap:.3g} m/s ({self.config.speed_cap_factor:g} x v0_max): no model force "
                    f"drives that; numerical blow-up (time step {self.dt:g} s too large?)")
        if mean_v2 > self._ke_cap:
            return (f"guard: crowd kinetic energy {0.5 * self.model.mass * mean_v2 * n:.4g} J "
                    f"(mean v^2 = {mean_v2:.3g} m^2/s^2) at t = {t:.3f} s exceeds "
                    f"{self.config.ke_cap_factor:g} x what thrust drives (everyone at v0_max = "
                    f"{self.model.v0_max:g} m/s): energy grows without a driving cause "
                    f"(time step {self.dt:g} s too large?)")
        return None

    def _outside_reason(self, t, xy, j: int, count: int) -> str:
        return (f"guard: evacuee centre ({xy[j, 0]:.3f}, {xy[j, 1]:.3f}) outside the "
                f"walkable area at t = {t:.3f} s ({count} evacuees): it went into or "
                f"through a wall (numerical blow-up with time step {self.dt:g} s, or a crowd "
                f"pressing harder than the soft walls hold: too dense a start?)")

    def _overlap_reason(self, t, xy, d: float, i: int, j: int) -> str:
        a, b = xy[i], xy[j]
        return (f"guard: two evacuees overlap by {2.0 * self.radius - d:.3f} m, deeper than "
                f"{self.config.overlap_limit:g} x radius = {self.overlap_limit:.3f} m (discs passing "
                f"through each other), at ({a[0]:.3f}, {a[1]:.3f}) and ({b[0]:.3f}, "
                f"{b[1]:.3f}), t = {t:.3f} s (time step {self.dt:g} s too large?)")

    def _outside(self, xy: np.ndarray):
        """Indices of centres outside the walkable union and not beyond an exit, or None."""
        rest = np.arange(len(xy))
        p = xy
        if self._floor is not None:
            keep = ~self._floor.contains(p)
            if self.record:
                self._wall_overlap(xy)
            if not keep.any():
                return None
            rest, p = rest[keep], p[keep]
            rest = rest[self._exit_lines.first_crossed(p) < 0]
            return rest if len(rest) else None
        for x0, x1, y0, y1 in self._rects:
            px, py = p[:, 0], p[:, 1]
            keep = (px < x0) | (px > x1) | (py < y0) | (py > y1)
            if not keep.any():
                if self.record:
                    self._wall_overlap(xy)
                return None
            rest, p = rest[keep], p[keep]
        if self.record:
            self._wall_overlap(xy)
        rest = rest[self._exit_lines.first_crossed(p) < 0]
        return rest if len(rest) else None

    def _wall_overlap(self, xy: np.ndarray) -> None:
        """record only: deepest overlap of a disc with a wall box (exit openings are open)."""
        b = self._walls
        d = math.inf
        if len(b):
            dx = np.maximum(np.maximum(b[None, :, 0] - xy[:, :1], xy[:, :1] - b[None, :, 1]), 0.0)
            dy = np.maximum(np.maximum(b[None, :, 2] - xy[:, 1:], xy[:, 1:] - b[None, :, 3]), 0.0)
            d = np.sqrt(dx * dx + dy * dy).min()
        for q in self._boxes:
            d = min(d, float(q.distance(xy).min()))
        self.max_wall_overlap = max(self.max_wall_overlap, float(self.radius - d))

    def _pairs(self, t: float, xy: np.ndarray) -> str | None:
        tree = cKDTree(xy)
        if self.record:
            pr = tree.query_pairs(2.0 * self.radius, output_type="ndarray")
        else:
            pr = tree.query_pairs(self._d_min, output_type="ndarray")
        if len(pr) == 0:
            return None
        d = np.hypot(*(xy[pr[:, 0]] - xy[pr[:, 1]]).T)
        k = int(np.argmin(d))
        deepest = 2.0 * self.radius - float(d[k])
        self.max_overlap = max(self.max_overlap, deepest)
        if d[k] < self._d_min:
            return self._overlap_reason(t, xy, float(d[k]), int(pr[k, 0]), int(pr[k, 1]))
        return None

    # ------------------------------------------------------------------ report
    def summary(self) -> dict:
        """Extremes seen, checks done and cost (us per evacuee-step) of this run's guards."""
        return {
            "reason": self.reason,
            "steps": self.k, "position_checks": self.position_checks, "pair_every_steps": self.pair_every,
            "max_speed": math.sqrt(self.max_speed2), "speed_cap": self.v_cap,
            "max_mean_v2": self.max_mean_v2, "ke_cap_mean_v2": self._ke_cap,
            "max_overlap": self.max_overlap if self.record else None,
            "max_wall_overlap": self.max_wall_overlap if self.record else None,
            "overlap_limit": self.overlap_limit,
            "cost_s": self.cost_s,
            # CPU seconds of the run between the first and the last pair check (the stepping
            # loop, insensitive to other work on the machine, unlike wall time)
            "cpu_s": (self._cpu1 - self._cpu0) if self._cpu0 is not None else None,
            "evacuee_steps": self.evacuee_steps,
            "us_per_evacuee_step": 1e6 * self.cost_s / max(self.evacuee_steps, 1),
        }
