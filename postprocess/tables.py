"""Markdown tables and numbers in them: one formatter for every report (results/*.md,
docs/*.md made by the commands).

- :func:`fmt` a number with a fixed number of digits; NaN, inf, None and pandas.NA
  give :data:`DASH` (or ``missing``);
- :func:`fmt_pm` "mean ± std" or "mean ± std (n)";
- :func:`markdown_table` a GitHub-flavoured ("pipe") table, one line per row, cells
  joined by " | " without padding (diffs of regenerated reports stay small).
"""
from __future__ import annotations

import math
import re
from typing import Iterable, Sequence

DASH = "–"   # a value that is missing or not finite (en dash)

_ALIGN = {None: "---", "": "---", "l": ":---", "left": ":---", "r": "---:", "right": "---:",
          "c": ":---:", "center": ":---:", "centre": ":---:"}
_PIPE = re.compile(r"(?<!\\)\|")


def missing(x) -> bool:
    """True for None, pandas.NA and a float (or numpy float) that is NaN or infinite."""
    if x is None or type(x).__name__ == "NAType":
        return True
    try:
        return not math.isfinite(x)
    except TypeError:   # not a number (a string ...): not missing
        return False


def fmt(x, digits: int = 2, *, sign: bool = False, kind: str = "f", missing_as: str = DASH) -> str:
    """``x`` with ``digits`` digits: kind "f" fixed point (``f"{x:.2f}"``), "g" that many
    significant digits (``f"{x:.2g}"``); ``sign``: always a sign (+0.50). NaN, inf, None
    give ``missing_as`` (default :data:`DASH`)."""
    if missing(x):
        return missing_as
    return f"{x:{'+' if sign else ''}.{int(digits)}{kind}}"


def fmt_pm(mean, std, n=None, digits: int = 2, *, sign: bool = False) -> str:
    """'mean ± std', with ' (n)' when ``n`` is given; a missing std is a dash
    ('3.00 ± – (1)'); with n given, a missing mean or n = 0 gives '– (n)' (a
    missing n counts as 0).
    ``sign`` puts a sign on the mean (a difference: '+0.50 ± 0.10')."""
    if n is not None:
        n = 0 if missing(n) else int(n)
        if missing(mean) or n == 0:
            return f"{DASH} ({n})"
    out = f"{fmt(mean, digits, sign=sign)} ± {fmt(std, digits)}"
    return out if n is None else f"{out} ({n})"


def _cell(v) -> str:
    """A cell's text: str(v), '|' escaped (an already escaped '\\|' is kept)."""
    return _PIPE.sub(r"\\|", str(v))


def markdown_table(rows: Iterable[Sequence], headers: Sequence, align: Sequence | None = None) -> str:
    """A Markdown pipe table: the header line, the alignment line, one line per row
    (no trailing newline). Cells are str() of the values (format numbers first, e.g.
    with :func:`fmt`); '|' inside a cell is escaped. ``align``: per column None
    (default), "l", "r" or "c". A row with fewer cells than headers is padded with
    empty cells; ValueError for a row with more."""
    headers = [_cell(h) for h in headers]
    k = len(headers)
    align = list(align) if align is not None else [None] * k
    if len(align) != k:
        raise ValueError(f"align has {len(align)} entries for {k} columns")
    try:
        marks = [_ALIGN[a] for a in align]
    except KeyError as exc:
        raise ValueError(f"align: unknown alignment {exc.args[0]!r}; use None, 'l', 'r' or 'c'") from None
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(marks) + "|"]
    for i, r in enumerate(rows):
        cells = [_cell(v) for v in r]
        if len(cells) > k:
            raise ValueError(f"row {i} has {len(cells)} cells for {k} columns")
        cells += [""] * (k - len(cells))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
