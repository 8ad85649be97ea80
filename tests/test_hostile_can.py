"""A hostile node on the CAN bus (docs/can-bus.md "Hostile nodes"): a forged heartbeat does not keep the
PLC running while the controller is in FAULT or silent; remote (RTR) frames on the service's IDs are
ignored and counted, and only a babbling node's rate of them is a FAULT (rtr_storm); a recording of both
load cells replayed with continuing alive counters is a FAULT (input_replay).

Everything runs on python-can ``virtual`` channels in one thread, one control period (2 ms) per step of a
stepped clock, with seeded noise: deterministic."""
from __future__ import annotations

import uuid
from types import SimpleNamespace

import can
import numpy as np
import pytest

from io_adapters.can import FaultInjector, FrameCodec, PlantDriverRx, PlantSensorTx, PlcAdapter, open_bus
from io_adapters.states import HoistingPhase, InterlockState, Reason, ServiceState

from controller.config import load_config
from controller.safety.health import HealthMonitor, input_reason
from controller.safety.interlock import R_INPUT_REPLAY, R_NONE, R_RTR_STORM
from controller.service.can_io import CanServiceIO
from plant_sim.hil.plc_watch import PlcWatch

pytestmark = pytest.mark.hostile

T = 0.002   # control period [s]


def channel(tag: str) -> str:
    return f"hostile-can-{tag}-{uuid.uuid4().hex[:8]}"


def up(*adapters):
    for a in adapters:
        assert a.configure().ok and a.activate().ok
    return adapters


# ---- the heartbeat -----------------------------------------------------------------------------------

@pytest.fixture
def plc_bench():
    """The controller's PLC adapter, the PLC (receive adapter + PlcWatch) and a foreign node, one channel;
    the controller armed and healthy for 0.5 s."""
    ch = channel("hb")
    buses = [open_bus("virtual", ch) for _ in range(3)]
    plc_tx, = up(PlcAdapter(buses[0], FrameCodec()))
    rx, = up(PlantDriverRx(buses[1], FrameCodec()))
    watch = PlcWatch(rx)
    forger = SimpleNamespace(bus=buses[2], codec=FrameCodec(), counter=None)
    k = [0]

    def period(n=1, controller=True, forge=None):
        """n periods: the controller writes (unless silenced), the forger sends its heartbeat on the
        heartbeat's 100 ms grid, the PLC drains and judges. Returns the causes found, one per period."""
        causes = []
        for _ in range(n):
            t = k[0] * T
            if controller:
                plc_tx.write(t)
            if forge is not None and k[0] % 50 == 25:
                forge(t)
            rx.read(t)
            causes.append(watch.check(t))
            k[0] += 1
        return causes

    def sniff_counter():
        """The forger listens to the genuine heartbeat's alive counter, so its own frames continue it."""
        return plc_tx.codec.last_tx_counter("CTRL_Heartbeat")

    plc_tx.set_service(ServiceState.ACTIVE)
    plc_tx.set_status(InterlockState.OK, Reason.NONE, 0.01, 0.09)
    assert period(250) == [None] * 250 and watch.seen
    yield SimpleNamespace(plc=plc_tx, rx=rx, watch=watch, forger=forger, period=period, sniff=sniff_counter)
    for b in buses:
        b.shutdown()


def forged_heartbeat(bench, state=InterlockState.OK, reason=Reason.NONE):
    """A forger that knows the DBC (layout, Data ID, CRC) and continues the genuine alive counter."""
    f = bench.forger
    f.counter = bench.sniff()

    def send(t):
        f.counter = (f.counter + 1) % 15
        msg = f.codec.encode("CTRL_Heartbeat", {"ServiceState": ServiceState.ACTIVE, "Overruns": 0, "State": state,
                                                "Reason": reason}, counter=f.counter, timestamp=t)
        assert msg is not None and f.bus.send(msg)
    return send


def test_a_forged_heartbeat_while_the_controller_is_in_fault_is_not_fresh_to_the_plc(plc_bench):
    b = plc_bench
    b.plc.set_status(InterlockState.FAULT, Reason.E2E_CRC, 0.0, 0.1)
    b.plc.permit = False                       # the controller withdraws its heartbeat (de-energise-to-trip)
    causes = b.period(100, forge=forged_heartbeat(b))
    # the forged heartbeats are present on time and pass every E2E check: presence alone looks fresh
    assert not b.rx.table.frame_stale("CTRL_Heartbeat", 99 * T + 0.5) and b.rx.codec.rejected == 0
    # content: they claim OK while the controller's own CTRL_Interlock says FAULT
    assert b.rx.hb_disagree >= 1
    first = next(i for i, c in enumerate(causes) if c is not None)
    assert first == 0 and causes[0] == "interlock_state"          # the controller's FAULT, at once
    forged = [c for i, c in enumerate(causes) if i % 50 == 25]
    assert forged == ["heartbeat_disagrees", "heartbeat_disagrees"]   # each forged heartbeat itself
    assert all(c is not None for c in causes)


def test_a_forged_heartbeat_for_a_silent_controller_stops_the_plc_within_the_heartbeat_timeout(plc_bench):
    b = plc_bench
    # the controller dies (no frames at all); a foreign node keeps the heartbeat alive with a plausible
    # content (the last State/Reason the controller sent) and the continuing counter
    causes = b.period(250, controller=False, forge=forged_heartbeat(b))
    assert b.rx.codec.rejected == 0 and b.rx.hb_disagree == 0
    assert not b.rx.table.frame_stale("CTRL_Heartbeat", 499 * T)     # present: a presence check is fooled
    # the controller's last CTRL_Interlock was at period 245 (t = 0.49 s): absent once older than the
    # heartbeat timeout, 0.3 s, at period 396 of the bench = 146 of this call
    first = next(i for i, c in enumerate(causes) if c is not None)
    assert first == 146 and set(causes[first:]) == {"interlock_absent"}


@pytest.mark.parametrize("fault", ["old_layout", "bad_counter", "bad_crc", "claims_fault"])
def test_a_heartbeat_that_fails_its_content_checks_stops_the_plc_at_once(plc_bench, fault):
    b = plc_bench
    assert b.period(1) == [None]   # past the genuine heartbeat of this period: the forged frame comes alone
    f = b.forger
    last = b.sniff()
    if fault == "old_layout":      # the 4-byte heartbeat of a forger that does not know the layout
        msg = can.Message(arbitration_id=0x011, is_extended_id=False, data=bytes(4), dlc=4)
    elif fault == "bad_counter":   # a second sender on the ID: its counter repeats the genuine one
        msg = f.codec.encode("CTRL_Heartbeat", {"ServiceState": 2, "Overruns": 0, "State": 0, "Reason": 0},
                             counter=last)
    elif fault == "bad_crc":
        msg = f.codec.encode("CTRL_Heartbeat", {"ServiceState": 2, "Overruns": 0, "State": 0, "Reason": 0},
                             counter=(last + 1) % 15, crc_xor=0x5A)
    else:                          # a heartbeat that says FAULT (whatever CTRL_Interlock says)
        msg = f.codec.encode("CTRL_Heartbeat", {"ServiceState": 2, "Overruns": 0, "State": InterlockState.FAULT,
                                                "Reason": Reason.E2E_CRC}, counter=(last + 1) % 15)
    assert f.bus.send(msg)
    causes = b.period(1)
    want = {"old_layout": "heartbeat_e2e", "bad_counter": "heartbeat_e2e", "bad_crc": "heartbeat_e2e",
            "claims_fault": "heartbeat_state"}[fault]
    assert causes == [want]


def test_the_genuine_heartbeat_always_agrees_with_the_interlock_frame_across_state_changes(plc_bench):
    b = plc_bench
    for st, rs in ((InterlockState.WARN, Reason.MARGIN_LOW), (InterlockState.OK, Reason.NONE),
                   (InterlockState.WARN, Reason.EVENT_LOG)):
        b.plc.set_status(st, rs, 0.085, 0.015)
        assert b.period(120) == [None] * 120
    assert b.rx.hb_disagree == 0 and b.rx.hb_accepted >= 7 + 5


# ---- remote frames -----------------------------------------------------------------------------------

@pytest.fixture
def service_bus():
    """The service's transport and a healthy plant, one channel; a foreign node; a period function that
    returns the interlock reason of the transport's input status each period."""
    ch = channel("rtr")
    sb, pb, fb = (open_bus("virtual", ch) for _ in range(3))
    io = CanServiceIO(sb, 500.0, 2.0)
    tx, = up(PlantSensorTx(pb, FrameCodec()))
    rng = np.random.default_rng(11)
    m = SimpleNamespace()
    k = [0]

    def period(n=1, rtr_every=0, rtr_id=0x100):
        reasons = []
        for _ in range(n):
            t = k[0] * T
            w = rng.standard_normal(2) * 2500.0
            tx.set("LC1_Tension", Tension=245e3 + w[0], Status=0)
            tx.set("LC2_Tension", Tension=245e3 + w[1], Status=0)
            tx.set("SUSP1_Displacement", Displacement=0.01, Status=0)
            tx.set("SUSP2_Displacement", Displacement=0.01, Status=0)
            tx.set("HOIST_Encoder", Position=0.0, Velocity=0.0, Phase=0)
            tx.set("HOIST_Trip", Direction=0, PayloadDeclared=0, Payload=0.0, Lift=800.0, VMax=13.0, AccelH=0.65)
            tx.set("MRD1_Status", Current=0.0, Enabled=1, FaultBits=0)
            tx.set("MRD2_Status", Current=0.0, Enabled=1, FaultBits=0)
            tx.write(t)
            if rtr_every and k[0] % rtr_every == 0:
                assert fb.send(can.Message(arbitration_id=rtr_id, is_extended_id=False, is_remote_frame=True, dlc=5))
            io.read(t, m)
            reasons.append(input_reason(io.status))
            k[0] += 1
        return reasons

    assert set(period(10)[3:]) == {R_NONE}   # every frame has arrived once after the slow frames' first cycle
    yield SimpleNamespace(io=io, period=period, foreign=fb)
    for b in (sb, pb, fb):
        b.shutdown()


def test_two_remote_frames_on_our_ids_within_50_ms_are_ignored_and_counted_not_a_fault(service_bus):
    s = service_bus
    for i in (0x100, 0x120):
        assert s.foreign.send(can.Message(arbitration_id=i, is_extended_id=False, is_remote_frame=True, dlc=5))
    assert s.period(30) == [R_NONE] * 30
    st = s.io.stats()
    assert st["input_faults"]["rtr_frames"] == {"0x100": 1, "0x120": 1}
    assert st["input_faults"]["rtr_storm"] == 0 and st["codec_rejects"]["remote_frame"] == 0
    assert s.io.bus.stats()["rtr_frames"] == 2


def test_a_diagnostic_tools_remote_frames_never_fault_the_service(service_bus):
    # 10 requests a second on one ID for 3 s: a tool polling by hand or on a slow cycle
    assert set(service_bus.period(1500, rtr_every=50)) == {R_NONE}
    assert service_bus.io.stats()["input_faults"]["rtr_frames"] == {"0x100": 30}


def test_a_babbling_node_of_remote_frames_is_a_fault_rtr_storm_and_clears_when_it_stops(service_bus):
    s = service_bus
    cfg = load_config()
    limit, window = cfg["interlock"]["rtr_limit"], cfg["interlock"]["rtr_window_s"]
    assert (s.io.rtr_limit, s.io._rtr_window.n) == (limit, round(window / T))   # the shipped policy
    reasons = s.period(300, rtr_every=1, rtr_id=0x101)   # 500 remote frames a second on LC2_Tension's ID
    first = reasons.index(R_RTR_STORM)
    assert first == limit - 1 and set(reasons[:first]) == {R_NONE} and set(reasons[first:]) == {R_RTR_STORM}
    # the storm stops: the FAULT cause stays while the window holds rtr_limit frames, then clears
    after = s.period(round(window / T) + 10)
    assert after[0] == R_RTR_STORM and after[-1] == R_NONE
    assert s.io.stats()["input_faults"]["rtr_frames"] == {"0x101": 300}


# ---- replay ------------------------------------------------------------------------------------------

@pytest.fixture
def replay_bench():
    """The plant's load cells with seeded noise of the configured standard deviation at rest, through the
    CAN path (E2E on both sides) into the service's HealthMonitor."""
    cfg = load_config()
    ch = channel("replay")
    sb, pb = open_bus("virtual", ch), open_bus("virtual", ch)
    io = CanServiceIO(sb, 500.0, cfg["actuator"]["Imax"])
    inj = FaultInjector(seed=5)
    tx, = up(PlantSensorTx(pb, FrameCodec(), inj))
    health = HealthMonitor(cfg, T)
    sigma = cfg["sensors"]["load_cell_noise_fs"] * cfg["sensors"]["load_cell_fs"]
    rng = np.random.default_rng(23)
    m = SimpleNamespace(T1=0.0, T2=0.0, xm1=0.0, xm2=0.0, I1=0.0, I2=0.0, s=0.0, sdot=0.0, phase=HoistingPhase.IDLE)
    k = [0]

    def period(n=1):
        verdicts = []
        for _ in range(n):
            t = k[0] * T
            w = rng.standard_normal(4)
            tx.set("LC1_Tension", Tension=246e3 + sigma * w[0], Status=0)
            tx.set("LC2_Tension", Tension=244e3 + sigma * w[1], Status=0)
            tx.set("SUSP1_Displacement", Displacement=0.01 + 1e-4 * w[2], Status=0)
            tx.set("SUSP2_Displacement", Displacement=0.01 + 1e-4 * w[3], Status=0)
            tx.set("HOIST_Encoder", Position=0.0, Velocity=0.0, Phase=0)
            tx.set("HOIST_Trip", Direction=0, PayloadDeclared=0, Payload=0.0, Lift=800.0, VMax=13.0, AccelH=0.65)
            tx.set("MRD1_Status", Current=0.0, Enabled=1, FaultBits=0)
            tx.set("MRD2_Status", Current=0.0, Enabled=1, FaultBits=0)
            tx.write(t)
            io.read(t, m)
            r = input_reason(io.status)
            verdicts.append(r if r != R_NONE else health.check_inputs(m, 0))
            k[0] += 1
        return verdicts

    assert set(period(2000)[3:]) == {R_NONE}   # 4 s of healthy noisy load cells at rest
    yield SimpleNamespace(io=io, inj=inj, health=health, period=period)
    sb.shutdown()
    pb.shutdown()


def test_a_replay_of_both_load_cells_with_continuing_counters_is_a_fault_input_replay(replay_bench):
    b = replay_bench
    n = 200   # 0.4 s of both load cells, recorded and sent again, the alive counters continuing
    b.inj.replay("LC1_Tension", n)
    b.inj.replay("LC2_Tension", n)
    verdicts = b.period(n)
    assert b.io.codec.rejected == 0                     # every replayed frame passes CRC and counter checks
    k = b.health.replay.windows[0]
    assert verdicts.index(R_INPUT_REPLAY) == k - 1      # found once a whole window k of the replay is in
    assert set(verdicts[k - 1:]) == {R_INPUT_REPLAY} and b.health.replay.lag == n
    b.inj.clear()
    assert b.period(10)[-1] == R_NONE                   # the cause clears when genuine values return


def test_a_replay_of_one_load_cell_recorded_seconds_earlier_is_found(replay_bench):
    b = replay_bench
    b.inj.replay("LC2_Tension", 2000)   # the 4 s of the fixture, from their start
    verdicts = b.period(20)
    assert verdicts.index(R_INPUT_REPLAY) == b.health.replay.windows[1] - 1 and b.health.replay.lag == 2000


def test_healthy_noise_of_the_configured_size_is_never_taken_for_a_replay(replay_bench):
    # 4 s at rest in the fixture and 10 s more here: 7000 periods, each window compared with every
    # earlier one in the horizon
    assert set(replay_bench.period(5000)) == {R_NONE}
    assert replay_bench.health.replay.detections == 0
