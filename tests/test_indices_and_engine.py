import numpy as np
import pytest

from plant_sim.model import galerkin as gk
from controller.config import load_config
from plant_sim.model.driver import driver_step
from plant_sim.sim.engine import Plant, simulate
from plant_sim.sim.indices import margin, performance_indices, reduction_rate
from plant_sim.model.mrd import f_mrd
from plant_sim.sim.opd import _levels, opd_search
from plant_sim.sim.strategies import ActiveStrategy, ForceHistory, OptimisedPassive, Uncontrolled


def test_indices_of_a_known_signal_match_their_definitions():
    dt = 1e-3
    t = np.arange(0.0, 3.0 + dt / 2, dt)
    eta = 0.02 + 0.1 * np.sin(2 * np.pi * t)          # |eta| >= 0.1 for a known fraction of each period
    stage = np.where(t < 1.0, 0, np.where(t < 2.0, 1, 2))
    dTd = 1e3 * np.sin(2 * np.pi * t) * (stage + 1)
    ind = performance_indices(t, eta, eta - 0.02, dTd, stage, 0.1)
    assert ind["J_eta_max"] == pytest.approx(0.12, abs=1e-6)
    assert ind["Ms"] == pytest.approx(-0.02, abs=1e-6)
    # 0.02 + 0.1 sin >= 0.1  <=> sin >= 0.8: fraction (pi - 2 asin 0.8) / (2 pi) of each second
    expected_tv = 3.0 * (np.pi - 2 * np.arcsin(0.8)) / (2 * np.pi)
    assert ind["Tv_s"] == pytest.approx(expected_tv, abs=2 * dt)
    assert ind["J_eta_tilde_rms"] == pytest.approx(0.1 / np.sqrt(2), rel=1e-3)
    assert ind["stages"]["deceleration"]["J_dT_max_kN"] == pytest.approx(3.0, rel=1e-4)
    assert ind["stages"]["constant"]["J_dT_rms_kN"] == pytest.approx(2.0 / np.sqrt(2), rel=1e-3)


def test_reduction_rate_and_margin_follow_their_formulas():
    assert reduction_rate(10.0, 4.0) == pytest.approx(60.0)
    assert np.allclose(margin(np.array([0.05, -0.12]), 0.1), [0.05, -0.02])


@pytest.fixture(scope="module")
def plant():
    return Plant.from_config(load_config())


class ConstantCurrent(ActiveStrategy):
    name = "const-I"
    damper_kind = gk.DAMPER_MRD

    def __init__(self, I):
        self.I = I
        self.calls = 0

    def command(self, t, sample, X, out):
        self.calls += 1
        out[0] = self.I
        out[1] = 0.5 * self.I


def test_active_strategy_is_called_every_step_and_the_mrd_acts_at_the_driver_current(plant):
    from plant_sim.model.mrd import amplitude_update

    s = ConstantCurrent(1.2)
    res = simulate(plant, s, dt=2e-4, t_end=0.5)
    assert s.calls == 2500
    # applied current follows the exact driver solution of Eq. 34 from 0 A
    I = np.zeros(2501)
    for k in range(2500):
        I[k + 1] = driver_step(I[k], 1.2, 2e-4, 0.04, 10.0, 1.6)
    assert np.allclose(res["I1"], I, rtol=1e-12, atol=0.0)
    assert 1.19 < res["I1"][-1] < 1.2
    # recorded force = f_MRD at the recorded stroke, stroke rate and current, with the excitation
    # amplitude replayed from the recorded stroke rates (updated after each sample)
    V = plant.mrd.v_floor_mm_s
    for k in range(1, 2501):
        F = f_mrd(res["xm1"][k], res["xm1_dot"][k], res["I1"][k], V, plant.mrdp)
        assert res["Fm1"][k] == pytest.approx(F, rel=1e-12, abs=1e-9)
        V = amplitude_update(V, res["xm1_dot"][k], 2e-4, plant.mrdp)


def test_force_replay_with_zero_force_reproduces_the_uncontrolled_run(plant):
    replay = ForceHistory(np.array([0.0]), np.zeros((1, 2)))
    a = simulate(plant, replay, t_end=2.0)
    b = simulate(plant, Uncontrolled(), t_end=2.0)
    assert np.max(np.abs(a["dTd"] - b["dTd"])) <= 1e-9 * np.max(np.abs(b["dTd"]))


def test_viscous_force_replayed_as_ideal_forces_reproduces_the_opd_run_closely(plant):
    opd = simulate(plant, OptimisedPassive(1e4), t_end=3.0)
    replay = ForceHistory(opd["t"], np.column_stack([opd["Fm1"], opd["Fm2"]]))
    rep = simulate(plant, replay, t_end=3.0)
    # zero-order hold of the force over a step vs the force inside RK4 stages: O(dt) difference
    assert np.max(np.abs(rep["dTd"] - opd["dTd"])) < 1e-3 * np.max(np.abs(opd["dTd"]))


def test_opd_levels_refine_by_ten_down_to_the_search_step():
    assert _levels(1e5, 10.0) == [5000.0, 500.0, 50.0, 10.0]


def test_opd_search_finds_the_grid_optimum_that_brute_force_finds():
    cfg = load_config().with_overrides({"profile.lift": 120.0, "profile.v_max": 6.0, "model.dt": 1e-3,
                                        "opd.cp_max": 4e4, "opd.cp_step": 2000.0, "opd.cp": 0.0})
    res = opd_search(cfg, jobs=1)
    ev = np.array(res["evaluated"])
    assert res["n_simulations"] == ev.shape[0] == 21
    assert res["cp_opt"] == ev[np.argmin(ev[:, 1]), 0]
    assert ev[0, 1] == pytest.approx(1.0)  # J_OPD(0) = 0.5 + 0.5 by definition


def test_actuator_indices_of_known_signals_match_their_definitions():
    from controller.study.actuator_indices import actuator_indices

    n = 1001
    t = np.linspace(0.0, 10.0, n)
    sel = slice(0, n - 1)
    e_Fa = np.where((t >= 2.0) & (t < 4.5), 3000.0, 0.0)          # projection active 25% of the time
    eta = 0.05 + 0.02 * (t >= 3.0)                                 # margin 0.03 during part of it
    I1 = np.full(n, 0.8)
    I1c = np.where(t < 5.0, 1.6, 0.8)                              # at Imax half of the time
    I2 = np.zeros(n)
    I2c = np.full(n, 0.1)                                          # tracking error 0.1 A throughout
    F1s, F2s = np.full(n, 2000.0), np.full(n, 500.0)
    Fm1, Fm2 = F1s + 300.0, F2s - 100.0                            # e_Fr = 400 N
    data = {"t": t, "e_Fa": e_Fa, "eta": eta, "I1": I1, "I2": I2, "I1_cmd": I1c, "I2_cmd": I2c, "Fm1": Fm1,
            "Fm2": Fm2, "F1_star": F1s, "F2_star": F2s, "Fd_nom": np.full(n, -5000.0), "law_flags": np.zeros(n),
            "act_flags": np.zeros(n), "gT": np.full(n, -1e-5)}
    a = actuator_indices(data, 0.1, 1.6, 1e-6)
    assert a["Rp_pct"] == pytest.approx(25.0, abs=0.2)
    assert a["Ms_p"] == pytest.approx(0.03)
    assert a["I_max_A"] == [0.8, 0.0] and a["I_rms_A"][0] == pytest.approx(0.8)
    assert a["I_rmse_A"][1] == pytest.approx(0.1) and a["I_rmse_A"][0] == pytest.approx(np.sqrt(0.5) * 0.8, rel=1e-2)
    assert a["sat_pct"] == [pytest.approx(50.0, abs=0.2), 0.0]
    assert a["proj_peak_kN"] == pytest.approx(3.0) and a["proj_rms_kN"] == pytest.approx(3.0 * 0.5, rel=1e-2)
    assert a["dF_err_peak_kN"] == pytest.approx(0.4) and a["dF_rmse_kN"] == pytest.approx(0.4)
    assert a["Fd_nom_peak_kN"] == pytest.approx(5.0)
    no_proj = actuator_indices({**data, "e_Fa": np.zeros(n)}, 0.1, 1.6, 1e-6)
    assert no_proj["Rp_pct"] == 0.0 and no_proj["Ms_p"] is None
