"""hoistctl: command line of the hoist tension-balancing project.

Sub-commands (this stage): simulate, opd-search, calibrate, validate-model. Every error in a
configuration file or an argument is reported on stderr with the field and the allowed range, and the
command exits with status 2 before any simulation starts.
"""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXIT_USAGE = 2


def _fail(msg: str) -> int:
    print(f"hoistctl: error: {msg}", file=sys.stderr)
    return EXIT_USAGE


def _load(args):
    from plant_sim.sim.cases import case_config
    from controller.config import load_config

    cfg = load_config(args.config)
    overrides = {}
    if getattr(args, "dt", None) is not None:
        overrides["model.dt"] = args.dt
    if getattr(args, "modes", None) is not None:
        overrides["model.N"] = args.modes
    if overrides:
        cfg = cfg.with_overrides(overrides)
    if getattr(args, "disturbance", None) is not None:
        from plant_sim.sim.disturbance_sets import with_disturbance_set

        cfg = with_disturbance_set(cfg, args.disturbance)
    if getattr(args, "case", None) is not None:
        cfg = case_config(cfg, args.case)
    return cfg


def cmd_simulate(args) -> int:
    from controller.study.reproduce import build_strategy
    from controller.study.mrd_strategies import run
    from plant_sim.sim.engine import Plant
    from plant_sim.sim.output import plot_run, run_entry, write_results, write_timeseries_csv

    cfg = _load(args)
    strategy = build_strategy(args.strategy, cfg)
    if args.control_rate is not None:
        if not hasattr(strategy, "control_rate_hz"):
            return _fail(f"--control-rate applies to the MRD strategies, not {args.strategy}")
        strategy.control_rate_hz = args.control_rate
    plant = Plant.from_config(cfg)
    result = run(plant, strategy)
    key = f"{args.case}/{strategy.name}"
    extra = {"dt_s": result.dt, "modes": plant.N}
    if "actuator" in result.indices:
        extra.update(formulation=strategy.formulation, gain_set=strategy.gain_set, actuator=result.indices["actuator"])
    entry = run_entry(result.indices, **extra)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_results(out / "results.json", cfg.hash, {key: entry})
        every = max(1, int(round(args.csv_period / result.dt / result.record_every)))
        write_timeseries_csv(out / f"timeseries_{args.case}_{strategy.name}.csv", result.data, every=every)
        plot_run(out / f"plots_{args.case}_{strategy.name}", result.data, plant.eta_max, key, plant.profile)
    if args.json:
        print(json.dumps(entry))
    else:
        ind = result.indices
        print(f"{key}: J_eta_max = {ind['J_eta_max']:.4f}  Ms = {ind['Ms']:+.4f}  Tv = {ind['Tv_s']:.2f} s  "
              f"J_eta_tilde_rms = {ind['J_eta_tilde_rms']:.4f}  J_dT_max = {ind['J_dT_max_kN']:.2f} kN  "
              f"J_dT_rms = {ind['J_dT_rms_kN']:.2f} kN  ({result.wall_s:.2f} s wall, N = {plant.N}, dt = {result.dt:g} s)")
        for stage, v in ind["stages"].items():
            print(f"  {stage:13s} J_dT_max = {v['J_dT_max_kN']:7.3f} kN  J_dT_rms = {v['J_dT_rms_kN']:7.3f} kN")
        if args.out:
            print(f"wrote {Path(args.out) / 'results.json'}, time series CSV and plots")
    return 0


def cmd_opd_search(args) -> int:
    from rich.progress import Progress

    from plant_sim.sim.opd import opd_search, write_opd

    cfg = _load(args)
    with Progress(transient=True) as bar:
        task = bar.add_task("OPD search", total=None)
        result = opd_search(cfg, jobs=args.jobs, progress=lambda cp: bar.advance(task))
    out = Path(args.out)
    j, png = write_opd(result, out)
    print(f"cp_opt = {result['cp_opt']:.0f} N*s/m (J_OPD = {result['J_opd_opt']:.4f}, J_eta_max = "
          f"{result['J_eta_max_opt']:.4f}, J_dT_rms = {result['J_dT_rms_kN_opt']:.3f} kN) from "
          f"{result['n_simulations']} simulations; paper: 1.0e4 N*s/m")
    print(f"wrote {j} and {png}")
    return 0


def cmd_calibrate(args) -> int:
    from rich.console import Console
    from rich.progress import Progress
    from rich.table import Table

    from plant_sim.sim.calibration import CASES, build_bases, calibrate_report

    cfg = _load(args)
    with Progress(transient=True) as bar:
        task = bar.add_task("basis simulations", total=len(CASES))
        bases = build_bases(cfg, record_every=args.record_every, progress=lambda c: bar.advance(task), jobs=args.jobs)
    report = calibrate_report(cfg, bases, verify=not args.no_verify, objective=args.objective)
    if args.json:
        print(json.dumps(report))
    else:
        con = Console()
        t = Table(title="Uncontrolled calibration figures (spec §9.1): paper vs model")
        for col in ("figure", "paper", "model", "rel. error", "fitted"):
            t.add_column(col, justify="right" if col != "figure" else "left")
        for row in report["figures"]:
            t.add_row(row["figure"], f"{row['paper']:.4g}", f"{row['model']:.4g}", f"{row['rel_err'] * 100:+.1f}%",
                      "yes" if row["fitted"] else "no (prediction)")
        con.print(t)
        th = report["fitted"]
        con.print(f"fitted: delta_L = {th['delta_L']:.6g} (-), kappa = {th['kappa']:.6g} (-); fixed: "
                  f"A_w = {report['fixed']['A_w']:g} m, lambda_w = {report['fixed']['lambda_w']:g} m, "
                  f"omega_g = {report['fixed']['omega_g']:g} rad/s, tau_g = {report['fixed']['tau_g']:g} s")
        con.print(f"objective: {report['objective']}; RMS log-residual {report['rms_log_residual']:.3f}; superposition check vs direct simulation: "
                  f"{report.get('superposition_rel_err', float('nan')):.2e}")
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        (out / "calibration.json").write_text(json.dumps(report, indent=2) + "\n")
    return 0


def cmd_reproduce(args) -> int:
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from controller.study.reproduce import reproduce

    cfg = _load(args)
    with Progress(TextColumn("{task.description}"), BarColumn(), TextColumn("{task.completed} done"),
                  TimeElapsedColumn(), transient=True) as bar:
        t_opd = bar.add_task("OPD search", total=None)
        t_run = bar.add_task("simulations", total=None)
        doc = reproduce(cfg, Path(args.out), quick=args.quick, jobs=args.jobs,
                        progress=lambda kind: bar.advance(t_opd if kind == "opd" else t_run),
                        disturbance_set=args.disturbance)
    print(f"wrote {Path(args.out) / 'results.json'}, {Path(args.out) / 'report.md'} and figures "
          f"({doc['meta']['wall_s']:.0f} s)")
    for key in sorted(k for k in doc["runs"] if k.startswith("nominal/")):
        r = doc["runs"][key]
        act = r.get("actuator")
        rp = f"  Rp = {act['Rp_pct']:.1f}%" if act else ""
        print(f"  {key:22s} J_eta_max = {r['J_eta_max']:.4f}  Ms = {r['Ms']:+.4f}  Tv = {r['Tv_s']:.2f} s{rp}")
    return 0


def cmd_check_config(args) -> int:
    from controller.config import SCHEMA, load_config

    cfg = load_config(args.file)
    if args.json:
        print(json.dumps({"path": cfg.path, "hash": cfg.hash, "config": cfg.as_dict()}))
        return 0
    print(f"# {cfg.path}: valid; hash {cfg.hash}")
    for section, fields in SCHEMA.items():
        print(f"[{section}]")
        for key, f in fields.items():
            v = cfg[section][key]
            print(f"  {key:20s} = {v!r:>16} {f.unit:10s} # {cfg.source(section + '.' + key)}")
    return 0


def cmd_study(args) -> int:
    from controller.study.studies import output_feedback_study

    cfg = _load(args)
    doc = output_feedback_study(cfg, Path(args.out), cases=None if args.all_cases else ("nominal",), jobs=args.jobs,
                                disturbance_set=args.disturbance)
    if args.json:
        print(json.dumps(doc))
    else:
        for key, r in doc["runs"].items():
            est = r.get("estimation")
            e = f"  xm_dot err {est['xm_dot_rms_m_s'] * 1e3:.1f} mm/s  NIS {est['nis_mean']:.2f}" if est else ""
            print(f"{key:40s} J_eta_max = {r['J_eta_max']:.4f}  Ms = {r['Ms']:+.4f}  Tv = {r['Tv_s']:.2f} s{e}")
        print(f"wrote {Path(args.out) / 'output_feedback.json'}")
    return 0


def cmd_demo(args) -> int:
    import sys as _sys

    from controller.bench.demo import run_demo

    cfg = _load(args)
    if args.seconds is not None and not (args.seconds > 0):
        return _fail(f"--seconds = {args.seconds}: must be > 0")
    live = None
    if not args.json and not args.quiet:
        def live(line):
            _sys.stdout.write("\r" + line[:200].ljust(200))
            _sys.stdout.flush()
    doc = run_demo(cfg, seconds=args.seconds, realtime=not args.fast, status=live, telemetry=not args.no_telemetry)
    if args.json:
        out = dict(doc["run"])
        out["loop"] = doc["loop"]
        out["demo"] = {k: doc[k] for k in ("cycles", "realtime", "stop_reason", "interlock", "strategy", "config_hash")}
        out["demo"]["io"] = doc["io"]["input_faults"]
        out["demo"]["telemetry"] = doc.get("telemetry")
        print(json.dumps(out))
        return 0
    r, lp = doc["run"], doc["loop"]
    print()
    print(f"{doc['strategy']} over CAN ({doc['cycles']} cycles at {lp['rate_hz']:g} Hz, "
          f"{'real time' if doc['realtime'] else 'simulated clock'}): J_eta_max = {r['J_eta_max']:.4f}  "
          f"Ms = {r['Ms']:+.4f}  Tv = {r['Tv_s']:.2f} s  J_eta_tilde_rms = {r['J_eta_tilde_rms']:.4f}  "
          f"J_dT_max = {r['J_dT_max_kN']:.2f} kN  J_dT_rms = {r['J_dT_rms_kN']:.2f} kN")
    fmt = lambda v: "n/a" if v is None else f"{v:.0f}"  # noqa: E731
    print(f"loop: overruns {lp['overruns']}, step p50/p99/max {fmt(lp['step_p50_us'])}/{fmt(lp['step_p99_us'])}/"
          f"{fmt(lp['step_max_us'])} us, wake p99 {fmt(lp['wake_p99_us'])} us; interlock {doc['interlock']['state']}")
    return 0


def cmd_bus_load(args) -> int:
    from io_adapters.can import budget, format_table
    from controller.config import load_config

    cfg = load_config(args.config)
    b = budget(None, cfg["service"]["control_rate_hz"], bitrate=cfg["can"]["bitrate"])
    if args.json:
        print(json.dumps(b))
    else:
        print(format_table(b))
    return 0 if b["within_limit"] else 1


def cmd_monitor(args) -> int:
    from controller.ops.monitor import run_monitor

    for flag in ("seconds", "interval", "timeout"):
        v = getattr(args, flag)
        if v is not None and not v > 0:
            return _fail(f"--{flag} = {v}: must be > 0")
    return run_monitor(args)


def cmd_record(args) -> int:
    from controller.ops.recorder import run_record

    return run_record(args)


def cmd_plot(args) -> int:
    from controller.ops.plot_recording import plot_recording

    print(json.dumps(plot_recording(args.file, args.out)))
    return 0


def cmd_run(args) -> int:
    from controller.service.runner import run_service

    cfg = _load(args)
    try:
        if args.lockstep and args.time_scale != 1.0:
            return _fail(f"--lockstep with --time-scale {args.time_scale:g}: choose one (lock-step has no time scale)")
        return run_service(cfg, time_scale=args.time_scale, auto_reset=args.hil_auto_reset,
                           stats_json=args.stats_json, lockstep=args.lockstep)
    except ValueError as exc:
        return _fail(str(exc))


def _apply_faults(node, args) -> list[str]:
    """Configure the plant node's fault injector from the CLI flags; returns a description."""
    inj = node.injector
    done = []
    frames = set(node.codec.frames)

    def frame_ok(f, flag):
        if f not in frames:
            raise ValueError(f"{flag} {f!r}: unknown frame (known: {', '.join(sorted(frames))})")
        return f

    for f in args.drop or []:
        inj.drop(frame_ok(f, "--drop"))
        done.append(f"drop {f}")
    for spec in args.freeze or []:
        if "=" not in spec or "." not in spec.split("=", 1)[0]:
            raise ValueError(f"--freeze {spec!r}: expected FRAME.SIGNAL=VALUE")
        key, val = spec.split("=", 1)
        f, sig = key.split(".", 1)
        inj.freeze(frame_ok(f, "--freeze"), sig, float(val))
        done.append(f"freeze {key}={val}")
    for f in args.corrupt_crc or []:
        inj.corrupt_crc(frame_ok(f, "--corrupt-crc"), count=None)
        done.append(f"corrupt CRC {f}")
    for f in args.repeat_counter or []:
        inj.repeat_counter(frame_ok(f, "--repeat-counter"), count=None)
        done.append(f"repeat counter {f}")
    for spec in args.delay or []:
        if "=" not in spec:
            raise ValueError(f"--delay {spec!r}: expected FRAME=SECONDS[:JITTER]")
        f, val = spec.split("=", 1)
        sec, _, jit = val.partition(":")
        inj.delay(frame_ok(f, "--delay"), float(sec), float(jit or 0.0))
        done.append(f"delay {f} {sec} s (jitter {jit or 0} s)")
    for _ in range(args.error_frames or 0):
        inj.error_frame()
        done.append("error frame")
    for dev in args.stop_device or []:
        frames_stopped = inj.stop_device(dev, node.codec)
        done.append(f"stop {dev} ({', '.join(frames_stopped)})")
    return done


def _plant_hil(node, args) -> dict:
    """Time scale, fault schedule and the plant's record for `hoistctl plant` (plant_sim/hil/schedule.py)."""
    import time as _time

    from controller.runtime.timescale import check_time_scale, scaled_plant_clock
    from plant_sim.hil.schedule import FaultSchedule, PlantRecord

    k = check_time_scale(args.time_scale)
    clock, sleep = scaled_plant_clock(k) if k != 1.0 else (_time.monotonic, _time.sleep)
    sched = FaultSchedule.load(args.schedule, node.codec) if args.schedule else None
    rec = PlantRecord(node)
    inj = node.injector

    def on_period(n):
        if sched is not None:
            sched.tick(n.t, inj)
        rec(n)

    node.advance(node.t)  # compile/load the plant kernel before the first period (no catch-up at start)
    if args.rt_priority:
        # a HIL plant must keep its period like the service: SCHED_FIFO, mlockall, gc frozen after set-up
        # (a stall of >= 3 periods makes the simulated drivers report a setpoint timeout)
        from controller.runtime import RealtimeSetup
        for step, ok, detail in RealtimeSetup(priority=args.rt_priority, lock_memory=True).apply():
            print(f"hoistctl plant: rt {step}: {'ok' if ok else 'not applied'} ({detail})", file=sys.stderr)
    banner = (f"; TIME-SCALED x{k:g} (1 s of plant time = {k:g} s wall; not a real-time run)" if k != 1.0 else "")
    if sched is not None:
        banner += f"; schedule {args.schedule} ({len(sched.entries)} entries)"
    return {"clock": clock, "sleep": sleep, "on_period": on_period, "record": rec, "schedule": sched,
            "banner": banner}


def cmd_plant(args) -> int:
    from io_adapters.can import FrameCodec, open_bus
    from plant_sim.hil.can_node import CanPlantNode

    cfg = _load(args)
    if not (args.seconds is None or args.seconds > 0):
        return _fail(f"--seconds = {args.seconds}: must be > 0")
    c = cfg["can"]
    node = CanPlantNode(open_bus(c["interface"], args.channel or c["channel"], c["bitrate"]), cfg,
                        codec=FrameCodec(control_rate_hz=cfg["service"]["control_rate_hz"]))
    try:
        faults = _apply_faults(node, args)
    except ValueError as exc:
        node.bus.shutdown()
        return _fail(str(exc))
    duration = node.plant.profile.tf if args.seconds is None else args.seconds
    try:
        hil = _plant_hil(node, args)
    except ValueError as exc:
        node.bus.shutdown()
        return _fail(str(exc))
    print(f"plant on {c['interface']}:{args.channel or c['channel']} for {duration:g} s; faults: "
          f"{'; '.join(faults) or 'none'}{hil['banner']}", file=sys.stderr)
    chan = None
    try:
        if args.lockstep:
            if args.time_scale != 1.0:
                return _fail(f"--lockstep with --time-scale {args.time_scale:g}: choose one")
            from io_adapters.can.lockstep import ACK_ID, TICK_ID, LockstepChannel
            from plant_sim.hil.schedule import run_lockstep

            chan = LockstepChannel(c["interface"], args.channel or c["channel"], send_id=TICK_ID, wait_id=ACK_ID)
            print("plant: LOCK-STEP with hoistctl run --lockstep (not a real-time run)", file=sys.stderr)
            r = run_lockstep(node, duration, chan, on_period=hil["on_period"])
        else:
            r = node.run_realtime(duration, clock=hil["clock"], sleep=hil["sleep"], on_period=hil["on_period"])
    finally:
        if chan is not None:
            chan.close()
        node.bus.shutdown()
    out = {"run": r, "stats": {k: v for k, v in node.stats().items() if k in ("t", "periods", "applied_A",
                                                                             "setpoint_fresh")}, "faults": faults,
           "time_scale": args.time_scale, "record": hil["record"].summary(),
           "schedule": hil["schedule"].log if hil["schedule"] is not None else [],
           "injected": dict(node.injector.applied)}
    print(json.dumps(out))
    return 0


def cmd_soak(args) -> int:
    from controller.bench.soak import run_soak

    if not args.minutes > 0:
        return _fail(f"--minutes = {args.minutes}: must be > 0")
    if not args.sample > 0:
        return _fail(f"--sample = {args.sample}: must be > 0 s")
    cfg = _load(args)

    def progress(smp):
        if not args.json:
            print(f"t {smp['t_s']:8.1f} s  RSS {smp['rss_kb'] / 1024:7.1f} MiB  cycles {smp['cycles']:9d}  "
                  f"overruns {smp['overruns']:6d}  trips {smp['trips']:4d}  {smp['interlock']}", flush=True)

    if not (args.rest >= 0 and args.idle >= 0):
        return _fail(f"--rest = {args.rest}, --idle = {args.idle}: must be >= 0 s")
    doc = run_soak(cfg, args.minutes, rest_s=args.rest, idle_s=args.idle, sample_s=args.sample, telemetry=not args.no_telemetry,
                   progress=progress, warn=lambda m: print(f"hoistctl soak: {m}", file=sys.stderr))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(doc, indent=1) + "\n")
    if args.json:
        print(json.dumps(doc))
        return 0
    r, lp, tel = doc["rss_kb"], doc["loop"], doc["telemetry"] or {}
    worst = max((t["J_eta_max"] for t in doc["trips"]), default=float("nan"))
    print(f"soak {doc['minutes']:g} min: {doc['cycles']} cycles, {doc['trips_started']} trips started, "
          f"{len(doc['trips'])} finished (worst J_eta_max {worst:.4f})")
    print(f"  RSS start/after warm-up/end/max {r['start'] / 1024:.1f}/{r['after_warmup'] / 1024:.1f}/"
          f"{r['end'] / 1024:.1f}/{r['max'] / 1024:.1f} MiB (growth {r['growth_after_warmup']} kB)")
    print(f"  loop: overruns {lp['overruns']}, skipped periods {lp['skipped_periods']}, faults {lp['faults']}, "
          f"step p50/p99/max {lp['step_p50_us']:.0f}/{lp['step_p99_us']:.0f}/{lp['step_max_us']:.0f} us")
    print(f"  interlock {doc['interlock']['state']}, transitions {doc['interlock']['transitions']}; telemetry "
          f"published {tel.get('published')}, dropped {tel.get('dropped_slot')}")
    return 0


def cmd_validate_model(args) -> int:
    from plant_sim.sim.validation import validate_model

    cfg = _load(args)
    report = validate_model(cfg, quick=not args.full)
    if args.json:
        print(json.dumps(report))
    else:
        for k, v in report.items():
            print(f"{k}: {v}")
    return 0


def cmd_events(args) -> int:
    from controller.ops.events_cli import cmd_events as run

    return run(args, _load(args))


def cmd_ack(args) -> int:
    from controller.ops.events_cli import cmd_ack as run

    return run(args, _load(args))


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="hoistctl", description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="command", required=True)

    def common(sp):
        sp.add_argument("--config", default=None, help="configuration TOML (default: config/hoist.toml)")

    def disturbance(sp, default="config"):
        from plant_sim.sim.disturbance_sets import DISTURBANCE_SETS

        sp.add_argument("--disturbance", default=default, choices=list(DISTURBANCE_SETS),
                        help=f"disturbance set of the simulated plant (default {default}: "
                             f"{'the configuration' if default == 'config' else 'calibrated to the paper'}; "
                             f"docs/disturbance-model.md)")

    s = sub.add_parser("simulate", help="simulate one case with one strategy")
    common(s)
    disturbance(s)
    s.add_argument("--case", default="nominal", help="nominal or a sensitivity level like e_0.04, m_30000, a_0.80, v_9, I_0.6")
    s.add_argument("--strategy", default="UC", choices=["UC", "OPD", "SMC-MRD", "BLF-MRD", "BLF-MRD-FT"],
                   help="UC, OPD, SMC-MRD, BLF-MRD (paper formulation) or BLF-MRD-FT (feedthrough formulation)")
    s.add_argument("--control-rate", type=float, default=None,
                   help="MRD strategies: control rate [Hz] with zero-order hold (default: every integration step)")
    s.add_argument("--dt", type=float, default=None, help="RK4 step [s] (default from config: 2e-4)")
    s.add_argument("--modes", type=int, default=None, help="Galerkin modes per rope (default from config: 4)")
    s.add_argument("--out", default=None, help="directory for results.json, time-series CSV and PNG plots")
    s.add_argument("--csv-period", type=float, default=0.01, help="sample period of the CSV [s] (default 0.01)")
    s.add_argument("--json", action="store_true", help="print the run's indices as one JSON object")
    s.set_defaults(func=cmd_simulate)

    o = sub.add_parser("opd-search", help="optimised passive damping search (spec §7.3)")
    common(o)
    disturbance(o)
    o.add_argument("--out", default="out/opd", help="output directory (opd.json, opd_search.png)")
    o.add_argument("--jobs", type=int, default=2, help="parallel simulations (default 2)")
    o.set_defaults(func=cmd_opd_search)

    c = sub.add_parser("calibrate", help="fit the disturbance model to the paper's uncontrolled figures")
    common(c)
    c.add_argument("--out", default=None, help="directory for calibration.json")
    c.add_argument("--record-every", type=int, default=5, help="record every k-th step for the fit (default 5 = 1 ms)")
    c.add_argument("--no-verify", action="store_true", help="skip re-simulating the optimum")
    c.add_argument("--objective", default="eta", choices=["all", "eta"],
                   help="eta: fit the imbalance figures (J_eta_max of every case, Tv), the dTd figures are "
                        "predictions (default, gives config/hoist.toml); all: every figure weighs equally")
    c.add_argument("--jobs", type=int, default=2, help="parallel basis simulations (default 2)")
    c.add_argument("--json", action="store_true", help="print the report as JSON")
    c.set_defaults(func=cmd_calibrate)

    r = sub.add_parser("reproduce", help="the complete numerical study (spec §9) with report and figures")
    common(r)
    disturbance(r, "paper-fit")
    r.add_argument("--out", default="out/reproduce", help="output directory (default out/reproduce)")
    r.add_argument("--quick", action="store_true", help="nominal comparison only (smoke test, < 30 s)")
    r.add_argument("--jobs", type=int, default=None, help="parallel simulations (default: all cores)")
    r.set_defaults(func=cmd_reproduce)

    d = sub.add_parser("demo", help="service + simulated plant in one process over an in-process CAN bus")
    common(d)
    disturbance(d)
    d.add_argument("--seconds", type=float, default=None, help="simulated seconds (default: one full cycle)")
    d.add_argument("--fast", action="store_true", help="simulated clock: as fast as the machine runs (no sleeping)")
    d.add_argument("--json", action="store_true", help="one JSON object: indices (results schema) + loop statistics")
    d.add_argument("--quiet", action="store_true", help="no live status line")
    d.add_argument("--no-telemetry", action="store_true", help="do not publish over Zenoh (default: publish per [telemetry])")
    d.set_defaults(func=cmd_demo)

    pl = sub.add_parser("plant", help="the CAN-attached simulated plant in real time, with fault injection")
    common(pl)
    disturbance(pl)
    pl.add_argument("--channel", default=None, help="CAN channel (default: [can] channel)")
    pl.add_argument("--seconds", type=float, default=None, help="run time [s] (default: one full cycle)")
    pl.add_argument("--drop", action="append", metavar="FRAME", help="stop sending a frame stream")
    pl.add_argument("--freeze", action="append", metavar="FRAME.SIGNAL=VALUE", help="freeze a value (valid E2E)")
    pl.add_argument("--corrupt-crc", action="append", metavar="FRAME", help="send a frame with a wrong CRC")
    pl.add_argument("--repeat-counter", action="append", metavar="FRAME", help="repeat a frame's alive counter")
    pl.add_argument("--delay", action="append", metavar="FRAME=S[:JITTER]", help="delay a frame stream")
    pl.add_argument("--error-frames", type=int, default=0, help="inject N error frames")
    pl.add_argument("--stop-device", action="append", metavar="NODE", help="silence every frame of a DBC node")
    pl.add_argument("--schedule", metavar="FILE.json", default=None,
                    help="timed faults: JSON list of {t, duration, fault, ...} (plant_sim/hil/schedule.py)")
    pl.add_argument("--time-scale", type=float, default=1.0, metavar="K",
                    help="run K times slower than real time (slow machines, the vcan VM); same K as the service")
    pl.add_argument("--lockstep", action="store_true",
                    help="take turns with `hoistctl run --lockstep`, one control period each (HIL on slow machines)")
    pl.add_argument("--rt-priority", type=int, default=0, metavar="N",
                    help="SCHED_FIFO priority N, mlockall and gc freeze for the plant process (HIL; 0: off)")
    pl.set_defaults(func=cmd_plant)

    rn = sub.add_parser("run", help="the control service (systemd unit ExecStart)")
    common(rn)
    rn.add_argument("--time-scale", type=float, default=1.0, metavar="K",
                    help="HIL on slow machines: K wall seconds per loop second (same K as `hoistctl plant`)")
    rn.add_argument("--lockstep", action="store_true",
                    help="HIL on machines too slow for any time scale: take turns with `hoistctl plant --lockstep`, "
                         "one control period each (not a real-time run)")
    rn.add_argument("--hil-auto-reset", action="store_true",
                    help="HIL bench only: re-arm a FAULT by itself once the inputs are healthy (default: operator)")
    rn.add_argument("--stats-json", action="store_true",
                    help="at stop, print one JSON object: interlock, input-fault and bus counters, loop statistics")
    rn.set_defaults(func=cmd_run)

    from controller.ops.telemetry_args import add_client_arguments
    mo = sub.add_parser("monitor", help="live terminal dashboard of a hoist over Zenoh telemetry (read-only)")
    common(mo)
    add_client_arguments(mo)
    mo.add_argument("--seconds", type=float, default=None, help="exit after this many seconds (default: Ctrl-C)")
    mo.add_argument("--json", action="store_true", help="JSON lines (alive changes, events, snapshots, summary)")
    mo.add_argument("--once", action="store_true", help="print one JSON snapshot after the first sample and exit")
    mo.add_argument("--interval", type=float, default=1.0, help="--json snapshot period [s] (default 1)")
    mo.add_argument("--timeout", type=float, default=10.0, help="--once: wait this long for a sample [s]")
    mo.set_defaults(func=cmd_monitor)

    rc = sub.add_parser("record", help="record a hoist's telemetry (state, events, liveliness) to MCAP")
    common(rc)
    add_client_arguments(rc)
    rc.add_argument("--out", required=True, help="output file FILE.mcap")
    rc.add_argument("--seconds", type=float, default=None, help="record this long (default: until Ctrl-C)")
    rc.add_argument("--quiet", action="store_true", help="no progress lines on stderr")
    rc.set_defaults(func=cmd_record)

    pt = sub.add_parser("plot", help="PNG plots of a hoistctl record MCAP file")
    pt.add_argument("file", help="recording FILE.mcap")
    pt.add_argument("--out", required=True, help="output directory")
    pt.set_defaults(func=cmd_plot)

    bl = sub.add_parser("bus-load", help="CAN bus-load budget from the DBC cycle times at the configured rate")
    bl.add_argument("--config", default=None)
    bl.add_argument("--json", action="store_true")
    bl.set_defaults(func=cmd_bus_load)

    cc = sub.add_parser("check-config", help="validate a configuration file; print it with its hash")
    cc.add_argument("file", nargs="?", default=None, help="configuration TOML (default: config/hoist.toml)")
    cc.add_argument("--json", action="store_true")
    cc.set_defaults(func=cmd_check_config)

    st = sub.add_parser("study", help="additional studies")
    disturbance(st)
    st.add_argument("name", choices=["output-feedback"], help="output-feedback: full state vs observer at 500 Hz")
    common(st)
    st.add_argument("--out", default="out/study", help="output directory")
    st.add_argument("--all-cases", action="store_true", help="nominal and all 15 sensitivity cases (default: nominal)")
    st.add_argument("--jobs", type=int, default=None)
    st.add_argument("--json", action="store_true")
    st.set_defaults(func=cmd_study)

    sk = sub.add_parser("soak", help="service + CAN plant + telemetry for N minutes: RSS, overruns, faults, drops")
    common(sk)
    disturbance(sk)
    sk.add_argument("--minutes", type=float, required=True, help="wall-clock duration [min]")
    sk.add_argument("--rest", type=float, default=5.0, help="rest at the top after a trip [s] (default 5)")
    sk.add_argument("--idle", type=float, default=5.0, help="rest at the loading station before a trip [s] (default 5)")
    sk.add_argument("--sample", type=float, default=10.0, help="sampling period of RSS and counters [s] (default 10)")
    sk.add_argument("--no-telemetry", action="store_true", help="do not publish over Zenoh")
    sk.add_argument("--out", default=None, help="also write the JSON report to this file")
    sk.add_argument("--json", action="store_true", help="print the report as one JSON object")
    sk.set_defaults(func=cmd_soak)

    from controller.ops.events_cli import add_parsers as add_event_parsers

    add_event_parsers(sub)
    sub.choices["events"].set_defaults(func=cmd_events)
    sub.choices["ack"].set_defaults(func=cmd_ack)

    v = sub.add_parser("validate-model", help="prove the plant model against independent references")
    common(v)
    v.add_argument("--json", action="store_true", help="print one JSON object with the measured figures")
    v.add_argument("--full", action="store_true", help="longer FD segment and finer references")
    v.set_defaults(func=cmd_validate_model)
    return p


def main(argv: list[str] | None = None) -> int:
    from controller.config import ConfigError

    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("dt", "csv_period", "control_rate"):
        val = getattr(args, name, None)
        if val is not None and not (val > 0):
            return _fail(f"--{name.replace('_', '-')} = {val}: must be > 0")
    if (getattr(args, "jobs", 1) or 1) < 1:
        return _fail(f"--jobs = {args.jobs}: must be >= 1")
    if getattr(args, "record_every", 1) < 1:
        return _fail(f"--record-every = {args.record_every}: must be >= 1")
    try:
        return args.func(args)
    except ConfigError as exc:
        return _fail(str(exc))
    except ValueError as exc:
        return _fail(str(exc))


if __name__ == "__main__":
    sys.exit(main())
