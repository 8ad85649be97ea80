"""State-dependent attainable force sets of the two MRDs (docs/method.md §4.3, Eq. 26-31).

For fixed damper state (x, xdot) and excitation amplitude V the SEHTFM force is exactly quadratic in
the coil current (plant_sim.model.mrd.mrd_current_coeffs)::

    f_MRD(x, xdot, I) = A0 + A1 I + A2 I^2,            I in [0, Imax]

Raw set over the admissible current (Eq. 26-27), a closed interval because f_MRD is continuous in I::

    F_raw = { f_MRD(x, xdot, I) : 0 <= I <= Imax } = [R_min, R_max]

whose extremes are attained at I = 0, I = Imax, or at the vertex I_v = -A1 / (2 A2) when it lies
inside (0, Imax). Semi-active dissipativity with the paper's force convention (Eq. 28)::

    F * xdot >= -eps_P          (eps_P: power tolerance [W], 1e-6 W in docs/method.md §4.3)

i.e. F >= -eps_P / xdot for xdot > 0, F <= -eps_P / xdot for xdot < 0, no constraint for xdot == 0.
Attainable set (Eq. 29): F_i(t) = [F_i,min, F_i,max] = F_raw intersected with that half-line.
Attainable differential force Fd = Fm1 - Fm2 (Eq. 30-31)::

    D(t) = [D_min, D_max],   D_min = F1,min - F2,max,   D_max = F1,max - F2,min

Units: x [m], xdot [m/s], V [mm/s] (as in plant_sim.model.mrd), I and Imax [A], forces [N], eps_P [W].

Decisions (docs/actuator-layer.md):

* Empty intersection. Near velocity reversal (tiny |xdot|) the fm0 offset can put the whole raw set on
  the non-dissipative side (e.g. xdot = -1 mm/s, x = -1 mm, V = 500 mm/s gives F > 0 at every current).
  No current then yields a dissipative force. :func:`damper_bounds` returns the degenerate interval
  [F_c, F_c] at the raw-set point closest to the half-line (R_max for xdot > 0, R_min for xdot < 0),
  which is also the attainable force that injects the least power, and flag = 1. The point is
  physically attainable, so the allocation and the bounded inverse stay consistent with the plant; the
  power it injects, |F_c xdot| - eps_P, is small because this only happens at tiny |xdot|.
* Non-finite state or coefficients (NaN x, xdot or parameters, overflow): (0.0, 0.0, flag = 2); the
  supervisor must treat flag 2 as a sensor/model fault.
* Imax that is NaN, <= 0 or +inf is treated as 0 A (only the de-energised state is admissible);
  eps_P that is NaN, < 0 or +inf is treated as 0 W (the strict half-line).
* Ties in the arg-extremes (equal forces at two currents) resolve toward the lower current.

All kernels are ``@numba.njit(cache=True)``, scalar in / tuple out, no allocation, no exceptions,
finite outputs for any inputs. RT-safe once compiled.
"""

from __future__ import annotations

import numba

from controller.law.projection import DBL_MAX, sat_finite
from plant_sim.model.mrd import mrd_current_coeffs

__all__ = [
    "BOUNDS_OK",
    "BOUNDS_NOT_DISSIPATIVE",
    "BOUNDS_NONFINITE",
    "sanitize_imax",
    "raw_force_range",
    "damper_bounds",
    "differential_bounds",
]

BOUNDS_OK = 0
BOUNDS_NOT_DISSIPATIVE = 1  # raw set entirely on the non-dissipative side: degenerate interval
BOUNDS_NONFINITE = 2  # non-finite state / coefficients: (0, 0)


@numba.njit(cache=True)
def sanitize_imax(Imax):
    """Imax [A] if 0 < Imax < inf, else 0.0 (NaN, non-positive or infinite limit -> de-energised only). RT-safe."""
    if Imax > 0.0 and Imax <= DBL_MAX:
        return Imax
    return 0.0


@numba.njit(cache=True, inline="always")
def _scan(R_min, I_min, R_max, I_max, F, I):
    """The running extremes after the candidate F = F(I): strict improvement only (ties keep the lower
    current, scanned first). RT-safe."""
    if F < R_min:
        R_min, I_min = F, I
    if F > R_max:
        R_max, I_max = F, I
    return R_min, I_min, R_max, I_max


@numba.njit(cache=True)
def raw_force_range(A0, A1, A2, Imax):
    """Extremes of F(I) = A0 + A1 I + A2 I^2 over I in [0, Imax] (Eq. 26-27). RT-safe.

    A0 [N], A1 [N/A], A2 [N/A^2], Imax [A] (>= 0, finite; see :func:`sanitize_imax`).
    Returns (R_min [N], I_at_min [A], R_max [N], I_at_max [A], ok): candidates are I = 0, the vertex
    I_v = -A1 / (2 A2) when 0 < I_v < Imax, and I = Imax, scanned in increasing current with strict
    improvement only, so ties resolve toward the lower current. ok = False when a coefficient or an
    extreme is non-finite (the other outputs are then meaningless but finite).
    """
    ok = (A0 - A0 == 0.0) and (A1 - A1 == 0.0) and (A2 - A2 == 0.0)
    R_min, I_min, R_max, I_max = A0, 0.0, A0, 0.0      # F(0) = A0
    # vertex of the parabola: dF/dI = A1 + 2 A2 I = 0
    if A2 != 0.0:
        I_v = -A1 / (2.0 * A2)
        if I_v > 0.0 and I_v < Imax:
            R_min, I_min, R_max, I_max = _scan(R_min, I_min, R_max, I_max, A0 + I_v * (A1 + A2 * I_v), I_v)
    # F(Imax) = A0 + A1 Imax + A2 Imax^2
    F_I = A0 + Imax * (A1 + A2 * Imax)
    R_min, I_min, R_max, I_max = _scan(R_min, I_min, R_max, I_max, F_I, Imax)
    ok = ok and (F_I - F_I == 0.0) and (R_min - R_min == 0.0) and (R_max - R_max == 0.0)
    if not ok:
        return 0.0, 0.0, 0.0, 0.0, False
    return R_min, I_min, R_max, I_max, True


@numba.njit(cache=True)
def damper_bounds(x, xdot, V, Imax, eps_p, p):
    """Attainable force interval of one MRD, Eq. 26-29. RT-safe.

    x      damper stroke [m]
    xdot   damper stroke velocity [m/s]
    V      excitation velocity amplitude [mm/s] (floored inside the model)
    Imax   current limit [A]
    eps_p  dissipativity power tolerance eps_P [W] (docs/method.md §4.3: 1e-6)
    p      MRD parameter vector (plant_sim.model.mrd.MRDParams.as_array())
    Returns (F_min [N], F_max [N], flag):
        flag 0: [F_min, F_max] = F_raw intersected with {F : F xdot >= -eps_P}, non-empty;
        flag 1: intersection empty -> degenerate [F_c, F_c] at the raw-set point closest to the
                half-line (R_max if xdot > 0, R_min if xdot < 0);
        flag 2: non-finite state / coefficients -> (0.0, 0.0).
    F_min <= F_max always; outputs are finite for any inputs.
    """
    Im = sanitize_imax(Imax)
    eps = eps_p if (eps_p >= 0.0 and eps_p <= DBL_MAX) else 0.0
    A0, A1, A2 = mrd_current_coeffs(x, xdot, V, p)
    # Eq. 26-27: F_raw = [R_min, R_max] over I in [0, Imax]
    R_min, _, R_max, _, ok = raw_force_range(A0, A1, A2, Im)
    if not ok:
        return 0.0, 0.0, BOUNDS_NONFINITE
    F_min = R_min
    F_max = R_max
    if xdot > 0.0:
        # Eq. 28: F xdot >= -eps_P  <=>  F >= -eps_P / xdot
        F_lo = -eps / xdot
        if R_max < F_lo:
            # empty intersection: nearest raw point to the half-line
            return R_max, R_max, BOUNDS_NOT_DISSIPATIVE
        if F_lo > F_min:
            F_min = F_lo
    elif xdot < 0.0:
        # Eq. 28: F xdot >= -eps_P  <=>  F <= -eps_P / xdot  (= eps_P / |xdot|)
        F_hi = -eps / xdot
        if R_min > F_hi:
            return R_min, R_min, BOUNDS_NOT_DISSIPATIVE
        if F_hi < F_max:
            F_max = F_hi
    # xdot == 0: F * 0 = 0 >= -eps_P for every F, no constraint
    # Eq. 29: F_i(t) = [F_min, F_max]
    return sat_finite(F_min), sat_finite(F_max), BOUNDS_OK


@numba.njit(cache=True)
def differential_bounds(F1min, F1max, F2min, F2max):
    """Attainable differential-force interval D = [D_min, D_max] of Fd = Fm1 - Fm2, Eq. 30-31. RT-safe.

    F1min, F1max, F2min, F2max  attainable force bounds of MRD 1 and MRD 2 [N] (from
    :func:`damper_bounds`).
    Returns (D_min [N], D_max [N]); D_min <= D_max whenever F1min <= F1max and F2min <= F2max.
    A NaN input is treated as 0 N (damper_bounds never returns NaN); overflow saturates to the finite
    float64 range.
    """
    if F1min != F1min:
        F1min = 0.0
    if F1max != F1max:
        F1max = 0.0
    if F2min != F2min:
        F2min = 0.0
    if F2max != F2max:
        F2max = 0.0
    # Eq. 30: D_min = F1,min - F2,max
    D_min = F1min - F2max
    # Eq. 31: D_max = F1,max - F2,min
    D_max = F1max - F2min
    return sat_finite(D_min), sat_finite(D_max)
