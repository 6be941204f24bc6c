"""The ground-station scripts as real subprocesses against a real vehicle process, and their files."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import pytest

from .harness import GCS, ROOT, free_udp_port, vehicle_process

pytestmark = pytest.mark.timeout(180)
sys.path.insert(0, str(GCS))
import mission_files as mf  # noqa: E402

HOME = mf.Home(47.397742, 8.545594, 488.0)


def _script(name: str, *args: str, timeout: float = 150) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(GCS / name), *args], capture_output=True, text=True,
                          timeout=timeout, cwd=ROOT)


def test_fly_mission_flies_the_paper_mission_to_the_end(tmp_path: Path):
    with vehicle_process(speedup=10) as (vehicle, _, port):
        r = _script("fly_mission.py", "--url", f"udpin://127.0.0.1:{port}", "--log", str(tmp_path / "log.csv"),
                    "--summary", str(tmp_path / "s.json"), "--save-mission", str(tmp_path / "m.plan"),
                    "--rate", "50", "--quiet")
        assert r.returncode == 0, r.stderr[-2000:]
        assert vehicle.poll() is None  # the vehicle is still running
    summary = json.loads((tmp_path / "s.json").read_text())
    assert len(summary["waypoints"]) == 5
    for w in summary["waypoints"]:
        assert w["reached"] and w["closest_m"] <= w["radius_m"], w
    assert summary["final_heading_deg"] == pytest.approx(90.0, abs=5.0)
    assert "landed and disarmed" in r.stdout
    rows = list(csv.DictReader((tmp_path / "log.csv").open()))
    assert len(rows) > 20 and rows[-1]["armed"] == "0" and rows[-1]["landed_state"] == "ON_GROUND"
    plot = _script("plot_flight.py", str(tmp_path / "log.csv"), "--mission", str(tmp_path / "m.plan"),
                   "--out", str(tmp_path / "f"))
    assert plot.returncode == 0, plot.stderr
    assert (tmp_path / "f_3d.png").stat().st_size > 10_000 and (tmp_path / "f_states.png").stat().st_size > 10_000


def test_mavquad_demo_is_the_readme_main_job(tmp_path: Path):
    r = subprocess.run([sys.executable, "-m", "mavquad", "demo", "--out", str(tmp_path), "--speedup", "10",
                        "--quiet"], capture_output=True, text=True, timeout=150, cwd=ROOT)
    assert r.returncode == 0, r.stdout[-2000:] + r.stderr[-2000:]
    assert "5/5 waypoints reached" in r.stdout
    for name in ("telemetry.csv", "flight_3d.png", "flight_states.png", "mission.plan", "flight.tlog"):
        assert (tmp_path / name).stat().st_size > 0


def test_no_vehicle_fails_fast_with_one_line(tmp_path: Path):
    t0 = time.monotonic()
    r = _script("fly_mission.py", "--url", f"udpin://127.0.0.1:{free_udp_port()}", "--timeout", "2", "--quiet")
    assert r.returncode == 1 and time.monotonic() - t0 < 20
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("fly_mission:")]
    assert lines == [f"fly_mission: no vehicle on udpin://127.0.0.1:{r.args[3].rsplit(':', 1)[1]} within 2 s"]


def test_rejected_upload_fails_and_leaves_vehicle_safe(tmp_path: Path):
    plan = tmp_path / "bad.plan"
    items = mf.paper_mission(HOME)
    items[2] = mf.Item(183, mf.FRAME_MISSION, (1, 1500, 0, 0))  # DO_SET_SERVO: the vehicle does not do it
    mf.write_mission(plan, HOME, items)
    with vehicle_process(speedup=10) as (_, _, port):
        r = _script("fly_mission.py", "--url", f"udpin://127.0.0.1:{port}", "--mission", str(plan), "--quiet")
    assert r.returncode == 1
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("fly_mission:")]
    assert len(line) == 1 and "mission upload rejected" in line[0] and "vehicle: on the ground, disarmed" in line[0]


def test_plan_and_wpl_round_trip(tmp_path: Path):
    items = mf.paper_mission(HOME)
    mf.write_mission(tmp_path / "a.plan", HOME, items)
    assert mf.main(["convert", str(tmp_path / "a.plan"), str(tmp_path / "b.waypoints")]) == 0
    assert (tmp_path / "b.waypoints").read_text().startswith("QGC WPL 110")
    assert mf.main(["convert", str(tmp_path / "b.waypoints"), str(tmp_path / "c.plan")]) == 0
    home, back = mf.read_mission(tmp_path / "c.plan")
    assert home == HOME and len(back) == len(items)
    for a, b in zip(items, back, strict=True):
        assert (a.command, a.frame, a.autocontinue) == (b.command, b.frame, b.autocontinue)
        for u, v in zip((*a.params, a.lat_deg, a.lon_deg, a.alt_m), (*b.params, b.lat_deg, b.lon_deg, b.alt_m),
                        strict=True):
            assert (math.isnan(u) and math.isnan(v)) or u == pytest.approx(v, abs=1e-8)


def test_paper_mission_geometry_around_home():
    items = mf.paper_mission(HOME)
    wps = [it for it in items if it.command == mf.NAV_WAYPOINT]
    local = [(*mf.global_to_local(HOME, it.lat_deg, it.lon_deg), it.alt_m, it.params[3]) for it in wps]
    expected = [(1.5, 1.5, 1.5, 0.0), (5.0, -3.0, 3.0, 45.0), (0.0, 0.0, 0.5, 90.0)]
    for got, want in zip(local, expected, strict=True):
        assert got == pytest.approx(want, abs=1e-6)
    assert items[-1].command == mf.NAV_LAND and items[0].command == mf.NAV_TAKEOFF


@pytest.mark.parametrize("content,where", [
    ("{not json", "bad.plan:1: not valid JSON"),
    ('{"fileType": "Plan"}', "missing key 'mission'"),
    ('{"fileType": "Plan", "mission": {"plannedHomePosition": [1, 2, 3], "items": [{"type": "ComplexItem"}]}}',
     "mission.items[0].type: only SimpleItem"),
    ('{"fileType": "Plan", "mission": {"plannedHomePosition": [1, 2, 3], "items": [{"type": "SimpleItem", '
     '"command": 16, "frame": 3, "params": [0, 0, 0]}]}}', "mission.items[0].params: expected 7 numbers"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.3\t8.5\t488\t1\n1\t0\t3\t16\t0\t0\t0\tx\t47.3\t8.5\t2\t1\n",
     "bad.plan:3: a field is not a number"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\n", "bad.plan:2: expected 12 fields"),
    ("hello", "bad.plan:1: neither"),
])
def test_bad_mission_files_get_one_line_naming_line_or_key(tmp_path: Path, content: str, where: str):
    bad = tmp_path / "bad.plan"
    bad.write_text(content)
    r = _script("fly_mission.py", "--mission", str(bad), "--url", "udpin://127.0.0.1:1", timeout=30)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and where in lines[0], r.stderr


def test_log_telemetry_alone_writes_rows_as_they_come(tmp_path: Path):
    out = tmp_path / "t.csv"
    with vehicle_process(speedup=5) as (_, _, port):
        r = _script("log_telemetry.py", "--url", f"udpin://127.0.0.1:{port}", "--out", str(out), "--rate", "20",
                    "--duration", "1.5", timeout=60)
    assert r.returncode == 0, r.stderr
    rows = list(csv.DictReader(out.open()))
    assert 15 <= len(rows) <= 40
    last = rows[-1]
    assert float(last["lat_deg"]) == pytest.approx(47.397742, abs=1e-5) and last["flight_mode"] == "HOLD"
    assert float(last["t_vehicle_s"]) > float(rows[0]["t_vehicle_s"])


def test_link_lost_mid_flight_is_one_line_and_nonzero(tmp_path: Path):
    with vehicle_process(speedup=1) as (vehicle, _, port):
        fly = subprocess.Popen([sys.executable, str(GCS / "fly_mission.py"), "--url", f"udpin://127.0.0.1:{port}",
                                "--quiet"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT)
        assert fly.stdout is not None
        line = fly.stdout.readline()  # "mission: 6 items uploaded and verified ..."
        assert line.startswith("mission: 6 items uploaded and verified"), line
        time.sleep(1.0)
        vehicle.kill()  # the vehicle vanishes mid-flight
        vehicle.wait()
        _, err = fly.communicate(timeout=30)
    assert fly.returncode == 1
    lines = [ln for ln in err.splitlines() if ln.startswith("fly_mission:")]
    assert len(lines) == 1 and "link to the vehicle lost" in lines[0], err


def test_fly_mission_flies_the_shipped_wpl_file(tmp_path: Path):
    """The MAVProxy/QGC text format: item 0 is home and is not uploaded; the 6 items fly."""
    with vehicle_process(speedup=10) as (_, _, port):
        r = _script("fly_mission.py", "--url", f"udpin://127.0.0.1:{port}", "--mission",
                    str(ROOT / "params" / "missions" / "paper.waypoints"), "--summary", str(tmp_path / "s.json"),
                    "--quiet")
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.startswith("mission: 6 items uploaded and verified")
    assert all(w["reached"] for w in json.loads((tmp_path / "s.json").read_text())["waypoints"])


def test_stall_is_detected_on_the_vehicle_clock(tmp_path: Path):
    """An hour-long NAV_LOITER_TIME makes no progress: detected after 5 s of vehicle time (at 20x,
    a quarter of a wall second), then the script lands the vehicle."""
    home = mf.Home(47.397742, 8.545594, 488.0)
    lat, lon = mf.local_to_global(home, 3.0, 0.0)
    items = [mf.Item(mf.NAV_TAKEOFF, params=(math.nan, 0, 0, math.nan), lat_deg=home.lat_deg,
                     lon_deg=home.lon_deg, alt_m=2.0),
             mf.Item(19, params=(3600.0, 0.0, 0.0, math.nan), lat_deg=lat, lon_deg=lon, alt_m=2.0)]
    plan = tmp_path / "loiter.plan"
    mf.write_mission(plan, home, items)
    with vehicle_process(speedup=20) as (_, _, port):
        r = _script("fly_mission.py", "--url", f"udpin://127.0.0.1:{port}", "--mission", str(plan),
                    "--stall-timeout", "5", "--quiet", timeout=60)
    assert r.returncode == 1
    line = [ln for ln in r.stderr.splitlines() if ln.startswith("fly_mission:")]
    assert len(line) == 1 and "progress stalled at item 1" in line[0] and "commanded LAND" in line[0], r.stderr
