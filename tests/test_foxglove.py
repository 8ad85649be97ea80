"""`hoistctl foxglove`: the service's own TelemetryPublisher on a private loopback port, the bridge, and a
Foxglove WebSocket client (``websockets``, subprotocol ``foxglove.sdk.v1``) that subscribes and decodes.

Synchronisation: queue/condition waits with timeouts only (the bridge says when a subscription is
active; the client's ``recv`` has a timeout).
"""
from __future__ import annotations

import base64
import json
import signal
import struct
import subprocess
import sys
import threading
import time

import pytest

pytest.importorskip("foxglove")
pytest.importorskip("websockets")

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # noqa: E402
from websockets.sync.client import connect  # noqa: E402

from io_adapters.telemetry import STATE_FIELDS, TelemetryPublisher, decode_state, zenoh_config  # noqa: E402
from io_adapters.telemetry.schema import file_descriptor_set  # noqa: E402

from controller.ops.foxglove_bridge import FoxgloveBridge, channel_specs, check_host  # noqa: E402
from controller.ops.foxglove_layout import LAYOUT_PATH, layout_json, referenced_topics  # noqa: E402
from tests.telemetry_helpers import Lines, free_port  # noqa: E402

TIMEOUT = 20.0
SITE, UNIT = "fgsite", "fgunit"
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def make_state(seq: int) -> dict:
    d = {f: 1000.0 * i + 0.25 * seq for i, f in enumerate(STATE_FIELDS)}
    d.update(seq=seq, interlock_state=seq % 4, step_us=50 + seq, interlock_reason=seq % 5, wake_latency_us=-7,
             cycle=3 * seq, overruns=seq // 8, dropped=0)
    return d


class FoxgloveClient:
    """Minimal Foxglove WebSocket client: serverInfo + advertise, subscribe, binary message data."""

    def __init__(self, url: str) -> None:
        self._conn = connect(url, subprotocols=SUBPROTOCOLS, open_timeout=TIMEOUT)
        self.ws = self._conn.__enter__()
        self.channels: dict[str, dict] = {}
        self._next_sub = 1
        self._subs: dict[int, str] = {}
        while len(self.channels) < 3:
            msg = json.loads(self.ws.recv(timeout=TIMEOUT))
            if msg["op"] == "advertise":
                self.channels.update({c["topic"]: c for c in msg["channels"]})

    def subscribe(self, topic: str) -> int:
        sid = self._next_sub
        self._next_sub += 1
        self._subs[sid] = topic
        sub = {"id": sid, "channelId": self.channels[topic]["id"]}
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": [sub]}))
        return sid

    def messages(self, sid: int, n: int) -> list[tuple[int, bytes]]:
        """The next ``n`` messages of subscription ``sid`` as (log_time_ns, payload)."""
        out = []
        end = time.monotonic() + TIMEOUT
        while len(out) < n:
            left = end - time.monotonic()
            assert left > 0, f"only {len(out)} of {n} messages within {TIMEOUT} s"
            frame = self.ws.recv(timeout=left)
            if isinstance(frame, bytes) and frame[0] == 0x01:
                sub, log_time = struct.unpack_from("<IQ", frame, 1)
                if sub == sid:
                    out.append((log_time, frame[13:]))
        return out

    def close(self) -> None:
        self._conn.__exit__(None, None, None)


@pytest.fixture
def live():
    """(publisher, bridge serving on an ephemeral loopback port); the bridge thread answers subscriptions."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    pub = TelemetryPublisher(SITE, UNIT, zenoh_config("peer", listen=[ep]), capacity=256)
    bridge = FoxgloveBridge(zenoh_config("peer", connect=[ep]), SITE, UNIT, host="127.0.0.1", port=0)
    stop = threading.Event()
    th = threading.Thread(target=bridge.run_until, args=(stop,), daemon=True)
    th.start()
    try:
        assert pub.wait_for_subscriber(TIMEOUT, "state") and pub.wait_for_subscriber(TIMEOUT, "events")
        yield pub, bridge
    finally:
        stop.set()
        th.join(TIMEOUT)
        bridge.close()
        pub.close()


def _state_class(schema_b64: str):
    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(schema_b64))
    pool = descriptor_pool.DescriptorPool()
    for fp in fds.file:
        pool.Add(fp)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName("hoist.v1.State"))


def test_the_bridge_advertises_the_recorders_topics_encodings_and_schemas(live):
    pub, bridge = live
    client = FoxgloveClient(bridge.url)
    try:
        assert client.ws.subprotocol in SUBPROTOCOLS
        specs = {s["topic"]: s for s in channel_specs(pub.key_state, pub.key_events, pub.key_alive)}
        assert set(client.channels) == set(specs) == {pub.key_state, pub.key_events, pub.key_alive}
        for topic, ch in client.channels.items():
            s = specs[topic]
            assert (ch["encoding"], ch["schemaName"], ch["schemaEncoding"]) == (
                s["message_encoding"], s["schema_name"], s["schema_encoding"])
        state = client.channels[pub.key_state]
        assert (state["encoding"], state["schemaName"]) == ("protobuf", "hoist.v1.State")
        assert base64.b64decode(state["schema"]) == file_descriptor_set()
        assert json.loads(client.channels[pub.key_events]["schema"])["title"] == "hoist.v1.Event"
    finally:
        client.close()


def test_a_subscribed_client_decodes_the_published_state_values_in_order_with_receive_log_times(live):
    pub, bridge = live
    client = FoxgloveClient(bridge.url)
    try:
        State = _state_class(client.channels[pub.key_state]["schema"])   # what Foxglove decodes with
        sid = client.subscribe(pub.key_state)
        assert bridge.wait_subscribed(pub.key_state, TIMEOUT)
        t_before = time.time_ns()
        for seq in range(100):
            assert pub.submit(make_state(seq))
        got = client.messages(sid, 100)
        t_after = time.time_ns()
    finally:
        client.close()
    seqs = []
    for log_time, payload in got:
        msg = State.FromString(payload)
        want = make_state(msg.seq)
        assert {f: getattr(msg, f) for f in STATE_FIELDS} == pytest.approx(want)
        assert decode_state(payload) == pytest.approx(want)
        assert t_before <= log_time <= t_after
        seqs.append(msg.seq)
    assert seqs == list(range(100))
    assert bridge.counters.state == 100 and bridge.counters.bad_payloads == 0


def test_events_arrive_as_published_and_alive_is_told_to_a_late_subscriber_and_on_service_stop(live):
    pub, bridge = live
    client = FoxgloveClient(bridge.url)
    try:
        alive_sid = client.subscribe(pub.key_alive)
        # the token was seen before this client connected: the bridge repeats it to the new subscriber
        [(_, first)] = client.messages(alive_sid, 1)
        assert json.loads(first) == {"alive": True}
        ev_sid = client.subscribe(pub.key_events)
        assert bridge.wait_subscribed(pub.key_events, TIMEOUT)
        assert pub.event("interlock", 12.5, frm="OK", to="TRIP", reason="ETA_LIMIT", eta=0.093)
        [(_, payload)] = client.messages(ev_sid, 1)
        ev = json.loads(payload)
        assert {k: ev[k] for k in ("schema", "kind", "t", "frm", "to", "reason", "eta")} == {
            "schema": "hoist.v1.Event", "kind": "interlock", "t": 12.5, "frm": "OK", "to": "TRIP",
            "reason": "ETA_LIMIT", "eta": 0.093}
        pub.close()
        # a repeat of "true" may precede it if the token arrived while this client was subscribing
        seen = [json.loads(client.messages(alive_sid, 1)[0][1])["alive"]]
        while seen[-1] is not False:
            seen.append(json.loads(client.messages(alive_sid, 1)[0][1])["alive"])
        assert set(seen[:-1]) <= {True}
    finally:
        client.close()
    assert bridge.counters.alive_history == [True, False]


def test_the_shipped_layout_is_the_generated_one_and_reads_only_topics_and_fields_that_exist():
    from controller.config import load_config

    cfg = load_config(None)
    site, unit = cfg["service"]["site"], cfg["service"]["unit"]
    text = LAYOUT_PATH.read_text()
    assert text == layout_json(site, unit), "regenerate: python -m controller.ops.foxglove_command --layout-out " \
                                            "config/foxglove-layout.json"
    layout = json.loads(text)
    prefix = f"hoist/@v1/{site}/{unit}/telemetry"
    topics = {s["topic"] for s in channel_specs(f"{prefix}/state", f"{prefix}/events", f"{prefix}/alive")}
    assert referenced_topics(layout) == topics
    state_paths = [p for p in _strings(layout, "value") if p.startswith(f'"{prefix}/state".')]
    fields = {p.split(".", 1)[1].split(".@")[0] for p in state_paths}
    assert fields <= set(STATE_FIELDS), fields - set(STATE_FIELDS)
    # eta with its band, command and measured currents, forces, interlock timeline
    assert {"eta", "eta_max", "I1_cmd", "I1_meas", "I2_cmd", "I2_meas", "Fd_projected", "Dmin", "Dmax",
            "interlock_state", "interlock_reason"} <= fields
    assert f'"{prefix}/state".eta_max.@negative' in state_paths


def test_a_layout_for_another_unit_names_that_units_topics_only(tmp_path):
    from controller.ops.foxglove_command import main

    out = tmp_path / "l.json"
    assert main(["--site", "s2", "--unit", "u9", "--layout-out", str(out)]) == 0
    assert referenced_topics(json.loads(out.read_text())) == {
        f"hoist/@v1/s2/u9/telemetry/{k}" for k in ("state", "events", "alive")}


def _strings(v, key):
    if isinstance(v, dict):
        for k, x in v.items():
            if k == key and isinstance(x, str):
                yield x
            else:
                yield from _strings(x, key)
    elif isinstance(v, list):
        for x in v:
            yield from _strings(x, key)


@pytest.mark.parametrize("host", ["192.0.2.10", "0.0.0.0", "example.com", ""])
def test_a_non_loopback_or_malformed_host_is_refused_without_allow_remote(host, capsys):
    from controller.ops.foxglove_command import main

    with pytest.raises(ValueError, match="--host"):
        check_host(host, allow_remote=False)
    assert main(["--site", "s", "--unit", "u", "--host", host]) == 2
    assert "--host" in capsys.readouterr().err


def test_loopback_hosts_are_accepted_and_allow_remote_lifts_the_restriction():
    assert [check_host(h, False) for h in ("127.0.0.1", "::1", "localhost")] == ["127.0.0.1", "::1", "localhost"]
    assert check_host("192.0.2.10", allow_remote=True) == "192.0.2.10"


def test_the_command_serves_until_sigterm_and_prints_its_url_and_counters():
    ep = f"tcp/127.0.0.1:{free_port()}"
    proc = subprocess.Popen([sys.executable, "-m", "controller.ops.foxglove_command", "--site", SITE, "--unit", UNIT,
                             "--connect", ep, "--port", "0"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    try:
        lines = Lines(proc)
        first = lines.wait_for(lambda o: "url" in o, TIMEOUT)
        assert first["url"].startswith("ws://127.0.0.1:")
        client = FoxgloveClient(first["url"])
        assert set(client.channels) == set(first["topics"])
        client.close()
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(TIMEOUT) == 0, proc.stderr.read()
        lines.join()
        assert lines.all[-1]["state"] == 0 and "alive_history" in lines.all[-1]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
