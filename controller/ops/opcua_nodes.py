"""Address space of the read-only OPC UA server (``hoistctl opcua``): the variable table and the code
that creates it. The layout is documented in docs/opcua.md; this table is its source of record.

Every variable is read-only (AccessLevel = UserAccessLevel = CurrentRead, WriteMask 0). Analog values
are ``AnalogItemType`` variables with an ``EngineeringUnits`` property (UNECE code, OPC UA Part 8
EUInformation) and, where the configuration bounds normal operation, an ``EURange``. Not RT-safe (tool).
"""
from __future__ import annotations

from dataclasses import dataclass

from asyncua import Server, ua

NAMESPACE_URI = "urn:hoistctl:hoist:opcua:v1"
ROOT_NAME = "Hoist"
UNECE_NAMESPACE = "http://www.opcfoundation.org/UA/units/un/cefact"

#: UNECE Recommendation 20 common code -> (display name, description)
UNITS = {
    "C62": ("1", "one (dimensionless)"),
    "NEW": ("N", "newton"),
    "AMP": ("A", "ampere"),
    "MTR": ("m", "metre"),
    "SEC": ("s", "second"),
    "B98": ("us", "microsecond"),
    "HTZ": ("Hz", "hertz"),
}

# OPC UA data types of the table
DOUBLE, UINT64, INT64, INT32, STRING, BOOL = "Double", "UInt64", "Int64", "Int32", "String", "Boolean"
_VARIANT = {DOUBLE: ua.VariantType.Double, UINT64: ua.VariantType.UInt64, INT64: ua.VariantType.Int64,
            INT32: ua.VariantType.Int32, STRING: ua.VariantType.String, BOOL: ua.VariantType.Boolean}
_INITIAL = {DOUBLE: float("nan"), UINT64: 0, INT64: 0, INT32: 0, STRING: "", BOOL: False}


@dataclass(frozen=True)
class Var:
    """One variable: ``path`` "Group/Name" under Objects/Hoist, ``source`` where its value comes from
    ("state:<field>" of hoist.v1.State, "status:<a.b.c>" of the status document, "bridge:<name>" computed
    by the server, "event:<name>" of the last event), OPC UA type, UNECE unit (None: not an analog
    quantity), EURange key (a name in ``eu_ranges``) and a description."""

    path: str
    source: str
    dtype: str
    unit: str | None
    range_key: str | None
    doc: str

    @property
    def node_id(self) -> str:
        """String node id (in the hoist namespace)."""
        return f"{ROOT_NAME}/{self.path}"

    @property
    def variant(self) -> ua.VariantType:
        """asyncua VariantType of ``dtype``."""
        return _VARIANT[self.dtype]

    @property
    def initial(self):
        """Value before the first update (NaN, 0, "" or False)."""
        return _INITIAL[self.dtype]


def _v(path, source, dtype, unit=None, range_key=None, doc=""):
    return Var(path, source, dtype, unit, range_key, doc)


VARIABLES: tuple[Var, ...] = (
    # -- tension balance (docs/method.md §1: eta = (T1 - T2) / (T1 + T2)) --
    _v("Tension/Eta", "state:eta", DOUBLE, "C62", "eta", "tension difference ratio eta = (T1-T2)/(T1+T2)"),
    _v("Tension/EtaTilde", "state:eta_tilde", DOUBLE, "C62", "eta", "eta - eta_s (deviation from the static ratio)"),
    _v("Tension/Margin", "state:margin", DOUBLE, "C62", "margin", "eta_max - |eta|"),
    _v("Tension/EtaMax", "state:eta_max", DOUBLE, "C62", None, "configured limit of |eta|"),
    _v("Tension/T1", "state:T1", DOUBLE, "NEW", "tension", "rope 1 tension"),
    _v("Tension/T2", "state:T2", DOUBLE, "NEW", "tension", "rope 2 tension"),
    _v("Tension/RopeLength", "state:l", DOUBLE, "MTR", "length", "hoisting rope length l"),
    # -- forces of the control law and the attainable interval --
    _v("Force/FdNominal", "state:Fd_nom", DOUBLE, "NEW", None, "differential force demand of the law (nominal)"),
    _v("Force/FdProjected", "state:Fd_projected", DOUBLE, "NEW", None, "demand projected into [Dmin, Dmax]"),
    _v("Force/Dmin", "state:Dmin", DOUBLE, "NEW", None, "lower end of the attainable differential force"),
    _v("Force/Dmax", "state:Dmax", DOUBLE, "NEW", None, "upper end of the attainable differential force"),
    _v("Force/F1Star", "state:F1_star", DOUBLE, "NEW", None, "allocated damper force, rope 1"),
    _v("Force/F2Star", "state:F2_star", DOUBLE, "NEW", None, "allocated damper force, rope 2"),
    # -- damper driver currents --
    _v("Current/I1Command", "state:I1_cmd", DOUBLE, "AMP", "current", "commanded current, damper 1"),
    _v("Current/I2Command", "state:I2_cmd", DOUBLE, "AMP", "current", "commanded current, damper 2"),
    _v("Current/I1Measured", "state:I1_meas", DOUBLE, "AMP", "current", "measured current, damper 1"),
    _v("Current/I2Measured", "state:I2_meas", DOUBLE, "AMP", "current", "measured current, damper 2"),
    # -- safety interlock (docs/interlocks.md) --
    _v("Interlock/State", "state:interlock_state_name", STRING, doc="OK, WARN, TRIP, FAULT or STARTUP"),
    _v("Interlock/StateCode", "state:interlock_state", INT32, doc="0 OK, 1 WARN, 2 TRIP, 3 FAULT, 4 STARTUP"),
    _v("Interlock/Reason", "state:interlock_reason_name", STRING, doc="reason name (controller/safety/interlock.py)"),
    _v("Interlock/ReasonCode", "state:interlock_reason", INT32, doc="reason code (docs/interlocks.md)"),
    _v("Interlock/Transitions", "status:app.interlock.transitions", UINT64, "C62", doc="interlock transitions"),
    _v("Interlock/LastEventKind", "event:kind", STRING, doc="kind of the last telemetry event"),
    _v("Interlock/LastEvent", "event:json", STRING, doc="the last telemetry event, JSON as received"),
    _v("Interlock/EventsReceived", "bridge:events_received", UINT64, "C62", doc="events received by this server"),
    # -- control loop --
    _v("Loop/Time", "state:t", DOUBLE, "SEC", None, "service time t of the sample"),
    _v("Loop/Cycle", "state:cycle", UINT64, "C62", doc="loop cycle of the sample"),
    _v("Loop/StepUs", "state:step_us", DOUBLE, "B98", None, "read..write time of the cycle"),
    _v("Loop/WakeLatencyUs", "state:wake_latency_us", DOUBLE, "B98", None, "wake-up latency of the cycle"),
    _v("Loop/Overruns", "state:overruns", UINT64, "C62", doc="cycles over their period"),
    _v("Loop/RateHz", "status:app.loop.rate_hz", DOUBLE, "HTZ", None, "configured loop rate"),
    _v("Loop/SkippedPeriods", "status:app.loop.skipped_periods", UINT64, "C62", doc="periods skipped"),
    _v("Loop/LateWakeups", "status:app.loop.late_wakeups", UINT64, "C62", doc="late wake-ups"),
    _v("Loop/StepP50Us", "status:app.loop.step.p50_us", DOUBLE, "B98", None, "step time median"),
    _v("Loop/StepP99Us", "status:app.loop.step.p99_us", DOUBLE, "B98", None, "step time 99th percentile"),
    _v("Loop/StepMaxUs", "status:app.loop.step.max_us", DOUBLE, "B98", None, "step time maximum"),
    _v("Loop/WakeLatencyP99Us", "status:app.loop.wake_latency.p99_us", DOUBLE, "B98", None,
       "wake latency 99th percentile"),
    _v("Loop/WakeLatencyMaxUs", "status:app.loop.wake_latency.max_us", DOUBLE, "B98", None, "wake latency maximum"),
    # -- health counters and telemetry losses --
    _v("Health/LoopFaults", "status:app.faults.loop_faults", UINT64, "C62", doc="loop faults"),
    _v("Health/PhaseErrors", "status:app.faults.phase_errors", UINT64, "C62", doc="exceptions in loop phases"),
    _v("Health/FailsafeErrors", "status:app.faults.failsafe_errors", UINT64, "C62", doc="fail-safe errors"),
    _v("Health/PublishErrors", "status:app.faults.publish_errors", UINT64, "C62", doc="publish hook errors"),
    _v("Health/ServiceFailsafeCalls", "status:app.faults.service_failsafe_calls", UINT64, "C62",
       doc="service fail-safe calls"),
    _v("Health/LastError", "status:app.faults.last_error", STRING, doc="last loop error text"),
    _v("Health/TelemetryDroppedByLoop", "state:dropped", UINT64, "C62", doc="samples the loop dropped (queue full)"),
    _v("Health/TelemetryDroppedSlot", "status:counters.dropped_slot", UINT64, "C62",
       doc="samples the publisher dropped"),
    _v("Health/TelemetryPutErrors", "status:counters.put_errors", UINT64, "C62", doc="publisher put errors"),
    _v("Health/EventsDropped", "status:counters.dropped_events", UINT64, "C62", doc="events the publisher dropped"),
    _v("Health/SamplesReceived", "bridge:received", UINT64, "C62", doc="state samples received by this server"),
    _v("Health/SamplesLost", "bridge:lost", UINT64, "C62", doc="state samples lost on the way (seq gaps)"),
    _v("Health/BadPayloads", "bridge:bad_payloads", UINT64, "C62", doc="undecodable payloads received"),
    # -- the service as seen by this server --
    _v("Service/Alive", "bridge:alive", BOOL, doc="the service's liveliness token is present"),
    _v("Service/SampleAgeS", "bridge:age_s", DOUBLE, "SEC", None,
       "time since the last state sample (+inf before the first)"),
    _v("Service/Seq", "state:seq", UINT64, "C62", doc="seq of the sample the values come from"),
    _v("Service/Restarts", "bridge:restarts", UINT64, "C62", doc="service restarts seen (seq went backwards)"),
    _v("Service/Lifecycle", "status:app.lifecycle", STRING, doc="UNCONFIGURED/INACTIVE/ACTIVE/FAULT..."),
    _v("Service/ConfigHash", "status:app.config_hash", STRING, doc="hash of the running configuration"),
    _v("Service/UptimeS", "status:app.uptime_s", DOUBLE, "SEC", None, "service uptime at the last status query"),
    _v("Service/Strategy", "status:app.strategy", STRING, doc="control strategy"),
)


def eu_ranges(cfg) -> dict[str, tuple[float, float]]:
    """EURange of the quantities whose normal operating range the configuration bounds (docs/opcua.md).
    Not RT-safe."""
    eta_max = float(cfg["safety"]["eta_max"])
    ilk = cfg["interlock"]
    l0, lift = float(cfg["rope"]["l0"]), float(cfg["profile"]["lift"])
    return {"eta": (-eta_max, eta_max), "margin": (0.0, eta_max),
            "tension": (float(ilk["slack_rope"]), float(ilk["tight_rope"])),
            "current": (0.0, float(cfg["actuator"]["Imax"])), "length": (l0 - lift, l0)}


def unit_id(code: str) -> int:
    """OPC UA UnitId of a UNECE common code: its ASCII bytes as a big-endian integer. Not RT-safe."""
    out = 0
    for ch in code:
        out = (out << 8) | ord(ch)
    return out


def eu_information(code: str) -> ua.EUInformation:
    """EUInformation of a UNECE code of ``UNITS``. Not RT-safe."""
    name, desc = UNITS[code]
    return ua.EUInformation(NamespaceUri=UNECE_NAMESPACE, UnitId=unit_id(code), DisplayName=ua.LocalizedText(name),
                            Description=ua.LocalizedText(desc))


def _read_only_attrs(name: str, doc: str, variant: ua.Variant, datatype: ua.NodeId) -> ua.VariableAttributes:
    attrs = ua.VariableAttributes()
    attrs.DisplayName = ua.LocalizedText(name)
    attrs.Description = ua.LocalizedText(doc or name)
    attrs.DataType = datatype
    attrs.Value = variant
    attrs.ValueRank = ua.ValueRank.Scalar
    attrs.WriteMask = 0
    attrs.UserWriteMask = 0
    attrs.Historizing = False
    attrs.AccessLevel = ua.AccessLevel.CurrentRead.mask
    attrs.UserAccessLevel = ua.AccessLevel.CurrentRead.mask
    return attrs


async def _add_variable(server: Server, parent: ua.NodeId, nodeid: ua.NodeId, name: str, doc: str,
                        variant: ua.Variant, typedef: int, ref: int = ua.ObjectIds.HasComponent,
                        datatype: int | None = None) -> ua.NodeId:
    item = ua.AddNodesItem()
    item.RequestedNewNodeId = nodeid
    item.BrowseName = ua.QualifiedName(name, nodeid.NamespaceIndex)
    item.NodeClass = ua.NodeClass.Variable
    item.ParentNodeId = parent
    item.ReferenceTypeId = ua.NodeId(ref)
    item.TypeDefinition = ua.NodeId(typedef)
    dt = datatype if datatype is not None else getattr(ua.ObjectIds, variant.VariantType.name)
    item.NodeAttributes = _read_only_attrs(name, doc, variant, ua.NodeId(dt))
    res = await server.iserver.isession.add_nodes([item])
    res[0].StatusCode.check()
    return res[0].AddedNodeId


async def build_address_space(server: Server, cfg, site: str, unit: str) -> dict[str, ua.NodeId]:
    """Create Objects/Hoist with one object per group and every variable of ``VARIABLES``; returns
    node id per variable path. Not RT-safe."""
    ns = await server.register_namespace(NAMESPACE_URI)
    ranges = eu_ranges(cfg)
    root = await server.nodes.objects.add_object(ua.NodeId(ROOT_NAME, ns), ua.QualifiedName(ROOT_NAME, ns))
    for pname, val in (("Site", site), ("Unit", unit)):
        await _add_variable(server, root.nodeid, ua.NodeId(f"{ROOT_NAME}/{pname}", ns), pname, f"hoist {pname.lower()}",
                            ua.Variant(val, ua.VariantType.String), ua.ObjectIds.PropertyType, ua.ObjectIds.HasProperty)
    groups: dict[str, ua.NodeId] = {}
    ids: dict[str, ua.NodeId] = {}
    for var in VARIABLES:
        group, name = var.path.split("/")
        if group not in groups:
            obj = await root.add_object(ua.NodeId(f"{ROOT_NAME}/{group}", ns), ua.QualifiedName(group, ns))
            groups[group] = obj.nodeid
        typedef = ua.ObjectIds.AnalogItemType if var.unit and var.dtype == DOUBLE else ua.ObjectIds.BaseDataVariableType
        nid = await _add_variable(server, groups[group], ua.NodeId(var.node_id, ns), name, var.doc,
                                  ua.Variant(var.initial, var.variant), typedef)
        if var.unit:
            await _add_variable(server, nid, ua.NodeId(f"{var.node_id}/EngineeringUnits", ns), "EngineeringUnits",
                                "engineering units (UNECE)", ua.Variant(eu_information(var.unit)),
                                ua.ObjectIds.PropertyType, ua.ObjectIds.HasProperty, ua.ObjectIds.EUInformation)
        if var.range_key:
            lo, hi = ranges[var.range_key]
            await _add_variable(server, nid, ua.NodeId(f"{var.node_id}/EURange", ns), "EURange",
                                "normal operating range", ua.Variant(ua.Range(Low=lo, High=hi)),
                                ua.ObjectIds.PropertyType, ua.ObjectIds.HasProperty, ua.ObjectIds.Range)
        ids[var.path] = nid
    return ids
