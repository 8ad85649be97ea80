"""SignalTable staleness and the adapters (controller side and plant side) over the virtual bus,
including the fault-injection hook."""
import math
import uuid
from types import SimpleNamespace

import can
import numpy as np
import pytest

from io_adapters.can import (IN_DEVICE_FAULT, IN_REJECTED, IN_STALE, CanBus, Code, DriverAdapter, FaultInjector,
                             FrameCodec, PlantDriverRx, PlantSensorTx, PlcAdapter, SensorAdapter, SignalTable, open_bus)
from io_adapters.can.adapters import IN_BUS, DRV_OVERTEMP
from io_adapters.can.codec import REJECT_REASONS
from io_adapters.can.status import REJECT_CLASSES, STATUS, InputStatus


def chan(tag):
    return f"test-adapt-{tag}-{uuid.uuid4().hex[:8]}"


@pytest.fixture
def pair():
    """(controller bus, plant bus) on a fresh virtual channel."""
    ch = chan("pair")
    a, b = open_bus("virtual", ch), open_bus("virtual", ch)
    yield a, b
    a.shutdown()
    b.shutdown()


def up(*adapters):
    for a in adapters:
        assert a.configure().ok
        assert a.activate().ok
    return adapters


def plant_values(tx, T1=200_000.0, T2=192_000.0):
    tx.set("LC1_Tension", Tension=T1, Status=0)
    tx.set("LC2_Tension", Tension=T2, Status=0)
    tx.set("SUSP1_Displacement", Displacement=0.01, Status=0)
    tx.set("SUSP2_Displacement", Displacement=-0.02, Status=0)
    tx.set("HOIST_Encoder", Position=12.5, Velocity=3.25, Phase=1)
    tx.set("HOIST_Trip", Direction=1, PayloadDeclared=1, Payload=17500.0, Lift=832.0, VMax=13.0, AccelH=0.65)
    tx.set("MRD1_Status", Current=0.5, Enabled=1, FaultBits=0)
    tx.set("MRD2_Status", Current=0.6, Enabled=1, FaultBits=0)


# ---- table ----------------------------------------------------------------------------------------------

def test_staleness_per_signal_from_its_cycle_time():
    c = FrameCodec()
    t = SignalTable(c.frames, ["LC1_Tension", "MRD1_Status", "CTRL_Heartbeat"])
    assert t.timeout[t.index("LC1_Tension.Tension")] == pytest.approx(0.006)
    assert t.timeout[t.index("MRD1_Status.Current")] == pytest.approx(0.030)
    assert t.timeout[t.index("CTRL_Heartbeat.ServiceState")] == pytest.approx(0.300)
    assert t.is_stale("LC1_Tension.Tension", 0.0) and t.any_stale(0.0)   # never received
    assert math.isinf(t.age("LC1_Tension.Tension", 0.0))
    t.update("LC1_Tension", {"Tension": 1.0, "Status": 0}, 1.0)
    assert not t.is_stale("LC1_Tension.Tension", 1.006)
    assert t.is_stale("LC1_Tension.Tension", 1.0061)
    assert t.get("LC1_Tension.Tension") == (1.0, 1.0) and t["LC1_Tension.Status"] == 0
    t.update("MRD1_Status", {"Current": 0.2, "Enabled": 1, "FaultBits": 0}, 1.0)
    t.update("CTRL_Heartbeat", {"ServiceState": 2, "Overruns": 0, "State": 0, "Reason": 0}, 1.0)
    assert not t.any_stale(1.005)
    assert t.stale(1.02) == ["LC1_Tension.Status", "LC1_Tension.Tension"]
    assert set(t.stale(1.031)) == {"LC1_Tension.Status", "LC1_Tension.Tension", "MRD1_Status.Enabled",
                                   "MRD1_Status.FaultBits", "MRD1_Status.Current"}
    assert t.update("HOIST_Encoder", {}, 1.0) is False
    snap = t.snapshot(1.02)
    assert snap["LC1_Tension.Tension"]["stale"] and snap["LC1_Tension.Tension"]["count"] == 1


def test_staleness_is_configurable():
    c = FrameCodec()
    t = SignalTable(c.frames, ["LC1_Tension", "HOIST_Encoder"], stale_cycles=5,
                    stale_overrides_s={"HOIST_Encoder": 0.05, "LC1_Tension.Status": 1.0})
    assert t.timeout[t.index("LC1_Tension.Tension")] == pytest.approx(0.010)
    assert t.timeout[t.index("LC1_Tension.Status")] == pytest.approx(1.0)
    assert t.timeout[t.index("HOIST_Encoder.Position")] == pytest.approx(0.05)
    with pytest.raises(ValueError):
        SignalTable(c.frames, ["LC1_Tension"], stale_overrides_s={"NOPE": 1.0})
    with pytest.raises(ValueError):
        SignalTable(c.frames, ["LC1_Tension"], stale_cycles=0)
    with pytest.raises(KeyError, match="known"):
        t.index("LC1_Tension.Nope")



def test_any_stale_is_the_per_signal_definition_when_one_frame_holds_signals_of_different_timeouts():
    # the table keeps one receive time per frame: a frame must count as stale from its earliest-timing-out
    # signal on, exactly as asking every signal would
    c = FrameCodec()
    t = SignalTable(c.frames, ["LC1_Tension", "HOIST_Encoder"], stale_cycles=5,
                    stale_overrides_s={"LC1_Tension.Tension": 0.004, "LC1_Tension.Status": 1.0,
                                       "HOIST_Encoder.Velocity": 0.03})
    rng = np.random.default_rng(7)
    enc = {"Position": 1.0, "Velocity": 0.0, "Phase": 0}
    checked = stale_seen = fresh_seen = 0
    for k in range(400):
        now = 0.001 * k
        if rng.random() < 0.3:
            t.update("LC1_Tension", {"Tension": 1.0, "Status": 0}, now)
        if rng.random() < 0.05:
            t.update("HOIST_Encoder", enc, now)
        for dt in (0.0, 0.0035, 0.0045, 0.02, 0.04):
            by_signal = any(t.is_stale(i, now + dt) for i in range(len(t)))
            assert t.any_stale(now + dt) == by_signal, (k, dt)
            checked += 1
            stale_seen += by_signal
            fresh_seen += not by_signal
    assert checked == 2000 and stale_seen > 100 and fresh_seen > 100
    # the per-signal views follow the frame's receive time and count
    i_t, i_s = t.index("LC1_Tension.Tension"), t.index("LC1_Tension.Status")
    assert t.t_rx[i_t] == t.t_rx[i_s] and t.count[i_t] == t.count[i_s] == t.frame_count["LC1_Tension"]


# ---- lifecycle ------------------------------------------------------------------------------------------

def test_lifecycle_results(pair):
    cb, _ = pair
    s = SensorAdapter(cb, FrameCodec())
    assert s.read(0.0).code == Code.NOT_ACTIVE
    assert s.activate().code == Code.ERROR
    assert s.configure().ok and s.activate().ok
    assert s.configure().code == Code.ERROR
    assert s.read(0.0).ok
    assert s.deactivate().ok and s.read(0.0).code == Code.NOT_ACTIVE
    assert s.deactivate().code == Code.ERROR
    assert s.activate().ok


def test_configure_fails_cleanly_when_the_dbc_lacks_a_frame(pair, tmp_path):
    cb, _ = pair
    text = (FrameCodec().db.as_dbc_string())
    # a DBC without the encoder frame
    import cantools
    db = cantools.database.load_string(text, database_format="dbc")
    db.messages.remove(db.get_message_by_name("HOIST_Encoder"))
    db.refresh()
    r = SensorAdapter(cb, FrameCodec(db)).configure()
    assert r.code == Code.ERROR and "HOIST_Encoder" in r.detail


# ---- controller <-> plant over the virtual bus --------------------------------------------------------

def test_sensor_adapter_drains_everything_into_the_table_and_fills_the_measurement(pair):
    cb, pb = pair
    sens, = up(SensorAdapter(cb, FrameCodec()))
    tx, = up(PlantSensorTx(pb, FrameCodec()))
    plant_values(tx)
    assert tx.write(0.0).ok
    assert sens.read(now=0.0).ok
    assert sens.last_drained == 8
    m = SimpleNamespace(T1=0.0, T2=0.0, xm1=0.0, xm2=0.0, I1=0.0, I2=0.0, s=0.0, sdot=0.0, phase=0, down=0.0,
                        payload_declared=0.0, payload_kg=0.0, lift=0.0, v_max=0.0, a_h=0.0)
    assert sens.fill(m, 0.0) == 0
    assert (m.T1, m.T2, m.xm1, m.xm2, m.I1, m.I2, m.s, m.sdot, m.phase) == pytest.approx(
        (200_000.0, 192_000.0, 0.01, -0.02, 0.5, 0.6, 12.5, 3.25, 1))
    assert (m.down, m.payload_declared, m.payload_kg, m.lift, m.v_max, m.a_h) == pytest.approx(
        (1.0, 1.0, 17500.0, 832.0, 13.0, 0.65))
    assert isinstance(m.phase, int)
    # one period later only the control-period frames come (status is every 5th write)
    plant_values(tx, T1=201_000.0)
    tx.write(0.002)
    assert sens.read(now=0.002).ok and sens.last_drained == 5
    assert sens.table["LC1_Tension.Tension"] == pytest.approx(201_000.0)
    assert sens.fill(m, 0.002) == 0
    assert sens.fill(m, 0.0081) == IN_STALE   # nothing more arrived


def test_fill_marks_new_samples_and_those_that_come_after_a_gap_in_their_stream(pair):
    cb, pb = pair
    sens, = up(SensorAdapter(cb, FrameCodec()))
    tx, = up(PlantSensorTx(pb, FrameCodec()))
    m = SimpleNamespace(T1=0.0, T2=0.0, xm1=0.0, xm2=0.0, I1=0.0, I2=0.0, s=0.0, sdot=0.0, phase=0, down=0.0,
                        payload_declared=0.0, payload_kg=0.0, lift=0.0, v_max=0.0, a_h=0.0, fresh=0, gap=0)
    seen = []
    for k in range(40):
        t = 0.002 * k
        if not 20 <= k < 35:          # the sender stalls for 30 ms
            plant_values(tx, T1=200_000.0 + k)
            tx.write(t)
        sens.read(now=t)
        sens.fill(m, t)
        seen.append((m.fresh, m.gap))
    # on time: the 500 Hz frames every period, the 10 ms driver status every 5th, no gap
    assert [f for f, _ in seen[1:20]] == [0b001111 | (0b110000 if k % 5 == 0 else 0) for k in range(1, 20)]
    assert all(g == 0 for _, g in seen[:20])
    # during the stall nothing is new; the first samples after it came after a gap
    assert all(f == 0 for f, _ in seen[20:35])
    assert seen[35] == (0b111111, 0b111111)
    assert seen[36] == (0b001111, 0)


def test_fill_reports_rejections_device_faults_and_bus_problems_as_a_typed_status(pair):
    cb, pb = pair
    sens, = up(SensorAdapter(cb, FrameCodec()))
    tx, = up(PlantSensorTx(pb, FrameCodec()))
    plant_values(tx)
    tx.write(0.0)
    sens.read(0.0)
    m = SimpleNamespace()
    assert sens.fill(m, 0.0) == InputStatus(0)
    pb.send(can.Message(arbitration_id=0x100, data=bytes(3), is_extended_id=False))   # wrong DLC
    assert sens.read(0.001).code == Code.DEGRADED
    st = sens.fill(m, 0.001)
    assert st is InputStatus.INVALID and st & IN_REJECTED and sens.new_rejects == [0, 0, 0, 1]
    assert sens.fill(m, 0.001) == 0 and sens.new_rejects == [0, 0, 0, 0]   # reported once
    tx.set("LC2_Tension", Status=4)           # sensor fault bit
    tx.write(0.002)
    sens.read(0.002)
    assert sens.fill(m, 0.002) is InputStatus.SENSOR_STATUS
    tx.set("LC2_Tension", Status=0)
    tx.set("MRD1_Status", FaultBits=DRV_OVERTEMP)
    for k in range(2, 6):                     # the driver status goes out every 5th write
        tx.write(0.002 * k)
    sens.read(0.010)
    assert sens.fill(m, 0.010) is InputStatus.DRIVER_FAULT
    pb.send(can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8)))
    assert sens.read(0.011).code == Code.ERROR   # bus off
    assert sens.fill(m, 0.011) & InputStatus.BUS


def test_reject_classes_partition_the_codec_reject_reasons():
    reasons = [r for _, rs in REJECT_CLASSES for r in rs]
    assert sorted(reasons) == sorted(REJECT_REASONS) and len(set(reasons)) == len(reasons)


def test_the_status_table_holds_every_input_status_at_its_own_index():
    assert len(STATUS) == 1 << len(InputStatus)
    assert all(int(s) == i and isinstance(s, InputStatus) for i, s in enumerate(STATUS))


def test_drain_is_bounded_per_read(pair):
    cb, pb = pair
    sens = SensorAdapter(cb, FrameCodec(), max_frames=3)
    up(sens)
    tx, = up(PlantSensorTx(pb, FrameCodec()))
    plant_values(tx)
    tx.write(0.0)
    assert sens.read(0.0).code == Code.DEGRADED and sens.last_drained == 3 and sens.drain_limit_hits == 1
    assert sens.read(0.0).code == Code.DEGRADED and sens.last_drained == 3
    assert sens.read(0.0).ok and sens.last_drained == 2   # 8 sensor frames at the first write


def test_driver_adapter_sends_both_setpoints_and_sanitizes(pair):
    cb, pb = pair
    drv, = up(DriverAdapter(cb, FrameCodec(), i_max=1.6))
    rx, = up(PlantDriverRx(pb, FrameCodec()))
    drv.command(0.75, 1.25)
    assert drv.write(0.0).ok
    rx.read(0.0)
    assert rx.setpoint(0, 0.0) == (pytest.approx(0.75), True, True)
    assert rx.setpoint(1, 0.0) == (pytest.approx(1.25), True, True)
    drv.command(math.nan, 5.0, enable1=True, enable2=True)
    drv.write(0.002)
    rx.read(0.002)
    assert rx.setpoint(0, 0.002) == (0.0, False, True)     # NaN -> 0 A, disabled (fail-passive)
    assert rx.setpoint(1, 0.002)[0] == pytest.approx(1.6)  # clipped to i_max
    assert drv.sanitized == 2
    drv.command(0.5, 0.5, enable1=False)
    drv.write(0.004)
    rx.read(0.004)
    assert rx.setpoint(0, 0.004)[1] is False and rx.setpoint(1, 0.004)[1] is False
    assert rx.setpoint(0, 0.0101)[2] is False               # stale after 3 setpoint cycles


def test_tx_buffer_full_in_the_adapters_is_counted_not_raised():
    class FullBus(can.BusABC):
        def __init__(self):
            super().__init__(channel="full")

        def send(self, msg, timeout=None):
            raise can.CanOperationError("Transmit buffer full")

        def _recv_internal(self, timeout):
            return None, False

    bus = CanBus(FullBus())
    codec = FrameCodec()
    drv, plc = up(DriverAdapter(bus, codec), PlcAdapter(bus, codec))
    drv.command(0.1, 0.2)
    for _ in range(10):
        assert drv.write(0.0).code == Code.DEGRADED
    assert plc.write(0.0).code == Code.DEGRADED
    # the first write sends CTRL_Interlock, CTRL_Heartbeat and CTRL_Advisory
    assert bus.tx_faults["buffer_full"] == 23 and drv.tx_failed == 20 and plc.tx_failed == 3


def test_plc_adapter_schedules_interlock_at_10ms_and_heartbeat_at_100ms(pair):
    cb, pb = pair
    plc, = up(PlcAdapter(cb, FrameCodec()))
    rx, = up(PlantDriverRx(pb, FrameCodec()))
    plc.set_status(1, 1, 0.0834, 0.0166)
    plc.set_service(2, overruns=70000)
    for k in range(100):
        assert plc.write(k * 0.002).ok
    rx.read(0.2)
    assert rx.table.frame_count["CTRL_Interlock"] == 20
    assert rx.table.frame_count["CTRL_Heartbeat"] == 2
    v = rx.interlock(0.2)
    assert (v["state"], v["reason"], v["service_state"], v["overruns"]) == (1, 1, 2, 65535)
    assert v["eta"] == pytest.approx(0.0834) and v["margin"] == pytest.approx(0.0166)
    plc.set_status(3, 5, math.nan, 7.0)
    plc.write(0.2)
    rx.read(0.2)
    v = rx.interlock(0.2)
    assert v["eta"] == 0.0 and v["margin"] == 1.0 and plc.sanitized == 2
    plc.set_status(3, 99, 0.0, 0.0)      # not a DBC reason code: refused by the encoder, counted
    for k in range(5):                   # writes 101..105: the change (101) and the 10 ms cycle (105)
        plc.write(0.202 + k * 0.002)
    assert plc.codec.tx_rejects["invalid_enum"] == 2 and plc.tx_failed == 2


def test_the_plc_adapters_one_call_status_write_sends_what_its_setters_and_write_send(pair):
    cb, pb = pair
    one, parts = up(PlcAdapter(cb, FrameCodec()))[0], up(PlcAdapter(cb, FrameCodec()))[0]
    rx, = up(PlantDriverRx(pb, FrameCodec()))
    cases = [(1, 1, 0.0834, 0.0166, 2, 70000, True), (3, 5, math.nan, 7.0, 2, -4, False),
             (2, 3, -1.5, math.inf, 3, True, True), (0, 0, 0.01, 0.09, 2, 12, True), (3, 99, 0.0, 0.0, 2, 0, False)]
    for k in range(60):
        state, reason, eta, margin, svc, ov, permit = cases[k % len(cases)]
        now = k * 0.002
        r1 = one.write_status(state, reason, eta, margin, svc, ov, permit, now)
        parts.set_status(state, reason, eta, margin)
        parts.set_service(svc, ov)
        parts.permit = permit
        r2 = parts.write(now)
        assert r1.code == r2.code
        assert one._il == parts._il and one._hb == parts._hb and one.permit == parts.permit
    assert one.sanitized == parts.sanitized > 0
    assert one.heartbeats == parts.heartbeats > 0 and one.sent == parts.sent and one.tx_failed == parts.tx_failed > 0
    assert one.codec.tx_rejects == parts.codec.tx_rejects


# ---- fault injection, detected on the controller side --------------------------------------------------

@pytest.fixture
def bench(pair):
    cb, pb = pair
    inj = FaultInjector(seed=3)
    sens, = up(SensorAdapter(cb, FrameCodec()))
    tx, = up(PlantSensorTx(pb, FrameCodec(), inj))
    plant_values(tx)
    k = [0]

    def period(n=1):
        for _ in range(n):
            t = k[0] * 0.002
            tx.write(t)
            sens.read(t)
            k[0] += 1
        return (k[0] - 1) * 0.002

    period(5)
    assert sens.codec.rejected == 0 and not sens.any_stale((k[0] - 1) * 0.002)
    return SimpleNamespace(sens=sens, tx=tx, inj=inj, period=period, codec=sens.codec, bus=cb)


def test_dropped_stream_goes_stale_and_resumes_with_one_counted_sequence_fault(bench):
    bench.inj.drop("LC1_Tension")
    t = bench.period(4)
    assert bench.sens.stale(t) == ["LC1_Tension.Status", "LC1_Tension.Tension"]
    bench.inj.clear("LC1_Tension")
    t = bench.period(1)
    assert bench.codec.rejects["counter_skipped"] == 1   # strict profile: the first frame after the gap
    t = bench.period(1)
    assert not bench.sens.any_stale(t)
    assert bench.tx.stats()["faults_applied"]["drop"] == 4


def test_stopped_device_times_out(bench):
    frames = bench.inj.stop_device("MRD1", bench.tx.codec)
    assert frames == ["MRD1_Setpoint", "MRD1_Status"] or frames == ["MRD1_Status"]
    t = bench.period(20)
    st = bench.sens.stale(t)
    assert st == ["MRD1_Status.Enabled", "MRD1_Status.FaultBits", "MRD1_Status.Current"]


def test_corrupted_crc_is_rejected(bench):
    bench.inj.corrupt_crc("SUSP1_Displacement", count=2)
    bench.period(3)
    assert bench.codec.rejects["crc"] == 2 and bench.codec.frame_rejects["SUSP1_Displacement"] == 3
    # the corrupted frames were lost to the receiver: the next good one is a counted skip (strict profile)
    assert bench.codec.rejects["counter_skipped"] == 1 and bench.codec.rejected == 3
    bench.period(1)
    assert bench.codec.rejected == 3


def test_repeated_counter_is_rejected(bench):
    bench.inj.repeat_counter("HOIST_Encoder", count=1)
    bench.period(3)
    assert bench.codec.rejects["counter_repeated"] == 1 and bench.codec.rejected == 1


def test_frozen_value_keeps_a_valid_e2e_and_needs_a_plausibility_check(bench):
    bench.inj.freeze("LC2_Tension", "Tension")
    for k in range(5):
        bench.tx.set("LC2_Tension", Tension=190_000.0 + 100 * k)
        bench.period()
    assert bench.sens.table["LC2_Tension.Tension"] == pytest.approx(192_000.0)
    assert bench.codec.rejected == 0          # E2E cannot see a frozen value
    bench.inj.clear()
    bench.tx.set("LC2_Tension", Tension=195_000.0)
    bench.period()
    assert bench.sens.table["LC2_Tension.Tension"] == pytest.approx(195_000.0)


def test_delay_makes_the_stream_late(bench):
    bench.inj.delay("LC2_Tension", 0.010)
    t = bench.period(4)
    assert bench.sens.table.is_stale("LC2_Tension.Tension", t)
    t = bench.period(4)
    assert not bench.sens.table.is_stale("LC2_Tension.Tension", t)   # frames arrive again, 10 ms late
    assert bench.tx.stats()["in_delay_line"] == 5
    assert bench.codec.rejected == 0


def test_delay_with_jitter_reorders_and_is_detected_by_the_counter(bench):
    bench.inj.delay("LC1_Tension", 0.004, jitter_s=0.006)
    bench.period(60)
    assert bench.codec.rejects["counter_repeated"] + bench.codec.rejects["counter_skipped"] > 0


def test_injected_error_frames_reach_the_bus_counters(bench):
    bench.inj.error_frame(0x004, bytes([0, 0x10, 0, 0, 0, 0, 0, 0]))
    bench.period()
    assert bench.bus.errors["rx_passive"] == 1 and bench.bus.bus_state == "error_passive"
    m = SimpleNamespace()
    assert bench.sens.fill(m, 0.0) & IN_BUS


def test_counted_faults_expire_and_bad_arguments_are_refused(bench):
    bench.inj.drop("LC1_Tension", count=1)
    bench.period(3)
    assert bench.inj.active()["drop"] == []
    with pytest.raises(ValueError):
        bench.inj.corrupt_crc("LC1_Tension", xor=0)
    with pytest.raises(ValueError):
        bench.inj.delay("LC1_Tension", -1.0)
    with pytest.raises(ValueError):
        bench.inj.stop_device("NOBODY", bench.codec)
