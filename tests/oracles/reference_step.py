"""The service's control step the straightforward way, the oracle (tests) and the baseline
(benchmarks/bench_step.py) of `controller.law.step.StepWorkspace`: filterpy's KalmanFilter on the
model rebuilt at the current length and discretised every step — exactly (`exact=True`) or with the
same RK4 transition as dense numpy products (`exact=False`) — then the stroke estimates with numpy, the
amplitude envelopes, the realised damper forces, the control pipeline as plain Python
(`control_period.py_func` by default; its stage functions are compiled, which only favours the
reference) and the driver prediction. No precomputation; the output row has the layout of
`StepWorkspace.out`.
"""
from __future__ import annotations

import numpy as np

from plant_sim.model.driver import driver_step
from plant_sim.model.mrd import amplitude_update, f_mrd

from controller.law.bundles import Dampers, GalerkinModel, Motion, Previous
from controller.law.pipeline import K_I1C, K_I2C, control_period
from controller.law.step import N_STEP_OUT, S_FM1, S_FM2, S_IP1, S_IP2, S_NIS, S_V1, S_V2, S_XM1, S_XM2, S_XMD1, \
    S_XMD2
from tests.oracles.filterpy_observer import FilterpyObserver


class ReferenceStep:
    """Same constructor arguments as StepWorkspace (`law`: a LawParams); `pipeline` replaces the
    plain-Python pipeline (e.g. the compiled `control_period`)."""

    def __init__(self, plant, law, cfg, exact: bool = True, pipeline=None) -> None:
        s, o = cfg["sensors"], cfg["observer"]
        self.plant = plant
        self.cp = law.vector
        self.period_s = 1.0 / cfg["service"]["control_rate_hz"]
        self.obs = FilterpyObserver(plant, self.period_s, s["load_cell_noise_fs"] * s["load_cell_fs"],
                                    s["disp_noise"], o["q_acc"], o["q_d"], o["q_db"], exact=exact,
                                    nsub=int(o["nsub"]), q_F=o["q_F"])
        b = plant.basis
        self.gm = GalerkinModel(plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1)
        a = cfg["actuator"]
        self.drv = (a["tau1"], a["tau2"], a["r1max"], a["r2max"], a["Imax"])
        self.pipeline = control_period.py_func if pipeline is None else pipeline
        self.out = np.zeros(N_STEP_OUT)
        self.out[S_V1] = self.out[S_V2] = plant.mrd.v_floor_mm_s

    @property
    def x(self) -> np.ndarray:
        """Full observer state estimate (view)."""
        return self.obs.kf.x

    @property
    def P(self) -> np.ndarray:
        """Observer covariance (view)."""
        return self.obs.kf.P

    def step(self, T1, T2, xm1, xm2, I1, I2, l, v, vdot) -> np.ndarray:
        """One control step; returns the output row (overwritten next step)."""
        p = self.plant
        b = p.basis
        N = b.N
        n = 2 * N + 1
        out = self.out
        dt = self.period_s
        nis = self.obs.step(T1, T2, xm1, xm2, l, v, vdot)
        x = self.obs.kf.x
        xm1e = x[2 * N] - b.phi1 @ x[:N]
        xm2e = x[2 * N] - b.phi1 @ x[N:2 * N]
        xmd1 = x[n + 2 * N] - b.phi1 @ x[n:n + N]
        xmd2 = x[n + 2 * N] - b.phi1 @ x[n + N:n + 2 * N]
        V1 = amplitude_update(out[S_V1], xmd1, dt, p.mrdp)
        V2 = amplitude_update(out[S_V2], xmd2, dt, p.mrdp)
        F1 = f_mrd(xm1e, xmd1, I1, V1, p.mrdp)
        F2 = f_mrd(xm2e, xmd2, I2, V2, p.mrdp)
        self.pipeline(x[:2 * n], T1, T2, Dampers(xm1e, xm2e, xmd1, xmd2, V1, V2, F1, F2), Motion(l, v, vdot),
                      Previous(F1 + F2, out[K_I1C], out[K_I2C]), self.gm, p.mrdp, self.cp, out)
        d = self.drv
        out[S_IP1] = driver_step(out[S_IP1], out[K_I1C], dt, d[0], d[2], d[4])
        out[S_IP2] = driver_step(out[S_IP2], out[K_I2C], dt, d[1], d[3], d[4])
        out[S_XM1], out[S_XM2], out[S_XMD1], out[S_XMD2] = xm1e, xm2e, xmd1, xmd2
        out[S_FM1], out[S_FM2], out[S_NIS], out[S_V1], out[S_V2] = F1, F2, nis, V1, V2
        return out
