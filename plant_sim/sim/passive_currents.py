"""The best passive setting of the MRDs: constant coil currents (I1, I2) that minimise J_eta_max over the
configured trip (the degraded mode of the service, docs/interlocks.md "Degraded modes"), or over the worst
of that trip and the same trip stopped by the PLC at given instants (a FAULT makes the PLC stop the hoist:
the jerk-limited controlled stop of plant_sim/model/controlled_stop.py).

The plant is the CAN-attached plant's (plant_sim/hil/can_node.py): the Galerkin model with the MRD
forward model (docs/method.md §3, §4.1) and the current-driver model (§4.5), integrated by
`galerkin.advance_mrd` with the commands (I1, I2) held from t = 0, the drivers starting at 0 A. The search
is coarse to fine like the OPD search (plant_sim/sim/opd.py, docs/opd-search.md): level 0 evaluates a
uniform (n0 + 1) x (n0 + 1) grid over [0, Imax]^2; every further level a grid `refine` times finer over
+/- half a previous step around the best point so far (the cell the optimum lies in when J_eta_max is
unimodal at that scale), down to `step_A`. It finds the grid optimum provided J_eta_max(I1, I2) is
unimodal at the coarse scale (the evaluated points are returned so that can be
checked). Not RT-safe.
"""
from __future__ import annotations

import math
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from plant_sim.config import Config
from plant_sim.model import galerkin as gk
from plant_sim.model.profile import P_T_REST, P_T_STOP, plc_stop
from plant_sim.sim.engine import Plant
from plant_sim.sim.indices import performance_indices

#: eta is sampled every this many seconds (the service's 2 ms control period at 500 Hz; the rope modes
#: are below 10 Hz, so the peak between samples differs by less than 1e-4)
SAMPLE_S = 2.0e-3
#: a stopped trip is simulated this long past its rest: the guide-contact ring-down (tau_g = 2 s) to 8 %
SETTLE_S = 5.0


def stopped_profile(cfg: Config, plant: Plant, t_stop: float):
    """The packed profile of the configured trip stopped by the PLC at trip time t_stop [s] (at
    max(profile.stop_decel, a_h), ramped at profile.stop_jerk, as plant_sim/hil/can_node.py stops it) and
    the time to simulate it to: SETTLE_S past its rest, or the trip's end when the trip itself stops as
    fast (its own deceleration stage). Not RT-safe."""
    prof = plant.profile.with_stop_array()
    pr = cfg["profile"]
    plc_stop(prof, t_stop, float(pr["stop_decel"]), float(pr["stop_jerk"]))
    t_end = prof[P_T_REST] + SETTLE_S if prof[P_T_STOP] < np.inf else plant.profile.tf
    return prof, min(t_end, plant.profile.tf + SETTLE_S)


def constant_current_trip(cfg: Config, I1: float, I2: float, plant: Plant | None = None,
                          t_end: float | None = None, stop_at: float | None = None) -> dict:
    """Indices (results schema: J_eta_max, Ms, ...) of one trip (to t_end, default the trip's end tf) with the
    coil currents commanded constant at I1, I2 [A] from t = 0 (drivers start at 0 A and follow their model);
    with ``stop_at`` [s] the PLC stops the trip then (``stopped_profile``; t_end its default end). Not RT-safe."""
    p = plant if plant is not None else Plant.from_config(cfg)
    b = p.basis
    prof = p.prof
    if stop_at is not None:
        prof, t_stop_end = stopped_profile(cfg, p, float(stop_at))
        t_end = t_stop_end if t_end is None else t_end
    dt = float(cfg["model"]["dt"])
    n = max(1, int(round(SAMPLE_S / dt)))
    nper = int(math.ceil((p.profile.tf if t_end is None else t_end) / (n * dt) - 1e-9))
    X = p.initial_state()
    work = np.zeros((6, max(X.size, 9)))
    dist = np.zeros(9)
    sample = np.zeros(gk.N_REC)
    applied = np.zeros(2)
    cmd = np.array([float(I1), float(I2)])
    dpar = np.zeros(4)
    dpar[2:4] = p.mrd.v_floor_mm_s
    a = cfg["actuator"]
    rec = np.zeros((nper + 1, gk.N_REC))
    gk.measure(0.0, X, p.pp, b.phi1, prof, p.dp, gk.DAMPER_MRD, applied, dpar, p.mrdp, dist, rec[0])
    for k in range(nper):
        gk.advance_mrd(X, k * n, n, dt, p.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, prof, p.dp, p.mrdp, applied, cmd,
                       dpar, a["tau1"], a["tau2"], a["r1max"], a["r2max"], a["Imax"], work, dist, sample)
        rec[k + 1] = sample
    t = rec[:, gk.R_T]
    return performance_indices(t, rec[:, gk.R_ETA], rec[:, gk.R_ETAT], rec[:, gk.R_DTD], p.profile.stage(t), p.eta_max)


def _evaluate(args):
    # J_eta_max of the trip carried on and of each stopped trip: the objective is their worst
    cfg, I1, I2, stop_at = args
    plant = Plant.from_config(cfg)
    ind = constant_current_trip(cfg, I1, I2, plant=plant)
    worst = ind["J_eta_max"]
    for t in stop_at:
        worst = max(worst, constant_current_trip(cfg, I1, I2, plant=plant, stop_at=t)["J_eta_max"])
    return I1, I2, worst, ind["J_dT_rms_kN"]


def passive_search(cfg: Config, jobs: int = 2, step_A: float = 0.025, n0: int = 4, refine: int = 4,
                   progress=None, evaluate=None, stop_at: tuple = ()) -> dict:
    """Return {I1_A, I2_A, J_eta_max, J_eta_max_0A, J_dT_rms_kN, n_simulations, step_A, stop_at, evaluated:
    [[I1, I2, J_eta_max, J_dT_rms_kN], ...]}; with ``stop_at`` (trip times [s]) J_eta_max is the worst of the
    trip carried on and the trips the PLC stops at those times (J_dT_rms_kN: the trip carried on).
    ``progress(point)`` is called after every point; ``evaluate((cfg, I1, I2, stop_at)) -> (I1, I2,
    J_eta_max, J_dT_rms_kN)`` replaces the trip simulations (then run in this process; tests)."""
    stop_at = tuple(float(t) for t in stop_at)
    tf = Plant.from_config(cfg).profile.tf if stop_at else math.inf
    for t in stop_at:
        if not (0.0 < t < tf):
            raise ValueError(f"stop_at = {t!r} s: must lie inside the trip (0, tf = {tf:g} s)")
    Imax = float(cfg["actuator"]["Imax"])
    if not (0.0 < step_A <= Imax):
        raise ValueError(f"step_A = {step_A!r} A: must be in (0, actuator.Imax = {Imax} A]")
    cache: dict[tuple[float, float], tuple[float, float]] = {}

    def snap(x):
        # onto the step_A grid inside [0, Imax] (rounded so that equal points hash equal)
        return round(min(max(round(x / step_A) * step_A, 0.0), Imax), 9)

    def run(points, pool):
        todo = sorted({(snap(a), snap(b)) for a, b in points} - set(cache))
        mapper = pool.map if evaluate is None else (lambda f, xs: map(evaluate, xs))
        for I1, I2, je, jd in mapper(_evaluate, [(cfg, a, b, stop_at) for a, b in todo]):
            cache[(I1, I2)] = (je, jd)
            if progress:
                progress((I1, I2))

    steps = [Imax / n0]
    while steps[-1] / refine > step_A * (1 + 1e-9):
        steps.append(steps[-1] / refine)
    if steps[-1] > step_A * (1 + 1e-9):
        steps.append(step_A)
    with ProcessPoolExecutor(max_workers=max(1, jobs if evaluate is None else 1)) as pool:
        grid = [k * steps[0] for k in range(n0 + 1)]
        run([(a, b) for a in grid for b in grid], pool)
        for prev, step in zip(steps[:-1], steps[1:]):
            b1, b2 = min(cache, key=lambda c: cache[c][0])
            m = int(math.ceil(0.5 * prev / step))
            run([(b1 + i * step, b2 + j * step) for i in range(-m, m + 1) for j in range(-m, m + 1)], pool)
    best = min(cache, key=lambda c: cache[c][0])
    j0 = cache.get((0.0, 0.0), (math.nan, math.nan))[0]
    evaluated = [[c[0], c[1], cache[c][0], cache[c][1]] for c in sorted(cache)]
    return {"I1_A": best[0], "I2_A": best[1], "J_eta_max": cache[best][0], "J_dT_rms_kN": cache[best][1],
            "J_eta_max_0A": j0, "eta_max": float(cfg["safety"]["eta_max"]), "n_simulations": len(cache),
            "step_A": step_A, "Imax_A": Imax, "config_hash": cfg.hash, "stop_at": list(stop_at),
            "evaluated": evaluated}
