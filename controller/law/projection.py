"""Projection of the nominal differential force onto the attainable interval (docs/method.md §4.4, Eq. 32).

    Fd_a* = clip(Fd_nom, Dmin, Dmax)                                                 (Eq. 32)
    e_Fa  = Fd_a* - Fd_nom                                   projection error [N]

D = [Dmin, Dmax] is the attainable differential-force interval of Eq. 30-31
(:func:`controller.law.attainable.differential_bounds`). All forces in N.

Decisions (docs/actuator-layer.md, section "Decisions"):

* Non-finite nominal force (NaN, +-inf). The control law has failed upstream; the projection then
  behaves as if no differential force were requested: Fd_nom is replaced by 0 N, 0 is projected onto
  D and e_Fa = Fd_a* - 0, so the identity Fd_a* = Fd_nom_used + e_Fa (Eq. 52) still holds for the value
  actually used and every output is finite. :func:`project_flagged` reports the substitution
  (flag bit 1) so the supervisor can trip; :func:`project` applies the same substitution silently.
  +-inf is not saturated to Dmax/Dmin because e_Fa would then be infinite (or ~1e308) and poison any
  integrator fed by it.
* A NaN bound imposes no constraint on its side (the comparison is false); flag bit 2. Bounds produced
  by :func:`controller.law.attainable.differential_bounds` are never NaN.
* Inverted bounds (Dmin > Dmax, a caller error or rounding): the upper bound is applied last, so the
  result is Dmax; flag bit 2.

All kernels are ``@numba.njit(cache=True)``, scalar in / scalar (tuple) out, no allocation, no
exceptions. RT-safe once compiled (the first call compiles or loads the on-disk cache).
"""

from __future__ import annotations

import sys

import numba

__all__ = ["DBL_MAX", "clip", "sat_finite", "project", "project_flagged"]

DBL_MAX = sys.float_info.max  # largest finite float64; used to saturate overflow to a finite value

PROJ_OK = 0
PROJ_NONFINITE_NOMINAL = 1  # Fd_nom was NaN or +-inf and was replaced by 0 N
PROJ_INVALID_BOUNDS = 2  # a bound was NaN or Dmin > Dmax


@numba.njit(cache=True)
def clip(v, lo, hi):
    """min(max(v, lo), hi) [same unit as v]. RT-safe.

    A NaN bound is ignored (its comparison is false); if lo > hi the result is hi. A NaN v is returned
    unchanged (callers sanitise v first).
    """
    if v < lo:
        v = lo
    if v > hi:
        v = hi
    return v


@numba.njit(cache=True)
def sat_finite(v):
    """v saturated to the finite float64 range: NaN -> 0.0, +-inf -> +-DBL_MAX. RT-safe.

    Used on outputs only, where it changes nothing for results that did not overflow.
    """
    if v != v:
        return 0.0
    if v > DBL_MAX:
        return DBL_MAX
    if v < -DBL_MAX:
        return -DBL_MAX
    return v


@numba.njit(cache=True)
def project_flagged(Fd_nom, Dmin, Dmax):
    """Eq. 32 with fault reporting. RT-safe.

    Fd_nom  nominal differential force from the control law [N]
    Dmin    lower bound of the attainable differential force, Eq. 30 [N]
    Dmax    upper bound, Eq. 31 [N]
    Returns (Fd_a, e_Fa, flag):
        Fd_a  projected (attainable) differential force Fd_a* [N], in [Dmin, Dmax] for valid bounds
        e_Fa  projection error Fd_a* - Fd_nom_used [N]
        flag  0 ok; bit 1 (value 1): Fd_nom was non-finite and was replaced by 0 N;
              bit 2 (value 2): a bound was NaN or Dmin > Dmax.
    Finite outputs for any inputs.
    """
    flag = PROJ_OK
    if not (Fd_nom - Fd_nom == 0.0):  # NaN or +-inf (inf - inf is NaN)
        Fd_nom = 0.0
        flag |= PROJ_NONFINITE_NOMINAL
    if not (Dmin <= Dmax):  # NaN bound or inverted interval
        flag |= PROJ_INVALID_BOUNDS
    # Eq. 32: Fd_a* = clip(Fd_nom, Dmin, Dmax)
    Fd_a = sat_finite(clip(Fd_nom, Dmin, Dmax))
    # projection error e_Fa = Fd_a* - Fd_nom
    e_Fa = sat_finite(Fd_a - Fd_nom)
    return Fd_a, e_Fa, flag


@numba.njit(cache=True)
def project(Fd_nom, Dmin, Dmax):
    """Eq. 32: (Fd_a*, e_Fa) = (clip(Fd_nom, Dmin, Dmax), Fd_a* - Fd_nom) [N, N]. RT-safe.

    Same arguments and conventions as :func:`project_flagged` (non-finite Fd_nom -> 0 N) without the
    flag.
    """
    Fd_a, e_Fa, _ = project_flagged(Fd_nom, Dmin, Dmax)
    return Fd_a, e_Fa
