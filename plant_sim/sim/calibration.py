"""Calibration of the disturbance amplitudes to the paper's uncontrolled figures (docs/method.md §9.1).

The uncontrolled plant is linear and the fitted channels (rope-length mismatch delta_L, guide-transient
amplitude kappa) enter linearly, so every case needs only three simulations (base, unit delta_L, unit
kappa); any (delta_L, kappa) is then an exact superposition of the recorded tensions. The fit minimises
the sum of squared log-ratios model/paper over all figures (relative error for Tv, which may be 0), and
the optimum is re-simulated directly to confirm the superposition. Not RT-safe.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy.optimize import least_squares

from plant_sim.sim.cases import case_config
from plant_sim.config import Config
from plant_sim.model.disturbances import DisturbanceParams
from plant_sim.sim.engine import Plant, simulate
from plant_sim.sim.indices import performance_indices
from plant_sim.sim.strategies import Uncontrolled

#: Table 5/6 (nominal UC) and Table 8 (UC J_eta_max across the sensitivity levels), docs/method.md §9.1
PAPER_NOMINAL = {
    "J_eta_max": 0.1380,
    "Tv_s": 3.32,
    "acceleration.J_dT_max_kN": 2.84, "acceleration.J_dT_rms_kN": 1.41,
    "constant.J_dT_max_kN": 5.12, "constant.J_dT_rms_kN": 2.37,
    "deceleration.J_dT_max_kN": 19.51, "deceleration.J_dT_rms_kN": 9.60,
}
PAPER_SENSITIVITY_J_ETA_MAX = {
    "e_0.04": 0.1197, "e_0.08": 0.1461,
    "m_30000": 0.1399, "m_50000": 0.1361,
    "a_0.50": 0.0980, "a_0.80": 0.1604,
    "v_9": 0.1259, "v_11": 0.1241,
}
CASES = ("nominal",) + tuple(PAPER_SENSITIVITY_J_ETA_MAX)
UNIT_DELTA_L = 1e-3
UNIT_KAPPA = 0.1
FIT_PARAMS = ("delta_L", "kappa")


def _series(plant: Plant, record_every: int):
    r = simulate(plant, Uncontrolled(), record_every=record_every)
    return r["t"], r["T1"], r["T2"], r["stage"]


class Basis:
    """Base and unit responses of one case."""

    def __init__(self, cfg: Config, case: str, dist: DisturbanceParams, record_every: int):
        c = case_config(cfg, case)
        self.case = case
        self.record_every = record_every
        self.eta_max = c["safety"]["eta_max"]
        base = replace(dist, delta_L=0.0, kappa=0.0)
        plant = Plant.from_config(c, disturbance=base)
        self.T1s, self.T2s = plant.statics.T1s, plant.statics.T2s
        self.t, T1, T2, self.stage = _series(plant, record_every)
        self.T0 = np.stack([T1, T2])
        _, T1, T2, _ = _series(Plant.from_config(c, disturbance=replace(base, delta_L=UNIT_DELTA_L)), record_every)
        self.TL = np.stack([T1, T2]) - self.T0
        _, T1, T2, _ = _series(Plant.from_config(c, disturbance=replace(base, kappa=UNIT_KAPPA)), record_every)
        self.TK = np.stack([T1, T2]) - self.T0

    def indices(self, delta_L: float, kappa: float) -> dict:
        T = self.T0 + (delta_L / UNIT_DELTA_L) * self.TL + (kappa / UNIT_KAPPA) * self.TK
        eta = (T[0] - T[1]) / (T[0] + T[1])
        eta_s = (self.T1s - self.T2s) / (self.T1s + self.T2s)
        dTd = (T[0] - self.T1s) - (T[1] - self.T2s)
        return performance_indices(self.t, eta, eta - eta_s, dTd, self.stage, self.eta_max)


def nominal_figures(nom: dict) -> dict:
    """The nominal-case calibration figures of one run's indices, keyed like PAPER_NOMINAL."""
    out = {"J_eta_max": nom["J_eta_max"], "Tv_s": nom["Tv_s"]}
    for stage in ("acceleration", "constant", "deceleration"):
        for k in ("J_dT_max_kN", "J_dT_rms_kN"):
            out[f"{stage}.{k}"] = nom["stages"][stage][k]
    return out


def figures(bases: dict, delta_L: float, kappa: float) -> dict:
    """Model values of every calibration figure, keyed like PAPER_NOMINAL / 'J_eta_max@<case>'."""
    out = nominal_figures(bases["nominal"].indices(delta_L, kappa))
    for case in PAPER_SENSITIVITY_J_ETA_MAX:
        out[f"J_eta_max@{case}"] = bases[case].indices(delta_L, kappa)["J_eta_max"]
    return out


def paper_figures() -> dict:
    out = dict(PAPER_NOMINAL)
    out.update({f"J_eta_max@{c}": v for c, v in PAPER_SENSITIVITY_J_ETA_MAX.items()})
    return out


def residuals(model: dict, paper: dict) -> np.ndarray:
    r = []
    for k, p in paper.items():
        m = model[k]
        if k == "Tv_s":
            r.append((m - p) / p)
        else:
            r.append(math.log(max(m, 1e-9) / p))
    return np.array(r)


def _basis_job(args):
    cfg, case, record_every = args
    d = cfg["disturbance"]
    dist = DisturbanceParams(d["delta_L"], d["A_w"], d["lambda_w"], d["kappa"], d["omega_g"], d["tau_g"],
                             d["kappa_rel_t1"], d["kappa_rel_t2"])
    return case, Basis(cfg, case, dist, record_every)


def build_bases(cfg: Config, record_every: int = 5, progress=None, jobs: int = 2) -> dict:
    """Base and unit responses of every calibration case, `jobs` cases in parallel."""
    from concurrent.futures import ProcessPoolExecutor

    bases = {}
    with ProcessPoolExecutor(max_workers=max(1, jobs)) as pool:
        for case, b in pool.map(_basis_job, [(cfg, c, record_every) for c in CASES]):
            bases[case] = b
            if progress:
                progress(case)
    return bases


#: objectives: "all" weighs every figure equally; "eta" fits only the imbalance figures (J_eta_max of
#: every case and Tv), leaving the dTd stage figures as pure predictions
OBJECTIVES = ("all", "eta")


def objective_figures(objective: str) -> dict:
    paper = paper_figures()
    if objective == "all":
        return paper
    if objective == "eta":
        return {k: v for k, v in paper.items() if k.startswith("J_eta_max") or k == "Tv_s"}
    raise ValueError(f"objective {objective!r}: allowed {', '.join(OBJECTIVES)}")


def fit(bases: dict, starts=None, objective: str = "eta") -> tuple[np.ndarray, dict]:
    """Least squares over (delta_L, kappa) from several starts; returns best theta and its figures."""
    paper = objective_figures(objective)
    lo = np.array([-0.01, -5.0])
    hi = np.array([0.01, 5.0])
    starts = starts or [(-1e-3, -0.5), (-1e-3, 0.5), (1e-3, -0.5), (1e-3, 0.5), (0.0, 1.0), (0.0, -1.0)]
    best = None
    for s0 in starts:
        res = least_squares(lambda th: residuals(figures(bases, th[0], th[1]), paper), np.array(s0),
                            bounds=(lo, hi), x_scale=np.array([1e-3, 0.1]), diff_step=1e-3)
        if best is None or res.cost < best.cost:
            best = res
    return best.x, figures(bases, best.x[0], best.x[1])


def calibrate_report(cfg: Config, bases: dict, verify: bool = True, objective: str = "eta") -> dict:
    """Fit, then report every figure (paper, model, relative error, whether it was fitted) and,
    optionally, confirm the superposition by simulating the optimum directly."""
    theta, fig = fit(bases, objective=objective)
    fitted = objective_figures(objective)
    paper = paper_figures()
    rows = [{"figure": k, "paper": paper[k], "model": fig[k], "rel_err": (fig[k] - paper[k]) / paper[k],
             "fitted": k in fitted} for k in paper]
    res = residuals(fig, paper)
    d = cfg["disturbance"]
    report = {
        "objective": objective,
        "fitted": {"delta_L": float(theta[0]), "kappa": float(theta[1])},
        "fixed": {"A_w": d["A_w"], "lambda_w": d["lambda_w"], "omega_g": d["omega_g"], "tau_g": d["tau_g"]},
        "figures": rows,
        "rms_log_residual": float(np.sqrt(np.mean(res ** 2))),
        "record_every": next(iter(bases.values())).record_every,
    }
    if verify:
        c = cfg.with_overrides({"disturbance.delta_L": float(theta[0]), "disturbance.kappa": float(theta[1])})
        ind = simulate(Plant.from_config(c), Uncontrolled(), record_every=5).indices
        sup = bases["nominal"].indices(theta[0], theta[1])
        report["superposition_rel_err"] = float(max(abs(ind[k] - sup[k]) / abs(sup[k])
                                                    for k in ("J_eta_max", "J_dT_max_kN", "J_dT_rms_kN")))
    return report
