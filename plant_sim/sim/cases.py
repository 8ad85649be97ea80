"""Named operating cases: `nominal` and the one-factor-at-a-time sensitivity levels of docs/method.md §9."""
from __future__ import annotations

import re

from plant_sim.config import Config, ConfigError

#: prefix -> (config field, unit) of a sensitivity factor
FACTORS = {
    "e": ("conveyance.e", "m"),
    "m": ("conveyance.ms", "kg"),
    "a": ("profile.a_h", "m/s^2"),
    "v": ("profile.v_max", "m/s"),
    "I": ("actuator.Imax", "A"),
}

#: the 15 sensitivity cases of docs/method.md §9 (three levels per factor; the middle level is nominal)
SENSITIVITY_CASES = (
    "e_0.04", "e_0.06", "e_0.08",
    "m_30000", "m_40000", "m_50000",
    "a_0.50", "a_0.65", "a_0.80",
    "v_9", "v_11", "v_13",
    "I_0.6", "I_1.0", "I_1.6",
)

#: a sensitivity case name: factor prefix and level
CASE_RE = re.compile(r"^([emavI])_([0-9]+(?:\.[0-9]+)?)$")


def case_overrides(case: str) -> dict[str, float]:
    """Config overrides of a case name like `nominal`, `e_0.04`, `m_30000`, `a_0.80`, `v_9`, `I_0.6`.
    Raises ConfigError naming the case and the allowed forms."""
    if case == "nominal":
        return {}
    m = CASE_RE.match(case)
    if not m:
        raise ConfigError(f"case {case!r}: expected 'nominal' or <factor>_<value> with factor in "
                          f"{{e (eccentricity m), m (mass kg), a (acceleration m/s^2), v (max speed m/s), I (Imax A)}}, "
                          f"e.g. e_0.04, m_30000, a_0.80, v_9, I_0.6")
    field, _unit = FACTORS[m.group(1)]
    return {field: float(m.group(2))}


def case_config(cfg: Config, case: str) -> Config:
    """Validated config of a case (sensitivity studies keep the lift distance: profile.lift is untouched)."""
    return cfg.with_overrides(case_overrides(case))
