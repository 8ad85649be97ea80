"""Bus-load budget from the DBC cycle times (classical CAN, worst-case stuffing)."""
import json

import pytest

from io_adapters.can import FrameCodec, budget, format_table, frame_bits


@pytest.mark.parametrize("n, bits", [(0, 55), (1, 65), (2, 75), (3, 85), (4, 95), (5, 105), (6, 115), (7, 125),
                                     (8, 135)])
def test_standard_frame_bits_with_worst_case_stuffing(n, bits):
    assert frame_bits(n) == bits == 47 + 8 * n + (34 + 8 * n - 1) // 4


def test_extended_frame_bits():
    assert frame_bits(8, extended=True) == 67 + 64 + (54 + 64 - 1) // 4 == 160
    with pytest.raises(ValueError):
        frame_bits(9)


def test_default_configuration_stays_within_50_percent_of_1_mbit():
    b = budget()
    assert b["bitrate"] == 1_000_000 and b["control_rate_hz"] == 500
    assert b["load_pct"] <= 50.0 and b["within_limit"]
    assert b["load_pct"] == pytest.approx(40.985)
    assert b["total_bits_per_s"] == pytest.approx(409_850)
    rows = {r["name"]: r for r in b["frames"]}
    assert rows["LC1_Tension"]["frames_per_s"] == pytest.approx(500) and rows["LC1_Tension"]["bits"] == 105
    assert rows["CTRL_Interlock"]["frames_per_s"] == pytest.approx(100)
    assert rows["CTRL_Heartbeat"]["frames_per_s"] == pytest.approx(10)
    assert [r["id"] for r in b["frames"]] == sorted(r["id"] for r in b["frames"])
    json.dumps(b)


def test_driver_status_every_control_period_is_still_within_budget():
    b = budget(cycle_overrides_ms={"MRD1_Status": 2, "MRD2_Status": 2})
    assert b["load_pct"] == pytest.approx(49.385) and b["within_limit"]


def test_the_budget_follows_the_control_rate():
    assert budget(control_rate_hz=250)["load_pct"] == pytest.approx(22.36)
    b = budget(control_rate_hz=1000)
    assert b["load_pct"] == pytest.approx(78.235) and not b["within_limit"]


def test_budget_from_a_codec_uses_its_cycles():
    c = FrameCodec(control_rate_hz=500, cycle_overrides_ms={"CTRL_Heartbeat": 50})
    assert budget(c)["total_bits_per_s"] == pytest.approx(409_850 + 1150)


def test_format_table_lists_every_frame_and_the_total():
    text = format_table(budget())
    for name in ("CTRL_Interlock", "MRD1_Setpoint", "HOIST_Encoder", "MRD2_Status"):
        assert name in text
    assert "40.98" in text and "within the 50% limit" in text
