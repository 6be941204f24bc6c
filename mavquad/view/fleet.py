"""The vehicles the view shows: per-system state, kept by a source, and the JSON snapshot the page draws.

Positions are local NED metres (the vehicle's LOCAL_POSITION_NED frame, origin at home for PX4 and
mavquad); mission, fence and rally items are kept as the vehicle sent them (lat/lon) and placed in
that frame against home when a snapshot is taken, so the order in which home and items arrive does
not matter. Times are the source's clock (wall seconds live, log seconds in a replay).

Several vehicles each report in their own local frame (a fleet's homes are metres apart), so each
snapshot also gives every vehicle's ``origin_ned``: where its local frame's origin lies in the
view's common frame, the local frame of the reference vehicle (the lowest system id whose
HOME_POSITION is known), from the two homes' latitude, longitude and altitude on the reference
home's tangent plane (:meth:`GeoOrigin.to_local`). The page adds it to everything it draws of that
vehicle; the vehicle's own numbers (its panel, the JSON) stay in its frame.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass, field

from mavquad.geo import GeoOrigin

__all__ = ["LOST_AFTER_S", "Fleet", "Item", "Trail", "Truth", "VehicleState"]

LOST_AFTER_S = 3.0  # a vehicle silent this long is shown as lost (MAVSDK's own liveness timeout)
TRAIL_POINTS = 3000  # trail points kept per vehicle
TRAIL_STEP_M = 0.05  # a new trail point once the vehicle moved this far
TEXTS_KEPT = 8  # last STATUSTEXTs per vehicle

# MAV_CMD numbers the page draws (mavlink common.xml)
NAV_TAKEOFF, NAV_LAND, NAV_RTL = 22, 21, 20
FENCE_POLY_IN, FENCE_POLY_OUT, FENCE_CIRCLE_IN, FENCE_CIRCLE_OUT = 5001, 5002, 5003, 5004
RALLY_POINT = 5100
RELATIVE_FRAMES = {3, 6}  # GLOBAL_RELATIVE_ALT(_INT): altitude above home
LOCAL_FRAMES = {1, 7}  # LOCAL_NED, LOCAL_OFFSET_NED: x, y, z in metres


@dataclass(frozen=True, slots=True)
class Item:
    """One mission, fence or rally item as downloaded (degrees and metres, MAVLink frame)."""

    seq: int
    command: int
    frame: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float


class Trail:
    """A path kept for drawing: a point once the vehicle moved ``TRAIL_STEP_M``, the last ``TRAIL_POINTS`` of them.

    ``count`` (points ever added) lets a client ask only for the points it does not have yet.
    """

    __slots__ = ("count", "points")

    def __init__(self) -> None:
        self.points: deque[tuple[float, float, float]] = deque(maxlen=TRAIL_POINTS)
        self.count = 0

    def __iter__(self) -> Iterator[tuple[float, float, float]]:
        return iter(self.points)

    def __len__(self) -> int:
        return len(self.points)

    def add(self, ned: tuple[float, float, float]) -> None:
        if not self.points or math.dist(self.points[-1], ned) >= TRAIL_STEP_M:
            self.points.append(ned)
            self.count += 1

    def since(self, have: int) -> tuple[int, list[list[float] | None]]:
        """(first point number sent, the points after the client's ``have``); all of them if it has too few."""
        if have > self.count or self.count - have > len(self.points):
            have = self.count - len(self.points)  # the client's copy is older than what is kept: resend all
        new = self.count - have
        return have, [_r(p) for p in reversed(list(itertools.islice(reversed(self.points), new)))]


@dataclass
class Truth:
    """What only the simulator knows beside what the vehicle estimates (``sim --view`` with noisy sensors)."""

    ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw (rad)
    pos_err_m: float = 0.0  # |estimate - truth| of the position
    vel_err_m_s: float = 0.0
    att_err_deg: float = 0.0  # angle of the rotation between the true attitude and the estimated one
    trail: Trail = field(default_factory=Trail)


@dataclass
class VehicleState:
    """What the view knows of one system; each field is the last value reported."""

    sysid: int
    compid: int = 1
    last_seen_s: float = 0.0
    t_boot_s: float = 0.0
    ned: tuple[float, float, float] | None = None
    vel_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    attitude: tuple[float, float, float] = (0.0, 0.0, 0.0)  # roll, pitch, yaw (rad)
    rotors: tuple[float, ...] | None = None  # |ω|/ω_max per rotor, when known
    mode: str = "?"
    armed: bool = False
    flown: bool = False  # armed at some time: once disarmed on the ground again, its flight has ended
    landed: str = "?"
    autopilot: str = "?"
    battery_pct: float | None = None
    battery_v: float | None = None
    gps_fix: int | None = None
    gps_sats: int | None = None
    home_geo: GeoOrigin | None = None
    home_ned: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mission_seq: int | None = None
    mission_total: int | None = None
    mission_state: int | None = None
    reached: set[int] = field(default_factory=set)
    items: dict[int, list[Item]] = field(default_factory=lambda: {0: [], 1: [], 2: []})  # by mission type
    texts: deque[tuple[float, int, str]] = field(default_factory=lambda: deque(maxlen=TEXTS_KEPT))
    trail: Trail = field(default_factory=Trail)
    truth: Truth | None = None  # the true state when it differs from the estimate (sim --view, noisy sensors)
    extra: dict[str, object] = field(default_factory=dict)  # what only a simulator knows (model, rotors, wind)

    def move_to(self, ned: tuple[float, float, float]) -> None:
        """The new position, and a trail point when it moved far enough from the last one."""
        self.ned = ned
        self.trail.add(ned)

    def origin_in(self, ref: VehicleState | None) -> tuple[float, float, float]:
        """Where this vehicle's local frame origin lies in ``ref``'s local frame (0 when either home is unknown)."""
        if ref is None or ref is self or ref.home_geo is None or self.home_geo is None:
            return (0.0, 0.0, 0.0)
        n, e = ref.home_geo.to_local(self.home_geo.lat_deg, self.home_geo.lon_deg)
        up = self.home_geo.alt_m - ref.home_geo.alt_m
        (rn, re, rd), (hn, he, hd) = ref.home_ned, self.home_ned
        return (rn + n - hn, re + e - he, rd - up - hd)

    def place(self, item: Item) -> tuple[float, float, float] | None:
        """An item in the local NED frame, or None when it has no position (or home is not known yet)."""
        if item.frame in LOCAL_FRAMES:
            return (item.lat_deg, item.lon_deg, item.alt_m)
        if self.home_geo is None or (item.lat_deg == 0 and item.lon_deg == 0):
            return None
        if not (math.isfinite(item.lat_deg) and math.isfinite(item.lon_deg) and math.isfinite(item.alt_m)):
            return None
        n, e = self.home_geo.to_local(item.lat_deg, item.lon_deg)
        up = item.alt_m if item.frame in RELATIVE_FRAMES else item.alt_m - self.home_geo.alt_m
        hn, he, hd = self.home_ned
        return (hn + n, he + e, hd - up)

    def snapshot(self, now_s: float, sent: dict[tuple[int, str], int], ref: VehicleState | None) -> dict[str, object]:
        """This vehicle as JSON-ready data, placed by ``ref`` (see the module); ``sent`` holds the trail points
        the client has (by (sysid, trail)) and is updated in place."""
        trail_from, trail = self.trail.since(sent.get((self.sysid, "trail"), 0))
        sent[(self.sysid, "trail")] = self.trail.count
        mission = []
        for it in self.items[0]:
            mission.append({"seq": it.seq, "cmd": it.command, "ned": _r(self.place(it)),
                            "reached": it.seq in self.reached})
        return {
            "sysid": self.sysid, "lost": now_s - self.last_seen_s > LOST_AFTER_S,
            "silent_s": round(max(0.0, now_s - self.last_seen_s), 1), "t_boot_s": round(self.t_boot_s, 2),
            "ned": _r(self.ned), "vel_ned": _r(self.vel_ned), "att": _r(self.attitude, 4),
            "rotors": _r(self.rotors, 3), "mode": self.mode, "armed": self.armed, "landed": self.landed,
            "flight_ended": self.flown and not self.armed and self.landed == "on ground",
            "autopilot": self.autopilot, "battery_pct": self.battery_pct, "battery_v": self.battery_v,
            "gps_fix": self.gps_fix, "gps_sats": self.gps_sats, "home_ned": _r(self.home_ned),
            "home_geo": None if self.home_geo is None else [self.home_geo.lat_deg, self.home_geo.lon_deg,
                                                          self.home_geo.alt_m],
            "mission": mission, "mission_seq": self.mission_seq, "mission_total": self.mission_total,
            "mission_state": self.mission_state, "fence": self._fence(), "rally": self._rally(),
            "texts": [{"t": round(t, 1), "severity": s, "text": x} for t, s, x in self.texts],
            "origin_ned": _r(self.origin_in(ref)), "trail_from": trail_from, "trail_count": self.trail.count,
            "trail": trail, "truth": self._truth(sent), "extra": self.extra,
        }

    def _truth(self, sent: dict[tuple[int, str], int]) -> dict[str, object] | None:
        t = self.truth
        if t is None:
            return None
        trail_from, trail = t.trail.since(sent.get((self.sysid, "truth"), 0))
        sent[(self.sysid, "truth")] = t.trail.count
        return {"ned": _r(t.ned), "att": _r(t.attitude, 4), "pos_err_m": round(t.pos_err_m, 3),
                "vel_err_m_s": round(t.vel_err_m_s, 3), "att_err_deg": round(t.att_err_deg, 2),
                "trail_from": trail_from, "trail_count": t.trail.count, "trail": trail}

    def _fence(self) -> list[dict[str, object]]:
        """Fence polygons (consecutive vertices, param1 = vertex count) and circles (param1 = radius)."""
        shapes: list[dict[str, object]] = []
        items = self.items[1]
        i = 0
        while i < len(items):
            it = items[i]
            if it.command in (FENCE_CIRCLE_IN, FENCE_CIRCLE_OUT):
                shapes.append({"kind": "circle", "inclusion": it.command == FENCE_CIRCLE_IN,
                               "centre": _r(self.place(it)), "radius_m": it.params[0]})
                i += 1
            elif it.command in (FENCE_POLY_IN, FENCE_POLY_OUT):
                n = max(1, int(it.params[0]) if math.isfinite(it.params[0]) else 1)
                vertices = [_r(self.place(v)) for v in items[i:i + n]]
                shapes.append({"kind": "polygon", "inclusion": it.command == FENCE_POLY_IN, "vertices": vertices})
                i += n
            else:
                i += 1
        return shapes

    def _rally(self) -> list[object]:
        return [_r(self.place(it)) for it in self.items[2] if it.command == RALLY_POINT]


class Fleet:
    """Every system seen, by system id; ``epoch`` changes when the fleet is rebuilt (a replay seek)."""

    def __init__(self) -> None:
        self.vehicles: dict[int, VehicleState] = {}
        self.epoch = 0

    def vehicle(self, sysid: int) -> VehicleState:
        v = self.vehicles.get(sysid)
        if v is None:
            v = self.vehicles[sysid] = VehicleState(sysid)
        return v

    def reset(self) -> None:
        self.vehicles.clear()
        self.epoch += 1

    def reference(self) -> VehicleState | None:
        """The vehicle whose local frame is the view's common frame: the lowest system id with a known home."""
        return next((self.vehicles[s] for s in sorted(self.vehicles) if self.vehicles[s].home_geo is not None), None)

    def snapshot(self, now_s: float, sent: dict[tuple[int, str], int]) -> dict[str, object]:
        """All vehicles; ``sent`` (the trail points the client has) is updated in place."""
        ref = self.reference()
        out = [self.vehicles[sysid].snapshot(now_s, sent, ref) for sysid in sorted(self.vehicles)]
        return {"epoch": self.epoch, "reference": None if ref is None else ref.sysid, "vehicles": out}


def _r(values: tuple[float, ...] | None, digits: int = 3) -> list[float] | None:
    """Rounded for the wire (mm and mrad are plenty for a picture); NaN/inf become None (JSON has neither)."""
    if values is None:
        return None
    return [round(v, digits) if math.isfinite(v) else None for v in values]  # type: ignore[misc]
