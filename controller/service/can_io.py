"""The service's CAN transport: SensorAdapter (load cells, displacements, encoder, driver status),
DriverAdapter (current setpoints) and PlcAdapter (interlock/status + heartbeat) on one bus.

``read`` classifies the input health of the period into one reason code (controller/safety/interlock.py),
most specific cause first: bus error-passive/bus-off/receive errors (R_BUS_ERROR), driver fault bits
(R_DRIVER_FAULT), sensor status bits (R_SENSOR_STATUS), E2E CRC errors and alive-counter errors at
``e2e_error_limit`` within ``e2e_window_s`` (R_E2E_CRC, R_E2E_COUNTER), DBC range rejects and other
rejected frames at the same limit (R_INPUT_RANGE, R_INPUT_INVALID), stale or never-received signals
(R_INPUT_STALE). A single corrupted frame is discarded (its signals keep their previous value and age)
and tolerated; staleness catches a lasting loss.

``write_status`` also sets the heartbeat permit: CTRL_Heartbeat is sent only while the interlock is OK or
WARN (de-energise-to-trip: a missing heartbeat is a trip at the PLC; docs/interlocks.md).
RT-safe phases (non-blocking drain and send; faults are counted, never raised).
"""
from __future__ import annotations

from io_adapters.can import (IN_BUS, IN_STALE, CanBus, DriverAdapter, FrameCodec, PlcAdapter, SensorAdapter,
                             open_bus)

from controller.safety.health import WindowCounter
from controller.safety.interlock import (R_BUS_ERROR, R_DRIVER_FAULT, R_E2E_COUNTER, R_E2E_CRC, R_INPUT_INVALID, R_INPUT_RANGE,
                        R_INPUT_STALE, R_NONE, R_SENSOR_STATUS, TRIP)
from controller.service.hoist import Measurement, ServiceIO

_COUNTER_REASONS = ("counter_invalid", "counter_repeated", "counter_skipped")
_RANGE_REASONS = ("out_of_range", "non_finite")
_OTHER_REASONS = ("wrong_dlc", "decode_error", "invalid_enum", "unknown_id", "remote_frame", "fd_frame", "extended_id")
SERVICE_ACTIVE = 2


class CanServiceIO(ServiceIO):
    def __init__(self, bus: CanBus, control_rate_hz: float, i_max: float, e2e_error_limit: int = 2,
                 e2e_window_s: float = 0.05) -> None:
        self.bus = bus
        self.codec = FrameCodec(control_rate_hz=control_rate_hz)
        self.sensor = SensorAdapter(bus, self.codec)
        self.driver = DriverAdapter(bus, self.codec, i_max=i_max)
        self.plc = PlcAdapter(bus, self.codec)
        for a in (self.sensor, self.driver, self.plc):
            r = a.configure()
            if not r.ok:
                raise RuntimeError(f"{type(a).__name__}: {r.detail}")
            a.activate()
        n = max(1, int(round(e2e_window_s * control_rate_hz)))
        self.e2e_limit = int(e2e_error_limit)
        self._crc = WindowCounter(n)
        self._ctr = WindowCounter(n)
        self._rng = WindowCounter(n)
        self._oth = WindowCounter(n)
        self._rej = self.codec.rejects
        self._seen = [0, 0, 0, 0]
        t = self.sensor.table
        self._sens_status = tuple(t.index(k) for k in ("LC1_Tension.Status", "LC2_Tension.Status",
                                                       "SUSP1_Displacement.Status", "SUSP2_Displacement.Status"))
        self._drv_status = (t.index("MRD1_Status.FaultBits"), t.index("MRD2_Status.FaultBits"))
        self._val = t.value
        self.now = 0.0
        self.input_flags = 0
        self.reason = R_NONE
        self.faults_seen = {"stale": 0, "rejected": 0, "device": 0, "bus": 0}

    @classmethod
    def from_config(cls, cfg, channel=None) -> "CanServiceIO":
        c = cfg["can"]
        bus = open_bus(c["interface"], channel or c["channel"], c["bitrate"])
        il = cfg["interlock"]
        return cls(bus, cfg["service"]["control_rate_hz"], cfg["actuator"]["Imax"], il["e2e_error_limit"],
                   il["e2e_window_s"])

    def _delta(self, i: int, names) -> int:
        rej = self._rej
        tot = 0
        for n in names:
            tot += rej[n]
        d = tot - self._seen[i]
        self._seen[i] = tot
        return d

    def read(self, now_s: float, m: Measurement) -> None:
        self.now = now_s
        self.sensor.read(now_s)
        f = self.sensor.fill(m, now_s)
        self.input_flags = f
        lim = self.e2e_limit
        crc = self._crc.add(self._delta(0, ("crc",))) >= lim
        ctr = self._ctr.add(self._delta(1, _COUNTER_REASONS)) >= lim
        rng = self._rng.add(self._delta(2, _RANGE_REASONS)) >= lim
        oth = self._oth.add(self._delta(3, _OTHER_REASONS)) >= lim
        val = self._val
        drv = sens = False
        for i in self._drv_status:
            v = val[i]
            if v == v and int(v) & 0xFF:
                drv = True
        for i in self._sens_status:
            v = val[i]
            if v == v and int(v) & 0xF:
                sens = True
        if f & IN_BUS:
            r = R_BUS_ERROR
            self.faults_seen["bus"] += 1
        elif drv:
            r = R_DRIVER_FAULT
        elif sens:
            r = R_SENSOR_STATUS
        elif crc:
            r = R_E2E_CRC
        elif ctr:
            r = R_E2E_COUNTER
        elif rng:
            r = R_INPUT_RANGE
        elif oth:
            r = R_INPUT_INVALID
        elif f & IN_STALE:
            r = R_INPUT_STALE
        else:
            r = R_NONE
        if f & IN_STALE:
            self.faults_seen["stale"] += 1
        if drv or sens:
            self.faults_seen["device"] += 1
        if crc or ctr or rng or oth:
            self.faults_seen["rejected"] += 1
        self.reason = r
        m.fault = r

    def write_setpoints(self, I1: float, I2: float, enable: bool) -> None:
        self.driver.command(I1, I2, enable)
        self.driver.write(self.now)

    def write_status(self, state: int, reason: int, eta: float, margin: float, overruns: int = 0,
                     service_state: int = SERVICE_ACTIVE) -> None:
        plc = self.plc
        plc.set_status(state, reason, eta, margin)
        plc.set_service(service_state, overruns)
        plc.permit = state < TRIP and service_state == SERVICE_ACTIVE
        plc.write(self.now)

    def stats(self) -> dict:
        return {"input_faults": dict(self.faults_seen), "reason": self.reason, "sensor": self.sensor.stats(),
                "driver": self.driver.stats(), "plc": self.plc.stats(), "codec_rejects": dict(self.codec.rejects)}
