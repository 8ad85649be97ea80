"""Strategies of one interface: UC and OPD (passive, plant_sim) and the MRD strategies SMC-MRD,
BLF-MRD and BLF-MRD-FT (their parameters: `controller.law.params`). `make_strategy(name, cfg, gains)`
builds any of them; `run(plant, strategy)` simulates with the right engine (compiled passive loop or
compiled closed loop)."""
from __future__ import annotations

import numpy as np

from plant_sim.model.galerkin import DAMPER_MRD
from plant_sim.sim.strategies import ActiveStrategy, OptimisedPassive, Uncontrolled

from controller.config import check_controller_model
from controller.law.params import gains_from_config, law_params

STRATEGY_NAMES = ("UC", "OPD", "SMC-MRD", "BLF-MRD", "BLF-MRD-FT")


class MRDStrategy(ActiveStrategy):
    """An MRD strategy: law + projection + allocation + inverse + driver, run by the closed loop."""

    damper_kind = DAMPER_MRD
    name = "BLF-MRD"

    def __init__(self, cfg, gain_set: str = "paper", control_rate_hz: float | None = None,
                 formulation: str | None = None) -> None:
        check_controller_model(cfg)
        lp = law_params(self.name, cfg, gain_set, formulation)
        self.cfg = cfg
        self.law_params = lp
        self.law = lp.law
        self.gain_set = lp.gain_set
        self.formulation = lp.formulation
        self.gains = gains_from_config(cfg, gain_set)
        if control_rate_hz is not None and not (control_rate_hz > 0 and np.isfinite(control_rate_hz)):
            raise ValueError(f"control rate = {control_rate_hz!r} Hz: must be > 0")
        self.control_rate_hz = control_rate_hz
        self._p = lp.vector
        self._model = None

    def model(self, plant):
        """The controller's model of `plant`: a Plant from this strategy's configuration with the plant's
        number of modes (the law runs on the plant's state), built once per N. The motion (l, v, vdot)
        stays the plant's: in the service it is measured (encoder), not modelled. Not RT-safe."""
        if self._model is None or self._model.N != plant.N:
            from plant_sim.sim.engine import Plant

            self._model = Plant.from_config(self.cfg, N=plant.N)
        return self._model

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

    def reset(self, plant) -> None:
        """Prepare the per-step hook (the engine's Python path; `controller.study.closed_loop` is the compiled
        equivalent and the one the studies use). Not RT-safe."""
        from controller.law.bundles import GalerkinModel
        from controller.law.pipeline import N_CTRL

        b = plant.basis
        self._plant = plant
        m = self.model(plant)
        self._mrdp_c = m.mrdp
        self._gm = GalerkinModel(m.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1)
        self._ctrl = np.zeros(N_CTRL)
        self._V = np.full(2, m.mrd.v_floor_mm_s)
        self._calls = 0
        self._t_prev = 0.0
        self._every = None

    def command(self, t, sample, X, out):
        """Per-step hook, the same sequence as the compiled closed loop: update the excitation-amplitude
        estimates with the latest stroke rates, run the pipeline every control period on full state with
        the realised forces of the latest measurement, hold the current commands in between. RT-safe
        after reset (no allocation)."""
        from plant_sim.model import galerkin as gk
        from plant_sim.model.mrd import amplitude_update
        from plant_sim.model.profile import profile_state

        from controller.law.bundles import Dampers, Motion, Previous
        from controller.law.pipeline import K_I1C, K_I2C, control_period

        p = self._plant
        if self._calls > 0:
            dt = t - self._t_prev
            if self._every is None:
                self._every = self.control_every(dt)
            self._V[0] = amplitude_update(self._V[0], sample[gk.R_XMD1], dt, self._mrdp_c)
            self._V[1] = amplitude_update(self._V[1], sample[gk.R_XMD2], dt, self._mrdp_c)
        if self._calls == 0 or self._calls % self._every == 0:
            _, _, _, l, v, vdot = profile_state(t, p.prof)
            Fc = sample[gk.R_FM1] + sample[gk.R_FM2] if self._calls > 0 else 0.0
            c = self._ctrl
            dampers = Dampers(sample[gk.R_XM1], sample[gk.R_XM2], sample[gk.R_XMD1], sample[gk.R_XMD2], self._V[0],
                              self._V[1], sample[gk.R_FM1], sample[gk.R_FM2])
            control_period(X, sample[gk.R_T1], sample[gk.R_T2], dampers, Motion(l, v, vdot),
                           Previous(Fc, c[K_I1C], c[K_I2C]), self._gm, self._mrdp_c, self._p, c)
        self._calls += 1
        self._t_prev = t
        out[0] = self._ctrl[K_I1C]
        out[1] = self._ctrl[K_I2C]


class BLFMRD(MRDStrategy):
    name = "BLF-MRD"


class SMCMRD(MRDStrategy):
    name = "SMC-MRD"


class BLFMRDFT(BLFMRD):
    """BLF-MRD in the feedthrough formulation (the study's BLF-MRD-FT)."""

    name = "BLF-MRD-FT"


def make_strategy(name: str, cfg, gain_set: str = "paper", control_rate_hz: float | None = None,
                  formulation: str | None = None):
    """UC, OPD, or an MRD strategy (`formulation` None: the strategy's own). Not RT-safe."""
    if name == "UC":
        return Uncontrolled()
    if name == "OPD":
        return OptimisedPassive(cfg["opd"]["cp"])
    if name == "BLF-MRD":
        return BLFMRD(cfg, gain_set, control_rate_hz, formulation)
    if name == "SMC-MRD":
        return SMCMRD(cfg, gain_set, control_rate_hz, formulation)
    if name == "BLF-MRD-FT":
        return BLFMRDFT(cfg, gain_set, control_rate_hz, formulation)
    raise ValueError(f"strategy {name!r}: allowed {', '.join(STRATEGY_NAMES)}")


def run(plant, strategy, **kw):
    """Simulate with the engine the strategy needs."""
    if isinstance(strategy, MRDStrategy):
        from controller.study.closed_loop import simulate_closed_loop

        return simulate_closed_loop(plant, strategy, **kw)
    from plant_sim.sim.engine import simulate

    kw.pop("control_every", None)
    return simulate(plant, strategy, **kw)
