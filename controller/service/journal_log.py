"""Logging of `hoistctl run` on stderr, with syslog priority prefixes when stderr is the systemd journal.

journald reads a leading ``<N>`` on a stderr line as that line's syslog priority (sd-daemon(3): SD_CRIT
``<2>``, SD_ERR ``<3>``, SD_WARNING ``<4>``, SD_INFO ``<6>``, SD_DEBUG ``<7>``), which is what
``journalctl -p warning`` filters on. systemd tells a service that its stderr is the journal with
JOURNAL_STREAM = "DEV:INODE" (systemd.exec(5)); the prefix is added only when that pair matches stderr's
own, so a terminal, a pipe or a file redirected by a child process keeps plain lines.

Set up once at start-up, before the loop runs; the loop itself never logs on its hot path (only on the
fault path). Stdlib only: part of the real-time path's start-up. Not RT-safe.
"""
from __future__ import annotations

import logging
import os
import sys

#: syslog priority of each logging level (sd-daemon.h)
SD_PRIORITY = {logging.CRITICAL: 2, logging.ERROR: 3, logging.WARNING: 4, logging.INFO: 6, logging.DEBUG: 7}
FORMAT = "hoistctl run: %(levelname)s %(name)s: %(message)s"


def stderr_is_journal(stream=None, environ=None) -> bool:
    """True when JOURNAL_STREAM names the device and inode of `stream` (default stderr). Not RT-safe."""
    stream = sys.stderr if stream is None else stream
    environ = os.environ if environ is None else environ
    value = environ.get("JOURNAL_STREAM", "")
    try:
        dev, ino = (int(part) for part in value.split(":"))
        st = os.fstat(stream.fileno())
    except (ValueError, OSError, AttributeError):
        return False  # unset, malformed, or a stream without a file descriptor (pytest's capture)
    return (st.st_dev, st.st_ino) == (dev, ino)


def priority(levelno: int) -> int:
    """The syslog priority of a logging level; levels between two named ones take the more severe."""
    for level in sorted(SD_PRIORITY, reverse=True):
        if levelno >= level:
            return SD_PRIORITY[level]
    return SD_PRIORITY[logging.DEBUG]


class JournalFormatter(logging.Formatter):
    """Every line of a record (a traceback too) prefixed with ``<N>``, so journald files each line under
    the record's priority rather than the stream's default."""

    def format(self, record: logging.LogRecord) -> str:
        prefix = f"<{priority(record.levelno)}>"
        return "\n".join(prefix + line for line in super().format(record).splitlines())


def setup_logging(stream=None, environ=None, level: int = logging.WARNING) -> logging.Handler:
    """Send the root logger's records at `level` and above to `stream` (default stderr), prefixed with
    their syslog priority when `stream` is the journal, plain otherwise; returns the handler. Replaces a
    handler this function installed before, so calling it twice does not double the lines. Not RT-safe."""
    stream = sys.stderr if stream is None else stream
    journal = stderr_is_journal(stream, environ)
    handler = logging.StreamHandler(stream)
    handler.setFormatter(JournalFormatter(FORMAT) if journal else logging.Formatter(FORMAT))
    handler.set_name("hoistctl-run")
    root = logging.getLogger()
    for old in [h for h in root.handlers if h.get_name() == "hoistctl-run"]:
        root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel(level)
    return handler


def say(levelno: int, text: str, stream=None, environ=None) -> None:
    """One operator message of `hoistctl run` ("hoistctl run: <text>") on `stream` (default stderr): as
    written on a terminal, a pipe or a file, and prefixed with its syslog priority when the stream is the
    journal, so `journalctl -p err` shows the start-up refusals. Not RT-safe (start-up and stop only)."""
    stream = sys.stderr if stream is None else stream
    line = f"hoistctl run: {text}"
    if stderr_is_journal(stream, environ):
        line = "\n".join(f"<{priority(levelno)}>{part}" for part in line.splitlines())
    print(line, file=stream, flush=True)
