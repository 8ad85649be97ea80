"""The envelope sweep file: which factors vary over which levels or ranges, how points are sampled, which
strategies run on each point and what is held fixed. Validated once when read; every error names the
file, the table and the key. Not RT-safe.

    [sweep]
    sampling = "grid"            # "grid": every combination of the levels; "lhs": Latin hypercube
    samples = 40                 # lhs: points of the hypercube (per combination of the categorical factors)
    seed = 20261219              # lhs sampling and the per-point seeds
    strategies = ["UC", "BLF-MRD-FT"]
    disturbance = "config"       # a named disturbance set (docs/disturbance-model.md)
    feedback = "observer"        # the law on the observer's estimate, as the service runs it; or "full-state"

    [fixed]                      # overrides of every point, dotted config keys ("plant." = plant only)
    "profile.lift" = 400.0

    [factors]                    # a factor: an alias below or a dotted config key
    e = [0.0, 0.04, 0.08]                        # levels (grid); lhs: min..max of the levels
    a_h = { min = 0.5, max = 0.9, levels = 5 }   # grid: evenly spaced levels; lhs: the range
    direction = ["up", "down"]                   # categorical: crossed with every sample
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from plant_sim.config import ConfigError

SAMPLINGS = ("grid", "lhs")
#: what the law of an MRD strategy sees: "observer" = plant -> noisy, delayed sensors -> Kalman observer ->
#: law, the service's path (controller/study/closed_loop.py run_output_feedback); "full-state" = the plant's
#: state at every step, the paper's closed loop. UC and OPD have no feedback: they run the same either way.
FEEDBACKS = ("observer", "full-state")

#: factor alias -> (dotted config key(s) it sets, side, unit). side "both": plant and controller see the
#: value (an operating condition); "plant": only the simulated plant (a model mismatch the controller does
#: not know). A scale factor multiplies the configured values of its keys.
FACTOR_ALIASES: dict[str, tuple[tuple[str, ...], str, str, str]] = {
    "direction": (("profile.direction",), "both", "-", "set"),
    # the payload rides on the empty conveyance: total suspended mass ms = mass_kg + payload
    "payload": (("conveyance.ms",), "both", "kg", "add:conveyance.mass_kg"),
    "mass": (("conveyance.ms",), "both", "kg", "set"),
    "e": (("conveyance.e",), "both", "m", "set"),
    "a_h": (("profile.a_h",), "both", "m/s^2", "set"),
    "vmax": (("profile.v_max",), "both", "m/s", "set"),
    "dL": (("disturbance.delta_L",), "both", "1", "set"),
    "mrd_scale": (("mrd.dm0", "mrd.dm1", "mrd.dm2", "mrd.cm0", "mrd.cm4", "mrd.fm0"), "plant", "1", "scale"),
    "driver_tau_scale": (("actuator.tau1", "actuator.tau2"), "plant", "1", "scale"),
    "driver_slew_scale": (("actuator.r1max", "actuator.r2max"), "plant", "1", "scale"),
}


@dataclass(frozen=True)
class Factor:
    """One swept factor: its name, the config keys it sets, the side (both / plant), `set` or `scale`,
    and either categorical or numeric levels, or a numeric range [lo, hi] with `levels` grid levels."""

    name: str
    keys: tuple[str, ...]
    side: str
    mode: str
    unit: str
    levels: tuple = ()
    lo: float | None = None
    hi: float | None = None

    @property
    def categorical(self) -> bool:
        return any(isinstance(v, str) for v in self.levels)


@dataclass(frozen=True)
class EnvelopeSpec:
    """A validated sweep file (see the module docstring)."""

    sampling: str
    seed: int
    samples: int
    strategies: tuple[str, ...]
    disturbance: str
    factors: tuple[Factor, ...]
    fixed: dict = field(default_factory=dict)
    path: str = "<spec>"
    feedback: str = "observer"


def _where(path, table, key=None) -> str:
    return f"{path}: [{table}]" + (f" {key}" if key is not None else "")


def _factor(path: str, name: str, raw, sampling: str) -> Factor:
    if name in FACTOR_ALIASES:
        keys, side, unit, mode = FACTOR_ALIASES[name]
    elif "." in name:
        side = "plant" if name.startswith("plant.") else "both"
        keys, unit, mode = (name.removeprefix("plant."),), "config", "set"
    else:
        raise ConfigError(f"{_where(path, 'factors', name)}: unknown factor (aliases: {', '.join(FACTOR_ALIASES)}; "
                          f"or a dotted config key such as conveyance.e, or plant.<key> for the plant only)")
    if isinstance(raw, list):
        if not raw:
            raise ConfigError(f"{_where(path, 'factors', name)}: empty list of levels")
        kinds = {isinstance(v, str) for v in raw}
        if len(kinds) > 1 or any(isinstance(v, bool) for v in raw):
            raise ConfigError(f"{_where(path, 'factors', name)} = {raw!r}: levels must be all numbers or all text")
        if not isinstance(raw[0], str) and not all(math.isfinite(float(v)) for v in raw):
            raise ConfigError(f"{_where(path, 'factors', name)} = {raw!r}: levels must be finite")
        levels = tuple(raw if isinstance(raw[0], str) else [float(v) for v in raw])
        if len(set(levels)) != len(levels):
            raise ConfigError(f"{_where(path, 'factors', name)} = {raw!r}: repeated level")
        lo, hi = (None, None) if isinstance(raw[0], str) else (min(levels), max(levels))
        return Factor(name, keys, side, mode, unit, levels, lo, hi)
    if isinstance(raw, dict):
        unknown = set(raw) - {"min", "max", "levels"}
        if unknown or not {"min", "max"} <= set(raw):
            raise ConfigError(f"{_where(path, 'factors', name)}: a range is {{ min = .., max = .., levels = .. }} "
                              f"(got keys {sorted(raw)})")
        lo, hi = raw["min"], raw["max"]
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in (lo, hi)) \
                or not lo < hi:
            raise ConfigError(f"{_where(path, 'factors', name)}: min = {lo!r}, max = {hi!r}: need finite min < max")
        n = raw.get("levels", 0 if sampling == "lhs" else None)
        if sampling == "grid" and (not isinstance(n, int) or isinstance(n, bool) or not 2 <= n <= 1000):
            raise ConfigError(f"{_where(path, 'factors', name)}: levels = {n!r}: a grid range needs an integer "
                              f"levels in [2, 1000]")
        levels = tuple(lo + (hi - lo) * k / (n - 1) for k in range(n)) if sampling == "grid" else ()
        return Factor(name, keys, side, mode, unit, levels, float(lo), float(hi))
    raise ConfigError(f"{_where(path, 'factors', name)} = {raw!r}: expected a list of levels or "
                      f"{{ min = .., max = .., levels = .. }}")


def parse_spec(doc: dict, path: str = "<spec>") -> EnvelopeSpec:
    """Validate a parsed sweep document. Raises ConfigError naming the file, table and key. Not RT-safe."""
    from plant_sim.sim.disturbance_sets import DISTURBANCE_SETS
    from controller.study.mrd_strategies import STRATEGY_NAMES

    unknown = set(doc) - {"sweep", "fixed", "factors"}
    if unknown:
        raise ConfigError(f"{path}: unknown table(s) {sorted(unknown)} (allowed: sweep, fixed, factors)")
    sweep = doc.get("sweep", {})
    bad = set(sweep) - {"sampling", "samples", "seed", "strategies", "disturbance", "feedback"}
    if bad:
        raise ConfigError(f"{_where(path, 'sweep')}: unknown key(s) {sorted(bad)}")
    sampling = sweep.get("sampling", "grid")
    if sampling not in SAMPLINGS:
        raise ConfigError(f"{_where(path, 'sweep', 'sampling')} = {sampling!r}: allowed {', '.join(SAMPLINGS)}")
    seed = sweep.get("seed", 0)
    if not isinstance(seed, int) or isinstance(seed, bool) or not 0 <= seed < 2 ** 32:
        raise ConfigError(f"{_where(path, 'sweep', 'seed')} = {seed!r}: an integer in [0, 2^32)")
    samples = sweep.get("samples", 0)
    if sampling == "lhs" and (not isinstance(samples, int) or isinstance(samples, bool) or not 1 <= samples <= 100000):
        raise ConfigError(f"{_where(path, 'sweep', 'samples')} = {samples!r}: lhs needs an integer in [1, 100000]")
    strategies = sweep.get("strategies", ["UC", "BLF-MRD-FT"])
    if not isinstance(strategies, list) or not strategies or any(s not in STRATEGY_NAMES for s in strategies):
        raise ConfigError(f"{_where(path, 'sweep', 'strategies')} = {strategies!r}: a non-empty list of "
                          f"{', '.join(STRATEGY_NAMES)}")
    disturbance = sweep.get("disturbance", "config")
    if disturbance not in DISTURBANCE_SETS:
        raise ConfigError(f"{_where(path, 'sweep', 'disturbance')} = {disturbance!r}: allowed "
                          f"{', '.join(DISTURBANCE_SETS)}")
    feedback = sweep.get("feedback", "observer")
    if feedback not in FEEDBACKS:
        raise ConfigError(f"{_where(path, 'sweep', 'feedback')} = {feedback!r}: allowed {', '.join(FEEDBACKS)}")
    factors_doc = doc.get("factors", {})
    if not isinstance(factors_doc, dict) or not factors_doc:
        raise ConfigError(f"{path}: [factors] must name at least one factor")
    factors = tuple(_factor(path, name, raw, sampling) for name, raw in factors_doc.items())
    fixed = doc.get("fixed", {})
    if not isinstance(fixed, dict):
        raise ConfigError(f"{path}: [fixed] must be a table of dotted config keys")
    return EnvelopeSpec(sampling, seed, int(samples), tuple(dict.fromkeys(strategies)), disturbance, factors,
                        dict(fixed), path, feedback)


def read_spec(path: str | Path) -> EnvelopeSpec:
    """Read and validate a sweep file. Raises ConfigError (file, table, key) on any problem. Not RT-safe."""
    p = Path(path)
    try:
        doc = tomllib.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: cannot read the sweep file ({exc.__class__.__name__}: {exc})") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML ({exc})") from None
    return parse_spec(doc, str(p))
