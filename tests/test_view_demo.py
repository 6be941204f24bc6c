"""``mavquad demo --view``: after the flight the vehicle's view stays up, showing the flight ended, and the demo
says so in one line; Ctrl-C then ends the demo and the vehicle (no browser needed: the page's WebSocket is read
with aiohttp, as the page reads it)."""

from __future__ import annotations

import asyncio
import json
import re
import signal
import subprocess
import sys
import threading
import time
import urllib.request

import aiohttp
import pytest

from .harness import ROOT

pytestmark = pytest.mark.timeout(120)


async def _frame(url: str) -> dict[str, object]:
    async with aiohttp.ClientSession() as s, s.ws_connect(url + "ws") as ws:
        return json.loads((await ws.receive(timeout=5.0)).data)  # type: ignore[no-any-return]


def test_demo_view_stays_after_the_flight_until_ctrl_c(tmp_path):
    proc = subprocess.Popen([sys.executable, "-m", "mavquad", "demo", "--view", "--speedup", "20", "--quiet",
                             "--out", str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    lines: list[str] = []
    finished = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "finished; the view is still at" in line:
                finished.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        assert finished.wait(90), "".join(lines)
        url = re.search(r"still at (http://\S+), Ctrl-C to quit", lines[-1]).group(1)  # type: ignore[union-attr]
        with urllib.request.urlopen(url, timeout=5) as r:  # the page is still served
            assert r.status == 200 and b"mavquad view" in r.read()
        snap = asyncio.run(_frame(url))
        (v,) = snap["vehicles"]  # type: ignore[misc]
        assert v["flight_ended"] and not v["armed"] and v["landed"] == "on ground", v
        assert v["mission_total"] == 6 and all(m["reached"] for m in v["mission"]), v["mission"]
        assert any(re.search(r"demo: (\d+)/\1 waypoints reached", ln) for ln in lines), "".join(lines)
        time.sleep(0.5)
        assert proc.poll() is None  # waits for Ctrl-C, and said so
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    with pytest.raises(OSError):  # the vehicle and its view are gone with the demo
        urllib.request.urlopen(url, timeout=2)
