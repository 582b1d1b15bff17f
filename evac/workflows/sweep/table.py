"""The parameter-table format (docs/sweep.md "The table format"): reading and checking a
table as YADE's ``TableParamReader`` reads it, its columns and their kinds, one checked
line (:class:`TableLine`), and the line-number lists of yade-batch's ``--lines``.

A table is YADE's format: whitespace-separated columns, ``#`` comments, the headings on
the first non-empty line, one run per further line, ``=`` repeats the previous line's
value. Values are ``eval()``'d by YADE (with ``math``'s names, so ``inf`` works; strings
need quotes): **a table is code**, run only tables you trust. Columns (each has a default,
see :func:`column_defaults`): ``description`` (the run directory's name), ``scene`` (path
relative to the repository), ``precision``, every field of :class:`RunParams` and of
:class:`ModelParams`, and the batch control ``!THREADS``. Nothing here imports YADE.
"""
from __future__ import annotations

import difflib
import os
import math
import re
from dataclasses import dataclass, fields, is_dataclass

from ...model.params import ModelParams, RunParams, param_fields, strategy_fields

DEFAULT_SCENE = "scenes/crossroad.toml"
DESCRIPTION = "description"
THREAD_COLUMNS = ("!THREADS", "!OMP_NUM_THREADS")
REFUSED_BANG = {
    "!EXEC": "would run jobs with another executable (the yade launcher opens a network "
             "console on every interface); the sweep always uses yade_scripts/evac-python",
    "!SCRIPT": "the sweep always runs yade_scripts/evacuate.py",
    "!COUNT": "repeats a line into the same run directory; give each repetition its own "
              "line (another seed)",
    "!AFFINITY": "CPU affinity is not supported by the sweep",
}


class TableError(ValueError):
    """A parameter table is broken; the message names the file and line (file:line: ...)."""


# ------------------------------------------------------------------ columns
def run_fields() -> list:
    """RunParams fields a table sets: the scalar ones (not the nested GuardConfig ``guards``,
    which runs at its defaults)."""
    return [f for f in fields(RunParams) if not is_dataclass(f.default)]


def run_kinds() -> dict:
    """RunParams field -> type name (the run columns)."""
    return {f.name: f.type for f in run_fields()}


# a strategy parameter's column: its name with '.' spelled '__' (C.margin -> C__margin), since
# YADE passes the columns as keyword arguments, which cannot hold a '.'
STRATEGY_DOT = "__"


def model_kinds() -> dict:
    """ModelParams field -> type name (the model columns), the strategy parameters (docs/model.md
    §11) as ``NAME__param`` (C__margin, J__plan_every) and by their old flat names
    (sign_margin, sign_predict, plan_every)."""
    return {**{n: f.type for n, f in param_fields(ModelParams)},
            **{k.replace(".", STRATEGY_DOT): f.type for k, (_, f) in strategy_fields().items()}}


def model_column(key: str) -> str:
    """The table column of a ``--set`` model key: C.margin -> C__margin, others unchanged."""
    return key.replace(".", STRATEGY_DOT)


def model_key(column: str) -> str:
    """The ``--set`` key of a model column: C__margin -> C.margin, others unchanged."""
    return column.replace(STRATEGY_DOT, ".", 1) if STRATEGY_DOT in column else column


def column_kinds() -> dict:
    """Parameter column -> type name ("str", "float", "int", "bool")."""
    run, model = run_kinds(), model_kinds()
    assert not (set(run) & set(model)) and not ({"scene", "precision"} & (set(run) | set(model)))
    return {"scene": "str", "precision": "str", **run, **model}


def column_defaults() -> dict:
    """Every parameter column with its default (what readParamsFromTable gets).

    ``scene``: the crossroad; run fields: RunParams' defaults, except ``t_max`` = None
    (the scene's, as ``./run.sh simulate``); model fields: None = the scene's value.
    A table value ``None`` also means the default.
    """
    d = {"scene": DEFAULT_SCENE, "precision": "double"}
    for f in run_fields():
        d[f.name] = f.default
    d["t_max"] = None
    for name in model_kinds():
        d[name] = None
    return d


def _type_ok(kind: str, v) -> bool:
    if kind == "float":
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    if kind == "int":
        return isinstance(v, int) and not isinstance(v, bool)
    if kind == "bool":
        return isinstance(v, bool)
    return isinstance(v, str)


def _a(kind: str) -> str:
    return {"int": "an int (whole number)", "float": "a number", "bool": "True or False",
            "str": "a string (in quotes)"}.get(kind, kind)


def eval_value(text: str):
    """Evaluate a table value as readParamsFromTable does: eval(text, math.__dict__)."""
    return eval(text, dict(math.__dict__))  # a table is code (module docstring)


def safe_name(description: str) -> str:
    """Run directory name for a description: characters other than letters, digits and
    ``._,=+-`` become ``_``."""
    name = re.sub(r"[^A-Za-z0-9._,=+-]", "_", description).lstrip(".")
    return name or "_"


# ------------------------------------------------------------------ reading a table
@dataclass(frozen=True)
class TableLine:
    """One line of a table, checked: given values only (defaults are not filled in)."""

    table: str
    line: int                 # physical line number (yade-batch's job number)
    description: str
    name: str                 # run directory name
    text: dict                # column -> value text (after '=')
    values: dict              # parameter column -> evaluated value, None = default
    threads: int = 1


def read_table(path: str) -> tuple[int, list[str], dict[int, dict]]:
    """Read a table exactly as YADE's ``TableParamReader``: (heading line, headings, rows).

    rows: physical line -> {column: text}, '=' resolved, ``description`` synthesised
    (YADE's rule) when there is no such column. Raises TableError where YADE would
    crash, hang, or silently read something else.
    """
    try:
        with open(path) as f:           # as YADE: default encoding, readlines()
            raw = f.readlines()
    except OSError as e:
        raise TableError(f"{path}: cannot read the table ({e.strerror})") from None
    except UnicodeDecodeError:
        raise TableError(f"{path}: not text in this system's encoding; save it as UTF-8") from None
    if raw and not raw[-1].endswith("\n"):
        raise TableError(f"{path}:{len(raw)}: the last line has no newline at its end; YADE cuts "
                         "the last character of every line, so it would read a different value. "
                         "Fix: end the file with a newline")
    ll = [""] + [re.sub(r"\s*#.*", "", line[:-1]) for line in raw]
    usable = [i for i in range(len(ll)) if not re.match(r"^\s*(#.*)?$", ll[i])]
    if not usable:
        raise TableError(f"{path}: no headings (the first non-empty line names the columns)")
    errors = []
    for i in usable:
        before = raw[i - 1].split("#", 1)[0]
        if "#" in raw[i - 1] and (before.count("'") % 2 or before.count('"') % 2):
            errors.append(f"{path}:{i}: '#' inside a quoted value: YADE's reader starts a comment "
                          "at every '#', even inside quotes; remove it")
    if errors:
        raise TableError(join_errors(errors))
    hl = usable[0]
    headings = ll[hl].split()
    has_desc = DESCRIPTION in headings
    bang = headings
    if not has_desc:
        bang = [h[:-1] for h in headings if h.endswith("!")] or headings
        headings = [h[:-1] if h.endswith("!") else h for h in headings]
    dup = sorted({h for h in headings if headings.count(h) > 1})
    if dup:
        raise TableError(f"{path}:{hl}: column {dup[0]!r} appears twice")
    rows: dict[int, dict] = {}
    for i in usable[1:]:
        parts = ll[i].split()
        if len(parts) != len(headings):
            errors.append(f"{path}:{i}: {len(parts)} values for {len(headings)} columns "
                          f"({' '.join(headings)})")
            continue
        rows[i] = dict(zip(headings, parts))
    if errors:
        raise TableError(join_errors(errors))
    lines = sorted(rows)
    for k, i in enumerate(lines):
        for col, v in rows[i].items():
            if v == "=":
                if k == 0:
                    raise TableError(f"{path}:{i}: column {col!r}: '=' on the first line has no "
                                     "previous value (YADE would take the LAST line's)")
                rows[i][col] = rows[lines[k - 1]][col]
    if not has_desc:
        seen = set()
        for i in lines:
            dd = ",".join(h.replace("!", "") + "=" + str(rows[i][h]) for h in bang)
            dd = dd.replace("'", "").replace('"', "")
            if dd in seen:
                dd += "__line=%d__" % i
            rows[i][DESCRIPTION] = dd
            seen.add(dd)
    return hl, headings, rows


def join_errors(errors: list[str], limit: int = 20) -> str:
    """Error lines for one TableError: the first ``limit``, then how many more."""
    more = f"\n... and {len(errors) - limit} more" if len(errors) > limit else ""
    return "\n".join(errors[:limit]) + more


def _check_headings(path: str, hl: int, headings: list[str]) -> list[str]:
    kinds = column_kinds()
    has_desc = DESCRIPTION in headings
    errors = []
    for h in headings:
        if h == DESCRIPTION or h in THREAD_COLUMNS:
            continue
        if h in REFUSED_BANG:
            errors.append(f"{path}:{hl}: column {h!r} is refused: {REFUSED_BANG[h]}")
        elif h.startswith("!"):
            errors.append(f"{path}:{hl}: column {h!r}: yade-batch 2023.02a crashes on batch "
                          f"controls other than !SCRIPT, !THREADS, !EXEC, !AFFINITY, !COUNT; "
                          f"the sweep accepts only {', '.join(THREAD_COLUMNS)}")
        elif h.endswith("!") and has_desc and h[:-1] in kinds:
            errors.append(f"{path}:{hl}: column {h!r}: with a description column YADE keeps the "
                          f"'!' in the name; write {h[:-1]!r}")
        elif h not in kinds:
            near = difflib.get_close_matches(h, list(kinds), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            errors.append(f"{path}:{hl}: unknown column {h!r}{hint}; known columns: description, "
                          f"{', '.join(kinds)}, !THREADS")
    return errors


def load_table(path: str) -> list[TableLine]:
    """Read and check a table: headings, every value (evaluates, has the right type),
    unique run directory names. Raises TableError naming each bad line as
    ``file:line: ...``. (Each line's scene and parameters, what the run would refuse:
    :func:`evac.workflows.sweep.jobs.load_jobs`.)"""
    path = os.path.abspath(path)
    hl, headings, rows = read_table(path)
    errors = _check_headings(path, hl, headings)
    if errors:
        raise TableError(join_errors(errors))
    if not rows:
        raise TableError(f"{path}: the table has headings but no lines")
    kinds = column_kinds()
    out, names = [], {}
    for i in sorted(rows):
        text = rows[i]
        values, threads = {}, 1
        for col, t in text.items():
            if col == DESCRIPTION:
                continue
            if t == "*":
                errors.append(f"{path}:{i}: column {col!r}: the value '*' (the default) is broken "
                              "in yade-batch 2023.02a; write the value itself")
                continue
            if col in THREAD_COLUMNS:
                try:
                    threads = int(t)
                    if threads < 1:
                        raise ValueError
                except ValueError:
                    errors.append(f"{path}:{i}: column {col!r} needs a whole number >= 1, got {t!r}")
                continue
            try:
                v = eval_value(t)
            except Exception as e:  # any error of the user's expression
                errors.append(f"{path}:{i}: column {col!r}: {t!r} does not evaluate "
                              f"({type(e).__name__}: {e}); strings need quotes, e.g. 'A'")
                continue
            if v is not None and not _type_ok(kinds[col], v):
                errors.append(f"{path}:{i}: column {col!r} needs {_a(kinds[col])}, got {v!r} "
                              f"({type(v).__name__})")
                continue
            values[col] = v
        desc = text[DESCRIPTION]
        name = safe_name(desc)
        if name in names:
            errors.append(f"{path}:{i}: run directory name {name!r} (description {desc!r}) is "
                          f"already used by line {names[name]}; descriptions must differ")
        names.setdefault(name, i)
        out.append(TableLine(path, i, desc, name, dict(text), values, threads))
    if errors:
        raise TableError(join_errors(errors))
    return out


# ------------------------------------------------------------------ lists of line numbers
def line_list(lines: list[int]) -> str:
    """'2,4-7,9' for yade-batch --lines (a range a-b only with b > a: YADE's parser
    fails on 'a-a')."""
    out, k, s = [], 0, sorted(lines)
    while k < len(s):
        j = k
        while j + 1 < len(s) and s[j + 1] == s[j] + 1:
            j += 1
        out.append(str(s[k]) if j == k else f"{s[k]}-{s[j]}")
        k = j + 1
    return ",".join(out)


def parse_line_list(text: str) -> list[int]:
    """Inverse of :func:`line_list`: '2-4,9' -> [2, 3, 4, 9]. Raises ValueError."""
    out: list[int] = []
    for part in str(text).split(","):
        a, sep, b = part.strip().partition("-")
        if not a.isdigit() or (sep and not b.isdigit()):
            raise ValueError(f"{text!r} is not a list of line numbers such as '3-7,9'")
        out.extend(range(int(a), int(b) + 1) if sep else [int(a)])
    return out
