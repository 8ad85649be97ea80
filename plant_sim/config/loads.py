"""The suspended mass of a trip from the conveyance and its payload (config [conveyance]).

``conveyance.ms`` is the one mass the physics uses (the conveyance plus the payload of the configured
trip); ``conveyance.mass_kg`` is the empty conveyance and ``conveyance.payload_rated_kg`` the rated
payload, so the payload of a trip is ``ms - mass_kg`` and lies in [0, payload_rated_kg] (checked by
plant_sim/config/plant.py). A payload is set by writing the total, so the two can never disagree.
Not RT-safe (configuration helpers, used at start-up and by the benches).
"""
from __future__ import annotations

from plant_sim.config.fields import Config, ConfigError

__all__ = ["payload_kg", "rated_mass_kg", "with_payload"]


def payload_kg(cfg: Config) -> float:
    """Payload of the configured trip [kg] = conveyance.ms - conveyance.mass_kg."""
    c = cfg["conveyance"]
    return c["ms"] - c["mass_kg"]


def rated_mass_kg(cfg: Config) -> float:
    """Suspended mass at the rated payload [kg] = conveyance.mass_kg + conveyance.payload_rated_kg."""
    c = cfg["conveyance"]
    return c["mass_kg"] + c["payload_rated_kg"]


def with_payload(cfg: Config, payload: float) -> Config:
    """The configuration with this trip payload [kg] (0 .. payload_rated_kg): conveyance.ms = mass_kg +
    payload. ConfigError naming the allowed range otherwise."""
    c = cfg["conveyance"]
    try:
        p = float(payload)
    except (TypeError, ValueError):
        raise ConfigError(f"payload = {payload!r}: expected a number in kg") from None
    if not 0.0 <= p <= c["payload_rated_kg"]:
        raise ConfigError(f"payload = {payload!r} kg: allowed range [0, conveyance.payload_rated_kg = "
                          f"{c['payload_rated_kg']:g}] kg")
    return cfg.with_overrides({"conveyance.ms": c["mass_kg"] + p})
