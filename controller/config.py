"""The product's configuration: one schema composed from its owners (plant, control law, safety function,
service) and the one loader and validation used by `hoistctl check-config` and by every start-up.
Not RT-safe: validate once at start-up."""
from __future__ import annotations

from pathlib import Path

from plant_sim.config import PLANT_SCHEMA, Config, ConfigError, Field, Schema, check_dt, read_toml
from plant_sim.config.plant_file import read_plant_file

from controller.law.config_schema import LAW_SCHEMA
from controller.safety.config_schema import SAFETY_SCHEMA
from controller.service.config_schema import SERVICE_SCHEMA

__all__ = ["SCHEMA", "DEFAULT_CONFIG_PATH", "Config", "ConfigError", "Field", "check_dt", "load_config", "from_values",
           "load_plant_config", "check_controller_model"]

DEFAULT_CONFIG_PATH = Path(__file__).resolve().parent.parent / "config" / "hoist.toml"

#: the order in which check-config lists the sections
SECTION_ORDER = ("rope", "suspension", "conveyance", "environment", "safety", "interlock", "events", "profile", "model",
                 "blf", "smc", "actuator", "mrd", "opd", "service", "observer", "sensors", "can", "advisory", "telemetry",
                 "disturbance")

SCHEMA: Schema = Schema.compose((PLANT_SCHEMA, SAFETY_SCHEMA, LAW_SCHEMA, SERVICE_SCHEMA), SECTION_ORDER)


#: the SEHTFM coefficients that may differ between the two dampers (per-rope fields of [mrd])
MRD_PER_DAMPER = ("dm0", "dm1", "dm2", "am0", "am1", "bme", "cm0", "cm1", "cm2", "cm3", "cm4", "fm0")


def check_controller_model(cfg: Config) -> None:
    """Refuse a controller configuration whose [mrd] gives the two dampers different coefficients: the
    controller's damper model (attainable sets, inverse, observer) is one model for both dampers, so
    per-damper coefficients are a property of the simulated plant (`--plant-config`). Not RT-safe."""
    for key in MRD_PER_DAMPER:
        value = cfg["mrd"][key]
        if isinstance(value, tuple):
            raise ConfigError(f"mrd.{key} = {list(value)!r}: the controller's damper model is one model for "
                              f"both dampers (a number, or two equal values); per-damper coefficients belong "
                              f"in the simulated plant's configuration (--plant-config, docs/plant-config.md)")


def load_config(path: str | Path | None = None) -> Config:
    """Read and validate a configuration file (default: config/hoist.toml): the controller's
    configuration, and the plant's too when no plant configuration is given. Not RT-safe."""
    p = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    cfg = read_toml(p, SCHEMA)
    try:
        check_controller_model(cfg)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    return cfg


def load_plant_config(path: str | Path, base: Config) -> Config:
    """The simulated plant's configuration: the controller's `base` with the plant file `path` laid over
    it (plant_sim.config.plant_file: which sections a plant file may hold). Not RT-safe."""
    return read_plant_file(Path(path), base)


def from_values(values) -> Config:
    """A validated configuration from plain `{section: {key: value}}` values. Not RT-safe."""
    return Config(values, schema=SCHEMA)
