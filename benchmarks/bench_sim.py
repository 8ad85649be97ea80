#!/usr/bin/env python3
"""Speed of the simulation engine: the nominal 84 s UC cycle at N = 4, dt = 0.2 ms (420,000 RK4 steps).

Prints one JSON object {"wall_s", "reference_wall_s", "ratio", ...}. wall_s is the median of --repeat
runs of the compiled engine (compilation excluded: it is cached and warmed up first). The reference is
the plain-numpy RK4 oracle of tests/oracles/numpy_rk4.py on the same model; by default it is timed on
the first --reference-steps steps and scaled linearly to the full cycle (its cost per step is
constant), or on the whole cycle with --full-reference. Both are run in the same process, side by side,
so the ratio is robust to the machine's background load. Agreement of the two is checked on the timed
reference segment (max relative difference of the dynamic tension).

Targets: wall_s <= 2 s, ratio >= 10. closed_loop_wall_s: the nominal BLF-MRD cycle
at dt = 0.2 ms with the whole pipeline (model, law, attainable sets, projection, allocation, inverse,
driver) every step, median of --repeat runs; target <= 3 s. closed_loop_ft_wall_s: the same for the
feedthrough formulation.
"""
from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

from controller.config import load_config  # noqa: E402
from plant_sim.sim.engine import Plant, simulate  # noqa: E402
from plant_sim.sim.strategies import Uncontrolled  # noqa: E402
from tests.oracles import numpy_rk4  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print only the JSON object")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--reference-steps", type=int, default=4200)
    ap.add_argument("--full-reference", action="store_true")
    args = ap.parse_args()

    cfg = load_config()
    plant = Plant.from_config(cfg)
    dt = cfg["model"]["dt"]
    nsteps = int(round(plant.profile.tf / dt))
    simulate(plant, Uncontrolled(), t_end=10 * dt)  # warm-up (loads the compiled cache)
    walls = []
    for _ in range(args.repeat):
        t0 = time.perf_counter()
        res = simulate(plant, Uncontrolled())
        walls.append(time.perf_counter() - t0)
    ref_steps = nsteps if args.full_reference else min(args.reference_steps, nsteps)
    t0 = time.perf_counter()
    t_ref, T_ref, _ = numpy_rk4.run(plant, dt, ref_steps)
    ref_seg = time.perf_counter() - t0
    ref_wall = ref_seg * nsteps / ref_steps
    T1d_ref = T_ref[:, 0] - plant.rope.T1s
    T1d = res["T1"][: ref_steps + 1] - plant.rope.T1s
    agree = float(np.max(np.abs(T1d - T1d_ref)) / np.max(np.abs(T1d_ref)))
    wall = statistics.median(walls)
    from controller.study.mrd_strategies import make_strategy, run

    cl = {}
    for key, form in (("closed_loop_wall_s", "paper"), ("closed_loop_ft_wall_s", "feedthrough")):
        strat = make_strategy("BLF-MRD", cfg, formulation=form)
        run(plant, strat, t_end=10 * dt)  # warm-up
        ws = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            run(plant, strat)
            ws.append(time.perf_counter() - t0)
        cl[key] = statistics.median(ws)
    out = {"wall_s": wall, "reference_wall_s": ref_wall, "ratio": ref_wall / wall, **cl,
           "steps": nsteps, "runs_s": walls, "reference_steps_timed": ref_steps,
           "reference_extrapolated": ref_steps != nsteps, "oracle_max_rel_diff": agree,
           "targets": {"wall_s_max": 2.0, "ratio_min": 10.0, "closed_loop_wall_s_max": 3.0}}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
