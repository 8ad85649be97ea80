"""Hostile telemetry on loopback: a forging Zenoh session (peer mode and client mode, explicit
tcp/127.0.0.1 endpoints, scouting off) puts forged state samples and events and answers the status query;
it also captures genuine samples and re-sends them. With the site key every reader drops and counts all
of it and takes only the service's status reply; without a key readers say the data is unauthenticated.
A key file that group or world can read is refused at start-up naming its field.

Synchronisation is by callbacks into queues and Zenoh matching listeners, never by sleeping."""
from __future__ import annotations

import argparse
import json
import os
import queue
import threading

import pytest
import zenoh

from io_adapters.telemetry import STATE_FIELDS, TelemetryPublisher, encode_event, encode_state, zenoh_config
from io_adapters.telemetry import auth

from controller.ops.telemetry_client import TelemetryClient

from tests.telemetry_helpers import free_port

pytestmark = pytest.mark.hostile

TIMEOUT = 15.0
SITE, UNIT = "siteH", "unitH"
PREFIX = f"hoist/@v1/{SITE}/{UNIT}/telemetry"
KEY = b"0123456789abcdef0123456789abcdef"
N_FORGED = 20


def _state(seq: int, lifecycle_marker: float = 1.0) -> dict:
    d = {f: lifecycle_marker for f in STATE_FIELDS}
    d.update(seq=seq, interlock_state=0, interlock_reason=0, step_us=10, wake_latency_us=1, cycle=seq, overruns=0,
             dropped=0)
    return d


class Reader:
    """A TelemetryClient whose callbacks feed queues (what monitor/record/foxglove/opcua build on)."""

    def __init__(self, port: int, key: bytes | None, extra: tuple[str, ...] = ()) -> None:
        self.states: queue.SimpleQueue = queue.SimpleQueue()
        self.events: queue.SimpleQueue = queue.SimpleQueue()
        self.rejected: queue.SimpleQueue = queue.SimpleQueue()
        self.client = TelemetryClient(zenoh_config("peer", connect=[f"tcp/127.0.0.1:{port}", *extra]), SITE, UNIT,
                                      on_state=lambda st, data, rx: self.states.put(st),
                                      on_event=lambda ev, data, rx: self.events.put(ev),
                                      on_rejected=lambda kind, verdict: self.rejected.put((kind, verdict)),
                                      auth_key=key)

    def take(self, q: queue.SimpleQueue, n: int) -> list:
        return [q.get(timeout=TIMEOUT) for _ in range(n)]

    def drain(self, q: queue.SimpleQueue) -> list:
        out = []
        while True:
            try:
                out.append(q.get_nowait())
            except queue.Empty:
                return out


def _wait_matching(zpub) -> None:
    ev = threading.Event()
    listener = zpub.declare_matching_listener(lambda st: ev.set() if st.matching else None)
    try:
        assert zpub.matching_status.matching or ev.wait(TIMEOUT), "no subscriber matched"
    finally:
        listener.undeclare()


@pytest.fixture
def port():
    return free_port()


@pytest.fixture
def service(port):
    pub = TelemetryPublisher(SITE, UNIT, zenoh_config("peer", listen=[f"tcp/127.0.0.1:{port}"]), 1,
                             status_fn=lambda: {"lifecycle": "active"}, auth_key=KEY)
    yield pub
    pub.close()


def _forger_and_reader(port: int, mode: str, key: bytes | None = KEY) -> tuple[zenoh.Session, Reader]:
    """A forging session and a reader it can reach. Client mode: the forger connects to the service's
    listener and the service routes its puts to the reader (what the finding reproduced). Peer mode: a
    peer does not route between the peers connected to it, so the forging peer listens on a port of its
    own that the reader also connects to (a monitor given several endpoints on a plant network)."""
    if mode == "client":
        forger = zenoh.open(zenoh_config("client", connect=[f"tcp/127.0.0.1:{port}"]))
        return forger, Reader(port, key)
    fport = free_port()
    forger = zenoh.open(zenoh_config("peer", listen=[f"tcp/127.0.0.1:{fport}"]))
    return forger, Reader(port, key, (f"tcp/127.0.0.1:{fport}",))


def _genuine(service: TelemetryPublisher, reader: Reader, seqs) -> list:
    assert service.wait_for_subscriber(TIMEOUT)
    for s in seqs:
        assert service.submit(_state(s))
    return [st["seq"] for st in reader.take(reader.states, len(seqs))]


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_forged_state_samples_and_events_never_reach_a_keyed_reader_and_are_counted(service, port, mode):
    forger, reader = _forger_and_reader(port, mode)
    try:
        assert _genuine(service, reader, [1, 2]) == [1, 2]
        fst = forger.declare_publisher(f"{PREFIX}/state")
        fev = forger.declare_publisher(f"{PREFIX}/events")
        _wait_matching(fst)
        _wait_matching(fev)
        # no tag, a garbage tag of the right length, and a tag made with another key
        other = auth.Signer(b"not-the-site-key-at-all-000000000")
        for i in range(N_FORGED):
            data = encode_state(_state(1000 + i, 6.66))
            att = (None, b"HMA1" + bytes(auth.ATTACHMENT_LEN - 4), other.sign(f"{PREFIX}/state", data))[i % 3]
            fst.put(data, attachment=att)
        fev.put(encode_event(1, 0.0, "interlock", {"state": "OK", "reason": "forged"}))
        rejected = reader.take(reader.rejected, N_FORGED + 1)
        assert sorted(set(rejected)) == [("event", auth.FORGED), ("state", auth.FORGED)]
        assert _genuine(service, reader, [3]) == [3]    # the genuine stream still flows, and nothing else did
        assert reader.drain(reader.states) == [] and reader.drain(reader.events) == []
        c = reader.client.auth_counters()
        assert c["authenticated"] is True and c["forged"] == N_FORGED + 1 and c["replayed"] == 0
    finally:
        forger.close()
        reader.client.close()


@pytest.mark.parametrize("mode", ["peer", "client"])
def test_a_forged_status_reply_is_ignored_and_only_the_services_reply_is_taken(service, port, mode):
    forger, reader = _forger_and_reader(port, mode)
    forged_doc = json.dumps({"schema": "hoist.v1.Status", "site": SITE, "unit": UNIT, "app": {"lifecycle": "FORGED"}})
    answered = threading.Event()

    def answer(q: zenoh.Query) -> None:
        answered.set()
        q.reply(f"{PREFIX}/status", forged_doc)

    qbl = forger.declare_queryable(f"{PREFIX}/status", answer)
    try:
        for _ in range(3):     # both answer: the service's reply is the one taken, whichever comes first
            doc = reader.client.query_status(TIMEOUT)
            assert doc is not None and doc["app"] == {"lifecycle": "active"} and doc["authenticated"] is True
        # the service now answers with an error reply: the forger's is the only data reply, and is refused
        service._status_fn = lambda: 1 / 0
        before = reader.client.forged_status
        answered.clear()
        assert reader.client.query_status(3.0) is None
        assert answered.is_set() and reader.client.forged_status == before + 1
    finally:
        qbl.undeclare()
        forger.close()
        reader.client.close()


def test_an_unkeyed_reader_would_show_the_forged_status_reply(port):
    """The positive control of the test above: without verification the forger's reply is what a
    monitor shows, so the keyed reader's refusal is what makes the difference."""
    forger = zenoh.open(zenoh_config("peer", listen=[f"tcp/127.0.0.1:{port}"]))
    qbl = forger.declare_queryable(f"{PREFIX}/status", lambda q: q.reply(f"{PREFIX}/status", '{"app": "FORGED"}'))
    reader = Reader(port, None)
    try:
        doc = reader.client.query_status(TIMEOUT)
        assert doc == {"app": "FORGED", "authenticated": False}
    finally:
        qbl.undeclare()
        forger.close()
        reader.client.close()


def test_replayed_genuine_samples_and_a_genuine_event_replayed_as_state_are_rejected(service, port):
    forger, reader = _forger_and_reader(port, "client")
    captured: queue.SimpleQueue = queue.SimpleQueue()
    subs = [forger.declare_subscriber(f"{PREFIX}/{ch}", lambda s: captured.put(
        (str(s.key_expr), s.payload.to_bytes(), s.attachment.to_bytes()))) for ch in ("state", "events")]
    try:
        assert service.wait_for_subscriber(TIMEOUT, "events")
        assert service.event("fault", 0.5, reason="test")
        assert reader.take(reader.events, 1)[0]["kind"] == "fault"
        assert _genuine(service, reader, [1, 2, 3, 4]) == [1, 2, 3, 4]
        got = [captured.get(timeout=TIMEOUT) for _ in range(5)]
        fst = forger.declare_publisher(f"{PREFIX}/state")
        _wait_matching(fst)
        states = [g for g in got if g[0].endswith("/state")]
        event = next(g for g in got if g[0].endswith("/events"))
        for _, data, att in states:
            fst.put(data, attachment=att)
        fst.put(event[1], attachment=event[2])     # genuine tag, but over the events key expression
        rejected = reader.take(reader.rejected, len(states) + 1)
        assert rejected.count(("state", auth.REPLAYED)) == len(states) == 4
        assert rejected.count(("state", auth.FORGED)) == 1
        assert reader.drain(reader.states) == []
        assert reader.client.auth_counters()["replayed"] == 4
    finally:
        for s in subs:
            s.undeclare()
        forger.close()
        reader.client.close()


def test_a_captured_sample_of_a_session_the_reader_never_saw_is_refused_when_old(monkeypatch):
    signer = auth.Signer(KEY)
    t_now = 1_800_000_000 * 10**9
    monkeypatch.setattr(auth.time, "time_ns", lambda: t_now - 60 * 10**9)   # signed a minute ago
    data = encode_state(_state(7))
    att = signer.sign(f"{PREFIX}/state", data)
    monkeypatch.setattr(auth.time, "time_ns", lambda: t_now)
    fresh = auth.Verifier(KEY, max_age_s=30.0)
    assert fresh.verify(f"{PREFIX}/state", data, att) == auth.STALE
    assert auth.Verifier(KEY, max_age_s=120.0).verify(f"{PREFIX}/state", data, att) == auth.OK
    assert auth.Verifier(KEY).verify(f"{PREFIX}/state", data + b"\x00", att) == auth.FORGED


def test_an_unauthenticated_stream_is_delivered_but_marked_so_in_the_monitor_json(port, capsys):
    from controller.ops.monitor import run_monitor

    pub = TelemetryPublisher(SITE, UNIT, zenoh_config("peer", listen=[f"tcp/127.0.0.1:{port}"]), 1)
    stop = threading.Event()

    def feed():
        assert pub.wait_for_subscriber(TIMEOUT)
        n = 0
        while not stop.is_set():
            n += 1
            pub.submit(_state(n))
            stop.wait(0.02)   # a steady stream for the monitor, not synchronisation

    th = threading.Thread(target=feed, daemon=True)
    th.start()
    args = argparse.Namespace(connect=[f"tcp/127.0.0.1:{port}"], site=SITE, unit=UNIT, config=None, tls_ca=None,
                              tls_cert=None, tls_key=None, user=None, password_file=None, auth_key_file=None,
                              once=True, json=True, timeout=TIMEOUT, seconds=None, interval=1.0)
    try:
        assert run_monitor(args) == 0
    finally:
        stop.set()
        th.join(TIMEOUT)
        pub.close()
    snap = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert snap["state"] is not None and snap["authenticated"] is False
    assert snap["status"]["authenticated"] is False


@pytest.mark.parametrize("mode", [0o640, 0o604, 0o660], ids=["group-read", "world-read", "group-rw"])
def test_a_key_file_with_group_or_world_permissions_is_refused_at_start_naming_the_field(tmp_path, mode):
    from controller.config import ConfigError, load_config
    from controller.service.preflight import check_start

    kf = tmp_path / "telemetry.key"
    kf.write_bytes(KEY)
    os.chmod(kf, mode)
    cfg = load_config().with_overrides({"telemetry.auth_key_file": str(kf)})
    with pytest.raises(ConfigError) as ei:
        check_start(cfg, ports=False)
    msg = str(ei.value)
    assert "telemetry.auth_key_file" in msg and f"{mode:04o}" in msg and "group/world" in msg
    os.chmod(kf, 0o400)
    check_start(cfg, ports=False)      # the same file, owner-only, is accepted


def test_the_systemd_credential_is_the_key_when_the_config_names_none_and_is_checked_like_a_file(
        tmp_path, monkeypatch):
    from controller.config import load_config
    from controller.service.telemetry_tap import auth_key_from

    tcfg = load_config()["telemetry"]
    assert auth_key_from(tcfg) is None or os.environ.get("CREDENTIALS_DIRECTORY")
    monkeypatch.setenv("CREDENTIALS_DIRECTORY", str(tmp_path))
    assert auth_key_from(tcfg) is None          # no credential loaded: the demo stays open
    cred = tmp_path / "telemetry.key"
    cred.write_bytes(KEY + b"\n")
    os.chmod(cred, 0o400)
    assert auth_key_from(tcfg) == KEY
    os.chmod(cred, 0o644)
    with pytest.raises(ValueError, match="telemetry.auth_key_file.*0644.*group/world"):
        auth_key_from(tcfg)
