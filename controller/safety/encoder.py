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
The state is a float64 and an int64 vector (controller/safety/arena.py): the service's update kernel runs
``encoder_check`` on them in place; ``EncoderCheck.check`` is the same kernel.
RT-safe: ``check`` and ``restart`` allocate nothing and do not log.
"""
from __future__ import annotations

import math

import numba
import numpy as np

from io_adapters.states import HoistingPhase, Reason

from controller.safety.arena import float_field, int_field, set_vectors

_IDLE, _STOPPED = int(HoistingPhase.IDLE), int(HoistingPhase.STOPPED)
R_NONE, R_ENCODER_SPEED, R_ENCODER_POSITION = Reason.NONE, Reason.ENCODER_SPEED, Reason.ENCODER_POSITION
_NONE, _SPEED, _POSITION = int(R_NONE), int(R_ENCODER_SPEED), int(R_ENCODER_POSITION)
_REASON = {_NONE: R_NONE, _SPEED: R_ENCODER_SPEED, _POSITION: R_ENCODER_POSITION}

# the state vectors: floats, ints
EN_V_LIMIT, EN_V_REST, EN_S_TOL, EN_S_MAX, EN_S_INT, EN_SDOT_PREV, EN_RESIDUAL = range(7)
EN_MIN_CYCLES, EN_PHASE_PREV, EN_N_SPEED, EN_N_POS = range(4)


@numba.njit(cache=True)
def encoder_restart(F, I):
    """``EncoderCheck.restart`` on the state vectors. RT-safe."""
    F[EN_S_INT] = math.nan
    F[EN_SDOT_PREV] = 0.0
    I[EN_PHASE_PREV] = -1
    I[EN_N_SPEED] = 0
    I[EN_N_POS] = 0


@numba.njit(cache=True)
def encoder_check(F, I, s, sdot, phase, dt):
    """``EncoderCheck.check`` on the state vectors: the reason code. RT-safe."""
    a = abs(sdot)
    at_rest = phase == _IDLE or phase == _STOPPED
    v_limit = F[EN_V_LIMIT]
    bad_speed = a > v_limit or (at_rest and a > F[EN_V_REST])
    # an implausible speed is not integrated: the last plausible one is held in its place
    sd = sdot if a <= v_limit else F[EN_SDOT_PREV]
    s_int = F[EN_S_INT]
    if s_int != s_int or (phase == _IDLE and I[EN_PHASE_PREV] != _IDLE):
        s_int = s   # anchor: check start, or a new trip at the loading station
    else:
        # s_int(k) = s_int(k-1) + (sdot(k) + sdot(k-1)) / 2 * dt
        s_int += 0.5 * (sd + F[EN_SDOT_PREV]) * dt
    F[EN_S_INT] = s_int
    F[EN_SDOT_PREV] = sd
    I[EN_PHASE_PREV] = phase
    r = s - s_int
    F[EN_RESIDUAL] = r
    s_tol = F[EN_S_TOL]
    bad_pos = abs(r) > s_tol or s < -s_tol or s > F[EN_S_MAX]
    I[EN_N_SPEED] = I[EN_N_SPEED] + 1 if bad_speed else 0
    I[EN_N_POS] = I[EN_N_POS] + 1 if bad_pos else 0
    if I[EN_N_SPEED] >= I[EN_MIN_CYCLES]:
        return _SPEED
    if I[EN_N_POS] >= I[EN_MIN_CYCLES]:
        return _POSITION
    return _NONE


class EncoderCheck:
    __slots__ = ("_F", "_I", "_Fm", "_Im")

    v_limit = float_field(EN_V_LIMIT)
    v_rest = float_field(EN_V_REST)
    s_tol = float_field(EN_S_TOL)
    s_max = float_field(EN_S_MAX)
    s_int = float_field(EN_S_INT)
    sdot_prev = float_field(EN_SDOT_PREV)
    residual = float_field(EN_RESIDUAL)
    min_cycles = int_field(EN_MIN_CYCLES)
    phase_prev = int_field(EN_PHASE_PREV)
    _n_speed = int_field(EN_N_SPEED)
    _n_pos = int_field(EN_N_POS)

    def __init__(self, v_max: float, a_h: float, lift: float, speed_tol: float, position_tol: float,
                 min_s: float, period_s: float, s_max: float = 2000.0) -> None:
        """v_max [m/s], a_h [m/s^2], lift [m]: the configured profile; speed_tol [m/s], position_tol [m],
        min_s [s]: [interlock] encoder_*; period_s [s] control period; s_max [m] upper end of the
        Position signal. Not RT-safe."""
        set_vectors(self, np.zeros(7), np.zeros(4, dtype=np.int64))
        # v_peak = min(v_max, sqrt(a_h * lift)): the speed a trapezoid of this lift reaches
        v_peak = min(float(v_max), math.sqrt(float(a_h) * float(lift)))
        self.v_limit = v_peak + float(speed_tol)
        self.v_rest = float(speed_tol)
        self.s_tol = float(position_tol)
        self.s_max = float(s_max)
        self.min_cycles = max(1, int(round(float(min_s) / float(period_s))))
        self.residual = 0.0
        self.restart()

    def _state(self):
        return (self._F, self._I)

    def _bind(self, views) -> None:
        set_vectors(self, *views)

    @classmethod
    def from_config(cls, cfg, period_s: float) -> "EncoderCheck":
        pr, il = cfg["profile"], cfg["interlock"]
        return cls(pr["v_max"], pr["a_h"], pr["lift"], il["encoder_speed_tol"], il["encoder_position_tol"],
                   il["encoder_min_s"], period_s)

    def restart(self) -> None:
        """Forget the history: the next check anchors the integral at the measured position. RT-safe."""
        encoder_restart(self._F, self._I)

    def check(self, s: float, sdot: float, phase: int, dt: float) -> Reason:
        """Verdict on one fresh encoder sample: s [m], sdot [m/s], phase (HoistingPhase), dt [s] since the
        previous check. Returns R_ENCODER_SPEED, R_ENCODER_POSITION or R_NONE. RT-safe."""
        return _REASON[encoder_check(self._F, self._I, s, sdot, int(phase), dt)]
