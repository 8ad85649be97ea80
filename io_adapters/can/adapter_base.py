"""CAN adapters in the manner of python-can's BusABC: one small interface, configure / activate /
read / write / deactivate, each returning a ``Result``. The node-specific adapters build on these:
io_adapters/can/controller_adapters.py (the service's side) and io_adapters/can/plant_adapters.py (the
CAN-attached plant's mirrors).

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
from io_adapters.can.message import FrameMessage
from io_adapters.can.rx_kernel import NO_KIND, RxArena, drain_kernel
from io_adapters.can.table import SignalTable
from io_adapters.states import AdapterState, BusState

__all__ = ["Code", "Result", "CanAdapter", "RxAdapter", "TxAdapter", "SENSOR_FRAMES", "SETPOINT_FRAMES",
           "PLC_FRAMES"]

#: the message classes the receiver's fast path takes (python-can's and the codec's); others go through decode
_MESSAGE_TYPES = (can.Message, FrameMessage)
# bound once: an enum member read through its class costs several times a module global
_ACTIVE = AdapterState.ACTIVE
_BUS_OFF = BusState.BUS_OFF

SENSOR_FRAMES = ("LC1_Tension", "LC2_Tension", "SUSP1_Displacement", "SUSP2_Displacement", "HOIST_Encoder",
                 "HOIST_Trip", "MRD1_Status", "MRD2_Status")
SETPOINT_FRAMES = ("MRD1_Setpoint", "MRD2_Setpoint")
PLC_FRAMES = ("CTRL_Interlock", "CTRL_Heartbeat", "CTRL_Advisory")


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


def _bus_time(t) -> float:
    """A frame's bus time as the table keeps it: a float (NaN when it is not a number). RT-safe."""
    if t.__class__ is float:
        return t
    try:
        return float(t)
    except (TypeError, ValueError):
        return math.nan


class CanAdapter:
    """Base adapter: lifecycle unconfigured -> (configure) -> inactive -> (activate) -> active ->
    (deactivate) -> inactive. Subclasses set ``rx_frames``/``tx_frames`` and override ``_read``/``_write``
    and the ``_on_*`` hooks."""

    rx_frames: tuple = ()
    tx_frames: tuple = ()

    def __init__(self, bus: CanBus, codec: FrameCodec) -> None:
        self.bus = bus
        self.codec = codec
        self.state = AdapterState.UNCONFIGURED
        self.reads = 0
        self.writes = 0

    # ---- lifecycle -------------------------------------------------------------------------------
    def configure(self) -> Result:
        if self.state not in (AdapterState.UNCONFIGURED, AdapterState.INACTIVE):
            return Result(Code.ERROR, f"configure from state {self.state}")
        missing = [f for f in self.rx_frames + self.tx_frames if f not in self.codec.frames]
        if missing:
            return Result(Code.ERROR, f"frames not in the DBC: {', '.join(missing)}")
        try:
            self._on_configure()
        except Exception as exc:
            return Result(Code.ERROR, f"configure failed: {exc}")
        self.state = AdapterState.INACTIVE
        return R_OK

    def activate(self) -> Result:
        return self._switch("activate", AdapterState.INACTIVE, AdapterState.ACTIVE, self._on_activate)

    def deactivate(self) -> Result:
        return self._switch("deactivate", AdapterState.ACTIVE, AdapterState.INACTIVE, self._on_deactivate)

    def _switch(self, name: str, from_state: AdapterState, to_state: AdapterState, hook) -> Result:
        """``from_state`` -> ``to_state`` through ``hook()``; an ERROR result from any other state."""
        if self.state is not from_state:
            return Result(Code.ERROR, f"{name} from state {self.state}")
        hook()
        self.state = to_state
        return R_OK

    def _on_configure(self) -> None:
        pass

    def _on_activate(self) -> None:
        pass

    def _on_deactivate(self) -> None:
        pass

    # ---- RT path ---------------------------------------------------------------------------------
    def read(self, now: float | None = None) -> Result:
        if self.state is not _ACTIVE:
            return R_NOT_ACTIVE
        self.reads += 1
        return self._read(time.monotonic() if now is None else now)

    def write(self, now: float | None = None) -> Result:
        if self.state is not _ACTIVE:
            return R_NOT_ACTIVE
        self.writes += 1
        return self._write(time.monotonic() if now is None else now)

    def _read(self, now: float) -> Result:
        return R_OK

    def _write(self, now: float) -> Result:
        return R_OK

    def stats(self) -> dict:
        return {"state": self.state.value, "reads": self.reads, "writes": self.writes}


class RxAdapter(CanAdapter):
    """Drains the bus into a SignalTable of ``rx_frames`` (latest value + receive time per signal).

    The drain stages each polled frame (payload, kind, bus time) and hands them to one compiled call
    (io_adapters/can/rx_kernel.py ``drain_kernel``), which decodes and stores the in-sequence frames in
    order and stops at the first it does not take; that frame goes through ``FrameCodec.decode`` and
    ``SignalTable.update`` (its checks in their order, the reject counted) and the call resumes after it.
    A bus time that is not a float is stored as NaN."""

    def __init__(self, bus: CanBus, codec: FrameCodec, stale_cycles: float = 3.0,
                 stale_overrides_s: dict | None = None, max_frames: int = 256, reset_e2e_on_activate: bool = True,
                 min_timeout_s: float = 0.0) -> None:
        super().__init__(bus, codec)
        self.stale_cycles = stale_cycles
        self.stale_overrides_s = stale_overrides_s
        self.min_timeout_s = min_timeout_s
        self.max_frames = max_frames
        self.reset_e2e_on_activate = reset_e2e_on_activate
        self.table: SignalTable | None = None
        self.arena: RxArena | None = None
        self.drained = self.last_drained = self.drain_limit_hits = self.unexpected = 0   # see stats()

    def _on_configure(self) -> None:
        self.table = SignalTable(self.codec.frames, self.rx_frames, self.stale_cycles, self.stale_overrides_s,
                                 self.min_timeout_s)
        self.bus.set_acceptance(self.codec.ids(self.rx_frames))
        fresh, status, received = self._fill_spec(self.table)
        a = self.arena = RxArena(self.codec, self.table, self.max_frames, fresh, status, received)
        self._msgs = [None] * self.max_frames     # the staged frames, for decode when the kernel stops at one
        # bound once: the drain's per-frame work touches locals only
        self._run = (a.I, a.F, a.B, a.stage, a._f, a.kind_of, a.pay, a.sk, a.ts)

    def _fill_spec(self, table: SignalTable) -> tuple[tuple, tuple, tuple]:
        """The fill kernel's descriptors (RxArena fresh, status, received): none for a plain receiver."""
        return (), (), ()

    def _on_activate(self) -> None:
        if self.reset_e2e_on_activate:
            for f in self.rx_frames:
                self.codec.reset_e2e(f)

    def _read(self, now: float) -> Result:
        bus = self.bus
        codec = self.codec
        rej0, err0, rxe0 = codec.rejected, bus.error_frames, bus.rx_errors
        n = self._stage()
        if n:
            now = now if now.__class__ is float else float(now)
            a = self._run
            self._take(drain_kernel(a[0], a[1], a[2], 0, n, now), n, now)
        return self._drained(n, self.max_frames, rej0, err0, rxe0)

    def _stage(self) -> int:
        """Poll up to ``max_frames`` frames into the arena's staging (payload, kind, bus time) and ``_msgs``;
        returns how many. ``CanBus.poll`` written out: its common case (an accepted data frame or an empty
        queue) here, every other frame through the bus's own ``_poll_from``, so each frame this returns is
        an accepted data frame, never an error or remote frame (and not extended while an acceptance filter
        is set). RT-safe."""
        bus = self.bus
        recv = bus._recv
        accept = bus._accept
        unfiltered = getattr(bus.bus, "_filters", None) is None   # a test double: its recv filters
        _, _, _, stage, fts, kind_of, pay, sk, ts = self._run
        msgs = self._msgs
        n = rx = 0
        limit = self.max_frames
        while n < limit:
            try:
                msg, filtered = recv(0.0)
            except Exception as exc:  # CanOperationError (closed bus, socket error), ...: counted by the bus
                bus._rx_failed(exc)
                break
            if msg is None:
                break
            fid = msg.arbitration_id
            if ((filtered or unfiltered) and not msg.is_error_frame and not msg.is_remote_frame
                    and (accept is None or (not msg.is_extended_id and fid in accept))):
                rx += 1
            else:
                msg = bus._poll_from(msg, filtered)
                if msg is None:
                    break
                fid = msg.arbitration_id
            e = kind_of.get(fid)
            # a classical 11-bit data frame of the DBC length: staged for the kernel; anything else is a
            # frame the kernel stops at (decode then takes it, its checks in their order)
            if (e is not None and fid.__class__ is int and msg.__class__ in _MESSAGE_TYPES
                    and (accept is not None or not msg.is_extended_id) and not msg.is_fd
                    and msg.dlc == e[1] and (data := msg.data).__class__ is bytearray and len(data) == e[1]):
                o = pay + 8 * n
                stage[o:o + e[1]] = data
                stage[sk + n] = e[0]
                t = msg.timestamp
                fts[ts + n] = t if t.__class__ is float else _bus_time(t)
            else:
                stage[sk + n] = NO_KIND
            msgs[n] = msg
            n += 1
        bus.rx_frames += rx
        return n

    def _take(self, j: int, n: int, now: float) -> None:
        """After the kernel took the staged frames before ``j`` (of ``n``): the frame at j through decode and
        SignalTable.update (its checks, counted), the kernel resumed after it, and so on; ``decoded``
        counts the frames the kernel took. RT-safe."""
        codec = self.codec
        I, F, B = self._run[:3]
        msgs = self._msgs
        ok = j
        while j < n:
            msg = msgs[j]
            r = codec.decode(msg)
            if r is not None and not self.table.update(r[0], r[1], now, _bus_time(msg.timestamp)):
                self.unexpected += 1
            j += 1
            if j < n:
                k = drain_kernel(I, F, B, j, n, now)
                ok += k - j
                j = k
        codec.decoded += ok

    def _drained(self, n: int, limit: int, rej0: int, err0: int, rxe0: int) -> Result:
        """The result of a drain of n frames (limit: the most one drain takes; rej0, err0, rxe0: the codec's
        rejections, the bus's error frames and receive errors before it) and its counters. RT-safe."""
        bus = self.bus
        self.last_drained = n
        self.drained += n
        if n >= limit:
            self.drain_limit_hits += 1
        if bus.rx_errors != rxe0:
            return R_RX_ERROR
        if bus.bus_state == _BUS_OFF:
            return R_BUS_OFF
        if self.codec.rejected != rej0 or bus.error_frames != err0 or n >= limit:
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


class TxAdapter(CanAdapter):
    """Sends ``tx_frames``: ``_send`` encodes and sends one frame, failures counted in ``tx_failed``."""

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
        msg = self.codec.encode(frame, values, None, 0, now)   # positional: no keyword parsing per frame
        if msg is None or not self.bus.send(msg):
            self.tx_failed += 1
            return False
        self.sent += 1
        return True

    def stats(self) -> dict:
        d = super().stats()
        d.update({"sent": self.sent, "tx_failed": self.tx_failed})
        return d


