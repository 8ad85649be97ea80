"""`hoistctl soak --minutes N`: the service, the CAN-attached plant and telemetry for N minutes in real time.

What a soak must show before a release: memory does not grow, the loop keeps its period, nothing faults
that should not, and telemetry keeps up. The composition is the demo's (service + CanPlantNode over an
in-process python-can `virtual` bus + Zenoh publisher on the configured loopback endpoint), run for
back-to-back hoisting trips: when a trip has ended and the conveyance has rested `rest_s` at the top
(PLC phase STOPPED), the simulated plant is back at the loading station (node.new_trip(): at rest at l0,
drivers and bus untouched), rests `idle_s` there (IDLE) and starts the next trip. The service is never restarted or reset by the
harness; it sees what it would see on a hoist (see HoistService: a new trip re-initialises the
estimator at the IDLE that follows a STOPPED).

Sampled every `sample_s` by a separate thread (never by the loop): resident set size (/proc/self/statm),
loop cycles, overruns, skipped periods, interlock state; at the end: per-trip figures of merit (J_eta_max,
Tv), interlock transitions by state/reason, input-fault counters, telemetry counters (published,
dropped), RSS growth and the RSS slope after warm-up (least squares over the last half of the samples,
kB/min: what a months-long run would grow by), and the same slope less the harness's own per-trip records
(``harness_kb`` per sample, ``slope_after_warmup_less_harness``). The harness's own records are bounded so that they do
not show up as the service's growth: the last MAX_SAMPLES samples and the last MAX_TRIPS trips are kept
(the counts of all are reported). Not RT-safe (set-up and reporting); the loop itself is the service's.
"""
from __future__ import annotations

import os
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np

from plant_sim.model import galerkin as gk
from controller.config import Config
from plant_sim.sim.indices import performance_indices

from controller.bench.demo import DemoComponents, build_demo, load_limits
from controller.service.verdict import verdict
from controller.safety.events import EventLog
from controller.safety.interlock import REASON_NAMES, STATE_NAMES
from io_adapters.states import InterlockState
from plant_sim.config.loads import payload_kg
from plant_sim.sim.engine import Plant
from plant_sim.sim.output import run_entry

PAGE_KB = os.sysconf("SC_PAGE_SIZE") // 1024
#: samples kept for the report (2 h at the default 10 s); older ones are dropped, all are counted
MAX_SAMPLES = 720
#: per-trip figures kept for the report; older trips are dropped, all are counted
MAX_TRIPS = 200


def rss_slope_kb_per_min(samples, fraction: float = 0.5) -> dict:
    """RSS slope [kB/min] by least squares over the last `fraction` of `samples` (dicts with t_s, rss_kb):
    after warm-up (start-up allocations, first trips) the part that says whether memory keeps growing.
    None when fewer than 3 samples fall in the window. Not RT-safe."""
    pts = [(s["t_s"], s["rss_kb"]) for s in samples]
    if not pts:
        return {"kb_per_min": None, "window_s": 0.0, "n": 0}
    t_end = pts[-1][0]
    t_from = pts[0][0] + (t_end - pts[0][0]) * (1.0 - fraction)
    win = [(t, r) for t, r in pts if t >= t_from]
    if len(win) < 3:
        return {"kb_per_min": None, "window_s": round(t_end - t_from, 3), "n": len(win)}
    t = np.array([w[0] for w in win]) / 60.0
    r = np.array([w[1] for w in win], dtype=float)
    # slope of the least-squares line r = a + b t, b = cov(t, r) / var(t)
    b = float(np.sum((t - t.mean()) * (r - r.mean())) / np.sum((t - t.mean()) ** 2))
    return {"kb_per_min": round(b, 3), "window_s": round((t[-1] - t[0]) * 60.0, 3), "n": len(win)}


def deep_size_kb(obj) -> float:
    """Memory held by ``obj`` and everything it refers to through dicts, lists, tuples and deques [kB]
    (sys.getsizeof summed; numpy arrays count their buffers). Not RT-safe."""
    seen = set()
    stack = [obj]
    total = 0
    while stack:
        o = stack.pop()
        if id(o) in seen:
            continue
        seen.add(id(o))
        total += o.nbytes if isinstance(o, np.ndarray) else sys.getsizeof(o)
        if isinstance(o, dict):
            stack.extend(o.keys())
            stack.extend(o.values())
        elif isinstance(o, (list, tuple, deque, set)):
            stack.extend(o)
    return total / 1024.0


def rss_kb() -> int:
    """Resident set size of this process [kB] (Linux /proc/self/statm). Not RT-safe (file read)."""
    with open("/proc/self/statm", "rb") as f:
        return int(f.read().split()[1]) * PAGE_KB


class SoakComponents(DemoComponents):
    """DemoComponents over repeated trips; keeps one trip of the true plant series for its indices.

    Trip sequence: the trip (``trip_cycles`` periods), the rest at the top (``rest_cycles``, PLC phase
    STOPPED), then ``node.new_trip(idle)``: the plant is back at the loading station and rests
    ``idle_cycles`` periods (PLC phase IDLE) before the next trip starts. The trip record is double
    buffered: a finished trip is handed to the sampler thread and the next one fills the other buffer,
    so the loop never copies it (one view per finished trip). RT-safe phases (new_trip copies a kept rest
    state).

    The PLC obeys the pre-trip advisory (plant_sim/hil/plc_advisory.py): a reduced trip runs longer, so the
    present trip's length is taken from the profile the PLC departed with (``record_cycles``: room for the
    longest); a refused trip is held ``hold_cycles`` at the station, recorded (``trips_refused``, its
    ``trip_log`` entry) and the cycle goes on with the next trip. ``max_trips``: after that many trips (run
    or refused, and rested) ``on_done`` is called instead of starting another.

    A duty cycle (``plants``: one prebuilt Plant per trip of the cycle, repeated) swaps the node's plant
    at each new trip (another direction or payload; its rest state is built then, between trips) and
    starts the first trip after ``idle_cycles`` at rest too, so the service measures the load at rest
    before every trip. ``trip_log`` holds, per started trip, the interlock's worst state and reason from
    the departure on and the load limits in force at the departure (``_limits``)."""

    def __init__(self, service, node, period: float, trip_cycles: int, rest_cycles: int, idle_cycles: int = 0,
                 plants=None, record_cycles: int | None = None, hold_cycles: int | None = None,
                 max_trips: int | None = None, on_done=None) -> None:
        super().__init__(service, node, period, max(trip_cycles, record_cycles or 0) + 1)
        self.trip_cycles = trip_cycles
        self._trip_n = trip_cycles   # the present trip's length [periods]: the PLC's profile, set at departure
        self.rest_cycles = rest_cycles
        self.hold_cycles = rest_cycles if hold_cycles is None else hold_cycles
        self.max_trips = max_trips
        self.on_done = on_done
        self._done = False
        self._departed = False
        self.idle_s = idle_cycles * period
        self.plants = list(plants) if plants else None
        self.trips_started = 0
        self.trip_results: deque[dict] = deque(maxlen=MAX_TRIPS)   # the harness's records are bounded too
        self.trips_reported = 0
        self.trips_refused = 0
        self.trip_log: deque[dict] = deque(maxlen=MAX_TRIPS)
        self._pending = None     # (trip number, finished trip record), reduced to indices off the loop
        self._spare = np.zeros_like(self.rec)
        if self.plants is not None:
            node.new_trip(self.idle_s, self.plants[0])

    def _next_plant(self):
        return None if self.plants is None else self.plants[self.trips_started % len(self.plants)]

    def after_write(self) -> None:
        super().after_write()
        if not self.trip_log or self.trip_log[-1]["trip"] < self.trips_started:
            # a new trip (allocates one small dict per trip, at its start)
            self.trip_log.append({"trip": self.trips_started, "worst": 0, "worst_reason": 0, "limits": None,
                                  "advisory": None, "profile": None})
        log = self.trip_log[-1]
        il = self.service.interlock
        node = self.node
        if node.trip_time > 0.0:
            # from the departure on: the start-up and the rest before the trip are not the trip's verdict
            if InterlockState(il.state).severity > InterlockState(log["worst"]).severity:
                log["worst"], log["worst_reason"] = int(il.state), int(il.reason)
            if log["limits"] is None:
                log["limits"] = load_limits(self.service)   # latched: they follow the load only at rest
                log["advisory"] = node.plc_adv.as_dict()    # what the PLC obeyed at the departure
                log["profile"] = node.trip_profile

    def read(self) -> None:
        if self.k == 0:
            self.trips_started = 1
        self.advance_plant()
        self.service.read()

    def after_step(self) -> None:
        if self._done:
            return   # the cycle's last trip has rested: the loop stops at the end of this cycle
        node = self.node
        j = int(round(node.trip_time / self.period))   # periods since the present trip started (< 0: idle)
        adv = node.plc_adv
        if adv.decided and not self._departed:
            # the PLC has departed with the profile it obeyed (the advisory may have reduced a_h: longer)
            self._departed = True
            self._trip_n = min(int(round(node.trip_profile.tf / self.period)), self.rec.shape[0] - 1)
        n = self._trip_n
        if 0 <= j <= n and not adv.refused:
            self.rec[j] = node.sample
            if j == n:
                # hand the finished record over (the sampler reads it within one sample period; the next
                # trip is at least a trip long) and record the next trip into the other buffer
                self._pending = (self.trips_started, self.rec[:n + 1])
                self.rec, self._spare = self._spare, self.rec
        elif j >= n + self.rest_cycles:
            self._next_trip()
        if adv.refused and adv.refusals >= self.hold_cycles:
            # refused (the advisory, or no answer where one is required): the winder does not run it; held
            # hold_cycles at the station, recorded, and the cycle goes on with its next trip
            log = self.trip_log[-1] if self.trip_log else None
            if log is not None and log["trip"] == self.trips_started:
                log["advisory"] = adv.as_dict()
                log["refused_s"] = adv.refusals * self.period
            self.trips_refused += 1
            self._next_trip()

    def _next_trip(self) -> None:
        if self.max_trips is not None and self.trips_started >= self.max_trips:
            self._done = True
            if self.on_done is not None:
                self.on_done()   # every trip of the cycle has run or been refused, and rested
            return
        self.node.new_trip(self.idle_s, self._next_plant())   # this period's frames are sent; the next ones are the new trip's
        self.trips_started += 1
        self._trip_n = self.trip_cycles
        self._departed = False

    def take_finished_trip(self):
        """(trip number, record) of the trip that ended last, or None; the record is a view of a buffer the
        trip after next overwrites."""
        done, self._pending = self._pending, None
        return done


def _trip_indices(rec: np.ndarray, plant) -> dict:
    t = rec[:, gk.R_T]
    ind = performance_indices(t, rec[:, gk.R_ETA], rec[:, gk.R_ETAT], rec[:, gk.R_DTD], plant.profile.stage(t),
                              plant.eta_max)
    k = int(np.argmax(np.abs(rec[:-1, gk.R_ETA]))) if len(rec) > 1 else 0
    return {"J_eta_max": float(ind["J_eta_max"]), "eta_max_at_s": float(t[k]), "Tv_s": float(ind["Tv_s"]),
            "Ms": float(ind["Ms"])}


def trip_summary(i: int, rec: np.ndarray, plant, plant_cfg, log: dict | None) -> dict:
    """Per-trip result of a duty cycle: direction, payload, J_eta_max / Ms / Tv over the profile the PLC
    ran (the advisory may have reduced a_h), the interlock's worst state and reason during the trip, the
    load limits in force and the advisory the PLC obeyed (``run``: the results-schema entry)."""
    profile = log["profile"] if log is not None and log.get("profile") is not None else plant.profile
    t = rec[:, gk.R_T]
    ind = performance_indices(t, rec[:, gk.R_ETA], rec[:, gk.R_ETAT], rec[:, gk.R_DTD], profile.stage(t),
                              plant.eta_max)
    out = {"trip": i + 1, "direction": plant.profile.direction_text, "payload_kg": payload_kg(plant_cfg),
           "a_h": profile.a_h, "tf_s": profile.tf, "recorded_s": float(t[-1]) if t.size else 0.0,
           **_trip_indices(rec, plant), "run": run_entry({**ind, "wall_s": float("nan")})}
    if log is not None:
        out["interlock_worst"] = f"{STATE_NAMES[log['worst']]}/{REASON_NAMES[log['worst_reason']]}"
        out["limits"] = log["limits"]
        out["advisory"] = log.get("advisory")
    return out


def refused_summary(i: int, plant, plant_cfg, log: dict | None) -> dict:
    """A trip the PLC did not run (refused by the advisory): direction, payload, the answer and how long the
    conveyance was held at the station; no figures of merit (nothing moved)."""
    return {"trip": i + 1, "direction": plant.profile.direction_text, "payload_kg": payload_kg(plant_cfg),
            "refused": True, "advisory": None if log is None else log.get("advisory"),
            "held_s": None if log is None else log.get("refused_s")}


def run_soak(cfg: Config, minutes: float, rest_s: float = 5.0, sample_s: float = 10.0, telemetry: bool = True,
             progress=None, warn=None, events_dir=None, idle_s: float = 5.0, plant_cfg: Config | None = None,
             duty=None) -> dict:
    """Run the soak for `minutes` of wall time against the plant of `plant_cfg` (default `cfg`); returns the
    report dict (see module docstring). ``duty``: a list of controller/bench/duty.py Trip repeated for the
    whole soak (default: the plant configuration's trip)."""
    from controller.bench.duty import single_trip, trip_config

    if not minutes > 0:
        raise ValueError(f"minutes = {minutes}: must be > 0")
    if not rest_s >= 0:
        raise ValueError(f"rest_s = {rest_s}: must be >= 0")
    if not idle_s >= 0:
        raise ValueError(f"idle_s = {idle_s}: must be >= 0")
    rate = cfg["service"]["control_rate_hz"]
    period = 1.0 / rate
    plant_cfg = cfg if plant_cfg is None else plant_cfg
    duty = list(duty) if duty else single_trip(plant_cfg, None, None)
    cfgs = [trip_config(plant_cfg, t) for t in duty]
    plants = [Plant.from_config(c) for c in cfgs]
    # a soak of hours keeps the cyclic collector on (for the objects made since the start-up freeze)
    demo = build_demo(cfg, realtime=True, telemetry=telemetry, warn=warn, gc_disable=False,
                      components=lambda service, node, plant: SoakComponents(
                          service, node, period, int(round(plant.profile.tf / period)), int(round(rest_s / period)),
                          int(round(idle_s / period)), plants=plants if len(plants) > 1 else None),
                      plant_cfg=cfgs[0])
    comp, loop, service, tap = demo.comp, demo.loop, demo.service, demo.tap
    samples: deque[dict] = deque(maxlen=MAX_SAMPLES)
    taken = [0]
    done = threading.Event()

    # the service's own event log (fsync per event, as deployed) also soaks; a sink counts transitions
    log_dir = Path(events_dir) if events_dir is not None else Path(tempfile.mkdtemp(prefix="hoist-soak-"))
    events = EventLog(log_dir / "events.jsonl", config_hash=cfg.hash).start()
    by_reason: dict[str, int] = {}

    def count(rec: dict) -> None:
        if rec.get("kind") == "transition":
            key = f"{rec.get('state')}/{rec.get('reason')}"
            by_reason[key] = by_reason.get(key, 0) + 1

    events.add_sink(count)
    service.events = events
    # as on a HIL bench: a FAULT whose cause has cleared re-arms (counted in by_reason), so one overrun
    # burst on a loaded machine does not leave the rest of the soak in fail-safe
    service.rearm_any_fault = True

    def sample() -> None:
        il = service.interlock
        # the harness's own per-trip records (bounded by MAX_TRIPS), so that the service's growth can be told apart
        # (copied first: list() of a deque and dict() of a dict are single C calls, atomic against the loop thread)
        logs = [dict(x) for x in list(comp.trip_log)]
        for x in logs:
            x.pop("profile", None)   # shared with the plant, not the harness's
        harness = deep_size_kb([list(comp.trip_results), logs])
        samples.append({"t_s": round(time.monotonic() - t_start, 3), "rss_kb": rss_kb(),
                        "harness_kb": round(harness, 1), "cycles": loop.cycles,
                        "overruns": loop.overruns, "skipped_periods": loop.skipped_periods,
                        "trips": comp.trips_started, "interlock": il.name, "reason": REASON_NAMES[il.reason]})
        taken[0] += 1
        done = comp.take_finished_trip()
        if done is not None:
            n, rec = done
            i = n - 1
            comp.trips_reported += 1
            log = next((x for x in reversed(comp.trip_log) if x["trip"] == n), None)
            summary = trip_summary(i, rec, plants[i % len(plants)], cfgs[i % len(cfgs)], log)
            del summary["run"]
            comp.trip_results.append(summary)
        if progress is not None:
            progress(samples[-1])

    duration = minutes * 60.0

    def sampler() -> None:
        # samples every sample_s and stops the loop at the wall-clock duration (request_stop only sets a
        # flag: the loop stops in order at the end of its cycle)
        sample()
        next_sample = sample_s
        while True:
            elapsed = time.monotonic() - t_start
            if elapsed >= duration:
                sample()              # the state the run ended in, before the orderly stop
                service.note_stop()   # the stop is recorded as in deployment (event log: stop, R_SHUTDOWN)
                loop.request_stop()
                return
            if done.wait(min(next_sample, duration) - elapsed):
                return
            if time.monotonic() - t_start >= next_sample:
                sample()
                next_sample += sample_s

    th = threading.Thread(target=sampler, name="soak-sampler", daemon=True)
    loop.configure()
    loop.activate()
    t_start = time.monotonic()
    th.start()
    try:
        reason = loop.run()
    finally:
        done.set()
        th.join(timeout=5.0)
        demo.close()
        events.close()
    final = samples[-1] if samples else {"interlock": service.interlock.name, "reason": "none"}
    snap = loop.stats_snapshot()
    rss = [s["rss_kb"] for s in samples]
    # growth after warm-up: the first sample holds start-up allocations; compare the second and the last
    base = rss[1] if len(rss) > 2 else rss[0]
    st = snap.get("step") or {}
    wl = snap.get("wake_latency") or {}
    trans = service.interlock.transitions
    # the verdict: the worst finished trip's true eta (the service's measured peak if none finished)
    worst = max(comp.trip_results, key=lambda tr: tr["J_eta_max"], default=None)
    peak, peak_t = ((worst["J_eta_max"], worst["eta_max_at_s"]) if worst is not None
                    else (service.eta_peak, service.eta_peak_t))
    il = service.interlock
    v = verdict(peak, peak_t, plants[0].eta_max, service.transition_log, il.state, il.reason, snap["overruns"])
    v["eta_max_trip"] = None if worst is None else worst["trip"]
    return {
        "verdict": v["verdict"], "J_eta_max": v["J_eta_max"], "eta_max_at_s": v["eta_max_at_s"],
        "eta_max_trip": v["eta_max_trip"], "failures": v["failures"], "verdict_detail": v,
        "minutes": minutes, "rate_hz": rate, "cycles": snap["cycles"], "stop_reason": reason,
        "trips_started": comp.trips_started, "trips": list(comp.trip_results), "trips_reported": comp.trips_reported,
        "trips_refused": comp.trips_refused, "rest_s": rest_s, "idle_s": idle_s,
        "direction": duty[0].direction, "payload_kg": duty[0].payload(plant_cfg),
        "duty": [t.as_dict(plant_cfg) for t in duty],
        "rss_kb": {"start": rss[0], "after_warmup": base, "end": rss[-1], "max": max(rss),
                   "growth_after_warmup": rss[-1] - base, "slope_after_warmup": rss_slope_kb_per_min(samples),
                   # RSS less the harness's bounded records: what the service itself grows by
                   "slope_after_warmup_less_harness": rss_slope_kb_per_min(
                       [{"t_s": x["t_s"], "rss_kb": x["rss_kb"] - x["harness_kb"]} for x in samples]),
                   "harness_kb_end": samples[-1]["harness_kb"] if samples else None},
        "loop": {"overruns": snap["overruns"], "skipped_periods": snap["skipped_periods"],
                 "late_wakeups": snap["late_wakeups"], "faults": snap["faults"],
                 "step_p50_us": st.get("p50_us"), "step_p99_us": st.get("p99_us"), "step_max_us": st.get("max_us"),
                 "wake_p99_us": wl.get("p99_us"), "wake_max_us": wl.get("max_us")},
        "interlock": {"state": final["interlock"], "reason": final["reason"], "transitions": trans,
                      "worst_state": v["interlock"]["worst_state"], "worst_reason": v["interlock"]["worst_reason"],
                      "worst_at_s": v["interlock"]["worst_at_s"], "transition_log": v["interlock"]["transitions"],
                      "by_reason": dict(by_reason), "after_stop": f"{service.interlock.name}/"
                                                                  f"{REASON_NAMES[service.interlock.reason]}"},
        "io": demo.io.stats(),
        "events": events.stats(),
        "telemetry": None if tap is None else tap.publisher.counters(),
        "samples": list(samples), "samples_taken": taken[0],
        "config_hash": cfg.hash,
        "plant_config_hash": plant_cfg.hash,
    }
