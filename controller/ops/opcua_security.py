"""Security of the OPC UA server: endpoint checks, the user database, the read-only permission rules
and the application certificate. See docs/opcua.md "Security". Not RT-safe (tool start-up).

Defaults are closed: Basic256Sha256 Sign&Encrypt only, user/password identity only, anonymous off.
``--allow-anonymous-loopback`` adds an unencrypted endpoint for anonymous readers, and only when the
endpoint's host is a loopback address. No identity is ever mapped to the admin role, and the permission
rules leave out every service that changes anything (Write, Call, HistoryUpdate, node management).
"""
from __future__ import annotations

import hmac
import ipaddress
import os
import stat
from pathlib import Path
from urllib.parse import urlparse

from asyncua import ua
from asyncua.crypto.permission_rules import USER_TYPES, PermissionRuleset, User, UserRole


class OptionError(ValueError):
    """A bad command-line option; the message names the option."""


def parse_endpoint(url: str) -> tuple[str, int]:
    """(host, port) of ``opc.tcp://HOST:PORT[/path]``; OptionError naming --endpoint otherwise.
    Not RT-safe."""
    try:
        u = urlparse(url)
        port = u.port
    except ValueError as exc:
        raise OptionError(f"--endpoint {url!r}: {exc}") from None
    if u.scheme != "opc.tcp" or not u.hostname or port is None:
        raise OptionError(f"--endpoint {url!r}: must be opc.tcp://HOST:PORT (e.g. opc.tcp://127.0.0.1:4840)")
    if not 0 < port < 65536:
        raise OptionError(f"--endpoint {url!r}: port {port} not in 1..65535")
    return u.hostname, port


def is_loopback(host: str) -> bool:
    """True for an IP literal in 127.0.0.0/8 or ::1 (names are not trusted: they may resolve
    elsewhere). Not RT-safe."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def load_users(path: str) -> dict[str, str]:
    """``user:password`` lines (``#`` comments, blank lines ignored), the same format as the Zenoh
    ``auth_dictionary_file`` (docs/telemetry.md). The file must not be readable by group or others.
    Not RT-safe."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
        text = p.read_text()
    except OSError as exc:
        raise OptionError(f"--users-file {path!r}: {exc.strerror or exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise OptionError(f"--users-file {path!r}: mode {stat.S_IMODE(mode):o} lets group/others read the "
                          f"passwords; chmod 600 it")
    users: dict[str, str] = {}
    for n, line in enumerate(text.splitlines(), 1):
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        user, sep, pw = line.partition(":")
        if not sep or not user or not pw:
            raise OptionError(f"--users-file {path!r} line {n}: expected user:password")
        if user in users:
            raise OptionError(f"--users-file {path!r} line {n}: user {user!r} listed twice")
        users[user] = pw
    if not users:
        raise OptionError(f"--users-file {path!r}: no user:password line")
    return users


class ReadOnlyUserManager:
    """Maps a session identity to a role: a listed user with the right password -> User; anonymous ->
    Anonymous only when allowed; everything else (unknown users, wrong passwords) -> refused.
    Never Admin: asyncua lets Admin write whatever the AccessLevel says."""

    def __init__(self, users: dict[str, str], allow_anonymous: bool) -> None:
        self._users = {u: pw.encode() for u, pw in users.items()}
        self._allow_anonymous = allow_anonymous

    def get_user(self, iserver, username=None, password=None, certificate=None) -> User | None:
        # ``certificate`` is the channel's application certificate for every token type; X509 identity
        # tokens are never offered (configure_server), so no user name means an anonymous token here
        """asyncua UserManager hook: the session's User, or None to refuse it. Not RT-safe."""
        if username is None:
            return User(role=UserRole.Anonymous) if self._allow_anonymous else None
        if password is None:
            return None
        expected = self._users.get(username)
        pw = password.encode() if isinstance(password, str) else bytes(password)
        # compare even for unknown users so that the reply time does not tell which names exist
        ok = hmac.compare_digest(pw, expected if expected is not None else b"\0" * max(1, len(pw)))
        return User(role=UserRole.User, name=username) if ok and expected is not None else None


#: services that change nothing: sessions, read, browse, subscriptions, history read
_WRITING = {ua.ObjectIds.WriteRequest_Encoding_DefaultBinary, ua.ObjectIds.CallRequest_Encoding_DefaultBinary}
READ_ONLY_TYPES = frozenset(ua.NodeId(t) for t in USER_TYPES if t not in _WRITING)


class ReadOnlyRuleset(PermissionRuleset):
    """User and Anonymous sessions may use ``READ_ONLY_TYPES`` only: a Write request is answered with
    BadUserAccessDenied before it reaches the address space (where CurrentRead-only AccessLevel refuses it
    a second time)."""

    def check_validity(self, user, action_type_id, body) -> bool:
        """asyncua PermissionRuleset hook: may ``user`` send a request of this type. Not RT-safe."""
        return (user is not None and user.role in (UserRole.User, UserRole.Anonymous)
                and action_type_id in READ_ONLY_TYPES)


def file_format(path: str) -> str:
    """"pem" or "der" by content (asyncua guesses from the file name; ``server.key`` is usually PEM).
    Not RT-safe."""
    return "pem" if b"-----BEGIN" in Path(path).read_bytes()[:4096] else "der"


def check_key_file(path: str, option: str) -> None:
    """The private key must be readable, unencrypted PEM/DER and not readable by group or others. Not RT-safe."""
    from cryptography.hazmat.primitives import serialization

    try:
        mode = os.stat(path).st_mode
        data = Path(path).read_bytes()
    except OSError as exc:
        raise OptionError(f"{option} {path!r}: {exc.strerror or exc}") from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise OptionError(f"{option} {path!r}: mode {stat.S_IMODE(mode):o} lets group/others read the key; "
                          f"chmod 600 it")
    load = serialization.load_pem_private_key if file_format(path) == "pem" else serialization.load_der_private_key
    try:
        load(data, password=None)
    except (ValueError, TypeError) as exc:
        raise OptionError(f"{option} {path!r}: not an unencrypted PEM or DER private key ({exc})") from None


def certificate_uri(path: str) -> str | None:
    """The URI in the certificate's subjectAltName (the OPC UA ApplicationUri), or None. OptionError
    naming --certificate if the file is not a PEM/DER certificate. Not RT-safe."""
    from cryptography import x509

    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise OptionError(f"--certificate {path!r}: {exc.strerror or exc}") from None
    try:
        cert = x509.load_pem_x509_certificate(data) if b"-----BEGIN" in data else x509.load_der_x509_certificate(data)
    except ValueError as exc:
        raise OptionError(f"--certificate {path!r}: not a PEM or DER certificate ({exc})") from None
    try:
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    except x509.ExtensionNotFound:
        return None
    uris = san.get_values_for_type(x509.UniformResourceIdentifier)
    return uris[0] if uris else None
