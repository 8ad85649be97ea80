"""Trapezoidal hoisting profile (docs/method.md §6) and the vertical rope length l(t).

Sign convention (docs/method.md §3, fixed by this project): x runs downward from the head-sheave tangent point;
s(t) >= 0 is the distance travelled along the trip and direction d = +1 hoists up (the vertical rope
shortens from l0 to l0 - lift), d = -1 lowers (it lengthens from l0 - lift to l0). l0 is always the
longest vertical length (conveyance at the bottom of the shaft). The vertical length is

    l(t) = l_start - d s(t),      l_start = l0 (d = +1),  l0 - lift (d = -1)

and the transport velocity of rope material along +x is v(t) = dl/dt = -d sdot(t) (negative while
hoisting up, positive while lowering), vdot = dv/dt = -d sddot. Hoisting up, vdot = -a_h during
acceleration (0 <= t < t1) and +a_h during deceleration; lowering, the signs swap.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from plant_sim.model.controlled_stop import (NO_STOP, P_A_STOP, P_J_STOP, P_S_STOP, P_SD_STOP,  # noqa: F401
                                             P_SDD_STOP, P_T_REST, P_T_STOP, plan_stop, stop_state)

STAGE_ACCELERATION = 0
STAGE_CONSTANT = 1
STAGE_DECELERATION = 2
STAGE_NAMES = ("acceleration", "constant", "deceleration")

#: Trip directions: +1 hoists up (rope shortens), -1 lowers (rope lengthens).
DIRECTION_UP = 1
DIRECTION_DOWN = -1
DIRECTION_TEXT = {"up": DIRECTION_UP, "down": DIRECTION_DOWN}

#: Layout of HoistingProfile.as_array(), the packed profile the compiled kernels take.
P_L0, P_A_H, P_V_MAX, P_T1, P_T2, P_TF, P_DIRECTION, P_L_START = range(8)
#: The controlled stop's slots appended by HoistingProfile.with_stop_array() (set_stop) are
#: controlled_stop.P_T_STOP .. P_T_REST, imported above and used from here.


def direction_from_text(text: str) -> int:
    """"up" -> +1, "down" -> -1 (config field profile.direction, --direction flags). Not RT-safe."""
    try:
        return DIRECTION_TEXT[text]
    except (KeyError, TypeError):
        raise ValueError(f"direction = {text!r}: allowed values are 'up' (hoisting, rope shortens) "
                         f"and 'down' (lowering, rope lengthens)") from None


def direction_to_text(direction: int) -> str:
    """+1 -> "up", -1 -> "down" (the "direction" key of JSON outputs). Not RT-safe."""
    for name, d in DIRECTION_TEXT.items():
        if d == direction:
            return name
    raise ValueError(f"direction = {direction!r}: allowed values are +1 (up) and -1 (down)")


@dataclass(frozen=True)
class HoistingProfile:
    """Trapezoidal velocity profile.

    Attributes: l0 [m] longest vertical length (conveyance at the bottom), lift [m] trip distance,
    a_h [m/s^2] acceleration magnitude, v_max [m/s] maximum speed, direction +1 (hoisting up: l runs
    l0 -> l0 - lift) or -1 (lowering: l runs l0 - lift -> l0). Stage times t1 = v_max/a_h,
    t2 = t1 + t_c, tf = t2 + t1 follow from keeping the lift distance (docs/method.md §6) and do not
    depend on the direction.
    """

    l0: float
    lift: float
    a_h: float
    v_max: float
    direction: int = DIRECTION_UP

    def __post_init__(self) -> None:
        if isinstance(self.direction, bool) or self.direction not in (DIRECTION_UP, DIRECTION_DOWN):
            raise ValueError(f"profile.direction = {self.direction!r}: allowed values are +1 (up) and -1 (down)")
        for name in ("l0", "lift", "a_h", "v_max"):
            value = getattr(self, name)
            if not np.isfinite(value) or value <= 0.0:
                raise ValueError(f"profile.{name} = {value!r}: must be finite and > 0")
        if self.lift >= self.l0:
            raise ValueError(
                f"profile.lift = {self.lift} m must be < l0 = {self.l0} m (the vertical rope cannot vanish)")
        if self.v_max * self.v_max / self.a_h > self.lift:
            raise ValueError(
                f"profile: v_max = {self.v_max} m/s cannot be reached with a_h = {self.a_h} m/s^2 within "
                f"lift = {self.lift} m (needs v_max^2/a_h <= lift, i.e. v_max <= {np.sqrt(self.lift * self.a_h):.4g} m/s)")

    @classmethod
    def from_stage_times(cls, l0: float, a_h: float, t_acc: float, t_const: float) -> "HoistingProfile":
        """Profile from stage durations (the paper's 20 / 44 / 20 s at 0.65 m/s^2)."""
        v_max = a_h * t_acc
        return cls(l0=l0, lift=v_max * t_acc + v_max * t_const, a_h=a_h, v_max=v_max)

    def with_v_max(self, v_max: float) -> "HoistingProfile":
        """Same lift distance, acceleration and direction, other maximum speed (stage durations follow)."""
        return HoistingProfile(self.l0, self.lift, self.a_h, v_max, self.direction)

    def with_acceleration(self, a_h: float) -> "HoistingProfile":
        """Same lift distance, maximum speed and direction, other acceleration (stage durations follow)."""
        return HoistingProfile(self.l0, self.lift, a_h, self.v_max, self.direction)

    def with_direction(self, direction: int) -> "HoistingProfile":
        """Same shaft and speeds, trip in the other (or the same) direction: +1 up, -1 down."""
        return HoistingProfile(self.l0, self.lift, self.a_h, self.v_max, direction)

    @property
    def t1(self) -> float:
        """End of the acceleration stage [s]."""
        return self.v_max / self.a_h

    @property
    def t2(self) -> float:
        """End of the constant-speed stage [s]."""
        return self.t1 + (self.lift - self.v_max * self.t1) / self.v_max

    @property
    def tf(self) -> float:
        """End of the cycle [s]."""
        return self.t2 + self.t1

    @property
    def l_min(self) -> float:
        """Shortest vertical rope length, conveyance at the top [m] (end of a hoisting trip, start of a lowering trip)."""
        return self.l0 - self.lift

    @property
    def l_start(self) -> float:
        """Vertical rope length at the start of the trip [m]: l0 hoisting up, l0 - lift lowering."""
        return self.l0 if self.direction == DIRECTION_UP else self.l_min

    @property
    def l_end(self) -> float:
        """Vertical rope length at the end of the trip [m]: l0 - lift hoisting up, l0 lowering."""
        return self.l_min if self.direction == DIRECTION_UP else self.l0

    @property
    def direction_text(self) -> str:
        """"up" or "down"."""
        return direction_to_text(self.direction)

    def as_array(self) -> np.ndarray:
        """Packed parameters for the numba kernels, float64 shape (8,):
        [l0, a_h, v_max, t1, t2, tf, direction, l_start] (indices P_L0 .. P_L_START)."""
        return np.array([self.l0, self.a_h, self.v_max, self.t1, self.t2, self.tf,
                         float(self.direction), self.l_start])

    def with_stop_array(self) -> np.ndarray:
        """Packed parameters with room for a controlled stop (``set_stop``): as_array() followed by
        [t_stop, s_stop, sdot_stop, a_p, a0, jerk, t_rest] (indices P_T_STOP .. P_T_REST,
        plant_sim/model/controlled_stop.py), no stop yet (t_stop = +inf)."""
        return np.concatenate([self.as_array(), NO_STOP])

    def evaluate(self, t):
        """s, sdot, sddot, l, v, vdot at time(s) t (numpy, not RT-safe for arrays). Units m, m/s, m/s^2."""
        t = np.asarray(t, dtype=float)
        out = np.vectorize(lambda tt: profile_state(tt, self.as_array()), otypes=[float] * 6)(t)
        return out

    def stage(self, t):
        """Stage index (0 acceleration, 1 constant, 2 deceleration) at time(s) t."""
        t = np.asarray(t, dtype=float)
        return np.where(t < self.t1, STAGE_ACCELERATION, np.where(t < self.t2, STAGE_CONSTANT, STAGE_DECELERATION))


def set_stop(prof: np.ndarray, t_stop: float, a_stop: float, jerk: float = np.inf) -> None:
    """Replace the rest of the profile from t_stop by a controlled stop at deceleration a_stop [m/s^2]
    (what the PLC does on a trip signal), its acceleration changed at most at ``jerk`` [m/s^3] (+inf: a
    step; plant_sim/model/controlled_stop.py): prof from ``HoistingProfile.with_stop_array``. A profile
    already decelerating at least as hard (its own deceleration stage) is kept. The stage-switch times
    move with the stop (t2 = t_stop, and t1 too during the acceleration; tf = the time of rest), so the
    disturbances keyed to the switches (plant_sim/model/disturbances.py, the guide-roller ring-down)
    happen at the stop's switches: for a step stop with the jump amplitude of a_h (exact for a_stop =
    a_h), for a jerk-limited stop as the response to the stop's own ramps. RT-safe (no allocation)."""
    if prof[P_T_STOP] < np.inf:
        return   # already stopping
    s, sd, sdd, _, _, _ = profile_state(t_stop, prof)
    if sd <= 0.0 or (sdd < 0.0 and prof[P_A_H] >= a_stop):
        return
    if not plan_stop(prof, t_stop, s, sd, sdd, a_stop, jerk):
        return
    if sdd >= 0.0:   # accelerating or at constant speed (below t_stop the profile reads the same)
        if sdd > 0.0:
            prof[P_T1] = t_stop
        prof[P_T2] = t_stop
    prof[P_TF] = prof[P_T_REST]


def plc_stop(prof: np.ndarray, t_stop: float, stop_decel: float, stop_jerk: float) -> None:
    """The PLC's controlled stop on a trip signal at trip time t_stop [s]: ``set_stop`` at stop_decel
    [m/s^2], never gentler than the trip's own deceleration a_h (a stop in the deceleration stage must not
    overrun it), ramped at stop_jerk [m/s^3] (profile.stop_decel, profile.stop_jerk). RT-safe."""
    set_stop(prof, t_stop, max(stop_decel, prof[P_A_H]), stop_jerk)


@numba.njit(cache=True)
def profile_state(t, prof):
    """Closed-form profile at time t. RT-safe.

    prof = [l0, a_h, v_max, t1, t2, tf, direction, l_start] (HoistingProfile.as_array()) or, with room
    for a controlled stop (``HoistingProfile.with_stop_array``, ``set_stop``), [..., t_stop, s_stop,
    sdot_stop, a_p, a0, jerk, t_rest]: from t_stop the controlled stop to rest. Returns (s, sdot, sddot, l, v,
    vdot): distance travelled along the trip [m] and its rates (s >= 0, sdot >= 0), vertical length
    l = l_start - direction s [m], v = dl/dt [m/s], vdot [m/s^2]. Outside [0, tf] the conveyance is at rest.
    """
    a_h = prof[1]
    v_max = prof[2]
    t1 = prof[3]
    t2 = prof[4]
    tf = prof[5]
    d = prof[6]
    l_start = prof[7]
    if prof.shape[0] > P_T_STOP and t >= prof[P_T_STOP]:
        # controlled stop from (s_stop, sdot_stop, sddot_stop): plant_sim/model/controlled_stop.py
        s, sd, sdd = stop_state(t - prof[P_T_STOP], prof)
    elif t <= 0.0:
        s, sd, sdd = 0.0, 0.0, 0.0
    elif t < t1:
        s, sd, sdd = 0.5 * a_h * t * t, a_h * t, a_h
    elif t < t2:
        s, sd, sdd = 0.5 * a_h * t1 * t1 + v_max * (t - t1), v_max, 0.0
    elif t < tf:
        tau = t - t2
        s = 0.5 * a_h * t1 * t1 + v_max * (t2 - t1) + v_max * tau - 0.5 * a_h * tau * tau
        sd = v_max - a_h * tau
        sdd = -a_h
    else:
        s, sd, sdd = 0.5 * a_h * t1 * t1 + v_max * (t2 - t1) + 0.5 * v_max * t1, 0.0, 0.0
    # l = l_start - d s, v = dl/dt = -d sdot, vdot = -d sddot (docs/method.md §3 sign convention)
    return s, sd, sdd, l_start - d * s, -d * sd, -d * sdd
