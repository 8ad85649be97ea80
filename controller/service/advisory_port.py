"""The service's pre-trip advisory (docs/envelope.md "The advisory in the service"): at rest before each
trip, the payload and eccentricity measured by the static load cells and the PLC's planned trip
(HOIST_Trip: direction, a_h, v_max) are looked up in the envelope table (controller/safety/advisory.py)
and the answer goes to the PLC on CTRL_Advisory; at departure the answer is latched (the trip runs on it)
until the next rest.

The load at rest: T1 + T2 is the service's rest-load average (controller/service/rest_load.py); T1 - T2
is low-passed here with the same filter. Inverting the statics (Eq. 3-4):

    ms = (T1 + T2) / g,   payload = ms - conveyance.mass_kg,   e = a (T1 - T2) / (T1 + T2)

A table that holds e >= 0 only is looked up by |e| (the two ropes are nominally identical, so an
eccentricity toward rope 2 behaves like one toward rope 1); a table with signed levels by e itself. A measured value within 3 standard deviations of the estimate's noise (load-cell
noise through the rest filter) beyond the table's first or last level is taken on that level: the
measurement cannot tell them apart; anything further out is outside the table and refused.

The prediction runs at ``advisory.rate_hz`` (every n-th period at rest), not every period: one prediction
is at most 2^4 table corners per candidate a_h, well inside a period but not free. Not RT-safe to build
(loads and validates the table); ``update`` is RT-safe apart from the bounded prediction (a few small
dicts per prediction, at the advisory rate only).
"""
from __future__ import annotations

import math
from pathlib import Path

from io_adapters.states import AdvisoryDecision, AdvisoryReason

from controller.safety.advisory import Advice, AdvisoryTable, AdvisoryTableError, estimate_load_at_rest

__all__ = ["AdvisoryPort", "load_table", "DECISION_TEXT"]

#: demo JSON / telemetry spelling of the decisions
DECISION_TEXT = {AdvisoryDecision.PERMITTED: "permitted", AdvisoryDecision.REDUCED: "reduced",
                 AdvisoryDecision.REFUSED: "refused", AdvisoryDecision.UNAVAILABLE: "unavailable"}
#: estimates within this many standard deviations beyond the table's edge sit on the edge
EDGE_SIGMAS = 3.0


def table_path(cfg) -> Path | None:
    """The configured table's path (relative paths from the configuration file's folder), None when off."""
    raw = cfg["advisory"]["table"]
    if not raw:
        return None
    p = Path(raw).expanduser()
    if not p.is_absolute() and getattr(cfg, "path", None):
        p = Path(cfg.path).parent / p
    return p


def load_table(cfg) -> AdvisoryTable | None:
    """Load and validate the configured table once at start-up (None when advisory.table is ""). Raises
    AdvisoryTableError naming advisory.table, the file and the field. Not RT-safe."""
    p = table_path(cfg)
    if p is None:
        return None
    try:
        table = AdvisoryTable.load(p)
    except AdvisoryTableError as exc:
        raise AdvisoryTableError(f"advisory.table = {cfg['advisory']['table']!r}: {exc}") from None
    unknown = [n for n in table.names if n not in ("direction", "payload", "e", "a_h", "vmax")]
    if unknown:
        raise AdvisoryTableError(f"advisory.table = {str(p)!r}: factors {unknown} cannot be measured before a trip")
    return table


class AdvisoryPort:
    """The advisory state of the service: the present answer and its inputs (attributes read by the
    telemetry, the status line and the demo report)."""

    def __init__(self, cfg, period_s: float, rest_alpha: float, table: AdvisoryTable | None = None,
                 loaded: bool = False) -> None:
        a = cfg["advisory"]
        self.table = table if loaded else load_table(cfg)
        self.reserve = a["reserve_Ms"]
        self.every = max(1, int(round(1.0 / (a["rate_hz"] * period_s))))
        self.g = cfg["environment"]["g"]
        self.a_half = cfg["conveyance"]["a"]
        self.mass_kg = cfg["conveyance"]["mass_kg"]
        self.alpha = rest_alpha
        # the estimate's noise: sigma_T per cell through the first-order rest filter (variance alpha/(2-alpha))
        se = cfg["sensors"]
        sigma_T = se["load_cell_noise_fs"] * se["load_cell_fs"]
        self._sigma_sum = math.sqrt(2.0) * sigma_T * math.sqrt(rest_alpha / (2.0 - rest_alpha))   # [N]
        self.reset()

    def reset(self) -> None:
        self.d_rest = 0.0       # [N] low-passed T1 - T2 at rest
        self._init = True
        self._k = 0
        self.payload_kg = math.nan
        self.e_m = math.nan
        self.latched = False
        self.decisions = 0      # answers computed (at the advisory rate)
        self.changed = False    # the decision or reason changed at the last prediction (an event record)
        self.advice = Advice(AdvisoryDecision.UNAVAILABLE, math.nan, 0.0, math.nan,
                             AdvisoryReason.NO_TABLE if self.table is None else AdvisoryReason.NOT_AT_REST)
        self.trip_answer = None  # (advice, payload_kg, e_m) latched at the last departure
        self.trip = {"direction": "up", "payload": math.nan, "e": math.nan, "a_h": math.nan, "vmax": math.nan}

    def _snap(self, name: str, value: float, sigma: float) -> float:
        lv = self.table.levels.get(name) if self.table is not None else None
        if lv is None:
            return value
        tol = EDGE_SIGMAS * sigma
        if lv[0] - tol <= value < lv[0]:
            return lv[0]
        if lv[-1] < value <= lv[-1] + tol:
            return lv[-1]
        return value

    def at_rest(self, T1: float, T2: float, w_rest: float, down: bool, a_h: float, v_max: float) -> bool:
        """One trusted period at rest: follow T1 - T2 and, every n-th call, predict the planned trip.
        Returns True when the decision or its reason changed (the caller logs an event). RT-safe (bounded)."""
        self.latched = False
        if self._init:
            self.d_rest = T1 - T2
            self._init = False
        else:
            # d_rest += (T1 - T2 - d_rest) * period / tau
            self.d_rest += (T1 - T2 - self.d_rest) * self.alpha
        k = self._k
        self._k = k + 1
        if k % self.every != 0:
            return False
        W = w_rest
        # ms = W / g, e = a (T1 - T2) / W  (Eq. 3-4 inverted)
        ms, e = estimate_load_at_rest(0.5 * (W + self.d_rest), 0.5 * (W - self.d_rest), self.g, self.a_half)
        self.payload_kg, self.e_m = ms - self.mass_kg, e
        old = self.advice
        if self.table is None:
            self.advice = Advice(AdvisoryDecision.UNAVAILABLE, a_h, 0.0, math.nan, AdvisoryReason.NO_TABLE)
        else:
            sigma_p = self._sigma_sum / self.g
            sigma_e = self.a_half * self._sigma_sum / W if W > 0.0 else 0.0
            trip = self.trip
            trip["direction"] = "down" if down else "up"
            trip["payload"] = self._snap("payload", self.payload_kg, sigma_p)
            e_lv = self.table.levels.get("e")
            # a table with e >= 0 only: looked up by |e| (nominally identical ropes); a signed table by e
            trip["e"] = self._snap("e", e if e_lv is not None and e_lv[0] < 0.0 else abs(e), sigma_e)
            trip["a_h"], trip["vmax"] = a_h, v_max
            self.advice = self.table.advise(trip, self.reserve)
        self.decisions += 1
        self.changed = old.decision != self.advice.decision or old.reason != self.advice.reason
        return self.changed

    def depart(self) -> None:
        """The trip starts: the present answer is the one the trip runs on, until the next rest. RT-safe."""
        self.latched = True
        self._init = True
        self.trip_answer = (self.advice, self.payload_kg, self.e_m)   # a tuple per trip, at departure only

    def inputs_lost(self) -> None:
        """Inputs not trusted: the estimate restarts from the next trusted sample (an answer already given
        stays until the next prediction). RT-safe."""
        self._init = True

    def as_dict(self) -> dict:
        """The demo report's ``advisory`` block: the answer the last trip departed on (the present answer
        before any departure), with ``departed``. Not RT-safe."""
        departed = self.trip_answer is not None
        a, payload, e = self.trip_answer if departed else (self.advice, self.payload_kg, self.e_m)

        def num(x):
            return None if math.isnan(x) else x
        return {"decision": DECISION_TEXT[a.decision], "a_h_requested": num(a.a_h_requested),
                "a_h_permitted": a.a_h_permitted, "predicted_Ms": num(a.predicted_Ms), "reason": a.reason.name.lower(),
                "payload_estimated_kg": num(payload), "e_estimated_m": num(e), "reserve_Ms": self.reserve,
                "departed": departed, "latched": self.latched, "decisions": self.decisions,
                "table": None if self.table is None else self.table.path,
                "table_feedback": None if self.table is None else self.table.feedback}
