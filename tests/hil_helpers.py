"""Shared set-up and checks of the cross-process HIL tests (tests/test_netns_cycle.py over udp_multicast in
a network namespace, tests/test_vcan_socketcan.py over SocketCAN vcan0): the default configuration with
only the bus changed, the fault schedule covering every fault of the plant's injection API, and the
assertions on the plant's record and the service's counters."""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from tests.config_copies import with_absolute_table

ROOT = Path(__file__).resolve().parents[1]
ETA_LIMIT = 0.1


def hil_config(tmp_path: Path, interface: str, channel: str) -> Path:
    """config/hoist.toml with only [can] interface/channel replaced. The real-time set-up stays as
    configured (SCHED_FIFO 45, mlockall): on this shared 2-core machine the service and the plant keep
    their 2 ms periods only as real-time processes (measured: 4968 overruns in a cycle without)."""
    text = (ROOT / "config" / "hoist.toml").read_text()
    subs = [(r'^interface = \{ value = "[^"]*"', f'interface = {{ value = "{interface}"'),
            (r'^channel   = \{ value = "[^"]*"', f'channel   = {{ value = "{channel}"')]
    for pat, rep in subs:
        text, n = re.subn(pat, rep, text, count=1, flags=re.M)
        assert n == 1, f"config/hoist.toml: no line matching {pat!r}"
    # the service's event log goes to the test's directory, not the deployment's /var/lib/hoistctl (which
    # is also read-only in the VM)
    text = re.sub(r'^log_path(\s*)= \{ value = "[^"]*"', lambda m: f'log_path{m.group(1)}= {{ value = "{tmp_path}/events.jsonl"',
                  text, count=1, flags=re.M)
    p = tmp_path / f"hil-{interface}.toml"
    p.write_text(with_absolute_table(text))
    return p


# One fault at a time, each followed by time to recover (the operator acknowledges every 0.1 s), so
# the PLC frame shows each fault separately. Reasons: the names of the DBC's CTRL_Interlock.Reason.
GAP = 1.0
FAULTS = [
    ({"duration": 0.3, "fault": "drop", "frame": "LC1_Tension"}, {"input_stale", "e2e_counter", "input_invalid"}),
    ({"duration": 0.3, "fault": "corrupt_crc", "frame": "LC2_Tension"}, {"e2e_crc", "input_invalid"}),
    ({"duration": 0.3, "fault": "repeat_counter", "frame": "SUSP1_Displacement"}, {"e2e_counter", "input_invalid"}),
    ({"duration": 0.3, "fault": "delay", "frame": "HOIST_Encoder", "seconds": 0.02, "jitter_s": 0.004},
     {"input_stale", "e2e_counter", "input_invalid"}),
    ({"duration": 0.3, "fault": "error_frame", "class_bits": 0x040}, {"bus_error", "input_invalid"}),   # bus-off
    ({"duration": 0.3, "fault": "stop_device", "node": "MRD1"}, {"input_stale", "driver_fault", "driver_tracking"}),
    ({"duration": 1.0, "fault": "freeze", "frame": "LC1_Tension", "signal": "Tension"},
     {"input_stuck", "load_implausible", "eta_limit", "eta_predicted", "observer_nis"}),
]
T_FIRST = 0.5


def fault_schedule(path: Path, t_first: float = T_FIRST, faults=FAULTS) -> tuple[Path, list[tuple[float, float, dict, set]]]:
    """Write the schedule of ``faults`` (entries of FAULTS; first fault at t_first [s] of plant time);
    returns it with [(t_start, t_end, entry, allowed reasons)]."""
    entries, windows = [], []
    t = t_first
    for e, reasons in faults:
        d = dict(e, t=round(t, 6))
        if d["fault"] == "error_frame":
            d.pop("duration")
            entries.append(d)
            # the bus is back to error-active with a "restarted" error frame at the end of the window
            entries.append({"t": round(t + e["duration"], 6), "fault": "error_frame", "class_bits": 0x100})
        else:
            entries.append(d)
        windows.append((t, t + e["duration"], e, reasons))
        t += e["duration"] + GAP
    path.write_text(json.dumps(entries))
    return path, windows


# the mid-trip schedule of the full-cycle runs in the VM: at constant speed (20 .. 64 s of the cycle),
# where the estimator restarts from its wide prior after every acknowledged fault
T_MID_TRIP = 30.0


def run_cycle_with_faults(tmp_path: Path, interface: str, channel: str, *, netns: bool, time_scale: float,
                          timeout: float, lockstep: bool = False, seconds: float | None = None,
                          t_first: float = T_MID_TRIP, faults=FAULTS) -> dict:
    """One hoisting cycle (the full cycle, or its first ``seconds``) with ``faults`` (default: every
    fault of the injection API) injected mid-trip from t_first (one cross-process run instead of two: in
    the emulated VM each run costs minutes of start-up). Asserts both the full-cycle checks outside the
    fault span and the per-fault checks inside it, and in lock-step that every period took its turn
    with no handshake timeout; returns the run's JSON."""
    cfg = hil_config(tmp_path, interface, channel)
    sched, windows = fault_schedule(tmp_path / "faults-mid-trip.json", t_first=t_first, faults=faults)
    doc = run_hil(cfg, netns=netns, seconds=seconds, schedule=sched, ack_every=0.1, time_scale=time_scale,
                  timeout=timeout, lockstep=lockstep)
    periods = 42000 if seconds is None else round(seconds * 500)   # 84 s (or the segment) at 500 Hz
    rec = check_full_cycle(doc, injected=(windows[0][0], windows[-1][1] + GAP))
    assert rec["periods"] == periods, f"{rec['periods']} periods integrated, expected {periods}"
    seen = check_faults(doc, windows)
    assert [f for f, _ in seen] == [e["fault"] for e, _ in faults]
    if lockstep:
        check_lockstep(doc, periods)
    return doc


def check_lockstep(doc: dict, periods: int) -> None:
    """Lock-step: every period took its turn (the plant's ticks all reached the service and were
    acknowledged within the bounded wait) and loop time advanced one period per turn (no overrun)."""
    assert doc["lockstep"] is True, doc.get("lockstep")
    ls = doc["plant"]["run"]["lockstep"]
    assert ls["timeouts"] == 0 and ls["received"] == periods, ls
    assert doc["service"]["lockstep"]["peer_seq"] == periods, doc["service"]["lockstep"]
    assert doc["service"]["loop"]["overruns"] == 0, doc["service"]["loop"]


def schedule_seconds(windows) -> float:
    return windows[-1][1] + 0.8


def run_hil(config: Path, *, netns: bool, seconds=None, time_scale=1.0, schedule=None, ack_every=None,
            latency=False, timeout=1800.0, lockstep=False) -> dict:
    """python -m controller.hil in a subprocess (optionally in a new network namespace); its JSON."""
    cmd = [sys.executable, "-m", "controller.hil", "--config", str(config), "--time-scale", str(time_scale),
           "--timeout", str(timeout)]
    if seconds is not None:
        cmd += ["--seconds", str(seconds)]
    if schedule is not None:
        cmd += ["--schedule", str(schedule)]
    if ack_every is not None:
        cmd += ["--ack-every", str(ack_every)]
    if latency:
        cmd += ["--latency"]
    if plant_rt_priority():
        cmd += ["--plant-rt-priority", str(plant_rt_priority())]
    if lockstep:
        cmd.append("--lockstep")
    if netns:
        cmd.append("--netns")
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    r = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout + 900)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    assert lines, f"controller.hil printed no JSON (exit {r.returncode}): {r.stderr[-3000:]}"
    doc = json.loads(lines[-1])
    assert doc.get("returncodes") == {"plant": 0, "service": 0}, (doc.get("returncodes"), r.stderr[-3000:])
    assert doc["plant"] is not None and doc["service"] is not None, doc
    return doc


def plant_rt_priority() -> int | None:
    """The plant runs one below the service's SCHED_FIFO priority when this process may do that."""
    try:
        os.sched_get_priority_max(os.SCHED_FIFO)
        if os.geteuid() != 0:
            return None
    except (AttributeError, OSError):
        return None
    return 44


def netns_available() -> str | None:
    """None if `unshare -n` with loopback set-up works here, else the reason."""
    if shutil.which("unshare") is None or shutil.which("ip") is None:
        return "needs unshare(1) and ip(8) (util-linux, iproute2)"
    r = subprocess.run(["unshare", "-n", "sh", "-c", "ip link set lo up"], capture_output=True, text=True)
    if r.returncode != 0:
        return f"cannot create a network namespace (unshare -n: {r.stderr.strip() or r.returncode}; needs root or CAP_SYS_ADMIN)"
    return None


# Timing faults of a shared, loaded test machine (other jobs' real-time work can stall both processes):
# the interlock latches them and the operator acknowledges; they are tolerated in a fault-free cycle
# only if they are rare. Any other FAULT and every TRIP fails the cycle.
TIMING_REASONS = {"overrun_burst", "input_stale", "driver_fault"}
MAX_TIMING_FAULT_FRACTION = 0.05


def after_arming(changes: list) -> list:
    """The interlock changes of a HIL record from the first OK/WARN on ([] when the service never armed)."""
    armed = next((i for i, c in enumerate(changes) if c[1] in ("OK", "WARN")), None)
    return changes[armed:] if armed is not None else []


def _brief(changes: list, n: int = 8) -> str:
    """At most n interlock changes, and how many more (a noisy run can have hundreds)."""
    more = f" ... and {len(changes) - n} more" if len(changes) > n else ""
    return f"{changes[:n]}{more}"


def check_full_cycle(doc: dict, injected: tuple[float, float] | None = None) -> dict:
    """|eta| < 0.1 over the plant's true record; the service armed and stayed armed except for rare,
    acknowledged timing faults; no TRIP; no frame rejected. ``injected`` = (t_a, t_b): a span of
    injected faults (check_faults judges it); interlock changes inside it are not judged here, and the
    frame rejects are then the injected ones (check_faults asserts those)."""
    rec = doc["plant"]["record"]
    changes = rec["interlock"]
    assert rec["interlock_seen"], "the plant (PLC side) never received CTRL_Interlock"
    armed = [c for c in changes if c[1] in ("OK", "WARN")]
    assert armed, f"the service never armed: {changes}"
    after = changes[changes.index(armed[0]):]
    if injected is not None:
        ta, tb = injected
        inside = [c for c in after if ta <= c[0] <= tb]
        # re-armed at the end of the span: the state at t_b is OK or WARN
        at_end = [c for c in after if c[0] <= tb]
        assert at_end and at_end[-1][1] in ("OK", "WARN"), f"not re-armed after the injected faults: {_brief(inside)}"
        after = [c for c in after if not ta <= c[0] <= tb]
    t_end = doc["plant"]["stats"]["t"]
    trips = [c for c in after if c[1] == "TRIP"]
    assert not trips, f"TRIP in a fault-free cycle: {_brief(trips)} (all: {_brief(changes)})"
    faults = [c for c in after if c[1] == "FAULT"]
    bad = [c for c in faults if c[2] not in TIMING_REASONS]
    assert not bad, f"FAULT in a fault-free cycle: {len(bad)} times, {_brief(bad)} (all: {_brief(changes)})"
    t_fault = 0.0
    for i, c in enumerate(after):
        if c[1] == "FAULT":
            t_fault += (after[i + 1][0] if i + 1 < len(after) else t_end) - c[0]
    assert t_fault <= MAX_TIMING_FAULT_FRACTION * t_end, (
        f"{t_fault:.2f} s of {t_end:.1f} s in FAULT (timing faults {_brief(faults)}): the machine could not keep "
        f"the period")
    assert rec["max_abs_eta"] < ETA_LIMIT, (f"max |eta| = {rec['max_abs_eta']:.4f} at t = {rec['t_max_abs_eta']:.2f} s "
                                            f">= {ETA_LIMIT}")
    svc = doc["service"]
    codec = {k: v for k, v in svc["io"].get("codec_rejects", {}).items() if v}
    assert injected is not None or not codec, f"frames rejected in a fault-free cycle: {codec}"
    print(f"max |eta| {rec['max_abs_eta']:.4f} at {rec['t_max_abs_eta']:.2f} s; timing faults {_brief(faults)} "
          f"({t_fault:.2f} s); plant {doc['plant']['run']}; service overruns {svc['loop']['overruns']}")
    return rec


def check_faults(doc: dict, windows) -> list:
    """Each fault of the schedule shows on the PLC frame (plant record) with an expected reason, after
    the interlock had re-armed; the service's counters carry each fault's signature."""
    rec = doc["plant"]["record"]
    changes = rec["interlock"]
    seen = []
    for t0, t1, e, reasons in windows:
        before = [c for c in changes if c[0] < t0]
        assert before and before[-1][1] in ("OK", "WARN"), (
            f"{e['fault']} at t = {t0:.2f} s: interlock not re-armed before it ({before[-1:] or 'nothing'}); {changes}")
        hit = [c for c in changes if t0 <= c[0] <= t1 + 0.1 and c[1] in ("FAULT", "TRIP")]
        assert hit, f"{e['fault']} in [{t0:.2f}, {t1:.2f}] s not reported on CTRL_Interlock: {changes}"
        assert hit[0][2] in reasons, f"{e['fault']}: reason {hit[0][2]!r}, expected one of {sorted(reasons)}"
        seen.append((e["fault"], hit[0]))
    # the service's counters carry the signature of each kind of fault the schedule injected
    kinds = {e["fault"] for _, _, e, _ in windows}
    svc = doc["service"]
    rej = svc["io"]["codec_rejects"]
    if "corrupt_crc" in kinds:
        assert rej["crc"] > 0, f"corrupt CRC not counted: {rej}"
    if "repeat_counter" in kinds:
        assert rej["counter_repeated"] > 0, f"repeated counter not counted: {rej}"
    errs = svc["bus"]["errors"]
    if "error_frame" in kinds:
        assert errs.get("bus_off", 0) >= 1 and errs.get("restarted", 0) >= 1, f"error frames not decoded: {errs}"
    inj = doc["plant"]["injected"]
    counted = kinds & {"drop", "freeze", "corrupt_crc", "repeat_counter", "delay", "error_frame"}
    assert all(inj[k] > 0 for k in counted), inj
    return seen
