#!/usr/bin/env python3
"""The interlock on whole trips through the service and the CAN plant (the composition of ``hoistctl demo``
on the simulated clock: controller/bench/faults_matrix.py ``Rig``), with the plant's sensor noise on:
nuisance trips under load-cell noise, and the order of WARN and TRIP on a developing breach.

Cases (``--case``, repeatable):

* ``noise:FS:RATE``  load-cell noise ``sensors.load_cell_noise_fs = FS`` at ``service.control_rate_hz =
  RATE`` on the design-basis trip (e.g. ``noise:0.01:200``);
* ``combined``  the combined case of docs/method.md §9 (conveyance.e = 0.08 m, profile.a_h = 0.80 m/s^2,
  conveyance.ms = 50 t) with the rope-length creep at the 40 t budget (disturbance.delta_L = -2.0e-3): a
  breach develops in the plant.

    python benchmarks/bench_interlock.py [--case noise:0.01:200 ...] [--seconds S]

Prints one JSON object: per case the derived eta filter (alpha, tau_s, sigma_f), the true maximum |eta|
of the plant (before any trip), the filtered maximum, the interlock transitions [t_s, state, reason],
the first TRIP and the onset of the uninterrupted WARN before it (time, reason, true and filtered eta
then; without a TRIP the first WARN) and the lead of that WARN on the TRIP.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

DEFAULT_CASES = ("noise:0.005:500", "noise:0.01:500", "noise:0.01:200", "combined")
# the fault matrix's developing-breach case (controller/bench/faults_matrix.py COMBINED: the combined case
# with the rope-length creep at the 40 t budget; the design basis alone does not breach)
COMBINED = {"conveyance.e": 0.08, "profile.a_h": 0.80, "conveyance.ms": 50000.0, "profile.stop_decel": 0.80,
            "disturbance.delta_L": -2.0e-3}


def overrides(case: str) -> dict:
    if case == "combined":
        return dict(COMBINED)
    parts = case.split(":")
    if len(parts) != 3 or parts[0] != "noise":
        raise SystemExit(f"bench_interlock: --case {case!r}: expected combined or noise:FS:RATE (e.g. noise:0.01:200)")
    return {"sensors.load_cell_noise_fs": float(parts[1]), "service.control_rate_hz": float(parts[2])}


def run_case(case: str, seconds: float | None) -> dict:
    import numpy as np

    from controller.bench.faults_matrix import run_trip
    from controller.config import load_config
    from controller.safety.interlock import REASON_NAMES, STATE_NAMES, TRIP, WARN

    cfg = load_config().with_overrides(overrides(case))
    tt = run_trip(cfg, seconds)
    trace, rate = tt.trace, tt.rate
    transitions, prev = [], None
    for k, s, r in trace:
        if (s, r) != prev:
            transitions.append([round(k / rate, 4), STATE_NAMES[s], REASON_NAMES[r]])
            prev = (s, r)
    armed = tt.armed()
    trip = tt.first(lambda s, r: s >= TRIP, armed)
    warn = tt.warn_onset(trip) if trip is not None else tt.first(lambda s, r: s == WARN, armed)
    warn = warn if warn is not None and trace[warn][1] == WARN else None
    end = trip if trip is not None else len(trace)
    d = tt.design

    def at(i):
        if i is None:
            return None
        k, s, r = trace[i]
        return {"t_s": round(k / rate, 4), "state": STATE_NAMES[s], "reason": REASON_NAMES[r],
                "true_eta": round(abs(tt.true_eta[i]), 5), "eta_f": round(abs(tt.eta_f[i]), 5)}

    return {"case": case, "rate_hz": rate, "load_cell_noise_fs": cfg["sensors"]["load_cell_noise_fs"],
            "filter": {"alpha": round(d.alpha, 5), "tau_s": round(d.tau, 4), "sigma_f": round(d.sigma_f, 5)},
            "true_eta_max_before_trip": round(float(np.max(np.abs(tt.true_eta[armed:end]))), 5),
            "eta_f_max_before_trip": round(float(np.max(np.abs(tt.eta_f[armed:end]))), 5),
            "first_warn": at(warn), "first_trip": at(trip),
            "warn_lead_s": (round((trace[trip][0] - trace[warn][0]) / rate, 4)
                            if warn is not None and trip is not None and warn < trip else None),
            "transitions": transitions[:30]}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--case", action="append", default=None, help="noise:FS:RATE or combined (repeatable)")
    ap.add_argument("--seconds", type=float, default=None, help="simulated seconds per case (default: the trip + 2 s)")
    args = ap.parse_args(argv)
    cases = args.case or list(DEFAULT_CASES)
    for c in cases:
        overrides(c)
    print(json.dumps({"cases": [run_case(c, args.seconds) for c in cases]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
