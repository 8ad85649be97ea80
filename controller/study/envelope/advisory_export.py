"""The advisory table of a grid sweep (`hoist-advisory/1`, read by controller/safety/advisory.py): the worst
margin of one strategy at every combination of the levels of the trip factors (direction, payload, e,
a_h, vmax) swept, the minimum over every other swept factor (creep, mismatch: a site sweeps what it
wants the advice to hold for), and the values of the trip factors the sweep did not vary. The header says
what made it: the strategy, the feedback kind its runs had ("observer": the service's loop; "full-state":
the paper's, which over-predicts the service's margin at light loads, docs/envelope.md), the spec digest
and the configuration hash. Not RT-safe.
"""
from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

from controller.safety.advisory import FACTORS, SCHEMA
from controller.study.envelope.spec import EnvelopeSpec


def _fixed_values(cfg, spec: EnvelopeSpec) -> dict:
    """Trip factor values of the configuration with the sweep's [fixed] overrides."""
    over = {k: v for k, v in spec.fixed.items() if not k.startswith("plant.")}
    c = cfg.with_overrides(over) if over else cfg
    conv = c["conveyance"]
    out = {"direction": c["profile"]["direction"], "e": conv["e"], "a_h": c["profile"]["a_h"],
           "vmax": c["profile"]["v_max"]}
    if "mass_kg" in conv:
        out["payload"] = conv["ms"] - conv["mass_kg"]
    return out


def advisory_table(table, spec: EnvelopeSpec, cfg, strategy: str) -> dict | None:
    """The table document, or None when the sweep cannot give one (not a grid, a_h not swept, or the
    strategy not run). Not RT-safe."""
    names = [f.name for f in spec.factors if f.name in FACTORS]
    if spec.sampling != "grid" or "a_h" not in names or strategy not in spec.strategies:
        return None
    cols = {n: table.column(n).to_pylist() for n in table.column_names} if table.num_rows else {}
    levels = {f.name: sorted(f.levels) if not f.categorical else list(f.levels) for f in spec.factors
              if f.name in names}
    kinds = {f for f, s in zip(cols.get("feedback", []), cols.get("strategy", [])) if s == strategy}
    if kinds - {spec.feedback}:
        # the header must say what the margins are: a table of another kind's runs is not this sweep's
        raise ValueError(f"advisory table of {strategy}: runs with feedback {sorted(kinds)}, the sweep says "
                         f"{spec.feedback!r}")
    index = {}
    for k, s in enumerate(cols.get("strategy", [])):
        if s != strategy:
            continue
        key = tuple(cols[f"f_{n}"][k] for n in names)
        j = cols["J_eta_max"][k]
        ms = (cfg["safety"]["eta_max"] - j) if (j is not None and math.isfinite(j) and not cols["error"][k]) else math.nan
        old = index.get(key)
        # the worst over the factors the advice does not see; an unfinished point poisons its cell
        index[key] = ms if old is None else (math.nan if math.isnan(old) or math.isnan(ms) else min(old, ms))
    Ms = []
    for combo in itertools.product(*(levels[n] for n in names)):
        v = index.get(combo, math.nan)
        Ms.append(None if math.isnan(v) else v)
    fixed = {k: v for k, v in _fixed_values(cfg, spec).items() if k not in names}
    from controller.study.envelope.run import spec_digest

    return {"schema": SCHEMA, "strategy": strategy, "feedback": spec.feedback, "spec": spec_digest(spec),
            "config_hash": cfg.hash, "eta_max": cfg["safety"]["eta_max"],
            "disturbance": spec.disturbance, "factors": [{"name": n, "levels": levels[n]} for n in names],
            "fixed": fixed, "Ms": Ms}


def write_advisory_table(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc, indent=1) + "\n")
    return path
