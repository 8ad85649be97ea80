"""Model validation against independent references (docs/method.md §11), behind `hoistctl validate-model`.

References: the analytic frequency equation of the fixed-length rope with a spring + mass end and an
independent finite-difference solver of Eq. 12, both in tests/reference/ (imported from the source tree;
a wheel install without tests/ reports them as unavailable), the field-quadrature energy of the
continuum, dt halving and modal convergence. Each function returns measured figures; thresholds are
asserted by the tests. Not RT-safe.
"""
from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from plant_sim.model import galerkin as gk
from plant_sim.config import Config
from plant_sim.model.disturbances import disturbance_state
from plant_sim.sim.engine import Plant, simulate
from plant_sim.model.profile import HoistingProfile, profile_state
from plant_sim.sim.strategies import Uncontrolled

_ROOT = Path(__file__).resolve().parent.parent


def _reference(name: str):
    if (_ROOT / "tests" / "reference").is_dir() and str(_ROOT) not in sys.path:
        sys.path.insert(0, str(_ROOT))
    import importlib

    return importlib.import_module(f"tests.reference.{name}")


def eigenfrequencies(plant: Plant, l: float) -> np.ndarray:
    """Natural frequencies [rad/s] (sorted) of the reduced model at fixed length l (v = vdot = 0)."""
    M, C, K, *_ = gk.model_matrices(plant.basis, plant.rope, l, 0.0, 0.0)
    lam = np.linalg.eigvals(np.linalg.solve(M, K))
    return np.sort(np.sqrt(np.abs(lam.real)))


def modal_frequency_errors(cfg: Config, N: int = 8, lengths=(900.0, 68.0), n_rope_modes: int = 3) -> dict:
    """Relative errors of the Galerkin frequencies vs the analytic spring-mass-ended rope.

    The spectrum is [conveyance bounce, then per rope mode r a symmetric and an antisymmetric mode];
    `rope` lists, for r = 1..n_rope_modes, the worse of the two families' errors, taken as the maximum
    over the given lengths."""
    am = _reference("analytic_modes")
    plant = Plant.from_config(cfg, N=N)
    EA, rho, kp, ms = plant.rope.EA[0], plant.rope.rho, plant.rope.kp[0], plant.rope.ms
    rope = np.zeros(n_rope_modes)
    bounce = 0.0
    per_length = {}
    for l in lengths:
        sym, anti = am.analytic_frequencies_families(EA, rho, kp, ms, l, n_rope_modes + 1)
        w = eigenfrequencies(plant, l)
        # nearest Galerkin frequency to each analytic one (the families interleave closely)
        def err(wa):
            return float(np.min(np.abs(w - wa)) / wa)
        errs = [max(err(sym[r + 1]), err(anti[r])) for r in range(n_rope_modes)]
        rope = np.maximum(rope, errs)
        bounce = max(bounce, err(sym[0]))
        per_length[f"{l:g}"] = errs
    return {"rope": rope.tolist(), "conveyance": bounce, "per_length": per_length, "N": N}


def energy_drift(cfg: Config, l: float = 900.0, duration: float = 10.0, dt: float | None = None) -> float:
    """Max relative drift of the total energy over `duration` at fixed length, no damping, no
    excitation, from a deflected initial state. Energy from the continuum by quadrature:
    E = sum_i [1/2 int rho u_t^2 dx + 1/2 int EA u_x^2 dx + 1/2 kp xm^2] + 1/2 ms ydot^2."""
    from plant_sim.model.disturbances import DisturbanceParams

    plant = Plant.from_config(cfg, disturbance=DisturbanceParams())
    dt = cfg["model"]["dt"] if dt is None else dt
    b = plant.basis
    N = b.N
    n = 2 * N + 1
    # t1 = t2 = tf = 0: at rest with length l for t > 0 (layout of HoistingProfile.as_array())
    prof = np.array([l, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, l])
    X = np.zeros(2 * n)
    X[0] = 0.05
    X[N + 1] = -0.02
    X[2 * N] = 0.5
    X[n + 1] = 0.3
    X[n + 2 * N] = -0.2
    xg, wg = np.polynomial.legendre.leggauss(64)
    xi = 0.5 * (xg + 1)
    w = 0.5 * wg * l
    phi = np.sin(np.outer(b.beta, xi))
    dphi_dx = (b.beta[:, None] * np.cos(np.outer(b.beta, xi))) / l

    def energy(X):
        E = 0.5 * plant.rope.ms * X[n + 2 * N] ** 2
        for i in range(2):
            q = X[i * N:(i + 1) * N]
            qd = X[n + i * N:n + (i + 1) * N]
            u_t = qd @ phi
            u_x = q @ dphi_dx
            xm = X[2 * N] - b.phi1 @ q
            E += 0.5 * plant.rope.rho * np.sum(w * u_t ** 2) + 0.5 * plant.rope.EA[i] * np.sum(w * u_x ** 2)
            E += 0.5 * plant.rope.kp[i] * xm ** 2
        return E

    E0 = energy(X)
    work = np.zeros((6, max(X.size, 9)))
    cmd = np.zeros(2)
    dpar = np.zeros(4)
    nsteps = int(round(duration / dt))
    drift = 0.0
    check_every = max(1, nsteps // 200)
    for k in range(nsteps):
        gk.rk4_step(1.0 + k * dt, X, dt, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, prof, plant.dp,
                    gk.DAMPER_NONE, cmd, dpar, plant.mrdp, work)
        if (k + 1) % check_every == 0:
            drift = max(drift, abs(energy(X) - E0) / E0)
    return float(drift)


def moving_energy_balance(cfg: Config, duration: float = 4.0) -> dict:
    """Energy balance of the moving ropes (plant_sim/sim/energy_balance.py) at constant speed, hoisting up
    and lowering: no damping, no disturbance, from a deflected state 10 s after the acceleration stage,
    so the head-sheave moving-boundary power is the only one. Per direction the figures of
    `energy_balance` (rel_residual, boundary_share, dE_J, ...)."""
    from plant_sim.model.disturbances import DisturbanceParams
    from plant_sim.sim.energy_balance import energy_balance

    out = {}
    for direction in ("up", "down"):
        plant = Plant.from_config(cfg.with_overrides({"profile.direction": direction}), disturbance=DisturbanceParams())
        N = plant.N
        n = 2 * N + 1
        X = np.zeros(2 * n)
        X[0], X[N + 1], X[2 * N], X[n + 1], X[n + 2 * N] = 0.05, -0.02, 0.5, 0.3, -0.2
        out[direction] = energy_balance(plant, X, plant.profile.t1 + 10.0, duration, cfg["model"]["dt"])
    return out


def dt_halving(cfg: Config, strategy=None) -> dict:
    """Relative change of J_eta_max and J_dT_rms when dt is halved (nominal case, default N)."""
    strategy = strategy or Uncontrolled()
    plant = Plant.from_config(cfg)
    dt = cfg["model"]["dt"]
    # both runs sampled on the same 2*dt grid, so the indices differ by the integration error only
    a = simulate(plant, strategy, dt=dt, record_every=2).indices
    b = simulate(plant, strategy, dt=dt / 2, record_every=4).indices
    return {"J_eta_max": abs(b["J_eta_max"] - a["J_eta_max"]) / abs(b["J_eta_max"]),
            "J_dT_rms": abs(b["J_dT_rms_kN"] - a["J_dT_rms_kN"]) / abs(b["J_dT_rms_kN"])}


def modal_convergence(cfg: Config, Ns=(2, 4, 6), N_ref: int = 8, record_every: int = 5) -> dict:
    """Relative deviation vs N_ref of the UC nominal indices (max over J_eta_max, J_dT_max, J_dT_rms);
    details per index under 'detail'. All runs sampled on the same grid (record_every steps)."""
    ref = simulate(Plant.from_config(cfg, N=N_ref), Uncontrolled(), record_every=record_every).indices
    out, detail = {}, {}
    for N in Ns:
        ind = simulate(Plant.from_config(cfg, N=N), Uncontrolled(), record_every=record_every).indices
        dev = {k: abs(ind[k] - ref[k]) / abs(ref[k]) for k in ("J_eta_max", "J_dT_max_kN", "J_dT_rms_kN")}
        out[f"N{N}"] = max(dev.values())
        detail[f"N{N}"] = dev
    return out, detail


def augmented_model_deviation(cfg: Config) -> dict:
    """Reduced model (N, rigid catenary: d_i applied at the head sheave) vs the augmented reference
    (N_augmented modes over the continuous rope drum -> head sheave -> conveyance, length lc + l(t),
    the same excitation applied at the drum). Relative deviations of the UC nominal indices."""
    red = simulate(Plant.from_config(cfg), Uncontrolled(), record_every=5).indices
    aug = simulate(augmented_plant(cfg), Uncontrolled(), record_every=5).indices
    return {k: abs(red[k] - aug[k]) / abs(aug[k]) for k in ("J_eta_max", "J_dT_max_kN", "J_dT_rms_kN")}


def augmented_plant(cfg: Config) -> Plant:
    """The augmented reference model: the catenary (fixed length lc, same rope, same transport velocity
    v = dl/dt, material flowing drum <-> sheave) and the vertical rope form one continuous moving string
    of length lc + l(t) around a massless frictionless head sheave; the drum end carries the boundary
    excitation. Implemented as the same Galerkin model with l0 -> l0 + lc and N -> N_augmented."""
    plant = Plant.from_config(cfg, N=cfg["model"]["N_augmented"])
    prof = plant.profile
    plant.profile = HoistingProfile(prof.l0 + cfg["rope"]["lc"], prof.lift, prof.a_h, prof.v_max, prof.direction)
    plant.prof = plant.profile.as_array()
    return plant


def fd_reference_error(cfg: Config, t_end: float = 6.0, n_cells: int = 120, N: int | None = None,
                       t0: float = 0.0) -> dict:
    """Galerkin vs the independent finite-difference solver on a short variable-length segment of the
    configured trip (hoisting: rope 900 m -> shorter; lowering: 68 m -> longer), [t0, t_end], both from
    the Galerkin model's chi = 0 state at t0, with the configured disturbances and a viscous damper so
    every input path is exercised. At t0 = 0 that state is the quasi-static rest state; later in a trip
    it is the same initial value problem for both solvers, but with head-sheave displacements d_i(t0) != 0
    (delta_L, A_w) far from equilibrium (the rope strained by -d_i / l). Returns the relative difference
    of the dTd RMS and of the dTd peak."""
    fd = _reference("fd_rope")
    plant = Plant.from_config(cfg, N=N)
    cp = 2.0e4
    dt = cfg["model"]["dt"]
    res = _galerkin_segment(plant, cp, t0, t_end, dt, record_every=5)
    prof_arr = plant.prof
    dp = plant.dp
    dist = np.zeros(9)

    def profile(t):
        s = profile_state(t, prof_arr)
        return s[3], s[4], s[5]

    def dist_at(t):
        s, sd, sdd, *_ = profile_state(t, prof_arr)
        disturbance_state(t, s, sd, sdd, prof_arr, dp, dist)
        return dist

    def d_fun(t):
        d = dist_at(t)
        return np.array([[d[0], d[2], d[4]], [d[1], d[3], d[5]]])

    def db_fun(t):
        d = dist_at(t)
        return d[6], d[7]

    out = fd.simulate_fd(EA=plant.rope.EA, rho=plant.rope.rho, kp=plant.rope.kp, ms=plant.rope.ms,
                         profile=profile, d_fun=d_fun, db_fun=db_fun, dy_fun=lambda t: 0.0,
                         damper=fd.viscous_damper(cp), t0=t0, t1=t_end, t_eval=res["t"], n_cells=n_cells,
                         **_quasi_static_field(prof_arr, dp, t0))
    g = res["dTd"]
    f = np.asarray(out["dTd"])
    rms_g, rms_f = np.sqrt(np.mean(g ** 2)), np.sqrt(np.mean(f ** 2))
    return {"dTd_rms_rel_err": float(abs(rms_g - rms_f) / rms_f),
            "dTd_peak_rel_err": float(abs(np.max(np.abs(g)) - np.max(np.abs(f))) / np.max(np.abs(f))),
            "T_sum_rms_rel_err": float(np.sqrt(np.mean((res["T1"] + res["T2"] - plant.rope.T1s - plant.rope.T2s
                                                        - out["T1d"] - out["T2d"]) ** 2))
                                       / np.sqrt(np.mean((out["T1d"] + out["T2d"]) ** 2))),
            "t0_s": t0, "t_end_s": t_end, "n_cells": n_cells, "N": plant.N, "direction": plant.profile.direction_text}


def _quasi_static_field(prof_arr: np.ndarray, dp: np.ndarray, t0: float) -> dict:
    """The Galerkin model's chi = 0 state at t0 as a continuum field for the FD solver (x in m):
    u_i = (1 - x/l) d_i (the lifting of the head-sheave displacement), its Eulerian rate
    u_t|x = (1 - x/l) d_i_dot + (x/l) v d_i / l and slope u_x = -d_i / l (each (2, len(x)))."""
    s, sd, sdd, l, v, vdot = profile_state(t0, prof_arr)
    dist = np.zeros(9)
    disturbance_state(t0, s, sd, sdd, prof_arr, dp, dist)
    d, dd = dist[0:2, None], dist[2:4, None]
    return {"u0": lambda x: (1.0 - x / l) * d, "ut0": lambda x: (1.0 - x / l) * dd + (x / l) * v * d / l,
            "ux0": lambda x: -d / l * np.ones_like(x)}


def _galerkin_segment(plant: Plant, cp: float, t0: float, t_end: float, dt: float, record_every: int) -> dict:
    """The plant with viscous dampers cp [N s/m] from the quasi-static state (chi = 0) at t0 to t_end:
    the recorded channels (galerkin.REC_CHANNELS) every record_every steps."""
    b = plant.basis
    nsteps = int(round((t_end - t0) / dt))
    out = np.zeros((nsteps // record_every + 1, gk.N_REC))
    gk.run_passive(plant.initial_state(), t0, dt, nsteps, record_every, plant.pp, b.G, b.H, b.K0, b.P, b.R,
                   b.phi1, plant.prof, plant.dp, gk.DAMPER_VISCOUS, np.array([cp, cp, 0.0, 0.0]), plant.mrdp, out)
    return {name: out[:, k] for k, name in enumerate(gk.REC_CHANNELS)}


def static_equilibrium_error(cfg: Config) -> float:
    """Max |T_i - T_is(Eq. 3)| / T_is at the rest state of the model (no disturbance)."""
    from plant_sim.model.disturbances import DisturbanceParams
    from plant_sim.model.statics import static_sharing

    c = cfg["conveyance"]
    st = static_sharing(c["ms"], cfg["environment"]["g"], c["a"], c["e"], cfg["safety"]["eta_max"])
    plant = Plant.from_config(cfg, disturbance=DisturbanceParams())
    rec = np.zeros(gk.N_REC)
    X = plant.initial_state()
    gk.measure(0.0, X, plant.pp, plant.basis.phi1, plant.prof, plant.dp, gk.DAMPER_NONE, np.zeros(2), np.zeros(4),
               plant.mrdp, np.zeros(9), rec)
    return float(max(abs(rec[gk.R_T1] - st.T1s) / st.T1s, abs(rec[gk.R_T2] - st.T2s) / st.T2s))


def _job(args):
    name, cfg, quick = args
    if name == "fd":
        return name, fd_reference_error(cfg, t_end=5.0 if quick else 20.0, n_cells=100 if quick else 240)
    if name == "modal":
        return name, modal_frequency_errors(cfg, N=cfg["model"]["N_reference"])
    if name == "energy":
        return name, energy_drift(cfg)
    if name == "balance":
        return name, moving_energy_balance(cfg)
    if name == "static":
        return name, static_equilibrium_error(cfg)
    if name == "dt":
        return name, dt_halving(cfg)
    if name == "conv":
        return name, modal_convergence(cfg, N_ref=cfg["model"]["N_reference"])
    if name == "aug":
        return name, augmented_model_deviation(cfg)
    raise ValueError(name)


def validate_model(cfg: Config, quick: bool = True, jobs: int = 2) -> dict:
    """All checks, spread over `jobs` processes; one JSON-able dict of measured figures (keys per the
    issue, plus details)."""
    from concurrent.futures import ProcessPoolExecutor

    names = ["fd", "conv", "dt", "aug", "modal", "energy", "balance", "static"]
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        r = dict(pool.map(_job, [(n, cfg, quick) for n in names]))
    conv, conv_detail = r["conv"]
    return {
        "modal_freq_rel_err": r["modal"]["rope"],
        "fd_reference_rel_err": r["fd"]["dTd_rms_rel_err"],
        "energy_rel_drift": r["energy"],
        "moving_energy_balance_rel_residual": {d: b["rel_residual"] for d, b in r["balance"].items()},
        "dt_halving_rel_change": r["dt"],
        "modal_convergence": conv,
        "static_rel_err": r["static"],
        "augmented_reference_rel_dev": r["aug"],
        "direction": cfg["profile"]["direction"],
        "details": {"modal": r["modal"], "fd_reference": r["fd"], "modal_convergence": conv_detail,
                    "moving_energy_balance": r["balance"]},
    }
