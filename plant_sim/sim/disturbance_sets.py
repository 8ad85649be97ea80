"""Named disturbance sets (docs/disturbance-model.md, "Design basis").

The simulated plant's disturbance amplitudes come from the configuration (`[disturbance]`). Two other
sets are the results of `hoistctl calibrate` against the paper's uncontrolled figures and are kept here,
by name, so a study can say exactly which set produced it:

* ``config``        -- the configuration as loaded (config/hoist.toml: the design basis of the product);
* ``paper-fit``     -- `hoistctl calibrate --objective eta` (the paper's imbalance figures; used by
                       `hoistctl reproduce`);
* ``paper-fit-all`` -- `hoistctl calibrate --objective all` (every published figure weighted equally);
* ``paper-fit-dT``  -- `hoistctl calibrate --objective dT` (Table 6's six stage-wise dT figures, the creep
                       bounded by the constant-speed stage; guide transients per switch and their ring-down);
* ``no-creep``      -- the configuration without the rope-length creep (delta_L = 0).

Only the fitted parameters differ; the others are those of the configuration.
Not RT-safe (builds a new validated Config).
"""
from __future__ import annotations

from plant_sim.config import Config, ConfigError

DISTURBANCE_SETS: dict[str, dict[str, float]] = {
    "config": {},
    "paper-fit": {"disturbance.delta_L": -3.2808e-3, "disturbance.kappa": -0.95198},
    "paper-fit-all": {"disturbance.delta_L": -2.2988e-3, "disturbance.kappa": -0.14878},
    "paper-fit-dT": {"disturbance.delta_L": 4.3412e-4, "disturbance.kappa": 0.12612, "disturbance.kappa_rel_t1": 1.6631,
                     "disturbance.kappa_rel_t2": 5.8279, "disturbance.omega_g": 1.0, "disturbance.tau_g": 16.0},
    "no-creep": {"disturbance.delta_L": 0.0},
}


def with_disturbance_set(cfg: Config, name: str) -> Config:
    """`cfg` with the fitted amplitudes of the named set (``config``: unchanged)."""
    try:
        overrides = DISTURBANCE_SETS[name]
    except KeyError:
        raise ConfigError(f"disturbance set {name!r}: allowed {', '.join(DISTURBANCE_SETS)}") from None
    return cfg.with_overrides(overrides) if overrides else cfg
