"""Cell formatting of report.md: numbers, percentages, per-damper pairs, markdown tables and the one-line
notes that replace a missing block. Every function is pure and not RT-safe (offline rendering)."""
from __future__ import annotations

import math

import numpy as np


def isnum(x) -> bool:
    """True for a real number (numpy scalars included, bool excluded)."""
    return isinstance(x, (int, float, np.integer, np.floating)) and not isinstance(x, bool)


def fmt(x, spec: str = ".4g") -> str:
    """Number -> text; None / missing / non-numeric -> 'n/a'; NaN/inf shown as such."""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if not isnum(x):
        return "n/a" if x is None else cell(str(x))
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    return format(x, spec)


def pct(x, spec: str = "+.1f") -> str:
    """Fraction -> percent text."""
    if not isnum(x) or not math.isfinite(float(x)):
        return fmt(x)
    return format(100.0 * float(x), spec) + "%"


def pair(v, spec: str = ".3g") -> str:
    """[a, b] -> 'a / b' (per damper)."""
    if isinstance(v, (list, tuple)) and v:
        return " / ".join(fmt(x, spec) for x in v)
    return fmt(v, spec)


def cell(s: str) -> str:
    """Text safe inside one markdown table cell (pipes escaped, one line)."""
    return str(s).replace("|", "\\|").replace("\n", " ")


def md_table(headers, rows) -> list[str]:
    """Markdown table lines (header, rule, one line per row, blank line); rows are already formatted."""
    out = ["| " + " | ".join(cell(h) for h in headers) + " |", "|" + "---|" * len(headers)]
    for r in rows:
        out.append("| " + " | ".join(str(c) for c in r) + " |")
    out.append("")
    return out


def as_dict(x) -> dict:
    """`x` if it is a dict, else an empty one (a missing or malformed block reads as empty)."""
    return x if isinstance(x, dict) else {}


def skip_note(lines: list, what: str) -> None:
    """Append the one-line note that replaces a section whose data is missing."""
    lines += [f"_Skipped: {what}._", ""]

