"""The `hoistctl` operator sub-commands: `monitor` (live dashboard over Zenoh), `record` (telemetry to
MCAP), `plot` (PNG plots of a recording), `events` (the interlock event log) and `ack` (acknowledge a
latched TRIP/FAULT). Each handler imports its tool (zenoh, rich, matplotlib) when it is called.
Not RT-safe (operator tools).
"""
from __future__ import annotations

import json

from controller.commands import add_command, describe, help_for, fail, load_config_args


def cmd_monitor(args) -> int:
    """`hoistctl monitor`: checks its periods, then runs the dashboard until Ctrl-C or --seconds."""
    from controller.ops.monitor import run_monitor

    for flag in ("seconds", "interval", "timeout"):
        v = getattr(args, flag)
        if v is not None and not v > 0:
            return fail(f"--{flag} = {v}: must be > 0")
    return run_monitor(args)


def cmd_record(args) -> int:
    """`hoistctl record`: telemetry to an MCAP file."""
    from controller.ops.recorder import run_record

    return run_record(args)


def cmd_plot(args) -> int:
    """`hoistctl plot`: PNG plots of a recording; prints what was written as JSON."""
    from controller.ops.plot_recording import plot_recording

    print(json.dumps(plot_recording(args.file, args.out)))
    return 0


def cmd_events(args) -> int:
    """`hoistctl events`: list and filter the event log of the configuration (or --log)."""
    from controller.ops.events_cli import cmd_events as run

    return run(args, load_config_args(args))


def cmd_ack(args) -> int:
    """`hoistctl ack`: SIGUSR1 to the service and, with --wait, its ack record."""
    from controller.ops.events_cli import cmd_ack as run

    return run(args, load_config_args(args))


def add_monitor(sub) -> None:
    """Register `hoistctl monitor`."""
    from controller.ops.telemetry_args import add_client_arguments

    mo = add_command(sub, "monitor", cmd_monitor, "live terminal dashboard of a hoist over Zenoh telemetry (read-only)",
                     **help_for("monitor"))
    add_client_arguments(mo)
    mo.add_argument("--seconds", type=float, default=None, help="exit after this many seconds (default: Ctrl-C)")
    mo.add_argument("--json", action="store_true", help="JSON lines (alive changes, events, snapshots, summary)")
    mo.add_argument("--once", action="store_true", help="print one JSON snapshot after the first sample and exit")
    mo.add_argument("--interval", type=float, default=1.0, help="--json snapshot period [s] (default 1)")
    mo.add_argument("--timeout", type=float, default=10.0, help="--once: wait this long for a sample [s]")


def add_record(sub) -> None:
    """Register `hoistctl record`."""
    from controller.ops.telemetry_args import add_client_arguments

    rc = add_command(sub, "record", cmd_record, "record a hoist's telemetry (state, events, liveliness) to MCAP",
                     **help_for("record"))
    add_client_arguments(rc)
    rc.add_argument("--out", required=True, help="output file FILE.mcap")
    rc.add_argument("--seconds", type=float, default=None, help="record this long (default: until Ctrl-C)")
    rc.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


def add_plot(sub) -> None:
    """Register `hoistctl plot`."""
    pt = sub.add_parser("plot", help="PNG plots of a hoistctl record MCAP file", **help_for("plot"))
    pt.add_argument("file", help="recording FILE.mcap")
    pt.add_argument("--out", required=True, help="output directory")
    pt.set_defaults(func=cmd_plot)


def add_events_and_ack(sub) -> None:
    """Register `hoistctl events` and `hoistctl ack` (their flags are defined beside their code in
    controller/ops/events_cli.py)."""
    from controller.ops.events_cli import add_parsers

    add_parsers(sub)
    describe(sub.choices["events"], "events")
    describe(sub.choices["ack"], "ack")
    sub.choices["events"].set_defaults(func=cmd_events)
    sub.choices["ack"].set_defaults(func=cmd_ack)
