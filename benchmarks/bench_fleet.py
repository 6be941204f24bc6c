"""Benchmark many vehicles in one process (`mavquad sim --count N`): real-time factor, heartbeats, acks, CPU, memory.

Run by hand, never in CI (the machine is shared and noisy):

    python benchmarks/bench_fleet.py                                   # N = 1 ... 300 at 1x, 10 s windows
    python benchmarks/bench_fleet.py --speedup 1,10 --find-max --json fleet.json
    python benchmarks/bench_fleet.py --counts 1,50,100,200 --window 6   # quick

For each N and speedup S, a real ``mavquad sim --count N --speedup S --port 0 --out 127.0.0.1:B
--gcs-out none --no-log`` process (vehicle i sends to B + i). By default every vehicle is armed and
taken off, and the figures are taken while all hover in AUTO.LOITER (``--ground`` leaves them on the
ground). After settling, over a window of wall time:

- each vehicle's achieved real-time factor: the advance of its ATTITUDE ``time_boot_ms`` (simulated
  time) over the wall time between the first and last ATTITUDE of the window;
- each vehicle's heartbeat rate (intervals between its HEARTBEATs, per wall second); the vehicle
  heartbeats at 1 Hz of simulated time (never below 1 Hz of wall time, docs/mavlink.md), so S Hz;
- ack latency: REQUEST_MESSAGE(HOME_POSITION) as COMMAND_LONG to random vehicles at ``--ack-rate``,
  matched with the COMMAND_ACK by source system and command;
- the sim process's CPU (utime + stime, % of one core) and resident memory (VmRSS at the window's end);
- datagrams lost (gaps in each vehicle's MAVLink sequence numbers).

N "holds" speedup S when every vehicle reports, every real-time factor is within 0.95-1.05 x S, every
heartbeat rate within 10 % of S Hz, and ack p99 < 20 ms with no ack lost (issue 9). ``--find-max``
bisects between the last count that held and the first that did not. Memory per added vehicle is the
least-squares slope of RSS against N over all runs; base memory is the intercept (and RSS at N = 1).

The monitor shares the 2 cores with the sim, so it is kept cheap: one selector over the N sockets, raw
datagrams, the MAVLink 2 header read by index (sysid byte 5, msgid bytes 7-9), payload fields unpacked
with ``struct`` only for the three messages used. Commands are packed with pymavlink (a few per second).
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
import queue
import random
import re
import selectors
import socket
import statistics
import struct
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

ROOT = Path(__file__).resolve().parents[1]
CLK_TCK = os.sysconf("SC_CLK_TCK")
MAX_COUNT = 254  # MAVLink system ids 1-254 (issue 9)

STX2 = 0xFD
MSG_HEARTBEAT, MSG_ATTITUDE, MSG_COMMAND_ACK = 0, 30, 77
CMD_ARM, CMD_TAKEOFF, CMD_REQUEST_MESSAGE = 400, 22, 512
MSG_HOME_POSITION = 242  # what the ack-latency probe asks for: changes nothing on the vehicle
RESULT_ACCEPTED = 0
PX4_AUTO_LOITER = 4 << 16 | 3 << 24  # custom_mode of AUTO.LOITER (px4_custom_mode.h), where takeoff ends
GCS_SYSID, GCS_COMPID = 255, 190

RTF_BAND = (0.95, 1.05)  # x speedup, every vehicle (issue 9)
HEARTBEAT_TOL = 0.10  # relative, every vehicle
ACK_P99_MAX_MS = 20.0
ACK_TIMEOUT_S = 1.0


# --------------------------------------------------------------------------- the sim process


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmRSS")


def loadavg() -> list[float]:
    return [float(x) for x in Path("/proc/loadavg").read_text().split()[:3]]


class Sim:
    """One ``mavquad sim --count n`` process; its stdout is drained by a thread (kept for errors)."""

    def __init__(self, n: int, speedup: float, base: int, timeout_s: float) -> None:
        cmd = [sys.executable, "-m", "mavquad", "sim", "--count", str(n), "--speedup", f"{speedup:g}",
               "--port", "0", "--out", f"127.0.0.1:{base}", "--gcs-out", "none", "--no-log"]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
        self.lines: queue.Queue[str] = queue.Queue()
        self.output: list[str] = []
        threading.Thread(target=self._drain, daemon=True).start()
        try:
            first = self.lines.get(timeout=timeout_s)
        except queue.Empty:
            self.stop()
            raise RuntimeError(f"--count {n}: no start line in {timeout_s:.0f} s") from None
        match = re.search(r"udp [\d.]+:([\d,]+) ", first)
        if not match:
            self.stop()
            raise RuntimeError(f"--count {n} did not start: {''.join(self.output)}")
        self.ports = [int(p) for p in match.group(1).split(",")]
        if len(self.ports) != n:
            self.stop()
            raise RuntimeError(f"--count {n}: {len(self.ports)} ports in {first!r}")

    def _drain(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.output.append(line)
            self.lines.put(line)

    @property
    def pid(self) -> int:
        return self.proc.pid

    def stop(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


# --------------------------------------------------------------------------- the monitor


@dataclass
class Track:
    """What the monitor keeps per vehicle (indexed by system id)."""

    att_first: tuple[float, int] | None = None  # (wall s, time_boot_ms) in the window
    att_last: tuple[float, int] | None = None
    beats: list[float] = field(default_factory=list)  # wall s of heartbeats in the window
    mode: int = -1  # last heartbeat's custom_mode
    seen: bool = False
    seq: int = -1
    received: int = 0
    lost: int = 0


class Monitor:
    """N UDP sockets bound at base ... base + N - 1 (vehicle i sends to base + i), read with one selector."""

    def __init__(self, n: int) -> None:
        self.n = n
        self.socks, self.base = self._bind_block(n)
        self.sel = selectors.DefaultSelector()
        for s in self.socks:
            self.sel.register(s, selectors.EVENT_READ)
        self.tracks = [Track() for _ in range(256)]
        self.recording = False
        self.pending: dict[tuple[int, int], float] = {}  # (sysid, command) -> perf_counter at send
        self.acks: dict[tuple[int, int], int] = {}  # last result per (sysid, command)
        self.latencies: list[float] = []
        self.probing = False  # latencies recorded only for the window's probes
        self.mav = mavlink2.MAVLink(None, srcSystem=GCS_SYSID, srcComponent=GCS_COMPID)
        self.ports: list[int] = []

    @staticmethod
    def _bind_block(n: int, tries: int = 200) -> tuple[list[socket.socket], int]:
        """Bind n consecutive free ports and keep them (no window for someone else to take one)."""
        for _ in range(tries):
            base = random.randint(20000, 60000 - n)
            socks: list[socket.socket] = []
            try:
                for port in range(base, base + n):
                    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                    socks.append(s)
                    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
                    s.bind(("127.0.0.1", port))
                    s.setblocking(False)
                return socks, base
            except OSError:
                for s in socks:
                    s.close()
        raise RuntimeError(f"no {n} consecutive free UDP ports")

    def close(self) -> None:
        self.sel.close()
        for s in self.socks:
            s.close()

    def pump(self, timeout: float) -> None:
        """Wait up to ``timeout`` for datagrams, then drain every ready socket."""
        for key, _ in self.sel.select(timeout):
            sock = key.fileobj
            assert isinstance(sock, socket.socket)
            now = time.perf_counter()
            while True:
                try:
                    data = sock.recv(4096)
                except BlockingIOError:
                    break
                self._datagram(data, now)

    def _datagram(self, data: bytes, now: float) -> None:
        off, size = 0, len(data)
        while off + 12 <= size and data[off] == STX2:
            plen = data[off + 1]
            end = off + 12 + plen + (13 if data[off + 2] & 1 else 0)
            tr = self.tracks[data[off + 5]]
            seq = data[off + 4]
            if tr.seq >= 0:
                tr.lost += (seq - tr.seq - 1) & 0xFF
            tr.seq = seq
            tr.received += 1
            tr.seen = True
            msgid = data[off + 7] | data[off + 8] << 8 | data[off + 9] << 16
            if msgid == MSG_ATTITUDE:
                if self.recording:
                    # MAVLink 2 trims trailing zero bytes of the payload: pad before unpacking
                    (tb,) = struct.unpack_from("<I", data[off + 10:off + 10 + min(plen, 4)].ljust(4, b"\0"))
                    if tr.att_first is None:
                        tr.att_first = (now, tb)
                    tr.att_last = (now, tb)
            elif msgid == MSG_HEARTBEAT:
                (tr.mode,) = struct.unpack_from("<I", data[off + 10:off + 10 + min(plen, 4)].ljust(4, b"\0"))
                if self.recording:
                    tr.beats.append(now)
            elif msgid == MSG_COMMAND_ACK:
                cmd, result = struct.unpack_from("<HB", data[off + 10:off + 10 + min(plen, 3)].ljust(3, b"\0"))
                key = (data[off + 5], cmd)
                self.acks[key] = result
                t0 = self.pending.pop(key, None)
                if t0 is not None and self.probing:
                    self.latencies.append(now - t0)
            off = end

    def command(self, i: int, cmd: int, *params: float) -> None:
        """COMMAND_LONG to vehicle i (system id 1 + i), sent from the socket it streams to, so the ack comes back."""
        p = list(params) + [0.0] * (7 - len(params))
        frame = self.mav.command_long_encode(1 + i, 1, cmd, 0, *p).pack(self.mav)
        self.pending[(1 + i, cmd)] = time.perf_counter()
        self.acks.pop((1 + i, cmd), None)
        self.socks[i].sendto(frame, ("127.0.0.1", self.ports[i]))

    def pump_until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Pump until ``done()`` is true or the timeout; returns done()."""
        end = time.monotonic() + timeout_s
        while not done():
            left = end - time.monotonic()
            if left <= 0:
                return done()
            self.pump(min(left, 0.05))
        return True

    def _answered(self, cmd: int, ids: frozenset[int]) -> bool:
        return all((1 + i, cmd) in self.acks for i in ids)

    def command_all(self, cmd: int, params: tuple[float, ...], timeout_s: float, tries: int = 5) -> None:
        """Send ``cmd`` to every vehicle until each has ACCEPTED it, retrying refusals (``tries`` rounds)."""
        todo = set(range(self.n))
        for _ in range(tries):
            for i in sorted(todo):
                self.command(i, cmd, *params)
                self.pump(0)
            self.pump_until(functools.partial(self._answered, cmd, frozenset(todo)), timeout_s)
            todo = {i for i in todo if self.acks.get((1 + i, cmd)) != RESULT_ACCEPTED}
            if not todo:
                break
            self.pump_until(lambda: False, 0.5)  # e.g. pre-arm checks not yet passed
        for i in range(self.n):
            self.pending.pop((1 + i, cmd), None)


# --------------------------------------------------------------------------- one run


@dataclass
class Run:
    n: int
    speedup: float
    flying: int  # vehicles hovering in AUTO.LOITER when the window opened (0 with --ground)
    rtf_min: float
    rtf_median: float
    rtf_max: float
    hb_min: float
    hb_max: float
    ack_p50_ms: float
    ack_p99_ms: float
    acks: int
    acks_lost: int
    cpu_pct: float
    rss_mb: float
    lost_pct: float
    missing: int  # vehicles without two ATTITUDEs in the window
    monitor_cpu_pct: float
    load_start: list[float]
    load_end: list[float]
    held: bool
    rtf_held: bool
    why: str


def percentile(sorted_values: list[float], q: float) -> float:
    if not sorted_values:
        return math.nan
    return sorted_values[min(len(sorted_values) - 1, int(q * (len(sorted_values) - 1) + 0.5))]


def beat_rate(beats: list[float]) -> float:
    """Heartbeats per wall second from the intervals (independent of where the window cuts the phase)."""
    return (len(beats) - 1) / (beats[-1] - beats[0]) if len(beats) >= 2 and beats[-1] > beats[0] else math.nan


def measure(n: int, speedup: float, args: argparse.Namespace) -> Run:
    load_start = loadavg()
    mon = Monitor(n)
    sim = None
    try:
        sim = Sim(n, speedup, mon.base, timeout_s=30 + 0.2 * n)
        mon.ports = sim.ports
        sysids = range(1, n + 1)
        if not mon.pump_until(lambda: all(mon.tracks[s].seen for s in sysids), 15 + 0.1 * n):
            raise RuntimeError(f"--count {n}: only {sum(mon.tracks[s].seen for s in sysids)} vehicles heard")
        flying = 0
        if not args.ground:
            mon.command_all(CMD_ARM, (1.0,), timeout_s=5)
            mon.command_all(CMD_TAKEOFF, (math.nan,) * 7, timeout_s=5)
            mon.pump_until(lambda: all(mon.tracks[s].mode == PX4_AUTO_LOITER for s in sysids), 20 + 20 / speedup)
            flying = sum(mon.tracks[s].mode == PX4_AUTO_LOITER for s in sysids)
        mon.pump_until(lambda: False, args.settle)

        mon.recording = mon.probing = True
        rng = random.Random(n)
        c0, m0, w0 = cpu_seconds(sim.pid), time.process_time(), time.perf_counter()
        end, next_probe = w0 + args.window, w0
        while (now := time.perf_counter()) < end:
            if now >= next_probe:
                i = rng.randrange(n)
                if (1 + i, CMD_REQUEST_MESSAGE) not in mon.pending:
                    mon.command(i, CMD_REQUEST_MESSAGE, float(MSG_HOME_POSITION))
                next_probe += 1 / args.ack_rate
            mon.pump(max(0.0, min(next_probe, end) - now))
        c1, m1, w1 = cpu_seconds(sim.pid), time.process_time(), time.perf_counter()
        mon.recording = False
        rss = rss_mb(sim.pid)
        mon.pump_until(lambda: not mon.pending, ACK_TIMEOUT_S)  # the last probes' acks
        acks_lost = len(mon.pending)
        alive = sim.proc.poll() is None
    finally:
        if sim is not None:
            sim.stop()
        mon.close()
    tracks = [mon.tracks[s] for s in range(1, n + 1)]
    rtfs = [(t.att_last[1] - t.att_first[1]) / 1000 / (t.att_last[0] - t.att_first[0]) for t in tracks
            if t.att_first and t.att_last and t.att_last[0] > t.att_first[0]]
    beats = [beat_rate(t.beats) for t in tracks]
    lat = sorted(x * 1e3 for x in mon.latencies)
    received = sum(t.received for t in tracks)
    lost = sum(t.lost for t in tracks)
    run = Run(n=n, speedup=speedup, flying=flying,
              rtf_min=min(rtfs, default=math.nan), rtf_median=statistics.median(rtfs) if rtfs else math.nan,
              rtf_max=max(rtfs, default=math.nan),
              hb_min=min(beats, default=math.nan), hb_max=max(beats, default=math.nan),
              ack_p50_ms=percentile(lat, 0.5), ack_p99_ms=percentile(lat, 0.99), acks=len(lat), acks_lost=acks_lost,
              cpu_pct=100 * (c1 - c0) / (w1 - w0), rss_mb=rss, lost_pct=100 * lost / max(1, lost + received),
              missing=n - len(rtfs), monitor_cpu_pct=100 * (m1 - m0) / (w1 - w0),
              load_start=load_start, load_end=loadavg(), held=False, rtf_held=False, why="")
    run.why = verdict(run, alive)
    run.rtf_held = RTF_BAND[0] * speedup <= run.rtf_min and run.rtf_max <= RTF_BAND[1] * speedup
    run.held = not run.why
    return run


def verdict(r: Run, alive: bool) -> str:
    """Empty when N holds the speedup (issue 9's criteria), else what failed."""
    s = r.speedup
    fails = []
    if not alive:
        fails.append("process died")
    if r.missing:
        fails.append(f"{r.missing} vehicles silent")
    if not (RTF_BAND[0] * s <= r.rtf_min and r.rtf_max <= RTF_BAND[1] * s):
        fails.append("RTF")
    if not ((1 - HEARTBEAT_TOL) * s <= r.hb_min and r.hb_max <= (1 + HEARTBEAT_TOL) * s):  # NaN fails too
        fails.append("heartbeat")
    if not r.ack_p99_ms < ACK_P99_MAX_MS or r.acks_lost:
        fails.append("ack")
    return ", ".join(fails)


# --------------------------------------------------------------------------- sweep, bisection, report


def find_max(speedup: float, runs: list[Run], args: argparse.Namespace) -> tuple[int, bool]:
    """Largest N that holds ``speedup``: bisect between the last count that held and the first that did not.
    Returns (N, exact); exact is False when even the largest count tried held (then N is a lower bound)."""
    mine = sorted((r for r in runs if r.speedup == speedup), key=lambda r: r.n)
    first_fail = next((r.n for r in mine if not r.held), None)
    if first_fail is None:
        return max((r.n for r in mine), default=0), False
    lo = max((r.n for r in mine if r.held and r.n < first_fail), default=0)
    hi = first_fail
    while args.find_max and hi - lo > max(1, math.ceil(args.tolerance * lo)):
        mid = (lo + hi) // 2
        r = measure(mid, speedup, args)
        runs.append(r)
        print(row(r), flush=True)
        lo, hi = (mid, hi) if r.held else (lo, mid)
    return lo, True


def largest_rtf(runs: list[Run]) -> int:
    """Largest N whose real-time factor held, below the first N whose did not (the other criteria ignored)."""
    first_fail = min((r.n for r in runs if not r.rtf_held), default=math.inf)
    return max((r.n for r in runs if r.rtf_held and r.n < first_fail), default=0)


def derived(runs: list[Run], largest: dict[float, tuple[int, bool]]) -> dict:
    """Per speedup: the largest N (all criteria, and the real-time factor alone), memory slope and intercept."""
    per: dict[str, dict] = {}
    for s, (n, exact) in largest.items():
        mine = [r for r in runs if r.speedup == s]
        slope, base = fit(mine)
        per[f"{s:g}"] = {"largest_n": n, "largest_exact": exact, "largest_n_rtf": largest_rtf(mine),
                         "mb_per_vehicle": slope, "base_mb": base, "runs": len(mine)}
    one = [r.rss_mb for r in runs if r.n == 1]
    return {"per_speedup": per, "rss_n1_mb": statistics.fmean(one) if one else math.nan}


def fit(runs: list[Run]) -> tuple[float, float]:
    """Least-squares RSS = base + slope * N over all runs: (MB per added vehicle, base MB)."""
    xs, ys = [float(r.n) for r in runs], [r.rss_mb for r in runs]
    if len(set(xs)) < 2:
        return math.nan, math.nan
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    slope = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True)) / sum((x - mx) ** 2 for x in xs)
    return slope, my - slope * mx


HEADER = ("| N | speedup | flying | RTF min / median / max | heartbeat Hz min / max | ack p50 / p99 ms | "
          "CPU % | RSS MB | lost % | monitor CPU % | load | holds |\n"
          "|---:|---:|---:|---|---|---|---:|---:|---:|---:|---|---|")


def row(r: Run) -> str:
    held = "yes" if r.held else f"no ({r.why})"
    return (f"| {r.n} | {r.speedup:g} | {r.flying} | {r.rtf_min:.3f} / {r.rtf_median:.3f} / {r.rtf_max:.3f} | "
            f"{r.hb_min:.2f} / {r.hb_max:.2f} | {r.ack_p50_ms:.2f} / {r.ack_p99_ms:.2f} | {r.cpu_pct:.1f} | "
            f"{r.rss_mb:.0f} | {r.lost_pct:.2f} | {r.monitor_cpu_pct:.1f} | "
            f"{r.load_start[0]:.2f} → {r.load_end[0]:.2f} | {held} |")


def numbers(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--counts", default="1,10,50,100,200,300", help="vehicle counts (capped at 254)")
    ap.add_argument("--speedup", default="1", help="speedups, comma-separated (e.g. 1,10)")
    ap.add_argument("--window", type=float, default=10.0, help="measuring window, wall s")
    ap.add_argument("--settle", type=float, default=3.0, help="wall s after start (and take-off) before measuring")
    ap.add_argument("--ack-rate", type=float, default=20.0, help="ack-latency probes per wall second")
    ap.add_argument("--ground", action="store_true", help="leave the vehicles on the ground (default: hovering)")
    ap.add_argument("--find-max", action="store_true", help="bisect for the largest N that holds each speedup")
    ap.add_argument("--tolerance", type=float, default=0.05, help="bisection stops within this fraction of N")
    ap.add_argument("--json", type=Path, help="save the runs and derived figures here")
    args = ap.parse_args()
    counts = sorted({min(MAX_COUNT, int(c)) for c in numbers(args.counts) if c >= 1})
    speedups = numbers(args.speedup)

    print(f"load average at start: {' '.join(f'{x:.2f}' for x in loadavg())}\n")
    print(HEADER, flush=True)
    runs: list[Run] = []
    for s in speedups:
        for n in counts:
            runs.append(measure(n, s, args))
            print(row(runs[-1]), flush=True)
    largest = {s: find_max(s, runs, args) for s in speedups}

    doc = derived(runs, largest)
    print()
    for s, d in doc["per_speedup"].items():
        bound = "" if d["largest_exact"] else " (every count tried held: a lower bound)"
        print(f"{s}x: largest N holding it {d['largest_n']}{bound}; on the real-time factor alone "
              f"{d['largest_n_rtf']}; memory per added vehicle {d['mb_per_vehicle']:.2f} MB, "
              f"base {d['base_mb']:.0f} MB (RSS slope and intercept over {d['runs']} runs)")
    print(f"RSS at N = 1: {doc['rss_n1_mb']:.0f} MB")
    print(f"load average at end: {' '.join(f'{x:.2f}' for x in loadavg())}")
    if args.json:
        doc["runs"] = [asdict(r) for r in sorted(runs, key=lambda r: (r.speedup, r.n))]
        doc["settings"] = {k: str(v) for k, v in vars(args).items()}
        args.json.write_text(json.dumps(doc, indent=2, allow_nan=True) + "\n")
    return 0

if __name__ == "__main__":
    raise SystemExit(main())
