"""The disturbance-set x strategy matrix of `hoistctl reproduce` (results.json `matrix`, docs/opd-search.md).

Every strategy on the nominal case of every disturbance set in MATRIX_SETS, with J_eta_max, Ms, Tv and the
stage-wise dT; for the MRD laws also the share of time the demand lay outside the attainable set (the
projection active, |e_Fa| > eps_p: Rp of docs/method.md §8) and the worst instant t* = argmax |eta|: whether
the law's demand was outside the attainable set there (actuator-bound), the applied currents and the
realised differential force. Per set, the summary names the laws that were actuator-bound at their worst
instant together and the laws that tie (J_eta_max within TIE_TOL). Not RT-safe.
"""
from __future__ import annotations

import numpy as np

MATRIX_SETS = ("config", "paper-fit", "paper-fit-dT", "no-creep")
TIE_TOL = 1e-4


def worst_instant(data: dict, eps_p: float | None) -> dict:
    """The worst instant of one run's recorded series (the sample at tf excluded, as the indices do):
    t_s, eta, applied currents I1_A, I2_A, realised dF_kN = (Fm1 - Fm2)/1e3 and, for a law (e_Fa
    recorded), actuator_bound = |e_Fa(t*)| > eps_p and demand_outside_pct."""
    n = max(data["t"].size - 1, 1)
    k = int(np.argmax(np.abs(data["eta"][:n])))
    out = {"t_s": float(data["t"][k]), "eta": float(data["eta"][k]), "I1_A": float(data["I1"][k]),
           "I2_A": float(data["I2"][k]), "dF_kN": float((data["Fm1"][k] - data["Fm2"][k]) / 1e3)}
    if "e_Fa" in data and eps_p is not None:
        out["actuator_bound"] = bool(abs(data["e_Fa"][k]) > eps_p)
        out["demand_outside_pct"] = float(100.0 * np.mean(np.abs(data["e_Fa"][:n]) > eps_p))
        out["Fd_nom_kN"] = float(data["Fd_nom"][k] / 1e3)
    return out


def matrix_entry(indices: dict, worst: dict) -> dict:
    """One cell of the matrix: the indices the issue asks for and the worst instant."""
    return {"J_eta_max": indices["J_eta_max"], "Ms": indices["Ms"], "Tv_s": indices["Tv_s"],
            "stages": {s: {k: v[k] for k in ("J_dT_max_kN", "J_dT_rms_kN")} for s, v in indices["stages"].items()},
            "demand_outside_pct": worst.get("demand_outside_pct"), "worst": worst}


def summarise(cells: dict) -> dict:
    """Per set: the laws actuator-bound at their worst instant, and the groups of strategies that tie."""
    bound_laws = sorted(s for s, c in cells.items() if c.get("worst", {}).get("actuator_bound"))
    names = sorted(cells, key=lambda s: cells[s]["J_eta_max"])
    ties, group = [], [names[0]] if names else []
    for a, b in zip(names, names[1:]):
        if abs(cells[b]["J_eta_max"] - cells[a]["J_eta_max"]) <= TIE_TOL:
            group.append(b)
        else:
            if len(group) > 1:
                ties.append(group)
            group = [b]
    if len(group) > 1:
        ties.append(group)
    best = names[0] if names else None
    return {"actuator_bound_at_worst": bound_laws, "ties": ties, "best": best,
            "tie_tolerance": TIE_TOL}


def build_matrix(cells_by_set: dict, bounds: dict | None = None) -> dict:
    """results.json `matrix`: {set: {"runs": {strategy: cell}, "summary": ..., "bound": ... or None}}."""
    out = {}
    for name, cells in cells_by_set.items():
        entry = {"runs": cells, "summary": summarise(cells)}
        b = (bounds or {}).get(name)
        entry["bound"] = b
        if b is not None:
            entry["summary"]["margin_to_bound"] = {s: c["J_eta_max"] - b["J_eta_max_bound"] for s, c in cells.items()}
        out[name] = entry
    return out
