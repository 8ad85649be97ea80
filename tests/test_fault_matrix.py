"""The fault-injection matrix (controller/bench/faults_matrix.py, docs/fault-matrix.md): every fault is detected
within its deadline with the specified state, reason, actuator command and PLC frames."""
from pathlib import Path

import pytest

from controller.safety.events import EventLog, read_events
from controller.bench.faults_matrix import CASES, WARMUP_CYCLES, Rig, _clear_all, render_markdown
from controller.safety.interlock import FAULT, OK, REASON_NAMES, TRIP, reason_code
from controller.runtime import install_stop_signals
from controller.config import ConfigError, load_config
from plant_sim.sim.engine import Plant

pytestmark = pytest.mark.faults
ROOT = Path(__file__).resolve().parent.parent
PLC_TIMEOUT_CYCLES = 160   # the PLC's heartbeat timeout (3 x 100 ms) expires within 320 ms


@pytest.fixture(scope="module")
def plant():
    return Plant.from_config(load_config())


def _first(trace, k0, state, reason):
    for k, s, r in trace:
        if k >= k0 and s == state and r == reason:
            return k - k0 + 1
    return None


#: rows that develop in the plant over a whole trip run in tests/test_interlock_plant.py (slow)
LOOP_CASES = tuple(c for c in CASES if not c.overrides)


@pytest.mark.parametrize("case", LOOP_CASES, ids=[c.id for c in LOOP_CASES])
def test_every_fault_of_the_matrix_is_detected_in_time_with_the_specified_reaction(case, plant, tmp_path):
    cfg = load_config()
    events = EventLog(tmp_path / "events.jsonl", poll_s=0.005).start()
    rig = Rig(cfg, plant=plant, events=events)
    svc = rig.service
    stopper = install_stop_signals(lambda: (svc.note_stop(), rig.loop.request_stop())) if case.signal_stop else None
    try:
        rig.run(WARMUP_CYCLES)
        assert svc.interlock.state == OK, f"not armed after warm-up: {svc.interlock.name}"
        hb0 = rig.heartbeats_seen()
        assert hb0 > 0 and not rig.plc()["heartbeat_stale"]
        k0 = rig.k
        rig.at(k0, case.inject)
        reason = reason_code(case.reason)
        rig.run(case.deadline)
        if case.state == OK:
            assert all(s == OK for k, s, r in rig.trace if k >= k0), "a tolerated fault changed the state"
        elif case.signal_stop:
            assert rig.k - k0 <= case.deadline, f"stopped after {rig.k - k0} periods"
            assert _first(rig.trace, k0, TRIP, reason_code("eta_limit")) is not None, "no TRIP before the SIGTERM"
        else:
            n = _first(rig.trace, k0, case.state, reason)
            got = [(k - k0 + 1, s, REASON_NAMES[r]) for k, s, r in rig.trace if k >= k0 and (s, r) != (OK, 0)][:3]
            assert n is not None and n <= case.deadline, f"expected {case.reason} within {case.deadline}: {got}"
        if case.signal_stop:
            assert rig.loop.stop_reason == "stop_requested"
        il = svc.interlock
        allowed = {(case.state, reason)} | ({(FAULT, reason_code(case.then))} if case.then else set())
        assert (il.state, il.reason) in allowed
        # actuator command (service and what the drivers received)
        (c1, e1, f1), (c2, e2, f2) = rig.setpoints_seen()
        assert e1 and e2 and f1 and f2
        if case.actuator == "fallback" or il.state == FAULT:
            fb = tuple(svc.fallback[il.reason])
            assert tuple(svc.I_cmd) == fb
            assert (c1, c2) == pytest.approx(fb, abs=1e-4)
        else:
            assert all(0.0 <= c <= svc.Imax for c in svc.I_cmd)
            assert (c1, c2) == pytest.approx(tuple(svc.I_cmd), abs=1e-4)
        # PLC frames: interlock state/reason; heartbeat withdrawn (or not)
        plc = rig.plc()
        assert not plc["interlock_stale"]
        assert (plc["state"], plc["reason"]) == (il.state, il.reason)
        if il.state == FAULT and case.actuator == "control":   # escalated: the fallback from now on
            assert tuple(svc.I_cmd) == tuple(svc.fallback[il.reason])
        hb1 = rig.heartbeats_seen()
        if not case.signal_stop:
            rig.run(PLC_TIMEOUT_CYCLES)
        else:
            rig.node.step()   # the PLC keeps listening after the service stopped
            for _ in range(PLC_TIMEOUT_CYCLES):
                rig.node.step()
        if case.then is not None and not case.signal_stop:
            assert (svc.interlock.state, svc.interlock.reason) == (FAULT, reason_code(case.then))
            reason, case_state = reason_code(case.then), FAULT
        else:
            case_state = case.state
        if case.heartbeat == "withdrawn":
            assert rig.heartbeats_seen() == hb1, "heartbeat sent after the reaction"
            assert rig.node.rx.interlock(rig.node.t)["heartbeat_stale"], "PLC heartbeat timeout did not expire"
        else:
            assert rig.heartbeats_seen() > hb1 and not rig.plc()["heartbeat_stale"]
        if case.signal_stop:
            assert rig.plc()["state"] == FAULT and rig.plc()["reason"] == reason   # the last word to the PLC
        else:
            if case.ack_refused:
                svc.request_ack()
                rig.run(1)
                assert svc.interlock.state == case_state, "acknowledgement accepted while the fault persists"
            if case.recover:
                _clear_all(rig)
                rig.run(case.recover_cycles)   # staleness, stuck, E2E, RTR windows drain; a driver slews back (10 A/s)
                svc.request_ack()
                rig.run(2)
                assert svc.interlock.state == OK, f"not recovered: {svc.interlock.name}/{REASON_NAMES[svc.interlock.reason]}"
                hb2 = rig.heartbeats_seen()
                rig.run(60)
                assert rig.heartbeats_seen() > hb2
    finally:
        if stopper is not None:
            stopper.restore()
        rig.close()
        events.close()
    # every transition reached the event log, in order, with its reason
    recs = list(read_events(tmp_path / "events.jsonl"))
    if case.state != OK:
        assert any(r["kind"] == "transition" and r["code"] == reason for r in recs)
    if case.signal_stop:
        assert any(r["kind"] == "stop" and r["reason"] == "shutdown" for r in recs)
    if case.ack_refused:
        assert any(r["kind"] == "ack" and r["ack"] == "refused" for r in recs)
    if case.recover:
        assert any(r["kind"] == "ack" and r["ack"] == "accepted" for r in recs)


def test_the_matrix_has_at_least_15_distinct_faults_and_the_document_matches_it():
    assert len({c.id for c in CASES}) == len(CASES) >= 15
    assert len({c.reason for c in CASES if c.state != OK}) >= 15
    assert (ROOT / "docs" / "fault-matrix.md").read_text() == render_markdown()


def test_a_corrupt_configuration_file_stops_the_service_before_it_starts(tmp_path):
    text = (ROOT / "config" / "hoist.toml").read_text()
    bad = text.replace('slack_rope     = { value = 5.0e4,', 'slack_rope     = { value = 5.0e9,')
    assert bad != text
    p = tmp_path / "bad.toml"
    p.write_text(bad)
    with pytest.raises(ConfigError, match="interlock.slack_rope"):
        load_config(p)
