"""The drivers' lag, estimated online from set-point against measured current (docs/interlocks.md
"Degraded modes"), so that control keeps going with a driver that tracks slowly but consistently.

A bank of N_AXIS^2 candidate driver models per driver -- time constant tau_j and slew limit r_j on a grid from
the nominal (actuator.tau_i, r_imax) to the bounded degradation (tau x F, r / F, F =
service.driver_lag_max_factor) -- each runs the driver model of docs/method.md §4.5 (Eq. 34, exact held
command, plant_sim/model/driver.py ``driver_step``) on the commands the drivers were really given::

    I_j(k+1) = driver_step(I_j(k), Ic(k), T, tau_j, r_j, Imax)                      (Eq. 34)

At every new current measurement I_m (the driver status frame, 10 ms) each candidate's prediction error
is accumulated with forgetting and the candidate restarts from the measurement (a one-frame-ahead
prediction error, so no candidate drifts)::

    E_j <- lambda E_j + (I_m - I_j)^2,      I_j <- I_m

The model in use switches to the candidate with the least E when that is below ``switch_ratio`` times
the present one's (hysteresis: with steady commands all candidates predict the same and none wins). A
driver slower than the slowest candidate is not followed: its tracking error then grows and the
tracking check latches ``driver_tracking`` FAULT (the bounded degradation). RT-safe ``update`` (one
compiled call per driver, no allocation); not RT-safe to build.
"""
from __future__ import annotations

import numba
import numpy as np

from plant_sim.model.driver import driver_step

#: candidates per axis: tau from nominal to F x nominal, r from nominal to nominal / F (geometric: 1, 2, 4
#: for F = 4); 9 per driver keep the bank near 1 us a period of compiled work
N_AXIS = 3


@numba.njit(cache=True)
def bank_update(pred, err, taus, rmaxs, cur, last, drv, u1, u2, I1, I2, period, lam, ratio, excite):
    """One period for both drivers (row i = driver i): advance every candidate with the command held
    (u1, u2 [A]); on a new measurement (I_i differs from ``last[i]``) accumulate the squared prediction
    errors (forgetting lam), restart the candidates from it and switch ``cur[i]`` to the least error when
    that is below ratio times the present one's, writing its tau and slew limit into drv = [tau1, tau2,
    r1max, r2max, Imax]. Errors are accumulated only while the driver is excited, |u - I_m| > excite [A]:
    with the current settled at its command every candidate predicts the same up to the measurement noise
    (clipped at 0 A near 0 A), which would otherwise favour the slowest. RT-safe."""
    K = pred.shape[1]
    Imax = drv[4]
    for i in range(2):
        u = u1 if i == 0 else u2
        Im = I1 if i == 0 else I2
        new = Im != last[i]
        last[i] = Im
        best = 0
        for j in range(K):
            # Eq. 34, exact held-command step of candidate j
            pred[i, j] = driver_step(pred[i, j], u, period, taus[i, j], rmaxs[i, j], Imax)
            if new:
                if abs(u - Im) > excite:
                    e = Im - pred[i, j]
                    err[i, j] = lam * err[i, j] + e * e
                pred[i, j] = Im
            if err[i, j] < err[i, best]:
                best = j
        c = cur[i]
        if best != c and err[i, best] < ratio * err[i, c]:
            cur[i] = best
            drv[i] = taus[i, best]
            drv[2 + i] = rmaxs[i, best]


class DriverLagBank:
    """The candidate banks of both drivers and the model in use, written into ``drv`` = [tau1, tau2,
    r1max, r2max, Imax] (the fused step's driver parameters, controller/law/step.py) in place."""

    def __init__(self, drv: np.ndarray, period: float, max_factor: float, memory_s: float = 1.0,
                 frame_s: float = 0.01, switch_ratio: float = 0.7, excite_A: float = 0.05) -> None:
        if not max_factor >= 1.0:
            raise ValueError(f"service.driver_lag_max_factor = {max_factor!r}: must be >= 1")
        self.drv = drv
        self.nominal = drv[:4].copy()
        self.period = float(period)
        f = np.geomspace(1.0, max_factor, N_AXIS) if max_factor > 1.0 else np.ones(1)
        self.taus = np.empty((2, f.size * f.size))
        self.rmaxs = np.empty_like(self.taus)
        for i in range(2):
            ft, fr = np.meshgrid(f, f, indexing="ij")
            self.taus[i] = drv[i] * ft.ravel()
            self.rmaxs[i] = drv[2 + i] / fr.ravel()
        self.pred = np.zeros_like(self.taus)
        self.err = np.zeros_like(self.taus)
        # forgetting per measurement: errors older than memory_s weigh less than 1/e
        self.lam = float(np.exp(-frame_s / memory_s))
        self.switch_ratio = float(switch_ratio)
        self.excite = float(excite_A)   # 10 x the 5 mA current-measurement noise
        self.cur = np.zeros(2, dtype=np.int64)   # candidate in use (0 = nominal)
        self._last = np.full(2, np.nan)          # last measured currents (a change = a new status frame)
        self.restart(0.0, 0.0)

    def restart(self, I1: float, I2: float) -> None:
        """Candidates from the measured currents, errors forgotten, the model in use kept. RT-safe."""
        self.pred[0, :] = I1
        self.pred[1, :] = I2
        self.err[:] = 0.0

    def reset_model(self) -> None:
        """Back to the nominal model with the errors forgotten (after an acknowledged FAULT: a driver that
        did not follow its commands made the slowest candidate look best). RT-safe."""
        self.drv[:4] = self.nominal
        self.cur[:] = 0
        self.err[:] = 0.0

    def update(self, u1: float, u2: float, I1: float, I2: float) -> None:
        """One period: u_i the commands the drivers held over it [A], I_i the measured currents [A]. RT-safe."""
        bank_update(self.pred, self.err, self.taus, self.rmaxs, self.cur, self._last, self.drv, u1, u2, I1, I2,
                    self.period, self.lam, self.switch_ratio, self.excite)

    def estimate(self) -> dict:
        """{tau_s: [tau1, tau2], rmax_A_s: [r1, r2], degraded: bool} of the models in use (allocates)."""
        return {"tau_s": [float(self.drv[0]), float(self.drv[1])], "rmax_A_s": [float(self.drv[2]), float(self.drv[3])],
                "degraded": bool(self.cur[0] or self.cur[1])}
