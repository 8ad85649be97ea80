"""The drivers' lag, estimated online from set-point against measured current (docs/interlocks.md
"Degraded modes"), so that control keeps going with a driver that tracks slowly but consistently.

A bank of candidate driver models per driver -- time constant tau_m and slew limit r_m on an N_AXIS x N_AXIS
grid from the nominal (actuator.tau_i, r_imax) to the bounded degradation (tau x F, r / F, F =
service.driver_lag_max_factor), each paired with a measurement latency d on 0 .. N_DELAY - 1 control
periods -- each runs the driver model of docs/method.md §4.5 (Eq. 34, exact held command,
plant_sim/model/driver.py ``driver_step``) on the commands the drivers were really given::

    I_j(k+1) = driver_step(I_j(k), Ic(k), T, tau_j, r_j, Imax)                      (Eq. 34)

The measured current I_m of a driver status frame (10 ms) was sampled before it arrived: the frame's
transport and the two processes' phases put it d periods in the past. At every new measurement each
candidate's prediction error *at its latency* is accumulated with forgetting, and the candidate restarts
from the measurement at that instant, re-advanced over the d commands since (a one-frame-ahead
prediction error, so no candidate drifts)::

    E_j <- lambda E_j + (I_m - I_j(k - d_j))^2,      I_j(k - d_j) <- I_m

Without the latency a status frame that arrives 3 ms late looks like a slower driver: the bank then
picked tau 80 ms / 5 A/s for a nominal driver and the tracking check latched ``driver_tracking`` (a
constant 3 ms delay of the status frames in the simulated-clock rig; the real-time two-process cycles'
late-trip FAULTs). The model in use (tau, r; the latency is the transport's, not the driver's) switches to
the candidate with the least E when that is below ``switch_ratio`` times the present one's (hysteresis:
with steady commands all candidates predict the same and none wins). A driver slower than the slowest
candidate is not followed: its tracking error then grows and the tracking check latches
``driver_tracking`` FAULT (the bounded degradation). RT-safe ``update`` (one compiled call for both
drivers, no allocation); not RT-safe to build. The bank's arrays (``_state``) can be moved into the
service's state arena (controller/safety/arena.py): its update kernel then calls ``bank_update``,
``bank_restart`` and ``bank_reset_model`` on their views there.
"""
from __future__ import annotations

import math

import numba
import numpy as np

#: candidates per axis: tau from nominal to F x nominal, r from nominal to nominal / F (geometric: 1, 2, 4
#: for F = 4)
N_AXIS = 3
#: measurement latencies 0 .. N_DELAY - 1 control periods (0 - 10 ms at 500 Hz: one status cycle)
N_DELAY = 6


@numba.njit(cache=True)
def held_exponentials(period, taus):
    """em1[i, j] = expm1(-period / tau_ij): the exponential of ``_held_step`` for each candidate. Not RT-safe
    (allocates; start-up)."""
    em1 = np.empty_like(taus)
    for i in range(taus.shape[0]):
        for j in range(taus.shape[1]):
            em1[i, j] = math.expm1(-period / taus[i, j])
    return em1


@numba.njit(cache=True, inline="always")
def _held_step(I, Ic, dt, tau, rmax, Imax, em1):
    """plant_sim/model/driver.py ``driver_step`` (Eq. 34, exact held-command step) over the bank's one step
    dt = the control period, with em1 = expm1(-dt / tau) of the candidate computed once
    (``held_exponentials``) instead of at every step: the same operations on the same values, so the same
    bits (tests/test_update_kernel_oracles.py holds the bank to the one built on ``driver_step``). RT-safe."""
    if not (Ic == Ic):  # NaN command -> fail-passive 0 A
        u = 0.0
    elif Ic < 0.0:
        u = 0.0
    elif Ic > Imax:
        u = Imax
    else:
        u = Ic
    e = u - I
    b = rmax * tau
    ae = abs(e)
    if ae > b:
        s = 1.0 if e > 0.0 else -1.0
        t1 = (ae - b) / rmax  # duration of the rate-limited ramp
        if dt <= t1:
            I_next = I + s * rmax * dt
        else:
            # the ramp ends on the boundary |u - I| = b, then the exponential approach
            I_next = u - s * b * math.exp(-(dt - t1) / tau)
    else:
        # I + e (1 - exp(-dt/tau)), written with expm1
        I_next = I - e * em1
    # the exact flow never leaves the segment between I and u; remove ulp-level rounding excursions
    lo = I if I < u else u
    hi = u if I < u else I
    if I_next < lo:
        I_next = lo
    elif I_next > hi:
        I_next = hi
    return I_next


@numba.njit(cache=True)
def bank_update(hist, uhist, pos, err, taus, rmaxs, em1s, delays, cur, last, drv, u1, u2, I1, I2, period, lam, ratio,
                excite):
    """One period for both drivers (row i = driver i). hist[i, j, q]: candidate j's predicted current at ring
    slot q (slot pos[0] is now), uhist[i, q]: the command held from slot q to the next. Advance every
    candidate with the command held (u1, u2 [A]); on a new measurement (I_i differs from ``last[i]``)
    accumulate the squared prediction errors at each candidate's latency (forgetting lam), restart the
    candidates from it there and re-advance them to now, and switch ``cur[i]`` to the least error when that
    is below ratio times the present one's, writing its tau and slew limit into drv = [tau1, tau2, r1max,
    r2max, Imax]. Errors are accumulated only while the driver is excited, |u - I_m| > excite [A]: with the
    current settled at its command every candidate predicts the same up to the measurement noise (clipped
    at 0 A near 0 A), which would otherwise favour the slowest. RT-safe."""
    K = hist.shape[1]
    H = hist.shape[2]
    Imax = drv[4]
    p = pos[0]
    p1 = p + 1 if p + 1 < H else 0
    for i in range(2):
        u = u1 if i == 0 else u2
        Im = I1 if i == 0 else I2
        uhist[i, p] = u
        for j in range(K):
            # Eq. 34, exact held-command step of candidate j
            hist[i, j, p1] = _held_step(hist[i, j, p], u, period, taus[i, j], rmaxs[i, j], Imax, em1s[i, j])
        new = Im != last[i]
        last[i] = Im
        if not new:
            continue
        excited = abs(u - Im) > excite
        best = 0
        for j in range(K):
            d = delays[j]
            q = p1 - d
            if q < 0:
                q += H
            if excited:
                e = Im - hist[i, j, q]
                err[i, j] = lam * err[i, j] + e * e
            # restart at the measurement's instant, then the d commands since
            hist[i, j, q] = Im
            for _ in range(d):
                q2 = q + 1 if q + 1 < H else 0
                hist[i, j, q2] = _held_step(hist[i, j, q], uhist[i, q], period, taus[i, j], rmaxs[i, j], Imax,
                                            em1s[i, j])
                q = q2
            if err[i, j] < err[i, best]:
                best = j
        c = cur[i]
        if best != c and err[i, best] < ratio * err[i, c]:
            cur[i] = best
            drv[i] = taus[i, best]
            drv[2 + i] = rmaxs[i, best]
    pos[0] = p1


@numba.njit(cache=True)
def bank_restart(hist, uhist, err, I1, I2):
    """``DriverLagBank.restart``: every candidate of driver i from its measured current, errors forgotten.
    RT-safe."""
    hist[0, :, :] = I1
    hist[1, :, :] = I2
    uhist[0, :] = I1
    uhist[1, :] = I2
    err[:, :] = 0.0


@numba.njit(cache=True)
def bank_reset_model(drv, nominal, cur, err):
    """``DriverLagBank.reset_model``: the nominal driver model in drv, the candidates in use 0, errors
    forgotten. RT-safe."""
    drv[:4] = nominal
    cur[:] = 0
    err[:, :] = 0.0


# the bank's float parameters (``params``)
LAG_PERIOD, LAG_LAMBDA, LAG_RATIO, LAG_EXCITE = range(4)


class DriverLagBank:
    """The candidate banks of both drivers and the model in use, written into ``drv`` = [tau1, tau2,
    r1max, r2max, Imax] (the fused step's driver parameters, controller/law/step.py) in place."""

    def __init__(self, drv: np.ndarray, period: float, max_factor: float, memory_s: float = 1.0,
                 frame_s: float = 0.01, switch_ratio: float = 0.7, excite_A: float = 0.05) -> None:
        if not max_factor >= 1.0:
            raise ValueError(f"service.driver_lag_max_factor = {max_factor!r}: must be >= 1")
        self.drv = drv
        self.nominal = drv[:4].copy()
        self.params = np.zeros(4)   # [period, lam, switch_ratio, excite]
        self.period = float(period)
        f = np.geomspace(1.0, max_factor, N_AXIS) if max_factor > 1.0 else np.ones(1)
        ft, fr = np.meshgrid(f, f, indexing="ij")
        ft, fr = ft.ravel(), fr.ravel()
        # candidate j = model m x latency d: j = m N_DELAY + d (j = 0: the nominal model, no latency)
        self.n_models = ft.size
        K = self.n_models * N_DELAY
        self.taus = np.empty((2, K))
        self.rmaxs = np.empty_like(self.taus)
        for i in range(2):
            self.taus[i] = np.repeat(drv[i] * ft, N_DELAY)
            self.rmaxs[i] = np.repeat(drv[2 + i] / fr, N_DELAY)
        self.em1s = held_exponentials(self.period, self.taus)
        self.delays = np.tile(np.arange(N_DELAY, dtype=np.int64), self.n_models)
        self.hist = np.zeros((2, K, N_DELAY + 1))
        self.uhist = np.zeros((2, N_DELAY + 1))
        self.pos = np.zeros(1, dtype=np.int64)
        self.err = np.zeros((2, K))
        # forgetting per measurement: errors older than memory_s weigh less than 1/e
        self.lam = float(np.exp(-frame_s / memory_s))
        self.switch_ratio = float(switch_ratio)
        self.excite = float(excite_A)   # 10 x the 5 mA current-measurement noise
        self.cur = np.zeros(2, dtype=np.int64)   # candidate in use (0 = nominal, no latency)
        self._last = np.full(2, np.nan)          # last measured currents (a change = a new status frame)
        self.restart(0.0, 0.0)

    period = property(lambda self: float(self.params[LAG_PERIOD]),
                      lambda self, v: self.params.__setitem__(LAG_PERIOD, v), doc="[s] control period")
    lam = property(lambda self: float(self.params[LAG_LAMBDA]),
                   lambda self, v: self.params.__setitem__(LAG_LAMBDA, v), doc="forgetting per measurement")
    switch_ratio = property(lambda self: float(self.params[LAG_RATIO]),
                            lambda self, v: self.params.__setitem__(LAG_RATIO, v), doc="switching hysteresis")
    excite = property(lambda self: float(self.params[LAG_EXCITE]),
                      lambda self, v: self.params.__setitem__(LAG_EXCITE, v), doc="[A] excitation threshold")

    def _state(self):
        """The arrays in the order the update kernel slices them (controller/safety/arena.py)."""
        return (self.hist, self.uhist, self.err, self.taus, self.rmaxs, self.em1s, self._last, self.nominal,
                self.params, self.pos, self.delays, self.cur)

    def _bind(self, views) -> None:
        (self.hist, self.uhist, self.err, self.taus, self.rmaxs, self.em1s, self._last, self.nominal,
         self.params, self.pos, self.delays, self.cur) = views

    def restart(self, I1: float, I2: float) -> None:
        """Candidates from the measured currents, errors forgotten, the model in use kept. RT-safe."""
        bank_restart(self.hist, self.uhist, self.err, I1, I2)

    def reset_model(self) -> None:
        """Back to the nominal model with the errors forgotten (after an acknowledged FAULT: a driver that
        did not follow its commands made the slowest candidate look best). RT-safe."""
        bank_reset_model(self.drv, self.nominal, self.cur, self.err)

    def update(self, u1: float, u2: float, I1: float, I2: float) -> None:
        """One period: u_i the commands the drivers held over it [A], I_i the measured currents [A]. RT-safe."""
        bank_update(self.hist, self.uhist, self.pos, self.err, self.taus, self.rmaxs, self.em1s, self.delays, self.cur,
                    self._last, self.drv, u1, u2, I1, I2, self.period, self.lam, self.switch_ratio, self.excite)

    def latency_periods(self) -> list:
        """The measurement latency of the candidates in use [control periods] (allocates)."""
        return [int(self.delays[self.cur[0]]), int(self.delays[self.cur[1]])]

    def estimate(self) -> dict:
        """{tau_s: [tau1, tau2], rmax_A_s: [r1, r2], degraded: bool, latency_periods: [d1, d2]} of the models
        in use (allocates)."""
        return {"tau_s": [float(self.drv[0]), float(self.drv[1])], "rmax_A_s": [float(self.drv[2]), float(self.drv[3])],
                "degraded": bool(self.cur[0] // N_DELAY or self.cur[1] // N_DELAY),
                "latency_periods": self.latency_periods()}
