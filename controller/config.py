"""The product's configuration: one schema composed from its owners (plant, control law, safety function,
service) and the one loader and validation used by `hoistctl check-config` and by every start-up.
Not RT-safe: validate once at start-up."""
from __future__ import annotations

from pathlib import Path

from plant_sim.config import PLANT_SCHEMA, Config, ConfigError, Field, Schema, check_dt, read_toml

from controller.law.config_schema import LAW_SCHEMA
from controller.safety.config_schema import SAFETY_SCHEMA
from controller.service.config_schema import SERVICE_SCHEMA

__all__ = ["SCHEMA", "DEFAULT_CONFIG_PATH", "Config", "ConfigError", "Field", "check_dt", "load_config", "from_values"]

DEFAULT_CONFIG_PATH = Path(__file__).resolve().parent.parent / "config" / "hoist.toml"

#: the order in which check-config lists the sections
SECTION_ORDER = ("rope", "suspension", "conveyance", "environment", "safety", "interlock", "events", "profile", "model",
                 "blf", "smc", "actuator", "mrd", "opd", "service", "observer", "sensors", "can", "telemetry",
                 "disturbance")

SCHEMA: Schema = Schema.compose((PLANT_SCHEMA, SAFETY_SCHEMA, LAW_SCHEMA, SERVICE_SCHEMA), SECTION_ORDER)


def load_config(path: str | Path | None = None) -> Config:
    """Read and validate a configuration file (default: config/hoist.toml). Not RT-safe."""
    return read_toml(Path(path) if path is not None else DEFAULT_CONFIG_PATH, SCHEMA)


def from_values(values) -> Config:
    """A validated configuration from plain `{section: {key: value}}` values. Not RT-safe."""
    return Config(values, schema=SCHEMA)
