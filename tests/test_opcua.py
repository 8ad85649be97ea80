"""The read-only OPC UA server (``python -m controller.ops.opcua_command``, to be ``hoistctl opcua``).

A TelemetryPublisher in the test (or a `hoistctl demo`) publishes on a private loopback port, the server
runs as a subprocess on another, an asyncua client reads and subscribes. Synchronisation: the ready line,
the publisher's matching listener and data-change notifications, with timeouts (no sleeps).
"""
from __future__ import annotations

import asyncio
import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

asyncua = pytest.importorskip("asyncua")
from asyncua import Client, ua  # noqa: E402
from asyncua.crypto.permission_rules import User, UserRole  # noqa: E402
from asyncua.crypto.security_policies import SecurityPolicyBasic256Sha256  # noqa: E402

from controller.config import load_config  # noqa: E402
from controller.ops.opcua_bridge import (LAST_USABLE, NO_COMMUNICATION, WAITING, Snapshot, values)  # noqa: E402
from controller.ops.opcua_nodes import NAMESPACE_URI, VARIABLES, build_address_space, unit_id  # noqa: E402
from controller.ops.opcua_server import ServerOptions, configure_server  # noqa: E402
from io_adapters.telemetry import STATE_FIELDS, TelemetryPublisher, zenoh_config  # noqa: E402
from tests.telemetry_helpers import Lines, free_port, hoistctl, write_config  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent
TIMEOUT = 30.0
PERIOD = 0.05          # --period of the server under test [s]
SITE, UNIT = "testsite", "unit7"
CLIENT_URI = "urn:hoistctl:test-client"


def record(seq: int) -> dict:
    """A state sample whose every field is distinct and depends on ``seq``."""
    r = {f: 1000.0 * seq + i + 0.25 for i, f in enumerate(STATE_FIELDS)}
    return {**r, "seq": seq, "interlock_state": seq % 4, "interlock_reason": seq % 5, "step_us": 50 + seq,
            "wake_latency_us": -seq, "cycle": 10 * seq, "overruns": seq, "dropped": 2 * seq}


def status_doc() -> dict:
    return {"lifecycle": "ACTIVE", "config_hash": "abc123", "uptime_s": 12.5, "interlock": {"transitions": 4},
            "loop": {"rate_hz": 500.0, "step": {"p99_us": 90.0}, "wake_latency": {"max_us": 200.0}},
            "faults": {"loop_faults": 0, "last_error": None}}


# ---- processes ------------------------------------------------------------------------------------
def start_server(zport: int, oport: int, *extra: str) -> tuple[subprocess.Popen, Lines, dict]:
    proc = subprocess.Popen([sys.executable, "-m", "controller.ops.opcua_command", "--connect",
                             f"tcp/127.0.0.1:{zport}", "--site", SITE, "--unit", UNIT, "--endpoint",
                             f"opc.tcp://127.0.0.1:{oport}", "--period", str(PERIOD), "--status-period", "0.5",
                             *extra], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines = Lines(proc)
    try:
        ready = lines.wait_for(lambda o: o.get("opcua") == "listening", TIMEOUT)
    except AssertionError:
        proc.kill()
        raise AssertionError(f"server did not start: {proc.stderr.read()[-2000:]}") from None
    return proc, lines, ready


def stop_server(proc: subprocess.Popen, lines: Lines) -> dict:
    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(TIMEOUT)
    finally:
        if proc.poll() is None:
            proc.kill()
    lines.join()
    assert proc.returncode == 0, proc.stderr.read()[-2000:]
    summary = lines.all[-1]
    assert summary["opcua"] == "stopped", summary
    return summary


@pytest.fixture
def publisher():
    zport = free_port()
    pub = TelemetryPublisher(SITE, UNIT, zenoh_config("peer", listen=[f"tcp/127.0.0.1:{zport}"]), status_fn=status_doc)
    try:
        yield pub, zport
    finally:
        pub.close()


@pytest.fixture
def anonymous_server(publisher):
    pub, zport = publisher
    oport = free_port()
    proc, lines, ready = start_server(zport, oport, "--allow-anonymous-loopback")
    assert pub.wait_for_subscriber(TIMEOUT), "the OPC UA server never subscribed to the state stream"
    try:
        yield pub, f"opc.tcp://127.0.0.1:{oport}", ready
    finally:
        if proc.poll() is None:
            stop_server(proc, lines)


needs_openssl = pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not installed")


def openssl_cert(tmp: Path, name: str, uri: str, key_suffix: str = ".key") -> tuple[Path, Path]:
    """Self-signed application certificate as docs/opcua.md shows it (the server reads a PEM ``.key``;
    the asyncua client guesses the format from the suffix, hence ``-key.pem`` for the client)."""
    key, cert = tmp / f"{name}{key_suffix}", tmp / f"{name}.pem"
    subprocess.run(["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-sha256", "-days", "2",
                    "-keyout", str(key), "-out", str(cert), "-subj", f"/CN={name}",
                    "-addext", f"subjectAltName=URI:{uri},IP:127.0.0.1,DNS:localhost",
                    "-addext", "keyUsage=critical,digitalSignature,nonRepudiation,keyEncipherment,dataEncipherment",
                    "-addext", "extendedKeyUsage=serverAuth,clientAuth"], check=True, capture_output=True)
    os.chmod(key, 0o600)
    return cert, key


@pytest.fixture
def secure_server(publisher, tmp_path):
    pub, zport = publisher
    scert, skey = openssl_cert(tmp_path, "server", "urn:hoistctl:opcua:test")
    ccert, ckey = openssl_cert(tmp_path, "client", CLIENT_URI, "-key.pem")
    users = tmp_path / "users"
    users.write_text("# OPC UA users\nscada:s3cret-pass\n")
    os.chmod(users, 0o600)
    oport = free_port()
    proc, lines, ready = start_server(zport, oport, "--certificate", str(scert), "--private-key", str(skey),
                                      "--users-file", str(users))
    assert pub.wait_for_subscriber(TIMEOUT)
    try:
        yield pub, f"opc.tcp://127.0.0.1:{oport}", ready, (scert, ccert, ckey)
    finally:
        if proc.poll() is None:
            stop_server(proc, lines)


# ---- client helpers -------------------------------------------------------------------------------
async def secure_client(url: str, server_cert, cert, key, user: str | None = None, password: str = "") -> Client:
    """A Basic256Sha256 Sign&Encrypt client (not connected yet), with user/password if ``user``."""
    client = Client(url)
    client.application_uri = CLIENT_URI
    await client.set_security(SecurityPolicyBasic256Sha256, str(cert), str(key), server_certificate=str(server_cert))
    if user is not None:
        client.set_user(user)
        client.set_password(password)
    return client


def node(client: Client, ns: int, path: str):
    return client.get_node(ua.NodeId(f"Hoist/{path}", ns))


class Changes:
    """Data-change handler: every notification into an asyncio queue."""

    def __init__(self) -> None:
        self.q: asyncio.Queue = asyncio.Queue()

    def datachange_notification(self, n, val, data) -> None:
        self.q.put_nowait((n.nodeid.Identifier, val, data.monitored_item.Value, time.monotonic()))

    async def wait_for(self, pred, timeout: float = TIMEOUT):
        """First notification (node id, value, DataValue, arrival time) satisfying ``pred``."""
        try:
            async with asyncio.timeout(timeout):
                while not pred(*(item := await self.q.get())[:3]):
                    pass
        except TimeoutError:
            raise AssertionError(f"no matching data change within {timeout} s") from None
        return item


async def subscribe(client: Client, ns: int, paths: list[str]) -> Changes:
    handler = Changes()
    sub = await client.create_subscription(10, handler)
    await sub.subscribe_data_change([node(client, ns, p) for p in paths])
    return handler


def expected_value(var, rec: dict):
    _, _, name = var.source.partition(":")
    if name == "interlock_state_name":
        return ("OK", "WARN", "TRIP", "FAULT")[rec["interlock_state"]]
    if name == "interlock_reason_name":
        return ("none", "margin_low", "eta_limit", "input_stale", "input_invalid")[rec["interlock_reason"]]
    return rec[name]


STATE_VARS = [v for v in VARIABLES if v.source.startswith("state:")]


# ---- tests ----------------------------------------------------------------------------------------
def test_a_client_sees_every_state_variable_of_the_newest_sample_within_one_publish_period(anonymous_server):
    pub, url, ready = anonymous_server

    async def run():
        async with Client(url) as client:
            ns = await client.get_namespace_index(NAMESPACE_URI)
            assert ns == ready["namespace_index"]
            changes = await subscribe(client, ns, ["Service/Seq"])
            latencies = []
            for seq in range(1, 9):
                rec = record(seq)
                t0 = time.monotonic()
                assert pub.submit(rec)
                _, _, _, t1 = await changes.wait_for(lambda nid, v, dv: nid == "Hoist/Service/Seq" and v == seq)
                latencies.append(t1 - t0)
                dvs = await client.read_attributes([node(client, ns, v.path) for v in STATE_VARS])
                got = {v.path: dv.Value.Value for v, dv in zip(STATE_VARS, dvs)}
                want = {v.path: expected_value(v, rec) for v in STATE_VARS}
                assert got == pytest.approx(want), f"seq {seq}: values are not those of the newest sample"
                assert all(dv.StatusCode.is_good() for dv in dvs)
            return sorted(latencies)

    lat = asyncio.run(run())
    # a value is written at the first update tick after it arrives: one period, plus the 10 ms subscription
    # interval and scheduling on a shared machine (the median keeps one preempted sample from failing it)
    assert lat[len(lat) // 2] < PERIOD + 0.010 + 0.25, f"submit -> notification latencies {lat}"


def test_status_health_and_loop_statistics_come_from_the_status_query(anonymous_server):
    pub, url, _ = anonymous_server

    async def run():
        async with Client(url) as client:
            ns = await client.get_namespace_index(NAMESPACE_URI)
            changes = await subscribe(client, ns, ["Service/Lifecycle"])
            await changes.wait_for(lambda nid, v, dv: v == "ACTIVE")
            paths = ["Service/ConfigHash", "Service/UptimeS", "Interlock/Transitions", "Loop/RateHz",
                     "Loop/StepP99Us", "Loop/WakeLatencyMaxUs", "Health/LoopFaults", "Health/TelemetryDroppedSlot",
                     "Service/Alive"]
            return [await node(client, ns, p).read_value() for p in paths], \
                await node(client, ns, "Health/LastError").read_data_value(raise_on_bad_status=False)

    got, last_error = asyncio.run(run())
    assert got == ["abc123", 12.5, 4, 500.0, 90.0, 200.0, 0, pub.dropped_slot, True]
    # the service reports null: the value is Uncertain, not a Good empty string
    assert last_error.StatusCode.value == ua.StatusCodes.Uncertain


def test_every_analog_variable_has_unece_units_and_eta_its_range_from_the_configuration(anonymous_server):
    _, url, _ = anonymous_server
    eta_max = load_config(None)["safety"]["eta_max"]

    async def run():
        async with Client(url) as client:
            ns = await client.get_namespace_index(NAMESPACE_URI)
            units = {}
            for v in VARIABLES:
                if v.unit:
                    eu = await client.get_node(ua.NodeId(f"Hoist/{v.path}/EngineeringUnits", ns)).read_value()
                    units[v.path] = (eu.NamespaceUri, eu.UnitId, eu.DisplayName.Text)
            rng = await client.get_node(ua.NodeId("Hoist/Tension/Eta/EURange", ns)).read_value()
            typedef = await node(client, ns, "Tension/T1").read_type_definition()
            return units, rng, typedef

    units, rng, typedef = asyncio.run(run())
    assert units["Tension/T1"] == ("http://www.opcfoundation.org/UA/units/un/cefact", unit_id("NEW"), "N")
    assert units["Current/I1Measured"][1] == unit_id("AMP") == 0x414D50
    assert units["Loop/StepUs"][2] == "us"
    assert all(v.path in units for v in VARIABLES if v.dtype == "Double"), "a Double variable without units"
    assert (rng.Low, rng.High) == (-eta_max, eta_max)
    assert typedef == ua.NodeId(ua.ObjectIds.AnalogItemType)


def test_a_write_is_refused_and_every_variable_is_read_only(anonymous_server):
    pub, url, _ = anonymous_server

    async def run():
        async with Client(url) as client:
            ns = await client.get_namespace_index(NAMESPACE_URI)
            changes = await subscribe(client, ns, ["Service/Seq"])
            assert pub.submit(record(3))
            await changes.wait_for(lambda nid, v, dv: v == 3)
            eta = node(client, ns, "Tension/Eta")
            with pytest.raises(ua.UaStatusCodeError) as err:
                await eta.write_value(ua.DataValue(ua.Variant(0.0, ua.VariantType.Double)))
            levels = await client.read_attributes([node(client, ns, v.path) for v in VARIABLES],
                                                  ua.AttributeIds.UserAccessLevel)
            return err.value.code, await eta.read_value(), {dv.Value.Value for dv in levels}

    code, after, levels = asyncio.run(run())
    assert code in (ua.StatusCodes.BadUserAccessDenied, ua.StatusCodes.BadNotWritable)
    assert after == record(3)["eta"]
    assert levels == {ua.AccessLevel.CurrentRead.mask}


def test_the_address_space_itself_refuses_a_write_by_a_user_session():
    # second layer, below the permission rules: CurrentRead-only AccessLevel refuses a non-admin write
    async def run():
        opts = ServerOptions(endpoint=f"opc.tcp://127.0.0.1:{free_port()}", cfg=load_config(None), site=SITE,
                             unit=UNIT, allow_anonymous=True)
        server = await configure_server(opts)
        ids = await build_address_space(server, opts.cfg, SITE, UNIT)
        wv = ua.WriteValue(NodeId=ids["Tension/Eta"], AttributeId=ua.AttributeIds.Value,
                           Value=ua.DataValue(ua.Variant(0.5, ua.VariantType.Double)))
        res = await server.iserver.attribute_service.write(ua.WriteParameters(NodesToWrite=[wv]),
                                                           User(role=UserRole.User))
        return res[0].value

    assert asyncio.run(run()) == ua.StatusCodes.BadUserAccessDenied


def test_the_values_turn_bad_and_alive_false_when_the_service_goes_away(anonymous_server):
    pub, url, _ = anonymous_server

    async def run():
        async with Client(url) as client:
            ns = await client.get_namespace_index(NAMESPACE_URI)
            changes = await subscribe(client, ns, ["Service/Seq", "Service/Alive", "Tension/Eta"])
            assert pub.submit(record(6))
            await changes.wait_for(lambda nid, v, dv: nid == "Hoist/Service/Seq" and v == 6)
            pub.close()   # liveliness token disappears
            await changes.wait_for(lambda nid, v, dv: nid == "Hoist/Service/Alive" and v is False)
            dv = await node(client, ns, "Tension/Eta").read_data_value(raise_on_bad_status=False)
            alive = await node(client, ns, "Service/Alive").read_data_value()
            return dv, alive

    dv, alive = asyncio.run(run())
    assert dv.StatusCode.value == NO_COMMUNICATION   # a Bad value carries no value (OPC UA Part 4)
    assert alive.Value.Value is False and alive.StatusCode.is_good()


def test_the_status_codes_follow_first_sample_staleness_and_liveliness():
    st = record(1)
    counters = dict.fromkeys(("received", "lost", "restarts", "events_received", "bad_payloads"), 0)
    base = dict(state=st, state_rx_ns=10_000_000_000, alive=True, status=None, status_rx_ns=0, event=None,
                event_json="", counters=counters)
    fresh = values(Snapshot(**base), 10_500_000_000, 1.0, 3.0)
    old = values(Snapshot(**base), 11_500_000_000, 1.0, 3.0)
    gone = values(Snapshot(**{**base, "alive": False}), 10_500_000_000, 1.0, 3.0)
    never = values(Snapshot(**{**base, "state": None}), 10_500_000_000, 1.0, 3.0)
    assert fresh["Tension/Eta"][:2] == (st["eta"], ua.StatusCodes.Good)
    assert old["Tension/Eta"][:2] == (st["eta"], LAST_USABLE)
    assert gone["Tension/Eta"][:2] == (st["eta"], NO_COMMUNICATION)
    assert never["Tension/Eta"][1] == WAITING
    assert fresh["Service/Lifecycle"][1] == WAITING and gone["Service/Lifecycle"][1] == NO_COMMUNICATION
    assert gone["Service/Alive"][:2] == (False, ua.StatusCodes.Good)
    assert old["Service/SampleAgeS"][0] == pytest.approx(1.5)


@needs_openssl
def test_an_anonymous_client_is_refused_by_default(secure_server):
    _, url, ready, (scert, ccert, ckey) = secure_server
    assert ready["anonymous"] is False and ready["secure"] is True

    async def plain():
        async with Client(url) as client:
            await client.get_namespace_index(NAMESPACE_URI)

    async def encrypted_but_anonymous():
        async with await secure_client(url, scert, ccert, ckey) as client:
            await client.get_namespace_index(NAMESPACE_URI)

    # no unencrypted endpoint is offered at all ...
    with pytest.raises(ua.UaError, match="No matching endpoints"):
        asyncio.run(plain())
    # ... and on the encrypted one the server rejects an anonymous identity
    with pytest.raises(ua.uaerrors.BadIdentityTokenRejected):
        asyncio.run(encrypted_but_anonymous())


@needs_openssl
def test_the_secure_endpoint_serves_a_user_with_certificates_and_refuses_a_wrong_password(secure_server):
    pub, url, _, (scert, ccert, ckey) = secure_server

    async def session(password: str):
        async with await secure_client(url, scert, ccert, ckey, "scada", password) as client:
            ns = await client.get_namespace_index(NAMESPACE_URI)
            changes = await subscribe(client, ns, ["Service/Seq"])
            assert pub.submit(record(4))
            await changes.wait_for(lambda nid, v, dv: v == 4)
            eps = await client.get_endpoints()
            return await node(client, ns, "Tension/T1").read_value(), eps

    t1, eps = asyncio.run(session("s3cret-pass"))
    assert t1 == record(4)["T1"]
    assert {(e.SecurityPolicyUri.rsplit("#", 1)[-1], e.SecurityMode) for e in eps} == \
        {("Basic256Sha256", ua.MessageSecurityMode.SignAndEncrypt)}
    assert all(t.TokenType == ua.UserTokenType.UserName for e in eps for t in e.UserIdentityTokens)
    with pytest.raises(ua.UaStatusCodeError):
        asyncio.run(session("wrong"))


def _run_command(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "controller.ops.opcua_command", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=TIMEOUT)


@pytest.mark.parametrize("args, names", [
    ((), "--certificate, --private-key, --users-file required"),
    (("--allow-anonymous-loopback", "--endpoint", "opc.tcp://0.0.0.0:4840"), "--allow-anonymous-loopback"),
    (("--allow-anonymous-loopback", "--endpoint", "opc.tcp://plant-scada:4840"), "'plant-scada' is not a loopback"),
    (("--allow-anonymous-loopback", "--endpoint", "http://127.0.0.1:4840"), "--endpoint"),
    (("--allow-anonymous-loopback", "--period", "0"), "--period"),
    (("--allow-anonymous-loopback", "--stale", "-1"), "--stale"),
    (("--allow-anonymous-loopback", "--connect", "udp/127.0.0.1:7447"), "udp/127.0.0.1:7447"),
    (("--certificate", "c.pem"), "--certificate and --private-key"),
    (("--allow-anonymous-loopback", "--site", "bad site"), "bad site"),
])
def test_a_bad_option_is_named_with_exit_status_2_and_no_traceback(args, names):
    r = _run_command(*args)
    assert r.returncode == 2, r.stderr
    assert names in r.stderr and "Traceback" not in r.stderr, r.stderr


@needs_openssl
def test_a_users_file_readable_by_others_is_refused(tmp_path):
    cert, key = openssl_cert(tmp_path, "server", "urn:hoistctl:opcua:test")
    users = tmp_path / "users"
    users.write_text("scada:pw\n")
    os.chmod(users, 0o644)
    r = _run_command("--certificate", str(cert), "--private-key", str(key), "--users-file", str(users))
    assert r.returncode == 2 and "--users-file" in r.stderr and "chmod 600" in r.stderr, r.stderr
    os.chmod(users, 0o600)
    os.chmod(key, 0o640)
    r = _run_command("--certificate", str(cert), "--private-key", str(key), "--users-file", str(users))
    assert r.returncode == 2 and "--private-key" in r.stderr, r.stderr


def test_the_documented_variable_table_is_the_address_space():
    text = (ROOT / "docs" / "opcua.md").read_text()
    rows = [line for line in text.splitlines() if line.startswith("| `2:")]
    documented = [(r.split("|")[2].strip(" `"), r.split("|")[3].strip()) for r in rows]
    assert documented == [(v.node_id, v.dtype) for v in VARIABLES]
    assert NAMESPACE_URI in text


@needs_openssl
def test_trusted_clients_admits_a_listed_client_certificate_and_refuses_another(publisher, tmp_path):
    pub, zport = publisher
    scert, skey = openssl_cert(tmp_path, "server", "urn:hoistctl:opcua:test")
    good = openssl_cert(tmp_path, "client", CLIENT_URI, "-key.pem")
    other = openssl_cert(tmp_path, "stranger", CLIENT_URI, "-key.pem")
    trusted = tmp_path / "trusted"
    trusted.mkdir()
    shutil.copy(good[0], trusted / "client.pem")
    users = tmp_path / "users"
    users.write_text("scada:pw1\n")
    os.chmod(users, 0o600)
    oport = free_port()
    proc, lines, _ = start_server(zport, oport, "--certificate", str(scert), "--private-key", str(skey),
                                  "--users-file", str(users), "--trusted-clients", str(trusted))
    url = f"opc.tcp://127.0.0.1:{oport}"

    async def session(cert, key):
        async with await secure_client(url, scert, cert, key, "scada", "pw1") as client:
            ns = await client.get_namespace_index(NAMESPACE_URI)
            return await node(client, ns, "Service/Alive").read_value()

    try:
        assert isinstance(asyncio.run(session(*good)), bool)   # the listed client gets a session and reads
        with pytest.raises(ua.uaerrors.BadCertificateUntrusted):
            asyncio.run(session(*other))
    finally:
        stop_server(proc, lines)


def test_a_running_demo_service_is_served_with_consistent_values_and_goes_bad_when_it_stops(tmp_path):
    zport, oport = free_port(), free_port()
    cfgp = write_config(tmp_path, zport)
    cfg = load_config(cfgp)
    proc, lines, _ = start_server(zport, oport, "--config", str(cfgp), "--site", cfg["service"]["site"],
                                  "--unit", cfg["service"]["unit"], "--allow-anonymous-loopback")
    # the simulated clock: the demo's verdict must not depend on how loaded the machine is (a real-time
    # run on a loaded machine can latch FAULT overrun_burst, which is the demo's own business, not this test's)
    demo = hoistctl("demo", "--config", str(cfgp), "--seconds", "30", "--fast", "--quiet", "--json")

    async def run():
        async with Client(f"opc.tcp://127.0.0.1:{oport}") as client:
            ns = await client.get_namespace_index(NAMESPACE_URI)
            changes = await subscribe(client, ns, ["Service/Lifecycle", "Service/Alive"])
            await changes.wait_for(lambda nid, v, dv: nid == "Hoist/Service/Lifecycle" and v == "ACTIVE", 90)
            paths = ["Tension/T1", "Tension/T2", "Tension/Eta", "Force/FdProjected", "Force/Dmin", "Force/Dmax",
                     "Interlock/State", "Interlock/StateCode", "Service/Seq", "Service/ConfigHash"]
            dvs = await client.read_attributes([node(client, ns, p) for p in paths])
            got = dict(zip(paths, (dv.Value.Value for dv in dvs)))
            good = all(dv.StatusCode.is_good() for dv in dvs)
            await changes.wait_for(lambda nid, v, dv: nid == "Hoist/Service/Alive" and v is False, 60)
            after = await node(client, ns, "Tension/Eta").read_data_value(raise_on_bad_status=False)
            return got, good, after.StatusCode.value

    try:
        got, good, after = asyncio.run(run())
        out, err = demo.communicate(timeout=TIMEOUT)
    finally:
        if demo.poll() is None:
            demo.kill()
        stop_server(proc, lines)
    assert demo.returncode == 0, err
    assert good, got
    t1, t2 = got["Tension/T1"], got["Tension/T2"]
    assert t1 > 0 and t2 > 0 and got["Tension/Eta"] == pytest.approx((t1 - t2) / (t1 + t2), abs=1e-9)
    assert got["Force/Dmin"] - 1e-6 <= got["Force/FdProjected"] <= got["Force/Dmax"] + 1e-6
    # the name served must match the code served (DBC codes: OK 0, WARN 1, TRIP 2, FAULT 3, STARTUP 4)
    assert got["Interlock/State"] == ("OK", "WARN", "TRIP", "FAULT", "STARTUP")[got["Interlock/StateCode"]]
    assert got["Service/Seq"] > 0
    assert got["Service/ConfigHash"] == json.loads(out.strip().splitlines()[-1])["demo"]["config_hash"]
    assert after == NO_COMMUNICATION
