"""Service runtime: the fixed-rate control loop, its clocks, timing statistics, lifecycle and
real-time set-up (after ros2_control). See docs/runtime.md.

Nothing here imports the control pipeline: the loop drives any ``LoopComponents``.
"""
from .clock import Clock, MonotonicClock, SimulatedClock
from .lifecycle import Lifecycle, LifecycleError, State, StopSignals, install_stop_signals
from .loop import PHASES, ControlLoop, CycleSample, FaultPolicy, LoopComponents, LoopConfig
from .rt_setup import RealtimeSetup, apply_realtime, format_report, promote_helper_threads
from .timing import LatencyHistogram, PhaseStat

__all__ = [
    "Clock", "MonotonicClock", "SimulatedClock",
    "Lifecycle", "LifecycleError", "State", "StopSignals", "install_stop_signals",
    "ControlLoop", "CycleSample", "FaultPolicy", "LoopComponents", "LoopConfig", "PHASES",
    "RealtimeSetup", "apply_realtime", "format_report",
    "LatencyHistogram", "PhaseStat",
]
