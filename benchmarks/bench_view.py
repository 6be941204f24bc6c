"""Benchmark ``mavquad view``: its CPU with N vehicles at a speedup, one WebSocket client reading every frame.

Run by hand, never in CI (shared machines are noisy):

    python benchmarks/bench_view.py [--seconds 10] [--cases 1x1,1x10,50x1] [--source sims|count|synthetic]

A case ``NxS`` is N vehicles at speedup S, all sending to the view's one UDP port (one listener,
per-system state), from ``--source``:

- ``sims`` (default): N ``mavquad sim`` processes with system ids 1..N;
- ``count``: one ``mavquad sim --count N --gcs-out 127.0.0.1:PORT`` (many vehicles in one process);
- ``simview``: one ``mavquad sim --count N --view`` (the view inside the simulating process, fed by
  the simulation; its view CPU is the process's CPU less the same case without ``--view``);
- ``synthetic``: this process sends N vehicles' worth of mavquad's telemetry (the same message
  types at the same rates, ~84 a second per vehicle at 1x, each vehicle on a circle), for fleets
  too large to simulate beside the view on a small machine.

The figures are the view process's CPU (user + system, from /proc) over the window, as a per cent
of one core, the frames the client received per second and their mean size, and the simulating
process(es)' CPU in the same window: with the view attached, and (``--baseline``, default on) in a
second run of the same case with nothing but a socket that drops the datagrams where the view was,
so the difference is what the view costs the simulation (its mission downloads, nothing else: the
vehicle sends the same telemetry whether anybody listens or not).

    python benchmarks/bench_view.py --source count --cases 1x1,1x10,50x1,50x10
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import os
import re
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import aiohttp

ROOT = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


async def _read_frames(url: str, seconds: float) -> tuple[int, int]:
    """(frames, bytes) read from the view's WebSocket in ``seconds``."""
    frames = size = 0
    async with aiohttp.ClientSession() as s, s.ws_connect(url + "ws", max_msg_size=0) as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            with contextlib.suppress(asyncio.TimeoutError):
                msg = await ws.receive(timeout=1.0)
                frames += 1
                size += len(msg.data)
    return frames, size


# mavquad sim's telemetry at 1x (Hz); "other" stands for the ~13 Hz of types the view does not draw
SYNTHETIC_HZ = {"ATTITUDE": 20, "ATTITUDE_QUATERNION": 10, "LOCAL_POSITION_NED": 10, "GLOBAL_POSITION_INT": 10,
                "SYS_STATUS": 5, "GPS_RAW_INT": 5, "VFR_HUD": 4, "EXTENDED_SYS_STATE": 2, "other": 13,
                "HEARTBEAT": 1, "MISSION_CURRENT": 1, "ACTUATOR_OUTPUT_STATUS": 1, "BATTERY_STATUS": 0.5,
                "HOME_POSITION": 0.5}


def _synthetic_table() -> dict[str, Callable[[Any, int, float], Any]]:
    """Encoders of the synthetic streams: (pymavlink encoder, time ms, angle on the circle) -> message."""
    import math

    return {
        "ATTITUDE": lambda e, ms, a: e.attitude_encode(ms, 0.05, 0.02, a, 0, 0, 0.2),
        "ATTITUDE_QUATERNION": lambda e, ms, a: e.attitude_quaternion_encode(ms, 1, 0, 0, 0, 0, 0, 0),
        "LOCAL_POSITION_NED": lambda e, ms, a: e.local_position_ned_encode(
            ms, 5 * math.cos(a), 5 * math.sin(a), -3, -math.sin(a), math.cos(a), 0),
        "GLOBAL_POSITION_INT": lambda e, ms, a: e.global_position_int_encode(ms, 473977420, 85455940, 491000,
                                                                             3000, 0, 0, 0, 0),
        "SYS_STATUS": lambda e, ms, a: e.sys_status_encode(0, 0, 0, 500, 16800, 1000, 90, 0, 0, 0, 0, 0, 0),
        "GPS_RAW_INT": lambda e, ms, a: e.gps_raw_int_encode(ms * 1000, 3, 473977420, 85455940, 491000,
                                                             80, 120, 100, 0, 12),
        "VFR_HUD": lambda e, ms, a: e.vfr_hud_encode(1, 1, 90, 50, 491, 0),
        "EXTENDED_SYS_STATE": lambda e, ms, a: e.extended_sys_state_encode(0, 2),
        "other": lambda e, ms, a: e.highres_imu_encode(ms * 1000, 0, 0, -9.81, 0, 0, 0, 0, 0, 0, 1013, 0, 0, 20, 0),
        "HEARTBEAT": lambda e, ms, a: e.heartbeat_encode(2, 12, 157, 0x04040000, 4),
        "MISSION_CURRENT": lambda e, ms, a: e.mission_current_encode(0, 0, 1, 0),
        "ACTUATOR_OUTPUT_STATUS": lambda e, ms, a: e.actuator_output_status_encode(ms * 1000, 4,
                                                                                   [0.6] * 4 + [0.0] * 28),
        "BATTERY_STATUS": lambda e, ms, a: e.battery_status_encode(0, 0, 0, 2500, [16800] + [65535] * 9, 500,
                                                                   -1, -1, 90),
        "HOME_POSITION": lambda e, ms, a: e.home_position_encode(473977420, 85455940, 488000, 0, 0, 0,
                                                                 [1, 0, 0, 0], 0, 0, 0),
    }


def _synthetic(port: int, n: int, speedup: float, stop: threading.Event) -> None:
    """N vehicles' telemetry from one socket until ``stop``: vehicle i circles 5 m around its home."""
    os.environ.setdefault("MAVLINK20", "1")
    from pymavlink import mavutil

    m = mavutil.mavlink
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    encs = [m.MAVLink(None, srcSystem=i + 1, srcComponent=1) for i in range(n)]
    table = _synthetic_table()
    due = {(i, k): 0.0 for i in range(n) for k in SYNTHETIC_HZ}
    t0 = time.monotonic()
    while not stop.wait(0.005):
        t = (time.monotonic() - t0) * speedup
        for (i, kind), when in due.items():
            if t < when:
                continue
            due[(i, kind)] = when + 1.0 / SYNTHETIC_HZ[kind]
            e = encs[i]
            msg = table[kind](e, int(t * 1000), 0.2 * t + i)
            sock.sendto(msg.pack(e), ("127.0.0.1", port))
    sock.close()


def _sources(kind: str, n: int, speedup: float, port: int, stop: threading.Event) -> list[subprocess.Popen[bytes]]:
    """Start ``n`` vehicles sending to ``port``; the processes to stop (none for ``synthetic``)."""
    sim = [sys.executable, "-m", "mavquad", "sim", "--port", "0", "--no-log", "--speedup", str(speedup)]
    if kind == "synthetic":
        threading.Thread(target=_synthetic, args=(port, n, speedup, stop), daemon=True).start()
        return []
    if kind in ("count", "simview"):
        return [subprocess.Popen([*sim, "--count", str(n), "--gcs-out", f"127.0.0.1:{port}",
                                  *(["--view"] if kind == "simview" else [])], cwd=ROOT, stdout=subprocess.PIPE)]
    return [subprocess.Popen([*sim, "--out", f"127.0.0.1:{port}", "--sysid", str(i + 1)], cwd=ROOT,
                             stdout=subprocess.DEVNULL) for i in range(n)]


def _warm_up_s(n: int, source: str) -> float:
    """Started, heard, mission downloads over."""
    return 3.0 + (0.1 * n if source == "sims" else 12.0)


def _sims_cpu_s(sims: list[subprocess.Popen[bytes]]) -> float:
    return sum(_cpu_s(p.pid) for p in sims)


def _view_url(proc: subprocess.Popen[bytes], pattern: str) -> str:
    """The page's URL from the first line of ``proc``'s output matching ``pattern`` (its group 1)."""
    assert proc.stdout is not None
    for line in proc.stdout:
        match = re.search(pattern, line.decode())
        if match:
            threading.Thread(target=proc.stdout.read, daemon=True).start()  # never a full pipe
            return match.group(1)
    raise RuntimeError(f"no view URL from {proc.args}")


def case(n: int, speedup: float, seconds: float, source: str) -> tuple[float | None, float, float, int, float | None]:
    """(view CPU %, frames per second, mean frame kB, vehicles shown, sim CPU %) for ``n`` vehicles at ``speedup``;
    with ``simview`` the view is in the sim process (no view CPU of its own)."""
    port = _port()
    stop = threading.Event()
    procs: list[subprocess.Popen[bytes]] = []
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        try:
            if source == "simview":  # nobody listens where the vehicles send: a socket that drops it all
                sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)
                sink.bind(("127.0.0.1", 0))
                sims = procs = _sources(source, n, speedup, sink.getsockname()[1], stop)
                view, url = None, _view_url(sims[0], r"view on (\S+)")
            else:
                view = subprocess.Popen([sys.executable, "-m", "mavquad", "view", "--mavlink",
                                         f"udpin:127.0.0.1:{port}"], cwd=ROOT, stdout=subprocess.PIPE)
                procs = [view]
                url = _view_url(view, r"open (\S+)")
                sims = _sources(source, n, speedup, port, stop)
                procs += sims
            time.sleep(_warm_up_s(n, source))
            c0, s0, t0 = _cpu_s(view.pid) if view else 0.0, _sims_cpu_s(sims), time.monotonic()
            frames, size = asyncio.run(_read_frames(url, seconds))
            c1, s1, t1 = _cpu_s(view.pid) if view else 0.0, _sims_cpu_s(sims), time.monotonic()
            shown = asyncio.run(_count_vehicles(url))
        finally:
            stop.set()
            for p in procs:
                p.terminate()
            for p in procs:
                p.wait(timeout=20)
    view_cpu = 100.0 * (c1 - c0) / (t1 - t0) if view else None
    sim_cpu = 100.0 * (s1 - s0) / (t1 - t0) if sims else None
    return view_cpu, frames / (t1 - t0), size / max(1, frames) / 1000, shown, sim_cpu


def sim_alone(n: int, speedup: float, seconds: float, source: str) -> float | None:
    """The simulating process(es)' CPU % for the same case with no view: a socket that drops what arrives."""
    if source == "synthetic":
        return None
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
        sink.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4096)  # the kernel drops the rest: no reader's cost here
        sink.bind(("127.0.0.1", 0))
        sims = _sources("count" if source == "simview" else source, n, speedup, sink.getsockname()[1],
                        threading.Event())
        try:
            time.sleep(_warm_up_s(n, source))
            s0, t0 = _sims_cpu_s(sims), time.monotonic()
            time.sleep(seconds)
            return 100.0 * (_sims_cpu_s(sims) - s0) / (time.monotonic() - t0)
        finally:
            for p in sims:
                p.terminate()
            for p in sims:
                p.wait(timeout=20)


async def _count_vehicles(url: str) -> int:
    import json

    async with aiohttp.ClientSession() as s, s.ws_connect(url + "ws", max_msg_size=0) as ws:
        return len(json.loads((await ws.receive(timeout=5.0)).data)["vehicles"])


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--cases", default="1x1,1x10", help="comma-separated NxS (vehicles x speedup)")
    ap.add_argument("--source", choices=("sims", "count", "simview", "synthetic"), default="sims",
                    help="N mavquad sim processes, one sim --count N, one sim --count N --view, or synthetic "
                         "telemetry (see above)")
    ap.add_argument("--no-baseline", dest="baseline", action="store_false",
                    help="skip the second run of each case without the view (the sim's own CPU)")
    args = ap.parse_args()
    print(f"source: {args.source}")
    print("| vehicles | speedup | view CPU (% of a core) | frames/s to one client | kB/frame | vehicles shown "
          "| sim CPU with the view | sim CPU without |")
    print("|---|---|---|---|---|---|---|---|")
    for spec in args.cases.split(","):
        n, s = spec.split("x")
        cpu, fps, kb, shown, sim = case(int(n), float(s), args.seconds, args.source)
        alone = sim_alone(int(n), float(s), args.seconds, args.source) if args.baseline else None
        print(f"| {n} | {float(s):g} | {_pct(cpu)} | {fps:.1f} | {kb:.1f} | {shown} | {_pct(sim)} | {_pct(alone)} |",
              flush=True)


if __name__ == "__main__":
    main()
