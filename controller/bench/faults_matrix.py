"""The fault-injection matrix: one table, used by tests/test_fault_matrix.py and rendered to
docs/fault-matrix.md (``python -m controller.faults_matrix > docs/fault-matrix.md``; a test checks the
document matches).

Each row injects one fault through the CAN plant's fault API (plant_sim/hil/can_node.py: ``injector``,
``sensor_fault``, ``driver_fault_bits``, ``driver_stuck_A``), the bus (error frames), the loop clock
(overruns), the running configuration, or a signal, into the service + CAN plant composition of
``hoistctl demo`` on the deterministic simulated clock (controller/bench/demo.py DemoComponents), and states:
the interlock state and reason expected, the reaction deadline in control periods after the injection,
the actuator command (``fallback`` = the degraded mode of the reason, controller/service/fallback.py:
``passive`` = service.passive_I1_A / passive_I2_A, ``fail-safe`` = service.failsafe_current_A on both
drivers; ``control`` = the control law keeps commanding, within [0, Imax]) and what the PLC sees (the CTRL_Interlock state/reason,
and whether CTRL_Heartbeat is withdrawn). Not RT-safe (test harness).
"""
from __future__ import annotations

import math
import signal
import uuid
from dataclasses import dataclass, field
from typing import Callable

import can

from io_adapters.can import FrameCodec, open_bus
from io_adapters.can.adapters import DRV_OVERTEMP
from io_adapters.states import Reason
from io_adapters.can.bus import (CAN_ERR_BUSOFF, CAN_ERR_CRTL, CAN_ERR_CRTL_ACTIVE, CAN_ERR_CRTL_RX_PASSIVE,
                                 CAN_ERR_RESTARTED)
from plant_sim.hil.can_node import CanPlantNode
from controller.config import Config
from plant_sim.sim.engine import Plant

from controller.service.can_io import CanServiceIO
from controller.service.fallback import mode_name
from controller.bench.demo import DemoComponents
from controller.safety.health import ConfigIntegrity
from controller.safety.interlock import FAULT, OK, REASON_NAMES, STATE_NAMES, TRIP, WARN, reason_code
from controller.runtime import ControlLoop, LoopConfig, SimulatedClock
from controller.service.hoist import HoistService

WARMUP_CYCLES = 250      # 0.5 s: armed (start-up FAULT acknowledged) and hoisting (phase acceleration)


class Rig(DemoComponents):
    """Service + CAN plant + loop on a simulated clock; ``at(cycle, fn)`` runs fn(rig) at the start of that
    cycle (before the plant steps), so injections land on exact control periods."""

    def __init__(self, cfg: Config, plant: Plant | None = None, events=None) -> None:
        rate = cfg["service"]["control_rate_hz"]
        self.cfg = cfg
        self.rate = rate
        ch = f"fm-{uuid.uuid4().hex}"
        plant = plant if plant is not None else Plant.from_config(cfg)
        # the PLC carries on with the trip (no controlled stop): each row's detection, reaction and
        # recovery are judged on the same running trip (the stop itself: tests/test_degraded_modes.py)
        node = CanPlantNode(open_bus("virtual", ch), cfg, codec=FrameCodec(control_rate_hz=rate), plant=plant,
                            plc_stop=False)
        # the service's frames keep the stamps of its (simulated) clock, which is the node's: the drivers take
        # each setpoint at its bus time, also when the node catches up after a stall (plant_sim/hil/realtime.py)
        node.set_bus_clock(0.0, 0.0, 1.0)
        self.io = CanServiceIO(open_bus("virtual", ch, preserve_timestamps=True), rate, cfg["actuator"]["Imax"], cfg["interlock"]["e2e_error_limit"],
                               cfg["interlock"]["e2e_window_s"], cfg["interlock"]["rtr_limit"],
                      cfg["interlock"]["rtr_window_s"], cfg["interlock"]["input_timeout_s"])
        svc = HoistService(cfg, self.io, self.now, events=events)
        super().__init__(svc, node, 1.0 / rate, 1)
        self.clock = SimulatedClock()
        self.loop = ControlLoop(self, clock=self.clock, config=LoopConfig(rate_hz=rate, fault_policy="hold_failsafe"))
        svc.attach_loop(self.loop)
        self.integrity = ConfigIntegrity(cfg, svc.interlock, svc.health, cfg["interlock"]["config_check_period_s"])
        self._actions: dict[int, list] = {}
        self.stall_left = self._stalled = 0   # periods the plant node is still to stall / has stalled
        self._chunk_end = 0
        self._activated = False
        self.trace: list[tuple[int, int, int]] = []   # (cycle, state, reason) after each update
        self.loop.configure()
        self.loop.activate()

    def advance_plant(self) -> None:
        if self.stall_left > 0:
            # the plant node is stalled (its process descheduled): no frame received or sent, no physics;
            # the periods of the loop's grid it misses are counted as DemoComponents.advance_plant steps them,
            # and they pass for the service (its clock is the grid: it sees its inputs age)
            self.stall_left -= 1
            grid = getattr(self.service.loop_sample, "grid_index", self._grid_last + 1)
            n = max(1, grid - self._grid_last)
            self._stalled += n
            self.p += n
            self._grid_last = grid
            return
        if self._stalled:
            self.node.catch_up(self._stalled)   # it wakes late, as CanPlantNode.run_realtime does
            self._stalled = 0
        super().advance_plant()

    def at(self, cycle: int, fn: Callable[["Rig"], object]) -> None:
        self._actions.setdefault(cycle, []).append(fn)

    def read(self) -> None:
        for fn in self._actions.pop(self.k, ()):
            fn(self)
        super().read()

    def update(self, t_ns: int, periods: int) -> None:
        super().update(t_ns, periods)
        il = self.service.interlock
        self.trace.append((self.k, il.state, il.reason))

    def run(self, cycles: int) -> str:
        """Run ``cycles`` more periods. The harness runs in chunks: the loop's orderly stop at the end of
        a chunk is a pause of the test, not a stop of the hoist, so it does not command the fail-safe."""
        if self.loop.lifecycle.state.name != "ACTIVE":
            self.loop.activate()
        self._chunk_end = self.k + cycles
        return self.loop.run(max_cycles=cycles)

    def failsafe(self) -> None:
        if self.k >= self._chunk_end and not self.service._stop_requested:
            return   # end of a harness chunk (see run)
        self.service.failsafe()

    # lifecycle: the first activation and a requested stop are the service's; the chunk pauses are not
    def on_activate(self):
        if self._activated:
            return True
        self._activated = True
        return self.service.on_activate()

    def on_deactivate(self):
        return self.service.on_deactivate() if self.service._stop_requested else True

    def on_error(self):
        return self.service.on_error()

    def plc(self) -> dict:
        return self.node.rx.interlock(self.node.t)

    def heartbeats_seen(self) -> int:
        return self.node.rx.table.frame_count["CTRL_Heartbeat"]

    def setpoints_seen(self) -> tuple:
        self.node.receive()   # the drivers take the setpoints sent this period
        return tuple(self.node.rx.setpoint(i, self.node.t) for i in (0, 1))

    def close(self) -> None:
        self.io.bus.shutdown()
        self.node.bus.shutdown()


# ---- injections ---------------------------------------------------------------------------------

def _drop(frame):
    return lambda r: r.node.injector.drop(frame)


def _stop_device(node):
    return lambda r: r.node.injector.stop_device(node, r.node.codec)


def _freeze(frame, sig):
    return lambda r: r.node.injector.freeze(frame, sig)


def _sensor(ch, **kw):
    return lambda r: r.node.sensor_fault(ch, **kw)


def _crc(frame, count):
    return lambda r: r.node.injector.corrupt_crc(frame, count=count)


def _counter(frame, count):
    return lambda r: r.node.injector.repeat_counter(frame, count=count)


def _driver_bits(i, bits):
    def f(r):
        r.node.driver_fault_bits[i] = bits
    return f


def _driver_stuck(i):
    def f(r):
        # the driver regulates to a current away from both the law's command and the fallback it gets
        # on the FAULT (passive setting or 0 A): a driver stuck at the fallback is invisible while the
        # fallback is commanded (docs/interlocks.md "Limits"), so the acknowledgement check needs this
        fb = r.service.fallback[int(Reason.DRIVER_TRACKING)][i]
        r.node.driver_stuck_A[i] = 0.5 * r.service.Imax if abs(fb - 0.5 * r.service.Imax) > 0.3 else r.service.Imax
    return f


def _freeze_value(frame, sig, value):
    return lambda r: r.node.injector.freeze(frame, sig, value=value)


def _stuck_at_rest(r):
    # the conveyance back at the loading station, at rest (PLC phase IDLE) for 10 s, load cell 1 frozen
    r.node.new_trip(idle_s=10.0)
    r.node.injector.freeze("LC1_Tension", "Tension")


def _remote_pair(r):
    # two remote frames on the load cells' IDs in the same period (e.g. a diagnostic tool's requests)
    for cid in (0x100, 0x101):
        r.node.bus.send(can.Message(arbitration_id=cid, is_remote_frame=True, is_extended_id=False, dlc=5))


def _replay_load_cells(n):
    def f(r):
        r.node.injector.replay("LC1_Tension", n)
        r.node.injector.replay("LC2_Tension", n)
    return f


def _error_frame(cls, data=b"\x00" * 8):
    return lambda r: r.node.injector.error_frame(cls, data)


def _overrun_burst(n):
    def f(r):
        period = r.loop.period_ns
        start = r.clock.sleeps
        r.clock.set_wake_jitter(lambda i: 2 * period if start <= i < start + n else 0)
    return f


def _plant_stall(periods):
    def f(r):
        r.stall_left = periods
    return f


def _loop_stall(periods):
    def f(r):
        # one wake-up `periods` late: the loop skips them, the plant runs on through them
        start = r.clock.sleeps
        r.clock.set_wake_jitter(lambda i: periods * r.loop.period_ns if i == start else 0)
    return f


def _corrupt_config(r):
    r.cfg["interlock"]["slack_rope"] = 0.0     # e.g. a bit flip / stray write in the running configuration
    r.integrity.check()                        # the integrity thread's next tick


def _sigterm_during_trip(r):
    r.node.sensor_fault("T1", scale=1.25)
    r.node.sensor_fault("T2", scale=0.80)

    def stop_signal(rr):
        import os
        os.kill(os.getpid(), signal.SIGTERM)   # handled by StopSignals (installed by the test) -> request_stop
    r.at(r.k + 20, stop_signal)


def _clear_all(r):
    r.node.injector.clear()
    r.node.clear_sensor_faults()
    r.node.driver_fault_bits[0] = r.node.driver_fault_bits[1] = 0
    r.node.driver_stuck_A[0] = r.node.driver_stuck_A[1] = None
    r.clock.set_wake_jitter(None)
    bus = r.io.bus
    if bus.bus_state == "bus_off":          # the CAN controller restarts (restart-ms) and says so
        r.node.injector.error_frame(CAN_ERR_RESTARTED)
    elif bus.bus_state != "error_active":   # error counters back below 128
        r.node.injector.error_frame(CAN_ERR_CRTL, bytes([0, CAN_ERR_CRTL_ACTIVE, 0, 0, 0, 0, 0, 0]))


@dataclass(frozen=True)
class FaultCase:
    id: str
    fault: str                 # what is injected (documentation)
    via: str                   # injection path (documentation)
    inject: Callable = field(repr=False, compare=False)
    state: int = FAULT
    reason: str = "none"
    deadline: int = 2          # control periods after the injection cycle (1 = the same cycle)
    actuator: str = "fallback"  # the degraded mode of the reason (passive or fail-safe), or "control"
    heartbeat: str = "withdrawn"
    recover: bool = True       # clear -> acknowledgement accepted -> OK
    recover_cycles: int = 100  # periods from the clear to the acknowledgement (the windows drain)
    ack_refused: bool = True   # while the fault persists, an acknowledgement is refused
    signal_stop: bool = False  # the case ends the run by SIGTERM
    then: str | None = None    # a later FAULT reason the first reaction escalates to (before the PLC timeout)
    overrides: tuple = ()      # (field, value) configuration overrides of a case that develops in the plant
    warn_lead_s: float | None = None   # a WARN must precede the reaction by at least this much [s]


#: the combined case of docs/method.md §9: e = 0.08 m, a_h = 0.80 m/s^2, 50 t, on a hoist whose rope-length
#: creep is at the 40 t budget (delta_L = -2.0e-3, 3.6 times the design basis's limit, docs/disturbance-model.md)
#: -- a breach develops in the deceleration of the trip. On the design basis's creep the combined case keeps
#: the rule (true max 0.0885 through the service), so it could not show a breach developing.
COMBINED = (("conveyance.e", 0.08), ("profile.a_h", 0.80), ("conveyance.ms", 50000.0),
            ("profile.stop_decel", 0.80),   # the PLC's controlled stop is at least the trip's deceleration
            ("disturbance.delta_L", -2.0e-3))


CASES: tuple[FaultCase, ...] = (
    FaultCase("lc1-stale", "load cell 1 frames stop", "injector.drop(LC1_Tension)", _drop("LC1_Tension"),
              reason="input_stale", deadline=27),
    FaultCase("lc2-stale", "load cell 2 frames stop", "injector.drop(LC2_Tension)", _drop("LC2_Tension"),
              reason="input_stale", deadline=27),
    FaultCase("susp1-stale", "displacement sensor 1 frames stop", "injector.drop(SUSP1_Displacement)",
              _drop("SUSP1_Displacement"), reason="input_stale", deadline=27),
    FaultCase("encoder-stale", "drum encoder / PLC state frames stop", "injector.drop(HOIST_Encoder)",
              _drop("HOIST_Encoder"), reason="input_stale", deadline=27),
    FaultCase("driver1-silent", "current driver 1 stops sending status", "injector.stop_device(MRD1)",
              _stop_device("MRD1"), reason="input_stale", deadline=27),
    FaultCase("t1-stuck", "load cell 1 value frozen (frames keep coming, E2E valid)",
              "injector.freeze(LC1_Tension.Tension)", _freeze("LC1_Tension", "Tension"), reason="input_stuck",
              deadline=26),
    FaultCase("xm2-stuck", "displacement 2 value frozen", "injector.freeze(SUSP2_Displacement.Displacement)",
              _freeze("SUSP2_Displacement", "Displacement"), reason="input_stuck", deadline=26),
    FaultCase("t1-stuck-at-rest", "load cell 1 value frozen while the conveyance rests at the loading station (phase idle)",
              "new_trip(idle_s=10) + injector.freeze(LC1_Tension.Tension)", _stuck_at_rest, reason="input_stuck",
              deadline=26),
    FaultCase("encoder-speed", "encoder reports -20 m/s (beyond the profile's 13 m/s, either direction)",
              "injector.freeze(HOIST_Encoder.Velocity, -20)", _freeze_value("HOIST_Encoder", "Velocity", -20.0),
              reason="encoder_speed", deadline=6),
    FaultCase("encoder-phase-idle", "PLC reports phase idle while the drum runs (encoder speed says moving)",
              "injector.freeze(HOIST_Encoder.Phase, 0)", _freeze_value("HOIST_Encoder", "Phase", 0),
              reason="encoder_speed", deadline=6),
    FaultCase("encoder-position", "encoder position jumps to 800 m (inside [0, lift], away from the integrated speed)",
              "injector.freeze(HOIST_Encoder.Position, 800)", _freeze_value("HOIST_Encoder", "Position", 800.0),
              reason="encoder_position", deadline=6),
    FaultCase("t1-range", "load cell 1 reads 600 kN (inside the DBC range, beyond the 500 kN cell)",
              "sensor_fault(T1, value=6e5)", _sensor("T1", value=6.0e5), reason="input_range", deadline=2),
    FaultCase("t1-nan", "load cell 1 measuring element returns NaN (cell reports overload)",
              "sensor_fault(T1, value=nan)", _sensor("T1", value=math.nan), reason="sensor_status", deadline=2),
    FaultCase("xm1-nan", "displacement 1 returns NaN (sensor reports out of range)", "sensor_fault(xm1, value=nan)",
              _sensor("xm1", value=math.nan), reason="sensor_status", deadline=2),
    FaultCase("crc-single", "one corrupted CRC on load cell 1 (tolerated: frame discarded)",
              "injector.corrupt_crc(LC1_Tension, count=1)", _crc("LC1_Tension", 1), state=OK, reason="none",
              deadline=40, actuator="control", heartbeat="present", recover=False, ack_refused=False),
    FaultCase("plant-stall", "the plant node (sensors, drivers) stalls 30 ms, then catches up (tolerated)",
              "no frames for 15 periods, then CanPlantNode.run_realtime's catch-up", _plant_stall(15), state=OK,
              reason="none", deadline=60, actuator="control", heartbeat="present", recover=False, ack_refused=False),
    FaultCase("loop-stall", "the controller's loop wakes 30 ms late once (tolerated: drivers hold the setpoints)",
              "SimulatedClock wake jitter, one wake-up 15 periods late", _loop_stall(15), state=OK, reason="none",
              deadline=60, actuator="control", heartbeat="present", recover=False, ack_refused=False),
    FaultCase("crc", "CRC errors on load cell 1, every frame", "injector.corrupt_crc(LC1_Tension, count=None)",
              _crc("LC1_Tension", None), reason="e2e_crc", deadline=3),
    FaultCase("counter", "alive counter repeated on load cell 2, every frame",
              "injector.repeat_counter(LC2_Tension, count=None)", _counter("LC2_Tension", None),
              reason="e2e_counter", deadline=3),
    FaultCase("driver-fault", "driver 1 reports over-temperature", "driver_fault_bits[0] = DRV_OVERTEMP",
              _driver_bits(0, DRV_OVERTEMP), reason="driver_fault", deadline=7),
    FaultCase("driver-tracking", "driver 1 regulates to a wrong current (ignores its setpoint)",
              "driver_stuck_A[0] = Imax / 2", _driver_stuck(0), reason="driver_tracking", deadline=90),
    FaultCase("bus-off", "controller bus goes bus-off", "error frame CAN_ERR_BUSOFF", _error_frame(CAN_ERR_BUSOFF),
              reason="bus_error", deadline=2),
    FaultCase("error-passive", "controller goes error-passive", "error frame CAN_ERR_CRTL / RX_PASSIVE",
              _error_frame(CAN_ERR_CRTL, bytes([0, CAN_ERR_CRTL_RX_PASSIVE, 0, 0, 0, 0, 0, 0])), reason="bus_error",
              deadline=2),
    FaultCase("overrun-burst", "25 consecutive loop overruns (wake-ups 2 periods late)",
              "SimulatedClock wake jitter", _overrun_burst(25), reason="overrun_burst", deadline=22, recover=False,
              ack_refused=False),
    FaultCase("observer-divergence", "displacement 1 biased by +50 mm (observer innovation explodes)",
              "sensor_fault(xm1, offset=0.05)", _sensor("xm1", offset=0.05), reason="observer_nis", deadline=5,
              ack_refused=False),
    FaultCase("load-implausible", "both load cells read 60 % (gain fault; eta unchanged)",
              "sensor_fault(T1/T2, scale=0.6)", lambda r: (_sensor("T1", scale=0.6)(r), _sensor("T2", scale=0.6)(r)),
              reason="load_implausible", deadline=27),
    FaultCase("slack-rope", "rope 2 reads ~30 kN, rope 1 the whole load (T1 x1.85, T2 x0.15); inconsistent with the rope dynamics",
              "sensor_fault(T1/T2, scale)", lambda r: (_sensor("T1", scale=1.85)(r), _sensor("T2", scale=0.15)(r)),
              state=TRIP, reason="slack_rope", deadline=2, actuator="control", then="observer_nis"),
    FaultCase("tight-rope", "rope 1 tension doubles to ~420 kN (T1 x2.1); the total load is then implausible",
              "sensor_fault(T1, scale=2.1)", _sensor("T1", scale=2.1), state=TRIP, reason="tight_rope", deadline=2,
              actuator="control", then="load_implausible"),
    FaultCase("eta-limit", "imbalance step to eta ~ 0.2 (T1 x1.25, T2 x0.8)", "sensor_fault(T1/T2, scale)",
              lambda r: (_sensor("T1", scale=1.25)(r), _sensor("T2", scale=0.80)(r)), state=TRIP, reason="eta_limit",
              deadline=12, actuator="control"),
    FaultCase("developing-breach", "a breach develops in the plant: combined case e = 0.08 m, a_h = 0.80 m/s^2, 50 t, "
              "rope-length creep at the 40 t budget (delta_L = -2.0e-3) (no injection; the deceleration-onset "
              "transient at 64.0 s lifts the true eta 0.09 -> 0.10 in 54 ms)",
              "config overrides (conveyance.e, profile.a_h, conveyance.ms, disturbance.delta_L)", lambda r: None, state=TRIP,
              reason="eta_limit", deadline=32100, actuator="control", recover=False, ack_refused=False,
              overrides=COMBINED, warn_lead_s=0.2),
    FaultCase("config-corrupt", "running configuration altered (interlock.slack_rope := 0)",
              "cfg mutation + integrity check", _corrupt_config, reason="config_integrity", deadline=2, recover=False),
    FaultCase("sigterm-trip", "SIGTERM 20 periods after an imbalance step (TRIP eta_limit after ~10)",
              "os.kill(SIGTERM) -> StopSignals", _sigterm_during_trip, reason="shutdown", deadline=22, recover=False, ack_refused=False, signal_stop=True),
    FaultCase("rtr-pair", "two remote (RTR) frames on the load cells' IDs within 50 ms (ignored, counted)",
              "bus.send(remote 0x100, 0x101)", _remote_pair, state=OK, reason="none", deadline=40, actuator="control",
              heartbeat="present", recover=False, ack_refused=False),
    FaultCase("rtr-storm", "a babbling node: one remote frame per period (500/s) on load cell 2's ID",
              "injector.remote_frames(0x101)", lambda r: r.node.injector.remote_frames(0x101), reason="rtr_storm",
              deadline=100, recover_cycles=520),
    FaultCase("lc-replay", "both load cells replay their last 0.4 s, alive counters and CRCs continuing (E2E valid)",
              "injector.replay(LC1/LC2_Tension, 200)", _replay_load_cells(200), reason="input_replay", deadline=12),
)

#: not a loop case: a corrupted configuration FILE never gets past the loader (no service, no heartbeat)
STARTUP_CASE = ("config-file-corrupt", "configuration file with an out-of-range threshold",
                "load_config(corrupted TOML)", "service does not start (ConfigError naming the field, exit 2)",
                "none (no setpoints: drivers time out to 0 A)", "never sent")


@dataclass
class TripTrace:
    """A whole trip through the rig: per update (cycle, state, reason), the plant's true eta and the
    interlock's filtered eta; ``rate`` [Hz]; ``design`` the derived eta filter."""

    trace: list
    true_eta: list
    eta_f: list
    rate: float
    design: object

    def first(self, pred, after: int = 0):
        """Index of the first update at/after ``after`` whose (state, reason) satisfies pred, or None."""
        return next((i for i in range(after, len(self.trace)) if pred(self.trace[i][1], self.trace[i][2])), None)

    def armed(self) -> int:
        return self.first(lambda s, r: s < TRIP)

    def warn_onset(self, i: int) -> int:
        """Start of the uninterrupted WARN that precedes update i (i itself when none does)."""
        j = i
        while j > 0 and self.trace[j - 1][1] == WARN:
            j -= 1
        return j


def run_trip(cfg: Config, seconds: float | None = None) -> TripTrace:
    """Run the service + CAN plant over a whole trip (default: the profile's duration + 2 s) on the
    simulated clock, the plant's sensor noise as configured. Not RT-safe."""
    from plant_sim.model import galerkin as gk

    true_eta: list[float] = []
    eta_f: list[float] = []

    class Traced(Rig):
        def update(self, t_ns, periods):
            super().update(t_ns, periods)
            true_eta.append(float(self.node.sample[gk.R_ETA]))
            eta_f.append(self.service.eta_f)

    rig = Traced(cfg)
    try:
        rate = rig.rate
        rig.run(int(round((seconds if seconds is not None else rig.node.plant.prof[5] + 2.0) * rate)))
    finally:
        rig.close()
    return TripTrace(rig.trace, true_eta, eta_f, rate, rig.service.eta_filter_design)


def render_markdown() -> str:
    """docs/fault-matrix.md from CASES."""
    lines = ["# Fault-injection matrix", "",
             "Generated from `controller/bench/faults_matrix.py` (`python -m controller.faults_matrix > docs/fault-matrix.md`);",
             "`tests/test_fault_matrix.py` (`-m faults`) runs every row and checks this file matches the table.",
             "Each row: the service and the CAN plant of `hoistctl demo` on the simulated clock (500 Hz), armed",
             f"and hoisting after {WARMUP_CYCLES} periods; the fault is injected at the start of a period and the",
             "state, reason, actuator command and PLC frames are asserted within the deadline (control periods",
             "of 2 ms, counted from the injection period = 1). Actuator: the degraded mode of the reason",
             "(controller/service/fallback.py, docs/interlocks.md): `passive` = the best passive setting",
             "`service.passive_I1_A` / `passive_I2_A` (`hoistctl passive`), `fail-safe` = both drivers commanded",
             "`service.failsafe_current_A` (0 A); `control` = the control law keeps commanding within [0, Imax].",
             "Heartbeat `withdrawn`: no CTRL_Heartbeat after the reaction, and the PLC's 300 ms heartbeat timeout",
             "expires (de-energise-to-trip); the simulated PLC carries on with the trip here (its controlled stop is",
             "off so every row is judged on one running trip; the stop: docs/interlocks.md \"Degraded modes\"). Where `ack refused` is yes, an operator acknowledgement while the",
             "fault persists is refused; `then`: the FAULT the first reaction escalates to while the injection",
             "persists (a TRIP is escalated, never de-escalated). Where `recovers` is yes, after clearing the fault and 100 periods",
             "(520 for `rtr-storm`: its 1 s window drains) an acknowledgement is",
             "accepted and the interlock returns to OK with the heartbeat back. A row with configuration overrides",
             "(`developing-breach`: a breach that develops in the plant) runs a whole trip in",
             "`tests/test_interlock_plant.py` (slow): its deadline counts from arming, and its WARN must precede",
             "the TRIP by 0.2 s (`python benchmarks/bench_interlock.py --case combined` prints the figures).", "",
             "| # | id | fault | injected via | state | reason | deadline [periods] | actuator | PLC heartbeat | then | ack refused | recovers |",
             "|---|----|-------|--------------|-------|--------|--------------------|----------|---------------|------|-------------|----------|"]
    for i, c in enumerate(CASES, 1):
        lines.append(f"| {i} | {c.id} | {c.fault} | `{c.via}` | {STATE_NAMES[c.state]} | {c.reason} | {c.deadline} | "
                     f"{mode_name(reason_code(c.reason)) if c.actuator == 'fallback' else c.actuator} | {c.heartbeat} | {'FAULT ' + c.then if c.then else '-'} | {'yes' if c.ack_refused else 'no'} | {'yes' if c.recover else 'no'} |")
    s = STARTUP_CASE
    lines.append(f"| {len(CASES) + 1} | {s[0]} | {s[1]} | `{s[2]}` | - | {s[3]} | start-up | {s[4]} | {s[5]} | - | - | - |")
    lines += ["", f"Reason codes: docs/interlocks.md. {len(CASES) + 1} cases, "
              f"{len({c.reason for c in CASES if c.reason != 'none'})} distinct reasons.", ""]
    assert all(c.reason in REASON_NAMES for c in CASES)
    return "\n".join(lines)


if __name__ == "__main__":
    print(render_markdown(), end="")
