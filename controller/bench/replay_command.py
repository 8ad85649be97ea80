"""`hoistctl replay FILE`: a CAN log (candump .log, .asc, .blf, ...) run back through the control service
offline (controller/bench/replay.py), with the service's frames compared to the logged ones.
Not RT-safe (bench tool).
"""
from __future__ import annotations

import json
import sys

from controller.commands import add_command, help_for, fail, load_config_args


def cmd_replay(args) -> int:
    """`hoistctl replay`: indices, loop block and the comparison as text or one JSON object (the keys of
    `hoistctl demo --json` plus "replay"); `--out DIR` the plots. Exit status 2 for a bad log."""
    from controller.bench.replay import ReplayError, run_replay

    cfg = load_config_args(args)
    try:
        doc = run_replay(cfg, args.file)
    except ReplayError as exc:
        return fail(str(exc))
    plots = None
    if args.out:
        from controller.bench.replay_plots import plot_replay
        plots = plot_replay(doc, cfg, args.out)
    cmp_ = doc["comparison"]
    if args.json:
        out = dict(doc["run"])
        out["loop"] = doc["loop"]
        out["direction"], out["payload_kg"] = doc["direction"], doc["payload_kg"]
        out["demo"] = {k: doc[k] for k in ("cycles", "realtime", "stop_reason", "interlock", "strategy", "config_hash")}
        # a replay runs one cycle per logged period: no period is skipped
        out["demo"].update(periods=doc["cycles"], rt_setup=[], idle_s=None, plant_config=None, plant_config_hash=doc["config_hash"])
        out["demo"]["io"] = doc["io"]["input_faults"]
        out["demo"]["telemetry"] = None
        v = doc["verdict"]
        for k in ("verdict", "eta_max_at_s", "interlock", "failures", "plc_stop_t", "plc_held_s"):
            out[k] = v[k]
        out["driver_lag"] = doc["driver_lag"]
        out["advisory"] = None   # the demo's PLC answer: a replay has no PLC (the logged frames are compared)
        out["replay"] = {"comparison": cmp_, "log": doc["log"], "plots": plots}
        print(json.dumps(out))
        return 0
    r, lg = doc["run"], doc["log"]
    print(f"replay {lg['path']}: {lg['frames']} frames ({lg['unknown_ids']} unknown IDs skipped), {doc['cycles']} "
          f"periods at {doc['loop']['rate_hz']:g} Hz; interlock {doc['interlock']['state']}")
    print(f"measured: J_eta_max = {r['J_eta_max']:.4f}  Ms = {r['Ms']:+.4f}  Tv = {r['Tv_s']:.2f} s  "
          f"J_eta_tilde_rms = {r['J_eta_tilde_rms']:.4f}")
    dI = cmp_["max_abs_dI_A"]
    print(f"compared {cmp_['frames_compared']} service frames: max |dI| coil 1 {dI['coil1']:.4f} A, coil 2 "
          f"{dI['coil2']:.4f} A; {cmp_['current_mismatches']} current and {cmp_['interlock_mismatches']} interlock "
          f"mismatches" + (f"; frame counts differ: {', '.join(cmp_['count_mismatch'])}"
                           if cmp_["count_mismatch"] else ""))
    if plots is not None:
        print(f"plots in {plots['out']}: {', '.join(plots['files'])}", file=sys.stderr)
    return 0


def add_replay(sub) -> None:
    """Register `hoistctl replay`."""
    rp = add_command(sub, "replay", cmd_replay, "run a recorded CAN log back through the control service, offline",
                     **help_for("replay"))
    rp.add_argument("file", help="CAN log: candump .log, .asc, .blf, ... (python-can LogReader; docs/replay.md)")
    rp.add_argument("--out", default=None, metavar="DIR", help="write the plots of `hoistctl plot` for the replay")
    rp.add_argument("--json", action="store_true",
                    help="one JSON object: the keys of `hoistctl demo --json` plus the comparison")
