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
and ``depart`` are RT-safe (no allocation). The state is a float64 and an int64 vector
(controller/safety/arena.py): the service's update kernel runs ``rest_at_rest`` and ``rest_depart`` on its
place in the state arena; the methods are the same kernels.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from controller.safety.arena import float_field, int_field, set_vectors

__all__ = ["RestLoad"]

# the state vectors: floats, ints
RL_G, RL_MASS, RL_RATED, RL_TOL, RL_ALPHA, RL_W_CONFIG, RL_W_REST, RL_PAYLOAD_MEASURED, RL_PAYLOAD_DECLARED = range(9)
RL_INIT, RL_FAULT, RL_DEPARTURES = range(3)


@numba.njit(cache=True)
def rest_at_rest(F, I, total_load):
    """``RestLoad.at_rest`` on the state vectors: w_rest [N]. RT-safe."""
    if I[RL_INIT] != 0:
        F[RL_W_REST] = total_load
        I[RL_INIT] = 0
    else:
        # w_rest += (T1 + T2 - w_rest) * period / tau
        F[RL_W_REST] += (total_load - F[RL_W_REST]) * F[RL_ALPHA]
    I[RL_FAULT] = 0
    return F[RL_W_REST]


@numba.njit(cache=True)
def rest_depart(F, I, declared, declared_kg):
    """``RestLoad.depart`` on the state vectors: True when the payload is not acceptable. RT-safe."""
    # payload = W_rest / g - m_conveyance
    p = F[RL_W_REST] / F[RL_G] - F[RL_MASS]
    F[RL_PAYLOAD_MEASURED] = p
    F[RL_PAYLOAD_DECLARED] = declared_kg if declared else math.nan
    tol = F[RL_TOL]
    bad = not (-tol <= p <= F[RL_RATED] + tol)
    if declared and not abs(declared_kg - p) <= tol:
        bad = True
    I[RL_FAULT] = 1 if bad else 0
    I[RL_DEPARTURES] += 1
    return bad


class RestLoad:
    g = float_field(RL_G)
    mass_kg = float_field(RL_MASS)
    rated_kg = float_field(RL_RATED)
    tol_kg = float_field(RL_TOL)
    alpha = float_field(RL_ALPHA)
    w_config = float_field(RL_W_CONFIG, "[N] the configured trip, until a measurement at rest")
    w_rest = float_field(RL_W_REST, "[N] the averaged T1 + T2 at rest")
    payload_measured_kg = float_field(RL_PAYLOAD_MEASURED)
    payload_declared_kg = float_field(RL_PAYLOAD_DECLARED)
    _init = int_field(RL_INIT, flag=True)
    fault = int_field(RL_FAULT, "the departure verdict of the present trip", flag=True)
    departures = int_field(RL_DEPARTURES)

    def __init__(self, cfg, period_s: float) -> None:
        c, il = cfg["conveyance"], cfg["interlock"]
        set_vectors(self, np.zeros(9), np.zeros(3, dtype=np.int64))
        self.g = cfg["environment"]["g"]
        self.mass_kg = c["mass_kg"]
        self.rated_kg = c["payload_rated_kg"]
        self.tol_kg = il["payload_tol_kg"]
        self.alpha = min(1.0, period_s / il["rest_filter_s"])
        self.w_config = c["ms"] * self.g   # [N] the configured trip, until a measurement at rest
        self.reset()

    def _state(self):
        return (self._F, self._I)

    def _bind(self, views) -> None:
        set_vectors(self, *views)

    def reset(self) -> None:
        self.w_rest = self.w_config
        self._init = True
        self.payload_measured_kg = self.w_rest / self.g - self.mass_kg
        self.payload_declared_kg = math.nan
        self.fault = False   # the departure verdict of the present trip
        self.departures = 0

    def restart_average(self) -> None:
        """The next sample at rest starts the average afresh (inputs were lost). RT-safe."""
        self._I[RL_INIT] = 1

    def at_rest(self, total_load: float) -> float:
        """One trusted sample of T1 + T2 [N] at rest; returns w_rest [N]. A new rest clears the previous
        trip's verdict (its cause is gone; a latched FAULT still waits for the acknowledgement). RT-safe."""
        return rest_at_rest(self._F, self._I, total_load)

    def depart(self, declared: bool, declared_kg: float) -> bool:
        """The trip starts: judge the measured payload (and the PLC's declaration, if any) and return True
        when they are not acceptable. RT-safe."""
        return bool(rest_depart(self._F, self._I, bool(declared), float(declared_kg)))
