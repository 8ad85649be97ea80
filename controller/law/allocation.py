"""Allocation of the attainable differential force to the two MRDs (docs/method.md §4.4, Eq. 33), closed form.

    (F1*, F2*) = argmin  J = wc (F1 + F2)^2 + wu (F1^2 + F2^2)                        (Eq. 33)
                 s.t.    F1 - F2 = Fd_a*,   F_i in [F_i,min, F_i,max]

Derivation. Substitute the equality, F1 = Fd_a* + F2 (Fd := Fd_a*)::

    J(F2)   = wc (Fd + 2 F2)^2 + wu ((Fd + F2)^2 + F2^2)
    J'(F2)  = 4 wc (Fd + 2 F2) + 2 wu (Fd + 2 F2) = (4 wc + 2 wu)(Fd + 2 F2)
    J''(F2) = 4 (2 wc + wu)

For wc >= 0, wu > 0 we have 2 wc + wu > 0, so J is strictly convex in F2 and its unconstrained
minimiser is F2 = -Fd / 2 (F1 = Fd / 2, F1 + F2 = 0) for every such weight pair: both terms of J are
minimised by the same symmetric split, so the weights scale J but never move its minimiser. The box
constraints become one interval for F2::

    F2 in [lo, hi],   lo = max(F2,min, F1,min - Fd),   hi = min(F2,max, F1,max - Fd)

non-empty iff Fd in D = [F1,min - F2,max, F1,max - F2,min] (Eq. 30-31). A strictly convex function of one
variable restricted to an interval is minimised by projecting its unconstrained minimiser onto the
interval, hence F2* = clip(-Fd/2, lo, hi), F1* = Fd + F2*. KKT: F1* + F2* = 0 if F2* is interior,
F1* + F2* >= 0 at F2* = lo, F1* + F2* <= 0 at F2* = hi (J'(F2) has the sign of F1 + F2).

Robustness. Fd_a* slightly outside D (rounding in Eq. 30-32) would make [lo, hi] empty. The kernel first
clips Fd into D (a no-op for Fd in D), then clips F2 and F1 into their own boxes, so the box
constraints hold exactly in floating point and the equality holds to rounding. A Fd_a* further
outside D (caller error) is thereby projected onto D. A non-finite Fd_a* is treated as 0 N (as in
controller.law.projection). NaN bounds impose no constraint on their side. Outputs are finite.

Units: forces [N]; wc, wu dimensionless weights (unused by the closed form, accepted for fidelity to
Eq. 33; preconditions wc >= 0, wu > 0 are not checked on the RT path).

RT-safe once compiled (``@numba.njit(cache=True)``, no allocation, no exceptions).
"""

from __future__ import annotations

import numba

from controller.law.projection import clip, sat_finite

__all__ = ["allocate", "allocation_cost"]


@numba.njit(cache=True)
def allocation_cost(F1, F2, wc, wu):
    """Eq. 33 objective J = wc (F1 + F2)^2 + wu (F1^2 + F2^2) [N^2 weighted]. RT-safe."""
    S = F1 + F2
    return wc * S * S + wu * (F1 * F1 + F2 * F2)


@numba.njit(cache=True)
def allocate(Fd_a, F1min, F1max, F2min, F2max, wc, wu):
    """Closed-form solution of Eq. 33. RT-safe.

    Fd_a          attainable differential force Fd_a* (Eq. 32) [N]
    F1min, F1max  attainable force interval of MRD 1 (Eq. 29) [N]
    F2min, F2max  attainable force interval of MRD 2 [N]
    wc, wu        weights of the common-mode and effort terms (wc >= 0, wu > 0) [-]
    Returns (F1*, F2*) [N]: F_i* in [F_i,min, F_i,max] exactly, F1* - F2* = Fd_a* to rounding when
    Fd_a* is in D (otherwise = the nearest end of D).
    """
    Fd = Fd_a
    if not (Fd - Fd == 0.0):  # NaN or +-inf
        Fd = 0.0
    # Eq. 30-31; clip Fd into D so that [lo, hi] below is non-empty (up to rounding)
    Fd = clip(Fd, F1min - F2max, F1max - F2min)
    # feasible interval of F2 after substituting F1 = Fd + F2
    lo = F2min
    if F1min - Fd > lo:
        lo = F1min - Fd
    hi = F2max
    if F1max - Fd < hi:
        hi = F1max - Fd
    # unconstrained minimiser of J(F2): (4 wc + 2 wu)(Fd + 2 F2) = 0  =>  F2 = -Fd / 2
    F2 = -0.5 * Fd
    # projection onto [lo, hi] (hi wins if rounding left lo > hi), then onto the F2 box itself
    F2 = clip(clip(F2, lo, hi), F2min, F2max)
    # equality constraint F1 - F2 = Fd, kept inside the F1 box
    F1 = clip(Fd + F2, F1min, F1max)
    return sat_finite(F1), sat_finite(F2)
