"""Oracle: the service's input and estimator checks as plain Python (``HealthMonitor.check_inputs``,
``set_prediction``, ``check_model`` and the encoder plausibility ``EncoderCheck``), the implementation
controller/safety/health.py and controller/safety/encoder.py compiled into their kernels. The replay check
is the product's (tests/test_replay_kernel.py holds it to tests/oracles/python_replay.py)."""
from __future__ import annotations

import math

from io_adapters.states import HoistingPhase, Reason

from controller.safety.health import (MOVING_PHASES, REPLAY_CHANNELS, RESOLUTION, STUCK_FALSE_ALARM, WindowCounter,
                                      _STUCK_ATTRS, repeat_probability)
from controller.safety.interlock import (R_CONFIG_INTEGRITY, R_DRIVER_TRACKING, R_ENCODER_POSITION, R_ENCODER_SPEED,
                                         R_INPUT_NAN, R_INPUT_RANGE, R_INPUT_REPLAY, R_INPUT_STUCK, R_NONE,
                                         R_OBSERVER_NIS, R_OVERRUN_BURST)
from controller.safety.replay import ReplayCheck

_IDLE, _STOPPED = HoistingPhase.IDLE, HoistingPhase.STOPPED


class PythonEncoderCheck:
    __slots__ = ("v_limit", "v_rest", "s_tol", "s_max", "min_cycles", "s_int", "sdot_prev", "phase_prev",
                 "_n_speed", "_n_pos", "residual")

    def __init__(self, v_max: float, a_h: float, lift: float, speed_tol: float, position_tol: float,
                 min_s: float, period_s: float, s_max: float = 2000.0) -> None:
        """v_max [m/s], a_h [m/s^2], lift [m]: the configured profile; speed_tol [m/s], position_tol [m],
        min_s [s]: [interlock] encoder_*; period_s [s] control period; s_max [m] upper end of the
        Position signal. Not RT-safe."""
        # v_peak = min(v_max, sqrt(a_h * lift)): the speed a trapezoid of this lift reaches
        v_peak = min(float(v_max), math.sqrt(float(a_h) * float(lift)))
        self.v_limit = v_peak + float(speed_tol)
        self.v_rest = float(speed_tol)
        self.s_tol = float(position_tol)
        self.s_max = float(s_max)
        self.min_cycles = max(1, int(round(float(min_s) / float(period_s))))
        self.residual = 0.0
        self.restart()

    @classmethod
    def from_config(cls, cfg, period_s: float) -> "PythonEncoderCheck":
        pr, il = cfg["profile"], cfg["interlock"]
        return cls(pr["v_max"], pr["a_h"], pr["lift"], il["encoder_speed_tol"], il["encoder_position_tol"],
                   il["encoder_min_s"], period_s)

    def restart(self) -> None:
        """Forget the history: the next check anchors the integral at the measured position. RT-safe."""
        self.s_int = math.nan
        self.sdot_prev = 0.0
        self.phase_prev = -1
        self._n_speed = self._n_pos = 0

    def check(self, s: float, sdot: float, phase: int, dt: float) -> Reason:
        """Verdict on one fresh encoder sample: s [m], sdot [m/s], phase (HoistingPhase), dt [s] since the
        previous check. Returns R_ENCODER_SPEED, R_ENCODER_POSITION or R_NONE. RT-safe."""
        a = abs(sdot)
        at_rest = phase == _IDLE or phase == _STOPPED
        bad_speed = a > self.v_limit or (at_rest and a > self.v_rest)
        # an implausible speed is not integrated: the last plausible one is held in its place
        sd = sdot if a <= self.v_limit else self.sdot_prev
        if self.s_int != self.s_int or (phase == _IDLE and self.phase_prev != _IDLE):
            self.s_int = s   # anchor: check start, or a new trip at the loading station
        else:
            # s_int(k) = s_int(k-1) + (sdot(k) + sdot(k-1)) / 2 * dt
            self.s_int += 0.5 * (sd + self.sdot_prev) * dt
        self.sdot_prev = sd
        self.phase_prev = phase
        r = s - self.s_int
        self.residual = r
        bad_pos = abs(r) > self.s_tol or s < -self.s_tol or s > self.s_max
        self._n_speed = self._n_speed + 1 if bad_speed else 0
        self._n_pos = self._n_pos + 1 if bad_pos else 0
        if self._n_speed >= self.min_cycles:
            return R_ENCODER_SPEED
        if self._n_pos >= self.min_cycles:
            return R_ENCODER_POSITION
        return R_NONE


class PythonHealthMonitor:
    def __init__(self, cfg, period_s: float) -> None:
        """Thresholds from [interlock], [sensors] and [actuator]; period_s the control period. Not RT-safe."""
        il = cfg["interlock"]
        self.period = float(period_s)
        self.t_max = float(cfg["sensors"]["load_cell_fs"])
        self.i_lo = -il["current_tol"]
        self.i_hi = cfg["actuator"]["Imax"] + il["current_tol"]
        self.current_tol = il["current_tol"]
        self.stuck_cycles = int(il["stuck_cycles"])
        self.tracking_cycles = max(1, int(round(il["tracking_min_s"] / self.period)))
        self.nis_max = il["nis_max"]
        self.nis_alpha = min(1.0, self.period / il["nis_tau_s"])
        self.overruns = WindowCounter(round(il["overrun_window_s"] / self.period))
        self.overrun_limit = int(il["overrun_limit"])
        # stuck at rest: at rest only the sensor noise moves the values, so the check is on at rest for a
        # signal whose configured noise makes a false repeat of stuck_cycles periods negligible
        se = cfg["sensors"]
        sigma = (se["load_cell_noise_fs"] * se["load_cell_fs"],) * 2 + (se["disp_noise"],) * 2
        self.stuck_at_rest = tuple(repeat_probability(sg, q) ** (self.stuck_cycles - 1) < STUCK_FALSE_ALARM
                                   for sg, q in zip(sigma, RESOLUTION))
        self.encoder = PythonEncoderCheck.from_config(cfg, self.period)
        # a recording sent again with continuing counters: its values repeat exactly (controller/safety/replay.py)
        # (the load cells: the imbalance constraint's inputs; each checked channel costs ~2-4 us per period)
        self.replay = ReplayCheck.from_config(cfg, self.period, REPLAY_CHANNELS, RESOLUTION[:len(REPLAY_CHANNELS)])
        self._replay_values = [0.0] * len(REPLAY_CHANNELS)
        self._last = [math.nan] * len(_STUCK_ATTRS)
        self._same = [0] * len(_STUCK_ATTRS)
        self._track = [0, 0]
        self._ip_prev = [math.nan, math.nan]
        self.nis_f = 0.0
        self._overruns_seen = 0
        self.config_ok = True     # written by ConfigIntegrity (another thread); read here
        self.reset()

    def reset(self) -> None:
        """Forget the signal history (activation, after a skipped control step). RT-safe."""
        for i in range(len(_STUCK_ATTRS)):
            self._last[i] = math.nan
            self._same[i] = 0
        self._track[0] = self._track[1] = 0
        self._ip_prev[0] = self._ip_prev[1] = math.nan
        self.nis_f = 0.0
        self.encoder.restart()
        self.replay.clear()

    def check_inputs(self, m, overruns_total: int, periods: int = 1) -> Reason:
        """Verdict on the values of this period (the transport already found them fresh and intact):
        configuration integrity, NaN, sensor ranges, stuck signals (while hoisting; at rest for the
        signals whose noise allows it), a replayed recording (a window of a tension or displacement equal
        to an earlier one: controller/safety/replay.py), the encoder (controller/safety/encoder.py; ``periods`` control
        periods since the previous check), driver current tracking against the prediction stored by
        ``set_prediction`` last period, bursts of loop overruns (overruns_total: the loop's count).
        Returns a reason code (R_NONE = healthy). RT-safe."""
        d = overruns_total - self._overruns_seen
        self._overruns_seen = overruns_total
        ov = self.overruns
        # an empty window that gets a zero stays empty: its ring (all zeros) need not turn
        burst = (ov.add(d) if d > 0 else (ov.add(0) if ov.total else 0)) >= self.overrun_limit
        # the encoder's integral follows every sample, whatever else this period is judged for: an early
        # verdict below (a stuck load cell, a range error) must not leave a gap that the integral then
        # reports as an encoder position error once the other fault has cleared
        if math.isfinite(m.s + m.sdot):
            enc = self.encoder.check(m.s, m.sdot, m.phase, periods * self.period)
        else:
            enc = R_NONE
            self.encoder.restart()
        if not self.config_ok:
            return R_CONFIG_INTEGRITY
        T1, T2, xm1, xm2, I1, I2 = m.T1, m.T2, m.xm1, m.xm2, m.I1, m.I2
        if not math.isfinite(T1 + T2 + xm1 + xm2 + I1 + I2 + m.s + m.sdot):
            return R_INPUT_NAN
        if (T1 < 0.0 or T1 > self.t_max or T2 < 0.0 or T2 > self.t_max or I1 < self.i_lo or I1 > self.i_hi
                or I2 < self.i_lo or I2 > self.i_hi):
            return R_INPUT_RANGE
        moving = m.phase in MOVING_PHASES
        last, same, at_rest = self._last, self._same, self.stuck_at_rest
        stuck = False
        fresh = m.fresh
        i = 0
        for v in (T1, T2, xm1, xm2):
            # no new sample (a late frame): neither a repeat nor a change; staleness judges the gap
            if (fresh >> i) & 1:
                if (moving or at_rest[i]) and v == last[i]:
                    same[i] += 1
                    if same[i] >= self.stuck_cycles - 1:
                        stuck = True
                else:
                    same[i] = 0
                last[i] = v
            i += 1
        if stuck:
            return R_INPUT_STUCK
        rv = self._replay_values
        rv[0], rv[1] = T1, T2
        if self.replay.check(rv) >= 0:
            return R_INPUT_REPLAY
        if enc != R_NONE:
            return enc
        track = self._track
        tol = self.current_tol
        p1, p2 = self._ip_prev[0], self._ip_prev[1]
        # a new driver-status sample is judged against the prediction; between samples (10 ms cycle) a
        # tracking error persists in time but a held sample is not judged again
        if fresh & 0b010000:
            track[0] = track[0] + 1 if (p1 == p1 and abs(I1 - p1) > tol) else 0
        elif track[0] > 0:
            track[0] += 1
        if fresh & 0b100000:
            track[1] = track[1] + 1 if (p2 == p2 and abs(I2 - p2) > tol) else 0
        elif track[1] > 0:
            track[1] += 1
        if track[0] >= self.tracking_cycles or track[1] >= self.tracking_cycles:
            return R_DRIVER_TRACKING
        return R_OVERRUN_BURST if burst else R_NONE

    def set_prediction(self, ip1: float, ip2: float) -> None:
        """Driver currents [A] predicted for the command of this period (NaN: unknown, the tracking check
        restarts). RT-safe."""
        self._ip_prev[0], self._ip_prev[1] = ip1, ip2
        if ip1 != ip1:
            self._track[0] = self._track[1] = 0

    def check_model(self, nis: float, implausible: bool = False) -> Reason:
        """Estimator verdict after a control step: the NIS low-pass filtered with nis_tau_s above nis_max.
        While the total load is implausible the interlock's plausibility check owns the case (the
        innovation is its consequence) and the NIS verdict is held back. RT-safe."""
        if nis == nis:
            self.nis_f += (nis - self.nis_f) * self.nis_alpha
        if not self.nis_f <= self.nis_max and not implausible:
            return R_OBSERVER_NIS
        return R_NONE


