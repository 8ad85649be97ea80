"""`hoistctl plot FILE.mcap --out DIR`: PNG plots of a `hoistctl record` recording.

eta.png (eta with the +/-eta_max band), tensions.png (T1, T2), currents.png (per coil: command and
measured current), forces.png (Fd nominal / projected inside [Dmin, Dmax]) and interlock.png (state
timeline, transitions labelled with the reason, events). Every figure: x = trip time (controller clock,
0 where the conveyance starts moving; controller/ops/plot_data.py), the rope length l (depth) on the top
axis, the hoisting stages shaded, grey where the service was gone, interlock transitions as vertical
lines, and a footer with site, unit, recording date and configuration hash. Dense signals are drawn
as a min/max envelope per pixel-sized bin with the bin mean. Not RT-safe.
"""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from io_adapters.telemetry.codec import STATE_FIELDS, decode_state

from controller.ops import plot_data as pdata
from controller.safety.interlock import STATE_NAMES

STAGE_COLOURS = {"acceleration": "#fdd9b5", "constant speed": "#d5ecd4", "deceleration": "#d6e4f5"}
STATE_COLOURS = ("tab:green", "tab:orange", "tab:red", "darkred", "tab:gray")   # OK WARN TRIP FAULT STARTUP
MAX_LABELS = 14
LABEL_GAP = 0.02      # fraction of the x range: closer markers share one label
BINS = 400            # envelope bins across the width (~3 px each at the figure size and dpi below)
LEGEND = {"loc": "upper left", "bbox_to_anchor": (1.005, 1.0), "fontsize": 8, "borderaxespad": 0}


def read_recording(path: str | Path) -> dict:
    """{"state": {field: array}, "rx_s": array, "events": [(rx_s, dict)], "alive": [(rx_s, bool)],
    "status": [dict], "meta": {str: str}, "rx0_ns": int | None} from an MCAP file written by
    `hoistctl record` (rx_s = receive time since the first message). ValueError if it is not one. Not RT-safe."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    p = Path(path)
    if not p.is_file():
        raise ValueError(f"{path}: no such recording")
    rows, rx, events, alive, status, meta = [], [], [], [], [], {}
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
                elif name == "hoist.v1.Status":
                    status.append(json.loads(msg.data))
            f.seek(0)
            for rec in make_reader(f).iter_metadata():
                if rec.name == "hoist":
                    meta.update(rec.metadata)
    except (McapError, OSError, EOFError) as exc:
        raise ValueError(f"{path}: not a readable MCAP recording: {exc}") from None
    firsts = [x for x in rx[:1]] + [e[0] for e in events[:1]] + [a[0] for a in alive[:1]]
    t_first = min(firsts) if firsts else 0
    arr = np.array(rows, dtype=float) if rows else np.zeros((0, len(STATE_FIELDS)))
    return {"state": {k: arr[:, i] for i, k in enumerate(STATE_FIELDS)},
            "rx_s": (np.array(rx, dtype=float) - t_first) / 1e9,
            "events": [((t - t_first) / 1e9, e) for t, e in events],
            "alive": [((t - t_first) / 1e9, a) for t, a in alive],
            "status": status, "meta": meta, "rx0_ns": t_first if firsts else None}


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


def prepare(rec: dict) -> dict:
    """Everything the figures draw, on the trip-time axis: x, l, stage spans, service-gone spans,
    interlock transition markers, events as (x, label), the footer text. Not RT-safe."""
    st, rx = rec["state"], rec["rx_s"]
    x, stages = pdata.trip_time_and_stages(st["t"], rx, st["seq"], st["l"])

    def at(rx_s: float) -> float:   # receive time -> trip time
        return float(np.interp(rx_s, rx, x))

    rx_end = float(max([rx[-1]] + [e[0] for e in rec["events"]] + [a[0] for a in rec["alive"]]))
    gone = [(at(a), at(b) if b <= rx[-1] else x[-1] + (b - rx[-1]))
            for a, b in _gone_intervals(rec["alive"], rx_end)]
    return {"x": x, "l": st["l"], "stages": stages, "gone": gone,
            "markers": pdata.transition_markers(x, st["interlock_state"], st["interlock_reason"]),
            "states": st["interlock_state"].astype(int),
            "events": [(at(t), pdata.event_label(e)) for t, e in rec["events"]],
            "footer": pdata.footer_text(rec["meta"], [e for _, e in rec["events"]], rec["status"], rec["rx0_ns"])}


def _signal(ax, x, y, colour, label, scale=1.0, ls="-"):
    env = pdata.envelope(x, np.asarray(y, float) / scale, BINS)
    if len(env["x"]) < len(x):     # decimated: band of the bin's min..max and its mean
        ax.fill_between(env["x"], env["min"], env["max"], color=colour, alpha=0.25, lw=0,
                        label=f"{label}: min..max")
        ax.plot(env["x"], env["mean"], color=colour, lw=1.0, ls=ls, label=f"{label}: mean")
    else:
        ax.plot(env["x"], env["mean"], color=colour, lw=1.0, ls=ls, label=label)


def _labels(ax, items, y0: float, dy: float, colour) -> None:
    """Horizontal labels at their x, in three staggered rows from axes height y0 (step dy), on a white
    backing; right-aligned in the last fifth of the axis so they stay inside."""
    x0, x1 = ax.get_xlim()
    for k, (xm, text) in enumerate(items):
        right = xm > x0 + 0.8 * (x1 - x0)
        ax.text(xm, y0 + dy * (k % 3), (text + " ") if right else (" " + text), transform=ax.get_xaxis_transform(),
                fontsize=7, ha="right" if right else "left", va="center", color=colour(text), zorder=5,
                bbox={"boxstyle": "round,pad=0.15", "fc": "white", "ec": "none", "alpha": 0.65})


def _state_colour(label: str) -> str:
    state = label.split(":")[0]
    return STATE_COLOURS[STATE_NAMES.index(state)] if state in STATE_NAMES else "black"


def _decorate(ax, prep, label_markers: bool, depth_axis: bool = True, xlabel: bool = True) -> None:
    x = prep["x"]
    ax.set_xlim(x[0], x[-1] if x[-1] > x[0] else x[0] + 1.0)
    x0, x1 = ax.get_xlim()
    for a, b, name in prep["stages"]:
        ax.axvspan(a, b, color=STAGE_COLOURS[name], alpha=0.6, lw=0, zorder=0)
        if b - a > 0.06 * (x1 - x0):
            ax.text(0.5 * (a + b), 0.98, name, transform=ax.get_xaxis_transform(), ha="center", va="top",
                    fontsize=7, color="dimgray")
    for a, b in prep["gone"]:
        ax.axvspan(a, b, facecolor="none", edgecolor="grey", hatch="//", lw=0, zorder=0.5)
        if b - a > LABEL_GAP * (x1 - x0):
            ax.text(0.5 * (a + b), 0.5, "service gone", transform=ax.get_xaxis_transform(), ha="center",
                    rotation=90, fontsize=7, color="grey")
    for xm, text in prep["markers"]:
        ax.axvline(xm, color=_state_colour(text), lw=0.8, alpha=0.8)
    if label_markers:
        groups = pdata.group_markers(prep["markers"], LABEL_GAP * (x1 - x0))[:MAX_LABELS]
        _labels(ax, groups, 0.06, 0.1, lambda text: _state_colour(text.split(" -> ")[-1]))
    if xlabel:
        ax.set_xlabel("trip time [s] (0: conveyance starts moving)")
    ax.grid(True, alpha=0.3)
    if not depth_axis:
        return
    top = ax.twiny()
    top.set_xlim(ax.get_xlim())
    ticks = [t for t in ax.get_xticks() if x0 <= t <= x1]
    depth = [float(np.interp(t, x, prep["l"])) for t in ticks]
    span = max(depth) - min(depth) if depth else 0.0
    # as many decimals as tell neighbouring ticks apart (a few seconds of a trip move the rope < 10 m)
    digits = 0 if span >= 20 else 1 if span >= 2 else 2
    top.set_xticks(ticks, [f"{d:.{digits}f}" for d in depth], fontsize=8)
    top.set_xlabel("rope length l (depth) [m]", fontsize=8)


def _save(fig, prep, out: Path, name: str, files: list) -> None:
    fig.text(0.01, 0.008, prep["footer"], fontsize=7, color="dimgray", ha="left", va="bottom")
    fig.tight_layout(rect=(0, 0.035, 1, 1))   # leaves the footer its strip
    f = out / name
    fig.savefig(f, dpi=110)
    files.append(str(f))


def _finish(fig, ax, prep, out: Path, name: str, files: list, ylabel: str, title: str, *,
            label_markers: bool, legend: bool = True) -> None:
    """Label, decorate and save a one-panel figure."""
    ax.set_ylabel(ylabel)
    if legend:
        ax.legend(**LEGEND)
    ax.set_title(title)
    _decorate(ax, prep, label_markers=label_markers)
    _save(fig, prep, out, name, files)


def plot_recording(path: str | Path, out_dir: str | Path) -> dict:
    """Write the five PNGs of the recording at ``path`` into ``out_dir``; returns {"out", "files",
    "samples", "events", "service_gone_intervals", "stages", "interlock_transitions"}. ValueError for a
    file that is not a recording or has no state samples. Not RT-safe."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rec = read_recording(path)
    st = rec["state"]
    if len(rec["rx_s"]) == 0:
        raise ValueError(f"{path}: the recording has no state samples to plot")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    prep = prepare(rec)
    x = prep["x"]
    files: list[str] = []

    em = float(np.nanmax(st["eta_max"])) if np.any(st["eta_max"] > 0) else 0.1
    fig, ax = plt.subplots(figsize=(12, 4.5))
    ax.axhline(em, color="tab:red", lw=1, ls="--", label=f"±eta_max = ±{em:g}")
    ax.axhline(-em, color="tab:red", lw=1, ls="--")
    _signal(ax, x, st["eta"], "tab:blue", "eta")
    _signal(ax, x, st["eta_tilde"], "tab:gray", "eta_tilde")
    ax.set_ylim(-1.25 * em, 1.25 * em)
    _finish(fig, ax, prep, out, "eta.png", files, "eta [-]", "tension imbalance eta = (T1 - T2) / (T1 + T2)",
            label_markers=True)

    fig, ax = plt.subplots(figsize=(12, 4.5))
    _signal(ax, x, st["T1"], "tab:blue", "T1", 1e3)
    _signal(ax, x, st["T2"], "tab:orange", "T2", 1e3)
    _finish(fig, ax, prep, out, "tensions.png", files, "tension [kN]", "rope tensions", label_markers=False)

    fig, axes = plt.subplots(2, 1, figsize=(12, 6.5), sharex=True)
    for i, ax in zip((1, 2), axes):
        _signal(ax, x, st[f"I{i}_cmd"], "tab:blue", f"I{i} command")
        _signal(ax, x, st[f"I{i}_meas"], "tab:red", f"I{i} measured")  # not orange: the acceleration shading
        ax.set_ylabel(f"coil {i} current [A]")
        ax.legend(**LEGEND)
        _decorate(ax, prep, label_markers=False, depth_axis=i == 1, xlabel=i == 2)
    axes[0].set_title("MRD coil currents: command and measurement")
    _save(fig, prep, out, "currents.png", files)

    fig, ax = plt.subplots(figsize=(12, 4.5))
    dmin, dmax = pdata.envelope(x, st["Dmin"] / 1e3, BINS), pdata.envelope(x, st["Dmax"] / 1e3, BINS)
    ax.fill_between(dmin["x"], dmin["min"], dmax["max"], color="tab:purple", alpha=0.08, lw=0)
    ax.plot(dmin["x"], dmin["min"], color="tab:purple", lw=1.0, label="attainable [Dmin, Dmax]")
    ax.plot(dmax["x"], dmax["max"], color="tab:purple", lw=1.0)
    _signal(ax, x, st["Fd_nom"], "tab:blue", "Fd nominal", 1e3)
    _signal(ax, x, st["Fd_projected"], "tab:red", "Fd projected", 1e3, ls="--")
    _finish(fig, ax, prep, out, "forces.png", files, "differential force [kN]", "damper force demand",
            label_markers=False)

    fig, ax = plt.subplots(figsize=(12, 4))
    ch = np.flatnonzero(np.diff(prep["states"]) != 0) + 1
    idx = np.concatenate([[0], ch, [len(x) - 1]])
    ax.step(x[idx], prep["states"][idx], where="post", lw=1.5, color="black", label="interlock state")
    ax.set_yticks(range(len(STATE_NAMES)), STATE_NAMES)
    ax.set_ylim(-0.5, len(STATE_NAMES) - 0.5)
    for xe, _ in prep["events"]:
        ax.axvline(xe, color="tab:purple", lw=0.6, ls=":", alpha=0.8)
    span = max(x[-1] - x[0], 1e-9)
    _labels(ax, pdata.group_markers(prep["events"], LABEL_GAP * span)[:MAX_LABELS], 0.93, -0.1,
            lambda text: "tab:purple")
    _finish(fig, ax, prep, out, "interlock.png", files, "interlock state",
            "interlock timeline (solid lines, labels below: transitions; dotted, labels above: events)",
            label_markers=True, legend=False)
    plt.close("all")
    return {"out": str(out), "files": files, "samples": int(len(x)), "events": len(rec["events"]),
            "service_gone_intervals": len(prep["gone"]), "stages": len(prep["stages"]),
            "interlock_transitions": len(prep["markers"])}
