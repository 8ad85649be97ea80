"""A stalled plant node catching up with the clock (plant_sim/hil/can_node.py ``catch_up``, used by
``run_realtime`` and by the fault-matrix rig's plant stall): it stays on the clock, and its simulated
drivers apply every setpoint received during the stall in the period of its bus timestamp, as separate
driver devices would, not all at once at the catch-up."""
import uuid

import numpy as np
import pytest

from io_adapters.can import DriverAdapter, FrameCodec, open_bus
from controller.bench.faults_matrix import WARMUP_CYCLES, Rig
from controller.config import load_config
from plant_sim.hil.can_node import CanPlantNode
from plant_sim.model.driver import driver_step
from plant_sim.sim.engine import Plant


@pytest.fixture(scope="module")
def plant():
    return Plant.from_config(load_config().with_overrides({"sensors.plant_noise": False}))


def test_a_plant_stall_in_the_fault_matrix_rig_leaves_the_plant_on_the_loop_clock(plant):
    rig = Rig(load_config(), plant=plant)
    try:
        rig.run(WARMUP_CYCLES)
        ahead = rig.node.t - rig.now()
        rig.at(rig.k + 10, lambda r: setattr(r, "stall_left", 15))   # in the middle of a run of the loop
        rig.run(60)
        assert rig.node.t - rig.now() == pytest.approx(ahead, abs=1e-9), \
            f"the plant is {(rig.node.t - rig.now() - ahead) / rig.period:.0f} periods off the loop's clock"
    finally:
        rig.close()


class _Controller:
    """The controller side of a plant node's bus: current setpoints stamped with the controller's time
    (the bus keeps the stamps, as a receiver's kernel stamps a frame's arrival)."""

    def __init__(self, channel):
        self.bus = open_bus("virtual", channel, preserve_timestamps=True)
        self.drv = DriverAdapter(self.bus, FrameCodec(), i_max=1.6)
        assert self.drv.configure().ok and self.drv.activate().ok

    def send(self, t, I1, I2):
        self.drv.command(I1, I2, True)
        self.drv.write(t)


def _node(plant, bus_clock):
    ch = f"test-catch-up-{uuid.uuid4().hex[:8]}"
    ctrl = _Controller(ch)
    node = CanPlantNode(open_bus("virtual", ch), plant=plant)
    if bus_clock:
        node.set_bus_clock(0.0, 0.0, 1.0)   # the frames' stamps are node time
    node.start()
    return node, ctrl


def _commands(k):
    # chattering between 0 and Imax with a ramp on driver 2: the law's deceleration commands are like this
    return (1.6 if (k // 2 + k // 7) % 2 else 0.0), min(1.6, 0.01 * k)


def test_setpoints_received_during_a_stall_are_applied_in_the_periods_of_their_bus_times(plant):
    n, stall = (60, 80), 15
    runs = {}
    for name, bus_clock, stalls in (("on time", True, False), ("stalled", True, True), ("stalled, no bus clock", False, True)):
        node, ctrl = _node(plant, bus_clock)
        try:
            pending = 0
            for k in range(n[1]):
                ctrl.send(k * node.period, *_commands(k))   # the controller keeps its period
                if stalls and n[0] <= k < n[0] + stall:
                    pending += 1                           # the plant's process is descheduled
                    continue
                if pending:
                    node.catch_up(pending)
                    pending = 0
                node.step()
            runs[name] = (node.t, node.applied.copy(), node.X.copy(), node.stats())
        finally:
            node.bus.shutdown()
            ctrl.bus.shutdown()
    t, applied, X, _ = runs["on time"]
    ts, applied_s, X_s, stats = runs["stalled"]
    assert ts == pytest.approx(t, abs=1e-12)
    # the drivers took every setpoint in its own period: the stall changed nothing they or the ropes did
    assert np.array_equal(applied_s, applied) and np.array_equal(X_s, X)
    assert stats["caught_up_periods"] == stall and stats["bus_clock"]
    # without the bus clock the whole stall ran on the last setpoint received
    assert np.max(np.abs(runs["stalled, no bus clock"][1] - applied)) > 0.02


def test_a_setpoint_is_applied_from_the_first_step_at_or_after_its_bus_time_even_inside_a_period(plant):
    node, ctrl = _node(plant, True)
    try:
        P, dt = node.period, node.dt
        tau, rmax, imax = plant.cfg["actuator"]["tau1"], plant.cfg["actuator"]["r1max"], plant.cfg["actuator"]["Imax"]
        ctrl.send(0.0, 0.0, 0.0)
        node.step()
        t0 = node.t
        ctrl.send(t0 + 0.5e-3, 1.0, 0.0)       # arrives 0.5 ms into the next period: from its 3rd dt step
        node.step()
        assert 0.5e-3 / dt == pytest.approx(2.5)
        expected = driver_step(0.0, 1.0, P - 3 * dt, tau, rmax, imax)
        assert node.applied[0] == pytest.approx(expected, abs=1e-12) and node.stats()["mid_period_drains"] == 1
        # a frame stamped after the period's end (it came during the wake-up's latency) waits for the next
        t1 = node.t
        ctrl.send(t1 + P + 0.1e-3, 0.0, 0.0)
        node.step()
        I = node.applied[0]
        assert I == pytest.approx(driver_step(expected, 1.0, P, tau, rmax, imax), abs=1e-12)
        node.step()
        assert node.applied[0] == pytest.approx(driver_step(driver_step(I, 1.0, dt, tau, rmax, imax), 0.0, P - dt,
                                                            tau, rmax, imax), abs=1e-12)
    finally:
        node.bus.shutdown()
        ctrl.bus.shutdown()


def test_drivers_that_take_setpoints_only_at_the_period_start_apply_a_late_one_from_its_start(plant):
    # the comparison mode of benchmarks/bench_setpoint_timing.py: a setpoint 0.5 ms into the period acts
    # from the period's start, 0.6 ms early
    node, ctrl = _node(plant, True)
    node.take_at_bus_time = False
    try:
        a = plant.cfg["actuator"]
        ctrl.send(0.0, 0.0, 0.0)
        node.step()
        ctrl.send(node.t + 0.5e-3, 1.0, 0.0)
        node.step()
        assert node.applied[0] == pytest.approx(driver_step(0.0, 1.0, node.period, a["tau1"], a["r1max"], a["Imax"]),
                                                abs=1e-12)
        assert node.stats()["mid_period_drains"] == 0
    finally:
        node.bus.shutdown()
        ctrl.bus.shutdown()
