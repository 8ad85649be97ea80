"""CanPlantNode: the simulated hoist on the virtual bus against a tiny controller-side loop (500 Hz)."""
import math
import uuid
from types import SimpleNamespace

import numpy as np
import pytest

from io_adapters.can import (IN_DEVICE_FAULT, IN_STALE, DriverAdapter, InputStatus, FrameCodec, PlcAdapter, SensorAdapter,
                             open_bus)
from io_adapters.can.adapters import DRV_SETPOINT_E2E, DRV_SETPOINT_TIMEOUT, LC_UNDERLOAD
from plant_sim.model import galerkin as gk
from plant_sim.hil.can_node import PHASE_ACCELERATION, PHASE_IDLE, CanPlantNode
from controller.config import load_config
from plant_sim.model.driver import driver_step
from plant_sim.sim.engine import Plant, simulate
from plant_sim.sim.strategies import ActiveStrategy


@pytest.fixture(scope="module")
def plant():
    # exact frames (DBC quantisation only): these tests compare against the model to the last bit
    return Plant.from_config(load_config().with_overrides({"sensors.plant_noise": False}))


class Ctrl:
    """Controller side: sensor, driver and PLC adapters on one bus with one codec."""

    def __init__(self, bus):
        self.codec = FrameCodec()
        self.sens = SensorAdapter(bus, self.codec)
        self.drv = DriverAdapter(bus, self.codec, i_max=1.6)
        self.plc = PlcAdapter(bus, self.codec)
        for a in (self.sens, self.drv, self.plc):
            assert a.configure().ok and a.activate().ok
        self.m = SimpleNamespace(T1=math.nan, T2=math.nan, xm1=0.0, xm2=0.0, I1=0.0, I2=0.0, s=0.0, sdot=0.0, phase=-1)

    def cycle(self, now, I1, I2, enable=True):
        self.sens.read(now)
        flags = self.sens.fill(self.m, now)
        self.drv.command(I1, I2, enable)
        self.drv.write(now)
        D = self.m.T1 + self.m.T2
        eta = (self.m.T1 - self.m.T2) / D if D > 0 else 0.0
        self.plc.set_status(0, 0, eta, 0.1 - abs(eta))
        self.plc.write(now)
        return flags


@pytest.fixture
def hil(plant):
    ch = f"test-node-{uuid.uuid4().hex[:8]}"
    cb, pb = open_bus("virtual", ch), open_bus("virtual", ch)
    node = CanPlantNode(pb, plant=plant)
    ctrl = Ctrl(cb)
    yield node, ctrl
    cb.shutdown()
    pb.shutdown()


class ConstantCurrent(ActiveStrategy):
    name = "const"
    damper_kind = gk.DAMPER_MRD

    def __init__(self, I1, I2):
        self.I = (I1, I2)

    def command(self, t, sample, X, out):
        out[0], out[1] = self.I


def test_one_second_closed_loop_at_500_hz_with_constant_setpoints(hil, plant):
    node, ctrl = hil
    I1, I2 = 0.8, 0.6
    node.start()
    rec = []
    for k in range(500):
        t = node.t
        flags = ctrl.cycle(t, I1, I2)
        m = ctrl.m
        rec.append((t, m.T1, m.T2, m.s, m.sdot, m.phase, m.I1, m.I2, flags))
        node.step()
    rec = np.array(rec)
    assert node.t == pytest.approx(1.0) and node.periods == 500
    # no E2E or decode fault anywhere, nothing lost, nothing blocked
    assert ctrl.codec.rejected == 0 and node.codec.rejected == 0
    assert sum(ctrl.sens.bus.tx_faults.values()) == 0 and sum(node.bus.tx_faults.values()) == 0
    assert ctrl.codec.decoded == 500 * 5 + 100 * 2 + 10     # sensors every period, driver status every 5th, HOIST_Trip every 50th
    assert node.codec.decoded == 500 * 2 + 100 + 10 + 10      # setpoints, interlock, heartbeat, advisory
    # healthy inputs once the drivers have reported a status with a fresh setpoint (t >= 10 ms)
    assert np.all(rec[6:, 8] == 0)
    assert rec[0, 8] == InputStatus.DRIVER_FAULT               # t = 0: the drivers had no setpoint yet
    # currents applied through the driver model (ramp 10 A/s, then tau = 40 ms)
    ref = [0.0, 0.0]
    a = plant.cfg["actuator"]
    for _ in range(5000):
        ref[0] = driver_step(ref[0], I1, 2e-4, a["tau1"], a["r1max"], a["Imax"])
        ref[1] = driver_step(ref[1], I2, 2e-4, a["tau2"], a["r2max"], a["Imax"])
    assert node.applied == pytest.approx(ref, abs=1e-12)
    assert node.applied == pytest.approx([I1, I2], abs=1e-6)
    assert rec[-1, 6] == pytest.approx(I1, abs=2e-4) and rec[-1, 7] == pytest.approx(I2, abs=2e-4)
    # tensions received: plausible, about ms g / 2 = 196 kN per rope
    T1, T2 = rec[:, 1], rec[:, 2]
    # t = 0: static sharing plus the MRD offset force at 0 A (fm0 = +110 N)
    fm0 = plant.cfg["mrd"]["fm0"]
    assert T1[0] == pytest.approx(plant.statics.T1s + fm0, abs=0.06)
    assert T2[0] == pytest.approx(plant.statics.T2s + fm0, abs=0.06)
    assert np.all((T1 > 150e3) & (T1 < 250e3) & (T2 > 150e3) & (T2 < 250e3))
    assert np.mean((T1 + T2) / 2) == pytest.approx(196e3, rel=0.05)
    # encoder and phase
    assert rec[0, 5] == PHASE_IDLE and np.all(rec[1:, 5] == PHASE_ACCELERATION)
    t = rec[:, 0]
    a_h = plant.profile.a_h
    assert rec[:, 3] == pytest.approx(0.5 * a_h * t ** 2, abs=1e-4)
    assert rec[:, 4] == pytest.approx(a_h * t, abs=1e-3)
    # the PLC side saw the interlock and heartbeat
    v = node.rx.interlock(node.t)
    assert v["state"] == 0 and not v["interlock_stale"] and not v["heartbeat_stale"]
    # the node is the engine's plant: same trajectory as engine.simulate with the same current commands
    res = simulate(plant, ConstantCurrent(I1, I2), dt=2e-4, record_every=10, t_end=1.0)
    s = node.sample
    for key, idx in (("T1", gk.R_T1), ("T2", gk.R_T2), ("xm1", gk.R_XM1), ("xm2", gk.R_XM2), ("I1", gk.R_I1),
                     ("I2", gk.R_I2), ("Fm1", gk.R_FM1)):
        assert s[idx] == pytest.approx(res[key][-1], rel=1e-9, abs=1e-9), key
    # what the controller received at every period is that trajectory quantised by the DBC scaling
    assert np.max(np.abs(T1 - res["T1"][:500])) <= 0.05 + 1e-6
    assert np.max(np.abs(T2 - res["T2"][:500])) <= 0.05 + 1e-6


def test_enable_zero_and_setpoint_timeout_apply_zero_amps_and_are_reported(hil):
    node, ctrl = hil
    node.start()
    for _ in range(50):
        ctrl.cycle(node.t, 1.0, 1.0)
        node.step()
    assert node.applied[0] > 0.3
    for _ in range(50):
        ctrl.cycle(node.t, 1.0, 1.0, enable=False)
        node.step()
    assert node.command.tolist() == [0.0, 0.0] and node.enabled == [False, False]
    assert node.applied[0] < 0.15 and node.applied[1] < 0.15   # ramping down to 0 A (10 A/s, then tau)
    assert ctrl.sens.table["MRD1_Status.Enabled"] == 0
    for _ in range(20):
        ctrl.cycle(node.t, 1.0, 1.0)
        node.step()
    assert node.enabled == [True, True]
    # the controller falls silent: the drivers hold the last setpoint for their watchdog time, then
    # de-energise and report a timeout
    watchdog = node.plant.cfg["actuator"]["driver_watchdog_s"]
    held = int(watchdog / node.period) - 1
    for _ in range(held):
        node.step()
    assert node.command.tolist() == [1.0, 1.0] and node.fresh == [True, True]
    for _ in range(3):
        node.step()
    assert node.command.tolist() == [0.0, 0.0] and node.fresh == [False, False]
    for _ in range(6):
        node.step()
    ctrl.sens.read(node.t)
    assert int(ctrl.sens.table["MRD1_Status.FaultBits"]) & DRV_SETPOINT_TIMEOUT
    assert ctrl.sens.fill(ctrl.m, node.t) & IN_DEVICE_FAULT


def test_corrupted_setpoints_are_rejected_by_the_node_and_reported_in_the_driver_status(hil):
    node, ctrl = hil
    node.start()
    for _ in range(10):
        ctrl.cycle(node.t, 0.5, 0.5)
        node.step()
    bad = ctrl.codec.encode("MRD1_Setpoint", {"Enable": 1, "Current": 1.5}, crc_xor=0x5A)
    ctrl.sens.bus.send(bad)
    for _ in range(5):
        ctrl.cycle(node.t, 0.5, 0.5)
        node.step()
    assert node.codec.rejects["crc"] == 1 and node.codec.frame_rejects["MRD1_Setpoint"] >= 1
    assert node.command[0] == pytest.approx(0.5)      # the corrupted 1.5 A was never applied
    ctrl.sens.read(node.t)
    assert int(ctrl.sens.table["MRD1_Status.FaultBits"]) & DRV_SETPOINT_E2E
    assert not int(ctrl.sens.table["MRD2_Status.FaultBits"]) & DRV_SETPOINT_E2E


def test_node_fault_injection_is_seen_by_the_controller(hil):
    node, ctrl = hil
    node.start()
    for _ in range(5):
        ctrl.cycle(node.t, 0.5, 0.5)
        node.step()
    node.injector.drop("LC1_Tension")
    flags = 0
    for _ in range(5):
        flags = ctrl.cycle(node.t, 0.5, 0.5)
        node.step()
    assert flags & IN_STALE and ctrl.sens.stale(node.t) == ["LC1_Tension.Status", "LC1_Tension.Tension"]
    node.injector.clear()
    node.sample[gk.R_T2] = -10.0          # slack rope: clamped to 0 N and flagged
    node.transmit()
    ctrl.sens.read(node.t)
    assert ctrl.sens.table["LC2_Tension.Tension"] == 0.0
    assert int(ctrl.sens.table["LC2_Tension.Status"]) == LC_UNDERLOAD


def test_grid_and_period_checks(plant):
    ch = f"test-node-grid-{uuid.uuid4().hex[:8]}"
    with open_bus("virtual", ch) as pb:
        node = CanPlantNode(pb, plant=plant)
        with pytest.raises(ValueError, match="grid"):
            node.advance(0.0003)
        with pytest.raises(ValueError, match="grid"):
            node.advance(-0.002)
        node.advance(0.0004)
        assert node.t == pytest.approx(0.0004)
        with pytest.raises(ValueError, match="multiple"):
            CanPlantNode(pb, plant=plant, dt=3e-4)


def test_run_realtime_keeps_the_wall_clock(plant):
    ch = f"test-node-rt-{uuid.uuid4().hex[:8]}"
    with open_bus("virtual", ch) as pb:
        node = CanPlantNode(pb, plant=plant)
        clock = [0.0]

        def fake_clock():
            return clock[0]

        def fake_sleep(dt):
            clock[0] += dt

        r = node.run_realtime(0.02, clock=fake_clock, sleep=fake_sleep)
        assert r == {"periods": 10, "late": 0, "skipped": 0} and node.t == pytest.approx(0.02)
        # a sleep that ends 7 ms late (at 9 ms): the periods due at 2, 4 and 6 ms are integrated without
        # frames and counted, the one due at 8 ms is sent
        node.reset()
        stalls = iter([0.007])

        def stalling_sleep(dt):
            clock[0] += dt + next(stalls, 0.0)

        r = node.run_realtime(0.02, clock=fake_clock, sleep=stalling_sleep)
        assert r["periods"] == 10 and r["late"] == 1 and r["skipped"] == 3 and node.t == pytest.approx(0.02)


def _tensions_seen(cfg, n):
    ch = f"test-noise-{uuid.uuid4().hex[:8]}"
    cb, pb = open_bus("virtual", ch), open_bus("virtual", ch)
    try:
        node = CanPlantNode(pb, cfg)
        ctrl = Ctrl(cb)
        node.start()
        seen, true = [], []
        for k in range(n):
            ctrl.cycle(k * node.period, 0.0, 0.0)
            seen.append((ctrl.m.T1, ctrl.m.xm1))
            true.append((node.sample[gk.R_T1], node.sample[gk.R_XM1]))
            node.step()
        return np.array(seen), np.array(true)
    finally:
        cb.shutdown()
        pb.shutdown()


def test_the_plant_measures_with_the_configured_sensor_noise_reproducibly_by_seed():
    cfg = load_config().with_overrides({"sensors.plant_noise": True, "sensors.seed": 7})
    seen, true = _tensions_seen(cfg, 400)
    # each cycle the controller reads the frames the node sent with its present sample (before it steps)
    err = seen - true
    se = cfg["sensors"]
    sigma_T = se["load_cell_noise_fs"] * se["load_cell_fs"]
    assert np.std(err[:, 0]) == pytest.approx(sigma_T, rel=0.15)
    assert np.std(err[:, 1]) == pytest.approx(se["disp_noise"], rel=0.15)
    again, _ = _tensions_seen(cfg, 400)
    assert np.array_equal(seen, again)
    other, _ = _tensions_seen(cfg.with_overrides({"sensors.seed": 8}), 400)
    assert not np.array_equal(seen, other)


@pytest.fixture
def hil_short_watchdog(plant):
    # drivers whose setpoint watchdog (6 ms) is shorter than their 10 ms status cycle
    ch = f"test-node-{uuid.uuid4().hex[:8]}"
    cb, pb = open_bus("virtual", ch), open_bus("virtual", ch)
    node = CanPlantNode(pb, plant=plant, setpoint_timeout_s=0.006)
    yield node, Ctrl(cb)
    cb.shutdown()
    pb.shutdown()


def test_a_setpoint_timeout_shorter_than_the_status_cycle_is_still_reported_in_the_next_status_frame(hil_short_watchdog):
    node, ctrl = hil_short_watchdog
    node.start()
    for _ in range(20):
        ctrl.cycle(node.t, 1.0, 1.0)
        node.step()
    while not node.tx.due("MRD1_Status"):   # the next period sends a status frame
        ctrl.cycle(node.t, 1.0, 1.0)
        node.step()
    ctrl.cycle(node.t, 1.0, 1.0)
    node.step()                             # status frame sent; the next one in five periods
    ctrl.sens.read(node.t)
    assert int(ctrl.sens.table["MRD1_Status.FaultBits"]) == 0
    for _ in range(4):                      # the controller stalls for 8 ms (watchdog 6 ms)
        node.step()
    assert node.fresh == [False, False] and node.command.tolist() == [0.0, 0.0]
    assert node.tx.due("MRD1_Status")
    ctrl.cycle(node.t, 1.0, 1.0)            # back just before the next status frame
    node.step()                             # which carries the timeout that has already ended
    assert node.fresh == [True, True]
    ctrl.sens.read(node.t)
    assert int(ctrl.sens.table["MRD1_Status.FaultBits"]) & DRV_SETPOINT_TIMEOUT
    assert int(ctrl.sens.table["MRD2_Status.FaultBits"]) & DRV_SETPOINT_TIMEOUT
    for _ in range(5):
        ctrl.cycle(node.t, 1.0, 1.0)
        node.step()
    ctrl.sens.read(node.t)
    assert int(ctrl.sens.table["MRD1_Status.FaultBits"]) == 0   # reported once, then clear


def test_the_plc_stops_the_hoist_when_a_foreign_node_keeps_the_heartbeat_of_a_silent_controller_alive(hil):
    node, ctrl = hil
    ctrl.plc.set_service(2)   # ACTIVE: the controller's heartbeats arm the PLC
    node.start()
    for _ in range(100):
        ctrl.cycle(node.t, 0.5, 0.5)
        node.step()
    assert node.plc.seen and node.plc_stop_t is None
    # the controller falls silent; a foreign node sends its heartbeat every 100 ms, content and counter plausible
    forger, codec = open_bus("virtual", node.bus.channel), FrameCodec()
    c = ctrl.codec.last_tx_counter("CTRL_Heartbeat")
    stop_k = None
    for k in range(250):
        if k % 50 == 10:
            c = (c + 1) % 15
            assert forger.send(codec.encode("CTRL_Heartbeat", {"ServiceState": 2, "Overruns": 0, "State": 0, "Reason": 0},
                                            counter=c))
        node.step()
        if stop_k is None and node.plc_stop_t is not None:
            stop_k = k
    forger.shutdown()
    assert node.codec.rejected == 0 and node.rx.hb_accepted >= 2 + 4
    # CTRL_Interlock last came at period 95 (every 5th): absent after 300 ms -> the controlled stop
    assert node.plc_stop_cause == "interlock_absent" and 140 <= stop_k <= 150
