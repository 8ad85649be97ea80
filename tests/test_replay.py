"""`hoistctl demo --can-log` and `hoistctl replay`: a logged demo run replayed through the service gives
the live run's outputs frame for frame; bad log files are clear errors with exit status 2."""
from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path

import can
import pytest

from controller.bench.replay import ReplayError, run_replay
from controller.cli import main
from controller.config import load_config

SECONDS = "1.0"   # 500 periods: the start-up and the first current swings of the acceleration stage
FORMATS = (".log", ".asc", ".blf")


@pytest.fixture(scope="module")
def demo_logs(tmp_path_factory):
    """One `demo --fast` run per log format, logged with --can-log: {suffix: (log path, demo JSON)}."""
    d = tmp_path_factory.mktemp("canlog")
    out = {}
    for suffix in FORMATS:
        path = d / f"demo{suffix}"
        capture = d / f"demo{suffix}.json"
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            rc = main(["demo", "--fast", "--seconds", SECONDS, "--json", "--no-telemetry", "--can-log", str(path)])
        assert rc == 0
        capture.write_text(buf.getvalue())
        out[suffix] = (path, json.loads(buf.getvalue()))
    return out


def _setpoints(path):
    """(MRD1 current, MRD2 current) of every logged setpoint pair and (state, reason) of every
    CTRL_Interlock frame, decoded with the DBC."""
    from io_adapters.can import FrameCodec

    codec = FrameCodec()
    cur, ilk = {0x20: [], 0x21: []}, []
    for msg in can.LogReader(str(path)):
        if msg.arbitration_id in cur:
            cur[msg.arbitration_id].append(codec.by_id[msg.arbitration_id].message.decode(bytes(msg.data))["Current"])
        elif msg.arbitration_id == 0x10:
            v = codec.by_id[0x10].message.decode(bytes(msg.data), decode_choices=False)
            ilk.append((v["State"], v["Reason"]))
    return cur[0x20], cur[0x21], ilk


@pytest.mark.parametrize("suffix", FORMATS)
def test_a_replayed_demo_log_reproduces_every_setpoint_and_interlock_frame_of_the_live_run(demo_logs, suffix):
    path, live = demo_logs[suffix]
    doc = run_replay(load_config(None), path)
    cmp_ = doc["comparison"]
    i1, i2, ilk = _setpoints(path)
    cycles = live["demo"]["cycles"]
    # the live run's own frames are all in the log: one setpoint pair per period (+ the fail-safe at stop)
    assert len(i1) == len(i2) == cycles + 1 and len(ilk) > cycles // 5
    assert max(i1) > 0.5 and max(i2) > 0.5   # the law was working, not holding zero
    assert cmp_["frames"]["MRD1_Setpoint"] == {"logged": cycles + 1, "replayed": cycles + 1}
    assert cmp_["frames"]["CTRL_Interlock"] == {"logged": len(ilk), "replayed": len(ilk)}
    assert cmp_["count_mismatch"] == []
    assert cmp_["max_abs_dI_A"] == {"coil1": 0.0, "coil2": 0.0}
    assert cmp_["current_mismatches"] == 0 and cmp_["interlock_mismatches"] == 0
    assert cmp_["heartbeat_mismatches"] == 0 and cmp_["frames"]["CTRL_Heartbeat"]["logged"] > 0
    assert cmp_["frames_compared"] >= 2 * (cycles + 1) + len(ilk)
    assert doc["cycles"] == cycles and doc["interlock"]["state"] == live["demo"]["interlock"]["state"]
    assert doc["log"]["unknown_ids"] == 0


def test_replay_json_has_every_key_of_demo_json_plus_the_comparison(demo_logs, capsys):
    path, live = demo_logs[".log"]
    assert main(["replay", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert set(live) <= set(doc) and set(doc) - set(live) == {"replay"}
    assert set(doc["demo"]) == set(live["demo"]) and set(doc["loop"]) == set(live["loop"])
    assert doc["replay"]["comparison"]["interlock_mismatches"] == 0


def test_a_replay_with_other_current_limits_reports_the_current_differences(demo_logs):
    path, _ = demo_logs[".log"]
    cfg = load_config(None).with_overrides({"actuator.Imax": 0.5})
    cmp_ = run_replay(cfg, path)["comparison"]
    assert cmp_["current_mismatches"] > 0
    assert cmp_["max_abs_dI_A"]["coil1"] > 0.4 and cmp_["first_current_mismatch"] is not None


def test_unknown_ids_in_a_log_are_counted_and_skipped(demo_logs, tmp_path):
    path, _ = demo_logs[".log"]
    lines = Path(path).read_text().splitlines()
    chan = lines[0].split()[1]
    extra = [f"(0.000500) {chan} 7AB#0102 R", f"(0.000600) {chan} 1ABCDEF0#00 R"]
    p = tmp_path / "extra.log"
    p.write_text("\n".join(lines[:3] + extra + lines[3:]) + "\n")
    doc = run_replay(load_config(None), p)
    assert doc["log"]["unknown_ids"] == 2 and doc["log"]["unknown_by_id"] == {"0x7AB": 1, "0x1ABCDEF0": 1}
    assert doc["comparison"]["current_mismatches"] == 0 and doc["comparison"]["interlock_mismatches"] == 0


def _bad(tmp_path, name, text=None, data=None):
    p = tmp_path / name
    if text is not None:
        p.write_text(text)
    if data is not None:
        p.write_bytes(data)
    return p


@pytest.mark.parametrize("make, needle", [
    (lambda tp, log: tp / "missing.log", "no such CAN log file"),
    (lambda tp, log: _bad(tp, "trip.xyz", text="x"), "unknown CAN log format '.xyz'"),
    (lambda tp, log: _bad(tp, "garbage.log", text="hello world\n"), "frame 1: unreadable"),
    (lambda tp, log: _bad(tp, "garbage.blf", data=b"not a blf" * 20), "cannot open the CAN log"),
    (lambda tp, log: _bad(tp, "empty.log", text=""), "no sensor frames"),
])
def test_an_unusable_file_is_a_one_line_error_with_status_2(demo_logs, tmp_path, capsys, make, needle):
    p = make(tmp_path, demo_logs[".log"][0])
    assert main(["replay", str(p)]) == 2
    err = capsys.readouterr().err
    assert str(p) in err and needle in err and "Traceback" not in err


def test_a_frame_with_the_wrong_dlc_is_an_error_naming_the_file_and_frame_number(demo_logs, tmp_path, capsys):
    lines = Path(demo_logs[".log"][0]).read_text().splitlines()
    chan = lines[0].split()[1]
    lines.insert(4, f"(0.000000) {chan} 100#F0006C R")   # LC1_Tension with 3 of its 5 bytes
    p = _bad(tmp_path, "dlc.log", text="\n".join(lines) + "\n")
    assert main(["replay", str(p)]) == 2
    err = capsys.readouterr().err
    assert f"{p}: frame 5: LC1_Tension (ID 0x100) has DLC 3" in err and "allows 5" in err


@pytest.mark.parametrize("suffix", (".log", ".asc"))
def test_a_text_log_cut_in_the_middle_of_a_frame_is_an_error_naming_the_frame(demo_logs, tmp_path, suffix):
    src = Path(demo_logs[suffix][0]).read_text()
    cut = src[:len(src) // 2]
    cut = cut[:cut.rindex("\n") + 1] + src[len(cut[:cut.rindex("\n") + 1]):].split("\n", 1)[0][:-12]
    p = _bad(tmp_path, f"cut{suffix}", text=cut)
    with pytest.raises(ReplayError, match=rf"{p.name}: frame \d+: "):
        run_replay(load_config(None), p)


def test_a_truncated_blf_log_is_an_error_and_not_a_shorter_trip(demo_logs, tmp_path):
    data = Path(demo_logs[".blf"][0]).read_bytes()
    p = _bad(tmp_path, "cut.blf", data=data[:len(data) // 2])
    with pytest.raises(ReplayError, match=r"cut\.blf: truncated: .* unreadable after frame \d+"):
        run_replay(load_config(None), p)


def test_replay_out_writes_the_figures_of_hoistctl_plot(demo_logs, tmp_path, capsys):
    assert main(["replay", str(demo_logs[".log"][0]), "--out", str(tmp_path / "fig")]) == 0
    names = {f.name for f in (tmp_path / "fig").iterdir()}
    assert {"eta.png", "tensions.png", "currents.png", "forces.png", "interlock.png", "replay.mcap"} <= names


def test_a_replay_with_a_wider_warning_band_reports_the_interlock_differences(demo_logs):
    path, _ = demo_logs[".log"]
    cfg = load_config(None).with_overrides({"interlock.warn_margin": 0.09})
    cmp_ = run_replay(cfg, path)["comparison"]
    assert cmp_["interlock_mismatches"] > 0 and cmp_["first_interlock_mismatch"]["logged"][0] == 0


def test_a_timestamp_going_backwards_is_an_error_naming_the_frame(demo_logs, tmp_path):
    lines = Path(demo_logs[".log"][0]).read_text().splitlines()
    chan = lines[0].split()[1]
    lines.insert(30, f"(0.000000) {chan} 7AB#00 R")
    p = _bad(tmp_path, "back.log", text="\n".join(lines) + "\n")
    with pytest.raises(ReplayError, match=r"back\.log: frame 31: timestamp 0\.000000 s is before"):
        run_replay(load_config(None), p)


def test_the_log_queue_drops_and_counts_frames_when_full_instead_of_waiting():
    import queue

    from io_adapters.can.buslog import _QueueListener

    q = queue.Queue(maxsize=2)
    listener = _QueueListener(q)
    for i in range(5):
        listener.on_message_received(can.Message(arbitration_id=i))
    assert (listener.received, listener.dropped, q.qsize()) == (5, 3, 2)


def test_plant_can_log_writes_every_frame_the_plant_sent(tmp_path, capsys):
    import uuid

    p = tmp_path / "plant.asc"
    assert main(["plant", "--seconds", "0.1", "--channel", f"t-{uuid.uuid4().hex[:8]}", "--can-log", str(p)]) == 0
    lg = json.loads(capsys.readouterr().out)["can_log"]
    frames = list(can.LogReader(str(p)))
    assert lg["dropped"] == 0 and lg["written"] == lg["frames"] == len(frames) > 0
    assert {m.arbitration_id for m in frames} >= {0x100, 0x101, 0x110, 0x111, 0x120}


@pytest.mark.parametrize("cmd", (["demo", "--fast", "--seconds", "0.1"], ["plant", "--seconds", "0.1"], ["run"]))
def test_can_log_with_an_unknown_format_is_refused_before_anything_runs(cmd, tmp_path, capsys):
    assert main(cmd + ["--can-log", str(tmp_path / "bus.xyz")]) == 2
    assert "unknown log format '.xyz'" in capsys.readouterr().err


@pytest.mark.parametrize("suffix", FORMATS)
def test_a_private_channel_whose_name_ends_in_many_digits_is_logged_frame_by_frame(tmp_path, suffix):
    # the demo names its channel "<can.channel>-<8 hex digits>"; BLF keeps a channel number parsed from the
    # name's trailing digits in 16 bits, so a suffix such as "5f123456" used to make every frame unwritable
    from io_adapters.can import open_bus
    from io_adapters.can.buslog import BusLogger

    channel = "vcan0-5f123456"
    path = tmp_path / f"digits{suffix}"
    log = BusLogger(path, "inproc", channel)
    tx = open_bus("inproc", channel, 500000)
    try:
        for i in range(50):
            tx.send(can.Message(arbitration_id=0x100 + i % 3, is_extended_id=False, data=bytes([i, 1, 2, 3])))
    finally:
        log.close()
        tx.shutdown()
    st = log.stats()
    assert (st["written"], st["write_errors"]) == (50, 0), st
    assert [bytes(m.data)[0] for m in can.LogReader(str(path))] == list(range(50))
