"""Geofence and rally-point geometry on the local NED frame (pure: no MAVLink, no clock).

A :class:`Geofence` is PX4's: polygons and circles, each an inclusion or an exclusion zone. A
position is inside the fence when it lies inside every inclusion zone and outside every exclusion
zone (PX4 ``Geofence::isInsidePolygonOrCircle``, which ANDs the zones; an empty fence contains
everything). On top of the zones, GF_MAX_HOR_DIST and GF_MAX_VER_DIST limit the distance from home
(m, 0 = off). Rally points are PX4's safe points: RTL may go to the nearest one (RTL_TYPE).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from mavquad.state import FloatArray

__all__ = ["FenceCircle", "FencePolygon", "Geofence", "RallyPoint", "mission_violation", "nearest_rally",
           "rtl_destination"]

NE = tuple[float, float]
NED = tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class FencePolygon:
    """A simple (not self-intersecting) polygon, vertices (north, east) in m, in order, not closed."""

    vertices_ne: tuple[NE, ...]
    inclusion: bool

    def __post_init__(self) -> None:
        if len(self.vertices_ne) < 3:
            raise ValueError(f"a fence polygon needs at least 3 vertices, got {len(self.vertices_ne)}")

    def covers(self, n: float, e: float) -> bool:
        """Whether (n, e) is inside the polygon (even-odd crossing test, as PX4's PNPOLY)."""
        inside = False
        v = self.vertices_ne
        jn, je = v[-1]
        for i_n, i_e in v:
            if (i_e >= e) != (je >= e) and n <= (jn - i_n) * (e - i_e) / (je - i_e) + i_n:
                inside = not inside
            jn, je = i_n, i_e
        return inside


@dataclass(frozen=True, slots=True)
class FenceCircle:
    """A circle, centre (north, east) in m and radius in m (> 0)."""

    center_ne: NE
    radius_m: float
    inclusion: bool

    def __post_init__(self) -> None:
        if not (math.isfinite(self.radius_m) and self.radius_m > 0):
            raise ValueError(f"a fence circle needs a radius > 0, got {self.radius_m}")

    def covers(self, n: float, e: float) -> bool:
        """Whether (n, e) is strictly inside the circle (PX4: d^2 < r^2)."""
        dn, de = n - self.center_ne[0], e - self.center_ne[1]
        return dn * dn + de * de < self.radius_m * self.radius_m


@dataclass(frozen=True, slots=True)
class Geofence:
    """The vehicle's fence: inclusion and exclusion polygons and circles."""

    polygons: tuple[FencePolygon, ...]
    circles: tuple[FenceCircle, ...]

    @property
    def empty(self) -> bool:
        return not self.polygons and not self.circles

    @property
    def zones(self) -> tuple[FencePolygon | FenceCircle, ...]:
        return (*self.polygons, *self.circles)

    @property
    def has_inclusion(self) -> bool:
        return any(z.inclusion for z in self.zones)

    def contains(self, n: float, e: float) -> bool:
        """Inside every inclusion zone and outside every exclusion zone; an empty fence contains everything."""
        return all(zone.covers(n, e) == zone.inclusion for zone in self.zones)

    def breach(self, pos_ned: Sequence[float] | FloatArray, home_alt: float,
               values: Mapping[str, float]) -> str | None:
        """Why ``pos_ned`` breaks the fence, or None when it does not.

        ``pos_ned``: position (m) in the local frame whose origin is home horizontally; ``home_alt``:
        home's height (m, up) in that frame, 0 when home is the origin. ``values``: the parameters,
        GF_MAX_HOR_DIST and GF_MAX_VER_DIST (m from home, 0 = off; absent = off).
        """
        n, e, d = float(pos_ned[0]), float(pos_ned[1]), float(pos_ned[2])
        max_hor = values.get("GF_MAX_HOR_DIST", 0.0)
        if max_hor > 0 and math.hypot(n, e) >= max_hor:
            return f"Geofence: maximum distance from home reached ({max_hor:.0f} m)"
        max_ver = values.get("GF_MAX_VER_DIST", 0.0)
        if max_ver > 0 and -d - home_alt >= max_ver:
            return f"Geofence: maximum altitude above home reached ({max_ver:.0f} m)"
        if not self.contains(n, e):
            return "Geofence: vehicle outside the fence"
        return None


@dataclass(frozen=True, slots=True)
class RallyPoint:
    """A rally (safe) point, (north, east, down) in m in the local frame."""

    ned: NED


def nearest_rally(pos_ned: Sequence[float], rally: Sequence[RallyPoint], home: NED) -> NED:
    """The closest (horizontally) of home and the rally points: RTL_TYPE 0's destination."""
    return _closest(pos_ned, [home, *(r.ned for r in rally)])


def rtl_destination(pos_ned: Sequence[float], rally: Sequence[RallyPoint], home: NED, rtl_type: int) -> NED:
    """Where RTL goes for RTL_TYPE (PX4): 0 and 3 closest of home and rally points, 1 closest rally point
    (home when there is none), 2 home (the mission-path return is not simulated)."""
    if rtl_type in (0, 3):
        return nearest_rally(pos_ned, rally, home)
    if rtl_type == 1 and rally:
        return _closest(pos_ned, [r.ned for r in rally])
    return home


def mission_violation(fence: Geofence, targets: Sequence[tuple[int, NED | None]],
                      values: Mapping[str, float]) -> str | None:
    """PX4's mission feasibility check against the fence: the first (seq, target) outside it, as PX4 words it.

    Targets are mission positions in the local frame (None: the item has no position)."""
    for seq, target in targets:
        if target is not None and fence.breach(target, 0.0, values) is not None:
            return f"Geofence violation for waypoint {seq}"
    return None


def _closest(pos_ned: Sequence[float], points: Sequence[NED]) -> NED:
    n, e = pos_ned[0], pos_ned[1]
    return min(points, key=lambda p: (p[0] - n) ** 2 + (p[1] - e) ** 2)
