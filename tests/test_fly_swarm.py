"""fly_swarm.py as a real subprocess against a real swarm of vehicles (PX4's multi-vehicle SITL ports)."""

from __future__ import annotations

import contextlib
import csv
import json
import math
import socket
import struct
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil

from .harness import GCS, ROOT, free_udp_port, wait_for

pytestmark = pytest.mark.timeout(120)
sys.path.insert(0, str(GCS))
import fly_swarm as fs  # noqa: E402
import mission_files as mf  # noqa: E402

HOME = mf.Home(47.397742, 8.545594, 488.0)
SPACING_M = 3.0  # mavquad sim --spacing default
ROTOR_SPAN_M = 2 * (0.315 + 0.165)  # rtb_quadrotor: tip to tip, 2 (arm length + rotor radius)


@dataclass
class Swarm:
    procs: list[subprocess.Popen[str]]
    out_base: int  # vehicle i sends to out_base + i (and to gcs_port when given)
    port_base: int  # vehicle i listens on port_base + i


def _free_run(n: int, avoid: range = range(0)) -> int:
    """A port p with p .. p + n - 1 all free on 127.0.0.1 (checked by binding them all)."""
    for _ in range(50):
        base = free_udp_port()
        if base + n > 65536 or set(range(base, base + n)) & set(avoid):
            continue
        with contextlib.ExitStack() as stack:
            try:
                for p in range(base, base + n):
                    stack.enter_context(socket.socket(socket.AF_INET, socket.SOCK_DGRAM)).bind(("127.0.0.1", p))
            except OSError:
                continue
        return base
    raise AssertionError(f"no {n} consecutive free UDP ports")


@contextlib.contextmanager
def swarm(n: int, tmp: Path, speedup: float = 10.0, gcs_port: int | None = None) -> Iterator[Swarm]:
    """The swarm: one ``mavquad sim --count n``: vehicle i has sysid 1 + i, listens on port_base + i, sends to
    out_base + i (and to ``gcs_port``); its home on the default 3 m grid.

    COM_DL_LOSS_T 60: MAVSDK's heartbeat comes once a wall second, 10 s apart on the vehicle's clock at
    10x, exactly the default data-link timeout, so the vehicle would warn "Data link lost" now and then."""
    out = _free_run(n)
    port = _free_run(n, avoid=range(out, out + n))
    params = tmp / "swarm.params"
    params.write_text("COM_DL_LOSS_T 60\n")
    cmd = [sys.executable, "-m", "mavquad", "sim", "--no-log", "--speedup", str(speedup), "--param-file", str(params),
           "--count", str(n), "--out", f"127.0.0.1:{out}", "--port", str(port),
           "--gcs-out", f"127.0.0.1:{gcs_port}" if gcs_port else "none"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=ROOT)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()  # the start line
        assert line.startswith("mavquad sim:"), line + (proc.stdout.read() if proc.poll() is not None else "")
        threading.Thread(target=proc.stdout.read, daemon=True).start()  # never a full pipe
        yield Swarm([proc], out, port)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _fly(*args: str, timeout: float = 100) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(GCS / "fly_swarm.py"), "--bind", "127.0.0.1", *args],
                          capture_output=True, text=True, timeout=timeout, cwd=ROOT)


def _set_param(port: int, sysid: int, name: str, value: float, is_int: bool = False) -> None:
    """PARAM_SET with pymavlink to the vehicle on ``port``; its PARAM_VALUE echo proves it took it."""
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=250, source_component=190,
                                      dialect="common")
    try:
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if is_int else value
        ptype = mavutil.mavlink.MAV_PARAM_TYPE_INT32 if is_int else mavutil.mavlink.MAV_PARAM_TYPE_REAL32
        for _ in range(5):  # the vehicle may still be starting: UDP, so ask again
            conn.mav.param_set_send(sysid, 1, name.encode(), wire, ptype)
            with contextlib.suppress(AssertionError):
                echo = wait_for(conn, "PARAM_VALUE", 2, lambda m: m.param_id == name)
                assert echo.param_value == pytest.approx(wire)  # type: ignore[attr-defined]
                return
        raise AssertionError(f"{name} not set on port {port}")
    finally:
        conn.close()


def _positions(path: Path) -> tuple[np.ndarray, np.ndarray, int]:
    """A swarm CSV: wall times t_s, positions (north, east, up) around HOME in metres, its sysid."""
    rows = [r for r in csv.DictReader(path.open()) if r["north_m"] not in ("", "nan")]
    home = mf.Home(float(rows[0]["home_lat_deg"]), float(rows[0]["home_lon_deg"]), float(rows[0]["home_alt_m"]))
    n0, e0 = mf.global_to_local(HOME, home.lat_deg, home.lon_deg)
    t = np.array([float(r["t_s"]) for r in rows])
    p = np.array([(n0 + float(r["north_m"]), e0 + float(r["east_m"]), home.alt_m - HOME.alt_m - float(r["down_m"]))
                  for r in rows])
    sysids = {r["sysid"] for r in rows}
    assert len(sysids) == 1
    return t, p, int(sysids.pop())


@pytest.mark.slow
def test_five_vehicles_fly_the_paper_mission_to_landing(tmp_path: Path):
    logs, summary_file = tmp_path / "logs", tmp_path / "swarm.json"
    with swarm(5, tmp_path) as s:
        r = _fly("--count", "5", "--base-port", str(s.out_base), "--log-dir", str(logs), "--summary",
                 str(summary_file), "--rate", "50")
        assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
        assert all(p.poll() is None for p in s.procs)  # every vehicle still running
    assert "swarm: 5/5 vehicles completed" in r.stdout
    assert not [ln for ln in r.stderr.splitlines() if ln.startswith("fly_swarm:")]
    summary = json.loads(summary_file.read_text())
    vehicles = summary["vehicles"]
    assert summary["count"] == 5 and summary["completed"] == 5
    assert sorted(v["sysid"] for v in vehicles) == [1, 2, 3, 4, 5]
    for v in vehicles:
        assert v["completed"] and v["landed"] and v["failure"] is None and v["failsafes"] == [], v
        assert v["waypoints_reached"] == v["waypoints_total"] == 5
        assert all(w["reached"] and w["closest_m"] <= w["radius_m"] for w in v["waypoints"]), v
        assert v["flight_time_s"] > 5
    homes = [mf.global_to_local(HOME, *v["home"][:2]) for v in vehicles]  # as the vehicles reported them
    assert min(math.dist(a, b) for i, a in enumerate(homes) for b in homes[i + 1:]) >= SPACING_M - 0.1

    assert sorted(p.name for p in logs.iterdir()) == [f"sysid_{i}.csv" for i in range(1, 6)]
    tracks = {}
    for v, (hn, he) in zip(vehicles, homes, strict=True):
        t, pos, sysid = _positions(logs / f"sysid_{v['sysid']}.csv")
        assert sysid == v["sysid"] and len(t) > 30
        assert pos[:, 2].max() > 2.5  # it flew up to the via point's 3 m
        # the final waypoint is the landing point, this vehicle's own home: the log ends there, on the ground
        assert math.dist(pos[-1, :2], (hn, he)) < 0.5 and abs(pos[-1, 2]) < 0.2
        tracks[sysid] = (t, pos)
    # no two vehicles within a rotor span of each other at any moment (t_s is one clock for all the logs)
    for a in tracks:
        for b in tracks:
            if a < b:
                (ta, pa), (tb, pb) = tracks[a], tracks[b]
                t = ta[(ta >= tb[0]) & (ta <= tb[-1])]
                other = np.column_stack([np.interp(t, tb, pb[:, k]) for k in range(3)])
                mine = np.column_stack([np.interp(t, ta, pa[:, k]) for k in range(3)])
                assert np.linalg.norm(mine - other, axis=1).min() > ROTOR_SPAN_M, (a, b)

    plot = subprocess.run([sys.executable, str(GCS / "plot_flight.py"), str(logs), "--out", str(tmp_path / "sw")],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert plot.returncode == 0, plot.stderr
    assert (tmp_path / "sw_3d.png").stat().st_size > 20_000 and (tmp_path / "sw_top.png").stat().st_size > 20_000


def test_a_failsafe_ends_one_vehicles_mission_the_others_fly_on(tmp_path: Path):
    """Vehicle sysid 2 gets a 50 mAh pack and COM_LOW_BAT_ACT = 2 (Land) beforehand: its critical-battery
    failsafe takes it out of its mission mid-flight. One line says so, it is landed, the others complete.
    All three are on one port (``--connect``), told apart by system id."""
    gcs_port = free_udp_port()
    summary_file = tmp_path / "swarm.json"
    with swarm(3, tmp_path, gcs_port=gcs_port) as s:
        _set_param(s.port_base + 1, 2, "BAT1_CAPACITY", 50.0)
        _set_param(s.port_base + 1, 2, "COM_LOW_BAT_ACT", 2, is_int=True)
        r = _fly("--count", "3", "--connect", f"udpin://127.0.0.1:{gcs_port}", "--summary", str(summary_file),
                 "--quiet")
    assert r.returncode == 1, r.stdout[-3000:] + r.stderr[-3000:]
    lines = [ln for ln in r.stderr.splitlines() if ln.startswith("fly_swarm:")]
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("fly_swarm: sysid 2: mission ended by a failsafe") and "battery" in lines[0]
    assert "(vehicle: commanded LAND)" in lines[0]
    by_id = {v["sysid"]: v for v in json.loads(summary_file.read_text())["vehicles"]}
    assert sorted(by_id) == [1, 2, 3]
    failed = by_id[2]
    assert not failed["completed"] and failed["landed"] and "failsafe" in failed["failure"]
    assert any("battery" in f["text"].lower() for f in failed["failsafes"])
    assert failed["waypoints_reached"] < failed["waypoints_total"]
    for sysid in (1, 3):
        assert by_id[sysid]["completed"] and by_id[sysid]["landed"], by_id[sysid]
        assert by_id[sysid]["waypoints_reached"] == 5
    assert "swarm: 2/3 vehicles completed" in r.stdout


def test_a_formation_moves_each_vehicles_mission_by_its_line(tmp_path: Path):
    """--formation: vehicle i flies the mission around the first vehicle's home moved by line i's offset;
    its progress targets are in its own local frame (around its own home)."""
    f = tmp_path / "formation.txt"
    f.write_text("# north,east,up\n0,0,0\n\n2,-4,1.5  # the second\n")
    offsets = fs.read_formation(f, 2)
    assert offsets == [(0.0, 0.0, 0.0), (2.0, -4.0, 1.5)]
    home1 = mf.Home(*mf.local_to_global(HOME, 0.0, SPACING_M), HOME.alt_m)
    vehicles = [fs.Vehicle(0, "a", home=HOME), fs.Vehicle(1, "b", home=home1)]
    fs.plan(vehicles, None, offsets)
    base = mf.paper_mission(HOME)
    for v, (north, east, up) in zip(vehicles, offsets, strict=True):
        for a, b in zip(base, v.items, strict=True):
            assert (a.command, a.frame) == (b.command, b.frame)
            if a.frame == mf.FRAME_MISSION:
                assert b == a
                continue
            moved = np.subtract(mf.global_to_local(HOME, b.lat_deg, b.lon_deg),
                                mf.global_to_local(HOME, a.lat_deg, a.lon_deg))
            assert moved == pytest.approx((north, east), abs=1e-4)  # tangent planes 5 m apart: ~1 um
            assert b.alt_m == pytest.approx(a.alt_m + (0.0 if a.command == mf.NAV_LAND else up))
    start = next(t for t in vehicles[1].targets if t.seq == 2)  # the paper's start (1.5, 1.5, 1.5), moved
    assert start.ned == pytest.approx((1.5 + 2.0, 1.5 - 4.0 - SPACING_M, -3.0), abs=1e-4)


@pytest.mark.parametrize("args,says", [
    (["--count", "0"], "--count: must be 1..254"),
    (["--count", "255"], "--count: must be 1..254"),
    (["--count", "3", "--base-port", "65534"], "runs past port 65535"),
    (["--count", "2", "--base-port", "14540", "--connect", "udpin://127.0.0.1:14550"], "not allowed with"),
    (["--count", "2", "--rate", "nan"], "--rate: must be a positive number"),
    (["--count", "3", "--formation", "{formation}"], "2 offsets for 3 vehicles"),
    (["--count", "2", "--formation", "{bad_formation}"], ":2: expected NORTH,EAST,UP"),
    (["--count", "2", "--mission", "{missing}"], "cannot read"),
])
def test_bad_flags_are_one_line_and_exit_2(tmp_path: Path, args: list[str], says: str):
    (tmp_path / "f.txt").write_text("# north,east,up\n0,0,0\n\n0,3,0.5\n")
    (tmp_path / "bad.txt").write_text("0,0,0\n0,3\n")
    files = {"formation": tmp_path / "f.txt", "bad_formation": tmp_path / "bad.txt", "missing": tmp_path / "no.plan"}
    r = _fly(*(a.format(**files) for a in args), timeout=30)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("fly_swarm: ") and says in lines[0], r.stderr
