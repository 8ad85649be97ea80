"""`hoistctl replay FILE`: a recorded CAN log run back through the control service, offline.

The service (controller/service/hoist.py over controller/service/can_io.py) runs read -> update ->
enforce limits -> write on a simulated clock advanced one control period at a time, as fast as the
machine runs; the clock is the log's own: period k is at t0 + k T (t0 = the first frame's timestamp).
Before the read of period k the log's frames of that period (controller/bench/replay_log.py) are put on
an in-process bus (``ReplayBus``, wrapped in the project's ``CanBus``), so the service sees them as it
saw them live. The service's own frames (current setpoints, PLC status and heartbeat) are computed and
compared, frame by frame in order, with the logged ones: currents and interlock state/reason to the DBC
resolution (docs/replay.md).

The indices of the report are those of `hoistctl demo` (results schema), but computed from the
*measured* series the service saw (eta from the load cells, eta_tilde = eta - eta_s, dTd = eta_tilde
(T1 + T2), stages from the PLC's hoisting phase): a log holds no true plant state. Not RT-safe.
"""
from __future__ import annotations

import time
from collections import deque

import numpy as np

from io_adapters.can import CanBus, FrameCodec
from io_adapters.states import HoistingPhase

from controller.bench.replay_log import SERVICE_TX_FRAMES, ReplayError, read_log  # noqa: F401
from controller.config import Config
from controller.law.pipeline import K_DMAX, K_DMIN, K_F1S, K_F2S, K_FDA, K_FDNOM
from controller.runtime import ControlLoop, LoopConfig, SimulatedClock
from controller.bench.service_driver import ServiceDriver
from controller.service.can_io import CanServiceIO
from controller.service.hoist import HoistService

_STAGE = {int(HoistingPhase.ACCELERATION): 0, int(HoistingPhase.CONSTANT): 1, int(HoistingPhase.DECELERATION): 2}
# the recorded per-period series, in the telemetry's State field order (io_adapters/telemetry/codec.py)
COLS = ("t", "l", "T1", "T2", "eta", "eta_tilde", "margin", "Fd_nom", "Fd_projected", "Dmin", "Dmax", "F1_star",
        "F2_star", "I1_cmd", "I2_cmd", "I1_meas", "I2_meas", "interlock_state", "interlock_reason", "eta_max",
        "phase")
I_RESOLUTION = 1e-4   # A, the DBC scale of the setpoint Current signal


class ReplayBus:
    """The raw side of an in-process bus for the replay: ``recv`` pops the frames put into ``rx``,
    ``send`` appends to ``tx``. The interface ``CanBus`` expects of a python-can bus. RT-safe."""

    def __init__(self) -> None:
        self.rx: deque = deque()
        self.tx: list = []

    def recv(self, timeout=None):
        return self.rx.popleft() if self.rx else None

    def send(self, msg, timeout=None) -> None:
        self.tx.append(msg)

    def set_filters(self, filters=None) -> None:
        pass

    def shutdown(self) -> None:
        pass


class ReplayComponents(ServiceDriver):
    """One period: deliver the log's frames of the period, service read/update/limits/write, keep the
    frames the service sent and the period's sample. Not RT-safe (records into Python lists)."""

    def __init__(self, service: HoistService, raw: ReplayBus, log, period: float) -> None:
        super().__init__(service)
        self.raw = raw
        self.rx = log.rx
        self.t0 = log.t0
        self.period = period
        self.k = 0
        self._i = 0
        self.sent: dict = {n: [] for n in SERVICE_TX_FRAMES}
        self.rows = np.full((log.periods, len(COLS)), np.nan)

    def now(self) -> float:
        return self.t0 + self.k * self.period

    def before_read(self) -> None:
        rx, i, k, q = self.rx, self._i, self.k, self.raw.rx
        while i < len(rx) and rx[i][0] <= k:
            q.append(rx[i][1])
            i += 1
        self._i = i

    def after_write(self) -> None:
        self._collect()
        if self.k < len(self.rows):
            self._sample(self.rows[self.k])
        self.k += 1

    def failsafe(self) -> None:
        self.service.failsafe()
        self._collect()

    def _collect(self) -> None:
        by_id = self.service.io.codec.by_id
        for msg in self.raw.tx:
            spec = by_id[msg.arbitration_id]
            self.sent[spec.name].append((self.k, spec.message.decode(bytes(msg.data), decode_choices=False)))
        self.raw.tx.clear()

    def _sample(self, r) -> None:
        s = self.service
        m, out, il = s.m, s.out, s.interlock
        r[:] = (s.clock_s() - self.t0, s.l0 - m.s, m.T1, m.T2, s.eta, s.eta - s.eta_s, s.margin, out[K_FDNOM],
                out[K_FDA], out[K_DMIN], out[K_DMAX], out[K_F1S], out[K_F2S], s.I_cmd[0], s.I_cmd[1], m.I1, m.I2,
                int(il.state), int(il.reason), s.eta_max, int(m.phase))


def compare(logged: dict, sent: dict) -> dict:
    """The replayed service frames against the logged ones, pairwise in order per frame: counts, max
    |I_cmd replay - I_cmd logged| per coil [A], current mismatches (more than half the DBC resolution
    apart, or another Enable), interlock state/reason and heartbeat service-state mismatches, the first
    current and interlock mismatch. Not RT-safe."""
    counts = {n: {"logged": len(logged[n]), "replayed": len(sent[n])} for n in SERVICE_TX_FRAMES}
    compared, dI, cur_mism, first_current = 0, [0.0, 0.0], 0, None
    for c, name in enumerate(("MRD1_Setpoint", "MRD2_Setpoint")):
        for (_, a), (k, b) in zip(logged[name], sent[name]):
            compared += 1
            d = abs(a["Current"] - b["Current"])
            dI[c] = max(dI[c], d)
            if d > 0.5 * I_RESOLUTION or a["Enable"] != b["Enable"]:
                cur_mism += 1
                if first_current is None:
                    first_current = {"frame": name, "period": k, "logged_A": a["Current"], "replayed_A": b["Current"]}
    ilk_mism, first_ilk = 0, None
    for (_, a), (k, b) in zip(logged["CTRL_Interlock"], sent["CTRL_Interlock"]):
        compared += 1
        if a["State"] != b["State"] or a["Reason"] != b["Reason"]:
            ilk_mism += 1
            if first_ilk is None:
                first_ilk = {"period": k, "logged": [a["State"], a["Reason"]], "replayed": [b["State"], b["Reason"]]}
    hb_mism = 0
    for (_, a), (_, b) in zip(logged["CTRL_Heartbeat"], sent["CTRL_Heartbeat"]):
        compared += 1
        hb_mism += a["ServiceState"] != b["ServiceState"]
    return {"frames_compared": compared, "max_abs_dI_A": {"coil1": dI[0], "coil2": dI[1]},
            "current_mismatches": cur_mism, "interlock_mismatches": ilk_mism, "heartbeat_mismatches": hb_mism,
            "first_current_mismatch": first_current,
            "first_interlock_mismatch": first_ilk, "frames": counts,
            "count_mismatch": sorted(n for n, c in counts.items() if c["logged"] and c["logged"] != c["replayed"])}


def measured_indices(rows: np.ndarray, eta_max: float) -> dict:
    """The demo's indices (plant_sim/sim/indices.py) from the measured series (module docstring). Not RT-safe."""
    from plant_sim.sim.indices import performance_indices

    col = {c: rows[:, i] for i, c in enumerate(COLS)}
    phase = np.nan_to_num(col["phase"], nan=-1).astype(int)
    stage = np.array([_STAGE.get(p, -1) for p in phase], dtype=int)
    eta = np.nan_to_num(col["eta"])
    etat = np.nan_to_num(col["eta_tilde"])
    dTd = etat * np.nan_to_num(col["T1"] + col["T2"])
    return performance_indices(col["t"], eta, etat, dTd, stage, eta_max)


def run_replay(cfg: Config, path) -> dict:
    """Replay the CAN log at ``path`` through the service configured by ``cfg``. Returns {"run" (indices,
    results schema, from the measured series), "loop", "cycles", "stop_reason", "interlock", "io",
    "strategy", "config_hash", "comparison", "log", "rows"}. Raises ReplayError for a bad log. Not RT-safe."""
    from controller.bench.demo import _loop_block
    from plant_sim.sim.output import run_entry

    rate = cfg["service"]["control_rate_hz"]
    period = 1.0 / rate
    log = read_log(path, FrameCodec(control_rate_hz=rate), period)
    raw = ReplayBus()
    io = CanServiceIO(CanBus(raw, interface="replay", channel=str(path), bitrate=cfg["can"]["bitrate"]), rate,
                      cfg["actuator"]["Imax"], cfg["interlock"]["e2e_error_limit"], cfg["interlock"]["e2e_window_s"], cfg["interlock"]["rtr_limit"],
                      cfg["interlock"]["rtr_window_s"], cfg["interlock"]["input_timeout_s"])
    holder = {}
    service = HoistService(cfg, io, lambda: holder["c"].now())
    comp = holder["c"] = ReplayComponents(service, raw, log, period)
    loop = ControlLoop(comp, clock=SimulatedClock(), config=LoopConfig(rate_hz=rate))
    service.attach_loop(loop)
    loop.configure()
    loop.activate()
    t0 = time.perf_counter()
    reason = loop.run(max_cycles=log.periods)
    wall = time.perf_counter() - t0
    rows = comp.rows[:min(comp.k, len(comp.rows))]
    ind = measured_indices(rows, service.eta_max)
    ind["wall_s"] = wall
    lp = _loop_block(loop.stats_snapshot(), rate)
    for k in lp:   # a simulated clock measures simulated time: no timing figures
        if k.endswith("_us"):
            lp[k] = None
    from controller.service.verdict import verdict

    # the verdict of the replayed run judges the measured eta (no plant here), as `run --stats-json` does
    eta_m = np.abs(np.nan_to_num(rows[:, COLS.index("eta")])) if len(rows) else np.zeros(1)
    k_peak = int(np.argmax(eta_m))
    il = service.interlock
    v = verdict(ind["J_eta_max"], float(rows[k_peak, COLS.index("t")]) if len(rows) else 0.0, service.eta_max,
                service.transition_log, il.state, il.reason, lp.get("overruns"))
    v["plc_stop_t"] = None     # no PLC in a replay: the log holds what the PLC did
    v["plc_held_s"] = None
    return {"run": run_entry(ind), "loop": lp, "stop_reason": reason, "cycles": comp.k, "realtime": False,
            "direction": cfg["profile"]["direction"], "payload_kg": service.rest.payload_measured_kg,
            "verdict": v, "driver_lag": service.lag.estimate(),
            "interlock": {"state": service.interlock.name, "transitions": service.interlock.transitions},
            "io": io.stats(), "strategy": cfg["service"]["strategy"], "config_hash": cfg.hash,
            "comparison": compare(log.logged, comp.sent),
            "log": {"path": log.path, "frames": log.frames, "t0": log.t0, "periods": log.periods,
                    "delivered": len(log.rx), "unknown_ids": log.unknown, "unknown_by_id": log.unknown_ids,
                    "error_frames": log.error_frames},
            "rows": rows}
