"""Oracle: the interlock state machine as plain Python, the implementation controller/safety/interlock.py
compiled into its kernels (controller/safety/interlock_kernel.py). tests/test_update_kernel_oracles.py holds
the compiled interlock to it call by call (state, reason, every output and timer)."""
from __future__ import annotations
import math

from controller.safety.interlock import (FAULT, OK, R_ETA_LIMIT, R_ETA_PREDICTED, R_INPUT_NAN, R_LOAD_IMPLAUSIBLE,
                                         R_MARGIN_LOW, R_MARGIN_PREDICTED, R_NONE, R_SLACK_ROPE, R_STARTUP,
                                         R_TIGHT_ROPE, STARTUP, STATE_NAMES, TRIP, WARN, Reason, InterlockState,
                                         rated_load_N)

NAN = math.nan


class PythonInterlock:
    def __init__(self, eta_max: float, warn_margin: float = 0.02, hysteresis: float = 0.005, warn_min_s: float = 0.01,
                 min_total_load: float = 5.0e4, predict_trip: bool = True, predict_horizon_s: float = 0.2,
                 predict_min_s: float = 0.01, slack_rope: float = 0.0, tight_rope: float = math.inf,
                 plausibility_tol: float = math.inf, plausibility_min_s: float = 0.0,
                 rated_load: float = math.nan, lag_s: float = 0.0, warn_lead_s: float = 0.0) -> None:
        """Thresholds as in the [interlock] configuration section (units there). min_total_load,
        slack_rope and tight_rope [N] hold at ``rated_load`` [N] (the rated suspended weight); the limits in
        force scale with the measured load at rest (``follow_load``). Without a rated load they are fixed.
        lag_s [s] the ramp lag of the eta filter (controller/safety/eta_filter.py). Not RT-safe."""
        if not (0 < eta_max < 1):
            raise ValueError(f"interlock: eta_max = {eta_max!r} must be in (0, 1)")
        if not (0 <= warn_margin and warn_margin + hysteresis < eta_max):
            raise ValueError(f"interlock: warn_margin = {warn_margin!r} + hysteresis = {hysteresis!r} must be in "
                             f"[0, eta_max = {eta_max})")
        if not (0 <= slack_rope < tight_rope):
            raise ValueError(f"interlock: slack_rope = {slack_rope!r} N must be in [0, tight_rope = {tight_rope!r} N)")
        for name, v in (("hysteresis", hysteresis), ("warn_min_s", warn_min_s), ("min_total_load", min_total_load),
                        ("predict_horizon_s", predict_horizon_s), ("predict_min_s", predict_min_s),
                        ("plausibility_tol", plausibility_tol), ("plausibility_min_s", plausibility_min_s),
                        ("lag_s", lag_s), ("warn_lead_s", warn_lead_s)):
            if not v >= 0:
                raise ValueError(f"interlock: {name} = {v!r} must be >= 0")
        self.eta_max = float(eta_max)
        self.warn_margin = float(warn_margin)
        self.hysteresis = float(hysteresis)
        self.warn_min_s = float(warn_min_s)
        self.min_total_load = float(min_total_load)
        self.predict_trip = bool(predict_trip)
        self.predict_horizon_s = float(predict_horizon_s)
        self.predict_min_s = float(predict_min_s)
        self.slack_rope = float(slack_rope)
        self.tight_rope = float(tight_rope)
        self.plausibility_tol = float(plausibility_tol)
        self.plausibility_min_s = float(plausibility_min_s)
        self.rated_load = float(rated_load)
        # the load-dependent limits in force [N]: the configured ones scaled by W_rest / W_rated
        self.load_scale = 1.0
        self.gate_now, self.slack_now, self.tight_now = self.min_total_load, self.slack_rope, self.tight_rope
        self.lag_s = float(lag_s)
        self.lag_configured = self.lag_s     # the configuration's; lag_s follows the load at rest (set_lag)
        self.warn_lead_s = float(warn_lead_s)
        # horizons of the predicted-breach channel, the filter lag included
        self._h_trip = self.predict_horizon_s + self.lag_s
        self._h_warn = self._h_trip + self.warn_lead_s
        #: [s] how far ahead the predicted-margin WARN looks: predict_horizon_s + filter lag + warn_lead_s
        #: (a plain attribute, read every period; set_lag keeps it)
        self.warn_horizon_s = self._h_warn
        self.state = STARTUP
        self.reason = R_STARTUP
        self._advised = R_NONE   # the WARN reason advise() set (only that one is cleared by advise)
        self._below_since = self._pred_since = self._implaus_since = NAN   # no condition being timed
        self._cause_active = True
        self.eta_pred = 0.0
        self.transitions = 0

    @classmethod
    def from_config(cls, cfg, lag_s: float = 0.0) -> "PythonInterlock":
        il = cfg["interlock"]
        return cls(cfg["safety"]["eta_max"], warn_margin=il["warn_margin"], hysteresis=il["warn_hysteresis"],
                   warn_min_s=il["warn_min_s"], min_total_load=il["min_total_load"], predict_trip=il["predict_trip"],
                   predict_horizon_s=il["predict_horizon_s"], predict_min_s=il["predict_min_s"],
                   slack_rope=il["slack_rope"], tight_rope=il["tight_rope"], plausibility_tol=il["plausibility_tol"],
                   plausibility_min_s=il["plausibility_min_s"], rated_load=rated_load_N(cfg), lag_s=lag_s,
                   warn_lead_s=il["warn_lead_s"])

    def follow_load(self, w_rest: float) -> None:
        """Scale the load gate, the slack- and the tight-rope limit to the measured load at rest w_rest
        [N] (T1 + T2 of the conveyance at rest before the trip): limit = configured limit * w_rest /
        rated_load. All three keep their ratios, so the gate/slack/tight relations checked at the rated
        load (controller/safety/config_schema.py) hold at every load. A non-positive or non-finite w_rest,
        or no rated load, leaves them unchanged. RT-safe."""
        if not (w_rest > 0.0 and w_rest < math.inf and self.rated_load > 0.0):
            return
        # limit(W) = limit(W_rated) * W / W_rated (docs/interlocks.md "Limits that follow the load")
        f = w_rest / self.rated_load
        self.load_scale = f
        self.gate_now = self.min_total_load * f
        self.slack_now = self.slack_rope * f
        self.tight_now = self.tight_rope * f

    def set_lag(self, lag_s: float) -> None:
        """The eta filter's ramp lag [s] now in force (it follows the load at rest): the predicted-breach
        horizons H + lag and H + lag + warn_lead_s follow it. RT-safe."""
        self.lag_s = lag_s
        self._h_trip = self.predict_horizon_s + lag_s
        self._h_warn = self._h_trip + self.warn_lead_s
        self.warn_horizon_s = self._h_warn

    def params(self) -> tuple:
        """The configured thresholds (the configuration-integrity check hashes them; the load-following
        limits and filter lag are derived from these at rest and are not part of it). Allocates."""
        return (self.eta_max, self.warn_margin, self.hysteresis, self.warn_min_s, self.min_total_load, self.predict_trip,
                self.predict_horizon_s, self.predict_min_s, self.slack_rope, self.tight_rope, self.plausibility_tol,
                self.plausibility_min_s, self.lag_configured, self.warn_lead_s)

    def evaluate(self, t: float, eta: float, total_load: float, input_fault: Reason = R_NONE, eta_dot: float = 0.0,
                 T1: float = NAN, T2: float = NAN, w_expected: float = 0.0, model_fault: Reason = R_NONE,
                 eta_jump: float = NAN) -> InterlockState:
        """Advance the state machine. t [s] (monotonic), eta [1], total_load = T1 + T2 [N], input_fault: a
        FAULT reason of the inputs (transport or value checks, R_NONE if healthy), eta_dot [1/s], T1, T2 [N]
        (NaN: the per-rope limits are skipped), w_expected [N] expected T1 + T2 (<= 0: no plausibility
        check), model_fault: a FAULT reason of the estimator (observer NIS), ranked below the physical
        limits because an abrupt real change also produces innovation, eta_jump [1]: the extreme |eta| the
        coming deceleration onset is predicted to reach from its twin earlier in the trip
        (controller/safety/transient.py; NaN: none), a predicted margin for the WARN only. Returns the
        state. RT-safe."""
        gated = total_load >= self.gate_now
        eta_max = self.eta_max
        # eta_pred = eta + eta_dot (H + lag): the filtered eta lags a ramp by lag
        pred = eta + eta_dot * self._h_trip
        self.eta_pred = pred
        # FAULT-group cause (first reaction priority: inputs, NaN, then plausibility, then the estimator)
        fcause = input_fault
        if fcause == R_NONE and gated and not (eta == eta and pred == pred):
            fcause = R_INPUT_NAN
        implausible = gated and w_expected > 0.0 and abs(total_load - w_expected) > self.plausibility_tol * w_expected
        if implausible:
            if self._implaus_since != self._implaus_since:
                self._implaus_since = t
        else:
            self._implaus_since = NAN
        late_fault = R_NONE   # ranked after the TRIP conditions
        if implausible and t - self._implaus_since >= self.plausibility_min_s:
            late_fault = R_LOAD_IMPLAUSIBLE
        elif model_fault != R_NONE:
            late_fault = model_fault
        # TRIP-group cause
        tcause = R_NONE
        if T1 > self.tight_now or T2 > self.tight_now:
            tcause = R_TIGHT_ROPE
        elif gated and (T1 < self.slack_now or T2 < self.slack_now):
            tcause = R_SLACK_ROPE
        elif gated and abs(eta) >= eta_max:
            tcause = R_ETA_LIMIT
        predicted = self.predict_trip and gated and abs(pred) >= eta_max
        if predicted:
            if self._pred_since != self._pred_since:
                self._pred_since = t
            if tcause == R_NONE and t - self._pred_since >= self.predict_min_s:
                tcause = R_ETA_PREDICTED
        else:
            self._pred_since = NAN
        self._cause_active = (fcause != R_NONE or tcause != R_NONE or implausible or model_fault != R_NONE
                              or predicted)
        prev = self.state
        if self.state == STARTUP:
            # not armed yet: the reason names what stands in the way of arming (devices still coming up,
            # a real fault), or startup when only the acknowledgement is missing; nothing is latched
            self.reason = (fcause if fcause != R_NONE else tcause if tcause != R_NONE
                           else late_fault if late_fault != R_NONE else R_STARTUP)
        elif fcause != R_NONE:
            if self.state != FAULT:
                self.state, self.reason = FAULT, fcause
        elif tcause != R_NONE and self.state < TRIP:
            self.state, self.reason = TRIP, tcause
        elif late_fault != R_NONE and self.state != FAULT:
            self.state, self.reason = FAULT, late_fault
        if self.state < TRIP:
            margin = eta_max - abs(eta) if gated else eta_max
            # predicted margin eta_max - |eta + eta_dot (H + lag + lead)|
            margin_p = eta_max - abs(eta + eta_dot * self._h_warn) if gated and self.predict_trip else eta_max
            # and ahead of the deceleration onset: the excursion its twin (the end of the acceleration) raised
            if gated and self.predict_trip and eta_jump == eta_jump and eta_max - eta_jump < margin_p:
                margin_p = eta_max - eta_jump
            low = margin < self.warn_margin
            if low or margin_p < self.warn_margin:
                if self._below_since != self._below_since:
                    self._below_since = t
                if t - self._below_since >= self.warn_min_s:
                    if self.state == OK:
                        self.state, self.reason = WARN, (R_MARGIN_LOW if low else R_MARGIN_PREDICTED)
                    elif low and self.reason == R_MARGIN_PREDICTED:
                        self.reason = R_MARGIN_LOW   # the measured margin is now low too
            else:
                self._below_since = NAN
                if (self.state == WARN and (self.reason == R_MARGIN_LOW or self.reason == R_MARGIN_PREDICTED)
                        and min(margin, margin_p) > self.warn_margin + self.hysteresis):
                    self.state, self.reason = OK, R_NONE
        if self.state != prev:
            self.transitions += 1
        return self.state

    def advise(self, reason: Reason) -> None:
        """An advisory WARN cause from outside the measurements (``event_log``: the event log lost a record):
        OK -> WARN with ``reason`` while it is given, WARN(reason) -> OK once R_NONE is given. A margin WARN
        and every TRIP/FAULT take precedence; the control law is not affected. Call once per period after
        ``evaluate``. RT-safe."""
        if reason != R_NONE:
            if self.state == OK:
                self.state, self.reason = WARN, reason
                self._advised = reason
                self.transitions += 1
        elif self.state == WARN and self.reason == self._advised:
            self.state, self.reason = OK, R_NONE
            self.transitions += 1

    def latch_fault(self, reason: Reason) -> None:
        """Latch FAULT from outside the evaluation (runtime fail-safe, stop). A latched FAULT keeps its
        first reason (STARTUP becomes FAULT with this reason); the cause counts as active until the next evaluation. RT-safe."""
        self._cause_active = True
        if self.state != FAULT:
            self.state, self.reason = FAULT, reason
            self.transitions += 1

    def reset(self) -> bool:
        """Operator acknowledgement of a latched TRIP/FAULT: accepted (True, state OK) only when the latest
        evaluation found no condition. RT-safe."""
        if self.state >= TRIP and not self._cause_active:
            self.state, self.reason = OK, R_NONE
            self._below_since = self._pred_since = self._implaus_since = NAN
            self.transitions += 1
            return True
        return False

    @property
    def latched(self) -> bool:
        return self.state >= TRIP

    @property
    def failsafe(self) -> bool:
        """FAULT or STARTUP: the inputs are not trusted (yet), the actuators get the fail-safe currents."""
        return self.state >= FAULT

    @property
    def cause_active(self) -> bool:
        return self._cause_active

    @property
    def name(self) -> str:
        return STATE_NAMES[self.state]
