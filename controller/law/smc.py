"""SMC-MRD law (docs/method.md §7.2) on the same actuator chain: no barrier term.

    s = eta_hat_dot + lambda_s eta_hat
    Fd_SMC = (1/gT) ( -fT - lambda_s eta_hat_dot - k_s1 s - k_s2 s / (|s| + eps_s) )
"""
from __future__ import annotations

import numba
import numpy as np

from controller.law.blf import FLAG_GT, divide_by_gain


@numba.njit(cache=True)
def smc_law(x1, x2, fT, gT, lambda_s, k_s1, k_s2, eps_s):
    """Fd_SMC [N] and a flag word (FLAG_GT, FLAG_CAP as in blf). RT-safe.
    x1 = eta_hat (dynamic deviation) [-], x2 = its rate [1/s]."""
    if not (np.isfinite(x1) and np.isfinite(x2) and np.isfinite(fT) and np.isfinite(gT)):
        return 0.0, FLAG_GT
    flags = 0
    s = x2 + lambda_s * x1
    num = -fT - lambda_s * x2 - k_s1 * s - k_s2 * s / (abs(s) + eps_s)
    return divide_by_gain(num, gT, flags)
