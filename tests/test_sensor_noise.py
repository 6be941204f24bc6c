"""Seeded sensor noise (mavquad.sensor_noise): exact when off, the configured statistics when on, GPS rate and
latency, reproducible seeds, refused parameters (in the model and over the MAVLink param protocol)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavquad import sensors
from mavquad.autopilot.tunables import TUNABLES, TunableError, by_name
from mavquad.geo import GeoOrigin
from mavquad.mavlink.link import mavlink2 as m
from mavquad.sensor_noise import GpsSample, ImuSample, NoiseParams, NoisySensors

from .harness import InProcessVehicle, connect, gcs, wait_for

HOME = GeoOrigin(47.397742, 8.545594, 488.0)
DT = 0.008  # the navigation loop's step (125 Hz)
ALT = HOME.alt_m + 10.0
TRUTH = sensors.SensorSample(
    t_s=1.0, accel_m_s2=(0.3, -0.2, -9.81), gyro_rad_s=(0.01, -0.02, 0.03), mag_gauss=sensors.MAG_NED_GAUSS,
    pressure_pa=sensors.isa_pressure_pa(ALT), temperature_c=sensors.isa_temperature_k(ALT) - sensors.KELVIN_C,
    baro_alt_m=ALT, range_m=10.0)
QUIET = NoiseParams.off()  # switch single terms on from here


def _only(**kw: float) -> NoiseParams:
    return dataclasses.replace(QUIET, **kw)


def _imu(params: NoiseParams, n: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray, NoisySensors]:
    ns = NoisySensors(params, seed, HOME)
    acc, gyr = np.empty((n, 3)), np.empty((n, 3))
    for i in range(n):
        s = ns.imu(TRUTH, DT)
        acc[i], gyr[i] = s.accel_m_s2, s.gyro_rad_s
    return acc, gyr, ns


# ----------------------------------------------------------------------------------------------- off = exact
def test_off_returns_the_truth_bit_for_bit_and_draws_nothing():
    ns = NoisySensors(NoiseParams.off(), 7, HOME)
    state = ns._rng.bit_generator.state  # the generator is untouched when every stage is exact
    pos, vel = (np.float64(1.25), np.float64(-3.5), np.float64(-10.125)), (0.1, 0.2, -0.3)
    fixes = []
    for k in range(30):
        t = k * DT
        imu, baro, mag = ns.imu(TRUTH, DT), ns.baro(TRUTH, DT), ns.mag(TRUTH)
        assert imu.accel_m_s2 == TRUTH.accel_m_s2 and imu.gyro_rad_s == TRUTH.gyro_rad_s
        assert (baro.pressure_pa, baro.temperature_c, baro.baro_alt_m) == (
            TRUTH.pressure_pa, TRUTH.temperature_c, TRUTH.baro_alt_m)
        assert mag.mag_gauss == TRUTH.mag_gauss
        fix = ns.gps(t, pos, vel)
        if fix is not None:
            fixes.append((t, fix))
    assert ns._rng.bit_generator.state == state and ns._buf == []
    assert [t for t, _ in fixes] == [0.0, 25 * DT]  # 5 Hz, no lag
    fix = fixes[0][1]
    lat, lon = HOME.to_global(pos[0], pos[1])  # what GPS_RAW_INT sends today (telemetry._global)
    assert fix.pos_ned_m == pos and fix.vel_ned_m_s == vel and (fix.lat_deg, fix.lon_deg) == (lat, lon)
    assert fix.alt_m == HOME.alt_m - pos[2] and fix.fix_type == 3 and fix.satellites == 10
    assert (fix.h_acc_m, fix.v_acc_m, fix.s_acc_m_s) == (0.0, 0.0, 0.0)


# ------------------------------------------------------------------------------------------------ statistics
def test_imu_white_noise_mean_is_truth_plus_bias_and_std_the_parameter():
    p = _only(acc_rnd=0.5, gyr_rnd=2.0, acc_bias_x=0.2, acc_bias_y=-0.1, acc_bias_z=0.05,
              gyr_bias_x=0.003, gyr_bias_y=0.0, gyr_bias_z=-0.004)
    n = 20000
    acc, gyr, ns = _imu(p, n)
    assert ns.accel_bias == (0.2, -0.1, 0.05) and ns.gyro_bias == (0.003, 0.0, -0.004)  # no walk: constant
    for data, truth, bias, sd in ((acc, TRUTH.accel_m_s2, ns.accel_bias, 0.5),
                                  (gyr, TRUTH.gyro_rad_s, ns.gyro_bias, math.radians(2.0))):
        err = data - np.add(truth, bias)
        assert np.all(np.abs(err.mean(axis=0)) < 4 * sd / math.sqrt(n))
        assert np.allclose(err.std(axis=0), sd, rtol=0.03)
        assert np.all(np.abs(np.corrcoef(err.T) - np.eye(3)) < 0.04)  # axes independent
        assert abs(np.corrcoef(err[:-1, 0], err[1:, 0])[0, 1]) < 0.04  # white


@pytest.mark.parametrize("which", ["acc", "gyr"])
def test_bias_random_walk_variance_grows_linearly_in_time(which):
    density = 0.02 if which == "acc" else 0.001
    n = 40000
    acc, gyr, _ = _imu(_only(**{f"{which}_rwalk": density}), n)
    bias = (acc - TRUTH.accel_m_s2) if which == "acc" else (gyr - TRUTH.gyro_rad_s)  # no white noise: the bias
    for lag in (1, 10, 50):
        inc = bias[lag:] - bias[:-lag]
        var = inc.var(axis=0).mean()
        assert var == pytest.approx(density ** 2 * DT * lag, rel=0.1), lag
    one = np.diff(bias, axis=0)[:, 0]
    assert abs(np.corrcoef(one[:-1], one[1:])[0, 1]) < 0.03  # independent increments


def test_baro_noise_and_drift():
    n = 20000
    ns = NoisySensors(_only(baro_rnd=0.3), 3, HOME)
    samples = [ns.baro(TRUTH, DT) for _ in range(n)]
    alt = np.array([s.baro_alt_m for s in samples])
    assert abs(alt.mean() - ALT) < 4 * 0.3 / math.sqrt(n) and alt.std() == pytest.approx(0.3, rel=0.03)
    assert all(sensors.pressure_altitude_m(s.pressure_pa) == pytest.approx(s.baro_alt_m, abs=1e-6)
               for s in samples[:100])  # pressure and altitude agree
    assert samples[0].temperature_c == TRUTH.temperature_c
    drift = NoisySensors(_only(baro_drift=0.01), 3, HOME)
    last = [drift.baro(TRUTH, DT) for _ in range(1000)][-1]
    assert last.baro_alt_m - ALT == pytest.approx(0.01 * DT * 1000, rel=1e-9) == drift.baro_drift_m
    assert last.pressure_pa < TRUTH.pressure_pa  # higher reads as lower pressure


def test_mag_noise_in_milligauss():
    n = 20000
    ns = NoisySensors(_only(mag_rnd=30.0), 4, HOME)
    b = np.array([ns.mag(TRUTH).mag_gauss for _ in range(n)]) - TRUTH.mag_gauss
    assert np.all(np.abs(b.mean(axis=0)) < 4 * 0.03 / math.sqrt(n))
    assert np.allclose(b.std(axis=0), 0.03, rtol=0.03)


def _fixes(params: NoiseParams, seconds: float, dt: float = DT, seed: int = 5, pos=lambda t: (0.0, 0.0, 0.0),
           vel=lambda t: (0.0, 0.0, 0.0)) -> list[tuple[float, GpsSample]]:
    ns = NoisySensors(params, seed, HOME)
    out = []
    for k in range(round(seconds / dt)):
        t = k * dt
        fix = ns.gps(t, pos(t), vel(t))
        if fix is not None:
            out.append((t, fix))
    return out


def test_gps_correlated_error_is_first_order_gauss_markov():
    tau, sd, hz = 2.0, 1.0, 10.0
    fixes = _fixes(_only(gps_gm_sd=sd, gps_gm_tau=tau, gps_hz=hz), 3000.0, dt=0.1)
    e = np.array([f.pos_ned_m for _, f in fixes])  # truth at the origin, no white noise: the correlated error
    assert len(e) == 30000
    assert np.allclose(e.std(axis=0), (sd, sd, 1.5 * sd), rtol=0.05)  # vertical 1.5x (PX4)
    a = math.exp(-1 / hz / tau)
    for axis in range(3):
        x = e[:, axis]
        coef = float(x[:-1] @ x[1:] / (x[:-1] @ x[:-1]))
        assert coef == pytest.approx(a, abs=0.01)  # AR(1) with exp(-dt / T)
        for lag_fixes in (5, 10, 20):
            r = np.corrcoef(x[:-lag_fixes], x[lag_fixes:])[0, 1]
            assert r == pytest.approx(math.exp(-lag_fixes / hz / tau), abs=0.06)


def test_gps_white_noise_and_reported_accuracy():
    p = _only(gps_hnse=0.4, gps_noise=0.8, gps_vnse=0.15, gps_gm_sd=0.3, gps_gm_tau=0.01)  # GM nearly white here
    fixes = _fixes(p, 2000.0, dt=0.2)
    pos = np.array([f.pos_ned_m for _, f in fixes])
    vel = np.array([f.vel_ned_m_s for _, f in fixes])
    assert np.allclose(pos.std(axis=0), (math.hypot(0.4, 0.3), math.hypot(0.4, 0.3), math.hypot(0.8, 0.45)),
                       rtol=0.05)
    assert np.allclose(vel.std(axis=0), 0.15, rtol=0.05)
    f = fixes[0][1]
    assert (f.h_acc_m, f.v_acc_m, f.s_acc_m_s) == pytest.approx((math.hypot(0.4, 0.3), math.hypot(0.8, 0.45), 0.15))
    assert (f.fix_type, f.satellites, f.hdop, f.vdop) == (3, 10, 0.7, 1.1)
    lat, lon = HOME.to_global(f.pos_ned_m[0], f.pos_ned_m[1])
    assert (f.lat_deg, f.lon_deg, f.alt_m) == (lat, lon, HOME.alt_m - f.pos_ned_m[2])


def test_gps_without_enough_satellites_reports_no_fix():
    (_t, f), *_ = _fixes(dataclasses.replace(NoiseParams(), gps_numsats=3), 1.0)
    assert (f.fix_type, f.satellites, f.hdop, f.h_acc_m) == (1, 3, 100.0, 100.0)


# ----------------------------------------------------------------------------------------- GPS rate, latency
@pytest.mark.parametrize("hz,lag_ms,dt", [(5, 100, 0.004), (10, 250, 0.002), (5, 100, DT)])
def test_gps_fixes_come_at_the_rate_and_report_the_truth_lag_earlier(hz, lag_ms, dt):
    v = (1.5, -2.0, -0.5)
    p = dataclasses.replace(NoiseParams.off(), gps_hz=hz, gps_lag_ms=lag_ms)
    fixes = _fixes(p, 10.0, dt=dt, pos=lambda t: (v[0] * t, v[1] * t, v[2] * t), vel=lambda t: v)
    lag = lag_ms / 1000
    assert len(fixes) == int(hz * (10.0 - lag)) + 1
    measured = np.array([f.t_s for _, f in fixes])
    assert np.allclose(np.diff(measured), 1 / hz, atol=dt)  # one fix per period, measured on schedule
    assert np.allclose(measured, np.arange(len(fixes)) / hz, atol=dt)
    for t, f in fixes:
        assert lag - 1e-9 <= t - f.t_s < lag + dt  # delivered on the first tick lag after the measurement
        assert f.pos_ned_m == pytest.approx((v[0] * f.t_s, v[1] * f.t_s, v[2] * f.t_s), abs=1e-12)  # truth then
        assert f.vel_ned_m_s == v


def test_gps_long_step_delivers_the_newest_due_fix():
    ns = NoisySensors(dataclasses.replace(NoiseParams.off(), gps_hz=5, gps_lag_ms=100), 1, HOME)
    assert ns.gps(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) is None  # measured, not yet delivered
    fix = ns.gps(0.1, (1.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert fix is not None and fix.t_s == 0.0
    fix = ns.gps(1.0, (9.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # 0.9 s step: one measurement now, none due yet
    assert fix is None
    fix = ns.gps(1.1, (9.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert fix is not None and fix.t_s == 1.0 and fix.pos_ned_m[0] == 9.0


# ---------------------------------------------------------------------------------------------------- seeds
def _stream(seed: int) -> list[object]:
    ns = NoisySensors(NoiseParams(), seed, HOME)
    out: list[object] = []
    for k in range(400):  # more normals than one block
        t = k * DT
        out += [ns.imu(TRUTH, DT), ns.baro(TRUTH, DT), ns.mag(TRUTH), ns.gps(t, (t, 0.0, -5.0), (1.0, 0.0, 0.0))]
    return out


def test_same_seed_same_readings_different_seed_different():
    a, b, c = _stream(42), _stream(42), _stream(43)
    assert a == b
    imu_a, imu_c = [s for s in a if isinstance(s, ImuSample)], [s for s in c if isinstance(s, ImuSample)]
    assert all(x != y for x, y in zip(imu_a, imu_c, strict=True))


# -------------------------------------------------------------------------------------------- bad parameters
@pytest.mark.parametrize("field_name,value,param", [
    ("acc_rnd", math.nan, "SIM_ACC1_RND"), ("acc_rnd", -0.1, "SIM_ACC1_RND"), ("gyr_rnd", math.inf, "SIM_GYR1_RND"),
    ("acc_rwalk", -1e-3, "SIM_ACC1_RWALK"), ("gyr_rwalk", math.nan, "SIM_GYR1_RWALK"),
    ("acc_bias_y", math.nan, "SIM_ACC1_BIAS_Y"), ("baro_rnd", -1.0, "SIM_BARO_RND"),
    ("baro_drift", math.nan, "SIM_BARO_DRIFT"), ("mag_rnd", -5.0, "SIM_MAG_RND"), ("gps_hz", 0.0, "SIM_GPS1_HZ"),
    ("gps_lag_ms", -10.0, "SIM_GPS1_LAG_MS"), ("gps_numsats", 4.5, "SIM_GPS1_NUMSATS"),
    ("gps_hnse", -0.2, "SIM_GPS1_HNSE"), ("gps_noise", math.nan, "SIM_GPS1_NOISE"),
    ("gps_vnse", -0.1, "SIM_GPS1_VNSE"), ("gps_gm_sd", math.inf, "SIM_GPS1_GM_SD"),
    ("gps_gm_tau", 0.0, "SIM_GPS1_GM_TAU"),
])
def test_bad_noise_parameters_are_refused_naming_the_parameter(field_name, value, param):
    with pytest.raises(ValueError, match=param):
        NoiseParams(**{field_name: value})
    with pytest.raises(TunableError):
        by_name(param).check(value)


def test_tunables_describe_the_noise_params():
    noise = [t for t in TUNABLES if t.group == "noise"]
    assert [t.name for t in noise] == list(NoiseParams.param_names())
    assert [t.field for t in noise] == [f.name for f in dataclasses.fields(NoiseParams)]
    assert NoiseParams.from_values({t.name: t.default for t in noise}) == NoiseParams()
    assert NoiseParams.from_values({"SIM_BARO_RND": 1.5}).baro_rnd == 1.5


def test_bad_noise_param_set_over_mavlink_is_refused_and_old_value_stays():
    with InProcessVehicle() as v:
        conn = gcs(v.gcs_port)
        try:
            connect(conn)
            for value in (math.nan, -1.0):
                conn.mav.param_set_send(1, 1, b"SIM_BARO_RND", value, m.MAV_PARAM_TYPE_REAL32)
                err = wait_for(conn, "PARAM_ERROR", cond=lambda e: e.param_id == "SIM_BARO_RND")
                assert err.error == m.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE
                echo = wait_for(conn, "PARAM_VALUE", cond=lambda p: p.param_id == "SIM_BARO_RND")
                assert echo.param_value == pytest.approx(0.087)
            conn.mav.param_set_send(1, 1, b"SIM_BARO_RND", 0.5, m.MAV_PARAM_TYPE_REAL32)
            assert wait_for(conn, "PARAM_VALUE", cond=lambda p: p.param_id == "SIM_BARO_RND").param_value == 0.5
            assert NoiseParams.from_values(v.ap.values).baro_rnd == 0.5
        finally:
            conn.close()
