"""Benchmark flight logs: what logging costs the vehicle loop, and how fast a 10-minute log downloads.

Run by hand, never in CI (shared machines are noisy):

    python benchmarks/bench_logs.py [--hover S] [--pairs N]

1. Per-tick cost, in process: the autopilot hovering, ``ap.tick()`` and the flight logger's
   ``on_sim_tick()`` after it (the server's hook), each in microseconds per controller tick.
2. Sustained speedup of ``mavquad sim --speedup inf`` over ``--hover`` simulated seconds of hover
   (600: a 10-minute flight), with ``--no-log`` and with ``--log-dir`` (same run, so the ratio is the
   figure), from the ATTITUDE time stamps as bench_vehicle.py does. The logging run then lands.
3. Download of that log over pymavlink (LOG_REQUEST_LIST, then LOG_REQUEST_DATA in MAVSDK's
   46 080-byte chunks, asking again for what is missing; checked byte for byte against the file),
   from the same vehicle and from a fresh ``mavquad sim`` at speedup 1 serving the same folder (as
   after a real flight); then with MAVSDK's ``download_log_file`` at speedup 1.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import math
import shutil
import tempfile
import time
from pathlib import Path

from bench_vehicle import command, free_port, gcs, start, stop, take_off  # sets MAVLINK20 before pymavlink
from pymavlink import mavutil

from mavquad.autopilot.vehicle import Autopilot
from mavquad.clock import LockstepClock
from mavquad.mavlink.flight_log import FlightLog
from mavquad.mavlink.link import MavLink
from mavquad.mavlink.server import VehicleServer
from mavquad.params import load_controller, load_vehicle

CHUNK = 512 * 90  # MAVSDK's request size


def bench_tick_cost(ticks: int, repeats: int = 5) -> tuple[float, float]:
    """Microseconds per controller tick hovering: the tick, and the flight logger's hook after it (logging).

    Both are timed inside the same loop, so load on the machine hits them alike; best of ``repeats``.
    """
    clock = time.perf_counter
    with tempfile.TemporaryDirectory(prefix="mavquad-bench-") as d:
        ap = Autopilot(load_vehicle("rtb_quadrotor"), dataclasses.replace(load_controller("paper_pd"), rate_hz=250.0))
        link = MavLink(0, [])
        srv = VehicleServer(ap, link, LockstepClock(), log_dir=Path(d))
        flight_log = next(s for s in srv.services if isinstance(s, FlightLog))
        ap.arm()
        ap.takeoff(2.5)
        while ap.t_s < 5.0:
            ap.tick()
        hook = flight_log.on_sim_tick
        hook()
        assert flight_log.recording
        best_tick = best_hook = math.inf
        for _ in range(repeats):
            tick = log = timer = 0.0
            for _ in range(ticks):
                a = clock()
                ap.tick()
                b = clock()
                hook()
                c = clock()
                tick, log = tick + b - a, log + c - b
            for _ in range(ticks):
                a = clock()
                timer += clock() - a
            best_tick = min(best_tick, (tick - timer) / ticks * 1e6)
            best_hook = min(best_hook, (log - timer) / ticks * 1e6)
        flight_log.close()
        link.close()
    return best_tick, best_hook


def _sim_seconds(conn: mavutil.mavfile) -> float:
    msg = conn.recv_match(type="ATTITUDE", blocking=True, timeout=5)
    assert msg is not None, "no ATTITUDE"
    return float(msg.time_boot_ms) / 1000


def _entries(conn: mavutil.mavfile) -> list:
    conn.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    out = [conn.recv_match(type="LOG_ENTRY", blocking=True, timeout=5)]
    while out[-1] is not None and out[-1].id < out[-1].last_log_num:
        out.append(conn.recv_match(type="LOG_ENTRY", blocking=True, timeout=5))
    assert None not in out, "LOG_ENTRY missing"
    return out


def _download(conn: mavutil.mavfile, log_dir: Path) -> tuple[int, float, int]:
    """(size, MB/s, chunks asked again) of the newest log, in MAVSDK's chunks; checked against the file."""
    entry = _entries(conn)[-1]
    size, data, retries = entry.size, bytearray(entry.size), 0
    t0 = time.perf_counter()
    for ofs in range(0, size, CHUNK):
        end = min(ofs + CHUNK, size)
        want = set(range(ofs, end, 90))
        last = max(want)
        while want:
            first = min(want)
            retries += first != ofs
            conn.mav.log_request_data_send(1, 1, entry.id, first, end - first)
            while want and (msg := conn.recv_match(type="LOG_DATA", blocking=True, timeout=0.5)) is not None:
                if msg.id == entry.id and msg.ofs in want:
                    data[msg.ofs:msg.ofs + msg.count] = bytes(msg.data[:msg.count])
                    want.discard(msg.ofs)
                if msg.id == entry.id and msg.ofs == last:  # the range has been sent: ask at once for what is lost
                    break
    rate = size / (time.perf_counter() - t0) / 1e6
    (disk,) = [p for p in log_dir.glob("*/*.ulg") if p.stat().st_size == size]
    assert bytes(data) == disk.read_bytes(), "download differs from the file"
    return size, rate, retries


def hover(hover_s: float, log_dir: Path | None) -> tuple[float, tuple[int, float, int] | None]:
    """Sustained speedup of ``--speedup inf`` over ``hover_s`` simulated seconds of hover, logging to ``log_dir``
    (None: ``--no-log``); when logging, land and download the flight's log from the same vehicle."""
    port = free_port()
    proc, _ = start(port, "inf", *(["--no-log"] if log_dir is None else ["--log-dir", str(log_dir)]))
    try:
        conn = gcs(port)
        take_off(conn)
        first = last = _sim_seconds(conn)
        w0 = time.monotonic()
        while last - first < hover_s:
            last = _sim_seconds(conn)
        speedup = (last - first) / (time.monotonic() - w0)
        if log_dir is None:
            return speedup, None
        command(conn, 21, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)  # NAV_LAND
        disarmed = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=30,
                                   condition="not HEARTBEAT.base_mode & 128")
        assert disarmed is not None, "no disarm after landing"
        time.sleep(0.5)  # the log closes after the disarm's loop iteration
        return speedup, _download(conn, log_dir)
    finally:
        stop(proc)


def download_pymavlink(log_dir: Path) -> tuple[int, float, int]:
    """(size, MB/s, chunks asked again) of the newest log from a fresh vehicle at speedup 1."""
    port = free_port()
    proc, _ = start(port, 1, "--log-dir", str(log_dir))
    try:
        return _download(gcs(port), log_dir)
    finally:
        stop(proc)


def download_mavsdk(log_dir: Path, into: Path, speedup: float | str) -> float:
    """MB/s of MAVSDK's LogFiles.download_log_file for the newest log, from a fresh vehicle at ``speedup``."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync, LogFilesResult

    port = free_port()
    procs = []

    async def session() -> float:
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as msdk:
            await msdk.add_any_connection(f"udpin://127.0.0.1:{port}")
            procs.append(start(port, speedup, "--log-dir", str(log_dir))[0])
            drone = await msdk.first_autopilot(timeout_s=10)
            files = LogFilesAsync(drone)
            entry = (await files.get_entries())[-1]
            t0 = time.perf_counter()
            async for result, _ in files.download_log_file(entry, str(into)):
                if result == LogFilesResult.SUCCESS:
                    break
            rate = entry.size_bytes / (time.perf_counter() - t0) / 1e6
            (disk,) = [p for p in log_dir.glob("*/*.ulg") if p.stat().st_size == entry.size_bytes]
            assert into.read_bytes() == disk.read_bytes(), "MAVSDK's download differs from the file"
            into.unlink()
            return rate

    try:
        return asyncio.run(session())
    finally:
        for p in procs:
            stop(p)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--hover", type=float, default=600.0, help="simulated seconds of hover in the logged flight")
    ap.add_argument("--pairs", type=int, default=1, help="runs without and with logs (ratios per pair)")
    args = ap.parse_args()
    tick, hook = bench_tick_cost(20_000)
    print(f"in process, hovering: a controller tick {tick:.1f} us, the flight logger after it {hook:.2f} us "
          f"({100 * hook / tick:.1f} %)")
    with tempfile.TemporaryDirectory(prefix="mavquad-bench-logs-") as d:
        log_dir = Path(d) / "logs"
        for _ in range(args.pairs):
            without, _ = hover(args.hover, None)
            shutil.rmtree(log_dir, ignore_errors=True)
            with_log, got = hover(args.hover, log_dir)
            assert got is not None
            print(f"sustained speedup (--speedup inf, {args.hover:.0f} s hovering): {without:.0f}x without logs, "
                  f"{with_log:.0f}x logging (ratio {with_log / without:.2f})")
        size, rate, retries = got
        print(f"log of a flight of {args.hover:.0f} s hover: {size / 1e6:.2f} MB; pymavlink download from that vehicle "
              f"(--speedup inf): {rate:.2f} MB/s ({retries} ranges asked again)")
        size, rate, retries = download_pymavlink(log_dir)
        print(f"pymavlink download at speedup 1: {rate:.2f} MB/s ({retries} ranges asked again)")
        for speedup in ("inf", 1):
            rate = download_mavsdk(log_dir, Path(d) / "mavsdk.ulg", speedup)
            print(f"MAVSDK download_log_file from a vehicle at --speedup {speedup}: {rate:.2f} MB/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
