"""Fly a mission with MAVSDK: connect, wait for health, upload and verify, arm, fly, land, disarm.

Ground-station code: works unchanged against any MAVSDK-compatible vehicle (PX4, ArduPilot,
mavquad). Without ``--mission`` it flies the paper's mission built around the vehicle's own
home position. Shows progress (item k of n, distance to the next waypoint), logs telemetry to
CSV while flying, and ends with a summary: each waypoint, the failsafes seen (STATUSTEXTs of warning
severity and worse, mode changes the script did not ask for, on the vehicle's clock) and where the
flight ended. On any failure it prints one line saying why, leaves the vehicle safe (lands it if
airborne, disarms it on the ground) and exits non-zero; so it does when a failsafe lands the vehicle
short of the mission's end.

    python fly_mission.py                                   # paper's mission, udpin://0.0.0.0:14540
    python fly_mission.py --mission paper.plan --log flight.csv --summary summary.json
    python fly_mission.py --fence fence.plan                # the fence and rally points first, then the mission
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from log_telemetry import TelemetryLogger, connect, mavsdk_logging
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.geofence import GeofenceAsync
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.geofence import Circle, FenceType, GeofenceData, Point, Polygon
from mavsdk.plugins.mission_raw import MissionItem
from mavsdk.plugins.telemetry import FlightMode, LandedState, StatusTextType
from mission_files import (
    FRAME_GLOBAL,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    Fence,
    Home,
    Item,
    MissionFileError,
    Rally,
    global_to_local,
    paper_mission,
    read_fence,
    read_mission,
    relocate,
    write_mission,
)
from tqdm import tqdm

NAMES = {16: "NAV_WAYPOINT", 20: "NAV_RETURN_TO_LAUNCH", 21: "NAV_LAND", 22: "NAV_TAKEOFF", 19: "NAV_LOITER_TIME",
         93: "NAV_DELAY", 178: "DO_CHANGE_SPEED"}
DEFAULT_ACCEPTANCE_M = 1.0


class Failure(Exception):
    """A reason to stop the flight, said in one line."""


@dataclass
class Target:
    """Where a position item wants the vehicle, in the vehicle's local NED frame."""

    seq: int
    name: str
    ned: tuple[float, float, float]
    radius_m: float
    closest_m: float = math.inf


@dataclass
class Progress:
    current: int = -1
    furthest: int = -1  # the furthest item the mission-progress stream has made current
    total: int = 0
    dist_m: float = math.nan
    targets: list[Target] = field(default_factory=list)
    pos: tuple[float, float, float] = (math.nan, math.nan, math.nan)  # the last local NED position, m
    events: list[dict] = field(default_factory=list)  # failsafe candidates: STATUSTEXTs, mode changes


async def vehicle_s(tel: TelemetryAsync) -> float:
    """The vehicle's own clock (ATTITUDE time_boot_ms), s: any speedup works."""
    return (await tel.attitude_euler()).timestamp_us * 1e-6


async def record_failsafes(tel: TelemetryAsync, prog: Progress) -> None:
    """Every STATUSTEXT of warning severity or worse and every mode change away from MISSION, timed."""
    async def texts() -> None:
        async for st in tel.subscribe_status_text():
            if st.type.value >= StatusTextType.WARNING.value:
                prog.events.append({"t_s": round(await vehicle_s(tel), 2), "kind": st.type.name.lower(),
                                    "text": st.text})

    async def modes() -> None:
        last = None  # nothing counts before the vehicle reports MISSION (the mode before start may come first)
        async for mode in tel.subscribe_flight_mode():
            if last is not None and mode != last and mode != FlightMode.MISSION:
                prog.events.append({"t_s": round(await vehicle_s(tel), 2), "kind": "mode", "text": mode.name})
            if last is not None or mode == FlightMode.MISSION:
                last = mode

    await asyncio.gather(texts(), modes())


def failsafes(events: list[dict], landed: bool) -> list[dict]:
    """The events that were failsafes: all but the Hold the vehicle itself takes on touchdown."""
    out = list(events)
    if landed and out and (out[-1]["kind"], out[-1]["text"]) == ("mode", "HOLD"):
        out.pop()
    return out


def ending(prog: Progress, seen: list[dict], reached: bool) -> dict:
    """Where the flight ended and whether a failsafe put it there rather than at the last waypoint."""
    last = prog.targets[-1] if prog.targets else None
    away = math.nan if last is None else math.hypot(prog.pos[0] - last.ned[0], prog.pos[1] - last.ned[1])
    short = not reached or (last is not None and not away <= max(last.radius_m, DEFAULT_ACCEPTANCE_M))
    return {"north_m": prog.pos[0], "east_m": prog.pos[1], "down_m": prog.pos[2], "from_last_waypoint_m": away,
            "by_failsafe": bool(seen) and short}


def to_raw(items: list[Item]) -> list[MissionItem]:
    """MAVSDK raw items (seq, frame, command, current, autocontinue, params, x/y degE7, z)."""
    return [MissionItem(i, it.frame, it.command, 1 if i == 0 else 0, int(it.autocontinue), *it.params,
                        round(it.lat_deg * 1e7), round(it.lon_deg * 1e7), it.alt_m, 0)
            for i, it in enumerate(items)]


FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_RALLY_POINT, MISSION_TYPE_RALLY = 6, 5100, 2


def fence_data(fence: Fence) -> GeofenceData:
    """MAVSDK's geofence for a .plan fence."""
    def kind(inclusion: bool) -> FenceType:
        return FenceType.INCLUSION if inclusion else FenceType.EXCLUSION

    return GeofenceData([Polygon([Point(*v) for v in p.points], kind(p.inclusion)) for p in fence.polygons],
                        [Circle(Point(*c.center), c.radius_m, kind(c.inclusion)) for c in fence.circles])


def rally_raw(rally: Rally) -> list[MissionItem]:
    """MAVSDK raw rally items (MAV_CMD_NAV_RALLY_POINT, altitude above home)."""
    return [MissionItem(i, FRAME_GLOBAL_RELATIVE_ALT_INT, NAV_RALLY_POINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                        round(lat * 1e7), round(lon * 1e7), alt, MISSION_TYPE_RALLY)
            for i, (lat, lon, alt) in enumerate(rally)]


async def upload_fence(path: Path, plugins: Plugins) -> None:
    """Upload the fence and rally points of a .plan (the vehicle refuses a bad one: a Failure)."""
    fence, rally = read_fence(path)
    try:
        if fence.polygons or fence.circles:
            await plugins.geofence.upload_geofence(fence_data(fence))
        if rally:
            await plugins.mission.upload_rally_points(rally_raw(rally))
    except Exception as exc:
        raise Failure(f"fence upload rejected: {exc}") from None
    print(f"fence: {len(fence.polygons)} polygons, {len(fence.circles)} circles, {len(rally)} rally points "
          "uploaded", flush=True)


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)


def verify(sent: list[MissionItem], got: list[MissionItem]) -> None:
    """The downloaded mission must be the uploaded one (float32 rounding allowed)."""
    if len(sent) != len(got):
        raise Failure(f"downloaded mission has {len(got)} items, uploaded {len(sent)}")
    for a, b in zip(sent, got, strict=True):
        same_frame = a.frame == b.frame or {a.frame, b.frame} == {3, 6}  # relative-alt, float or int flavour
        if (a.seq, a.command, a.x, a.y) != (b.seq, b.command, b.x, b.y) or not same_frame:
            raise Failure(f"downloaded item {b.seq} differs from the uploaded one")
        if not all(_same(u, v) for u, v in zip((a.param1, a.param2, a.param3, a.param4, a.z),
                                               (b.param1, b.param2, b.param3, b.param4, b.z), strict=True)):
            raise Failure(f"downloaded item {b.seq} parameters differ from the uploaded ones")


def targets(items: list[Item], home: Home) -> list[Target]:
    """Position items as local NED targets (TAKEOFF: straight up from home)."""
    out = []
    for seq, it in enumerate(items):
        if it.command not in (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND):
            continue
        north, east = (0.0, 0.0) if it.command == NAV_TAKEOFF else global_to_local(home, it.lat_deg, it.lon_deg)
        up = it.alt_m - home.alt_m if it.frame == FRAME_GLOBAL else it.alt_m
        radius = it.params[1] if it.command == NAV_WAYPOINT and it.params[1] > 0 else DEFAULT_ACCEPTANCE_M
        out.append(Target(seq, NAMES.get(it.command, str(it.command)), (north, east, -up), radius))
    return out


async def wait_healthy(tel: TelemetryAsync, timeout_s: float) -> None:
    async def healthy() -> None:
        async for ok in tel.subscribe_health_all_ok():
            if ok:
                return

    try:
        await asyncio.wait_for(healthy(), timeout_s)
    except TimeoutError:
        raise Failure(f"vehicle not healthy (health_all_ok) within {timeout_s:g} s") from None


async def track_position(tel: TelemetryAsync, prog: Progress, mission: MissionRawAsync) -> None:
    """Closest approach to every target once the mission has got to it (the item before it is current), from
    the position and mission-progress streams (subscribed, not polled: at any speedup no change is missed)."""
    async def progress() -> None:
        async for mp in mission.subscribe_mission_progress():
            prog.furthest = max(prog.furthest, mp.current)

    follow = asyncio.create_task(progress())
    try:
        await _track(tel, prog)
    finally:
        follow.cancel()


async def _track(tel: TelemetryAsync, prog: Progress) -> None:
    async for pv in tel.subscribe_position_velocity_ned():
        p = pv.position
        prog.pos = (p.north_m, p.east_m, p.down_m)
        furthest = max(prog.furthest, prog.current)
        for t in prog.targets:
            if furthest < 0 or t.seq > furthest + 1:
                continue
            d = math.dist((p.north_m, p.east_m, p.down_m), t.ned)
            t.closest_m = min(t.closest_m, d)
            if t.seq == prog.current:
                prog.dist_m = d


@dataclass
class Plugins:
    """One set of MAVSDK plugins per flight: their telemetry caches must be warm for make_safe."""

    tel: TelemetryAsync
    action: ActionAsync
    mission: MissionRawAsync
    geofence: GeofenceAsync

    @classmethod
    def of(cls, system: System) -> Plugins:
        return cls(TelemetryAsync(system), ActionAsync(system), MissionRawAsync(system), GeofenceAsync(system))


async def make_safe(action: ActionAsync, tel: TelemetryAsync) -> str:
    """Land if airborne, disarm if armed on the ground; says what it did."""
    try:
        if await asyncio.wait_for(tel.in_air(), 2):
            await asyncio.wait_for(action.land(), 5)
            return "commanded LAND"
        if await asyncio.wait_for(tel.armed(), 2):
            await asyncio.wait_for(action.disarm(), 5)
            return "disarmed"
    except Exception as exc:  # the link may be gone: report, do not raise over the real failure
        return f"could not make safe ({type(exc).__name__}: {exc})"
    return "on the ground, disarmed"


async def fly(args: argparse.Namespace, system: System, plugins: Plugins) -> dict:
    tel, action, mission = plugins.tel, plugins.action, plugins.mission
    await wait_healthy(tel, args.timeout)
    hp = await tel.home()
    home = Home(hp.latitude_deg, hp.longitude_deg, hp.absolute_altitude_m)
    if args.mission is None:
        items = paper_mission(home)
    else:
        file_home, items = read_mission(args.mission)
        if args.relocate:
            items = relocate(items, file_home, home)
    if args.save_mission is not None:
        write_mission(args.save_mission, home, items)
    if args.fence is not None:
        await upload_fence(args.fence, plugins)
    raw = to_raw(items)
    try:
        await mission.upload_mission(raw)
    except Exception as exc:
        raise Failure(f"mission upload rejected: {exc}") from None
    verify(raw, await mission.download_mission())
    prog = Progress(total=len(items), targets=targets(items, home))
    print(f"mission: {len(items)} items uploaded and verified; home {home.lat_deg:.6f}, {home.lon_deg:.6f}, "
          f"{home.alt_m:.1f} m", flush=True)
    stop = asyncio.Event()
    tasks = [asyncio.create_task(track_position(tel, prog, mission))]
    log_file = None
    if args.log is not None:
        log_file = args.log.open("w", newline="")
        tasks.append(asyncio.create_task(TelemetryLogger(system, log_file, args.rate).run(stop=stop)))
    try:
        try:
            await action.arm()
        except Exception as exc:
            raise Failure(f"arming denied: {exc}") from None
        t_boot0 = (await tel.attitude_euler()).timestamp_us
        wall0 = time.monotonic()
        await mission.start_mission()
        tasks.append(asyncio.create_task(record_failsafes(tel, prog)))
        await watch(args, system, mission, tel, prog)
        t_flight = ((await tel.attitude_euler()).timestamp_us - t_boot0) * 1e-6
        heading = (await tel.heading()).heading_deg
        if await tel.armed():
            await disarm_when_landed(action, tel, args.timeout)
    finally:
        stop.set()
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        if log_file is not None:
            log_file.close()
    waypoints = [{"seq": t.seq, "command": t.name, "radius_m": t.radius_m, "closest_m": t.closest_m,
                  "reached": t.closest_m <= t.radius_m} for t in prog.targets]
    reached = all(w["reached"] for w in waypoints)
    seen = failsafes(prog.events, await tel.landed_state() == LandedState.ON_GROUND)
    return {"items": len(items), "flight_time_s": t_flight, "wall_time_s": time.monotonic() - wall0,
            "final_heading_deg": heading, "waypoints": waypoints, "failsafes": seen,
            "ended": ending(prog, seen, reached)}


async def watch(args: argparse.Namespace, system: System, mission: MissionRawAsync, tel: TelemetryAsync,
                prog: Progress) -> None:
    """Until the mission is finished and the vehicle is on the ground, or a failsafe has landed and disarmed
    it; Failure on stall (not while a failsafe flies the vehicle) or link loss."""
    bar = tqdm(total=prog.total, unit="item", desc="mission", file=sys.stderr, disable=args.quiet,
               bar_format="{desc} {bar} item {n}/{total}{postfix}")
    last_change, best = await vehicle_s(tel), math.inf
    lost_since: float | None = None
    try:
        while True:
            p = await mission.mission_progress()
            now = await vehicle_s(tel)
            if p.current != prog.current:
                prog.current, last_change, best = p.current, now, math.inf
                bar.n = max(0, min(p.current, prog.total))
            if prog.dist_m < best - 0.2:
                best, last_change = prog.dist_m, now
            bar.set_postfix_str(f"next waypoint {prog.dist_m:6.2f} m" if math.isfinite(prog.dist_m) else "")
            if await mission.is_mission_finished() and await tel.landed_state() == LandedState.ON_GROUND:
                bar.n = prog.total
                return
            if prog.events and await tel.landed_state() == LandedState.ON_GROUND and not await tel.armed():
                return  # a failsafe ended the flight
            if prog.events:
                last_change = now  # the vehicle flies its failsafe action: no progress expected
            if now - last_change > args.stall_timeout:
                raise Failure(f"progress stalled at item {prog.current} for {args.stall_timeout:g} s (vehicle clock)")
            connected = await system.is_connected()
            lost_since = None if connected else (lost_since or time.monotonic())
            if lost_since is not None and time.monotonic() - lost_since > 3.0:
                raise Failure("link to the vehicle lost")
            await asyncio.sleep(0.1)
    finally:
        bar.refresh()
        bar.close()


async def disarm_when_landed(action: ActionAsync, tel: TelemetryAsync, timeout_s: float) -> None:
    """Wait for the vehicle's own auto-disarm; disarm it ourselves if it does not."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if not await tel.armed():
            return
        await asyncio.sleep(0.1)
    await action.disarm()


def report(summary: dict) -> str:
    lines = []
    for w in summary["waypoints"]:
        state = "reached" if w["reached"] else "NOT reached"
        lines.append(f"  item {w['seq']} {w['command']:<13} {state:<11} closest {w['closest_m']:.2f} m "
                     f"(acceptance {w['radius_m']:.2f} m)")
    lines.append(f"  final heading {summary['final_heading_deg']:.1f} deg; "
                 f"flight time {summary['flight_time_s']:.1f} s "
                 f"(vehicle clock), {summary['wall_time_s']:.1f} s wall")
    for e in summary["failsafes"]:
        what = f"mode {e['text']} (not asked for)" if e["kind"] == "mode" else f"{e['kind']}: {e['text']}"
        lines.append(f"  failsafe at t = {e['t_s']:.1f} s (vehicle clock): {what}")
    if not summary["failsafes"]:
        lines.append("  failsafes: none")
    end = summary["ended"]
    lines.append(f"  ended at north {end['north_m']:.2f} m, east {end['east_m']:.2f} m, "
                 f"{end['from_last_waypoint_m']:.2f} m from the last waypoint")
    return "\n".join(lines)


def failsafe_line(summary: dict) -> str:
    """One line: the failsafe that ended the flight short of the mission's end, and where."""
    said = [e for e in summary["failsafes"] if e["kind"] != "mode"]
    last = said[-1] if said else summary["failsafes"][-1]
    end = summary["ended"]
    return (f"fly_mission: failsafe ended the flight: {last['text']} (t = {last['t_s']:.1f} s); landed at "
            f"north {end['north_m']:.2f} m, east {end['east_m']:.2f} m, {end['from_last_waypoint_m']:.2f} m "
            "from the last waypoint")


async def _main(args: argparse.Namespace) -> int:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        try:
            system = await connect(mavsdk, args.url, args.timeout)
        except TimeoutError as exc:
            print(f"fly_mission: {exc}", file=sys.stderr)
            return 1
        plugins = Plugins.of(system)
        try:
            summary = await asyncio.wait_for(fly(args, system, plugins), args.max_time)
        except (Failure, MissionFileError, TimeoutError) as exc:
            reason = str(exc) or f"mission not finished within {args.max_time:g} s"
            safe = await make_safe(plugins.action, plugins.tel)
            print(f"fly_mission: {reason} (vehicle: {safe})", file=sys.stderr)
            return 2 if isinstance(exc, MissionFileError) else 1
    by_failsafe = summary["ended"]["by_failsafe"]
    head = "flight ended by a failsafe" if by_failsafe else "mission finished, landed and disarmed"
    print(f"{head}:\n" + report(summary), flush=True)
    if args.summary is not None:
        args.summary.write_text(json.dumps(summary, indent=2) + "\n")
    if by_failsafe:
        print(failsafe_line(summary), file=sys.stderr)
        return 1
    return 0 if all(w["reached"] for w in summary["waypoints"]) else 1


def add_flight_flags(ap: argparse.ArgumentParser, who: str, what: str, whole: str,
                     number: Callable[[str], float]) -> None:
    """The flags fly_mission.py and fly_swarm.py share: telemetry rate, summary, timeouts, MAVSDK's log."""
    ap.add_argument("--rate", type=number, default=10.0, help="telemetry rows per second (default 10)")
    ap.add_argument("--summary", type=Path, help="write the summary as JSON")
    ap.add_argument("--timeout", type=number, default=15.0, help=f"seconds to wait for {who} / health")
    ap.add_argument("--stall-timeout", type=number, default=60.0,
                    help=f"vehicle-clock seconds without progress that end {what}")
    ap.add_argument("--max-time", type=number, default=900.0, help=f"seconds {whole} may take")
    ap.add_argument("--verbose", action="store_true", help="show MAVSDK's info and debug log")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    ap.add_argument("--mission", type=Path, help=".plan or QGC WPL 110 file (default: the paper's mission)")
    ap.add_argument("--relocate", action="store_true", help="move the file's mission to the vehicle's home")
    ap.add_argument("--fence", type=Path, help=".plan whose geoFence and rallyPoints are uploaded before the mission")
    ap.add_argument("--save-mission", type=Path, help="write the mission flown (.plan, or WPL for other suffixes)")
    ap.add_argument("--log", type=Path, help="telemetry CSV written while flying")
    add_flight_flags(ap, "the vehicle", "the flight", "the whole flight", float)
    ap.add_argument("--quiet", action="store_true", help="no progress bar")
    args = ap.parse_args(argv)
    mavsdk_logging(args.verbose)
    try:  # a bad file fails before any vehicle is contacted
        if args.mission is not None:
            read_mission(args.mission)
        if args.fence is not None:
            read_fence(args.fence)
    except MissionFileError as exc:
        print(f"fly_mission: {exc}", file=sys.stderr)
        return 2
    try:
        return asyncio.run(_main(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
