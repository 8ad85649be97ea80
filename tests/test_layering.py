"""The layering of the tree, enforced: the simulator never imports the controller, and the real-time path
(control law, safety function, runtime, service, transports) imports nothing offline. Checked twice: on
the source (every import statement, also those inside functions) and in a fresh interpreter that
imports the service (what actually gets loaded). See docs/architecture.md."""
from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

#: packages of the 500 Hz loop and everything the service loads to run it
REALTIME_PACKAGES = ("controller/law", "controller/safety", "controller/runtime", "controller/service", "io_adapters")
REALTIME_MODULES = ("controller/config.py",)
#: what the real-time path must never import: offline study, operator tools, bench harness, the CLI,
#: plotting and terminal UI, the optimiser, the simulator's offline studies, test oracles
FORBIDDEN_IN_REALTIME = ("controller.study", "controller.ops", "controller.bench", "controller.cli", "controller.hil",
                         "controller.faults_matrix", "controller.progress", "matplotlib", "rich", "scipy.optimize", "plant_sim.sim.calibration",
                         "plant_sim.sim.opd", "plant_sim.sim.validation", "plant_sim.sim.output", "filterpy", "tests",
                         "dask", "distributed", "pyarrow")
#: modules the service imports at start-up (the deployed composition)
SERVICE_ENTRY_MODULES = ("controller.service.hoist", "controller.service.runner", "controller.service.can_io",
                         "controller.service.telemetry_tap", "controller.config")


def _python_files(rel: str) -> list[Path]:
    p = ROOT / rel
    return [p] if p.is_file() else sorted(p.rglob("*.py"))


def _imports(path: Path) -> list[tuple[int, str]]:
    """Every imported module name of a source file with its line (absolute names; relative ones
    resolved against the file's package)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            found.append((node.lineno, mod))
            found += [(node.lineno, f"{mod}.{a.name}") for a in node.names]  # `from scipy import optimize`
    return found


def _hits(name: str, prefixes: tuple[str, ...]) -> str | None:
    return next((p for p in prefixes if name == p or name.startswith(p + ".")), None)


def _violations(rels: tuple[str, ...], forbidden: tuple[str, ...]) -> list[str]:
    out = []
    for rel in rels:
        for path in _python_files(rel):
            for line, name in _imports(path):
                hit = _hits(name, forbidden)
                if hit:
                    out.append(f"{path.relative_to(ROOT)}:{line} imports {name} ({hit} is not allowed here)")
    return out


def test_the_simulator_never_imports_the_controller():
    assert _violations(("plant_sim",), ("controller",)) == []


def test_the_transports_import_neither_the_controller_nor_the_simulator():
    assert _violations(("io_adapters",), ("controller", "plant_sim")) == []


def test_the_real_time_path_imports_nothing_from_study_ops_bench_cli_plotting_or_the_optimiser():
    assert _violations(REALTIME_PACKAGES + REALTIME_MODULES, FORBIDDEN_IN_REALTIME) == []


def test_the_import_rule_check_sees_an_offline_import_inside_a_function(tmp_path, monkeypatch):
    # the rule must catch the edge it exists for: a lazy import of the study from a service module
    pkg = tmp_path / "controller" / "service"
    pkg.mkdir(parents=True)
    (pkg / "bad.py").write_text("def build(cfg):\n    from controller.study.reproduce import build_strategy\n"
                                "    from scipy import optimize\n    return build_strategy\n")
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    found = _violations(("controller/service",), FORBIDDEN_IN_REALTIME)
    assert [f.split(" imports ")[1].split(" (")[0] for f in found] == ["controller.study.reproduce",
                                                                       "controller.study.reproduce.build_strategy",
                                                                       "scipy.optimize"]


def test_starting_the_service_in_a_fresh_interpreter_loads_no_offline_module():
    code = ("import json, sys\n" + "".join(f"import {m}\n" for m in SERVICE_ENTRY_MODULES)
            + "print(json.dumps(sorted(sys.modules)))\n")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    loaded = json.loads(r.stdout.strip().splitlines()[-1])
    offline = sorted(m for m in loaded if _hits(m, FORBIDDEN_IN_REALTIME))
    assert offline == [], f"the service loaded offline modules: {offline}"


@pytest.mark.parametrize("package", ["controller", "io_adapters", "plant_sim"])
def test_no_product_file_is_longer_than_500_lines(package):
    long = {str(p.relative_to(ROOT)): n for p in _python_files(package)
            if (n := len(p.read_text().splitlines())) > 500}
    assert long == {}
