"""The simulated vehicle's autopilot: arming, flight modes, navigation, missions, tunables, battery.

It owns a :class:`mavquad.simulate.Flight` (model + controller + contact) and turns the AUTO modes
and mission items into setpoints with a :class:`PathFollower`; every other mode is a flight task
(:mod:`mavquad.autopilot.tasks`) fed by the input streams (offboard setpoints, sticks, a target). Commands return a
:class:`Verdict` with a reason; the MAVLink layer maps them to MAV_RESULT codes. Everything runs
on simulation time, advanced one outer-loop period (125 Hz; its controller samples and physics in one
compiled call, ``mavquad.inner_loop``) per :meth:`Autopilot.tick`; nothing here reads a clock or touches
the network.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from mavquad.autopilot import airframe
from mavquad.autopilot.battery import BATTERY_GROUPS, PACK, Battery, BatteryParams, ChargeState
from mavquad.autopilot.failsafe import Action, Failsafe
from mavquad.autopilot.failures import Failures, Unit
from mavquad.autopilot.geofence import Geofence, RallyPoint, mission_violation, rtl_destination
from mavquad.autopilot.inputs import InputStream
from mavquad.autopilot.mission import MissionItem, Nav
from mavquad.autopilot.modes import OK, Landed, MissionState, Mode, Outcome, Verdict, denied
from mavquad.autopilot.navigator import Limits, PathFollower
from mavquad.autopilot.tasks import TASKS, FlightTask
from mavquad.autopilot.tunables import TUNABLES, TunableError, by_name
from mavquad.control.controllers import PaperPD, build_controller, setpoint_into
from mavquad.control.reference import ControlSetpoint, Setpoint, wrap_pi
from mavquad.geo import GeoOrigin
from mavquad.inner_loop import (
    CMD_CONTROL,
    CMD_FIXED,
    I_GROUND,
    I_STATUS,
    I_TAKEN,
    LAW_CASCADE,
    LAW_PAPER_PD,
    ControlRows,
    step,
)
from mavquad.models import ModelOptions, build_model, kernels
from mavquad.params import ControllerParams, VehicleParams
from mavquad.sensor_noise import NoiseParams
from mavquad.simulate import STATUS_END, EndReason, Flight
from mavquad.state import FloatArray, hover_state
from mavquad.wind import WindField, WindParams

if TYPE_CHECKING:
    from mavquad.autopilot.estimation import Estimation

__all__ = ["Autopilot", "tick_all"]

LANDED_CONFIRM_S = 0.3  # on the ground this long while descending = landed
IDLE_FRACTION = 0.3  # armed on the ground: rotors at this fraction of the hover speed
BELOW_GROUND_M = 1.0  # landing setpoint goes this far below the ground so that contact is firm
NAV_RATE_HZ = 125.0  # the outer loop (navigation, modes, landing; Python), a whole number of controller samples
BATTERY_PERIOD_S = 0.02  # the battery is drained with the rotor power sampled this often (simulated s)
FAILSAFE_PERIOD_S = 0.1  # failsafe conditions evaluated this often (simulated s), and at once on input loss
_NO_POSITION_MODES = (Mode.ALTCTL, Mode.STABILIZED)  # the modes that fly without a position estimate
_ACTION_MODES = {  # a failsafe action -> the modes tried in turn (PX4's fallthrough in getSelectedAction)
    Action.FALLBACK_POSCTL: (Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZED, Mode.HOLD, Mode.RTL, Mode.LAND),
    Action.FALLBACK_ALTCTL: (Mode.ALTCTL, Mode.STABILIZED, Mode.HOLD, Mode.RTL, Mode.LAND),
    Action.FALLBACK_STAB: (Mode.STABILIZED, Mode.HOLD, Mode.RTL, Mode.LAND),
    Action.HOLD: (Mode.HOLD, Mode.RTL, Mode.LAND), Action.RTL: (Mode.RTL, Mode.LAND), Action.LAND: (Mode.LAND,),
    Action.DESCEND: (Mode.LAND,), Action.DISARM: (Mode.LAND,),  # Descend: in place; Disarm: land, then disarm
}


class Autopilot:
    """One simulated quadrotor and its autopilot, stepped on simulation time."""

    def __init__(self, vehicle: VehicleParams, controller: ControllerParams, model: str = "full",
                 home: GeoOrigin | None = None, *, dt_s: float = 1e-3, options: ModelOptions | None = None,
                 seed: int = 0, estimation: bool = False) -> None:
        self.home = home or GeoOrigin(47.397742, 8.545594, 488.0)
        self.dt_s = dt_s
        self._vehicle = vehicle
        self._controller_params = controller
        self._options = options or ModelOptions()
        self.values = airframe.defaults(vehicle, controller, model, self._options)
        self.battery = Battery(BatteryParams.from_values(self.values))
        self._values_version = 0
        self._limits_key: tuple[object, ...] = ()
        self._limits_cache = Limits()
        self.events: deque[tuple[str, str]] = deque(maxlen=64)  # (severity, text)
        self.mission_events: deque[tuple[str, int]] = deque(maxlen=256)  # ("reached" | "current", seq)
        self.mission: list[MissionItem] = []
        self.mission_current = 0
        self.mission_state = MissionState.NO_MISSION
        self.geofence = Geofence((), ())  # set by the fence upload (mavlink.mission)
        self.rally: tuple[RallyPoint, ...] = ()  # set by the rally upload
        self.armed = False
        self._task: FlightTask | None = None
        self._mode = Mode.HOLD
        self.offboard_in: InputStream[object] = InputStream()  # offboard setpoints (autopilot.tasks.offboard)
        self.manual_in: InputStream[object] = InputStream()  # stick inputs (autopilot.tasks.manual)
        self.target_in: InputStream[object] = InputStream()  # follow-me target (autopilot.tasks.follow_me)
        self.crashed: EndReason | None = None
        self.epoch_unix_s = 0.0  # wall time (Unix s) at simulated t = 0; set by whoever runs the clock
        self.flight_number = 0  # arming count since boot (FLIGHT_INFORMATION, log names)
        self.armed_at_s: float | None = None  # simulated time of the last arming, None when disarmed
        self.takeoff_at_s: float | None = None  # simulated time the last flight left the ground
        self.failures = Failures()  # injected failures (MAV_CMD_INJECT_FAILURE)
        self.failsafe = Failsafe()  # PX4's failsafe arbitration (autopilot.failsafe)
        self.terminated = False  # flight termination: rotors off until reboot
        self.gcs_heartbeat_s: float | None = None  # simulated time of the last GCS HEARTBEAT, None: never
        self.fence_breach: str | None = None  # why the vehicle is outside its fence now (FENCE_STATUS)
        self.fence_breach_count = 0
        self.fence_breach_s = 0.0  # simulated time of the last breach
        self._user_mode = Mode.HOLD  # the mode the operator wants (PX4's user intended mode)
        self._user_task: FlightTask | None = None  # ... and its task, whose input loss is a condition
        self._fs_mode = Mode.HOLD  # the mode after the failsafe's last look: any other is someone else's change
        self._fs_next_s = 0.0
        self.seed = seed  # the run's random seed (wind turbulence); a fleet gives vehicle i seed + i
        self.wind_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)  # the air's velocity at the vehicle now
        self._wind: WindField | None = None
        self._build(hover_state())
        self._retune_wind()
        self.estimation: Estimation | None = None  # noisy sensors and the estimator; None: exact, the truth
        if estimation:
            from mavquad.autopilot.estimation import Estimation  # its compiled kernels load only when used
            from mavquad.estimator import EstimatorParams

            self.estimation = Estimation(NoiseParams.from_values(self.values), EstimatorParams(), seed, self.home)
            self.estimation.reset(self.flight.x)
        self._estimate_flagged = ""  # the estimator fault already announced
        self._reset_navigation()

    # ----------------------------------------------------------------- construction
    def _build(self, x: FloatArray) -> None:
        name, vehicle, cparams, options = airframe.compose(self.values, self._vehicle, self._controller_params,
                                                           self._options)
        self.model = build_model(name, vehicle, options)
        self.controller = build_controller(cparams, vehicle)
        every = 1 if cparams.rate_hz <= 0 else max(1, round(1 / (cparams.rate_hz * self.dt_s)))
        old = getattr(self, "flight", None)
        self.flight = Flight(self.model, self.controller, x, self.dt_s, every)
        self._nav_ticks = max(1, round(1.0 / (NAV_RATE_HZ * self.flight.tick_s)))
        self._tick_s = self.flight.tick_s * self._nav_ticks
        self._battery_every = max(1, round(BATTERY_PERIOD_S / self._tick_s))
        self._battery_ticks = 0
        if old is not None:
            self.flight.steps, self.flight.t_s = old.steps, old.t_s
        self._k_rotor = vehicle.rotor.torque_factor
        self._weight_n = vehicle.mass_kg * vehicle.gravity_m_s2
        self._idle = self.model.spins * IDLE_FRACTION * vehicle.hover_rotor_speed_rad_s()
        self._zero_rotors = np.zeros(4)  # disarmed
        rows = getattr(self, "_rows", None)
        self._bind(rows if rows is not None else ControlRows(1), getattr(self, "_row", 0))

    def _bind(self, rows: ControlRows, i: int) -> None:
        """Fly from row ``i`` of ``rows`` (its own rows, or a fleet's): the law, model and contact go in once."""
        self._rows, self._row = rows, i
        k = self.controller.constants
        rows.law[i] = LAW_PAPER_PD if isinstance(self.controller, PaperPD) else LAW_CASCADE
        rows.k[i, :] = 0.0
        rows.k[i, :len(k)] = k
        rows.kind[i] = self.model.kind
        rows.plant[i] = self.model.plant
        rows.contact[i] = self.flight.contact
        rows.x[i] = self.flight.x
        rows.on_ground[i] = self.flight.on_ground
        rows.active[i] = True
        rows.command[i] = self._command_row = CMD_FIXED
        rows.w_fixed[i] = self._fixed_row_of = self._zero_rotors
        rows.mask[i] = 1.0
        self._mask_row_of: FloatArray | None = None
        self._sp_row_of: ControlSetpoint | None = None
        self._x_row: FloatArray | None = self.flight.x
        self._plant_row_of = self.model.plant
        self._nav_of: FloatArray | None = None
        self._nav_list: list[float] = []

    @property
    def nav_ticks(self) -> int:
        """Controller samples per :meth:`tick` (one navigation period)."""
        return self._nav_ticks

    def _reset_navigation(self) -> None:
        x = self.flight.x
        self.follower = PathFollower((x[0], x[1], x[2]), x[5])
        self._target: tuple[float, float, float] = (x[0], x[1], x[2])
        self._yaw_target: float | None = None
        self._wants_air = False
        self._descending = False
        self._ground_time = 0.0
        self._landed_time: float | None = None
        self._hold_until: float | None = None
        self._rtl_phase = 0
        self._rtl_dest = (0.0, 0.0)  # where RTL lands: home or a rally point (RTL_TYPE)
        self._speed_override: float | None = None
        self._sp: ControlSetpoint = Setpoint((x[0], x[1], x[2]), yaw_rad=x[5])

    # ----------------------------------------------------------------- queries
    @property
    def mode(self) -> Mode:
        return self._mode

    @mode.setter
    def mode(self, mode: Mode) -> None:
        """Every mode change goes through here: leaving a flight task hands the follower the vehicle's motion."""
        if self._task is not None and mode is not self._task.mode:
            self._task = None
            x = self.x
            self.follower.reset((x[0], x[1], x[2]), x[5], (x[6], x[7], x[8]))
            self._wants_air = self.armed and self.in_air
        self._mode = mode

    @property
    def setpoint(self) -> ControlSetpoint:
        """What the controller is tracking now (a position, attitude or rate setpoint)."""
        return self._sp

    @property
    def task(self) -> FlightTask | None:
        """The flight task flying the vehicle, None in the AUTO modes."""
        return self._task

    @property
    def t_s(self) -> float:
        return self.flight.t_s

    @property
    def x(self) -> FloatArray:
        """The state the autopilot knows (``mavquad.state`` layout): its estimate, or the truth with exact sensors."""
        return self.flight.x if self.estimation is None else self.estimation.state

    @property
    def truth(self) -> FloatArray:
        """The true state of the physics (``mavquad.state`` layout)."""
        return self.flight.x

    @property
    def nav_state(self) -> list[float]:
        """The state as the vehicle knows it (:attr:`x`) as plain floats, for telemetry (the MAVLink
        builders do scalar arithmetic on it)."""
        x = self.x
        if x is not self._nav_of:
            self._nav_of, self._nav_list = x, x.tolist()
        return self._nav_list

    @property
    def landed(self) -> Landed:
        if self._task is not None:
            return Landed.ON_GROUND if self.flight.on_ground else Landed.IN_AIR
        if self.flight.on_ground and not (self.armed and self._wants_air):
            return Landed.ON_GROUND
        if self.flight.on_ground or (self.mode is Mode.TAKEOFF and self.x[2] > self._target[2] + 0.5):
            return Landed.TAKEOFF
        return Landed.LANDING if self._descending else Landed.IN_AIR

    @property
    def in_air(self) -> bool:
        return not self.flight.on_ground

    @property
    def hover_thrust_n(self) -> float:
        """Collective thrust that holds the vehicle's weight, m g (N)."""
        return self._weight_n

    def thrust_n(self, normalised: float) -> float:
        """Collective thrust (N) for a normalised 0..1 command, linear with MPC_THR_HOVER hovering (PX4)."""
        return max(0.0, min(1.0, normalised)) * self._weight_n / self.values["MPC_THR_HOVER"]

    def rotor_power_w(self) -> float:
        """Aerodynamic shaft power of all rotors, k |w|^3 summed (W)."""
        w = self.flight.w
        return self._k_rotor * (abs(w[0]) ** 3 + abs(w[1]) ** 3 + abs(w[2]) ** 3 + abs(w[3]) ** 3)

    def limits(self) -> Limits:
        """The navigator's speed and acceleration limits as the parameters say now."""
        return self._limits()

    def _limits(self) -> Limits:
        """The follower's limits; rebuilt only when a parameter, the speed or the descent changes."""
        key = (self._speed_override, self._descending, self._values_version)
        if key != self._limits_key:
            self._limits_key, self._limits_cache = key, self._make_limits()
        return self._limits_cache

    def _make_limits(self) -> Limits:
        v = self.values
        cruise = self._speed_override if self._speed_override is not None else v["MPC_XY_CRUISE"]
        down = v["MPC_LAND_SPEED"] if self._descending else v["MPC_Z_VEL_MAX_DN"]
        return Limits(horizontal_m_s=cruise, up_m_s=v["MPC_Z_VEL_MAX_UP"], down_m_s=down,
                      accel_m_s2=v["MPC_ACC_HOR"], yaw_rate_rad_s=math.radians(v["MPC_YAWRAUTO_MAX"]))

    def _say(self, text: str, severity: str = "info") -> None:
        self.events.append((severity, text))

    # ----------------------------------------------------------------- commands
    def arm(self, force: bool = False) -> Outcome:
        if self.armed:
            return OK
        if self.crashed is not None:
            return denied(f"Arming denied: vehicle crashed ({self.crashed.value}); reboot to reset")
        if self.in_air and not force:
            return denied("Arming denied: not on the ground")
        charge = self.failures.battery(self.battery).charge_state  # what the battery monitor reports
        if charge in (ChargeState.CRITICAL, ChargeState.EMERGENCY) and not force:
            return denied(f"Arming denied: battery level {charge.value}")  # PX4's batteryCheck: critical or worse
        if self.terminated:
            return denied("Arming denied: flight terminated; reboot to reset")
        failed = [u.value for u in (Unit.GYRO, Unit.ACCEL, Unit.GPS) if self.failures.off(u)]
        if failed and not force:
            return denied(f"Arming denied: {', '.join(failed)} failed")  # PX4's preflight sensor checks
        if not force and self.values["GF_ACTION"] != 0 and self.geofence.breach(self.x[:3].tolist(), 0.0, self.values):
            return denied("Arming denied: vehicle outside geofence")  # PX4's geofence arming check
        self.armed = True
        self._wants_air = self._task is not None  # a flight task flies whenever armed, as in start_task
        self._landed_time = None
        self.flight_number += 1
        self.armed_at_s, self.takeoff_at_s = self.t_s, None
        if charge is ChargeState.LOW:
            self._say("Low battery level", "warning")  # PX4 arms at LOW with a warning
        self._say("Armed")
        return OK

    def disarm(self, force: bool = False) -> Outcome:
        if not self.armed:
            return OK
        if self.in_air and not force:
            return denied("Disarming denied: vehicle in the air (use force to kill)")
        self.armed = False
        self._wants_air = False
        self._descending = False
        self.mode = Mode.HOLD
        self.armed_at_s = None
        self._say("Disarmed")
        return OK

    def set_mode(self, mode: Mode) -> Outcome:
        """Switch mode the way PX4 does for DO_SET_MODE."""
        factory = TASKS.get(mode)
        if factory is not None:
            task = factory(self)
            return task if isinstance(task, Outcome) else self.start_task(task)
        if mode is Mode.HOLD:
            return self.hold()
        if mode is Mode.MISSION:
            return self.start_mission()
        if mode is Mode.RTL:
            return self.return_to_launch()
        if mode is Mode.LAND:
            return self.land()
        if mode is Mode.TAKEOFF:
            return self.takeoff()
        return denied(f"Mode {mode.value} needs its own command")

    def start_task(self, task: FlightTask) -> Outcome:
        """Hand the vehicle to ``task`` (a mode of :mod:`mavquad.autopilot.tasks`)."""
        if self.crashed is not None:
            return denied(f"Mode {task.mode.value} denied: vehicle crashed")
        if self.mode is Mode.MISSION and self.mission_state is MissionState.ACTIVE:
            self.mission_state = MissionState.PAUSED
        self.mode = task.mode  # leaves any previous task first
        self._task = task
        self._wants_air = self.armed
        self._descending = False
        self._landed_time = None
        return OK

    def hold(self) -> Outcome:
        if self.mode is Mode.MISSION and self.mission_state is MissionState.ACTIVE:
            self.mission_state = MissionState.PAUSED
        self.mode = Mode.HOLD
        self._descending = False
        self._hold_here()
        return OK

    def _hold_here(self) -> None:
        """Brake at the acceleration limit and hold where the setpoint stops (PX4 Hold/Pause)."""
        self._target = self.follower.stopping_point(self._limits().accel_m_s2)
        self._yaw_target = None

    def takeoff(self, alt_rel_m: float | None = None) -> Outcome:
        if not self.armed:
            return denied("Takeoff denied: disarmed")
        if self.in_air:
            return denied("Takeoff denied: already flying")
        alt = self.values["MIS_TAKEOFF_ALT"] if alt_rel_m is None else alt_rel_m
        if not 0.5 <= alt <= 1000.0:
            return denied(f"Takeoff denied: altitude {alt:.1f} m out of range")
        x = self.x
        self.follower.reset((x[0], x[1], x[2]), x[5])
        self._target = (x[0], x[1], -alt)
        self._yaw_target = None
        self._wants_air, self._descending = True, False
        self.mode = Mode.TAKEOFF
        self._say(f"Takeoff to {alt:.1f} m")
        return OK

    def land(self) -> Outcome:
        if not self.in_air:
            self._wants_air = False
            return OK
        self.mode = Mode.LAND
        self._start_landing(None)
        self._say("Landing")
        return OK

    def _start_landing(self, at: tuple[float, float] | None) -> None:
        p = self.follower.pos if at is None else (at[0], at[1])
        self._target = (p[0], p[1], BELOW_GROUND_M)
        self._descending = True

    def return_to_launch(self) -> Outcome:
        if not self.armed:
            return denied("RTL denied: disarmed")
        if not self.in_air:
            return denied("RTL denied: landed")
        self.mode = Mode.RTL
        self._rtl_phase = 0
        alt = max(-self.x[2], self.values["RTL_RETURN_ALT"])
        p = self.follower.pos
        self._target = (p[0], p[1], -alt)
        self._descending = False
        dest = rtl_destination(p, self.rally, (0.0, 0.0, 0.0), int(self.values["RTL_TYPE"]))
        self._rtl_dest = (dest[0], dest[1])
        where = "launch" if self._rtl_dest == (0.0, 0.0) else f"rally point ({dest[0]:.1f}, {dest[1]:.1f})"
        self._say(f"Returning to {where} at {alt:.1f} m")
        return OK

    def goto(self, north: float, east: float, down: float, yaw_rad: float | None) -> Outcome:
        if not self.armed or not self.in_air:
            return Outcome(Verdict.TEMPORARILY_REJECTED, "Reposition rejected: not flying")
        if self.values["GF_ACTION"] >= 2 and self.geofence.breach((north, east, down), 0.0, self.values):
            return denied("Reposition is outside geofence")  # PX4 navigator: checked unless GF_ACTION none/warn
        self.hold()
        self._target = (north, east, down)
        self._yaw_target = yaw_rad
        return OK

    def change_speed(self, speed_m_s: float | None) -> Outcome:
        """Horizontal speed for missions and gotos; None: back to MPC_XY_CRUISE."""
        if speed_m_s is not None and not 0.1 <= speed_m_s <= 20.0:
            return denied(f"Speed {speed_m_s} m/s out of range 0.1..20")
        self._speed_override = speed_m_s
        return OK

    # ----------------------------------------------------------------- mission
    def set_mission(self, items: list[MissionItem]) -> None:
        """Replace the mission (called only once an upload is complete and valid)."""
        if self.mode is Mode.MISSION:
            self.hold()
        self.mission = list(items)
        self.mission_current = 0
        self.mission_state = MissionState.NOT_STARTED if items else MissionState.NO_MISSION
        self.mission_events.append(("current", 0))

    def set_current(self, seq: int) -> Outcome:
        if not 0 <= seq < max(1, len(self.mission)):
            return denied(f"Mission item {seq} does not exist")
        self.mission_current = seq
        self._hold_until = None
        if self.mission_state is MissionState.COMPLETE:
            self.mission_state = MissionState.PAUSED
        self.mission_events.append(("current", seq))
        return OK

    def start_mission(self, first: int | None = None) -> Outcome:
        if not self.mission:
            return denied("Mission start denied: no mission")
        if not self.armed:
            return denied("Mission start denied: disarmed")
        violation = mission_violation(self.geofence, [(i.seq, i.target_ned) for i in self.mission], self.values)
        if violation is not None:
            return denied(f"Mission start denied: {violation}")  # PX4: the mission is infeasible
        if first is not None:
            out = self.set_current(first)
            if not out.ok:
                return out
        if self.mission_state is MissionState.COMPLETE:
            self.set_current(0)
        self.mode = Mode.MISSION
        self.mission_state = MissionState.ACTIVE
        self._wants_air = True
        self._descending = False
        self._speed_override = None
        if not self.in_air:
            x = self.x
            self.follower.reset((x[0], x[1], x[2]), x[5])
        self.mission_events.append(("current", self.mission_current))
        self._say(f"Mission started at item {self.mission_current}")
        return OK

    def _advance_mission(self) -> None:
        seq = self.mission_current
        self.mission_events.append(("reached", seq))
        self._hold_until = None
        if seq + 1 >= len(self.mission):
            self.mission_state = MissionState.COMPLETE
            self.mission_events.append(("current", seq))
            self._say("Mission finished")
            if self.mode is Mode.MISSION and not self._descending:
                self.mode = Mode.HOLD
                self._hold_here()
            return
        self.mission_current = seq + 1
        self.mission_events.append(("current", seq + 1))

    def _reached(self, target: tuple[float, float, float], radius: float, yaw: float) -> bool:
        x = self.x
        dist = math.sqrt((x[0] - target[0]) ** 2 + (x[1] - target[1]) ** 2 + (x[2] - target[2]) ** 2)
        yaw_ok = math.isnan(yaw) or abs(wrap_pi(yaw - x[5])) < math.radians(self.values["MIS_YAW_ERR"])
        return dist <= radius and yaw_ok

    def _mission_tick(self) -> None:
        for _ in range(len(self.mission) + 1):  # instant items complete within one tick
            if self.mission_state is not MissionState.ACTIVE:
                return
            item = self.mission[self.mission_current]
            if item.nav is Nav.CHANGE_SPEED:
                self._speed_override = None if math.isnan(item.speed_m_s) else item.speed_m_s
                self._advance_mission()
                continue
            if item.nav is Nav.RETURN_TO_LAUNCH:
                self._advance_mission()
                self.return_to_launch()
                return
            if item.nav is Nav.LAND:
                self._mission_land(item)
                return
            self._mission_goto(item)
            return

    def _mission_goto(self, item: MissionItem) -> None:
        if item.nav is Nav.DELAY:
            target = (self.follower.pos[0], self.follower.pos[1], self.follower.pos[2])
        elif item.nav is Nav.TAKEOFF:
            assert item.target_ned is not None
            target = (self.follower.pos[0], self.follower.pos[1], item.target_ned[2])
        else:
            assert item.target_ned is not None
            target = item.target_ned
        self._target = target
        self._yaw_target = None if math.isnan(item.yaw_rad) else item.yaw_rad
        radius = item.acceptance_radius_m or self.values["NAV_ACC_RAD"]
        if self._hold_until is None and (item.nav is Nav.DELAY or self._reached(target, radius, item.yaw_rad)):
            self._hold_until = self.t_s + item.hold_s
        if self._hold_until is not None and self.t_s >= self._hold_until:
            self._advance_mission()

    def _mission_land(self, item: MissionItem) -> None:
        if not self._descending:
            at = None if item.target_ned is None else (item.target_ned[0], item.target_ned[1])
            p = self.follower.pos if at is None else at
            if math.hypot(self.x[0] - p[0], self.x[1] - p[1]) > 0.5:
                self._target = (p[0], p[1], self.follower.pos[2])  # first fly over the landing point
                self._yaw_target = None if math.isnan(item.yaw_rad) else item.yaw_rad
                return
            self._start_landing(at)

    # ----------------------------------------------------------------- parameters
    def set_param(self, name: str, value: float) -> float:
        """Set tunable ``name``; returns the stored value or raises TunableError (old value kept)."""
        t = by_name(name)
        value = t.check(value)
        if t.group in ("airframe", PACK) and (self.armed or self.in_air):
            what = "battery" if t.group == PACK else "airframe"
            raise TunableError("busy", f"{name}: the {what} can change only between flights (disarmed)")
        if t.group in ("paper_pd", "cascade") and getattr(self._controller_params, t.group) is None:
            raise TunableError("busy", f"{name}: the active controller is not {t.group}")
        old = self.values[name]
        self.values[name] = value
        self._values_version += 1
        if t.group == "wind" and value != old:
            try:
                self._retune_wind()
            except ValueError as exc:  # a combination WindParams refuses: the old value stays
                self.values[name] = old
                self._retune_wind()
                raise TunableError("range", f"{name}: {exc}") from None
        if t.group == "noise" and value != old and self.estimation is not None:
            self.estimation.retune(NoiseParams.from_values(self.values), self.seed)
        if t.group in BATTERY_GROUPS and value != old:
            self.battery = self.battery.retuned(self.values, pack_changed=t.group == PACK)
        if t.group in ("airframe", "paper_pd", "cascade") and value != old:
            try:
                self._build(self.x)
            except ValueError as exc:
                self.values[name] = old
                self._build(self.x)
                raise TunableError("range", f"{name}: {exc}") from None
        return value

    def reboot(self) -> None:
        """Back to home, on the ground, disarmed, battery full (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN)."""
        t = self.flight.t_s
        steps = self.flight.steps
        self.armed = False
        self.mode = Mode.HOLD
        self.crashed = None
        self.terminated = False
        self.failures.clear()
        self.failsafe.reset()
        self._user_mode, self._user_task, self._fs_mode = Mode.HOLD, None, Mode.HOLD
        self.battery = Battery(self.battery.params)
        self._build(hover_state())
        self.flight.t_s, self.flight.steps = t, steps
        if self.estimation is not None:
            self.estimation.reset(self.flight.x)
            self._estimate_flagged = ""
        self._reset_navigation()
        self._say("Rebooted: on the ground at home")

    # ----------------------------------------------------------------- stepping
    def _write_command(self) -> None:
        """This period's control row: the setpoint the law tracks, or the rotors held (disarmed, idle)."""
        rows, i = self._rows, self._row
        mask = self.failures.motor_mask  # an injected motor failure: that rotor produces nothing
        if not self.armed or self.terminated:
            command, fixed = CMD_FIXED, self._zero_rotors
        elif self.flight.on_ground and not self._wants_air:
            command, fixed = CMD_FIXED, self._idle if mask is None else self._idle * mask
        else:
            command, fixed = CMD_CONTROL, None
            if self._sp is not self._sp_row_of:  # a holding vehicle's setpoint is the same object
                rows.mode[i] = setpoint_into(self._sp, rows.sp[i])
                self._sp_row_of = self._sp
        if fixed is not None and fixed is not self._fixed_row_of:
            rows.w_fixed[i] = self._fixed_row_of = fixed
        if command != self._command_row:
            rows.command[i] = self._command_row = command
        if mask is not self._mask_row_of:
            rows.mask[i] = 1.0 if mask is None else mask
            self._mask_row_of = mask

    def _navigate(self, dt: float) -> None:
        task = self._task
        if task is not None:
            lost = task.input_lost(self)
            if lost is not None and not self.armed:  # disarmed, PX4 takes no failsafe action: the mode just ends
                self._say(lost[1], "warning")
                self.hold()
            elif lost is not None:
                self._failsafe_tick()  # the loss is a failsafe condition (autopilot.failsafe): act on it now
            if self._task is task:  # alive, or the operator flies it on regardless
                self._sp = task.update(self, dt)
                return
        if self.mode is Mode.MISSION:
            self._mission_tick()
        elif self.mode is Mode.TAKEOFF and self._reached(self._target, 0.5, math.nan):
            self.mode = Mode.HOLD
            self._say("Takeoff complete")
        elif self.mode is Mode.RTL:
            self._rtl_tick()
        self._sp = self.follower.update(self._target, self._yaw_target, self._limits(), dt)

    # ----------------------------------------------------------------- failsafes
    def gcs_heartbeat(self) -> None:
        """A ground station's HEARTBEAT arrived now (simulated time, as PX4 SITL in lockstep)."""
        self.gcs_heartbeat_s = self.t_s

    def _conditions(self) -> dict[str, str]:
        """The failing failsafe conditions (autopilot.failsafe.POLICY) and their detail text."""
        out: dict[str, str] = {}
        v, f = self.values, self.failures
        task = self._user_task
        if task is not None and task.input_lost(self) is not None:
            out["offboard_lost" if task.mode is Mode.OFFBOARD else "manual_control_lost"] = ""
        if self.manual_in.age_s(self.t_s) > v["COM_RC_LOSS_T"]:  # in every mode, as PX4 (COM_RCL_EXCEPT)
            out["manual_control_lost"] = ""
        if self.gcs_heartbeat_s is not None and self.t_s - self.gcs_heartbeat_s > v["COM_DL_LOSS_T"]:
            out["gcs_connection_lost"] = ""
        state = f.battery(self.battery).charge_state
        if state is not ChargeState.OK:
            out[f"battery_{state.value}"] = ""
        breach = self.geofence.breach(self.x[:3].tolist(), 0.0, v) if self.armed else None
        if breach is not None:
            out["geofence_breached"] = breach
            if self.fence_breach is None:
                self.fence_breach_count += 1
                self.fence_breach_s = self.t_s
        self.fence_breach = breach
        # with the estimator a lost GPS is its no_gps, after EKF2_NOAID_TOUT of dead reckoning (PX4)
        if f.off(Unit.GPS) and self.estimation is None and self._user_mode not in _NO_POSITION_MODES:
            out["position_invalid"] = ""
        if f.off(Unit.GYRO) or f.off(Unit.ACCEL):
            out["attitude_invalid"] = ""
        if self.estimation is not None:
            self._estimator_conditions(out)
        return out

    def _estimator_conditions(self, out: dict[str, str]) -> None:
        """A diverged estimate is an invalid attitude, one without GPS an invalid position; each said once."""
        assert self.estimation is not None
        h = self.estimation.health
        if h.diverged:
            out["attitude_invalid"] = h.reason
        elif h.no_gps and self._user_mode not in _NO_POSITION_MODES:
            out["position_invalid"] = h.reason
        fault = "diverged" if h.diverged else "no GPS" if h.no_gps else ""
        if fault != self._estimate_flagged:
            if fault:
                self._say(f"Estimator {fault}: {h.reason}", "critical" if h.diverged else "warning")
            else:
                self._say("Estimator healthy again", "info")
            self._estimate_flagged = fault

    def _failsafe_tick(self) -> None:
        """Evaluate the conditions, let the failsafe arbitrate, apply its action (or resume the operator's mode)."""
        self._fs_next_s = self.t_s + FAILSAFE_PERIOD_S
        changed = self.mode is not self._fs_mode  # changed by the operator (or the navigator), not by us
        if changed and self.mode is Mode.HOLD and self._landed_time is not None:
            changed = False  # the land detector's Hold on touchdown is no operator takeover
        if changed:
            self._user_mode, self._user_task = self.mode, self._task
        before = self.failsafe.action
        sel = self.failsafe.update(self._conditions(), self.values, t_s=self.t_s, armed=self.armed,
                                   mode_changed=changed, user_mode=self._user_mode)
        for severity, text in sel.notices:
            self._say(text, severity)
        action = sel.action
        if action is Action.TERMINATE:
            self.terminated, self._wants_air = True, False
            if self.armed and self.flight.on_ground:
                self.disarm(force=True)
        elif action is Action.DISARM and self.armed and self.flight.on_ground:
            self.disarm(force=True)
        elif action > Action.WARN and (action is not before or changed):
            for mode in _ACTION_MODES[action]:  # Hold again even in Hold: it stops a goto where the vehicle is
                if (self.mode is mode and mode is not Mode.HOLD) or self.set_mode(mode).ok:
                    break
        elif before > Action.WARN >= action and not changed and self.armed and self.mode is not self._user_mode:
            self.set_mode(self._user_mode)  # the condition cleared: back to what the operator flew (PX4)
        self._fs_mode = self.mode

    def _rtl_tick(self) -> None:
        if self._rtl_phase == 0 and self._reached(self._target, 0.5, math.nan):
            self._rtl_phase = 1
            self._target = (*self._rtl_dest, self._target[2])
        elif self._rtl_phase == 1 and self._reached(self._target, 0.5, math.nan):
            self._rtl_phase = 2
            self._start_landing(self._rtl_dest)

    def _update_landing(self) -> None:
        on_ground = self.flight.on_ground
        self._ground_time = self._ground_time + self.tick_s if on_ground else 0.0
        if self._task is not None:  # a task keeps its mode on the ground; the land detector only disarms
            if not on_ground:
                self._landed_time = None
            elif (self._landed_time is None and self.takeoff_at_s is not None
                  and self._ground_time >= LANDED_CONFIRM_S):
                self._landed_time = self.t_s
                self._say("Landing detected")
        elif self._descending and self._ground_time >= LANDED_CONFIRM_S:
            self._descending = False
            self._wants_air = False
            self._landed_time = self.t_s
            x = self.x
            self.follower.reset((x[0], x[1], x[2]), x[5])
            self._target = (x[0], x[1], x[2])
            self._say("Landing detected")
            if self.mode is Mode.MISSION and self.mission_state is MissionState.ACTIVE:
                self._advance_mission()
            self.mode = Mode.HOLD
        if (self.armed and self._landed_time is not None and on_ground
                and self.t_s - self._landed_time >= self.values["COM_DISARM_LAND"]):
            self._landed_time = None
            self.disarm()

    @property
    def tick_s(self) -> float:
        """Simulated seconds per :meth:`tick` (one outer-loop period, 1 / NAV_RATE_HZ)."""
        return self._tick_s

    def _retune_wind(self) -> None:
        """The wind field of the SIM_WIND_* parameters (None in calm air: the physics then sees exactly 0)."""
        params = WindParams(**{t.field: self.values[t.name] for t in TUNABLES if t.group == "wind"},
                            seed=self.seed)
        self._wind = None if params.calm else WindField(params)
        if self._wind is None:
            self._set_wind((0.0, 0.0, 0.0))

    def _set_wind(self, wind: tuple[float, float, float]) -> None:
        """The air velocity the physics uses for the next period (the plant's wind slots, here and in the row)."""
        self.wind_ned = wind
        self.model.plant[kernels.WIND:kernels.WIND + 3] = wind
        self._rows.plant[self._row, kernels.WIND:kernels.WIND + 3] = wind

    def prepare_tick(self) -> None:
        """The outer loop's first half: navigation, then this vehicle's control row for :func:`inner_loop.step`."""
        if self.crashed is not None:
            return
        rows, i = self._rows, self._row
        if self._wind is not None:  # sampled along the path once per period, held over it
            self._set_wind(self._wind.sample(self.t_s, self.flight.x[:3].tolist(), self.flight.x[6:9].tolist(),
                                             self._tick_s))
        est = self.estimation
        if est is not None:
            est.step(self, self._tick_s, gps_on=not self.failures.off(Unit.GPS))
            error = est.state - self.flight.x
            error[5] = wrap_pi(error[5])
            rows.error[i] = error
            rows.estimate[i] = 1
        self._navigate(self._tick_s)
        self._write_command()
        if self.flight.x is not self._x_row:  # set from outside (reboot, rebuild): the row follows
            rows.x[i] = self._x_row = self.flight.x
            rows.on_ground[i] = self.flight.on_ground
        plant = self.model.plant
        if plant is not self._plant_row_of:
            rows.plant[i] = plant
            self._plant_row_of = plant

    def finish_tick(self, x: FloatArray, w: FloatArray, ints: list[int]) -> None:
        """The outer loop's second half, with this vehicle's row as :func:`inner_loop.step` left it (state,
        rotor speeds, int slots): the new state, then battery, landing and failsafe logic."""
        flight = self.flight
        if self.crashed is not None:
            flight.steps += flight.controller_every * self._nav_ticks
            flight.t_s = flight.steps * self.dt_s
            return
        self._x_row = flight.x = x
        flight.w = w
        flight.on_ground = ints[I_GROUND] != 0
        flight.steps += ints[I_TAKEN]
        flight.t_s = flight.steps * self.dt_s
        status = ints[I_STATUS]
        if self.takeoff_at_s is None and self.armed and not flight.on_ground:
            self.takeoff_at_s = self.t_s
        if self._battery_ticks == 0:  # the pack changes slowly: drained for the next ~20 ms at today's power
            self.battery.drain(self.rotor_power_w() if self.armed else 0.0, self._battery_every * self.tick_s)
        self._battery_ticks = (self._battery_ticks + 1) % self._battery_every
        if status != kernels.STATUS_OK:
            end = STATUS_END[status]
            self._crash(end, end.value)
            return
        self._update_landing()
        if self.t_s >= self._fs_next_s:
            self._failsafe_tick()

    def crash_collision(self, detail: str) -> None:
        """Another vehicle hit this one (``autopilot.fleet``): the flight ends as a crash, rotors stopped."""
        if self.crashed is None:
            self._crash(EndReason.CRASH_COLLISION, detail)

    def _crash(self, end: EndReason, detail: str) -> None:
        self._rows.active[self._row] = False  # its physics stops where it crashed
        self.flight.end = self.crashed = end
        self.armed, self.armed_at_s = False, None
        self._wants_air = False
        self._say(f"Vehicle crashed: {detail} at t = {self.t_s:.2f} s", "critical")

    def tick(self) -> None:
        """Advance one navigation period: navigation, ``nav_ticks`` controller samples and their physics, logic.

        This steps this autopilot's own rows; the vehicles of a :class:`~mavquad.autopilot.fleet.Fleet` are
        stepped by the fleet."""
        tick_all((self,), self._rows)


def tick_all(autopilots: Sequence[Autopilot], rows: ControlRows) -> None:
    """One navigation period of ``autopilots``, bound to ``rows``: each outer loop's first half, one compiled
    step of all the rows, one read-back, each outer loop's second half."""
    for ap in autopilots:
        ap.prepare_tick()
    first = autopilots[0]
    step(rows, first.dt_s, first.flight.controller_every, first.nav_ticks)
    xs, ws, ints = rows.x.copy(), rows.w.copy(), rows.i.tolist()
    for ap in autopilots:
        i = ap._row
        ap.finish_tick(xs[i], ws[i], ints[i])
