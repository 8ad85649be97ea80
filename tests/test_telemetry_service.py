"""Telemetry end to end between processes on loopback: `hoistctl demo` publishing in a subprocess,
subscribers in the test, `hoistctl record` / `monitor` / `plot` as subprocesses."""
from __future__ import annotations

import json
import queue
import signal
import threading

import pytest
import zenoh

from controller.ops.telemetry_client import SeqTracker, TelemetryClient, tool_reconnect
from io_adapters.telemetry import zenoh_config
from controller.config import load_config

from tests.telemetry_helpers import TIMEOUT, Lines, free_port, hoistctl, write_config

SITE, UNIT = "demo-site", "hoist1"


def demo(cfg_path, seconds: float, *extra: str):
    # no rest before the trip (--idle 0): the figures below count the trip's periods only
    return hoistctl("demo", "--config", str(cfg_path), "--seconds", str(seconds), "--idle", "0", "--quiet", "--json",
                    *extra)


def finish(proc, timeout: float = TIMEOUT) -> dict:
    """The last JSON line of a finished `hoistctl demo`."""
    out, err = proc.communicate(timeout=timeout)
    assert proc.returncode in (0, 3), err
    doc = json.loads(out.strip().splitlines()[-1])
    # a real-time run: exit 3 (verdict FAIL) only for what a starved loop on a shared machine latches;
    # the telemetry figures these tests check do not depend on the verdict
    assert (proc.returncode == 0) == (doc["verdict"] == "PASS")
    if proc.returncode == 3:
        # a stall longer than the drivers' setpoint timeout is reported by the drivers (driver_fault)
        assert doc["interlock"]["worst_reason"] in ("overrun_burst", "driver_fault"), doc["failures"]
        assert doc["loop"]["overruns"] > 0, doc["failures"]
    return doc


def client_cfg(port: int):
    return tool_reconnect(zenoh_config("peer", connect=[f"tcp/127.0.0.1:{port}"]))


def test_demo_process_publishes_state_events_and_status_that_a_subscriber_process_receives(tmp_path):
    port = free_port()
    cfgp = write_config(tmp_path, port)
    states: queue.Queue = queue.Queue()
    events: queue.Queue = queue.Queue()
    alive: queue.Queue = queue.Queue()
    client = TelemetryClient(client_cfg(port), SITE, UNIT, on_state=lambda st, d, rx: states.put(st),
                             on_event=lambda ev, d, rx: events.put(ev), on_alive=lambda a, rx: alive.put(a))
    proc = demo(cfgp, 4)
    try:
        assert alive.get(timeout=TIMEOUT) is True
        first = states.get(timeout=TIMEOUT)   # the loop is running now
        status = client.query_status(5.0)
        tracker = SeqTracker()
        tracker.add(first["seq"])
        got = [first]
        while True:
            ev = events.get(timeout=TIMEOUT)
            if ev["kind"] == "service_stopping":
                break
        while not states.empty():
            got.append(states.get_nowait())
        for st in got[1:]:
            tracker.add(st["seq"])
        assert alive.get(timeout=TIMEOUT) is False, "liveliness token must go away when the demo stops"
        doc = finish(proc)
    finally:
        client.close()
        if proc.poll() is None:
            proc.kill()
    cfg = load_config(cfgp)
    assert status is not None
    app = status["app"]
    assert app["lifecycle"] == "ACTIVE" and app["config_hash"] == cfg.hash == doc["demo"]["config_hash"]
    assert set(app) >= {"interlock", "uptime_s", "loop", "faults", "telemetry"}
    assert set(app["loop"]["step"]) >= {"p50_us", "p99_us", "max_us"}
    assert status["state_format"] == "protobuf;hoist.v1.State"
    # samples while the subscriber was attached: in order, none lost, physically plausible
    assert tracker.received > 500 and tracker.lost == 0 and tracker.restarts == 0
    last = got[-1]
    assert last["eta_max"] == cfg["safety"]["eta_max"]
    assert 1e5 < last["T1"] < 5e5 and 1e5 < last["T2"] < 5e5
    assert abs(last["eta"] - (last["T1"] - last["T2"]) / (last["T1"] + last["T2"])) < 1e-12
    assert last["Dmin"] <= last["Fd_projected"] <= last["Dmax"]
    assert 0.0 <= last["I1_cmd"] <= cfg["actuator"]["Imax"]
    tel = doc["demo"]["telemetry"]
    # one sample per loop cycle: the run is 2000 periods of the plant, a period an overrun skipped has no cycle
    assert doc["demo"]["periods"] == 2000
    assert tel["dropped_slot"] == 0 and tel["put_errors"] == 0
    assert tel["published"] == tel["submitted"] == doc["demo"]["cycles"] > 1900


def test_with_no_subscriber_the_demo_publishes_everything_and_a_slow_subscriber_does_not_slow_the_loop(tmp_path):
    port = free_port()
    cfgp = write_config(tmp_path, port)
    alone = finish(demo(cfgp, 3))
    tel = alone["demo"]["telemetry"]
    assert alone["demo"]["periods"] == 1500
    assert tel["submitted"] == tel["published"] == alone["demo"]["cycles"] and tel["dropped_slot"] == 0

    # a subscriber that takes 50 ms per sample: its transport backs up, the state stream drops (DROP),
    # the control loop does not notice
    release = threading.Event()
    seen = []

    def slow(st, data, rx):
        seen.append(st["seq"])
        release.wait(0.05)   # the deliberate slowness under test, not synchronisation
    alive: queue.Queue = queue.Queue()
    client = TelemetryClient(client_cfg(port), SITE, UNIT, on_state=slow, on_alive=lambda a, rx: alive.put(a))
    try:
        proc = demo(cfgp, 3)
        assert alive.get(timeout=TIMEOUT) is True
        slowed = finish(proc)
    finally:
        release.set()
        client.close()
    # the run ends after its periods, as planned, not because the loop ran out of cycles
    assert slowed["demo"]["stop_reason"] == "stop_requested" and slowed["demo"]["periods"] == 1500
    p99_alone, p99_slow = alone["loop"]["step_p99_us"], slowed["loop"]["step_p99_us"]
    print(f"step p99 without / with a slow subscriber: {p99_alone:.0f} / {p99_slow:.0f} us; subscriber got "
          f"{len(seen)} of {slowed['demo']['telemetry']['published']} published")
    # generous: the machine is shared (single stalls of 100+ ms happen without any subscriber, so no
    # assertion on the maximum); a loop held up by the subscriber would move the p99 by tens of ms
    assert p99_slow <= 2.0 * p99_alone + 2000.0, (p99_alone, p99_slow)
    assert len(seen) < slowed["demo"]["telemetry"]["published"] / 2, "the subscriber was not actually slow"


def test_recorder_sees_no_sequence_gaps_at_the_default_rate_and_plot_writes_the_pngs(tmp_path):
    from mcap.reader import make_reader

    from controller.ops.plot_recording import read_recording
    from io_adapters.telemetry.schema import STATE_FIELD_SPECS

    port = free_port()
    cfgp = write_config(tmp_path, port)
    out = tmp_path / "rec.mcap"
    rec = hoistctl("record", "--config", str(cfgp), "--connect", f"tcp/127.0.0.1:{port}", "--out", str(out),
                   "--quiet")
    lines = Lines(rec)
    proc = demo(cfgp, 4)
    doc = finish(proc)
    rec.send_signal(signal.SIGINT)
    rec.wait(TIMEOUT)
    lines.join()
    assert rec.returncode == 0, rec.stderr.read()
    summary = lines.all[-1]
    st = summary["state"]
    assert st["received"] > 1000 and st["lost"] == 0 and st["restarts"] == 0, st
    assert [a["alive"] for a in summary["alive_history"]] == [True, False]
    # the file: protobuf schema embedded (Foxglove decodes from it), events as JSON with JSON Schema
    with open(out, "rb") as f:
        r = make_reader(f)
        summ = r.get_summary()
        schemas = {s.name: s for s in summ.schemas.values()}
        assert schemas["hoist.v1.State"].encoding == "protobuf"
        from google.protobuf import descriptor_pb2
        fds = descriptor_pb2.FileDescriptorSet.FromString(schemas["hoist.v1.State"].data)
        fields = [(f.name, f.number) for f in fds.file[0].message_type[0].field]
        assert fields == [(n, i) for n, i, _ in STATE_FIELD_SPECS]
        assert schemas["hoist.v1.Event"].encoding == "jsonschema"
        topics = {c.topic: c.message_encoding for c in summ.channels.values()}
        assert topics[f"hoist/@v1/{SITE}/{UNIT}/telemetry/state"] == "protobuf"
    data = read_recording(out)
    seqs = data["state"]["seq"]
    assert len(seqs) == st["received"] and (seqs[1:] - seqs[:-1] == 1).all()
    assert any(e["kind"] == "service_stopping" for _, e in data["events"])
    assert doc["demo"]["telemetry"]["dropped_slot"] == 0

    plot = hoistctl("plot", str(out), "--out", str(tmp_path / "plots"))
    pout, perr = plot.communicate(timeout=TIMEOUT)
    assert plot.returncode == 0, perr
    pdoc = json.loads(pout.strip().splitlines()[-1])
    names = sorted(p.rsplit("/", 1)[-1] for p in pdoc["files"])
    assert names == ["currents.png", "eta.png", "forces.png", "interlock.png", "tensions.png"]
    for p in pdoc["files"]:
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"


def test_monitor_and_recorder_survive_the_service_restarting(tmp_path):
    port = free_port()
    cfgp = write_config(tmp_path, port)
    ep = f"tcp/127.0.0.1:{port}"
    out = tmp_path / "restart.mcap"
    mon = hoistctl("monitor", "--config", str(cfgp), "--connect", ep, "--json", "--interval", "0.5")
    rec = hoistctl("record", "--config", str(cfgp), "--connect", ep, "--out", str(out), "--quiet")
    mlines, rlines = Lines(mon), Lines(rec)
    try:
        for run in range(2):
            proc = demo(cfgp, 2)
            mlines.wait_for(lambda o: o.get("type") == "alive" and o["alive"] is True)
            mlines.wait_for(lambda o: o.get("type") == "alive" and o["alive"] is False)
            finish(proc)
        snap = mlines.wait_for(lambda o: o.get("type") == "snapshot" and o["samples"]["received"] > 0)
    finally:
        for p in (mon, rec):
            p.send_signal(signal.SIGINT)
        for p in (mon, rec):
            p.wait(TIMEOUT)
    mlines.join()
    rlines.join()
    assert mon.returncode == 0 and rec.returncode == 0
    msum = mlines.all[-1]
    assert msum["type"] == "summary"
    assert [a["alive"] for a in msum["alive_history"]] == [True, False, True, False]
    assert msum["samples"]["restarts"] == 1 and len(msum["samples"]["segments"]) == 2
    assert snap["state"]["interlock"] in ("OK", "WARN", "TRIP", "FAULT")
    rsum = rlines.all[-1]
    assert [a["alive"] for a in rsum["alive_history"]] == [True, False, True, False]
    segs = rsum["state"]["segments"]
    assert len(segs) == 2 and all(s["received"] > 200 and s["lost"] == 0 for s in segs), segs


def test_monitor_once_reports_no_data_with_exit_status_1_when_nobody_publishes(tmp_path):
    port = free_port()
    cfgp = write_config(tmp_path, port)
    mon = hoistctl("monitor", "--config", str(cfgp), "--connect", f"tcp/127.0.0.1:{port}", "--once",
                   "--timeout", "1")
    out, err = mon.communicate(timeout=TIMEOUT)
    assert mon.returncode == 1
    doc = json.loads(out.strip().splitlines()[-1])
    assert "no state sample" in doc["error"] and doc["alive"] is None


def test_monitor_rejects_a_bad_endpoint_naming_it(tmp_path):
    mon = hoistctl("monitor", "--connect", "udp/127.0.0.1:7447", "--once")
    out, err = mon.communicate(timeout=TIMEOUT)
    assert mon.returncode == 2 and "'udp/127.0.0.1:7447'" in err


@pytest.mark.parametrize("bad", [["tcp/10.0.0.5:7447"], ["udp/127.0.0.1:7447"]])
def test_hoistctl_run_refuses_a_bad_telemetry_endpoint_before_starting(tmp_path, bad):
    from controller.service.telemetry_tap import zenoh_config_from

    cfg = load_config().with_overrides({"telemetry.listen": bad})
    with pytest.raises(ValueError, match=bad[0].replace(".", r"\.")):
        zenoh_config_from(cfg["telemetry"])


def test_demo_keeps_running_without_telemetry_when_the_port_is_taken(tmp_path):
    port = free_port()
    cfgp = write_config(tmp_path, port)
    blocker = zenoh.open(zenoh_config("peer", listen=[f"tcp/127.0.0.1:{port}"]))
    try:
        proc = demo(cfgp, 1)
        out, err = proc.communicate(timeout=TIMEOUT)
    finally:
        blocker.close()
    assert proc.returncode == 0, err
    assert "telemetry disabled" in err and f"127.0.0.1:{port}" in err
    doc = json.loads(out.strip().splitlines()[-1])
    assert doc["demo"]["telemetry"] is None and doc["demo"]["periods"] == 500


def test_hoistctl_run_forwards_its_event_log_to_the_events_channel_and_withdraws_liveliness_on_sigterm(tmp_path):
    port = free_port()
    cfgp = write_config(tmp_path, port, event_log=True)
    states: queue.Queue = queue.Queue()
    events: queue.Queue = queue.Queue()
    alive: queue.Queue = queue.Queue()
    client = TelemetryClient(client_cfg(port), SITE, UNIT, on_state=lambda st, d, rx: states.put(st),
                             on_event=lambda ev, d, rx: events.put(ev), on_alive=lambda a, rx: alive.put(a))
    proc = hoistctl("run", "--config", str(cfgp))
    try:
        assert alive.get(timeout=TIMEOUT) is True
        st = states.get(timeout=TIMEOUT)            # the loop runs (no plant on the bus: inputs stale)
        assert st["interlock_state"] == 4           # STARTUP: never armed (reason input_stale), not a FAULT
        proc.send_signal(signal.SIGUSR1)            # operator acknowledgement -> an "ack" record in the log
        while True:
            ev = events.get(timeout=TIMEOUT)
            if ev["kind"] == "ack":
                break
        assert "log_seq" in ev and ev["ack"] in ("accepted", "refused")   # forwarded from the event log
        proc.send_signal(signal.SIGTERM)
        assert alive.get(timeout=TIMEOUT) is False
        out, err = proc.communicate(timeout=TIMEOUT)
        # the event log's stop record (written by the fail-safe at stop) was published before the close
        while True:
            stop = events.get(timeout=TIMEOUT)
            if stop["kind"] == "stop":
                break
    finally:
        client.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    log = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert any(r["kind"] == "ack" and r["seq"] == ev["log_seq"] for r in log)
    assert log[-1]["kind"] == "stop" and stop["log_seq"] == log[-1]["seq"]
