"""Builders for the sensor, estimator and actuator messages, as PX4 fills them (docs/telemetry.md).

The readings are the noisy sensors of ``ap.estimation`` (the last IMU, barometer and magnetometer
samples the estimator was fed) when the vehicle flies on its estimate, else the truth sensors of
:func:`mavquad.sensors.read`, once per tick however many of these messages go out in it. Odometry
and ESTIMATOR_STATUS carry the estimate, its covariances and health (with exact sensors: a perfect
estimate, variances and ratios 0). ``telemetry`` merges :data:`BUILDERS` and
:data:`DEFAULT_RATES_HZ` into its own tables and gates the streams in :data:`GATES` (a sensor that
is switched off sends nothing).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, TypeAlias

from mavquad import sensors
from mavquad.autopilot.vehicle import Autopilot
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.units import quaternion, time_boot_ms, time_usec

if TYPE_CHECKING:  # the estimator's compiled kernels load only when a vehicle has one
    from mavquad.autopilot.estimation import Estimation
    from mavquad.estimator import EstimatorHealth

__all__ = ["BUILDERS", "DEFAULT_RATES_HZ", "GATES", "estimator_flags", "rangefinder_enabled"]

Msg: TypeAlias = m.MAVLink_message
Vec3: TypeAlias = tuple[float, float, float]

ONE_G_M_S2 = 9.80665  # PX4's CONSTANTS_ONE_G: SCALED_IMU/RAW_IMU accelerations are in units of it / 1000
INT16_MAX = 32767
UINT16_MAX = 65535
HIGHRES_IMU_FIELDS = 0x1BFF  # accel, gyro, mag, abs_pressure, pressure_alt, temperature: all fresh (no diff_pressure)
N_ACTUATORS = 32  # ACTUATOR_OUTPUT_STATUS.actuator
RANGEFINDER_PARAM = "SENS_EN_DISTSIM"

_nan = math.nan
# PX4's layout: the upper triangle of 6x6 row-major; variances on the diagonal, NaN for the cross terms PX4 leaves
POSE_DIAGONAL = (0, 6, 11, 15, 18, 20)  # x, y, z, roll, pitch, yaw
VELOCITY_DIAGONAL = (0, 6, 11)  # vx, vy, vz
POSE_COVARIANCE = [0.0 if i in POSE_DIAGONAL else _nan for i in range(21)]  # a perfect estimate
VELOCITY_COVARIANCE = [0.0 if i in VELOCITY_DIAGONAL else _nan for i in range(21)]

# ESTIMATOR_STATUS flags (ESTIMATOR_STATUS_FLAGS) of a healthy estimate, and those GPS aiding provides
_ATTITUDE_FLAGS = m.ESTIMATOR_ATTITUDE | m.ESTIMATOR_VELOCITY_VERT | m.ESTIMATOR_POS_VERT_ABS
_GPS_FLAGS = (m.ESTIMATOR_VELOCITY_HORIZ | m.ESTIMATOR_POS_HORIZ_REL | m.ESTIMATOR_POS_HORIZ_ABS
              | m.ESTIMATOR_PRED_POS_HORIZ_REL | m.ESTIMATOR_PRED_POS_HORIZ_ABS)
ALL_GOOD_FLAGS = _ATTITUDE_FLAGS | _GPS_FLAGS
ODOMETRY_QUALITY = {"healthy": 100, "no_gps": 50, "diverged": -1}  # MAVLink: 100 best, 1 worst, -1 failed


def _diagonal(entries: tuple[int, ...], variances: Vec3 | tuple[float, ...]) -> list[float]:
    """A 21-element covariance with ``variances`` at ``entries`` and NaN elsewhere (PX4's unfilled terms)."""
    out = [_nan] * 21
    for i, v in zip(entries, variances, strict=True):
        out[i] = float(v)
    return out


def _body_variances(euler: Vec3, var_ned: Vec3) -> Vec3:
    """The diagonal of R^T diag(var_ned) R: NED velocity variances in body FRD axes (cross terms dropped)."""
    cols = [sensors.ned_to_body(*euler, e) for e in ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0))]
    return (sum(c[0] ** 2 * v for c, v in zip(cols, var_ned, strict=True)),
            sum(c[1] ** 2 * v for c, v in zip(cols, var_ned, strict=True)),
            sum(c[2] ** 2 * v for c, v in zip(cols, var_ned, strict=True)))


def _health_key(h: EstimatorHealth) -> str:
    return "diverged" if h.diverged else "no_gps" if h.no_gps else "healthy"


def odometry(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """Pose in LOCAL_NED, velocity and rates in BODY_FRD, the autopilot as the estimator; covariances and
    quality from the filter (exact sensors: a perfect estimate, variances 0, quality 100)."""
    x = ap.nav_state
    euler = (x[3], x[4], x[5])
    vb = sensors.ned_to_body(*euler, (x[6], x[7], x[8]))
    est = ap.estimation
    if est is None:
        pose, velocity, quality = POSE_COVARIANCE, VELOCITY_COVARIANCE, ODOMETRY_QUALITY["healthy"]
    else:
        f = est.filter
        pv, vv = f.position_variance.tolist(), f.velocity_variance.tolist()
        pose = _diagonal(POSE_DIAGONAL, (*pv, *f.attitude_variance))
        velocity = _diagonal(VELOCITY_DIAGONAL, _body_variances(euler, (vv[0], vv[1], vv[2])))
        quality = ODOMETRY_QUALITY[_health_key(est.health)]
    return enc.odometry_encode(time_usec(ap.t_s), m.MAV_FRAME_LOCAL_NED, m.MAV_FRAME_BODY_FRD, x[0], x[1], x[2],
                               quaternion(*euler), vb[0], vb[1], vb[2], x[9], x[10], x[11],
                               pose, velocity, 0, m.MAV_ESTIMATOR_TYPE_AUTOPILOT, quality)


def estimator_flags(est: Estimation | None) -> int:
    """ESTIMATOR_STATUS_FLAGS of the estimate: all good with exact sensors; without GPS no horizontal
    position or velocity; diverged only ACCEL_ERROR; GPS_GLITCH while the last fix failed its gate."""
    if est is None:
        return ALL_GOOD_FLAGS
    h = est.health
    if h.diverged:
        return m.ESTIMATOR_ACCEL_ERROR
    flags = _ATTITUDE_FLAGS if h.no_gps else ALL_GOOD_FLAGS
    r = est.filter.ratios
    if est.gps is not None and (r.vel > 1.0 or r.pos_horiz > 1.0):
        flags |= m.ESTIMATOR_GPS_GLITCH
    return flags


def estimator_status(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """Flags, innovation test ratios (hagl, tas: 0, no such sensors) and 1-sigma accuracies (m) of the estimate."""
    est = ap.estimation
    if est is None:
        return enc.estimator_status_encode(time_usec(ap.t_s), ALL_GOOD_FLAGS, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    f = est.filter
    r, pv = f.ratios, f.position_variance.tolist()
    return enc.estimator_status_encode(time_usec(ap.t_s), estimator_flags(est), r.vel, r.pos_horiz, r.pos_vert,
                                       r.mag, 0.0, 0.0, math.sqrt(pv[0] + pv[1]), math.sqrt(pv[2]))


def _readings(ap: Autopilot) -> tuple[Vec3, Vec3, Vec3, float, float, float]:
    """accel (m/s^2), gyro (rad/s), mag (gauss), pressure (Pa), temperature (degC), pressure altitude (m):
    what the estimator was last fed, or the truth sensors with exact sensors (and before the first reading)."""
    est = ap.estimation
    if est is not None and est.imu is not None and est.mag is not None and est.baro is not None:
        b = est.baro
        return est.imu.accel_m_s2, est.imu.gyro_rad_s, est.mag.mag_gauss, b.pressure_pa, b.temperature_c, b.baro_alt_m
    s = sensors.read(ap)
    return s.accel_m_s2, s.gyro_rad_s, s.mag_gauss, s.pressure_pa, s.temperature_c, s.baro_alt_m


def highres_imu(enc: m.MAVLink, ap: Autopilot) -> Msg:
    a, g, b, pressure, temperature, alt = _readings(ap)
    return enc.highres_imu_encode(time_usec(ap.t_s), a[0], a[1], a[2], g[0], g[1], g[2], b[0], b[1], b[2],
                                  pressure / 100, 0.0, alt, temperature, HIGHRES_IMU_FIELDS)


def _milli(v: tuple[float, float, float], per_unit: float) -> tuple[int, int, int]:
    """A vector in thousandths of ``1 / per_unit``, saturated to int16 (the SCALED_IMU/RAW_IMU fields)."""
    k = 1000.0 * per_unit
    return (max(-INT16_MAX, min(INT16_MAX, round(v[0] * k))), max(-INT16_MAX, min(INT16_MAX, round(v[1] * k))),
            max(-INT16_MAX, min(INT16_MAX, round(v[2] * k))))


def _imu_counts(ap: Autopilot) -> tuple[int, ...]:
    """Accelerometer (mG), gyroscope (mrad/s), magnetometer (mgauss), temperature (cdegC): the SCALED_IMU fields."""
    a, g, b, _, temperature, _ = _readings(ap)
    return *_milli(a, 1 / ONE_G_M_S2), *_milli(g, 1.0), *_milli(b, 1.0), round(temperature * 100)


def scaled_imu(enc: m.MAVLink, ap: Autopilot) -> Msg:
    return enc.scaled_imu_encode(time_boot_ms(ap.t_s), *_imu_counts(ap))


def raw_imu(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """An ideal sensor's raw counts: 1 LSB = 1 mG, 1 mrad/s, 1 mgauss, no offset (the SCALED_IMU values)."""
    *counts, temperature = _imu_counts(ap)
    return enc.raw_imu_encode(time_usec(ap.t_s), *counts, 0, temperature)


def scaled_pressure(enc: m.MAVLink, ap: Autopilot) -> Msg:
    _, _, _, pressure, temperature, _ = _readings(ap)
    return enc.scaled_pressure_encode(time_boot_ms(ap.t_s), pressure / 100, 0.0, round(temperature * 100), 0)


def altitude(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """Monotonic = the barometer's pressure altitude; AMSL; local = relative = above home; terrain and clearance =
    above the flat ground (all but the first from the estimate)."""
    up = -ap.nav_state[2]
    return enc.altitude_encode(time_usec(ap.t_s), _readings(ap)[5], ap.home.alt_m + up, up, up, up, up)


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
    """The air's velocity (NED, m/s) at the vehicle and its altitude AMSL: the true wind, exactly, also with the
    estimator on (it does not estimate wind; docs/realism.md)."""
    w = ap.wind_ned
    return enc.wind_cov_encode(time_usec(ap.t_s), w[0], w[1], w[2], 0.0, 0.0, ap.home.alt_m - ap.nav_state[2], 0.0,
                               0.0)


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
    m.MAVLINK_MSG_ID_ESTIMATOR_STATUS: estimator_status,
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
    m.MAVLINK_MSG_ID_ESTIMATOR_STATUS: 1.0,  # PX4: 0.5 normal, 1 onboard
}

# streams that exist only while their sensor is switched on
GATES: dict[int, Callable[[Autopilot], bool]] = {m.MAVLINK_MSG_ID_DISTANCE_SENSOR: rangefinder_enabled}
