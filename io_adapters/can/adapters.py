"""The CAN adapters under one import path (``from io_adapters.can.adapters import ...``).

* io_adapters/can/adapter_base.py         Code, Result, CanAdapter, RxAdapter, TxAdapter, the frame groups
* io_adapters/can/controller_adapters.py  SensorAdapter, DriverAdapter, PlcAdapter (the service's side)
* io_adapters/can/plant_adapters.py       PlantSensorTx, PlantDriverRx (the CAN-attached plant's side)
* io_adapters/can/status.py               InputStatus (what SensorAdapter.fill reports), device status bits
"""
from io_adapters.can.adapter_base import (PLC_FRAMES, SENSOR_FRAMES, SETPOINT_FRAMES, CanAdapter, Code, Result,
                                          RxAdapter, TxAdapter)
from io_adapters.can.controller_adapters import MEASUREMENT, SERVICE_STATES, DriverAdapter, PlcAdapter, SensorAdapter
from io_adapters.can.plant_adapters import PlantDriverRx, PlantSensorTx
from io_adapters.can.status import (DRV_INTERNAL, DRV_OPEN_COIL, DRV_OVERCURRENT, DRV_OVERTEMP, DRV_SETPOINT_E2E,
                                    DRV_SETPOINT_TIMEOUT, DRV_UNDERVOLTAGE, IN_BUS, IN_DEVICE_FAULT, IN_REJECTED,
                                    IN_STALE, LC_NOT_CALIBRATED, LC_OVERLOAD, LC_SENSOR_FAULT, LC_UNDERLOAD,
                                    SUSP_OUT_OF_RANGE, SUSP_SENSOR_FAULT, DriverFault, InputStatus, LoadCellStatus,
                                    SuspensionStatus)

__all__ = ["SERVICE_STATES", "Code", "Result", "CanAdapter", "RxAdapter", "TxAdapter", "SensorAdapter",
           "DriverAdapter", "PlcAdapter", "PlantSensorTx", "PlantDriverRx", "SENSOR_FRAMES", "SETPOINT_FRAMES",
           "PLC_FRAMES", "MEASUREMENT", "InputStatus", "LoadCellStatus", "SuspensionStatus", "DriverFault",
           "IN_STALE", "IN_REJECTED", "IN_DEVICE_FAULT", "IN_BUS", "LC_OVERLOAD", "LC_UNDERLOAD", "LC_SENSOR_FAULT",
           "LC_NOT_CALIBRATED", "SUSP_OUT_OF_RANGE", "SUSP_SENSOR_FAULT", "DRV_SETPOINT_TIMEOUT", "DRV_SETPOINT_E2E",
           "DRV_OVERCURRENT", "DRV_OPEN_COIL", "DRV_OVERTEMP", "DRV_UNDERVOLTAGE", "DRV_INTERNAL"]
