"""Hardware-in-the-loop helpers of the CAN-attached plant (`hoistctl plant --schedule/--record`):

* ``FaultSchedule``: faults of the ``FaultInjector`` API switched on and off at given plant times, so one
  run can exercise every fault after the service has armed and check that it recovers in between.
* ``PlantRecord``: what the hoist itself saw during the run -- the true imbalance eta of the plant
  (not the measured one), and the controller's interlock frame as the PLC receives it (state/reason
  changes with the plant time, staleness). This is the record the cross-process tests assert on.

Both are driven once per control period from ``CanPlantNode.run_realtime(on_period=...)``. Not RT-safe
(plant side; small allocations on events only). Does not import controller/.
"""
from __future__ import annotations

import json
import math
from pathlib import Path

from io_adapters.states import InterlockState, Reason

from plant_sim.model import galerkin as gk

__all__ = ["FaultSchedule", "PlantRecord", "ScheduleError", "FAULT_KINDS", "run_lockstep"]

# kind -> (required keys, optional keys with defaults)
FAULT_KINDS = {
    "drop": (("frame",), {}),
    "freeze": (("frame", "signal"), {"value": None}),
    "corrupt_crc": (("frame",), {"xor": 0xFF}),
    "repeat_counter": (("frame",), {}),
    "delay": (("frame", "seconds"), {"jitter_s": 0.0}),
    "error_frame": (("class_bits",), {"data": [0] * 8}),
    "stop_device": (("node",), {}),
}


class ScheduleError(ValueError):
    pass


class FaultSchedule:
    """Entries ``{"t": s, "duration": s, "fault": kind, ...kind's arguments}``; a fault starts at the
    first period with plant time >= t and is cleared at t + duration (``duration`` omitted: until the
    end). ``error_frame`` is an event: one frame at t (``class_bits`` as in linux/can/error.h, ``data`` 8
    bytes). Validated against the node's codec at construction; every error names the entry and field."""

    def __init__(self, entries: list, codec) -> None:
        if not isinstance(entries, list):
            raise ScheduleError(f"fault schedule: expected a JSON list of entries, got {type(entries).__name__}")
        self.codec = codec
        self.entries = []
        nodes = sorted({s for f in codec.frames.values() for s in f.senders})
        for i, e in enumerate(entries):
            where = f"fault schedule entry {i}"
            if not isinstance(e, dict):
                raise ScheduleError(f"{where}: expected an object, got {e!r}")
            kind = e.get("fault")
            if kind not in FAULT_KINDS:
                raise ScheduleError(f"{where}: fault = {kind!r}; allowed: {', '.join(FAULT_KINDS)}")
            req, opt = FAULT_KINDS[kind]
            allowed = {"t", "duration", "fault", *req, *opt}
            unknown = sorted(set(e) - allowed)
            if unknown:
                raise ScheduleError(f"{where} ({kind}): unknown key(s) {unknown}; allowed: {sorted(allowed)}")
            for k in req:
                if k not in e:
                    raise ScheduleError(f"{where} ({kind}): missing {k!r}")
            t = e.get("t")
            if not (isinstance(t, (int, float)) and math.isfinite(t) and t >= 0):
                raise ScheduleError(f"{where}: t = {t!r}; must be a number >= 0 [s]")
            d = e.get("duration")
            if d is not None and not (isinstance(d, (int, float)) and math.isfinite(d) and d > 0):
                raise ScheduleError(f"{where}: duration = {d!r}; must be a number > 0 [s] or absent")
            if "frame" in req and e["frame"] not in codec.frames:
                raise ScheduleError(f"{where}: frame = {e['frame']!r}; known: {', '.join(sorted(codec.frames))}")
            if kind == "freeze":
                sigs = [s.name for s in codec.db.get_message_by_name(e["frame"]).signals]
                if e["signal"] not in sigs:
                    raise ScheduleError(f"{where}: signal = {e['signal']!r} not in {e['frame']} ({', '.join(sigs)})")
            if kind == "stop_device" and e["node"] not in nodes:
                raise ScheduleError(f"{where}: node = {e['node']!r}; sending nodes: {', '.join(nodes)}")
            if kind == "delay" and not (e["seconds"] >= 0 and e.get("jitter_s", 0.0) >= 0):
                raise ScheduleError(f"{where}: seconds and jitter_s must be >= 0")
            if kind == "error_frame":
                cb = e["class_bits"]
                if not (isinstance(cb, int) and 0 < cb < (1 << 29)):
                    raise ScheduleError(f"{where}: class_bits = {cb!r}; must be an int in 1 .. 2^29-1")
                data = e.get("data", [0] * 8)
                if not (isinstance(data, list) and len(data) <= 8 and all(isinstance(b, int) and 0 <= b <= 255
                                                                          for b in data)):
                    raise ScheduleError(f"{where}: data = {data!r}; must be a list of at most 8 bytes")
            args = {k: e.get(k, opt.get(k)) for k in (*req, *opt)}
            self.entries.append({"i": i, "kind": kind, "t": float(t), "t_end": None if d is None else float(t + d),
                                 "args": args, "state": "pending", "frames": []})
        self.log: list[dict] = []

    @classmethod
    def load(cls, path: str | Path, codec) -> "FaultSchedule":
        try:
            data = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise ScheduleError(f"fault schedule {path}: {exc}") from None
        return cls(data, codec)

    def tick(self, t: float, inj) -> None:
        """Start and clear the faults due at plant time t (called once per period)."""
        for e in self.entries:
            if e["state"] == "pending" and t >= e["t"] - 1e-9:
                self._start(e, inj)
                e["state"] = "active" if e["kind"] != "error_frame" and e["t_end"] is not None else "done"
                self.log.append({"t": t, "event": "start", "entry": e["i"], "fault": e["kind"]})
            elif e["state"] == "active" and t >= e["t_end"] - 1e-9:
                for f in e["frames"]:
                    inj.clear(f)
                e["state"] = "done"
                self.log.append({"t": t, "event": "clear", "entry": e["i"], "fault": e["kind"]})

    def _start(self, e: dict, inj) -> None:
        a, k = e["args"], e["kind"]
        if k == "drop":
            inj.drop(a["frame"])
        elif k == "freeze":
            inj.freeze(a["frame"], a["signal"], a["value"])
        elif k == "corrupt_crc":
            inj.corrupt_crc(a["frame"], count=None, xor=a["xor"])
        elif k == "repeat_counter":
            inj.repeat_counter(a["frame"], count=None)
        elif k == "delay":
            inj.delay(a["frame"], a["seconds"], a["jitter_s"])
        elif k == "error_frame":
            inj.error_frame(a["class_bits"], bytes(a["data"]))
            return
        elif k == "stop_device":
            e["frames"] = inj.stop_device(a["node"], self.codec)
            return
        e["frames"] = [a["frame"]]


class PlantRecord:
    """Per period: the true |eta| (max and where), and the interlock frame as received by the PLC side
    (``PlantDriverRx``): every change of (state, reason) with the plant time, and periods with a stale
    interlock frame after the first one arrived."""

    def __init__(self, node, t_from: float = 0.0) -> None:
        self.node = node
        self.t_from = float(t_from)
        tab = node.rx.table
        self._tab = tab
        self._i_state = tab.index("CTRL_Interlock.State")
        self._i_reason = tab.index("CTRL_Interlock.Reason")
        # the DBC labels of CTRL_Interlock.State / .Reason (io_adapters/states.py; a test checks they agree)
        self._state_names = {int(s): s.name for s in InterlockState}
        self._reason_names = {int(r): r.label for r in Reason}
        self.max_abs_eta = 0.0
        self.t_max_abs_eta = 0.0
        self.interlock: list[list] = []   # [t, state, reason] at every change
        self._last = None
        self.interlock_seen = False
        self.interlock_stale_periods = 0
        self.periods = 0

    def __call__(self, node) -> None:
        self.periods += 1
        t = node.t
        eta = float(node.sample[gk.R_ETA])
        if t >= self.t_from and not abs(eta) <= self.max_abs_eta:   # NaN also counts
            self.max_abs_eta = abs(eta) if eta == eta else math.inf
            self.t_max_abs_eta = t
        tab = self._tab
        if tab.frame_stale("CTRL_Interlock", t):
            if self.interlock_seen:
                self.interlock_stale_periods += 1
            return
        self.interlock_seen = True
        st = int(tab.value[self._i_state])
        rs = int(tab.value[self._i_reason])
        if (st, rs) != self._last:
            self._last = (st, rs)
            self.interlock.append([round(t, 6), self._state_names.get(st, str(st)), self._reason_names.get(rs, str(rs))])

    def summary(self) -> dict:
        return {"max_abs_eta": self.max_abs_eta, "t_max_abs_eta": self.t_max_abs_eta, "eta_from_s": self.t_from,
                "periods": self.periods, "interlock": self.interlock, "interlock_seen": self.interlock_seen,
                "interlock_stale_periods": self.interlock_stale_periods}


def run_lockstep(node, duration_s: float, chan, on_period=None, timeout_s: float = 5.0) -> dict:
    """Step the plant node for duration_s of plant time in lock-step with the service (`hoistctl run
    --lockstep`; io_adapters/can/lockstep.py): send the frames of a period and a tick, wait for the
    service's acknowledgement (its setpoints are on the bus; bounded by timeout_s of wall time, counted),
    then receive -> advance -> transmit the next period. ``on_period(node)`` as in run_realtime. Returns
    {"periods", "late": 0, "skipped": 0, "lockstep": chan.stats()}. Not RT-safe (blocking waits by design)."""
    if not node.started:
        node.start()
    chan.signal()                      # the frames of t = 0 are on the bus
    n = int(round(duration_s / node.period))
    for _ in range(n):
        chan.wait(timeout_s)
        node.step()
        if on_period is not None:
            on_period(node)
        chan.signal()
    return {"periods": n, "late": 0, "skipped": 0, "lockstep": chan.stats()}
