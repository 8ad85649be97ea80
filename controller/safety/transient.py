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
"""
from __future__ import annotations

import math

from io_adapters.states import HoistingPhase

__all__ = ["TransientWatch"]

NAN = math.nan
_IDLE, _ACCEL, _CONST, _DECEL, _STOPPED = (int(HoistingPhase.IDLE), int(HoistingPhase.ACCELERATION),
                                           int(HoistingPhase.CONSTANT), int(HoistingPhase.DECELERATION),
                                           int(HoistingPhase.STOPPED))


class TransientWatch:
    """The twin-jump predictor of one trip. ``window_s`` [s]: how long after a change of acceleration its
    excursion is measured (and held after the deceleration onset). RT-safe ``update`` and ``restart``."""

    def __init__(self, window_s: float) -> None:
        if not (window_s > 0.0 and math.isfinite(window_s)):
            raise ValueError(f"window_s = {window_s!r}: must be a finite time > 0 s")
        self.window_s = float(window_s)
        self.restart()

    def restart(self) -> None:
        """Forget the present trip's twin (a new trip, or inputs not trusted). RT-safe."""
        self.rise = NAN      # [1] largest eta_f - eta_0 after the end of the acceleration
        self.fall = NAN      # [1] largest eta_0 - eta_f after it
        self._t_jump = NAN   # [s] time of the change being measured, or of the deceleration onset
        self._eta0 = NAN     # [1] filtered eta just before that change
        self._measuring = False
        self._onset = False  # after the deceleration onset, within window_s
        self._phase = _IDLE
        self._eta_last = NAN
        self.tau = NAN       # [s] predicted time to the deceleration onset (NaN outside the constant stage)

    def update(self, t: float, phase: int, eta_f: float, s: float, v: float, a_h: float, lift: float,
               horizon_s: float) -> float:
        """One trusted period: t [s], the PLC's ``phase``, the filtered eta, the encoder's hoisted distance s
        [m] and speed magnitude v [m/s], the plan's a_h [m/s^2] and lift [m], the interlock's WARN horizon
        [s]. Returns the predicted extreme |eta| of the coming deceleration onset, NaN when there is none
        to predict. RT-safe."""
        prev = self._phase
        self._phase = phase
        if phase == _IDLE or phase == _STOPPED:
            if prev != phase:
                self.restart()
                self._phase = phase
            self._eta_last = eta_f
            return NAN
        if prev == _ACCEL and phase == _CONST:
            # the end of the acceleration: measure its excursion from the value before the change
            self._t_jump, self._eta0 = t, self._eta_last
            self.rise = self.fall = 0.0
            self._measuring = True
        elif prev == _CONST and phase == _DECEL and self.rise == self.rise and not self._measuring:
            # the deceleration onset: hold the prediction from the value at the onset for window_s
            self._t_jump, self._eta0, self._onset = t, self._eta_last, True
        self._eta_last = eta_f
        if self._measuring:
            d = eta_f - self._eta0
            if d > self.rise:
                self.rise = d
            if -d > self.fall:
                self.fall = -d
            if t - self._t_jump >= self.window_s:
                self._measuring = False
            self.tau = NAN
            return NAN
        if self.rise != self.rise:
            return NAN
        if self._onset:
            if t - self._t_jump > self.window_s:
                self._onset = False
                return NAN
            eta0 = self._eta0
            return max(abs(eta0 + self.rise), abs(eta0 - self.fall))
        if phase != _CONST or not (v > 0.0 and a_h > 0.0):
            self.tau = NAN
            return NAN
        # tau = (lift - s - v^2 / (2 a_h)) / v: the distance left before the braking distance, at v
        self.tau = (lift - s - v * v / (2.0 * a_h)) / v
        if self.tau > horizon_s:
            return NAN
        return max(abs(eta_f + self.rise), abs(eta_f - self.fall))
