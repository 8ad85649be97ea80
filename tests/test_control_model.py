"""The control-oriented model (Eq. 45-51) against the plant it is derived from."""
import numpy as np
import pytest

from controller.law.model import output_terms
from plant_sim.model import galerkin as gk
from controller.config import load_config
from plant_sim.sim.engine import Plant
from plant_sim.model.profile import profile_state


@pytest.fixture(scope="module", params=["up", "down"])
def plant(request):
    """The plant on a hoisting and on a lowering trip (the model's v, vdot and l(t) follow the direction)."""
    cfg = load_config().with_overrides({"disturbance.delta_L": 0.0, "disturbance.kappa": 0.0,
                                        "disturbance.A_w": 0.0, "profile.direction": request.param})
    return Plant.from_config(cfg)


def _state(plant, seed):
    rng = np.random.default_rng(seed)
    n = 2 * plant.N + 1
    X = np.zeros(2 * n)
    X[:n] = rng.normal(0, 0.02, n)
    X[2 * plant.N] = rng.normal(0, 0.5)
    X[n:] = rng.normal(0, 0.05, n)
    return X


def _spring_eta(plant, X):
    """eta of the spring-path tensions T_is + kp_i xm_i, by plain numpy."""
    b = plant.basis
    N = b.N
    y = X[2 * N]
    T1 = plant.rope.T1s + plant.rope.kp[0] * (y - b.phi1 @ X[:N])
    T2 = plant.rope.T2s + plant.rope.kp[1] * (y - b.phi1 @ X[N:2 * N])
    return (T1 - T2) / (T1 + T2), T1, T2


@pytest.mark.parametrize("t,seed", [(5.0, 1), (30.0, 2), (70.0, 3)])
def test_eta_rate_fT_and_gT_match_finite_differences_of_the_plant(plant, t, seed):
    """eta_ddot of the spring path, by central differences of RK4 trajectories of the plant driven by an
    ideal differential force Fd (Fm = b_Delta Fd + b_c Fc), equals fT + gT Fd."""
    b = plant.basis
    X0 = _state(plant, seed)
    s, sd, sdd, l, v, vdot = profile_state(t, plant.prof)
    eta0, T1, T2 = _spring_eta(plant, X0)
    Fc = 800.0
    for Fd in (0.0, 3000.0, -5000.0):
        cmd = np.array([0.5 * Fc + 0.5 * Fd, 0.5 * Fc - 0.5 * Fd])

        def eta_at(offset):
            # integrate with small steps from t to t + offset
            X = X0.copy()
            work = np.zeros((6, max(X.size, 9)))
            nsub = 4
            dt = offset / nsub
            tt = t
            for _ in range(nsub):
                gk.rk4_step(tt, X, dt, plant.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, plant.prof, plant.dp,
                            gk.DAMPER_FORCE, cmd, np.zeros(4), plant.mrdp, work)
                tt += dt
            return _spring_eta(plant, X)[0]

        def differences(h):
            em, ep = eta_at(-h), eta_at(h)
            return (ep - em) / (2 * h), (ep - 2 * eta0 + em) / h ** 2

        # central differences with one Richardson step (error O(h^4)): the short rope at the start of a
        # lowering trip (76 m at t = 5 s, modes up to ~850 rad/s) leaves O(h^2) differences off by 1e-8
        h = 2e-5
        (d1h, d2h), (d1, d2) = differences(h), differences(h / 2)
        eta_dot_fd = (4.0 * d1 - d1h) / 3.0
        eta_ddot_fd = (4.0 * d2 - d2h) / 3.0
        eta, eta_dot, fT, gT = output_terms(X0, T1, T2, l, v, vdot, Fc, plant.pp, b.G, b.H, b.K0, b.R, b.phi1)
        assert eta == pytest.approx(eta0, rel=1e-14)
        assert eta_dot == pytest.approx(eta_dot_fd, rel=1e-5, abs=1e-9)
        assert fT + gT * Fd == pytest.approx(eta_ddot_fd, rel=2e-3, abs=1e-6)


def test_gT_is_negative_and_grows_as_the_rope_shortens(plant):
    b = plant.basis
    X = np.zeros(2 * (2 * plant.N + 1))
    g = [output_terms(X, plant.rope.T1s, plant.rope.T2s, l, 0.0, 0.0, 0.0, plant.pp, b.G, b.H, b.K0, b.R,
                      b.phi1)[3] for l in (900.0, 500.0, 68.0)]
    assert all(x < 0 for x in g)
    assert g[0] > g[1] > g[2]
    # closed form -2 kp N / (rho l (T1s + T2s)) at eta = 0.02 with equal springs
    assert g[0] == pytest.approx(-2e4 * plant.N / (8.6 * 900.0 * 392000.0), rel=1e-12)
