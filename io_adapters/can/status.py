"""Input health as the CAN transport finds it, decoded once: the typed status ``InputStatus`` that
``SensorAdapter.fill`` returns, the device status bits it is decoded from (config/hoist.dbc comments)
and the classes of rejected frames (io_adapters/can/codec.py REJECT_REASONS; a test checks they partition it).

The controller maps an ``InputStatus`` to an interlock reason in one place
(controller/safety/health.py ``input_reason``); nothing else decodes these bits again.
"""
from __future__ import annotations

import enum

__all__ = ["InputStatus", "STATUS", "REJECT_CLASSES", "LoadCellStatus", "SuspensionStatus", "DriverFault",
           "SENSOR_STATUS_SIGNALS", "DRIVER_STATUS_SIGNALS", "IN_STALE", "IN_REJECTED", "IN_DEVICE_FAULT", "IN_BUS",
           "LC_OVERLOAD", "LC_UNDERLOAD", "LC_SENSOR_FAULT", "LC_NOT_CALIBRATED", "SUSP_OUT_OF_RANGE",
           "SUSP_SENSOR_FAULT", "DRV_SETPOINT_TIMEOUT", "DRV_SETPOINT_E2E", "DRV_OVERCURRENT", "DRV_OPEN_COIL",
           "DRV_OVERTEMP", "DRV_UNDERVOLTAGE", "DRV_INTERNAL"]


class InputStatus(enum.IntFlag):
    """What ``SensorAdapter.fill`` found this period (0: healthy)."""

    STALE = 1             # a signal is older than its timeout (or never received)
    BUS = 2               # bus error-passive / bus-off, or receive errors since the last fill
    SENSOR_STATUS = 4     # a load-cell or displacement-sensor status bit is set
    DRIVER_FAULT = 8      # a current-driver fault bit is set
    # frames rejected since the last fill, by class (REJECT_CLASSES)
    E2E_CRC = 16
    E2E_COUNTER = 32
    RANGE = 64
    INVALID = 128
    # the transport's rate policy on remote (RTR) frames, which are never decoded (io_adapters/can/bus.py):
    # set by the service's transport (controller/service/can_io.py), never by SensorAdapter.fill
    RTR_STORM = 256


#: every InputStatus value, indexed by its integer: the hot path builds the flags as plain ints and
#: returns ``STATUS[flags]`` (a tuple index; calling the IntFlag costs ~50 times more)
STATUS = tuple(InputStatus(i) for i in range(1 << len(InputStatus)))

#: rejected-frame class -> the codec reject reasons it counts (a partition of REJECT_REASONS)
REJECT_CLASSES = (
    (InputStatus.E2E_CRC, ("crc",)),
    (InputStatus.E2E_COUNTER, ("counter_invalid", "counter_repeated", "counter_skipped")),
    (InputStatus.RANGE, ("out_of_range", "non_finite")),
    (InputStatus.INVALID, ("wrong_dlc", "decode_error", "invalid_enum", "unknown_id", "remote_frame", "fd_frame",
                           "extended_id", "not_a_message", "error_frame")),
)


class LoadCellStatus(enum.IntFlag):
    """LC1_Tension.Status / LC2_Tension.Status bits."""

    OVERLOAD = 1
    UNDERLOAD = 2
    SENSOR_FAULT = 4
    NOT_CALIBRATED = 8


class SuspensionStatus(enum.IntFlag):
    """SUSP1_Displacement.Status / SUSP2_Displacement.Status bits."""

    OUT_OF_RANGE = 1
    SENSOR_FAULT = 2


class DriverFault(enum.IntFlag):
    """MRD1_Status.FaultBits / MRD2_Status.FaultBits."""

    SETPOINT_TIMEOUT = 1
    SETPOINT_E2E = 2
    OVERCURRENT = 4
    OPEN_COIL = 8
    OVERTEMP = 16
    UNDERVOLTAGE = 32
    INTERNAL = 128


#: (table key, mask of the bits that mean a fault) of the device status signals
SENSOR_STATUS_SIGNALS = (("LC1_Tension.Status", 0xF), ("LC2_Tension.Status", 0xF),
                         ("SUSP1_Displacement.Status", 0xF), ("SUSP2_Displacement.Status", 0xF))
DRIVER_STATUS_SIGNALS = (("MRD1_Status.FaultBits", 0xFF), ("MRD2_Status.FaultBits", 0xFF))

# short names: IN_* are InputStatus values; the device bits are plain ints, for the plant node's per-period
# bit arithmetic (an IntFlag operator costs microseconds)
IN_STALE = InputStatus.STALE
IN_BUS = InputStatus.BUS
IN_DEVICE_FAULT = InputStatus.SENSOR_STATUS | InputStatus.DRIVER_FAULT
IN_REJECTED = InputStatus.E2E_CRC | InputStatus.E2E_COUNTER | InputStatus.RANGE | InputStatus.INVALID
LC_OVERLOAD, LC_UNDERLOAD, LC_SENSOR_FAULT, LC_NOT_CALIBRATED = (b.value for b in LoadCellStatus)
SUSP_OUT_OF_RANGE, SUSP_SENSOR_FAULT = (b.value for b in SuspensionStatus)
(DRV_SETPOINT_TIMEOUT, DRV_SETPOINT_E2E, DRV_OVERCURRENT, DRV_OPEN_COIL, DRV_OVERTEMP, DRV_UNDERVOLTAGE,
 DRV_INTERNAL) = (b.value for b in DriverFault)
