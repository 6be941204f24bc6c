"""The vehicle flying on its estimator (``Autopilot(estimation=True)``, ``mavquad sim --noise on``), on the wire.

In-process vehicles in lockstep (LockstepClock) with pymavlink clients: takeoff and goto flown on the
estimate (truth at the target, estimate near the truth), the noisy sensor messages against the truth
sensors and the configured noise, GPS_RAW_INT from the receiver, ESTIMATOR_STATUS and ODOMETRY from the
filter, the ULog with the truth beside the estimate, a GPS failure through the estimator's health and
back, reproducibility by seed; and ``mavquad sim --noise on --seed 3`` against MAVSDK.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import statistics

import pytest
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from pyulog import ULog

from mavquad import sensors
from mavquad.clock import LockstepClock
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.sensor_telemetry import ALL_GOOD_FLAGS
from mavquad.sensor_noise import GPS_DOP, NoiseParams

from .harness import InProcessVehicle, command, connect, gcs, vehicle_process, wait_for
from .mavsdk_client import session, until
from .test_sensor_telemetry import _advance, _drain

pytestmark = pytest.mark.timeout(60)

NOISE = NoiseParams()  # the defaults the vehicle runs with


def _vehicle(seed: int = 3, **kw: object) -> tuple[InProcessVehicle, LockstepClock]:
    clock = LockstepClock()
    return InProcessVehicle(clock=clock, ap_kw={"estimation": True, "seed": seed}, **kw), clock  # type: ignore[arg-type]


def _rate(conn, msg_id: int, hz: float) -> None:
    assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz) == m.MAV_RESULT_ACCEPTED


def _reposition(conn, v: InProcessVehicle, north: float, east: float, up: float) -> None:
    lat, lon = v.ap.home.to_global(north, east)
    conn.mav.command_int_send(1, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_DO_REPOSITION, 0, 0,
                              -1, 0, 0, math.nan, round(lat * 1e7), round(lon * 1e7), up)
    ack = wait_for(conn, "COMMAND_ACK", 3, lambda a: a.command == m.MAV_CMD_DO_REPOSITION)
    assert ack.result == m.MAV_RESULT_ACCEPTED


def _takeoff(conn, v: InProcessVehicle, clock: LockstepClock, alt_m: float = 10.0) -> None:
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert command(conn, m.MAV_CMD_NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan,
                   v.ap.home.alt_m + alt_m) == m.MAV_RESULT_ACCEPTED
    _collect(conn, v, clock, 12.0)


def _collect(conn, v: InProcessVehicle, clock: LockstepClock, seconds: float) -> list:
    """Every message of the next ``seconds`` of simulated time, advanced a second at a time (no full socket)."""
    out = _drain(conn, 0.05)  # what was already on its way is not of this interval
    out.clear()
    while seconds > 1e-9:
        step = min(1.0, seconds)
        _advance(v, clock, step)
        out.extend(_drain(conn, 0.1))
        seconds -= step
    return out


def _std_and_mean(samples: list[float]) -> tuple[float, float]:
    return statistics.pstdev(samples), statistics.fmean(samples)


def test_sensor_messages_carry_the_noisy_sensors_of_the_configured_size():
    """On the ground the truth sensors are constant: HIGHRES_IMU, SCALED_PRESSURE minus the truth is the noise."""
    v, clock = _vehicle()
    with v:
        conn = gcs(v.gcs_port)
        connect(conn)
        _rate(conn, m.MAVLINK_MSG_ID_HIGHRES_IMU, 25.0)  # the barometer and magnetometer's rate (AIDING_HZ)
        _advance(v, clock, 0.5)
        imu = [msg for msg in _collect(conn, v, clock, 8.4) if msg.get_type() == "HIGHRES_IMU"]
        truth = sensors.read(v.ap)
        conn.close()
    assert len(imu) >= 200
    gyro_sd, mag_sd = math.radians(NOISE.gyr_rnd), NOISE.mag_rnd / 1000
    for axis, (acc, gyr, mag) in enumerate((("xacc", "xgyro", "xmag"), ("yacc", "ygyro", "ymag"),
                                            ("zacc", "zgyro", "zmag"))):
        for name, true, sd in ((acc, truth.accel_m_s2[axis], NOISE.acc_rnd), (gyr, truth.gyro_rad_s[axis], gyro_sd),
                               (mag, truth.mag_gauss[axis], mag_sd)):
            std, mean = _std_and_mean([getattr(msg, name) - true for msg in imu])
            assert std == pytest.approx(sd, rel=0.3), name
            assert abs(mean) < 4 * sd, name  # no bias configured: only its small random walk
    std, mean = _std_and_mean([msg.pressure_alt - truth.baro_alt_m for msg in imu])
    assert std == pytest.approx(NOISE.baro_rnd, rel=0.3) and abs(mean) < 4 * NOISE.baro_rnd
    assert all(msg.abs_pressure == pytest.approx(sensors.isa_pressure_pa(msg.pressure_alt) / 100, rel=1e-6)
               for msg in imu)


def test_takeoff_and_goto_on_the_estimate_with_gps_estimator_status_odometry_and_the_ulog(tmp_path):
    v, clock = _vehicle(log_dir=tmp_path)
    with v:
        conn = gcs(v.gcs_port)
        connect(conn)
        _takeoff(conn, v, clock)
        _reposition(conn, v, 8.0, -6.0, 10.0)
        _collect(conn, v, clock, 15.0)
        truth, est = v.ap.truth, v.ap.x
        assert math.dist(truth[:3], (8.0, -6.0, -10.0)) < 1.0  # flown there on the estimate
        assert math.dist(truth[:3], est[:3]) < 0.5
        got = _collect(conn, v, clock, 2.0)
        gps = [msg for msg in got if msg.get_type() == "GPS_RAW_INT"]
        status = [msg for msg in got if msg.get_type() == "ESTIMATOR_STATUS"]
        odometry = [msg for msg in got if msg.get_type() == "ODOMETRY"]
        assert command(conn, m.MAV_CMD_NAV_LAND, *[math.nan] * 7) == m.MAV_RESULT_ACCEPTED
        _collect(conn, v, clock, 25.0)  # lands and disarms: the log closes
        assert not v.ap.armed
        _advance(v, clock, 0.1)
        conn.close()
    # GPS_RAW_INT: one new fix per message at the GPS rate (5 Hz), eph/epv from HDOP/VDOP, accuracies in mm
    stamps = [msg.time_usec for msg in gps]
    assert len(gps) >= 9 and len(set(stamps)) == len(stamps)
    assert all(b - a == pytest.approx(1e6 / NOISE.gps_hz, abs=1e3) for a, b in itertools.pairwise(stamps))
    h_acc = math.hypot(NOISE.gps_hnse, NOISE.gps_gm_sd)
    for msg in gps:
        assert (msg.fix_type, msg.satellites_visible) == (m.GPS_FIX_TYPE_3D_FIX, int(NOISE.gps_numsats))
        assert (msg.eph, msg.epv) == (round(GPS_DOP[0] * 100), round(GPS_DOP[1] * 100))
        assert msg.h_acc == round(h_acc * 1000) and msg.vel_acc == round(NOISE.gps_vnse * 1000)
        north, east = v.ap.home.to_local(msg.lat * 1e-7, msg.lon * 1e-7)
        assert math.dist((north, east), (8.0, -6.0)) < 1.5
    assert len({(msg.lat, msg.lon) for msg in gps}) > 1  # noisy fixes
    # ESTIMATOR_STATUS: all good, ratios inside their gates, accuracies the covariance's (non-zero)
    assert status and all(msg.flags == ALL_GOOD_FLAGS for msg in status)
    for msg in status:
        assert 0 < msg.vel_ratio < 1 and 0 < msg.pos_horiz_ratio < 1 and 0 < msg.pos_vert_ratio < 1
        assert 0 < msg.mag_ratio < 1 and msg.hagl_ratio == 0 and msg.tas_ratio == 0
        assert 0.01 < msg.pos_horiz_accuracy < 1.0 and 0.01 < msg.pos_vert_accuracy < 1.0
    # ODOMETRY: the filter's variances on PX4's diagonal, NaN off it, quality 100
    for msg in odometry:
        pose = [msg.pose_covariance[i] for i in (0, 6, 11, 15, 18, 20)]
        assert all(0 < p < 1 for p in pose) and all(0 < msg.velocity_covariance[i] < 1 for i in (0, 6, 11))
        assert math.isnan(msg.pose_covariance[1]) and msg.quality == 100
    # the ULog: the estimate and, beside it, the truth (PX4 SITL's groundtruth topics)
    (path,) = tmp_path.rglob("*.ulg")
    ulog = ULog(str(path))
    data = {d.name: d.data for d in ulog.data_list}
    est_pos, true_pos = data["vehicle_local_position"], data["vehicle_local_position_groundtruth"]
    assert {"vehicle_attitude_groundtruth", "vehicle_global_position_groundtruth",
            "vehicle_angular_velocity_groundtruth"} <= data.keys()
    assert list(est_pos["timestamp"]) == list(true_pos["timestamp"]) and len(est_pos["timestamp"]) > 300
    error = [math.dist((est_pos["x"][i], est_pos["y"][i], est_pos["z"][i]),
                       (true_pos["x"][i], true_pos["y"][i], true_pos["z"][i])) for i in range(len(est_pos["x"]))]
    assert 0 < statistics.fmean(error) < 0.5 and max(error) < 1.5  # different, and close
    assert all(true_pos["xy_valid"]) and all(est_pos["xy_valid"])


def test_gps_failure_goes_through_the_estimator_health_and_back():
    v, clock = _vehicle()
    with v:
        conn = gcs(v.gcs_port)
        connect(conn)
        v.ap.set_param("SYS_FAILURE_EN", 1)
        _takeoff(conn, v, clock)
        texts: list[str] = []

        def seen(kind: str, seconds: float) -> list:
            got = _collect(conn, v, clock, seconds)
            texts.extend(msg.text for msg in got if msg.get_type() == "STATUSTEXT")
            return [msg for msg in got if msg.get_type() == kind]

        gps = m.FAILURE_UNIT_SENSOR_GPS
        assert command(conn, m.MAV_CMD_INJECT_FAILURE, gps, m.FAILURE_TYPE_OFF, 0) == m.MAV_RESULT_ACCEPTED
        # within EKF2_NOAID_TOUT (5 s): dead reckoning, the estimate still has a position
        assert all(msg.flags & m.ESTIMATOR_POS_HORIZ_ABS for msg in seen("ESTIMATOR_STATUS", 3.0))
        assert not any("Estimator no GPS" in t for t in texts)
        status = seen("ESTIMATOR_STATUS", 3.0)
        assert not status[-1].flags & m.ESTIMATOR_POS_HORIZ_ABS and status[-1].flags & m.ESTIMATOR_ATTITUDE
        assert any("Estimator no GPS" in t for t in texts), texts
        health = seen("SYS_STATUS", 0.5)[-1]
        assert not health.onboard_control_sensors_health & m.MAV_SYS_STATUS_SENSOR_GPS
        assert health.onboard_control_sensors_present & m.MAV_SYS_STATUS_AHRS
        assert health.onboard_control_sensors_health & m.MAV_SYS_STATUS_AHRS  # attitude still good
        assert v.ap.mode.name == "LAND"  # the failsafe's Descend (position_invalid)
        assert command(conn, m.MAV_CMD_INJECT_FAILURE, gps, m.FAILURE_TYPE_OK, 0) == m.MAV_RESULT_ACCEPTED
        status = seen("ESTIMATOR_STATUS", 2.0)
        assert status[-1].flags == ALL_GOOD_FLAGS
        assert any("Estimator healthy again" in t for t in texts), texts
        assert seen("SYS_STATUS", 0.5)[-1].onboard_control_sensors_health & m.MAV_SYS_STATUS_SENSOR_GPS
        assert v.ap.estimation is not None and v.ap.estimation.health.healthy
        conn.close()


def _local_positions(seed: int) -> list[tuple[float, ...]]:
    v, clock = _vehicle(seed)
    with v:
        conn = gcs(v.gcs_port)
        connect(conn)
        got = [(msg.time_boot_ms, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz) for msg in _collect(conn, v, clock, 3.0)
               if msg.get_type() == "LOCAL_POSITION_NED" and 500 <= msg.time_boot_ms <= 2500]
        conn.close()
    assert len(got) >= 20
    return got


def test_one_seed_gives_one_local_position_stream_and_another_seed_another():
    first, again, other = _local_positions(5), _local_positions(5), _local_positions(6)
    assert first == again
    assert [p[0] for p in other] == [p[0] for p in first] and other != first


def test_mavsdk_sees_noisy_imu_and_a_healthy_vehicle_with_noise_on():
    async def body(drone) -> None:
        tel = TelemetryAsync(drone)
        assert await until(tel.subscribe_health_all_ok(), bool, 15)
        health = await until(tel.subscribe_health(), lambda h: True, 5)
        assert health.is_global_position_ok and health.is_local_position_ok and health.is_home_position_ok
        downs = []
        async for imu in tel.subscribe_imu():
            downs.append(imu.acceleration_frd.down_m_s2)
            if len(downs) == 4:
                break
        assert len(set(downs)) == 4  # on the ground the truth is one value; the sensor is noisy
        assert all(abs(d + 9.80665) < 5 * NOISE.acc_rnd for d in downs)

    with vehicle_process("--noise", "on", "--seed", "3") as (_, _, port):
        asyncio.run(asyncio.wait_for(session(port, body), 40))
