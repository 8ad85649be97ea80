"""The plant model against independent references (docs/method.md §11)."""
import numpy as np
import pytest

from plant_sim.model import galerkin as gk
from plant_sim.sim import validation as V
from controller.config import load_config
from plant_sim.model.disturbances import DisturbanceParams
from plant_sim.sim.engine import Plant, simulate
from plant_sim.sim.strategies import OptimisedPassive, Uncontrolled
from tests.oracles import numpy_rk4
from tests.reference import analytic_modes, fd_rope


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def test_rest_state_reproduces_the_static_tensions_of_eq3_exactly(cfg):
    assert V.static_equilibrium_error(cfg) == 0.0


def test_rest_state_stays_at_rest_without_motion_or_disturbance(cfg):
    plant = Plant.from_config(cfg, disturbance=DisturbanceParams())
    b = plant.basis
    X = plant.initial_state()
    prof = np.array([900.0, 1.0, 1.0, 0.0, 0.0, 0.0, 1.0, 900.0])  # stationary at l = 900 m (HoistingProfile.as_array() layout)
    work = np.zeros((6, max(X.size, 9)))
    for k in range(1000):
        gk.rk4_step(1.0 + k * 2e-4, X, 2e-4, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, prof, plant.dp,
                    gk.DAMPER_NONE, np.zeros(2), np.zeros(4), plant.mrdp, work)
    assert np.all(X == 0.0)


def test_mass_matrix_is_diagonal_and_stiffness_symmetric_at_rest(cfg):
    plant = Plant.from_config(cfg)
    M, C, K, q0, Bm, Bd = gk.model_matrices(plant.basis, plant.rope, 500.0, 0.0, 0.0)
    assert np.allclose(M, np.diag(np.diag(M)))
    assert np.all(np.diag(M) > 0)
    assert np.allclose(K, K.T, rtol=0, atol=1e-9 * np.max(np.abs(K)))
    assert np.all(np.linalg.eigvalsh(0.5 * (K + K.T)) > 0)
    assert np.all(C == 0.0)


def test_galerkin_frequencies_match_the_analytic_spring_mass_ended_rope_within_half_a_percent(cfg):
    res = V.modal_frequency_errors(cfg, N=8, lengths=(900.0, 300.0, 68.0), n_rope_modes=3)
    assert max(res["rope"]) < 5e-3
    assert res["conveyance"] < 5e-3


def test_galerkin_frequencies_converge_toward_the_analytic_ones_as_modes_are_added(cfg):
    errs = [max(V.modal_frequency_errors(cfg, N=N, lengths=(900.0,), n_rope_modes=2)["rope"]) for N in (3, 5, 8)]
    assert errs[0] > errs[1] > errs[2]


def test_galerkin_and_finite_difference_spectra_agree(cfg):
    plant = Plant.from_config(cfg, N=8)
    w_g = V.eigenfrequencies(plant, 300.0)[:5]
    w_fd = fd_rope.fd_natural_frequencies(plant.rope.EA, plant.rope.rho, plant.rope.kp, plant.rope.ms, 300.0,
                                          n_cells=400, n_modes=5)
    assert np.allclose(w_g, w_fd, rtol=5e-3)


def test_energy_is_conserved_at_fixed_length_without_damping_or_excitation(cfg):
    assert V.energy_drift(cfg, l=900.0, duration=10.0) < 1e-6


def test_compiled_engine_matches_the_plain_numpy_oracle_to_1e9(cfg):
    plant = Plant.from_config(cfg)
    for strategy, cp in ((Uncontrolled(), 0.0), (OptimisedPassive(1.0e4), 1.0e4)):
        t, T, X = numpy_rk4.run(plant, 2e-4, 1500, cp=cp)
        res = simulate(plant, strategy, dt=2e-4, t_end=0.3)
        T1d = T[:, 0] - plant.rope.T1s
        assert np.max(np.abs(res["T1"] - plant.rope.T1s - T1d)) <= 1e-9 * np.max(np.abs(T1d))
        assert np.max(np.abs(res.final_state - X)) <= 1e-9 * np.max(np.abs(X))


def test_hoisting_acceleration_loads_the_conveyance_exactly_once(cfg):
    """Heavily damped, the suspension follows quasi-statically: T1 + T2 = ms (g + a_h) while
    accelerating upward and ms (g - a_h) while decelerating; a double-counted inertial load would
    give twice the change, a wrong sign of v/vdot the opposite one."""
    c = cfg.with_overrides({"disturbance.delta_L": 0.0, "disturbance.kappa": 0.0, "disturbance.A_w": 0.0})
    plant = Plant.from_config(c)
    res = simulate(plant, OptimisedPassive(2.0e5), record_every=50)
    ms, g, a = 40000.0, 9.8, 0.65
    S = res["T1"] + res["T2"]
    t = res["t"]
    accel = S[(t > 15.0) & (t < 19.9)]
    decel = S[(t > 80.0) & (t < 83.9)]
    const = S[(t > 55.0) & (t < 63.9)]
    assert np.mean(accel) - ms * g == pytest.approx(ms * a, rel=0.02)
    assert np.mean(decel) - ms * g == pytest.approx(-ms * a, rel=0.02)
    assert np.mean(const) - ms * g == pytest.approx(0.0, abs=0.01 * ms * a)


def test_independent_finite_difference_solver_agrees_on_a_variable_length_segment(cfg):
    r = V.fd_reference_error(cfg, t_end=4.0, n_cells=100)
    assert r["dTd_rms_rel_err"] < 0.02
    assert r["T_sum_rms_rel_err"] < 0.02


def test_uncontrolled_response_is_linear_in_the_disturbance_amplitudes(cfg):
    def run(dL, kappa):
        c = cfg.with_overrides({"disturbance.delta_L": dL, "disturbance.kappa": kappa})
        return simulate(Plant.from_config(c), Uncontrolled(), record_every=25, t_end=30.0)["dTd"]

    base, a, b, ab = run(0.0, 0.0), run(-2e-3, 0.0), run(0.0, -0.5), run(-2e-3, -0.5)
    assert np.max(np.abs(ab - (a + b - base))) <= 1e-9 * np.max(np.abs(ab))


def test_reduced_model_stays_within_ten_percent_of_the_augmented_catenary_reference(cfg):
    dev = V.augmented_model_deviation(cfg)
    assert max(dev.values()) < 0.10


@pytest.mark.slow
def test_halving_dt_changes_the_indices_by_less_than_0_3_percent(cfg):
    r = V.dt_halving(cfg)
    assert r["J_eta_max"] < 3e-3
    assert r["J_dT_rms"] < 3e-3


@pytest.mark.slow
def test_modal_convergence_is_monotone_toward_n8(cfg):
    conv, detail = V.modal_convergence(cfg)
    assert conv["N2"] > conv["N4"] > conv["N6"]
    assert conv["N6"] < 0.05


def _lowering(cfg, **overrides):
    return cfg.with_overrides({"profile.direction": "down", **overrides})


def _deflected_state(plant):
    """A rope/conveyance state well away from rest (the fixed-length energy check's initial state)."""
    N = plant.N
    n = 2 * N + 1
    X = np.zeros(2 * n)
    X[0], X[N + 1], X[2 * N] = 0.05, -0.02, 0.5
    X[n + 1], X[n + 2 * N] = 0.3, -0.2
    return X


@pytest.mark.parametrize("direction", ["up", "down"])
def test_at_constant_speed_a_shortening_rope_gains_and_a_lengthening_rope_loses_energy_through_the_head_sheave(
        cfg, direction):
    """No damping, no excitation, vdot = 0: the only power is the moving-boundary term at the head sheave,
    P_top = -v (EA - rho v^2) u_x(0)^2 / 2 per rope, so the energy change must equal its integral (and rise
    hoisting up, fall lowering). Dropping the term would leave the whole change unexplained."""
    from plant_sim.sim.energy_balance import energy_balance

    plant = Plant.from_config(cfg.with_overrides({"profile.direction": direction}), disturbance=DisturbanceParams())
    r = energy_balance(plant, _deflected_state(plant), t0=30.0, duration=4.0, dt=2e-4)
    assert r["rel_residual"] < 5e-3
    assert r["boundary_share"] > 0.99
    assert (r["dE_J"] > 0.0) == (direction == "up")
    assert abs(r["dE_J"]) > 0.02 * r["E0_J"]


@pytest.mark.parametrize("direction", ["up", "down"])
def test_energy_balance_holds_with_dampers_while_accelerating_in_both_directions(cfg, direction):
    """Viscous dampers (dissipation Fm xm_dot) and the hoisting-acceleration load (work of -rho vdot and
    -ms vdot) on a moving rope: E - E0 = int P dt to 1e-3 of the energy change."""
    from plant_sim.sim.energy_balance import energy_balance

    plant = Plant.from_config(cfg.with_overrides({"profile.direction": direction}), disturbance=DisturbanceParams())
    r = energy_balance(plant, _deflected_state(plant), t0=8.0, duration=4.0, dt=2e-4, cp=1.0e4)
    assert r["rel_residual"] < 1e-3


def test_independent_finite_difference_solver_agrees_on_a_lowering_segment_at_full_speed(cfg):
    """The lowering trip across the end of the acceleration stage (t = 19 .. 21.5 s, rope 185 m -> 216 m
    at 12 - 13 m/s, vdot jumping from +a_h to 0, a fresh guide-contact transient): both solvers from the
    same state. The head-sheave channels are off: from mid-trip their chi = 0 state is far from
    equilibrium (see validation.fd_reference_error)."""
    c = _lowering(cfg, **{"disturbance.delta_L": 0.0, "disturbance.A_w": 0.0})
    r = V.fd_reference_error(c, t0=19.0, t_end=21.5, n_cells=40)
    assert r["direction"] == "down"
    assert r["dTd_rms_rel_err"] < 0.01 and r["dTd_peak_rel_err"] < 0.01
    assert r["T_sum_rms_rel_err"] < 0.01


@pytest.mark.slow
def test_halving_dt_changes_the_indices_of_a_lowering_trip_by_less_than_0_3_percent(cfg):
    r = V.dt_halving(_lowering(cfg))
    assert r["J_eta_max"] < 3e-3
    assert r["J_dT_rms"] < 3e-3


def test_a_lowering_trip_reverses_the_creep_and_the_guide_transients_and_keeps_the_run_out_phase(cfg):
    """Disturbances of a lowering trip: the drum position is w = lift - s, so the creep d_i = +/- dL/2 (w - w0)
    changes sign, the run-out follows the drum angle sin(k w) - sin(k w0), the guide transients follow the
    upward acceleration (opposite jumps)."""
    from plant_sim.model.disturbances import disturbance_state
    from plant_sim.model.profile import profile_state

    up = Plant.from_config(cfg)
    down = Plant.from_config(_lowering(cfg))
    lift, k = 832.0, 2 * np.pi / cfg["disturbance"]["lambda_w"]
    for t in (3.0, 30.0, 70.0):
        du, dd = np.zeros(9), np.zeros(9)
        s, sd, sdd, *_ = profile_state(t, up.prof)
        disturbance_state(t, s, sd, sdd, up.prof, up.dp, du)
        disturbance_state(t, s, sd, sdd, down.prof, down.dp, dd)
        dL, Aw = cfg["disturbance"]["delta_L"], cfg["disturbance"]["A_w"]
        assert dd[0] == pytest.approx(-0.5 * dL * s + 0.5 * Aw * (np.sin(k * (lift - s)) - np.sin(k * lift)), abs=1e-12)
        assert du[0] == pytest.approx(0.5 * dL * s + 0.5 * Aw * np.sin(k * s), abs=1e-12)
        assert dd[6] == pytest.approx(-du[6], abs=1e-9)


@pytest.mark.slow
def test_reduced_model_stays_within_ten_percent_of_the_augmented_catenary_reference_on_a_lowering_trip(cfg):
    dev = V.augmented_model_deviation(_lowering(cfg))
    assert max(dev.values()) < 0.10
