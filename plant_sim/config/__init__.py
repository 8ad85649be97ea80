"""Configuration: the shared typed-field machinery (`fields`) and the sections the plant owns (`plant`).
The whole product's schema and its loader are composed in `controller.config`."""
from plant_sim.config.fields import INF, Config, ConfigError, Field, Schema, coerce, read_toml, rope_pair
from plant_sim.config.plant import PLANT_SCHEMA, PLANT_SECTIONS, RK4_OMEGA_DT_LIMIT, check_dt, highest_modal_frequency

__all__ = ["Config", "ConfigError", "Field", "Schema", "INF", "coerce", "read_toml", "rope_pair", "PLANT_SCHEMA", "PLANT_SECTIONS",
           "RK4_OMEGA_DT_LIMIT", "check_dt", "highest_modal_frequency"]
