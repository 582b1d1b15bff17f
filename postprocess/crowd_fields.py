"""Crowd fields on a grid (docs/crowd_forces.md "Crowd fields"): density, speed, Helbing's crowd pressure and the
contact force per area, per sample time, from a run directory's trajectories.csv and
contacts.csv (``simulate --forces EVERY_S``); their maxima over the run as heat maps
over the floor plan and the worst cell's time series (docs/crowd_forces.md "Crowd
fields").

``compute_*`` functions take and return DataFrames (columns from evac.columns); ``plot_*``
draw (matplotlib, Agg); :func:`crowd_fields_run` reads a run directory and writes
crowd_fields.csv, crowd_worst_cell.csv, crowd_fields.png and crowd_worst_cell.png into it.

The grid: square cells of side ``cell`` (0.5 m) from the scene bounds' lower left corner,
their centres the grid points of run.json's peak pressure (evac.model.crowd_forces,
``CrowdPressure``); each cell is sampled by ``sub`` × ``sub`` sub-points (5 × 5: 0.1 m
apart) of which those in the walkable area (``Scene.inside``) make its walkable area
A_c = (walkable sub-points) × (cell / sub)².

- Density (raster Voronoi, cut off at ``cutoff`` = 1 m): each walkable sub-point belongs
  to the nearest evacuee within the cut-off (or to nobody); evacuee j's Voronoi cell is
  its n_j sub-points, area a n_j (a = (cell / sub)²), and each of them carries 1 / n_j of
  it. ρ_c = Σ_{sub-points s in c} 1 / n_{j(s)} / A_c, so Σ_c ρ_c A_c = N, the evacuees
  inside (one that owns no sub-point counts whole in the cell of the walkable sub-point
  nearest to it).
- Speed: the mean of |v_j| over the owned sub-points of the cell (PedPy's Voronoi speed,
  weighted by the area each evacuee's Voronoi cell has in the cell); NaN where no
  sub-point of the cell is owned.
- Crowd pressure: Helbing's P = ρ Var_t(V) of evac.model.crowd_forces at the cell
  centres (Gaussian R = 0.7 m, 1 s window, ρ ≥ 1 /m² throughout; 1/s²), NaN until the
  first window is full.
- Contact force per area: Σ_{s in c} f_{j(s)} / n_{j(s)} / A_c, N/m², where f_j is
  contacts.csv's f_contact of j at the same sample time (the Voronoi share of each
  evacuee's contact force; Σ_c A_c × it = Σ_j f_j); NaN at sample times without contacts.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from evac import columns as C
from evac.model.crowd_forces import PRESSURE_GRID, PRESSURE_R, PRESSURE_WINDOW_S, RHO_MIN, CrowdPressure
from evac.run import recorder, rundir

CELL = PRESSURE_GRID   # m: side of a grid cell (0.5: the grid of run.json's peak pressure)
SUB = 5           # sub-points per cell side (the raster of the Voronoi cells: 0.1 m)
CUTOFF = 1.0      # m: an evacuee's Voronoi cell reaches at most this far from it
UNITS = {C.DENSITY: "1/m²", C.SPEED: "m/s", C.PRESSURE: "1/s²", C.CONTACT_PER_AREA: "N/m²"}
LABELS = {C.DENSITY: "density", C.SPEED: "speed", C.PRESSURE: "crowd pressure ρ Var(V)",
          C.CONTACT_PER_AREA: "contact force per area"}
CMAPS = {C.DENSITY: "viridis", C.SPEED: "cividis", C.PRESSURE: "inferno", C.CONTACT_PER_AREA: "magma"}
TIME_KEY = 1e-6   # s: sample times of trajectories and contacts are matched to this
MAX_VALUES = 20_000_000   # field values (times x cells x 4) held at once by compute_run_fields


@dataclass(frozen=True)
class Grid:
    """The cells and their walkable sub-points (see the module's docstring)."""

    cell: float
    sub: int
    bounds: tuple          # (x0, x1, y0, y1) of the scene, m
    nx: int
    ny: int
    centres: np.ndarray    # (G, 2) every cell's centre, index iy * nx + ix
    sub_xy: np.ndarray     # (S, 2) the walkable sub-points
    sub_cell: np.ndarray   # (S,) the cell of each

    @property
    def sub_area(self) -> float:
        """m²: the area one sub-point stands for."""
        return (self.cell / self.sub) ** 2

    @property
    def area(self) -> np.ndarray:
        """(G,) m²: the walkable area of each cell."""
        return np.bincount(self.sub_cell, minlength=len(self.centres)) * self.sub_area

    def cells(self) -> pd.DataFrame:
        """The cells with walkable area: C.CELL_COLUMNS (cell, x, y, area)."""
        a = self.area
        keep = np.flatnonzero(a > 0)
        return pd.DataFrame({C.CELL: keep, C.X: self.centres[keep, 0], C.Y: self.centres[keep, 1],
                             C.CELL_AREA: a[keep]}, columns=C.CELL_COLUMNS)

    def pressure(self, every_s: float) -> CrowdPressure:
        """A CrowdPressure on this grid's centres (run.json's definition, this cell size)."""
        p = CrowdPressure(self.bounds, every_s, radius=PRESSURE_R, spacing=self.cell,
                          window_s=PRESSURE_WINDOW_S, rho_min=RHO_MIN)
        assert p.grid.shape == self.centres.shape and np.array_equal(p.grid, self.centres)
        return p


def make_grid(scene, cell: float = CELL, sub: int = SUB) -> Grid:
    """The grid of ``scene`` (its bounds and walkable area, ``Scene.inside``)."""
    if not cell > 0 or int(sub) < 1:
        raise ValueError(f"cell must be > 0 m and sub >= 1, got cell = {cell}, sub = {sub}")
    b = scene.bounds
    bounds = (float(b.x0), float(b.x1), float(b.y0), float(b.y1))
    gx = np.arange(bounds[0] + 0.5 * cell, bounds[1], cell)   # CrowdPressure's grid points
    gy = np.arange(bounds[2] + 0.5 * cell, bounds[3], cell)
    X, Y = np.meshgrid(gx, gy)
    centres = np.column_stack((X.ravel(), Y.ravel()))
    off = (np.arange(sub) + 0.5) * (cell / sub) - 0.5 * cell
    ox, oy = np.meshgrid(off, off)
    o = np.column_stack((ox.ravel(), oy.ravel()))
    pts = (centres[:, None, :] + o[None, :, :]).reshape(-1, 2)
    owner = np.repeat(np.arange(len(centres)), len(o))
    m = scene.inside(pts)
    return Grid(float(cell), int(sub), bounds, len(gx), len(gy), centres, pts[m], owner[m])


def voronoi_shares(grid: Grid, xy: np.ndarray, cutoff: float = CUTOFF):
    """The raster Voronoi cells of the evacuees at ``xy`` (N, 2): for each walkable
    sub-point its owner (index into xy, N for nobody), each evacuee's sub-point count n_j,
    and the walkable sub-point nearest to each evacuee that owns none (or -1)."""
    from scipy.spatial import cKDTree
    n = len(xy)
    if n == 0:
        return np.full(len(grid.sub_xy), 0), np.zeros(0, int), np.zeros(0, int)
    _, owner = cKDTree(xy).query(grid.sub_xy, distance_upper_bound=cutoff)
    counts = np.bincount(owner[owner < n], minlength=n)
    orphan = np.full(n, -1)
    lost = np.flatnonzero(counts == 0)
    if len(lost) and len(grid.sub_xy):
        orphan[lost] = cKDTree(grid.sub_xy).query(xy[lost])[1]
    return owner, counts, orphan


def cell_sums(grid: Grid, owner, counts, orphan, values: np.ndarray) -> np.ndarray:
    """(G,) Σ over each cell of the evacuees' ``values`` split over their Voronoi cells
    (value_j / n_j per owned sub-point; an evacuee owning none: whole, in the cell of its
    nearest sub-point)."""
    g = len(grid.centres)
    n = len(counts)
    own = owner < n
    j = owner[own]
    out = np.bincount(grid.sub_cell[own], values[j] / counts[j], minlength=g)
    lost = np.flatnonzero(orphan >= 0)
    if len(lost):
        out += np.bincount(grid.sub_cell[orphan[lost]], values[lost], minlength=g)
    return out


def sample_interval(times: np.ndarray) -> float:
    """s: the sampling interval of sorted sample times (their median step)."""
    d = np.diff(np.unique(times))
    if len(d) == 0:
        raise ValueError("the crowd pressure needs at least two sample times")
    return float(np.median(d))


def iter_crowd_fields(traj: pd.DataFrame, contacts: pd.DataFrame | None, grid: Grid,
                      every_s: float | None = None, cutoff: float = CUTOFF):
    """The four fields (module docstring) at each sample time of ``traj`` (trajectories.csv:
    t, agent, x, y, vx, vy), in time order: (t, {field: (W,) array over the walkable
    cells, in ``grid.cells()`` order}). ``contacts`` (contacts.csv: t, agent, f_contact)
    joined on (t, agent); None: no contact field (NaN). ``every_s``: the sampling interval
    for the pressure's window (None: from the sample times)."""
    tr = traj.sort_values([C.T, C.AGENT], kind="stable")
    t_all = tr[C.T].to_numpy(float)
    times, first = np.unique(t_all, return_index=True)
    if every_s is None:
        every_s = sample_interval(times) if len(times) > 1 else 1.0
    xy_all = tr[[C.X, C.Y]].to_numpy(float)
    vel_all = tr[[C.VX, C.VY]].to_numpy(float)
    agent_all = tr[C.AGENT].to_numpy(np.int64)
    press = grid.pressure(every_s)
    area = grid.area
    keep = np.flatnonzero(area > 0)
    fc = {}
    if contacts is not None and len(contacts):
        key = np.round(contacts[C.T].to_numpy(float) / TIME_KEY).astype(np.int64)
        ag = contacts[C.AGENT].to_numpy(np.int64)
        f = contacts[C.F_CONTACT].to_numpy(float)
        order = np.argsort(key, kind="stable")
        ks, starts = np.unique(key[order], return_index=True)
        for k, a, b in zip(ks.tolist(), starts, np.append(starts[1:], len(order))):
            fc[k] = pd.Series(f[order[a:b]], index=ag[order[a:b]])
    nan = np.full(len(area), np.nan)
    for t, a, b in zip(times.tolist(), first, np.append(first[1:], len(t_all))):
        xy, vel = xy_all[a:b], vel_all[a:b]
        n = len(xy)
        owner, counts, orphan = voronoi_shares(grid, xy, cutoff)
        rho = np.divide(cell_sums(grid, owner, counts, orphan, np.ones(n)), area,
                        out=np.zeros_like(area), where=area > 0)
        own = owner < n
        nown = np.bincount(grid.sub_cell[own], minlength=len(area))
        spd = np.bincount(grid.sub_cell[own], np.hypot(vel[:, 0], vel[:, 1])[owner[own]], minlength=len(area))
        speed = np.divide(spd, nown, out=nan.copy(), where=nown > 0)
        press.add(float(t), xy, vel)
        P = press.last[0] if press.last is not None else nan
        fj = fc.get(int(round(t / TIME_KEY)))
        if fj is None:
            cpa = nan
        else:
            fj = fj.reindex(agent_all[a:b]).to_numpy(float)
            cpa = np.divide(cell_sums(grid, owner, counts, orphan, fj), area,
                            out=np.zeros_like(area), where=area > 0)
        yield t, {C.DENSITY: rho[keep], C.SPEED: speed[keep], C.PRESSURE: P[keep],
                  C.CONTACT_PER_AREA: cpa[keep]}


def compute_crowd_fields(traj: pd.DataFrame, contacts: pd.DataFrame | None, grid: Grid,
                         every_s: float | None = None, cutoff: float = CUTOFF) -> pd.DataFrame:
    """The four fields per sample time and walkable cell (:func:`iter_crowd_fields`):
    C.FIELD_COLUMNS (t, cell, density, speed, pressure, contact_per_area)."""
    cells = grid.cells()[C.CELL].to_numpy()
    out = [pd.DataFrame({C.T: t, C.CELL: cells, **f})
           for t, f in iter_crowd_fields(traj, contacts, grid, every_s, cutoff)]
    if not out:
        return pd.DataFrame(columns=C.FIELD_COLUMNS)
    return pd.concat(out, ignore_index=True)[C.FIELD_COLUMNS]


def compute_run_fields(traj: pd.DataFrame, contacts: pd.DataFrame | None, grid: Grid,
                       every_s: float | None = None, cutoff: float = CUTOFF,
                       max_values: int = MAX_VALUES) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(:func:`compute_field_maxima`, :func:`compute_worst_cell`) of a whole run without
    holding every sample's fields when they exceed ``max_values`` numbers (then the
    fields are computed twice: the maxima, then the worst cells' time series)."""
    cells = grid.cells()
    ids = cells[C.CELL].to_numpy()
    n_t = traj[C.T].nunique()
    mx = {f: np.full(len(ids), np.nan) for f in C.FIELDS}
    kept = [] if n_t * len(ids) * len(C.FIELDS) <= max_values else None
    for t, f in iter_crowd_fields(traj, contacts, grid, every_s, cutoff):
        for name in C.FIELDS:
            mx[name] = np.fmax(mx[name], f[name])
        if kept is not None:
            kept.append((t, f))
    maxima = cells.assign(**mx)[C.FIELD_MAXIMA_COLUMNS]
    worst = {}
    for name in C.FIELDS:
        if maxima[name].notna().any():
            worst[name] = int(np.nanargmax(maxima[name].to_numpy(float)))
    sel = np.array(sorted(set(worst.values())), dtype=int)
    rows = [pd.DataFrame({C.T: t, C.CELL: ids[sel], **{k: v[sel] for k, v in f.items()}})
            for t, f in (kept if kept is not None else iter_crowd_fields(traj, contacts, grid, every_s, cutoff))]
    fields = (pd.concat(rows, ignore_index=True)[C.FIELD_COLUMNS] if rows
              else pd.DataFrame(columns=C.FIELD_COLUMNS))
    return maxima, compute_worst_cell(fields, maxima)


def compute_field_maxima(fields: pd.DataFrame, cells: pd.DataFrame) -> pd.DataFrame:
    """Each field's maximum over the run per cell (NaN where it never had a value):
    C.FIELD_MAXIMA_COLUMNS (cell, x, y, area, density, speed, pressure, contact_per_area),
    one row per cell of ``cells`` (Grid.cells)."""
    mx = fields.groupby(C.CELL)[C.FIELDS].max()
    return cells.merge(mx, left_on=C.CELL, right_index=True, how="left")[C.FIELD_MAXIMA_COLUMNS]


def compute_worst_cell(fields: pd.DataFrame, maxima: pd.DataFrame) -> pd.DataFrame:
    """For each field, the time series of the cell with the highest maximum (the first
    such cell; none for a field that never had a value): C.WORST_CELL_COLUMNS (field,
    cell, x, y, t, value)."""
    parts = []
    for name in C.FIELDS:
        col = maxima[name]
        if not col.notna().any():
            continue
        row = maxima.loc[col.idxmax()]
        ts = fields[fields[C.CELL] == row[C.CELL]].sort_values(C.T)
        parts.append(pd.DataFrame({C.FIELD: name, C.CELL: int(row[C.CELL]), C.X: float(row[C.X]),
                                   C.Y: float(row[C.Y]), C.T: ts[C.T].to_numpy(float),
                                   C.VALUE: ts[name].to_numpy(float)}))
    if not parts:
        return pd.DataFrame(columns=C.WORST_CELL_COLUMNS)
    return pd.concat(parts, ignore_index=True)[C.WORST_CELL_COLUMNS]


# ------------------------------------------------------------------ figures
def field_image(maxima: pd.DataFrame, grid: Grid, name: str) -> np.ndarray:
    """(ny, nx) masked array of one field per cell (masked: no walkable area or no value)."""
    img = np.full(grid.nx * grid.ny, np.nan)
    img[maxima[C.CELL].to_numpy(int)] = maxima[name].to_numpy(float)
    return np.ma.masked_invalid(img.reshape(grid.ny, grid.nx))


def _walkable_path(scene):
    from matplotlib.path import Path
    verts, codes = [], []
    for ring in scene.walkable_rings():
        verts += list(ring) + [ring[0]]
        codes += [Path.MOVETO] + [Path.LINETO] * (len(ring) - 1) + [Path.CLOSEPOLY]
    return Path(verts, codes)


def draw_field(ax, scene, grid: Grid, maxima: pd.DataFrame, name: str, fig):
    """One heat map: the floor plan (postprocess.fig9.draw_scene: walls, obstacles, exits
    numbered), the field's cells clipped to the walkable area, a colour bar with the unit,
    the worst cell outlined."""
    from matplotlib.patches import PathPatch, Rectangle
    from postprocess.fig9 import draw_scene

    draw_scene(ax, scene)
    img = field_image(maxima, grid, name)
    x0, _, y0, _ = grid.bounds
    xe = x0 + grid.cell * np.arange(grid.nx + 1)
    ye = y0 + grid.cell * np.arange(grid.ny + 1)
    vmax = float(img.max()) if img.count() else 1.0
    mesh = ax.pcolormesh(xe, ye, img, cmap=CMAPS[name], vmin=0.0, vmax=vmax if vmax > 0 else 1.0,
                         shading="flat", zorder=2)
    clip = PathPatch(_walkable_path(scene), facecolor="none", edgecolor="#222222", linewidth=0.8, zorder=3)
    ax.add_patch(clip)
    mesh.set_clip_path(clip)
    cb = fig.colorbar(mesh, ax=ax, shrink=0.9, pad=0.02)
    cb.set_label(f"{LABELS[name]} ({UNITS[name]})", fontsize=9)
    cb.ax.tick_params(labelsize=8)
    if img.count():
        r = maxima.loc[maxima[name].idxmax()]
        h = 0.5 * grid.cell
        ax.add_patch(Rectangle((r[C.X] - h, r[C.Y] - h), grid.cell, grid.cell, facecolor="none",
                               edgecolor="#00e5ff", linewidth=1.6, zorder=7))
        ax.set_title(f"{LABELS[name]}: max {vmax:.3g} {UNITS[name]} at ({r[C.X]:.2f}, {r[C.Y]:.2f}) m",
                     fontsize=10, loc="left")
    else:
        ax.set_title(f"{LABELS[name]}: no value", fontsize=10, loc="left")


def plot_crowd_fields(scene, grid: Grid, maxima: pd.DataFrame, path, title: str = "", dpi: int = 110) -> str:
    """The four heat maps of the maxima over the run (``compute_field_maxima``) over the
    floor plan, 2 × 2 (one column for a scene more than 2.2 times as wide as deep)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from postprocess.fig9 import view_limits

    (x0, x1), (y0, y1) = view_limits(scene)
    aspect = (x1 - x0) / (y1 - y0)
    rows, cols = (4, 1) if aspect > 2.2 else (2, 2)
    pw = 12.0 / cols
    ph = (pw - 1.2) / aspect + 0.7
    fig, axes = plt.subplots(rows, cols, figsize=(12.0, rows * ph + 0.6), squeeze=False)
    for ax, name in zip(axes.ravel(), C.FIELDS):
        draw_field(ax, scene, grid, maxima, name, fig)
    fig.suptitle(title or "crowd fields: maximum over the run", fontsize=12)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return str(path)


def plot_worst_cell(worst: pd.DataFrame, path, title: str = "", dpi: int = 110) -> str:
    """The time series of each field at its worst cell (``compute_worst_cell``), one
    panel per field, a common time axis."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(len(C.FIELDS), 1, figsize=(9.0, 8.5), sharex=True)
    for ax, name in zip(axes, C.FIELDS):
        ts = worst[worst[C.FIELD] == name]
        if len(ts):
            ax.plot(ts[C.T], ts[C.VALUE], color="#b2182b", linewidth=1.3)
            i = int(np.nanargmax(ts[C.VALUE].to_numpy(float)))
            ax.plot(ts[C.T].iloc[i], ts[C.VALUE].iloc[i], "o", color="black", markersize=4)
            ax.set_title(f"{LABELS[name]}, cell at ({ts[C.X].iloc[0]:.2f}, {ts[C.Y].iloc[0]:.2f}) m: "
                         f"max {ts[C.VALUE].iloc[i]:.3g} {UNITS[name]} at t = {ts[C.T].iloc[i]:.2f} s",
                         fontsize=9, loc="left")
        else:
            ax.set_title(f"{LABELS[name]}: no value", fontsize=9, loc="left")
        ax.set_ylabel(UNITS[name])
        ax.grid(alpha=0.3)
        ax.set_ylim(bottom=0.0)
    axes[-1].set_xlabel("t (s)")
    fig.suptitle(title or "worst cell of each field", fontsize=11)
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return str(path)


# ------------------------------------------------------------------ one run directory
class MissingInput(FileNotFoundError):
    """A run directory without the file the crowd fields need (the message names the option)."""


def crowd_fields_run(run_dir, cell: float = CELL, sub: int = SUB, cutoff: float = CUTOFF,
                     meta: dict | None = None) -> dict:
    """Read a run directory (trajectories.csv, contacts.csv, run.json's scene) and write
    crowd_fields.csv (the maxima per cell), crowd_worst_cell.csv, crowd_fields.png and
    crowd_worst_cell.png into it; returns {file name: path} and the largest value of each
    field (``max``: {field: (value, x, y)}). With ``meta`` (run.json's content, from a run
    being written: simulate --forces), that instead of run.json; without, the files are
    added to run.json's list of the run's files."""
    run = rundir.read_run(run_dir) if meta is None else rundir.Run(run_dir, meta)
    if not run.has(rundir.TRAJECTORIES_CSV):
        raise MissingInput(f"{run_dir}: no {rundir.TRAJECTORIES_CSV}; the crowd fields need positions: "
                           "re-run simulate with --forces EVERY_S (it records trajectories at the same "
                           "interval) or with --trajectories EVERY_S")
    if not run.has(rundir.CONTACTS_CSV):
        raise MissingInput(f"{run_dir}: no {rundir.CONTACTS_CSV}; the contact field needs the contact "
                           "forces: re-run simulate with --forces EVERY_S")
    traj = run.trajectories
    if traj.empty:
        raise ValueError(f"{run_dir}: {rundir.TRAJECTORIES_CSV} has no samples")
    every = float((run.meta.get("run") or {}).get("trajectories_every") or 0.0) or None
    grid = make_grid(run.scene, cell, sub)
    maxima, worst = compute_run_fields(traj, run.contacts, grid, every, cutoff)
    p = run.path
    out = {rundir.CROWD_FIELDS_CSV: str(p / rundir.CROWD_FIELDS_CSV),
           rundir.CROWD_WORST_CELL_CSV: str(p / rundir.CROWD_WORST_CELL_CSV),
           rundir.CROWD_FIELDS_PNG: str(p / rundir.CROWD_FIELDS_PNG),
           rundir.CROWD_WORST_CELL_PNG: str(p / rundir.CROWD_WORST_CELL_PNG)}
    _write_csv(maxima, out[rundir.CROWD_FIELDS_CSV])
    _write_csv(worst, out[rundir.CROWD_WORST_CELL_CSV])
    name = f"{run.meta.get('scene', '')}, policy {run.meta.get('policy', '')}, seed {run.meta.get('seed', '')}"
    plot_crowd_fields(run.scene, grid, maxima, out[rundir.CROWD_FIELDS_PNG],
                      title=f"{name}: maximum over the run of each field ({cell:g} m cells)")
    plot_worst_cell(worst, out[rundir.CROWD_WORST_CELL_PNG], title=f"{name}: the worst cell of each field")
    best = {}
    for f in C.FIELDS:
        if maxima[f].notna().any():
            r = maxima.loc[maxima[f].idxmax()]
            best[f] = (float(r[f]), float(r[C.X]), float(r[C.Y]))
    if meta is None:
        recorder.add_files(str(run_dir), list(out))
    return {"files": out, "max": best}


def _write_csv(df: pd.DataFrame, path: str) -> None:
    with recorder.atomic(path, newline="") as f:
        df.to_csv(f, index=False, float_format="%.10g")
