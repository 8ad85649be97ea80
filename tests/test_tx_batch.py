"""TxBatch (io_adapters/can/tx_batch.py), the compiled encode of a set of frames, against the codec's own
encode (FrameCodec.encode through the generated TxPlan.pack, itself held to cantools in
tests/test_codec_plans.py) and against cantools directly: the same bytes, the same refusals with the
same reasons, the same alive counters, on every frame of config/hoist.dbc and of a little-endian DBC
with the layouts hoist.dbc does not use."""
from __future__ import annotations

import math
import random

import cantools
import pytest

from io_adapters.can import FrameCodec, e2e, load_dbc
from io_adapters.can.tx_batch import TxBatch

LE_LAYOUTS_DBC = """VERSION ""
NS_ :
BS_:
BU_: A
BO_ 400 LAYOUTS: 8 A
 SG_ Counter : 0|4@1+ (1,0) [0|14] "" A
 SG_ Gear : 4|1@1+ (1,0) [0|1] "" A
 SG_ Cross : 5|13@1- (1,0) [-4096|4095] "" A
 SG_ Tilt : 18|12@1- (-0.5,10) [-1000|1000] "deg" A
 SG_ Steps : 30|4@1+ (2,-100) [-100|-74] "" A
 SG_ Mode : 34|3@1+ (1,0) [0|7] "" A
 SG_ Fine : 37|19@1+ (0.001,-5) [-5|100] "" A
 SG_ CRC : 56|8@1+ (1,0) [0|255] "" A
BO_ 401 UNPROTECTED: 6 A
 SG_ Big : 0|29@1- (0.001,-5) [-250000|250000] "" A
 SG_ Whole : 29|16@1+ (1,0) [0|65535] "" A
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_ BO_  "E2EProfile" ENUM  "None","P01";
BA_DEF_ BO_  "E2EDataID" INT 0 65535;
BA_DEF_DEF_  "GenMsgCycleTime" 10;
BA_DEF_DEF_  "E2EProfile" "None";
BA_DEF_DEF_  "E2EDataID" 0;
BA_ "E2EProfile" BO_ 400 1;
BA_ "E2EDataID" BO_ 400 43981;
VAL_ 400 Mode 0 "off" 2 "low" 5 "high" ;
"""

DATABASES = [("hoist", load_dbc), ("le-layouts", lambda: cantools.database.load_string(LE_LAYOUTS_DBC, database_format="dbc"))]


def _value(rng, s):
    """A value for signal spec s: mostly valid (on the grid, between grid points, exactly half-way
    between two raw values, at a limit), sometimes refused (out of range, not finite, not listed)."""
    u = rng.random()
    if u < 0.06:
        return rng.choice([math.nan, math.inf, -math.inf])
    if s.choices is not None:
        if u < 0.15:
            return float(rng.choice([max(s.choices) + 1, min(s.choices) - 1, 0.5 + min(s.choices)]))
        return float(rng.choice(sorted(s.choices)))
    if u < 0.14:
        return rng.choice([s.minimum - abs(s.scale), s.maximum + abs(s.scale), s.maximum * 2 + 1.0])
    if u < 0.24:
        return float(rng.choice([s.minimum, s.maximum]))
    k = rng.randint(0, max(1, int(round((s.maximum - s.minimum) / abs(s.scale)))))
    v = s.minimum + k * abs(s.scale)
    if u < 0.40:
        v += 0.5 * abs(s.scale)                      # a tie: rounds to the even raw value
    elif u < 0.60:
        v += rng.uniform(-0.49, 0.49) * abs(s.scale)
    return min(max(v, s.minimum - abs(s.scale)), s.maximum + abs(s.scale))


@pytest.mark.parametrize("dbname, load", DATABASES)
@pytest.mark.parametrize("reuse", [False, True])
def test_a_batch_encodes_every_frame_to_the_codecs_bytes_and_refuses_what_it_refuses_with_its_reason(dbname, load, reuse):
    db = load()
    ours, theirs = FrameCodec(db), FrameCodec(db)
    names = [n for n in ours.frames if TxBatch.supports(ours, n)]
    assert len(names) == len(ours.frames), "every frame of these DBCs is little-endian and fits 8 bytes"
    batch = TxBatch(ours, names, reuse=reuse)
    rng = random.Random(11)
    packed = refused = 0
    for k in range(600):
        vals = []
        for f, n in enumerate(names):
            v = {s.name: _value(rng, s) for s in ours.frames[n].signals}
            vals.append(v)
            for j, s in enumerate(batch.signals[f]):
                batch.values[f, j] = v[s]
        now = 0.002 * k
        got = [None if m is None else (bytes(m.data), m.arbitration_id, m.dlc, m.timestamp) for m in batch.encode(now)]
        for f, n in enumerate(names):
            m = theirs.encode(n, vals[f], None, 0, now)
            want = None if m is None else (bytes(m.data), m.arbitration_id, m.dlc, m.timestamp)
            assert got[f] == want, (n, vals[f])
            packed += want is not None
            refused += want is None
            assert ours.last_tx_counter(n) == theirs.last_tx_counter(n)
    assert ours.tx_rejects == theirs.tx_rejects and ours.encoded == theirs.encoded
    assert packed > 500 and refused > 100, (packed, refused)
    assert batch.refused == refused


@pytest.mark.parametrize("dbname, load", DATABASES)
def test_a_batch_packs_valid_values_to_cantools_bytes_with_the_e2e_crc(dbname, load):
    db = load()
    codec = FrameCodec(db)
    names = list(codec.frames)
    batch = TxBatch(codec, names)
    rng = random.Random(5)
    for k in range(300):
        vals = []
        for f, n in enumerate(names):
            spec = codec.frames[n]
            v = {}
            for j, s in enumerate(batch.signals[f]):
                x = _value(rng, spec.signals[j])
                while not (math.isfinite(x) and ((s_ := spec.signals[j]).choices is None and s_.minimum <= x <= s_.maximum
                                                 or s_.choices is not None and x in s_.choices)):
                    x = _value(rng, spec.signals[j])
                v[s] = x
                batch.values[f, j] = x
            vals.append(v)
        counters = [codec._tx_plan[n].c_next for n in names]
        msgs = batch.encode(0.0)
        for f, n in enumerate(names):
            spec = codec.frames[n]
            raw = dict(vals[f])
            if spec.protected:
                raw.update(CRC=0, Counter=counters[f])
            want = bytearray(spec.message.encode(raw, scaling=True, padding=False, strict=False))
            if spec.protected:
                want[spec.crc_index] = e2e.e2e_crc(spec.data_id, bytes(want), spec.crc_index)
            assert msgs[f] is not None and msgs[f].data == want, (n, vals[f])


def test_a_reused_frame_keeps_its_message_and_a_fresh_payload_while_an_unreused_one_is_new_each_time():
    codec = FrameCodec()
    names = ["MRD1_Setpoint", "MRD2_Setpoint"]
    kept, fresh = TxBatch(codec, names, reuse=True), TxBatch(FrameCodec(), names, reuse=False)
    for b in (kept, fresh):
        b.values[:, 0] = 1.0
        b.values[:, 1] = 0.5
    a1, b1 = list(kept.encode(0.0)), list(fresh.encode(0.0))
    d1, p1 = a1[0].data, bytes(a1[0].data)
    a2, b2 = list(kept.encode(0.002)), list(fresh.encode(0.002))
    assert a2[0] is a1[0] and a2[0].data is not d1 and a2[0].timestamp == 0.002
    assert b2[0] is not b1[0] and b1[0].timestamp == 0.0
    assert bytes(a2[0].data) == bytes(b2[0].data) and p1 != bytes(a2[0].data)   # the alive counter moved
    assert bytes(d1) == p1            # a payload handed to the bus is never written again


def test_a_frame_without_a_compiled_layout_is_refused_at_construction_with_its_name():
    db = cantools.database.load_string(LE_LAYOUTS_DBC.replace("Whole : 29|16@1+ (1,0) [0|65535]", "Whole : 47|8@0+ (1,0) [0|255]"),
                                       database_format="dbc")
    codec = FrameCodec(db)
    assert TxBatch.supports(codec, "LAYOUTS") and not TxBatch.supports(codec, "UNPROTECTED")   # big-endian
    with pytest.raises(ValueError, match="UNPROTECTED"):
        TxBatch(codec, ["LAYOUTS", "UNPROTECTED"])
