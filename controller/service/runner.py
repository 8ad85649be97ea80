"""`hoistctl run`: the control service as deployed (systemd Type=notify).

configure -> activate -> run -> deactivate: open the CAN bus from the configuration, build the
service, apply the optional real-time set-up (reported, never fatal), notify READY=1, kick the
watchdog from the loop itself at half of WATCHDOG_USEC, STATUS= lines, and on SIGTERM/SIGINT an
orderly stop (fail-safe currents, STOPPING=1) with exit status 0. Before anything is opened, the start-up
checks `hoistctl check-config` also runs (controller/service/preflight.py): a refusal exits 2 with the
field named and nothing to shut down. Signals: controller/service/signals.py. Not RT-safe (set-up).
"""
from __future__ import annotations

import json
import logging

from controller.config import Config
from controller.service.journal_log import say


def run_service(cfg: Config, time_scale: float = 1.0, auto_reset: bool = False, stats_json: bool = False,
                lockstep: bool = False, can_log: str | None = None) -> int:
    """time_scale k > 1: the loop runs on a clock slowed k times (controller/runtime/timescale.py; HIL on slow
    machines, announced on stderr); lockstep: the loop takes turns with `hoistctl plant --lockstep`, one
    period each, over the [can] bus (io_adapters/can/lockstep.py; HIL on machines too slow for any time
    scale); auto_reset: HIL benches re-arm a FAULT once inputs are healthy; stats_json: print the run's
    counters as one JSON line on stdout at stop, with the verdict of the run on the measured eta
    (controller/service/verdict.py; the exit status is then 3 on FAIL, except with auto_reset: a HIL bench
    injects faults the service cannot tell from real ones, and its harness judges the JSON); can_log: log every frame of the [can] bus to this file
    from a notifier thread beside the loop (io_adapters/can/buslog.py; docs/replay.md)."""
    from io_adapters.sd_notify import SdNotifier, SdNotifyError

    try:
        notifier = SdNotifier()
    except SdNotifyError as exc:
        say(logging.ERROR, str(exc))
        return 1
    # the imports below load (or, cold, compile) the numba kernels: systemd's TimeoutStartSec moves on while
    # this thread keeps sending EXTEND_TIMEOUT_USEC, until READY=1
    starting = notifier.keep_starting()
    try:
        return _run(notifier, starting, cfg, time_scale, auto_reset, stats_json, lockstep, can_log)
    finally:
        starting.stop()   # a refusal: no more extensions


def realtime_setup(svc_cfg):
    """The RealtimeSetup of the [service] section: SCHED_FIFO, mlockall, affinity, GIL switch interval as
    configured; the PM-QoS request (/dev/cpu_dma_latency, which keeps every core out of deep idle states
    machine-wide) only when real time is on (service.rt_priority > 0). Not RT-safe."""
    from controller.runtime import RealtimeSetup

    rt_on = bool(svc_cfg["rt_priority"])
    return RealtimeSetup(priority=svc_cfg["rt_priority"] or None, lock_memory=svc_cfg["rt_lock_memory"],
                         cpus=None if svc_cfg["rt_cpu"] < 0 else [svc_cfg["rt_cpu"]],
                         dma_latency_us=0 if rt_on else None, gil_switch_s=svc_cfg["rt_gil_switch_us"] / 1e6 or None,
                         fair_slice_us=svc_cfg["rt_fair_slice_us"] or None)


def _run(notifier, starting, cfg: Config, time_scale: float, auto_reset: bool, stats_json: bool, lockstep: bool,
         can_log: str | None) -> int:
    from controller.config import ConfigError
    from controller.service.can_io import CanServiceIO
    from controller.runtime import ControlLoop, LoopConfig, MonotonicClock, promote_helper_threads
    from controller.service.hoist import HoistService
    from controller.service.preflight import check_start
    from controller.service.signals import RunSignals
    from controller.service.telemetry_tap import open_tap, with_publish

    try:   # the same checks as hoistctl check-config, before the bus, the log or a session is opened
        check_start(cfg)
    except ConfigError as exc:
        say(logging.ERROR, f"refused: {exc}")
        return 2
    svc_cfg = cfg["service"]
    chan = None
    if lockstep:
        from io_adapters.can.lockstep import ACK_ID, TICK_ID, LockstepChannel

        from controller.runtime.timescale import LockstepClock
        chan = LockstepChannel(cfg["can"]["interface"], cfg["can"]["channel"], send_id=ACK_ID, wait_id=TICK_ID)
        clock = LockstepClock(chan)
        say(logging.WARNING, "LOCK-STEP with hoistctl plant --lockstep: one period per plant period (HIL only, "
            "not a real-time run; loop timing figures are zero)")
    elif time_scale != 1.0:
        from controller.runtime.timescale import ScaledClock
        clock = ScaledClock(time_scale)
        say(logging.WARNING, f"TIME-SCALED x{clock.k:g}: 1 s of loop time = {clock.k:g} s wall (HIL only, "
            f"not a real-time run)")
    else:
        clock = MonotonicClock()
    t0 = clock.now_ns()
    io = CanServiceIO.from_config(cfg)
    service = HoistService(cfg, io, lambda: (clock.now_ns() - t0) / 1e9)
    service.auto_reset = bool(auto_reset)  # deployed: a latched condition is reset by the operator, never by the service
    service.rearm_any_fault = bool(auto_reset)  # HIL benches only (--hil-auto-reset)
    from controller.safety.events import EventLog
    from controller.safety.health import ConfigIntegrity
    try:   # the event log is part of the safety function: no log, no service
        events = EventLog.from_config(cfg).start()
    except (OSError, ValueError) as exc:
        say(logging.ERROR, f"events.log_path = {cfg['events']['log_path']!r}: cannot open the event log ({exc})")
        io.bus.shutdown()
        return 2
    service.events = events
    table = service.advisory.table
    if table is not None:
        # a table swept on full state over-predicts the service's margin at light loads (docs/envelope.md)
        say(logging.INFO if table.feedback == "observer" else logging.WARNING,
            f"advisory table {table.path}: {table.strategy}, feedback {table.feedback}"
            + ("" if table.feedback == "observer" else " (not the service's loop: over-predicts light-load margins)"))
    integrity = ConfigIntegrity(cfg, service.interlock, service.health, cfg["interlock"]["config_check_period_s"])
    try:
        tap = open_tap(cfg, service)  # None if [telemetry] enabled = false or the session cannot open
    except ValueError as exc:
        say(logging.ERROR, str(exc))
        events.close()   # releases the single-writer lock
        io.bus.shutdown()
        return 2
    buslog = None
    if can_log is not None:   # a second handle on the bus, read by a notifier thread: never the loop's
        from io_adapters.can.buslog import BusLogger
        try:
            buslog = BusLogger(can_log, cfg["can"]["interface"], cfg["can"]["channel"])
        except ValueError as exc:
            say(logging.ERROR, str(exc))
            events.close()
            io.bus.shutdown()
            return 2
    loop = ControlLoop(with_publish(service, tap), clock=clock,
                       config=LoopConfig(rate_hz=svc_cfg["control_rate_hz"], fault_policy=svc_cfg["fault_policy"]))
    # stop hooks run in order: the event log first writes (and forwards to telemetry) the stop record the
    # fail-safe at stop emitted, then the tap closes the publisher
    loop.add_stop_hook(lambda: events.flush(2.0))
    if tap is not None:
        tap.bind(loop)  # stop hook: final event, drain, close
        events.add_sink(tap.event_sink)  # every event-log record also goes on the telemetry events channel
        if tap.extra_status is None:   # the status reply shows the event log's losses beside the loop's figures
            tap.extra_status = lambda: {"events": events.stats()}
    service.attach_loop(loop)
    interval = notifier.watchdog_interval_s()
    if interval:
        loop.set_watchdog(notifier.watchdog, int(interval * 1e9))
    loop.set_status(notifier.status, int(svc_cfg["status_period_s"] * 1e9),
                    formatter=lambda snap: f"{service.status_line()} overruns {snap['overruns']}")
    rt = realtime_setup(svc_cfg)
    loop.configure()
    loop.activate()
    for step, ok, detail in rt.apply():
        say(logging.INFO if ok else logging.WARNING, f"rt {step}: {'ok' if ok else 'not applied'} ({detail})")
    loop.add_stop_hook(rt.restore)
    # SIGUSR1: operator acknowledgement of a latched TRIP/FAULT (served at the next update; refused while the
    # cause persists); SIGTERM/SIGINT: orderly stop; SIGHUP/SIGUSR2: counted, ignored. Handlers set flags.
    signals = RunSignals(lambda: (service.note_stop(), loop.request_stop()), getattr(service, "request_ack", None))
    signals.install()
    starting.stop()
    notifier.ready()   # after the handlers: a signal sent once systemd saw READY=1 is always served
    integrity.start()
    # the other Python threads (publisher, event-log writer, configuration check) below the loop but above
    # the machine's ordinary load: no priority inversion through the GIL (docs/runtime.md)
    for step, ok, detail in promote_helper_threads(svc_cfg["rt_helper_priority"] if svc_cfg["rt_priority"] else None):
        say(logging.INFO if ok else logging.WARNING, f"rt {step}: {'ok' if ok else 'not applied'} ({detail})")
    try:
        reason = loop.run()
    finally:
        signals.settle()   # from here to exit, no signal can end the process before its orderly stop
    notifier.stopping()
    integrity.stop()
    events.close()
    io.bus.shutdown()
    if buslog is not None:
        buslog.close()
        say(logging.WARNING if buslog.listener.dropped else logging.INFO,
            f"CAN log {buslog.path}: {buslog.written} frames, {buslog.listener.dropped} dropped")
    sig = signals.stats()
    if any(sig["ignored"].values()) or sig["acks_discarded"]:
        say(logging.WARNING, f"signals ignored while running: {sig['ignored']} (SIGHUP does not reload: check-config "
            f"and restart between trips); acknowledgements sent before ready, discarded: {sig['acks_discarded']}")
    if events.lost:
        say(logging.ERROR, f"event log {events.path}: {events.lost} record(s) lost ({events.last_error})")
    say(logging.INFO, f"stopped ({reason})")
    if chan is not None:
        chan.close()
    if stats_json:
        from controller.commands import EXIT_VERDICT
        from controller.service.verdict import verdict, verdict_line

        snap = loop.stats_snapshot()
        il = service.interlock
        v = verdict(service.eta_peak, service.eta_peak_t, service.eta_max, service.transition_log, il.state, il.reason,
                    snap.get("overruns"))
        say(logging.INFO if v["verdict"] == "PASS" else logging.ERROR, f"{verdict_line(v)} (measured eta)")
        print(json.dumps({"verdict": v["verdict"], "J_eta_max_measured": v["J_eta_max"],
                          "eta_max_at_s": v["eta_max_at_s"], "eta_max": v["eta_max"], "failures": v["failures"],
                          "stop_reason": reason, "time_scale": time_scale, "auto_reset": bool(auto_reset),
                          "lockstep": chan.stats() if chan is not None else None,
                          "interlock": dict(v["interlock"], transition_count=il.transitions),
                          "steps": service.steps, "io": io.stats(), "bus": io.bus.stats(),
                          "can_log": buslog.stats() if buslog is not None else None,
                          "events": events.stats(), "signals": signals.stats(),
                          "loop": {"overruns": snap.get("overruns"), "skipped_periods": snap.get("skipped_periods"),
                                   "step": snap.get("step"), "wake_latency": snap.get("wake_latency")}},
                         default=str), flush=True)
        return EXIT_VERDICT if v["verdict"] != "PASS" and not auto_reset else 0
    return 0
