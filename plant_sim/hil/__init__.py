"""The CAN-attached simulated plant (hardware-in-the-loop stand-in for the hoist) and its bench helpers:
fault schedules, the plant-side record, the lock-step driver."""
from plant_sim.hil.schedule import FAULT_KINDS, FaultSchedule, PlantRecord, ScheduleError, run_lockstep

__all__ = ["FaultSchedule", "PlantRecord", "ScheduleError", "FAULT_KINDS", "run_lockstep"]
