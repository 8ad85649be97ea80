"""The interlock state machine of controller/safety/interlock.py compiled: ``evaluate``, ``advise``,
``reset``, ``follow_load`` and ``set_lag`` on the interlock's state vectors (a float64 vector of thresholds,
limits in force, timers and the prediction, an int64 vector of the state, the reason and the flags; the
layout is controller/safety/interlock.py's IL_* indices). ``Interlock``'s methods call these kernels; the service's update kernel
(controller/service/update_kernel.py) calls the same ones on the interlock's place in its state arena.
Written to give the bits of the Python state machine it replaced (tests/oracles/python_interlock.py,
tests/test_update_kernel_oracles.py): the same comparisons in the same order, NaN timers as "not timing".
RT-safe: every kernel here (no allocation, no logging).
"""
from __future__ import annotations

import math

import numba

from io_adapters.states import InterlockState, Reason

from controller.safety.interlock import (IL_ADVISED, IL_BELOW_SINCE, IL_CAUSE_ACTIVE, IL_ETA_MAX, IL_ETA_PRED,  # noqa: F401
                                         IL_GATE_NOW, IL_H_TRIP, IL_H_WARN, IL_HYSTERESIS, IL_IMPLAUS_SINCE, IL_LAG_S,
                                         IL_LOAD_SCALE, IL_MIN_TOTAL_LOAD, IL_PLAUS_MIN_S, IL_PLAUS_TOL, IL_PRED_SINCE,
                                         IL_PREDICT_H, IL_PREDICT_MIN_S, IL_PREDICT_TRIP, IL_RATED, IL_REASON, IL_SLACK,
                                         IL_SLACK_NOW, IL_STATE, IL_TIGHT, IL_TIGHT_NOW, IL_TRANSITIONS, IL_WARN_LEAD,
                                         IL_WARN_MARGIN, IL_WARN_MIN_S)

NAN = math.nan
_OK, _WARN, _TRIP, _FAULT, _STARTUP = (int(s) for s in InterlockState)
(_NONE, _MARGIN_LOW, _ETA_LIMIT, _INPUT_NAN, _LOAD_IMPLAUSIBLE, _ETA_PREDICTED, _SLACK_ROPE, _TIGHT_ROPE,
 _MARGIN_PREDICTED, _STARTUP_R) = (int(r) for r in (
    Reason.NONE, Reason.MARGIN_LOW, Reason.ETA_LIMIT, Reason.INPUT_NAN, Reason.LOAD_IMPLAUSIBLE,
    Reason.ETA_PREDICTED, Reason.SLACK_ROPE, Reason.TIGHT_ROPE, Reason.MARGIN_PREDICTED, Reason.STARTUP))

@numba.njit(cache=True)
def interlock_follow_load(F, w_rest):
    """``Interlock.follow_load``: limit(W) = limit(W_rated) * W / W_rated, unless w_rest is not a finite
    positive load or there is no rated load. RT-safe."""
    if not (w_rest > 0.0 and w_rest < math.inf and F[IL_RATED] > 0.0):
        return
    f = w_rest / F[IL_RATED]
    F[IL_LOAD_SCALE] = f
    F[IL_GATE_NOW] = F[IL_MIN_TOTAL_LOAD] * f
    F[IL_SLACK_NOW] = F[IL_SLACK] * f
    F[IL_TIGHT_NOW] = F[IL_TIGHT] * f


@numba.njit(cache=True)
def interlock_set_lag(F, lag_s):
    """``Interlock.set_lag``: the predicted-breach horizons H + lag and H + lag + warn_lead_s. RT-safe."""
    F[IL_LAG_S] = lag_s
    F[IL_H_TRIP] = F[IL_PREDICT_H] + lag_s
    F[IL_H_WARN] = F[IL_H_TRIP] + F[IL_WARN_LEAD]


@numba.njit(cache=True)
def interlock_evaluate(F, I, t, eta, total_load, input_fault, eta_dot, T1, T2, w_expected, model_fault, eta_jump):
    """``Interlock.evaluate`` (the checks of controller/safety/interlock.py, first match wins): advances the
    state vectors and returns the state code. RT-safe."""
    gated = total_load >= F[IL_GATE_NOW]
    eta_max = F[IL_ETA_MAX]
    predict_trip = I[IL_PREDICT_TRIP] != 0
    # eta_pred = eta + eta_dot (H + lag): the filtered eta lags a ramp by lag
    pred = eta + eta_dot * F[IL_H_TRIP]
    F[IL_ETA_PRED] = pred
    # FAULT-group cause (first reaction priority: inputs, NaN, then plausibility, then the estimator)
    fcause = input_fault
    if fcause == _NONE and gated and not (eta == eta and pred == pred):
        fcause = _INPUT_NAN
    implausible = gated and w_expected > 0.0 and abs(total_load - w_expected) > F[IL_PLAUS_TOL] * w_expected
    if implausible:
        if F[IL_IMPLAUS_SINCE] != F[IL_IMPLAUS_SINCE]:
            F[IL_IMPLAUS_SINCE] = t
    else:
        F[IL_IMPLAUS_SINCE] = NAN
    late_fault = _NONE   # ranked after the TRIP conditions
    if implausible and t - F[IL_IMPLAUS_SINCE] >= F[IL_PLAUS_MIN_S]:
        late_fault = _LOAD_IMPLAUSIBLE
    elif model_fault != _NONE:
        late_fault = model_fault
    # TRIP-group cause
    tcause = _NONE
    tight = F[IL_TIGHT_NOW]
    slack = F[IL_SLACK_NOW]
    if T1 > tight or T2 > tight:
        tcause = _TIGHT_ROPE
    elif gated and (T1 < slack or T2 < slack):
        tcause = _SLACK_ROPE
    elif gated and abs(eta) >= eta_max:
        tcause = _ETA_LIMIT
    predicted = predict_trip and gated and abs(pred) >= eta_max
    if predicted:
        if F[IL_PRED_SINCE] != F[IL_PRED_SINCE]:
            F[IL_PRED_SINCE] = t
        if tcause == _NONE and t - F[IL_PRED_SINCE] >= F[IL_PREDICT_MIN_S]:
            tcause = _ETA_PREDICTED
    else:
        F[IL_PRED_SINCE] = NAN
    I[IL_CAUSE_ACTIVE] = 1 if (fcause != _NONE or tcause != _NONE or implausible or model_fault != _NONE
                               or predicted) else 0
    prev = I[IL_STATE]
    state = prev
    reason = I[IL_REASON]
    if state == _STARTUP:
        # not armed yet: the reason names what stands in the way of arming, or startup
        reason = (fcause if fcause != _NONE else tcause if tcause != _NONE
                  else late_fault if late_fault != _NONE else _STARTUP_R)
    elif fcause != _NONE:
        if state != _FAULT:
            state, reason = _FAULT, fcause
    elif tcause != _NONE and state < _TRIP:
        state, reason = _TRIP, tcause
    elif late_fault != _NONE and state != _FAULT:
        state, reason = _FAULT, late_fault
    if state < _TRIP:
        warn_margin = F[IL_WARN_MARGIN]
        margin = eta_max - abs(eta) if gated else eta_max
        # predicted margin eta_max - |eta + eta_dot (H + lag + lead)|
        margin_p = eta_max - abs(eta + eta_dot * F[IL_H_WARN]) if gated and predict_trip else eta_max
        # and ahead of the deceleration onset: the excursion its twin (the end of the acceleration) raised
        if gated and predict_trip and eta_jump == eta_jump and eta_max - eta_jump < margin_p:
            margin_p = eta_max - eta_jump
        low = margin < warn_margin
        if low or margin_p < warn_margin:
            if F[IL_BELOW_SINCE] != F[IL_BELOW_SINCE]:
                F[IL_BELOW_SINCE] = t
            if t - F[IL_BELOW_SINCE] >= F[IL_WARN_MIN_S]:
                if state == _OK:
                    state, reason = _WARN, (_MARGIN_LOW if low else _MARGIN_PREDICTED)
                elif low and reason == _MARGIN_PREDICTED:
                    reason = _MARGIN_LOW   # the measured margin is now low too
        else:
            F[IL_BELOW_SINCE] = NAN
            # min(margin, margin_p) as Python's min: margin_p only when it is below margin
            lo = margin_p if margin_p < margin else margin
            if (state == _WARN and (reason == _MARGIN_LOW or reason == _MARGIN_PREDICTED)
                    and lo > warn_margin + F[IL_HYSTERESIS]):
                state, reason = _OK, _NONE
    I[IL_STATE] = state
    I[IL_REASON] = reason
    if state != prev:
        I[IL_TRANSITIONS] += 1
    return state


@numba.njit(cache=True)
def interlock_advise(I, reason):
    """``Interlock.advise``: an advisory WARN cause (R_NONE clears the WARN it set). RT-safe."""
    if reason != _NONE:
        if I[IL_STATE] == _OK:
            I[IL_STATE] = _WARN
            I[IL_REASON] = reason
            I[IL_ADVISED] = reason
            I[IL_TRANSITIONS] += 1
    elif I[IL_STATE] == _WARN and I[IL_REASON] == I[IL_ADVISED]:
        I[IL_STATE] = _OK
        I[IL_REASON] = _NONE
        I[IL_TRANSITIONS] += 1


@numba.njit(cache=True)
def interlock_reset(F, I):
    """``Interlock.reset``: the acknowledgement, accepted (True) only when the latest evaluation found no
    condition. RT-safe."""
    if I[IL_STATE] >= _TRIP and I[IL_CAUSE_ACTIVE] == 0:
        I[IL_STATE] = _OK
        I[IL_REASON] = _NONE
        F[IL_BELOW_SINCE] = NAN
        F[IL_PRED_SINCE] = NAN
        F[IL_IMPLAUS_SINCE] = NAN
        I[IL_TRANSITIONS] += 1
        return True
    return False


@numba.njit(cache=True)
def interlock_latch_fault(I, reason):
    """``Interlock.latch_fault``: FAULT from outside the evaluation; a latched FAULT keeps its reason. RT-safe."""
    I[IL_CAUSE_ACTIVE] = 1
    if I[IL_STATE] != _FAULT:
        I[IL_STATE] = _FAULT
        I[IL_REASON] = reason
        I[IL_TRANSITIONS] += 1
