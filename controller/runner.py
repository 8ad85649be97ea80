"""`hoistctl run`: the control service as deployed (systemd Type=notify).

configure -> activate -> run -> deactivate: open the CAN bus from the configuration, build the
service, apply the optional real-time set-up (reported, never fatal), notify READY=1, kick the
watchdog from the loop itself at half of WATCHDOG_USEC, STATUS= lines, and on SIGTERM/SIGINT an
orderly stop (fail-safe currents, STOPPING=1) with exit status 0. Not RT-safe (set-up).
"""
from __future__ import annotations

import sys

from plant_sim.config import Config


def run_service(cfg: Config) -> int:
    from io_adapters.sd_notify import SdNotifier, SdNotifyError

    from .can_io import CanServiceIO
    from .runtime import ControlLoop, LoopConfig, MonotonicClock, RealtimeSetup, install_stop_signals
    from .service import HoistService
    from .telemetry_tap import open_tap, with_publish

    try:
        notifier = SdNotifier()
    except SdNotifyError as exc:
        print(f"hoistctl run: {exc}", file=sys.stderr)
        return 1
    svc_cfg = cfg["service"]
    clock = MonotonicClock()
    t0 = clock.now_ns()
    io = CanServiceIO.from_config(cfg)
    service = HoistService(cfg, io, lambda: (clock.now_ns() - t0) / 1e9)
    service.auto_reset = False  # a latched condition is reset by the operator, never by the service
    try:
        tap = open_tap(cfg, service)  # None if [telemetry] enabled = false or the session cannot open
    except ValueError as exc:
        print(f"hoistctl run: {exc}", file=sys.stderr)
        io.bus.shutdown()
        return 2
    loop = ControlLoop(with_publish(service, tap), clock=clock,
                       config=LoopConfig(rate_hz=svc_cfg["control_rate_hz"], fault_policy=svc_cfg["fault_policy"]))
    if tap is not None:
        tap.bind(loop)  # stop hook: final event, drain, close
    interval = notifier.watchdog_interval_s()
    if interval:
        loop.set_watchdog(notifier.watchdog, int(interval * 1e9))
    loop.set_status(notifier.status, int(svc_cfg["status_period_s"] * 1e9),
                    formatter=lambda snap: f"{service.status_line()} overruns {snap['overruns']}")
    rt = RealtimeSetup(priority=svc_cfg["rt_priority"] or None, lock_memory=svc_cfg["rt_lock_memory"],
                       cpus=None if svc_cfg["rt_cpu"] < 0 else [svc_cfg["rt_cpu"]])
    loop.configure()
    loop.activate()
    for step, ok, detail in rt.apply():
        print(f"hoistctl run: rt {step}: {'ok' if ok else 'not applied'} ({detail})", file=sys.stderr)
    loop.add_stop_hook(rt.restore)
    notifier.ready()
    with install_stop_signals(loop.request_stop):
        reason = loop.run()
    notifier.stopping()
    io.bus.shutdown()
    print(f"hoistctl run: stopped ({reason})", file=sys.stderr)
    return 0
