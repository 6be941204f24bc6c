"""A setpoint that travels to a target with speed, acceleration and yaw-rate limits.

The controllers track position + velocity setpoints; a target that jumps would saturate them.
:class:`PathFollower` moves the setpoint along the straight line to the target with a
trapezoidal speed profile (accelerate, cruise, brake to stop at the target), horizontal and
vertical speed limited separately, and turns the heading at a bounded rate; its acceleration goes
to the controller as feed-forward, so the vehicle does not lag the profile. A hold brakes at the
acceleration limit to :meth:`PathFollower.stopping_point` and stays there (PX4's braking in
Hold/Pause), instead of stopping the setpoint dead. Plain floats: it runs at the controller rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavquad.control.reference import Setpoint, wrap_pi

__all__ = ["Limits", "PathFollower"]

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, slots=True, kw_only=True)
class Limits:
    """Speed limits of the travelling setpoint."""

    horizontal_m_s: float = 5.0
    up_m_s: float = 2.0
    down_m_s: float = 1.0
    accel_m_s2: float = 2.0
    yaw_rate_rad_s: float = math.radians(45.0)


class PathFollower:
    """The travelling setpoint; ``update`` advances it by ``dt`` towards a target."""

    def __init__(self, pos_ned: Vec3, yaw_rad: float) -> None:
        self.reset(pos_ned, yaw_rad)

    def reset(self, pos_ned: Vec3, yaw_rad: float, vel_ned: Vec3 = (0.0, 0.0, 0.0)) -> None:
        """Jump to ``pos_ned`` moving at ``vel_ned`` (a mode starting from where the vehicle is)."""
        self.pos: Vec3 = (float(pos_ned[0]), float(pos_ned[1]), float(pos_ned[2]))
        self.vel: Vec3 = (float(vel_ned[0]), float(vel_ned[1]), float(vel_ned[2]))
        self.yaw = float(yaw_rad)
        self._resting: Setpoint | None = None  # the setpoint while at rest on the target (returned as is)

    def stopping_point(self, accel_m_s2: float) -> Vec3:
        """Where the setpoint comes to rest braking at ``accel_m_s2``: pos + v |v| / (2 a)."""
        (px, py, pz), (vx, vy, vz) = self.pos, self.vel
        k = math.sqrt(vx * vx + vy * vy + vz * vz) / (2.0 * accel_m_s2)
        return (px + vx * k, py + vy * k, pz + vz * k)

    def update(self, target: Vec3, yaw_target: float | None, limits: Limits, dt: float) -> Setpoint:
        """Advance towards ``target`` (and heading ``yaw_target``, None = keep) and return the setpoint.

        At rest on the target with the heading reached, the same setpoint object comes back (a holding
        vehicle costs one comparison: its control row is then left as it is)."""
        rest = self._resting
        if rest is not None and target == rest.pos_ned and (yaw_target is None or yaw_target == rest.yaw_rad):
            return rest
        (px, py, pz), (vx, vy, vz) = self.pos, self.vel
        dx, dy, dz = target[0] - px, target[1] - py, target[2] - pz
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        wx = wy = wz = 0.0
        if dist > 1e-9:
            horizontal, vertical = math.hypot(dx, dy) / dist, abs(dz) / dist
            v_limit = limits.down_m_s if dz > 0 else limits.up_m_s
            speed = min(limits.horizontal_m_s / horizontal if horizontal > 1e-9 else math.inf,
                        v_limit / vertical if vertical > 1e-9 else math.inf,
                        math.sqrt(2 * limits.accel_m_s2 * dist))
            wx, wy, wz = dx / dist * speed, dy / dist * speed, dz / dist * speed
        ax, ay, az = wx - vx, wy - vy, wz - vz
        dv = math.sqrt(ax * ax + ay * ay + az * az)
        max_dv = limits.accel_m_s2 * dt
        if dv > max_dv:
            ax, ay, az = ax * max_dv / dv, ay * max_dv / dv, az * max_dv / dv
        vx, vy, vz = vx + ax, vy + ay, vz + az
        if dist <= math.sqrt(vx * vx + vy * vy + vz * vz) * dt or dist < 1e-4:
            self.pos, self.vel = (target[0], target[1], target[2]), (0.0, 0.0, 0.0)
            acc = (0.0, 0.0, 0.0)
        else:
            self.pos, self.vel = (px + vx * dt, py + vy * dt, pz + vz * dt), (vx, vy, vz)
            acc = (ax / dt, ay / dt, az / dt)
        yaw_rate = 0.0
        if yaw_target is not None:
            err = wrap_pi(yaw_target - self.yaw)
            max_turn = limits.yaw_rate_rad_s * dt
            turn = max(-max_turn, min(max_turn, err))
            self.yaw = wrap_pi(self.yaw + turn)
            yaw_rate = turn / dt if abs(err) > max_turn else 0.0
        sp = Setpoint(self.pos, self.vel, self.yaw, yaw_rate, acc)
        at_rest = self.vel == (0.0, 0.0, 0.0) and yaw_rate == 0.0 and self.pos == tuple(target)
        self._resting = sp if at_rest and (yaw_target is None or yaw_target == self.yaw) else None
        return sp
