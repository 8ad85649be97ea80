"""The Foxglove layout of one hoist unit (config/foxglove-layout.json is the one of config/hoist.toml's
site/unit).

Panels: eta with the +/-eta_max band, rope tensions, coil currents (command and measured), damper force
demand inside [Dmin, Dmax], the interlock timeline (state, reason, service alive) and the event list.
Every series reads a channel that both ``hoistctl foxglove`` (live) and ``hoistctl record`` (MCAP) have,
on receive time, so the layout works for live data and recordings alike. Topic names contain ``@``, so
message paths quote them (``"hoist/@v1/<site>/<unit>/telemetry/state".eta``). Built with foxglove-sdk's
``foxglove.layouts``; not RT-safe.
"""
from __future__ import annotations

import json
import re
from pathlib import Path

from io_adapters.telemetry import key_prefix

__all__ = ["LAYOUT_PATH", "build_layout", "layout_json", "referenced_topics", "message_path"]

LAYOUT_PATH = Path(__file__).resolve().parents[2] / "config" / "foxglove-layout.json"
_QUOTED_TOPIC = re.compile(r'^"((?:[^"\\]|\\.)*)"')


def message_path(topic: str, field: str) -> str:
    """``"<topic>".<field>``: the topic quoted, as Foxglove needs for names outside [A-Za-z0-9_/-]. Not RT-safe."""
    return '"' + topic.replace("\\", "\\\\").replace('"', '\\"') + '".' + field


def build_layout(site: str, unit: str):
    """``foxglove.layouts.Layout`` for the unit's telemetry topics. Not RT-safe."""
    import foxglove.layouts as fl

    prefix = key_prefix(site, unit)
    state, events, alive = f"{prefix}/state", f"{prefix}/events", f"{prefix}/alive"

    def s(field, label, color=None, style=None):
        return fl.PlotSeries(value=message_path(state, field), label=label, color=color, line_style=style,
                             timestamp_method="receiveTime", enabled=True)

    def plot(title, ylabel, series):
        return fl.PlotPanel(title=title, config=fl.PlotConfig(
            paths=series, y_axis_label=ylabel, show_legend=True, legend_display="floating",
            is_synced=True, time_window_mode="automatic", x_axis_val="timestamp"))

    eta = plot("eta with the +/-eta_max band", "eta [-]", [
        s("eta", "eta", "#1f77b4"), s("eta_tilde", "eta_tilde", "#7f7f7f"),
        s("eta_max", "+eta_max", "#d62728", "dashed"), s("eta_max.@negative", "-eta_max", "#d62728", "dashed")])
    tensions = plot("rope tensions", "tension [N]", [s("T1", "T1", "#1f77b4"), s("T2", "T2", "#ff7f0e")])
    currents = plot("MRD coil currents", "current [A]", [
        s("I1_cmd", "I1 command", "#1f77b4"), s("I1_meas", "I1 measured", "#aec7e8", "dotted"),
        s("I2_cmd", "I2 command", "#ff7f0e"), s("I2_meas", "I2 measured", "#ffbb78", "dotted")])
    forces = plot("damper force demand in [Dmin, Dmax]", "force [N]", [
        s("Fd_nom", "Fd nominal", "#1f77b4"), s("Fd_projected", "Fd projected", "#2ca02c"),
        s("Dmin", "Dmin", "#d62728", "dashed"), s("Dmax", "Dmax", "#d62728", "dashed")])
    interlock = fl.StateTransitionsPanel(title="interlock timeline", config=fl.StateTransitionsConfig(
        is_synced=True, time_window_mode="automatic", show_legend=True, paths=[
            fl.StateTransitionsSeries(value=message_path(state, "interlock_state"), label="interlock state",
                                      timestamp_method="receiveTime"),
            fl.StateTransitionsSeries(value=message_path(state, "interlock_reason"), label="reason",
                                      timestamp_method="receiveTime"),
            fl.StateTransitionsSeries(value=message_path(alive, "alive"), label="service alive",
                                      timestamp_method="receiveTime")]))
    event_list = fl.RawMessagesPanel(title="latest event", config=fl.RawMessagesConfig(
        topic_path=f'"{events}"', expansion="all"))

    def split(direction, *items):
        return fl.SplitContainer(direction=direction, items=[fl.SplitItem(proportion=p, content=c)
                                                             for p, c in items])

    return fl.Layout(content=split("row",
                                   (3, split("column", (1, eta), (1, tensions), (1, currents), (1, forces))),
                                   (2, split("column", (2, interlock), (1, event_list)))))


def layout_json(site: str, unit: str) -> str:
    """The layout as the JSON text Foxglove imports (indented, one trailing newline). Not RT-safe."""
    return json.dumps(json.loads(build_layout(site, unit).to_json()), indent=2) + "\n"


def referenced_topics(layout: dict) -> set[str]:
    """Every topic a layout's message paths read (``value``, ``topicPath``, ... strings anywhere). Not RT-safe."""
    found: set[str] = set()

    def walk(v):
        if isinstance(v, dict):
            for k, x in v.items():
                if isinstance(x, str) and k in ("value", "topicPath", "path", "diffTopicPath"):
                    found.add(_topic_of(x))
                else:
                    walk(x)
        elif isinstance(v, list):
            for x in v:
                walk(x)
    walk(layout)
    return found


def _topic_of(path: str) -> str:
    m = _QUOTED_TOPIC.match(path)
    if m:
        return re.sub(r"\\(.)", r"\1", m.group(1))
    return re.split(r"[.{\[]", path, maxsplit=1)[0]
