"""Crowd forces from the DEM contacts (docs/crowd_forces.md): the samples of contacts.csv and run.json's
``crowd_forces`` summary. Pure numpy; the loads come from the engine
(``World.contact_loads``, the normal contact forces of docs/model.md §2).

Definitions (stated once, used by the summary):

- ``f_contact`` of an evacuee: the sum of the magnitudes |F_n| of the normal contact forces
  on it (evacuees and wall bodies), N; ``f_wall`` the part from wall bodies (walls, closed
  exits' boxes, blocks); ``n_contacts`` its real contacts; ``overlap_max`` its deepest δ, m.
- Evacuee-seconds above F: (number of samples with f_contact > F) × the sampling interval.
- Wall force per metre of wall: for one wall box at one sample, the largest sum of |F_n| of
  the evacuee contacts on it whose contact points lie within a 1 m window along the box's
  long side, divided by 1 m (N/m; a box shorter than 1 m counts its whole load over 1 m).
  Its place is the force-weighted mean of those contact points.
- Crowd pressure (Helbing, Johansson and Al-Abideen 2007): on a grid of points 0.5 m apart
  over the scene's bounds, the local density ρ(r, t) = Σ_j exp(−|r_j − r|²/R²)/(πR²) and
  the local velocity V(r, t) = Σ_j v_j w_j / Σ_j w_j (same weights, R = 0.7 m, neighbours
  within 3R); P(r, t) = ρ(r, t) Var_t(V(r)), the variance of V at r over the samples of
  the last PRESSURE_WINDOW_S seconds (at least 2), taken only at points whose density
  stayed at or above RHO_MIN over that window (so a crowd's front arriving is no
  variance). Unit 1/s². ``peak_pressure`` is null without such a point.
- Congestion (IMO MSC.1/Circ.1533: a local density above 4 persons/m² for more than 10 %
  of the assembly time is significant congestion): at every point of the pressure's
  grid, the share of the samples at which its local density ρ (above) exceeds
  CONGESTED_DENSITY; ``congestion`` gives the largest share, its place, and the area of the
  points whose share exceeds CONGESTED_SHARE (grid points × 0.25 m²). The samples run until
  the last evacuee is out, so a share of the samples is a share of the evacuation time.
"""
from __future__ import annotations

import numpy as np

THRESHOLDS_N = (600.0, 1100.0)   # N: evacuee-seconds above these forces
WINDOW_M = 1.0                   # m: window along a wall for the force per metre
PRESSURE_R = 0.7                 # m: Gaussian radius of the local density and velocity
PRESSURE_GRID = 0.5              # m: spacing of the points where the pressure is evaluated
PRESSURE_WINDOW_S = 1.0          # s: time window of the velocity variance
RHO_MIN = 1.0                    # 1/m²: least density kept over the window at a point
CONGESTED_DENSITY = 4.0          # 1/m²: IMO MSC.1/Circ.1533's congestion density
CONGESTED_SHARE = 0.10           # ... held for more than this share of the evacuation time


def wall_window_peak(wall_id, wall_s, wall_fn, wall_x, wall_y, window: float = WINDOW_M):
    """The largest force per metre on one wall box (see the module's definition) among the
    given evacuee-wall contacts: (N/m, wall body id, x, y), or None without contacts."""
    wall_id, wall_s, wall_fn = np.asarray(wall_id), np.asarray(wall_s, float), np.asarray(wall_fn, float)
    wall_x, wall_y = np.asarray(wall_x, float), np.asarray(wall_y, float)
    best = None
    for b in np.unique(wall_id).tolist():
        m = np.flatnonzero(wall_id == b)
        order = m[np.argsort(wall_s[m], kind="stable")]
        s, f = wall_s[order], wall_fn[order]
        cs = np.concatenate(([0.0], np.cumsum(f)))
        end = np.searchsorted(s, s + window * (1.0 + 1e-12), side="right")  # window [s_i, s_i + 1 m]
        sums = cs[end] - cs[np.arange(len(s))]
        i = int(np.argmax(sums))
        load = float(sums[i])
        if best is None or load / window > best[0]:
            sel = order[i:end[i]]
            w = wall_fn[sel]
            tot = float(w.sum())
            x = float((wall_x[sel] * w).sum() / tot) if tot > 0 else float(wall_x[sel].mean())
            y = float((wall_y[sel] * w).sum() / tot) if tot > 0 else float(wall_y[sel].mean())
            best = (load / window, int(b), x, y)
    return best


def windowed_pressure(rhos: np.ndarray, Vs: np.ndarray, rho_min: float = RHO_MIN):
    """Helbing's P = ρ Var_t(V) at grid points from the W samples of one window (see the
    module's docstring): ``rhos`` (W, G) the local densities, ``Vs`` (W, G, 2) the local
    velocities, the last sample last. Returns P (G,), 1/s² (0 where ρ dropped below
    ``rho_min`` in the window), and Var_t(V) (G,), m²/s²."""
    var = ((Vs - Vs.mean(axis=0)) ** 2).sum(axis=2).mean(axis=0)
    P = np.where((rhos >= rho_min).all(axis=0), rhos[-1] * var, 0.0)
    return P, var


class CrowdPressure:
    """Helbing's crowd pressure on a fixed grid (see the module's docstring): ``add`` one
    sample (positions and velocities of those inside); ``best`` the largest P seen, with
    its place and time; ``last`` the fields (P, ρ, Var) of the last sample once a window
    is full (postprocess/crowd_fields.py reads the whole field)."""

    def __init__(self, bounds, every_s: float, radius: float = PRESSURE_R,
                 spacing: float = PRESSURE_GRID, window_s: float = PRESSURE_WINDOW_S,
                 rho_min: float = RHO_MIN):
        x0, x1, y0, y1 = bounds
        gx = np.arange(x0 + 0.5 * spacing, x1, spacing)
        gy = np.arange(y0 + 0.5 * spacing, y1, spacing)
        X, Y = np.meshgrid(gx, gy)
        self.grid = np.column_stack((X.ravel(), Y.ravel()))
        self.radius, self.rho_min = float(radius), float(rho_min)
        self.window = max(2, int(round(window_s / every_s)))
        self._recent: list[tuple[np.ndarray, np.ndarray]] = []   # (rho, V) of the last samples
        self.best: dict | None = None
        self.last: tuple | None = None   # (P, ρ, Var) at the grid after the last full window
        self.dense = np.zeros(len(self.grid), dtype=np.int64)   # samples with ρ > CONGESTED_DENSITY
        self.samples = 0
        self.spacing = float(spacing)

    def congestion(self) -> dict:
        """run.json ``crowd_forces.congestion`` (module docstring; IMO MSC.1/Circ.1533)."""
        out = {"density_per_m2": CONGESTED_DENSITY, "share_limit": CONGESTED_SHARE, "samples": int(self.samples),
               "max_share": 0.0, "x": None, "y": None, "area_m2_over_limit": 0.0}
        if self.samples and len(self.grid):
            share = self.dense / self.samples
            i = int(np.argmax(share))
            out.update(max_share=float(share[i]), x=float(self.grid[i, 0]), y=float(self.grid[i, 1]),
                       area_m2_over_limit=float(np.count_nonzero(share > CONGESTED_SHARE) * self.spacing ** 2))
        return out

    def fields(self, xy: np.ndarray, vel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """ρ (G,), 1/m², and V (G, 2), m/s, at the grid points (V = 0 where nobody is near)."""
        from scipy.spatial import cKDTree
        g = len(self.grid)
        rho, V = np.zeros(g), np.zeros((g, 2))
        if len(xy) == 0 or g == 0:
            return rho, V
        R = self.radius
        d = cKDTree(self.grid).sparse_distance_matrix(cKDTree(xy), 3.0 * R, output_type="coo_matrix")
        w = np.exp(-(d.data / R) ** 2)
        sw = np.bincount(d.row, w, minlength=g)
        rho = sw / (np.pi * R * R)
        for k in range(2):
            num = np.bincount(d.row, w * vel[d.col, k], minlength=g)
            V[:, k] = np.divide(num, sw, out=np.zeros(g), where=sw > 0)
        return rho, V

    def add(self, t: float, xy: np.ndarray, vel: np.ndarray) -> None:
        rho, V = self.fields(np.asarray(xy, float).reshape(-1, 2), np.asarray(vel, float).reshape(-1, 2))
        self.dense += rho > CONGESTED_DENSITY
        self.samples += 1
        self._recent.append((rho, V))
        del self._recent[:-self.window]
        if len(self._recent) < self.window:
            return
        rhos = np.array([r for r, _ in self._recent])
        Vs = np.array([v for _, v in self._recent])            # (W, G, 2)
        P, var = windowed_pressure(rhos, Vs, self.rho_min)
        self.last = (P, rho, var)
        i = int(np.argmax(P))
        if P[i] > 0 and (self.best is None or P[i] > self.best["P_per_s2"]):
            self.best = {"P_per_s2": float(P[i]), "t": float(t), "x": float(self.grid[i, 0]),
                         "y": float(self.grid[i, 1]), "density_per_m2": float(rho[i]),
                         "velocity_variance_m2_per_s2": float(var[i])}


class ContactSampler:
    """Collects contacts.csv's rows (t, agent, f_contact, f_wall, n_contacts, overlap_max) of
    the evacuees still inside at each sample time, their positions (for the summary) and
    the sample's peak wall force per metre."""

    def __init__(self, every_s: float, bounds=None):
        self.every_s = float(every_s)
        self.pressure = None if bounds is None else CrowdPressure(bounds, every_s)
        self.rows: list[tuple] = []
        self.xy: list[tuple[float, float]] = []
        self.wall_peaks: list[tuple] = []   # (t, N/m, wall body id, x, y)
        self.n_samples = 0

    def add(self, t: float, alive: np.ndarray, loads: dict, xy: np.ndarray, vel=None) -> None:
        """One sample: ``loads`` from ``World.contact_loads`` (read before removals), ``alive``
        the evacuees still inside after this step's removals, ``xy`` (n, 2) their positions,
        ``vel`` (n, 2) their velocities (for the crowd pressure; None: no pressure)."""
        idx = np.flatnonzero(alive)
        if self.pressure is not None and vel is not None:
            self.pressure.add(t, np.asarray(xy)[idx], np.asarray(vel)[idx])
        self.n_samples += 1
        self.rows.extend(zip([t] * len(idx), idx.tolist(), loads["f_contact"][idx].tolist(),
                             loads["f_wall"][idx].tolist(), loads["n_contacts"][idx].tolist(),
                             loads["overlap_max"][idx].tolist()))
        self.xy.extend(map(tuple, np.asarray(xy)[idx].tolist()))
        keep = np.asarray(alive)[loads["wall_agent"]] if len(loads["wall_agent"]) else np.zeros(0, bool)
        peak = wall_window_peak(loads["wall_id"][keep], loads["wall_s"][keep], loads["wall_fn"][keep],
                                loads["wall_x"][keep], loads["wall_y"][keep])
        if peak is not None:
            self.wall_peaks.append((t, *peak))

    def summary(self) -> dict:
        out = crowd_forces_summary(self.rows, self.every_s, self.xy, self.wall_peaks, self.n_samples,
                                   None if self.pressure is None else self.pressure.best)
        if self.pressure is not None:
            out["congestion"] = self.pressure.congestion()
        return out


def crowd_forces_summary(rows, every_s: float, xy=None, wall_peaks=(), n_samples: int | None = None,
                         peak_pressure: dict | None = None) -> dict:
    """run.json's ``crowd_forces`` from contacts.csv's rows (t, agent, f_contact, f_wall,
    n_contacts, overlap_max), the evacuees' positions at those rows (or None) and the
    samples' wall peaks (t, N/m, wall body id, x, y) and the peak pressure
    (:class:`CrowdPressure`'s ``best``); definitions in the module's docstring."""
    a = np.asarray(rows, dtype=float).reshape(-1, 6)
    xy = None if xy is None or len(xy) == 0 else np.asarray(xy, dtype=float).reshape(-1, 2)
    out = {"every_s": float(every_s),
           "samples": int(n_samples if n_samples is not None else len(np.unique(a[:, 0]))),
           "rows": int(len(a)), "peak_contact": None}
    if len(a):
        i = int(np.argmax(a[:, 2]))
        out["peak_contact"] = {"f_contact_N": float(a[i, 2]), "f_wall_N": float(a[i, 3]),
                               "agent": int(a[i, 1]), "t": float(a[i, 0]),
                               "x": None if xy is None else float(xy[i, 0]),
                               "y": None if xy is None else float(xy[i, 1])}
    for f in THRESHOLDS_N:
        out[f"evacuee_s_above_{f:g}N"] = float(np.count_nonzero(a[:, 2] > f) * every_s)
    out["peak_wall_force_per_m"] = None
    if len(wall_peaks):
        wp = np.asarray(wall_peaks, dtype=float).reshape(-1, 5)
        j = int(np.argmax(wp[:, 1]))
        out["peak_wall_force_per_m"] = {"N_per_m": float(wp[j, 1]), "wall_body": int(wp[j, 2]),
                                        "t": float(wp[j, 0]), "x": float(wp[j, 3]), "y": float(wp[j, 4]),
                                        "window_m": WINDOW_M}
    out["peak_pressure"] = peak_pressure
    out["notes"] = ("f_contact: sum of |F_n| on an evacuee; evacuee-seconds: samples above x every_s; "
                    "wall force per metre: largest load of one wall box within a 1 m window along it / 1 m; "
                    f"peak_pressure: Helbing's rho x Var_t(V) on a {PRESSURE_GRID:g} m grid, R = {PRESSURE_R:g} m, "
                    f"over {PRESSURE_WINDOW_S:g} s, where rho >= {RHO_MIN:g}/m2 throughout (null: none)")
    return out
