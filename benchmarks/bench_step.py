#!/usr/bin/env python3
"""One control step at N = 4 (observer + law + projection + allocation + inverse + driver), the compiled
step beside a straightforward reference, interleaved step by step in one run.

Prints one JSON object: {"p50_us", "p99_us", "max_us", "reference_p50_us", "reference_p99_us", "ratio",
...}. p50/p99/ratio are medians over `--repeats` repeats (per repeat: percentiles over its steps,
ratio = reference p99 / fast p99); "spread" gives [min, max] over the repeats; max_us is the largest
single step seen in any repeat. Targets: p99 <= 100 us, ratio >= 5.

Fast: `controller.law.step.StepWorkspace.step`, exactly what the service calls (one compiled call per
step). Reference (`tests.oracles.reference_step.ReferenceStep`): filterpy's KalmanFilter on the model rebuilt and
discretised every step, numpy for the stroke estimates, the pipeline as plain Python
(`control_period.py_func`), no precomputation. Two discretisations, both timed: "reference" (the headline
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

`--baseline [REV]` (default REV: BASELINE) times the fast step of this tree against the fast step of
git revision REV instead of the references: controller/law/*.py of REV that its step imports are
extracted into a temporary package (`_baseline_law`, kept in BASELINE_DIR so numba's cache survives
between runs) and both run in this process on the same plant, inputs and law parameters, interleaved
step by step (which one goes first alternates every step). Prints {"new": {p50_us, p99_us, max_us},
"baseline": {...}, "ratio_p99", "ratio_p50" (new / baseline, medians over the repeats), "cpu" (the
same from the thread's CPU time of each call, which leaves out preemption by other processes: the
figure to compare on a loaded machine), "identical" (every output row, estimate and covariance
bit-equal over every timed step)}.
"""
from __future__ import annotations

import os

for _v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_v, "1")  # before numpy is imported (see the docstring)

import argparse  # noqa: E402
import gc  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import re  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from types import SimpleNamespace  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from controller.law.step import StepWorkspace  # noqa: E402
from controller.study.mrd_strategies import make_strategy, run  # noqa: E402
from controller.config import load_config  # noqa: E402
from plant_sim.sim.engine import Plant  # noqa: E402
from plant_sim.model.profile import profile_state  # noqa: E402
from tests.oracles.reference_step import ReferenceStep  # noqa: E402

TARGET_P99_US = 100.0
TARGET_RATIO = 5.0
BASELINE = "e7e28b5"   # the step before its kernels took bundled arguments
BASELINE_DIR = Path(tempfile.gettempdir()) / "bench_step_baseline"


def load_baseline(rev: str):
    """controller/law/step.py of `rev` and the controller.law modules it imports (transitively), as the
    package `_baseline_law`; returns its step module. Files are rewritten only when their text changes,
    so numba's on-disk cache of an unchanged baseline stays valid. Not RT-safe."""
    pkg = BASELINE_DIR / rev / "_baseline_law"
    pkg.mkdir(parents=True, exist_ok=True)
    (pkg / "__init__.py").touch()
    todo, done = ["step"], set()
    while todo:
        m = todo.pop()
        if m in done:
            continue
        done.add(m)
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:controller/law/{m}.py"], check=True,
                             capture_output=True, text=True).stdout
        todo += re.findall(r"^from controller\.law\.(\w+) import", src, flags=re.M)
        src = src.replace("from controller.law.", "from _baseline_law.")
        f = pkg / f"{m}.py"
        if not f.exists() or f.read_text() != src:
            f.write_text(src)
    sys.path.insert(0, str(pkg.parent))
    return importlib.import_module("_baseline_law.step")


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


def time_window(steppers, U: np.ndarray, start: int, steps: int, warm: int, alternate: bool = False,
                compare: bool = False):
    """Per-step times [us] of each stepper over U[start:start+steps], interleaved step by step (in the
    given order, or with the order reversed every other step if `alternate`): wall-clock times, and the
    thread's CPU times of the same calls (which leave out the time other processes held the core).
    `compare`: also whether every stepper's output row, estimate `xo` and covariance `Po` are bit-equal
    to the first's after every step (checked outside the timed calls)."""
    times = [np.empty(steps) for _ in steppers]
    cpu = [np.empty(steps) for _ in steppers]
    rows = [tuple(float(v) for v in U[k]) for k in range(start - warm, start + steps)]
    order = list(range(len(steppers)))
    clock = time.perf_counter_ns
    cpu_clock = time.thread_time_ns
    identical = True
    for row in rows[:warm]:
        for st in steppers:
            st.step(*row)
    gc.collect()
    gc.disable()
    try:
        for j, row in enumerate(rows[warm:]):
            for i in (order[::-1] if alternate and j % 2 else order):
                c0 = cpu_clock()
                t0 = clock()
                steppers[i].step(*row)
                t1 = clock()
                c1 = cpu_clock()
                times[i][j] = (t1 - t0) / 1e3
                cpu[i][j] = (c1 - c0) / 1e3
            if compare:
                a = steppers[0]
                identical &= all(np.array_equal(a.out, b.out) and np.array_equal(a.xo, b.xo)
                                 and np.array_equal(a.Po, b.Po) for b in steppers[1:])
    finally:
        gc.enable()
    return times, cpu, identical


def _pct(a, q) -> float:
    return float(np.percentile(a, q))


def _run_repeats(args, plant, law, cfg, U, starts, warm):
    """One timed window per start step; returns (per-repeat statistics, largest fast step [us])."""
    per = []
    worst = 0.0
    p = _pct
    for start in starts:
        fast = StepWorkspace(plant, law, cfg)
        ref = ReferenceStep(plant, law, cfg, exact=False)
        refx = ReferenceStep(plant, law, cfg, exact=True)
        (tf, tr, tx), _, _ = time_window([fast, ref, refx], U, start, args.steps, warm)
        per.append({"start_step": start, "l_m": [float(U[start, 6]), float(U[start + args.steps - 1, 6])],
                    "p50_us": p(tf, 50), "p99_us": p(tf, 99), "max_us": float(tf.max()),
                    "reference_p50_us": p(tr, 50), "reference_p99_us": p(tr, 99),
                    "ratio": p(tr, 99) / p(tf, 99), "ratio_p50": p(tr, 50) / p(tf, 50),
                    "reference_expm_p50_us": p(tx, 50), "reference_expm_p99_us": p(tx, 99),
                    "ratio_expm": p(tx, 99) / p(tf, 99)})
        worst = max(worst, float(tf.max()))
    return per, worst


def _run_baseline(args, old, plant, law, cfg, U, starts, warm) -> dict:
    """New fast step against the baseline revision's step module `old`, interleaved; medians over the
    repeats."""
    old_strategy = SimpleNamespace(params=lambda: law.vector)   # what the baseline StepWorkspace reads
    per = []
    identical = True
    for start in starts:
        new_ws = StepWorkspace(plant, law, cfg)
        old_ws = old.StepWorkspace(plant, old_strategy, cfg)
        (tn, to), (cn, co), same = time_window([new_ws, old_ws], U, start, args.steps, warm, alternate=True,
                                               compare=True)
        identical &= same
        per.append({"start_step": start, "new_p50_us": _pct(tn, 50), "new_p99_us": _pct(tn, 99),
                    "new_max_us": float(tn.max()), "baseline_p50_us": _pct(to, 50), "baseline_p99_us": _pct(to, 99),
                    "baseline_max_us": float(to.max()), "ratio_p99": _pct(tn, 99) / _pct(to, 99),
                    "ratio_p50": _pct(tn, 50) / _pct(to, 50),
                    "new_cpu_p50_us": _pct(cn, 50), "new_cpu_p99_us": _pct(cn, 99),
                    "baseline_cpu_p50_us": _pct(co, 50), "baseline_cpu_p99_us": _pct(co, 99),
                    "ratio_cpu_p99": _pct(cn, 99) / _pct(co, 99), "ratio_cpu_p50": _pct(cn, 50) / _pct(co, 50)})
    med = {k: float(np.median([r[k] for r in per])) for k in per[0] if k != "start_step"}
    return {"baseline_rev": args.baseline,
            "new": {"p50_us": med["new_p50_us"], "p99_us": med["new_p99_us"],
                    "max_us": max(r["new_max_us"] for r in per)},
            "baseline": {"p50_us": med["baseline_p50_us"], "p99_us": med["baseline_p99_us"],
                         "max_us": max(r["baseline_max_us"] for r in per)},
            "ratio_p99": med["ratio_p99"], "ratio_p50": med["ratio_p50"],
            "cpu": {"new": {"p50_us": med["new_cpu_p50_us"], "p99_us": med["new_cpu_p99_us"]},
                    "baseline": {"p50_us": med["baseline_cpu_p50_us"], "p99_us": med["baseline_cpu_p99_us"]},
                    "ratio_p99": med["ratio_cpu_p99"], "ratio_p50": med["ratio_cpu_p50"]},
            "spread": {k: [min(r[k] for r in per), max(r[k] for r in per)]
                       for k in ("ratio_p99", "ratio_p50", "ratio_cpu_p99", "ratio_cpu_p50")},
            "identical": bool(identical), "per_repeat": per}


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
    ap.add_argument("--baseline", nargs="?", const=BASELINE, default=None, metavar="REV",
                    help=f"time the fast step against the one of git revision REV (default {BASELINE}) instead of "
                         "the references")
    args = ap.parse_args()
    if args.steps < 100 or args.repeats < 1:
        ap.error(f"--steps must be >= 100 (got {args.steps}) and --repeats >= 1 (got {args.repeats})")
    cfg = load_config()
    plant = Plant.from_config(cfg)
    strat = make_strategy("BLF-MRD-FT", cfg)
    law = strat.law_params
    U = recorded_inputs(plant, strat, cfg, args.seed)
    warm = 20
    n = U.shape[0]
    if args.steps + warm > n:
        ap.error(f"--steps {args.steps} exceeds the cycle ({n - warm} steps of {n})")
    last = n - args.steps
    starts = [warm + (last - warm) * r // max(args.repeats - 1, 1) for r in range(args.repeats)]
    old = None
    if args.baseline is not None:
        # compiled (or loaded from numba's cache) before any real-time set-up
        old = load_baseline(args.baseline)
        old.StepWorkspace(plant, SimpleNamespace(params=lambda: law.vector), cfg).step(*U[warm])
        StepWorkspace(plant, law, cfg).step(*U[warm])
    rt = None
    rt_report = []
    if args.rt_priority is not None or args.cpu is not None:
        from controller.runtime.rt_setup import RealtimeSetup

        rt = RealtimeSetup(priority=args.rt_priority, cpus=None if args.cpu is None else [args.cpu], lock_memory=True,
                           timer_slack_ns=None, dma_latency_us=None, freeze_gc=False)
        rt_report = [{"step": a, "ok": b, "detail": c} for a, b, c in rt.apply()]
    load0 = os.getloadavg()
    try:
        if args.baseline is not None:
            base = _run_baseline(args, old, plant, law, cfg, U, starts, warm)
        else:
            per, worst = _run_repeats(args, plant, law, cfg, U, starts, warm)
    finally:
        if rt is not None:
            rt.restore()
    load1 = os.getloadavg()
    if args.baseline is not None:
        base.update({"repeats": args.repeats, "steps_per_repeat": args.steps, "N": plant.N,
                     "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "rt": rt_report,
                     "loadavg_1min": [load0[0], load1[0]], "cpus": os.cpu_count()})
        print(json.dumps(base))
        return 0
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
           "observer_states": int(StepWorkspace(plant, law, cfg).xo.size),
           "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS"), "rt": rt_report,
           "loadavg_1min": [load0[0], load1[0]], "cpus": os.cpu_count(),
           "targets": {"p99_us_max": TARGET_P99_US, "ratio_min": TARGET_RATIO},
           "met": {"p99_us": med["p99_us"] <= TARGET_P99_US, "ratio": med["ratio"] >= TARGET_RATIO},
           "per_repeat": per}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
