"""Offboard (PX4's OFFBOARD, main mode 6): the vehicle flies the setpoints an external controller streams.

The MAVLink layer validates SET_POSITION_TARGET_* / SET_ATTITUDE_TARGET and pushes an
:data:`OffboardSetpoint` (SI units, NED, rad; ``None`` = not set) into ``ap.offboard_in``. This task
turns the newest one into what the controller tracks, every tick, through the vehicle's own
controller and model (docs/offboard.md has the full rules):

* a :class:`TrajectorySetpoint` drives a reference (position, velocity, acceleration, heading) that
  the position loop tracks, acceleration fed forward. Per axis group (North-East pair, Down) a
  position travels to its target within MPC_XY_VEL_MAX / MPC_Z_VEL_MAX_UP/DN (plus its velocity
  feed-forward), braking to arrive; a velocity alone is reached and integrated into the reference
  position (the integral action of PX4's PID velocity loop: no drift, no steady error); an
  acceleration alone is fed forward with the reference pinned to the vehicle (no position or
  velocity feedback, as PX4). The reference accelerates within MPC_ACC_HOR_MAX / MPC_ACC_UP_MAX /
  MPC_ACC_DOWN_MAX, changed at MPC_JERK_MAX (a tilt that builds up, never a tilt step), and stays
  within ``LEASH_M`` of the vehicle (anti-windup). The heading turns within MC_YAWRATE_MAX at
  ``YAW_ACC``. Past MPC_TILTMAX_AIR the task levels the vehicle out and starts again from there.
* an :class:`AttitudeTarget` with an attitude becomes an ``AttitudeSetpoint`` (tilt clipped to
  MPC_TILTMAX_AIR, slewed at MC_*RATE_MAX); with body rates only, a ``RateSetpoint`` (rates clipped
  to MC_*RATE_MAX, the tilt stopped at MPC_TILTMAX_AIR). Guards keep the vertical speed within
  MPC_Z_VEL_MAX_UP/DN and the horizontal speed within MPC_XY_VEL_MAX by overriding thrust and tilt,
  and level the vehicle once it tilts well past MPC_TILTMAX_AIR.

These limits are tighter than PX4's (which trusts its own controller's tilt limit): this airframe's
yaw authority is tiny and its controllers mix without axis priority, so a yaw or collective-thrust
demand on top of a large tilt saturates the rotors. With them, randomised setpoint streams of every
kind fly without a crash (tests/test_offboard.py); what remains is the ground (a fast, tilted
touchdown commanded by the sender).

Entry needs a setpoint from the last 0.5 s (PX4's 2 Hz proof of life); losing them for COM_OF_LOSS_T (simulated
time) hands the vehicle to the COM_OBL_RC_ACT mode. Armed on the ground the rotors idle until a
setpoint asks to climb (PX4's offboard takeoff). Plain floats: this runs at the controller rate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mavquad.autopilot.modes import Mode, Outcome, denied
from mavquad.control.reference import AttitudeSetpoint, ControlSetpoint, RateSetpoint, Setpoint, wrap_pi

if TYPE_CHECKING:
    from mavquad.autopilot.vehicle import Autopilot

__all__ = ["LOSS_ACTIONS", "AttitudeTarget", "OffboardSetpoint", "OffboardTask", "TrajectorySetpoint", "start"]

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
State = Sequence[float]  # the vehicle state (mavquad.state layout) as plain floats: ap.x.tolist()

ONE_G = 9.80665  # PX4 CONSTANTS_ONE_G, m/s^2
MIN_RATE_HZ = 2.0  # PX4: offboard is available only while setpoints arrive at least this often
LEASH_M = 1.0  # the reference never runs further than this from the vehicle (per axis group)
YAW_LEASH_RAD = 0.5  # ... nor its heading further than this from the vehicle's, under a yaw rate
K_POS, K_VEL = 1.5, 6.0  # 1/s: the reference's position and velocity gains (critically damped: K_VEL = 4 K_POS)
BRAKE_SHARE = 0.6  # of the acceleration limit planned for braking: the rest absorbs the velocity lag
ARRIVED_RAD, ARRIVED_RAD_S = 1e-3, 1e-2  # ... and on a heading target
YAW_ACC = math.radians(60.0)  # rad/s^2 (PX4's MPC_YAWRAUTO_ACC): the rotors' yaw authority is ~3 rad/s^2
THRUST_FLOOR = 0.5  # attitude and rate setpoints in the air: at least this fraction of the weight
RECOVER_MARGIN_RAD = math.radians(10.0)  # ... and a level attitude once this far past MPC_TILTMAX_AIR
BRAKE_LEAD_S = 0.4  # s: the horizontal speed guard looks this far ahead (the attitude loop's lag)
BRAKE_HYST_M_S = 1.0  # ... and lets go once the speed is this far back under the limit
GUARD_GAIN = 2.0  # 1/s: how hard the speed guards of attitude and rate setpoints pull back
TILT_GAIN = 5.0  # 1/s: how hard roll and pitch rates are stopped at MPC_TILTMAX_AIR

# COM_OBL_RC_ACT -> (mode, PX4's name). Terminate and Disarm land until the failsafe work adds them.
LOSS_ACTIONS: dict[int, tuple[Mode, str]] = {
    0: (Mode.POSCTL, "Position"), 1: (Mode.ALTCTL, "Altitude"), 2: (Mode.STABILIZED, "Manual"),
    3: (Mode.RTL, "Return"), 4: (Mode.LAND, "Land"), 5: (Mode.HOLD, "Hold"), 6: (Mode.LAND, "Land"),
    7: (Mode.LAND, "Land"),
}


@dataclass(frozen=True, slots=True)
class TrajectorySetpoint:
    """SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT in local NED (m, m/s, m/s^2, rad); None = not set.

    PX4's pairing rules hold (the MAVLink layer enforces them): North and East come together, and
    each of the two axis groups has at least one of position, velocity, acceleration.
    """

    pos_xy: Vec2 | None = None
    pos_z: float | None = None
    vel_xy: Vec2 | None = None
    vel_z: float | None = None
    acc_xy: Vec2 | None = None
    acc_z: float | None = None
    yaw_rad: float | None = None
    yaw_rate_rad_s: float | None = None


@dataclass(frozen=True, slots=True)
class AttitudeTarget:
    """SET_ATTITUDE_TARGET: an attitude (ZYX roll, pitch, yaw, rad) or body rates alone, with thrust.

    ``rate_frd`` (p, q, r, rad/s): the command when ``attitude_rad`` is None; with an attitude only r
    is used, as yaw-rate feed-forward (PX4's yaw_sp_move_rate). ``thrust`` is normalised 0..1
    (MPC_THR_HOVER hovers); None (ignored by the sender) holds hover thrust.
    """

    attitude_rad: Vec3 | None
    rate_frd: Vec3
    thrust: float | None


OffboardSetpoint = TrajectorySetpoint | AttitudeTarget


def start(ap: Autopilot) -> OffboardTask | Outcome:
    """DO_SET_MODE OFFBOARD: refused unless setpoints are arriving (PX4 allows it disarmed, too).

    "Arriving" is the newest valid setpoint being at most one 2 Hz period old, as PX4 judges it (one
    recent setpoint is enough): MAVSDK sends one setpoint and then the mode change at once, its next
    setpoint following 50 ms later, so also asking for two setpoints 0.5 s apart would refuse it.
    """
    if not (isinstance(ap.offboard_in.value, TrajectorySetpoint | AttitudeTarget)
            and ap.offboard_in.age_s(ap.t_s) <= 1.0 / MIN_RATE_HZ):
        return denied("Switching to mode 'Offboard' is currently not possible: No offboard signal")
    return OffboardTask(ap)


def _approach(d: float, gain: float, v_max: float, a: float, jerk: float) -> float:
    """Speed towards a target ``d`` away: ``gain`` d near it (a linear, critically damped arrival), never
    more than ``v_max`` nor than the speed from which braking at ``BRAKE_SHARE`` a, reached at ``jerk``,
    stops in d: d = s^2 / (2 a) + s a / (2 jerk)."""
    a *= BRAKE_SHARE
    k = a * a / (2.0 * jerk)
    return min(gain * d, v_max, -k + math.sqrt(k * k + 2.0 * a * d))


def _clip_norm(x: float, y: float, limit: float) -> Vec2:
    n = math.hypot(x, y)
    return (x * limit / n, y * limit / n) if n > limit else (x, y)


def _slew(v: float, w: float, step: float) -> float:
    """``v`` moved towards ``w`` by at most ``step``."""
    return w if abs(w - v) <= step else v + math.copysign(step, w - v)


class OffboardTask:
    """Flies ``ap.offboard_in``'s newest setpoint; ``tracked`` is what the controller got last."""

    mode = Mode.OFFBOARD

    def __init__(self, ap: Autopilot) -> None:
        x = ap.x.tolist()
        self.tracked: ControlSetpoint = Setpoint((x[0], x[1], x[2]), yaw_rad=x[5])
        self._yaw, self._yaw_rate = float(x[5]), float(x[11])  # heading reference, shared by every kind
        self._reset_motion(x)
        self._reset_tilt(x)
        self._braking = False  # the horizontal speed guard of attitude and rate setpoints is on

    def _reset_motion(self, x: State) -> None:
        """Trajectory reference (position, velocity, acceleration) = the vehicle's motion."""
        self._px, self._py, self._pz = float(x[0]), float(x[1]), float(x[2])
        self._vx, self._vy, self._vz = float(x[6]), float(x[7]), float(x[8])
        self._ax = self._ay = self._az = 0.0

    def _reset_tilt(self, x: State) -> None:
        """Roll and pitch reference of attitude setpoints = the vehicle's."""
        self._roll, self._pitch = float(x[3]), float(x[4])

    # ------------------------------------------------------------------ FlightTask
    def input_lost(self, ap: Autopilot) -> tuple[Mode, str] | None:
        loss_s = ap.values["COM_OF_LOSS_T"]
        if ap.offboard_in.age_s(ap.t_s) <= loss_s:
            return None
        mode, name = LOSS_ACTIONS[int(ap.values["COM_OBL_RC_ACT"])]
        return mode, f"Offboard signal lost: switching to {name}"

    def update(self, ap: Autopilot, dt_s: float) -> ControlSetpoint:
        sp = ap.offboard_in.value
        if isinstance(sp, AttitudeTarget):
            self.tracked = self._attitude(ap, sp, dt_s)
        elif isinstance(sp, TrajectorySetpoint):
            self.tracked = self._trajectory(ap, sp, dt_s)
        return self.tracked  # (anything else cannot be in the stream; input_lost hands over before it matters)

    # ------------------------------------------------------------------ trajectory setpoints
    def _trajectory(self, ap: Autopilot, sp: TrajectorySetpoint, dt: float) -> ControlSetpoint:
        x = ap.x.tolist()
        self._reset_tilt(x)
        if not ap.in_air and not _asks_to_climb(sp, x[2]):
            self._reset_motion(x)  # PX4: landed, rotors idle until a setpoint asks to climb
            self._yaw, self._yaw_rate = float(x[5]), 0.0
            return AttitudeSetpoint(0.0, 0.0, self._yaw, 0.0)
        v = ap.values
        if _tilt(x) > math.radians(v["MPC_TILTMAX_AIR"]):  # recover: level out where the vehicle is, let the
            # heading go (yaw demands would take the rotors' authority) and start again from there
            self._reset_motion(x)
            self._yaw, self._yaw_rate = float(x[5]), _euler_yaw_rate(x)
            return Setpoint((self._px, self._py, self._pz), (self._vx, self._vy, self._vz), self._yaw, self._yaw_rate)
        a_max, a_up, a_dn = v["MPC_ACC_HOR_MAX"], v["MPC_ACC_UP_MAX"], v["MPC_ACC_DOWN_MAX"]
        v_xy, v_up, v_dn = v["MPC_XY_VEL_MAX"], v["MPC_Z_VEL_MAX_UP"], v["MPC_Z_VEL_MAX_DN"]
        tau = min(ap.t_s - ap.offboard_in.t_s, v["COM_OF_LOSS_T"])  # extrapolate the setpoint this long
        ax, ay = _clip_norm(*(sp.acc_xy or (0.0, 0.0)), a_max)
        az = min(max(sp.acc_z or 0.0, -a_up), a_dn)
        jerk = v["MPC_JERK_MAX"]
        self._north_east(sp, x, ax, ay, tau, v_xy, a_max, jerk, dt)
        self._down(sp, x, az, tau, (v_up, v_dn), (a_up, a_dn), jerk, dt)
        self._turn(sp.yaw_rad, sp.yaw_rate_rad_s, x[5], math.radians(v["MC_YAWRATE_MAX"]), dt)
        return Setpoint((self._px, self._py, self._pz), (self._vx, self._vy, self._vz), self._yaw, self._yaw_rate,
                        (self._ax, self._ay, self._az))

    def _north_east(self, sp: TrajectorySetpoint, x: State, ax: float, ay: float, tau: float, v_max: float,
                    a_max: float, jerk: float, dt: float) -> None:
        """Advance the North-East reference one tick (``ax, ay``: the setpoint's acceleration, clipped)."""
        if sp.pos_xy is None and sp.vel_xy is None:  # acceleration alone: no position or velocity feedback
            vn, ve = float(x[6]), float(x[7])
            speed = math.hypot(vn, ve)
            if speed >= v_max and ax * vn + ay * ve > 0:  # at the speed limit: no further push along v
                k = (ax * vn + ay * ve) / (speed * speed)
                ax, ay = ax - k * vn, ay - k * ve
            self._px, self._py = float(x[0]), float(x[1])
            self._vx, self._vy = _clip_norm(vn, ve, v_max)
            self._ax, self._ay = ax, ay
            return
        fx, fy = sp.vel_xy or (0.0, 0.0)  # the setpoint's own velocity, extrapolated by tau
        fx, fy = fx + ax * tau, fy + ay * tau
        wx, wy = fx, fy  # the velocity wanted now
        if sp.pos_xy is not None:  # travel to the (extrapolated) position, braking to arrive
            tx = sp.pos_xy[0] + (fx - 0.5 * ax * tau) * tau
            ty = sp.pos_xy[1] + (fy - 0.5 * ay * tau) * tau
            ex, ey = tx - self._px, ty - self._py
            d = math.hypot(ex, ey)
            if d > 0.0:
                k = _approach(d, K_POS, v_max, a_max, jerk) / d
                wx, wy = wx + ex * k, wy + ey * k
        wx, wy = _clip_norm(wx, wy, v_max)
        ex, ey = wx - self._vx, wy - self._vy
        e = math.hypot(ex, ey)
        if e > 0.0:  # accelerate towards the wanted velocity, easing off (jerk-limited) as it is reached
            k = min(a_max, K_VEL * e, math.sqrt(2.0 * jerk * e)) / e
            ax, ay = ax + ex * k, ay + ey * k
        dax, day = _clip_norm(ax - self._ax, ay - self._ay, jerk * dt)
        self._ax, self._ay = self._ax + dax, self._ay + day
        self._vx, self._vy = _clip_norm(self._vx + self._ax * dt, self._vy + self._ay * dt, v_max)
        self._px, self._py = self._px + self._vx * dt, self._py + self._vy * dt
        self._leash_xy(x)

    def _leash_xy(self, x: State) -> None:
        ex, ey = self._px - x[0], self._py - x[1]
        lead = math.hypot(ex, ey)
        if lead > LEASH_M:
            self._px, self._py = float(x[0] + ex * LEASH_M / lead), float(x[1] + ey * LEASH_M / lead)

    def _down(self, sp: TrajectorySetpoint, x: State, az: float, tau: float, v_lim: Vec2, a_lim: Vec2,
              jerk: float, dt: float) -> None:
        """Advance the Down reference one tick (``az``: the setpoint's acceleration, clipped; limits up, down)."""
        (v_up, v_dn), (a_up, a_dn) = v_lim, a_lim
        if sp.pos_z is None and sp.vel_z is None:  # acceleration alone
            vz = float(x[8])
            if (vz >= v_dn and az > 0) or (vz <= -v_up and az < 0):
                az = 0.0
            self._pz, self._vz, self._az = float(x[2]), min(max(vz, -v_up), v_dn), az
            return
        f = (sp.vel_z or 0.0) + az * tau
        w = f
        if sp.pos_z is not None:
            e = sp.pos_z + (f - 0.5 * az * tau) * tau - self._pz
            brake = a_up if e > 0 else a_dn  # stopping a descent takes upward acceleration
            w += math.copysign(_approach(abs(e), K_POS, v_dn if e > 0 else v_up, brake, jerk), e)
        e = min(max(w, -v_up), v_dn) - self._vz
        az += math.copysign(min(a_dn if e > 0 else a_up, K_VEL * abs(e), math.sqrt(2.0 * jerk * abs(e))), e)
        self._az = _slew(self._az, min(max(az, -a_up), a_dn), jerk * dt)
        self._vz = min(max(self._vz + self._az * dt, -v_up), v_dn)
        self._pz += self._vz * dt
        self._leash_z(x)

    def _leash_z(self, x: State) -> None:
        lead = self._pz - x[2]
        if abs(lead) > LEASH_M:
            self._pz = float(x[2]) + math.copysign(LEASH_M, lead)

    def _turn(self, yaw: float | None, yaw_rate: float | None, yaw_now: float, rate_max: float, dt: float) -> None:
        """Advance the heading reference: turn to ``yaw`` (braking to arrive; ``yaw_rate`` fed forward), or
        at ``yaw_rate``, or (neither) stop turning and keep the heading. Rates within MC_YAWRATE_MAX,
        changed at YAW_ACC; the reference stays within YAW_LEASH_RAD of the vehicle's heading."""
        ff = 0.0 if yaw_rate is None else min(max(yaw_rate, -rate_max), rate_max)
        want = ff
        if yaw is not None:
            err = wrap_pi(yaw - self._yaw)
            if abs(err) < ARRIVED_RAD and abs(self._yaw_rate - ff) < ARRIVED_RAD_S:
                self._yaw, self._yaw_rate = yaw, ff
                return
            want = min(max(ff + math.copysign(min(rate_max, math.sqrt(2.0 * YAW_ACC * abs(err))), err),
                           -rate_max), rate_max)
        self._yaw_rate = _slew(self._yaw_rate, want, YAW_ACC * dt)
        lead = wrap_pi(self._yaw + self._yaw_rate * dt - yaw_now)
        self._yaw = wrap_pi(yaw_now + min(max(lead, -YAW_LEASH_RAD), YAW_LEASH_RAD))

    # ------------------------------------------------------------------ attitude and rate setpoints
    def _attitude(self, ap: Autopilot, sp: AttitudeTarget, dt: float) -> ControlSetpoint:
        x = ap.x.tolist()
        v = ap.values
        tilt_max = math.radians(v["MPC_TILTMAX_AIR"])
        yaw_max = math.radians(v["MC_YAWRATE_MAX"])
        thrust = ap.thrust_n(v["MPC_THR_HOVER"] if sp.thrust is None else sp.thrust)
        self._reset_motion(x)  # a later trajectory setpoint starts from the vehicle
        if sp.attitude_rad is None:
            out: AttitudeSetpoint | RateSetpoint = self._rates(ap, sp.rate_frd, tilt_max, yaw_max, thrust, dt)
        else:
            out = self._angles(ap, sp.attitude_rad, sp.rate_frd[2], tilt_max, yaw_max, thrust, dt)
        return self._guard(ap, out, tilt_max)

    def _angles(self, ap: Autopilot, att: Vec3, yaw_ff: float, tilt_max: float, yaw_max: float, thrust: float,
                dt: float) -> AttitudeSetpoint:
        """Roll and pitch tilted no further than MPC_TILTMAX_AIR (same tilt direction) and slewed at
        MC_ROLL/PITCHRATE_MAX; the heading turned as a trajectory's (MC_YAWRATE_MAX, YAW_ACC), the body yaw
        rate fed forward."""
        roll, pitch = _limit_tilt(att[0], att[1], tilt_max)
        v = ap.values
        self._roll = _slew(self._roll, roll, math.radians(v["MC_ROLLRATE_MAX"]) * dt)
        self._pitch = _slew(self._pitch, pitch, math.radians(v["MC_PITCHRATE_MAX"]) * dt)
        self._turn(att[2], yaw_ff, float(ap.x[5]), yaw_max, dt)
        return AttitudeSetpoint(self._roll, self._pitch, self._yaw, thrust, (0.0, 0.0, self._yaw_rate))

    def _rates(self, ap: Autopilot, rate: Vec3, tilt_max: float, yaw_max: float, thrust: float,
               dt: float) -> RateSetpoint:
        """Body rates clipped to MC_*RATE_MAX (the yaw rate changed at YAW_ACC); the part of the roll and pitch
        rates that tilts further is capped so that the tilt stops at MPC_TILTMAX_AIR and is pulled back from
        beyond (no flips: the model's crash detector trips at 80 deg)."""
        x = ap.x.tolist()
        v = ap.values
        self._reset_tilt(x)
        roll, pitch = self._roll, self._pitch
        p_max, q_max = math.radians(v["MC_ROLLRATE_MAX"]), math.radians(v["MC_PITCHRATE_MAX"])
        p, q = min(max(rate[0], -p_max), p_max), min(max(rate[1], -q_max), q_max)
        lean = math.hypot(roll, pitch)
        if lean > 1e-6:  # the tilt's rate of growth is about (roll p + pitch q) / lean
            grow, cap = (roll * p + pitch * q) / lean, TILT_GAIN * (tilt_max - _tilt(x))
            if grow > cap:
                p, q = p + (cap - grow) * roll / lean, q + (cap - grow) * pitch / lean
        self._yaw_rate = _slew(self._yaw_rate, min(max(rate[2], -yaw_max), yaw_max), YAW_ACC * dt)
        self._yaw = float(x[5])
        return RateSetpoint((p, q, self._yaw_rate), thrust)

    def _guard(self, ap: Autopilot, out: AttitudeSetpoint | RateSetpoint, tilt_max: float
               ) -> AttitudeSetpoint | RateSetpoint:
        """Keep an attitude or rate setpoint flyable: resting on the ground, level; past MPC_TILTMAX_AIR +
        RECOVER_MARGIN_RAD, level until back inside; past MPC_XY_VEL_MAX (anticipated BRAKE_LEAD_S ahead), an
        attitude tilting against the velocity; then the thrust: in the air at least THRUST_FLOOR of the weight
        (the mixer needs room for moments), raised or lowered against a vertical speed past MPC_Z_VEL_MAX_DN/_UP."""
        x = ap.x.tolist()
        v = ap.values
        weight = ap.hover_thrust_n
        if not ap.in_air and out.thrust_n <= weight:  # resting on the ground: stay level (no tipping over)
            return AttitudeSetpoint(0.0, 0.0, float(x[5]), out.thrust_n)
        tilt = _tilt(x)
        cr, sr, cp, sp, cy, sy = (math.cos(x[3]), math.sin(x[3]), math.cos(x[4]), math.sin(x[4]),
                                  math.cos(x[5]), math.sin(x[5]))
        lean = ONE_G / max(0.3, cr * cp) * BRAKE_LEAD_S  # the velocity a hover-thrust lean adds in BRAKE_LEAD_S
        vn = x[6] - lean * (cy * sp * cr + sy * sr)  # ... anticipated: body z is R[:, 2]
        ve = x[7] - lean * (sy * sp * cr - cy * sr)
        speed, v_xy = math.hypot(vn, ve), v["MPC_XY_VEL_MAX"]
        self._braking = speed > v_xy - (BRAKE_HYST_M_S if self._braking else 0.0)
        if tilt > tilt_max + RECOVER_MARGIN_RAD or self._braking:
            # take over: level out (recover), or tilt against the velocity, harder the further past the limit
            # (brake). The heading is let go meanwhile (yaw demands would take the rotors' authority): the
            # reference turns with the vehicle.
            self._reset_tilt(x)
            self._yaw, self._yaw_rate = float(x[5]), _euler_yaw_rate(x)
            turning = (0.0, 0.0, self._yaw_rate * cp / max(0.1, cr))  # body rates that keep the heading's rate
            if tilt > tilt_max + RECOVER_MARGIN_RAD:
                out = AttitudeSetpoint(0.0, 0.0, self._yaw, max(out.thrust_n, weight), turning)
            else:
                brake = min(math.tan(tilt_max), GUARD_GAIN * (speed - v_xy) / ONE_G + 0.1)
                an, ae = -vn / speed * brake, -ve / speed * brake  # wanted acceleration / g, NED
                fwd, right = cy * an + sy * ae, -sy * an + cy * ae
                pitch = -math.atan(fwd)
                out = AttitudeSetpoint(math.atan(right * math.cos(pitch)), pitch, self._yaw,
                                       weight * math.sqrt(1.0 + brake * brake), turning)
        thrust = max(out.thrust_n, THRUST_FLOOR * weight) if ap.in_air else out.thrust_n
        level = max(0.3, math.cos(tilt))
        vz, v_up, v_dn = float(x[8]), v["MPC_Z_VEL_MAX_UP"], v["MPC_Z_VEL_MAX_DN"]
        if vz > v_dn:  # sinking too fast: at least enough thrust to decelerate
            thrust = max(thrust, weight * (1.0 + GUARD_GAIN * (vz - v_dn) / ONE_G) / level)
        elif vz < -v_up:  # climbing too fast
            thrust = min(thrust, max(THRUST_FLOOR * weight, weight * (1.0 - GUARD_GAIN * (-vz - v_up) / ONE_G) / level))
        if thrust == out.thrust_n:
            return out
        if isinstance(out, RateSetpoint):
            return RateSetpoint(out.rate_frd, thrust)
        return AttitudeSetpoint(out.roll_rad, out.pitch_rad, out.yaw_rad, thrust, out.rate_frd)


def _limit_tilt(roll: float, pitch: float, tilt_max: float) -> Vec2:
    """ZYX roll and pitch whose tilt (angle of body z from the vertical) is at most ``tilt_max``, leaning
    the same way: body z is (cos r sin p, -sin r, cos r cos p) in the heading frame."""
    cr = math.cos(roll)
    hx, hy, z = cr * math.sin(pitch), -math.sin(roll), cr * math.cos(pitch)
    if z >= math.cos(tilt_max):
        return roll, pitch
    k = math.sin(tilt_max) / max(1e-9, math.hypot(hx, hy))
    return math.asin(-hy * k), math.atan2(hx * k, math.cos(tilt_max))


def _tilt(x: State) -> float:
    """Angle between body z and the vertical (rad)."""
    return math.acos(min(1.0, math.cos(x[3]) * math.cos(x[4])))


def _euler_yaw_rate(x: State) -> float:
    """The heading's rate of change (rad/s) from the body rates: what the controllers' yaw loops damp."""
    return (x[10] * math.sin(x[3]) + x[11] * math.cos(x[3])) / max(0.1, math.cos(x[4]))


def _asks_to_climb(sp: TrajectorySetpoint, down_m: float) -> bool:
    """PX4's offboard takeoff: a position above the vehicle, an upward velocity or acceleration."""
    return ((sp.pos_z is not None and sp.pos_z < down_m) or (sp.vel_z is not None and sp.vel_z < 0)
            or (sp.acc_z is not None and sp.acc_z < 0))
