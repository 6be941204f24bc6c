"""A setpoint that chases a moving desired state within speed and acceleration limits.

The trajectory tasks (orbit, follow-me) say where the vehicle should be now: a desired position,
velocity and acceleration. Handing that straight to the controller would make the setpoint jump
whenever the trajectory starts away from the vehicle or changes (a new circle, a new follow
distance). :class:`SetpointTracker` keeps a setpoint of its own and pulls it onto the desired
state with a critically damped second-order law (position gain ``K_POS``, velocity gain ``K_VEL``:
2 rad/s, damping 1), with the desired velocity and acceleration as feed-forward. The correction's
speed is limited (horizontal and vertical apart, and by a braking curve so that it stops without
overshoot) and so is its acceleration. On the trajectory the setpoint *is* the trajectory (same
position, velocity and acceleration); off it, it converges smoothly.

:class:`Pacer` runs such a task at PX4's position-control rate (mc_pos_control takes every other
local position, 50 Hz) instead of every controller tick: the controller holds each setpoint for
20 ms, and the setpoint is computed for the middle of that span (the first one half a period ahead)
so that the vehicle neither lags nor leads it on average. A task then costs a fifth of what it
would at the controller's 250 Hz (a few microseconds per tick on average): the vehicle loop stays
fast.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["K_POS", "K_VEL", "PERIOD_S", "ZERO", "Pacer", "SetpointTracker", "TrackLimits", "correction_speed",
           "turn_towards"]

Vec3 = tuple[float, float, float]
ZERO: Vec3 = (0.0, 0.0, 0.0)

K_POS = 1.0  # 1/s: position error -> correction speed
K_VEL = 4.0  # 1/s: velocity error -> correction acceleration
BRAKE_SHARE = 0.4  # share of the acceleration limit the braking curve plans with (the rest absorbs the lag)
TWO_PI = 2.0 * math.pi
PERIOD_S = 0.02  # PX4 mc_pos_control: 50 Hz


@dataclass(frozen=True, slots=True)
class TrackLimits:
    """Limits of the tracker's correction: speeds (m/s) and acceleration (m/s^2, horizontal and vertical)."""

    horizontal_m_s: float
    up_m_s: float
    down_m_s: float
    accel_m_s2: float


def correction_speed(error: float, accel: float) -> float:
    """Rate that closes ``error`` (>= 0): ``K_POS`` times it, and no faster than braking at a share of ``accel``
    allows (any unit: m and m/s^2, or rad and rad/s^2)."""
    return min(K_POS * error, math.sqrt(2.0 * BRAKE_SHARE * accel * error))


class SetpointTracker:
    """The setpoint (``pos``, ``vel``, ``acc``, NED) that ``update`` moves onto a desired state."""

    def __init__(self, pos_ned: Vec3, vel_ned: Vec3 = ZERO) -> None:
        self.reset(pos_ned, vel_ned)

    def reset(self, pos_ned: Vec3, vel_ned: Vec3 = ZERO) -> None:
        """Start from ``pos_ned`` moving at ``vel_ned`` (where the vehicle is when a task takes over)."""
        self.pos: Vec3 = (float(pos_ned[0]), float(pos_ned[1]), float(pos_ned[2]))
        self.vel: Vec3 = (float(vel_ned[0]), float(vel_ned[1]), float(vel_ned[2]))
        self.acc: Vec3 = ZERO

    def update(self, pos_d: Vec3, vel_d: Vec3, acc_d: Vec3, lim: TrackLimits, dt: float) -> None:
        """Advance ``dt`` towards the desired position, velocity and acceleration (NED)."""
        (px, py, pz), (vx, vy, vz) = self.pos, self.vel
        a_lim = lim.accel_m_s2
        ex, ey, ez = pos_d[0] - px, pos_d[1] - py, pos_d[2] - pz
        eh = math.sqrt(ex * ex + ey * ey)
        wx, wy = vel_d[0], vel_d[1]
        if eh > 1e-9:
            k = correction_speed(eh, a_lim) / eh
            wx, wy = wx + ex * k, wy + ey * k
        wh = math.sqrt(wx * wx + wy * wy)
        if wh > lim.horizontal_m_s:
            wx, wy = wx * lim.horizontal_m_s / wh, wy * lim.horizontal_m_s / wh
        wz = vel_d[2] + math.copysign(correction_speed(abs(ez), a_lim), ez)
        wz = max(-lim.up_m_s, min(lim.down_m_s, wz))
        bx, by, bz = K_VEL * (wx - vx), K_VEL * (wy - vy), K_VEL * (wz - vz)
        bh = math.sqrt(bx * bx + by * by)
        if bh > a_lim:
            bx, by = bx * a_lim / bh, by * a_lim / bh
        bz = max(-a_lim, min(a_lim, bz))
        ax, ay, az = acc_d[0] + bx, acc_d[1] + by, acc_d[2] + bz
        h = 0.5 * dt * dt
        self.pos = (px + vx * dt + ax * h, py + vy * dt + ay * h, pz + vz * dt + az * h)
        self.vel = (vx + ax * dt, vy + ay * dt, vz + az * dt)
        self.acc = (ax, ay, az)


class Pacer:
    """Says when a paced task computes its next setpoint, and over how much simulated time."""

    def __init__(self) -> None:
        self._elapsed = -1.0  # < 0: not started

    def step(self, dt_s: float) -> float:
        """Simulated time to advance the task by now (s), or 0.0 if its setpoint holds for this tick."""
        if self._elapsed < 0.0:  # first call: half a period ahead, the middle of the span it is held for
            self._elapsed = 0.0
            return 0.5 * PERIOD_S
        self._elapsed += dt_s
        if self._elapsed < PERIOD_S - 1e-9:
            return 0.0
        step, self._elapsed = self._elapsed, 0.0
        return step


def turn_towards(yaw_rad: float, target_rad: float, max_step_rad: float) -> float:
    """``yaw_rad`` turned towards ``target_rad`` the short way by at most ``max_step_rad``, in [-pi, pi]."""
    err = math.remainder(target_rad - yaw_rad, TWO_PI)
    return math.remainder(yaw_rad + max(-max_step_rad, min(max_step_rad, err)), TWO_PI)
