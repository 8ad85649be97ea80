"""Copies of config/hoist.toml written to a test's directory: the shipped configuration names its advisory
table relative to itself (`[advisory] table = "envelope/advisory.json"`), so a copy elsewhere points at
the repository's table by its absolute path and runs the service the shipped configuration runs."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SHIPPED_TABLE = ROOT / "config" / "envelope" / "advisory.json"
_TABLE_LINE = re.compile(r'^(table\s*=\s*\{\s*value\s*=\s*)"envelope/advisory\.json"', re.M)


def with_absolute_table(text: str) -> str:
    """`text` (config/hoist.toml's) with the advisory table's path made absolute."""
    new, n = _TABLE_LINE.subn(lambda m: f'{m.group(1)}"{SHIPPED_TABLE}"', text, count=1)
    assert n == 1, "config/hoist.toml: no [advisory] table = \"envelope/advisory.json\" line"
    return new
