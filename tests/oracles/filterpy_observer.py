"""The observer the straightforward way, the oracle of the compiled one: filterpy's KalmanFilter
(predict + update, Joseph-form covariance) on the same model rebuilt every step, discretised exactly
(scipy's matrix exponential of the augmented system) or with the same RK4 transition written as dense
numpy products (`discretize_reference`). No precomputation, no compiled filter code.
"""
from __future__ import annotations

import numpy as np

from plant_sim.model.galerkin import P_T1S

from controller.law.bundles import GalerkinModel
from controller.law.observer import KalmanObserver, model_matrices


def discretize_reference(A: np.ndarray, Bu: np.ndarray, dt: float, nsub: int) -> tuple[np.ndarray, np.ndarray]:
    """The RK4 transition of `controller.law.kalman.transition` over the interval dt [s], in dense numpy
    products (no structure exploited): Ts = sum_{k<=4} (A s)^k / k!, s = dt / nsub, Phi = Ts^nsub,
    Gam = sum_{k<nsub} Ts^k Gs with Gs = s (I + As/2 + (As)^2/6 + (As)^3/24) Bu."""
    no = A.shape[0]
    s = dt / nsub
    As = A * s
    eye = np.eye(no)
    S = eye + (As / 2.0) @ (eye + (As / 3.0) @ (eye + As / 4.0))
    Ts = eye + As @ S
    Gs = s * (S @ Bu)
    Phi, Gam = Ts, Gs
    for _ in range(nsub - 1):
        Phi, Gam = Ts @ Phi, Ts @ Gam + Gs
    return Phi, Gam


class FilterpyObserver:
    """filterpy's KalmanFilter on the observer's model, with the noise, measurement matrix and initial
    covariance of `KalmanObserver` (same arguments)."""

    def __init__(self, plant, h: float, sigma_T: float, sigma_x: float, q_acc: float = 1e-3, q_d: float = 1e-4,
                 q_db: float = 1e6, exact: bool = True, nsub: int = 2, q_F: float = 1e10) -> None:
        from filterpy.kalman import KalmanFilter

        ref = KalmanObserver(plant, h, sigma_T, sigma_x, q_acc, q_d, q_db, nsub, q_F)
        self._ref = ref
        self.exact = exact
        b = plant.basis
        self._gm = GalerkinModel(plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1)
        self.kf = KalmanFilter(dim_x=ref.no, dim_z=4, dim_u=1)
        self.kf.x = ref.x.copy()
        self.kf.P = ref.P.copy()
        self.kf.Q = ref.Q.copy()
        self.kf.R = ref.R.copy()
        self.kf.H = ref.H.copy()
        self.u = np.ones(1)

    def step(self, T1, T2, xm1, xm2, l, v, vdot) -> float:
        """Predict over one period, update; returns NIS."""
        from scipy.linalg import expm

        r = self._ref
        pp = r.plant.pp
        model_matrices(l, v, vdot, self._gm, r.A, r.Bu)
        if self.exact:
            # exact zero-order-hold discretisation via the augmented matrix exponential
            no, m = r.A.shape[0], r.Bu.shape[1]
            Maug = np.zeros((no + m, no + m))
            Maug[:no, :no] = r.A * r.h
            Maug[:no, no:] = r.Bu * r.h
            E = expm(Maug)
            F, B = E[:no, :no], E[:no, no:]
        else:
            F, B = discretize_reference(r.A, r.Bu, r.h, r.nsub)
        self.kf.F = F
        self.kf.B = B
        self.kf.predict(u=self.u)
        z = np.array([T1 - pp[P_T1S], T2 - pp[P_T1S + 1], xm1, xm2])
        self.kf.update(z)
        y = self.kf.y
        return float(y @ np.linalg.solve(self.kf.S, y))

    @property
    def X(self):
        return self.kf.x[: 2 * self._ref.n]
