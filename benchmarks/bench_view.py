"""Benchmark ``mavquad view``: its CPU with N vehicles at a speedup, one WebSocket client reading every frame.

Run by hand, never in CI (shared machines are noisy):

    python benchmarks/bench_view.py [--seconds 10] [--cases 1x1,1x10,50x1]

A case ``NxS`` is N ``mavquad sim`` processes at speedup S, all sending to the view's UDP port;
the figure is the view process's CPU (user + system, from /proc) over the window, as a per cent
of one core, and the frames the client received per second.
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
import time
from pathlib import Path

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


async def _read_frames(url: str, seconds: float) -> int:
    frames = 0
    async with aiohttp.ClientSession() as s, s.ws_connect(url + "ws") as ws:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            with contextlib.suppress(asyncio.TimeoutError):
                await ws.receive(timeout=1.0)
                frames += 1
    return frames


def case(n: int, speedup: float, seconds: float) -> tuple[float, float]:
    """(view CPU %, frames per second) for ``n`` vehicles at ``speedup``."""
    port = _port()
    view = subprocess.Popen([sys.executable, "-m", "mavquad", "view", "--mavlink", f"udpin:127.0.0.1:{port}"],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)
    sims: list[subprocess.Popen[bytes]] = []
    try:
        assert view.stdout is not None
        url = re.search(r"open (\S+)", view.stdout.readline()).group(1)  # type: ignore[union-attr]
        for i in range(n):
            sims.append(subprocess.Popen([sys.executable, "-m", "mavquad", "sim", "--port", "0", "--no-log",
                                          "--out", f"127.0.0.1:{port}", "--sysid", str(i + 1),
                                          "--speedup", str(speedup)], cwd=ROOT, stdout=subprocess.DEVNULL))
        time.sleep(3.0 + 0.1 * n)  # started, heard, missions fetched
        c0, t0 = _cpu_s(view.pid), time.monotonic()
        frames = asyncio.run(_read_frames(url, seconds))
        c1, t1 = _cpu_s(view.pid), time.monotonic()
        return 100.0 * (c1 - c0) / (t1 - t0), frames / (t1 - t0)
    finally:
        for p in [*sims, view]:
            p.terminate()
        for p in [*sims, view]:
            p.wait(timeout=20)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--cases", default="1x1,1x10", help="comma-separated NxS (vehicles x speedup)")
    args = ap.parse_args()
    print("| vehicles | speedup | view CPU (% of a core) | frames/s to one client |")
    print("|---|---|---|---|")
    for spec in args.cases.split(","):
        n, s = spec.split("x")
        cpu, fps = case(int(n), float(s), args.seconds)
        print(f"| {n} | {float(s):g} | {cpu:.1f} | {fps:.1f} |", flush=True)


if __name__ == "__main__":
    main()
