"""The one module that talks to YADE: bodies, contact law, engines, bulk state I/O.

YADE is imported as a module (never through the ``yade`` launcher, which opens a
Python console and an XML-RPC server on every interface; docs/yade_notes.md "Security"),
with OMP_NUM_THREADS set first. Names are imported explicitly: ``from yade import *``
would overwrite the caller's ``__name__``.

Contact law (docs/model.md §2): ViscElMat + Ip2_ViscElMat_ViscElMat_ViscElPhys +
Law2_ScGeom_ViscElPhys_Basic. Ip2 combines two materials in series (K = a1 a2 / (a1 + a2)),
so every body gets a material with twice the pair values: evacuee-evacuee and
evacuee-wall contacts then both get exactly the pair values of the model.

Wall boxes are ``geometry.Rect`` (axis-aligned) or ``geometry.Box`` (any angle: a
``utils.box`` with extents (hx, hy, ·) turned about z by the box's angle;
Ig2_Box_Sphere_ScGeom honours the orientation, docs/yade_notes.md "Walls at any angle").
"""
from __future__ import annotations

import collections
import contextlib
import io
import math
import os
import signal
import threading
import time
import warnings
from typing import Callable

import numpy as np

from . import yadeenv
from ..model.geometry import Box, Rect
from ..model.params import ModelParams

_YADE = None  # the imported modules, filled by load()
_consume = collections.deque(maxlen=0).extend   # runs an iterator to its end, keeps nothing


@contextlib.contextmanager
def _ipython_version_only():
    """While YADE is imported: an ``IPython`` module holding only ``__version__``. YADE's
    start-up (yade/runtime.py) imports IPython, ~1 s, only to read its version (for its
    interactive shell, which a library use never starts). The installed version is read
    from IPython/core/release.py; when that fails, the real IPython is imported as before.
    Afterwards a later ``import IPython`` gets the real module."""
    import importlib.util
    import re
    import sys
    import types
    version = None
    if "IPython" not in sys.modules:
        try:
            spec = importlib.util.find_spec("IPython")
            with open(os.path.join(os.path.dirname(spec.origin), "core", "release.py")) as f:
                text = f.read()
            parts = [re.search(rf"^_version_{k} = (\d+)", text, re.M).group(1) for k in ("major", "minor", "patch")]
            version = ".".join(parts)
        except (AttributeError, TypeError, OSError, ValueError, ImportError):
            version = None
    if version is None:
        yield
        return
    placeholder = types.ModuleType("IPython")
    placeholder.__version__ = version
    sys.modules["IPython"] = placeholder
    try:
        yield
    finally:
        if sys.modules.get("IPython") is placeholder:
            del sys.modules["IPython"]


def load(precision: str = "double", threads: int = 1) -> dict:
    """Import YADE's ``precision`` build once per process (OMP_NUM_THREADS = ``threads``
    first) and return its modules; RuntimeError when another build is loaded already (a
    process can hold one build only)."""
    global _YADE
    if _YADE is None:
        yadeenv.prepare(precision, threads)
        # Ctrl-C during the import would raise inside YADE's C++ start-up (which then aborts
        # the process, "terminate called ..."): the signal is noted and acted on after it
        pending: list[int] = []
        handlers = _defer_signals(pending)
        try:
            # YADE prints "Using python version ..." and its sources raise DeprecationWarnings
            with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings(), _ipython_version_only():
                warnings.simplefilter("ignore")
                import yade
            from yade import _utils, utils
            from yade import wrapper as w
            try:
                from yade.minieigenHP import Quaternion, Vector3
            except ImportError:  # pragma: no cover - older layouts
                from minieigen import Quaternion, Vector3
            import yade.config as cfg
        finally:
            for sig, h in handlers.items():
                signal.signal(sig, h)
        for sig in pending:
            handlers[sig](sig, None)
        _YADE = dict(yade=yade, utils=utils, _utils=_utils, w=w, Vector3=Vector3, Quaternion=Quaternion,
                     config=cfg, precision=precision)
    elif _YADE["precision"] != precision:
        raise RuntimeError(f"YADE's {_YADE['precision']} build is already loaded in this process; "
                           f"run the {precision} build in a separate process")
    return _YADE


def loaded_precision() -> str | None:
    """The YADE build this process has loaded (:func:`load`), None before the first load."""
    return None if _YADE is None else _YADE["precision"]


def yade_info(precision: str = "double") -> dict:
    """YADE version and precision, for run.json."""
    y = load(precision)
    cfg = y["config"]
    digits = None
    try:
        digits = int(y["yade"].math.getDigits10(1))
    except Exception:  # pragma: no cover
        pass
    return {"yade_version": str(cfg.version), "precision": precision, "digits10": digits,
            "module_dir": yadeenv.module_dir(precision)}


class World:
    """A YADE scene of evacuee discs and fixed wall boxes, stepped with a Python behaviour hook.

    Body ids: walls first (0 .. n_walls-1), then evacuee i has id n_walls + i, then the
    boxes of closed exits (:meth:`close_exit`; ids are never reused, so they always come
    after the evacuees). Erased bodies are skipped by YADE's bulk reads, so the alive
    evacuees come in index order, between the walls and the exit boxes.

    The protocol the behaviour layer uses: ``time``, ``alive``, ``read_state``,
    ``apply_forces``, ``remove``, and for scene events (docs/model.md §12)
    ``close_exit(k, box)`` / ``open_exit(k)``, ``add_block(box)``.

    Walls, exit boxes and blocks are :class:`~evac.model.geometry.Rect` or
    :class:`~evac.model.geometry.Box` (oriented), in any mix.
    """

    def __init__(self, model: ModelParams, dt: float, walls: list[Rect | Box], xy: np.ndarray,
                 wall_thickness: float = 0.5, precision: str = "double", threads: int = 1):
        y = load(precision, threads)
        self._y = y
        w, utils = y["w"], y["utils"]
        V = y["Vector3"]
        self.O = O = w.Omega()
        O.reset()
        O.dt = float(dt)
        self.dt = float(dt)
        mu = float(model.friction_coefficient)
        mat = w.ViscElMat(kn=2 * model.kn, cn=2 * model.cn, ks=2 * model.ks, cs=2 * model.cs,
                          frictionAngle=math.atan(mu), density=1000.0, label="evacuee")
        mid = O.materials.append(mat)
        half_z = max(wall_thickness, model.radius)
        self._mid, self._half_z = mid, half_z
        self._wall_axes: dict[int, tuple[float, float, float]] = {}   # wall body id -> (ux, uy, length)
        for r in walls:
            self._wall_axes[int(O.bodies.append(self._wall_body(r, (0.5, 0.5, 0.5))))] = _long_axis(r)
        self.n_walls = len(walls)
        self._exit_boxes: dict[int, int] = {}   # closed exit index -> id of its box
        self._block_ids: list[int] = []          # wall bodies of blocks (§12), after the evacuees
        xy = np.asarray(xy, dtype=float)
        self.n = len(xy)
        rad = float(model.radius)
        inertia = 0.4 * model.mass * rad * rad
        for x, yy in xy.tolist():
            b = utils.sphere((x, yy, 0.0), rad, material=mid, color=(0.2, 0.4, 0.8))
            s = b.state
            s.mass = float(model.mass)
            s.inertia = V(inertia, inertia, inertia)
            s.blockedDOFs = "zXYZ"
            s.vel = V(0, 0, 0)
            s.angVel = V(0, 0, 0)
            O.bodies.append(b)
        self.ids = np.arange(self.n_walls, self.n_walls + self.n)
        self.alive = np.ones(self.n, dtype=bool)
        self._forces = np.zeros((self.n, 2))
        self._hook: Callable | None = None
        self._error: BaseException | None = None
        self._stop = False
        import __main__
        # PyRunner evaluates its command in __main__'s namespace; the name is private to us.
        __main__.__dict__["_evac_behaviour_hook"] = self._on_step
        O.engines = [
            w.ForceResetter(),
            w.InsertionSortCollider([w.Bo1_Sphere_Aabb(), w.Bo1_Box_Aabb()]),
            w.InteractionLoop([w.Ig2_Sphere_Sphere_ScGeom(), w.Ig2_Box_Sphere_ScGeom()],
                              [w.Ip2_ViscElMat_ViscElMat_ViscElPhys()],
                              [w.Law2_ScGeom_ViscElPhys_Basic()]),
            # updateGlobals=False: no globals().update(locals()) per call, 1-4 us per step less
            # (docs/yade_notes.md "The step's Python side")
            w.PyRunner(command="_evac_behaviour_hook()", iterPeriod=1, initRun=True, updateGlobals=False,
                       label="evac_behaviour"),
            w.NewtonIntegrator(damping=0.0, gravity=(0, 0, 0)),
        ]
        y["_utils"].setRefSe3()
        self._cad = y["_utils"].coordsAndDisplacements
        self._setref = y["_utils"].setRefSe3
        self._addF = O.forces.addF
        self._V = V
        self._hp = precision != "double"
        self._ids_key: int | None = None   # the alive count the id list below was made for
        self._ids_list: list[int] = []
        self._zeros: list[float] = []

    # -- state I/O --------------------------------------------------------------------
    def read_state(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions and velocities (n_alive, 2) of the alive evacuees, in index order.

        Velocity = displacement since the last read / dt (the leapfrog half-step velocity);
        read once per step, inside the hook.
        """
        out = self.peek_state()
        self._setref()
        return out

    def peek_state(self) -> tuple[np.ndarray, np.ndarray]:
        """What :meth:`read_state` would return now, without moving the reference
        positions (so the next read_state is unchanged): call it before read_state in a
        step, e.g. to sample at a sample time without touching the run.

        Two ``coordsAndDisplacements`` calls (one per axis: every body's coordinate and
        displacement as Python lists), each list slice converted by ``numpy.fromiter`` into
        a column of the result: the fastest bulk read of YADE 2023.02a's Python API
        (bench/yade_io.py, docs/performance.md).
        """
        cx, dx = self._cad(0)
        cy, dy = self._cad(1)
        nw = self.n_walls
        end = (len(cx) if not (self._exit_boxes or self._block_ids)
               else nw + int(self.alive.sum()))   # exit and block boxes last
        m = end - nw
        xy, vel = np.empty((m, 2)), np.empty((m, 2))
        if self._hp:
            for out, col, a in ((xy, 0, cx), (xy, 1, cy), (vel, 0, dx), (vel, 1, dy)):
                out[:, col] = [float(v) for v in a[nw:end]]
        else:
            fromiter = np.fromiter
            xy[:, 0] = fromiter(cx[nw:end], float, m)
            xy[:, 1] = fromiter(cy[nw:end], float, m)
            vel[:, 0] = fromiter(dx[nw:end], float, m)
            vel[:, 1] = fromiter(dy[nw:end], float, m)
        vel /= self.dt
        return xy, vel

    def _alive_ids(self) -> tuple[list[int], list[float]]:
        """Body ids of the alive evacuees (a list, remade only after :meth:`remove`) and as
        many zeros (the z components of the forces)."""
        n_alive = int(self.alive.sum())
        if self._ids_key != n_alive:
            self._ids_list = self.ids[self.alive].tolist()
            self._zeros = [0.0] * n_alive
            self._ids_key = n_alive
        return self._ids_list, self._zeros

    def apply_forces(self, forces: np.ndarray) -> None:
        """Add (n_alive, 2) forces to the alive evacuees for this step (docs/model.md §3-§4).

        ``O.forces.addF(id, (fx, fy, 0))`` per body, driven by ``map`` (no Python loop body);
        a tuple converts to Vector3 in C++ (building a Vector3 in Python costs twice as
        much). YADE 2023.02a has no bulk force setter (bench/yade_io.py)."""
        ids, zeros = self._alive_ids()
        _consume(map(self._addF, ids, zip(forces[:, 0].tolist(), forces[:, 1].tolist(), zeros)))

    def remove(self, indices: np.ndarray) -> None:
        """Erase evacuees (by index) that got out (docs/model.md §6); ids are never reused."""
        for i in np.asarray(indices, dtype=int).tolist():
            if self.alive[i]:
                self.O.bodies.erase(int(self.ids[i]))
                self.alive[i] = False

    def close_exit(self, k: int, box: Rect | Box) -> None:
        """Put a fixed wall box ``box`` (the opening of exit ``k``, as deep as the walls,
        same material) into the scene: nobody crosses exit k until :meth:`open_exit`
        (docs/model.md §12). Safe inside the hook; a closed exit stays closed."""
        if k in self._exit_boxes:
            return
        self._exit_boxes[k] = bid = int(self.O.bodies.append(self._wall_body(box, (0.8, 0.1, 0.1))))
        self._wall_axes[bid] = _long_axis(box)

    def add_block(self, box: Rect | Box) -> None:
        """Put a fixed wall box ``box`` (a block of passage, docs/model.md §12; same
        material as the walls) into the scene for the rest of the run. Safe inside the hook."""
        self._block_ids.append(bid := int(self.O.bodies.append(self._wall_body(box, (0.4, 0.4, 0.4)))))
        self._wall_axes[bid] = _long_axis(box)

    def _wall_body(self, box: Rect | Box, color):
        """A fixed wall body of the walls' material and depth in z: a Rect as an axis-aligned
        ``utils.box``, a Box as one turned about z by its angle (``orientation``)."""
        utils = self._y["utils"]
        # color= given: utils.box/sphere without it reseed Python's global random.
        if isinstance(box, Box):
            q = self._y["Quaternion"](self._y["Vector3"](0.0, 0.0, 1.0), float(box.angle))
            return utils.box(center=(box.cx, box.cy, 0.0), extents=(box.hx, box.hy, self._half_z),
                             orientation=q, fixed=True, material=self._mid, color=color, wire=False)
        cx, cy = box.centre
        return utils.box(center=(cx, cy, 0.0), extents=(0.5 * box.width, 0.5 * box.height, self._half_z),
                         fixed=True, material=self._mid, color=color, wire=False)

    def open_exit(self, k: int) -> None:
        """Erase exit ``k``'s box (:meth:`close_exit`); an open exit stays open."""
        bid = self._exit_boxes.pop(k, None)
        if bid is not None:
            self.O.bodies.erase(bid)

    def contact_forces(self, index: int) -> np.ndarray:
        """Total contact force (x, y) on evacuee ``index`` from the last step."""
        f = self.O.forces.f(int(self.ids[index]))
        return np.array([float(f[0]), float(f[1])])

    def contact_loads(self) -> dict:
        """The normal contact loads of this step (docs/model.md §2), read in bulk from YADE's
        real interactions (call inside the hook: after the contact law, before the
        integrator and before any evacuee is removed). Read only: the run is not changed.

        Returns numpy arrays: per evacuee index (length ``n``; 0 for evacuees without
        contacts or out) ``f_contact`` (sum of |F_n| of all its contacts, N), ``f_wall``
        (the part from wall bodies: walls, closed exits' boxes, blocks), ``n_contacts``,
        ``overlap_max`` (deepest overlap δ, m); and per evacuee-wall contact ``wall_id``,
        ``wall_agent``, ``wall_fn`` (N), ``wall_x``, ``wall_y`` (the contact point, m), ``wall_s`` (its coordinate along
        the wall box's long axis, m), ``wall_length`` (the box's long side, m).
        About 0.8 us per contact (double build, measured with 840 contacts).
        """
        inter = self.O.interactions.all(True)   # real interactions only
        id1 = np.array([i.id1 for i in inter], dtype=np.int64)
        id2 = np.array([i.id2 for i in inter], dtype=np.int64)
        conv = float if self._hp else (lambda v: v)
        fn = np.array([conv(i.phys.normalForce.norm()) for i in inter], dtype=float)
        dep = np.array([conv(i.geom.penetrationDepth) for i in inter], dtype=float)
        n, nw = self.n, self.n_walls
        a1, a2 = id1 - nw, id2 - nw
        e1 = (a1 >= 0) & (a1 < n)          # body 1 is an evacuee
        e2 = (a2 >= 0) & (a2 < n)
        wall1, wall2 = ~e1 & e2, e1 & ~e2  # evacuee-wall contacts (the wall is body 1 in YADE)
        agent = np.concatenate((a1[e1], a2[e2]))
        force = np.concatenate((fn[e1], fn[e2]))
        depth = np.concatenate((dep[e1], dep[e2]))
        out = {"f_contact": np.bincount(agent, force, minlength=n).astype(float),
               "n_contacts": np.bincount(agent, minlength=n).astype(np.int64),
               "overlap_max": np.zeros(n)}
        if len(agent):
            np.maximum.at(out["overlap_max"], agent, np.maximum(depth, 0.0))
        wall = wall1 | wall2
        w_agent = np.where(wall1, a2, a1)[wall]
        w_id = np.where(wall1, id1, id2)[wall]
        out["f_wall"] = np.bincount(w_agent, fn[wall], minlength=n).astype(float)
        sel = [k for k, is_w in enumerate(wall.tolist()) if is_w]
        cp = [inter[k].geom.contactPoint for k in sel]
        cx = np.array([float(p[0]) for p in cp], dtype=float)
        cy = np.array([float(p[1]) for p in cp], dtype=float)   # contact points, m
        axes = np.array([self._wall_axes.get(int(b), (1.0, 0.0, 0.0)) for b in w_id.tolist()],
                        dtype=float).reshape(-1, 3)
        out.update(wall_id=w_id, wall_agent=w_agent, wall_fn=fn[wall], wall_x=cx, wall_y=cy,
                   wall_s=cx * axes[:, 0] + cy * axes[:, 1], wall_length=axes[:, 2])
        return out

    def body_state(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Exact position and velocity (x, y) of evacuee ``index`` from its YADE state."""
        st = self.O.bodies[int(self.ids[index])].state
        return (np.array([float(st.pos[0]), float(st.pos[1])]),
                np.array([float(st.vel[0]), float(st.vel[1])]))

    def set_velocity(self, index: int, v) -> None:
        self.O.bodies[int(self.ids[index])].state.vel = self._V(float(v[0]), float(v[1]), 0.0)

    @property
    def time(self) -> float:
        """Simulated time of the current state, s: iterations x dt (no summed round-off)."""
        return self.O.iter * self.dt

    @property
    def iteration(self) -> int:
        return int(self.O.iter)

    # -- stepping -------------------------------------------------------------------
    def _on_step(self) -> None:
        if self._hook is None or self._error is not None:
            return
        try:
            if self._hook(self) is False:
                self._stop = True
        except BaseException as exc:  # keep the exception, stop YADE cleanly
            self._error = exc
            self._stop = True

    def run(self, hook: Callable[["World"], bool | None], max_steps: int, chunk: int = 200,
            on_chunk: Callable[["World"], None] | None = None) -> int:
        """Step until ``hook`` returns False or ``max_steps`` steps; return steps done.

        ``hook(world)`` runs inside YADE's PyRunner every step, between the contact
        law and the integrator, so the forces it applies act in that step. ``on_chunk``
        runs after every ``chunk`` steps and at the end.

        Steps with ``O.step()`` in this thread: ``O.run(n, True)`` waits for YADE's own
        thread by polling every 40 ms, which cost up to 40 ms per call
        (docs/yade_notes.md "The step's Python side"); the engines and the order of a
        step are the same, and so are the results. Python's SIGINT/SIGTERM handlers run
        between steps (:func:`_defer_signals`): Ctrl-C raises KeyboardInterrupt here after
        the current step.
        """
        self._hook, self._error, self._stop = hook, None, False
        start = self.O.iter
        step = self.O.step
        pending: list[int] = []
        handlers = _defer_signals(pending)
        try:
            done = 0
            while not self._stop and done < max_steps:
                n = int(min(chunk, max_steps - done))
                for _ in range(n):
                    step()
                    if self._stop or pending:
                        break
                while pending:   # Ctrl-C (or a SIGTERM handler): its handler runs here, after the step
                    sig = pending.pop(0)
                    handlers[sig](sig, None)
                done = self.O.iter - start
                if self._error is not None:
                    raise self._error
                if on_chunk is not None:
                    on_chunk(self)
        finally:
            self._hook = None
            for sig, h in handlers.items():
                signal.signal(sig, h)
        return self.O.iter - start

    def time_engines_only(self, n: int) -> float:
        """Run n steps of YADE's engines alone (no PyRunner, no behaviour layer) from the
        current state; return wall seconds. Measures YADE's own cost per step."""
        engines = list(self.O.engines)
        self.O.engines = [e for e in engines if e.label != "evac_behaviour"]
        step = self.O.step
        try:
            t0 = time.perf_counter()
            for _ in range(int(n)):
                step()
            return time.perf_counter() - t0
        finally:
            self.O.engines = engines


def _defer_signals(pending: list[int]) -> dict:
    """While YADE steps in this thread, a Python signal handler (Ctrl-C's KeyboardInterrupt)
    would raise inside the PyRunner's command, where YADE reports it and raises a
    RuntimeError instead: replace the Python-level handlers of SIGINT and SIGTERM by one that
    notes the signal in ``pending`` (World.run calls the original after the step). Returns
    {signal: original handler} to restore; nothing outside the main thread."""
    if threading.current_thread() is not threading.main_thread():
        return {}
    old = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        h = signal.getsignal(sig)
        if callable(h):
            old[sig] = h
            signal.signal(sig, lambda s, frame: pending.append(s))
    return old


def _long_axis(box: Rect | Box) -> tuple[float, float, float]:
    """Unit vector (ux, uy) along a wall box's long side, and that side's length, m."""
    if isinstance(box, Box):
        c, s = math.cos(box.angle), math.sin(box.angle)
        return (c, s, 2.0 * box.hx) if box.hx >= box.hy else (-s, c, 2.0 * box.hy)
    return (1.0, 0.0, float(box.width)) if box.width >= box.height else (0.0, 1.0, float(box.height))


# -- parameter tables (yade-batch; evac.workflows.sweep) ---------------------------------------------
def read_params_from_table(defaults: dict, precision: str = "double",
                           table_line: str | None = None) -> dict:
    """One table line through YADE's own ``yade.utils.readParamsFromTable``.

    ``table_line``: 'table:line', default $YADE_BATCH (set by yade-batch). Unknown
    columns raise NameError (``unknownOk=False``); values are eval()'d by YADE. Returns
    {"line", "description", "given" (columns the line sets), "values" (every default's
    name -> value)}. O.tags are copied out here: World's O.reset() wipes them.
    """
    import os
    import sys
    y = load(precision)
    utils, O = y["utils"], y["w"].Omega()
    spec = table_line or os.environ.get("YADE_BATCH", "")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")   # "Overwriting yade.params.table" on a second call
        utils.readParamsFromTable(tableFileLine=spec, noTableOk=False, unknownOk=False, **defaults)
    table = sys.modules["yade.params.table"]
    path, _, line = spec.rpartition(":")
    given = [k for k in utils.TableParamReader(path).paramDict()[int(line)]
             if k != "description" and not k.startswith("!")]
    return {"line": int(str(O.tags["line"]).lstrip("l")), "description": str(O.tags["description"]),
            "given": given, "values": {k: getattr(table, k) for k in defaults}}


def table_param_dict(path: str, precision: str = "double") -> dict:
    """YADE's ``TableParamReader(path).paramDict()``: line -> {column: text}."""
    y = load(precision)
    return y["utils"].TableParamReader(path).paramDict()
