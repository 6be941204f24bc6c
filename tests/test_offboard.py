"""Offboard (PX4's OFFBOARD mode): SET_POSITION_TARGET_* / SET_ATTITUDE_TARGET flown by the vehicle.

pymavlink plays the companion computer on the in-process vehicle with a lockstep clock: every
``STEP_S`` of simulated time it sends its setpoint (as an offboard API streams them) and reads what
the vehicle reported, so entry, loss and failsafe timing are checked on simulated time. MAVSDK's own
offboard integration scenarios (mavlink/MAVSDK src/integration_tests/offboard_*.cpp) then fly a
``mavquad sim`` process through the Offboard plugin, checking where the vehicle went.
docs/offboard.md is the behaviour checked here.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import random
import time
from collections.abc import Callable

import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.offboard import OffboardAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.offboard import (
    AccelerationNed,
    Attitude,
    AttitudeRate,
    OffboardError,
    PositionNedYaw,
    VelocityBodyYawspeed,
    VelocityNedYaw,
)
from mavsdk.plugins.telemetry import FlightMode

from mavquad.autopilot.modes import Mode
from mavquad.clock import LockstepClock
from mavquad.mavlink.identity import custom_mode
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.offboard import AX, AY, AZ, FORCE, VX, VY, VZ, YAW, YAW_RATE, OffboardService, X, Y, Z
from mavquad.mavlink.units import quaternion

from .harness import InProcessVehicle, LockstepGcs, command, connect, gcs, vehicle_process
from .mavsdk_client import until as _until

pytestmark = pytest.mark.timeout(120)

STEP_S = 0.05  # simulated seconds between two setpoints: a 20 Hz companion
HOME_AMSL = 488.0
XY_VEL_MAX, Z_UP, Z_DOWN, TILT_MAX_DEG = 12.0, 2.0, 1.0, 45.0  # the defaults flown against
# the type masks MAVSDK's offboard_impl.cpp sends
POSITION = VX | VY | VZ | AX | AY | AZ | YAW_RATE
VELOCITY = X | Y | Z | AX | AY | AZ | YAW_RATE
POS_VEL = AX | AY | AZ | YAW_RATE
POS_VEL_ACC = YAW_RATE
ACCELERATION = X | Y | Z | VX | VY | VZ | YAW | YAW_RATE
BODY_VELOCITY = X | Y | Z | AX | AY | AZ | YAW  # with MAV_FRAME_BODY_NED
ATT_ONLY = 0b111  # SET_ATTITUDE_TARGET: body rates ignored
RATES_ONLY = 0b10000000  # attitude ignored

Send = Callable[[object], None]


def local(mask: int, pos=(0.0, 0.0, 0.0), vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0), yaw=0.0, yaw_rate=0.0,
          frame: int = m.MAV_FRAME_LOCAL_NED, target: tuple[int, int] = (1, 1)) -> Send:
    return lambda c: c.mav.set_position_target_local_ned_send(0, *target, frame, mask, *pos, *vel, *acc, yaw,
                                                              yaw_rate)


def attitude(roll_deg=0.0, pitch_deg=0.0, yaw_deg=0.0, thrust=0.5, q=None, mask=ATT_ONLY,
             rates_deg=(0.0, 0.0, 0.0), target: tuple[int, int] = (1, 1)) -> Send:
    q = q or quaternion(*(math.radians(a) for a in (roll_deg, pitch_deg, yaw_deg)))
    rates = [math.radians(r) for r in rates_deg]
    return lambda c: c.mav.set_attitude_target_send(0, *target, mask, q, *rates, thrust)


class Companion(LockstepGcs):
    """An offboard computer on a lockstep vehicle; keeps the latest of each message it reads."""

    def __init__(self, v: InProcessVehicle, clock: LockstepClock) -> None:
        self.v, self.clock = v, clock
        self.conn = gcs(v.gcs_port)
        connect(self.conn)
        self.target_s = v.ap.t_s
        self.latest: dict[str, object] = {}
        self.texts: list[str] = []  # whole STATUSTEXTs (chunks joined)
        self._chunks: dict[int, str] = {}
        self.track: list[tuple[float, ...]] = []  # (t, n, e, d, vn, ve, vd) of every LOCAL_POSITION_NED

    def fly(self, seconds: float, send: Send | None = None, until: Callable[[Companion], bool] | None = None) -> None:
        """Stream ``send`` every STEP_S for ``seconds`` of simulated time (None: stream nothing, only a GCS
        heartbeat); with ``until``, stop as soon as it holds and fail if it never does."""
        half_tick = 0.5 * self.v.ap.tick_s
        for _ in range(round(seconds / STEP_S)):
            self.target_s += STEP_S
            self.clock.advance(STEP_S)
            if send is None:
                self.conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # wakes the loop
            else:
                send(self.conn)
            deadline = time.monotonic() + 5
            while self.v.ap.t_s <= self.target_s - half_tick:
                assert time.monotonic() < deadline, "the vehicle stopped advancing"
                time.sleep(0.0002)
            self.drain()
            if until is not None and until(self):
                return
        assert until is None, f"not reached within {seconds} s"

    def drain(self) -> None:
        time.sleep(0.002)  # the messages of the last tick are on their way
        while (msg := self.conn.recv_match(blocking=False)) is not None:
            kind = msg.get_type()
            self.latest[kind] = msg
            if kind == "STATUSTEXT":
                text = self._chunks.pop(msg.id, "") + msg.text
                if msg.id and len(msg.text) == 50:
                    self._chunks[msg.id] = text  # more to come
                else:
                    self.texts.append(text)
            elif kind == "LOCAL_POSITION_NED":
                self.track.append((msg.time_boot_ms / 1000, msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz))

    # what the vehicle reported: harness.LockstepGcs
    def near(self, n: float, e: float, d: float, tol: float = 0.1) -> bool:
        x, y, z, *vel = self.ned()
        return math.dist((x, y, z), (n, e, d)) < tol and math.hypot(*vel) < 0.1

    def attitude_deg(self) -> tuple[float, float, float]:
        a = self.latest["ATTITUDE"]
        return math.degrees(a.roll), math.degrees(a.pitch), math.degrees(a.yaw) % 360.0  # type: ignore[attr-defined]

    def said(self, fragment: str) -> int:
        return sum(fragment in t for t in self.texts)

    def service(self) -> OffboardService:
        return next(s for s in self.v.server.services if isinstance(s, OffboardService))


@pytest.fixture
def companion():
    clock = LockstepClock()
    with InProcessVehicle(clock=clock) as v:
        c = Companion(v, clock)
        c.fly(0.2)
        yield c
        c.conn.close()


def _offboard_at(c: Companion, n: float = 0.0, e: float = 0.0, d: float = -5.0, yaw: float = 0.0) -> None:
    """Arm, take off (AUTO) to 5 m, stream a position setpoint there, switch to OFFBOARD, settle at (n, e, d)."""
    assert command(c.conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert command(c.conn, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 6, HOME_AMSL + 5.0) == m.MAV_RESULT_ACCEPTED
    c.fly(10.0, until=lambda c: c.ned()[2] < -4.9)
    here = local(POSITION, (0.0, 0.0, -5.0))
    c.fly(0.2, here)
    assert c.set_mode(Mode.OFFBOARD) == m.MAV_RESULT_ACCEPTED
    c.fly(0.1, here)
    assert c.mode() == custom_mode(Mode.OFFBOARD)
    c.fly(30.0, local(POSITION, (n, e, d), yaw=yaw), until=lambda c: c.near(n, e, d, 0.05))


def _angle_diff(a: float, b: float) -> float:
    return abs((a - b + 180.0) % 360.0 - 180.0)


# ------------------------------------------------------------------------------------------ entry
def test_entry_needs_a_setpoint_from_the_last_half_second(companion):
    c = companion
    assert c.set_mode(Mode.OFFBOARD) == m.MAV_RESULT_DENIED  # nothing ever came
    assert c.said("No offboard signal")
    c.fly(0.05, local(POSITION, (0.0, 0.0, -3.0)))
    c.fly(0.6)  # the last setpoint is older than a 2 Hz period
    assert c.set_mode(Mode.OFFBOARD) == m.MAV_RESULT_DENIED
    c.fly(0.05, local(VELOCITY, vel=(math.nan, 0.0, 0.0)))  # a bad one is no sign of life
    assert c.set_mode(Mode.OFFBOARD) == m.MAV_RESULT_DENIED
    c.fly(0.05, local(POSITION, (0.0, 0.0, -3.0)))  # MAVSDK: one setpoint, then start() at once
    assert c.set_mode(Mode.OFFBOARD) == m.MAV_RESULT_ACCEPTED
    c.fly(0.1, local(POSITION, (0.0, 0.0, -3.0)))
    assert c.mode() == custom_mode(Mode.OFFBOARD)


def test_offboard_while_disarmed_then_arm_takes_off_only_when_asked_to_climb(companion):
    """PX4: offboard may be selected disarmed while setpoints stream; armed on the ground the rotors idle
    until a setpoint asks to climb."""
    c = companion
    c.fly(0.3, local(POSITION, (0.0, 0.0, 0.0)))
    assert c.set_mode(Mode.OFFBOARD) == m.MAV_RESULT_ACCEPTED
    assert command(c.conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    c.fly(2.0, local(POSITION, (0.0, 0.0, 0.0)))  # where it stands: stays down, rotors idle
    assert c.armed() and c.mode() == custom_mode(Mode.OFFBOARD)
    assert c.ned()[2] == pytest.approx(0.0, abs=0.01)
    assert c.latest["EXTENDED_SYS_STATE"].landed_state == m.MAV_LANDED_STATE_ON_GROUND  # type: ignore[attr-defined]
    c.fly(10.0, local(POSITION, (0.0, 0.0, -3.0)), until=lambda c: c.near(0.0, 0.0, -3.0))  # asks to climb
    assert c.latest["EXTENDED_SYS_STATE"].landed_state == m.MAV_LANDED_STATE_IN_AIR  # type: ignore[attr-defined]
    c.fly(8.0, local(VELOCITY, vel=(0.0, 0.0, 1.0)), until=lambda c: not c.armed())  # sinks, lands, disarms
    assert c.said("Landing detected") and c.ned()[2] == pytest.approx(0.0, abs=0.05)


# ------------------------------------------------------------------------------------------ each kind of setpoint
def test_position_and_echo(companion):
    c = companion
    _offboard_at(c, 6.0, -4.0, -7.0, yaw=math.radians(90))
    assert _angle_diff(c.attitude_deg()[2], 90.0) < 1.0
    c.fly(1.0, local(POSITION, (6.0, -4.0, -7.0), yaw=math.radians(90)))
    echo = c.latest["POSITION_TARGET_LOCAL_NED"]
    assert (echo.x, echo.y, echo.z) == pytest.approx((6.0, -4.0, -7.0), abs=0.01)  # type: ignore[attr-defined]
    assert echo.yaw == pytest.approx(math.radians(90), abs=1e-3)  # type: ignore[attr-defined]
    assert echo.coordinate_frame == m.MAV_FRAME_LOCAL_NED  # type: ignore[attr-defined]
    assert echo.type_mask == AX | AY | AZ | YAW_RATE  # position (so velocity) and yaw tracked  # type: ignore[attr-defined]
    assert c.latest["ATTITUDE_TARGET"].type_mask == 0b11000111  # not an attitude setpoint  # type: ignore[attr-defined]


def test_a_far_position_is_flown_at_the_speed_limits(companion):
    c = companion
    _offboard_at(c)
    start = len(c.track)
    c.fly(20.0, local(POSITION, (60.0, 0.0, -12.0)), until=lambda c: c.near(60.0, 0.0, -12.0, 0.1))
    track = np.array(c.track[start:])
    speed = np.hypot(track[:, 4], track[:, 5])
    assert speed.max() == pytest.approx(XY_VEL_MAX, abs=0.6)  # a dash at MPC_XY_VEL_MAX, not 30 m/s
    assert -track[:, 6].max() <= Z_UP + 0.1
    assert track[:, 1].max() < 60.0 + 0.5  # brakes to arrive: at most a small overshoot


def test_velocity_ned_and_body_and_yaw_rate(companion):
    c = companion
    _offboard_at(c, yaw=math.radians(90))
    c.fly(4.0, local(VELOCITY, vel=(2.0, -1.0, -0.5), yaw=math.radians(90)))
    _, _, _, vn, ve, vd = c.ned()
    assert (vn, ve, vd) == pytest.approx((2.0, -1.0, -0.5), abs=0.05)
    echo = c.latest["POSITION_TARGET_LOCAL_NED"]
    assert echo.type_mask == X | Y | Z | AX | AY | AZ | YAW_RATE  # velocity and yaw  # type: ignore[attr-defined]
    assert (echo.vx, echo.vy, echo.vz) == pytest.approx((2.0, -1.0, -0.5), abs=1e-3)  # type: ignore[attr-defined]
    c.fly(4.0, local(BODY_VELOCITY, vel=(3.0, 0.0, 0.0), frame=m.MAV_FRAME_BODY_NED))  # facing east: forward = east
    _, _, _, vn, ve, vd = c.ned()
    assert (vn, ve, vd) == pytest.approx((0.0, 3.0, 0.0), abs=0.05)
    c.fly(3.0, local(BODY_VELOCITY, frame=m.MAV_FRAME_BODY_NED))  # still: stops and does not drift
    x0 = c.ned()[:3]
    c.fly(3.0, local(BODY_VELOCITY, frame=m.MAV_FRAME_BODY_NED))
    assert math.dist(c.ned()[:3], x0) < 0.02
    yaw0 = c.attitude_deg()[2]
    c.fly(4.0, local(BODY_VELOCITY, yaw_rate=math.radians(30), frame=m.MAV_FRAME_BODY_NED))
    yaw1 = c.attitude_deg()[2]
    c.fly(2.0, local(BODY_VELOCITY, yaw_rate=math.radians(30), frame=m.MAV_FRAME_BODY_NED))
    assert (c.attitude_deg()[2] - yaw1) % 360.0 == pytest.approx(60.0, abs=2.0)  # 30 deg/s
    assert (yaw1 - yaw0) % 360.0 > 90.0
    assert math.dist(c.ned()[:3], x0) < 0.1  # turned on the spot


def test_position_velocity_acceleration_track_a_moving_target(companion):
    """MAVSDK's set_position_velocity_ned / _acceleration_ned: a target circling at 2 m/s, flown with its
    velocity (and acceleration) fed forward."""
    c = companion
    _offboard_at(c, 5.0, 0.0, -5.0)
    t0 = c.v.ap.t_s
    radius, w = 5.0, 0.4

    def circling(mask: int) -> Send:
        def send(conn: object) -> None:
            t = c.v.ap.t_s - t0
            pos = (radius * math.cos(w * t), radius * math.sin(w * t), -5.0)
            vel = (-radius * w * math.sin(w * t), radius * w * math.cos(w * t), 0.0)
            acc = (-radius * w * w * math.cos(w * t), -radius * w * w * math.sin(w * t), 0.0)
            local(mask, pos, vel, acc)(conn)
        return send

    for mask in (POS_VEL, POS_VEL_ACC):
        c.fly(5.0, circling(mask))
        start = len(c.track)
        c.fly(8.0, circling(mask))
        errors = [math.dist((n, e, d), (radius * math.cos(w * (t - t0)), radius * math.sin(w * (t - t0)), -5.0))
                  for t, n, e, d, *_ in c.track[start:]]
        assert max(errors) < 0.25, mask


def test_acceleration_only_as_offboard_acceleration_cpp(companion):
    """offboard_acceleration.cpp: 1 m/s^2 north for 3 s, then zero: no velocity loop, the speed is kept."""
    c = companion
    _offboard_at(c)
    c.fly(3.0, local(ACCELERATION, acc=(1.0, 0.0, 0.0)))
    vn = c.ned()[3]
    assert vn == pytest.approx(3.0, abs=0.4)  # Model 2 loses a little to its rotor drag
    c.fly(2.0, local(ACCELERATION))
    assert c.ned()[3] == pytest.approx(vn, abs=0.5) and c.ned()[3] > 2.0  # coasts
    echo = c.latest["POSITION_TARGET_LOCAL_NED"]
    assert echo.type_mask == ACCELERATION  # type: ignore[attr-defined]
    c.fly(3.0, local(ACCELERATION, acc=(-1.0, 0.0, 0.0)))  # as much back: about stopped
    assert abs(c.ned()[3]) < 0.6


@pytest.mark.parametrize("frame, alt", [(m.MAV_FRAME_GLOBAL_INT, HOME_AMSL + 6.0),
                                        (m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 6.0),
                                        (m.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT, 6.0)])
def test_global_position_in_each_altitude_frame(companion, frame, alt):
    c = companion
    _offboard_at(c)
    lat, lon = c.v.ap.home.to_global(8.0, -3.0)
    send: Send = lambda conn: conn.mav.set_position_target_global_int_send(  # noqa: E731
        0, 1, 1, frame, POSITION, round(lat * 1e7), round(lon * 1e7), alt, 0, 0, 0, 0, 0, 0, 0.0, 0.0)
    c.fly(20.0, send, until=lambda c: c.near(8.0, -3.0, -6.0, 0.05))
    pos = c.latest["GLOBAL_POSITION_INT"]
    assert pos.relative_alt == pytest.approx(6000, abs=60)  # type: ignore[attr-defined]


def _back_to(c: Companion, d: float = -20.0) -> None:
    """Position control again: stop over the vehicle's point at ``d`` (attitude setpoints hold no altitude)."""
    n, e = c.ned()[:2]
    c.fly(30.0, local(POSITION, (n, e, d)), until=lambda c: c.near(n, e, d, 0.3))


def test_attitude_and_body_rates_with_their_limits(companion):
    c = companion
    _offboard_at(c, d=-20.0)
    c.fly(2.0, attitude(roll_deg=15.0, thrust=0.5))
    roll, pitch, _ = c.attitude_deg()
    assert roll == pytest.approx(15.0, abs=0.5) and abs(pitch) < 0.5
    assert c.ned()[4] > 2.0  # rolled right: moving east
    echo = c.latest["ATTITUDE_TARGET"]
    assert echo.type_mask == 0b11  # attitude and thrust (and yaw-rate feed-forward) tracked  # type: ignore[attr-defined]
    assert echo.q == pytest.approx(quaternion(math.radians(15.0), 0.0, 0.0), abs=1e-4)  # type: ignore[attr-defined]
    assert echo.thrust == pytest.approx(0.5, abs=1e-3)  # type: ignore[attr-defined]
    _back_to(c)
    pitches = []
    for _ in range(30):  # asks 80 deg nose down: MPC_TILTMAX_AIR at most (then braked at MPC_XY_VEL_MAX)
        c.fly(STEP_S, attitude(pitch_deg=-80.0, thrust=0.5))
        pitches.append(c.attitude_deg()[1])
    assert min(pitches) == pytest.approx(-TILT_MAX_DEG, abs=2.0)
    _back_to(c)
    tilts = []
    for _ in range(60):  # MAVSDK's flip (360 deg/s of roll): stopped at the tilt limit, no flip here
        c.fly(STEP_S, attitude(mask=RATES_ONLY, rates_deg=(360.0, 0.0, 0.0), thrust=0.25))
        tilts.append(abs(c.attitude_deg()[0]))
    assert c.v.ap.crashed is None and 30.0 < max(tilts) < TILT_MAX_DEG + 8.0
    _back_to(c)
    yaw0 = c.attitude_deg()[2]
    c.fly(4.0, attitude(mask=RATES_ONLY, rates_deg=(0.0, 0.0, 45.0), thrust=0.5))
    assert c.latest["ATTITUDE"].yawspeed == pytest.approx(math.radians(45.0), abs=0.02)  # type: ignore[attr-defined]
    assert c.latest["ATTITUDE_TARGET"].type_mask == RATES_ONLY  # type: ignore[attr-defined]
    assert (c.attitude_deg()[2] - yaw0) % 360.0 > 90.0
    c.fly(3.0, attitude(thrust=0.0))  # no thrust: sinks no faster than MPC_Z_VEL_MAX_DN
    assert c.ned()[5] == pytest.approx(Z_DOWN, abs=0.1) and c.v.ap.crashed is None


def test_random_setpoint_streams_never_crash(companion):
    """Every kind of setpoint, at random, far past the limits: clipped and flown, never a crash."""
    c = companion
    _offboard_at(c, d=-30.0)
    rng = random.Random(7)
    u = rng.uniform
    for _ in range(30):
        kind = rng.randrange(5)
        if kind == 0:
            send = local(POSITION, (u(-60, 60), u(-60, 60), u(-45, -20)), yaw=u(-3, 3))
        elif kind == 1:
            mask = (VELOCITY & ~YAW_RATE) | (YAW if rng.random() < 0.5 else 0)  # with a yaw rate, maybe a yaw
            send = local(mask, vel=(u(-20, 20), u(-20, 20), u(-5, 5)), yaw=u(-3, 3), yaw_rate=u(-7, 7))
        elif kind == 2:
            send = local(ACCELERATION, acc=(u(-15, 15), u(-15, 15), u(-10, 10)))
        elif kind == 3:
            send = attitude(u(-90, 90), u(-90, 90), u(-180, 180), u(0.2, 1.0), rates_deg=(0, 0, u(-400, 400)),
                            mask=0b011)
        else:
            send = attitude(mask=RATES_ONLY, rates_deg=(u(-720, 720), u(-720, 720), u(-720, 720)), thrust=u(0.2, 1))
        c.fly(round(u(0.5, 3.0), 2), send)
        assert c.v.ap.crashed is None and c.mode() == custom_mode(Mode.OFFBOARD)
        if c.ned()[2] > -10.0:  # keep clear of the ground (a fast tilted touchdown is the sender's crash)
            c.fly(30.0, local(POSITION, (c.ned()[0], c.ned()[1], -30.0)), until=lambda c: c.ned()[2] < -25.0)
    assert max(math.hypot(p[4], p[5]) for p in c.track) < XY_VEL_MAX + 3.0


# ------------------------------------------------------------------------------------------ bad input
BAD: list[tuple[str, Send, str]] = [
    ("NaN x", local(POSITION, (math.nan, 0.0, -5.0)), "NaN or infinite"),
    ("inf vz", local(VELOCITY, vel=(0.0, 0.0, math.inf)), "NaN or infinite"),
    ("NaN yaw", local(POSITION, (20.0, 0.0, -5.0), yaw=math.nan), "NaN or infinite"),
    ("local offset frame", local(POSITION, (20.0, 0.0, 0.0), frame=m.MAV_FRAME_LOCAL_OFFSET_NED), "frame 7 unsup"),
    ("body offset frame", local(POSITION, (20.0, 0.0, 0.0), frame=m.MAV_FRAME_BODY_OFFSET_NED), "frame 9 unsup"),
    ("global frame in local", local(POSITION, (20.0, 0.0, -5.0), frame=m.MAV_FRAME_GLOBAL), "frame 0 unsupported"),
    ("x without y", local(POSITION | Y, (20.0, 0.0, -5.0)), "x and y position"),
    ("z only", local(X | Y | VX | VY | VZ | AX | AY | AZ | YAW | YAW_RATE, (0.0, 0.0, -20.0)), "x/y has no"),
    ("nothing set", local(0x0DFF, (20.0, 0.0, -5.0)), "invalid"),
    ("force", local(X | Y | Z | VX | VY | VZ | YAW | YAW_RATE | FORCE, acc=(5.0, 0.0, 0.0)), "force not supported"),
    ("body position only", local(POSITION, (20.0, 0.0, 0.0), frame=m.MAV_FRAME_BODY_NED), "invalid"),
    ("other component", local(POSITION, (20.0, 0.0, -5.0), target=(1, 5)), ""),
    ("other system", local(POSITION, (20.0, 0.0, -5.0), target=(2, 1)), ""),
    ("global bad frame", lambda c: c.mav.set_position_target_global_int_send(
        0, 1, 1, m.MAV_FRAME_LOCAL_NED, POSITION, 473980000, 85460000, 5.0, 0, 0, 0, 0, 0, 0, 0, 0), "frame 1"),
    ("global bad latitude", lambda c: c.mav.set_position_target_global_int_send(
        0, 1, 1, m.MAV_FRAME_GLOBAL_INT, POSITION, 950000000, 85460000, 500.0, 0, 0, 0, 0, 0, 0, 0, 0), "latitude"),
    ("non-unit quaternion", attitude(q=[0.5, 0.0, 0.0, 0.0]), "not a unit quaternion"),
    ("NaN quaternion", attitude(q=[math.nan, 0.0, 0.0, 0.0]), "NaN or infinite"),
    ("NaN thrust", attitude(thrust=math.nan), "NaN or infinite"),
    ("attitude and rates ignored", attitude(mask=RATES_ONLY | 0b11), "neither an attitude"),
]


@pytest.mark.parametrize("what, bad, text", BAD, ids=[b[0] for b in BAD])
def test_bad_setpoints_change_nothing(companion, what, bad, text):
    c = companion
    _offboard_at(c)
    hold = local(POSITION, (0.0, 0.0, -5.0))
    before = sum(c.service().dropped.values()), c.v.link.stats["rx_offboard_other_target"]

    def both(conn: object) -> None:  # the good stream goes on at 10 Hz, the bad message arrives 20 times a second
        bad(conn)
        if round(c.v.ap.t_s / STEP_S) % 2 == 0:
            hold(conn)

    c.fly(3.0, both)
    assert c.near(0.0, 0.0, -5.0, 0.02) and c.mode() == custom_mode(Mode.OFFBOARD)
    if what in ("other component", "other system"):
        assert c.v.link.stats["rx_offboard_other_target"] + c.v.link.stats["rx_other_system"] > before[1]
    else:
        assert sum(c.service().dropped.values()) >= before[0] + 60
        assert c.said(text) == 1  # one STATUSTEXT for 60 bad messages: no flood


def test_bad_setpoints_alone_do_not_keep_offboard_alive(companion):
    c = companion
    _offboard_at(c)
    c.fly(1.5, BAD[0][1])  # only NaN setpoints: no sign of life
    assert c.mode() == custom_mode(Mode.HOLD) and c.said("Offboard signal lost")


# ------------------------------------------------------------------------------------------ loss and leaving
def test_stream_loss_takes_com_obl_rc_act_after_com_of_loss_t(companion):
    c = companion
    _offboard_at(c)
    hold = local(POSITION, (0.0, 0.0, -5.0))
    for action, mode in ((0, Mode.HOLD), (5, Mode.HOLD), (4, Mode.LAND), (3, Mode.RTL), (7, Mode.LAND)):
        c.set_param("COM_OBL_RC_ACT", action, is_int=True)
        if c.mode() != custom_mode(Mode.OFFBOARD):
            c.fly(0.3, hold)  # back up and into offboard
            assert c.set_mode(Mode.OFFBOARD) == m.MAV_RESULT_ACCEPTED
            c.fly(20.0, hold, until=lambda c: c.near(0.0, 0.0, -5.0, 0.2))
        c.fly(0.2, hold)
        c.texts.clear()
        c.fly(0.9)  # silent for 0.95 s since the last setpoint: not yet COM_OF_LOSS_T (1.0 s simulated)
        assert c.mode() == custom_mode(Mode.OFFBOARD), action
        c.fly(0.15)
        assert c.mode() == custom_mode(mode), action  # 0 Position: not available without sticks, so Hold
        assert c.said("Offboard signal lost")
    c.set_param("COM_OF_LOSS_T", 2.5)
    c.fly(0.3, hold)
    assert c.set_mode(Mode.OFFBOARD) == m.MAV_RESULT_ACCEPTED
    c.fly(20.0, hold, until=lambda c: c.near(0.0, 0.0, -5.0, 0.2))
    c.fly(2.4)
    assert c.mode() == custom_mode(Mode.OFFBOARD)
    c.fly(0.2)
    assert c.mode() == custom_mode(Mode.LAND)


def test_any_mode_change_leaves_offboard(companion):
    c = companion
    _offboard_at(c)
    far = local(POSITION, (30.0, 0.0, -5.0))
    assert c.set_mode(Mode.HOLD) == m.MAV_RESULT_ACCEPTED  # as MAVSDK's offboard.stop()
    c.fly(3.0, far)  # setpoints keep coming, but the vehicle holds
    assert c.mode() == custom_mode(Mode.HOLD) and c.near(0.0, 0.0, -5.0, 0.05)
    assert c.latest["POSITION_TARGET_LOCAL_NED"].type_mask == AX | AY | AZ | YAW_RATE  # type: ignore[attr-defined]
    assert c.set_mode(Mode.OFFBOARD) == m.MAV_RESULT_ACCEPTED
    c.fly(1.0, far)
    assert c.ned()[3] > 1.0  # offboard again: heading for it
    assert command(c.conn, m.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == m.MAV_RESULT_ACCEPTED
    c.fly(1.0, far)
    assert c.mode() == custom_mode(Mode.LAND)
    c.fly(20.0, far, until=lambda c: c.said("Landing detected"))  # brakes, descends and lands, not following
    assert c.ned()[0] < 10.0 and c.ned()[2] == pytest.approx(0.0, abs=0.05)


# ------------------------------------------------------------------------------------------ MAVSDK


@pytest.fixture(scope="module")
def sim():
    """One ``mavquad sim`` process shared by the MAVSDK scenarios (each leaves it flying in Hold)."""
    with vehicle_process(speedup=5) as (_, _, port):
        yield port


async def _drone(port: int, stack: contextlib.AsyncExitStack):
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    mavsdk = await stack.enter_async_context(Mavsdk(cfg))
    await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
    drone = await mavsdk.first_autopilot(timeout_s=10)
    assert drone is not None
    tel, action, offboard = TelemetryAsync(drone), ActionAsync(drone), OffboardAsync(drone)
    assert await _until(tel.subscribe_health_all_ok(), bool, 10)
    if not await tel.in_air():
        await action.set_takeoff_altitude(10.0)
        await action.arm()
        await action.takeoff()
        await _until(tel.subscribe_position(), lambda p: p.relative_altitude_m > 9.5, 30)
    return tel, offboard


def _mavsdk(port: int, scenario) -> None:
    async def main() -> None:
        async with contextlib.AsyncExitStack() as stack:
            tel, offboard = await _drone(port, stack)
            await scenario(tel, offboard)
            await offboard.stop()  # Hold
            assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD, 5)

    asyncio.run(main())


async def _sample(tel, seconds: float, every_s: float, step=None) -> list:
    """(wall time, position_velocity_ned) every ``every_s`` for ``seconds``, calling ``step(t)`` before each."""
    out, t0 = [], time.monotonic()
    for _ in range(round(seconds / every_s)):
        if step is not None:
            await step(time.monotonic() - t0)
        out.append((time.monotonic() - t0, await tel.position_velocity_ned()))
        await asyncio.sleep(every_s)
    return out


def test_mavsdk_velocity_ned_sine(sim):
    """offboard_velocity.cpp (NED): yaw right, then a sine of north velocity; the measured velocity follows."""
    async def scenario(tel, offboard) -> None:
        with pytest.raises(OffboardError):
            await offboard.start()  # no setpoint yet: MAVSDK refuses
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 90.0))
        await offboard.start()
        assert await offboard.is_active()
        assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.OFFBOARD, 5)
        await _until(tel.subscribe_heading(), lambda h: abs(h.heading_deg - 90.0) < 2.0, 10)
        period_wall = 8.0 / 5  # 8 s of simulated time at speedup 5
        said = []

        async def step(t: float) -> None:
            said.append((t, 3.0 * math.sin(2 * math.pi * t / period_wall)))
            await offboard.set_velocity_ned(VelocityNedYaw(said[-1][1], 0.0, 0.0, 90.0))

        seen = [(t, pv.velocity.north_m_s) for t, pv in await _sample(tel, 1.5 * period_wall, 0.02, step)]
        # compare after the first quarter period, allowing the loop's lag (a fraction of a second simulated)
        t_s, v_s = np.array(said).T
        for lag in np.linspace(0.0, 0.2, 21):
            errors = [abs(v - np.interp(t - lag, t_s, v_s)) for t, v in seen if t > period_wall / 4]
            if max(errors) < 0.5:
                break
        else:
            pytest.fail(f"north velocity does not follow the sine: max error {max(errors):.2f} m/s")
        assert max(v for _, v in seen) > 2.5 and min(v for _, v in seen) < -2.5

    _mavsdk(sim, scenario)


def test_mavsdk_velocity_body_circle(sim):
    """offboard_velocity.cpp (body): 5 m/s forward and 60 deg/s: a circle of radius v / omega."""
    async def scenario(tel, offboard) -> None:
        await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await offboard.set_velocity_body(VelocityBodyYawspeed(5.0, 0.0, 0.0, 60.0))
        await asyncio.sleep(8.0 / 5)  # settle into the turn (8 s simulated)
        pts = [(pv.position.north_m, pv.position.east_m) for _, pv in await _sample(tel, 6.0 / 5, 0.02)]
        x, y = np.array(pts).T
        cx, cy, k = np.linalg.lstsq(np.c_[2 * x, 2 * y, np.ones(len(x))], x * x + y * y, rcond=None)[0]
        radius = math.sqrt(k + cx * cx + cy * cy)
        spread = np.hypot(x - cx, y - cy)
        # PX4 flies 4.77 m; here the reference's MPC_ACC_HOR_MAX (5 m/s^2 < v w = 5.2) tightens it to a / w^2
        assert radius == pytest.approx(5.0 / math.radians(60.0), rel=0.08)
        assert spread.max() - spread.min() < 0.3  # a circle, not a spiral
        arc = np.unwrap(np.arctan2(y - cy, x - cx))
        assert abs(arc[-1] - arc[0]) > math.radians(200)  # 300 degrees flown in 6 s (some at the start)
        await offboard.set_velocity_body(VelocityBodyYawspeed(0.0, 0.0, 0.0, 0.0))
        await asyncio.sleep(2.0 / 5)

    _mavsdk(sim, scenario)


def test_mavsdk_position_square(sim):
    """offboard_position.cpp: the corners of its square (and heights), each reached with its heading."""
    async def scenario(tel, offboard) -> None:
        await offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -10.0, 0.0))
        await offboard.start()
        for corner in ((10, 0, -10, 270), (0, -10, -20, 180), (-10, 0, -30, 90), (0, 10, -20, 0), (0, 0, -10, 0)):
            await offboard.set_position_ned(PositionNedYaw(*corner))
            pv = await _until(tel.subscribe_position_velocity_ned(),
                              lambda pv, c=corner: math.dist((pv.position.north_m, pv.position.east_m,
                                                              pv.position.down_m), c[:3]) < 0.2, 20)
            assert pv is not None, corner
            heading = await _until(tel.subscribe_heading(),
                                   lambda h, c=corner: _angle_diff(h.heading_deg, c[3]) < 3.0, 10)
            assert heading is not None, corner

    _mavsdk(sim, scenario)


def test_mavsdk_attitude_and_rates(sim):
    """offboard_attitude.cpp, without the flips (the tilt stops at MPC_TILTMAX_AIR): the tilt reached and
    the motion it makes, a yaw turn by rate, level again."""
    async def scenario(tel, offboard) -> None:
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 0.0, 0.5))
        await offboard.start()
        await offboard.set_attitude(Attitude(0.0, 0.0, 0.0, 0.5))
        await _until(tel.subscribe_attitude_euler(), lambda a: abs(a.yaw_deg) < 2, 10)  # facing north
        await offboard.set_attitude(Attitude(0.0, -10.0, 0.0, 0.52))  # nose down: forward, north
        await asyncio.sleep(2.0 / 5)
        att = await _until(tel.subscribe_attitude_euler(), lambda a: True, 2)
        assert att.pitch_deg == pytest.approx(-10.0, abs=1.0) and abs(att.roll_deg) < 1.0
        vel = (await tel.position_velocity_ned()).velocity
        assert vel.north_m_s > 1.0 and abs(vel.east_m_s) < 0.3
        await offboard.set_attitude_rate(AttitudeRate(360.0, 0.0, 0.0, 0.25))  # the flip's roll rate
        await asyncio.sleep(1.0 / 5)
        att = await _until(tel.subscribe_attitude_euler(), lambda a: True, 2)
        assert abs(att.roll_deg) < TILT_MAX_DEG + 8.0
        await offboard.set_attitude(Attitude(0.0, 0.0, 90.0, 0.5))
        await _until(tel.subscribe_attitude_euler(),
                     lambda a: abs(a.roll_deg) < 2 and abs(a.pitch_deg) < 2 and _angle_diff(a.yaw_deg, 90) < 3, 10)
        await offboard.set_attitude_rate(AttitudeRate(0.0, 0.0, 45.0, 0.5))
        rate = await _until(tel.subscribe_attitude_angular_velocity_body(),
                            lambda r: abs(r.yaw_rad_s - math.radians(45.0)) < 0.03, 10)
        assert rate is not None
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))  # a velocity setpoint brakes to a stop
        await _until(tel.subscribe_position_velocity_ned(), lambda pv: math.hypot(
            pv.velocity.north_m_s, pv.velocity.east_m_s) < 0.2, 20)

    _mavsdk(sim, scenario)


def test_mavsdk_acceleration(sim):
    """offboard_acceleration.cpp: north, still, east, still (1 m/s^2, 3 s each): the velocity it builds."""
    async def scenario(tel, offboard) -> None:
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await offboard.start()
        await asyncio.sleep(1.0 / 5)
        await offboard.set_acceleration_ned(AccelerationNed(1.0, 0.0, 0.0))
        await asyncio.sleep(3.0 / 5)
        v = (await tel.position_velocity_ned()).velocity
        assert v.north_m_s == pytest.approx(3.0, abs=0.6) and abs(v.east_m_s) < 0.3
        await offboard.set_acceleration_ned(AccelerationNed(0.0, 1.0, 0.0))
        await asyncio.sleep(3.0 / 5)
        v = (await tel.position_velocity_ned()).velocity
        assert v.east_m_s == pytest.approx(3.0, abs=0.6) and v.north_m_s > 2.0  # kept its north speed
        await offboard.set_velocity_ned(VelocityNedYaw(0.0, 0.0, 0.0, 0.0))
        await _until(tel.subscribe_position_velocity_ned(), lambda pv: math.hypot(
            pv.velocity.north_m_s, pv.velocity.east_m_s) < 0.2, 20)

    _mavsdk(sim, scenario)
