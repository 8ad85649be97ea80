"""``FrameMessage``: the ``can.Message`` the codec builds, with a cheaper copy.

python-can's ``virtual`` interface hands every receiver ``copy.deepcopy(msg)``, and ``can.Message.__deepcopy__``
deep-copies the payload and the channel through the ``copy`` module (its reduce protocol for a
``bytearray``) inside a keyword call of the constructor: ~7-11 us per frame per receiver here, against
~2-4 us for the same copy with ``bytearray(data)``. The codec's frames are this subclass, whose
``__deepcopy__`` makes the same fields (a fresh payload buffer; the channel deep-copied unless it is a
str, int or None, which copy to themselves). Everything else is ``can.Message``'s: ``isinstance(msg,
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
        ch = self.channel
        return FrameMessage(timestamp=self.timestamp, arbitration_id=self.arbitration_id,
                            is_extended_id=self.is_extended_id, is_remote_frame=self.is_remote_frame,
                            is_error_frame=self.is_error_frame,
                            channel=ch if ch.__class__ in _PLAIN else deepcopy(ch, memo), dlc=self.dlc,
                            data=bytearray(self.data), is_fd=self.is_fd, is_rx=self.is_rx,
                            bitrate_switch=self.bitrate_switch, error_state_indicator=self.error_state_indicator,
                            check=False)

    def __copy__(self) -> "FrameMessage":
        return FrameMessage(timestamp=self.timestamp, arbitration_id=self.arbitration_id,
                            is_extended_id=self.is_extended_id, is_remote_frame=self.is_remote_frame,
                            is_error_frame=self.is_error_frame, channel=self.channel, dlc=self.dlc, data=self.data,
                            is_fd=self.is_fd, is_rx=self.is_rx, bitrate_switch=self.bitrate_switch,
                            error_state_indicator=self.error_state_indicator, check=False)
