import math
import textwrap
from pathlib import Path

import pytest

from plant_sim.sim.cases import SENSITIVITY_CASES, case_config, case_overrides
from controller.config import DEFAULT_CONFIG_PATH, SCHEMA, ConfigError, load_config


def test_default_configuration_loads_and_has_every_schema_field_with_unit_and_source():
    cfg = load_config()
    import tomllib

    raw = tomllib.loads(DEFAULT_CONFIG_PATH.read_text())
    for section, fields in SCHEMA.items():
        for key, f in fields.items():
            entry = raw[section][key]
            assert entry["unit"] == f.unit
            assert entry["source"].strip(), f"{section}.{key} has no source"
            assert cfg[section][key] == entry["value"]


def test_default_configuration_carries_the_papers_tables():
    cfg = load_config()
    assert cfg["rope"]["EA"] == 2.96e8 and cfg["rope"]["rho"] == 8.6 and cfg["rope"]["lc"] == 80.0
    assert cfg["conveyance"]["ms"] == 40000.0 and cfg["conveyance"]["e"] == 0.06
    assert cfg["actuator"]["Imax"] == 1.6 and cfg["actuator"]["tau1"] == 0.04
    assert cfg["mrd"]["dm1"] == 7512.1 and cfg["mrd"]["cm4"] == 911.6
    assert cfg["model"]["N"] == 4 and cfg["model"]["dt"] == 2e-4


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "c.toml"
    p.write_text(text)
    return p


def _default_text() -> str:
    return DEFAULT_CONFIG_PATH.read_text()


def test_unknown_field_is_an_error_naming_it(tmp_path):
    text = _default_text().replace("[rope]\n", '[rope]\nEA_typo = { value = 1.0, unit = "N", source = "x" }\n', 1)
    with pytest.raises(ConfigError, match=r"unknown field rope\.EA_typo"):
        load_config(_write(tmp_path, text))


def test_wrong_unit_is_an_error_naming_both_units(tmp_path):
    text = _default_text().replace('EA        = { value = 2.96e8, unit = "N"', 'EA        = { value = 2.96e8, unit = "kN"')
    with pytest.raises(ConfigError, match=r"rope\.EA unit 'kN' does not match the schema unit 'N'"):
        load_config(_write(tmp_path, text))


def test_missing_field_is_an_error_naming_it(tmp_path):
    lines = [ln for ln in _default_text().splitlines() if not ln.startswith("kp2 ")]
    with pytest.raises(ConfigError, match=r"missing field suspension\.kp2"):
        load_config(_write(tmp_path, "\n".join(lines)))


@pytest.mark.parametrize("dotted,value,pattern", [
    ("conveyance.ms", -1.0, r"conveyance\.ms = -1\.0 kg: allowed range \(0, "),
    ("suspension.kp1", 0.0, r"suspension\.kp1 = 0\.0 N/m: allowed range \(0, "),
    ("conveyance.e", 3.5, r"conveyance\.e = 3\.5 m: \|e\| must be < conveyance\.a = 3\.0 m"),
    ("conveyance.e", 0.31, r"\|eta_s\| = \|e/a\| = 0\.1033 >= safety\.eta_max = 0\.1"),
    ("model.dt", 0.002, r"model\.dt = 0\.002 s too large for the highest modal frequency"),
    ("model.N", 2.5, r"model\.N = 2\.5: expected an integer"),
    ("profile.v_max", 29.0, r"profile\.v_max = 29\.0 m/s is not reachable"),
    ("rope.EA", math.nan, r"rope\.EA = nan: must be finite"),
    ("service.rt_fair_slice_us", 50.0, r"service\.rt_fair_slice_us = 50\.0 us: must be 0 .* or in \[100, 100000\] us"),
])
def test_physically_impossible_parameters_are_rejected_with_field_and_range(dotted, value, pattern):
    with pytest.raises(ConfigError, match=pattern):
        load_config().with_overrides({dotted: value})


def test_malformed_toml_is_reported_with_the_file(tmp_path):
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_config(_write(tmp_path, "[rope\nEA = 1"))


def test_entry_without_unit_is_rejected(tmp_path):
    text = _default_text().replace('rho       = { value = 8.6,    unit = "kg/m",  source = "Table 1" }', "rho = 8.6")
    with pytest.raises(ConfigError, match=r"rope\.rho must be \{ value"):
        load_config(_write(tmp_path, text))


def test_config_hash_changes_with_any_value_and_is_stable():
    a = load_config()
    assert a.hash == load_config().hash
    assert a.with_overrides({"rope.rho": 8.7}).hash != a.hash


@pytest.mark.parametrize("case", SENSITIVITY_CASES)
def test_every_sensitivity_case_builds_a_valid_configuration(case):
    cfg = case_config(load_config(), case)
    field, value = next(iter(case_overrides(case).items()))
    assert cfg.get(field) == value
    assert cfg["profile"]["lift"] == 832.0


@pytest.mark.parametrize("bad", ["e-0.04", "x_1", "nominal2", "e_", "m_abc"])
def test_malformed_case_names_are_rejected_with_the_allowed_forms(bad):
    with pytest.raises(ConfigError, match="expected 'nominal' or <factor>_<value>"):
        case_overrides(bad)
