"""`hoistctl events` (list and filter the event log) and `hoistctl ack` (operator acknowledgement of a
latched TRIP/FAULT of a running `hoistctl run`). Not RT-safe (operator tools).

The acknowledgement is SIGUSR1 to the service process (the same permission model as SIGTERM: root or the
service user). The service only sets a flag in the handler; the next control period tries the reset,
which the interlock accepts only when the cause has cleared, and logs an ``ack`` record (accepted or
refused). `hoistctl ack --wait S` waits for that record in the event log and reports it.
"""
from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

from controller.safety.events import filter_events, parse_since, read_events
from controller.safety.interlock import reason_code


def _fmt(r: dict) -> str:
    v = r.get("values") or {}

    def f(k, fmt):
        x = v.get(k)
        return "-" if x is None else format(x, fmt)

    ack = r.get("ack")
    return (f"{r.get('seq', ''):>6} {r.get('time', ''):<29} {r.get('kind', ''):<10} {r.get('state', ''):<5} "
            f"{r.get('reason', ''):<17} eta {f('eta', '+.4f')} pred {f('eta_pred', '+.4f')} "
            f"T {f('T1', '.0f')}/{f('T2', '.0f')} N I {f('I1', '.3f')}/{f('I2', '.3f')} A"
            + (f" ack {ack}" if ack else ""))


def cmd_events(args, cfg) -> int:
    path = Path(args.log or cfg["events"]["log_path"])
    try:
        since = None if args.since is None else parse_since(args.since)
        reason = None if args.reason is None else reason_code(args.reason)
        stats: dict = {}
        recs = list(filter_events(read_events(path, stats), since=since, state=args.state, reason=reason))
    except ValueError as exc:
        print(f"hoistctl events: {exc}", file=sys.stderr)
        return 2
    if not stats.get("files"):
        print(f"hoistctl events: no event log at {path} (events.log_path or --log)", file=sys.stderr)
        return 1
    if args.json:
        for r in recs:
            print(json.dumps(r, separators=(",", ":")))
    else:
        for r in recs:
            print(_fmt(r))
    for line in stats.get("problems", ()):
        print(f"hoistctl events: {line}", file=sys.stderr)
    if stats.get("torn"):
        print(f"hoistctl events: skipped {stats['torn']} torn or malformed line(s) (a crash or a full disk while "
              f"writing, or a foreign line)", file=sys.stderr)
    if stats.get("seq_errors"):
        print(f"hoistctl events: {stats['seq_errors']} sequence error(s): records out of order, repeated or missing "
              f"(a second writer, forged lines or lost records); the log is not trustworthy", file=sys.stderr)
        return 3
    return 0


def cmd_ack(args, cfg) -> int:
    try:
        pid = int(args.pid)
        if pid <= 1:
            raise ValueError
    except ValueError:
        print(f"hoistctl ack: --pid {args.pid!r}: expected the service's process id (> 1)", file=sys.stderr)
        return 2
    path = Path(args.log or cfg["events"]["log_path"])
    last = max((r.get("seq", 0) for r in read_events(path)), default=0) if path.exists() else 0
    try:
        os.kill(pid, signal.SIGUSR1)
    except ProcessLookupError:
        print(f"hoistctl ack: no process {pid}", file=sys.stderr)
        return 1
    except PermissionError:
        print(f"hoistctl ack: not permitted to signal process {pid} (run as the service user or root)",
              file=sys.stderr)
        return 1
    if args.wait <= 0:
        print(f"hoistctl ack: acknowledgement sent to {pid}")
        return 0
    deadline = time.monotonic() + args.wait
    while time.monotonic() < deadline:   # operator tool polling a file: not a test synchronisation
        for r in read_events(path):
            if r.get("seq", 0) > last and r.get("kind") == "ack":
                print(_fmt(r))
                return 0 if r.get("ack") == "accepted" else 3
        time.sleep(0.05)
    print(f"hoistctl ack: no acknowledgement record in {path} within {args.wait:g} s", file=sys.stderr)
    return 1


def add_parsers(sub) -> None:
    """The `events` and `ack` subcommands (controller/ops/commands.py dispatches to cmd_events / cmd_ack)."""
    ev = sub.add_parser("events", help="list and filter the interlock event log")
    ev.add_argument("--config", default=None)
    ev.add_argument("--log", default=None, help="event log (default: events.log_path of the configuration)")
    ev.add_argument("--since", default=None, help="only records at/after T (Unix seconds or ISO 8601, UTC)")
    ev.add_argument("--state", default=None, help="only records in state S (OK, WARN, TRIP, FAULT, STARTUP)")
    ev.add_argument("--reason", default=None, help="only records with reason R (name or code, docs/interlocks.md)")
    ev.add_argument("--json", action="store_true", help="JSON lines")
    ak = sub.add_parser("ack", help="acknowledge a latched TRIP/FAULT of a running service (SIGUSR1)")
    ak.add_argument("--config", default=None)
    ak.add_argument("--pid", required=True, help="process id of hoistctl run (systemctl show -p MainPID hoistctl)")
    ak.add_argument("--log", default=None, help="event log to watch for the result (default: events.log_path)")
    ak.add_argument("--wait", type=float, default=5.0, help="seconds to wait for the ack record (0: do not wait)")
