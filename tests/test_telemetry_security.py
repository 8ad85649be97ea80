"""Transport security options on loopback, with certificates this test generates itself (openssl):
TLS, mutual TLS, user/password authentication, and an access-control policy under which a monitor can
subscribe and query but not publish. Every negative case has a matching positive case with the same
set-up, so a test that could not fail would show up as a failing positive case."""
from __future__ import annotations

import json
import queue
import shutil
import subprocess

import pytest
import zenoh

from io_adapters.telemetry import AuthOptions, EndpointError, TelemetryPublisher, TlsOptions, zenoh_config

from tests.telemetry_helpers import free_port

TIMEOUT = 15.0
SILENCE_S = 3.0      # how long a refused connection must stay silent
SITE, UNIT = "siteS", "unitS"
PREFIX = f"hoist/@v1/{SITE}/{UNIT}/telemetry"

pytestmark = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl CLI needed to make test certificates")


def _openssl(*args: str, cwd) -> None:
    subprocess.run(["openssl", *args], cwd=cwd, check=True, capture_output=True)


@pytest.fixture(scope="module")
def pki(tmp_path_factory):
    """A CA, a server certificate for 127.0.0.1/localhost, a client certificate, and an unrelated CA."""
    d = tmp_path_factory.mktemp("pki")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    for ca in ("ca", "rogue_ca"):
        _openssl("req", "-x509", *ec, "-keyout", f"{ca}.key", "-out", f"{ca}.pem", "-days", "2",
                 "-subj", f"/CN=hoist-test-{ca}", "-addext", "basicConstraints=critical,CA:TRUE",
                 "-addext", "keyUsage=critical,keyCertSign,cRLSign", cwd=d)
    (d / "server.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                                  "keyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n")
    (d / "client.ext").write_text("basicConstraints=CA:FALSE\nkeyUsage=critical,digitalSignature\n"
                                  "extendedKeyUsage=clientAuth\n")
    for name, cn in (("server", "localhost"), ("client", "hoist-monitor")):
        _openssl("req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN={cn}", cwd=d)
        _openssl("x509", "-req", "-in", f"{name}.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
                 "-out", f"{name}.pem", "-days", "2", "-extfile", f"{name}.ext", cwd=d)
    return d


def _state(seq: int) -> dict:
    from io_adapters.telemetry import STATE_FIELDS

    d = {f: 1.0 for f in STATE_FIELDS}
    d.update(seq=seq, interlock_state=0, interlock_reason=0, step_us=10, wake_latency_us=1, cycle=seq, overruns=0,
             dropped=0)
    return d


class Monitor:
    """A subscriber session: liveliness, state and status of the test unit."""

    def __init__(self, cfg: zenoh.Config) -> None:
        self.session = zenoh.open(cfg)
        self.alive: queue.Queue = queue.Queue()
        self.states: queue.Queue = queue.Queue()
        self._subs = [self.session.liveliness().declare_subscriber(f"{PREFIX}/alive", lambda s: self.alive.put(s.kind),
                                                                   history=True),
                      self.session.declare_subscriber(f"{PREFIX}/state", lambda s: self.states.put(s))]

    def sees_service(self, timeout: float) -> bool:
        try:
            return self.alive.get(timeout=timeout) == zenoh.SampleKind.PUT
        except queue.Empty:
            return False

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.session.close()


def _exchange(pub: TelemetryPublisher, mon: Monitor) -> None:
    """The monitor receives state and the status reply from the publisher."""
    assert pub.wait_for_subscriber(TIMEOUT)
    for i in range(5):
        assert pub.submit(_state(i))
    assert mon.states.get(timeout=TIMEOUT) is not None
    replies = [r for r in mon.session.get(f"{PREFIX}/status", timeout=TIMEOUT) if r.ok is not None]
    assert len(replies) == 1 and json.loads(replies[0].ok.payload.to_string())["unit"] == UNIT


def _run(server_cfg: zenoh.Config, client_cfg: zenoh.Config, expect_connected: bool) -> None:
    pub = TelemetryPublisher(SITE, UNIT, server_cfg)
    mon = Monitor(client_cfg)
    try:
        if expect_connected:
            assert mon.sees_service(TIMEOUT), "monitor should have connected"
            _exchange(pub, mon)
        else:
            assert not mon.sees_service(SILENCE_S), "connection should have been refused"
            pub.submit(_state(0))
            with pytest.raises(queue.Empty):
                mon.states.get(timeout=0.5)
    finally:
        mon.close()
        pub.close()


def test_tls_endpoint_accepts_a_client_trusting_the_ca_and_refuses_one_trusting_another_ca(pki):
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    server = lambda: zenoh_config("peer", listen=[ep], tls=TlsOptions(  # noqa: E731
        root_ca=str(pki / "ca.pem"), certificate=str(pki / "server.pem"), private_key=str(pki / "server.key")))
    _run(server(), zenoh_config("peer", connect=[ep], tls=TlsOptions(root_ca=str(pki / "ca.pem"))), True)
    _run(server(), zenoh_config("peer", connect=[ep], tls=TlsOptions(root_ca=str(pki / "rogue_ca.pem"))), False)


def test_mutual_tls_needs_a_client_certificate_signed_by_the_ca(pki):
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    server = lambda: zenoh_config("peer", listen=[ep], tls=TlsOptions(  # noqa: E731
        root_ca=str(pki / "ca.pem"), certificate=str(pki / "server.pem"), private_key=str(pki / "server.key"),
        mtls=True))
    with_cert = TlsOptions(root_ca=str(pki / "ca.pem"), certificate=str(pki / "client.pem"),
                           private_key=str(pki / "client.key"), mtls=True)
    _run(server(), zenoh_config("peer", connect=[ep], tls=with_cert), True)
    _run(server(), zenoh_config("peer", connect=[ep], tls=TlsOptions(root_ca=str(pki / "ca.pem"))), False)


def test_user_password_authentication_admits_the_right_password_only(tmp_path):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    dic = tmp_path / "users.txt"
    dic.write_text("monitor:correct-horse\n")
    server = lambda: zenoh_config("peer", listen=[ep], auth=AuthOptions(dictionary_file=str(dic)))  # noqa: E731
    _run(server(), zenoh_config("peer", connect=[ep], auth=AuthOptions(user="monitor", password="correct-horse")),
         True)
    _run(server(), zenoh_config("peer", connect=[ep], auth=AuthOptions(user="monitor", password="wrong")), False)


def _read_only_acl() -> str:
    keys = [f"{PREFIX}/**"]
    return json.dumps({
        "enabled": True, "default_permission": "deny",
        "rules": [
            {"id": "hoist_out", "flows": ["egress"], "permission": "allow", "key_exprs": keys,
             "messages": ["put", "reply", "declare_queryable", "declare_subscriber", "liveliness_token"]},
            {"id": "monitor_in", "flows": ["ingress"], "permission": "allow", "key_exprs": keys,
             "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"]},
        ],
        "subjects": [{"id": "anyone_on_loopback", "interfaces": ["lo"]}],
        "policies": [{"id": "read_only", "rules": ["hoist_out", "monitor_in"], "subjects": ["anyone_on_loopback"]}],
    })


@pytest.mark.parametrize("acl", [False, True], ids=["without_acl_the_put_arrives", "with_acl_the_put_is_refused"])
def test_access_control_lets_a_monitor_subscribe_and_query_but_not_publish(acl):
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    pub = TelemetryPublisher(SITE, UNIT, zenoh_config("peer", listen=[ep],
                                                      access_control=_read_only_acl() if acl else None))
    got: queue.Queue = queue.Queue()
    listener = pub.session.declare_subscriber(f"{PREFIX}/command", lambda s: got.put(s.payload.to_bytes()))
    mon = Monitor(zenoh_config("peer", connect=[ep]))
    try:
        assert mon.sees_service(TIMEOUT)
        _exchange(pub, mon)                               # subscribe + query: allowed either way
        writer = mon.session.declare_publisher(f"{PREFIX}/command")
        matched = queue.Queue()
        ml = writer.declare_matching_listener(lambda st: matched.put(st.matching))
        assert writer.matching_status.matching or matched.get(timeout=TIMEOUT), \
            "the monitor must know the subscriber, so a refusal is the ACL's doing"
        writer.put(b"open the brakes")
        if acl:
            with pytest.raises(queue.Empty):
                got.get(timeout=SILENCE_S)
        else:
            assert got.get(timeout=TIMEOUT) == b"open the brakes"
        ml.undeclare()
        writer.undeclare()
    finally:
        listener.undeclare()
        mon.close()
        pub.close()


def test_tls_options_are_checked_before_a_session_opens(pki, tmp_path):
    with pytest.raises(EndpointError, match="tls/ endpoints need TLS options"):
        zenoh_config("peer", listen=["tls/127.0.0.1:7447"])
    with pytest.raises(ValueError, match="needs a certificate"):
        zenoh_config("peer", listen=["tls/127.0.0.1:7447"], tls=TlsOptions(root_ca=str(pki / "ca.pem")))
    with pytest.raises(ValueError, match="not a readable file"):
        zenoh_config("peer", connect=["tls/127.0.0.1:7447"], tls=TlsOptions(root_ca=str(tmp_path / "missing.pem")))
    with pytest.raises(ValueError, match="together"):
        zenoh_config("peer", connect=["tcp/127.0.0.1:7447"], auth=AuthOptions(user="monitor"))
    with pytest.raises(ValueError, match="access_control"):
        zenoh_config("peer", listen=["tcp/127.0.0.1:7447"], access_control="{enabled: tru")
