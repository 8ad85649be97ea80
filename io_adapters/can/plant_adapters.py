"""The CAN-attached plant's adapters, mirrors of the service's (used by plant_sim.hil.can_node.CanPlantNode
and HIL benches): ``PlantSensorTx`` sends what the controller receives, through a ``FaultInjector``;
``PlantDriverRx`` drains what the controller sends. Lifecycle, timing and RT notes:
io_adapters/can/adapter_base.py.
"""
from __future__ import annotations

import can

from io_adapters.can.adapter_base import (PLC_FRAMES, SENSOR_FRAMES, SETPOINT_FRAMES, R_DEGRADED, R_OK, Result,
                                          RxAdapter, TxAdapter)
from io_adapters.can.bus import CanBus
from io_adapters.can.codec import FrameCodec
from io_adapters.can.faults import FaultInjector
from io_adapters.states import InterlockState, ServiceState

__all__ = ["PlantSensorTx", "PlantDriverRx"]

_WARN = int(InterlockState.WARN)
_ACTIVE = int(ServiceState.ACTIVE)


class PlantSensorTx(TxAdapter):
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
        if inj._remote:
            for cid in inj.pending_remote_frames():
                bus.send(can.Message(arbitration_id=cid, is_remote_frame=True, is_extended_id=False, dlc=5,
                                     timestamp=now, check=False))
        k = self._k
        self._k = k + 1
        codec = self.codec
        for frame in self.tx_frames:
            if k % self._every[frame]:
                continue
            # the injector writes into the values only to freeze a signal or replay a recording: without such
            # a rule the frame's own dict is encoded as it is (neither apply nor encode modifies it)
            v = dict(self.values[frame]) if inj._freeze or inj._replay else self.values[frame]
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
    PLC would receive) into its table.

    Each accepted CTRL_Heartbeat is judged on its content as it arrives: ``hb_disagree`` counts heartbeats
    whose State/Reason differ from those of the CTRL_Interlock frame accepted before it (the controller
    sends that frame right before every heartbeat, so a genuine heartbeat always agrees with it),
    ``hb_bad_state`` those whose State is not OK/WARN or whose ServiceState is not ACTIVE (a healthy
    controller withdraws its heartbeat instead); ``hb_ok``: the latest accepted heartbeat passed both. The PLC's verdict: plant_sim/hil/plc_watch.py."""

    rx_frames = SETPOINT_FRAMES + PLC_FRAMES

    def _on_configure(self) -> None:
        super()._on_configure()
        t = self.table
        self._sp = tuple((t.index(f"{f}.Current"), t.index(f"{f}.Enable"), f) for f in SETPOINT_FRAMES)
        self._il_idx = (t.index("CTRL_Interlock.State"), t.index("CTRL_Interlock.Reason"))
        self.hb_accepted = self.hb_disagree = self.hb_bad_state = 0
        self.hb_ok = False   # the latest accepted heartbeat passed both content checks

    def _read(self, now: float) -> Result:
        # RxAdapter._read with the heartbeat's content check at its arrival, against the interlock frame
        # accepted before it in this drain or an earlier one
        bus, codec, table = self.bus, self.codec, self.table
        rej0, err0, rxe0 = codec.rejected, bus.error_frames, bus.rx_errors
        value = table.value
        i_st, i_rs = self._il_idx
        n = 0
        limit = self.max_frames
        while n < limit:
            msg = bus.poll()
            if msg is None:
                break
            n += 1
            r = codec.decode(msg)
            if r is None:
                continue
            name, v = r
            if name == "CTRL_Heartbeat":
                self.hb_accepted += 1
                st = v["State"]
                ok = True
                if st != value[i_st] or v["Reason"] != value[i_rs]:
                    self.hb_disagree += 1
                    ok = False
                if st > _WARN or v["ServiceState"] != _ACTIVE:
                    self.hb_bad_state += 1
                    ok = False
                self.hb_ok = ok
            if not table.update(name, v, now, msg.timestamp):
                self.unexpected += 1
        return self._drained(n, limit, rej0, err0, rxe0)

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
                "heartbeat_state": g("CTRL_Heartbeat.State"), "heartbeat_reason": g("CTRL_Heartbeat.Reason"),
                "heartbeat_stale": t.frame_stale("CTRL_Heartbeat", now)}

    def stats(self) -> dict:
        d = super().stats()
        d.update({"heartbeats": self.hb_accepted, "heartbeat_disagree": self.hb_disagree,
                  "heartbeat_bad_state": self.hb_bad_state})
        return d
