"""Fast path of the cross-process HIL tests: `hoistctl run` and `hoistctl plant` as two processes over
python-can udp_multicast inside a network namespace the test creates (unshare -n, loopback up, a
multicast route on lo). The full cycle runs in LOCK-STEP (one control period each, in turn), so its
outcome does not depend on how loaded the machine is; the real-time full cycle is a benchmark
(benchmarks/bench_netns_cycle.py: its pass rate on a shared machine). The same checks run over SocketCAN
in tests/test_vcan_socketcan.py."""
from __future__ import annotations

import pytest

from tests import hil_helpers as hh

_why = hh.netns_available()
pytestmark = pytest.mark.skipif(_why is not None, reason=f"network namespace fast path: {_why}")

GROUP = "239.74.163.2"


@pytest.mark.long     # ~3 min; CI runs the faults below over the same path and the full cycle in-process
def test_a_full_hoisting_cycle_in_lock_step_over_udp_multicast_keeps_eta_below_the_limit_and_reports_every_fault_injected_mid_trip(
        tmp_path):
    doc = hh.run_cycle_with_faults(tmp_path, "udp_multicast", GROUP, netns=True, time_scale=1.0, timeout=900.0,
                                   lockstep=True)
    print(f"over udp_multicast in a netns, full cycle with mid-trip faults, LOCK-STEP (not a real-time run); "
          f"wall {doc['wall_s']:.0f} s")


@pytest.mark.slow
def test_every_injected_fault_is_reported_on_the_plc_frame_and_counted_by_the_service_over_udp_multicast(tmp_path):
    cfg = hh.hil_config(tmp_path, "udp_multicast", GROUP)
    sched, windows = hh.fault_schedule(tmp_path / "faults.json")
    doc = hh.run_hil(cfg, netns=True, seconds=hh.schedule_seconds(windows), schedule=sched, ack_every=0.1,
                     timeout=300.0)
    seen = hh.check_faults(doc, windows)
    assert [f for f, _ in seen] == [e["fault"] for e, _ in hh.FAULTS]
