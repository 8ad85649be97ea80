"""One instance per hoist, and the operator tools follow it across restarts: a monitor or recorder
(TelemetryClient with the tools' connect retry) sees the service's liveliness and events again when the
service comes back on its port; a second service on the taken port is refused at start
(tests/test_hostile_loader.py)."""
from __future__ import annotations

import queue

import pytest

from io_adapters.telemetry import TelemetryPublisher, zenoh_config

from controller.ops.telemetry_client import TelemetryClient, tool_reconnect
from tests.telemetry_helpers import free_port

pytestmark = pytest.mark.hostile

TIMEOUT = 30.0


def _next(q: queue.Queue, want):
    while True:
        item = q.get(timeout=TIMEOUT)
        if item == want:
            return


def test_the_tools_client_picks_up_a_service_that_stopped_and_came_back_on_its_port():
    ep = f"tcp/127.0.0.1:{free_port()}"
    seen: queue.Queue = queue.Queue()
    pub = TelemetryPublisher("site", "unit", zenoh_config("peer", listen=[ep]))
    client = TelemetryClient(tool_reconnect(zenoh_config("peer", connect=[ep])), "site", "unit",
                             on_alive=lambda alive, _rx: seen.put(("alive", alive)),
                             on_event=lambda ev, _b, _rx: seen.put(("event", ev.get("kind"))))
    try:
        _next(seen, ("alive", True))
        assert pub.wait_for_subscriber(TIMEOUT, channel="events")
        pub.event("first_run", 0.0)
        _next(seen, ("event", "first_run"))
        pub.close()                                   # the service stops
        _next(seen, ("alive", False))
        pub = TelemetryPublisher("site", "unit", zenoh_config("peer", listen=[ep]))   # and comes back
        _next(seen, ("alive", True))
        assert pub.wait_for_subscriber(TIMEOUT, channel="events")
        pub.event("second_run", 0.0)
        _next(seen, ("event", "second_run"))
    finally:
        client.close()
        pub.close()
