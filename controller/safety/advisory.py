"""Pre-trip advisory: the margin a planned trip will keep, predicted from the safe operating envelope
(docs/envelope.md), and the answer to the PLC: permitted, permitted at a reduced acceleration and
deceleration, or refused with a reason.

The table (`hoist-advisory/1`, written by `hoistctl envelope` from a grid sweep) holds the worst margin
Ms = eta_max - J_eta_max of one strategy at every combination of the levels of its factors (some of
direction, payload, e, a_h, vmax; the others are fixed at the values the sweep ran with). A prediction is
conservative: for each numeric factor the two levels that bracket the value (one when it sits on a
level), and the predicted Ms is the minimum over every such corner; a value outside the levels, a
direction or fixed value the table does not hold, or a corner that did not finish, is never
extrapolated: the trip is refused as outside the table. A reduction takes the largest tabulated a_h
below the requested one whose predicted Ms is at least the reserve.

The table's `feedback` says what its runs fed the law: "observer" (the service's loop: noisy sensors and
the Kalman observer) or "full-state" (the plant's state; over-predicts the service's margin at light loads,
docs/envelope.md). A table without the key predates the choice and was swept full-state.

Loading and validation: `AdvisoryTable.load` (not RT-safe, start-up). `advise` runs once per planned trip
with the hoist at rest: bounded work (at most 2^4 corners per candidate level), no I/O, no logging.
"""
from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

from io_adapters.states import AdvisoryDecision, AdvisoryReason

SCHEMA = "hoist-advisory/1"
FACTORS = ("direction", "payload", "e", "a_h", "vmax")
FEEDBACKS = ("observer", "full-state")
#: a value this close to a level (relative to the level spacing) sits on it
ON_LEVEL = 1e-9


class AdvisoryTableError(ValueError):
    """An advisory table that cannot be used: names the file and the field."""


@dataclass(frozen=True)
class Advice:
    """The answer to one planned trip. a_h_permitted [m/s^2] (= requested when permitted, 0 when
    refused), predicted_Ms [1] at the permitted a_h (at the requested one when refused; NaN when outside
    the table)."""

    decision: AdvisoryDecision
    a_h_requested: float
    a_h_permitted: float
    predicted_Ms: float
    reason: AdvisoryReason


class AdvisoryTable:
    """Worst margins of one strategy over a grid of trip factors (see the module docstring)."""

    def __init__(self, factors: list[tuple[str, tuple]], fixed: dict, Ms: list[float], strategy: str,
                 config_hash: str, path: str = "<table>", feedback: str = "full-state"):
        self.names = [n for n, _ in factors]
        self.levels = {n: lv for n, lv in factors}
        self.fixed = dict(fixed)
        self.Ms = list(Ms)
        self.strategy, self.config_hash, self.path, self.feedback = strategy, config_hash, path, feedback
        self._strides = []
        stride = 1
        for n in reversed(self.names):
            self._strides.insert(0, stride)
            stride *= len(self.levels[n])
        if stride != len(self.Ms):
            raise AdvisoryTableError(f"{path}: Ms has {len(self.Ms)} entries, the levels give {stride}")
        if "a_h" not in self.levels:
            raise AdvisoryTableError(f"{path}: factors must include a_h (a reduction chooses among its levels)")

    @classmethod
    def load(cls, path: str | Path) -> "AdvisoryTable":
        """Read and validate a table; AdvisoryTableError names the file and the field. Not RT-safe."""
        p = Path(path)
        try:
            doc = json.loads(p.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise AdvisoryTableError(f"{p}: cannot read the advisory table ({exc.__class__.__name__}: {exc})") from None
        if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
            raise AdvisoryTableError(f"{p}: schema must be {SCHEMA!r}")
        factors = []
        for k, f in enumerate(doc.get("factors", [])):
            name, levels = f.get("name") if isinstance(f, dict) else None, f.get("levels") if isinstance(f, dict) else None
            if name not in FACTORS:
                raise AdvisoryTableError(f"{p}: factors[{k}].name = {name!r}: allowed {', '.join(FACTORS)}")
            if not isinstance(levels, list) or not levels:
                raise AdvisoryTableError(f"{p}: factors[{k}] ({name}).levels: a non-empty list")
            if name == "direction":
                if any(v not in ("up", "down") for v in levels):
                    raise AdvisoryTableError(f"{p}: factors[{k}] (direction).levels = {levels!r}: up / down")
            elif any(not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) for v in levels) \
                    or any(b <= a for a, b in zip(levels, levels[1:])):
                raise AdvisoryTableError(f"{p}: factors[{k}] ({name}).levels: finite numbers in increasing order")
            factors.append((name, tuple(levels)))
        fixed = doc.get("fixed", {})
        missing = [n for n in FACTORS if n not in dict(factors) and n not in fixed]
        if missing:
            raise AdvisoryTableError(f"{p}: fixed must give the value of every factor not swept (missing {missing})")
        Ms = doc.get("Ms")
        if not isinstance(Ms, list) or any(v is not None and not isinstance(v, (int, float)) for v in Ms):
            raise AdvisoryTableError(f"{p}: Ms: a list of numbers (null for a point that did not finish)")
        feedback = doc.get("feedback", "full-state")
        if feedback not in FEEDBACKS:
            raise AdvisoryTableError(f"{p}: feedback = {feedback!r}: allowed {', '.join(FEEDBACKS)}")
        return cls(factors, fixed, [math.nan if v is None else float(v) for v in Ms], str(doc.get("strategy", "?")),
                   str(doc.get("config_hash", "?")), str(p), feedback)

    def _brackets(self, name: str, value):
        """Level indices around `value` (one on a level, two between levels), or None outside."""
        lv = self.levels[name]
        if name == "direction":
            return (lv.index(value),) if value in lv else None
        span = (lv[-1] - lv[0]) or 1.0
        for i, level in enumerate(lv):
            if abs(value - level) <= ON_LEVEL * span:
                return (i,)
        if not lv[0] < value < lv[-1]:
            return None
        hi = next(i for i, level in enumerate(lv) if level > value)
        return (hi - 1, hi)

    def predict(self, trip: dict) -> float:
        """Conservative Ms of a trip {direction, payload, e, a_h, vmax}: the minimum over the bracketing
        corners; NaN when the trip lies outside the table (or a corner did not finish)."""
        for name, value in self.fixed.items():
            if name in trip and trip[name] != value and not (
                    isinstance(value, float) and abs(trip[name] - value) <= 1e-6 * max(1.0, abs(value))):
                return math.nan
        brackets = []
        for name in self.names:
            b = self._brackets(name, trip[name])
            if b is None:
                return math.nan
            brackets.append(b)
        worst = math.inf
        for corner in itertools.product(*brackets):
            ms = self.Ms[sum(i * s for i, s in zip(corner, self._strides))]
            if math.isnan(ms):
                return math.nan
            worst = min(worst, ms)
        return worst

    def advise(self, trip: dict, reserve: float) -> Advice:
        """The answer to a planned trip {direction, payload, e, a_h, vmax} with the margin reserve [1]
        the predicted Ms must keep."""
        a_req = float(trip["a_h"])
        ms = self.predict(trip)
        if math.isnan(ms):
            return Advice(AdvisoryDecision.REFUSED, a_req, 0.0, math.nan, AdvisoryReason.OUTSIDE_TABLE)
        if ms >= reserve:
            return Advice(AdvisoryDecision.PERMITTED, a_req, a_req, ms, AdvisoryReason.NONE)
        for a in sorted((a for a in self.levels["a_h"] if a < a_req), reverse=True):
            ms_a = self.predict({**trip, "a_h": a})
            if not math.isnan(ms_a) and ms_a >= reserve:
                return Advice(AdvisoryDecision.REDUCED, a_req, a, ms_a, AdvisoryReason.ENVELOPE)
        return Advice(AdvisoryDecision.REFUSED, a_req, 0.0, ms, AdvisoryReason.ENVELOPE)


def estimate_load_at_rest(T1: float, T2: float, g: float, a: float) -> tuple[float, float]:
    """Suspended mass [kg] and eccentricity [m] from the static rope tensions [N] (Eq. 3-4 inverted:
    ms = (T1 + T2) / g, e = a (T1 - T2) / (T1 + T2)); a [m] half spacing of the suspension points.
    RT-safe."""
    W = T1 + T2
    return W / g, a * (T1 - T2) / W
