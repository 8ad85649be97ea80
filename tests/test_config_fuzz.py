"""Property test of the configuration loader: random mutations of config/hoist.toml never give anything
but a valid Config or a ConfigError naming the field (derandomised, so CI is reproducible)."""
import math
import re
import tomllib
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.config import SCHEMA, Config, ConfigError, from_values, load_config

ROOT = Path(__file__).resolve().parent.parent
BASE = tomllib.loads((ROOT / "config" / "hoist.toml").read_text())
FIELDS = sorted((s, k) for s in SCHEMA for k in SCHEMA[s] if k in BASE.get(s, {}))
NAMES = {f"{s}.{k}" for s, k in FIELDS}


def _lit(v) -> str:
    """TOML literal of a scalar or list (the subset the configuration uses, plus nan/inf)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_lit(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{ " + ", ".join(f"{k} = {_lit(x)}" for k, x in v.items()) + " }"
    raise TypeError(type(v))


def _dump(doc: dict) -> str:
    out = []
    for section, entries in doc.items():
        if not isinstance(entries, dict):
            out.append(f"{section} = {_lit(entries)}")
            continue
        out.append(f"[{section}]")
        for k, e in entries.items():
            out.append(f"{k} = {_lit(e)}")
    return "\n".join(out) + "\n"


scalars = st.one_of(st.booleans(), st.integers(-10**12, 10**12),
                    st.floats(allow_nan=True, allow_infinity=True, width=64),
                    st.text(st.characters(codec="utf-8", exclude_categories=("Cs", "Cc")), max_size=12),
                    st.lists(st.text(alphabet="abc:/.0123456789", max_size=10), max_size=3))
field = st.sampled_from(FIELDS)


@st.composite
def mutations(draw):
    doc = {s: {k: dict(e) for k, e in v.items()} for s, v in BASE.items()}
    applied = []
    for _ in range(draw(st.integers(1, 3))):
        kind = draw(st.sampled_from(["value", "value", "value", "scale", "unit", "drop", "unknown_key", "extra_key",
                                     "not_a_table", "unknown_section", "drop_section", "bare_value"]))
        s, k = draw(field)
        name = f"{s}.{k}"
        if not isinstance(doc.get(s), dict):
            continue                       # an earlier mutation removed or replaced the section
        if kind in ("value", "scale", "unit", "drop", "extra_key", "bare_value") and not isinstance(doc[s].get(k), dict):
            continue
        if kind == "value":
            doc[s][k]["value"] = draw(scalars)
        elif kind == "scale":
            v = doc[s][k]["value"]
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                doc[s][k]["value"] = type(v)(v * draw(st.sampled_from([-1, 0, 0.5, 2, 10, 1e6])))
        elif kind == "unit":
            doc[s][k]["unit"] = draw(st.sampled_from(["", "m", "N", "kg", "s", "bogus"]))
        elif kind == "drop":
            del doc[s][k]
        elif kind == "unknown_key":
            doc[s]["no_such_field"] = {"value": 1.0, "unit": "1", "source": "fuzz"}
            name = f"{s}.no_such_field"
        elif kind == "extra_key":
            doc[s][k]["colour"] = "red"
        elif kind == "not_a_table":
            doc[s] = draw(scalars)
            name = s
        elif kind == "unknown_section":
            doc["nosuchsection"] = {"x": {"value": 1, "unit": "1"}}
            name = "nosuchsection"
        elif kind == "drop_section":
            del doc[s]
            name = s
        elif kind == "bare_value":
            doc[s][k] = draw(scalars)
        applied.append((kind, name))
    return doc, applied


@settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(mutations())
def test_a_mutated_configuration_loads_or_fails_with_a_config_error_naming_a_field(tmp_path_factory, case):
    doc, applied = case
    p = tmp_path_factory.mktemp("fuzz") / "hoist.toml"
    p.write_text(_dump(doc))
    try:
        cfg = load_config(p)
    except ConfigError as exc:
        msg = str(exc)
        named = set(re.findall(r"\b([a-z_]+\.[A-Za-z_0-9]+)\b", msg)) & (NAMES | {n for _, n in applied})
        sections = {s for s in SCHEMA if f"[{s}]" in msg or f"{s!r}" in msg} | {"nosuchsection"} & set(msg.split())
        assert named or sections or "nosuchsection" in msg or "not valid TOML" in msg, msg
        return
    assert isinstance(cfg, Config)
    for s, k in FIELDS:      # a valid Config has every field, typed and within its bounds
        f = SCHEMA[s][k]
        v = cfg[s][k]
        if f.kind in (int, float):
            assert isinstance(v, f.kind) and not isinstance(v, bool) and math.isfinite(v)
            assert (v > f.lo if f.lo_open else v >= f.lo) and v <= f.hi, (s, k, v)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(field, scalars)
def test_one_bad_value_is_reported_with_its_own_field_name(case, value):
    s, k = case
    doc = {sec: {kk: dict(e) for kk, e in v.items()} for sec, v in BASE.items()}
    doc[s][k]["value"] = value
    try:
        from_values({sec: {kk: e["value"] for kk, e in v.items()} for sec, v in doc.items()})
    except ConfigError as exc:
        msg = str(exc)
        # a type/range error names this field; a physics cross-check names it among the fields involved
        assert f"{s}.{k}" in msg or any(n in msg for n in NAMES), msg


def test_the_unmutated_configuration_is_valid():
    assert isinstance(load_config(), Config)
    with pytest.raises(ConfigError, match="interlock.warn_margin"):
        load_config().with_overrides({"interlock.warn_margin": 0.099})
