"""What the controller tracks: setpoints, and waypoint references that produce them over time.

A :class:`WaypointReference` is a list of (time, position, heading) knots; between knots the
setpoint moves along a minimum-jerk (quintic) blend, zero velocity and acceleration at every
knot, or jumps at the knot ("step", the bare step inputs of a Simulink waypoint table).
The paper's mission (``paper_reference``) reads the paper's coordinates as North, East, Up and
its heading as a compass heading; docs/paper-reproduction.md says why and gives the timing.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from mavquad.control.kernels import wrap_pi

__all__ = ["PAPER_WAYPOINTS_NEU", "AttitudeSetpoint", "ControlSetpoint", "RateSetpoint", "Setpoint",
           "WaypointReference", "paper_reference", "wrap_pi"]

Vec3 = tuple[float, float, float]

# the paper's section 3: start, via, end (x North, y East, z Up, m) and heading (deg, clockwise)
PAPER_WAYPOINTS_NEU: tuple[tuple[Vec3, float], ...] = (
    ((1.5, 1.5, 1.5), 0.0),
    ((5.0, -3.0, 3.0), 45.0),
    ((0.0, 0.0, 0.0), 90.0),
)


@dataclass(frozen=True, slots=True)
class Setpoint:
    """Desired position, velocity (world NED) and feed-forward acceleration (m/s^2, NED, 0 = none)
    and heading (yaw, rad) with its rate: the position loop runs."""

    pos_ned: Vec3
    vel_ned: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_rad_s: float = 0.0
    acc_ned: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class AttitudeSetpoint:
    """Desired attitude (ZYX Euler, rad, as ``mavquad.state``), optional body-rate feed-forward
    (p, q, r, rad/s, FRD) and upward collective thrust (N): the position loop is skipped."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_n: float
    rate_frd: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True, slots=True)
class RateSetpoint:
    """Desired body rates (p, q, r, rad/s, FRD) and upward collective thrust (N): only the rate loop runs."""

    rate_frd: Vec3
    thrust_n: float


# what a controller accepts (``Controller.__call__`` and ``demand``)
ControlSetpoint = Setpoint | AttitudeSetpoint | RateSetpoint


@dataclass(frozen=True, slots=True)
class WaypointReference:
    """Piecewise reference through knots ``(t_s, pos_ned, yaw_rad)``, held after the last."""

    knots: tuple[tuple[float, Vec3, float], ...]
    profile: str = "minjerk"  # or "step"

    def __post_init__(self) -> None:
        if self.profile not in ("minjerk", "step"):
            raise ValueError(f"profile must be 'minjerk' or 'step', got {self.profile!r}")
        times = [k[0] for k in self.knots]
        if not times or any(b <= a for a, b in itertools.pairwise(times)):
            raise ValueError("knot times must be strictly increasing")

    def __call__(self, t: float) -> Setpoint:
        knots = self.knots
        if t <= knots[0][0]:
            return Setpoint(knots[0][1], yaw_rad=knots[0][2])
        for k in range(1, len(knots)):
            t1, p1, y1 = knots[k]
            if t < t1:
                if self.profile == "step":
                    return Setpoint(p1, yaw_rad=y1)
                t0, p0, y0 = knots[k - 1]
                span = t1 - t0
                s = (t - t0) / span
                blend = s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)
                rate = 30.0 * s * s * (1.0 - s) * (1.0 - s) / span
                d0, d1, d2 = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
                return Setpoint((p0[0] + d0 * blend, p0[1] + d1 * blend, p0[2] + d2 * blend),
                                (d0 * rate, d1 * rate, d2 * rate), y0 + (y1 - y0) * blend, (y1 - y0) * rate)
        return Setpoint(knots[-1][1], yaw_rad=knots[-1][2])


def neu_to_ned(p: Vec3) -> Vec3:
    """(North, East, Up) -> (North, East, Down)."""
    return (p[0], p[1], -p[2])


def paper_reference(profile: str = "minjerk", leg_s: float = 7.0, hold_s: float = 1.0,
                    pause_s: float = 2.0) -> WaypointReference:
    """The paper's section-3 mission: hold ``hold_s``, leg 1, pause at the via point, leg 2.

    Default timing (s): hold 0-1, fly 1-8, pause 8-10, fly 10-17, then hold to t_f = 20.
    The heading follows the legs: 0 deg at the start, 45 deg at the via point, 90 deg at the end.
    """
    (a, ha), (b, hb), (c, hc) = PAPER_WAYPOINTS_NEU
    t1 = hold_s + leg_s
    t2 = t1 + pause_s
    knots = (
        (0.0, neu_to_ned(a), math.radians(ha)),
        (hold_s, neu_to_ned(a), math.radians(ha)),
        (t1, neu_to_ned(b), math.radians(hb)),
        (t2, neu_to_ned(b), math.radians(hb)),
        (t2 + leg_s, neu_to_ned(c), math.radians(hc)),
    )
    return WaypointReference(knots, profile)
