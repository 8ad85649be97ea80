#!/usr/bin/env python3
"""One control step at N = 4 (observer + law + projection + allocation + inverse + driver), the compiled
step beside a straightforward reference, interleaved step by step in one run.

Prints one JSON object: {"p50_us", "p99_us", "max_us", "reference_p50_us", "reference_p99_us", "ratio",
...}. p50/p99/ratio are medians over `--repeats` repeats (per repeat: percentiles over its steps,
ratio = reference p99 / fast p99); "spread" gives [min, max] over the repeats; max_us is the largest
single step seen in any repeat. Targets (issue 4): p99 <= 100 us, ratio >= 5.

Fast: `controller.law.step.StepWorkspace.step`, exactly what the service calls (one compiled call per
step). Reference (`controller.law.step.ReferenceStep`): filterpy's KalmanFilter on the model rebuilt and
discretised every step, numpy for the stroke estimates, the pipeline as plain Python
(`control_step.py_func`), no precomputation. Two discretisations, both timed: "reference" (the headline
ratio) uses the same RK4 transition as the fast step written as dense numpy products (same numerics,
and cheaper than the next one, so the stricter comparison); "reference_expm" uses scipy's matrix
exponential of the augmented system (what the benchmark timed before; more work than the fast step
does, so its ratio is reported but not quoted as the result).

Fairness: both get the same recorded plant data (the BLF-MRD-FT cycle at 2 ms) with seeded sensor noise;
l, v, vdot are inputs (precomputed, not timed). Each repeat takes a window of consecutive steps, the
windows spread over the whole cycle (rope length 50..~1000 m changes the matrix-exponential cost), both
steps reset at the start of a window. The two are interleaved per step so the other engineers' load on
this shared 2-core machine hits both alike. BLAS is limited to one thread (OPENBLAS_NUM_THREADS=1 unless
set): the service runs one control thread, and with OpenBLAS's default thread pool the reference stalls
for whole 4-8 ms scheduler slices when the second core is busy, which would inflate the ratio. GC is
collected and disabled while timing (the service runs with gc frozen and disabled). `--rt-priority P
--cpu C` runs the timed loops under SCHED_FIFO pinned to one CPU, as the service runs (reported in "rt");
without it, on a shared machine, p99 measures preemption by other processes as much as the code.
"""
from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # before numpy is imported (see the docstring)

import argparse  # noqa: E402
import gc  # noqa: E402
import json  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from controller.law.step import ReferenceStep, StepWorkspace  # noqa: E402
from controller.study.mrd_strategies import make_strategy, run  # noqa: E402
from controller.config import load_config  # noqa: E402
from plant_sim.sim.engine import Plant  # noqa: E402
from plant_sim.model.profile import profile_state  # noqa: E402

TARGET_P99_US = 100.0
TARGET_RATIO = 5.0


def recorded_inputs(plant, strat, cfg, seed: int) -> np.ndarray:
    """Rows [T1, T2, xm1, xm2, I1, I2, l, v, vdot] of the nominal cycle at the control period, with
    seeded load-cell and displacement noise. Not RT-safe."""
    r = run(plant, strat, record_every=10)  # plant dt 0.2 ms -> 2 ms
    s = cfg["sensors"]
    sT, sx = s["load_cell_noise_fs"] * s["load_cell_fs"], s["disp_noise"]
    rng = np.random.default_rng(seed)
    n = r["t"].size
    U = np.empty((n, 9))
    U[:, 0] = r["T1"] + rng.normal(0.0, sT, n)
    U[:, 1] = r["T2"] + rng.normal(0.0, sT, n)
    U[:, 2] = r["xm1"] + rng.normal(0.0, sx, n)
    U[:, 3] = r["xm2"] + rng.normal(0.0, sx, n)
    U[:, 4] = r["I1"]
    U[:, 5] = r["I2"]
    for k in range(n):
        _, _, _, U[k, 6], U[k, 7], U[k, 8] = profile_state(r["t"][k], plant.prof)
    return U


def time_window(fast, ref, refx, U: np.ndarray, start: int, steps: int, warm: int):
    """Per-step times [us] of fast, reference and expm reference, interleaved, over U[start:start+steps]."""
    tf = np.empty(steps)
    tr = np.empty(steps)
    tx = np.empty(steps)
    rows = [tuple(float(v) for v in U[k]) for k in range(start - warm, start + steps)]
    clock = time.perf_counter_ns
    for row in rows[:warm]:
        fast.step(*row)
        ref.step(*row)
        refx.step(*row)
    gc.collect()
    gc.disable()
    try:
        for j, row in enumerate(rows[warm:]):
            t0 = clock()
            fast.step(*row)
            t1 = clock()
            ref.step(*row)
            t2 = clock()
            refx.step(*row)
            t3 = clock()
            tf[j] = (t1 - t0) / 1e3
            tr[j] = (t2 - t1) / 1e3
            tx[j] = (t3 - t2) / 1e3
    finally:
        gc.enable()
    return tf, tr, tx


def _run_repeats(args, plant, strat, cfg, U, starts, warm):
    """One timed window per start step; returns (per-repeat statistics, largest fast step [us])."""
    per = []
    worst = 0.0
    p = lambda a, q: float(np.percentile(a, q))  # noqa: E731
    for start in starts:
        fast = StepWorkspace(plant, strat.law_params, cfg)
        ref = ReferenceStep(plant, strat.law_params, cfg, exact=False)
        refx = ReferenceStep(plant, strat.law_params, cfg, exact=True)
        tf, tr, tx = time_window(fast, ref, refx, U, start, args.steps, warm)
        per.append({"start_step": start, "l_m": [float(U[start, 6]), float(U[start + args.steps - 1, 6])],
                    "p50_us": p(tf, 50), "p99_us": p(tf, 99), "max_us": float(tf.max()),
                    "reference_p50_us": p(tr, 50), "reference_p99_us": p(tr, 99),
                    "ratio": p(tr, 99) / p(tf, 99), "ratio_p50": p(tr, 50) / p(tf, 50),
                    "reference_expm_p50_us": p(tx, 50), "reference_expm_p99_us": p(tx, 99),
                    "ratio_expm": p(tx, 99) / p(tf, 99)})
        worst = max(worst, float(tf.max()))
    return per, worst


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON object")
    ap.add_argument("--steps", type=int, default=3000, help="timed steps per repeat (each side)")
    ap.add_argument("--repeats", type=int, default=5, help="windows over the cycle; medians are quoted")
    ap.add_argument("--seed", type=int, default=1, help="sensor-noise seed")
    ap.add_argument("--rt-priority", type=int, default=None,
                    help="run the timed loops under SCHED_FIFO at this priority, as the service does (default: off; "
                         "on a shared machine this takes most of one core for the run)")
    ap.add_argument("--cpu", type=int, default=None, help="pin to this CPU (default: not pinned)")
    args = ap.parse_args()
    if args.steps < 100 or args.repeats < 1:
        ap.error(f"--steps must be >= 100 (got {args.steps}) and --repeats >= 1 (got {args.repeats})")
    cfg = load_config()
    plant = Plant.from_config(cfg)
    strat = make_strategy("BLF-MRD-FT", cfg)
    U = recorded_inputs(plant, strat, cfg, args.seed)
    warm = 20
    n = U.shape[0]
    if args.steps + warm > n:
        ap.error(f"--steps {args.steps} exceeds the cycle ({n - warm} steps of {n})")
    last = n - args.steps
    starts = [warm + (last - warm) * r // max(args.repeats - 1, 1) for r in range(args.repeats)]
    rt = None
    rt_report = []
    if args.rt_priority is not None or args.cpu is not None:
        from controller.runtime.rt_setup import RealtimeSetup

        rt = RealtimeSetup(priority=args.rt_priority, cpus=None if args.cpu is None else [args.cpu], lock_memory=True,
                           timer_slack_ns=None, dma_latency_us=None, freeze_gc=False)
        rt_report = [{"step": a, "ok": b, "detail": c} for a, b, c in rt.apply()]
    load0 = os.getloadavg()
    try:
        per, worst = _run_repeats(args, plant, strat, cfg, U, starts, warm)
    finally:
        if rt is not None:
            rt.restore()
    load1 = os.getloadavg()
    keys = ("p50_us", "p99_us", "reference_p50_us", "reference_p99_us", "ratio", "ratio_p50",
            "reference_expm_p50_us", "reference_expm_p99_us", "ratio_expm")
    med = {k: float(np.median([r[k] for r in per])) for k in keys}
    out = {"p50_us": med["p50_us"], "p99_us": med["p99_us"], "max_us": worst,
           "reference_p50_us": med["reference_p50_us"], "reference_p99_us": med["reference_p99_us"],
           "ratio": med["ratio"], "ratio_p50": med["ratio_p50"],
           "reference_expm": {"p50_us": med["reference_expm_p50_us"], "p99_us": med["reference_expm_p99_us"],
                              "ratio": med["ratio_expm"]},
           "spread": {k: [min(r[k] for r in per), max(r[k] for r in per)] for k in keys},
           "repeats": args.repeats, "steps_per_repeat": args.steps, "N": plant.N,
           "observer_states": int(StepWorkspace(plant, strat.law_params, cfg).xo.size),
           "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "rt": rt_report,
           "loadavg_1min": [load0[0], load1[0]], "cpus": os.cpu_count(),
           "targets": {"p99_us_max": TARGET_P99_US, "ratio_min": TARGET_RATIO},
           "met": {"p99_us": med["p99_us"] <= TARGET_P99_US, "ratio": med["ratio"] >= TARGET_RATIO},
           "per_repeat": per}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
