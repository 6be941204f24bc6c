"""fly_mission.py --fence with a fence that cuts the paper's mission short: every waypoint is inside it (PX4's
feasibility check looks only at waypoints), but the leg from the first to the second crosses an exclusion zone.
GF_ACTION = 5 (Land, after PX4's COM_FAIL_ACT_T Hold): the vehicle lands in place; the script's summary lists
the failsafe and where the flight ended, says so in one line and exits non-zero. A pymavlink listener on a
second vehicle output checks what the vehicle itself reported."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from .harness import GCS, ROOT, free_udp_port, gcs, vehicle_process

pytestmark = pytest.mark.timeout(120)
sys.path.insert(0, str(GCS))
import mission_files as mf  # noqa: E402

HOME = mf.Home(47.397742, 8.545594, 488.0)
ZONE = ((2.6, -1.4), (2.6, -0.1), (3.9, -0.1), (3.9, -1.4))  # north, east (m): across the leg (1.5, 1.5) -> (5, -3)


def test_fence_cuts_the_paper_mission_short_and_the_script_says_so(tmp_path: Path):
    fence = mf.Fence(polygons=(mf.Polygon(tuple(mf.local_to_global(HOME, n, e) for n, e in ZONE), False),))
    plan = tmp_path / "fence.plan"
    mf.write_plan(plan, HOME, [], fence)
    params = tmp_path / "gf.params"
    params.write_text("GF_ACTION 5\n")
    listen = free_udp_port()
    with vehicle_process("--param-file", str(params), "--out", f"127.0.0.1:{listen}", speedup=10) as (_, _, port):
        conn = gcs(listen)
        try:
            fly = subprocess.Popen([sys.executable, str(GCS / "fly_mission.py"), "--url", f"udpin://127.0.0.1:{port}",
                                    "--fence", str(plan), "--summary", str(tmp_path / "s.json"), "--quiet"],
                                   stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
            texts, latest = [], {}
            while fly.poll() is None:  # what the vehicle says, read while the script flies
                msg = conn.recv_match(blocking=True, timeout=0.05)
                if msg is not None:
                    latest[msg.get_type()] = msg
                    if msg.get_type() == "STATUSTEXT":  # the chunks of one long text share a non-zero id
                        if msg.id and msg.chunk_seq > 0 and texts:
                            texts[-1] += msg.text
                        else:
                            texts.append(msg.text)
            out, err = fly.communicate(timeout=30)
            for _ in range(200):  # the last word after the script ended
                msg = conn.recv_match(blocking=True, timeout=0.02)
                if msg is not None:
                    latest[msg.get_type()] = msg
        finally:
            fly.kill()
            conn.close()
    assert fly.returncode == 1, out + err
    assert any("Geofence: vehicle outside the fence: switching to Land" in t for t in texts), texts
    pos, hb = latest["LOCAL_POSITION_NED"], latest["HEARTBEAT"]
    assert not hb.base_mode & 128 and abs(pos.z) < 0.3  # landed and disarmed...
    assert 2.0 < pos.x < 5.5 and -2.5 < pos.y < 1.0  # ...in place: by the zone, not at the mission's end (0, 0)
    summary = json.loads((tmp_path / "s.json").read_text())
    kinds = [(e["kind"], e["text"]) for e in summary["failsafes"]]
    assert any(k == "critical" and "outside the fence: switching to Land" in t for k, t in kinds), kinds
    assert ("mode", "HOLD") in kinds and ("mode", "LAND") in kinds  # the Hold delay, then the action
    end = summary["ended"]
    assert end["by_failsafe"] and end["from_last_waypoint_m"] > 2.0
    assert math.hypot(end["north_m"] - pos.x, end["east_m"] - pos.y) < 0.5
    assert not summary["waypoints"][2]["reached"]  # the second waypoint (5, -3) never came
    lines = [ln for ln in err.splitlines() if ln.startswith("fly_mission:")]
    assert len(lines) == 1 and lines[0].startswith("fly_mission: failsafe ended the flight: Geofence"), err
    assert "flight ended by a failsafe" in out and "failsafe at t =" in out
