"""SocketCAN tests on vcan0 (marker ``vcan``): python-can ``socketcan`` through our adapters, kernel
acceptance filters, error frames and timeouts, and the cross-process service/plant runs.

They run natively where the host has vcan0, inside the VM on hosts without AF_CAN
(``tools/vcan-vm -- python -m pytest -m vcan tests/test_vcan_socketcan.py``; .ci/run does this), and are
skipped with the reason elsewhere. The VM is software-emulated (~30x slower than the host for Python), so
there the cross-process runs take turns in LOCK-STEP (one control period each; io_adapters/can/lockstep.py):
CI runs the adapter-level tests and the first seconds of the cycle with faults injected mid-trip
(a few minutes of emulation); the full 84 s cycle with every fault (~28 min) runs on request,
``tools/vcan-vm --full-cycle`` (docs/can-bus.md §10).
"""
from __future__ import annotations

import os
import socket
from pathlib import Path

import pytest

from tests import hil_helpers as hh

VM_TIME_SCALE = 30


def _vcan_reason() -> str | None:
    if not hasattr(socket, "AF_CAN"):
        return "this Python has no AF_CAN"
    if not Path("/sys/class/net/vcan0").exists():
        return ("no SocketCAN interface vcan0 on this host (kernel without vcan/AF_CAN here); "
                "run them in the VM: tools/vcan-vm -- python -m pytest -m vcan tests/test_vcan_socketcan.py")
    try:
        s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW)
        s.bind(("vcan0",))
        s.close()
    except OSError as exc:
        return f"cannot open a CAN_RAW socket on vcan0: {exc}"
    return None


_why = _vcan_reason()
pytestmark = [pytest.mark.vcan, pytest.mark.skipif(_why is not None, reason=_why or "")]

IN_VM = os.environ.get("HOIST_VCAN_VM") == "1"
# the emulated VM runs Python ~30x slower than the host: its cross-process runs are time-scaled
# (docs/can-bus.md §10, "Time scale in the VM")
TIME_SCALE = float(os.environ.get("HOIST_HIL_TIME_SCALE", str(VM_TIME_SCALE) if IN_VM else "1"))
SEGMENT = os.environ.get("HOIST_VCAN_SEGMENT") == "1"
# set by tools/vcan-vm --full-cycle: the full cycle with every fault, in lock-step (~28 min in the VM)
FULL_CYCLE = os.environ.get("HOIST_VCAN_FULL_CYCLE") == "1"
_COVERED = ("in the VM the lock-step runs with the mid-trip fault schedule cover this (each cross-process run "
            "costs minutes of emulated start-up)")
_ON_REQUEST = ("the full cycle with every fault takes ~28 min in the VM: run it with tools/vcan-vm --full-cycle "
               "(docs/can-bus.md §10)")
# the lock-step segment: the first seconds of the cycle with a fault mid-trip that only the SocketCAN
# stack delivers as such (a bus-off error frame, restarted 0.3 s later; the kernel's CAN_RAW_ERR_FILTER
# path). Short because every period costs ~34 ms of emulation, and each process ~1 min of start-up.
SEGMENT_FAULTS = [f for f in hh.FAULTS if f[0]["fault"] == "error_frame"]
SEGMENT_T_FIRST = 1.0
SEGMENT_SECONDS = 2.1    # the schedule's end (1.3 s) + 0.8 s to re-arm, as hh.schedule_seconds
_SCALED = " (TIME-SCALED: not a real-time run)" if TIME_SCALE != 1 else ""


@pytest.fixture
def buses():
    from io_adapters.can import open_bus

    opened = []

    def make():
        b = open_bus("socketcan", "vcan0")
        opened.append(b)
        return b
    yield make
    for b in opened:
        b.shutdown()


def test_socketcan_bus_is_opened_with_kernel_filters(buses):
    b = buses()
    assert b.interface == "socketcan" and b.kernel_filters
    assert b.stats()["channel"] == "vcan0"


def test_plant_frames_reach_the_service_adapters_over_vcan_and_setpoints_drive_the_plant_drivers(buses):
    from io_adapters.can import DriverAdapter, FrameCodec, SensorAdapter
    from controller.config import load_config
    from plant_sim.hil.can_node import CanPlantNode
    from plant_sim.model import galerkin as gk

    node = CanPlantNode(buses(), load_config())
    codec = FrameCodec()
    sens = SensorAdapter(buses(), codec)
    drv = DriverAdapter(sens.bus, codec, i_max=2.0)
    for a in (sens, drv):
        assert a.configure().ok and a.activate().ok

    class M:
        pass
    m = M()
    node.start()
    flags = None
    for k in range(100):
        now = k * node.period
        _wait_for_frames(sens, now)
        flags = sens.fill(m, now)
        drv.command(0.8, 0.6)
        drv.write(now)
        node.step()
    _wait_for_frames(sens, 100 * node.period)
    flags = sens.fill(m, 100 * node.period)
    assert flags == 0
    assert abs(m.T1 - node.sample[gk.R_T1]) <= 0.1 + 5 * node.noise_std[0]
    assert abs(m.T2 - node.sample[gk.R_T2]) <= 0.1 + 5 * node.noise_std[1]
    assert node.fresh == [True, True] and node.command.tolist() == pytest.approx([0.8, 0.6], abs=1e-4)
    assert sens.bus.stats()["rx_errors"] == 0 and sens.bus.stats()["rx_filtered"] == 0  # the kernel filtered


def _wait_for_frames(sens, now, n_min=1, timeout_s=2.0):
    """Drain until at least n_min frames arrived (socketcan delivery is asynchronous); bounded."""
    import select
    got = 0
    fd = sens.bus.bus.fileno()
    while got < n_min:
        r, _, _ = select.select([fd], [], [], timeout_s)
        if not r:
            break
        before = sens.bus.rx_frames
        sens.read(now)
        got += sens.bus.rx_frames - before
    sens.read(now)


def test_kernel_acceptance_filter_passes_our_ids_and_error_frames_and_drops_others(buses):
    import can
    import select

    from io_adapters.can import FrameCodec, SensorAdapter

    codec = FrameCodec()
    sens = SensorAdapter(buses(), codec)
    assert sens.configure().ok and sens.activate().ok
    raw = buses().bus
    raw.send(can.Message(arbitration_id=0x7FF, data=b"\x01\x02", is_extended_id=False))   # not ours
    raw.send(can.Message(arbitration_id=0x300, data=b"\x00" * 8, is_extended_id=False))   # not ours
    err = can.Message(arbitration_id=0x040, is_error_frame=True, data=bytes(8), is_extended_id=False)  # bus-off
    raw.send(err)
    fd = sens.bus.bus.fileno()
    assert select.select([fd], [], [], 2.0)[0], "nothing arrived"
    assert sens.bus.poll() is None            # only the error frame was delivered, and it is consumed
    st = sens.bus.stats()
    assert st["rx_frames"] == 0 and st["rx_filtered"] == 0    # the kernel dropped 0x7FF and 0x300
    assert st["error_frames"] == 1 and st["bus_state"] == "bus_off"
    raw.send(can.Message(arbitration_id=0x100, is_error_frame=True, data=bytes(8), is_extended_id=False))
    assert select.select([fd], [], [], 2.0)[0]
    assert sens.bus.poll() is None and sens.bus.bus_state == "error_active"    # restarted


def test_silent_sensors_become_stale_and_corrupted_frames_are_rejected_over_vcan(buses):
    from io_adapters.can import IN_REJECTED, IN_STALE, FrameCodec, SensorAdapter
    from controller.config import load_config
    from plant_sim.hil.can_node import CanPlantNode

    node = CanPlantNode(buses(), load_config())
    sens = SensorAdapter(buses(), FrameCodec())
    assert sens.configure().ok and sens.activate().ok

    class M:
        pass
    m = M()
    node.start()
    for k in range(10):
        node.step()
        _wait_for_frames(sens, (k + 1) * node.period)
    assert sens.fill(m, 10 * node.period) & IN_STALE == 0
    # the plant goes silent: after 3 cycles (6 ms) the sensor signals are stale
    assert sens.fill(m, 10 * node.period + 0.0065) & IN_STALE
    node.injector.corrupt_crc("LC1_Tension", count=1)
    node.step()
    _wait_for_frames(sens, 11 * node.period)
    assert sens.fill(m, 11 * node.period) & IN_REJECTED
    assert sens.codec.rejects["crc"] == 1


@pytest.mark.skipif(IN_VM, reason=_COVERED)
def test_every_injected_fault_is_reported_by_the_service_process_over_vcan(tmp_path):
    cfg = hh.hil_config(tmp_path, "socketcan", "vcan0")
    sched, windows = hh.fault_schedule(tmp_path / "faults.json")
    doc = hh.run_hil(cfg, netns=False, seconds=hh.schedule_seconds(windows), schedule=sched, ack_every=0.1,
                     time_scale=TIME_SCALE, timeout=3000.0)
    print(f"over socketcan:vcan0, time scale x{TIME_SCALE:g}{_SCALED}")
    seen = hh.check_faults(doc, windows)
    assert [f for f, _ in seen] == [e["fault"] for e, _ in hh.FAULTS]


@pytest.mark.skipif(IN_VM and not SEGMENT, reason=_COVERED)
def test_service_and_plant_processes_hoist_over_vcan_with_eta_below_the_limit(tmp_path):
    """The fault-free full cycle natively; in the VM (HOIST_VCAN_SEGMENT=1 only) the first 8 s of the
    cycle at the VM time scale -- the full cycle there runs in lock-step with the mid-trip faults."""
    cfg = hh.hil_config(tmp_path, "socketcan", "vcan0")
    seconds = None if not IN_VM else 8.0
    doc = hh.run_hil(cfg, netns=False, seconds=seconds, time_scale=TIME_SCALE, ack_every=0.1, timeout=6000.0)
    print(f"over socketcan:vcan0, {'full cycle' if seconds is None else f'first {seconds:g} s of the cycle'}, "
          f"time scale x{TIME_SCALE:g}{_SCALED}")
    rec = hh.check_full_cycle(doc)
    assert rec["periods"] == (42000 if seconds is None else int(seconds * 500))


def test_the_first_seconds_of_the_cycle_in_lock_step_over_vcan_keep_eta_below_the_limit_and_report_the_faults_injected_mid_trip(
        tmp_path):
    """The service and plant processes over socketcan:vcan0 in LOCK-STEP for the first 2.1 s of the
    cycle, with a bus-off error frame at 1.0 s (restarted at 1.3 s): reported on the PLC frame with an
    expected reason and decoded by the service, the interlock armed before it and re-armed after it,
    |eta| < 0.1 on the plant's true record, every period's turn taken without a timeout."""
    doc = hh.run_cycle_with_faults(tmp_path, "socketcan", "vcan0", netns=False, time_scale=10.0 if IN_VM else 1.0,
                                   timeout=1200.0, lockstep=True, seconds=SEGMENT_SECONDS,
                                   t_first=SEGMENT_T_FIRST, faults=SEGMENT_FAULTS)
    print(f"over socketcan:vcan0, first {SEGMENT_SECONDS:g} s of the cycle with "
          f"{', '.join(e['fault'] for e, _ in SEGMENT_FAULTS)} mid-trip, LOCK-STEP (not a real-time run); "
          f"service ready after {doc['service_ready_s']:.0f} s, wall {doc['wall_s']:.0f} s")


@pytest.mark.skipif(IN_VM and not FULL_CYCLE, reason=_ON_REQUEST)
def test_a_full_hoisting_cycle_over_vcan_keeps_eta_below_the_limit_and_every_fault_injected_mid_trip_is_reported(
        tmp_path):
    """The service and plant processes over socketcan:vcan0 for the whole 84 s cycle, with the fault
    schedule (every fault of the injection API) at constant speed from 30 s: each fault on the PLC frame
    with an expected reason, the interlock re-armed after each, no other FAULT or TRIP, |eta| < 0.1 on the
    plant's true record. In the VM the two processes run in LOCK-STEP (one control period each, in turn;
    io_adapters/can/lockstep.py): no fixed time scale is both fast enough for CI and slow enough for the
    emulated CPUs (x10 gave overrun bursts, x30 takes 42 min)."""
    doc = hh.run_cycle_with_faults(tmp_path, "socketcan", "vcan0", netns=False, time_scale=TIME_SCALE if not IN_VM else 10.0,
                                   timeout=5400.0, lockstep=IN_VM)
    mode = "LOCK-STEP (not a real-time run)" if IN_VM else f"time scale x{TIME_SCALE:g}{_SCALED}"
    print(f"over socketcan:vcan0, full cycle with mid-trip faults, {mode}; service ready after "
          f"{doc['service_ready_s']:.0f} s, wall {doc['wall_s']:.0f} s; plant {doc['plant']['run']}")
