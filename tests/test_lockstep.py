"""Lock-step HIL synchronisation (io_adapters/can/lockstep.py, controller/timescale.LockstepClock,
plant_sim/hil.run_lockstep) on python-can's in-process virtual bus."""
from __future__ import annotations

import threading
import uuid

import can
import pytest

from controller.runtime.timescale import LockstepClock
from io_adapters.can.lockstep import ACK_ID, TICK_ID, LockstepChannel
from plant_sim.hil.schedule import run_lockstep


@pytest.fixture
def pair():
    ch = f"lockstep-{uuid.uuid4().hex[:8]}"
    plant = LockstepChannel("virtual", ch, send_id=TICK_ID, wait_id=ACK_ID)
    service = LockstepChannel("virtual", ch, send_id=ACK_ID, wait_id=TICK_ID)
    plant.ch = ch
    yield plant, service
    plant.close()
    service.close()


def test_each_side_waits_for_the_other_and_ignores_foreign_frames(pair):
    plant, service = pair
    other = can.Bus(interface="virtual", channel=plant.ch, ignore_config=True)
    other.send(can.Message(arbitration_id=0x100, is_extended_id=False, data=b"\x00" * 8))   # a sensor frame
    assert service.wait(0.01) is False      # not the plant's tick
    other.shutdown()
    plant.signal()
    assert service.wait(1.0) is True and service.peer_seq == 0
    service.signal()
    assert plant.wait(1.0) is True and plant.peer_seq == 0
    assert (plant.timeouts, service.timeouts) == (0, 1)


def test_a_wait_without_the_peer_times_out_and_is_counted(pair):
    plant, service = pair
    assert service.wait(0.01) is False and service.timeouts == 1
    service.signal()                        # the service's own frame does not satisfy its own wait
    assert service.wait(0.01) is False and service.timeouts == 2


def test_frames_queued_by_a_desynchronised_peer_are_consumed_in_one_wait(pair):
    plant, service = pair
    for _ in range(3):
        plant.signal()
    assert service.wait(1.0) is True and service.received == 3 and service.peer_seq == 2
    assert service.wait(0.01) is False      # nothing left over to run ahead on


def test_ids_must_be_two_different_standard_ids():
    with pytest.raises(ValueError, match="two different 11-bit IDs"):
        LockstepChannel("virtual", "x", send_id=0x7E0, wait_id=0x7E0)
    with pytest.raises(ValueError, match="unknown CAN interface 'nope'"):
        LockstepChannel("nope", "x", send_id=0x7E0, wait_id=0x7E1)


class _FakeNode:
    period = 0.002

    def __init__(self):
        self.started = False
        self.steps = 0

    def start(self):
        self.started = True

    def step(self):
        self.steps += 1


def test_plant_and_service_loop_clock_take_turns_one_period_each(pair):
    plant_chan, service_chan = pair
    clock = LockstepClock(service_chan, timeout_s=5.0)
    node = _FakeNode()
    seen = []
    period_ns = 2_000_000

    def service_loop():
        # the service side of the loop: one cycle per plant period, loop time on the period grid
        for k in range(1, 11):
            seen.append((clock.now_ns(), node.steps))
            assert clock.sleep_until(k * period_ns) == k * period_ns

    th = threading.Thread(target=service_loop)
    th.start()
    r = run_lockstep(node, 0.02, plant_chan, timeout_s=5.0)
    th.join(10.0)
    assert r["periods"] == 10 and node.steps == 10 and r["lockstep"]["timeouts"] == 0
    # every service cycle k saw the plant after exactly k steps (strict alternation)
    assert seen == [(k * period_ns, k) for k in range(10)]
    assert service_chan.timeouts == 0
