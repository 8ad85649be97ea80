"""Lifecycle state machine of the loop (after ros2_control / ROS 2 managed nodes) and stop signals.

States and transitions::

    UNCONFIGURED --configure--> INACTIVE --activate--> ACTIVE   (run() executes in ACTIVE)
    ACTIVE --deactivate--> INACTIVE --cleanup--> UNCONFIGURED
    UNCONFIGURED | INACTIVE | ACTIVE | FAULT --shutdown--> FINALIZED   (terminal)
    UNCONFIGURED | INACTIVE | ACTIVE --fault--> FAULT     (taken by the runtime on an error)
    FAULT --recover--> UNCONFIGURED

Any other transition raises ``LifecycleError`` naming the current state, the requested transition and
the transitions allowed from that state. ``State`` is ``io_adapters.states.ServiceState``: the
lifecycle state is what the PLC heartbeat carries (CTRL_Heartbeat.ServiceState).

``StopSignals`` installs SIGTERM/SIGINT handlers that call a ``request_stop`` callable (main thread
only) and puts the previous handlers back on ``restore()`` / context exit.
"""
from __future__ import annotations

import signal
import threading
from collections.abc import Callable, Iterable

from io_adapters.states import ServiceState

__all__ = ["State", "LifecycleError", "Lifecycle", "TRANSITIONS", "StopSignals", "install_stop_signals"]


#: the lifecycle states are the service states the PLC heartbeat carries (CTRL_Heartbeat.ServiceState):
#: one enum for both; it prints as its name
State = ServiceState

_U, _I, _A, _F, _X = State.UNCONFIGURED, State.INACTIVE, State.ACTIVE, State.FINALIZED, State.FAULT

#: transition name -> (states it is allowed from, target state)
TRANSITIONS: dict[str, tuple[frozenset[State], State]] = {
    "configure": (frozenset({_U}), _I),
    "activate": (frozenset({_I}), _A),
    "deactivate": (frozenset({_A}), _I),
    "cleanup": (frozenset({_I}), _U),
    "shutdown": (frozenset({_U, _I, _A, _X}), _F),
    "fault": (frozenset({_U, _I, _A}), _X),
    "recover": (frozenset({_X}), _U),
}


def allowed_from(state: State) -> list[str]:
    """Names of the transitions allowed from ``state`` (table order)."""
    return [name for name, (src, _) in TRANSITIONS.items() if state in src]


class LifecycleError(RuntimeError):
    """An invalid lifecycle transition or an action in the wrong state."""

    def __init__(self, state: State, transition: str, reason: str | None = None) -> None:
        self.state = state
        self.transition = transition
        self.allowed = allowed_from(state)
        if reason is None:
            allowed = ", ".join(self.allowed) if self.allowed else "none (terminal state)"
            reason = f"allowed from {state}: {allowed}"
        super().__init__(f"invalid lifecycle transition {transition!r} from state {state} ({reason})")


class Lifecycle:
    """The bare state machine; thread-safe transitions. The loop owns one."""

    def __init__(self, initial: State = State.UNCONFIGURED) -> None:
        self._state = initial
        self._lock = threading.RLock()
        self.history: list[tuple[State, str, State]] = []

    @property
    def state(self) -> State:
        return self._state

    def check(self, transition: str) -> State:
        """Target state of ``transition`` from the current state; raises LifecycleError if invalid."""
        try:
            src, dst = TRANSITIONS[transition]
        except KeyError:
            raise LifecycleError(self._state, transition,
                                 f"unknown transition; known: {', '.join(TRANSITIONS)}") from None
        if self._state not in src:
            raise LifecycleError(self._state, transition)
        return dst

    def require(self, action: str, *states: State) -> None:
        """Raise LifecycleError unless the current state is one of ``states``."""
        if self._state not in states:
            need = " or ".join(str(s) for s in states)
            raise LifecycleError(self._state, action, f"{action!r} requires state {need}")

    def apply(self, transition: str) -> State:
        """Take ``transition``; return the new state."""
        with self._lock:
            dst = self.check(transition)
            self.history.append((self._state, transition, dst))
            self._state = dst
            return dst


class StopSignals:
    """SIGTERM/SIGINT -> ``request_stop()``, for the lifetime of the object (or ``with`` block).

    Python runs signal handlers in the main thread between bytecodes, so ``request_stop`` must only set
    a flag (``ControlLoop.request_stop`` does). Installing handlers is only possible from the main
    thread; anywhere else ``install`` raises RuntimeError. ``restore`` puts the previous handlers back.
    """

    def __init__(self, request_stop: Callable[[], object],
                 signals: Iterable[int] = (signal.SIGTERM, signal.SIGINT)) -> None:
        self._request_stop = request_stop
        self.signals = tuple(signals)
        self._previous: dict[int, object] = {}
        self.received: list[int] = []

    def _handler(self, signum, frame) -> None:  # noqa: ARG002 - signal handler signature
        self.received.append(signum)
        self._request_stop()

    @property
    def installed(self) -> bool:
        return bool(self._previous)

    def install(self) -> "StopSignals":
        if threading.current_thread() is not threading.main_thread():
            raise RuntimeError("signal handlers can only be installed from the main thread")
        if self._previous:
            return self
        for s in self.signals:
            self._previous[s] = signal.signal(s, self._handler)
        return self

    def restore(self) -> None:
        for s, prev in self._previous.items():
            signal.signal(s, prev if prev is not None else signal.SIG_DFL)
        self._previous.clear()

    def __enter__(self) -> "StopSignals":
        return self.install()

    def __exit__(self, *exc) -> None:
        self.restore()


def install_stop_signals(request_stop: Callable[[], object],
                         signals: Iterable[int] = (signal.SIGTERM, signal.SIGINT)) -> StopSignals:
    """Install and return a ``StopSignals`` (call ``.restore()`` when done)."""
    return StopSignals(request_stop, signals).install()
