"""Offline checks of systemd/: unit syntax (systemd-analyze verify), security exposure, the decisions the unit
documents (RT scheduling, W^X, address families, system calls), the networkd files and install.sh.

No systemd runs as PID 1 here, so nothing is started. What is checked, and how:

* ``systemd-analyze verify`` (systemd 252) refuses a unit whose ExecStart= binary is not executable. The
  unit is therefore verified unchanged inside a throw-away root (``--root=``) that holds the unit under
  etc/systemd/system and an executable stub at the real ExecStart path, /usr/local/bin/hoistctl. (With
  ``--root`` verify loads the unit by name from the root's search path, so it must live there.)
* ``systemd-analyze security --offline=yes --threshold=25``: exit 0 means exposure <= 2.5.
* MemoryDenyWriteExecute= and SystemCallFilter=/RestrictAddressFamilies= are not just asserted: a
  seccomp filter equivalent to systemd's MDWE filter is applied to a child that imports numba, and a
  representative start-up workload is traced with strace against the unit's own filter lists.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import shutil
import socket
import stat
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SYSTEMD_DIR = REPO / "systemd"
UNIT = SYSTEMD_DIR / "hoistctl.service"
EXEC_START = "/usr/local/bin/hoistctl"
EXPOSURE_LIMIT = 2.5

SYSTEMD_ANALYZE = shutil.which("systemd-analyze")
needs_analyze = pytest.mark.skipif(
    SYSTEMD_ANALYZE is None, reason="systemd-analyze not installed: unit files cannot be checked offline"
)

# Exposure items the unit accepts on purpose (each is explained in the unit and docs/deployment.md).
ACCEPTED_EXPOSURES = {
    "SystemCallFilter=~@resources",  # sched_setscheduler / sched_setaffinity / setrlimit
    "RootDirectory=/RootImage=",  # runs from the host's / (venv in /opt)
    "AmbientCapabilities=",  # CAP_SYS_NICE CAP_IPC_LOCK
    "CapabilityBoundingSet=~CAP_IPC_LOCK",  # mlockall
    "CapabilityBoundingSet=~CAP_SYS_(NICE|RESOURCE)",  # SCHED_FIFO
    "MemoryDenyWriteExecute=",  # numba JIT
    "RestrictRealtime=",  # SCHED_FIFO
    "RestrictAddressFamilies=~AF_UNIX",  # sd_notify, journald
    "RestrictAddressFamilies=~AF_(INET|INET6)",  # Zenoh over TCP
    "RestrictAddressFamilies=~…",  # AF_CAN counts as "exotic"
    "PrivateNetwork=",  # can0 and telemetry are in the host namespace
    "PrivateUsers=",  # a user namespace would void CAP_SYS_NICE / CAP_IPC_LOCK on the host
    "ProcSubset=",  # numba/LLVM read /proc/cpuinfo
    "DeviceAllow=",  # char-rtc:r, implied by ProtectClock=yes
    "IPAddressDeny=",  # allow list is localhost only, still counted
}


# -- helpers ---------------------------------------------------------------------------------------------

def parse_unit(path: Path) -> list[tuple[str, str, str]]:
    """(section, key, value) for every assignment, in file order (systemd allows repeated keys)."""
    out: list[tuple[str, str, str]] = []
    section = ""
    for raw in path.read_text().splitlines():
        line = raw.strip()
        if not line or line[0] in "#;":
            continue
        if line.startswith("[") and line.endswith("]"):
            section = line[1:-1]
            continue
        key, sep, value = line.partition("=")
        assert sep, f"{path.name}: not an assignment: {raw!r}"
        out.append((section, key.strip(), value.strip()))
    return out


def values(path: Path, section: str, key: str) -> list[str]:
    return [v for s, k, v in parse_unit(path) if s == section and k == key]


def make_root(tmp_path: Path, unit_text: str | None = None, stub: bool = True) -> tuple[Path, Path]:
    """A throw-away root with the unit in etc/systemd/system and (optionally) an ExecStart stub."""
    root = tmp_path / "root"
    unit_dir = root / "etc/systemd/system"
    unit_dir.mkdir(parents=True)
    unit = unit_dir / UNIT.name
    unit.write_text(UNIT.read_text() if unit_text is None else unit_text)
    if stub:
        add_stub(root)
    return root, unit


def add_stub(root: Path) -> None:
    binary = root / EXEC_START.lstrip("/")
    binary.parent.mkdir(parents=True, exist_ok=True)
    binary.write_text("#!/bin/sh\nexit 0\n")
    binary.chmod(0o755)


def verify(root: Path, unit: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [SYSTEMD_ANALYZE, "verify", "--recursive-errors=no", f"--root={root}", str(unit)],
        capture_output=True, text=True, timeout=120,
    )


def diagnostics(result: subprocess.CompletedProcess) -> list[str]:
    """Every warning systemd printed (unknown keys/sections, parse failures, missing binaries, ...)."""
    return [line for line in (result.stderr + result.stdout).splitlines() if line.strip()]


def security(unit: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [SYSTEMD_ANALYZE, "security", "--offline=yes", "--threshold=25", "--no-pager", *extra, str(unit)],
        capture_output=True, text=True, timeout=120,
    )


def exposure(result: subprocess.CompletedProcess) -> float:
    match = re.search(r"Overall exposure level for \S+: (\d+(?:\.\d+)?)", result.stdout)
    assert match, f"no exposure line in:\n{result.stdout}\n{result.stderr}"
    return float(match.group(1))


# -- systemd-analyze verify ------------------------------------------------------------------------------

@needs_analyze
def test_unit_verifies_without_any_warning(tmp_path):
    root, unit = make_root(tmp_path)
    result = verify(root, unit)
    problems = diagnostics(result)
    assert not [p for p in problems if re.search(r"Unknown (key|section|lvalue)", p)], problems
    assert problems == [], "systemd-analyze verify warned:\n" + "\n".join(problems)
    assert result.returncode == 0


@needs_analyze
def test_verify_detects_a_misspelt_key(tmp_path):
    text = UNIT.read_text()
    assert "\nProtectSystem=strict\n" in text
    root, unit = make_root(tmp_path, text.replace("\nProtectSystem=strict\n", "\nProtectSytem=strict\n"))
    problems = diagnostics(verify(root, unit))
    assert any("Unknown key 'ProtectSytem' in section [Service]" in p for p in problems), problems


@needs_analyze
def test_verify_detects_a_misspelt_section(tmp_path):
    root, unit = make_root(tmp_path, UNIT.read_text().replace("[Install]", "[Instal]"))
    problems = diagnostics(verify(root, unit))
    assert any("Unknown section 'Instal'" in p for p in problems), problems


@needs_analyze
def test_verify_needs_the_execstart_binary(tmp_path):
    """Why the stub exists: systemd 252 verify fails a unit whose ExecStart= is not executable."""
    root, unit = make_root(tmp_path, stub=False)
    result = verify(root, unit)
    assert result.returncode != 0
    assert any(f"Command {EXEC_START} is not executable" in p for p in diagnostics(result))


# -- systemd-analyze security ----------------------------------------------------------------------------

@needs_analyze
def test_security_exposure_within_threshold():
    result = security(UNIT)
    score = exposure(result)
    print(f"systemd-analyze security --offline=yes: exposure {score} for {UNIT.name} (limit {EXPOSURE_LIMIT})")
    assert result.returncode == 0, result.stdout + result.stderr
    assert score <= EXPOSURE_LIMIT


@needs_analyze
def test_only_documented_exposures_remain():
    result = subprocess.run(
        [SYSTEMD_ANALYZE, "security", "--offline=yes", "--json=short", "--no-pager", str(UNIT)],
        capture_output=True, text=True, timeout=120,
    )
    assert result.returncode == 0, result.stderr
    failing = {item["name"] for item in json.loads(result.stdout) if item.get("set") is False}
    assert failing <= ACCEPTED_EXPOSURES, f"new, undocumented exposures: {sorted(failing - ACCEPTED_EXPOSURES)}"


@needs_analyze
def test_security_threshold_can_fail(tmp_path):
    """Proves the threshold test bites: strip the sandboxing and the exit status turns non-zero."""
    hardening = re.compile(r"^(Protect|Private|Restrict|SystemCall|NoNewPrivileges|IPAddress|Capability|"
                           r"LockPersonality|RemoveIPC|UMask|DevicePolicy)")
    loose = "\n".join(line for line in UNIT.read_text().splitlines() if not hardening.match(line)) + "\n"
    unit = tmp_path / UNIT.name
    unit.write_text(loose)
    result = security(unit)
    assert exposure(result) > EXPOSURE_LIMIT
    assert result.returncode != 0


# -- the decisions the unit documents --------------------------------------------------------------------

def test_unit_decisions():
    svc = lambda key: values(UNIT, "Service", key)  # noqa: E731
    assert svc("Type") == ["notify"] and svc("NotifyAccess") == ["main"]
    assert svc("ExecStart") == [f"{EXEC_START} run --config /etc/hoistctl/hoist.toml"]
    assert svc("WatchdogSec") == ["2s"] and svc("Restart") == ["on-failure"] and svc("RestartSec")
    assert values(UNIT, "Unit", "StartLimitIntervalSec") and values(UNIT, "Unit", "StartLimitBurst")
    assert not svc("StartLimitIntervalSec") and not svc("StartLimitBurst")  # [Unit] is where they belong
    assert svc("User") == ["hoistctl"] and svc("Group") == ["hoistctl"] and svc("DynamicUser") == ["no"]
    caps = {"CAP_SYS_NICE", "CAP_IPC_LOCK"}
    assert set(" ".join(svc("AmbientCapabilities")).split()) == caps
    assert set(" ".join(svc("CapabilityBoundingSet")).split()) == caps
    assert svc("LimitMEMLOCK") and svc("LimitRTPRIO")
    # the service sets SCHED_FIFO itself, for its control thread only
    assert not svc("CPUSchedulingPolicy") and not svc("CPUSchedulingPriority")
    assert svc("RestrictRealtime") != ["yes"] and svc("PrivateNetwork") != ["yes"]
    assert svc("MemoryDenyWriteExecute") != ["yes"]  # see test_memory_deny_write_execute_breaks_numba
    assert set(" ".join(svc("RestrictAddressFamilies")).split()) == {"AF_UNIX", "AF_INET", "AF_INET6", "AF_CAN"}
    for key, value in [("ProtectSystem", "strict"), ("ProtectHome", "yes"), ("PrivateTmp", "yes"),
                       ("PrivateDevices", "yes"), ("NoNewPrivileges", "yes"), ("UMask", "0077"),
                       ("SystemCallArchitectures", "native"), ("StateDirectory", "hoistctl"),
                       ("LogsDirectory", "hoistctl"), ("ConfigurationDirectory", "hoistctl")]:
        assert svc(key) == [value], key
    assert svc("SystemCallFilter")[0] == "@system-service"


# -- MemoryDenyWriteExecute= vs numba: measured, not assumed ----------------------------------------------

# Minimal seccomp-BPF from Python (ctypes) for child processes: the same kernel mechanism systemd uses.
_SECCOMP_LIB = r"""
import ctypes, errno, json, mmap, struct, sys
ARCH, NR = json.loads(sys.argv[1])
LD, JEQ, AND, RET = 0x20, 0x15, 0x54, 0x06
ALLOW, KILL = 0x7FFF0000, 0x80000000
def ERRNO(e): return 0x00050000 | e
def stmt(code, k): return struct.pack("HBBI", code, 0, 0, k)
def jeq(k, jt, jf): return struct.pack("HBBI", JEQ, jt, jf, k)
def arg(n): return 16 + 8 * n  # low 32 bits of args[n] in struct seccomp_data (little endian)
def install(body):
    prog = [stmt(LD, 4), jeq(ARCH, 1, 0), stmt(RET, KILL), stmt(LD, 0)] + body + [stmt(RET, ALLOW)]
    class Fprog(ctypes.Structure):
        _fields_ = [("len", ctypes.c_ushort), ("filter", ctypes.c_void_p)]
    buf = ctypes.create_string_buffer(b"".join(prog))
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.prctl(38, 1, 0, 0, 0) != 0 or libc.prctl(
            22, 2, ctypes.byref(Fprog(len(prog), ctypes.addressof(buf))), 0, 0) != 0:  # NO_NEW_PRIVS, SECCOMP
        print(json.dumps({"seccomp": errno.errorcode.get(ctypes.get_errno(), "?")}))
        sys.exit(0)
    install.buf = buf
"""
_SECCOMP_ARCH = {  # audit arch and the syscall numbers the filters need
    "x86_64": (0xC000003E, {"mmap": 9, "mprotect": 10, "pkey_mprotect": 329, "shmat": 30, "socket": 41}),
    "aarch64": (0xC00000B7, {"mmap": 222, "mprotect": 226, "pkey_mprotect": 288, "shmat": 196, "socket": 198}),
}
needs_seccomp_arch = pytest.mark.skipif(platform.machine() not in _SECCOMP_ARCH,
                                        reason="seccomp probes have syscall numbers for x86_64/aarch64 only")

# systemd's MemoryDenyWriteExecute=yes filter (seccomp_memory_deny_write_execute): EPERM for mmap with
# PROT_WRITE|PROT_EXEC, for mprotect/pkey_mprotect adding PROT_EXEC, and for shmat with SHM_EXEC.
_MDWE_CHILD = _SECCOMP_LIB + r"""
body = []
for nr, mask in ((NR["mmap"], mmap.PROT_WRITE | mmap.PROT_EXEC), (NR["mprotect"], mmap.PROT_EXEC),
                 (NR["pkey_mprotect"], mmap.PROT_EXEC), (NR["shmat"], 0o100000)):
    # if nr matches: A = args[2] & mask; deny when A == mask; else reload nr and go on
    body += [jeq(nr, 0, 5), stmt(LD, arg(2)), stmt(AND, mask), jeq(mask, 0, 1), stmt(RET, ERRNO(errno.EPERM)),
             stmt(LD, 0)]
install(body)
libc = ctypes.CDLL(None, use_errno=True)
libc.mmap.restype = ctypes.c_void_p
libc.mmap.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int, ctypes.c_int, ctypes.c_int, ctypes.c_long]
def try_mmap(prot):
    p = libc.mmap(None, 4096, prot, mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS, -1, 0)
    return "ok" if p not in (None, 2**64 - 1) else errno.errorcode[ctypes.get_errno()]
res = {"seccomp": "ok", "rwx": try_mmap(7), "rx": try_mmap(5)}
p = libc.mmap(None, 4096, 3, mmap.MAP_PRIVATE | mmap.MAP_ANONYMOUS, -1, 0)
res["mprotect_rx"] = "ok" if libc.mprotect(ctypes.c_void_p(p), 4096, 5) == 0 else errno.errorcode[ctypes.get_errno()]
try:
    import numba
    res["numba"] = numba.njit(lambda x: x + 1)(41) == 42
except Exception as exc:
    res["numba"] = f"{type(exc).__name__}: {exc}"
print(json.dumps(res))
"""

# systemd's RestrictAddressFamilies= (allow list): socket() with any other family fails with EAFNOSUPPORT.
_AF_CHILD = _SECCOMP_LIB + r"""
import socket
families = [getattr(socket, name) for name in sys.argv[2].split()]
body = [jeq(NR["socket"], 0, 2 + len(families)), stmt(LD, arg(0))]
body += [jeq(fam, len(families) - i, 0) for i, fam in enumerate(families)]
body += [stmt(RET, ERRNO(errno.EAFNOSUPPORT))]
install(body)
for probe in ("AF_NETLINK", "AF_PACKET"):  # positive control: families outside the list are refused
    try:
        socket.socket(getattr(socket, probe), socket.SOCK_RAW, 0).close()
        sys.exit(f"{probe} was not refused: the filter is not active")
    except OSError as exc:
        assert exc.errno == errno.EAFNOSUPPORT, exc
sys.argv = [sys.argv[0]] + sys.argv[3:]  # the workload (appended) sees: PORT NOTIFY_SOCKET_PATH
"""


@needs_seccomp_arch
def test_memory_deny_write_execute_breaks_numba(tmp_path):
    arch = _SECCOMP_ARCH[platform.machine()]
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    # sanity: the same child without the filter runs numba
    plain = subprocess.run([sys.executable, "-c", "import numba; print(numba.njit(lambda x: x + 1)(41))"],
                           capture_output=True, text=True, timeout=300, env=env)
    assert plain.stdout.strip() == "42", plain.stderr
    child = subprocess.run([sys.executable, "-c", _MDWE_CHILD, json.dumps(arch)],
                           capture_output=True, text=True, timeout=300, env=env)
    assert child.returncode == 0, child.stderr
    res = json.loads(child.stdout.strip().splitlines()[-1])
    if res["seccomp"] != "ok":
        pytest.skip(f"seccomp filters unavailable here ({res['seccomp']})")
    # the filter behaves like systemd's: W+X and RW->RX are refused, plain RX file-less maps are fine
    assert (res["rwx"], res["mprotect_rx"], res["rx"]) == ("EPERM", "EPERM", "ok"), res
    assert res["numba"] is not True, "numba now works under W^X: MemoryDenyWriteExecute=yes can be enabled"
    assert "cannot allocate executable memory" in res["numba"], res


# -- SystemCallFilter= / RestrictAddressFamilies= against a traced start-up workload ----------------------

def _syscall_groups() -> dict[str, set[str]]:
    out = subprocess.run([SYSTEMD_ANALYZE, "syscall-filter", "--no-pager"], capture_output=True, text=True,
                         check=True, timeout=60).stdout
    groups: dict[str, set[str]] = {}
    current = None
    for line in out.splitlines():
        if line.startswith("@"):
            current = groups.setdefault(line.strip(), set())
        elif current is not None and line.strip() and not line.strip().startswith("#"):
            current.add(line.strip())
    return groups


def allowed_syscalls(unit: Path) -> set[str]:
    """Evaluate the unit's SystemCallFilter= lines the way systemd does (first line sets allow-list mode)."""
    groups = _syscall_groups()

    def expand(name: str) -> set[str]:
        if not name.startswith("@"):
            return {name}
        return set().union(*(expand(member) for member in groups[name]))

    allowed: set[str] = set()
    lines = values(unit, "Service", "SystemCallFilter")
    assert lines and not lines[0].startswith("~"), "expected an allow list"
    for line in lines:
        deny = line.startswith("~")
        names = set().union(*(expand(n) for n in line.lstrip("~").split()))
        allowed = allowed - names if deny else allowed | names
    return allowed


_WORKLOAD = r"""
import ctypes, json, os, socket, sys
# the service's runtime dependencies (pyproject), not every project module: other modules are work in
# progress and not part of the service path yet
import numpy, scipy.linalg, numba, can, cantools, rich, zenoh
numba.njit(lambda x: 2.0 * x)(1.0)                       # JIT
from controller.law.smc import smc_law                       # a project kernel, cache=True: compiled and
smc_law(0.01, 0.0, 1.0, 2.0, 1.0, 1.0, 1.0, 0.01)        # written to NUMBA_CACHE_DIR
port = int(sys.argv[1])
def cfg(d):
    c = zenoh.Config()
    for k, v in d.items():
        c.insert_json5(k, json.dumps(v))
    return c
router = zenoh.open(cfg({"mode": "peer", "scouting/multicast/enabled": False,
                         "listen/endpoints": [f"tcp/127.0.0.1:{port}"]}))
client = zenoh.open(cfg({"mode": "client", "scouting/multicast/enabled": False,
                         "connect/endpoints": [f"tcp/127.0.0.1:{port}"]}))
import threading
delivered = threading.Event()
sub = router.declare_subscriber("hoist/telemetry", lambda sample: delivered.set())
pub = client.declare_publisher("hoist/telemetry")
for _ in range(100):                                     # until the subscription has propagated
    pub.put(b"eta=0.03")
    if delivered.wait(0.1):
        break
assert delivered.is_set(), "Zenoh telemetry was not delivered over loopback TCP"
client.close(); router.close()
try:                                                     # SocketCAN (fails without the can module)
    s = socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW); s.close()
except OSError:
    pass
libc = ctypes.CDLL(None, use_errno=True)
libc.mlockall(1 | 2 | 4)                                 # MCL_CURRENT|MCL_FUTURE|MCL_ONFAULT: cheap here
libc.munlockall()
try:
    os.sched_setaffinity(0, os.sched_getaffinity(0))
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
    os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
except OSError:
    pass
from io_adapters.sd_notify import SdNotifier
rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM); rx.bind(sys.argv[2]); rx.settimeout(10)
n = SdNotifier({"NOTIFY_SOCKET": sys.argv[2], "WATCHDOG_USEC": "2000000"})
n.ready(); n.watchdog(); n.status("ok"); n.stopping()
assert rx.recv(64) == b"READY=1"
print("workload done")
"""


def _workload_env(tmp_path: Path) -> dict[str, str]:
    return {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba"), "MPLCONFIGDIR": str(tmp_path / "mpl"),
            "PYTHONDONTWRITEBYTECODE": "1"}


def _free_port() -> int:
    with socket.socket() as probe:  # a free loopback port for the Zenoh pair
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def unit_families(unit: Path = UNIT) -> list[str]:
    return " ".join(values(unit, "Service", "RestrictAddressFamilies")).split()


@needs_analyze
@pytest.mark.skipif(shutil.which("strace") is None, reason="strace not installed: cannot trace the workload")
def test_startup_workload_stays_inside_the_syscall_filter(tmp_path):
    trace = tmp_path / "trace"
    result = subprocess.run(
        ["strace", "-f", "-qq", "-o", str(trace), sys.executable, "-c", _WORKLOAD, str(_free_port()),
         str(tmp_path / "n.sock")],
        capture_output=True, text=True, timeout=600, env=_workload_env(tmp_path), cwd=REPO,
    )
    assert result.returncode == 0 and "workload done" in result.stdout, result.stderr[-3000:]
    text = trace.read_text()
    used = set(re.findall(r"^\d+\s+([a-z_0-9]+)\(", text, re.MULTILINE))
    assert {"socket", "sendto", "mmap", "mprotect", "sched_setscheduler", "mlockall"} <= used
    outside = sorted(used - allowed_syscalls(UNIT))
    assert not outside, f"system calls outside SystemCallFilter= (would fail with EPERM): {outside}"
    families = set(re.findall(r"^\d+\s+socket\((AF_[A-Z0-9]+)", text, re.MULTILINE))
    print(f"{len(used)} distinct system calls, all allowed; socket families tried: {sorted(families)}")
    # Zenoh enumerates interfaces through AF_NETLINK (getifaddrs); that the service copes without it is
    # shown by test_startup_workload_runs_under_the_address_family_restriction.
    assert families - set(unit_families()) <= {"AF_NETLINK"}


@needs_seccomp_arch
def test_startup_workload_runs_under_the_address_family_restriction(tmp_path):
    arch = _SECCOMP_ARCH[platform.machine()]
    result = subprocess.run(
        [sys.executable, "-c", _AF_CHILD + _WORKLOAD, json.dumps(arch), " ".join(unit_families()),
         str(_free_port()), str(tmp_path / "n.sock")],
        capture_output=True, text=True, timeout=600, env=_workload_env(tmp_path), cwd=REPO,
    )
    if result.stdout.startswith('{"seccomp"'):
        pytest.skip(f"seccomp filters unavailable here: {result.stdout.strip()}")
    assert result.returncode == 0 and "workload done" in result.stdout, result.stderr[-3000:]


# -- systemd-networkd files ------------------------------------------------------------------------------

def _networkd_binary() -> Path | None:
    for candidate in ("/usr/lib/systemd/systemd-networkd", "/lib/systemd/systemd-networkd"):
        if os.access(candidate, os.X_OK):
            return Path(candidate)
    return None


NETWORKD_FILES = ["80-can0.network", "80-vcan0.netdev", "80-vcan0.network"]


def test_networkd_files_content():
    can0 = SYSTEMD_DIR / "80-can0.network"
    assert values(can0, "Match", "Name") == ["can0"]
    assert values(can0, "CAN", "BitRate") == ["1M"] and values(can0, "CAN", "RestartSec")
    vcan = SYSTEMD_DIR / "80-vcan0.netdev"
    assert values(vcan, "NetDev", "Kind") == ["vcan"] and values(vcan, "NetDev", "Name") == ["vcan0"]
    assert values(SYSTEMD_DIR / "80-vcan0.network", "Match", "Name") == ["vcan0"]


@pytest.mark.skipif(_networkd_binary() is None, reason="systemd-networkd not installed: cannot check its keys")
@pytest.mark.parametrize("name", NETWORKD_FILES)
def test_networkd_keys_are_known_to_networkd(name):
    """networkd has no offline verifier; its key table (gperf, "Section.Key" strings) is in the binary."""
    blob = _networkd_binary().read_bytes()
    known = lambda section, key: f"\0{section}.{key}\0".encode() in blob  # noqa: E731
    assert known("CAN", "BitRate") and not known("CAN", "BitRat")  # the probe can tell
    unknown = [f"[{s}] {k}" for s, k, _ in parse_unit(SYSTEMD_DIR / name) if not known(s, k)]
    assert not unknown, f"{name}: keys systemd-networkd does not know: {unknown}"
    if name.endswith(".netdev"):
        assert b"\0vcan\0" in blob  # Kind=vcan is a netdev kind of this networkd


# -- install.sh ------------------------------------------------------------------------------------------

INSTALL = SYSTEMD_DIR / "install.sh"


def run_install(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["sh", str(INSTALL), *args], capture_output=True, text=True, timeout=300)


def snapshot(root: Path) -> dict[str, tuple]:
    state = {}
    for path in sorted(root.rglob("*")):
        st = path.lstat()
        if path.is_symlink():
            detail = os.readlink(path)
        elif path.is_file():
            detail = hashlib.sha256(path.read_bytes()).hexdigest()
        else:
            detail = None
        state[str(path.relative_to(root))] = (stat.filemode(st.st_mode), st.st_uid, st.st_gid, detail)
    return state


@pytest.mark.parametrize("shell", ["sh", "dash", "bash"])
def test_install_sh_parses_as_posix_sh(shell):
    if shutil.which(shell) is None:
        pytest.skip(f"{shell} not installed")
    args = [shell, "--posix", "-n", str(INSTALL)] if shell == "bash" else [shell, "-n", str(INSTALL)]
    result = subprocess.run(args, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert INSTALL.read_text().startswith("#!/bin/sh\n")


def test_install_dry_run_prints_actions_and_changes_nothing(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    result = run_install("--dry-run", "--root", str(root), "--can", "both", "--ip-allow", "10.20.0.0/24")
    assert result.returncode == 0, result.stderr
    out = result.stdout
    assert "dry run" in out
    for expected in (f"install -m 0644 {UNIT} {root}/etc/systemd/system/hoistctl.service",
                     f"systemd-sysusers --root={root} {root}/etc/sysusers.d/hoistctl.conf",
                     f"{root}/etc/systemd/network/80-can0.network",
                     f"{root}/etc/systemd/network/80-vcan0.netdev",
                     f"{root}/etc/hoistctl/hoist.toml",
                     f"{root}/etc/hoistctl/envelope/advisory.json",
                     f"{root}/etc/systemd/system/hoistctl.service.d/50-ip-allow.conf",
                     f"systemctl --root={root} enable hoistctl.service"):
        assert expected in out, f"{expected!r} not in:\n{out}"
    assert list(root.iterdir()) == []


def test_install_clears_the_numba_cache_of_the_previous_version(tmp_path):
    # kernels inlining functions of other files are not invalidated by numba when those files change
    root = tmp_path / "root"
    cache = root / "var" / "cache" / "hoistctl" / "numba"
    cache.mkdir(parents=True)
    (cache / "step.fused_step-1.py311.nbi").write_bytes(b"stale")
    result = run_install("--dry-run", "--root", str(root), "--can", "none")
    assert result.returncode == 0, result.stderr
    assert f"+ rm -rf {cache}" in result.stdout
    assert (cache / "step.fused_step-1.py311.nbi").exists()   # a dry run changes nothing
    cache_free = tmp_path / "fresh"
    cache_free.mkdir()
    result = run_install("--dry-run", "--root", str(cache_free), "--can", "none")
    assert result.returncode == 0 and "rm -rf" not in result.stdout


@pytest.mark.parametrize("args, message", [
    (["--can", "wifi"], "--can must be"),
    (["--ip-allow", "10.0.0.0/8;reboot"], "not an IPv4/IPv6 address"),
    (["--root", "relative/dir"], "absolute path"),
    (["--frobnicate"], "unknown argument"),
])
def test_install_rejects_bad_arguments(args, message):
    result = run_install("--dry-run", *args)
    assert result.returncode != 0 and message in result.stderr


@needs_analyze
@pytest.mark.skipif(shutil.which("systemd-sysusers") is None or shutil.which("systemctl") is None,
                    reason="systemd-sysusers/systemctl not installed: cannot install into an offline root")
@pytest.mark.skipif(os.geteuid() != 0, reason="installing into an offline root sets root ownership: needs root")
def test_install_into_root_is_idempotent_and_the_result_verifies(tmp_path):
    root = tmp_path / "root"
    root.mkdir()
    args = ("--root", str(root), "--can", "both", "--ip-allow", "10.20.0.0/24", "--ip-allow", "fd00::/64")
    first = run_install(*args)
    assert first.returncode == 0, first.stderr
    before = snapshot(root)
    second = run_install(*args)
    assert second.returncode == 0, second.stderr
    assert "nothing to change" in second.stdout
    assert not re.search(r"^\+ (install|mkdir|chmod|chown) ", second.stdout, re.MULTILINE), second.stdout
    assert snapshot(root) == before

    passwd = [l.split(":") for l in (root / "etc/passwd").read_text().splitlines() if l.startswith("hoistctl:")]
    assert len(passwd) == 1
    _, _, uid, gid, _, home, shell = passwd[0]
    assert int(uid) < 1000 and home == "/var/lib/hoistctl" and shell == "/usr/sbin/nologin"
    conf = root / "etc/hoistctl/hoist.toml"
    assert conf.read_bytes() == (REPO / "config/hoist.toml").read_bytes()
    assert stat.S_IMODE(conf.stat().st_mode) == 0o640
    assert (conf.stat().st_uid, conf.stat().st_gid) == (0, int(gid))
    # the configuration's advisory table (relative to it) is installed beside it
    table = root / "etc/hoistctl/envelope/advisory.json"
    assert table.read_bytes() == (REPO / "config/envelope/advisory.json").read_bytes()
    assert (root / "etc/systemd/system/multi-user.target.wants/hoistctl.service").is_symlink()
    for name in NETWORKD_FILES:
        assert (root / "etc/systemd/network" / name).read_bytes() == (SYSTEMD_DIR / name).read_bytes()
    dropin = root / "etc/systemd/system/hoistctl.service.d/50-ip-allow.conf"
    assert "IPAddressAllow=10.20.0.0/24 fd00::/64" in dropin.read_text()

    # a site config is never overwritten
    conf.write_text("# site edited\n")
    assert run_install(*args).returncode == 0
    assert conf.read_text() == "# site edited\n"

    # the installed unit plus its drop-in verify cleanly in the installed tree
    add_stub(root)
    result = verify(root, root / "etc/systemd/system/hoistctl.service")
    assert diagnostics(result) == [] and result.returncode == 0, diagnostics(result)
    dropped = dropin.read_text().replace("IPAddressAllow", "IPAdressAllow")
    dropin.write_text(dropped)
    assert any("Unknown key 'IPAdressAllow'" in p
               for p in diagnostics(verify(root, root / "etc/systemd/system/hoistctl.service")))
