"""Months of uptime: the soak report's RSS slope after warm-up, and the harness's own records bounded so a
long soak measures the service, not its own bookkeeping (controller/bench/soak.py)."""
from __future__ import annotations

import pytest

from controller.bench import soak

pytestmark = pytest.mark.hostile


def test_the_rss_slope_is_the_least_squares_slope_of_the_last_half_in_kb_per_minute():
    # 20 min sampled every 10 s: a warm-up step of 50 MB in the first minute, then 3 kB/min plus a
    # +-40 kB sawtooth (allocator noise) whose mean over the window is zero
    samples = [{"t_s": 10.0 * i, "rss_kb": (400_000 if i < 6 else 450_000) + 3.0 * (10.0 * i / 60.0)
                + (40 if i % 2 else -40)} for i in range(121)]
    got = soak.rss_slope_kb_per_min(samples)
    assert got["n"] == 61 and got["window_s"] == 600.0
    assert got["kb_per_min"] == pytest.approx(3.0, abs=0.3)     # the warm-up step is outside the window
    assert soak.rss_slope_kb_per_min(samples[:2])["kb_per_min"] is None


def test_the_harness_keeps_a_bounded_number_of_trip_records(monkeypatch):
    from controller.bench.demo import build_demo
    from controller.config import load_config

    monkeypatch.setattr(soak, "MAX_TRIPS", 3)
    cfg = load_config()
    period = 1.0 / cfg["service"]["control_rate_hz"]
    demo = build_demo(cfg, realtime=False, telemetry=False,
                      components=lambda s, n, p: soak.SoakComponents(s, n, period, 20, 5, 5))
    try:
        comp = demo.comp
        for k in range(10):                  # what the sampler does with every finished trip
            comp.trips_reported += 1
            comp.trip_results.append({"trip": comp.trips_reported})
        assert [t["trip"] for t in comp.trip_results] == [8, 9, 10] and comp.trips_reported == 10
    finally:
        demo.close()
