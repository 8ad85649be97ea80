"""Append-only event log of the interlock (docs/interlocks.md, "Event log").

The control loop never writes a file. ``EventLog.emit`` (RT-safe) copies the event's numbers into a
preallocated slot of a single-producer/single-consumer ring and publishes it by advancing an integer
index; when the ring is full the event is dropped and counted (``dropped``) -- try semantics, the loop
never waits. A writer thread polls the ring every ``poll_s``, turns each slot into a record, appends it
as one JSON line with ``os.write`` on an O_APPEND descriptor and ``fsync``s it before taking the next,
so every record the writer has finished survives a kill -9 or a power loss; a crash can only tear the
record being written, which the reader skips (``torn``). Then the record goes to the sinks
(``add_sink(callable(record: dict))``, e.g. the telemetry events channel); a failing sink is counted,
never fatal.

A failing disk never tears a record into the next one: when a write ends short (ENOSPC, EIO, a short
``os.write``) or its ``fsync`` fails, the record is counted lost (``lost``, ``write_errors``, ``last_error``)
and the file is truncated back to the end of the last complete record before anything else is written
(or, if truncation fails too, the torn tail is ended with a newline so the reader skips it as one torn
line). ``degraded`` is True from a loss until the next record is on disk: the service raises the
interlock WARN reason ``event_log`` from it. A single-writer lock (``flock`` on ``<log>.lock``, which holds
the writer's pid) keeps a second instance from appending to the same log: ``start()`` refuses, naming the
holder's pid. The file is bounded: before a record would push it past ``max_bytes`` it is rotated
(``events.jsonl`` -> ``.1`` -> ... -> ``.keep_files``, the oldest deleted; directory fsynced).

Record: {"seq", "t" (service clock, s), "wall" (Unix time, s), "time" (UTC ISO 8601), "kind"
("transition", "ack", "stop", "start"), "state", "reason", "code", "values" {eta, eta_pred, T1, T2,
I1, I2, nis}, "ack" (null, "accepted", "refused"), "config_hash"}. ``read_events`` checks that ``seq`` increases by one
from record to record (across the rotated files): a repeat, a step back or a gap is reported with the file
and line, as is every torn or malformed line.
"""
from __future__ import annotations

import datetime as _dt
import errno
import fcntl
import json
import math
import os
import threading
import time
from pathlib import Path
from typing import Callable, Iterable, Iterator

from controller.safety.interlock import REASON_NAMES, STATE_NAMES

__all__ = ["EventLog", "EventLogLocked", "lock_holder", "read_events", "filter_events", "parse_since", "log_files", "KINDS", "ACKS", "EV_TRANSITION",
           "EV_ACK", "EV_STOP", "EV_START", "EV_ADVISORY", "ACK_NONE", "ACK_ACCEPTED", "ACK_REFUSED"]

KINDS = ("transition", "ack", "stop", "start", "advisory")
ACKS = (None, "accepted", "refused")
EV_TRANSITION, EV_ACK, EV_STOP, EV_START, EV_ADVISORY = range(len(KINDS))
#: an advisory record carries the answer and its inputs in the value slots, under these keys
ADVISORY_KEYS = ("decision", "advisory_reason", "a_h_requested", "a_h_permitted", "predicted_Ms", "payload_kg", "e_m")
ACK_NONE, ACK_ACCEPTED, ACK_REFUSED = range(len(ACKS))
_VALUE_KEYS = ("eta", "eta_pred", "T1", "T2", "I1", "I2", "nis")
# slot layout: kind, t, wall, state, reason, ack, then the values
_NSLOT = 6 + len(_VALUE_KEYS)


class EventLogLocked(OSError):
    """Another process holds the event log's single-writer lock."""


def _lock_path(path: Path) -> Path:
    return path.with_name(path.name + ".lock")


def lock_holder(path: str | os.PathLike) -> int | None:
    """The pid of the process holding the single-writer lock of event log `path`, or None when it is
    free (0 when held by a process that wrote no pid). Not RT-safe."""
    lp = _lock_path(Path(path))
    try:
        fd = os.open(lp, os.O_RDONLY)
    except OSError:
        return None
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            return int(text) if text.isdigit() else 0
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _num(x: float):
    return x if math.isfinite(x) else None


class EventLog:
    def __init__(self, path: str | os.PathLike, max_bytes: int = 1_000_000, keep_files: int = 5, queue_len: int = 256,
                 poll_s: float = 0.01, config_hash: str = "") -> None:
        """Not RT-safe (opens nothing yet; ``start()`` opens the file and starts the writer)."""
        if max_bytes < 1024:
            raise ValueError(f"events.max_bytes = {max_bytes!r}: must be >= 1024 B")
        if keep_files < 1:
            raise ValueError(f"events.keep_files = {keep_files!r}: must be >= 1")
        if queue_len < 1:
            raise ValueError(f"events.queue_len = {queue_len!r}: must be >= 1")
        self.path = Path(path)
        self.max_bytes = int(max_bytes)
        self.keep_files = int(keep_files)
        self.poll_s = float(poll_s)
        self.config_hash = config_hash
        self._slots = [[0.0] * _NSLOT for _ in range(int(queue_len))]
        self._n = int(queue_len)
        self._head = 0          # written by the producer only
        self._tail = 0          # written by the writer only
        self.dropped = 0
        self.written = 0
        self.rotations = 0
        self.write_errors = 0
        self.lost = 0            # records not on disk: write or fsync failed (each one counted once)
        self.truncations = 0     # torn tails removed before the next record
        self.degraded = False    # True from a loss until the next record is complete on disk
        self.sink_errors = 0
        self.last_error: str | None = None
        self._seq = 0
        self._sinks: list[Callable[[dict], object]] = []
        self._fd = -1
        self._lock_fd = -1
        self._size = 0           # bytes of complete records in the file
        self._torn = False       # bytes past _size may be on disk (a failed write): repair before the next
        self._os_write = os.write   # the write boundary (a test injects ENOSPC, EIO and short writes here)
        self._os_fsync = os.fsync
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._done = 0                        # events written and handed to the sinks (writer only)
        self._progress = threading.Condition()

    @classmethod
    def from_config(cls, cfg, path: str | None = None, config_hash: str | None = None) -> "EventLog":
        e = cfg["events"]
        return cls(path or e["log_path"], e["max_bytes"], e["keep_files"], e["queue_len"],
                   config_hash=cfg.hash if config_hash is None else config_hash)

    # ---- producer (control loop) -----------------------------------------------------------------
    def emit(self, kind: int, t: float, state: int, reason: int, eta: float = math.nan, eta_pred: float = math.nan,
             T1: float = math.nan, T2: float = math.nan, I1: float = math.nan, I2: float = math.nan,
             nis: float = math.nan, ack: int = 0) -> bool:
        """Queue one event (kind: index in KINDS; ack: index in ACKS). False (counted in ``dropped``) when
        the ring is full. RT-safe: no allocation beyond floats, no lock, no I/O."""
        head = self._head
        if head - self._tail >= self._n:
            self.dropped += 1
            return False
        s = self._slots[head % self._n]
        s[0] = kind
        s[1] = t
        s[2] = time.time()
        s[3] = state
        s[4] = reason
        s[5] = ack
        s[6] = eta
        s[7] = eta_pred
        s[8] = T1
        s[9] = T2
        s[10] = I1
        s[11] = I2
        s[12] = nis
        self._head = head + 1   # publish (the slot is complete before the index moves)
        return True

    @property
    def pending(self) -> int:
        return self._head - self._tail

    # ---- sinks -----------------------------------------------------------------------------------
    def add_sink(self, sink: Callable[[dict], object]) -> None:
        """Call ``sink(record)`` (writer thread) for every record after it is on disk. Not RT-safe."""
        if not callable(sink):
            raise TypeError("sink must be callable(record: dict)")
        self._sinks.append(sink)

    # ---- writer ----------------------------------------------------------------------------------
    def start(self) -> "EventLog":
        """Open (create) the log for appending and start the writer thread. Not RT-safe."""
        if self._thread is not None:
            return self
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._lock()
        try:
            self._open()
        except OSError:
            self._unlock()
            raise
        self._seq = _last_seq(self.path)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="hoist-event-log", daemon=True)
        self._thread.start()
        return self

    def _open(self) -> None:
        self._fd = os.open(self.path, os.O_RDWR | os.O_APPEND | os.O_CREAT, 0o644)
        self._size = os.fstat(self._fd).st_size
        if self._size > 0 and os.pread(self._fd, 1, self._size - 1) != b"\n":
            # a record torn by a crash: terminate it so the next record starts on its own line
            os.write(self._fd, b"\n")
            os.fsync(self._fd)
            self._size += 1

    def _lock(self) -> None:
        fd = os.open(_lock_path(self.path), os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            text = os.pread(fd, 32, 0).decode("ascii", "replace").strip()
            os.close(fd)
            raise EventLogLocked(errno.EAGAIN, f"event log {self.path} is in use by another process (pid "
                                 f"{text or '?'}): one writer per log, one instance per hoist") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd

    def _unlock(self) -> None:
        if self._lock_fd >= 0:
            os.close(self._lock_fd)   # closing the descriptor releases the flock
            self._lock_fd = -1

    def _run(self) -> None:
        while not self._stop.wait(self.poll_s):
            self.drain()
        self.drain()

    def drain(self) -> int:
        """Write every queued event (writer thread; also callable when no thread runs). Not RT-safe."""
        n = 0
        while self._tail < self._head:
            s = self._slots[self._tail % self._n]
            rec = self._record(s)
            self._tail += 1
            self._write(rec)
            n += 1
        if n:
            with self._progress:
                self._done += n
                self._progress.notify_all()
        return n

    def flush(self, timeout_s: float = 2.0) -> bool:
        """Wait until every event queued before the call is on disk and has been handed to the sinks
        (e.g. the stop record, before the telemetry publisher closes). True when it is; False after
        timeout_s (the writer is stuck, e.g. on a dead disk). Not RT-safe (a stop hook)."""
        target = self._head   # a full ring refuses an event before it is queued: head counts queued ones
        if self._thread is None:
            if self._fd >= 0:
                self.drain()
            return self._done >= target
        with self._progress:
            return self._progress.wait_for(lambda: self._done >= target, timeout=timeout_s)

    def _record(self, s: list) -> dict:
        self._seq += 1
        kind, state, reason, ack = int(s[0]), int(s[3]), int(s[4]), int(s[5])
        wall = float(s[2])
        return {"seq": self._seq, "t": round(float(s[1]), 6), "wall": round(wall, 6),
                "time": _dt.datetime.fromtimestamp(wall, _dt.timezone.utc).isoformat(timespec="milliseconds"),
                "kind": KINDS[kind] if 0 <= kind < len(KINDS) else str(kind),
                "state": STATE_NAMES[state] if 0 <= state < len(STATE_NAMES) else str(state),
                "reason": REASON_NAMES[reason] if 0 <= reason < len(REASON_NAMES) else str(reason), "code": reason,
                "values": {k: _num(float(s[6 + i])) for i, k in enumerate(ADVISORY_KEYS if kind == EV_ADVISORY
                                                                           else _VALUE_KEYS)},
                "ack": ACKS[ack] if 0 <= ack < len(ACKS) else str(ack), "config_hash": self.config_hash}

    def _write(self, rec: dict) -> None:
        line = (json.dumps(rec, separators=(",", ":"), allow_nan=False) + "\n").encode()
        try:
            if self._torn:
                self._repair()
            if self._size > 0 and self._size + len(line) > self.max_bytes:
                self._rotate()
            self._append(line)
            self.written += 1
            self.degraded = False
        except OSError as exc:   # disk full, I/O error, short write: counted; the loop is not affected
            self.write_errors += 1
            self.lost += 1
            self.degraded = True
            self.last_error = repr(exc)[:200]
        for sink in self._sinks:
            try:
                sink(dict(rec))
            except Exception as exc:
                self.sink_errors += 1
                self.last_error = f"sink: {exc!r}"[:200]

    def _append(self, line: bytes) -> None:
        """One complete record on disk, or OSError with the file marked torn (bytes past ``_size``)."""
        view = memoryview(line)
        try:
            while view:
                k = self._os_write(self._fd, view)
                if k <= 0:   # a write that makes no progress: treat as the disk refusing more
                    raise OSError(errno.ENOSPC, "write made no progress")
                view = view[k:]
            self._os_fsync(self._fd)
        except OSError:
            self._torn = True
            raise
        self._size += len(line)

    def _repair(self) -> None:
        """Remove the torn tail of a failed write (truncate to the last complete record); if the file cannot
        be truncated, end the tail with a newline so that it is one torn line and the next record starts on
        its own line. Raises OSError when neither worked (the next write tries again)."""
        try:
            os.ftruncate(self._fd, self._size)
            self._os_fsync(self._fd)
        except OSError:
            end = os.fstat(self._fd).st_size
            if end > self._size and os.pread(self._fd, 1, end - 1) != b"\n":
                if self._os_write(self._fd, b"\n") != 1:
                    raise
                self._os_fsync(self._fd)
            self._size = os.fstat(self._fd).st_size
        self._torn = False
        self.truncations += 1

    def _rotate(self) -> None:
        os.fsync(self._fd)
        os.close(self._fd)
        p = self.path
        oldest = p.with_name(f"{p.name}.{self.keep_files}")
        if oldest.exists():
            oldest.unlink()
        for i in range(self.keep_files - 1, 0, -1):
            src = p.with_name(f"{p.name}.{i}")
            if src.exists():
                os.replace(src, p.with_name(f"{p.name}.{i + 1}"))
        os.replace(p, p.with_name(f"{p.name}.1"))
        self._open()
        _fsync_dir(p.parent)
        self.rotations += 1

    def close(self) -> None:
        """Stop the writer after it wrote everything queued; close the file. Not RT-safe."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=10.0)
            self._thread = None
        if self._fd >= 0:
            self.drain()
            os.close(self._fd)
            self._fd = -1
        self._unlock()

    def stats(self) -> dict:
        return {"path": str(self.path), "written": self.written, "dropped": self.dropped, "pending": self.pending,
                "rotations": self.rotations, "write_errors": self.write_errors, "lost": self.lost,
                "truncations": self.truncations, "degraded": self.degraded, "sink_errors": self.sink_errors,
                "last_error": self.last_error}


def _fsync_dir(d: Path) -> None:
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def log_files(path: str | os.PathLike) -> list[Path]:
    """The log and its rotated files, oldest first."""
    p = Path(path)
    rotated = []
    for q in p.parent.glob(p.name + ".*"):
        suffix = q.name[len(p.name) + 1:]
        if suffix.isdigit():
            rotated.append((int(suffix), q))
    return [q for _, q in sorted(rotated, reverse=True)] + ([p] if p.exists() else [])


#: at most this many problems are itemised in ``stats["problems"]`` (all are counted)
MAX_PROBLEMS = 20


def _problem(stats: dict | None, key: str, text: str) -> None:
    if stats is None:
        return
    stats[key] += 1
    if len(stats["problems"]) < MAX_PROBLEMS:
        stats["problems"].append(text)


def read_events(path: str | os.PathLike, stats: dict | None = None) -> Iterator[dict]:
    """Records of the log and its rotated files, oldest first. A line that is not a complete JSON object
    with an integer ``seq`` (the record torn by a crash or a full disk, or a foreign line) is skipped and
    counted in ``stats["torn"]``; a ``seq`` that is not the previous record's + 1 (a repeat or a step back:
    a second writer or a forged line; a gap: records lost or removed) is counted in ``stats["seq_errors"]``.
    ``stats["problems"]`` names the file and line of the first MAX_PROBLEMS of either. Not RT-safe."""
    if stats is not None:
        for k in ("torn", "files", "seq_errors"):
            stats.setdefault(k, 0)
        stats.setdefault("problems", [])
    prev = None
    for f in log_files(path):
        if stats is not None:
            stats["files"] += 1
        with open(f, "rb") as fh:
            for lineno, raw in enumerate(fh, 1):
                if not raw.endswith(b"\n"):
                    _problem(stats, "torn", f"{f}:{lineno}: torn record (no end of line)")
                    continue
                try:
                    rec = json.loads(raw)
                except (ValueError, UnicodeDecodeError, RecursionError):
                    rec = None
                seq = rec.get("seq") if isinstance(rec, dict) else None
                if not isinstance(seq, int) or isinstance(seq, bool):
                    _problem(stats, "torn", f"{f}:{lineno}: not a record (torn, or not JSON with an integer seq)")
                    continue
                if prev is not None and seq != prev + 1:
                    what = ("repeated" if seq == prev else "goes back" if seq < prev
                            else f"skips {seq - prev - 1} record(s)")
                    _problem(stats, "seq_errors", f"{f}:{lineno}: seq {seq} after {prev}: {what} "
                             f"(a second writer, a forged line, or lost records)")
                prev = seq if prev is None else max(prev, seq)
                yield rec


def _last_seq(path: Path) -> int:
    last = 0
    for rec in read_events(path):
        s = rec.get("seq")
        if isinstance(s, int) and s > last:
            last = s
    return last


def parse_since(text: str) -> float:
    """--since: Unix seconds ("1700000000.5") or ISO 8601 ("2026-12-13T21:00:00", UTC if no zone)."""
    s = str(text).strip()
    try:
        return float(s)
    except ValueError:
        pass
    try:
        d = _dt.datetime.fromisoformat(s.replace("Z", "+00:00"))
    except ValueError:
        raise ValueError(f"--since {text!r}: expected Unix seconds or an ISO 8601 time such as "
                         f"2026-12-13T21:00:00Z") from None
    if d.tzinfo is None:
        d = d.replace(tzinfo=_dt.timezone.utc)
    return d.timestamp()


def filter_events(records: Iterable[dict], since: float | None = None, state: str | None = None,
                  reason: int | None = None) -> Iterator[dict]:
    st = None if state is None else state.upper()
    if st is not None and st not in STATE_NAMES:
        raise ValueError(f"--state {state!r}: allowed {', '.join(STATE_NAMES)}")
    for r in records:
        if since is not None and not (isinstance(r.get("wall"), (int, float)) and r["wall"] >= since):
            continue
        if st is not None and r.get("state") != st:
            continue
        if reason is not None and r.get("code") != reason:
            continue
        yield r
