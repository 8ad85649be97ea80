"""The Kalman filter of the observer (docs/method.md §5.1, docs/observer.md): the RK4 discretisation of
the frozen linear model over one interval and one predict + update, compiled and allocation-free
(RT-safe), on a `bundles.KalmanArrays`. `observer_update` is the whole observer step.
"""
from __future__ import annotations

import numba
import numpy as np

from controller.law.observer_model import model_matrices
from controller.law.small_linalg import (horner_step, identity_tail_rows, invert_spd, matmul_identity_tail,
                                         matmul_thin, rowrow, rowvec, zero_tail_rows)

# scratch columns of the (n_o, SCRATCH_COLS) work array shared by transition and kalman_step (nz = 4
# measurements, m = 1 input): x-, two input-matrix temporaries, S, S^-1, a copy of S for the inversion,
# the innovation (kalman_step keeps P- H^T and K transposed in rows of W1, contiguous for BLAS)
NZ = 4
NU = 1
C_XP = 0
C_G1 = C_XP + 1
C_G2 = C_G1 + NU
C_S = C_G2 + NU
C_SINV = C_S + NZ
C_SCOPY = C_SINV + NZ
C_INNOV = C_SCOPY + NZ
SCRATCH_COLS = C_INNOV + 1


def observer_scratch(no: int) -> np.ndarray:
    """Work array for transition/kalman_step (allocated once; not RT-safe)."""
    return np.zeros((no, SCRATCH_COLS))


@numba.njit(cache=True)
def transition(kf, dt, nsub):
    """kf.Phi = T(s)^nsub with T(s) = sum_{k<=4} (A s)^k / k!, s = dt / nsub (the RK4 transition of the
    frozen linear system kf.A, kf.Bu over the interval dt [s]), and kf.Gam the matching input matrix;
    kf.W1, kf.W2, kf.Sc are the work arrays. RT-safe (no allocation)."""
    A, Bu, Phi, Gam, W1, W2, Sc = kf.A, kf.Bu, kf.Phi, kf.Gam, kf.W1, kf.W2, kf.Sc
    no = A.shape[0]
    n = (no - 6) // 2
    m = Bu.shape[1]
    s = dt / nsub
    G1 = Sc[:, C_G1:C_G1 + m]
    G2 = Sc[:, C_G2:C_G2 + m]
    # rows >= md of A are zero (random-walk states), so rows >= md of every power series in A are
    # identity rows: the products below skip those blocks (see horner_step, matmul_identity_tail)
    md = zero_tail_rows(A)
    # Horner: W1 = I + As/2 (I + As/3 (I + As/4));  Ts = I + As W1;  Ss = s W1
    for i in range(no):
        for j in range(no):
            W1[i, j] = A[i, j] * s / 4.0 + (1.0 if i == j else 0.0)
    horner_step(A, W1, n, md, s / 3.0, W2)
    horner_step(A, W2, n, md, s / 2.0, W1)
    horner_step(A, W1, n, md, s, W2)
    # Gs = s W1 Bu
    matmul_thin(W1, Bu, G1)
    for i in range(no):
        for j in range(m):
            G1[i, j] *= s
            Gam[i, j] = G1[i, j]
        for j in range(no):
            Phi[i, j] = W2[i, j]
    # compose the nsub sub-steps: Phi = Ts^nsub, Gam = sum_k Ts^k Gs
    for _ in range(nsub - 1):
        matmul_identity_tail(W2, Phi, md, W1)
        matmul_thin(W2, Gam, G2)
        for i in range(no):
            for j in range(no):
                Phi[i, j] = W1[i, j]
            for j in range(m):
                Gam[i, j] = G2[i, j] + G1[i, j]


@numba.njit(cache=True)
def kalman_step(kf):
    """One predict + update of the Kalman filter (a KalmanArrays: x, P in place, with kf.Phi, kf.Gam
    the discretised model, kf.z the measurement); returns the normalised innovation squared (NIS).
    kf.W1, kf.W2 (n_o, n_o, C-contiguous, n_o >= 2 nz) and kf.Sc (observer_scratch) are work arrays.
    The dense products go to BLAS dgemm with the output given (numba's np.dot(a, b, out)): no
    allocation, and single-threaded at these sizes (OpenBLAS threads only above m n k = 262144).
    RT-safe (no allocation)."""
    x, Pm, z, u, Phi, Gam, Hm, Q, Rm = kf.x, kf.P, kf.z, kf.u, kf.Phi, kf.Gam, kf.Hm, kf.Q, kf.Rm
    W1, W2, Sc = kf.W1, kf.W2, kf.Sc
    no = x.shape[0]
    nz = z.shape[0]
    xp = Sc[:, C_XP]
    S = Sc[:nz, C_S:C_S + nz]
    Sinv = Sc[:nz, C_SINV:C_SINV + nz]
    Scopy = Sc[:nz, C_SCOPY:C_SCOPY + nz]
    innov = Sc[:nz, C_INNOV]
    # predict: x- = Phi x + Gam u ;  P- = Phi P Phi^T + Q
    for i in range(no):
        acc = rowvec(Phi, i, x)
        for k in range(u.shape[0]):
            acc += Gam[i, k] * u[k]
        xp[i] = acc
    # P- = Phi P Phi^T + Q. Rows >= md of Phi are identity rows (random-walk states): W1 = Phi P needs
    # one product for the rows above md only; the two products are BLAS dgemm into the work arrays.
    # Pm (free once W1 is formed) takes a contiguous copy of Phi^T: OpenBLAS's small-matrix kernel only
    # serves non-transposed operands, a transposed one goes through its packing path (~2x the time)
    md = identity_tail_rows(Phi)
    if md > 0:
        np.dot(Phi[:md], Pm, W1[:md])
    for i in range(md, no):
        for j in range(no):
            W1[i, j] = Pm[i, j]
    for i in range(no):
        for j in range(no):
            Pm[i, j] = Phi[j, i]
    np.dot(W1, Pm, W2)
    for i in range(no):
        for j in range(no):
            W2[i, j] += Q[i, j]
    # update: S = H P- H^T + R,  K = P- H^T S^-1. W1 (free again) holds, contiguously, HP = H P-
    # (= (P- H^T)^T, P- symmetric) in its first nz rows and K (n_o x nz) in the next nz * n_o elements, so
    # the two larger products are non-transposed BLAS products
    HP = W1[:nz]
    Kg = W1.reshape(no * no)[nz * no:2 * nz * no].reshape((no, nz))
    np.dot(Hm, W2, HP)
    for i in range(nz):
        for j in range(nz):
            S[i, j] = rowrow(Hm, i, HP, j) + Rm[i, j]
    invert_spd(S, Scopy, Sinv)
    for i in range(nz):
        innov[i] = z[i] - rowvec(Hm, i, xp)
    nis = 0.0
    for i in range(nz):
        for j in range(nz):
            nis += innov[i] * Sinv[i, j] * innov[j]
    for i in range(no):
        for j in range(nz):
            acc = 0.0
            for c in range(nz):
                acc += HP[c, i] * Sinv[c, j]
            Kg[i, j] = acc
    for i in range(no):
        acc = xp[i]
        for j in range(nz):
            acc += Kg[i, j] * innov[j]
        x[i] = acc
    # covariance update P = P- - K (H P-)  (H P- = (P- H^T)^T since P- is symmetric), then symmetrised;
    # the cheaper standard form keeps the step inside the control budget, the symmetrisation and the
    # positive-definite R keep it well conditioned (tests compare it with filterpy's Joseph form)
    np.dot(Kg, HP, Pm)
    for i in range(no):
        Pm[i, i] = W2[i, i] - Pm[i, i]
        for j in range(i + 1, no):
            mval = 0.5 * ((W2[i, j] - Pm[i, j]) + (W2[j, i] - Pm[j, i]))
            Pm[i, j] = mval
            Pm[j, i] = mval
    return nis


@numba.njit(cache=True)
def observer_update(kf, gm, motion, dt, nsub):
    """The observer step on kf (KalmanArrays, kf.z holding the new measurement): the model at the
    current rope length (`motion`: a Motion; `gm`: a GalerkinModel), discretised over the interval dt
    [s] since the previous update with nsub RK4 sub-steps (kf.Q must be the process noise of dt), then
    predict + update; returns NIS. RT-safe."""
    model_matrices(motion.l, motion.v, motion.vdot, gm, kf.A, kf.Bu)
    transition(kf, dt, nsub)
    return kalman_step(kf)
