#!/usr/bin/env python3
"""Pass rate of the real-time full hoisting cycle over python-can udp_multicast in a network namespace:
`hoistctl run` and `hoistctl plant` as two processes in real time (x1), both SCHED_FIFO as deployed when
run as root, the operator acknowledging every 0.1 s, run N times back to back.

Each run is judged by the same checks as the lock-step CI test (tests/hil_helpers.py, check_full_cycle):
|eta| < 0.1 on the plant's true record, armed and never tripped, no FAULT other than rare timing faults,
no frame rejected. In real time the outcome depends on how loaded the machine is, which is why this is a
benchmark and not a CI test (CI runs the same cycle in lock-step: tests/test_netns_cycle.py).

    python benchmarks/bench_netns_cycle.py [--runs N] [--json]

Prints one JSON object: {"runs", "passed", "pass_rate", "bus", "rt", "outcomes": [{"passed", "failure",
"final_state", "final_reason", "first_trip_or_fault", "max_abs_eta", "t_max_abs_eta", "service_overruns",
"plant_late", "plant_skipped", "wall_s"}, ...]}; first_trip_or_fault is [t, state, reason] in plant time
after the service armed, or null. Without --json a line per run goes to stderr as well. About 2 min per
run. Not RT-safe (tooling).
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from tests import hil_helpers as hh  # noqa: E402  (the repository root is on the path from here on)

GROUP = "239.74.163.2"


def outcome(doc: dict) -> dict:
    """What one run ended in, from the plant's record (the PLC side) and the service's counters."""
    rec = doc["plant"]["record"]
    changes = rec["interlock"]
    after = hh.after_arming(changes)
    first = next((c for c in after if c[1] in ("TRIP", "FAULT")), None)
    final = changes[-1] if changes else [None, None, None]
    return {"final_state": final[1], "final_reason": final[2],
            "first_trip_or_fault": list(first) if first is not None else None,
            "max_abs_eta": rec["max_abs_eta"], "t_max_abs_eta": rec["t_max_abs_eta"],
            "service_overruns": doc["service"]["loop"]["overruns"],
            "plant_late": doc["plant"]["run"].get("late"), "plant_skipped": doc["plant"]["run"].get("skipped"),
            "wall_s": round(doc["wall_s"], 1)}


def one_run(tmp: Path, timeout_s: float) -> dict:
    cfg = hh.hil_config(tmp, "udp_multicast", GROUP)
    try:
        doc = hh.run_hil(cfg, netns=True, ack_every=0.1, timeout=timeout_s)
    except AssertionError as exc:            # the run itself failed (no JSON, a process exited non-zero)
        return {"passed": False, "failure": f"run failed: {str(exc)[:400]}"}
    out = outcome(doc)
    try:
        with contextlib.redirect_stdout(sys.stderr):     # stdout carries the JSON object only
            hh.check_full_cycle(doc)
        out = {"passed": True, "failure": None, **out}
    except AssertionError as exc:
        out = {"passed": False, "failure": str(exc).splitlines()[0][:400], **out}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--runs", type=int, default=5, help="number of full cycles (default 5)")
    p.add_argument("--timeout", type=float, default=600.0, help="bound of each plant run [s wall] (default 600)")
    p.add_argument("--json", action="store_true", help="print the JSON object only")
    a = p.parse_args(argv)
    if not 1 <= a.runs <= 100:
        p.error(f"--runs {a.runs}: allowed 1..100")
    why = hh.netns_available()
    if why is not None:
        print(f"bench_netns_cycle: {why}", file=sys.stderr)
        return 2
    outcomes = []
    for k in range(a.runs):
        with tempfile.TemporaryDirectory(prefix="bench-netns-") as tmp:
            o = one_run(Path(tmp), a.timeout)
        outcomes.append(o)
        if not a.json:
            print(f"run {k + 1}/{a.runs}: {'pass' if o['passed'] else 'FAIL'}; {json.dumps(o)}", file=sys.stderr)
    passed = sum(o["passed"] for o in outcomes)
    print(json.dumps({"runs": a.runs, "passed": passed, "pass_rate": passed / a.runs,
                      "bus": f"udp_multicast:{GROUP} in a network namespace", "rt": hh.plant_rt_priority() is not None,
                      "outcomes": outcomes}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
