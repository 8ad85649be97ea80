"""The fixed-rate control loop (after ros2_control's controller-manager loop).

Each cycle calls, on one ``LoopComponents`` object (controller/runtime/components.py), ``read() ->
update(t_ns, periods) -> enforce_limits() -> write()`` and then sleeps to the next ABSOLUTE deadline
``t0 + k * period`` of the loop's clock. ``update`` gets the cycle's deadline and the number of periods
since the previous update (the loop's own count: components do not time the loop again).

Timing semantics (see docs/runtime.md):

* ``t0`` is the clock reading when ``run()`` starts; cycle 0 runs at once, cycle k is due at
  ``t0 + k * period``. Deadlines are computed from the grid, never from the previous wake-up, so work
  and wake-up jitter do not accumulate.
* Overrun: after a cycle (phases + publish + watchdog/status hooks) the clock reads later than the next
  deadline. The deadlines already passed are skipped -- whole periods -- and the loop sleeps to the
  first grid point at or after "now" (as ros2_control: ``next += ceil((now - next) / period) *
  period``). ``overruns`` counts such cycles, ``skipped_periods`` the periods dropped.
* ``late_wakeups`` counts wake-ups at least one period late: those cycles overrun whatever their work
  (on a loaded, non-RT kernel most overruns are of this kind).
* Wake-up latency = wake time returned by the clock - deadline; recorded in a preallocated
  log-bucket histogram. Per-phase durations (read/update/limits/write) and the step duration
  (read start .. write end) are recorded too (step also in a histogram).

Faults: an exception in a phase aborts the rest of the cycle (nothing half-computed is written), is
counted per phase, the runtime commands ``failsafe()`` and the lifecycle goes to FAULT. With
``fault_policy="stop"`` the loop then stops; with ``"hold_failsafe"`` it keeps its timing and commands
``failsafe()`` every cycle (no read/update/limits/write) until stopped. Nothing raises out of a cycle.

Stop: ``request_stop()`` only sets a flag (safe from signal handlers and other threads); the loop
checks it at the end of each cycle and stops in order: ``failsafe()``, deactivate (ACTIVE ->
INACTIVE, ``on_deactivate``), then the stop hooks (flush telemetry, re-enable gc, ...).

Watchdog / STATUS: callables called from the loop thread itself, after the cycle's phases, when the
cycle's deadline has reached their due time (first on cycle 0, then every interval). A stalled cycle
therefore delays them -- which is what makes an external watchdog (systemd WatchdogSec) meaningful.

Hot path: no logging, locals bound once, reused sample object, preallocated statistics.

Settings: controller/runtime/loop_config.py; periodic hooks: controller/runtime/hooks.py. Callers import
LoopComponents, LoopConfig, FaultPolicy, CycleSample and PHASES from here too (re-exported).
"""
from __future__ import annotations

import logging
from collections.abc import Callable

from controller.runtime.clock import Clock, MonotonicClock
from controller.runtime.components import PHASES, CycleSample, LoopComponents
from controller.runtime.hooks import PeriodicHook
from controller.runtime.lifecycle import Lifecycle, LifecycleError, State
from controller.runtime.loop_config import FaultPolicy, LoopConfig
from controller.runtime.timing import LatencyHistogram, PhaseStat

__all__ = ["LoopComponents", "ControlLoop", "LoopConfig", "FaultPolicy", "CycleSample", "PHASES"]

log = logging.getLogger(__name__)


class ControlLoop:
    """Fixed-rate loop around one ``LoopComponents`` with a lifecycle.

    Typical service use::

        loop = ControlLoop(components, config=LoopConfig(rate_hz=1000, watchdog_interval_ns=...))
        loop.set_watchdog(notifier.watchdog, interval_ns)     # any callable returning bool
        loop.set_status(lambda text: notifier.status(text), 1_000_000_000)
        loop.configure(); loop.activate()
        with StopSignals(loop.request_stop):
            loop.run()                                       # returns the stop reason
        loop.shutdown()
    """

    def __init__(self, components: LoopComponents, clock: Clock | None = None,
                 config: LoopConfig | None = None, **config_kw) -> None:
        for name in ("read", "update", "enforce_limits", "write", "failsafe"):
            if not callable(getattr(components, name, None)):
                raise TypeError(f"components lacks a callable {name}()")
        if config is None:
            config = LoopConfig(**config_kw)
        elif config_kw:
            raise TypeError("pass either config or keyword settings, not both")
        self.components = components
        self.clock: Clock = clock if clock is not None else MonotonicClock()
        self.config = config
        self.period_ns: int = config.period_ns  # type: ignore[assignment]
        self.lifecycle = Lifecycle()
        self.sample = CycleSample()
        self._stop_hooks: list[Callable[[], object]] = []
        self._watchdog: PeriodicHook | None = None
        self._status: PeriodicHook | None = None
        if config.watchdog_interval_ns is not None:   # callable given later by set_watchdog()
            self._watchdog = PeriodicHook("watchdog", None, config.watchdog_interval_ns)
        if config.status_interval_ns is not None:     # callable given later by set_status()
            self._status = PeriodicHook("status", None, config.status_interval_ns)
        pub = getattr(components, "publish", None)
        base_pub = LoopComponents.publish
        if pub is not None and getattr(type(components), "publish", None) is base_pub:
            pub = None  # default no-op: do not call it every cycle
        self._publish = pub
        self._stop_requested = False
        self._running = False
        self._faulted = False
        self.stop_reason: str | None = None
        self._init_stats()

    # -- statistics -------------------------------------------------------------------------------------
    def _init_stats(self) -> None:
        c = self.config
        self.wake_latency = LatencyHistogram(c.histogram_min_ns, c.histogram_max_ns, c.histogram_buckets_per_decade)
        self.step_hist = LatencyHistogram(c.histogram_min_ns, c.histogram_max_ns, c.histogram_buckets_per_decade)
        self.phase_stats = {p: PhaseStat() for p in PHASES}
        self.step_stat = PhaseStat()
        self.cycles = 0               # cycles run (all runs)
        self.overruns = 0
        self.skipped_periods = 0
        self.late_wakeups = 0         # wake-up latency >= one period (the kernel, not the work, overran)
        self.faults = 0
        self.phase_errors = {p: 0 for p in PHASES}
        self.failsafe_calls = 0
        self.failsafe_errors = 0
        self.publish_errors = 0
        self.hook_errors = 0
        self.last_error: str | None = None

    def reset_stats(self) -> None:
        """Zero all counters and histograms (not while running)."""
        if self._running:
            raise RuntimeError("cannot reset statistics while the loop is running")
        self._init_stats()
        for h in (self._watchdog, self._status):
            if h is not None:
                h.reset()

    # -- configuration of hooks -------------------------------------------------------------------------
    def set_watchdog(self, fn: Callable[[], bool], interval_ns: int | None = None) -> None:
        """Call ``fn()`` from the loop every ``interval_ns`` (e.g. sd_notify WATCHDOG=1 at half
        WATCHDOG_USEC). A False return or an exception is counted, never raised."""
        interval_ns = interval_ns if interval_ns is not None else self.config.watchdog_interval_ns
        self._watchdog = PeriodicHook("watchdog", fn, interval_ns)

    def set_status(self, fn: Callable[[str], object], interval_ns: int | None = None,
                   formatter: Callable[[dict], str] | None = None) -> None:
        """Call ``fn(text)`` from the loop every ``interval_ns`` (e.g. sd_notify STATUS=...); ``text`` is
        ``formatter(stats_snapshot())`` (default: ``status_text``)."""
        interval_ns = interval_ns if interval_ns is not None else self.config.status_interval_ns
        self._status = PeriodicHook("status", fn, interval_ns, formatter)

    def add_stop_hook(self, fn: Callable[[], object]) -> None:
        """Called (in order, errors counted) at the end of every run, after failsafe() and deactivate."""
        self._stop_hooks.append(fn)

    # -- lifecycle ----------------------------------------------------------------------------------------
    @property
    def state(self) -> State:
        return self.lifecycle.state

    @property
    def running(self) -> bool:
        return self._running

    def _transition(self, name: str, callback: str, failsafe_first: bool = False) -> State:
        if self._running and name != "fault":
            raise LifecycleError(self.state, name, "the loop is running; use request_stop()")
        prev = self.lifecycle.check(name) and self.state
        if failsafe_first:
            self._command_failsafe()
        cb = getattr(self.components, callback, None)
        if cb is not None:
            try:
                ok = cb()
            except Exception as exc:
                self._enter_fault(f"{callback}: {exc!r}")
                raise LifecycleError(prev, name, f"{callback}() raised {exc!r}; now FAULT") from exc
            if ok is False:
                raise LifecycleError(prev, name, f"{callback}() refused the transition; still {prev}")
        return self.lifecycle.apply(name)

    def configure(self) -> State:
        return self._transition("configure", "on_configure")

    def activate(self) -> State:
        return self._transition("activate", "on_activate")

    def deactivate(self) -> State:
        return self._transition("deactivate", "on_deactivate", failsafe_first=True)

    def cleanup(self) -> State:
        return self._transition("cleanup", "on_cleanup")

    def shutdown(self) -> State:
        return self._transition("shutdown", "on_shutdown", failsafe_first=self.state is State.ACTIVE)

    def recover(self) -> State:
        """FAULT -> UNCONFIGURED (configure and activate again to run)."""
        st = self._transition("recover", "on_cleanup")
        self._faulted = False
        return st

    def request_stop(self) -> None:
        """Ask for an orderly stop at the end of the current cycle. Only sets a flag: safe from signal
        handlers and other threads. A request made before run() stops it after its first cycle."""
        self._stop_requested = True

    @property
    def stop_requested(self) -> bool:
        return self._stop_requested

    # -- faults --------------------------------------------------------------------------------------------
    def _command_failsafe(self) -> None:
        try:
            self.components.failsafe()
            self.failsafe_calls += 1
        except Exception as exc:  # counted; the loop goes on (nothing better to do from here)
            self.failsafe_errors += 1
            self.last_error = f"failsafe: {exc!r}"

    def _enter_fault(self, what: str) -> None:
        self.faults += 1
        self.last_error = what
        self._command_failsafe()
        if self.lifecycle.state is not State.FAULT and self.lifecycle.state is not State.FINALIZED:
            self.lifecycle.apply("fault")
            log.error("control loop FAULT: %s (fail-safe commanded)", what)
            try:
                cb = getattr(self.components, "on_error", None)
                if cb is not None:
                    cb()
            except Exception as exc:
                self.hook_errors += 1
                log.error("on_error raised %r", exc)
        self._faulted = True
        self.sample.faulted = True

    def _phase_fault(self, phase: int, exc: BaseException) -> None:
        name = PHASES[phase]
        self.phase_errors[name] += 1
        self._enter_fault(f"{name}: {exc!r}")

    # -- periodic hooks --------------------------------------------------------------------------------
    def _run_hook(self, hook: PeriodicHook, deadline: int) -> None:
        """Call a due hook (the caller checked ``deadline >= hook.due_ns``) and schedule the next call."""
        now = self.clock.now_ns()
        if hook.last_ns is not None:
            gap = now - hook.last_ns
            hook.last_gap_ns = gap
            if gap > hook.max_gap_ns:
                hook.max_gap_ns = gap
        hook.last_ns = now
        hook.calls += 1
        try:
            if hook.name == "status":
                snap = self.stats_snapshot()
                ok = hook.fn(hook.formatter(snap) if hook.formatter is not None else self.status_text(snap))
            else:
                ok = hook.fn()
            if ok is False:
                hook.failures += 1
        except Exception:
            hook.errors += 1
        due = hook.due_ns + hook.interval_ns
        if due <= deadline:           # a stall: do not burst to catch up
            due = deadline + hook.interval_ns
        hook.due_ns = due

    # -- the loop ----------------------------------------------------------------------------------------
    def run(self, max_cycles: int | None = None, duration_ns: int | None = None) -> str:
        """Run cycles until a stop request, a fault (policy "stop"), ``max_cycles`` cycles or the first
        deadline at/after ``t0 + duration_ns``; then stop in order. Returns the stop reason:
        ``"stop_requested"``, ``"fault"``, ``"max_cycles"``, ``"duration"`` (or ``"interrupted"`` if a
        BaseException such as KeyboardInterrupt escaped; it is re-raised after the orderly stop)."""
        self.lifecycle.require("run", State.ACTIVE)
        if self._running:
            raise LifecycleError(self.state, "run", "the loop is already running")
        if max_cycles is not None and max_cycles < 1:
            raise ValueError("max_cycles must be >= 1")
        self._running = True
        self._faulted = False
        self.sample.faulted = False
        self.sample.overruns = self.overruns
        self.sample.skipped_periods = self.skipped_periods
        self.stop_reason = None
        for h in (self._watchdog, self._status):
            if h is not None:
                h.due_ns = None
                if h.fn is None:
                    raise ValueError(f"{h.name} interval configured but no callable set (set_{h.name})")
        try:
            reason = self._loop(max_cycles, duration_ns)
        except BaseException:
            self._finish("interrupted")
            raise
        self._finish(reason)
        return reason

    def _loop(self, max_cycles: int | None, duration_ns: int | None) -> str:
        now, sleep_until = self.clock.now_ns, self.clock.sleep_until
        comp = self.components
        read, update, limits, write = comp.read, comp.update, comp.enforce_limits, comp.write   # the phases
        publish = self._publish
        pub_every = self.config.publish_every
        pub_count = 0
        hold = self.config.fault_policy is FaultPolicy.HOLD_FAILSAFE
        wd = self._watchdog
        st = self._status
        wd_in_fault = self.config.kick_watchdog_in_fault
        run_hook = self._run_hook
        period = self.period_ns
        ps = self.phase_stats
        rec_read = ps["read"].record
        rec_update = ps["update"].record
        rec_limits = ps["limits"].record
        rec_write = ps["write"].record
        rec_step = self.step_stat.record
        rec_step_hist = self.step_hist.record
        rec_wake = self.wake_latency.record
        sample = self.sample

        t0 = now()
        if wd is not None:
            wd.due_ns = t0
        if st is not None:
            st.due_ns = t0
        k = 0
        k_update = -1   # grid index of the previous update of this run: the first one spans one period
        deadline = t0
        wake = t0
        cycle = 0
        end_deadline = None if duration_ns is None else t0 + int(duration_ns)
        while True:
            sample.cycle = cycle
            sample.grid_index = k
            sample.deadline_ns = deadline
            sample.wake_ns = wake
            sample.wake_latency_ns = wake - deadline
            if not self._faulted:
                phase = 0
                try:
                    read()
                    t1 = now()
                    phase = 1
                    periods = k - k_update
                    k_update = k
                    update(deadline, periods)
                    t2 = now()
                    phase = 2
                    limits()
                    t3 = now()
                    phase = 3
                    write()
                    t4 = now()
                except Exception as exc:
                    t4 = now()
                    self._phase_fault(phase, exc)
                    sample.read_ns = sample.update_ns = sample.limits_ns = sample.write_ns = 0
                else:
                    d_read = t1 - wake
                    d_update = t2 - t1
                    d_limits = t3 - t2
                    d_write = t4 - t3
                    rec_read(d_read)
                    rec_update(d_update)
                    rec_limits(d_limits)
                    rec_write(d_write)
                    sample.read_ns = d_read
                    sample.update_ns = d_update
                    sample.limits_ns = d_limits
                    sample.write_ns = d_write
                d = t4 - wake
                rec_step(d)
                rec_step_hist(d)
                sample.step_ns = d
            else:
                self._command_failsafe()
                d = now() - wake
                sample.step_ns = d
                rec_step(d)
                rec_step_hist(d)
            cycle += 1
            self.cycles += 1
            if publish is not None:
                pub_count += 1
                if pub_count >= pub_every:
                    pub_count = 0
                    try:
                        publish(sample)
                    except Exception as exc:
                        self.publish_errors += 1
                        if self.publish_errors == 1:
                            self.last_error = f"publish: {exc!r}"
            if wd is not None and deadline >= wd.due_ns and (wd_in_fault or not self._faulted):
                run_hook(wd, deadline)
            if st is not None and deadline >= st.due_ns:
                run_hook(st, deadline)

            if self._stop_requested:
                return "stop_requested"
            if self._faulted and not hold:
                return "fault"
            if max_cycles is not None and cycle >= max_cycles:
                return "max_cycles"

            k += 1
            nxt = t0 + k * period
            t_now = now()
            if t_now > nxt:
                missed = -((nxt - t_now) // period)   # ceil((t_now - nxt) / period) >= 1
                k += missed
                nxt += missed * period
                self.overruns += 1
                self.skipped_periods += missed
                sample.overruns = self.overruns
                sample.skipped_periods = self.skipped_periods
            if end_deadline is not None and nxt >= end_deadline:
                return "duration"
            wake = sleep_until(nxt)
            deadline = nxt
            d = wake - nxt
            rec_wake(d)
            if d >= period:           # woken after the following deadline: this cycle will overrun
                self.late_wakeups += 1

    def _finish(self, reason: str) -> None:
        """Orderly stop: failsafe(), deactivate (if ACTIVE), stop hooks. Never raises."""
        try:
            self._command_failsafe()
            if self.lifecycle.state is State.ACTIVE:
                try:
                    cb = getattr(self.components, "on_deactivate", None)
                    if cb is not None:
                        cb()
                    self.lifecycle.apply("deactivate")
                except Exception as exc:
                    self._enter_fault(f"on_deactivate: {exc!r}")
            for hook in self._stop_hooks:
                try:
                    hook()
                except Exception as exc:
                    self.hook_errors += 1
                    self.last_error = f"stop hook: {exc!r}"
        finally:
            self.stop_reason = reason
            self._stop_requested = False
            self._running = False

    # -- reporting ---------------------------------------------------------------------------------------
    def stats_snapshot(self) -> dict:
        """Counters, histograms and hook statistics as a JSON-ready dict (allocates: status rate)."""
        return {
            "state": str(self.state),
            "running": self._running,
            "rate_hz": self.config.rate_hz,
            "period_ns": self.period_ns,
            "fault_policy": self.config.fault_policy.value,
            "cycles": self.cycles,
            "overruns": self.overruns,
            "skipped_periods": self.skipped_periods,
            "late_wakeups": self.late_wakeups,
            "faults": self.faults,
            "phase_errors": dict(self.phase_errors),
            "failsafe_calls": self.failsafe_calls,
            "failsafe_errors": self.failsafe_errors,
            "publish_errors": self.publish_errors,
            "hook_errors": self.hook_errors,
            "last_error": self.last_error,
            "stop_requested": self._stop_requested,
            "stop_reason": self.stop_reason,
            "wake_latency": self.wake_latency.snapshot_us(),
            "step": self.step_hist.snapshot_us(),
            "phases": {p: s.snapshot_us() for p, s in self.phase_stats.items()},
            "watchdog": None if self._watchdog is None else self._watchdog.snapshot(),
            "status": None if self._status is None else self._status.snapshot(),
        }

    def status_text(self, snap: dict | None = None) -> str:
        """One-line summary for sd_notify STATUS= (from ``snap`` or a fresh snapshot)."""
        s = snap if snap is not None else self.stats_snapshot()
        w = s["wake_latency"]

        def f(v):
            return "-" if v is None else f"{v:.0f}"
        text = (f"{s['state']} cycles={s['cycles']} overruns={s['overruns']} skipped={s['skipped_periods']} "
                f"wake_p99={f(w['p99_us'])}us wake_max={f(w['max_us'])}us faults={s['faults']}")
        if s["last_error"] and s["faults"]:
            text += f" last_error={s['last_error'][:80]}"
        return text
