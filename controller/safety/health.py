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
The monitor's state is a float64 and an int64 vector (controller/safety/health_kernel.py gives the layout
and holds the compiled checks); its methods run those kernels, and the service's update kernel runs the
same ones on the monitor's place in its state arena (controller/safety/arena.py).
RT-safe: ``input_reason``, ``check_inputs``, ``set_prediction``, ``check_model`` and ``WindowCounter.add``
allocate nothing (beyond Python floats) and never log.
"""
from __future__ import annotations

import hashlib
import json
import math
import threading

import numpy as np

from io_adapters.can.status import STATUS, InputStatus
from io_adapters.states import HoistingPhase, Reason

from controller.safety import health_kernel as K
from controller.safety.arena import float_field, int_field, set_vectors
from controller.safety.encoder import EncoderCheck
from controller.safety.replay import ReplayCheck
from controller.safety.interlock import (R_BUS_ERROR, R_DRIVER_FAULT, R_E2E_COUNTER, R_E2E_CRC, R_INPUT_INVALID,
                                         R_INPUT_RANGE, R_INPUT_STALE, R_NONE, R_RTR_STORM, R_SENSOR_STATUS)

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


class _OverrunWindow:
    """Read-only view of the monitor's overrun window (its n and total, WindowCounter's attributes)."""

    __slots__ = ("_m",)

    def __init__(self, monitor) -> None:
        self._m = monitor

    @property
    def n(self) -> int:
        return int(self._m._I[K.HM_OV_N])

    @property
    def total(self) -> int:
        return int(self._m._I[K.HM_OV_TOTAL])


class HealthMonitor:
    t_max = float_field(K.HM_T_MAX)
    i_lo = float_field(K.HM_I_LO)
    i_hi = float_field(K.HM_I_HI)
    current_tol = float_field(K.HM_CURRENT_TOL)
    nis_max = float_field(K.HM_NIS_MAX)
    nis_alpha = float_field(K.HM_NIS_ALPHA)
    period = float_field(K.HM_PERIOD)
    nis_f = float_field(K.HM_NIS_F, "the low-passed observer NIS")
    stuck_cycles = int_field(K.HM_STUCK_CYCLES)
    tracking_cycles = int_field(K.HM_TRACKING_CYCLES)
    overrun_limit = int_field(K.HM_OVERRUN_LIMIT)
    _overruns_seen = int_field(K.HM_OVERRUNS_SEEN)
    config_ok = int_field(K.HM_CONFIG_OK, "written by ConfigIntegrity (another thread); read by the checks",
                          flag=True)

    def __init__(self, cfg, period_s: float) -> None:
        """Thresholds from [interlock], [sensors] and [actuator]; period_s the control period. Not RT-safe."""
        if REPLAY_CHANNELS != ("T1", "T2"):
            raise ValueError(f"health: the replay kernel checks T1, T2; REPLAY_CHANNELS = {REPLAY_CHANNELS!r}")
        il = cfg["interlock"]
        n_window = max(1, int(round(il["overrun_window_s"] / period_s)))
        set_vectors(self, np.zeros(K.HM_F_SIZE), np.zeros(K.HM_RING + n_window, dtype=np.int64))
        self.period = float(period_s)
        self.t_max = float(cfg["sensors"]["load_cell_fs"])
        self.i_lo = -il["current_tol"]
        self.i_hi = cfg["actuator"]["Imax"] + il["current_tol"]
        self.current_tol = il["current_tol"]
        self.stuck_cycles = int(il["stuck_cycles"])
        self.tracking_cycles = max(1, int(round(il["tracking_min_s"] / self.period)))
        self.nis_max = il["nis_max"]
        self.nis_alpha = min(1.0, self.period / il["nis_tau_s"])
        # the overrun window: WindowCounter(round(overrun_window_s / period)) in the int vector
        self._I[K.HM_OV_N] = n_window
        self.overruns = _OverrunWindow(self)
        self.overrun_limit = int(il["overrun_limit"])
        # stuck at rest: at rest only the sensor noise moves the values, so the check is on at rest for a
        # signal whose configured noise makes a false repeat of stuck_cycles periods negligible
        se = cfg["sensors"]
        sigma = (se["load_cell_noise_fs"] * se["load_cell_fs"],) * 2 + (se["disp_noise"],) * 2
        self.stuck_at_rest = tuple(repeat_probability(sg, q) ** (self.stuck_cycles - 1) < STUCK_FALSE_ALARM
                                   for sg, q in zip(sigma, RESOLUTION))
        for i, on in enumerate(self.stuck_at_rest):
            self._I[K.HM_AT_REST + i] = int(on)
        self.encoder = EncoderCheck.from_config(cfg, self.period)
        # a recording sent again with continuing counters: its values repeat exactly (controller/safety/replay.py)
        # (the load cells: the imbalance constraint's inputs)
        self.replay = ReplayCheck.from_config(cfg, self.period, REPLAY_CHANNELS, RESOLUTION[:len(REPLAY_CHANNELS)])
        self.config_ok = True
        self.reset()

    def _state(self):
        return (self._F, self._I)

    def _bind(self, views) -> None:
        set_vectors(self, *views)

    def reset(self) -> None:
        """Forget the signal history (activation, after a skipped control step). RT-safe."""
        K.health_reset(self._F, self._I, self.encoder._F, self.encoder._I)
        self.replay.clear()

    def check_inputs(self, m, overruns_total: int, periods: int = 1) -> Reason:
        """Verdict on the values of this period (the transport already found them fresh and intact):
        configuration integrity, NaN, sensor ranges, stuck signals (while hoisting; at rest for the
        signals whose noise allows it), a replayed recording (a window of a tension equal to an earlier
        one: controller/safety/replay.py), the encoder (controller/safety/encoder.py; ``periods`` control
        periods since the previous check), driver current tracking against the prediction stored by
        ``set_prediction`` last period, bursts of loop overruns (overruns_total: the loop's count).
        Returns a reason code (R_NONE = healthy). RT-safe."""
        enc, rp = self.encoder, self.replay
        return Reason(K.check_inputs(self._F, self._I, enc._F, enc._I, rp._I, rp._F, rp._nch, rp.size, m.T1, m.T2,
                                     m.xm1, m.xm2, m.I1, m.I2, m.s, m.sdot, int(m.phase), int(m.fresh),
                                     int(overruns_total), int(periods)))

    def set_prediction(self, ip1: float, ip2: float) -> None:
        """Driver currents [A] predicted for the command of this period (NaN: unknown, the tracking check
        restarts). RT-safe."""
        K.set_prediction(self._F, self._I, ip1, ip2)

    def check_model(self, nis: float, implausible: bool = False) -> Reason:
        """Estimator verdict after a control step: the NIS low-pass filtered with nis_tau_s above nis_max.
        While the total load is implausible the interlock's plausibility check owns the case (the
        innovation is its consequence) and the NIS verdict is held back. RT-safe."""
        return Reason(K.check_model(self._F, float(nis), bool(implausible)))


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
