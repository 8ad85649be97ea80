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

from controller.law.blas_threads import single_thread_blas
from controller.law.bundles import Dampers, GalerkinModel, KalmanArrays, Motion, Previous
from controller.law.kalman import observer_scratch, observer_update
from controller.law.observer_model import initial_covariance, measurement_matrix, noise_matrices
from controller.law.pipeline import K_I1C, K_I2C, N_CTRL, control_period

# output row of the fused step: the pipeline row followed by these
S_XM1, S_XM2, S_XMD1, S_XMD2, S_FM1, S_FM2, S_IP1, S_IP2, S_NIS, S_V1, S_V2 = range(N_CTRL, N_CTRL + 11)
N_STEP_OUT = N_CTRL + 11


@numba.njit(cache=True)
def fused_step(meas, motion, dt, period, nsub, gm, mrdp, cp, drv, kf, out):
    """meas = [T1, T2, xm1, xm2, I1, I2] (load cells [N], displacements [m], measured currents [A]);
    motion (bundles.Motion) from the encoder; dt the time since the previous step [s] (one control
    period, or several after the loop skipped periods; kf.Q must be Qc dt and nsub RK4 sub-steps cover
    dt); period the control period [s] (the driver prediction is for the next step); gm the
    GalerkinModel, mrdp the MRD parameters, cp the controller parameters; drv = [tau1, tau2, r1max,
    r2max, Imax]; kf the observer's KalmanArrays; out: the step row (pipeline channels, then stroke
    estimates, forces, predicted currents, NIS, V). The previous row is read for the previous commands,
    predicted currents and amplitudes. RT-safe."""
    phi1 = gm.phi1
    xo = kf.x
    z = kf.z
    N = phi1.shape[0]
    n = 2 * N + 1
    z[0] = meas[0] - gm.pp[P_T1S]
    z[1] = meas[1] - gm.pp[P_T2S]
    z[2] = meas[2]
    z[3] = meas[3]
    nis = observer_update(kf, gm, motion, dt, nsub)
    # stroke and stroke rate of damper i: xm_i = y - phi1 . q_i (and the same for the rates)
    xm1 = xo[2 * N]
    xm2 = xo[2 * N]
    xmd1 = xo[n + 2 * N]
    xmd2 = xo[n + 2 * N]
    for r in range(N):
        xm1 -= phi1[r] * xo[r]
        xm2 -= phi1[r] * xo[N + r]
        xmd1 -= phi1[r] * xo[n + r]
        xmd2 -= phi1[r] * xo[n + N + r]
    V1 = amplitude_update(out[S_V1], xmd1, dt, mrdp)
    V2 = amplitude_update(out[S_V2], xmd2, dt, mrdp)
    F1 = f_mrd(xm1, xmd1, meas[4], V1, mrdp)
    F2 = f_mrd(xm2, xmd2, meas[5], V2, mrdp)
    control_period(xo[:2 * n], meas[0], meas[1], Dampers(xm1, xm2, xmd1, xmd2, V1, V2, F1, F2), motion,
                   Previous(F1 + F2, out[K_I1C], out[K_I2C]), gm, mrdp, cp, out)
    out[S_IP1] = driver_step(out[S_IP1], out[K_I1C], period, drv[0], drv[2], drv[4])
    out[S_IP2] = driver_step(out[S_IP2], out[K_I2C], period, drv[1], drv[3], drv[4])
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
(SEG_MEAS, SEG_PP, SEG_G, SEG_H, SEG_K0, SEG_P, SEG_R, SEG_PHI1, SEG_MRDP, SEG_CP, SEG_DRV, SEG_XO, SEG_PO, SEG_A,
 SEG_BU, SEG_PHI, SEG_GAM, SEG_HM, SEG_QK, SEG_RM, SEG_W1, SEG_W2, SEG_SC, SEG_U, SEG_Z, SEG_OUT,
 SEG_PERIOD) = range(len(_SEGMENTS))
_ALIGN = 8  # segment offsets in doubles: 64-byte aligned rows for the vector units and BLAS


@numba.njit(cache=True, inline="always")
def _vector(arena, lay, k):
    """Segment k of the arena as a vector (layout row lay[k] = [offset, length, 0]). RT-safe."""
    o = lay[k, 0]
    return arena[o:o + lay[k, 1]]


@numba.njit(cache=True, inline="always")
def _matrix(arena, lay, k):
    """Segment k of the arena as a matrix (layout row lay[k] = [offset, rows, columns]). RT-safe."""
    o = lay[k, 0]
    return arena[o:o + lay[k, 1] * lay[k, 2]].reshape((lay[k, 1], lay[k, 2]))


@numba.njit(cache=True)
def fused_step_arena(arena, lay, nsub, T1, T2, xm1, xm2, I1, I2, l, v, vdot):
    """`fused_step` on the views of one workspace arena: the whole step crosses from Python into
    compiled code once with 12 arguments instead of one per array (argument unboxing was ~3 us of the
    step, and every unboxed array costs a runtime handle: 2 per step). RT-safe."""
    gm = GalerkinModel(_vector(arena, lay, SEG_PP), _matrix(arena, lay, SEG_G), _matrix(arena, lay, SEG_H),
                       _vector(arena, lay, SEG_K0), _vector(arena, lay, SEG_P), _vector(arena, lay, SEG_R),
                       _vector(arena, lay, SEG_PHI1))
    kf = KalmanArrays(_vector(arena, lay, SEG_XO), _matrix(arena, lay, SEG_PO), _vector(arena, lay, SEG_Z),
                      _vector(arena, lay, SEG_U), _matrix(arena, lay, SEG_A), _matrix(arena, lay, SEG_BU),
                      _matrix(arena, lay, SEG_PHI), _matrix(arena, lay, SEG_GAM), _matrix(arena, lay, SEG_HM),
                      _matrix(arena, lay, SEG_QK), _matrix(arena, lay, SEG_RM), _matrix(arena, lay, SEG_W1),
                      _matrix(arena, lay, SEG_W2), _matrix(arena, lay, SEG_SC))
    meas = _vector(arena, lay, SEG_MEAS)
    meas[0] = T1
    meas[1] = T2
    meas[2] = xm1
    meas[3] = xm2
    meas[4] = I1
    meas[5] = I2
    period = _vector(arena, lay, SEG_PERIOD)   # [time since the previous step, control period]
    fused_step(meas, Motion(l, v, vdot), period[0], period[1], nsub, gm, _vector(arena, lay, SEG_MRDP),
               _vector(arena, lay, SEG_CP), _vector(arena, lay, SEG_DRV), kf, _vector(arena, lay, SEG_OUT))


class StepWorkspace:
    """All state and working memory of the fused step (observer + pipeline), in one float64 arena;
    the attributes (xo, Po, out, drv, ...) are views into it. The plant's arrays and the law's parameter
    vector (`law`: a `controller.law.params.LawParams`) are copied in at construction (constants of a
    configured service). Not RT-safe to build; `step()` is RT-safe."""

    def __init__(self, plant, law, cfg) -> None:
        b = plant.basis
        self.plant = plant
        self.b = b
        N = b.N
        n = 2 * N + 1
        no = 2 * n + 6
        # the step's BLAS products must never wake OpenBLAS worker threads (blas_threads.single_thread_blas)
        self.blas_threads = single_thread_blas()
        self.control_period_s = 1.0 / cfg["service"]["control_rate_hz"]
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
                "Phi": np.zeros((no, no)), "Gam": np.zeros((no, 1)), "Hm": Hm, "Qk": Qc * self.control_period_s,
                "Rm": Rm, "W1": np.zeros((no, no)), "W2": np.zeros((no, no)), "Sc": observer_scratch(no),
                "u": np.ones(1), "z": np.zeros(4), "out": np.zeros(N_STEP_OUT),
                "period": np.full(2, self.control_period_s)}   # [time since the previous step, control period]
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
        periods after an overrun): discretisation interval k times the control period with k times the RK4
        sub-steps (the same sub-step length, so the same stability) and the process noise of that
        interval. set_interval(1) after the step.
        RT-safe (in place; nothing to do when k is unchanged)."""
        if k == self._k:
            return
        span = k * self.control_period_s
        self.period[0] = span
        np.multiply(self._Qc, span, out=self.Qk)
        self._nsub_k = k * self.nsub
        self._k = k

    def step(self, T1, T2, xm1, xm2, I1, I2, l, v, vdot) -> np.ndarray:
        """One control step; returns the output row (view, overwritten next step). RT-safe."""
        fused_step_arena(self.arena, self.lay, self._nsub_k, T1, T2, xm1, xm2, I1, I2, l, v, vdot)
        return self.out
