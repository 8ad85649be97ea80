"""The bench's wrapper around the service: a `LoopComponents` that hands every phase and lifecycle
callback to a `HoistService` and lets a bench (the demo's plant node, a replayed log) act around the
service's read and write. Not RT-safe (bench harness)."""
from __future__ import annotations

from controller.runtime import LoopComponents
from controller.service.hoist import HoistService


class ServiceDriver(LoopComponents):
    """Subclasses override `before_read` (bring the period's inputs) and `after_write` (collect what the
    period produced); the service's own phases run unchanged in between."""

    def __init__(self, service: HoistService) -> None:
        self.service = service

    def before_read(self) -> None:
        """The bench's inputs of this period, before the service reads them."""

    def after_write(self) -> None:
        """What this period produced, after the service wrote it (also after the fail-safe)."""

    def read(self) -> None:
        self.before_read()
        self.service.read()

    def update(self, t_ns: int, periods: int) -> None:
        self.service.update(t_ns, periods)

    def enforce_limits(self) -> None:
        self.service.enforce_limits()

    def write(self) -> None:
        self.service.write()
        self.after_write()

    def failsafe(self) -> None:
        self.service.failsafe()

    # lifecycle callbacks are the service's (estimator/health reset, start/stop events, internal faults)
    def on_activate(self):
        return self.service.on_activate()

    def on_deactivate(self):
        return self.service.on_deactivate()

    def on_error(self):
        return self.service.on_error()
