"""SMC-MRD law (spec §7.2) on the same actuator chain: no barrier term.

    s = eta_hat_dot + lambda_s eta_hat
    Fd_SMC = (1/gT) ( -fT - lambda_s eta_hat_dot - k_s1 s - k_s2 s / (|s| + eps_s) )
"""
from __future__ import annotations

import numba
import numpy as np

from .blf import F_CAP, FLAG_CAP, FLAG_GT, G_MIN


@numba.njit(cache=True)
def smc_law(x1, x2, fT, gT, lambda_s, k_s1, k_s2, eps_s):
    """Fd_SMC [N] and a flag word (FLAG_GT, FLAG_CAP as in blf). RT-safe.
    x1 = eta_hat (dynamic deviation) [-], x2 = its rate [1/s]."""
    if not (np.isfinite(x1) and np.isfinite(x2) and np.isfinite(fT) and np.isfinite(gT)):
        return 0.0, FLAG_GT
    flags = 0
    s = x2 + lambda_s * x1
    num = -fT - lambda_s * x2 - k_s1 * s - k_s2 * s / (abs(s) + eps_s)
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
