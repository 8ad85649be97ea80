"""Oracle: the service's update phase as it was written in Python (``HoistService.update`` calling the
Python checks, the interlock, the transient watch, the eta filter, the load at rest and the driver-lag
bank one by one), the implementation controller/service/hoist.py compiled into one kernel
(controller/service/update_kernel.py). ``PythonHoistService`` is a ``HoistService`` whose per-period
components are the Python oracles of tests/oracles/ and whose ``update`` is the former Python body; every
other phase (read, limits, write, failsafe) is the product's. tests/test_update_kernel_service.py runs it
beside the product on the same inputs and compares every output period by period."""
from __future__ import annotations

import math

from controller.law.pipeline import K_ETAD, K_I1C, K_I2C
from controller.law.step import S_IP1, S_IP2, S_NIS
from controller.safety.events import ACK_ACCEPTED, ACK_REFUSED, EV_ACK
from controller.safety.health import REASON_OF_STATUS
from controller.safety.interlock import FAULT, R_EVENT_LOG, R_INPUT_RANGE, R_INTERNAL, R_LOAD_IMPLAUSIBLE, R_NONE, STARTUP, WARN
from controller.service.hoist import MAX_SPAN_PERIODS, _GAP_CURRENTS, HoistService
from controller.service.ports import PHASE_ACCEL, PHASE_DECEL, PHASE_IDLE, PHASE_STOPPED
from plant_sim.model.driver import driver_step

from tests.oracles.python_driver_lag import PythonDriverLagBank
from tests.oracles.python_health import PythonHealthMonitor
from tests.oracles.python_interlock import PythonInterlock
from tests.oracles.python_safety_misc import PythonEtaFilter, PythonRestLoad, PythonTransientWatch


class PythonHoistService(HoistService):
    """The service with the Python update (module docstring). Not RT-safe to build."""

    def __init__(self, cfg, io, clock_s, events=None) -> None:
        super().__init__(cfg, io, clock_s, events)
        self.transient = PythonTransientWatch(cfg["interlock"]["transient_window_s"])
        self.eta_filter = PythonEtaFilter.from_design(self.eta_filter_design, cfg["interlock"]["eta_reserve"],
                                                      cfg["interlock"]["eta_noise_k"], self.period)
        self.interlock = PythonInterlock.from_config(cfg, lag_s=self.eta_filter_design.tau)
        self.ws.drv[:4] = self.lag.nominal
        self.lag = PythonDriverLagBank(self.ws.drv, self.period, cfg["service"]["driver_lag_max_factor"],
                                       excite_A=10.0 * cfg["sensors"]["current_noise"])
        self.health = PythonHealthMonitor(cfg, self.period)
        self.rest = PythonRestLoad(cfg, self.period)
        self.m.payload_kg = self.rest.payload_measured_kg
        self.eta = self.eta_f = 0.0
        self.margin = self.eta_max
        self.w_expected = self.rest.w_rest
        self.l, self.v = self.l0, 0.0
        self.I_cmd = [0.0, 0.0]
        self.steps = 0
        self.stepped = False
        self._rest_last = True
        self._stepped_last = True
        self._phase_last = PHASE_IDLE
        self._pred_valid = False
        self.skips = 0
        self.eta_peak = self.eta_peak_t = 0.0
        self._last_state, self._last_reason = self.interlock.state, self.interlock.reason
        # as HoistService.warm_up leaves them: the workspace reset, the bank after one update from 0 A and a restart
        self.ws.reset()
        self.lag.update(0.0, 0.0, 0.0, 0.0)
        self.lag.restart(0.0, 0.0)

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

