"""Control laws, formulations and the closed loop."""
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.law.blf import FLAG_BARRIER, FLAG_CAP, FLAG_GT, blf_law
from controller.law.model import feedthrough_demand, output_terms
from controller.law.smc import smc_law
from controller.study.mrd_strategies import make_strategy, run
from plant_sim.model import galerkin as gk
from controller.config import load_config
from plant_sim.sim.engine import Plant, simulate
from plant_sim.sim.strategies import ActiveStrategy

ROOT = Path(__file__).resolve().parent.parent
finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)


@settings(max_examples=500, deadline=None, derandomize=True)
@given(x1=st.floats(-1.0, 1.0), x2=finite, fT=finite, gT=st.floats(-1.0, 1.0), kb=st.floats(1e-3, 0.2))
def test_the_barrier_law_never_returns_nan_or_inf(x1, x2, fT, gT, kb):
    Fd, flags = blf_law(x1, x2, fT, gT, kb, 0.85, 1.6, 0.05, 0.004)
    assert np.isfinite(Fd)
    if abs(x1) >= kb:
        assert flags & FLAG_BARRIER


def test_a_state_at_or_beyond_the_barrier_gives_a_finite_saturated_flagged_demand():
    for x1 in (0.08, 0.0800001, 0.5, -3.0):
        Fd, flags = blf_law(x1, 0.0, 0.0, -1e-5, 0.08, 0.85, 1.6, 0.05, 0.004)
        assert np.isfinite(Fd) and flags & FLAG_BARRIER and flags & FLAG_CAP
    Fd, flags = blf_law(np.nan, 0.0, 0.0, -1e-5, 0.08, 0.85, 1.6, 0.05, 0.004)
    assert Fd == 0.0 and flags & FLAG_GT
    Fd, flags = smc_law(0.01, np.inf, 0.0, -1e-5, 0.85, 1.6, 0.05, 0.004)
    assert Fd == 0.0 and flags & FLAG_GT


def test_blf_law_reduces_to_the_published_expression_inside_the_barrier():
    x1, x2, fT, gT, kb = 0.03, -0.01, 0.2, -2e-5, 0.08
    c1, c2, kr, eps = 0.85, 1.6, 0.05, 0.004
    z2 = x2 + c1 * x1
    expected = (-fT - c1 * x2 - c2 * z2 - x1 / (kb ** 2 - x1 ** 2) - kr * np.tanh(z2 / eps)) / gT
    assert blf_law(x1, x2, fT, gT, kb, c1, c2, kr, eps)[0] == pytest.approx(expected, rel=1e-14)


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_a_differential_force_moves_the_measured_imbalance_directly_and_opposite_to_gT(cfg):
    """Why the paper formulation fails in this plant: a force pair Fd > 0 raises T1 - T2 at once by
    ~Fd (feedthrough), whereas gT < 0 predicts it lowers eta_ddot."""
    plant = Plant.from_config(cfg.with_overrides({"disturbance.delta_L": 0.0, "disturbance.kappa": 0.0,
                                                  "disturbance.A_w": 0.0}))
    b = plant.basis
    X = plant.initial_state()
    rec0, rec1 = np.zeros(gk.N_REC), np.zeros(gk.N_REC)
    Fd = 5000.0
    cmd = np.array([Fd / 2, -Fd / 2])
    gk.measure(1.0, X, plant.pp, b.phi1, plant.prof, plant.dp, gk.DAMPER_FORCE, np.zeros(2), np.zeros(4),
               plant.mrdp, np.zeros(9), rec0)
    work = np.zeros((6, max(X.size, 9)))
    for k in range(50):  # 10 ms
        gk.rk4_step(1.0 + k * 2e-4, X, 2e-4, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, plant.prof, plant.dp,
                    gk.DAMPER_FORCE, cmd, np.zeros(4), plant.mrdp, work)
    gk.measure(1.01, X, plant.pp, b.phi1, plant.prof, plant.dp, gk.DAMPER_FORCE, cmd, np.zeros(4), plant.mrdp,
               np.zeros(9), rec1)
    d_dT = (rec1[gk.R_T1] - rec1[gk.R_T2]) - (rec0[gk.R_T1] - rec0[gk.R_T2])
    assert 0.85 * Fd < d_dT <= Fd
    gT = output_terms(X, rec1[gk.R_T1], rec1[gk.R_T2], 880.0, -1.0, -0.65, 0.0, plant.pp, b.G, b.H, b.K0, b.R,
                      b.phi1)[3]
    assert gT < 0.0


@settings(max_examples=300, deadline=None, derandomize=True)
@given(T1=st.floats(1e5, 3e5), T2=st.floats(1e5, 3e5), Fm1=st.floats(-2e4, 2e4), Fm2=st.floats(-2e4, 2e4),
       Fc=st.floats(-2e4, 2e4))
def test_the_feedthrough_demand_puts_the_imbalance_exactly_back_to_eta_s(T1, T2, Fm1, Fm2, Fc):
    eta_s = 0.02
    Fd, flags = feedthrough_demand(T1, T2, Fm1, Fm2, Fc, eta_s, 0.08)
    assert flags == 0
    F1, F2 = 0.5 * (Fc + Fd), 0.5 * (Fc - Fd)
    T1n, T2n = T1 - Fm1 + F1, T2 - Fm2 + F2
    assert (T1n - T2n) / (T1n + T2n) == pytest.approx(eta_s, abs=1e-12)


class IdealForceLaw(ActiveStrategy):
    """A law on an ideal force actuator (no projection) with the relative-degree-two output the
    paper's analysis assumes: the spring-path imbalance (measured tension minus the applied force)."""

    damper_kind = gk.DAMPER_FORCE

    def __init__(self, law, kb):
        self.law, self.kb, self.name = law, kb, law

    def reset(self, plant):
        self.plant = plant
        self.eta_s = plant.statics.eta_s

    def command(self, t, sample, X, out):
        p = self.plant
        b = p.basis
        T1 = sample[gk.R_T1] - sample[gk.R_FM1]
        T2 = sample[gk.R_T2] - sample[gk.R_FM2]
        from plant_sim.model.profile import profile_state

        _, _, _, l, v, vdot = profile_state(t, p.prof)
        eta, eta_dot, fT, gT = output_terms(X, T1, T2, l, v, vdot, 0.0, p.pp, b.G, b.H, b.K0, b.R, b.phi1)
        if self.law == "BLF":
            Fd, _ = blf_law(eta - self.eta_s, eta_dot, fT, gT, self.kb, 0.85, 1.6, 0.05, 0.004)
        else:
            Fd, _ = smc_law(eta - self.eta_s, eta_dot, fT, gT, 0.85, 1.6, 0.05, 0.004)
        out[0] = 0.5 * Fd
        out[1] = -0.5 * Fd


def _spring_eta_tilde(res, plant):
    T1 = res["T1"] - res["Fm1"]
    T2 = res["T2"] - res["Fm2"]
    return (T1 - T2) / (T1 + T2) - plant.statics.eta_s


def test_blf_keeps_eta_tilde_inside_kb_when_no_projection_occurs_theorem_1(cfg):
    plant = Plant.from_config(cfg)
    res = simulate(plant, IdealForceLaw("BLF", plant.statics.kb), t_end=25.0)
    z = _spring_eta_tilde(res, plant)
    assert np.all(np.isfinite(z))
    assert np.max(np.abs(z)) < plant.statics.kb


def test_with_a_tighter_artificial_kb_smc_crosses_it_while_blf_does_not(cfg):
    plant = Plant.from_config(cfg)
    kb_art = 0.01
    blf = _spring_eta_tilde(simulate(plant, IdealForceLaw("BLF", kb_art), t_end=25.0), plant)
    smc = _spring_eta_tilde(simulate(plant, IdealForceLaw("SMC", kb_art), t_end=25.0), plant)
    assert np.max(np.abs(blf)) < kb_art
    assert np.max(np.abs(smc)) > kb_art


def test_mrd_closed_loop_keeps_currents_in_range_and_slew_limited(cfg):
    plant = Plant.from_config(cfg)
    res = run(plant, make_strategy("BLF-MRD", cfg, formulation="feedthrough"), t_end=30.0)
    for I in (res["I1"], res["I2"]):
        assert np.all(I >= 0.0) and np.all(I <= 1.6)
        assert np.max(np.abs(np.diff(I))) <= 10.0 * 2e-4 * (1 + 1e-9)
    for Ic in (res["I1_cmd"], res["I2_cmd"]):
        assert np.all(Ic >= 0.0) and np.all(Ic <= 1.6)
    assert np.all(res["Fd_a"] >= res["Dmin"] - 1e-6) and np.all(res["Fd_a"] <= res["Dmax"] + 1e-6)
    assert np.allclose(res["F1_star"] - res["F2_star"], res["Fd_a"], atol=1e-6)


def test_control_rate_holds_the_command_between_control_periods(cfg):
    plant = Plant.from_config(cfg)
    s = make_strategy("BLF-MRD", cfg, formulation="feedthrough", control_rate_hz=500.0)
    assert s.control_every(2e-4) == 10
    res = run(plant, s, t_end=2.0)
    changes = np.nonzero(np.diff(res["I1_cmd"]))[0] + 1  # record index k holds the command used in step k+1
    assert changes.size > 10
    assert np.all((changes - 1) % 10 == 0)


def test_the_feedthrough_formulation_lowers_the_imbalance_and_violation_time_below_uc(cfg):
    # on the paper-calibrated disturbances, where the uncontrolled trip violates the limit (Tv 3.3 s); the
    # design basis's nominal uncontrolled trip keeps it (Tv 0), so it could not show a shorter violation
    from plant_sim.sim.disturbance_sets import with_disturbance_set

    cfg = with_disturbance_set(cfg, "paper-fit")
    plant = Plant.from_config(cfg)
    uc = simulate(plant, make_strategy("UC", cfg), record_every=10).indices
    assert uc["Tv_s"] > 0.0
    ft = run(plant, make_strategy("BLF-MRD", cfg, formulation="feedthrough"), record_every=10).indices
    assert ft["J_eta_max"] < uc["J_eta_max"]
    assert ft["Tv_s"] < 0.5 * uc["Tv_s"]


@pytest.mark.parametrize("strategy", ["SMC-MRD", "BLF-MRD", "BLF-MRD-FT"])
def test_simulate_prints_the_same_json_for_mrd_strategies_plus_the_actuator_block(strategy):
    r = subprocess.run([sys.executable, "-m", "controller.cli", "simulate", "--strategy", strategy, "--json",
                        "--dt", "4e-4"], capture_output=True, text=True, cwd=ROOT, timeout=300)
    assert r.returncode == 0, r.stderr
    run_ = json.loads(r.stdout)
    assert {"J_eta_max", "Ms", "Tv_s", "J_eta_tilde_rms", "J_dT_max_kN", "J_dT_rms_kN", "stages", "wall_s"} <= set(run_)
    a = run_["actuator"]
    for k in ("Rp_pct", "Ms_p", "I_max_A", "I_rms_A", "I_rmse_A", "sat_pct", "proj_peak_kN", "proj_rms_kN",
              "dF_err_peak_kN", "dF_rmse_kN"):
        assert k in a
    assert len(a["I_max_A"]) == 2


@pytest.mark.parametrize("formulation,rate", [("paper", None), ("feedthrough", None), ("feedthrough", 500.0)])
def test_the_engine_hook_path_reproduces_the_compiled_closed_loop(cfg, formulation, rate):
    """The per-step Python hook of an MRD strategy and the compiled closed loop are the same sequence."""
    plant = Plant.from_config(cfg)
    s = make_strategy("BLF-MRD", cfg, formulation=formulation, control_rate_hz=rate)
    compiled = run(plant, s, t_end=0.6)
    hook = simulate(plant, make_strategy("BLF-MRD", cfg, formulation=formulation, control_rate_hz=rate), t_end=0.6)
    for ch in ("I1", "I2", "Fm1", "Fm2", "dTd"):
        scale = max(np.max(np.abs(compiled[ch])), 1e-12)
        assert np.max(np.abs(hook[ch] - compiled[ch])) <= 1e-9 * scale, ch
