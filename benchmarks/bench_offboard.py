"""Benchmark offboard control: setpoint-to-motion latency and the CPU cost of a 50 Hz stream, at 1x.

Run by hand, never in CI (shared machines are noisy):

    python benchmarks/bench_offboard.py [--steps 10] [--seconds 20]

Both figures come from one real ``mavquad sim`` process at speedup 1 (real time) on loopback UDP,
with pymavlink as the companion computer streaming SET_POSITION_TARGET_LOCAL_NED at 50 Hz.

- **Latency**: hovering in OFFBOARD on a zero-velocity stream, the companion switches the stream to a
  velocity step of ``STEP_M_S`` north (then back to zero). Latency = wall time from sending the first
  setpoint of the step to receiving the first LOCAL_POSITION_NED (streamed at 100 Hz for the
  measurement) whose north velocity has moved by more than 10 % of the step. It includes the UDP
  hops, the wait for the next controller tick, the reference's jerk-limited acceleration
  (MPC_JERK_MAX) and the vehicle's own response.
- **CPU**: the vehicle process's CPU (user + system, /proc) while it hovers in Hold with no stream,
  then while it hovers in OFFBOARD on the 50 Hz stream, in the same run; as percent of one core and
  as the ratio of the two.
"""

from __future__ import annotations

import argparse
import math
import os
import re
import socket
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

ROOT = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")
STREAM_HZ = 50.0
STEP_M_S = 2.0
VELOCITY_MASK = 0b110111000111  # velocity only: position, acceleration, yaw and yaw rate ignored
MAV_FRAME_LOCAL_NED = 1


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


class Companion:
    """pymavlink streaming a velocity setpoint every 1 / STREAM_HZ while it waits for anything."""

    def __init__(self, port: int) -> None:
        self.conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=250, source_component=191)
        self.conn.wait_heartbeat(timeout=10)
        self.vn = 0.0
        self.streaming = False
        self._next = 0.0

    def pump(self, timeout_s: float):
        """One received message (or None), sending the setpoint whenever it is due."""
        if self.streaming and time.monotonic() >= self._next:
            self.send()
        wait = min(timeout_s, self._next - time.monotonic()) if self.streaming else timeout_s
        return self.conn.recv_match(blocking=True, timeout=max(0.001, wait))

    def send(self) -> float:
        t = time.monotonic()
        self.conn.mav.set_position_target_local_ned_send(0, 1, 1, MAV_FRAME_LOCAL_NED, VELOCITY_MASK, 0, 0, 0,
                                                         self.vn, 0, 0, 0, 0, 0, 0, 0)
        self._next = t + 1.0 / STREAM_HZ
        return t

    def wait(self, seconds: float, kind: str | None = None, cond=None):
        """The first ``kind`` message meeting ``cond`` within ``seconds`` (None); no ``kind``: just ``seconds``."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            msg = self.pump(end - time.monotonic())
            if msg is not None and kind is not None and msg.get_type() == kind and (cond is None or cond(msg)):
                return msg
        return None

    def command(self, cmd: int, *p: float) -> int:
        self.conn.mav.command_long_send(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
        ack = self.wait(3.0, "COMMAND_ACK", lambda a: a.command == cmd)
        assert ack is not None, f"no ack for {cmd}"
        return int(ack.result)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=10, help="velocity steps timed (half up, half down)")
    ap.add_argument("--seconds", type=float, default=20.0, help="CPU measuring window per phase")
    args = ap.parse_args()
    gcs_port = free_port()
    proc = subprocess.Popen([sys.executable, "-m", "mavquad", "sim", "--port", "0", "--out", f"127.0.0.1:{gcs_port}",
                             "--speedup", "1"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        assert proc.stdout is not None and re.search(r"udp [\d.]+:(\d+)", proc.stdout.readline())
        threading.Thread(target=proc.stdout.read, daemon=True).start()  # never a full pipe
        c = Companion(gcs_port)
        assert c.command(400, 1) == 0  # arm
        assert c.command(22, *[math.nan] * 6, 488.0 + 5.0) == 0  # take off to 5 m
        assert c.wait(30.0, "LOCAL_POSITION_NED", lambda p: p.z < -4.9) is not None
        c.wait(3.0)

        c0, w0 = cpu_seconds(proc.pid), time.monotonic()
        c.wait(args.seconds)  # Hold, nothing streamed
        hold = 100 * (cpu_seconds(proc.pid) - c0) / (time.monotonic() - w0)

        c.streaming = True
        c.wait(1.0)
        assert c.command(176, 1, 6, 0) == 0  # DO_SET_MODE OFFBOARD
        c.wait(3.0)
        c0, w0 = cpu_seconds(proc.pid), time.monotonic()
        c.wait(args.seconds)  # OFFBOARD, 50 Hz stream
        offboard = 100 * (cpu_seconds(proc.pid) - c0) / (time.monotonic() - w0)

        assert c.command(511, 32, 10_000) == 0  # LOCAL_POSITION_NED at 100 Hz for the timing
        latencies = []
        for i in range(args.steps):
            before, c.vn = c.vn, (STEP_M_S if i % 2 == 0 else 0.0)
            threshold = before + 0.1 * (c.vn - before)
            sent = c.send()
            msg = c.wait(5.0, "LOCAL_POSITION_NED",
                         lambda p, b=before, th=threshold: (p.vx - th) * (1 if c.vn > b else -1) > 0)
            assert msg is not None, "the vehicle did not respond"
            latencies.append(time.monotonic() - sent)
            c.wait(4.0)  # settle
    finally:
        proc.terminate()
        proc.wait(timeout=10)

    ms = sorted(1000 * t for t in latencies)
    print(f"setpoint-to-motion latency at 1x ({len(ms)} steps of {STEP_M_S} m/s, 10 % threshold, "
          f"LOCAL_POSITION_NED at 100 Hz): median {statistics.median(ms):.0f} ms, min {ms[0]:.0f}, max {ms[-1]:.0f}")
    print(f"vehicle CPU at 1x: Hold, no stream {hold:.2f} %; OFFBOARD with a {STREAM_HZ:.0f} Hz stream {offboard:.2f} %"
          f" of one core (x {offboard / hold:.2f}, +{offboard - hold:.2f} points)")


if __name__ == "__main__":
    main()
