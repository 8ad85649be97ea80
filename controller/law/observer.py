"""State observer (spec §5.1): a linear time-varying Kalman filter on the Galerkin model at the current
rope length, with the damper forces and the unknown disturbances as random-walk states.

Observer state (n_o = 2n + 6, n = 2N + 1): x = [chi, chi_dot, d1, d2, db1, db2, Fm1, Fm2]
    chi_ddot = M^-1 (q0 + Bm Fm + Bd_d d + Bd_db db - C chi_dot - K chi)   (d, db: head-sheave
    displacement and lower-end force disturbances; Fm: the damper forces; all random walks)
Measurements (what the hoist really measures, load-cell and displacement sensors):
    z = [T1 - T1s, T2 - T2s, xm1, xm2] = H x + v,
    T_i - T_is = kp_i (y - phi1 . q_i) + db_i + Fm_i,  xm_i = y - phi1 . q_i.
l(t), v, vdot come from the drum encoder.

Decision (docs/observer.md): the damper forces are *estimated states*, not known inputs. The MRD force
depends on the stroke rate with a gain of order 1e5-1e6 N s/m at small amplitudes; evaluating it at the
observer's own stroke-rate estimate closes a stiff algebraic loop that made the discretised filter
diverge in closed loop (measured: divergence at l ~ 104 m). Damper forces act on the rope end (+) and the
conveyance (-), the lower-end disturbance only on the rope end, so both are observable.
Discretisation over the control period h: the RK4 transition of the frozen linear system (4th-order
Taylor of exp(A h)) over `nsub` sub-steps. eta comes from the measured tensions; eta_dot from the
estimate (never from differentiating the tension signals).

`kf_step` is compiled and allocation-free (RT-safe); `KalmanObserver` wraps it; `FilterpyObserver` is
the straightforward filterpy reference (same equations, used by tests and benchmarks).

Performance (docs/observer.md, "Performance"): the 6 random-walk states have no dynamics, so rows >= 2n
of A are zero and the same rows of every transition are identity rows. `discretize` and `kf_step` skip
those blocks (and the zeros of H) and update matrix rows whole so the compiler vectorises them; the
skipped terms are exact zeros and the kept ones are summed in the dense order, so the results are
bit-identical to the dense products they replace.
"""
from __future__ import annotations

import numba
import numpy as np

from plant_sim.model.galerkin import P_EA1, P_KP1, P_MS, P_RHO, P_T1S


@numba.njit(cache=True)
def build_model(l, v, vdot, pp, G, H, K0, P, R, phi1, A, Bu):
    """Continuous-time A (n_o, n_o) and input matrix Bu (n_o, 1) for u = [1] (the known prescribed-motion
    load q0). RT-safe (fills the given arrays)."""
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


# scratch columns of the (n_o, SCRATCH_COLS) work array shared by discretize and kf_step (nz = 4
# measurements, m = 1 input): x-, two input-matrix temporaries, S, S^-1, a copy of S for the inversion,
# the innovation (kf_step keeps P- H^T and K transposed in rows of W1, contiguous for BLAS)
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
    """Work array for discretize/kf_step (allocated once; not RT-safe)."""
    return np.zeros((no, SCRATCH_COLS))


# Small reductions use four independent partial sums: a single running sum is a chain of dependent
# additions (~4 cycles each). They index the 2-D arrays directly instead of taking row/column views:
# every view costs an atomic reference-count increment and decrement in numba's runtime, which profiled
# at ~20% of the step when views were taken per row.

@numba.njit(cache=True)
def _rowvec(M, i, v):
    """M[i, :] . v. RT-safe."""
    n = v.shape[0]
    s0 = s1 = s2 = s3 = 0.0
    k = 0
    while k + 4 <= n:
        s0 += M[i, k] * v[k]
        s1 += M[i, k + 1] * v[k + 1]
        s2 += M[i, k + 2] * v[k + 2]
        s3 += M[i, k + 3] * v[k + 3]
        k += 4
    while k < n:
        s0 += M[i, k] * v[k]
        k += 1
    return (s0 + s1) + (s2 + s3)


@numba.njit(cache=True)
def _rowrow(A, i, B, j):
    """A[i, :] . B[j, :]. RT-safe."""
    n = A.shape[1]
    s0 = s1 = s2 = s3 = 0.0
    k = 0
    while k + 4 <= n:
        s0 += A[i, k] * B[j, k]
        s1 += A[i, k + 1] * B[j, k + 1]
        s2 += A[i, k + 2] * B[j, k + 2]
        s3 += A[i, k + 3] * B[j, k + 3]
        k += 4
    while k < n:
        s0 += A[i, k] * B[j, k]
        k += 1
    return (s0 + s1) + (s2 + s3)


@numba.njit(cache=True)
def _mm(A, B, C):
    """C = A @ B for the thin products (a matrix times a column or two). RT-safe."""
    n = A.shape[1]
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s0 = s1 = s2 = s3 = 0.0
            k = 0
            while k + 4 <= n:
                s0 += A[i, k] * B[k, j]
                s1 += A[i, k + 1] * B[k + 1, j]
                s2 += A[i, k + 2] * B[k + 2, j]
                s3 += A[i, k + 3] * B[k + 3, j]
                k += 4
            while k < n:
                s0 += A[i, k] * B[k, j]
                k += 1
            C[i, j] = (s0 + s1) + (s2 + s3)


@numba.njit(cache=True)
def _static_tail_of_A(A):
    """Index m such that rows i >= m of A are zero (the random-walk disturbance and force states have
    no dynamics). build_model gives m = 2n; checked rather than assumed so that any A stays correct.
    RT-safe."""
    no = A.shape[0]
    m = no
    while m > 0:
        for j in range(no):
            if A[m - 1, j] != 0.0:
                return m
        m -= 1
    return m


@numba.njit(cache=True)
def _static_tail_of_Phi(Phi):
    """Index m such that rows i >= m of Phi are identity rows (the states that only random-walk).
    RT-safe."""
    no = Phi.shape[0]
    m = no
    while m > 0:
        i = m - 1
        for j in range(no):
            if Phi[i, j] != (1.0 if i == j else 0.0):
                return m
        m -= 1
    return m


@numba.njit(cache=True)
def _horner(A, W, n, m, c, out):
    """out = c A W + I for A = [[0, I, 0], [A21, A22, A23], [0, 0, 0]] (row blocks n, m - n, no - m):
    rows i < n are c W[n + i] + e_i, rows n <= i < m one dense product (BLAS dgemm into `out`, no
    allocation), rows below identity. RT-safe."""
    no = A.shape[0]
    if m > n:
        np.dot(A[n:m], W, out[n:m])
    for i in range(n):
        for j in range(no):
            out[i, j] = W[n + i, j] * c
    for i in range(n, m):
        for j in range(no):
            out[i, j] *= c
    for i in range(m, no):
        for j in range(no):
            out[i, j] = 0.0
    for i in range(no):
        out[i, i] += 1.0


@numba.njit(cache=True)
def _mm_blk(T, B, m, C):
    """C = T @ B for T and B whose rows i >= m are identity rows (the discretised transitions): rows
    i < m by one dense product (BLAS dgemm into `C`, no allocation), rows below identity. RT-safe."""
    no = T.shape[0]
    if m > 0:
        np.dot(T[:m], B, C[:m])
    for i in range(m, no):
        for j in range(no):
            C[i, j] = 0.0
        C[i, i] = 1.0


@numba.njit(cache=True)
def _invert(Sm, Work, Inv):
    """Inv = Sm^-1 by Gauss-Jordan elimination with partial pivoting (Work is overwritten); Sm is
    symmetric positive definite here (S = H P H^T + R). RT-safe."""
    m = Sm.shape[0]
    for i in range(m):
        for j in range(m):
            Work[i, j] = Sm[i, j]
            Inv[i, j] = 1.0 if i == j else 0.0
    for col in range(m):
        piv = col
        for r in range(col + 1, m):
            if abs(Work[r, col]) > abs(Work[piv, col]):
                piv = r
        if piv != col:
            for j in range(m):
                Work[col, j], Work[piv, j] = Work[piv, j], Work[col, j]
                Inv[col, j], Inv[piv, j] = Inv[piv, j], Inv[col, j]
        d = Work[col, col]
        for j in range(m):
            Work[col, j] /= d
            Inv[col, j] /= d
        for r in range(m):
            if r != col:
                f = Work[r, col]
                if f != 0.0:
                    for j in range(m):
                        Work[r, j] -= f * Work[col, j]
                        Inv[r, j] -= f * Inv[col, j]


@numba.njit(cache=True)
def discretize(A, Bu, h, nsub, Phi, Gam, W1, W2, Sc):
    """Phi = T(s)^nsub with T(s) = sum_{k<=4} (A s)^k / k!, s = h / nsub (the RK4 transition of the
    frozen linear system), and Gam the matching input matrix. W1, W2 (n_o, n_o) and Sc
    (observer_scratch) are work arrays. RT-safe (no allocation)."""
    no = A.shape[0]
    n = (no - 6) // 2
    m = Bu.shape[1]
    s = h / nsub
    G1 = Sc[:, C_G1:C_G1 + m]
    G2 = Sc[:, C_G2:C_G2 + m]
    # rows >= md of A are zero (random-walk states), so rows >= md of every power series in A are
    # identity rows: the products below skip those blocks (see _horner, _mm_blk)
    md = _static_tail_of_A(A)
    # Horner: W1 = I + As/2 (I + As/3 (I + As/4));  Ts = I + As W1;  Ss = s W1
    for i in range(no):
        for j in range(no):
            W1[i, j] = A[i, j] * s / 4.0 + (1.0 if i == j else 0.0)
    _horner(A, W1, n, md, s / 3.0, W2)
    _horner(A, W2, n, md, s / 2.0, W1)
    _horner(A, W1, n, md, s, W2)
    # Gs = s W1 Bu
    _mm(W1, Bu, G1)
    for i in range(no):
        for j in range(m):
            G1[i, j] *= s
            Gam[i, j] = G1[i, j]
        for j in range(no):
            Phi[i, j] = W2[i, j]
    # compose the nsub sub-steps: Phi = Ts^nsub, Gam = sum_k Ts^k Gs
    for _ in range(nsub - 1):
        _mm_blk(W2, Phi, md, W1)
        _mm(W2, Gam, G2)
        for i in range(no):
            for j in range(no):
                Phi[i, j] = W1[i, j]
            for j in range(m):
                Gam[i, j] = G2[i, j] + G1[i, j]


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


@numba.njit(cache=True)
def kf_step(x, Pm, z, u, Phi, Gam, Hm, Q, Rm, W1, W2, Sc):
    """One predict + update of the Kalman filter in place; returns the normalised innovation squared
    (NIS). W1, W2 (n_o, n_o, C-contiguous, n_o >= 2 nz) and Sc (observer_scratch) are work arrays.
    The dense products go to BLAS dgemm with the output given (numba's np.dot(a, b, out)): no
    allocation, and single-threaded at these sizes (OpenBLAS threads only above m n k = 262144).
    RT-safe (no allocation)."""
    no = x.shape[0]
    nz = z.shape[0]
    xp = Sc[:, C_XP]
    S = Sc[:nz, C_S:C_S + nz]
    Sinv = Sc[:nz, C_SINV:C_SINV + nz]
    Scopy = Sc[:nz, C_SCOPY:C_SCOPY + nz]
    innov = Sc[:nz, C_INNOV]
    # predict: x- = Phi x + Gam u ;  P- = Phi P Phi^T + Q
    for i in range(no):
        acc = _rowvec(Phi, i, x)
        for k in range(u.shape[0]):
            acc += Gam[i, k] * u[k]
        xp[i] = acc
    # P- = Phi P Phi^T + Q. Rows >= md of Phi are identity rows (random-walk states): W1 = Phi P needs
    # one product for the rows above md only; the two products are BLAS dgemm into the work arrays.
    # Pm (free once W1 is formed) takes a contiguous copy of Phi^T: OpenBLAS's small-matrix kernel only
    # serves non-transposed operands, a transposed one goes through its packing path (~2x the time)
    md = _static_tail_of_Phi(Phi)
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
            S[i, j] = _rowrow(Hm, i, HP, j) + Rm[i, j]
    _invert(S, Scopy, Sinv)
    for i in range(nz):
        innov[i] = z[i] - _rowvec(Hm, i, xp)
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


def discretize_reference(A: np.ndarray, Bu: np.ndarray, h: float, nsub: int) -> tuple[np.ndarray, np.ndarray]:
    """The same RK4 transition as `discretize`, written the straightforward way in numpy (dense
    products, no structure exploited): Ts = sum_{k<=4} (A s)^k / k!, Phi = Ts^nsub,
    Gam = sum_{k<nsub} Ts^k Gs with Gs = s (I + As/2 + (As)^2/6 + (As)^3/24) Bu. Reference for tests and
    benchmarks. Not RT-safe (allocates)."""
    no = A.shape[0]
    s = h / nsub
    As = A * s
    eye = np.eye(no)
    S = eye + (As / 2.0) @ (eye + (As / 3.0) @ (eye + As / 4.0))
    Ts = eye + As @ S
    Gs = s * (S @ Bu)
    Phi, Gam = Ts, Gs
    for _ in range(nsub - 1):
        Phi, Gam = Ts @ Phi, Ts @ Gam + Gs
    return Phi, Gam


_BLAS_SET = ("scipy_openblas_set_num_threads", "openblas_set_num_threads", "scipy_openblas_set_num_threads64_",
             "openblas_set_num_threads64_")
_BLAS_GET = ("scipy_openblas_get_num_threads", "openblas_get_num_threads", "scipy_openblas_get_num_threads64_",
             "openblas_get_num_threads64_")


def single_thread_blas() -> dict:
    """Limit every OpenBLAS loaded in this process (scipy's, which numba's np.dot calls, and numpy's) to
    one thread; returns {library path: threads after}. Measured: with the default pool OpenBLAS hands
    some of the step's small products (the transposed ones) to its worker threads (`exec_blas` in a
    perf profile), i.e. a cross-core wake-up of a non-real-time thread inside the control step. Process
    wide, which is what the real-time service wants. Linux (/proc/self/maps). Not RT-safe (call once at
    start-up)."""
    import ctypes

    import scipy.linalg.cython_blas  # noqa: F401  (the BLAS numba binds np.dot to must be loaded)

    done = {}
    try:
        with open("/proc/self/maps") as fh:
            paths = sorted({f[-1] for f in (ln.split() for ln in fh) if len(f) >= 6 and "openblas" in f[-1]
                            and ".so" in f[-1]})
    except OSError:
        return done
    for path in paths:
        try:
            lib = ctypes.CDLL(path)
        except OSError:
            continue
        setter = next((getattr(lib, n) for n in _BLAS_SET if hasattr(lib, n)), None)
        getter = next((getattr(lib, n) for n in _BLAS_GET if hasattr(lib, n)), None)
        if setter is None:
            continue
        setter.argtypes = [ctypes.c_int]
        setter(1)
        done[path] = int(getter()) if getter is not None else 1
    return done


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
    deviations and the NIS check faults again at once (measured: 2917 NIS faults in one cycle)."""
    n = 2 * N + 1
    if moving:
        return np.diag(np.concatenate([np.full(n, 1.0), np.full(n, 1.0), [1e2, 1e2, 1e8, 1e8, 1e8, 1e8]]))
    return np.diag(np.concatenate([np.full(n, 1e-4), np.full(n, 1e-4), [1e-2, 1e-2, 1e8, 1e8, 1e8, 1e8]]))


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

    def step(self, T1: float, T2: float, xm1: float, xm2: float, l: float, v: float, vdot: float) -> float:
        """Predict over one period, update with the new measurements; returns NIS. RT-safe."""
        p = self.plant
        b = p.basis
        build_model(l, v, vdot, p.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, self.A, self.Bu)
        discretize(self.A, self.Bu, self.h, self.nsub, self.Phi, self.Gam, self.W1, self.W2, self.Sc)
        self.z[0] = T1 - p.pp[P_T1S]
        self.z[1] = T2 - p.pp[P_T1S + 1]
        self.z[2] = xm1
        self.z[3] = xm2
        self.nis = kf_step(self.x, self.P, self.z, self.u, self.Phi, self.Gam, self.H, self.Q, self.R, self.W1,
                           self.W2, self.Sc)
        return self.nis

    @property
    def Fm(self) -> np.ndarray:
        """Estimated damper forces [N] (view)."""
        return self.x[2 * self.n + 4:]

    @property
    def X(self) -> np.ndarray:
        """Estimated plant state [chi, chi_dot] (view)."""
        return self.x[: 2 * self.n]


class FilterpyObserver:
    """Reference implementation with filterpy's KalmanFilter: the same model, discretised with
    scipy's matrix exponential on the frozen system (no precomputation, no compiled code). Not RT-safe."""

    def __init__(self, plant, h: float, sigma_T: float, sigma_x: float, q_acc: float = 1e-3, q_d: float = 1e-4,
                 q_db: float = 1e6, exact: bool = True, nsub: int = 2, q_F: float = 1e10) -> None:
        from filterpy.kalman import KalmanFilter

        ref = KalmanObserver(plant, h, sigma_T, sigma_x, q_acc, q_d, q_db, nsub, q_F)
        self._ref = ref
        self.exact = exact
        self.kf = KalmanFilter(dim_x=ref.no, dim_z=4, dim_u=1)
        self.kf.x = ref.x.copy()
        self.kf.P = ref.P.copy()
        self.kf.Q = ref.Q.copy()
        self.kf.R = ref.R.copy()
        self.kf.H = ref.H.copy()
        self.u = np.ones(1)

    def step(self, T1, T2, xm1, xm2, l, v, vdot) -> float:
        from scipy.linalg import expm

        r = self._ref
        p = r.plant
        b = p.basis
        build_model(l, v, vdot, p.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, r.A, r.Bu)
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
        z = np.array([T1 - p.pp[P_T1S], T2 - p.pp[P_T1S + 1], xm1, xm2])
        self.kf.update(z)
        y = self.kf.y
        return float(y @ np.linalg.solve(self.kf.S, y))

    @property
    def X(self):
        return self.kf.x[: 2 * self._ref.n]
