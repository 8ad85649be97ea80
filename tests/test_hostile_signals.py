"""Hostile signals to `hoistctl run` (controller/service/signals.py): SIGUSR1 before the handler runs, SIGHUP
and SIGUSR2 at any time, a SIGUSR1 storm across SIGTERM, SIGTERM during start-up: the service never dies
of a signal; every terminating path writes the stop record and exits in order (0; with --stats-json 3 when
the run's verdict is FAIL, which it is here: no plant on the bus).

The service runs without a plant on its bus (it stays in the start-up FAULT); the test waits for
conditions (the blocked-signal mask in /proc, READY=1 on the notify socket, the process's exit), never
for a fixed time."""
from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from controller.safety.events import read_events
from tests.config_copies import with_absolute_table

pytestmark = pytest.mark.hostile

ROOT = Path(__file__).resolve().parent.parent


def _service_config(tmp_path: Path) -> Path:
    text = (ROOT / "config" / "hoist.toml").read_text()
    for old, new in (("rt_priority    = { value = 45,", "rt_priority    = { value = 0,"),
                     ("rt_lock_memory = { value = true,", "rt_lock_memory = { value = false,"),
                     ('"/var/lib/hoistctl/events.jsonl"', f'"{tmp_path / "events.jsonl"}"'),
                     ('enabled   = { value = true, unit = "-", source = "decision: operators watch',
                      'enabled   = { value = false, unit = "-", source = "decision: operators watch')):
        assert text.count(old) == 1, f"config/hoist.toml no longer has {old!r}: the test would run another service"
        text = text.replace(old, new)
    cfg = tmp_path / "svc.toml"
    cfg.write_text(with_absolute_table(text))
    return cfg


def _start(tmp_path: Path):
    sock_path = str(tmp_path / "notify.sock")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(sock_path)
    rx.settimeout(600.0)   # a cold numba cache compiles every kernel before READY=1
    env = dict(os.environ, NOTIFY_SOCKET=sock_path, PYTHONPATH=str(ROOT))
    p = subprocess.Popen([sys.executable, "-m", "controller.cli", "run", "--config", str(_service_config(tmp_path)),
                          "--stats-json"], cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    return p, rx


def _wait_usr1_blocked(p: subprocess.Popen, timeout_s: float = 60.0) -> None:
    """Until /proc/<pid>/status shows SIGUSR1 in the blocked mask of the main thread (hold_at_start ran)."""
    bit = 1 << (signal.SIGUSR1 - 1)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert p.poll() is None, f"the service died during start-up: rc {p.returncode}"
        try:
            status = Path(f"/proc/{p.pid}/status").read_text()
        except FileNotFoundError:
            continue
        blk = next(int(x.split()[1], 16) for x in status.splitlines() if x.startswith("SigBlk:"))
        if blk & bit:
            return
        time.sleep(0.001)   # polling a condition of another process, not timing it
    pytest.fail("SIGUSR1 was never blocked during start-up: a SIGUSR1 then would kill the service")


def _wait_ready(rx: socket.socket) -> list[bytes]:
    """The notifications up to and including READY=1."""
    got = [rx.recv(4096)]
    while b"READY=1" not in got[-1]:
        got.append(rx.recv(4096))
    return got


def _stats(out: str, p: subprocess.Popen | None = None, err: str = "") -> dict:
    docs = [x for x in out.splitlines() if x.startswith("{")]
    assert docs, f"no stats document (exit {None if p is None else p.returncode}): {err[-600:]}"
    return json.loads(docs[-1])


def test_no_signal_kills_the_service_and_a_usr1_storm_across_sigterm_ends_in_an_orderly_stop(tmp_path):
    p, rx = _start(tmp_path)
    storm_stop = threading.Event()

    def storm():
        while not storm_stop.is_set() and p.poll() is None:
            try:
                os.kill(p.pid, signal.SIGUSR1)
            except ProcessLookupError:
                return

    t = threading.Thread(target=storm)
    try:
        _wait_usr1_blocked(p)
        for s in (signal.SIGUSR1, signal.SIGHUP, signal.SIGUSR2):   # during start-up, before any handler of the loop
            os.kill(p.pid, s)
        before_ready = _wait_ready(rx)
        os.kill(p.pid, signal.SIGHUP)      # no reload: counted and ignored
        os.kill(p.pid, signal.SIGUSR2)
        t.start()                          # a SIGUSR1 storm, before, across and after SIGTERM
        os.kill(p.pid, signal.SIGTERM)
        out, err = p.communicate(timeout=120)
    finally:
        storm_stop.set()
        if t.is_alive():
            t.join()
        if p.poll() is None:
            p.kill()
        rx.close()
    doc = _stats(out, p, err)
    # the orderly exit: 0, or 3 when the run's verdict is FAIL (--stats-json; no plant here: inputs stale)
    assert p.returncode == (3 if doc["verdict"] == "FAIL" else 0), err[-2000:]
    recs = list(read_events(tmp_path / "events.jsonl"))
    assert recs[0]["kind"] == "start" and recs[-1]["kind"] == "stop"
    assert doc["events"]["lost"] == 0 and doc["events"]["degraded"] is False   # the log's losses are reported
    sig = doc["signals"]
    assert sig["ignored"] == {"SIGHUP": 2, "SIGUSR2": 2} and sig["acks_discarded"] == 1 and sig["stop"] == ["SIGTERM"]
    assert "SIGHUP does not reload" in err
    # systemd's TimeoutStartSec is extended from the first notification on, while the kernels load
    assert before_ready[0].startswith(b"EXTEND_TIMEOUT_USEC=30000000"), before_ready[:3]


def test_a_sigterm_during_start_up_ends_in_an_orderly_stop_with_status_0(tmp_path):
    p, rx = _start(tmp_path)
    try:
        _wait_usr1_blocked(p)
        os.kill(p.pid, signal.SIGTERM)     # long before READY=1 (imports, kernels)
        out, err = p.communicate(timeout=600)
    finally:
        if p.poll() is None:
            p.kill()
        rx.close()
    doc = _stats(out, p, err)
    assert p.returncode == (3 if doc["verdict"] == "FAIL" else 0), err[-2000:]   # orderly: 0, or 3 = verdict FAIL
    kinds = [r["kind"] for r in read_events(tmp_path / "events.jsonl")]
    assert kinds[0] == "start" and kinds[-1] == "stop"
    assert doc["signals"]["stop"] == ["SIGTERM"]
