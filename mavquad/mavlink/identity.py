"""Who the vehicle claims to be on the wire: a PX4 quadrotor, its mode encoding and capabilities.

PX4 custom mode: ``custom_mode = main << 16 | sub << 24`` (px4_custom_mode.h). Every autopilot
:class:`Mode` has its PX4 (main, sub) pair: the AUTO sub-modes (hold = LOITER, mission, RTL, land,
takeoff, follow target), POSCTL (orbit is its sub-mode 1, as in PX4), ALTCTL, STABILIZED and
OFFBOARD. PX4's MANUAL, ACRO, RATTITUDE and the other AUTO sub-modes are not implemented and
DO_SET_MODE to them is DENIED.
"""

from __future__ import annotations

from mavquad.autopilot.failures import Unit
from mavquad.autopilot.modes import Mode
from mavquad.autopilot.vehicle import Autopilot
from mavquad.mavlink.link import mavlink2 as m

__all__ = ["CAPABILITIES", "MODE_OF_PX4", "PX4_MODE", "SENSORS", "base_mode", "custom_mode", "sensor_health",
           "sensors_present", "system_status"]

PX4_MODE: dict[Mode, tuple[int, int]] = {  # (main, sub)
    Mode.ALTCTL: (2, 0), Mode.POSCTL: (3, 0), Mode.ORBIT: (3, 1),
    Mode.TAKEOFF: (4, 2), Mode.HOLD: (4, 3), Mode.MISSION: (4, 4), Mode.RTL: (4, 5), Mode.LAND: (4, 6),
    Mode.FOLLOW_ME: (4, 8), Mode.OFFBOARD: (6, 0), Mode.STABILIZED: (7, 0),
}
MODE_OF_PX4: dict[tuple[int, int], Mode] = {pair: mode for mode, pair in PX4_MODE.items()}
_CUSTOM = {mode: main << 16 | sub << 24 for mode, (main, sub) in PX4_MODE.items()}

CAPABILITIES = (m.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | m.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | m.MAV_PROTOCOL_CAPABILITY_MISSION_INT | m.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE | m.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | m.MAV_PROTOCOL_CAPABILITY_FTP)

SENSORS = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL | m.MAV_SYS_STATUS_SENSOR_3D_MAG
           | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | m.MAV_SYS_STATUS_SENSOR_GPS
           | m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | m.MAV_SYS_STATUS_SENSOR_BATTERY | m.MAV_SYS_STATUS_PREARM_CHECK)


def custom_mode(mode: Mode) -> int:
    return _CUSTOM[mode]


def base_mode(ap: Autopilot) -> int:
    bits = (m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | m.MAV_MODE_FLAG_AUTO_ENABLED | m.MAV_MODE_FLAG_GUIDED_ENABLED
            | m.MAV_MODE_FLAG_STABILIZE_ENABLED)
    return bits | (m.MAV_MODE_FLAG_SAFETY_ARMED if ap.armed else 0)


def system_status(ap: Autopilot) -> int:
    if ap.crashed is not None:
        return m.MAV_STATE_EMERGENCY
    return m.MAV_STATE_ACTIVE if ap.armed else m.MAV_STATE_STANDBY


_FAILABLE = ((Unit.GYRO, m.MAV_SYS_STATUS_SENSOR_3D_GYRO), (Unit.ACCEL, m.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
             (Unit.GPS, m.MAV_SYS_STATUS_SENSOR_GPS))
_IMU = m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL


def sensors_present(ap: Autopilot) -> int:
    """SYS_STATUS present and enabled: the sensors, plus the AHRS (PX4's attitude estimate) while the vehicle
    flies on its estimator."""
    return SENSORS if ap.estimation is None else SENSORS | m.MAV_SYS_STATUS_AHRS


def sensor_health(ap: Autopilot) -> int:
    """Everything healthy, except the pre-arm check after a crash, a flight termination or with an empty
    battery, the battery while it has a fault (collapsing, deeply discharged or an injected failure: PX4's
    battery health), and each sensor with an injected failure (its bit and the pre-arm check).

    With the estimator on, as PX4's estimator checks: an estimate without GPS (EKF2_NOAID_TOUT) makes the GPS
    unhealthy (as does a receiver without a 3D fix), a diverged one the AHRS and the IMU; either fails the
    pre-arm check. MAVSDK's ``is_global_position_ok`` and ``is_local_position_ok`` follow the GPS bit."""
    failed = 0
    for unit, bit in _FAILABLE:
        if ap.failures.off(unit):
            failed |= bit
    est = ap.estimation
    if est is not None:
        h = est.health
        no_fix = est.gps is not None and est.gps.fix_type < m.GPS_FIX_TYPE_3D_FIX  # SIM_GPS1_NUMSATS < 4
        failed |= ((m.MAV_SYS_STATUS_SENSOR_GPS if h.no_gps or no_fix else 0)
                   | (m.MAV_SYS_STATUS_AHRS | _IMU if h.diverged else 0))
    reading = ap.failures.battery(ap.battery)
    unhealthy = ap.crashed is not None or ap.terminated or reading.remaining <= 0.05 or failed != 0
    health = (sensors_present(ap) if reading.healthy else sensors_present(ap) & ~m.MAV_SYS_STATUS_SENSOR_BATTERY)
    health &= ~failed
    return health & ~m.MAV_SYS_STATUS_PREARM_CHECK if unhealthy else health
