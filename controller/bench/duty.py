"""Duty cycles of the benches: `--duty up:25000,down:0,...` (docs/can-bus.md, controller/cli_help.toml).

A duty cycle is a sequence of trips, each a direction (``up`` hoists, ``down`` lowers) and, optionally,
its payload in kg after a colon (``up:25000``; without one the trip carries the configured payload,
conveyance.ms - conveyance.mass_kg). Each trip gets its own plant configuration (profile.direction and
conveyance.ms = mass_kg + payload); the service keeps its own configuration and sees the trip only
through the PLC's HOIST_Trip frame and its load cells. Not RT-safe (set-up).
"""
from __future__ import annotations

from dataclasses import dataclass

from plant_sim.config import Config, ConfigError
from plant_sim.config.loads import payload_kg, with_payload

__all__ = ["Trip", "parse_duty", "trip_config", "single_trip", "MAX_TRIPS"]

#: trips one --duty may list (a longer cycle repeats in a soak)
MAX_TRIPS = 64


@dataclass(frozen=True)
class Trip:
    direction: str          # "up" | "down"
    payload_kg: float | None   # None: the configured payload

    def as_dict(self, cfg: Config) -> dict:
        return {"direction": self.direction, "payload_kg": self.payload(cfg)}

    def payload(self, cfg: Config) -> float:
        return payload_kg(cfg) if self.payload_kg is None else self.payload_kg


def parse_duty(text: str) -> list[Trip]:
    """``"up:25000,down:0"`` -> [Trip("up", 25000.0), Trip("down", 0.0)]. ConfigError naming the entry and
    the allowed forms otherwise (the payload's range is checked against the configuration by
    ``trip_config``)."""
    if not isinstance(text, str) or not text.strip():
        raise ConfigError("--duty: expected a comma-separated list of trips, e.g. up:25000,down:0")
    trips = []
    for i, item in enumerate(text.split(","), 1):
        item = item.strip()
        d, sep, p = item.partition(":")
        d = d.strip().lower()
        if d not in ("up", "down"):
            raise ConfigError(f"--duty trip {i} {item!r}: direction must be up or down (form: up[:KG] or down[:KG])")
        payload = None
        if sep:
            try:
                payload = float(p)
            except ValueError:
                raise ConfigError(f"--duty trip {i} {item!r}: payload {p!r} is not a number of kg") from None
            if not payload >= 0.0 or payload == float("inf"):
                raise ConfigError(f"--duty trip {i} {item!r}: payload must be a finite number of kg >= 0")
        trips.append(Trip(d, payload))
    if len(trips) > MAX_TRIPS:
        raise ConfigError(f"--duty: {len(trips)} trips, at most {MAX_TRIPS}")
    return trips


def trip_config(cfg: Config, trip: Trip) -> Config:
    """The plant configuration of one trip: ``cfg`` with profile.direction and the trip's payload."""
    c = cfg.with_overrides({"profile.direction": trip.direction})
    return c if trip.payload_kg is None else with_payload(c, trip.payload_kg)


def single_trip(cfg: Config, direction: str | None, payload: float | None) -> list[Trip]:
    """The one trip of a bench run without --duty: --direction (default profile.direction) and --payload
    (default: the configured payload)."""
    return [Trip(direction or cfg["profile"]["direction"], payload)]
