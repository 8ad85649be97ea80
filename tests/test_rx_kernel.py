"""The receiver's compiled path (io_adapters/can/rx_kernel.py) against the Python one it replaced
(tests/oracles/python_drain.py): the same table, counters, reject details and alive-counter state after
every drain of fuzzed bursts on every test DBC; frames the kernel refuses decoded in their place; one
alive-counter state; the fill's bits; read_fill as read then fill."""
from __future__ import annotations

import math
import random

import can
import cantools
import numpy as np
import pytest

from io_adapters.can.adapter_base import RxAdapter
from io_adapters.can.bus import CanBus
from io_adapters.can.codec import FrameCodec
from io_adapters.can.controller_adapters import SensorAdapter
from io_adapters.can.rx_kernel import FILL_ALL, drain_kernel, fill_kernel, kernel_layout
from io_adapters.can.status import InputStatus
from io_adapters.can.table import SignalTable
from controller.service.ports import Measurement
from tests import test_can_codec_speed_equivalence as eq
from tests import test_codec_plans as tp
from tests.oracles.python_drain import PythonDrainRx, PythonFill


def _dbs():
    return eq.databases() + [("layouts", cantools.database.load_string(tp.LAYOUTS_DBC, database_format="dbc"))]


class _Bus(eq._QueueBus):
    pass


def _adapter(cls, db, frames=None, **kw):
    a = cls(CanBus(_Bus()), FrameCodec(db), **kw)
    if frames is not None:
        a.rx_frames = tuple(frames)
    assert a.configure().ok and a.activate().ok
    return a


def _nominal(codec, name):
    import benchmarks.bench_codec as bc
    return bc.nominal(codec.frames)[name]


def _same_receivers(a, b):
    ca, cb = a.codec, b.codec
    assert (ca.decoded, ca.rejected, ca.rejects) == (cb.decoded, cb.rejected, cb.rejects)
    assert ca.frame_rejects == cb.frame_rejects
    assert eq.same(ca.last_reject, cb.last_reject)
    assert {n: k.last for n, k in ca._rx_check.items()} == {n: k.last for n, k in cb._rx_check.items()}
    ta, tb = a.table, b.table
    assert np.array_equal(ta.value, tb.value, equal_nan=True)
    assert eq.same(ta.frame_rx.tolist(), tb.frame_rx.tolist()) and eq.same(ta.frame_bus.tolist(), tb.frame_bus.tolist())
    assert ta.frame_counts.tolist() == tb.frame_counts.tolist()
    assert (a.unexpected, a.drained, a.last_drained) == (b.unexpected, b.drained, b.last_drained)


@pytest.mark.parametrize("dbname, db", _dbs())
@pytest.mark.parametrize("seed", range(2))
def test_the_compiled_drain_fills_the_table_as_the_python_drain_does_on_fuzzed_bursts(dbname, db, seed):
    # bursts of 1..12 frames per drain, a tenth of them defective: the kernel stops at every frame it does
    # not take, decode takes it in its place, and the frames after it follow in order
    rng = random.Random(15485863 * seed + len(dbname))
    tx = FrameCodec(db)
    names = list(tx.frames)
    held = names if seed == 0 else names[::2]
    fast, slow = _adapter(RxAdapter, db, held), _adapter(PythonDrainRx, db, held)
    for a in (fast, slow):
        a.bus.set_acceptance(None)     # every ID reaches the receivers: unknown IDs and extended frames too
    ids = [f.frame_id for f in tx.frames.values()]
    by_decode = [0]
    decode = fast.codec.decode

    def counted(msg):
        r = decode(msg)
        by_decode[0] += r is not None
        return r
    fast.codec.decode = counted
    for i in range(600):
        burst = []
        for _ in range(rng.randrange(1, 13)):
            name = rng.choice(names)
            m = tx.encode(name, eq.random_values(rng, tx.frames[name], valid=rng.random() < 0.95))
            if m is None:
                continue
            x = eq.mutate(rng, m, ids) if rng.random() < 0.1 else m
            if isinstance(x, tuple):
                x = eq.resign(slow.codec, x[1], x[2])
            if not isinstance(x, can.Message) or x.is_error_frame or x.is_remote_frame:
                continue
            x.timestamp = 0.5 * i + 0.001 * len(burst)
            burst.append(x)
        for a in (fast, slow):
            a.bus.bus.q.extend(burst)
        now = 0.002 * i
        assert fast.read(now) == slow.read(now)
        _same_receivers(fast, slow)
        if rng.random() < 0.02:
            fast.codec.reset_e2e(name)
            slow.codec.reset_e2e(name)
    by_kernel = fast.codec.decoded - by_decode[0]
    assert fast.codec.rejected > 50
    # the kernel took the frames of the kinds it holds (none: everything went through decode)
    assert by_kernel > 300 if fast.arena.kind_of else by_kernel == 0, (by_kernel, fast.codec.rejected)


def _lc1(tx, tension, crc_xor=0, counter=None):
    return tx.encode("LC1_Tension", {"Status": 0, "Tension": tension}, counter, crc_xor, 0.25)


def test_a_frame_the_kernel_refuses_mid_drain_is_decoded_in_its_place_and_the_frames_after_it_follow():
    rx = _adapter(RxAdapter, None, ("LC1_Tension", "LC2_Tension"))
    tx = FrameCodec()
    i_t1 = rx.table.index("LC1_Tension.Tension")
    first = _lc1(tx, 1000.0)              # counter 0: INITIAL, decode's
    second = _lc1(tx, 2000.0)             # counter 1: the kernel's
    bad = _lc1(tx, 3000.0, crc_xor=0x5A)  # counter 2, CRC wrong: decode refuses it, nothing changes
    fourth = _lc1(tx, 4000.0, counter=2)  # counter 2 again, intact: the successor of 1, the kernel's
    repeat = _lc1(tx, 5000.0, counter=2)  # counter 2 a third time: repeated, refused by decode
    lc2 = tx.encode("LC2_Tension", {"Status": 0, "Tension": 6000.0})
    rx.bus.bus.q.extend([first, second, bad, fourth, repeat, lc2])
    r = rx.read(0.5)
    c = rx.codec
    assert not r.ok and rx.last_drained == 6
    assert c.rejects["crc"] == 1 and c.rejects["counter_repeated"] == 1 and c.rejected == 2
    assert c.decoded == 4 and c._rx_check["LC1_Tension"].last == 2
    assert rx.table.value[i_t1] == pytest.approx(4000.0, abs=5.0)
    assert rx.table.frame_counts.tolist() == [3, 1]
    assert c.last_reject["reason"] == "counter_repeated" and c.last_reject["value"] == 2


def test_the_alive_counter_is_one_state_that_the_kernel_and_decode_both_read_and_advance():
    rx = _adapter(RxAdapter, None, ("LC1_Tension",))
    tx = FrameCodec()
    chk = rx.codec._rx_check["LC1_Tension"]
    msgs = [_lc1(tx, 1000.0 + k) for k in range(6)]          # counters 0 .. 5
    rx.bus.bus.q.extend(msgs[:4])
    rx.read(0.1)
    slot = rx.arena.I[chk._i]
    assert chk._a is rx.arena._q and chk.last == 3 and slot == 3
    # decode, outside the drain, sees the counter the kernel stored: counter 3 again is a repetition
    assert rx.codec.decode(msgs[3]) is None and rx.codec.last_reject["reason"] == "counter_repeated"
    assert rx.codec.decode(msgs[4]) is not None and rx.arena.I[chk._i] == 4
    rx.bus.bus.q.append(msgs[5])
    decoded = rx.codec.decoded
    rx.read(0.2)
    assert rx.codec.decoded == decoded + 1 and chk.last == 5
    rx.codec.reset_e2e("LC1_Tension")
    assert rx.arena.I[chk._i] == -1 and chk.last == -1


def _sensor(**kw):
    return _adapter(SensorAdapter, None, **kw)


def test_the_compiled_fill_gives_the_python_fills_bits_on_random_tables():
    rng = random.Random(3)
    sensor = _sensor()
    t, a = sensor.table, sensor.arena
    fresh, status, received = sensor._fill_spec(t)
    oracle = PythonFill(t, fresh, status, received)
    idx_status = [i for i, _, _ in status]
    hits = {"stale": 0, "sensor": 0, "driver": 0, "fresh": 0, "gap": 0, "all": 0}
    now = 0.0
    for _ in range(3000):
        now += rng.choice([0.002, 0.002, 0.002, 0.02, 0.3])
        for fi in range(len(t.frames)):
            if rng.random() < 0.6:
                t.frame_counts[fi] += 1
                t.frame_rx[fi] = now - rng.choice([0.0, 0.001, 0.01, 0.04, 0.2, math.nan])
        for i in idx_status:
            t.value[i] = rng.choice([0.0, 0.0, 0.0, 0.0, 1.0, 2.0, 4.0, 8.0, 16.0, 128.0, 255.0, math.nan])
        for i in received:
            if i not in idx_status:
                t.value[i] = math.nan if rng.random() < 0.02 else rng.uniform(-1.0, 3.0)
        want = oracle.bits(now)
        r = fill_kernel(a.I, a.F, now)
        got = (r & 0xFF, (r >> 16) & 0xFF, (r >> 24) & 0xFF, bool(r & FILL_ALL))
        assert got == want, (now, got, want)
        for k, h in zip(("stale", "fresh", "gap", "all"), (want[0] & 1, want[1], want[2], want[3])):
            hits[k] += bool(h)
        hits["sensor"] += bool(want[0] & 4)
        hits["driver"] += bool(want[0] & 8)
    assert all(50 < h < 3000 for h in hits.values()), hits


def test_the_measurement_is_the_same_through_the_store_of_a_full_table_and_the_checked_store():
    sensor = _sensor()
    t = sensor.table
    rng = random.Random(5)
    for _ in range(50):
        t.value[:] = [rng.uniform(0.0, 3.0) for _ in t.value]
        t.value[t.index("HOIST_Encoder.Phase")] = rng.randrange(5)
        m1, m2 = Measurement(), Measurement()
        val = t.value.tolist()
        sensor._store(m1, val)
        sensor._store_all(m2, val)
        assert [getattr(m1, f) for f in Measurement.__slots__] == [getattr(m2, f) for f in Measurement.__slots__]


def _sensor_stream(rng, tx, k):
    """One period's sensor frames (the DBC's rates), a few of them corrupted."""
    from io_adapters.can.adapter_base import SENSOR_FRAMES
    import benchmarks.bench_codec as bc
    nom = bc.nominal(tx.frames)
    out = []
    for name in SENSOR_FRAMES:
        if name == "HOIST_Trip" and k % 50 or name.startswith("MRD") and k % 5:
            continue
        if rng.random() < 0.03:
            continue                                    # lost
        v = dict(nom[name])
        if "Tension" in v:
            v["Tension"] = rng.uniform(1e5, 3e5)
        if "Status" in v and rng.random() < 0.02:
            v["Status"] = 4
        m = tx.encode(name, v, None, 0x11 if rng.random() < 0.02 else 0, 0.002 * k)
        if m is not None:
            out.append(m)
    return out


def test_read_fill_gives_the_measurement_status_and_counters_of_read_then_fill():
    rng = random.Random(11)
    tx = FrameCodec()
    one, two = _sensor(), _sensor()
    m1, m2 = Measurement(), Measurement()
    slow_periods = 0
    for k in range(1500):
        burst = _sensor_stream(rng, tx, k)
        one.bus.bus.q.extend(burst)
        two.bus.bus.q.extend(burst)
        now = 0.002 * k
        rej = one.codec.rejected
        one.read(now)
        s1 = int(one.fill(m1, now))
        s2 = two.read_fill(m2, now)
        slow_periods += one.codec.rejected != rej
        assert s1 == s2 and type(s2) is int
        assert [getattr(m1, f) for f in Measurement.__slots__] == [getattr(m2, f) for f in Measurement.__slots__]
        assert one.new_rejects == two.new_rejects and one.counts_set == two.counts_set
        assert one.stats() == two.stats() and one.codec.stats() == two.codec.stats()
    assert slow_periods > 20 and InputStatus(s1) is not None


def test_read_fill_outside_the_active_state_drains_nothing_and_still_fills():
    sensor = _sensor()
    tx = FrameCodec()
    sensor.deactivate()
    sensor.bus.bus.q.append(_lc1(tx, 1000.0))
    m = Measurement()
    flags = sensor.read_fill(m, 1.0)
    assert flags & int(InputStatus.STALE) and sensor.reads == 0 and len(sensor.bus.bus.q) == 1


def test_kernel_layout_takes_every_frame_of_the_hoist_dbc_and_leaves_floats_and_multiplexers_to_decode():
    c = FrameCodec()
    assert all(kernel_layout(p) is not None for p in c._rx_plan.values())
    extra = FrameCodec(eq.databases()[1][1])
    refused = sorted(p.name for p in extra._rx_plan.values() if kernel_layout(p) is None)
    assert refused == ["MIXED", "MUXED"]


def test_the_table_refuses_to_place_its_state_in_arrays_of_the_wrong_shape_or_type():
    t = SignalTable(FrameCodec().frames, ("LC1_Tension",))
    with pytest.raises(ValueError, match=r"an array of 2 float64 expected, got \(3,\) float64"):
        t.place(np.zeros(3), np.zeros(1), np.zeros(1), np.zeros(1, dtype=np.int64))
    with pytest.raises(ValueError, match=r"an array of 1 int64 expected"):
        t.place(np.zeros(2), np.zeros(1), np.zeros(1), np.zeros(1))


def test_a_drain_with_nothing_staged_changes_nothing():
    rx = _adapter(RxAdapter, None, ("LC1_Tension",))
    a = rx.arena
    before = (a.I.copy(), a.F.copy())
    assert drain_kernel(a.I, a.F, a.B, 0, 0, 1.0) == 0
    assert np.array_equal(a.I, before[0]) and np.array_equal(a.F, before[1], equal_nan=True)
    assert fill_kernel(a.I.copy(), a.F.copy(), 1.0) & 1      # never received: stale


@pytest.mark.parametrize("sw_filters", [False, True])
def test_the_drains_poll_counts_and_skips_every_frame_as_canbus_poll_does(sw_filters):
    # the staging loop writes CanBus.poll's common case out and hands every other frame to the bus's own
    # _poll_from: over python-can virtual, with error, remote, extended, unknown-ID and filtered frames mixed
    # in, the bus counters, the table and the codec come out as with a drain that calls poll
    from io_adapters.can.bus import open_bus
    rng = random.Random(29 + sw_filters)
    ch = f"rx-kernel-poll-{sw_filters}-{rng.randrange(1 << 30)}"
    sender = can.Bus(interface="virtual", channel=ch)
    fast = RxAdapter(open_bus("virtual", ch), FrameCodec())
    slow = PythonDrainRx(open_bus("virtual", ch), FrameCodec())
    tx = FrameCodec()
    names = ("LC1_Tension", "LC2_Tension", "HOIST_Encoder", "MRD1_Status")
    try:
        for a in (fast, slow):
            a.rx_frames = names
            assert a.configure().ok and a.activate().ok
            if sw_filters:   # python-can's own software filter, matched inside the bus's _poll_from
                a.bus.bus.set_filters([{"can_id": 0x000, "can_mask": 0x000, "extended": False}])
        ids = tx.ids(names)
        for i in range(400):
            for _ in range(rng.randrange(0, 9)):
                r = rng.random()
                name = rng.choice(names)
                if r < 0.7:
                    m = tx.encode(name, _nominal(tx, name))
                elif r < 0.75:
                    m = can.Message(arbitration_id=0x004, is_extended_id=False, is_error_frame=True,
                                    data=bytes([0, 0x10, 0, 0, 0, 0, 3, 4]))
                elif r < 0.8:
                    m = can.Message(arbitration_id=rng.choice(ids), is_extended_id=False, is_remote_frame=True, dlc=8)
                elif r < 0.85:
                    m = can.Message(arbitration_id=rng.choice(ids), is_extended_id=True, data=bytes(8))
                elif r < 0.9:
                    m = can.Message(arbitration_id=0x7EE, is_extended_id=False, data=bytes(8))
                else:
                    m = tx.encode(name, _nominal(tx, name), crc_xor=1)
                sender.send(m)
            now = 0.002 * i
            assert fast.read(now) == slow.read(now)
            _same_receivers(fast, slow)
            keys = ("rx_frames", "rx_filtered", "rtr_frames", "rtr", "error_frames", "errors", "bus_state", "rx_errors")
            assert {k: getattr(fast.bus, k) for k in keys} == {k: getattr(slow.bus, k) for k in keys}
        assert fast.bus.rx_filtered > 50 and fast.bus.rtr_frames > 50 and fast.bus.error_frames > 50
        assert fast.bus.rx_frames > 1000
        for a in (fast, slow):    # a receive that raises ends the drain, counted
            a.bus.bus.shutdown()
            a.read(1.0)
        assert fast.bus.rx_errors == slow.bus.rx_errors == 1
    finally:
        sender.shutdown()
        fast.bus.shutdown()
        slow.bus.shutdown()


def test_the_array_counter_check_gives_the_statuses_and_states_of_the_e2e_counter_check():
    from io_adapters.can import e2e
    from io_adapters.can.codec import ArrayCounterCheck
    rng = random.Random(17)
    for max_delta in (1, 3, 14):
        ref, got = e2e.CounterCheck(max_delta), ArrayCounterCheck(max_delta)
        for _ in range(5000):
            if rng.random() < 0.01:
                ref.reset()
                got.reset()
            c = rng.choice([rng.randrange(16), (max(ref.last, 0) + 1) % 15, ref.last, -1, 16])
            ok = rng.random() < 0.95
            assert got.check(c, ok) == ref.check(c, ok)
            assert (got.last, got.lost) == (ref.last, ref.lost)
