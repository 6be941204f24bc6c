"""The vehicles the view shows: per-system state, kept by a source, and the JSON snapshot the page draws.

Positions are local NED metres (the vehicle's LOCAL_POSITION_NED frame, origin at home for PX4 and
mavquad); mission, fence and rally items are kept as the vehicle sent them (lat/lon) and placed in
that frame against home when a snapshot is taken, so the order in which home and items arrive does
not matter. Times are the source's clock (wall seconds live, log seconds in a replay).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass, field

from mavquad.geo import GeoOrigin

__all__ = ["LOST_AFTER_S", "Fleet", "Item", "VehicleState"]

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
    trail: deque[tuple[float, float, float]] = field(default_factory=lambda: deque(maxlen=TRAIL_POINTS))
    trail_count: int = 0  # points ever appended: lets a client ask only for the new ones
    extra: dict[str, object] = field(default_factory=dict)  # what only a simulator knows (truth, model)

    def move_to(self, ned: tuple[float, float, float]) -> None:
        """The new position, and a trail point when it moved far enough from the last one."""
        self.ned = ned
        if not self.trail or math.dist(self.trail[-1], ned) >= TRAIL_STEP_M:
            self.trail.append(ned)
            self.trail_count += 1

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

    def snapshot(self, now_s: float, trail_from: int) -> dict[str, object]:
        """This vehicle as JSON-ready data; the trail from point number ``trail_from`` on."""
        new = min(self.trail_count - trail_from, len(self.trail))
        trail = list(self.trail)[len(self.trail) - new:] if new > 0 else []
        mission = []
        for it in self.items[0]:
            mission.append({"seq": it.seq, "cmd": it.command, "ned": _r(self.place(it)),
                            "reached": it.seq in self.reached})
        return {
            "sysid": self.sysid, "lost": now_s - self.last_seen_s > LOST_AFTER_S,
            "silent_s": round(max(0.0, now_s - self.last_seen_s), 1), "t_boot_s": round(self.t_boot_s, 2),
            "ned": _r(self.ned), "vel_ned": _r(self.vel_ned), "att": _r(self.attitude, 4),
            "rotors": _r(self.rotors, 3), "mode": self.mode, "armed": self.armed, "landed": self.landed,
            "autopilot": self.autopilot, "battery_pct": self.battery_pct, "battery_v": self.battery_v,
            "gps_fix": self.gps_fix, "gps_sats": self.gps_sats, "home_ned": _r(self.home_ned),
            "home_geo": None if self.home_geo is None else [self.home_geo.lat_deg, self.home_geo.lon_deg,
                                                          self.home_geo.alt_m],
            "mission": mission, "mission_seq": self.mission_seq, "mission_total": self.mission_total,
            "mission_state": self.mission_state, "fence": self._fence(), "rally": self._rally(),
            "texts": [{"t": round(t, 1), "severity": s, "text": x} for t, s, x in self.texts],
            "trail_count": self.trail_count, "trail": [_r(p) for p in trail], "extra": self.extra,
        }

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

    def snapshot(self, now_s: float, sent: dict[int, int]) -> dict[str, object]:
        """All vehicles; ``sent`` (sysid -> trail points the client has) is updated in place."""
        out = []
        for sysid in sorted(self.vehicles):
            v = self.vehicles[sysid]
            have = sent.get(sysid, 0)
            if have > v.trail_count or v.trail_count - have > len(v.trail):
                have = v.trail_count - len(v.trail)  # the client's copy is older than what is kept: resend all
            snap = v.snapshot(now_s, have)
            snap["trail_from"] = have
            sent[sysid] = v.trail_count
            out.append(snap)
        return {"epoch": self.epoch, "vehicles": out}


def _r(values: tuple[float, ...] | None, digits: int = 3) -> list[float] | None:
    """Rounded for the wire (mm and mrad are plenty for a picture); NaN/inf become None (JSON has neither)."""
    if values is None:
        return None
    return [round(v, digits) if math.isfinite(v) else None for v in values]  # type: ignore[misc]
