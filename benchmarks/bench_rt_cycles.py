#!/usr/bin/env python3
"""How often the real-time two-process full hoisting cycle ends clean: `hoistctl run` and `hoistctl
plant` as two processes in real time (x1) over python-can udp_multicast in a network namespace (as
tests/test_netns_cycle.py and controller/bench/two_process.py run them; SCHED_FIFO as deployed when
run as root), the operator acknowledging every 0.1 s, N runs back to back.

A run is *clean* when the service armed and, from then on, the plant (the PLC side) saw no TRIP and no
FAULT at all, |eta| stayed below 0.1 on the plant's true record and no frame was rejected. ``passed``
is the weaker judgement of the CI check (tests/hil_helpers.py ``check_full_cycle``: rare acknowledged
timing faults tolerated). ``trips`` / ``faults`` count the TRIP / FAULT transitions after arming over all
runs, ``reasons`` counts them by reason ("TRIP eta_predicted", "FAULT driver_tracking", ...).

    sudo python benchmarks/bench_rt_cycles.py [--runs N] [--timeout S] [--json] [--keep DIR]

``--keep DIR`` keeps what each run k left for the analysis of a failure: ``run-k.json`` (the whole
document of controller.hil: the plant's record, the service's --stats-json), ``events-k.jsonl`` (the
service's event log) and ``bus-k.log`` (every frame on the bus, candump format, logged by the
orchestrating process; `hoistctl replay` reads it; about 25 MB a run); each outcome then also has
``setpoint_lead_ms`` (``setpoint_lead``: how long before the plant's next sensor burst the setpoints
arrived, p1/p50/p99, and the plant periods that received none or more than one). The logging costs that process
CPU on this 2-core machine, so a kept batch is not the benchmark's figure.

Prints one JSON object: {"runs", "clean_runs", "passed", "trips", "faults", "reasons": {...}, "bus", "rt",
"load_avg_start", "load_avg_end", "outcomes": [{"clean", "passed", "failure", "trip_fault": [[t, state,
reason], ...], "max_abs_eta", "t_max_abs_eta", "service_overruns", "service_skipped", "plant_late",
"plant_skipped", "codec_rejects", "service_wake_max_ms", "service_step_max_ms", "stale_periods", "wall_s"}, ...]}. About 2 min per run; the outcome depends on the
machine's load, which is why this is a benchmark and not a CI test. Exit status 2 when no network
namespace can be made. Not RT-safe (tooling).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests import hil_helpers as hh  # noqa: E402  (the repository root is on the path from here on)

GROUP = "239.74.163.3"


def judge(doc: dict) -> dict:
    """What one run ended in, from the plant's record (the PLC side) and the service's counters."""
    rec = doc["plant"]["record"]
    changes = rec["interlock"]
    after = hh.after_arming(changes)
    bad = [list(c) for c in after if c[1] in ("TRIP", "FAULT")]
    svc = doc["service"]
    codec = {k: v for k, v in svc["io"].get("codec_rejects", {}).items() if v}
    loop = svc["loop"]
    return {"armed": bool(after), "trip_fault": bad, "max_abs_eta": rec["max_abs_eta"],
            "t_max_abs_eta": rec["t_max_abs_eta"], "service_overruns": loop.get("overruns"),
            "service_skipped": loop.get("skipped_periods"), "plant_late": doc["plant"]["run"].get("late"),
            "plant_skipped": doc["plant"]["run"].get("skipped"), "codec_rejects": codec,
            # the longest stalls of the service's loop (late wake-up, long period) and the periods it found
            # an input older than its timeout: what the communication timeouts must ride through
            "service_wake_max_ms": _ms(loop.get("wake_latency", {}).get("max_us")),
            "service_step_max_ms": _ms(loop.get("step", {}).get("max_us")),
            "stale_periods": svc["io"].get("input_faults", {}).get("stale"),
            "wall_s": round(doc["wall_s"], 1)}


SETPOINT_ID, BURST_ID = 0x020, 0x100   # MRD1_Setpoint; LC1_Tension, the first frame of the plant's burst


def setpoint_lead(log: Path) -> dict:
    """From a candump bus log: how long before the plant's next sensor burst each MRD1_Setpoint arrived
    (the phase of the two processes' grids, set at start-up) [ms] -- p1, p50, p99 -- and the plant periods
    (between two bursts) that received no setpoint or more than one."""
    import numpy as np

    sp, burst = [], []
    with open(log) as f:
        for line in f:
            parts = line.split()
            if len(parts) < 3:
                continue
            fid = int(parts[2].split("#")[0], 16)
            if fid == SETPOINT_ID:
                sp.append(float(parts[0][1:-1]))
            elif fid == BURST_ID:
                burst.append(float(parts[0][1:-1]))
    sp, burst = np.array(sp), np.array(burst)
    if sp.size == 0 or burst.size < 2:
        return {"setpoints": int(sp.size), "bursts": int(burst.size)}
    i = np.searchsorted(burst, sp)
    ok = (i > 0) & (i < burst.size)
    lead = (burst[i[ok]] - sp[ok]) * 1e3
    per = np.bincount(i[ok], minlength=burst.size)[1:]
    p1, p50, p99 = (round(float(x), 3) for x in np.percentile(lead, [1, 50, 99]))
    return {"p1": p1, "p50": p50, "p99": p99, "periods_without": int(np.sum(per == 0)),
            "periods_with_more": int(np.sum(per > 1)), "periods": int(per.size)}


def _ms(us):
    return None if us is None else round(us / 1000.0, 2)


#: exit status of `hoistctl run` whose verdict is FAIL (a violation or a latched TRIP/FAULT): judged, not a failed run
SERVICE_VERDICT_FAIL = 3


def run_cycle(cfg: Path, timeout_s: float, can_log: Path | None = None) -> dict:
    """`python -m controller.hil` in a new network namespace (the command of tests/hil_helpers.py run_hil),
    its JSON; a service that ended with the verdict FAIL still gives its document. can_log: the bus log."""
    cmd = [sys.executable, "-m", "controller.hil", "--config", str(cfg), "--time-scale", "1.0", "--timeout",
           str(timeout_s), "--ack-every", "0.1", "--netns"]
    if can_log is not None:
        cmd += ["--can-log", str(can_log)]
    if hh.plant_rt_priority():
        cmd += ["--plant-rt-priority", str(hh.plant_rt_priority())]
    r = subprocess.run(cmd, cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True,
                       timeout=timeout_s + 900)
    lines = [ln for ln in r.stdout.splitlines() if ln.startswith("{")]
    if not lines:
        raise RuntimeError(f"controller.hil printed no JSON (exit {r.returncode}): {r.stderr[-400:]}")
    doc = json.loads(lines[-1])
    rc = doc.get("returncodes") or {}
    if rc.get("plant") != 0 or rc.get("service") not in (0, SERVICE_VERDICT_FAIL) or doc.get("plant") is None \
            or doc.get("service") is None:
        raise RuntimeError(f"returncodes {rc}: {r.stderr[-400:]}")
    return doc


def one_run(tmp: Path, timeout_s: float, keep: Path | None = None, k: int = 0) -> dict:
    cfg = hh.hil_config(tmp, "udp_multicast", GROUP)
    bus_log = None if keep is None else keep / f"bus-{k}.log"
    try:
        doc = run_cycle(cfg, timeout_s, bus_log)
    except (RuntimeError, ValueError, subprocess.TimeoutExpired) as exc:   # the run itself failed
        return {"clean": False, "passed": False, "failure": f"run failed: {str(exc)[:400]}", "trip_fault": []}
    out = judge(doc)
    if keep is not None:
        (keep / f"run-{k}.json").write_text(json.dumps(doc))
        events = tmp / "events.jsonl"
        if events.exists():
            shutil.copyfile(events, keep / f"events-{k}.jsonl")
    out["service_rc"] = doc["returncodes"]["service"]
    try:
        with contextlib.redirect_stdout(sys.stderr):     # stdout carries the JSON object only
            hh.check_full_cycle(doc)
        out.update(passed=True, failure=None)
    except AssertionError as exc:
        out.update(passed=False, failure=str(exc).splitlines()[0][:400])
    out["clean"] = (out["passed"] and out["armed"] and not out["trip_fault"] and not out["codec_rejects"]
                    and out["max_abs_eta"] < hh.ETA_LIMIT)
    if bus_log is not None and bus_log.exists():
        out["setpoint_lead_ms"] = setpoint_lead(bus_log)
    return out


def summarise(outcomes: list[dict]) -> dict:
    reasons: dict[str, int] = {}
    trips = faults = 0
    for o in outcomes:
        for _, state, reason in o.get("trip_fault", []):
            trips += state == "TRIP"
            faults += state == "FAULT"
            key = f"{state} {reason}"
            reasons[key] = reasons.get(key, 0) + 1
    return {"runs": len(outcomes), "clean_runs": sum(o["clean"] for o in outcomes),
            "passed": sum(o["passed"] for o in outcomes), "trips": trips, "faults": faults,
            "reasons": dict(sorted(reasons.items()))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=5, help="number of full cycles (default 5)")
    p.add_argument("--timeout", type=float, default=600.0, help="bound of each plant run [s wall] (default 600)")
    p.add_argument("--json", action="store_true", help="print the JSON object only")
    p.add_argument("--keep", type=Path, default=None, metavar="DIR",
                   help="keep each run's document, event log and bus log in DIR")
    a = p.parse_args(argv)
    if not 1 <= a.runs <= 100:
        p.error(f"--runs {a.runs}: allowed 1..100")
    if a.keep is not None and not a.keep.is_dir():
        p.error(f"--keep {a.keep}: not a directory")
    why = hh.netns_available()
    if why is not None:
        print(f"bench_rt_cycles: {why}", file=sys.stderr)
        return 2
    load0 = [round(x, 2) for x in os.getloadavg()]
    outcomes = []
    for k in range(a.runs):
        with tempfile.TemporaryDirectory(prefix="bench-rt-cycles-") as tmp:
            o = one_run(Path(tmp), a.timeout, a.keep, k + 1)
        outcomes.append(o)
        if not a.json:
            print(f"run {k + 1}/{a.runs}: {'clean' if o['clean'] else 'NOT clean'}; {json.dumps(o)}", file=sys.stderr)
    res = summarise(outcomes)
    res.update({"bus": f"udp_multicast:{GROUP} in a network namespace", "rt": hh.plant_rt_priority() is not None,
                "load_avg_start": load0, "load_avg_end": [round(x, 2) for x in os.getloadavg()],
                "outcomes": outcomes})
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
