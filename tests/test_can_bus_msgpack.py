"""msgpack is an optional dependency (the ``hil`` extra): opening a udp_multicast bus without it fails
with an error that says what to install, before python-can is asked for the bus; the other interfaces
do not need it."""
import sys

import can
import pytest

from io_adapters.can import bus as busmod
from io_adapters.can import open_bus


class _NullBus(can.BusABC):
    def __init__(self, channel=None, **kw):
        super().__init__(channel=channel)

    def send(self, msg, timeout=None):
        pass

    def _recv_internal(self, timeout):
        return None, False


@pytest.fixture
def constructed(monkeypatch):
    calls = []

    def fake_bus(**kw):
        calls.append(kw["interface"])
        return _NullBus(channel=kw["channel"])

    monkeypatch.setattr(busmod.can, "Bus", fake_bus)
    monkeypatch.setitem(sys.modules, "msgpack", None)   # what `import msgpack` sees when it is not installed
    return calls


def test_a_udp_multicast_bus_without_msgpack_fails_naming_the_hil_extra(constructed):
    with pytest.raises(can.CanInterfaceNotImplementedError, match=r"msgpack.*install the hil extra") as ei:
        open_bus("udp_multicast", "239.74.163.2")
    assert "hoist-tension-control[hil]" in str(ei.value)
    assert constructed == []


def test_the_virtual_and_socketcan_buses_open_without_msgpack(constructed):
    for interface, channel in (("virtual", "v0"), ("socketcan", "can0")):
        open_bus(interface, channel).shutdown()
    assert constructed == ["virtual", "socketcan"]


def test_a_udp_multicast_bus_opens_when_msgpack_is_installed(monkeypatch):
    pytest.importorskip("msgpack")
    calls = []
    monkeypatch.setattr(busmod.can, "Bus", lambda **kw: calls.append(kw) or _NullBus(channel=kw["channel"]))
    open_bus("udp_multicast", "239.74.163.2").shutdown()
    assert [kw["interface"] for kw in calls] == ["udp_multicast"]
