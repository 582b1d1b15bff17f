"""Scene files: format, loader and checks (docs/model.md §6-§8; docs/architecture.md data flow).

A scene is a TOML file. SI units (m, s). x runs along the main passage, y across.

    [scene]
    name = "corridor"              # required
    description = "..."            # optional
    wall_thickness = 0.5           # m, optional (default 0.5), must be >= evacuee radius
    t_max = 120.0                  # s, optional default time limit of a run (default 120)

    [population]
    count = 250                    # required, evacuees placed at t = 0 (integer >= 1)

    [[passages]]                   # walkable area = union of axis-aligned rectangles
    name = "main"                  # optional
    x = [0.0, 28.0]                # required, [x0, x1] with x0 < x1
    y = [0.0, 3.0]                 # required, [y0, y1] with y0 < y1

    [[exits]]                      # at least one; an opening in the boundary wall
    name = "1"                     # required, unique (the paper's Table 2 numbering)
    label = "upper left"           # optional
    at = [4.666667, 6.5]           # required, centre of the opening, on the boundary
    width = 1.3                    # required, m, >= one evacuee diameter
    open = true                    # optional (default true); false: closed at t = 0

    [[spawn]]                      # at least one; evacuees spread uniformly over the
    name = "main"                  # union of the spawn rectangles (optional name)
    x = [0.0, 28.0]
    y = [0.0, 3.0]
    count = 175                    # optional: spawn groups (docs/model.md §8), see below
    v0 = [1.0, 1.4]                # optional with count: the group's free speeds, m/s
    exit = "1"                     # optional with count: the exit the group heads for

Spawn groups: either no [[spawn]] entry has a count ([population] count evacuees spread
uniformly over the union of the spawn rectangles), or every entry has one; then each
entry is a group of that many evacuees in its own rectangle, the counts add up to
[population] count, which may then be left out (it is their sum). ``v0`` and ``exit``
need a count. ``Scene.groups`` holds the groups (empty without counts).

    [[signs]]                      # optional guide signs (docs/model.md §7)
    name = "left"                  # required, unique
    area = { x = [3.416667, 5.916667], y = [0.0, 3.0] }       # recognition area
    routes = [ { exit = "1", arm = { x = [3.416667, 5.916667], y = [3.0, 6.5] } },
               { exit = "2", arm = { x = [3.416667, 5.916667], y = [-3.5, 0.0] } } ]

    [[events]]                     # optional exit events (docs/model.md §12), in order
    at = 3.0                       # s, when (0 <= at <= t_max), or instead
    # after_evacuated = 40         # once that many evacuees got out (all exits together)
    close_exit = "3"               # or open_exit = "NAME"
    [[events]]                     # or a block: a stretch of passage that becomes
    at = 20.0                      # impassable at time at (s; blocks take no
    block = { x = [9.0, 10.0], y = [0.0, 3.0] }   # after_evacuated), see §12

    [model]                        # optional overrides of evac.model.params.ModelParams
    radius = 0.2                   # fields (e.g. radius, friction_coefficient)
    preset = "paper"               # optional movement preset, under the other keys
                                   # (evac/model/presets.py; --preset overrides it)

Checks (each raises :class:`SceneError`, a ValueError whose message names the file,
the key, e.g. ``exits[2].at`` (array indices count from 0), and the fix):
TOML syntax (with line), unknown keys at any level, missing required keys, wrong
types, rectangles with x0 >= x1 or y0 >= y1, passages not connected, no exit, an exit
centre off the boundary of the walkable union, an opening not entirely on one
straight boundary edge, overlapping exits, duplicate exit or sign names, an exit
narrower than an evacuee, spawn regions / sign areas / route arms not inside the
walkable area, a route naming an unknown exit, count < 1, more evacuees than fit
(hexagonal packing of the scene's discs inside the spawn regions; the message gives
that number), wall_thickness < radius, t_max <= 0, and non-physical or unknown
``[model]`` values (ModelParams.validate); for spawn groups: a count on some entries
only, counts that do not add up to [population] count, more evacuees than fit in one
group's rectangle, a v0 range not 0 < min <= max <= the model's v0_max, an unknown exit,
v0 or exit without a count. Events (docs/model.md §12): an unknown
exit, both or neither of ``at`` / ``after_evacuated`` (or of ``close_exit`` /
``open_exit``), ``at`` outside [0, t_max] or before the previous ``at``,
``after_evacuated`` outside [1, count - 1] or below the previous one, one exit driven
by both kinds of trigger, closing a closed exit or opening an open one, and an event
list that closes every exit at some moment (a time state and an evacuated-count state
that together leave no exit open: every evacuee cut off). Blocks (§12): a block with
``after_evacuated`` or with an exit action, an empty or reversed rectangle, a block not
entirely inside the walkable area, a block touching an exit opening, and blocks that
cut a spawn region entirely off from every exit open then (a flood fill of the
walkable grid minus the blocks, eroded by the radius; exits with count-driven events
count as closed).

An exit's outward normal comes from the boundary edge it lies on. Walls are built by
:func:`evac.model.geometry.wall_boxes` (``Scene.walls()``).

``Scene.to_dict()`` is the scene as plain data (run.json's ``scene_data``);
``Scene.from_dict()`` reads it back through the same checks (the inverse of to_dict).
"""
from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import asdict, dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from . import floorplan as fp
from . import geometry as geo
from .geometry import Exit, Rect, Route, Sign, SpawnRegion
from .params import ModelParams, ParameterError
from .presets import resolve_model
from .population import SpawnGroup, capacity

DEFAULT_WALL_THICKNESS = 0.5  # m
DEFAULT_T_MAX = 120.0         # s
_ON = 1e-6                    # m, tolerance of "on the boundary" / "inside"
# Size limits, checked before any work (the largest scene of the repository,
# scenes/examples/concourse.toml: 120 m, 2.9 million navigation grid nodes, 2000 evacuees)
MAX_EXTENT = 2000.0           # m, the walkable area's bounding box, either side
MAX_NAV_NODES = 20_000_000    # nodes of one navigation field's grid (side / nav_spacing + 1, squared)
MAX_COUNT = 50_000            # evacuees
MAX_DESCRIPTION = 10_000      # characters of [scene] description (copied into run.json)


class SceneError(ValueError):
    """A scene file is broken; the message names the file, the key and the fix."""


@dataclass(frozen=True)
class Scene:
    """A checked scene (docs/model.md §8): walkable passages, exits, spawns, signs, model."""

    name: str
    path: str
    description: str
    passages: tuple[Rect, ...]
    exits: tuple[Exit, ...]
    spawns: tuple[SpawnRegion, ...]
    signs: tuple[Sign, ...]
    count: int
    wall_thickness: float
    t_max: float
    model: ModelParams
    passage_names: tuple[str, ...] = field(default=())
    groups: tuple[SpawnGroup, ...] = field(default=())   # counted [[spawn]] entries (§8)
    closed_at_start: tuple[str, ...] = field(default=())   # exits with open = false (§12)
    events: tuple["ExitEvent", ...] = field(default=())   # [[events]] in file order (§12)
    blocks: tuple["BlockEvent", ...] = field(default=())  # [[events]] with a block (§12)
    areas: tuple = field(default=())       # [[areas]] polygons (floorplan shapes), §8 floor plans
    obstacles: tuple = field(default=())   # [[obstacles]] polygons: holes in the walkable area
    floor_plan: bool = False               # a polygon scene (areas, obstacles, segment exits, polygons)

    @cached_property
    def floor(self) -> "fp.Floor | None":
        """The walkable area as one polygon with holes (floor-plan scenes), None for a
        scene of rectangles only (whose code paths are unchanged)."""
        if not self.floor_plan:
            return None
        return fp.Floor(fp.shape_of_polygon(fp.parts_of(
            fp.walkable(self.areas, self.passages, self.obstacles))[0]))

    def walkable_polygon(self):
        """The walkable area as a shapely Polygon with its holes, in canonical rings (shell
        counter-clockwise, holes clockwise, no collinear vertex, each from its smallest
        (x, y), holes sorted; floorplan.canonical_polygon): the union of the passages, or a
        floor plan's areas and passages minus its obstacles; the one source of the run
        directory's geometry.wkt. ValueError if the passages' union is not one polygon."""
        if self.floor is not None:
            return fp.canonical_polygon(self.floor.shape)
        parts = fp.parts_of(fp.walkable((), self.passages, ()))
        if len(parts) != 1:
            raise ValueError(f"the walkable area is in {len(parts)} parts, not one polygon")
        return fp.canonical_polygon(fp.shape_of_polygon(parts[0]))

    def walkable_rings(self) -> tuple:
        """The walkable area's rings, exterior first then holes, each a tuple of (x, y)
        vertices (m; exterior counter-clockwise, holes clockwise, no closing vertex)."""
        return self.floor.shape if self.floor is not None else \
            fp.shape_of_polygon(self.walkable_polygon())

    def boundary_segments(self) -> tuple[np.ndarray, np.ndarray]:
        """Start and end points (S, 2) of every straight piece of the walkable area's
        boundary (walls, obstacles, exit openings included), m."""
        if self.floor is not None:
            return self.floor.segments
        e = np.array([(g.x0, g.y0, g.x1, g.y1) for g in self.edges], dtype=float).reshape(-1, 4)
        return e[:, :2], e[:, 2:]

    def exit_segments(self) -> list:
        """Each exit's opening as ((x0, y0), (x1, y1)), m, in scene order (any angle)."""
        return [fp.exit_segment(e) for e in self.exits]

    @property
    def bounds(self) -> Rect:
        """Bounding box of the walkable area."""
        if self.floor is not None:
            return Rect(*self.floor.bounds)
        return Rect(min(r.x0 for r in self.passages), max(r.x1 for r in self.passages),
                    min(r.y0 for r in self.passages), max(r.y1 for r in self.passages))

    @property
    def exit_names(self) -> tuple[str, ...]:
        return tuple(e.name for e in self.exits)

    def exit_index(self, name: str) -> int:
        """Position of exit ``name`` in ``exits``; KeyError naming the known exits."""
        for i, e in enumerate(self.exits):
            if e.name == name:
                return i
        raise KeyError(f"scene '{self.name}' has no exit '{name}'; exits: "
                       f"{', '.join(self.exit_names)}")

    @cached_property
    def edges(self) -> tuple[geo.BoundaryEdge, ...]:
        """Boundary of the walkable union of the passages (exit openings included),
        outward normals; axis-aligned, so for rectangle scenes only (floor plans:
        :meth:`boundary_segments`)."""
        if self.floor is not None:
            raise ValueError(f"scene '{self.name}' is a floor plan: its boundary is not axis-"
                             "aligned; use Scene.boundary_segments()")
        return tuple(geo.boundary_edges(self.passages))

    @cached_property
    def walkable_area(self) -> float:
        """Area of the walkable area, m^2."""
        if self.floor is not None:
            return self.floor.area
        return geo.union_area(self.passages)

    def inside(self, xy, margin: float = 0.0) -> np.ndarray:
        """Mask of points (N, 2) in the walkable area at least ``margin`` m from its
        complement (exact Euclidean distance to its boundary, obstacles included; exit
        openings count as boundary)."""
        xy = np.asarray(xy, dtype=float).reshape(-1, 2)
        if self.floor is not None:
            return self.floor.inside(xy, margin)
        m = geo.union_contains(self.passages, xy)
        if margin > 0 and m.any():
            m[m] = geo.distance_to_edges(self.edges, xy[m]) >= margin
        return m

    def walls(self) -> list:
        """Thick wall boxes around the walkable area, open at the exits (docs/model.md §2):
        axis-aligned Rects for a scene of rectangles, oriented boxes (geometry.Box) along
        every edge of a floor plan (``geometry.polygon_wall_boxes``)."""
        if self.floor is None:
            return geo.wall_boxes(self.passages, self.exits, self.wall_thickness)
        make = getattr(geo, "polygon_wall_boxes", None)
        if make is None:
            raise NotImplementedError(
                f"scene '{self.name}' is a floor plan (polygon areas or obstacles): its walls need "
                "geometry.polygon_wall_boxes (oriented wall boxes), which this build lacks")
        return make([list(r) for r in self.floor.shape], self.exit_segments(), self.wall_thickness)

    def exit_box(self, k: int):
        """The wall box that fills exit ``k``'s opening while it is closed (docs/model.md
        §12): the strip of depth ``wall_thickness`` straight outward from the opening; an
        oriented box (geometry.segment_box) for an exit at an angle (floor plans)."""
        ex = self.exits[k]
        if ex.normal[0] == 0.0 or ex.normal[1] == 0.0:
            return geo.exit_strip(ex, self.wall_thickness)
        make = getattr(geo, "segment_box", None)
        if make is None:
            raise NotImplementedError(f"exit '{ex.name}' of scene '{self.name}' is at an angle: closing "
                                      "it needs geometry.segment_box (oriented boxes), which this build lacks")
        a, b = fp.exit_segment(ex)
        return make(a, b, ex.normal, self.wall_thickness)

    def spawn_floor(self, group: int | None = None):
        """The region evacuees are placed in (floor plans, docs/model.md §8): the union of
        the spawn regions (or group ``group``'s own) intersected with the walkable area,
        obstacles cut out, as a floorplan.Floor."""
        regions = self.spawns if group is None else (self.groups[group],)
        shapes = [s.shape if s.shape is not None else fp.rect_shape(s.rect) for s in regions]
        return fp.region_floor(self.floor, shapes)

    @classmethod
    def from_dict(cls, data: dict, where: str | None = None) -> "Scene":
        """The inverse of :meth:`to_dict` (run.json's ``scene_data``), checked as a scene
        file is by :func:`load_scene` (SceneError naming ``where``, default the scene's
        path, and the key); the derived walkable area and exit normals are recomputed."""
        return _scene_from_dict(data, where)

    def to_dict(self) -> dict:
        """Plain-data description for run.json (:meth:`from_dict` reads it back)."""
        def rect(r: Rect) -> dict:   # a rectangle, or a polygon sign area or arm (floor plans)
            if isinstance(r, fp.Region):
                return fp.shape_dict(r.shape)
            return {"x": [r.x0, r.x1], "y": [r.y0, r.y1]}

        def region(s) -> dict:   # a spawn region: its rectangle or its polygon
            return rect(s.rect) if s.shape is None else fp.shape_dict(s.shape)

        plan = {}
        if self.floor_plan:   # floor plans only: the scene data of other scenes is unchanged
            plan = {"areas": [fp.shape_dict(a) for a in self.areas],
                    "obstacles": [fp.shape_dict(o) for o in self.obstacles]}
        out = {
            "name": self.name,
            "path": self.path,
            "description": self.description,
            "walkable_area": self.walkable_area,
            "passages": [dict(name=n, **rect(r)) for n, r in
                         zip(self.passage_names or [""] * len(self.passages), self.passages)],
            "exits": [{"name": e.name, "label": e.label, "at": [e.x, e.y], "width": e.width,
                       "normal": list(e.normal),
                       **({"segment": [list(p) for p in fp.exit_segment(e)]} if self.floor_plan else {}),
                       **({"open": False} if e.name in self.closed_at_start else {})}
                      for e in self.exits],
            "spawn": ([_group_dict(g, region(g)) for g in self.groups] if self.groups
                      else [region(s) for s in self.spawns]),
            "signs": [{"name": s.name, "area": rect(s.area),
                       "routes": [{"exit": r.exit, "arm": rect(r.arm)} for r in s.routes]}
                      for s in self.signs],
            "count": self.count,
            "wall_thickness": self.wall_thickness,
            "t_max": self.t_max,
            "model": asdict(self.model),
            **({"events": [ev.to_dict() for ev in self.events] + [b.to_dict() for b in self.blocks]}
               if (self.events or self.blocks) else {}),
        }
        if not plan:
            return out
        if not self.passages:
            del out["passages"]
        return {**out, **plan}


def _group_dict(g: SpawnGroup, d: dict) -> dict:
    """A spawn group as its [[spawn]] entry (keys left out stay out)."""
    if g.name:
        d = {"name": g.name, **d}
    d["count"] = g.count
    if g.v0 is not None:
        d["v0"] = list(g.v0)
    if g.exit is not None:
        d["exit"] = g.exit
    return d


@dataclass(frozen=True)
class ExitEvent:
    """One scene event (docs/model.md §12): ``action`` ("close" | "open") exit ``exit`` at
    time ``at`` (s) or once ``after_evacuated`` evacuees got out (exactly one is set)."""

    action: str
    exit: str
    at: float | None = None
    after_evacuated: int | None = None

    @property
    def name(self) -> str:
        """events.csv's event column: "close_exit" or "open_exit"."""
        return f"{self.action}_exit"

    def to_dict(self) -> dict:
        """The [[events]] entry (run.json's scene_data.events)."""
        when = {"at": self.at} if self.at is not None else {"after_evacuated": self.after_evacuated}
        return {**when, self.name: self.exit}


@dataclass(frozen=True)
class BlockEvent:
    """A block (docs/model.md §12): rectangle ``rect`` of passage impassable from ``at`` (s)."""

    rect: Rect
    at: float

    @property
    def target(self) -> str:
        """events.csv's target column: "x0,x1,y0,y1" (m)."""
        r = self.rect
        return ",".join(f"{v:g}" for v in (r.x0, r.x1, r.y0, r.y1))

    def to_dict(self) -> dict:
        """The [[events]] entry (run.json's scene_data.events)."""
        r = self.rect
        return {"at": self.at, "block": {"x": [r.x0, r.x1], "y": [r.y0, r.y1]}}


# --------------------------------------------------------------------------- parsing

class _Ctx:
    """Carries the file name into every error message."""

    def __init__(self, path: str):
        self.path = path

    def fail(self, key: str, problem: str, fix: str):
        raise SceneError(f"{self.path}: {key}: {problem}. Fix: {fix}")

    def table(self, value, key: str, allowed: set[str], required: set[str]) -> dict:
        if not isinstance(value, dict):
            self.fail(key, f"must be a table, got {_tname(value)}",
                      f"write it as [{key}] or {{ ... }}")
        for k in value:
            if k not in allowed:
                near = difflib.get_close_matches(k, sorted(allowed), n=1)
                hint = f"did you mean '{near[0]}'? " if near else ""
                self.fail(_join(key, k), f"unknown key '{k}'",
                          f"{hint}allowed keys here: {', '.join(sorted(allowed))}")
        for k in sorted(required):
            if k not in value:
                if not key:  # a top-level section
                    what = f"[[{k}]]" if k in ("passages", "exits", "spawn") else f"[{k}]"
                    self.fail(k, "missing required section", f"add a {what} section")
                self.fail(_join(key, k), "missing required key", f"add '{k} = ...' to {key}")
        return value

    def array_of_tables(self, doc: dict, key: str) -> list:
        v = doc.get(key, [])
        if not isinstance(v, list) or not all(isinstance(t, dict) for t in v):
            self.fail(key, f"must be an array of tables, got {_tname(v)}",
                      f"write each entry as a [[{key}]] section")
        return v

    def number(self, value, key: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            self.fail(key, f"must be a finite number, got {value!r} ({_tname(value)})",
                      "write a plain number without quotes, e.g. 1.3")
        return float(value)

    def string(self, value, key: str) -> str:
        if not isinstance(value, str):
            self.fail(key, f"must be a string, got {value!r} ({_tname(value)})",
                      'put the value in double quotes, e.g. "1"')
        return value

    def pair(self, value, key: str) -> tuple[float, float]:
        if not isinstance(value, list) or len(value) != 2:
            self.fail(key, f"must be a list of two numbers, got {value!r}",
                      "write it as [a, b]")
        return (self.number(value[0], f"{key}[0]"), self.number(value[1], f"{key}[1]"))

    def interval(self, value, key: str) -> tuple[float, float]:
        a, b = self.pair(value, key)
        if not a < b:
            self.fail(key, f"[{a}, {b}] is empty or reversed (needs lower < upper)",
                      f"write [{min(a, b)}, {max(a, b)}] with two different values")
        return a, b

    def region(self, value, key: str) -> Rect:
        """A sign area or arm: a rectangle { x, y } or a polygon { polygon } / { wkt }
        (floorplan.Region, docs/model.md §8 "Floor plans")."""
        if isinstance(value, dict) and ("polygon" in value or "wkt" in value):
            self.table(value, key, {"polygon", "wkt"}, set())
            return fp.region(fp.parse_shape(value, key, self.fail))
        return self.rect(value, key)

    def rect(self, value, key: str) -> Rect:
        t = self.table(value, key, {"x", "y"}, {"x", "y"})
        x0, x1 = self.interval(t["x"], _join(key, "x"))
        y0, y1 = self.interval(t["y"], _join(key, "y"))
        return Rect(x0, x1, y0, y1)


def _join(key: str, sub: str) -> str:
    return f"{key}.{sub}" if key else sub


def _tname(v) -> str:
    return {dict: "table", list: "array", str: "string", bool: "boolean", int: "integer",
            float: "float"}.get(type(v), type(v).__name__)


def _fmt(r: Rect) -> str:
    if isinstance(r, fp.Region):
        return "(polygon, box " + f"x = [{r.x0:g}, {r.x1:g}], y = [{r.y0:g}, {r.y1:g}])"
    return f"x = [{r.x0:g}, {r.x1:g}], y = [{r.y0:g}, {r.y1:g}]"


def load_scene(path, model_overrides: dict | None = None) -> Scene:
    """Read, check and return the scene in TOML file ``path`` (format: module docstring).

    ``model_overrides`` (e.g. from ``--set``) are applied after the file's ``[model]``.
    """
    path = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except OSError as e:
        raise SceneError(f"{path}: cannot read the scene file ({e.strerror}). Fix: check "
                         "the path; the paper's scenes are in scenes/") from None
    except UnicodeDecodeError:
        raise SceneError(f"{path}: not UTF-8 text. Fix: save the file as UTF-8") from None
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{path}: TOML syntax error: {e}. Fix: correct the file at that "
                         "line (strings need quotes, arrays [a, b], tables [name])") from None
    return _scene_of_doc(doc, path, _Ctx(path), model_overrides)


def _doc_of_dict(d: dict, c: _Ctx) -> dict:
    """The scene-file document (TOML tables) that :meth:`Scene.to_dict` output ``d``
    describes; the derived values (walkable_area, exit normals) are left out, to be
    computed and compared again."""
    c.table(d, "", {"name", "path", "description", "walkable_area", "passages", "exits",
                    "spawn", "signs", "count", "wall_thickness", "t_max", "model", "events",
                    "areas", "obstacles"},
            {"name", "exits", "spawn", "count", "wall_thickness", "t_max"})
    exits = []
    for i, e in enumerate(c.array_of_tables(d, "exits")):
        only_segment = "segment" in e and not ("at" in e or "width" in e)
        c.table(e, f"exits[{i}]", {"name", "label", "at", "width", "normal", "open", "segment"},
                {"name"} if only_segment else {"name", "at", "width"})
        # a floor plan's exits carry their segment too (for readers of run.json); the centre
        # and width read back exactly, so they are used
        drop = {"normal"} if only_segment else {"normal", "segment"}
        exits.append({k: v for k, v in e.items() if k not in drop})
    doc = {"scene": {"name": d["name"], "description": d.get("description", ""),
                     "wall_thickness": d["wall_thickness"], "t_max": d["t_max"]},
           "population": {"count": d["count"]},
           "exits": exits, "spawn": d["spawn"],
           "signs": d.get("signs", [])}
    for k in ("passages", "areas", "obstacles"):
        if k in d:
            doc[k] = d[k]
    if d.get("model") is not None:
        doc["model"] = d["model"]
    if "events" in d:
        doc["events"] = d["events"]
    return doc


def _scene_from_dict(d: dict, where: str | None = None) -> "Scene":
    """Body of :meth:`Scene.from_dict`."""
    if not isinstance(d, dict):
        raise SceneError(f"{where or 'scene data'}: must be a table (the output of "
                         f"Scene.to_dict), got {_tname(d)}. Fix: pass run.json's scene_data")
    path = d.get("path", "")
    c = _Ctx(where or str(path or "scene data"))
    scene = _scene_of_doc(_doc_of_dict(d, c), str(path), c, None)
    for i, (e, raw) in enumerate(zip(scene.exits, d["exits"])):
        if "normal" in raw and [float(v) for v in c.pair(raw["normal"], f"exits[{i}].normal")] \
                != list(e.normal):
            c.fail(f"exits[{i}].normal", f"{raw['normal']} is not the outward normal "
                   f"{list(e.normal)} of the wall edge the exit lies on",
                   "leave 'normal' out (it is derived from the passages)")
    return scene


def _scene_of_doc(doc: dict, path: str, c: _Ctx, model_overrides: dict | None) -> Scene:
    """Check a scene document (the TOML file's tables) and build the Scene: each section
    parsed and checked on its own (:func:`_scene_section`, :func:`_counts`,
    :func:`_walkable`, :func:`_model`, :func:`_exits`, :func:`_spawns`, :func:`_signs`),
    then the geometry (:func:`_geometry`) and the crowd against it (:func:`_crowd`)."""
    c.table(doc, "", {"scene", "population", "passages", "exits", "spawn", "signs", "model",
                      "events", "areas", "obstacles"},
            {"scene", "exits", "spawn"} | (set() if "areas" in doc else {"passages"}))
    name, description, wall, t_max = _scene_section(c, doc)
    raw_spawn, grouped, group_counts, count = _counts(c, doc)
    passages, pnames, areas, obstacles = _walkable(c, doc)
    model = _model(c, doc, model_overrides)
    r = model.radius
    _check_size(c, passages, areas, model.nav_spacing, r)
    raw_exits, closed0 = _exits(c, doc)
    spawn_rects, raw_groups, spawn_shapes = _spawns(c, raw_spawn, grouped, model)
    raw_signs = _signs(c, doc)
    plan, floor, exits, signs = _geometry(c, doc, passages, areas, obstacles, raw_exits, raw_signs,
                                          spawn_rects, spawn_shapes, raw_groups, model)
    spawns, groups = _crowd(c, wall, r, plan, floor, spawn_rects, spawn_shapes, raw_groups,
                            group_counts, grouped, count)
    events, raw_blocks = _check_events(c, doc, [e.name for e in exits], closed0, t_max, int(count))
    blocks = (_check_blocks(c, raw_blocks, passages, exits, spawns, r, events, closed0, floor)
              if raw_blocks else ())
    return Scene(name=name, path=path, description=description, passages=tuple(passages),
                 exits=tuple(exits), spawns=spawns, signs=tuple(signs), count=int(count),
                 wall_thickness=wall, t_max=t_max, model=model, passage_names=tuple(pnames),
                 groups=groups, closed_at_start=tuple(closed0), events=events,
                 blocks=blocks, areas=tuple(areas), obstacles=tuple(obstacles), floor_plan=plan)


def _scene_section(c: _Ctx, doc: dict) -> tuple:
    """[scene]: (name, description, wall_thickness, t_max)."""
    s = c.table(doc["scene"], "scene", {"name", "description", "wall_thickness", "t_max"},
                {"name"})
    name = c.string(s["name"], "scene.name")
    description = c.string(s.get("description", ""), "scene.description")
    if len(description) > MAX_DESCRIPTION:
        c.fail("scene.description", f"{len(description)} characters, more than the limit of {MAX_DESCRIPTION} "
               "(it is copied into every run's run.json)", "shorten it to a paragraph; put longer notes in a "
               "comment (# ...) of the scene file")
    wall = c.number(s.get("wall_thickness", DEFAULT_WALL_THICKNESS), "scene.wall_thickness")
    t_max = c.number(s.get("t_max", DEFAULT_T_MAX), "scene.t_max")
    if t_max <= 0:
        c.fail("scene.t_max", f"must be > 0 s, got {t_max}", "give a positive time limit")
    return name, description, wall, t_max


def _counts(c: _Ctx, doc: dict) -> tuple:
    """The evacuee counts: [[spawn]] counts first (with spawn groups [population] count may
    be left out), then [population]. Returns (raw_spawn, grouped, group_counts, count)."""
    raw_spawn = c.array_of_tables(doc, "spawn")
    counted = [i for i, t in enumerate(raw_spawn) if "count" in t]
    grouped = bool(counted)
    if grouped and len(counted) < len(raw_spawn):
        i = min(set(range(len(raw_spawn))) - set(counted))
        c.fail(f"spawn[{i}].count", f"missing, while spawn[{counted[0]}] has a count (either "
               "every [[spawn]] entry has its own count, or none has)",
               f"add 'count = ...' to spawn[{i}], or remove the counts of all entries (then "
               "[population] count evacuees spread uniformly over all spawn regions)")
    group_counts = [_whole(c, raw_spawn[i]["count"], f"spawn[{i}].count") for i in counted]

    # [population]
    if "population" not in doc and not grouped:
        c.fail("population", "missing required section", "add a [population] section")
    p = c.table(doc.get("population", {}), "population", {"count"},
                set() if grouped else {"count"})
    if "count" in p:
        count = _whole(c, p["count"], "population.count")
        if grouped and count != sum(group_counts):
            c.fail("population.count", f"{count} is not the sum {sum(group_counts)} of the "
                   f"[[spawn]] counts ({' + '.join(map(str, group_counts))})",
                   f"set population.count = {sum(group_counts)}, change the spawn counts, or "
                   "leave population.count out (it is then their sum)")
    else:
        count = sum(group_counts)
    if count > MAX_COUNT:
        c.fail("population.count" if "count" in p else "spawn", f"{count} evacuees are more than the "
               f"limit of {MAX_COUNT}", f"simulate at most {MAX_COUNT} evacuees (MAX_COUNT in evac/model/scene.py)")
    return raw_spawn, grouped, group_counts, count


def _walkable(c: _Ctx, doc: dict) -> tuple:
    """[[passages]] (rectangles), [[areas]] and [[obstacles]] (polygons): (passages, their
    names, areas, obstacles)."""
    passages, pnames = [], []
    for i, t in enumerate(c.array_of_tables(doc, "passages")):
        k = f"passages[{i}]"
        c.table(t, k, {"name", "x", "y"}, {"x", "y"})
        pnames.append(c.string(t.get("name", ""), f"{k}.name"))
        passages.append(c.rect({"x": t["x"], "y": t["y"]}, k))
    # [[areas]], [[obstacles]]: polygons (floor plans, docs/model.md §8)
    areas, obstacles = [], []
    for sec, out in (("areas", areas), ("obstacles", obstacles)):
        for i, t in enumerate(c.array_of_tables(doc, sec)):
            k = f"{sec}[{i}]"
            c.table(t, k, {"name", "polygon", "wkt"}, set())
            c.string(t.get("name", ""), f"{k}.name")
            out.append(fp.parse_shape(t, k, c.fail))
    if not passages and not areas:
        c.fail("passages", "no walkable area",
               "add at least one [[passages]] rectangle or [[areas]] polygon")
    return passages, pnames, areas, obstacles


def _model(c: _Ctx, doc: dict, model_overrides: dict | None) -> ModelParams:
    """[model], then the overrides (--set), checked (evac/model/params.py): defaults < preset
    < the scene's [model] keys < overrides (evac/model/presets.py)."""
    try:
        m = doc.get("model", {})
        if not isinstance(m, dict):
            c.fail("model", f"must be a table, got {_tname(m)}", "write a [model] section")
        model = resolve_model(m, model_overrides, f"{c.path}: model")
    except ParameterError as e:
        raise SceneError(f"{e}. Fix: correct that value in [model] (or in --set); "
                         "see evac/model/params.py for the fields and their units") from None
    return model


def _exits(c: _Ctx, doc: dict) -> tuple:
    """[[exits]] (structure only; placed on the walls by _rect_exits / _floor_checks): the
    raw exits (key, name, label, centre or segment, width) and the exits closed at t = 0."""
    raw_exits, closed0 = [], []
    for i, t in enumerate(c.array_of_tables(doc, "exits")):
        k = f"exits[{i}]"
        c.table(t, k, {"name", "label", "at", "width", "open", "segment"},
                {"name"} if "segment" in t else {"name", "at", "width"})
        if "segment" in t:
            both = [q for q in ("at", "width") if q in t]
            if both:
                c.fail(f"{k}.{both[0]}", "an exit has either 'segment' or 'at' and 'width', not both",
                       "keep segment = [[x0, y0], [x1, y1]] (its midpoint and length are the "
                       "centre and width) and remove 'at' and 'width'")
        en = c.string(t["name"], f"{k}.name")
        is_open = t.get("open", True)
        if not isinstance(is_open, bool):
            c.fail(f"{k}.open", f"must be true or false, got {is_open!r} ({_tname(is_open)})",
                   "write open = false for an exit closed at t = 0 (leave it out otherwise)")
        if not is_open:
            closed0.append(en)
        label = c.string(t.get("label", ""), f"{k}.label")
        if "segment" in t:
            seg = t["segment"]
            if not isinstance(seg, list) or len(seg) != 2:
                c.fail(f"{k}.segment", f"must be two points [[x0, y0], [x1, y1]], got {seg!r}",
                       "write segment = [[40, 3], [40, 4.5]] (the opening's two ends, m)")
            a = c.pair(seg[0], f"{k}.segment[0]")
            b = c.pair(seg[1], f"{k}.segment[1]")
            w = math.dist(a, b)
            raw_exits.append((k, en, label, (a, b), w))
            continue
        at = c.pair(t["at"], f"{k}.at")
        w = c.number(t["width"], f"{k}.width")
        raw_exits.append((k, en, label, at, w))
    return raw_exits, closed0


def _spawns(c: _Ctx, raw_spawn: list, grouped: bool, model: ModelParams) -> tuple:
    """[[spawn]] regions: (key, bounding Rect) each, the groups' (key, name, v0, exit), and
    the polygon regions' shapes by key."""
    spawn_rects, raw_groups, spawn_shapes = [], [], {}
    for i, t in enumerate(raw_spawn):
        k = f"spawn[{i}]"
        poly = "polygon" in t or "wkt" in t
        c.table(t, k, {"name", "x", "y", "count", "v0", "exit", "polygon", "wkt"},
                set() if poly else {"x", "y"})
        sname = c.string(t.get("name", ""), f"{k}.name")
        if poly:
            if "x" in t or "y" in t:
                c.fail(f"{k}.{'x' if 'x' in t else 'y'}", "a spawn region is a rectangle (x, y) or "
                       "a polygon (polygon or wkt), not both", "remove x and y, or the polygon")
            shp = fp.parse_shape(t, k, c.fail)
            spawn_rects.append((k, Rect(*fp.shape_bounds(shp))))
            spawn_shapes[k] = shp
        else:
            spawn_rects.append((k, c.rect({"x": t["x"], "y": t["y"]}, k)))
        for key in ("v0", "exit"):
            if key in t and not grouped:
                c.fail(f"{k}.{key}", "belongs to a spawn group, but the [[spawn]] entries have "
                       "no count", f"give every [[spawn]] entry a count (then drop "
                       f"[population] count or make it their sum), or remove '{key}'")
        v0 = None
        if "v0" in t:
            lo, hi = c.pair(t["v0"], f"{k}.v0")
            if not 0 < lo <= hi <= model.v0_max:
                c.fail(f"{k}.v0", f"[{lo:g}, {hi:g}] is not a free-speed range with "
                       f"0 < min <= max <= v0_max = {model.v0_max:g} m/s (the model's top "
                       "speed, which the stability guards scale with, docs/model.md §9)",
                       "write v0 = [min, max] in m/s with 0 < min <= max (e.g. [1.0, 1.4]); "
                       "for faster groups raise v0_max in [model]")
            v0 = (lo, hi)
        ex = c.string(t["exit"], f"{k}.exit") if "exit" in t else None
        raw_groups.append((k, sname, v0, ex))
    if not spawn_rects:
        c.fail("spawn", "no spawn region", "add a [[spawn]] rectangle inside the passages")
    return spawn_rects, raw_groups, spawn_shapes


def _signs(c: _Ctx, doc: dict) -> list:
    """[[signs]] (structure only; their geometry is checked by _geometry)."""
    raw_signs = []
    for i, t in enumerate(c.array_of_tables(doc, "signs")):
        k = f"signs[{i}]"
        c.table(t, k, {"name", "area", "routes"}, {"name", "area", "routes"})
        sn = c.string(t["name"], f"{k}.name")
        area = c.region(t["area"], f"{k}.area")
        routes = t["routes"]
        if not isinstance(routes, list) or len(routes) != 2:
            c.fail(f"{k}.routes", f"must be an array of exactly two routes (a crossroad's two arms, "
                   f"docs/model.md §7), got {routes!r}",
                   'write routes = [ { exit = "1", arm = { x = [..], y = [..] } }, '
                   '{ exit = "2", arm = { x = [..], y = [..] } } ]')
        rr = []
        for j, rt in enumerate(routes):
            kk = f"{k}.routes[{j}]"
            c.table(rt, kk, {"exit", "arm"}, {"exit", "arm"})
            rr.append((kk, c.string(rt["exit"], f"{kk}.exit"), c.region(rt["arm"], f"{kk}.arm")))
        raw_signs.append((k, sn, area, rr))
    return raw_signs


def _geometry(c: _Ctx, doc, passages, areas, obstacles, raw_exits, raw_signs, spawn_rects,
              spawn_shapes, raw_groups, model) -> tuple:
    """The geometry checks: a floor plan's or the rectangles' (exits placed on the walls),
    spawn regions inside the walkable area, the groups' exits, the signs' areas and arms.
    Returns (plan, floor, exits, signs)."""
    r = model.radius
    plan = bool(areas or obstacles or spawn_shapes or "areas" in doc or "obstacles" in doc
                or any(isinstance(at[0], tuple) for _, _, _, at, _ in raw_exits)
                or any(isinstance(q, fp.Region) for _, _, area, rr in raw_signs
                       for q in [area] + [arm for _, _, arm in rr]))
    if plan:   # a floor plan (polygons): its own checks, the same later ones
        floor, exits, outline = _floor_checks(c, passages, areas, obstacles, raw_exits, r, model.nav_spacing)
        covered = outline.covers
    else:
        floor = None
        exits = _rect_exits(c, passages, raw_exits, r, model.nav_spacing)
        covered = lambda shp: geo.rect_covered(Rect(*fp.shape_bounds(shp)), passages)  # noqa: E731

    for k, rect in spawn_rects:
        if not covered(spawn_shapes.get(k) or fp.rect_shape(rect)):
            c.fail(k, f"spawn region {_fmt(rect) if k not in spawn_shapes else 'polygon'} is not "
                   "inside the walkable area",
                   "shrink or move it inside the [[passages]] rectangles" + (" and [[areas]] polygons" if plan else ""))

    names = {e.name for e in exits}
    for k, _, _, ex in raw_groups:
        if ex is not None and ex not in names:
            c.fail(f"{k}.exit", f"unknown exit '{ex}'",
                   f"use one of the exits: {', '.join(sorted(names))}")
    signs = []
    for k, sn, area, rr in raw_signs:
        if sn in (s_.name for s_ in signs):
            c.fail(f"{k}.name", f"duplicate sign name '{sn}'", "give every sign its own name")
        if not covered(fp.region_shape(area)):
            c.fail(f"{k}.area", f"recognition area {_fmt(area)} is not inside the walkable "
                   "area", "use the crossroad square (main passage x sub-passage)")
        routes = []
        for kk, en, arm in rr:
            if en not in names:
                c.fail(f"{kk}.exit", f"unknown exit '{en}'",
                       f"use one of the exits: {', '.join(sorted(names))}")
            if en in (ro.exit for ro in routes):
                c.fail(f"{kk}.exit", f"exit '{en}' appears twice in this sign's routes",
                       "give each route its own exit")
            if not covered(fp.region_shape(arm)):
                c.fail(f"{kk}.arm", f"arm {_fmt(arm)} is not inside the walkable area",
                       "use the sub-passage part from the crossroad to the exit")
            routes.append(Route(en, arm))
        signs.append(Sign(sn, area, tuple(routes)))
    return plan, floor, exits, signs


def _crowd(c: _Ctx, wall, r, plan, floor, spawn_rects, spawn_shapes, raw_groups, group_counts,
           grouped, count) -> tuple:
    """The wall thickness against the radius, and the crowd against its spawn regions
    (hexagonal-packing capacity, docs/model.md §8). Returns (spawns, groups)."""
    if wall < r:
        c.fail("scene.wall_thickness", f"{wall} m is thinner than the evacuee radius {r} m "
               "(a crowd could squeeze evacuees through)",
               f"use wall_thickness >= {r} (default {DEFAULT_WALL_THICKNESS})")

    spawns = tuple(SpawnRegion(rect, spawn_shapes.get(k)) for k, rect in spawn_rects)
    groups = ()
    if grouped:
        groups = tuple(SpawnGroup(rect, n, sname, v0, ex, spawn_shapes.get(kk))
                       for (kk, rect), n, (_, sname, v0, ex) in zip(spawn_rects, group_counts, raw_groups))
    if plan:
        fit_of = lambda regs: _floor_capacity(floor, regs, r)  # noqa: E731
    else:
        fit_of = lambda regs: capacity([g.rect for g in regs], r)  # noqa: E731
    if grouped:
        for (k, rect), n, g in zip(spawn_rects, group_counts, groups):
            fit_k = fit_of([g])
            if n > fit_k:
                c.fail(f"{k}.count", f"{n} evacuees do not fit in this spawn region "
                       f"{_fmt(rect) if g.shape is None else '(polygon)'}: at most {fit_k} discs of "
                       f"radius {r} m fit inside it "
                       "(hexagonal packing; random placement reaches about 60 % of that)",
                       f"lower {k}.count to <= {fit_k} or enlarge that region")
    fit = fit_of(spawns)
    if count > fit:
        c.fail("population.count", f"{count} evacuees do not fit without overlap: at most "
               f"{fit} discs of radius {r} m fit inside the spawn regions (hexagonal "
               "packing; random placement reaches about 60 % of that)",
               f"lower count to <= {fit} or enlarge the [[spawn]] regions")
    return spawns, groups


def _floor_capacity(floor, regions, r) -> int:
    """Hexagonal-packing capacity (docs/model.md §8) of spawn regions in a floor plan:
    discs inside the regions' union with the walkable area, obstacles cut out."""
    shapes = [g.shape if g.shape is not None else fp.rect_shape(g.rect) for g in regions]
    reg = fp.region_floor(floor, shapes)
    return 0 if reg is None else fp.hex_capacity(reg, r)


def _check_size(c: _Ctx, passages, areas, h: float, radius: float) -> None:
    """Refuse a walkable area beyond MAX_EXTENT or whose navigation grid (spacing ``h``)
    exceeds MAX_NAV_NODES, before anything is computed on it."""
    boxes = [(q.x0, q.x1, q.y0, q.y1) for q in passages] + [fp.shape_bounds(a) for a in areas]
    x0, x1 = min(b[0] for b in boxes), max(b[1] for b in boxes)
    y0, y1 = min(b[2] for b in boxes), max(b[3] for b in boxes)
    key = "areas" if areas else "passages"
    w, d = x1 - x0, y1 - y0
    if max(w, d) > MAX_EXTENT:
        c.fail(key, f"the walkable area spans {w:.6g} m x {d:.6g} m, more than the limit of {MAX_EXTENT:g} m "
               "on a side", f"check the coordinates (in m); scenes up to {MAX_EXTENT:g} m x {MAX_EXTENT:g} m "
               "are accepted (MAX_EXTENT in evac/model/scene.py)")
    nodes = (math.floor(w / h) + 1) * (math.floor(d / h) + 1)
    if nodes > MAX_NAV_NODES:
        n1 = MAX_NAV_NODES - 1   # the smallest spacing: (w / h + 1) (d / h + 1) <= MAX_NAV_NODES
        least = math.ceil(1000 * ((w + d) + math.sqrt((w + d) ** 2 + 4 * n1 * w * d)) / (2 * n1)) / 1000
        c.fail(key, f"the navigation grid of this {w:.6g} m x {d:.6g} m area would have {nodes:.3g} nodes "
               f"(nav_spacing = {h:g} m), more than the limit of {MAX_NAV_NODES:.3g}",
               "make the area smaller" + (f", or set a coarser [model] nav_spacing (>= {least:g} m)"
                                          if least <= radius else ""))


def _check_exit_width(c: _Ctx, key: str, w: float, r: float, h: float) -> None:
    """An exit wide enough for one evacuee and for the navigation field (docs/model.md §5):
    its source is a row of grid nodes (spacing ``h``) at least ``r`` from both jambs, i.e.
    inside the opening's middle w - 2r; one node lies there for any position of the exit
    on the grid when w - 2r >= h. So the smallest width is 2r + h (0.48 m by default)."""
    least = 2 * r + h
    if w < 2 * r:
        c.fail(key, f"{w:g} m is narrower than one evacuee (diameter {2 * r:g} m)",
               f"use a width >= {least:g} m (the paper's exits are 1.3 m)")
    if w < least - 1e-9:
        c.fail(key, f"{w:g} m is too narrow for the navigation field: an evacuee's centre must "
               f"pass at least r = {r:g} m from both jambs, and that {w - 2 * r:.3g} m is narrower than "
               f"the grid spacing nav_spacing = {h:g} m, so no grid node may lie in it (the exit "
               "could not be reached)", f"use a width >= {least:g} m (2 radius + nav_spacing), or "
               "a smaller [model] nav_spacing")


def _floor_checks(c: _Ctx, passages, areas, obstacles, raw_exits, r, h):
    """Checks of a floor plan (docs/model.md §8 "Floor plans"): obstacles inside the area,
    one connected walkable area, no gap narrower than an evacuee, every exit on one
    straight edge of the outer boundary (ON_TOL), wide enough, not overlapping another.
    Returns (the walkable Floor, the exits, the outline Floor: areas and passages without
    the obstacles and an area's own holes, against which spawn regions, sign areas and arms
    are checked: they may cover obstacles, nobody is placed or counted in one)."""
    whole = fp.walkable([a[:1] for a in areas], passages, ())   # the outline: an area's holes filled
    for i, o in enumerate(obstacles):
        out = fp.polygon(o).difference(whole).area
        if out > 1e-9:
            c.fail(f"obstacles[{i}]", f"the obstacle is not inside the walkable area ({out:.3g} m^2 "
                   "of it outside the [[areas]] and [[passages]])",
                   "move it inside the area; to change the outer wall, change the [[areas]] outline")
    geom = fp.walkable(areas, passages, obstacles)
    if geom.is_empty or geom.area < (2 * r) ** 2:
        left = 0.0 if geom.is_empty else geom.area
        c.fail("obstacles" if obstacles else "areas", f"the [[obstacles]] leave {left:.3g} m^2 of the "
               f"{whole.area:.3g} m^2 of [[areas]] and [[passages]] walkable, not room for one evacuee",
               "make the obstacles smaller than the area they stand in (an obstacle is a pillar or a "
               "counter inside it; the outer wall is the [[areas]] outline)")
    parts = fp.parts_of(geom)
    if len(parts) != 1:
        what = "[[areas]] and [[passages]]" if not obstacles else "[[areas]], [[passages]] and [[obstacles]]"
        c.fail("areas" if areas else "passages", f"the walkable area falls into {len(parts)} separate "
               f"parts ({what})", "make the polygons and rectangles overlap or share an edge, and "
               "leave a way round every obstacle (touching corners do not connect)")
    gap = fp.narrow_gaps(geom, obstacles, r)
    if gap is not None:
        i, d, (x, y) = gap
        if i >= 0:
            c.fail(f"obstacles[{i}]", f"the gap of {d:.3g} m at ({x:.3g}, {y:.3g}) between this "
                   f"obstacle and a wall or another obstacle is narrower than an evacuee "
                   f"(diameter {2 * r:g} m)", f"close the gap (let them touch) or widen it to at "
                   f"least {2 * r:g} m")
        c.fail("areas" if areas else "passages", f"the walkable area has a neck narrower than an "
               f"evacuee (diameter {2 * r:g} m): the part near ({x:.3g}, {y:.3g}) is cut off",
               f"widen that passage to at least {2 * r:g} m or remove it")
    floor = fp.Floor(fp.shape_of_polygon(parts[0]))
    outline = fp.Floor(fp.shape_of_polygon(fp.parts_of(whole)[0]))
    if not raw_exits:
        c.fail("exits", "no exit", "add at least one [[exits]] entry on the boundary")
    exits, spans = [], []
    for k, en, label, at, w in raw_exits:
        if en in (e.name for e in exits):
            c.fail(f"{k}.name", f"duplicate exit name '{en}'", "give every exit its own name")
        seg = isinstance(at[0], tuple)
        key = f"{k}.segment" if seg else f"{k}.at"
        _check_exit_width(c, f"{k}.segment" if seg else f"{k}.width", w, r, h)
        got = fp.exit_on_boundary(floor, *at) if seg else fp.exit_at(floor, at, w)
        if isinstance(got, str):
            c.fail(key, f"the opening {got}", "put both ends on one straight outer edge of the "
                   f"[[areas]] or [[passages]] (within {fp.ON_TOL:g} m; they are snapped onto it), "
                   "away from corners")
        (x, y), w2, n = got
        ex = Exit(en, label, x, y, w2, n)
        a, b = fp.exit_segment(ex)
        for k2, n2, a2, b2 in spans:
            if _overlap(a, b, a2, b2):
                c.fail(key, f"exit '{en}' overlaps exit {k2} '{n2}'",
                       "move the exits apart so that their openings do not overlap")
        spans.append((k, en, a, b))
        exits.append(ex)
    return floor, exits, outline


def _overlap(a, b, a2, b2) -> bool:
    """Whether two collinear-or-not segments share more than _ON of their length."""
    u = np.subtract(b, a)
    L = float(np.hypot(*u))
    u = u / L
    n = np.array([u[1], -u[0]])
    if abs(np.dot(np.subtract(a2, a), n)) > _ON or abs(np.dot(np.subtract(b2, a), n)) > _ON:
        return False
    s = sorted((float(np.dot(np.subtract(a2, a), u)), float(np.dot(np.subtract(b2, a), u))))
    return min(L, s[1]) - max(0.0, s[0]) > _ON


def _rect_exits(c: _Ctx, passages, raw_exits, r, h) -> list:
    """The exits of a scene of rectangles, checked (module docstring)."""
    parts = geo.connected_parts(passages)
    if parts > 1:
        c.fail("passages", f"the walkable area falls into {parts} separate parts",
               "make the rectangles overlap or share an edge (touching corners do not "
               "connect)")
    if not raw_exits:
        c.fail("exits", "no exit", "add at least one [[exits]] entry on the boundary")
    edges = geo.boundary_edges(passages)
    exits, placed = [], []
    for k, en, label, (x, y), w in raw_exits:
        if en in (e.name for e in exits):
            c.fail(f"{k}.name", f"duplicate exit name '{en}'", "give every exit its own name")
        _check_exit_width(c, f"{k}.width", w, r, h)
        on = [g for g in edges if g.x0 - _ON <= x <= g.x1 + _ON and g.y0 - _ON <= y <= g.y1 + _ON]
        if not on:
            d = geo.distance_to_edges(edges, [(x, y)])[0]
            c.fail(f"{k}.at", f"({x:g}, {y:g}) is not on the boundary of the walkable area "
                   f"(nearest wall {d:.3g} m away)",
                   "put the exit centre on an outer edge of the passages")
        fits = [g for g in on if _span_on_edge(g, x, y, w)]
        if not fits:
            g = on[0]
            c.fail(f"{k}.at", f"the {w:g} m opening at ({x:g}, {y:g}) does not lie on one "
                   f"straight wall edge (edge from ({g.x0:g}, {g.y0:g}) to ({g.x1:g}, "
                   f"{g.y1:g}))", "move the exit away from the corner or make it narrower")
        g = fits[0]
        if g.horizontal:  # snap the centre onto the wall line (round-off of the file)
            y = g.y0
        else:
            x = g.x0
        ex = Exit(en, label, x, y, w, (float(g.normal[0]), float(g.normal[1])))
        lo, hi = (x - w / 2, x + w / 2) if g.horizontal else (y - w / 2, y + w / 2)
        line = g.y0 if g.horizontal else g.x0
        for k2, g2, lo2, hi2, line2, n2 in placed:
            if g2.horizontal == g.horizontal and abs(line - line2) < _ON \
                    and min(hi, hi2) - max(lo, lo2) > _ON:
                c.fail(f"{k}.at", f"exit '{en}' overlaps exit {k2} '{n2}'",
                       "move the exits apart so that their openings do not overlap")
        placed.append((k, g, lo, hi, line, en))
        exits.append(ex)

    return exits


def _whole(c: _Ctx, value, key: str) -> int:
    """An evacuee count: an integer >= 1."""
    if isinstance(value, bool) or not isinstance(value, int):
        c.fail(key, f"must be a whole number, got {value!r} ({_tname(value)})",
               "write an integer without quotes, e.g. count = 75")
    if value < 1:
        c.fail(key, f"must be >= 1, got {value}", "place at least one evacuee")
    return value


def _check_events(c: _Ctx, doc: dict, names: list[str], closed0: list[str], t_max: float,
                  count: int) -> tuple[ExitEvent, ...]:
    """The [[events]] section checked (docs/model.md §12; the refusals: module docstring)."""
    events: list[ExitEvent] = []
    last = {"at": None, "after_evacuated": None}
    trigger_of: dict[str, str] = {}
    raw_blocks: list[tuple[str, BlockEvent]] = []
    for i, t in enumerate(c.array_of_tables(doc, "events")):
        k = f"events[{i}]"
        c.table(t, k, {"at", "after_evacuated", "close_exit", "open_exit", "block"}, set())
        if "block" in t:
            raw_blocks.append((k, _parse_block(c, t, k, t_max)))
            continue
        when = [w for w in ("at", "after_evacuated") if w in t]
        if len(when) != 1:
            c.fail(k, "needs exactly one of 'at' (s) and 'after_evacuated' (evacuees), got "
                   + (" and ".join(when) if when else "neither"),
                   "write at = 3.0 or after_evacuated = 40 (not both)")
        what = [a for a in ("close_exit", "open_exit") if a in t]
        if len(what) != 1:
            c.fail(k, "needs exactly one of 'close_exit' and 'open_exit', got "
                   + (" and ".join(what) if what else "neither"),
                   'write close_exit = "NAME" or open_exit = "NAME" (one event per entry)')
        w, a = when[0], what[0]
        en = c.string(t[a], f"{k}.{a}")
        if en not in names:
            c.fail(f"{k}.{a}", f"unknown exit '{en}'", f"use one of the exits: {', '.join(names)}")
        if w == "at":
            v = c.number(t["at"], f"{k}.at")
            if not 0.0 <= v <= t_max:
                c.fail(f"{k}.at", f"{v} s is outside the run [0, t_max = {t_max}] s",
                       "give a time between 0 and scene.t_max")
        else:
            v = t["after_evacuated"]
            if isinstance(v, bool) or not isinstance(v, int):
                c.fail(f"{k}.after_evacuated", f"must be a whole number, got {v!r} ({_tname(v)})",
                       "write an integer number of evacuees, e.g. after_evacuated = 40")
            if not 1 <= v <= count - 1:
                c.fail(f"{k}.after_evacuated", f"{v} is outside [1, count - 1 = {count - 1}] "
                       "(the event would fire at the start or never)",
                       "give a number of evacuees between 1 and population.count - 1")
        if last[w] is not None and v < last[w]:
            c.fail(f"{k}.{w}", f"{v} comes before the previous event's {w} = {last[w]}",
                   f"list the events in the order of '{w}'")
        last[w] = v
        if trigger_of.setdefault(en, w) != w:
            c.fail(f"{k}.{w}", f"exit '{en}' has events with both 'at' and 'after_evacuated' "
                   "(their order would depend on the run)",
                   f"use '{trigger_of[en]}' for every event of exit '{en}'")
        events.append(ExitEvent("close" if a == "close_exit" else "open", en,
                                at=float(v) if w == "at" else None,
                                after_evacuated=int(v) if w != "at" else None))
    # states of each trigger's exits along its own clock; an exit with no event keeps its state
    closed = {e: e in closed0 for e in names}
    states = {"at": [dict(closed)], "after_evacuated": [dict(closed)]}
    for i, ev in enumerate(events):
        w = "at" if ev.at is not None else "after_evacuated"
        s = dict(states[w][-1])
        if s[ev.exit] == (ev.action == "close"):
            state = "closed" if s[ev.exit] else "open"
            c.fail(f"events[{i}].{ev.name}", f"exit '{ev.exit}' is already {state} at this point",
                   "remove this event, or alternate close_exit and open_exit for one exit "
                   "(an exit with open = false starts closed)")
        s[ev.exit] = ev.action == "close"
        states[w].append(s)
    time_exits = {e for e, w in trigger_of.items() if w == "at"}
    for ts in states["at"]:
        for cs in states["after_evacuated"]:
            if all(ts[e] if e in time_exits else cs[e] for e in names):
                c.fail("events", "the events leave no exit open at some moment while evacuees "
                       "remain (every evacuee cut off)",
                       "keep one exit open throughout, or open one before closing the last")
    return tuple(events), raw_blocks


def _parse_block(c: _Ctx, t: dict, k: str, t_max: float) -> BlockEvent:
    """One [[events]] entry with a block (docs/model.md §12): ``at`` and ``block`` only."""
    other = [w for w in ("after_evacuated", "close_exit", "open_exit") if w in t]
    if other:
        c.fail(f"{k}.{other[0]}", f"a block event takes only 'at' and 'block', got '{other[0]}' "
               "(a block appears at a time; count-driven blocks are not supported)",
               "write at = T (s) with the block, and put exit actions in their own [[events]] entry")
    if "at" not in t:
        c.fail(k, "a block event needs 'at' (s)", "write at = 20.0 with the block")
    v = c.number(t["at"], f"{k}.at")
    if not 0.0 <= v <= t_max:
        c.fail(f"{k}.at", f"{v} s is outside the run [0, t_max = {t_max}] s",
               "give a time between 0 and scene.t_max")
    return BlockEvent(c.rect(t["block"], f"{k}.block"), float(v))


def _open_at(T: float, names, closed0, events) -> set:
    """Exits surely open at time T (§12): the time-driven state at T; exits with
    count-driven events count as closed (they might be)."""
    closed = {e: e in closed0 for e in names}
    for ev in events:
        if ev.at is not None and ev.at <= T:
            closed[ev.exit] = ev.action == "close"
    counted = {ev.exit for ev in events if ev.at is None}
    return {e for e in names if not closed[e] and e not in counted}


def _check_blocks(c: _Ctx, raw, passages, exits, spawns, r, events, closed0, floor=None) -> tuple:
    """Blocks checked (docs/model.md §12): inside the walkable area, clear of the exit
    openings, and no spawn region cut off from every exit open at the block's time.
    ``floor``: the walkable Floor of a floor plan (None: the union of ``passages``)."""
    from scipy import ndimage
    for k, b in raw:
        if not (geo.rect_covered(b.rect, passages) if floor is None else floor.covers(fp.rect_shape(b.rect))):
            c.fail(f"{k}.block", f"block {_fmt(b.rect)} is not entirely inside the walkable area",
                   "shrink or move it inside the [[passages]] rectangles")
        for ex in exits:
            tx, ty = -ex.normal[1], ex.normal[0]
            hw = 0.5 * ex.width
            ax, bx = sorted((ex.x - tx * hw, ex.x + tx * hw))
            ay, by = sorted((ex.y - ty * hw, ex.y + ty * hw))
            q = b.rect
            if ax < q.x1 + r and bx > q.x0 - r and ay < q.y1 + r and by > q.y0 - r:
                c.fail(f"{k}.block", f"block {_fmt(q)} covers or comes within the radius {r} m "
                       f"of the opening of exit '{ex.name}'",
                       "close the exit with close_exit instead, or keep the block one radius "
                       "off the opening")
    # flood fill: grid of the walkable union minus the blocks active at T, eroded by r
    h = min(0.1, r / 2)
    if floor is None:
        bx0, bx1 = min(p.x0 for p in passages), max(p.x1 for p in passages)
        by0, by1 = min(p.y0 for p in passages), max(p.y1 for p in passages)
    else:
        bx0, bx1, by0, by1 = floor.bounds
    xs = np.arange(bx0 + h / 2, bx1, h)
    ys = np.arange(by0 + h / 2, by1, h)
    X, Y = np.meshgrid(xs, ys)
    P = np.column_stack([X.ravel(), Y.ravel()])
    walk = (geo.union_contains(passages, P) if floor is None else floor.contains(P)).reshape(X.shape)
    rad = int(math.ceil(r / h))
    g = np.arange(-rad, rad + 1)
    disc = (g[None, :] ** 2 + g[:, None] ** 2) <= (r / h) ** 2
    names = [e.name for e in exits]
    for k, b in raw:
        free = walk.copy()
        for _, b2 in raw:
            if b2.at <= b.at:
                q = b2.rect
                free &= ~((X > q.x0) & (X < q.x1) & (Y > q.y0) & (Y < q.y1))
        free = ndimage.binary_erosion(free, structure=disc, border_value=0)
        lab, _ = ndimage.label(free, structure=np.ones((3, 3)))
        good = set()
        for ex in exits:
            if ex.name not in _open_at(b.at, names, closed0, events):
                continue
            tx, ty = -ex.normal[1], ex.normal[0]
            near = ((np.abs((X - ex.x) * tx + (Y - ex.y) * ty) <= 0.5 * ex.width)
                    & ((ex.x - X) * ex.normal[0] + (ex.y - Y) * ex.normal[1] <= r + 3 * h))
            good |= set(np.unique(lab[near & free]).tolist())
        good.discard(0)
        for i, s in enumerate(spawns):
            q = s.rect
            inside = (X >= q.x0) & (X <= q.x1) & (Y >= q.y0) & (Y <= q.y1) & free
            if not (set(np.unique(lab[inside]).tolist()) & good):
                c.fail(f"{k}.block", f"with this block (and those before it) spawn region {i} "
                       f"{_fmt(q)} is cut off from every exit open at t = {b.at:g} s",
                       "leave a way out at least one disc wide, move the block, or keep an exit open")
    return tuple(b for _, b in raw)


def _span_on_edge(g: geo.BoundaryEdge, x: float, y: float, w: float) -> bool:
    """Whether the opening of width ``w`` centred at (x, y) lies on edge ``g``."""
    if g.horizontal:
        return abs(y - g.y0) <= _ON and g.x0 - _ON <= x - w / 2 and x + w / 2 <= g.x1 + _ON
    return abs(x - g.x0) <= _ON and g.y0 - _ON <= y - w / 2 and y + w / 2 <= g.y1 + _ON
