"""Bus registry, ``open_bus`` and the ``CanBus`` wrapper: non-blocking send/receive, acceptance
filters, error-frame decoding and fault counters. No exception escapes ``send``/``poll``.

* Buses are always opened with explicit parameters and ``ignore_config=True`` (no ~/.canrc, no
  environment variables). Interfaces: ``socketcan`` (can0 on the hoist, vcan0 on a HIL bench),
  ``virtual`` (in-process tests), ``udp_multicast`` (registered; use it only inside a network namespace
  the test created: it needs ``msgpack``, the ``hil`` extra, and a multicast route).
* ``send`` calls ``bus.send(msg, timeout=0.0)``: for socketcan this is a zero-timeout ``select`` for
  writability, then one ``send``; a full transmit queue raises ``CanOperationError`` ("Transmit buffer
  full", or ENOBUFS), which is counted in ``tx_faults["buffer_full"]`` and returned as False.
* ``poll`` calls ``bus.recv(timeout=0.0)`` and returns the next accepted data frame or None. Error frames
  are consumed and decoded into counters on the way.
* Acceptance filters: for interfaces that filter in the kernel (socketcan) the IDs go to
  ``bus.set_filters`` (one exact 11-bit filter per ID; error frames are governed separately by
  CAN_RAW_ERR_FILTER, which python-can opens fully). For the others (virtual, udp_multicast) python-can
  would filter in software inside ``recv``, and that has two effects we do not want: error frames have
  no matching ID and would be dropped, and ``recv(timeout=0)`` returns None on the first non-matching
  frame even when matching frames are queued behind it. There the wrapper does the same check itself
  after ``recv`` (error frames pass, filtered frames are counted in ``rx_filtered``).
"""
from __future__ import annotations

import errno
from dataclasses import dataclass, field
from typing import Callable, Iterable, Mapping

import can

from io_adapters.can.inproc import InProcessBus
from io_adapters.states import BusState

__all__ = ["InterfaceSpec", "INTERFACES", "register_interface", "open_bus", "CanBus", "decode_error_frame",
           "ERR_CLASSES", "ERR_CRTL_BITS", "rtr_by_id"]

# linux/can/error.h: error class bits in the CAN ID of an error frame
CAN_ERR_TX_TIMEOUT = 0x001
CAN_ERR_LOSTARB = 0x002
CAN_ERR_CRTL = 0x004
CAN_ERR_PROT = 0x008
CAN_ERR_TRX = 0x010
CAN_ERR_ACK = 0x020
CAN_ERR_BUSOFF = 0x040
CAN_ERR_BUSERROR = 0x080
CAN_ERR_RESTARTED = 0x100
CAN_ERR_CNT = 0x200
ERR_CLASSES = ((CAN_ERR_TX_TIMEOUT, "tx_timeout"), (CAN_ERR_LOSTARB, "lost_arbitration"),
               (CAN_ERR_CRTL, "controller"), (CAN_ERR_PROT, "protocol"), (CAN_ERR_TRX, "transceiver"),
               (CAN_ERR_ACK, "no_ack"), (CAN_ERR_BUSOFF, "bus_off"), (CAN_ERR_BUSERROR, "bus_error"),
               (CAN_ERR_RESTARTED, "restarted"), (CAN_ERR_CNT, "error_counters"))
# data[1] of a CAN_ERR_CRTL frame
CAN_ERR_CRTL_RX_OVERFLOW = 0x01
CAN_ERR_CRTL_TX_OVERFLOW = 0x02
CAN_ERR_CRTL_RX_WARNING = 0x04
CAN_ERR_CRTL_TX_WARNING = 0x08
CAN_ERR_CRTL_RX_PASSIVE = 0x10
CAN_ERR_CRTL_TX_PASSIVE = 0x20
CAN_ERR_CRTL_ACTIVE = 0x40
ERR_CRTL_BITS = ((CAN_ERR_CRTL_RX_OVERFLOW, "rx_overflow"), (CAN_ERR_CRTL_TX_OVERFLOW, "tx_overflow"),
                 (CAN_ERR_CRTL_RX_WARNING, "rx_warning"), (CAN_ERR_CRTL_TX_WARNING, "tx_warning"),
                 (CAN_ERR_CRTL_RX_PASSIVE, "rx_passive"), (CAN_ERR_CRTL_TX_PASSIVE, "tx_passive"),
                 (CAN_ERR_CRTL_ACTIVE, "back_to_active"))
BUS_STATES = tuple(s.value for s in BusState)


@dataclass(frozen=True)
class InterfaceSpec:
    """How to open one python-can interface. ``kernel_filters``: acceptance filters go to the kernel via
    bus.set_filters; ``pass_bitrate``: the interface takes a ``bitrate`` argument (socketcan does not:
    the bitrate is a property of the netdevice, set with ip link / systemd-networkd)."""

    name: str
    kernel_filters: bool
    pass_bitrate: bool
    defaults: Mapping = field(default_factory=dict)
    note: str = ""
    factory: Callable | None = None     # opens the python-can bus (default: can.Bus(interface=name, ...))
    send_copies: bool = False           # send copies or serialises the frame: the sender may reuse its message


INTERFACES: dict[str, InterfaceSpec] = {}


def register_interface(spec: InterfaceSpec) -> None:
    INTERFACES[spec.name] = spec


register_interface(InterfaceSpec(
    "socketcan", kernel_filters=True, pass_bitrate=False, send_copies=True,
    defaults={"receive_own_messages": False, "local_loopback": True, "fd": False, "ignore_rx_error_frames": False},
    note="Linux SocketCAN: can0 on the hoist, vcan0 on a HIL bench; bitrate is set on the netdevice "
         "(ip link set can0 type can bitrate 1000000 restart-ms 100)"))
register_interface(InterfaceSpec(
    "virtual", kernel_filters=False, pass_bitrate=False, send_copies=True,
    defaults={"receive_own_messages": False, "rx_queue_size": 4096, "preserve_timestamps": False},
    note="python-can in-process bus (tests); a full receiver queue makes the sender's send fail"))
register_interface(InterfaceSpec(
    "udp_multicast", kernel_filters=False, pass_bitrate=False, send_copies=True,
    defaults={"port": 43113, "hop_limit": 1, "receive_own_messages": False, "fd": False},
    note="python-can UDP multicast (needs msgpack); only inside a network namespace the test created; "
         "channel = multicast group, e.g. 239.74.163.2"))
register_interface(InterfaceSpec(
    "inproc", kernel_filters=False, pass_bitrate=False,
    defaults={"receive_own_messages": False, "rx_queue_size": 4096, "preserve_timestamps": False},
    note="zero-copy in-process bus of the demo's harness (io_adapters/can/inproc.py); never the service's bus",
    factory=lambda channel, **kw: InProcessBus(channel, **kw)))


def open_bus(interface: str, channel, bitrate: int = 1_000_000, *, accept_ids: Iterable[int] | None = None,
             **kw) -> "CanBus":
    """Open a registered interface with explicit parameters (ignore_config=True) and wrap it.
    ``kw`` overrides the registry defaults (e.g. rx_queue_size for virtual). ``accept_ids``: acceptance
    filter IDs (can also be set later with CanBus.set_acceptance). Raises ValueError for an unknown
    interface, can.CanInterfaceNotImplementedError naming the ``hil`` extra when udp_multicast lacks
    msgpack; errors of python-can's constructor (no such device, ...) propagate (start-up, not RT)."""
    spec = INTERFACES.get(interface)
    if spec is None:
        raise ValueError(f"unknown CAN interface {interface!r} (registered: {', '.join(INTERFACES)})")
    if not (isinstance(bitrate, int) and bitrate > 0):
        raise ValueError(f"bitrate = {bitrate!r}: must be a positive integer [bit/s]")
    kwargs = dict(spec.defaults)
    kwargs.update(kw)
    if spec.pass_bitrate:
        kwargs["bitrate"] = bitrate
    if interface == "udp_multicast":
        _require_msgpack()
    if spec.factory is not None:
        raw = spec.factory(channel, **kwargs)
    else:
        raw = can.Bus(interface=interface, channel=channel, ignore_config=True, **kwargs)
    bus = CanBus(raw, interface=interface, channel=channel, bitrate=bitrate, kernel_filters=spec.kernel_filters,
                 send_copies=spec.send_copies)
    if accept_ids is not None:
        bus.set_acceptance(accept_ids)
    return bus


def _require_msgpack() -> None:
    """python-can's udp_multicast packs frames with msgpack, an optional dependency of this project
    (pyproject.toml extra ``hil``); say so instead of python-can's bare "msgpack not installed"."""
    try:
        import msgpack  # noqa: F401
    except ImportError:
        raise can.CanInterfaceNotImplementedError(
            "CAN interface 'udp_multicast' needs the msgpack package, which is not installed: "
            "install the hil extra (pip install 'hoist-tension-control[hil]')") from None


def decode_error_frame(msg) -> dict:
    """Decode a SocketCAN error frame (linux/can/error.h): {"classes": [...], "controller": [...],
    "protocol_type": int, "protocol_location": int, "transceiver": int, "tx_errors": int|None,
    "rx_errors": int|None, "state": BusState|None} (a BusState is a str). Never raises (missing bytes read as 0)."""
    cls = msg.arbitration_id if isinstance(getattr(msg, "arbitration_id", None), int) else 0
    data = bytes(msg.data or b"")[:8].ljust(8, b"\x00")
    classes = [name for bit, name in ERR_CLASSES if cls & bit]
    ctrl = [name for bit, name in ERR_CRTL_BITS if (cls & CAN_ERR_CRTL) and data[1] & bit]
    state = None
    if cls & CAN_ERR_BUSOFF:
        state = BusState.BUS_OFF
    elif cls & CAN_ERR_RESTARTED:
        state = BusState.ERROR_ACTIVE
    elif cls & CAN_ERR_CRTL:
        if data[1] & (CAN_ERR_CRTL_RX_PASSIVE | CAN_ERR_CRTL_TX_PASSIVE):
            state = BusState.ERROR_PASSIVE
        elif data[1] & (CAN_ERR_CRTL_RX_WARNING | CAN_ERR_CRTL_TX_WARNING):
            state = BusState.ERROR_WARNING
        elif data[1] & CAN_ERR_CRTL_ACTIVE:
            state = BusState.ERROR_ACTIVE
    has_cnt = bool(cls & CAN_ERR_CNT)
    return {"classes": classes, "controller": ctrl, "protocol_type": data[2], "protocol_location": data[3],
            "transceiver": data[4], "tx_errors": data[6] if has_cnt else None,
            "rx_errors": data[7] if has_cnt else None, "state": state}


def rtr_by_id(rtr: Mapping[int, int]) -> dict[str, int]:
    """{"0x010": count} of the IDs that received remote frames (allocates: statistics)."""
    return {f"0x{i:03X}": n for i, n in sorted(rtr.items()) if n}


class CanBus:
    """Wrapper around a python-can bus for the real-time thread (see the module docstring).

    Counters: ``tx_ok``, ``tx_faults`` {"buffer_full", "bus_closed", "tx_error"}, ``rx_frames``,
    ``rx_filtered``, ``rtr_frames`` and ``rtr`` {ID: count} (remote frames on accepted IDs: skipped, never
    returned by ``poll``), ``rx_errors`` (recv raised), ``error_frames`` (total), ``errors`` {class or
    controller-bit name: count}, ``bus_state`` (a ``BusState``: error_active | error_warning | error_passive | bus_off),
    ``tx_error_count`` / ``rx_error_count`` (last reported by the controller), ``last_error``.
    """

    def __init__(self, bus: can.BusABC, interface: str = "custom", channel=None, bitrate: int = 1_000_000,
                 kernel_filters: bool = False, max_poll_skip: int = 1024, send_copies: bool = False) -> None:
        self.bus = bus
        # the interface copies or serialises every frame it sends (InterfaceSpec.send_copies): the sender
        # may reuse a message object after send returns
        self.send_copies = bool(send_copies)
        self.interface = interface
        self.channel = channel
        self.bitrate = bitrate
        self.kernel_filters = kernel_filters
        if not (isinstance(max_poll_skip, int) and max_poll_skip >= 1):
            raise ValueError(f"max_poll_skip = {max_poll_skip!r}: frames one poll may take, an integer >= 1")
        self.max_poll_skip = max_poll_skip
        self._accept: frozenset | None = None
        self.tx_ok = 0
        self.tx_faults = {"buffer_full": 0, "bus_closed": 0, "tx_error": 0}
        self.rx_frames = 0
        self.rx_filtered = 0
        self.rtr_frames = 0
        self.rtr: dict[int, int] = {}   # remote frames per accepted ID (preset to 0 for the acceptance IDs)
        self.rx_errors = 0
        self.error_frames = 0
        self.errors = {name: 0 for _, name in ERR_CLASSES}
        self.errors.update({name: 0 for _, name in ERR_CRTL_BITS})
        self.bus_state = BusState.ERROR_ACTIVE
        self.tx_error_count = 0
        self.rx_error_count = 0
        self.last_error: dict | None = None
        self.last_tx_fault: str | None = None
        self._open = True
        # BusABC.recv(0) is _recv_internal(0) plus python-can's software filter, a debug log call and the
        # timeout arithmetic; poll calls the first two itself (the log call alone is ~1 us per frame)
        ri = getattr(bus, "_recv_internal", None)
        self._recv = (ri if callable(ri) and hasattr(bus, "_matches_filters") and hasattr(bus, "_filters")
                      else self._recv_public)

    def _recv_public(self, timeout: float):
        # a bus object without python-can's BusABC internals (a test double): its recv, already filtered
        return self.bus.recv(timeout), True

    # ---- configuration (not RT) ---------------------------------------------------------------
    def set_acceptance(self, ids: Iterable[int] | None) -> None:
        """Accept only these 11-bit IDs (None: everything)."""
        if ids is None:
            self._accept = None
            if self.kernel_filters:
                self.bus.set_filters(None)
            return
        ids = sorted({int(i) for i in ids})
        for i in ids:
            self.rtr.setdefault(i, 0)
        if self.kernel_filters:
            self.bus.set_filters([{"can_id": i, "can_mask": 0x7FF, "extended": False} for i in ids])
            self._accept = None
        else:
            self._accept = frozenset(ids)

    @property
    def acceptance(self) -> frozenset | None:
        return self._accept

    # ---- RT path ---------------------------------------------------------------------------------
    def send(self, msg: can.Message) -> bool:
        """Non-blocking send. False (counted) on a full transmit buffer or any other error."""
        try:
            self.bus.send(msg, timeout=0.0)
        except can.CanOperationError as exc:
            text = str(exc).lower()
            if "closed" in text:
                kind = "bus_closed"
            else:
                kind = "buffer_full"  # socketcan: "Transmit buffer full" / ENOBUFS; virtual: receiver queue full
                if getattr(exc, "error_code", None) not in (None, errno.ENOBUFS, errno.EAGAIN) \
                        and "buffer" not in text and "could not send" not in text:
                    kind = "tx_error"
            self.tx_faults[kind] += 1
            self.last_tx_fault = f"{kind}: {exc}"[:200]
            return False
        except Exception as exc:  # CanError, OSError, ValueError from a broken message, ...
            self.tx_faults["tx_error"] += 1
            self.last_tx_fault = f"tx_error: {exc!r}"[:200]
            return False
        self.tx_ok += 1
        return True

    def poll(self) -> can.Message | None:
        """Next accepted data frame, or None when the receive queue is empty (recv(timeout=0)).
        Error frames are decoded into the counters and skipped; filtered frames are counted. RT-safe."""
        # the common case first, in straight-line code: the next frame is an accepted data frame (or the
        # queue is empty); anything else continues in _poll_from with the frame in hand
        try:
            msg, filtered = self._recv(0.0)
        except Exception as exc:  # CanOperationError (closed bus, socket error), ...
            return self._rx_failed(exc)
        if msg is None:
            return None
        accept = self._accept
        if ((filtered or self.bus._filters is None) and not msg.is_error_frame and not msg.is_remote_frame
                and (accept is None or (not msg.is_extended_id and msg.arbitration_id in accept))):
            self.rx_frames += 1
            return msg
        return self._poll_from(msg, filtered)

    def _rx_failed(self, exc) -> None:
        # a receive that raised: counted and kept for the status, never raised into the loop
        self.rx_errors += 1
        self.last_error = {"kind": "rx_error", "detail": repr(exc)[:200]}
        return None

    def _poll_from(self, msg, filtered) -> can.Message | None:
        """poll's loop from a frame already received (``msg``, ``filtered`` as ``_recv`` returned them):
        the same checks, then the next frames. RT-safe."""
        bus = self.bus
        recv = self._recv
        accept = self._accept
        left = self.max_poll_skip
        first = True
        while left > 0:
            left -= 1
            if first:
                first = False
            else:
                try:
                    msg, filtered = recv(0.0)
                except Exception as exc:  # CanOperationError (closed bus, socket error), ...
                    return self._rx_failed(exc)
                if msg is None:
                    return None
            # python-can's own software filter (recv would skip the frame too); without filters it
            # matches everything (BusABC._matches_filters, which python-can says is not overridden)
            if not filtered and bus._filters is not None and not bus._matches_filters(msg):
                continue
            if msg.is_error_frame:
                self._on_error_frame(msg)
                continue
            if accept is not None and (msg.is_extended_id or msg.arbitration_id not in accept):
                self.rx_filtered += 1
                continue
            if msg.is_remote_frame:
                # a remote frame carries no data: never decoded, counted per ID (the rate it may reach
                # before it is a fault is the receiver's policy: controller/service/can_io.py)
                self.rtr_frames += 1
                rtr = self.rtr
                i = msg.arbitration_id
                rtr[i] = rtr.get(i, 0) + 1
                continue
            self.rx_frames += 1
            return msg
        return None

    def _on_error_frame(self, msg) -> None:
        self.error_frames += 1
        info = decode_error_frame(msg)
        errs = self.errors
        for name in info["classes"]:
            errs[name] += 1
        for name in info["controller"]:
            errs[name] += 1
        if info["state"] is not None:
            self.bus_state = info["state"]
        if info["tx_errors"] is not None:
            self.tx_error_count = info["tx_errors"]
            self.rx_error_count = info["rx_errors"]
        self.last_error = {"kind": "error_frame", "id": msg.arbitration_id, **info}

    # ---- shutdown / stats --------------------------------------------------------------------
    def shutdown(self) -> None:
        if self._open:
            self._open = False
            try:
                self.bus.shutdown()
            except Exception:
                pass

    def stats(self) -> dict:
        return {"interface": self.interface, "channel": str(self.channel), "bitrate": self.bitrate,
                "kernel_filters": self.kernel_filters, "tx_ok": self.tx_ok,
                "tx_faults": dict(self.tx_faults), "rx_frames": self.rx_frames, "rx_filtered": self.rx_filtered,
                "rx_errors": self.rx_errors, "error_frames": self.error_frames, "rtr_frames": self.rtr_frames,
                "rtr_by_id": rtr_by_id(self.rtr),
                "errors": {k: v for k, v in self.errors.items() if v}, "bus_state": self.bus_state,
                "tx_error_count": self.tx_error_count, "rx_error_count": self.rx_error_count,
                "last_error": self.last_error, "last_tx_fault": self.last_tx_fault}

    def __enter__(self) -> "CanBus":
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()
