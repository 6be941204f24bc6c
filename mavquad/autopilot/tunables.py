"""The vehicle's tunable parameters: names (PX4's where PX4 has one), types, bounds and targets.

Each :class:`Tunable` says where its value lives: ``nav`` (navigation limits, live), ``airframe``
(model choice and physical properties, applied between flights only: disarmed), ``paper_pd`` or
``cascade`` (controller gains, live). Values are checked against the bounds before anything
changes, so a refused value leaves the old one in place.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["TUNABLES", "Tunable", "TunableError", "by_name"]


class TunableError(ValueError):
    """A refused value; ``code`` is one of 'unknown', 'type', 'range', 'busy'."""

    def __init__(self, code: str, message: str) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True, slots=True)
class Tunable:
    name: str  # at most 16 characters (MAVLink param_id)
    is_int: bool
    default: float  # NaN: taken from the loaded vehicle/controller files
    lo: float
    hi: float
    group: str  # nav | airframe | paper_pd | cascade
    field: str  # attribute in its group
    doc: str

    def check(self, value: float) -> float:
        """``value`` if it is acceptable, else :class:`TunableError`."""
        if not math.isfinite(value):
            raise TunableError("range", f"{self.name}: {value} is not a finite number")
        if self.is_int and value != int(value):
            raise TunableError("type", f"{self.name}: integer parameter, got {value}")
        if not self.lo <= value <= self.hi:
            raise TunableError("range", f"{self.name}: {value} outside [{self.lo}, {self.hi}]")
        return float(value)


_N = math.nan
TUNABLES: tuple[Tunable, ...] = (
    # navigation (PX4 names)
    Tunable("MIS_TAKEOFF_ALT", False, 2.5, 0.5, 100.0, "nav", "takeoff_alt_m", "takeoff altitude above home, m"),
    Tunable("RTL_RETURN_ALT", False, 10.0, 0.0, 200.0, "nav", "rtl_alt_m", "RTL climbs to at least this, m"),
    Tunable("MPC_XY_CRUISE", False, 5.0, 0.5, 20.0, "nav", "cruise_m_s", "mission/goto horizontal speed, m/s"),
    Tunable("MPC_Z_VEL_MAX_UP", False, 2.0, 0.5, 8.0, "nav", "up_m_s", "climb speed limit, m/s"),
    Tunable("MPC_Z_VEL_MAX_DN", False, 1.0, 0.5, 4.0, "nav", "down_m_s", "descent speed limit, m/s"),
    Tunable("MPC_LAND_SPEED", False, 0.7, 0.2, 1.5, "nav", "land_m_s", "final descent speed, m/s"),
    Tunable("MPC_ACC_HOR", False, 2.0, 0.5, 10.0, "nav", "accel_m_s2", "setpoint acceleration limit, m/s^2"),
    Tunable("MPC_YAWRAUTO_MAX", False, 45.0, 5.0, 360.0, "nav", "yaw_rate_deg_s", "heading rate limit, deg/s"),
    Tunable("NAV_ACC_RAD", False, 1.0, 0.05, 50.0, "nav", "acceptance_m", "default acceptance radius, m"),
    Tunable("MIS_YAW_ERR", False, 12.0, 1.0, 90.0, "nav", "yaw_err_deg", "heading error accepted at a waypoint, deg"),
    Tunable("COM_DISARM_LAND", False, 2.0, 0.0, 20.0, "nav", "disarm_land_s", "disarm this long after landing, s"),
    # flight tasks: limits shared by offboard, manual, orbit and follow-me (PX4 names and defaults)
    Tunable("MPC_THR_HOVER", False, 0.5, 0.1, 0.8, "nav", "thr_hover", "normalised thrust that hovers (m g), 0..1"),
    Tunable("MPC_TILTMAX_AIR", False, 45.0, 20.0, 89.0, "nav", "tilt_max_deg", "tilt limit in flight, deg"),
    Tunable("MPC_MAN_TILT_MAX", False, 35.0, 1.0, 90.0, "nav", "man_tilt_deg", "stick tilt at full deflection, deg"),
    Tunable("MPC_MAN_Y_MAX", False, 150.0, 0.0, 400.0, "nav", "man_yaw_deg_s", "stick yaw rate at full, deg/s"),
    Tunable("MPC_VEL_MANUAL", False, 10.0, 3.0, 20.0, "nav", "man_vel_m_s", "stick speed at full (POSCTL), m/s"),
    Tunable("MPC_XY_VEL_MAX", False, 12.0, 0.0, 20.0, "nav", "xy_vel_max_m_s", "horizontal speed limit, m/s"),
    Tunable("MPC_ACC_HOR_MAX", False, 5.0, 2.0, 15.0, "nav", "acc_hor_max_m_s2", "horizontal accel limit, m/s^2"),
    # airframe and model (between flights)
    Tunable("SIM_MODEL", True, _N, 1, 2, "airframe", "model", "1 = Model 1 (simple), 2 = Model 2 (full)"),
    Tunable("SIM_FLAPPING", True, _N, 0, 1, "airframe", "flapping", "Model 2 blade flapping on/off"),
    Tunable("SIM_GYRO", True, _N, 0, 1, "airframe", "gyroscopic", "Model 2 -w x Jw term on/off"),
    Tunable("SIM_HUB_VEL", True, _N, 0, 1, "airframe", "hub_velocity", "0 = toolbox hub velocity, 1 = body (R^T v)"),
    Tunable("SIM_MASS_KG", False, _N, 0.2, 50.0, "airframe", "mass_kg", "vehicle mass, kg"),
    Tunable("SIM_ARM_LEN_M", False, _N, 0.05, 3.0, "airframe", "arm_length_m", "CoG to rotor hub, m"),
    Tunable("SIM_ROTOR_H_M", False, _N, -0.5, 0.5, "airframe", "rotor_height_m", "hub z (FRD), m; <0 above CoG"),
    Tunable("SIM_IXX", False, _N, 1e-4, 10.0, "airframe", "ixx", "roll inertia, kg m^2"),
    Tunable("SIM_IYY", False, _N, 1e-4, 10.0, "airframe", "iyy", "pitch inertia, kg m^2"),
    Tunable("SIM_IZZ", False, _N, 1e-4, 10.0, "airframe", "izz", "yaw inertia, kg m^2"),
    # the paper's PD (eq. 8 + Fig. 4)
    Tunable("PD_KP_Z", False, _N, 0.0, 400.0, "paper_pd", "kp_z", "altitude P, 1/s^2"),
    Tunable("PD_KD_Z", False, _N, 0.0, 100.0, "paper_pd", "kd_z", "altitude D, 1/s"),
    Tunable("PD_KP_XY", False, _N, 0.0, 100.0, "paper_pd", "kp_xy", "horizontal P, 1/s^2"),
    Tunable("PD_KD_XY", False, _N, 0.0, 50.0, "paper_pd", "kd_xy", "horizontal D, 1/s"),
    Tunable("PD_KP_ATT", False, _N, 0.0, 5000.0, "paper_pd", "kp_att", "roll/pitch P, 1/s^2"),
    Tunable("PD_KD_ATT", False, _N, 0.0, 500.0, "paper_pd", "kd_att", "roll/pitch D, 1/s"),
    Tunable("PD_KP_YAW", False, _N, 0.0, 400.0, "paper_pd", "kp_yaw", "yaw P, 1/s^2"),
    Tunable("PD_KD_YAW", False, _N, 0.0, 100.0, "paper_pd", "kd_yaw", "yaw D, 1/s"),
    Tunable("PD_MAX_TILT", False, _N, 5.0, 60.0, "paper_pd", "max_tilt_deg", "tilt demand limit, deg"),
    # the toolbox cascade
    Tunable("CAS_T0", False, _N, 0.0, 500.0, "cascade", "thrust_ff_n", "thrust feed-forward, N"),
    Tunable("CAS_P_Z", False, _N, 0.0, 500.0, "cascade", "p_z", "altitude P, N/m"),
    Tunable("CAS_D_Z", False, _N, 0.0, 10.0, "cascade", "d_z", "altitude D time constant, s"),
    Tunable("CAS_P_XY", False, _N, 0.0, 5.0, "cascade", "p_xy", "horizontal P, rad/m"),
    Tunable("CAS_D_XY", False, _N, 0.0, 10.0, "cascade", "d_xy", "horizontal D time constant, s"),
    Tunable("CAS_P_ATT", False, _N, 0.0, 1000.0, "cascade", "p_att", "roll/pitch P, N m/rad"),
    Tunable("CAS_D_ATT", False, _N, 0.0, 10.0, "cascade", "d_att", "roll/pitch D time constant, s"),
    Tunable("CAS_P_YAW", False, _N, 0.0, 1000.0, "cascade", "p_yaw", "yaw P, N m/rad"),
    Tunable("CAS_D_YAW", False, _N, 0.0, 10.0, "cascade", "d_yaw", "yaw D time constant, s"),
    # sensors
    Tunable("SENS_EN_DISTSIM", True, 0, 0, 1, "nav", "rangefinder", "simulated downward rangefinder: 0 off, 1 on"),
    # logging
    Tunable("SDLOG_MODE", True, 0, -1, 0, "nav", "log_mode", "flight log: -1 off, 0 from arming to disarming"),
    # manual flight: POSCTL, ALTCTL, STABILIZED (autopilot.tasks.manual; PX4 names, defaults and bounds)
    Tunable("COM_RC_LOSS_T", False, 0.5, 0.0, 35.0, "nav", "rc_loss_s", "manual input lost after this, s"),
    Tunable("NAV_RCL_ACT", True, 2, 0, 6, "nav", "rc_loss_act", "on loss: 1 Hold 2 Return 3 Land 5 Term 6 Disarm"),
    Tunable("MPC_HOLD_DZ", False, 0.1, 0.0, 1.0, "nav", "hold_dz", "stick deadzone (position/altitude), 0..1"),
    Tunable("MPC_XY_MAN_EXPO", False, 0.6, 0.0, 1.0, "nav", "xy_expo", "horizontal stick expo, 0 linear..1 cubic"),
    Tunable("MPC_Z_MAN_EXPO", False, 0.6, 0.0, 1.0, "nav", "z_expo", "throttle stick expo, 0 linear..1 cubic"),
    Tunable("MPC_YAW_EXPO", False, 0.6, 0.0, 1.0, "nav", "yaw_expo", "yaw stick expo, 0 linear..1 cubic"),
    Tunable("MPC_MAN_Y_TAU", False, 0.08, 0.0, 5.0, "nav", "yaw_tau_s", "yaw-rate stick filter time constant, s"),
    Tunable("MPC_JERK_MAX", False, 8.0, 0.5, 500.0, "nav", "jerk_max", "stick acceleration jerk limit, m/s^3"),
    Tunable("MPC_ACC_UP_MAX", False, 4.0, 2.0, 15.0, "nav", "acc_up", "climb-rate stick acceleration, m/s^2"),
    Tunable("MPC_ACC_DOWN_MAX", False, 3.0, 2.0, 15.0, "nav", "acc_down", "sink-rate stick acceleration, m/s^2"),
    Tunable("MPC_MANTHR_MIN", False, 0.08, 0.0, 1.0, "nav", "man_thr_min", "Stabilized thrust at throttle 0, norm"),
    Tunable("MPC_THR_MAX", False, 1.0, 0.0, 1.0, "nav", "thr_max", "Stabilized thrust at full throttle, norm"),
    Tunable("MPC_THR_CURVE", True, 0, 0, 2, "nav", "thr_curve", "throttle curve: 0/2 centre = hover, 1 linear"),
    # offboard (autopilot.tasks.offboard; PX4 names, defaults and bounds)
    Tunable("COM_OF_LOSS_T", False, 1.0, 0.0, 60.0, "nav", "of_loss_s", "offboard setpoints lost after this, s"),
    Tunable("COM_OBL_RC_ACT", True, 0, 0, 7, "nav", "obl_act", "offboard loss: 0 Pos..5 Hold, 6 Term, 7 Disarm"),
    Tunable("MC_ROLLRATE_MAX", False, 220.0, 0.0, 1800.0, "nav", "roll_rate_max", "roll rate limit, deg/s"),
    Tunable("MC_PITCHRATE_MAX", False, 220.0, 0.0, 1800.0, "nav", "pitch_rate_max", "pitch rate limit, deg/s"),
    Tunable("MC_YAWRATE_MAX", False, 200.0, 0.0, 1800.0, "nav", "yaw_rate_max", "yaw rate limit, deg/s"),
    # orbit and follow-me (autopilot.tasks.orbit, autopilot.tasks.follow_me; PX4 names, defaults and bounds)
    Tunable("MC_ORBIT_RAD_MAX", False, 1000.0, 1.0, 10000.0, "nav", "orbit_rad_max_m", "largest orbit radius, m"),
    Tunable("MC_ORBIT_YAW_MOD", True, 0, 0, 4, "nav", "orbit_yaw_mode", "orbit yaw default: ORBIT_YAW_BEHAVIOUR 0..4"),
    Tunable("FLW_TGT_HT", False, 8.0, 8.0, 100.0, "nav", "follow_height_m", "follow-me height above home, m"),
    Tunable("FLW_TGT_DST", False, 8.0, 1.0, 100.0, "nav", "follow_dist_m", "follow-me horizontal distance, m"),
    Tunable("FLW_TGT_FA", False, 180.0, -180.0, 180.0, "nav", "follow_angle_deg", "follow angle from course, deg"),
    Tunable("FLW_TGT_RS", False, 0.1, 0.0, 1.0, "nav", "follow_rs", "target filter: 0 responsive..1 smooth"),
    Tunable("FLW_TGT_ALT_M", True, 0, 0, 2, "nav", "follow_alt_mode", "0 above home, 1 terrain, 2 target"),
    Tunable("FLW_TGT_MAX_VEL", False, 5.0, 0.0, 20.0, "nav", "follow_max_vel", "swing speed round target, m/s"),
    # battery (autopilot.battery; PX4 names and units). battery_pack: a new full pack, between flights only;
    # battery_est: the charge-state thresholds and the average current, live
    Tunable("BAT1_CAPACITY", False, 5000.0, 50.0, 100000.0, "battery_pack", "capacity_mah", "pack capacity, mAh"),
    Tunable("BAT1_N_CELLS", True, 4, 1, 16, "battery_pack", "cells", "cells in series"),
    Tunable("BAT1_V_CHARGED", False, 4.2, 3.65, 4.5, "battery_pack", "v_charged", "resting cell voltage full, V"),
    Tunable("BAT1_V_EMPTY", False, 3.5, 2.5, 3.6, "battery_pack", "v_empty", "resting cell voltage empty, V"),
    Tunable("BAT1_R_INTERNAL", False, 0.005, 0.0, 0.2, "battery_pack", "r_internal_ohm", "per-cell resistance, Ohm"),
    Tunable("BAT_LOW_THR", False, 0.15, 0.12, 0.5, "battery_est", "low_thr", "charge state LOW below this, 0..1"),
    Tunable("BAT_CRIT_THR", False, 0.07, 0.05, 0.25, "battery_est", "crit_thr", "CRITICAL below this, 0..1"),
    Tunable("BAT_EMERGEN_THR", False, 0.05, 0.03, 0.1, "battery_est", "emergen_thr", "EMERGENCY below this, 0..1"),
    Tunable("BAT_AVRG_CURRENT", False, 15.0, 0.0, 500.0, "battery_est", "avrg_current_a", "average current start, A"),
    # geofence and return (autopilot.geofence; PX4 names, defaults and bounds)
    Tunable("GF_ACTION", True, 2, 0, 5, "nav", "gf_action", "breach: 0 none 1 warn 2 Hold 3 Return 4 term 5 Land"),
    Tunable("GF_MAX_HOR_DIST", False, 0.0, 0.0, 10000.0, "nav", "gf_max_hor_m", "max distance from home, m; 0 off"),
    Tunable("GF_MAX_VER_DIST", False, 0.0, 0.0, 10000.0, "nav", "gf_max_ver_m", "max height above home, m; 0 off"),
    Tunable("RTL_TYPE", True, 0, 0, 3, "nav", "rtl_type", "0 closest of home/rally, 1 rally, 2/3 see docs"),
    # failsafes and failure injection (autopilot.failsafe, autopilot.failures; PX4 names, defaults and bounds)
    Tunable("NAV_DLL_ACT", True, 0, 0, 6, "nav", "dll_act", "link loss: 0 off 1 Hold 2 Return 3 Land 5 term 6 disarm"),
    Tunable("COM_DL_LOSS_T", False, 10.0, 5.0, 300.0, "nav", "dl_loss_s", "no GCS heartbeat this long = link lost, s"),
    Tunable("COM_LOW_BAT_ACT", True, 0, 0, 3, "nav", "low_bat_act", "0 warn, 1 Return, 2 Land, 3 Return then Land"),
    Tunable("SYS_FAILURE_EN", True, 0, 0, 1, "nav", "failure_en", "failure injection: 0 off, 1 on"),
    # failsafe delay and link-loss exceptions (autopilot.failsafe; PX4 names, defaults and bounds; the
    # exception bits: 0 Mission, 1 Hold and the other auto modes, 2 Offboard, 3/4 modes this vehicle lacks)
    Tunable("COM_FAIL_ACT_T", False, 5.0, 0.0, 25.0, "nav", "fail_act_s", "Hold this long before an action, s"),
    Tunable("COM_RCL_EXCEPT", True, 0, 0, 31, "nav", "rcl_except", "modes ignoring manual-control loss, bits"),
    Tunable("COM_DLL_EXCEPT", True, 0, 0, 31, "nav", "dll_except", "modes ignoring data-link loss, bits"),
    # sensor noise (issue 11): mavquad.sensor_noise.NoiseParams (fields = these names' metadata; defaults equal);
    # ArduPilot SITL names and units, PX4 SITL's values (docs/realism.md, "Sensors")
    Tunable("SIM_ACC1_RND", False, 0.063, 0.0, 10.0, "noise", "acc_rnd", "accel white noise per sample, m/s^2"),
    Tunable("SIM_GYR1_RND", False, 0.31, 0.0, 50.0, "noise", "gyr_rnd", "gyro white noise per sample, deg/s"),
    Tunable("SIM_ACC1_BIAS_X", False, 0.0, -5.0, 5.0, "noise", "acc_bias_x", "accel initial bias x, m/s^2"),
    Tunable("SIM_ACC1_BIAS_Y", False, 0.0, -5.0, 5.0, "noise", "acc_bias_y", "accel initial bias y, m/s^2"),
    Tunable("SIM_ACC1_BIAS_Z", False, 0.0, -5.0, 5.0, "noise", "acc_bias_z", "accel initial bias z, m/s^2"),
    Tunable("SIM_GYR1_BIAS_X", False, 0.0, -0.5, 0.5, "noise", "gyr_bias_x", "gyro initial bias x, rad/s"),
    Tunable("SIM_GYR1_BIAS_Y", False, 0.0, -0.5, 0.5, "noise", "gyr_bias_y", "gyro initial bias y, rad/s"),
    Tunable("SIM_GYR1_BIAS_Z", False, 0.0, -0.5, 0.5, "noise", "gyr_bias_z", "gyro initial bias z, rad/s"),
    Tunable("SIM_ACC1_RWALK", False, 0.006, 0.0, 1.0, "noise", "acc_rwalk", "accel bias random walk, m/s^3/rtHz"),
    Tunable("SIM_GYR1_RWALK", False, 3.8785e-5, 0.0, 0.1, "noise", "gyr_rwalk", "gyro bias random walk, rad/s^2/rtHz"),
    Tunable("SIM_BARO_RND", False, 0.087, 0.0, 10.0, "noise", "baro_rnd", "baro white altitude noise, m"),
    Tunable("SIM_BARO_DRIFT", False, 0.0, -1.0, 1.0, "noise", "baro_drift", "baro altitude drift rate, m/s"),
    Tunable("SIM_MAG_RND", False, 20.0, 0.0, 500.0, "noise", "mag_rnd", "mag white noise per axis, mGauss"),
    Tunable("SIM_GPS1_HZ", True, 5, 1, 20, "noise", "gps_hz", "GPS fix rate, Hz"),
    Tunable("SIM_GPS1_LAG_MS", True, 100, 0, 1000, "noise", "gps_lag_ms", "GPS fix delivered this late, ms"),
    Tunable("SIM_GPS1_NUMSATS", True, 10, 0, 50, "noise", "gps_numsats", "GPS satellites used; < 4: no fix"),
    Tunable("SIM_GPS1_HNSE", False, 0.2, 0.0, 50.0, "noise", "gps_hnse", "GPS white horizontal noise per axis, m"),
    Tunable("SIM_GPS1_NOISE", False, 0.5, 0.0, 50.0, "noise", "gps_noise", "GPS white vertical noise, m"),
    Tunable("SIM_GPS1_VNSE", False, 0.1, 0.0, 10.0, "noise", "gps_vnse", "GPS white velocity noise per axis, m/s"),
    Tunable("SIM_GPS1_GM_SD", False, 0.025, 0.0, 50.0, "noise", "gps_gm_sd", "GPS correlated horizontal error std, m"),
    Tunable("SIM_GPS1_GM_TAU", False, 0.46, 0.01, 3600.0, "noise", "gps_gm_tau", "its correlation time, s"),
    # wind (issue 11): mavquad.wind.WindParams (ArduPilot SITL names; the gust's SIM_WIND_G_* are ours), live
    Tunable("SIM_WIND_SPD", False, 0.0, 0.0, 50.0, "wind", "wind_spd", "steady wind speed, m/s"),
    Tunable("SIM_WIND_DIR", False, 180.0, 0.0, 360.0, "wind", "wind_dir", "direction the wind comes FROM, deg"),
    Tunable("SIM_WIND_DIR_Z", False, 0.0, -90.0, 90.0, "wind", "wind_dir_z", "wind elevation, deg; +90 updraft"),
    Tunable("SIM_WIND_TURB", False, 0.0, 0.0, 20.0, "wind", "wind_turb", "Dryden sigma_u at 20 ft, m/s; 0 off"),
    Tunable("SIM_WIND_T", True, 1, 0, 2, "wind", "wind_t", "wind profile: 0 sqrt below T_ALT, 1 none, 2 linear"),
    Tunable("SIM_WIND_T_ALT", False, 60.0, 1.0, 1000.0, "wind", "wind_t_alt", "profile full-wind height, m"),
    Tunable("SIM_WIND_T_COEF", False, 0.01, -1.0, 1.0, "wind", "wind_t_coef", "linear profile slope, (m/s)/m"),
    Tunable("SIM_WIND_G_SPD", False, 0.0, 0.0, 50.0, "wind", "wind_g_spd", "1-cosine gust peak, m/s; 0 off"),
    Tunable("SIM_WIND_G_DIR", False, 180.0, 0.0, 360.0, "wind", "wind_g_dir", "direction the gust comes FROM, deg"),
    Tunable("SIM_WIND_G_T0", False, 0.0, 0.0, 1.0e6, "wind", "wind_g_t0", "gust start, simulated time, s"),
    Tunable("SIM_WIND_G_DUR", False, 2.0, 0.1, 600.0, "wind", "wind_g_dur", "gust length, s"),
)

_BY_NAME = {t.name: t for t in TUNABLES}
assert all(len(t.name) <= 16 for t in TUNABLES)


def by_name(name: str) -> Tunable:
    """The tunable called ``name``, or :class:`TunableError` ('unknown')."""
    try:
        return _BY_NAME[name]
    except KeyError:
        raise TunableError("unknown", f"no parameter named {name!r}") from None
