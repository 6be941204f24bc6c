"""Benchmark the MAVLink vehicle: start-to-healthy, CPU at real time, top speedup, ack latency, uploads.

Run by hand, never in CI (shared machines are noisy):

    python benchmarks/bench_vehicle.py [--quick]

Each figure is measured against a real ``mavquad sim`` process over loopback UDP, with pymavlink
(latency, CPU, speedup) and MAVSDK (health, uploads, the paper's mission) as the clients.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import os
import re
import socket
import statistics
import subprocess
import sys
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start(gcs_port: int, speedup: float | str, *extra: str) -> tuple[subprocess.Popen[str], int]:
    proc = subprocess.Popen([sys.executable, "-m", "mavquad", "sim", "--port", "0", "--out",
                             f"127.0.0.1:{gcs_port}", "--speedup", str(speedup), *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    match = re.search(r"udp [\d.]+:(\d+)", line)
    assert match, line
    return proc, int(match.group(1))


def stop(proc: subprocess.Popen[str]) -> None:
    proc.terminate()
    proc.wait(timeout=10)


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def gcs(port: int) -> mavutil.mavfile:
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250, source_component=190)
    conn.wait_heartbeat(timeout=10)
    return conn


def command(conn: mavutil.mavfile, cmd: int, *p: float) -> float:
    """Round trip of one COMMAND_LONG to its ACK, seconds."""
    params = list(p) + [0.0] * (7 - len(p))
    t0 = time.perf_counter()
    conn.mav.command_long_send(1, 1, cmd, 0, *params)
    while True:
        msg = conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=2)
        assert msg is not None, "no ack"
        if msg.command == cmd:
            return time.perf_counter() - t0


def take_off(conn: mavutil.mavfile) -> None:
    command(conn, 400, 1)
    command(conn, 22, *[math.nan] * 7)
    conn.recv_match(type="GLOBAL_POSITION_INT", blocking=True, timeout=5,
                    condition="GLOBAL_POSITION_INT.relative_alt > 2000")


def bench_cpu_real_time(seconds: float) -> float:
    port = free_port()
    proc, _ = start(port, 1)
    try:
        conn = gcs(port)
        take_off(conn)
        time.sleep(3)
        c0, w0 = cpu_seconds(proc.pid), time.monotonic()
        end = w0 + seconds
        while time.monotonic() < end:
            conn.recv_match(blocking=True, timeout=0.5)  # keep draining, as a GCS would
        return 100 * (cpu_seconds(proc.pid) - c0) / (time.monotonic() - w0)
    finally:
        stop(proc)


def bench_max_speedup(seconds: float) -> float:
    port = free_port()
    proc, _ = start(port, "inf")
    try:
        conn = gcs(port)
        take_off(conn)
        first = conn.recv_match(type="ATTITUDE", blocking=True, timeout=5)
        w0 = time.monotonic()
        last = first
        while time.monotonic() - w0 < seconds:
            m = conn.recv_match(type="ATTITUDE", blocking=True, timeout=1)
            last = m or last
        return (last.time_boot_ms - first.time_boot_ms) / 1000 / (time.monotonic() - w0)
    finally:
        stop(proc)


def bench_latency(speedup: float, n: int) -> tuple[float, float]:
    port = free_port()
    proc, _ = start(port, speedup)
    try:
        conn = gcs(port)
        take_off(conn)
        rtts = sorted(command(conn, 31337) for _ in range(n))
        return statistics.median(rtts) * 1e3, rtts[int(0.99 * (n - 1))] * 1e3
    finally:
        stop(proc)


def bench_health_and_uploads() -> tuple[float, dict[int, float]]:
    """MAVSDK listens first; then the vehicle process is spawned; time until health_all_ok."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.mission_raw import MissionItem

    port = free_port()
    procs = []

    async def session() -> tuple[float, dict[int, float]]:
        async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as m:
            await m.add_any_connection(f"udpin://127.0.0.1:{port}")
            t0 = time.monotonic()
            procs.append(start(port, 1)[0])
            drone = await m.first_autopilot(timeout_s=10)
            async for ok in TelemetryAsync(drone).subscribe_health_all_ok():
                if ok:
                    break
            healthy = time.monotonic() - t0
            mr, uploads = MissionRawAsync(drone), {}
            for n in (3, 500):
                items = [MissionItem(i, 3, 16, int(i == 0), 1, 0.0, 1.0, 0.0, math.nan,
                                     473977420 + 100 * i, 85455940, 10.0, 0) for i in range(n)]
                u0 = time.monotonic()
                await mr.upload_mission(items)
                uploads[n] = time.monotonic() - u0
            return healthy, uploads

    try:
        return asyncio.run(session())
    finally:
        for p in procs:
            stop(p)


def bench_mission_at(speedup: float) -> tuple[bool, float]:
    port = free_port()
    proc, _ = start(port, speedup)
    try:
        t0 = time.monotonic()
        r = subprocess.run([sys.executable, str(ROOT / "gcs_scripts" / "fly_mission.py"), "--url",
                            f"udpin://127.0.0.1:{port}", "--quiet", "--rate", "50"],
                           capture_output=True, text=True, timeout=300)
        return r.returncode == 0, time.monotonic() - t0
    finally:
        stop(proc)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="shorter windows (noisier)")
    args = ap.parse_args()
    window = 5.0 if args.quick else 20.0
    healthy, uploads = bench_health_and_uploads()
    print(f"vehicle process spawn to MAVSDK health_all_ok (MAVSDK already listening): {healthy:.2f} s")
    print(f"MAVSDK mission_raw upload: 3 items {uploads[3] * 1e3:.0f} ms, 500 items {uploads[500]:.2f} s")
    print(f"CPU at real time, hovering, full model: {bench_cpu_real_time(window):.1f} % of one core")
    print(f"sustained speedup (--speedup inf, hovering): {bench_max_speedup(window / 2):.0f}x")
    for s in (1.0, 100.0):
        med, p99 = bench_latency(s, 300 if args.quick else 1000)
        print(f"command-ack round trip at speedup {s:g}: median {med:.2f} ms, p99 {p99:.2f} ms")
    for s in (50, 100, 150, 200, 300):
        ok, wall = bench_mission_at(s)
        outcome = "completed" if ok else "FAILED"
        print(f"paper mission with fly_mission.py at speedup {s}: {outcome} in {wall:.1f} s wall")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
