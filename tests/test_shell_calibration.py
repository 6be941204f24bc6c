"""The MAVLink shell (SERIAL_CONTROL) and MAV_CMD_PREFLIGHT_CALIBRATION, through MAVSDK's plugins and pymavlink.

The vehicle is an in-process server on real loopback sockets; every wait has a timeout.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Iterator

import pytest
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.calibration import CalibrationAsync
from mavsdk.asyncio.plugins.shell import ShellAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.calibration import CalibrationError, CalibrationResult
from mavsdk.plugins.shell import Device
from pymavlink import mavutil

from mavquad.autopilot.tunables import TUNABLES

from .harness import InProcessVehicle, command, connect, gcs, wait_for
from .mavsdk_client import session as _mavsdk

pytestmark = pytest.mark.timeout(120)
m = mavutil.mavlink
CAL = m.MAV_CMD_PREFLIGHT_CALIBRATION
PROMPT = "nsh> "


@pytest.fixture(scope="module")
def vehicle() -> Iterator[InProcessVehicle]:
    with InProcessVehicle() as v:
        yield v


@pytest.fixture
def conn(vehicle: InProcessVehicle):
    c = gcs(vehicle.gcs_port)
    try:
        connect(c)
        yield c
    finally:
        c.close()


# ---------------------------------------------------------------------------- shell: pymavlink
def _shell(conn, text: str, flags: int = m.SERIAL_CONTROL_FLAG_RESPOND, device: int = m.SERIAL_CONTROL_DEV_SHELL,
           count: int | None = None) -> None:
    raw = text.encode()
    conn.mav.serial_control_send(device, flags, 0, 0, len(raw) if count is None else count,
                                 list(raw.ljust(70, b"\0")))


def _shell_output(conn, until: str, timeout_s: float = 5.0) -> tuple[str, list[int]]:
    """Shell output up to and including ``until``, and the size of each message it came in."""
    text, sizes = "", []
    end = time.monotonic() + timeout_s
    while until not in text:
        msg = wait_for(conn, "SERIAL_CONTROL", max(0.05, end - time.monotonic()))
        assert msg.device == m.SERIAL_CONTROL_DEV_SHELL and msg.flags & m.SERIAL_CONTROL_FLAG_REPLY  # type: ignore[attr-defined]
        sizes.append(msg.count)  # type: ignore[attr-defined]
        text += bytes(msg.data[:msg.count]).decode()  # type: ignore[attr-defined]
    return text, sizes


def test_shell_commands_and_px4_formats(conn, vehicle: InProcessVehicle):
    _shell(conn, "")  # RESPOND without data opens the console
    banner, _ = _shell_output(conn, PROMPT)
    assert "NuttShell (NSH)" in banner
    _shell(conn, "param show MPC_*\r\n")  # MAVProxy's line end
    out, sizes = _shell_output(conn, "parameters used.\n" + PROMPT)
    assert max(sizes) == 70 and len(sizes) > 2  # a long answer in 70-byte pieces
    listed = [t for t in TUNABLES if not math.isnan(vehicle.ap.values[t.name])]
    index = [t.name for t in listed].index("MPC_XY_CRUISE")
    assert out.startswith("param show MPC_*\n")  # typed bytes are echoed
    assert "Symbols: x = used, + = saved, * = unsaved\n" in out
    assert f"x   MPC_XY_CRUISE [{index},{index}] : {vehicle.ap.values['MPC_XY_CRUISE']:.4f}\n" in out
    assert "MIS_TAKEOFF_ALT" not in out and f" {len(listed)}/{len(listed)} parameters used." in out
    _shell(conn, "param show sim_model\n")  # case-insensitive, exact; integers without decimals
    out, _ = _shell_output(conn, PROMPT)
    assert f"SIM_MODEL [{[t.name for t in listed].index('SIM_MODEL')}," in out and ": 2\n" in out
    _shell(conn, "ver all\n")
    out, _ = _shell_output(conn, PROMPT)
    assert "mavquad 0.1.0" in out and "SITL" in out and "Model 2 (full)" in out
    _shell(conn, "commander status\n")
    out, _ = _shell_output(conn, PROMPT)
    assert "Armed: no" in out and "Navigation mode: HOLD" in out and "Landed state: ON_GROUND" in out
    assert "% remaining" in out
    _shell(conn, "reboot\n")
    out, _ = _shell_output(conn, PROMPT)
    assert "nsh: reboot: command not found" in out


def test_shell_ignores_what_px4_ignores(conn):
    _shell(conn, "help\n", device=m.SERIAL_CONTROL_DEV_TELEM1)  # only the shell device is served
    _shell(conn, "help\n", flags=m.SERIAL_CONTROL_FLAG_RESPOND | m.SERIAL_CONTROL_FLAG_REPLY)  # a reply is no request
    _shell(conn, "help\n", count=200)  # more than the 70 bytes the message has
    with pytest.raises(AssertionError):
        wait_for(conn, "SERIAL_CONTROL", 1.0)
    _shell(conn, "help\n")
    out, _ = _shell_output(conn, "commander status")
    assert "help usage" in out


# ---------------------------------------------------------------------------- shell: MAVSDK
def test_mavsdk_shell_help_and_param_show(vehicle: InProcessVehicle):
    async def body(drone) -> None:
        shell = ShellAsync(drone)
        received: list[str] = []

        async def collect() -> None:
            async for r in shell.subscribe_receive():
                received.append(r.data)

        task = asyncio.ensure_future(collect())
        try:
            async def until(text: str) -> str:
                while text not in "".join(received):
                    await asyncio.sleep(0.02)
                return "".join(received)

            await asyncio.sleep(0.2)  # the subscription must exist before the command (MAVSDK)
            await shell.send("help", Device.SHELL)
            out = await asyncio.wait_for(until("ver all"), 10)
            assert "param show" in out and "commander status" in out
            received.clear()
            await shell.send("param show MPC_XY_CRUISE", Device.SHELL)
            out = await asyncio.wait_for(until("parameters used."), 10)
            i = [t.name for t in TUNABLES if not math.isnan(vehicle.ap.values[t.name])].index("MPC_XY_CRUISE")
            assert f"MPC_XY_CRUISE [{i},{i}] : {vehicle.ap.values['MPC_XY_CRUISE']:.4f}" in out
            received.clear()
            await shell.send("frobnicate " + "x" * 100, Device.SHELL)  # MAVSDK sends it in 70-byte pieces
            out = await asyncio.wait_for(until("command not found"), 10)
            assert "nsh: frobnicate: command not found" in out
        finally:
            task.cancel()

    asyncio.run(_mavsdk(vehicle.gcs_port, body))


# ---------------------------------------------------------------------------- calibration: MAVSDK
def test_mavsdk_calibrations_progress_and_complete(vehicle: InProcessVehicle):
    async def body(drone) -> None:
        cal = CalibrationAsync(drone)

        async def run(gen) -> list[float]:
            progress = []
            async for result, data in gen:
                if result == CalibrationResult.NEXT and data.has_progress:
                    progress.append(data.progress)
            return progress

        gyro = await asyncio.wait_for(run(cal.calibrate_gyro()), 15)
        assert len(gyro) >= 10 and gyro == sorted(gyro) and gyro[-1] == pytest.approx(1.0)
        accel = await asyncio.wait_for(run(cal.calibrate_accelerometer()), 15)
        assert accel and accel == sorted(accel)
        level = await asyncio.wait_for(run(cal.calibrate_level_horizon()), 15)
        assert level[-1] == pytest.approx(1.0)
        mag = await asyncio.wait_for(run(cal.calibrate_magnetometer()), 15)
        assert len(mag) >= 6 and mag == sorted(mag)

    asyncio.run(_mavsdk(vehicle.gcs_port, body))


def test_calibration_is_refused_while_armed():
    with InProcessVehicle() as v:
        async def body(drone) -> None:
            tel = TelemetryAsync(drone)
            await ActionAsync(drone).arm()
            async for armed in tel.subscribe_armed():
                if armed:
                    break
            with pytest.raises(CalibrationError) as refused:
                async for _ in CalibrationAsync(drone).calibrate_gyro():
                    pass
            assert refused.value.result == CalibrationResult.FAILED_ARMED  # MAVSDK checks before asking

        asyncio.run(asyncio.wait_for(_mavsdk(v.gcs_port, body), 60))
        conn = gcs(v.gcs_port)  # the vehicle refuses by itself too, as PX4: TEMPORARILY_REJECTED
        try:
            connect(conn)
            assert v.ap.armed
            assert command(conn, CAL, 1) == m.MAV_RESULT_TEMPORARILY_REJECTED
            text = wait_for(conn, "STATUSTEXT", 3, lambda s: "Calibration" in s.text)
            assert "armed" in text.text  # type: ignore[attr-defined]
        finally:
            conn.close()


# ---------------------------------------------------------------------------- calibration: pymavlink
def _texts(conn, until: str, timeout_s: float = 5.0) -> list[str]:
    texts: list[str] = []
    end = time.monotonic() + timeout_s
    while not texts or until not in texts[-1]:
        texts.append(wait_for(conn, "STATUSTEXT", max(0.05, end - time.monotonic())).text)  # type: ignore[attr-defined]
    return texts


def test_calibration_sequences_cancel_and_refusals(conn):
    assert command(conn, CAL, 0, 0, 0, 0, 1) == m.MAV_RESULT_ACCEPTED  # accelerometer, six sides
    texts = _texts(conn, "[cal] calibration done: accel")
    assert texts[0] == "[cal] calibration started: 2 accel"
    assert texts[1] == "[cal] pending: back front left right up down"
    assert "[cal] down orientation detected" in texts and "[cal] down side result: [0.000 0.000 -9.807]" in texts
    assert sum("side done, rotate to a different side" in t for t in texts) == 6
    assert texts.index("[cal] pending: back front left right up") > texts.index("[cal] down side done, "
                                                                                 "rotate to a different side")
    assert command(conn, CAL, 1) == m.MAV_RESULT_ACCEPTED
    assert _texts(conn, "[cal] progress <10>")[0] == "[cal] calibration started: 2 gyro"
    assert command(conn, CAL, 0, 0, 0, 0, 2) == m.MAV_RESULT_TEMPORARILY_REJECTED  # one at a time
    assert "gyro calibration running" in _texts(conn, "Calibration denied")[-1]
    assert command(conn, CAL) == m.MAV_RESULT_ACCEPTED  # all zero: cancel
    after = _texts(conn, "[cal] calibration cancelled")
    assert not any("done" in t for t in after)
    with pytest.raises(AssertionError):  # nothing follows a cancelled calibration
        wait_for(conn, "STATUSTEXT", 0.5, lambda s: s.text.startswith("[cal]"))
    assert command(conn, CAL) == m.MAV_RESULT_ACCEPTED  # cancel with nothing running: a no-op, as PX4
    assert command(conn, CAL, math.inf) == m.MAV_RESULT_DENIED
    assert command(conn, CAL, math.nan) == m.MAV_RESULT_ACCEPTED  # NaN is "not asked": all zero, a no-op
    assert command(conn, CAL, 0, 0, 1) == m.MAV_RESULT_UNSUPPORTED  # barometer
    assert command(conn, CAL, 0, 0, 0, 0, 2) == m.MAV_RESULT_ACCEPTED
    assert _texts(conn, "[cal] calibration done: level")[-2] == "[cal] progress <100>"
