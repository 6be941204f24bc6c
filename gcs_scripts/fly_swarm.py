"""Fly a swarm with MAVSDK: N vehicles, each the paper's mission around its own home, started together.

Ground-station code built from fly_mission.py's pieces; works against N PX4 SITL instances, N
``mavquad sim`` processes or one ``mavquad sim --count N``. Vehicle i is at
``udpin://<bind>:<base-port + i>`` (PX4's multi-vehicle convention; one MAVSDK instance each, so
equal system ids cannot be mixed up), or all are on one ``--connect`` URL, told apart by system id.
Every vehicle is uploaded, verified and ready before any arms (a barrier); then all arm and start
together. One progress line per vehicle, one CSV per vehicle, a summary. A failing vehicle is
reported in one line and landed while the others fly on; exit 0 only if every vehicle completed.

    python fly_swarm.py --count 5 --log-dir logs --summary swarm.json
    python fly_swarm.py --count 3 --connect udpin://0.0.0.0:14550 --formation line.txt
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import sys
from collections.abc import Awaitable, Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NoReturn, TextIO

from fly_mission import (
    Failure,
    Plugins,
    Progress,
    Target,
    add_flight_flags,
    disarm_when_landed,
    failsafes,
    make_safe,
    record_failsafes,
    targets,
    to_raw,
    track_position,
    vehicle_s,
    verify,
    wait_healthy,
)
from log_telemetry import TelemetryLogger, connect, mavsdk_logging
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
from mavsdk.plugins.telemetry import FlightMode, LandedState
from mission_files import (
    FRAME_MISSION,
    NAV_LAND,
    Home,
    Item,
    MissionFileError,
    local_to_global,
    paper_mission,
    read_mission,
    relocate,
)

Offset = tuple[float, float, float]  # north, east, up (m)
MAX_COUNT = 254  # MAVLink system ids 1..254; 255 is for ground stations


class ArgParser(argparse.ArgumentParser):
    """Bad flags get one line on stderr and exit 2 (argparse alone prints the usage too)."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"fly_swarm: {message}\n")


class SwarmLogger(TelemetryLogger):
    """log_telemetry's CSV plus constant columns: ``sysid`` (to tell a swarm's files apart) and the
    vehicle's home (``home_lat_deg``, ``home_lon_deg``, ``home_alt_m``, full precision), which with
    north/east/down (metres from home) places every vehicle in one frame to the millimetre."""

    def __init__(self, system: System, out: TextIO, rate_hz: float, extra: dict[str, object]) -> None:
        self._extra = extra
        super().__init__(system, out, rate_hz)

    @property  # type: ignore[override]
    def writer(self) -> _WithColumns:
        return self._writer

    @writer.setter
    def writer(self, inner: object) -> None:
        self._writer = _WithColumns(inner, self._extra)


class _WithColumns:
    """A csv writer that appends constant columns: their names to the header row, their values to the others."""

    def __init__(self, inner: object, extra: dict[str, object]) -> None:
        self.inner, self.extra, self.header = inner, extra, True

    def writerow(self, row: list[object]) -> None:
        self.inner.writerow([*row, *(self.extra if self.header else self.extra.values())])  # type: ignore[attr-defined]
        self.header = False


@dataclass
class Vehicle:
    """One member of the swarm: its link, what it reported, how its flight went."""

    index: int
    url: str
    system: System | None = None
    plugins: Plugins | None = None
    sysid: int = 0
    home: Home | None = None
    items: list[Item] = field(default_factory=list)
    targets: list[Target] = field(default_factory=list)  # every position item; prog.targets: those begun
    prog: Progress = field(default_factory=Progress)
    mode: str = "-"
    alt_m: float = math.nan
    state: str = "connecting"
    armed: bool = False
    t_arm_s: float = math.nan
    flight_time_s: float = math.nan
    landed: bool = False
    failure: str | None = None
    log_path: Path | None = None
    tasks: list[asyncio.Task[None]] = field(default_factory=list)

    @property
    def name(self) -> str:
        return f"sysid {self.sysid}" if self.sysid else f"vehicle {self.index}"

    @property
    def p(self) -> Plugins:
        assert self.plugins is not None
        return self.plugins

    def reached(self) -> int:
        return sum(t.closest_m <= t.radius_m for t in self.targets)

    def begin(self, current: int) -> None:
        """Closest approaches count from when an item becomes current (the vehicle starts on its LAND point)."""
        self.prog.current = current
        self.prog.targets = [t for t in self.targets if t.seq <= current]


class Display:
    """One line per vehicle redrawn in place on a terminal; otherwise a plain line per event.

    Failures always go to stderr, one line each (on a terminal the block is redrawn below them)."""

    def __init__(self, vehicles: list[Vehicle], tty: bool, quiet: bool) -> None:
        self.vehicles, self.tty, self.quiet, self.drawn = vehicles, tty and not quiet, quiet, 0

    def event(self, v: Vehicle, text: str) -> None:
        v.state = text
        if not self.tty and not self.quiet:
            print(f"{v.name}: {text}", flush=True)

    def note(self, text: str) -> None:
        """A line about the whole swarm."""
        if not self.quiet:
            self._clear()
            print(text, flush=True)
            self.draw()

    def failure(self, v: Vehicle, text: str) -> None:
        v.state = "FAILED"
        self._clear()
        print(f"fly_swarm: {v.name}: {text}", file=sys.stderr, flush=True)
        self.draw()

    @staticmethod
    def line(v: Vehicle) -> str:
        n, k = len(v.targets), v.reached()
        alt = f"{v.alt_m:5.1f} m" if math.isfinite(v.alt_m) else "    - m"
        return f"{v.name:>10} [{'#' * k}{'.' * (n - k)}] {k}/{n} waypoints  alt {alt}  {v.mode:<16} {v.state}"

    def _clear(self) -> None:
        if self.drawn:
            sys.stdout.write(f"\x1b[{self.drawn}F\x1b[J")
            self.drawn = 0

    def draw(self) -> None:
        if self.tty:
            self._clear()
            sys.stdout.write("".join(self.line(v) + "\x1b[K\n" for v in self.vehicles))
            sys.stdout.flush()
            self.drawn = len(self.vehicles)

    async def run(self) -> None:
        while True:
            self.draw()
            await asyncio.sleep(0.2)


# ---------------------------------------------------------------------------- the missions
def read_formation(path: Path, count: int) -> list[Offset]:
    """``NORTH,EAST,UP`` metres per line, one line per vehicle (blank lines and ``#`` comments skipped)."""
    try:
        text = path.read_text()
    except OSError as exc:
        raise MissionFileError(f"{path}: cannot read ({exc.strerror})") from None
    out: list[Offset] = []
    for n, raw in enumerate(text.splitlines(), 1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        try:
            north, east, up = (float(v) for v in line.split(","))
        except ValueError:
            raise MissionFileError(f"{path}:{n}: expected NORTH,EAST,UP in metres, got {line!r}") from None
        if not all(math.isfinite(v) for v in (north, east, up)):
            raise MissionFileError(f"{path}:{n}: offsets must be finite, got {line!r}")
        out.append((north, east, up))
    if len(out) != count:
        raise MissionFileError(f"{path}: {len(out)} offsets for {count} vehicles (one line per vehicle)")
    return out


def base_mission(mission: Path | None, at: Home) -> list[Item]:
    """The paper's mission around ``at``, or the file's mission moved there (its local geometry kept)."""
    if mission is None:
        return paper_mission(at)
    file_home, items = read_mission(mission)
    return relocate(items, file_home, at)


def shifted(items: list[Item], ref: Home, offset: Offset) -> list[Item]:
    """The mission moved by ``offset`` (north, east horizontally; up added to every altitude but NAV_LAND's)."""
    north, east, up = offset
    lat, lon = local_to_global(ref, north, east)
    moved = relocate(items, ref, Home(lat, lon, ref.alt_m))
    return [it if it.frame == FRAME_MISSION or it.command == NAV_LAND else replace(it, alt_m=it.alt_m + up)
            for it in moved]


def plan(vehicles: list[Vehicle], mission: Path | None, formation: list[Offset] | None) -> None:
    """Each vehicle's mission: the base mission around its own home, or its formation slot around the
    first vehicle's home (vehicle i takes line i of the formation file)."""
    alive = [v for v in vehicles if v.failure is None and v.home is not None]
    if not alive:
        return
    ref = alive[0].home
    assert ref is not None
    for v in alive:
        assert v.home is not None
        v.items = base_mission(mission, v.home) if formation is None else \
            shifted(base_mission(mission, ref), ref, formation[v.index])
        v.targets, v.prog = targets(v.items, v.home), Progress(total=len(v.items))


# ---------------------------------------------------------------------------- one vehicle's steps
async def attach(v: Vehicle, timeout_s: float) -> None:
    """Health and home (the system is already connected)."""
    assert v.system is not None
    v.sysid = await v.system.get_system_id()
    await wait_healthy(v.p.tel, timeout_s)
    hp = await v.p.tel.home()
    v.home = Home(hp.latitude_deg, hp.longitude_deg, hp.absolute_altitude_m)


async def upload(v: Vehicle) -> None:
    raw = to_raw(v.items)
    try:
        await v.p.mission.upload_mission(raw)
    except Exception as exc:
        raise Failure(f"mission upload rejected: {exc}") from None
    verify(raw, await v.p.mission.download_mission())


async def arm(v: Vehicle) -> None:
    try:
        await v.p.action.arm()
    except Exception as exc:
        raise Failure(f"arming denied: {exc}") from None
    v.armed, v.t_arm_s = True, await vehicle_s(v.p.tel)


async def start(v: Vehicle) -> None:
    try:
        await v.p.mission.start_mission()
    except Exception as exc:
        raise Failure(f"mission start refused: {exc}") from None
    v.tasks.append(asyncio.create_task(record_failsafes(v.p.tel, v.prog)))  # fly_mission.py's failsafes seen


async def sample(v: Vehicle) -> None:
    v.mode = (await v.p.tel.flight_mode()).name
    v.alt_m = (await v.p.tel.position()).relative_altitude_m


async def link_watch(v: Vehicle, lost_since: float | None) -> float | None:
    """When the link went (loop time), None while it is up; Failure once it has been down for 3 s."""
    assert v.system is not None
    now = asyncio.get_running_loop().time()
    if await v.system.is_connected():
        return None
    if lost_since is not None and now - lost_since > 3.0:
        raise Failure("link to the vehicle lost")
    return lost_since if lost_since is not None else now


async def fly(v: Vehicle, stall_timeout_s: float, display: Display) -> None:
    """Until the mission is finished and the vehicle is on the ground; Failure on a stall, a lost link,
    or a failsafe that takes the vehicle out of its mission."""
    tel, mission, prog = v.p.tel, v.p.mission, v.prog
    last_change, best, reached, shown = await vehicle_s(tel), math.inf, 0, 0
    lost_since: float | None = None
    in_mission = False
    while True:
        p = await mission.mission_progress()
        now = await vehicle_s(tel)
        await sample(v)
        if p.current != prog.current:
            v.begin(p.current)
            last_change, best = now, math.inf
        if prog.dist_m < best - 0.2:
            best, last_change = prog.dist_m, now
        for e in prog.events[shown:]:
            display.event(v, f"mode {e['text']} (not asked for)" if e["kind"] == "mode" else
                          f"failsafe: {e['kind']}: {e['text']}")
        shown = len(prog.events)
        if v.reached() > reached:
            reached = v.reached()
            display.event(v, f"waypoint {reached}/{len(v.targets)} reached (alt {v.alt_m:.1f} m, {v.mode})")
        if await mission.is_mission_finished() and await tel.landed_state() == LandedState.ON_GROUND:
            v.flight_time_s, v.landed = now - v.t_arm_s, True
            display.event(v, "mission finished, landed")
            return
        in_mission = in_mission or v.mode == FlightMode.MISSION.name
        if in_mission and v.mode != FlightMode.MISSION.name and p.current < p.total:
            texts = [e["text"] for e in prog.events if e["kind"] != "mode"]
            why = f" after {texts[-1]!r}" if texts else ""
            raise Failure(f"mission ended by a failsafe{why}: mode {v.mode} at item {prog.current}")
        if now - last_change > stall_timeout_s:
            raise Failure(f"progress stalled at item {prog.current} for {stall_timeout_s:g} s (vehicle clock)")
        lost_since = await link_watch(v, lost_since)
        await asyncio.sleep(0.1)


async def settle(v: Vehicle, timeout_s: float) -> None:
    """After a failure: follow the vehicle down until it is on the ground (or the link or the time is gone)."""
    assert v.system is not None
    end = asyncio.get_running_loop().time() + timeout_s
    with contextlib.suppress(Exception):
        while asyncio.get_running_loop().time() < end and await v.system.is_connected():
            await sample(v)
            if await asyncio.wait_for(v.p.tel.landed_state(), 2) == LandedState.ON_GROUND:
                v.landed = True
                if v.armed and math.isnan(v.flight_time_s):
                    v.flight_time_s = await vehicle_s(v.p.tel) - v.t_arm_s
                return
            await asyncio.sleep(0.2)


# ---------------------------------------------------------------------------- the swarm
class Swarm:
    """The vehicles and the phases they go through together; a vehicle that fails a phase drops out."""

    def __init__(self, vehicles: list[Vehicle], args: argparse.Namespace, display: Display) -> None:
        self.vehicles, self.args, self.display = vehicles, args, display
        self.deadline = asyncio.get_running_loop().time() + args.max_time

    @property
    def flying(self) -> list[Vehicle]:
        return [v for v in self.vehicles if v.failure is None]

    async def phase(self, step: Callable[[Vehicle], Awaitable[None]], done: str | None = None) -> None:
        """``step`` on every vehicle still in, concurrently; each one's failure is its own."""
        async def guarded(v: Vehicle) -> None:
            try:
                await asyncio.wait_for(step(v), max(0.0, self.deadline - asyncio.get_running_loop().time()))
                if done is not None:
                    self.display.event(v, done)
            except Exception as exc:  # whatever MAVSDK raises, this vehicle alone fails
                await self.fail(v, str(exc) or f"not finished within --max-time {self.args.max_time:g} s")

        await asyncio.gather(*(guarded(v) for v in self.flying))

    async def fail(self, v: Vehicle, reason: str) -> None:
        v.failure = reason
        if v.plugins is None:
            self.display.failure(v, reason)
            return
        safe = await make_safe(v.p.action, v.p.tel)
        self.display.failure(v, f"{reason} (vehicle: {safe})")
        await settle(v, self.args.stall_timeout)

    async def run(self) -> None:
        args = self.args
        await self.phase(lambda v: attach(v, args.timeout), "healthy")
        plan(self.vehicles, args.mission, args.formation)
        for v in self.flying:
            v.tasks.append(asyncio.create_task(track_position(v.p.tel, v.prog, v.p.mission)))
        await self.phase(upload, "ready: mission uploaded and verified")
        ready = self.flying
        if not ready:
            return
        self.display.note(f"swarm: {len(ready)} of {len(self.vehicles)} vehicles ready; arming them together")
        if args.log_dir is not None:
            self.start_logs(ready)
        await self.phase(arm, "armed")
        await self.phase(start, "mission started")
        await self.phase(lambda v: fly(v, args.stall_timeout, self.display))
        await self.phase(lambda v: disarm_when_landed(v.p.action, v.p.tel, args.timeout), "disarmed")

    def start_logs(self, ready: list[Vehicle]) -> None:
        """One CSV per vehicle, all made in one go so that their ``t_s`` share one start. Named by system
        id (``sysid_<id>.csv``), or by index (``vehicle_<i>.csv``) if two vehicles share an id."""
        self.args.log_dir.mkdir(parents=True, exist_ok=True)
        by_sysid = len({v.sysid for v in ready}) == len(ready)
        for v in ready:
            assert v.system is not None and v.home is not None
            v.log_path = self.args.log_dir / (f"sysid_{v.sysid}.csv" if by_sysid else f"vehicle_{v.index}.csv")
            fh = v.log_path.open("w", newline="")
            columns = {"sysid": v.sysid, "home_lat_deg": repr(v.home.lat_deg), "home_lon_deg": repr(v.home.lon_deg),
                       "home_alt_m": repr(v.home.alt_m)}
            v.tasks.append(asyncio.create_task(_log(SwarmLogger(v.system, fh, self.args.rate, columns), fh)))

    async def stop(self) -> None:
        tasks = [t for v in self.vehicles for t in v.tasks]
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


async def _log(logger: TelemetryLogger, fh: TextIO) -> None:
    try:
        await logger.run()
    finally:
        fh.close()


def summary(vehicles: list[Vehicle]) -> dict[str, Any]:
    out = []
    for v in vehicles:
        out.append({
            "index": v.index, "sysid": v.sysid, "url": v.url,
            "home": None if v.home is None else [v.home.lat_deg, v.home.lon_deg, v.home.alt_m],
            "completed": v.failure is None and bool(v.targets) and v.reached() == len(v.targets),
            "failure": v.failure,
            "waypoints_reached": v.reached(), "waypoints_total": len(v.targets), "landed": v.landed,
            "flight_time_s": None if math.isnan(v.flight_time_s) else round(v.flight_time_s, 3),
            "failsafes": failsafes(v.prog.events, v.failure is None),
            "log": None if v.log_path is None else str(v.log_path),
            "waypoints": [{"seq": t.seq, "command": t.name, "radius_m": t.radius_m,
                           "closest_m": t.closest_m if math.isfinite(t.closest_m) else None,
                           "reached": t.closest_m <= t.radius_m} for t in v.targets]})
    return {"count": len(vehicles), "completed": sum(v["completed"] for v in out), "vehicles": out}


def report(s: dict[str, Any]) -> str:
    lines = [f"swarm: {s['completed']}/{s['count']} vehicles completed"]
    for v in s["vehicles"]:
        name = f"sysid {v['sysid']}" if v["sysid"] else f"vehicle {v['index']}"
        flight = f"{v['flight_time_s']:.1f} s" if v["flight_time_s"] is not None else "-"
        fs = "; ".join(e["text"] for e in v["failsafes"]) or "none"
        end = "completed" if v["completed"] else f"FAILED: {v['failure']}"
        lines.append(f"  {name}: {v['waypoints_reached']}/{v['waypoints_total']} waypoints, "
                     f"{'landed' if v['landed'] else 'NOT landed'}, flight {flight} (vehicle clock), "
                     f"failsafes: {fs}; {end}")
    return "\n".join(lines)


# ---------------------------------------------------------------------------- connecting
def _config() -> Configuration:
    return Configuration.create_with_component_type(ComponentType.GROUND_STATION)


async def connect_each(stack: contextlib.AsyncExitStack, vehicles: list[Vehicle], timeout_s: float,
                       swarm: Swarm) -> None:
    """One MAVSDK instance and one ``udpin`` per vehicle (the native binding's analogue of one
    mavsdk_server per vehicle); a vehicle that does not answer fails alone."""
    async def one(v: Vehicle) -> None:
        mavsdk = await stack.enter_async_context(Mavsdk(_config()))
        v.system = await connect(mavsdk, v.url, timeout_s)
        v.plugins = Plugins.of(v.system)
    await swarm.phase(one, "connected")


async def connect_shared(stack: contextlib.AsyncExitStack, url: str, count: int, timeout_s: float) -> list[System]:
    """One MAVSDK instance on one URL; the ``count`` autopilots with the lowest system ids."""
    mavsdk = await stack.enter_async_context(Mavsdk(_config()))
    await mavsdk.add_any_connection(url)
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while True:
        found = {await s.get_system_id(): s for s in await mavsdk.get_systems() if await s.has_autopilot()}
        if len(found) >= count:
            return [found[k] for k in sorted(found)[:count]]
        if loop.time() > end:
            raise TimeoutError(f"{len(found)} of {count} vehicles on {url} within {timeout_s:g} s "
                               f"(system ids seen: {sorted(found) or 'none'})")
        await asyncio.sleep(0.2)


async def _main(args: argparse.Namespace) -> int:
    shared = args.connect is not None
    urls = [args.connect] * args.count if shared else \
        [f"udpin://{args.bind}:{args.base_port + i}" for i in range(args.count)]
    vehicles = [Vehicle(i, url) for i, url in enumerate(urls)]
    display = Display(vehicles, sys.stdout.isatty(), args.quiet)
    drawer = asyncio.create_task(display.run())
    async with contextlib.AsyncExitStack() as stack:
        swarm = Swarm(vehicles, args, display)
        try:
            if shared:
                try:
                    systems = await connect_shared(stack, args.connect, args.count, args.timeout)
                except TimeoutError as exc:
                    print(f"fly_swarm: {exc}", file=sys.stderr)
                    return 1
                for v, s in zip(vehicles, systems, strict=True):
                    v.system, v.plugins = s, Plugins.of(s)
            else:
                await connect_each(stack, vehicles, args.timeout, swarm)
            await swarm.run()
        finally:
            await swarm.stop()
            drawer.cancel()
            await asyncio.gather(drawer, return_exceptions=True)
            display.draw()
    s = summary(vehicles)
    print(report(s), flush=True)
    if args.summary is not None:
        args.summary.write_text(json.dumps(s, indent=2) + "\n")
    return 0 if s["completed"] == s["count"] else 1


def _count(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= MAX_COUNT:
        raise argparse.ArgumentTypeError(f"must be 1..{MAX_COUNT} (MAVLink system ids), got {text!r}")
    return int(text)


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (v > 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return v


def _port(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise argparse.ArgumentTypeError(f"must be a port 1..65535, got {text!r}")
    return int(text)


def parse(argv: list[str] | None) -> argparse.Namespace:
    ap = ArgParser(prog="fly_swarm", description=__doc__.splitlines()[0])
    ap.add_argument("--count", type=_count, required=True, help="number of vehicles")
    where = ap.add_mutually_exclusive_group()
    where.add_argument("--base-port", type=_port, default=14540,
                       help="vehicle i is at udpin://BIND:BASE_PORT+i (default 14540, PX4's multi-vehicle SITL)")
    where.add_argument("--connect", metavar="URL", help="all vehicles on this one MAVSDK URL, told apart by system id")
    ap.add_argument("--bind", default="0.0.0.0", help="address the per-vehicle udpin ports bind (default 0.0.0.0)")
    ap.add_argument("--mission", type=Path, help=".plan or QGC WPL 110 file, moved to each vehicle's home "
                                                 "(default: the paper's mission)")
    ap.add_argument("--formation", type=Path, help="NORTH,EAST,UP offsets (m), one line per vehicle, "
                                                   "around the first vehicle's home")
    ap.add_argument("--log-dir", type=Path, help="one telemetry CSV per vehicle here (sysid_<id>.csv)")
    add_flight_flags(ap, "each vehicle", "a vehicle's flight", "the whole swarm flight", _positive)
    ap.add_argument("--quiet", action="store_true", help="no progress lines (failures and the summary only)")
    args = ap.parse_args(argv)
    if args.connect is None and args.base_port + args.count - 1 > 65535:
        ap.error(f"--base-port {args.base_port} + --count {args.count} runs past port 65535")
    try:  # bad files fail before any vehicle is contacted
        if args.mission is not None:
            read_mission(args.mission)
        args.formation = read_formation(args.formation, args.count) if args.formation is not None else None
    except MissionFileError as exc:
        ap.error(str(exc))
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse(argv)
    mavsdk_logging(args.verbose)
    try:
        return asyncio.run(_main(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
