"""Who the vehicle claims to be on the wire: a PX4 quadrotor, its mode encoding and capabilities.

PX4 custom mode: ``custom_mode = main << 16 | sub << 24`` (px4_custom_mode.h). The autopilot's
own :class:`Mode` maps onto AUTO sub-modes; MAVSDK's hold, mission, RTL, land and takeoff all
use these. Manual, position, offboard and the other PX4 modes are not implemented (no RC, no
offboard) and DO_SET_MODE to them is DENIED.
"""

from __future__ import annotations

from mavquad.autopilot.modes import Mode
from mavquad.autopilot.vehicle import Autopilot
from mavquad.mavlink.link import mavlink2 as m

__all__ = ["CAPABILITIES", "MODE_OF_PX4", "base_mode", "custom_mode", "system_status"]

PX4_MAIN_AUTO = 4
_PX4_SUB = {Mode.TAKEOFF: 2, Mode.HOLD: 3, Mode.MISSION: 4, Mode.RTL: 5, Mode.LAND: 6}
MODE_OF_PX4: dict[tuple[int, int], Mode] = {(PX4_MAIN_AUTO, sub): mode for mode, sub in _PX4_SUB.items()}

CAPABILITIES = (m.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | m.MAV_PROTOCOL_CAPABILITY_MISSION_INT | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2)

SENSORS = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL | m.MAV_SYS_STATUS_SENSOR_3D_MAG
           | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | m.MAV_SYS_STATUS_SENSOR_GPS
           | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | m.MAV_SYS_STATUS_SENSOR_BATTERY | m.MAV_SYS_STATUS_PREARM_CHECK)


def custom_mode(mode: Mode) -> int:
    return PX4_MAIN_AUTO << 16 | _PX4_SUB[mode] << 24


def base_mode(ap: Autopilot) -> int:
    bits = (m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_AUTO_ENABLED | m.MAV_MODE_FLAG_GUIDED_ENABLED
            | m.MAV_MODE_FLAG_STABILIZE_ENABLED)
    return bits | (m.MAV_MODE_FLAG_SAFETY_ARMED if ap.armed else 0)


def system_status(ap: Autopilot) -> int:
    if ap.crashed is not None:
        return m.MAV_STATE_EMERGENCY
    return m.MAV_STATE_ACTIVE if ap.armed else m.MAV_STATE_STANDBY


def sensor_health(ap: Autopilot) -> int:
    """Everything healthy, except the pre-arm check after a crash or with an empty battery."""
    unhealthy = ap.crashed is not None or ap.battery.remaining <= 0.05
    return SENSORS & ~m.MAV_SYS_STATUS_PREARM_CHECK if unhealthy else SENSORS
