"""Seeded sensor noise: what a real IMU, barometer, magnetometer and GPS read, given the truth.

The truth comes from :mod:`mavquad.sensors` (one :class:`~mavquad.sensors.SensorSample` per tick)
and from the true position and velocity; :class:`NoisySensors` adds the errors of real sensors and
returns frozen samples in SI units. Parameter names are ArduPilot SITL's where it has one (``SIM_``),
defaults are PX4 SITL's sensors (docs/realism.md, "Sensors", gives every number and its source).

- IMU: per axis, reading = truth + bias + white noise; the bias starts at ``SIM_*_BIAS_*`` and
  walks (a Wiener process: its variance grows by ``RWALK^2 dt`` per step).
- Barometer: altitude error = white noise + a drift growing at ``SIM_BARO_DRIFT``; the pressure is
  the ISA pressure at the erroneous altitude.
- Magnetometer: white noise on the truth field. The field (and so the declination) is the truth
  stage's fixed WMM vector for PX4 SITL's home, so that truth, noisy sensor and estimator agree.
- GPS: fixes at ``SIM_GPS1_HZ``, each measured when due and delivered ``SIM_GPS1_LAG_MS`` later;
  position = truth + white noise + a first-order Gauss-Markov error, velocity = truth + white noise.

Reproducibility: all randomness comes from one ``numpy`` Generator seeded with ``seed``, so the
same seed and the same call sequence give the same readings, bit for bit. Normals are drawn in
blocks of :data:`BLOCK` and handed out as plain floats (a call costs a few microseconds).
:meth:`NoiseParams.off` gives exact sensors: every reading is the truth itself and no randomness
is used.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from mavquad.geo import GeoOrigin
from mavquad.sensors import SensorSample, isa_pressure_pa

__all__ = ["BLOCK", "BaroSample", "GpsSample", "ImuSample", "MagSample", "NoiseParams", "NoisySensors"]

BLOCK = 256  # normals drawn from the generator at a time
Vec3 = tuple[float, float, float]

# GPS constants (PX4's sensor_gps_sim): the vertical Gauss-Markov error is 1.5x the horizontal one;
# fix reported with at least 4 satellites, with these dilutions of precision
GPS_GM_VERTICAL = 1.5
GPS_MIN_SATS = 4
GPS_FIX_3D, GPS_NO_FIX = 3, 1  # MAVLink GPS_FIX_TYPE
GPS_DOP = (0.7, 1.1)  # HDOP, VDOP with a fix
GPS_NO_FIX_DOP = 100.0  # HDOP, VDOP and accuracies (m, m/s) without one
_EPS_S = 1e-9  # schedule tolerance: simulated time accumulated in floats


def _param(name: str, default: float, unit: str, *, signed: bool = False, positive: bool = False) -> Any:
    """A NoiseParams field: its parameter name, unit and sign rule ride in the metadata."""
    return field(default=default, metadata={"param": name, "unit": unit, "signed": signed, "positive": positive})


@dataclass(frozen=True, slots=True)
class NoiseParams:
    """The sensor error model; every field is the parameter named in its metadata (units there too)."""

    acc_rnd: float = _param("SIM_ACC1_RND", 0.063, "m/s^2")  # white noise, std of each sample
    gyr_rnd: float = _param("SIM_GYR1_RND", 0.31, "deg/s")  # white noise, std of each sample
    acc_bias_x: float = _param("SIM_ACC1_BIAS_X", 0.0, "m/s^2", signed=True)  # initial bias
    acc_bias_y: float = _param("SIM_ACC1_BIAS_Y", 0.0, "m/s^2", signed=True)
    acc_bias_z: float = _param("SIM_ACC1_BIAS_Z", 0.0, "m/s^2", signed=True)
    gyr_bias_x: float = _param("SIM_GYR1_BIAS_X", 0.0, "rad/s", signed=True)
    gyr_bias_y: float = _param("SIM_GYR1_BIAS_Y", 0.0, "rad/s", signed=True)
    gyr_bias_z: float = _param("SIM_GYR1_BIAS_Z", 0.0, "rad/s", signed=True)
    acc_rwalk: float = _param("SIM_ACC1_RWALK", 0.006, "m/s^3/sqrt(Hz)")  # bias random walk density
    gyr_rwalk: float = _param("SIM_GYR1_RWALK", 3.8785e-5, "rad/s^2/sqrt(Hz)")
    baro_rnd: float = _param("SIM_BARO_RND", 0.087, "m")  # white altitude noise
    baro_drift: float = _param("SIM_BARO_DRIFT", 0.0, "m/s", signed=True)  # altitude drift rate
    mag_rnd: float = _param("SIM_MAG_RND", 20.0, "mGauss")  # white noise per axis
    gps_hz: float = _param("SIM_GPS1_HZ", 5.0, "Hz", positive=True)  # fix rate
    gps_lag_ms: float = _param("SIM_GPS1_LAG_MS", 100.0, "ms")  # measurement to delivery
    gps_numsats: float = _param("SIM_GPS1_NUMSATS", 10.0, "")  # satellites used; < 4: no fix
    gps_hnse: float = _param("SIM_GPS1_HNSE", 0.2, "m")  # white horizontal position noise per axis
    gps_noise: float = _param("SIM_GPS1_NOISE", 0.5, "m")  # white vertical position noise
    gps_vnse: float = _param("SIM_GPS1_VNSE", 0.1, "m/s")  # white velocity noise per axis
    gps_gm_sd: float = _param("SIM_GPS1_GM_SD", 0.025, "m")  # correlated horizontal error, stationary std
    gps_gm_tau: float = _param("SIM_GPS1_GM_TAU", 0.46, "s", positive=True)  # its correlation time

    def __post_init__(self) -> None:
        for f in fields(self):
            value, meta = getattr(self, f.name), f.metadata
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"{meta['param']}: {value!r} is not a finite number")
            if meta["positive"] and value <= 0:
                raise ValueError(f"{meta['param']}: {value} must be positive")
            if not meta["signed"] and value < 0:
                raise ValueError(f"{meta['param']}: {value} must not be negative")
        if self.gps_numsats != int(self.gps_numsats):
            raise ValueError(f"SIM_GPS1_NUMSATS: {self.gps_numsats} is not a whole number")

    @classmethod
    def off(cls) -> NoiseParams:
        """Exact sensors: no noise, bias, drift or lag (fixes still come at SIM_GPS1_HZ)."""
        return cls(**{f.name: 0.0 for f in fields(cls) if not f.metadata["positive"] and f.name != "gps_numsats"})

    @classmethod
    def from_values(cls, values: Mapping[str, float]) -> NoiseParams:
        """The model the parameters in ``values`` (name -> value) describe; absent ones keep their defaults."""
        return cls(**{f.name: float(values[f.metadata["param"]]) for f in fields(cls) if f.metadata["param"] in values})

    @classmethod
    def param_names(cls) -> tuple[str, ...]:
        """The parameter names, in field order."""
        return tuple(f.metadata["param"] for f in fields(cls))


@dataclass(frozen=True, slots=True)
class ImuSample:
    """Accelerometer and gyroscope readings, body FRD."""

    t_s: float
    accel_m_s2: Vec3  # specific force
    gyro_rad_s: Vec3


@dataclass(frozen=True, slots=True)
class BaroSample:
    t_s: float
    pressure_pa: float
    temperature_c: float
    baro_alt_m: float  # pressure altitude AMSL of ``pressure_pa``


@dataclass(frozen=True, slots=True)
class MagSample:
    t_s: float
    mag_gauss: Vec3  # body FRD


@dataclass(frozen=True, slots=True)
class GpsSample:
    """One fix, as measured at ``t_s`` (it is delivered SIM_GPS1_LAG_MS later)."""

    t_s: float
    pos_ned_m: Vec3  # from home
    vel_ned_m_s: Vec3
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL
    fix_type: int  # MAVLink GPS_FIX_TYPE: 3 (3D) or 1 (no fix)
    satellites: int
    hdop: float
    vdop: float
    h_acc_m: float  # 1-sigma per horizontal axis of the configured error
    v_acc_m: float
    s_acc_m_s: float


class NoisySensors:
    """The sensors of one vehicle: call each stage with the truth, in the same order for the same readings."""

    def __init__(self, params: NoiseParams, seed: int, home: GeoOrigin) -> None:
        p = self.params = params
        self.home = home
        self._rng = np.random.default_rng(seed)
        self._buf: list[float] = []
        self._i = 0
        # IMU: biases walk from their initial values; sqrt(dt) is cached for the usual constant step
        self._acc_bias = [p.acc_bias_x, p.acc_bias_y, p.acc_bias_z]
        self._gyr_bias = [p.gyr_bias_x, p.gyr_bias_y, p.gyr_bias_z]
        self._gyr_sd = math.radians(p.gyr_rnd)
        self._imu_exact = not any((p.acc_rnd, p.gyr_rnd, p.acc_rwalk, p.gyr_rwalk, *self._acc_bias, *self._gyr_bias))
        self._dt = math.nan
        self._acc_step = self._gyr_step = 0.0
        # barometer, magnetometer
        self._baro_drift_m = 0.0
        self._baro_exact = p.baro_rnd == 0.0 and p.baro_drift == 0.0
        self._mag_sd = p.mag_rnd / 1000.0
        # GPS: fix k is due at k / hz; measured fixes wait in _pending for their lag
        self._gps_period = 1.0 / p.gps_hz
        self._gps_lag = p.gps_lag_ms / 1000.0
        self._next_fix = 0
        self._next_fix_s = 0.0
        self._pending: deque[GpsSample] = deque()
        self._gm = [0.0, 0.0, 0.0]
        self._gm_t: float | None = None
        self._gps_exact = not any((p.gps_hnse, p.gps_noise, p.gps_vnse, p.gps_gm_sd))
        self._gm_sd = (p.gps_gm_sd, p.gps_gm_sd, GPS_GM_VERTICAL * p.gps_gm_sd)
        self._gps_quality = self._quality()

    # ------------------------------------------------------------------ randomness
    def _normals(self, n: int) -> list[float]:
        """The next ``n`` standard normals of the stream (n <= BLOCK)."""
        i = self._i
        if i + n > len(self._buf):
            self._buf = self._rng.standard_normal(BLOCK).tolist()
            i = 0
        self._i = i + n
        return self._buf[i:i + n]

    # ------------------------------------------------------------------ stages
    @property
    def accel_bias(self) -> Vec3:
        """The accelerometer's bias now, m/s^2 (the truth an estimator tries to find)."""
        b = self._acc_bias
        return b[0], b[1], b[2]

    @property
    def gyro_bias(self) -> Vec3:
        """The gyroscope's bias now, rad/s."""
        b = self._gyr_bias
        return b[0], b[1], b[2]

    @property
    def baro_drift_m(self) -> float:
        """The barometer's accumulated drift, m."""
        return self._baro_drift_m

    def imu(self, truth: SensorSample, dt_s: float) -> ImuSample:
        """Accelerometer and gyroscope ``dt_s`` after the previous call (the biases walk over it)."""
        return self.imu_of(truth.t_s, truth.accel_m_s2, truth.gyro_rad_s, dt_s)

    def imu_of(self, t_s: float, accel: Vec3, gyro: Vec3, dt_s: float) -> ImuSample:
        """:meth:`imu` for a true specific force and body rate given directly (e.g. a period's means)."""
        if self._imu_exact:
            return ImuSample(t_s, accel, gyro)
        if dt_s != self._dt:
            root = math.sqrt(dt_s)
            self._dt, self._acc_step, self._gyr_step = dt_s, self.params.acc_rwalk * root, self.params.gyr_rwalk * root
        n = self._normals(12)
        ab, gb, ka, kg = self._acc_bias, self._gyr_bias, self._acc_step, self._gyr_step
        ab[0] += ka * n[6]
        ab[1] += ka * n[7]
        ab[2] += ka * n[8]
        gb[0] += kg * n[9]
        gb[1] += kg * n[10]
        gb[2] += kg * n[11]
        a, g, sa, sg = accel, gyro, self.params.acc_rnd, self._gyr_sd
        return ImuSample(t_s, (a[0] + ab[0] + sa * n[0], a[1] + ab[1] + sa * n[1], a[2] + ab[2] + sa * n[2]),
                         (g[0] + gb[0] + sg * n[3], g[1] + gb[1] + sg * n[4], g[2] + gb[2] + sg * n[5]))

    def baro(self, truth: SensorSample, dt_s: float) -> BaroSample:
        """Barometer ``dt_s`` after the previous call (the drift grows over it)."""
        if self._baro_exact:
            return BaroSample(truth.t_s, truth.pressure_pa, truth.temperature_c, truth.baro_alt_m)
        self._baro_drift_m += self.params.baro_drift * dt_s
        alt = truth.baro_alt_m + self._baro_drift_m + self.params.baro_rnd * self._normals(1)[0]
        return BaroSample(truth.t_s, isa_pressure_pa(alt), truth.temperature_c, alt)

    def mag(self, truth: SensorSample) -> MagSample:
        """Magnetometer: the truth field plus white noise."""
        b, s = truth.mag_gauss, self._mag_sd
        if s == 0.0:
            return MagSample(truth.t_s, b)
        n = self._normals(3)
        return MagSample(truth.t_s, (b[0] + s * n[0], b[1] + s * n[1], b[2] + s * n[2]))

    def gps(self, t_s: float, pos_ned_true: Vec3, vel_ned_true: Vec3) -> GpsSample | None:
        """The fix delivered now, if one is: call every tick with the truth; measures when a fix is due."""
        if t_s >= self._next_fix_s - _EPS_S:
            self._pending.append(self._measure(t_s, pos_ned_true, vel_ned_true))
            self._next_fix = max(self._next_fix + 1, math.floor((t_s + _EPS_S) / self._gps_period) + 1)
            self._next_fix_s = self._next_fix * self._gps_period
        pending = self._pending
        if not pending or t_s < pending[0].t_s + self._gps_lag - _EPS_S:
            return None
        fix = pending.popleft()
        while pending and t_s >= pending[0].t_s + self._gps_lag - _EPS_S:  # a long step: the newest due fix
            fix = pending.popleft()
        return fix

    # ------------------------------------------------------------------ GPS internals
    def _quality(self) -> tuple[int, int, float, float, float, float, float]:
        """fix type, satellites, HDOP, VDOP and the 1-sigma accuracies the configured errors give."""
        p = self.params
        sats = int(p.gps_numsats)
        if sats < GPS_MIN_SATS:
            return GPS_NO_FIX, sats, GPS_NO_FIX_DOP, GPS_NO_FIX_DOP, GPS_NO_FIX_DOP, GPS_NO_FIX_DOP, GPS_NO_FIX_DOP
        return (GPS_FIX_3D, sats, *GPS_DOP, math.hypot(p.gps_hnse, self._gm_sd[0]),
                math.hypot(p.gps_noise, self._gm_sd[2]), p.gps_vnse)

    def _measure(self, t_s: float, pos: Vec3, vel: Vec3) -> GpsSample:
        if self._gps_exact:
            pn, pe, pd = float(pos[0]), float(pos[1]), float(pos[2])
            v = (float(vel[0]), float(vel[1]), float(vel[2]))
        else:
            p, n, gm, sd = self.params, self._normals(9), self._gm, self._gm_sd
            # Gauss-Markov: exact discretisation over the time since the last fix; the first starts stationary
            a = 0.0 if self._gm_t is None else math.exp(-(t_s - self._gm_t) / p.gps_gm_tau)
            c = math.sqrt(1.0 - a * a)
            for i in range(3):
                gm[i] = a * gm[i] + c * sd[i] * n[6 + i]
            self._gm_t = t_s
            pn = pos[0] + p.gps_hnse * n[0] + gm[0]
            pe = pos[1] + p.gps_hnse * n[1] + gm[1]
            pd = pos[2] + p.gps_noise * n[2] + gm[2]
            v = (vel[0] + p.gps_vnse * n[3], vel[1] + p.gps_vnse * n[4], vel[2] + p.gps_vnse * n[5])
        lat, lon = self.home.to_global(pn, pe)
        fix, sats, hdop, vdop, h_acc, v_acc, s_acc = self._gps_quality
        return GpsSample(t_s, (pn, pe, pd), v, lat, lon, self.home.alt_m - pd, fix, sats, hdop, vdop, h_acc, v_acc,
                         s_acc)
