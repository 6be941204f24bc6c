"""Orbit (PX4's POSCTL sub-mode ORBIT, started by MAV_CMD_DO_ORBIT): onto a circle, then round it.

As PX4's FlightTaskOrbit: a new orbit is around where the vehicle is, 1 m radius, 1 m/s clockwise,
yaw as ``MC_ORBIT_YAW_MOD``; a request changes what it gives and keeps the rest (a running orbit
keeps its own values). The radius must lie in [1 m, ``MC_ORBIT_RAD_MAX``]; the speed is limited to
``MPC_XY_VEL_MAX`` and lowered so that the centripetal acceleration v^2/r stays below PX4's fixed
2 m/s^2 (a small circle is safer than a fast one). The vehicle first flies to the closest point of
the circle at ``MPC_XY_CRUISE`` facing the centre, then goes round, its tangential speed ramping at
``MPC_ACC_HOR``; a new request re-approaches only when the new circle is more than 2 m away
horizontally (0.8 m vertically: PX4's acceptance radii), otherwise the orbit flows onto it. The
setpoint comes from :class:`~mavquad.autopilot.tasks.tracking.SetpointTracker`: position,
velocity and the centripetal acceleration as feed-forward, with no jump anywhere.

Heading (MAVLink ORBIT_YAW_BEHAVIOUR), turned at most at ``MPC_YAWRAUTO_MAX``: front to the centre,
the heading held when the command came, uncontrolled (the heading the orbit began with stays),
front along the direction of travel, or the pilot's yaw stick (as in the manual modes: up to
``MPC_MAN_Y_MAX``, ``MPC_YAW_EXPO``, ``MPC_HOLD_DZ``; held without stick input). Any mode change
ends the orbit (the autopilot drops the task).
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mavquad.autopilot.modes import OK, Mode, Outcome, Verdict, denied
from mavquad.autopilot.navigator import Limits
from mavquad.autopilot.tasks.manual import Sticks, expo_deadzone, sticks_alive
from mavquad.autopilot.tasks.tracking import ZERO, Pacer, SetpointTracker, TrackLimits, turn_towards
from mavquad.control.reference import Setpoint

if TYPE_CHECKING:
    from mavquad.autopilot.vehicle import Autopilot

__all__ = ["OrbitRequest", "OrbitTask", "YawBehaviour", "start_orbit"]

RADIUS_MIN_M = 1.0  # PX4 FlightTaskOrbit: smallest radius (MC_ORBIT_RAD_MAX is the largest)
CENTRIPETAL_MAX_M_S2 = 2.0  # PX4's fixed limit on v^2 / r
DEFAULT_SPEED_M_S = 1.0  # PX4: a new orbit without a speed
ON_CIRCLE_M = 2.0  # PX4's horizontal acceptance radius: nearer than this to a new circle, no re-approach
ON_CIRCLE_ALT_M = 0.8  # PX4's NAV_MC_ALT_RAD default, the same vertically
ARRIVED_M, ARRIVED_M_S = 0.05, 0.1  # approach done: setpoint this close to the circle point and this slow
FACE_CENTRE_MIN_M = 0.5  # nearer the centre than this the bearing to it is meaningless: heading kept


class YawBehaviour(enum.IntEnum):
    """MAVLink ORBIT_YAW_BEHAVIOUR (5, UNCHANGED, is "no change" and arrives as None)."""

    FRONT_TO_CENTRE = 0
    INITIAL_HEADING = 1
    UNCONTROLLED = 2
    FRONT_TANGENT = 3
    RC_CONTROLLED = 4


@dataclass(frozen=True, slots=True)
class OrbitRequest:
    """A DO_ORBIT in SI units, local NED; None: a new orbit's default, or the running orbit's value."""

    radius_m: float | None = None  # signed: > 0 clockwise seen from above, < 0 counter-clockwise
    speed_m_s: float | None = None  # tangential speed, >= 0
    yaw: YawBehaviour | None = None
    centre_ne: tuple[float, float] | None = None  # north, east (m)
    centre_down_m: float | None = None


def start_orbit(ap: Autopilot, request: OrbitRequest) -> Outcome:
    """DO_ORBIT: change the running orbit, or start one (in flight only); a refusal changes nothing."""
    task = ap.task
    if isinstance(task, OrbitTask):
        return task.apply(ap, request)
    if not (ap.armed and ap.in_air):
        return Outcome(Verdict.TEMPORARILY_REJECTED, "Orbit rejected: not flying")
    task = OrbitTask(ap)
    out = task.apply(ap, request)
    return ap.start_task(task) if out.ok else out


class OrbitTask:
    """The orbit flight task; ``centre_ned``, ``radius_m`` and ``clockwise`` say what it flies."""

    mode = Mode.ORBIT

    def __init__(self, ap: Autopilot) -> None:
        x = ap.x
        self.tracker = SetpointTracker((x[0], x[1], x[2]), (x[6], x[7], x[8]))
        self.yaw = self.initial_heading = float(x[5])
        self.centre_ned: tuple[float, float, float] = (float(x[0]), float(x[1]), float(x[2]))
        self.radius_m = RADIUS_MIN_M
        self.clockwise = True
        self.speed_m_s = DEFAULT_SPEED_M_S  # commanded tangential speed (magnitude)
        self.yaw_behaviour = YawBehaviour(int(ap.values["MC_ORBIT_YAW_MOD"]))
        self.approaching = True
        self._approach_to = self.centre_ned
        self._phase = 0.0  # angle of the setpoint seen from the centre, from North towards East
        self._speed = 0.0  # signed tangential speed now (> 0 clockwise)
        self._limits: Limits | None = None
        self._approach_lim = self._orbit_lim = TrackLimits(0.0, 0.0, 0.0, 0.0)
        self._pacer = Pacer()
        self._sp = Setpoint(self.tracker.pos, self.tracker.vel, self.yaw)

    # ----------------------------------------------------------------- the command
    def apply(self, ap: Autopilot, req: OrbitRequest) -> Outcome:
        """Take what ``req`` gives; refused (and nothing changed) when the radius is out of range."""
        radius = self.radius_m if req.radius_m is None else abs(req.radius_m)
        r_max = ap.values["MC_ORBIT_RAD_MAX"]
        if not RADIUS_MIN_M <= radius <= r_max:
            return denied(f"Orbit radius limit exceeded: {radius:g} m is outside {RADIUS_MIN_M:g}..{r_max:g} m")
        if req.radius_m is not None:
            self.clockwise = req.radius_m > 0
        speed = self.speed_m_s if req.speed_m_s is None else req.speed_m_s
        self.radius_m = radius
        self.speed_m_s = min(speed, ap.values["MPC_XY_VEL_MAX"], math.sqrt(CENTRIPETAL_MAX_M_S2 * radius))
        if req.yaw is not None:
            self.yaw_behaviour = req.yaw
        self.initial_heading = float(ap.x[5])
        cn, ce, cd = self.centre_ned
        if req.centre_ne is not None:
            cn, ce = req.centre_ne
        if req.centre_down_m is not None:
            cd = req.centre_down_m
        self.centre_ned = (cn, ce, cd)
        self._join()
        return OK

    def _join(self) -> None:
        """Keep orbiting onto a circle this close, else approach its closest point (PX4's re-approach)."""
        (px, py, pz), (cn, ce, cd), r = self.tracker.pos, self.centre_ned, self.radius_m
        dn, de = px - cn, py - ce
        d = math.hypot(dn, de)
        if not self.approaching and abs(d - r) < ON_CIRCLE_M and abs(pz - cd) < ON_CIRCLE_ALT_M:
            self._phase = math.atan2(de, dn)
            return
        self.approaching = True
        if d > 1e-6:
            un, ue = dn / d, de / d
        else:  # at the centre: back away from the heading, so that the front faces the centre
            un, ue = -math.cos(self.yaw), -math.sin(self.yaw)
        self._approach_to = (cn + r * un, ce + r * ue, cd)

    # ----------------------------------------------------------------- flying
    def _refresh_limits(self, ap: Autopilot, lim: Limits) -> None:
        """Tracker limits, rebuilt only when the parameters (hence ``ap.limits()``) change."""
        v = ap.values
        self._limits = lim
        self._approach_lim = TrackLimits(v["MPC_XY_CRUISE"], lim.up_m_s, lim.down_m_s, lim.accel_m_s2)
        self._orbit_lim = TrackLimits(v["MPC_XY_VEL_MAX"], lim.up_m_s, lim.down_m_s, lim.accel_m_s2)

    def update(self, ap: Autopilot, dt_s: float) -> Setpoint:
        """The setpoint, recomputed at 50 Hz (:class:`~mavquad.autopilot.tasks.tracking.Pacer`)."""
        dt_s = self._pacer.step(dt_s)
        if not dt_s:
            return self._sp
        lim = ap.limits()
        if lim is not self._limits:
            self._refresh_limits(ap, lim)
        tr = self.tracker
        cn, ce, _ = self.centre_ned
        yaw = self.yaw
        if self.approaching:
            to = self._approach_to
            tr.update(to, ZERO, ZERO, self._approach_lim, dt_s)
            (px, py, pz), (vx, vy, vz) = tr.pos, tr.vel
            if ((px - to[0]) ** 2 + (py - to[1]) ** 2 + (pz - to[2]) ** 2 < ARRIVED_M * ARRIVED_M
                    and vx * vx + vy * vy + vz * vz < ARRIVED_M_S * ARRIVED_M_S):
                self.approaching = False
                self._phase, self._speed = math.atan2(to[1] - ce, to[0] - cn), 0.0
            target = math.atan2(ce - py, cn - px) if math.hypot(ce - py, cn - px) > FACE_CENTRE_MIN_M else yaw
        else:
            target = self._circle(tr, dt_s, lim.accel_m_s2)
        self.yaw = turn_towards(yaw, target, lim.yaw_rate_rad_s * dt_s)
        if self.yaw_behaviour is YawBehaviour.RC_CONTROLLED and not self.approaching:
            self.yaw = math.remainder(self.yaw + _stick_yaw_rate(ap) * dt_s, 2 * math.pi)
        self._sp = Setpoint(tr.pos, tr.vel, self.yaw, math.remainder(self.yaw - yaw, 2 * math.pi) / dt_s, tr.acc)
        return self._sp

    def _circle(self, tr: SetpointTracker, dt: float, accel: float) -> float:
        """Advance round the circle (speed ramped at ``accel``); returns the heading to turn to."""
        commanded = self.speed_m_s if self.clockwise else -self.speed_m_s
        dv = max(-accel * dt, min(accel * dt, commanded - self._speed))
        v = self._speed = self._speed + dv
        r = self.radius_m
        phase = self._phase = math.remainder(self._phase + v / r * dt, 2 * math.pi)
        c, s = math.cos(phase), math.sin(phase)
        cn, ce, cd = self.centre_ned
        a_c, a_t = v * v / r, dv / dt
        tr.update((cn + r * c, ce + r * s, cd), (-v * s, v * c, 0.0), (-a_c * c - a_t * s, -a_c * s + a_t * c, 0.0),
                  self._orbit_lim, dt)
        behaviour = self.yaw_behaviour
        if behaviour is YawBehaviour.FRONT_TO_CENTRE:
            return phase + math.pi
        if behaviour is YawBehaviour.FRONT_TANGENT:
            return phase + (math.pi / 2 if self.clockwise else -math.pi / 2)
        if behaviour is YawBehaviour.INITIAL_HEADING:
            return self.initial_heading
        return self.yaw  # uncontrolled, or the stick (applied by ``update``)

    def input_lost(self, ap: Autopilot) -> tuple[Mode, str] | None:
        """An orbit needs no input stream."""
        return None


def _stick_yaw_rate(ap: Autopilot) -> float:
    """Yaw rate (rad/s) from the pilot's yaw stick as the manual modes read it; 0 without fresh input."""
    sticks = ap.manual_in.value
    if not isinstance(sticks, Sticks) or not sticks_alive(ap):
        return 0.0
    v = ap.values
    return expo_deadzone(sticks.yaw, v["MPC_YAW_EXPO"], v["MPC_HOLD_DZ"]) * math.radians(v["MPC_MAN_Y_MAX"])
