"""Sensor and estimator telemetry: the truth-sensor physics, the new streams over real sockets, and MAVSDK.

Physics tests fly the Autopilot API directly (no sockets); stream tests run the in-process vehicle on
a LockstepClock so that rates and first arrivals are counted on simulated time; the MAVSDK test
runs ``mavquad sim`` as a process.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import struct
import time

import numpy as np
import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from mavquad import sensors
from mavquad.autopilot.vehicle import NAV_RATE_HZ, Autopilot
from mavquad.clock import LockstepClock
from mavquad.mavlink.link import mavlink2 as m
from mavquad.params import load_controller, load_vehicle
from mavquad.state import hover_state

from .harness import InProcessVehicle, command, connect, gcs, vehicle_process, wait_for
from .mavsdk_client import session as _session

pytestmark = pytest.mark.timeout(120)

HOME_ALT_M = 488.0
SENSOR_MESSAGES = {"ODOMETRY", "HIGHRES_IMU", "SCALED_IMU", "RAW_IMU", "SCALED_PRESSURE", "ALTITUDE", "SYSTEM_TIME",
                   "WIND_COV", "ACTUATOR_OUTPUT_STATUS"}


def _autopilot() -> Autopilot:
    return Autopilot(load_vehicle("rtb_quadrotor"), dataclasses.replace(load_controller("paper_pd"), rate_hz=250.0))


def _rotation(x: np.ndarray) -> np.ndarray:
    """R body FRD -> NED for the ZYX Euler angles of state ``x``."""
    cf, sf, ct, st, cp, sp = (math.cos(x[3]), math.sin(x[3]), math.cos(x[4]), math.sin(x[4]), math.cos(x[5]),
                              math.sin(x[5]))
    return np.array([[ct * cp, sf * st * cp - cf * sp, cf * st * cp + sf * sp],
                     [ct * sp, sf * st * sp + cf * cp, cf * st * sp - sf * cp],
                     [-st, sf * ct, cf * ct]])


# --------------------------------------------------------------------------------------------- physics
def test_isa_atmosphere():
    assert sensors.isa_pressure_pa(0.0) == pytest.approx(101_325.0, abs=1e-6)
    assert sensors.isa_pressure_pa(1000.0) == pytest.approx(89_874.6, abs=0.1)
    assert sensors.isa_temperature_k(0.0) == 288.15 and sensors.isa_temperature_k(1000.0) == pytest.approx(281.65)
    for alt in (-100.0, 0.0, 488.0, 5000.0):
        assert sensors.pressure_altitude_m(sensors.isa_pressure_pa(alt)) == pytest.approx(alt, abs=1e-6)


def test_rangefinder_reads_tilt_corrected_height_and_nothing_beyond_range():
    ap = _autopilot()
    for roll, pitch, yaw, height in ((0.0, 0.0, 0.0, 5.0), (0.3, -0.2, 1.0, 5.0), (-0.5, 0.4, -2.0, 37.0)):
        x = hover_state((3.0, -2.0, -height), yaw)
        x[3], x[4] = roll, pitch
        ap.flight.x, ap.flight.on_ground = x, False
        assert sensors.read(ap).range_m == pytest.approx(height / (math.cos(roll) * math.cos(pitch)), rel=1e-12)
    assert sensors.range_m(99.0, 0.98) == math.inf  # 101 m slant range: beyond RANGE_MAX_M
    assert sensors.range_m(5.0, -0.1) == math.inf  # beam pointing up: no ground in view
    assert sensors.range_m(0.0, 1.0) == 0.0  # on the ground (the sensor sits at the CoG)


def test_sample_is_computed_once_per_tick_and_after_a_reset():
    ap = _autopilot()
    first = sensors.read(ap)
    assert sensors.read(ap) is first  # several messages in one tick share one sample
    ap.tick()
    second = sensors.read(ap)
    assert second is not first and second.t_s == ap.t_s
    ap.reboot()  # same simulated time, new state: a new sample
    assert sensors.read(ap) is not second
    with pytest.raises(dataclasses.FrozenInstanceError):
        first.t_s = 0.0  # type: ignore[misc]


def test_imu_is_the_specific_force_and_body_rates_through_takeoff_and_goto():
    """accel = R^T (a - g), a from the finite difference of the velocity; gyro = body rates; hover = (0, 0, -g).

    The controller runs at the navigation rate here, so that one tick holds one rotor command."""
    ap = Autopilot(load_vehicle("rtb_quadrotor"), dataclasses.replace(load_controller("paper_pd"), rate_hz=NAV_RATE_HZ))
    assert ap.nav_ticks == 1
    g = ap.model.vehicle.gravity_m_s2
    dt = ap.tick_s
    ap.arm()
    assert ap.takeoff(4.0).ok
    checked, max_accel = 0, 0.0
    phase_end = {"takeoff": 8.0, "goto": 20.0}
    for phase, end_s in phase_end.items():
        if phase == "goto":
            assert ap.goto(8.0, -4.0, -6.0, math.radians(60)).ok
        while ap.t_s < end_s:
            x0, was_on_ground = ap.x.copy(), ap.flight.on_ground
            ap.tick()
            x1, w = ap.x, ap.flight.w
            s = sensors.read(ap)
            assert s.gyro_rad_s == tuple(x1[9:12])
            if was_on_ground or ap.flight.on_ground:
                continue
            a_fd = (x1[6:9] - x0[6:9]) / dt  # mean acceleration over the tick (rotor speeds held)
            a_end = ap.model.derivative(x1, w)[6:9]
            a_start = ap.model.derivative(x0, w)[6:9]
            tol = float(np.linalg.norm(a_end - a_start)) + 1e-3  # the mean lies between the tick's end values
            expected = _rotation(x1).T @ (a_fd - np.array([0.0, 0.0, g]))
            assert np.linalg.norm(np.array(s.accel_m_s2) - expected) <= tol, (ap.t_s, s.accel_m_s2, expected)
            checked += 1
            max_accel = max(max_accel, float(np.linalg.norm(a_fd)))
    assert checked > 2000 and max_accel > 1.0  # the manoeuvre accelerated the vehicle for real
    for _ in range(2500):  # 10 s more at the goto target: hovering
        ap.tick()
    s = sensors.read(ap)
    assert s.accel_m_s2 == pytest.approx((0.0, 0.0, -g), abs=0.02)
    assert s.gyro_rad_s == pytest.approx((0.0, 0.0, 0.0), abs=1e-3)
    assert s.pressure_pa == pytest.approx(sensors.isa_pressure_pa(HOME_ALT_M + 6.0), abs=0.5)
    assert s.range_m == pytest.approx(6.0, abs=0.02)
    mag_ned = _rotation(ap.x) @ np.array(s.mag_gauss)
    assert mag_ned == pytest.approx(sensors.MAG_NED_GAUSS, abs=1e-9)


def test_on_the_ground_the_accelerometer_reads_minus_g():
    ap = _autopilot()
    ap.arm()  # idling rotors, held by the ground
    for _ in range(50):
        ap.tick()
    assert ap.flight.on_ground
    assert sensors.read(ap).accel_m_s2 == (0.0, 0.0, -ap.model.vehicle.gravity_m_s2)


# --------------------------------------------------------------------------------------------- streams
@pytest.fixture
def lockstep():
    clock = LockstepClock()
    with InProcessVehicle(clock=clock) as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        yield v, conn, clock
        conn.close()


def _advance(v: InProcessVehicle, clock: LockstepClock, seconds: float) -> None:
    target = v.ap.t_s + seconds
    clock.advance(seconds)
    end = time.monotonic() + 10
    while v.ap.t_s < target - 1e-9 and time.monotonic() < end:
        time.sleep(0.005)
    assert v.ap.t_s == pytest.approx(target, abs=0.005)


def _drain(conn, settle_s: float = 0.3) -> list:
    """Every message that arrives until the link has been quiet for ``settle_s``."""
    out = []
    while (msg := conn.recv_match(blocking=True, timeout=settle_s)) is not None:
        out.append(msg)
    return out


def _stamp_s(msg) -> float:
    return msg.time_boot_ms / 1000 if hasattr(msg, "time_boot_ms") else msg.time_usec / 1e6


def test_every_new_stream_arrives_within_a_second_with_plausible_values(lockstep):
    v, conn, clock = lockstep
    t0 = v.ap.t_s
    _drain(conn)
    _advance(v, clock, 1.0)
    first: dict[str, object] = {}
    for msg in _drain(conn):
        first.setdefault(msg.get_type(), msg)
    assert set(first) >= SENSOR_MESSAGES, SENSOR_MESSAGES - set(first)
    assert "DISTANCE_SENSOR" not in first  # the rangefinder is off by default (SENS_EN_DISTSIM 0)
    assert all(_stamp_s(first[k]) <= t0 + 1.0 + 1e-9 for k in SENSOR_MESSAGES)
    g = v.ap.model.vehicle.gravity_m_s2
    odo = first["ODOMETRY"]
    assert (odo.frame_id, odo.child_frame_id) == (m.MAV_FRAME_LOCAL_NED, m.MAV_FRAME_BODY_FRD)
    assert (odo.x, odo.y, odo.z, list(odo.q)) == (0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0])
    assert odo.pose_covariance[0] == 0.0 and math.isnan(odo.pose_covariance[1])
    assert (odo.estimator_type, odo.quality) == (m.MAV_ESTIMATOR_TYPE_AUTOPILOT, 100)
    imu = first["HIGHRES_IMU"]
    assert (imu.xacc, imu.yacc) == (0.0, 0.0) and imu.zacc == pytest.approx(-g)
    assert math.hypot(imu.xmag, imu.ymag, imu.zmag) == pytest.approx(sensors.MAG_STRENGTH_GAUSS, rel=1e-6)
    assert imu.abs_pressure == pytest.approx(sensors.isa_pressure_pa(HOME_ALT_M) / 100, rel=1e-6)  # hPa
    assert imu.pressure_alt == pytest.approx(HOME_ALT_M, abs=0.01) and imu.temperature == pytest.approx(11.83, abs=0.01)
    scaled, raw = first["SCALED_IMU"], first["RAW_IMU"]
    assert scaled.zacc == round(-1000 * g / 9.80665) and scaled.xgyro == 0 and scaled.zmag > 400  # mG, mrad/s, mgauss
    fields = ("xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag", "temperature")
    assert [getattr(raw, f) for f in fields] == [getattr(scaled, f) for f in fields]  # ideal sensor: counts = scaled
    press = first["SCALED_PRESSURE"]
    assert press.press_abs == pytest.approx(955.98, abs=0.01) and press.temperature == 1183  # hPa, cdegC
    alt = first["ALTITUDE"]
    assert alt.altitude_amsl == HOME_ALT_M and alt.altitude_monotonic == pytest.approx(HOME_ALT_M, abs=0.01)
    assert alt.altitude_local == alt.altitude_relative == alt.bottom_clearance == 0.0
    st = first["SYSTEM_TIME"]
    assert st.time_unix_usec == pytest.approx((v.ap.epoch_unix_s + st.time_boot_ms / 1000) * 1e6, abs=1500)
    assert abs(st.time_unix_usec / 1e6 - time.time()) < 10
    wind = first["WIND_COV"]
    assert (wind.wind_x, wind.wind_y, wind.wind_z, wind.var_horiz) == (0.0, 0.0, 0.0, 0.0)
    assert wind.wind_alt == pytest.approx(HOME_ALT_M)
    act = first["ACTUATOR_OUTPUT_STATUS"]
    assert act.active == 4 and list(act.actuator) == [0.0] * 32  # disarmed: rotors stopped
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    _drain(conn)
    _advance(v, clock, 1.0)
    act = [msg for msg in _drain(conn) if msg.get_type() == "ACTUATOR_OUTPUT_STATUS"][-1]
    w_max = math.sqrt(v.ap.controller.mixer.w2_max)
    idle = 0.3 * v.ap.model.vehicle.hover_rotor_speed_rad_s() / w_max  # armed on the ground: 30 % of hover speed
    assert act.actuator[:4] == pytest.approx([idle] * 4, rel=1e-6) and act.actuator[4] == 0.0


def _count(conn, kind: str, after_s: float, until_s: float) -> int:
    return sum(1 for msg in _drain(conn) if msg.get_type() == kind and after_s < _stamp_s(msg) <= until_s + 1e-9)


def test_set_message_interval_changes_a_sensor_rate_on_sim_time(lockstep):
    v, conn, clock = lockstep
    _drain(conn)
    t = v.ap.t_s
    _advance(v, clock, 2.0)
    assert _count(conn, "HIGHRES_IMU", t, t + 2.0) == 4  # default 2 Hz
    assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_HIGHRES_IMU, 50_000) == m.MAV_RESULT_ACCEPTED
    assert command(conn, m.MAV_CMD_GET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_HIGHRES_IMU) == m.MAV_RESULT_ACCEPTED
    assert wait_for(conn, "MESSAGE_INTERVAL").interval_us == 50_000
    _drain(conn)
    t = v.ap.t_s
    _advance(v, clock, 2.0)
    assert abs(_count(conn, "HIGHRES_IMU", t, t + 2.0) - 40) <= 1  # 20 Hz; 50 ms is 12.5 ticks of 4 ms
    assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_HIGHRES_IMU, -1) == m.MAV_RESULT_ACCEPTED
    _drain(conn)
    t = v.ap.t_s
    _advance(v, clock, 2.0)
    assert _count(conn, "HIGHRES_IMU", t - 1.0, t + 2.0) == 0
    assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ODOMETRY, 10) == m.MAV_RESULT_DENIED


def test_request_message_sends_one_of_each(lockstep):
    v, conn, _clock = lockstep
    _drain(conn)  # time stands still from here: only what is requested arrives
    for kind in sorted(SENSOR_MESSAGES | {"FLIGHT_INFORMATION"}):
        msg_id = getattr(m, f"MAVLINK_MSG_ID_{kind}")
        assert command(conn, m.MAV_CMD_REQUEST_MESSAGE, msg_id) == m.MAV_RESULT_ACCEPTED, kind
        got = [msg for msg in _drain(conn, 0.2) if msg.get_type() == kind]
        assert len(got) == 1, kind
        assert _stamp_s(got[0]) == pytest.approx(v.ap.t_s, abs=1e-3)
    assert command(conn, m.MAV_CMD_REQUEST_MESSAGE, 291) == m.MAV_RESULT_DENIED  # ESC_STATUS: not in this dialect


def test_flight_information_after_arming_and_takeoff(lockstep):
    v, conn, clock = lockstep
    assert command(conn, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_FLIGHT_INFORMATION) == m.MAV_RESULT_ACCEPTED
    info = wait_for(conn, "FLIGHT_INFORMATION")
    assert (info.arming_time_utc, info.takeoff_time_utc, info.flight_uuid) == (0, 0, 0)  # never armed
    _advance(v, clock, 0.5)
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    armed_at = v.ap.t_s
    assert command(conn, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == m.MAV_RESULT_ACCEPTED
    _advance(v, clock, 3.0)
    assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_FLIGHT_INFORMATION, 1e6) == \
        m.MAV_RESULT_ACCEPTED  # what MAVSDK's Info does while subscribed
    _advance(v, clock, 1.0)
    info = [msg for msg in _drain(conn) if msg.get_type() == "FLIGHT_INFORMATION"][-1]
    assert info.flight_uuid == 1 and info.time_boot_ms == pytest.approx(v.ap.t_s * 1000, abs=1)
    assert info.arming_time_utc == pytest.approx(armed_at * 1e6, abs=1)  # microseconds since boot, as documented
    assert v.ap.takeoff_at_s is not None
    assert info.takeoff_time_utc == pytest.approx(v.ap.takeoff_at_s * 1e6, abs=1)
    assert armed_at * 1e6 < info.takeoff_time_utc < info.time_boot_ms * 1000
    assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_FLIGHT_INFORMATION, 0) == \
        m.MAV_RESULT_ACCEPTED  # default: on request only
    _drain(conn)
    _advance(v, clock, 2.0)
    assert not [msg for msg in _drain(conn) if msg.get_type() == "FLIGHT_INFORMATION"]


def test_rangefinder_stays_silent_while_switched_off(lockstep):
    v, conn, clock = lockstep
    _advance(v, clock, 3.0)
    assert not [msg for msg in _drain(conn) if msg.get_type() == "DISTANCE_SENSOR"]


def _set_int_param(conn, name: str, value: int) -> int:
    """PARAM_SET of an integer, encoded bytewise in the float (PX4/MAVSDK convention); the echoed value."""
    wire = struct.unpack("<f", struct.pack("<i", value))[0]
    conn.mav.param_set_send(1, 1, name.encode(), wire, m.MAV_PARAM_TYPE_INT32)
    echo = wait_for(conn, "PARAM_VALUE", cond=lambda p: p.param_id == name).param_value
    return int(struct.unpack("<i", struct.pack("<f", echo))[0])


def test_rangefinder_streams_when_switched_on(lockstep):
    v, conn, clock = lockstep
    assert command(conn, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_DISTANCE_SENSOR) == m.MAV_RESULT_DENIED  # off
    assert _set_int_param(conn, "SENS_EN_DISTSIM", 1) == 1
    _drain(conn)
    _advance(v, clock, 1.0)
    ds = [msg for msg in _drain(conn) if msg.get_type() == "DISTANCE_SENSOR"]
    assert len(ds) == 2  # 2 Hz
    assert (ds[0].min_distance, ds[0].max_distance, ds[0].current_distance) == (0, 10_000, 0)  # cm, on the ground
    assert (ds[0].type, ds[0].orientation) == (m.MAV_DISTANCE_SENSOR_LASER, m.MAV_SENSOR_ROTATION_PITCH_270)
    assert command(conn, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_DISTANCE_SENSOR) == m.MAV_RESULT_ACCEPTED
    assert wait_for(conn, "DISTANCE_SENSOR").signal_quality == 100


def test_rangefinder_message_encodes_the_range_and_out_of_range():
    """The DISTANCE_SENSOR builder on its own: cm, PX4's 655.35 m and an invalid signal when nothing is seen."""
    from mavquad.mavlink import sensor_telemetry

    class Sink:
        def write(self, _: bytes) -> None: ...

    enc = m.MAVLink(Sink(), 1, 1)
    ap = _autopilot()
    x = hover_state((0.0, 0.0, -12.34))
    x[3] = 0.2
    ap.flight.x, ap.flight.on_ground = x, False
    msg = sensor_telemetry.distance_sensor(enc, ap)
    assert (msg.current_distance, msg.signal_quality) == (round(1234 / math.cos(0.2)), 100)
    x = hover_state((0.0, 0.0, -150.0))
    ap.flight.x = x
    msg = sensor_telemetry.distance_sensor(enc, ap)
    assert (msg.current_distance, msg.signal_quality) == (65_535, 1)


# --------------------------------------------------------------------------------------------- MAVSDK
async def _until(agen, cond, timeout_s: float = 3.0):
    """The first value of a subscription that satisfies ``cond``, and the wall seconds it took; unsubscribes."""
    t0 = time.monotonic()

    async def run():
        async for value in agen:
            if cond(value):
                return value
        return None

    try:
        value = await asyncio.wait_for(run(), timeout_s)
    finally:
        await agen.aclose()  # unsubscribe now, not whenever the generator is collected
    return value, time.monotonic() - t0


async def _first(agen, timeout_s: float = 3.0):
    return await _until(agen, lambda _: True, timeout_s)


SPEEDUP = 2.0


def test_mavsdk_gets_every_sensor_subscription_and_flight_information():
    wall_start = time.time()
    with vehicle_process(speedup=SPEEDUP) as (_, _, port):
        async def body(drone) -> None:
            tel, action, info = TelemetryAsync(drone), ActionAsync(drone), InfoAsync(drone)
            names = ("odometry", "imu", "scaled_imu", "raw_imu", "scaled_pressure", "altitude", "wind",
                     "unix_epoch_time", "actuator_output_status")
            attitude = await _first(tel.subscribe_attitude_euler())
            t_sub_us = attitude[0].timestamp_us  # vehicle time when the subscriptions start (20 Hz stream)
            firsts = dict(zip(names, await asyncio.gather(*(_first(getattr(tel, f"subscribe_{n}")()) for n in names)),
                              strict=True))
            print({n: f"{dt:.2f} s" for n, (_, dt) in firsts.items()})
            stamped = {"odometry": firsts["odometry"][0].time_usec, "imu": firsts["imu"][0].timestamp_us,
                       "scaled_imu": firsts["scaled_imu"][0].timestamp_us, "raw_imu": firsts["raw_imu"][0].timestamp_us,
                       "scaled_pressure": firsts["scaled_pressure"][0].timestamp_us}
            for name, t_us in stamped.items():  # within 1 s of vehicle time (+0.3 s: the attitude's age, set-up)
                assert t_sub_us - 100_000 <= t_us <= t_sub_us + 1_300_000, name
            g = 9.81
            imu = firsts["imu"][0]
            assert imu.acceleration_frd.down_m_s2 == pytest.approx(-g, abs=1e-3)
            assert imu.magnetic_field_frd.down_gauss == pytest.approx(sensors.MAG_NED_GAUSS[2], abs=1e-4)
            assert firsts["scaled_imu"][0].acceleration_frd.down_m_s2 == pytest.approx(-g, abs=0.01)  # from mG
            assert firsts["raw_imu"][0].acceleration_frd.down_m_s2 == round(-1000 * g / 9.80665)  # counts as sent
            ground = firsts["scaled_pressure"][0].absolute_pressure_hpa
            assert ground == pytest.approx(sensors.isa_pressure_pa(HOME_ALT_M) / 100, abs=0.01)
            assert firsts["altitude"][0].altitude_amsl_m == pytest.approx(HOME_ALT_M)
            assert firsts["wind"][0].wind_x_ned_m_s == 0.0
            unix_s = firsts["unix_epoch_time"][0] / 1e6  # simulated clock: ahead of the wall by (speedup - 1) x uptime
            assert wall_start - 1 <= unix_s <= wall_start + SPEEDUP * (time.time() - wall_start) + 1
            assert list(firsts["actuator_output_status"][0].actuator[:4]) == [0.0] * 4
            assert firsts["odometry"][0].q.w == pytest.approx(1.0)

            await action.set_takeoff_altitude(5.0)
            await action.arm()
            flight, _ = await _first(info.subscribe_flight_information())  # MAVSDK asks for 1 Hz
            assert flight.flight_uid == 1
            await action.takeoff()

            alt, _ = await _until(tel.subscribe_altitude(), lambda a: a.altitude_relative_m > 4.5, 30)
            assert alt.altitude_amsl_m == pytest.approx(HOME_ALT_M + alt.altitude_relative_m, abs=1e-3)
            assert alt.altitude_terrain_m == pytest.approx(alt.altitude_local_m, abs=1e-3)
            aloft, _ = await _first(tel.subscribe_scaled_pressure())
            assert aloft.absolute_pressure_hpa < ground - 0.4  # ~0.6 hPa less at 5 m
            outputs, _ = await _first(tel.subscribe_actuator_output_status())
            assert all(0.2 < a < 1.0 for a in outputs.actuator[:4])

            flight, _ = await _until(info.subscribe_flight_information(), lambda f: f.duration_since_takeoff_ms > 0, 10)
            assert flight.duration_since_arming_ms > flight.duration_since_takeoff_ms > 0

        asyncio.run(_session(port, body))


def test_mavsdk_distance_sensor_with_the_rangefinder_switched_on(tmp_path):
    params = tmp_path / "rangefinder.params"
    params.write_text("SENS_EN_DISTSIM 1\n")
    with vehicle_process("--param-file", str(params), speedup=SPEEDUP) as (_, _, port):
        async def body(drone) -> None:
            tel = TelemetryAsync(drone)
            ds, _ = await _first(tel.subscribe_distance_sensor())
            assert (ds.minimum_distance_m, ds.maximum_distance_m, ds.current_distance_m) == (0.0, 100.0, 0.0)

        asyncio.run(_session(port, body))
