"""config/hoist.dbc contract and the FrameCodec: round trip of every frame over the virtual bus, E2E
checks on receipt, counted rejections with details, and fuzzing (decoders never raise)."""
import math
import uuid

import can
import cantools
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from io_adapters.can import FrameCodec, load_dbc, open_bus
from io_adapters.can.codec import REJECT_REASONS
from io_adapters.can.e2e import e2e_crc
from io_adapters.states import HoistingPhase, InterlockState, Reason, ServiceState

DB = load_dbc()
CODEC_FRAMES = FrameCodec(DB).frames


def chan(tag):
    return f"test-codec-{tag}-{uuid.uuid4().hex[:8]}"


def nominal_values(name):
    """A valid value set for every data signal (mid-range, enums at their first value)."""
    spec = CODEC_FRAMES[name]
    out = {}
    for s in spec.signals:
        if s.choices is not None:
            out[s.name] = min(s.choices)
        else:
            out[s.name] = round((s.minimum + 0.37 * (s.maximum - s.minimum)) / s.scale) * s.scale
    return out


def extreme_values(name, which):
    spec = CODEC_FRAMES[name]
    out = {}
    for s in spec.signals:
        if s.choices is not None:
            out[s.name] = (min if which == "lo" else max)(s.choices)
        else:
            out[s.name] = s.minimum if which == "lo" else s.maximum
    return out


# ---- the DBC contract ---------------------------------------------------------------------------------

def test_every_frame_of_the_bus_contract_is_defined_with_e2e_cycle_and_comments():
    names = {m.name for m in DB.messages}
    assert names == {"CTRL_Interlock", "CTRL_Heartbeat", "CTRL_Advisory", "MRD1_Setpoint", "MRD2_Setpoint", "LC1_Tension",
                     "LC2_Tension", "SUSP1_Displacement", "SUSP2_Displacement", "HOIST_Encoder", "HOIST_Trip",
                     "MRD1_Status", "MRD2_Status"}
    data_ids = set()
    for m in DB.messages:
        spec = CODEC_FRAMES[m.name]
        assert m.comment and len(m.comment) > 20, m.name
        assert not m.is_extended_frame and m.length <= 8
        assert m.cycle_time and m.cycle_time > 0, m.name
        assert spec.protected, f"{m.name} must carry E2E"
        assert spec.data_id not in data_ids
        data_ids.add(spec.data_id)
        crc, ctr = m.get_signal_by_name("CRC"), m.get_signal_by_name("Counter")
        assert (crc.start, crc.length, ctr.start, ctr.length) == (0, 8, 8, 4)
        assert ctr.maximum == 14
        for s in m.signals:
            assert s.comment, f"{m.name}.{s.name} has no CM_"
        for s in spec.signals:
            if s.choices is None and s.scale != 1:
                assert s.unit, f"{s.key} has no unit"


def test_ids_are_grouped_by_priority():
    ids = {m.name: m.frame_id for m in DB.messages}
    high = [ids[n] for n in ("CTRL_Interlock", "CTRL_Heartbeat", "MRD1_Setpoint", "MRD2_Setpoint")]
    sensors = [ids[n] for n in ("LC1_Tension", "LC2_Tension", "SUSP1_Displacement", "SUSP2_Displacement",
                                "HOIST_Encoder")]
    status = [ids[n] for n in ("MRD1_Status", "MRD2_Status")]
    assert max(high) < min(sensors) and max(sensors) < min(status)
    assert ids["CTRL_Interlock"] == min(ids.values())


@pytest.mark.parametrize("key, lo, hi, res, unit", [
    ("LC1_Tension.Tension", 0, 1e6, 20, "N"), ("LC2_Tension.Tension", 0, 1e6, 20, "N"),
    ("SUSP1_Displacement.Displacement", -5, 5, 1e-4, "m"), ("SUSP2_Displacement.Displacement", -5, 5, 1e-4, "m"),
    ("HOIST_Encoder.Position", 0, 2000, 1e-3, "m"), ("HOIST_Encoder.Velocity", -20, 20, 1e-2, "m/s"),
    ("MRD1_Setpoint.Current", 0, 2, 1e-3, "A"), ("MRD2_Setpoint.Current", 0, 2, 1e-3, "A"),
    ("MRD1_Status.Current", 0, 2, 1e-3, "A"), ("MRD2_Status.Current", 0, 2, 1e-3, "A"),
    ("CTRL_Interlock.Eta", -1, 1, 1e-4, "1"), ("CTRL_Interlock.Margin", -1, 1, 1e-4, "1"),
])
def test_scaling_covers_the_required_range_and_resolution(key, lo, hi, res, unit):
    frame, sig = key.split(".")
    s = next(x for x in CODEC_FRAMES[frame].signals if x.name == sig)
    assert s.minimum <= lo and s.maximum >= hi and s.unit == unit
    assert s.scale <= res * (1 + 1e-12)
    # the raw field can represent the whole range
    if s.signed:
        rmin, rmax = -(2 ** (s.bits - 1)), 2 ** (s.bits - 1) - 1
    else:
        rmin, rmax = 0, 2 ** s.bits - 1
    assert rmin * s.scale + s.offset <= lo and rmax * s.scale + s.offset >= hi


def test_enumerations():
    m = DB.get_message_by_name("HOIST_Encoder")
    assert dict(m.get_signal_by_name("Phase").choices) == {0: "idle", 1: "acceleration", 2: "constant",
                                                           3: "deceleration", 4: "stopped"}
    il = DB.get_message_by_name("CTRL_Interlock")
    assert dict(il.get_signal_by_name("State").choices) == {0: "OK", 1: "WARN", 2: "TRIP", 3: "FAULT", 4: "STARTUP"}


def test_interlock_codes_match_the_controller_interlock():
    interlock = pytest.importorskip("controller.safety.interlock")
    il = DB.get_message_by_name("CTRL_Interlock")
    assert [str(v) for _, v in sorted(il.get_signal_by_name("State").choices.items())] == list(interlock.STATE_NAMES)
    assert {k: str(v) for k, v in il.get_signal_by_name("Reason").choices.items()} == \
        {int(r[0]): r[1] for r in interlock.REASONS}
    # the heartbeat carries the interlock state it is sent under, with the same codes and range
    hb = DB.get_message_by_name("CTRL_Heartbeat")
    for sig in ("State", "Reason"):
        a, b = il.get_signal_by_name(sig), hb.get_signal_by_name(sig)
        assert dict(a.choices) == dict(b.choices) and (a.minimum, a.maximum) == (b.minimum, b.maximum)
    assert il.get_signal_by_name("Reason").maximum == max(int(r[0]) for r in interlock.REASONS)


def test_cycle_modes_and_effective_cycles():
    c = FrameCodec(DB, control_rate_hz=500)
    assert c.frames["LC1_Tension"].cycle_s == pytest.approx(0.002)
    assert c.frames["MRD1_Status"].cycle_s == pytest.approx(0.010)
    assert c.frames["CTRL_Heartbeat"].cycle_s == pytest.approx(0.100)
    c2 = FrameCodec(DB, control_rate_hz=250, cycle_overrides_ms={"MRD1_Status": 4})
    assert c2.frames["LC1_Tension"].cycle_s == pytest.approx(0.004)   # follows the control period
    assert c2.frames["CTRL_Interlock"].cycle_s == pytest.approx(0.010)  # fixed
    assert c2.frames["MRD1_Status"].cycle_s == pytest.approx(0.004)
    with pytest.raises(ValueError, match="unknown frame"):
        FrameCodec(DB, cycle_overrides_ms={"NOPE": 1})
    with pytest.raises(ValueError):
        FrameCodec(DB, control_rate_hz=0)


# ---- round trip -------------------------------------------------------------------------------------

@pytest.mark.parametrize("which", ["nominal", "lo", "hi"])
def test_round_trip_of_every_frame_through_the_virtual_bus(which):
    ch = chan("rt")
    tx_codec, rx_codec = FrameCodec(DB), FrameCodec(DB)
    with open_bus("virtual", ch) as a, open_bus("virtual", ch) as b:
        sent = {}
        for _ in range(3):  # three rounds so the counters advance
            for name in CODEC_FRAMES:
                vals = nominal_values(name) if which == "nominal" else extreme_values(name, which)
                msg = tx_codec.encode(name, vals)
                assert msg is not None, tx_codec.last_tx_reject
                assert msg.dlc == CODEC_FRAMES[name].dlc and msg.arbitration_id == CODEC_FRAMES[name].frame_id
                assert a.send(msg)
                sent[name] = vals
                got = b.poll()
                assert got is not None
                res = rx_codec.decode(got)
                assert res is not None, rx_codec.last_reject
                fname, values = res
                assert fname == name
                for s in CODEC_FRAMES[name].signals:
                    assert values[s.name] == pytest.approx(vals[s.name], abs=0.5 * s.scale + 1e-12), s.key
        assert rx_codec.rejected == 0 and rx_codec.decoded == 3 * len(CODEC_FRAMES)


def test_crc_byte_is_the_dbc_crc_signal_and_covers_data_id_and_payload():
    c = FrameCodec(DB)
    for name, spec in CODEC_FRAMES.items():
        msg = c.encode(name, nominal_values(name))
        raw = spec.message.decode(bytes(msg.data), decode_choices=False)
        assert raw["CRC"] == msg.data[0] == e2e_crc(spec.data_id, msg.data, 0)
        assert raw["Counter"] == 0


def test_counters_run_per_frame_and_wrap():
    c = FrameCodec(DB)
    seen = []
    for _ in range(17):
        msg = c.encode("MRD1_Setpoint", {"Enable": 1, "Current": 0.5})
        seen.append(CODEC_FRAMES["MRD1_Setpoint"].message.decode(bytes(msg.data))["Counter"])
    assert seen == list(range(15)) + [0, 1]
    msg = c.encode("MRD2_Setpoint", {"Enable": 1, "Current": 0.5})
    assert CODEC_FRAMES["MRD2_Setpoint"].message.decode(bytes(msg.data))["Counter"] == 0


# ---- E2E on receipt -------------------------------------------------------------------------------------

def stream(n, name="LC1_Tension", codec=None):
    codec = codec or FrameCodec(DB)
    return [codec.encode(name, {"Status": 0, "Tension": 1000.0 + k}) for k in range(n)], codec


def test_wrong_crc_is_counted_with_detail_and_does_not_advance_the_counter():
    msgs, tx = stream(3)
    rx = FrameCodec(DB)
    assert rx.decode(msgs[0]) is not None
    bad = can.Message(arbitration_id=msgs[1].arbitration_id, data=bytes([msgs[1].data[0] ^ 0x01]) + bytes(msgs[1].data[1:]),
                      is_extended_id=False)
    assert rx.decode(bad) is None
    assert rx.rejects["crc"] == 1 and rx.frame_rejects["LC1_Tension"] == 1
    d = rx.last_reject
    assert d["reason"] == "crc" and d["frame"] == "LC1_Tension" and d["field"] == "CRC" and "computed" in d["allowed"]
    assert rx.decode(msgs[1]) is not None   # the genuine frame 1 is still the expected next one
    assert rx.decode(msgs[2]) is not None


def test_repeated_and_skipped_counters_are_counted():
    msgs, _ = stream(6)
    rx = FrameCodec(DB)
    assert rx.decode(msgs[0]) is not None
    assert rx.decode(msgs[0]) is None
    assert rx.rejects["counter_repeated"] == 1
    assert rx.last_reject["field"] == "Counter" and rx.last_reject["value"] == 0 and rx.last_reject["allowed"] == "1"
    assert rx.decode(msgs[1]) is not None
    assert rx.decode(msgs[3]) is None        # 2 lost
    assert rx.rejects["counter_skipped"] == 1
    assert rx.last_reject["value"] == 3 and rx.last_reject["allowed"] == "2"
    assert rx.decode(msgs[4]) is not None    # resynchronised on 3
    assert rx.decoded == 3


def test_counter_15_is_invalid():
    tx = FrameCodec(DB)
    rx = FrameCodec(DB)
    msg = tx.encode("LC1_Tension", {"Status": 0, "Tension": 5.0}, counter=15)
    assert rx.decode(msg) is None and rx.rejects["counter_invalid"] == 1


def test_tolerated_loss_is_accepted_and_reported_as_lost_frames():
    msgs, _ = stream(5)
    rx = FrameCodec(DB, max_delta_counter=2)
    assert rx.decode(msgs[0]) and rx.decode(msgs[2])
    assert rx.e2e_lost() == 1 and rx.rejected == 0


def test_a_frame_with_another_frames_data_id_fails_the_crc():
    tx = FrameCodec(DB)
    rx = FrameCodec(DB)
    m = tx.encode("MRD1_Setpoint", {"Enable": 1, "Current": 1.0})
    m.arbitration_id = CODEC_FRAMES["MRD2_Setpoint"].frame_id   # same layout, other Data ID (masquerade)
    assert rx.decode(m) is None and rx.rejects["crc"] == 1


# ---- malformed input: every reason ----------------------------------------------------------------------

def good(name="LC1_Tension", codec=None, **vals):
    codec = codec or FrameCodec(DB)
    v = nominal_values(name)
    v.update(vals)
    return codec.encode(name, v)


def resign(name, data, counter=0):
    """Frame with given payload bytes re-signed with a valid CRC (so the value checks are reached)."""
    spec = CODEC_FRAMES[name]
    data = bytearray(data)
    data[1] = (data[1] & 0xF0) | counter
    data[0] = e2e_crc(spec.data_id, data, 0)
    return can.Message(arbitration_id=spec.frame_id, data=data, is_extended_id=False)


@pytest.mark.parametrize("reason, make", [
    ("not_a_message", lambda: b"\x01\x02"),
    ("error_frame", lambda: can.Message(arbitration_id=0x40, is_error_frame=True, data=bytes(8))),
    ("remote_frame", lambda: can.Message(arbitration_id=0x100, is_remote_frame=True, dlc=5, is_extended_id=False)),
    ("fd_frame", lambda: can.Message(arbitration_id=0x100, is_fd=True, data=bytes(5), is_extended_id=False)),
    ("extended_id", lambda: can.Message(arbitration_id=0x100, data=bytes(5), is_extended_id=True)),
    ("unknown_id", lambda: can.Message(arbitration_id=0x7FF, data=bytes(8), is_extended_id=False)),
    ("wrong_dlc", lambda: can.Message(arbitration_id=0x100, data=bytes(4), is_extended_id=False)),
    ("wrong_dlc", lambda: can.Message(arbitration_id=0x100, data=bytes(5), dlc=8, is_extended_id=False, check=False)),
    ("out_of_range", lambda: resign("LC1_Tension", bytes([0, 0]) + (16_000_000).to_bytes(3, "little"))),
    ("out_of_range", lambda: resign("HOIST_Encoder", bytes(2) + (2**32 - 1).to_bytes(4, "little") + bytes(2))),
    ("out_of_range", lambda: resign("SUSP1_Displacement", bytes(2) + (2**23 - 1).to_bytes(3, "little"))),
    ("invalid_enum", lambda: resign("HOIST_Encoder", bytes([0, 0x70]) + bytes(6))),
    ("invalid_enum", lambda: resign("CTRL_Interlock", bytes([0, 0x00, 99]) + bytes(4))),
])
def test_each_malformed_input_is_rejected_with_its_reason_and_detail(reason, make):
    c = FrameCodec(DB)
    assert c.decode(make()) is None
    assert c.rejects[reason] == 1 and c.rejected == 1
    d = c.last_reject
    assert d["reason"] == reason and {"frame", "field", "value", "allowed", "id"} <= set(d)
    if reason == "out_of_range":
        assert d["frame"] and d["field"] and "[" in d["allowed"]
        assert not (float(d["allowed"].split(",")[0][1:]) <= d["value"] <= float(d["allowed"].split(",")[1].split("]")[0]))


def test_detail_names_frame_field_value_and_allowed_range():
    c = FrameCodec(DB)
    c.decode(resign("LC2_Tension", bytes([0, 0]) + (10_000_001).to_bytes(3, "little")))
    d = c.last_reject
    assert d["frame"] == "LC2_Tension" and d["field"] == "Tension"
    assert d["value"] == pytest.approx(1_000_000.1) and d["allowed"] == "[0, 1e+06] N"


def test_values_at_the_dbc_limits_are_accepted():
    c = FrameCodec(DB)
    for name in CODEC_FRAMES:
        for which in ("lo", "hi"):
            c.reset_e2e()
            assert c.decode(FrameCodec(DB).encode(name, extreme_values(name, which))) is not None, c.last_reject


NAN_DBC = """VERSION ""
NS_ :
BS_:
BU_: A
BO_ 300 FLOATY: 8 A
 SG_ CRC : 0|8@1+ (1,0) [0|255] "" A
 SG_ Counter : 8|4@1+ (1,0) [0|14] "" A
 SG_ Value : 32|32@1- (1,0) [-1000|1000] "m" A
BA_DEF_ BO_  "GenMsgCycleTime" INT 0 65535;
BA_DEF_ BO_  "E2EProfile" ENUM  "None","P01";
BA_DEF_ BO_  "E2EDataID" INT 0 65535;
BA_DEF_DEF_  "GenMsgCycleTime" 0;
BA_DEF_DEF_  "E2EProfile" "None";
BA_DEF_DEF_  "E2EDataID" 0;
BA_ "GenMsgCycleTime" BO_ 300 10;
BA_ "E2EProfile" BO_ 300 1;
BA_ "E2EDataID" BO_ 300 4660;
SIG_VALTYPE_ 300 Value : 1;
"""


@pytest.mark.parametrize("raw", [b"\x00\x00\xc0\x7f", b"\x00\x00\x80\x7f", b"\x00\x00\x80\xff"])
def test_nan_and_inf_raw_values_of_float_signals_are_rejected(raw):
    db = cantools.database.load_string(NAN_DBC, database_format="dbc")
    c = FrameCodec(db)
    data = bytearray(8)
    data[4:8] = raw
    data[0] = e2e_crc(4660, data, 0)
    assert c.decode(can.Message(arbitration_id=300, data=data, is_extended_id=False)) is None
    assert c.rejects["non_finite"] == 1 and c.last_reject["field"] == "Value"
    assert math.isnan(c.last_reject["value"]) or math.isinf(c.last_reject["value"])
    ok = c.encode("FLOATY", {"Value": 12.5})
    c.reset_e2e()
    assert c.decode(ok) == ("FLOATY", {"Value": 12.5})


def test_a_failure_inside_the_frame_decoder_is_a_counted_decode_error(monkeypatch):
    c = FrameCodec(DB)
    msg = good()

    def boom(*a, **k):
        raise RuntimeError("decoder exploded")

    monkeypatch.setattr(c._rx_plan[msg.arbitration_id], "unpack", boom)
    assert c.decode(msg) is None and c.rejects["decode_error"] == 1
    assert "decoder exploded" in c.last_reject["value"]


# ---- encode side -----------------------------------------------------------------------------------

@pytest.mark.parametrize("name, values, reason", [
    ("NOPE", {}, "unknown_frame"),
    ("LC1_Tension", {"Status": 0}, "missing_signal"),
    ("LC1_Tension", {"Status": 0, "Tension": math.nan}, "non_finite"),
    ("LC1_Tension", {"Status": 0, "Tension": "x"}, "non_finite"),
    ("LC1_Tension", {"Status": 0, "Tension": 2e6}, "out_of_range"),
    ("MRD1_Setpoint", {"Enable": 1, "Current": -0.1}, "out_of_range"),
    ("HOIST_Encoder", {"Phase": 7, "Position": 1.0, "Velocity": 0.0}, "invalid_enum"),
    ("HOIST_Encoder", {"Phase": 1.5, "Position": 1.0, "Velocity": 0.0}, "invalid_enum"),
])
def test_encode_never_raises_and_counts_refusals(name, values, reason):
    c = FrameCodec(DB)
    assert c.encode(name, values) is None
    assert c.tx_rejects[reason] == 1 and c.last_tx_reject["reason"] == reason
    assert c.encoded == 0


def test_encode_refusal_does_not_consume_a_counter():
    c = FrameCodec(DB)
    assert c.encode("LC1_Tension", {"Status": 0, "Tension": -1.0}) is None
    m = c.encode("LC1_Tension", {"Status": 0, "Tension": 1.0})
    assert CODEC_FRAMES["LC1_Tension"].message.decode(bytes(m.data))["Counter"] == 0


# ---- fuzzing: decoders never raise and count every refusal --------------------------------------------

KNOWN_IDS = sorted(f.frame_id for f in CODEC_FRAMES.values())

raw_frames = st.builds(
    lambda fid, data, ext, rtr, err, fd: can.Message(arbitration_id=fid, data=data, is_extended_id=ext,
                                                     is_remote_frame=rtr, is_error_frame=err, is_fd=fd, check=False),
    st.one_of(st.sampled_from(KNOWN_IDS), st.integers(0, 0x1FFFFFFF)), st.binary(max_size=8),
    st.booleans(), st.booleans(), st.booleans(), st.booleans())


@settings(max_examples=400, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.one_of(raw_frames, st.none(), st.integers(), st.binary(max_size=4)), max_size=20))
def test_random_frames_never_raise_and_every_refusal_is_counted(items):
    c = FrameCodec(DB)
    accepted = 0
    for m in items:
        r = c.decode(m)
        accepted += r is not None
    assert c.decoded == accepted
    assert c.decoded + c.rejected == len(items)
    assert sum(c.rejects.values()) == c.rejected
    assert set(c.rejects) == set(REJECT_REASONS)


@settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(sorted(CODEC_FRAMES)), st.data())
def test_mutated_valid_frames_never_raise_and_accepted_values_are_in_range(name, data):
    tx = FrameCodec(DB)
    rx = FrameCodec(DB)
    msgs = [tx.encode(name, nominal_values(name)) for _ in range(4)]
    kind = data.draw(st.sampled_from(["bitflip", "byte", "truncate", "extend", "id", "resign", "reorder"]))
    m = msgs[data.draw(st.integers(0, 3))]
    d = bytearray(m.data)
    if kind == "bitflip":
        i = data.draw(st.integers(0, len(d) * 8 - 1))
        d[i // 8] ^= 1 << (i % 8)
    elif kind == "byte":
        d[data.draw(st.integers(0, len(d) - 1))] = data.draw(st.integers(0, 255))
    elif kind == "truncate":
        d = d[:data.draw(st.integers(0, len(d) - 1))]
    elif kind == "extend":
        d = d + bytes(data.draw(st.integers(1, 8 - len(d)))) if len(d) < 8 else d[:-1]
    elif kind == "resign":
        d = bytearray(data.draw(st.binary(min_size=len(d), max_size=len(d))))
        d[0] = e2e_crc(CODEC_FRAMES[name].data_id, d, 0)
    fid = data.draw(st.sampled_from(KNOWN_IDS)) if kind == "id" else m.arbitration_id
    mutated = can.Message(arbitration_id=fid, data=d, is_extended_id=False, check=False)
    seq = msgs[:2] + [mutated] if kind != "reorder" else [msgs[2], msgs[0], msgs[1], msgs[3]]
    for x in seq:
        r = rx.decode(x)
        if r is not None:
            fname, values = r
            for s in CODEC_FRAMES[fname].signals:
                v = values[s.name]
                assert math.isfinite(v)
                if s.choices is not None:
                    assert v in s.choices
                else:
                    assert s.minimum - s.scale <= v <= s.maximum + s.scale
    assert rx.decoded + rx.rejected == len(seq)
    if kind == "reorder":
        assert rx.rejects["counter_skipped"] + rx.rejects["counter_repeated"] >= 1


@pytest.mark.parametrize("key, enum_cls", [("CTRL_Interlock.State", InterlockState),
                                            ("CTRL_Interlock.Reason", Reason),
                                            ("CTRL_Heartbeat.ServiceState", ServiceState),
                                            ("HOIST_Encoder.Phase", HoistingPhase)])
def test_each_wire_state_enum_is_the_dbc_value_table_of_its_signal(key, enum_cls):
    frame, signal = key.split(".")
    choices = FrameCodec().frames[frame].message.get_signal_by_name(signal).choices
    assert {int(v): str(c).lower() for v, c in choices.items()} == {int(m): m.name.lower() for m in enum_cls}


def test_a_wire_state_member_is_encoded_as_its_code_and_decoded_back_to_it():
    tx, rx = FrameCodec(), FrameCodec()
    msg = tx.encode("CTRL_Interlock", {"State": InterlockState.TRIP, "Reason": Reason.SLACK_ROPE, "Eta": 0.1,
                                       "Margin": 0.05})
    name, v = rx.decode(msg)
    assert (v["State"], v["Reason"]) == (2, 8) and InterlockState(v["State"]) is InterlockState.TRIP
