#!/usr/bin/env python3
"""Wake-up latency of the runtime's fixed-rate loop against cyclictest, side by side.

Runs controller.runtime.ControlLoop with a trivial component at --rate Hz (default 1 kHz) for --seconds
(default 30) on the real MonotonicClock (absolute clock_nanosleep), recording the wake-up latency
(actual wake - deadline) in the loop's own histogram; and, in the same invocation and for the same
duration, `cyclictest -m -q -D <s> -i <1e6/rate> -h <hist_us> -t1` (Debian package rt-tests; default
-h 10000: 1 us buckets up to 10 ms), whose histogram gives its percentiles. By default both run at the
same time (so they see the same machine load; cyclictest also holds /dev/cpu_dma_latency at 0 for
both); --sequential runs cyclictest first, then the loop. With --rt the loop applies
controller.runtime.rt_setup (SCHED_FIFO --priority, mlockall, timer slack, cpu_dma_latency, gc freeze)
and cyclictest gets `-p <priority>`; without it both run SCHED_OTHER.

If cyclictest is missing it is installed with `apt-get install -y rt-tests` only when --install is given;
otherwise the cyclictest fields are null. Prints one JSON object:
{"wake_p50_us", "wake_p99_us", "wake_max_us", "cyclictest_p50_us", "cyclictest_p99_us", "cyclictest_max_us",
 "ratio" (wake_p99 / cyclictest_p99), "overruns", "skipped_periods", "cycles", ...}.
The loop's percentiles are to its histogram's resolution (here 200 buckets per decade, <= 1.2 % high).
"""
from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from controller.runtime import ControlLoop, LoopComponents, LoopConfig, MonotonicClock  # noqa: E402
from controller.runtime.rt_setup import RealtimeSetup  # noqa: E402


class Trivial(LoopComponents):
    __slots__ = ("x", "cmd")

    def __init__(self) -> None:
        self.x = 0.0
        self.cmd = 0.0

    def read(self) -> None:
        self.x += 1.0

    def update(self, t_ns: int, periods: int) -> None:
        self.cmd = 0.5 * self.x

    def enforce_limits(self) -> None:
        if self.cmd > 1e9:
            self.cmd = 1e9

    def write(self) -> None:
        pass

    def failsafe(self) -> None:
        self.cmd = 0.0


def ensure_cyclictest(install: bool) -> tuple[str | None, str]:
    path = shutil.which("cyclictest")
    if path:
        return path, "found"
    if not install:
        return None, "not installed (pass --install to apt-get install rt-tests)"
    for cmd in (["apt-get", "install", "-y", "-q", "rt-tests"], ["apt-get", "update", "-q"],
                ["apt-get", "install", "-y", "-q", "rt-tests"]):
        try:
            subprocess.run(cmd, stdout=sys.stderr, stderr=sys.stderr, timeout=600, check=False)
        except (OSError, subprocess.TimeoutExpired) as exc:
            return None, f"install failed: {exc}"
        path = shutil.which("cyclictest")
        if path:
            return path, "installed"
    return None, "install failed (apt-get install rt-tests)"


def parse_cyclictest(text: str) -> dict:
    """Thread 0's histogram (1 us buckets), overflows and min/avg/max from `cyclictest -q -h N` output."""
    hist: dict[int, int] = {}
    fields: dict[str, int] = {}
    for line in text.splitlines():
        m = re.match(r"^(\d+)\s+(\d+)", line)
        if m:
            hist[int(m.group(1))] = hist.get(int(m.group(1)), 0) + int(m.group(2))
            continue
        m = re.match(r"^# (Total|Min Latencies|Avg Latencies|Max Latencies|Histogram Overflows):\s+(\d+)", line)
        if m:
            fields[m.group(1)] = int(m.group(2))
    overflow = fields.get("Histogram Overflows", 0)
    n = sum(hist.values()) + overflow
    out = {"samples": n, "overflows": overflow, "min_us": fields.get("Min Latencies"),
           "avg_us": fields.get("Avg Latencies"), "max_us": fields.get("Max Latencies")}

    def pct(q):
        if n == 0:
            return None
        rank = max(1, math.ceil(q * n / 100 - 1e-9))
        acc = 0
        for us in sorted(hist):
            acc += hist[us]
            if acc >= rank:
                return float(us)
        if q == 99:
            out["p99_in_overflow"] = True   # beyond -h: reported as the max latency (an upper bound)
        return float(out["max_us"]) if out["max_us"] is not None else None  # in the overflow bucket

    out["p99_in_overflow"] = False
    out["p50_us"], out["p99_us"], out["p999_us"] = pct(50), pct(99), pct(99.9)
    return out


def run_loop(seconds: float, rate: float, rt: RealtimeSetup | None) -> dict:
    rep = rt.apply() if rt is not None else []
    clock = MonotonicClock()
    loop = ControlLoop(Trivial(), clock, LoopConfig(rate_hz=rate, histogram_buckets_per_decade=200))
    loop.configure()
    loop.activate()
    if rt is not None:
        loop.add_stop_hook(rt.restore)
    t = time.perf_counter()
    reason = loop.run(duration_ns=int(seconds * 1e9))
    wall = time.perf_counter() - t
    s = loop.stats_snapshot()
    w, st = s["wake_latency"], s["step"]
    return {"wake_p50_us": w["p50_us"], "wake_p99_us": w["p99_us"], "wake_p999_us": w["p999_us"],
            "wake_max_us": w["max_us"], "wake_mean_us": w["mean_us"], "step_p99_us": st["p99_us"],
            "step_max_us": st["max_us"], "overruns": s["overruns"], "skipped_periods": s["skipped_periods"],
            "late_wakeups": s["late_wakeups"],
            "cycles": s["cycles"], "loop_wall_s": wall, "stop_reason": reason, "clock_backend": clock.backend,
            "eintr": clock.eintr_count, "rt_setup": [list(r) for r in rep]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON object")
    ap.add_argument("--seconds", type=float, default=30.0)
    ap.add_argument("--rate", type=float, default=1000.0, help="loop rate in Hz (cyclictest -i = 1e6/rate us)")
    ap.add_argument("--install", action="store_true", help="apt-get install rt-tests if cyclictest is missing")
    ap.add_argument("--rt", action="store_true", help="SCHED_FIFO/mlockall/gc freeze for the loop, -p for cyclictest")
    ap.add_argument("--priority", type=int, default=80)
    ap.add_argument("--sequential", action="store_true", help="run cyclictest first, then the loop")
    ap.add_argument("--hist-us", type=int, default=10000, help="cyclictest -h: histogram range in us")
    args = ap.parse_args()

    seconds = max(1, int(math.ceil(args.seconds)))
    interval_us = int(round(1e6 / args.rate))
    ct_path, ct_note = ensure_cyclictest(args.install)
    ct_cmd = None
    ct: dict = {"p50_us": None, "p99_us": None, "p999_us": None, "max_us": None, "avg_us": None, "samples": None,
                "overflows": None, "min_us": None, "p99_in_overflow": None}
    proc = None
    if ct_path:
        ct_cmd = [ct_path, "-m", "-q", "-D", str(seconds), "-i", str(interval_us), "-h", str(args.hist_us), "-t1"]
        if args.rt:
            ct_cmd += ["-p", str(args.priority)]
        proc = subprocess.Popen(ct_cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if args.sequential:
            out, err = proc.communicate(timeout=seconds + 60)
            ct = parse_cyclictest(out)
            proc = None
    rt = RealtimeSetup(priority=args.priority) if args.rt else None
    loop_res = run_loop(seconds, args.rate, rt)
    if proc is not None:
        try:
            out, err = proc.communicate(timeout=seconds + 60)
            ct = parse_cyclictest(out)
            if proc.returncode != 0:
                ct_note = f"cyclictest exit {proc.returncode}: {err.strip()[:200]}"
        except subprocess.TimeoutExpired:
            proc.kill()
            ct_note = "cyclictest timed out"
    ratio = None
    if ct["p99_us"] and loop_res["wake_p99_us"] is not None:
        ratio = loop_res["wake_p99_us"] / ct["p99_us"]
    res = {
        "wake_p99_us": loop_res["wake_p99_us"], "cyclictest_p99_us": ct["p99_us"], "ratio": ratio,
        "wake_p50_us": loop_res["wake_p50_us"], "wake_max_us": loop_res["wake_max_us"],
        "overruns": loop_res["overruns"],
        **{k: v for k, v in loop_res.items() if k not in ("wake_p99_us", "wake_p50_us", "wake_max_us", "overruns")},
        "cyclictest_p50_us": ct["p50_us"], "cyclictest_p999_us": ct["p999_us"], "cyclictest_max_us": ct["max_us"],
        "cyclictest_avg_us": ct["avg_us"], "cyclictest_samples": ct["samples"],
        "cyclictest_overflows": ct["overflows"], "cyclictest_p99_in_overflow": ct["p99_in_overflow"],
        "cyclictest_available": ct_path is not None,
        "cyclictest_note": ct_note, "cyclictest_cmd": None if ct_cmd is None else " ".join(ct_cmd),
        "seconds": seconds, "rate_hz": args.rate, "mode": "sequential" if args.sequential else "concurrent",
        "rt": args.rt,
    }
    if args.json:
        print(json.dumps(res))
    else:
        print(json.dumps(res, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
