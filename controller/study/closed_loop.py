"""Closed-loop simulation of the MRD strategies against the plant, entirely in compiled code.

Per integration step (ros2_control order): read (the latest measurement row) -> update (control_period,
every `control_every` steps; zero-order hold in between) -> enforce limits (the driver model keeps the
current in [0, Imax] and slew-limited) -> write (applied currents into the plant's MRDs) -> integrate.
`run_closed_loop` runs the controller on full state, as the paper does; `run_output_feedback` on the
Kalman observer's estimate from delayed, noisy measurements. Both call the law kernels with their
bundles (controller.law.bundles): GalerkinModel and KalmanArrays built once per run; Motion, Dampers
and Previous per period, compiled structs that allocate nothing.
"""
from __future__ import annotations

import time

import numba
import numpy as np

from plant_sim.model import galerkin as gk
from controller.config import check_dt
from plant_sim.sim.engine import Plant, SimResult, _finish
from plant_sim.model.mrd import amplitude_update, f_mrd
from plant_sim.model.profile import profile_state

from controller.law.bundles import Dampers, GalerkinModel, KalmanArrays, Motion, Previous
from controller.law.kalman import SCRATCH_COLS, observer_update
from controller.law.model import output_terms
from controller.law.observer_model import measurement_matrix
from controller.law.pipeline import CTRL_CHANNELS, K_ETAD, K_I1C, K_I2C, N_CTRL, control_period


@numba.njit(cache=True)
def _loop_buffers(m, mrdp):
    """Working arrays of one closed-loop run, allocated once before its step loop: RK4 work rows,
    disturbance state, recorded sample, controller row, applied currents, damper parameters (the
    plant-side excitation amplitude estimates start at the floor mrdp[13]). Not RT-safe (allocates)."""
    dpar = np.zeros(4)
    dpar[2] = mrdp[13]
    dpar[3] = mrdp[13]
    return (np.zeros((6, max(m, 9))), np.zeros(9), np.zeros(gk.N_REC), np.zeros(N_CTRL), np.zeros(2), dpar)


@numba.njit(cache=True)
def run_closed_loop(X, dt, nsteps, record_every, control_every, pp, G, H, K0, P, R, phi1, prof, dp, mrdp, pp_c,
                    mrdp_c, cp, tau1, tau2, r1max, r2max, Imax, rec, crec):
    """Integrate nsteps with the MRD pipeline in the loop. The plant runs on pp, mrdp and the drivers tau,
    r max, Imax; the controller on its own model pp_c, mrdp_c (the same arrays when plant and controller
    share one configuration). rec: plant rows (galerkin.REC_CHANNELS), crec: controller rows
    (pipeline.CTRL_CHANNELS), one every record_every steps. RT-safe."""
    work, dist, sample, ctrl, I_applied, dpar = _loop_buffers(X.shape[0], mrdp)
    Vc1 = mrdp_c[13]    # controller-side estimates (its estimator on the measured stroke rates)
    Vc2 = mrdp_c[13]
    gm = GalerkinModel(pp_c, G, H, K0, P, R, phi1)
    gk.measure(0.0, X, pp, phi1, prof, dp, gk.DAMPER_MRD, I_applied, dpar, mrdp, dist, sample)
    Fc_prev = 0.0
    k = 0
    for step in range(1, nsteps + 1):
        t = (step - 1) * dt
        # read -> update
        if (step - 1) % control_every == 0:
            s, sd, sdd, l, v, vdot = profile_state(t, prof)
            dampers = Dampers(sample[gk.R_XM1], sample[gk.R_XM2], sample[gk.R_XMD1], sample[gk.R_XMD2], Vc1, Vc2,
                              sample[gk.R_FM1], sample[gk.R_FM2])
            control_period(X, sample[gk.R_T1], sample[gk.R_T2], dampers, Motion(l, v, vdot),
                           Previous(Fc_prev, ctrl[K_I1C], ctrl[K_I2C]), gm, mrdp_c, cp, ctrl)
        if step == 1:
            rec[0] = sample
            crec[0] = ctrl
        # write -> plant step: the currents over this step are the driver states at its start; the drivers
        # then follow the held commands (Eq. 34, exact) and the plant's amplitude estimates update
        gk.advance_mrd(X, step - 1, 1, dt, pp, G, H, K0, P, R, phi1, prof, dp, mrdp, I_applied, ctrl[K_I1C:K_I2C + 1],
                       dpar, tau1, tau2, r1max, r2max, Imax, work, dist, sample)
        Vc1 = amplitude_update(Vc1, sample[gk.R_XMD1], dt, mrdp_c)
        Vc2 = amplitude_update(Vc2, sample[gk.R_XMD2], dt, mrdp_c)
        Fc_prev = sample[gk.R_FM1] + sample[gk.R_FM2]
        if step % record_every == 0:
            k += 1
            rec[k] = sample
            crec[k] = ctrl
    return k + 1


def simulate_closed_loop(plant: Plant, strategy, dt: float | None = None, record_every: int | None = None,
                         t_end: float | None = None, control_every: int | None = None) -> SimResult:
    """Closed-loop run of an MRD strategy (controller.study.mrd_strategies). Returns the plant SimResult with
    the controller channels added to `data` and the actuator indices under indices["actuator"].
    Not RT-safe (allocates the records)."""
    cfg = plant.cfg
    model = strategy.model(plant)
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
                    plant.prof, plant.dp, plant.mrdp, model.pp, model.mrdp, cp, a["tau1"], a["tau2"], a["r1max"],
                    a["r2max"], a["Imax"], rec, crec)
    wall = time.perf_counter() - t0
    res = _finish(plant, strategy, dt, record_every, rec, wall, X)
    for j, name in enumerate(CTRL_CHANNELS):
        res.data[name] = crec[:, j].copy()
    from controller.study.actuator_indices import actuator_indices

    res.indices["actuator"] = actuator_indices(res.data, plant.eta_max, a["Imax"], a["eps_p"])
    return res


@numba.njit(cache=True)
def run_output_feedback(X, dt, nsteps, record_every, control_every, pp, G, H, K0, P, R, phi1, prof, dp, mrdp, pp_c,
                        mrdp_c, cp, tau1, tau2, r1max, r2max, Imax, d_in, d_out, noise, bias, quant, Qk, Rm, x0_obs, P0_obs,
                        rec, crec, erec):
    """Output-feedback closed loop (multi-rate co-simulation): the plant integrates at dt; every
    control_every steps the controller samples measurements delayed by d_in steps, with additive noise
    (pre-drawn, noise[k] = [T1, T2, xm1, xm2, I1, I2]), bias and quantisation (quant > 0: step size),
    runs the Kalman observer and the pipeline on the estimate, and its command reaches the drivers
    d_out steps later (zero-order hold). erec: estimation-error rows [chi err (n), chi_dot err (n),
    eta_dot err, xmd1 err, xmd2 err, NIS]. The plant runs on pp, mrdp, the observer and the law on the
    controller's model pp_c, mrdp_c. RT-safe."""
    m = X.shape[0]
    N = phi1.shape[0]
    n = 2 * N + 1
    no = 2 * n + 6
    work, dist, sample, ctrl, I_applied, dpar = _loop_buffers(m, mrdp)
    Vc1 = mrdp_c[13]
    Vc2 = mrdp_c[13]
    hist = np.zeros((d_in + 1, gk.N_REC))   # ring buffer of true samples (measurement delay)
    cmd_hist = np.zeros((d_out + 1, 2))     # ring buffer of commands (output delay)
    Icmd = np.zeros(2)
    cmdv = np.zeros(2)
    # observer
    xo = x0_obs.copy()
    Po = P0_obs.copy()
    A = np.zeros((no, no))
    Bu = np.zeros((no, 1))
    Phi = np.zeros((no, no))
    Gam = np.zeros((no, 1))
    Hm = np.zeros((4, no))
    W1 = np.zeros((no, no))
    W2 = np.zeros((no, no))
    Sc = np.zeros((no, SCRATCH_COLS))
    u = np.ones(1)
    z = np.zeros(4)
    Xh = np.zeros(m)
    measurement_matrix(pp_c, phi1, Hm)
    gm = GalerkinModel(pp_c, G, H, K0, P, R, phi1)
    kf = KalmanArrays(xo, Po, z, u, A, Bu, Phi, Gam, Hm, Qk, Rm, W1, W2, Sc)
    h = control_every * dt
    gk.measure(0.0, X, pp, phi1, prof, dp, gk.DAMPER_MRD, I_applied, dpar, mrdp, dist, sample)
    for j in range(d_in + 1):
        hist[j] = sample
    Fc_prev = 0.0
    nis = 0.0
    kc = 0
    k = 0
    meas = np.zeros(6)
    for step in range(1, nsteps + 1):
        t = (step - 1) * dt
        if (step - 1) % control_every == 0:
            # read: delayed, noisy, biased, quantised measurements
            # slot step % (d_in+1) holds the sample of step - 1 - d_in (the ring is written every step)
            old = hist[step % (d_in + 1)] if d_in > 0 else sample
            src = (old[gk.R_T1], old[gk.R_T2], old[gk.R_XM1], old[gk.R_XM2], old[gk.R_I1], old[gk.R_I2])
            for j in range(6):
                val = src[j] + bias[j] + noise[kc % noise.shape[0], j]
                if quant[j] > 0.0:
                    val = quant[j] * np.round(val / quant[j])
                meas[j] = val
            kc += 1
            s_, sd_, sdd_, l, v, vdot = profile_state(t, prof)
            motion = Motion(l, v, vdot)
            z[0] = meas[0] - pp_c[gk.P_T1S]
            z[1] = meas[1] - pp_c[gk.P_T2S]
            z[2] = meas[2]
            z[3] = meas[3]
            nis = observer_update(kf, gm, motion, h, 2)
            for j in range(m):
                Xh[j] = xo[j]
            xmd1_h = xo[n + 2 * N]
            xmd2_h = xo[n + 2 * N]
            xm1_h = xo[2 * N]
            xm2_h = xo[2 * N]
            for r in range(N):
                xmd1_h -= phi1[r] * xo[n + r]
                xmd2_h -= phi1[r] * xo[n + N + r]
                xm1_h -= phi1[r] * xo[r]
                xm2_h -= phi1[r] * xo[N + r]
            Vc1 = amplitude_update(Vc1, xmd1_h, h, mrdp_c)
            Vc2 = amplitude_update(Vc2, xmd2_h, h, mrdp_c)
            # realised forces for the law: the MRD model at the estimated stroke state and the measured
            # coil currents (open-loop use; the observer keeps its own force states)
            Fl1 = f_mrd(xm1_h, xmd1_h, meas[4], Vc1, mrdp_c)
            Fl2 = f_mrd(xm2_h, xmd2_h, meas[5], Vc2, mrdp_c)
            control_period(Xh, meas[0], meas[1], Dampers(xm1_h, xm2_h, xmd1_h, xmd2_h, Vc1, Vc2, Fl1, Fl2), motion,
                           Previous(Fl1 + Fl2, Icmd[0], Icmd[1]), gm, mrdp_c, cp, ctrl)
            Icmd[0] = ctrl[K_I1C]
            Icmd[1] = ctrl[K_I2C]
        if step == 1:
            rec[0] = sample
            crec[0] = ctrl
        # write: the drivers see the command held d_out steps ago (slot step % (d_out+1) was written
        # at step - d_out; read before this step's write)
        if d_out > 0:
            c1 = cmd_hist[step % (d_out + 1), 0]
            c2 = cmd_hist[step % (d_out + 1), 1]
            cmd_hist[(step - 1) % (d_out + 1), 0] = Icmd[0]
            cmd_hist[(step - 1) % (d_out + 1), 1] = Icmd[1]
        else:
            c1 = Icmd[0]
            c2 = Icmd[1]
        cmdv[0] = c1
        cmdv[1] = c2
        gk.advance_mrd(X, step - 1, 1, dt, pp, G, H, K0, P, R, phi1, prof, dp, mrdp, I_applied, cmdv, dpar, tau1, tau2,
                       r1max, r2max, Imax, work, dist, sample)
        if d_in > 0:
            hist[step % (d_in + 1)] = sample
        if step % record_every == 0:
            k += 1
            rec[k] = sample
            crec[k] = ctrl
            # estimation errors against the true state
            for j in range(2 * n):
                erec[k, j] = Xh[j] - X[j]
            s_, sd_, sdd_, l, v, vdot = profile_state(step * dt, prof)
            eta_t, etad_t, fT_t, gT_t = output_terms(X, sample[gk.R_T1], sample[gk.R_T2], l, v, vdot, 0.0, pp, G, H,
                                                     K0, R, phi1)
            erec[k, 2 * n] = ctrl[K_ETAD] - etad_t
            erec[k, 2 * n + 1] = xmd1_h - sample[gk.R_XMD1]
            erec[k, 2 * n + 2] = xmd2_h - sample[gk.R_XMD2]
            erec[k, 2 * n + 3] = nis
    return k + 1


N_ERR_EXTRA = 4  # eta_dot err, xmd1 err, xmd2 err, NIS


def simulate_output_feedback(plant: Plant, strategy, *, control_rate_hz: float = 500.0, delay_in_s: float = 1e-3,
                             delay_out_s: float = 1e-3, load_cell_fs_N: float = 5.0e5, load_cell_noise_fs: float = 0.005,
                             disp_noise_m: float = 1e-3, current_noise_A: float = 0.005, bias=None, quant=None,
                             seed: int = 1, dt: float | None = None, record_every: int = 10, t_end: float | None = None,
                             observer_tuning: dict | None = None) -> SimResult:
    """Closed loop with the Kalman observer, sampled control at control_rate_hz (zero-order hold), and a
    measurement model (noise std: load cells load_cell_noise_fs * load_cell_fs_N, displacement
    disp_noise_m, currents current_noise_A; bias and quantisation per channel [T1, T2, xm1, xm2, I1, I2];
    delays in/out). Deterministic for a given seed. Results carry the estimation errors in
    data['est_err'] (rows: chi (n), chi_dot (n), eta_dot, xmd1, xmd2, NIS). Not RT-safe (allocates)."""
    from controller.law.observer_model import initial_covariance, noise_matrices

    cfg = plant.cfg
    model = strategy.model(plant)
    dt = cfg["model"]["dt"] if dt is None else float(dt)
    k = int(round(1.0 / (control_rate_hz * dt)))
    if k < 1 or abs(k * dt * control_rate_hz - 1.0) > 1e-6:
        raise ValueError(f"control rate {control_rate_hz} Hz is not an integer divisor of 1/dt = {1 / dt:g} Hz")
    d_in = int(round(delay_in_s / dt))
    d_out = int(round(delay_out_s / dt))
    t_end = plant.profile.tf if t_end is None else float(t_end)
    nsteps = int(round(t_end / dt))
    nrec = nsteps // record_every + 1
    b = plant.basis
    n = 2 * b.N + 1
    sigma_T = load_cell_noise_fs * load_cell_fs_N
    tune = {"q_acc": 1e-3, "q_d": 1e-4, "q_db": 1e6, "q_F": 1e10, **(observer_tuning or {})}
    Qc, Rm = noise_matrices(b.N, model.pp, sigma_T, disp_noise_m, tune["q_acc"], tune["q_d"], tune["q_db"],
                            tune["q_F"])
    Qk = Qc * (k * dt)
    rng = np.random.default_rng(seed)
    ncontrol = nsteps // k + 2
    noise = rng.standard_normal((ncontrol, 6)) * np.array([sigma_T, sigma_T, disp_noise_m, disp_noise_m,
                                                             current_noise_A, current_noise_A])
    bias = np.zeros(6) if bias is None else np.asarray(bias, dtype=float)
    quant = np.zeros(6) if quant is None else np.asarray(quant, dtype=float)
    no = 2 * n + 6
    x0 = np.zeros(no)
    P0 = initial_covariance(b.N)
    rec = np.zeros((nrec, gk.N_REC))
    crec = np.zeros((nrec, N_CTRL))
    erec = np.zeros((nrec, 2 * n + N_ERR_EXTRA))
    X = plant.initial_state()
    a = cfg["actuator"]
    t0 = time.perf_counter()
    run_output_feedback(X, dt, nsteps, record_every, k, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, plant.prof,
                        plant.dp, plant.mrdp, model.pp, model.mrdp, strategy.params(), a["tau1"], a["tau2"], a["r1max"], a["r2max"],
                        a["Imax"], d_in, d_out, noise, bias, quant, Qk, Rm, x0, P0, rec, crec, erec)
    wall = time.perf_counter() - t0
    res = _finish(plant, strategy, dt, record_every, rec, wall, X)
    for j, name in enumerate(CTRL_CHANNELS):
        res.data[name] = crec[:, j].copy()
    res.data["est_err"] = erec
    from controller.study.actuator_indices import actuator_indices

    res.indices["actuator"] = actuator_indices(res.data, plant.eta_max, a["Imax"], a["eps_p"])
    e = erec[1:]
    res.indices["estimation"] = {
        "chi_rms": float(np.sqrt(np.mean(e[:, :n] ** 2))),
        "q_rope_rms": float(np.sqrt(np.mean(e[:, :2 * b.N] ** 2))),
        "y_rms_m": float(np.sqrt(np.mean(e[:, 2 * b.N] ** 2))),
        "chi_dot_rms": float(np.sqrt(np.mean(e[:, n:2 * n] ** 2))),
        "eta_dot_rms": float(np.sqrt(np.mean(e[:, 2 * n] ** 2))),
        "xm_dot_rms_m_s": float(np.sqrt(np.mean(e[:, 2 * n + 1:2 * n + 3] ** 2))),
        "nis_mean": float(np.mean(e[:, 2 * n + 3])),
    }
    res.indices["output_feedback"] = {"control_rate_hz": control_rate_hz, "delay_in_s": d_in * dt,
                                      "delay_out_s": d_out * dt, "load_cell_sigma_N": sigma_T,
                                      "disp_sigma_m": disp_noise_m, "current_sigma_A": current_noise_A, "seed": seed}
    return res
