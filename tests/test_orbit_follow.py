"""Orbit (MAV_CMD_DO_ORBIT, ORBIT_EXECUTION_STATUS) and follow-me (FOLLOW_TARGET) against real vehicles.

pymavlink flies one in-process vehicle (real loopback sockets) through the orbit checks and the
follow-me hold/loss checks, each test putting the vehicle into the state it needs; MAVSDK flies a
``mavquad sim`` process through ``Action.do_orbit`` and the FollowMe plugin. What is measured
(radius, speed, heading, follow distance, angle, height) comes from the vehicle's own telemetry.
"""

from __future__ import annotations

import asyncio
import itertools
import math
import time
from collections.abc import Callable

import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.follow_me import FollowMeAsync
from mavsdk.asyncio.plugins.param import ParamAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.action import OrbitYawBehavior
from mavsdk.plugins.follow_me import Config, TargetLocation
from mavsdk.plugins.telemetry import FlightMode

from mavquad.clock import PacedClock
from mavquad.geo import GeoOrigin
from mavquad.mavlink.link import mavlink2 as m

from .harness import InProcessVehicle, command, connect, gcs, vehicle_process, wait_for
from .mavsdk_client import until as _until

pytestmark = pytest.mark.timeout(120)

HOME = GeoOrigin(47.397742, 8.545594, 488.0)
NAN = math.nan
INT32_MAX = 0x7FFFFFFF
ACCEPTED, DENIED, REJECTED = m.MAV_RESULT_ACCEPTED, m.MAV_RESULT_DENIED, m.MAV_RESULT_TEMPORARILY_REJECTED
HOLD_MODE, ORBIT_MODE, FOLLOW_MODE = 4 << 16 | 3 << 24, 3 << 16 | 1 << 24, 4 << 16 | 8 << 24
CENTRE_NE, RADIUS, SPEED, ALT_AMSL = (15.0, 0.0), 10.0, 3.0, 500.0  # the pymavlink circle: 12 m above home
SPEEDUP = 25.0  # in-process vehicle
MAVSDK_SPEEDUP = 6.0


# ----------------------------------------------------------------------------- pymavlink helpers
@pytest.fixture(scope="module")
def flying():
    """One in-process vehicle, airborne at 10 m; each test brings it into the state it needs."""
    with InProcessVehicle(PacedClock(SPEEDUP)) as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        assert command(conn, m.MAV_CMD_NAV_TAKEOFF, *[NAN] * 6, HOME.alt_m + 10.0) == ACCEPTED
        wait_for(conn, "GLOBAL_POSITION_INT", 20, lambda g: g.relative_alt > 9800)
        yield v, conn
        conn.close()


def _mode(conn, custom: int, timeout_s: float = 5.0) -> None:
    wait_for(conn, "HEARTBEAT", timeout_s, lambda h: h.get_srcSystem() == 1 and h.custom_mode == custom)


def _hold(conn) -> None:
    assert command(conn, m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 3) == ACCEPTED
    _mode(conn, HOLD_MODE)


def _stopped(conn) -> m.MAVLink_message:
    """The first LOCAL_POSITION_NED at which the vehicle has (almost) stopped."""
    return wait_for(conn, "LOCAL_POSITION_NED", 10, lambda p: math.hypot(p.vx, p.vy, p.vz) < 0.05)


def _orbit(conn, r: float, v: float, yaw: float, lat_e7: int = INT32_MAX, lon_e7: int = INT32_MAX,
           alt: float = NAN, *, frame: int = m.MAV_FRAME_GLOBAL_INT, orbits: float = NAN) -> int:
    """DO_ORBIT as COMMAND_INT; the ACK's result."""
    conn.mav.command_int_send(1, 1, frame, m.MAV_CMD_DO_ORBIT, 0, 0, r, v, yaw, orbits, lat_e7, lon_e7, alt)
    return int(wait_for(conn, "COMMAND_ACK", 3, lambda a: a.command == m.MAV_CMD_DO_ORBIT).result)


def _centre_e7() -> tuple[int, int]:
    lat, lon = HOME.to_global(*CENTRE_NE)
    return round(lat * 1e7), round(lon * 1e7)


def _circle_errors(p: m.MAVLink_message, centre=CENTRE_NE, radius=RADIUS) -> tuple[float, float]:
    """(distance from the circle, tangential speed: > 0 clockwise) of one LOCAL_POSITION_NED."""
    dn, de = p.x - centre[0], p.y - centre[1]
    d = math.hypot(dn, de)
    return d - radius, (-de * p.vx + dn * p.vy) / d


def _on_circle(conn, speed: float = SPEED, centre=CENTRE_NE, radius=RADIUS, timeout_s: float = 10.0) -> None:
    """Wait until 2 s of simulated time in a row are on the circle at ``speed``."""
    since: int | None = None

    def ok(p) -> bool:
        nonlocal since
        err, v_t = _circle_errors(p, centre, radius)
        if abs(err) > 0.05 or abs(v_t - speed) > 0.03:
            since = None
            return False
        since = since if since is not None else p.time_boot_ms
        return p.time_boot_ms - since >= 2000

    wait_for(conn, "LOCAL_POSITION_NED", timeout_s, ok)


def _standard_orbit(conn) -> None:
    """The reference circle (10 m round a point 15 m north of home, 12 m up, 3 m/s clockwise, facing the
    centre), flown until the vehicle is on it at speed."""
    assert _orbit(conn, RADIUS, SPEED, 0, *_centre_e7(), ALT_AMSL) == ACCEPTED
    _mode(conn, ORBIT_MODE)
    _on_circle(conn)


def _samples(conn, sim_s: float, since_s: float = 0.0) -> list[tuple[m.MAVLink_message, float]]:
    """``sim_s`` of simulated time of LOCAL_POSITION_NED from ``since_s`` on (older ones, still queued, are
    skipped), each with the heading at its instant (the latest ATTITUDE advanced by its yaw rate)."""
    out: list[tuple[m.MAVLink_message, float]] = []
    att = None
    t_end: float | None = None
    deadline = time.monotonic() + sim_s / SPEEDUP * 4 + 5
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=["LOCAL_POSITION_NED", "ATTITUDE"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.time_boot_ms < since_s * 1000:
            continue
        if msg.get_type() == "ATTITUDE":
            att = msg
            continue
        if att is None:
            continue
        yaw = att.yaw + att.yawspeed * (msg.time_boot_ms - att.time_boot_ms) * 1e-3
        out.append((msg, yaw))
        t_end = t_end or msg.time_boot_ms + sim_s * 1000
        if msg.time_boot_ms >= t_end:
            return out
    raise AssertionError(f"no {sim_s} s of telemetry")


def _deg(a: float) -> float:
    return math.degrees(math.remainder(a, 2 * math.pi))


def _turned(samples: list[tuple[m.MAVLink_message, float]], centre=CENTRE_NE) -> float:
    """Angle the vehicle went round the centre (rad, > 0 clockwise), unwrapped."""
    phases = [math.atan2(p.y - centre[1], p.x - centre[0]) for p, _ in samples]
    return sum(math.remainder(b - a, 2 * math.pi) for a, b in itertools.pairwise(phases))


# ----------------------------------------------------------------------------- orbit, pymavlink
def test_orbit_is_refused_on_the_ground_and_follow_me_when_disarmed():
    with InProcessVehicle(PacedClock(SPEEDUP)) as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        lat, lon = _centre_e7()
        assert _orbit(conn, RADIUS, SPEED, 0, lat, lon, ALT_AMSL) == REJECTED  # disarmed
        text = wait_for(conn, "STATUSTEXT", cond=lambda s: "Orbit" in s.text)
        assert "not flying" in text.text
        assert command(conn, m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 8) == DENIED
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == ACCEPTED
        assert _orbit(conn, RADIUS, SPEED, 0, lat, lon, ALT_AMSL) == REJECTED  # armed, still on the ground
        _mode(conn, HOLD_MODE)
        assert wait_for(conn, "EXTENDED_SYS_STATE").landed_state == m.MAV_LANDED_STATE_ON_GROUND
        conn.close()


def test_bad_orbit_parameters_are_denied_and_change_nothing(flying):
    v, conn = flying
    _hold(conn)
    lat, lon = _centre_e7()
    cases: list[tuple[str, Callable[[], int]]] = [
        ("radius 0", lambda: _orbit(conn, 0.0, SPEED, 0, lat, lon, ALT_AMSL)),
        ("radius inf", lambda: _orbit(conn, math.inf, SPEED, 0, lat, lon, ALT_AMSL)),
        ("radius below 1 m", lambda: _orbit(conn, -0.5, SPEED, 0, lat, lon, ALT_AMSL)),
        ("radius above MC_ORBIT_RAD_MAX", lambda: _orbit(conn, 2000.0, SPEED, 0, lat, lon, ALT_AMSL)),
        ("negative speed", lambda: _orbit(conn, RADIUS, -1.0, 0, lat, lon, ALT_AMSL)),
        ("infinite speed", lambda: _orbit(conn, RADIUS, math.inf, 0, lat, lon, ALT_AMSL)),
        ("yaw behaviour 7", lambda: _orbit(conn, RADIUS, SPEED, 7, lat, lon, ALT_AMSL)),
        ("yaw behaviour 1.5", lambda: _orbit(conn, RADIUS, SPEED, 1.5, lat, lon, ALT_AMSL)),
        ("orbits inf", lambda: _orbit(conn, RADIUS, SPEED, 0, lat, lon, ALT_AMSL, orbits=math.inf)),
        ("orbits -1", lambda: _orbit(conn, RADIUS, SPEED, 0, lat, lon, ALT_AMSL, orbits=-1.0)),
        ("latitude 95", lambda: _orbit(conn, RADIUS, SPEED, 0, 950_000_000, lon, ALT_AMSL)),
        ("frame LOCAL_NED", lambda: _orbit(conn, RADIUS, SPEED, 0, lat, lon, ALT_AMSL, frame=m.MAV_FRAME_LOCAL_NED)),
        ("altitude below home", lambda: _orbit(conn, RADIUS, SPEED, 0, lat, lon, HOME.alt_m - 8.0)),
        ("altitude inf", lambda: _orbit(conn, RADIUS, SPEED, 0, lat, lon, math.inf)),
        ("COMMAND_LONG longitude 200", lambda: command(conn, m.MAV_CMD_DO_ORBIT, RADIUS, SPEED, 0, NAN,
                                                       47.4, 200.0, ALT_AMSL)),
        ("COMMAND_LONG radius NaN, latitude NaN only", lambda: command(conn, m.MAV_CMD_DO_ORBIT, NAN, NAN, NAN, NAN,
                                                                       NAN, 8.5, ALT_AMSL)),
    ]
    for what, send in cases:
        assert send() == DENIED, what
        hb = wait_for(conn, "HEARTBEAT", cond=lambda h: h.get_srcSystem() == 1)
        assert hb.custom_mode == HOLD_MODE, what
    assert v.ap.task is None
    assert conn.recv_match(type="ORBIT_EXECUTION_STATUS", blocking=True, timeout=0.5) is None
    # the reason is PX4's
    assert _orbit(conn, 2000.0, SPEED, 0, lat, lon, ALT_AMSL) == DENIED
    assert "Orbit radius limit exceeded" in wait_for(conn, "STATUSTEXT", cond=lambda s: "Orbit" in s.text).text


def test_orbit_defaults_nan_speed_is_1_m_s_round_the_vehicle(flying):
    _v, conn = flying
    _hold(conn)
    p0 = _stopped(conn)
    assert command(conn, m.MAV_CMD_DO_ORBIT, 5.0, NAN, NAN, NAN, NAN, NAN, NAN) == ACCEPTED  # COMMAND_LONG
    _mode(conn, ORBIT_MODE)
    status = wait_for(conn, "ORBIT_EXECUTION_STATUS")
    centre = HOME.to_local(status.x * 1e-7, status.y * 1e-7)
    assert status.radius == 5.0 and status.frame == m.MAV_FRAME_GLOBAL
    assert math.hypot(centre[0] - p0.x, centre[1] - p0.y) < 0.1  # centre: where the vehicle was
    assert status.z == pytest.approx(HOME.alt_m - p0.z, abs=0.1)  # at its altitude
    _on_circle(conn, 1.0, centre, 5.0)  # PX4's default speed, clockwise
    samples = _samples(conn, 6.0)
    assert max(abs(_circle_errors(p, centre, 5.0)[0]) for p, _ in samples) < 0.1
    assert max(abs(_deg(yaw - math.atan2(centre[1] - p.y, centre[0] - p.x))) for p, yaw in samples) < 5.0
    _hold(conn)


def test_orbit_radius_speed_heading_and_status(flying):
    _v, conn = flying
    _hold(conn)
    _standard_orbit(conn)
    status = wait_for(conn, "ORBIT_EXECUTION_STATUS")
    lat, lon = _centre_e7()
    assert (status.radius, status.frame, status.z) == (RADIUS, m.MAV_FRAME_GLOBAL, ALT_AMSL)
    assert abs(status.x - lat) <= 1 and abs(status.y - lon) <= 1
    samples = _samples(conn, 2 * math.pi * RADIUS / SPEED)  # one revolution
    radius_err = [_circle_errors(p)[0] for p, _ in samples]
    speeds = [_circle_errors(p)[1] for p, _ in samples]
    heading_err = [_deg(yaw - math.atan2(CENTRE_NE[1] - p.y, CENTRE_NE[0] - p.x)) for p, yaw in samples]
    alt_err = [-p.z - (ALT_AMSL - HOME.alt_m) for p, _ in samples]
    mean_abs = sum(abs(e) for e in radius_err) / len(radius_err)
    print(f"orbit r={RADIUS} v={SPEED}: |radius error| mean {mean_abs:.4f} max {max(map(abs, radius_err)):.4f} m, "
          f"speed mean {sum(speeds) / len(speeds):.4f} m/s, heading error max {max(map(abs, heading_err)):.2f} deg, "
          f"altitude error max {max(map(abs, alt_err)):.4f} m")
    assert mean_abs < 0.03 and max(map(abs, radius_err)) < 0.1
    assert sum(speeds) / len(speeds) == pytest.approx(SPEED, abs=0.03) and min(speeds) > SPEED - 0.1
    assert max(map(abs, heading_err)) < 3.0  # front to the centre
    assert max(map(abs, alt_err)) < 0.05
    assert _turned(samples) == pytest.approx(2 * math.pi, abs=0.3)  # clockwise, all the way round


def _held_heading(conn) -> float:
    """The heading, checked steady (0.5 deg) for 6 s once the yaw loop has settled (3 s: stopping a turn of
    17 deg/s, its 2 rad/s loop overshoots by about 2 deg)."""
    _samples(conn, 3.0)
    samples = _samples(conn, 6.0)
    assert max(abs(_deg(yaw - samples[0][1])) for _, yaw in samples) < 0.5
    assert max(abs(_circle_errors(p)[0]) for p, _ in samples) < 0.1  # on the same circle throughout
    return samples[0][1]


def test_each_yaw_behaviour(flying):
    v, conn = flying
    _standard_orbit(conn)
    keep = (NAN, NAN)  # radius and speed unchanged; INT32_MAX centre and NaN altitude: the running orbit's

    # 1: hold the heading the command came with: the vehicle's heading just before it was sent and just
    # after its ACK came bracket it (it turns clockwise at 17 deg/s meanwhile)
    before = v.ap.x[5]
    assert _orbit(conn, *keep, m.ORBIT_YAW_BEHAVIOUR_HOLD_INITIAL_HEADING) == ACCEPTED
    turned = _deg(v.ap.x[5] - before)
    assert -1.0 < _deg(_held_heading(conn) - before) < turned + 1.0
    # 3: front along the direction of travel (turns there at MPC_YAWRAUTO_MAX first)
    assert _orbit(conn, *keep, m.ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TANGENT_TO_CIRCLE) == ACCEPTED
    _samples(conn, 4.0)
    samples = _samples(conn, 8.0)
    assert max(abs(_deg(yaw - math.atan2(p.vy, p.vx))) for p, yaw in samples) < 3.0
    # 2: uncontrolled: the heading stays where the turn stopped
    assert _orbit(conn, *keep, m.ORBIT_YAW_BEHAVIOUR_UNCONTROLLED) == ACCEPTED
    held = _held_heading(conn)
    # 4: RC controlled, without stick input: held too
    assert _orbit(conn, *keep, m.ORBIT_YAW_BEHAVIOUR_RC_CONTROLLED) == ACCEPTED
    assert abs(_deg(_held_heading(conn) - held)) < 0.5
    # 5 (UNCHANGED) keeps it; 0 turns the front back to the centre
    assert _orbit(conn, *keep, m.ORBIT_YAW_BEHAVIOUR_UNCHANGED) == ACCEPTED
    assert abs(_deg(_held_heading(conn) - held)) < 0.5
    assert _orbit(conn, *keep, m.ORBIT_YAW_BEHAVIOUR_HOLD_FRONT_TO_CIRCLE_CENTER) == ACCEPTED
    _samples(conn, 5.0)
    samples = _samples(conn, 6.0)
    assert max(abs(_deg(yaw - math.atan2(CENTRE_NE[1] - p.y, CENTRE_NE[0] - p.x))) for p, yaw in samples) < 3.0


def test_negative_radius_orbits_counter_clockwise(flying):
    _v, conn = flying
    _standard_orbit(conn)
    assert _orbit(conn, -RADIUS, NAN, NAN) == ACCEPTED
    wait_for(conn, "ORBIT_EXECUTION_STATUS", cond=lambda s: s.radius == -RADIUS)
    _on_circle(conn, -SPEED)  # through a stop, at MPC_ACC_HOR
    samples = _samples(conn, 8.0)
    speeds = [_circle_errors(p)[1] for p, _ in samples]
    assert sum(speeds) / len(speeds) == pytest.approx(-SPEED, abs=0.03)
    assert max(abs(_circle_errors(p)[0]) for p, _ in samples) < 0.1
    assert _turned(samples) < -2.0


def test_a_mode_change_ends_the_orbit(flying):
    v, conn = flying
    _standard_orbit(conn)
    _hold(conn)
    t_hold_us = v.ap.t_s * 1e6
    assert v.ap.task is None
    late = conn.recv_match(type="ORBIT_EXECUTION_STATUS", blocking=True, timeout=1.0,
                           condition=f"ORBIT_EXECUTION_STATUS.time_usec > {t_hold_us + 1e5}")
    assert late is None
    p = _stopped(conn)  # braked
    later = wait_for(conn, "LOCAL_POSITION_NED", cond=lambda q: q.time_boot_ms > p.time_boot_ms + 5000)
    assert math.hypot(later.x - p.x, later.y - p.y) < 0.1


# ----------------------------------------------------------------------------- follow-me, pymavlink
def _follow_target(conn, north: float, east: float, vel: tuple[float, float, float] | None = None, *,
                   caps: int | None = None, lat_e7: int | None = None, alt: float = HOME.alt_m) -> None:
    lat, lon = HOME.to_global(north, east)
    v = vel or (NAN, NAN, NAN)
    if caps is None:
        caps = 1 | 2 if vel else 1  # POS, VEL
    conn.mav.follow_target_send(0, caps, round(lat * 1e7) if lat_e7 is None else lat_e7, round(lon * 1e7), alt,
                                list(v), [NAN] * 3, [1.0, NAN, NAN, NAN], [NAN] * 3, [NAN] * 3, 0)


def test_follow_me_holds_without_target_follows_and_holds_when_the_target_is_lost(flying):
    v, conn = flying
    _hold(conn)
    p0 = _stopped(conn)
    assert command(conn, m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 8) == ACCEPTED
    _mode(conn, FOLLOW_MODE)
    # no target (and only bad ones): it holds
    bad = v.link.stats["rx_bad_follow_target"]
    _follow_target(conn, 30.0, 0.0, caps=2)  # no position bit
    _follow_target(conn, 30.0, 0.0, caps=1 | 16)  # undefined bit
    _follow_target(conn, 30.0, 0.0, lat_e7=950_000_000)  # latitude out of range
    _follow_target(conn, 30.0, 0.0, alt=NAN)  # no altitude
    _follow_target(conn, 30.0, 0.0, (NAN, 1.0, 0.0), caps=1 | 2)  # claims a velocity it does not give
    _follow_target(conn, 30.0, 0.0, caps=1 | 8)  # claims an attitude it does not give
    later = wait_for(conn, "LOCAL_POSITION_NED", cond=lambda q: q.time_boot_ms > p0.time_boot_ms + 5000)
    assert math.hypot(later.x - p0.x, later.y - p0.y) < 0.1
    assert v.link.stats["rx_bad_follow_target"] - bad == 6
    _mode(conn, FOLLOW_MODE)
    # a target walking north at 2 m/s: it comes in behind it, at FLW_TGT_DST and FLW_TGT_HT
    t0 = v.ap.t_s

    def target(t: float) -> tuple[float, float]:
        return p0.x + 10.0 + 2.0 * (t - t0), p0.y

    end = t0 + 30.0
    while v.ap.t_s < end:
        _follow_target(conn, *target(v.ap.t_s), (2.0, 0.0, 0.0))
        time.sleep(0.01)
        while conn.recv_match(blocking=False) is not None:
            pass
    p = wait_for(conn, "LOCAL_POSITION_NED")
    tn, te = target(p.time_boot_ms * 1e-3)
    assert math.hypot(p.x - tn, p.y - te) == pytest.approx(8.0, abs=0.5)
    assert p.x < tn and abs(p.y - te) < 0.5 and -p.z == pytest.approx(8.0, abs=0.2)
    # the messages stop: 3 s later the estimate stops too (PX4), and once the target filter has settled
    # (1 rad/s, damping 0.7: some 10 s) the vehicle holds where that puts it
    lost_ms = (end + 3.0 + 10.0) * 1000
    q = wait_for(conn, "LOCAL_POSITION_NED", 10, lambda r: r.time_boot_ms > lost_ms)
    later = wait_for(conn, "LOCAL_POSITION_NED", cond=lambda r: r.time_boot_ms > q.time_boot_ms + 5000)
    assert math.hypot(later.x - q.x, later.y - q.y) < 0.1 and math.hypot(later.vx, later.vy) < 0.05
    assert later.x > p.x + 2.0  # it went on after the last message: the estimate runs on for 3 s
    _mode(conn, FOLLOW_MODE)  # still in follow-me (PX4)
    _hold(conn)


# ----------------------------------------------------------------------------- MAVSDK


async def _take(agen, n: int, timeout_s: float) -> list:
    async def run():
        out = []
        async for value in agen:
            out.append(value)
            if len(out) >= n:
                return out
        return out

    return await asyncio.wait_for(run(), timeout_s)


def _location(north: float, east: float, vel: tuple[float, float]) -> TargetLocation:
    lat, lon = HOME.to_global(north, east)
    return TargetLocation(lat, lon, HOME.alt_m, vel[0], vel[1], 0.0)


class _SimClock:
    """The vehicle's simulated time, read from its ATTITUDE time stamps (MAVSDK's ``timestamp_us``) and
    run on between them at the speedup: a target placed by it is where the vehicle's clock says, even
    when the loaded host makes the vehicle fall behind its pace for a moment."""

    def __init__(self, tel: TelemetryAsync) -> None:
        self.tel = tel
        self.stamp_s, self.at = -1.0, time.monotonic()

    async def run(self) -> None:
        async for att in self.tel.subscribe_attitude_euler():
            self.stamp_s, self.at = att.timestamp_us * 1e-6, time.monotonic()

    def now(self) -> float:
        return self.stamp_s + (time.monotonic() - self.at) * MAVSDK_SPEEDUP


class _Walker:
    """A follow-me target moving along ``path`` (sim time -> north, east, v_north, v_east) from when it is
    made, streamed by MAVSDK at 20 Hz of wall time."""

    def __init__(self, follow: FollowMeAsync, clock: _SimClock,
                 path: Callable[[float], tuple[float, float, float, float]]) -> None:
        self.follow, self.clock, self.path = follow, clock, path
        self.t0 = clock.now()

    def t(self) -> float:
        return self.clock.now() - self.t0

    def now(self) -> tuple[float, float, float, float]:
        return self.path(self.t())

    async def run(self) -> None:
        while True:
            n, e, vn, ve = self.now()
            await self.follow.set_target_location(_location(n, e, (vn, ve)))
            await asyncio.sleep(0.05)


async def _follow_stats(tel: TelemetryAsync, walker: _Walker, sim_s: float) -> dict[str, float]:
    """Distance (mean, extremes, 5 and 95 % quantiles), angle from the target's course and height while
    following for ``sim_s``. The target is placed, and each sample compared with it, on the vehicle's clock
    as MAVSDK delivers it: its few milliseconds of jitter are some 0.1 s of simulated time at the speedup,
    0.3 m at 3 m/s, which is most of the spread (flown without MAVLink the distance error is a steady
    -0.09 m, docs/orbit-follow-me.md)."""
    dist, angle, height = [], [], []
    end = time.monotonic() + sim_s / MAVSDK_SPEEDUP
    async for pv in tel.subscribe_position_velocity_ned():
        n, e, vn, ve = walker.now()
        p = pv.position
        dist.append(math.hypot(p.north_m - n, p.east_m - e))
        angle.append(_deg(math.atan2(p.east_m - e, p.north_m - n) - math.atan2(ve, vn)))
        height.append(-p.down_m)
        if time.monotonic() > end:
            break
    dist.sort()
    return {"dist_mean": sum(dist) / len(dist), "dist_min": dist[0], "dist_max": dist[-1],
            "dist_p5": dist[len(dist) // 20], "dist_p95": dist[-1 - len(dist) // 20],
            "angle_mean": sum(abs(a) for a in angle) / len(angle), "angle_min": min(abs(a) for a in angle),
            "height_min": min(height), "height_max": max(height)}


def test_mavsdk_do_orbit_and_follow_me():
    async def body(drone) -> None:
        tel, action, follow, param = TelemetryAsync(drone), ActionAsync(drone), FollowMeAsync(drone), ParamAsync(drone)
        assert await _until(tel.subscribe_health_all_ok(), bool, 10)
        await action.set_takeoff_altitude(10.0)
        await action.arm()
        await action.takeoff()
        await _until(tel.subscribe_position(), lambda p: p.relative_altitude_m > 9.7, 30)

        # Action.do_orbit: 8 m round a point 12 m north of home, 2.5 m/s, facing the centre, 10 m up
        lat, lon = HOME.to_global(12.0, 0.0)
        await action.do_orbit(8.0, 2.5, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat, lon, HOME.alt_m + 10.0)
        # MAVSDK 4.1 has no orbit flight mode: PX4's POSCTL sub-mode ORBIT shows as POSCTL
        assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.POSCTL, 5)

        def radius_err(pv) -> float:
            return math.hypot(pv.position.north_m - 12.0, pv.position.east_m) - 8.0

        await _until(tel.subscribe_position_velocity_ned(),
                     lambda pv: abs(radius_err(pv)) < 0.05 and math.hypot(pv.velocity.north_m_s,
                                                                          pv.velocity.east_m_s) > 2.45, 30)
        rev = await _take(tel.subscribe_position_velocity_ned(), int(2 * math.pi * 8.0 / 2.5 * 10), 30)
        errs = [abs(radius_err(pv)) for pv in rev]
        speeds = [math.hypot(pv.velocity.north_m_s, pv.velocity.east_m_s) for pv in rev]
        print(f"MAVSDK orbit: |radius error| mean {sum(errs) / len(errs):.4f} max {max(errs):.4f} m, "
              f"speed mean {sum(speeds) / len(speeds):.3f} m/s")
        assert sum(errs) / len(errs) < 0.03 and max(errs) < 0.1
        assert sum(speeds) / len(speeds) == pytest.approx(2.5, abs=0.03)
        assert all(abs(pv.position.down_m + 10.0) < 0.1 for pv in rev)

        # FollowMe: MAVSDK writes the FLW_TGT_* parameters that differ from what it read
        await follow.set_config(Config(8.0, 6.0, 0.1, Config.FollowAltitudeMode.CONSTANT, 8.0, 180.0))
        assert await param.get_param_float("FLW_TGT_DST") == pytest.approx(6.0)
        assert await param.get_param_float("FLW_TGT_MAX_VEL") == pytest.approx(8.0)

        def line(t: float) -> tuple[float, float, float, float]:  # east at 3 m/s, from 10 m north of home
            return 10.0, -15.0 + 3.0 * t, 0.0, 3.0

        await follow.start()  # no target yet: it holds
        assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.FOLLOW_ME, 5)
        clock = _SimClock(tel)
        ticking = asyncio.ensure_future(clock.run())
        await _until(tel.subscribe_attitude_euler(), lambda _: clock.stamp_s > 0, 5)
        walker = _Walker(follow, clock, line)  # MAVSDK refuses locations (NOT_ACTIVE) until it sees the mode
        stream = asyncio.ensure_future(walker.run())
        try:
            await asyncio.sleep(25.0 / MAVSDK_SPEEDUP)  # down to FLW_TGT_HT, in behind the target
            s = await _follow_stats(tel, walker, 20.0)
            print("MAVSDK follow, straight:", {k: round(val, 3) for k, val in s.items()})
            assert abs(s["dist_mean"] - 6.0) < 0.2 and s["dist_p5"] > 5.6 and s["dist_p95"] < 6.4
            assert s["dist_min"] > 5.2 and s["dist_max"] < 6.8
            assert s["angle_min"] > 170.0 and s["angle_mean"] > 175.0  # behind: FLW_TGT_FA 180
            assert s["height_min"] > 7.8 and s["height_max"] < 8.2

            # turning: a right-hand arc of 25 m radius at 3 m/s, continuing from where the line is now
            t1 = walker.t()
            n1, e1, _, _ = line(t1)

            def arc(t: float) -> tuple[float, float, float, float]:
                a = 3.0 / 25.0 * (t - t1)
                if a < 0.0:
                    return line(t)
                return (n1 - 25.0 + 25.0 * math.cos(a), e1 + 25.0 * math.sin(a),
                        -3.0 * math.sin(a), 3.0 * math.cos(a))

            walker.path = arc
            await asyncio.sleep(10.0 / MAVSDK_SPEEDUP)
            s = await _follow_stats(tel, walker, 15.0)
            print("MAVSDK follow, turning:", {k: round(val, 3) for k, val in s.items()})
            assert abs(s["dist_mean"] - 6.0) < 0.25 and s["dist_p5"] > 5.5 and s["dist_p95"] < 6.5
            assert s["dist_min"] > 5.2 and s["dist_max"] < 6.8
            assert s["angle_min"] > 170.0

            # a new distance, set as a GCS would while following
            await follow.set_config(Config(8.0, 10.0, 0.1, Config.FollowAltitudeMode.CONSTANT, 8.0, 180.0))
            await asyncio.sleep(15.0 / MAVSDK_SPEEDUP)
            s = await _follow_stats(tel, walker, 8.0)
            print("MAVSDK follow, FLW_TGT_DST 10:", {k: round(val, 3) for k, val in s.items()})
            assert abs(s["dist_mean"] - 10.0) < 0.25 and s["dist_min"] > 9.2 and s["dist_max"] < 10.8
        finally:
            for task in (stream, ticking):
                if task.done():
                    task.result()  # its own failure, if it had one
                task.cancel()
        await follow.stop()
        assert await _until(tel.subscribe_flight_mode(), lambda f: f == FlightMode.HOLD, 5)

    with vehicle_process(speedup=MAVSDK_SPEEDUP) as (_, _, port):
        async def session() -> None:
            cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(cfg) as mavsdk:
                await mavsdk.add_any_connection(f"udpin://127.0.0.1:{port}")
                drone = await mavsdk.first_autopilot(timeout_s=10)
                assert drone is not None, "MAVSDK found no autopilot"
                await body(drone)

        asyncio.run(session())
