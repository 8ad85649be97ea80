"""Actuator feasibility indices (docs/method.md §8) of a closed-loop run. Not RT-safe (whole series)."""
from __future__ import annotations

import numpy as np


def _rms(x):
    return float(np.sqrt(np.mean(np.square(x)))) if x.size else 0.0


def actuator_indices(data: dict, eta_max: float, Imax: float, eps_p: float) -> dict:
    """Rp_pct, Ms_p, I_max_A [2], I_rms_A [2], I_rmse_A [2], sat_pct [2], proj_peak_kN, proj_rms_kN,
    dF_err_peak_kN, dF_rmse_kN (results schema actuator block), plus counters of the guard flags.

    * Projection activation chi_p = 1 when |e_Fa| > eps_p (eps_p of docs/method.md §8, in N here);
      Rp = 100/tf int chi_p dt; Ms_p = min over projection samples of eta_max - |eta| (None if never).
    * Current tracking error: commanded minus applied current; saturation ratio: share of time the
      command is at Imax (the upper limit binds).
    * Differential realised-force error e_Fr = (Fm1 - Fm2) - (F1* - F2*) (Eq. 35-37).
    """
    sel = slice(0, max(data["t"].size - 1, 1))
    eFa = data["e_Fa"][sel]
    eta = data["eta"][sel]
    chi_p = np.abs(eFa) > eps_p
    I = [data["I1"][sel], data["I2"][sel]]
    Ic = [data["I1_cmd"][sel], data["I2_cmd"][sel]]
    e_Fr = (data["Fm1"][sel] - data["Fm2"][sel]) - (data["F1_star"][sel] - data["F2_star"][sel])
    lflags = data["law_flags"][sel].astype(np.int64)
    aflags = data["act_flags"][sel].astype(np.int64)
    return {
        "Rp_pct": float(100.0 * np.mean(chi_p)),
        "Ms_p": float(np.min(eta_max - np.abs(eta[chi_p]))) if np.any(chi_p) else None,
        "I_max_A": [float(np.max(x)) for x in I],
        "I_rms_A": [_rms(x) for x in I],
        "I_rmse_A": [_rms(c - x) for c, x in zip(Ic, I)],
        "sat_pct": [float(100.0 * np.mean(c >= Imax * (1 - 1e-9))) for c in Ic],
        "proj_peak_kN": float(np.max(np.abs(eFa)) / 1e3),
        "proj_rms_kN": _rms(eFa) / 1e3,
        "dF_err_peak_kN": float(np.max(np.abs(e_Fr)) / 1e3),
        "dF_rmse_kN": _rms(e_Fr) / 1e3,
        "Fd_nom_peak_kN": float(np.max(np.abs(data["Fd_nom"][sel])) / 1e3),
        "barrier_guard_pct": float(100.0 * np.mean((lflags & 1) != 0)),
        "demand_cap_pct": float(100.0 * np.mean((lflags & 4) != 0)),
        "empty_set_pct": float(100.0 * np.mean((aflags & 3) != 0)),
        "gT_min": float(np.min(data["gT"][sel])),
        "gT_max": float(np.max(data["gT"][sel])),
    }
