"""MAVSDK (the native 4.x binding, asyncio API) end to end against the vehicle as a real process."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.info import InfoAsync
from mavsdk.asyncio.plugins.mission import MissionAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.action import ActionError
from mavsdk.plugins.mission import MissionItem, MissionPlan
from mavsdk.plugins.param import ParamError
from mavsdk.plugins.telemetry import FlightMode, LandedState

from mavquad.autopilot.tunables import TUNABLES

from .harness import free_udp_port, vehicle_process
from .mavsdk_client import session as _session
from .mavsdk_client import until as _until

pytestmark = pytest.mark.timeout(120)
HOME_LAT, HOME_LON = 47.397742, 8.545594


def _offset(n_m: float, e_m: float) -> tuple[float, float]:
    return (HOME_LAT + math.degrees(n_m / 6_371_000),
            HOME_LON + math.degrees(e_m / (6_371_000 * math.cos(math.radians(HOME_LAT)))))


def _waypoint(n: float, e: float, alt: float, yaw: float, speed: float = math.nan) -> MissionItem:
    lat, lon = _offset(n, e)
    item = MissionItem()
    item.latitude_deg, item.longitude_deg, item.relative_altitude_m = lat, lon, alt
    item.is_fly_through, item.yaw_deg, item.speed_m_s, item.acceptance_radius_m = False, yaw, speed, 1.0
    return item


def test_connect_health_telemetry_info_params():
    with vehicle_process(speedup=5) as (_, _, port):
        async def body(drone) -> None:
            t0 = time.monotonic()
            tel, info, param = TelemetryAsync(drone), InfoAsync(drone), ParamAsync(drone)
            assert await _until(tel.subscribe_health_all_ok(), bool, 10)
            assert time.monotonic() - t0 < 5
            pos = await tel.position()
            assert pos.latitude_deg == pytest.approx(HOME_LAT, abs=1e-6)
            assert pos.absolute_altitude_m == pytest.approx(488.0, abs=0.01)
            bat = await tel.battery()
            assert 14.0 < bat.voltage_v < 17.5 and bat.remaining_percent > 90
            assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD, 5)
            assert await _until(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 5)
            await asyncio.sleep(1.5)  # the Info plugin requests AUTOPILOT_VERSION on its own
            version = await info.get_version()
            assert (version.flight_sw_major, version.flight_sw_minor) == (0, 1)
            await param.set_param_float("MIS_TAKEOFF_ALT", 3.5)
            assert await param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.5)
            await param.set_param_int("SIM_FLAPPING", 0)
            assert await param.get_param_int("SIM_FLAPPING") == 0
            with pytest.raises(ParamError):
                await param.get_param_float("NOT_A_PARAM")
            with pytest.raises(ParamError):
                await param.set_param_float("MIS_TAKEOFF_ALT", 1e6)
            assert await param.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.5)
            all_params = await param.get_all_params()
            listed = [t for t in TUNABLES if t.group != "cascade"]  # paper_pd vehicle: no cascade gains
            assert len(all_params.float_params) + len(all_params.int_params) == len(listed)
            assert {p.name for p in all_params.int_params} == {t.name for t in listed if t.is_int}

        asyncio.run(_session(port, body))


def test_mission_upload_download_fly_rtl_and_land():
    with vehicle_process(speedup=10) as (_, _, port):
        async def body(drone) -> None:
            tel, action, mission = TelemetryAsync(drone), ActionAsync(drone), MissionAsync(drone)
            assert await _until(tel.subscribe_health_all_ok(), bool, 10)
            plan = MissionPlan([_waypoint(0, 0, 3, 0, speed=3.0), _waypoint(6, 0, 3, 90), _waypoint(6, 6, 4, 180)])
            await mission.upload_mission(plan)
            got = await mission.download_mission()
            assert len(got.mission_items) == 3
            assert got.mission_items[1].latitude_deg == pytest.approx(plan.mission_items[1].latitude_deg, abs=1e-7)
            assert got.mission_items[2].yaw_deg == pytest.approx(180.0)
            await action.arm()
            assert await _until(tel.subscribe_armed(), bool, 5)
            await mission.start_mission()
            seen = set()

            async def track() -> None:
                async for p in mission.subscribe_mission_progress():
                    seen.add(p.current)
                    if p.current == p.total:
                        return

            await asyncio.wait_for(track(), 60)
            assert await mission.is_mission_finished()
            assert {0, 1, 2, 3} <= seen
            assert await tel.in_air()
            await action.return_to_launch()
            assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.RETURN_TO_LAUNCH, 5)
            assert await _until(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 90)
            pos = await tel.position_velocity_ned()
            assert math.hypot(pos.position.north_m, pos.position.east_m) < 0.5  # back home
            assert await _until(tel.subscribe_armed(), lambda a: not a, 20) is False  # auto-disarm after landing
            await mission.clear_mission()
            assert len((await mission.download_mission()).mission_items) == 0

        asyncio.run(_session(port, body))


def test_takeoff_goto_hold_land():
    with vehicle_process(speedup=10) as (_, _, port):
        async def body(drone) -> None:
            tel, action = TelemetryAsync(drone), ActionAsync(drone)
            assert await _until(tel.subscribe_health_all_ok(), bool, 10)
            await action.set_takeoff_altitude(4.0)
            await action.arm()
            await action.takeoff()
            assert await _until(tel.subscribe_position(), lambda p: p.relative_altitude_m > 3.6, 30)
            lat, lon = _offset(8.0, -4.0)
            await action.goto_location(lat, lon, 488.0 + 5.0, 45.0)
            await _until(tel.subscribe_position_velocity_ned(),
                         lambda pv: math.dist((pv.position.north_m, pv.position.east_m, pv.position.down_m),
                                              (8.0, -4.0, -5.0)) < 0.3, 40)
            heading = await _until(tel.subscribe_heading(), lambda h: abs(h.heading_deg - 45.0) < 3, 20)
            assert heading is not None
            await action.hold()
            assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD, 5)
            await action.land()
            assert await _until(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 60)
            assert await _until(tel.subscribe_armed(), lambda a: not a, 20) is False
            with pytest.raises(ActionError):  # takeoff while disarmed is denied
                await action.takeoff()

        asyncio.run(_session(port, body))


def test_udpout_peer_is_learned_and_answered():
    """MAVSDK udpout:// to the vehicle's own port: the vehicle answers the datagrams' source address
    (its --out goes nowhere here), as PX4 does for 14580."""
    dead = free_udp_port()  # nobody listens on the configured --out
    with vehicle_process(gcs_port=dead, speedup=5) as (_, vehicle_port, _):
        async def main() -> None:
            cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(cfg) as mavsdk:
                await mavsdk.add_any_connection(f"udpout://127.0.0.1:{vehicle_port}")
                drone = await mavsdk.first_autopilot(timeout_s=10)
                assert drone is not None
                tel, action = TelemetryAsync(drone), ActionAsync(drone)
                assert await _until(tel.subscribe_health_all_ok(), bool, 10)
                await action.arm()
                assert await _until(tel.subscribe_armed(), bool, 5)
                await action.disarm()

        asyncio.run(main())
