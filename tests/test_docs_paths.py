"""The docs name only what exists: every `path/to/file` and `package.module[.attr]` mentioned in docs/*.md
and README.md is a tracked file (or directory) or an importable module with that attribute."""
from __future__ import annotations

import importlib
import importlib.util
import re
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOPS = ("controller", "plant_sim", "io_adapters", "tests", "benchmarks", "config", "systemd", "tools", "docs")
PATH_RE = re.compile(r"(?<![\w./-])((?:%s)/[\w./-]*[\w/])(?![\w*-])" % "|".join(TOPS))
MODULE_RE = re.compile(r"(?<![\w./-])((?:controller|plant_sim|io_adapters|tests)(?:\.\w+)+)")


def _tracked() -> tuple[set[str], set[str]]:
    files = set(subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True,
                               check=True).stdout.split())
    dirs = {str(p) for f in files for p in Path(f).parents}
    return files, dirs


def _module_exists(name: str) -> bool:
    """The longest importable prefix of `name` is a module and the rest are attributes of it."""
    parts = name.split(".")
    for i in range(len(parts), 0, -1):
        mod = ".".join(parts[:i])
        try:
            found = importlib.util.find_spec(mod) is not None
        except (ImportError, ValueError):
            found = False
        if found:
            obj = importlib.import_module(mod)
            for attr in parts[i:]:
                if not hasattr(obj, attr):
                    return False
                obj = getattr(obj, attr)
            return True
    return False


def broken_mentions(doc_files) -> list[str]:
    files, dirs = _tracked()
    bad = []
    for f in doc_files:
        where = f.relative_to(ROOT) if f.is_relative_to(ROOT) else f
        for n, line in enumerate(f.read_text().splitlines(), 1):
            for m in PATH_RE.finditer(line):
                p = m.group(1).rstrip("/.")
                ok = p in files if "." in Path(p).name else (p in dirs or p in files)
                if not ok:
                    bad.append(f"{where}:{n}: path {p}")
            for m in MODULE_RE.finditer(line):
                name = m.group(1)
                if not name.endswith((".py", ".md")) and not _module_exists(name):
                    bad.append(f"{where}:{n}: module {name}")
    return bad


def test_every_path_and_module_the_docs_name_exists():
    assert broken_mentions(sorted(ROOT.glob("docs/*.md")) + [ROOT / "README.md"]) == []


def test_the_docs_check_reports_a_moved_module_and_a_missing_file(tmp_path):
    doc = tmp_path / "doc.md"
    doc.write_text("see controller/interlock.py and controller.service.nothing_here; fine: controller/cli.py\n")
    bad = broken_mentions([doc])
    assert [b.split(": ", 1)[1] for b in bad] == ["path controller/interlock.py", "module controller.service.nothing_here"]
