"""Local NED metres <-> WGS-84 latitude/longitude around a home point.

The same azimuthal equidistant projection on a sphere of radius 6 371 km that PX4 uses
(``map_projection_project`` / ``reproject``), so positions agree with PX4 SITL to the millimetre
over a mission's few kilometres. Written out (20 lines) rather than taking pymap3d, whose
ellipsoidal geodetic conversions would disagree with PX4 by centimetres at 100 m.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["EARTH_RADIUS_M", "GeoOrigin"]

EARTH_RADIUS_M = 6_371_000.0


@dataclass(frozen=True, slots=True)
class GeoOrigin:
    """The home point: latitude, longitude (deg) and altitude AMSL (m)."""

    lat_deg: float
    lon_deg: float
    alt_m: float

    def to_global(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Local (north, east) -> (lat, lon) in degrees."""
        x, y = north_m / EARTH_RADIUS_M, east_m / EARTH_RADIUS_M
        c = math.hypot(x, y)
        if c < 1e-12:
            return self.lat_deg, self.lon_deg
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        sin_c, cos_c = math.sin(c), math.cos(c)
        lat = math.asin(cos_c * math.sin(lat0) + x * sin_c * math.cos(lat0) / c)
        lon = lon0 + math.atan2(y * sin_c, c * math.cos(lat0) * cos_c - x * math.sin(lat0) * sin_c)
        return math.degrees(lat), (math.degrees(lon) + 180.0) % 360.0 - 180.0

    def to_local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        """(lat, lon) in degrees -> local (north, east) in metres."""
        lat0, lon0 = math.radians(self.lat_deg), math.radians(self.lon_deg)
        lat, dlon = math.radians(lat_deg), math.radians(lon_deg) - lon0
        arg = math.sin(lat0) * math.sin(lat) + math.cos(lat0) * math.cos(lat) * math.cos(dlon)
        c = math.acos(max(-1.0, min(1.0, arg)))
        k = 1.0 if abs(c) < 1e-12 else c / math.sin(c)
        north = k * (math.cos(lat0) * math.sin(lat) - math.sin(lat0) * math.cos(lat) * math.cos(dlon))
        east = k * math.cos(lat) * math.sin(dlon)
        return north * EARTH_RADIUS_M, east * EARTH_RADIUS_M
