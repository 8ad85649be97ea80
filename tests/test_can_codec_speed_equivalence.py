"""The fast FrameCodec paths (precomputed per-frame plans, cantools' compiled codecs called directly, the
sliced CRC loop) against a straightforward reference built on cantools Message.encode / Message.decode
and a bitwise CRC-8: the same frames, values, reject reasons, counters and reject details, over many
seeded random valid and invalid inputs (deterministic)."""
import math
import random

import can
import cantools
import numpy as np
import pytest

from io_adapters.can import FrameCodec, load_dbc
from io_adapters.can import e2e
from io_adapters.can.codec import REJECT_REASONS, TX_REJECT_REASONS

DB = load_dbc()

# a second database for the paths hoist.dbc does not take: big-endian and float signals, a signed
# scaled 8-bit signal, an unprotected frame, a multiplexed frame (Message.encode/decode fallback)
EXTRA_DBC = """VERSION ""
NS_ :
BS_:
BU_: A
BO_ 300 MIXED: 8 A
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" A
 SG_ Counter : 8|4@1+ (1,0) [0|14] "" A
 SG_ Mode : 12|4@1+ (1,0) [0|3] "" A
 SG_ Temp : 23|8@0- (0.5,-10) [-60|50] "C" A
 SG_ Value : 32|32@1- (1,0) [-1000|1000] "m" A
BO_ 301 PLAIN: 3 A
 SG_ Level : 0|12@1+ (0.25,0) [0|1000] "" A
 SG_ Flag : 12|1@1+ (1,0) [0|1] "" A
 SG_ Small : 16|8@1- (1,0) [-100|100] "" A
BO_ 302 MUXED: 4 A
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" A
 SG_ Counter : 8|4@1+ (1,0) [0|14] "" A
 SG_ Sel M : 12|4@1+ (1,0) [0|1] "" A
 SG_ Lo m0 : 16|16@1+ (0.01,0) [0|600] "" A
 SG_ Hi m1 : 16|16@1+ (0.1,0) [0|6000] "" A
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_ BO_  "E2EProfile" ENUM  "None","P01";
BA_DEF_ BO_  "E2EDataID" INT 0 65535;
BA_DEF_DEF_  "GenMsgCycleTime" 0;
BA_DEF_DEF_  "E2EProfile" "None";
BA_DEF_DEF_  "E2EDataID" 0;
BA_ "GenMsgCycleTime" BO_ 300 10;
BA_ "GenMsgCycleTime" BO_ 301 20;
BA_ "GenMsgCycleTime" BO_ 302 10;
BA_ "E2EProfile" BO_ 300 1;
BA_ "E2EDataID" BO_ 300 4660;
BA_ "E2EProfile" BO_ 302 1;
BA_ "E2EDataID" BO_ 302 4661;
VAL_ 300 Mode 0 "a" 1 "b" 2 "c" 3 "d" ;
SIG_VALTYPE_ 300 Value : 1;
"""


def crc8_bitwise(data_id, data, crc_index):
    """Profile-1 CRC written out bit by bit (independent of e2e's table)."""
    crc = 0
    for b in [data_id & 0xFF, (data_id >> 8) & 0xFF] + [b for i, b in enumerate(data) if i != crc_index]:
        crc ^= b
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc


class RefCodec:
    """The codec as a plain loop over cantools Message.encode / Message.decode (the reference)."""

    def __init__(self, db):
        self.frames = FrameCodec(db).frames        # FrameSpecs only (the DBC contract)
        self.by_id = {f.frame_id: f for f in self.frames.values() if not f.extended}
        self.chk = {n: e2e.CounterCheck(1) for n, f in self.frames.items() if f.protected}
        self.tx_next = {n: 0 for n, f in self.frames.items() if f.protected}
        self.tx_last = {n: -1 for n, f in self.frames.items() if f.protected}
        self.rejects = {r: 0 for r in REJECT_REASONS}
        self.frame_rejects = {n: 0 for n in self.frames}
        self.tx_rejects = {r: 0 for r in TX_REJECT_REASONS}
        self.last_reject = self.last_tx_reject = None
        self.decoded = self.encoded = self.rejected = 0

    def _txr(self, reason, frame, fld, value, allowed):
        self.tx_rejects[reason] += 1
        self.last_tx_reject = {"reason": reason, "frame": frame, "field": fld, "value": value, "allowed": allowed}

    def encode(self, name, values, counter=None, crc_xor=0, timestamp=0.0):
        spec = self.frames.get(name)
        if spec is None:
            return self._txr("unknown_frame", name, None, None, ", ".join(self.frames))
        try:
            vals = {}
            for s in spec.signals:
                if s.name not in values:
                    return self._txr("missing_signal", name, s.name, None, s.allowed)
                v = values[s.name]
                v = int(v) if isinstance(v, bool) else v
                if not isinstance(v, (int, float)) or not math.isfinite(v):
                    return self._txr("non_finite", name, s.name, v, s.allowed)
                if s.choices is not None:
                    if v != int(v) or int(v) not in s.choices:
                        return self._txr("invalid_enum", name, s.name, v, s.allowed)
                    v = int(v)
                elif not (s.minimum <= v <= s.maximum):
                    return self._txr("out_of_range", name, s.name, v, s.allowed)
                vals[s.name] = v
            if spec.protected:
                if counter is None:
                    c = self.tx_next[name]
                    self.tx_next[name] = e2e.next_counter(c)
                elif not (isinstance(counter, int) and 0 <= counter <= 15):
                    return self._txr("bad_counter", name, "Counter", counter, "[0, 15]")
                else:
                    c = counter
                vals["CRC"], vals["Counter"] = 0, c
            data = bytearray(spec.message.encode(vals, scaling=True, padding=False, strict=False))
            if spec.protected:
                data[spec.crc_index] = (crc8_bitwise(spec.data_id, data, spec.crc_index) ^ crc_xor) & 0xFF
                self.tx_last[name] = c
        except Exception as exc:
            return self._txr("encode_error", name, None, repr(exc)[:200], "")
        self.encoded += 1
        return can.Message(arbitration_id=spec.frame_id, is_extended_id=spec.extended, data=data, dlc=spec.dlc,
                           timestamp=timestamp, check=False)

    def _rej(self, reason, frame, fid, fld, value, allowed):
        self.rejects[reason] += 1
        self.rejected += 1
        if frame in self.frame_rejects:
            self.frame_rejects[frame] += 1
        self.last_reject = {"reason": reason, "frame": frame, "id": fid, "field": fld, "value": value,
                            "allowed": allowed}

    def decode(self, msg):
        try:
            return self._decode(msg)
        except Exception as exc:
            return self._rej("decode_error", None, None, None, repr(exc)[:200], "")

    def _decode(self, msg):
        if not isinstance(msg, can.Message) or not isinstance(msg.arbitration_id, int):
            return self._rej("not_a_message", None, None, None, type(msg).__name__, "can.Message")
        fid = msg.arbitration_id
        for attr, reason, allowed in (("is_error_frame", "error_frame", "data frame"),
                                      ("is_remote_frame", "remote_frame", "data frame"),
                                      ("is_fd", "fd_frame", "classical CAN")):
            if getattr(msg, attr):
                return self._rej(reason, None, fid, attr, True, allowed)
        if msg.is_extended_id:
            return self._rej("extended_id", None, fid, "ID", f"0x{fid:08X}", "11-bit IDs")
        spec = self.by_id.get(fid)
        if spec is None:
            return self._rej("unknown_id", None, fid, "ID", f"0x{fid:03X}",
                             ", ".join(f"0x{i:03X}" for i in sorted(self.by_id)))
        data, name = msg.data, spec.name
        if data is None or len(data) != spec.dlc or msg.dlc != spec.dlc:
            n = 0 if data is None else len(data)
            return self._rej("wrong_dlc", name, fid, "DLC", msg.dlc if msg.dlc == n else f"{msg.dlc} ({n} bytes)",
                             str(spec.dlc))
        data = bytes(data)
        try:
            raw = spec.message.decode(data, decode_choices=False, scaling=True, allow_truncated=False)
        except Exception as exc:
            return self._rej("decode_error", name, fid, None, repr(exc)[:200], "")
        if spec.protected:
            expect = crc8_bitwise(spec.data_id, data, spec.crc_index)
            chk = self.chk[name]
            last = chk.last
            status = chk.check(raw["Counter"], raw["CRC"] == expect)
            if status not in e2e.ACCEPTED:
                reason = e2e.STATUS_NAMES[status]
                if reason == "crc":
                    return self._rej(reason, name, fid, "CRC", raw["CRC"], f"0x{expect:02X} (computed)")
                want = "any (first frame)" if last < 0 else str(e2e.next_counter(last))
                return self._rej(reason, name, fid, "Counter", raw["Counter"], want)
        out = {}
        for s in spec.signals:
            v = raw[s.name]
            if not math.isfinite(v):
                return self._rej("non_finite", name, fid, s.name, v, s.allowed)
            if s.choices is not None:
                if v not in s.choices:
                    return self._rej("invalid_enum", name, fid, s.name, v, s.allowed)
            elif v < s.minimum - 0.5 * abs(s.scale) or v > s.maximum + 0.5 * abs(s.scale):
                return self._rej("out_of_range", name, fid, s.name, v, s.allowed)
            out[s.name] = v
        self.decoded += 1
        return name, out


def same(a, b):
    """Equal, with NaN equal to NaN and the types of numbers compared too (int 3 is not float 3.0)."""
    if isinstance(a, dict) and isinstance(b, dict):
        return list(a) == list(b) and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)) and isinstance(b, (tuple, list)):
        return type(a) is type(b) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return type(a) is type(b)
    return type(a) is type(b) and a == b


def msg_key(m):
    if m is None:
        return None
    return (m.arbitration_id, m.is_extended_id, m.dlc, bytes(m.data), m.timestamp, m.is_error_frame,
            m.is_remote_frame, m.is_fd)


def assert_same_state(fast, ref):
    assert fast.rejects == ref.rejects and fast.frame_rejects == ref.frame_rejects
    assert fast.tx_rejects == ref.tx_rejects
    assert (fast.decoded, fast.encoded, fast.rejected) == (ref.decoded, ref.encoded, ref.rejected)
    assert same(fast.last_reject, ref.last_reject), (fast.last_reject, ref.last_reject)
    assert same(fast.last_tx_reject, ref.last_tx_reject), (fast.last_tx_reject, ref.last_tx_reject)
    for n in ref.tx_last:
        assert fast.last_tx_counter(n) == ref.tx_last[n]


def random_value(rng, s):
    """A value for signal spec s: mostly valid, sometimes at/over a limit, non-finite or of a wrong type."""
    r = rng.random()
    if s.choices is not None and r < 0.6:
        v = rng.choice(sorted(s.choices))
        return [v, float(v), bool(v) if v in (0, 1) else v, np.int64(v)][rng.randrange(4)]
    lo, hi = s.minimum, s.maximum
    if r < 0.75:
        v = rng.uniform(lo, hi)
        return v if rng.random() < 0.8 else np.float64(v)
    if r < 0.85:
        return rng.choice([lo, hi, int(lo), int(hi), lo - abs(s.scale), hi + abs(s.scale), hi + 0.4 * abs(s.scale)])
    return rng.choice([math.nan, math.inf, -math.inf, "1", None, 10 ** 400, 1e300, -0.0, 2.5, True, [1]])


def valid_value(rng, s):
    return rng.choice(sorted(s.choices)) if s.choices is not None else rng.uniform(s.minimum, s.maximum)


def random_values(rng, spec, valid=False):
    if valid:
        return {s.name: valid_value(rng, s) for s in spec.signals}
    vals = {s.name: random_value(rng, s) for s in spec.signals}
    if vals and rng.random() < 0.05:
        del vals[rng.choice(list(vals))]
    if rng.random() < 0.05:
        vals["Extra"] = 1.0
    return vals


def mutate(rng, m, ids):
    """A received frame derived from ``m``: unchanged, or with one defect."""
    d = bytearray(m.data)
    kind = rng.choice(["same"] * 8 + ["bitflip", "byte", "truncate", "extend", "id", "ext", "rtr", "err", "fd",
                                      "dlc", "none", "resign", "junk"])
    fid, ext, rtr, err, fd, dlc = m.arbitration_id, False, False, False, False, len(d)
    if kind == "bitflip" and d:
        i = rng.randrange(len(d) * 8)
        d[i // 8] ^= 1 << (i % 8)
    elif kind == "byte" and d:
        d[rng.randrange(len(d))] = rng.randrange(256)
    elif kind == "truncate":
        d = d[:rng.randrange(len(d))] if d else d
        dlc = len(d)
    elif kind == "extend" and len(d) < 8:
        d += bytes(rng.randrange(1, 9 - len(d)))
        dlc = len(d)
    elif kind == "id":
        fid = rng.choice(ids + [rng.randrange(0x800)])
    elif kind == "ext":
        ext = True
    elif kind == "rtr":
        rtr = True
    elif kind == "err":
        err = True
    elif kind == "fd":
        fd = True
    elif kind == "dlc":
        dlc = rng.randrange(9)
    elif kind == "none":
        return rng.choice([None, 3, b"\x00", "frame"])
    elif kind == "resign":
        return ("resign", fid, bytes(rng.randrange(256) for _ in d))
    elif kind == "junk":
        fid = rng.choice(ids)
        return ("resign", fid, bytes(rng.randrange(256) for _ in range(rng.randrange(9))))
    return can.Message(arbitration_id=fid, data=d, is_extended_id=ext, is_remote_frame=rtr, is_error_frame=err,
                       is_fd=fd, dlc=dlc, check=False)


def resign(codec, fid, payload):
    """A frame with a valid CRC over an arbitrary payload (reaches the counter and value checks)."""
    spec = next((f for f in codec.frames.values() if f.frame_id == fid and not f.extended), None)
    d = bytearray(payload)
    if spec is not None and spec.protected and len(d) > spec.crc_index:
        d[spec.crc_index] = crc8_bitwise(spec.data_id, d, spec.crc_index)
    return can.Message(arbitration_id=fid, data=d, is_extended_id=False, check=False)


def databases():
    return [("hoist", DB), ("extra", cantools.database.load_string(EXTRA_DBC, database_format="dbc"))]


@pytest.mark.parametrize("dbname, db", databases())
@pytest.mark.parametrize("seed", range(4))
def test_encode_matches_the_cantools_reference(dbname, db, seed):
    rng = random.Random(1000 * seed + len(dbname))
    fast, ref = FrameCodec(db), RefCodec(db)
    names = list(ref.frames) + ["NOPE"]
    for i in range(1500):
        name = rng.choice(names)
        spec = ref.frames.get(name)
        values = random_values(rng, spec) if spec is not None else {}
        if rng.random() < 0.02:
            values = rng.choice([None, [], "LC1"])
        counter = None if rng.random() < 0.85 else rng.choice([0, 7, 14, 15, 16, -1, 3.0, True])
        crc_xor = 0 if rng.random() < 0.9 else rng.randrange(256)
        kw = {"counter": counter, "crc_xor": crc_xor, "timestamp": i * 0.002}
        got, want = fast.encode(name, values, **kw), ref.encode(name, values, **kw)
        assert msg_key(got) == msg_key(want), (name, values, kw)
        assert_same_state(fast, ref)
    assert fast.encoded > 300 and sum(fast.tx_rejects.values()) > 100   # both kinds were exercised


@pytest.mark.parametrize("dbname, db", databases())
@pytest.mark.parametrize("seed", range(4))
def test_decode_matches_the_cantools_reference(dbname, db, seed):
    rng = random.Random(7919 * seed + len(dbname))
    tx, fast, ref = FrameCodec(db), FrameCodec(db), RefCodec(db)
    ids = [f.frame_id for f in ref.frames.values()]
    accepted = 0
    for _ in range(2500):
        name = rng.choice(list(ref.frames))
        m = tx.encode(name, random_values(rng, ref.frames[name], valid=rng.random() < 0.9))
        if m is None:
            continue
        x = mutate(rng, m, ids)
        if isinstance(x, tuple):
            x = resign(ref, x[1], x[2])
        got, want = fast.decode(x), ref.decode(x)
        assert same(got, want), (x, got, want)
        assert_same_state(fast, ref)
        accepted += got is not None
        if rng.random() < 0.01:
            fast.reset_e2e(name)
            ref.chk[name].reset() if name in ref.chk else None
    assert accepted > 300 and fast.rejected > 300
    assert fast.decoded + fast.rejected == ref.decoded + ref.rejected


def test_e2e_crc_matches_the_bitwise_crc_for_any_input_type_and_crc_position():
    rng = random.Random(5)
    for _ in range(5000):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(12)))
        data_id, idx = rng.randrange(1 << 17), rng.randrange(-3, 14)
        want = crc8_bitwise(data_id, data, idx) if idx >= 0 else crc8_bitwise(data_id, data, -1)
        for form in (data, bytearray(data), list(data), memoryview(data), iter(data)):
            assert e2e.e2e_crc(data_id, form, idx) == want


def test_decoded_values_keep_their_types_and_are_fresh_dicts():
    c, tx = FrameCodec(DB), FrameCodec(DB)
    m = tx.encode("HOIST_Encoder", {"Phase": 2, "Position": 12.5, "Velocity": -3.25})
    name, a = c.decode(m)
    m = tx.encode("HOIST_Encoder", {"Phase": 3, "Position": 13.0, "Velocity": 1.0})
    name, b = c.decode(m)
    assert a is not b and a == {"Phase": 2, "Position": 12.5, "Velocity": -3.25}
    assert type(a["Phase"]) is int and type(a["Position"]) is float
    assert list(a) == ["Phase", "Position", "Velocity"]          # DBC order, no E2E fields


class _QueueBus:
    """A python-can-like bus without BusABC internals: recv(0) pops the next queued frame."""

    def __init__(self):
        self.q = []

    def recv(self, timeout=None):
        return self.q.pop(0) if self.q else None

    def shutdown(self):
        pass


def _receiver(db, frames):
    from io_adapters.can.adapter_base import RxAdapter
    from io_adapters.can.bus import CanBus
    rx = RxAdapter(CanBus(_QueueBus()), FrameCodec(db))
    rx.rx_frames = tuple(frames)
    assert rx.configure().ok and rx.activate().ok
    rx.bus.set_acceptance(None)   # every ID reaches the receiver: unknown IDs and extended frames too
    return rx


@pytest.mark.parametrize("dbname, db", databases())
@pytest.mark.parametrize("seed", range(3))
def test_the_receivers_fast_path_fills_the_table_as_decode_and_update_do_on_fuzzed_frames(dbname, db, seed):
    # the adapter's drain (the compiled decode-and-store of in-sequence frames, decode for the rest) against
    # decode + SignalTable.update frame by frame on a second codec: the same table values, receive times,
    # counts, codec counters, reject details and alive-counter states after every frame
    rng = random.Random(104729 * seed + len(dbname))
    tx, ref_codec = FrameCodec(db), FrameCodec(db)
    names = list(tx.frames)
    held = names[::2] if seed == 2 else names      # one run with frames the receiver does not hold
    rx = _receiver(db, held)
    from io_adapters.can.table import SignalTable
    ref = SignalTable(ref_codec.frames, held)
    ids = [f.frame_id for f in tx.frames.values()]
    fast_hits = ref_unexpected = 0
    for i in range(2500):
        name = rng.choice(names)
        m = tx.encode(name, random_values(rng, tx.frames[name], valid=rng.random() < 0.9))
        if m is None:
            continue
        x = mutate(rng, m, ids)
        if isinstance(x, tuple):
            x = resign(ref_codec, x[1], x[2])
        if not isinstance(x, can.Message) or x.is_error_frame or x.is_remote_frame:
            continue     # the bus consumes those before any decode (tests/test_can_bus.py)
        x.timestamp = 0.5 * i
        now = 0.002 * i
        before = rx.codec.decoded
        rx.bus.bus.q.append(x)
        rx.read(now)
        r = ref_codec.decode(x)
        ref_unexpected += r is not None and not ref.update(r[0], r[1], now, x.timestamp)
        fast_hits += rx.codec.decoded > before and r is not None
        c, rc = rx.codec, ref_codec
        assert (c.decoded, c.rejected, c.rejects, c.frame_rejects) == (rc.decoded, rc.rejected, rc.rejects, rc.frame_rejects)
        assert same(c.last_reject, rc.last_reject)
        assert {n: k.last for n, k in c._rx_check.items()} == {n: k.last for n, k in rc._rx_check.items()}
        t = rx.table
        assert np.array_equal(t.value, ref.value, equal_nan=True), (x, r)
        assert same(t.frame_rx.tolist(), ref.frame_rx.tolist()) and same(t.frame_bus.tolist(), ref.frame_bus.tolist())
        assert t.frame_counts.tolist() == ref.frame_counts.tolist()
        assert rx.unexpected == ref_unexpected
        if rng.random() < 0.01:
            rx.codec.reset_e2e(name)
            ref_codec.reset_e2e(name)
    assert fast_hits > 300 and rx.codec.rejected > 200
