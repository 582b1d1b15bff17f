"""``./run.sh import-dxf`` (docs/model.md §8 "Importing a DXF"): a DXF made here
with ezdxf imports to a scene that loads and runs; --scale; every refusal's message."""
from __future__ import annotations

import json
import math
import os
import subprocess

import numpy as np
import pytest

from conftest import ROOT, RUN_SH
from evac import cli
from evac.model.scene import load_scene
from evac.workflows import import_dxf as imp

ezdxf = pytest.importorskip("ezdxf")

# an L-shaped hall (m) with a slanted edge (12, 5)-(9, 8), a 1 m square pillar
HALL = [(0, 0), (12, 0), (12, 5), (9, 8), (5, 8), (5, 12), (0, 12)]
PILLAR = [(2, 2), (3, 2), (3, 3), (2, 3)]
SLANT = ((11, 6), (10, 7))      # on the slanted edge: 1.414 m, normal (1, 1)/sqrt(2)
WEST = ((0, 10), (0, 11.2))     # in the west wall: 1.2 m, normal (-1, 0)


def hall_area() -> float:
    x, y = np.array(HALL, dtype=float).T
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y)) - 1.0


def make_dxf(path, unit: float = 1.0, *, insunits: int = 6, walls="WALLS", exits="EXITS",
             exit_lines=(SLANT, WEST), extra=None, pillar=True, offset=0.0):
    """The hall drawn in units of ``unit`` m per DXF unit (1000 per m: mm), the exit lines
    ``offset`` m outside the walls (perpendicular)."""
    doc = ezdxf.new("R2010")
    doc.header["$INSUNITS"] = insunits
    msp = doc.modelspace()
    k = 1.0 / unit
    msp.add_lwpolyline([(x * k, y * k) for x, y in HALL], close=True, dxfattribs={"layer": walls})
    if pillar:
        # as an old-style POLYLINE whose last vertex repeats the first (no closed flag)
        msp.add_polyline2d([(x * k, y * k) for x, y in PILLAR + PILLAR[:1]], dxfattribs={"layer": walls})
    normals = {SLANT: (1 / math.sqrt(2), 1 / math.sqrt(2)), WEST: (-1.0, 0.0)}
    for a, b in exit_lines:
        n = normals.get((a, b), (0.0, 0.0))
        msp.add_line(((a[0] + offset * n[0]) * k, (a[1] + offset * n[1]) * k),
                     ((b[0] + offset * n[0]) * k, (b[1] + offset * n[1]) * k), dxfattribs={"layer": exits})
    if extra:
        extra(msp, k)
    doc.saveas(str(path))
    return str(path)


def run_import(*args):
    return subprocess.run([RUN_SH, "import-dxf", *map(str, args)], cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.yade
def test_hall_imports_to_the_scene(tmp_path):
    dxf = make_dxf(tmp_path / "hall.dxf")
    out = tmp_path / "hall.toml"
    r = run_import(dxf, "--walls", "WALLS", "--exits", "exits", "--out", out)
    assert r.returncode == 0, r.stderr
    text = out.read_text()
    assert "$INSUNITS is 6 (metres)" in text and "hall.dxf" in text.splitlines()[0]
    s = load_scene(out)
    assert s.name == "hall" and s.floor_plan
    assert len(s.areas) == 1 and len(s.obstacles) == 1
    assert sorted(s.obstacles[0][0]) == sorted(map(tuple, map(lambda p: tuple(map(float, p)), PILLAR)))
    assert s.walkable_area == pytest.approx(hall_area())
    assert s.count == round(imp.DENSITY * hall_area()) == 55
    e1, e2 = s.exits
    # E1 at angle ~45 deg round the centroid (about (5.2, 5.0)), E2 at ~126 deg
    assert [e.name for e in s.exits] == ["E1", "E2"]
    assert (e1.x, e1.y) == pytest.approx((10.5, 6.5)) and e1.width == pytest.approx(math.sqrt(2))
    assert e1.normal == pytest.approx((1 / math.sqrt(2), 1 / math.sqrt(2)))
    assert (e2.x, e2.y) == pytest.approx((0.0, 10.6)) and e2.width == pytest.approx(1.2)
    assert e2.normal == pytest.approx((-1.0, 0.0))
    assert s.spawns[0].shape is not None   # a polygon spawn region: the whole outline


@pytest.mark.yade
def test_mm_plan_with_scale_gives_the_same_scene(tmp_path):
    """Drawn in mm, exit lines 30 mm outside the walls: --scale 0.001 (metres per DXF unit)
    gives the same scene as the plan in m (the exits snapped onto the walls)."""
    m = make_dxf(tmp_path / "hall.dxf")
    os.makedirs(tmp_path / "mm")
    mm = make_dxf(tmp_path / "mm" / "hall.dxf", unit=0.001, insunits=4, offset=0.03)
    assert run_import(m, "--walls", "WALLS", "--exits", "EXITS", "--out", tmp_path / "m.toml").returncode == 0
    r = run_import(mm, "--walls", "WALLS", "--exits", "EXITS", "--scale", "0.001",
                   "--out", tmp_path / "mm.toml")
    assert r.returncode == 0, r.stderr
    a, b = load_scene(tmp_path / "m.toml").to_dict(), load_scene(tmp_path / "mm.toml").to_dict()
    assert a.pop("path") != b.pop("path")
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert "4 (millimetres)" in (tmp_path / "mm.toml").read_text()
    # without --scale the header says which scale $INSUNITS implies (and the plan is 12 km wide)
    assert "--scale 0.001" in imp.scene_text(
        imp.plan_of([("p", HALL, True, False)], [("l", list(WEST), False, False)]),
        source="x.dxf", walls="W", exits="E", scale=1.0, insunits=4, name="x")


@pytest.mark.slow     # over 30 s
@pytest.mark.yade
def test_imported_scene_runs_and_nobody_leaves_the_area(tmp_path):
    from evac import columns as C
    from evac.model.geometry import ExitLines
    import pandas as pd
    dxf = make_dxf(tmp_path / "hall.dxf")
    out = tmp_path / "hall.toml"
    assert run_import(dxf, "--walls", "WALLS", "--exits", "EXITS", "--out", out).returncode == 0
    text = out.read_text().replace("count = 55 ", "count = 12 ").replace("t_max = 120.0", "t_max = 40.0")
    out.write_text(text)
    run = tmp_path / "run"
    r = subprocess.run([RUN_SH, "simulate", str(out), "--out", str(run), "--trajectories", "0.2"],
                       cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    meta = json.loads((run / "run.json").read_text())
    assert meta["status"] == "completed" and meta["evacuated"] == 12
    s = load_scene(out)
    ex = pd.read_csv(run / C.EXITS_CSV, dtype={C.EXIT: str}).set_index(C.EXIT)[C.EVACUATED]
    assert ex.sum() == 12
    xy = pd.read_csv(run / C.TRAJECTORIES_CSV)[[C.X, C.Y]].to_numpy()
    ok = s.inside(xy) | (ExitLines(s.exits).first_crossed(xy) >= 0)
    assert ok.all(), xy[~ok][:5]


# ---------------------------------------------------------------- the conversion (no files)

def test_rules_order_nesting_touching_outlines():
    # two touching outlines (a room and a corridor sharing an edge) are two [[areas]]; a ring
    # inside one of them is an obstacle; exits ordered counter-clockwise from east
    room = [(0, 0), (10, 0), (10, 10), (0, 10)]
    corridor = [(10, 4), (20, 4), (20, 6), (10, 6)]
    rings = [("room", room, True, False), ("corr", corridor, True, False),
             ("pillar", [(4, 4), (5, 4), (5, 5), (4, 5)], True, False)]
    # angles from the centroid (6.6, 5.0), counter-clockwise from east in [0, 360): north
    # ~120 deg, south ~232 deg, east (the centroid is a little above it) ~360 deg
    lines = [("south", [(2, 0), (3.5, 0)], False, False),
             ("east", [(20, 4.5), (20, 5.5)], False, False),
             ("north", [(3, 10.04), (4.5, 9.97)], False, False)]
    p = imp.plan_of(rings, lines)
    assert [lab for lab, _ in p["areas"]] == ["room", "corr"] and [lab for lab, _ in p["obstacles"]] == ["pillar"]
    assert [(n, lab) for n, lab, _ in p["exits"]] == [("E1", "north"), ("E2", "south"), ("E3", "east")]
    assert p["centroid"] == pytest.approx(((100 * 5 + 20 * 15 - 4.5) / 119, (100 * 5 + 20 * 5 - 4.5) / 119))
    assert sorted(p["exits"][0][2]) == [(3.0, 10.0), (4.5, 10.0)]      # snapped onto the wall
    assert p["area"] == pytest.approx(100 + 20 - 1)


def test_exit_line_overhanging_a_corner_is_clipped_to_the_edge():
    rings = [("room", [(0, 0), (10, 0), (10, 10), (0, 10)], True, False)]
    p = imp.plan_of(rings, [("l", [(8.5, 0.0), (10.05, 0.0)], False, False)])
    assert p["exits"][0][2] == ((8.5, 0.0), (10.0, 0.0))


# ---------------------------------------------------------------- refusals

def _main(capsys, *argv):
    rc = cli.main(["import-dxf", *map(str, argv)])
    return rc, capsys.readouterr().err


@pytest.mark.yade
def test_refusals_through_run_sh_exit_code_2(tmp_path):
    r = run_import(tmp_path / "nope.dxf", "--walls", "W", "--exits", "E", "--out", tmp_path / "s.toml")
    assert r.returncode == 2 and "no such file" in r.stderr and "Fix:" in r.stderr
    assert not (tmp_path / "s.toml").exists()


@pytest.mark.parametrize("case, argv, pattern", [
    ("layer", ("--walls", "MURS", "--exits", "EXITS"),
     r"--walls MURS: .* no entity on layer 'MURS'; its layers are: EXITS, WALLS\. Fix"),
    ("exits_layer", ("--walls", "WALLS", "--exits", "DOORS"), r"--exits DOORS: .*its layers are: EXITS, WALLS"),
    ("scale", ("--walls", "WALLS", "--exits", "EXITS", "--scale", "0"), r"--scale 0.0: must be a positive"),
])
def test_option_refusals(tmp_path, capsys, case, argv, pattern):
    import re
    dxf = make_dxf(tmp_path / "hall.dxf")
    rc, err = _main(capsys, dxf, *argv, "--out", tmp_path / "s.toml")
    assert rc == 2 and re.search(pattern, err), err
    assert not (tmp_path / "s.toml").exists()


def _refused(tmp_path, capsys, pattern, **kw):
    import re
    dxf = make_dxf(tmp_path / "p.dxf", **kw)
    rc, err = _main(capsys, dxf, "--walls", "WALLS", "--exits", "EXITS", "--out", tmp_path / "s.toml")
    assert rc == 2 and re.search(pattern, err), err
    assert "Fix:" in err and not (tmp_path / "s.toml").exists()
    assert [f for f in os.listdir(tmp_path) if f.endswith(".toml")] == []   # no temporary left


def test_no_closed_polyline(tmp_path, capsys):
    def open_walls(msp, k):
        msp.add_line((0, 0), (12, 0), dxfattribs={"layer": "WALLS"})
        msp.add_lwpolyline([(0, 0), (0, 12), (5, 12)], dxfattribs={"layer": "WALLS"})
    doc_kw = dict(walls="OTHER", extra=open_walls, pillar=False)
    _refused(tmp_path, capsys, r"--walls WALLS: no closed polyline on layer 'WALLS' \(found 2 open "
             r"polyline\(s\) or LINE\(s\)\)\. Fix: draw the outline", **doc_kw)


def test_no_exit_lines(tmp_path, capsys):
    _refused(tmp_path, capsys, r"--exits EXITS: no LINE \(or 2-vertex polyline\) on layer 'EXITS'",
             exit_lines=(), extra=lambda msp, k: msp.add_circle((3, 3), 1, dxfattribs={"layer": "EXITS"}))


def test_exit_off_the_walls(tmp_path, capsys):
    _refused(tmp_path, capsys, r"--exits EXITS: LINE #\w+ from \(6, 6\) to \(7, 6\) m is not on a wall: "
             r"it is 2 m from the nearest straight edge of the outline \(its farther end; tolerance 0.1 m\)",
             exit_lines=(SLANT, ((6, 6), (7, 6))))


def test_exit_across_a_corner(tmp_path, capsys):
    _refused(tmp_path, capsys, r"LINE #\w+ from \(11, 0\) to \(12, 1\) m spans a corner of the outline",
             exit_lines=(((11, 0), (12, 1)),))


def test_exit_on_the_pillar(tmp_path, capsys):
    _refused(tmp_path, capsys, r"lies on an obstacle's outline", exit_lines=(((2, 2), (3, 2)),))


def test_bulges_are_refused(tmp_path, capsys):
    def arc(msp, k):
        msp.add_lwpolyline([(6, 1, 0, 0, 0.5), (7, 1, 0, 0, 0.5), (7, 2, 0, 0, 0), (6, 2, 0, 0, 0)],
                           format="xyseb", close=True, dxfattribs={"layer": "WALLS"})
    _refused(tmp_path, capsys, r"--walls WALLS: LWPOLYLINE #\w+ has arc segments \(bulges\), starting at "
             r"\(6, 1\).*Fix: flatten the arcs", extra=arc)


def test_disjoint_outlines(tmp_path, capsys):
    _refused(tmp_path, capsys, r"make 2 separate walkable areas; a scene is one connected area",
             extra=lambda msp, k: msp.add_lwpolyline([(20, 0), (25, 0), (25, 5), (20, 5)], close=True,
                                                     dxfattribs={"layer": "WALLS"}))


def test_loader_refusal_is_passed_on(tmp_path, capsys):
    # a pillar 0.2 m from the west wall: narrower than an evacuee, the loader's check
    _refused(tmp_path, capsys, r"the imported plan is not a valid scene: obstacles\[1\]: the gap of 0.2 m",
             extra=lambda msp, k: msp.add_lwpolyline([(0.2, 5), (1, 5), (1, 6), (0.2, 6)], close=True,
                                                     dxfattribs={"layer": "WALLS"}))


def test_existing_out_is_not_overwritten(tmp_path, capsys):
    dxf = make_dxf(tmp_path / "hall.dxf")
    (tmp_path / "s.toml").write_text("# my edits\n")
    rc, err = _main(capsys, dxf, "--walls", "WALLS", "--exits", "EXITS", "--out", tmp_path / "s.toml")
    assert rc == 2 and "--out" in err and "the file exists" in err
    assert (tmp_path / "s.toml").read_text() == "# my edits\n"


def test_not_a_dxf(tmp_path, capsys):
    (tmp_path / "p.dxf").write_text("hello\n")
    rc, err = _main(capsys, tmp_path / "p.dxf", "--walls", "W", "--exits", "E", "--out", tmp_path / "s.toml")
    assert rc == 2 and "not a DXF file ezdxf can read" in err
