"""Crowd fields on a grid (docs/crowd_forces.md "Crowd fields"; postprocess/crowd_fields.py): the raster
Voronoi density integrates to the evacuees inside, a lattice has its known density, the
crowd pressure of one common velocity is zero and that of a known velocity spread is
ρ Var(V), the contact force per area of a hand-made contacts table, the worst cell is
where the crowd is; a dense run through the CLI writes the four files."""
import json
import os

import numpy as np
import pandas as pd
import pytest

from conftest import STUDY_SCENES, TSCENES
from evac import columns as C
from evac.model.crowd_forces import PRESSURE_R, CrowdPressure
from evac.model.scene import load_scene
from postprocess import crowd_fields as F

RIMEA9 = os.path.join(TSCENES, "rimea9.toml")   # a 30 m x 20 m room


def frame(samples):
    """trajectories.csv's columns from [(t, xy (N, 2), vel (N, 2)), ...], agents 0..N-1."""
    parts = []
    for t, xy, vel in samples:
        xy, vel = np.asarray(xy, float), np.asarray(vel, float)
        parts.append(pd.DataFrame({C.T: t, C.AGENT: np.arange(len(xy)), C.X: xy[:, 0], C.Y: xy[:, 1],
                                   C.VX: vel[:, 0], C.VY: vel[:, 1], C.TARGET: "1"}))
    return pd.concat(parts, ignore_index=True)


def lattice(x0, x1, y0, y1, s):
    gx, gy = np.arange(x0, x1, s), np.arange(y0, y1, s)
    X, Y = np.meshgrid(gx, gy)
    return np.column_stack((X.ravel(), Y.ravel()))


def field_at(fields, grid, t, x, y, name):
    c = int(np.argmin(np.hypot(grid.centres[:, 0] - x, grid.centres[:, 1] - y)))
    row = fields[np.isclose(fields[C.T], t) & (fields[C.CELL] == c)]
    assert len(row) == 1
    return float(row[name].iloc[0])


@pytest.fixture(scope="module")
def rimea_grid():
    return F.make_grid(load_scene(RIMEA9))


@pytest.mark.parametrize("name, pillar", [("pentagon.toml", (5.0, 4.0)), ("pedpy_bottleneck.toml", (0.5, 2.0))])
def test_density_integrates_to_the_evacuees_inside(name, pillar):
    """A random crowd (two on the same spot, so that one owns no sub-point; some at the
    walls) in a scene with a 1 m square obstacle (the pentagon's pillar, the bottleneck
    room's pillar): Σ_c ρ_c A_c = N and Σ_c A_c × (contact force per area) = Σ f_contact,
    to 1e-9, at every sample."""
    scene = load_scene(os.path.join(TSCENES, name))
    grid = F.make_grid(scene)
    cells = grid.cells()
    b = scene.bounds
    assert cells[C.CELL_AREA].sum() == pytest.approx(scene.walkable_area, rel=0.02)
    rng = np.random.default_rng(7)
    samples, contacts = [], []
    for k, n in enumerate((55, 23)):
        pts = np.column_stack((rng.uniform(b.x0, b.x1, 4 * n), rng.uniform(b.y0, b.y1, 4 * n)))
        pts = pts[scene.inside(pts)][:n]
        pts[1] = pts[0]                        # two on one spot: one of them owns nothing
        assert len(pts) == n
        assert (F.voronoi_shares(grid, pts)[1] == 0).sum() == 1
        samples.append((0.5 * k, pts, rng.normal(0, 1, (n, 2))))
        contacts.append(pd.DataFrame({C.T: 0.5 * k, C.AGENT: np.arange(n),
                                      C.F_CONTACT: rng.uniform(0, 900, n)}))
    ct = pd.concat(contacts, ignore_index=True)
    fields = F.compute_crowd_fields(frame(samples), ct, grid)
    assert list(fields.columns) == C.FIELD_COLUMNS
    area = cells.set_index(C.CELL)[C.CELL_AREA]
    for (t, _, _), n in zip(samples, (55, 23)):
        ft = fields[fields[C.T] == t].set_index(C.CELL)
        assert (ft[C.DENSITY] * area).sum() == pytest.approx(n, rel=1e-9)
        f_sum = ct[ct[C.T] == t][C.F_CONTACT].sum()
        assert (ft[C.CONTACT_PER_AREA] * area).sum() == pytest.approx(f_sum, rel=1e-9)
        assert (ft[C.DENSITY] >= 0).all()
    # the sub-points are in the walkable area; the obstacle's four cells have none
    assert scene.inside(grid.sub_xy).all()
    px, py = pillar
    in_pillar = ((cells[C.X] > px) & (cells[C.X] < px + 1) & (cells[C.Y] > py) & (cells[C.Y] < py + 1))
    assert not in_pillar.any()
    assert len(grid.centres[(grid.centres[:, 0] > px) & (grid.centres[:, 0] < px + 1)
                            & (grid.centres[:, 1] > py) & (grid.centres[:, 1] < py + 1)]) == 4


def test_lattice_of_spacing_half_a_metre_has_four_per_square_metre(rimea_grid):
    """Evacuees on the cell centres 0.5 m apart: each owns its 0.25 m² cell, ρ = 4 /m² in the
    interior cells (exactly, to rounding); the speed is theirs (1.3 m/s); f_contact = 200 N
    each is 800 N/m²."""
    xy = lattice(5.25, 15.0, 5.25, 12.0, 0.5)
    vel = np.tile([1.3 * 0.6, 1.3 * 0.8], (len(xy), 1))
    ct = pd.DataFrame({C.T: 0.0, C.AGENT: np.arange(len(xy)), C.F_CONTACT: 200.0})
    fields = F.compute_crowd_fields(frame([(0.0, xy, vel)]), ct, rimea_grid, every_s=0.5)
    ft = fields.merge(rimea_grid.cells(), on=C.CELL)
    interior = ft[(ft[C.X] > 6.5) & (ft[C.X] < 13.5) & (ft[C.Y] > 6.5) & (ft[C.Y] < 10.5)]
    assert len(interior) == 14 * 8
    np.testing.assert_allclose(interior[C.DENSITY], 4.0, rtol=1e-12)
    np.testing.assert_allclose(interior[C.SPEED], 1.3, rtol=1e-12)
    np.testing.assert_allclose(interior[C.CONTACT_PER_AREA], 800.0, rtol=1e-12)
    # far from the crowd: no density, no speed (nobody's Voronoi cell reaches)
    far = ft[ft[C.X] > 20]
    assert (far[C.DENSITY] == 0).all() and far[C.SPEED].isna().all()
    # the lattice's edge row has larger cells (up to the 1 m cut-off): less than 4
    edge = ft[np.isclose(ft[C.X], 5.25) & np.isclose(ft[C.Y], 8.25)]
    assert 0.5 < float(edge[C.DENSITY].iloc[0]) < 4.0


def test_pressure_of_one_common_velocity_is_zero(rimea_grid):
    """A dense block moving at one velocity (positions advancing with it): V(r, t) is that
    velocity wherever anybody is near, Var_t(V) = 0 and P = 0 at every cell (exactly for
    (1, -0.5) m/s; to rounding, below 1e-20 1/s², for (1.3, 0.4) m/s)."""
    xy = lattice(4.0, 12.0, 4.0, 10.0, 0.45)
    for v, bound in (((1.0, -0.5), 0.0), ((1.3, 0.4), 1e-20)):
        v = np.asarray(v)
        samples = [(0.1 * k, xy + 0.1 * k * v, np.tile(v, (len(xy), 1))) for k in range(25)]
        fields = F.compute_crowd_fields(frame(samples), None, rimea_grid, every_s=0.1)
        P = fields[C.PRESSURE]
        assert P.notna().sum() == (25 - 9) * len(rimea_grid.cells())   # NaN until the 10-sample window is full
        assert P.max() <= bound
        assert fields[C.DENSITY].max() > 4.0 and fields[C.CONTACT_PER_AREA].isna().all()


def test_pressure_of_a_known_velocity_spread(rimea_grid):
    """A block 0.5 m apart at rest in place whose velocity alternates between (1, 0) and
    (0, 0) m/s each 0.5 s sample: over the 1 s window (2 samples) Var_t(V) = 0.25 m²/s², so
    P = 0.25 ρ_G with ρ_G = Σ_j exp(−d_j²/R²)/(πR²) (d_j < 3R) computed here by hand; for
    the infinite lattice ρ_G = 4 (1 − e^−9) /m², so P ≈ 1.0 1/s² inside the block. The same
    numbers as CrowdPressure (run.json's peak pressure) on the same samples."""
    xy = lattice(2.25, 28.0, 2.25, 18.0, 0.5)
    vels = [np.tile([1.0 if k % 2 == 0 else 0.0, 0.0], (len(xy), 1)) for k in range(4)]
    fields = F.compute_crowd_fields(frame([(0.5 * k, xy, vels[k]) for k in range(4)]), None,
                                    rimea_grid, every_s=0.5)
    assert fields[fields[C.T] == 0.0][C.PRESSURE].isna().all()    # window not full yet
    x, y = 15.25, 10.25
    d = np.hypot(xy[:, 0] - x, xy[:, 1] - y)
    R = PRESSURE_R
    rho = np.exp(-(d[d < 3 * R] / R) ** 2).sum() / (np.pi * R * R)
    assert rho == pytest.approx(4.0 * (1.0 - np.exp(-9.0)), rel=2e-3)
    for t in (0.5, 1.0, 1.5):
        assert field_at(fields, rimea_grid, t, x, y, C.PRESSURE) == pytest.approx(0.25 * rho, rel=1e-12)
    p = CrowdPressure(rimea_grid.bounds, 0.5)
    for k in range(4):
        p.add(0.5 * k, xy, vels[k])
    assert fields[C.PRESSURE].max() == p.best["P_per_s2"]
    assert fields[C.PRESSURE].max() == pytest.approx(1.0, rel=2e-3)


def test_contact_force_per_area_of_a_hand_made_contacts_table(rimea_grid):
    """A lone evacuee (its Voronoi cell: the sub-points within the 1 m cut-off, counted
    here) with f_contact = 300 N: its cell holds 300 N × (its sub-points in the cell / all
    of them) / 0.25 m²; the contacts' t (0.1 + 0.2) matches the sample at 0.3 s; at a sample
    without contacts the field is NaN."""
    a = np.array([10.27, 10.21])
    b = np.array([20.03, 5.11])
    xy = np.array([a, b])
    ct = pd.DataFrame({C.T: [0.1 + 0.2, 0.1 + 0.2], C.AGENT: [0, 1], C.F_CONTACT: [300.0, 0.0]})
    samples = [(0.3, xy, np.zeros((2, 2))), (0.6, xy, np.zeros((2, 2)))]
    fields = F.compute_crowd_fields(frame(samples), ct, rimea_grid)
    sub = rimea_grid.sub_xy
    mine = np.hypot(*(sub - a).T) < 1.0
    c = int(np.argmin(np.hypot(*(rimea_grid.centres - a).T)))
    in_c = mine & (rimea_grid.sub_cell == c)
    expect = 300.0 * in_c.sum() / mine.sum() / 0.25
    assert in_c.sum() == 25 and 300 < mine.sum() < 320        # about π / 0.01
    assert field_at(fields, rimea_grid, 0.3, *a, C.CONTACT_PER_AREA) == pytest.approx(expect, rel=1e-12)
    assert field_at(fields, rimea_grid, 0.3, *a, C.DENSITY) == pytest.approx(25 / mine.sum() / 0.25, rel=1e-12)
    assert field_at(fields, rimea_grid, 0.3, *b, C.CONTACT_PER_AREA) == 0.0
    assert fields[fields[C.T] == 0.6][C.CONTACT_PER_AREA].isna().all()


def test_worst_cell_is_where_the_crowd_is(rimea_grid):
    """A dense, jostling, pressed block in the north-east corner and a few walkers
    elsewhere: every field's worst cell lies in the block, its time series is that cell's
    rows, and its maximum is crowd_fields.csv's value there."""
    block = lattice(24.2, 28.0, 14.2, 18.0, 0.42)
    walkers = np.array([[3.0, 3.0], [8.0, 12.0], [15.0, 4.0]])
    xy = np.vstack((block, walkers))
    nb = len(block)
    rng = np.random.default_rng(3)
    samples, cts = [], []
    for k in range(12):
        vel = np.zeros((len(xy), 2))
        vel[:nb] = rng.normal(0.0, 1.0, (nb, 2))           # the block jostles
        vel[nb:] = [0.8, 0.0]                                # the walkers walk at 0.8 m/s
        pos = xy.copy()
        pos[nb:] += 0.1 * k * np.array([0.8, 0.0])
        vel[:nb] *= 2.0 / np.maximum(np.hypot(*vel[:nb].T), 1.0)[:, None]   # fast, at most 2 m/s
        samples.append((0.1 * k, pos, vel))
        f = np.r_[np.full(nb, 900.0), np.zeros(3)]
        cts.append(pd.DataFrame({C.T: 0.1 * k, C.AGENT: np.arange(len(xy)), C.F_CONTACT: f}))
    fields = F.compute_crowd_fields(frame(samples), pd.concat(cts), rimea_grid)
    maxima = F.compute_field_maxima(fields, rimea_grid.cells())
    assert list(maxima.columns) == C.FIELD_MAXIMA_COLUMNS and len(maxima) == len(rimea_grid.cells())
    worst = F.compute_worst_cell(fields, maxima)
    assert list(worst.columns) == C.WORST_CELL_COLUMNS
    assert sorted(worst[C.FIELD].unique()) == sorted(C.FIELDS)
    for name in C.FIELDS:
        w = worst[worst[C.FIELD] == name]
        x, y = w[C.X].iloc[0], w[C.Y].iloc[0]
        assert 23.2 <= x <= 29.0 and 13.2 <= y <= 19.0, (name, x, y)   # the block and its 1 m cut-off
        assert len(w) == 12 and w[C.CELL].nunique() == 1
        cell = int(w[C.CELL].iloc[0])
        rows = fields[fields[C.CELL] == cell].sort_values(C.T)
        np.testing.assert_array_equal(w[C.VALUE].to_numpy(), rows[name].to_numpy())
        top = maxima[name].max()
        assert np.nanmax(w[C.VALUE]) == top == float(maxima[maxima[C.CELL] == cell][name].iloc[0])
    # the run's path (compute_run_fields): the same tables, holding the fields or computing twice
    ct = pd.concat(cts)
    for limit in (10 ** 9, 0):
        m2, w2 = F.compute_run_fields(frame(samples), ct, rimea_grid, max_values=limit)
        pd.testing.assert_frame_equal(m2, maxima)
        pd.testing.assert_frame_equal(w2, worst)


def test_plots_write_pngs(tmp_path, rimea_grid):
    scene = load_scene(RIMEA9)
    xy = lattice(24.2, 28.0, 14.2, 18.0, 0.42)
    vel = [np.tile([0.3 * (k % 2), 0.0], (len(xy), 1)) for k in range(3)]
    fields = F.compute_crowd_fields(frame([(0.5 * k, xy, vel[k]) for k in range(3)]), None, rimea_grid)
    maxima = F.compute_field_maxima(fields, rimea_grid.cells())
    worst = F.compute_worst_cell(fields, maxima)
    a = F.plot_crowd_fields(scene, rimea_grid, maxima, tmp_path / "f.png")
    b = F.plot_worst_cell(worst, tmp_path / "w.png")
    for p in (a, b):
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    img = F.field_image(maxima, rimea_grid, C.DENSITY)
    assert img.shape == (rimea_grid.ny, rimea_grid.nx) == (40, 60)
    assert img.mask.sum() == 0 and float(img.max()) == maxima[C.DENSITY].max()


def test_forces_option_records_trajectories_at_the_same_interval():
    from evac.cli import build_run, parser
    scene = os.path.join(STUDY_SCENES, "dense_room_half.toml")
    run = build_run(scene, parser().parse_args(["simulate", scene, "--out", "x", "--forces", "0.2"]))[1]
    assert (run.forces_every, run.trajectories_every) == (0.2, 0.2)
    run = build_run(scene, parser().parse_args(["simulate", scene, "--out", "x", "--forces", "0.2",
                                                "--trajectories", "0.5"]))[1]
    assert (run.forces_every, run.trajectories_every) == (0.2, 0.5)
    run = build_run(scene, parser().parse_args(["simulate", scene, "--out", "x"]))[1]
    assert (run.forces_every, run.trajectories_every) == (0.0, 0.0)


@pytest.mark.yade
def test_dense_run_through_the_cli_writes_the_crowd_fields(tmp_path, capsys):
    """``simulate dense_room_half --t-max 4 --forces 0.1`` (30 evacuees at 2.5 /m² in a
    4 m x 3 m room): contacts.csv, trajectories.csv at 0.1 s, run.json's crowd_forces and
    the four crowd files; the pressure field's maximum is run.json's peak pressure (same
    grid, window and samples: 0.908 1/s² at (1.25, 2.25) m, t = 3.7 s, measured). Then
    ``crowd`` without contacts.csv or trajectories.csv fails, naming --forces."""
    from evac.cli import main
    from evac.run import rundir
    out = tmp_path / "run"
    scene = os.path.join(STUDY_SCENES, "dense_room_half.toml")
    rc = main(["simulate", scene, "--out", str(out), "--t-max", "4", "--forces", "0.1"])
    assert rc == 0
    assert "crowd fields, max over the run" in capsys.readouterr().out
    for name in (rundir.CONTACTS_CSV, rundir.TRAJECTORIES_CSV, rundir.CROWD_FIELDS_CSV,
                 rundir.CROWD_WORST_CELL_CSV, rundir.CROWD_FIELDS_PNG, rundir.CROWD_WORST_CELL_PNG):
        assert (out / name).is_file(), name
    meta = json.loads((out / rundir.RUN_JSON).read_text())
    assert meta["run"]["trajectories_every"] == 0.1
    tr = pd.read_csv(out / rundir.TRAJECTORIES_CSV)
    assert np.diff(np.unique(tr[C.T])) == pytest.approx(0.1)
    mx = pd.read_csv(out / rundir.CROWD_FIELDS_CSV)
    assert list(mx.columns) == C.FIELD_MAXIMA_COLUMNS
    assert mx[C.CELL_AREA].sum() == pytest.approx(12.0)          # the 4 m x 3 m room
    pp = meta["crowd_forces"]["peak_pressure"]
    top = mx.loc[mx[C.PRESSURE].idxmax()]
    assert top[C.PRESSURE] == pytest.approx(pp["P_per_s2"], rel=1e-9)
    assert (top[C.X], top[C.Y]) == (pp["x"], pp["y"])
    assert 2.5 < mx[C.DENSITY].max() < 8.0 and mx[C.CONTACT_PER_AREA].max() > 0
    worst = pd.read_csv(out / rundir.CROWD_WORST_CELL_CSV)
    assert sorted(worst[C.FIELD].unique()) == sorted(C.FIELDS)
    # ./run.sh crowd again, at 0.25 m, then without the inputs
    assert main(["crowd", str(out), "--cell", "0.25"]) == 0
    assert len(pd.read_csv(out / rundir.CROWD_FIELDS_CSV)) == 16 * 12
    os.remove(out / rundir.CONTACTS_CSV)
    assert main(["crowd", str(out)]) == 2
    assert "--forces" in capsys.readouterr().err
    os.remove(out / rundir.TRAJECTORIES_CSV)
    assert main(["crowd", str(out)]) == 2
    err = capsys.readouterr().err
    assert "no trajectories.csv" in err and "--forces" in err
