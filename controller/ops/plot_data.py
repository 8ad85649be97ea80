"""Data preparation of `hoistctl plot`: the trip-time axis, hoisting stages, min/max envelopes, interlock
marker labels and the figure footer. Pure numpy on recorded arrays; not RT-safe.

* Trip time: the service clock ``t`` of the State stream, continued across service restarts by the
  receive-time gap (a restarted service numbers ``t`` and ``seq`` from scratch), with 0 where the
  first acceleration starts (below), or else where the rope length ``l`` first changed by more than
  ``MOTION_EPS_M``.
* Stages (docs/method.md §6: trapezoidal speed profile): the hoisting speed is the rope-length change
  over a short window (robust to the quantised length on the bus); every stretch of motion is one trip,
  its constant-speed stage is where the speed is within ``PLATEAU_FRAC`` of that trip's peak, before it
  is acceleration and after it deceleration; the ramps are extended along their mean slope to zero
  and to the peak speed, so the boundaries of a trapezoidal profile come out exact.
* Envelope: per bin of the x axis the min and max (and mean) of a signal, so a 500 Hz bang-bang current
  is drawn as the band it fills instead of thousands of overdrawn vertical strokes.
"""
from __future__ import annotations

import datetime as _dt

import numpy as np

from controller.safety.interlock import REASON_NAMES, STATE_NAMES

__all__ = ["MOTION_EPS_M", "PLATEAU_FRAC", "STAGES", "service_runs", "trip_axis", "hoisting_speed", "stage_spans",
           "trip_time_and_stages", "envelope", "group_markers", "transition_markers", "event_label", "footer_text"]

MOTION_EPS_M = 1e-3        # rope-length change that counts as "the conveyance moves"
REST_FRAC = 0.02           # speed below this fraction of the peak: at rest
PLATEAU_FRAC = 0.02        # speed within this fraction of the trip's peak: constant-speed stage
MIN_SPEED = 0.05           # m/s: below this the hoist is at rest whatever the peak
STAGES = ("acceleration", "constant speed", "deceleration")


def service_runs(t: np.ndarray, seq: np.ndarray) -> list[tuple[int, int]]:
    """[(i0, i1)) index ranges of one service run each: a new run starts where ``seq`` or ``t`` goes
    backwards. Not RT-safe."""
    n = len(t)
    if n == 0:
        return []
    back = np.flatnonzero((np.diff(seq) <= 0) | (np.diff(t) < 0)) + 1
    edges = [0, *back.tolist(), n]
    return [(a, b) for a, b in zip(edges[:-1], edges[1:])]


def trip_axis(t: np.ndarray, rx_s: np.ndarray, seq: np.ndarray, l: np.ndarray) -> np.ndarray:
    """Trip time [s] per sample: ``t`` made continuous across service runs (later runs placed after the
    previous by the receive-time gap), 0 at the last sample before the rope length first changes by
    more than MOTION_EPS_M (at the first sample if it never does, or was moving already). Not RT-safe."""
    x = np.asarray(t, dtype=float).copy()
    runs = service_runs(t, seq)
    for (a0, a1), (b0, b1) in zip(runs[:-1], runs[1:]):
        # shift run b so that its first sample follows run a's last by the receive-time gap
        x[b0:b1] += (x[a1 - 1] + (rx_s[b0] - rx_s[a1 - 1])) - x[b0]
    if len(x) == 0:
        return x
    moved = np.flatnonzero(np.abs(np.asarray(l, dtype=float) - l[0]) > MOTION_EPS_M)
    i0 = max(int(moved[0]) - 1, 0) if len(moved) else 0
    return x - x[i0]


def hoisting_speed(x: np.ndarray, l: np.ndarray, window_s: float = 0.5) -> np.ndarray:
    """|dl/dt| [m/s] as the rope-length change over ``window_s`` centred on each sample (x increasing). Not RT-safe."""
    if len(x) < 2:
        return np.zeros(len(x))
    h = window_s / 2.0
    lo = np.clip(x - h, x[0], x[-1])
    hi = np.clip(x + h, x[0], x[-1])
    span = np.where(hi > lo, hi - lo, np.inf)
    return np.abs(np.interp(hi, x, l) - np.interp(lo, x, l)) / span


def stage_spans(x: np.ndarray, l: np.ndarray, window_s: float = 0.5) -> list[tuple[float, float, str]]:
    """[(x_start, x_end, stage)] with stage in STAGES, in time order, for every trip in the data. Not RT-safe."""
    speed = hoisting_speed(np.asarray(x, float), np.asarray(l, float), window_s)
    if len(speed) == 0 or speed.max() < MIN_SPEED:
        return []
    moving = speed > max(MIN_SPEED, REST_FRAC * speed.max())
    edges = np.diff(np.concatenate([[0], moving.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    spans = []
    for i0, i1 in zip(starts, ends):
        seg = speed[i0:i1 + 1]
        vp = seg.max()
        plateau = np.flatnonzero(seg >= (1.0 - PLATEAU_FRAC) * vp)
        j0, j1 = i0 + plateau[0], i0 + plateau[-1]
        # the thresholds cut each ramp short by REST_FRAC / PLATEAU_FRAC of its duration (more where the
        # speed window rounds the corners): fit each ramp through its 25 % and 75 % of peak speed and
        # extend it to 0 and to the peak (exact for a trapezoid whose ramps outlast the window)
        rise, fall = seg[:j0 - i0 + 1], seg[j1 - i0:]
        u25, u75 = (i0 + np.flatnonzero(rise >= f * vp)[0] for f in (0.25, 0.75))
        d75, d25 = (j1 + np.flatnonzero(fall >= f * vp)[-1] for f in (0.75, 0.25))
        t = [*_ramp(x, speed, u25, u75, vp), *_ramp(x, speed, d25, d75, vp)[::-1]]
        t = np.maximum.accumulate(t)   # may reach beyond the data: a trip already under way when it starts
        for a, b, name in zip(t[:-1], t[1:], STAGES):
            if b > a:
                spans.append((float(a), float(b), name))
    return spans


def _ramp(x: np.ndarray, speed: np.ndarray, i_low: int, i_high: int, vp: float) -> tuple[float, float]:
    """(x at speed 0, x at speed vp) of the straight line through samples i_low (slower) and i_high."""
    dv = speed[i_high] - speed[i_low]
    if dv <= 0:
        return float(x[i_low]), float(x[i_high])
    k = (x[i_high] - x[i_low]) / dv            # dx per unit speed (negative on a deceleration)
    return float(x[i_low] - speed[i_low] * k), float(x[i_high] + (vp - speed[i_high]) * k)


def trip_time_and_stages(t: np.ndarray, rx_s: np.ndarray, seq: np.ndarray, l: np.ndarray,
                         window_s: float = 0.5) -> tuple[np.ndarray, list[tuple[float, float, str]]]:
    """(trip time per sample, stage spans on it): ``trip_axis`` with its 0 moved to the start of the
    first acceleration stage (its ramp extended to speed 0) when there is one. Not RT-safe."""
    x = trip_axis(t, rx_s, seq, l)
    spans = stage_spans(x, l, window_s)
    if not spans:
        return x, spans
    x0 = spans[0][0]
    return x - x0, [(a - x0, b - x0, name) for a, b, name in spans]


def envelope(x: np.ndarray, y: np.ndarray, bins: int = 800) -> dict[str, np.ndarray]:
    """{"x", "min", "max", "mean"} of ``y`` in ``bins`` equal bins of ``x`` (bin centres; NaN where a
    bin is empty, so gaps stay gaps). Fewer than 2 * bins samples: the samples themselves. Not RT-safe."""
    x = np.asarray(x, float)
    y = np.asarray(y, float)
    if len(x) <= 2 * bins:
        return {"x": x, "min": y, "max": y, "mean": y}
    edges = np.linspace(x[0], x[-1], bins + 1)
    k = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, bins - 1)
    count = np.bincount(k, minlength=bins)
    out_min = np.full(bins, np.inf)
    out_max = np.full(bins, -np.inf)
    np.minimum.at(out_min, k, y)
    np.maximum.at(out_max, k, y)
    mean = np.bincount(k, weights=y, minlength=bins) / np.maximum(count, 1)
    empty = count == 0
    for a in (out_min, out_max, mean):
        a[empty] = np.nan
    return {"x": 0.5 * (edges[:-1] + edges[1:]), "min": out_min, "max": out_max, "mean": mean}


def _reason_name(code: int) -> str:
    return REASON_NAMES[code] if 0 <= code < len(REASON_NAMES) else f"reason {code}"


def transition_markers(x: np.ndarray, state: np.ndarray, reason: np.ndarray) -> list[tuple[float, str]]:
    """[(x, "TRIP: eta_limit")] wherever the interlock state or reason changes (and at the first sample
    if it is not OK); a return to OK without a reason reads "OK". Not RT-safe."""
    s = np.asarray(state).astype(int)
    r = np.asarray(reason).astype(int)
    if len(s) == 0:
        return []
    idx = np.flatnonzero((np.diff(s) != 0) | (np.diff(r) != 0)) + 1
    if s[0] != 0 or r[0] != 0:
        idx = np.concatenate([[0], idx])
    out = []
    for i in idx:
        name = STATE_NAMES[s[i]] if 0 <= s[i] < len(STATE_NAMES) else f"state {s[i]}"
        out.append((float(x[i]), name if r[i] == 0 else f"{name}: {_reason_name(int(r[i]))}"))
    return out


def group_markers(markers: list[tuple[float, str]], min_gap: float, max_labels: int = 3) -> list[tuple[float, str]]:
    """Markers closer than ``min_gap`` to the previous one share one label at the first one's x:
    "A -> B -> C" (at most ``max_labels`` names, then "(+n)"), so labels never print over each other. Not RT-safe."""
    groups: list[list] = []
    for xm, text in markers:
        if groups and xm - groups[-1][-1][0] < min_gap:
            groups[-1].append((xm, text))
        else:
            groups.append([(xm, text)])
    out = []
    for g in groups:
        names = [t for _, t in g]
        more = f" (+{len(names) - max_labels})" if len(names) > max_labels else ""
        out.append((g[0][0], " -> ".join(names[:max_labels]) + more))
    return out


def event_label(ev: dict) -> str:
    """Short label of a telemetry event: kind, the state it leads to and the reason when it has them
    (the tap's ``interlock`` events carry ``to``, event-log records carry ``state``). Not RT-safe."""
    parts = [str(ev.get("kind", "event"))]
    to = ev.get("to", ev.get("state"))
    if to is not None:
        parts.append(str(to))
    reason = ev.get("reason")
    if reason not in (None, "", "none"):
        parts.append(f"({reason})")
    return " ".join(parts)


def footer_text(meta: dict, events: list[dict], status: list[dict], first_rx_ns: int | None) -> str:
    """"site S | unit U | recorded <UTC date> | config hash H": from the recording's metadata, the
    status documents and the event records (``config_hash``); "not recorded" where none says it. Not RT-safe."""
    site = meta.get("site") or next((s.get("site") for s in status if s.get("site")), None)
    unit = meta.get("unit") or next((s.get("unit") for s in status if s.get("unit")), None)
    started = meta.get("started_unix_s")
    try:
        when = float(started) if started is not None else (first_rx_ns / 1e9 if first_rx_ns else None)
    except ValueError:
        when = None
    date = (_dt.datetime.fromtimestamp(when, _dt.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
            if when is not None else None)
    hashes = [s.get("app", {}).get("config_hash") for s in status] + [e.get("config_hash") for e in events]
    chash = next((h for h in hashes if h), None)
    return " | ".join(f"{k} {v if v else 'not recorded'}" for k, v in
                      (("site", site), ("unit", unit), ("recorded", date), ("config hash", chash)))
