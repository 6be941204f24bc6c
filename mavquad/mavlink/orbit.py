"""MAV_CMD_DO_ORBIT and ORBIT_EXECUTION_STATUS: the orbit microservice over MAVLink.

The command (COMMAND_LONG or COMMAND_INT) is validated here and handed to
:func:`mavquad.autopilot.tasks.orbit.start_orbit` in SI units:

- param1 radius (m; sign = direction, > 0 clockwise; NaN: default/current; 0, an infinity: DENIED;
  outside [1, ``MC_ORBIT_RAD_MAX``]: DENIED by the task, "Orbit radius limit exceeded");
- param2 tangential speed (m/s, >= 0; NaN: default/current; negative or infinite: DENIED);
- param3 ORBIT_YAW_BEHAVIOUR 0..4, 5 (UNCHANGED) or NaN: unchanged (a new orbit: ``MC_ORBIT_YAW_MOD``);
  anything else DENIED;
- param4 orbits: PX4 ignores it and so do we (NaN or a finite value >= 0, else DENIED);
- centre latitude/longitude (COMMAND_INT x/y degE7, INT32_MAX or 0/0: none; COMMAND_LONG param5/6
  degrees, NaN or 0/0: none): none is the vehicle's position (a running orbit: its centre);
  out of range: DENIED;
- centre altitude: **AMSL whatever the global frame says**, as PX4 reads it (MAVSDK 4.1's
  ``do_orbit`` sends frame GLOBAL_RELATIVE_ALT with an AMSL altitude); NaN: the vehicle's altitude
  (a running orbit: its own); it must be 1..1000 m above home (else DENIED: the ground is at home's
  altitude here); COMMAND_INT frames other than GLOBAL(_INT) and GLOBAL_RELATIVE_ALT(_INT): DENIED.

Not flying: TEMPORARILY_REJECTED (PX4's code when its commander cannot switch to Orbit).
:class:`OrbitStatus` sends ORBIT_EXECUTION_STATUS at PX4's 2 Hz (simulated time) while the orbit
task flies, and not otherwise (so it is no ``telemetry.BUILDERS`` stream: REQUEST_MESSAGE for it is
DENIED, SET_MESSAGE_INTERVAL too): radius signed by direction, frame GLOBAL, centre lat/lon degE7
and altitude AMSL.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mavquad.autopilot.tasks.orbit import OrbitRequest, OrbitTask, YawBehaviour, start_orbit
from mavquad.mavlink import command_args as cmd
from mavquad.mavlink.link import mavlink2 as m

if TYPE_CHECKING:
    from mavquad.mavlink.command_args import Command
    from mavquad.mavlink.server import Handler, VehicleServer

__all__ = ["OrbitStatus", "do_orbit", "orbit_execution_status"]

STATUS_HZ = 2.0  # PX4 mavlink_main: ORBIT_EXECUTION_STATUS
ALT_RANGE_M = (1.0, 1000.0)  # centre altitude above home
GLOBAL_FRAMES = (m.MAV_FRAME_GLOBAL, m.MAV_FRAME_GLOBAL_INT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
YAW_UNCHANGED = m.ORBIT_YAW_BEHAVIOUR_UNCHANGED


def do_orbit(srv: VehicleServer, c: Command) -> tuple[int, str]:
    """The MAV_CMD_DO_ORBIT handler (``commands.HANDLERS``)."""

    ap = srv.ap
    radius = cmd.optional(c.p[0], "Orbit: radius")
    if radius == 0.0:
        raise cmd.BadParam("Orbit: radius must not be 0 (its sign is the direction; NaN for the default)")
    speed = cmd.optional(c.p[1], "Orbit: velocity")
    if speed is not None and speed < 0.0:
        raise cmd.BadParam(f"Orbit: velocity must be >= 0 m/s (the radius' sign is the direction), got {speed}")
    yaw_raw = c.p[2]
    yaw = None
    if not math.isnan(yaw_raw) and yaw_raw != YAW_UNCHANGED:
        yaw = YawBehaviour(cmd.integer(yaw_raw, "Orbit: yaw behaviour", 0, len(YawBehaviour) - 1))
    orbits = cmd.optional(c.p[3], "Orbit: orbits")
    if orbits is not None and orbits < 0.0:
        raise cmd.BadParam(f"Orbit: orbits must be >= 0 (0: forever), got {orbits}")
    if c.is_int and c.frame not in GLOBAL_FRAMES:
        raise cmd.BadParam(f"Orbit: frame {c.frame} not supported (global frames only)")
    centre = None
    if not (math.isnan(c.lat) and math.isnan(c.lon)) and not (c.lat == 0.0 and c.lon == 0.0):
        if not (-90.0 <= c.lat <= 90.0 and -180.0 <= c.lon <= 180.0):
            raise cmd.BadParam(f"Orbit: centre latitude/longitude out of range ({c.lat}, {c.lon})")
        centre = ap.home.to_local(c.lat, c.lon)
    alt = cmd.optional(c.alt, "Orbit: altitude")
    down = None
    if alt is not None:
        above_home = alt - ap.home.alt_m
        if not ALT_RANGE_M[0] <= above_home <= ALT_RANGE_M[1]:
            raise cmd.BadParam(f"Orbit: altitude {alt:g} m AMSL is {above_home:g} m above home, "
                               f"outside {ALT_RANGE_M[0]:g}..{ALT_RANGE_M[1]:g} m")
        down = -above_home
    return cmd.from_outcome(start_orbit(ap, OrbitRequest(radius, speed, yaw, centre, down)))


def orbit_execution_status(srv: VehicleServer, task: OrbitTask) -> m.MAVLink_message:
    """ORBIT_EXECUTION_STATUS for the orbit ``task`` flies."""
    ap = srv.ap
    cn, ce, cd = task.centre_ned
    lat, lon = ap.home.to_global(cn, ce)
    radius = task.radius_m if task.clockwise else -task.radius_m
    return srv.link.encoder.orbit_execution_status_encode(int(ap.t_s * 1e6), radius, m.MAV_FRAME_GLOBAL,
                                                          round(lat * 1e7), round(lon * 1e7), ap.home.alt_m - cd)


class OrbitStatus:
    """Streams ORBIT_EXECUTION_STATUS while orbiting (a service: it handles no message)."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.handlers: dict[str, Handler] = {}
        self._due_s = -math.inf

    def tick(self, wall_s: float) -> None:
        """One comparison per loop; a message at 2 Hz of simulated time while the orbit task flies."""
        task = self.srv.ap.task
        if not isinstance(task, OrbitTask):
            self._due_s = -math.inf
            return
        t = self.srv.ap.t_s
        if t >= self._due_s:
            self._due_s = t + 1.0 / STATUS_HZ
            self.srv.send(orbit_execution_status(self.srv, task))
