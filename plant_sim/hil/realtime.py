"""The CAN plant node on the bus's clock (mixed into plant_sim/hil/can_node.py ``CanPlantNode``).

A real hoist's current drivers are separate devices: each takes a setpoint when it arrives on the bus,
whatever the process that simulates them is doing. The node integrates its physics a control period at
a time, so without a clock for the frames its drivers take a setpoint only at the next period's start,
and a late wake-up (``catch_up``) runs every missed period on the last setpoint received. With a bus
clock (``set_bus_clock``: which bus time is which node time; ``run_realtime`` renews it at every wake-up)
``period_step`` integrates a period in pieces between the setpoints' bus times: each is applied from the
first RK4 step (dt) at or after its bus time, in the period it arrived in, caught up or not. The receive
path is a ``BusTimeGate``: it hands the drivers the frames stamped up to a bus time and holds the rest.

Counters (``CanPlantNode.stats``): ``mid_period_drains`` (drains for setpoints that arrived during a
period), ``caught_up_periods`` and ``caught_up_drains`` (those of late wake-ups). Does not import
controller/. RT-safe: ``period_step``, ``catch_up``, ``set_bus_clock``, ``BusTimeGate.poll/peek``.
"""
from __future__ import annotations

import math
import time

from io_adapters.can.bus import CanBus

__all__ = ["BusClockStepping", "BusTimeGate"]


class BusTimeGate:
    """The drivers' receive path: the plant bus's ``poll`` up to the bus time ``until`` [s of the bus's
    timestamp clock]; a frame stamped later is held back (with ``peek``: the stamp of the next frame). So
    the simulated drivers take each setpoint at its bus time, whenever the node's process runs. Every
    other attribute is the bus's. RT-safe."""

    __slots__ = ("bus", "until", "_held")

    def __init__(self, bus: CanBus) -> None:
        self.bus = bus
        self.until = math.inf
        self._held = None

    def peek(self) -> float | None:
        """Bus timestamp of the next received frame (whatever ``until``), None when there is none."""
        m = self._held
        if m is None:
            m = self.bus.poll()
            if m is None:
                return None
            self._held = m
        return m.timestamp

    def poll(self):
        m = self._held
        if m is None:
            m = self.bus.poll()
            if m is None:
                return None
        if m.timestamp > self.until:
            self._held = m
            return None
        self._held = None
        return m

    def __getattr__(self, name):
        return getattr(self.bus, name)


class BusClockStepping:
    """``period_step``, ``step``'s real-time driver ``run_realtime`` and its ``catch_up``, on the bus's clock.
    The host class provides receive() (drain + commands + the PLC's per-period decisions),
    _take_setpoints() (drain + commands), advance(t), step(), gate (a BusTimeGate), t, dt, period,
    steps_per_period, periods and the counters named in the module doc."""

    #: False: every setpoint that arrived during a period is applied from the period's start, the drivers'
    #: timing quantised to the node's period grid (the comparison of benchmarks/bench_setpoint_timing.py)
    take_at_bus_time = True

    # ---- the drivers on the bus's clock ---------------------------------------------------------
    def set_bus_clock(self, bus_ref: float, t_ref: float, scale: float = 1.0) -> None:
        """Tie the bus's timestamps to the node's time: bus time ``bus_ref`` [s] is node time ``t_ref`` [s],
        ``scale`` bus seconds per node second (a time-scaled run's K). From then on every period applies
        each setpoint frame from the first RK4 step at or after its bus time (``period``), as separate
        driver devices take each setpoint when it arrives, whenever this process runs. Without it (a
        node stepped by a harness whose frames carry no such time) a period applies what was received
        before it. RT-safe (run_realtime calls it at every wake-up)."""
        self._bus_ref = bus_ref
        self._t_ref = t_ref
        self._bus_scale = scale

    def _bus_time(self, t: float) -> float:
        return self._bus_ref + (t - self._t_ref) * self._bus_scale

    def period_step(self) -> None:
        """receive -> advance one control period, the drivers' setpoints taken at their bus time when the
        node has a bus clock (``set_bus_clock``): the period is integrated in pieces between the arrivals
        of the setpoints received during it, each applied from the first dt step at or after its bus time
        (a frame received before the period, e.g. in the wake-up's latency, from its start). RT-safe."""
        t0 = self.t
        n = self.steps_per_period
        if self._bus_scale is None:
            self.receive()
            self.advance((self._step + n) * self.dt)
            return
        gate = self.gate
        step0 = self._step
        dt = self.dt
        b_end = self._bus_time(t0 + n * dt)
        if not self.take_at_bus_time:
            # drivers that take setpoints only at the period's start: what arrived during it, from its start
            gate.until = b_end
            self.receive()
            self.advance((step0 + n) * dt)
            return
        gate.until = self._bus_time(t0)
        self.receive()
        j = 0
        while True:
            ts = gate.peek()
            if ts is None or ts > b_end:
                break
            # the first dt step at or after the frame's bus time
            ja = math.ceil((self._t_ref + (ts - self._bus_ref) / self._bus_scale - t0) / dt - 1e-6)
            ja = j if ja < j else (n if ja > n else ja)
            if ja > j:
                self.advance((step0 + ja) * dt)
                j = ja
            # every frame up to that step (this one included: its stamp may round onto the step before)
            gate.until = max(self._bus_time(t0 + ja * dt), ts) if ja < n else b_end
            self._take_setpoints()
            self.mid_period_drains += 1
        gate.until = b_end
        if j < n:
            self.advance((step0 + n) * dt)

    def run_realtime(self, duration_s: float, clock=time.monotonic, sleep=time.sleep, should_stop=None,
                     on_period=None, bus_clock=time.time, time_scale: float = 1.0) -> dict:
        """Step in real time for duration_s on an absolute grid of control periods. When a wake-up is a
        whole period or more late, the physics of the missed periods is integrated without sending their
        frames (the plant stays on the wall clock) and counted; the drivers take every setpoint at its bus
        time in those periods too (``set_bus_clock``, renewed at every wake-up from ``bus_clock``, the clock
        of the frames' timestamps: time.time for SocketCAN, udp_multicast and virtual). ``on_period(node)``,
        if given, is called after every period, sent or caught up (recording, fault schedules;
        plant_sim/hil/schedule.py); ``clock`` and ``sleep`` may be time-scaled
        (controller/runtime/timescale.py), ``time_scale`` is then their K (bus seconds per loop second).
        Returns {"periods", "late", "skipped"}."""
        if not self.started:
            self.start()
        t0 = clock()
        t_start = self.t
        k = 0
        late = skipped = 0
        n = int(round(duration_s / self.period))
        while k < n and not (should_stop is not None and should_stop()):
            k += 1
            deadline = t0 + k * self.period
            now = clock()
            if now < deadline:
                sleep(deadline - now)
                now = clock()
            # node time t_start + (loop time - t0) is the bus's present time
            self.set_bus_clock(bus_clock(), t_start + (now - t0), time_scale)
            if now >= deadline:
                miss = min(int((now - deadline) / self.period), n - k)
                if miss > 0:
                    late += 1
                    skipped += miss
                    self.catch_up(miss, on_period)
                    k += miss
            self.step()
            if on_period is not None:
                on_period(self)
        return {"periods": k, "late": late, "skipped": skipped}

    def catch_up(self, periods: int, on_period=None) -> None:
        """A late wake-up: the physics of ``periods`` missed periods catches up with the clock, the drivers
        taking the setpoints received meanwhile at their bus time (``period_step``); their frames are not
        sent. ``on_period(node)`` after each. RT-safe."""
        n0 = self.mid_period_drains
        for _ in range(periods):
            self.period_step()
            self.periods += 1
            if on_period is not None:
                on_period(self)
        self.caught_up_periods += periods
        self.caught_up_drains += self.mid_period_drains - n0
