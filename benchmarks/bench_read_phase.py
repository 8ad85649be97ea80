#!/usr/bin/env python3
"""The service's read phase alone (``HoistService.read``: the drain, the fill, the input-status policy), this
tree against a baseline revision in alternating rounds.

Each pass is benchmarks/bench_period.py's set-up: the demo composition over ``--iface`` (python-can
``virtual`` or the zero-copy ``inproc``), the plant stepping in another thread, the service's four phases
run every period, the collector frozen and off as the deployed service has it; only ``read`` is timed
(``perf_counter_ns`` and the thread's CPU time). ``--baseline REV`` runs the same pass on the tree of REV
(``git archive`` into $TMPDIR/bench-read-phase-REV, kept with its numba cache; a subprocess); ``--rounds N``
alternates which tree goes first, so that a load that moves during the runs hits both alike.

    python benchmarks/bench_read_phase.py [--iface virtual|inproc] [--periods 3000] [--warmup 500]
        [--baseline REV [--rounds 3]]

Prints one JSON object: {"iface", "load_avg", "read_p50_us", "read_p99_us", "read_cpu_p50_us"} for one
pass; with --baseline {"iface", "rounds": {"new": [...], "baseline": [...]}, "new_median", "baseline_median"}
(medians over the rounds of each figure). Not RT-safe (tooling).
"""
from __future__ import annotations

import argparse
import gc
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
KEYS = ("read_p50_us", "read_p99_us", "read_cpu_p50_us")


def one_pass(iface: str, periods: int, warmup: int) -> dict:
    sys.path.insert(0, str(ROOT))
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_period import PlantThread
    from controller.bench.demo import build_demo
    from controller.config import load_config
    cfg = load_config()
    demo = build_demo(cfg, realtime=False, telemetry=False, nrec=1, interface=iface)
    service, comp = demo.service, demo.comp
    period_ns = int(round(1e9 / cfg["service"]["control_rate_hz"]))
    demo.loop.configure()
    demo.loop.activate()
    plant = PlantThread(demo.node)
    wall = np.zeros(periods, dtype=np.int64)
    cpu = np.zeros(periods, dtype=np.int64)
    clock, cpu_clock = time.perf_counter_ns, time.thread_time_ns
    was = gc.isenabled()
    gc.collect()
    gc.freeze()
    gc.disable()
    try:
        for k in range(warmup + periods):
            plant.step()
            comp.k = k
            c0 = cpu_clock()
            t0 = clock()
            service.read()
            t1 = clock()
            c1 = cpu_clock()
            service.update(k * period_ns, 1)
            service.enforce_limits()
            service.write()
            j = k - warmup
            if j >= 0:
                wall[j], cpu[j] = t1 - t0, c1 - c0
    finally:
        gc.unfreeze()
        if was:
            gc.enable()
        plant.close()
        demo.close()
    return {"iface": iface, "load_avg": [round(x, 2) for x in os.getloadavg()],
            "read_p50_us": round(float(np.median(wall)) / 1e3, 2),
            "read_p99_us": round(float(np.percentile(wall, 99)) / 1e3, 2),
            "read_cpu_p50_us": round(float(np.median(cpu)) / 1e3, 2)}


def run_tree(tree: Path, argv: list[str], env: dict | None = None) -> dict:
    script = tree / "benchmarks" / "bench_read_phase.py"
    r = subprocess.run([sys.executable, str(script), *argv], cwd=str(tree), env=env, capture_output=True, text=True,
                       timeout=1800)
    if r.returncode != 0:
        return {"error": r.stderr.strip().splitlines()[-1:] or ["failed"]}
    return json.loads(r.stdout)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--iface", choices=("virtual", "inproc"), default="virtual", help="the bus (default virtual)")
    p.add_argument("--periods", type=int, default=3000, help="timed periods per pass (default 3000)")
    p.add_argument("--warmup", type=int, default=500, help="periods run first and not timed (default 500)")
    p.add_argument("--baseline", metavar="REV", help="also time the tree of git revision REV, alternating")
    p.add_argument("--rounds", type=int, default=3, help="passes of each tree with --baseline (default 3)")
    a = p.parse_args(argv)
    if a.periods < 1 or a.warmup < 0 or a.rounds < 1:
        p.error(f"--periods {a.periods} / --warmup {a.warmup} / --rounds {a.rounds}: periods and rounds must be "
                f"positive, warmup >= 0")
    passes = ["--iface", a.iface, "--periods", str(a.periods), "--warmup", str(a.warmup)]
    if not a.baseline:
        print(json.dumps(one_pass(a.iface, a.periods, a.warmup)))
        return 0
    rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", a.baseline], check=True, capture_output=True,
                         text=True).stdout.strip()
    # the baseline tree kept between invocations (a git archive's files carry the commit's time, so numba's
    # cache of it stays valid and only the first invocation compiles its kernels)
    base = Path(tempfile.gettempdir()) / f"bench-read-phase-{rev}"
    if not (base / "benchmarks").is_dir():
        base.mkdir(parents=True, exist_ok=True)
        archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev], check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
    (base / "benchmarks" / "bench_read_phase.py").write_text(Path(__file__).read_text())
    env = dict(os.environ, NUMBA_CACHE_DIR=str(base / ".numba-cache"), PYTHONPATH=str(base))
    docs = {"new": [], "baseline": []}
    for r in range(a.rounds):
        for side in (("baseline", "new") if r % 2 else ("new", "baseline")):
            docs[side].append(run_tree(base, passes, env) if side == "baseline" else run_tree(ROOT, passes))
    out = {"iface": a.iface, "baseline_rev": rev, "rounds": docs}
    for side in docs:
        out[f"{side}_median"] = {k: round(float(np.median([d[k] for d in docs[side] if k in d])), 2)
                                 if any(k in d for d in docs[side]) else None for k in KEYS}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
