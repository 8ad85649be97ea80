"""hoistctl soak: the long-run harness (service + CAN plant + telemetry), its trip sequencing and report."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from controller.bench.demo import build_demo
from controller.service.hoist import PHASE_IDLE
from controller.bench.soak import SoakComponents, rss_kb
from plant_sim.model import galerkin as gk
from controller.config import load_config

from tests.telemetry_helpers import free_port, write_config

ROOT = Path(__file__).resolve().parent.parent


def test_rss_is_read_from_proc_and_is_plausible():
    kb = rss_kb()
    assert 10_000 < kb < 20_000_000


def test_soak_components_run_the_next_trip_from_the_loading_station_after_rest_and_idle():
    cfg = load_config()
    period = 1.0 / cfg["service"]["control_rate_hz"]
    trip, rest, idle = 150, 50, 20
    seen = []

    class Probe(SoakComponents):
        def write(self):
            super().write()
            seen.append((self.node.trip_time, self.service.m.phase, self.node.enabled[0]))

    demo = build_demo(cfg, realtime=False, telemetry=False,
                      components=lambda s, n, p: Probe(s, n, period, trip, rest, idle))
    try:
        demo.loop.configure()
        demo.loop.activate()
        comp = demo.comp
        demo.loop.run(max_cycles=trip + rest + idle + 10)
        assert comp.trips_started == 2
        done = comp.take_finished_trip()
        assert done is not None and done[0] == 1
        first = done[1]
        assert first.shape == (trip + 1, gk.N_REC)
        assert comp.take_finished_trip() is None          # handed over once
        assert abs(first[-1, gk.R_T] - trip * period) < 1e-9
        # the node's bus clock ran on; the second trip's profile time restarted below zero (idle)
        assert abs(demo.node.t - (trip + rest + idle + 9) * period) < 1e-9   # cycle 0 only transmits
        assert abs(demo.node.trip_time - 9 * period) < 1e-9
        # the service saw the loading-station rest as IDLE frames, and the drivers stayed enabled across
        idle_phases = [ph for tt, ph, _ in seen if -idle * period < tt < 0]
        assert idle_phases and set(idle_phases) == {PHASE_IDLE}
        assert all(en for tt, _, en in seen[5:])
        assert demo.loop.faults == 0
        assert demo.service.interlock.name in ("OK", "WARN")
    finally:
        demo.close()


def test_a_short_soak_reports_memory_loop_interlock_and_telemetry_figures(tmp_path):
    out = tmp_path / "soak.json"
    cfg = write_config(tmp_path, free_port())   # a private loopback telemetry endpoint
    r = subprocess.run([sys.executable, "-m", "controller.cli", "soak", "--config", str(cfg), "--minutes", "0.1",
                        "--sample", "2", "--out", str(out), "--json"], capture_output=True, text=True, cwd=ROOT,
                       timeout=300)
    assert r.returncode in (0, 3), r.stderr
    doc = json.loads(r.stdout)
    # the verdict: PASS, or FAIL (exit 3) only for what a starved loop on this shared machine latches
    assert doc["verdict"] in ("PASS", "FAIL") and doc["eta_max_at_s"] >= 0.0
    assert (r.returncode == 0) == (doc["verdict"] == "PASS")
    if doc["verdict"] == "FAIL":
        # the plant does not wait for a stalled loop: a stall longer than the drivers' setpoint timeout is
        # reported by the drivers themselves (driver_fault), as on a hoist
        assert doc["interlock"]["worst_reason"] in ("overrun_burst", "driver_fault"), doc["failures"]
        assert doc["loop"]["overruns"] > 0, doc["failures"]
    assert json.loads(out.read_text()) == doc
    assert doc["cycles"] > 0 and doc["trips_started"] == 1
    assert {"start", "after_warmup", "end", "max", "growth_after_warmup", "slope_after_warmup_less_harness",
            "harness_kb_end"} <= set(doc["rss_kb"])
    assert all(s["harness_kb"] >= 0.0 for s in doc["samples"])
    assert len(doc["samples"]) >= 3 and all(s["rss_kb"] > 0 for s in doc["samples"])
    assert {"overruns", "skipped_periods", "faults", "step_p99_us", "wake_p99_us"} <= set(doc["loop"])
    assert doc["loop"]["faults"] == 0
    assert doc["telemetry"]["published"] > 0
    # healthy plant and inputs: OK/WARN -- unless this shared machine starved the loop, which the service
    # must then report as what it is (a burst of overruns), never as a plant or input fault
    il = doc["interlock"]
    assert il["state"] in ("OK", "WARN") or il["reason"] == "overrun_burst", il


def test_soak_rejects_a_non_positive_duration():
    r = subprocess.run([sys.executable, "-m", "controller.cli", "soak", "--minutes", "0"], capture_output=True,
                       text=True, cwd=ROOT, timeout=60)
    assert r.returncode == 2 and "--minutes = 0.0: must be > 0" in r.stderr


def test_the_harness_records_are_measured_with_everything_they_hold():
    from controller.bench.soak import deep_size_kb

    rec = {"J_eta_max": 0.07, "limits": {"gate_kN": 36.0}, "series": np.zeros(1024)}
    shared = [rec, rec]                      # one record referred to twice is counted once
    assert deep_size_kb(shared) == pytest.approx(deep_size_kb([rec]) + 8 / 1024, abs=0.01)
    assert deep_size_kb([rec]) > 1024 * 8 / 1024   # the array's 8 kB buffer included
