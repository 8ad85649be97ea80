"""CAN adapters in the manner of python-can's BusABC: one small interface, configure / activate /
read / write / deactivate, each returning a ``Result``.

Controller side: ``SensorAdapter`` (drains load cells, displacements, encoder/PLC state and driver
status into a ``SignalTable``), ``DriverAdapter`` (the two current-setpoint frames), ``PlcAdapter``
(interlock/status and heartbeat). Plant side (the mirrors, used by plant_sim.hil.can_node.CanPlantNode and
HIL benches): ``PlantSensorTx`` (sends what the controller receives, through a ``FaultInjector``) and
``PlantDriverRx`` (drains what the controller sends).

Adapters of one node share one ``CanBus`` and one ``FrameCodec``; exactly one adapter per bus receives
(it sets the bus's acceptance filter to its frames), the others only send. ``write`` is meant to be
called once per control period: frames slower than the control period are sent every n-th call,
n = round(cycle / control period) (deterministic, no clock needed). ``read(now)`` drains everything
queued with ``recv(timeout=0)`` (bounded by ``max_frames``) and stamps it with ``now`` (the loop clock,
seconds; time.monotonic() if omitted), which the staleness test uses.

RT notes: read/write allocate only cantools' small dicts and the can.Message objects; they never block
and never raise (faults are counted and reflected in the returned Result).
"""
from __future__ import annotations

import enum
import math
import time
from dataclasses import dataclass

import can

from io_adapters.can.bus import CanBus
from io_adapters.can.codec import FrameCodec
from io_adapters.can.faults import FaultInjector
from io_adapters.can.table import SignalTable

__all__ = ["SERVICE_STATES", "Code", "Result", "CanAdapter", "RxAdapter", "SensorAdapter", "DriverAdapter", "PlcAdapter",
           "PlantSensorTx", "PlantDriverRx", "SENSOR_FRAMES", "SETPOINT_FRAMES", "PLC_FRAMES", "MEASUREMENT",
           "IN_STALE", "IN_REJECTED", "IN_DEVICE_FAULT", "IN_BUS", "LC_OVERLOAD", "LC_UNDERLOAD", "LC_SENSOR_FAULT",
           "LC_NOT_CALIBRATED", "SUSP_OUT_OF_RANGE", "SUSP_SENSOR_FAULT", "DRV_SETPOINT_TIMEOUT", "DRV_SETPOINT_E2E",
           "DRV_OVERCURRENT", "DRV_OPEN_COIL", "DRV_OVERTEMP", "DRV_UNDERVOLTAGE", "DRV_INTERNAL"]

SENSOR_FRAMES = ("LC1_Tension", "LC2_Tension", "SUSP1_Displacement", "SUSP2_Displacement", "HOIST_Encoder",
                 "MRD1_Status", "MRD2_Status")
SETPOINT_FRAMES = ("MRD1_Setpoint", "MRD2_Setpoint")
PLC_FRAMES = ("CTRL_Interlock", "CTRL_Heartbeat")
#: CTRL_Heartbeat.ServiceState codes (the names of controller.runtime.State)
SERVICE_STATES = ("UNCONFIGURED", "INACTIVE", "ACTIVE", "FAULT", "FINALIZED")

#: attribute of the service's Measurement -> table key (SensorAdapter.fill)
MEASUREMENT = (("T1", "LC1_Tension.Tension"), ("T2", "LC2_Tension.Tension"),
               ("xm1", "SUSP1_Displacement.Displacement"), ("xm2", "SUSP2_Displacement.Displacement"),
               ("I1", "MRD1_Status.Current"), ("I2", "MRD2_Status.Current"),
               ("s", "HOIST_Encoder.Position"), ("sdot", "HOIST_Encoder.Velocity"), ("phase", "HOIST_Encoder.Phase"))

# SensorAdapter.fill() input-health bits
IN_STALE = 1          # a signal is older than its timeout (or never received)
IN_REJECTED = 2       # frames were rejected since the last fill (E2E, DLC, range, ...)
IN_DEVICE_FAULT = 4   # a load cell / displacement sensor status bit or a driver fault bit is set
IN_BUS = 8            # bus error passive / bus off / receive errors since the last fill

# status bits (config/hoist.dbc comments)
LC_OVERLOAD, LC_UNDERLOAD, LC_SENSOR_FAULT, LC_NOT_CALIBRATED = 1, 2, 4, 8
SUSP_OUT_OF_RANGE, SUSP_SENSOR_FAULT = 1, 2
DRV_SETPOINT_TIMEOUT, DRV_SETPOINT_E2E, DRV_OVERCURRENT, DRV_OPEN_COIL = 1, 2, 4, 8
DRV_OVERTEMP, DRV_UNDERVOLTAGE, DRV_INTERNAL = 16, 32, 128


class Code(enum.IntEnum):
    OK = 0
    DEGRADED = 1     # the call worked but something was counted (rejects, tx faults, error frames)
    ERROR = 2        # bus off, receive error, or a lifecycle call that failed
    NOT_ACTIVE = 3   # read/write outside the active state (nothing done)


@dataclass(frozen=True)
class Result:
    code: Code
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.code == Code.OK

    def __bool__(self) -> bool:
        return self.code == Code.OK


R_OK = Result(Code.OK)
R_DEGRADED = Result(Code.DEGRADED, "faults counted; see stats()")
R_NOT_ACTIVE = Result(Code.NOT_ACTIVE, "adapter not active")
R_BUS_OFF = Result(Code.ERROR, "bus off")
R_RX_ERROR = Result(Code.ERROR, "receive error")


def _now(now):
    return time.monotonic() if now is None else now


class CanAdapter:
    """Base adapter: lifecycle unconfigured -> (configure) -> inactive -> (activate) -> active ->
    (deactivate) -> inactive. Subclasses set ``rx_frames``/``tx_frames`` and override ``_read``/``_write``
    and the ``_on_*`` hooks."""

    rx_frames: tuple = ()
    tx_frames: tuple = ()

    def __init__(self, bus: CanBus, codec: FrameCodec) -> None:
        self.bus = bus
        self.codec = codec
        self.state = "unconfigured"
        self.reads = 0
        self.writes = 0

    # ---- lifecycle -------------------------------------------------------------------------------
    def configure(self) -> Result:
        if self.state not in ("unconfigured", "inactive"):
            return Result(Code.ERROR, f"configure from state {self.state}")
        missing = [f for f in self.rx_frames + self.tx_frames if f not in self.codec.frames]
        if missing:
            return Result(Code.ERROR, f"frames not in the DBC: {', '.join(missing)}")
        try:
            self._on_configure()
        except Exception as exc:
            return Result(Code.ERROR, f"configure failed: {exc}")
        self.state = "inactive"
        return R_OK

    def activate(self) -> Result:
        if self.state != "inactive":
            return Result(Code.ERROR, f"activate from state {self.state}")
        self._on_activate()
        self.state = "active"
        return R_OK

    def deactivate(self) -> Result:
        if self.state != "active":
            return Result(Code.ERROR, f"deactivate from state {self.state}")
        self._on_deactivate()
        self.state = "inactive"
        return R_OK

    def _on_configure(self) -> None:
        pass

    def _on_activate(self) -> None:
        pass

    def _on_deactivate(self) -> None:
        pass

    # ---- RT path ---------------------------------------------------------------------------------
    def read(self, now: float | None = None) -> Result:
        if self.state != "active":
            return R_NOT_ACTIVE
        self.reads += 1
        return self._read(_now(now))

    def write(self, now: float | None = None) -> Result:
        if self.state != "active":
            return R_NOT_ACTIVE
        self.writes += 1
        return self._write(_now(now))

    def _read(self, now: float) -> Result:
        return R_OK

    def _write(self, now: float) -> Result:
        return R_OK

    def stats(self) -> dict:
        return {"state": self.state, "reads": self.reads, "writes": self.writes}


class RxAdapter(CanAdapter):
    """Drains the bus into a SignalTable of ``rx_frames`` (latest value + receive time per signal)."""

    def __init__(self, bus: CanBus, codec: FrameCodec, stale_cycles: float = 3.0,
                 stale_overrides_s: dict | None = None, max_frames: int = 256, reset_e2e_on_activate: bool = True) -> None:
        super().__init__(bus, codec)
        self.stale_cycles = stale_cycles
        self.stale_overrides_s = stale_overrides_s
        self.max_frames = max_frames
        self.reset_e2e_on_activate = reset_e2e_on_activate
        self.table: SignalTable | None = None
        self.drained = 0
        self.last_drained = 0
        self.drain_limit_hits = 0
        self.unexpected = 0

    def _on_configure(self) -> None:
        self.table = SignalTable(self.codec.frames, self.rx_frames, self.stale_cycles, self.stale_overrides_s)
        self.bus.set_acceptance(self.codec.ids(self.rx_frames))

    def _on_activate(self) -> None:
        if self.reset_e2e_on_activate:
            for f in self.rx_frames:
                self.codec.reset_e2e(f)

    def _read(self, now: float) -> Result:
        bus = self.bus
        codec = self.codec
        table = self.table
        rej0 = codec.rejected
        err0 = bus.error_frames
        rxe0 = bus.rx_errors
        poll = bus.poll
        decode = codec.decode
        update = table.update
        n = 0
        limit = self.max_frames
        while n < limit:
            msg = poll()
            if msg is None:
                break
            n += 1
            r = decode(msg)
            if r is not None and not update(r[0], r[1], now, msg.timestamp):
                self.unexpected += 1
        self.last_drained = n
        self.drained += n
        if n >= limit:
            self.drain_limit_hits += 1
        if bus.rx_errors != rxe0:
            return R_RX_ERROR
        if bus.bus_state == "bus_off":
            return R_BUS_OFF
        if codec.rejected != rej0 or bus.error_frames != err0 or n >= limit:
            return R_DEGRADED
        return R_OK

    def stale(self, now: float | None = None) -> list[str]:
        return self.table.stale(_now(now))

    def any_stale(self, now: float | None = None) -> bool:
        return self.table.any_stale(_now(now))

    def stats(self) -> dict:
        d = super().stats()
        d.update({"drained": self.drained, "last_drained": self.last_drained,
                  "drain_limit_hits": self.drain_limit_hits, "unexpected": self.unexpected})
        return d


class SensorAdapter(RxAdapter):
    """Controller side: load cells, suspension displacements, encoder/PLC state, driver status."""

    rx_frames = SENSOR_FRAMES

    def _on_configure(self) -> None:
        super()._on_configure()
        t = self.table
        self._meas = tuple((attr, t.index(key), attr == "phase") for attr, key in MEASUREMENT)
        self._status = ((t.index("LC1_Tension.Status"), 0xF), (t.index("LC2_Tension.Status"), 0xF),
                        (t.index("SUSP1_Displacement.Status"), 0xF), (t.index("SUSP2_Displacement.Status"), 0xF),
                        (t.index("MRD1_Status.FaultBits"), 0xFF), (t.index("MRD2_Status.FaultBits"), 0xFF))
        self._rej_seen = self.codec.rejected
        self._rxe_seen = self.bus.rx_errors

    def fill(self, m, now: float | None = None) -> int:
        """Copy the latest values into the attributes of ``m`` (T1, T2 [N], xm1, xm2 [m], I1, I2 [A],
        s [m], sdot [m/s], phase [int]; see MEASUREMENT; a signal never received leaves its attribute
        as it was) and return the input-health bits IN_STALE | IN_REJECTED | IN_DEVICE_FAULT | IN_BUS
        (0 = healthy). RT-safe apart from float boxing (one list of the table's values)."""
        now = _now(now)
        # one C call to Python floats instead of 15 numpy scalar reads (each boxes an np.float64)
        val = self.table.value.tolist()
        for attr, idx, is_int in self._meas:
            v = val[idx]
            if v == v:
                setattr(m, attr, int(v) if is_int else v)
        flags = 0
        if self.table.any_stale(now):
            flags |= IN_STALE
        rej = self.codec.rejected
        if rej != self._rej_seen:
            flags |= IN_REJECTED
            self._rej_seen = rej
        for idx, mask in self._status:
            v = val[idx]
            if v == v and int(v) & mask:
                flags |= IN_DEVICE_FAULT
                break
        bus = self.bus
        if bus.bus_state in ("error_passive", "bus_off") or bus.rx_errors != self._rxe_seen:
            flags |= IN_BUS
            self._rxe_seen = bus.rx_errors
        return flags


class _TxAdapter(CanAdapter):
    def __init__(self, bus: CanBus, codec: FrameCodec) -> None:
        super().__init__(bus, codec)
        self.sent = 0
        self.tx_failed = 0      # encode rejected or send failed
        self._k = 0

    def _on_configure(self) -> None:
        rate = self.codec.control_rate_hz
        self._every = {f: self.codec.frames[f].periods(rate) for f in self.tx_frames}

    def _on_activate(self) -> None:
        self._k = 0

    def _send(self, frame: str, values: dict, now: float) -> bool:
        msg = self.codec.encode(frame, values, timestamp=now)
        if msg is None or not self.bus.send(msg):
            self.tx_failed += 1
            return False
        self.sent += 1
        return True

    def stats(self) -> dict:
        d = super().stats()
        d.update({"sent": self.sent, "tx_failed": self.tx_failed})
        return d


class DriverAdapter(_TxAdapter):
    """Controller side: MRD1/MRD2 current setpoints, both sent on every write (once per control period).

    ``command(I1, I2, enable1=True, enable2=None)`` stores the setpoints: a non-finite current is
    sent as 0 A with Enable = 0 (fail-passive), others are clipped to [0, i_max] (i_max defaults to the
    DBC maximum, 2 A); both are counted in ``sanitized``."""

    tx_frames = SETPOINT_FRAMES

    def __init__(self, bus: CanBus, codec: FrameCodec, i_max: float | None = None) -> None:
        super().__init__(bus, codec)
        dbc_max = min(s.maximum for f in SETPOINT_FRAMES for s in codec.frames[f].signals if s.name == "Current")
        self.i_max = dbc_max if i_max is None else min(float(i_max), dbc_max)
        self._v = ({"Enable": 0, "Current": 0.0}, {"Enable": 0, "Current": 0.0})
        self.sanitized = 0

    def command(self, I1: float, I2: float, enable1: bool = True, enable2: bool | None = None) -> None:
        en = (enable1, enable1 if enable2 is None else enable2)
        for i, c in enumerate((I1, I2)):
            v = self._v[i]
            e = 1 if en[i] else 0
            try:
                c = float(c)
            except (TypeError, ValueError):
                c = math.nan
            if not math.isfinite(c):
                c, e = 0.0, 0
                self.sanitized += 1
            elif c < 0.0 or c > self.i_max:
                c = min(max(c, 0.0), self.i_max)
                self.sanitized += 1
            v["Current"] = c
            v["Enable"] = e

    def _write(self, now: float) -> Result:
        ok = self._send("MRD1_Setpoint", self._v[0], now)
        ok = self._send("MRD2_Setpoint", self._v[1], now) and ok
        return R_OK if ok else R_DEGRADED

    def stats(self) -> dict:
        d = super().stats()
        d["sanitized"] = self.sanitized
        return d


class PlcAdapter(_TxAdapter):
    """Controller side: interlock/status frame (every n-th write, 10 ms by default) and heartbeat
    (100 ms). Both are sent on the first write after activate; the interlock frame also at once when the
    state or reason changes.

    ``permit``: the heartbeat is sent only while True (de-energise-to-trip: the service withdraws it on
    TRIP/FAULT and the PLC trips on its timeout, exactly as when the controller dies). The interlock frame
    keeps going, so the PLC also learns the state and reason. ``heartbeats`` counts heartbeats sent."""

    tx_frames = PLC_FRAMES

    def __init__(self, bus: CanBus, codec: FrameCodec) -> None:
        super().__init__(bus, codec)
        self._il = {"State": 3, "Reason": 6, "Eta": 0.0, "Margin": 0.0}   # FAULT / startup until told
        self._hb = {"ServiceState": 0, "Overruns": 0}
        self.sanitized = 0
        self.permit = True
        self.heartbeats = 0
        self._sent = [3, 6]   # state, reason last sent on CTRL_Interlock

    @staticmethod
    def _ratio(x: float) -> tuple[float, bool]:
        try:
            x = float(x)
        except (TypeError, ValueError):
            return 0.0, True
        if not math.isfinite(x):
            return 0.0, True
        if x < -1.0 or x > 1.0:
            return min(max(x, -1.0), 1.0), True
        return x, False

    def set_status(self, state: int, reason: int, eta: float, margin: float) -> None:
        """Interlock state (0 OK, 1 WARN, 2 TRIP, 3 FAULT), reason code (controller/safety/interlock.py), eta and
        margin [1] (non-finite -> 0, clipped to [-1, 1], counted in ``sanitized``)."""
        il = self._il
        il["State"] = int(state)
        il["Reason"] = int(reason)
        il["Eta"], s1 = self._ratio(eta)
        il["Margin"], s2 = self._ratio(margin)
        self.sanitized += s1 + s2

    def set_service(self, state: int, overruns: int = 0) -> None:
        """Service lifecycle state (0 UNCONFIGURED, 1 INACTIVE, 2 ACTIVE, 3 FAULT, 4 FINALIZED) and loop
        overruns (saturating at 65535)."""
        self._hb["ServiceState"] = int(state)
        self._hb["Overruns"] = min(max(int(overruns), 0), 0xFFFF)

    def _write(self, now: float) -> Result:
        k = self._k
        self._k = k + 1
        ok = True
        il = self._il
        # cyclic, and at once on a change of state or reason (the PLC learns a TRIP/FAULT within a period)
        if k % self._every["CTRL_Interlock"] == 0 or il["State"] != self._sent[0] or il["Reason"] != self._sent[1]:
            ok = self._send("CTRL_Interlock", il, now)
            self._sent[0], self._sent[1] = il["State"], il["Reason"]   # a failed send is retried cyclically
        if self.permit and k % self._every["CTRL_Heartbeat"] == 0:
            hb = self._send("CTRL_Heartbeat", self._hb, now)
            self.heartbeats += hb
            ok = hb and ok
        return R_OK if ok else R_DEGRADED

    def stats(self) -> dict:
        d = super().stats()
        d["sanitized"] = self.sanitized
        d["heartbeats"] = self.heartbeats
        d["permit"] = self.permit
        return d


# ---- plant side ---------------------------------------------------------------------------------

class PlantSensorTx(_TxAdapter):
    """Plant side: sends load cells, displacements, encoder/PLC state (every write) and driver status
    (every n-th write), each through the ``FaultInjector``. Set the values with ``set(frame, **values)``
    (or write into ``values[frame]``) before ``write(now)``."""

    tx_frames = SENSOR_FRAMES

    def __init__(self, bus: CanBus, codec: FrameCodec, injector: FaultInjector | None = None) -> None:
        super().__init__(bus, codec)
        self.injector = injector if injector is not None else FaultInjector()
        self.values = {f: {s.name: 0 for s in codec.frames[f].signals} for f in self.tx_frames}
        self._delayed: list = []    # (release time, seq, msg)
        self._seq = 0
        self.dropped = 0
        self.delayed = 0

    def set(self, frame: str, **values) -> None:
        self.values[frame].update(values)

    def due(self, frame: str) -> bool:
        """True if the next write sends ``frame`` (configured adapters only)."""
        return self._k % self._every[frame] == 0

    def _on_activate(self) -> None:
        super()._on_activate()
        self._delayed.clear()

    def _write(self, now: float) -> Result:
        ok = True
        bus = self.bus
        inj = self.injector
        if self._delayed:
            keep = []
            for item in sorted(self._delayed):
                if item[0] <= now + 1e-12:
                    if bus.send(item[2]):
                        self.sent += 1
                    else:
                        self.tx_failed += 1
                        ok = False
                else:
                    keep.append(item)
            self._delayed = keep
        if inj._errors:
            for cls, data in inj.pending_error_frames():
                bus.send(can.Message(arbitration_id=cls, is_error_frame=True, is_extended_id=False, data=data,
                                     dlc=8, timestamp=now, check=False))
        k = self._k
        self._k = k + 1
        codec = self.codec
        for frame in self.tx_frames:
            if k % self._every[frame]:
                continue
            # the injector writes into the values only to freeze a signal: without a freeze rule the frame's
            # own dict is encoded as it is (neither apply nor encode keeps or modifies it)
            v = dict(self.values[frame]) if inj._freeze else self.values[frame]
            a = inj.apply(frame, v, codec)
            msg = codec.encode(frame, v, counter=a.counter, crc_xor=a.crc_xor, timestamp=now)
            if a.drop:          # lost on the wire: the alive counter was consumed
                self.dropped += 1
                continue
            if msg is None:
                self.tx_failed += 1
                ok = False
                continue
            if a.delay_s > 0.0:
                self._seq += 1
                self._delayed.append((now + a.delay_s, self._seq, msg))
                self.delayed += 1
                continue
            if bus.send(msg):
                self.sent += 1
            else:
                self.tx_failed += 1
                ok = False
        return R_OK if ok else R_DEGRADED

    def stats(self) -> dict:
        d = super().stats()
        d.update({"dropped": self.dropped, "delayed": self.delayed, "in_delay_line": len(self._delayed),
                  "faults_applied": dict(self.injector.applied), "faults_active": self.injector.active()})
        return d


class PlantDriverRx(RxAdapter):
    """Plant side: drains the setpoints (the drivers' input) and the interlock/heartbeat frames (what the
    PLC would receive) into its table."""

    rx_frames = SETPOINT_FRAMES + PLC_FRAMES

    def _on_configure(self) -> None:
        super()._on_configure()
        t = self.table
        self._sp = tuple((t.index(f"{f}.Current"), t.index(f"{f}.Enable"), f) for f in SETPOINT_FRAMES)

    def setpoint(self, i: int, now: float) -> tuple[float, bool, bool]:
        """(current [A], enable, fresh) of driver i (0 or 1); a stale or never-received setpoint is
        reported with fresh = False."""
        ic, ie, f = self._sp[i]
        t = self.table
        fresh = not t.is_stale(ic, now)
        c = float(t.value[ic])
        e = t.value[ie]
        return (c if c == c else 0.0), bool(e == e and e >= 0.5), fresh

    def interlock(self, now: float) -> dict:
        """Last interlock/status and heartbeat as the PLC sees them (allocates)."""
        t = self.table
        g = lambda k: float(t.value[t.index(k)])
        return {"state": g("CTRL_Interlock.State"), "reason": g("CTRL_Interlock.Reason"),
                "eta": g("CTRL_Interlock.Eta"), "margin": g("CTRL_Interlock.Margin"),
                "interlock_stale": t.frame_stale("CTRL_Interlock", now),
                "service_state": g("CTRL_Heartbeat.ServiceState"), "overruns": g("CTRL_Heartbeat.Overruns"),
                "heartbeat_stale": t.frame_stale("CTRL_Heartbeat", now)}
