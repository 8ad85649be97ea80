"""The observer's model (docs/method.md §5.1): the Galerkin model at the current rope length with the
damper forces and the unknown disturbances as random-walk states, its measurement matrix, noise
intensities and initial covariance.

Observer state (n_o = 2n + 6, n = 2N + 1): x = [chi, chi_dot, d1, d2, db1, db2, Fm1, Fm2]
    chi_ddot = M^-1 (q0 + Bm Fm + Bd_d d + Bd_db db - C chi_dot - K chi)   (d, db: head-sheave
    displacement and lower-end force disturbances; Fm: the damper forces; all random walks)
Measurements (load-cell and displacement sensors):
    z = [T1 - T1s, T2 - T2s, xm1, xm2] = H x + v,
    T_i - T_is = kp_i (y - phi1 . q_i) + db_i + Fm_i,  xm_i = y - phi1 . q_i.
"""
from __future__ import annotations

import numba
import numpy as np

from plant_sim.model.galerkin import P_EA1, P_KP1, P_MS, P_RHO


@numba.njit(cache=True)
def model_matrices(l, v, vdot, gm, A, Bu):
    """Continuous-time A (n_o, n_o) and input matrix Bu (n_o, 1) for u = [1] (the known prescribed-motion
    load q0) at rope length l, rate v and acceleration vdot; `gm` a GalerkinModel. RT-safe (fills the
    given arrays)."""
    pp, G, H, K0, P, R, phi1 = gm.pp, gm.G, gm.H, gm.K0, gm.P, gm.R, gm.phi1
    N = phi1.shape[0]
    n = 2 * N + 1
    no = 2 * n + 6
    for i in range(no):
        for j in range(no):
            A[i, j] = 0.0
        for j in range(Bu.shape[1]):
            Bu[i, j] = 0.0
    rho = pp[P_RHO]
    ms = pp[P_MS]
    minv = 2.0 / (rho * l)
    a1 = rho * (vdot - 2.0 * v * v / l)
    a2 = rho * v * v / l
    c = 2.0 * rho * v
    for i in range(n):
        A[i, n + i] = 1.0
    for i in range(2):
        off = i * N
        EAl = pp[P_EA1 + i] / l
        kp = pp[P_KP1 + i]
        for s in range(N):
            row = n + off + s
            for r in range(N):
                # - C chi_dot - K chi (rope block)
                A[row, n + off + r] -= minv * c * G[s, r]
                A[row, off + r] -= minv * (a1 * G[s, r] + a2 * H[s, r] + kp * phi1[s] * phi1[r])
            A[row, off + s] -= minv * EAl * K0[s]
            A[row, 2 * N] += minv * kp * phi1[s]
            # disturbance inputs: head-sheave displacement d_i (static part of Bd) and lower-end force db_i
            A[row, 2 * n + i] += minv * (a1 * P[s] + EAl * phi1[s])
            A[row, 2 * n + 2 + i] += minv * phi1[s]
            # damper force state (acts on the rope end) and the known prescribed-motion load
            A[row, 2 * n + 4 + i] += minv * phi1[s]
            Bu[row, 0] = minv * (-rho * l * vdot * R[s])
        # conveyance row: ms y'' = -ms vdot - sum kp (y - phi1 q) - Fm1 - Fm2
        for r in range(N):
            A[n + 2 * N, off + r] += kp * phi1[r] / ms
        A[n + 2 * N, 2 * N] -= kp / ms
        A[n + 2 * N, 2 * n + 4 + i] -= 1.0 / ms
    Bu[n + 2 * N, 0] = -vdot



@numba.njit(cache=True)
def measurement_matrix(pp, phi1, Hm):
    """H (4, n_o) of z = [T1 - T1s, T2 - T2s, xm1, xm2]. RT-safe."""
    N = phi1.shape[0]
    n = 2 * N + 1
    for i in range(4):
        for j in range(Hm.shape[1]):
            Hm[i, j] = 0.0
    for i in range(2):
        kp = pp[P_KP1 + i]
        for r in range(N):
            Hm[i, i * N + r] = -kp * phi1[r]
            Hm[2 + i, i * N + r] = -phi1[r]
        Hm[i, 2 * N] = kp
        Hm[2 + i, 2 * N] = 1.0
        Hm[i, 2 * n + 2 + i] = 1.0
        Hm[i, 2 * n + 4 + i] = 1.0


def noise_matrices(N: int, pp: np.ndarray, sigma_T: float, sigma_x: float, q_acc: float, q_d: float,
                   q_db: float, q_F: float = 1e10) -> tuple[np.ndarray, np.ndarray]:
    """Continuous-white-noise intensities (diagonal Qc, per second; multiply by the period) and R.
    sigma_T [N] load-cell noise std, sigma_x [m] displacement-sensor noise std, q_acc [m^2/s^3]
    modal-acceleration intensity, q_d [m^2/s], q_db and q_F [N^2/s] random-walk intensities of the
    head-sheave displacement, lower-end force and damper-force states. Not RT-safe."""
    n = 2 * N + 1
    no = 2 * n + 6
    Qc = np.zeros((no, no))
    for i in range(n, 2 * n):
        Qc[i, i] = q_acc
    Qc[2 * n, 2 * n] = Qc[2 * n + 1, 2 * n + 1] = q_d
    Qc[2 * n + 2, 2 * n + 2] = Qc[2 * n + 3, 2 * n + 3] = q_db
    Qc[2 * n + 4, 2 * n + 4] = Qc[2 * n + 5, 2 * n + 5] = q_F
    Rm = np.diag([sigma_T ** 2, sigma_T ** 2, sigma_x ** 2, sigma_x ** 2])
    return Qc, Rm


def initial_covariance(N: int, moving: bool = False) -> np.ndarray:
    """Initial covariance. At rest (start-up, a new trip): the quasi-static state known to ~1 cm / 1 cm/s,
    head-sheave displacements to 10 cm, disturbances and forces unknown. ``moving`` (a restart during a
    trip, e.g. after a FAULT was acknowledged): the rope state is a transient and the head-sheave
    displacements carry the length-mismatch creep (metres), so modal states ~1 m / 1 m/s and head-sheave
    displacements ~10 m; with the rest prior the innovations of such a restart are hundreds of standard
    deviations and the NIS check faults again at once (measured: 2917 NIS faults in one cycle). Not
    RT-safe."""
    n = 2 * N + 1
    if moving:
        return np.diag(np.concatenate([np.full(n, 1.0), np.full(n, 1.0), [1e2, 1e2, 1e8, 1e8, 1e8, 1e8]]))
    return np.diag(np.concatenate([np.full(n, 1e-4), np.full(n, 1e-4), [1e-2, 1e-2, 1e8, 1e8, 1e8, 1e8]]))
