"""Oracle: the drivers' lag bank as it was driven from Python (its arrays separate, one compiled
``bank_update`` call per period, every candidate advanced by plant_sim/model/driver.py ``driver_step``), the
implementation controller/law/driver_lag.py packs into the service's state arena, calls from the service's
update kernel and advances with the held-command exponential of each candidate computed once."""
from __future__ import annotations

import numba
import numpy as np

from controller.law.driver_lag import N_AXIS, N_DELAY
from plant_sim.model.driver import driver_step


@numba.njit(cache=True)
def python_bank_update(hist, uhist, pos, err, taus, rmaxs, delays, cur, last, drv, u1, u2, I1, I2, period, lam, ratio,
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
            hist[i, j, p1] = driver_step(hist[i, j, p], u, period, taus[i, j], rmaxs[i, j], Imax)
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
                hist[i, j, q2] = driver_step(hist[i, j, q], uhist[i, q], period, taus[i, j], rmaxs[i, j], Imax)
                q = q2
            if err[i, j] < err[i, best]:
                best = j
        c = cur[i]
        if best != c and err[i, best] < ratio * err[i, c]:
            cur[i] = best
            drv[i] = taus[i, best]
            drv[2 + i] = rmaxs[i, best]
    pos[0] = p1




class PythonDriverLagBank:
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

    def restart(self, I1: float, I2: float) -> None:
        """Candidates from the measured currents, errors forgotten, the model in use kept. RT-safe."""
        self.hist[0] = I1
        self.hist[1] = I2
        self.uhist[0] = I1
        self.uhist[1] = I2
        self.err[:] = 0.0

    def reset_model(self) -> None:
        """Back to the nominal model with the errors forgotten (after an acknowledged FAULT: a driver that
        did not follow its commands made the slowest candidate look best). RT-safe."""
        self.drv[:4] = self.nominal
        self.cur[:] = 0
        self.err[:] = 0.0

    def update(self, u1: float, u2: float, I1: float, I2: float) -> None:
        """One period: u_i the commands the drivers held over it [A], I_i the measured currents [A]. RT-safe."""
        python_bank_update(self.hist, self.uhist, self.pos, self.err, self.taus, self.rmaxs, self.delays, self.cur,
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
