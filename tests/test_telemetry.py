"""Telemetry adapter tests: two zenoh sessions on loopback, explicit TCP endpoints, no multicast.

Synchronisation is by threading.Event / queue.get(timeout=...) only (no sleeps).
"""
from __future__ import annotations

import json
import queue
import socket
import threading
import time

import pytest
import zenoh

from io_adapters.telemetry import (STATE_FIELDS, EndpointError, Slot, TelemetryPublisher, decode_event,
                                   decode_state, encode_state, zenoh_config)

TIMEOUT = 10.0


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def make_state(seq: int) -> dict:
    d = {f: float(i) + seq * 1e-3 for i, f in enumerate(STATE_FIELDS)}
    d.update(seq=seq, interlock_state=seq % 4, step_us=100 + seq, interlock_reason=seq % 7, wake_latency_us=-3,
             cycle=2 * seq, overruns=seq // 10, dropped=0)
    return d


@pytest.fixture
def pair():
    """(publisher listening on 127.0.0.1:PORT, observer session connecting to it, liveliness queue)."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    status_calls = []

    def status_fn():
        status_calls.append(1)
        return {"state": "RUNNING", "loop_hz": 1000}

    pub = TelemetryPublisher("siteA", "unit1", zenoh_config("peer", listen=[ep]), capacity=256,
                             status_fn=status_fn)
    obs = zenoh.open(zenoh_config("peer", connect=[ep]))
    alive_q: queue.Queue = queue.Queue()
    ls = obs.liveliness().declare_subscriber(pub.key_alive, lambda s: alive_q.put(s.kind), history=True)
    # token is declared last by the publisher, so once it is visible the status queryable is too
    assert alive_q.get(timeout=TIMEOUT) == zenoh.SampleKind.PUT
    try:
        yield pub, obs, alive_q
    finally:
        pub.close()
        ls.undeclare()
        obs.close()


def test_state_stream_in_order_and_events(pair):
    pub, obs, _ = pair
    got: queue.Queue = queue.Queue()
    evq: queue.Queue = queue.Queue()
    sub = obs.declare_subscriber(pub.key_state, lambda s: got.put((s.payload.to_bytes(), str(s.encoding))))
    esub = obs.declare_subscriber("hoist/@v1/siteA/unit1/telemetry/events",
                                  lambda s: evq.put((s.payload.to_bytes(), str(s.encoding))))
    assert pub.wait_for_subscriber(TIMEOUT)
    for i in range(200):
        assert pub.submit(make_state(i))
    seqs = []
    for _ in range(200):
        payload, enc = got.get(timeout=TIMEOUT)
        assert enc == "application/protobuf;hoist.v1.State"
        st = decode_state(payload)
        assert st == pytest.approx(make_state(st["seq"]))
        seqs.append(st["seq"])
    assert seqs == list(range(200))

    # events: reliable channel; wait until the event publisher sees the subscriber too
    assert pub.wait_for_subscriber(TIMEOUT, channel="events")
    assert pub.event("interlock", 1.5, frm="OK", to="WARN")
    payload, enc = evq.get(timeout=TIMEOUT)
    ev = decode_event(payload)
    assert enc == "application/json;hoist.v1.Event"
    assert (ev["schema"], ev["kind"], ev["to"], ev["t"]) == ("hoist.v1.Event", "interlock", "WARN", 1.5)
    c = pub.counters()
    assert c["published"] == 200 and c["dropped_slot"] == 0 and c["put_errors"] == 0
    sub.undeclare()
    esub.undeclare()


def test_status_queryable_answers_json(pair):
    pub, obs, _ = pair
    replies = list(obs.get(pub.key_status, timeout=TIMEOUT))
    assert len(replies) == 1 and replies[0].ok is not None
    r = replies[0].ok
    assert str(r.encoding).startswith("application/json")
    st = json.loads(r.payload.to_string())
    assert st["site"] == "siteA" and st["unit"] == "unit1"
    assert st["app"] == {"state": "RUNNING", "loop_hz": 1000}
    assert set(st["counters"]) >= {"published", "dropped_slot", "put_errors"}


def test_liveliness_token_visible_then_gone_after_close(pair):
    pub, obs, alive_q = pair
    toks = [str(r.ok.key_expr) for r in obs.liveliness().get("hoist/@v1/**", timeout=TIMEOUT)]
    assert toks == [pub.key_alive]
    pub.close()
    assert alive_q.get(timeout=TIMEOUT) == zenoh.SampleKind.DELETE
    assert list(obs.liveliness().get("hoist/@v1/**", timeout=2.0)) == []
    pub.close()  # idempotent
    assert not pub._thread.is_alive()


def test_try_put_on_full_slot_drops_without_blocking():
    slot = Slot(2)
    assert slot.try_put("a") and slot.try_put("b")
    result = {}

    def producer():
        t0 = time.perf_counter()
        result["ok"] = slot.try_put("c")
        result["dt"] = time.perf_counter() - t0

    th = threading.Thread(target=producer)
    th.start()
    th.join(timeout=TIMEOUT)
    assert not th.is_alive(), "try_put blocked on a full slot"
    assert result["ok"] is False and slot.dropped == 1 and result["dt"] < 0.05
    assert slot.take() == "a" and slot.take() == "b" and slot.take() is None
    assert slot.try_put("d") and slot.take() == "d"
    single = Slot()
    assert single.try_put(1) and not single.try_put(2) and single.dropped == 1


def test_publisher_counts_slot_drops_and_decimates():
    # nobody connects; how many of the decimated-in samples the thread drains before the next submit is
    # timing-dependent, so assert the accounting invariant published + dropped_slot == accepted-for-slot.
    pub = TelemetryPublisher("s", "u", zenoh_config(listen=[f"tcp/127.0.0.1:{free_port()}"]), decimate=4,
                             capacity=1)
    try:
        for i in range(8):
            pub.submit(make_state(i))
        assert pub.submitted == 8 and pub.decimated == 6
    finally:
        pub.close()
    c = pub.counters()
    assert c["published"] + c["dropped_slot"] == 2 and c["put_errors"] == 0


@pytest.mark.parametrize("bad", ["udp/127.0.0.1:7447", "127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:70000",
                                 "tcp/127.0.0.1:0", "quic/127.0.0.1:7447", "tcp/256.1.1.1:7447",
                                 "tcp/[::zz]:7447", "tcp/127.0.0.1:7447/extra"])
def test_config_rejects_bad_endpoint_naming_it(bad):
    with pytest.raises(EndpointError) as ei:
        zenoh_config("peer", listen=[bad])
    assert repr(bad) in str(ei.value)
    with pytest.raises(EndpointError) as ei:
        zenoh_config("peer", connect=[bad])
    assert repr(bad) in str(ei.value) and "connect" in str(ei.value)


def test_config_other_validation():
    with pytest.raises(EndpointError, match="10.1.2.3"):
        zenoh_config(connect=["tcp/10.1.2.3:7447"], loopback_only=True)
    with pytest.raises(EndpointError, match="no listen or connect"):
        zenoh_config()
    with pytest.raises(EndpointError, match="client"):
        zenoh_config("client", listen=["tcp/127.0.0.1:7447"])
    with pytest.raises(ValueError, match="mode"):
        zenoh_config("broker", listen=["tcp/127.0.0.1:7447"])
    with pytest.raises(EndpointError, match="sequences"):
        zenoh_config(listen="tcp/127.0.0.1:7447")
    with pytest.raises(ValueError, match="decimate"):
        TelemetryPublisher("s", "u", zenoh_config(listen=["tcp/127.0.0.1:7447"]), decimate=0)
    with pytest.raises(ValueError, match="site"):
        TelemetryPublisher("a/b", "u", zenoh_config(listen=["tcp/127.0.0.1:7447"]))


@pytest.mark.parametrize("mode,listen,connect", [
    ("peer", ["tcp/127.0.0.1:7447"], []),
    ("client", [], ["tcp/localhost:7447", "tcp/[::1]:7448"]),
    ("router", ["tcp/0.0.0.0:7447"], ["tcp/hoist-gw.example:7447"]),
])
def test_config_always_disables_multicast_and_gossip(mode, listen, connect):
    cfg = zenoh_config(mode, listen=listen, connect=connect)
    scouting = json.loads(cfg.get_json("scouting"))
    assert scouting["multicast"]["enabled"] is False
    assert scouting["gossip"]["enabled"] is False
    assert json.loads(cfg.get_json("mode")) == mode
    assert json.loads(cfg.get_json("listen/endpoints")) == listen
    assert json.loads(cfg.get_json("connect/endpoints")) == connect


def test_state_codec_roundtrip_and_errors():
    s = make_state(7)
    b = encode_state(s)
    assert decode_state(b) == pytest.approx(s)
    assert decode_state(encode_state(tuple(s[f] for f in STATE_FIELDS)))["seq"] == 7
    with pytest.raises(ValueError, match="not a hoist.v1.State"):
        decode_state(b"\xff\xff\xff")
    with pytest.raises(ValueError, match="interlock_state = 9"):
        encode_state(dict(s, interlock_state=9))
    assert decode_state(encode_state(dict(s, step_us=2 ** 40)))["step_us"] == 2 ** 32 - 1  # saturates
    with pytest.raises(ValueError, match="missing field 'T1'"):
        encode_state({k: v for k, v in s.items() if k != "T1"})


def test_json_safe_turns_non_finite_floats_into_none_keys_into_strings_and_tuples_into_lists():
    from io_adapters.telemetry import json_safe

    doc = {1: [float("nan"), 1.5, (float("inf"), -float("inf"))], "a": {"b": "x", "c": None, "d": 2}}
    assert json_safe(doc) == {"1": [None, 1.5, [None, None]], "a": {"b": "x", "c": None, "d": 2}}
    json.dumps(json_safe(doc), allow_nan=False)
