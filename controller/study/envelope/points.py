"""The points of an envelope spec: every combination of the grid levels, or a seeded Latin hypercube over
the numeric factors crossed with every combination of the categorical ones. Each (point, strategy) run
has a stable id (a hash of its values, strategy, disturbance set, feedback kind, fixed overrides and both
configuration hashes), so a re-run finds what is finished, and a seed derived from the spec's seed and the point index,
so every point is reproducible on its own. Not RT-safe.
"""
from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass

import numpy as np

from controller.study.envelope.spec import EnvelopeSpec


@dataclass(frozen=True)
class Run:
    """One simulation of the sweep: point `index` with its factor `values`, one `strategy`."""

    run_id: str
    point_id: str
    index: int
    strategy: str
    seed: int
    values: dict


def latin_hypercube(n: int, d: int, rng: np.random.Generator) -> np.ndarray:
    """n points in [0, 1)^d, one in each of the n strata of every dimension (McKay 1979):
    u_kj = (pi_j(k) + U_kj) / n with pi_j a random permutation and U uniform on [0, 1). Not RT-safe."""
    u = np.empty((n, d))
    for j in range(d):
        u[:, j] = (rng.permutation(n) + rng.random(n)) / n
    return u


def point_values(spec: EnvelopeSpec) -> list[dict]:
    """The factor values of every point, in a deterministic order. Not RT-safe."""
    if spec.sampling == "grid":
        names = [f.name for f in spec.factors]
        return [dict(zip(names, combo)) for combo in itertools.product(*(f.levels for f in spec.factors))]
    categorical = [f for f in spec.factors if f.categorical]
    numeric = [f for f in spec.factors if not f.categorical]
    rng = np.random.default_rng(spec.seed)
    points = []
    for combo in itertools.product(*(f.levels for f in categorical)):
        u = latin_hypercube(spec.samples, len(numeric), rng)
        for row in u:
            values = {f.name: c for f, c in zip(categorical, combo)}
            # x = lo + u (hi - lo), rounded to 12 significant digits so the id does not hang on the last bit
            values.update({f.name: float(f"{f.lo + r * (f.hi - f.lo):.12g}") for f, r in zip(numeric, row)})
            points.append({f.name: values[f.name] for f in spec.factors})
    return points


def _digest(obj) -> str:
    return hashlib.sha256(json.dumps(obj, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def point_seed(spec_seed: int, index: int) -> int:
    """Seed of point `index`: the first word of SeedSequence([spec_seed, index]). Not RT-safe."""
    return int(np.random.SeedSequence([spec_seed, index]).generate_state(1)[0])


def sweep_runs(spec: EnvelopeSpec, config_hash: str, plant_config_hash: str) -> list[Run]:
    """Every run of the sweep: each point with each strategy. Not RT-safe."""
    runs = []
    # the feedback kind is part of every id: an observer run and a full-state run of the same values are
    # different results, and a directory never takes one for the other
    context = {"disturbance": spec.disturbance, "fixed": spec.fixed, "config": config_hash,
               "plant_config": plant_config_hash, "feedback": spec.feedback}
    for index, values in enumerate(point_values(spec)):
        point_id = _digest({"values": values, **context})
        for strategy in spec.strategies:
            runs.append(Run(_digest({"point": point_id, "strategy": strategy}), point_id, index, strategy,
                            point_seed(spec.seed, index), values))
    return runs
