"""Behavioural forces of the model (docs/model.md §3 thrust, §4 pseudo-spring) in pure numpy,
as the force terms the behaviour layer adds (:class:`ForceTerm`: thrust, pseudo-forces, wall
pseudo-forces), plus a scalar reference of YADE's physical contact law (docs/model.md §2).

Vectorised over all evacuees / pairs; no YADE import. Units: SI (m, s, kg, N).

Time convention (docs/yade_notes.md "Plane motion and integration"): forces of step k are
computed from the positions x(t_k) and the velocities YADE holds at that moment, the
half-step v(t_k - dt/2); the integrator then does v += F/m dt, x += v dt.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar, Sequence

import numpy as np
from scipy.spatial import cKDTree

from .geometry import Box, Rect
from .params import ModelParams
from .strategies import AVOIDANCE, PSEUDO_OVERLAPS, SPEED_RULES, STEERING, THRUST_RULES

__all__ = [
    "thrust",
    "PseudoForces",
    "pseudo_reach",
    "pseudo_wall_forces",
    "StepState",
    "ForceTerm",
    "ThrustTerm",
    "PseudoTerm",
    "WallPseudoTerm",
    "force_terms",
    "neighbour_pairs",
    "headway_distances",
    "avoidance_forces",
    "steered_headings",
    "AvoidanceTerm",
    "contact_coefficients",
    "contact_force_reference",
    "wall_contact_force_reference",
    "integrate_pair_reference",
]


# ----------------------------------------------------------------------------- §3 thrust
def thrust(vel, e, v0, mass, thrust_max, dt, rule="velocity_gap"):
    """Thrust force (N, 2) on each evacuee (docs/model.md §3) by thrust rule ``rule``
    (evac/model/strategies.py THRUST_RULES: "velocity_gap", "along_heading").

    ``vel``, ``e``: (N, 2); ``v0``: (N,) or scalar, m/s; ``mass``: scalar or (N,), kg;
    ``thrust_max`` F_g, N; ``dt`` s.
    """
    vel = np.asarray(vel, dtype=float).reshape(-1, 2)
    e = np.asarray(e, dtype=float).reshape(-1, 2)
    v0 = np.asarray(v0, dtype=float)
    return THRUST_RULES.get(rule, "thrust")().force(vel, e, v0, mass, thrust_max, dt)


# ---------------------------------------------------------------------- §4 pseudo-spring
def pseudo_reach(params: ModelParams) -> float:
    """Largest centre distance d at which δ' > 0 for a pair (docs/model.md §4), m."""
    rule = PSEUDO_OVERLAPS.get(params.pseudo_overlap, "pseudo-forces")()
    return rule.pair_reach(params.pseudo_radius, params.radius)


def _wall_overlap_term(params: ModelParams) -> float:
    """a with δ' = a − d for a wall point (the overlap rule's wall_reach)."""
    rule = PSEUDO_OVERLAPS.get(params.pseudo_overlap, "pseudo-forces")()
    return rule.wall_reach(params.pseudo_radius, params.radius)


def _in_view(e_i: np.ndarray, sep: np.ndarray, d: np.ndarray, theta_deg: float) -> np.ndarray:
    """angle(e_i, sep) <= θ/2, with sep = x_j − x_i, d = |sep| > 0 (docs/model.md §4).

    e need not be unit; an evacuee with e = 0 sees nothing unless θ = 360°.
    """
    if theta_deg >= 360.0:
        return np.ones(d.shape, dtype=bool)
    en = np.hypot(e_i[:, 0], e_i[:, 1])
    dot = np.einsum("ij,ij->i", e_i, sep)
    return (en > 0) & (dot >= math.cos(math.radians(0.5 * theta_deg)) * en * d)


class PseudoForces:
    """One-sided personal-space spring-dashpot with tangential history (docs/model.md §4).

    For each ordered pair (i, j), both alive, j in i's expression area (δ' > 0 and
    angle(e_i, x_j − x_i) <= θ/2), a force acts on i alone, n = (x_i − x_j)/d:

    - normal  F_n = max(0, k'_u δ' + c'_u δ̇') n, δ̇' = −n·(v_i − v_j) (> 0 approaching);
    - tangential F_t = −(k'_v ξ' + c'_v v_t), v_t the tangential part of v_i − v_j.

    ξ' follows YADE's incremental convention: at every call
    ξ' = (ξ'_prev − (ξ'_prev·n) n) + v_t dt, and the *incremented* ξ' is used in F_t, so
    on the first step of a pair ξ' = v_t dt (like YADE's Fs = ks dt vs). ξ' is forgotten
    as soon as the pair is absent at a call (j left the area, or either died). No Coulomb
    limit (the paper gives none for the psychological spring).

    History is stored as sorted int64 keys i*n + j with ξ' rows (no dict). ``dt`` is the
    time since the previous call (the increment of ξ').
    """

    def __init__(self, params: ModelParams, n: int, kernel: str = "numpy"):
        self.params = params
        self.n = int(n)
        self.reach = pseudo_reach(params)
        self.skin = float(params.pseudo_skin)
        self.keys = np.empty(0, dtype=np.int64)   # sorted pair keys of the last call
        self.xi = np.empty((0, 2))                # ξ' of those pairs, m
        self.n_pairs = 0
        self.rebuilds = 0                         # neighbour searches done
        self._cand = None                         # Verlet candidates, see _build
        self.kernel = kernel                      # "numpy" (this code) or "compiled" (§14)
        self._k = _kernels(kernel)
        if self._k is not None:
            # full-size state and force rows, and two history buffers (last call, this call)
            self._full = [np.zeros((self.n, 2)) for _ in range(4)]   # pos, vel, e, force
            self._hist = [(np.empty(0, dtype=np.int64), np.empty((0, 2))) for _ in range(2)]
            self._cells = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64))   # candidates

    def reset(self) -> None:
        """Forget all tangential history."""
        self.keys = np.empty(0, dtype=np.int64)
        self.xi = np.empty((0, 2))
        self.n_pairs = 0

    def _build(self, pos, alive_idx) -> None:
        """Neighbour search: unordered candidate pairs (a < b) within reach + skin, and
        both orientations of each, sorted by ordered key i*n + j."""
        tree = cKDTree(pos[alive_idx], balanced_tree=False, compact_nodes=False)
        pr = tree.query_pairs(r=self.reach + self.skin, output_type="ndarray")
        a = alive_idx[pr[:, 0]].astype(np.int64)
        b = alive_idx[pr[:, 1]].astype(np.int64)
        m = a.size
        oi = np.concatenate([a, b])               # orientation 0: a sees b; 1: b sees a
        oj = np.concatenate([b, a])
        order = np.argsort(oi * self.n + oj, kind="stable")
        self._cand = dict(a=a, b=b, oi=oi[order], oj=oj[order],
                          pidx=np.concatenate([np.arange(m), np.arange(m)])[order],
                          sgn=np.where(np.arange(2 * m) >= m, -1.0, 1.0)[order],
                          ref=pos.copy(), alive=np.zeros(self.n, dtype=bool))
        self._cand["alive"][alive_idx] = True
        self.rebuilds += 1

    def _need_build(self, pos, alive) -> bool:
        c = self._cand
        if c is None or self.skin <= 0:
            return True
        if (alive > c["alive"]).any():            # someone new (never happens in a run)
            return True
        d = pos[alive] - c["ref"][alive]
        return bool(d.size) and float(np.max(d[:, 0] ** 2 + d[:, 1] ** 2)) > (0.5 * self.skin) ** 2

    def pairs(self, pos, e, alive):
        """Ordered pairs (i, j) with j in i's expression area, sorted by key i*n + j.

        Returns (i, j, d, delta_prime, nx, ny) arrays, (nx, ny) = (x_i − x_j)/d. The
        candidates come from a Verlet list (reach + skin), searched anew only when an
        evacuee has moved more than skin/2 since the last search: no pair within reach
        is ever missed, and the result equals a fresh search.
        """
        pos = np.asarray(pos, dtype=float).reshape(-1, 2)
        e = np.asarray(e, dtype=float).reshape(-1, 2)
        alive = np.asarray(alive, dtype=bool).reshape(-1)
        alive_idx = np.flatnonzero(alive)
        if alive_idx.size < 2:
            z, f = np.empty(0, dtype=np.int64), np.empty(0)
            return z, z, f, f, f, f
        if self._need_build(pos, alive):
            self._build(pos, alive_idx)
        c = self._cand
        a, b = c["a"], c["b"]
        px, py = pos[:, 0], pos[:, 1]
        dx = px[b] - px[a]                        # x_b − x_a
        dy = py[b] - py[a]
        d = np.sqrt(dx * dx + dy * dy)
        ok = (d > 0) & (d < self.reach) & alive[a] & alive[b]   # δ' = reach − d > 0
        pidx, oi, oj = c["pidx"], c["oi"], c["oj"]
        act = ok[pidx]
        # viewing angle of each orientation: a sees b along +sep, b sees a along −sep
        theta = self.params.viewing_angle
        sgn = c["sgn"]
        if theta < 360.0:
            ch = math.cos(math.radians(0.5 * theta))
            ex, ey = e[:, 0], e[:, 1]
            en = np.sqrt(ex ** 2 + ey ** 2)[oi]
            act &= (en > 0) & (sgn * (ex[oi] * dx[pidx] + ey[oi] * dy[pidx]) >= ch * en * d[pidx])
        sel = pidx[act]
        dd = d[sel]
        s = -sgn[act]
        return (oi[act], oj[act], dd, self.reach - dd, s * dx[sel] / dd, s * dy[sel] / dd)

    def __call__(self, pos, vel, e, alive, dt):
        """Pseudo-force (N, 2) on each evacuee (docs/model.md §4); dead ones get 0."""
        n = self.n
        if not self.params.pseudo:
            return np.zeros((n, 2))
        pos = np.asarray(pos, dtype=float).reshape(-1, 2)
        vel = np.asarray(vel, dtype=float).reshape(-1, 2)
        alive = np.asarray(alive, dtype=bool).reshape(-1)
        if pos.shape[0] != n:
            raise ValueError(f"PseudoForces built for n={n} evacuees, got {pos.shape[0]}")
        if self.kernel == "compiled":
            idx = np.flatnonzero(alive)
            e = np.asarray(e, dtype=float).reshape(-1, 2)
            f = np.empty((idx.size, 2))
            self.add(idx, pos[idx], vel[idx], e[idx], alive, dt, f, True)
            out = np.zeros((n, 2))
            out[idx] = f
            return out
        p = self.params
        i, j, d, dp, nx, ny = self.pairs(pos, e, alive)
        if i.size == 0:
            self.reset()
            return np.zeros((n, 2))
        vx, vy = vel[:, 0], vel[:, 1]
        rx = vx[i] - vx[j]                        # v_rel = v_i − v_j
        ry = vy[i] - vy[j]
        vn = nx * rx + ny * ry
        fn = np.maximum(0.0, p.pseudo_kn * dp - p.pseudo_cn * vn)   # δ̇' = −vn
        tx = rx - vn * nx
        ty = ry - vn * ny
        # tangential history: match the previous call's keys
        keys = i * n + j
        xx = np.zeros(keys.size)
        xy = np.zeros(keys.size)
        if self.keys.size:
            loc = np.minimum(np.searchsorted(self.keys, keys), self.keys.size - 1)
            found = self.keys[loc] == keys
            prev = self.xi[loc[found]]
            xx[found] = prev[:, 0]
            xy[found] = prev[:, 1]
            xn = xx * nx + xy * ny                # onto the current tangent
            xx -= xn * nx
            xy -= xn * ny
        xx += tx * dt
        xy += ty * dt
        fx = fn * nx - (p.pseudo_ks * xx + p.pseudo_cs * tx)
        fy = fn * ny - (p.pseudo_ks * xy + p.pseudo_cs * ty)
        self.keys, self.xi, self.n_pairs = keys, np.column_stack([xx, xy]), keys.size
        out = np.empty((n, 2))
        out[:, 0] = np.bincount(i, weights=fx, minlength=n)
        out[:, 1] = np.bincount(i, weights=fy, minlength=n)
        return out

    def add(self, idx, xy, vel, e, alive, dt, f, first: bool) -> None:
        """The compiled pseudo-forces (kernel "compiled", docs/model.md §14), bit-identical
        to :meth:`__call__`: the force on the alive evacuees ``idx`` (M,) at ``xy``,
        ``vel``, ``e`` (M, 2) written into ``f`` (M, 2) (``first``) or added to it
        (f + force). The state's scatter, the rebuild test, the Verlet search (a cell
        list: the same pairs within reach as the k-d tree of :meth:`_build`, which stays
        for non-finite positions), the pair loop, the ξ' matching and the sums are kernels
        (evac/model/kernels_forces.py). ``keys`` and ``xi`` are then views of buffers
        the call after next overwrites."""
        K = self._k
        pos_f, vel_f, e_f, acc = self._full
        if idx.size < 2:
            self.reset()
            if first:
                f[:] = 0.0
            else:
                np.add(f, 0.0, out=f)
            return
        xy, vel, e = (np.ascontiguousarray(x, dtype=float) for x in (xy, vel, e))
        c = self._cand
        check = c is not None and self.skin > 0
        if K.pseudo_scatter(idx, xy, vel, e, pos_f, vel_f, e_f, check, alive,
                            c["ref"] if check else pos_f, c["alive"] if check else alive,
                            (0.5 * self.skin) ** 2):
            if np.isfinite(pos_f[idx]).all():     # the search as a cell list (same pairs in reach)
                oi, oj = self._cells
                m = K.verlet_candidates(pos_f, idx, self.reach + self.skin, oi, oj)
                if m > oi.size:                   # room for them all, and a margin
                    oi, oj = self._cells = (np.empty(m + m // 2, dtype=np.int64),
                                            np.empty(m + m // 2, dtype=np.int64))
                    m = K.verlet_candidates(pos_f, idx, self.reach + self.skin, oi, oj)
                c = self._cand = dict(oi=oi[:m], oj=oj[:m], ref=pos_f.copy(), alive=alive.copy())
                self.rebuilds += 1
            else:
                self._build(pos_f, idx)
                c = self._cand
        size = c["oi"].size
        (pk, px), (ck, cx) = self._hist
        if ck.size < size:                        # room for every candidate pair
            cap = max(size, 2 * ck.size)
            ck, cx = np.empty(cap, dtype=np.int64), np.empty((cap, 2))
        theta = self.params.viewing_angle
        p = self.params
        m = K.pseudo_pairs(pos_f, vel_f, e_f, alive, c["oi"], c["oj"], self.n, self.reach, theta < 360.0,
                           math.cos(math.radians(0.5 * theta)) if theta < 360.0 else 0.0,
                           p.pseudo_kn, p.pseudo_cn, p.pseudo_ks, p.pseudo_cs, float(dt),
                           pk, px, self.n_pairs, ck, cx, acc, idx, f, bool(first))
        self._hist = [(ck, cx), (pk, px)]
        self.keys, self.xi, self.n_pairs = ck[:m], cx[:m], m


def pseudo_wall_forces(pos, vel, e, boxes: Sequence[Rect | Box], params: ModelParams, alive=None):
    """Pseudo-forces (N, 2) from walls (docs/model.md §4, option pseudo_walls, default off).

    Each wall box (Rect or oriented Box) acts as a static neighbour at the point of the box
    nearest to x_i (``box.nearest``), with r_j = 0 and no pseudo-radius of its own
    (δ' = A_h − d; "gap": r + A_h − d),
    the same viewing-angle test and normal law max(0, k'_u δ' + c'_u δ̇'), δ̇' = −n·v_i.
    No tangential part (a wall has no history here). Boxes add up independently (a
    corner made of two boxes counts twice). Centres inside a box get nothing from it.
    """
    pos = np.asarray(pos, dtype=float).reshape(-1, 2)
    vel = np.asarray(vel, dtype=float).reshape(-1, 2)
    e = np.asarray(e, dtype=float).reshape(-1, 2)
    out = np.zeros_like(pos)
    if alive is None:
        alive = np.ones(pos.shape[0], dtype=bool)
    a = _wall_overlap_term(params)
    for b in boxes:
        near = b.nearest(pos)
        sep = near - pos                              # x_j − x_i
        d = np.hypot(sep[:, 0], sep[:, 1])
        dp = a - d
        ok = alive & (d > 0) & (dp > 0)
        ok[ok] = _in_view(e[ok], sep[ok], d[ok], params.viewing_angle)
        if not ok.any():
            continue
        nv = -sep[ok] / d[ok, None]
        vn = np.einsum("ij,ij->i", nv, vel[ok])
        fn = np.maximum(0.0, params.pseudo_kn * dp[ok] - params.pseudo_cn * vn)
        out[ok] += fn[:, None] * nv
    return out


# ------------------------------------------------- force terms of the behaviour layer
@dataclass
class StepState:
    """What a force term sees at a behaviour step: the alive evacuees ``idx`` (M,), their
    centres ``xy`` and velocities ``vel`` (M, 2), headings ``e`` (M, 2, unit, §5), the
    ``alive`` mask (N,), the time ``t`` and ``h``, the time the force is held for, s."""

    t: float
    idx: np.ndarray
    xy: np.ndarray
    vel: np.ndarray
    e: np.ndarray
    alive: np.ndarray
    h: float
    exit_dist: np.ndarray | None = None       # walking distance to the target exit (M,), m (§15 eq. 15.3)


class ForceTerm:
    """One term of the behavioural force on the evacuees (docs/model.md §3, §4, §11).

    ``name`` is also its part in the behaviour layer's timing (run.json
    ``hook_split_us_per_evacuee_step``); calling it with a :class:`StepState` gives the
    force (M, 2), N, on the alive evacuees. The behaviour layer adds its terms in order
    with :meth:`add`, in place. ``kernel``: "numpy" or "compiled", the implementation the
    term uses (docs/model.md §14; a term without a compiled kernel stays "numpy").
    """

    name: ClassVar[str] = ""
    kernel: str = "numpy"

    def __call__(self, s: StepState) -> np.ndarray:
        raise NotImplementedError

    def add(self, s: StepState, f: np.ndarray, first: bool) -> None:
        """Write the force into ``f`` (M, 2) (``first``) or add it (f + force), in place."""
        if first:
            f[...] = self(s)
        else:
            np.add(f, self(s), out=f)


def _kernels(kernel: str):
    """The compiled kernels' module for kernel "compiled", else None (docs/model.md §14)."""
    if kernel == "compiled":
        from . import kernels_forces
        return kernels_forces
    if kernel != "numpy":
        raise ValueError(f"kernel must be 'numpy' or 'compiled', got {kernel!r}")
    return None


class ThrustTerm(ForceTerm):
    """Thrust along the heading e (§3) by the model's thrust rule (THRUST_RULES); with
    kernel "compiled" the rule's compiled kernel (kernels_forces.THRUST_KERNELS), a rule
    without one in numpy."""

    name = "thrust"

    def __init__(self, params: ModelParams, v0, kernel: str = "numpy", walls: Sequence[Rect | Box] = ()):
        self.rule = THRUST_RULES.get(params.thrust)()
        self.v0 = np.ascontiguousarray(v0, dtype=float)
        self.mass, self.thrust_max = params.mass, params.thrust_max
        K = _kernels(kernel)
        self._k = None if K is None else K.THRUST_KERNELS.get(type(self.rule))
        if self._k is not None and np.ndim(self.mass) == 0:
            self.kernel = "compiled"
        else:
            self._k = None
        # §15: the target speed by the headway (speed_rule "free": v0 itself, untouched)
        self.speed = SPEED_RULES.get(params.speed_rule)()
        self.params = params
        self._kh = None
        # §16 eq. 16.5: the avoidance through the thrust's target velocity (avoid_relax > 0)
        self.avoid = (AvoidanceTerm(params, kernel, v0) if AVOIDANCE.get(params.avoidance).active
                      and params.avoid_relax > 0 else None)
        if self.avoid is not None:
            self.vdes = np.zeros(len(self.v0))
        if self.speed.needs_headway:
            self._kh = K                          # compiled headway kernel, or None (numpy)
            self.vdes = np.zeros(len(self.v0))    # full-size v_des (rows of the alive evacuees set)
        self._cells = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64))
        # §18: the heading steered off neighbours and walls (steering "none": e itself, untouched)
        self.steer = STEERING.get(params.steering)().active
        self.walls, self._ks, self._seen, self._rects, self._wgrid = walls, K, None, None, None
        self._near = np.empty(0, dtype=np.int64)   # steer_headway's kept neighbours
        if self.steer:
            self.vdes = np.zeros(len(self.v0))
        self.shaped = self.speed.needs_headway or self.avoid is not None or self.steer

    def _wall_table(self):
        """(K, 4) x0, x1, y0, y1 of the current walls, or None if one is not a Rect (then numpy);
        with it, the boxes by cell for the steering's wall term (kernels_forces.wall_grid), in
        ``self._wgrid``."""
        w = self.walls
        if self._seen is None or len(w) != len(self._seen) or any(a is not b for a, b in zip(w, self._seen)):
            self._seen = list(w)
            ok = all(type(b) is Rect for b in w)
            self._rects = (np.array([(b.x0, b.x1, b.y0, b.y1) for b in w], dtype=float).reshape(-1, 4)
                           if ok else None)
            self._wgrid = (None if self._rects is None
                           else self._ks.wall_grid(self._rects, float(self.params.steer_wall_sight)))
        return self._rects

    def steered(self, s, with_speed: bool = False):
        """e*_i (M, 2) of the alive evacuees (§18, :func:`steered_headings`); with ``with_speed``
        (e*, v_des), v_des by the headway along e* (§15). Compiled: one cell-visiting kernel
        (kernels_forces.steer_headway) for both."""
        p = self.params
        rects = None if self._ks is None else self._wall_table()
        if rects is None:
            es = steered_headings(s.xy, s.e, p, self.walls)
            if not with_speed:
                return es
            return es, (self.desired(s, es) if self.speed.needs_headway else self.v0[s.idx])
        xy = np.ascontiguousarray(s.xy, dtype=float)
        M = len(s.idx)
        es, vd = np.empty((M, 2)), np.empty(M)
        hw = with_speed and self.speed.needs_headway
        cell = max(p.steer_sight, p.headway_reach if hw else 0.0)
        args = (xy, np.ascontiguousarray(s.e, dtype=float), self.v0, np.asarray(s.idx, dtype=np.int64),
                cell, p.steer_sight * p.steer_sight, p.steer_side, 2.0 * p.radius, p.radius, p.steer_k,
                p.steer_range, p.steer_oncoming_range, *p.steer_headon(), p.steer_max, rects, *self._wgrid,
                p.steer_wall_k, p.steer_wall_range, p.steer_wall_sight, bool(p.steer_wall_slide), hw,
                p.headway_reach * p.headway_reach, _cos_half(p.headway_angle), p.headway_heading < 180.0,
                math.cos(math.radians(p.headway_heading)), p.headway_length,
                self.time_gaps(s) if hw else np.empty(0), es, vd)
        m = self._ks.steer_headway(*args, self._near)
        if m > self._near.size:                   # the kept neighbours' buffer, grown when short
            self._near = np.empty(m + m // 2, dtype=np.int64)
            self._ks.steer_headway(*args, self._near)
        if not with_speed:
            return es
        return es, (vd if hw else self.v0[s.idx])

    def time_gaps(self, s) -> np.ndarray:
        """T_i (M,) of §15 eq. 15.3: T, or with headway_exit_time T_e > 0
        T_e + (T − T_e) min(1, d_i/R_e), d_i the walking distance to the exit (s.exit_dist)."""
        p = self.params
        M = len(s.idx)
        if p.headway_exit_time <= 0:
            return np.full(M, p.headway_time)
        if s.exit_dist is None:
            raise ValueError("headway_exit_time > 0 needs the exit distances (StepState.exit_dist)")
        f = np.minimum(1.0, np.asarray(s.exit_dist, dtype=float) / p.headway_exit_reach)
        return p.headway_exit_time + (p.headway_time - p.headway_exit_time) * f

    def desired(self, s, e=None) -> np.ndarray:
        """v_des (M,) of the alive evacuees (§15) with the cone about e (default s.e); "free": v0."""
        p = self.params
        e = s.e if e is None else e
        if self._kh is None:
            hw = headway_distances(s.xy, e, p.headway_reach, p.headway_angle, p.headway_heading)
            return self.speed.speed(self.v0[s.idx], hw, p.headway_length, self.time_gaps(s))
        xy = np.ascontiguousarray(s.xy, dtype=float)
        self._cells, m = _candidates(self._kh, xy, p.headway_reach, self._cells)
        oi, oj = self._cells
        out = np.empty(len(s.idx))
        self._kh.headway_speeds(xy, np.ascontiguousarray(e, dtype=float), self.v0,
                                np.asarray(s.idx, dtype=np.int64), oi, oj, m, p.headway_reach * p.headway_reach,
                                _cos_half(p.headway_angle), p.headway_heading < 180.0,
                                math.cos(math.radians(p.headway_heading)), p.headway_length, self.time_gaps(s), out)
        return out

    def target(self, s):
        """(v, e) the thrust drives toward: v_des (§15) along e, or with avoid_relax > 0 the
        speed and direction of v_des e + ξ F_av/m (§16 eq. 16.5)."""
        if self.steer:
            v, e = self.steered(s, True)[::-1]
        else:
            e = s.e
            v = self.desired(s) if self.speed.needs_headway else self.v0[s.idx]
        if self.avoid is None:
            return v, e
        fa = np.empty((len(s.idx), 2))
        self.avoid.add(s, fa, True)
        k = self.params.avoid_relax / self.params.mass
        tx = v * e[:, 0] + k * fa[:, 0]
        ty = v * e[:, 1] + k * fa[:, 1]
        sp = np.hypot(tx, ty)
        inv = np.where(sp > 0, 1.0 / np.where(sp > 0, sp, 1.0), 0.0)
        return sp, np.column_stack([tx * inv, ty * inv])

    def __call__(self, s):
        if self.shaped:
            v, e = self.target(s)
            return self.rule.force(s.vel, e, v, self.mass, self.thrust_max, s.h)
        return self.rule.force(s.vel, s.e, self.v0[s.idx], self.mass, self.thrust_max, s.h)

    def add(self, s, f, first):
        if self._k is None:
            return super().add(s, f, first)
        v0, e = self.v0, s.e
        if self.shaped:
            v0 = self.vdes
            v0[s.idx], e = self.target(s)
        m_dt = float(self.mass) / s.h             # the rule's m / dt, the same division
        self._k(np.ascontiguousarray(s.vel, dtype=float), np.ascontiguousarray(e, dtype=float),
                v0, np.asarray(s.idx, dtype=np.int64), m_dt, float(self.thrust_max), f, bool(first))


def _cos_half(theta: float) -> float:
    """cos(θ/2) of a full view angle θ in degrees (-1 for 360°: everything is in view)."""
    return math.cos(math.radians(0.5 * theta)) if theta < 360.0 else -2.0


def neighbour_pairs(xy, r: float):
    """Ordered pairs (i, j), i ≠ j, of rows of ``xy`` (M, 2) with |x_j − x_i|² < r², sorted by
    i*M + j (the order the compiled kernels' cell list gives, kernels_forces.verlet_candidates)."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    M = xy.shape[0]
    if M < 2:
        z = np.empty(0, dtype=np.int64)
        return z, z
    pr = cKDTree(xy, balanced_tree=False, compact_nodes=False).query_pairs(
        r=r * (1.0 + 1e-9), output_type="ndarray").astype(np.int64)
    i = np.concatenate([pr[:, 0], pr[:, 1]])
    j = np.concatenate([pr[:, 1], pr[:, 0]])
    dx = xy[j, 0] - xy[i, 0]
    dy = xy[j, 1] - xy[i, 1]
    keep = dx * dx + dy * dy < r * r
    i, j = i[keep], j[keep]
    order = np.argsort(i * M + j, kind="stable")
    return i[order], j[order]


def _candidates(K, xy, r, cells):
    """The compiled cell-list search (kernels_forces.verlet_candidates) of all ordered pairs of
    rows of ``xy`` within r, into the buffers ``cells`` (grown when short): (buffers, count)."""
    oi, oj = cells
    idx = np.arange(xy.shape[0], dtype=np.int64)
    if idx.size < 2:
        return cells, 0
    m = K.verlet_candidates(xy, idx, r, oi, oj)
    if m > oi.size:
        oi, oj = np.empty(m + m // 2, dtype=np.int64), np.empty(m + m // 2, dtype=np.int64)
        m = K.verlet_candidates(xy, idx, r, oi, oj)
    return (oi, oj), m


def headway_distances(xy, e, reach: float, angle: float, heading: float = 180.0) -> np.ndarray:
    """Headway s (M,) of docs/model.md §15 eq. 15.2: the centre distance to the nearest other
    evacuee within ``reach`` whose centre lies within ``angle``/2 of the heading e_i
    (e_i·(x_j − x_i) >= cos(angle/2) |e_i| d; an e_i = 0 sees nothing) and, with ``heading``
    < 180°, whose own heading is within ``heading`` of e_i (e_i·e_j > cos(heading) |e_i| |e_j|);
    inf if none."""
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    e = np.asarray(e, dtype=float).reshape(-1, 2)
    out = np.full(xy.shape[0], np.inf)
    i, j = neighbour_pairs(xy, reach)
    if i.size == 0:
        return out
    sx = xy[j, 0] - xy[i, 0]
    sy = xy[j, 1] - xy[i, 1]
    d = np.sqrt(sx * sx + sy * sy)
    ex, ey = e[i, 0], e[i, 1]
    en = np.sqrt(ex * ex + ey * ey)
    ok = (en > 0) & (ex * sx + ey * sy >= _cos_half(angle) * en * d) & (d > 0)
    if heading < 180.0:
        fx, fy = e[j, 0], e[j, 1]
        ok &= ex * fx + ey * fy > math.cos(math.radians(heading)) * en * np.sqrt(fx * fx + fy * fy)
    np.minimum.at(out, i[ok], d[ok])
    return out


STEER_SCALE = 2.0 ** 40     # §18: the fixed point of the sideways sum (kernels_forces.STEER_SCALE)


def _exp(x: np.ndarray) -> np.ndarray:
    """exp by libm element by element (math.exp, as the compiled kernel's), not numpy's own."""
    return np.fromiter(map(math.exp, x.tolist()), dtype=float, count=x.size)


def steered_headings(xy, e, params: ModelParams, walls: Sequence[Rect | Box] = ()) -> np.ndarray:
    """Steered headings e*_i (M, 2) of steering "lateral" (docs/model.md §18, eq. 18.1-18.3).

    For each ordered pair (i, j), s = x_j − x_i, d = |s| < ``steer_sight``, a = e_i·s > 0 (j
    ahead): y = e_i^⊥·s (e^⊥ = (−e_y, e_x), > 0: j on i's left), plus b = ``steer_side`` when
    j comes the other way (e_i·e_j < 0); σ = +1 if y >= 0 else −1;
    L_i = −Σ_j σ k (a/d) exp((2r − d)/D)  (k ``steer_k``, D ``steer_range``, for those coming the
    other way ``steer_oncoming_range``, for those head-on ``steer_headon_range`` when set; each term
    rounded to a multiple of 2^-40 and summed as integers, so exactly in any order), then clipped to
    ±``steer_max``.
    Each wall box within ``steer_wall_sight`` (nearest point q, g = x_i − q, d_w = |g| > 0), in
    order: W_i += k_w exp((r − d_w)/D_w) g/d_w. e*_i = u/|u|, u = e_i + L_i e_i^⊥ + W_i
    (e*_i = e_i when e_i = 0 or u = 0). With ``steer_wall_slide`` (eq. 18.4) no W: u = e_i + L_i e_i^⊥,
    then per box, in order, with n = g/d_w and u·n < 0: u −= min(1, k_w exp((r − d_w)/D_w)) (u·n) n."""
    p = params
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    e = np.asarray(e, dtype=float).reshape(-1, 2)
    M = xy.shape[0]
    lat = np.zeros(M)
    i, j = neighbour_pairs(xy, p.steer_sight)
    if i.size:
        sx = xy[j, 0] - xy[i, 0]
        sy = xy[j, 1] - xy[i, 1]
        ex, ey = e[i, 0], e[i, 1]
        a = ex * sx + ey * sy
        d = np.sqrt(sx * sx + sy * sy)
        ok = (a > 0) & (d > 0)
        i, j, sx, sy, ex, ey, a, d = (x[ok] for x in (i, j, sx, sy, ex, ey, a, d))
        y = -ey * sx + ex * sy
        dot = ex * e[j, 0] + ey * e[j, 1]
        onc = dot < 0
        y = np.where(onc, y + p.steer_side, y)
        sg = np.where(y >= 0, 1.0, -1.0)
        dh, ch = p.steer_headon()
        rng = np.where(onc, np.where(dot < ch, dh, p.steer_oncoming_range), p.steer_range)
        w = p.steer_k * (a / d) * _exp((2.0 * p.radius - d) / rng)
        q = np.floor(-sg * w * STEER_SCALE + 0.5).astype(np.int64)     # fixed point: exact in any order
        acc = np.zeros(M, dtype=np.int64)
        np.add.at(acc, i, q)
        lat = np.clip(acc / STEER_SCALE, -p.steer_max, p.steer_max)
    wx = np.zeros(M)
    wy = np.zeros(M)
    ux = e[:, 0] + lat * -e[:, 1]
    uy = e[:, 1] + lat * e[:, 0]
    for b in walls:
        g = xy - b.nearest(xy)
        dw = np.hypot(g[:, 0], g[:, 1])
        ok = (dw > 0) & (dw < p.steer_wall_sight)
        if ok.any():
            ww = p.steer_wall_k * _exp((p.radius - dw[ok]) / p.steer_wall_range)
            if p.steer_wall_slide:   # eq. 18.4: the heading's part into the wall removed, nothing added
                nx, ny = g[ok, 0] / dw[ok], g[ok, 1] / dw[ok]
                cu = ux[ok] * nx + uy[ok] * ny
                fw = np.where(cu < 0, np.minimum(ww, 1.0) * cu, 0.0)
                ux[ok] = ux[ok] - fw * nx
                uy[ok] = uy[ok] - fw * ny
                continue
            wx[ok] += ww * g[ok, 0] / dw[ok]
            wy[ok] += ww * g[ok, 1] / dw[ok]
    if not p.steer_wall_slide:
        ux = e[:, 0] + lat * -e[:, 1] + wx
        uy = e[:, 1] + lat * e[:, 0] + wy
    n = np.hypot(ux, uy)
    keep = ((e[:, 0] == 0) & (e[:, 1] == 0)) | (n == 0)
    nn = np.where(keep, 1.0, n)
    return np.where(keep[:, None], e, np.column_stack([ux / nn, uy / nn]))


def _own_velocity(vel, e, v0, p):
    """The velocity of i in τ (§16): its velocity, or with avoid_desired v0_i e_i."""
    if not p.avoid_desired:
        return vel
    if v0 is None:
        raise ValueError("avoid_desired needs the free speeds v0")
    return np.ascontiguousarray(np.asarray(v0, dtype=float)[:, None] * e)


def avoidance_forces(xy, vel, e, params: ModelParams, v0=None) -> np.ndarray:
    """Time-to-collision avoidance force (M, 2), N, on each evacuee (docs/model.md §16, eq. 16.1-16.3;
    Karamouzas, Skinner and Guy 2014). For each ordered pair (i, j) within ``avoid_sight``
    (and ``avoid_view``), w = x_j − x_i + b e_i^⊥ (b = ``avoid_side``, e^⊥ = (−e_y, e_x): j seen
    shifted to i's left), v = v_i − v_j, R = 2r, a = v·v, β = w·v, c = w·w − R²,
    D = β² − a c. If c > 0, D > 0, a > 0 and τ = (β − √D)/a > 0:

        F_ij = −m k e^(−τ/τ0) (v − (β v − a w)/√D) (2/τ + 1/τ0) / (a τ²)

    summed over j in index order, then capped at ``avoid_force_max``. Overlapping pairs
    (c <= 0) are left to the contact law. ``avoid_desired``: v = v0_i e_i − v_j (``v0`` (M,)
    the free speeds of the rows)."""
    p = params
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    vel = np.asarray(vel, dtype=float).reshape(-1, 2)
    e = np.asarray(e, dtype=float).reshape(-1, 2)
    M = xy.shape[0]
    out = np.zeros((M, 2))
    i, j = neighbour_pairs(xy, p.avoid_sight)
    if i.size == 0:
        return out
    ex, ey = e[i, 0], e[i, 1]
    sx = xy[j, 0] - xy[i, 0]
    sy = xy[j, 1] - xy[i, 1]
    if p.avoid_view < 360.0:
        d = np.sqrt(sx * sx + sy * sy)
        en = np.sqrt(ex * ex + ey * ey)
        seen = (en > 0) & (ex * sx + ey * sy >= _cos_half(p.avoid_view) * en * d)
        i, j, ex, ey, sx, sy = i[seen], j[seen], ex[seen], ey[seen], sx[seen], sy[seen]
    b = p.avoid_side
    wx = sx - b * ey
    wy = sy + b * ex
    own = _own_velocity(vel, e, v0, p)
    vx = own[i, 0] - vel[j, 0]
    vy = own[i, 1] - vel[j, 1]
    R = 2.0 * p.radius
    a = vx * vx + vy * vy
    beta = wx * vx + wy * vy
    c = wx * wx + wy * wy - R * R
    disc = beta * beta - a * c
    ok = (c > 0) & (disc > 0) & (a > 0)
    sd = np.sqrt(np.where(ok, disc, 1.0))
    tau = np.where(ok, (beta - sd) / np.where(ok, a, 1.0), 0.0)
    ok &= tau > 0
    i, j, vx, vy, wx, wy, a, beta, sd, tau = (x[ok] for x in (i, j, vx, vy, wx, wy, a, beta, sd, tau))
    mk = p.mass * p.avoid_k
    coef = -mk * _exp(-tau / p.avoid_tau0) * (2.0 / tau + 1.0 / p.avoid_tau0) / (a * (tau * tau))
    fx = coef * (vx - (beta * vx - a * wx) / sd)
    fy = coef * (vy - (beta * vy - a * wy) / sd)
    if AVOIDANCE.get(p.avoidance).lateral:        # eq. 16.4: turned to i's side, |F_ij| kept
        px, py = -e[i, 1], e[i, 0]
        mag = np.hypot(fx, fy)
        sg = np.where(fx * px + fy * py > 0, 1.0, -1.0)
        fx = sg * mag * px
        fy = sg * mag * py
    out[:, 0] = np.bincount(i, weights=fx, minlength=M)
    out[:, 1] = np.bincount(i, weights=fy, minlength=M)
    fm = np.hypot(out[:, 0], out[:, 1])
    big = fm > p.avoid_force_max
    if big.any():
        sc = p.avoid_force_max / fm[big]
        out[big, 0] *= sc
        out[big, 1] *= sc
    return out


class AvoidanceTerm(ForceTerm):
    """The anticipatory avoidance force (§16, :func:`avoidance_forces`); with kernel
    "compiled" its kernel (kernels_forces.avoidance_ttc), bit-identical."""

    name = "avoidance"

    def __init__(self, params: ModelParams, kernel: str = "numpy", v0=None):
        AVOIDANCE.get(params.avoidance)
        self.params = params
        self.v0 = None if v0 is None else np.ascontiguousarray(v0, dtype=float)
        self._k = _kernels(kernel)
        self.kernel = "numpy" if self._k is None else "compiled"
        self._cells = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64))

    def __call__(self, s):
        if self._k is None:
            return avoidance_forces(s.xy, s.vel, s.e, self.params, self._v0(s))
        f = np.empty((len(s.idx), 2))
        self.add(s, f, True)
        return f

    def _v0(self, s):
        return None if self.v0 is None else self.v0[s.idx]

    def add(self, s, f, first):
        if self._k is None:
            return super().add(s, f, first)
        p = self.params
        xy = np.ascontiguousarray(s.xy, dtype=float)
        self._cells, m = _candidates(self._k, xy, p.avoid_sight, self._cells)
        oi, oj = self._cells
        e = np.ascontiguousarray(s.e, dtype=float)
        vel = np.ascontiguousarray(s.vel, dtype=float)
        self._k.avoidance_ttc(xy, vel, np.ascontiguousarray(_own_velocity(vel, e, self._v0(s), p)), e,
                              oi, oj, m, p.avoid_sight * p.avoid_sight, p.avoid_view < 360.0, _cos_half(p.avoid_view),
                              p.avoid_side, 2.0 * p.radius, p.mass * p.avoid_k, p.avoid_tau0, p.avoid_force_max,
                              AVOIDANCE.get(p.avoidance).lateral, f, bool(first))


class PseudoTerm(ForceTerm):
    """Pseudo-forces between evacuees (§4, :class:`PseudoForces`); with kernel
    "compiled" its compiled :meth:`PseudoForces.add`."""

    name = "pseudo-forces"

    def __init__(self, params: ModelParams, n: int, kernel: str = "numpy"):
        self.forces = PseudoForces(params, n, kernel)
        self.kernel = self.forces.kernel
        # full-size arrays; the rows of those who got out keep stale values, which the
        # pseudo-forces never read (they take pairs of alive evacuees only)
        self.pos, self.vel, self.e = np.zeros((n, 2)), np.zeros((n, 2)), np.zeros((n, 2))

    def __call__(self, s):
        if self.kernel == "compiled":
            f = np.empty((len(s.idx), 2))
            self.add(s, f, True)
            return f
        self.pos[s.idx] = s.xy
        self.vel[s.idx] = s.vel
        self.e[s.idx] = s.e
        return self.forces(self.pos, self.vel, self.e, s.alive, s.h)[s.idx]

    def add(self, s, f, first):
        if self.kernel != "compiled":
            return super().add(s, f, first)
        self.forces.add(np.asarray(s.idx, dtype=np.int64), s.xy, s.vel, s.e, s.alive, s.h, f, first)


class WallPseudoTerm(ForceTerm):
    """Pseudo-forces from walls (§4, option pseudo_walls, :func:`pseudo_wall_forces`); with
    kernel "compiled" a kernel for axis-aligned walls (Rect); a wall list with an oriented
    Box is done in numpy (``kernel`` then says "numpy")."""

    name = "wall pseudo-forces"

    def __init__(self, params: ModelParams, walls: Sequence[Rect | Box], kernel: str = "numpy"):
        self.params, self.walls = params, walls
        self._k = _kernels(kernel)
        self._seen: list = []                 # the walls of the last call and their (K, 4) table
        self._rects = np.empty((0, 4))
        if self._k is not None:
            self.kernel = "compiled" if self._table() is not None else "numpy"

    def _table(self):
        """(K, 4) x0, x1, y0, y1 of the current walls (the list may change during a run,
        §12), or None if one is not a Rect."""
        w = self.walls
        if len(w) != len(self._seen) or any(a is not b for a, b in zip(w, self._seen)):
            self._seen = list(w)
            ok = all(type(b) is Rect for b in w)
            self._rects = (np.array([(b.x0, b.x1, b.y0, b.y1) for b in w], dtype=float).reshape(-1, 4)
                           if ok else None)
        return self._rects

    def __call__(self, s):
        return pseudo_wall_forces(s.xy, s.vel, s.e, self.walls, self.params)

    def add(self, s, f, first):
        rects = None if self._k is None else self._table()
        if rects is None:
            if self._k is not None:
                self.kernel = "numpy"
            return super().add(s, f, first)
        p = self.params
        theta = p.viewing_angle
        self._k.wall_pseudo_rects(
            np.ascontiguousarray(s.xy, dtype=float), np.ascontiguousarray(s.vel, dtype=float),
            np.ascontiguousarray(s.e, dtype=float), rects, _wall_overlap_term(p), theta < 360.0,
            math.cos(math.radians(0.5 * theta)) if theta < 360.0 else 0.0, p.pseudo_kn, p.pseudo_cn,
            f, bool(first))


def force_terms(params: ModelParams, v0, walls: Sequence[Rect | Box], kernel: str = "numpy") -> list[ForceTerm]:
    """The force terms of a run, in the order they are added: thrust, then (unless
    ``pseudo`` is off) the pseudo-forces and (with ``pseudo_walls``) those from walls;
    ``kernel`` "compiled" gives the terms that have one their compiled kernels (§14)."""
    terms: list[ForceTerm] = [ThrustTerm(params, v0, kernel, walls)]
    if params.pseudo:
        terms.append(PseudoTerm(params, len(v0), kernel))
        if params.pseudo_walls:
            terms.append(WallPseudoTerm(params, walls, kernel))
    if AVOIDANCE.get(params.avoidance).active and params.avoid_relax == 0:   # §16, after the paper's terms
        terms.append(AvoidanceTerm(params, kernel, v0))
    return terms


# ------------------------------------------------- §2 reference of YADE's contact law
def contact_coefficients(params: ModelParams) -> dict:
    """kn, cn, ks, cs, mu of the pair (docs/model.md §2) as keyword arguments."""
    return dict(kn=params.kn, cn=params.cn, ks=params.ks, cs=params.cs,
                mu=params.friction_coefficient)


def _viscel_step(delta, n, vrel, fs, n_old, *, kn, cn, ks, cs, mu, dt):
    """One step of Law2_ScGeom_ViscElPhys_Basic in the plane (docs/yade_notes.md "Contact law").

    delta: penetration depth; n: unit normal from body 1 to body 2; vrel = v1 − v2;
    fs, n_old: elastic shear force and normal of the previous step (n_old None: no
    contact then). delta < 0: no contact (force 0, history deleted). The first step of
    a contact starts from Fs = 0 without rotation; else Fs_prev is rotated as
    ScGeom::rotate does, Fs −= Fs × (n_old × n_new) (in 2D: Fs + s·perp(Fs) with
    s = n_old × n_new), then Fs += ks dt vs; Fn = max(0, kn δ + cn vn) n, vn = n·vrel;
    if |Fs|² > mu²|Fn|², Fs is scaled to the limit and the viscous shear dropped, else
    cs vs is added. Returns (force on body 2, Fn, Fs, n or None, sliding).
    """
    zero = np.zeros(2)
    if not delta >= 0.0:
        return zero, zero, zero, None, False
    n = np.asarray(n, dtype=float)
    if n_old is None:
        fs = zero
    else:
        s = n_old[0] * n[1] - n_old[1] * n[0]
        fs = np.array([fs[0] - s * fs[1], fs[1] + s * fs[0]])
    v = np.asarray(vrel, dtype=float)
    vn = float(n @ v)
    vs = v - vn * n
    fs = fs + ks * dt * vs
    fn_mag = kn * delta + cn * vn
    fn = fn_mag * n if fn_mag >= 0.0 else zero
    max_fs2 = float(fn @ fn) * mu ** 2
    fs2 = float(fs @ fs)
    if fs2 > max_fs2:
        fs = fs * (math.sqrt(max_fs2) / math.sqrt(fs2))
        return fn + fs, fn, fs, n, True
    return fn + fs + cs * vs, fn, fs, n, False


def _viscel_sequence(delta, normal, vrel, **law):
    """_viscel_step over K steps with the history carried: (force, fn, fs, sliding)."""
    K = len(delta)
    force, fn_out, fs_out = np.zeros((K, 2)), np.zeros((K, 2)), np.zeros((K, 2))
    sliding = np.zeros(K, dtype=bool)
    fs, n_old = np.zeros(2), None
    for k in range(K):
        force[k], fn_out[k], fs, n_old, sliding[k] = _viscel_step(
            delta[k], normal[k], vrel[k], fs, n_old, **law)
        fs_out[k] = fs
    return force, fn_out, fs_out, sliding


def contact_force_reference(x1, x2, v1, v2, r1, r2, *, kn, cn, ks, cs, mu, dt):
    """Forces of YADE's Law2_ScGeom_ViscElPhys_Basic on two discs over K steps (docs/model.md §2).

    x1, x2 (K, 2): positions at step k; v1, v2 (K, 2): velocities YADE holds when it
    computes the forces of step k (the half-step ones); r1, r2 radii; kn, cn, ks, cs the
    pair values; mu = tan(frictionAngle); dt the time step. δ = r1 + r2 − d,
    n = (x2 − x1)/d, vn = n·(v1 − v2) > 0 approaching. No rotations (blocked DOFs).

    Returns a dict of arrays: ``f1``, ``f2`` (K, 2) force on each disc (f1 = −f2),
    ``fn`` (K, 2) normal force on disc 2, ``fs`` (K, 2) elastic shear force (as
    ``i.phys.shearForce``), ``delta`` (K,), ``sliding`` (K,) bool (Coulomb limit hit).
    """
    x1, x2, v1, v2 = (np.asarray(a, dtype=float).reshape(-1, 2) for a in (x1, x2, v1, v2))
    sep = x2 - x1
    d = np.hypot(sep[:, 0], sep[:, 1])
    delta = r1 + r2 - d
    normal = sep / np.where(d > 0, d, 1.0)[:, None]
    f, fn, fs, sl = _viscel_sequence(delta, normal, v1 - v2, kn=kn, cn=cn, ks=ks, cs=cs,
                                     mu=mu, dt=dt)
    return dict(f1=-f, f2=f, fn=fn, fs=fs, delta=delta, sliding=sl)


def wall_contact_force_reference(x, v, r, box: Rect | Box, *, kn, cn, ks, cs, mu, dt):
    """Force of YADE's contact law on a disc against a static wall box over K steps.

    The wall is body 1 (velocity 0), the disc body 2: n = (x − p)/|x − p| with p the
    point of ``box`` (a Rect or an oriented Box) nearest to the centre x (which must lie
    outside the box),
    δ = r − |x − p|. Returns the dict of :func:`contact_force_reference` with
    ``f`` (K, 2) the force on the disc (instead of f1/f2).
    """
    x = np.asarray(x, dtype=float).reshape(-1, 2)
    v = np.asarray(v, dtype=float).reshape(-1, 2)
    p = box.nearest(x)
    sep = x - p
    dist = np.hypot(sep[:, 0], sep[:, 1])
    if np.any(dist <= 0):
        raise ValueError("wall_contact_force_reference: disc centre inside the wall box")
    delta = r - dist
    normal = sep / dist[:, None]
    f, fn, fs, sl = _viscel_sequence(delta, normal, -v, kn=kn, cn=cn, ks=ks, cs=cs,
                                     mu=mu, dt=dt)
    return dict(f=f, fn=fn, fs=fs, delta=delta, sliding=sl)


def integrate_pair_reference(x1, x2, v1, v2, r1, r2, m1, m2, n_steps, *, kn, cn, ks, cs,
                             mu, dt):
    """Two free discs under the contact law alone, YADE's leapfrog (v += F/m dt; x += v dt).

    ``v1``, ``v2`` are the initial (half-step) velocities. Returns dict with ``x1``,
    ``x2``, ``v1``, ``v2`` (n_steps+1, 2) states before each step and ``f1``, ``f2``
    (n_steps, 2) the forces of each step (the velocities are those the step's force was
    computed from).
    """
    X1 = np.zeros((n_steps + 1, 2))
    X2, V1, V2 = np.zeros_like(X1), np.zeros_like(X1), np.zeros_like(X1)
    X1[0], X2[0], V1[0], V2[0] = x1, x2, v1, v2
    F1 = np.zeros((n_steps, 2))
    F2 = np.zeros_like(F1)
    fs, n_old = np.zeros(2), None
    law = dict(kn=kn, cn=cn, ks=ks, cs=cs, mu=mu, dt=dt)
    for k in range(n_steps):
        sep = X2[k] - X1[k]
        d = float(np.hypot(*sep))
        n = sep / d if d > 0 else np.zeros(2)
        delta = r1 + r2 - d if d > 0 else -1.0
        f, _, fs, n_old, _ = _viscel_step(delta, n, V1[k] - V2[k], fs, n_old, **law)
        F1[k], F2[k] = -f, f
        V1[k + 1] = V1[k] + F1[k] / m1 * dt
        V2[k + 1] = V2[k] + F2[k] / m2 * dt
        X1[k + 1] = X1[k] + V1[k + 1] * dt
        X2[k + 1] = X2[k] + V2[k + 1] * dt
    return dict(x1=X1, x2=X2, v1=V1, v2=V2, f1=F1, f2=F2)
