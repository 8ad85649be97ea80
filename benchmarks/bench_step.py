#!/usr/bin/env python3
"""One control step at N = 4: observer (Kalman predict + update at the current rope length) + control
law + attainable sets + projection + allocation + inverse + driver prediction.

Prints {"p50_us", "p99_us", "max_us", "reference_p50_us", "reference_p99_us", "ratio", ...}. The fast
step is the compiled path the service uses (controller.step.StepWorkspace.step: one fused compiled
call). The reference is a straightforward implementation of the same step:
filterpy's KalmanFilter with the model discretised by scipy's matrix exponential every step
(controller.observer.FilterpyObserver, exact=True) and the same pipeline run as plain Python
(`control_step.py_func`), no precomputation. Both run side by side on the same recorded plant data in
one process; ratio = reference_p99 / p99. Targets (issue 4): p99 <= 100 us, ratio >= 5.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from controller.observer import FilterpyObserver, KalmanObserver  # noqa: E402
from controller.pipeline import N_CTRL, control_step  # noqa: E402
from controller.reproduce import build_strategy  # noqa: E402
from controller.strategies import run  # noqa: E402
from plant_sim.config import load_config  # noqa: E402
from plant_sim.driver import driver_step  # noqa: E402
from plant_sim.engine import Plant  # noqa: E402
from plant_sim.mrd import f_mrd  # noqa: E402
from plant_sim.profile import profile_state  # noqa: E402


def make_step(plant, obs, cp, step_fn):
    b = plant.basis
    n = 2 * b.N + 1
    N = b.N
    out = np.zeros(N_CTRL)
    I_pred = np.zeros(2)
    a = plant.cfg["actuator"]

    def step(t, T1, T2, xm1, xm2, I1, I2, V1, V2):
        _, _, _, l, v, vdot = profile_state(t, plant.prof)
        obs.step(T1, T2, xm1, xm2, l, v, vdot)
        X = obs.X
        xmd1 = X[n + 2 * N] - b.phi1 @ X[n:n + N]
        xmd2 = X[n + 2 * N] - b.phi1 @ X[n + N:n + 2 * N]
        F1 = f_mrd(xm1, xmd1, I1, V1, plant.mrdp)
        F2 = f_mrd(xm2, xmd2, I2, V2, plant.mrdp)
        step_fn(X, T1, T2, xm1, xm2, xmd1, xmd2, V1, V2, F1, F2, l, v, vdot, F1 + F2, out[7], out[8], plant.pp, b.G, b.H,
                b.K0, b.R, b.phi1, plant.mrdp, cp, out)
        I_pred[0] = driver_step(I_pred[0], out[7], 2e-3, a["tau1"], a["r1max"], a["Imax"])
        I_pred[1] = driver_step(I_pred[1], out[8], 2e-3, a["tau2"], a["r2max"], a["Imax"])
        return out

    return step


def time_steps(step, r, idx, repeat_warm=50):
    for k in idx[:repeat_warm]:
        step(r["t"][k], r["T1"][k], r["T2"][k], r["xm1"][k], r["xm2"][k], r["I1"][k], r["I2"][k], 100.0, 100.0)
    ts = np.empty(len(idx))
    for j, k in enumerate(idx):
        t0 = time.perf_counter_ns()
        step(r["t"][k], r["T1"][k], r["T2"][k], r["xm1"][k], r["xm2"][k], r["I1"][k], r["I2"][k], 100.0, 100.0)
        ts[j] = (time.perf_counter_ns() - t0) / 1e3
    return ts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--steps", type=int, default=5000, help="fast steps timed")
    ap.add_argument("--reference-steps", type=int, default=1000, help="reference steps timed")
    args = ap.parse_args()
    cfg = load_config()
    plant = Plant.from_config(cfg)
    strat = build_strategy("BLF-MRD-FT", cfg)
    r = run(plant, strat, record_every=10)  # recorded plant data at 2 ms
    h = 1.0 / cfg["service"]["control_rate_hz"]
    sT = cfg["sensors"]["load_cell_noise_fs"] * cfg["sensors"]["load_cell_fs"]
    from controller.step import StepWorkspace

    ws = StepWorkspace(plant, strat, cfg)

    def fast(t, T1, T2, xm1, xm2, I1, I2, V1, V2):
        _, _, _, l, v, vdot = profile_state(t, plant.prof)
        return ws.step(T1, T2, xm1, xm2, I1, I2, l, v, vdot)

    ref = make_step(plant, FilterpyObserver(plant, h, sT, cfg["sensors"]["disp_noise"], exact=True), strat.params(),
                    control_step.py_func)
    n = r["t"].size
    idx = np.arange(min(args.steps, n - 1))
    t_fast = time_steps(fast, r, idx)
    t_ref = time_steps(ref, r, np.arange(min(args.reference_steps, n - 1)), repeat_warm=5)
    p = lambda a, q: float(np.percentile(a, q))  # noqa: E731
    out = {"p50_us": p(t_fast, 50), "p99_us": p(t_fast, 99), "max_us": float(t_fast.max()),
           "reference_p50_us": p(t_ref, 50), "reference_p99_us": p(t_ref, 99),
           "ratio": p(t_ref, 99) / p(t_fast, 99), "steps": int(idx.size), "reference_steps": int(t_ref.size),
           "N": plant.N, "observer_states": 2 * plant.n_state // 2 + 6,
           "targets": {"p99_us_max": 100.0, "ratio_min": 5.0}}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
