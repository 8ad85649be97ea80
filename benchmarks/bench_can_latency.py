#!/usr/bin/env python3
"""CAN latency: sensor frame on the bus -> current-setpoint frame on the bus, with the service
(`hoistctl run`) and the CAN-attached plant (`hoistctl plant`) in separate processes over python-can
udp_multicast inside a network namespace this benchmark creates (unshare -n; loopback only).

A third, listening node (controller/bench/two_process.py) timestamps every frame on one clock. For each MRD1_Setpoint
the latency is the time since the latest HOIST_Encoder frame, the last frame of the plant's per-period
sensor burst. The service runs on its own 2 ms grid, not triggered by frames, so the latency is the phase
between the two grids (0 .. one period) plus the service's read -> update -> limits -> write: hence the
target p99 <= one control period + 200 us. The first second (start-up, arming) is left out; frames more
than 10 periods apart are outages, counted in "excluded", not latency.

Both processes run as configured for deployment (the service with [service] rt_priority SCHED_FIFO and
mlockall; the plant one priority below, with mlockall and a frozen gc: hoistctl plant --rt-priority) when run as root; --no-rt runs both SCHED_OTHER.

    python benchmarks/bench_can_latency.py --json [--seconds S] [--no-rt]

Prints one JSON object: {"p50_us", "p99_us", "max_us", "period_us", "target_us", "met", "n", "excluded",
"bus", "seconds", "service_step_p99_us", "service_overruns", "plant_late", "rt"}. Default: one full hoisting
cycle (84 s).
"""
from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
GROUP = "239.74.163.2"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--seconds", type=float, default=None, help="plant run time [s] (default: one full cycle)")
    p.add_argument("--config", default=str(ROOT / "config" / "hoist.toml"), help="base configuration")
    p.add_argument("--no-rt", action="store_true", help="both processes SCHED_OTHER (no rt_priority for either)")
    p.add_argument("--json", action="store_true", help="print the JSON object only")
    a = p.parse_args(argv)
    if shutil.which("unshare") is None:
        print("bench_can_latency: needs unshare(1) (util-linux)", file=sys.stderr)
        return 2
    text = Path(a.config).read_text()
    for pat, rep in ((r'^interface = \{ value = "[^"]*"', 'interface = { value = "udp_multicast"'),
                     (r'^channel   = \{ value = "[^"]*"', f'channel   = {{ value = "{GROUP}"')):
        text, n = re.subn(pat, rep, text, count=1, flags=re.M)
        if n != 1:
            print(f"bench_can_latency: {a.config}: no [can] line matching {pat!r}", file=sys.stderr)
            return 2
    rt = not a.no_rt and os.geteuid() == 0
    if not rt:
        text = re.sub(r'^rt_priority    = \{ value = \d+,', "rt_priority    = { value = 0,", text, count=1, flags=re.M)
    with tempfile.TemporaryDirectory(prefix="bench-can-") as tmp:
        cfg = Path(tmp) / "bench.toml"
        # the service's event log stays in the temporary directory (not the deployment's StateDirectory)
        text = re.sub(r'^log_path(\s*)= \{ value = "[^"]*"', lambda m: f'log_path{m.group(1)}= {{ value = "{tmp}/events.jsonl"',
                      text, count=1, flags=re.M)
        cfg.write_text(text)
        cmd = [sys.executable, "-m", "controller.hil", "--netns", "--config", str(cfg), "--latency", "--timeout", "900"]
        if a.seconds is not None:
            cmd += ["--seconds", str(a.seconds)]
        if rt:
            cmd += ["--plant-rt-priority", "44"]
        r = subprocess.run(cmd, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if r.returncode != 0 or not lines:
        print(f"bench_can_latency: the HIL run failed (exit {r.returncode}): {r.stderr[-2000:]}", file=sys.stderr)
        return 1
    doc = json.loads(lines[-1])
    lat = doc["latency"]
    period_us = lat["period_us"]
    svc = doc["service"]["loop"]
    out = {"p50_us": lat["p50_us"], "p99_us": lat["p99_us"], "max_us": lat["max_us"], "mean_us": lat.get("mean_us"),
           "period_us": period_us, "target_us": period_us + 200.0,
           "met": lat["p99_us"] is not None and lat["p99_us"] <= period_us + 200.0,
           "n": lat["n"], "excluded": lat.get("excluded"), "bus": "udp_multicast (network namespace)",
           "seconds": doc["plant"]["stats"]["t"], "rt": rt,
           "service_step_p99_us": (svc.get("step") or {}).get("p99_us"), "service_overruns": svc.get("overruns"),
           "plant_late": doc["plant"]["run"]["late"], "plant_skipped_periods": doc["plant"]["run"]["skipped"]}
    print(json.dumps(out) if a.json else json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
