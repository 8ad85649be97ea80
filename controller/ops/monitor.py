"""`hoistctl monitor`: live terminal dashboard of one hoist unit over Zenoh (read-only).

Shows eta against the +/-eta_max limit as a bar, the margin, T1/T2, Fd nominal vs projected inside
[Dmin, Dmax], coil currents (command / measured), the interlock state with its reason, loop timing,
received / lost / service-dropped sample counters and the latest events. The liveliness token of the
service drives a LIVE / SERVICE GONE banner, so a stopped or crashed service is obvious, and the
dashboard picks the service up again when it comes back (a restarted service numbers from 0).

Non-interactive modes for scripts and tests: ``--json`` prints JSON lines (``alive`` changes, events,
one ``snapshot`` per ``--interval``, a final ``summary``); ``--once`` prints one snapshot after the
first state sample and exits (status 1 if nothing arrived within ``--timeout``). Not RT-safe.
"""
from __future__ import annotations

import collections
import signal
import sys
import threading
import time
from typing import Any

from controller.safety.interlock import REASON_NAMES, STATE_NAMES
from controller.ops.telemetry_client import (SeqTracker, TelemetryClient, auth_key_from_args, client_config_from_args,
                                             json_line)
_STATE_STYLE = {"OK": "bold green", "WARN": "bold yellow", "TRIP": "bold red", "FAULT": "bold white on red"}


class MonitorModel:
    """What the dashboard shows; updated from Zenoh callbacks under a lock."""

    def __init__(self, emit=None) -> None:
        self.lock = threading.Lock()
        self.state: dict | None = None
        self.tracker = SeqTracker()
        self.alive: bool | None = None
        self.alive_changes: list[dict] = []
        self.events: collections.deque = collections.deque(maxlen=8)
        self.n_events = 0
        self.status: dict | None = None
        self.last_rx_ns: int | None = None
        self._rate_window: collections.deque = collections.deque(maxlen=4096)
        self.bad = 0
        self.first_state = threading.Event()
        self.emit = emit   # JSON-lines writer (or None)
        self.auth = lambda: {"authenticated": False}   # TelemetryClient.auth_counters once connected

    def on_state(self, st: dict, _data: bytes, rx: int) -> None:
        with self.lock:
            self.state = st
            self.tracker.add(int(st["seq"]))
            self.last_rx_ns = rx
            self._rate_window.append(rx)
        self.first_state.set()

    def on_event(self, ev: dict, _data: bytes, rx: int) -> None:
        with self.lock:
            self.events.appendleft((rx, ev))
            self.n_events += 1
        if self.emit is not None:
            self.emit({"type": "event", "rx_ns": rx, "event": ev})

    def on_alive(self, alive: bool, rx: int) -> None:
        with self.lock:
            changed = alive != self.alive
            self.alive = alive
            if changed:
                self.alive_changes.append({"alive": alive, "rx_ns": rx})
        if changed and self.emit is not None:
            self.emit({"type": "alive", "alive": alive, "rx_ns": rx})

    def on_bad(self, kind: str, err: str) -> None:
        with self.lock:
            self.bad += 1

    def rate_hz(self, now_ns: int) -> float:
        with self.lock:
            w = [t for t in self._rate_window if now_ns - t <= 1_000_000_000]
        return float(len(w))

    def snapshot(self) -> dict[str, Any]:
        now = time.time_ns()
        with self.lock:
            st = dict(self.state) if self.state else None
            doc = {"type": "snapshot", "alive": self.alive, "alive_changes": len(self.alive_changes),
                   "samples": self.tracker.as_dict(), "events": self.n_events, "bad_payloads": self.bad,
                   "age_s": None if self.last_rx_ns is None else (now - self.last_rx_ns) / 1e9,
                   "state": st, "status": self.status}
        doc.update(self.auth())
        if st is not None:
            i, r = st["interlock_state"], st["interlock_reason"]
            st["interlock"] = STATE_NAMES[i] if 0 <= i < len(STATE_NAMES) else str(i)
            st["reason"] = REASON_NAMES[r] if 0 <= r < len(REASON_NAMES) else str(r)
        doc["rate_hz"] = self.rate_hz(now)
        return doc


# -- rendering -------------------------------------------------------------------------------------------
def _bar(value: float, lo: float, hi: float, width: int = 41, marks: tuple = ()) -> str:
    """A one-line gauge from lo to hi with ``|`` at ``marks`` and ``#`` at value (clipped, ``<``/``>``)."""
    cells = [" "] * width

    def pos(x: float) -> int:
        return int(round((x - lo) / (hi - lo) * (width - 1)))
    for m in marks:
        if lo <= m <= hi:
            cells[pos(m)] = "|"
    if value != value:  # NaN
        return "[" + "".join(cells) + "] n/a"
    if value < lo:
        cells[0] = "<"
    elif value > hi:
        cells[-1] = ">"
    else:
        cells[pos(value)] = "#"
    return "[" + "".join(cells) + "]"


def render(model: MonitorModel, target: str):
    from rich.console import Group
    from rich.panel import Panel
    from rich.table import Table
    from rich.text import Text

    snap = model.snapshot()
    st = snap["state"]
    if snap["alive"] is True:
        banner = Text(f" LIVE  {target} ", style="bold black on green")
    elif snap["alive"] is False:
        since = model.alive_changes[-1]["rx_ns"] if model.alive_changes else time.time_ns()
        banner = Text(f" SERVICE GONE for {(time.time_ns() - since) / 1e9:.1f} s  ({target}; waiting for it to "
                      "come back) ", style="bold white on red")
    else:
        banner = Text(f" waiting for the service at {target} ... ", style="bold black on yellow")
    if st is None:
        return Group(banner, Text("no state sample yet"))
    em = st["eta_max"] or 0.1
    eta = st["eta"]
    frac = abs(eta) / em if em else 0.0
    eta_style = "green" if frac < 0.8 else ("yellow" if frac < 1.0 else "bold red")
    t = Table.grid(padding=(0, 2))
    t.add_column(justify="right", style="cyan")
    t.add_column()
    t.add_row("eta", Text(f"{_bar(eta, -1.2 * em, 1.2 * em, marks=(-em, 0.0, em))} {eta:+.4f}  (limit +/-{em:g})",
                          style=eta_style))
    t.add_row("margin", Text(f"{st['margin']:+.4f}", style=eta_style))
    t.add_row("eta_tilde", f"{st['eta_tilde']:+.4f}")
    t.add_row("T1 / T2", f"{st['T1'] / 1e3:9.2f} / {st['T2'] / 1e3:9.2f} kN    l = {st['l']:.1f} m")
    dmin, dmax = st["Dmin"], st["Dmax"]
    if dmax > dmin:
        span = dmax - dmin
        fd = _bar(st["Fd_projected"], dmin - 0.1 * span, dmax + 0.1 * span, marks=(dmin, dmax))
    else:
        fd = "[attainable set degenerate]"
    t.add_row("Fd nom -> proj", f"{st['Fd_nom'] / 1e3:+8.2f} -> {st['Fd_projected'] / 1e3:+8.2f} kN  "
                                f"in [{dmin / 1e3:+.2f}, {dmax / 1e3:+.2f}] kN")
    t.add_row("", fd)
    t.add_row("F1* / F2*", f"{st['F1_star'] / 1e3:+8.2f} / {st['F2_star'] / 1e3:+8.2f} kN")
    t.add_row("I cmd / meas", f"1: {st['I1_cmd']:.3f} / {st['I1_meas']:.3f} A    2: {st['I2_cmd']:.3f} / "
                              f"{st['I2_meas']:.3f} A")
    t.add_row("interlock", Text(f"{st['interlock']}  ({st['reason']})", style=_STATE_STYLE.get(st["interlock"], "")))
    t.add_row("loop", f"step {st['step_us']} us  wake latency {st['wake_latency_us']} us  cycle {st['cycle']}  "
                      f"overruns {st['overruns']}")
    s = snap["samples"]
    age = snap["age_s"]
    t.add_row("samples", f"received {s['received']}  lost {s['lost']}  service-dropped {st['dropped']}  "
                         f"restarts {s['restarts']}  rate {snap['rate_hz']:.0f} Hz  "
                         f"last {'-' if age is None else f'{age:.2f} s ago'}  bad {snap['bad_payloads']}")
    t.add_row("authenticity", Text(f"HMAC verified  forged {snap['forged']}  replayed {snap['replayed']}  "
                                   f"stale {snap['stale']}  forged status {snap['forged_status']}", style="green")
              if snap["authenticated"] else
              Text("UNAUTHENTICATED: no site key (--auth-key-file); anyone on the Zenoh network can put this data",
                   style="bold yellow"))
    if snap["status"]:
        stt = snap["status"].get("app", {})
        t.add_row("service", f"{stt.get('lifecycle', '?')}  config {stt.get('config_hash', '?')}  "
                             f"uptime {stt.get('uptime_s') or 0:.0f} s  strategy {stt.get('strategy', '?')}")
        adv = stt.get("advisory")
        if adv:
            t.add_row("advisory", advisory_line(adv))
    ev = Table.grid(padding=(0, 2))
    with model.lock:
        evs = list(model.events)
    for rx, e in evs:
        extra = {k: v for k, v in e.items() if k not in ("schema", "v", "seq", "t", "kind")}
        ev.add_row(time.strftime("%H:%M:%S", time.localtime(rx / 1e9)), f"t={e.get('t', 0):.2f}s",
                   str(e.get("kind")), " ".join(f"{k}={v}" for k, v in extra.items()))
    return Group(banner, Panel(t, title=f"hoist {st.get('seq')}", border_style="blue"),
                 Panel(ev if evs else Text("none"), title="events (newest first)", border_style="blue"))


def advisory_line(adv: dict) -> str:
    """The monitor's advisory row: the pre-trip answer and its inputs (the status queryable's block)."""
    def f(x, fmt):
        return "-" if x is None else format(x, fmt)
    return (f"{adv.get('decision', '?')} ({adv.get('reason', '?')})  a_h {f(adv.get('a_h_requested'), '.2f')} -> "
            f"{f(adv.get('a_h_permitted'), '.2f')} m/s^2  Ms {f(adv.get('predicted_Ms'), '+.4f')}  "
            f"payload {f(adv.get('payload_estimated_kg'), '.0f')} kg  e {f(adv.get('e_estimated_m'), '+.3f')} m"
            f"{'  latched' if adv.get('latched') else ''}")


def run_monitor(args) -> int:
    zcfg, site, unit = client_config_from_args(args)
    target = f"{site}/{unit} via {', '.join(args.connect or ['tcp/127.0.0.1:7447'])}"
    out_lock = threading.Lock()

    def emit(obj: dict) -> None:
        with out_lock:
            sys.stdout.write(json_line(obj) + "\n")
            sys.stdout.flush()

    model = MonitorModel(emit=emit if args.json else None)
    client = TelemetryClient(zcfg, site, unit, on_state=model.on_state, on_event=model.on_event,
                             on_alive=model.on_alive, on_bad=model.on_bad, auth_key=auth_key_from_args(args))
    model.auth = client.auth_counters
    stop = threading.Event()
    prev = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    t_end = None if args.seconds is None else time.monotonic() + args.seconds
    try:
        if args.once:
            if not model.first_state.wait(args.timeout):
                emit({"type": "snapshot", "error": f"no state sample from {target} within {args.timeout} s",
                      "alive": model.alive})
                return 1
            model.status = client.query_status(2.0)
            emit(model.snapshot())
            return 0
        if args.json:
            next_snap = time.monotonic()
            next_status = time.monotonic()
            while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
                now = time.monotonic()
                if now >= next_status and model.alive:
                    model.status = client.query_status(1.0)
                    next_status = now + 5.0
                if now >= next_snap:
                    emit(model.snapshot())
                    next_snap = now + args.interval
                stop.wait(min(0.1, args.interval))
            snap = model.snapshot()
            snap["type"] = "summary"
            snap["alive_history"] = list(model.alive_changes)
            emit(snap)
            return 0
        from rich.live import Live
        next_status = 0.0
        with Live(render(model, target), refresh_per_second=4, screen=False) as live:
            while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
                now = time.monotonic()
                if now >= next_status and model.alive:
                    model.status = client.query_status(1.0)
                    next_status = now + 5.0
                live.update(render(model, target))
                stop.wait(0.25)
        return 0
    finally:
        for sig, h in prev.items():
            signal.signal(sig, h)
        client.close()
