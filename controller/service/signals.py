"""Signals of `hoistctl run`, from process start to exit (docs/deployment.md, "Signals").

No signal a service receives ends it without the orderly stop (fail-safe currents, the ``stop`` record,
exit status 0), at any time:

* from process start (`hold_at_start`, the first thing `hoistctl run` does, before the heavy imports
  and the kernel compilation): SIGUSR1 (`hoistctl ack`) is blocked, so an acknowledgement sent before
  the service is ready can neither kill it (its default action) nor count; SIGTERM/SIGINT are noted and
  the service stops in order right after start-up; SIGHUP/SIGUSR2 are noted and ignored.
* while the loop runs (`RunSignals`): SIGTERM/SIGINT request the orderly stop; SIGUSR1 requests an
  acknowledgement (a flag served by the next control period; an acknowledgement sent before this point
  was pending and is discarded, counted in ``acks_discarded``); SIGHUP and SIGUSR2 are counted and
  ignored. SIGHUP conventionally means reload: the service does not reload, because swapping the
  control law's or the interlock's parameters under a running trip is not safe; a new configuration is
  applied by `hoistctl check-config` and a restart between trips.
* after the loop (`RunSignals.settle`): all five are ignored (SIG_IGN, which the interpreter keeps
  through its shutdown, where a Python handler would be reset to the default action and a late
  SIGUSR1 or SIGTERM would kill the process after its stop record).

Every handler only appends to a list or sets a flag: nothing runs on the loop's behalf. Not RT-safe
(installation); the handlers are signal-safe.
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Callable

__all__ = ["hold_at_start", "early", "RunSignals", "STOP_SIGNALS", "IGNORED_SIGNALS", "ACK_SIGNAL"]

STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
IGNORED_SIGNALS = (signal.SIGHUP, signal.SIGUSR2)
ACK_SIGNAL = signal.SIGUSR1
ALL = STOP_SIGNALS + IGNORED_SIGNALS + (ACK_SIGNAL,)


class _Early:
    """What arrived between process start and the loop's handlers."""

    def __init__(self) -> None:
        self.held = False
        self.stop: list[int] = []
        self.ignored: list[int] = []

    def on_stop(self, signum, frame) -> None:  # noqa: ARG002 - signal handler signature
        if len(self.stop) < 8:   # bounded: a storm is remembered by its first few
            self.stop.append(signum)

    def on_ignored(self, signum, frame) -> None:  # noqa: ARG002
        if len(self.ignored) < 1024:
            self.ignored.append(signum)


early = _Early()


def hold_at_start() -> None:
    """Block SIGUSR1 and install the start-up handlers (module docstring). Call first thing in the main
    thread, before any other thread starts (threads inherit the blocked mask). Not RT-safe."""
    if threading.current_thread() is not threading.main_thread():
        raise RuntimeError("hold_at_start must run in the main thread")
    for s in STOP_SIGNALS:
        signal.signal(s, early.on_stop)
    for s in IGNORED_SIGNALS:
        signal.signal(s, early.on_ignored)
    # last: a supervisor (or a test) that sees SIGUSR1 blocked in /proc/<pid>/status may rely on the stop
    # handlers being in place already (blocking first left a window where SIGTERM still killed)
    signal.pthread_sigmask(signal.SIG_BLOCK, {ACK_SIGNAL})
    early.held = True


class RunSignals:
    """The loop's handlers: ``request_stop()`` on SIGTERM/SIGINT, ``request_ack()`` on SIGUSR1, SIGHUP and
    SIGUSR2 counted. A stop requested during start-up is passed on at ``install``. Main thread only."""

    def __init__(self, request_stop: Callable[[], object], request_ack: Callable[[], object] | None) -> None:
        self._request_stop = request_stop
        self._request_ack = request_ack
        self.received: list[int] = list(early.stop[:8])
        self.stops = len(early.stop)
        self.ignored = {signal.Signals(s).name: 0 for s in IGNORED_SIGNALS}
        for s in early.ignored:
            self.ignored[signal.Signals(s).name] += 1
        self.acks = 0
        self.acks_discarded = 0

    def _on_stop(self, signum, frame) -> None:  # noqa: ARG002
        self.stops += 1
        if len(self.received) < 8:
            self.received.append(signum)
        self._request_stop()

    def _on_ack(self, signum, frame) -> None:  # noqa: ARG002
        self.acks += 1
        if self._request_ack is not None:
            self._request_ack()

    def _on_ignored(self, signum, frame) -> None:  # noqa: ARG002
        self.ignored["SIGHUP" if signum == signal.SIGHUP else "SIGUSR2"] += 1

    def install(self) -> "RunSignals":
        if threading.current_thread() is not threading.main_thread():
            raise RuntimeError("signal handlers can only be installed from the main thread")
        for s in STOP_SIGNALS:
            signal.signal(s, self._on_stop)
        for s in IGNORED_SIGNALS:
            signal.signal(s, self._on_ignored)
        signal.signal(ACK_SIGNAL, self._on_ack)
        # an acknowledgement sent before the service was ready is pending in the blocked mask: discard it
        while signal.sigtimedwait({ACK_SIGNAL}, 0) is not None:
            self.acks_discarded += 1
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {ACK_SIGNAL})
        if self.received:
            self._request_stop()
        return self

    def settle(self) -> None:
        """After the loop: ignore every handled signal until the process exits."""
        for s in ALL:
            signal.signal(s, signal.SIG_IGN)
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {ACK_SIGNAL})

    def stats(self) -> dict:
        return {"stop": [signal.Signals(s).name for s in self.received], "stops": self.stops,
                "ignored": dict(self.ignored), "acks": self.acks, "acks_discarded": self.acks_discarded}
