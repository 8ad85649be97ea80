#!/usr/bin/env python3
"""The simulated drivers' setpoint timing against the tracking check, on the simulated clock: the fault-matrix
rig (controller/bench/faults_matrix.py ``Rig``: the service and the CAN plant node, the operator
acknowledging every 0.1 s) runs the full default trip twice; from ``--from`` to ``--to`` [s] (the
deceleration: the law's commands chatter between 0 A and Imax there, the drivers slew at their rate limit)
the service's frames reach the plant one control period after the service read its inputs, with a seeded
jitter uniform in +-``--jitter-ms``: across the plant's period boundary, as between the two processes of a
real-time run whose phases are close.

* ``bus_time``: the node as shipped, each setpoint applied from the first dt step at or after its bus time
  (plant_sim/hil/realtime.py);
* ``period_start``: every setpoint that arrived during a period applied from the period's start
  (``take_at_bus_time = False``): a jitter across the boundary moves a setpoint by a whole period.

    python benchmarks/bench_setpoint_timing.py [--jitter-ms 0.3] [--from 66] [--to 84] [--seed 1] [--json]

Prints one JSON object: {"jitter_ms", "window_s", "seed", "frames_after_boundary", "bus_time": {"faults",
"trips", "transitions", "driver_lag", "mid_period_drains"}, "period_start": {...}, "wall_s"}. About 1-2 min
per mode. Not RT-safe (tooling).
"""
from __future__ import annotations

import argparse
import json
import random
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.bench.faults_matrix import REASON_NAMES, STATE_NAMES, Rig  # noqa: E402
from controller.config import load_config  # noqa: E402
from plant_sim.sim.engine import Plant  # noqa: E402


def run(mode: str, jitter_s: float, t_from: float, t_to: float, seed: int) -> dict:
    cfg = load_config()
    rig = Rig(cfg, plant=Plant.from_config(cfg))
    try:
        node, io = rig.node, rig.service.io
        node.take_at_bus_time = mode == "bus_time"
        rate = cfg["service"]["control_rate_hz"]
        rnd = random.Random(seed)
        jitter = {k: rnd.uniform(-jitter_s, jitter_s) for k in range(int(t_from * rate), int(t_to * rate))}
        read = io.read

        period = 1.0 / rate

        def jittered_read(now_s, m):
            # the stamp of this period's frames: their arrival, one period after the read, with the jitter
            read(now_s, m)
            io.now = now_s + period + jitter.get(rig.k, 0.0)

        io.read = jittered_read
        end = int(round(node.plant.profile.tf * rate)) + int(rate // 2)
        for k in range(int(0.6 * rate), end, int(rate // 10)):
            rig.at(k, lambda r: r.service.request_ack())
        rig.run(end)
        changes, prev = [], None
        for k, s, x in rig.trace:
            if (s, x) != prev:
                changes.append([round(k / rate, 3), STATE_NAMES[s], REASON_NAMES[x]])
                prev = (s, x)
        armed = next(i for i, c in enumerate(changes) if c[1] == "OK")
        after = changes[armed:]
        return {"faults": sum(c[1] == "FAULT" for c in after), "trips": sum(c[1] == "TRIP" for c in after),
                "transitions": after[:20], "driver_lag": rig.service.lag.estimate(),
                "mid_period_drains": node.mid_period_drains}, sum(1 for v in jitter.values() if v > 0.0)
    finally:
        rig.close()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--jitter-ms", type=float, default=0.3, help="half-width of the arrival jitter [ms] (default 0.3)")
    p.add_argument("--from", dest="t_from", type=float, default=66.0, help="jitter from this trip time [s]")
    p.add_argument("--to", dest="t_to", type=float, default=84.0, help="jitter until this trip time [s]")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--json", action="store_true", help="print the JSON object only")
    a = p.parse_args(argv)
    if not 0.0 <= a.jitter_ms < 2.0:
        p.error(f"--jitter-ms {a.jitter_ms}: allowed 0 .. 2 (below one control period)")
    if not 0.0 <= a.t_from < a.t_to:
        p.error(f"--from {a.t_from} --to {a.t_to}: need 0 <= from < to")
    w = time.perf_counter()
    out = {"jitter_ms": a.jitter_ms, "window_s": [a.t_from, a.t_to], "seed": a.seed}
    for mode in ("bus_time", "period_start"):
        out[mode], out["frames_after_boundary"] = run(mode, a.jitter_ms * 1e-3, a.t_from, a.t_to, a.seed)
        if not a.json:
            print(f"{mode}: {out[mode]['faults']} FAULT, {out[mode]['trips']} TRIP", file=sys.stderr)
    out["wall_s"] = round(time.perf_counter() - w, 1)
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
