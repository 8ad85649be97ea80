"""The `hoistctl` sub-commands of the deployed service: `run` (the control service, systemd ExecStart),
`check-config` (validate and print a configuration) and `bus-load` (the CAN bus-load budget).

Real-time path: this module and its handlers import nothing from controller.study / ops / bench / cli,
nor matplotlib, rich or scipy.optimize; each handler imports what it runs when it is called.
Not RT-safe (command-line set-up; `run_service` then owns the real-time loop).
"""
from __future__ import annotations

import json

from controller.commands import add_command, help_for, fail, load_config_args


def cmd_run(args) -> int:
    """`hoistctl run`: the control service until SIGTERM. Not RT-safe (set-up, then hands over)."""
    from controller.service.journal_log import setup_logging
    from controller.service.runner import run_service

    setup_logging()  # at start-up: journald priorities for the loop's and the RT set-up's log records
    cfg = load_config_args(args)
    try:
        if args.lockstep and args.time_scale != 1.0:
            return fail(f"--lockstep with --time-scale {args.time_scale:g}: choose one (lock-step has no time scale)")
        if args.can_log is not None:
            from io_adapters.can.buslog import check_log_path
            check_log_path(args.can_log)
        return run_service(cfg, time_scale=args.time_scale, auto_reset=args.hil_auto_reset,
                           stats_json=args.stats_json, lockstep=args.lockstep, can_log=args.can_log)
    except ValueError as exc:
        return fail(str(exc))


def cmd_check_config(args) -> int:
    """`hoistctl check-config`: the validated configuration with its hash and each value's source, after the
    same start-up checks `hoistctl run` makes (controller/service/preflight.py `check_start`)."""
    from controller.config import SCHEMA, load_config
    from controller.service.preflight import check_start

    cfg = load_config(args.file)
    check_start(cfg)
    if args.json:
        print(json.dumps({"path": cfg.path, "hash": cfg.hash, "config": cfg.as_dict()}))
        return 0
    print(f"# {cfg.path}: valid; hash {cfg.hash}")
    for section, fields in SCHEMA.items():
        print(f"[{section}]")
        for key, f in fields.items():
            v = cfg[section][key]
            print(f"  {key:20s} = {v!r:>16} {f.unit:10s} # {cfg.source(section + '.' + key)}")
    return 0


def cmd_bus_load(args) -> int:
    """`hoistctl bus-load`: the budget table (or JSON); exit status 1 when the load exceeds the limit."""
    from controller.config import load_config
    from io_adapters.can import budget, format_table

    cfg = load_config(args.config)
    b = budget(None, cfg["service"]["control_rate_hz"], bitrate=cfg["can"]["bitrate"])
    if args.json:
        print(json.dumps(b))
    else:
        print(format_table(b))
    return 0 if b["within_limit"] else 1


def add_run(sub) -> None:
    """Register `hoistctl run`."""
    rn = add_command(sub, "run", cmd_run, "the control service (systemd unit ExecStart)", **help_for("run"))
    rn.add_argument("--time-scale", type=float, default=1.0, metavar="K",
                    help="HIL on slow machines: K wall seconds per loop second (same K as `hoistctl plant`)")
    rn.add_argument("--lockstep", action="store_true",
                    help="HIL on machines too slow for any time scale: take turns with `hoistctl plant --lockstep`, "
                         "one control period each (not a real-time run)")
    rn.add_argument("--hil-auto-reset", action="store_true",
                    help="HIL bench only: re-arm a FAULT by itself once the inputs are healthy (default: operator)")
    rn.add_argument("--stats-json", action="store_true",
                    help="at stop, print one JSON object: interlock, input-fault and bus counters, loop statistics")
    rn.add_argument("--can-log", metavar="FILE", default=None,
                    help="log every bus frame to FILE, format from the extension (.log, .asc, .blf; docs/replay.md)")


def add_bus_load(sub) -> None:
    """Register `hoistctl bus-load`."""
    bl = sub.add_parser("bus-load", help="CAN bus-load budget from the DBC cycle times at the configured rate",
                        **help_for("bus-load"))
    bl.add_argument("--config", default=None)
    bl.add_argument("--json", action="store_true")
    bl.set_defaults(func=cmd_bus_load)


def add_check_config(sub) -> None:
    """Register `hoistctl check-config`."""
    cc = sub.add_parser("check-config", help="validate a configuration file; print it with its hash",
                        **help_for("check-config"))
    cc.add_argument("file", nargs="?", default=None, help="configuration TOML (default: config/hoist.toml)")
    cc.add_argument("--json", action="store_true")
    cc.set_defaults(func=cmd_check_config)
