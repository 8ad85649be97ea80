"""The per-frame functions generated from the DBC (io_adapters/can/plans.py) against cantools itself:
on every frame and every signal of config/hoist.dbc and of a DBC with the layouts hoist.dbc does not
use (multi-byte big-endian, signed fields across byte borders, integer and negative scales, offsets,
enumerations with gaps, the CRC in the last byte), decode gives cantools' values and types and the
E2E CRC of e2e.e2e_crc, encode gives cantools' bytes. The 100,000-frame proof through the whole codec
is ``python benchmarks/bench_codec.py --prove 100000`` (docs/can-bus.md)."""
import random

import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from io_adapters.can import FrameCodec, e2e, load_dbc
from io_adapters.can.plans import RxPlan, TxPlan

LAYOUTS_DBC = """VERSION ""
NS_ :
BS_:
BU_: A
BO_ 400 LAYOUTS: 8 A
 SG_ Counter : 0|4@1+ (1,0) [0|14] "" A
 SG_ Gear : 4|1@1+ (1,0) [0|1] "" A
 SG_ Wide : 15|16@0+ (0.01,0) [0|600] "" A
 SG_ Tilt : 31|12@0- (-0.5,10) [-1000|1000] "deg" A
 SG_ Cross : 40|12@1- (1,0) [-2048|2047] "" A
 SG_ Steps : 52|4@1+ (2,-100) [-100|-74] "" A
 SG_ CRC : 56|8@1+ (1,0) [0|255] "" A
BO_ 401 UNPROTECTED: 6 A
 SG_ Mode : 0|3@1+ (1,0) [0|7] "" A
 SG_ Big : 3|29@1- (0.001,-5) [-250000|250000] "" A
 SG_ Motor : 39|8@0+ (1,0) [0|255] "" A
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_ BO_  "E2EProfile" ENUM  "None","P01";
BA_DEF_ BO_  "E2EDataID" INT 0 65535;
BA_DEF_DEF_  "GenMsgCycleTime" 10;
BA_DEF_DEF_  "E2EProfile" "None";
BA_DEF_DEF_  "E2EDataID" 0;
BA_ "E2EProfile" BO_ 400 1;
BA_ "E2EDataID" BO_ 400 43981;
VAL_ 401 Mode 0 "off" 2 "low" 5 "high" ;
"""


DATABASES = [("hoist", load_dbc()), ("layouts", cantools.database.load_string(LAYOUTS_DBC, database_format="dbc"))]
#: (database name, frame index) -> FrameSpec, built once (the hypothesis test draws from it)
SPECS = {(n, i): spec for n, db in DATABASES for i, spec in enumerate(FrameCodec(db).frames.values())}
TX_PLANS = {k: TxPlan(spec) for k, spec in SPECS.items()}


def databases():
    return DATABASES


def raw_range(s):
    return (-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1) if s.is_signed else (0, (1 << s.length) - 1)


def cantools_decode(spec, data):
    """cantools' decode and the E2E fields as the codec contract reads them."""
    d = spec.message.decode(bytes(data), decode_choices=False, scaling=True)
    if spec.protected:
        return d.pop("CRC"), e2e.e2e_crc(spec.data_id, bytes(data), spec.crc_index), d.pop("Counter"), d
    return -1, -1, -1, d


def assert_decodes_like_cantools(spec, data):
    plan = RxPlan(spec, None)
    assert plan.unpack is not None, f"{spec.name}: no generated decoder"
    got = plan.unpack(data)
    want = cantools_decode(spec, data)
    assert got[:3] == want[:3], (spec.name, bytes(data).hex())
    assert got[3] == want[3] and list(got[3]) == list(want[3]), (spec.name, bytes(data).hex())
    assert [type(v) for v in got[3].values()] == [type(v) for v in want[3].values()]


def valid_value(rng, sig, s):
    """A physical value inside the DBC range of ``s`` (a listed one for enumerations): on the raw grid, or
    between grid points (the rounding of encode), or exactly at a limit."""
    if s.choices is not None:
        return rng.choice(sorted(s.choices))
    if rng.random() < 0.1:
        return rng.choice([s.minimum, s.maximum])
    lo, hi = raw_range(sig)
    a, b = sorted(sig.conversion.numeric_scaled_to_raw(v) for v in (s.minimum, s.maximum))
    v = sig.conversion.raw_to_scaled(rng.randint(max(lo, a), min(hi, b)), False)
    if rng.random() < 0.3 and s.scale != 1:
        v += rng.uniform(-0.49, 0.49) * abs(s.scale)
    return min(max(v, s.minimum), s.maximum)


def raw_payload(spec, raws):
    return bytearray(spec.message.encode(raws, scaling=False, padding=False, strict=False))


@pytest.mark.parametrize("dbname, db", databases())
def test_every_signal_of_every_frame_decodes_as_cantools_at_its_raw_extremes_and_between(dbname, db):
    rng = random.Random(20261219)
    for spec in FrameCodec(db).frames.values():
        sigs = spec.message.signals
        for s in sigs:
            lo, hi = raw_range(s)
            for r in {lo, hi, *(v for v in (0, 1, 2, -1) if lo <= v <= hi), *(rng.randint(lo, hi) for _ in range(20))}:
                raws = {o.name: rng.randint(*raw_range(o)) for o in sigs}
                raws[s.name] = r
                assert_decodes_like_cantools(spec, raw_payload(spec, raws))


@pytest.mark.parametrize("dbname, db", databases())
def test_every_frame_encodes_to_cantools_bytes_with_the_e2e_crc(dbname, db):
    rng = random.Random(7)
    codec = FrameCodec(db)
    for spec in codec.frames.values():
        plan = TxPlan(spec)
        assert plan.pack is not None, f"{spec.name}: no generated encoder"
        packed = 0
        for _ in range(300):
            values = {s.name: valid_value(rng, spec.message.get_signal_by_name(s.name), s) for s in spec.signals}
            c = rng.randrange(15)
            xor = rng.choice([0, 0, 0x5A])
            data, bad = plan.pack(values, c, xor)
            vals = {n: v for n, v in values.items() if n not in ("CRC", "Counter")}
            if spec.protected:
                vals.update(CRC=0, Counter=c)
            if bad is not None:        # a value outside the DBC range: nothing to compare bytes with
                assert bad[0] in ("out_of_range", "invalid_enum"), bad
                continue
            want = bytearray(spec.message.encode(vals, scaling=True, padding=False, strict=False))
            if spec.protected:
                want[spec.crc_index] = e2e.e2e_crc(spec.data_id, bytes(want), spec.crc_index) ^ xor
            assert data == want, (spec.name, values, c)
            packed += 1
        assert packed > 50, spec.name


@settings(max_examples=400, derandomize=True, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(SPECS)), st.data())
def test_any_payload_decodes_as_cantools_and_any_valid_value_encodes_as_cantools(which, data):
    spec = SPECS[which]
    payload = data.draw(st.binary(min_size=spec.dlc, max_size=spec.dlc), label="payload")
    assert_decodes_like_cantools(spec, bytearray(payload))
    values = spec.message.decode(payload, decode_choices=False, scaling=True)
    c = values.pop("Counter", 0) % 15
    values.pop("CRC", None)
    data_out, bad = TX_PLANS[which].pack(values, c, 0)
    if bad is None:
        want = bytearray(spec.message.encode(dict(values, **({"CRC": 0, "Counter": c} if spec.protected else {})),
                                             scaling=True, padding=False, strict=False))
        if spec.protected:
            want[spec.crc_index] = e2e.e2e_crc(spec.data_id, bytes(want), spec.crc_index)
        assert data_out == want


def test_checks_the_dbc_cannot_fail_are_left_out_and_the_others_kept():
    codec = FrameCodec(load_dbc())
    lc1 = codec._rx_plan[codec.frames["LC1_Tension"].frame_id].source
    assert "'Status'" in lc1 and "('out_of_range', 'Tension'" in lc1
    assert "('out_of_range', 'Status'" not in lc1 and "('invalid_enum', 'Status'" not in lc1   # 4 bits, [0|15]
    enc = codec._rx_plan[codec.frames["HOIST_Encoder"].frame_id].source
    assert "('invalid_enum', 'Phase'" in enc                                                   # 0..4 of 16


def test_frames_the_generator_does_not_cover_go_through_cantools():
    db = cantools.database.load_string(LAYOUTS_DBC.replace(
        'BA_DEF_ BO_  "GenMsgCycleTime"',
        'BO_ 402 FLOATY: 4 A\n SG_ F : 0|32@1- (1,0) [-10|10] "" A\nBA_DEF_ BO_  "GenMsgCycleTime"').replace(
        'VAL_ 401', 'SIG_VALTYPE_ 402 F : 1;\nVAL_ 401'), database_format="dbc")
    codec = FrameCodec(db)
    assert codec._tx_plan["FLOATY"].pack is None and codec._rx_plan[402].unpack is None
    assert codec.decode(codec.encode("FLOATY", {"F": 2.5})) == ("FLOATY", {"F": 2.5})
