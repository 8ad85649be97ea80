#!/usr/bin/env python3
"""The service's update phase: the compiled update (``HoistService.update``: one call into
controller/service/update_kernel.py) against the former Python update (tests/oracles/python_service.py
``PythonHoistService``: the checks, the lag bank, the interlock, the filters called one by one from Python),
interleaved period by period on the same inputs in one process, so the machine's load hits both alike.

Inputs: seeded trips of tests/test_update_kernel_service.py ``trip_inputs`` (rests, up and down trips with
load-cell noise; the measured coil currents follow the drivers' predicted currents with 10 ms status frames),
without faults, so the control step runs in every period after arming. Each period both services get the
same measurement; which one runs first alternates. ``step_*``: the fused control step alone
(``StepWorkspace.step`` on a copy of the compiled service's workspace, restored after), the floor under
either update; ``around_step_p50_us`` = compiled p50 - step p50, what the update costs beyond the step.
``identical``: the two services' commands, interlock state and reason, filtered eta and workspace arena
bit-equal after every period. CPU figures (``*_cpu_p50_us``, thread_time_ns) leave out preemption by other
processes. The cyclic garbage collector is frozen and off while timing (as the deployed service runs).

    python benchmarks/bench_update.py [--periods 6000] [--warmup 1000] [--seed 1] [--json]

Prints one JSON object: {"compiled": {p50_us, p99_us, cpu_p50_us}, "python": {...}, "step": {...},
"ratio_p50", "around_step_p50_us", "identical", "periods", "load_avg"}. Not RT-safe (tooling).
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import random
import sys
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from controller.config import load_config  # noqa: E402
from controller.law.step import S_IP1, S_IP2  # noqa: E402
from controller.service.hoist import HoistService  # noqa: E402
from io_adapters.can.status import STATUS  # noqa: E402
from tests.oracles.python_service import PythonHoistService  # noqa: E402
from tests.test_update_kernel_service import NullIO, trip_inputs  # noqa: E402


def summary(ns, cpu) -> dict:
    a = np.asarray(ns, dtype=float) / 1e3
    return {"p50_us": round(float(np.median(a)), 2), "p99_us": round(float(np.percentile(a, 99)), 2),
            "cpu_p50_us": round(float(np.median(np.asarray(cpu, dtype=float))) / 1e3, 2)}


def run(periods: int, warmup: int, seed: int) -> dict:
    cfg = load_config()
    clock = SimpleNamespace(t=0.0)
    svcs = [cls(cfg, NullIO(), lambda: clock.t) for cls in (HoistService, PythonHoistService)]
    for s in svcs:
        s.loop_sample = SimpleNamespace(overruns=0)
        s.on_activate()
    h = 1.0 / cfg["service"]["control_rate_hz"]
    inputs = list(trip_inputs(cfg, svcs[0], random.Random(seed), warmup + periods))
    wall = {0: [], 1: [], 2: []}
    cpu = {0: [], 1: [], 2: []}
    identical = True
    I_meas = (0.0, 0.0)
    pc, tc = time.perf_counter_ns, time.thread_time_ns
    ws = svcs[0].ws
    saved = ws.arena.copy()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        for i, x in enumerate(inputs):
            clock.t += h
            if i % 5 == 0:   # a driver status frame: the currents the drivers were predicted to reach
                o = svcs[0].out
                I_meas = (round(float(o[S_IP1]), 3), round(float(o[S_IP2]), 3))
            x.update(I1=I_meas[0], I2=I_meas[1], inputs=STATUS[0], fresh=0b111111 if i % 5 == 0 else 0b001111,
                     gap=0, payload_declared=0.0, payload_kg=0.0)
            order = (0, 1) if i % 2 == 0 else (1, 0)
            for j in order:
                s = svcs[j]
                m = s.m
                for key, v in x.items():
                    setattr(m, key, v)
                c0, t0 = tc(), pc()
                s.update(0, 1)
                t1, c1 = pc(), tc()
                s.enforce_limits()
                if i >= warmup:
                    wall[j].append(t1 - t0)
                    cpu[j].append(c1 - c0)
            a, b = svcs
            if (tuple(a.I_cmd) != tuple(b.I_cmd) or a.interlock.state != b.interlock.state
                    or a.interlock.reason != b.interlock.reason or a.eta_f != b.eta_f
                    or not np.array_equal(a.ws.arena, b.ws.arena, equal_nan=True)):
                identical = False
            if i >= warmup and a.stepped:
                saved[:] = ws.arena
                m = a.m
                c0, t0 = tc(), pc()
                ws.step(m.T1, m.T2, m.xm1, m.xm2, m.I1, m.I2, a.l, a.v, 0.0)
                t1, c1 = pc(), tc()
                ws.arena[:] = saved
                wall[2].append(t1 - t0)
                cpu[2].append(c1 - c0)
    finally:
        gc.unfreeze()
        gc.enable()
    out = {"compiled": summary(wall[0], cpu[0]), "python": summary(wall[1], cpu[1]), "step": summary(wall[2], cpu[2])}
    out["ratio_p50"] = round(out["python"]["p50_us"] / out["compiled"]["p50_us"], 2)
    out["around_step_p50_us"] = round(out["compiled"]["p50_us"] - out["step"]["p50_us"], 2)
    out["around_step_cpu_p50_us"] = round(out["compiled"]["cpu_p50_us"] - out["step"]["cpu_p50_us"], 2)
    out["identical"] = identical
    out["final_state"] = svcs[0].interlock.name
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--periods", type=int, default=6000, help="timed periods (default 6000)")
    p.add_argument("--warmup", type=int, default=1000, help="periods run first and not timed (default 1000)")
    p.add_argument("--seed", type=int, default=1, help="seed of the trips (default 1)")
    p.add_argument("--json", action="store_true", help="print the JSON object only (no summary on stderr)")
    a = p.parse_args(argv)
    if a.periods < 1 or a.warmup < 0:
        p.error("--periods must be positive and --warmup >= 0")
    res = {"load_avg": [round(x, 2) for x in os.getloadavg()], "periods": a.periods, "warmup": a.warmup, "seed": a.seed}
    res.update(run(a.periods, a.warmup, a.seed))
    if not a.json:
        print(f"bench_update: compiled {res['compiled']['p50_us']} us, Python {res['python']['p50_us']} us, step "
              f"{res['step']['p50_us']} us at the median; identical: {res['identical']}", file=sys.stderr)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
