"""Truth sensors: what an ideal IMU, magnetometer, barometer and downward rangefinder would read.

Each reading follows from the vehicle's true state, so these are the clean inputs that noisy sensor
models and an estimator can be built on later. :func:`read` returns one frozen
:class:`SensorSample` per simulation tick: it is computed lazily, on the first request in a tick,
and shared by every message built in that tick. No MAVLink here (``mavquad.mavlink.sensor_telemetry``
encodes the samples); see ``docs/telemetry.md`` for the models and their constants.

- Accelerometer: specific force in body FRD, ``R^T (a - g)``, with ``a`` the CoG acceleration (NED)
  from the model's derivative at the current state and held rotor speeds; on the ground the ground
  holds the vehicle (a = 0, also after a crash, which stops it), so a level vehicle reads (0, 0, -g).
- Gyroscope: the body rates (no Earth rotation, no bias).
- Magnetometer: a constant Earth field for the home location (Zurich, PX4 SITL's home), rotated into
  the body frame.
- Barometer: the ISA troposphere (ICAO Doc 7488) at the vehicle's altitude AMSL.
- Rangefinder: pointing along body +z, over flat ground at z = 0 (NED), reads the slant range
  height / (cos roll cos pitch), as PX4's simulated distance sensor (``SensorSimManager``).
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mavquad.state import FloatArray

if TYPE_CHECKING:
    from mavquad.autopilot.vehicle import Autopilot

__all__ = ["MAG_NED_GAUSS", "RANGE_MAX_M", "RANGE_MIN_M", "SensorSample", "isa_pressure_pa", "isa_temperature_k",
           "ned_to_body", "pressure_altitude_m", "range_m", "read"]

# ISA troposphere (ICAO Doc 7488), valid to 11 km
ISA_P0_PA = 101_325.0  # sea-level pressure
ISA_T0_K = 288.15  # sea-level temperature
ISA_LAPSE_K_M = 0.0065  # temperature lapse rate
ISA_G0_M_S2 = 9.80665  # standard gravity
ISA_R_J_KG_K = 287.052_87  # specific gas constant of dry air
_ISA_EXP = ISA_G0_M_S2 / (ISA_R_J_KG_K * ISA_LAPSE_K_M)  # 5.25588
KELVIN_C = 273.15

# Earth field at PX4 SITL's home (47.398 N, 8.546 E), WMM2025 rounded: 0.482 G, declination +3.3 deg
# (east), inclination 63.5 deg (down). One vector for the whole flight: a few km change it by < 0.1 %.
MAG_STRENGTH_GAUSS = 0.482
MAG_DECLINATION_DEG = 3.3
MAG_INCLINATION_DEG = 63.5


def _mag_ned() -> tuple[float, float, float]:
    dec, inc = math.radians(MAG_DECLINATION_DEG), math.radians(MAG_INCLINATION_DEG)
    h = MAG_STRENGTH_GAUSS * math.cos(inc)
    return h * math.cos(dec), h * math.sin(dec), MAG_STRENGTH_GAUSS * math.sin(inc)


MAG_NED_GAUSS = _mag_ned()

# Rangefinder: PX4's simulated distance sensor defaults (SIH_DISTSNSR_MIN, SIH_DISTSNSR_MAX)
RANGE_MIN_M = 0.0
RANGE_MAX_M = 100.0


@dataclass(frozen=True, slots=True)
class SensorSample:
    """One tick's truth readings, SI units, body FRD axes."""

    t_s: float  # simulated time of the sample
    accel_m_s2: tuple[float, float, float]  # specific force
    gyro_rad_s: tuple[float, float, float]  # body rates
    mag_gauss: tuple[float, float, float]  # Earth field in the body frame
    pressure_pa: float  # static pressure
    temperature_c: float  # static air temperature
    baro_alt_m: float  # pressure altitude AMSL (standard sea-level pressure)
    range_m: float  # rangefinder slant range; inf when nothing is within RANGE_MIN_M..RANGE_MAX_M


def isa_temperature_k(alt_amsl_m: float) -> float:
    """ISA static temperature at ``alt_amsl_m`` (K)."""
    return ISA_T0_K - ISA_LAPSE_K_M * alt_amsl_m


def isa_pressure_pa(alt_amsl_m: float) -> float:
    """ISA static pressure at ``alt_amsl_m`` (Pa): 101325 at 0 m, 89874.6 at 1000 m."""
    return ISA_P0_PA * (isa_temperature_k(alt_amsl_m) / ISA_T0_K) ** _ISA_EXP


def pressure_altitude_m(pressure_pa: float) -> float:
    """The ISA altitude (m AMSL) where the static pressure is ``pressure_pa``; inverse of :func:`isa_pressure_pa`."""
    return ISA_T0_K / ISA_LAPSE_K_M * (1.0 - (pressure_pa / ISA_P0_PA) ** (1.0 / _ISA_EXP))


def range_m(height_m: float, cos_tilt: float) -> float:
    """Slant range along body +z to flat ground ``height_m`` below; ``cos_tilt`` = cos roll cos pitch.

    inf (no return) when the beam does not point at the ground or the range is outside
    RANGE_MIN_M..RANGE_MAX_M.
    """
    if cos_tilt <= 0.0:
        return math.inf
    r = height_m / cos_tilt
    return r if RANGE_MIN_M <= r <= RANGE_MAX_M else math.inf


def ned_to_body(phi: float, the: float, psi: float, v: tuple[float, float, float]) -> tuple[float, float, float]:
    """R^T v for the ZYX Euler angles: a NED vector in body FRD axes."""
    cf, sf = math.cos(phi), math.sin(phi)
    ct, st = math.cos(the), math.sin(the)
    cp, sp = math.cos(psi), math.sin(psi)
    n, e, d = v
    h = cp * n + sp * e  # heading frame: yaw removed
    y = -sp * n + cp * e
    fwd = ct * h - st * d
    down_t = st * h + ct * d  # after pitch
    return fwd, cf * y + sf * down_t, -sf * y + cf * down_t


def _sample(ap: Autopilot) -> SensorSample:
    x = ap.flight.x  # the truth: these are the sensors' inputs, not what the estimator made of them
    phi, the, psi = float(x[3]), float(x[4]), float(x[5])
    g = ap.model.vehicle.gravity_m_s2
    if ap.flight.on_ground or ap.crashed is not None:  # held by the ground, or stopped where it crashed
        a = (0.0, 0.0, 0.0)
    else:
        xd = ap.model.derivative(x, ap.flight.w)
        a = (float(xd[6]), float(xd[7]), float(xd[8]))
    alt = ap.home.alt_m - float(x[2])
    pressure = isa_pressure_pa(alt)
    return SensorSample(
        t_s=ap.t_s,
        accel_m_s2=ned_to_body(phi, the, psi, (a[0], a[1], a[2] - g)),
        gyro_rad_s=(float(x[9]), float(x[10]), float(x[11])),
        mag_gauss=ned_to_body(phi, the, psi, MAG_NED_GAUSS),
        pressure_pa=pressure,
        temperature_c=isa_temperature_k(alt) - KELVIN_C,
        baro_alt_m=pressure_altitude_m(pressure),
        range_m=range_m(-float(x[2]), math.cos(phi) * math.cos(the)),
    )


# per autopilot: (t_s, state array, rotor array) the sample was taken at, and the sample
_CACHE: weakref.WeakKeyDictionary[Autopilot, tuple[float, FloatArray, FloatArray, SensorSample]] = (
    weakref.WeakKeyDictionary())


def read(ap: Autopilot) -> SensorSample:
    """The truth sensors of ``ap`` now; computed at most once per tick (cached on time and state)."""
    hit = _CACHE.get(ap)
    x, w = ap.flight.x, ap.flight.w
    if hit is not None and hit[0] == ap.t_s and hit[1] is x and hit[2] is w:
        return hit[3]
    sample = _sample(ap)
    _CACHE[ap] = (ap.t_s, x, w, sample)
    return sample
