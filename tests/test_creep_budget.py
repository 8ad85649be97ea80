"""The design basis's rope-length creep budget, derived at the lightest load (docs/disturbance-model.md,
"Design basis"): the creep force kp delta_L s does not scale with the mass, so its share of eta is largest
on the empty conveyance, and the configured `disturbance.delta_L` must keep it within 0.04 of the eta
budget there. The creep alone is config/plant-creep-only.toml (eccentricity, run-out and guide transients
off, delta_L = -1e-3); the uncontrolled plant is linear in delta_L, so its J_eta_max is the gain."""
import pytest

from controller.config import DEFAULT_CONFIG_PATH, load_config, load_plant_config
from plant_sim.sim.engine import Plant, simulate
from plant_sim.sim.strategies import Uncontrolled

#: the eta budget's creep allocation (docs/disturbance-model.md: 0.02 static + <= 0.04 creep + 0.04 dynamics)
CREEP_SHARE = 0.04
CREEP_ONLY = DEFAULT_CONFIG_PATH.parent / "plant-creep-only.toml"


def _creep_gain(direction: str, payload_kg: float) -> float:
    """J_eta_max of the uncontrolled trip with only the creep, per 1e-3 of delta_L."""
    cfg = load_config().with_overrides({"profile.direction": direction})
    ms = cfg["conveyance"]["mass_kg"] + payload_kg
    plant_cfg = load_plant_config(CREEP_ONLY, cfg).with_overrides({"conveyance.ms": ms})
    unit = abs(plant_cfg["disturbance"]["delta_L"]) / 1e-3
    return simulate(Plant.from_config(plant_cfg), Uncontrolled(), record_every=5).indices["J_eta_max"] / unit


@pytest.mark.parametrize("direction", ["up", "down"])
def test_the_design_basis_creep_stays_within_its_share_of_the_eta_budget_on_the_empty_conveyance(direction):
    cfg = load_config()
    gain = _creep_gain(direction, 0.0)
    share = gain * abs(cfg["disturbance"]["delta_L"]) / 1e-3
    assert share <= CREEP_SHARE, (f"{direction}: creep share {share:.4f} of eta at 15 t "
                                  f"(gain {gain:.4f} per 1e-3, delta_L {cfg['disturbance']['delta_L']:g})")


def test_the_creeps_share_of_eta_is_largest_on_the_empty_conveyance_and_falls_like_one_over_the_mass():
    cfg = load_config()
    empty, rated = _creep_gain("up", 0.0), _creep_gain("up", cfg["conveyance"]["payload_rated_kg"])
    m_empty = cfg["conveyance"]["mass_kg"]
    m_rated = m_empty + cfg["conveyance"]["payload_rated_kg"]
    assert empty > rated
    # independent reference: a fixed creep force over the weight M g scales as 1 / M; the suspension's
    # vertical bounce (a larger relative swing of T1 + T2 on the lighter conveyance) only adds to it
    assert empty / rated >= m_rated / m_empty * 0.95
