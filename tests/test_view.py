"""``mavquad view`` in a real browser: headless Debian Chromium driven by Playwright, against real vehicles.

The view is a ``mavquad view`` process listening on a free UDP port; the vehicles are ``mavquad sim``
processes sending to it (and to MAVSDK's port, where gcs_scripts/fly_mission.py flies the paper's
mission at 5x). The page is checked through what it drew: Plotly's traces in the 3-D scene and the
vehicle panels.
"""

from __future__ import annotations

import contextlib
import http.server
import itertools
import math
import os
import re
import shutil
import signal
import struct
import subprocess
import sys
import threading
import time
import zlib
from collections.abc import Iterator
from urllib.parse import urlsplit

import pytest

from mavquad.geo import GeoOrigin

from .harness import GCS, ROOT, free_udp_port, vehicle_process

pytestmark = pytest.mark.timeout(120)
CHROMIUM = shutil.which("chromium")
playwright_api = pytest.importorskip("playwright.sync_api")
needs_browser = pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed (.ci/run installs it)")
CHROMIUM_ARGS = ["--no-sandbox", "--no-first-run", "--disable-background-networking", "--disable-component-update",
                 "--disable-sync", "--disable-quic", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                 "--ignore-gpu-blocklist"]  # WebGL (Plotly's 3-D scene) on the CPU
README_SHOT = ROOT / "docs" / "img" / "view.png"


@contextlib.contextmanager
def view_process(*args: str) -> Iterator[tuple[subprocess.Popen[str], str]]:
    """``mavquad view ARGS``; yields (process, page URL) once it printed the URL."""
    proc = subprocess.Popen([sys.executable, "-m", "mavquad", "view", "--port", "0", *args], cwd=ROOT, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        match = re.search(r"open (http://\S+)", line)
        assert match, f"view did not start: {line}{proc.stdout.read() if proc.poll() is not None else ''}"
        threading.Thread(target=proc.stdout.read, daemon=True).start()
        yield proc, match.group(1)
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


@pytest.fixture(scope="module")
def browser() -> Iterator[object]:
    if CHROMIUM is None:
        pytest.skip("Debian's chromium is not installed")
    with playwright_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


def _page(browser: object, url: str) -> object:
    """The page at ``url``, once it drew a few frames; ``page.errors`` and ``page.requests`` (every URL asked for)."""
    page = browser.new_page(viewport={"width": 1400, "height": 860})  # type: ignore[attr-defined]
    errors: list[str] = []
    requests: list[str] = []
    page.on("pageerror", lambda e: errors.append(str(e)))
    page.on("request", lambda r: requests.append(r.url))
    page.errors, page.requests = errors, requests
    page.goto(url)
    page.wait_for_function("window.viewFrames > 3", timeout=15_000)
    return page


def _trace(page: object, name: str, plot: str = "scene") -> dict[str, list[float]] | None:
    """The x, y, z of the trace ``name`` as Plotly holds it (East, North, Up) in the 3-D scene or the ``plan``."""
    return page.evaluate(  # type: ignore[attr-defined, no-any-return]
        """([name, plot]) => { const t = (document.getElementById(plot).data || []).find(t => t.name === name);
                     return t ? {x: t.x, y: t.y, z: t.z, colour: t.marker && t.marker.color} : null; }""", [name, plot])


def _only_local(requests: list[str]) -> list[str]:
    """The requests that went anywhere but 127.0.0.1 (none, without --tiles)."""
    return [u for u in requests if urlsplit(u).hostname != "127.0.0.1" and not u.startswith(("data:", "blob:"))]


def _distance_to_path(p: tuple[float, float, float], path: list[tuple[float, float, float]]) -> float:
    """Shortest distance from ``p`` to the polyline ``path``."""
    best = math.inf
    for a, b in itertools.pairwise(path):
        ab = [b[i] - a[i] for i in range(3)]
        ap_ = [p[i] - a[i] for i in range(3)]
        den = sum(c * c for c in ab) or 1e-12
        s = max(0.0, min(1.0, sum(ab[i] * ap_[i] for i in range(3)) / den))
        best = min(best, math.dist(p, [a[i] + s * ab[i] for i in range(3)]))
    return best


@pytest.fixture(scope="module")
def mission_flight(browser: object, tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """The paper's mission flown at 5x by fly_mission.py while the page watches; what the page showed."""
    tmp = tmp_path_factory.mktemp("view")
    view_port, mavsdk_port = free_udp_port(), free_udp_port()
    with view_process("--mavlink", f"udpin:127.0.0.1:{view_port}") as (_, url), \
            vehicle_process("--out", f"127.0.0.1:{view_port}", "--tlog", str(tmp / "flight.tlog"),
                            "--log-dir", str(tmp / "logs"), gcs_port=mavsdk_port, speedup=5.0):
        page = _page(browser, url)
        page.wait_for_function("document.querySelector('.vehicle[data-sysid=\"1\"]') !== null", timeout=10_000)
        fly = subprocess.Popen([sys.executable, str(GCS / "fly_mission.py"), "--url", f"udpin://127.0.0.1:{mavsdk_port}",
                                "--quiet", "--timeout", "20"], cwd=ROOT, stdout=subprocess.PIPE,
                               stderr=subprocess.STDOUT, text=True)
        page.evaluate("""() => { window.samples = []; setInterval(() => {  // what the scene shows, 20 times a second
            const t = (document.getElementById('scene').data || []).find(t => t.name === 'vehicle 1');
            const card = document.querySelector('.vehicle[data-sysid="1"]');
            if (t) window.samples.push([t.x[0], t.y[0], t.z[0], card.dataset.mode, card.dataset.progress]);
        }, 50); }""")
        try:
            out = fly.communicate(timeout=90)[0]
        finally:
            if fly.poll() is None:
                fly.kill()
                fly.wait()
        page.wait_for_timeout(500)
        page.screenshot(path=str(tmp / "view.png"))
        rows = page.evaluate("window.samples")
        samples = [tuple(r[:3]) for r in rows]
        modes = {r[3] for r in rows}
        progress = {r[4] for r in rows}
        progress_seq = [r[4] for r in rows]
        mission = _trace(page, "mission 1")
        final_card = page.locator('.vehicle[data-sysid="1"]').inner_text()
        errors = list(page.errors)
        foreign = _only_local(page.requests)
        images = page.evaluate("(document.getElementById('plan').layout.images || []).length")
        page.close()
    if os.environ.get("MAVQUAD_UPDATE_SCREENSHOT"):  # refresh the README's picture on request only
        shutil.copyfile(tmp / "view.png", README_SHOT)
    return {"rc": fly.returncode, "out": out, "samples": samples, "modes": modes, "progress": progress,
            "progress_seq": progress_seq,
            "mission": mission, "card": final_card, "errors": errors, "shot": tmp / "view.png",
            "foreign": foreign, "tile_images": images,
            "tlog": tmp / "flight.tlog", "ulogs": sorted((tmp / "logs").rglob("*.ulg"))}


@needs_browser
def test_marker_moves_along_the_mission_path(mission_flight: dict[str, object]):
    f = mission_flight
    assert f["rc"] == 0, f["out"]
    assert not f["errors"], f["errors"]
    assert not f["foreign"] and f["tile_images"] == 0, f["foreign"]  # without --tiles nothing leaves the machine
    mission = f["mission"]
    assert mission is not None
    path = [(0.0, 0.0, 0.0)] + [(x, y, z) for x, y, z in zip(mission["x"], mission["y"], mission["z"], strict=True)
                                if x is not None]  # type: ignore[index]
    # the paper's waypoints (N, E, Up) = (1.5, 1.5, 1.5), (5, -3, 3), (0, 0, 0.5), drawn as (E, N, Up)
    for want in ((1.5, 1.5, 1.5), (-3.0, 5.0, 3.0), (0.0, 0.0, 0.5)):
        assert min(math.dist(want, p) for p in path) < 0.05, (want, path)
    samples = f["samples"]
    assert len(samples) > 20  # sampled at 20 Hz while the page redraws at 10: a flight of a few seconds at 5x
    airborne = [p for p in samples if p[2] > 0.3]  # type: ignore[index]
    assert max(p[1] for p in airborne) > 4.0 and min(p[0] for p in airborne) < -2.0  # it got out to (5, -3)
    off = max(_distance_to_path(p, path) for p in airborne)  # type: ignore[arg-type]
    assert off < 1.5, off


@needs_browser
def test_mission_items_mode_and_progress_show(mission_flight: dict[str, object]):
    f = mission_flight
    assert "MISSION" in f["modes"], f["modes"]
    # fly_mission.py's paper mission: takeoff, three waypoints, a speed change, land; reached one by one
    # (whether "0/6" is seen depends on how soon the view's download ends after the upload: not asserted)
    assert {"3/6", "6/6"} <= f["progress"], f["progress"]  # type: ignore[operator]
    done = [int(p.split("/")[0]) for p in f["progress_seq"] if p.endswith("/6")]  # type: ignore[union-attr]
    assert done == sorted(done), done
    assert "of 6, 6 reached" in f["card"]
    assert f["shot"].stat().st_size > 30_000  # type: ignore[union-attr]


@needs_browser
def test_replay_of_the_flight_plays_to_its_end(browser: object, mission_flight: dict[str, object]):
    with view_process("--replay", str(mission_flight["tlog"])) as (_, url):
        page = _page(browser, url)
        page.select_option("#speed", "50")
        page.wait_for_function("document.getElementById('replay').dataset.ended === '1'", timeout=40_000)
        marker = _trace(page, "vehicle 1")
        mission = _trace(page, "mission 1")
        clock = page.inner_text("#clock")
        page.locator("#slider").fill("5")  # seek back: the fleet is rebuilt from the start
        page.wait_for_function("window.viewState.status.position_s < 20", timeout=10_000)
        assert not page.errors, page.errors
        page.close()
    assert marker is not None and math.dist((marker["x"][0], marker["y"][0]), (0.0, 0.0)) < 0.5
    assert mission is not None and len([x for x in mission["x"] if x is not None]) >= 4
    assert "(end)" in clock


@needs_browser
def test_ulog_of_the_flight_replays(mission_flight: dict[str, object]):
    """The vehicle's own ULog (pyulog reads it) played to its end: the whole mission is in the trail."""
    from mavquad.view.replay import ReplaySource

    ulogs = mission_flight["ulogs"]
    assert len(ulogs) == 1, ulogs  # type: ignore[arg-type]
    src = ReplaySource(ulogs[0])  # type: ignore[index]
    src.control({"seek": src.duration_s})
    v = src.fleet.vehicles[1]
    assert src.status()["ended"] and v.trail.count > 50
    assert max(p[0] for p in v.trail) > 4.5 and min(p[1] for p in v.trail) < -2.5  # out to (5, -3)
    assert v.ned is not None and abs(v.ned[0]) < 0.5 and abs(v.ned[1]) < 0.5 and not v.armed


@needs_browser
def test_two_vehicles_two_colours_and_a_silent_one_is_lost_then_back(browser: object):
    view_port = free_udp_port()
    with view_process("--mavlink", f"udpin://0.0.0.0:{view_port}") as (_, url), \
            vehicle_process("--sysid", "1", gcs_port=view_port, speedup=2.0), \
            vehicle_process("--sysid", "2", gcs_port=view_port, speedup=2.0) as (second, _, _):
        page = _page(browser, url)
        page.wait_for_function("document.querySelectorAll('.vehicle').length === 2", timeout=10_000)
        colours = {page.locator(f'.vehicle[data-sysid="{i}"]').get_attribute("data-colour") for i in (1, 2)}
        markers = {str(_trace(page, f"vehicle {i}")["colour"]) for i in (1, 2)}  # type: ignore[index]
        assert len(colours) == 2 and len(markers) == 2, (colours, markers)
        os.kill(second.pid, signal.SIGSTOP)  # silent: no datagram at all
        try:
            page.wait_for_function("document.querySelector('.vehicle[data-sysid=\"2\"]').dataset.lost === '1'",
                                   timeout=10_000)
            assert page.locator('.vehicle[data-sysid="1"]').get_attribute("data-lost") == "0"
            assert "LOST" in page.locator('.vehicle[data-sysid="2"]').inner_text()
        finally:
            os.kill(second.pid, signal.SIGCONT)
        page.wait_for_function("document.querySelector('.vehicle[data-sysid=\"2\"]').dataset.lost === '0'",
                               timeout=10_000)
        assert not page.errors, page.errors
        page.close()


def _png(size: int = 256) -> bytes:
    """A plain grey PNG tile (what a tile server answers)."""
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    rows = b"".join(b"\x00" + b"\xc8" * size for _ in range(size))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", size, size, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(rows)) + chunk(b"IEND", b""))


@contextlib.contextmanager
def tile_server() -> Iterator[tuple[str, list[str]]]:
    """A tiny tile server on 127.0.0.1: yields (its {z}/{x}/{y} URL template, the paths asked for)."""
    asked: list[str] = []
    tile = _png()

    class Tiles(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            asked.append(self.path)
            self.send_response(200)
            self.send_header("Content-Type", "image/png")
            self.send_header("Content-Length", str(len(tile)))
            self.end_headers()
            self.wfile.write(tile)

        def log_message(self, *_args: object) -> None:
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Tiles)
    threading.Thread(target=srv.serve_forever, daemon=True).start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}/{{z}}/{{x}}/{{y}}.png", asked
    finally:
        srv.shutdown()
        srv.server_close()


HOME = GeoOrigin(47.397742, 8.545594, 488.0)  # mavquad sim's default home
FENCE_POLYGON_NE = [(-40.0, -30.0), (-40.0, 30.0), (40.0, 30.0), (40.0, -30.0)]  # inclusion, vertices (N, E) m
FENCE_CIRCLE = ((10.0, -12.0), 6.0)  # exclusion: centre (N, E) and radius (m)
RALLY_NEU = [(25.0, 10.0, 5.0), (-20.0, -15.0, 8.0)]  # rally points (N, E, Up above home)


def _mission_item(seq: int, n: float, e: float, command: int, p1: float = 0.0, up: float = 0.0) -> dict[str, object]:
    lat, lon = HOME.to_global(n, e)
    return {"seq": seq, "frame": 6, "command": command, "current": 0, "autocontinue": 0,  # GLOBAL_RELATIVE_ALT_INT
            "param1": p1, "param2": 0.0, "param3": 0.0, "param4": 0.0, "x": round(lat * 1e7), "y": round(lon * 1e7),
            "z": up}


def _upload(conn: object, items: list[dict[str, object]], mission_type: int, target: int = 1) -> int:
    """The mission protocol's upload of ``items`` to system ``target`` (pymavlink); its final MISSION_ACK type."""
    from .harness import wait_for

    conn.mav.mission_count_send(target, 1, len(items), mission_type)  # type: ignore[attr-defined]
    while True:
        msg = wait_for(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"],  # type: ignore[arg-type]
                       cond=lambda r: r.get_srcSystem() == target)
        if msg.get_type() == "MISSION_ACK":
            return int(msg.type)
        conn.mav.mission_item_int_send(target, 1, **{**items[msg.seq], "mission_type": mission_type})  # type: ignore[attr-defined]


FENCE_ITEMS = [*(_mission_item(i, n, e, 5001, 4) for i, (n, e) in enumerate(FENCE_POLYGON_NE)),  # POLYGON_VERTEX_INCL.
               _mission_item(4, *FENCE_CIRCLE[0], 5004, FENCE_CIRCLE[1])]  # NAV_FENCE_CIRCLE_EXCLUSION
RALLY_ITEMS = [_mission_item(i, n, e, 5100, up=up) for i, (n, e, up) in enumerate(RALLY_NEU)]  # NAV_RALLY_POINT


@pytest.fixture(scope="module")
def fenced_view(browser: object, tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    """A vehicle with a fence (an inclusion polygon, an exclusion circle) and two rally points uploaded over
    the mission protocol, watched by ``mavquad view --tiles`` pointed at a local tile server: what the page drew."""
    from .harness import connect, gcs

    tmp = tmp_path_factory.mktemp("fenced")
    view_port, gcs_port = free_udp_port(), free_udp_port()
    with tile_server() as (template, asked), \
            vehicle_process("--out", f"127.0.0.1:{view_port}", gcs_port=gcs_port, speedup=5.0):
        conn = gcs(gcs_port)
        try:
            connect(conn)
            acks = (_upload(conn, FENCE_ITEMS, 1), _upload(conn, RALLY_ITEMS, 2))  # MAV_MISSION_TYPE_FENCE, _RALLY
        finally:
            conn.close()
        with view_process("--mavlink", f"udpin:127.0.0.1:{view_port}", "--tiles", template) as (_, url):
            page = _page(browser, url)
            page.wait_for_function("""() => ['fence 1', 'fence-exclusion 1', 'rally 1'].every(
                n => (document.getElementById('plan').data || []).some(t => t.name === n))""", timeout=15_000)
            page.wait_for_function("(document.getElementById('plan').layout.images || []).length > 0", timeout=10_000)
            page.wait_for_timeout(500)  # the tiles load
            page.screenshot(path=str(tmp / "fence.png"))
            drawn = {f"{plot} {name}": _trace(page, name, plot) for name, plot in (
                ("fence 1", "plan"), ("fence-exclusion 1", "plan"), ("rally 1", "plan"), ("rally 1", "scene"))}
            images = page.evaluate("document.getElementById('plan').layout.images")
            requests, errors = list(page.requests), list(page.errors)
            page.close()
    return {"acks": acks, "drawn": drawn, "images": images, "requests": requests, "asked": list(asked),
            "template": template, "errors": errors}


def _ring(xs: list[float | None], ys: list[float | None]) -> list[list[tuple[float, float]]]:
    """A trace's null-separated closed lines as lists of (x, y)."""
    rings: list[list[tuple[float, float]]] = [[]]
    for x, y in zip(xs, ys, strict=True):
        if x is None or y is None:
            rings.append([])
        else:
            rings[-1].append((x, y))
    return [r for r in rings if r]


@needs_browser
def test_fence_and_rally_uploaded_to_the_vehicle_are_drawn(fenced_view: dict[str, object]):
    f = fenced_view
    assert f["acks"] == (0, 0) and not f["errors"], f  # both uploads MAV_MISSION_ACCEPTED
    drawn = f["drawn"]
    (polygon,) = _ring(drawn["plan fence 1"]["x"], drawn["plan fence 1"]["y"])  # type: ignore[index]
    want = [(e, n) for n, e in FENCE_POLYGON_NE]  # drawn as (East, North)
    assert len(polygon) == 5 and math.dist(polygon[0], polygon[-1]) < 1e-9  # closed
    for vertex, w in zip(polygon, want, strict=False):
        assert math.dist(vertex, w) < 0.05, (polygon, want)
    (circle,) = _ring(drawn["plan fence-exclusion 1"]["x"], drawn["plan fence-exclusion 1"]["y"])  # type: ignore[index]
    (cn, ce), radius = FENCE_CIRCLE
    assert len(circle) > 16 and all(abs(math.dist(p, (ce, cn)) - radius) < 0.05 for p in circle), circle
    rally = drawn["scene rally 1"]
    got = sorted(zip(rally["x"], rally["y"], rally["z"], strict=True))  # type: ignore[index]
    assert len(got) == 2
    for p, (n, e, up) in zip(got, sorted((e, n, up) for n, e, up in RALLY_NEU), strict=True):
        assert math.dist(p, (n, e, up)) < 0.05, (got, RALLY_NEU)
    plan = drawn["plan rally 1"]
    assert sorted(zip(plan["x"], plan["y"], strict=True)) == [p[:2] for p in got]  # type: ignore[index]


@needs_browser
def test_tiles_only_with_tiles_and_from_its_url(fenced_view: dict[str, object]):
    """With --tiles the page asks the tile server for the tiles around home and places them in metres;
    it asks nobody else (without --tiles: test_marker_moves_along_the_mission_path checks there are none)."""
    f = fenced_view
    template = str(f["template"])
    prefix = template.split("{z}")[0]
    asked = f["asked"]
    assert asked and all(re.fullmatch(r"/\d+/\d+/\d+\.png", a) for a in asked), asked  # type: ignore[union-attr]
    assert all(u.startswith(prefix) or urlsplit(u).port == urlsplit(f["requests"][0]).port  # type: ignore[index]
               for u in f["requests"]), f["requests"]  # the page's own server or the tile server, nothing else
    images = f["images"]
    z = int(images[0]["source"][len(prefix):].split("/")[0])  # type: ignore[index]
    n = 2 ** z
    x = int((HOME.lon_deg + 180) / 360 * n)
    lat = math.radians(HOME.lat_deg)
    y = int((1 - math.log(math.tan(lat) + 1 / math.cos(lat)) / math.pi) / 2 * n)
    home_tile = [i for i in images if i["source"] == f"{prefix}{z}/{x}/{y}.png"]  # type: ignore[union-attr]
    assert len(home_tile) == 1, (z, x, y, images)
    t = home_tile[0]
    assert t["x"] <= 0 <= t["x"] + t["sizex"] and t["y"] - t["sizey"] <= 0 <= t["y"], t  # home (0, 0) is on it
    assert f"/{z}/{x}/{y}.png" in asked  # type: ignore[operator]


@needs_browser
def test_sim_view_shows_the_simulation_itself(browser: object):
    """``mavquad sim --view``: the same page, fed by the simulation (rotor speeds and the model shown)."""
    from .harness import command, connect, gcs, wait_for

    gcs_port = free_udp_port()
    with vehicle_process("--view", gcs_port=gcs_port, speedup=5.0) as (proc, _, _):
        deadline = time.monotonic() + 10
        while time.monotonic() < deadline and not any("view on" in ln for ln in proc.output):  # type: ignore[attr-defined]
            time.sleep(0.05)
        url = re.search(r"view on (\S+)", "".join(proc.output)).group(1)  # type: ignore[attr-defined, union-attr]
        conn = gcs(gcs_port)
        try:
            connect(conn)
            assert _upload(conn, FENCE_ITEMS, 1) == 0 and _upload(conn, RALLY_ITEMS, 2) == 0  # fence, rally
            assert command(conn, 400, 1) == 0  # arm
            assert command(conn, 22, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == 0  # takeoff
            wait_for(conn, "LOCAL_POSITION_NED", 10, lambda m: m.z < -1.0)
        finally:
            conn.close()
        page = _page(browser, url)
        page.wait_for_function("window.viewState.vehicles.length === 1", timeout=10_000)
        snap = page.evaluate("window.viewState")
        card = page.locator('.vehicle[data-sysid="1"]').inner_text()
        assert not page.errors, page.errors
        page.close()
    v = snap["vehicles"][0]
    assert snap["status"]["source"] == "sim"
    assert v["armed"] and v["ned"][2] < -1.0 and v["extra"]["model"] == "full"
    assert all(abs(w) > 100 for w in v["extra"]["rotor_rad_s"])  # flying: every rotor spins (signed rad/s)
    assert 0 < min(v["rotors"]) <= max(v["rotors"]) <= 1
    assert "full model, rtb_quadrotor" in card and "rad/s" in card
    # the fence and rally points as the vehicle's mission server stores them, placed in the local frame
    assert [f["kind"] for f in v["fence"]] == ["polygon", "circle"], v["fence"]
    assert [c for p in v["fence"][0]["vertices"] for c in p[:2]] == pytest.approx(
        [c for p in FENCE_POLYGON_NE for c in p], abs=0.05)
    assert v["fence"][1]["radius_m"] == FENCE_CIRCLE[1] and not v["fence"][1]["inclusion"]
    assert [c for n, e, d in v["rally"] for c in (n, e, -d)] == pytest.approx(
        [c for p in RALLY_NEU for c in p], abs=0.05)


@pytest.mark.parametrize("args,message", [
    (["--mavlink", "bogus"], "bad MAVLink address 'bogus'"),
    (["--mavlink", "udpin:127.0.0.1:70000"], "port 1..65535"),
    (["--mavlink", "carrier-pigeon://x:1"], "unknown scheme"),
    (["--replay", str(ROOT / "README.md")], "not a MAVLink tlog or a ULog"),
    (["--replay", "/nonexistent/flight.tlog"], "cannot read"),
])
def test_bad_input_is_one_line_and_exit_2(args: list[str], message: str):
    r = subprocess.run([sys.executable, "-m", "mavquad", "view", *args], capture_output=True, text=True, timeout=30,
                       cwd=ROOT)
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mavquad view:") and message in lines[0], r.stderr
