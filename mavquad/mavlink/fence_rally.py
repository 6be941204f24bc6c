"""Fence and rally uploads (MAV_MISSION_TYPE_FENCE, _RALLY): item rules and what a complete upload installs.

Used by the one mission state machine in :mod:`mavquad.mavlink.mission`: a builder takes the items
one at a time (``add`` answers None or the MAV_MISSION_* code that ends the upload), checks the
whole list once the last item is in (``finish``) and, only then, installs the result on the
autopilot (``commit``). Fence items: polygon vertices (param1 = the polygon's vertex count, the
same on each of its consecutive vertices, >= 3), circles (param1 = radius > 0, m) and return
points (stored and served back, not used: PX4 too). Rally items: MAV_CMD_NAV_RALLY_POINT.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from mavquad.autopilot.geofence import FenceCircle, FencePolygon, Geofence, RallyPoint
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.mission_items import RawItem, param_error, position_error

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["FenceBuilder", "RallyBuilder"]

MAX_VERTICES = 500  # per polygon; far above what QGroundControl draws
_POLYGON = {m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: True, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: False}
_CIRCLE = {m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: True, m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: False}
_FENCE_COMMANDS = {*_POLYGON, *_CIRCLE, m.MAV_CMD_NAV_FENCE_RETURN_POINT}


def _checked(raw: RawItem, allowed: set[int] | dict[int, bool]) -> int | None:
    if raw.command not in allowed:
        return m.MAV_MISSION_UNSUPPORTED
    return param_error(raw) or position_error(raw)


class FenceBuilder:
    """Polygons and circles of one fence upload; installs ``ap.geofence``."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self._polygons: list[FencePolygon] = []
        self._circles: list[FenceCircle] = []
        self._vertices: list[tuple[float, float]] = []
        self._open: tuple[int, int] | None = None  # (command, vertex count) of the polygon being received

    def add(self, raw: RawItem) -> int | None:
        err = _checked(raw, _FENCE_COMMANDS)
        if err is not None:
            return err
        ne = self.srv.ap.home.to_local(raw.x * 1e-7, raw.y * 1e-7)
        if raw.command in _POLYGON:
            return self._add_vertex(raw, ne)
        if self._open is not None:  # the previous polygon ended before its vertex count
            return m.MAV_MISSION_INVALID_PARAM1
        if raw.command in _CIRCLE:
            if not (math.isfinite(raw.p1) and 0.0 < raw.p1 <= 1e6):
                return m.MAV_MISSION_INVALID_PARAM1
            self._circles.append(FenceCircle(ne, raw.p1, _CIRCLE[raw.command]))
        return None

    def _add_vertex(self, raw: RawItem, ne: tuple[float, float]) -> int | None:
        count = raw.p1
        if not (math.isfinite(count) and count == int(count) and 3 <= count <= MAX_VERTICES):
            return m.MAV_MISSION_INVALID_PARAM1
        key = (raw.command, int(count))
        if self._open is not None and self._open != key:
            return m.MAV_MISSION_INVALID_PARAM1  # vertex count or kind changed inside a polygon
        self._open = key
        self._vertices.append(ne)
        if len(self._vertices) == key[1]:
            self._polygons.append(FencePolygon(tuple(self._vertices), _POLYGON[raw.command]))
            self._vertices, self._open = [], None
        return None

    def finish(self) -> int | None:
        return m.MAV_MISSION_INVALID_PARAM1 if self._open is not None else None

    def commit(self) -> None:
        """Install the fence; as PX4, a zone that excludes home, or (flying, GF_ACTION > 0) the vehicle, is dropped."""
        ap = self.srv.ap
        x = ap.x
        flying = ap.in_air and ap.values["GF_ACTION"] != 0

        def keep(zone: FencePolygon | FenceCircle) -> bool:
            if zone.covers(0.0, 0.0) != zone.inclusion:
                self.srv.statustext("Geofence invalid, doesn't contain Home position", "critical")
                return False
            if flying and zone.covers(x[0], x[1]) != zone.inclusion:
                self.srv.statustext("Geofence invalid, doesn't contain current vehicle position", "critical")
                return False
            return True

        ap.geofence = Geofence(tuple(p for p in self._polygons if keep(p)), tuple(c for c in self._circles if keep(c)))
        fence = ap.geofence
        self.srv.statustext(f"Geofence: {len(fence.polygons)} polygons, {len(fence.circles)} circles")


class RallyBuilder:
    """Rally points of one rally upload; installs ``ap.rally``."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self._points: list[RallyPoint] = []

    def add(self, raw: RawItem) -> int | None:
        err = _checked(raw, {m.MAV_CMD_NAV_RALLY_POINT})
        if err is not None:
            return err
        home = self.srv.ap.home
        north, east = home.to_local(raw.x * 1e-7, raw.y * 1e-7)
        self._points.append(RallyPoint((north, east, -raw.up_m(home.alt_m))))
        return None

    def finish(self) -> int | None:
        return None

    def commit(self) -> None:
        self.srv.ap.rally = tuple(self._points)
        self.srv.statustext(f"Rally points: {len(self._points)}")
