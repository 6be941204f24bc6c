"""COMMAND_LONG / COMMAND_INT: one handler per MAV_CMD, each answered by exactly one COMMAND_ACK.

A handler gets a :class:`Command` (both encodings normalised: params 1..7 as floats, plus
lat/lon/alt for position commands with their frame) and returns a MAV_RESULT and an optional
reason, which the server sends as STATUSTEXT. Unknown commands are MAV_RESULT_UNSUPPORTED;
parameters out of range are MAV_RESULT_DENIED; NaN where MAVLink means "default" or "unchanged" is
that (:func:`optional`), NaN or an infinity anywhere else is DENIED (:class:`BadParam`), and a
handler that raises anyway is MAV_RESULT_FAILED: every command gets exactly one answer.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mavquad.autopilot.modes import Outcome, Verdict
from mavquad.mavlink.calibration import preflight_calibration
from mavquad.mavlink.identity import MODE_OF_PX4
from mavquad.mavlink.link import mavlink2 as m

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["HANDLERS", "BadParam", "Command", "handle", "integer", "number", "optional"]

FORCE_MAGIC = 21196.0  # param2 of COMPONENT_ARM_DISARM that forces it
_RESULT = {Verdict.ACCEPTED: m.MAV_RESULT_ACCEPTED, Verdict.DENIED: m.MAV_RESULT_DENIED,
           Verdict.TEMPORARILY_REJECTED: m.MAV_RESULT_TEMPORARILY_REJECTED, Verdict.FAILED: m.MAV_RESULT_FAILED}
AMSL_FRAMES = (m.MAV_FRAME_GLOBAL, m.MAV_FRAME_GLOBAL_INT)
RELATIVE_FRAMES = (m.MAV_FRAME_GLOBAL_RELATIVE_ALT, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True, slots=True)
class Command:
    """A command in either encoding; ``lat``/``lon`` in degrees (NaN: none), ``alt`` per ``frame``."""

    command: int
    p: tuple[float, float, float, float, float, float, float]  # param1..param7 (index 0..6)
    frame: int  # COMMAND_LONG: MAV_FRAME_GLOBAL (altitude AMSL)
    lat: float
    lon: float
    alt: float
    is_int: bool

    @classmethod
    def from_long(cls, msg: m.MAVLink_command_long_message) -> Command:
        p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        return cls(msg.command, p, m.MAV_FRAME_GLOBAL, msg.param5, msg.param6, msg.param7, False)

    @classmethod
    def from_int(cls, msg: m.MAVLink_command_int_message) -> Command:
        no_pos = msg.x == 0x7FFFFFFF or (msg.x == 0 and msg.y == 0)
        lat = math.nan if no_pos else msg.x * 1e-7
        lon = math.nan if no_pos else msg.y * 1e-7
        p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        return cls(msg.command, p, msg.frame, lat, lon, msg.z, True)


Result = tuple[int, str]
Handler = Callable[["VehicleServer", Command], Result]


class BadParam(ValueError):
    """A parameter the command cannot take; the message is the reason sent back (DENIED)."""


def optional(v: float, what: str) -> float | None:
    """None for NaN (MAVLink's "default/unchanged"), ``v`` if finite; an infinity is :class:`BadParam`."""
    if math.isnan(v):
        return None
    if math.isinf(v):
        raise BadParam(f"{what} must be finite, got {v}")
    return v


def number(v: float, what: str) -> float:
    """``v`` if finite, else :class:`BadParam`."""
    if not math.isfinite(v):
        raise BadParam(f"{what} must be a finite number, got {v}")
    return v


def integer(v: float, what: str, lo: int, hi: int) -> int:
    """``v`` as an int in [lo, hi], else :class:`BadParam`."""
    if not math.isfinite(v) or v != int(v) or not lo <= v <= hi:
        raise BadParam(f"{what} must be an integer in {lo}..{hi}, got {v}")
    return int(v)


def _from(outcome: Outcome) -> Result:
    return _RESULT[outcome.verdict], outcome.reason


def _denied(reason: str) -> Result:
    return m.MAV_RESULT_DENIED, reason


def arm_disarm(srv: VehicleServer, c: Command) -> Result:
    force = c.p[1] == FORCE_MAGIC
    if c.p[0] == 1.0:
        return _from(srv.ap.arm(force))
    if c.p[0] == 0.0:
        return _from(srv.ap.disarm(force))
    return _denied(f"Arm/disarm: param1 must be 0 or 1, got {c.p[0]}")


def set_mode(srv: VehicleServer, c: Command) -> Result:
    if not integer(c.p[0], "Set mode: base mode", 0, 255) & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return _denied("Set mode: only PX4 custom modes are supported")
    main = integer(c.p[1], "Set mode: main mode", 0, 255)
    sub = integer(c.p[2], "Set mode: sub mode", 0, 255) if not math.isnan(c.p[2]) else 0
    mode = MODE_OF_PX4.get((main, sub))
    if mode is None:
        return _denied(f"Set mode: PX4 mode {main}/{sub} not available")
    return _from(srv.ap.set_mode(mode))


def _relative_alt(srv: VehicleServer, c: Command, alt: float) -> float:
    """Altitude above home of ``alt`` as the command's frame means it."""
    return alt if c.frame in RELATIVE_FRAMES else alt - srv.ap.home.alt_m


def takeoff(srv: VehicleServer, c: Command) -> Result:
    if optional(c.alt, "Takeoff: altitude") is None:
        return _from(srv.ap.takeoff(None))
    if c.frame not in AMSL_FRAMES + RELATIVE_FRAMES:
        return _denied(f"Takeoff: frame {c.frame} not supported")
    return _from(srv.ap.takeoff(_relative_alt(srv, c, c.alt)))


def land(srv: VehicleServer, c: Command) -> Result:
    return _from(srv.ap.land())


def return_to_launch(srv: VehicleServer, c: Command) -> Result:
    return _from(srv.ap.return_to_launch())


def mission_start(srv: VehicleServer, c: Command) -> Result:
    first = optional(c.p[0], "Mission start: first item")
    start = 0 if first is None else integer(first, "Mission start: first item", 0, 0xFFFF)
    return _from(srv.ap.start_mission(start or None))  # 0: carry on from the current item


def reposition(srv: VehicleServer, c: Command) -> Result:
    ap = srv.ap
    x = ap.x
    north, east = x[0], x[1]
    if not (math.isnan(c.lat) and math.isnan(c.lon)):
        if not (-90.0 <= c.lat <= 90.0 and -180.0 <= c.lon <= 180.0):
            return _denied(f"Reposition: latitude/longitude out of range ({c.lat}, {c.lon})")
        north, east = ap.home.to_local(c.lat, c.lon)
    down = x[2]
    if optional(c.alt, "Reposition: altitude") is not None:
        if c.frame not in AMSL_FRAMES + RELATIVE_FRAMES:
            return _denied(f"Reposition: frame {c.frame} not supported")
        down = -_relative_alt(srv, c, c.alt)
    speed = optional(c.p[0], "Reposition: speed")
    yaw = optional(c.p[3], "Reposition: yaw")
    if speed is not None and speed > 0:
        out = ap.change_speed(speed)
        if not out.ok:
            return _from(out)
    return _from(ap.goto(north, east, down, yaw))


def change_speed(srv: VehicleServer, c: Command) -> Result:
    speed = c.p[1]
    if speed == -1.0 or optional(speed, "Change speed: speed") is None:
        return m.MAV_RESULT_ACCEPTED, ""
    if speed == -2.0:
        return _from(srv.ap.change_speed(None))
    return _from(srv.ap.change_speed(speed))


def pause_continue(srv: VehicleServer, c: Command) -> Result:
    if c.p[0] == 0.0:
        return _from(srv.ap.hold())
    if c.p[0] == 1.0:
        return _from(srv.ap.start_mission())
    return _denied(f"Pause/continue: param1 must be 0 or 1, got {c.p[0]}")


def set_mission_current(srv: VehicleServer, c: Command) -> Result:
    return _from(srv.set_mission_current(integer(c.p[0], "Set mission current: sequence", 0, 0xFFFF)))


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
        return _denied(f"Message interval {interval} us is faster than 1 kHz")
    if not srv.streams.set_interval(msg_id, interval, srv.ap.t_s):
        return _denied(f"Message {msg_id} cannot be streamed")
    return m.MAV_RESULT_ACCEPTED, ""


def get_message_interval(srv: VehicleServer, c: Command) -> Result:
    msg_id = integer(c.p[0], "Get message interval: message id", 0, 0xFFFFFF)
    srv.send_after_ack(srv.link.encoder.message_interval_encode(msg_id, srv.streams.interval_us(msg_id)))
    return m.MAV_RESULT_ACCEPTED, ""


def reboot(srv: VehicleServer, c: Command) -> Result:
    if c.p[0] != 1.0:
        return _denied("Reboot: only param1 = 1 (reboot autopilot) is supported")
    if srv.ap.armed:
        return _denied("Reboot denied: disarm first")
    srv.ap.reboot()
    return m.MAV_RESULT_ACCEPTED, ""


def storage(srv: VehicleServer, c: Command) -> Result:
    if c.p[0] != 1.0:
        return _denied("Preflight storage: only param1 = 1 (write parameters) is supported")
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
}


def handle(srv: VehicleServer, c: Command) -> Result:
    """Run the handler for ``c`` (UNSUPPORTED if there is none, DENIED for a :class:`BadParam`)."""
    handler = HANDLERS.get(c.command)
    if handler is None:
        return m.MAV_RESULT_UNSUPPORTED, ""
    try:
        return handler(srv, c)
    except BadParam as exc:
        return _denied(str(exc))

