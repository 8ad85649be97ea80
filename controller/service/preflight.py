"""The start-up checks of the deployed service beyond the schema: what `hoistctl run` verifies before it
opens the CAN bus, and exactly what `hoistctl check-config` runs (one function, `check_start`), so that a
configuration check-config calls valid is one the service starts with.

* rate versus step: the control period must be a whole number of model steps (`model.dt`); the
  CAN-attached plant of every bench (`hoistctl plant`, demo, soak) steps the model that many times per
  period, and a deployed configuration is the one its bench ran.
* telemetry (when enabled): the key expression (`service.site`, `service.unit` plain chunks), the
  endpoint policy (`telemetry.loopback_only`), the TLS, authentication and ACL files, and every
  `telemetry.listen` port free: one instance per hoist, a second service refuses to start.
* the degraded modes: the passive setting (`service.passive_I1_A`, `passive_I2_A`) within what the
  drivers carry (`actuator.Imax`); offline studies that lower Imax are not refused for it (the fallback
  table clamps), a deployed service is.
* the event log (`events.log_path`): not a directory, its folder creatable and writable, and no other
  process holding its single-writer lock (the holder's pid is named).

Each problem is a ConfigError naming the field and the value. Not RT-safe (start-up only).
"""
from __future__ import annotations

import errno
import os
import socket
from pathlib import Path

from plant_sim.config.fields import ConfigError, show

__all__ = ["check_start", "check_rate_vs_step", "check_passive_setting", "check_telemetry", "check_event_log", "check_advisory", "listen_port_free"]


def check_start(cfg, *, ports: bool = True) -> None:
    """Every start-up check of the service (module docstring); raises ConfigError on the first problem.
    ports=False skips the free-port probe (a caller that opens the session itself right after)."""
    check_rate_vs_step(cfg)
    check_passive_setting(cfg)
    check_telemetry(cfg, ports=ports)
    check_event_log(cfg)
    check_advisory(cfg)


def check_advisory(cfg) -> None:
    """The advisory table (advisory.table) loads and validates: a bad table refuses the start."""
    from controller.safety.advisory import AdvisoryTableError
    from controller.service.advisory_port import load_table
    try:
        load_table(cfg)
    except AdvisoryTableError as exc:
        raise ConfigError(str(exc)) from None


def check_rate_vs_step(cfg) -> None:
    rate = cfg["service"]["control_rate_hz"]
    dt = cfg["model"]["dt"]
    period = 1.0 / rate
    # n = T / dt must be a whole number >= 1 (the plant's RK4 steps per control period)
    n = round(period / dt)
    if n < 1 or abs(n * dt - period) > 1e-9 * period:
        raise ConfigError(f"service.control_rate_hz = {rate:g} Hz: the control period {period:.6g} s must be a whole "
                          f"number of model steps model.dt = {dt:g} s ({period / dt:.4g} steps); e.g. "
                          f"{1.0 / (max(n, 1) * dt):g} Hz")


def check_passive_setting(cfg) -> None:
    Imax = cfg["actuator"]["Imax"]
    for k in ("passive_I1_A", "passive_I2_A"):
        if cfg["service"][k] > Imax:
            raise ConfigError(f"service.{k} = {cfg['service'][k]} A must be <= actuator.Imax = {Imax} A (the "
                              f"passive fallback must be a current the drivers can carry; rerun hoistctl passive)")


def check_telemetry(cfg, *, ports: bool = True) -> None:
    tcfg = cfg["telemetry"]
    if not tcfg["enabled"]:
        return
    from io_adapters.telemetry.publisher import key_prefix

    from controller.service.telemetry_tap import zenoh_config_from

    svc = cfg["service"]
    try:
        key_prefix(svc["site"], svc["unit"])
    except ValueError as exc:
        raise ConfigError(str(exc).replace("telemetry: site", "service.site").replace("telemetry: unit",
                                                                                        "service.unit")) from None
    base = Path(cfg.path).parent if getattr(cfg, "path", None) else None
    try:
        zenoh_config_from(tcfg, base)
    except ValueError as exc:
        msg = str(exc).removeprefix("[telemetry] ").removeprefix("telemetry: ")
        for role in ("listen", "connect"):   # an endpoint problem names its field
            if msg.startswith(f"{role} endpoint"):
                msg = f"telemetry.{role}: {msg}"
        raise ConfigError(msg if msg.startswith("telemetry.") else f"[telemetry] {msg}") from None
    if ports:
        for ep in tcfg["listen"]:
            problem = listen_port_free(ep)
            if problem:
                raise ConfigError(f"telemetry.listen = {ep!r}: {problem}")


def listen_port_free(endpoint: str) -> str | None:
    """None if a listener could bind the host:port of `endpoint` (tcp/ or tls/) now, else why not. The same
    bind Zenoh does (SO_REUSEADDR), so a port another process listens on is reported taken. Not RT-safe."""
    host_port = endpoint.split("/", 1)[1]
    host, _, port = host_port.rpartition(":")
    host = host.strip("[]")
    try:
        infos = socket.getaddrinfo(host, int(port), type=socket.SOCK_STREAM)
    except (OSError, ValueError) as exc:
        return f"cannot resolve {host!r}: {exc}"
    fam, typ, proto, _, addr = infos[0]
    s = socket.socket(fam, typ, proto)
    try:
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(addr)
        s.listen(1)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            return (f"port {port} is already in use (another hoistctl run for this hoist? one instance per hoist: "
                    f"stop it, or give this one another port)")
        return f"cannot listen on {host}:{port}: {exc.strerror or exc}"
    finally:
        s.close()
    return None


def check_event_log(cfg) -> None:
    from controller.safety.events import lock_holder

    raw = cfg["events"]["log_path"]
    p = Path(raw)
    if p.is_dir():
        raise ConfigError(f"events.log_path = {show(raw)}: is a directory (expected a file path)")
    if p.exists() and not os.access(p, os.W_OK):
        raise ConfigError(f"events.log_path = {show(raw)}: not writable by this user")
    folder = p.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir() or not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(f"events.log_path = {show(raw)}: folder {str(folder)!r} is not writable by this user")
    holder = lock_holder(p)
    if holder is not None:
        raise ConfigError(f"events.log_path = {show(raw)}: in use by another process (pid {holder}): one instance per "
                          f"hoist")
