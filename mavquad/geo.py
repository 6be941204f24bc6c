"""Local NED metres <-> WGS-84 latitude/longitude around a home point.

The local frame is the plane tangent to the WGS-84 ellipsoid at home (North, East, Down), the
frame QGroundControl, MAVSDK users and pymap3d convert with, so lat/lon from the vehicle and from
ground-station geodesy agree to well under a millimetre. (PX4's spherical projection, radius
6371 km, would be 0.15 % off in scale: 9 mm at 6 m, 1.5 m at 1 km.) Exact ENU <-> ECEF <->
geodetic in plain floats, a few microseconds per call, since it runs in the telemetry path;
pymap3d does the same job in ~100 us. Altitude is handled by the caller (AMSL = home - down).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

__all__ = ["WGS84_A_M", "WGS84_F", "GeoOrigin"]

WGS84_A_M = 6_378_137.0
WGS84_F = 1 / 298.257223563
_E2 = WGS84_F * (2 - WGS84_F)


def _ecef(lat: float, lon: float, h: float) -> tuple[float, float, float]:
    """Geodetic (rad, rad, m) -> Earth-centred Earth-fixed (m)."""
    s, c = math.sin(lat), math.cos(lat)
    n = WGS84_A_M / math.sqrt(1 - _E2 * s * s)
    return (n + h) * c * math.cos(lon), (n + h) * c * math.sin(lon), (n * (1 - _E2) + h) * s


def _geodetic(x: float, y: float, z: float) -> tuple[float, float]:
    """ECEF (m) -> geodetic latitude, longitude (rad); fixed-point iteration, converged near the surface."""
    p = math.hypot(x, y)
    lat = math.atan2(z, p * (1 - _E2))
    for _ in range(4):
        s = math.sin(lat)
        n = WGS84_A_M / math.sqrt(1 - _E2 * s * s)
        h = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1 - _E2 * n / (n + h)))
    return lat, math.atan2(y, x)


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """The home point: latitude, longitude (deg) and altitude AMSL (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float
    _origin: tuple[float, float, float] = field(init=False, repr=False, compare=False)
    _axes: tuple[tuple[float, float, float], ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lat, lon = math.radians(self.lat_deg), math.radians(self.lon_deg)
        sf, cf, sl, cl = math.sin(lat), math.cos(lat), math.sin(lon), math.cos(lon)
        object.__setattr__(self, "_origin", _ecef(lat, lon, self.alt_m))
        # ECEF directions of local north and east
        object.__setattr__(self, "_axes", ((-sf * cl, -sf * sl, cf), (-sl, cl, 0.0)))

    def to_global(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Point of the tangent plane (north, east) -> (lat, lon) in degrees."""
        (nx, ny, nz), (ex, ey, ez) = self._axes
        ox, oy, oz = self._origin
        lat, lon = _geodetic(ox + north_m * nx + east_m * ex, oy + north_m * ny + east_m * ey,
                             oz + north_m * nz + east_m * ez)
        return math.degrees(lat), math.degrees(lon)

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(lat, lon) in degrees, at home's altitude -> (north, east) in the tangent plane, m."""
        x, y, z = _ecef(math.radians(lat_deg), math.radians(lon_deg), self.alt_m)
        ox, oy, oz = self._origin
        dx, dy, dz = x - ox, y - oy, z - oz
        (nx, ny, nz), (ex, ey, ez) = self._axes
        return dx * nx + dy * ny + dz * nz, dx * ex + dy * ey + dz * ez
