"""The Kalman observer: against filterpy, in open loop on recorded data, and in the closed loop."""
import numpy as np
import pytest

from controller.study.closed_loop import simulate_output_feedback
from controller.law.observer import KalmanObserver
from controller.study.mrd_strategies import make_strategy, run
from controller.config import load_config
from plant_sim.sim.engine import Plant
from plant_sim.model.profile import profile_state
from tests.oracles.filterpy_observer import FilterpyObserver


@pytest.fixture(scope="module")
def plant():
    return Plant.from_config(load_config())


@pytest.fixture(scope="module")
def recorded(plant):
    cfg = plant.cfg
    return run(plant, make_strategy("BLF-MRD", cfg, formulation="feedthrough"), record_every=10, t_end=12.0)


def _feed(obs, plant, r, k, rng, sT, sx):
    _, _, _, l, v, vdot = profile_state(r["t"][k], plant.prof)
    return obs.step(r["T1"][k] + rng.normal(0, sT), r["T2"][k] + rng.normal(0, sT), r["xm1"][k] + rng.normal(0, sx),
                    r["xm2"][k] + rng.normal(0, sx), l, v, vdot)


def test_compiled_observer_matches_filterpy_with_the_same_discretisation(plant, recorded):
    a = KalmanObserver(plant, 2e-3, 2500.0, 1e-3)
    b = FilterpyObserver(plant, 2e-3, 2500.0, 1e-3, exact=False)
    ra, rb = np.random.default_rng(3), np.random.default_rng(3)
    for k in range(1500):
        _feed(a, plant, recorded, k, ra, 2500.0, 1e-3)
        _feed(b, plant, recorded, k, rb, 2500.0, 1e-3)
    assert np.max(np.abs(a.x - b.kf.x)) <= 1e-9 * np.max(np.abs(a.x))
    assert np.max(np.abs(a.P - b.kf.P)) <= 1e-9 * np.max(np.abs(a.P))


def test_rk4_transition_is_close_to_the_exact_discretisation(plant, recorded):
    a = FilterpyObserver(plant, 2e-3, 2500.0, 1e-3, exact=False)
    b = FilterpyObserver(plant, 2e-3, 2500.0, 1e-3, exact=True)
    ra, rb = np.random.default_rng(4), np.random.default_rng(4)
    for k in range(600):
        _feed(a, plant, recorded, k, ra, 2500.0, 1e-3)
        _feed(b, plant, recorded, k, rb, 2500.0, 1e-3)
    n = plant.n_state
    assert np.max(np.abs(a.kf.x[:n] - b.kf.x[:n])) < 1e-2 * np.max(np.abs(b.kf.x[:n])) + 1e-6


def test_observer_reconstructs_stroke_rates_and_is_statistically_consistent(plant, recorded):
    obs = KalmanObserver(plant, 2e-3, 2500.0, 1e-3)
    rng = np.random.default_rng(5)
    N, n = plant.N, 2 * plant.N + 1
    err, nis = [], []
    for k in range(recorded["t"].size):
        nis.append(_feed(obs, plant, recorded, k, rng, 2500.0, 1e-3))
        X = obs.x
        err.append(X[n + 2 * N] - plant.basis.phi1 @ X[n:n + N] - recorded["xm1_dot"][k])
    err = np.array(err[500:])
    assert np.sqrt(np.mean(err ** 2)) < 0.05  # m/s, against ~0.2 m/s signal and 1 mm position noise
    assert 1.0 < np.mean(nis[500:]) < 8.0    # NIS of 4 measurements: chi^2(4) mean 4


def test_noise_free_output_feedback_reproduces_the_full_state_loop(plant):
    cfg = plant.cfg
    s = make_strategy("BLF-MRD", cfg, formulation="feedthrough", control_rate_hz=500.0)
    full = run(plant, s, record_every=10, t_end=20.0).indices
    of = simulate_output_feedback(plant, s, t_end=20.0, delay_in_s=0.0, delay_out_s=0.0, load_cell_noise_fs=1e-7,
                                  disp_noise_m=1e-7, current_noise_A=1e-7)
    assert of.indices["J_eta_max"] == pytest.approx(full["J_eta_max"], rel=1e-2)
    assert of.indices["estimation"]["xm_dot_rms_m_s"] < 5e-3


def test_observer_stays_bounded_in_the_noisy_delayed_closed_loop_over_the_whole_cycle(plant):
    s = make_strategy("BLF-MRD", plant.cfg, formulation="feedthrough")
    of = simulate_output_feedback(plant, s, seed=7)
    est = of.indices["estimation"]
    assert np.all(np.isfinite(of.data["est_err"]))
    assert est["chi_rms"] < 0.01 and est["nis_mean"] < 10.0
    assert np.all(of["I1"] <= 1.6) and np.all(of["I1"] >= 0.0)


@pytest.fixture(scope="module")
def lowering():
    return Plant.from_config(load_config().with_overrides({"profile.direction": "down"}))


def _stroke_rate_errors(plant):
    """Observer stroke-rate error of rope 1 [m/s] along a whole BLF-MRD-FT trip, and the sample times."""
    rec = run(plant, make_strategy("BLF-MRD", plant.cfg, formulation="feedthrough"), record_every=10)
    obs = KalmanObserver(plant, 2e-3, 2500.0, 1e-3)
    rng = np.random.default_rng(5)
    N, n = plant.N, 2 * plant.N + 1
    err = np.empty(rec["t"].size)
    for k in range(rec["t"].size):
        _feed(obs, plant, rec, k, rng, 2500.0, 1e-3)
        err[k] = obs.x[n + 2 * N] - plant.basis.phi1 @ obs.x[n:n + N] - rec["xm1_dot"][k]
    return rec["t"], err


@pytest.mark.slow
def test_observer_errors_of_a_lowering_trip_mirror_those_of_a_hoisting_trip_at_the_same_rope_lengths(plant, lowering):
    """The observer's model takes l, v > 0, vdot of the lowering trip: its stroke-rate error follows the rope
    length, not the direction. Long rope (lowering 72-84 s, ~850-900 m): as accurate as the first seconds
    of hoisting up; short rope (lowering 1-12 s, 68-115 m) as (in)accurate as the end of hoisting up."""
    tu, eu = _stroke_rate_errors(plant)
    td, ed = _stroke_rate_errors(lowering)

    def rms(t, e, a, b):
        return float(np.sqrt(np.mean(e[(t >= a) & (t < b)] ** 2)))

    assert rms(td, ed, 72.0, 84.0) < 0.05
    short_down, short_up = rms(td, ed, 1.0, 12.0), rms(tu, eu, 72.0, 83.0)
    assert short_down == pytest.approx(short_up, rel=0.15)


def test_observer_stays_bounded_in_the_noisy_delayed_closed_loop_of_a_whole_lowering_trip(lowering):
    test_observer_stays_bounded_in_the_noisy_delayed_closed_loop_over_the_whole_cycle(lowering)
