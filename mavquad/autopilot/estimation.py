"""Sensors → noise → estimator: what the autopilot knows of its own state, once per outer-loop period.

The stages (``docs/realism.md``): the truth sensors (``mavquad.sensors``) read the true state, the
noise stage (``mavquad.sensor_noise``) makes them real (seeded), and the error-state Kalman filter
(``mavquad.estimator``) fuses them: the IMU predicts every period, GPS fixes arrive at their rate
with their latency, the barometer and magnetometer are fused at ``AIDING_HZ``. The estimate
(``state``, in ``mavquad.state`` layout) is what the autopilot navigates and controls on and what
telemetry reports; the truth stays with the physics. No MAVLink, no clock.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from mavquad import sensors
from mavquad.estimator import Estimator, EstimatorHealth, EstimatorParams
from mavquad.geo import GeoOrigin
from mavquad.sensor_noise import BaroSample, GpsSample, ImuSample, MagSample, NoiseParams, NoisySensors
from mavquad.state import FloatArray

if TYPE_CHECKING:
    from mavquad.autopilot.vehicle import Autopilot

__all__ = ["AIDING_HZ", "Estimation"]

AIDING_HZ = 25.0  # barometer and magnetometer fusion rate (PX4: EKF2_BARO_RATE, EKF2_MAG_RATE ~ 15-50 Hz)


class Estimation:
    """One vehicle's noisy sensors and its estimator; :meth:`step` once per outer-loop period."""

    def __init__(self, noise: NoiseParams, params: EstimatorParams, seed: int, home: GeoOrigin) -> None:
        self.noise = noise
        self.params = params
        self.sensors = NoisySensors(noise, seed, home)
        self.filter = Estimator(params)
        self.state: FloatArray = np.zeros(12)  # the estimate, mavquad.state layout
        self.imu: ImuSample | None = None  # the last readings (HIGHRES_IMU, SCALED_IMU, ...)
        self.baro: BaroSample | None = None
        self.mag: MagSample | None = None
        self.gps: GpsSample | None = None  # the last fix delivered
        self._aiding_s = -math.inf
        self._prev: FloatArray | None = None  # the true state at the start of the period

    def retune(self, noise: NoiseParams, seed: int) -> None:
        """New noise parameters: the sensors restart from ``seed`` with them; the filter flies on."""
        self.noise = noise
        self.sensors = NoisySensors(noise, seed, self.sensors.home)

    def reset(self, x: FloatArray) -> None:
        """Start the filter at the true state ``x`` (the vehicle knows where it boots, as PX4 after alignment)."""
        pos, vel = x[0:3].tolist(), x[6:9].tolist()
        self.filter.reset(pos, vel, x[3:6].tolist())
        self.filter.fuse_gps(pos, vel, (0.01,) * 3, (0.01,) * 3)  # the fix it aligned on: GPS is there at once
        self.state = x.copy()
        self._aiding_s = -math.inf
        self._prev = None

    def step(self, ap: Autopilot, dt_s: float, gps_on: bool) -> None:
        """Read the sensors at the vehicle's true state, predict with the IMU, fuse what is due.

        The IMU reports the period's mean body rate and mean specific force (the delta angle and delta
        velocity a real IMU integrates, as rates), not a point sample at its end: the filter integrates
        over the period."""
        t = ap.t_s
        x, prev = ap.flight.x, self._prev
        aiding = t - self._aiding_s >= 1.0 / AIDING_HZ - 1e-9
        truth = sensors.read(ap) if aiding or prev is None else None  # the baro and magnetometer's truth
        if prev is not None and dt_s > 0.0 and not ap.flight.on_ground and ap.crashed is None:
            imu = self.sensors.imu_of(t, _mean_specific_force(prev, x, dt_s, ap.model.vehicle.gravity_m_s2),
                                      _mean(prev, x, 9), dt_s)
        else:
            imu = self.sensors.imu(truth or sensors.read(ap), dt_s)
        self._prev = x
        self.imu = imu
        est = self.filter
        est.predict(imu.gyro_rad_s, imu.accel_m_s2, dt_s)
        fix = self.sensors.gps(t, (float(x[0]), float(x[1]), float(x[2])), (float(x[6]), float(x[7]), float(x[8])))
        if fix is not None and gps_on:
            self.gps = fix
            h, v, s = max(fix.h_acc_m, 0.01) ** 2, max(fix.v_acc_m, 0.01) ** 2, max(fix.s_acc_m_s, 0.01) ** 2
            est.fuse_gps(fix.pos_ned_m, fix.vel_ned_m_s, (h, h, v), (s, s, s))
        elif not gps_on:
            self.gps = None
        if aiding:
            assert truth is not None
            since = t - self._aiding_s  # the baro drifts over the time since its last reading
            self._aiding_s = t
            baro = self.baro = self.sensors.baro(truth, since if math.isfinite(since) else dt_s)
            est.fuse_baro(baro.baro_alt_m, max(self.noise.baro_rnd, 0.01) ** 2)
            mag = self.mag = self.sensors.mag(truth)
            est.fuse_mag(mag.mag_gauss, sensors.MAG_NED_GAUSS, max(self.noise.mag_rnd / 1000.0, 1e-3) ** 2)
        self.state = np.array([*est.position_ned, *est.euler, *est.velocity_ned, *est.body_rates])

    @property
    def health(self) -> EstimatorHealth:
        """The filter's health now (read when asked: the failsafe at 10 Hz, telemetry, logs)."""
        return self.filter.health


def _mean(a: FloatArray, b: FloatArray, at: int) -> tuple[float, float, float]:
    return (0.5 * (float(a[at]) + float(b[at])), 0.5 * (float(a[at + 1]) + float(b[at + 1])),
            0.5 * (float(a[at + 2]) + float(b[at + 2])))


def _mean_specific_force(a: FloatArray, b: FloatArray, dt_s: float, g: float) -> tuple[float, float, float]:
    """R_mid^T ((v_b - v_a) / dt - g): the mean specific force over the period, in the mid-period body frame."""
    acc = ((b[6] - a[6]) / dt_s, (b[7] - a[7]) / dt_s, (b[8] - a[8]) / dt_s - g)
    roll, pitch, yaw = _mean(a, b, 3)
    yaw = float(a[5]) + 0.5 * math.remainder(float(b[5]) - float(a[5]), 2 * math.pi)
    return sensors.ned_to_body(roll, pitch, yaw, acc)
