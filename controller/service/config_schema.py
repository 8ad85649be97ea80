"""Configuration sections owned by the service: the service itself (strategy, rate, fail-safe, real-time
set-up), the CAN bus and the telemetry, with their cross-field checks. Not RT-safe: validate once at
start-up."""
from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from plant_sim.config.fields import ConfigError, Schema, flag, integer, number, path, positive, strings, text

SERVICE_SECTIONS = {
    "service": {
        "site": text("site name in the telemetry key expressions"),
        "unit": text("hoist unit name in the telemetry key expressions"),
        "strategy": text("control strategy of the service", ("BLF-MRD-FT", "BLF-MRD", "SMC-MRD", "OPD", "UC")),
        "control_rate_hz": number("Hz", 1, 5000, "fixed control-loop rate", lo_open=False),
        "failsafe_current_A": number("A", 0, 10, "coil current commanded on FAULT and at stop (docs/runtime.md)"),
        "passive_I1_A": number("A", 0, 10, "MRD1 coil current of the best passive setting, the fallback of loop, estimator, "
                               "input and driver-tracking faults (hoistctl passive; docs/interlocks.md)"),
        "passive_I2_A": number("A", 0, 10, "MRD2 coil current of the best passive setting (hoistctl passive)"),
        "driver_lag_max_factor": number("1", 1, 100, "bounded degradation of a slow driver: its lag is followed up to "
                                        "this factor on tau and 1/factor on the slew limit (docs/interlocks.md)"),
        "fault_policy": text("what the runtime does on an internal fault", ("stop", "hold_failsafe")),
        "rt_priority": integer(0, 99, "SCHED_FIFO priority of the loop thread (0: leave the scheduler alone)"),
        "rt_lock_memory": flag("mlockall(MCL_CURRENT | MCL_FUTURE) at start-up"),
        "rt_cpu": integer(-1, 1023, "CPU the loop thread is pinned to (-1: no affinity)"),
        "rt_helper_priority": number("1", 0, 98, "SCHED_FIFO priority of the service's other Python threads, below "
                                 "rt_priority (0: leave them SCHED_OTHER)", kind=int),
        "rt_gil_switch_us": number("us", 0, 100000, "longest a Python thread holds the GIL while the loop waits for it "
                               "(sys.setswitchinterval; 0: leave CPython's 5000 us)"),
        "rt_fair_slice_us": number("us", 0, 100000, "without SCHED_FIFO (rt_priority 0 or not permitted): the loop "
                                   "thread's fair-scheduler time slice, 100-100000 us (0: the kernel's default)"),
        "status_period_s": positive("s", 60, "period of STATUS= lines and status snapshots"),
    },
    "can": {
        "interface": text("python-can interface", ("socketcan", "virtual", "udp_multicast")),
        "channel": text("CAN channel (can0 on the hoist, vcan0 on a HIL bench, any name for virtual)"),
        "bitrate": number("bit/s", 10000, 1000000, "classical CAN bit rate", kind=int),
    },
    "advisory": {
        "table": path("pre-trip advisory table, schema hoist-advisory/1 written by hoistctl envelope (relative to the "
                      "configuration file; \"\": advisory disabled, every answer UNAVAILABLE; docs/envelope.md)"),
        "reserve_Ms": number("1", 0, 0.1, "margin reserve: the predicted Ms a trip must keep to be permitted (docs/envelope.md)"),
        "required": flag("the PLC refuses a trip without a permitted or reduced answer on CTRL_Advisory"),
        "rate_hz": number("Hz", 0.1, 100, "rate of the advisory's prediction while at rest (bounded work off the "
                          "period budget; CTRL_Advisory cycle 100 ms)", lo_open=False),
    },
    "telemetry": {
        "enabled": flag("publish telemetry over Zenoh from hoistctl run / demo (docs/telemetry.md)"),
        "mode": text("Zenoh session mode of the service", ("peer", "client")),
        "listen": strings("Zenoh listen endpoints, tcp/<host>:<port> or tls/<host>:<port>"),
        "connect": strings("Zenoh connect endpoints (routers / peers), tcp/ or tls/"),
        "loopback_only": flag("reject endpoints whose host is not loopback (turn off on a plant network)"),
        "decimation": integer(1, 10000, "publish every n-th control cycle on the state stream"),
        "queue_capacity": integer(1, 65536, "state samples the loop may queue for the publisher thread"),
        "tls_root_ca": path("PEM CA certificate that signs the peers' certificates (\"\": no TLS)"),
        "tls_certificate": path("PEM certificate of this node for tls/ endpoints (\"\": none)"),
        "tls_private_key": path("PEM private key of tls_certificate (\"\": none)"),
        "tls_mtls": flag("require and present client certificates on tls/ links (mutual TLS)"),
        "auth_user": path("Zenoh user/password authentication: this node's user name (\"\": none)"),
        "auth_password_file": path("file holding auth_user's password (\"\": no authentication)"),
        "auth_dictionary_file": path("user:password lines accepted from connecting nodes (\"\": none)"),
        "acl_file": path("JSON5 file with a Zenoh access_control object (\"\": no access control)"),
        "auth_key_file": path("owner-only file with the site key that HMAC-signs every telemetry payload "
                              "(\"\": unauthenticated; $CREDENTIALS_DIRECTORY/NAME: a systemd credential)"),
    },
}


def check_service(v: Mapping[str, Mapping[str, Any]]) -> None:
    if v["service"]["failsafe_current_A"] > v["actuator"]["Imax"]:
        raise ConfigError(f"service.failsafe_current_A = {v['service']['failsafe_current_A']} A must be <= "
                          f"actuator.Imax = {v['actuator']['Imax']} A")
    sv = v["service"]
    if 0 < sv["rt_fair_slice_us"] < 100:
        raise ConfigError(f"service.rt_fair_slice_us = {sv['rt_fair_slice_us']} us: must be 0 (the kernel's default) "
                          f"or in [100, 100000] us (the kernel's range of a requested slice)")
    if sv["rt_priority"] and sv["rt_helper_priority"] >= sv["rt_priority"]:
        raise ConfigError(f"service.rt_helper_priority = {sv['rt_helper_priority']} must be < service.rt_priority = "
                          f"{sv['rt_priority']} (the helper threads must never preempt the loop)")


SERVICE_SCHEMA = Schema(SERVICE_SECTIONS, (check_service,))
