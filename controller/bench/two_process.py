"""Cross-process hardware-in-the-loop run: `hoistctl run` (the service) and `hoistctl plant` (the
CAN-attached plant) as two processes on one CAN bus, as on a HIL bench.

    python -m controller.hil --config CFG [--seconds S] [--time-scale K] [--schedule F.json]
                             [--latency] [--netns] [--timeout S] [--can-log FILE]

1. starts the service with a private NOTIFY_SOCKET and waits for READY=1 (after warm-up and
   activation), with `--hil-auto-reset --stats-json`;
2. optionally (``--latency``) listens on the bus itself and timestamps every frame (one clock for all);
3. starts the plant (one full hoisting cycle unless --seconds) and waits for it to finish;
4. stops the service with SIGTERM (orderly stop) and prints one JSON object:
   ``{"plant": <hoistctl plant JSON, with "record">, "service": <--stats-json>, "latency": {...}|null,
   "returncodes": {...}, "time_scale": K, "wall_s": ...}``.

``--netns`` re-executes the command inside a new network namespace (``unshare -n``, loopback up, a
multicast route on lo) -- the only place the ``udp_multicast`` interface may be used. The bus is the
config's ``[can] interface/channel``. Not RT-safe (orchestration).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

__all__ = ["run_hil", "latency_stats", "main"]

ROOT = Path(__file__).resolve().parents[1]
SENSOR_LAST_ID = 0x120   # HOIST_Encoder: the last frame of the plant's per-period burst
SETPOINT_ID = 0x020      # MRD1_Setpoint: the first frame the service writes after its step


def _last_json(text: str) -> dict | None:
    for line in reversed(text.strip().splitlines()):
        line = line.strip()
        if line.startswith("{"):
            try:
                return json.loads(line)
            except json.JSONDecodeError:
                return None
    return None


class _Sniffer:
    """A listening node: every frame's bus timestamp and ID (no filters, blocking recv in a thread)."""

    def __init__(self, interface: str, channel: str) -> None:
        import can
        from io_adapters.can.bus import INTERFACES

        spec = INTERFACES[interface]
        self.bus = can.Bus(interface=interface, channel=channel, ignore_config=True, **spec.defaults)
        self.frames: list[tuple[float, int]] = []
        self._stop = threading.Event()
        self._t = threading.Thread(target=self._run, name="hil-sniffer", daemon=True)
        self._t.start()

    def _run(self) -> None:
        rx, out = self.bus.recv, self.frames
        while not self._stop.is_set():
            m = rx(0.1)
            if m is not None and not m.is_error_frame:
                out.append((m.timestamp, m.arbitration_id))

    def close(self) -> None:
        self._stop.set()
        self._t.join(timeout=5.0)
        self.bus.shutdown()


def latency_stats(frames: list[tuple[float, int]], period_s: float, t_skip_s: float = 1.0) -> dict:
    """Sensor-to-setpoint latency from a bus capture: for every MRD1_Setpoint, the time since the latest
    HOIST_Encoder frame (the end of the plant's sensor burst) before it. The service runs on its own
    grid, so this is the phase between the two grids (0 .. one period) plus the service's read ->
    update -> limits -> write time; the first t_skip_s (start-up, arming) are left out."""
    import numpy as np

    if not frames:
        return {"n": 0, "p50_us": None, "p99_us": None, "max_us": None}
    t0 = frames[0][0]
    last_sensor = None
    lat = []
    for ts, fid in frames:
        if fid == SENSOR_LAST_ID:
            last_sensor = ts
        elif fid == SETPOINT_ID and last_sensor is not None and ts - t0 >= t_skip_s:
            d = ts - last_sensor
            if 0.0 <= d <= 10 * period_s:   # longer gaps are outages (counted), not latency
                lat.append(d)
    gaps = sum(1 for ts, fid in frames if fid == SETPOINT_ID) - len(lat)
    if not lat:
        return {"n": 0, "p50_us": None, "p99_us": None, "max_us": None, "excluded": gaps}
    a = np.array(lat) * 1e6
    return {"n": int(a.size), "p50_us": float(np.percentile(a, 50)), "p99_us": float(np.percentile(a, 99)),
            "max_us": float(a.max()), "mean_us": float(a.mean()), "excluded": int(gaps)}


def run_hil(config: str | Path, seconds: float | None = None, time_scale: float = 1.0,
            schedule: str | Path | None = None, latency: bool = False, timeout_s: float = 900.0,
            ready_timeout_s: float = 600.0, python: str = sys.executable, ack_every_s: float | None = None,
            plant_rt_priority: int | None = None, lockstep: bool = False, direction: str | None = None,
            payload_kg: float | None = None, can_log: str | Path | None = None) -> dict:
    """Run the service and the plant as two processes; returns the combined JSON document.
    lockstep: both take turns, one period each (`--lockstep`; io_adapters/can/lockstep.py) instead of
    keeping a (scaled) wall-clock pace; time_scale then only paces the operator (acknowledgements every
    ack_every_s * time_scale wall seconds) and is the caller's estimate of wall seconds per loop second.
    ack_every_s: an "operator" acknowledges (SIGUSR1) every that many loop seconds while the plant runs,
    so latched conditions re-arm once their cause has cleared (a fault schedule then shows each fault).
    plant_rt_priority: the plant runs SCHED_FIFO at this priority with mlockall and a frozen gc
    (`hoistctl plant --rt-priority`), as the service runs
    with its configured [service] rt_priority: on a loaded machine both sides then keep their periods.
    direction ("up" | "down"), payload_kg: the plant's trip (`hoistctl plant --direction/--payload`); the
    service runs on the configuration and learns the trip from the PLC's HOIST_Trip frame and its load cells.
    can_log: every frame of the bus from the plant's start to its end, logged to this file by this process
    (a third node on the bus, io_adapters/can/buslog.py; the format follows the extension, docs/replay.md),
    so neither the service's nor the plant's timing carries the logging; its counters are ``doc["can_log"]``."""
    from controller.config import load_config

    cfg = load_config(config)
    can_cfg = cfg["can"]
    period = 1.0 / cfg["service"]["control_rate_hz"]
    tmp = Path(tempfile.mkdtemp(prefix="hoist-hil-"))
    env = dict(os.environ, PYTHONPATH=str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    for k in ("WATCHDOG_USEC", "WATCHDOG_PID"):
        env.pop(k, None)
    sock_path = str(tmp / "notify.sock")
    rx = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    rx.bind(sock_path)
    env_svc = dict(env, NOTIFY_SOCKET=sock_path)
    ts = ["--lockstep"] if lockstep else ["--time-scale", repr(float(time_scale))]
    t_start = time.monotonic()
    svc = subprocess.Popen([python, "-m", "controller.cli", "run", "--config", str(config), *ts, "--hil-auto-reset",
                            "--stats-json"], cwd=ROOT, env=env_svc, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                           text=True)
    plant = None
    sniffer = None
    buslog = None
    acks = [0]
    doc: dict = {"time_scale": time_scale, "lockstep": bool(lockstep), "config": str(config), "bus": f"{can_cfg['interface']}:{can_cfg['channel']}"}
    try:
        deadline = time.monotonic() + ready_timeout_s
        seen = b""
        while b"READY=1" not in seen:
            left = deadline - time.monotonic()
            if svc.poll() is not None:
                raise RuntimeError(f"service exited before READY=1 (exit {svc.poll()}): {_tail(svc)}")
            if left <= 0:
                raise RuntimeError(f"service not ready after {ready_timeout_s:g} s: {_tail(svc)}")
            rx.settimeout(min(left, 1.0))
            try:
                seen += rx.recv(4096) + b"\n"
            except socket.timeout:
                pass
        doc["service_ready_s"] = time.monotonic() - t_start
        if latency:
            sniffer = _Sniffer(can_cfg["interface"], can_cfg["channel"])
        if can_log is not None:
            from io_adapters.can.buslog import BusLogger
            buslog = BusLogger(can_log, can_cfg["interface"], can_cfg["channel"])
        cmd = [python, "-m", "controller.cli", "plant", "--config", str(config), *ts]
        if plant_rt_priority:
            cmd += ["--rt-priority", str(int(plant_rt_priority))]
        if seconds is not None:
            cmd += ["--seconds", repr(float(seconds))]
        if direction is not None:
            cmd += ["--direction", direction]   # the plant's trip; the service learns it from HOIST_Trip
        if payload_kg is not None:
            cmd += ["--payload", repr(float(payload_kg))]
        if schedule is not None:
            cmd += ["--schedule", str(schedule)]
        plant = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if ack_every_s:
            threading.Thread(target=_operator, args=(svc, plant, ack_every_s * time_scale, acks), daemon=True).start()
        try:
            p_out, p_err = plant.communicate(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            plant.kill()
            p_out, p_err = plant.communicate()
            raise RuntimeError(f"plant did not finish within {timeout_s:g} s") from None
        doc["operator_acks"] = acks[0]
        if buslog is not None:
            buslog.close()
            doc["can_log"] = buslog.stats()
            buslog = None
        doc["plant"] = _last_json(p_out)
        doc["plant_stderr"] = p_err.strip().splitlines()[-5:]
        if sniffer is not None:
            sniffer.close()
            doc["latency"] = latency_stats(sniffer.frames, period * time_scale)
            doc["latency"]["period_us"] = period * 1e6
            doc["latency"]["frames"] = len(sniffer.frames)
            sniffer = None
        svc.send_signal(signal.SIGTERM)
        s_out, s_err = svc.communicate(timeout=120)
        doc["service"] = _last_json(s_out)
        doc["service_stderr"] = s_err.strip().splitlines()[-5:]
        doc["returncodes"] = {"plant": plant.returncode, "service": svc.returncode}
    finally:
        if sniffer is not None:
            sniffer.close()
        if buslog is not None:
            buslog.close()
        for p in (plant, svc):
            if p is not None and p.poll() is None:
                p.kill()
                p.wait()
        rx.close()
        shutil.rmtree(tmp, ignore_errors=True)
    doc["wall_s"] = time.monotonic() - t_start
    return doc


def _operator(svc: subprocess.Popen, plant: subprocess.Popen, every_wall_s: float, acks: list) -> None:
    ev = threading.Event()
    while not ev.wait(every_wall_s):
        if plant.poll() is not None or svc.poll() is not None:
            return
        svc.send_signal(signal.SIGUSR1)
        acks[0] += 1


def _tail(p: subprocess.Popen) -> str:
    if p.poll() is None:
        return "(still running)"
    out, err = p.communicate()
    return (err or out or "").strip()[-2000:]


NETNS_SETUP = "ip link set lo up && (ip route add 224.0.0.0/4 dev lo 2>/dev/null || true) && exec \"$@\""


def netns_argv(argv: list[str]) -> list[str]:
    """argv run inside a new network namespace with loopback up and a multicast route on lo."""
    return ["unshare", "-n", "sh", "-c", NETNS_SETUP, "sh", *argv]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m controller.hil", description=__doc__.split("\n\n")[0])
    p.add_argument("--config", required=True)
    p.add_argument("--seconds", type=float, default=None, help="plant run time [s] (default: one full cycle)")
    p.add_argument("--time-scale", type=float, default=1.0, metavar="K", help="wall seconds per loop second")
    p.add_argument("--schedule", default=None, help="fault schedule for the plant (JSON, plant_sim/hil/schedule.py)")
    p.add_argument("--latency", action="store_true", help="timestamp every frame on the bus; sensor->setpoint latency")
    p.add_argument("--timeout", type=float, default=900.0, help="bound of the plant run [s wall]")
    p.add_argument("--ack-every", type=float, default=None, metavar="S",
                   help="operator acknowledgement (SIGUSR1) every S loop seconds during the run")
    p.add_argument("--plant-rt-priority", type=int, default=None, metavar="N",
                   help="the plant process runs SCHED_FIFO priority N, mlockall, gc frozen (needs CAP_SYS_NICE)")
    p.add_argument("--netns", action="store_true", help="run inside a new network namespace (udp_multicast)")
    p.add_argument("--direction", default=None, choices=["up", "down"], help="the plant's trip direction")
    p.add_argument("--payload", type=float, default=None, metavar="KG", help="the plant's trip payload [kg]")
    p.add_argument("--can-log", default=None, metavar="FILE",
                   help="log every frame of the bus during the plant's run to FILE (.log, .asc, .blf; this process)")
    p.add_argument("--lockstep", action="store_true",
                   help="service and plant take turns, one period each (with --time-scale K as the operator's pace)")
    a = p.parse_args(argv)
    if a.netns:
        args = [x for x in (sys.argv[1:] if argv is None else argv) if x != "--netns"]
        return subprocess.run(netns_argv([sys.executable, "-m", "controller.hil", *args])).returncode
    try:
        doc = run_hil(a.config, a.seconds, a.time_scale, a.schedule, a.latency, a.timeout, ack_every_s=a.ack_every,
                      plant_rt_priority=a.plant_rt_priority, lockstep=a.lockstep, direction=a.direction,
                      payload_kg=a.payload, can_log=a.can_log)
    except (RuntimeError, ValueError) as exc:
        print(f"controller.hil: {exc}", file=sys.stderr)
        return 1
    print(json.dumps(doc))
    rc = doc.get("returncodes", {})
    return 0 if rc.get("plant") == 0 and rc.get("service") == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
