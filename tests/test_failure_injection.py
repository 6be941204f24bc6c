"""MAV_CMD_INJECT_FAILURE: MAVSDK's failure.inject against ``mavquad sim`` (disabled -> DENIED, GPS off ->
the failsafe descends, OK restores, a motor off on Model 2 -> the crash and its reason), and the link
itself off (pymavlink against an in-process vehicle: silence, then OK restores)."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.failure import FailureAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.failure import FailureError, FailureType, FailureUnit
from mavsdk.plugins.telemetry import FixType, FlightMode
from pymavlink.dialects.v20 import common as m

from .harness import InProcessVehicle, command, connect, gcs, vehicle_process, wait_for
from .mavsdk_client import until as _until

pytestmark = pytest.mark.timeout(60)


def test_mavsdk_failure_inject_gps_off_descends_and_motor_off_crashes(tmp_path):
    async def main(port: int) -> None:
        cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        async with Mavsdk(cfg) as mavsdk:
            await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            drone = await mavsdk.first_autopilot(timeout_s=10)
            assert drone is not None
            tel, action, failure, param = (TelemetryAsync(drone), ActionAsync(drone), FailureAsync(drone),
                                           ParamAsync(drone))
            texts: list[str] = []

            async def collect() -> None:
                async for s in tel.subscribe_status_text():
                    texts.append(s.text)
            collector = asyncio.ensure_future(collect())
            assert await param.get_param_int("SYS_FAILURE_EN") == 1  # from the parameter file (MAVSDK reads it once)
            with pytest.raises(FailureError):  # a unit this vehicle cannot fail
                await failure.inject(FailureUnit.SENSOR_AIRSPEED, FailureType.OFF, 0)
            assert await _until(tel.subscribe_health_all_ok(), bool, 10)
            await action.set_takeoff_altitude(10.0)
            await action.arm()
            await action.takeoff()
            assert await _until(tel.subscribe_position(), lambda p: p.relative_altitude_m > 9.5, 30)
            assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD, 10)

            await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
            assert await _until(tel.subscribe_gps_info(), lambda g: g.fix_type == FixType.NO_FIX, 5)
            assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.LAND, 5)  # Descend
            assert any("GPS lost: no position: switching to Descend" in t for t in texts)
            await failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0)
            assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD, 5)  # back to Hold
            assert await _until(tel.subscribe_gps_info(), lambda g: g.fix_type == FixType.FIX_3D, 5)

            await failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.OFF, 1)  # Model 2, three rotors left
            for _ in range(100):  # the N rotor's thrust is gone: Model 2 pitches over within a fraction of a second
                if any("Vehicle crashed" in t for t in texts):
                    break
                await asyncio.sleep(0.1)
            crash = [t for t in texts if "Vehicle crashed" in t]
            assert crash and "loss of control" in crash[0], texts  # the crash and its reason are told
            assert any("Failure injected: motor 1 off" in t for t in texts)
            collector.cancel()

    params = tmp_path / "failures.params"
    params.write_text("SYS_FAILURE_EN 1\n")
    with vehicle_process("--param-file", str(params), speedup=5) as (_, _, port):
        asyncio.run(main(port))


def test_link_off_silences_the_vehicle_and_ok_restores_it():
    with InProcessVehicle() as v:
        conn = gcs(v.gcs_port)
        try:
            connect(conn)
            link = m.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL
            assert command(conn, m.MAV_CMD_INJECT_FAILURE, link, m.FAILURE_TYPE_OFF, 0) == m.MAV_RESULT_DENIED
            assert wait_for(conn, "HEARTBEAT", 3)  # SYS_FAILURE_EN = 0 (PX4's default): nothing injected
            v.ap.set_param("SYS_FAILURE_EN", 1)
            assert command(conn, m.MAV_CMD_INJECT_FAILURE, link, m.FAILURE_TYPE_OFF, 0) == m.MAV_RESULT_ACCEPTED
            time.sleep(0.2)
            while conn.recv_match(blocking=False) is not None:  # what was already on its way
                pass
            heard = conn.recv_match(type=["HEARTBEAT", "ATTITUDE", "SYS_STATUS"], blocking=True, timeout=1.5)
            assert heard is None and v.link.stats["tx_link_failure"] > 20  # silent, though it flies on
            assert command(conn, m.MAV_CMD_INJECT_FAILURE, link, m.FAILURE_TYPE_OK, 0) == m.MAV_RESULT_ACCEPTED
            wait_for(conn, "HEARTBEAT", 3)
            bad = (m.MAV_CMD_INJECT_FAILURE, math.nan, m.FAILURE_TYPE_OFF, 0)
            assert command(conn, *bad) == m.MAV_RESULT_DENIED  # NaN unit
            assert command(conn, m.MAV_CMD_INJECT_FAILURE, m.FAILURE_UNIT_SYSTEM_MOTOR, 1, 9) == m.MAV_RESULT_DENIED
            assert command(conn, m.MAV_CMD_INJECT_FAILURE, m.FAILURE_UNIT_SENSOR_GPS, m.FAILURE_TYPE_SLOW, 0) \
                == m.MAV_RESULT_UNSUPPORTED
        finally:
            conn.close()
