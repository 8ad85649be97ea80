"""The Table-6 fit (paper-fit-dT, its creep bound), the per-switch guide-transient amplitudes, and the
disturbance-set x strategy matrix of `hoistctl reproduce` (ties, actuator-bound worst instants)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from controller.config import load_config
from plant_sim.model.disturbances import DisturbanceParams, disturbance_state
from plant_sim.model.profile import HoistingProfile


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _guide_force(t, prof, dist, ms):
    """db_1 [N] of the model at time t (the guide-contact pair; rope run-out and creep are zero)."""
    out = np.zeros(9)
    disturbance_state(t, 0.0, 0.0, 0.0, prof.as_array(), dist.as_array(ms), out)
    return out[6]


def test_each_switch_carries_its_own_guide_transient_amplitude_as_the_hand_written_sum():
    prof = HoistingProfile(900.0, 832.0, 0.65, 13.0)
    ms, kappa, om, tau = 40_000.0, 0.2, 1.5, 3.0
    dist = DisturbanceParams(0.0, 0.0, 15.7, kappa, om, tau, kappa_rel_t1=1.7, kappa_rel_t2=-4.0)
    switches = ((0.0, +1.0), (prof.t1, -1.7), (prof.t2, +4.0), (prof.tf, -4.0))  # r_k * sign of the jump
    for t in (3.0, prof.t1 + 2.0, prof.t2 + 0.7, prof.tf - 0.1):
        # db_1 = kappa ms / 2 sum_k r_k Delta_k exp(-(t - t_k)/tau) sin(om (t - t_k)), Delta_k = +/- a_h
        ref = 0.5 * kappa * ms * sum(r * prof.a_h * math.exp(-(t - tk) / tau) * math.sin(om * (t - tk))
                                     for tk, r in switches if t > tk)
        assert _guide_force(t, prof, dist, ms) == pytest.approx(ref, rel=1e-12, abs=1e-9)


def test_the_paper_fit_dT_set_meets_the_six_table_6_figures_within_ten_percent(cfg):
    from plant_sim.sim.calibration_dt import DT_FIGURES, stage_figures
    from plant_sim.sim.disturbance_sets import with_disturbance_set
    from plant_sim.sim.engine import Plant, simulate
    from plant_sim.sim.strategies import Uncontrolled

    ind = simulate(Plant.from_config(with_disturbance_set(cfg, "paper-fit-dT")), Uncontrolled(), record_every=5).indices
    fig = stage_figures(ind)
    for k, paper in DT_FIGURES.items():
        assert abs(fig[k] / paper - 1.0) <= 0.10, (k, fig[k], paper)


def test_the_creep_bound_follows_the_quasi_static_spring_force_and_paper_fit_dT_respects_it(cfg):
    from plant_sim.sim.calibration_dt import DTBasis
    from plant_sim.sim.disturbance_sets import DISTURBANCE_SETS

    basis = DTBasis(cfg, omegas=(1.0,), taus=(16.0,))
    b = basis.creep_bound(1.0)
    pr = basis.profile
    # independent reference: the quasi-static spring force kp delta_L s(t) at the evaluation instant
    s = pr.v_max * pr.t1 / 2 + pr.v_max * (b["t_eval_s"] - pr.t1)
    kp = cfg["suspension"]["kp1"]
    assert b["dTd_per_delta_L_kN"] * 1e3 == pytest.approx(kp * s, rel=0.10)
    assert b["delta_L_max"] == pytest.approx(b["P_c_kN"] * 1e3 / (b["dTd_per_delta_L_kN"] * 1e3))
    fit = DISTURBANCE_SETS["paper-fit-dT"]
    assert abs(fit["disturbance.delta_L"]) <= b["delta_L_max"]
    assert abs(DISTURBANCE_SETS["paper-fit"]["disturbance.delta_L"]) > 3 * b["delta_L_max"]


def _cell(J, bound=None):
    worst = {"t_s": 1.0, "eta": J}
    if bound is not None:
        worst["actuator_bound"] = bound
    return {"J_eta_max": J, "worst": worst}


def test_the_matrix_summary_groups_ties_and_names_the_laws_bound_by_the_actuator_at_once():
    from controller.study.matrix import build_matrix

    # the paper-fit row of docs/opd-search.md: SMC-MRD and BLF-MRD-FT tie at the same saturated command
    # (0.1157 both), the paper's BLF-MRD is actuator-bound too with the opposite force and does not tie
    cells = {"UC": _cell(0.1270), "OPD": _cell(0.1319), "SMC-MRD": _cell(0.11570, True),
             "BLF-MRD": _cell(0.1542, True), "BLF-MRD-FT": _cell(0.115701, True)}
    m = build_matrix({"paper-fit": cells}, {"paper-fit": {"J_eta_max_bound": 0.1151}})["paper-fit"]
    assert m["summary"]["ties"] == [["SMC-MRD", "BLF-MRD-FT"]]
    assert m["summary"]["actuator_bound_at_worst"] == ["BLF-MRD", "BLF-MRD-FT", "SMC-MRD"]
    assert m["summary"]["best"] == "SMC-MRD"
    assert m["summary"]["margin_to_bound"]["UC"] == pytest.approx(0.0119)


def test_the_worst_instant_is_actuator_bound_when_the_demand_lies_outside_the_attainable_set_there():
    from controller.study.matrix import worst_instant

    t = np.linspace(0.0, 1.0, 6)
    data = {"t": t, "eta": np.array([0.01, 0.05, 0.09, 0.02, 0.01, 0.5]), "I1": np.full(6, 1.6),
            "I2": np.zeros(6), "Fm1": np.full(6, 7e3), "Fm2": np.zeros(6), "Fd_nom": np.full(6, -9e3),
            "e_Fa": np.array([0.0, 0.0, 2e3, 0.0, 0.0, 0.0])}
    w = worst_instant(data, 1e-6)  # the last sample (tf) is excluded, as in the indices
    assert w["t_s"] == pytest.approx(0.4) and w["actuator_bound"] is True
    assert w["demand_outside_pct"] == pytest.approx(20.0) and w["dF_kN"] == pytest.approx(7.0)
    data["e_Fa"][2] = 0.0
    assert worst_instant(data, 1e-6)["actuator_bound"] is False
