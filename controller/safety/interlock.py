"""Interlock state machine: STARTUP, OK -> WARN -> TRIP, and FAULT for I/O or internal failure (docs/interlocks.md).

Evaluated once per control period with the measured imbalance eta = (T1 - T2)/(T1 + T2), its estimated
rate eta_dot (control-oriented model, controller/law/pipeline.py K_ETAD), the rope tensions, the expected
suspended weight and the input-health verdict of controller/safety/health.py. Checks, first match wins:

1. input health (transport: stale, E2E, bus, device bits; values: NaN, range, stuck, driver
   tracking, overrun burst, configuration integrity)                                     -> FAULT
2. NaN eta above the empty-conveyance gate                                              -> FAULT
3. tight rope: T1 or T2 > tight_rope (always, also below the gate)                       -> TRIP
4. slack rope: T1 or T2 < slack_rope (above the gate)                                     -> TRIP
   (gate, slack and tight limits are configured at the rated load and follow the measured load at
   rest: ``follow_load``; docs/interlocks.md "Limits that follow the load")
5. |eta| >= eta_max (above the gate)                                                      -> TRIP
6. |eta + eta_dot * (predict_horizon_s + lag_s)| >= eta_max for predict_min_s (if predict_trip) -> TRIP
7. |T1 + T2 - W_expected| > plausibility_tol * W_expected for plausibility_min_s            -> FAULT
8. estimator: filtered observer NIS > nis_max (model_fault)                                -> FAULT
9. margin eta_max - |eta| < warn_margin for warn_min_s                                     -> WARN
   margin_low; else the predicted margin eta_max - |eta + eta_dot * (predict_horizon_s + lag_s +
   warn_lead_s)| < warn_margin for warn_min_s -> WARN margin_predicted (the predicted-breach channel
   warns warn_lead_s before it would trip on a steady ramp), or, ahead of the deceleration onset, the
   margin the excursion of the end of the acceleration would leave (eta_jump,
   controller/safety/transient.py); WARN clears when both margins are back above warn_margin +
   warn_hysteresis

eta is the low-passed measured imbalance (controller/safety/eta_filter.py); lag_s is that filter's ramp
lag, added to the horizons so that the prediction eta_f + eta_dot (H + lag) ~ eta + eta_dot H is not late
by the filter.

TRIP and FAULT latch. A FAULT cause escalates a latched TRIP to FAULT (the inputs that justified
active control during the TRIP are no longer trusted); nothing de-escalates by itself. ``reset()``
(operator acknowledgement) is accepted only when the latest evaluation found no condition at all
(instantaneous, without the persistence timers). A new instance starts latched in STARTUP/startup, so a
restart never resumes a latched condition: the first reset after one healthy evaluation arms it. STARTUP
is not a FAULT: while in it the reason is the condition that stands in the way of arming (first match of
the list above, re-evaluated every period: devices still coming up, or a real fault), ``startup`` when
only the acknowledgement is missing; a stop or an internal error latches FAULT with its own reason. So
``startup`` is never the reason of a FAULT.

States and reasons are the wire enums ``InterlockState`` and ``Reason`` (io_adapters/states.py: they
travel on the PLC frame CTRL_Interlock, config/hoist.dbc VAL_ tables); the module-level names OK ..
FAULT and R_* are their members. REASONS is the documented table (docs/interlocks.md is checked against
it by a test).
The state lives in a float64 and an int64 vector (controller/safety/interlock_kernel.py gives the layout):
the methods run the compiled kernels of controller/safety/interlock_kernel.py on them, the attributes
(``state``, ``reason``, the thresholds and limits in force, ``eta_pred``, ``transitions``) are properties
over them, and the service's update kernel runs the same kernels on the interlock's place in its state
arena (controller/safety/arena.py).
RT-safe: ``evaluate``, ``reset`` and ``latch_fault`` allocate nothing and do not log.
"""
from __future__ import annotations

import math

from io_adapters.states import InterlockState, Reason

from controller.safety.arena import float_field, int_field, set_vectors

OK, WARN, TRIP, FAULT, STARTUP = InterlockState
STATE_NAMES = tuple(st.name for st in InterlockState)

#: (code, name, state it leads to, meaning) -- the order is the code
REASONS = (
    (Reason.NONE, "none", "OK", "no condition"),
    (Reason.MARGIN_LOW, "margin_low", "WARN", "eta margin below interlock.warn_margin for warn_min_s"),
    (Reason.ETA_LIMIT, "eta_limit", "TRIP", "|eta| >= safety.eta_max above the empty-conveyance gate"),
    (Reason.INPUT_STALE, "input_stale", "FAULT", "a received signal is older than its timeout (3 frame cycles, at least interlock.input_timeout_s) or never received"),
    (Reason.INPUT_INVALID, "input_invalid", "FAULT", "frames rejected (DLC, enum, decode) at interlock.e2e_error_limit per window"),
    (Reason.INTERNAL, "internal", "FAULT", "non-finite control output or an exception in a loop phase (runtime fail-safe)"),
    (Reason.STARTUP, "startup", "STARTUP", "start-up / restart: latched until the first acknowledged healthy evaluation"),
    (Reason.ETA_PREDICTED, "eta_predicted", "TRIP", "|eta + eta_dot * predict_horizon_s| >= eta_max for predict_min_s"),
    (Reason.SLACK_ROPE, "slack_rope", "TRIP", "T1 or T2 below interlock.slack_rope above the gate"),
    (Reason.TIGHT_ROPE, "tight_rope", "TRIP", "T1 or T2 above interlock.tight_rope"),
    (Reason.LOAD_IMPLAUSIBLE, "load_implausible", "FAULT", "T1 + T2 differs from the expected suspended weight by more than plausibility_tol"),
    (Reason.INPUT_STUCK, "input_stuck", "FAULT", "a tension or displacement repeated exactly for stuck_cycles periods while hoisting"),
    (Reason.INPUT_RANGE, "input_range", "FAULT", "a value outside its sensor range (tension > load_cell_fs, current outside [-tol, Imax + tol]) or DBC range rejects"),
    (Reason.INPUT_NAN, "input_nan", "FAULT", "a non-finite measurement reached the service"),
    (Reason.E2E_CRC, "e2e_crc", "FAULT", "E2E CRC errors: e2e_error_limit within e2e_window_s"),
    (Reason.E2E_COUNTER, "e2e_counter", "FAULT", "E2E alive-counter errors (repeated, skipped, invalid): e2e_error_limit within e2e_window_s"),
    (Reason.SENSOR_STATUS, "sensor_status", "FAULT", "a load-cell or displacement-sensor status bit (overload, underload, sensor fault, not calibrated)"),
    (Reason.DRIVER_FAULT, "driver_fault", "FAULT", "a current-driver fault bit (setpoint timeout/E2E, overcurrent, open coil, overtemperature, undervoltage, internal)"),
    (Reason.DRIVER_TRACKING, "driver_tracking", "FAULT", "|I measured - I predicted| > current_tol for tracking_min_s"),
    (Reason.BUS_ERROR, "bus_error", "FAULT", "CAN controller error-passive or bus-off, or receive errors"),
    (Reason.OVERRUN_BURST, "overrun_burst", "FAULT", "overrun_limit loop overruns within overrun_window_s"),
    (Reason.OBSERVER_NIS, "observer_nis", "FAULT", "filtered observer NIS above nis_max (observer diverged or a sensor is biased)"),
    (Reason.CONFIG_INTEGRITY, "config_integrity", "FAULT", "the running configuration no longer hashes to its start-up hash"),
    (Reason.SHUTDOWN, "shutdown", "FAULT", "orderly stop (SIGTERM): fail-safe currents, heartbeat withdrawn"),
    (Reason.ENCODER_SPEED, "encoder_speed", "FAULT", "encoder speed beyond the profile's v_max (+ tolerance) or moving while the PLC reports rest"),
    (Reason.ENCODER_POSITION, "encoder_position", "FAULT", "encoder position outside [0, lift] (+ tolerance) or away from the integrated speed by more than encoder_position_tol"),
    (Reason.MARGIN_PREDICTED, "margin_predicted", "WARN", "predicted eta margin below warn_margin for warn_min_s: |eta + eta_dot * (predict_horizon_s + lag + warn_lead_s)|, or ahead of the deceleration onset the excursion the end of the acceleration raised"),
    (Reason.EVENT_LOG, "event_log", "WARN", "the event log lost a record (disk full, I/O error): until a record is on disk again"),
    (Reason.RTR_STORM, "rtr_storm", "FAULT", "remote (RTR) frames on the controller's IDs: rtr_limit or more within rtr_window_s (a babbling node)"),
    (Reason.INPUT_REPLAY, "input_replay", "FAULT", "a load-cell tension repeats a window of its own recent history exactly (a replayed recording)"),
)
_BY_CODE = {int(r[0]): r for r in REASONS}
#: indexed by the code; a code no reason has (yet) reads "reason_<code>"
REASON_NAMES = tuple(_BY_CODE[c][1] if c in _BY_CODE else f"reason_{c}" for c in range(max(_BY_CODE) + 1))
REASON_STATE = tuple(InterlockState[_BY_CODE[c][2]] if c in _BY_CODE else InterlockState.FAULT
                     for c in range(max(_BY_CODE) + 1))
(R_NONE, R_MARGIN_LOW, R_ETA_LIMIT, R_INPUT_STALE, R_INPUT_INVALID, R_INTERNAL, R_STARTUP, R_ETA_PREDICTED,
 R_SLACK_ROPE, R_TIGHT_ROPE, R_LOAD_IMPLAUSIBLE, R_INPUT_STUCK, R_INPUT_RANGE, R_INPUT_NAN, R_E2E_CRC, R_E2E_COUNTER,
 R_SENSOR_STATUS, R_DRIVER_FAULT, R_DRIVER_TRACKING, R_BUS_ERROR, R_OVERRUN_BURST, R_OBSERVER_NIS, R_CONFIG_INTEGRITY,
 R_SHUTDOWN, R_ENCODER_SPEED, R_ENCODER_POSITION, R_MARGIN_PREDICTED, R_EVENT_LOG, R_RTR_STORM, R_INPUT_REPLAY) = Reason

NAN = math.nan

# the state vectors (controller/safety/interlock_kernel.py works on them). Float: configured thresholds,
# limits in force, horizons, timers, the prediction
(IL_ETA_MAX, IL_WARN_MARGIN, IL_HYSTERESIS, IL_WARN_MIN_S, IL_MIN_TOTAL_LOAD, IL_PREDICT_H, IL_PREDICT_MIN_S,
 IL_SLACK, IL_TIGHT, IL_PLAUS_TOL, IL_PLAUS_MIN_S, IL_RATED, IL_LOAD_SCALE, IL_GATE_NOW, IL_SLACK_NOW, IL_TIGHT_NOW,
 IL_LAG_S, IL_LAG_CONF, IL_WARN_LEAD, IL_H_TRIP, IL_H_WARN, IL_BELOW_SINCE, IL_PRED_SINCE, IL_IMPLAUS_SINCE,
 IL_ETA_PRED) = range(25)
IL_F_SIZE = 25
# int: the flag predict_trip, state, reason, the advised reason, the cause flag, the transition count
IL_PREDICT_TRIP, IL_STATE, IL_REASON, IL_ADVISED, IL_CAUSE_ACTIVE, IL_TRANSITIONS = range(6)
IL_I_SIZE = 6

#: the compiled kernels (controller/safety/interlock_kernel.py), loaded by the first Interlock: the tables
#: of this module are imported by tools that must not load numba (hoistctl's parser, the event reader)
_K = None


def _kernels():
    global _K
    if _K is None:
        from controller.safety import interlock_kernel
        _K = interlock_kernel
    return _K

#: the enum member of every code the CTRL_Interlock.Reason signal can carry (a code no reason has: the int)
REASON_OF_CODE = tuple(Reason(c) if c in Reason._value2member_map_ else c for c in range(256))
#: the enum member of every state code
STATE_OF_CODE = _STATE_OF_CODE = tuple(InterlockState)


def rated_load_N(cfg) -> float:
    """Rated suspended weight [N] = (conveyance.mass_kg + conveyance.payload_rated_kg) g: the load at
    which [interlock] min_total_load, slack_rope and tight_rope are configured."""
    c = cfg["conveyance"]
    return (c["mass_kg"] + c["payload_rated_kg"]) * cfg["environment"]["g"]


def reason_code(name_or_code) -> Reason:
    """Reason from a name ("eta_limit") or a code (2 / "2"); ValueError naming the allowed ones."""
    s = str(name_or_code).strip()
    if s.isdigit() and int(s) in _BY_CODE:
        return Reason(int(s))
    names = {r[1]: r[0] for r in REASONS}
    if s.lower() in names:
        return Reason(names[s.lower()])
    raise ValueError(f"unknown reason {name_or_code!r} (allowed: {', '.join(names)} or their codes "
                     f"{', '.join(str(c) for c in _BY_CODE)})")


class Interlock:
    # state and reason: plain slots mirroring the int vector (read every period by the limits, the write and the
    # telemetry: a slot read costs a tenth of a property's), refreshed by _sync after every kernel that can
    # change them; an assignment writes the vector and the mirror (__setattr__)
    __slots__ = ("_F", "_I", "_Fm", "_Im", "state", "reason", "_code")

    eta_max = float_field(IL_ETA_MAX)
    warn_margin = float_field(IL_WARN_MARGIN)
    hysteresis = float_field(IL_HYSTERESIS)
    warn_min_s = float_field(IL_WARN_MIN_S)
    min_total_load = float_field(IL_MIN_TOTAL_LOAD)
    predict_trip = int_field(IL_PREDICT_TRIP, flag=True)
    predict_horizon_s = float_field(IL_PREDICT_H)
    predict_min_s = float_field(IL_PREDICT_MIN_S)
    slack_rope = float_field(IL_SLACK)
    tight_rope = float_field(IL_TIGHT)
    plausibility_tol = float_field(IL_PLAUS_TOL)
    plausibility_min_s = float_field(IL_PLAUS_MIN_S)
    rated_load = float_field(IL_RATED)
    load_scale = float_field(IL_LOAD_SCALE, "W_rest / W_rated of the limits in force")
    gate_now = float_field(IL_GATE_NOW, "[N] the load gate in force")
    slack_now = float_field(IL_SLACK_NOW, "[N] the slack-rope limit in force")
    tight_now = float_field(IL_TIGHT_NOW, "[N] the tight-rope limit in force")
    lag_s = float_field(IL_LAG_S, "[s] the eta filter's ramp lag in force (set_lag)")
    lag_configured = float_field(IL_LAG_CONF, "[s] the configuration's filter lag")
    warn_lead_s = float_field(IL_WARN_LEAD)
    _h_trip = float_field(IL_H_TRIP)
    _h_warn = float_field(IL_H_WARN)
    warn_horizon_s = float_field(IL_H_WARN, "[s] how far ahead the predicted-margin WARN looks: "
                                              "predict_horizon_s + filter lag + warn_lead_s")
    _below_since = float_field(IL_BELOW_SINCE)
    _pred_since = float_field(IL_PRED_SINCE)
    _implaus_since = float_field(IL_IMPLAUS_SINCE)
    eta_pred = float_field(IL_ETA_PRED, "eta + eta_dot (H + lag) of the latest evaluation")
    _advised = int_field(IL_ADVISED, table=REASON_OF_CODE)
    transitions = int_field(IL_TRANSITIONS)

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
        import numpy as np

        _kernels()
        set_vectors(self, np.full(IL_F_SIZE, NAN), np.zeros(IL_I_SIZE, dtype=np.int64))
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
        self.lag_configured = float(lag_s)   # the configuration's; lag_s follows the load at rest (set_lag)
        self.warn_lead_s = float(warn_lead_s)
        # horizons of the predicted-breach channel, the filter lag included
        self.set_lag(float(lag_s))
        self.state = STARTUP
        self.reason = R_STARTUP
        self._advised = R_NONE   # the WARN reason advise() set (only that one is cleared by advise)
        self._below_since = self._pred_since = self._implaus_since = NAN   # no condition being timed
        self._I[IL_CAUSE_ACTIVE] = 1
        self.eta_pred = 0.0
        self.transitions = 0

    def _state(self):
        return (self._F, self._I)

    def _bind(self, views) -> None:
        set_vectors(self, *views)
        self._sync()

    def __setattr__(self, name, v) -> None:
        if name == "state" or name == "reason":
            self._I[IL_STATE if name == "state" else IL_REASON] = int(v)
            self._sync()
        else:
            object.__setattr__(self, name, v)

    def _sync(self) -> None:
        """Refresh the state/reason mirror from the int vector (after a kernel changed it). RT-safe."""
        st, rs = self._Im[IL_STATE], self._Im[IL_REASON]
        _set_state(self, _STATE_OF_CODE[st])
        _set_reason(self, REASON_OF_CODE[rs])
        _set_code(self, (st << 8) | rs)

    @classmethod
    def from_config(cls, cfg, lag_s: float = 0.0) -> "Interlock":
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
        _K.interlock_follow_load(self._F, w_rest)

    def set_lag(self, lag_s: float) -> None:
        """The eta filter's ramp lag [s] now in force (it follows the load at rest): the predicted-breach
        horizons H + lag and H + lag + warn_lead_s follow it. RT-safe."""
        _K.interlock_set_lag(self._F, lag_s)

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
        _K.interlock_evaluate(self._F, self._I, t, eta, total_load, int(input_fault), eta_dot, T1, T2, w_expected,
                              int(model_fault), eta_jump)
        self._sync()
        return self.state

    def advise(self, reason: Reason) -> None:
        """An advisory WARN cause from outside the measurements (``event_log``: the event log lost a record):
        OK -> WARN with ``reason`` while it is given, WARN(reason) -> OK once R_NONE is given. A margin WARN
        and every TRIP/FAULT take precedence; the control law is not affected. Call once per period after
        ``evaluate``. RT-safe."""
        _K.interlock_advise(self._I, int(reason))
        self._sync()

    def latch_fault(self, reason: Reason) -> None:
        """Latch FAULT from outside the evaluation (runtime fail-safe, stop). A latched FAULT keeps its
        first reason (STARTUP becomes FAULT with this reason); the cause counts as active until the next evaluation. RT-safe."""
        _K.interlock_latch_fault(self._I, int(reason))
        self._sync()

    def reset(self) -> bool:
        """Operator acknowledgement of a latched TRIP/FAULT: accepted (True, state OK) only when the latest
        evaluation found no condition. RT-safe."""
        ok = _K.interlock_reset(self._F, self._I)
        self._sync()
        return ok

    @property
    def latched(self) -> bool:
        return self.state >= TRIP

    @property
    def failsafe(self) -> bool:
        """FAULT or STARTUP: the inputs are not trusted (yet), the actuators get the fail-safe currents."""
        return self.state >= FAULT

    @property
    def cause_active(self) -> bool:
        return bool(self._I[IL_CAUSE_ACTIVE])

    @property
    def _cause_active(self) -> bool:
        return bool(self._I[IL_CAUSE_ACTIVE])

    @property
    def name(self) -> str:
        return STATE_NAMES[self.state]


# the mirror's slot descriptors (writes that bypass Interlock.__setattr__)
_set_state, _set_reason, _set_code = Interlock.state.__set__, Interlock.reason.__set__, Interlock._code.__set__
