"""`hoistctl plot FILE.mcap --out DIR`: PNG plots of a `hoistctl record` recording.

eta.png (eta with the +/-eta_max band), tensions.png (T1, T2), currents.png (commands and measured
coil currents), forces.png (Fd nominal / projected inside [Dmin, Dmax]) and interlock.png (interlock
state timeline with events and the intervals when the service was gone). The x axis is the receive
time since the first recorded message, so segments of a restarted service line up. Not RT-safe.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from io_adapters.telemetry.codec import STATE_FIELDS, decode_state

from controller.safety.interlock import STATE_NAMES


def read_recording(path: str | Path) -> dict:
    """{"state": {field: array}, "rx_s": array, "events": [(rx_s, dict)], "alive": [(rx_s, bool)]} from an
    MCAP file written by `hoistctl record`. ValueError if it is not one."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{path}: no such recording")
    rows, rx, events, alive = [], [], [], []
    try:
        with open(p, "rb") as f:
            reader = make_reader(f)
            for schema, channel, msg in reader.iter_messages(log_time_order=True):
                name = schema.name if schema is not None else ""
                if name == "hoist.v1.State":
                    st = decode_state(msg.data)
                    rows.append([st[k] for k in STATE_FIELDS])
                    rx.append(msg.log_time)
                elif name == "hoist.v1.Event":
                    events.append((msg.log_time, json.loads(msg.data)))
                elif name == "hoist.v1.Alive":
                    alive.append((msg.log_time, bool(json.loads(msg.data)["alive"])))
    except (McapError, OSError, EOFError) as exc:
        raise ValueError(f"{path}: not a readable MCAP recording: {exc}") from None
    t_first = min([x for x in rx[:1]] + [e[0] for e in events[:1]] + [a[0] for a in alive[:1]] or [0])
    arr = np.array(rows, dtype=float) if rows else np.zeros((0, len(STATE_FIELDS)))
    return {"state": {k: arr[:, i] for i, k in enumerate(STATE_FIELDS)},
            "rx_s": (np.array(rx, dtype=float) - t_first) / 1e9,
            "events": [((t - t_first) / 1e9, e) for t, e in events],
            "alive": [((t - t_first) / 1e9, a) for t, a in alive]}


def _gone_intervals(alive: list, t_end: float) -> list[tuple[float, float]]:
    out, start = [], None
    for t, a in alive:
        if not a and start is None:
            start = t
        elif a and start is not None:
            out.append((start, t))
            start = None
    if start is not None:
        out.append((start, t_end))
    return out


def plot_recording(path: str | Path, out_dir: str | Path) -> dict:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = read_recording(path)
    st, t = rec["state"], rec["rx_s"]
    if len(t) == 0:
        raise ValueError(f"{path}: the recording has no state samples to plot")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t_end = float(max([t[-1]] + [e[0] for e in rec["events"]] + [a[0] for a in rec["alive"]]))
    gone = _gone_intervals(rec["alive"], t_end)
    files = []

    def finish(fig, ax, name, ylabel, title):
        for a, b in gone:
            ax.axvspan(a, b, color="grey", alpha=0.25, lw=0)
        ax.set_xlabel("receive time since start of recording [s]")
        ax.set_ylabel(ylabel)
        ax.set_title(title + (" (grey: service gone)" if gone else ""))
        ax.grid(True, alpha=0.3)
        fig.tight_layout()
        f = out / name
        fig.savefig(f, dpi=110)
        plt.close(fig)
        files.append(str(f))

    em = float(np.nanmax(st["eta_max"])) if np.any(st["eta_max"] > 0) else 0.1
    fig, ax = plt.subplots(figsize=(10, 4))
    ax.axhspan(-em, em, color="tab:green", alpha=0.08, label=f"|eta| < {em:g}")
    ax.axhline(em, color="tab:red", lw=1, ls="--")
    ax.axhline(-em, color="tab:red", lw=1, ls="--")
    ax.plot(t, st["eta"], lw=0.8, label="eta")
    ax.plot(t, st["eta_tilde"], lw=0.8, alpha=0.7, label="eta_tilde")
    ax.legend(loc="upper right")
    finish(fig, ax, "eta.png", "eta [-]", "tension imbalance")

    fig, ax = plt.subplots(figsize=(10, 4))
    ax.plot(t, st["T1"] / 1e3, lw=0.8, label="T1")
    ax.plot(t, st["T2"] / 1e3, lw=0.8, label="T2")
    ax.legend(loc="upper right")
    finish(fig, ax, "tensions.png", "tension [kN]", "rope tensions")

    fig, ax = plt.subplots(figsize=(10, 4))
    for i, c in ((1, "tab:blue"), (2, "tab:orange")):
        ax.plot(t, st[f"I{i}_cmd"], lw=0.8, color=c, label=f"I{i} command")
        ax.plot(t, st[f"I{i}_meas"], lw=0.8, color=c, ls=":", label=f"I{i} measured")
    ax.legend(loc="upper right")
    finish(fig, ax, "currents.png", "coil current [A]", "MRD currents")

    fig, ax = plt.subplots(figsize=(10, 4))
    ax.fill_between(t, st["Dmin"] / 1e3, st["Dmax"] / 1e3, color="tab:green", alpha=0.15, step="post",
                    label="[Dmin, Dmax]")
    ax.plot(t, st["Fd_nom"] / 1e3, lw=0.8, label="Fd nominal")
    ax.plot(t, st["Fd_projected"] / 1e3, lw=0.8, label="Fd projected")
    ax.legend(loc="upper right")
    finish(fig, ax, "forces.png", "differential force [kN]", "damper force demand")

    fig, ax = plt.subplots(figsize=(10, 3.5))
    ax.step(t, st["interlock_state"], where="post", lw=1.2)
    ax.set_yticks(range(len(STATE_NAMES)), STATE_NAMES)
    ax.set_ylim(-0.5, len(STATE_NAMES) - 0.5)
    for te, e in rec["events"]:
        ax.axvline(te, color="tab:purple", lw=0.6, alpha=0.6)
        label = e.get("to", e.get("state"))  # tap "interlock" events / event-log "transition" records
        ax.annotate(str(e.get("kind")) + (f" {label}" if label is not None else ""), (te, len(STATE_NAMES) - 0.6),
                    rotation=90, fontsize=7, va="top")
    finish(fig, ax, "interlock.png", "interlock state", "interlock timeline (lines: events)")
    return {"out": str(out), "files": files, "samples": int(len(t)), "events": len(rec["events"]),
            "service_gone_intervals": len(gone)}
