"""The fused compiled control step against the straightforward reference step (filterpy + numpy, the
same RK4 discretisation written as dense numpy products) over a whole hoisting cycle of inputs."""
import numpy as np
import pytest

from controller.law.bundles import GalerkinModel, KalmanArrays
from controller.law.kalman import kalman_step, observer_scratch, transition
from controller.law.observer import KalmanObserver
from controller.law.observer_model import model_matrices
from controller.law.params import law_params
from controller.law.pipeline import K_AFLAGS, K_LFLAGS, control_period
from controller.law.step import N_STEP_OUT, S_NIS, StepWorkspace
from controller.study.mrd_strategies import make_strategy, run
from controller.config import load_config
from plant_sim.sim.engine import Plant
from plant_sim.model.profile import profile_state
from tests.oracles.filterpy_observer import discretize_reference
from tests.oracles.reference_step import ReferenceStep


@pytest.fixture(scope="module")
def setup():
    cfg = load_config()
    plant = Plant.from_config(cfg)
    strat = make_strategy("BLF-MRD-FT", cfg)
    return cfg, plant, strat


@pytest.fixture(scope="module")
def cycle(setup):
    cfg, plant, strat = setup
    return run(plant, strat, record_every=10)  # the whole cycle at the 2 ms control period


def _inputs(plant, r, k, rng):
    _, _, _, l, v, vdot = profile_state(r["t"][k], plant.prof)
    return (r["T1"][k] + rng.normal(0, 2500.0), r["T2"][k] + rng.normal(0, 2500.0), r["xm1"][k] + rng.normal(0, 1e-3),
            r["xm2"][k] + rng.normal(0, 1e-3), r["I1"][k], r["I2"][k], l, v, vdot)


def test_structured_discretisation_equals_the_dense_numpy_products_over_the_rope_length_range(setup):
    cfg, plant, _ = setup
    b = plant.basis
    no = 2 * (2 * b.N + 1) + 6
    gm = GalerkinModel(plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1)
    kf = KalmanArrays(np.zeros(no), np.eye(no), np.zeros(4), np.ones(1), np.zeros((no, no)), np.zeros((no, 1)),
                      np.zeros((no, no)), np.zeros((no, 1)), np.zeros((4, no)), np.eye(no), np.eye(4),
                      np.zeros((no, no)), np.zeros((no, no)), observer_scratch(no))
    for l, v, vdot in [(50.0, 0.0, 0.0), (120.0, 13.0, 0.75), (600.0, 13.0, 0.0), (1000.0, -2.0, -0.75)]:
        for nsub in (1, 2, 3):
            model_matrices(l, v, vdot, gm, kf.A, kf.Bu)
            transition(kf, 2e-3, nsub)
            Pr, Gr = discretize_reference(kf.A, kf.Bu, 2e-3, nsub)
            np.testing.assert_allclose(kf.Phi, Pr, rtol=0, atol=1e-13 * np.abs(Pr).max())
            np.testing.assert_allclose(kf.Gam, Gr, rtol=0, atol=1e-13 * np.abs(Gr).max())
            # the random-walk rows stay exact identity rows (what the fast products rely on)
            np.testing.assert_array_equal(kf.Phi[-6:], np.eye(no)[-6:])


def test_kalman_step_matches_the_textbook_equations_for_a_dense_transition():
    # a dense Phi (no identity rows) exercises the general path of the structured products
    rng = np.random.default_rng(2)
    no, nz = 12, 4
    Phi = np.eye(no) + 0.05 * rng.normal(size=(no, no))
    Gam = rng.normal(size=(no, 1))
    Hm = rng.normal(size=(nz, no))
    Q = np.diag(rng.uniform(0.1, 1.0, no))
    Rm = np.diag(rng.uniform(0.1, 1.0, nz))
    L = rng.normal(size=(no, no))
    P = L @ L.T + np.eye(no)
    x = rng.normal(size=no)
    z = rng.normal(size=nz)
    u = np.ones(1)
    xp = Phi @ x + Gam @ u
    Pp = Phi @ P @ Phi.T + Q
    S = Hm @ Pp @ Hm.T + Rm
    K = Pp @ Hm.T @ np.linalg.inv(S)
    y = z - Hm @ xp
    x_ref = xp + K @ y
    P_ref = Pp - K @ Hm @ Pp
    P_ref = 0.5 * (P_ref + P_ref.T)
    nis_ref = y @ np.linalg.solve(S, y)
    Pm, xm = P.copy(), x.copy()
    kf = KalmanArrays(xm, Pm, z, u, np.zeros((no, no)), np.zeros((no, 1)), Phi, Gam, Hm, Q, Rm, np.zeros((no, no)),
                      np.zeros((no, no)), observer_scratch(no))
    nis = kalman_step(kf)
    np.testing.assert_allclose(xm, x_ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(Pm, P_ref, rtol=1e-12, atol=1e-12)
    assert nis == pytest.approx(nis_ref, rel=1e-12)
    np.testing.assert_array_equal(Pm, Pm.T)


@pytest.mark.slow
def test_fused_step_matches_the_reference_step_over_a_full_hoisting_cycle(setup, cycle):
    cfg, plant, strat = setup
    fast = StepWorkspace(plant, strat.law_params, cfg)
    ref = ReferenceStep(plant, strat.law_params, cfg, exact=False, pipeline=control_period)
    rng = np.random.default_rng(11)
    n = cycle["t"].size
    # every 4th control period of the whole cycle (50 m -> bottom -> 50 m): the observer sees 8 ms
    # between samples with a 2 ms model, i.e. larger innovations than in service, which only makes the
    # numerical comparison harder
    ks = range(0, n, 4)
    err = np.zeros(N_STEP_OUT)
    scale = np.zeros(N_STEP_OUT)
    ex = ep = 0.0
    for k in ks:
        m = _inputs(plant, cycle, k, rng)
        a = fast.step(*m)
        b = ref.step(*m)
        assert a[K_LFLAGS] == b[K_LFLAGS] and a[K_AFLAGS] == b[K_AFLAGS], f"flags differ at step {k}"
        err = np.maximum(err, np.abs(a - b))
        scale = np.maximum(scale, np.abs(b))
        ex = max(ex, np.max(np.abs(fast.xo - ref.x)) / np.max(np.abs(ref.x)))
        ep = max(ep, np.max(np.abs(fast.Po - ref.P)) / np.max(np.abs(ref.P)))
    # filterpy updates P in Joseph form, the fast step in the standard form: they agree to ~1e-12
    # relative in P and ~1e-9 in x over the cycle; the outputs (forces, currents through the bounded
    # inverse) to <= 1e-6 of their range
    assert ex < 1e-8 and ep < 1e-10
    assert np.all(err <= 1e-6 * np.maximum(scale, 1e-9)), dict(zip(range(N_STEP_OUT), err / np.maximum(scale, 1e-9)))


def test_kalman_observer_and_fused_step_carry_the_same_estimate(setup, cycle):
    cfg, plant, strat = setup
    s, o = cfg["sensors"], cfg["observer"]
    ws = StepWorkspace(plant, strat.law_params, cfg)
    ko = KalmanObserver(plant, ws.control_period_s, s["load_cell_noise_fs"] * s["load_cell_fs"], s["disp_noise"], o["q_acc"],
                        o["q_d"], o["q_db"], int(o["nsub"]), o["q_F"])
    rng = np.random.default_rng(5)
    for k in range(500):
        m = _inputs(plant, cycle, k, rng)
        ws.step(*m)
        ko.step(m[0], m[1], m[2], m[3], m[6], m[7], m[8])
    np.testing.assert_array_equal(ws.xo, ko.x)
    np.testing.assert_array_equal(ws.Po, ko.P)


_ALLOC_PROBE = r"""
import json, numba
from numba.core.runtime import rtsys
from controller.config import load_config
from plant_sim.sim.engine import Plant
from controller.law.params import law_params
from controller.law.step import StepWorkspace, fused_step_arena

@numba.njit
def many(R, arena, lay, nsub):
    for _ in range(R):
        fused_step_arena(arena, lay, nsub, 1.2e6, 1.19e6, 0.01, 0.012, 1.0, 0.8, 500.0, 10.0, 0.2)

cfg = load_config()
plant = Plant.from_config(cfg)
ws = StepWorkspace(plant, law_params("BLF-MRD-FT", cfg), cfg)
many(1, ws.arena, ws.lay, ws.nsub)
ws.step(1.2e6, 1.19e6, 0.01, 0.012, 1.0, 0.8, 500.0, 10.0, 0.2)
a0 = rtsys.get_allocation_stats().alloc
many(1, ws.arena, ws.lay, ws.nsub)
a = rtsys.get_allocation_stats().alloc
many(201, ws.arena, ws.lay, ws.nsub)
b = rtsys.get_allocation_stats().alloc
for _ in range(200):
    ws.step(1.2e6, 1.19e6, 0.01, 0.012, 1.0, 0.8, 500.0, 10.0, 0.2)
c = rtsys.get_allocation_stats().alloc
# the entry call of `many` unboxes its two arrays either way: 200 extra compiled steps must add nothing
print(json.dumps({"compiled": (b - a) - (a - a0), "python": c - b}))
"""


def test_the_compiled_step_allocates_nothing_and_the_python_entry_only_its_two_array_handles():
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    env = dict(os.environ, NUMBA_NRT_STATS="1", PYTHONPATH=str(root))
    r = subprocess.run([sys.executable, "-c", _ALLOC_PROBE], capture_output=True, text=True, env=env, timeout=600,
                       cwd=root)
    assert r.returncode == 0, r.stderr
    counts = json.loads(r.stdout.strip().splitlines()[-1])
    assert counts["compiled"] == 0
    # unboxing an ndarray argument creates one runtime handle: the arena and the layout, per step
    assert counts["python"] <= 2 * 200


def test_building_the_step_limits_the_process_blas_to_one_thread(setup):
    cfg, plant, strat = setup
    ws = StepWorkspace(plant, strat.law_params, cfg)
    # scipy's OpenBLAS (the one numba's np.dot calls) must be among the libraries limited
    assert any("scipy" in p for p in ws.blas_threads), ws.blas_threads
    assert all(n == 1 for n in ws.blas_threads.values()), ws.blas_threads


def test_a_step_over_two_periods_after_a_skip_matches_the_reference_observer_at_half_the_rate(setup, cycle):
    cfg, plant, strat = setup
    nsub = int(cfg["observer"]["nsub"])
    fast = StepWorkspace(plant, strat.law_params, cfg)
    period0, qk0 = fast.period.copy(), fast.Qk.copy()
    # the independent reference: filterpy at 250 Hz with twice the RK4 sub-steps (the same sub-step length)
    cfg2 = cfg.with_overrides({"service.control_rate_hz": 250.0, "observer.nsub": 2 * nsub})
    ref = ReferenceStep(plant, strat.law_params, cfg2, exact=False, pipeline=control_period)
    rng = np.random.default_rng(5)
    fast.set_interval(2)
    assert fast.period[0] == pytest.approx(2 * period0[0]) and fast.period[1] == period0[1]
    ex = ep = en = 0.0
    for j in range(0, 400):
        m = _inputs(plant, cycle, j, rng)
        a = fast.step(*m)
        b = ref.step(*m)
        ex = max(ex, np.max(np.abs(fast.xo - ref.x)) / np.max(np.abs(ref.x)))
        ep = max(ep, np.max(np.abs(fast.Po - ref.P)) / np.max(np.abs(ref.P)))
        en = max(en, abs(a[S_NIS] - b[S_NIS]) / max(abs(b[S_NIS]), 1e-9))
    assert ex < 1e-8 and ep < 1e-10 and en < 1e-6
    fast.set_interval(1)
    # back to one period: the interval, the sub-steps and the process noise are the originals
    np.testing.assert_array_equal(fast.period, period0)
    np.testing.assert_array_equal(fast.Qk, qk0)
    assert fast._nsub_k == nsub


def test_the_study_strategies_carry_exactly_the_law_parameters_the_service_builds(setup):
    cfg = setup[0]
    for name in ("BLF-MRD-FT", "BLF-MRD", "SMC-MRD"):
        np.testing.assert_array_equal(make_strategy(name, cfg).params(), law_params(name, cfg).vector)
    ft = law_params("BLF-MRD-FT", cfg)
    assert (ft.formulation, ft.gain_set) == ("feedthrough", "none")
    np.testing.assert_array_equal(ft.vector, make_strategy("BLF-MRD", cfg, formulation="feedthrough").params())


@pytest.mark.parametrize("name", ["UC", "OPD"])
def test_the_law_parameters_refuse_a_passive_strategy_naming_the_mrd_ones(setup, name):
    with pytest.raises(ValueError, match=f"strategy '{name}'.*BLF-MRD-FT, BLF-MRD, SMC-MRD"):
        law_params(name, setup[0])
