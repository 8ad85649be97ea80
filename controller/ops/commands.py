"""The `hoistctl` operator sub-commands: `monitor` (live dashboard over Zenoh), `record` (telemetry to
MCAP), `plot` (PNG plots of a recording), `events` (the interlock event log) and `ack` (acknowledge a
latched TRIP/FAULT). Each handler imports its tool (zenoh, rich, matplotlib) when it is called.
Not RT-safe (operator tools).
"""
from __future__ import annotations

import json

from controller.commands import EXITS, add_command, describe, described, fail, load_config_args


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


_MONITOR = described(
    "Show a live terminal dashboard of one hoist from its Zenoh telemetry (read-only): eta and its band,\n"
    "margin, tensions, forces, currents, interlock, loop timing, LIVE / SERVICE GONE. --json prints JSON\n"
    "lines instead, --once one snapshot.\n"
    "exit status: 0 done, 1 --once got no sample within --timeout, 2 bad argument.",
    "hoistctl monitor --connect tcp/127.0.0.1:7447",
    "hoistctl monitor --json --seconds 10",
    "hoistctl monitor --once --timeout 5")


def add_monitor(sub) -> None:
    """Register `hoistctl monitor`."""
    from controller.ops.telemetry_args import add_client_arguments

    mo = add_command(sub, "monitor", cmd_monitor, "live terminal dashboard of a hoist over Zenoh telemetry (read-only)",
                     **_MONITOR)
    add_client_arguments(mo)
    mo.add_argument("--seconds", type=float, default=None, help="exit after this many seconds (default: Ctrl-C)")
    mo.add_argument("--json", action="store_true", help="JSON lines (alive changes, events, snapshots, summary)")
    mo.add_argument("--once", action="store_true", help="print one JSON snapshot after the first sample and exit")
    mo.add_argument("--interval", type=float, default=1.0, help="--json snapshot period [s] (default 1)")
    mo.add_argument("--timeout", type=float, default=10.0, help="--once: wait this long for a sample [s]")


_RECORD = described(
    "Record a hoist's telemetry (state as protobuf, events, liveliness) to an MCAP file with the schemas\n"
    "embedded (Foxglove opens it) until Ctrl-C or --seconds; progress lines on stderr unless --quiet.\n"
    + EXITS + ".",
    "hoistctl record --connect tcp/127.0.0.1:7447 --out trip.mcap",
    "hoistctl record --out trip.mcap --seconds 60 --quiet")


def add_record(sub) -> None:
    """Register `hoistctl record`."""
    from controller.ops.telemetry_args import add_client_arguments

    rc = add_command(sub, "record", cmd_record, "record a hoist's telemetry (state, events, liveliness) to MCAP",
                     **_RECORD)
    add_client_arguments(rc)
    rc.add_argument("--out", required=True, help="output file FILE.mcap")
    rc.add_argument("--seconds", type=float, default=None, help="record this long (default: until Ctrl-C)")
    rc.add_argument("--quiet", action="store_true", help="no progress lines on stderr")


_PLOT = described(
    "Plot a `hoistctl record` MCAP file against trip time: eta with the band, tensions, currents, forces,\n"
    "interlock timeline; writes PNG files into --out and prints what was written as one JSON object.\n"
    + EXITS + ".",
    "hoistctl plot trip.mcap --out out/plots")


def add_plot(sub) -> None:
    """Register `hoistctl plot`."""
    pt = sub.add_parser("plot", help="PNG plots of a hoistctl record MCAP file", **_PLOT)
    pt.add_argument("file", help="recording FILE.mcap")
    pt.add_argument("--out", required=True, help="output directory")
    pt.set_defaults(func=cmd_plot)


def add_events_and_ack(sub) -> None:
    """Register `hoistctl events` and `hoistctl ack` (their flags are defined beside their code in
    controller/ops/events_cli.py)."""
    from controller.ops.events_cli import add_parsers

    add_parsers(sub)
    describe(sub.choices["events"],
             "List the interlock event log (fsynced JSON lines, rotated; docs/interlocks.md), filtered by time,\n"
             "state or reason: one line per record, or JSON lines with --json.\n"
             "exit status: 0 listed, 1 no event log at the path, 2 bad argument or configuration.",
             "hoistctl events --state TRIP",
             "hoistctl events --since 2026-01-01T00:00:00 --json",
             "hoistctl events --log /var/lib/hoist/events.log --reason eta_limit")
    describe(sub.choices["ack"],
             "Acknowledge a latched TRIP/FAULT of a running `hoistctl run` (SIGUSR1); the service accepts it only\n"
             "when the cause has cleared. With --wait (default 5 s) prints the ack record from the event log.\n"
             "exit status: 0 accepted (or sent, with --wait 0), 1 no such process, not permitted or no record\n"
             "in time, 2 bad argument, 3 refused by the service.",
             "hoistctl ack --pid 1234",
             "hoistctl ack --pid 1234 --wait 0")
    sub.choices["events"].set_defaults(func=cmd_events)
    sub.choices["ack"].set_defaults(func=cmd_ack)
