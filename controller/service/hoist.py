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
Not RT-safe to construct; the four phases are RT-safe (no allocation, no logging, no blocking I/O).
"""
from __future__ import annotations

import math

from io_adapters.states import ServiceState

from controller.config import Config
from plant_sim.model.driver import driver_step
from plant_sim.sim.engine import Plant

from controller.safety.events import ACK_ACCEPTED, ACK_REFUSED, EV_ACK, EV_ADVISORY, EV_START, EV_STOP, EV_TRANSITION
from controller.safety.eta_filter import EtaFilter
from controller.safety.eta_filter import derive as derive_eta_filter
from controller.safety.health import REASON_OF_STATUS, HealthMonitor
from controller.safety.interlock import (FAULT, R_EVENT_LOG, R_INPUT_RANGE, R_INTERNAL, R_LOAD_IMPLAUSIBLE, R_NONE,
                                         R_SHUTDOWN, STARTUP, WARN, Interlock)
from controller.safety.transient import TransientWatch
from controller.law.pipeline import K_ETAD, K_FDA, K_FDNOM, K_I1C, K_I2C
from controller.law.params import MRD_STRATEGIES, law_params
from controller.runtime import LoopComponents
# Measurement, ServiceIO and the PHASE_* names are importable from here too (tests, benches)
from controller.service.fallback import fallback_table
from controller.service.verdict import TransitionLog
from controller.service.ports import (PHASE_ACCEL, PHASE_CONST, PHASE_DECEL, PHASE_IDLE, PHASE_STOPPED,  # noqa: F401
                                      Measurement, ServiceIO)
from controller.law.step import S_IP1, S_IP2, S_NIS, StepWorkspace
from controller.service.rest_load import RestLoad
from controller.service.advisory_port import AdvisoryPort
from controller.law.driver_lag import DriverLagBank

# the estimator is propagated across at most this many periods after the loop skipped some (20 ms at
# 500 Hz, about one period of the fastest rope mode at the shortest length); a longer gap restarts it
MAX_SPAN_PERIODS = 10
_INACTIVE, _FAULT_STATE = ServiceState.INACTIVE, ServiceState.FAULT


#: Measurement.gap bits of the coil currents I1, I2
_GAP_CURRENTS = 0b110000

class _NoLoopSample:
    overruns = 0


class HoistService(LoopComponents):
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
        self.m = Measurement(down=0.0 if pr["direction"] == "up" else 1.0, lift=pr["lift"], v_max=pr["v_max"],
                             a_h=pr["a_h"], payload_kg=self.rest.payload_measured_kg)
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
        self._rest_last = True      # the conveyance was at rest in the previous trusted period
        self.eta_s = self.plant_model.statics.eta_s
        self.eta_max = cfg["safety"]["eta_max"]
        self.I_cmd = [0.0, 0.0]   # the commanded currents [A], Python floats (see _fb)
        self.eta = 0.0       # measured imbalance of this period
        self.eta_f = 0.0     # low-passed, what the interlock and the PLC frame use
        self.margin = self.eta_max
        self.w_expected = self.rest.w_rest
        self.l, self.v = self.l0, 0.0   # the rope length [m] and speed [m/s] the last control step used
        self.plaus_tol = cfg["interlock"]["plausibility_tol"]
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
        interlock (docs/interlocks.md), the command. ``periods``, the loop's count since the previous
        update, is the interval the estimator is propagated over. Interlock and event times are the
        service clock's (``clock_s``, which the plant and the event log share), so ``t_ns`` (the loop's
        deadline) is not used. RT-safe."""
        m = self.m
        t = self.clock_s()
        D = m.T1 + m.T2
        out = self.out
        il = self.interlock
        fault = REASON_OF_STATUS[m.inputs]   # input_reason(m.inputs), without the call
        # the PLC's trip: direction d = +1 up / -1 down, planned acceleration magnitude a_h
        d = -1.0 if m.down else 1.0
        a_h = m.a_h
        # sddot from the PLC's hoisting phase and the planned acceleration (not measured)
        sddot = a_h if m.phase == PHASE_ACCEL else (-a_h if m.phase == PHASE_DECEL else 0.0)
        at_rest = m.phase == PHASE_IDLE or m.phase == PHASE_STOPPED
        eta = (m.T1 - m.T2) / D if D > 0.0 else 0.0
        self.eta = eta
        # the interlock judges the low-passed measured eta (load-cell noise; docs/interlocks.md)
        self.eta_f = self.eta_filter.update(eta)
        self.margin = self.eta_max - abs(self.eta_f)
        fresh = fault == R_NONE and D > 0.0 and math.isfinite(D)   # the transport found the inputs intact
        if fresh and abs(eta) > self.eta_peak:
            self.eta_peak, self.eta_peak_t = abs(eta), t
        k = periods   # more than one when the loop skipped periods after an overrun
        if m.gap & _GAP_CURRENTS:
            # a driver-status frame after a gap in its stream (a stalled sender or bus): the drivers' current
            # history is unknown, so the tracking check and the prediction restart from the measured currents
            self.health.set_prediction(math.nan, math.nan)
            self._pred_valid = False
        if k > 1:
            self.skips += 1
            # the stored prediction was for one period; the drivers have held the command for k: the
            # tracking check and the prediction restart from the measured currents
            self.health.set_prediction(math.nan, math.nan)
            self._pred_valid = False
            if k > MAX_SPAN_PERIODS:
                self._stepped_last = False   # too long to propagate: the estimator restarts (wide prior)
        if fresh:
            # the drivers' lag from the commands they held over the last period and the measured currents
            # (after a gap they did not follow the commands: the candidates restart from the measurement)
            if self._pred_valid:
                self.lag.update(self.I_cmd[0], self.I_cmd[1], m.I1, m.I2)
            else:
                self.lag.restart(m.I1, m.I2)
            fault = self.health.check_inputs(m, self.loop_sample.overruns, k)
            if fault == R_NONE and not (0.0 < m.lift < self.l0 and a_h > 0.0 and m.v_max > 0.0):
                fault = R_INPUT_RANGE   # a trip plan the rope cannot run (lift >= l0) or without speeds
        rest = self.rest
        if fault == R_NONE and fresh:
            if at_rest:
                # the gates follow the measured load at rest (docs/interlocks.md)
                w_rest = rest.at_rest(D)
                il.follow_load(w_rest)
                # and the eta filter the measured load's noise needs: D_min = W_rest (1 - a_h / g)
                il.set_lag(self.eta_filter.follow_load(w_rest * (1.0 - a_h / self.g)))
                if self.advisory.at_rest(m.T1, m.T2, w_rest, m.down != 0.0, a_h, m.v_max):
                    self._note_advice(t)
            elif self._rest_last:
                rest.depart(m.payload_declared != 0.0, m.payload_kg)
                self.advisory.depart()
            self._rest_last = at_rest
        elif not fresh:
            rest.restart_average()
            self.advisory.inputs_lost()
        # expected T1 + T2 = M (g + upward conveyance acceleration d sddot), M = W_rest / g
        self.w_expected = rest.w_rest * (1.0 + d * sddot / self.g)
        if fresh and not self._pred_valid:
            # after a gap (inputs not trusted, a driver fault such as a setpoint timeout, start-up) the
            # drivers did not follow the predicted path: restart the prediction from the measured currents
            out[S_IP1], out[S_IP2] = m.I1, m.I2
        ip1, ip2 = out.item(S_IP1), out.item(S_IP2)   # predicted driver currents for the previous command
        # the control step (observer + law) runs on trusted inputs while not latched in FAULT; in FAULT the
        # estimator is considered invalid and restarts from its prior after the acknowledgement
        run_step = fault == R_NONE and fresh and il.state < FAULT
        model_fault = R_NONE
        if run_step:
            if m.phase == PHASE_IDLE and self._phase_last != PHASE_IDLE:
                # a new trip: the PLC reports the conveyance at rest at a station (IDLE after the previous
                # trip's phases); the rope state is quasi-static again, so the estimator restarts from its
                # static prior at the measured length instead of carrying the old trip's transient
                self._stepped_last = False
            if not self._stepped_last:
                # restart of the estimator: from the rest prior at a station, from the wide prior of a
                # running transient during a trip (observer.initial_covariance)
                self.ws.reset(moving=not (m.phase == PHASE_IDLE or m.phase == PHASE_STOPPED) or m.sdot != 0.0)
                out[S_IP1], out[S_IP2] = ip1, ip2
                # the law's previous command is what the drivers were really told (the fallback)
                out[K_I1C], out[K_I2C] = self.I_cmd[0], self.I_cmd[1]
                self.health.nis_f = 0.0
            # l = l_start - d s (l_start = l0 up, l0 - lift down), v = dl/dt = -d sdot, vdot = -d sddot
            l = (self.l0 if d > 0.0 else self.l0 - m.lift) - d * m.s
            v = -d * m.sdot
            vdot = -d * sddot
            self.l, self.v = l, v
            # after skipped periods the estimate is propagated over the real interval k periods long (k times
            # the RK4 sub-steps, process noise over k periods; StepWorkspace.set_interval), not one period
            span = 1 < k <= MAX_SPAN_PERIODS and self._stepped_last
            if span:
                self.ws.set_interval(k)
            self.ws.step(m.T1, m.T2, m.xm1, m.xm2, m.I1, m.I2, l, v, vdot)
            if span:
                self.ws.set_interval(1)
            if not (math.isfinite(out.item(K_I1C)) and math.isfinite(out.item(K_I2C))):
                fault = R_INTERNAL
            else:
                # a total load that disagrees with the expected weight is the root cause of the innovation
                # it produces: the NIS verdict waits for the plausibility check (docs/interlocks.md)
                implausible = abs(D - self.w_expected) > self.plaus_tol * self.w_expected
                model_fault = self.health.check_model(out.item(S_NIS), implausible)
        else:
            # the fallback of the reason is commanded, not the law's: the previous command and the
            # predicted driver currents follow what the drivers are really told (the tracking check stays valid)
            fb = self._fb[il.reason if il.state >= FAULT else fault]
            drv = self.ws.drv
            out[K_I1C], out[K_I2C] = fb[0], fb[1]
            out[S_IP1] = driver_step(ip1, fb[0], self.period, drv[0], drv[2], drv[4])
            out[S_IP2] = driver_step(ip2, fb[1], self.period, drv[1], drv[3], drv[4])
        if rest.fault:
            # the departure found the payload out of range or unlike the PLC's declaration: ranked with the
            # plausibility check (a FAULT after the physical TRIP conditions), cause active until the next rest
            model_fault = R_LOAD_IMPLAUSIBLE
        ol = self.open_loop
        if ol is not None and run_step:
            # constant currents instead of the law's: the prediction follows what the drivers are told
            drv = self.ws.drv
            out[K_I1C], out[K_I2C] = ol[0], ol[1]
            out[S_IP1] = driver_step(ip1, ol[0], self.period, drv[0], drv[2], drv[4])
            out[S_IP2] = driver_step(ip2, ol[1], self.period, drv[1], drv[3], drv[4])
        if fresh:
            self.health.set_prediction(out.item(S_IP1), out.item(S_IP2))
        else:
            self.health.set_prediction(math.nan, math.nan)
        self._pred_valid = fresh
        self.stepped = self._stepped_last = run_step
        self._phase_last = m.phase
        if not fresh:
            self.eta_filter.restart()   # restart the filter when the inputs come back
            self.health.encoder.restart()   # and the encoder's integral from the next trusted position
            self.transient.restart()        # and the twin of the deceleration onset is measured again
            eta_jump = math.nan
        else:
            # the excursion the deceleration onset is predicted to raise, from the end of the acceleration
            eta_jump = self.transient.update(t, m.phase, self.eta_f, m.s, abs(m.sdot), a_h, m.lift, il.warn_horizon_s)
        il.evaluate(t, self.eta_f, D, fault, out.item(K_ETAD) if run_step else 0.0, m.T1, m.T2, self.w_expected,
                    model_fault, eta_jump)
        ev = self.events   # a record lost by the event log (disk full, I/O error): WARN event_log
        adv = R_EVENT_LOG if ev is not None and ev.degraded else R_NONE
        if adv != R_NONE or il.state == WARN:   # advise(R_NONE) changes nothing unless in WARN
            il.advise(adv)
        if self._ack_requested:
            self._ack_requested = False
            ok = il.reset()
            if ok:
                self.lag.reset_model()   # the drivers' lag is learnt again from the nominal model
            ev = self.events
            if ev is not None:
                ev.emit(EV_ACK, t, il.state, il.reason, self.eta_f, il.eta_pred, m.T1, m.T2, self.I_cmd[0],
                        self.I_cmd[1], out[S_NIS], ACK_ACCEPTED if ok else ACK_REFUSED)
        elif (self.auto_reset and fault == R_NONE
              and (il.state == STARTUP or (il.state == FAULT and self.rearm_any_fault))):
            # demo: only the start-up FAULT with healthy inputs; HIL benches (rearm_any_fault): any FAULT
            # whose cause has cleared. Never in a deployed hoistctl run.
            if il.reset():
                self.lag.reset_model()
        if il.state >= FAULT or not run_step:
            fb = self._fb[il.reason if il.state >= FAULT else fault]
            self.I_cmd[0], self.I_cmd[1] = fb[0], fb[1]
        else:
            self.I_cmd[0] = out.item(K_I1C)
            self.I_cmd[1] = out.item(K_I2C)
        if il.state != self._last_state or il.reason != self._last_reason:
            self._note_transition(t)
        self.steps += 1

    def _note_transition(self, t: float) -> None:
        il = self.interlock
        st, rs = il.state, il.reason
        if st != self._last_state or rs != self._last_reason:
            self._last_state, self._last_reason = st, rs
            self.transition_log.note(t, st, rs)
            ev = self.events
            if ev is not None:
                m = self.m
                ev.emit(EV_TRANSITION, t, st, rs, self.eta_f, il.eta_pred, m.T1, m.T2, self.I_cmd[0], self.I_cmd[1],
                        self.out[S_NIS])

    def _note_advice(self, t: float) -> None:
        ev = self.events
        if ev is not None:
            ad, a = self.advisory, self.advisory.advice
            il = self.interlock
            ev.emit(EV_ADVISORY, t, il.state, il.reason, float(a.decision), float(a.reason), a.a_h_requested,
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
