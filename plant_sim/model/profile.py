"""Trapezoidal hoisting profile (docs/method.md §6) and the vertical rope length l(t).

Sign convention (docs/method.md §3, fixed by this project): x runs downward from the head-sheave tangent point;
the vertical rope length is l(t) = l0 - s(t), where s(t) >= 0 is the distance hoisted up. The transport
velocity of rope material along +x is v(t) = dl/dt = -sdot(t), negative while hoisting up, and
vdot = dv/dt = -sddot. During acceleration (0 <= t < t1) vdot = -a_h; during deceleration vdot = +a_h.
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

STAGE_ACCELERATION = 0
STAGE_CONSTANT = 1
STAGE_DECELERATION = 2
STAGE_NAMES = ("acceleration", "constant", "deceleration")


@dataclass(frozen=True)
class HoistingProfile:
    """Trapezoidal velocity profile.

    Attributes: l0 [m] initial vertical length, lift [m] total hoisted distance, a_h [m/s^2]
    acceleration magnitude, v_max [m/s] maximum speed. Stage times t1 = v_max/a_h, t2 = t1 + t_c,
    tf = t2 + t1 follow from keeping the lift distance (docs/method.md §6).
    """

    l0: float
    lift: float
    a_h: float
    v_max: float

    def __post_init__(self) -> None:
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
        """Same lift distance and acceleration, other maximum speed (stage durations follow)."""
        return HoistingProfile(self.l0, self.lift, self.a_h, v_max)

    def with_acceleration(self, a_h: float) -> "HoistingProfile":
        """Same lift distance and maximum speed, other acceleration (stage durations follow)."""
        return HoistingProfile(self.l0, self.lift, a_h, self.v_max)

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
        """Shortest vertical rope length, at the end of the cycle [m]."""
        return self.l0 - self.lift

    def as_array(self) -> np.ndarray:
        """Packed parameters for the numba kernels: [l0, a_h, v_max, t1, t2, tf]."""
        return np.array([self.l0, self.a_h, self.v_max, self.t1, self.t2, self.tf])

    def with_stop_array(self) -> np.ndarray:
        """Packed parameters with room for a controlled stop (``set_stop``): [l0, a_h, v_max, t1, t2, tf,
        t_stop, s_stop, sdot_stop, a_stop], no stop yet (t_stop = +inf)."""
        return np.concatenate([self.as_array(), [np.inf, 0.0, 0.0, 1.0]])

    def evaluate(self, t):
        """s, sdot, sddot, l, v, vdot at time(s) t (numpy, not RT-safe for arrays). Units m, m/s, m/s^2."""
        t = np.asarray(t, dtype=float)
        out = np.vectorize(lambda tt: profile_state(tt, self.as_array()), otypes=[float] * 6)(t)
        return out

    def stage(self, t):
        """Stage index (0 acceleration, 1 constant, 2 deceleration) at time(s) t."""
        t = np.asarray(t, dtype=float)
        return np.where(t < self.t1, STAGE_ACCELERATION, np.where(t < self.t2, STAGE_CONSTANT, STAGE_DECELERATION))


def set_stop(prof: np.ndarray, t_stop: float, a_stop: float) -> None:
    """Replace the rest of the profile from t_stop by a controlled stop at deceleration a_stop [m/s^2]
    (what the PLC does on a trip signal): prof from ``HoistingProfile.with_stop_array``. A profile already
    decelerating at least as hard (its own deceleration stage) is kept. RT-safe (no allocation)."""
    if prof[6] < np.inf:
        return   # already stopping
    s, sd, sdd, _, _, _ = profile_state(t_stop, prof)
    if sd <= 0.0 or (sdd < 0.0 and prof[1] >= a_stop):
        return
    prof[7], prof[8], prof[9] = s, sd, a_stop
    prof[6] = t_stop


@numba.njit(cache=True)
def profile_state(t, prof):
    """Closed-form profile at time t. RT-safe.

    prof = [l0, a_h, v_max, t1, t2, tf] or, with a controlled stop (``set_stop``), [..., t_stop, s_stop,
    sdot_stop, a_stop]: from t_stop the speed falls at a_stop to rest. Returns (s, sdot, sddot, l, v, vdot): hoisted distance [m] and
    its rates, vertical length l = l0 - s [m], v = dl/dt [m/s], vdot [m/s^2]. Outside [0, tf] the
    conveyance is at rest.
    """
    l0 = prof[0]
    if prof.shape[0] > 6 and t >= prof[6]:
        # controlled stop from (s_stop, sdot_stop) at a_stop: sdot = sdot_stop - a_stop tau until rest
        tau = t - prof[6]
        s0, v0, a_s = prof[7], prof[8], prof[9]
        t_rest = v0 / a_s
        if tau < t_rest:
            s, sd, sdd = s0 + v0 * tau - 0.5 * a_s * tau * tau, v0 - a_s * tau, -a_s
        else:
            s, sd, sdd = s0 + 0.5 * v0 * t_rest, 0.0, 0.0
        return s, sd, sdd, l0 - s, -sd, -sdd
    a_h = prof[1]
    v_max = prof[2]
    t1 = prof[3]
    t2 = prof[4]
    tf = prof[5]
    if t <= 0.0:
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
    # l = l0 - s, v = dl/dt = -sdot, vdot = -sddot (docs/method.md §3 sign convention)
    return s, sd, sdd, l0 - s, -sd, -sdd
