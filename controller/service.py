"""The control service: observer + pipeline + interlock behind the fixed-rate loop.

`HoistService` implements the runtime's LoopComponents (read -> update -> enforce limits -> write,
failsafe). Its I/O goes through a `ServiceIO` (CAN in production and in the demo; see
controller/can_io.py). The control law never handles failures: the runtime commands `failsafe()`.
Not RT-safe to construct; the four phases are RT-safe (no allocation, no logging, no blocking I/O).
"""
from __future__ import annotations

import abc
import math
from dataclasses import dataclass

import numpy as np

from plant_sim.config import Config
from plant_sim.engine import Plant

from .interlock import FAULT, R_INPUT_INVALID, R_INPUT_STALE, R_INTERNAL, R_NONE, Interlock
from .pipeline import K_FDA, K_FDNOM, K_I1C, K_I2C
from .reproduce import build_strategy
from .runtime import LoopComponents
from .step import S_NIS, StepWorkspace

PHASE_IDLE, PHASE_ACCEL, PHASE_CONST, PHASE_DECEL, PHASE_STOPPED = range(5)


@dataclass
class Measurement:
    """Latest inputs (SI): tensions [N], strokes [m], coil currents [A], drum position s [m] (hoisted
    distance) and speed sdot [m/s], hoisting phase, receive time [s] and an input-fault reason."""

    T1: float = 0.0
    T2: float = 0.0
    xm1: float = 0.0
    xm2: float = 0.0
    I1: float = 0.0
    I2: float = 0.0
    s: float = 0.0
    sdot: float = 0.0
    phase: int = PHASE_IDLE
    fault: int = R_NONE


class ServiceIO(abc.ABC):
    """Transport of the service: one reader, one writer. Implementations never raise from these
    methods on bad input; they report it in Measurement.fault."""

    @abc.abstractmethod
    def read(self, now_s: float, m: Measurement) -> None: ...

    @abc.abstractmethod
    def write_setpoints(self, I1: float, I2: float, enable: bool) -> None: ...

    @abc.abstractmethod
    def write_status(self, state: int, reason: int, eta: float, margin: float) -> None: ...


class HoistService(LoopComponents):
    def __init__(self, cfg: Config, io: ServiceIO, clock_s) -> None:
        self.cfg = cfg
        self.io = io
        self.clock_s = clock_s  # callable -> seconds (monotonic)
        self.plant_model = Plant.from_config(cfg)  # internal model (nominal parameters)
        self.strategy = build_strategy(cfg["service"]["strategy"], cfg)
        if not hasattr(self.strategy, "params"):
            raise ValueError(f"service.strategy = {cfg['service']['strategy']!r}: the service runs MRD strategies "
                             f"(BLF-MRD-FT, BLF-MRD, SMC-MRD)")
        self.ws = StepWorkspace(self.plant_model, self.strategy, cfg)
        self.interlock = Interlock(cfg["safety"]["eta_max"])
        self.m = Measurement()
        self.Imax = cfg["actuator"]["Imax"]
        self.I_fail = cfg["service"]["failsafe_current_A"]
        self.l0 = cfg["rope"]["l0"]
        self.a_h = cfg["profile"]["a_h"]
        self.eta_s = self.plant_model.statics.eta_s
        self.eta_max = cfg["safety"]["eta_max"]
        self.I_cmd = np.zeros(2)
        self.eta = 0.0
        self.margin = self.eta_max
        self.out = self.ws.out
        self.steps = 0
        self.faults = 0
        self.auto_reset = True  # demo/HIL: arm after start-up once inputs are healthy (a real hoist: operator)
        self.warm_up()

    def warm_up(self) -> None:
        """Compile (or load from the cache) every kernel of the control step before the loop starts, so
        the first real-time cycle does not pay for JIT compilation; then reset the estimator. Not RT-safe."""
        st = self.plant_model.statics
        self.ws.step(st.T1s, st.T2s, 0.0, 0.0, 0.0, 0.0, self.l0, 0.0, 0.0)
        self.ws.reset()
    # -- lifecycle -------------------------------------------------------------------------------
    def on_activate(self):
        self.ws.reset()
        return True

    # -- the loop phases -----------------------------------------------------------------------
    def read(self) -> None:
        self.io.read(self.clock_s(), self.m)

    def update(self) -> None:
        m = self.m
        D = m.T1 + m.T2
        if m.fault != R_NONE or not D > 0.0:
            # inputs not trustworthy (stale, rejected, never received, slack): no control step; the
            # interlock latches FAULT and enforce_limits commands the fail-safe currents
            self.eta = (m.T1 - m.T2) / D if D > 0.0 else 0.0
            self.margin = self.eta_max - abs(self.eta)
            self.interlock.evaluate(self.clock_s(), self.eta, D, m.fault if m.fault != R_NONE else R_INPUT_INVALID)
            self.I_cmd[0] = self.I_cmd[1] = self.I_fail
            self.steps += 1
            return
        l = self.l0 - m.s
        v = -m.sdot
        # vdot from the PLC's hoisting phase and the configured acceleration (not measured)
        vdot = -self.a_h if m.phase == PHASE_ACCEL else (self.a_h if m.phase == PHASE_DECEL else 0.0)
        out = self.ws.step(m.T1, m.T2, m.xm1, m.xm2, m.I1, m.I2, l, v, vdot)
        self.eta = (m.T1 - m.T2) / D
        self.margin = self.eta_max - abs(self.eta)
        fault = m.fault
        if fault == R_NONE and not (math.isfinite(out[K_I1C]) and math.isfinite(out[K_I2C])):
            fault = R_INTERNAL
        self.interlock.evaluate(self.clock_s(), self.eta, D, fault)
        if self.auto_reset and self.interlock.state == FAULT and fault == R_NONE:
            self.interlock.reset()
        self.I_cmd[0] = out[K_I1C]
        self.I_cmd[1] = out[K_I2C]
        self.steps += 1

    def enforce_limits(self) -> None:
        for i in range(2):
            c = self.I_cmd[i]
            if not math.isfinite(c):
                c = self.I_fail
            self.I_cmd[i] = min(max(c, 0.0), self.Imax)
        if self.interlock.state == FAULT:
            self.I_cmd[0] = self.I_cmd[1] = self.I_fail

    def write(self) -> None:
        self.io.write_setpoints(self.I_cmd[0], self.I_cmd[1], True)
        self.io.write_status(self.interlock.state, self.interlock.reason, self.eta, self.margin)

    def failsafe(self) -> None:
        self.faults += 1
        self.io.write_setpoints(self.I_fail, self.I_fail, True)
        self.io.write_status(FAULT, R_INTERNAL, self.eta if math.isfinite(self.eta) else 0.0, self.margin
                             if math.isfinite(self.margin) else 0.0)

    def status_line(self) -> str:
        return (f"eta {self.eta:+.4f} margin {self.margin:+.4f} I {self.I_cmd[0]:.3f}/{self.I_cmd[1]:.3f} A "
                f"Fd {self.out[K_FDNOM] / 1e3:+.1f}->{self.out[K_FDA] / 1e3:+.1f} kN {self.interlock.name} "
                f"NIS {self.out[S_NIS]:.1f}")
