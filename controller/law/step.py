"""The service's control step, fused into one compiled call: observer (build the model at the current
length, discretise, Kalman predict + update) -> stroke-state estimate -> realised damper forces from
the measured currents -> control pipeline -> driver prediction. RT-safe after construction: all
working memory lives in `StepWorkspace`, allocated once."""
from __future__ import annotations

import numba
import numpy as np

from plant_sim.model.driver import driver_step
from plant_sim.model.galerkin import P_T1S, P_T2S
from plant_sim.model.mrd import amplitude_update, f_mrd

from controller.law.observer import (build_model, discretize, initial_covariance, kf_step, measurement_matrix, noise_matrices,
                       observer_scratch, single_thread_blas)
from controller.law.pipeline import K_I1C, K_I2C, N_CTRL, control_step

# output row of the fused step: the pipeline row followed by these
S_XM1, S_XM2, S_XMD1, S_XMD2, S_FM1, S_FM2, S_IP1, S_IP2, S_NIS, S_V1, S_V2 = range(N_CTRL, N_CTRL + 11)
N_STEP_OUT = N_CTRL + 11


@numba.njit(cache=True)
def fused_step(meas, l, v, vdot, h, hc, nsub, pp, G, H, K0, P, R, phi1, mrdp, cp, drv, xo, Po, A, Bu, Phi, Gam, Hm,
               Qk, Rm, W1, W2, Sc, u, z, out):
    """meas = [T1, T2, xm1, xm2, I1, I2] (load cells [N], displacements [m], measured currents [A]);
    l, v, vdot from the encoder; h time since the previous step [s] (one control period, or several after
    the loop skipped periods; Qk must be Qc h and nsub RK4 sub-steps cover h); hc control period [s] (the
    driver prediction is for the next step); drv = [tau1, tau2, r1max, r2max, Imax];
    out: the step row (pipeline channels, then stroke estimates, forces, predicted currents, NIS, V).
    The previous row is read for the previous commands, predicted currents and amplitudes. RT-safe."""
    N = phi1.shape[0]
    n = 2 * N + 1
    build_model(l, v, vdot, pp, G, H, K0, P, R, phi1, A, Bu)
    discretize(A, Bu, h, nsub, Phi, Gam, W1, W2, Sc)
    z[0] = meas[0] - pp[P_T1S]
    z[1] = meas[1] - pp[P_T2S]
    z[2] = meas[2]
    z[3] = meas[3]
    nis = kf_step(xo, Po, z, u, Phi, Gam, Hm, Qk, Rm, W1, W2, Sc)
    xm1 = xo[2 * N]
    xm2 = xo[2 * N]
    xmd1 = xo[n + 2 * N]
    xmd2 = xo[n + 2 * N]
    for r in range(N):
        xm1 -= phi1[r] * xo[r]
        xm2 -= phi1[r] * xo[N + r]
        xmd1 -= phi1[r] * xo[n + r]
        xmd2 -= phi1[r] * xo[n + N + r]
    V1 = amplitude_update(out[S_V1], xmd1, h, mrdp)
    V2 = amplitude_update(out[S_V2], xmd2, h, mrdp)
    F1 = f_mrd(xm1, xmd1, meas[4], V1, mrdp)
    F2 = f_mrd(xm2, xmd2, meas[5], V2, mrdp)
    I1_prev = out[K_I1C]
    I2_prev = out[K_I2C]
    control_step(xo[:2 * n], meas[0], meas[1], xm1, xm2, xmd1, xmd2, V1, V2, F1, F2, l, v, vdot, F1 + F2, I1_prev,
                 I2_prev, pp, G, H, K0, R, phi1, mrdp, cp, out)
    out[S_IP1] = driver_step(out[S_IP1], out[K_I1C], hc, drv[0], drv[2], drv[4])
    out[S_IP2] = driver_step(out[S_IP2], out[K_I2C], hc, drv[1], drv[3], drv[4])
    out[S_XM1] = xm1
    out[S_XM2] = xm2
    out[S_XMD1] = xmd1
    out[S_XMD2] = xmd2
    out[S_FM1] = F1
    out[S_FM2] = F2
    out[S_NIS] = nis
    out[S_V1] = V1
    out[S_V2] = V2


# Segments of the workspace arena (one float64 buffer holding every array of the step): (name, 2-D?)
_SEGMENTS = (("meas", False), ("pp", False), ("G", True), ("H", True), ("K0", False), ("P", False), ("R", False),
             ("phi1", False), ("mrdp", False), ("cp", False), ("drv", False), ("xo", False), ("Po", True), ("A", True),
             ("Bu", True), ("Phi", True), ("Gam", True), ("Hm", True), ("Qk", True), ("Rm", True), ("W1", True),
             ("W2", True), ("Sc", True), ("u", False), ("z", False), ("out", False), ("period", False))
(G_MEAS, G_PP, G_G, G_H, G_K0, G_P, G_R, G_PHI1, G_MRDP, G_CP, G_DRV, G_XO, G_PO, G_A, G_BU, G_PHI, G_GAM, G_HM, G_QK,
 G_RM, G_W1, G_W2, G_SC, G_U, G_Z, G_OUT, G_HP) = range(len(_SEGMENTS))
_ALIGN = 8  # segment offsets in doubles: 64-byte aligned rows for the vector units and BLAS


@numba.njit(cache=True)
def fused_step_arena(arena, lay, nsub, T1, T2, xm1, xm2, I1, I2, l, v, vdot):
    """`fused_step` on the views of one workspace arena: the whole step crosses from Python into
    compiled code once with 12 arguments instead of 31 (argument unboxing was ~3 us of the step, and
    every unboxed array costs a runtime handle: 2 per step now instead of 31). RT-safe."""
    # views of the arena (taken here rather than in a helper: fewer reference-count operations)
    o = lay[G_MEAS, 0]
    meas = arena[o:o + lay[G_MEAS, 1]]
    o = lay[G_PP, 0]
    pp = arena[o:o + lay[G_PP, 1]]
    o = lay[G_G, 0]
    g = arena[o:o + lay[G_G, 1] * lay[G_G, 2]].reshape((lay[G_G, 1], lay[G_G, 2]))
    o = lay[G_H, 0]
    h = arena[o:o + lay[G_H, 1] * lay[G_H, 2]].reshape((lay[G_H, 1], lay[G_H, 2]))
    o = lay[G_K0, 0]
    k0 = arena[o:o + lay[G_K0, 1]]
    o = lay[G_P, 0]
    pvec = arena[o:o + lay[G_P, 1]]
    o = lay[G_R, 0]
    r = arena[o:o + lay[G_R, 1]]
    o = lay[G_PHI1, 0]
    phi1 = arena[o:o + lay[G_PHI1, 1]]
    o = lay[G_MRDP, 0]
    mrdp = arena[o:o + lay[G_MRDP, 1]]
    o = lay[G_CP, 0]
    cp = arena[o:o + lay[G_CP, 1]]
    o = lay[G_DRV, 0]
    drv = arena[o:o + lay[G_DRV, 1]]
    o = lay[G_XO, 0]
    xo = arena[o:o + lay[G_XO, 1]]
    o = lay[G_PO, 0]
    po = arena[o:o + lay[G_PO, 1] * lay[G_PO, 2]].reshape((lay[G_PO, 1], lay[G_PO, 2]))
    o = lay[G_A, 0]
    a = arena[o:o + lay[G_A, 1] * lay[G_A, 2]].reshape((lay[G_A, 1], lay[G_A, 2]))
    o = lay[G_BU, 0]
    bu = arena[o:o + lay[G_BU, 1] * lay[G_BU, 2]].reshape((lay[G_BU, 1], lay[G_BU, 2]))
    o = lay[G_PHI, 0]
    phi = arena[o:o + lay[G_PHI, 1] * lay[G_PHI, 2]].reshape((lay[G_PHI, 1], lay[G_PHI, 2]))
    o = lay[G_GAM, 0]
    gam = arena[o:o + lay[G_GAM, 1] * lay[G_GAM, 2]].reshape((lay[G_GAM, 1], lay[G_GAM, 2]))
    o = lay[G_HM, 0]
    hm = arena[o:o + lay[G_HM, 1] * lay[G_HM, 2]].reshape((lay[G_HM, 1], lay[G_HM, 2]))
    o = lay[G_QK, 0]
    qk = arena[o:o + lay[G_QK, 1] * lay[G_QK, 2]].reshape((lay[G_QK, 1], lay[G_QK, 2]))
    o = lay[G_RM, 0]
    rm = arena[o:o + lay[G_RM, 1] * lay[G_RM, 2]].reshape((lay[G_RM, 1], lay[G_RM, 2]))
    o = lay[G_W1, 0]
    w1 = arena[o:o + lay[G_W1, 1] * lay[G_W1, 2]].reshape((lay[G_W1, 1], lay[G_W1, 2]))
    o = lay[G_W2, 0]
    w2 = arena[o:o + lay[G_W2, 1] * lay[G_W2, 2]].reshape((lay[G_W2, 1], lay[G_W2, 2]))
    o = lay[G_SC, 0]
    sc = arena[o:o + lay[G_SC, 1] * lay[G_SC, 2]].reshape((lay[G_SC, 1], lay[G_SC, 2]))
    o = lay[G_U, 0]
    u = arena[o:o + lay[G_U, 1]]
    o = lay[G_Z, 0]
    z = arena[o:o + lay[G_Z, 1]]
    o = lay[G_OUT, 0]
    out = arena[o:o + lay[G_OUT, 1]]
    o = lay[G_HP, 0]
    hp = arena[o:o + lay[G_HP, 1]]
    meas[0] = T1
    meas[1] = T2
    meas[2] = xm1
    meas[3] = xm2
    meas[4] = I1
    meas[5] = I2
    fused_step(meas, l, v, vdot, hp[0], hp[1], nsub, pp, g, h, k0, pvec, r, phi1, mrdp, cp, drv, xo, po, a, bu, phi, gam, hm, qk,
               rm, w1, w2, sc, u, z, out)


class StepWorkspace:
    """All state and working memory of the fused step (observer + pipeline), in one float64 arena;
    the attributes (xo, Po, out, drv, ...) are views into it. The plant's arrays and the law's parameter
    vector (`law`: a `controller.law.params.LawParams`) are copied in at construction (they are constants of a configured service). Not RT-safe to
    build; `step()` is RT-safe."""

    def __init__(self, plant, law, cfg) -> None:
        b = plant.basis
        self.plant = plant
        self.b = b
        N = b.N
        n = 2 * N + 1
        no = 2 * n + 6
        # the step's BLAS products must never wake OpenBLAS worker threads (observer.single_thread_blas)
        self.blas_threads = single_thread_blas()
        self.h = 1.0 / cfg["service"]["control_rate_hz"]
        self.nsub = int(cfg["observer"]["nsub"])
        s, o = cfg["sensors"], cfg["observer"]
        Qc, Rm = noise_matrices(N, plant.pp, s["load_cell_noise_fs"] * s["load_cell_fs"], s["disp_noise"],
                                o["q_acc"], o["q_d"], o["q_db"], o["q_F"])
        a = cfg["actuator"]
        Hm = np.zeros((4, no))
        measurement_matrix(plant.pp, b.phi1, Hm)
        init = {"meas": np.zeros(6), "pp": plant.pp, "G": b.G, "H": b.H, "K0": b.K0, "P": b.P, "R": b.R,
                "phi1": b.phi1, "mrdp": plant.mrdp, "cp": law.vector,
                "drv": np.array([a["tau1"], a["tau2"], a["r1max"], a["r2max"], a["Imax"]]), "xo": np.zeros(no),
                "Po": initial_covariance(N), "A": np.zeros((no, no)), "Bu": np.zeros((no, 1)),
                "Phi": np.zeros((no, no)), "Gam": np.zeros((no, 1)), "Hm": Hm, "Qk": Qc * self.h, "Rm": Rm,
                "W1": np.zeros((no, no)), "W2": np.zeros((no, no)), "Sc": observer_scratch(no), "u": np.ones(1),
                "z": np.zeros(4), "out": np.zeros(N_STEP_OUT),
                "period": np.array([self.h, self.h])}   # [time since the previous step, control period]
        lay = np.zeros((len(_SEGMENTS), 3), dtype=np.int64)
        off = 0
        for k, (name, two_d) in enumerate(_SEGMENTS):
            arr = np.asarray(init[name], dtype=np.float64)
            if arr.ndim != (2 if two_d else 1):
                raise ValueError(f"step workspace: {name} has shape {arr.shape}, expected {'2-D' if two_d else '1-D'}")
            lay[k] = (off, arr.shape[0], arr.shape[1] if two_d else 0)
            off += -(-arr.size // _ALIGN) * _ALIGN
        self.arena = np.zeros(off + _ALIGN)
        self.lay = lay
        for k, (name, two_d) in enumerate(_SEGMENTS):
            o0, r, c = (int(x) for x in lay[k])
            view = self.arena[o0:o0 + (r * c if two_d else r)]
            if two_d:
                view = view.reshape(r, c)
            view[...] = init[name]
            setattr(self, name, view)
        self.out[S_V1] = self.out[S_V2] = plant.mrd.v_floor_mm_s
        # kept so reset() and set_interval() (also called from the loop) do not allocate
        self._Qc = Qc
        self._k = 1
        self._nsub_k = self.nsub
        self._P0 = initial_covariance(N)
        self._P0_moving = initial_covariance(N, moving=True)

    def reset(self, moving: bool = False) -> None:
        """Forget the estimate and the previous commands (start-up, re-activation, a new trip, after a
        FAULT). RT-safe (copies into the preallocated arena)."""
        self.xo[:] = 0.0
        self.Po[:] = self._P0_moving if moving else self._P0
        self.out[:] = 0.0
        self.out[S_V1] = self.out[S_V2] = self.plant.mrd.v_floor_mm_s

    def set_interval(self, k: int) -> None:
        """The next steps propagate the estimate over k control periods (k >= 1; the loop skipped k - 1
        periods after an overrun): discretisation interval k h with k times the RK4 sub-steps (the same
        sub-step length, so the same stability) and process noise Qc k h. set_interval(1) after the step.
        RT-safe (in place; nothing to do when k is unchanged)."""
        if k == self._k:
            return
        hk = k * self.h
        self.period[0] = hk
        np.multiply(self._Qc, hk, out=self.Qk)
        self._nsub_k = k * self.nsub
        self._k = k

    def step(self, T1, T2, xm1, xm2, I1, I2, l, v, vdot) -> np.ndarray:
        """One control step; returns the output row (view, overwritten next step). RT-safe."""
        fused_step_arena(self.arena, self.lay, self._nsub_k, T1, T2, xm1, xm2, I1, I2, l, v, vdot)
        return self.out


class ReferenceStep:
    """The straightforward implementation of the same step, for tests and benchmarks: filterpy's
    KalmanFilter (predict + update, Joseph-form covariance) on the model rebuilt at the current length
    and discretised every step — exactly (scipy's matrix exponential of the augmented system,
    `exact=True`) or with the same RK4 transition written as dense numpy products (`exact=False`,
    `observer.discretize_reference`) — then the stroke estimates with numpy, the amplitude envelopes, the
    realised damper forces, the control pipeline as plain Python (`control_step.py_func` by default; its
    stage functions are compiled, which only favours the reference) and the driver prediction. No
    precomputation; the output row has the layout of `StepWorkspace.out`. Not RT-safe."""

    def __init__(self, plant, law, cfg, exact: bool = True, pipeline=None) -> None:
        from controller.law.observer import FilterpyObserver

        s, o = cfg["sensors"], cfg["observer"]
        self.plant = plant
        self.cp = law.vector
        self.h = 1.0 / cfg["service"]["control_rate_hz"]
        self.obs = FilterpyObserver(plant, self.h, s["load_cell_noise_fs"] * s["load_cell_fs"], s["disp_noise"],
                                    o["q_acc"], o["q_d"], o["q_db"], exact=exact, nsub=int(o["nsub"]), q_F=o["q_F"])
        a = cfg["actuator"]
        self.drv = (a["tau1"], a["tau2"], a["r1max"], a["r2max"], a["Imax"])
        self.pipeline = control_step.py_func if pipeline is None else pipeline
        self.out = np.zeros(N_STEP_OUT)
        self.out[S_V1] = self.out[S_V2] = plant.mrd.v_floor_mm_s

    @property
    def x(self) -> np.ndarray:
        """Full observer state estimate (view)."""
        return self.obs.kf.x

    @property
    def P(self) -> np.ndarray:
        """Observer covariance (view)."""
        return self.obs.kf.P

    def step(self, T1, T2, xm1, xm2, I1, I2, l, v, vdot) -> np.ndarray:
        """One control step; returns the output row (overwritten next step). Not RT-safe."""
        p = self.plant
        b = p.basis
        N = b.N
        n = 2 * N + 1
        out = self.out
        nis = self.obs.step(T1, T2, xm1, xm2, l, v, vdot)
        x = self.obs.kf.x
        xm1e = x[2 * N] - b.phi1 @ x[:N]
        xm2e = x[2 * N] - b.phi1 @ x[N:2 * N]
        xmd1 = x[n + 2 * N] - b.phi1 @ x[n:n + N]
        xmd2 = x[n + 2 * N] - b.phi1 @ x[n + N:n + 2 * N]
        V1 = amplitude_update(out[S_V1], xmd1, self.h, p.mrdp)
        V2 = amplitude_update(out[S_V2], xmd2, self.h, p.mrdp)
        F1 = f_mrd(xm1e, xmd1, I1, V1, p.mrdp)
        F2 = f_mrd(xm2e, xmd2, I2, V2, p.mrdp)
        self.pipeline(x[:2 * n], T1, T2, xm1e, xm2e, xmd1, xmd2, V1, V2, F1, F2, l, v, vdot, F1 + F2, out[K_I1C],
                      out[K_I2C], p.pp, b.G, b.H, b.K0, b.R, b.phi1, p.mrdp, self.cp, out)
        d = self.drv
        out[S_IP1] = driver_step(out[S_IP1], out[K_I1C], self.h, d[0], d[2], d[4])
        out[S_IP2] = driver_step(out[S_IP2], out[K_I2C], self.h, d[1], d[3], d[4])
        out[S_XM1], out[S_XM2], out[S_XMD1], out[S_XMD2] = xm1e, xm2e, xmd1, xmd2
        out[S_FM1], out[S_FM2], out[S_NIS], out[S_V1], out[S_V2] = F1, F2, nis, V1, V2
        return out
