"""Log a vehicle's telemetry to CSV with MAVSDK, at a chosen rate, for a duration or until landed.

Works against any MAVSDK-compatible vehicle (PX4, ArduPilot, mavquad). Rows are written and
flushed as they come, so a crash loses at most the last line, and nothing is held in memory.

    python log_telemetry.py --url udpin://0.0.0.0:14540 --out flight.csv --rate 10 --until-landed
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import math
import sys
import time
from pathlib import Path
from typing import TextIO

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk, System
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
from mavsdk.plugins.telemetry import LandedState

__all__ = ["COLUMNS", "TelemetryLogger", "connect", "mavsdk_logging"]

COLUMNS = ["t_s", "t_vehicle_s", "lat_deg", "lon_deg", "abs_alt_m", "rel_alt_m", "north_m", "east_m", "down_m",
           "vn_m_s", "ve_m_s", "vd_m_s", "roll_deg", "pitch_deg", "yaw_deg", "qw", "qx", "qy", "qz",
           "battery_v", "battery_pct", "flight_mode", "armed", "landed_state", "mission_current", "mission_total"]


def mavsdk_logging(verbose: bool) -> None:
    """Route MAVSDK's own log to stderr: everything if ``verbose``, else warnings and errors only."""
    from mavsdk.logging import LogLevel, log_subscribe

    def handler(level: LogLevel, message: str, _file: str | None, _line: int) -> bool:
        if verbose or level >= LogLevel.WARN:
            print(f"mavsdk {level.name.lower()}: {message}", file=sys.stderr)
        return True

    log_subscribe(handler)


async def connect(mavsdk: Mavsdk, url: str, timeout_s: float) -> System:
    """Add ``url`` and wait for an autopilot; TimeoutError with a readable message if none comes."""
    await mavsdk.add_any_connection(url)
    system = await mavsdk.first_autopilot(timeout_s=timeout_s)
    if system is None:
        raise TimeoutError(f"no vehicle on {url} within {timeout_s:g} s")
    return system


class TelemetryLogger:
    """Samples the telemetry getters ``rate_hz`` times per second into a CSV file."""

    def __init__(self, system: System, out: TextIO, rate_hz: float) -> None:
        self.tel = TelemetryAsync(system)
        self.mission = MissionRawAsync(system)
        self.out = out
        self.period_s = 1.0 / rate_hz
        self.writer = csv.writer(out)
        self.writer.writerow(COLUMNS)
        self.rows = 0
        self.last_landed: LandedState | None = None
        self._t0 = time.monotonic()

    async def sample(self) -> None:
        t = self.tel
        pos, pv, att, q = await t.position(), await t.position_velocity_ned(), await t.attitude_euler(), \
            await t.attitude_quaternion()
        bat, mode, armed, landed = await t.battery(), await t.flight_mode(), await t.armed(), await t.landed_state()
        progress = await self.mission.mission_progress()
        self.last_landed = landed
        row = [time.monotonic() - self._t0, att.timestamp_us * 1e-6, pos.latitude_deg, pos.longitude_deg,
               pos.absolute_altitude_m, pos.relative_altitude_m,
               pv.position.north_m, pv.position.east_m, pv.position.down_m,
               pv.velocity.north_m_s, pv.velocity.east_m_s, pv.velocity.down_m_s,
               att.roll_deg, att.pitch_deg, att.yaw_deg, q.w, q.x, q.y, q.z,
               bat.voltage_v, bat.remaining_percent, mode.name, int(armed), landed.name,
               progress.current, progress.total]
        self.writer.writerow([f"{v:.7g}" if isinstance(v, float) and math.isfinite(v) else v for v in row])
        self.out.flush()
        self.rows += 1

    async def run(self, duration_s: float = math.inf, until_landed: bool = False, stop: asyncio.Event | None = None,
                  ) -> None:
        """Sample until ``duration_s`` passes, the vehicle has flown and landed, or ``stop`` is set."""
        flew = False
        end = time.monotonic() + duration_s
        while time.monotonic() < end and not (stop is not None and stop.is_set()):
            await self.sample()
            flew = flew or self.last_landed in (LandedState.IN_AIR, LandedState.TAKING_OFF)
            if until_landed and flew and self.last_landed == LandedState.ON_GROUND:
                return
            await asyncio.sleep(self.period_s)


async def _main(args: argparse.Namespace) -> int:
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as mavsdk:
        system = await connect(mavsdk, args.url, args.timeout)
        with args.out.open("w", newline="") as fh:
            logger = TelemetryLogger(system, fh, args.rate)
            await logger.run(args.duration, args.until_landed)
    print(f"log_telemetry: {logger.rows} rows to {args.out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", default="udpin://0.0.0.0:14540", help="MAVSDK connection URL")
    ap.add_argument("--out", type=Path, default=Path("telemetry.csv"))
    ap.add_argument("--rate", type=float, default=10.0, help="rows per second (default 10)")
    ap.add_argument("--duration", type=float, default=math.inf, help="seconds to log (default: until stopped)")
    ap.add_argument("--until-landed", action="store_true", help="stop once the vehicle has flown and landed")
    ap.add_argument("--timeout", type=float, default=10.0, help="seconds to wait for the vehicle")
    ap.add_argument("--verbose", action="store_true", help="show MAVSDK's info and debug log")
    args = ap.parse_args(argv)
    mavsdk_logging(args.verbose)
    if not args.rate > 0:
        ap.error("--rate must be positive")
    try:
        return asyncio.run(_main(args))
    except (TimeoutError, OSError) as exc:
        print(f"log_telemetry: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
