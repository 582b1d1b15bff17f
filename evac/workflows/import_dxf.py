"""``./run.sh import-dxf PLAN.dxf --walls LAYER --exits LAYER [--scale S] --out scene.toml``:
a CAD floor plan to a floor-plan scene (docs/model.md §8 "Floor plans", "Importing a DXF").

ezdxf (Debian's python3-ezdxf; only API common to 0.18 and 1.x) reads the file in
:func:`read_dxf`; :func:`plan_of` is the conversion, pure (lists of vertices in, scene data
out; the tests call it without files); :func:`scene_text` writes the TOML by hand (no TOML
writer in Python 3.11's standard library). The rules:

* walls layer: every closed polyline (LWPOLYLINE or 2D POLYLINE with the closed flag, or
  whose last vertex equals its first) is a ring; coordinates times ``--scale``. Rings by
  decreasing area: one inside the areas kept so far is an obstacle (``[[obstacles]]``),
  any other an outline (``[[areas]]``); the outlines must make one connected area
  (touching or overlapping outlines are united by the loader; disjoint ones are refused).
  Arcs (bulges) are refused: flatten them in the CAD program.
* exits layer: every LINE and 2-vertex polyline is an exit; both ends must lie within
  ``SNAP_TOL`` m of one straight outer edge of the walkable area; they are projected onto
  it (and clipped to the edge's ends). Exits are named E1, E2, ... counter-clockwise by
  the angle of their centre seen from the walkable area's centroid, from east (+x).
* the scene: ``[population] count`` = ``DENSITY`` per m^2 of walkable area (a placeholder),
  ``t_max`` = ``T_MAX`` s or, for large plans, twice the bounding box's diagonal walked at
  0.8 m/s (rounded up to 10 s), one ``[[spawn]]`` polygon covering the whole area.

The result is checked with the loader (load_scene) before it is written; every refusal is
a :class:`DxfError` (exit code 2) naming the option and the fix, and nothing is written.
"""
from __future__ import annotations

import math
import os
import sys
import tempfile

from ..model import floorplan as fp
from ..model.scene import SceneError, load_scene

SNAP_TOL = 0.1        # m (after --scale): an exit line's ends may lie this far from a wall edge
CLOSE_TOL = 1e-6      # DXF units: a polyline whose last vertex is this near its first is closed
DENSITY = 0.5         # evacuees per m^2 of walkable area, the placeholder count
T_MAX = 120.0         # s, the time limit written (more for large plans, module docstring)
SLOW = 0.8            # m/s, the slowest free speed (ModelParams.v0_min) for the t_max rule
INSUNITS = {0: "unitless", 1: "inches", 2: "feet", 3: "miles", 4: "millimetres",
            5: "centimetres", 6: "metres", 7: "kilometres", 8: "microinches", 9: "mils",
            10: "yards", 14: "decimetres"}
TO_METRES = {1: 0.0254, 2: 0.3048, 4: 0.001, 5: 0.01, 6: 1.0, 7: 1000.0, 10: 0.9144, 14: 0.1}


class DxfError(SceneError):
    """A DXF file that cannot be imported; the message names the option and the fix."""


def _g(v: float) -> str:
    """A coordinate for the TOML file: up to 1e-6 m, no trailing zeros."""
    s = f"{v:.6f}".rstrip("0").rstrip(".")
    return "0" if s in ("-0", "") else s


# ----------------------------------------------------------------------------- reading

def read_dxf(path: str, walls: str, exits: str) -> dict:
    """The entities of the DXF file ``path`` on layers ``walls`` and ``exits`` (layer names
    compare case-insensitively, as in CAD programs): ``rings`` and ``lines`` as lists of
    (label, [(x, y), ...], closed, bulged) in DXF units (world coordinates), ``skipped``
    (what else is on the walls layer), ``layers`` (every layer with entities), ``insunits``."""
    try:
        import ezdxf
        from ezdxf.math import OCS
    except ImportError:
        raise DxfError("import-dxf needs ezdxf. Fix: sudo apt-get install python3-ezdxf "
                       "(./run.sh installs it with the other Debian packages)") from None
    if not os.path.isfile(path):
        raise DxfError(f"{path}: no such file. Fix: give the path of an existing DXF file "
                       "(in the CAD program: save as / export DXF)")
    try:
        doc = ezdxf.readfile(path)
    except Exception as e:   # IOError, DXFStructureError, ... (they differ between versions)
        raise DxfError(f"{path}: not a DXF file ezdxf can read ({type(e).__name__}: {e}). Fix: "
                       "export the plan from the CAD program as DXF (ASCII, any version)") from None
    msp = doc.modelspace()
    layers: dict[str, str] = {}
    for e in msp:
        name = e.dxf.get("layer", "0")
        layers.setdefault(name.upper(), name)
    units = doc.header.get("$INSUNITS", None)
    out = {"rings": [], "lines": [], "skipped": [], "layers": sorted(layers.values()),
           "insunits": None if units is None else int(units)}

    def wcs(e, pts):
        ex = e.dxf.get("extrusion", (0.0, 0.0, 1.0))
        if tuple(float(c) for c in ex) == (0.0, 0.0, 1.0):
            return [(float(p[0]), float(p[1])) for p in pts]
        ocs = OCS(ex)
        return [(float(q[0]), float(q[1]))
                for q in (ocs.to_wcs((p[0], p[1], p[2] if len(p) > 2 else 0.0)) for p in pts)]

    for e in msp:
        layer = e.dxf.get("layer", "0").upper()
        kind = e.dxftype()
        if layer not in (walls.upper(), exits.upper()):
            continue
        label = f"{kind} #{e.dxf.handle}"
        if kind == "LINE":
            a, b = e.dxf.start, e.dxf.end
            item = (label, [(float(a[0]), float(a[1])), (float(b[0]), float(b[1]))], False, False)
        elif kind == "LWPOLYLINE":
            pts = e.get_points("xyb")
            elev = float(e.dxf.get("elevation", 0.0))
            item = (label, wcs(e, [(p[0], p[1], elev) for p in pts]), bool(e.closed),
                    any(abs(p[2]) > 0 for p in pts))
        elif kind == "POLYLINE" and not (e.is_polygon_mesh or e.is_poly_face_mesh):
            vs = list(e.vertices)
            pts = [v.dxf.location for v in vs]
            if e.is_2d_polyline:
                pts = wcs(e, [(p[0], p[1], p[2]) for p in pts])
            else:
                pts = [(float(p[0]), float(p[1])) for p in pts]
            item = (label, pts, bool(e.is_closed),
                    any(abs(float(v.dxf.get("bulge", 0.0))) > 0 for v in vs))
        else:
            if layer == walls.upper():
                out["skipped"].append(kind)
            continue
        if layer == walls.upper():
            out["rings"].append(item)
        if layer == exits.upper():
            out["lines"].append(item)
    for opt, name in (("--walls", walls), ("--exits", exits)):
        if name.upper() not in layers:
            raise DxfError(f"{opt} {name}: {path} has no entity on layer '{name}'; its layers are: "
                           f"{', '.join(out['layers']) or '(none)'}. Fix: give {opt} one of those "
                           "(layer names compare case-insensitively)")
    return out


# ----------------------------------------------------------------------------- conversion

def plan_of(rings, lines, scale: float = 1.0, *, walls: str = "WALLS", exits: str = "EXITS",
            skipped=()) -> dict:
    """Scene data of a floor plan (module docstring for the rules): ``rings`` and ``lines``
    as :func:`read_dxf` gives them. Returns ``areas`` and ``obstacles`` (lists of (label,
    ring in m)), ``exits`` (list of (name, label, ((x0, y0), (x1, y1)))), ``spawn`` (the
    scene keys of the spawn region), ``area`` (m^2), ``count``, ``t_max``, ``notes``."""
    import shapely.geometry as g
    if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
        raise DxfError(f"--scale {scale}: must be a positive number (metres per DXF unit). Fix: "
                       "--scale 0.001 for a plan drawn in mm, 0.01 in cm, 1 in m")
    notes = []
    closed = []
    opened = 0
    for label, pts, is_closed, bulged in rings:
        if len(pts) >= 3 and not is_closed and math.dist(pts[0], pts[-1]) <= CLOSE_TOL:
            is_closed, pts = True, pts[:-1]
        if not is_closed or len(pts) < 3:
            opened += 1
            continue
        if bulged:
            raise DxfError(f"--walls {walls}: {label} has arc segments (bulges), starting at "
                           f"({pts[0][0]:g}, {pts[0][1]:g}); the importer takes straight edges only. "
                           "Fix: flatten the arcs into line segments in the CAD program (e.g. "
                           "convert the arc to a polyline of short segments) and export again")
        closed.append((label, [(x * scale, y * scale) for x, y in pts]))
    what = ", ".join(([f"{opened} open polyline(s) or LINE(s)"] if opened else [])
                     + [f"{skipped.count(k)} {k}" for k in sorted(set(skipped))])
    if what:
        notes.append(f"ignored on layer {walls}: {what} (only closed polylines are read)")
    if not closed:
        raise DxfError(f"--walls {walls}: no closed polyline on layer '{walls}'"
                       + (f" (found {what})" if what else "") +
                       ". Fix: draw the outline of the walkable area (and each obstacle) as one closed "
                       "polyline on that layer (LWPOLYLINE or POLYLINE with 'closed' set; join wall "
                       "lines into one polyline), or name the layer that has them with --walls")
    polys = []
    for label, ring in closed:
        p = g.Polygon(ring)
        if not p.is_valid or p.area <= 0:
            raise DxfError(f"--walls {walls}: {label} (from ({ring[0][0]:g}, {ring[0][1]:g}) m) is not a "
                           "simple polygon (its edges cross or touch, or it has no area). Fix: redraw it "
                           "so that no two of its edges cross")
        polys.append((label, ring, p))
    polys.sort(key=lambda t: -t[2].area)
    areas, obstacles, union = [], [], None
    for label, ring, p in polys:
        if union is not None and union.buffer(1e-9).covers(p):
            obstacles.append((label, ring))
        else:
            areas.append((label, ring))
            union = p if union is None else union.union(p)
    parts = fp.parts_of(union)
    if len(parts) > 1:
        raise DxfError(f"--walls {walls}: the outlines {', '.join(lab for lab, _ in areas)} make "
                       f"{len(parts)} separate walkable areas; a scene is one connected area. Fix: "
                       "join them (let the outlines overlap or share an edge, e.g. draw the corridor "
                       "between them), or import each part from its own DXF file")
    whole = fp.walkable([(r,) for _, r in areas], (), [(r,) for _, r in obstacles])
    wparts = fp.parts_of(whole)
    if len(wparts) != 1:
        raise DxfError(f"--walls {walls}: the obstacles cut the walkable area into {len(wparts)} parts. "
                       "Fix: leave a way round every obstacle")
    floor = fp.Floor(fp.shape_of_polygon(wparts[0]))
    c = wparts[0].centroid
    cx, cy = float(c.x), float(c.y)

    segs = []
    for label, pts, is_closed, _ in lines:
        if len(pts) != 2 or is_closed:
            raise DxfError(f"--exits {exits}: {label} has {len(pts)} vertices; an exit is one straight "
                           "line across the opening. Fix: draw each exit as a LINE (or a 2-vertex "
                           "polyline) along the outer wall, from one side of the opening to the other")
        a, b = [(x * scale, y * scale) for x, y in pts]
        segs.append((label, snap(floor, a, b, label, exits)))
    if not segs:
        raise DxfError(f"--exits {exits}: no LINE (or 2-vertex polyline) on layer '{exits}'. Fix: draw "
                       "each exit as a line along the outer wall across the opening, on that layer, or "
                       "name the layer that has them with --exits")

    def angle(s):
        (x0, y0), (x1, y1) = s[1]
        return math.atan2(0.5 * (y0 + y1) - cy, 0.5 * (x0 + x1) - cx) % (2 * math.pi)
    segs.sort(key=angle)
    named = [(f"E{i + 1}", label, seg) for i, (label, seg) in enumerate(segs)]

    outline = fp.parts_of(fp.walkable([(r,) for _, r in areas], (), ()))[0]
    area = float(wparts[0].area)
    x0, y0, x1, y1 = outline.bounds
    diag = math.hypot(x1 - x0, y1 - y0)
    t_max = max(T_MAX, 10.0 * math.ceil(2.0 * diag / SLOW / 10.0))
    return {"areas": areas, "obstacles": obstacles, "exits": named,
            "spawn": fp.shape_dict(fp.shape_of_polygon(outline)), "area": area,
            "count": max(1, int(round(DENSITY * area))), "t_max": t_max, "notes": notes,
            "centroid": (cx, cy)}


def snap(floor, a, b, label: str, exits: str = "EXITS"):
    """The exit line a-b (m) projected onto the outer edge of ``floor`` nearest to both its
    ends (each within ``SNAP_TOL`` m of that edge), clipped to the edge's ends."""
    P0, P1 = floor.segments
    ne = floor.exterior_edges
    best = None
    for j in range(len(P0)):
        da = float(fp.segment_distance(P0[j:j + 1], P1[j:j + 1], a[0], a[1]))
        db = float(fp.segment_distance(P0[j:j + 1], P1[j:j + 1], b[0], b[1]))
        d = max(da, db)
        if best is None or d < best[0]:
            best = (d, j)
    d, j = best
    where = f"{label} from ({a[0]:g}, {a[1]:g}) to ({b[0]:g}, {b[1]:g}) m"
    ends = [float(fp.segment_distance(P0[:ne], P1[:ne], *pt).min()) for pt in (a, b)]
    if d > SNAP_TOL and max(ends) <= SNAP_TOL:
        raise DxfError(f"--exits {exits}: {where} spans a corner of the outline (its ends are on "
                       "two different edges). Fix: an exit lies along one straight wall; draw one "
                       "line per wall, away from the corner")
    if d > SNAP_TOL:
        raise DxfError(f"--exits {exits}: {where} is not on a wall: it is {d:.3g} m from the "
                       f"nearest straight edge of the outline (its farther end; tolerance {SNAP_TOL:g} m). Fix: draw "
                       "it along an outer wall of the walls layer's outline, from one side of the "
                       "opening to the other (check --scale)")
    if j >= ne:
        raise DxfError(f"--exits {exits}: {where} lies on an obstacle's outline, not on the outer "
                       "wall. Fix: put exits on the outline of the walkable area")
    p, q = P0[j], P1[j]
    u = (q - p) / math.hypot(*(q - p))
    L = float(math.hypot(*(q - p)))
    s = sorted(min(max(float((pt[0] - p[0]) * u[0] + (pt[1] - p[1]) * u[1]), 0.0), L) for pt in (a, b))
    if s[1] - s[0] <= 1e-9:
        raise DxfError(f"--exits {exits}: {where} has no length along the wall it is on. Fix: draw "
                       "it along the wall, across the opening")
    e0, e1 = p + s[0] * u, p + s[1] * u
    return (float(e0[0]), float(e0[1])), (float(e1[0]), float(e1[1]))


# ----------------------------------------------------------------------------- writing

def scene_text(plan: dict, *, source: str, walls: str, exits: str, scale: float,
               insunits: int | None, name: str) -> str:
    """The scene file (TOML, written by hand) of :func:`plan_of`'s ``plan``, with a
    header saying where it came from and what to edit."""
    def ring(r):
        return "[" + ", ".join(f"[{_g(x)}, {_g(y)}]" for x, y in r) + "]"
    units = "not set" if insunits is None else f"{insunits} ({INSUNITS.get(insunits, 'unknown')})"
    L = [f"# Imported from {source} by ./run.sh import-dxf (docs/model.md §8 \"Floor plans\").",
         f"# Walls layer '{walls}': {len(plan['areas'])} outline(s), {len(plan['obstacles'])} obstacle(s); "
         f"exits layer '{exits}': {len(plan['exits'])} exit(s).",
         f"# Coordinates: DXF units x --scale {scale:g} = metres; the file's $INSUNITS is {units}."]
    if insunits in TO_METRES and abs(TO_METRES[insunits] - scale) > 1e-12 * max(1.0, scale):
        L.append(f"#   (that unit would be --scale {TO_METRES[insunits]:g}: check the sizes below)")
    L += [f"# Exits named E1, E2, ... counter-clockwise round the area's centroid "
          f"({_g(plan['centroid'][0])}, {_g(plan['centroid'][1])}), from east; snapped onto the wall.",
          f"# Edit: [population] count (a placeholder: {DENSITY:g} per m^2 of the {plan['area']:.1f} m^2 "
          "walkable area), the [[spawn]] region, t_max,",
          "# exit names, and add [[signs]] or [[events]] (docs/model.md §7, §12)."]
    L += [f"# Note: {n}" for n in plan["notes"]]
    L += ["", "[scene]", f"name = {_str(name)}",
          f"description = {_str(f'imported from {os.path.basename(source)}')}",
          f"t_max = {plan['t_max']:.1f}", "", "[population]",
          f"count = {plan['count']}                # placeholder: edit"]
    for i, (label, r) in enumerate(plan["areas"]):
        L += ["", "[[areas]]", f"name = {_str(f'area{i + 1}')}                # {label}",
              f"polygon = {ring(r)}"]
    for i, (label, r) in enumerate(plan["obstacles"]):
        L += ["", "[[obstacles]]", f"name = {_str(f'obstacle{i + 1}')}            # {label}",
              f"polygon = {ring(r)}"]
    for en, label, (a, b) in plan["exits"]:
        L += ["", "[[exits]]", f"name = {_str(en)}                   # {label}",
              f"segment = {ring((a, b))}   # {math.dist(a, b):.3f} m wide"]
    L += ["", "[[spawn]]                        # the whole area (nobody is placed in an obstacle)"]
    sp = plan["spawn"]
    L += [f"polygon = {ring(sp['polygon'])}" if "polygon" in sp else f"wkt = {_str(sp['wkt'])}"]
    return "\n".join(L) + "\n"


def _str(s: str) -> str:
    """A TOML basic string."""
    return '"' + s.replace("\\", "\\\\").replace('"', '\\"') + '"'


def import_dxf(path: str, walls: str, exits: str, scale: float, out: str) -> dict:
    """Read ``path``, convert, check the scene with the loader, then write ``out``; returns
    the plan. Raises :class:`DxfError` before writing anything."""
    if os.path.exists(out):
        raise DxfError(f"--out {out}: the file exists (an imported scene is one you edit; it is "
                       "not overwritten). Fix: remove it first or give another --out")
    got = read_dxf(path, walls, exits)
    plan = plan_of(got["rings"], got["lines"], scale, walls=walls, exits=exits,
                   skipped=got["skipped"])
    name = os.path.splitext(os.path.basename(path))[0]
    text = scene_text(plan, source=path, walls=walls, exits=exits, scale=scale,
                      insunits=got["insunits"], name=name)
    folder = os.path.dirname(os.path.abspath(out))
    if not os.path.isdir(folder):
        raise DxfError(f"--out {out}: no folder {folder}. Fix: create it first")
    fd, tmp = tempfile.mkstemp(suffix=".toml", dir=folder)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        try:
            load_scene(tmp)
        except SceneError as e:
            raise DxfError(f"{path}: the imported plan is not a valid scene: "
                           f"{str(e).split(': ', 1)[1]}  (areas, obstacles and exits are numbered from 0 "
                           "in the order of the written file: outlines by decreasing area, exits E1, "
                           "E2, ... = exits[0], [1], ...)") from None
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return plan


def cmd_import_dxf(args) -> int:
    plan = import_dxf(args.plan, args.walls, args.exits, args.scale, args.out)
    for n in plan["notes"]:
        print(f"note: {n}", file=sys.stderr)
    ex = ", ".join(f"{en} {math.dist(a, b):.2f} m" for en, _, (a, b) in plan["exits"])
    print(f"{args.out}: {len(plan['areas'])} area(s), {len(plan['obstacles'])} obstacle(s), "
          f"{plan['area']:.1f} m^2 walkable, exits {ex}; population count {plan['count']} "
          "(a placeholder: edit it)")
    return 0


def register(sub) -> None:
    p = sub.add_parser("import-dxf", help="a CAD floor plan (DXF) to a scene file you then edit",
                       description="Convert a DXF floor plan into a floor-plan scene (docs/model.md §8). "
                       "Closed polylines on the walls layer: the largest is the walkable area's outline, "
                       "those inside it obstacles; LINEs on the exits layer: exits (E1, E2, ... "
                       "counter-clockwise from east), snapped onto the outline within "
                       f"{SNAP_TOL:g} m. Arcs (bulges) are refused.")
    p.add_argument("plan", metavar="PLAN.dxf", help="the DXF file")
    p.add_argument("--walls", required=True, metavar="LAYER",
                   help="layer of the closed polylines: the outline of the walkable area and the obstacles")
    p.add_argument("--exits", required=True, metavar="LAYER", help="layer of the exit lines")
    p.add_argument("--scale", type=float, default=1.0, metavar="S",
                   help="metres per DXF unit: coordinates are multiplied by S (default 1: drawn in m; "
                        "0.001 for mm, 0.01 for cm; the file's $INSUNITS is noted in the scene's header)")
    p.add_argument("--out", required=True, metavar="SCENE.toml", help="scene file to write (not overwritten)")
    p.set_defaults(func=cmd_import_dxf)
