"""Performance and feasibility indices (docs/method.md §8), computed from uniformly sampled time series.

Integrals use the rectangle rule over samples spaced dt_s on [0, tf) (the sample at tf is excluded),
which is exact for the piecewise-constant signals of a fixed-step simulation recorded every step.
Not RT-safe (vectorised numpy over whole series).
"""
from __future__ import annotations

import numpy as np

from plant_sim.model.profile import STAGE_NAMES


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else 0.0


def _peak(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if x.size else 0.0


def performance_indices(t: np.ndarray, eta: np.ndarray, eta_tilde: np.ndarray, dTd: np.ndarray,
                        stage: np.ndarray, eta_max: float) -> dict:
    """J_eta_max, Ms, Tv_s, J_eta_tilde_rms, J_dT_max_kN, J_dT_rms_kN, and per stage
    {J_dT_max_kN, J_dT_rms_kN} (results schema hoist-results/1). t [s] uniform, dTd [N]."""
    dt_s = float(t[1] - t[0]) if t.size > 1 else 0.0
    sel = slice(0, t.size - 1) if t.size > 1 else slice(0, t.size)
    eta_c, etat_c, dTd_c, stage_c = eta[sel], eta_tilde[sel], dTd[sel], stage[sel]
    J_eta_max = _peak(eta_c)
    out = {
        "J_eta_max": J_eta_max,
        # Ms = eta_max - J_eta_max
        "Ms": eta_max - J_eta_max,
        # Tv = int 1{|eta| >= eta_max} dt
        "Tv_s": float(np.count_nonzero(np.abs(eta_c) >= eta_max) * dt_s),
        "J_eta_tilde_rms": _rms(etat_c),
        "J_dT_max_kN": _peak(dTd_c) / 1e3,
        "J_dT_rms_kN": _rms(dTd_c) / 1e3,
        "stages": {},
    }
    for k, name in enumerate(STAGE_NAMES):
        m = stage_c == k
        out["stages"][name] = {"J_dT_max_kN": _peak(dTd_c[m]) / 1e3, "J_dT_rms_kN": _rms(dTd_c[m]) / 1e3}
    return out


def reduction_rate(J_uc: float, J_c: float) -> float:
    """R_J = (J_UC - J_C) / J_UC * 100 [%]."""
    return (J_uc - J_c) / J_uc * 100.0 if J_uc != 0.0 else float("nan")


def margin(eta: np.ndarray, eta_max: float) -> np.ndarray:
    """Instantaneous margin ms(t) = eta_max - |eta(t)|."""
    return eta_max - np.abs(eta)
