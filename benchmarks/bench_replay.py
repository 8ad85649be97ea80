#!/usr/bin/env python3
"""The replay check of the load cells (controller/safety/replay.py, docs/can-bus.md "Replay"): its cost per
control period, its false alarms on healthy noise and its detection of replayed recordings.

* ``cost``: ``ReplayCheck.check`` of the shipped configuration's channels (T1, T2; window k per channel,
  horizon interlock.replay_horizon_s) on noisy samples, median and p99 of batches [us per period];
* ``healthy``: ``--periods`` periods of seeded load-cell noise of the configured size (sensors.load_cell_noise_fs
  * load_cell_fs, quantised to the DBC's 0.1 N) at rest on a constant load, of a slow ramp, and at rest with
  the noise at the floor the windows are sized for (REPLAY_NOISE_FLOOR of the configured): the number of
  periods reported as a replay (the design bound is REPLAY_FALSE_ALARM per period and channel);
* ``replays``: for recordings of ``--lengths`` periods replayed ``--lags`` periods after their start,
  the periods from the start of the replay to its detection (k - 1 expected) and the lag found.

    python benchmarks/bench_replay.py [--periods 200000] [--seed 1]

Prints one JSON object. Timing on a shared machine: quote it with the load average (printed).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from controller.config import load_config  # noqa: E402
from controller.safety.health import REPLAY_CHANNELS, RESOLUTION  # noqa: E402
from controller.safety.replay import REPLAY_FALSE_ALARM, REPLAY_NOISE_FLOOR, ReplayCheck  # noqa: E402

PERIOD = 0.002


def samples(rng, n, sigma, ramp=0.0):
    """n periods of (T1, T2) [N]: 246 / 244 kN plus ramp N per period, noise sigma, quantised to 0.1 N."""
    k = np.arange(n)[:, None]
    x = np.array([246e3, 244e3]) + ramp * k + sigma * rng.standard_normal((n, 2))
    return (np.round(x * 10.0) / 10.0).tolist()


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", type=int, default=200_000)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--lengths", type=int, nargs="+", default=[200, 2000])
    ap.add_argument("--lags", type=int, nargs="+", default=[200, 5000, 60000])
    a = ap.parse_args()
    cfg = load_config()
    se = cfg["sensors"]
    sigma = se["load_cell_noise_fs"] * se["load_cell_fs"]
    res = RESOLUTION[:len(REPLAY_CHANNELS)]
    rng = np.random.default_rng(a.seed)

    def fresh():
        return ReplayCheck.from_config(cfg, PERIOD, REPLAY_CHANNELS, res)

    # cost: batches of 1000 periods
    rc = fresh()
    data = samples(rng, 50_000, sigma)
    per = []
    for b in range(50):
        chunk = data[b * 1000:(b + 1) * 1000]
        t0 = time.perf_counter()
        for v in chunk:
            rc.check(v)
        per.append((time.perf_counter() - t0) / len(chunk) * 1e6)
    cost = {"median_us": float(np.median(per)), "p99_us": float(np.percentile(per, 99))}

    healthy = {}
    for name, ramp, sg in (("rest", 0.0, sigma), ("ramp", 0.5, sigma), ("rest_at_noise_floor", 0.0, sigma * REPLAY_NOISE_FLOOR)):
        rc = fresh()
        hits = sum(rc.check(v) >= 0 for v in samples(rng, a.periods, sg, ramp))
        healthy[name] = {"periods": a.periods, "sigma_N": sg, "reported": hits}

    replays = []
    for length in a.lengths:
        for lag in a.lags:
            if lag < length:
                continue
            rc = fresh()
            data = samples(rng, lag, sigma)
            for v in data:
                rc.check(v)
            found = None
            for i, v in enumerate(data[:length]):   # the first `length` periods, sent again `lag` later
                if rc.check(v) >= 0:
                    found = i
                    break
            replays.append({"length": length, "lag": lag, "detected_after": found, "lag_found": rc.lag})
    out = {"windows": dict(zip(REPLAY_CHANNELS, fresh().windows)), "horizon_periods": fresh().size,
           "noise_floor": REPLAY_NOISE_FLOOR,
           "false_alarm_bound_per_period": REPLAY_FALSE_ALARM, "sigma_N": sigma, "cost": cost, "healthy": healthy,
           "replays": replays, "load_average": os.getloadavg()[0]}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
