#!/usr/bin/env python3
"""How late a 2 ms periodic task wakes beside N busy processes, per scheduling set-up, side by side.

A minimal stand-in for the control loop (no service, no plant): each period it spins ``--work-us`` of CPU,
then sleeps to the next absolute deadline; a period it misses is skipped, as the loop does. Set-ups, run in
alternating rounds so that the machine's drift hits each alike:

* ``other``       -- SCHED_OTHER with the kernel's default slice;
* ``fair_slice``  -- SCHED_OTHER with a ``--slice-us`` fair-scheduler slice (controller/runtime/fair_slice.py,
  what `hoistctl run` and `hoistctl demo` request without SCHED_FIFO);
* ``fifo``        -- SCHED_FIFO at ``--fifo-priority`` (only with CAP_SYS_NICE / RLIMIT_RTPRIO; else skipped).

Each round runs in a fresh child process; the busy processes (``python -c "while True: pass"``) are started
by the parent before the child and run at the ordinary priority. Prints one JSON object: {"busy",
"work_us", "seconds", "rounds", "kernel", "load_avg_start", "load_avg_end", "setups": {name: {"rounds": [{...}],
"late_max_ms_median", "late_p99_ms_median", "worst_window_median", "skipped_median"}}}; ``worst_window``
is the most periods skipped within 25 consecutive cycles (the interlock's overrun_burst counts 20 in 25
periods). Not RT-safe (tooling).

    python benchmarks/bench_wake_latency.py --busy 4 --rounds 3 --seconds 10 --json
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

CHILD = r"""
import json, os, sys, time
sys.path.insert(0, {root!r})
setup, work_us, seconds, slice_us, prio = {setup!r}, {work_us!r}, {seconds!r}, {slice_us!r}, {prio!r}
if setup == "fair_slice":
    from controller.runtime.fair_slice import set_fair_slice
    set_fair_slice(int(slice_us * 1000))
elif setup == "fifo":
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
P = 2_000_000
now = time.monotonic_ns
t0 = now(); nxt = t0 + P; end = t0 + int(seconds * 1e9)
skipped, late = [], []
while now() < end:
    w_end = time.perf_counter_ns() + int(work_us * 1000)
    while time.perf_counter_ns() < w_end:
        pass
    t = now(); miss = 0
    if t > nxt:
        miss = (t - nxt) // P + 1
        nxt += miss * P
    skipped.append(miss)
    d = nxt - now()
    if d > 0:
        time.sleep(d / 1e9)
    late.append(now() - nxt)
    nxt += P
late.sort()
win = max((sum(skipped[i:i + 25]) for i in range(0, max(1, len(skipped) - 24))), default=0)
print(json.dumps({{"cycles": len(skipped), "skipped": sum(skipped), "worst_window": win,
                  "late_p50_ms": late[len(late) // 2] / 1e6, "late_p99_ms": late[int(len(late) * 0.99)] / 1e6,
                  "late_max_ms": late[-1] / 1e6}}))
"""


def fifo_permitted(prio: int) -> bool:
    code = f"import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({prio}))"
    return subprocess.run([sys.executable, "-c", code], capture_output=True).returncode == 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--busy", type=int, default=4, help="busy processes (default 4)")
    ap.add_argument("--work-us", type=float, default=300.0, help="CPU per period [us] (default 300, the demo's)")
    ap.add_argument("--seconds", type=float, default=10.0, help="seconds per round and set-up (default 10)")
    ap.add_argument("--rounds", type=int, default=3, help="alternating rounds (default 3)")
    ap.add_argument("--slice-us", type=float, default=300.0, help="fair_slice set-up's slice [us] (default 300)")
    ap.add_argument("--fifo-priority", type=int, default=45, help="fifo set-up's priority (default 45)")
    ap.add_argument("--json", action="store_true", help="print only the JSON object")
    a = ap.parse_args(argv)
    if a.busy < 0 or a.rounds < 1 or not a.seconds > 0 or not 0 <= a.work_us < 2000 or not 100 <= a.slice_us <= 100000:
        ap.error("--busy >= 0, --rounds >= 1, --seconds > 0, 0 <= --work-us < 2000, 100 <= --slice-us <= 100000")
    setups = ["other", "fair_slice"] + (["fifo"] if fifo_permitted(a.fifo_priority) else [])
    out = {"busy": a.busy, "work_us": a.work_us, "seconds": a.seconds, "rounds": a.rounds,
           "kernel": platform.release(), "load_avg_start": [round(x, 2) for x in os.getloadavg()],
           "setups": {s: {"rounds": []} for s in setups}}
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(a.busy)]
    try:
        for r in range(a.rounds):
            for s in setups:
                code = CHILD.format(root=str(ROOT), setup=s, work_us=a.work_us, seconds=a.seconds,
                                    slice_us=a.slice_us, prio=a.fifo_priority)
                res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                                     timeout=a.seconds * 10 + 60)
                if res.returncode != 0:
                    print(f"bench_wake_latency: {s} round {r}: {res.stderr.strip()[-300:]}", file=sys.stderr)
                    return 1
                out["setups"][s]["rounds"].append(json.loads(res.stdout))
                if not a.json:
                    print(f"round {r} {s}: {res.stdout.strip()}", file=sys.stderr)
    finally:
        for p in busy:
            p.kill()
        for p in busy:
            p.wait()
    out["load_avg_end"] = [round(x, 2) for x in os.getloadavg()]
    for s, d in out["setups"].items():
        for k in ("late_max_ms", "late_p99_ms", "worst_window", "skipped"):
            d[f"{k}_median"] = statistics.median(x[k] for x in d["rounds"])
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
