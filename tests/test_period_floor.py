"""benchmarks/period_floor.py records the service's own bus traffic per period and replays exactly it."""
from __future__ import annotations

import sys
from pathlib import Path

from controller.bench.demo import build_demo
from controller.config import load_config

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
import period_floor  # noqa: E402


def test_the_floor_recording_holds_the_frames_the_service_received_and_sent_in_every_timed_period():
    cfg = load_config()
    demo = build_demo(cfg, realtime=False, telemetry=False, nrec=1, interface="virtual")
    period_ns = int(round(1e9 / cfg["service"]["control_rate_hz"]))
    demo.loop.configure()
    demo.loop.activate()
    node = demo.node
    node.start()
    try:
        traffic = period_floor.record(demo, node.step, 60, 10, period_ns)
    finally:
        demo.close()
    assert len(traffic) == 60
    every = {0x100, 0x101, 0x110, 0x111, 0x120}      # load cells, displacements, encoder: every period
    for rx, tx, empty in traffic:
        assert every <= {m.arbitration_id for m in rx}
        assert {0x20, 0x21} <= {m.arbitration_id for m in tx}   # both current set-points every period
        assert empty == 1                                    # one receive finds the queue empty: the drain's end
    status = sum(m.arbitration_id in (0x200, 0x201) for rx, _, _ in traffic for m in rx)
    assert status == 2 * 60 // 5                              # the driver status frames, every 10 ms
    floor = period_floor.replay(traffic, "test-period-floor")
    assert floor["rx_per_period"] == round(sum(len(rx) for rx, _, _ in traffic) / 60, 2)
    assert floor["tx_per_period"] == round(sum(len(tx) for _, tx, _ in traffic) / 60, 2)
    assert 0.0 < floor["p50_us"] <= floor["p99_us"]
