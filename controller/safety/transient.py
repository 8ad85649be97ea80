"""The excursion of eta the deceleration onset will excite, predicted from its twin earlier in the same
trip: the predicted-margin WARN ahead of a scheduled change of acceleration (docs/interlocks.md,
"Ahead of the deceleration onset").

The trapezoidal profile changes the conveyance's acceleration four times: +a_h at the start, -a_h at the
end of the acceleration (t1), -a_h at the start of the deceleration (t2) and +a_h at the stop. A plant
transient excited by such a change (guide contacts, rope dynamics) is not in the estimator's model, so
the model's eta_dot does not see it coming. The two mid-trip changes are the same jump of the same sign
through the same ropes and guides: measured through the service on the combined case (e = 0.08 m,
a_h = 0.80 m/s^2, 50 t), the filtered eta rose by +0.044 within 0.35 s after t1 and by +0.0445 within
0.30 s after t2. So the excursion measured after t1 is a measurement, not a model, of what t2 will do.

``TransientWatch`` measures, after the PLC reports the end of the acceleration (phase ACCELERATION ->
CONSTANT), the largest rise and fall of the filtered eta relative to its value before the change, over
``window_s``; in the constant-speed stage it predicts the time to the deceleration onset from the
encoder and the PLC's plan,

    tau = (lift - s - v^2 / (2 a_h)) / v,

and while tau <= the interlock's WARN horizon, and for ``window_s`` after the onset, returns the
predicted extreme |eta| = max(|eta_0 + rise|, |eta_0 - fall|) (eta_0: now before the onset, the value at
the onset after it). The interlock turns a predicted margin below warn_margin into WARN margin_predicted
(``Interlock.evaluate(..., eta_jump=)``). Nothing is predicted before a twin has been measured in the
present trip, nor across trips (another load or direction excites another transient). Only a WARN: the
TRIP stays with the measured and the model-predicted eta.

The state is a float64 and an int64 vector (controller/safety/arena.py); the service's update kernel runs
``transient_update`` on them in place, ``TransientWatch.update`` is the same kernel.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from io_adapters.states import HoistingPhase

from controller.safety.arena import float_field, int_field, set_vectors

__all__ = ["TransientWatch"]

NAN = math.nan
_IDLE, _ACCEL, _CONST, _DECEL, _STOPPED = (int(HoistingPhase.IDLE), int(HoistingPhase.ACCELERATION),
                                           int(HoistingPhase.CONSTANT), int(HoistingPhase.DECELERATION),
                                           int(HoistingPhase.STOPPED))


# the state vectors: floats, ints
TW_WINDOW, TW_RISE, TW_FALL, TW_T_JUMP, TW_ETA0, TW_ETA_LAST, TW_TAU = range(7)
TW_MEASURING, TW_ONSET, TW_PHASE = range(3)


@numba.njit(cache=True)
def transient_restart(F, I):
    """``TransientWatch.restart`` on the state vectors. RT-safe."""
    F[TW_RISE] = NAN
    F[TW_FALL] = NAN
    F[TW_T_JUMP] = NAN
    F[TW_ETA0] = NAN
    I[TW_MEASURING] = 0
    I[TW_ONSET] = 0
    I[TW_PHASE] = _IDLE
    F[TW_ETA_LAST] = NAN
    F[TW_TAU] = NAN


@numba.njit(cache=True)
def transient_update(F, I, t, phase, eta_f, s, v, a_h, lift, horizon_s):
    """``TransientWatch.update`` on the state vectors (max(a, b) written as Python's: b only when b > a).
    RT-safe."""
    prev = I[TW_PHASE]
    I[TW_PHASE] = phase
    if phase == _IDLE or phase == _STOPPED:
        if prev != phase:
            transient_restart(F, I)
            I[TW_PHASE] = phase
        F[TW_ETA_LAST] = eta_f
        return NAN
    if prev == _ACCEL and phase == _CONST:
        # the end of the acceleration: measure its excursion from the value before the change
        F[TW_T_JUMP] = t
        F[TW_ETA0] = F[TW_ETA_LAST]
        F[TW_RISE] = 0.0
        F[TW_FALL] = 0.0
        I[TW_MEASURING] = 1
    elif prev == _CONST and phase == _DECEL and F[TW_RISE] == F[TW_RISE] and I[TW_MEASURING] == 0:
        # the deceleration onset: hold the prediction from the value at the onset for window_s
        F[TW_T_JUMP] = t
        F[TW_ETA0] = F[TW_ETA_LAST]
        I[TW_ONSET] = 1
    F[TW_ETA_LAST] = eta_f
    if I[TW_MEASURING] != 0:
        d = eta_f - F[TW_ETA0]
        if d > F[TW_RISE]:
            F[TW_RISE] = d
        if -d > F[TW_FALL]:
            F[TW_FALL] = -d
        if t - F[TW_T_JUMP] >= F[TW_WINDOW]:
            I[TW_MEASURING] = 0
        F[TW_TAU] = NAN
        return NAN
    rise = F[TW_RISE]
    if rise != rise:
        return NAN
    if I[TW_ONSET] != 0:
        if t - F[TW_T_JUMP] > F[TW_WINDOW]:
            I[TW_ONSET] = 0
            return NAN
        eta0 = F[TW_ETA0]
        a = abs(eta0 + rise)
        b = abs(eta0 - F[TW_FALL])
        return b if b > a else a
    if phase != _CONST or not (v > 0.0 and a_h > 0.0):
        F[TW_TAU] = NAN
        return NAN
    # tau = (lift - s - v^2 / (2 a_h)) / v: the distance left before the braking distance, at v
    tau = (lift - s - v * v / (2.0 * a_h)) / v
    F[TW_TAU] = tau
    if tau > horizon_s:
        return NAN
    a = abs(eta_f + rise)
    b = abs(eta_f - F[TW_FALL])
    return b if b > a else a


class TransientWatch:
    """The twin-jump predictor of one trip. ``window_s`` [s]: how long after a change of acceleration its
    excursion is measured (and held after the deceleration onset). RT-safe ``update`` and ``restart``."""

    __slots__ = ("_F", "_I", "_Fm", "_Im")

    window_s = float_field(TW_WINDOW)
    rise = float_field(TW_RISE, "[1] largest eta_f - eta_0 after the end of the acceleration")
    fall = float_field(TW_FALL, "[1] largest eta_0 - eta_f after it")
    tau = float_field(TW_TAU, "[s] predicted time to the deceleration onset (NaN outside the constant stage)")
    _t_jump = float_field(TW_T_JUMP)
    _eta0 = float_field(TW_ETA0)
    _eta_last = float_field(TW_ETA_LAST)
    _measuring = int_field(TW_MEASURING, flag=True)
    _onset = int_field(TW_ONSET, flag=True)
    _phase = int_field(TW_PHASE)

    def __init__(self, window_s: float) -> None:
        if not (window_s > 0.0 and math.isfinite(window_s)):
            raise ValueError(f"window_s = {window_s!r}: must be a finite time > 0 s")
        set_vectors(self, np.zeros(7), np.zeros(3, dtype=np.int64))
        self.window_s = float(window_s)
        self.restart()

    def _state(self):
        return (self._F, self._I)

    def _bind(self, views) -> None:
        set_vectors(self, *views)

    def restart(self) -> None:
        """Forget the present trip's twin (a new trip, or inputs not trusted). RT-safe."""
        transient_restart(self._F, self._I)

    def update(self, t: float, phase: int, eta_f: float, s: float, v: float, a_h: float, lift: float,
               horizon_s: float) -> float:
        """One trusted period: t [s], the PLC's ``phase``, the filtered eta, the encoder's hoisted distance s
        [m] and speed magnitude v [m/s], the plan's a_h [m/s^2] and lift [m], the interlock's WARN horizon
        [s]. Returns the predicted extreme |eta| of the coming deceleration onset, NaN when there is none
        to predict. RT-safe."""
        return transient_update(self._F, self._I, t, int(phase), eta_f, s, v, a_h, lift, horizon_s)
