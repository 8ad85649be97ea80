#!/usr/bin/env python3
"""Control-loop cost of Zenoh telemetry: loop step p99 with telemetry on vs off at 500 Hz, side by side.

One process runs the real HoistService (observer + pipeline + interlock) behind the runtime's
ControlLoop on the monotonic clock at --rate Hz (default 500), fed by an in-memory ServiceIO (static
tensions + seeded noise; no CAN, no plant, so the figure is the service's own cycle). Runs of --seconds
alternate telemetry OFF / ON for --pairs pairs (order swapped every other pair). Per cycle the
benchmark records the loop's step
(read start .. write end, the runtime's own measurement: when the command is out) and, separately, the
duration of the publish hook (the TelemetryTap filling its record and try-submitting it; it runs after
write, 0 when off). The publisher thread's GIL/CPU competition shows up in the steps of the ON runs.
A subscriber runs in another process (`hoistctl monitor --json`) connected over loopback, as an
operator's would.

Prints one JSON object: {"p99_on_us", "p99_off_us", "ratio", "delivered_pct", ...}: p99_on/off = median over
pairs of the per-run step p99; ratio = median over pairs of p99_on / p99_off; delivered_pct = state samples
the subscriber received / samples the tap offered during the ON runs; "pooled_p99_on/off_us": p99 over all
cycles of all ON / OFF runs. --rt runs the loop thread SCHED_FIFO as deployed. Targets: ratio <= 1.05, delivered
>= 99.9 %. Also "cycle_p99_on_us" / "cycle_p99_off_us" / "cycle_ratio": the same with the publish hook's
time added to each cycle's step (the whole per-cycle CPU budget telemetry costs the loop thread), and
"publish_p50_us" / "publish_p99_us". The machine may be shared: compare pairs, not single runs.
"""
from __future__ import annotations

import argparse
import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from controller.runtime import ControlLoop, LoopComponents, LoopConfig, MonotonicClock  # noqa: E402
from controller.service.hoist import HoistService  # noqa: E402
from controller.service.ports import Measurement, ServiceIO  # noqa: E402
from controller.service.telemetry_tap import TelemetryTap  # noqa: E402
from io_adapters.telemetry import TelemetryPublisher, zenoh_config  # noqa: E402
from controller.config import load_config  # noqa: E402
from plant_sim.sim.engine import Plant  # noqa: E402


class StaticIO(ServiceIO):
    """Static rope tensions with seeded load-cell noise from a preallocated table (no allocation)."""

    def __init__(self, cfg, n: int = 4096, seed: int = 1) -> None:
        st = Plant.from_config(cfg).statics
        rng = np.random.default_rng(seed)
        sd = cfg["sensors"]["load_cell_fs"] * cfg["sensors"]["load_cell_noise_fs"]
        self.T1 = (st.T1s + sd * rng.standard_normal(n)).tolist()
        self.T2 = (st.T2s + sd * rng.standard_normal(n)).tolist()
        self.k = 0
        self.n = n
        self.I = 0.0

    def read(self, now_s: float, m: Measurement) -> None:
        k = self.k
        self.k = k + 1 if k + 1 < self.n else 0
        m.T1 = self.T1[k]
        m.T2 = self.T2[k]
        m.I1 = m.I2 = self.I

    def write_setpoints(self, I1: float, I2: float, enable: bool) -> None:
        self.I = I1

    def write_status(self, *args, **kw) -> None:
        pass


class Bench(LoopComponents):
    """The service's phases as instance attributes; ``publish`` records step + publish-hook time."""

    def __init__(self, service: HoistService, tap: TelemetryTap, ncap: int) -> None:
        self.read = service.read
        self.update = service.update
        self.enforce_limits = service.enforce_limits
        self.write = service.write
        self.failsafe = service.failsafe
        self.on_activate = service.on_activate
        self.tap = tap
        self.on = False
        self.step = np.zeros(ncap, dtype=np.int64)
        self.pub = np.zeros(ncap, dtype=np.int64)
        self.i = 0

    def read(self): ...  # noqa: E704  (shadowed by the instance attributes)
    def update(self, t_ns, periods): ...  # noqa: E704
    def enforce_limits(self): ...  # noqa: E704
    def write(self): ...  # noqa: E704
    def failsafe(self): ...  # noqa: E704

    def publish(self, sample) -> None:
        d = 0
        if self.on:
            t0 = time.perf_counter_ns()
            self.tap.publish(sample)
            d = time.perf_counter_ns() - t0
        i = self.i
        if i < len(self.step):
            self.step[i] = sample.step_ns
            self.pub[i] = d
            self.i = i + 1


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON object")
    ap.add_argument("--rate", type=float, default=500.0, help="loop rate [Hz] (default 500)")
    ap.add_argument("--seconds", type=float, default=2.0, help="length of each run [s] (default 2)")
    ap.add_argument("--pairs", type=int, default=10, help="OFF/ON pairs (default 10)")
    ap.add_argument("--rt", action="store_true", help="loop thread SCHED_FIFO --priority + gc freeze, as deployed "
                    "(the publisher and Zenoh threads stay SCHED_OTHER)")
    ap.add_argument("--priority", type=int, default=45, help="--rt priority (default 45, as config/hoist.toml)")
    ap.add_argument("--no-subscriber", action="store_true", help="no subscriber process (delivered_pct null)")
    a = ap.parse_args()
    if not (a.rate > 0 and a.seconds > 0 and a.pairs >= 1):
        ap.error("--rate and --seconds must be > 0, --pairs >= 1")

    cfg = load_config()
    site, unit = cfg["service"]["site"], cfg["service"]["unit"]
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    clock = MonotonicClock()
    t0 = clock.now_ns()
    service = HoistService(cfg, StaticIO(cfg), lambda: (clock.now_ns() - t0) / 1e9)
    pub = TelemetryPublisher(site, unit, zenoh_config("peer", listen=[ep]), capacity=cfg["telemetry"]["queue_capacity"])
    tap = TelemetryTap(pub, service, config_hash=cfg.hash)
    ncycles = int(round(a.rate * a.seconds))
    comp = Bench(service, tap, ncycles + 16)
    loop = ControlLoop(comp, clock=clock, config=LoopConfig(rate_hz=a.rate))
    tap.loop = loop   # not bind(): the benchmark closes the publisher itself, after all runs

    mon = None
    if not a.no_subscriber:
        mon = subprocess.Popen([sys.executable, "-m", "controller.cli", "monitor", "--connect", ep, "--site", site,
                                "--unit", unit, "--json", "--interval", "3600"], stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True, cwd=ROOT)
        if not pub.wait_for_subscriber(60.0):
            mon.kill()
            print(json.dumps({"error": "subscriber did not connect within 60 s"}))
            return 1

    rt_report = None
    rt = None
    if a.rt:   # after the publisher/Zenoh threads exist, so only this (the loop) thread is SCHED_FIFO
        from controller.runtime.rt_setup import RealtimeSetup
        rt = RealtimeSetup(priority=a.priority, lock_memory=False)
        rt_report = [list(r) for r in rt.apply()]
    loop.configure()
    runs = []
    pooled = {False: [], True: []}
    try:
        for pair in range(a.pairs):
            for on in ((False, True) if pair % 2 == 0 else (True, False)):   # alternate the order: no bias
                comp.on = on
                comp.i = 0
                loop.activate()
                reason = loop.run(max_cycles=ncycles)
                step = comp.step[:comp.i] / 1e3   # us
                pubd = comp.pub[:comp.i] / 1e3
                cyc = step + pubd
                pooled[on].append(step.copy())
                runs.append({"pair": pair, "telemetry": on, "p99_us": float(np.percentile(step, 99)),
                             "p50_us": float(np.percentile(step, 50)), "max_us": float(step.max()),
                             "cycle_p99_us": float(np.percentile(cyc, 99)),
                             "cycle_p50_us": float(np.percentile(cyc, 50)),
                             "publish_p50_us": float(np.percentile(pubd, 50)) if on else 0.0,
                             "publish_p99_us": float(np.percentile(pubd, 99)) if on else 0.0,
                             "cycles": int(comp.i), "overruns": loop.overruns, "stop_reason": reason})
        # let the publisher thread drain before counting deliveries (bounded wait)
        end = time.monotonic() + 10.0
        while len(pub.slot) and time.monotonic() < end:
            time.sleep(0.01)
        received = None
        if mon is not None:
            time.sleep(0.5)   # in-flight samples on the loopback link
            mon.send_signal(signal.SIGINT)
            out, err = mon.communicate(timeout=60)
            summary = json.loads(out.strip().splitlines()[-1])
            received = summary["samples"]["received"]
    finally:
        if rt is not None:
            rt.restore()
        counters = pub.counters()
        pub.close()
        if mon is not None and mon.poll() is None:
            mon.kill()
    on_runs = sorted((r for r in runs if r["telemetry"]), key=lambda r: r["pair"])
    off_runs = sorted((r for r in runs if not r["telemetry"]), key=lambda r: r["pair"])
    ratios = [on_r["p99_us"] / off_r["p99_us"] for on_r, off_r in zip(on_runs, off_runs)]
    cratios = [on_r["cycle_p99_us"] / off_r["cycle_p99_us"] for on_r, off_r in zip(on_runs, off_runs)]
    med = lambda runs_, k: float(np.median([r[k] for r in runs_]))  # noqa: E731
    doc = {
        "p99_on_us": float(np.median([r["p99_us"] for r in on_runs])),
        "p99_off_us": float(np.median([r["p99_us"] for r in off_runs])),
        "ratio": float(np.median(ratios)),
        "delivered_pct": None if received is None else 100.0 * received / tap.offered,
        "ratio_per_pair": ratios,
        "pooled_p99_on_us": float(np.percentile(np.concatenate(pooled[True]), 99)),
        "pooled_p99_off_us": float(np.percentile(np.concatenate(pooled[False]), 99)),
        "rt": a.rt, "rt_setup": rt_report,
        "cycle_p99_on_us": med(on_runs, "cycle_p99_us"), "cycle_p99_off_us": med(off_runs, "cycle_p99_us"),
        "cycle_ratio": float(np.median(cratios)), "cycle_ratio_per_pair": cratios,
        "step_p50_on_us": med(on_runs, "p50_us"), "step_p50_off_us": med(off_runs, "p50_us"),
        "publish_p50_us": med(on_runs, "publish_p50_us"), "publish_p99_us": med(on_runs, "publish_p99_us"),
        "rate_hz": a.rate, "seconds_per_run": a.seconds, "pairs": a.pairs,
        "offered": tap.offered, "received": received, "publisher": counters,
        "runs": runs,
        "targets": {"ratio_max": 1.05, "delivered_pct_min": 99.9},
    }
    print(json.dumps(doc) if a.json else json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
