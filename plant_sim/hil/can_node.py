"""CAN-attached plant: the simulated hoist playing the load cells, suspension displacement sensors, drum
encoder/PLC and both MRD current drivers on a CAN bus (config/hoist.dbc, docs/can-bus.md).

``CanPlantNode`` wraps the plant model of plant_sim.sim.engine (fixed-step RK4 via galerkin.rk4_step,
measurements via galerkin.measure, damper kind DAMPER_MRD, the current-driver model driver_step and the
MRD excitation-amplitude estimate, exactly as engine._run_active does for current commands) and
exchanges frames through the plant-side adapters ``PlantSensorTx`` (with its ``FaultInjector``) and
``PlantDriverRx``. It is deterministic and single-threaded; the caller steps it:

    node = CanPlantNode(open_bus("virtual", "hil-1"), load_config())
    node.start()                       # sends the frames measured at t = 0
    for k in range(n):
        ...controller reads, computes, writes...
        node.step()                    # receive setpoints -> advance one control period -> transmit

Per control period the node sends T1, T2 [N], xm1, xm2 [m], drum position s [m] (distance travelled along
the trip) and velocity sdot [m/s] with the hoisting phase, every 100 ms the PLC's HOIST_Trip (direction,
planned lift, v_max, a_h of the plant's profile and the declared payload: ``declared_payload_kg``, None =
the true payload, a number = a weigh-bin error, False = not declared), and (at the DBC status cycle) the driver status: measured current = the
applied current of the driver model, Enabled, fault bits. With ``[sensors] plant_noise`` the tensions,
displacements and measured currents carry the seeded white noise of the [sensors] measurement model
(load cells ``load_cell_noise_fs * load_cell_fs``, ``disp_noise``, ``current_noise``); ``sample`` keeps the
true values. Received setpoints are applied through the
driver model: Enable = 0, a stale setpoint (older than the drivers' setpoint watchdog
``actuator.driver_watchdog_s``, or none yet; a driver holds its last setpoint until then) or a rejected setpoint frame command 0 A (fail-passive), and the timeout / E2E error are
reported in the driver fault bits (both latched until a status frame has carried them: a timeout shorter
than the 10 ms status cycle is still reported). With a bus clock (``set_bus_clock``; ``run_realtime``
keeps one) the drivers take each setpoint at its bus time, inside a period and in the periods a late
wake-up catches up (plant_sim/hil/realtime.py).

The node is also the hoist's PLC: with ``plc_stop`` (default) a trip signal from the service -- the
controller's frames judged on their content by ``PlcWatch`` (plant_sim/hil/plc_watch.py: the heartbeat
withdrawn, rejected by E2E, or unlike the CTRL_Interlock frame; CTRL_Interlock TRIP/FAULT/STARTUP or absent;
the cause in ``plc_stop_cause``) -- replaces the rest of the trip's profile by a controlled stop at ``profile.stop_decel`` (at the trip's a_h when that is larger), its deceleration ramped in and out at ``profile.stop_jerk``
(plant_sim/model/profile.py ``plc_stop``), as a hoist does: it does not carry on with its profile. The
encoder frame then reports DECELERATION until rest, then STOPPED; ``plc_stop_t`` is the trip time of
the stop (None: none). ``new_trip`` clears it. A trip signal at the departure instant holds the hoist at
rest (a hoist does not start with its safety circuit open) until it clears; ``plc_held_periods`` counts
the periods it waited.

Does not import controller/. Not RT-safe to build (builds the plant, compiles or loads the kernels).
"""
from __future__ import annotations

import math

import numpy as np

from io_adapters.can.adapters import (DRV_SETPOINT_E2E, DRV_SETPOINT_TIMEOUT, LC_OVERLOAD, LC_UNDERLOAD,
                                      SETPOINT_FRAMES, SUSP_OUT_OF_RANGE, PlantDriverRx, PlantSensorTx, Result)
from io_adapters.can.bus import CanBus
from io_adapters.can.codec import FrameCodec
from io_adapters.can.faults import FaultInjector
from io_adapters.states import HoistingPhase

from plant_sim.model import galerkin as gk
from plant_sim.config import Config, check_dt
from plant_sim.model.driver import driver_step
from plant_sim.sim.engine import Plant
from plant_sim.model.mrd import amplitude_update
from plant_sim.hil.plc_advisory import PlcAdvisory
from plant_sim.hil.plc_watch import PlcWatch
from plant_sim.hil.realtime import BusClockStepping, BusTimeGate
from plant_sim.model.profile import P_T_REST, P_T_STOP, plc_stop, profile_state

__all__ = ["CanPlantNode", "PHASE_IDLE", "PHASE_ACCELERATION", "PHASE_CONSTANT", "PHASE_DECELERATION",
           "PHASE_STOPPED", "hoisting_phase"]

PHASE_IDLE, PHASE_ACCELERATION, PHASE_CONSTANT, PHASE_DECELERATION, PHASE_STOPPED = HoistingPhase

T_MAX_N = 1.0e6
XM_MAX_M = 5.0
S_MAX_M = 2000.0
V_MAX_M_S = 20.0
I_MAX_FRAME_A = 2.0


def hoisting_phase(t: float, prof: np.ndarray) -> HoistingPhase:
    """HOIST_Encoder.Phase at time t (prof = HoistingProfile.as_array(), or with_stop_array(): a
    controlled stop is DECELERATION until rest, then STOPPED)."""
    if prof.shape[0] > P_T_STOP and t >= prof[P_T_STOP]:
        return PHASE_DECELERATION if t < prof[P_T_REST] else PHASE_STOPPED
    if t <= 0.0:
        return PHASE_IDLE
    if t < prof[3]:
        return PHASE_ACCELERATION
    if t < prof[4]:
        return PHASE_CONSTANT
    if t < prof[5]:
        return PHASE_DECELERATION
    return PHASE_STOPPED


class CanPlantNode(BusClockStepping):
    def __init__(self, bus: CanBus, cfg: Config | None = None, codec: FrameCodec | None = None,
                 plant: Plant | None = None, dt: float | None = None, injector: FaultInjector | None = None,
                 setpoint_timeout_s: float | None = None, N: int | None = None, plc_stop: bool = True) -> None:
        """bus: the plant's CanBus; cfg: plant configuration (or plant.cfg); codec: the
        plant node's FrameCodec (its control rate is the node's period; default 500 Hz); plant: a prebuilt
        Plant (else Plant.from_config(cfg, N)); dt: RK4 step (default model.dt), the control period must
        be an integer multiple of it; setpoint_timeout_s: the drivers' setpoint watchdog (default the plant
        configuration's actuator.driver_watchdog_s); plc_stop: the PLC stops the hoist on a trip signal (module doc)."""
        if cfg is None and plant is None:
            raise ValueError("CanPlantNode needs a configuration or a prebuilt plant")
        self.cfg = cfg if cfg is not None else plant.cfg
        self.plant = plant if plant is not None else Plant.from_config(self.cfg, N=N)
        self.codec = codec if codec is not None else FrameCodec()
        self.bus = bus
        self.period = 1.0 / self.codec.control_rate_hz
        self.dt = float(self.cfg["model"]["dt"] if dt is None else dt)
        p = self.plant
        check_dt(self.dt, p.N, max(p.rope.EA), p.rope.rho, p.profile.l_min)
        n = int(round(self.period / self.dt))
        if n < 1 or abs(n * self.dt - self.period) > 1e-9 * self.period:
            raise ValueError(f"control period {self.period:g} s is not an integer multiple of dt = {self.dt:g} s")
        self.steps_per_period = n
        self.plc_stop = bool(plc_stop)
        self.stop_decel = float(self.cfg["profile"]["stop_decel"])
        self.stop_jerk = float(self.cfg["profile"]["stop_jerk"])
        self.prof = p.profile.with_stop_array()   # the PLC's profile: the trip's, or its controlled stop
        self.trip_profile = p.profile             # the profile the present trip runs (the advisory may reduce it)
        self.plc_adv = PlcAdvisory(self.cfg)      # the PLC obeys the controller's pre-trip answer
        self.injector = injector if injector is not None else FaultInjector()
        self.tx = PlantSensorTx(bus, self.codec, self.injector)
        watchdog = float(self.plant.cfg["actuator"]["driver_watchdog_s"] if setpoint_timeout_s is None else setpoint_timeout_s)
        self.gate = BusTimeGate(bus)
        self.rx = PlantDriverRx(self.gate, self.codec, stale_overrides_s={f: watchdog for f in SETPOINT_FRAMES})
        for a in (self.tx, self.rx):
            r = a.configure()
            if not r.ok:
                raise RuntimeError(f"{type(a).__name__}: {r.detail}")
            a.activate()
        self.plc = PlcWatch(self.rx)
        a = self.cfg["actuator"]
        self._tau = (a["tau1"], a["tau2"])
        self._rmax = (a["r1max"], a["r2max"])
        self._imax = a["Imax"]
        self.driver_fault_bits = [0, 0]   # extra fault bits to report (bench use)
        # fault API of the measuring elements and drivers (controller fault matrix, HIL): see sensor_fault()
        self.sensor_faults: dict = {}     # channel index (0 T1, 1 T2, 2 xm1, 3 xm2) -> (scale, offset, value)
        self.driver_stuck_A = [None, None]  # a driver that regulates to this current whatever its setpoint
        # measurement model of the real sensors ([sensors]): white noise, std per channel
        # [T1, T2, xm1, xm2, I1, I2]; seeded, so a run is reproducible
        se = self.cfg["sensors"]
        sigma_T = se["load_cell_noise_fs"] * se["load_cell_fs"]
        self.noise_std = (np.array([sigma_T, sigma_T, se["disp_noise"], se["disp_noise"], se["current_noise"],
                                    se["current_noise"]]) if se["plant_noise"] else np.zeros(6))
        self._noise_seed = se["seed"]
        self._noise = np.zeros(6)
        # the PLC's declaration of the payload on HOIST_Trip: None = the true payload of the trip's plant,
        # a number [kg] = that (a weigh-bin error), False = not declared
        self.declared_payload_kg = None
        self._bus_scale = None         # no bus clock: a period applies what was received before it
        self._bus_ref = self._t_ref = 0.0
        self.mid_period_drains = 0     # drains for setpoints that arrived during a period (bus clock)
        self.caught_up_periods = self.caught_up_drains = 0   # of late wake-ups, and their drains
        self.reset()

    # ---- state ---------------------------------------------------------------------------------
    def reset(self) -> None:
        """Back to the quasi-static rest state at t = 0 with both coils at 0 A."""
        p = self.plant
        self._X0 = p.initial_state()   # the rest state at l0, kept for new_trip
        self.X = self._X0.copy()
        self._work = np.zeros((6, max(self.X.size, 9)))
        self._dist = np.zeros(9)
        self.sample = np.zeros(gk.N_REC)
        self.applied = np.zeros(2)     # driver output currents [A] (what acts on the MRDs)
        self.command = np.zeros(2)     # current commands held by the drivers [A]
        self.enabled = [False, False]
        self.fresh = [False, False]
        self._dpar = np.zeros(4)
        self._dpar[2:4] = p.mrd.v_floor_mm_s
        self._step = 0
        self._trip_step0 = 0           # step index at which the present trip started (new_trip)
        self.t = 0.0
        if self.trip_profile is not p.profile:
            self.prof = p.profile.with_stop_array()   # a reduced trip's profile goes with the state
            self.trip_profile = p.profile
        self.plc_adv.new_trip()
        self.prof[P_T_STOP] = np.inf
        self.plc.reset()               # the PLC arms on the service's first good heartbeat
        self.plc_stop_cause = None     # the PlcWatch cause of the controlled stop (None: none)
        self.plc_held_periods = 0      # periods the departure waited for the trip signal to clear
        self._e2e_latch = [False, False]
        self._timeout_latch = [False, False]   # a setpoint timeout since the last status frame
        self._sp_rejects = [self.codec.frame_rejects[f] for f in ("MRD1_Setpoint", "MRD2_Setpoint")]
        self.started = False
        self.periods = 0
        self._rng = np.random.default_rng(self._noise_seed)
        self._set_trip_frame()
        self._measure()

    @property
    def trip_time(self) -> float:
        """Time since the present trip started [s] (the profile's time; ``t`` is the node's bus time)."""
        return (self._step - self._trip_step0) * self.dt

    def payload_kg(self) -> float:
        """True payload of the present trip [kg] = the plant's suspended mass - conveyance.mass_kg."""
        return self.plant.rope.ms - self.plant.cfg["conveyance"]["mass_kg"]

    def _set_trip_frame(self) -> None:
        """HOIST_Trip of the present trip: direction, planned profile, declared payload."""
        pr = self.plant.profile
        v = self.tx.values["HOIST_Trip"]
        v["Direction"] = 0 if pr.direction > 0 else 1
        v["Lift"] = pr.lift
        v["VMax"] = pr.v_max
        v["AccelH"] = pr.a_h
        dec = self.declared_payload_kg
        v["PayloadDeclared"] = 0 if dec is False else 1
        p = self.payload_kg() if dec is None or dec is False else float(dec)
        v["Payload"] = min(max(p, 0.0), 65532.0)

    def new_trip(self, idle_s: float = 0.0, plant: Plant | None = None) -> None:
        """Start the next trip from its station: the ropes, suspension and conveyance back at the
        quasi-static rest state at the trip's start length, at rest (PLC phase IDLE) for ``idle_s`` before
        the profile starts, while the node's clock, the drivers (currents, commands, enable, setpoint
        freshness) and the bus keep running -- on a hoist the drives and the bus do not restart between
        trips. ``plant``: the next trip's plant (another direction or payload: a prebuilt Plant with the
        same modes; its rest state is built here, not RT-safe); without it the same trip again (RT-safe:
        copies the rest state kept by reset). ``idle_s`` is rounded to the dt grid."""
        if not idle_s >= 0.0:
            raise ValueError(f"idle_s = {idle_s!r}: must be >= 0 s")
        if plant is not None and plant is not self.plant:
            if plant.N != self.plant.N:
                raise ValueError(f"new_trip: the next trip's plant has N = {plant.N} modes, this node {self.plant.N}")
            self.plant = plant
            self._X0 = plant.initial_state()
            self.prof = plant.profile.with_stop_array()
        elif self.trip_profile is not self.plant.profile:
            self.prof = self.plant.profile.with_stop_array()   # the previous trip ran a reduced profile
        self.trip_profile = self.plant.profile
        self.plc_adv.new_trip()
        self._set_trip_frame()
        self.X[:] = self._X0
        self._dist[:] = 0.0
        self._dpar[:2] = 0.0
        self._dpar[2:4] = self.plant.mrd.v_floor_mm_s
        self._trip_step0 = self._step + int(round(idle_s / self.dt))
        self.prof[P_T_STOP] = np.inf   # a new trip: the profile again, no stop
        self.plc_stop_cause = None
        self.plc_held_periods = 0
        self._measure()

    def _measure(self) -> None:
        p, b = self.plant, self.plant.basis
        gk.measure(self.trip_time, self.X, p.pp, b.phi1, self.prof, p.dp, gk.DAMPER_MRD, self.applied, self._dpar, p.mrdp,
                   self._dist, self.sample)

    # ---- the three phases of a period ------------------------------------------------------------
    def receive(self) -> Result:
        """Drain the setpoint (and interlock/heartbeat) frames received so far (up to ``gate.until``), update
        the driver commands, then the PLC's once-per-period decisions (trip input, departure)."""
        r = self._take_setpoints()
        if self.plc_stop:
            self._plc_watch()
        tt = self.trip_time
        if not self.plc_adv.decided and tt <= 0.0 < tt + self.period:
            self._plc_depart()
        return r

    def _take_setpoints(self) -> Result:
        # the drivers take the setpoints drained now (an E2E reject, a stale or disabled setpoint: 0 A)
        r = self.rx.read(now=self.t)
        for i, f in enumerate(("MRD1_Setpoint", "MRD2_Setpoint")):
            c, en, fresh = self.rx.setpoint(i, self.t)
            rej = self.codec.frame_rejects[f]
            if rej != self._sp_rejects[i]:
                self._sp_rejects[i] = rej
                self._e2e_latch[i] = True
            self.fresh[i] = fresh
            if not fresh:
                self._timeout_latch[i] = True
            self.enabled[i] = en and fresh
            self.command[i] = c if self.enabled[i] else 0.0
            if self.driver_stuck_A[i] is not None:
                self.command[i] = self.driver_stuck_A[i]
        return r

    def _plc_depart(self) -> None:
        if self.plc_stop and self.plc.cause is not None:
            # the trip signal is on at the departure instant: a hoist does not start with its safety circuit
            # open; held at rest until the signal clears (an acknowledged, healthy controller)
            self._trip_step0 += self.steps_per_period
            self.plc_held_periods += 1
            return
        # the departure instant: the PLC obeys the controller's answer (plant_sim/hil/plc_advisory.py)
        prof = self.plc_adv.decide(self.rx.table, self.t, self.plant.profile)
        if prof is None:
            self._trip_step0 += self.steps_per_period   # refused: held at rest one more period
            return
        if prof is not self.plant.profile:
            self.prof = prof.with_stop_array()
            self.trip_profile = prof
            self.tx.values["HOIST_Trip"]["AccelH"] = prof.a_h

    @property
    def plc_stop_t(self) -> float | None:
        """Trip time [s] at which the PLC began its controlled stop, None if it has not."""
        return float(self.prof[P_T_STOP]) if self.prof[P_T_STOP] < np.inf else None

    def _plc_watch(self) -> None:
        # the PLC's trip input: the controller's frames judged on their content (plant_sim/hil/plc_watch.py)
        cause = self.plc.check(self.t)
        if cause is not None and self.prof[P_T_STOP] == np.inf:
            self.plc_stop_cause = cause
            plc_stop(self.prof, self.trip_time, self.stop_decel, self.stop_jerk)

    SENSOR_CHANNELS = ("T1", "T2", "xm1", "xm2")

    def sensor_fault(self, channel: str, scale: float = 1.0, offset: float = 0.0, value: float | None = None) -> None:
        """Fault of a measuring element (not of the bus): the transmitted value becomes ``value`` (if given;
        NaN allowed -- the sensor electronics then report it as out of range / overload) or
        ``scale * true + offset``. channel: T1, T2 [N], xm1, xm2 [m]. ``clear_sensor_faults()`` removes them."""
        if channel not in self.SENSOR_CHANNELS:
            raise ValueError(f"sensor_fault channel {channel!r}: allowed {', '.join(self.SENSOR_CHANNELS)}")
        self.sensor_faults[self.SENSOR_CHANNELS.index(channel)] = (float(scale), float(offset),
                                                                   None if value is None else float(value))

    def clear_sensor_faults(self) -> None:
        self.sensor_faults.clear()

    def _sensor(self, j: int, x: float) -> float:
        f = self.sensor_faults.get(j)
        if f is None:
            return x
        return f[2] if f[2] is not None else f[0] * x + f[1]

    def advance(self, t_to: float) -> None:
        """Integrate the plant to t_to in fixed RK4 steps of dt with the commands held (zero-order hold);
        the drivers follow their commands exactly (driver_step) and the MRD amplitude estimate is updated
        at every step. t_to must lie on the dt grid at or after the present time."""
        n = int(round((t_to - self.t) / self.dt))
        if n < 0 or abs((self._step + n) * self.dt - t_to) > 1e-6 * self.dt:
            raise ValueError(f"advance to t = {t_to!r} s: must be on the dt = {self.dt:g} s grid, >= t = {self.t:g} s")
        p, b = self.plant, self.plant.basis
        X, work, applied, cmd, dpar, sample = self.X, self._work, self.applied, self.command, self._dpar, self.sample
        pp, G, H, K0, P, R, phi1, prof, dp, mrdp = p.pp, b.G, b.H, b.K0, b.P, b.R, b.phi1, self.prof, p.dp, p.mrdp
        dt = self.dt
        tau, rmax, imax = self._tau, self._rmax, self._imax
        gk.advance_mrd(X, self._step - self._trip_step0, n, dt, pp, G, H, K0, P, R, phi1, prof, dp, mrdp, applied, cmd, dpar, tau[0], tau[1],
                       rmax[0], rmax[1], imax, work, self._dist, sample)
        self._step += n
        self.t = self._step * dt

    def transmit(self) -> Result:
        """Send the frames due this period with the measurement at the present time."""
        s_ = self.sample
        tx = self.tx
        w = self._noise
        self._rng.standard_normal(out=w)
        w *= self.noise_std
        for j, (f, key) in enumerate((("LC1_Tension", gk.R_T1), ("LC2_Tension", gk.R_T2))):
            T = float(s_[key]) + w[j]
            if self.sensor_faults:
                T = self._sensor(j, T)
            st = 0
            if not T <= T_MAX_N:       # also NaN
                T, st = T_MAX_N, LC_OVERLOAD
            elif T < 0.0:
                T, st = 0.0, LC_UNDERLOAD
            v = tx.values[f]
            v["Tension"] = T
            v["Status"] = st
        for j, (f, key) in enumerate((("SUSP1_Displacement", gk.R_XM1), ("SUSP2_Displacement", gk.R_XM2))):
            x = float(s_[key]) + w[2 + j]
            if self.sensor_faults:
                x = self._sensor(2 + j, x)
            st = 0
            if not abs(x) <= XM_MAX_M:
                x, st = (math.copysign(XM_MAX_M, x) if x == x else 0.0), SUSP_OUT_OF_RANGE
            v = tx.values[f]
            v["Displacement"] = x
            v["Status"] = st
        s, sd, _, _, _, _ = profile_state(self.trip_time, self.prof)
        v = tx.values["HOIST_Encoder"]
        v["Position"] = min(max(s, 0.0), S_MAX_M)
        v["Velocity"] = min(max(sd, -V_MAX_M_S), V_MAX_M_S)
        v["Phase"] = hoisting_phase(self.trip_time, self.prof)
        for i, f in enumerate(("MRD1_Status", "MRD2_Status")):
            bits = self.driver_fault_bits[i] & 0xFF
            due = tx.due(f)
            if not self.fresh[i] or self._timeout_latch[i]:
                # a timeout shorter than the status cycle still reaches the controller: the driver went
                # fail-passive (0 A) for it, and its current no longer follows the commands
                bits |= DRV_SETPOINT_TIMEOUT
                if due and self.fresh[i]:
                    self._timeout_latch[i] = False
            if self._e2e_latch[i]:
                bits |= DRV_SETPOINT_E2E
                if due:
                    self._e2e_latch[i] = False
            v = tx.values[f]
            v["Current"] = min(max(float(self.applied[i]) + w[4 + i], 0.0), I_MAX_FRAME_A)
            v["Enabled"] = 1 if self.enabled[i] else 0
            v["FaultBits"] = bits
        return tx.write(now=self.t)

    def start(self) -> Result:
        """Send the frames of t = 0 (once, before the first step)."""
        self.started = True
        return self.transmit()

    def step(self) -> Result:
        """One control period: receive -> advance(t + period) -> transmit. Starts the node if needed."""
        if not self.started:
            self.start()
        self.period_step()
        self.periods += 1
        return self.transmit()

    def stats(self) -> dict:
        return {"t": self.t, "periods": self.periods, "plc_stop_t": self.plc_stop_t,
                "plc_stop_cause": self.plc_stop_cause, "plc_held_periods": self.plc_held_periods, "plc_watch": dict(self.plc.counts), "plc_advisory": self.plc_adv.as_dict(), "applied_A": self.applied.tolist(),
                "command_A": self.command.tolist(), "enabled": list(self.enabled), "setpoint_fresh": list(self.fresh),
                "tx": self.tx.stats(), "rx": self.rx.stats(), "codec": self.codec.stats(), "bus": self.bus.stats(),
                "bus_clock": self._bus_scale is not None, "mid_period_drains": self.mid_period_drains,
                "caught_up_periods": self.caught_up_periods, "caught_up_drains": self.caught_up_drains}
