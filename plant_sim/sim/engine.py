"""Simulation engine: fixed-step RK4 over the whole hoisting cycle with a per-step strategy hook.

Passive strategies (UC, OPD) run entirely in the compiled kernel (`galerkin.run_passive`). Active
strategies are called every step with the latest measurement row and the state; their command is held
over the step (zero-order hold). For current commands the plant applies the current-driver model
(Eq. 34, exact solution over the step) and the MRD forward model with its excitation-amplitude
estimate, both updated at step boundaries.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from plant_sim.model import galerkin as gk
from plant_sim.config import Config, check_dt, rope_pair
from plant_sim.config.plant import rope_EA
from plant_sim.model.disturbances import DisturbanceParams
from plant_sim.model.driver import driver_step
from plant_sim.sim.indices import performance_indices
from plant_sim.model.mrd import MRDParams, amplitude_update
from plant_sim.model.profile import HoistingProfile, direction_from_text
from plant_sim.model.statics import StaticSharing, static_sharing
from plant_sim.sim.strategies import Strategy


@dataclass
class Plant:
    """Everything the kernels need, built once from a validated Config. Not RT-safe to build."""

    cfg: Config
    basis: gk.ModalBasis
    rope: gk.RopeSystem
    profile: HoistingProfile
    statics: StaticSharing
    disturbance: DisturbanceParams
    mrd: MRDParams
    eta_max: float
    mrd2: MRDParams | None = None  # damper 2 when it differs from damper 1 (`mrd`)
    pp: np.ndarray = field(init=False)
    prof: np.ndarray = field(init=False)
    dp: np.ndarray = field(init=False)
    mrdp: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.pp = self.rope.as_array()
        self.prof = self.profile.as_array()
        self.dp = self.disturbance.as_array(self.rope.ms)
        # [damper 1 | damper 2], N_MRD_PARAMS each: the plant's kernels give damper i its own block; a
        # consumer of one damper model reads the first block
        self.mrdp = np.concatenate((self.mrd.as_array(), (self.mrd2 or self.mrd).as_array()))

    @classmethod
    def from_config(cls, cfg: Config, N: int | None = None, disturbance: DisturbanceParams | None = None) -> "Plant":
        N = cfg["model"]["N"] if N is None else int(N)
        c = cfg["conveyance"]
        st = static_sharing(c["ms"], cfg["environment"]["g"], c["a"], c["e"], cfg["safety"]["eta_max"])
        rope = gk.RopeSystem(rho=cfg["rope"]["rho"], EA=rope_EA(cfg["rope"]),
                             kp=(cfg["suspension"]["kp1"], cfg["suspension"]["kp2"]), ms=c["ms"],
                             T1s=st.T1s, T2s=st.T2s)
        prof = HoistingProfile(cfg["rope"]["l0"], cfg["profile"]["lift"], cfg["profile"]["a_h"], cfg["profile"]["v_max"],
                               direction_from_text(cfg["profile"]["direction"]))
        d = cfg["disturbance"]
        dist = disturbance or DisturbanceParams(d["delta_L"], d["A_w"], d["lambda_w"], d["kappa"], d["omega_g"], d["tau_g"],
                                                d["kappa_rel_t1"], d["kappa_rel_t2"])
        mrd1, mrd2 = (mrd_params(cfg["mrd"], i) for i in (0, 1))
        return cls(cfg=cfg, basis=gk.ModalBasis.build(N), rope=rope, profile=prof, statics=st,
                   disturbance=dist, mrd=mrd1, eta_max=cfg["safety"]["eta_max"],
                   mrd2=None if mrd2 == mrd1 else mrd2)

    @property
    def N(self) -> int:
        return self.basis.N

    @property
    def n_state(self) -> int:
        return 2 * (2 * self.N + 1)

    def initial_state(self) -> np.ndarray:
        """Quasi-static rest state at t = 0: chi = 0, chi_dot = 0 (static tensions T_is, Eq. 3)."""
        return np.zeros(self.n_state)


def mrd_params(m, i: int) -> MRDParams:
    """The SEHTFM parameters of damper i (0: rope 1, 1: rope 2) from the [mrd] section (per-rope
    coefficients; x0, v_floor, tau_v are shared). Not RT-safe."""
    def c(key):
        return rope_pair(m[key])[i]

    return MRDParams(dm0_N=c("dm0"), dm1_N_per_A=c("dm1"), dm2_N_per_A2=c("dm2"), am0=c("am0"),
                     am1_s_per_mm=c("am1"), bme=c("bme"), cm0_Ns_per_mm=c("cm0"), cm1_per_A=c("cm1"),
                     cm2_per_A2=c("cm2"), cm3=c("cm3"), cm4_Ns_per_mm=c("cm4"), fm0_N=c("fm0"),
                     x0_m=m["x0"], v_floor_mm_s=m["v_floor"], tau_v_s=m["tau_v"])


@dataclass
class SimResult:
    """Recorded channels (galerkin.REC_CHANNELS, arrays) and the performance indices."""

    strategy: str
    dt: float
    record_every: int
    data: dict
    indices: dict
    wall_s: float
    final_state: np.ndarray

    def __getitem__(self, key: str) -> np.ndarray:
        return self.data[key]


def _finish(plant: Plant, strategy: Strategy, dt: float, record_every: int, rec: np.ndarray, wall: float,
            X: np.ndarray) -> SimResult:
    data = {name: rec[:, k].copy() for k, name in enumerate(gk.REC_CHANNELS)}
    data["stage"] = plant.profile.stage(data["t"])
    ind = performance_indices(data["t"], data["eta"], data["eta_tilde"], data["dTd"], data["stage"], plant.eta_max)
    ind["wall_s"] = wall
    return SimResult(strategy.name, dt, record_every, data, ind, wall, X.copy())


def simulate(plant: Plant, strategy: Strategy, dt: float | None = None, record_every: int | None = None,
             t_end: float | None = None) -> SimResult:
    """Run the cycle [0, t_end] (default tf) with fixed-step RK4. Not RT-safe (allocates the record)."""
    dt = plant.cfg["model"]["dt"] if dt is None else float(dt)
    record_every = plant.cfg["model"]["record_every"] if record_every is None else int(record_every)
    check_dt(dt, plant.N, max(plant.rope.EA), plant.rope.rho, plant.profile.l_min)
    t_end = plant.profile.tf if t_end is None else float(t_end)
    nsteps = int(round(t_end / dt))
    nrec = nsteps // record_every + 1
    rec = np.zeros((nrec, gk.N_REC))
    X = plant.initial_state()
    b = plant.basis
    strategy.reset(plant)
    dpar = np.zeros(4)
    dpar[0], dpar[1] = strategy.viscous_coefficients()
    t0 = time.perf_counter()
    if strategy.passive:
        gk.run_passive(X, 0.0, dt, nsteps, record_every, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, plant.prof,
                       plant.dp, strategy.damper_kind, dpar, plant.mrdp, rec)
    else:
        _run_active(plant, strategy, X, dt, nsteps, record_every, dpar, rec)
    return _finish(plant, strategy, dt, record_every, rec, time.perf_counter() - t0, X)


def _run_active(plant: Plant, strategy: Strategy, X, dt, nsteps, record_every, dpar, rec) -> None:
    b = plant.basis
    kind = strategy.damper_kind
    work = np.zeros((6, max(X.size, 9)))
    dist = np.zeros(9)
    sample = np.zeros(gk.N_REC)
    cmd = np.zeros(2)      # command from the strategy (forces [N] or current commands [A])
    applied = np.zeros(2)  # what acts on the plant (forces, or applied currents after the driver)
    a = plant.cfg["actuator"]
    tau = (a["tau1"], a["tau2"])
    rmax = (a["r1max"], a["r2max"])
    Imax = a["Imax"]
    V = dpar[2:4]
    V[:] = plant.mrd.v_floor_mm_s
    gk.measure(0.0, X, plant.pp, b.phi1, plant.prof, plant.dp, kind, applied, dpar, plant.mrdp, dist, sample)
    rec[0] = sample
    k = 0
    for step in range(1, nsteps + 1):
        t = (step - 1) * dt
        strategy.command(t, sample, X, cmd)
        # forces act as commanded; a current acts as the driver state at the step start (updated below)
        if kind != gk.DAMPER_MRD:
            applied[0], applied[1] = cmd[0], cmd[1]
        gk.rk4_step(t, X, dt, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, plant.prof, plant.dp, kind, applied, dpar,
                    plant.mrdp, work)
        if kind == gk.DAMPER_MRD:
            for i in range(2):
                applied[i] = driver_step(applied[i], cmd[i], dt, tau[i], rmax[i], Imax)
        gk.measure(step * dt, X, plant.pp, b.phi1, plant.prof, plant.dp, kind, applied, dpar, plant.mrdp, dist, sample)
        if kind == gk.DAMPER_MRD:
            V[0] = amplitude_update(V[0], sample[gk.R_XMD1], dt, plant.mrdp)
            V[1] = amplitude_update(V[1], sample[gk.R_XMD2], dt, plant.mrdp)
        if step % record_every == 0:
            k += 1
            rec[k] = sample


def replay_forces(plant: Plant, F_hist: np.ndarray, dt: float, record_every: int = 1) -> SimResult:
    """Replay a damper-force history (one row per step, [N]) open-loop into this plant (any N).
    Not RT-safe (allocates)."""
    from plant_sim.sim.strategies import ForceHistory

    F_hist = np.ascontiguousarray(F_hist, dtype=float)
    nsteps = F_hist.shape[0]
    check_dt(dt, plant.N, max(plant.rope.EA), plant.rope.rho, plant.profile.l_min)
    rec = np.zeros((nsteps // record_every + 1, gk.N_REC))
    X = plant.initial_state()
    b = plant.basis
    t0 = time.perf_counter()
    gk.run_replay(X, 0.0, dt, nsteps, record_every, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, plant.prof, plant.dp,
                  plant.mrdp, F_hist, rec)
    strat = ForceHistory(np.zeros(1), np.zeros((1, 2)))
    return _finish(plant, strat, dt, record_every, rec, time.perf_counter() - t0, X)
