"""`hoistctl bound`: what two semi-active dampers can do at best on one trip (controller.study.bound).
The handler imports the simulator and scipy when it is called. Not RT-safe."""
from __future__ import annotations

import json
import math

from controller.commands import add_command, add_direction_arg, fail, help_for, load_config_args


def _check(args) -> str | None:
    """The flag errors of `hoistctl bound`, naming the flag, its value and the allowed range."""
    if not (math.isfinite(args.segment) and 0.0 < args.segment <= 10.0):
        return f"--segment {args.segment}: allowed 0 < segment <= 10 s"
    for flag, v in (("--before", args.before), ("--after", args.after)):
        if not (math.isfinite(v) and 0.0 <= v <= 60.0):
            return f"{flag} {v}: allowed 0 .. 60 s"
    if args.before + args.after < args.segment:
        return (f"--before + --after = {args.before + args.after:g} s: must hold at least one --segment "
                f"({args.segment:g} s)")
    if args.max_evaluations < 1:
        return f"--max-evaluations {args.max_evaluations}: allowed >= 1"
    return None


def cmd_bound(args) -> int:
    """`hoistctl bound`: the bound of one case and disturbance set; one JSON object with --json."""
    error = _check(args)
    if error:
        return fail(error)
    from controller.study.bound import bound
    from plant_sim.sim.engine import Plant

    cfg = load_config_args(args)
    plant = Plant.from_config(cfg)
    doc = bound(plant, law=args.reference, segment_s=args.segment, before_s=args.before, after_s=args.after,
                max_evaluations=args.max_evaluations)
    doc.update(case=args.case, disturbance_set=args.disturbance, direction=plant.profile.direction_text)
    if args.json:
        print(json.dumps(doc))
    else:
        print(f"{args.case} ({args.disturbance}, {doc['direction']}): J_eta_max_bound = {doc['J_eta_max_bound']:.4f} "
              f"(Ms {doc['Ms_bound']:+.4f}, worst at {doc['t_worst_bound_s']:.2f} s) against {doc['reference']} "
              f"{doc['J_eta_max_reference']:.4f}; window {doc['window_s'][0]:.2f}..{doc['window_s'][1]:.2f} s, "
              f"{doc['evaluations']} evaluations, {doc['wall_s']:.0f} s")
    return 0


def add_bound(sub) -> None:
    """Register `hoistctl bound`."""
    b = add_command(sub, "bound", cmd_bound, "the best J_eta_max the two dampers reach with full knowledge",
                    disturbance="config", **help_for("bound"))
    b.add_argument("--case", default="nominal", help="nominal or a sensitivity level like e_0.04, a_0.80")
    add_direction_arg(b)
    b.add_argument("--reference", default="BLF-MRD-FT", choices=["SMC-MRD", "BLF-MRD", "BLF-MRD-FT"],
                   help="the law whose history fills the trip outside the window and starts the search")
    b.add_argument("--segment", type=float, default=0.1,
                   help="length of a constant-current segment [s] (default 0.1)")
    b.add_argument("--before", type=float, default=1.5,
                   help="window start before the reference's worst instant [s] (default 1.5)")
    b.add_argument("--after", type=float, default=0.5,
                   help="window end after the reference's worst instant [s] (default 0.5)")
    b.add_argument("--max-evaluations", type=int, default=1500,
                   help="budget of the optimiser's plant evaluations (default 1500)")
    b.add_argument("--json", action="store_true", help="print one JSON object")
