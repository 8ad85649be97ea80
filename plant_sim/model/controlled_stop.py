"""The winder's controlled stop on a trip signal: a jerk-limited deceleration to rest.

A hoist drive that receives a trip signal does not apply its full stopping deceleration at once: it
ramps the acceleration from its present value a0 to -a_p at the drive's jerk limit j, holds -a_p, and
ramps back to 0 as the speed reaches zero (an S-curve). With a0 the acceleration at the stop's onset,
v0 > 0 the speed, a_s the configured stopping deceleration:

    ramp-in   a(tau) = a0 - j tau,          0 <= tau < T1,  T1 = (a0 + a_p) / j
    hold      a = -a_p,                     duration Tc >= 0
    ramp-out  a(tau) = -a_p + j tau,        duration T3 = a_p / j

The speed lost over the three is v0 = -(a0^2 - a_p^2) / (2 j) + a_p Tc + a_p^2 / (2 j); with Tc = 0 this
gives the largest peak a stop of that speed needs, a_p* = sqrt(j v0 + a0^2 / 2), so
a_p = min(a_s, a_p*) and Tc = (v0 + a0^2 / (2 j) - a_p^2 / j) / a_p. An infinite jerk is the step stop
(sdot = v0 - a_s tau).

The stop lives in slots appended to the packed profile (``HoistingProfile.with_stop_array``):
[t_stop, s_stop, sdot_stop, a_p, a0, j, t_rest] at indices P_T_STOP .. P_T_REST.

The guide-roller contact (plant_sim/model/disturbances.py) responds linearly to the change of the
conveyance's acceleration: to a step Delta with Delta h(tau), h(tau) = exp(-tau/tau_g) sin(omega_g tau);
to a ramp of Delta over T with (Delta / T) (H(tau) - H(tau - T)), H(x) = int_0^x h(u) du (``ramp_ring_down``).
"""
from __future__ import annotations

import numba
import numpy as np

#: Slots of the controlled stop after the trip's 8 (profile.P_L0 .. P_L_START)
P_T_STOP, P_S_STOP, P_SD_STOP, P_A_STOP, P_SDD_STOP, P_J_STOP, P_T_REST = range(8, 15)
#: A profile with no stop yet: t_stop = +inf (step stop by default: j = +inf)
NO_STOP = (np.inf, 0.0, 0.0, 1.0, 0.0, np.inf, np.inf)


def plan_stop(prof: np.ndarray, t_stop: float, s0: float, v0: float, a0: float, a_s: float, j: float) -> bool:
    """Write the stop's slots for a stop at trip time t_stop [s] from distance s0 [m], speed v0 [m/s] > 0
    and acceleration a0 [m/s^2], at stopping deceleration a_s [m/s^2] > 0 and jerk limit j [m/s^3] > 0
    (+inf: step). Returns False (nothing written) when the present deceleration already stops the trip at
    least as fast: a0 < 0 and the S-curve's peak would not exceed -a0. RT-safe (no allocation)."""
    if np.isinf(j):
        a_p, t_rest = a_s, t_stop + v0 / a_s
    else:
        # a_p = min(a_s, sqrt(j v0 + a0^2 / 2)): the S-curve's peak deceleration
        a_p = min(a_s, np.sqrt(j * v0 + 0.5 * a0 * a0))
        if a_p <= -a0:
            return False
        # Tc = (v0 + a0^2 / (2 j) - a_p^2 / j) / a_p, clipped against rounding at a_p = a_p*
        Tc = max(0.0, (v0 + 0.5 * a0 * a0 / j - a_p * a_p / j) / a_p)
        t_rest = t_stop + (a0 + a_p) / j + Tc + a_p / j
    prof[P_S_STOP], prof[P_SD_STOP], prof[P_A_STOP] = s0, v0, a_p
    prof[P_SDD_STOP], prof[P_J_STOP], prof[P_T_REST] = a0, j, t_rest
    prof[P_T_STOP] = t_stop
    return True


@numba.njit(cache=True)
def _cubic(s, v, a, j, tau):
    # s + v tau + a tau^2 / 2 + j tau^3 / 6 and its rates: constant jerk j over tau
    return (s + v * tau + 0.5 * a * tau * tau + j * tau * tau * tau / 6.0,
            v + a * tau + 0.5 * j * tau * tau, a + j * tau)


@numba.njit(cache=True)
def stop_state(tau, prof):
    """(s [m], sdot [m/s], sddot [m/s^2]) tau >= 0 seconds into the stop whose slots prof holds. RT-safe."""
    s0, v0, a_p = prof[P_S_STOP], prof[P_SD_STOP], prof[P_A_STOP]
    a0, j = prof[P_SDD_STOP], prof[P_J_STOP]
    if np.isinf(j):
        # step stop: sdot = v0 - a_p tau until rest
        t_rest = v0 / a_p
        if tau < t_rest:
            return s0 + v0 * tau - 0.5 * a_p * tau * tau, v0 - a_p * tau, -a_p
        return s0 + 0.5 * v0 * t_rest, 0.0, 0.0
    T1 = (a0 + a_p) / j
    if tau < T1:
        return _cubic(s0, v0, a0, -j, tau)
    s1, v1, _ = _cubic(s0, v0, a0, -j, T1)
    Tc = max(0.0, (v1 - 0.5 * a_p * a_p / j) / a_p)
    tau -= T1
    if tau < Tc:
        return _cubic(s1, v1, -a_p, 0.0, tau)
    s2, v2, _ = _cubic(s1, v1, -a_p, 0.0, Tc)
    T3 = a_p / j
    tau -= Tc
    if tau < T3:
        return _cubic(s2, v2, -a_p, j, tau)
    s3, _, _ = _cubic(s2, v2, -a_p, j, T3)
    return s3, 0.0, 0.0


@numba.njit(cache=True)
def ring_down_integral(x, omega_g, tau_g):
    """H(x) = int_0^x exp(-u/tau_g) sin(omega_g u) du (0 for x <= 0). RT-safe."""
    if x <= 0.0:
        return 0.0
    # H(x) = (omega_g - exp(-x/tau_g) (omega_g cos(omega_g x) + sin(omega_g x) / tau_g)) / (omega_g^2 + 1/tau_g^2)
    r = 1.0 / tau_g
    return (omega_g - np.exp(-x * r) * (omega_g * np.cos(omega_g * x) + r * np.sin(omega_g * x))) / (
        omega_g * omega_g + r * r)


@numba.njit(cache=True)
def ramp_ring_down(tau, T, omega_g, tau_g):
    """Guide-contact response, per unit of acceleration change, tau [s] after the start of a ramp that
    lasts T [s] > 0: (H(tau) - H(tau - T)) / T. RT-safe."""
    return (ring_down_integral(tau, omega_g, tau_g) - ring_down_integral(tau - T, omega_g, tau_g)) / T
