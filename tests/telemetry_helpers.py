"""Shared helpers of the telemetry tests: free loopback ports, a configuration file with a private
telemetry endpoint, subprocess runners and line readers that wait on queues (no sleeps)."""
from __future__ import annotations

import json
import queue
import socket
import subprocess
import sys
import threading
from pathlib import Path

from controller.config import DEFAULT_CONFIG_PATH
from tests.config_copies import with_absolute_table

TIMEOUT = 60.0       # generous: a demo process needs several seconds to start on a loaded machine
DEFAULT_LISTEN = '["tcp/127.0.0.1:7447"]'


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def write_config(tmp_path: Path, port: int, name: str = "hoist.toml", event_log: bool = False) -> Path:
    """Copy of config/hoist.toml whose [telemetry] listens on tcp/127.0.0.1:<port> (and, with
    ``event_log``, whose event log is written under tmp_path)."""
    text = DEFAULT_CONFIG_PATH.read_text()
    assert text.count(DEFAULT_LISTEN) == 1, "config/hoist.toml: [telemetry] listen default changed"
    text = text.replace(DEFAULT_LISTEN, f'["tcp/127.0.0.1:{port}"]')
    if event_log:
        import re

        text, n = re.subn(r'(\nlog_path\s*=\s*\{\s*value\s*=\s*)"[^"]*"', rf'\1"{tmp_path / "events.jsonl"}"', text)
        assert n == 1, "config/hoist.toml: [events] log_path not found"
    p = tmp_path / name
    p.write_text(with_absolute_table(text))
    return p


def hoistctl(*args: str, **kw) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "controller.cli", *args], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, **kw)


class Lines:
    """Reads a process's stdout on a thread into a queue of parsed JSON lines."""

    def __init__(self, proc: subprocess.Popen) -> None:
        self.q: queue.Queue = queue.Queue()
        self.all: list = []
        self._t = threading.Thread(target=self._run, args=(proc,), daemon=True)
        self._t.start()

    def _run(self, proc) -> None:
        for line in proc.stdout:
            line = line.strip()
            if not line:
                continue
            try:
                obj = json.loads(line)
            except ValueError:
                obj = {"type": "text", "text": line}
            self.all.append(obj)
            self.q.put(obj)

    def wait_for(self, pred, timeout: float = TIMEOUT):
        """First line satisfying ``pred`` (consumes lines before it); AssertionError on timeout."""
        import time

        end = time.monotonic() + timeout
        while True:
            left = end - time.monotonic()
            if left <= 0:
                raise AssertionError(f"no matching line within {timeout} s; got {self.all[-5:]}")
            try:
                obj = self.q.get(timeout=left)
            except queue.Empty:
                continue
            if pred(obj):
                return obj

    def join(self, timeout: float = TIMEOUT) -> None:
        self._t.join(timeout)
