"""`--can-log FILE`: every frame on a node's CAN bus written to a python-can log file, off the control loop.

A second bus handle (the tap) is opened on the node's interface and channel: on SocketCAN the kernel
loops every frame sent by the other sockets of the host back to it, on the ``virtual`` interface every
bus of the channel receives the others' frames. A python-can ``Notifier`` thread receives from the tap
and hands each frame to a bounded queue (never waiting: a full queue drops the frame and counts it); a
writer thread drains the queue into ``can.Logger(path)``, whose format follows the file extension
(candump ``.log``, ``.asc``, ``.blf``, ``.csv``, ``.trc``, ...; docs/replay.md). The control loop only
sends and receives on its own handle and never waits on the log.

The tap's own receive queue on ``virtual`` is unbounded: a bounded one, when full, would make the
*sender's* send fail, i.e. logging would disturb the control loop.
Not RT-safe (set-up and shutdown; the threads run beside the loop).
"""
from __future__ import annotations

import queue
import threading
from pathlib import Path

import can

from io_adapters.can.inproc import InProcessBus

__all__ = ["LOG_SUFFIXES", "check_log_path", "BusLogger"]

#: file extensions python-can's Logger writes (the format follows the extension)
LOG_SUFFIXES = (".log", ".asc", ".blf", ".csv", ".trc", ".txt", ".mf4", ".db")


def check_log_path(path: str | Path) -> Path:
    """The log file path, checked before any bus is opened: ValueError naming the path when the
    extension is not a python-can log format or the directory does not exist. Not RT-safe."""
    p = Path(path)
    suffix = "".join(p.suffixes[-2:]) if p.suffix == ".gz" else p.suffix
    base = suffix[:-3] if suffix.endswith(".gz") else suffix
    if base.lower() not in LOG_SUFFIXES:
        raise ValueError(f"--can-log {path}: unknown log format {suffix or '(no extension)'!r} "
                         f"(allowed: {', '.join(LOG_SUFFIXES)})")
    if not p.parent.is_dir():
        raise ValueError(f"--can-log {path}: directory {p.parent} does not exist")
    return p


class _QueueListener(can.Listener):
    """Notifier-thread side: put the frame on the bounded queue without waiting; count drops."""

    def __init__(self, q: queue.Queue) -> None:
        self.q = q
        self.received = 0
        self.dropped = 0
        self.rx_errors = 0

    def on_error(self, exc: Exception) -> None:
        self.rx_errors += 1   # the tap's recv failed (e.g. the bus went down): the notifier stops, counted

    def on_message_received(self, msg: can.Message) -> None:
        self.received += 1
        try:
            self.q.put_nowait(msg)
        except queue.Full:
            self.dropped += 1


class BusLogger:
    """Log every frame seen on (interface, channel) to ``path`` until ``close()``.

    ``open_raw(interface, channel)`` opens the tap (python-can bus); by default
    ``can.Bus(interface=..., channel=..., ignore_config=True)`` with an unbounded queue on ``virtual``
    (``InProcessBus`` on ``inproc``).
    ``stats()``: {"path", "frames", "dropped", "written", "write_errors", "last_error"}. A path, bus or
    file that cannot be used is a ValueError naming the path. ``close()`` stops the notifier, drains what the
    tap still holds, flushes and closes the file (idempotent). Not RT-safe."""

    def __init__(self, path: str | Path, interface: str, channel, queue_size: int = 65536, open_raw=None) -> None:
        self.path = check_log_path(path)
        kw = {"rx_queue_size": 0, "preserve_timestamps": False} if interface in ("virtual", "inproc") else {}
        try:
            if open_raw is not None:
                self.tap = open_raw(interface, channel)
            elif interface == "inproc":
                self.tap = InProcessBus(channel, **kw)
            else:
                self.tap = can.Bus(interface=interface, channel=channel, ignore_config=True, **kw)
        except Exception as exc:
            raise ValueError(f"--can-log {path}: cannot open a second handle on {interface}:{channel}: {exc}") from None
        try:
            self.writer = can.Logger(str(self.path))
        except Exception as exc:
            self.tap.shutdown()
            raise ValueError(f"--can-log {path}: cannot write the log: {exc}") from None
        self.q: queue.Queue = queue.Queue(maxsize=queue_size)
        self.listener = _QueueListener(self.q)
        self.written = 0
        self.write_errors = 0
        self.last_error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._drain, name="can-log-writer", daemon=True)
        self._thread.start()
        self.notifier = can.Notifier(self.tap, [self.listener], timeout=0.05)
        self._open = True

    def _drain(self) -> None:
        q, write = self.q, self.writer.on_message_received
        while not (self._stop.is_set() and q.empty()):
            try:
                msg = q.get(timeout=0.05)
            except queue.Empty:
                continue
            # BLF and ASC keep the channel as a number parsed from the trailing digits of its name (python-can
            # channel2int): a private channel such as "vcan0-5f123456" overflows BLF's 16-bit field and every
            # frame would fail to write. The log holds one bus, so its frames carry the writer's own channel.
            msg.channel = None
            try:
                write(msg)
            except Exception as exc:   # a frame the format cannot hold: counted, the log goes on
                self.write_errors += 1
                self.last_error = repr(exc)[:200]
                continue
            self.written += 1

    def close(self) -> None:
        if not self._open:
            return
        self._open = False
        # wait for the notifier thread to be out of recv (long on a starved machine): the tap is drained
        # below by this thread alone and shut down only after that, so no frame is lost or reordered
        self.notifier.stop(timeout=30.0)
        # frames already queued on the tap when the notifier stopped: the end of the run belongs in the log
        while True:
            try:
                msg = self.tap.recv(0.0)
            except Exception:
                break
            if msg is None:
                break
            self.listener.on_message_received(msg)
        self._stop.set()
        self._thread.join()
        self.writer.stop()
        self.tap.shutdown()

    def stats(self) -> dict:
        return {"path": str(self.path), "frames": self.listener.received, "dropped": self.listener.dropped,
                "written": self.written, "write_errors": self.write_errors, "last_error": self.last_error}

    def __enter__(self) -> "BusLogger":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
