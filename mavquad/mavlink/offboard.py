"""Offboard setpoints (SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT, SET_ATTITUDE_TARGET) and their echoes.

Each message is validated as PX4's mavlink_receiver reads it (docs/offboard.md has the tables) and
converted to the autopilot's :data:`~mavquad.autopilot.tasks.offboard.OffboardSetpoint` (local NED,
SI units, ``None`` = not set), which is pushed into ``ap.offboard_in`` stamped with simulated time;
the offboard task flies the newest one. These messages have no ACK: one that cannot be flown is
dropped, counted (``link.stats``: ``rx_offboard_dropped``, ``rx_offboard_other_target``, and
:attr:`OffboardService.dropped` by reason) and explained by a STATUSTEXT, at most one per reason every
``TEXT_EVERY_S`` of wall time. A dropped message is no sign of life: it does not keep offboard alive.

- LOCAL_NED: MAV_FRAME_LOCAL_NED as is; MAV_FRAME_BODY_NED as PX4 (position ignored, velocity turned
  by the current heading, acceleration by the current attitude); the OFFSET frames are refused, as
  PX4 refuses them. Any mix of position, velocity and acceleration per axis that PX4's position
  controller can fly: North and East set together, every axis something; FORCE is refused.
- GLOBAL_INT: MAV_FRAME_GLOBAL_INT (AMSL), _RELATIVE_ALT_INT (above home), _TERRAIN_ALT_INT (above
  the ground: flat, at home's altitude); velocity and acceleration NED.
- ATTITUDE_TARGET: a unit quaternion with thrust, or roll and pitch (and yaw) body rates with thrust;
  thrust normalised 0..1 (clipped), ignored = hover.

Every field a message uses must be finite. POSITION_TARGET_LOCAL_NED and ATTITUDE_TARGET report what
the vehicle tracks (builders in :data:`BUILDERS`, merged into ``telemetry``); their ``type_mask`` says
which parts the sender set. PX4 sends POSITION_TARGET_GLOBAL_INT from its navigator's triplet only,
which offboard does not use: it is not sent.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeAlias

from mavquad.autopilot.tasks.offboard import AttitudeTarget, OffboardTask, TrajectorySetpoint
from mavquad.autopilot.vehicle import Autopilot
from mavquad.control.reference import AttitudeSetpoint, RateSetpoint, Setpoint, wrap_pi
from mavquad.mavlink.link import Address, Handler
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.units import quaternion, time_boot_ms

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["BUILDERS", "DEFAULT_RATES_HZ", "OffboardService", "Refused", "from_attitude_target", "from_global_int",
           "from_local_ned"]

Msg: TypeAlias = m.MAVLink_message
TEXT_EVERY_S = 5.0  # wall seconds between two STATUSTEXTs for the same reason
UNIT_TOLERANCE = 0.01  # |q| may differ from 1 by this much (float32 senders are within 1e-6)

X, Y, Z = m.POSITION_TARGET_TYPEMASK_X_IGNORE, m.POSITION_TARGET_TYPEMASK_Y_IGNORE, m.POSITION_TARGET_TYPEMASK_Z_IGNORE
VX, VY, VZ = (m.POSITION_TARGET_TYPEMASK_VX_IGNORE, m.POSITION_TARGET_TYPEMASK_VY_IGNORE,
              m.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
AX, AY, AZ = (m.POSITION_TARGET_TYPEMASK_AX_IGNORE, m.POSITION_TARGET_TYPEMASK_AY_IGNORE,
              m.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
FORCE = m.POSITION_TARGET_TYPEMASK_FORCE_SET
YAW, YAW_RATE = m.POSITION_TARGET_TYPEMASK_YAW_IGNORE, m.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
NOTHING_SET = X | Y | Z | VX | VY | VZ | AX | AY | AZ | YAW | YAW_RATE
ROLL_RATE, PITCH_RATE, BODY_YAW_RATE = (m.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
                                        m.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
                                        m.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE)
THROTTLE, ATTITUDE = m.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE, m.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
NO_ATTITUDE_TARGET = ROLL_RATE | PITCH_RATE | BODY_YAW_RATE | THROTTLE | ATTITUDE
GLOBAL_FRAMES = (m.MAV_FRAME_GLOBAL_INT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT)


class Refused(ValueError):
    """A setpoint message that cannot be flown; ``key`` groups reasons for the STATUSTEXT rate limit."""

    def __init__(self, key: str, text: str) -> None:
        super().__init__(text)
        self.key = key


def _finite(name: str, *values: float) -> None:
    if not all(math.isfinite(v) for v in values):
        raise Refused(f"{name} non-finite", f"{name}: NaN or infinite value in a field it uses")


def _axes(name: str, mask: int) -> tuple[bool, bool, bool, bool, bool, bool]:
    """(pos xy, pos z, vel xy, vel z, acc xy, acc z) used, refused where PX4's position controller could
    not fly them: x and y come together, and each axis needs a position, a velocity or an acceleration."""
    used = []
    for bx, by, bz, what in ((X, Y, Z, "position"), (VX, VY, VZ, "velocity"), (AX, AY, AZ, "acceleration")):
        if bool(mask & bx) != bool(mask & by):
            raise Refused(f"{name} pair", f"{name}: x and y {what} must be set together")
        used += [not mask & bx, not mask & bz]
    pxy, pz, vxy, vz, axy, az = used
    if (axy or az) and mask & FORCE:
        raise Refused(f"{name} force", f"{name} force not supported")
    if not any(used):
        raise Refused(f"{name} invalid", f"{name} invalid: no position, velocity or acceleration")
    for axis, ok in (("x/y", pxy or vxy or axy), ("z", pz or vz or az)):
        if not ok:
            raise Refused(f"{name} axis", f"{name}: {axis} has no position, velocity or acceleration")
    return pxy, pz, vxy, vz, axy, az


def _heading(name: str, msg: Msg, mask: int) -> tuple[float | None, float | None]:
    yaw = None if mask & YAW else msg.yaw
    rate = None if mask & YAW_RATE else msg.yaw_rate
    _finite(name, *(v for v in (yaw, rate) if v is not None))
    return (None if yaw is None else wrap_pi(yaw)), rate


def _body_to_ned(roll: float, pitch: float, yaw: float, v: tuple[float, float, float]) -> tuple[float, float, float]:
    """FRD vector -> NED with the ZYX attitude (R = Rz Ry Rx)."""
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    f, r, d = v
    return (cy * cp * f + (cy * sp * sr - sy * cr) * r + (cy * sp * cr + sy * sr) * d,
            sy * cp * f + (sy * sp * sr + cy * cr) * r + (sy * sp * cr - cy * sr) * d,
            -sp * f + cp * sr * r + cp * cr * d)


def from_local_ned(msg: Msg, attitude: tuple[float, float, float]) -> TrajectorySetpoint:
    """SET_POSITION_TARGET_LOCAL_NED as PX4 reads it; ``attitude`` (roll, pitch, yaw) turns BODY_NED."""
    name = "SET_POSITION_TARGET_LOCAL_NED"
    frame, mask = msg.coordinate_frame, msg.type_mask
    if frame not in (m.MAV_FRAME_LOCAL_NED, m.MAV_FRAME_BODY_NED):
        raise Refused(f"{name} frame {frame}", f"{name} coordinate frame {frame} unsupported")
    if frame == m.MAV_FRAME_BODY_NED:  # PX4: a body position is ambiguous, it is ignored; velocity and
        mask |= X | Y | Z  # acceleration are rotated as whole vectors, so one ignored axis ignores all three
        mask |= VX | VY | VZ if mask & (VX | VY | VZ) else 0
        mask |= AX | AY | AZ if mask & (AX | AY | AZ) else 0
    pxy, pz, vxy, vz, axy, az = _axes(name, mask)
    _finite(name, *((msg.x, msg.y) if pxy else ()), *((msg.z,) if pz else ()), *((msg.vx, msg.vy) if vxy else ()),
            *((msg.vz,) if vz else ()), *((msg.afx, msg.afy) if axy else ()), *((msg.afz,) if az else ()))
    yaw, rate = _heading(name, msg, mask)
    vel: tuple[float, float, float] = (msg.vx if vxy else 0.0, msg.vy if vxy else 0.0, msg.vz if vz else 0.0)
    acc: tuple[float, float, float] = (msg.afx if axy else 0.0, msg.afy if axy else 0.0, msg.afz if az else 0.0)
    if frame == m.MAV_FRAME_BODY_NED:  # PX4: velocity turned by the heading, acceleration by the attitude
        c, s = math.cos(attitude[2]), math.sin(attitude[2])
        vel = (c * vel[0] - s * vel[1], s * vel[0] + c * vel[1], vel[2])
        acc = _body_to_ned(*attitude, acc)
    return TrajectorySetpoint(pos_xy=(msg.x, msg.y) if pxy else None, pos_z=msg.z if pz else None,
                              vel_xy=vel[:2] if vxy else None, vel_z=vel[2] if vz else None,
                              acc_xy=acc[:2] if axy else None, acc_z=acc[2] if az else None,
                              yaw_rad=yaw, yaw_rate_rad_s=rate)


def from_global_int(msg: Msg, ap: Autopilot) -> TrajectorySetpoint:
    """SET_POSITION_TARGET_GLOBAL_INT as PX4 reads it, in the vehicle's local frame (home is the origin)."""
    name = "SET_POSITION_TARGET_GLOBAL_INT"
    frame, mask = msg.coordinate_frame, msg.type_mask
    if frame not in GLOBAL_FRAMES:
        raise Refused(f"{name} frame {frame}", f"{name} coordinate frame {frame} unsupported")
    pxy, pz, vxy, vz, axy, az = _axes(name, mask)
    if pxy and not (-900_000_000 <= msg.lat_int <= 900_000_000 and -1_800_000_000 <= msg.lon_int <= 1_800_000_000):
        raise Refused(f"{name} lat/lon", f"{name}: latitude/longitude out of range")
    _finite(name, *((msg.alt,) if pz else ()), *((msg.vx, msg.vy) if vxy else ()), *((msg.vz,) if vz else ()),
            *((msg.afx, msg.afy) if axy else ()), *((msg.afz,) if az else ()))
    yaw, rate = _heading(name, msg, mask)
    above_home = msg.alt - ap.home.alt_m if frame == m.MAV_FRAME_GLOBAL_INT else msg.alt  # the ground is at home
    return TrajectorySetpoint(pos_xy=ap.home.to_local(msg.lat_int * 1e-7, msg.lon_int * 1e-7) if pxy else None,
                              pos_z=-above_home if pz else None,
                              vel_xy=(msg.vx, msg.vy) if vxy else None, vel_z=msg.vz if vz else None,
                              acc_xy=(msg.afx, msg.afy) if axy else None, acc_z=msg.afz if az else None,
                              yaw_rad=yaw, yaw_rate_rad_s=rate)


def from_attitude_target(msg: Msg) -> AttitudeTarget:
    """SET_ATTITUDE_TARGET as PX4 reads it: the attitude wins over body rates; rates need roll and pitch."""
    name = "SET_ATTITUDE_TARGET"
    mask = msg.type_mask
    thrust = None if mask & THROTTLE else msg.thrust
    yaw_rate = 0.0 if mask & BODY_YAW_RATE else msg.body_yaw_rate
    _finite(name, *((thrust,) if thrust is not None else ()), yaw_rate)
    thrust = None if thrust is None else min(max(thrust, 0.0), 1.0)
    if not mask & ATTITUDE:
        w, qx, qy, qz = msg.q
        _finite(name, w, qx, qy, qz)
        norm = math.sqrt(w * w + qx * qx + qy * qy + qz * qz)
        if abs(norm - 1.0) > UNIT_TOLERANCE:
            raise Refused(f"{name} quaternion", f"{name}: quaternion is not a unit quaternion (norm {norm:.3g})")
        w, qx, qy, qz = w / norm, qx / norm, qy / norm, qz / norm
        roll = math.atan2(2.0 * (w * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
        pitch = math.asin(min(1.0, max(-1.0, 2.0 * (w * qy - qz * qx))))
        yaw = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        return AttitudeTarget((roll, pitch, yaw), (0.0, 0.0, yaw_rate), thrust)
    if mask & (ROLL_RATE | PITCH_RATE):
        raise Refused(f"{name} nothing", f"{name}: neither an attitude nor roll and pitch body rates")
    _finite(name, msg.body_roll_rate, msg.body_pitch_rate)
    return AttitudeTarget(None, (msg.body_roll_rate, msg.body_pitch_rate, yaw_rate), thrust)


class OffboardService:
    """Receives offboard setpoints for one vehicle; see the module docstring."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.dropped: Counter[str] = Counter()  # by reason key
        self._said: dict[str, float] = {}  # reason key -> wall time of its last STATUSTEXT
        self.handlers: dict[str, Handler] = {
            "SET_POSITION_TARGET_LOCAL_NED": self._on_local, "SET_POSITION_TARGET_GLOBAL_INT": self._on_global,
            "SET_ATTITUDE_TARGET": self._on_attitude}

    def tick(self, wall_s: float) -> None:
        """Nothing to time out: these messages have no protocol state."""

    def _accept(self, msg: Msg, convert: Callable[[], TrajectorySetpoint | AttitudeTarget]) -> None:
        stats = self.srv.link.stats
        if msg.target_component not in (0, self.srv.link.compid):  # PX4: for another component, ignored
            stats["rx_offboard_other_target"] += 1
            return
        try:
            sp = convert()
        except Refused as exc:
            stats["rx_offboard_dropped"] += 1
            self.dropped[exc.key] += 1
            now = self.srv.clock.wall_s()
            if now - self._said.get(exc.key, -math.inf) >= TEXT_EVERY_S:
                self._said[exc.key] = now
                self.srv.statustext(str(exc), "critical")
            return
        ap = self.srv.ap
        ap.offboard_in.push(sp, ap.t_s)

    def _on_local(self, msg: Msg, addr: Address) -> None:
        x = self.srv.ap.x
        self._accept(msg, lambda: from_local_ned(msg, (float(x[3]), float(x[4]), float(x[5]))))

    def _on_global(self, msg: Msg, addr: Address) -> None:
        self._accept(msg, lambda: from_global_int(msg, self.srv.ap))

    def _on_attitude(self, msg: Msg, addr: Address) -> None:
        self._accept(msg, lambda: from_attitude_target(msg))


# ---------------------------------------------------------------------------------------------- echoes
def position_target_local_ned(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """What the position loop tracks, in LOCAL_NED: the offboard reference (``type_mask``: the parts the
    sender set; a velocity is tracked wherever a position or a velocity is), the navigator's travelling
    setpoint in the AUTO modes (position, velocity, yaw), nothing in the other modes."""
    task, sp = ap.task, ap.offboard_in.value
    t = time_boot_ms(ap.t_s)
    if isinstance(task, OffboardTask) and isinstance(task.tracked, Setpoint) and isinstance(sp, TrajectorySetpoint):
        r = task.tracked
        mask = ((X | Y if sp.pos_xy is None else 0) | (Z if sp.pos_z is None else 0)
                | (VX | VY if sp.pos_xy is None and sp.vel_xy is None else 0)
                | (VZ if sp.pos_z is None and sp.vel_z is None else 0)
                | (AX | AY if sp.acc_xy is None else 0) | (AZ if sp.acc_z is None else 0)
                | (YAW if sp.yaw_rad is None else 0) | (YAW_RATE if sp.yaw_rate_rad_s is None else 0))
        return enc.position_target_local_ned_encode(t, m.MAV_FRAME_LOCAL_NED, mask, *r.pos_ned, *r.vel_ned,
                                                    *r.acc_ned, r.yaw_rad, r.yaw_rate_rad_s)
    if task is None:
        f = ap.follower
        return enc.position_target_local_ned_encode(t, m.MAV_FRAME_LOCAL_NED, AX | AY | AZ | YAW_RATE, *f.pos, *f.vel,
                                                    0.0, 0.0, 0.0, wrap_pi(f.yaw), 0.0)
    return enc.position_target_local_ned_encode(t, m.MAV_FRAME_LOCAL_NED, NOTHING_SET, *[0.0] * 11)


def attitude_target(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """What the attitude or rate loop tracks under an offboard attitude or rate setpoint (thrust
    normalised, MPC_THR_HOVER = hover); in every other case all ignored, with the vehicle's attitude."""
    task, x = ap.task, ap.x
    t = time_boot_ms(ap.t_s)
    if isinstance(task, OffboardTask) and isinstance(ap.offboard_in.value, AttitudeTarget):
        r = task.tracked
        to_norm = ap.values["MPC_THR_HOVER"] / ap.hover_thrust_n
        if isinstance(r, AttitudeSetpoint):
            return enc.attitude_target_encode(t, ROLL_RATE | PITCH_RATE, quaternion(r.roll_rad, r.pitch_rad, r.yaw_rad),
                                              *r.rate_frd, r.thrust_n * to_norm)
        if isinstance(r, RateSetpoint):
            return enc.attitude_target_encode(t, ATTITUDE, quaternion(x[3], x[4], x[5]), *r.rate_frd,
                                              r.thrust_n * to_norm)
    return enc.attitude_target_encode(t, NO_ATTITUDE_TARGET, quaternion(x[3], x[4], x[5]), 0.0, 0.0, 0.0, 0.0)


BUILDERS: dict[int, Callable[[m.MAVLink, Autopilot], Msg]] = {
    m.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: position_target_local_ned,
    m.MAVLINK_MSG_ID_ATTITUDE_TARGET: attitude_target,
}
# Hz on simulation time: PX4 streams both at 1.5 / 2 (GCS link) and 10 (onboard link)
DEFAULT_RATES_HZ: dict[int, float] = {
    m.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: 1.0,
    m.MAVLINK_MSG_ID_ATTITUDE_TARGET: 1.0,
}
