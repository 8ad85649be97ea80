"""Hand-built oracle of the ``hoist.v1`` telemetry schema: the messages declared field by field with
descriptor_pb2 in a private pool, exactly as the telemetry code built them before it imported the
protoc-generated module.

It is the frozen wire contract: field names, numbers and types and the enum values may never change,
so the generated descriptor must match it and a record must encode to the same bytes with both.
"""
from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "hoist.v1"
FILE_NAME = "hoist_state.proto"

INTERLOCK_STATE_VALUES = ("INTERLOCK_OK", "INTERLOCK_WARN", "INTERLOCK_TRIP", "INTERLOCK_FAULT", "INTERLOCK_STARTUP")
INTERLOCK_REASON_VALUES = ("REASON_NONE", "REASON_MARGIN_LOW", "REASON_ETA_LIMIT", "REASON_INPUT_STALE",
                           "REASON_INPUT_INVALID", "REASON_INTERNAL", "REASON_STARTUP", "REASON_ETA_PREDICTED",
                           "REASON_SLACK_ROPE", "REASON_TIGHT_ROPE", "REASON_LOAD_IMPLAUSIBLE",
                           "REASON_INPUT_STUCK", "REASON_INPUT_RANGE", "REASON_INPUT_NAN", "REASON_E2E_CRC",
                           "REASON_E2E_COUNTER", "REASON_SENSOR_STATUS", "REASON_DRIVER_FAULT",
                           "REASON_DRIVER_TRACKING", "REASON_BUS_ERROR", "REASON_OVERRUN_BURST",
                           "REASON_OBSERVER_NIS", "REASON_CONFIG_INTEGRITY", "REASON_SHUTDOWN",
                           "REASON_ENCODER_SPEED", "REASON_ENCODER_POSITION", "REASON_MARGIN_PREDICTED",
                           "REASON_EVENT_LOG", "REASON_RTR_STORM", "REASON_INPUT_REPLAY")
#: values whose number is not their position (reason codes are allocated in blocks)
ENUM_NUMBERS = {"REASON_EVENT_LOG": 30, "REASON_RTR_STORM": 31, "REASON_INPUT_REPLAY": 32}

_T = descriptor_pb2.FieldDescriptorProto
STATE_FIELD_SPECS: tuple[tuple[str, int, str], ...] = (
    ("seq", 1, "uint64"), ("t", 2, "double"), ("l", 3, "double"), ("T1", 4, "double"), ("T2", 5, "double"),
    ("eta", 6, "double"), ("eta_tilde", 7, "double"), ("margin", 8, "double"), ("Fd_nom", 9, "double"),
    ("Fd_projected", 10, "double"), ("Dmin", 11, "double"), ("Dmax", 12, "double"), ("F1_star", 13, "double"),
    ("F2_star", 14, "double"), ("I1_cmd", 15, "double"), ("I2_cmd", 16, "double"), ("I1_meas", 17, "double"),
    ("I2_meas", 18, "double"), ("interlock_state", 19, "InterlockState"), ("step_us", 20, "uint32"),
    ("interlock_reason", 21, "InterlockReason"), ("wake_latency_us", 22, "int64"), ("cycle", 23, "uint64"),
    ("overruns", 24, "uint64"), ("dropped", 25, "uint64"), ("eta_max", 26, "double"),
)
EVENT_FIELD_SPECS = (("seq", 1, "uint64"), ("t", 2, "double"), ("kind", 3, "string"),
                     ("fields", 4, "map<string, string>"))

_SCALARS = {"double": _T.TYPE_DOUBLE, "uint64": _T.TYPE_UINT64, "uint32": _T.TYPE_UINT32, "int64": _T.TYPE_INT64,
            "string": _T.TYPE_STRING}
_ENUMS = {"InterlockState": INTERLOCK_STATE_VALUES, "InterlockReason": INTERLOCK_REASON_VALUES}


def file_proto() -> descriptor_pb2.FileDescriptorProto:
    """hoist_state.proto as a FileDescriptorProto built by hand (json_name set to the field name)."""
    fp = descriptor_pb2.FileDescriptorProto(name=FILE_NAME, package=PACKAGE, syntax="proto3")
    for ename, values in _ENUMS.items():
        e = fp.enum_type.add(name=ename)
        for i, v in enumerate(values):
            e.value.add(name=v, number=ENUM_NUMBERS.get(v, i))
    st = fp.message_type.add(name="State")
    for name, num, typ in STATE_FIELD_SPECS:
        f = st.field.add(name=name, number=num, label=_T.LABEL_OPTIONAL, json_name=name)
        if typ in _ENUMS:
            f.type = _T.TYPE_ENUM
            f.type_name = f".{PACKAGE}.{typ}"
        else:
            f.type = _SCALARS[typ]
    ev = fp.message_type.add(name="Event")
    for name, num, typ in EVENT_FIELD_SPECS[:3]:
        ev.field.add(name=name, number=num, label=_T.LABEL_OPTIONAL, type=_SCALARS[typ], json_name=name)
    entry = ev.nested_type.add(name="FieldsEntry")
    entry.options.map_entry = True
    entry.field.add(name="key", number=1, label=_T.LABEL_OPTIONAL, type=_T.TYPE_STRING, json_name="key")
    entry.field.add(name="value", number=2, label=_T.LABEL_OPTIONAL, type=_T.TYPE_STRING, json_name="value")
    ev.field.add(name="fields", number=4, label=_T.LABEL_REPEATED, type=_T.TYPE_MESSAGE,
                 type_name=f".{PACKAGE}.Event.FieldsEntry", json_name="fields")
    return fp


def message_classes():
    """(State, Event) classes of the hand-built descriptor, in a pool of their own."""
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file_proto())
    return tuple(message_factory.GetMessageClass(pool.FindMessageTypeByName(f"{PACKAGE}.{n}"))
                 for n in ("State", "Event"))
