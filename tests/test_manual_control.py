"""Manual flight (MANUAL_CONTROL) in Position, Altitude and Stabilized, as PX4 flies them.

pymavlink flies the in-process vehicle on a lockstep clock: every 50 ms of simulated time it sends
one MANUAL_CONTROL (as a joystick streams them) and then reads what the vehicle reported. MAVSDK's
ManualControl plugin flies a ``mavquad sim`` process the way a pilot would. docs/manual-control.md
is the behaviour checked here.
"""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.manual_control import ManualControlError
from mavsdk.plugins.telemetry import FlightMode, LandedState

from mavquad.autopilot.modes import Mode
from mavquad.clock import LockstepClock
from mavquad.mavlink.identity import custom_mode
from mavquad.mavlink.link import mavlink2 as m

from .harness import InProcessVehicle, LockstepGcs, command, connect, gcs, vehicle_process
from .mavsdk_client import until as _until

pytestmark = pytest.mark.timeout(120)

CENTRE = (0, 0, 500, 0)  # MANUAL_CONTROL x (pitch), y (roll), z (throttle), r (yaw)
STEP_S = 0.05  # simulated seconds between two inputs: a 20 Hz joystick
VEL_MANUAL, Z_UP, Z_DOWN, YAW_MAX_DEG, TILT_MAX_DEG = 10.0, 2.0, 1.0, 150.0, 35.0  # the defaults flown against


class Pilot(LockstepGcs):
    """A ground station with a joystick on a lockstep vehicle; keeps the latest of each message it reads."""

    def __init__(self, v: InProcessVehicle, clock: LockstepClock) -> None:
        self.v, self.clock = v, clock
        self.conn = gcs(v.gcs_port)
        connect(self.conn)
        self.target_s = v.ap.t_s
        self.sticks: tuple[int, int, int, int] | None = CENTRE  # None: the joystick is silent
        self.latest: dict[str, object] = {}
        self.texts: list[str] = []

    def fly(self, seconds: float, sticks: tuple[int, int, int, int] | None = CENTRE, *, target: int = 1) -> None:
        """Hold ``sticks`` for ``seconds`` of simulated time (None: send none, only a GCS heartbeat)."""
        self.sticks = sticks
        half_tick = 0.5 * self.v.ap.tick_s
        for _ in range(round(seconds / STEP_S)):
            self.target_s += STEP_S
            self.clock.advance(STEP_S)
            if sticks is None:
                self.conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # wakes the loop
            else:
                self.conn.mav.manual_control_send(target, *sticks, 0)
            deadline = time.monotonic() + 5
            while self.v.ap.t_s <= self.target_s - half_tick:
                assert time.monotonic() < deadline, "the vehicle stopped advancing"
                time.sleep(0.0002)
            self.drain()

    def drain(self) -> None:
        time.sleep(0.002)  # the messages of the last tick are on their way
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            kind = msg.get_type()
            self.latest[kind] = msg
            if kind == "STATUSTEXT":
                self.texts.append(msg.text)

    # what the vehicle reported: harness.LockstepGcs
    def attitude_deg(self) -> tuple[float, float, float, float]:
        a = self.latest["ATTITUDE"]
        return (math.degrees(a.roll), math.degrees(a.pitch), math.degrees(a.yaw) % 360.0,  # type: ignore[attr-defined]
                math.degrees(a.yawspeed))  # type: ignore[attr-defined]

    def said(self, fragment: str) -> bool:
        return any(fragment in t for t in self.texts)


@pytest.fixture
def pilot():
    clock = LockstepClock()
    with InProcessVehicle(clock=clock) as v:
        p = Pilot(v, clock)
        p.fly(0.2)
        yield p
        p.conn.close()


def _airborne(p: Pilot, mode: Mode = Mode.POSCTL) -> None:
    """Position mode, arm, full throttle to about 8 m, centre; then ``mode``."""
    assert p.set_mode(Mode.POSCTL) == m.MAV_RESULT_ACCEPTED
    assert command(p.conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    p.fly(4.0, (0, 0, 1000, 0))
    p.fly(3.0)
    if mode is not Mode.POSCTL:
        assert p.set_mode(mode) == m.MAV_RESULT_ACCEPTED


def _heading_deg(vn: float, ve: float) -> float:
    return math.degrees(math.atan2(ve, vn)) % 360.0


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


# ------------------------------------------------------------------------------------------ entry
@pytest.mark.parametrize("mode", [Mode.POSCTL, Mode.ALTCTL, Mode.STABILIZED])
def test_entry_needs_sticks_arriving(pilot, mode):
    p = pilot
    p.fly(1.0, None)  # the joystick has been silent for longer than COM_RC_LOSS_T
    assert p.set_mode(mode) == m.MAV_RESULT_DENIED
    assert p.said("No manual control input")
    p.fly(0.1)
    assert p.set_mode(mode) == m.MAV_RESULT_ACCEPTED
    p.fly(0.1)
    assert p.mode() == custom_mode(mode)


# ------------------------------------------------------------------------------------------ Position
def test_position_takeoff_climb_forward_brake_hold_yaw_land(pilot):
    p = pilot
    assert p.set_mode(Mode.POSCTL) == m.MAV_RESULT_ACCEPTED
    assert command(p.conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED  # armed in Position
    p.fly(1.0, (0, 0, 600, 0))  # above centre but below PX4's 65 % takeoff threshold: stays down
    assert p.ned()[2] == pytest.approx(0.0, abs=0.01)
    assert p.latest["EXTENDED_SYS_STATE"].landed_state == m.MAV_LANDED_STATE_ON_GROUND  # type: ignore[attr-defined]

    p.fly(3.0, (0, 0, 1000, 0))  # full throttle: takes off and climbs at MPC_Z_VEL_MAX_UP
    assert p.ned()[5] == pytest.approx(-Z_UP, abs=0.05)
    p.fly(4.0)  # centred: stops climbing and holds the altitude
    z_hold = p.ned()[2]
    assert z_hold < -4.0
    p.fly(3.0)
    x0, _, z, vn, ve, vd = p.ned()
    assert z == pytest.approx(z_hold, abs=0.05) and math.hypot(vn, ve, vd) < 0.05

    p.fly(15.0, (1000, 0, 500, 0))  # full forward, heading north: MPC_VEL_MANUAL along the heading
    _, _, z, vn, ve, vd = p.ned()
    assert vn == pytest.approx(VEL_MANUAL, abs=0.3) and abs(ve) < 0.1
    assert z == pytest.approx(z_hold, abs=0.5)
    p.fly(8.0)  # let go: brakes to a stop, then holds where it stopped
    x1, y1, _, vn, ve, _ = p.ned()
    assert math.hypot(vn, ve) < 0.05 and x1 > x0 + 100
    p.fly(5.0)
    x2, y2, z, *_ = p.ned()
    assert math.hypot(x2 - x1, y2 - y1) < 0.1 and z == pytest.approx(z_hold, abs=0.2)

    p.fly(5.0, (0, 0, 500, 1000))  # full yaw right: MPC_MAN_Y_MAX once settled, in place
    yaw_a = p.attitude_deg()[2]
    p.fly(1.0, (0, 0, 500, 1000))
    yaw_b, rate = p.attitude_deg()[2:]
    assert (yaw_b - yaw_a) % 360.0 == pytest.approx(YAW_MAX_DEG, rel=0.03)
    assert rate == pytest.approx(YAW_MAX_DEG, rel=0.03)
    p.fly(4.0)  # let go: the heading is held
    heading = p.attitude_deg()[2]
    p.fly(2.0)
    assert _angle_diff(p.attitude_deg()[2], heading) < 1.0
    x3, y3, *_ = p.ned()
    assert math.hypot(x3 - x2, y3 - y2) < 1.0  # turned on the spot

    p.fly(15.0, (1000, 0, 500, 0))  # forward flies along the new heading
    _, _, _, vn, ve, _ = p.ned()
    assert math.hypot(vn, ve) == pytest.approx(VEL_MANUAL, abs=0.3)
    assert _angle_diff(_heading_deg(vn, ve), heading) < 2.0
    p.fly(8.0)
    assert math.hypot(*p.ned()[3:5]) < 0.05

    p.fly(4.0, (0, 0, 0, 0))  # throttle down: sinks at MPC_Z_VEL_MAX_DN ...
    assert p.ned()[5] == pytest.approx(Z_DOWN, abs=0.05)
    p.fly(abs(p.ned()[2]) + 4.0, (0, 0, 0, 0))  # ... lands; the land detector disarms
    assert p.said("Landing detected") and not p.armed()
    assert p.ned()[2] == pytest.approx(0.0, abs=0.05)


# ------------------------------------------------------------------------------------------ Altitude
def test_altitude_tilt_at_full_stick_drifts_and_holds_altitude(pilot):
    p = pilot
    _airborne(p, Mode.ALTCTL)
    z_hold = p.ned()[2]
    p.fly(3.0, (0, 1000, 500, 0))  # full right: tilted MPC_MAN_TILT_MAX, accelerating east
    roll, pitch, *_ = p.attitude_deg()
    # the stick asks tan(MPC_MAN_TILT_MAX) g sideways; the paper PD makes asin(a / u1) of it, u1 growing
    # a little while it holds the altitude (PX4's thrust vector gives exactly MPC_MAN_TILT_MAX)
    assert roll == pytest.approx(TILT_MAX_DEG, abs=1.5) and abs(pitch) < 1.0
    assert p.ned()[4] > 10.0
    assert p.ned()[2] == pytest.approx(z_hold, abs=0.5)
    p.fly(1.0)  # let go: level again, but no position hold: it keeps its momentum (no drag in the model)
    speed = math.hypot(*p.ned()[3:5])
    p.fly(3.0)
    roll, pitch, *_ = p.attitude_deg()
    assert abs(roll) < 1.0 and abs(pitch) < 1.0
    assert math.hypot(*p.ned()[3:5]) > 0.8 * speed
    assert p.ned()[2] == pytest.approx(z_hold, abs=0.5)
    p.fly(4.0, (0, 0, 1000, 0))  # the throttle is a climb rate, as in Position
    assert p.ned()[5] == pytest.approx(-Z_UP, abs=0.05)


# ------------------------------------------------------------------------------------------ Stabilized
def test_stabilized_hover_throttle_hovers_and_sticks_are_tilt(pilot):
    p = pilot
    _airborne(p, Mode.STABILIZED)
    z0 = p.ned()[2]
    p.fly(3.0)  # throttle centred = MPC_THR_HOVER (MPC_THR_CURVE 0): hovers, no altitude loop
    assert abs(p.ned()[5]) < 0.1 and p.ned()[2] == pytest.approx(z0, abs=0.3)
    p.fly(1.5, (-500, 0, 500, 0))  # half back: pitched up by half MPC_MAN_TILT_MAX
    roll, pitch, *_ = p.attitude_deg()
    assert pitch == pytest.approx(TILT_MAX_DEG / 2, abs=1.0) and abs(roll) < 1.0
    p.fly(1.0, (0, 0, 1000, 0))  # full throttle: MPC_THR_MAX, climbs hard
    assert p.ned()[5] < -2.0


# ------------------------------------------------------------------------------------------ loss and bad input
def test_loss_of_sticks_takes_nav_rcl_act_after_com_rc_loss_t(pilot):
    p = pilot
    _airborne(p)
    p.set_param("COM_FAIL_ACT_T", 0.0)  # the action at once, not after PX4's Hold delay
    for action, mode in ((1, Mode.HOLD), (3, Mode.LAND), (2, Mode.RTL)):
        p.set_param("NAV_RCL_ACT", action, is_int=True)
        p.fly(0.2)
        assert p.set_mode(Mode.POSCTL) == m.MAV_RESULT_ACCEPTED
        p.fly(0.35, None)  # silent, but not yet for COM_RC_LOSS_T (0.5 s)
        assert p.mode() == custom_mode(Mode.POSCTL)
        p.texts.clear()
        p.fly(0.3, None)
        assert p.mode() == custom_mode(mode), action
        assert p.said("Manual control lost")


def test_bad_manual_control_changes_nothing(pilot):
    p = pilot
    _airborne(p)
    p.set_param("NAV_RCL_ACT", 1, is_int=True)  # Hold on loss: stays where it is
    x0, y0, z0, *_ = p.ned()
    stats = p.v.link.stats
    bad_range, other = stats["rx_bad_manual_control"], stats["rx_other_system"]
    p.fly(1.0, (1000, 0, 500, 0), target=42)  # another system's full forward
    p.fly(1.0, (1000, 1001, 500, 0))  # roll out of range
    p.fly(1.0, (1000, 0, -1, 0))  # throttle below PX4's 0..1000
    p.fly(1.0, (1000, 0, 500, -32768))
    assert stats["rx_other_system"] - other == 20 and stats["rx_bad_manual_control"] - bad_range == 60
    x, y, z, *_ = p.ned()
    assert math.hypot(x - x0, y - y0) < 0.1 and z == pytest.approx(z0, abs=0.1)  # not one was flown
    assert p.mode() == custom_mode(Mode.HOLD) and p.said("Manual control lost")  # nor counted as input


def test_unused_axis_reads_centred(pilot):
    p = pilot
    _airborne(p)
    x0, y0, z0, *_ = p.ned()
    p.fly(3.0, (0x7FFF, 0x7FFF, 0x7FFF, 0x7FFF))  # INT16_MAX: every axis "invalid", as a joystick without them
    x, y, z, *_ = p.ned()
    assert p.mode() == custom_mode(Mode.POSCTL)
    assert math.hypot(x - x0, y - y0) < 0.1 and z == pytest.approx(z0, abs=0.1)
    p.fly(3.0, (1000, 0x7FFF, 0x7FFF, 0x7FFF))  # the axes it has still fly
    assert p.ned()[3] > 3.0


# ------------------------------------------------------------------------------------------ MAVSDK


def test_mavsdk_manual_control_position_and_altitude():
    """MAVSDK's ManualControl as a pilot uses it: stream sticks, arm, climb on throttle, fly forward,
    let go and it holds; Altitude mode; land on low throttle. COM_RC_LOSS_T is raised to 2 s of
    simulated time because the sticks stream at 50 Hz of wall time and the vehicle runs 10x."""
    with vehicle_process(speedup=10) as (_, _, port):
        async def body(drone) -> None:
            tel, action, manual, param = TelemetryAsync(drone), ActionAsync(drone), ManualControlAsync(drone), \
                ParamAsync(drone)
            assert await _until(tel.subscribe_health_all_ok(), bool, 10)
            await param.set_param_float("COM_RC_LOSS_T", 2.0)
            with pytest.raises(ManualControlError):  # MAVSDK itself refuses before any input was set
                await manual.start_position_control()
            sticks = [0.0, 0.0, 0.5, 0.0]  # x forward, y right, z throttle 0..1, r yaw

            async def stream() -> None:
                while True:
                    await manual.set_manual_control_input(*sticks)
                    await asyncio.sleep(0.02)

            streamer = asyncio.create_task(stream())
            try:
                await asyncio.sleep(0.3)
                await action.arm()
                await manual.start_position_control()
                assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.POSCTL, 5)
                sticks[2] = 1.0  # climb
                await _until(tel.subscribe_position(), lambda p: p.relative_altitude_m > 6.0, 10)
                sticks[2] = 0.5  # centred: stops climbing
                await _until(tel.subscribe_velocity_ned(), lambda v: abs(v.down_m_s) < 0.02, 10)
                alt = (await tel.position()).relative_altitude_m
                sticks[0] = 1.0  # forward
                await _until(tel.subscribe_velocity_ned(), lambda v: v.north_m_s > 5.0, 10)
                sticks[0] = 0.0  # let go: brakes and holds
                await _until(tel.subscribe_velocity_ned(), lambda v: math.hypot(v.north_m_s, v.east_m_s) < 0.05, 15)
                here = (await tel.position_velocity_ned()).position
                await asyncio.sleep(0.5)  # 5 s of hold
                there = (await tel.position_velocity_ned()).position
                assert math.hypot(there.north_m - here.north_m, there.east_m - here.east_m) < 0.2
                assert here.north_m > 3.0 and (await tel.position()).relative_altitude_m == pytest.approx(alt, abs=0.3)
                await manual.start_altitude_control()
                assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.ALTCTL, 5)
                sticks[2] = 0.0  # land on low throttle
                assert await _until(tel.subscribe_landed_state(), lambda s: s == LandedState.ON_GROUND, 20)
                assert await _until(tel.subscribe_armed(), lambda a: not a, 10) is False
            finally:
                streamer.cancel()

        async def session() -> None:
            cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(cfg) as mavsdk:
                await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
                drone = await mavsdk.first_autopilot(timeout_s=10)
                assert drone is not None, "MAVSDK found no autopilot"
                await body(drone)

        asyncio.run(session())
