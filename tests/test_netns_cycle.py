"""Fast path of the cross-process HIL tests: `hoistctl run` and `hoistctl plant` as two processes over
python-can udp_multicast inside a network namespace the test creates (unshare -n, loopback up, a
multicast route on lo), in real time. The same checks run over SocketCAN in tests/test_vcan_socketcan.py."""
from __future__ import annotations

import pytest

from tests import hil_helpers as hh

_why = hh.netns_available()
pytestmark = pytest.mark.skipif(_why is not None, reason=f"network namespace fast path: {_why}")

GROUP = "239.74.163.2"


@pytest.mark.slow
def test_service_and_plant_processes_run_a_full_hoisting_cycle_over_udp_multicast_with_eta_below_the_limit(tmp_path):
    cfg = hh.hil_config(tmp_path, "udp_multicast", GROUP)
    doc = hh.run_hil(cfg, netns=True, ack_every=0.1, timeout=600.0)
    rec = hh.check_full_cycle(doc)
    assert rec["periods"] == 42000   # one full cycle of 84 s at 500 Hz, every period integrated


@pytest.mark.slow
def test_every_injected_fault_is_reported_on_the_plc_frame_and_counted_by_the_service_over_udp_multicast(tmp_path):
    cfg = hh.hil_config(tmp_path, "udp_multicast", GROUP)
    sched, windows = hh.fault_schedule(tmp_path / "faults.json")
    doc = hh.run_hil(cfg, netns=True, seconds=hh.schedule_seconds(windows), schedule=sched, ack_every=0.1,
                     timeout=300.0)
    seen = hh.check_faults(doc, windows)
    assert [f for f, _ in seen] == [e["fault"] for e, _ in hh.FAULTS]


@pytest.mark.slow
def test_a_lock_step_run_over_udp_multicast_takes_turns_period_by_period_with_the_same_checks(tmp_path):
    # the mode the emulated vcan VM runs the full cycle in (tests/test_vcan_socketcan.py); 4 s of the cycle
    cfg = hh.hil_config(tmp_path, "udp_multicast", GROUP)
    doc = hh.run_hil(cfg, netns=True, seconds=4.0, ack_every=0.1, timeout=300.0, lockstep=True)
    rec = hh.check_full_cycle(doc)
    assert rec["periods"] == 2000 and doc["lockstep"] is True
    ls = doc["plant"]["run"]["lockstep"]
    assert ls["timeouts"] == 0 and ls["received"] == 2000, ls
    assert doc["service"]["lockstep"]["peer_seq"] == 2000   # the service saw every period's tick
    assert doc["service"]["loop"]["overruns"] == 0           # loop time advances one period per turn
