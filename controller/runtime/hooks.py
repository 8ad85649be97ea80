"""Periodic hooks of the fixed-rate loop (watchdog kick, STATUS text): due times and call statistics.
The loop calls a due hook after the cycle's phases (controller/runtime/loop.py ``_run_hook``).
"""
from __future__ import annotations

from collections.abc import Callable

__all__ = ["PeriodicHook"]


class PeriodicHook:
    """A callable the loop calls from its own thread every ``interval_ns`` of deadline time (watchdog,
    STATUS), with call/failure/error counts and the gaps between calls."""

    __slots__ = ("name", "fn", "interval_ns", "due_ns", "calls", "failures", "errors", "last_ns", "last_gap_ns",
                 "max_gap_ns", "formatter")

    def __init__(self, name: str, fn: Callable | None, interval_ns: int, formatter: Callable | None = None) -> None:
        if interval_ns is None or interval_ns <= 0:
            raise ValueError(f"{name} interval must be > 0 ns")
        self.name = name
        self.fn = fn
        self.interval_ns = int(interval_ns)
        self.formatter = formatter
        self.reset()

    def reset(self) -> None:
        self.due_ns = None
        self.calls = 0
        self.failures = 0     # returned False
        self.errors = 0       # raised
        self.last_ns = None
        self.last_gap_ns = None
        self.max_gap_ns = 0

    def snapshot(self) -> dict:
        return {"interval_ms": self.interval_ns / 1e6, "calls": self.calls, "failures": self.failures,
                "errors": self.errors, "last_gap_ms": None if self.last_gap_ns is None else self.last_gap_ns / 1e6,
                "max_gap_ms": self.max_gap_ns / 1e6}
