"""The service's CAN transport: SensorAdapter (load cells, displacements, encoder, driver status),
DriverAdapter (current setpoints) and PlcAdapter (interlock/status + heartbeat) on one bus.

``read`` fills the Measurement and reports the input health of the period in ``Measurement.inputs``, the
``InputStatus`` the sensor adapter decoded (io_adapters/can/status.py), with one policy applied here:
rejected frames count only at ``e2e_error_limit`` within ``e2e_window_s`` per class (E2E CRC, alive
counter, DBC range, other), so a single corrupted frame is discarded (its signals keep their previous
value and age) and tolerated; staleness catches a lasting loss. The service turns the status into an
interlock reason (controller/safety/health.py ``input_reason``).

Remote (RTR) frames on our IDs carry no data: the bus skips them and counts them per ID
(io_adapters/can/bus.py); here only their rate counts, ``rtr_limit`` or more within ``rtr_window_s`` setting
``InputStatus.RTR_STORM`` (FAULT ``rtr_storm``: a babbling node; docs/can-bus.md "Remote frames").

``write_status`` also sets the heartbeat permit: CTRL_Heartbeat is sent only while the interlock is OK or
WARN and the service ACTIVE (de-energise-to-trip: a missing heartbeat is a trip at the PLC;
docs/interlocks.md).
RT-safe phases (non-blocking drain and send; faults are counted, never raised).
"""
from __future__ import annotations

from io_adapters.can import REJECT_CLASSES, CanBus, DriverAdapter, FrameCodec, InputStatus, PlcAdapter, SensorAdapter, open_bus
from io_adapters.can.bus import rtr_by_id
from io_adapters.can.status import STATUS
from io_adapters.states import InterlockState, Reason, ServiceState

from controller.safety.health import WindowCounter, input_reason
from controller.service.ports import Measurement, ServiceIO

_STALE = int(InputStatus.STALE)
_DEVICE = int(InputStatus.SENSOR_STATUS | InputStatus.DRIVER_FAULT)
_BUS = int(InputStatus.BUS)
_RTR_STORM = int(InputStatus.RTR_STORM)
#: remote (RTR) frames on our IDs that make a FAULT rtr_storm: at least RTR_LIMIT within RTR_WINDOW_S (the
#: shipped [interlock] rtr_limit / rtr_window_s; docs/can-bus.md "Remote frames" gives the reasoning)
RTR_LIMIT = 100
RTR_WINDOW_S = 1.0
#: the shortest timeout of a received signal (the shipped [interlock] input_timeout_s; docs/interlocks.md)
INPUT_TIMEOUT_S = 0.05
_TRIP = InterlockState.TRIP
_ACTIVE = ServiceState.ACTIVE
SERVICE_ACTIVE = ServiceState.ACTIVE


class CanServiceIO(ServiceIO):
    def __init__(self, bus: CanBus, control_rate_hz: float, i_max: float, e2e_error_limit: int = 2,
                 e2e_window_s: float = 0.05, rtr_limit: int = RTR_LIMIT, rtr_window_s: float = RTR_WINDOW_S,
                 input_timeout_s: float = INPUT_TIMEOUT_S) -> None:
        self.bus = bus
        self.codec = FrameCodec(control_rate_hz=control_rate_hz)
        self.sensor = SensorAdapter(bus, self.codec, min_timeout_s=input_timeout_s)
        self.driver = DriverAdapter(bus, self.codec, i_max=i_max)
        self.plc = PlcAdapter(bus, self.codec)
        for a in (self.sensor, self.driver, self.plc):
            r = a.configure()
            if not r.ok:
                raise RuntimeError(f"{type(a).__name__}: {r.detail}")
            a.activate()
        n = max(1, int(round(e2e_window_s * control_rate_hz)))
        self.e2e_limit = int(e2e_error_limit)
        # one window per rejected-frame class, in the order of REJECT_CLASSES (SensorAdapter.new_rejects)
        self._windows = tuple((int(flag), WindowCounter(n)) for flag, _ in REJECT_CLASSES)
        self._reject_mask = 0
        for flag, _ in REJECT_CLASSES:
            self._reject_mask |= int(flag)
        self._keep_mask = ~self._reject_mask   # the flags read keeps of the sensor adapter's
        self._windows_busy = False             # some window holds a count
        # remote frames on our IDs are skipped by the bus (they carry no data) and judged here by their rate
        if not (isinstance(rtr_limit, int) and rtr_limit >= 1):
            raise ValueError(f"rtr_limit = {rtr_limit!r}: remote frames that make a FAULT rtr_storm, an integer >= 1")
        self.rtr_limit = int(rtr_limit)
        self._rtr_window = WindowCounter(max(1, int(round(rtr_window_s * control_rate_hz))))
        self._rtr_seen = bus.rtr_frames
        self.now = 0.0
        self.status = InputStatus(0)
        self.faults_seen = {"stale": 0, "rejected": 0, "device": 0, "bus": 0, "rtr_storm": 0}

    @classmethod
    def from_config(cls, cfg, channel=None) -> "CanServiceIO":
        c = cfg["can"]
        bus = open_bus(c["interface"], channel or c["channel"], c["bitrate"])
        il = cfg["interlock"]
        return cls(bus, cfg["service"]["control_rate_hz"], cfg["actuator"]["Imax"], il["e2e_error_limit"],
                   il["e2e_window_s"], il["rtr_limit"], il["rtr_window_s"], il["input_timeout_s"])

    @property
    def reason(self) -> Reason:
        """The interlock reason of the latest input status."""
        return input_reason(self.status)

    def read(self, now_s: float, m: Measurement) -> None:
        self.now = now_s
        sensor = self.sensor
        # the drain and the fill (one compiled call on a healthy bus)
        f = sensor.read_fill(m, now_s) & self._keep_mask
        # an empty window that gets a zero stays empty: its ring (all zeros) need not turn. With no reject
        # counted this fill (the sensor's counts all zero) and every window empty, none does (every
        # period of a healthy bus)
        if sensor.counts_set or self._windows_busy:
            lim = self.e2e_limit
            counts = sensor.new_rejects
            busy = False
            i = 0
            for flag, window in self._windows:
                c = counts[i]
                if (window.add(c) if c or window.total else 0) >= lim:
                    f |= flag
                if window.total:
                    busy = True
                i += 1
            self._windows_busy = busy
        rtr = self.bus.rtr_frames
        w = self._rtr_window
        # an empty window that gets a zero stays empty (and rtr_limit >= 1): not turned on a quiet bus
        if rtr != self._rtr_seen or w.total:
            if w.add(rtr - self._rtr_seen) >= self.rtr_limit:
                f |= _RTR_STORM
            self._rtr_seen = rtr
        if f:
            seen = self.faults_seen
            if f & _RTR_STORM:
                seen["rtr_storm"] += 1
            if f & _BUS:
                seen["bus"] += 1
            if f & _STALE:
                seen["stale"] += 1
            if f & _DEVICE:
                seen["device"] += 1
            if f & self._reject_mask:
                seen["rejected"] += 1
        st = STATUS[f]
        self.status = st
        m.inputs = st

    def write_setpoints(self, I1: float, I2: float, enable: bool) -> None:
        self.driver.command(I1, I2, enable)
        self.driver.write(self.now)

    def write_status(self, state: InterlockState, reason: Reason, eta: float, margin: float, overruns: int = 0,
                     service_state: ServiceState = ServiceState.ACTIVE) -> None:
        self.plc.write_status(state, reason, eta, margin, service_state, overruns,
                              state < _TRIP and service_state == _ACTIVE, self.now)

    def write_advisory(self, decision: int, reason: int, a_permitted: float, predicted_Ms: float, payload_kg: float,
                       ecc_m: float) -> None:
        # stored; sent by the next write_status (the PLC adapter's write)
        self.plc.set_advisory(decision, reason, a_permitted, predicted_Ms, payload_kg, ecc_m)

    def stats(self) -> dict:
        faults = dict(self.faults_seen)
        faults["rtr_frames"] = rtr_by_id(self.bus.rtr)   # remote frames per ID (ignored; a storm is rtr_storm)
        return {"input_faults": faults, "reason": self.reason, "sensor": self.sensor.stats(),
                "driver": self.driver.stats(), "plc": self.plc.stats(), "codec_rejects": dict(self.codec.rejects)}
