"""Service runtime: the fixed-rate control loop, its clocks, timing statistics, lifecycle and
real-time set-up (after ros2_control). See docs/runtime.md.

Nothing here imports the control pipeline: the loop drives any ``LoopComponents``.
"""
from controller.runtime.clock import Clock, MonotonicClock, SimulatedClock
from controller.runtime.lifecycle import Lifecycle, LifecycleError, State, StopSignals, install_stop_signals
from controller.runtime.loop import PHASES, ControlLoop, CycleSample, FaultPolicy, LoopComponents, LoopConfig
from controller.runtime.rt_setup import RealtimeSetup, apply_realtime, format_report, promote_helper_threads
from controller.runtime.timing import LatencyHistogram, PhaseStat

__all__ = [
    "Clock", "MonotonicClock", "SimulatedClock",
    "Lifecycle", "LifecycleError", "State", "StopSignals", "install_stop_signals",
    "ControlLoop", "CycleSample", "FaultPolicy", "LoopComponents", "LoopConfig", "PHASES",
    "RealtimeSetup", "apply_realtime", "format_report",
    "LatencyHistogram", "PhaseStat",
]
