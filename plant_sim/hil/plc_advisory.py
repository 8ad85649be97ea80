"""The simulated PLC's side of the pre-trip advisory (CTRL_Advisory, docs/envelope.md): at the departure
instant of each trip the PLC reads the controller's latest answer and obeys it:

- permitted: the trip runs as planned;
- reduced: the trip runs at the permitted acceleration and deceleration AccelPermitted, same lift and
  v_max (``HoistingProfile.with_acceleration``), and HOIST_Trip announces the new a_h;
- refused: the trip does not start (the conveyance stays at rest, phase IDLE) and the refusal is reported
  (``refused``);
- unavailable, or no fresh frame: the trip runs as planned, unless the site requires an answer
  (``advisory.required``), then it is refused like a refusal.

Not RT-safe when a reduction rebuilds the profile (once per trip, at departure); otherwise RT-safe.
"""
from __future__ import annotations

import numpy as np

from io_adapters.states import AdvisoryDecision

__all__ = ["PlcAdvisory"]

_PERMITTED, _REDUCED, _REFUSED = int(AdvisoryDecision.PERMITTED), int(AdvisoryDecision.REDUCED), int(AdvisoryDecision.REFUSED)
_TEXT = {_PERMITTED: "permitted", _REDUCED: "reduced", _REFUSED: "refused", int(AdvisoryDecision.UNAVAILABLE): "unavailable"}


class PlcAdvisory:
    def __init__(self, cfg) -> None:
        try:
            self.required = bool(cfg["advisory"]["required"])
        except KeyError:   # a plant-only configuration: no advisory section, nothing required
            self.required = False
        self.new_trip()

    def new_trip(self) -> None:
        self.decided = False
        self.decision = None       # the answer the PLC obeyed for the present trip ("permitted", ...)
        self.a_h_run = None        # [m/s^2] the acceleration the trip runs at
        self.refused = False
        self.refusals = 0          # periods the trip was held at rest by a refusal

    def decide(self, table, t: float, profile) -> "object | None":
        """At the departure instant: the answer on CTRL_Advisory (``table`` the PLC's receive table at time
        ``t``) applied to the planned ``profile`` (HoistingProfile). Returns the profile to run (the
        planned one or its reduction), or None when the trip must not start now."""
        fresh = not table.frame_stale("CTRL_Advisory", t)
        d = table["CTRL_Advisory.Decision"]
        code = int(d) if fresh and d == d else int(AdvisoryDecision.UNAVAILABLE)
        self.decision = _TEXT.get(code, "unavailable")
        if code == _REFUSED or (self.required and code not in (_PERMITTED, _REDUCED)):
            self.refused = True
            self.refusals += 1
            return None
        self.refused = False
        self.decided = True
        if code == _REDUCED:
            a = float(table["CTRL_Advisory.AccelPermitted"])
            if 0.0 < a < profile.a_h:
                self.a_h_run = a
                return profile.with_acceleration(a)
        self.a_h_run = profile.a_h
        return profile

    def as_dict(self) -> dict:
        return {"decision": self.decision, "a_h_run": self.a_h_run, "refused": self.refused,
                "required": self.required}


def copy_profile(dst: np.ndarray, src: np.ndarray) -> None:
    """Overwrite the PLC's profile array in place (the kernels hold it). RT-safe."""
    dst[:] = src
