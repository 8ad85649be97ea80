"""The `hoistctl` bench sub-commands: `demo` (service + simulated plant in one process over an
in-process CAN bus) and `soak` (service + CAN plant + telemetry for N minutes). The CAN-attached plant
node, `hoistctl plant`, is in controller/bench/plant_command.py. Not RT-safe (bench harness).
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from controller.commands import (EXIT_VERDICT, add_command, add_direction_arg, config_ids, help_for, fail,
                                 load_configs_args)
from plant_sim.config import ConfigError

#: `hoistctl demo --strategy`: the service's MRD laws, or constant currents with the service watching
OPEN_LOOP = ("UC", "PASSIVE")
DEMO_STRATEGIES = ("BLF-MRD-FT", "BLF-MRD", "SMC-MRD") + OPEN_LOOP


def trips_args(plant_cfg, args):
    """(plant configuration of the first trip, list of controller/bench/duty.py Trip) from --direction,
    --payload and --duty; ConfigError naming the flag and the allowed forms or range."""
    from controller.bench.duty import parse_duty, single_trip, trip_config

    if args.duty is not None:
        if args.direction is not None or args.payload is not None:
            raise ConfigError("--duty lists each trip's direction and payload: not with --direction or --payload")
        trips = parse_duty(args.duty)
    else:
        trips = single_trip(plant_cfg, args.direction, args.payload)
    cfgs = [trip_config(plant_cfg, t) for t in trips]   # validates every payload against the configuration
    return cfgs[0], trips


def add_trip_args(sp, duty_help: str) -> None:
    """--direction, --payload and --duty of the bench commands."""
    add_direction_arg(sp)
    sp.add_argument("--payload", type=float, default=None, metavar="KG",
                    help="payload of the trip [kg], 0 .. conveyance.payload_rated_kg (default: conveyance.ms - "
                         "conveyance.mass_kg)")
    sp.add_argument("--duty", default=None, metavar="TRIPS", help=duty_help)


def _inject(text: str):
    """--inject-fault T[:REASON] -> (t [s], reason code); ValueError naming the allowed values."""
    from controller.safety.interlock import REASON_NAMES, REASON_STATE, FAULT, reason_code

    t_s, _, name = text.partition(":")
    t = float(t_s)
    if not (t >= 0.0 and t == t):
        raise ValueError(f"--inject-fault time {t_s!r}: must be >= 0 s")
    r = reason_code(name or "overrun_burst")
    if REASON_STATE[r] != FAULT:
        raise ValueError(f"--inject-fault reason {name!r}: must be a FAULT reason "
                         f"({', '.join(n for n, st in zip(REASON_NAMES, REASON_STATE) if st == FAULT)})")
    return t, int(r)


def cmd_demo(args) -> int:
    """`hoistctl demo`: service and simulated plant over an in-process CAN bus; indices and loop statistics."""
    from controller.bench.demo import run_demo
    from controller.service.verdict import verdict_line

    cfg, plant_cfg = load_configs_args(args)
    trip_cfg, trips = trips_args(plant_cfg, args)
    if not (args.rest >= 0 and args.idle >= 0):
        return fail(f"--rest = {args.rest}, --idle = {args.idle}: must be >= 0 s")
    if args.seconds is not None and not (args.seconds > 0):
        return fail(f"--seconds = {args.seconds}: must be > 0")
    if args.rt and args.fast:
        return fail("--rt: needs the real-time clock; --fast runs a simulated one")
    inject = None
    if args.inject_fault is not None:
        try:
            inject = _inject(args.inject_fault)
        except ValueError as exc:
            return fail(str(exc))
    open_loop = None
    if args.strategy == "UC":
        open_loop = (0.0, 0.0)
    elif args.strategy == "PASSIVE":
        open_loop = (cfg["service"]["passive_I1_A"], cfg["service"]["passive_I2_A"])
    elif args.strategy is not None:
        cfg = cfg.with_overrides({"service.strategy": args.strategy})
    live = None
    if not args.json and not args.quiet:
        def live(line):
            sys.stdout.write("\r" + line[:200].ljust(200))
            sys.stdout.flush()
    if args.can_log is not None:
        from io_adapters.can.buslog import check_log_path
        check_log_path(args.can_log)
    def announce(text):
        print(f"hoistctl demo: {text}", file=sys.stderr, flush=True)

    doc = run_demo(cfg, seconds=args.seconds, realtime=not args.fast, status=live, telemetry=not args.no_telemetry,
                   can_log=args.can_log, plant_cfg=trip_cfg, inject_fault=inject, open_loop=open_loop,
                   plc_stop=not args.no_plc_stop, announce=None if args.quiet else announce,
                   duty=trips if args.duty is not None else None, rest_s=args.rest, idle_s=args.idle,
                   rt_priority=cfg["service"]["rt_priority"] or None if args.rt else None)
    if "trips" in doc:
        return _print_duty(doc, cfg, plant_cfg, args)
    v = doc["verdict"]
    status = EXIT_VERDICT if v["verdict"] != "PASS" else 0
    lg = doc.get("can_log")
    if lg is not None and (lg["dropped"] or lg["write_errors"]):
        print(f"hoistctl demo: --can-log dropped {lg['dropped']} frames, {lg['write_errors']} not written "
              f"({lg['last_error']})", file=sys.stderr)
    if args.json:
        out = dict(doc["run"])
        out["loop"] = doc["loop"]
        out["direction"], out["payload_kg"] = doc["direction"], doc["payload_kg"]
        out["advisory"] = doc.get("advisory")
        out["demo"] = {k: doc[k] for k in ("cycles", "periods", "realtime", "rt_setup", "stop_reason", "interlock",
                                           "strategy", "idle_s")}
        out["demo"].update(config_ids(cfg, plant_cfg, args))
        out["demo"]["io"] = doc["io"]["input_faults"]
        out["demo"]["telemetry"] = doc.get("telemetry")
        out["demo"]["strategy"] = args.strategy or doc["strategy"]
        out["verdict"] = v["verdict"]
        out["eta_max_at_s"] = v["eta_max_at_s"]
        out["interlock"] = v["interlock"]
        out["failures"] = v["failures"]
        out["plc_stop_t"] = v["plc_stop_t"]
        out["plc_held_s"] = v["plc_held_s"]
        out["driver_lag"] = doc["driver_lag"]
        print(json.dumps(out))
        return status
    r, lp = doc["run"], doc["loop"]
    print()
    print(f"{args.strategy or doc['strategy']} over CAN ({doc['cycles']} cycles at {lp['rate_hz']:g} Hz, "
          f"{'real time' if doc['realtime'] else 'simulated clock'}): J_eta_max = {r['J_eta_max']:.4f}  "
          f"Ms = {r['Ms']:+.4f}  Tv = {r['Tv_s']:.2f} s  J_eta_tilde_rms = {r['J_eta_tilde_rms']:.4f}  "
          f"J_dT_max = {r['J_dT_max_kN']:.2f} kN  J_dT_rms = {r['J_dT_rms_kN']:.2f} kN")
    fmt = lambda v: "n/a" if v is None else f"{v:.0f}"  # noqa: E731
    print(f"loop: overruns {lp['overruns']}, step p50/p99/max {fmt(lp['step_p50_us'])}/{fmt(lp['step_p99_us'])}/"
          f"{fmt(lp['step_max_us'])} us, wake p99 {fmt(lp['wake_p99_us'])} us; interlock {doc['interlock']['state']}")
    if v["plc_held_s"]:
        print(f"PLC: departure held {v['plc_held_s']:.2f} s at rest (trip signal on at the departure)")
    if v["plc_stop_t"] is not None:
        print(f"PLC: controlled stop at t = {v['plc_stop_t']:.2f} s ({cfg['profile']['stop_decel']:g} m/s^2)")
    print(verdict_line(v))
    return status


def _print_duty(doc, cfg, plant_cfg, args) -> int:
    """The report of `hoistctl demo --duty`: per-trip lines or one JSON object. Exit status: the verdict
    status when a trip ended above eta_max or in TRIP/FAULT, else 0."""
    # a trip the advisory refused did not run: a reasoned refusal, not a failure of the cycle
    bad = [t for t in doc["trips"] if not t.get("refused") and (
           t["J_eta_max"] >= cfg["safety"]["eta_max"]
           or t.get("interlock_worst", "OK/none").split("/")[0] in ("TRIP", "FAULT"))]
    status = EXIT_VERDICT if bad or len(doc["trips"]) < len(doc["duty"]) else 0
    if args.json:
        out = {k: doc[k] for k in ("duty", "trips", "direction", "payload_kg", "loop", "cycles", "periods", "realtime",
                                   "rt_setup", "stop_reason", "interlock", "strategy", "rest_s", "idle_s")}
        out["run"] = doc["run"]
        out.update(config_ids(cfg, plant_cfg, args))
        out["demo"] = {"io": doc["io"]["input_faults"], "telemetry": doc.get("telemetry")}
        print(json.dumps(out))
        return status
    print()
    for t in doc["trips"]:
        if t.get("refused"):
            held = t.get("held_s")
            print(f"trip {t['trip']} {t['direction']:4s} payload {t['payload_kg']:7.0f} kg: refused by the advisory "
                  f"(held {'?' if held is None else f'{held:.1f}'} s at the station, not run)")
            continue
        lim = t.get("limits") or {}
        adv = t.get("advisory") or {}
        if adv.get("decision") == "reduced":
            print(f"trip {t['trip']}: the advisory reduced a_h to {t['a_h']:g} m/s^2")
        print(f"trip {t['trip']} {t['direction']:4s} payload {t['payload_kg']:7.0f} kg: J_eta_max = {t['J_eta_max']:.4f}"
              f"  Ms = {t['Ms']:+.4f}  Tv = {t['Tv_s']:.2f} s  interlock worst {t.get('interlock_worst')}  limits "
              f"gate/slack/tight {lim.get('min_total_load_kN', float('nan')):.1f}/{lim.get('slack_rope_kN', float('nan')):.1f}/"
              f"{lim.get('tight_rope_kN', float('nan')):.1f} kN")
    refused = sum(1 for t in doc["trips"] if t.get("refused"))
    print(f"{len(doc['trips']) - refused} of {len(doc['duty'])} trips finished, {refused} refused; "
          f"interlock {doc['interlock']['state']}")
    return status


def cmd_soak(args) -> int:
    """`hoistctl soak`: the long run with RSS, overrun, trip and telemetry figures (text or JSON)."""
    from controller.bench.soak import run_soak

    if not args.minutes > 0:
        return fail(f"--minutes = {args.minutes}: must be > 0")
    if not args.sample > 0:
        return fail(f"--sample = {args.sample}: must be > 0 s")
    cfg, plant_cfg = load_configs_args(args)
    trip_cfg, trips = trips_args(plant_cfg, args)

    def progress(smp):
        if not args.json:
            print(f"t {smp['t_s']:8.1f} s  RSS {smp['rss_kb'] / 1024:7.1f} MiB  cycles {smp['cycles']:9d}  "
                  f"overruns {smp['overruns']:6d}  trips {smp['trips']:4d}  {smp['interlock']}", flush=True)

    if not (args.rest >= 0 and args.idle >= 0):
        return fail(f"--rest = {args.rest}, --idle = {args.idle}: must be >= 0 s")
    doc = run_soak(cfg, args.minutes, rest_s=args.rest, idle_s=args.idle, sample_s=args.sample, telemetry=not args.no_telemetry,
                   progress=progress, warn=lambda m: print(f"hoistctl soak: {m}", file=sys.stderr),
                   plant_cfg=trip_cfg, duty=trips)
    doc.update(config_ids(cfg, plant_cfg, args))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    status = EXIT_VERDICT if doc["verdict"] != "PASS" else 0
    if args.json:
        print(json.dumps(doc))
        return status
    r, lp, tel = doc["rss_kb"], doc["loop"], doc["telemetry"] or {}
    worst = max((t["J_eta_max"] for t in doc["trips"]), default=float("nan"))
    print(f"soak {doc['minutes']:g} min: {doc['cycles']} cycles, {doc['trips_started']} trips started, "
          f"{doc.get('trips_reported', len(doc['trips']))} finished (worst J_eta_max {worst:.4f})")
    sl = r.get("slope_after_warmup") or {}
    slope = "n/a (too few samples)" if sl.get("kb_per_min") is None else \
        f"{sl['kb_per_min']:+.2f} kB/min over the last {sl['window_s'] / 60:.1f} min"
    sh = r.get("slope_after_warmup_less_harness") or {}
    less = "n/a" if sh.get("kb_per_min") is None else f"{sh['kb_per_min']:+.2f} kB/min"
    print(f"  RSS start/after warm-up/end/max {r['start'] / 1024:.1f}/{r['after_warmup'] / 1024:.1f}/"
          f"{r['end'] / 1024:.1f}/{r['max'] / 1024:.1f} MiB (growth {r['growth_after_warmup']} kB; slope {slope}; "
          f"less the harness's own trip records ({r.get('harness_kb_end')} kB, bounded): {less})")
    print(f"  loop: overruns {lp['overruns']}, skipped periods {lp['skipped_periods']}, faults {lp['faults']}, "
          f"step p50/p99/max {lp['step_p50_us']:.0f}/{lp['step_p99_us']:.0f}/{lp['step_max_us']:.0f} us")
    print(f"  interlock {doc['interlock']['state']}, transitions {doc['interlock']['transitions']}; telemetry "
          f"published {tel.get('published')}, dropped {tel.get('dropped_slot')}")
    from controller.service.verdict import verdict_line
    vd = doc["verdict_detail"]
    trip = f" (trip {vd['eta_max_trip']})" if vd["eta_max_trip"] is not None else ""
    print(f"  {verdict_line(vd)}{trip}")
    return status


def add_demo(sub) -> None:
    """Register `hoistctl demo`."""
    d = add_command(sub, "demo", cmd_demo,
                    "service + simulated plant in one process over an in-process CAN bus", disturbance="config",
                    plant_config=True,
                    **help_for("demo"))
    d.add_argument("--seconds", type=float, default=None, help="simulated seconds (default: one full cycle)")
    d.add_argument("--fast", action="store_true", help="simulated clock: as fast as the machine runs (no sleeping)")
    d.add_argument("--json", action="store_true", help="one JSON object: indices (results schema) + loop statistics")
    d.add_argument("--quiet", action="store_true", help="no live status line")
    d.add_argument("--no-telemetry", action="store_true", help="do not publish over Zenoh (default: publish per [telemetry])")
    d.add_argument("--strategy", default=None, choices=DEMO_STRATEGIES,
                   help="the service's law (default service.strategy), or UC (0 A) / PASSIVE (the best passive "
                        "setting) commanded constant while the service watches")
    d.add_argument("--inject-fault", metavar="T[:REASON]", default=None,
                   help="latch FAULT with REASON (default overrun_burst) at trip time T [s]; its latch is expected")
    d.add_argument("--rt", action="store_true",
                   help="real-time loop as `hoistctl run` deploys it: SCHED_FIFO at [service] rt_priority, memory "
                        "locked (needs CAP_SYS_NICE or RLIMIT_RTPRIO; a refused step is reported, the demo runs on)")
    d.add_argument("--no-plc-stop", action="store_true",
                   help="the simulated PLC carries on with the profile on a trip signal (default: controlled stop)")
    d.add_argument("--can-log", metavar="FILE", default=None,
                   help="log every bus frame to FILE, format from the extension (.log, .asc, .blf; docs/replay.md)")
    add_trip_args(d, "duty cycle: the trips one after the other, e.g. up:25000,down:0 (direction[:payload kg]); "
                     "--idle at rest before and --rest after each; per-trip results")
    d.add_argument("--rest", type=float, default=2.0, help="--duty: rest after each trip [s] (default 2)")
    d.add_argument("--idle", type=float, default=2.0,
                   help="rest before the trip (each trip of --duty) [s], where the service measures the load (default 2)")


def add_soak(sub) -> None:
    """Register `hoistctl soak`."""
    sk = add_command(sub, "soak", cmd_soak,
                     "service + CAN plant + telemetry for N minutes: RSS, overruns, faults, drops",
                     disturbance="config", plant_config=True, **help_for("soak"))
    sk.add_argument("--minutes", type=float, required=True, help="wall-clock duration [min]")
    sk.add_argument("--rest", type=float, default=5.0, help="rest at the top after a trip [s] (default 5)")
    sk.add_argument("--idle", type=float, default=5.0, help="rest at the loading station before a trip [s] (default 5)")
    sk.add_argument("--sample", type=float, default=10.0, help="sampling period of RSS and counters [s] (default 10)")
    sk.add_argument("--no-telemetry", action="store_true", help="do not publish over Zenoh")
    sk.add_argument("--out", default=None, help="also write the JSON report to this file")
    sk.add_argument("--json", action="store_true", help="print the report as one JSON object")
    add_trip_args(sk, "duty cycle repeated for the whole soak, e.g. up:25000,down:0 (direction[:payload kg])")
