"""Each failsafe end to end with MAVSDK against one ``mavquad sim`` process at 10x: offboard loss, manual-control
loss, data-link loss, geofence breach, battery. Each check reads what MAVSDK saw (telemetry.status_text, the
flight mode it reports) and where the vehicle went (landed in place, landed at home, held).

MAVSDK runs as a companion computer (MAV_TYPE_ONBOARD_CONTROLLER heartbeats, which PX4 does not count as a
ground station), so that the data link is a pymavlink ground station whose heartbeats the test can stop while
MAVSDK keeps watching. Between checks the vehicle lands and disarms; each check starts from the ground."""

from __future__ import annotations

import asyncio
import math
import re
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.failure import FailureAsync
from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.failure import FailureType, FailureUnit
from mavsdk.plugins.geofence import FenceType, GeofenceData, Point, Polygon
from mavsdk.plugins.offboard import VelocityNedYaw
from mavsdk.plugins.telemetry import FlightMode
from pymavlink.dialects.v20 import common as m

from .harness import free_udp_port, gcs, vehicle_process

pytestmark = pytest.mark.timeout(120)
HOME = (47.397742, 8.545594)
PARAMS = {"SYS_FAILURE_EN": 1, "COM_DL_LOSS_T": 5.0, "RTL_RETURN_ALT": 4.0, "MIS_TAKEOFF_ALT": 3.0}


def _north_east_to_global(north_m: float, east_m: float) -> tuple[float, float]:
    r = 6378137.0
    return (HOME[0] + math.degrees(north_m / r), HOME[1] + math.degrees(east_m / (r * math.cos(math.radians(HOME[0])))))


class Watch:
    """What MAVSDK reported, collected in the background: every STATUSTEXT and every flight mode change."""

    def __init__(self, drone) -> None:
        self.tel, self.action, self.param = TelemetryAsync(drone), ActionAsync(drone), ParamAsync(drone)
        self.drone = drone
        self.texts: list[str] = []
        self.log: list[str] = []  # every text of the session (texts restarts with each check)
        self.modes: list[FlightMode] = []
        self._tasks = [asyncio.ensure_future(self._texts()), asyncio.ensure_future(self._modes())]

    async def _texts(self) -> None:
        async for s in self.tel.subscribe_status_text():
            self.texts.append(s.text)
            self.log.append(f"{(await self.tel.attitude_euler()).timestamp_us*1e-6:.1f} {s.text}")

    async def _modes(self) -> None:
        async for f in self.tel.subscribe_flight_mode():
            if not self.modes or self.modes[-1] != f:
                self.modes.append(f)

    def close(self) -> None:
        for t in self._tasks:
            t.cancel()

    async def until(self, cond: Callable[[], bool], timeout_s: float, what: str) -> None:
        end = time.monotonic() + timeout_s
        while not cond():
            assert time.monotonic() < end, f"{what} not within {timeout_s} s; texts {self.log[-20:]}, modes " \
                                           f"{self.modes[-6:]}"
            await asyncio.sleep(0.02)

    def said(self, text: str) -> bool:
        """``text`` was said (not as the Hold delay's "... in N seconds"). Searched within each text: MAVSDK 4.1
        sometimes glues a chunked STATUSTEXT onto the previous chunked one."""
        return any(re.search(re.escape(text) + r"(?! in \d+ seconds)", t) for t in self.texts)

    def delayed(self, text: str) -> bool:
        """``text`` + " in N seconds": the Hold delay before the action (N shrinks if delays come often, as PX4)."""
        return any(re.search(re.escape(text) + r" in \d+ seconds", t) for t in self.texts)

    async def ned(self) -> tuple[float, float, float]:
        p = (await self.tel.position_velocity_ned()).position
        return p.north_m, p.east_m, p.down_m

    async def take_off(self) -> None:
        await self.action.arm()
        await self.action.takeoff()

        async def up() -> None:
            async for p in self.tel.subscribe_position():
                if p.relative_altitude_m > 2.5:
                    return
        await asyncio.wait_for(up(), 10)
        self.modes.clear()
        self.texts.clear()

    async def landed_disarmed(self, timeout_s: float = 15.0) -> tuple[float, float, float]:
        async def down() -> None:
            async for armed in self.tel.subscribe_armed():
                if not armed:
                    return
        await asyncio.wait_for(down(), timeout_s)
        return await self.ned()


async def _beat(conn, beating: asyncio.Event, stop: asyncio.Event) -> None:
    """The pymavlink ground station: GCS heartbeats at 10 Hz while ``beating``; reads and drops the rest."""
    while not stop.is_set():
        while conn.recv_match(blocking=False) is not None:
            pass
        if beating.is_set():
            conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        await asyncio.sleep(0.1)


async def _offboard_loss_lands_in_place(w: Watch) -> None:
    await w.param.set_param_int("COM_OBL_RC_ACT", 4)  # Land
    await w.take_off()
    offboard = OffboardAsync(w.drone)
    await offboard.set_velocity_ned(VelocityNedYaw(2.0, 0.0, 0.0, 0.0))
    await offboard.start()
    await w.until(lambda: FlightMode.OFFBOARD in w.modes, 5, "offboard")
    await asyncio.sleep(0.3)  # 3 s simulated at 2 m/s north
    offboard.destroy()  # MAVSDK's setpoint stream stops; the vehicle is told nothing
    await w.until(lambda: w.said("Offboard signal lost: switching to Land"), 5, "offboard loss")
    await w.until(lambda: w.modes[-1] == FlightMode.LAND, 3, "LAND")
    n, e, d = await w.landed_disarmed()
    assert n > 3.0 and abs(e) < 1.0 and abs(d) < 0.3  # where the stream stopped, not at home


async def _manual_control_loss_holds_then_lands(w: Watch) -> None:
    await w.param.set_param_int("NAV_RCL_ACT", 3)  # Land, after COM_FAIL_ACT_T (5 s) of Hold
    await w.take_off()
    manual = ManualControlAsync(w.drone)
    for _ in range(5):
        await manual.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
        await asyncio.sleep(0.01)
    await manual.start_position_control()
    for _ in range(15):  # 0.3 s wall, 3 s simulated of a third forward
        await manual.set_manual_control_input(0.3, 0.0, 0.5, 0.0)
        await asyncio.sleep(0.02)
    assert FlightMode.POSCTL in w.modes
    await w.until(lambda: w.delayed("Manual control lost: switching to Land"), 5, "manual loss")
    await w.until(lambda: w.modes[-1] == FlightMode.HOLD, 2, "HOLD")
    await w.until(lambda: w.said("Manual control lost: switching to Land"), 5, "Land after the delay")
    held = await w.ned()  # where the Hold stopped it
    await w.until(lambda: w.modes[-1] == FlightMode.LAND, 2, "LAND")
    n, e, d = await w.landed_disarmed()
    assert math.hypot(n - held[0], e - held[1]) < 1.0 and n > 1.0 and abs(d) < 0.3, (n, e, held)  # in place


async def _data_link_loss_returns_home(w: Watch, beating: asyncio.Event) -> None:
    await w.param.set_param_int("NAV_DLL_ACT", 2)  # Return
    beating.set()
    await w.take_off()
    lat, lon = _north_east_to_global(8.0, 4.0)
    await w.action.goto_location(lat, lon, 488.0 + 3.0, 0.0)
    await asyncio.sleep(0.4)
    beating.clear()  # the ground station goes silent
    await w.until(lambda: w.delayed("Data link lost: switching to Return"), 5, "link loss")
    await w.until(lambda: w.modes[-1] == FlightMode.HOLD, 2, "HOLD")  # the operator's 5 s to take over
    await w.until(lambda: w.said("Data link lost: switching to Return"), 5, "Return after the delay")
    await w.until(lambda: w.modes[-1] == FlightMode.RETURN_TO_LAUNCH, 2, "RETURN_TO_LAUNCH")
    n, e, d = await w.landed_disarmed(20.0)
    assert math.hypot(n, e) < 1.0 and abs(d) < 0.3  # at home
    await w.param.set_param_int("NAV_DLL_ACT", 0)
    beating.set()


async def _geofence_breach_holds(w: Watch) -> None:
    fence = GeofenceData([Polygon([Point(*_north_east_to_global(n, e)) for n, e in
                                   ((6.0, -3.0), (6.0, 3.0), (20.0, 3.0), (20.0, -3.0))], FenceType.EXCLUSION)], [])
    geofence = GeofenceAsync(w.drone)
    await geofence.upload_geofence(fence)
    await w.param.set_param_int("GF_ACTION", 2)  # Hold
    await w.take_off()
    lat, lon = _north_east_to_global(25.0, 0.0)  # beyond the zone: a goto the fence allows, a path it does not
    await w.action.goto_location(lat, lon, 488.0 + 3.0, 0.0)
    await w.until(lambda: w.said("Geofence: vehicle outside the fence: switching to Hold"), 5, "breach")
    await w.until(lambda: w.modes[-1] == FlightMode.HOLD, 2, "HOLD")
    await asyncio.sleep(0.5)  # 5 s simulated: it holds where it braked to, in the zone, short of the goto
    n, e, _ = await w.ned()
    assert 6.0 < n < 16.0 and abs(e) < 1.0
    await w.action.land()  # the operator takes over by a mode change (PX4: Hold allows it)
    await w.until(lambda: w.modes[-1] == FlightMode.LAND, 2, "LAND")
    n2, e2, d = await w.landed_disarmed()
    assert math.hypot(n2 - n, e2 - e) < 1.5 and abs(d) < 0.3
    await geofence.clear_geofence()


async def _battery_failure_lands(w: Watch) -> None:
    await w.param.set_param_int("COM_LOW_BAT_ACT", 2)  # Land at critical and emergency
    await w.take_off()
    start = await w.ned()
    await FailureAsync(w.drone).inject(FailureUnit.SYSTEM_BATTERY, FailureType.OFF, 0)  # the monitor reads empty
    await w.until(lambda: w.delayed("Emergency battery level, land immediately: switching to Land"), 5,
                  "battery")
    await w.until(lambda: w.said("Emergency battery level, land immediately: switching to Land"), 5, "Land")
    await w.until(lambda: w.modes[-1] == FlightMode.LAND, 2, "LAND")
    n, e, d = await w.landed_disarmed()
    assert math.hypot(n - start[0], e - start[1]) < 1.0 and abs(d) < 0.3  # in place, under where it took off
    with pytest.raises(Exception, match="DENIED"):
        await w.action.arm()  # PX4's preflight battery check: emergency
    await w.until(lambda: any("Arming denied: battery level emergency" in t for t in w.texts), 3, "arming refused")
    await FailureAsync(w.drone).inject(FailureUnit.SYSTEM_BATTERY, FailureType.OK, 0)


def test_each_failsafe_end_to_end_with_mavsdk(tmp_path: Path):
    params = tmp_path / "failsafe.params"
    params.write_text("".join(f"{k} {v}\n" for k, v in PARAMS.items()))
    gcs_port = free_udp_port()
    with vehicle_process("--param-file", str(params), "--out", f"127.0.0.1:{gcs_port}", speedup=10) as (_, _, port):
        conn = gcs(gcs_port)

        async def main() -> None:
            beating, stop = asyncio.Event(), asyncio.Event()
            beater = asyncio.ensure_future(_beat(conn, beating, stop))
            cfg = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
            try:
                async with Mavsdk(cfg) as mavsdk:
                    await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
                    drone = await mavsdk.first_autopilot(timeout_s=10)
                    assert drone is not None
                    w = Watch(drone)

                    async def healthy() -> None:
                        async for ok in w.tel.subscribe_health_all_ok():
                            if ok:
                                return
                    await asyncio.wait_for(healthy(), 10)
                    try:
                        await _offboard_loss_lands_in_place(w)
                        await _manual_control_loss_holds_then_lands(w)
                        await _data_link_loss_returns_home(w, beating)
                        await _geofence_breach_holds(w)
                        await _battery_failure_lands(w)
                    finally:
                        w.close()
            finally:
                stop.set()
                await beater

        try:
            asyncio.run(main())
        finally:
            conn.close()
