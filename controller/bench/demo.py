"""`hoistctl demo`: the service and the simulated plant in one process over an in-process CAN bus
(the zero-copy ``inproc`` python-can bus of io_adapters/can/inproc.py), one full hoisting cycle by default.

Each loop cycle (period 1/control_rate): the CAN-attached plant receives the setpoints sent last cycle,
advances one period and transmits its sensor frames; then the service runs read -> update -> enforce
limits -> write. Both use the loop's deadline-grid time, so the bus timestamps, staleness and the
plant's time agree. `realtime=True` sleeps to absolute deadlines on the monotonic clock (the loop
statistics are then real); otherwise a simulated clock runs the cycle as fast as the machine can.

The run ends with a verdict (controller/service/verdict.py): PASS when the true |eta| of the plant stayed
within safety.eta_max and no TRIP/FAULT latched that the scenario did not inject (``inject_fault``: a
FAULT latched at a trip time, as a loop or estimator fault would). ``open_loop``: the drivers are
commanded these constant currents instead of the law's (``--strategy UC`` = 0 A, ``PASSIVE`` = the best
passive setting), the service's estimator and interlock running as usual. The plant node is the PLC
too: on a trip signal it stops the hoist at profile.stop_decel (plant_sim/hil/can_node.py; ``plc_stop``).
Not RT-safe to set up.
"""
from __future__ import annotations

import time
import uuid
from dataclasses import dataclass

import numpy as np

from io_adapters.can import FrameCodec, open_bus
from plant_sim.model import galerkin as gk
from plant_sim.hil.can_node import CanPlantNode
from controller.config import Config
from plant_sim.sim.engine import Plant
from plant_sim.sim.indices import performance_indices
from plant_sim.sim.output import run_entry
from plant_sim.config.loads import payload_kg

from controller.service.can_io import CanServiceIO
from controller.runtime import ControlLoop, LoopComponents, LoopConfig, MonotonicClock, RealtimeSetup, SimulatedClock
from controller.runtime.rt_setup import promote_helper_threads
from controller.service.hoist import HoistService
from controller.service.verdict import verdict
from controller.service.telemetry_tap import open_tap, with_publish
from controller.bench.service_driver import ServiceDriver


class DemoComponents(ServiceDriver):
    """One period: the plant node steps (receives the setpoints, integrates, sends its frames), then the
    service's phases; the plant's sample of each period is recorded."""

    def __init__(self, service: HoistService, node: CanPlantNode, period: float, nrec: int) -> None:
        super().__init__(service)
        self.node = node
        self.period = period
        self.k = 0                # loop cycles run
        self.p = 0                # plant periods since the start: the loop's grid, skipped periods included
        self.rec = np.zeros((nrec, gk.N_REC))
        self.nrec = nrec
        self.inject_k = -1        # plant period at which a FAULT is latched (inject_fault), -1: none
        self.inject_reason = 0
        self.end_k = None         # plant periods after which the run ends (a reduction lengthens the trip)
        self.idle_n = 0
        self.request_stop = None
        self._grid_last = 0       # the loop's period index of the previous cycle

    def now(self) -> float:
        """The service's clock [s]: the plant's time since the start. A period an overrun skipped has
        passed for the service as it has for the hoist (input staleness, interlock and event times), so
        this is the loop's grid, not its count of cycles. RT-safe."""
        return self.p * self.period

    def advance_plant(self) -> None:
        """Start the node in the first period, else step it by every period of the loop's grid since the
        previous cycle; ``after_step`` after each. RT-safe."""
        if self.k == 0:
            self.node.start()
            self._grid_last = getattr(self.service.loop_sample, "grid_index", 0)
            self.p = 0
            self.after_step()
        else:
            # the hoist does not wait for a stalled controller: the plant advances by every period of the
            # loop's grid, the ones an overrun skipped included (the service integrates them too)
            grid = getattr(self.service.loop_sample, "grid_index", self._grid_last + 1)
            n = grid - self._grid_last
            if self.end_k is not None:
                n = min(n, self.end_k - 1 - self.p)   # a stall across the run's end: the run is end_k periods
            for _ in range(max(1, n)):
                self.node.step()
                self.p += 1
                self.after_step()
            self._grid_last = grid

    def after_step(self) -> None:
        """After each plant period: its sample is recorded, so the verdict judges every period of the
        plant, the ones an overrun skipped included (a bench recording its own way overrides this)."""
        if self.p < self.nrec:
            self.rec[self.p] = self.node.sample

    def before_read(self) -> None:
        self.advance_plant()
        if 0 <= self.inject_k <= self.p:
            self.inject_k = -1
            self.service.interlock.latch_fault(self.inject_reason)

    def after_write(self) -> None:
        self.k += 1
        if self.end_k is not None:
            node = self.node
            if node.plc_adv.decided and node.trip_profile is not node.plant.profile:
                # the PLC runs the advisory's reduced profile: the trip ends later
                self.end_k = self.idle_n + node.plc_adv.refusals + int(round(node.trip_profile.tf / self.period))
            if self.p + 1 >= self.end_k:
                self.request_stop()


@dataclass
class Demo:
    """The demo composition: plant node and service on one private virtual CAN channel, the loop, the
    optional telemetry tap. ``close()`` shuts the buses and the publisher (idempotent)."""

    plant: Plant
    node: CanPlantNode
    io: CanServiceIO
    service: HoistService
    comp: LoopComponents
    loop: ControlLoop
    tap: object
    rt: object = None   # RealtimeSetup of a real-time demo (GIL switch interval), restored by close()
    buslog: object = None   # BusLogger of --can-log (io_adapters/can/buslog.py), closed by close()
    rt_report: list = None  # [(step, ok, detail)] of the real-time set-up (controller/runtime/rt_setup.py)

    def close(self) -> None:
        if self.rt is not None:
            self.rt.restore()
            self.rt = None
        if self.tap is not None:
            self.tap.close()  # idempotent (normally done by the loop's stop hook)
        if self.buslog is not None:
            self.buslog.close()  # idempotent; drains the frames of the last cycles into the file
        self.io.bus.shutdown()
        self.node.bus.shutdown()


def build_demo(cfg: Config, realtime: bool = True, telemetry: bool = True, warn=None, nrec: int = 1,
               components=None, can_log=None, plant_cfg: Config | None = None, plc_stop: bool = True,
               announce=None, interface: str = "inproc", rt_priority: int | None = None,
               gc_disable: bool = True) -> Demo:
    """Build (not run) the demo composition. ``components(service, node, plant)`` makes the loop's
    components (default DemoComponents recording ``nrec`` samples). ``can_log``: log every frame of the
    channel to this file (io_adapters/can/buslog.py; the frames keep the loop's deadline-grid time as
    their timestamp, so `hoistctl replay` sees the periods the service saw). ``plant_cfg``: the simulated
    plant's configuration (default ``cfg``; the service always runs on ``cfg``). ``plc_stop``: the
    simulated PLC stops the hoist on a trip signal. ``interface``: the in-process bus, by default the
    zero-copy ``inproc`` (io_adapters/can/inproc.py: python-can ``virtual`` deep-copies every frame, which
    cost the demo more than the service's own work; benchmarks/bench_period.py measures both). Compiles
    every kernel before it returns, so the first real-time cycle pays no JIT; ``announce(text)`` is told
    each compile stage and its time (a first run in a fresh tree compiles for a few minutes).
    A real-time demo runs its loop thread with the unprivileged steps of the service's set-up
    (controller/runtime/rt_setup.py): the start-up heap frozen and the cyclic collector off
    (``gc_disable``; on, for objects made since, in a soak of hours), a 1 ns timer slack, the GIL switch
    interval, the fair-scheduler slice ([service] rt_fair_slice_us). ``rt_priority``: also SCHED_FIFO at
    this priority with the memory locked and the helper threads at [service] rt_helper_priority, as
    `hoistctl run` deploys it (needs CAP_SYS_NICE or RLIMIT_RTPRIO; a refused step is reported in
    ``Demo.rt_report`` and the demo runs on). Not RT-safe."""
    say = announce if announce is not None else (lambda text: None)
    rate = cfg["service"]["control_rate_hz"]
    period = 1.0 / rate
    plant_cfg = cfg if plant_cfg is None else plant_cfg
    t0 = time.perf_counter()
    say("start-up: compiling or loading the kernels (a first run in a fresh tree compiles for a few minutes)")
    say("start-up [1/3] plant model, CAN receive and transmit kernels")
    plant = Plant.from_config(plant_cfg)
    channel = f"{cfg['can']['channel']}-{uuid.uuid4().hex[:8]}"  # private virtual channel per run
    buslog = None
    bus_kw = {}
    if can_log is not None:
        from io_adapters.can.buslog import BusLogger
        buslog = BusLogger(can_log, interface, channel)
        bus_kw = {"preserve_timestamps": True}
    node = CanPlantNode(open_bus(interface, channel, cfg["can"]["bitrate"], **bus_kw), plant_cfg,
                        codec=FrameCodec(control_rate_hz=rate), plant=plant, plc_stop=plc_stop)
    holder = {}
    io = CanServiceIO(open_bus(interface, channel, cfg["can"]["bitrate"], **bus_kw), rate, cfg["actuator"]["Imax"],
                      cfg["interlock"]["e2e_error_limit"], cfg["interlock"]["e2e_window_s"], cfg["interlock"]["rtr_limit"],
                      cfg["interlock"]["rtr_window_s"], cfg["interlock"]["input_timeout_s"])
    say(f"start-up [2/3] control period: input checks, driver-lag bank, observer, law, interlock "
        f"({time.perf_counter() - t0:.1f} s)")
    service = HoistService(cfg, io, lambda: holder["c"].now())
    comp = (components(service, node, plant) if components is not None
            else DemoComponents(service, node, period, nrec))
    holder["c"] = comp
    clock = MonotonicClock() if realtime else SimulatedClock()
    tap = open_tap(cfg, service, force=True, warn=warn) if telemetry else None
    loop = ControlLoop(with_publish(comp, tap), clock=clock, config=LoopConfig(rate_hz=rate))
    service.attach_loop(loop)  # overrun-burst check
    if tap is not None:
        tap.bind(loop)  # stop hook: final event, drain, close (the liveliness token goes away)
    say(f"start-up [3/3] plant kernel ({time.perf_counter() - t0:.1f} s)")
    node.advance(0.0)  # compiles the plant kernel (zero steps) before the real-time loop starts
    say(f"start-up: kernels ready in {time.perf_counter() - t0:.1f} s")
    rt, report = None, []
    if realtime:
        # the loop shares the process with the telemetry publisher thread: the GIL hand-over of
        # hoistctl run (service.rt_gil_switch_us, docs/runtime.md). A cyclic collection of the start-up
        # heap costs ~60 ms, 30 periods: frozen, as the service's is
        us = cfg["service"]["rt_gil_switch_us"]
        fifo = rt_priority is not None
        rt = RealtimeSetup(priority=rt_priority, lock_memory=fifo, timer_slack_ns=1, dma_latency_us=None,
                           freeze_gc=True, gc_disable=gc_disable, gil_switch_s=us / 1e6 if us > 0 else None,
                           fair_slice_us=cfg["service"]["rt_fair_slice_us"] or None)
        report = rt.apply()
        if fifo:
            report += promote_helper_threads(cfg["service"]["rt_helper_priority"])
        for step, ok, detail in report:
            if not ok:
                say(f"real-time set-up: {step} not applied: {detail}")
    return Demo(plant, node, io, service, comp, loop, tap, rt, buslog, report)


def run_demo(cfg: Config, seconds: float | None = None, realtime: bool = True, status=None, telemetry: bool = True,
             warn=None, can_log=None, plant_cfg: Config | None = None, inject_fault: tuple | None = None,
             open_loop: tuple | None = None, plc_stop: bool = True, announce=None, duty=None, rest_s: float = 2.0,
             idle_s: float = 2.0, rt_priority: int | None = None) -> dict:
    """Run the demo; returns {"run": RUN (results schema, true plant series), "loop": {...}, "verdict": {...},
    ...}. ``telemetry``: publish over Zenoh per ``[telemetry]`` (even if not ``enabled``: the demo is watched);
    ``can_log``: log the bus to this file (``"can_log"`` then holds the logger's counters); ``plant_cfg``:
    the simulated plant's configuration (default ``cfg``); ``inject_fault``: (t [s], reason code) latches
    FAULT with that reason at the period of t; ``open_loop``: (I1, I2) [A] commanded instead of the law;
    ``plc_stop``: the PLC stops on a trip signal. The trip (its direction and payload are ``plant_cfg``'s)
    starts after ``idle_s`` at rest, in which the service measures the load its gates follow (``seconds``
    and the fault time count from the trip's start). ``duty``: a list of controller/bench/duty.py Trip
    (two or more): controller/bench/duty_run.py runs them one after the other, ``idle_s`` at rest before
    each and ``rest_s`` after each, with per-trip results (``"trips"``; ``seconds`` does not apply).
    ``rt_priority``: the real-time set-up of build_demo (``"rt_setup"``: what was applied)."""
    rate = cfg["service"]["control_rate_hz"]
    period = 1.0 / rate
    plant_cfg = cfg if plant_cfg is None else plant_cfg
    if not (rest_s >= 0.0 and idle_s >= 0.0):
        raise ValueError(f"rest_s = {rest_s!r}, idle_s = {idle_s!r}: must be >= 0 s")
    if duty is not None and len(duty) > 1:
        from controller.bench.duty_run import run_duty
        return run_duty(cfg, plant_cfg, duty, realtime=realtime, status=status, telemetry=telemetry, warn=warn,
                        can_log=can_log, rest_s=rest_s, idle_s=idle_s, plc_stop=plc_stop, announce=announce,
                        rt_priority=rt_priority)
    tf = Plant.from_config(plant_cfg).profile.tf if seconds is None else float(seconds)
    idle_n = int(round(idle_s / period))
    ncycles = idle_n + int(round(tf / period))
    demo = build_demo(cfg, realtime=realtime, telemetry=telemetry, warn=warn, nrec=ncycles + 1, can_log=can_log,
                      plant_cfg=plant_cfg, plc_stop=plc_stop, announce=announce, rt_priority=rt_priority)
    plant, node, io, service, comp, loop, tap = (demo.plant, demo.node, demo.io, demo.service, demo.comp, demo.loop,
                                                 demo.tap)
    node.new_trip(idle_n * period)   # at rest first: the service measures the load (controller/service/rest_load.py)
    table = service.advisory.table
    max_cycles = ncycles
    if table is not None and seconds is None:
        # the advisory may reduce a_h to the table's lowest level: room for the longest trip, and a stop at the
        # end of the trip the PLC really runs
        nrun = int(round(plant.profile.with_acceleration(min(table.levels["a_h"])).tf / period))
        max_cycles = idle_n + max(nrun, ncycles - idle_n)
        comp.rec = np.zeros((max_cycles + 1, gk.N_REC))
        comp.nrec = max_cycles + 1
    # the run ends with the plant's periods (an overrun skips cycles, not the hoist's time); max_cycles bounds
    comp.idle_n, comp.end_k, comp.request_stop = idle_n, ncycles, loop.request_stop
    if inject_fault is not None:
        comp.inject_k, comp.inject_reason = idle_n + int(round(inject_fault[0] / period)), int(inject_fault[1])
    service.open_loop = None if open_loop is None else (float(open_loop[0]), float(open_loop[1]))
    if status is not None:
        loop.set_status(lambda text: status(f"t {comp.now():6.2f} s  {service.status_line()}  {text}"),
                        int(cfg["service"]["status_period_s"] * 1e9), formatter=lambda snap: _loop_brief(snap))
    loop.configure()
    loop.activate()
    t0 = time.perf_counter()
    try:
        reason = loop.run(max_cycles=max_cycles)
    finally:
        demo.close()
    wall = time.perf_counter() - t0
    snap = loop.stats_snapshot()
    rec = comp.rec[:min(comp.p + 1, comp.nrec)]
    rec = rec[rec[:, gk.R_T] >= 0.0]   # the trip; the rest before it is not part of the indices
    t = rec[:, gk.R_T]
    stage = node.trip_profile.stage(t)   # the profile the PLC ran (the advisory may have reduced a_h)
    ind = performance_indices(t, rec[:, gk.R_ETA], rec[:, gk.R_ETAT], rec[:, gk.R_DTD], stage, plant.eta_max)
    ind["wall_s"] = wall
    loop_block = _loop_block(snap, rate)
    # the verdict judges the true plant eta over the recorded trip (the indices' samples, [0, tf))
    eta_c = np.abs(rec[:-1, gk.R_ETA]) if len(rec) > 1 else np.abs(rec[:, gk.R_ETA])
    kmax = int(np.argmax(eta_c)) if eta_c.size else 0
    il = service.interlock
    v = verdict(ind["J_eta_max"], float(t[kmax]) if t.size else 0.0, plant.eta_max, service.transition_log, il.state,
                il.reason, snap.get("overruns"), injected=() if inject_fault is None else (inject_fault[1],),
                t_departure=idle_n * period)   # one clock in the verdict: the trip's (the plant record's)
    v["skipped_periods"] = snap.get("skipped_periods")
    v["plc_stop_t"] = node.plc_stop_t
    v["plc_held_s"] = node.plc_held_periods * period   # the departure held for a trip signal
    if not realtime:  # a simulated clock measures simulated time: no timing figures
        for k in loop_block:
            if k.endswith("_us"):
                loop_block[k] = None
    return {"run": run_entry(ind), "loop": loop_block, "stop_reason": reason, "cycles": comp.k, "periods": comp.p + 1,
            "realtime": realtime, "rt_setup": rt_setup_doc(demo.rt_report),
            "direction": plant.profile.direction_text, "payload_kg": payload_kg(plant_cfg), "idle_s": idle_n * period,
            "interlock": {"state": service.interlock.name, "transitions": service.interlock.transitions,
                          "limits": load_limits(service)},
            "advisory": dict(service.advisory.as_dict(), plc=node.plc_adv.as_dict()),
            "verdict": v, "driver_lag": service.lag.estimate(),
            "io": io.stats(), "strategy": cfg["service"]["strategy"], "config_hash": cfg.hash,
            "plant_config_hash": plant_cfg.hash,
            "telemetry": None if tap is None else dict(tap.publisher.counters(), key=tap.publisher.key_state),
            "can_log": None if demo.buslog is None else demo.buslog.stats()}


def rt_setup_doc(report) -> list:
    """[{step, ok, detail}] of a real-time set-up report (empty for a simulated clock)."""
    return [{"step": st, "ok": bool(ok), "detail": d} for st, ok, d in (report or ())]


def load_limits(service: HoistService) -> dict:
    """The interlock's load limits in force and the load at rest they follow (controller/service/rest_load.py)."""
    il, rest = service.interlock, service.rest
    return {"w_rest_kN": rest.w_rest / 1e3, "payload_measured_kg": rest.payload_measured_kg,
            "payload_declared_kg": None if rest.payload_declared_kg != rest.payload_declared_kg
            else rest.payload_declared_kg,
            "min_total_load_kN": il.gate_now / 1e3, "slack_rope_kN": il.slack_now / 1e3,
            "tight_rope_kN": il.tight_now / 1e3}


def _us(ns):
    return None if ns is None else ns / 1e3


def _loop_block(snap: dict, rate: float) -> dict:
    wl = snap.get("wake_latency") or {}
    st = snap.get("step") or {}
    return {"rate_hz": rate, "overruns": snap.get("overruns"), "skipped_periods": snap.get("skipped_periods"),
            "step_p50_us": st.get("p50_us"), "step_p99_us": st.get("p99_us"), "step_max_us": st.get("max_us"),
            "wake_p50_us": wl.get("p50_us"), "wake_p99_us": wl.get("p99_us"), "wake_max_us": wl.get("max_us")}


def _loop_brief(snap: dict) -> str:
    st = snap.get("step") or {}
    return f"step p99 {st.get('p99_us') or 0:.0f} us  overruns {snap.get('overruns', 0)}"
