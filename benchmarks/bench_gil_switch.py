"""Wake-up latency of a 500 Hz loop thread while another Python thread is busy, at CPython's default GIL
switch interval (5 ms) and at the service's `service.rt_gil_switch_us` (200 us).

The loop thread sleeps to absolute deadlines with `MonotonicClock.sleep_until` (clock_nanosleep) and
measures how late it runs Python code again; a background thread runs pure-Python work (as the telemetry
publisher encoding samples does). A woken thread must first get the GIL; the holder gives it up only at
the switch interval, so the interval bounds the extra latency. The two settings alternate in rounds in
one process (shared, noisy 2-core machine: compare side by side, medians of the round statistics).

    python benchmarks/bench_gil_switch.py [--rounds 6] [--seconds 2] [--rt] [--load N] [--helper-fifo] [--json]

`--rt`: SCHED_FIFO 45 for the loop thread (as deployed; needs CAP_SYS_NICE). `--load N`: N ordinary busy
processes beside it. `--helper-fifo`: at 200 us, the busy thread SCHED_OTHER vs SCHED_FIFO 1
(`service.rt_helper_priority`: priority inversion through the GIL under load). Prints one JSON object:
{"settings": [a, b], "p50_us": {...}, "p99_us": {...}, "max_us": {...}, "over_period": {...},
"p99_ratio": p99(a) / p99(b), ...}.
Not RT-safe (a benchmark).
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import threading
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from controller.runtime import MonotonicClock  # noqa: E402

PERIOD_NS = 2_000_000


def _busy(stop: threading.Event, fifo: int | None = None) -> None:
    # pure-Python work that never blocks (dict/str churn like an encoder)
    if fifo:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(fifo))
        except (OSError, AttributeError):
            pass
    x = 0
    while not stop.is_set():
        d = {}
        for i in range(200):
            d[str(i)] = i * 1.5
        x += len(d)


def _round(seconds: float, interval_s: float, rt: bool, helper_fifo: int | None = None) -> list[int]:
    sys.setswitchinterval(interval_s)
    lat: list[int] = []
    clock = MonotonicClock()

    def loop() -> None:
        if rt:
            try:
                os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(45))
            except (OSError, AttributeError):
                pass
        n = int(seconds * 1e9 / PERIOD_NS)
        t = clock.now_ns() + PERIOD_NS
        for _ in range(n):
            clock.sleep_until(t)
            now = clock.now_ns()
            lat.append(now - t)   # the first Python statement after the wake-up
            t += PERIOD_NS
            if now >= t:          # as the control loop does: skip whole periods onto the grid
                t += (now - t) // PERIOD_NS * PERIOD_NS + PERIOD_NS

    stop = threading.Event()
    bg = threading.Thread(target=_busy, args=(stop, helper_fifo), daemon=True)
    bg.start()
    th = threading.Thread(target=loop)
    th.start()
    th.join()
    stop.set()
    bg.join()
    return lat


def _pct(v: list[int], q: float) -> float:
    s = sorted(v)
    return s[min(len(s) - 1, int(q * len(s)))] / 1e3


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=6)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--rt", action="store_true")
    ap.add_argument("--load", type=int, default=0,
                    help="ordinary (SCHED_OTHER) busy processes beside the benchmark, as other work on the machine")
    ap.add_argument("--helper-fifo", action="store_true",
                    help="compare the busy thread SCHED_OTHER vs SCHED_FIFO 1 at 200 us (rt_helper_priority)")
    ap.add_argument("--json", action="store_true", help="JSON only (the default prints JSON too)")
    a = ap.parse_args(argv)
    default = sys.getswitchinterval()
    # settings compared: (label, switch interval, helper thread FIFO priority)
    if a.helper_fifo:
        settings = [("200us_helper_other", 200e-6, None), ("200us_helper_fifo1", 200e-6, 1)]
    else:
        settings = [(str(int(round(default * 1e6))), default, None), ("200", 200e-6, None)]
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.load)]
    stats = {lab: {"p50": [], "p99": [], "max": [], "over": []} for lab, _, _ in settings}
    try:
        for _ in range(a.rounds):
            for lab, iv, hf in settings:
                lat = _round(a.seconds, iv, a.rt, hf)
                st = stats[lab]
                st["p50"].append(_pct(lat, 0.50))
                st["p99"].append(_pct(lat, 0.99))
                st["max"].append(max(lat) / 1e3)
                st["over"].append(sum(1 for x in lat if x >= PERIOD_NS) / len(lat))
    finally:
        sys.setswitchinterval(default)
        for h in hogs:
            h.kill()
            h.wait()
    med = statistics.median
    labs = [lab for lab, _, _ in settings]
    doc = {"settings": labs, "rounds": a.rounds, "seconds": a.seconds, "rt": a.rt, "load": a.load,
           "p50_us": {lab: med(stats[lab]["p50"]) for lab in labs},
           "p99_us": {lab: med(stats[lab]["p99"]) for lab in labs},
           "max_us": {lab: med(stats[lab]["max"]) for lab in labs},
           "over_period": {lab: med(stats[lab]["over"]) for lab in labs}}
    first, second = labs
    doc["p99_ratio"] = doc["p99_us"][first] / doc["p99_us"][second] if doc["p99_us"][second] > 0 else None
    print(json.dumps(doc))
    return 0


if __name__ == "__main__":
    sys.exit(main())
