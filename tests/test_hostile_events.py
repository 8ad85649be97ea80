"""A hostile disk and a second writer: the event log (controller/safety/events.py) keeps every record it
reports written readable after ENOSPC, EIO and short writes, counts every loss, refuses a second writer
naming the holder's pid, and its reader (`hoistctl events`) names file and line of every torn record and
every sequence number that does not follow its predecessor. Failures are injected at the os.write /
os.fsync boundary (no real disk is filled)."""
from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from controller.cli import main
from controller.safety.events import EV_TRANSITION, EventLog, read_events
from controller.safety.interlock import OK, R_ETA_LIMIT, TRIP

pytestmark = pytest.mark.hostile

ROOT = Path(__file__).resolve().parent.parent


class FailingDisk:
    """os.write / os.fsync of one descriptor that fail on command: `full` bytes more are accepted before
    ENOSPC (a record torn part-way), `eio_fsync` fails the next fsync, `chunk` caps every write (short
    writes)."""

    def __init__(self) -> None:
        self.full: int | None = None
        self.eio_fsync = False
        self.chunk: int | None = None

    def write(self, fd, data) -> int:
        data = bytes(data)
        if self.chunk is not None:
            data = data[:self.chunk]
        if self.full is not None:
            if self.full <= 0:
                raise OSError(errno.ENOSPC, "No space left on device")
            data = data[:self.full]
            self.full -= len(data)
        return os.write(fd, data)

    def fsync(self, fd) -> None:
        if self.eio_fsync:
            self.eio_fsync = False
            raise OSError(errno.EIO, "Input/output error")
        os.fsync(fd)


def _log(path: Path) -> tuple[EventLog, FailingDisk]:
    log = EventLog(path)
    disk = FailingDisk()
    log._os_write, log._os_fsync = disk.write, disk.fsync
    log.start()
    return log, disk


def _emit(log: EventLog, k: int) -> None:
    log.emit(EV_TRANSITION, float(k), TRIP if k % 2 else OK, R_ETA_LIMIT if k % 2 else 0, eta=0.01 * k)
    assert log.flush(10.0)   # the writer thread has handled it (written or counted lost)


def _lines(path: Path) -> list[bytes]:
    return path.read_bytes().splitlines(keepends=True)


def test_a_record_torn_by_a_full_disk_is_removed_before_the_next_record_and_counted_lost(tmp_path):
    path = tmp_path / "events.jsonl"
    log, disk = _log(path)
    _emit(log, 1)
    disk.full = 40              # the disk fills 40 bytes into the second record
    _emit(log, 2)
    assert log.lost == 1 and log.degraded and "No space left" in log.last_error
    _emit(log, 3)               # still full: lost, nothing more on disk
    disk.full = None            # space returns
    _emit(log, 4)
    log.close()
    lines = _lines(path)
    assert all(x.endswith(b"\n") for x in lines)
    recs = [json.loads(x) for x in lines]
    assert [r["t"] for r in recs] == [1.0, 4.0]       # every record on disk is whole; the lost ones are absent
    st = log.stats()
    assert st["lost"] == 2 and st["written"] == 2 and st["truncations"] >= 1 and st["degraded"] is False
    stats: dict = {}
    list(read_events(path, stats))
    assert stats["torn"] == 0


def test_an_eio_on_fsync_counts_the_record_lost_and_removes_it(tmp_path):
    path = tmp_path / "events.jsonl"
    log, disk = _log(path)
    _emit(log, 1)
    disk.eio_fsync = True
    _emit(log, 2)
    assert log.lost == 1 and "Input/output error" in log.last_error
    _emit(log, 3)
    log.close()
    assert [json.loads(x)["t"] for x in _lines(path)] == [1.0, 3.0]


def test_short_writes_still_give_whole_records_and_a_write_without_progress_is_a_loss(tmp_path):
    path = tmp_path / "events.jsonl"
    log, disk = _log(path)
    disk.chunk = 7              # every os.write takes 7 bytes at most
    _emit(log, 1)
    _emit(log, 2)
    disk.chunk = 0              # a write that returns 0: no progress
    _emit(log, 3)
    disk.chunk = None
    _emit(log, 4)
    log.close()
    assert [json.loads(x)["t"] for x in _lines(path)] == [1.0, 2.0, 4.0]
    assert log.lost == 1 and log.written == 3


def test_a_second_writer_is_refused_naming_the_holders_pid(tmp_path):
    path = tmp_path / "events.jsonl"
    holder = subprocess.Popen([sys.executable, "-c", "import sys; from controller.safety.events import EventLog; "
                               "EventLog(sys.argv[1]).start(); print('locked', flush=True); sys.stdin.read()",
                               str(path)], cwd=ROOT, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                              env=dict(os.environ, PYTHONPATH=str(ROOT)))
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(OSError, match=f"in use by another process \\(pid {holder.pid}\\)"):
            EventLog(path).start()
        from controller.config import load_config
        from controller.service.preflight import check_event_log
        from plant_sim.config.fields import ConfigError
        cfg = load_config().with_overrides({"events.log_path": str(path)})
        with pytest.raises(ConfigError, match=f"events.log_path = .*: in use by another process \\(pid {holder.pid}\\)"):
            check_event_log(cfg)
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
    EventLog(path).start().close()   # free again once the holder is gone


def test_the_reader_names_file_and_line_of_torn_forged_and_repeated_records(tmp_path, capsys):
    path = tmp_path / "events.jsonl"
    log = EventLog(path)
    log.start()
    for k in range(1, 4):
        _emit(log, k)
    log.close()
    good = _lines(path)
    forged = json.loads(good[1])
    forged["seq"] = 2          # a second writer or a forger repeating a sequence number
    path.write_bytes(b"".join(good) + b"{not json\n" + (json.dumps(forged) + "\n").encode())
    stats: dict = {}
    assert [r["seq"] for r in read_events(path, stats)] == [1, 2, 3, 2]
    assert stats["torn"] == 1 and stats["seq_errors"] == 1
    assert stats["problems"] == [f"{path}:4: not a record (torn, or not JSON with an integer seq)",
                                 f"{path}:5: seq 2 after 3: goes back (a second writer, a forged line, or lost records)"]
    assert main(["events", "--log", str(path)]) == 3
    err = capsys.readouterr().err
    assert f"{path}:5: seq 2 after 3" in err and f"{path}:4:" in err and "not trustworthy" in err


def test_a_lost_record_raises_the_interlock_warn_event_log_until_a_record_is_on_disk_again():
    from controller.safety.interlock import R_EVENT_LOG, R_MARGIN_LOW, R_NONE, WARN, Interlock

    il = Interlock(0.1)
    il.state, il.reason = OK, R_NONE   # armed
    il.advise(R_EVENT_LOG)
    assert (il.state, il.reason) == (WARN, R_EVENT_LOG)
    il.evaluate(1.0, 0.0, 1e6)         # a healthy evaluation keeps the advisory WARN
    assert (il.state, il.reason) == (WARN, R_EVENT_LOG)
    il.advise(R_NONE)
    assert (il.state, il.reason) == (OK, R_NONE)
    il.state, il.reason = WARN, R_MARGIN_LOW    # a margin WARN is the margin check's to clear
    il.advise(R_NONE)
    assert (il.state, il.reason) == (WARN, R_MARGIN_LOW)


def test_the_service_warns_event_log_while_its_log_loses_records_and_clears_once_one_is_on_disk(tmp_path):
    """The fault-matrix rig (service + plant over a virtual bus, stepped by hand): an armed service, the disk
    fills, the interlock goes WARN event_log and the law keeps running; space returns, the next record is
    written and the WARN clears."""
    from controller.bench.faults_matrix import WARMUP_CYCLES, Rig
    from controller.config import load_config
    from controller.safety.interlock import R_EVENT_LOG, R_NONE, WARN

    log, disk = _log(tmp_path / "events.jsonl")
    rig = Rig(load_config(), events=log)
    svc = rig.service
    try:
        rig.run(WARMUP_CYCLES)
        assert svc.interlock.state == OK, f"not armed after warm-up: {svc.interlock.name}"
        disk.full = 0
        _emit(log, 1000)                      # a record the full disk refuses
        rig.run(5)
        assert (svc.interlock.state, svc.interlock.reason) == (WARN, R_EVENT_LOG) and svc.stepped
        disk.full = None                      # space returns: the WARN transition itself reaches the disk
        assert log.flush(10.0)
        rig.run(5)
        assert (svc.interlock.state, svc.interlock.reason) == (OK, R_NONE)
    finally:
        rig.close()
        log.close()
    recs = list(read_events(tmp_path / "events.jsonl"))
    assert [(r["state"], r["reason"]) for r in recs if r["kind"] == "transition"][-1] == ("OK", "none")
    assert log.stats()["lost"] >= 1
