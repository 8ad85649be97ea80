"""Frame codec for config/hoist.dbc (or any DBC) with E2E protection and counted rejections.

``FrameCodec.encode(name, values)`` returns a ``can.Message`` whose alive counter and CRC are filled in
(a ``FrameMessage``, io_adapters/can/message.py: python-can's virtual bus copies it for less);
``FrameCodec.decode(msg)`` returns ``(frame_name, values)`` or ``None``. Neither raises: every refused
frame is counted in ``rejects[reason]`` (receive side) or ``tx_rejects[reason]`` (transmit side), and
the last one is described in ``last_reject`` / ``last_tx_reject`` (frame, field, value, allowed).

Payloads are packed and unpacked by per-frame functions generated from the DBC when the codec is built
(io_adapters/can/plans.py; proven identical to cantools' encode/decode by tests/test_codec_plans.py,
tests/test_can_codec_speed_equivalence.py and ``benchmarks/bench_codec.py --prove 100000``); frames the
generator does not cover (multiplexed, float signals) go through cantools' ``Message.encode`` /
``Message.decode``. The E2E CRC byte sits at the byte position the DBC gives the ``CRC`` signal
(validated to be a byte-aligned 8-bit little-endian field when the codec is built), exactly as an E2E
library writes the CRC into the serialised frame. A round-trip test checks that cantools decodes that
byte back as the ``CRC`` signal.

Receive checks, in order (the first failing one is the reason):

  not_a_message, error_frame, remote_frame, fd_frame, extended_id, unknown_id, wrong_dlc, decode_error,
  crc, counter_invalid, counter_repeated, counter_skipped, non_finite, invalid_enum, out_of_range

The CRC is checked before the counter (a corrupted frame never advances the counter state); the
counter is checked before the values, so a sender that transmits an out-of-range value in sequence does
not also produce a counter fault on its next frame. Ranges are the DBC [min|max] widened by half a
resolution step (rounding of a value encoded exactly at a limit). Signals with a value table (VAL_)
must carry one of the listed values.

Not RT-safe to build (parses the DBC); encode/decode allocate small Python objects only.

Per-period cost: both directions run every 2 ms, so everything that depends only on the DBC is worked out
once when the codec is built (the generated functions, their constants, the transmit counters on the
plan); encode and decode are then one lookup, one generated call and the E2E counter check
(benchmarks/bench_period.py measures them per frame). The DBC side (frame specs, cycle times, E2E
layout) is io_adapters/can/dbc.py; its names are re-exported.
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Iterable, Mapping

from array import array

import can

from io_adapters.can import e2e
from io_adapters.can.dbc import (CONTROL_PERIOD, DEFAULT_DBC_PATH, FIXED, FrameSpec, SignalSpec,  # noqa: F401
                                 frame_specs, load_dbc)
from io_adapters.can.message import FrameMessage
from io_adapters.can.plans import RawOverflow, RxPlan, TxPlan

__all__ = ["DEFAULT_DBC_PATH", "load_dbc", "SignalSpec", "FrameSpec", "frame_specs", "FrameCodec",
           "REJECT_REASONS", "TX_REJECT_REASONS", "CONTROL_PERIOD", "FIXED"]

REJECT_REASONS = ("not_a_message", "error_frame", "remote_frame", "fd_frame", "extended_id", "unknown_id",
                  "wrong_dlc", "decode_error", "crc", "counter_invalid", "counter_repeated", "counter_skipped",
                  "non_finite", "invalid_enum", "out_of_range")
TX_REJECT_REASONS = ("unknown_frame", "missing_signal", "non_finite", "invalid_enum", "out_of_range", "bad_counter",
                     "encode_error")

#: the alive counter's successor by counter (e2e.next_counter as a tuple index; 15 is never sent)
_NEXT = tuple(e2e.next_counter(c) for c in range(16))
#: e2e statuses up to this one accept the frame (INITIAL, OK, OK_SOME_LOST: e2e.ACCEPTED)
_OK_SOME_LOST = e2e.OK_SOME_LOST
_E2E_REASON = {e2e.WRONG_CRC: "crc", e2e.INVALID_COUNTER: "counter_invalid", e2e.REPEATED: "counter_repeated",
               e2e.WRONG_SEQUENCE: "counter_skipped"}


class ArrayCounterCheck(e2e.CounterCheck):
    """``e2e.CounterCheck`` whose stored counter ``last`` is one int64 slot of an ``array('q')``: decode and
    the receiver's compiled drain (io_adapters/can/rx_kernel.py, over a numpy view of the same memory),
    which ``bind`` moves it into, read and write the same state. ``check`` is e2e.CounterCheck.check on that
    slot, one read and at most one write of it. RT-safe apart from ``bind``."""

    __slots__ = ("_a", "_i")

    def __init__(self, max_delta: int = 1) -> None:
        self._a = array("q", [-1])
        self._i = 0
        super().__init__(max_delta)

    @property
    def last(self) -> int:
        return self._a[self._i]

    @last.setter
    def last(self, counter: int) -> None:
        self._a[self._i] = counter

    def check(self, counter: int, crc_ok: bool = True) -> int:
        a, i = self._a, self._i
        last = a[i]
        if not crc_ok:
            return e2e.WRONG_CRC
        if not (0 <= counter <= e2e.COUNTER_MAX):
            return e2e.INVALID_COUNTER
        if last < 0:
            a[i] = counter
            return e2e.INITIAL
        delta = (counter - last) % e2e.COUNTER_MODULO
        if delta == 0:
            return e2e.REPEATED
        a[i] = counter
        if delta == 1:
            return e2e.OK
        if delta <= self.max_delta:
            self.lost += delta - 1
            return e2e.OK_SOME_LOST
        return e2e.WRONG_SEQUENCE

    def bind(self, arr, i: int) -> None:
        """Keep the stored counter at ``arr[i]`` (an ``array('q')``) from now on, its present value copied.
        Not RT-safe."""
        arr[i] = self._a[self._i]
        self._a, self._i = arr, i


class FrameCodec:
    """Encode/decode every frame of the DBC; E2E protect on send, check on receipt; never raises.

    One codec per node: it holds the transmit counters of the frames the node sends and the receive
    counter state of the frames it receives.

    * ``rejects``: reason -> count of refused received frames; ``frame_rejects``: frame -> count;
      ``last_reject``: {"reason", "frame", "id", "field", "value", "allowed"} of the latest one.
    * ``tx_rejects`` / ``last_tx_reject``: the same for ``encode``.
    * ``decoded``, ``encoded``, ``rejected``: frame counts; ``e2e_lost``: frames lost in OK_SOME_LOST receptions
      (only with max_delta_counter > 1).
    """

    def __init__(self, db=None, control_rate_hz: float = 500.0, cycle_overrides_ms: Mapping[str, float] | None = None,
                 max_delta_counter: int = 1) -> None:
        if db is None or isinstance(db, (str, Path)):
            db = load_dbc(db)
        self.db = db
        self.control_rate_hz = float(control_rate_hz)
        self.frames: dict[str, FrameSpec] = frame_specs(db, control_rate_hz, cycle_overrides_ms)
        self.by_id: dict[int, FrameSpec] = {}
        for f in self.frames.values():
            if f.extended:
                continue  # extended frames are not part of this bus contract; treated as unknown
            self.by_id[f.frame_id] = f
        self._rx_check = {n: ArrayCounterCheck(max_delta_counter) for n, f in self.frames.items() if f.protected}
        self._tx_plan = {n: TxPlan(f) for n, f in self.frames.items()}
        self._rx_plan = {i: RxPlan(f, self._rx_check.get(f.name)) for i, f in self.by_id.items()}
        self.rejects = {r: 0 for r in REJECT_REASONS}
        self.frame_rejects = {n: 0 for n in self.frames}
        self.tx_rejects = {r: 0 for r in TX_REJECT_REASONS}
        self.last_reject: dict | None = None
        self.last_tx_reject: dict | None = None
        self.decoded = 0
        self.encoded = 0
        self.rejected = 0
        self.max_delta_counter = max_delta_counter

    # ---- introspection -------------------------------------------------------------------------
    def ids(self, names: Iterable[str] | None = None) -> list[int]:
        """Arbitration IDs of the named frames (all frames if None)."""
        names = self.frames if names is None else names
        return [self.frames[n].frame_id for n in names]

    def last_tx_counter(self, name: str) -> int:
        """Counter of the last frame ``name`` encoded (-1 if none yet)."""
        plan = self._tx_plan.get(name)
        return -1 if plan is None or not plan.protected else plan.c_last

    def e2e_lost(self) -> int:
        return sum(c.lost for c in self._rx_check.values())

    def reset_e2e(self, name: str | None = None) -> None:
        """Forget the receive counter state (all frames or one): the next frame is INITIAL."""
        for n, c in self._rx_check.items():
            if name is None or n == name:
                c.reset()

    def stats(self) -> dict:
        """JSON-ready counters (allocates)."""
        return {"decoded": self.decoded, "encoded": self.encoded, "rejected": self.rejected,
                "rejects": {k: v for k, v in self.rejects.items() if v},
                "frame_rejects": {k: v for k, v in self.frame_rejects.items() if v},
                "tx_rejects": {k: v for k, v in self.tx_rejects.items() if v},
                "e2e_lost": self.e2e_lost(), "last_reject": self.last_reject, "last_tx_reject": self.last_tx_reject}

    # ---- encode --------------------------------------------------------------------------------
    def _tx_reject(self, reason, frame, fld, value, allowed):
        self.tx_rejects[reason] += 1
        self.last_tx_reject = {"reason": reason, "frame": frame, "field": fld, "value": value, "allowed": allowed}
        return None

    def encode(self, name: str, values: Mapping[str, float], counter: int | None = None, crc_xor: int = 0,
               timestamp: float = 0.0) -> can.Message | None:
        """Frame ``name`` with the data signals ``values`` (physical units, enums as integers). The alive
        counter is the frame's next one (or ``counter``, which does not advance the sequence; used by the
        fault injector) and the CRC is computed (then XORed with ``crc_xor``, fault injection only).
        Returns None (counted in tx_rejects) for an unknown frame, a missing, non-finite, out-of-range or
        non-enumerated value. Never raises."""
        plan = self._tx_plan.get(name)
        if plan is None:
            return self._tx_reject("unknown_frame", name, None, None, ", ".join(self.frames))
        pack = plan.pack
        if pack is None or counter is not None:
            return self._encode_other(plan, name, values, counter, crc_xor, timestamp)
        c = plan.c_next
        try:
            data, bad = pack(values, c, crc_xor)
        except RawOverflow as exc:
            plan.c_next = _NEXT[c]          # taken before the packing failed, as on the cantools path
            return self._tx_reject("encode_error", name, None, repr(exc)[:200], "")
        except Exception as exc:  # a Mapping that raises, a value whose comparison raises, ...: counted
            return self._tx_reject("encode_error", name, None, repr(exc)[:200], "")
        if bad is not None:
            return self._tx_reject(bad[0], name, bad[1], bad[2], bad[3])
        if plan.protected:
            plan.c_last = c
            plan.c_next = _NEXT[c]
        self.encoded += 1
        return FrameMessage.data_frame(plan.frame_id, plan.extended, data, plan.length, timestamp)

    def _encode_other(self, plan, name, values, counter, crc_xor, timestamp):
        """encode with an explicit counter (fault injection), which does not advance the sequence; and of
        frames without generated functions."""
        pack = plan.pack
        if pack is None:
            return self._encode_cantools(plan, name, values, counter, crc_xor, timestamp)
        try:
            if plan.protected and not (isinstance(counter, int) and 0 <= counter <= 15):
                # the values are checked first (their reason wins), as on the cantools path
                _, bad = pack(values, 0, 0)
                if bad is not None:
                    return self._tx_reject(bad[0], name, bad[1], bad[2], bad[3])
                return self._tx_reject("bad_counter", name, "Counter", counter, "[0, 15]")
            data, bad = pack(values, counter if plan.protected else 0, crc_xor)
        except Exception as exc:
            return self._tx_reject("encode_error", name, None, repr(exc)[:200], "")
        if bad is not None:
            return self._tx_reject(bad[0], name, bad[1], bad[2], bad[3])
        if plan.protected:
            plan.c_last = counter
        self.encoded += 1
        return FrameMessage.data_frame(plan.frame_id, plan.extended, data, plan.length, timestamp)

    def _encode_cantools(self, plan, name, values, counter, crc_xor, timestamp):
        """encode for frames without generated functions (multiplexed, float signals): cantools' encode."""
        spec = plan.spec
        try:
            vals = plan.vals
            for sname, choices, lo, hi, s in plan.checks:
                if sname not in values:
                    return self._tx_reject("missing_signal", name, sname, None, s.allowed)
                v = values[sname]
                if isinstance(v, bool):
                    v = int(v)
                if not isinstance(v, (int, float)) or not math.isfinite(v):
                    return self._tx_reject("non_finite", name, sname, v, s.allowed)
                if choices is not None:
                    if v != int(v) or int(v) not in choices:
                        return self._tx_reject("invalid_enum", name, sname, v, s.allowed)
                    v = int(v)
                elif not (lo <= v <= hi):
                    return self._tx_reject("out_of_range", name, sname, v, s.allowed)
                vals[sname] = v
            if spec.protected:
                if counter is None:
                    c = plan.c_next
                    plan.c_next = _NEXT[c]
                else:
                    if not (isinstance(counter, int) and 0 <= counter <= 15):
                        return self._tx_reject("bad_counter", name, "Counter", counter, "[0, 15]")
                    c = counter
                vals["CRC"] = 0
                vals["Counter"] = c
            raw = spec.message.encode(vals, scaling=True, padding=False, strict=False)
            data = bytearray(raw)
            if spec.protected:
                data[spec.crc_index] = (e2e.e2e_crc(spec.data_id, raw, spec.crc_index) ^ crc_xor) & 0xFF
                plan.c_last = c
        except Exception as exc:  # cantools EncodeError, ValueError, ... : counted, never raised
            return self._tx_reject("encode_error", name, None, repr(exc)[:200], "")
        self.encoded += 1
        return FrameMessage(arbitration_id=spec.frame_id, is_extended_id=spec.extended, data=data, dlc=spec.dlc,
                           timestamp=timestamp, check=False)

    # ---- decode --------------------------------------------------------------------------------
    def _reject(self, reason, frame, fid, fld, value, allowed):
        self.rejects[reason] += 1
        self.rejected += 1
        if frame in self.frame_rejects:
            self.frame_rejects[frame] += 1
        self.last_reject = {"reason": reason, "frame": frame, "id": fid, "field": fld, "value": value,
                            "allowed": allowed}
        return None

    def decode(self, msg) -> tuple[str, dict] | None:
        """(frame name, data-signal values) of an accepted frame, else None with a counted reason.
        Values are physical (DBC scaling), enums and status bits as integers. Never raises. RT-safe."""
        # the checks in the body of the try (a try costs nothing until it catches): a wrapper function
        # around them would be one more Python call per frame
        try:
            if not isinstance(msg, can.Message) or not isinstance(msg.arbitration_id, int):
                return self._reject("not_a_message", None, None, None, type(msg).__name__, "can.Message")
            fid = msg.arbitration_id
            if msg.is_error_frame:
                return self._reject("error_frame", None, fid, "is_error_frame", True, "data frame")
            if msg.is_remote_frame:
                return self._reject("remote_frame", None, fid, "is_remote_frame", True, "data frame")
            if msg.is_fd:
                return self._reject("fd_frame", None, fid, "is_fd", True, "classical CAN")
            if msg.is_extended_id:
                return self._reject("extended_id", None, fid, "ID", f"0x{fid:08X}", "11-bit IDs")
            plan = self._rx_plan.get(fid)
            if plan is None:
                return self._reject("unknown_id", None, fid, "ID", f"0x{fid:03X}",
                                    ", ".join(f"0x{i:03X}" for i in sorted(self.by_id)))
            data = msg.data
            name = plan.name
            dlc = plan.dlc
            if data is None or len(data) != dlc or msg.dlc != dlc:
                n = 0 if data is None else len(data)
                got_dlc = msg.dlc if msg.dlc == n else f"{msg.dlc} ({n} bytes)"
                return self._reject("wrong_dlc", name, fid, "DLC", got_dlc, str(dlc))
            unpack = plan.unpack
            if unpack is None:
                return self._decode_cantools(plan, msg, fid, bytes(data))
            got, expect, ctr, vals, bad = unpack(data)
            chk = plan.chk
            if chk is not None:
                a, i = chk._a, chk._i
                last = a[i]
                if got == expect and last >= 0 and ctr == _NEXT[last]:
                    a[i] = ctr      # the successor of the stored counter: e2e status OK, without the call
                else:
                    status = chk.check(ctr, got == expect)
                    if status > _OK_SOME_LOST:
                        reason = _E2E_REASON[status]
                        if reason == "crc":
                            return self._reject(reason, name, fid, "CRC", got, f"0x{expect:02X} (computed)")
                        return self._reject(reason, name, fid, "Counter", ctr, self._want(last))
            if bad is not None:
                return self._reject(bad[0], name, fid, bad[1], bad[2], bad[3])
            self.decoded += 1
            return name, vals
        except Exception as exc:  # defensive: nothing escapes into the loop
            return self._reject("decode_error", None, None, None, repr(exc)[:200], "")

    def _want(self, last: int) -> str:
        want = "any (first frame)" if last < 0 else str(e2e.next_counter(last))
        if self.max_delta_counter > 1 and last >= 0:
            want += f" .. +{self.max_delta_counter} (mod 15)"
        return want

    def _decode_cantools(self, plan, msg, fid, data):
        """decode for frames without generated functions (multiplexed, float signals): cantools' decode."""
        spec = plan.spec
        name = plan.name
        try:
            raw = spec.message.decode(data, decode_choices=False, scaling=True, allow_truncated=False)
        except Exception as exc:
            return self._reject("decode_error", name, fid, None, repr(exc)[:200], "")
        chk = plan.chk
        if chk is not None:
            expect = e2e.e2e_crc(plan.data_id, data, plan.crc_index)
            got = raw["CRC"]
            ctr = raw["Counter"]
            last = chk.last
            status = chk.check(ctr, got == expect)
            if status not in e2e.ACCEPTED:
                reason = _E2E_REASON[status]
                if reason == "crc":
                    return self._reject(reason, name, fid, "CRC", got, f"0x{expect:02X} (computed)")
                return self._reject(reason, name, fid, "Counter", ctr, self._want(last))
        isfinite = math.isfinite
        for sname, choices, lo, hi, s in plan.checks:
            v = raw[sname]
            if not isfinite(v):
                return self._reject("non_finite", name, fid, sname, v, s.allowed)
            if choices is not None:
                if v not in choices:
                    return self._reject("invalid_enum", name, fid, sname, v, s.allowed)
            elif v < lo or v > hi:
                return self._reject("out_of_range", name, fid, sname, v, s.allowed)
        if chk is not None:
            # cantools' fresh dict holds exactly the frame's signals: without the E2E fields it is the
            # data-signal dict, in DBC order
            del raw["CRC"], raw["Counter"]
        self.decoded += 1
        return name, raw
