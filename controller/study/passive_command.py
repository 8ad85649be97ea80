"""`hoistctl passive`: the best passive setting of the MRDs for the configuration -- constant coil
currents (I1, I2) minimising J_eta_max over the trip (plant_sim/sim/passive_currents.py). The service
falls back to them on loop, estimator and driver-tracking faults (docs/interlocks.md "Degraded modes");
their values live in config/hoist.toml `[service] passive_I1_A`, `passive_I2_A` with this command and the
configuration hash as their source. Not RT-safe (offline study).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from controller.commands import add_command, fail, help_for, load_config_args


def cmd_passive(args) -> int:
    """`hoistctl passive`: run the search; print the optimum (or --json), optionally write --out."""
    from plant_sim.sim.passive_currents import passive_search

    if not args.jobs >= 1:
        return fail(f"--jobs = {args.jobs}: must be >= 1")
    cfg = load_config_args(args)
    Imax = cfg["actuator"]["Imax"]
    if not (0.0 < args.step <= Imax):
        return fail(f"--step = {args.step} A: must be in (0, actuator.Imax = {Imax} A]")
    try:
        stop_at = tuple(float(x) for x in args.stop_at.split(",")) if args.stop_at else ()
    except ValueError:
        return fail(f"--stop-at = {args.stop_at!r}: a comma-separated list of trip times in seconds, e.g. 2,10,19")
    n = [0]

    def tick(point):
        n[0] += 1
        print(f"hoistctl passive: simulation {n[0]}: I = {point[0]:.3f}/{point[1]:.3f} A", file=sys.stderr, flush=True)

    try:
        result = passive_search(cfg, jobs=args.jobs, step_A=args.step, progress=tick, stop_at=stop_at)
    except ValueError as exc:
        return fail(f"--stop-at: {exc}")
    over = f" --stop-at {args.stop_at}" if stop_at else ""
    source = (f"hoistctl passive{over} (config {result['config_hash']}): J_eta_max {result['J_eta_max']:.4f} "
              f"vs {result['J_eta_max_0A']:.4f} at 0 A (docs/interlocks.md)")
    result["source"] = source
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(result, indent=1) + "\n")
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"best passive setting: I1 = {result['I1_A']:.3f} A, I2 = {result['I2_A']:.3f} A: J_eta_max = "
          f"{result['J_eta_max']:.4f} (0 A: {result['J_eta_max_0A']:.4f}; eta_max {result['eta_max']:g}), "
          f"{result['n_simulations']} simulations")
    print("config/hoist.toml [service]:")
    print(f'passive_I1_A = {{ value = {result["I1_A"]:.3f}, unit = "A", source = "{source}" }}')
    print(f'passive_I2_A = {{ value = {result["I2_A"]:.3f}, unit = "A", source = "{source}" }}')
    return 0


def add_passive(sub) -> None:
    """Register `hoistctl passive`."""
    p = add_command(sub, "passive", cmd_passive,
                    "best passive setting: constant MRD currents minimising J_eta_max (docs/interlocks.md)",
                    disturbance="config", **help_for("passive"))
    p.add_argument("--jobs", type=int, default=2, help="parallel simulations (default 2)")
    p.add_argument("--step", type=float, default=0.025, help="finest current step [A] (default 0.025)")
    p.add_argument("--json", action="store_true", help="print the result (every evaluated point) as one JSON object")
    p.add_argument("--out", default=None, help="also write the JSON result to this file")
    p.add_argument("--stop-at", default="", metavar="T,T,...",
                   help="also judge the trip stopped by the PLC at these trip times [s] (a FAULT there): "
                        "J_eta_max is the worst of the trip carried on and the stopped trips")
