"""The measured load at rest and the payload verdict at departure (docs/interlocks.md "Limits that follow
the load", docs/can-bus.md HOIST_Trip).

While the conveyance is at rest at a station (PLC phase IDLE or STOPPED) and the inputs are trusted, the
total rope load T1 + T2 is averaged (first-order low-pass, ``interlock.rest_filter_s``): that average,
``w_rest`` [N], is the suspended weight the interlock's load gates follow and the expected load of the
trip is built on. At departure (the phase leaves IDLE/STOPPED) the measured payload

    payload = w_rest / g - conveyance.mass_kg

is compared with the range [-tol, payload_rated_kg + tol] and, when the PLC declares one
(HOIST_Trip.PayloadDeclared), with the PLC's payload: a difference above ``interlock.payload_tol_kg``
is the trip's load fault (the service reports it as ``load_implausible``). The load cells win: the
gates always follow the measured load, the declaration only checks it. Not RT-safe to build; ``at_rest``
and ``depart`` are RT-safe (no allocation).
"""
from __future__ import annotations

import math

__all__ = ["RestLoad"]


class RestLoad:
    def __init__(self, cfg, period_s: float) -> None:
        c, il = cfg["conveyance"], cfg["interlock"]
        self.g = cfg["environment"]["g"]
        self.mass_kg = c["mass_kg"]
        self.rated_kg = c["payload_rated_kg"]
        self.tol_kg = il["payload_tol_kg"]
        self.alpha = min(1.0, period_s / il["rest_filter_s"])
        self.w_config = c["ms"] * self.g   # [N] the configured trip, until a measurement at rest
        self.reset()

    def reset(self) -> None:
        self.w_rest = self.w_config
        self._init = True
        self.payload_measured_kg = self.w_rest / self.g - self.mass_kg
        self.payload_declared_kg = math.nan
        self.fault = False   # the departure verdict of the present trip
        self.departures = 0

    def restart_average(self) -> None:
        """The next sample at rest starts the average afresh (inputs were lost). RT-safe."""
        self._init = True

    def at_rest(self, total_load: float) -> float:
        """One trusted sample of T1 + T2 [N] at rest; returns w_rest [N]. A new rest clears the previous
        trip's verdict (its cause is gone; a latched FAULT still waits for the acknowledgement). RT-safe."""
        if self._init:
            self.w_rest = total_load
            self._init = False
        else:
            # w_rest += (T1 + T2 - w_rest) * period / tau
            self.w_rest += (total_load - self.w_rest) * self.alpha
        self.fault = False
        return self.w_rest

    def depart(self, declared: bool, declared_kg: float) -> bool:
        """The trip starts: judge the measured payload (and the PLC's declaration, if any) and return True
        when they are not acceptable. RT-safe."""
        # payload = W_rest / g - m_conveyance
        p = self.w_rest / self.g - self.mass_kg
        self.payload_measured_kg = p
        self.payload_declared_kg = declared_kg if declared else math.nan
        tol = self.tol_kg
        bad = not (-tol <= p <= self.rated_kg + tol)
        if declared and not abs(declared_kg - p) <= tol:
            bad = True
        self.fault = bad
        self.departures += 1
        return bad
