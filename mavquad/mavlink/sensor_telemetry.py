"""Builders for the sensor, estimator and actuator messages, as PX4 fills them (docs/telemetry.md).

The readings come from :func:`mavquad.sensors.read`, once per tick however many of these messages
go out in it; odometry is the true state (a perfect estimate). ``telemetry`` merges
:data:`BUILDERS` and :data:`DEFAULT_RATES_HZ` into its own tables and gates the streams in
:data:`GATES` (a sensor that is switched off sends nothing).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TypeAlias

from mavquad import sensors
from mavquad.autopilot.vehicle import Autopilot
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.units import quaternion, time_boot_ms, time_usec

__all__ = ["BUILDERS", "DEFAULT_RATES_HZ", "GATES", "rangefinder_enabled"]

Msg: TypeAlias = m.MAVLink_message

ONE_G_M_S2 = 9.80665  # PX4's CONSTANTS_ONE_G: SCALED_IMU/RAW_IMU accelerations are in units of it / 1000
INT16_MAX = 32767
UINT16_MAX = 65535
HIGHRES_IMU_FIELDS = 0x1BFF  # accel, gyro, mag, abs_pressure, pressure_alt, temperature: all fresh (no diff_pressure)
N_ACTUATORS = 32  # ACTUATOR_OUTPUT_STATUS.actuator
RANGEFINDER_PARAM = "SENS_EN_DISTSIM"

_nan = math.nan
# a perfect estimate in PX4's layout: variances (0) on the diagonal, NaN for the cross terms PX4 does not fill
POSE_COVARIANCE = [0.0 if i in (0, 6, 11, 15, 18, 20) else _nan for i in range(21)]
VELOCITY_COVARIANCE = [0.0 if i in (0, 6, 11) else _nan for i in range(21)]


def odometry(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """Pose in LOCAL_NED, velocity and rates in BODY_FRD, PX4's EKF2 as the estimator."""
    x = ap.x
    vb = sensors.ned_to_body(x[3], x[4], x[5], (x[6], x[7], x[8]))
    return enc.odometry_encode(time_usec(ap.t_s), m.MAV_FRAME_LOCAL_NED, m.MAV_FRAME_BODY_FRD, x[0], x[1], x[2],
                               quaternion(x[3], x[4], x[5]), vb[0], vb[1], vb[2], x[9], x[10], x[11],
                               POSE_COVARIANCE, VELOCITY_COVARIANCE, 0, m.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)


def highres_imu(enc: m.MAVLink, ap: Autopilot) -> Msg:
    s = sensors.read(ap)
    a, g, b = s.accel_m_s2, s.gyro_rad_s, s.mag_gauss
    return enc.highres_imu_encode(time_usec(ap.t_s), a[0], a[1], a[2], g[0], g[1], g[2], b[0], b[1], b[2],
                                  s.pressure_pa / 100, 0.0, s.baro_alt_m, s.temperature_c, HIGHRES_IMU_FIELDS)


def _milli(v: tuple[float, float, float], per_unit: float) -> tuple[int, int, int]:
    """A vector in thousandths of ``1 / per_unit``, saturated to int16 (the SCALED_IMU/RAW_IMU fields)."""
    k = 1000.0 * per_unit
    return (max(-INT16_MAX, min(INT16_MAX, round(v[0] * k))), max(-INT16_MAX, min(INT16_MAX, round(v[1] * k))),
            max(-INT16_MAX, min(INT16_MAX, round(v[2] * k))))


def _imu_counts(ap: Autopilot) -> tuple[int, ...]:
    """Accelerometer (mG), gyroscope (mrad/s), magnetometer (mgauss): the SCALED_IMU fields in order."""
    s = sensors.read(ap)
    return (*_milli(s.accel_m_s2, 1 / ONE_G_M_S2), *_milli(s.gyro_rad_s, 1.0), *_milli(s.mag_gauss, 1.0))


def _centi_degc(ap: Autopilot) -> int:
    return round(sensors.read(ap).temperature_c * 100)


def scaled_imu(enc: m.MAVLink, ap: Autopilot) -> Msg:
    return enc.scaled_imu_encode(time_boot_ms(ap.t_s), *_imu_counts(ap), _centi_degc(ap))


def raw_imu(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """An ideal sensor's raw counts: 1 LSB = 1 mG, 1 mrad/s, 1 mgauss, no offset (the SCALED_IMU values)."""
    return enc.raw_imu_encode(time_usec(ap.t_s), *_imu_counts(ap), 0, _centi_degc(ap))


def scaled_pressure(enc: m.MAVLink, ap: Autopilot) -> Msg:
    s = sensors.read(ap)
    return enc.scaled_pressure_encode(time_boot_ms(ap.t_s), s.pressure_pa / 100, 0.0, _centi_degc(ap), 0)


def altitude(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """Monotonic = barometric; AMSL; local = relative = above home; terrain and clearance = above the flat ground."""
    up = -float(ap.x[2])
    return enc.altitude_encode(time_usec(ap.t_s), sensors.read(ap).baro_alt_m, ap.home.alt_m + up, up, up, up, up)


def system_time(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """Unix time of the simulated clock: the wall time at sim t = 0 plus simulated time."""
    return enc.system_time_encode(int((ap.epoch_unix_s + ap.t_s) * 1e6), time_boot_ms(ap.t_s))


def rangefinder_enabled(ap: Autopilot) -> bool:
    """SENS_EN_DISTSIM = 1 (PX4's switch for its simulated distance sensor; default 0)."""
    return ap.values.get(RANGEFINDER_PARAM, 0.0) == 1.0


def distance_sensor(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """The downward laser: range in cm, UINT16_MAX (655.35 m, PX4's value) and invalid signal when out of range."""
    r = sensors.read(ap).range_m
    seen = math.isfinite(r)
    cm = min(UINT16_MAX, round(r * 100)) if seen else UINT16_MAX
    return enc.distance_sensor_encode(time_boot_ms(ap.t_s), round(sensors.RANGE_MIN_M * 100),
                                      round(sensors.RANGE_MAX_M * 100), cm, m.MAV_DISTANCE_SENSOR_LASER, 0,
                                      m.MAV_SENSOR_ROTATION_PITCH_270, 0, 0.0, 0.0, (0.0, 0.0, 0.0, 0.0),
                                      100 if seen else 1)


def wind_cov(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """No wind is simulated yet: zero wind, known exactly, at the vehicle's altitude AMSL."""
    return enc.wind_cov_encode(time_usec(ap.t_s), 0.0, 0.0, 0.0, 0.0, 0.0, ap.home.alt_m - float(ap.x[2]), 0.0, 0.0)


def actuator_output_status(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """The four rotor commands as |w| / w_max (0..1): PX4's ESC outputs are proportional to rotor speed."""
    w = ap.flight.w
    w_max = math.sqrt(ap.controller.mixer.w2_max)
    out = [min(1.0, abs(float(w[i])) / w_max) for i in range(4)] + [0.0] * (N_ACTUATORS - 4)
    return enc.actuator_output_status_encode(time_usec(ap.t_s), 4, out)


def _since_boot_us(t_s: float | None) -> int:
    return 0 if t_s is None else time_usec(t_s)


def flight_information(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """Arming and takeoff times since boot (misnamed ``_utc``: MAVLink, PX4 and MAVSDK agree), flight number."""
    return enc.flight_information_encode(time_boot_ms(ap.t_s), _since_boot_us(ap.armed_at_s),
                                         _since_boot_us(ap.takeoff_at_s), ap.flight_number, 0)


BUILDERS: dict[int, Callable[[m.MAVLink, Autopilot], Msg]] = {
    m.MAVLINK_MSG_ID_ODOMETRY: odometry,
    m.MAVLINK_MSG_ID_HIGHRES_IMU: highres_imu,
    m.MAVLINK_MSG_ID_SCALED_IMU: scaled_imu,
    m.MAVLINK_MSG_ID_RAW_IMU: raw_imu,
    m.MAVLINK_MSG_ID_SCALED_PRESSURE: scaled_pressure,
    m.MAVLINK_MSG_ID_ALTITUDE: altitude,
    m.MAVLINK_MSG_ID_SYSTEM_TIME: system_time,
    m.MAVLINK_MSG_ID_DISTANCE_SENSOR: distance_sensor,
    m.MAVLINK_MSG_ID_WIND_COV: wind_cov,
    m.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: actuator_output_status,
    m.MAVLINK_MSG_ID_FLIGHT_INFORMATION: flight_information,
}

# Hz on simulation time: what MAVSDK needs (a first value within 1 s), far below PX4's onboard rates to keep the
# vehicle fast; PX4's rates and ours: docs/telemetry.md. FLIGHT_INFORMATION is on request, as in PX4 (MAVSDK's Info
# asks for 1 Hz while subscribed).
DEFAULT_RATES_HZ: dict[int, float] = {
    m.MAVLINK_MSG_ID_ODOMETRY: 2.0,
    m.MAVLINK_MSG_ID_HIGHRES_IMU: 2.0,
    m.MAVLINK_MSG_ID_SCALED_IMU: 1.0,
    m.MAVLINK_MSG_ID_RAW_IMU: 1.0,
    m.MAVLINK_MSG_ID_SCALED_PRESSURE: 1.0,
    m.MAVLINK_MSG_ID_ALTITUDE: 2.0,
    m.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
    m.MAVLINK_MSG_ID_DISTANCE_SENSOR: 2.0,
    m.MAVLINK_MSG_ID_WIND_COV: 1.0,
    m.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: 1.0,
}

# streams that exist only while their sensor is switched on
GATES: dict[int, Callable[[Autopilot], bool]] = {m.MAVLINK_MSG_ID_DISTANCE_SENSOR: rangefinder_enabled}
