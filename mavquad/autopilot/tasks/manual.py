"""Manual flight from stick input: Position (POSCTL), Altitude (ALTCTL) and Stabilized, as PX4 flies them.

The sticks arrive on ``ap.manual_in`` as :class:`Sticks` (the MAVLink layer turns MANUAL_CONTROL
into them); docs/manual-control.md has the meaning of each stick per mode and every parameter.

- **Position** is PX4's default ``MPC_POS_MODE`` 4, "acceleration based" (FlightTaskManualAcceleration,
  StickAccelerationXY): the horizontal sticks, rotated by the heading, demand an acceleration up to
  2 ``MPC_ACC_HOR`` (jerk-limited by ``MPC_JERK_MAX``) against a virtual drag that caps the speed at
  ``MPC_VEL_MANUAL`` and, with the sticks centred, brakes harder (the "brake boost") until the
  velocity setpoint is zero; the position setpoint, which travels with it, then stays: the hold.
- **Altitude** (FlightTaskManualAltitude): the horizontal sticks are a tilt, ``tan(MPC_MAN_TILT_MAX) g``
  of horizontal acceleration at full deflection, with no position or velocity loop: the vehicle keeps
  its momentum.
- Both: the throttle stick around its centre (deadzone ``MPC_HOLD_DZ``, curve ``MPC_Z_MAN_EXPO``) is
  a climb or sink rate up to ``MPC_Z_VEL_MAX_UP`` / ``_DN``, reached with ``MPC_ACC_UP_MAX`` /
  ``MPC_ACC_DOWN_MAX`` and ``MPC_JERK_MAX`` (ManualAltitudeSmoothVel); centred, the altitude is locked
  once the climb rate is zero. The yaw stick is a yaw rate up to ``MPC_MAN_Y_MAX`` (filtered by
  ``MPC_MAN_Y_TAU``); centred, the heading is held. On the ground the rotors idle until the throttle
  stick passes 65 % (PX4's takeoff threshold); a touchdown with the stick low idles them again, and
  the autopilot's land detector disarms.
- **Stabilized** (mc_att_control's manual attitude): roll and pitch sticks are the tilt (axis-angle,
  at most ``MPC_MAN_TILT_MAX``), the yaw stick a yaw rate, the throttle a collective thrust through
  PX4's throttle curve (``MPC_THR_CURVE``: ``MPC_MANTHR_MIN`` at the bottom, ``MPC_THR_HOVER`` at the
  centre, ``MPC_THR_MAX`` at the top).

The stick-to-target mapping runs once per new input; each tick does only the integrations, in plain
floats. Every mode needs sticks arriving to start, and falls back to ``NAV_RCL_ACT``'s mode once none
came for ``COM_RC_LOSS_T`` of simulated time.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mavquad.autopilot.modes import Mode, Outcome, denied
from mavquad.control.reference import AttitudeSetpoint, Setpoint

if TYPE_CHECKING:
    from mavquad.autopilot.vehicle import Autopilot

__all__ = ["AltitudeTask", "PositionTask", "StabilizedTask", "Sticks", "altitude_task", "expo_deadzone",
           "position_task", "stabilized_task", "sticks_alive", "throttle_curve"]

ONE_G = 9.80665  # PX4 CONSTANTS_ONE_G, m/s^2: the stick-tilt and tilt-limit scale
FLT_EPSILON = 1.1920929e-07  # PX4 compares squared norms of setpoints against it
TAKEOFF_STICK = 0.65  # throttle stick (0..1) above which the vehicle takes off (PX4 _checkTakeoff)
YAW_RESET_STICK = 0.05  # Stabilized: throttle below this keeps the heading setpoint on the vehicle (PX4)
BRAKE_BOOST_TAU_S = 0.8  # StickAccelerationXY's brake-boost filter time constant
YAW_RATE_LOCK = 0.001  # rad/s: below this the filtered yaw-rate setpoint counts as no yaw input (PX4)
YAW_LEAD_MAX = 0.5  # rad: how far the turning heading setpoint may run ahead of the vehicle

# NAV_RCL_ACT -> fallback mode. PX4: 1 Hold, 2 Return, 3 Land; 0 "disabled" (and undefined values) leave
# the mode without its sticks and PX4's mode fallback ends in Return. 5 Terminate and 6 Disarm come with
# the failsafe work: until then they land.
RC_LOSS_ACTION = {0: Mode.RTL, 1: Mode.HOLD, 2: Mode.RTL, 3: Mode.LAND, 5: Mode.LAND, 6: Mode.LAND}
_MODE_NAME = {Mode.RTL: "Return", Mode.HOLD: "Hold", Mode.LAND: "Land"}


@dataclass(frozen=True, slots=True)
class Sticks:
    """One manual input, normalised as PX4's manual_control_setpoint (MANUAL_CONTROL / 1000).

    ``roll`` +right, ``pitch`` +forward (nose down), ``yaw`` +clockwise seen from above, each -1..1;
    ``throttle`` 0..1 with 0.5 the centre (hold altitude / hover).
    """

    roll: float = 0.0
    pitch: float = 0.0
    yaw: float = 0.0
    throttle: float = 0.5


def expo_deadzone(v: float, expo: float, deadzone: float) -> float:
    """PX4's math::expo_deadzone: zero within ``deadzone``, rescaled to reach 1 at full stick, then cubic blend."""
    v = max(-1.0, min(1.0, v))
    dz = max(0.0, min(0.99, deadzone))
    if abs(v) <= dz:
        return 0.0
    x = (v - math.copysign(dz, v)) / (1.0 - dz)
    e = max(0.0, min(1.0, expo))
    return (1.0 - e) * x + e * x * x * x


def throttle_curve(stick: float, values: dict[str, float]) -> float:
    """Normalised collective thrust for a 0..1 throttle stick (PX4 mc_att_control throttle_curve).

    MPC_THR_CURVE 1: linear MPC_MANTHR_MIN..MPC_THR_MAX; 0 and 2 (PX4: rescale to the hover-thrust
    estimate / parameter; here the two are the same, MPC_THR_HOVER): the centre gives MPC_THR_HOVER.
    """
    lo, hi = values["MPC_MANTHR_MIN"], values["MPC_THR_MAX"]
    if values["MPC_THR_CURVE"] == 1:
        return lo + (hi - lo) * stick
    hover = values["MPC_THR_HOVER"]
    if stick < 0.5:
        return lo + (hover - lo) * 2.0 * stick
    return hover + (hi - hover) * (2.0 * stick - 1.0)


def _unit_limited(x: float, y: float) -> tuple[float, float]:
    """(x, y) scaled back onto the unit circle if longer (PX4 limitStickUnitLengthXY)."""
    n = math.hypot(x, y)
    return (x / n, y / n) if n > 1.0 else (x, y)


def _wrap(a: float) -> float:
    return a if -math.pi <= a < math.pi else (a + math.pi) % (2.0 * math.pi) - math.pi


def _turn(yaw_sp: float, rate: float, dt: float, yaw_now: float) -> float:
    """The heading setpoint turned by ``rate`` for ``dt``, at most YAW_LEAD_MAX ahead of the vehicle.

    PX4 turns the setpoint freely (and controls the rate alone while the yaw stick moves); its
    attitude controller limits the yaw rate and weights yaw down when saturated. The simulator's
    controllers do neither, so an unbounded lead would saturate the rotors for seconds.
    """
    lead = max(-YAW_LEAD_MAX, min(YAW_LEAD_MAX, _wrap(yaw_sp + rate * dt - yaw_now)))
    return _wrap(yaw_now + lead)


def sticks_alive(ap: Autopilot) -> bool:
    """A stick input came within COM_RC_LOSS_T (s, simulated time)."""
    return ap.manual_in.value is not None and ap.manual_in.age_s(ap.t_s) <= ap.values["COM_RC_LOSS_T"]


class _Manual:
    """What the three modes share: the input stream, its loss, and re-scaling the sticks once per input."""

    mode: Mode

    def __init__(self, ap: Autopilot) -> None:
        self._input_t = math.nan  # stamp of the input the targets were computed from
        self._yaw = float(ap.x[5])  # heading setpoint, rad

    def input_lost(self, ap: Autopilot) -> tuple[Mode, str] | None:
        if ap.t_s - ap.manual_in.t_s <= ap.values["COM_RC_LOSS_T"]:
            return None
        # disarmed, PX4 takes no failsafe action: the mode just ends (Hold)
        mode = RC_LOSS_ACTION.get(int(ap.values["NAV_RCL_ACT"]), Mode.RTL) if ap.armed else Mode.HOLD
        return mode, f"Manual control lost: switching to {_MODE_NAME[mode]}"

    def update(self, ap: Autopilot, dt_s: float) -> Setpoint | AttitudeSetpoint:
        stream = ap.manual_in
        if stream.t_s != self._input_t:
            self._input_t = stream.t_s
            if isinstance(stream.value, Sticks):
                self._scale(ap, stream.value)
        return self._step(ap, dt_s)

    def _scale(self, ap: Autopilot, s: Sticks) -> None:
        """Turn a new input into this mode's targets (parameters are read here, so changes apply at once)."""
        raise NotImplementedError

    def _step(self, ap: Autopilot, dt_s: float) -> Setpoint | AttitudeSetpoint:
        raise NotImplementedError


class _Climbing(_Manual):
    """Altitude and Position: climb-rate throttle with altitude lock, yaw-rate stick with heading lock,
    takeoff by throttle and idle on the ground. Subclasses supply the horizontal channel."""

    def __init__(self, ap: Autopilot) -> None:
        super().__init__(ap)
        x = ap.x
        self._z = float(x[2])  # altitude setpoint (NED z, m): travels with the climb rate, held at zero rate
        self._vz, self._az = float(x[8]), 0.0  # smoothed climb-rate setpoint (NED, m/s) and its acceleration
        self._yaw_rate = 0.0  # filtered yaw-rate setpoint, rad/s
        self._yaw_locked = True
        self._vz_target = 0.0
        self._takeoff = False
        self._yaw_rate_target = 0.0
        self._yaw_tau = 0.08
        self._acc_up = self._acc_down = self._jerk = 1.0

    def _scale(self, ap: Autopilot, s: Sticks) -> None:
        v = ap.values
        dz = v["MPC_HOLD_DZ"]
        down = 1.0 - 2.0 * s.throttle  # PX4's stick z: +1 full down, -1 full up
        limit = v["MPC_Z_VEL_MAX_DN"] if down > 0.0 else v["MPC_Z_VEL_MAX_UP"]
        self._vz_target = expo_deadzone(down, v["MPC_Z_MAN_EXPO"], dz) * limit
        self._takeoff = s.throttle > TAKEOFF_STICK
        self._yaw_rate_target = expo_deadzone(s.yaw, v["MPC_YAW_EXPO"], dz) * math.radians(v["MPC_MAN_Y_MAX"])
        self._yaw_tau = v["MPC_MAN_Y_TAU"]
        self._acc_up, self._acc_down, self._jerk = v["MPC_ACC_UP_MAX"], v["MPC_ACC_DOWN_MAX"], v["MPC_JERK_MAX"]
        self._scale_xy(ap, s)

    def _step(self, ap: Autopilot, dt_s: float) -> Setpoint | AttitudeSetpoint:
        x = ap.x
        if not ap.in_air and not (ap.armed and self._takeoff):
            self._idle(ap)
            return AttitudeSetpoint(0.0, 0.0, self._yaw, 0.0)
        self._step_yaw(float(x[5]), dt_s)
        vz, az = self._step_z(dt_s)
        px, py, vx, vy, ax, ay = self._step_xy(ap, dt_s)
        return Setpoint((px, py, self._z), (vx, vy, vz), self._yaw, self._yaw_rate, (ax, ay, az))

    def _idle(self, ap: Autopilot) -> None:
        """On the ground, not taking off: every setpoint rests on the vehicle."""
        x = ap.x
        self._vz = self._az = self._yaw_rate = 0.0
        self._z = float(x[2])
        self._yaw, self._yaw_locked = float(x[5]), True
        self._reset_xy(ap)

    def _step_yaw(self, yaw_now: float, dt: float) -> None:
        """PX4 StickYaw: first-order filtered rate; heading locked on the vehicle once the rate is zero."""
        alpha = dt / max(self._yaw_tau + dt, 0.001)
        rate = self._yaw_rate = self._yaw_rate + alpha * (self._yaw_rate_target - self._yaw_rate)
        if abs(rate) > YAW_RATE_LOCK:
            self._yaw = _turn(self._yaw, rate, dt, yaw_now)
            self._yaw_locked = False
        elif not self._yaw_locked:
            self._yaw, self._yaw_locked = yaw_now, True

    def _step_z(self, dt: float) -> tuple[float, float]:
        """Jerk- and acceleration-limited climb rate towards the stick's, moving the altitude setpoint;
        once the rate is zero the altitude setpoint stays (PX4's altitude lock)."""
        target, vz, az = self._vz_target, self._vz, self._az
        dv = target - vz
        if dv != 0.0 or az != 0.0:
            jerk = self._jerk
            limit = self._acc_down if dv > 0.0 else self._acc_up
            want = math.copysign(min(limit, math.sqrt(2.0 * jerk * abs(dv))), dv)  # stops accelerating on target
            step = jerk * dt
            az += max(-step, min(step, want - az))
            vz += az * dt
            if (vz - target) * dv >= 0.0:  # reached (or crossed) the target rate
                vz, az = target, 0.0
            self._vz, self._az = vz, az
        self._z += vz * dt
        return vz, az

    def _heading(self, ap: Autopilot) -> float:
        """The frame the horizontal sticks turn with: the held heading, or the vehicle's while turning (PX4)."""
        return self._yaw if self._yaw_locked else float(ap.x[5])

    def _scale_xy(self, ap: Autopilot, s: Sticks) -> None:
        raise NotImplementedError

    def _reset_xy(self, ap: Autopilot) -> None:
        raise NotImplementedError

    def _step_xy(self, ap: Autopilot, dt: float) -> tuple[float, float, float, float, float, float]:
        """Horizontal position, velocity and acceleration setpoints (NED)."""
        raise NotImplementedError


class AltitudeTask(_Climbing):
    """ALTCTL: horizontal sticks are tilt (an acceleration feed-forward with no horizontal loop)."""

    mode = Mode.ALTCTL

    def __init__(self, ap: Autopilot) -> None:
        super().__init__(ap)
        self._tilt_xy = (0.0, 0.0)  # stick acceleration (forward, right), m/s^2

    def _scale_xy(self, ap: Autopilot, s: Sticks) -> None:
        fwd, right = _unit_limited(s.pitch, s.roll)
        k = math.tan(math.radians(ap.values["MPC_MAN_TILT_MAX"])) * ONE_G
        self._tilt_xy = (fwd * k, right * k)

    def _reset_xy(self, ap: Autopilot) -> None:
        """Nothing horizontal is integrated in Altitude mode."""

    def _step_xy(self, ap: Autopilot, dt: float) -> tuple[float, float, float, float, float, float]:
        x = ap.x
        yaw = self._heading(ap)
        c, s = math.cos(yaw), math.sin(yaw)
        f, r = self._tilt_xy
        return float(x[0]), float(x[1]), float(x[6]), float(x[7]), c * f - s * r, s * f + c * r


class PositionTask(_Climbing):
    """POSCTL, PX4's acceleration-based position mode (StickAccelerationXY)."""

    mode = Mode.POSCTL

    def __init__(self, ap: Autopilot) -> None:
        super().__init__(ap)
        self._stick_xy = (0.0, 0.0)  # expo'd sticks (forward, right), unit-limited
        self._acc_scale = self._drag = 1.0
        self._boost_target = 1.0
        self._acc_tilt_max = ONE_G
        self._reset_xy(ap)
        self._vel = (float(ap.x[6]), float(ap.x[7]))  # PX4 starts the velocity setpoint at the vehicle's

    def _scale_xy(self, ap: Autopilot, s: Sticks) -> None:
        v = ap.values
        e, dz = v["MPC_XY_MAN_EXPO"], v["MPC_HOLD_DZ"]
        self._stick_xy = _unit_limited(expo_deadzone(s.pitch, e, dz), expo_deadzone(s.roll, e, dz))
        self._acc_scale = 2.0 * v["MPC_ACC_HOR"]  # PX4: drag halves the average acceleration
        self._drag = self._acc_scale / v["MPC_VEL_MANUAL"]
        centred = self._stick_xy[0] ** 2 + self._stick_xy[1] ** 2 < FLT_EPSILON
        self._boost_target = max(2.0, math.sqrt(v["MPC_VEL_MANUAL"])) if centred else 1.0
        self._acc_tilt_max = math.tan(math.radians(v["MPC_TILTMAX_AIR"])) * ONE_G

    def _reset_xy(self, ap: Autopilot) -> None:
        self._pos = (float(ap.x[0]), float(ap.x[1]))  # position setpoint (NED, m), held once stopped
        self._vel = (0.0, 0.0)  # velocity setpoint, NED m/s
        self._acc = (0.0, 0.0)  # jerk-limited stick acceleration, NED m/s^2
        self._boost = 1.0

    def _step_xy(self, ap: Autopilot, dt: float) -> tuple[float, float, float, float, float, float]:
        yaw = self._heading(ap)
        c, s = math.cos(yaw), math.sin(yaw)
        f, r = self._stick_xy
        k = self._acc_scale
        tx, ty = (c * f - s * r) * k, (s * f + c * r) * k
        ax, ay = self._acc
        dx, dy = tx - ax, ty - ay
        step = self._jerk * dt
        d2 = dx * dx + dy * dy
        if d2 > step * step:  # jerk limit, along the change
            g = step / math.sqrt(d2)
            ax, ay = ax + dx * g, ay + dy * g
        else:
            ax, ay = tx, ty
        self._acc = (ax, ay)
        self._boost += (self._boost_target - self._boost) * dt / (dt + BRAKE_BOOST_TAU_S)
        vx, vy = self._vel
        speed2 = vx * vx + vy * vy
        drx = dry = 0.0
        if speed2 > 0.0:  # drag ~ v above 1 m/s, ~ sqrt(v) below (PX4 sqrt_linear)
            g = self._drag * self._boost * (1.0 if speed2 >= 1.0 else speed2 ** -0.25)
            drx, dry = vx * g, vy * g
            if ax * ax + ay * ay < FLT_EPSILON and speed2 < (drx * drx + dry * dry) * dt * dt:
                vx = vy = drx = dry = 0.0  # the drag would reverse the velocity: stop
        ox, oy = ax - drx, ay - dry
        a2 = ox * ox + oy * oy
        if a2 > self._acc_tilt_max * self._acc_tilt_max:  # PX4 applyTiltLimit
            g = self._acc_tilt_max / math.sqrt(a2)
            ox, oy = ox * g, oy * g
        vx, vy = vx + ox * dt, vy + oy * dt
        self._vel = (vx, vy)
        px, py = self._pos
        if vx * vx + vy * vy > FLT_EPSILON:
            px, py = self._pos = (px + vx * dt, py + vy * dt)
        return px, py, vx, vy, ox, oy


class StabilizedTask(_Manual):
    """STABILIZED: stick tilt, yaw rate and collective thrust straight to the attitude loop."""

    mode = Mode.STABILIZED

    def __init__(self, ap: Autopilot) -> None:
        super().__init__(ap)
        self._att = (0.0, 0.0, 0.0)  # roll, pitch (rad) and the yaw the axis-angle tilt adds
        self._yaw_rate = 0.0
        self._thrust_n = 0.0
        self._reset_yaw = True

    def _scale(self, ap: Autopilot, s: Sticks) -> None:
        v = ap.values
        tilt = math.radians(v["MPC_MAN_TILT_MAX"])
        ux, uy = s.roll * tilt, -s.pitch * tilt  # rotation vector: roll right about x, nose down about -y
        a = math.hypot(ux, uy)
        if a > tilt:
            ux, uy, a = ux * tilt / a, uy * tilt / a, tilt
        if a > 0.0:  # axis-angle (ux, uy, 0) -> quaternion -> ZYX Euler, as PX4's AxisAnglef -> Eulerf
            w, k = math.cos(a / 2.0), math.sin(a / 2.0) / a
            qx, qy = ux * k, uy * k
            self._att = (math.atan2(2.0 * w * qx, 1.0 - 2.0 * (qx * qx + qy * qy)),
                         math.asin(max(-1.0, min(1.0, 2.0 * w * qy))),
                         math.atan2(2.0 * qx * qy, 1.0 - 2.0 * qy * qy))
        else:
            self._att = (0.0, 0.0, 0.0)
        self._yaw_rate = s.yaw * math.radians(v["MPC_MAN_Y_MAX"])
        self._thrust_n = ap.thrust_n(throttle_curve(s.throttle, v))
        self._reset_yaw = s.throttle < YAW_RESET_STICK

    def _step(self, ap: Autopilot, dt_s: float) -> AttitudeSetpoint:
        yaw_now = float(ap.x[5])
        self._yaw = yaw_now if self._reset_yaw or not ap.in_air else _turn(self._yaw, self._yaw_rate, dt_s, yaw_now)
        roll, pitch, dyaw = self._att
        return AttitudeSetpoint(roll, pitch, _wrap(self._yaw + dyaw), self._thrust_n, (0.0, 0.0, self._yaw_rate))


def _factory(cls: type[_Manual], label: str) -> Callable[[Autopilot], _Manual | Outcome]:
    """A TASKS factory for ``cls``, refusing without sticks as PX4 does ("No manual control input")."""

    def make(ap: Autopilot) -> _Manual | Outcome:
        if not sticks_alive(ap):
            return denied(f"Switching to mode '{label}' is currently not possible: No manual control input")
        return cls(ap)

    return make


position_task = _factory(PositionTask, "Position control")
altitude_task = _factory(AltitudeTask, "Altitude control")
stabilized_task = _factory(StabilizedTask, "Stabilized")
