"""Plausibility of the drum encoder (HOIST_Encoder: position s, velocity sdot, the PLC's hoisting phase),
docs/interlocks.md "Encoder plausibility".

The service uses s for the rope length (l = l0 - d s) and sdot for the rope speed (v = -d sdot); the
transport only proves that the frame arrived intact, not that its values are physical. Three checks,
each written on |sdot| or on differences so that hoisting and lowering trips (either sign of sdot) are
judged alike:

* speed limit: |sdot| <= v_peak + encoder_speed_tol, v_peak = min(v_max, sqrt(a_h * lift)) the largest
  speed of the configured trapezoidal profile (a short lift never reaches v_max);
* speed against the phase: at rest (PLC phase IDLE or STOPPED) |sdot| <= encoder_speed_tol;
* position against the integrated speed: r = s - s_int with the trapezoidal integral
  s_int(k) = s_int(k-1) + (sdot(k) + sdot(k-1)) / 2 * dt_k, |r| <= encoder_position_tol; and the
  position inside [-encoder_position_tol, S_MAX] (the frame's range).

A finding must persist ``encoder_min_s`` before it is reported (one glitch is not a fault; a frozen or
wrong value persists). The integral is anchored to the measured position when the check (re)starts
(activation, after untrusted inputs) and when the PLC reports the conveyance back at the loading station
(a phase change into IDLE: a new trip starts from a new station position).
RT-safe: ``check`` and ``restart`` allocate nothing and do not log.
"""
from __future__ import annotations

import math

from io_adapters.states import HoistingPhase, Reason

_IDLE, _STOPPED = HoistingPhase.IDLE, HoistingPhase.STOPPED
R_NONE, R_ENCODER_SPEED, R_ENCODER_POSITION = Reason.NONE, Reason.ENCODER_SPEED, Reason.ENCODER_POSITION


class EncoderCheck:
    __slots__ = ("v_limit", "v_rest", "s_tol", "s_max", "min_cycles", "s_int", "sdot_prev", "phase_prev",
                 "_n_speed", "_n_pos", "residual")

    def __init__(self, v_max: float, a_h: float, lift: float, speed_tol: float, position_tol: float,
                 min_s: float, period_s: float, s_max: float = 2000.0) -> None:
        """v_max [m/s], a_h [m/s^2], lift [m]: the configured profile; speed_tol [m/s], position_tol [m],
        min_s [s]: [interlock] encoder_*; period_s [s] control period; s_max [m] upper end of the
        Position signal. Not RT-safe."""
        # v_peak = min(v_max, sqrt(a_h * lift)): the speed a trapezoid of this lift reaches
        v_peak = min(float(v_max), math.sqrt(float(a_h) * float(lift)))
        self.v_limit = v_peak + float(speed_tol)
        self.v_rest = float(speed_tol)
        self.s_tol = float(position_tol)
        self.s_max = float(s_max)
        self.min_cycles = max(1, int(round(float(min_s) / float(period_s))))
        self.residual = 0.0
        self.restart()

    @classmethod
    def from_config(cls, cfg, period_s: float) -> "EncoderCheck":
        pr, il = cfg["profile"], cfg["interlock"]
        return cls(pr["v_max"], pr["a_h"], pr["lift"], il["encoder_speed_tol"], il["encoder_position_tol"],
                   il["encoder_min_s"], period_s)

    def restart(self) -> None:
        """Forget the history: the next check anchors the integral at the measured position. RT-safe."""
        self.s_int = math.nan
        self.sdot_prev = 0.0
        self.phase_prev = -1
        self._n_speed = self._n_pos = 0

    def check(self, s: float, sdot: float, phase: int, dt: float) -> Reason:
        """Verdict on one fresh encoder sample: s [m], sdot [m/s], phase (HoistingPhase), dt [s] since the
        previous check. Returns R_ENCODER_SPEED, R_ENCODER_POSITION or R_NONE. RT-safe."""
        a = abs(sdot)
        at_rest = phase == _IDLE or phase == _STOPPED
        bad_speed = a > self.v_limit or (at_rest and a > self.v_rest)
        # an implausible speed is not integrated: the last plausible one is held in its place
        sd = sdot if a <= self.v_limit else self.sdot_prev
        if self.s_int != self.s_int or (phase == _IDLE and self.phase_prev != _IDLE):
            self.s_int = s   # anchor: check start, or a new trip at the loading station
        else:
            # s_int(k) = s_int(k-1) + (sdot(k) + sdot(k-1)) / 2 * dt
            self.s_int += 0.5 * (sd + self.sdot_prev) * dt
        self.sdot_prev = sd
        self.phase_prev = phase
        r = s - self.s_int
        self.residual = r
        bad_pos = abs(r) > self.s_tol or s < -self.s_tol or s > self.s_max
        self._n_speed = self._n_speed + 1 if bad_speed else 0
        self._n_pos = self._n_pos + 1 if bad_pos else 0
        if self._n_speed >= self.min_cycles:
            return R_ENCODER_SPEED
        if self._n_pos >= self.min_cycles:
            return R_ENCODER_POSITION
        return R_NONE
