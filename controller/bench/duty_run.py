"""`hoistctl demo --duty up:25000,down:0,...`: a duty cycle through the service, one trip after the other
(controller/bench/duty.py has the syntax). The composition is the demo's; the components are the soak's
(controller/bench/soak.py ``SoakComponents``) over one prebuilt plant per trip: each trip starts after
``idle_s`` at rest (where the service measures the load its gates follow), rests ``rest_s`` after its
end, and the next trip's plant (direction, payload) takes over at the next ``new_trip``. Per trip: the
direction, payload, J_eta_max / Ms / Tv, the interlock's worst state and reason from the departure on
and the load limits in force. As on a HIL bench and in the soak, a FAULT whose cause has cleared
re-arms at the next rest, so each trip gets its own verdict. Not RT-safe (bench).
"""
from __future__ import annotations

import time

import numpy as np

from controller.config import Config
from plant_sim.model import galerkin as gk
from plant_sim.sim.engine import Plant

from controller.bench.demo import _loop_block, _loop_brief, build_demo, load_limits, rt_setup_doc
from controller.bench.duty import trip_config
from controller.bench.soak import SoakComponents, refused_summary, trip_summary

__all__ = ["run_duty"]


def run_duty(cfg: Config, plant_cfg: Config, duty, realtime: bool = True, status=None, telemetry: bool = True,
             warn=None, can_log=None, rest_s: float = 2.0, idle_s: float = 2.0, plc_stop: bool = True,
             announce=None, rt_priority: int | None = None) -> dict:
    """Run the trips of ``duty`` (controller/bench/duty.py Trip) against plants from ``plant_cfg``; the
    service runs on ``cfg``. Returns the demo's report with ``"duty"`` and per-trip ``"trips"``; ``"run"``
    is the entry of the trip with the largest J_eta_max."""
    rate = cfg["service"]["control_rate_hz"]
    period = 1.0 / rate
    cfgs = [trip_config(plant_cfg, t) for t in duty]
    plants = [Plant.from_config(c) for c in cfgs]
    trip_n = int(round(plants[0].profile.tf / period))
    rest_n, idle_n = int(round(rest_s / period)), int(round(idle_s / period))
    hold_n = rest_n   # a refused trip is held at the station as long as a rest, then the cycle goes on
    finished = {}

    class DutyComponents(SoakComponents):
        def after_write(self):
            super().after_write()
            done = self.take_finished_trip()
            if done is not None:
                finished[done[0]] = done[1].copy()   # a bench: the copy at a trip's end is not on a hoist's loop

    box = {}
    demo = build_demo(cfg, realtime=realtime, telemetry=telemetry, warn=warn, can_log=can_log, plant_cfg=cfgs[0],
                      plc_stop=plc_stop, announce=announce, rt_priority=rt_priority,
                      components=lambda service, node, plant: box.setdefault("comp", DutyComponents(
                          service, node, period, trip_n, rest_n, idle_n, plants=plants, hold_cycles=hold_n,
                          max_trips=len(duty))))
    comp, loop, service = demo.comp, demo.loop, demo.service
    comp.on_done = loop.request_stop
    table = service.advisory.table
    longest = trip_n
    if table is not None:
        # the advisory may reduce a_h to the table's lowest level: room for the longest trip
        longest = max(trip_n, *(int(round(p.profile.with_acceleration(min(table.levels["a_h"])).tf / period))
                                for p in plants))
        comp.rec = np.zeros((longest + 1, gk.N_REC))
        comp._spare = np.zeros_like(comp.rec)
    service.rearm_any_fault = True
    if status is not None:
        loop.set_status(lambda text: status(f"t {comp.now():6.2f} s  {service.status_line()}  {text}"),
                        int(cfg["service"]["status_period_s"] * 1e9), formatter=lambda snap: _loop_brief(snap))
    # a bound: every trip at its longest, or held, and rested; the cycle stops itself after its last trip
    ncycles = len(duty) * (idle_n + max(longest, hold_n) + rest_n + 2) + 1
    loop.configure()
    loop.activate()
    t0 = time.perf_counter()
    try:
        reason = loop.run(max_cycles=ncycles)
    finally:
        demo.close()
    wall = time.perf_counter() - t0
    snap = loop.stats_snapshot()
    logs = {x["trip"]: x for x in comp.trip_log}
    trips = []
    for i in range(len(duty)):
        n, log = i + 1, logs.get(i + 1)
        if n in finished:
            trips.append(trip_summary(i, finished[n], plants[i], cfgs[i], log))
        elif log is not None and log.get("refused_s") is not None:
            trips.append(refused_summary(i, plants[i], cfgs[i], log))
    loop_block = _loop_block(snap, rate)
    if not realtime:   # a simulated clock measures simulated time: no timing figures
        for k in loop_block:
            if k.endswith("_us"):
                loop_block[k] = None
    ran = [t for t in trips if not t.get("refused")]
    worst = max(ran, key=lambda t: t["J_eta_max"]) if ran else None
    il = service.interlock
    return {"run": None if worst is None else worst["run"], "loop": loop_block, "stop_reason": reason,
            "cycles": comp.k, "periods": comp.p + 1, "realtime": realtime, "rt_setup": rt_setup_doc(demo.rt_report),
            "wall_s": wall, "rest_s": rest_n * period,
            "idle_s": idle_n * period, "duty": [t.as_dict(plant_cfg) for t in duty],
            "direction": duty[0].direction, "payload_kg": duty[0].payload(plant_cfg),
            "trips": [{k: v for k, v in t.items() if k != "run"} for t in trips],
            "interlock": {"state": il.name, "transitions": il.transitions, "limits": load_limits(service)},
            "io": demo.io.stats(), "strategy": cfg["service"]["strategy"], "config_hash": cfg.hash,
            "plant_config_hash": plant_cfg.hash,
            "telemetry": None if demo.tap is None else dict(demo.tap.publisher.counters(), key=demo.tap.publisher.key_state),
            "can_log": None if demo.buslog is None else demo.buslog.stats()}
