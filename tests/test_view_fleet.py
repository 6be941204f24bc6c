"""The view with fleets and with the estimator, in headless Chromium (see test_view.py for the set-up).

Every vehicle is drawn in one common frame, placed by its HOME_POSITION: ``mavquad view`` against
``mavquad sim --count 2`` (homes 3 m apart), and ``sim --view``'s source over an in-process fleet
(N VehicleServers on one FleetLoop, as ``mavquad sim --count N`` builds them). A vehicle flying on
its estimate (noisy sensors) is drawn with its true path and position beside it, the estimate's
error and the wind in its panel; with exact sensors there is no truth to draw.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import threading
from collections.abc import Iterator, Sequence

import pytest

from mavquad.autopilot.vehicle import Autopilot
from mavquad.clock import PacedClock
from mavquad.geo import GeoOrigin
from mavquad.mavlink.link import MavLink
from mavquad.mavlink.loop import FleetLoop
from mavquad.mavlink.server import VehicleServer
from mavquad.params import load_controller, load_vehicle
from mavquad.view.sim_feed import SimSource, attitude_error_deg
from mavquad.view.web import ViewServer

from . import test_view as tv
from .harness import command, fleet_process, free_udp_port, gcs, wait_for

pytestmark = pytest.mark.timeout(120)
browser = tv.browser  # the module's own headless Chromium (a fixture)
ARM, TAKEOFF = 400, 22  # MAV_CMD_COMPONENT_ARM_DISARM, MAV_CMD_NAV_TAKEOFF


def _autopilot(north_m: float = 0.0, east_m: float = 0.0, estimation: bool = False) -> Autopilot:
    """The toolbox quadrotor with its home ``north_m``, ``east_m`` from mavquad's default home."""
    home = GeoOrigin(*tv.HOME.to_global(north_m, east_m), tv.HOME.alt_m)
    controller = dataclasses.replace(load_controller("paper_pd"), rate_hz=250.0)
    return Autopilot(load_vehicle("rtb_quadrotor"), controller, "full", home, estimation=estimation)


@contextlib.contextmanager
def fleet_in_process(aps: Sequence[Autopilot], speedup: float) -> Iterator[tuple[list[VehicleServer], int]]:
    """``aps`` as one fleet (system ids 1..N) on a FleetLoop thread, all sending to one port; (servers, port)."""
    port = free_udp_port()
    clock = PacedClock(speedup)
    links = [MavLink(0, [("127.0.0.1", port)], sysid=1 + i) for i in range(len(aps))]
    servers = [VehicleServer(ap, link, clock) for ap, link in zip(aps, links, strict=True)]
    loop = FleetLoop(servers, clock)
    stop = threading.Event()
    thread = threading.Thread(target=loop.serve, args=(stop.is_set,), daemon=True)
    thread.start()
    try:
        yield servers, port
    finally:
        stop.set()
        thread.join(timeout=10)
        for link in links:
            link.close()
        assert not thread.is_alive(), "fleet thread did not stop"


@contextlib.contextmanager
def sim_view(servers: VehicleServer | list[VehicleServer], speedup: float) -> Iterator[str]:
    """What ``mavquad sim --view`` starts, over ``servers``: yields the page's URL."""
    source = SimSource([servers] if isinstance(servers, VehicleServer) else servers, speedup)
    web = ViewServer(source)
    web.start_in_thread()
    source.start()
    try:
        yield web.url
    finally:
        source.close()
        web.stop_thread()


def _take_off(conn: object, sysid: int) -> None:
    """Arm system ``sysid`` and take it off (MAV_CMD_NAV_TAKEOFF, its default height); back once above 1 m."""
    assert command(conn, ARM, 1, target=sysid) == 0  # type: ignore[arg-type]
    assert command(conn, TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan, target=sysid) == 0  # type: ignore[arg-type]
    wait_for(conn, "LOCAL_POSITION_NED", 15, lambda m: m.get_srcSystem() == sysid and m.z < -1.0)  # type: ignore[arg-type, attr-defined]


def _at(page: object, name: str, plot: str = "scene") -> tuple[float, ...]:
    """The first point (East, North[, Up]) of the trace ``name``."""
    t = tv._trace(page, name, plot)
    assert t is not None, name
    return (t["x"][0], t["y"][0]) if plot == "plan" else (t["x"][0], t["y"][0], t["z"][0])


def _names(page: object) -> set[str]:
    return set(page.evaluate("(document.getElementById('scene').data || []).map(t => t.name)"))  # type: ignore[attr-defined]


def test_attitude_error_is_the_rotation_angle_between_two_attitudes():
    assert attitude_error_deg((0.0, 0.0, 0.0), (0.0, 0.0, math.radians(10.0))) == pytest.approx(10.0)
    assert attitude_error_deg((0.0, 0.0, math.pi - 0.01), (0.0, 0.0, -math.pi + 0.01)) == pytest.approx(
        math.degrees(0.02))  # across the +-180 deg seam: 1.15 deg, not 358.9
    assert attitude_error_deg((0.1, -0.2, 0.3), (0.1, -0.2, 0.3)) == pytest.approx(0.0, abs=1e-5)


@tv.needs_browser
def test_a_sim_count_fleet_is_drawn_where_each_vehicle_is(browser: object):
    """``mavquad sim --count 2`` (homes on a 3 m grid) seen by ``mavquad view`` on its --gcs-out port: the second
    vehicle's home, marker and body are drawn 3 m east of the first's; its rally points (uploaded to it, in
    latitude/longitude) where they are on the ground, not shifted by its home."""
    view_port = free_udp_port()
    with fleet_process(2, "--gcs-out", f"127.0.0.1:{view_port}", speedup=2.0) as (_, _, base):
        conn = gcs(base + 1)  # vehicle 2's --out port
        try:
            wait_for(conn, "HEARTBEAT", 10, lambda m: m.get_srcSystem() == 2)
            assert tv._upload(conn, tv.RALLY_ITEMS, 2, target=2) == 0  # MAV_MISSION_TYPE_RALLY, accepted
        finally:
            conn.close()
        with tv.view_process("--mavlink", f"udpin:127.0.0.1:{view_port}") as (_, url):
            page = tv._page(browser, url)
            page.wait_for_function("""() => { const s = window.viewState;
                return s.vehicles.length === 2 && s.vehicles.every(v => v.home_geo) && s.vehicles[1].rally.length === 2
                    && (document.getElementById('scene').data || []).some(t => t.name === 'rally 2'); }""",
                                   timeout=15_000)
            page.wait_for_timeout(300)  # a redraw after the last snapshot checked
            snap = page.evaluate("window.viewState")
            drawn = {name: _at(page, name) for name in ("home 1", "home 2", "vehicle 1", "vehicle 2")}
            plan = {name: _at(page, name, "plan") for name in ("vehicle 1", "vehicle 2")}
            body = tv._trace(page, "body 2")
            rally = tv._trace(page, "rally 2")
            assert not page.errors, page.errors
            page.close()
    assert snap["reference"] == 1
    one, two = snap["vehicles"]
    assert one["origin_ned"] == [0, 0, 0] and two["origin_ned"] == pytest.approx([0.0, 3.0, 0.0], abs=0.02)
    assert two["ned"] == pytest.approx([0.0, 0.0, 0.0], abs=0.02)  # in its own frame it stands at its home ...
    for a, b in (("home 1", "home 2"), ("vehicle 1", "vehicle 2")):  # ... drawn 3 m east of vehicle 1 (E, N, Up)
        assert [q - p for p, q in zip(drawn[a], drawn[b], strict=True)] == pytest.approx([3.0, 0.0, 0.0], abs=0.02)
    assert [q - p for p, q in zip(plan["vehicle 1"], plan["vehicle 2"], strict=True)] == pytest.approx([3.0, 0.0],
                                                                                                        abs=0.02)
    assert body is not None
    xs = [x for x in body["x"] if x is not None]
    assert 2.5 < min(xs) < max(xs) < 3.6  # the body around its marker, not around vehicle 1's
    got = sorted(zip(rally["x"], rally["y"], rally["z"], strict=True))  # type: ignore[index]
    want = sorted((e, n, up) for n, e, up in tv.RALLY_NEU)  # relative to the default home = vehicle 1's
    assert [c for p in got for c in p] == pytest.approx([c for p in want for c in p], abs=0.05), got


@tv.needs_browser
def test_sim_view_of_a_fleet_draws_every_vehicle_by_its_home(browser: object):
    """SimSource over three servers of one FleetLoop (homes at N, E = (0, 0), (0, 3), (3, 0)): three panels in
    three colours, each vehicle where its home is; the one that took off is up there; exact sensors: no truth."""
    homes = [(0.0, 0.0), (0.0, 3.0), (3.0, 0.0)]
    with fleet_in_process([_autopilot(n, e) for n, e in homes], speedup=5.0) as (servers, port), \
            sim_view(servers, 5.0) as url:
        conn = gcs(port)
        try:
            wait_for(conn, "HEARTBEAT", 10, lambda m: m.get_srcSystem() == 2)
            _take_off(conn, 2)
        finally:
            conn.close()
        page = tv._page(browser, url)
        page.wait_for_function("document.querySelectorAll('.vehicle').length === 3", timeout=10_000)
        page.wait_for_function("window.viewState.vehicles.every(v => v.home_geo)", timeout=10_000)
        page.wait_for_timeout(300)
        snap = page.evaluate("window.viewState")
        drawn = {i: _at(page, f"vehicle {i}") for i in (1, 2, 3)}
        homes_drawn = {i: _at(page, f"home {i}") for i in (1, 2, 3)}
        colours = {page.locator(f'.vehicle[data-sysid="{i}"]').get_attribute("data-colour") for i in (1, 2, 3)}
        markers = {str(tv._trace(page, f"vehicle {i}")["colour"]) for i in (1, 2, 3)}  # type: ignore[index]
        cards = [page.locator(f'.vehicle[data-sysid="{i}"]').inner_text() for i in (1, 2, 3)]
        names = _names(page)
        assert not page.errors, page.errors
        page.close()
    assert snap["status"]["source"] == "sim" and [v["sysid"] for v in snap["vehicles"]] == [1, 2, 3]
    assert len(colours) == 3 and len(markers) == 3, (colours, markers)
    for i, (n, e) in enumerate(homes, start=1):
        assert homes_drawn[i] == pytest.approx((e, n, 0.0), abs=0.02), (i, homes_drawn)
        assert drawn[i][:2] == pytest.approx((e, n), abs=0.3), (i, drawn)  # standing or hovering over its home
    assert drawn[2][2] > 1.0 and drawn[1][2] < 0.1 and drawn[3][2] < 0.1  # only vehicle 2 took off
    assert all(v["truth"] is None and v["extra"]["sim"] for v in snap["vehicles"])  # exact sensors: nothing more
    assert not {n for n in names if n.startswith("truth")}, names
    assert all("full model, rtb_quadrotor" in c and "estimate" not in c and "wind" not in c for c in cards), cards


@tv.needs_browser
def test_truth_is_drawn_beside_the_estimate_with_its_error_and_the_wind(browser: object):
    """A vehicle on noisy sensors and its estimator (``Autopilot(estimation=True)``) in 3 m/s of wind from the
    east: the page draws its true path and position in grey beside the estimated ones and names the estimate's
    error and the wind in its panel."""
    ap = _autopilot(estimation=True)
    ap.set_param("SIM_WIND_SPD", 3.0)
    ap.set_param("SIM_WIND_DIR", 90.0)
    with fleet_in_process([ap], speedup=5.0) as (servers, port), sim_view(servers[0], 5.0) as url:
        conn = gcs(port)
        try:
            wait_for(conn, "HEARTBEAT", 10)
            _take_off(conn, 1)
        finally:
            conn.close()
        page = tv._page(browser, url)
        page.wait_for_function("""() => { const v = window.viewState.vehicles[0];
            return v && v.truth && v.truth.trail_count > 5
                && (document.getElementById('scene').data || []).some(t => t.name === 'truth-vehicle 1'); }""",
                               timeout=15_000)
        page.wait_for_timeout(300)
        snap = page.evaluate("window.viewState")
        truth_trail = tv._trace(page, "truth 1")
        marker, true_marker = _at(page, "vehicle 1"), _at(page, "truth-vehicle 1")
        plan_truth = tv._trace(page, "truth-vehicle 1", "plan")
        card = page.locator('.vehicle[data-sysid="1"]').inner_text()
        assert not page.errors, page.errors
        page.close()
    v = snap["vehicles"][0]
    t = v["truth"]
    assert 0.0 < t["pos_err_m"] < 2.0 and 0.0 <= t["att_err_deg"] < 10.0, t  # noisy: off, but not far off
    assert math.dist(t["ned"], v["ned"]) == pytest.approx(t["pos_err_m"], abs=0.05)  # one sample: the two states
    assert t["ned"][2] < -1.0  # it is truly up there
    assert truth_trail is not None and len(truth_trail["x"]) > 5 and plan_truth is not None
    assert math.dist(marker, true_marker) < 2.0 and marker != true_marker  # drawn beside each other
    assert true_marker == pytest.approx((t["ned"][1], t["ned"][0], -t["ned"][2]), abs=0.3)
    assert v["extra"]["wind_m_s"] == pytest.approx([0.0, -3.0, 0.0], abs=0.01)  # from the east: blowing west
    assert "off by" in card and "(grey: truth)" in card, card
    assert "3.0 m/s from 90°" in card, card
