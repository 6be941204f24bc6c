"""Geofence and rally points: the geometry, the fence/rally mission protocol (pymavlink and MAVSDK), arming
outside the fence, gotos and missions that leave it, RTL to the nearest rally point, .plan files."""

from __future__ import annotations

import asyncio
import json
import math
import sys

import pytest

from mavquad.autopilot.geofence import (
    FenceCircle,
    FencePolygon,
    Geofence,
    RallyPoint,
    nearest_rally,
    rtl_destination,
)
from mavquad.clock import PacedClock
from mavquad.geo import GeoOrigin
from mavquad.mavlink.link import mavlink2 as m

from .harness import GCS, ROOT, InProcessVehicle, command, connect, gcs, vehicle_process, wait_for

pytestmark = pytest.mark.timeout(90)

HOME = GeoOrigin(47.397742, 8.545594, 488.0)
FENCE, RALLY = m.MAV_MISSION_TYPE_FENCE, m.MAV_MISSION_TYPE_RALLY
INC_V, EXC_V = m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, m.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
INC_C, EXC_C = m.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, m.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


# ------------------------------------------------------------------------------------ geometry
CONCAVE = FencePolygon(((0, 0), (10, 0), (10, 10), (5, 3), (0, 10)), inclusion=True)  # a notch from the east


@pytest.mark.parametrize("point,inside", [((5, 1), True), ((9, 8), True), ((1, 8), True), ((5, 8), False),
                                          ((5, 4), False), ((-1, 5), False), ((11, 5), False), ((5, -0.1), False)])
def test_concave_polygon_inside_outside(point, inside):
    assert CONCAVE.covers(*point) is inside
    assert Geofence((CONCAVE,), ()).contains(*point) is inside


def test_zones_combine_as_px4_inclusions_and_exclusions():
    big = FenceCircle((0, 0), 100, inclusion=True)
    east = FenceCircle((0, 80), 50, inclusion=True)
    hole = FencePolygon(((-5, -5), (5, -5), (5, 5), (-5, 5)), inclusion=False)
    fence = Geofence((hole,), (big, east))
    assert fence.contains(0, 60)  # inside both inclusions, outside the hole
    assert not fence.contains(0, -60)  # inside one inclusion only: PX4 wants every inclusion
    assert not fence.contains(0, 0)  # in the exclusion polygon
    assert not fence.contains(0, 140)
    assert Geofence((), ()).contains(1e6, -1e6) and Geofence((), ()).empty
    assert not Geofence((), (FenceCircle((0, 0), 10, inclusion=True),)).contains(10, 0)  # on the edge: outside


def test_breach_reasons_and_max_distances_from_home():
    fence = Geofence((), (FenceCircle((0, 0), 50, inclusion=True),))
    off = {"GF_MAX_HOR_DIST": 0.0, "GF_MAX_VER_DIST": 0.0}
    assert fence.breach((10, 10, -100), 0.0, off) is None  # 0 = no limit
    assert fence.breach((60, 0, -5), 0.0, off) == "Geofence: vehicle outside the fence"
    limits = {"GF_MAX_HOR_DIST": 30.0, "GF_MAX_VER_DIST": 20.0}
    assert "maximum distance from home" in fence.breach((30, 1, -5), 0.0, limits)
    assert "maximum altitude above home" in fence.breach((1, 1, -20.5), 0.0, limits)
    assert fence.breach((1, 1, -20.5), 1.0, limits) is None  # height counted from home's altitude
    assert Geofence((), ()).breach((29, 0, -19), 0.0, limits) is None


def test_bad_zones_refused_and_rally_choice():
    with pytest.raises(ValueError):
        FencePolygon(((0, 0), (1, 1)), True)
    with pytest.raises(ValueError):
        FenceCircle((0, 0), 0.0, True)
    rally = (RallyPoint((40, 0, 0)), RallyPoint((-100, 0, 0)))
    home = (0.0, 0.0, 0.0)
    assert nearest_rally((30, 5, -5), rally, home) == (40, 0, 0)
    assert nearest_rally((5, 5, -5), rally, home) == home
    assert rtl_destination((5, 5, -5), rally, home, 1) == (40, 0, 0)  # 1: a safe point other than home
    assert rtl_destination((30, 5, -5), rally, home, 2) == home
    assert rtl_destination((30, 5, -5), (), home, 1) == home


# ------------------------------------------------------------------------------------ protocol (pymavlink)
def _item(seq: int, n: float, e: float, command: int, p1: float = 0.0, z: float = 0.0, **kw: float) -> dict:
    lat, lon = HOME.to_global(n, e)
    d = {"seq": seq, "frame": m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, "command": command, "current": 0,
         "autocontinue": 0, "param1": p1, "param2": 0.0, "param3": 0.0, "param4": 0.0,
         "x": round(lat * 1e7), "y": round(lon * 1e7), "z": z}
    d.update(kw)
    return d


def _square(first: int, half: float, command: int, n0: float = 0.0, e0: float = 0.0) -> list[dict]:
    corners = ((-half, -half), (-half, half), (half, half), (half, -half))
    return [_item(first + i, n0 + n, e0 + e, command, 4) for i, (n, e) in enumerate(corners)]


FENCE_ITEMS = [*_square(0, 60, INC_V), *_square(4, 5, EXC_V, 30, 30), _item(8, -30, -30, EXC_C, 4.0),
               _item(9, 0, 0, m.MAV_CMD_NAV_FENCE_RETURN_POINT, z=10.0)]
RALLY_ITEMS = [_item(0, 40, 0, m.MAV_CMD_NAV_RALLY_POINT, z=5.0), _item(1, -100, 0, m.MAV_CMD_NAV_RALLY_POINT)]


def upload(conn, items: list[dict], mission_type: int, stop_after: int | None = None):
    conn.mav.mission_count_send(1, 1, len(items), mission_type)
    sent = 0
    while True:
        msg = wait_for(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"])
        if msg.get_type() == "MISSION_ACK":
            return msg
        assert msg.mission_type == mission_type
        if stop_after is not None and sent >= stop_after:
            return None
        conn.mav.mission_item_int_send(1, 1, **{**items[msg.seq], "mission_type": mission_type})
        sent += 1


def download(conn, mission_type: int) -> list:
    conn.mav.mission_request_list_send(1, 1, mission_type)
    count = wait_for(conn, "MISSION_COUNT", cond=lambda c: c.mission_type == mission_type).count
    items = []
    for seq in range(count):
        conn.mav.mission_request_int_send(1, 1, seq, mission_type)
        items.append(wait_for(conn, "MISSION_ITEM_INT", cond=lambda i, s=seq: i.seq == s))
    conn.mav.mission_ack_send(1, 1, 0, mission_type)
    return items


def _fields(msg) -> tuple:
    return (msg.seq, msg.frame, msg.command, msg.param1, msg.param2, msg.x, msg.y, msg.z, msg.mission_type)


def _sent(items: list[dict], mission_type: int) -> list[tuple]:
    return [(d["seq"], d["frame"], d["command"], d["param1"], d["param2"], d["x"], d["y"], pytest.approx(d["z"]),
             mission_type) for d in items]


@pytest.fixture
def vehicle():
    with InProcessVehicle(PacedClock(40.0)) as v:
        v.texts = []  # every STATUSTEXT the server sends, also those a wait_for skipped
        v.server.text_listeners.append(lambda text, severity: v.texts.append(text))
        conn = gcs(v.gcs_port)
        connect(conn)
        yield v, conn
        conn.close()


def test_empty_fence_and_rally_download_count_zero(vehicle):
    _, conn = vehicle
    for mission_type in (FENCE, RALLY):
        conn.mav.mission_request_list_send(1, 1, mission_type)
        count = wait_for(conn, "MISSION_COUNT")
        assert (count.count, count.mission_type) == (0, mission_type)


def test_fence_and_rally_round_trip_exact_and_installed(vehicle):
    v, conn = vehicle
    ack = upload(conn, FENCE_ITEMS, FENCE)
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_ACCEPTED, FENCE)
    assert [_fields(i) for i in download(conn, FENCE)] == _sent(FENCE_ITEMS, FENCE)
    fence = v.ap.geofence
    assert [p.inclusion for p in fence.polygons] == [True, False] and len(fence.circles) == 1
    assert fence.contains(0, 0) and not fence.contains(30, 30) and not fence.contains(-30, -30)
    assert not fence.contains(70, 0)
    assert upload(conn, RALLY_ITEMS, RALLY).type == m.MAV_MISSION_ACCEPTED
    assert [_fields(i) for i in download(conn, RALLY)] == _sent(RALLY_ITEMS, RALLY)
    (n, e, d), _ = v.ap.rally[0].ned, v.ap.rally[1]
    assert (n, e, d) == (pytest.approx(40, abs=0.01), pytest.approx(0, abs=0.01), pytest.approx(-5))
    assert download(conn, m.MAV_MISSION_TYPE_MISSION) == []  # the mission list is separate


BAD_FENCE = [
    ("two-vertex polygon", [_item(0, 0, 0, INC_V, 2), _item(1, 5, 0, INC_V, 2)], m.MAV_MISSION_INVALID_PARAM1),
    ("count changes inside a polygon", [_item(0, 0, 0, INC_V, 3), _item(1, 5, 0, INC_V, 4), _item(2, 0, 5, INC_V, 4)],
     m.MAV_MISSION_INVALID_PARAM1),
    ("kind changes inside a polygon", [_item(0, 0, 0, INC_V, 3), _item(1, 5, 0, EXC_V, 3), _item(2, 0, 5, INC_V, 3)],
     m.MAV_MISSION_INVALID_PARAM1),
    ("polygon cut short by a circle", [_item(0, 0, 0, INC_V, 3), _item(1, 5, 0, INC_V, 3), _item(2, 0, 0, INC_C, 9)],
     m.MAV_MISSION_INVALID_PARAM1),
    ("polygon cut short by the end", [_item(0, 0, 0, INC_V, 3), _item(1, 5, 0, INC_V, 3)],
     m.MAV_MISSION_INVALID_PARAM1),
    ("fractional count", [_item(0, 0, 0, INC_V, 3.5)], m.MAV_MISSION_INVALID_PARAM1),
    ("zero radius", [_item(0, 0, 0, INC_C, 0.0)], m.MAV_MISSION_INVALID_PARAM1),
    ("NaN radius", [_item(0, 0, 0, EXC_C, math.nan)], m.MAV_MISSION_INVALID_PARAM1),
    ("infinite param2", [_item(0, 0, 0, INC_C, 5.0, param2=math.inf)], m.MAV_MISSION_INVALID_PARAM2),
    ("local frame", [_item(0, 0, 0, INC_C, 5.0, frame=m.MAV_FRAME_LOCAL_NED)], m.MAV_MISSION_UNSUPPORTED_FRAME),
    ("latitude", [_item(0, 0, 0, INC_C, 5.0, x=950_000_000)], m.MAV_MISSION_INVALID_PARAM5_X),
    ("longitude", [_item(0, 0, 0, INC_C, 5.0, y=-1_900_000_000)], m.MAV_MISSION_INVALID_PARAM6_Y),
    ("altitude", [_item(0, 0, 0, INC_C, 5.0, z=math.nan)], m.MAV_MISSION_INVALID_PARAM7),
    ("a waypoint in a fence", [_item(0, 0, 0, m.MAV_CMD_NAV_WAYPOINT)], m.MAV_MISSION_UNSUPPORTED),
    ("a rally point in a fence", [_item(0, 0, 0, m.MAV_CMD_NAV_RALLY_POINT)], m.MAV_MISSION_UNSUPPORTED),
]


@pytest.mark.parametrize("what,items,code", BAD_FENCE, ids=[b[0] for b in BAD_FENCE])
def test_bad_fence_item_refused_with_precise_code_and_old_fence_kept(vehicle, what, items, code):
    v, conn = vehicle
    assert upload(conn, FENCE_ITEMS, FENCE).type == m.MAV_MISSION_ACCEPTED
    before = v.ap.geofence
    ack = upload(conn, items, FENCE)
    assert (ack.type, ack.mission_type) == (code, FENCE)
    assert v.ap.geofence == before
    assert [_fields(i) for i in download(conn, FENCE)] == _sent(FENCE_ITEMS, FENCE)


@pytest.mark.parametrize("bad,code", [({"command": m.MAV_CMD_NAV_WAYPOINT}, m.MAV_MISSION_UNSUPPORTED),
                                      ({"frame": m.MAV_FRAME_BODY_FRD}, m.MAV_MISSION_UNSUPPORTED_FRAME),
                                      ({"z": math.inf}, m.MAV_MISSION_INVALID_PARAM7),
                                      ({"param4": -math.inf}, m.MAV_MISSION_INVALID_PARAM4)])
def test_bad_rally_item_refused_and_old_rally_kept(vehicle, bad, code):
    v, conn = vehicle
    assert upload(conn, RALLY_ITEMS, RALLY).type == m.MAV_MISSION_ACCEPTED
    ack = upload(conn, [RALLY_ITEMS[0], {**RALLY_ITEMS[1], **bad}], RALLY)
    assert (ack.type, ack.mission_type) == (code, RALLY)
    assert len(v.ap.rally) == 2 and len(download(conn, RALLY)) == 2


def test_abandoned_fence_upload_keeps_old_and_one_upload_at_a_time(vehicle):
    v, conn = vehicle
    assert upload(conn, FENCE_ITEMS, FENCE).type == m.MAV_MISSION_ACCEPTED
    before = v.ap.geofence
    assert upload(conn, FENCE_ITEMS[:4], FENCE, stop_after=2) is None
    conn.mav.mission_count_send(1, 1, 2, RALLY)  # another type while the fence upload runs: busy
    busy = wait_for(conn, "MISSION_ACK")
    assert (busy.type, busy.mission_type) == (m.MAV_MISSION_ERROR, RALLY)
    ack = wait_for(conn, "MISSION_ACK", 6.0)  # 5 re-requests 0.5 s apart, then the vehicle gives up
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_OPERATION_CANCELLED, FENCE)
    assert v.ap.geofence == before and len(download(conn, FENCE)) == len(FENCE_ITEMS)


def test_clear_by_type_and_all(vehicle):
    v, conn = vehicle
    mission = [_item(0, 0, 0, m.MAV_CMD_NAV_TAKEOFF, z=3.0), _item(1, 5, 0, m.MAV_CMD_NAV_WAYPOINT, z=3.0)]
    for items, mission_type in ((mission, 0), (FENCE_ITEMS, FENCE), (RALLY_ITEMS, RALLY)):
        assert upload(conn, items, mission_type).type == m.MAV_MISSION_ACCEPTED
    conn.mav.mission_clear_all_send(1, 1, FENCE)
    ack = wait_for(conn, "MISSION_ACK")
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_ACCEPTED, FENCE)
    assert v.ap.geofence.empty and download(conn, FENCE) == []
    assert len(download(conn, RALLY)) == 2 and len(download(conn, 0)) == 2 and len(v.ap.mission) == 2
    conn.mav.mission_clear_all_send(1, 1, m.MAV_MISSION_TYPE_ALL)
    assert wait_for(conn, "MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert v.ap.rally == () and v.ap.mission == []
    assert [len(download(conn, t)) for t in (0, FENCE, RALLY)] == [0, 0, 0]


def test_zone_excluding_home_dropped_as_px4(vehicle):
    v, conn = vehicle
    away = [_item(0, 100, 100, INC_C, 10.0), _item(1, 0, 0, INC_C, 30.0)]
    assert upload(conn, away, FENCE).type == m.MAV_MISSION_ACCEPTED
    assert "Geofence invalid, doesn't contain Home position" in v.texts
    assert [c.radius_m for c in v.ap.geofence.circles] == [30.0]
    assert len(download(conn, FENCE)) == 2  # stored and served back as uploaded


# ------------------------------------------------------------------------------------ behaviour (in-process)
def _goto(conn, n: float, e: float, alt: float) -> int:
    lat, lon = HOME.to_global(n, e)
    conn.mav.command_int_send(1, 1, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_DO_REPOSITION, 0, 0,
                              -1, 0, 0, math.nan, round(lat * 1e7), round(lon * 1e7), alt)
    return wait_for(conn, "COMMAND_ACK", cond=lambda a: a.command == m.MAV_CMD_DO_REPOSITION).result


def _fly_to(v, conn, n: float, e: float, alt: float = 5.0) -> None:
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert command(conn, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, alt + HOME.alt_m) == m.MAV_RESULT_ACCEPTED
    wait_for(conn, "LOCAL_POSITION_NED", 20, lambda p: p.z < -alt + 0.3)
    assert _goto(conn, n, e, alt) == m.MAV_RESULT_ACCEPTED
    wait_for(conn, "LOCAL_POSITION_NED", 30, lambda p: math.hypot(p.x - n, p.y - e) < 0.5)


def _landed_disarmed(conn, timeout_s: float = 40.0):
    wait_for(conn, "HEARTBEAT", timeout_s, lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    return wait_for(conn, "LOCAL_POSITION_NED")


def test_arming_refused_outside_inclusion_fence_and_goto_mission_outside_refused(vehicle):
    v, conn = vehicle
    assert upload(conn, [_item(0, 0, 0, INC_C, 25.0)], FENCE).type == m.MAV_MISSION_ACCEPTED
    _fly_to(v, conn, 15, 0)
    assert _goto(conn, 40, 0, 5.0) == m.MAV_RESULT_DENIED  # PX4: reposition outside the fence refused
    wait_for(conn, "STATUSTEXT", cond=lambda t: "Reposition is outside geofence" in t.text)
    far = [_item(0, 0, 0, m.MAV_CMD_NAV_TAKEOFF, z=3.0), _item(1, 40, 0, m.MAV_CMD_NAV_WAYPOINT, z=3.0)]
    assert upload(conn, far, 0).type == m.MAV_MISSION_ACCEPTED  # accepted, as PX4, with the feasibility warning
    assert "Geofence violation for waypoint 1" in v.texts
    assert command(conn, m.MAV_CMD_MISSION_START, 0, 0) == m.MAV_RESULT_DENIED
    conn.mav.mission_clear_all_send(1, 1, FENCE)  # no fence: land 15 m out, then a smaller fence
    wait_for(conn, "MISSION_ACK")
    assert command(conn, m.MAV_CMD_NAV_LAND) == m.MAV_RESULT_ACCEPTED
    pos = _landed_disarmed(conn)
    assert math.hypot(pos.x - 15, pos.y) < 1.0
    assert upload(conn, [_item(0, 0, 0, INC_C, 10.0)], FENCE).type == m.MAV_MISSION_ACCEPTED
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_DENIED
    wait_for(conn, "STATUSTEXT", cond=lambda t: "Arming denied: vehicle outside geofence" in t.text)
    assert not v.ap.armed


def test_rtl_lands_at_nearest_rally_point(vehicle):
    v, conn = vehicle
    assert upload(conn, RALLY_ITEMS, RALLY).type == m.MAV_MISSION_ACCEPTED
    _fly_to(v, conn, 30, 5)
    assert command(conn, m.MAV_CMD_NAV_RETURN_TO_LAUNCH) == m.MAV_RESULT_ACCEPTED
    wait_for(conn, "STATUSTEXT", cond=lambda t: "Returning to rally point" in t.text)
    pos = _landed_disarmed(conn)
    assert math.hypot(pos.x - 40, pos.y) < 1.0 and abs(pos.z) < 0.3  # on the ground at rally point 0


# ------------------------------------------------------------------------------------ MAVSDK
def test_mavsdk_geofence_upload_download_clear_and_rally(tmp_path):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon
    from mavsdk.plugins.mission_raw import MissionItem

    def point(n: float, e: float) -> Point:
        return Point(*HOME.to_global(n, e))

    polygon = Polygon([point(-50, -50), point(-50, 50), point(50, 50), point(50, -50)], FenceType.INCLUSION)
    circle = Circle(point(20, 20), 5.0, FenceType.EXCLUSION)

    async def body(port: int) -> None:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            drone = await mavsdk.first_autopilot(timeout_s=10)
            assert drone is not None
            from mavsdk.asyncio.plugins.geofence import GeofenceAsync
            from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
            fence, raw = GeofenceAsync(drone), MissionRawAsync(drone)
            empty = await fence.download_geofence()  # MISSION_COUNT 0
            assert list(empty.polygons) == [] and list(empty.circles) == []
            await fence.upload_geofence(GeofenceData([polygon], [circle]))
            got = await fence.download_geofence()
            assert len(got.polygons) == 1 and got.polygons[0].fence_type == FenceType.INCLUSION
            assert [(p.latitude_deg, p.longitude_deg) for p in got.polygons[0].points] == \
                [pytest.approx((p.latitude_deg, p.longitude_deg), abs=1e-7) for p in polygon.points]
            assert len(got.circles) == 1 and got.circles[0].radius == pytest.approx(5.0)
            assert got.circles[0].fence_type == FenceType.EXCLUSION
            await fence.clear_geofence()
            cleared = await fence.download_geofence()
            assert list(cleared.polygons) == [] and list(cleared.circles) == []
            rally = [MissionItem(i, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, m.MAV_CMD_NAV_RALLY_POINT, 0, 1,
                                 0.0, 0.0, 0.0, 0.0, d["x"], d["y"], d["z"], RALLY) for i, d in enumerate(RALLY_ITEMS)]
            await raw.upload_rally_points(rally)
            back = await raw.download_rallypoints()
            assert [(i.x, i.y, i.z, i.command) for i in back] == [(i.x, i.y, i.z, i.command) for i in rally]

    with vehicle_process(speedup=5.0) as (_proc, _port, gcs_port):
        asyncio.run(asyncio.wait_for(body(gcs_port), 60))


# ------------------------------------------------------------------------------------ .plan files
def test_plan_round_trip_with_fence_and_rally(tmp_path):
    sys.path.insert(0, str(GCS))
    try:
        import mission_files as mf
    finally:
        sys.path.remove(str(GCS))
    home = mf.Home(HOME.lat_deg, HOME.lon_deg, HOME.alt_m)
    fence = mf.Fence(polygons=(mf.Polygon(((47.3977, 8.5455), (47.3979, 8.5455), (47.3979, 8.5458)), True),
                               mf.Polygon(((47.39775, 8.54560), (47.39777, 8.54560), (47.39777, 8.54562)), False)),
                     circles=(mf.Circle((47.3978, 8.5456), 25.0, False),))
    rally = ((47.3980, 8.5460, 15.0),)
    path = tmp_path / "safety.plan"
    mf.write_plan(path, home, mf.paper_mission(home), fence=fence, rally=rally)
    assert mf.read_fence(path) == (fence, rally)
    assert mf.read_plan(path)[1] == mf.paper_mission(home)
    doc = json.loads(path.read_text())  # QGroundControl's own layout
    assert doc["geoFence"]["polygons"][1]["inclusion"] is False
    assert doc["geoFence"]["circles"][0]["circle"] == {"center": [47.3978, 8.5456], "radius": 25.0}
    assert doc["rallyPoints"]["points"] == [[47.3980, 8.5460, 15.0]]
    doc["geoFence"]["polygons"][0]["polygon"] = [[47.3977, 8.5455], [47.3979, 8.5455]]
    path.write_text(json.dumps(doc))
    with pytest.raises(mf.MissionFileError, match=r"geoFence.polygons\[0\].polygon: expected at least 3"):
        mf.read_fence(path)
    doc["geoFence"]["polygons"] = []
    doc["geoFence"]["circles"][0]["circle"]["radius"] = -1
    path.write_text(json.dumps(doc))
    with pytest.raises(mf.MissionFileError, match=r"geoFence.circles\[0\].circle.radius"):
        mf.read_fence(path)
    doc["geoFence"]["circles"] = []
    doc["rallyPoints"]["points"] = [[47.3, "x", 3]]
    path.write_text(json.dumps(doc))
    with pytest.raises(mf.MissionFileError, match=r"rallyPoints.points\[0\]"):
        mf.read_fence(path)


def _fence_plan(tmp_path, polygon_ne: list[tuple[float, float]], rally_ne: tuple[float, float]):
    doc = {"fileType": "Plan", "version": 1, "mission": {"items": [], "plannedHomePosition": [0, 0, 0]},
           "geoFence": {"polygons": [{"inclusion": True, "version": 1,
                                      "polygon": [list(HOME.to_global(n, e)) for n, e in polygon_ne]}],
                        "circles": [], "version": 2},
           "rallyPoints": {"points": [[*HOME.to_global(*rally_ne), 10.0]], "version": 2}}
    path = tmp_path / "fence.plan"
    path.write_text(json.dumps(doc))
    return path


def test_fly_mission_uploads_fence_and_rally_before_the_mission(tmp_path):
    import subprocess

    plan = _fence_plan(tmp_path, [(-20, -20), (-20, 20), (20, 20), (20, -20)], (15, 15))
    with vehicle_process(speedup=10) as (_proc, _port, gcs_port):
        r = subprocess.run([sys.executable, str(GCS / "fly_mission.py"), "--url", f"udpin://127.0.0.1:{gcs_port}",
                            "--fence", str(plan), "--quiet"], capture_output=True, text=True, timeout=120, cwd=ROOT)
        assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
        assert "fence: 1 polygons, 0 circles, 1 rally points uploaded" in r.stdout
        conn = gcs(gcs_port)  # the script has ended: its port is free for a pymavlink look at the vehicle
        try:
            connect(conn, 10)
            fence = download(conn, FENCE)
            assert [i.command for i in fence] == [INC_V] * 4 and {i.param1 for i in fence} == {4.0}
            rally = download(conn, RALLY)
            assert [(i.command, i.z) for i in rally] == [(m.MAV_CMD_NAV_RALLY_POINT, 10.0)]
        finally:
            conn.close()


def test_fly_mission_bad_fence_file_one_line_before_any_vehicle(tmp_path):
    import subprocess

    plan = _fence_plan(tmp_path, [(-20, -20), (-20, 20)], (15, 15))
    r = subprocess.run([sys.executable, str(GCS / "fly_mission.py"), "--fence", str(plan), "--timeout", "1"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1] == \
        f"fly_mission: {plan}: geoFence.polygons[0].polygon: expected at least 3 vertices, got 2"
