"""The simulated plant's own configuration file (`--plant-config FILE`): which sections it may hold, and
how it is laid over the controller's configuration (`--config`) to give the plant's.

A plant file describes the physical hoist the simulator stands for; the controller keeps its model in
`--config`. Every field the plant file sets replaces the `--config` value for the plant only; every field
it leaves out is the `--config` value (so a model-mismatch file holds just the fields that differ). The
merged plant configuration is validated like any configuration (ranges, units, the cross-field physics
checks). Sections and fields that are not plant physics are refused, naming them: the control law, the
safety function and the service are the controller's, and the simulation numerics ([model]) and the
regulation limit ([safety] eta_max) are the run's, one value for both sides. docs/plant-config.md.
Not RT-safe: start-up only.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from plant_sim.config.fields import Config, ConfigError, entry_value, parse_toml_file, show

#: what a plant file may set: section -> the fields it may hold (None: every field of the section)
PLANT_FILE_FIELDS: dict[str, tuple[str, ...] | None] = {
    "rope": None,
    "suspension": None,
    "conveyance": None,
    "environment": None,
    "profile": ("a_h", "v_max", "lift", "stop_decel", "stop_jerk"),
    "actuator": ("tau1", "tau2", "r1max", "r2max", "Imax", "driver_watchdog_s"),
    "mrd": None,
    "opd": ("cp",),
    "sensors": None,
    "disturbance": None,
}

#: why a section or a field of an allowed section stays with `--config` (the error message says it)
NOT_PLANT: dict[str, str] = {
    "safety": "the regulation limit eta_max, one value for the controller's barrier and the indices",
    "model": "the run's numerics (step, modes, recording), one value for plant and controller; "
             "use --dt / --modes",
    "blf": "the controller's (control law)",
    "smc": "the controller's (control law)",
    "observer": "the controller's (observer)",
    "interlock": "the controller's (safety function)",
    "events": "the controller's (safety function)",
    "service": "the controller's (service)",
    "can": "the controller's (service)",
    "telemetry": "the controller's (service)",
    "profile.direction": "the trip's direction, one value for plant and controller; use --direction",
    "actuator.wc": "the controller's allocation weight",
    "actuator.wu": "the controller's allocation weight",
    "actuator.eps_p": "the controller's dissipativity tolerance",
    "opd.cp_max": "a parameter of the OPD search, not of the plant",
    "opd.cp_step": "a parameter of the OPD search, not of the plant",
}


def allowed_fields(section: str, schema_fields) -> tuple[str, ...]:
    """The fields of `section` a plant file may set."""
    keep = PLANT_FILE_FIELDS[section]
    return tuple(schema_fields) if keep is None else keep


def _refusal(p: Path, what: str, kind: str) -> ConfigError:
    allowed = ", ".join(f"[{s}]" for s in PLANT_FILE_FIELDS)
    why = NOT_PLANT.get(what, "not part of the plant")
    return ConfigError(f"plant config {p}: {kind} {what} is {why}; it stays in --config. A plant configuration "
                       f"holds only plant physics: {allowed} (profile: a_h, v_max, lift, stop_decel, stop_jerk; actuator: "
                       f"tau1, tau2, r1max, r2max, Imax, driver_watchdog_s; opd: cp)")


def read_plant_file(p: Path, base: Config) -> Config:
    """The plant's configuration: `base` (the controller's, already validated) with every field of the plant
    file `p` in its place. Raises ConfigError naming the file and the refused section or field, or the
    field whose value is out of range. Not RT-safe."""
    try:   # the hostile-file checks of the product loader: file:line or a named reason, never a traceback
        raw = parse_toml_file(p)
    except ConfigError as exc:
        raise ConfigError(f"plant config {exc}") from None
    schema = base.schema
    values: dict[str, dict[str, Any]] = base.as_dict()
    sources = {s: {k: base.source(f"{s}.{k}") for k in values[s]} for s in values}
    for section, entries in raw.items():
        if not isinstance(entries, dict):
            raise ConfigError(f"plant config {p}: top-level key {show(section)} must be a [section] table")
        if section not in schema:
            raise ConfigError(f"plant config {p}: unknown section [{section}] (known: {', '.join(schema)})")
        if section not in PLANT_FILE_FIELDS:
            raise _refusal(p, f"[{section}]", "section")
        keep = allowed_fields(section, schema[section])
        for key, entry in entries.items():
            if key in schema[section] and key not in keep:
                raise _refusal(p, f"{section}.{key}", "field")
            values[section][key] = entry_value(p, schema, section, key, entry)
            sources[section][key] = f"plant config {p.name}: {entry.get('source', '')}"
    try:
        return Config(values, sources, str(p), schema=schema)
    except ConfigError as exc:
        raise ConfigError(f"plant config {p}: {exc}") from None
    except RecursionError:
        raise ConfigError(f"plant config {p}: a value is nested too deeply") from None
