"""The value checks of controller/safety/health.py compiled: ``HealthMonitor.check_inputs``,
``set_prediction`` and ``check_model`` on the monitor's state vectors (layout below: a float64 vector of
thresholds and signal history, an int64 vector of counters with the overrun window's ring at its end), with
the encoder check (controller/safety/encoder.py) and the replay check (controller/safety/replay.py) called
on their own vectors. ``HealthMonitor``'s methods call these kernels; the service's update kernel
(controller/service/update_kernel.py) calls the same ones on the monitor's place in its state arena. Written
to give the verdicts of the Python checks they replaced (tests/oracles/python_health.py,
tests/test_update_kernel_oracles.py). RT-safe: every kernel here.
"""
from __future__ import annotations

import math

import numba

from io_adapters.states import HoistingPhase, Reason

from controller.safety.encoder import encoder_check, encoder_restart
from controller.safety.replay import replay_kernel

_ACCEL, _CONST, _DECEL = int(HoistingPhase.ACCELERATION), int(HoistingPhase.CONSTANT), int(HoistingPhase.DECELERATION)
(_NONE, _CONFIG_INTEGRITY, _INPUT_NAN, _INPUT_RANGE, _INPUT_STUCK, _INPUT_REPLAY, _DRIVER_TRACKING, _OVERRUN_BURST,
 _OBSERVER_NIS) = (int(r) for r in (Reason.NONE, Reason.CONFIG_INTEGRITY, Reason.INPUT_NAN, Reason.INPUT_RANGE,
                                    Reason.INPUT_STUCK, Reason.INPUT_REPLAY, Reason.DRIVER_TRACKING,
                                    Reason.OVERRUN_BURST, Reason.OBSERVER_NIS))

# the float vector: thresholds, the last value of T1, T2, xm1, xm2, the stored current prediction, the NIS
HM_T_MAX, HM_I_LO, HM_I_HI, HM_CURRENT_TOL, HM_NIS_MAX, HM_NIS_ALPHA, HM_PERIOD, HM_NIS_F = range(8)
HM_LAST = 8      # 4 values
HM_IP_PREV = 12  # 2 values
HM_F_SIZE = 14
# the int vector: thresholds and flags, per signal the stuck-at-rest flag and the repeat count, the tracking
# counts, the overrun window (n, position, total) and its ring of n counts from HM_RING on
HM_STUCK_CYCLES, HM_TRACKING_CYCLES, HM_OVERRUN_LIMIT, HM_OVERRUNS_SEEN, HM_CONFIG_OK = range(5)
HM_AT_REST = 5   # 4 flags
HM_SAME = 9      # 4 counts
HM_TRACK = 13    # 2 counts
HM_OV_N, HM_OV_I, HM_OV_TOTAL = 15, 16, 17
HM_RING = 18


@numba.njit(cache=True)
def _window_add(I, k):
    """WindowCounter.add on the overrun window: the sum of the last n per-period counts. RT-safe."""
    i = I[HM_OV_I]
    I[HM_OV_TOTAL] += k - I[HM_RING + i]
    I[HM_RING + i] = k
    I[HM_OV_I] = i + 1 if i + 1 < I[HM_OV_N] else 0
    return I[HM_OV_TOTAL]


@numba.njit(cache=True)
def health_reset(F, I, Fe, Ie):
    """``HealthMonitor.reset`` without the replay history (``ReplayCheck.clear``): the signal history, the
    tracking counts, the NIS filter and the encoder's integral forgotten. RT-safe."""
    for i in range(4):
        F[HM_LAST + i] = math.nan
        I[HM_SAME + i] = 0
    I[HM_TRACK] = 0
    I[HM_TRACK + 1] = 0
    F[HM_IP_PREV] = math.nan
    F[HM_IP_PREV + 1] = math.nan
    F[HM_NIS_F] = 0.0
    encoder_restart(Fe, Ie)


@numba.njit(cache=True)
def check_inputs(F, I, Fe, Ie, Ir, Fr, nch, size, T1, T2, xm1, xm2, I1, I2, s, sdot, phase, fresh, overruns_total,
                 periods):
    """``HealthMonitor.check_inputs`` on the state vectors (Fe, Ie the encoder's; Ir, Fr, nch, size the
    replay check's): the reason code. RT-safe."""
    d = overruns_total - I[HM_OVERRUNS_SEEN]
    I[HM_OVERRUNS_SEEN] = overruns_total
    # an empty window that gets a zero stays empty: its ring (all zeros) need not turn
    if d > 0:
        w = _window_add(I, d)
    elif I[HM_OV_TOTAL] != 0:
        w = _window_add(I, 0)
    else:
        w = 0
    burst = w >= I[HM_OVERRUN_LIMIT]
    # the encoder's integral follows every sample, whatever else this period is judged for
    if math.isfinite(s + sdot):
        enc = encoder_check(Fe, Ie, s, sdot, phase, periods * F[HM_PERIOD])
    else:
        enc = _NONE
        encoder_restart(Fe, Ie)
    if I[HM_CONFIG_OK] == 0:
        return _CONFIG_INTEGRITY
    if not math.isfinite(T1 + T2 + xm1 + xm2 + I1 + I2 + s + sdot):
        return _INPUT_NAN
    t_max, i_lo, i_hi = F[HM_T_MAX], F[HM_I_LO], F[HM_I_HI]
    if (T1 < 0.0 or T1 > t_max or T2 < 0.0 or T2 > t_max or I1 < i_lo or I1 > i_hi
            or I2 < i_lo or I2 > i_hi):
        return _INPUT_RANGE
    moving = phase == _ACCEL or phase == _CONST or phase == _DECEL
    stuck = False
    for i in range(4):
        v = T1 if i == 0 else (T2 if i == 1 else (xm1 if i == 2 else xm2))
        # no new sample (a late frame): neither a repeat nor a change; staleness judges the gap
        if (fresh >> i) & 1:
            if (moving or I[HM_AT_REST + i] != 0) and v == F[HM_LAST + i]:
                I[HM_SAME + i] += 1
                if I[HM_SAME + i] >= I[HM_STUCK_CYCLES] - 1:
                    stuck = True
            else:
                I[HM_SAME + i] = 0
            F[HM_LAST + i] = v
    if stuck:
        return _INPUT_STUCK
    Fr[nch] = T1
    Fr[nch + 1] = T2
    if replay_kernel(Ir, Fr, nch, size) >= 0:
        return _INPUT_REPLAY
    if enc != _NONE:
        return enc
    tol = F[HM_CURRENT_TOL]
    p1, p2 = F[HM_IP_PREV], F[HM_IP_PREV + 1]
    # a new driver-status sample is judged against the prediction; between samples (10 ms cycle) a
    # tracking error persists in time but a held sample is not judged again
    if fresh & 0b010000:
        I[HM_TRACK] = I[HM_TRACK] + 1 if (p1 == p1 and abs(I1 - p1) > tol) else 0
    elif I[HM_TRACK] > 0:
        I[HM_TRACK] += 1
    if fresh & 0b100000:
        I[HM_TRACK + 1] = I[HM_TRACK + 1] + 1 if (p2 == p2 and abs(I2 - p2) > tol) else 0
    elif I[HM_TRACK + 1] > 0:
        I[HM_TRACK + 1] += 1
    if I[HM_TRACK] >= I[HM_TRACKING_CYCLES] or I[HM_TRACK + 1] >= I[HM_TRACKING_CYCLES]:
        return _DRIVER_TRACKING
    return _OVERRUN_BURST if burst else _NONE


@numba.njit(cache=True)
def set_prediction(F, I, ip1, ip2):
    """``HealthMonitor.set_prediction``: the driver currents [A] predicted for this period's command (NaN:
    unknown, the tracking check restarts). RT-safe."""
    F[HM_IP_PREV] = ip1
    F[HM_IP_PREV + 1] = ip2
    if ip1 != ip1:
        I[HM_TRACK] = 0
        I[HM_TRACK + 1] = 0


@numba.njit(cache=True)
def check_model(F, nis, implausible):
    """``HealthMonitor.check_model``: the NIS low-pass above nis_max, held back while the load is
    implausible. RT-safe."""
    if nis == nis:
        F[HM_NIS_F] += (nis - F[HM_NIS_F]) * F[HM_NIS_ALPHA]
    if not F[HM_NIS_F] <= F[HM_NIS_MAX] and not implausible:
        return _OBSERVER_NIS
    return _NONE
