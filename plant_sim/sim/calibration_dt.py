"""The Table-6-faithful fit (`hoistctl calibrate --objective dT`, docs/disturbance-model.md "paper-fit-dT").

Fits the oscillatory channel -- the guide-contact transients, with an amplitude per shaft position of the
stage switch (kappa at the start, kappa * kappa_rel_t1 at t1, kappa * kappa_rel_t2 at t2 and the stop) and
the ring-down (omega_g, tau_g) chosen from a grid -- to the six uncontrolled stage-wise dT figures of
Table 6 (peak and RMS in acceleration, constant speed, deceleration). The run-out channel keeps the
configuration's amplitude: at kp = 1e4 N/m it gives ~12 N per mm (measured), nothing a fit can use. The
rope-length creep delta_L is not free: it is bounded by what the constant-speed stage allows,

    |delta_L| <= P_c / max_{t in constant, t <= t2 - T_w} |dTd_L(t)|            (creep bound)

with P_c = 5.12 kN the paper's UC constant-speed peak, dTd_L the response per unit delta_L (quasi-static,
kp delta_L s(t), growing with s) and T_w = 2 pi / omega_g the period of the oscillatory part: within the
last period before t2 the zero-mean oscillation takes the sign of the creep at least once, so the creep
there cannot exceed the stage's peak. The uncontrolled plant is linear in delta_L and in the three
transient amplitudes, so one case needs a base run, a unit delta_L run and three unit-transient runs per
(omega_g, tau_g) grid point; every candidate is an exact superposition. Least squares on the log ratios
model/paper from seeded starts (scipy.optimize, offline only). Not RT-safe.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from scipy.optimize import least_squares

from plant_sim.config import Config
from plant_sim.model.disturbances import DisturbanceParams
from plant_sim.sim.cases import case_config
from plant_sim.sim.engine import Plant, simulate
from plant_sim.sim.indices import performance_indices
from plant_sim.sim.strategies import Uncontrolled

#: Table 6, uncontrolled: stage-wise J_dT max / RMS [kN] (docs/method.md §9.1)
DT_FIGURES = {
    "acceleration.J_dT_max_kN": 2.84, "acceleration.J_dT_rms_kN": 1.41,
    "constant.J_dT_max_kN": 5.12, "constant.J_dT_rms_kN": 2.37,
    "deceleration.J_dT_max_kN": 19.51, "deceleration.J_dT_rms_kN": 9.60,
}
#: Table 5, uncontrolled: the imbalance figures the dT fit predicts (not fitted)
PAPER_UC_ETA = {"J_eta_max": 0.138, "Tv_s": 3.32}
#: ring-down grid of the guide contact: omega_g [rad/s] x tau_g [s]
OMEGA_GRID = (1.0, 2.0, 5.0)
TAU_GRID = (2.0, 4.0, 8.0, 16.0)
UNIT_DELTA_L = 1e-3
UNIT_KAPPA = 0.1
SEED = 17
TOLERANCE = 0.10
#: fitted parameters and their boxes: delta_L within the creep bound (set per grid point), the rest the
#: configuration's allowed ranges
FIT_PARAMS = ("delta_L", "kappa", "kappa_rel_t1", "kappa_rel_t2")
KAPPA_BOX = 5.0
REL_BOX = 20.0


def _tensions(plant: Plant, record_every: int):
    r = simulate(plant, Uncontrolled(), record_every=record_every)
    return np.stack([r["T1"], r["T2"]]), r["t"], r["stage"]


class DTBasis:
    """Base, unit delta_L, and per (omega_g, tau_g) the unit transient responses of each switch group
    (start; t1; t2 and stop) of the nominal case."""

    def __init__(self, cfg: Config, omegas=OMEGA_GRID, taus=TAU_GRID, record_every: int = 5, progress=None):
        c = case_config(cfg, "nominal")
        d = c["disturbance"]
        self.cfg = c
        self.A_w = d["A_w"]
        self.lambda_w = d["lambda_w"]
        self.record_every = record_every
        self.eta_max = c["safety"]["eta_max"]
        zero = DisturbanceParams(0.0, d["A_w"], d["lambda_w"], 0.0, d["omega_g"], d["tau_g"], 0.0, 0.0)
        tick = progress or (lambda *_: None)
        plant = Plant.from_config(c, disturbance=zero)
        self.T1s, self.T2s = plant.statics.T1s, plant.statics.T2s
        self.profile = plant.profile
        self.T0, self.t, self.stage = _tensions(plant, record_every)
        tick("base")
        T, _, _ = _tensions(Plant.from_config(c, disturbance=replace(zero, delta_L=UNIT_DELTA_L)), record_every)
        self.TL = T - self.T0
        tick("delta_L")
        self.rings = {}
        for om in omegas:
            for tau in taus:
                units = []
                prev = self.T0
                for rel in ((0.0, 0.0), (1.0, 0.0), (1.0, 1.0)):
                    dist = replace(zero, kappa=UNIT_KAPPA, omega_g=om, tau_g=tau, kappa_rel_t1=rel[0], kappa_rel_t2=rel[1])
                    T, _, _ = _tensions(Plant.from_config(c, disturbance=dist), record_every)
                    units.append(T - prev)
                    prev = T
                    tick("kappa")
                self.rings[(om, tau)] = units

    def creep_bound(self, omega_g: float, peak_constant_kN: float = DT_FIGURES["constant.J_dT_max_kN"]) -> dict:
        """The largest |delta_L| the constant-speed stage allows (module docstring), with its terms."""
        pr = self.profile
        T_w = 2.0 * math.pi / omega_g
        sel = (self.stage == 1) & (self.t <= pr.t2 - T_w)
        g = float(np.max(np.abs((self.TL[0] - self.TL[1])[sel]))) / UNIT_DELTA_L
        return {"delta_L_max": peak_constant_kN * 1e3 / g, "P_c_kN": peak_constant_kN, "T_w_s": T_w,
                "dTd_per_delta_L_kN": g / 1e3, "t_eval_s": float(pr.t2 - T_w)}

    def tensions(self, delta_L: float, kappa: float, rel_t1: float, rel_t2: float, ring: tuple) -> np.ndarray:
        """T1, T2 [N] (2, n) of a parameter point, by superposition."""
        u0, u1, u2 = self.rings[ring]
        k = kappa / UNIT_KAPPA
        return self.T0 + (delta_L / UNIT_DELTA_L) * self.TL + k * (u0 + rel_t1 * u1 + rel_t2 * u2)

    def indices(self, delta_L: float, kappa: float, rel_t1: float, rel_t2: float, ring: tuple) -> dict:
        T = self.tensions(delta_L, kappa, rel_t1, rel_t2, ring)
        eta = (T[0] - T[1]) / (T[0] + T[1])
        eta_s = (self.T1s - self.T2s) / (self.T1s + self.T2s)
        dTd = (T[0] - self.T1s) - (T[1] - self.T2s)
        return performance_indices(self.t, eta, eta - eta_s, dTd, self.stage, self.eta_max)


def stage_figures(ind: dict) -> dict:
    """The six Table-6 figures of one run's indices, keyed like DT_FIGURES."""
    return {f"{s}.{k}": ind["stages"][s][k] for s in ("acceleration", "constant", "deceleration")
            for k in ("J_dT_max_kN", "J_dT_rms_kN")}


def _residuals(fig: dict) -> np.ndarray:
    return np.array([math.log(max(fig[k], 1e-9) / p) for k, p in DT_FIGURES.items()])


def fit_dt(basis: DTBasis, n_starts: int = 4) -> dict:
    """Least squares of the log ratios over FIT_PARAMS for every ring-down grid point, from n_starts
    seeded starts each; delta_L within that point's creep bound. Returns the best point, its figures,
    residuals, the creep bound and the cost of every grid point."""
    rng = np.random.default_rng(SEED)
    best = None
    grid = []
    for ring in basis.rings:
        bound = basis.creep_bound(ring[0])
        dl = bound["delta_L_max"]
        lo = np.array([-dl, -KAPPA_BOX, -REL_BOX, -REL_BOX])
        hi = -lo

        def res(th, ring=ring):
            return _residuals(stage_figures(basis.indices(th[0], th[1], th[2], th[3], ring)))
        ring_best = None
        for _ in range(n_starts):
            x0 = np.array([rng.uniform(-dl, dl), rng.uniform(-1.0, 1.0), rng.uniform(-3, 3), rng.uniform(-3, 3)])
            r = least_squares(res, x0, bounds=(lo, hi), x_scale=np.array([1e-4, 0.1, 1.0, 1.0]), diff_step=1e-3)
            if ring_best is None or r.cost < ring_best.cost:
                ring_best = r
        grid.append({"omega_g": ring[0], "tau_g": ring[1], "cost": float(ring_best.cost)})
        if best is None or ring_best.cost < best[0].cost:
            best = (ring_best, ring, bound)
    r, ring, bound = best
    dL, kappa, rel1, rel2 = (float(v) for v in r.x)
    ind = basis.indices(dL, kappa, rel1, rel2, ring)
    fig = stage_figures(ind)
    rows = [{"figure": k, "paper": p, "model": fig[k], "rel_err": (fig[k] - p) / p, "fitted": True}
            for k, p in DT_FIGURES.items()]
    rows += [{"figure": k, "paper": p, "model": ind[k], "rel_err": (ind[k] - p) / p, "fitted": False}
             for k, p in PAPER_UC_ETA.items()]
    return {"objective": "dT",
            "fitted": {"delta_L": dL, "kappa": kappa, "kappa_rel_t1": rel1, "kappa_rel_t2": rel2,
                       "omega_g": ring[0], "tau_g": ring[1]},
            "fixed": {"A_w": basis.A_w, "lambda_w": basis.lambda_w},
            "creep_bound": bound, "delta_L_at_bound": abs(dL) >= 0.999 * bound["delta_L_max"],
            "figures": rows, "max_abs_rel_err_fitted": max(abs(x["rel_err"]) for x in rows if x["fitted"]),
            "within_tolerance": all(abs(x["rel_err"]) <= TOLERANCE for x in rows if x["fitted"]),
            "rms_log_residual": float(np.sqrt(np.mean(_residuals(fig) ** 2))), "grid": grid,
            "seed": SEED, "starts_per_grid_point": n_starts, "record_every": basis.record_every}


def verify_dt(cfg: Config, report: dict) -> float:
    """Re-simulate the fitted point directly; the largest relative deviation of the six figures from
    the superposition."""
    f = report["fitted"]
    c = cfg.with_overrides({f"disturbance.{k}": float(v) for k, v in f.items()})
    ind = simulate(Plant.from_config(c), Uncontrolled(), record_every=report["record_every"]).indices
    direct = stage_figures(ind)
    sup = {x["figure"]: x["model"] for x in report["figures"] if x["fitted"]}
    return float(max(abs(direct[k] - sup[k]) / abs(sup[k]) for k in sup))
