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

from .runtime import Clock, MonotonicClock

__all__ = ["ScaledClock", "check_time_scale", "scaled_plant_clock"]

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
