"""COMMAND_LONG / COMMAND_INT: one handler per MAV_CMD, each answered by exactly one COMMAND_ACK.

A handler gets a :class:`~mavquad.mavlink.command_args.Command` (both encodings normalised:
params 1..7 as floats, plus lat/lon/alt for position commands with their frame) and returns a
MAV_RESULT and an optional reason, which the server sends as STATUSTEXT. Handlers of other
services (calibration, orbit) live in their own modules and are listed here. Unknown commands
are MAV_RESULT_UNSUPPORTED; parameters out of range are MAV_RESULT_DENIED; NaN where MAVLink
means "default" or "unchanged" is that (``command_args.optional``), NaN or an infinity anywhere
else is DENIED (``BadParam``), and a handler that raises anyway is MAV_RESULT_FAILED: every
command gets exactly one answer.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mavquad.mavlink.calibration import preflight_calibration
from mavquad.mavlink.command_args import (
    BadParam,
    Command,
    Handler,
    Result,
    denied,
    from_outcome,
    integer,
    number,
    optional,
)
from mavquad.mavlink.failure_injection import inject_failure
from mavquad.mavlink.identity import MODE_OF_PX4
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.orbit import do_orbit

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["HANDLERS", "Command", "handle"]

FORCE_MAGIC = 21196.0  # param2 of COMPONENT_ARM_DISARM that forces it
AMSL_FRAMES = (m.MAV_FRAME_GLOBAL, m.MAV_FRAME_GLOBAL_INT)
RELATIVE_FRAMES = (m.MAV_FRAME_GLOBAL_RELATIVE_ALT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


def arm_disarm(srv: VehicleServer, c: Command) -> Result:
    force = c.p[1] == FORCE_MAGIC
    if c.p[0] == 1.0:
        return from_outcome(srv.ap.arm(force))
    if c.p[0] == 0.0:
        return from_outcome(srv.ap.disarm(force))
    return denied(f"Arm/disarm: param1 must be 0 or 1, got {c.p[0]}")


def set_mode(srv: VehicleServer, c: Command) -> Result:
    if not integer(c.p[0], "Set mode: base mode", 0, 255) & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return denied("Set mode: only PX4 custom modes are supported")
    main = integer(c.p[1], "Set mode: main mode", 0, 255)
    sub = integer(c.p[2], "Set mode: sub mode", 0, 255) if not math.isnan(c.p[2]) else 0
    mode = MODE_OF_PX4.get((main, sub))
    if mode is None:
        return denied(f"Set mode: PX4 mode {main}/{sub} not available")
    return from_outcome(srv.ap.set_mode(mode))


def _relative_alt(srv: VehicleServer, c: Command, alt: float) -> float:
    """Altitude above home of ``alt`` as the command's frame means it."""
    return alt if c.frame in RELATIVE_FRAMES else alt - srv.ap.home.alt_m


def takeoff(srv: VehicleServer, c: Command) -> Result:
    if optional(c.alt, "Takeoff: altitude") is None:
        return from_outcome(srv.ap.takeoff(None))
    if c.frame not in AMSL_FRAMES + RELATIVE_FRAMES:
        return denied(f"Takeoff: frame {c.frame} not supported")
    return from_outcome(srv.ap.takeoff(_relative_alt(srv, c, c.alt)))


def land(srv: VehicleServer, c: Command) -> Result:
    return from_outcome(srv.ap.land())


def return_to_launch(srv: VehicleServer, c: Command) -> Result:
    return from_outcome(srv.ap.return_to_launch())


def mission_start(srv: VehicleServer, c: Command) -> Result:
    first = optional(c.p[0], "Mission start: first item")
    start = 0 if first is None else integer(first, "Mission start: first item", 0, 0xFFFF)
    return from_outcome(srv.ap.start_mission(start or None))  # 0: carry on from the current item


def reposition(srv: VehicleServer, c: Command) -> Result:
    ap = srv.ap
    x = ap.x
    north, east = x[0], x[1]
    if not (math.isnan(c.lat) and math.isnan(c.lon)):
        if not (-90.0 <= c.lat <= 90.0 and -180.0 <= c.lon <= 180.0):
            return denied(f"Reposition: latitude/longitude out of range ({c.lat}, {c.lon})")
        north, east = ap.home.to_local(c.lat, c.lon)
    down = x[2]
    if optional(c.alt, "Reposition: altitude") is not None:
        if c.frame not in AMSL_FRAMES + RELATIVE_FRAMES:
            return denied(f"Reposition: frame {c.frame} not supported")
        down = -_relative_alt(srv, c, c.alt)
    speed = optional(c.p[0], "Reposition: speed")
    yaw = optional(c.p[3], "Reposition: yaw")
    if speed is not None and speed > 0:
        out = ap.change_speed(speed)
        if not out.ok:
            return from_outcome(out)
    return from_outcome(ap.goto(north, east, down, yaw))


def change_speed(srv: VehicleServer, c: Command) -> Result:
    speed = c.p[1]
    if speed == -1.0 or optional(speed, "Change speed: speed") is None:
        return m.MAV_RESULT_ACCEPTED, ""
    if speed == -2.0:
        return from_outcome(srv.ap.change_speed(None))
    return from_outcome(srv.ap.change_speed(speed))


def pause_continue(srv: VehicleServer, c: Command) -> Result:
    if c.p[0] == 0.0:
        return from_outcome(srv.ap.hold())
    if c.p[0] == 1.0:
        return from_outcome(srv.ap.start_mission())
    return denied(f"Pause/continue: param1 must be 0 or 1, got {c.p[0]}")


def set_mission_current(srv: VehicleServer, c: Command) -> Result:
    return from_outcome(srv.set_mission_current(integer(c.p[0], "Set mission current: sequence", 0, 0xFFFF)))


def request_message(srv: VehicleServer, c: Command) -> Result:
    """A message the vehicle does not have is DENIED without a STATUSTEXT: MAVSDK asks for several
    (COMPONENT_METADATA, ...) on every connection, and each ground station would show a warning."""
    msg_id = integer(c.p[0], "Request message: message id", 0, 0xFFFFFF)
    return (m.MAV_RESULT_ACCEPTED, "") if srv.send_message(msg_id) else (m.MAV_RESULT_DENIED, "")


def request_capabilities(srv: VehicleServer, c: Command) -> Result:
    srv.send_message(m.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    return m.MAV_RESULT_ACCEPTED, ""


def set_message_interval(srv: VehicleServer, c: Command) -> Result:
    msg_id = integer(c.p[0], "Message interval: message id", 0, 0xFFFFFF)
    interval = number(c.p[1], "Message interval: interval")
    if 0 < interval < 1000:
        return denied(f"Message interval {interval} us is faster than 1 kHz")
    if not srv.streams.set_interval(msg_id, interval, srv.ap.t_s):
        return denied(f"Message {msg_id} cannot be streamed")
    return m.MAV_RESULT_ACCEPTED, ""


def get_message_interval(srv: VehicleServer, c: Command) -> Result:
    msg_id = integer(c.p[0], "Get message interval: message id", 0, 0xFFFFFF)
    srv.send_after_ack(srv.link.encoder.message_interval_encode(msg_id, srv.streams.interval_us(msg_id)))
    return m.MAV_RESULT_ACCEPTED, ""


def reboot(srv: VehicleServer, c: Command) -> Result:
    if c.p[0] != 1.0:
        return denied("Reboot: only param1 = 1 (reboot autopilot) is supported")
    if srv.ap.armed:
        return denied("Reboot denied: disarm first")
    srv.ap.reboot()
    return m.MAV_RESULT_ACCEPTED, ""


def storage(srv: VehicleServer, c: Command) -> Result:
    if c.p[0] != 1.0:
        return denied("Preflight storage: only param1 = 1 (write parameters) is supported")
    return (m.MAV_RESULT_ACCEPTED, "") if srv.save_params() else (m.MAV_RESULT_FAILED, "No parameter file to write")


HANDLERS: dict[int, Handler] = {
    m.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    m.MAV_CMD_DO_SET_MODE: set_mode,
    m.MAV_CMD_NAV_TAKEOFF: takeoff,
    m.MAV_CMD_NAV_LAND: land,
    m.MAV_CMD_NAV_RETURN_TO_LAUNCH: return_to_launch,
    m.MAV_CMD_MISSION_START: mission_start,
    m.MAV_CMD_DO_REPOSITION: reposition,
    m.MAV_CMD_DO_CHANGE_SPEED: change_speed,
    m.MAV_CMD_DO_PAUSE_CONTINUE: pause_continue,
    m.MAV_CMD_DO_SET_MISSION_CURRENT: set_mission_current,
    m.MAV_CMD_REQUEST_MESSAGE: request_message,
    m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: request_capabilities,
    m.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    m.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    m.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN: reboot,
    m.MAV_CMD_PREFLIGHT_STORAGE: storage,
    m.MAV_CMD_PREFLIGHT_CALIBRATION: preflight_calibration,
    m.MAV_CMD_DO_ORBIT: do_orbit,
    m.MAV_CMD_INJECT_FAILURE: inject_failure,
}


def handle(srv: VehicleServer, c: Command) -> Result:
    """Run the handler for ``c`` (UNSUPPORTED if there is none, DENIED for a :class:`BadParam`)."""
    handler = HANDLERS.get(c.command)
    if handler is None:
        return m.MAV_RESULT_UNSUPPORTED, ""
    try:
        return handler(srv, c)
    except BadParam as exc:
        return denied(str(exc))

