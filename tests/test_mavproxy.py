"""MAVProxy (PyPI) as a second, independent ground station: load the paper's WPL mission, arm, fly it.

MAVProxy runs headless here with its console on a pipe. Its ``mode MISSION`` fails on PX4 mode
tuples in 1.8.75 ("required argument is not a float", a MAVProxy bug), so the test sends
DO_SET_MODE(AUTO, MISSION) with MAVProxy's own ``long`` command, as a user would.
"""

from __future__ import annotations

import queue
import re
import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from .harness import ROOT, vehicle_process

pytestmark = pytest.mark.timeout(120)
MISSION = ROOT / "params" / "missions" / "paper.waypoints"


class Console:
    """MAVProxy's console on pipes: send a line, wait for a line matching a pattern."""

    def __init__(self, port: int, cwd: Path) -> None:
        exe = shutil.which("mavproxy.py") or str(Path(sys.executable).parent / "mavproxy.py")
        self.proc = subprocess.Popen([sys.executable, exe, "--master", f"udpin:127.0.0.1:{port}",
                                      "--source-system", "251", "--nowait"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=cwd)
        self.lines: queue.Queue[str] = queue.Queue()
        self.seen: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip())

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout_s: float = 20.0) -> str:
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=0.2)
            except queue.Empty:
                continue
            self.seen.append(line)
            if re.search(pattern, line):
                return line
        raise AssertionError(f"MAVProxy never printed /{pattern}/; last lines: {self.seen[-15:]}")

    def close(self) -> None:
        self.proc.terminate()
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()


def test_mavproxy_loads_and_flies_the_paper_mission(tmp_path: Path):
    with vehicle_process(speedup=5) as (_, _, port):
        mp = Console(port, tmp_path)
        try:
            mp.expect(r"online system 1")
            mp.send(f"wp load {MISSION}")
            mp.expect(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED")
            mp.send("wp list")
            mp.expect(r"^21 3 47\.39774")  # the last item read back: NAV_LAND at home
            mp.send("arm throttle")
            mp.expect(r"^ARMED")
            mp.send("long DO_SET_MODE 1 4 4")
            mp.expect(r"DO_SET_MODE: ACCEPTED")
            mp.expect(r"Mode MISSION")
            mp.expect(r"^waypoint 6", 60)
            mp.expect(r"Landing detected", 60)
            mp.expect(r"^DISARMED", 30)
        finally:
            mp.close()
