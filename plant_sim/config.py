"""Typed configuration of the plant (and the control parameters it carries for later stages).

Each entry of the TOML file is `{ value = ..., unit = "...", source = "..." }`. The schema below gives
every field its type, unit, bounds and meaning; unknown sections or keys, wrong units and out-of-range
values are errors naming the field, the value and what is allowed. Physically impossible combinations
(|e| >= a, |eta_s| >= eta_max, a dt too large for the highest modal frequency, ...) are rejected here,
before any simulation starts. Not RT-safe: validate once at start-up.
"""
from __future__ import annotations

import hashlib
import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

DEFAULT_CONFIG_PATH = Path(__file__).resolve().parent.parent / "config" / "hoist.toml"

#: RK4 stability limit on the imaginary axis is 2.83; we require omega_max * dt below this margin.
RK4_OMEGA_DT_LIMIT = 2.0


class ConfigError(ValueError):
    """A configuration value is missing, unknown, of the wrong type or unit, or out of range."""


@dataclass(frozen=True)
class Field:
    unit: str
    lo: float
    hi: float
    description: str
    kind: type = float
    lo_open: bool = False  # True: value must be > lo
    choices: tuple = ()    # allowed values of a str field (empty: any non-empty string)
    optional: bool = False  # str field: "" allowed and means "not set" (optional file paths)


def _f(unit, lo, hi, desc, kind=float, lo_open=False):
    return Field(unit, lo, hi, desc, kind, lo_open)


def _s(desc, choices=()):
    return Field("-", 0, 0, desc, str, False, tuple(choices))


def _b(desc):
    return Field("-", 0, 1, desc, bool)


def _path(desc):
    return Field("-", 0, 0, desc, str, optional=True)


def _strs(desc, lo=0, hi=16):
    return Field("-", lo, hi, desc, list)


INF = math.inf
SCHEMA: dict[str, dict[str, Field]] = {
    "rope": {
        "EA": _f("N", 0, INF, "axial stiffness of each rope", lo_open=True),
        "rho": _f("kg/m", 0, INF, "rope mass per unit length", lo_open=True),
        "l0": _f("m", 0, 1e4, "initial vertical rope length", lo_open=True),
        "lc": _f("m", 0, 1e3, "catenary length, drum to head sheave", lo_open=True),
        "EA_mismatch": _f("1", -0.5, 0.5, "relative axial-stiffness difference, EA_1,2 = EA (1 +/- m/2)"),
    },
    "suspension": {
        "kp1": _f("N/m", 0, INF, "suspension spring stiffness, rope 1", lo_open=True),
        "kp2": _f("N/m", 0, INF, "suspension spring stiffness, rope 2", lo_open=True),
    },
    "conveyance": {
        "ms": _f("kg", 0, 1e6, "conveyance + payload mass", lo_open=True),
        "a": _f("m", 0, 100, "half spacing of the suspension points", lo_open=True),
        "e": _f("m", -100, 100, "signed eccentricity of the centre of gravity (+ toward rope 1)"),
    },
    "environment": {"g": _f("m/s^2", 0, 20, "gravitational acceleration", lo_open=True)},
    "safety": {"eta_max": _f("1", 0, 1, "allowed tension-imbalance ratio", lo_open=True)},
    "interlock": {  # docs/interlocks.md: thresholds of controller/interlock.py and controller/health.py
        "eta_filter_s": _f("s", 0, 1, "time constant of the low-pass on the measured eta the interlock judges (0: none)"),
        "warn_margin": _f("1", 0, 1, "WARN when eta_max - |eta| falls below this margin"),
        "warn_hysteresis": _f("1", 0, 1, "WARN clears when the margin is back above warn_margin + this"),
        "warn_min_s": _f("s", 0, 10, "the margin must stay below warn_margin this long before WARN"),
        "predict_trip": _b("TRIP when the short-horizon prediction |eta + eta_dot * horizon| reaches eta_max"),
        "predict_horizon_s": _f("s", 0, 5, "horizon of the eta prediction (docs/interlocks.md: why)"),
        "predict_min_s": _f("s", 0, 10, "the prediction must stay at/over eta_max this long before TRIP"),
        "min_total_load": _f("N", 0, 1e8, "empty-conveyance gate: imbalance, slack and plausibility checks only above this T1 + T2"),
        "slack_rope": _f("N", 0, 1e8, "slack-rope limit per rope: TRIP when T1 or T2 falls below (above the gate)"),
        "tight_rope": _f("N", 0, 1e8, "tight-rope limit per rope: TRIP when T1 or T2 exceeds", lo_open=True),
        "plausibility_tol": _f("1", 0, 10, "FAULT when |T1 + T2 - W_expected| > tol * W_expected", lo_open=True),
        "plausibility_min_s": _f("s", 0, 10, "the implausible total load must persist this long before FAULT"),
        "stuck_cycles": _f("1", 2, 100000, "FAULT when a tension or displacement repeats exactly this many control periods while hoisting", kind=int),
        "current_tol": _f("A", 0, 10, "out of range: a measured coil current outside [-tol, Imax + tol]; tracking-error bound", lo_open=True),
        "tracking_min_s": _f("s", 0, 10, "current-tracking error above current_tol this long before FAULT"),
        "nis_max": _f("1", 0, 1e9, "FAULT when the filtered observer NIS exceeds this", lo_open=True),
        "nis_tau_s": _f("s", 0, 100, "time constant of the NIS filter", lo_open=True),
        "e2e_error_limit": _f("1", 1, 1000, "FAULT at this many E2E CRC (or counter) errors within e2e_window_s", kind=int),
        "e2e_window_s": _f("s", 0, 100, "window of the E2E error count", lo_open=True),
        "overrun_limit": _f("1", 1, 100000, "FAULT at this many loop overruns within overrun_window_s", kind=int),
        "overrun_window_s": _f("s", 0, 3600, "window of the overrun count", lo_open=True),
        "config_check_period_s": _f("s", 0, 3600, "period of the configuration-integrity (hash) check", lo_open=True),
    },
    "events": {
        "log_path": _s("append-only event log of hoistctl run (JSON lines, fsynced per event)"),
        "max_bytes": _f("B", 1024, 1e12, "rotate the event log when it would exceed this size", kind=int),
        "keep_files": _f("1", 1, 1000, "rotated event-log files kept (events.jsonl.1 .. .N)", kind=int),
        "queue_len": _f("1", 1, 1000000, "events the loop may queue for the writer thread (drops counted)", kind=int),
    },
    "profile": {
        "a_h": _f("m/s^2", 0, 5, "hoisting acceleration magnitude", lo_open=True),
        "v_max": _f("m/s", 0, 30, "maximum hoisting speed", lo_open=True),
        "lift": _f("m", 0, 1e4, "total hoisted distance", lo_open=True),
    },
    "model": {
        "N": _f("1", 1, 32, "Galerkin modes per rope", kind=int),
        "N_reference": _f("1", 1, 32, "modes of the reference model for convergence checks", kind=int),
        "N_augmented": _f("1", 1, 64, "modes of the rope + catenary augmented reference model", kind=int),
        "dt": _f("s", 0, 0.01, "fixed RK4 step", lo_open=True),
        "record_every": _f("1", 1, 1_000_000, "record one sample every this many steps", kind=int),
    },
    "blf": {
        "c1": _f("1/s", 0, 1e3, "BLF gain c1", lo_open=True),
        "c2": _f("1/s", 0, 1e3, "BLF gain c2", lo_open=True),
        "kr": _f("1/s^2", 0, 1e3, "robust gain kr"),
        "eps": _f("1/s", 0, 10, "tanh boundary layer", lo_open=True),
    },
    "smc": {
        "lambda_s": _f("1/s", 0, 1e3, "sliding-surface slope", lo_open=True),
        "k_s1": _f("1/s", 0, 1e3, "SMC proportional gain"),
        "k_s2": _f("1/s^2", 0, 1e3, "SMC switching gain"),
        "eps_s": _f("1/s", 0, 10, "SMC boundary layer", lo_open=True),
    },
    "actuator": {
        "tau1": _f("s", 0, 10, "current-driver time constant, damper 1", lo_open=True),
        "tau2": _f("s", 0, 10, "current-driver time constant, damper 2", lo_open=True),
        "r1max": _f("A/s", 0, 1e4, "current slew limit, driver 1", lo_open=True),
        "r2max": _f("A/s", 0, 1e4, "current slew limit, driver 2", lo_open=True),
        "Imax": _f("A", 0, 10, "maximum coil current", lo_open=True),
        "wc": _f("N/A", 0, 1e9, "allocation weight on the common-mode force"),
        "wu": _f("N/A", 0, 1e9, "allocation weight on the individual forces", lo_open=True),
        "eps_p": _f("W", 0, 1e3, "dissipativity power tolerance"),
    },
    "mrd": {
        "dm0": _f("N", 0, 1e6, "SEHTFM yield-force amplitude, constant term"),
        "dm1": _f("N/A", -1e6, 1e6, "SEHTFM yield-force amplitude, linear term"),
        "dm2": _f("N/A^2", -1e6, 1e6, "SEHTFM yield-force amplitude, quadratic term"),
        "am0": _f("1", -10, 10, "SEHTFM tanh-slope exponent of V"),
        "am1": _f("s/mm", 0, 1e3, "SEHTFM tanh-slope coefficient", lo_open=True),
        "bme": _f("1", -10, 10, "SEHTFM displacement-sign offset inside tanh"),
        "cm0": _f("N*s/mm", 0, 1e6, "SEHTFM viscous coefficient"),
        "cm1": _f("1/A", -100, 100, "SEHTFM viscous current coefficient, linear"),
        "cm2": _f("1/A^2", -100, 100, "SEHTFM viscous current coefficient, quadratic"),
        "cm3": _f("1", -10, 10, "SEHTFM viscous exponent of V"),
        "cm4": _f("N*s/mm", 0, 1e6, "SEHTFM amplitude-dependent viscous coefficient"),
        "fm0": _f("N", -1e5, 1e5, "SEHTFM force offset"),
        "x0": _f("m", 0, 1, "sgn(x) smoothing length", lo_open=True),
        "v_floor": _f("mm/s", 0, 1e4, "floor of the excitation-amplitude estimate", lo_open=True),
        "tau_v": _f("s", 0, 1e3, "decay time of the excitation-amplitude envelope", lo_open=True),
    },
    "opd": {
        "cp": _f("N*s/m", 0, 1e7, "viscous damping of each OPD damper"),
        "cp_max": _f("N*s/m", 0, 1e7, "upper end of the OPD search", lo_open=True),
        "cp_step": _f("N*s/m", 0, 1e6, "resolution of the OPD search", lo_open=True),
    },
    "service": {
        "site": _s("site name in the telemetry key expressions"),
        "unit": _s("hoist unit name in the telemetry key expressions"),
        "strategy": _s("control strategy of the service", ("BLF-MRD-FT", "BLF-MRD", "SMC-MRD", "OPD", "UC")),
        "control_rate_hz": _f("Hz", 1, 5000, "fixed control-loop rate", lo_open=False),
        "failsafe_current_A": _f("A", 0, 10, "coil current commanded on FAULT and at stop (docs/runtime.md)"),
        "fault_policy": _s("what the runtime does on an internal fault", ("stop", "hold_failsafe")),
        "rt_priority": _f("1", 0, 99, "SCHED_FIFO priority of the loop thread (0: leave the scheduler alone)", kind=int),
        "rt_lock_memory": _b("mlockall(MCL_CURRENT | MCL_FUTURE) at start-up"),
        "rt_cpu": _f("1", -1, 1023, "CPU the loop thread is pinned to (-1: no affinity)", kind=int),
        "rt_helper_priority": _f("1", 0, 98, "SCHED_FIFO priority of the service's other Python threads, below "
                                 "rt_priority (0: leave them SCHED_OTHER)", kind=int),
        "rt_gil_switch_us": _f("us", 0, 100000, "longest a Python thread holds the GIL while the loop waits for it "
                               "(sys.setswitchinterval; 0: leave CPython's 5000 us)"),
        "status_period_s": _f("s", 0, 60, "period of STATUS= lines and status snapshots", lo_open=True),
    },
    "observer": {
        "q_acc": _f("m^2/s^3", 0, 1e6, "modal-acceleration noise intensity", lo_open=True),
        "q_d": _f("m^2/s", 0, 1e6, "head-sheave displacement random-walk intensity", lo_open=True),
        "q_db": _f("N^2/s", 0, 1e16, "lower-end force random-walk intensity", lo_open=True),
        "q_F": _f("N^2/s", 0, 1e16, "damper-force random-walk intensity", lo_open=True),
        "nsub": _f("1", 1, 64, "RK4 sub-steps of the observer discretisation per control period", kind=int),
    },
    "sensors": {
        "load_cell_fs": _f("N", 0, 1e8, "load-cell full scale", lo_open=True),
        "load_cell_noise_fs": _f("1", 0, 1, "load-cell noise std as a fraction of full scale"),
        "disp_noise": _f("m", 0, 1, "displacement-sensor noise std"),
        "current_noise": _f("A", 0, 1, "coil-current measurement noise std"),
        "delay_in": _f("s", 0, 1, "measurement delay (simulated I/O)"),
        "delay_out": _f("s", 0, 1, "command delay (simulated I/O)"),
        "seed": _f("1", 0, 2 ** 31 - 1, "seed of the simulated measurement noise", kind=int),
        "plant_noise": _b("the CAN-attached simulated plant adds the noise above to the frames it sends "
                          "(demo, HIL); off: exact values (quantised by the DBC only)"),
    },
    "can": {
        "interface": _s("python-can interface", ("socketcan", "virtual", "udp_multicast")),
        "channel": _s("CAN channel (can0 on the hoist, vcan0 on a HIL bench, any name for virtual)"),
        "bitrate": _f("bit/s", 10000, 1000000, "classical CAN bit rate", kind=int),
    },
    "telemetry": {
        "enabled": _b("publish telemetry over Zenoh from hoistctl run / demo (docs/telemetry.md)"),
        "mode": _s("Zenoh session mode of the service", ("peer", "client")),
        "listen": _strs("Zenoh listen endpoints, tcp/<host>:<port> or tls/<host>:<port>"),
        "connect": _strs("Zenoh connect endpoints (routers / peers), tcp/ or tls/"),
        "loopback_only": _b("reject endpoints whose host is not loopback (turn off on a plant network)"),
        "decimation": _f("1", 1, 10000, "publish every n-th control cycle on the state stream", kind=int),
        "queue_capacity": _f("1", 1, 65536, "state samples the loop may queue for the publisher thread", kind=int),
        "tls_root_ca": _path("PEM CA certificate that signs the peers' certificates (\"\": no TLS)"),
        "tls_certificate": _path("PEM certificate of this node for tls/ endpoints (\"\": none)"),
        "tls_private_key": _path("PEM private key of tls_certificate (\"\": none)"),
        "tls_mtls": _b("require and present client certificates on tls/ links (mutual TLS)"),
        "auth_user": _path("Zenoh user/password authentication: this node's user name (\"\": none)"),
        "auth_password_file": _path("file holding auth_user's password (\"\": no authentication)"),
        "auth_dictionary_file": _path("user:password lines accepted from connecting nodes (\"\": none)"),
        "acl_file": _path("JSON5 file with a Zenoh access_control object (\"\": no access control)"),
    },
    "disturbance": {
        "delta_L": _f("1", -0.01, 0.01, "rope-length mismatch per hoisted metre"),
        "A_w": _f("m", -0.1, 0.1, "sheave/drum eccentricity excitation amplitude"),
        "lambda_w": _f("m", 0, 1e3, "wavelength of the sheave/drum excitation along the rope", lo_open=True),
        "kappa": _f("1", -5, 5, "guide-transient force per ms * jump of the hoisting acceleration"),
        "omega_g": _f("rad/s", 0, 1e3, "ring-down frequency of the guide-contact transient", lo_open=True),
        "tau_g": _f("s", 0, 1e3, "decay time of the guide-contact transient", lo_open=True),
    },
}


class Config:
    """Validated configuration: `cfg["rope"]["EA"]` gives the SI value; `cfg.hash` a stable digest."""

    def __init__(self, values: Mapping[str, Mapping[str, Any]], sources: Mapping[str, Mapping[str, str]] | None = None,
                 path: str | None = None) -> None:
        self._values = {s: dict(v) for s, v in values.items()}
        self._sources = {s: dict(v) for s, v in (sources or {}).items()}
        self.path = path
        _validate(self._values)

    def __getitem__(self, section: str) -> Mapping[str, Any]:
        return self._values[section]

    def get(self, dotted: str):
        section, key = dotted.split(".", 1)
        return self._values[section][key]

    def source(self, dotted: str) -> str:
        section, key = dotted.split(".", 1)
        return self._sources.get(section, {}).get(key, "")

    def with_overrides(self, overrides: Mapping[str, Any]) -> "Config":
        """New validated config with `{"section.key": value}` replaced; sources marked 'override'."""
        values = {s: dict(v) for s, v in self._values.items()}
        sources = {s: dict(v) for s, v in self._sources.items()}
        for dotted, value in overrides.items():
            if "." not in dotted:
                raise ConfigError(f"override {dotted!r}: expected 'section.key'")
            section, key = dotted.split(".", 1)
            if section not in SCHEMA or key not in SCHEMA[section]:
                raise ConfigError(f"override {dotted!r}: unknown field (known: {_known(section)})")
            values.setdefault(section, {})[key] = _coerce(section, key, value)
            sources.setdefault(section, {})[key] = "override"
        return Config(values, sources, self.path)

    def as_dict(self) -> dict:
        return {s: dict(v) for s, v in sorted(self._values.items())}

    @property
    def hash(self) -> str:
        blob = json.dumps(self.as_dict(), sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(blob.encode()).hexdigest()[:16]


def _known(section: str) -> str:
    if section in SCHEMA:
        return ", ".join(f"{section}.{k}" for k in SCHEMA[section])
    return "sections " + ", ".join(SCHEMA)


def _coerce(section: str, key: str, value: Any):
    f = SCHEMA[section][key]
    name = f"{section}.{key}"
    if f.kind is list:  # list of non-empty strings, lo..hi entries (content checked by its consumer)
        if not isinstance(value, (list, tuple)) or not all(isinstance(x, str) and x.strip() for x in value):
            raise ConfigError(f"{name} = {value!r}: expected a list of non-empty strings ({f.description})")
        if not f.lo <= len(value) <= f.hi:
            raise ConfigError(f"{name} = {value!r}: {len(value)} entries, allowed {f.lo:g}..{f.hi:g} ({f.description})")
        return list(value)
    if f.kind is str and f.optional:
        if not isinstance(value, str):
            raise ConfigError(f"{name} = {value!r}: expected a string (\"\" = not set) ({f.description})")
        return value
    if f.kind is str:
        if not isinstance(value, str) or not value.strip():
            raise ConfigError(f"{name} = {value!r}: expected a non-empty string ({f.description})")
        if f.choices and value not in f.choices:
            raise ConfigError(f"{name} = {value!r}: allowed {', '.join(f.choices)}")
        return value
    if f.kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} = {value!r}: expected true or false ({f.description})")
        return value
    if isinstance(value, bool):
        raise ConfigError(f"{name} = {value!r}: expected a number in {f.unit}")
    if f.kind is int:
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        if not isinstance(value, int):
            raise ConfigError(f"{name} = {value!r}: expected an integer")
    else:
        if not isinstance(value, (int, float)):
            raise ConfigError(f"{name} = {value!r}: expected a number in {f.unit}")
        value = float(value)
    if not math.isfinite(value):
        raise ConfigError(f"{name} = {value!r}: must be finite")
    below = value <= f.lo if f.lo_open else value < f.lo
    if below or value > f.hi:
        lo_b = "(" if f.lo_open else "["
        raise ConfigError(f"{name} = {value!r} {f.unit}: allowed range {lo_b}{f.lo:g}, {f.hi:g}] ({f.description})")
    return value


def _validate(values: Mapping[str, Mapping[str, Any]]) -> None:
    for section in values:
        if section not in SCHEMA:
            raise ConfigError(f"unknown section [{section}] (known: {', '.join(SCHEMA)})")
        for key in values[section]:
            if key not in SCHEMA[section]:
                raise ConfigError(f"unknown field {section}.{key} (known: {_known(section)})")
    for section, fields in SCHEMA.items():
        for key in fields:
            if key not in values.get(section, {}):
                raise ConfigError(f"missing field {section}.{key} [{fields[key].unit}]: {fields[key].description}")
            # keep the coerced value: an integer written for a float field is stored as a float
            values[section][key] = _coerce(section, key, values[section][key])
    _check_physics(values)


def _check_physics(v: Mapping[str, Mapping[str, Any]]) -> None:
    a, e = v["conveyance"]["a"], v["conveyance"]["e"]
    if abs(e) >= a:
        raise ConfigError(f"conveyance.e = {e} m: |e| must be < conveyance.a = {a} m (Eq. 5)")
    eta_max = v["safety"]["eta_max"]
    if abs(e / a) >= eta_max:
        raise ConfigError(f"conveyance.e = {e} m gives |eta_s| = |e/a| = {abs(e / a):.4g} >= safety.eta_max = "
                          f"{eta_max}: no residual margin kb (Eq. 10); allowed |e| < {eta_max * a:g} m")
    l0, lift = v["rope"]["l0"], v["profile"]["lift"]
    if lift >= l0:
        raise ConfigError(f"profile.lift = {lift} m must be < rope.l0 = {l0} m")
    a_h, v_max = v["profile"]["a_h"], v["profile"]["v_max"]
    if v_max * v_max / a_h > lift:
        raise ConfigError(f"profile.v_max = {v_max} m/s is not reachable with profile.a_h = {a_h} m/s^2 within "
                          f"profile.lift = {lift} m: allowed v_max <= sqrt(lift * a_h) = {math.sqrt(lift * a_h):.4g} m/s")
    if v["service"]["failsafe_current_A"] > v["actuator"]["Imax"]:
        raise ConfigError(f"service.failsafe_current_A = {v['service']['failsafe_current_A']} A must be <= "
                          f"actuator.Imax = {v['actuator']['Imax']} A")
    sv = v["service"]
    if sv["rt_priority"] and sv["rt_helper_priority"] >= sv["rt_priority"]:
        raise ConfigError(f"service.rt_helper_priority = {sv['rt_helper_priority']} must be < service.rt_priority = "
                          f"{sv['rt_priority']} (the helper threads must never preempt the loop)")
    il = v["interlock"]
    if il["warn_margin"] + il["warn_hysteresis"] >= eta_max:
        raise ConfigError(f"interlock.warn_margin + interlock.warn_hysteresis = {il['warn_margin'] + il['warn_hysteresis']:g} "
                          f"must be < safety.eta_max = {eta_max} (otherwise WARN never clears)")
    if il["slack_rope"] >= il["tight_rope"]:
        raise ConfigError(f"interlock.slack_rope = {il['slack_rope']:g} N must be < interlock.tight_rope = "
                          f"{il['tight_rope']:g} N")
    if il["tight_rope"] > v["sensors"]["load_cell_fs"]:
        raise ConfigError(f"interlock.tight_rope = {il['tight_rope']:g} N must be <= sensors.load_cell_fs = "
                          f"{v['sensors']['load_cell_fs']:g} N (the load cells cannot see beyond full scale)")
    if v["opd"]["cp"] > v["opd"]["cp_max"]:
        raise ConfigError(f"opd.cp = {v['opd']['cp']} must be <= opd.cp_max = {v['opd']['cp_max']}")
    N = max(v["model"]["N"], v["model"]["N_reference"])
    check_dt(v["model"]["dt"], N, v["rope"]["EA"] * (1 + abs(v["rope"]["EA_mismatch"]) / 2),
             v["rope"]["rho"], l0 - lift, name="model.dt")


def highest_modal_frequency(N: int, EA: float, rho: float, l_min: float) -> float:
    """Upper estimate of the highest modal frequency [rad/s] of an N-mode rope at its shortest length
    (the fixed-free rope frequency (N - 1/2) pi c / l; the soft suspension raises it negligibly)."""
    return (N - 0.5) * math.pi * math.sqrt(EA / rho) / l_min * 1.01


def check_dt(dt: float, N: int, EA: float, rho: float, l_min: float, name: str = "dt") -> None:
    """Reject a step too large for the stiffest mode (omega_max * dt > RK4_OMEGA_DT_LIMIT)."""
    w = highest_modal_frequency(N, EA, rho, l_min)
    if w * dt > RK4_OMEGA_DT_LIMIT:
        raise ConfigError(
            f"{name} = {dt:g} s too large for the highest modal frequency {w:.4g} rad/s at l = {l_min:g} m with "
            f"N = {N}: omega*dt = {w * dt:.3g} > {RK4_OMEGA_DT_LIMIT} (RK4); allowed dt <= {RK4_OMEGA_DT_LIMIT / w:.3g} s")


def load_config(path: str | Path | None = None) -> Config:
    """Read and validate a configuration file (default: config/hoist.toml). Not RT-safe."""
    p = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    try:
        raw = tomllib.loads(p.read_text())
    except FileNotFoundError:
        raise ConfigError(f"configuration file {p} not found") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    values: dict[str, dict[str, Any]] = {}
    sources: dict[str, dict[str, str]] = {}
    for section, entries in raw.items():
        if not isinstance(entries, dict):
            raise ConfigError(f"{p}: top-level key {section!r} must be a [section] table")
        if section not in SCHEMA:
            raise ConfigError(f"{p}: unknown section [{section}] (known: {', '.join(SCHEMA)})")
        for key, entry in entries.items():
            name = f"{section}.{key}"
            if key not in SCHEMA[section]:
                raise ConfigError(f"{p}: unknown field {name} (known: {_known(section)})")
            if not isinstance(entry, dict) or "value" not in entry or "unit" not in entry:
                raise ConfigError(f"{p}: {name} must be {{ value = ..., unit = \"{SCHEMA[section][key].unit}\", source = \"...\" }}")
            extra = set(entry) - {"value", "unit", "source"}
            if extra:
                raise ConfigError(f"{p}: {name} has unknown keys {sorted(extra)} (allowed: value, unit, source)")
            if entry["unit"] != SCHEMA[section][key].unit:
                raise ConfigError(f"{p}: {name} unit {entry['unit']!r} does not match the schema unit "
                                  f"{SCHEMA[section][key].unit!r}")
            values.setdefault(section, {})[key] = entry["value"]
            sources.setdefault(section, {})[key] = str(entry.get("source", ""))
    try:
        return Config(values, sources, str(p))
    except ConfigError as exc:
        raise ConfigError(f"{p}: {exc}") from None
