"""The house's layers (docs/architecture.md "Layers"): imports go one way only.

Every module of evac/ and postprocess/ is parsed, function-level imports included. The
test fails on an import that goes up a layer, on an import cycle, and on a private name
(leading underscore) taken from another module, by ``from m import _x`` or as ``m._x``.
"""
from __future__ import annotations

import ast
import os
import re
import sys
from dataclasses import dataclass, field

import pytest

from conftest import ROOT
PACKAGES = ("evac", "postprocess")

# layer of a module: the longest prefix listed decides; a module may import its own layer
# and those below it. Vocabulary modules (column names, paths, the Ctrl-C holds) import nothing of evac.
LAYERS = {
    "evac.columns": 0, "evac.paths": 0, "evac.interrupts": 0,
    "evac.model": 1,
    "evac.engine": 2,
    "evac.run": 3,
    "evac.workflows": 4, "postprocess": 4,
    "evac.cli": 5, "evac.__main__": 5,
}
# besides the ranks: what a module family must never import
FORBIDDEN = {
    "postprocess": ("evac.workflows", "evac.engine", "evac.cli", "yade"),
}
YADE_ONLY_IN = "evac.engine"


def layer(mod: str) -> int | None:
    best = None
    for prefix, rank in LAYERS.items():
        if mod == prefix or mod.startswith(prefix + "."):
            if best is None or len(prefix) > len(best[0]):
                best = (prefix, rank)
    return None if best is None else best[1]


@dataclass
class Graph:
    modules: dict = field(default_factory=dict)      # name -> path
    edges: dict = field(default_factory=dict)        # name -> {imported project module: line}
    external: dict = field(default_factory=dict)     # name -> {top-level external module: line}
    private: list = field(default_factory=list)      # "m:line takes _x from n"


def _modname(root: str, path: str) -> str:
    rel = os.path.relpath(path, root)[:-3].replace(os.sep, ".")
    return rel[: -len(".__init__")] if rel.endswith(".__init__") else rel


def _resolve(cur: str, is_pkg: bool, level: int, name: str | None) -> str:
    if level == 0:
        return name or ""
    base = cur.split(".") if is_pkg else cur.split(".")[:-1]
    base = base[: len(base) - (level - 1)]
    return ".".join(base + ([name] if name else []))


def read_graph(root: str, packages=PACKAGES) -> Graph:
    g = Graph()
    for p in packages:
        for d, _, files in os.walk(os.path.join(root, p)):
            for f in files:
                if f.endswith(".py"):
                    path = os.path.join(d, f)
                    g.modules[_modname(root, path)] = path

    def known(m: str) -> str | None:
        while m and m not in g.modules:
            m = m.rpartition(".")[0]
        return m or None

    for mod, path in g.modules.items():
        is_pkg = path.endswith("__init__.py")
        tree = ast.parse(open(path, encoding="utf-8").read(), path)
        out, ext, aliases = g.edges.setdefault(mod, {}), g.external.setdefault(mod, {}), {}
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    t = known(a.name)
                    if t:
                        out.setdefault(t, node.lineno)
                        aliases[a.asname or a.name.split(".")[0]] = t if a.asname else known(a.name.split(".")[0])
                    else:
                        ext.setdefault(a.name.split(".")[0], node.lineno)
            elif isinstance(node, ast.ImportFrom):
                target = _resolve(mod, is_pkg, node.level, node.module)
                base = known(target)
                if base is None:
                    if node.level == 0:
                        ext.setdefault(target.split(".")[0], node.lineno)
                    continue
                for a in node.names:
                    sub = f"{target}.{a.name}"
                    if sub in g.modules:           # a submodule: from pkg import mod
                        out.setdefault(sub, node.lineno)
                        aliases[a.asname or a.name] = sub
                    else:
                        out.setdefault(base, node.lineno)
                        if a.name.startswith("_") and not a.name.startswith("__"):
                            g.private.append(f"{mod}:{node.lineno} takes {a.name} from {base}")
            elif (isinstance(node, ast.Call)
                  and getattr(node.func, "attr", getattr(node.func, "id", "")) == "import_module"):
                if node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
                    t = known(node.args[0].value)
                    if t:
                        out.setdefault(t, node.lineno)
        for node in ast.walk(tree):                # m._x on an imported project module
            if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
                    and node.value.id in aliases and node.attr.startswith("_")
                    and not node.attr.startswith("__") and aliases[node.value.id] != mod):
                g.private.append(f"{mod}:{node.lineno} takes {node.attr} from {aliases[node.value.id]}")
        out.pop(mod, None)
    return g


def _family(a: str, b: str) -> bool:
    """A package and its own modules (a package's __init__ may import its children)."""
    return a.startswith(b + ".") or b.startswith(a + ".")


def upward(g: Graph) -> list[str]:
    bad = []
    for m, targets in g.edges.items():
        lm = layer(m)
        for t, line in targets.items():
            lt = layer(t)
            if _family(m, t) or lm is None or lt is None:
                continue
            if lt > lm:
                bad.append(f"{m}:{line} (layer {lm}) imports {t} (layer {lt})")
        for fam, banned in FORBIDDEN.items():
            if m == fam or m.startswith(fam + "."):
                for t, line in list(targets.items()) + list(g.external[m].items()):
                    if any(t == b or t.startswith(b + ".") for b in banned):
                        bad.append(f"{m}:{line} imports {t}, which {fam} must never import")
        if "yade" in g.external[m] and not m.startswith(YADE_ONLY_IN):
            bad.append(f"{m}:{g.external[m]['yade']} imports yade outside {YADE_ONLY_IN}")
    return bad


def cycles(g: Graph) -> list[list[str]]:
    adj = {m: [t for t in ts if not _family(m, t)] for m, ts in g.edges.items()}
    index, low, on, stack, found, counter = {}, {}, set(), [], [], [0]
    sys.setrecursionlimit(max(10000, sys.getrecursionlimit()))

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in adj.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                found.append(sorted(comp))

    for v in adj:
        if v not in index:
            visit(v)
    return found


@pytest.fixture(scope="module")
def graph() -> Graph:
    return read_graph(ROOT)


def test_every_module_has_a_layer(graph):
    assert len(graph.modules) > 30
    assert [m for m in graph.modules if layer(m) is None and m not in ("evac",)] == []


def test_no_import_goes_up_a_layer(graph):
    assert upward(graph) == []


def test_no_import_cycle(graph):
    assert cycles(graph) == []


def test_no_private_name_is_borrowed(graph):
    assert graph.private == []


def test_the_checks_catch_each_kind_of_violation(tmp_path):
    """A small tree with one of each violation: every one is reported, nothing else."""
    def write(rel, text):
        p = tmp_path / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(text)
    for pkg in ("evac", "evac/model", "evac/run", "postprocess"):
        write(f"{pkg}/__init__.py", "")
    write("evac/model/a.py", "def f():\n    from ..run import r  # up a layer\n")
    write("evac/model/b.py", "from . import c\n")
    write("evac/model/c.py", "from . import b\n_hidden = 1\n")
    write("evac/run/r.py", "from ..model.c import _hidden\nfrom ..model import c\nx = c._hidden\n")
    write("postprocess/p.py", "import yade\n")
    g = read_graph(str(tmp_path))
    assert upward(g) == ["evac.model.a:2 (layer 1) imports evac.run.r (layer 3)",
                         "postprocess.p:1 imports yade, which postprocess must never import",
                         "postprocess.p:1 imports yade outside evac.engine"]
    assert cycles(g) == [["evac.model.b", "evac.model.c"]]
    assert sorted(g.private) == ["evac.run.r:1 takes _hidden from evac.model.c",
                                 "evac.run.r:3 takes _hidden from evac.model.c"]


SKIP_DIRS = {".git", "__pycache__", "runs", ".cache", ".pytest_cache"}   # ignored or not the project's
OUTSIDE = re.compile(r"shared/|MODEL\.md|ARCHITECTURE\.md|YADE_NOTES\.md")


def _project_files(root: str, tops: tuple[str, ...]):
    """The files under ``tops`` (folders or files of ``root``), walked without git; ignored
    folders (SKIP_DIRS) and editor/compiled files are left out."""
    for top in tops:
        path = os.path.join(root, top)
        if os.path.isfile(path):
            yield path
            continue
        for d, dirs, files in os.walk(path):
            dirs[:] = sorted(x for x in dirs if x not in SKIP_DIRS)
            for f in sorted(files):
                if not f.endswith((".pyc", "~")) and ".tmp" not in f:
                    yield os.path.join(d, f)


def test_nothing_points_outside_the_repository():
    """The model's specification and the contracts live in docs/ (docs/model.md,
    docs/architecture.md): no file of the project cites a file outside the repository."""
    tops = ("evac", "postprocess", "tests", "yade_scripts", "bench", "peer", "scenes", "docs", "README.md")
    here = os.path.abspath(__file__)
    found = []
    for path in _project_files(ROOT, tops):
        if os.path.abspath(path) == here:
            continue
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except UnicodeDecodeError:      # a binary file (figure, archive) cites nothing
            continue
        for i, line in enumerate(text.splitlines(), 1):
            if OUTSIDE.search(line):
                found.append(f"{os.path.relpath(path, ROOT)}:{i}: {line.strip()}")
    assert found == []
    for doc in ("model.md", "architecture.md"):
        assert os.path.isfile(os.path.join(ROOT, "docs", doc)), doc


def test_the_walk_finds_a_citation_and_skips_ignored_folders(tmp_path):
    (tmp_path / "docs" / "runs").mkdir(parents=True)
    (tmp_path / "docs" / "a.md").write_text("see /work/shared/x\n")
    (tmp_path / "docs" / "runs" / "b.md").write_text("see /work/shared/y\n")
    files = [os.path.relpath(p, tmp_path) for p in _project_files(str(tmp_path), ("docs",))]
    assert files == [os.path.join("docs", "a.md")]


def test_a_test_without_the_yade_marker_cannot_reach_yade(tmp_path):
    """tests/conftest.py's guard: this test has no yade marker, so loading YADE, starting
    run.sh and finding YADE from a subprocess all fail, naming the marker."""
    import subprocess
    import conftest
    from evac.engine import yade_bridge, yadeenv
    with pytest.raises(conftest.UnmarkedYade, match="loads YADE but is not marked @pytest.mark.yade"):
        yade_bridge.World(None, 0.01, [], None)
    with pytest.raises(conftest.UnmarkedYade, match="starts run.sh"):
        subprocess.run([conftest.RUN_SH, "params"], cwd=tmp_path)
    with pytest.raises(yadeenv.YadeNotFound, match="no-yade-here"):
        yadeenv.module_dir("double")
    assert subprocess.run([sys.executable, "-c", "print(1)"], capture_output=True, text=True).stdout == "1\n"
