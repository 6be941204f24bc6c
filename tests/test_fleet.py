"""Many vehicles in one process on one clock (``mavquad sim --count N``, ``autopilot.fleet``, ``mavlink.loop``).

The batch is checked against single vehicles bit for bit; the fleet in lockstep with pymavlink
(distinct ids and homes, a command moves only its vehicle); ``mavquad sim --count`` against real
MAVSDK with ten vehicles; collisions; and the flags that cannot work.
"""

from __future__ import annotations

import asyncio
import dataclasses
import math
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

from mavquad.autopilot.fleet import Fleet
from mavquad.autopilot.vehicle import Autopilot
from mavquad.clock import LockstepClock
from mavquad.geo import GeoOrigin
from mavquad.mavlink.link import MavLink
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.loop import FleetLoop
from mavquad.mavlink.server import VehicleServer
from mavquad.params import load_controller, load_vehicle
from tests.harness import ROOT, command, fleet_process, free_udp_port, gcs, wait_for
from tests.mavsdk_client import until

HOME = GeoOrigin(47.397742, 8.545594, 488.0)


def _autopilot(home: GeoOrigin = HOME, model: str = "full") -> Autopilot:
    controller = dataclasses.replace(load_controller("paper_pd"), rate_hz=250.0)
    return Autopilot(load_vehicle("rtb_quadrotor"), controller, model, home)


def _script(ap: Autopilot, k: int) -> None:
    """Vehicle k's flight: take off to a k-dependent height, then fly a k-dependent goto."""
    ap.arm()
    assert ap.takeoff(3.0 + k).ok


def test_a_fleet_steps_each_vehicle_exactly_as_alone():
    """Scalar = batched: three vehicles (both models) in one Fleet end bit for bit where each ends alone."""
    models = ("full", "simple", "full")
    alone = [_autopilot(model=mo) for mo in models]
    together = [_autopilot(model=mo) for mo in models]
    fleet = Fleet(together)
    for k, (a, b) in enumerate(zip(alone, together, strict=True)):
        _script(a, k)
        _script(b, k)
    for step in range(1200):
        if step == 600:
            for k, (a, b) in enumerate(zip(alone, together, strict=True)):
                assert a.goto(5.0 * k, -3.0, -4.0, math.radians(30 * k)).ok
                assert b.goto(5.0 * k, -3.0, -4.0, math.radians(30 * k)).ok
        for a in alone:
            a.tick()
        fleet.tick()
    for a, b in zip(alone, together, strict=True):
        assert np.array_equal(a.x, b.x)
        assert np.array_equal(a.flight.w, b.flight.w)
        assert a.t_s == b.t_s and a.mode is b.mode
    assert [round(-ap.x[2], 1) for ap in together] == [4.0, 4.0, 4.0]  # all flew: the gotos' altitude
    assert {round(ap.x[0]) for ap in together} == {0, 5, 10}


class _FleetGcs:
    """A pymavlink station on one port that sees every vehicle of an in-process lockstep fleet."""

    def __init__(self, n: int) -> None:
        self.port = free_udp_port()
        self.clock = LockstepClock()
        homes = [GeoOrigin(*HOME.to_global(0.0, 3.0 * i), HOME.alt_m) for i in range(n)]
        self.aps = [_autopilot(h) for h in homes]
        self.links = [MavLink(0, [("127.0.0.1", self.port)], sysid=1 + i) for i in range(n)]
        self.servers = [VehicleServer(ap, link, self.clock) for ap, link in zip(self.aps, self.links, strict=True)]
        self.loop = FleetLoop(self.servers, self.clock, Fleet(self.aps, [(0.0, 3.0 * i, 0.0) for i in range(n)]))
        self.conn = gcs(self.port)
        self.latest: dict[tuple[int, str], object] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self.loop.serve, args=(self._stop.is_set,), daemon=True)

    def __enter__(self) -> _FleetGcs:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=10)
        for link in self.links:
            link.close()
        self.conn.close()

    def advance(self, seconds: float) -> None:
        """Let simulated time run ``seconds`` and wait until the fleet got there, reading what arrives."""
        target = self.loop.fleet.t_s + seconds
        self.clock.advance(seconds)
        end = time.monotonic() + 30
        while self.loop.fleet.t_s + 0.5 * self.loop.fleet.tick_s < target and time.monotonic() < end:
            self.drain(0.01)
        self.drain(0.05)

    def drain(self, wait_s: float) -> None:
        end = time.monotonic() + wait_s
        while True:
            msg = self.conn.recv_match(blocking=True, timeout=max(0.001, end - time.monotonic()))
            if msg is None:
                return
            self.latest[(msg.get_srcSystem(), msg.get_type())] = msg

    def to(self, sysid: int, cmd: int, *params: float) -> int:
        return command(self.conn, cmd, *params, target=sysid)


def test_five_vehicles_in_lockstep_have_their_own_ids_homes_and_commands():
    with _FleetGcs(5) as g:
        g.advance(2.0)
        ids = sorted({sid for sid, kind in g.latest if kind == "HEARTBEAT"})
        assert ids == [1, 2, 3, 4, 5]
        homes = [g.latest[(i, "HOME_POSITION")] for i in ids]
        east = [HOME.to_local(h.latitude * 1e-7, h.longitude * 1e-7)[1] for h in homes]  # type: ignore[attr-defined]
        assert east == pytest.approx([0.0, 3.0, 6.0, 9.0, 12.0], abs=0.02)
        # arm and take off vehicle 3 only: it climbs, the others stay on the ground, disarmed
        assert g.to(3, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
        assert g.to(3, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == m.MAV_RESULT_ACCEPTED
        g.advance(8.0)
        alt = {i: -g.latest[(i, "LOCAL_POSITION_NED")].z for i in ids}  # type: ignore[attr-defined]
        assert alt[3] == pytest.approx(g.aps[2].values["MIS_TAKEOFF_ALT"], abs=0.2)
        assert all(abs(alt[i]) < 0.01 for i in ids if i != 3)
        armed = {i: bool(g.latest[(i, "HEARTBEAT")].base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)  # type: ignore[attr-defined]
                 for i in ids}
        assert armed == {1: False, 2: False, 3: True, 4: False, 5: False}
        # each vehicle answers its own parameter requests with its own id
        g.conn.mav.param_request_read_send(5, 1, b"MPC_XY_CRUISE", -1)
        value = wait_for(g.conn, "PARAM_VALUE", 3, lambda p: p.get_srcSystem() == 5)
        assert value.param_id == "MPC_XY_CRUISE"  # type: ignore[attr-defined]
        # one clock: every vehicle's simulated time is the same
        assert len({ap.t_s for ap in g.aps}) == 1


def test_collision_ends_both_flights_as_a_crash():
    """Two vehicles 0.3 m apart (their spheres overlap) with collisions on: the one that lifts off hits the other."""
    aps = [_autopilot(GeoOrigin(*HOME.to_global(0.0, 0.3 * i), HOME.alt_m)) for i in range(2)]
    fleet = Fleet(aps, [(0.0, 0.0, 0.0), (0.0, 0.3, 0.0)], collide=True)
    aps[0].arm()
    assert aps[0].takeoff(3.0).ok
    for _ in range(250):
        fleet.tick()
    assert [ap.crashed is not None and ap.crashed.value for ap in aps] == ["crash: collision with another vehicle"] * 2
    assert fleet.collisions and fleet.collisions[0][:2] == (0, 1)
    texts = [t for _, t in aps[1].events]
    assert any("collision with vehicle 1" in t for t in texts), texts
    # without --collide the same flight is fine
    apart = [_autopilot() for _ in range(2)]
    quiet = Fleet(apart, [(0.0, 0.0, 0.0), (0.0, 0.3, 0.0)])
    apart[0].arm()
    apart[0].takeoff(3.0)
    for _ in range(250):
        quiet.tick()
    assert all(ap.crashed is None for ap in apart) and not quiet.collisions


def test_mavsdk_sees_ten_vehicles_healthy_with_their_own_homes():
    with fleet_process(10, speedup=2.0) as (proc, ports, base):
        assert len(ports) == 10 and len(set(ports)) == 10

        async def body() -> None:
            cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
            async with Mavsdk(cfg) as mavsdk:
                for i in range(10):
                    await mavsdk.add_any_connection(f"udpin://127.0.0.1:{base + i}")
                end = time.monotonic() + 20
                while await mavsdk.system_count() < 10 and time.monotonic() < end:
                    await asyncio.sleep(0.1)
                systems = await mavsdk.get_systems()
                ids = [await s.get_system_id() for s in systems]
                assert sorted(ids) == list(range(1, 11))
                homes = {}
                for sid, s in zip(ids, systems, strict=True):
                    tel = TelemetryAsync(s)
                    assert await until(tel.subscribe_health_all_ok(), bool, 15)
                    home = await until(tel.subscribe_home(), lambda h: h.latitude_deg != 0, 10)
                    homes[sid] = HOME.to_local(home.latitude_deg, home.longitude_deg)
                # the default grid: 4 columns (ceil(sqrt(10))) 3 m apart, rows northwards
                for sid, (north, east) in homes.items():
                    i = sid - 1
                    assert (north, east) == pytest.approx((3.0 * (i // 4), 3.0 * (i % 4)), abs=0.05)

        asyncio.run(asyncio.wait_for(body(), 60))
        assert proc.poll() is None


@pytest.mark.parametrize(("flags", "said"), [
    (["--count", "0"], "count must be 1..254"),
    (["--count", "300"], "count must be 1..254"),
    (["--count", "5", "--port", "65533"], "runs past port 65535"),
    (["--count", "3", "--out", "127.0.0.1:65534"], "runs past port 65535"),
    (["--count", "10", "--sysid", "250"], "runs past system id 254"),
    (["--count", "3", "--homes", "HOMES"], "has 2 homes for --count 3"),
    (["--count", "2", "--homes", "MISSING"], "cannot read --homes"),
])
def test_bad_fleet_flags_say_why_in_one_line(tmp_path, flags, said):
    homes = tmp_path / "homes.txt"
    homes.write_text("47.3977,8.5456,488\n# a comment\n47.3978,8.5456,488\n")
    flags = [str(homes) if f == "HOMES" else str(tmp_path / "nope.txt") if f == "MISSING" else f for f in flags]
    proc = subprocess.run([sys.executable, "-m", "mavquad", "sim", "--no-log", "--duration", "1", *flags],
                          capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert said in lines[-1] and "Traceback" not in proc.stderr
