"""`hoistctl plant`: the CAN-attached simulated plant (plant_sim/hil/can_node.py) on a real or virtual
CAN bus, in real time, time-scaled or in lock-step with `hoistctl run --lockstep`, with the fault
injection of its flags and of a timed schedule (plant_sim/hil/schedule.py). Prints one JSON object with
the run's indices, the node's counters, the faults and the plant's record. Not RT-safe (a bench tool;
with --rt-priority the plant process itself keeps its period like the service).
"""
from __future__ import annotations

import json
import sys

from controller.commands import add_command, add_direction_arg, config_ids, help_for, fail, load_configs_args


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
    """`hoistctl plant`: run the CAN plant node for --seconds (default one cycle); prints one JSON object."""
    from io_adapters.can import FrameCodec, open_bus
    from plant_sim.hil.can_node import CanPlantNode

    # the bus, the control rate and the frames are --config's; the physics the node simulates is the plant's
    cfg, plant_cfg = load_configs_args(args)
    if args.payload is not None:
        from plant_sim.config.loads import with_payload
        plant_cfg = with_payload(plant_cfg, args.payload)
    declared = None
    if args.declared_payload is not None:
        # the PLC's weigh-bin figure on HOIST_Trip ("none": not declared), e.g. to try the payload check
        try:
            declared = False if args.declared_payload.strip().lower() == "none" else float(args.declared_payload)
        except ValueError:
            return fail(f"--declared-payload {args.declared_payload!r}: a number of kg or 'none'")
    if not (args.seconds is None or args.seconds > 0):
        return fail(f"--seconds = {args.seconds}: must be > 0")
    c = cfg["can"]
    # a fault schedule judges each injected fault on one running trip (as the fault matrix does): the
    # simulated PLC's controlled stop on a trip signal is off then, on otherwise
    node = CanPlantNode(open_bus(c["interface"], args.channel or c["channel"], c["bitrate"]), plant_cfg,
                        codec=FrameCodec(control_rate_hz=cfg["service"]["control_rate_hz"]),
                        plc_stop=args.schedule is None)
    if declared is not None:
        node.declared_payload_kg = declared
        node.reset()
    if not args.idle >= 0.0:
        node.bus.shutdown()
        return fail(f"--idle = {args.idle}: must be >= 0 s")
    if args.idle > 0.0:
        node.new_trip(args.idle)   # at rest first: the service measures the load its gates follow
    try:
        faults = _apply_faults(node, args)
    except ValueError as exc:
        node.bus.shutdown()
        return fail(str(exc))
    duration = args.idle + (node.plant.profile.tf if args.seconds is None else args.seconds)
    try:
        hil = _plant_hil(node, args)
    except ValueError as exc:
        node.bus.shutdown()
        return fail(str(exc))
    buslog = None
    if args.can_log is not None:
        from io_adapters.can.buslog import BusLogger
        try:
            buslog = BusLogger(args.can_log, c["interface"], args.channel or c["channel"])
        except ValueError as exc:
            node.bus.shutdown()
            return fail(str(exc))
    print(f"plant on {c['interface']}:{args.channel or c['channel']} for {duration:g} s; faults: "
          f"{'; '.join(faults) or 'none'}{hil['banner']}", file=sys.stderr)
    chan = None
    try:
        if args.lockstep:
            if args.time_scale != 1.0:
                return fail(f"--lockstep with --time-scale {args.time_scale:g}: choose one")
            from io_adapters.can.lockstep import ACK_ID, TICK_ID, LockstepChannel
            from plant_sim.hil.schedule import run_lockstep

            chan = LockstepChannel(c["interface"], args.channel or c["channel"], send_id=TICK_ID, wait_id=ACK_ID)
            print("plant: LOCK-STEP with hoistctl run --lockstep (not a real-time run)", file=sys.stderr)
            r = run_lockstep(node, duration, chan, on_period=hil["on_period"])
        else:
            r = node.run_realtime(duration, clock=hil["clock"], sleep=hil["sleep"], on_period=hil["on_period"],
                                  time_scale=args.time_scale)
    finally:
        if chan is not None:
            chan.close()
        node.bus.shutdown()
        if buslog is not None:
            buslog.close()
    out = {"run": r, "direction": node.plant.profile.direction_text, "payload_kg": node.payload_kg(), "stats": {k: v for k, v in node.stats().items() if k in ("t", "periods", "applied_A",
                                                                             "setpoint_fresh", "bus_clock", "mid_period_drains",
                                                                             "caught_up_periods", "caught_up_drains")}, "faults": faults,
           "time_scale": args.time_scale, "record": hil["record"].summary(),
           "schedule": hil["schedule"].log if hil["schedule"] is not None else [],
           "injected": dict(node.injector.applied), "can_log": buslog.stats() if buslog is not None else None,
           **config_ids(cfg, plant_cfg, args)}
    print(json.dumps(out))
    return 0


def add_plant(sub) -> None:
    """Register `hoistctl plant`."""
    pl = add_command(sub, "plant", cmd_plant,
                     "the CAN-attached simulated plant in real time, with fault injection", disturbance="config",
                     plant_config=True, **help_for("plant"))
    pl.add_argument("--channel", default=None, help="CAN channel (default: [can] channel)")
    add_direction_arg(pl)
    pl.add_argument("--payload", type=float, default=None, metavar="KG",
                    help="payload of the trip [kg], 0 .. conveyance.payload_rated_kg (default: conveyance.ms - "
                         "conveyance.mass_kg)")
    pl.add_argument("--idle", type=float, default=0.0, metavar="S",
                    help="rest at the station before the trip [s] (PLC phase IDLE; default 0: the trip starts at once)")
    pl.add_argument("--declared-payload", default=None, metavar="KG|none",
                    help="payload the PLC declares on HOIST_Trip (default: the true payload; none: not declared)")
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
    pl.add_argument("--can-log", metavar="FILE", default=None,
                    help="log every bus frame to FILE, format from the extension (.log, .asc, .blf; docs/replay.md)")
