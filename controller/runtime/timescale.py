"""Time-scaled clocks for hardware-in-the-loop runs on machines too slow for real time (e.g. the
software-emulated vcan VM, docs/can-bus.md §9).

With time scale k >= 1, one second of loop (simulated) time lasts k seconds of wall-clock time: the
control period stays 1/control_rate_hz on the loop's clock, the staleness timeouts, interlock timers and
plant physics all stay in loop time, and only the wall-clock pace is slowed. k = 1 is real time. The
service (`hoistctl run --time-scale K`) and the plant (`hoistctl plant --time-scale K`) must use the same
k; both print it at start-up, and a time-scaled run is never a real-time result (its timing figures
are in loop time, i.e. wall time / k).
"""
from __future__ import annotations

import math
import time

from controller.runtime import Clock, MonotonicClock

__all__ = ["LockstepClock", "ScaledClock", "check_time_scale", "scaled_plant_clock"]

MAX_TIME_SCALE = 1000.0


def check_time_scale(k: float) -> float:
    """Validate a time-scale factor; returns it as float. Not RT-safe."""
    k = float(k)
    if not (math.isfinite(k) and 1.0 <= k <= MAX_TIME_SCALE):
        raise ValueError(f"time scale = {k!r}: allowed 1 .. {MAX_TIME_SCALE:g} (wall seconds per loop second)")
    return k


class ScaledClock(Clock):
    """A MonotonicClock slowed by k: now_ns() = monotonic_ns / k; sleep_until(d) sleeps to the wall
    deadline d * k with clock_nanosleep(TIMER_ABSTIME). RT-safe calls (integer arithmetic, no allocation
    beyond Python ints)."""

    def __init__(self, k: float, base: MonotonicClock | None = None) -> None:
        self.k = check_time_scale(k)
        self.base = base if base is not None else MonotonicClock()
        self._mono = time.monotonic_ns

    def now_ns(self) -> int:
        return int(self._mono() / self.k)

    def sleep_until(self, deadline_ns: int) -> int:
        return int(self.base.sleep_until(int(deadline_ns * self.k)) / self.k)


def scaled_plant_clock(k: float):
    """(clock, sleep) for CanPlantNode.run_realtime at time scale k: clock() in loop seconds, sleep(s)
    sleeps s loop seconds. Not RT-safe (set-up)."""
    k = check_time_scale(k)
    mono = time.monotonic
    return (lambda: mono() / k), (lambda s: time.sleep(s * k))


class LockstepClock(Clock):
    """The loop's clock of a lock-step HIL run (io_adapters/can/lockstep.py): loop time advances by exactly
    one control period per plant period, however long either side takes in wall time. ``sleep_until``
    tells the plant this period's setpoints are written (``chan.signal()``), waits for the plant's next
    period (``chan.wait``, bounded by ``timeout_s`` of wall time, counted in ``chan.timeouts``) and
    returns the deadline as the wake-up time. ``now_ns()`` stays at the period's start during a cycle, so
    the loop's timing figures are zero: a lock-step run is never a real-time result. Not RT-safe."""

    def __init__(self, chan, timeout_s: float = 5.0) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise ValueError(f"lock-step timeout = {timeout_s!r} s: must be > 0")
        self.chan = chan
        self.timeout_s = float(timeout_s)
        self._now = 0

    def now_ns(self) -> int:
        return self._now

    def sleep_until(self, deadline_ns: int) -> int:
        self.chan.signal()
        self.chan.wait(self.timeout_s)
        if deadline_ns > self._now:
            self._now = deadline_ns
        return self._now
