"""Command-line flags of the telemetry tools (monitor, record). Kept free of zenoh imports so that
building the hoistctl parser stays cheap. Not RT-safe."""
from __future__ import annotations

import argparse

DEFAULT_CONNECT = "tcp/127.0.0.1:7447"


def add_client_arguments(sp: argparse.ArgumentParser) -> None:
    """The connection flags every telemetry tool takes."""
    sp.add_argument("--connect", action="append", metavar="tcp/HOST:PORT",
                    help=f"endpoint of the service (repeatable; default {DEFAULT_CONNECT}; tls/HOST:PORT with --tls-ca)")
    sp.add_argument("--site", default=None, help="site (default: [service] site of --config)")
    sp.add_argument("--unit", default=None, help="hoist unit (default: [service] unit of --config)")
    sp.add_argument("--tls-ca", default=None, metavar="PEM", help="CA certificate for tls/ endpoints")
    sp.add_argument("--tls-cert", default=None, metavar="PEM", help="client certificate (mutual TLS)")
    sp.add_argument("--tls-key", default=None, metavar="PEM", help="client private key (mutual TLS)")
    sp.add_argument("--user", default=None, help="Zenoh user/password authentication: user name")
    sp.add_argument("--auth-key-file", default=None, metavar="FILE",
                    help="site key that verifies every payload's HMAC tag (owner-only file; default: "
                         "telemetry.auth_key_file of --config; none: data is shown as unauthenticated)")
    sp.add_argument("--password-file", default=None, metavar="FILE", help="file holding the password of --user")
