"""Bridge from the control loop to the Zenoh telemetry publisher.

``TelemetryTap.publish(sample)`` is the loop's ``publish`` hook: it fills one preallocated state record
(a list in ``STATE_FIELDS`` order) from the service's current values and the loop's ``CycleSample`` and
offers it to ``TelemetryPublisher.submit`` (try semantics: a full queue drops and counts, never
waits). The records form a ring of ``queue capacity + 2``: the ring index only advances when a record
was accepted, so the loop never overwrites a record that is still queued or being encoded (at most
``capacity`` queued + 1 in the encoder).

Loop faults and the final stop go on the reliable events channel from here. Interlock transitions:
if the service has an event log (``service.events``, controller/safety/events.py) its owner registers
``tap.event_sink`` with ``EventLog.add_sink`` (controller/service/runner.py does) and the log's records
(transition, ack, stop, start) are forwarded as they reach disk; the tap then emits no transitions of
its own. Without an event log it emits ``interlock`` events on every state/reason change. The status
queryable answers with ``status()`` (computed on a Zenoh thread, never the loop's).

``with_publish(components, tap)`` gives a components object whose phases are the original bound methods
(instance attributes: zero extra calls per phase) plus ``publish``; the runtime calls ``publish`` only
when a components class overrides it, so the service classes stay unchanged.
"""
from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from io_adapters.telemetry import (FIELD_INDEX, AuthOptions, TelemetryPublisher, TlsOptions, json_safe, load_key,
                                   new_record, zenoh_config)

from controller.safety.interlock import REASON_NAMES, STATE_NAMES
from controller.law.pipeline import K_DMAX, K_DMIN, K_F1S, K_F2S, K_FDA, K_FDNOM
from controller.runtime import LoopComponents

__all__ = ["TelemetryTap", "with_publish", "zenoh_config_from", "auth_key_path", "auth_key_from", "open_tap",
           "event_to_publisher"]

_F = FIELD_INDEX
# what the wrapper takes from the wrapped components: the phases and the lifecycle callbacks
_DELEGATED = ("read", "update", "enforce_limits", "write", "failsafe", "on_configure", "on_activate", "on_deactivate",
              "on_cleanup", "on_shutdown", "on_error")


def _resolve(path: str, base: Path | None) -> str:
    p = Path(path)
    if not p.is_absolute() and base is not None:
        p = base / p
    return str(p)


_CREDENTIALS = "$CREDENTIALS_DIRECTORY/"
#: the systemd credential systemd/hoistctl.service loads (LoadCredential=telemetry.key:/etc/hoistctl/telemetry.key)
CREDENTIAL_NAME = "telemetry.key"


def auth_key_path(tcfg: Mapping[str, Any], base_dir: str | Path | None = None) -> str:
    """The resolved ``telemetry.auth_key_file`` ("" when unset). A value starting with
    ``$CREDENTIALS_DIRECTORY/`` names a systemd credential (``LoadCredential=``: a copy readable only by
    the service user, systemd/hoistctl.service); other relative paths are relative to ``base_dir``. When
    the value is "" but the process was started with the ``telemetry.key`` credential (the shipped unit
    loads it, so the deployment is authenticated by default), that credential is the key: a service
    given a key never runs open."""
    raw = tcfg["auth_key_file"]
    if not raw:
        cred = os.environ.get("CREDENTIALS_DIRECTORY")
        if cred and (Path(cred) / CREDENTIAL_NAME).is_file():
            return str(Path(cred) / CREDENTIAL_NAME)
        return ""
    if raw.startswith(_CREDENTIALS):
        cred = os.environ.get("CREDENTIALS_DIRECTORY")
        if not cred:
            raise ValueError(f"telemetry.auth_key_file = {raw!r}: $CREDENTIALS_DIRECTORY is not set (the key is "
                             "a systemd credential: start the service with systemctl, or point "
                             "auth_key_file at the key file)")
        return str(Path(cred) / raw[len(_CREDENTIALS):])
    return _resolve(raw, Path(base_dir) if base_dir is not None else None)


def auth_key_from(tcfg: Mapping[str, Any], base_dir: str | Path | None = None) -> bytes | None:
    """The site key of ``telemetry.auth_key_file`` (None: unauthenticated telemetry). Refuses a key file
    with group/world permissions or a foreign owner, naming the field. Not RT-safe."""
    path = auth_key_path(tcfg, base_dir)
    return load_key(path, "telemetry.auth_key_file") if path else None


def zenoh_config_from(tcfg: Mapping[str, Any], base_dir: str | Path | None = None):
    """``zenoh.Config`` from a ``[telemetry]`` section. Relative file paths are taken relative to
    ``base_dir`` (the configuration file's folder). Raises ValueError naming the telemetry.* field.
    Not RT-safe."""
    base = Path(base_dir) if base_dir is not None else None
    tls = None
    if tcfg["tls_root_ca"]:
        tls = TlsOptions(root_ca=_resolve(tcfg["tls_root_ca"], base),
                         certificate=_resolve(tcfg["tls_certificate"], base) if tcfg["tls_certificate"] else "",
                         private_key=_resolve(tcfg["tls_private_key"], base) if tcfg["tls_private_key"] else "",
                         mtls=bool(tcfg["tls_mtls"]))
    elif tcfg["tls_certificate"] or tcfg["tls_private_key"] or tcfg["tls_mtls"]:
        raise ValueError("telemetry.tls_root_ca is empty but telemetry.tls_certificate / tls_private_key / "
                         "tls_mtls are set: TLS needs the CA certificate")
    auth = None
    if tcfg["auth_user"] or tcfg["auth_password_file"] or tcfg["auth_dictionary_file"]:
        password = ""
        if tcfg["auth_password_file"]:
            pf = Path(_resolve(tcfg["auth_password_file"], base))
            try:
                password = pf.read_text().strip()
            except OSError as exc:
                raise ValueError(f"telemetry.auth_password_file = {str(pf)!r}: cannot read: {exc}") from None
            if not password:
                raise ValueError(f"telemetry.auth_password_file = {str(pf)!r}: file is empty")
        if bool(tcfg["auth_user"]) != bool(password):
            raise ValueError("telemetry.auth_user and telemetry.auth_password_file must be set together")
        auth = AuthOptions(user=tcfg["auth_user"], password=password,
                           dictionary_file=_resolve(tcfg["auth_dictionary_file"], base)
                           if tcfg["auth_dictionary_file"] else "")
    acl = None
    if tcfg["acl_file"]:
        af = Path(_resolve(tcfg["acl_file"], base))
        try:
            acl = af.read_text()
        except OSError as exc:
            raise ValueError(f"telemetry.acl_file = {str(af)!r}: cannot read: {exc}") from None
    auth_key_from(tcfg, base)   # the site key is checked (mode, owner, length) with the other files
    try:
        return zenoh_config(tcfg["mode"], tcfg["listen"], tcfg["connect"], loopback_only=tcfg["loopback_only"],
                            tls=tls, auth=auth, access_control=acl)
    except ValueError as exc:
        raise ValueError(f"[telemetry] {exc}") from None


class TelemetryTap:
    """Loop -> publisher bridge for one ``HoistService``. Construct before the ``ControlLoop`` (the loop
    looks up ``publish`` when it is built), then ``bind(loop)``. Not RT-safe to construct."""

    def __init__(self, publisher: TelemetryPublisher, service, decimation: int = 1, config_hash: str = "",
                 extra_status: Callable[[], Mapping[str, Any]] | None = None) -> None:
        if not isinstance(decimation, int) or decimation < 1:
            raise ValueError(f"telemetry.decimation = {decimation!r}: must be an int >= 1")
        self.publisher = publisher
        self.service = service
        self.decimation = decimation
        self.config_hash = config_hash
        self.extra_status = extra_status
        self.loop = None
        self._started = time.monotonic()
        self._ring = [new_record() for _ in range(publisher.slot.capacity + 2)]
        self._i = 0
        self._n = 0
        self.seq = 0                 # samples offered (after decimation); gaps downstream = losses
        self.offered = 0
        self._submit = publisher.submit
        self._slot = publisher.slot
        self._last_ilk = (-1, -1)
        self._last_faulted = False
        self.events_sent = 0
        self.events_dropped = 0
        self.closed = False
        publisher._status_fn = self.status
        # an interlock event log (controller/safety/events.py) attached to the service is the authority for
        # transitions/acks/stop: its owner registers event_sink (controller/service/runner.py does), and the tap
        # does not emit its own "interlock" events (they would be duplicates)
        log = getattr(service, "events", None)
        self.event_log_connected = log is not None and callable(getattr(log, "add_sink", None))

    def bind(self, loop) -> None:
        """Give the tap the loop (status: lifecycle, timing; stop hook closes the publisher)."""
        self.loop = loop
        loop.add_stop_hook(self.close)

    # -- control-loop side ------------------------------------------------------------------------------
    def publish(self, sample) -> None:
        """The loop's publish hook. RT-safe: fills a preallocated record, no I/O, no logging, no waiting;
        allocates only Python floats (and an event dict on an interlock transition)."""
        svc = self.service
        ilk = svc.interlock
        st, rs = ilk.state, ilk.reason
        if st != self._last_ilk[0] or rs != self._last_ilk[1]:
            self._interlock_event(st, rs)   # no-op while an event log is connected
        if sample.faulted != self._last_faulted:
            self._last_faulted = sample.faulted
            if sample.faulted:
                self._event("loop_fault", error=str(self.loop.last_error if self.loop is not None else ""))
        n = self._n
        self._n = n + 1
        if n % self.decimation:
            return
        r = self._ring[self._i]
        m = svc.m
        out = svc.out
        r[0] = self.seq
        r[1] = svc.clock_s()
        r[2] = svc.l0 - m.s
        r[3] = m.T1
        r[4] = m.T2
        eta = svc.eta
        r[5] = eta
        r[6] = eta - svc.eta_s
        r[7] = svc.margin
        r[8] = out[K_FDNOM]
        r[9] = out[K_FDA]
        r[10] = out[K_DMIN]
        r[11] = out[K_DMAX]
        r[12] = out[K_F1S]
        r[13] = out[K_F2S]
        i_cmd = svc.I_cmd
        r[14] = i_cmd[0]
        r[15] = i_cmd[1]
        r[16] = m.I1
        r[17] = m.I2
        r[18] = st
        r[19] = sample.step_ns // 1000
        r[20] = rs
        r[21] = sample.wake_latency_ns // 1000
        r[22] = sample.cycle
        r[23] = sample.overruns
        r[24] = self._slot.dropped
        r[25] = svc.eta_max
        self.seq += 1
        self.offered += 1
        if self._submit(r):
            i = self._i + 1
            self._i = 0 if i == len(self._ring) else i

    def _interlock_event(self, st: int, rs: int) -> None:
        prev = self._last_ilk
        self._last_ilk = (st, rs)
        if self.event_log_connected:
            return
        self._event("interlock", frm=STATE_NAMES[prev[0]] if prev[0] >= 0 else None, to=STATE_NAMES[st],
                    reason=REASON_NAMES[rs] if 0 <= rs < len(REASON_NAMES) else str(rs),
                    eta=float(self.service.eta))

    def _event(self, kind: str, **fields: Any) -> None:
        if self.publisher.event(kind, float(self.service.clock_s()), **fields):
            self.events_sent += 1
        else:
            self.events_dropped += 1

    def event_sink(self, record: Mapping[str, Any]) -> None:
        """Event-log sink (controller/safety/events.py): forward one event record to the reliable events
        channel. RT-safe in the same sense as ``publish`` (queue only)."""
        event_to_publisher(self.publisher, record)

    # -- status queryable (Zenoh thread) ---------------------------------------------------------------
    def status(self) -> dict:
        """JSON document of the status queryable. Not RT-safe (allocates); runs on a Zenoh thread."""
        svc = self.service
        ilk = svc.interlock
        doc: dict[str, Any] = {
            "lifecycle": str(self.loop.state) if self.loop is not None else "UNBOUND",
            "interlock": {"state": STATE_NAMES[ilk.state], "reason": REASON_NAMES[ilk.reason]
                          if 0 <= ilk.reason < len(REASON_NAMES) else str(ilk.reason),
                          "transitions": ilk.transitions},
            "config_hash": self.config_hash,
            "uptime_s": time.monotonic() - self._started,
            "strategy": svc.cfg["service"]["strategy"],
            "telemetry": {"offered": self.offered, "decimation": self.decimation, "events_sent": self.events_sent,
                          "events_dropped": self.events_dropped},
        }
        faults = {"service_failsafe_calls": svc.faults}
        if self.loop is not None:
            snap = self.loop.stats_snapshot()
            doc["loop"] = {k: snap[k] for k in ("rate_hz", "cycles", "overruns", "skipped_periods", "late_wakeups",
                                                "wake_latency", "step", "running", "stop_reason")}
            faults.update(loop_faults=snap["faults"], phase_errors=snap["phase_errors"],
                          failsafe_errors=snap["failsafe_errors"], publish_errors=snap["publish_errors"],
                          last_error=snap["last_error"])
        io_stats = getattr(svc.io, "stats", None)
        if callable(io_stats):
            try:
                faults["input_faults"] = io_stats().get("input_faults")
            except Exception as exc:  # a status reply must not fail because of a counter
                faults["input_faults"] = f"unavailable: {exc!r}"
        doc["faults"] = faults
        adv = getattr(svc, "advisory", None)
        if adv is not None:
            doc["advisory"] = adv.as_dict()
        if self.extra_status is not None:
            doc.update(self.extra_status())
        return json_safe(doc)

    # -- shutdown ---------------------------------------------------------------------------------------
    def close(self) -> None:
        """Send a final lifecycle event, drain and close the publisher (liveliness token goes away).
        Idempotent. Not RT-safe (joins the publisher thread): a stop hook."""
        if self.closed:
            return
        self.closed = True
        loop = self.loop   # a stop hook runs before the loop records its stop_reason: report what is known
        self._event("service_stopping", lifecycle=str(loop.state) if loop is not None else "UNBOUND",
                    stop_requested=bool(loop is not None and loop.stop_requested),
                    loop_faults=loop.faults if loop is not None else 0)
        self.publisher.close()


def event_to_publisher(publisher: TelemetryPublisher, record: Mapping[str, Any]) -> bool:
    """Turn an event-log record (a dict with at least ``kind``; ``t`` optional) into a
    ``publisher.event`` call; the other keys travel as event fields. Keys that clash with the event
    envelope (schema, v, seq) are renamed ``log_<key>``. Returns False if the event queue was full."""
    rec = dict(record)
    kind = str(rec.pop("kind", rec.pop("type", "event")))
    t = rec.pop("t", None)
    if t is None:
        t = rec.pop("time", 0.0)
    try:
        t = float(t)
    except (TypeError, ValueError):
        t = 0.0
    fields = {}
    for k, v in rec.items():
        fields[f"log_{k}" if k in ("schema", "v", "seq") else str(k)] = v
    return publisher.event(kind, t, **fields)


@LoopComponents.register
class _Published:
    """Components wrapper, a virtual ``LoopComponents``: its phases, lifecycle callbacks and ``publish``
    are instance attributes holding the wrapped object's bound methods and the tap's ``publish``, so the
    loop calls them directly (no extra call per phase)."""

    def __init__(self, inner: LoopComponents, publish: Callable) -> None:
        self.inner = inner
        for name in _DELEGATED:
            setattr(self, name, getattr(inner, name))
        self.publish = publish

    def __getattr__(self, name: str):  # anything else (service, node, now, ...) from the wrapped object
        return getattr(self.__dict__["inner"], name)


def with_publish(components: LoopComponents, tap: "TelemetryTap | None") -> LoopComponents:
    """``components`` unchanged if ``tap`` is None, else a wrapper whose ``publish`` is ``tap.publish``.
    Not RT-safe (set-up)."""
    if tap is None:
        return components
    return _Published(components, tap.publish)


def open_tap(cfg, service, *, force: bool = False, warn=None) -> TelemetryTap | None:
    """Open the publisher from ``cfg["telemetry"]`` and return a tap, or None when telemetry is disabled
    (unless ``force``) or the session cannot be opened (reported through ``warn``; the control service
    never depends on telemetry). Configuration mistakes raise ValueError naming the field. Not RT-safe."""
    tcfg = cfg["telemetry"]
    if not (tcfg["enabled"] or force):
        return None
    base = Path(cfg.path).parent if getattr(cfg, "path", None) else None
    zcfg = zenoh_config_from(tcfg, base)
    key = auth_key_from(tcfg, base)
    warn = warn if warn is not None else (lambda msg: print(msg, file=sys.stderr))
    try:
        pub = TelemetryPublisher(cfg["service"]["site"], cfg["service"]["unit"], zcfg, 1,
                                 capacity=tcfg["queue_capacity"], auth_key=key)
    except ValueError:
        raise
    except Exception as exc:  # zenoh.ZError: port in use, bad certificate, ...
        warn(f"hoistctl: telemetry disabled: cannot open the Zenoh session on {tcfg['listen'] or tcfg['connect']}: "
             f"{exc}")
        return None
    return TelemetryTap(pub, service, decimation=tcfg["decimation"], config_hash=cfg.hash)
