"""Typed configuration machinery shared by every owner of a configuration section.

Each entry of the TOML file is `{ value = ..., unit = "...", source = "..." }`. A `Schema` gives every
field its type, unit, bounds and meaning, plus cross-field checks; unknown sections or keys, wrong units
and out-of-range values are errors naming the field, the value and what is allowed. Owners define their
sections (the plant in `plant_sim.config.plant`, the controller and service in `controller.config`) and
compose them into one schema. Not RT-safe: validate once at start-up.
"""
from __future__ import annotations

import hashlib
import json
import math
import re
import reprlib
import stat
import tomllib
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

INF = math.inf

#: the largest configuration file read (config/hoist.toml is ~25 kB): a bigger file is refused unread
MAX_FILE_BYTES = 1 << 20
#: the longest error message: a huge array or string in the file is never echoed whole
MAX_MESSAGE_CHARS = 600

_SHOW = reprlib.Repr()
_SHOW.maxlist = _SHOW.maxtuple = _SHOW.maxdict = 6
_SHOW.maxstring = _SHOW.maxother = 80
_SHOW.maxlevel = 3
_SHOW.maxlong = 40


def show(value: Any) -> str:
    """repr() of a configuration value for an error message: bounded in length and nesting depth (a
    200,000-entry or 10,000-deep array prints as a few entries and '...'). Not RT-safe."""
    return _SHOW.repr(value)


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or unit, or out of range. The message is
    bounded (MAX_MESSAGE_CHARS): whatever a file holds, the error stays one readable line."""

    def __init__(self, message: object = "") -> None:
        text = str(message)
        if len(text) > MAX_MESSAGE_CHARS:
            text = text[:MAX_MESSAGE_CHARS - 20] + " ... (message cut)"
        super().__init__(text)


@dataclass(frozen=True)
class Field:
    unit: str
    lo: float
    hi: float
    description: str
    kind: type = float
    lo_open: bool = False  # True: value must be > lo
    choices: tuple = ()    # allowed values of a str field (empty: any non-empty string)
    optional: bool = False  # str field: "" allowed and means "not set" (optional file paths)
    per_rope: bool = False  # number field: a scalar (both ropes) or [rope 1, rope 2]


def number(unit, lo, hi, desc, kind=float, lo_open=False) -> Field:
    return Field(unit, lo, hi, desc, kind, lo_open)


def positive(unit, hi, desc, kind=float) -> Field:
    """A quantity that must be > 0 and <= hi."""
    return Field(unit, 0, hi, desc, kind, lo_open=True)


def per_rope(f: Field) -> Field:
    """The number field `f` as a per-rope value: a scalar means both ropes, `[v1, v2]` gives rope 1 and
    rope 2 (each checked against the range of `f`). Read it with `rope_pair`."""
    return Field(f.unit, f.lo, f.hi, f.description, f.kind, f.lo_open, per_rope=True)


def rope_pair(value) -> tuple[float, float]:
    """The (rope 1, rope 2) values of a per-rope field's coerced value (a scalar means both ropes)."""
    if isinstance(value, tuple):
        return value
    return (value, value)


def integer(lo, hi, desc) -> Field:
    """A dimensionless whole number in [lo, hi]."""
    return Field("1", lo, hi, desc, int)


def text(desc, choices=()) -> Field:
    return Field("-", 0, 0, desc, str, False, tuple(choices))


def flag(desc) -> Field:
    return Field("-", 0, 1, desc, bool)


def path(desc) -> Field:
    return Field("-", 0, 0, desc, str, optional=True)


def strings(desc, lo=0, hi=16) -> Field:
    return Field("-", lo, hi, desc, list)


Sections = dict[str, dict[str, Field]]
#: a cross-field check: reads the coerced values of every section, raises ConfigError naming the fields
Check = Callable[[Mapping[str, Mapping[str, Any]]], None]


@dataclass(frozen=True)
class Schema:
    """Sections (name -> field -> Field) and the cross-field checks run after every field is coerced."""

    sections: Sections
    checks: tuple[Check, ...] = field(default=())

    @staticmethod
    def compose(parts: Sequence["Schema"], order: Sequence[str] = ()) -> "Schema":
        """One schema from its owners' parts; a section defined twice is a programming error."""
        sections: Sections = {}
        for part in parts:
            for name, fields in part.sections.items():
                if name in sections:
                    raise ValueError(f"configuration section [{name}] defined by two owners")
                sections[name] = fields
        ordered = {n: sections[n] for n in order if n in sections}
        ordered.update({n: f for n, f in sections.items() if n not in ordered})
        return Schema(ordered, tuple(c for part in parts for c in part.checks))

    def __getitem__(self, section: str) -> dict[str, Field]:
        return self.sections[section]

    def __contains__(self, section: str) -> bool:
        return section in self.sections

    def __iter__(self):
        return iter(self.sections)

    def items(self):
        return self.sections.items()

    def known(self, section: str) -> str:
        if section in self.sections:
            return ", ".join(f"{section}.{k}" for k in self.sections[section])
        return "sections " + ", ".join(self.sections)

    def coerce(self, section: str, key: str, value: Any):
        return coerce(self.sections[section][key], f"{section}.{key}", value)

    def validate(self, values: dict[str, dict[str, Any]]) -> None:
        """Check names, coerce every value in place, then run the cross-field checks."""
        for section in values:
            if section not in self.sections:
                raise ConfigError(f"unknown section [{section}] (known: {', '.join(self.sections)})")
            for key in values[section]:
                if key not in self.sections[section]:
                    raise ConfigError(f"unknown field {section}.{key} (known: {self.known(section)})")
        for section, fields in self.sections.items():
            for key, f in fields.items():
                if key not in values.get(section, {}):
                    raise ConfigError(f"missing field {section}.{key} [{f.unit}]: {f.description}")
                # keep the coerced value: an integer written for a float field is stored as a float
                values[section][key] = self.coerce(section, key, values[section][key])
        for check in self.checks:
            check(values)


def coerce(f: Field, name: str, value: Any):
    """The value of field `name` in its schema type, or ConfigError naming the field and the range."""
    if f.kind is list:  # list of non-empty strings, lo..hi entries (content checked by its consumer)
        if not isinstance(value, (list, tuple)) or not all(isinstance(x, str) and x.strip() for x in value):
            raise ConfigError(f"{name} = {show(value)}: expected a list of non-empty strings ({f.description})")
        if not f.lo <= len(value) <= f.hi:
            raise ConfigError(f"{name} = {show(value)}: {len(value)} entries, allowed {f.lo:g}..{f.hi:g} ({f.description})")
        return list(value)
    if f.kind is str and f.optional:
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {show(value)}: expected a string (\"\" = not set) ({f.description})")
        return value
    if f.kind is str:
        if not isinstance(value, str) or not value.strip():
            raise ConfigError(f"{name} = {show(value)}: expected a non-empty string ({f.description})")
        if f.choices and value not in f.choices:
            raise ConfigError(f"{name} = {show(value)}: allowed {', '.join(f.choices)}")
        return value
    if f.kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} = {show(value)}: expected true or false ({f.description})")
        return value
    if f.per_rope and isinstance(value, (list, tuple)):
        if len(value) != 2:
            raise ConfigError(f"{name} = {show(list(value))}: {len(value)} entries; a per-rope value is a number "
                              f"(both ropes) or [rope 1, rope 2] ({f.description})")
        scalar = Field(f.unit, f.lo, f.hi, f.description, f.kind, f.lo_open)
        pair = (coerce(scalar, f"{name}[0] (rope 1)", value[0]), coerce(scalar, f"{name}[1] (rope 2)", value[1]))
        # equal entries are the scalar: the same physics gives the same configuration hash
        return pair[0] if pair[0] == pair[1] else pair
    if isinstance(value, bool):
        raise ConfigError(f"{name} = {show(value)}: expected a number in {f.unit}")
    if f.kind is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int):
            raise ConfigError(f"{name} = {show(value)}: expected an integer")
    else:
        if not isinstance(value, (int, float)):
            raise ConfigError(f"{name} = {show(value)}: expected a number in {f.unit}")
        try:
            value = float(value)
        except OverflowError:   # a 400-digit integer: no float holds it
            raise ConfigError(f"{name} = {show(value)}: too large for a number in {f.unit} "
                              f"(allowed range {f.lo:g}..{f.hi:g})") from None
    if isinstance(value, float) and not math.isfinite(value):
        raise ConfigError(f"{name} = {show(value)}: must be finite")
    below = value <= f.lo if f.lo_open else value < f.lo
    if below or value > f.hi:
        lo_b = "(" if f.lo_open else "["
        raise ConfigError(f"{name} = {show(value)} {f.unit}: allowed range {lo_b}{f.lo:g}, {f.hi:g}] ({f.description})")
    return value


class Config:
    """Validated configuration: `cfg["rope"]["EA"]` gives the SI value; `cfg.hash` a stable digest.
    Carries the schema it was validated against, so derived configurations are validated the same way."""

    def __init__(self, values: Mapping[str, Mapping[str, Any]], sources: Mapping[str, Mapping[str, str]] | None = None,
                 path: str | None = None, *, schema: Schema) -> None:
        self.schema = schema
        self._values = {s: dict(v) for s, v in values.items()}
        self._sources = {s: dict(v) for s, v in (sources or {}).items()}
        self.path = path
        schema.validate(self._values)

    def __getitem__(self, section: str) -> Mapping[str, Any]:
        return self._values[section]

    def get(self, dotted: str):
        section, key = dotted.split(".", 1)
        return self._values[section][key]

    def source(self, dotted: str) -> str:
        section, key = dotted.split(".", 1)
        return self._sources.get(section, {}).get(key, "")

    def derive(self, values: Mapping[str, Mapping[str, Any]]) -> "Config":
        """A new configuration of the same schema from plain values (e.g. `as_dict()` edited by a study)."""
        return Config(values, self._sources, self.path, schema=self.schema)

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Config":
        """New validated config with `{"section.key": value}` replaced; sources marked 'override'."""
        values = {s: dict(v) for s, v in self._values.items()}
        sources = {s: dict(v) for s, v in self._sources.items()}
        for dotted, value in overrides.items():
            if "." not in dotted:
                raise ConfigError(f"override {dotted!r}: expected 'section.key'")
            section, key = dotted.split(".", 1)
            if section not in self.schema or key not in self.schema[section]:
                raise ConfigError(f"override {dotted!r}: unknown field (known: {self.schema.known(section)})")
            values.setdefault(section, {})[key] = self.schema.coerce(section, key, value)
            sources.setdefault(section, {})[key] = "override"
        return Config(values, sources, self.path, schema=self.schema)

    def as_dict(self) -> dict:
        return {s: dict(v) for s, v in sorted(self._values.items())}

    @property
    def hash(self) -> str:
        blob = json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def entry_value(p: Path, schema: Schema, section: str, key: str, entry: Any):
    """The raw value of the file entry `{ value = ..., unit = "...", source = "..." }` of `section.key`, after
    checking the field exists and the unit is the schema's (the value is coerced by the schema later).
    Not RT-safe."""
    name = f"{section}.{key}"
    if key not in schema[section]:
        raise ConfigError(f"{p}: unknown field {name} (known: {schema.known(section)})")
    unit = schema[section][key].unit
    if not isinstance(entry, dict) or "value" not in entry or "unit" not in entry:
        raise ConfigError(f"{p}: {name} must be {{ value = ..., unit = \"{unit}\", source = \"...\" }}")
    extra = set(entry) - {"value", "unit", "source"}
    if extra:
        raise ConfigError(f"{p}: {name} has unknown keys {sorted(extra)} (allowed: value, unit, source)")
    if entry["unit"] != unit:
        raise ConfigError(f"{p}: {name} unit {show(entry['unit'])} does not match the schema unit {unit!r}")
    return entry["value"]


def read_toml(p: Path, schema: Schema) -> Config:
    """Read and validate a configuration file against `schema`. Every problem is a ConfigError naming the
    file (and its line, or the field): missing, a directory, unreadable, a symlink loop, too large, not
    UTF-8, not TOML, nested too deeply, or a bad value. Not RT-safe."""
    raw = parse_toml_file(Path(p))
    values: dict[str, dict[str, Any]] = {}
    sources: dict[str, dict[str, str]] = {}
    for section, entries in raw.items():
        if not isinstance(entries, dict):
            raise ConfigError(f"{p}: top-level key {show(section)} must be a [section] table")
        if section not in schema:
            raise ConfigError(f"{p}: unknown section [{section}] (known: {', '.join(schema)})")
        for key, entry in entries.items():
            values.setdefault(section, {})[key] = entry_value(p, schema, section, key, entry)
            sources.setdefault(section, {})[key] = str(entry.get("source", ""))
    try:
        return Config(values, sources, str(p), schema=schema)
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
    except RecursionError:   # a value nested thousands deep reached a check that walks it
        raise ConfigError(f"{p}: a value is nested too deeply") from None


def _read_bytes(p: Path) -> bytes:
    try:
        st = p.stat()
    except FileNotFoundError:
        raise ConfigError(f"configuration file {p} not found") from None
    except OSError as exc:   # ELOOP (symlink loop), EACCES on a parent, ENAMETOOLONG, ...
        raise ConfigError(f"{p}: cannot read the configuration file: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        kind = "a directory" if stat.S_ISDIR(st.st_mode) else "not a regular file"
        raise ConfigError(f"{p}: cannot read the configuration file: {kind}")
    if st.st_size > MAX_FILE_BYTES:
        raise ConfigError(f"{p}: configuration file is {st.st_size} bytes, more than the {MAX_FILE_BYTES} allowed")
    try:
        with open(p, "rb") as fh:
            data = fh.read(MAX_FILE_BYTES + 1)
    except OSError as exc:   # EACCES, EIO, ...
        raise ConfigError(f"{p}: cannot read the configuration file: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:
        raise ConfigError(f"{p}: configuration file is more than the {MAX_FILE_BYTES} bytes allowed")
    return data


def parse_toml_file(p: Path) -> dict[str, Any]:
    """The parsed TOML document of file `p`, or ConfigError naming the file and, where there is one, the line
    (file:line: ...). Not RT-safe."""
    data = _read_bytes(p)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = data.count(b"\n", 0, exc.start) + 1
        col = exc.start - (data.rfind(b"\n", 0, exc.start) + 1) + 1
        raise ConfigError(f"{p}:{line}:{col}: not UTF-8 (byte 0x{data[exc.start]:02x}); "
                          f"the configuration file must be UTF-8 text") from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"\(at line (\d+), column (\d+)\)", str(exc))
        where = f"{p}:{m.group(1)}:{m.group(2)}" if m else str(p)
        what = re.sub(r" \(at line \d+, column \d+\)$", "", str(exc))
        raise ConfigError(f"{where}: not valid TOML: {what}") from None
    except RecursionError:
        raise ConfigError(f"{p}: not valid TOML for this loader: arrays or tables nested too deeply") from None
    except ValueError as exc:   # e.g. an integer literal beyond Python's int-to-str digit limit
        raise ConfigError(f"{p}: not valid TOML for this loader: {exc}") from None
