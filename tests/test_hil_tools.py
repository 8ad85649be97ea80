"""Unit tests of the HIL tooling: time-scaled clocks, the plant's fault schedule, the bus-capture latency
statistics and the plant CLI's schedule errors (the cross-process runs are in test_netns_cycle.py and
test_vcan_socketcan.py)."""
from __future__ import annotations

import json
import time

import pytest

from controller.bench.two_process import latency_stats
from controller.runtime.timescale import ScaledClock, check_time_scale, scaled_plant_clock
from io_adapters.can import FrameCodec
from io_adapters.can.faults import FaultInjector
from plant_sim.hil.schedule import FaultSchedule, ScheduleError


@pytest.mark.parametrize("bad", [0.5, 0.0, -1.0, float("nan"), float("inf"), 1001.0])
def test_time_scale_outside_one_to_a_thousand_is_refused_with_the_allowed_range(bad):
    with pytest.raises(ValueError, match=r"time scale = .*allowed 1 \.\. 1000"):
        check_time_scale(bad)


def test_scaled_clock_runs_k_times_slower_than_the_monotonic_clock():
    c = ScaledClock(4.0)
    a_loop, a_wall = c.now_ns(), time.monotonic_ns()
    woke = c.sleep_until(a_loop + 2_000_000)          # 2 ms of loop time
    b_wall = time.monotonic_ns()
    assert woke >= a_loop + 2_000_000
    assert b_wall - a_wall >= 8_000_000 - 4             # = 8 ms of wall time
    assert abs(c.now_ns() - time.monotonic_ns() / 4.0) < 1e6
    clock, sleep = scaled_plant_clock(4.0)
    assert abs(clock() - time.monotonic() / 4.0) < 1e-3


def _codec():
    return FrameCodec()


@pytest.mark.parametrize("entry,msg", [
    ({"t": 1.0, "fault": "melt"}, r"fault = 'melt'; allowed: drop"),
    ({"t": -1.0, "fault": "drop", "frame": "LC1_Tension"}, r"t = -1.0; must be a number >= 0"),
    ({"t": 1.0, "fault": "drop"}, r"missing 'frame'"),
    ({"t": 1.0, "fault": "drop", "frame": "NOPE"}, r"frame = 'NOPE'; known: "),
    ({"t": 1.0, "fault": "drop", "frame": "LC1_Tension", "duration": 0}, r"duration = 0; must be a number > 0"),
    ({"t": 1.0, "fault": "freeze", "frame": "LC1_Tension", "signal": "Nope"}, r"signal = 'Nope' not in LC1_Tension"),
    ({"t": 1.0, "fault": "stop_device", "node": "PUMP"}, r"node = 'PUMP'; sending nodes: "),
    ({"t": 1.0, "fault": "error_frame", "class_bits": 0}, r"class_bits = 0"),
    ({"t": 1.0, "fault": "drop", "frame": "LC1_Tension", "colour": 3}, r"unknown key\(s\) \['colour'\]"),
])
def test_a_bad_schedule_entry_is_rejected_naming_the_entry_field_and_allowed_values(entry, msg):
    with pytest.raises(ScheduleError, match=r"fault schedule entry 0.*" + msg):
        FaultSchedule([entry], _codec())


def test_schedule_starts_and_clears_each_fault_at_its_times_and_error_frames_are_one_shot():
    codec = _codec()
    inj = FaultInjector()
    s = FaultSchedule([{"t": 0.1, "duration": 0.2, "fault": "drop", "frame": "LC1_Tension"},
                       {"t": 0.2, "duration": 0.1, "fault": "stop_device", "node": "MRD1"},
                       {"t": 0.15, "fault": "error_frame", "class_bits": 0x40}], codec)
    active = []
    for k in range(0, 200):
        t = k * 0.002
        s.tick(t, inj)
        active.append((round(t, 3), tuple(inj.active()["drop"]), inj.active()["error_frames_pending"]))
        inj.pending_error_frames()
    at = dict((t, (d, e)) for t, d, e in active)
    assert at[0.098] == ((), 0)
    assert at[0.1] == (("LC1_Tension",), 0)
    assert at[0.15][1] == 1 and at[0.152][1] == 0
    assert at[0.2] == (("LC1_Tension", "MRD1_Status"), 0)
    assert at[0.3] == ((), 0)
    assert [(e["event"], e["fault"]) for e in s.log] == [("start", "drop"), ("start", "error_frame"),
                                                         ("start", "stop_device"), ("clear", "drop"),
                                                         ("clear", "stop_device")]


def test_latency_is_the_time_from_the_last_sensor_frame_to_the_next_setpoint_and_outages_are_excluded():
    frames = []
    for k in range(1000):
        t = k * 0.002
        frames.append((t, 0x100))
        frames.append((t + 0.0001, 0x120))
        frames.append((t + 0.0001 + 0.0005 + (k % 10) * 1e-5, 0x020))
    frames.append((3.0, 0x020))          # a setpoint long after the last sensor frame: an outage
    st = latency_stats(frames, 0.002, t_skip_s=0.0)
    assert st["n"] == 1000 and st["excluded"] == 1
    assert st["p50_us"] == pytest.approx(545.0, abs=6) and st["max_us"] == pytest.approx(590.0, abs=1e-6)


def test_hoistctl_plant_refuses_a_bad_schedule_file_with_the_reason(tmp_path, capsys):
    from controller.cli import main

    p = tmp_path / "s.json"
    p.write_text(json.dumps([{"t": 0.0, "fault": "drop", "frame": "NOPE"}]))
    assert main(["plant", "--seconds", "0.1", "--schedule", str(p)]) == 2
    assert "frame = 'NOPE'" in capsys.readouterr().err
    assert main(["plant", "--seconds", "0.1", "--time-scale", "0.5"]) == 2
    assert "time scale = 0.5" in capsys.readouterr().err


def test_hoistctl_plant_applies_a_schedule_and_reports_its_record(tmp_path, capsys):
    from controller.cli import main

    p = tmp_path / "s.json"
    p.write_text(json.dumps([{"t": 0.02, "duration": 0.02, "fault": "corrupt_crc", "frame": "LC2_Tension"}]))
    assert main(["plant", "--seconds", "0.1", "--schedule", str(p)]) == 0
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    # the frames of the periods after t = 0.02 up to the clear at 0.04: 10, fewer if the loaded machine
    # made the plant skip (catch up) some of those periods without sending
    skipped = out["run"]["skipped"]
    assert max(1, 10 - skipped) <= out["injected"]["corrupt_crc"] <= 10
    assert [e["event"] for e in out["schedule"]] == ["start", "clear"]
    assert out["record"]["periods"] == 50 and out["record"]["interlock_seen"] is False
    assert 0.0 <= out["record"]["max_abs_eta"] < 0.1
