"""Input health of the service (docs/interlocks.md): the transport's verdict as an interlock reason, and
the checks beyond it.

The transport (controller/service/can_io.py) reports staleness, E2E errors, rejected frames, device status
bits and bus state as an ``InputStatus`` in ``Measurement.inputs``; ``input_reason`` is the one mapping of
that status to an interlock reason. ``HealthMonitor`` adds the checks on the values
themselves and on the service (``check_inputs``: configuration-integrity flag, non-finite values, sensor
ranges, stuck signals, replayed recordings, driver current-tracking error, bursts of loop overruns) and on the estimator
(``check_model``: the observer's normalised innovation squared). Each returns one reason code
(R_NONE when healthy), most specific first.

``WindowCounter`` counts events over the last n control periods (E2E errors, overruns).
``ConfigIntegrity`` recomputes the hash of the running configuration and of the interlock thresholds
(not RT-safe: run it from a thread or between cycles; it only sets a flag the loop reads).
RT-safe: ``input_reason``, ``check_inputs``, ``set_prediction``, ``check_model`` and ``WindowCounter.add``
allocate nothing (beyond Python floats) and never log.
"""
from __future__ import annotations

import hashlib
import json
import math
import threading

from io_adapters.can.status import STATUS, InputStatus
from io_adapters.states import HoistingPhase, Reason

from controller.safety.encoder import EncoderCheck
from controller.safety.replay import ReplayCheck
from controller.safety.interlock import (R_BUS_ERROR, R_CONFIG_INTEGRITY, R_DRIVER_FAULT, R_DRIVER_TRACKING, R_E2E_COUNTER,
                                         R_E2E_CRC, R_INPUT_INVALID, R_INPUT_NAN, R_INPUT_RANGE, R_INPUT_STALE,
                                         R_INPUT_REPLAY, R_INPUT_STUCK, R_NONE, R_OBSERVER_NIS, R_OVERRUN_BURST, R_RTR_STORM,
                                         R_SENSOR_STATUS)

#: hoisting phases in which the signals must move
MOVING_PHASES = (HoistingPhase.ACCELERATION, HoistingPhase.CONSTANT, HoistingPhase.DECELERATION)
_STUCK_ATTRS = ("T1", "T2", "xm1", "xm2")
#: resolution of the transmitted values (config/hoist.dbc scale of LCn_Tension.Tension [N] and
#: SUSPn_Displacement.Displacement [m]; tests/test_interlock.py checks them against the DBC)
RESOLUTION = (0.1, 0.1, 1.0e-5, 1.0e-5)
#: the signals checked for a replayed recording (controller/safety/replay.py), the first of _STUCK_ATTRS
REPLAY_CHANNELS = ("T1", "T2")
#: accepted probability that a healthy noisy signal at rest repeats stuck_cycles periods
STUCK_FALSE_ALARM = 1.0e-9


def repeat_probability(sigma: float, q: float) -> float:
    """Probability that two independent samples of Gaussian noise sigma, quantised with step q, are
    equal: sum_k P(k)^2 ~ q / (2 sigma sqrt(pi)) for q << sigma (1 for sigma = 0). Not RT-safe."""
    if sigma <= 0.0:
        return 1.0
    return min(1.0, q / (2.0 * sigma * math.sqrt(math.pi)))

#: transport finding -> interlock reason, most specific cause first: a bus problem (the controller's own
#: error state, then a node babbling remote frames) explains rejected and stale frames, a device that reports its own fault explains odd values, and a lasting loss (stale)
#: is named only when nothing more specific was seen
INPUT_REASONS = (
    (InputStatus.BUS, R_BUS_ERROR),
    (InputStatus.RTR_STORM, R_RTR_STORM),
    (InputStatus.DRIVER_FAULT, R_DRIVER_FAULT),
    (InputStatus.SENSOR_STATUS, R_SENSOR_STATUS),
    (InputStatus.E2E_CRC, R_E2E_CRC),
    (InputStatus.E2E_COUNTER, R_E2E_COUNTER),
    (InputStatus.RANGE, R_INPUT_RANGE),
    (InputStatus.INVALID, R_INPUT_INVALID),
    (InputStatus.STALE, R_INPUT_STALE),
)


def _first_reason(status: int) -> Reason:
    for flag, reason in INPUT_REASONS:
        if status & flag:
            return reason
    return R_NONE


_REASON_OF_STATUS = tuple(_first_reason(s) for s in STATUS)
#: the interlock reason by InputStatus value (``input_reason`` as a tuple the loop indexes itself)
REASON_OF_STATUS = _REASON_OF_STATUS


def input_reason(status: InputStatus) -> Reason:
    """The interlock reason of a transport's ``InputStatus`` (R_NONE when healthy): the first cause of
    INPUT_REASONS present. RT-safe (a tuple index)."""
    return _REASON_OF_STATUS[status]


class WindowCounter:
    """Sum of per-period counts over the last ``n`` periods (ring of ints, preallocated). RT-safe."""

    __slots__ = ("n", "_ring", "_i", "total")

    def __init__(self, n: int) -> None:
        self.n = max(1, int(n))
        self._ring = [0] * self.n
        self._i = 0
        self.total = 0

    def add(self, k: int) -> int:
        i = self._i
        self.total += k - self._ring[i]
        self._ring[i] = k
        self._i = i + 1 if i + 1 < self.n else 0
        return self.total

    def clear(self) -> None:
        for i in range(self.n):
            self._ring[i] = 0
        self.total = 0


class HealthMonitor:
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
        self.encoder = EncoderCheck.from_config(cfg, self.period)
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


def config_digest(cfg, interlock) -> str:
    """sha256 of the configuration values and the interlock thresholds in force. Not RT-safe."""
    blob = json.dumps({"cfg": cfg.as_dict(), "interlock": list(interlock.params())}, sort_keys=True,
                      separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()


class ConfigIntegrity:
    """Configuration-integrity check: the digest of the running configuration (values + interlock
    thresholds) must stay the digest taken at start-up. ``check()`` recomputes it and clears
    ``monitor.config_ok`` on a mismatch (latched: a corrupted configuration is never trusted again in this
    process). ``start()`` runs the check every ``period_s`` on a daemon thread. Not RT-safe."""

    def __init__(self, cfg, interlock, monitor: HealthMonitor, period_s: float) -> None:
        self.cfg = cfg
        self.interlock = interlock
        self.monitor = monitor
        self.period_s = float(period_s)
        self.digest = config_digest(cfg, interlock)
        self.checks = 0
        self.mismatch: str | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def check(self) -> bool:
        self.checks += 1
        try:
            d = config_digest(self.cfg, self.interlock)
        except Exception as exc:   # a corrupted value that no longer serialises is a mismatch too
            d = f"unhashable: {exc!r}"[:200]
        if d != self.digest:
            self.mismatch = d
            self.monitor.config_ok = False
        return self.monitor.config_ok

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.check()

    def start(self) -> None:
        if self._thread is None:
            self._thread = threading.Thread(target=self._run, name="hoist-config-integrity", daemon=True)
            self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
