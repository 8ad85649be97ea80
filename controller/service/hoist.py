"""The control service: observer + pipeline + interlock behind the fixed-rate loop.

`HoistService` implements the runtime's LoopComponents (read -> update(t_ns, periods) -> enforce limits ->
write, failsafe). Its I/O goes through a `ServiceIO` and arrives as a `Measurement` (controller/service/ports.py;
CAN in production and in the demo: controller/service/can_io.py). The transport's input health is mapped to an
interlock reason by controller/safety/health.py `input_reason`. The control law never handles failures:
untrusted inputs skip the control step
and the interlock (controller/safety/interlock.py, with controller/safety/health.py) latches FAULT. Whenever the law
does not command the drivers (FAULT, untrusted inputs, internal errors) they get the degraded mode of the reason
(controller/service/fallback.py): the best passive setting, or the fail-safe current where that is unsafe;
the runtime commands `failsafe()` on internal errors and at stop.
Interlock transitions, acknowledgements and the stop go to the event log (controller/safety/events.py) when
one is attached (`events`), without blocking. Operator acknowledgement: `request_ack()` (signal-safe:
sets a flag) is served at the next update; it is accepted only when the cause has cleared.
The update phase is one compiled call (controller/service/update_kernel.py) over the service's state arena
(controller/safety/arena.py), into which the components' state vectors are packed at construction; the
components (interlock, health, eta filter, transient watch, load at rest, lag bank) keep their Python
attributes as views of it. Python does only what the kernel reports by a flag (estimator restart, the
advisory at rest, events, transitions).
Not RT-safe to construct; the four phases are RT-safe (no allocation, no logging, no blocking I/O).
"""
from __future__ import annotations

import math

import numpy as np

from io_adapters.states import ServiceState

from controller.config import Config
from plant_sim.sim.engine import Plant

from controller.safety.events import ACK_ACCEPTED, ACK_REFUSED, EV_ACK, EV_ADVISORY, EV_START, EV_STOP, EV_TRANSITION
from controller.safety.eta_filter import EtaFilter
from controller.safety.eta_filter import derive as derive_eta_filter
from controller.safety.health import REASON_OF_STATUS, HealthMonitor
from controller.safety.arena import float_field, int_field, pack, set_vectors
from controller.safety.interlock import FAULT, R_EVENT_LOG, R_INTERNAL, R_SHUTDOWN, REASON_OF_CODE, STATE_OF_CODE, Interlock
from controller.safety.transient import TransientWatch
from controller.law.pipeline import K_FDA, K_FDNOM
from controller.law.params import MRD_STRATEGIES, law_params
from controller.runtime import LoopComponents
# Measurement, ServiceIO and the PHASE_* names are importable from here too (tests, benches)
from controller.service.fallback import fallback_table
from controller.service.verdict import TransitionLog
from controller.service.ports import (PHASE_ACCEL, PHASE_CONST, PHASE_DECEL, PHASE_IDLE, PHASE_STOPPED,  # noqa: F401
                                      Measurement, ServiceIO)
from controller.law.step import S_NIS, StepWorkspace
from controller.service.rest_load import RestLoad
from controller.service.advisory_port import AdvisoryPort
from controller.law.driver_lag import DriverLagBank
from controller.service import update_kernel as U

# the estimator is propagated across at most this many periods after the loop skipped some (20 ms at
# 500 Hz, about one period of the fastest rope mode at the shortest length); a longer gap restarts it
MAX_SPAN_PERIODS = 10
_INACTIVE, _FAULT_STATE = ServiceState.INACTIVE, ServiceState.FAULT


#: Measurement.gap bits of the coil currents I1, I2
_GAP_CURRENTS = U.GAP_CURRENTS
#: the interlock reason code of every InputStatus value, and the code of every hoisting phase (tuple indexes:
#: an enum member costs the compiled call ~40 us to type, its int ~0.1 us)
_FAULT_CODE = tuple(int(r) for r in REASON_OF_STATUS)
_PHASE_CODE = tuple(range(max(PHASE_IDLE, PHASE_ACCEL, PHASE_CONST, PHASE_DECEL, PHASE_STOPPED) + 1))
_EVENT_LOG = int(R_EVENT_LOG)

class _NoLoopSample:
    overruns = 0


class HoistService(LoopComponents):
    # the service's per-period state, in its arena (update_kernel SV_*)
    w_expected = float_field(U.SV_W_EXPECTED, "[N] expected T1 + T2 of this period")
    l = float_field(U.SV_L, "[m] the rope length the last control step used")
    v = float_field(U.SV_V, "[m/s] the rope speed the last control step used")
    eta_peak = float_field(U.SV_ETA_PEAK, "peak |eta| measured while the inputs were intact")
    eta_peak_t = float_field(U.SV_ETA_PEAK_T, "[s] its time")
    skips = int_field(U.SV_SKIPS, "updates that followed skipped periods (the estimator spanned them)")
    steps = int_field(U.SV_STEPS, "updates run")
    stepped = int_field(U.SV_STEPPED, "the control step ran in the last update", flag=True)
    _rest_last = int_field(U.SV_REST_LAST, flag=True)
    _stepped_last = int_field(U.SV_STEPPED_LAST, flag=True)
    _phase_last = int_field(U.SV_PHASE_LAST)
    _pred_valid = int_field(U.SV_PRED_VALID, flag=True)

    def __init__(self, cfg: Config, io: ServiceIO, clock_s, events=None) -> None:
        self.cfg = cfg
        self.io = io
        self.clock_s = clock_s  # callable -> seconds (monotonic)
        self.plant_model = Plant.from_config(cfg)  # internal model (nominal parameters)
        if cfg["service"]["strategy"] not in MRD_STRATEGIES:
            raise ValueError(f"service.strategy = {cfg['service']['strategy']!r}: the service runs MRD strategies "
                             f"({', '.join(MRD_STRATEGIES)})")
        self.law_params = law_params(cfg["service"]["strategy"], cfg)
        self.ws = StepWorkspace(self.plant_model, self.law_params, cfg)
        self.period = 1.0 / cfg["service"]["control_rate_hz"]
        # the eta filter from the load-cell noise and the control rate (controller/safety/eta_filter.py)
        self.eta_filter_design = derive_eta_filter(cfg, self.period)
        self.transient = TransientWatch(cfg["interlock"]["transient_window_s"])
        self.eta_filter = EtaFilter.from_design(self.eta_filter_design, cfg["interlock"]["eta_reserve"],
                                                cfg["interlock"]["eta_noise_k"], self.period)
        self.interlock = Interlock.from_config(cfg, lag_s=self.eta_filter_design.tau)
        # the drivers' lag estimated online; the fused step's driver model follows it (bounded)
        self.lag = DriverLagBank(self.ws.drv, self.period, cfg["service"]["driver_lag_max_factor"],
                                 excite_A=10.0 * cfg["sensors"]["current_noise"])
        self.health = HealthMonitor(cfg, self.period)
        self.rest = RestLoad(cfg, self.period)
        # the pre-trip advisory (controller/service/advisory_port.py): table loaded and validated here
        self.advisory = AdvisoryPort(cfg, self.period, self.rest.alpha)
        self.events = events
        pr = cfg["profile"]
        # until the PLC's first HOIST_Trip frame the service assumes the configured trip
        # (floats, as the transport's: the update kernel is compiled for the types it is called with)
        self.m = Measurement(down=0.0 if pr["direction"] == "up" else 1.0, lift=float(pr["lift"]),
                             v_max=float(pr["v_max"]), a_h=float(pr["a_h"]), payload_kg=self.rest.payload_measured_kg)
        self.Imax = cfg["actuator"]["Imax"]
        self.I_fail = cfg["service"]["failsafe_current_A"]
        # per reason code: the currents commanded when the law does not command the drivers
        self.fallback = fallback_table(cfg)
        # the same as Python floats for the loop: a numpy row view and its float64 scalars cost several
        # times a tuple of floats in every comparison, min/max and call they reach (the codec's fast path
        # admits exact floats only)
        self._fb = tuple((float(a), float(b)) for a, b in self.fallback)
        self.l0 = cfg["rope"]["l0"]
        self.g = cfg["environment"]["g"]
        self.eta_s = self.plant_model.statics.eta_s
        self.eta_max = cfg["safety"]["eta_max"]
        self.plaus_tol = cfg["interlock"]["plausibility_tol"]
        # the service's own state vectors, then every component's packed into one float64 and one int64 arena
        self._svF = np.zeros(U.SV_F_SIZE)
        self._svI = np.zeros(U.SV_I_SIZE, dtype=np.int64)
        set_vectors(self, self._svF, self._svI)   # the fields' vectors
        self._Fa, self._Ia, self._L = pack((self, self.eta_filter, self.health, self.health.encoder, self.health.replay,
                                            self.lag, self.transient, self.interlock, self.rest))
        if len(self._L) != len(U.SEGMENTS):
            raise RuntimeError(f"service arena: {len(self._L)} arrays, the update kernel slices {len(U.SEGMENTS)}")
        sF, sI = self._svF, self._svI
        sF[U.SV_L0], sF[U.SV_G], sF[U.SV_ETA_MAX] = self.l0, self.g, self.eta_max
        sF[U.SV_PLAUS_TOL], sF[U.SV_PERIOD] = self.plaus_tol, self.period
        sI[U.SV_REPLAY_NCH], sI[U.SV_REPLAY_SIZE] = self.health.replay._nch, self.health.replay.size
        sI[U.SV_MAX_SPAN] = MAX_SPAN_PERIODS
        self._kernel = U.update_kernel
        self._rest_last = True      # the conveyance was at rest in the previous trusted period
        self.I_cmd = [0.0, 0.0]   # the commanded currents [A], Python floats (see _fb)
        self.eta = 0.0       # measured imbalance of this period
        self.eta_f = 0.0     # low-passed, what the interlock and the PLC frame use
        self.margin = self.eta_max
        self.w_expected = self.rest.w_rest
        self.l, self.v = self.l0, 0.0   # the rope length [m] and speed [m/s] the last control step used
        self.out = self.ws.out
        self.steps = 0
        self.faults = 0
        self.stepped = False
        self._stepped_last = True   # the workspace is fresh (warm_up / on_activate reset it)
        self._phase_last = PHASE_IDLE
        self._pred_valid = False    # the driver-current prediction follows the drivers (see update)
        self.skips = 0              # updates that followed skipped periods (the estimator spanned them)
        self.auto_reset = True  # demo/HIL: arm after start-up once inputs are healthy (a real hoist: operator)
        self.rearm_any_fault = False  # HIL benches (hoistctl run --hil-auto-reset): re-arm any cleared FAULT
        self.loop_sample = _NoLoopSample()  # the loop's CycleSample (attach_loop): overrun count
        self._ack_requested = False
        self._stop_requested = False
        self._service_state = ServiceState.ACTIVE
        self._last_state, self._last_reason = self.interlock.state, self.interlock.reason
        self._last_code = (int(self._last_state) << 8) | int(self._last_reason)
        self.open_loop = None   # (I1, I2) [A] commanded instead of the law's (demo --strategy UC/PASSIVE)
        self.transition_log = TransitionLog()   # the run's interlock story (controller/service/verdict.py)
        self.eta_peak = 0.0                     # peak |eta| measured while the inputs were intact, and its time
        self.eta_peak_t = 0.0
        self.warm_up()

    def attach_loop(self, loop) -> None:
        """Read the loop's overrun count (its reused CycleSample) for the overrun-burst check. Not RT-safe."""
        self.loop_sample = loop.sample

    def warm_up(self) -> None:
        """Compile (or load from the cache) every kernel of the control step before the loop starts, so
        the first real-time cycle does not pay for JIT compilation; then reset the estimator. Not RT-safe."""
        st = self.plant_model.statics
        self.ws.step(st.T1s, st.T2s, 0.0, 0.0, 0.0, 0.0, self.l0, 0.0, 0.0)
        self.ws.reset()
        self.lag.update(0.0, 0.0, 0.0, 0.0)
        self.lag.restart(0.0, 0.0)
        # the update kernel on copies of the state (compiled or loaded from the cache; the state untouched)
        m, ws = self.m, self.ws
        for resume in (False, True):
            self._kernel(self._Fa.copy(), self._Ia.copy(), self._L, ws.arena.copy(), ws.lay, ws._nsub_k, 0.0, st.T1s,
                         st.T2s, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0, m.down, m.a_h, m.lift, m.v_max, 0.0, m.payload_kg, 0,
                         0, 0b111111, 1, 0, 0.0, 0.0, 0, False, True, False, False, 0.0, 0.0, resume)

    def _state(self):
        """The service's own state vectors and the fallback table, packed first in its arena."""
        return (self._svF, self._svI, self.fallback)

    def _bind(self, views) -> None:
        self._svF, self._svI, self.fallback = views
        set_vectors(self, self._svF, self._svI)

    # -- operator / runtime requests (signal-safe: they only set flags) ----------------------------
    def request_ack(self) -> None:
        """Operator acknowledgement (SIGUSR1 in hoistctl run); served at the next update."""
        self._ack_requested = True

    def note_stop(self) -> None:
        """A stop was requested (SIGTERM/SIGINT): the fail-safe at stop is recorded as R_SHUTDOWN."""
        self._stop_requested = True

    # -- lifecycle -------------------------------------------------------------------------------
    def on_activate(self):
        self.ws.reset()
        self.health.reset()
        self._service_state = ServiceState.ACTIVE
        ev = self.events
        if ev is not None:
            il = self.interlock
            ev.emit(EV_START, self.clock_s(), il.state, il.reason)
        return True

    def on_deactivate(self):
        self._service_state = ServiceState.INACTIVE
        return True

    # -- the loop phases -----------------------------------------------------------------------
    def read(self) -> None:
        self.io.read(self.clock_s(), self.m)

    def update(self, t_ns: int, periods: int) -> None:
        """One control period: input health, the control step (observer + law) on trusted inputs, the
        interlock (docs/interlocks.md), the command, as one compiled call (controller/service/update_kernel.py);
        Python acts on the flags it returns. ``periods``, the loop's count since the previous update, is the
        interval the estimator is propagated over. Interlock and event times are the service clock's
        (``clock_s``, which the plant and the event log share), so ``t_ns`` (the loop's deadline) is not
        used. RT-safe."""
        m = self.m
        t = self.clock_s()
        ack = self._ack_requested
        if ack:
            self._ack_requested = False
        ev = self.events   # a record lost by the event log (disk full, I/O error): WARN event_log
        adv = _EVENT_LOG if ev is not None and ev.degraded else 0
        ol = self.open_loop
        if ol is None:
            has_ol, ol1, ol2 = False, 0.0, 0.0
        else:
            has_ol, ol1, ol2 = True, ol[0], ol[1]
        ws = self.ws
        I_cmd = self.I_cmd
        fl, code, c1, c2, self.eta, self.eta_f, self.margin = self._kernel(
            self._Fa, self._Ia, self._L, ws.arena, ws.lay, ws._nsub_k, t, m.T1, m.T2, m.xm1, m.xm2, m.I1, m.I2, m.s,
            m.sdot, _PHASE_CODE[m.phase], m.down, m.a_h, m.lift, m.v_max, m.payload_declared, m.payload_kg,
            _FAULT_CODE[m.inputs], m.gap, m.fresh, periods, self.loop_sample.overruns, I_cmd[0], I_cmd[1], adv, ack,
            self.auto_reset, self.rearm_any_fault, has_ol, ol1, ol2, False)
        if fl & U.F_PRE:
            fl, code, c1, c2, self.eta, self.eta_f, self.margin = self._update_split(fl, t, periods, adv, ack)
        il = self.interlock
        if code != il._code:
            il._sync()   # the kernel changed the interlock's state or reason: its mirror follows
        if fl & (U.F_AT_REST | U.F_DEPART | U.F_LOST):
            self._advise(fl, t)
        if fl & U.F_ACK and ev is not None:
            ev.emit(EV_ACK, t, il.state, il.reason, self.eta_f, il.eta_pred, m.T1, m.T2, I_cmd[0], I_cmd[1],
                    self.out[S_NIS], ACK_ACCEPTED if fl & U.F_ACK_OK else ACK_REFUSED)
        I_cmd[0] = c1
        I_cmd[1] = c2
        if code != self._last_code:
            self._note_transition(t)

    def _update_split(self, fl: int, t: float, periods: int, adv: int, ack: bool) -> tuple:
        """A period the kernel stopped before the step (F_PRE: the estimator restarts after a period without
        the step or at a new trip, or is propagated over skipped periods), finished here: the restart or the
        span, then the same call resumed after the first part. RT-safe."""
        m, ws, I_cmd, ol = self.m, self.ws, self.I_cmd, self.open_loop
        has_ol, ol1, ol2 = (False, 0.0, 0.0) if ol is None else (True, ol[0], ol[1])
        args = (self._Fa, self._Ia, self._L, ws.arena, ws.lay, ws._nsub_k, t, m.T1, m.T2, m.xm1, m.xm2, m.I1, m.I2,
                m.s, m.sdot, _PHASE_CODE[m.phase], m.down, m.a_h, m.lift, m.v_max, m.payload_declared, m.payload_kg,
                _FAULT_CODE[m.inputs], m.gap, m.fresh, periods, self.loop_sample.overruns, I_cmd[0], I_cmd[1], adv,
                ack, self.auto_reset, self.rearm_any_fault, has_ol, ol1, ol2, True)
        if fl & U.F_RESET:
            # from the rest prior at a station, from the wide prior of a running transient during a trip
            ws.reset(moving=bool(fl & U.F_MOVING))
        if fl & U.F_SPAN:
            # the estimate propagated over the real interval k periods long (k times the RK4 sub-steps,
            # process noise over k periods; StepWorkspace.set_interval), not one period
            ws.set_interval(periods)
            r = self._kernel(*args[:5], ws._nsub_k, *args[6:])
            ws.set_interval(1)
            return r
        return self._kernel(*args)

    def _advise(self, fl: int, t: float) -> None:
        """The pre-trip advisory of this period: at rest it follows the load (an event when its answer
        changed, with the interlock's state before this period's evaluation), at departure it latches, on
        untrusted inputs its estimate restarts. RT-safe (AdvisoryPort's bounds)."""
        ad = self.advisory
        if fl & U.F_AT_REST:
            m = self.m
            if ad.at_rest(m.T1, m.T2, self.rest.w_rest, m.down != 0.0, m.a_h, m.v_max):
                self._note_advice(t, before=True)
        elif fl & U.F_DEPART:
            ad.depart()
        else:
            ad.inputs_lost()

    def _note_transition(self, t: float) -> None:
        il = self.interlock
        st, rs = il.state, il.reason
        if st != self._last_state or rs != self._last_reason:
            self._last_state, self._last_reason = st, rs
            self._last_code = (int(st) << 8) | int(rs)
            self.transition_log.note(t, st, rs)
            ev = self.events
            if ev is not None:
                m = self.m
                ev.emit(EV_TRANSITION, t, st, rs, self.eta_f, il.eta_pred, m.T1, m.T2, self.I_cmd[0], self.I_cmd[1],
                        self.out[S_NIS])

    def _note_advice(self, t: float, before: bool = False) -> None:
        """The advisory's event; ``before``: with the interlock's state and reason before this period's
        evaluation (the advisory judged the period's inputs ahead of it)."""
        ev = self.events
        if ev is not None:
            ad, a = self.advisory, self.advisory.advice
            il = self.interlock
            st, rs = il.state, il.reason
            if before:
                st = STATE_OF_CODE[self._svI[U.SV_PRE_STATE]]
                rs = REASON_OF_CODE[self._svI[U.SV_PRE_REASON]]
            ev.emit(EV_ADVISORY, t, st, rs, float(a.decision), float(a.reason), a.a_h_requested,
                    a.a_h_permitted, a.predicted_Ms, ad.payload_kg, ad.e_m)

    def enforce_limits(self) -> None:
        il = self.interlock
        latched = il.state >= FAULT
        fb = self._fb[il.reason if latched else R_INTERNAL]
        if latched:
            self.I_cmd[0], self.I_cmd[1] = fb[0], fb[1]
            return
        I_cmd, Imax = self.I_cmd, self.Imax
        c1, c2 = I_cmd[0], I_cmd[1]
        if not math.isfinite(c1):
            c1 = fb[0]
        if not math.isfinite(c2):
            c2 = fb[1]
        I_cmd[0] = min(max(c1, 0.0), Imax)
        I_cmd[1] = min(max(c2, 0.0), Imax)

    def write(self) -> None:
        il = self.interlock
        self.io.write_setpoints(self.I_cmd[0], self.I_cmd[1], True)
        a = self.advisory.advice   # stored before the status write that sends the PLC frames
        self.io.write_advisory(a.decision, a.reason, a.a_h_permitted, a.predicted_Ms, self.advisory.payload_kg,
                               self.advisory.e_m)
        self.io.write_status(il.state, il.reason, self.eta_f, self.margin, self.loop_sample.overruns,
                             self._service_state)

    def failsafe(self) -> None:
        """The degraded mode of the latched reason on both drivers (controller/service/fallback.py: the
        passive setting after an internal fault, the fail-safe current at a requested stop) and the PLC
        heartbeat withdrawn (service state FAULT, or INACTIVE at a requested stop). Called by the runtime
        on a fault, every cycle while holding fail-safe, and at every stop. At a requested stop
        (note_stop: SIGTERM/SIGINT) the interlock latches FAULT/R_SHUTDOWN (an already latched FAULT keeps
        its reason) and a stop event is logged; an internal fault latches FAULT/R_INTERNAL in on_error.
        Idempotent. RT-safe."""
        self.faults += 1
        il = self.interlock
        t = self.clock_s()
        if self._stop_requested:
            il.latch_fault(R_SHUTDOWN)
            self._note_transition(t)   # the transition to FAULT/shutdown before the stop record that ends the log
            if self._service_state != _INACTIVE:
                self._service_state = _INACTIVE
                ev = self.events
                if ev is not None:
                    ev.emit(EV_STOP, t, il.state, il.reason, self.eta_f, il.eta_pred, self.m.T1, self.m.T2, self.I_fail,
                            self.I_fail, self.out[S_NIS])
            fb0 = fb1 = self.I_fail
        else:
            self._service_state = _FAULT_STATE
            fb = self._fb[il.reason if il.state >= FAULT else R_INTERNAL]
            fb0, fb1 = fb[0], fb[1]
        self.I_cmd[0], self.I_cmd[1] = fb0, fb1
        self._note_transition(t)
        eta = self.eta_f if math.isfinite(self.eta_f) else 0.0
        margin = self.margin if math.isfinite(self.margin) else 0.0
        self.io.write_setpoints(fb0, fb1, True)
        self.io.write_status(il.state, il.reason, eta, margin, self.loop_sample.overruns, self._service_state)

    def on_error(self):
        """The loop entered FAULT (an exception in a phase): latch FAULT/R_INTERNAL."""
        self.interlock.latch_fault(R_INTERNAL)
        self._note_transition(self.clock_s())
        return True

    def status_line(self) -> str:
        return (f"eta {self.eta:+.4f} margin {self.margin:+.4f} I {self.I_cmd[0]:.3f}/{self.I_cmd[1]:.3f} A "
                f"Fd {self.out[K_FDNOM] / 1e3:+.1f}->{self.out[K_FDA] / 1e3:+.1f} kN {self.interlock.name} "
                f"NIS {self.out[S_NIS]:.1f}")
