"""Closed-loop simulation of the MRD strategies against the plant, entirely in compiled code.

Per integration step (ros2_control order): read (the latest measurement row) -> update (control_step,
every `control_every` steps; zero-order hold in between) -> enforce limits (the driver model keeps the
current in [0, Imax] and slew-limited) -> write (applied currents into the plant's MRDs) -> integrate.
The controller runs on full state here, as the paper does; the observer comes with the service.
"""
from __future__ import annotations

import time

import numba
import numpy as np

from plant_sim import galerkin as gk
from plant_sim.config import check_dt
from plant_sim.driver import driver_step
from plant_sim.engine import Plant, SimResult, _finish
from plant_sim.mrd import amplitude_update
from plant_sim.profile import profile_state

from .pipeline import CTRL_CHANNELS, K_I1C, K_I2C, N_CTRL, control_step


@numba.njit(cache=True)
def run_closed_loop(X, dt, nsteps, record_every, control_every, pp, G, H, K0, P, R, phi1, prof, dp, mrdp, cp,
                    tau1, tau2, r1max, r2max, Imax, rec, crec):
    """Integrate nsteps with the MRD pipeline in the loop. rec: plant rows (galerkin.REC_CHANNELS),
    crec: controller rows (pipeline.CTRL_CHANNELS), one every record_every steps. RT-safe."""
    m = X.shape[0]
    work = np.zeros((6, max(m, 9)))
    dist = np.zeros(9)
    sample = np.zeros(gk.N_REC)
    ctrl = np.zeros(N_CTRL)
    I_applied = np.zeros(2)
    dpar = np.zeros(4)
    dpar[2] = mrdp[13]  # plant-side excitation amplitude estimates start at the floor
    dpar[3] = mrdp[13]
    Vc1 = mrdp[13]      # controller-side estimates (same estimator on the measured stroke rates)
    Vc2 = mrdp[13]
    gk.measure(0.0, X, pp, phi1, prof, dp, gk.DAMPER_MRD, I_applied, dpar, mrdp, dist, sample)
    Fc_prev = 0.0
    k = 0
    for step in range(1, nsteps + 1):
        t = (step - 1) * dt
        # read -> update
        if (step - 1) % control_every == 0:
            s, sd, sdd, l, v, vdot = profile_state(t, prof)
            control_step(X, sample[gk.R_T1], sample[gk.R_T2], sample[gk.R_XM1], sample[gk.R_XM2],
                         sample[gk.R_XMD1], sample[gk.R_XMD2], Vc1, Vc2, sample[gk.R_I1], sample[gk.R_I2],
                         l, v, vdot, Fc_prev,
                         ctrl[K_I1C], ctrl[K_I2C], pp, G, H, K0, R, phi1, mrdp, cp, ctrl)
        if step == 1:
            rec[0] = sample
            crec[0] = ctrl
        # write (the currents applied over this step are the driver states at its start)
        gk.rk4_step(t, X, dt, pp, G, H, K0, P, R, phi1, prof, dp, gk.DAMPER_MRD, I_applied, dpar, mrdp, work)
        # enforce limits: current drivers (Eq. 34, exact over the step)
        I_applied[0] = driver_step(I_applied[0], ctrl[K_I1C], dt, tau1, r1max, Imax)
        I_applied[1] = driver_step(I_applied[1], ctrl[K_I2C], dt, tau2, r2max, Imax)
        gk.measure(step * dt, X, pp, phi1, prof, dp, gk.DAMPER_MRD, I_applied, dpar, mrdp, dist, sample)
        dpar[2] = amplitude_update(dpar[2], sample[gk.R_XMD1], dt, mrdp)
        dpar[3] = amplitude_update(dpar[3], sample[gk.R_XMD2], dt, mrdp)
        Vc1 = amplitude_update(Vc1, sample[gk.R_XMD1], dt, mrdp)
        Vc2 = amplitude_update(Vc2, sample[gk.R_XMD2], dt, mrdp)
        Fc_prev = sample[gk.R_FM1] + sample[gk.R_FM2]
        if step % record_every == 0:
            k += 1
            rec[k] = sample
            crec[k] = ctrl
    return k + 1


def simulate_closed_loop(plant: Plant, strategy, dt: float | None = None, record_every: int | None = None,
                         t_end: float | None = None, control_every: int | None = None) -> SimResult:
    """Closed-loop run of an MRD strategy (controller.strategies). Returns the plant SimResult with
    the controller channels added to `data` and the actuator indices under indices["actuator"].
    Not RT-safe (allocates the records)."""
    cfg = plant.cfg
    dt = cfg["model"]["dt"] if dt is None else float(dt)
    record_every = cfg["model"]["record_every"] if record_every is None else int(record_every)
    control_every = strategy.control_every(dt) if control_every is None else int(control_every)
    check_dt(dt, plant.N, max(plant.rope.EA), plant.rope.rho, plant.profile.l_min)
    t_end = plant.profile.tf if t_end is None else float(t_end)
    nsteps = int(round(t_end / dt))
    nrec = nsteps // record_every + 1
    rec = np.zeros((nrec, gk.N_REC))
    crec = np.zeros((nrec, N_CTRL))
    X = plant.initial_state()
    b = plant.basis
    a = cfg["actuator"]
    cp = strategy.params()
    t0 = time.perf_counter()
    run_closed_loop(X, dt, nsteps, record_every, control_every, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1,
                    plant.prof, plant.dp, plant.mrdp, cp, a["tau1"], a["tau2"], a["r1max"], a["r2max"], a["Imax"],
                    rec, crec)
    wall = time.perf_counter() - t0
    res = _finish(plant, strategy, dt, record_every, rec, wall, X)
    for j, name in enumerate(CTRL_CHANNELS):
        res.data[name] = crec[:, j].copy()
    from .indices import actuator_indices

    res.indices["actuator"] = actuator_indices(res.data, plant.eta_max, a["Imax"], a["eps_p"])
    return res
