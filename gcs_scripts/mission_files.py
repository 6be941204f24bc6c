"""Mission files for ground-station scripts: QGroundControl ``.plan`` and ``QGC WPL 110``, both ways.

Plain data and the standard library plus pymap3d; nothing here knows about any particular
vehicle. A mission is a list of :class:`Item` (one MAVLink MISSION_ITEM_INT each, latitude and
longitude in degrees) plus the planned home position. A ``.plan`` also carries the geofence
(:class:`Fence`: polygons and circles, each inclusion or exclusion) and rally points (latitude,
longitude, altitude above home), read by :func:`read_fence` and written by :func:`write_plan`.
Errors name the line or the key at fault.

The paper's mission (``paper_mission``) is built from local metres around a home position:
x North, y East, z Up (altitude above home), heading clockwise from North, so the paper's
numbers read as written; pymap3d converts local ENU metres to WGS-84.

    python mission_files.py paper --home 47.397742,8.545594,488 --out paper.plan
    python mission_files.py convert paper.plan paper.waypoints
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import pymap3d

__all__ = ["Circle", "Fence", "Home", "Item", "MissionFileError", "Polygon", "paper_mission", "read_fence",
           "read_mission", "write_mission"]

NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF, DO_CHANGE_SPEED = 16, 21, 22, 178
FRAME_GLOBAL, FRAME_MISSION, FRAME_GLOBAL_RELATIVE_ALT = 0, 2, 3
WPL_HEADER = "QGC WPL 110"


class MissionFileError(ValueError):
    """A mission file that cannot be read; the message names the file and the line or key."""


@dataclass(frozen=True, slots=True)
class Home:
    lat_deg: float
    lon_deg: float
    alt_m: float  # AMSL


@dataclass(frozen=True, slots=True)
class Item:
    """One mission item as MAVLink carries it (lat/lon in degrees, altitude per ``frame``)."""

    command: int
    frame: int = FRAME_GLOBAL_RELATIVE_ALT
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_m: float = 0.0
    autocontinue: bool = True


@dataclass(frozen=True, slots=True)
class Polygon:
    """A fence polygon, vertices (lat, lon) in degrees, in order, not closed."""

    points: tuple[tuple[float, float], ...]
    inclusion: bool = True


@dataclass(frozen=True, slots=True)
class Circle:
    """A fence circle, centre (lat, lon) in degrees, radius in metres."""

    center: tuple[float, float]
    radius_m: float
    inclusion: bool = True


@dataclass(frozen=True, slots=True)
class Fence:
    polygons: tuple[Polygon, ...] = ()
    circles: tuple[Circle, ...] = ()


Rally = tuple[tuple[float, float, float], ...]  # (lat deg, lon deg, altitude above home m) each


def local_to_global(home: Home, north_m: float, east_m: float) -> tuple[float, float]:
    """Local metres around ``home`` -> latitude, longitude (deg), WGS-84."""
    lat, lon, _ = pymap3d.enu2geodetic(east_m, north_m, 0.0, home.lat_deg, home.lon_deg, home.alt_m)
    return float(lat), float(lon)


def global_to_local(home: Home, lat_deg: float, lon_deg: float) -> tuple[float, float]:
    """Latitude, longitude (deg) -> local (north, east) metres around ``home``."""
    east, north, _ = pymap3d.geodetic2enu(lat_deg, lon_deg, home.alt_m, home.lat_deg, home.lon_deg, home.alt_m)
    return float(north), float(east)


# the paper's section 3: (north, east, up) m and heading deg; start, via point, end
PAPER_POINTS = (((1.5, 1.5, 1.5), 0.0), ((5.0, -3.0, 3.0), 45.0), ((0.0, 0.0, 0.0), 90.0))
PAPER_ACCEPTANCE_M = 0.5
PAPER_SPEED_M_S = 2.0
PAPER_FINAL_APPROACH_M = 0.5  # the last waypoint hovers this high over (0, 0); NAV_LAND puts it on (0, 0, 0)


def paper_mission(home: Home) -> list[Item]:
    """Take off to the start height, fly start -> via -> over the end point, land on it (0, 0, 0)."""
    nan = math.nan
    (start, yaw0), (via, yaw1), (end, yaw2) = PAPER_POINTS
    items = [Item(NAV_TAKEOFF, params=(nan, 0.0, 0.0, nan), lat_deg=home.lat_deg, lon_deg=home.lon_deg,
                  alt_m=start[2]),
             Item(DO_CHANGE_SPEED, FRAME_MISSION, (1.0, PAPER_SPEED_M_S, -1.0, 0.0), alt_m=nan)]
    for (n, e, up), yaw in ((start, yaw0), (via, yaw1), ((end[0], end[1], PAPER_FINAL_APPROACH_M), yaw2)):
        lat, lon = local_to_global(home, n, e)
        items.append(Item(NAV_WAYPOINT, params=(0.5, PAPER_ACCEPTANCE_M, 0.0, yaw), lat_deg=lat, lon_deg=lon, alt_m=up))
    lat, lon = local_to_global(home, end[0], end[1])
    items.append(Item(NAV_LAND, params=(0.0, 0.0, 0.0, yaw2), lat_deg=lat, lon_deg=lon, alt_m=0.0))
    return items


# ---------------------------------------------------------------------------- .plan (QGC JSON)
def _num(v: object, where: str) -> float:
    if v is None:
        return math.nan
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise MissionFileError(f"{where}: expected a number or null, got {v!r}")
    return float(v)


def _key(d: object, key: str, where: str) -> object:
    if not isinstance(d, dict) or key not in d:
        raise MissionFileError(f"{where}: missing key {key!r}")
    return d[key]


def _plan_doc(path: Path) -> dict:  # type: ignore[type-arg]
    try:
        doc = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise MissionFileError(f"{path}:{exc.lineno}: not valid JSON ({exc.msg})") from None
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot read ({exc.strerror})") from None
    if _key(doc, "fileType", str(path)) != "Plan":
        raise MissionFileError(f"{path}: fileType: expected 'Plan', got {doc['fileType']!r}")
    return doc  # type: ignore[no-any-return]


def _list(v: object, where: str) -> list:  # type: ignore[type-arg]
    if not isinstance(v, list):
        raise MissionFileError(f"{where}: expected a list")
    return v


def _coords(v: object, n: int, where: str) -> tuple[float, ...]:
    """``n`` finite numbers in a list (a [lat, lon] or [lat, lon, alt]) with latitude and longitude in range."""
    if not isinstance(v, list) or len(v) != n:
        raise MissionFileError(f"{where}: expected [{', '.join(('lat', 'lon', 'alt')[:n])}]")
    c = tuple(_num(x, where) for x in v)
    if not all(math.isfinite(x) for x in c) or abs(c[0]) > 90 or abs(c[1]) > 180:
        raise MissionFileError(f"{where}: latitude/longitude out of range or not finite: {v!r}")
    return c


def _inclusion(d: dict, where: str) -> bool:  # type: ignore[type-arg]
    inclusion = _key(d, "inclusion", where)
    if not isinstance(inclusion, bool):
        raise MissionFileError(f"{where}.inclusion: expected true or false, got {inclusion!r}")
    return inclusion


def _object(doc: dict, key: str, path: Path) -> dict:  # type: ignore[type-arg]
    v = doc.get(key, {})
    if not isinstance(v, dict):
        raise MissionFileError(f"{path}: {key}: expected an object")
    return v


def read_fence(path: Path) -> tuple[Fence, Rally]:
    """The geofence and rally points of a ``.plan`` (absent sections: none)."""
    doc = _plan_doc(path)
    fence_v, rally_v = _object(doc, "geoFence", path), _object(doc, "rallyPoints", path)
    where = f"{path}: geoFence"
    polygons = []
    for i, p in enumerate(_list(fence_v.get("polygons", []), f"{where}.polygons")):
        w = f"{where}.polygons[{i}]"
        points = _list(_key(p, "polygon", w), f"{w}.polygon")
        if len(points) < 3:
            raise MissionFileError(f"{w}.polygon: expected at least 3 vertices, got {len(points)}")
        verts = tuple(_coords(v, 2, f"{w}.polygon[{k}]") for k, v in enumerate(points))
        polygons.append(Polygon(tuple((v[0], v[1]) for v in verts), _inclusion(p, w)))
    circles = []
    for i, c in enumerate(_list(fence_v.get("circles", []), f"{where}.circles")):
        w = f"{where}.circles[{i}]"
        circle = _key(c, "circle", w)
        center = _coords(_key(circle, "center", f"{w}.circle"), 2, f"{w}.circle.center")
        radius = _num(_key(circle, "radius", f"{w}.circle"), f"{w}.circle.radius")
        if not (math.isfinite(radius) and radius > 0):
            raise MissionFileError(f"{w}.circle.radius: expected a number > 0, got {radius}")
        circles.append(Circle((center[0], center[1]), radius, _inclusion(c, w)))
    where = f"{path}: rallyPoints"
    points = _list(rally_v.get("points", []), f"{where}.points")
    rally = tuple(_coords(v, 3, f"{where}.points[{k}]") for k, v in enumerate(points))
    return Fence(tuple(polygons), tuple(circles)), tuple((r[0], r[1], r[2]) for r in rally)


def read_plan(path: Path) -> tuple[Home, list[Item]]:
    doc = _plan_doc(path)
    mission = _key(doc, "mission", str(path))
    where = f"{path}: mission"
    home_v = _key(mission, "plannedHomePosition", where)
    if not isinstance(home_v, list) or len(home_v) != 3:
        raise MissionFileError(f"{where}.plannedHomePosition: expected [lat, lon, alt]")
    home = Home(*(_num(v, f"{where}.plannedHomePosition") for v in home_v))
    raw_items = _key(mission, "items", where)
    if not isinstance(raw_items, list):
        raise MissionFileError(f"{where}.items: expected a list")
    items = []
    for i, it in enumerate(raw_items):
        w = f"{where}.items[{i}]"
        if _key(it, "type", w) != "SimpleItem":
            raise MissionFileError(f"{w}.type: only SimpleItem is supported, got {it['type']!r}")
        params = _key(it, "params", w)
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(f"{w}.params: expected 7 numbers")
        p = [_num(v, f"{w}.params[{k}]") for k, v in enumerate(params)]
        command, frame = _key(it, "command", w), _key(it, "frame", w)
        if not isinstance(command, int) or not isinstance(frame, int):
            raise MissionFileError(f"{w}: command and frame must be integers")
        items.append(Item(command, frame, (p[0], p[1], p[2], p[3]), p[4], p[5], p[6],
                          bool(it.get("autoContinue", True))))
    return home, items


def _json_num(v: float) -> float | None:
    return None if math.isnan(v) else v


def write_plan(path: Path, home: Home, items: list[Item], fence: Fence = Fence(), rally: Rally = ()) -> None:
    """A QGroundControl ``.plan`` with the mission and, when given, the geofence and rally points."""
    plan_items = []
    for i, it in enumerate(items):
        params = [*it.params, it.lat_deg, it.lon_deg, it.alt_m]
        plan_items.append({"type": "SimpleItem", "autoContinue": it.autocontinue, "command": it.command,
                           "doJumpId": i + 1, "frame": it.frame, "params": [_json_num(v) for v in params],
                           "Altitude": _json_num(it.alt_m), "AltitudeMode": 1, "AMSLAltAboveTerrain": None})
    doc = {"fileType": "Plan", "version": 1, "groundStation": "mavquad gcs_scripts",
           "geoFence": {"circles": [{"circle": {"center": list(c.center), "radius": c.radius_m},
                                     "inclusion": c.inclusion, "version": 1} for c in fence.circles],
                        "polygons": [{"inclusion": p.inclusion, "polygon": [list(v) for v in p.points], "version": 1}
                                     for p in fence.polygons], "version": 2},
           "rallyPoints": {"points": [list(r) for r in rally], "version": 2},
           "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 5, "hoverSpeed": 5,
                       "plannedHomePosition": [home.lat_deg, home.lon_deg, home.alt_m], "items": plan_items}}
    path.write_text(json.dumps(doc, indent=2) + "\n")


# ---------------------------------------------------------------------------- QGC WPL 110
def read_wpl(path: Path) -> tuple[Home, list[Item]]:
    """WPL text; its item 0 is the home position (the ArduPilot/MAVProxy convention), not a mission item."""
    lines = [(n, ln.strip()) for n, ln in enumerate(path.read_text().splitlines(), 1) if ln.strip()]
    if not lines or not lines[0][1].startswith("QGC WPL"):
        raise MissionFileError(f"{path}:1: expected the header '{WPL_HEADER}'")
    rows: list[tuple[int, Item]] = []
    for n, line in lines[1:]:
        f = line.split("\t") if "\t" in line else line.split()
        if len(f) != 12:
            raise MissionFileError(f"{path}:{n}: expected 12 fields, got {len(f)}")
        try:
            index, current, frame, command = (int(v) for v in f[:4])
            p = [float(v) for v in f[4:11]]
            auto = int(f[11])
        except ValueError:
            raise MissionFileError(f"{path}:{n}: a field is not a number") from None
        if index != len(rows):
            raise MissionFileError(f"{path}:{n}: index {index}, expected {len(rows)}")
        rows.append((current, Item(command, frame, (p[0], p[1], p[2], p[3]), p[4], p[5], p[6], bool(auto))))
    if not rows:
        raise MissionFileError(f"{path}: no home line (item 0)")
    home_item = rows[0][1]
    return Home(home_item.lat_deg, home_item.lon_deg, home_item.alt_m), [it for _, it in rows[1:]]


def write_wpl(path: Path, home: Home, items: list[Item]) -> None:
    rows = [Item(NAV_WAYPOINT, FRAME_GLOBAL, lat_deg=home.lat_deg, lon_deg=home.lon_deg, alt_m=home.alt_m), *items]
    out = [WPL_HEADER]
    for i, it in enumerate(rows):
        vals = [*it.params, it.lat_deg, it.lon_deg, it.alt_m]
        out.append("\t".join([str(i), "1" if i == 0 else "0", str(it.frame), str(it.command),
                              *(f"{v:.8f}" if not math.isnan(v) else "nan" for v in vals),
                              "1" if it.autocontinue else "0"]))
    path.write_text("\n".join(out) + "\n")


def read_mission(path: Path) -> tuple[Home, list[Item]]:
    """Read a ``.plan`` or a ``QGC WPL 110`` file, chosen by its content."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot read ({exc.strerror})") from None
    if text.lstrip().startswith("{"):
        return read_plan(path)
    if text.startswith("QGC WPL"):
        return read_wpl(path)
    raise MissionFileError(f"{path}:1: neither a QGroundControl .plan (JSON) nor '{WPL_HEADER}'")


def write_mission(path: Path, home: Home, items: list[Item]) -> None:
    """Write ``.plan`` (by suffix) or WPL (any other suffix, e.g. .waypoints, .txt)."""
    (write_plan if path.suffix == ".plan" else write_wpl)(path, home, items)


def relocate(items: list[Item], old: Home, new: Home) -> list[Item]:
    """The same mission moved so that its local geometry is kept around a new home."""
    out = []
    for it in items:
        if it.frame == FRAME_MISSION:
            out.append(it)
            continue
        n, e = global_to_local(old, it.lat_deg, it.lon_deg)
        lat, lon = local_to_global(new, n, e)
        out.append(replace(it, lat_deg=lat, lon_deg=lon))
    return out


def _home_arg(text: str) -> Home:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}") from None
    return Home(lat, lon, alt)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description="Write the paper's mission, or convert between .plan and WPL.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    p = sub.add_parser("paper", help="write the paper's mission around a home position")
    p.add_argument("--home", type=_home_arg, default=Home(47.397742, 8.545594, 488.0))
    p.add_argument("--out", type=Path, required=True)
    c = sub.add_parser("convert", help="read one format, write the other (by the output's suffix)")
    c.add_argument("src", type=Path)
    c.add_argument("dst", type=Path)
    args = ap.parse_args(argv)
    try:
        if args.cmd == "paper":
            write_mission(args.out, args.home, paper_mission(args.home))
        else:
            home, items = read_mission(args.src)
            write_mission(args.dst, home, items)
    except MissionFileError as exc:
        print(f"mission_files: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
