"""CAN I/O of the hoist controller and of the CAN-attached plant (docs/can-bus.md).

* ``e2e``      CRC-8/SAE-J1850 and the E2E Profile-1 style counter/CRC checks
* ``codec``    cantools-based FrameCodec over config/hoist.dbc (never raises; counted rejections), on
  ``dbc`` (the DBC's frame and signal specs) and ``plans`` (per-frame encode/decode plans built once)
* ``bus``      interface registry, open_bus(), CanBus (non-blocking send/poll, filters, error frames)
* ``table``    SignalTable: latest value + receive time per signal, staleness
* ``adapters`` SensorAdapter, DriverAdapter, PlcAdapter (controller_adapters) and PlantSensorTx,
  PlantDriverRx (plant_adapters) over the base classes of adapter_base
* ``status``   InputStatus, the input health SensorAdapter.fill reports, and the device status bits
* ``faults``   FaultInjector, the plant-side transmitter's fault-injection hook
* ``busload``  bus-load budget from the DBC cycle times
* ``lockstep`` the tick/ack channel of lock-step HIL runs (service and plant take turns per period)

Imports nothing from controller/ or plant_sim/; the state enums both sides share are io_adapters/states.py.
"""
from io_adapters.can.adapters import (IN_BUS, IN_DEVICE_FAULT, IN_REJECTED, IN_STALE, MEASUREMENT, PLC_FRAMES,
                                      SENSOR_FRAMES, SERVICE_STATES, SETPOINT_FRAMES, CanAdapter, Code, DriverAdapter,
                                      PlantDriverRx, PlantSensorTx, PlcAdapter, Result, RxAdapter, SensorAdapter,
                                      TxAdapter)
from io_adapters.can.bus import INTERFACES, CanBus, InterfaceSpec, decode_error_frame, open_bus, register_interface
from io_adapters.can.busload import budget, format_table, frame_bits
from io_adapters.can.codec import DEFAULT_DBC_PATH, FrameCodec, FrameSpec, SignalSpec, frame_specs, load_dbc
from io_adapters.can.e2e import CounterCheck, crc8_sae_j1850, e2e_crc
from io_adapters.can.faults import FaultInjector
from io_adapters.can.status import REJECT_CLASSES, DriverFault, InputStatus, LoadCellStatus, SuspensionStatus
from io_adapters.can.table import SignalTable

__all__ = ["IN_BUS", "IN_DEVICE_FAULT", "IN_REJECTED", "IN_STALE", "MEASUREMENT", "PLC_FRAMES", "SENSOR_FRAMES", "SERVICE_STATES",
           "SETPOINT_FRAMES", "CanAdapter", "Code", "DriverAdapter", "PlantDriverRx", "PlantSensorTx", "PlcAdapter",
           "Result", "RxAdapter", "SensorAdapter", "TxAdapter", "InputStatus", "REJECT_CLASSES", "LoadCellStatus",
           "SuspensionStatus", "DriverFault", "INTERFACES", "CanBus", "InterfaceSpec", "decode_error_frame",
           "open_bus", "register_interface", "budget", "format_table", "frame_bits", "DEFAULT_DBC_PATH",
           "FrameCodec", "FrameSpec", "SignalSpec", "frame_specs", "load_dbc", "CounterCheck", "crc8_sae_j1850",
           "e2e_crc", "FaultInjector", "SignalTable"]
