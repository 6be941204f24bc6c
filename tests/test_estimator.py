"""The error-state Kalman filter (``mavquad.estimator``) on the paper's mission flown with Model 2.

The sensor data are built here: the flight is ``simulate``'s (rtb_quadrotor, Model 2, the paper's PD,
the paper's reference, airborne part: 0-16 s, the touchdown at 16.2 s is a ground-contact step).
The IMU at 125 Hz gives each interval's delta angle and delta velocity as rates (what PX4's IMU
integrator delivers): the body rotation between the truth attitudes, and the specific force that
reproduces the truth velocity increment; it is checked against the model derivative. GPS at 10 Hz,
baro and magnetometer at 50 Hz, sampled at the IMU step they fall due in. Noise: seeded numpy.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.stats import chi2

from mavquad.control.controllers import build_controller
from mavquad.control.reference import paper_reference
from mavquad.estimator import PX4_PARAMS, Estimator, EstimatorParams, align_euler, euler_quat
from mavquad.models import build_model
from mavquad.params import load_controller, load_vehicle
from mavquad.sensors import MAG_NED_GAUSS
from mavquad.simulate import simulate
from mavquad.state import hover_state

IMU_DT_S = 0.008  # two 4-ms controller ticks
GPS_PERIOD_S, BARO_MAG_PERIOD_S = 0.1, 0.02
HOME_ALT_M = 488.0
MAG_NED = np.array(MAG_NED_GAUSS)


def _quats(euler: np.ndarray) -> np.ndarray:
    return np.array([euler_quat(*e) for e in euler])


def _qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = a.T
    bw, bx, by, bz = b.T
    return np.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], axis=1)


def _rot(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    return np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
                     2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
                     2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)], axis=1).reshape(-1, 3, 3)


def _rotvec(dq: np.ndarray) -> np.ndarray:
    dq = dq * np.sign(dq[:, :1])
    s = np.linalg.norm(dq[:, 1:], axis=1)
    return dq[:, 1:] * (2 * np.arctan2(s, dq[:, 0]) / np.where(s > 0, s, 1.0))[:, None]


def _half(rv: np.ndarray) -> np.ndarray:
    a = np.linalg.norm(rv, axis=1)
    return np.column_stack([np.cos(a / 4), rv * (np.sin(a / 4) / np.where(a > 0, a, 1.0))[:, None]])


@dataclasses.dataclass(frozen=True)
class Truth:
    """Exact sensors at the IMU steps: index k is the interval ending at t[k]."""

    t: np.ndarray
    gyro: np.ndarray  # (n, 3) rad/s
    accel: np.ndarray  # (n, 3) m/s^2
    pos: np.ndarray  # (n, 3) at t[k]
    vel: np.ndarray
    euler: np.ndarray
    mag: np.ndarray  # body field at t[k]
    x0: np.ndarray  # the state at t = 0
    gravity: float


@pytest.fixture(scope="module")
def flight() -> tuple[Truth, np.ndarray]:
    v = load_vehicle("rtb_quadrotor")
    model = build_model("full", v)
    ref = paper_reference()
    x0 = hover_state(ref(0.0).pos_ned, ref(0.0).yaw_rad)
    r = simulate(model, build_controller(load_controller("paper_pd"), v), ref, x0, 16.0, dt_s=1e-3,
                 controller_rate_hz=250.0, log_rate_hz=250.0)
    assert r.completed and r.x[:, 2].max() < -0.02  # airborne throughout
    q = _quats(r.x[:, 3:6])
    a, m, b = np.arange(0, len(r.t) - 2, 2), np.arange(1, len(r.t) - 1, 2), np.arange(2, len(r.t), 2)
    dt = r.t[b] - r.t[a]
    rv = _rotvec(_qmul(q[a] * [1, -1, -1, -1], q[b]))
    gyro = rv / dt[:, None]
    dv = (r.x[b, 6:9] - r.x[a, 6:9]) / dt[:, None] - [0.0, 0.0, v.gravity_m_s2]
    accel = np.einsum("nji,nj->ni", _rot(_qmul(q[a], _half(rv))), dv)  # the filter's mid-interval attitude
    # the derivative of the model at mid-interval, with the rotor speeds of each of its two ticks
    xd = np.array([0.5 * (model.derivative(r.x[i], r.w[i]) + model.derivative(r.x[i], r.w[i + 1])) for i in m])
    f_model = np.einsum("nji,nj->ni", _rot(q[m]), xd[:, 6:9] - [0.0, 0.0, v.gravity_m_s2])
    mismatch = np.array([np.abs(gyro - r.x[m, 9:12]).max(), np.abs(accel - f_model).max()])
    truth = Truth(r.t[b], gyro, accel, r.x[b, 0:3], r.x[b, 6:9], r.x[b, 3:6],
                  np.einsum("nji,j->ni", _rot(q[b]), MAG_NED), x0, v.gravity_m_s2)
    return truth, mismatch


@dataclasses.dataclass(frozen=True)
class Noise:
    """White noise (1 sigma per sample) and constant biases added to the exact sensors."""

    gyro: float = 0.0
    accel: float = 0.0
    gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gps_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gps_vel: float = 0.0
    baro: float = 0.0
    mag: float = 0.0


NOISY = Noise(gyro=0.005, accel=0.1, gyro_bias=(0.004, -0.003, 0.002), accel_bias=(0.05, -0.04, 0.06),
              gps_pos=(0.5, 0.5, 0.75), gps_vel=0.1, baro=0.3, mag=0.005)


def params_for(noise: Noise, gravity: float) -> EstimatorParams:
    """The filter told the truth about the noise (PX4's floors are the noise sizes)."""
    return EstimatorParams(gyr_noise_rad_s=noise.gyro, acc_noise_m_s2=noise.accel, gps_p_noise_m=noise.gps_pos[0],
                           gps_v_noise_m_s=noise.gps_vel, baro_noise_m=noise.baro, mag_noise_gauss=noise.mag,
                           gravity_m_s2=gravity)


@dataclasses.dataclass
class Run:
    pos_err: np.ndarray  # (n, 3) estimate - truth
    vel_err: np.ndarray
    att_err: np.ndarray  # (n, 3) rotation vector from estimate to truth (body frame, rad): the filter's dtheta
    p_pos: np.ndarray  # (n, 3, 3)
    p_vel: np.ndarray
    p_att: np.ndarray
    fix: np.ndarray  # (n,) bool: a GPS sample was fed
    no_gps: np.ndarray  # (n,) bool
    diverged: np.ndarray

    @property
    def att_err_deg(self) -> np.ndarray:
        return np.degrees(np.linalg.norm(self.att_err, axis=1))


def fly(truth: Truth, est: Estimator, noise: Noise, seed: int, gps_off: tuple[float, float] | None = None,
        extra_gyro_bias: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> Run:
    """Feed the sensors of ``truth`` (plus ``noise``) through ``est`` from the true initial state."""
    rng = np.random.default_rng(seed)
    n = len(truth.t)
    gyro = truth.gyro + noise.gyro_bias + np.asarray(extra_gyro_bias) + rng.normal(0, 1, (n, 3)) * noise.gyro
    accel = truth.accel + noise.accel_bias + rng.normal(0, 1, (n, 3)) * noise.accel
    gps_pos = truth.pos + rng.normal(0, 1, (n, 3)) * noise.gps_pos
    gps_vel = truth.vel + rng.normal(0, 1, (n, 3)) * noise.gps_vel
    baro = HOME_ALT_M - truth.pos[:, 2] + rng.normal(0, 1, n) * noise.baro
    mag = truth.mag + rng.normal(0, 1, (n, 3)) * noise.mag
    pos_var = tuple(max(s, 0.01) ** 2 for s in noise.gps_pos)
    vel_var = (max(noise.gps_vel, 0.01) ** 2,) * 3
    baro_var, mag_var = max(noise.baro, 0.01) ** 2, max(noise.mag, 1e-3) ** 2
    x0 = truth.x0
    est.reset(x0[0:3], x0[6:9], x0[3:6])
    out = Run(np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3, 3)), np.empty((n, 3, 3)),
              np.empty((n, 3, 3)), np.zeros(n, bool), np.empty(n, bool), np.empty(n, bool))
    q_true = _quats(truth.euler)
    next_gps = next_bm = 0.0
    for k in range(n):
        assert est.predict(gyro[k], accel[k], IMU_DT_S)
        t = truth.t[k]
        if t >= next_gps - 1e-9:
            next_gps += GPS_PERIOD_S
            if gps_off is None or not gps_off[0] <= t < gps_off[1]:
                est.fuse_gps(gps_pos[k], gps_vel[k], pos_var, vel_var)
                out.fix[k] = True
        if t >= next_bm - 1e-9:
            next_bm += BARO_MAG_PERIOD_S
            est.fuse_baro(baro[k], baro_var)
            est.fuse_mag(mag[k], MAG_NED, mag_var)
        out.pos_err[k] = est.position_ned - truth.pos[k]
        out.vel_err[k] = est.velocity_ned - truth.vel[k]
        out.att_err[k] = _rotvec(_qmul(est.quaternion[None] * [1, -1, -1, -1], q_true[k:k + 1]))[0]
        out.p_pos[k] = est.P[0:3, 0:3]
        out.p_vel[k] = est.P[3:6, 3:6]
        out.p_att[k] = est.P[6:9, 6:9]
        h = est.health
        out.no_gps[k], out.diverged[k] = h.no_gps, h.diverged
    return out


def _nees(err: np.ndarray, cov: np.ndarray) -> np.ndarray:
    return np.einsum("ni,ni->n", err, np.linalg.solve(cov, err[..., None])[..., 0])


def test_the_imu_data_are_the_models(flight):
    """The built IMU agrees with the model: gyro with the body rates, accel with the derivative's specific force."""
    truth, mismatch = flight
    assert len(truth.t) == 2000 and np.allclose(np.diff(truth.t), IMU_DT_S)
    assert mismatch[0] < 1e-4 and mismatch[1] < 1e-3, mismatch  # rad/s, m/s^2 (hover: 9.81 m/s^2)


def test_exact_sensors_track_the_truth(flight):
    """Exact sensors, PX4's default noise settings: position < 1 cm, attitude < 0.1 deg throughout, healthy."""
    truth, _ = flight
    est = Estimator(EstimatorParams(gravity_m_s2=truth.gravity))
    run = fly(truth, est, Noise(), seed=0)
    assert np.abs(run.pos_err).max() < 0.01
    assert np.abs(run.vel_err).max() < 0.01
    assert run.att_err_deg.max() < 0.1
    assert est.health.healthy and not run.diverged.any() and not run.no_gps.any()
    roll, pitch, yaw = est.euler
    assert (roll, pitch, yaw) == pytest.approx(tuple(truth.euler[-1]), abs=1e-3)
    assert est.body_rates == pytest.approx(tuple(truth.gyro[-1]), abs=1e-4)
    r = est.ratios
    assert max(r.vel, r.pos_horiz, r.pos_vert, r.mag) < 0.01  # innovations all but zero
    assert np.all(est.position_variance > 0) and min(est.attitude_variance) > 0


def test_noisy_sensors_estimate_is_accurate_and_its_covariance_honest(flight):
    """Noisy sensors and IMU biases, M seeded runs: the position error is well below the GPS noise, the
    attitude error small, the biases learnt, and the mean NEES of position, velocity and attitude (after
    3 s) lies in the two-sided 95 % chi-square band of an M-run average: the covariance is honest."""
    truth, _ = flight
    runs = 12
    settled = truth.t > 3.0
    nees: dict[str, list[np.ndarray]] = {"pos": [], "vel": [], "att": []}
    rms_p, att = [], []
    for seed in range(runs):
        est = Estimator(params_for(NOISY, truth.gravity))
        run = fly(truth, est, NOISY, seed=seed)
        assert not run.diverged.any() and not run.no_gps.any()
        for name in nees:
            nees[name].append(_nees(getattr(run, f"{name}_err"), getattr(run, f"p_{name}"))[settled])
        rms_p.append(np.sqrt(np.mean(run.pos_err[settled] ** 2, axis=0)))
        att.append(run.att_err_deg[settled])
        np.testing.assert_allclose(est.gyro_bias, NOISY.gyro_bias, atol=1e-3)
        np.testing.assert_allclose(est.accel_bias, NOISY.accel_bias, atol=0.03)
    lo, hi = chi2.ppf([0.025, 0.975], 3 * runs) / runs
    means = {name: float(np.mean(v)) for name, v in nees.items()}
    assert all(lo < m < hi for m in means.values()), (means, lo, hi)
    rms = np.mean(rms_p, axis=0)
    assert np.all(rms < 0.3 * np.array(NOISY.gps_pos)), rms
    assert float(np.sqrt(np.mean(np.square(att)))) < 1.0  # deg; mostly heading: 0.005 G noise on 0.215 G


def test_gps_loss_sets_no_gps_after_the_timeout_and_recovery_clears_it(flight):
    """GPS off from 4 to 12 s: the horizontal position variance grows, no_gps comes EKF2_NOAID_TOUT after the
    last fix, not before; with the GPS back the flag clears at the first fix, error and variance shrink."""
    truth, _ = flight
    est = Estimator(params_for(NOISY, truth.gravity))
    run = fly(truth, est, NOISY, seed=3, gps_off=(4.0, 12.0))
    t, var_n = truth.t, run.p_pos[:, 0, 0]
    last_fix, back = t[run.fix & (t < 4.0)].max(), t[run.fix & (t > 4.0)].min()
    off = (t > last_fix) & (t < back)
    assert np.all(np.diff(var_n[off]) > 0) and var_n[off][-1] > 10 * var_n[t == last_fix][0]
    timeout = EstimatorParams().noaid_tout_s
    assert not run.no_gps[t <= last_fix + timeout].any()
    assert run.no_gps[(t > last_fix + timeout + 1e-9) & (t < back)].all()
    assert not run.no_gps[t >= back].any() and not run.diverged.any()
    err_h = np.linalg.norm(run.pos_err[:, :2], axis=1)
    assert err_h[t > back + 2.0].max() < err_h[off][-1]
    assert var_n[-1] < 0.1 * var_n[off][-1]
    assert est.health.healthy


def test_a_gyro_bias_beyond_the_model_is_reported_as_diverged(flight):
    """A 0.5 rad/s gyro bias (EKF2_GYR_B_LIM is 0.15): innovations rejected persistently -> diverged, finite."""
    truth, _ = flight
    est = Estimator(params_for(NOISY, truth.gravity))
    run = fly(truth, est, NOISY, seed=4, extra_gyro_bias=(0.5, 0.0, -0.5))
    assert run.diverged.any() and not run.diverged[:50].any()
    h = est.health
    assert h.diverged and not h.healthy and "rejected" in h.reason
    assert np.isfinite(est.x).all() and np.isfinite(est.P).all()


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_imu_input_is_refused_and_flagged(bad):
    """A NaN/inf IMU sample or dt: refused, the state untouched and finite, health diverged until reset."""
    est = Estimator()
    est.reset((1.0, 2.0, -3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.5))
    assert est.predict((0.0, 0.0, 0.0), (0.0, 0.0, -9.80665), 0.008)
    x, p = est.x.copy(), est.P.copy()
    assert not est.predict((bad, 0.0, 0.0), (0.0, 0.0, -9.80665), 0.008)
    assert not est.predict((0.0, 0.0, 0.0), (0.0, bad, -9.80665), 0.008)
    assert not est.predict((0.0, 0.0, 0.0), (0.0, 0.0, -9.80665), bad)
    assert not est.predict((0.0, 0.0, 0.0), (0.0, 0.0, -9.80665), -0.008)
    np.testing.assert_array_equal(est.x, x)
    np.testing.assert_array_equal(est.P, p)
    assert est.refused_inputs == 4
    h = est.health
    assert h.diverged and not h.healthy and h.reason == "non-finite IMU input"
    est.reset((1.0, 2.0, -3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.5))
    assert not est.health.diverged


def test_an_overflowing_prediction_is_undone_and_flagged():
    """Finite but absurd IMU input (1e200): the result would overflow, so it is not committed; diverged."""
    est = Estimator()
    est.reset((0.0, 0.0, -3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    x, p = est.x.copy(), est.P.copy()
    assert not est.predict((0.0, 0.0, 0.0), (1e200, 0.0, 0.0), 0.008)
    np.testing.assert_array_equal(est.x, x)
    np.testing.assert_array_equal(est.P, p)
    assert est.health.diverged and est.health.reason == "non-finite state after a prediction"


def test_non_finite_or_bad_aiding_samples_are_dropped():
    """NaN/inf measurements or variances <= 0: refused, nothing changes, not a divergence."""
    est = Estimator()
    est.reset((0.0, 0.0, -3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert est.fuse_baro(100.0, 1.0)  # aligns the offset
    x, p = est.x.copy(), est.P.copy()
    good = ((0.0, 0.0, -3.0), (0.0, 0.0, 0.0), (0.25, 0.25, 0.25), (0.09, 0.09, 0.09))
    refused = 0
    for arg in range(4):
        for axis in range(3):
            for bad in (math.nan, math.inf) + ((0.0, -1.0) if arg >= 2 else ()):
                args = [list(a) for a in good]
                args[arg][axis] = bad
                assert not est.fuse_gps(*args)
                refused += 1
    assert not est.fuse_baro(math.nan, 1.0) and not est.fuse_baro(100.0, -1.0) and not est.fuse_baro(100.0, math.inf)
    assert not est.fuse_mag((math.nan, 0.0, 0.4), MAG_NED, 1e-4)
    assert not est.fuse_mag((0.2, 0.0, 0.4), (0.0, 0.0, 0.0), 1e-4)
    assert not est.fuse_mag((0.2, 0.0, 0.4), MAG_NED, 0.0)
    np.testing.assert_array_equal(est.x, x)
    np.testing.assert_array_equal(est.P, p)
    assert est.refused_inputs == refused + 6
    assert not est.health.diverged


def test_static_alignment_from_accel_and_magnetometer_converges():
    """At rest, tilted a little, heading 130 deg: align_euler from noisy samples, then 10 s of noisy data
    (GPS holding the position) keep the attitude within 0.5 deg and learn the gyro bias."""
    rng = np.random.default_rng(7)
    g = 9.80665
    euler_true = (0.03, -0.02, math.radians(130.0))
    q = np.array([euler_quat(*euler_true)])
    r = _rot(q)[0]
    f_true = r.T @ np.array([0.0, 0.0, -g])
    m_true = r.T @ MAG_NED
    noise = dataclasses.replace(NOISY, accel_bias=(0.0, 0.0, 0.0))
    gyro_bias = np.array(noise.gyro_bias)
    f0 = np.mean(f_true + rng.normal(0, noise.accel, (25, 3)), axis=0)
    m0 = np.mean(m_true + rng.normal(0, noise.mag, (25, 3)), axis=0)
    euler0 = align_euler(f0, m0, MAG_NED)
    assert euler0 == pytest.approx(euler_true, abs=math.radians(1.0))
    est = Estimator(params_for(noise, g))
    pos = np.array([0.0, 0.0, -0.1])
    est.reset(pos, (0.0, 0.0, 0.0), euler0)
    for k in range(1250):
        est.predict(gyro_bias + rng.normal(0, noise.gyro, 3), f_true + rng.normal(0, noise.accel, 3), IMU_DT_S)
        if k % 12 == 0:
            est.fuse_gps(pos + rng.normal(0, 0.5, 3), rng.normal(0, 0.1, 3), (0.25, 0.25, 0.5625), (0.01,) * 3)
        if k % 3 == 0:
            est.fuse_mag(m_true + rng.normal(0, noise.mag, 3), MAG_NED, noise.mag ** 2)
    err = np.array(est.euler) - euler_true
    assert np.degrees(np.abs(err)).max() < 0.5, np.degrees(err)
    np.testing.assert_allclose(est.gyro_bias, gyro_bias, atol=1.5e-3)
    assert est.health.healthy


def test_covariance_stays_symmetric_and_positive(flight):
    """After a noisy flight P is exactly symmetric and positive definite (the Joseph form, written symmetric)."""
    truth, _ = flight
    est = Estimator(params_for(NOISY, truth.gravity))
    fly(truth, est, NOISY, seed=11)
    np.testing.assert_array_equal(est.P, est.P.T)
    assert np.linalg.eigvalsh(est.P).min() > 0


def test_params_are_validated_and_named_as_px4():
    """Every PX4 name maps to a field; defaults are PX4's; a non-positive or NaN value is refused."""
    p = EstimatorParams()
    assert {getattr(p, f) for f in PX4_PARAMS.values()} and set(PX4_PARAMS.values()) <= set(p.__dataclass_fields__)
    assert (p.gyr_noise_rad_s, p.acc_noise_m_s2, p.gps_p_noise_m, p.baro_noise_m, p.mag_noise_gauss) == (
        0.015, 0.35, 0.5, 3.5, 0.05)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(ValueError, match="gps_p_gate_sd"):
            EstimatorParams(gps_p_gate_sd=bad)
