"""Strategies of one interface: UC and OPD (passive, plant_sim) and the MRD strategies SMC-MRD and
BLF-MRD (this package). `make_strategy(name, cfg, gains)` builds any of them; `run(plant, strategy)`
simulates with the right engine (compiled passive loop or compiled closed loop)."""
from __future__ import annotations

import numpy as np

from plant_sim.galerkin import DAMPER_MRD
from plant_sim.strategies import ActiveStrategy, OptimisedPassive, Uncontrolled

from .pipeline import LAW_BLF, LAW_FT, LAW_SMC, controller_params

STRATEGY_NAMES = ("UC", "OPD", "SMC-MRD", "BLF-MRD")
GAIN_SETS = ("paper",)
#: "paper": the laws on the relative-degree-two model as published; "feedthrough": the BLF output
#: assigned through the direct feedthrough of the damper forces (docs/control-model.md)
FORMULATIONS = ("paper", "feedthrough")


def gains_from_config(cfg, gain_set: str = "paper") -> dict:
    """The paper's gains ([blf], [smc] of the configuration) or the documented tuned set."""
    g = {**cfg["blf"], **cfg["smc"]}
    if gain_set == "paper":
        return g
    raise ValueError(f"gain set {gain_set!r}: allowed {', '.join(GAIN_SETS)}")


class MRDStrategy(ActiveStrategy):
    """An MRD strategy: law + projection + allocation + inverse + driver, run by the closed loop."""

    damper_kind = DAMPER_MRD
    law = LAW_BLF

    def __init__(self, cfg, gain_set: str = "paper", control_rate_hz: float | None = None,
                 formulation: str = "paper") -> None:
        if formulation not in FORMULATIONS:
            raise ValueError(f"formulation {formulation!r}: allowed {', '.join(FORMULATIONS)}")
        self.cfg = cfg
        self.gain_set = gain_set
        self.formulation = formulation
        self.gains = gains_from_config(cfg, gain_set)
        if formulation == "feedthrough":
            if self.law != LAW_BLF:
                raise ValueError(f"formulation 'feedthrough' is defined for BLF-MRD only (for {self.name} both "
                                 f"laws reduce to the same inversion; see docs/control-model.md)")
            self.law = LAW_FT
            self.gain_set = "none"  # the feedthrough formulation uses no gains (docs/control-model.md)
        if control_rate_hz is not None and not (control_rate_hz > 0 and np.isfinite(control_rate_hz)):
            raise ValueError(f"control rate = {control_rate_hz!r} Hz: must be > 0")
        self.control_rate_hz = control_rate_hz
        self._p = controller_params(cfg, self.law, self.gains)

    def params(self) -> np.ndarray:
        return self._p

    def control_every(self, dt: float) -> int:
        """Integration steps per control period (1 = every step, as the paper)."""
        if self.control_rate_hz is None:
            return 1
        k = int(round(1.0 / (self.control_rate_hz * dt)))
        if k < 1 or abs(k * dt * self.control_rate_hz - 1.0) > 1e-6:
            raise ValueError(f"control rate {self.control_rate_hz} Hz is not an integer divisor of 1/dt = {1 / dt:g} Hz")
        return k

    def command(self, t, sample, X, out):  # pragma: no cover - the compiled closed loop is used
        raise NotImplementedError("MRD strategies run in controller.closed_loop")


class BLFMRD(MRDStrategy):
    name = "BLF-MRD"
    law = LAW_BLF


class SMCMRD(MRDStrategy):
    name = "SMC-MRD"
    law = LAW_SMC


def make_strategy(name: str, cfg, gain_set: str = "paper", control_rate_hz: float | None = None,
                  formulation: str = "paper"):
    if name == "UC":
        return Uncontrolled()
    if name == "OPD":
        return OptimisedPassive(cfg["opd"]["cp"])
    if name == "BLF-MRD":
        return BLFMRD(cfg, gain_set, control_rate_hz, formulation)
    if name == "SMC-MRD":
        return SMCMRD(cfg, gain_set, control_rate_hz, formulation)
    raise ValueError(f"strategy {name!r}: allowed {', '.join(STRATEGY_NAMES)}")


def run(plant, strategy, **kw):
    """Simulate with the engine the strategy needs."""
    if isinstance(strategy, MRDStrategy):
        from .closed_loop import simulate_closed_loop

        return simulate_closed_loop(plant, strategy, **kw)
    from plant_sim.engine import simulate

    kw.pop("control_every", None)
    return simulate(plant, strategy, **kw)
