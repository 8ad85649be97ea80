"""Clocks for the fixed-rate loop: the real monotonic clock and a deterministic simulated one.

Both expose the same two calls, in integer nanoseconds on one time base:

* ``now_ns()`` -- the current time;
* ``sleep_until(deadline_ns)`` -- block until the clock reads at least ``deadline_ns`` (return at once
  if it already does) and return the wake-up time, read from the same clock right after waking.

``MonotonicClock`` uses ``time.monotonic_ns`` (CLOCK_MONOTONIC on Linux) and sleeps with
``clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, ...)`` from libc through ctypes: the deadline is
absolute, so a sleep interrupted by a signal (EINTR) is simply re-issued with the same deadline and the
loop's grid never drifts. ctypes releases the GIL for the duration of the call, so other Python threads
(telemetry, bus readers) run while the loop sleeps. Where libc or ``clock_nanosleep`` is unavailable, it
falls back to ``time.sleep`` up to ``spin_ns`` before the deadline followed by a busy-wait tail.

``SimulatedClock`` never blocks: ``sleep_until`` jumps the time to the deadline (plus an injected wake-up
jitter), and ``advance(ns)`` lets test components model the duration of their work.
"""
from __future__ import annotations

import abc
import ctypes
import ctypes.util
import errno
import os
import time
from collections.abc import Callable, Sequence

__all__ = ["Clock", "MonotonicClock", "SimulatedClock", "load_clock_nanosleep"]

NS_PER_S = 1_000_000_000
CLOCK_MONOTONIC = getattr(time, "CLOCK_MONOTONIC", 1)
TIMER_ABSTIME = 1  # <linux/time.h>
_EINTR = errno.EINTR


class Clock(abc.ABC):
    """Time source and absolute sleep of the loop (integer nanoseconds)."""

    @abc.abstractmethod
    def now_ns(self) -> int:
        """Current time in ns."""

    @abc.abstractmethod
    def sleep_until(self, deadline_ns: int) -> int:
        """Block until now_ns() >= deadline_ns; return the wake-up time (ns)."""


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


def load_clock_nanosleep() -> Callable | None:
    """libc's ``clock_nanosleep`` as a ctypes function, or None where it is unavailable.

    Signature ``(clockid: int, flags: int, request: POINTER(timespec), remain: None) -> int``; it returns
    0 or an error number (it does not set errno).
    """
    if os.name != "posix":
        return None
    try:
        name = ctypes.util.find_library("c") or "libc.so.6"
        libc = ctypes.CDLL(name, use_errno=True)
        fn = libc.clock_nanosleep
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Timespec), ctypes.POINTER(_Timespec)]
    fn.restype = ctypes.c_int
    return fn


class MonotonicClock(Clock):
    """CLOCK_MONOTONIC with absolute-deadline sleeping.

    Parameters
    ----------
    use_clock_nanosleep:
        False forces the sleep-then-spin fallback.
    spin_ns:
        Fallback only: busy-wait this long before the deadline instead of sleeping (default 200 us).
    nanosleep:
        For tests: a callable with ``clock_nanosleep``'s ctypes signature used instead of libc's.

    Attributes ``backend`` (``"clock_nanosleep"`` or ``"sleep+spin"``), ``eintr_count`` (sleeps resumed
    after a signal) and ``errors`` (unexpected clock_nanosleep errors; that sleep used the fallback).
    """

    def __init__(self, *, use_clock_nanosleep: bool = True, spin_ns: int = 200_000,
                 nanosleep: Callable | None = None) -> None:
        if spin_ns < 0:
            raise ValueError("spin_ns must be >= 0")
        # bound builtin as an instance attribute: no bound-method object per call in the hot path
        self.now_ns = time.monotonic_ns  # type: ignore[method-assign]
        self.spin_ns = int(spin_ns)
        if nanosleep is None and use_clock_nanosleep:
            nanosleep = load_clock_nanosleep()
        self._fn = nanosleep if use_clock_nanosleep else None
        self._ts = _Timespec(0, 0)
        self._ts_ptr = ctypes.pointer(self._ts)  # preallocated argument, reused every call
        self.backend = "clock_nanosleep" if self._fn is not None else "sleep+spin"
        self.eintr_count = 0
        self.errors = 0

    def now_ns(self) -> int:  # replaced per instance by time.monotonic_ns in __init__
        return time.monotonic_ns()

    def sleep_until(self, deadline_ns: int) -> int:
        fn = self._fn
        if fn is None:
            self._sleep_spin(deadline_ns)
            return time.monotonic_ns()
        ts = self._ts
        sec = deadline_ns // NS_PER_S
        ts.tv_sec = sec
        ts.tv_nsec = deadline_ns - sec * NS_PER_S
        ptr = self._ts_ptr
        while True:
            rc = fn(CLOCK_MONOTONIC, TIMER_ABSTIME, ptr, None)
            if rc == 0:
                break
            if rc == _EINTR:
                # A signal arrived; its Python handler runs here, between the two calls. Same absolute
                # deadline again: no drift, no remaining-time arithmetic.
                self.eintr_count += 1
                continue
            self.errors += 1
            self._sleep_spin(deadline_ns)
            break
        return time.monotonic_ns()

    def _sleep_spin(self, deadline_ns: int) -> None:
        mono = time.monotonic_ns
        remaining = deadline_ns - mono()
        if remaining > self.spin_ns:
            time.sleep((remaining - self.spin_ns) / NS_PER_S)
        while mono() < deadline_ns:
            pass


class SimulatedClock(Clock):
    """Deterministic clock for tests and simulation; never blocks.

    * ``sleep_until(d)``: the time becomes ``max(now, d) + jitter(i)`` (``i`` = number of earlier
      sleeps) and is returned.
    * ``advance(ns)``: time passes (a component's work).

    ``wake_jitter`` is None (no jitter), an int (constant), a sequence indexed by sleep number (0 past
    its end) or a callable ``f(i) -> ns``; jitter must be >= 0 (an absolute sleep never wakes early).
    With ``record=True`` every sleep is appended to ``wakes`` as ``(deadline_ns, wake_ns)``.
    """

    def __init__(self, start_ns: int = 0, *, wake_jitter: int | Sequence[int] | Callable[[int], int] | None = None,
                 record: bool = False) -> None:
        self._now = int(start_ns)
        self.sleeps = 0
        self.record = record
        self.wakes: list[tuple[int, int]] = []
        self._jitter: Callable[[int], int] | None = None
        self.set_wake_jitter(wake_jitter)

    def set_wake_jitter(self, jitter: int | Sequence[int] | Callable[[int], int] | None) -> None:
        if jitter is None:
            self._jitter = None
        elif callable(jitter):
            self._jitter = jitter
        elif isinstance(jitter, int):
            j = int(jitter)
            self._jitter = lambda i: j
        else:
            seq = list(jitter)
            self._jitter = lambda i: seq[i] if i < len(seq) else 0

    def now_ns(self) -> int:
        return self._now

    def advance(self, ns: int) -> None:
        if ns < 0:
            raise ValueError("time cannot go backwards")
        self._now += int(ns)

    def sleep_until(self, deadline_ns: int) -> int:
        i = self.sleeps
        self.sleeps = i + 1
        if deadline_ns > self._now:
            self._now = int(deadline_ns)
        if self._jitter is not None:
            j = int(self._jitter(i))
            if j < 0:
                raise ValueError(f"wake-up jitter must be >= 0 (sleep {i}: {j} ns)")
            self._now += j
        if self.record:
            self.wakes.append((int(deadline_ns), self._now))
        return self._now
