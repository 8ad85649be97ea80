"""Event log (controller/safety/events.py): durable per record, survives kill -9, bounded by rotation, never
blocks the producer; `hoistctl events` filters it."""
import json
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from controller.cli import main
from controller.safety.events import (ACK_REFUSED, EV_ACK, EV_TRANSITION, EventLog, log_files, parse_since, read_events)
from controller.safety.interlock import FAULT, OK, R_ETA_LIMIT, R_INPUT_STALE, TRIP
from tests.config_copies import with_absolute_table

ROOT = Path(__file__).resolve().parent.parent

WRITER = r"""
import sys
from controller.safety.events import EventLog, EV_TRANSITION
log = EventLog(sys.argv[1], poll_s=0.001)
def said(rec):                       # sinks run after the record is written and fsynced
    sys.stdout.write(f"{rec['seq']}\n"); sys.stdout.flush()
log.add_sink(said)
log.start()
i = 0
while True:                          # the parent kills us mid-stream
    i += 1
    while not log.emit(EV_TRANSITION, i * 0.002, i % 4, i % 24, eta=0.001 * (i % 100)):
        pass                         # ring full: wait for the writer (test producer only)
"""


def test_every_record_reported_durable_survives_kill_9_and_a_torn_tail_is_skipped(tmp_path):
    path = tmp_path / "events.jsonl"
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(path)], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                         env=dict(os.environ, PYTHONPATH=str(ROOT)))
    durable = 0
    try:
        for line in p.stdout:          # blocks on the child's pipe; no sleeps
            durable = int(line)
            if durable >= 300:
                break
        p.send_signal(signal.SIGKILL)
        p.wait(timeout=30)
    finally:
        if p.poll() is None:
            p.kill()
    assert p.returncode == -signal.SIGKILL
    stats = {}
    recs = list(read_events(path, stats))
    seqs = [r["seq"] for r in recs]
    assert seqs == list(range(1, len(seqs) + 1)) and len(seqs) >= durable >= 300
    assert stats["torn"] <= 1
    # a record torn by a power loss mid-write: the reader skips it, the log stays appendable
    with open(path, "ab") as f:
        f.write(b'{"seq": 99999, "t": 1.0, "st')
    stats = {}
    assert [r["seq"] for r in read_events(path, stats)] == seqs and stats["torn"] >= 1
    log = EventLog(path, poll_s=0.001).start()
    log.emit(EV_TRANSITION, 1.0, OK, 0)
    log.close()
    assert list(read_events(path))[-1]["seq"] == len(seqs) + 1


def test_the_log_is_bounded_by_rotation_and_keeps_the_newest_records(tmp_path):
    path = tmp_path / "ev.jsonl"
    log = EventLog(path, max_bytes=4096, keep_files=3, queue_len=4096)
    log.start()
    for i in range(400):
        assert log.emit(EV_TRANSITION, i * 0.002, TRIP, R_ETA_LIMIT, eta=0.1, T1=2e5, T2=1.6e5)
    log.close()
    files = log_files(path)
    assert [f.name for f in files] == ["ev.jsonl.3", "ev.jsonl.2", "ev.jsonl.1", "ev.jsonl"]
    assert all(f.stat().st_size <= 4096 for f in files)
    seqs = [r["seq"] for r in read_events(path)]
    assert seqs == list(range(seqs[0], 401)) and seqs[0] > 1 and log.rotations >= 3


def test_a_full_ring_drops_and_counts_instead_of_blocking_the_loop(tmp_path):
    log = EventLog(tmp_path / "ev.jsonl", queue_len=8)   # not started: nobody drains
    ok = [log.emit(EV_TRANSITION, i, FAULT, R_INPUT_STALE) for i in range(20)]
    assert ok == [True] * 8 + [False] * 12 and log.dropped == 12 and log.pending == 8


def test_flush_returns_once_every_queued_event_is_on_disk_and_with_the_sinks_or_after_its_timeout(tmp_path):
    got = []
    gate = threading.Event()
    log = EventLog(tmp_path / "ev.jsonl", poll_s=0.001)
    log.add_sink(lambda r: (gate.wait(10.0), got.append(r["t"])))   # a sink the test holds up
    log.start()
    try:
        for i in range(3):
            log.emit(EV_TRANSITION, float(i), FAULT, R_INPUT_STALE)
        assert log.flush(timeout_s=0.05) is False        # the writer is held in the sink
        gate.set()
        assert log.flush(timeout_s=10.0) is True and got == [0.0, 1.0, 2.0]
        assert [r["t"] for r in read_events(tmp_path / "ev.jsonl")] == [0.0, 1.0, 2.0]
        assert log.flush(timeout_s=0.0) is True           # nothing new queued: immediate
    finally:
        gate.set()
        log.close()


def test_records_carry_state_reason_values_and_acknowledgement_and_reach_every_sink(tmp_path):
    got = []
    done = threading.Event()
    log = EventLog(tmp_path / "ev.jsonl", poll_s=0.001, config_hash="abc123")
    log.add_sink(lambda r: (got.append(r), done.set() if len(got) == 2 else None))
    log.add_sink(lambda r: 1 / 0)        # a failing sink is counted, never fatal
    log.start()
    log.emit(EV_TRANSITION, 1.5, TRIP, R_ETA_LIMIT, eta=0.1012, eta_pred=0.1030, T1=2.1e5, T2=1.7e5, I1=0.5, I2=1.2,
             nis=3.0)
    log.emit(EV_ACK, 1.6, TRIP, R_ETA_LIMIT, eta=0.1012, ack=ACK_REFUSED)
    assert done.wait(10.0)
    log.close()
    r = got[0]
    assert (r["kind"], r["state"], r["reason"], r["code"], r["ack"]) == ("transition", "TRIP", "eta_limit", 2, None)
    assert r["values"]["eta"] == pytest.approx(0.1012) and r["values"]["T2"] == 1.7e5 and r["config_hash"] == "abc123"
    assert got[1]["ack"] == "refused" and got[1]["values"]["T1"] is None
    assert log.sink_errors == 2 and list(read_events(tmp_path / "ev.jsonl")) == got


def test_hoistctl_events_filters_by_state_reason_and_time(tmp_path, capsys):
    path = tmp_path / "ev.jsonl"
    log = EventLog(path).start()
    log.emit(EV_TRANSITION, 1.0, FAULT, R_INPUT_STALE)
    log.emit(EV_TRANSITION, 2.0, TRIP, R_ETA_LIMIT)
    log.emit(EV_TRANSITION, 3.0, OK, 0)
    log.close()
    assert main(["events", "--log", str(path), "--json", "--state", "trip"]) == 0
    out = [json.loads(x) for x in capsys.readouterr().out.splitlines()]
    assert [r["reason"] for r in out] == ["eta_limit"]
    assert main(["events", "--log", str(path), "--json", "--reason", "3"]) == 0
    assert [json.loads(x)["state"] for x in capsys.readouterr().out.splitlines()] == ["FAULT"]
    assert main(["events", "--log", str(path), "--since", "2000-01-01T00:00:00Z"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 3
    assert main(["events", "--log", str(path), "--since", "2999-01-01"]) == 0
    assert capsys.readouterr().out == ""
    assert main(["events", "--log", str(path), "--reason", "nope"]) == 2
    assert "unknown reason 'nope'" in capsys.readouterr().err
    assert main(["events", "--log", str(path), "--state", "BAD"]) == 2
    assert "--state 'BAD': allowed OK, WARN, TRIP, FAULT, STARTUP" in capsys.readouterr().err
    with pytest.raises(ValueError, match="ISO 8601"):
        parse_since("yesterday")


def test_hoistctl_ack_reaches_a_running_service_and_is_refused_while_the_cause_persists(tmp_path):
    """`hoistctl run` without a plant on its bus stays in the start-up FAULT (inputs never received):
    the acknowledgement is served by the loop, refused and logged; SIGTERM then logs the stop."""
    import socket

    log = tmp_path / "events.jsonl"
    text = (ROOT / "config" / "hoist.toml").read_text()
    for old, new in (("rt_priority    = { value = 45,", "rt_priority    = { value = 0,"),
                     ("rt_lock_memory = { value = true,", "rt_lock_memory = { value = false,"),
                     ('log_path   = { value = "/var/lib/hoistctl/events.jsonl",', f'log_path   = {{ value = "{log}",'),
                     ('enabled   = { value = true, unit = "-", source = "decision: operators watch',
                      'enabled   = { value = false, unit = "-", source = "decision: operators watch')):
        assert text.count(old) == 1, f"config/hoist.toml no longer has {old!r}: the test would run a different service"
        text = text.replace(old, new)
    cfg = tmp_path / "svc.toml"
    cfg.write_text(with_absolute_table(text))
    sock_path = str(tmp_path / "notify.sock")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(sock_path)
    rx.settimeout(120.0)
    env = dict(os.environ, NOTIFY_SOCKET=sock_path, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "controller.cli", "run", "--config", str(cfg)], cwd=ROOT, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        while b"READY=1" not in rx.recv(4096):   # the SIGUSR1 handler is installed before READY
            pass
        r = subprocess.run([sys.executable, "-m", "controller.cli", "ack", "--config", str(cfg), "--pid", str(p.pid),
                            "--wait", "60"], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120)
        assert r.returncode == 3, r.stderr           # refused
        assert "ack refused" in r.stdout and "STARTUP input_stale" in r.stdout   # the reason names what blocks arming
        p.send_signal(signal.SIGTERM)
        p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
        rx.close()
    assert p.returncode == 0
    kinds = [(x["kind"], x["ack"]) for x in read_events(log)]
    assert kinds[0] == ("start", None) and ("ack", "refused") in kinds and kinds[-1] == ("stop", None)
