"""The service's update phase compiled: one call per period runs the input checks, the drivers' lag bank, the
eta filter, the load at rest, the fused control step (controller/law/step.py ``fused_step_arena``), the
estimator check, the driver-current prediction, the transient watch and the interlock on the service's state
arena (controller/safety/arena.py: one float64 and one int64 array holding every component's state vectors,
sliced by the layout ``L`` in the order of ``SEGMENTS``).

``HoistService.update`` (controller/service/hoist.py) reads the measurement, calls ``update_kernel`` and
does in Python only what the kernel reports by a flag: the estimator's restart (``StepWorkspace.reset``) or
its propagation over skipped periods (``set_interval``) before the step (the kernel then stops before the
step, F_PRE, and the same call with ``resume`` continues after Python has done it), the pre-trip advisory at rest and at
departure, the acknowledgement's event, the transition note. The arithmetic is the former Python update's
statement by statement (tests/oracles/python_service.py; tests/test_update_kernel_service.py compares the
two period by period).

Returns (flags, code, I1, I2, eta, eta_f, margin): the flags below, code = state << 8 | reason of the
interlock after the period, the commanded currents [A], the measured and filtered imbalance and the margin.
RT-safe: no allocation (slices of the arenas are views), no logging, no I/O.
"""
from __future__ import annotations

import math

import numba

from io_adapters.states import HoistingPhase, InterlockState, Reason

from controller.law.driver_lag import bank_reset_model, bank_restart, bank_update
from controller.law.pipeline import K_ETAD, K_I1C, K_I2C
from controller.law.step import S_IP1, S_IP2, S_NIS, SEG_DRV, SEG_OUT, fused_step_arena
from controller.safety import health_kernel as H
from controller.safety import interlock_kernel as IL
from controller.safety.encoder import encoder_restart
from controller.safety.eta_filter import EF_INIT, filter_follow_load, filter_update
from controller.safety.transient import transient_restart, transient_update
from controller.service.rest_load import RL_FAULT, RL_INIT, RL_W_REST, rest_at_rest, rest_depart
from plant_sim.model.driver import driver_step

#: the arrays of the arena in order: the service's own state (floats, ints), the fallback table (N_CODES x 2),
#: the eta filter, the health monitor, the encoder check, the replay check, the driver-lag bank (its 12
#: arrays), the transient watch, the interlock, the load at rest
SEGMENTS = ("svc_F", "svc_I", "fallback", "filter_F", "health_F", "health_I", "encoder_F", "encoder_I", "replay_F",
            "replay_I", "lag_hist", "lag_uhist", "lag_err", "lag_taus", "lag_rmaxs", "lag_em1s", "lag_last",
            "lag_nominal", "lag_params", "lag_pos", "lag_delays", "lag_cur", "transient_F", "transient_I", "interlock_F",
            "interlock_I", "rest_F", "rest_I")
(G_SVC_F, G_SVC_I, G_FB, G_EF, G_H_F, G_H_I, G_E_F, G_E_I, G_R_F, G_R_I, G_HIST, G_UHIST, G_ERR, G_TAUS, G_RMAXS,
 G_EM1S, G_LAST, G_NOMINAL, G_PARAMS, G_POS, G_DELAYS, G_CUR, G_T_F, G_T_I, G_IL_F, G_IL_I, G_RL_F,
 G_RL_I) = range(len(SEGMENTS))

# the service's float state
(SV_ETA, SV_ETA_F, SV_MARGIN, SV_ETA_PEAK, SV_ETA_PEAK_T, SV_W_EXPECTED, SV_L, SV_V, SV_ICMD1, SV_ICMD2, SV_L0,
 SV_G, SV_ETA_MAX, SV_PLAUS_TOL, SV_PERIOD, SV_IP1, SV_IP2, SV_D) = range(18)
SV_F_SIZE = 18
# the service's int state: flags of the previous period, counters, what the first part of a split period
# left for the second
(SV_REST_LAST, SV_STEPPED_LAST, SV_PHASE_LAST, SV_PRED_VALID, SV_SKIPS, SV_STEPS, SV_STEPPED, SV_FAULT, SV_RUN_STEP,
 SV_FRESH, SV_PRE_STATE, SV_PRE_REASON, SV_FLAGS, SV_REPLAY_NCH, SV_REPLAY_SIZE, SV_MAX_SPAN) = range(16)
SV_I_SIZE = 16

# flags of the returned word
F_PRE = 1         # stopped before the step: Python restarts or re-spans the estimator, then resumes the call
F_RESET = 2       # StepWorkspace.reset(moving=F_MOVING) before the step
F_MOVING = 4
F_SPAN = 8        # StepWorkspace.set_interval(periods) before the step, set_interval(1) after it
F_AT_REST = 16    # a trusted period at rest: the advisory follows the load (AdvisoryPort.at_rest)
F_DEPART = 32     # the trip departed: AdvisoryPort.depart
F_LOST = 64       # inputs not trusted: AdvisoryPort.inputs_lost
F_ACK = 128       # an acknowledgement was served (its event)
F_ACK_OK = 256    # and accepted

_IDLE, _ACCEL, _DECEL, _STOPPED = (int(HoistingPhase.IDLE), int(HoistingPhase.ACCELERATION),
                                   int(HoistingPhase.DECELERATION), int(HoistingPhase.STOPPED))
_WARN, _FAULT, _STARTUP = int(InterlockState.WARN), int(InterlockState.FAULT), int(InterlockState.STARTUP)
_NONE, _INPUT_RANGE, _INTERNAL, _LOAD_IMPLAUSIBLE = (int(Reason.NONE), int(Reason.INPUT_RANGE), int(Reason.INTERNAL),
                                                      int(Reason.LOAD_IMPLAUSIBLE))
#: Measurement.gap bits of the coil currents I1, I2
GAP_CURRENTS = 0b110000
NAN = math.nan


@numba.njit(cache=True, inline="always")
def _seg(A, L, j):
    """Array j of the layout as a vector of its arena A. RT-safe."""
    o = L[j, 0]
    return A[o:o + L[j, 1]]


@numba.njit(cache=True, inline="always")
def _seg2(A, L, j):
    o = L[j, 0]
    return A[o:o + L[j, 1]].reshape((L[j, 2], L[j, 3]))


@numba.njit(cache=True, inline="always")
def _seg3(A, L, j):
    o = L[j, 0]
    return A[o:o + L[j, 1]].reshape((L[j, 2], L[j, 3], L[j, 4]))


@numba.njit(cache=True)
def _pre(Fa, Ia, L, W, WL, t, T1, T2, xm1, xm2, I1, I2, s, sdot, phase, down, a_h, lift, v_max, payload_declared,
         payload_kg, fault, gap, fresh_bits, k, overruns, icmd1, icmd2):
    """The period up to the control step: the imbalance and its filter, input health, the lag bank, the
    load at rest, the decision to step; icmd1, icmd2 [A] the commands the drivers were given last period
    (after the limits). Returns the flags (F_PRE: Python acts first). RT-safe."""
    S = _seg(Fa, L, G_SVC_F)
    SI = _seg(Ia, L, G_SVC_I)
    HF = _seg(Fa, L, G_H_F)
    HI = _seg(Ia, L, G_H_I)
    EF = _seg(Fa, L, G_EF)
    RF = _seg(Fa, L, G_RL_F)
    RI = _seg(Ia, L, G_RL_I)
    ILF = _seg(Fa, L, G_IL_F)
    ILI = _seg(Ia, L, G_IL_I)
    out = _seg(W, WL, SEG_OUT)
    flags = 0
    S[SV_ICMD1] = icmd1
    S[SV_ICMD2] = icmd2
    D = T1 + T2
    # the PLC's trip: direction d = +1 up / -1 down; sddot from the hoisting phase and the planned a_h
    d = -1.0 if down != 0.0 else 1.0
    sddot = a_h if phase == _ACCEL else (-a_h if phase == _DECEL else 0.0)
    at_rest = phase == _IDLE or phase == _STOPPED
    eta = (T1 - T2) / D if D > 0.0 else 0.0
    S[SV_ETA] = eta
    # the interlock judges the low-passed measured eta (load-cell noise; docs/interlocks.md)
    eta_f = filter_update(EF, eta)
    S[SV_ETA_F] = eta_f
    S[SV_MARGIN] = S[SV_ETA_MAX] - abs(eta_f)
    fresh = fault == _NONE and D > 0.0 and math.isfinite(D)   # the transport found the inputs intact
    if fresh and abs(eta) > S[SV_ETA_PEAK]:
        S[SV_ETA_PEAK] = abs(eta)
        S[SV_ETA_PEAK_T] = t
    if gap & GAP_CURRENTS:
        # a driver-status frame after a gap: the tracking check and the prediction restart from the measurement
        H.set_prediction(HF, HI, NAN, NAN)
        SI[SV_PRED_VALID] = 0
    if k > 1:
        SI[SV_SKIPS] += 1
        # the stored prediction was for one period; the drivers have held the command for k
        H.set_prediction(HF, HI, NAN, NAN)
        SI[SV_PRED_VALID] = 0
        if k > SI[SV_MAX_SPAN]:
            SI[SV_STEPPED_LAST] = 0   # too long to propagate: the estimator restarts (wide prior)
    if fresh:
        # the drivers' lag from the commands they held over the last period and the measured currents
        hist = _seg3(Fa, L, G_HIST)
        uhist = _seg2(Fa, L, G_UHIST)
        err = _seg2(Fa, L, G_ERR)
        if SI[SV_PRED_VALID] != 0:
            P = _seg(Fa, L, G_PARAMS)
            bank_update(hist, uhist, _seg(Ia, L, G_POS), err, _seg2(Fa, L, G_TAUS), _seg2(Fa, L, G_RMAXS),
                        _seg2(Fa, L, G_EM1S), _seg(Ia, L, G_DELAYS), _seg(Ia, L, G_CUR), _seg(Fa, L, G_LAST),
                        _seg(W, WL, SEG_DRV), S[SV_ICMD1], S[SV_ICMD2], I1, I2, P[0], P[1], P[2], P[3])
        else:
            bank_restart(hist, uhist, err, I1, I2)
        fault = H.check_inputs(HF, HI, _seg(Fa, L, G_E_F), _seg(Ia, L, G_E_I), _seg(Ia, L, G_R_I), _seg(Fa, L, G_R_F),
                               SI[SV_REPLAY_NCH], SI[SV_REPLAY_SIZE], T1, T2, xm1, xm2, I1, I2, s, sdot, phase,
                               fresh_bits, overruns, k)
        if fault == _NONE and not (0.0 < lift < S[SV_L0] and a_h > 0.0 and v_max > 0.0):
            fault = _INPUT_RANGE   # a trip plan the rope cannot run (lift >= l0) or without speeds
    if fault == _NONE and fresh:
        if at_rest:
            # the gates follow the measured load at rest, the eta filter the noise of the coming trip's
            # smallest load D_min = W_rest (1 - a_h / g) (docs/interlocks.md)
            w_rest = rest_at_rest(RF, RI, D)
            IL.interlock_follow_load(ILF, w_rest)
            IL.interlock_set_lag(ILF, filter_follow_load(EF, w_rest * (1.0 - a_h / S[SV_G])))
            flags |= F_AT_REST
        elif SI[SV_REST_LAST] != 0:
            rest_depart(RF, RI, payload_declared != 0.0, payload_kg)
            flags |= F_DEPART
        SI[SV_REST_LAST] = 1 if at_rest else 0
    elif not fresh:
        RI[RL_INIT] = 1
        flags |= F_LOST
    # expected T1 + T2 = M (g + upward conveyance acceleration d sddot), M = W_rest / g
    S[SV_W_EXPECTED] = RF[RL_W_REST] * (1.0 + d * sddot / S[SV_G])
    if fresh and SI[SV_PRED_VALID] == 0:
        # after a gap the drivers did not follow the predicted path: restart it from the measured currents
        out[S_IP1] = I1
        out[S_IP2] = I2
    S[SV_IP1] = out[S_IP1]   # predicted driver currents for the previous command
    S[SV_IP2] = out[S_IP2]
    S[SV_D] = D
    # the control step runs on trusted inputs while not latched in FAULT
    run_step = fault == _NONE and fresh and ILI[IL.IL_STATE] < _FAULT
    if run_step:
        if phase == _IDLE and SI[SV_PHASE_LAST] != _IDLE:
            SI[SV_STEPPED_LAST] = 0   # a new trip: the estimator restarts from its static prior
        if SI[SV_STEPPED_LAST] == 0:
            flags |= F_PRE | F_RESET
            if not (phase == _IDLE or phase == _STOPPED) or sdot != 0.0:
                flags |= F_MOVING
        elif 1 < k <= SI[SV_MAX_SPAN]:
            flags |= F_PRE | F_SPAN
    SI[SV_FAULT] = fault
    SI[SV_RUN_STEP] = 1 if run_step else 0
    SI[SV_FRESH] = 1 if fresh else 0
    SI[SV_FLAGS] = flags
    return flags


@numba.njit(cache=True)
def _post(Fa, Ia, L, W, WL, nsub, t, T1, T2, xm1, xm2, I1, I2, s, sdot, phase, down, a_h, lift, adv, ack, auto_reset,
          rearm_any, has_ol, ol1, ol2):
    """The period from the control step on: the step, the estimator check, the commanded fallback or open
    loop and its prediction, the transient watch, the interlock, the acknowledgement, the command. RT-safe."""
    S = _seg(Fa, L, G_SVC_F)
    SI = _seg(Ia, L, G_SVC_I)
    HF = _seg(Fa, L, G_H_F)
    HI = _seg(Ia, L, G_H_I)
    ILF = _seg(Fa, L, G_IL_F)
    ILI = _seg(Ia, L, G_IL_I)
    FB = _seg2(Fa, L, G_FB)
    out = _seg(W, WL, SEG_OUT)
    drv = _seg(W, WL, SEG_DRV)
    flags = SI[SV_FLAGS]
    fault = SI[SV_FAULT]
    run_step = SI[SV_RUN_STEP] != 0
    fresh = SI[SV_FRESH] != 0
    ip1, ip2 = S[SV_IP1], S[SV_IP2]
    D = S[SV_D]
    w_expected = S[SV_W_EXPECTED]
    period = S[SV_PERIOD]
    d = -1.0 if down != 0.0 else 1.0
    sddot = a_h if phase == _ACCEL else (-a_h if phase == _DECEL else 0.0)
    model_fault = _NONE
    if run_step:
        if flags & F_RESET:
            # after the restart: the predicted currents, and the previous command what the drivers were told
            out[S_IP1] = ip1
            out[S_IP2] = ip2
            out[K_I1C] = S[SV_ICMD1]
            out[K_I2C] = S[SV_ICMD2]
            HF[H.HM_NIS_F] = 0.0
        # l = l_start - d s (l_start = l0 up, l0 - lift down), v = dl/dt = -d sdot, vdot = -d sddot
        l0 = S[SV_L0]
        l = (l0 if d > 0.0 else l0 - lift) - d * s
        v = -d * sdot
        vdot = -d * sddot
        S[SV_L] = l
        S[SV_V] = v
        fused_step_arena(W, WL, nsub, T1, T2, xm1, xm2, I1, I2, l, v, vdot)
        if not (math.isfinite(out[K_I1C]) and math.isfinite(out[K_I2C])):
            fault = _INTERNAL
        else:
            # a total load unlike the expected weight is the root cause of the innovation it produces
            implausible = abs(D - w_expected) > S[SV_PLAUS_TOL] * w_expected
            model_fault = H.check_model(HF, out[S_NIS], implausible)
    else:
        # the fallback of the reason is commanded; the prediction follows what the drivers are told
        code = ILI[IL.IL_REASON] if ILI[IL.IL_STATE] >= _FAULT else fault
        fb1, fb2 = FB[code, 0], FB[code, 1]
        out[K_I1C] = fb1
        out[K_I2C] = fb2
        out[S_IP1] = driver_step(ip1, fb1, period, drv[0], drv[2], drv[4])
        out[S_IP2] = driver_step(ip2, fb2, period, drv[1], drv[3], drv[4])
    if _seg(Ia, L, G_RL_I)[RL_FAULT] != 0:
        # the departure found the payload out of range or unlike the PLC's declaration
        model_fault = _LOAD_IMPLAUSIBLE
    if has_ol and run_step:
        # constant currents instead of the law's: the prediction follows what the drivers are told
        out[K_I1C] = ol1
        out[K_I2C] = ol2
        out[S_IP1] = driver_step(ip1, ol1, period, drv[0], drv[2], drv[4])
        out[S_IP2] = driver_step(ip2, ol2, period, drv[1], drv[3], drv[4])
    if fresh:
        H.set_prediction(HF, HI, out[S_IP1], out[S_IP2])
    else:
        H.set_prediction(HF, HI, NAN, NAN)
    SI[SV_PRED_VALID] = 1 if fresh else 0
    SI[SV_STEPPED] = SI[SV_STEPPED_LAST] = 1 if run_step else 0
    SI[SV_PHASE_LAST] = phase
    eta_f = S[SV_ETA_F]
    TF = _seg(Fa, L, G_T_F)
    TI = _seg(Ia, L, G_T_I)
    if not fresh:
        # the filter, the encoder's integral and the transient's twin restart when the inputs come back
        _seg(Fa, L, G_EF)[EF_INIT] = 1.0
        encoder_restart(_seg(Fa, L, G_E_F), _seg(Ia, L, G_E_I))
        transient_restart(TF, TI)
        eta_jump = NAN
    else:
        eta_jump = transient_update(TF, TI, t, phase, eta_f, s, abs(sdot), a_h, lift, ILF[IL.IL_H_WARN])
    SI[SV_PRE_STATE] = ILI[IL.IL_STATE]
    SI[SV_PRE_REASON] = ILI[IL.IL_REASON]
    IL.interlock_evaluate(ILF, ILI, t, eta_f, D, fault, out[K_ETAD] if run_step else 0.0, T1, T2, w_expected,
                          model_fault, eta_jump)
    if adv != _NONE or ILI[IL.IL_STATE] == _WARN:   # advise(R_NONE) changes nothing unless in WARN
        IL.interlock_advise(ILI, adv)
    if ack:
        ok = IL.interlock_reset(ILF, ILI)
        if ok:
            bank_reset_model(drv, _seg(Fa, L, G_NOMINAL), _seg(Ia, L, G_CUR), _seg2(Fa, L, G_ERR))
        flags |= F_ACK | (F_ACK_OK if ok else 0)
    elif (auto_reset and fault == _NONE
          and (ILI[IL.IL_STATE] == _STARTUP or (ILI[IL.IL_STATE] == _FAULT and rearm_any))):
        if IL.interlock_reset(ILF, ILI):
            bank_reset_model(drv, _seg(Fa, L, G_NOMINAL), _seg(Ia, L, G_CUR), _seg2(Fa, L, G_ERR))
    state, reason = ILI[IL.IL_STATE], ILI[IL.IL_REASON]
    if state >= _FAULT or not run_step:
        code = reason if state >= _FAULT else fault
        c1, c2 = FB[code, 0], FB[code, 1]
    else:
        c1, c2 = out[K_I1C], out[K_I2C]
    S[SV_ICMD1] = c1
    S[SV_ICMD2] = c2
    SI[SV_STEPS] += 1
    return flags & ~F_PRE, (state << 8) | reason, c1, c2, S[SV_ETA], eta_f, S[SV_MARGIN]


@numba.njit(cache=True)
def update_kernel(Fa, Ia, L, W, WL, nsub, t, T1, T2, xm1, xm2, I1, I2, s, sdot, phase, down, a_h, lift, v_max,
                  payload_declared, payload_kg, fault, gap, fresh_bits, k, overruns, icmd1, icmd2, adv, ack, auto_reset,
                  rearm_any, has_ol, ol1, ol2, resume):
    """One period (module docstring): the measurement's values, ``fault`` the transport's reason code, ``k``
    the loop's periods since the previous update, ``overruns`` the loop's count, icmd1, icmd2 [A] the
    commands of the previous period as the limits left them, ``adv`` the event log's advisory reason,
    ``ack`` an acknowledgement to serve, ``auto_reset`` / ``rearm_any`` the demo's and the HIL benches'
    arming, (has_ol, ol1, ol2) the open-loop currents [A]. When F_PRE is returned the period stopped before
    the step (flags, 0, NaN...); the same call with ``resume`` True, after Python restarted or re-spanned
    the estimator, ends it (one compiled function for both, so one compilation). RT-safe."""
    if not resume:
        flags = _pre(Fa, Ia, L, W, WL, t, T1, T2, xm1, xm2, I1, I2, s, sdot, phase, down, a_h, lift, v_max,
                     payload_declared, payload_kg, fault, gap, fresh_bits, k, overruns, icmd1, icmd2)
        if flags & F_PRE:
            return flags, 0, NAN, NAN, NAN, NAN, NAN
    return _post(Fa, Ia, L, W, WL, nsub, t, T1, T2, xm1, xm2, I1, I2, s, sdot, phase, down, a_h, lift, adv, ack,
                 auto_reset, rearm_any, has_ol, ol1, ol2)
