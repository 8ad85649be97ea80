"""Small dense kernels of the Kalman observer, shaped by its structure: the random-walk states have no
dynamics, so the trailing rows of A are zero and those of every transition are identity rows
(docs/observer.md, "Performance"). The skipped terms are exact zeros and the kept ones are summed in
the dense order, so the results are bit-identical to the dense products they replace. All RT-safe
(no allocation)."""
from __future__ import annotations

import numba
import numpy as np

# Small reductions use four independent partial sums: a single running sum is a chain of dependent
# additions (~4 cycles each). They index the 2-D arrays directly instead of taking row/column views:
# every view costs an atomic reference-count increment and decrement in numba's runtime, which profiled
# at ~20% of the step when views were taken per row.

@numba.njit(cache=True)
def rowvec(M, i, v):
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
def rowrow(A, i, B, j):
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
def matmul_thin(A, B, C):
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
def zero_tail_rows(A):
    """Index m such that rows i >= m of A are zero (the random-walk disturbance and force states have
    no dynamics). observer_model.model_matrices gives m = 2n; checked rather than assumed so that any A stays correct.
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
def identity_tail_rows(Phi):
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
def horner_step(A, W, n, m, c, out):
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
def matmul_identity_tail(T, B, m, C):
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
def invert_spd(Sm, Work, Inv):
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
