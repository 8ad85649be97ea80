"""Named disturbance sets (docs/disturbance-model.md, "Design basis").

The simulated plant's disturbance amplitudes come from the configuration (`[disturbance]`). Two other
sets are the results of `hoistctl calibrate` against the paper's uncontrolled figures and are kept here,
by name, so a study can say exactly which set produced it:

* ``config``        -- the configuration as loaded (config/hoist.toml: the design basis of the product);
* ``paper-fit``     -- `hoistctl calibrate --objective eta` (the paper's imbalance figures; used by
                       `hoistctl reproduce`);
* ``paper-fit-all`` -- `hoistctl calibrate --objective all` (every published figure weighted equally).

Only the fitted amplitudes differ; the fixed contact/run-out parameters are those of the configuration.
Not RT-safe (builds a new validated Config).
"""
from __future__ import annotations

from plant_sim.config import Config, ConfigError

DISTURBANCE_SETS: dict[str, dict[str, float]] = {
    "config": {},
    "paper-fit": {"disturbance.delta_L": -3.2808e-3, "disturbance.kappa": -0.95198},
    "paper-fit-all": {"disturbance.delta_L": -2.2988e-3, "disturbance.kappa": -0.14878},
}


def with_disturbance_set(cfg: Config, name: str) -> Config:
    """`cfg` with the fitted amplitudes of the named set (``config``: unchanged)."""
    try:
        overrides = DISTURBANCE_SETS[name]
    except KeyError:
        raise ConfigError(f"disturbance set {name!r}: allowed {', '.join(DISTURBANCE_SETS)}") from None
    return cfg.with_overrides(overrides) if overrides else cfg
