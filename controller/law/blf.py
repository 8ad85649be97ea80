"""BLF robust backstepping law (docs/method.md §5, Eq. 58-64).

    z1 = x1 = eta_tilde,  alpha1 = -c1 z1,  z2 = x2 - alpha1
    Fd_nom = (1/gT) ( -fT + alpha1_dot - c2 z2 - z1/(kb^2 - z1^2) - kr tanh(z2/eps) ),  alpha1_dot = -c1 x2

Guards (the runtime, not the law, decides what to do with the flags): a state at or beyond the barrier
(|z1| >= (1 - BARRIER_GUARD) kb) evaluates the barrier term at the guard radius; |gT| below G_MIN is
replaced by its sign times G_MIN; the demand is saturated at +/- F_CAP. The result is always finite.
"""
from __future__ import annotations

import numba
import numpy as np

BARRIER_GUARD = 1e-3   # relative distance to the barrier at which the term is frozen
G_MIN = 1e-12          # [1/(N s^2)] smallest |gT| used in the division
F_CAP = 1e7            # [N] saturation of the nominal demand

FLAG_BARRIER = 1       # |z1| reached the guard radius (the barrier was reached or crossed)
FLAG_GT = 2            # |gT| below G_MIN or non-finite inputs
FLAG_CAP = 4           # demand saturated at F_CAP


@numba.njit(cache=True)
def divide_by_gain(num, gT, flags):
    """Fd = num / gT with |gT| floored at G_MIN and Fd saturated at +/- F_CAP (flags updated). RT-safe."""
    g = gT
    if abs(g) < G_MIN:
        g = -G_MIN if g <= 0.0 else G_MIN
        flags |= FLAG_GT
    Fd = num / g
    if Fd > F_CAP:
        Fd = F_CAP
        flags |= FLAG_CAP
    elif Fd < -F_CAP:
        Fd = -F_CAP
        flags |= FLAG_CAP
    return Fd, flags


@numba.njit(cache=True)
def blf_law(x1, x2, fT, gT, kb, c1, c2, kr, eps):
    """Nominal differential damper force Fd_nom [N] and a flag word. RT-safe.

    x1 = eta_tilde [-], x2 = eta_dot [1/s], fT [1/s^2], gT [1/(N s^2)], kb [-] residual margin,
    c1 [1/s], c2 [1/s], kr [1/s^2], eps [1/s]."""
    flags = 0
    if not (np.isfinite(x1) and np.isfinite(x2) and np.isfinite(fT) and np.isfinite(gT)):
        return 0.0, FLAG_GT
    z1 = x1
    zg = (1.0 - BARRIER_GUARD) * kb
    if abs(z1) >= zg:
        z1 = zg if z1 > 0.0 else -zg
        flags |= FLAG_BARRIER
    alpha1 = -c1 * x1
    z2 = x2 - alpha1
    alpha1_dot = -c1 * x2
    # barrier term z1/(kb^2 - z1^2), finite by the guard
    barrier = z1 / (kb * kb - z1 * z1)
    num = -fT + alpha1_dot - c2 * z2 - barrier - kr * np.tanh(z2 / eps)
    return divide_by_gain(num, gT, flags)


@numba.njit(cache=True)
def blf_lyapunov(z1, kb):
    """V1 = 1/2 ln(kb^2 / (kb^2 - z1^2)) for |z1| < kb, +inf otherwise. RT-safe."""
    if abs(z1) >= kb:
        return np.inf
    return 0.5 * np.log(kb * kb / (kb * kb - z1 * z1))
