"""The service's compiled update phase against the former Python update (tests/oracles/python_service.py):
two services on the same seeded trips, with faults, gaps, skipped periods, acknowledgements, open-loop
currents and event-log losses thrown in, give the same commands, interlock state and reason, filtered eta,
estimator row, lag model, advisory and event records after every period, bit for bit."""
import math
import random
from types import SimpleNamespace

import numpy as np
import pytest

from controller.config import load_config
from controller.service.hoist import HoistService
from controller.service.ports import (PHASE_ACCEL, PHASE_CONST, PHASE_DECEL, PHASE_IDLE, PHASE_STOPPED, Measurement,
                                      ServiceIO)
from io_adapters.can.status import STATUS
from tests.oracles.python_service import PythonHoistService
from tests.test_update_kernel_oracles import same


class NullIO(ServiceIO):
    """The inputs are written into the service's measurement by the test; the outputs are dropped."""

    def read(self, now_s, m):
        pass

    def write_setpoints(self, I1, I2, enable):
        pass

    def write_status(self, state, reason, eta, margin, overruns=0, service_state=None):
        pass


class Events:
    """The event log's interface: every record kept, ``degraded`` set by the test."""

    def __init__(self):
        self.records = []
        self.degraded = False

    def emit(self, *rec):
        self.records.append(tuple(float(x) if isinstance(x, (float, np.floating)) else int(x) for x in rec))


def trip_inputs(cfg, svc, rng, n):
    """n periods of plausible inputs: trips up and down with rests between, load-cell noise, the driver
    currents following the command with a lag (status frames every 5th period)."""
    pr, se = cfg["profile"], cfg["sensors"]
    st = svc.plant_model.statics
    h = 1.0 / cfg["service"]["control_rate_hz"]
    a_h, v_max, lift, g = pr["a_h"], pr["v_max"], pr["lift"], cfg["environment"]["g"]
    sig = se["load_cell_noise_fs"] * se["load_cell_fs"]
    k = 0
    while k < n:
        down = float(rng.random() < 0.4)
        rest = rng.randint(200, 600)
        t_acc = v_max / a_h
        plan = [PHASE_IDLE] * rest + [PHASE_ACCEL] * int(t_acc / h) + [PHASE_CONST] * rng.randint(200, 800)
        plan += [PHASE_DECEL] * int(t_acc / h) + [PHASE_STOPPED] * rng.randint(20, 200)
        s = sdot = 0.0
        for ph in plan:
            acc = a_h if ph == PHASE_ACCEL else (-a_h if ph == PHASE_DECEL else 0.0)
            sdot = max(0.0, sdot + acc * h) if ph in (PHASE_ACCEL, PHASE_CONST, PHASE_DECEL) else 0.0
            s += sdot * h
            f = 1.0 + (-1.0 if down else 1.0) * acc / g
            yield dict(T1=round(st.T1s * f + rng.gauss(0.0, sig), 1), T2=round(st.T2s * f + rng.gauss(0.0, sig), 1),
                       xm1=round(rng.gauss(0.0, 2e-4), 5), xm2=round(rng.gauss(0.0, 2e-4), 5), s=min(s, lift),
                       sdot=sdot, phase=ph, down=down, lift=lift, v_max=v_max, a_h=a_h)
            k += 1
            if k >= n:
                return


@pytest.mark.parametrize("seed", range(5))
def test_the_compiled_update_gives_the_python_updates_outputs_period_by_period(seed):
    rng = random.Random(seed)
    cfg = load_config()
    clock = SimpleNamespace(t=0.0)
    svcs = [cls(cfg, NullIO(), lambda: clock.t, events=Events()) for cls in (HoistService, PythonHoistService)]
    for svc in svcs:
        svc.loop_sample = SimpleNamespace(overruns=0)
        svc.rearm_any_fault = seed == 2
        svc.on_activate()
    h = 1.0 / cfg["service"]["control_rate_hz"]
    I_meas = [0.0, 0.0]
    overruns = 0
    prev = None
    ol = None
    imbalance = 0   # periods left of a sustained extra load on rope 1 (a developing breach)
    n = 4000
    for i, x in enumerate(trip_inputs(cfg, svcs[0], rng, n)):
        clock.t += h
        k = rng.choice([1] * 60 + [2, 4, 15])
        fresh = 0b111111 if i % 5 == 0 else 0b001111
        if i % 5 == 0:
            c = svcs[0].I_cmd
            I_meas = [round(I_meas[j] + (c[j] - I_meas[j]) * 0.3 + rng.gauss(0.0, 0.005), 3) for j in range(2)]
        x.update(I1=I_meas[0], I2=I_meas[1], inputs=STATUS[0], fresh=fresh, gap=0, payload_declared=0.0,
                 payload_kg=0.0)
        r = rng.random()
        if r < 0.004:
            x["inputs"] = STATUS[rng.randrange(1, len(STATUS))]      # the transport found a fault
        elif r < 0.008:
            x["gap"] = rng.choice([0b110000, 0b000001])
        elif r < 0.010 and prev is not None:
            x["T1"], x["T2"] = prev["T1"], prev["T2"]                 # a frozen load cell
        elif r < 0.012:
            x[rng.choice(["T1", "xm1", "s"])] = math.nan
        elif r < 0.013:
            x["lift"] = 5000.0                                       # a trip plan the rope cannot run
        elif r < 0.015:
            x["payload_declared"], x["payload_kg"] = 1.0, rng.uniform(0.0, 5e4)
        elif r < 0.017:
            x["T1"] *= 1.4                                           # a step in one rope's load
        elif r < 0.019:
            imbalance = rng.randint(20, 150)
        if imbalance:
            imbalance -= 1
            x["T1"] = round(x["T1"] * 1.25, 1)
        prev = x
        if rng.random() < 0.004:
            overruns += rng.choice([1, 1, 40])
        if rng.random() < 0.004:
            ol = None if ol is not None else (rng.uniform(0.0, 1.6), rng.uniform(0.0, 1.6))
        degraded = rng.random() < 0.01
        ack = rng.random() < 0.01
        for svc in svcs:
            m = svc.m
            for key, v in x.items():
                setattr(m, key, v)
            svc.loop_sample.overruns = overruns
            svc.open_loop = ol
            svc.events.degraded = degraded
            if ack:
                svc.request_ack()
            svc.read()
            svc.update(0, k)
            svc.enforce_limits()
        a, b = svcs
        where = f"period {i}"
        for name in ("eta", "eta_f", "margin", "w_expected", "l", "v", "eta_peak", "eta_peak_t", "steps", "skips",
                     "stepped", "_stepped_last", "_pred_valid", "_rest_last"):
            assert same(getattr(a, name), getattr(b, name)), (where, name, getattr(a, name), getattr(b, name))
        assert tuple(a.I_cmd) == tuple(b.I_cmd) and all(type(c) is float for c in a.I_cmd), (where, a.I_cmd, b.I_cmd)
        ia, ib = a.interlock, b.interlock
        for name in ("state", "reason", "transitions", "eta_pred", "gate_now", "lag_s", "cause_active"):
            assert same(getattr(ia, name), getattr(ib, name)), (where, name, getattr(ia, name), getattr(ib, name))
        assert same(a.ws.arena, b.ws.arena), where
        assert same(a.health.nis_f, b.health.nis_f) and same(a.rest.w_rest, b.rest.w_rest), where
        assert same(a.lag.cur, b.lag.cur) and same(a.lag.err, b.lag.err), where
        assert a.advisory.advice == b.advisory.advice, where
        assert a.events.records == b.events.records, where
        ta, tb = a.transition_log, b.transition_log
        assert ta.count == tb.count and same(ta.rows, tb.rows), where
    kinds = {rec[0] for rec in svcs[0].events.records}
    assert len(svcs[0].events.records) > 3 and len(kinds) >= 2, kinds


def test_bench_update_times_both_updates_on_the_same_inputs_and_finds_them_identical():
    import sys
    from pathlib import Path
    sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "benchmarks"))
    import bench_update

    r = bench_update.run(periods=60, warmup=20, seed=3)
    assert r["identical"] and r["final_state"] == "OK"
    assert r["compiled"]["p50_us"] > 0.0 and r["python"]["p50_us"] > 0.0 and r["step"]["p50_us"] > 0.0
