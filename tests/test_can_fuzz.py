"""Property tests (hypothesis, derandomised) of every CAN decoder: FrameCodec.decode for each frame of
config/hoist.dbc, the SocketCAN error-frame decoder and the receive adapters that drain a bus into the
signal table. Arbitrary ID/DLC/data/flags/timestamps never raise; every frame is either accepted with
values inside the DBC ranges or refused with exactly one counted reason; any single-bit corruption of a
valid frame is refused; alive-counter repeats and skips are counted as such."""
import math
import uuid
from types import SimpleNamespace

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from io_adapters.can import FrameCodec, load_dbc
from io_adapters.can.adapters import SensorAdapter
from io_adapters.can.bus import BUS_STATES, ERR_CLASSES, ERR_CRTL_BITS, CanBus, decode_error_frame
from io_adapters.can.codec import REJECT_REASONS
from io_adapters.can.e2e import COUNTER_MAX, e2e_crc

DB = load_dbc()
FRAMES = FrameCodec(DB).frames
NAMES = sorted(FRAMES)
IDS = sorted(f.frame_id for f in FRAMES.values())
E2E_REJECTS = ("crc", "counter_invalid", "counter_repeated", "counter_skipped")

# derandomize: the same examples on every run (CI and local); no example database writes
# (the whole file runs in ~10 s on one free core)
FUZZ = settings(derandomize=True, database=None, deadline=None, max_examples=60,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def _in_dbc_range(spec, name, v) -> bool:
    s = next(x for x in spec.signals if x.name == name)
    if not (isinstance(v, (int, float)) and math.isfinite(v)):
        return False
    if s.choices is not None:
        return v in s.choices
    tol = 0.5 * abs(s.scale)
    return s.minimum - tol <= v <= s.maximum + tol


def _check_outcome(codec, before, result, spec=None):
    """Exactly one of: accepted (decoded + 1, values within the DBC) or refused (one reason + 1)."""
    after = dict(codec.rejects)
    bumped = [r for r in REJECT_REASONS if after[r] != before[r]]
    if result is None:
        assert len(bumped) == 1 and after[bumped[0]] == before[bumped[0]] + 1, bumped
        assert codec.last_reject["reason"] == bumped[0]
        return bumped[0]
    assert not bumped
    name, values = result
    sp = FRAMES[name] if spec is None else spec
    assert name == sp.name
    assert set(values) == {s.name for s in sp.signals}
    for k, v in values.items():
        assert _in_dbc_range(sp, k, v), (name, k, v)
    return None


def _quantised(s, u: float) -> float:
    """A physical value of signal s at fraction u of its range, on its resolution grid."""
    raw = round((s.minimum + u * (s.maximum - s.minimum) - s.offset) / s.scale)
    v = raw * s.scale + s.offset
    return min(max(v, s.minimum), s.maximum)


@st.composite
def valid_values(draw, name):
    out = {}
    for s in FRAMES[name].signals:
        if s.choices is not None:
            out[s.name] = draw(st.sampled_from(sorted(s.choices)))
        else:
            out[s.name] = _quantised(s, draw(st.floats(0.0, 1.0)))
    return out


timestamps = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just(0.0), st.floats(0, 1e9))


@st.composite
def arbitrary_messages(draw, fid=None):
    fd = draw(st.booleans())
    data = draw(st.binary(max_size=64 if fd else 8))
    return can.Message(arbitration_id=draw(st.integers(0, 0x1FFFFFFF)) if fid is None else fid,
                       is_extended_id=draw(st.booleans()), is_remote_frame=draw(st.booleans()),
                       is_error_frame=draw(st.booleans()), is_fd=fd, data=data,
                       dlc=draw(st.one_of(st.just(len(data)), st.integers(0, 64))),
                       timestamp=draw(timestamps), check=False)


def _resigned(name, payload: bytes, counter: int) -> can.Message:
    """A frame `name` with an arbitrary payload but a correct alive counter and CRC: only the value
    checks can refuse it."""
    spec = FRAMES[name]
    d = bytearray(payload[:spec.dlc].ljust(spec.dlc, b"\x00"))
    d[1] = (d[1] & 0xF0) | counter  # Counter: bits 8..11 in every frame of the DBC
    d[spec.crc_index] = e2e_crc(spec.data_id, d, spec.crc_index)
    return can.Message(arbitration_id=spec.frame_id, is_extended_id=False, data=bytes(d), dlc=spec.dlc,
                       check=False)


# ---- every frame decoder: arbitrary input never raises and is classified ---------------------------------

@pytest.mark.parametrize("name", NAMES)
@FUZZ
@given(data=st.data())
def test_each_frame_decoder_accepts_or_refuses_arbitrary_frames_with_its_id_and_never_raises(name, data):
    codec = FrameCodec(DB)
    spec = FRAMES[name]
    for _ in range(data.draw(st.integers(1, 6))):
        msg = data.draw(arbitrary_messages(fid=spec.frame_id))
        before = dict(codec.rejects)
        reason = _check_outcome(codec, before, codec.decode(msg), spec)
        # the refusal order of the codec's contract
        if msg.is_error_frame:
            assert reason == "error_frame"
        elif msg.is_remote_frame:
            assert reason == "remote_frame"
        elif msg.is_fd:
            assert reason == "fd_frame"
        elif msg.is_extended_id:
            assert reason == "extended_id"
        elif len(msg.data) != spec.dlc or msg.dlc != spec.dlc:
            assert reason == "wrong_dlc"
        else:
            # right shape, random bytes: the E2E check or the value checks decide
            assert reason in (None, "decode_error", "non_finite", "invalid_enum", "out_of_range") + E2E_REJECTS


@settings(FUZZ, max_examples=150)
@given(st.lists(st.one_of(arbitrary_messages(), st.none(), st.integers(),
                          st.binary(max_size=8), st.builds(SimpleNamespace)), max_size=25))
def test_any_object_stream_is_classified_and_every_refusal_is_counted_once(items):
    codec = FrameCodec(DB)
    accepted = 0
    for m in items:
        before = dict(codec.rejects)
        r = codec.decode(m)
        _check_outcome(codec, before, r)
        accepted += r is not None
        if not isinstance(m, can.Message):
            assert codec.last_reject["reason"] == "not_a_message"
        elif not (m.is_error_frame or m.is_remote_frame or m.is_fd or m.is_extended_id) \
                and m.arbitration_id not in IDS:
            assert codec.last_reject["reason"] == "unknown_id"
    assert codec.decoded == accepted
    assert codec.decoded + codec.rejected == len(items)
    assert sum(codec.rejects.values()) == codec.rejected


@pytest.mark.parametrize("name", NAMES)
@settings(FUZZ, max_examples=100)
@given(payload=st.binary(min_size=8, max_size=8), counter=st.integers(0, COUNTER_MAX))
def test_a_correctly_protected_frame_is_accepted_exactly_when_every_value_is_inside_the_dbc(name, payload, counter):
    # the oracle: the DBC's own signal definitions applied to cantools' raw decode of the payload
    codec = FrameCodec(DB)
    msg = _resigned(name, payload, counter)
    raw = DB.get_message_by_name(name).decode(bytes(msg.data), decode_choices=False, scaling=True)
    spec = FRAMES[name]
    inside = all(_in_dbc_range(spec, s.name, raw[s.name]) for s in spec.signals)
    before = dict(codec.rejects)
    r = codec.decode(msg)
    reason = _check_outcome(codec, before, r, spec)
    if inside:
        assert reason is None
        assert r[1] == {s.name: raw[s.name] for s in spec.signals}
    else:
        assert reason in ("non_finite", "invalid_enum", "out_of_range")
        bad = codec.last_reject["field"]
        assert not _in_dbc_range(spec, bad, raw[bad])


# ---- E2E: single-bit corruption is always refused ---------------------------------------------------------

@pytest.mark.parametrize("name", NAMES)
@settings(FUZZ, max_examples=8)
@given(data=st.data())
def test_every_single_bit_flip_of_a_valid_frame_is_refused_and_does_not_advance_the_counter(name, data):
    tx = FrameCodec(DB)
    values = data.draw(valid_values(name))
    first = tx.encode(name, values)
    good = tx.encode(name, values)
    assert first is not None and good is not None, tx.last_tx_reject
    nbits = 8 * len(good.data)
    rx = FrameCodec(DB)
    for bit in range(nbits):  # exhaustive over the payload, CRC and counter bits included
        rx.reset_e2e(name)     # a receiver that has seen nothing of this frame yet, as a new codec
        assert rx.decode(first) is not None
        d = bytearray(good.data)
        d[bit // 8] ^= 1 << (bit % 8)
        bad = can.Message(arbitration_id=good.arbitration_id, is_extended_id=False, data=bytes(d), dlc=good.dlc,
                          check=False)
        before = dict(rx.rejects)
        assert _check_outcome(rx, before, rx.decode(bad)) == "crc", (name, bit)
        # a corrupted frame must not move the counter state: the intact frame is still in sequence
        assert rx.decode(good) is not None, (name, bit, rx.last_reject)
    # header corruption: DLC bits and the IDE/RTR/FDF flags
    rx = FrameCodec(DB)
    for k in range(4):
        m = can.Message(arbitration_id=good.arbitration_id, is_extended_id=False, data=good.data,
                        dlc=good.dlc ^ (1 << k), check=False)
        assert rx.decode(m) is None and rx.last_reject["reason"] == "wrong_dlc"
    for flag, reason in (("is_extended_id", "extended_id"), ("is_remote_frame", "remote_frame"),
                         ("is_fd", "fd_frame"), ("is_error_frame", "error_frame")):
        m = can.Message(arbitration_id=good.arbitration_id, data=good.data, dlc=good.dlc, check=False)
        setattr(m, flag, True)
        assert rx.decode(m) is None and rx.last_reject["reason"] == reason


def test_a_single_bit_flip_of_the_id_never_yields_an_accepted_frame():
    # exhaustive: every frame, every one of the 11 ID bits, a few payloads per frame; the flipped ID is
    # unknown, or another frame whose DLC or Data ID (CRC) refuses it
    for name in NAMES:
        tx = FrameCodec(DB)
        for u in (0.0, 0.37, 1.0):
            vals = {s.name: (min(s.choices) if s.choices else _quantised(s, u)) for s in FRAMES[name].signals}
            good = tx.encode(name, vals)
            rx = FrameCodec(DB)
            for bit in range(11):
                rx.reset_e2e()
                m = can.Message(arbitration_id=good.arbitration_id ^ (1 << bit), is_extended_id=False,
                                data=good.data, dlc=good.dlc, check=False)
                assert rx.decode(m) is None, (name, bit)
                assert rx.last_reject["reason"] in ("unknown_id", "wrong_dlc", "crc"), rx.last_reject


# ---- alive-counter sequences -----------------------------------------------------------------------------

def _expected(last: int, counter: int) -> tuple[str | None, int]:
    """AUTOSAR E2E Profile 1 receive check with max delta 1 (the spec of the codec): (reason, new last)."""
    if counter > COUNTER_MAX:
        return "counter_invalid", last
    if last < 0:
        return None, counter
    delta = (counter - last) % (COUNTER_MAX + 1)
    if delta == 0:
        return "counter_repeated", last
    if delta == 1:
        return None, counter
    return "counter_skipped", counter


@pytest.mark.parametrize("name", ["LC1_Tension", "HOIST_Encoder", "MRD1_Status", "MRD2_Setpoint", "CTRL_Interlock"])
@FUZZ
@given(steps=st.lists(st.one_of(st.just(("next", 0)), st.just(("repeat", 0)), st.tuples(st.just("skip"),
                                                                                         st.integers(1, 13)),
                                st.just(("invalid", 0)), st.just(("corrupt", 0))), min_size=1, max_size=40),
       start=st.integers(0, COUNTER_MAX))
def test_counter_repeats_skips_and_invalid_values_are_counted_as_such(name, steps, start):
    tx = FrameCodec(DB)
    rx = FrameCodec(DB)
    vals = {s.name: (min(s.choices) if s.choices else _quantised(s, 0.5)) for s in FRAMES[name].signals}
    expect = {r: 0 for r in REJECT_REASONS}
    last = -1
    sent = start
    for op, k in steps:
        if op == "next":
            sent = (sent + 1) % (COUNTER_MAX + 1)
        elif op == "skip":
            sent = (sent + 1 + k) % (COUNTER_MAX + 1)
        counter = 15 if op == "invalid" else sent
        if counter == 15:
            payload = tx.encode(name, vals, counter=0)
            d = bytearray(payload.data)
            d[1] = (d[1] & 0xF0) | 15
            spec = FRAMES[name]
            d[spec.crc_index] = e2e_crc(spec.data_id, d, spec.crc_index)
            msg = can.Message(arbitration_id=spec.frame_id, is_extended_id=False, data=bytes(d), dlc=spec.dlc,
                              check=False)
        else:
            msg = tx.encode(name, vals, counter=counter, crc_xor=0x5A if op == "corrupt" else 0)
        if op == "corrupt":
            reason = "crc"
        else:
            reason, last = _expected(last, counter)
        r = rx.decode(msg)
        assert (r is None) == (reason is not None), (op, counter, reason, rx.last_reject)
        if reason is not None:
            expect[reason] += 1
            assert rx.last_reject["reason"] == reason
    assert rx.rejects == expect


# ---- the other decoders ------------------------------------------------------------------------------------

@settings(FUZZ, max_examples=300)
@given(fid=st.integers(-(1 << 31), (1 << 32) - 1), data=st.one_of(st.none(), st.binary(max_size=64)))
def test_the_error_frame_decoder_never_raises_and_reports_only_known_classes_and_states(fid, data):
    msg = can.Message(arbitration_id=fid, is_error_frame=True, data=data, check=False)
    info = decode_error_frame(msg)
    assert set(info["classes"]) <= {n for _, n in ERR_CLASSES}
    assert set(info["controller"]) <= {n for _, n in ERR_CRTL_BITS}
    assert info["state"] is None or info["state"] in BUS_STATES
    for k in ("protocol_type", "protocol_location", "transceiver"):
        assert 0 <= info[k] <= 255
    if info["state"] == "bus_off":
        assert "bus_off" in info["classes"]


@settings(FUZZ, max_examples=40)
@given(st.lists(st.one_of(arbitrary_messages(), st.builds(lambda n, p, c: _resigned(n, p, c), st.sampled_from(NAMES),
                                                           st.binary(min_size=8, max_size=8),
                                                           st.integers(0, COUNTER_MAX))), max_size=30))
def test_the_sensor_adapter_drains_any_bus_traffic_without_raising_and_flags_the_refusals(msgs):
    ch = f"fuzz-{uuid.uuid4().hex[:10]}"
    tx = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    raw = can.Bus(interface="virtual", channel=ch, preserve_timestamps=True)
    try:
        codec = FrameCodec(DB)
        bus = CanBus(raw, interface="virtual", channel=ch)
        ad = SensorAdapter(bus, codec)
        assert ad.configure().ok and ad.activate().ok
        for m in msgs:
            tx.send(m)
        res = ad.read(now=1.0)
        meas = SimpleNamespace(T1=math.nan, T2=math.nan, xm1=math.nan, xm2=math.nan, I1=math.nan, I2=math.nan,
                               s=math.nan, sdot=math.nan, phase=-1)
        flags = ad.fill(meas, now=1.0)
        assert isinstance(flags, int) and flags >= 0
        data_frames = [m for m in msgs if not m.is_error_frame]
        accepted = [m for m in data_frames if not m.is_extended_id and m.arbitration_id in ad.codec.ids(ad.rx_frames)]
        # every accepted-by-filter frame went through the decoder exactly once
        assert codec.decoded + codec.rejected == len(accepted) == bus.rx_frames
        assert bus.rx_filtered == len(data_frames) - len(accepted)
        assert bus.error_frames == len(msgs) - len(data_frames)
        if codec.rejected:
            assert not res.ok
        for attr in ("T1", "T2", "xm1", "xm2", "I1", "I2", "s", "sdot"):
            v = getattr(meas, attr)
            assert math.isnan(v) or math.isfinite(v)
    finally:
        tx.shutdown()
        raw.shutdown()
