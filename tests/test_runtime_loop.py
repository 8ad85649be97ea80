"""The service runtime's fixed-rate loop (controller/runtime): deterministic on a SimulatedClock.

No test sleeps to synchronise; the only real-time checks are the MonotonicClock ones (a 20-cycle run at
1 kHz and a 30 ms interrupted sleep), with bounds that assert ordering, not latency.
"""
from __future__ import annotations

import gc
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from controller.runtime import (PHASES, ControlLoop, FaultPolicy, LatencyHistogram, LifecycleError, LoopComponents,
                                LoopConfig, MonotonicClock, RealtimeSetup, SimulatedClock, State, StopSignals)
from controller.runtime import rt_setup

MS = 1_000_000
US = 1_000
ROOT = Path(__file__).resolve().parent.parent


class Recorder(LoopComponents):
    """Records every call; optional simulated work per (cycle, phase) and scripted faults/actions."""

    def __init__(self, clock: SimulatedClock | None = None, work=None, fail=None, on_phase=None,
                 publish_fails=False) -> None:
        self.clock = clock
        self.work = work or {}            # {(cycle, phase): ns} or callable(cycle, phase) -> ns
        self.fail = fail or set()         # {(cycle, phase)} raising RuntimeError
        self.on_phase = on_phase          # callable(cycle, phase)
        self.publish_fails = publish_fails
        self.events: list = []
        self.cycle = -1
        self.samples: list[dict] = []
        self.updates: list[tuple[int, int]] = []   # (t_ns, periods) of every update

    def _phase(self, phase: str) -> None:
        if phase == "read":
            self.cycle += 1
        c = self.cycle
        self.events.append(phase)
        w = self.work(c, phase) if callable(self.work) else self.work.get((c, phase), 0)
        if w and self.clock is not None:
            self.clock.advance(w)
        if self.on_phase is not None:
            self.on_phase(c, phase)
        if (c, phase) in self.fail:
            raise RuntimeError(f"injected failure in {phase} at cycle {c}")

    def read(self):
        self._phase("read")

    def update(self, t_ns, periods):
        self.updates.append((t_ns, periods))
        self._phase("update")

    def enforce_limits(self):
        self._phase("limits")

    def write(self):
        self._phase("write")

    def failsafe(self):
        self.events.append("failsafe")

    def on_configure(self):
        self.events.append("on_configure")

    def on_activate(self):
        self.events.append("on_activate")

    def on_deactivate(self):
        self.events.append("on_deactivate")

    def on_error(self):
        self.events.append("on_error")


class Publishing(Recorder):
    def publish(self, sample):
        self.events.append("publish")
        self.samples.append(sample.as_dict())
        if self.publish_fails:
            raise ValueError("telemetry down")


def make_loop(comp=None, clock=None, period_ns=1 * MS, start_ns=0, **kw):
    clock = clock if clock is not None else SimulatedClock(start_ns, record=True)
    if comp is None:
        comp = Recorder(clock)
    elif comp.clock is None:
        comp.clock = clock
    loop = ControlLoop(comp, clock, LoopConfig(period_ns=period_ns, **kw))
    loop.configure()
    loop.activate()
    return loop, comp, clock


def cycles_of(events):
    """Split the event list into per-cycle lists starting at each 'read'."""
    out, cur = [], None
    for e in events:
        if e == "read":
            cur = [e]
            out.append(cur)
        elif cur is not None:
            cur.append(e)
    return out


# -- cycle order and timing ----------------------------------------------------------------------------

def test_each_cycle_runs_read_update_limits_write_then_publish_in_order():
    loop, comp, _ = make_loop(Publishing())
    assert comp.events == ["on_configure", "on_activate"]
    assert loop.run(max_cycles=3) == "max_cycles"
    body = ["read", "update", "limits", "write", "publish"]
    assert comp.events == ["on_configure", "on_activate"] + body * 3 + ["failsafe", "on_deactivate"]
    assert loop.state is State.INACTIVE and loop.cycles == 3
    assert [s["cycle"] for s in comp.samples] == [0, 1, 2]


def test_absolute_deadlines_do_not_drift_despite_varying_work_and_jitter():
    t0 = 5_000_000_123
    jitter = [((i * 37) % 50) * US for i in range(400)]
    clock = SimulatedClock(t0, wake_jitter=jitter, record=True)
    work = lambda c, ph: ((c * 7919) % 800) * US if ph == "update" else 17 * US  # noqa: E731
    loop, comp, _ = make_loop(Recorder(clock, work=work), clock)
    n = 300
    loop.run(max_cycles=n)
    assert loop.overruns == 0 and loop.skipped_periods == 0
    assert len(clock.wakes) == n - 1
    for k, (deadline, wake) in enumerate(clock.wakes, start=1):
        assert deadline == t0 + k * MS                  # on the grid: no accumulation of work or jitter
        assert wake - deadline == jitter[k - 1]
    # the k-th wake-up latency went into the histogram: max and min are exact
    assert loop.wake_latency.count == n - 1
    assert loop.wake_latency.max == max(jitter[: n - 1]) and loop.wake_latency.min == 0
    # step duration = 3 x 17 us + the update work
    assert loop.step_stat.max == 3 * 17 * US + max(work(c, "update") for c in range(n))
    assert loop.phase_stats["update"].max == max(work(c, "update") for c in range(n))


def test_long_cycle_counts_an_overrun_and_skips_whole_periods_onto_the_grid():
    clock = SimulatedClock(0, record=True)
    loop, comp, _ = make_loop(Publishing(clock, work={(5, "update"): 3_500 * US}), clock)
    loop.run(max_cycles=10)
    deadlines = [d for d, _ in clock.wakes]
    # cycle 5 starts at 5 ms, ends at 8.5 ms: deadlines 6, 7, 8 are gone; next wake on the grid at 9 ms
    assert deadlines == [k * MS for k in (1, 2, 3, 4, 5, 9, 10, 11, 12)]
    assert loop.overruns == 1 and loop.skipped_periods == 3
    assert [s["grid_index"] for s in comp.samples] == [0, 1, 2, 3, 4, 5, 9, 10, 11, 12]
    assert comp.samples[6]["overruns"] == 1 and comp.samples[6]["skipped_periods"] == 3
    assert comp.samples[6]["wake_latency_ns"] == 0
    assert loop.stats_snapshot()["overruns"] == 1


def test_update_gets_the_deadline_and_the_periods_since_the_previous_update_including_skipped_ones():
    clock = SimulatedClock(0)
    loop, comp, _ = make_loop(Recorder(clock, work={(5, "update"): 3_500 * US}), clock)
    loop.run(max_cycles=8)
    # cycle 5 overran to 8.5 ms: the next update, at the 9 ms grid point, spans 9 - 5 = 4 periods
    assert comp.updates == [(0, 1), (1 * MS, 1), (2 * MS, 1), (3 * MS, 1), (4 * MS, 1), (5 * MS, 1), (9 * MS, 4),
                            (10 * MS, 1)]
    loop.activate()
    loop.run(max_cycles=2)
    assert [p for _, p in comp.updates[-2:]] == [1, 1]   # a new run knows no earlier update: one period


def test_cycle_ending_exactly_on_a_deadline_runs_at_that_deadline():
    clock = SimulatedClock(0, record=True)
    loop, comp, _ = make_loop(Recorder(clock, work={(2, "write"): 3 * MS}), clock)
    loop.run(max_cycles=5)
    # cycle 2 ends at 5.0 ms: 3 and 4 missed (skipped 2), the grid point 5 ms is "now" -> no sleep
    assert [d for d, _ in clock.wakes] == [1 * MS, 2 * MS, 5 * MS, 6 * MS]
    assert clock.wakes[2] == (5 * MS, 5 * MS)
    assert loop.overruns == 1 and loop.skipped_periods == 2 and loop.late_wakeups == 0


def test_late_wakeup_is_counted_and_its_cycle_overruns_onto_the_grid():
    clock = SimulatedClock(0, wake_jitter=[0, 2_500 * US], record=True)
    loop, comp, _ = make_loop(Recorder(clock), clock)
    loop.run(max_cycles=5)
    # deadline 2 ms woken at 4.5 ms: that cycle starts late, 3 and 4 ms are gone, next on the grid at 5 ms
    assert [d for d, _ in clock.wakes] == [1 * MS, 2 * MS, 5 * MS, 6 * MS]
    assert loop.late_wakeups == 1 and loop.overruns == 1 and loop.skipped_periods == 2
    assert loop.wake_latency.max == 2_500 * US


def test_run_for_a_duration_stops_before_the_first_deadline_past_it():
    loop, comp, clock = make_loop()
    assert loop.run(duration_ns=10 * MS) == "duration"
    assert loop.cycles == 10 and clock.now_ns() < 10 * MS


# -- histogram --------------------------------------------------------------------------------------------

def nearest_rank(values, q):
    s = sorted(values)
    return s[max(1, math.ceil(q * len(s) / 100 - 1e-9)) - 1]


def test_histogram_percentiles_on_known_data():
    h = LatencyHistogram()
    ratio = 10 ** (1 / h.buckets_per_decade)
    nb = h.n_buckets
    assert h.p50() is None and h.snapshot_us()["max_us"] is None
    for _ in range(1000):
        h.record(50 * US)
    assert h.p50() == h.p99() == h.max == 50 * US          # all equal: exact
    h.reset()
    for _ in range(990):
        h.record(50 * US)
    for _ in range(10):
        h.record(2 * MS)
    assert 50 * US <= h.p50() <= 50 * US * ratio
    assert 50 * US <= h.p99() <= 50 * US * ratio           # rank 990 is still 50 us
    assert h.percentile(99.5) == 2 * MS == h.max            # rank 995 lands in the top bucket: clamped
    h.reset()
    values = [v * US for v in range(1, 10_001)] + [7, 12_345_678]
    for v in values:
        h.record(v)
    for q in (1, 10, 50, 90, 99, 99.9, 100):
        exact = nearest_rank(values, q)
        est = h.percentile(q)
        assert exact <= est <= max(exact * ratio + 1, h.min_ns), (q, exact, est)
    assert h.max == 12_345_678 and h.min == 7 and h.count == len(values)
    assert h.percentile(100) == h.max
    assert h.n_buckets == nb                                # preallocated: nothing grows
    h.reset()
    h.record(-5)                                            # cannot happen with an absolute sleep: counted as 0
    h.record(20 * 10**9)                                    # beyond max_ns: overflow bucket, exact max
    assert h.min == 0 and h.max == 20 * 10**9 and h.percentile(100) == 20 * 10**9
    assert h.buckets()[0] == (0, h.min_ns, 1) and h.buckets()[-1][1] is None
    with pytest.raises(ValueError):
        h.percentile(0)


# -- faults ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("phase", PHASES)
def test_phase_exception_commands_failsafe_and_enters_fault(phase):
    loop, comp, _ = make_loop(Recorder(fail={(3, phase)}))
    reason = loop.run(max_cycles=100)
    assert reason == "fault" and loop.state is State.FAULT
    cyc = cycles_of(comp.events)
    assert len(cyc) == 4
    full = ["read", "update", "limits", "write"]
    assert cyc[2] == full
    # the faulting cycle stops at the failing phase: nothing half-computed is written
    assert cyc[3][: full.index(phase) + 1] == full[: full.index(phase) + 1]
    assert cyc[3][full.index(phase) + 1:] == ["failsafe", "on_error", "failsafe"]   # fault, then stop
    assert loop.phase_errors == {p: int(p == phase) for p in PHASES}
    assert loop.faults == 1 and phase in loop.last_error and "injected" in loop.last_error
    snap = loop.stats_snapshot()
    assert snap["state"] == "FAULT" and snap["phase_errors"][phase] == 1
    json.dumps(snap)
    with pytest.raises(LifecycleError, match="FAULT"):
        loop.activate()
    assert loop.recover() is State.UNCONFIGURED
    loop.configure()
    loop.activate()
    assert loop.run(max_cycles=2) == "max_cycles"           # recovered loop runs again


def test_hold_failsafe_policy_keeps_the_timing_and_commands_failsafe_every_cycle():
    wd_calls = []
    loop, comp, clock = make_loop(Recorder(fail={(3, "update")}), fault_policy="hold_failsafe",
                                  watchdog_interval_ns=2 * MS)
    loop.set_watchdog(lambda: wd_calls.append(clock.now_ns()) or True)
    assert loop.run(max_cycles=10) == "max_cycles"
    assert loop.state is State.FAULT and loop.config.fault_policy is FaultPolicy.HOLD_FAILSAFE
    ev = comp.events[2:]
    i = ev.index("on_error")
    assert ev[: i + 1][-3:] == ["update", "failsafe", "on_error"]
    assert ev[i + 1:] == ["failsafe"] * (6 + 1)             # cycles 4..9, then the stop
    assert loop.cycles == 10 and [d for d, _ in clock.wakes] == [k * MS for k in range(1, 10)]
    assert len(wd_calls) == 5                               # the loop is alive: still kicked


def test_failsafe_and_publish_errors_are_counted_not_raised():
    class Broken(Publishing):
        def failsafe(self):
            raise OSError("bus off")

    loop, comp, _ = make_loop(Broken(fail={(1, "write")}, publish_fails=True))
    assert loop.run(max_cycles=5) == "fault"
    assert loop.failsafe_errors == 2 and loop.failsafe_calls == 0
    assert loop.publish_errors == 2                         # cycles 0 and 1
    assert loop.state is State.FAULT


def test_keyboard_interrupt_in_a_phase_still_commands_failsafe_and_stops_in_order():
    def boom(c, ph):
        if c == 2 and ph == "update":
            raise KeyboardInterrupt

    loop, comp, _ = make_loop(Recorder(on_phase=boom))
    with pytest.raises(KeyboardInterrupt):
        loop.run(max_cycles=10)
    assert comp.events[-3:] == ["update", "failsafe", "on_deactivate"]
    assert loop.state is State.INACTIVE and loop.stop_reason == "interrupted" and not loop.running


# -- stop, signals, lifecycle ------------------------------------------------------------------------------

def test_request_stop_gives_failsafe_then_deactivate_then_hooks_at_the_end_of_the_cycle():
    hooks = []
    loop, comp, clock = make_loop()
    comp.on_phase = lambda c, ph: loop.request_stop() if (c, ph) == (4, "update") else None
    loop.add_stop_hook(lambda: comp.events.append("flush"))
    loop.add_stop_hook(lambda: hooks.append(loop.state))
    assert loop.run() == "stop_requested"
    assert loop.cycles == 5
    assert comp.events[-7:] == ["read", "update", "limits", "write", "failsafe", "on_deactivate", "flush"]
    assert hooks == [State.INACTIVE] and loop.state is State.INACTIVE
    assert not loop.stop_requested and not loop.running
    loop.activate()                                          # can be run again
    assert loop.run(max_cycles=3) == "max_cycles" and loop.cycles == 8


def test_stop_requested_before_run_stops_after_one_cycle():
    loop, comp, _ = make_loop()
    loop.request_stop()
    assert loop.run() == "stop_requested" and loop.cycles == 1


def test_sigterm_drives_an_orderly_stop_and_previous_handlers_are_restored():
    prev_term, prev_int = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    loop, comp, _ = make_loop()
    comp.on_phase = lambda c, ph: os.kill(os.getpid(), signal.SIGTERM) if (c, ph) == (2, "read") else None
    with StopSignals(loop.request_stop) as sig:
        assert signal.getsignal(signal.SIGTERM) == sig._handler
        reason = loop.run(max_cycles=50)
    assert reason == "stop_requested" and loop.cycles == 3 and sig.received == [signal.SIGTERM]
    assert comp.events[-2:] == ["failsafe", "on_deactivate"]
    assert signal.getsignal(signal.SIGTERM) == prev_term and signal.getsignal(signal.SIGINT) == prev_int


def test_signal_handlers_can_only_be_installed_from_the_main_thread():
    err = []

    def worker():
        try:
            StopSignals(lambda: None).install()
        except RuntimeError as exc:
            err.append(str(exc))

    t = threading.Thread(target=worker)
    t.start()
    t.join()
    assert err and "main thread" in err[0]


def test_invalid_lifecycle_transitions_name_state_and_transition():
    comp = Recorder()
    loop = ControlLoop(comp, SimulatedClock(), period_ns=MS)
    assert loop.state is State.UNCONFIGURED
    with pytest.raises(LifecycleError) as ei:
        loop.activate()
    msg = str(ei.value)
    assert "'activate'" in msg and "UNCONFIGURED" in msg and "configure" in msg
    assert ei.value.state is State.UNCONFIGURED and ei.value.transition == "activate"
    with pytest.raises(LifecycleError, match="'run'.*UNCONFIGURED"):
        loop.run(max_cycles=1)
    with pytest.raises(LifecycleError, match="'deactivate' from state UNCONFIGURED"):
        loop.deactivate()
    loop.configure()
    with pytest.raises(LifecycleError, match="'configure' from state INACTIVE"):
        loop.configure()
    with pytest.raises(LifecycleError, match="INACTIVE"):
        loop.run(max_cycles=1)
    loop.activate()
    # lifecycle calls from inside a running cycle are refused (and, being an exception in a phase, fault it)
    seen = []

    def meddle(c, ph):
        if (c, ph) == (1, "update"):
            try:
                loop.deactivate()
            except LifecycleError as exc:
                seen.append(str(exc))

    comp.on_phase = meddle
    assert loop.run(max_cycles=3) == "max_cycles"
    assert seen and "running" in seen[0] and "request_stop" in seen[0]
    assert loop.shutdown() is State.FINALIZED
    for t in ("configure", "activate", "deactivate", "cleanup", "shutdown", "recover"):
        with pytest.raises(LifecycleError, match=f"'{t}' from state FINALIZED.*terminal"):
            getattr(loop, t)()


def test_a_refusing_or_raising_lifecycle_callback():
    class Refuses(Recorder):
        def on_activate(self):
            return False

    class Raises(Recorder):
        def on_configure(self):
            raise IOError("no CAN interface")

    loop = ControlLoop(Refuses(), SimulatedClock(), period_ns=MS)
    loop.configure()
    with pytest.raises(LifecycleError, match="refused"):
        loop.activate()
    assert loop.state is State.INACTIVE
    comp = Raises()
    loop = ControlLoop(comp, SimulatedClock(), period_ns=MS)
    with pytest.raises(LifecycleError, match="no CAN interface"):
        loop.configure()
    assert loop.state is State.FAULT and "failsafe" in comp.events


# -- watchdog and status ------------------------------------------------------------------------------------

def test_watchdog_is_called_from_the_loop_at_its_interval():
    loop, comp, clock = make_loop(watchdog_interval_ns=10 * MS)
    kicks = []
    loop.set_watchdog(lambda: kicks.append(clock.now_ns()) or True)
    loop.run(max_cycles=50)
    assert kicks == [k * MS for k in (0, 10, 20, 30, 40)]
    assert loop.stats_snapshot()["watchdog"]["calls"] == 5


def test_watchdog_is_not_called_while_the_loop_stalls():
    clock = SimulatedClock(0, record=True)
    comp = Recorder(clock, work={(12, "update"): 35 * MS})
    loop, comp, _ = make_loop(comp, clock, watchdog_interval_ns=10 * MS)
    kicks = []
    loop.set_watchdog(lambda: kicks.append(clock.now_ns()) or True)
    loop.run(max_cycles=40)
    # cycle 12 runs from 12 ms to 47 ms (its deadline, 12 ms, is before the 20 ms kick): no kick in
    # between; the next comes from the first cycle after the stall (on the grid point 47 ms)
    assert kicks[:2] == [0, 10 * MS]
    assert not [t for t in kicks if 10 * MS < t < 47 * MS]
    assert kicks[2] == 47 * MS and kicks[3] == 57 * MS     # re-phased after the stall: no burst of kicks
    gaps = [b - a for a, b in zip(kicks, kicks[1:])]
    assert max(gaps) == 37 * MS > 2 * 10 * MS                # WATCHDOG_USEC = 2 x interval would trip
    assert loop.stats_snapshot()["watchdog"]["max_gap_ms"] == 37.0
    assert loop.overruns == 1 and loop.skipped_periods == 34


def test_watchdog_false_return_is_counted():
    loop, comp, _ = make_loop(watchdog_interval_ns=5 * MS)
    loop.set_watchdog(lambda: False)
    loop.run(max_cycles=10)
    wd = loop.stats_snapshot()["watchdog"]
    assert wd["calls"] == 2 and wd["failures"] == 2


def test_status_callable_runs_at_its_slower_rate_with_a_summary():
    loop, comp, clock = make_loop(watchdog_interval_ns=10 * MS, status_interval_ns=100 * MS)
    loop.set_watchdog(lambda: True)
    texts = []
    loop.set_status(texts.append)
    loop.run(max_cycles=250)
    assert len(texts) == 3 and loop.stats_snapshot()["watchdog"]["calls"] == 25
    assert texts[-1].startswith("ACTIVE cycles=201 ") and "overruns=0" in texts[-1]
    custom = []
    loop.activate()
    loop.set_status(custom.append, 50 * MS, formatter=lambda s: f"{s['state']}/{s['cycles']}")
    loop.run(max_cycles=60)
    assert custom == ["ACTIVE/251", "ACTIVE/301"]


def test_interval_configured_without_a_callable_is_an_error():
    loop, comp, _ = make_loop(watchdog_interval_ns=10 * MS)
    with pytest.raises(ValueError, match="set_watchdog"):
        loop.run(max_cycles=1)


# -- hot path -------------------------------------------------------------------------------------------------

def test_hot_path_does_not_accumulate_memory():
    class Nop(LoopComponents):
        def read(self): pass
        def update(self, t_ns, periods): pass
        def enforce_limits(self): pass
        def write(self): pass
        def failsafe(self): pass

    clock = SimulatedClock(0, wake_jitter=lambda i: (i % 7) * US)
    loop = ControlLoop(Nop(), clock, period_ns=MS, watchdog_interval_ns=10 * MS)
    loop.set_watchdog(lambda: True)
    loop.configure()
    loop.activate()
    loop.run(max_cycles=2000)
    gc.collect()
    before = sys.getallocatedblocks()
    loop.activate()
    loop.run(max_cycles=20_000)
    after = sys.getallocatedblocks()
    assert after - before < 200, after - before
    assert loop.cycles == 22_000


# -- real-time set-up -----------------------------------------------------------------------------------------

STEPS = ["sched_fifo", "fair_slice", "mlockall", "cpu_affinity", "timer_slack", "cpu_dma_latency", "gc_freeze", "gil_switch"]


def test_rt_setup_shortens_the_gil_switch_interval_and_restores_it():
    before = sys.getswitchinterval()
    setup = RealtimeSetup(priority=None, lock_memory=False, timer_slack_ns=None, freeze_gc=False,
                          dma_latency_us=None, gil_switch_s=200e-6)
    rep = {s: (ok, d) for s, ok, d in setup.apply()}
    try:
        assert rep["gil_switch"][0] is True and sys.getswitchinterval() == pytest.approx(200e-6)
    finally:
        assert ("gil_switch", True, f"{before * 1e6:.0f} us restored") in setup.restore()
    assert sys.getswitchinterval() == before


def test_an_invalid_gil_switch_interval_is_reported_not_raised():
    before = sys.getswitchinterval()
    setup = RealtimeSetup(priority=None, lock_memory=False, timer_slack_ns=None, freeze_gc=False,
                          dma_latency_us=None, gil_switch_s=-1.0)
    rep = {s: (ok, d) for s, ok, d in setup.apply()}
    assert rep["gil_switch"][0] is False and "switch interval" in rep["gil_switch"][1]
    assert sys.getswitchinterval() == before


def test_rt_setup_pm_qos_request_is_written_and_released(tmp_path):
    path = tmp_path / "cpu_dma_latency"
    path.write_bytes(b"")
    setup = RealtimeSetup(priority=None, lock_memory=False, timer_slack_ns=None, freeze_gc=False, dma_latency_us=0,
                          dma_latency_path=str(path))
    rep = dict((s, (ok, d)) for s, ok, d in setup.apply())
    assert rep["cpu_dma_latency"] == (True, "0 us (held open)")
    assert path.read_bytes() == (0).to_bytes(4, sys.byteorder)
    assert ("cpu_dma_latency", True, "released") in setup.restore()


class _FakeLibc:
    def __init__(self, rc):
        self.rc = rc
        self.calls = []

    def mlockall(self, flags):
        self.calls.append(("mlockall", flags))
        return self.rc

    def munlockall(self):
        return 0

    def prctl(self, *a):
        self.calls.append(("prctl", a[0]))
        return -1 if self.rc else 0


def test_rt_setup_reports_and_continues_when_not_permitted(monkeypatch, tmp_path):
    def denied(*a, **k):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", denied)
    monkeypatch.setattr(os, "sched_setaffinity", lambda *a: (_ for _ in ()).throw(OSError(22, "Invalid argument")))
    libc = _FakeLibc(rc=-1)
    was_enabled = gc.isenabled()
    setup = RealtimeSetup(priority=80, cpus=[1], timer_slack_ns=1, libc=libc,
                          dma_latency_path=str(tmp_path / "missing" / "cpu_dma_latency"))
    rep = setup.apply()
    try:
        steps = {s: (ok, d) for s, ok, d in rep}
        assert [s for s, _, _ in rep] == STEPS
        assert steps["sched_fifo"][0] is False and "not permitted" in steps["sched_fifo"][1]
        assert "CAP_SYS_NICE" in steps["sched_fifo"][1]
        assert steps["mlockall"][0] is False and ("mlockall", 3) in libc.calls
        assert steps["cpu_affinity"][0] is False and steps["timer_slack"][0] is False
        assert steps["cpu_dma_latency"][0] is False
        assert steps["gc_freeze"][0] is True and not gc.isenabled()
        assert all(isinstance(d, str) for _, _, d in rep)
        assert "FAIL" in rt_setup.format_report(rep)
    finally:
        back = setup.restore()
    assert gc.isenabled() == was_enabled and ("gc_freeze", True) == back[0][:2]
    skipped = RealtimeSetup(priority=None, lock_memory=False, cpus=None, timer_slack_ns=None, dma_latency_us=None,
                            freeze_gc=False)
    assert all(ok and d == "not requested" for _, ok, d in skipped.apply())
    assert RealtimeSetup(priority=1000).apply()[0][1] is False    # out of range: reported, not raised


def test_rt_setup_for_real_in_a_child_process_never_fails():
    code = ("import json; from controller.runtime.rt_setup import RealtimeSetup; "
            "s = RealtimeSetup(priority=10, cpus=[0]); r = s.apply(); b = s.restore(); "
            "import gc; print(json.dumps({'apply': r, 'restore': b, 'gc': gc.isenabled()}))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    res = json.loads(out.stdout)
    assert [s for s, _, _ in res["apply"]] == STEPS
    assert all(isinstance(ok, bool) and isinstance(d, str) for _, ok, d in res["apply"])
    assert res["gc"] is True


# -- the real clock ---------------------------------------------------------------------------------------------

@pytest.mark.parametrize("nanosleep", [True, False], ids=["clock_nanosleep", "sleep+spin"])
def test_monotonic_clock_sleep_until_returns_at_or_after_the_deadline(nanosleep):
    clock = MonotonicClock(use_clock_nanosleep=nanosleep)
    assert clock.backend == ("clock_nanosleep" if nanosleep else "sleep+spin")
    t0 = clock.now_ns()
    for k in range(1, 21):
        d = t0 + k * MS
        w = clock.sleep_until(d)
        assert w >= d and time.monotonic_ns() >= d
    elapsed = clock.now_ns() - t0
    assert 20 * MS <= elapsed < 2_000 * MS
    assert clock.sleep_until(t0) >= t0                       # past deadline: returns at once
    loop = ControlLoop(Recorder(), clock, period_ns=MS)
    loop.configure()
    loop.activate()
    loop.run(max_cycles=20)
    assert loop.cycles == 20 and loop.wake_latency.count == 19       # one absolute sleep between cycles
    assert loop.wake_latency.min >= 0


def test_clock_nanosleep_is_resumed_after_eintr():
    import errno
    calls = []

    def fake(clockid, flags, req, rem):
        calls.append((clockid, flags, req.contents.tv_sec, req.contents.tv_nsec))
        return errno.EINTR if len(calls) <= 2 else 0

    clock = MonotonicClock(nanosleep=fake)
    clock.sleep_until(3 * 10**9 + 250)
    assert len(calls) == 3 and clock.eintr_count == 2
    assert all(c == (time.CLOCK_MONOTONIC, 1, 3, 250) for c in calls)   # same absolute deadline each time


def test_real_signal_during_sleep_runs_its_handler_and_sleep_still_reaches_the_deadline():
    clock = MonotonicClock()
    if clock.backend != "clock_nanosleep":
        pytest.skip("clock_nanosleep unavailable")
    got = []
    prev = signal.signal(signal.SIGALRM, lambda s, f: got.append(time.monotonic_ns()))
    try:
        d = clock.now_ns() + 30 * MS
        signal.setitimer(signal.ITIMER_REAL, 0.005)
        w = clock.sleep_until(d)
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, prev)
    assert w >= d and got and got[0] < d and clock.eintr_count >= 1


def test_simulated_clock_rejects_negative_jitter_and_time_travel():
    c = SimulatedClock(10, wake_jitter=[-1])
    with pytest.raises(ValueError):
        c.sleep_until(20)
    with pytest.raises(ValueError):
        SimulatedClock().advance(-1)
    c = SimulatedClock(100, wake_jitter=5)
    assert c.sleep_until(50) == 105 and c.sleep_until(200) == 205


def test_helper_threads_get_the_requested_fifo_priority_or_say_why_not():
    import threading

    stop = threading.Event()
    th = threading.Thread(target=stop.wait, name="helper-under-test", daemon=True)
    th.start()
    mine = os.sched_getscheduler(0)
    try:
        assert rt_setup.promote_helper_threads(None) == [("helper_threads", True, "not requested")]
        (step, ok, detail), = rt_setup.promote_helper_threads(1)
        assert step == "helper_threads" and "helper-under-test" in detail
        if ok:
            # SCHED_RESET_ON_FORK: a child forked by a helper thread starts SCHED_OTHER
            assert os.sched_getscheduler(th.native_id) == os.SCHED_FIFO | os.SCHED_RESET_ON_FORK
            assert os.sched_getparam(th.native_id).sched_priority == 1
            assert os.sched_getscheduler(0) == mine   # the calling (loop) thread is left alone
        else:
            assert "CAP_SYS_NICE" in detail
    finally:
        stop.set()
        th.join()


def test_a_helper_priority_not_below_the_loop_priority_is_a_configuration_error():
    from controller.config import ConfigError, load_config

    with pytest.raises(ConfigError, match=r"service.rt_helper_priority = 45 must be < service.rt_priority = 45"):
        load_config().with_overrides({"service.rt_helper_priority": 45})


def test_rt_setup_reports_a_libc_without_the_function_as_not_available():
    from types import SimpleNamespace

    setup = RealtimeSetup(priority=None, cpus=None, timer_slack_ns=1, dma_latency_us=None, freeze_gc=False,
                          libc=SimpleNamespace())
    steps = {s: (ok, d) for s, ok, d in setup.apply()}
    assert steps["mlockall"] == (False, "mlockall not available (needs CAP_IPC_LOCK or RLIMIT_MEMLOCK "
                                        "(systemd LimitMEMLOCK=infinity))")
    assert steps["timer_slack"][0] is False and steps["timer_slack"][1].startswith("prctl not available")
    assert steps["sched_fifo"] == (True, "not requested")


def _child_json(code: str) -> dict:
    """Run ``code`` in a fresh interpreter (its scheduler and gc state are its own) and read its JSON line."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout)


def test_a_frozen_heap_can_keep_the_cyclic_collector_on_for_the_objects_made_since():
    code = ("import gc, json; from controller.runtime.rt_setup import RealtimeSetup; "
            "s = RealtimeSetup(priority=None, lock_memory=False, timer_slack_ns=None, dma_latency_us=None, "
            "gc_disable=False); r = s.apply(); on, frozen = gc.isenabled(), gc.get_freeze_count(); "
            "b = s.restore(); print(json.dumps({'apply': r, 'on': on, 'frozen': frozen, "
            "'after': gc.get_freeze_count(), 'on_after': gc.isenabled()}))")
    res = _child_json(code)
    gcs = [r for r in res["apply"] if r[0] == "gc_freeze"][0]
    assert gcs[1] is True and "gc on" in gcs[2]
    # the start-up heap is out of the collector's reach, the collector itself still runs
    assert res["on"] is True and res["frozen"] > 1000
    assert res["after"] == 0 and res["on_after"] is True


def test_without_sched_fifo_the_loop_thread_asks_the_fair_scheduler_for_a_short_slice_and_gives_it_back():
    code = ("import json, platform; from controller.runtime.rt_setup import RealtimeSetup; "
            "from controller.runtime.fair_slice import fair_slice_ns; before = fair_slice_ns(); "
            "s = RealtimeSetup(priority=None, lock_memory=False, timer_slack_ns=None, dma_latency_us=None, "
            "freeze_gc=False, fair_slice_us=300); r = s.apply(); during = fair_slice_ns(); b = s.restore(); "
            "print(json.dumps({'apply': r, 'restore': b, 'before': before, 'during': during, "
            "'after': fair_slice_ns(), 'release': platform.release()}))")
    res = _child_json(code)
    step = [r for r in res["apply"] if r[0] == "fair_slice"][0]
    assert step[1] is True, step
    major, minor = (int(x) for x in res["release"].split(".")[:2])
    if (major, minor) >= (6, 12):   # EEVDF custom slices: the kernel reports the slice it was asked for
        assert res["during"] == [0, 300000] and step[2].startswith("300 us")
        assert res["after"] == res["before"]


def test_under_sched_fifo_no_fair_slice_is_requested(monkeypatch):
    monkeypatch.setattr(os, "sched_setscheduler", lambda *a: None)
    monkeypatch.setattr(os, "sched_getscheduler", lambda *a: 0)
    setup = RealtimeSetup(priority=10, lock_memory=False, timer_slack_ns=None, dma_latency_us=None, freeze_gc=False,
                          fair_slice_us=300)
    steps = {s: (ok, d) for s, ok, d in setup.apply()}
    assert steps["sched_fifo"][0] is True and steps["fair_slice"] == (True, "not needed: SCHED_FIFO")
