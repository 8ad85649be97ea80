"""``hoistctl opcua``: command-line flags, their validation and the handler. Registered by the CLI with
``add_parser(subparsers)``; also runnable as ``python -m controller.ops.opcua_command``. Bad options
give one error line naming the option and exit status 2 (no traceback). Not RT-safe (tool).

Secure by default: without ``--allow-anonymous-loopback`` the server needs ``--certificate``,
``--private-key`` and ``--users-file`` and offers only Basic256Sha256 Sign&Encrypt with user/password.
"""
from __future__ import annotations

import argparse
import math
import sys

from controller.commands import help_for
from controller.ops.telemetry_args import add_client_arguments

DEFAULT_ENDPOINT = "opc.tcp://127.0.0.1:4840"
HELP = "read-only OPC UA server for SCADA, fed by the service's Zenoh telemetry"


def add_arguments(sp: argparse.ArgumentParser) -> None:
    """The flags of ``hoistctl opcua`` (kept free of asyncua/zenoh imports). Not RT-safe."""
    sp.add_argument("--config", default=None,
                    help="configuration file (site, unit, EURange bounds; default config/hoist.toml)")
    add_client_arguments(sp)
    sp.add_argument("--endpoint", default=DEFAULT_ENDPOINT, metavar="opc.tcp://HOST:PORT",
                    help=f"OPC UA endpoint to listen on (default {DEFAULT_ENDPOINT})")
    sp.add_argument("--certificate", default=None, metavar="CERT",
                    help="server application certificate (PEM or DER; subjectAltName URI = ApplicationUri)")
    sp.add_argument("--private-key", default=None, metavar="KEY",
                    help="private key of --certificate (PEM or DER, mode 600)")
    sp.add_argument("--users-file", default=None, metavar="FILE",
                    help="user:password lines of the OPC UA users (mode 600); all users are read-only")
    sp.add_argument("--trusted-clients", default=None, metavar="DIR",
                    help="accept only client application certificates issued by / listed in DIR (PEM or DER)")
    sp.add_argument("--allow-anonymous-loopback", action="store_true",
                    help="also allow anonymous read-only access without encryption "
                         "(the endpoint must be 127.0.0.1 or ::1)")
    sp.add_argument("--period", type=float, default=0.1, metavar="S",
                    help="address-space update period [s] (default 0.1; 0.01..10)")
    sp.add_argument("--stale", type=float, default=1.0, metavar="S",
                    help="state values turn Uncertain when the newest sample is older than this [s] (default 1)")
    sp.add_argument("--status-period", type=float, default=2.0, metavar="S",
                    help="status query period [s] (default 2)")
    sp.add_argument("--seconds", type=float, default=None, metavar="S",
                    help="exit after this many seconds (default: SIGINT/SIGTERM)")


def add_parser(subparsers) -> argparse.ArgumentParser:
    """Add the ``opcua`` sub-command (handler in ``func``). Not RT-safe."""
    sp = subparsers.add_parser("opcua", help=HELP, **help_for("opcua"))
    add_arguments(sp)
    sp.set_defaults(func=cmd_opcua)
    return sp


def _check(args, flag: str) -> None:
    """``--flag`` (if given) must be finite and > 0."""
    from controller.ops.opcua_security import OptionError

    v = getattr(args, flag.replace("-", "_"))
    if v is not None and not (math.isfinite(v) and v > 0):
        raise OptionError(f"--{flag} = {v:g}: must be > 0")


def build_options(args):
    """(ServerOptions, zenoh config) from parsed flags; OptionError / ValueError name the bad option.
    Not RT-safe."""
    import os

    from controller.config import load_config
    from controller.ops.opcua_security import (OptionError, certificate_uri, check_key_file, is_loopback, load_users,
                                               parse_endpoint)
    from controller.ops.opcua_server import DEFAULT_APPLICATION_URI, ServerOptions
    from controller.ops.telemetry_client import auth_key_from_args, client_config_from_args

    if not (math.isfinite(args.period) and 0.01 <= args.period <= 10.0):
        raise OptionError(f"--period = {args.period:g}: must be in [0.01, 10] s")
    _check(args, "stale")
    _check(args, "status-period")
    _check(args, "seconds")
    host, _port = parse_endpoint(args.endpoint)
    if args.allow_anonymous_loopback and not is_loopback(host):
        raise OptionError(f"--allow-anonymous-loopback: endpoint host {host!r} is not a loopback address "
                          f"(use opc.tcp://127.0.0.1:PORT or opc.tcp://[::1]:PORT)")
    if bool(args.certificate) != bool(args.private_key):
        raise OptionError("--certificate and --private-key must be given together")
    if not args.allow_anonymous_loopback:
        missing = [f for f, v in (("--certificate", args.certificate), ("--private-key", args.private_key),
                                  ("--users-file", args.users_file)) if not v]
        if missing:
            raise OptionError(f"{', '.join(missing)} required: the server offers only Basic256Sha256 Sign&Encrypt "
                              f"with user/password (or pass --allow-anonymous-loopback on 127.0.0.1 for a demo)")
    if args.users_file and not args.certificate:
        raise OptionError("--users-file needs --certificate and --private-key "
                          "(passwords only over an encrypted channel)")
    app_uri = DEFAULT_APPLICATION_URI
    if args.certificate:
        app_uri = certificate_uri(args.certificate) or DEFAULT_APPLICATION_URI
        check_key_file(args.private_key, "--private-key")
    if args.trusted_clients and not os.path.isdir(args.trusted_clients):
        raise OptionError(f"--trusted-clients {args.trusted_clients!r}: not a directory")
    if args.trusted_clients and not args.certificate:
        raise OptionError("--trusted-clients needs --certificate and --private-key")
    users = load_users(args.users_file) if args.users_file else None
    cfg = load_config(args.config)
    zcfg, site, unit = client_config_from_args(args)
    opts = ServerOptions(endpoint=args.endpoint, cfg=cfg, site=site, unit=unit, certificate=args.certificate,
                         private_key=args.private_key, users=users, allow_anonymous=args.allow_anonymous_loopback,
                         trusted_clients=args.trusted_clients, period_s=args.period, stale_s=args.stale,
                         status_period_s=args.status_period, seconds=args.seconds, application_uri=app_uri,
                         auth_key=auth_key_from_args(args))
    return opts, zcfg


def cmd_opcua(args) -> int:
    """Handler of ``hoistctl opcua``: exit 2 on a bad option, 1 if the endpoint cannot be served.
    Not RT-safe."""
    from controller.config import ConfigError

    try:
        import asyncua  # noqa: F401
    except ImportError:
        print("hoistctl opcua: error: asyncua is not installed (pip install 'hoist-tension-control[opcua]')",
              file=sys.stderr)
        return 2
    try:
        opts, zcfg = build_options(args)
    except (ValueError, ConfigError) as exc:   # OptionError, EndpointError and config errors name their field
        print(f"hoistctl opcua: error: {exc}", file=sys.stderr)
        return 2
    from controller.ops.opcua_server import run

    return run(opts, zcfg)


def main(argv: list[str] | None = None) -> int:
    """``python -m controller.ops.opcua_command [flags]``; returns the exit status. Not RT-safe."""
    p = argparse.ArgumentParser(prog="hoistctl opcua", description=HELP)
    add_arguments(p)
    return cmd_opcua(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
