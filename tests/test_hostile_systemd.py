"""Start-up under systemd: EXTEND_TIMEOUT_USEC while the kernels load, SCHED_RESET_ON_FORK on
every real-time thread, the machine-wide PM-QoS request only with real time on, and docs/deployment.md
stating the rt_priority config/hoist.toml has."""
from __future__ import annotations

import os
import re
import socket
import threading
from pathlib import Path

import pytest

from io_adapters.sd_notify import SdNotifier

pytestmark = pytest.mark.hostile

ROOT = Path(__file__).resolve().parent.parent


def test_keep_starting_sends_extend_timeout_with_a_status_until_stopped(tmp_path):
    path = str(tmp_path / "notify.sock")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(path)
    rx.settimeout(10.0)
    n = SdNotifier({"NOTIFY_SOCKET": path})
    ext = n.keep_starting(period_s=0.01, extend_s=5.0)
    got = [rx.recv(4096) for _ in range(4)]   # the first pair at once, the next after one period
    ext.stop()
    sent = ext.sent
    assert got[0] == b"EXTEND_TIMEOUT_USEC=5000000"
    assert got[1] == b"STATUS=starting: loading and compiling the control kernels" and got[2] == got[0]
    rx.setblocking(False)
    drained = 0
    try:
        while True:
            rx.recv(4096)
            drained += 1
    except BlockingIOError:
        pass
    assert 4 + drained == 2 * sent      # nothing after stop()
    rx.close()
    n.close()


def test_every_real_time_thread_is_sched_fifo_with_reset_on_fork(monkeypatch):
    from controller.runtime import RealtimeSetup
    from controller.runtime import rt_setup

    calls = []
    monkeypatch.setattr(os, "sched_setscheduler", lambda pid, policy, param: calls.append((pid, policy)))
    setup = RealtimeSetup(priority=10, lock_memory=False, timer_slack_ns=None, freeze_gc=False, dma_latency_us=None)
    rep = {s: (ok, d) for s, ok, d in setup.apply()}
    assert rep["sched_fifo"] == (True, "SCHED_FIFO|SCHED_RESET_ON_FORK priority 10")
    assert calls == [(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK)]
    calls.clear()
    release = threading.Event()
    helper = threading.Thread(target=release.wait, name="helper")
    helper.start()
    try:
        rt_setup.promote_helper_threads(5)
    finally:
        release.set()
        helper.join()
    assert (helper.native_id, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK) in calls and all(policy == os.SCHED_FIFO | os.SCHED_RESET_ON_FORK for _, policy in calls)


@pytest.mark.parametrize("rt_priority, dma", [(0, None), (45, 0)])
def test_cpu_dma_latency_is_requested_only_when_real_time_is_on(rt_priority, dma):
    from controller.config import load_config
    from controller.service.runner import realtime_setup

    cfg = load_config().with_overrides({"service.rt_priority": rt_priority})
    assert realtime_setup(cfg["service"]).dma_latency_us == dma


def test_the_deployment_guide_states_the_configured_rt_priority():
    from controller.config import load_config

    doc = (ROOT / "docs" / "deployment.md").read_text()
    stated = re.findall(r"`\[service\] rt_priority` in `config/hoist.toml` is (\d+)", doc)
    assert stated == [str(load_config()["service"]["rt_priority"])]
    assert "defaults to 80" not in doc
