"""Authenticated telemetry payloads: an HMAC-SHA256 tag per state sample, event and status reply.

Zenoh's pub/sub delivers whatever any session on the same network puts on a key expression, so a
reader cannot tell the service's samples from a forger's by the transport alone. Every payload the
service sends therefore carries a Zenoh attachment (docs/telemetry.md: Authenticity)::

    attachment = MAGIC(4) | session_id(16) | seq(u64 BE) | t_ns(u64 BE) | tag(32)
    tag = HMAC-SHA256(K, MAGIC | len(key_expr) | key_expr | session_id | seq | t_ns | len(nonce) | nonce | payload)

with K the site key (``telemetry.auth_key_file``). The key expression in the tag stops a genuine
event being replayed as a state sample (or onto another hoist); ``seq`` increases strictly within one
publisher session (a random ``session_id`` per process), so a reader rejects a re-sent sample; ``t_ns``
(wall clock) bounds how old a sample of a session the reader has not seen yet may be. A status reply
is bound to the reader's random query ``nonce``, so an old reply cannot answer a new query.
Not RT-safe (allocates): the publisher thread signs, never the control loop.
"""
from __future__ import annotations

import hashlib
import hmac
import itertools
import os
import stat
import struct
import time
from collections import OrderedDict
from pathlib import Path

MAGIC = b"HMA1"
_HDR = struct.Struct(">16sQQ")              # session_id, seq, t_ns
TAG_LEN = 32
ATTACHMENT_LEN = len(MAGIC) + _HDR.size + TAG_LEN
MIN_KEY_BYTES = 16
NONCE_LEN = 16
#: verdicts of Verifier.verify
OK, FORGED, REPLAYED, STALE = "ok", "forged", "replayed", "stale"


def load_key(path: str | os.PathLike, field: str = "telemetry.auth_key_file") -> bytes:
    """The site key from ``path``: a regular file owned by root or by this process's user, with no
    group/world permission bits, holding at least 16 bytes (surrounding whitespace is stripped, so a
    hex line from ``head -c 32 /dev/urandom | od -An -tx1 | tr -d ' \\n'`` works). ValueError names
    ``field``, the file and what is wrong. Not RT-safe."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise ValueError(f"{field} = {str(p)!r}: cannot stat: {exc.strerror or exc}") from None
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"{field} = {str(p)!r}: not a regular file")
    mode = stat.S_IMODE(st.st_mode)
    if mode & 0o077:
        raise ValueError(f"{field} = {str(p)!r}: mode {mode:04o} gives group/world access; the site key must be "
                         f"owner-only (chmod 0400 or 0600)")
    if st.st_uid not in (0, os.geteuid()):
        raise ValueError(f"{field} = {str(p)!r}: owned by uid {st.st_uid}; must be owned by root (uid 0) or "
                         f"by the user reading it (uid {os.geteuid()})")
    try:
        key = p.read_bytes().strip()
    except OSError as exc:
        raise ValueError(f"{field} = {str(p)!r}: cannot read: {exc.strerror or exc}") from None
    if len(key) < MIN_KEY_BYTES:
        raise ValueError(f"{field} = {str(p)!r}: key has {len(key)} bytes, needs at least {MIN_KEY_BYTES}")
    return key


def _mac(key: bytes, key_expr: str, hdr: bytes, nonce: bytes, payload: bytes) -> bytes:
    ke = key_expr.encode()
    m = hmac.new(key, MAGIC, hashlib.sha256)
    m.update(struct.pack(">H", len(ke)) + ke + hdr + struct.pack(">H", len(nonce)) + nonce)
    m.update(payload)
    return m.digest()


class Signer:
    """Publisher side: one per process (a fresh random session id). Not RT-safe. The publisher thread
    and the Zenoh status callback share it: ``next()`` on an ``itertools.count`` is atomic under the GIL,
    so no two payloads get the same seq."""

    def __init__(self, key: bytes) -> None:
        self._key = bytes(key)
        self.session_id = os.urandom(16)
        self._seq = itertools.count(1)

    def sign(self, key_expr: str, payload: bytes, nonce: bytes = b"") -> bytes:
        """The attachment for ``payload`` put on ``key_expr`` (``nonce``: the query's, for a reply)."""
        hdr = _HDR.pack(self.session_id, next(self._seq), time.time_ns())
        return MAGIC + hdr + _mac(self._key, key_expr, hdr, nonce, payload)


class Verifier:
    """Reader side: checks the tag, the per-session sequence and the age of a new session's first sample.

    ``max_age_s``: how far (wall clock, either way) a sample's ``t_ns`` may be from the reader's clock
    when its session is new to the reader [s]; the service and the tools share a host or an NTP-synced
    plant network. ``max_sessions``: publisher sessions remembered per key expression (oldest forgotten).
    Counters: ``forged`` (no/garbled attachment or wrong tag), ``replayed`` (non-increasing seq within a
    session), ``stale`` (unknown session with an old timestamp). Not RT-safe."""

    def __init__(self, key: bytes, max_age_s: float = 30.0, max_sessions: int = 64) -> None:
        self._key = bytes(key)
        self._max_age_ns = int(max_age_s * 1e9)
        self._max_sessions = max_sessions
        self._last: OrderedDict[tuple[str, bytes], int] = OrderedDict()
        self.forged = 0
        self.replayed = 0
        self.stale = 0

    def _tag_ok(self, key_expr: str, payload: bytes, attachment: bytes | None, nonce: bytes):
        if attachment is None or len(attachment) != ATTACHMENT_LEN or not attachment.startswith(MAGIC):
            return None
        hdr = attachment[len(MAGIC):len(MAGIC) + _HDR.size]
        tag = attachment[len(MAGIC) + _HDR.size:]
        if not hmac.compare_digest(tag, _mac(self._key, key_expr, hdr, nonce, payload)):
            return None
        return _HDR.unpack(hdr)

    def verify(self, key_expr: str, payload: bytes, attachment: bytes | None, nonce: bytes = b"") -> str:
        """OK, FORGED, REPLAYED or STALE for one received payload (and counts the rejections)."""
        parts = self._tag_ok(key_expr, payload, attachment, nonce)
        if parts is None:
            self.forged += 1
            return FORGED
        sid, seq, t_ns = parts
        k = (key_expr, sid)
        last = self._last.get(k)
        if last is None:
            if abs(time.time_ns() - t_ns) > self._max_age_ns:
                self.stale += 1
                return STALE
            if len(self._last) >= self._max_sessions:
                self._last.popitem(last=False)
        elif seq <= last:
            self.replayed += 1
            return REPLAYED
        self._last[k] = seq
        self._last.move_to_end(k)
        return OK

    def counters(self) -> dict[str, int]:
        return {"forged": self.forged, "replayed": self.replayed, "stale": self.stale}
