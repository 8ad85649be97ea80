"""`hoistctl foxglove`: serve one hoist unit's live telemetry to Foxglove over a WebSocket.

    hoistctl foxglove [--config F] [--connect tcp/HOST:PORT] [--host 127.0.0.1] [--port 8765]
                      [--allow-remote] [--seconds S] [--layout-out FILE]

Open Foxglove, "Open connection" -> "Foxglove WebSocket" -> the printed ``ws://`` URL, and import
config/foxglove-layout.json (``--layout-out FILE`` writes the layout for another --site/--unit and
exits). The same layout opens a ``hoistctl record`` MCAP file. Prints one JSON line when serving
(``url``, ``topics``) and one when it stops (counters); exit status 2 on a bad flag. Also
``python -m controller.ops.foxglove_command ...``. Not RT-safe.
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

from controller.commands import help_for
from controller.ops.telemetry_args import add_client_arguments

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The flags of `hoistctl foxglove` (connection flags shared with monitor/record). Not RT-safe."""
    p.add_argument("--config", default=None, help="configuration file (site/unit; default config/hoist.toml)")
    add_client_arguments(p)
    p.add_argument("--host", default=DEFAULT_HOST, help=f"WebSocket address to serve on (default {DEFAULT_HOST})")
    p.add_argument("--port", type=int, default=DEFAULT_PORT,
                   help=f"WebSocket port (default {DEFAULT_PORT}; 0: any free port)")
    p.add_argument("--allow-remote", action="store_true",
                   help="allow a non-loopback --host (the Foxglove WebSocket has no authentication)")
    p.add_argument("--seconds", type=float, default=None, help="serve this long (default: until Ctrl-C / SIGTERM)")
    p.add_argument("--layout-out", default=None, metavar="FILE",
                   help="write the Foxglove layout for this site/unit to FILE and exit")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Register ``foxglove`` on a ``hoistctl`` sub-parsers object; the handler is ``run``. Not RT-safe."""
    p = subparsers.add_parser("foxglove", help="live Foxglove view: WebSocket server bridging the Zenoh telemetry",
                              **help_for("foxglove"))
    add_arguments(p)
    p.set_defaults(func=run)
    return p


def _site_unit(args) -> tuple[str, str]:
    if args.site is not None and args.unit is not None:
        return args.site, args.unit
    from controller.config import load_config

    cfg = load_config(args.config)
    return (args.site if args.site is not None else cfg["service"]["site"],
            args.unit if args.unit is not None else cfg["service"]["unit"])


def run(args) -> int:
    """Handler of `hoistctl foxglove`. ValueError (a bad flag) propagates to the caller. Not RT-safe."""
    from controller.ops.foxglove_bridge import check_host
    from controller.ops.telemetry_client import auth_key_from_args, client_config_from_args, json_line

    if args.seconds is not None and not args.seconds > 0:
        raise ValueError(f"--seconds = {args.seconds}: must be > 0")
    if args.layout_out is not None:
        from controller.ops.foxglove_layout import layout_json

        site, unit = _site_unit(args)
        out = Path(args.layout_out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(layout_json(site, unit))
        print(json_line({"layout": str(out), "site": site, "unit": unit}))
        return 0
    check_host(args.host, args.allow_remote)   # before any session is opened
    from controller.ops.foxglove_bridge import FoxgloveBridge

    zcfg, site, unit = client_config_from_args(args)
    bridge = FoxgloveBridge(zcfg, site, unit, host=args.host, port=args.port, allow_remote=args.allow_remote,
                            auth_key=auth_key_from_args(args))
    stop = threading.Event()
    prev = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    try:
        print(json_line({"url": bridge.url, "site": site, "unit": unit, "topics": bridge.topics,
                         "authenticated": bridge.client.authenticated}), flush=True)
        bridge.run_until(stop, None if args.seconds is None else t0 + args.seconds)
    finally:
        for sig, h in prev.items():
            signal.signal(sig, h)
        bridge.close()
    print(json_line({"seconds": time.monotonic() - t0, **bridge.counters.as_dict()}), flush=True)
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="hoistctl foxglove", description=__doc__.split("\n\n")[0])
    add_arguments(p)
    args = p.parse_args(argv)
    try:
        return run(args)
    except ValueError as exc:
        print(f"hoistctl foxglove: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
