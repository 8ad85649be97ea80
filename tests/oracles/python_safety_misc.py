"""Oracle: the eta low-pass (``EtaFilter``, ``alpha_for``), the deceleration-onset watch (``TransientWatch``)
and the load at rest (``RestLoad``) as plain Python, the implementations controller/safety/eta_filter.py,
controller/safety/transient.py and controller/service/rest_load.py compiled into their kernels."""
from __future__ import annotations

import math

from io_adapters.states import HoistingPhase

from controller.safety.eta_filter import EtaFilterDesign  # noqa: F401  (the design record is the product's)

NAN = math.nan
_IDLE, _ACCEL, _CONST, _DECEL, _STOPPED = (int(HoistingPhase.IDLE), int(HoistingPhase.ACCELERATION),
                                           int(HoistingPhase.CONSTANT), int(HoistingPhase.DECELERATION),
                                           int(HoistingPhase.STOPPED))


def alpha_for(sigma_T: float, D_min: float, reserve: float, k: float) -> float:
    """alpha of ``design`` without the record (same equations): the fastest first-order low-pass whose
    k-sigma filtered noise fits in the reserve at total load D_min [N]; 1 without noise or load. RT-safe."""
    if not (D_min > 0.0) or sigma_T <= 0.0:
        return 1.0
    # sigma_eta = sqrt(2) sigma_T / D_min; rho = (reserve / (k sigma_eta))^2; alpha = 2 rho / (1 + rho)
    sigma_eta = math.sqrt(2.0) * sigma_T / D_min
    rho = (reserve / (k * sigma_eta)) ** 2
    return min(1.0, 2.0 * rho / (1.0 + rho))


class PythonEtaFilter:
    """The first-order low-pass of the measured eta (``value``); restarts from the next sample after
    ``restart`` or a NaN. RT-safe."""

    __slots__ = ("alpha", "value", "_init", "sigma_T", "reserve", "k", "period_s")

    def __init__(self, alpha: float, sigma_T: float = 0.0, reserve: float = 1.0, k: float = 1.0,
                 period_s: float = 1.0) -> None:
        self.alpha = float(alpha)
        self.value = 0.0
        self._init = True
        self.sigma_T, self.reserve, self.k, self.period_s = float(sigma_T), float(reserve), float(k), float(period_s)

    @classmethod
    def from_design(cls, d: EtaFilterDesign, reserve: float, k: float, period_s: float) -> "PythonEtaFilter":
        """The filter of a design, able to re-derive itself at another load (``follow_load``). Not RT-safe."""
        return cls(d.alpha, d.sigma_T, reserve, k, period_s)

    def follow_load(self, D_min: float) -> float:
        """Re-derive alpha for the smallest total load D_min [N] of the coming trip; returns the ramp lag
        tau = h (1 - alpha) / alpha [s] for the interlock's prediction horizon. RT-safe."""
        self.alpha = alpha_for(self.sigma_T, D_min, self.reserve, self.k)
        return self.period_s * (1.0 - self.alpha) / self.alpha

    def restart(self) -> None:
        self._init = True

    def update(self, eta: float) -> float:
        if self._init or not eta == eta:
            self.value = eta
            self._init = not eta == eta
        else:
            # y_k = y_(k-1) + alpha (x_k - y_(k-1))
            self.value += (eta - self.value) * self.alpha
        return self.value


class PythonTransientWatch:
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


class PythonRestLoad:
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
