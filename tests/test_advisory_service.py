"""The pre-trip advisory in the service: the table loaded and validated at start-up (check-config refuses
a bad one), the load measured at rest and the PLC's plan looked up at a bounded rate, the answer sent on
CTRL_Advisory and latched at departure, and the simulated PLC obeying it (a reduced trip runs the
permitted acceleration; a refused one does not start)."""
from __future__ import annotations

import json
import math

import pytest

from controller.config import load_config
from controller.service.advisory_port import AdvisoryPort
from controller.service.preflight import check_advisory
from io_adapters.can import FrameCodec
from io_adapters.states import AdvisoryDecision, AdvisoryReason
from plant_sim.config.fields import ConfigError
from plant_sim.hil.plc_advisory import PlcAdvisory
from plant_sim.model.profile import HoistingProfile

V_MAX = 4.0   # the short trip of the demo tests (lift 60 m at 4 m/s: about 20 s)


def _write_table(path, vmax=V_MAX, margin_at=lambda d, p, e, a: 0.03 - 0.2 * e - 0.05 * (a - 0.5)):
    # a synthetic table: the margin falls with e and a_h (the real one comes from hoistctl envelope)
    levels = {"direction": ["up", "down"], "payload": [0.0, 25000.0, 35000.0], "e": [0.0, 0.04, 0.08],
              "a_h": [0.5, 0.65, 0.8]}
    Ms = [margin_at(d, p, e, a) for d in levels["direction"] for p in levels["payload"] for e in levels["e"]
          for a in levels["a_h"]]
    doc = {"schema": "hoist-advisory/1", "strategy": "BLF-MRD-FT", "config_hash": "test",
           "factors": [{"name": n, "levels": v} for n, v in levels.items()], "fixed": {"vmax": vmax}, "Ms": Ms}
    path.write_text(json.dumps(doc))
    return path


def _cfg(tmp_path, table="", **over):
    return load_config().with_overrides({"advisory.table": str(table), **over})


def _static_tensions(cfg, payload_kg, e):
    # Eq. 3-4: T1 + T2 = ms g, T1 - T2 = (T1 + T2) e / a
    g, a = cfg["environment"]["g"], cfg["conveyance"]["a"]
    W = (cfg["conveyance"]["mass_kg"] + payload_kg) * g
    return 0.5 * W * (1 + e / a), 0.5 * W * (1 - e / a), W


def test_a_configuration_whose_advisory_table_is_unreadable_refuses_to_start_naming_the_field_and_file(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"schema": "hoist-advisory/1", "factors": [{"name": "a_h", "levels": [0.8, 0.5]}]}))
    with pytest.raises(ConfigError, match=r"advisory\.table.*bad\.json.*a_h"):
        check_advisory(_cfg(tmp_path, bad))
    with pytest.raises(ConfigError, match=r"advisory\.table.*missing\.json"):
        check_advisory(_cfg(tmp_path, tmp_path / "missing.json"))
    check_advisory(_cfg(tmp_path, _write_table(tmp_path / "ok.json")))
    check_advisory(_cfg(tmp_path, ""))   # advisory off


def test_the_shipped_configuration_loads_its_envelope_table_swept_with_the_observer_at_start_up():
    from pathlib import Path

    cfg = load_config()
    port = AdvisoryPort(cfg, 0.002, 0.01)
    assert port.table is not None
    assert Path(port.table.path).resolve() == (Path(cfg.path).parent / "envelope" / "advisory.json").resolve()
    assert port.table.feedback == "observer" and port.as_dict()["table_feedback"] == "observer"
    # the nominal trip (25 t, e 0.06 m, the configured profile) is inside it and predicted safe
    T1, T2, W = _static_tensions(cfg, 25000.0, 0.06)
    port.at_rest(T1, T2, W, False, cfg["profile"]["a_h"], cfg["profile"]["v_max"])
    assert port.advice.decision == AdvisoryDecision.PERMITTED and port.advice.predicted_Ms > cfg["advisory"]["reserve_Ms"]


@pytest.mark.parametrize("feedback", [None, "full-state"])
def test_a_table_swept_full_state_is_reported_as_such_by_the_service(tmp_path, feedback):
    # a table without the key predates the choice: its runs were full-state
    path = _write_table(tmp_path / "t.json")
    if feedback:
        doc = json.loads(path.read_text())
        path.write_text(json.dumps({**doc, "feedback": feedback}))
    port = AdvisoryPort(_cfg(tmp_path, path), 0.002, 0.01)
    assert port.table.feedback == "full-state" and port.as_dict()["table_feedback"] == "full-state"


def test_a_table_of_an_unknown_feedback_kind_refuses_the_start(tmp_path):
    path = _write_table(tmp_path / "t.json")
    path.write_text(json.dumps({**json.loads(path.read_text()), "feedback": "estimated"}))
    with pytest.raises(ConfigError, match=r"advisory\.table.*t\.json.*feedback = 'estimated'"):
        check_advisory(_cfg(tmp_path, path))


def test_without_a_table_every_answer_is_unavailable_with_reason_no_table(tmp_path):
    cfg = _cfg(tmp_path)
    port = AdvisoryPort(cfg, 0.002, 0.01)
    T1, T2, W = _static_tensions(cfg, 25000.0, 0.06)
    port.at_rest(T1, T2, W, False, 0.8, V_MAX)
    assert (port.advice.decision, port.advice.reason) == (AdvisoryDecision.UNAVAILABLE, AdvisoryReason.NO_TABLE)


def test_the_combined_case_measured_at_rest_is_answered_with_a_reduced_acceleration_and_latched_at_departure(tmp_path):
    cfg = _cfg(tmp_path, _write_table(tmp_path / "t.json"))
    port = AdvisoryPort(cfg, 0.002, 0.01)
    # 50 t (35 t payload), e = 0.08 m: Ms(0.8) = -0.001 < reserve 0.005 <= Ms(0.65) = 0.0065
    T1, T2, W = _static_tensions(cfg, 35000.0, 0.08)
    for _ in range(200):
        port.at_rest(T1, T2, W, False, 0.8, V_MAX)
    a = port.advice
    assert (a.decision, a.reason, a.a_h_permitted) == (AdvisoryDecision.REDUCED, AdvisoryReason.ENVELOPE, 0.65)
    assert a.predicted_Ms == pytest.approx(0.0065)
    assert port.payload_kg == pytest.approx(35000.0, abs=1e-6) and port.e_m == pytest.approx(0.08, abs=1e-12)
    # bounded rate: one prediction per 1 / rate_hz (10 Hz at 500 Hz: every 50th period), not every period
    assert port.every == 50 and port.decisions == 4
    port.depart()
    assert port.latched and port.advice is a
    # after the trip, at rest again with another load: the report still gives the answer the trip ran on
    T1, T2, W = _static_tensions(cfg, 0.0, 0.0)
    port.at_rest(T1, T2, W, False, 0.8, V_MAX)
    rep = port.as_dict()
    assert rep["departed"] and rep["decision"] == "reduced" and rep["a_h_permitted"] == 0.65
    assert rep["payload_estimated_kg"] == pytest.approx(35000.0, abs=1e-6)


def test_an_estimate_just_beyond_the_tables_edge_within_its_noise_sits_on_the_edge_further_out_is_refused(tmp_path):
    cfg = _cfg(tmp_path, _write_table(tmp_path / "t.json"))
    port = AdvisoryPort(cfg, 0.002, 0.01)
    sigma_kg = port._sigma_sum / cfg["environment"]["g"]
    for extra, decision in ((2.0 * sigma_kg, AdvisoryDecision.REDUCED), (10.0 * sigma_kg, AdvisoryDecision.REFUSED)):
        port.reset()
        T1, T2, W = _static_tensions(cfg, 35000.0 + extra, 0.08)
        port.at_rest(T1, T2, W, False, 0.8, V_MAX)
        assert port.advice.decision == decision, extra


def test_an_eccentricity_toward_rope_2_is_looked_up_by_its_magnitude(tmp_path):
    cfg = _cfg(tmp_path, _write_table(tmp_path / "t.json"))
    port = AdvisoryPort(cfg, 0.002, 0.01)
    T1, T2, W = _static_tensions(cfg, 35000.0, -0.08)
    port.at_rest(T1, T2, W, True, 0.8, V_MAX)
    assert port.e_m == pytest.approx(-0.08) and port.advice.decision == AdvisoryDecision.REDUCED


class _Table:
    """The PLC's receive table fed from one encoded-and-decoded CTRL_Advisory frame."""

    def __init__(self, values, stale=False):
        codec = FrameCodec()
        name, decoded = codec.decode(codec.encode("CTRL_Advisory", values, timestamp=0.0))
        self.v = {f"{name}.{k}": float(x) for k, x in decoded.items()}
        self.stale = stale

    def frame_stale(self, frame, t):
        return self.stale

    def __getitem__(self, key):
        return self.v[key]


ADV = {"Reason": 1, "PredictedMs": 0.0065, "PayloadEstimated": 35000.0, "EccEstimated": 0.08}


def test_the_simulated_plc_runs_a_reduced_trip_at_the_permitted_acceleration_with_the_same_lift_and_speed():
    prof = HoistingProfile(900.0, 60.0, 0.8, V_MAX, 1)
    plc = PlcAdvisory({"advisory": {"required": False}})
    run = plc.decide(_Table({**ADV, "Decision": int(AdvisoryDecision.REDUCED), "AccelPermitted": 0.65}), 0.0, prof)
    assert (run.a_h, run.lift, run.v_max, run.direction) == (pytest.approx(0.65), 60.0, V_MAX, 1)
    assert plc.decided and plc.decision == "reduced"


def test_the_simulated_plc_holds_a_refused_trip_and_one_without_an_answer_when_an_answer_is_required():
    prof = HoistingProfile(900.0, 60.0, 0.8, V_MAX, 1)
    refused = {**ADV, "Decision": int(AdvisoryDecision.REFUSED), "AccelPermitted": 0.0}
    plc = PlcAdvisory({"advisory": {"required": False}})
    assert plc.decide(_Table(refused), 0.0, prof) is None and plc.refused and not plc.decided
    none = {**ADV, "Decision": int(AdvisoryDecision.UNAVAILABLE), "AccelPermitted": 0.0}
    assert plc.decide(_Table(none), 0.0, prof) is prof   # not required: the trip runs as planned
    req = PlcAdvisory({"advisory": {"required": True}})
    assert req.decide(_Table(none), 0.0, prof) is None
    permitted = {**ADV, "Decision": int(AdvisoryDecision.PERMITTED), "AccelPermitted": 0.8}
    assert req.decide(_Table(permitted, stale=True), 0.0, prof) is None   # a stale answer is no answer
    assert req.decide(_Table(permitted), 0.0, prof) is prof


def _short_trip(tmp_path, table, e, payload_kg, direction="up"):
    from controller.bench.demo import run_demo
    over = {"profile.lift": 60.0, "profile.v_max": V_MAX, "profile.a_h": 0.8, "profile.direction": direction}
    cfg = _cfg(tmp_path, table, **over)
    plant = cfg.with_overrides({"conveyance.e": e, "conveyance.ms": cfg["conveyance"]["mass_kg"] + payload_kg})
    return run_demo(cfg, realtime=False, telemetry=False, plant_cfg=plant)


def test_a_demo_trip_the_table_reduces_runs_through_the_service_at_the_permitted_acceleration(tmp_path):
    doc = _short_trip(tmp_path, _write_table(tmp_path / "t.json"), 0.08, 35000.0)
    adv = doc["advisory"]
    assert adv["decision"] == "reduced" and adv["reason"] == "envelope"
    assert (adv["a_h_requested"], adv["a_h_permitted"]) == (pytest.approx(0.8), 0.65)
    assert adv["plc"]["decision"] == "reduced" and adv["plc"]["a_h_run"] == pytest.approx(0.65)
    assert adv["payload_estimated_kg"] == pytest.approx(35000.0, abs=200.0)
    # the load cells see the imbalance the ropes really carry at rest: e plus the configured rope-length
    # mismatch (creep), a few mm here; the table was swept with the same disturbances
    assert adv["e_estimated_m"] == pytest.approx(0.08, abs=6e-3)
    assert doc["verdict"]["plc_stop_t"] is None and doc["interlock"]["state"] in ("OK", "WARN")


def test_a_demo_trip_the_table_refuses_does_not_start(tmp_path):
    table = _write_table(tmp_path / "t.json", margin_at=lambda d, p, e, a: -0.01)
    doc = _short_trip(tmp_path, table, 0.08, 35000.0)
    assert doc["advisory"]["decision"] == "refused" and doc["advisory"]["plc"]["refused"]
    assert doc["advisory"]["plc"]["decision"] == "refused"


def test_a_duty_cycle_runs_a_reduced_trip_to_its_end_holds_a_refused_one_and_goes_on_with_the_next(tmp_path):
    from controller.bench.demo import run_demo
    from controller.bench.duty import parse_duty

    # up loaded: reduced (0.8 -> 0.65); down: refused; up empty: permitted at the planned 0.8
    table = _write_table(tmp_path / "t.json", margin_at=lambda d, p, e, a: -0.01 if d == "down" else (
        0.05 if p <= 25000.0 else 0.03 - 0.2 * e - 0.05 * (a - 0.5)))
    cfg = _cfg(tmp_path, table, **{"profile.lift": 60.0, "profile.v_max": V_MAX, "profile.a_h": 0.8})
    plant = cfg.with_overrides({"conveyance.e": 0.08})
    doc = run_demo(cfg, realtime=False, telemetry=False, plant_cfg=plant, duty=parse_duty("up:35000,down:0,up:0"),
                   rest_s=1.0, idle_s=2.0)
    period = 1.0 / cfg["service"]["control_rate_hz"]
    reduced, refused, permitted = doc["trips"]
    assert [t["trip"] for t in doc["trips"]] == [1, 2, 3]
    assert reduced["advisory"]["decision"] == "reduced" and reduced["a_h"] == pytest.approx(0.65)
    # judged over the whole of the longer trip the PLC ran, not cut at the planned profile's end:
    # tf = lift / v_max + v_max / a_h
    assert reduced["tf_s"] == pytest.approx(60.0 / V_MAX + V_MAX / 0.65)
    assert reduced["recorded_s"] == pytest.approx(reduced["tf_s"], abs=period)
    assert reduced["J_eta_max"] < 0.1
    assert refused["refused"] and refused["advisory"]["decision"] == "refused"
    assert refused["held_s"] == pytest.approx(1.0, abs=2 * period) and "J_eta_max" not in refused
    assert permitted["advisory"]["decision"] == "permitted" and permitted["a_h"] == pytest.approx(0.8)
    assert permitted["recorded_s"] == pytest.approx(60.0 / V_MAX + V_MAX / 0.8, abs=period)
    # the cycle ends itself after its last trip's rest, not at the harness's bound
    assert doc["stop_reason"] == "stop_requested"
