"""The ``hoist.v1`` protobuf schema: the module protoc generates from ``config/hoist_state.proto``.

``config/hoist_state.proto`` is the schema of record; ``hoist_state_pb2.py`` beside this module is
generated from it by ``tools/gen-proto`` (protoc from grpcio-tools, a development-time tool: at run time
the project needs only the ``protobuf`` runtime) and committed. ``tests/test_telemetry_protoc.py`` fails
when the committed module is stale and checks the wire contract (field names, numbers, types, enum
values). This module names what the rest of the code uses: the message classes, the field table the
codec encodes from, and ``file_descriptor_set()``, which a recorder embeds in MCAP so Foxglove can decode
the messages. Not RT-safe (import time).
"""
from __future__ import annotations

from google.protobuf import descriptor_pb2
from google.protobuf.descriptor import Descriptor, FieldDescriptor

from io_adapters.telemetry import hoist_state_pb2 as _pb

PACKAGE = _pb.DESCRIPTOR.package
FILE_NAME = _pb.DESCRIPTOR.name
STATE_MESSAGE = _pb.State.DESCRIPTOR.full_name

State = _pb.State
Event = _pb.Event
STATE_DESCRIPTOR: Descriptor = State.DESCRIPTOR


def _enum_values(name: str) -> tuple[str, ...]:
    return tuple(v.name for v in _pb.DESCRIPTOR.enum_types_by_name[name].values)


#: value names in number order (controller/safety/interlock.py STATE_NAMES / REASON_NAMES, checked by tests)
INTERLOCK_STATE_VALUES = _enum_values("InterlockState")
INTERLOCK_REASON_VALUES = _enum_values("InterlockReason")

_SCALAR_NAMES = {FieldDescriptor.TYPE_DOUBLE: "double", FieldDescriptor.TYPE_UINT64: "uint64",
                 FieldDescriptor.TYPE_UINT32: "uint32", FieldDescriptor.TYPE_INT64: "int64",
                 FieldDescriptor.TYPE_STRING: "string"}


def _type_name(f: FieldDescriptor) -> str:
    """The field's type as the .proto spells it (scalar, enum name or map<K, V>)."""
    if f.type == FieldDescriptor.TYPE_ENUM:
        return f.enum_type.name
    if f.message_type is not None and f.message_type.GetOptions().map_entry:
        k, v = (_type_name(f.message_type.fields_by_name[n]) for n in ("key", "value"))
        return f"map<{k}, {v}>"
    return _SCALAR_NAMES[f.type]


def _field_specs(msg: Descriptor) -> tuple[tuple[str, int, str], ...]:
    return tuple((f.name, f.number, _type_name(f)) for f in sorted(msg.fields, key=lambda f: f.number))


#: (name, number, proto type name) in field-number order: what the codec encodes and decodes.
STATE_FIELD_SPECS: tuple[tuple[str, int, str], ...] = _field_specs(STATE_DESCRIPTOR)
EVENT_FIELD_SPECS: tuple[tuple[str, int, str], ...] = _field_specs(Event.DESCRIPTOR)


def file_descriptor_set() -> bytes:
    """Serialized ``FileDescriptorSet`` of hoist_state.proto (the MCAP/Foxglove ``protobuf`` schema data).
    Self-contained: the file imports nothing. Not RT-safe."""
    fds = descriptor_pb2.FileDescriptorSet()
    fds.file.append(descriptor_pb2.FileDescriptorProto.FromString(_pb.DESCRIPTOR.serialized_pb))
    return fds.SerializeToString()
