#!/usr/bin/env python3
"""The real-time demo (`hoistctl demo`: service + CAN plant over python-can `virtual`, one full trip on the
monotonic clock) with N busy processes beside it: does the product keep its rule on a loaded machine?

The busy processes are `python -c "while True: pass"` (one CPU each when they get it), started before the
demo's kernels are built and ended (by their own process handles) when it finishes; they run at the
machine's ordinary priority, the demo as `hoistctl demo` does: by default with the unprivileged steps of
the service's real-time set-up only (start-up heap frozen, cyclic GC off, timer slack, GIL switch
interval), with --rt as `hoistctl demo --rt` (SCHED_FIFO at [service] rt_priority, memory locked, as
deployed; needs CAP_SYS_NICE or RLIMIT_RTPRIO). Prints one JSON object: {"busy", "rt", "sched",
"J_eta_max", "verdict", "worst_state", "worst_reason", "worst_at_s", "eta_max_at_s", "overruns",
"skipped_periods", "periods", "cycles", "step_p99_us", "step_max_us", "wake_p99_us", "wake_max_us",
"plc_stop_t", "load_avg_1min", "cpus", "seconds", "wall_s", "failures"} (times are trip times, t = 0
at the departure). With --inject-fault T[:REASON] the demo latches that FAULT at T (its latch is then
expected, as in `hoistctl demo`). Exit status 0 when the verdict is PASS, 3 on FAIL.

    python benchmarks/bench_demo_load.py --busy 4 --json
    sudo python benchmarks/bench_demo_load.py --busy 4 --rt --json
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from controller.bench.commands import _inject  # noqa: E402
from controller.bench.demo import run_demo  # noqa: E402
from controller.commands import EXIT_VERDICT  # noqa: E402
from controller.config import load_config  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--busy", type=int, default=4, help="busy processes beside the demo (default 4)")
    ap.add_argument("--seconds", type=float, default=None, help="simulated seconds (default: one full trip)")
    ap.add_argument("--config", default=None, help="configuration TOML (default config/hoist.toml)")
    ap.add_argument("--inject-fault", default=None, metavar="T[:REASON]", help="latch a FAULT at trip time T")
    ap.add_argument("--telemetry", action="store_true", help="publish telemetry as the demo does (default off)")
    ap.add_argument("--rt", action="store_true", help="the service's real-time set-up (SCHED_FIFO, mlockall)")
    ap.add_argument("--json", action="store_true", help="print only the JSON object")
    a = ap.parse_args(argv)
    if a.busy < 0:
        ap.error(f"--busy = {a.busy}: must be >= 0")
    inject = _inject(a.inject_fault) if a.inject_fault else None
    cfg = load_config(a.config)
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.busy)]
    t0 = time.perf_counter()
    try:
        doc = run_demo(cfg, seconds=a.seconds, realtime=True, telemetry=a.telemetry, inject_fault=inject,
                       announce=None if a.json else (lambda text: print(text, file=sys.stderr, flush=True)),
                       rt_priority=(cfg["service"]["rt_priority"] or None) if a.rt else None)
        load1 = os.getloadavg()[0]
    finally:
        for p in busy:
            p.kill()
        for p in busy:
            p.wait()
    v, lp = doc["verdict"], doc["loop"]
    il = v["interlock"]
    fifo = [r for r in doc["rt_setup"] if r["step"] == "sched_fifo"]
    sched = "SCHED_FIFO" if fifo and fifo[0]["ok"] and fifo[0]["detail"] != "not requested" else "SCHED_OTHER"
    out = {"busy": a.busy, "rt": a.rt, "sched": sched, "J_eta_max": v["J_eta_max"], "verdict": v["verdict"], "worst_state": il["worst_state"],
           "worst_reason": il["worst_reason"], "worst_at_s": il["worst_at_s"], "eta_max_at_s": v["eta_max_at_s"],
           "overruns": lp["overruns"], "skipped_periods": lp["skipped_periods"], "periods": doc["periods"],
           "cycles": doc["cycles"], "step_p99_us": lp["step_p99_us"], "step_max_us": lp["step_max_us"],
           "wake_p99_us": lp["wake_p99_us"], "wake_max_us": lp["wake_max_us"], "plc_stop_t": v["plc_stop_t"], "final_state": il["state"],
           "final_reason": il["reason"], "load_avg_1min": load1, "cpus": os.cpu_count(),
           "seconds": doc["periods"] / lp["rate_hz"], "wall_s": time.perf_counter() - t0, "failures": v["failures"]}
    print(json.dumps(out))
    return EXIT_VERDICT if v["verdict"] != "PASS" else 0


if __name__ == "__main__":
    sys.exit(main())
