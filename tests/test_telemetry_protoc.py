"""The telemetry schema module is what protoc generates from config/hoist_state.proto (regenerated here
and compared with the committed file), and it keeps the wire contract of the hand-built descriptor it
replaced: same field names, numbers, types and enum values, same bytes for the same record."""
from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from io_adapters.telemetry import STATE_FIELDS, decode_state, encode_state
from io_adapters.telemetry import schema
from tests.oracles import hand_built_state_schema as oracle

ROOT = Path(__file__).resolve().parent.parent
COMMITTED = ROOT / "io_adapters" / "telemetry" / "hoist_state_pb2.py"
VERSION_TAG = "# Protobuf Python Version:"


def _version_line(text: str) -> str:
    return next((ln for ln in text.splitlines() if ln.startswith(VERSION_TAG)), "(no version line)")


def test_the_committed_generated_module_is_what_tools_gen_proto_produces_from_the_proto(tmp_path):
    pytest.importorskip("grpc_tools", reason="grpcio-tools (the test extra) provides protoc")
    run = subprocess.run([sys.executable, str(ROOT / "tools" / "gen-proto"), "--out", str(tmp_path)],
                         capture_output=True, text=True, check=False)
    assert run.returncode == 0, run.stderr
    fresh, committed = (tmp_path / COMMITTED.name).read_text(), COMMITTED.read_text()
    assert _version_line(fresh) == _version_line(committed), (
        "the installed grpcio-tools bundles another protoc than the one that generated the committed "
        "module: install the grpcio-tools version the test extra pins, then run tools/gen-proto")
    assert fresh == committed, "io_adapters/telemetry/hoist_state_pb2.py is stale: run tools/gen-proto"


def _without_json_names(fp: descriptor_pb2.FileDescriptorProto) -> descriptor_pb2.FileDescriptorProto:
    fp = descriptor_pb2.FileDescriptorProto.FromString(fp.SerializeToString())
    for msg in fp.message_type:
        for f in [*msg.field, *(f for nested in msg.nested_type for f in nested.field)]:
            f.ClearField("json_name")
    return fp


def _json_names(fp: descriptor_pb2.FileDescriptorProto) -> dict[str, str]:
    """Effective JSON name of every field: the declared one, else protoc's default (underscores removed,
    the next letter upper-cased)."""
    def default(name: str) -> str:
        head, *rest = name.split("_")
        return head + "".join(p[:1].upper() + p[1:] for p in rest)
    return {f"{m.name}.{f.name}": (f.json_name or default(f.name)) for m in fp.message_type for f in m.field}


def test_the_generated_descriptor_declares_exactly_the_hand_built_contract():
    generated = descriptor_pb2.FileDescriptorSet.FromString(schema.file_descriptor_set())
    assert len(generated.file) == 1 and not generated.file[0].dependency
    assert _without_json_names(generated.file[0]) == _without_json_names(oracle.file_proto())
    # JSON views (Foxglove, protobuf JSON) show every field under its own name, as the hand-built one did
    assert _json_names(generated.file[0]) == _json_names(oracle.file_proto())
    assert schema.STATE_FIELD_SPECS == oracle.STATE_FIELD_SPECS
    assert schema.EVENT_FIELD_SPECS == oracle.EVENT_FIELD_SPECS
    assert schema.INTERLOCK_STATE_VALUES == oracle.INTERLOCK_STATE_VALUES
    assert schema.INTERLOCK_REASON_VALUES == oracle.INTERLOCK_REASON_VALUES
    assert (schema.STATE_MESSAGE, schema.FILE_NAME, schema.PACKAGE) == ("hoist.v1.State", "hoist_state.proto",
                                                                        "hoist.v1")


def _record_with_every_field_set() -> list:
    """Non-default values everywhere (proto3 omits defaults), including extremes of the integer types."""
    values = {"seq": 2**64 - 1, "interlock_state": 2, "step_us": 2**32 - 1, "interlock_reason": 23,
              "wake_latency_us": -(2**63), "cycle": 123_456_789, "overruns": 7, "dropped": 1}
    rec = []
    for i, (name, _, typ) in enumerate(oracle.STATE_FIELD_SPECS):
        rec.append(values[name] if name in values else (-1.0) ** i * math.pi * (i + 1) * 10.0 ** (i - 13))
    return rec


def test_a_record_encodes_to_the_same_bytes_with_the_generated_and_the_hand_built_schema():
    OldState, _ = oracle.message_classes()
    rec = _record_with_every_field_set()
    old = OldState(**dict(zip(STATE_FIELDS, rec)))
    new = encode_state(rec)
    assert new == old.SerializeToString(deterministic=True)
    assert len(OldState.FromString(new).ListFields()) == len(STATE_FIELDS)
    assert list(decode_state(new).values())[:len(STATE_FIELDS)] == rec


def test_an_event_encodes_to_the_same_bytes_with_the_generated_and_the_hand_built_schema():
    _, OldEvent = oracle.message_classes()
    fields = {"to": "TRIP", "reason": "margin_low"}
    old = OldEvent(seq=9, t=2.5, kind="interlock", fields=fields).SerializeToString(deterministic=True)
    assert schema.Event(seq=9, t=2.5, kind="interlock", fields=fields).SerializeToString(deterministic=True) == old


def test_a_decoder_built_only_from_the_embedded_descriptor_set_reads_a_published_record():
    """What Foxglove and the MCAP reader do: no generated code, just the schema data."""
    pool = descriptor_pool.DescriptorPool()
    for fp in descriptor_pb2.FileDescriptorSet.FromString(schema.file_descriptor_set()).file:
        pool.Add(fp)
    Decoded = message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.STATE_MESSAGE))
    rec = _record_with_every_field_set()
    msg = Decoded.FromString(encode_state(rec))
    assert [getattr(msg, n) for n in STATE_FIELDS] == rec
