"""The names of a results.json (schema hoist-results/1): strategies, stages, operating cases and their
sensitivity factors, run keys `case/strategy`, the order runs are listed in and the strategy labels of
the report. Every function is pure and not RT-safe (offline rendering)."""
from __future__ import annotations

import math
import re

from controller.study.report.format import as_dict
from plant_sim.sim.cases import CASE_RE, SENSITIVITY_CASES

SCHEMA = "hoist-results/1"
STRATEGIES = ("UC", "OPD", "SMC-MRD", "BLF-MRD", "BLF-MRD-FT")
MRD_STRATEGIES = ("SMC-MRD", "BLF-MRD", "BLF-MRD-FT")
STAGES = ("acceleration", "constant", "deceleration")

#: default one-line descriptions (used when results.json carries no meta.strategies / formulation)
STRATEGY_DESC = {
    "UC": "uncontrolled (springs only)",
    "OPD": "optimised passive damping",
    "SMC-MRD": "paper formulation, paper gains",
    "BLF-MRD": "paper formulation, paper gains",
    "BLF-MRD-FT": "ours: feedthrough formulation (docs/control-model.md)",
}

#: sensitivity factors: prefix -> (description, symbol, unit); their levels: SENSITIVITY_CASES (docs/method.md §9)
FACTORS = {
    "e": ("payload eccentricity", "e", "m"),
    "m": ("payload mass", "ms", "kg"),
    "a": ("hoisting acceleration", "a_h", "m/s^2"),
    "v": ("maximum hoisting speed", "v_max", "m/s"),
    "I": ("maximum damper current", "Imax", "A"),
}


def strategy_order(names) -> list[str]:
    """Distinct names, the known strategies first in their canonical order, then the others sorted."""
    names = list(dict.fromkeys(names))
    known = [s for s in STRATEGIES if s in names]
    return known + sorted(n for n in names if n not in STRATEGIES)


def split_key(key: str) -> tuple[str, str]:
    """Run key 'case/strategy' -> (case, strategy)."""
    case, _, strat = str(key).partition("/")
    return case, strat


def case_level(case: str):
    """Sensitivity case 'e_0.04' -> ('e', 0.04); (None, None) for any other case."""
    m = CASE_RE.match(case)
    return (m.group(1), float(m.group(2))) if m else (None, None)


def strategy_label(strategy: str, runs: dict, meta: dict) -> str:
    """Strategy name with its formulation and gain set; the feedthrough formulation is named as ours."""
    run = as_dict(runs.get(f"nominal/{strategy}")) or next(
        (as_dict(r) for k, r in runs.items() if split_key(k)[1] == strategy), {})
    form = run.get("formulation")
    if form == "feedthrough":
        return f"{strategy} (ours: feedthrough formulation)"
    if form == "paper":
        return f"{strategy} (paper formulation)"
    if strategy == "BLF-MRD-FT":
        return f"{strategy} (ours: feedthrough formulation)"
    return strategy


def run_order(runs) -> list[str]:
    """Run keys in report order: nominal, the canonical sensitivity cases, other cases; strategies ordered."""
    cases = list(dict.fromkeys(split_key(k)[0] for k in runs))
    cases = (["nominal"] if "nominal" in cases else []) + [c for c in SENSITIVITY_CASES if c in cases] + \
        sorted(c for c in cases if c != "nominal" and c not in SENSITIVITY_CASES)
    out = []
    for c in cases:
        strats = strategy_order(split_key(k)[1] for k in runs if split_key(k)[0] == c)
        out += [f"{c}/{s}" for s in strats]
    return out


def mode_no(key: str) -> float:
    """Number of modes in a model key such as 'N4' (inf when there is none), for sorting."""
    m = re.search(r"(\d+)", str(key))
    return float(m.group(1)) if m else math.inf


