"""The compiled checks, interlock and filters against the Python implementations they replaced
(tests/oracles/python_*.py), call by call on seeded random and adversarial sequences: the same return value
and the same state (every attribute, NaN equal to NaN, bit for bit) after every call."""
import math
import random
from types import SimpleNamespace

import numpy as np
import pytest

from controller.config import load_config
from controller.law.driver_lag import DriverLagBank
from controller.safety.encoder import EncoderCheck
from controller.safety.eta_filter import EtaFilter, derive
from controller.safety.health import HealthMonitor
from controller.safety.interlock import REASONS, Interlock
from controller.safety.transient import TransientWatch
from controller.service.rest_load import RestLoad
from io_adapters.states import HoistingPhase
from tests.oracles.python_driver_lag import PythonDriverLagBank
from tests.oracles.python_health import PythonEncoderCheck, PythonHealthMonitor
from tests.oracles.python_interlock import PythonInterlock
from tests.oracles.python_safety_misc import PythonEtaFilter, PythonRestLoad, PythonTransientWatch

PHASES = [int(p) for p in HoistingPhase]


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def same(a, b) -> bool:
    """Equal bit for bit (NaN equal to NaN; enums by value; numpy arrays element by element)."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and bool(np.all((a == b) | (np.isnan(a) & np.isnan(b)) if a.dtype.kind == "f" else a == b))
    if isinstance(a, float) or isinstance(b, float):
        return (math.isnan(a) and math.isnan(b)) or (a == b and math.copysign(1.0, a) == math.copysign(1.0, b))
    return a == b


def assert_same_state(new, old, names, where):
    for n in names:
        a, b = getattr(new, n), getattr(old, n)
        assert same(a, b), f"{where}: {n} = {a!r}, the Python implementation {b!r}"


IL_STATE = ("state", "reason", "_advised", "transitions", "eta_pred", "cause_active", "gate_now", "slack_now", "tight_now",
            "load_scale", "lag_s", "_h_trip", "_h_warn", "warn_horizon_s", "_below_since", "_pred_since", "_implaus_since")


def _eta_near(rng, il):
    r = rng.random()
    if r < 0.03:
        return math.nan
    if r < 0.5:   # at the limits: eta_max, the WARN margin, its hysteresis
        edge = rng.choice([il.eta_max, il.eta_max - il.warn_margin, il.eta_max - il.warn_margin - il.hysteresis])
        return rng.choice([-1.0, 1.0]) * (edge + rng.choice([-1.0, 0.0, 1.0]) * rng.random() * 2e-3)
    return rng.uniform(-0.12, 0.12)


@pytest.mark.parametrize("seed", range(4))
def test_the_compiled_interlock_gives_the_python_state_machines_state_reason_and_timers_call_by_call(cfg, seed):
    rng = random.Random(seed)
    lag = derive(cfg, 1.0 / cfg["service"]["control_rate_hz"]).tau
    new, old = Interlock.from_config(cfg, lag_s=lag), PythonInterlock.from_config(cfg, lag_s=lag)
    codes = [int(r[0]) for r in REASONS]
    rated = new.rated_load
    t = 0.0
    for i in range(6000):
        t += rng.choice([0.002, 0.002, 0.002, 0.004, 0.0])
        op = rng.random()
        if op < 0.85:
            W = rated * rng.choice([1.0, 0.5, 0.25, 0.3])
            total = rng.choice([W, W * rng.uniform(0.8, 1.2), new.gate_now * rng.uniform(0.98, 1.02), math.nan, 0.0])
            T1 = rng.choice([0.5 * total, new.slack_now * rng.uniform(0.9, 1.1), new.tight_now * rng.uniform(0.9, 1.1),
                             math.nan])
            T2 = total - T1 if rng.random() < 0.8 else rng.uniform(0.0, rated)
            args = (t, _eta_near(rng, new), total, rng.choice([0] * 12 + codes), rng.choice([0.0, rng.uniform(-0.5, 0.5),
                                                                                            math.nan]),
                    T1, T2, rng.choice([0.0, W, W * 1.3, -1.0]), rng.choice([0] * 15 + [21, 10]),
                    rng.choice([math.nan, math.nan, rng.uniform(0.0, 0.12)]))
            a, b = new.evaluate(*args), old.evaluate(*args)
            assert a == b and type(a) is type(b), (i, args)
        elif op < 0.9:
            r = rng.choice([0, 0, 27, 1, 26])
            new.advise(r)
            old.advise(r)
        elif op < 0.94:
            assert new.reset() == old.reset(), i
        elif op < 0.96:
            r = rng.choice([5, 23, 18])
            new.latch_fault(r)
            old.latch_fault(r)
        elif op < 0.98:
            w = rng.choice([rated * rng.uniform(0.2, 1.1), -1.0, math.inf, math.nan, 0.0])
            new.follow_load(w)
            old.follow_load(w)
        else:
            x = rng.uniform(0.0, 0.2)
            new.set_lag(x)
            old.set_lag(x)
        assert_same_state(new, old, IL_STATE, f"call {i}")
    assert new.params() == old.params()


def _measurement(rng, prev, hist):
    """A period's values: mostly plausible and noisy, sometimes stuck, replayed, out of range or NaN."""
    r = rng.random()
    if r < 0.1 and prev is not None:
        T1, T2 = prev.T1, prev.T2                   # stuck
    elif r < 0.2 and len(hist) > 40:
        T1, T2 = hist[-rng.randint(20, 40)]          # replayed from its own history
    else:
        T1, T2 = 2.0e5 + rng.gauss(0.0, 500.0), 1.9e5 + rng.gauss(0.0, 500.0)
        T1, T2 = round(T1, 1), round(T2, 1)
    if rng.random() < 0.02:
        T1 = rng.choice([math.nan, -1.0, 1.0e9])
    I1, I2 = rng.uniform(-0.1, 1.7), rng.uniform(0.0, 1.6)
    if prev is not None and rng.random() < 0.3:
        I1 = prev.I1
    m = SimpleNamespace(T1=T1, T2=T2, xm1=rng.gauss(0.0, 1e-3), xm2=rng.gauss(0.0, 1e-3), I1=I1, I2=I2,
                        s=rng.choice([rng.uniform(-1.0, 900.0), 10.0, math.nan]), sdot=rng.choice([rng.gauss(0.0, 8.0), 0.0]),
                        phase=rng.choice(PHASES), fresh=rng.choice([0b111111, 0b111111, 0b001111, rng.randrange(64)]))
    return m


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_input_checks_give_the_python_checks_verdicts_and_state_call_by_call(cfg, seed):
    rng = random.Random(100 + seed)
    period = 1.0 / cfg["service"]["control_rate_hz"]
    new, old = HealthMonitor(cfg, period), PythonHealthMonitor(cfg, period)
    overruns = 0
    prev, hist = None, []
    names = ("nis_f", "_overruns_seen", "config_ok")
    for i in range(5000):
        op = rng.random()
        if op < 0.8:
            m = _measurement(rng, prev, hist)
            prev = m
            hist.append((m.T1, m.T2))
            overruns += rng.choice([0] * 20 + [1, 5, 30])
            k = rng.choice([1] * 10 + [2, 12])
            a, b = new.check_inputs(m, overruns, k), old.check_inputs(m, overruns, k)
            assert a == b, (i, m)
        elif op < 0.9:
            ip = (rng.choice([rng.uniform(0.0, 1.6), math.nan]), rng.uniform(0.0, 1.6))
            new.set_prediction(*ip)
            old.set_prediction(*ip)
        elif op < 0.98:
            nis, imp = rng.choice([rng.expovariate(0.2), math.nan, 1e3]), rng.random() < 0.2
            assert new.check_model(nis, imp) == old.check_model(nis, imp), i
        elif op < 0.99:
            new.reset()
            old.reset()
        else:
            new.config_ok = old.config_ok = rng.random() < 0.7
        assert_same_state(new, old, names, f"call {i}")
        assert same(new._F[8:12], np.array(old._last)) and list(new._I[9:13]) == old._same, i
        assert list(new._I[13:15]) == old._track and new.overruns.total == old.overruns.total, i
        assert_same_state(new.encoder, old.encoder, ("s_int", "sdot_prev", "phase_prev", "_n_speed", "_n_pos", "residual"),
                          f"call {i} encoder")
        assert (new.replay.detections, new.replay.lag) == (old.replay.detections, old.replay.lag), i


def test_the_compiled_encoder_check_gives_the_python_checks_verdicts(cfg):
    rng = random.Random(7)
    args = dict(v_max=10.0, a_h=0.65, lift=800.0, speed_tol=0.5, position_tol=0.5, min_s=0.01, period_s=0.002)
    new, old = EncoderCheck(**args), PythonEncoderCheck(**args)
    s = 0.0
    for i in range(5000):
        if rng.random() < 0.02:
            new.restart()
            old.restart()
        sdot = rng.choice([rng.uniform(-11.0, 11.0), 0.0, 20.0, -20.0])
        s = rng.choice([s + sdot * 0.002, s + 1.0, -1.0, 2500.0, s])
        ph = rng.choice(PHASES)
        dt = rng.choice([0.002, 0.004])
        assert new.check(s, sdot, ph, dt) == old.check(s, sdot, ph, dt), i
        assert_same_state(new, old, ("s_int", "sdot_prev", "phase_prev", "_n_speed", "_n_pos", "residual"), f"call {i}")


@pytest.mark.parametrize("seed", range(3))
def test_the_compiled_eta_filter_and_load_at_rest_give_the_python_values_bit_for_bit(cfg, seed):
    rng = random.Random(200 + seed)
    period = 1.0 / cfg["service"]["control_rate_hz"]
    d = derive(cfg, period)
    il = cfg["interlock"]
    new, old = (cls.from_design(d, il["eta_reserve"], il["eta_noise_k"], period) for cls in (EtaFilter, PythonEtaFilter))
    rn, ro = RestLoad(cfg, period), PythonRestLoad(cfg, period)
    for i in range(20000):
        op = rng.random()
        if op < 0.7:
            x = rng.choice([rng.gauss(0.0, 0.05), math.nan]) if rng.random() < 0.05 else rng.gauss(0.0, 0.05)
            assert same(new.update(x), old.update(x)), i
        elif op < 0.75:
            new.restart()
            old.restart()
        elif op < 0.9:
            # the smallest load of the coming trip: every magnitude, and the degenerate ones
            D = rng.choice([rng.uniform(1e3, 6e5), 10 ** rng.uniform(-3, 9), 0.0, -5.0, math.nan])
            assert same(new.follow_load(D), old.follow_load(D)), (i, D)
        elif op < 0.97:
            w = rng.uniform(1e5, 6e5)
            assert same(rn.at_rest(w), ro.at_rest(w)), i
        elif op < 0.99:
            decl, kg = rng.random() < 0.5, rng.uniform(-2e3, 5e4)
            assert rn.depart(decl, kg) == ro.depart(decl, kg), i
        else:
            rn.restart_average()
            ro.restart_average()
        assert_same_state(new, old, ("alpha", "value", "_init"), f"call {i}")
        assert_same_state(rn, ro, ("w_rest", "payload_measured_kg", "payload_declared_kg", "fault", "departures", "_init"),
                          f"call {i}")


def test_the_compiled_transient_watch_gives_the_python_predictions_through_trips(cfg):
    rng = random.Random(9)
    new, old = TransientWatch(0.35), PythonTransientWatch(0.35)
    I, A, C, D, S = (int(p) for p in (HoistingPhase.IDLE, HoistingPhase.ACCELERATION, HoistingPhase.CONSTANT,
                                      HoistingPhase.DECELERATION, HoistingPhase.STOPPED))
    t, s = 0.0, 0.0
    for trip in range(40):
        plan = [I] * rng.randint(1, 50) + [A] * rng.randint(1, 300) + [C] * rng.randint(1, 600) + [D] * rng.randint(1, 300)
        plan += [S] * rng.randint(1, 20)
        for ph in plan:
            if rng.random() < 0.01:
                ph = rng.choice(PHASES)   # a phase out of order
            if rng.random() < 0.005:
                new.restart()
                old.restart()
            t += 0.002
            v = rng.choice([rng.uniform(0.0, 10.0), 0.0])
            s += v * 0.002
            eta = rng.gauss(0.02, 0.03)
            args = (t, ph, eta, s, v, rng.choice([0.65, 0.0]), 800.0, rng.uniform(0.2, 0.6))
            assert same(new.update(*args), old.update(*args)), (trip, args)
            assert_same_state(new, old, ("rise", "fall", "tau", "_t_jump", "_eta0", "_eta_last", "_measuring", "_onset",
                                         "_phase"), f"trip {trip}")


def test_the_packed_driver_lag_bank_follows_the_python_bank_bit_for_bit(cfg):
    from controller.safety.arena import pack

    rng = random.Random(11)
    drv = np.array([0.02, 0.02, 20.0, 20.0, 1.6])
    new, old = DriverLagBank(drv.copy(), 0.002, 4.0), PythonDriverLagBank(drv.copy(), 0.002, 4.0)
    pack((new,))
    I1 = I2 = 0.0
    for i in range(8000):
        u1, u2 = rng.uniform(0.0, 1.6), rng.uniform(0.0, 1.6)
        if i % 5 == 0:   # a status frame every 5th period: a slow driver's current
            I1 += (u1 - I1) * 0.03 + rng.gauss(0.0, 0.005)
            I2 += (u2 - I2) * 0.1
        op = rng.random()
        if op < 0.97:
            new.update(u1, u2, I1, I2)
            old.update(u1, u2, I1, I2)
        elif op < 0.99:
            new.restart(I1, I2)
            old.restart(I1, I2)
        else:
            new.reset_model()
            old.reset_model()
        if i % 97 == 0:
            for n in ("hist", "uhist", "err", "cur", "pos", "drv", "_last"):
                assert same(getattr(new, n), getattr(old, n)), (i, n)
    assert new.estimate() == old.estimate()
