"""The service's CAN adapters: ``SensorAdapter`` (drains load cells, displacements, encoder/PLC state and
driver status into a ``SignalTable`` and decodes their health once into an ``InputStatus``),
``DriverAdapter`` (the two current-setpoint frames) and ``PlcAdapter`` (interlock/status and heartbeat).
Lifecycle, timing and RT notes: io_adapters/can/adapter_base.py.
"""
from __future__ import annotations

import math

from io_adapters.can.adapter_base import (_ACTIVE, PLC_FRAMES, SENSOR_FRAMES, SETPOINT_FRAMES, R_DEGRADED,
                                          R_NOT_ACTIVE, R_OK, Result, RxAdapter, TxAdapter, _now)
from io_adapters.can.bus import CanBus
from io_adapters.can.codec import FrameCodec
from io_adapters.can.rx_kernel import FILL_ALL as _FILL_ALL
from io_adapters.can.rx_kernel import drain_fill_kernel, fill_kernel
from io_adapters.can.tx_batch import TxBatch
from io_adapters.can.status import DRIVER_STATUS_SIGNALS, REJECT_CLASSES, SENSOR_STATUS_SIGNALS, STATUS, InputStatus
from io_adapters.states import (AdapterState, AdvisoryDecision, AdvisoryReason, BusState, HoistingPhase, InterlockState,
                                Reason, ServiceState)

__all__ = ["SensorAdapter", "DriverAdapter", "PlcAdapter", "MEASUREMENT", "SERVICE_STATES"]

#: attribute of the service's Measurement -> table key (SensorAdapter.fill)
MEASUREMENT = (("T1", "LC1_Tension.Tension"), ("T2", "LC2_Tension.Tension"),
               ("xm1", "SUSP1_Displacement.Displacement"), ("xm2", "SUSP2_Displacement.Displacement"),
               ("I1", "MRD1_Status.Current"), ("I2", "MRD2_Status.Current"),
               ("s", "HOIST_Encoder.Position"), ("sdot", "HOIST_Encoder.Velocity"), ("phase", "HOIST_Encoder.Phase"),
               ("down", "HOIST_Trip.Direction"), ("payload_declared", "HOIST_Trip.PayloadDeclared"),
               ("payload_kg", "HOIST_Trip.Payload"), ("lift", "HOIST_Trip.Lift"), ("v_max", "HOIST_Trip.VMax"),
               ("a_h", "HOIST_Trip.AccelH"))
#: CTRL_Heartbeat.ServiceState names, by code
SERVICE_STATES = tuple(s.name for s in ServiceState)
#: the hoisting phase by its code: a tuple index per period instead of an enum call
_PHASES = tuple(HoistingPhase)
# code -> member lookups (a dict get per frame; calling the enum costs ~50 times more)
_INTERLOCK_STATES = {int(s): s for s in InterlockState}
_REASONS = {int(r): r for r in Reason}
_SERVICE_STATES = {int(s): s for s in ServiceState}
_PASSIVE, _BUS_OFF = BusState.ERROR_PASSIVE, BusState.BUS_OFF
_ACTIVE_ADAPTER = AdapterState.ACTIVE
_STALE, _BUS, _SENSOR, _DRIVER = (int(f) for f in (InputStatus.STALE, InputStatus.BUS, InputStatus.SENSOR_STATUS,
                                                   InputStatus.DRIVER_FAULT))


def _measurement_store(meas, every: bool = False):
    """``store(m, val)``: the attributes of MEASUREMENT copied from the table's values ``val`` (a list
    by signal index) into ``m``, a value never received (NaN) leaving its attribute as it was; the phase
    as its HoistingPhase (the codec admits listed phases only). ``every``: for a table where every one of
    them holds a value (no NaN test; the fill kernel's FILL_ALL). Generated once from MEASUREMENT as
    straight-line code (15 attribute stores instead of a loop of ``setattr`` calls). Not RT-safe to
    build; ``store`` is RT-safe."""
    lines = ["def store(m, val):"]
    for attr, idx, is_phase in meas:
        if every:
            lines.append(f"    m.{attr} = {f'_PHASES[int(val[{idx}])]' if is_phase else f'val[{idx}]'}")
            continue
        lines.append(f"    v = val[{idx}]")
        lines.append(f"    if v == v: m.{attr} = {'_PHASES[int(v)]' if is_phase else 'v'}")
    env = {"_PHASES": _PHASES}
    exec(compile("\n".join(lines) + "\n", "<measurement store>", "exec"), env)
    return env["store"]


class SensorAdapter(RxAdapter):
    """Controller side: load cells, suspension displacements, encoder/PLC state, driver status.

    ``new_rejects``: frames rejected since the previous fill, per class of REJECT_CLASSES (the counts behind
    the E2E_CRC / E2E_COUNTER / RANGE / INVALID flags; the service counts them over its E2E window)."""

    rx_frames = SENSOR_FRAMES

    def _fill_spec(self, t) -> tuple[tuple, tuple, tuple]:
        # T1, T2, xm1, xm2, I1, I2 (the first six of MEASUREMENT): a new receive count of its frame is a new
        # sample, and one received more than two frame cycles after the previous sample came after a gap;
        # the device status bits under their masks (the fill kernel, io_adapters/can/rx_kernel.py)
        frames = self.codec.frames
        fresh = tuple((1 << b, t.frame_index(key), 2.0 * frames[key.split(".")[0]].cycle_s + 1e-9)
                      for b, (_, key) in enumerate(MEASUREMENT[:6]))
        status = tuple((t.index(k), mask, _SENSOR) for k, mask in SENSOR_STATUS_SIGNALS)
        status += tuple((t.index(k), mask, _DRIVER) for k, mask in DRIVER_STATUS_SIGNALS)
        for k, _ in SENSOR_STATUS_SIGNALS + DRIVER_STATUS_SIGNALS:
            f, sig = k.split(".")
            n = next(s.length for s in frames[f].message.signals if s.name == sig)
            if n > 53:   # the kernel's int64 of the value is Python's int() below 2**53
                raise ValueError(f"status signal {k}: {n} bits, at most 53 allowed")
        return fresh, status, tuple(t.index(key) for _, key in MEASUREMENT)

    def _on_configure(self) -> None:
        super()._on_configure()
        t = self.table
        self._meas = tuple((attr, t.index(key), attr == "phase") for attr, key in MEASUREMENT)
        self._store = _measurement_store(self._meas)
        self._store_all = _measurement_store(self._meas, every=True)
        self._fill = (self.arena.I, self.arena.F, t.value)
        self._reject_classes = tuple((int(flag), reasons) for flag, reasons in REJECT_CLASSES)
        self._class_seen = [self._class_total(reasons) for _, reasons in REJECT_CLASSES]
        self.new_rejects = [0] * len(REJECT_CLASSES)
        #: new_rejects holds the counts of this fill (False: all zero; the receiver need not look at them)
        self.counts_set = False
        self._rej_seen = self.codec.rejected
        self._rxe_seen = self.bus.rx_errors

    def _class_total(self, reasons) -> int:
        rejects = self.codec.rejects
        n = 0
        for r in reasons:
            n += rejects[r]
        return n

    def fill(self, m, now: float | None = None) -> InputStatus:
        """Copy the latest values into the attributes of ``m`` (T1, T2 [N], xm1, xm2 [m], I1, I2 [A],
        s [m], sdot [m/s], phase [HoistingPhase], the PLC's trip plan: down (0 up / 1 down), payload_declared
        (0/1), payload_kg [kg], lift [m], v_max [m/s], a_h [m/s^2]; see MEASUREMENT; a signal never received leaves its
        attribute as it was; ``fresh``: the bits of T1, T2, xm1, xm2, I1, I2 received since the previous fill,
        ``gap``: those received more than two frame cycles after their previous sample) and return the input health of this period as an ``InputStatus`` (0 =
        healthy): stale signals, bus errors, device status bits and, per class, frames rejected since the
        previous fill (their counts in ``new_rejects``). RT-safe apart from float boxing (one list of the
        table's values)."""
        now = _now(now)
        now = now if now.__class__ is float else float(now)
        I, F, _ = self._fill
        return STATUS[self._filled(m, fill_kernel(I, F, now))]

    def read_fill(self, m, now: float | None = None) -> int:
        """``read(now)`` then ``fill(m, now)`` with one compiled call on a healthy bus (the drain, the
        fresh/gap bits, staleness and status bits: rx_kernel.drain_fill_kernel); returns the InputStatus
        as its integer. The same counters, table, Measurement and status as the two calls. RT-safe."""
        now = _now(now)
        now = now if now.__class__ is float else float(now)
        I, F, B = self._run[:3]
        if self.state is not _ACTIVE:
            return self._filled(m, fill_kernel(I, F, now))
        self.reads += 1
        n = self._stage()
        r = drain_fill_kernel(I, F, B, n, now)
        j = r & 0xFFFF
        if j < n:
            self._take(j, n, now)
            r = fill_kernel(I, F, now)
        else:
            self.codec.decoded += n
            r >>= 16
        # the drain's counters as _drained keeps them (its Result is read's, not needed here)
        self.last_drained = n
        self.drained += n
        if n >= self.max_frames:
            self.drain_limit_hits += 1
        return self._filled(m, r)

    def _filled(self, m, r: int) -> int:
        """The fill after its compiled part ``r`` (fill_kernel's result): the Measurement's values, fresh and
        gap bits, and the status flags with the bus's and the rejects' (an int). RT-safe."""
        # one C call to Python floats instead of 15 numpy scalar reads (each boxes an np.float64)
        (self._store_all if r & _FILL_ALL else self._store)(m, self._fill[2].tolist())
        m.fresh = (r >> 16) & 0xFF
        m.gap = (r >> 24) & 0xFF
        flags = r & 0xFF
        bus = self.bus
        bs = bus.bus_state
        if bs == _PASSIVE or bs == _BUS_OFF or bus.rx_errors != self._rxe_seen:
            flags |= _BUS
            self._rxe_seen = bus.rx_errors
        rej = self.codec.rejected
        if rej != self._rej_seen:
            self._rej_seen = rej
            counts = self.new_rejects
            seen = self._class_seen
            for i, (flag, reasons) in enumerate(self._reject_classes):
                tot = self._class_total(reasons)
                counts[i] = tot - seen[i]
                seen[i] = tot
                if counts[i]:
                    flags |= flag
            self.counts_set = True
        elif self.counts_set:
            counts = self.new_rejects
            for i in range(len(counts)):
                counts[i] = 0
            self.counts_set = False
        return flags


class DriverAdapter(TxAdapter):
    """Controller side: MRD1/MRD2 current setpoints, both sent on every write (once per control period).

    ``command(I1, I2, enable1=True, enable2=None)`` stores the setpoints: a non-finite current is
    sent as 0 A with Enable = 0 (fail-passive), others are clipped to [0, i_max] (i_max defaults to the
    DBC maximum, 2 A); both are counted in ``sanitized``."""

    tx_frames = SETPOINT_FRAMES

    def __init__(self, bus: CanBus, codec: FrameCodec, i_max: float | None = None) -> None:
        super().__init__(bus, codec)
        dbc_max = min(s.maximum for f in SETPOINT_FRAMES for s in codec.frames[f].signals if s.name == "Current")
        self.i_max = dbc_max if i_max is None else min(float(i_max), dbc_max)
        self._v = ({"Enable": 0, "Current": 0.0}, {"Enable": 0, "Current": 0.0})
        self.sanitized = 0
        self._batch = None

    def _on_configure(self) -> None:
        super()._on_configure()
        # both set-points in one compiled encode (io_adapters/can/tx_batch.py) when the DBC's layout allows
        # it; the payloads and, on a bus that copies what it sends, the messages are reused
        if all(TxBatch.supports(self.codec, f) for f in SETPOINT_FRAMES):
            b = TxBatch(self.codec, SETPOINT_FRAMES, reuse=self.bus.send_copies)
            self._batch = b
            self._cols = tuple((b.signals[f].index("Enable"), b.signals[f].index("Current")) for f in range(2))

    def command(self, I1: float, I2: float, enable1: bool = True, enable2: bool | None = None) -> None:
        e1 = 1 if enable1 else 0
        e2 = e1 if enable2 is None else (1 if enable2 else 0)
        v1, v2 = self._v
        i_max = self.i_max
        # an exact float in [0, i_max] (every healthy period) is stored as it is; anything else is sanitised
        if I1.__class__ is float and 0.0 <= I1 <= i_max:
            v1["Current"] = I1
            v1["Enable"] = e1
        else:
            self._store(v1, I1, e1)
        if I2.__class__ is float and 0.0 <= I2 <= i_max:
            v2["Current"] = I2
            v2["Enable"] = e2
        else:
            self._store(v2, I2, e2)

    def _store(self, v: dict, c, e: int) -> None:
        """One setpoint: current c [A] sanitised (non-finite -> 0 A disabled, else clipped), enable e. RT-safe."""
        if c.__class__ is not float:      # exact floats (the service's) skip the conversion
            try:
                c = float(c)
            except (TypeError, ValueError):
                c = math.nan
        if not math.isfinite(c):
            c, e = 0.0, 0
            self.sanitized += 1
        elif c < 0.0 or c > self.i_max:
            c = min(max(c, 0.0), self.i_max)
            self.sanitized += 1
        v["Current"] = c
        v["Enable"] = e

    def _write(self, now: float) -> Result:
        b = self._batch
        if b is None:
            ok = self._send("MRD1_Setpoint", self._v[0], now)
            ok = self._send("MRD2_Setpoint", self._v[1], now) and ok
            return R_OK if ok else R_DEGRADED
        v1, v2 = self._v
        val = b.values
        (e1, c1), (e2, c2) = self._cols
        val[0, e1] = v1["Enable"]
        val[0, c1] = v1["Current"]
        val[1, e2] = v2["Enable"]
        val[1, c2] = v2["Current"]
        ok = True
        send = self.bus.send
        for msg in b.encode(now):
            if msg is None or not send(msg):
                self.tx_failed += 1
                ok = False
            else:
                self.sent += 1
        return R_OK if ok else R_DEGRADED

    def stats(self) -> dict:
        d = super().stats()
        d["sanitized"] = self.sanitized
        return d


class PlcAdapter(TxAdapter):
    """Controller side: interlock/status frame (every n-th write, 10 ms by default) and heartbeat
    (100 ms). Both are sent on the first write after activate; the interlock frame also at once when the
    state or reason changes, and right before every heartbeat, which carries the same State and Reason
    (the PLC checks that they agree: docs/can-bus.md "The heartbeat").

    ``permit``: the heartbeat is sent only while True (de-energise-to-trip: the service withdraws it on
    TRIP/FAULT and the PLC trips on its timeout, exactly as when the controller dies). The interlock frame
    keeps going, so the PLC also learns the state and reason. ``heartbeats`` counts heartbeats sent."""

    tx_frames = PLC_FRAMES

    def __init__(self, bus: CanBus, codec: FrameCodec) -> None:
        super().__init__(bus, codec)
        # a controller that has not told its state yet is in STARTUP / startup: the PLC must not run on it
        self._il = {"State": InterlockState.STARTUP, "Reason": Reason.STARTUP, "Eta": 0.0, "Margin": 0.0}
        self._hb = {"ServiceState": ServiceState.UNCONFIGURED, "Overruns": 0, "State": InterlockState.STARTUP,
                    "Reason": Reason.STARTUP}
        self.sanitized = 0
        self.permit = True
        self.heartbeats = 0
        self._sent = [InterlockState.STARTUP, Reason.STARTUP]   # state, reason last sent on CTRL_Interlock
        # no answer yet: unavailable (the PLC of a site that requires one does not start a trip on it)
        self._adv = {"Decision": int(AdvisoryDecision.UNAVAILABLE), "Reason": int(AdvisoryReason.NO_TABLE),
                     "AccelPermitted": 0.0, "PredictedMs": -1.0, "PayloadEstimated": 0.0, "EccEstimated": 0.0}
        self._adv_args = (self._adv["Decision"], self._adv["Reason"], 0.0, -1.0, 0.0, 0.0)   # set_advisory's last
        self._adv_sent = -1   # Decision last sent on CTRL_Advisory (-1: none yet)

    def _on_configure(self) -> None:
        super()._on_configure()
        every = self._every
        self._n_adv, self._n_hb, self._n_il = every["CTRL_Advisory"], every["CTRL_Heartbeat"], every["CTRL_Interlock"]

    @staticmethod
    def _ratio(x: float) -> tuple[float, bool]:
        try:
            x = float(x)
        except (TypeError, ValueError):
            return 0.0, True
        if not math.isfinite(x):
            return 0.0, True
        if x < -1.0 or x > 1.0:
            return min(max(x, -1.0), 1.0), True
        return x, False

    def set_status(self, state: InterlockState, reason: Reason, eta: float, margin: float) -> None:
        """Interlock state and reason (io_adapters/states.py; their meaning: docs/interlocks.md), eta and
        margin [1] (non-finite -> 0, clipped to [-1, 1], counted in ``sanitized``). A state or reason that is
        not a member of its enum is left to the encoder, which refuses the frame and counts it. RT-safe."""
        il = self._il
        il["State"] = _INTERLOCK_STATES.get(state, state)
        il["Reason"] = _REASONS.get(reason, reason)
        # a float inside [-1, 1] (every healthy period) is stored as it is; anything else is sanitised
        if eta.__class__ is float and -1.0 <= eta <= 1.0:
            il["Eta"] = eta
        else:
            il["Eta"], s1 = self._ratio(eta)
            self.sanitized += s1
        if margin.__class__ is float and -1.0 <= margin <= 1.0:
            il["Margin"] = margin
        else:
            il["Margin"], s2 = self._ratio(margin)
            self.sanitized += s2

    def set_service(self, state: ServiceState, overruns: int = 0) -> None:
        """Service lifecycle state (``ServiceState``) and loop overruns (saturating at 65535). RT-safe."""
        self._hb["ServiceState"] = _SERVICE_STATES.get(state, state)
        self._hb["Overruns"] = min(max(int(overruns), 0), 0xFFFF)

    def write_status(self, state: InterlockState, reason: Reason, eta: float, margin: float,
                     service_state: ServiceState, overruns: int, permit: bool, now: float) -> Result:
        """set_status, set_service, ``permit`` and write in one call (the service's every period). RT-safe."""
        self.set_status(state, reason, eta, margin)
        hb = self._hb
        hb["ServiceState"] = _SERVICE_STATES.get(service_state, service_state)
        hb["Overruns"] = overruns if overruns.__class__ is int and 0 <= overruns <= 0xFFFF else min(max(int(overruns), 0), 0xFFFF)
        self.permit = permit
        if self.state is not _ACTIVE_ADAPTER:
            return R_NOT_ACTIVE
        self.writes += 1
        return self._write(now)

    def set_advisory(self, decision: int, reason: int, a_permitted: float, predicted_Ms: float, payload_kg: float,
                     ecc_m: float) -> None:
        """The pre-trip answer (CTRL_Advisory; docs/envelope.md): decision and reason codes
        (AdvisoryDecision, AdvisoryReason), permitted a_h [m/s^2], predicted Ms [1] (NaN -> -1, no
        prediction), measured payload [kg] and eccentricity [m], each clipped to its DBC range when the
        frame is sent (every 100 ms, and at once when the decision changes). RT-safe."""
        self._adv_args = (decision, reason, a_permitted, predicted_Ms, payload_kg, ecc_m)

    def _advisory_values(self) -> dict:
        """The advisory frame's values from the latest set_advisory, clipped to the DBC ranges. RT-safe."""
        decision, reason, a_permitted, predicted_Ms, payload_kg, ecc_m = self._adv_args
        v = self._adv
        v["Decision"], v["Reason"] = int(decision), int(reason)
        v["AccelPermitted"] = min(max(a_permitted, 0.0), 5.0) if a_permitted == a_permitted else 0.0
        v["PredictedMs"] = min(max(predicted_Ms, -1.0), 1.0) if predicted_Ms == predicted_Ms else -1.0
        v["PayloadEstimated"] = min(max(payload_kg, 0.0), 65532.0) if payload_kg == payload_kg else 0.0
        v["EccEstimated"] = min(max(ecc_m, -0.128), 0.127) if ecc_m == ecc_m else 0.0
        return v

    def _write(self, now: float) -> Result:
        k = self._k
        self._k = k + 1
        ok = True
        # cyclic, and at once when the decision changes (the PLC sees the answer within a period)
        if k % self._n_adv == 0 or int(self._adv_args[0]) != self._adv_sent:
            adv = self._advisory_values()
            ok = self._send("CTRL_Advisory", adv, now)
            self._adv_sent = adv["Decision"]
        il = self._il
        beat = self.permit and k % self._n_hb == 0
        # cyclic, at once on a change of state or reason (the PLC learns a TRIP/FAULT within a period), and
        # right before every heartbeat: the PLC compares the heartbeat's State/Reason with this frame's
        if (beat or k % self._n_il == 0 or il["State"] != self._sent[0]
                or il["Reason"] != self._sent[1]):
            ok = self._send("CTRL_Interlock", il, now)
            self._sent[0], self._sent[1] = il["State"], il["Reason"]   # a failed send is retried cyclically
        if beat:
            hbv = self._hb
            hbv["State"], hbv["Reason"] = il["State"], il["Reason"]
            hb = self._send("CTRL_Heartbeat", hbv, now)
            self.heartbeats += hb
            ok = hb and ok
        return R_OK if ok else R_DEGRADED

    def stats(self) -> dict:
        d = super().stats()
        d["sanitized"] = self.sanitized
        d["heartbeats"] = self.heartbeats
        d["permit"] = self.permit
        return d


