"""Strategies plug into the simulation engine's per-step hook.

A strategy tells the engine which damper law acts at the suspension points (`damper_kind`) and, for
active strategies, returns a command every step: damper forces [N] (DAMPER_FORCE, ideal actuator) or
coil-current commands [A] (DAMPER_MRD: the plant applies its current-driver model and the MRD forward
model). Passive strategies (UC, OPD) have no per-step command and run entirely in compiled code.
"""
from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

from plant_sim.model.galerkin import DAMPER_FORCE, DAMPER_MRD, DAMPER_NONE, DAMPER_VISCOUS


class Strategy(ABC):
    """Base of all strategies. `name` is the results-schema strategy name."""

    name: str = ""
    damper_kind: int = DAMPER_NONE
    passive: bool = True

    def viscous_coefficients(self) -> tuple[float, float]:
        """Viscous coefficients [N*s/m] for DAMPER_VISCOUS; zero otherwise."""
        return 0.0, 0.0

    def reset(self, plant) -> None:
        """Called once before a run with the plant (for model-based strategies). Not RT-safe."""


class Uncontrolled(Strategy):
    """UC: springs only, no damper force (docs/method.md §3, §7.1)."""

    name = "UC"
    damper_kind = DAMPER_NONE


class OptimisedPassive(Strategy):
    """OPD: identical viscous dampers Fm_i = cp * xm_i_dot at the MRD locations (docs/method.md §7.3)."""

    name = "OPD"
    damper_kind = DAMPER_VISCOUS

    def __init__(self, cp: float) -> None:
        if not (np.isfinite(cp) and cp >= 0.0):
            raise ValueError(f"opd.cp = {cp!r} N*s/m: must be finite and >= 0")
        self.cp = float(cp)

    def viscous_coefficients(self) -> tuple[float, float]:
        return self.cp, self.cp


class ActiveStrategy(Strategy, ABC):
    """Base of strategies that command forces or currents every step."""

    passive = False

    @abstractmethod
    def command(self, t: float, sample: np.ndarray, X: np.ndarray, out: np.ndarray) -> None:
        """Per-step hook: write the command (2,) into out from the measurement row `sample`
        (galerkin.REC_CHANNELS) and the plant state X. Called every step."""


class ForceHistory(ActiveStrategy):
    """Replays a recorded damper-force history (t_k, Fm_k) open-loop as ideal forces (zero-order hold).
    Used to replay a closed-loop N = 4 force history into other models (Table 4 style)."""

    name = "replay"
    damper_kind = DAMPER_FORCE

    def __init__(self, t: np.ndarray, Fm: np.ndarray) -> None:
        self.t = np.asarray(t, dtype=float)
        self.Fm = np.asarray(Fm, dtype=float)
        if self.Fm.shape != (self.t.size, 2):
            raise ValueError(f"force history: Fm shape {self.Fm.shape}, expected ({self.t.size}, 2)")

    def command(self, t, sample, X, out):
        k = int(np.searchsorted(self.t, t, side="right")) - 1
        k = min(max(k, 0), self.t.size - 1)
        out[0] = self.Fm[k, 0]
        out[1] = self.Fm[k, 1]


def strategy_by_name(name: str, cfg) -> Strategy:
    """UC or OPD from their results-schema names (MRD strategies live in controller/)."""
    if name == "UC":
        return Uncontrolled()
    if name == "OPD":
        return OptimisedPassive(cfg["opd"]["cp"])
    raise ValueError(f"strategy {name!r}: allowed UC, OPD (SMC-MRD and BLF-MRD come with the controller)")


__all__ = ["Strategy", "Uncontrolled", "OptimisedPassive", "ActiveStrategy", "ForceHistory", "strategy_by_name",
           "DAMPER_NONE", "DAMPER_VISCOUS", "DAMPER_FORCE", "DAMPER_MRD"]
