#!/usr/bin/env python3
"""Throughput of `hoistctl envelope` on Dask distributed: points per second per worker on a 1-worker and
a 2-worker LocalCluster (same sweep, side by side in one run), the scaling efficiency from 1 to 2
workers, and the cost of one point of the sweep against one plain closed-loop simulation of the same
point in this process: with `--feedback observer` (the sweep's default) the same output-feedback loop
(`controller.study.closed_loop.simulate_output_feedback`, what `hoistctl study output-feedback` calls),
with `--feedback full-state` the plain closed loop (`controller.study.mrd_strategies.run`, what `hoistctl
simulate` calls).

Prints one JSON object with at least {"points_per_s_per_worker", "efficiency_2_workers",
"point_cost_ratio", "workers"}. Targets: efficiency_2_workers >= 0.8 and point_cost_ratio <= 1.2 on the
project's 2-core machine.

Method: each cluster is started and warmed up first (one run per worker: the workers load the compiled
kernels from numba's cache), then the sweep's runs are timed from the first submission to the last
stored record ("compute_s" of run_envelope: scheduling, transfer of each record and its Parquet file
included). efficiency_2_workers = (throughput with 2 workers) / (2 x throughput with 1 worker).
point_cost_ratio = (1-worker seconds per run) / (median seconds of a plain simulation of the sweep's
points in this process). With `--repeats R` both clusters are measured R times, alternating, and the
medians are reported with [min, max] spreads. Another process competing for the cores lowers the
2-worker figure: report `load_avg_1min` with the result.

    python benchmarks/bench_envelope.py --json [--runs 8] [--repeats 1] [--strategy BLF-MRD-FT] [--feedback observer]
"""
from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _spec(n_runs: int, strategy: str, seed: int, feedback: str):
    from controller.study.envelope.spec import parse_spec

    return parse_spec({"sweep": {"sampling": "lhs", "samples": n_runs, "seed": seed, "strategies": [strategy],
                                 "feedback": feedback},
                       "fixed": {"profile.lift": 200.0, "profile.v_max": 8.0},
                       "factors": {"e": {"min": 0.02, "max": 0.08}, "a_h": {"min": 0.5, "max": 0.8}}},
                      "bench_envelope")


def _cluster_throughput(n_workers: int, n_runs: int, strategy: str, seed: int, cfg, feedback: str) -> dict:
    from controller.study.envelope.run import dask_client, run_envelope

    values = cfg.as_dict()
    with tempfile.TemporaryDirectory() as tmp, dask_client(None, n_workers) as client:
        warm = _spec(n_workers, strategy, seed + 1000, feedback)
        run_envelope(warm, values, values, cfg.hash, cfg.hash, Path(tmp) / "warm", client=client)
        info = run_envelope(_spec(n_runs, strategy, seed, feedback), values, values, cfg.hash, cfg.hash, Path(tmp) / "timed",
                            client=client)
    if info["errors"]:
        raise SystemExit(f"bench_envelope: {info['errors']} runs failed")
    return {"workers": n_workers, "runs": n_runs, "compute_s": info["compute_s"],
            "points_per_s": n_runs / info["compute_s"]}


def _plain_seconds(n_runs: int, strategy: str, seed: int, cfg, feedback: str) -> list[float]:
    from controller.study.envelope.evaluate import _output_feedback, point_overrides
    from controller.study.envelope.points import sweep_runs
    from controller.study.mrd_strategies import run
    from controller.study.reproduce import build_strategy
    from plant_sim.sim.engine import Plant

    spec = _spec(n_runs, strategy, seed, feedback)
    values = cfg.as_dict()
    out = []
    for r in sweep_runs(spec, cfg.hash, cfg.hash):
        ctrl, plant = point_overrides(spec, r.values, values, values)
        t0 = time.perf_counter()
        c = cfg.with_overrides(ctrl)
        s = build_strategy(strategy, c)
        res = (_output_feedback(Plant.from_config(cfg.with_overrides(plant)), s, c, r.seed) if feedback == "observer"
               else run(Plant.from_config(cfg.with_overrides(plant)), s))
        out.append(time.perf_counter() - t0)
        assert res.indices["J_eta_max"] > 0
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=8, help="runs per timed sweep (default 8)")
    p.add_argument("--repeats", type=int, default=1, help="alternating 1- and 2-worker measurements (default 1)")
    p.add_argument("--strategy", default="BLF-MRD-FT")
    p.add_argument("--seed", type=int, default=7)
    p.add_argument("--feedback", choices=("observer", "full-state"), default="observer",
                   help="what the law of the sweep's points sees (default observer, the sweep's default)")
    p.add_argument("--json", action="store_true", help="print only the JSON object")
    args = p.parse_args(argv)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    from controller.config import load_config

    cfg = load_config()
    plain = _plain_seconds(min(args.runs, 4), args.strategy, args.seed, cfg, args.feedback)     # also compiles the kernels
    one, two = [], []
    for k in range(args.repeats):
        one.append(_cluster_throughput(1, args.runs, args.strategy, args.seed + k, cfg, args.feedback))
        two.append(_cluster_throughput(2, args.runs, args.strategy, args.seed + k, cfg, args.feedback))
    pps1 = statistics.median(r["points_per_s"] for r in one)
    pps2 = statistics.median(r["points_per_s"] for r in two)
    plain_s = statistics.median(plain)
    eff = [b["points_per_s"] / (2 * a["points_per_s"]) for a, b in zip(one, two)]
    doc = {
        "workers": 2,
        "points_per_s_per_worker": pps2 / 2,
        "points_per_s_1_worker": pps1,
        "efficiency_2_workers": statistics.median(eff),
        "efficiency_spread": [min(eff), max(eff)],
        "point_cost_ratio": (1.0 / pps1) / plain_s,
        "plain_simulate_s": plain_s,
        "runs_per_sweep": args.runs,
        "repeats": args.repeats,
        "strategy": args.strategy,
        "feedback": args.feedback,
        "cpu_count": os.cpu_count(),
        "load_avg_1min": os.getloadavg()[0],
        "measurements": {"1_worker": one, "2_workers": two},
    }
    print(json.dumps(doc) if args.json else json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
