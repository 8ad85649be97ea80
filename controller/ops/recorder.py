"""`hoistctl record`: record one hoist unit's telemetry to an MCAP file that Foxglove opens as is.

Channels (topic = the Zenoh key expression):

* ``.../telemetry/state``  message encoding ``protobuf``, schema ``hoist.v1.State`` (a serialized
  FileDescriptorSet of config/hoist_state.proto is embedded); the payload bytes are stored exactly as
  received.
* ``.../telemetry/events`` message encoding ``json``, schema ``hoist.v1.Event`` (JSON Schema).
* ``.../telemetry/alive``  message encoding ``json``, schema ``hoist.v1.Alive`` (JSON Schema):
  ``{"alive": true|false}`` whenever the service's liveliness token appears or disappears.

log_time = receive time (ns since the epoch); the MCAP ``sequence`` of a state message is its ``seq``
(mod 2^32). Zenoh callbacks only enqueue; this thread writes. The file is finished (summary, index)
on ``--seconds`` expiry, SIGINT or SIGTERM. The recorder survives the service restarting: the
subscriptions stay, a ``alive`` record marks the gap, ``seq`` restarting at 0 opens a new segment in
the printed summary. Not RT-safe.
"""
from __future__ import annotations

import json
import queue
import signal
import sys
import threading
import time
from pathlib import Path

from io_adapters.telemetry.schema import STATE_MESSAGE, file_descriptor_set

from controller.ops.telemetry_client import (SeqTracker, TelemetryClient, auth_key_from_args, client_config_from_args,
                                             json_line)

EVENT_JSON_SCHEMA = {
    "title": "hoist.v1.Event", "type": "object",
    "properties": {"schema": {"type": "string"}, "v": {"type": "integer"}, "seq": {"type": "integer"},
                   "t": {"type": "number", "description": "controller time [s]"}, "kind": {"type": "string"}},
    "required": ["schema", "seq", "t", "kind"], "additionalProperties": True,
}
ALIVE_JSON_SCHEMA = {"title": "hoist.v1.Alive", "type": "object",
                     "properties": {"alive": {"type": "boolean"}}, "required": ["alive"]}


class McapSink:
    """Owns the MCAP writer (one thread only)."""

    def __init__(self, path: Path, client: TelemetryClient, meta: dict) -> None:
        from mcap.writer import Writer

        self.path = path
        self._f = open(path, "wb")
        self.w = Writer(self._f)
        self.w.start(profile="", library="hoistctl-record")
        sid = self.w.register_schema(STATE_MESSAGE, "protobuf", file_descriptor_set())
        self.ch_state = self.w.register_channel(client.key_state, "protobuf", sid)
        eid = self.w.register_schema("hoist.v1.Event", "jsonschema", json.dumps(EVENT_JSON_SCHEMA).encode())
        self.ch_events = self.w.register_channel(client.key_events, "json", eid)
        aid = self.w.register_schema("hoist.v1.Alive", "jsonschema", json.dumps(ALIVE_JSON_SCHEMA).encode())
        self.ch_alive = self.w.register_channel(client.key_alive, "json", aid)
        self.w.add_metadata("hoist", {k: str(v) for k, v in meta.items()})
        self.messages = 0

    def write(self, item: tuple) -> None:
        kind, rx, data, seq = item
        ch = {"state": self.ch_state, "event": self.ch_events, "alive": self.ch_alive}[kind]
        self.w.add_message(ch, log_time=rx, data=data, publish_time=rx, sequence=seq & 0xFFFFFFFF)
        self.messages += 1

    def close(self) -> None:
        self.w.finish()
        self._f.close()


def run_record(args) -> int:
    out = Path(args.out)
    if out.suffix != ".mcap":
        raise ValueError(f"--out {args.out!r}: expected a .mcap file name")
    if args.seconds is not None and not args.seconds > 0:
        raise ValueError(f"--seconds = {args.seconds}: must be > 0")
    out.parent.mkdir(parents=True, exist_ok=True)
    zcfg, site, unit = client_config_from_args(args)
    key = auth_key_from_args(args)
    q: queue.SimpleQueue = queue.SimpleQueue()
    tracker = SeqTracker()
    alive_hist: list[dict] = []
    counts = {"events": 0, "bad_payloads": 0}

    def on_state(st, data, rx):
        q.put(("state", rx, data, int(st["seq"])))

    def on_event(ev, data, rx):
        q.put(("event", rx, data, int(ev.get("seq", 0))))

    def on_alive(alive, rx):
        q.put(("alive", rx, json.dumps({"alive": alive}).encode(), 0))

    def on_bad(kind, err):
        counts["bad_payloads"] += 1

    client = TelemetryClient(zcfg, site, unit, on_state=on_state, on_event=on_event, on_alive=on_alive, on_bad=on_bad,
                             auth_key=key)
    sink = McapSink(out, client, {"site": site, "unit": unit, "connect": ",".join(args.connect or []),
                                  "started_unix_s": f"{time.time():.3f}", "tool": "hoistctl record",
                                  "authenticated": str(key is not None).lower()})
    stop = threading.Event()
    prev = {sig: signal.signal(sig, lambda *_: stop.set()) for sig in (signal.SIGINT, signal.SIGTERM)}
    t0 = time.monotonic()
    t_end = None if args.seconds is None else t0 + args.seconds
    if not args.quiet:
        print(f"hoistctl record: {site}/{unit} -> {out} ({'until Ctrl-C' if t_end is None else f'{args.seconds:g} s'})",
              file=sys.stderr)

    def handle(item):
        sink.write(item)
        if item[0] == "state":
            tracker.add(item[3])
        elif item[0] == "event":
            counts["events"] += 1
        else:
            alive_hist.append({"alive": json.loads(item[2])["alive"], "rx_ns": item[1]})
            if not args.quiet:
                print(f"hoistctl record: service {'up' if alive_hist[-1]['alive'] else 'GONE'}", file=sys.stderr)
    try:
        while not stop.is_set() and (t_end is None or time.monotonic() < t_end):
            try:
                item = q.get(timeout=0.1)
            except queue.Empty:
                continue
            handle(item)
    finally:
        for sig, h in prev.items():
            signal.signal(sig, h)
        client.close()
        while True:           # what arrived before the session closed
            try:
                handle(q.get_nowait())
            except queue.Empty:
                break
        sink.close()
    summary = {"out": str(out), "seconds": time.monotonic() - t0, "messages": sink.messages,
               "state": tracker.as_dict(), "events": counts["events"], "bad_payloads": counts["bad_payloads"],
               "alive_history": alive_hist, **client.auth_counters()}
    print(json_line(summary))
    return 0
