"""``FrameMessage``: the ``can.Message`` the codec builds, with a cheaper copy.

python-can's ``virtual`` interface hands every receiver ``copy.deepcopy(msg)``, and ``can.Message.__deepcopy__``
deep-copies the payload and the channel through the ``copy`` module (its reduce protocol for a
``bytearray``) inside a keyword call of the constructor: ~7-11 us per frame per receiver here, against
~4 us for the whole ``copy.deepcopy`` of this subclass, whose ``__deepcopy__`` stores the same fields
directly into a new object (~1.2 us: a fresh payload buffer, empty for a remote frame as the constructor
makes it; the channel deep-copied unless it is a str, int or None, which copy to themselves). Everything else is ``can.Message``'s: ``isinstance(msg,
can.Message)``, ``equals``, printing, every interface's send. ``FrameMessage.data_frame(...)`` builds a
classical data frame with the fields ``can.Message(..., check=False)`` gives it, stored directly (the
keyword constructor with its type dispatch is ~1.3 us, as much as packing the payload); a test holds it to
every slot of ``can.Message``. RT-safe: ``data_frame``, ``__deepcopy__``, ``__copy__``.
"""
from __future__ import annotations

from copy import deepcopy

import can

__all__ = ["FrameMessage"]

_PLAIN = (str, int, type(None))


_new = object.__new__
_bytearray = bytearray


class FrameMessage(can.Message):
    __slots__ = ()

    @classmethod
    def data_frame(cls, arbitration_id: int, is_extended_id: bool, data: bytearray, dlc: int,
                   timestamp: float) -> "FrameMessage":
        """The frame ``can.Message(arbitration_id=..., is_extended_id=..., data=data, dlc=dlc,
        timestamp=..., check=False)`` makes, with ``data`` a bytearray (kept, not copied). RT-safe."""
        m = _new(cls)
        m.timestamp = timestamp
        m.arbitration_id = arbitration_id
        m.is_extended_id = is_extended_id
        m.is_remote_frame = False
        m.is_error_frame = False
        m.channel = None
        m.is_fd = False
        m.is_rx = True
        m.bitrate_switch = False
        m.error_state_indicator = False
        m.data = data
        m.dlc = dlc
        return m

    def __deepcopy__(self, memo) -> "FrameMessage":
        # the fields the keyword constructor gives them, stored directly (its keyword parsing and type
        # dispatch were ~2 us of each ~3.3 us copy): a fresh payload buffer (empty for a remote frame, as
        # the constructor makes it), the channel deep-copied unless it copies to itself
        m = _new(FrameMessage)
        ch = self.channel
        m.timestamp = self.timestamp
        m.arbitration_id = self.arbitration_id
        m.is_extended_id = self.is_extended_id
        remote = self.is_remote_frame
        m.is_remote_frame = remote
        m.is_error_frame = self.is_error_frame
        m.channel = ch if ch.__class__ in _PLAIN else deepcopy(ch, memo)
        m.is_fd = self.is_fd
        m.is_rx = self.is_rx
        m.bitrate_switch = self.bitrate_switch
        m.error_state_indicator = self.error_state_indicator
        m.data = _bytearray() if remote else _bytearray(self.data)
        m.dlc = self.dlc
        return m

    def __copy__(self) -> "FrameMessage":
        m = _new(FrameMessage)
        m.timestamp = self.timestamp
        m.arbitration_id = self.arbitration_id
        m.is_extended_id = self.is_extended_id
        m.is_remote_frame = self.is_remote_frame
        m.is_error_frame = self.is_error_frame
        m.channel = self.channel
        m.is_fd = self.is_fd
        m.is_rx = self.is_rx
        m.bitrate_switch = self.bitrate_switch
        m.error_state_indicator = self.error_state_indicator
        data = self.data
        # shared, as the keyword constructor keeps a bytearray (empty for a remote frame, converted otherwise)
        m.data = _bytearray() if data is None or m.is_remote_frame else (
            data if data.__class__ is _bytearray else _bytearray(data))
        m.dlc = self.dlc
        return m
