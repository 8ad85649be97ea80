"""The service's CAN transport: SensorAdapter (load cells, displacements, encoder, driver status),
DriverAdapter (current setpoints) and PlcAdapter (interlock/status + heartbeat) on one bus.
RT-safe phases (non-blocking drain and send; faults are counted, never raised)."""
from __future__ import annotations

from io_adapters.can import (IN_BUS, IN_DEVICE_FAULT, IN_REJECTED, IN_STALE, CanBus, DriverAdapter, FrameCodec,
                             PlcAdapter, SensorAdapter, open_bus)

from .interlock import R_INPUT_INVALID, R_INPUT_STALE, R_NONE
from .service import Measurement, ServiceIO

R_BUS = R_INPUT_INVALID  # bus error-passive / bus-off is an input-health fault on the PLC frame


class CanServiceIO(ServiceIO):
    def __init__(self, bus: CanBus, control_rate_hz: float, i_max: float) -> None:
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
        self.now = 0.0
        self.input_flags = 0
        self.faults_seen = {"stale": 0, "rejected": 0, "device": 0, "bus": 0}

    @classmethod
    def from_config(cls, cfg, channel=None) -> "CanServiceIO":
        c = cfg["can"]
        bus = open_bus(c["interface"], channel or c["channel"], c["bitrate"])
        return cls(bus, cfg["service"]["control_rate_hz"], cfg["actuator"]["Imax"])

    def read(self, now_s: float, m: Measurement) -> None:
        self.now = now_s
        self.sensor.read(now_s)
        f = self.sensor.fill(m, now_s)
        self.input_flags = f
        if f == 0:
            m.fault = R_NONE
            return
        if f & IN_STALE:
            self.faults_seen["stale"] += 1
            m.fault = R_INPUT_STALE
        else:
            m.fault = R_INPUT_INVALID
        if f & IN_REJECTED:
            self.faults_seen["rejected"] += 1
        if f & IN_DEVICE_FAULT:
            self.faults_seen["device"] += 1
        if f & IN_BUS:
            self.faults_seen["bus"] += 1

    def write_setpoints(self, I1: float, I2: float, enable: bool) -> None:
        self.driver.command(I1, I2, enable)
        self.driver.write(self.now)

    def write_status(self, state: int, reason: int, eta: float, margin: float) -> None:
        self.plc.set_status(state, reason, eta, margin)
        self.plc.write(self.now)

    def stats(self) -> dict:
        return {"input_faults": dict(self.faults_seen), "sensor": self.sensor.stats(), "driver": self.driver.stats(),
                "plc": self.plc.stats()}
