"""Interlock state machine (OK -> WARN -> TRIP, and FAULT for I/O or internal failure).

* WARN when the margin eta_max - |eta| falls below `warn_margin` for at least `warn_min_s`; it clears
  when the margin is back above warn_margin + `hysteresis`.
* TRIP when |eta| >= eta_max (evaluated only above the empty-conveyance gate `min_total_load`).
* FAULT when the runtime reports an input or internal fault (stale/invalid signals, ...).
* TRIP and FAULT latch until `reset()`, which is accepted only when the cause has cleared.
* A new instance starts in FAULT with reason STARTUP ("never resume a latched condition by itself"):
  the first reset after healthy inputs arms it.
RT-safe: `evaluate` allocates nothing. Reason codes are stable integers (they go on the PLC frame).
"""
from __future__ import annotations

OK, WARN, TRIP, FAULT = 0, 1, 2, 3
STATE_NAMES = ("OK", "WARN", "TRIP", "FAULT")

R_NONE = 0
R_MARGIN_LOW = 1
R_ETA_LIMIT = 2
R_INPUT_STALE = 3
R_INPUT_INVALID = 4
R_INTERNAL = 5
R_STARTUP = 6
REASON_NAMES = ("none", "margin_low", "eta_limit", "input_stale", "input_invalid", "internal", "startup")


class Interlock:
    def __init__(self, eta_max: float, warn_margin: float = 0.02, hysteresis: float = 0.005, warn_min_s: float = 0.01,
                 min_total_load: float = 5.0e4) -> None:
        if not (0 < eta_max < 1):
            raise ValueError(f"interlock: eta_max = {eta_max!r} must be in (0, 1)")
        if not (0 <= warn_margin < eta_max):
            raise ValueError(f"interlock: warn_margin = {warn_margin!r} must be in [0, eta_max)")
        self.eta_max = eta_max
        self.warn_margin = warn_margin
        self.hysteresis = hysteresis
        self.warn_min_s = warn_min_s
        self.min_total_load = min_total_load
        self.state = FAULT
        self.reason = R_STARTUP
        self._below_since = None
        self._cause_active = True
        self.transitions = 0

    def evaluate(self, t: float, eta: float, total_load: float, input_fault: int = R_NONE) -> int:
        """Advance the state machine with the latest imbalance (eta from the measured tensions), the
        total load T1 + T2 [N] and an input/internal fault reason (R_NONE if healthy). RT-safe."""
        prev = self.state
        if input_fault != R_NONE:
            self._cause_active = True
            if self.state != FAULT:
                self.state, self.reason = FAULT, input_fault
        elif self.state == FAULT:
            self._cause_active = False
        elif self.state == TRIP:
            self._cause_active = total_load >= self.min_total_load and abs(eta) >= self.eta_max
        elif total_load >= self.min_total_load and not (eta == eta):  # NaN
            self.state, self.reason, self._cause_active = FAULT, R_INPUT_INVALID, True
        elif total_load >= self.min_total_load and abs(eta) >= self.eta_max:
            self.state, self.reason, self._cause_active = TRIP, R_ETA_LIMIT, True
        else:
            margin = self.eta_max - abs(eta) if total_load >= self.min_total_load else self.eta_max
            if margin < self.warn_margin:
                if self._below_since is None:
                    self._below_since = t
                if self.state == OK and t - self._below_since >= self.warn_min_s:
                    self.state, self.reason = WARN, R_MARGIN_LOW
            else:
                self._below_since = None
                if self.state == WARN and margin > self.warn_margin + self.hysteresis:
                    self.state, self.reason = OK, R_NONE
        if self.state != prev:
            self.transitions += 1
        return self.state

    def reset(self) -> bool:
        """Manual reset of a latched TRIP/FAULT; accepted only when the cause has cleared."""
        if self.state in (TRIP, FAULT) and not self._cause_active:
            self.state, self.reason = OK, R_NONE
            self._below_since = None
            self.transitions += 1
            return True
        return False

    @property
    def name(self) -> str:
        return STATE_NAMES[self.state]
