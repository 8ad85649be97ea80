"""io_adapters.sd_notify against real AF_UNIX datagram sockets (a path in tmp_path and an abstract name).

Every receive is a blocking recv with a timeout on the receiving socket; no sleeps. A datagram sent on an
AF_UNIX socket is in the receiver's queue when sendto returns, so "nothing was sent" is checked with a
non-blocking recv.
"""

from __future__ import annotations

import array
import errno
import fcntl
import os
import socket
import uuid

import pytest

from io_adapters.sd_notify import (
    MAX_DATAGRAM_BYTES,
    MAX_STATUS_BYTES,
    SdNotifier,
    SdNotifyError,
    parse_watchdog_usec,
)

RECV_TIMEOUT_S = 5.0


def _bind_dgram(addr) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(addr)
    sock.settimeout(RECV_TIMEOUT_S)
    return sock


def _recv(sock: socket.socket) -> bytes:
    return sock.recv(MAX_DATAGRAM_BYTES + 1)


def _assert_queue_empty(sock: socket.socket) -> None:
    sock.setblocking(False)  # a socket timeout would make even MSG_DONTWAIT wait for it first
    try:
        with pytest.raises(BlockingIOError):
            sock.recv(MAX_DATAGRAM_BYTES + 1)
    finally:
        sock.settimeout(RECV_TIMEOUT_S)


@pytest.fixture
def sock_path(tmp_path):
    path = tmp_path / "notify.sock"
    assert len(os.fsencode(path)) < 108, f"tmp_path too long for sun_path: {path}"
    return path


@pytest.fixture
def receiver(sock_path):
    sock = _bind_dgram(str(sock_path))
    yield sock
    sock.close()


@pytest.fixture
def notifier(receiver, sock_path):
    with SdNotifier({"NOTIFY_SOCKET": str(sock_path)}) as n:
        yield n


# -- messages on the wire ---------------------------------------------------------------------------------

def test_ready_status_watchdog_stopping_byte_exact(notifier, receiver):
    assert notifier.enabled
    assert notifier.ready() is True
    assert _recv(receiver) == b"READY=1"
    assert notifier.status("running 1 kHz, eta 0.031") is True
    assert _recv(receiver) == b"STATUS=running 1 kHz, eta 0.031"
    assert notifier.watchdog() is True
    assert _recv(receiver) == b"WATCHDOG=1"
    assert notifier.stopping() is True
    assert _recv(receiver) == b"STOPPING=1"
    assert notifier.failures == 0 and notifier.last_error is None
    _assert_queue_empty(receiver)


def test_datagram_carries_sender_credentials(notifier, receiver):
    """systemd (NotifyAccess=main) attributes a datagram by SCM_CREDENTIALS; the kernel supplies them."""
    receiver.setsockopt(socket.SOL_SOCKET, socket.SO_PASSCRED, 1)
    assert notifier.ready()
    data, ancdata, _flags, _addr = receiver.recvmsg(64, socket.CMSG_SPACE(12))
    assert data == b"READY=1"
    creds = [d for level, kind, d in ancdata if level == socket.SOL_SOCKET and kind == socket.SCM_CREDENTIALS]
    assert len(creds) == 1
    pid, uid, gid = array.array("i", creds[0][:12])
    assert (pid, uid, gid) == (os.getpid(), os.getuid(), os.getgid())


def test_notify_fields_in_order_in_one_datagram(notifier, receiver):
    assert notifier.notify(STATUS="warming up", EXTEND_TIMEOUT_USEC=30_000_000) is True
    assert _recv(receiver) == b"STATUS=warming up\nEXTEND_TIMEOUT_USEC=30000000"


@pytest.mark.parametrize(
    "fields",
    [{}, {"status": "lower-case name"}, {"STATUS": "two\nlines"}, {"STATUS": "nul\0byte"},
     {"STATUS": "x" * MAX_DATAGRAM_BYTES}],
    ids=["empty", "lowercase", "newline", "nul", "too-large"],
)
def test_notify_rejects_malformed_fields_before_sending(notifier, receiver, fields):
    with pytest.raises(ValueError):
        notifier.notify(**fields)
    _assert_queue_empty(receiver)
    assert notifier.failures == 0


def test_status_is_single_line_and_bounded(notifier, receiver):
    assert notifier.status("line one\nline two\r\nend\0")
    assert _recv(receiver) == b"STATUS=line one line two  end "
    long_text = "é" * MAX_STATUS_BYTES  # 2 bytes each: the cut falls on a character boundary
    assert notifier.status(long_text)
    data = _recv(receiver)
    assert data.startswith(b"STATUS=") and len(data) == len(b"STATUS=") + MAX_STATUS_BYTES
    assert data[len(b"STATUS="):].decode("utf-8") == "é" * (MAX_STATUS_BYTES // 2)
    assert notifier.status("odd" + "é" * MAX_STATUS_BYTES)  # boundary inside a 2-byte character
    body = _recv(receiver)[len(b"STATUS="):]
    assert len(body) == MAX_STATUS_BYTES - 1 and body.decode("utf-8").startswith("odd")


def test_try_send_refuses_oversized_datagram_without_raising(notifier, receiver):
    assert notifier.try_send(b"X" * (MAX_DATAGRAM_BYTES + 1)) is False
    assert notifier.failures == 1 and notifier.last_error.errno == errno.EMSGSIZE
    _assert_queue_empty(receiver)
    assert notifier.try_send(b"X" * MAX_DATAGRAM_BYTES) is True
    assert _recv(receiver) == b"X" * MAX_DATAGRAM_BYTES


def test_socket_is_nonblocking_and_close_on_exec(notifier):
    fd = notifier.fileno()
    assert fd >= 0
    assert fcntl.fcntl(fd, fcntl.F_GETFL) & os.O_NONBLOCK
    assert fcntl.fcntl(fd, fcntl.F_GETFD) & fcntl.FD_CLOEXEC
    assert not os.get_inheritable(fd)


# -- abstract namespace -----------------------------------------------------------------------------------

def test_abstract_socket():
    name = f"hoistctl-test-{os.getpid()}-{uuid.uuid4().hex}"
    receiver = _bind_dgram(b"\0" + name.encode())
    try:
        with SdNotifier({"NOTIFY_SOCKET": "@" + name}) as n:
            assert n.ready() is True
            assert _recv(receiver) == b"READY=1"
            assert n.watchdog() is True
            assert _recv(receiver) == b"WATCHDOG=1"
            assert n.failures == 0
    finally:
        receiver.close()


def test_abstract_name_without_receiver_is_loud():
    name = f"@hoistctl-test-absent-{uuid.uuid4().hex}"
    with pytest.raises(SdNotifyError, match="connection refused") as info:
        SdNotifier({"NOTIFY_SOCKET": name})
    assert name in str(info.value)


# -- disabled and broken configurations -------------------------------------------------------------------

def test_unset_is_a_silent_noop():
    n = SdNotifier({})
    assert not n.enabled and n.fileno() == -1 and n.socket_name is None
    assert n.ready() is False
    assert n.status("x") is False
    assert n.watchdog() is False
    assert n.stopping() is False
    assert n.notify(STATUS="x") is False
    assert n.try_send(b"READY=1") is False
    assert n.failures == 0 and n.last_error is None
    assert n.watchdog_interval_s() is None


def test_default_environment_is_os_environ(monkeypatch, receiver, sock_path):
    monkeypatch.setenv("NOTIFY_SOCKET", str(sock_path))
    monkeypatch.setenv("WATCHDOG_USEC", "2000000")
    monkeypatch.delenv("WATCHDOG_PID", raising=False)
    with SdNotifier() as n:
        assert n.ready() and _recv(receiver) == b"READY=1"
        assert n.watchdog_interval_s() == 1.0


def test_missing_path_raises_naming_it(tmp_path):
    missing = tmp_path / "run" / "notify"
    with pytest.raises(SdNotifyError) as info:
        SdNotifier({"NOTIFY_SOCKET": str(missing)})
    assert str(missing) in str(info.value)
    assert "NOTIFY_SOCKET" in str(info.value) and "no such file" in str(info.value)


def test_regular_file_is_not_a_socket(tmp_path):
    path = tmp_path / "notify"
    path.write_text("")
    with pytest.raises(SdNotifyError, match="not a socket") as info:
        SdNotifier({"NOTIFY_SOCKET": str(path)})
    assert str(path) in str(info.value)


def test_stream_socket_is_not_a_datagram_socket(sock_path):
    server = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    server.bind(str(sock_path))
    server.listen(1)
    try:
        with pytest.raises(SdNotifyError, match="not a datagram socket") as info:
            SdNotifier({"NOTIFY_SOCKET": str(sock_path)})
        assert str(sock_path) in str(info.value)
    finally:
        server.close()


def test_stale_socket_file_is_refused(sock_path):
    _bind_dgram(str(sock_path)).close()  # the file stays, nobody is bound
    with pytest.raises(SdNotifyError, match="connection refused") as info:
        SdNotifier({"NOTIFY_SOCKET": str(sock_path)})
    assert str(sock_path) in str(info.value)


def _construct_as_nobody(notify_socket: str) -> str:
    """Root bypasses file modes: fork, drop to uid/gid 65534 (no exec needed), report the error text."""
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:
        try:
            os.setgroups([])
            os.setgid(65534)
            os.setuid(65534)
            try:
                SdNotifier({"NOTIFY_SOCKET": notify_socket})
                os.write(write_end, b"no error")
            except SdNotifyError as exc:
                os.write(write_end, str(exc).encode())
        finally:
            os._exit(0)
    os.close(write_end)
    try:
        with os.fdopen(read_end, "rb") as pipe:
            message = pipe.read().decode()
    finally:
        os.waitpid(pid, 0)
    return message


def test_permission_denied_is_loud(receiver, sock_path):
    os.chmod(sock_path, 0o000)
    if os.geteuid() != 0:
        with pytest.raises(SdNotifyError) as info:
            SdNotifier({"NOTIFY_SOCKET": str(sock_path)})
        message = str(info.value)
    else:
        message = _construct_as_nobody(str(sock_path))
    assert "permission denied" in message
    assert str(sock_path) in message


@pytest.mark.parametrize(
    "value, reason",
    [("", "absolute path"), ("notify.sock", "absolute path"), ("run/notify", "absolute path"),
     ("@", "abstract socket name"), ("vsock:2:9999", "AF_VSOCK"), ("/" + "x" * 120, "exceed sun_path")],
)
def test_unsupported_addresses_are_loud(value, reason):
    with pytest.raises(SdNotifyError, match=reason) as info:
        SdNotifier({"NOTIFY_SOCKET": value})
    assert repr(value) in str(info.value) and "NOTIFY_SOCKET" in str(info.value)


# -- watchdog ---------------------------------------------------------------------------------------------

def test_watchdog_interval_is_half_of_watchdog_usec():
    assert SdNotifier({"WATCHDOG_USEC": "2000000"}).watchdog_interval_s() == 1.0
    pid = str(os.getpid())
    assert SdNotifier({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": pid}).watchdog_interval_s() == 1.0
    assert SdNotifier({"WATCHDOG_USEC": "3"}).watchdog_interval_s() == 1.5e-6
    assert SdNotifier({"WATCHDOG_PID": pid}).watchdog_interval_s() is None


def test_watchdog_pid_mismatch_gives_none():
    other = str(os.getpid() + 1)
    assert SdNotifier({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": other}).watchdog_interval_s() is None


def test_watchdog_pid_is_checked_at_call_time_after_fork():
    n = SdNotifier({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": str(os.getpid())})
    read_end, write_end = os.pipe()
    pid = os.fork()
    if pid == 0:  # child: same object, different pid
        os.write(write_end, b"none" if n.watchdog_interval_s() is None else b"some")
        os._exit(0)
    os.close(write_end)
    try:
        assert os.read(read_end, 8) == b"none"
    finally:
        os.close(read_end)
        os.waitpid(pid, 0)
    assert n.watchdog_interval_s() == 1.0


@pytest.mark.parametrize("value", ["", "abc", "-5", "+5", " 100", "100 ", "1.5", "1e6", "0", "²",
                                   str(2**64 - 1), str(2**64)])
def test_bad_watchdog_usec_names_variable_and_value(value):
    with pytest.raises(SdNotifyError) as info:
        parse_watchdog_usec(value)
    assert "WATCHDOG_USEC" in str(info.value) and repr(value) in str(info.value)
    with pytest.raises(SdNotifyError, match="WATCHDOG_USEC") as info:
        SdNotifier({"WATCHDOG_USEC": value})
    assert repr(value) in str(info.value)


def test_parse_watchdog_usec_valid_values():
    assert parse_watchdog_usec("2000000") == 2_000_000
    assert parse_watchdog_usec("1") == 1
    assert parse_watchdog_usec(str(2**64 - 2)) == 2**64 - 2
    with pytest.raises(SdNotifyError, match="MY_VAR='x'"):
        parse_watchdog_usec("x", name="MY_VAR")


@pytest.mark.parametrize("value", ["", "0", "-1", "abc", "12x"])
def test_bad_watchdog_pid_names_variable(value):
    with pytest.raises(SdNotifyError, match="WATCHDOG_PID") as info:
        SdNotifier({"WATCHDOG_USEC": "2000000", "WATCHDOG_PID": value})
    assert repr(value) in str(info.value)


# -- failures during operation: counted, never raised ------------------------------------------------------

def test_receiver_going_away_is_a_counted_failure(notifier, receiver, sock_path):
    assert notifier.ready() and _recv(receiver) == b"READY=1"

    receiver.close()  # socket file still there, nobody bound
    assert notifier.watchdog() is False
    assert notifier.failures == 1
    assert notifier.last_error.errno == errno.ECONNREFUSED

    os.unlink(sock_path)  # and now the path is gone too
    assert notifier.watchdog() is False
    assert notifier.status("still alive") is False
    assert notifier.failures == 3
    assert notifier.last_error.errno == errno.ENOENT

    # the manager re-creates its socket (daemon-reexec): the next message reaches it, nothing is sticky
    again = _bind_dgram(str(sock_path))
    try:
        assert notifier.watchdog() is True
        assert _recv(again) == b"WATCHDOG=1"
        assert notifier.failures == 3
    finally:
        again.close()


def test_full_receiver_queue_fails_fast_instead_of_blocking(notifier, receiver):
    sent = 0
    for _ in range(100_000):  # bounded: the queue (net.unix.max_dgram_qlen / buffers) fills long before
        if not notifier.watchdog():
            break
        sent += 1
    else:
        pytest.fail("receiver queue never filled")
    assert sent > 0 and notifier.failures == 1
    assert notifier.last_error.errno in (errno.EAGAIN, errno.EWOULDBLOCK)
    assert _recv(receiver) == b"WATCHDOG=1"  # draining makes room again
    assert notifier.watchdog() is True


def test_close_then_send_is_counted(receiver, sock_path):
    n = SdNotifier({"NOTIFY_SOCKET": str(sock_path)})
    n.close()
    n.close()  # idempotent
    assert n.enabled and n.fileno() == -1
    assert n.ready() is False
    assert n.failures == 1 and n.last_error.errno == errno.EBADF
    assert "closed" in repr(n)
    _assert_queue_empty(receiver)


def test_unencodable_status_is_counted_not_raised(notifier, receiver):
    class Bad:
        def __str__(self):
            raise RuntimeError("boom")

    assert notifier.status(Bad()) is False
    assert notifier.failures == 1 and "boom" in str(notifier.last_error)
    assert notifier.try_send("not bytes") is False  # a caller bug still must not escape
    assert notifier.failures == 2
    _assert_queue_empty(receiver)
