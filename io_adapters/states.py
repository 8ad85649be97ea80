"""The states that travel on the bus, one enum per kind (docs/can-bus.md, config/hoist.dbc VAL_ tables).

Wire states are IntEnums whose values are the DBC codes, so a member goes into a frame as it is and the
controller (controller/safety/interlock.py, controller/runtime/lifecycle.py, controller/service) and the
CAN-attached plant (plant_sim/hil/can_node.py) compare against the same names:

* ``InterlockState``  CTRL_Interlock.State: the interlock state machine (docs/interlocks.md)
* ``Reason``          CTRL_Interlock.Reason: why the interlock is in its state (docs/interlocks.md)
* ``ServiceState``    CTRL_Heartbeat.ServiceState: the service lifecycle (docs/runtime.md)
* ``HoistingPhase``   HOIST_Encoder.Phase: the hoisting phase the PLC reports

``InterlockState``, ``Reason`` and ``HoistingPhase`` print as integers, as the bare codes they replace
did (event log, telemetry and CSV values are unchanged); ``ServiceState`` prints as its name, as the
lifecycle state always has.

States that stay inside a node are string enums (their value is what ``stats()`` reports):

* ``BusState``        the CAN controller's error state (io_adapters/can/bus.py)
* ``AdapterState``    the lifecycle of one CAN adapter (io_adapters/can/adapter_base.py)

Imports nothing from controller/ or plant_sim/ (both sides import it; it pulls in neither python-can
nor cantools).
"""
from __future__ import annotations

import enum

__all__ = ["InterlockState", "Reason", "ServiceState", "HoistingPhase", "BusState", "AdapterState"]


class InterlockState(enum.IntEnum):
    """CTRL_Interlock.State. A state >= TRIP is latched (no PLC heartbeat); a state >= FAULT commands
    the fail-safe currents. STARTUP is the latch of a new process until the first acknowledged healthy
    evaluation: not a fault (no cause has been seen), and replaced by TRIP/FAULT with the cause as
    soon as a condition is found."""

    OK = 0
    WARN = 1
    TRIP = 2
    FAULT = 3
    STARTUP = 4

    @property
    def severity(self) -> int:
        """Rank for "worst state" reports: OK 0, WARN 1, STARTUP 2 (not armed yet: below any decision
        on a cause), TRIP 3, FAULT 4. The codes are DBC values and do not order by seriousness."""
        return _SEVERITY[self]


_SEVERITY = {InterlockState.OK: 0, InterlockState.WARN: 1, InterlockState.STARTUP: 2, InterlockState.TRIP: 3,
             InterlockState.FAULT: 4}


class Reason(enum.IntEnum):
    """CTRL_Interlock.Reason. The DBC label of a member is its name in lower case (``label``); the
    meaning and the state each leads to are the table of controller/safety/interlock.py REASONS."""

    NONE = 0
    MARGIN_LOW = 1
    ETA_LIMIT = 2
    INPUT_STALE = 3
    INPUT_INVALID = 4
    INTERNAL = 5
    STARTUP = 6
    ETA_PREDICTED = 7
    SLACK_ROPE = 8
    TIGHT_ROPE = 9
    LOAD_IMPLAUSIBLE = 10
    INPUT_STUCK = 11
    INPUT_RANGE = 12
    INPUT_NAN = 13
    E2E_CRC = 14
    E2E_COUNTER = 15
    SENSOR_STATUS = 16
    DRIVER_FAULT = 17
    DRIVER_TRACKING = 18
    BUS_ERROR = 19
    OVERRUN_BURST = 20
    OBSERVER_NIS = 21
    CONFIG_INTEGRITY = 22
    SHUTDOWN = 23
    ENCODER_SPEED = 24
    ENCODER_POSITION = 25
    MARGIN_PREDICTED = 26
    EVENT_LOG = 30
    RTR_STORM = 31
    INPUT_REPLAY = 32

    @property
    def label(self) -> str:
        return self.name.lower()


class ServiceState(enum.IntEnum):
    """CTRL_Heartbeat.ServiceState, which is the lifecycle state of the control loop (after ros2_control
    managed nodes; controller/runtime/lifecycle.py uses this enum as its ``State``). Prints as its name
    (status lines, LifecycleError messages, ``stats_snapshot()["state"]``); encodes as its integer."""

    def __str__(self) -> str:
        return self.name

    def __format__(self, spec: str) -> str:
        return format(self.name, spec)

    UNCONFIGURED = 0
    INACTIVE = 1
    ACTIVE = 2
    FAULT = 3
    FINALIZED = 4


class HoistingPhase(enum.IntEnum):
    """HOIST_Encoder.Phase: the PLC's hoisting phase (the DBC labels are the names in lower case)."""

    IDLE = 0
    ACCELERATION = 1
    CONSTANT = 2
    DECELERATION = 3
    STOPPED = 4


class AdvisoryDecision(enum.IntEnum):
    """CTRL_Advisory.Decision: the pre-trip answer to the PLC's planned trip (docs/envelope.md)."""

    PERMITTED = 0
    REDUCED = 1       # permitted at the reduced acceleration and deceleration of AccelPermitted
    REFUSED = 2
    UNAVAILABLE = 3   # no envelope table loaded, or no trip planned yet


class AdvisoryReason(enum.IntEnum):
    """CTRL_Advisory.Reason: why a trip was reduced or refused."""

    NONE = 0
    ENVELOPE = 1        # the table predicts a margin below the reserve (at every acceleration, when refused)
    OUTSIDE_TABLE = 2   # the trip or the measured load lies outside the table: never extrapolated
    NO_TABLE = 3
    NOT_AT_REST = 4     # the load cells were not at rest when the trip was planned


class BusState(enum.StrEnum):
    """Error state of the CAN controller (ISO 11898-1 fault confinement), as SocketCAN reports it."""

    ERROR_ACTIVE = "error_active"
    ERROR_WARNING = "error_warning"
    ERROR_PASSIVE = "error_passive"
    BUS_OFF = "bus_off"


class AdapterState(enum.StrEnum):
    """Lifecycle of a CAN adapter: unconfigured -> (configure) -> inactive -> (activate) -> active."""

    UNCONFIGURED = "unconfigured"
    INACTIVE = "inactive"
    ACTIVE = "active"
