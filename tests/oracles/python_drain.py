"""Oracle: the receiver's drain and the sensor adapter's fill as plain Python, the implementation
io_adapters/can/rx_kernel.py compiled (``drain_kernel``, ``fill_kernel``): per in-sequence frame one
generated decode-and-store function (``store_into``: the payload read, the value checks, the E2E CRC and
alive counter, the values written into the table), anything it refuses through ``FrameCodec.decode`` +
``SignalTable.update``; the fill's fresh/gap bits, staleness and device status bits frame by frame.
tests/test_rx_kernel.py holds the compiled path to it frame by frame and fill by fill."""
from __future__ import annotations

import math

import can

from io_adapters.can import e2e
from io_adapters.can.adapter_base import RxAdapter
from io_adapters.can.message import FrameMessage
from io_adapters.can.plans import _compile

_MESSAGE_TYPES = (can.Message, FrameMessage)


def store_into(plan, slots):
    """``into(d, V, chk) -> bool`` of an RxPlan (None for the cantools fallback): decode the payload as
    ``unpack`` does and, only when every value check passes, the CRC is right and the alive counter is the
    successor of ``chk.last``, advance ``chk.last`` and store the data signals at ``V[slots[i]]``; else
    change nothing and return False."""
    if plan._parts is None:
        return None
    head, conds, e2e_src, values, env = plan._parts
    lines = ["def into(d, V, chk):"] + head
    if conds:
        lines.append(f"    if {' or '.join(f'({c})' for c in conds)}: return False")
    if e2e_src is not None:
        got, expect, ctr = e2e_src
        lines += [f"    if {got} != {expect}: return False",
                  f"    c = {ctr}",
                  "    last = chk.last",
                  "    if last < 0 or c != NX[last]: return False",
                  "    chk.last = c"]
    for i, v in zip(slots, values):
        lines.append(f"    V[{int(i)}] = {v}")
    lines.append("    return True")
    env = dict(env, NX=tuple(e2e.next_counter(c) for c in range(16)))
    return _compile("into", "\n".join(lines) + "\n", env)


class PythonDrainRx(RxAdapter):
    """RxAdapter whose drain is the Python one: ``store_into`` per in-sequence frame, decode for the rest."""

    def _on_configure(self) -> None:
        super()._on_configure()
        t = self.table
        self._fast = {}
        for name, slots in t.signal_slots().items():
            spec = self.codec.frames[name]
            plan = self.codec._rx_plan.get(spec.frame_id) if not spec.extended else None
            if plan is None or plan.name != name:
                continue
            into = store_into(plan, tuple(slots))
            if into is not None:
                self._fast[spec.frame_id] = (into, plan.chk, plan.dlc, t.frames.index(name))

    def _read(self, now: float):
        bus, codec, table = self.bus, self.codec, self.table
        rej0, err0, rxe0 = codec.rejected, bus.error_frames, bus.rx_errors
        fast = self._fast
        V = table.value
        f_rx, f_bus, f_cnt = table.frame_rx, table.frame_bus, table.frame_counts
        n = ok = 0
        limit = self.max_frames
        while n < limit:
            msg = bus.poll()
            if msg is None:
                break
            n += 1
            fid = msg.arbitration_id
            e = fast.get(fid)
            if (e is not None and fid.__class__ is int and msg.__class__ in _MESSAGE_TYPES and not msg.is_extended_id
                    and not msg.is_remote_frame and not msg.is_error_frame and not msg.is_fd
                    and msg.dlc == e[2] and (data := msg.data) is not None and len(data) == e[2]
                    and e[0](data, V, e[1])):
                fi = e[3]
                f_rx[fi] = now
                f_bus[fi] = msg.timestamp
                f_cnt[fi] += 1
                ok += 1
                continue
            r = codec.decode(msg)
            if r is not None and not table.update(r[0], r[1], now, msg.timestamp):
                self.unexpected += 1
        codec.decoded += ok
        return self._drained(n, limit, rej0, err0, rxe0)


class PythonFill:
    """The fill's derived bits as plain Python: ``fresh`` ((bit, table frame, longest gap [s]), ...),
    ``status`` ((table index, mask, flag), ...), ``received`` (table indices) as the sensor adapter gives
    them to the kernel."""

    def __init__(self, table, fresh, status, received) -> None:
        self.table = table
        self.received = tuple(received)
        self.fresh = tuple(fresh)
        self.status = tuple(status)
        self.seen = [-1] * len(self.fresh)
        self.t_seen = [math.nan] * len(self.fresh)

    def bits(self, now: float) -> tuple[int, int, int, bool]:
        """(flags, fresh, gap, every ``received`` signal holds a value) at ``now``, the fresh state advanced."""
        t = self.table
        cnt = t.frame_counts
        fresh = gap = 0
        for b, (bit, fi, max_gap) in enumerate(self.fresh):
            c = int(cnt[fi])
            if c != self.seen[b]:
                self.seen[b] = c
                fresh |= bit
                if now - self.t_seen[b] > max_gap:
                    gap |= bit
                self.t_seen[b] = now
        flags = 1 if t.any_stale(now) else 0
        val = t.value.tolist()
        for idx, mask, flag in self.status:
            v = val[idx]
            if v == v and int(v) & mask:
                flags |= flag
        return flags, fresh, gap, all(val[i] == val[i] for i in self.received)
