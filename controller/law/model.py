"""Control-oriented model (docs/method.md §5, Eq. 45-51): eta = h(chi), its rate, fT and gT from the Galerkin
model at the current rope length.

Decisions (docs/method.md §10.5-10.6, docs/control-model.md):

* Output and feedthrough. T_i = T_is + kp_i xm_i + Fm_i + db_i contains the damper force itself. The
  regulated output x1 = eta_tilde is computed from the *measured* tensions (feedthrough included: that is
  what the safety rule constrains). Its rate x2 = eta_dot and the second-derivative terms fT, gT use the
  spring path T_i^s = kp_i xm_i, whose derivatives follow from the model (J_T chi_dot, J_T chi_ddot);
  the derivative of the feedthrough (d/dt of Fm and db) is left in the lumped uncertainty Delta_T, as
  the paper's relative-degree-two formulation implies.
* Common-mode force. fT contains the common-mode force Fc = Fm1 + Fm2, which the allocation decides
  only after Fd is chosen; we use the realised common-mode force of the previous step.
* Disturbances are unknown to the controller (d = 0, db = 0 in fT).

With D = T1 + T2, Nd = T1 - T2, eta = Nd / D:
    eta_dot  = (Nd_dot - eta D_dot) / D
    eta_ddot = (Nd_ddot - eta D_ddot) / D - 2 eta_dot D_dot / D          (chi_dot^T h_chichi chi_dot term)
    eta_ddot = fT + gT Fd,     gT = h_chi M^-1 Bm b_Delta                 (Eq. 50-51)
and, since Fm = b_Delta Fd moves only the rope ends (not the conveyance),
    gT = -[(kp1 + kp2) + eta (kp2 - kp1)] (phi1 . phi1) / (rho l D).
(phi1 . phi1 = N: gT grows with the number of modes, because the modal end mass rho l / (2N) shrinks —
the finite-N shadow of the direct feedthrough of a continuous rope; see docs/control-model.md.)
"""
from __future__ import annotations

import numba
import numpy as np

from plant_sim.model.galerkin import P_EA1, P_KP1, P_KP2, P_MS, P_RHO, rope_ends


@numba.njit(cache=True)
def output_terms(X, T1, T2, l, v, vdot, Fc, pp, G, H, K0, R, phi1):
    """eta, eta_dot, fT, gT of the control-oriented model. RT-safe.

    X (2(2N+1),) modal state [chi, chi_dot]; T1, T2 measured tensions [N]; l [m], v = dl/dt [m/s],
    vdot [m/s^2] from the encoder; Fc [N] common-mode damper force (previous step); pp plant params;
    G, H, K0, R, phi1 the modal basis. Returns eta [-], eta_dot [1/s], fT [1/s^2], gT [1/(N s^2)].
    """
    N = phi1.shape[0]
    n = 2 * N + 1
    rho = pp[P_RHO]
    ms = pp[P_MS]
    kp1 = pp[P_KP1]
    kp2 = pp[P_KP2]
    y = X[2 * N]
    yd = X[n + 2 * N]
    ue1, ue2, ued1, ued2 = rope_ends(X, phi1)
    # spring-path suspension forces with the common-mode damper force split evenly (Fm = b_c Fc)
    S1 = kp1 * (y - ue1) + 0.5 * Fc
    S2 = kp2 * (y - ue2) + 0.5 * Fc
    # conveyance: ms y'' = -ms vdot - S1 - S2   (disturbances unknown: dy = 0)
    ydd = (-ms * vdot - S1 - S2) / ms
    a1 = rho * (vdot - 2.0 * v * v / l)
    a2 = rho * v * v / l
    c = 2.0 * rho * v
    minv = 2.0 / (rho * l)
    uedd1 = 0.0
    uedd2 = 0.0
    for i in range(2):
        off = i * N
        EAl = pp[P_EA1 + i] / l
        S = S1 if i == 0 else S2
        acc_end = 0.0
        for s in range(N):
            # rope mode s, Eq. 21 row with d = 0, db = 0
            f = -rho * l * vdot * R[s] + phi1[s] * S
            for r in range(N):
                f -= c * G[s, r] * X[n + off + r] + (a1 * G[s, r] + a2 * H[s, r]) * X[off + r]
            f -= EAl * K0[s] * X[off + s]
            acc_end += phi1[s] * minv * f
        if i == 0:
            uedd1 = acc_end
        else:
            uedd2 = acc_end
    # spring-path tension rates: T_i^s' = kp_i (y' - u_i,end'),  T_i^s'' = kp_i (y'' - u_i,end'')
    T1d = kp1 * (yd - ued1)
    T2d = kp2 * (yd - ued2)
    T1dd = kp1 * (ydd - uedd1)
    T2dd = kp2 * (ydd - uedd2)
    D = T1 + T2
    if not D > 0.0:  # slack ropes / no measurement yet: no meaningful output (the law flags gT)
        return np.nan, 0.0, 0.0, 0.0
    eta = (T1 - T2) / D
    Dd = T1d + T2d
    eta_dot = ((T1d - T2d) - eta * Dd) / D
    fT = ((T1dd - T2dd) - eta * (T1dd + T2dd)) / D - 2.0 * eta_dot * Dd / D
    nphi = 0.0
    for r in range(N):
        nphi += phi1[r] * phi1[r]
    # gT = h_chi M^-1 Bm b_Delta
    gT = -((kp1 + kp2) + eta * (kp2 - kp1)) * nphi / (rho * l * D)
    return eta, eta_dot, fT, gT


@numba.njit(cache=True)
def feedthrough_demand(T1, T2, Fm1, Fm2, Fc, eta_s, kb):
    """Differential force that puts the measured imbalance back to its static value, through the
    direct feedthrough (relative degree zero). RT-safe.

    The load cells measure T_i = T_i^s + Fm_i with T_i^s = T_is + kp_i xm_i + db_i (spring path and
    disturbances). Removing the realised damper forces Fm_i (from the measured coil currents) gives
    Nd_s = T1^s - T2^s, D_s = T1^s + T2^s; with Fm = b_c Fc + b_Delta Fd the imbalance becomes
        eta = (Nd_s + Fd) / (D_s + Fc),
    and eta = eta_s (eta_tilde = 0, the centre of the barrier |eta_tilde| < kb) for
        Fd = eta_s (D_s + Fc) - Nd_s.
    Returns (Fd [N], flags); a non-positive or non-finite total tension (slack ropes) gives 0 with
    FLAG_GT set. kb is accepted for the interface (the target is the barrier's centre)."""
    Nd_s = (T1 - Fm1) - (T2 - Fm2)
    D_s = (T1 - Fm1) + (T2 - Fm2)
    if not (np.isfinite(Nd_s) and np.isfinite(D_s) and np.isfinite(Fc)) or D_s + Fc <= 0.0:
        return 0.0, 2
    return eta_s * (D_s + Fc) - Nd_s, 0
