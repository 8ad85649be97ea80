"""State observer (docs/method.md §5.1): a linear time-varying Kalman filter on the Galerkin model at
the current rope length, with the damper forces and the unknown disturbances as random-walk states
(the model: `observer_model`; the filter: `kalman`). l(t), v, vdot come from the drum encoder.

Decision (docs/observer.md): the damper forces are *estimated states*, not known inputs. The MRD force
depends on the stroke rate with a gain of order 1e5-1e6 N s/m at small amplitudes; evaluating it at the
observer's own stroke-rate estimate closes a stiff algebraic loop that made the discretised filter
diverge in closed loop (measured: divergence at l ~ 104 m). Damper forces act on the rope end (+) and the
conveyance (-), the lower-end disturbance only on the rope end, so both are observable.
Discretisation over the control period h: the RK4 transition of the frozen linear system (4th-order
Taylor of exp(A h)) over `nsub` sub-steps. eta comes from the measured tensions; eta_dot from the
estimate (never from differentiating the tension signals).

`KalmanObserver` is the observer on its own (compiled step, RT-safe); `controller.law.step` fuses the
same kernels with the control pipeline.
"""
from __future__ import annotations

import numpy as np

from plant_sim.model.galerkin import P_T1S

from controller.law.bundles import GalerkinModel, KalmanArrays, Motion
from controller.law.kalman import observer_scratch, observer_update
from controller.law.observer_model import (initial_covariance, measurement_matrix, model_matrices,  # noqa: F401
                                           noise_matrices)


class KalmanObserver:
    """Compiled LTV Kalman observer. Construction not RT-safe; `step` RT-safe."""

    def __init__(self, plant, h: float, sigma_T: float, sigma_x: float, q_acc: float = 1e-3, q_d: float = 1e-4,
                 q_db: float = 1e6, nsub: int = 2, q_F: float = 1e10) -> None:
        if not (h > 0 and nsub >= 1):
            raise ValueError(f"observer: period h = {h!r} s must be > 0 and nsub = {nsub!r} >= 1")
        b = plant.basis
        self.plant = plant
        self.N = b.N
        self.n = 2 * b.N + 1
        self.no = 2 * self.n + 6
        self.h = float(h)
        self.nsub = int(nsub)
        Qc, self.R = noise_matrices(b.N, plant.pp, sigma_T, sigma_x, q_acc, q_d, q_db, q_F)
        self.Q = Qc * h
        self.x = np.zeros(self.no)
        self.P = initial_covariance(b.N)
        self.A = np.zeros((self.no, self.no))
        self.Bu = np.zeros((self.no, 1))
        self.Phi = np.zeros((self.no, self.no))
        self.Gam = np.zeros((self.no, 1))
        self.H = np.zeros((4, self.no))
        self.W1 = np.zeros((self.no, self.no))
        self.W2 = np.zeros((self.no, self.no))
        self.Sc = observer_scratch(self.no)
        self.u = np.ones(1)
        self.z = np.zeros(4)
        measurement_matrix(plant.pp, b.phi1, self.H)
        self.nis = 0.0
        self._kf = KalmanArrays(self.x, self.P, self.z, self.u, self.A, self.Bu, self.Phi, self.Gam, self.H, self.Q,
                                self.R, self.W1, self.W2, self.Sc)
        self._gm = GalerkinModel(plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1)

    def step(self, T1: float, T2: float, xm1: float, xm2: float, l: float, v: float, vdot: float) -> float:
        """Predict over one period, update with the new measurements; returns NIS. RT-safe."""
        pp = self.plant.pp
        self.z[0] = T1 - pp[P_T1S]
        self.z[1] = T2 - pp[P_T1S + 1]
        self.z[2] = xm1
        self.z[3] = xm2
        self.nis = observer_update(self._kf, self._gm, Motion(l, v, vdot), self.h, self.nsub)
        return self.nis

    @property
    def Fm(self) -> np.ndarray:
        """Estimated damper forces [N] (view)."""
        return self.x[2 * self.n + 4:]

    @property
    def X(self) -> np.ndarray:
        """Estimated plant state [chi, chi_dot] (view)."""
        return self.x[: 2 * self.n]
