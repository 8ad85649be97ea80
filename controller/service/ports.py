"""The service's ports: what a transport hands the service each period (``Measurement``) and the
transport interface itself (``ServiceIO``). The CAN transport (controller/service/can_io.py) and test
doubles implement ``ServiceIO``; the service (controller/service/hoist.py) only sees these.
"""
from __future__ import annotations

import abc
from dataclasses import dataclass

from io_adapters.can.status import InputStatus
from io_adapters.states import HoistingPhase, InterlockState, Reason, ServiceState

__all__ = ["Measurement", "ServiceIO", "PHASE_IDLE", "PHASE_ACCEL", "PHASE_CONST", "PHASE_DECEL", "PHASE_STOPPED"]

# the PLC's hoisting phases under the service's short names
PHASE_IDLE, PHASE_ACCEL, PHASE_CONST, PHASE_DECEL, PHASE_STOPPED = HoistingPhase


@dataclass(slots=True)
class Measurement:
    """Latest inputs (SI): tensions [N], strokes [m], coil currents [A], drum position s [m] (distance
    travelled along the trip) and speed sdot [m/s], hoisting phase, the PLC's trip plan, and the input health the transport found this period
    (``inputs``, an ``InputStatus``; 0 healthy; ``fresh``: the bit mask of the tensions, strokes and coil currents
    received anew, ``gap``: those that came after a gap in their stream). The service maps ``inputs`` to an interlock reason
    (controller/safety/health.py ``input_reason``)."""

    T1: float = 0.0
    T2: float = 0.0
    xm1: float = 0.0
    xm2: float = 0.0
    I1: float = 0.0
    I2: float = 0.0
    s: float = 0.0
    sdot: float = 0.0
    phase: HoistingPhase = HoistingPhase.IDLE
    # the PLC's trip plan (HOIST_Trip): direction (0 up, 1 down), declared payload (flag, kg), lift [m],
    # v_max [m/s], a_h [m/s^2]; HoistService starts them at the configured trip
    down: float = 0.0
    payload_declared: float = 0.0
    payload_kg: float = 0.0
    lift: float = 0.0
    v_max: float = 0.0
    a_h: float = 0.0
    inputs: InputStatus = InputStatus(0)
    # which of T1, T2, xm1, xm2, I1, I2 (bits 0..5) carry a sample received since the previous period; a
    # transport that cannot tell reports every one as new
    fresh: int = 0b111111
    # which of them (bits as in ``fresh``) arrived after a gap in their frame stream longer than two of
    # its cycles (a scheduling stall of the sender or of the bus): the value is new, its history is not
    gap: int = 0


class ServiceIO(abc.ABC):
    """Transport of the service: one reader, one writer. Implementations never raise from these
    methods on bad input; they report it in ``Measurement.inputs``. RT-safe implementations only."""

    @abc.abstractmethod
    def read(self, now_s: float, m: Measurement) -> None:
        """Fill ``m`` with the latest inputs and their health at ``now_s`` (the service clock, s)."""

    @abc.abstractmethod
    def write_setpoints(self, I1: float, I2: float, enable: bool) -> None:
        """Send the coil-current setpoints [A]."""

    @abc.abstractmethod
    def write_status(self, state: InterlockState, reason: Reason, eta: float, margin: float, overruns: int = 0,
                     service_state: ServiceState = ServiceState.ACTIVE) -> None:
        """Interlock state/reason, eta, margin, loop overruns and the service lifecycle state (ACTIVE, or
        INACTIVE after a stop, FAULT while holding fail-safe). The transport withdraws the PLC heartbeat
        unless state is OK/WARN and the service is ACTIVE."""

    def write_advisory(self, decision: int, reason: int, a_permitted: float, predicted_Ms: float, payload_kg: float,
                       ecc_m: float) -> None:
        """The pre-trip answer to the PLC (CTRL_Advisory; docs/envelope.md). A transport without a PLC
        link ignores it."""
