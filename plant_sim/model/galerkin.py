"""Galerkin discretisation of the two variable-length vertical ropes + suspension + conveyance
(docs/method.md §3, Eq. 12-22). Derivation: docs/model-derivation.md.

Sign convention: x downward from the head-sheave tangent point, xi = x / l(t); u_i(x, t) downward
displacement of rope i about the quasi-static state; v = dl/dt (negative while hoisting up);
y downward conveyance displacement; xm_i = y - u_i(l, t) (spring extension, positive = spring longer);
S_i = kp_i xm_i + Fm_i acts on the rope end downward and on the conveyance upward; an MRD/viscous
force is dissipative when Fm_i * xm_i_dot >= 0. T_i = T_is + S_i + db_i (Eq. 22).

Expansion (Eq. 20): u_i = (1 - xi) d_i(t) + sum_r phi_r(xi) q_ir(t), phi_r = sin((r - 1/2) pi xi).
Generalised coordinates chi = [q1 (N), q2 (N), y]; state X = [chi, chi_dot] (2(2N+1)).

With w = (1 - xi) v / l the material derivative is D/Dt = d/dt|xi + w d/dxi and
D^2u = u_tt + 2 w u_xi,t + (1-xi)(vdot/l - 2 v^2/l^2) u_xi + w^2 u_xixi. Projecting
rho (D^2u + vdot) - EA u_xx = 0 on phi_s with the natural end condition EA u_x(l) = S + db gives, per
rope (integrals over xi in [0, 1]; G_sr = int (1-xi) phi_s phi_r', H_sr = int (1-xi)^2 phi_s phi_r'',
K0_sr = int phi_s' phi_r' = delta_sr (r-1/2)^2 pi^2 / 2, P_s = int (1-xi) phi_s, R_s = int phi_s,
phi1_s = phi_s(1)):

  (rho l / 2) q_s'' + 2 rho v G q'
      + [rho (vdot - 2 v^2/l) G + rho (v^2/l) H + (EA/l) K0] q
  = - rho l vdot R_s - rho l P_s d'' + 2 rho v P_s d' + rho (vdot - 2 v^2/l) P_s d + (EA/l) phi1_s d
    + phi1_s (S + db)
  ms y'' = dy - ms vdot - S_1 - S_2            (hoisting-acceleration inertia enters exactly once here)
"""
from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from plant_sim.model.disturbances import disturbance_state
from plant_sim.model.driver import driver_step
from plant_sim.model.mrd import N_MRD_PARAMS, amplitude_update, f_mrd
from plant_sim.model.profile import profile_state

# damper kinds understood by the kernels
DAMPER_NONE = 0      # uncontrolled: springs only, Fm = 0
DAMPER_VISCOUS = 1   # OPD: Fm_i = c_i * xm_i_dot, c in dpar[0:2]
DAMPER_FORCE = 2     # ideal force actuator: Fm_i = cmd_i held over the step
DAMPER_MRD = 3       # MRD at applied current cmd_i [A] with excitation amplitude V_i (dpar[2:4]), params mrdp
                     # (one model, or [damper 1 | damper 2]: `damper2`)

# packed plant parameters
P_RHO = 0
P_EA1 = 1
P_EA2 = 2
P_KP1 = 3
P_KP2 = 4
P_MS = 5
P_T1S = 6
P_T2S = 7
N_PLANT_PARAMS = 8

# recorded channels
REC_CHANNELS = ("t", "l", "T1", "T2", "eta", "eta_tilde", "dTd", "xm1", "xm2", "xm1_dot", "xm2_dot",
                "Fm1", "Fm2", "I1", "I2", "y")
R_T, R_L, R_T1, R_T2, R_ETA, R_ETAT, R_DTD, R_XM1, R_XM2, R_XMD1, R_XMD2, R_FM1, R_FM2, R_I1, R_I2, R_Y = range(16)
N_REC = len(REC_CHANNELS)


@dataclass(frozen=True)
class ModalBasis:
    """Integrals of the shape functions phi_r(xi) = sin((r-1/2) pi xi) on [0, 1] (dimensionless)."""

    N: int
    G: np.ndarray     # (N, N)  int (1-xi) phi_s phi_r'
    H: np.ndarray     # (N, N)  int (1-xi)^2 phi_s phi_r''
    K0: np.ndarray    # (N,)    int phi_s'^2 (K0 is diagonal)
    P: np.ndarray     # (N,)    int (1-xi) phi_s
    R: np.ndarray     # (N,)    int phi_s
    phi1: np.ndarray  # (N,)    phi_s(1) = (-1)^(s+1)
    beta: np.ndarray  # (N,)    (r - 1/2) pi

    @classmethod
    def build(cls, N: int, n_quad: int = 256) -> "ModalBasis":
        """Integrals by Gauss-Legendre quadrature (exact to rounding for these smooth integrands).
        Not RT-safe."""
        if not (isinstance(N, (int, np.integer)) and 1 <= N <= 64):
            raise ValueError(f"model.N = {N!r}: must be an integer in [1, 64]")
        xg, wg = np.polynomial.legendre.leggauss(n_quad)
        xi = 0.5 * (xg + 1.0)
        w = 0.5 * wg
        beta = (np.arange(1, N + 1) - 0.5) * np.pi
        phi = np.sin(np.outer(beta, xi))                      # (N, nq)
        dphi = beta[:, None] * np.cos(np.outer(beta, xi))
        ddphi = -(beta ** 2)[:, None] * phi
        G = (phi * ((1.0 - xi) * w)) @ dphi.T
        H = (phi * ((1.0 - xi) ** 2 * w)) @ ddphi.T
        K0 = np.sum(dphi ** 2 * w, axis=1)
        P = phi @ ((1.0 - xi) * w)
        R = phi @ w
        phi1 = np.sin(beta)
        return cls(N=int(N), G=G, H=H, K0=K0, P=P, R=R, phi1=phi1, beta=beta)


@dataclass(frozen=True)
class RopeSystem:
    """Physical parameters of the two-rope system (SI). EA, kp are per rope (2,)."""

    rho: float
    EA: tuple
    kp: tuple
    ms: float
    T1s: float
    T2s: float

    def as_array(self) -> np.ndarray:
        p = np.zeros(N_PLANT_PARAMS)
        p[P_RHO] = self.rho
        p[P_EA1], p[P_EA2] = self.EA
        p[P_KP1], p[P_KP2] = self.kp
        p[P_MS] = self.ms
        p[P_T1S] = self.T1s
        p[P_T2S] = self.T2s
        return p


def model_matrices(basis: ModalBasis, rope: RopeSystem, l: float, v: float, vdot: float):
    """Matrices of Eq. 21, M chi'' + C chi' + K chi = q0 + Bm Fm + Bd d, at length l [m], v = dl/dt
    [m/s], vdot [m/s^2]. d = [d1, d2, d1', d2', d1'', d2'', db1, db2, dy] (m, m/s, m/s^2, N).
    Returns M, C, K (n, n), q0 (n,), Bm (n, 2), Bd (n, 9), n = 2N + 1. Not RT-safe (allocates)."""
    N = basis.N
    n = 2 * N + 1
    rho = rope.rho
    M = np.zeros((n, n))
    C = np.zeros((n, n))
    K = np.zeros((n, n))
    q0 = np.zeros(n)
    Bm = np.zeros((n, 2))
    Bd = np.zeros((n, 9))
    phi1 = basis.phi1
    for i in range(2):
        sl = slice(i * N, (i + 1) * N)
        EA = rope.EA[i]
        kp = rope.kp[i]
        M[sl, sl] = 0.5 * rho * l * np.eye(N)
        C[sl, sl] = 2.0 * rho * v * basis.G
        K[sl, sl] = (rho * (vdot - 2.0 * v * v / l) * basis.G + rho * v * v / l * basis.H
                     + EA / l * np.diag(basis.K0) + kp * np.outer(phi1, phi1))
        K[sl, n - 1] = -kp * phi1
        K[n - 1, sl] = -kp * phi1
        q0[sl] = -rho * l * vdot * basis.R
        Bm[sl, i] = phi1
        Bd[sl, i] = rho * (vdot - 2.0 * v * v / l) * basis.P + EA / l * phi1
        Bd[sl, 2 + i] = 2.0 * rho * v * basis.P
        Bd[sl, 4 + i] = -rho * l * basis.P
        Bd[sl, 6 + i] = phi1
    M[n - 1, n - 1] = rope.ms
    K[n - 1, n - 1] = rope.kp[0] + rope.kp[1]
    q0[n - 1] = -rope.ms * vdot
    Bm[n - 1, :] = -1.0
    Bd[n - 1, 8] = 1.0
    return M, C, K, q0, Bm, Bd


def tension_jacobian(basis: ModalBasis, rope: RopeSystem) -> np.ndarray:
    """J_T = dT/dchi (2, n): T_i = T_is + kp_i (y - phi1 . q_i) + Fm_i + db_i. Not RT-safe."""
    N = basis.N
    J = np.zeros((2, 2 * N + 1))
    for i in range(2):
        J[i, i * N:(i + 1) * N] = -rope.kp[i] * basis.phi1
        J[i, 2 * N] = rope.kp[i]
    return J


@numba.njit(cache=True)
def rope_ends(X, phi1):
    """Lower-end displacements and velocities of both ropes, u_i(l) = phi1 . q_i and its rate
    (the lifting term vanishes at xi = 1). Returns (ue1, ue2, ued1, ued2) [m, m/s]. RT-safe."""
    N = phi1.shape[0]
    n = 2 * N + 1
    ue1 = 0.0
    ue2 = 0.0
    ued1 = 0.0
    ued2 = 0.0
    for r in range(N):
        ue1 += phi1[r] * X[r]
        ue2 += phi1[r] * X[N + r]
        ued1 += phi1[r] * X[n + r]
        ued2 += phi1[r] * X[n + N + r]
    return ue1, ue2, ued1, ued2


@numba.njit(cache=True)
def _damper_forces(kind, xm1, xm2, xmd1, xmd2, cmd, dpar, mrdp):
    if kind == DAMPER_VISCOUS:
        return dpar[0] * xmd1, dpar[1] * xmd2
    if kind == DAMPER_FORCE:
        return cmd[0], cmd[1]
    if kind == DAMPER_MRD:
        return f_mrd(xm1, xmd1, cmd[0], dpar[2], mrdp), f_mrd(xm2, xmd2, cmd[1], dpar[3], damper2(mrdp))
    return 0.0, 0.0


@numba.njit(cache=True)
def damper2(mrdp):
    """Damper 2's SEHTFM parameters: the second block of a per-damper vector [damper 1 | damper 2]
    (engine.Plant.mrdp), or `mrdp` itself when it holds one model for both. RT-safe (a view)."""
    if mrdp.shape[0] >= 2 * N_MRD_PARAMS:
        return mrdp[N_MRD_PARAMS:2 * N_MRD_PARAMS]
    return mrdp[:N_MRD_PARAMS]


@numba.njit(cache=True)
def rhs(t, X, Xdot, pp, G, H, K0, P, R, phi1, prof, dp, kind, cmd, dpar, mrdp, dist):
    """Xdot = f(t, X) of the reduced model. RT-safe (no allocation; dist is a (9,) scratch array)."""
    N = phi1.shape[0]
    n = 2 * N + 1
    s, sd, sdd, l, v, vdot = profile_state(t, prof)
    disturbance_state(t, s, sd, sdd, prof, dp, dist)
    rho = pp[P_RHO]
    ms = pp[P_MS]
    y = X[2 * N]
    yd = X[n + 2 * N]
    # relative deformation of each suspension unit (Eq. 14-15)
    ue1, ue2, ued1, ued2 = rope_ends(X, phi1)
    xm1 = y - ue1
    xm2 = y - ue2
    Fm1, Fm2 = _damper_forces(kind, xm1, xm2, yd - ued1, yd - ued2, cmd, dpar, mrdp)
    # S_i = kp_i xm_i + Fm_i (Eq. 16)
    S1 = pp[P_KP1] * xm1 + Fm1
    S2 = pp[P_KP2] * xm2 + Fm2
    a1 = rho * (vdot - 2.0 * v * v / l)
    a2 = rho * v * v / l
    c = 2.0 * rho * v
    minv = 2.0 / (rho * l)
    for i in range(2):
        off = i * N
        EAl = pp[P_EA1 + i] / l
        Sb = (S1 if i == 0 else S2) + dist[6 + i]
        d = dist[i]
        dd = dist[2 + i]
        ddd = dist[4 + i]
        for sidx in range(N):
            f = (-rho * l * vdot * R[sidx] - rho * l * P[sidx] * ddd + c * P[sidx] * dd
                 + a1 * P[sidx] * d + EAl * phi1[sidx] * d + phi1[sidx] * Sb)
            for r in range(N):
                f -= c * G[sidx, r] * X[n + off + r] + (a1 * G[sidx, r] + a2 * H[sidx, r]) * X[off + r]
            f -= EAl * K0[sidx] * X[off + sidx]
            Xdot[off + sidx] = X[n + off + sidx]
            Xdot[n + off + sidx] = minv * f
    Xdot[2 * N] = yd
    # ms y'' = dy - ms vdot - S1 - S2 (Eq. 18 with the prescribed-motion inertia)
    Xdot[n + 2 * N] = (dist[8] - ms * vdot - S1 - S2) / ms


@numba.njit(cache=True)
def rk4_step(t, X, dt, pp, G, H, K0, P, R, phi1, prof, dp, kind, cmd, dpar, mrdp, work):
    """One classical RK4 step in place with the command held (zero-order hold). RT-safe.
    work: (6, len(X)) scratch + a (9,) row at work[5, :9] for disturbances."""
    m = X.shape[0]
    k1 = work[0]
    k2 = work[1]
    k3 = work[2]
    k4 = work[3]
    Xs = work[4]
    dist = work[5]
    rhs(t, X, k1, pp, G, H, K0, P, R, phi1, prof, dp, kind, cmd, dpar, mrdp, dist)
    for j in range(m):
        Xs[j] = X[j] + 0.5 * dt * k1[j]
    rhs(t + 0.5 * dt, Xs, k2, pp, G, H, K0, P, R, phi1, prof, dp, kind, cmd, dpar, mrdp, dist)
    for j in range(m):
        Xs[j] = X[j] + 0.5 * dt * k2[j]
    rhs(t + 0.5 * dt, Xs, k3, pp, G, H, K0, P, R, phi1, prof, dp, kind, cmd, dpar, mrdp, dist)
    for j in range(m):
        Xs[j] = X[j] + dt * k3[j]
    rhs(t + dt, Xs, k4, pp, G, H, K0, P, R, phi1, prof, dp, kind, cmd, dpar, mrdp, dist)
    for j in range(m):
        X[j] += dt / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])


@numba.njit(cache=True)
def measure(t, X, pp, phi1, prof, dp, kind, cmd, dpar, mrdp, dist, rec):
    """Fill one record row (REC_CHANNELS) from the state at time t. RT-safe."""
    N = phi1.shape[0]
    n = 2 * N + 1
    s, sd, sdd, l, v, vdot = profile_state(t, prof)
    disturbance_state(t, s, sd, sdd, prof, dp, dist)
    ue1, ue2, ued1, ued2 = rope_ends(X, phi1)
    y = X[2 * N]
    yd = X[n + 2 * N]
    xm1 = y - ue1
    xm2 = y - ue2
    xmd1 = yd - ued1
    xmd2 = yd - ued2
    Fm1, Fm2 = _damper_forces(kind, xm1, xm2, xmd1, xmd2, cmd, dpar, mrdp)
    # Eq. 22: T_i = T_is + S_i + db_i
    T1d = pp[P_KP1] * xm1 + Fm1 + dist[6]
    T2d = pp[P_KP2] * xm2 + Fm2 + dist[7]
    T1 = pp[P_T1S] + T1d
    T2 = pp[P_T2S] + T2d
    eta = (T1 - T2) / (T1 + T2)
    eta_s = (pp[P_T1S] - pp[P_T2S]) / (pp[P_T1S] + pp[P_T2S])
    rec[R_T] = t
    rec[R_L] = l
    rec[R_T1] = T1
    rec[R_T2] = T2
    rec[R_ETA] = eta
    rec[R_ETAT] = eta - eta_s
    rec[R_DTD] = T1d - T2d
    rec[R_XM1] = xm1
    rec[R_XM2] = xm2
    rec[R_XMD1] = xmd1
    rec[R_XMD2] = xmd2
    rec[R_FM1] = Fm1
    rec[R_FM2] = Fm2
    rec[R_I1] = cmd[0] if kind == DAMPER_MRD else 0.0
    rec[R_I2] = cmd[1] if kind == DAMPER_MRD else 0.0
    rec[R_Y] = y


@numba.njit(cache=True)
def run_passive(X, t0, dt, nsteps, record_every, pp, G, H, K0, P, R, phi1, prof, dp, kind, dpar, mrdp, out):
    """Integrate nsteps fixed RK4 steps for the passive strategies (UC, OPD) entirely in compiled code.
    Records a row every record_every steps (including the initial state) into out
    (shape (nsteps // record_every + 1, N_REC)). X is advanced in place. RT-safe."""
    m = X.shape[0]
    work = np.zeros((6, max(m, 9)))
    cmd = np.zeros(2)
    dist = np.zeros(9)
    k = 0
    measure(t0, X, pp, phi1, prof, dp, kind, cmd, dpar, mrdp, dist, out[0])
    for step in range(1, nsteps + 1):
        t = t0 + (step - 1) * dt
        rk4_step(t, X, dt, pp, G, H, K0, P, R, phi1, prof, dp, kind, cmd, dpar, mrdp, work)
        if step % record_every == 0:
            k += 1
            measure(t0 + step * dt, X, pp, phi1, prof, dp, kind, cmd, dpar, mrdp, dist, out[k])
    return k + 1


@numba.njit(cache=True)
def run_replay(X, t0, dt, nsteps, record_every, pp, G, H, K0, P, R, phi1, prof, dp, mrdp, F_hist, out):
    """Open-loop replay of a damper-force history: F_hist[k] (2,) [N] acts as an ideal force pair over
    step k (zero-order hold). Records like run_passive. RT-safe."""
    m = X.shape[0]
    work = np.zeros((6, max(m, 9)))
    cmd = np.zeros(2)
    dist = np.zeros(9)
    dpar = np.zeros(4)
    k = 0
    cmd[0] = F_hist[0, 0]
    cmd[1] = F_hist[0, 1]
    measure(t0, X, pp, phi1, prof, dp, DAMPER_FORCE, cmd, dpar, mrdp, dist, out[0])
    for step in range(1, nsteps + 1):
        cmd[0] = F_hist[step - 1, 0]
        cmd[1] = F_hist[step - 1, 1]
        rk4_step(t0 + (step - 1) * dt, X, dt, pp, G, H, K0, P, R, phi1, prof, dp, DAMPER_FORCE, cmd, dpar, mrdp, work)
        if step % record_every == 0:
            k += 1
            if step < nsteps:
                cmd[0] = F_hist[step, 0]
                cmd[1] = F_hist[step, 1]
            measure(t0 + step * dt, X, pp, phi1, prof, dp, DAMPER_FORCE, cmd, dpar, mrdp, dist, out[k])
    return k + 1


@numba.njit(cache=True)
def advance_mrd(X, step0, n, dt, pp, G, H, K0, P, R, phi1, prof, dp, mrdp, applied, cmd, dpar, tau1, tau2, r1max, r2max,
                Imax, work, dist, sample):
    """n RK4 steps of the MRD plant from step index step0 with current commands `cmd` held: the drivers
    follow Eq. 34 exactly, the excitation-amplitude estimates (dpar[2:4]) are updated at every step and
    `sample` holds the measurement row of the final state. RT-safe (one compiled call per period)."""
    for k in range(n):
        t = (step0 + k) * dt
        rk4_step(t, X, dt, pp, G, H, K0, P, R, phi1, prof, dp, DAMPER_MRD, applied, dpar, mrdp, work)
        applied[0] = driver_step(applied[0], cmd[0], dt, tau1, r1max, Imax)
        applied[1] = driver_step(applied[1], cmd[1], dt, tau2, r2max, Imax)
        measure((step0 + k + 1) * dt, X, pp, phi1, prof, dp, DAMPER_MRD, applied, dpar, mrdp, dist, sample)
        dpar[2] = amplitude_update(dpar[2], sample[R_XMD1], dt, mrdp)
        dpar[3] = amplitude_update(dpar[3], sample[R_XMD2], dt, mrdp)
