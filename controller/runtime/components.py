"""What the fixed-rate loop drives and what it hands back: ``LoopComponents`` (the phases and lifecycle
callbacks) and ``CycleSample`` (the timing of the cycle just run). See controller/runtime/loop.py.
"""
from __future__ import annotations

import abc

__all__ = ["LoopComponents", "CycleSample", "PHASES"]

PHASES = ("read", "update", "limits", "write")


class LoopComponents(abc.ABC):
    """What the loop drives (after ros2_control's controller interface). The four phases and
    ``failsafe`` are required; each cycle is ``read() -> update(t_ns, periods) -> enforce_limits() ->
    write()``.

    ``failsafe()`` must command the fail-safe coil currents (and be idempotent: the runtime calls it on
    a fault, every cycle while holding fail-safe, and on every stop). ``publish(sample)`` is optional:
    it receives the loop's reused ``CycleSample`` (copy what you keep). The ``on_*`` lifecycle callbacks
    are optional; returning False refuses the transition, raising sends the loop to FAULT.
    """

    @abc.abstractmethod
    def read(self) -> None:
        """Acquire inputs (load cells, coil currents)."""

    @abc.abstractmethod
    def update(self, t_ns: int, periods: int) -> None:
        """Run the control law. ``t_ns``: the cycle's deadline on the loop clock [ns]; ``periods``: control
        periods since the previous update of this run (1 normally; more after the loop skipped periods
        on an overrun; 1 on the first update of a run). Components use ``periods`` rather than timing
        the loop again."""

    @abc.abstractmethod
    def enforce_limits(self) -> None:
        """Clamp / check the command against the actuator and safety limits."""

    @abc.abstractmethod
    def write(self) -> None:
        """Send the command."""

    @abc.abstractmethod
    def failsafe(self) -> None:
        """Command the fail-safe currents."""

    def publish(self, sample: "CycleSample") -> None:  # optional
        """Telemetry of one cycle; default: none (the loop then does not call it)."""

    def _accept(self) -> bool | None:
        """Default lifecycle callback: nothing to do, the transition goes ahead."""
        return None

    # on_error: called once when the loop enters FAULT (after failsafe())
    on_configure = on_activate = on_deactivate = on_cleanup = on_shutdown = on_error = _accept


class CycleSample:
    """Timing of the cycle just run; one object, overwritten every cycle (ns unless noted)."""

    __slots__ = ("cycle", "grid_index", "deadline_ns", "wake_ns", "wake_latency_ns", "read_ns", "update_ns",
                 "limits_ns", "write_ns", "step_ns", "overruns", "skipped_periods", "faulted")

    def __init__(self) -> None:
        self.cycle = 0            # cycles run so far in this run(), 0-based index of this one
        self.grid_index = 0       # k of the deadline t0 + k * period
        self.deadline_ns = 0
        self.wake_ns = 0
        self.wake_latency_ns = 0
        self.read_ns = self.update_ns = self.limits_ns = self.write_ns = 0   # the phases' durations
        self.step_ns = 0          # read start .. write end
        self.overruns = 0
        self.skipped_periods = 0
        self.faulted = False

    def as_dict(self) -> dict:
        return {k: getattr(self, k) for k in self.__slots__}
