"""Bounded inverse of the MRD model: force target -> current command (docs/method.md §4.2, Eq. 24-25).

    J_i = { I in [0, Imax] : f_MRD(xm, xm_dot, I) = F* }                             (Eq. 24)
    I_c* = the element of J_i nearest the previous command I_prev;
           if J_i is empty, the current of the attainable bound nearest F*           (Eq. 25)

For fixed (x, xdot, V) the SEHTFM force is exactly F(I) = A0 + A1 I + A2 I^2
(plant_sim.model.mrd.mrd_current_coeffs), so J_i is the set of real roots in [0, Imax] of

    A2 I^2 + A1 I + (A0 - F*) = 0.

Algorithm (closed form, bounded time):

1. Raw range [R_min, R_max] over [0, Imax] with its arg-extremes (endpoints or interior vertex;
   controller.law.attainable.raw_force_range). F* >= R_max -> I at R_max; F* <= R_min -> I at R_min.
   Those are the saturated cases (flag 1) unless F* equals the extreme within 1e-12 of the force
   scale max(|R_min|, |R_max|) (flag 0). When R_max is at an interior vertex (only in the
   thin band described in docs/mrd-model.md section 5) the vertex current is returned: it attains the
   nearest attainable force, which neither end current does.
2. R_min < F* < R_max: a root exists in [0, Imax] (intermediate value theorem). The coefficients are
   divided by max(|A0|, |F*|, |A1|, |A2|) (no overflow in the discriminant), then the stable formula
       q = -(A1 + sgn(A1) sqrt(A1^2 - 4 A2 c)) / 2,   I_1 = q / A2,   I_2 = c / q,   c = A0 - F*
   gives both roots without cancellation; it degrades gracefully to the linear root I = -c / A1 as
   A2 -> 0 (I_1 -> +-inf leaves the interval) and A2 == 0 is taken as the linear case directly.
   A discriminant that rounding made slightly negative is set to 0 (tangency). Roots within
   1e-10 Imax outside [0, Imax] are accepted and clipped. Among the accepted roots the one nearest
   I_prev is returned; a tie (distances equal within 1e-12 Imax, i.e. rounding) goes to the lower
   current (less coil power). If rounding left no accepted root (not observed), a bounded bisection
   between the arg-extremes, which bracket F*, is used.
3. Constant force (A1 = A2 = 0, or Imax = 0): every admissible current gives the same force; the
   command stays at clip(I_prev, 0, Imax) (no switching), flag 0 if F* equals it, else 1.

Non-finite handling: F* NaN, or non-finite state / coefficients -> (0.0 A, flag 2), the de-energised
fail-passive state (as the current driver does for a NaN command). F* = +-inf saturates (flag 1).
I_prev NaN -> 0 A; I_prev is clipped to [0, Imax] before the distance comparison. Imax NaN, <= 0 or
+inf -> 0 A (controller.law.attainable.sanitize_imax).

Every division is guarded (numba's default error model would raise ZeroDivisionError).

Units: F* [N], x [m], xdot [m/s], V [mm/s], currents [A]. RT-safe once compiled.
"""

from __future__ import annotations

import math

import numba

from controller.law.attainable import raw_force_range, sanitize_imax
from controller.law.projection import clip
from plant_sim.model.mrd import mrd_current_coeffs

__all__ = ["INV_EXACT", "INV_SATURATED", "INV_NONFINITE", "invert", "invert_coeffs"]

INV_EXACT = 0  # F* attainable, I_cmd solves Eq. 24
INV_SATURATED = 1  # F* outside the attainable raw range: I_cmd attains the nearest bound
INV_NONFINITE = 2  # NaN target or non-finite state: I_cmd = 0 A

_REL_TOL_F = 1e-12  # target-equals-extreme tolerance, relative to the force scale
_REL_TOL_I = 1e-10  # root acceptance margin outside [0, Imax], relative to Imax
_REL_TOL_TIE = 1e-12  # two roots whose distances to I_prev differ by less (relative to Imax) tie


@numba.njit(cache=True)
def _force(A0, A1, A2, I):
    """F(I) = A0 + A1 I + A2 I^2 [N] (Horner). RT-safe."""
    return A0 + I * (A1 + A2 * I)


@numba.njit(cache=True)
def invert_coeffs(F_target, A0, A1, A2, I_prev, Imax):
    """Eq. 24-25 on the quadratic coefficients (A0 [N], A1 [N/A], A2 [N/A^2]). RT-safe.

    Same conventions as :func:`invert`; returns (I_cmd [A], flag).
    """
    Im = sanitize_imax(Imax)
    if F_target != F_target:
        return 0.0, INV_NONFINITE
    R_min, I_at_min, R_max, I_at_max, ok = raw_force_range(A0, A1, A2, Im)
    if not ok:
        return 0.0, INV_NONFINITE
    Ip = I_prev if I_prev == I_prev else 0.0
    Ip = clip(Ip, 0.0, Im)
    # force scale over [0, Imax]: max |F(I)| (finite, raw_force_range checked it)
    f_scale = abs(R_min) if abs(R_min) > abs(R_max) else abs(R_max)
    tol_F = _REL_TOL_F * f_scale

    # constant force over [0, Imax]: stay at the previous command
    if R_max == R_min:
        if abs(F_target - R_max) <= tol_F:
            return Ip, INV_EXACT
        return Ip, INV_SATURATED

    # Eq. 25, empty J: saturate at the current of the nearest attainable bound
    if F_target >= R_max:
        if F_target - R_max <= tol_F:
            return I_at_max, INV_EXACT
        return I_at_max, INV_SATURATED
    if F_target <= R_min:
        if R_min - F_target <= tol_F:
            return I_at_min, INV_EXACT
        return I_at_min, INV_SATURATED

    # Eq. 24, R_min < F* < R_max: roots of a2 I^2 + a1 I + c = 0, coefficients divided by
    # m = max(|A0|, |F*|, |A1|, |A2|) so that |a1|, |a2| <= 1, |c| <= 2 and the discriminant cannot overflow
    m = abs(A0)
    if abs(F_target) > m:
        m = abs(F_target)
    if abs(A1) > m:
        m = abs(A1)
    if abs(A2) > m:
        m = abs(A2)
    r1 = 0.0
    r2 = 0.0
    ok1 = False
    ok2 = False
    if m > 0.0:  # always true here (R_max > R_min); guards the division
        a1 = A1 / m
        a2 = A2 / m
        c = A0 / m - F_target / m
        if a2 == 0.0:
            if a1 != 0.0:
                # linear case A2 = 0: A1 I + c = 0
                r1 = -c / a1
                ok1 = True
        else:
            # stable quadratic formula: q = -(a1 + sgn(a1) sqrt(a1^2 - 4 a2 c)) / 2
            disc = a1 * a1 - 4.0 * a2 * c
            if disc < 0.0:
                disc = 0.0  # tangency made slightly negative by rounding
            q = -0.5 * (a1 + math.copysign(math.sqrt(disc), a1))
            if q != 0.0:
                # I_1 = q / a2,  I_2 = c / q
                r1 = q / a2
                r2 = c / q
                ok1 = True
                ok2 = True
            else:
                # q = 0 only for a1 = 0 and disc = 0: double root at I = 0
                r1 = 0.0
                ok1 = True
    # accept roots within a rounding margin of [0, Imax], then clip
    margin = _REL_TOL_I * Im
    ok1 = ok1 and r1 >= -margin and r1 <= Im + margin
    ok2 = ok2 and r2 >= -margin and r2 <= Im + margin
    r1 = clip(r1, 0.0, Im) if ok1 else 0.0
    r2 = clip(r2, 0.0, Im) if ok2 else 0.0
    if ok1 and ok2:
        # Eq. 25: the root nearest the previous command; a tie (within 1e-12 Imax) -> lower current
        d1 = abs(r1 - Ip)
        d2 = abs(r2 - Ip)
        tie = _REL_TOL_TIE * Im
        if d1 < d2 - tie:
            return r1, INV_EXACT
        if d2 < d1 - tie:
            return r2, INV_EXACT
        return (r1 if r1 <= r2 else r2), INV_EXACT
    if ok1:
        return r1, INV_EXACT
    if ok2:
        return r2, INV_EXACT
    # rounding left no accepted root (not expected): bisection between the arg-extremes, where
    # F(I_at_min) < F* < F(I_at_max) brackets a root (bounded: 80 halvings)
    a = I_at_min
    b = I_at_max
    for _ in range(80):
        m = 0.5 * (a + b)
        if _force(A0, A1, A2, m) < F_target:
            a = m
        else:
            b = m
    return clip(0.5 * (a + b), 0.0, Im), INV_EXACT


@numba.njit(cache=True)
def invert(F_target, x, xdot, V, I_prev, Imax, p):
    """Bounded inverse of f_MRD, Eq. 24-25. RT-safe.

    F_target  force target F_i* [N] (from the allocation, Eq. 33)
    x         damper stroke [m]
    xdot      damper stroke velocity [m/s]
    V         excitation velocity amplitude [mm/s]
    I_prev    previous current command [A] (root selection)
    Imax      current limit [A]
    p         MRD parameter vector (plant_sim.model.mrd.MRDParams.as_array())
    Returns (I_cmd [A], flag): I_cmd in [0, Imax] always;
        flag 0 exact (f_MRD(I_cmd) = F_target to rounding), 1 saturated at the current of the nearest
        attainable bound, 2 non-finite target or state (I_cmd = 0 A).
    """
    A0, A1, A2 = mrd_current_coeffs(x, xdot, V, p)
    return invert_coeffs(F_target, A0, A1, A2, I_prev, Imax)
