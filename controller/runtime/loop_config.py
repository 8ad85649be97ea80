"""Settings of the fixed-rate loop: ``LoopConfig`` (rate, fault policy, hook intervals, histogram
range) and ``FaultPolicy``. Not RT-safe (validated once, at construction).
"""
from __future__ import annotations

import enum
from dataclasses import dataclass

__all__ = ["FaultPolicy", "LoopConfig"]


class FaultPolicy(enum.Enum):
    STOP = "stop"
    HOLD_FAILSAFE = "hold_failsafe"


@dataclass
class LoopConfig:
    """Loop settings. Give ``period_ns`` or ``rate_hz`` (default 1 kHz)."""

    rate_hz: float | None = None
    period_ns: int | None = None
    fault_policy: FaultPolicy | str = FaultPolicy.STOP
    watchdog_interval_ns: int | None = None
    status_interval_ns: int | None = None
    kick_watchdog_in_fault: bool = True   # the loop is alive and commanding fail-safe; STATUS says FAULT
    publish_every: int = 1                # call publish() every n-th cycle
    histogram_min_ns: int = 100
    histogram_max_ns: int = 10_000_000_000
    histogram_buckets_per_decade: int = 50

    def __post_init__(self) -> None:
        if self.period_ns is None:
            rate = 1000.0 if self.rate_hz is None else float(self.rate_hz)
            if rate <= 0:
                raise ValueError("rate_hz must be > 0")
            self.period_ns = int(round(1e9 / rate))
        self.period_ns = int(self.period_ns)
        if self.period_ns <= 0:
            raise ValueError("period_ns must be > 0")
        self.rate_hz = 1e9 / self.period_ns
        self.fault_policy = FaultPolicy(self.fault_policy)
        if self.publish_every < 1:
            raise ValueError("publish_every must be >= 1")
        for name in ("watchdog_interval_ns", "status_interval_ns"):
            v = getattr(self, name)
            if v is not None and v <= 0:
                raise ValueError(f"{name} must be > 0")
