"""Test harness: free ports, the vehicle as a real process or an in-process server, pymavlink clients.

Every wait has a timeout; every process and thread started is stopped by its context manager.
"""

from __future__ import annotations

import contextlib
import os
import re
import socket
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from mavquad.autopilot.modes import Mode
from mavquad.autopilot.vehicle import Autopilot
from mavquad.clock import Clock, PacedClock
from mavquad.mavlink.identity import PX4_MODE
from mavquad.mavlink.link import MavLink
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.server import VehicleServer
from mavquad.params import load_controller, load_vehicle

ROOT = Path(__file__).resolve().parents[1]
GCS = ROOT / "gcs_scripts"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def _sim(cmd: list[str], timeout_s: float) -> Iterator[tuple[subprocess.Popen[str], re.Match[str]]]:
    """Run ``mavquad sim`` ``cmd``; yields it and the match of its start line's ``udp HOST:PORTS`` (the bound
    ports). Its output is drained into ``proc.output`` (never a full pipe); it is stopped by its PID after."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        match = re.search(r"udp [\d.]+:([\d,]+)", line)
        assert match, f"vehicle did not start: {line}{proc.stdout.read() if proc.poll() is not None else ''}"
        out: list[str] = []
        drain = threading.Thread(target=lambda: out.extend(proc.stdout or []), daemon=True)
        drain.start()
        proc.output, proc.drain = out, drain  # type: ignore[attr-defined]
        yield proc, match
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@contextlib.contextmanager
def vehicle_process(*extra: str, gcs_port: int | None = None, speedup: float = 10.0, timeout_s: float = 30.0,
                    default_logs: bool = False) -> Iterator[tuple[subprocess.Popen[str], int, int]]:
    """``mavquad sim`` sending to ``gcs_port``; yields (process, its own port, gcs_port).

    It writes no flight logs unless ``extra`` names a log flag or ``default_logs`` asks for the
    vehicle's default (a new temp folder): tests leave no log folders behind."""
    gcs_port = gcs_port or free_udp_port()
    logs = () if default_logs or {"--log-dir", "--no-log"} & set(extra) else ("--no-log",)
    cmd = [sys.executable, "-m", "mavquad", "sim", "--port", "0", "--out", f"127.0.0.1:{gcs_port}",
           "--speedup", str(speedup), *logs, *extra]
    with _sim(cmd, timeout_s) as (proc, match):
        yield proc, int(match.group(1)), gcs_port


def free_udp_block(n: int, tries: int = 200) -> int:
    """A port B such that B..B+n-1 are all free UDP ports on 127.0.0.1 (for a fleet's shifted --out)."""
    import random

    for _ in range(tries):
        base = random.randint(20000, 60000 - n)
        socks: list[socket.socket] = []
        try:
            for port in range(base, base + n):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                socks.append(s)
                s.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise AssertionError(f"no {n} consecutive free UDP ports")


@contextlib.contextmanager
def fleet_process(n: int, *extra: str, speedup: float = 10.0,
                  timeout_s: float = 30.0) -> Iterator[tuple[subprocess.Popen[str], list[int], int]]:
    """``mavquad sim --count n`` (free ports) sending vehicle i to 127.0.0.1:base+i and to no GCS port;
    yields (process, each vehicle's own port, base)."""
    base = free_udp_block(n)
    cmd = [sys.executable, "-m", "mavquad", "sim", "--count", str(n), "--port", "0", "--out", f"127.0.0.1:{base}",
           "--gcs-out", "none", "--speedup", str(speedup), "--no-log", *extra]
    with _sim(cmd, timeout_s) as (proc, match):
        yield proc, [int(p) for p in match.group(1).split(",")], base


class InProcessVehicle:
    """A VehicleServer on real loopback sockets, run by a background thread."""

    def __init__(self, clock: Clock | None = None, model: str = "full", log_dir: Path | None = None,
                 ap_kw: dict[str, object] | None = None, **link_kw: object) -> None:
        self.gcs_port = free_udp_port()
        self.ap = Autopilot(load_vehicle("rtb_quadrotor"), _controller(), model, **(ap_kw or {}))  # type: ignore[arg-type]
        self.link = MavLink(0, [("127.0.0.1", self.gcs_port)], **link_kw)  # type: ignore[arg-type]
        self.clock = clock or PacedClock(20.0)
        self.server = VehicleServer(self.ap, self.link, self.clock, log_dir=log_dir)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.server.serve, args=(self._stop.is_set,), daemon=True)

    def __enter__(self) -> InProcessVehicle:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        self.link.close()
        assert not self._thread.is_alive(), "vehicle thread did not stop"


def _controller():
    import dataclasses

    return dataclasses.replace(load_controller("paper_pd"), rate_hz=250.0)


def gcs(port: int) -> mavutil.mavfile:
    """A pymavlink ground station listening on ``port`` (the vehicle sends there first)."""
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250, source_component=190,
                                      dialect="common")


def wait_for(conn: mavutil.mavfile, kind: str | list[str], timeout_s: float = 5.0,
             cond: Callable[[object], bool] | None = None) -> object:
    """The next message of ``kind`` satisfying ``cond``; AssertionError after ``timeout_s``."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        msg = conn.recv_match(type=kind, blocking=True, timeout=max(0.01, end - time.monotonic()))
        if msg is not None and (cond is None or cond(msg)):
            return msg
    raise AssertionError(f"no {kind} within {timeout_s} s")


def connect(conn: mavutil.mavfile, timeout_s: float = 5.0) -> None:
    """Wait for the vehicle's heartbeat so that replies have somewhere to go."""
    wait_for(conn, "HEARTBEAT", timeout_s)
    conn.target_system, conn.target_component = 1, 1


def command(conn: mavutil.mavfile, cmd: int, *params: float, timeout_s: float = 3.0, target: int = 1) -> int:
    """COMMAND_LONG to system ``target`` and its ACK's result."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(target, 1, cmd, 0, *p)
    ack = wait_for(conn, "COMMAND_ACK", timeout_s, lambda m: m.command == cmd and m.get_srcSystem() == target)
    return int(ack.result)  # type: ignore[attr-defined]


class LockstepGcs:
    """What a lockstep test client shares: mode and parameter changes, and what the vehicle last reported.

    A subclass sets ``conn`` (a pymavlink connection to the vehicle) and ``latest`` (the last message of
    each type) and defines ``drain()`` (read what has arrived into ``latest``)."""

    conn: mavutil.mavfile
    latest: dict[str, object]

    def drain(self) -> None:
        raise NotImplementedError

    def set_mode(self, mode: Mode) -> int:
        main, sub = PX4_MODE[mode]
        result = command(self.conn, m.MAV_CMD_DO_SET_MODE, m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        self.drain()
        return result

    def set_param(self, name: str, value: float, is_int: bool = False) -> None:
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if is_int else value
        ptype = m.MAV_PARAM_TYPE_INT32 if is_int else m.MAV_PARAM_TYPE_REAL32
        self.conn.mav.param_set_send(1, 1, name.encode(), wire, ptype)
        wait_for(self.conn, "PARAM_VALUE", 3, lambda p: p.param_id == name)

    # what the vehicle reported
    def mode(self) -> int:
        return self.latest["HEARTBEAT"].custom_mode  # type: ignore[attr-defined]

    def armed(self) -> bool:
        return bool(self.latest["HEARTBEAT"].base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)  # type: ignore[attr-defined]

    def ned(self) -> tuple[float, float, float, float, float, float]:
        p = self.latest["LOCAL_POSITION_NED"]
        return p.x, p.y, p.z, p.vx, p.vy, p.vz  # type: ignore[attr-defined]
