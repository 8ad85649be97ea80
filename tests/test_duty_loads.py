"""Trips in both directions and every load from the empty conveyance to the rated payload: the load gates
that follow the measured load at rest, the payload check at departure, the PLC's HOIST_Trip frame and
the benches' duty cycles (docs/interlocks.md "Limits that follow the load", docs/can-bus.md)."""
import math
import uuid

import numpy as np
import pytest

from controller.bench.demo import DemoComponents
from controller.bench.duty import Trip, parse_duty, trip_config
from controller.config import load_config
from controller.law.pipeline import K_I1C
from controller.runtime import ControlLoop, LoopConfig, SimulatedClock
from controller.safety.interlock import FAULT, OK, R_LOAD_IMPLAUSIBLE, R_NONE, R_SLACK_ROPE, WARN, Interlock
from controller.service.can_io import CanServiceIO
from controller.service.hoist import HoistService
from controller.service.rest_load import RestLoad
from io_adapters.can import FrameCodec, open_bus
from plant_sim.config import ConfigError
from plant_sim.config.loads import payload_kg, rated_mass_kg, with_payload
from plant_sim.hil.can_node import CanPlantNode
from plant_sim.model.statics import static_sharing
from plant_sim.sim.engine import Plant

#: dynamic swing of T1 + T2 about M (g + a) over a healthy trip (docs/interlocks.md: within +-12 %)
DELTA = 0.12


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _limits_at(cfg, mass_kg):
    il = Interlock.from_config(cfg)
    W = mass_kg * cfg["environment"]["g"]
    il.follow_load(W)
    return il, W


def test_the_load_limits_are_consistent_with_each_other_at_every_load_from_empty_to_rated(cfg):
    c, g, eta_max = cfg["conveyance"], cfg["environment"]["g"], cfg["safety"]["eta_max"]
    a_h = cfg["profile"]["a_h"]
    for p in np.linspace(0.0, c["payload_rated_kg"], 15):
        M = c["mass_kg"] + p
        il, W = _limits_at(cfg, M)
        st = static_sharing(M, g, c["a"], c["e"], eta_max)
        # healthy trip envelope: total within M (g +- a_h) (1 +- DELTA), each rope within (1 +- eta_max) / 2 of it
        total_lo, total_hi = M * (g - a_h) * (1 - DELTA), M * (g + a_h) * (1 + DELTA)
        rope_lo, rope_hi = total_lo * (1 - eta_max) / 2, total_hi * (1 + eta_max) / 2
        assert il.slack_now < il.gate_now / 2, p          # just above the gate intact ropes carry half of it
        assert il.gate_now < total_lo, p                   # the checks stay active over a healthy trip
        assert il.slack_now < rope_lo < rope_hi < il.tight_now, p
        assert il.tight_now <= cfg["sensors"]["load_cell_fs"], p
        # the plausibility band (expected load M (g +- a), tol) lies above the gate: never judged ungated
        assert M * (g - a_h) * (1 - cfg["interlock"]["plausibility_tol"]) > il.gate_now, p
        # intact ropes at rest are OK at this load (no slack, no tight rope)
        il.state, il.reason = OK, R_NONE
        assert il.evaluate(1.0, st.eta_s, st.T1s + st.T2s, T1=st.T1s, T2=st.T2s, w_expected=W) == OK, p


def test_without_a_rated_load_the_limits_stay_fixed_and_the_old_values_break_the_slack_to_gate_relation(cfg):
    # the check of the check: the previous fixed limits (5e4 / 5e4 N) fail the relation the sweep checks
    il = Interlock(cfg["safety"]["eta_max"], min_total_load=5e4, slack_rope=5e4, tight_rope=4e5)
    il.follow_load(15000.0 * 9.8)
    assert il.slack_now == 5e4 and not il.slack_now < il.gate_now / 2


def test_a_five_tonne_conveyance_with_intact_ropes_never_trips_slack_rope(cfg):
    c5 = cfg.with_overrides({"conveyance.mass_kg": 5000.0, "conveyance.ms": 5000.0})
    il, W = _limits_at(c5, 5000.0)
    st = static_sharing(5000.0, 9.8, cfg["conveyance"]["a"], cfg["conveyance"]["e"], cfg["safety"]["eta_max"])
    il.state, il.reason = OK, R_NONE
    for k, f in enumerate(np.linspace(1 - DELTA, 1 + DELTA, 9)):   # the total swings, the ropes share it
        assert il.evaluate(1.0 + k, st.eta_s, f * W, T1=f * st.T1s, T2=f * st.T2s, w_expected=W) == OK
    # one rope slack at the same load: TRIP slack_rope
    assert il.evaluate(20.0, 0.65 / 0.75, 0.75 * W, T1=0.7 * W, T2=0.05 * W, w_expected=W) >= WARN
    assert il.reason == R_SLACK_ROPE


def test_the_configuration_rejects_a_slack_limit_above_half_the_gate_and_a_mass_outside_empty_to_rated(cfg):
    with pytest.raises(ConfigError, match=r"interlock\.slack_rope .* interlock\.min_total_load / 2"):
        cfg.with_overrides({"interlock.slack_rope": 6.5e4})
    with pytest.raises(ConfigError, match=r"conveyance\.ms = 10000 kg .* \[15000, 50000\] kg"):
        cfg.with_overrides({"conveyance.ms": 10000.0})
    with pytest.raises(ConfigError, match=r"payload = 40000.0 kg: allowed range \[0, conveyance.payload_rated_kg"):
        with_payload(cfg, 40000.0)
    assert payload_kg(with_payload(cfg, 17500.0)) == 17500.0 and rated_mass_kg(cfg) == 50000.0


def test_the_rest_load_is_judged_at_departure_against_the_declaration_and_the_rated_range(cfg):
    g, m_c, tol = cfg["environment"]["g"], cfg["conveyance"]["mass_kg"], cfg["interlock"]["payload_tol_kg"]
    r = RestLoad(cfg, 0.002)
    for _ in range(2000):
        r.at_rest((m_c + 10000.0) * g)
    assert abs(r.w_rest - (m_c + 10000.0) * g) < 1e-6
    assert not r.depart(True, 10000.0 + 0.9 * tol) and abs(r.payload_measured_kg - 10000.0) < 1e-6
    r.at_rest((m_c + 10000.0) * g)
    assert r.depart(True, 10000.0 + 1.1 * tol)            # the PLC declares more than hangs on the ropes
    r.at_rest((m_c + 10000.0) * g)
    assert not r.fault                                      # a new rest clears the previous trip's verdict
    assert not r.depart(False, 0.0)                         # not declared: the load cells alone
    for _ in range(2000):
        r.at_rest((m_c + cfg["conveyance"]["payload_rated_kg"] + 1.1 * tol) * g)
    assert r.depart(False, 0.0)                             # overload: above rated + tol


def test_parse_duty_reads_directions_and_payloads_and_names_a_bad_entry(cfg):
    assert parse_duty("up:25000, down:0,up") == [Trip("up", 25000.0), Trip("down", 0.0), Trip("up", None)]
    for bad, msg in (("up,sideways", r"trip 2 'sideways': direction must be up or down"),
                     ("down:lots", r"trip 1 'down:lots': payload 'lots' is not a number"),
                     ("up:-5", r"payload must be a finite number of kg >= 0"), ("", "comma-separated")):
        with pytest.raises(ConfigError, match=msg):
            parse_duty(bad)
    c = trip_config(cfg, Trip("down", 0.0))
    assert c["profile"]["direction"] == "down" and c["conveyance"]["ms"] == cfg["conveyance"]["mass_kg"]


def test_the_hoist_trip_frame_carries_direction_plan_and_payload_exactly(cfg):
    codec = FrameCodec()
    v = {"Direction": 1, "PayloadDeclared": 1, "Payload": 17500.0, "Lift": cfg["profile"]["lift"],
         "VMax": cfg["profile"]["v_max"], "AccelH": cfg["profile"]["a_h"]}
    msg = codec.encode("HOIST_Trip", v, counter=3)
    got = codec.frames["HOIST_Trip"].message.decode(bytes(msg.data), decode_choices=False)
    for k, x in v.items():
        assert abs(float(got[k]) - x) < 1e-9, k


def _run(cfg, plant_cfg, seconds, idle_s=1.5, declared=None, probe=None):
    """The service on ``cfg`` against the CAN plant on ``plant_cfg`` for ``seconds`` (the first
    ``idle_s`` at rest); returns [(trip time, state, reason)] per period and the service."""
    rate = cfg["service"]["control_rate_hz"]
    ch = f"test-{uuid.uuid4().hex}"
    node = CanPlantNode(open_bus("virtual", ch), plant_cfg, codec=FrameCodec(control_rate_hz=rate))
    if declared is not None:
        node.declared_payload_kg = declared
    node.new_trip(idle_s)
    io = CanServiceIO(open_bus("virtual", ch), rate, cfg["actuator"]["Imax"])
    holder = {}
    svc = HoistService(cfg, io, lambda: holder["c"].now())
    seen = []

    class Probe(DemoComponents):
        def after_write(self):
            super().after_write()
            il = svc.interlock
            seen.append((node.trip_time, il.state, il.reason))
            if probe is not None:
                probe(node, svc)

    comp = Probe(svc, node, 1.0 / rate, 1)
    holder["c"] = comp
    loop = ControlLoop(comp, clock=SimulatedClock(), config=LoopConfig(rate_hz=rate))
    loop.configure()
    loop.activate()
    try:
        loop.run(max_cycles=int(seconds * rate))
    finally:
        io.bus.shutdown()
        node.bus.shutdown()
    return seen, svc


def test_an_empty_conveyance_under_a_40_t_configuration_runs_ok_because_the_gates_follow_the_load(cfg):
    # fails on fixed gates: the service configured for 40 t expects 392 kN and latches load_implausible
    plant_cfg = with_payload(cfg, 0.0)
    seen, svc = _run(cfg, plant_cfg, 4.0)
    moving = [(s, r) for t, s, r in seen if t > 0.0]
    assert moving and all(s == OK for s, _ in moving), sorted(set(moving))[:3]
    assert abs(svc.rest.payload_measured_kg) < cfg["interlock"]["payload_tol_kg"]
    assert abs(svc.interlock.load_scale - cfg["conveyance"]["mass_kg"] / rated_mass_kg(cfg)) < 0.01
    # the eta filter follows the measured load too: the empty conveyance's noisier eta, the slower filter
    from controller.safety.eta_filter import alpha_for

    se, il = cfg["sensors"], cfg["interlock"]
    D_min = svc.rest.w_rest * (1.0 - cfg["profile"]["a_h"] / cfg["environment"]["g"])
    expect = alpha_for(se["load_cell_noise_fs"] * se["load_cell_fs"], D_min, il["eta_reserve"], il["eta_noise_k"])
    assert svc.eta_filter.alpha == pytest.approx(expect, rel=1e-9) and expect < 0.5 * svc.eta_filter_design.alpha
    assert svc.interlock.lag_s > 3 * svc.eta_filter_design.tau


def test_a_lowering_trip_through_the_service_lengthens_the_rope_and_expects_less_load_while_accelerating(cfg):
    plant_cfg = trip_config(cfg, Trip("down", 17500.0))
    lift, l0 = cfg["profile"]["lift"], cfg["rope"]["l0"]
    got = []

    law = []

    def probe(node, svc):
        if node.trip_time > 0.5:
            got.append((node.plant.profile.evaluate(node.trip_time)[3], svc.l, svc.v, svc.w_expected, svc.rest.w_rest))
            # while OK the drivers get the law's command, not a fallback
            law.append((svc.I_cmd[0] - min(max(svc.out[K_I1C], 0.0), cfg["actuator"]["Imax"]), svc.I_cmd[0]))

    seen, svc = _run(cfg, plant_cfg, 4.0, probe=probe)
    assert all(s == OK for t, s, _ in seen if t > 0.0)
    dev, cmd = np.array(law).T
    assert np.max(np.abs(dev)) == 0.0 and np.ptp(cmd) > 0.1
    l_true, l_svc, v, w_exp, w_rest = (np.array(x) for x in zip(*got))
    assert l_svc[0] > l0 - lift and np.all(np.diff(l_svc) >= 0.0)      # lengthening from l0 - lift
    assert np.max(np.abs(l_svc - l_true)) < 0.05                       # the plant's l(t), to the frame resolution
    assert np.all(v[5:] > 0.0)                                          # v = dl/dt > 0 when lowering
    # expected T1 + T2 = M (g - a_h) while accelerating downward
    g, a_h = cfg["environment"]["g"], cfg["profile"]["a_h"]
    assert np.allclose(w_exp, w_rest * (1 - a_h / g), rtol=1e-3)


def test_a_payload_the_plc_declares_unlike_the_load_cells_faults_load_implausible_at_departure(cfg):
    tol = cfg["interlock"]["payload_tol_kg"]
    seen, svc = _run(cfg, cfg, 3.0, declared=payload_kg(cfg) + 2 * tol)
    rest = [s for t, s, _ in seen if -1.0 < t < 0.0]
    assert rest and rest[-1] == OK                           # armed at rest: judged only at departure
    after = [(s, r) for t, s, r in seen if t > 0.1]
    assert after and all(s == FAULT and r == R_LOAD_IMPLAUSIBLE for s, r in after)
    assert math.isclose(svc.rest.payload_declared_kg, payload_kg(cfg) + 2 * tol, abs_tol=4.0)
