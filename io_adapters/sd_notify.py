"""sd_notify(3) for the hoistctl service: readiness, status, stopping and watchdog pings to systemd.

A hand-written client of the ``$NOTIFY_SOCKET`` protocol, as systemd upstream documents for standalone
implementations (sd_notify(3), NOTES): one AF_UNIX datagram per message, its payload newline-separated
``VARIABLE=value`` assignments; ``$NOTIFY_SOCKET`` is an absolute filesystem path or, when it starts with
``@``, a Linux abstract-namespace name (the ``@`` becomes a leading NUL byte). The manager attributes a
datagram to the sending PID through SCM_CREDENTIALS, which the kernel attaches on its own; with
``NotifyAccess=main`` only the service's main process is listened to. No libsystemd, no dependencies.

Behaviour
---------
* ``NOTIFY_SOCKET`` unset: the notifier is disabled; every send is a silent no-op returning ``False``
  (running from a shell, in tests, on a HIL bench without systemd).
* ``NOTIFY_SOCKET`` set but unusable (missing path, not a socket, not a datagram socket, nothing bound,
  permission denied, relative/empty/too-long/vsock address): :class:`SdNotifyError` at construction,
  naming the variable, the address and the reason. A misconfigured service fails loudly at start-up
  instead of being killed by ``TimeoutStartSec=``/``WatchdogSec=`` later for no visible reason.
* During operation a send never raises and never blocks: the socket is non-blocking and close-on-exec, a
  failed send (receiver gone, queue full, ...) returns ``False``, increments :attr:`SdNotifier.failures`
  and is kept in :attr:`SdNotifier.last_error`. The address is re-resolved by every ``sendto`` (the socket
  is never connected), so a manager that re-creates its socket (``systemctl daemon-reexec``) is reached
  again by the next message.
* ``WATCHDOG_USEC`` / ``WATCHDOG_PID`` are parsed at construction (a malformed value is an
  :class:`SdNotifyError` naming the variable and the value); :meth:`SdNotifier.watchdog_interval_s` gives
  the recommended ping period, half the timeout, as sd_watchdog_enabled(3) advises.

RT-safety
---------
"RT-safe" here means: bounded work, one non-blocking ``sendto`` system call on a pre-encoded payload and a
pre-built address, no exception can escape, nothing is looked up in the environment or on the filesystem.
(It cannot mean "no allocation" or "no GIL" in CPython; the call is a few microseconds.) ``ready``,
``stopping``, ``watchdog`` and ``try_send`` are RT-safe; ``status`` is bounded but encodes its text (call it
at a low rate, not every control period); the constructor, ``notify`` and ``close`` are not RT-safe.
The counters are plain attributes: exact with one sending thread, best-effort if several threads send.
"""

from __future__ import annotations

import errno
import os
import re
import socket
import stat
import threading
from collections.abc import Mapping

__all__ = [
    "MAX_DATAGRAM_BYTES",
    "MAX_STATUS_BYTES",
    "SdNotifier",
    "SdNotifyError",
    "parse_watchdog_usec",
]

#: systemd reads notification datagrams into a buffer of NOTIFY_BUFFER_MAX = PIPE_BUF = 4096 bytes and
#: drops larger ones ("exceeded maximum size"); never send more.
MAX_DATAGRAM_BYTES = 4096
#: STATUS= text is cut to this many UTF-8 bytes (on a character boundary): it is one line in
#: ``systemctl status``, not a log channel.
MAX_STATUS_BYTES = 1024

_SUN_PATH_MAX = 108  # sizeof(((struct sockaddr_un *) 0)->sun_path) on Linux
_USEC_INFINITY = 2**64 - 1  # systemd's USEC_INFINITY; not a valid timeout
_DECIMAL = re.compile(r"[0-9]+")  # ASCII only: str.isdigit() would accept '²'
_FIELD_NAME = re.compile(r"[A-Z][A-Z0-9_]*")

_READY = b"READY=1"
_STOPPING = b"STOPPING=1"
_WATCHDOG = b"WATCHDOG=1"


class SdNotifyError(RuntimeError):
    """The notify environment is set but unusable (bad socket, malformed WATCHDOG_USEC/WATCHDOG_PID)."""


def _parse_positive(name: str, value: str, what: str, upper: int) -> int:
    if not isinstance(value, str) or not _DECIMAL.fullmatch(value):
        raise SdNotifyError(f"{name}={value!r} is not a decimal integer ({what})")
    number = int(value)
    if not 0 < number < upper:
        raise SdNotifyError(f"{name}={value!r} is out of range ({what}, 1..{upper - 1})")
    return number


def parse_watchdog_usec(value: str, name: str = "WATCHDOG_USEC") -> int:
    """Parse a watchdog timeout as systemd passes it: positive decimal microseconds, below USEC_INFINITY.

    Returns the timeout in microseconds (int). Raises :class:`SdNotifyError` naming ``name`` and the
    offending value for anything else (empty, signs, spaces, fractions, zero, overflow).
    """
    return _parse_positive(name, value, "microseconds", _USEC_INFINITY)


def _address(raw: str) -> bytes:
    """NOTIFY_SOCKET value -> sockaddr_un path bytes (leading NUL for abstract names)."""

    def bad(reason: str) -> SdNotifyError:
        return SdNotifyError(f"NOTIFY_SOCKET={raw!r}: unsupported address: {reason}")

    if raw.startswith("@"):
        if len(raw) == 1:
            raise bad("'@' must be followed by an abstract socket name")
        addr = b"\0" + os.fsencode(raw[1:])
    elif raw.startswith("/"):
        addr = os.fsencode(raw)
    elif raw.startswith("vsock:"):
        raise bad("AF_VSOCK notify sockets are not supported (only AF_UNIX path and '@' abstract names)")
    else:
        raise bad("expected an absolute path or an abstract name starting with '@'")
    if len(addr) > _SUN_PATH_MAX:
        raise bad(f"{len(addr)} bytes exceed sun_path ({_SUN_PATH_MAX} bytes)")
    return addr


_PROBE_REASONS = {
    errno.ENOENT: "no such file or directory",
    errno.ENOTDIR: "a component of the path is not a directory",
    errno.EACCES: "permission denied",
    errno.EPERM: "operation not permitted",
    errno.ECONNREFUSED: "connection refused (no datagram socket is bound to it: a stale socket file?)",
    errno.EPROTOTYPE: "not a datagram socket (SOCK_STREAM/SOCK_SEQPACKET at that address)",
}


def _probe(raw: str, addr: bytes) -> None:
    """Check once, loudly, that a datagram can be addressed to ``addr``; raises SdNotifyError."""

    def fail(reason: str, cause: OSError | None = None) -> SdNotifyError:
        err = SdNotifyError(f"NOTIFY_SOCKET={raw!r} is unusable: {reason}")
        err.__cause__ = cause
        return err

    if addr[:1] != b"\0":
        try:
            mode = os.stat(addr).st_mode
        except OSError as exc:
            raise fail(_PROBE_REASONS.get(exc.errno, exc.strerror or str(exc)), exc) from exc
        if not stat.S_ISSOCK(mode):
            raise fail(f"not a socket (stat mode {stat.filemode(mode)})")
    probe = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
    try:
        probe.connect(addr)  # a datagram connect sends nothing; it only checks type, binding, permission
    except OSError as exc:
        raise fail(_PROBE_REASONS.get(exc.errno, exc.strerror or str(exc)), exc) from exc
    finally:
        probe.close()


def _status_payload(text: str) -> bytes:
    """``STATUS=`` + text made single-line (CR, LF, NUL -> space) and cut to MAX_STATUS_BYTES."""
    clean = str(text).replace("\r", " ").replace("\n", " ").replace("\0", " ")
    data = clean.encode("utf-8", "replace")
    if len(data) > MAX_STATUS_BYTES:
        data = data[:MAX_STATUS_BYTES].decode("utf-8", "ignore").encode("utf-8")
    return b"STATUS=" + data


class SdNotifier:
    """Notification client for one service process, built from an explicit environment mapping.

    ``SdNotifier()`` reads ``os.environ``; tests and embedders pass a mapping. The environment is read
    once, here; the notifier never modifies it (children of ``NotifyAccess=main`` services are ignored by
    the manager anyway).
    """

    def __init__(self, environ: Mapping[str, str] | None = None) -> None:
        env = os.environ if environ is None else environ
        #: number of sends that failed since construction (disabled no-ops are not failures)
        self.failures = 0
        #: the OSError of the most recent failed send, or None
        self.last_error: OSError | None = None
        self._sock: socket.socket | None = None
        self._addr: bytes | None = None

        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        self._watchdog_usec = None if usec is None else parse_watchdog_usec(usec)
        self._watchdog_pid = None if pid is None else _parse_positive("WATCHDOG_PID", pid, "a process id", 2**31)

        raw = env.get("NOTIFY_SOCKET")
        #: the NOTIFY_SOCKET value, or None when notification is disabled
        self.socket_name: str | None = raw
        if raw is None:
            return
        addr = _address(raw)
        _probe(raw, addr)
        self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_NONBLOCK | socket.SOCK_CLOEXEC)
        self._addr = addr

    # -- state -------------------------------------------------------------------------------------------
    @property
    def enabled(self) -> bool:
        """True when NOTIFY_SOCKET was set (and validated), even after :meth:`close`."""
        return self._addr is not None

    def fileno(self) -> int:
        """The sending socket's descriptor, or -1 when disabled or closed."""
        return -1 if self._sock is None else self._sock.fileno()

    def watchdog_interval_s(self) -> float | None:
        """Recommended watchdog ping period in seconds (half of WATCHDOG_USEC), or None.

        None when WATCHDOG_USEC is unset or WATCHDOG_PID names another process (e.g. after a fork).
        Not RT-safe (a getpid call); evaluate once at start-up.
        """
        if self._watchdog_usec is None:
            return None
        if self._watchdog_pid is not None and self._watchdog_pid != os.getpid():
            return None
        return self._watchdog_usec / 2e6

    # -- sending -----------------------------------------------------------------------------------------
    def try_send(self, payload: bytes) -> bool:
        """Send one raw datagram. RT-safe: never raises, never blocks.

        Returns True when the kernel accepted the datagram; False when disabled (not counted) or when the
        send failed (counted in :attr:`failures`, kept in :attr:`last_error`).
        """
        if self._addr is None:
            return False
        sock = self._sock
        try:
            if sock is None:
                raise OSError(errno.EBADF, "sd_notify socket is closed")
            if len(payload) > MAX_DATAGRAM_BYTES:
                raise OSError(errno.EMSGSIZE, f"notification of {len(payload)} bytes exceeds {MAX_DATAGRAM_BYTES}")
            sock.sendto(payload, socket.MSG_NOSIGNAL, self._addr)
        except Exception as exc:  # noqa: BLE001 - nothing may escape into the control loop
            self.failures += 1
            self.last_error = exc if isinstance(exc, OSError) else OSError(errno.EINVAL, repr(exc))
            return False
        return True

    def ready(self) -> bool:
        """``READY=1``: start-up finished (Type=notify leaves "activating"). RT-safe."""
        return self.try_send(_READY)

    def stopping(self) -> bool:
        """``STOPPING=1``: shutdown has begun. RT-safe."""
        return self.try_send(_STOPPING)

    def extend_timeout(self, usec: int) -> bool:
        """``EXTEND_TIMEOUT_USEC=usec``: the start-up (or stop) may take ``usec`` more from now; systemd moves
        ``TimeoutStartSec`` on as long as these keep coming (systemd >= 236). Not RT-safe (allocates)."""
        return self.try_send(f"EXTEND_TIMEOUT_USEC={int(usec)}".encode())

    def watchdog(self) -> bool:
        """``WATCHDOG=1``: keep-alive ping; send every :meth:`watchdog_interval_s` from the loop. RT-safe."""
        return self.try_send(_WATCHDOG)

    def status(self, text: str) -> bool:
        """``STATUS=text`` (newlines replaced, cut to MAX_STATUS_BYTES). Never raises; bounded, allocates."""
        try:
            payload = _status_payload(text)
        except Exception as exc:  # noqa: BLE001 - e.g. a __str__ that raises
            self.failures += 1
            self.last_error = OSError(errno.EINVAL, f"STATUS text not encodable: {exc!r}")
            return False
        return self.try_send(payload)

    def notify(self, **fields: object) -> bool:
        """Send several assignments in one datagram, in argument order: ``notify(STATUS="x", ERRNO=5)``.

        Not RT-safe. Malformed input is a programming error and raises ValueError before anything is sent:
        no fields, a name not matching ``[A-Z][A-Z0-9_]*``, a value containing a newline or NUL, or a
        datagram larger than MAX_DATAGRAM_BYTES. Send failures return False as in :meth:`try_send`.
        """
        if not fields:
            raise ValueError("notify() needs at least one FIELD=value")
        lines = []
        for name, value in fields.items():
            if not _FIELD_NAME.fullmatch(name):
                raise ValueError(f"sd_notify field name {name!r} must match [A-Z][A-Z0-9_]*")
            text = str(value)
            if "\n" in text or "\0" in text:
                raise ValueError(f"sd_notify field {name} must not contain a newline or NUL: {text!r}")
            lines.append(f"{name}={text}")
        payload = "\n".join(lines).encode("utf-8")
        if len(payload) > MAX_DATAGRAM_BYTES:
            raise ValueError(f"sd_notify datagram of {len(payload)} bytes exceeds {MAX_DATAGRAM_BYTES}")
        return self.try_send(payload)

    def keep_starting(self, period_s: float = 10.0, extend_s: float = 30.0,
                      status: str = "starting: loading and compiling the control kernels") -> "StartupExtension":
        """Start a thread that sends ``EXTEND_TIMEOUT_USEC`` (extend_s) and ``STATUS`` every period_s until
        ``.stop()``: a cold kernel compile longer than ``TimeoutStartSec`` does not fail the start, while a
        start-up that hangs for good still times out (the thread dies with the process). Not RT-safe."""
        return StartupExtension(self, period_s, extend_s, status).start()

    # -- lifetime ----------------------------------------------------------------------------------------
    def close(self) -> None:
        """Close the socket; later sends return False and count as failures. Not RT-safe."""
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()

    def __enter__(self) -> SdNotifier:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        state = "disabled" if not self.enabled else ("closed" if self._sock is None else "open")
        return f"SdNotifier({self.socket_name!r}, {state}, failures={self.failures})"


class StartupExtension:
    """The thread of :meth:`SdNotifier.keep_starting`. Not RT-safe."""

    def __init__(self, notifier: "SdNotifier", period_s: float, extend_s: float, status: str) -> None:
        if not 0 < period_s < extend_s:
            raise ValueError(f"keep_starting: period_s = {period_s!r} must be in (0, extend_s = {extend_s!r})")
        self.notifier = notifier
        self.period_s = float(period_s)
        self.usec = int(extend_s * 1e6)
        self.status = status
        self.sent = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    def start(self) -> "StartupExtension":
        if self.notifier.enabled:
            self._send()
            self._thread = threading.Thread(target=self._run, name="sd-notify-extend", daemon=True)
            self._thread.start()
        return self

    def _send(self) -> None:
        self.notifier.extend_timeout(self.usec)
        self.notifier.status(self.status)
        self.sent += 1

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self._send()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
