"""The simulated PLC's trip input: what it requires of the controller's frames to let the hoist run
(docs/can-bus.md "The heartbeat"). Content, not presence: a heartbeat that arrives on time is not enough.

Once the PLC has accepted one good heartbeat (the controller has armed), each period it signals a trip
when any of these holds, and names the first in ``cause``:

- ``heartbeat_stale``: no heartbeat for 3 heartbeat cycles (de-energise-to-trip: the controller
  withdraws it on TRIP/FAULT, and a dead controller sends none);
- ``heartbeat_e2e``: a CTRL_Heartbeat frame was rejected since the previous period: wrong CRC, a counter
  that did not advance by exactly 1, wrong DLC or a value outside its table (two senders on the ID, a
  forger that does not know the sequence, a corrupted sender);
- ``heartbeat_state``: an accepted heartbeat whose State is not OK/WARN or whose ServiceState is not ACTIVE;
- ``heartbeat_disagrees``: an accepted heartbeat whose State/Reason differ from the CTRL_Interlock frame
  the controller sent right before it;
- ``interlock_e2e``: a CTRL_Interlock frame was rejected since the previous period;
- ``interlock_state``: CTRL_Interlock (fresh) reports TRIP, FAULT or STARTUP;
- ``interlock_absent``: no CTRL_Interlock for as long as the heartbeat timeout (a forger keeping the
  heartbeat alive for a silent controller must also forge this 100 Hz frame).

RT-safe: counter and table reads only.
"""
from __future__ import annotations

from io_adapters.can.table import STALE_EPS_S
from io_adapters.states import InterlockState

__all__ = ["PlcWatch", "CAUSES"]

CAUSES = ("heartbeat_stale", "heartbeat_e2e", "heartbeat_state", "heartbeat_disagrees", "interlock_e2e",
          "interlock_state", "interlock_absent")
_TRIP = int(InterlockState.TRIP)


class PlcWatch:
    """The PLC's judgement of the controller's frames, on the plant's receive adapter ``rx``
    (io_adapters/can/plant_adapters.py ``PlantDriverRx``, configured)."""

    def __init__(self, rx) -> None:
        self.rx = rx
        t = rx.table
        self._i_state = t.index("CTRL_Interlock.State")
        self._i_hb = t.index("CTRL_Heartbeat.State")
        self._hb_timeout = float(t.timeout[self._i_hb]) + STALE_EPS_S   # the heartbeat's staleness limit [s]
        self.counts = {c: 0 for c in CAUSES}   # periods each cause was the first one found
        self.reset()

    def reset(self) -> None:
        """Forget the controller (a new PLC start): the next good heartbeat arms the watch again."""
        rx = self.rx
        fr = rx.codec.frame_rejects
        self._hb_rej = fr["CTRL_Heartbeat"]
        self._il_rej = fr["CTRL_Interlock"]
        self._disagree = rx.hb_disagree
        self._bad = rx.hb_bad_state
        self.seen = False      # a good heartbeat has been accepted (the controller armed)
        self.cause: str | None = None

    def check(self, now: float) -> str | None:
        """The trip cause of this period (None: the controller's frames let the hoist run), after the
        receive adapter has drained the bus at ``now`` [s]."""
        rx = self.rx
        t = rx.table
        fr = rx.codec.frame_rejects
        hb_rej = fr["CTRL_Heartbeat"] != self._hb_rej
        il_rej = fr["CTRL_Interlock"] != self._il_rej
        disagree = rx.hb_disagree != self._disagree
        bad = rx.hb_bad_state != self._bad
        self._hb_rej, self._il_rej = fr["CTRL_Heartbeat"], fr["CTRL_Interlock"]
        self._disagree, self._bad = rx.hb_disagree, rx.hb_bad_state
        hb_stale = t.is_stale(self._i_hb, now)
        if not self.seen:
            # armed by a good heartbeat: the latest one fresh and passing its content checks, no reject now
            if not (hb_stale or hb_rej) and rx.hb_ok:
                self.seen = True
            self.cause = None
            return None
        if hb_stale:
            cause = "heartbeat_stale"
        elif hb_rej:
            cause = "heartbeat_e2e"
        elif bad:
            cause = "heartbeat_state"
        elif disagree:
            cause = "heartbeat_disagrees"
        elif il_rej:
            cause = "interlock_e2e"
        elif t.age(self._i_state, now) > self._hb_timeout:
            cause = "interlock_absent"
        elif t.value[self._i_state] >= _TRIP:
            cause = "interlock_state"
        else:
            cause = None
        if cause is not None:
            self.counts[cause] += 1
        self.cause = cause
        return cause
