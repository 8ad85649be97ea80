"""The protobuf schema of record (config/hoist_state.proto) and the generated module the code uses agree;
the [telemetry] configuration section turns into the Zenoh configuration it describes."""
from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from controller.service.telemetry_tap import TelemetryTap, event_to_publisher, zenoh_config_from
from io_adapters.telemetry import STATE_FIELDS, decode_state, encode_state, new_record
from io_adapters.telemetry.schema import (EVENT_FIELD_SPECS, INTERLOCK_REASON_VALUES, INTERLOCK_STATE_VALUES,
                                          STATE_FIELD_SPECS, State, file_descriptor_set)
from controller.config import ConfigError, load_config

PROTO = Path(__file__).resolve().parent.parent / "config" / "hoist_state.proto"


def _proto_block(kind: str, name: str) -> str:
    m = re.search(rf"{kind} {name} \{{(.*?)\n\}}", PROTO.read_text(), re.S)
    assert m, f"{kind} {name} not in {PROTO}"
    return re.sub(r"//[^\n]*", "", m.group(1))


def test_the_proto_file_declares_exactly_the_state_fields_the_code_encodes():
    fields = re.findall(r"^\s*([A-Za-z0-9_<>, ]+?)\s+(\w+)\s*=\s*(\d+)(?:\s*\[[^]]*\])?;", _proto_block("message", "State"), re.M)
    assert [(n, int(i), t) for t, n, i in fields] == list(STATE_FIELD_SPECS)
    ev = re.findall(r"^\s*([A-Za-z0-9_<>, ]+?)\s+(\w+)\s*=\s*(\d+);", _proto_block("message", "Event"), re.M)
    assert [(n, int(i), t) for t, n, i in ev] == list(EVENT_FIELD_SPECS)


@pytest.mark.parametrize("enum, values", [("InterlockState", INTERLOCK_STATE_VALUES),
                                          ("InterlockReason", INTERLOCK_REASON_VALUES)])
def test_the_proto_enums_match_the_interlock_codes(enum, values):
    from controller.safety.interlock import REASON_NAMES, REASONS, STATE_NAMES

    got = re.findall(r"(\w+)\s*=\s*(\d+);", _proto_block("enum", enum))
    assert [n for n, _ in got] == list(values)
    if enum == "InterlockState":
        assert [(n.split("_", 1)[1].lower(), int(i)) for n, i in got] == [(n.lower(), i) for i, n in enumerate(STATE_NAMES)]
    else:   # reason codes are allocated in blocks: the proto has every defined code, gaps allowed
        assert [(n.split("_", 1)[1].lower(), int(i)) for n, i in got] == [(REASON_NAMES[int(r[0])], int(r[0]))
                                                                          for r in REASONS]


def test_a_state_record_round_trips_through_protobuf_and_the_descriptor_set_is_self_contained():
    from google.protobuf import descriptor_pb2

    rec = new_record()
    assert len(rec) == len(STATE_FIELDS)
    rec[STATE_FIELDS.index("seq")] = 41
    rec[STATE_FIELDS.index("eta")] = -0.0625
    rec[STATE_FIELDS.index("interlock_reason")] = 6
    rec[STATE_FIELDS.index("wake_latency_us")] = -12
    d = decode_state(encode_state(rec))
    assert (d["seq"], d["eta"], d["interlock_reason"], d["wake_latency_us"]) == (41, -0.0625, 6, -12)
    fds = descriptor_pb2.FileDescriptorSet.FromString(file_descriptor_set())
    assert [f.name for f in fds.file] == ["hoist_state.proto"] and fds.file[0].package == "hoist.v1"
    assert State.DESCRIPTOR.full_name == "hoist.v1.State"


def test_the_default_telemetry_section_is_loopback_only_with_scouting_off():
    cfg = load_config()
    t = cfg["telemetry"]
    assert t["listen"] == ["tcp/127.0.0.1:7447"] and t["loopback_only"] is True
    z = zenoh_config_from(t)
    assert json.loads(z.get_json("scouting/multicast/enabled")) is False
    assert json.loads(z.get_json("scouting/gossip/enabled")) is False
    assert json.loads(z.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]


def test_telemetry_file_paths_are_relative_to_the_configuration_and_errors_name_the_field(tmp_path):
    (tmp_path / "ca.pem").write_text("-----BEGIN CERTIFICATE-----\n")
    (tmp_path / "pw").write_text("secret\n")
    (tmp_path / "users").write_text("monitor:secret\n")
    t = dict(load_config()["telemetry"], connect=["tls/127.0.0.1:7448"], listen=[], tls_root_ca="ca.pem",
             auth_user="hoist1", auth_password_file="pw", auth_dictionary_file="users")
    z = zenoh_config_from(t, tmp_path)
    assert json.loads(z.get_json("transport/link/tls/root_ca_certificate")) == str(tmp_path / "ca.pem")
    assert json.loads(z.get_json("transport/auth/usrpwd/user")) == "hoist1"
    assert json.loads(z.get_json("transport/auth/usrpwd/password")) == "secret"
    with pytest.raises(ValueError, match="telemetry.auth_password_file"):
        zenoh_config_from(dict(t, auth_password_file="missing"), tmp_path)
    with pytest.raises(ValueError, match="telemetry.tls_root_ca is empty"):
        zenoh_config_from(dict(t, tls_root_ca="", tls_mtls=True), tmp_path)
    with pytest.raises(ValueError, match="telemetry.acl_file"):
        zenoh_config_from(dict(t, acl_file="nope.json5"), tmp_path)
    with pytest.raises(ValueError, match="not loopback"):
        zenoh_config_from(dict(t, connect=["tcp/192.168.1.10:7447"]), tmp_path)


@pytest.mark.parametrize("override, msg", [
    ({"telemetry.listen": "tcp/127.0.0.1:7447"}, "expected a list of non-empty strings"),
    ({"telemetry.mode": "router"}, "allowed peer, client"),
    ({"telemetry.decimation": 0}, "allowed range"),
])
def test_bad_telemetry_values_are_rejected_naming_the_field(override, msg):
    with pytest.raises(ConfigError, match=msg) as ei:
        load_config().with_overrides(override)
    assert next(iter(override)) in str(ei.value)


class _FakePublisher:
    def __init__(self, capacity=4):
        from io_adapters.telemetry import Slot

        self.slot = Slot(capacity)
        self.events = []
        self._status_fn = None

    def submit(self, r):
        return self.slot.try_put(r)

    def event(self, kind, t, **fields):
        self.events.append((kind, t, fields))
        return True


def test_event_log_records_become_publisher_events_with_clashing_keys_renamed():
    pub = _FakePublisher()
    assert event_to_publisher(pub, {"kind": "interlock", "t": 2.5, "seq": 9, "to": "TRIP", "schema": "x"})
    assert pub.events == [("interlock", 2.5, {"log_seq": 9, "to": "TRIP", "log_schema": "x"})]


def test_the_tap_never_overwrites_a_queued_record_and_counts_drops():
    """Ring of capacity + 2 records, advanced only on acceptance: records still queued keep their values."""
    from controller.runtime.loop import CycleSample
    from controller.service.ports import Measurement

    class Svc:
        class interlock:  # noqa: N801
            state, reason, transitions = 0, 0, 0
        m = Measurement(T1=2e5, T2=1.9e5)
        out = [0.0] * 40
        I_cmd = [0.5, 0.6]
        eta, eta_s, margin, eta_max, l0 = 0.02, 0.015, 0.08, 0.1, 700.0
        faults = 0
        cfg = {"service": {"strategy": "BLF-MRD-FT"}}
        io = None

        def clock_s(self):
            return 1.0

    pub = _FakePublisher(capacity=4)
    tap = TelemetryTap(pub, Svc())
    sample = CycleSample()
    for k in range(10):
        sample.cycle = k
        tap.publish(sample)
    queued = [pub.slot.take() for _ in range(4)]
    assert [r[STATE_FIELDS.index("seq")] for r in queued] == [0, 1, 2, 3]
    assert [r[STATE_FIELDS.index("cycle")] for r in queued] == [0, 1, 2, 3]
    assert pub.slot.dropped == 6 and tap.offered == 10
    assert len({id(r) for r in queued}) == 4
    assert pub.events and pub.events[0][0] == "interlock"


def test_an_attached_event_log_feeds_the_events_channel_instead_of_the_taps_own_transitions():
    from controller.runtime.loop import CycleSample
    from controller.service.ports import Measurement

    class Log:
        def __init__(self):
            self.sinks = []

        def add_sink(self, fn):
            self.sinks.append(fn)

    class Svc:
        class interlock:  # noqa: N801
            state, reason, transitions = 3, 6, 0
        m = Measurement(T1=2e5, T2=1.9e5)
        out = [0.0] * 40
        I_cmd = [0.0, 0.0]
        eta, eta_s, margin, eta_max, l0 = 0.0, 0.0, 0.1, 0.1, 700.0
        events = Log()

        def clock_s(self):
            return 0.5

    pub = _FakePublisher()
    svc = Svc()
    tap = TelemetryTap(pub, svc)
    assert tap.event_log_connected and svc.events.sinks == []   # the log's owner registers the sink
    svc.events.add_sink(tap.event_sink)
    tap.publish(CycleSample())
    assert pub.events == []           # the log, not the tap, reports transitions
    svc.events.sinks[0]({"seq": 1, "t": 0.5, "kind": "transition", "state": "FAULT", "reason": "startup"})
    assert pub.events == [("transition", 0.5, {"log_seq": 1, "state": "FAULT", "reason": "startup"})]
