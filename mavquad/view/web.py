"""The view's web server (aiohttp): the page, its assets and a WebSocket of snapshots at ``RATE_HZ``.

Every asset comes from the installed package (the page from ``mavquad/view/static``, Plotly's
JavaScript from the ``plotly`` package), so the page works with no internet connection and fetches
nothing else: its Content-Security-Policy allows no other origin, except the tile server of
``--tiles`` (``/config.json`` tells the page). A client's messages (JSON objects) go to the
source's ``control`` (play, pause, speed, seek for a replay).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import threading
from importlib import resources
from pathlib import Path
from typing import Protocol

from aiohttp import WSMsgType, web

from mavquad.view.fleet import Fleet
from mavquad.view.tiles import csp

__all__ = ["RATE_HZ", "Source", "ViewServer", "plotly_js"]

RATE_HZ = 20.0
BIG_FLEET, BIG_FLEET_RATE_HZ = 10, 10.0  # more vehicles than this: frames at the page's redraw rate only
STATIC = Path(__file__).resolve().parent / "static"


class Source(Protocol):
    """Where the fleet comes from: a live link, a log, or the simulation."""

    kind: str
    lock: threading.Lock

    fleet: Fleet

    def now(self) -> float: ...
    def status(self) -> dict[str, object]: ...
    def control(self, cmd: dict[str, object]) -> None: ...
    def start(self) -> None: ...
    def close(self) -> None: ...


def plotly_js() -> Path:
    """plotly.min.js as the plotly package ships it."""
    return Path(str(resources.files("plotly") / "package_data" / "plotly.min.js"))


class ViewServer:
    """Serves one source on ``bind:port`` (port 0: a free one; ``port`` holds the real one once started)."""

    def __init__(self, source: Source, bind: str = "127.0.0.1", port: int = 0, rate_hz: float = RATE_HZ,
                 tiles: str | None = None) -> None:
        self.source, self.bind, self.port, self.tiles = source, bind, port, tiles
        self.period_s = 1.0 / rate_hz
        self.frames_sent = 0
        self._runner: web.AppRunner | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._thread: threading.Thread | None = None
        self._stopped: asyncio.Event | None = None

    @property
    def url(self) -> str:
        return f"http://{self.bind}:{self.port}/"

    def _app(self) -> web.Application:
        app = web.Application()
        app.router.add_get("/", self._index)
        app.router.add_get("/plotly.min.js", self._plotly)
        app.router.add_get("/config.json", self._config)
        app.router.add_get("/ws", self._ws)
        app.router.add_get("/favicon.ico", self._no_icon)
        app.router.add_static("/static/", STATIC)
        return app

    async def _index(self, _request: web.Request) -> web.FileResponse:
        return web.FileResponse(STATIC / "index.html", headers={"Content-Security-Policy": csp(self.tiles)})

    async def _config(self, _request: web.Request) -> web.Response:
        return web.json_response({"tiles": self.tiles})

    async def _no_icon(self, _request: web.Request) -> web.Response:
        return web.Response(status=204)

    async def _plotly(self, _request: web.Request) -> web.FileResponse:
        return web.FileResponse(plotly_js(), headers={"Cache-Control": "max-age=86400"})

    async def _ws(self, request: web.Request) -> web.WebSocketResponse:
        ws = web.WebSocketResponse(heartbeat=10.0)
        await ws.prepare(request)
        sender = asyncio.create_task(self._push(ws))
        try:
            async for msg in ws:
                if msg.type != WSMsgType.TEXT:
                    continue
                with contextlib.suppress(ValueError):
                    cmd = json.loads(msg.data)
                    if isinstance(cmd, dict):
                        self.source.control(cmd)
        finally:
            sender.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await sender
        return ws

    def frame(self, sent: dict[tuple[int, str], int], epoch: list[int]) -> str:
        """One snapshot as JSON text; ``sent`` and ``epoch`` are the client's (trail points it has)."""
        src = self.source
        with src.lock:
            if src.fleet.epoch != epoch[0]:
                sent.clear()
                epoch[0] = src.fleet.epoch
            snap = src.fleet.snapshot(src.now(), sent)
            snap["status"] = src.status()
        return json.dumps(snap, separators=(",", ":"), allow_nan=False)

    async def _push(self, ws: web.WebSocketResponse) -> None:
        sent: dict[tuple[int, str], int] = {}
        epoch = [-1]
        loop = asyncio.get_running_loop()
        while not ws.closed:
            t = loop.time()
            await ws.send_str(self.frame(sent, epoch))
            self.frames_sent += 1
            period = self.period_s
            if len(self.source.fleet.vehicles) > BIG_FLEET:  # the page draws 10 a second: send no more
                period = max(period, 1.0 / BIG_FLEET_RATE_HZ)
            await asyncio.sleep(max(0.0, period - (loop.time() - t)))

    # ------------------------------------------------------------------ running
    async def start(self) -> None:
        """Bind and serve (on the running event loop); OSError if the address cannot be used."""
        self._runner = web.AppRunner(self._app(), access_log=None, handle_signals=False)
        await self._runner.setup()
        site = web.TCPSite(self._runner, self.bind, self.port)
        await site.start()
        self.port = int(self._runner.addresses[0][1])

    async def cleanup(self) -> None:
        if self._runner is not None:
            await self._runner.cleanup()

    def start_in_thread(self) -> None:
        """Run on a thread of its own (``sim --view``); returns once the port is bound. OSError if it cannot bind."""
        ready = threading.Event()
        errors: list[BaseException] = []

        def run() -> None:
            loop = asyncio.new_event_loop()
            self._loop = loop
            self._stopped = asyncio.Event()
            try:
                loop.run_until_complete(self.start())
            except BaseException as exc:  # reported to the caller below
                errors.append(exc)
                ready.set()
                return
            ready.set()
            loop.run_until_complete(self._stopped.wait())
            loop.run_until_complete(self.cleanup())
            loop.close()

        self._thread = threading.Thread(target=run, name="mavquad-view-web", daemon=True)
        self._thread.start()
        ready.wait(10)
        if errors:
            raise errors[0]

    def stop_thread(self) -> None:
        if self._loop is not None and self._stopped is not None and self._thread is not None:
            self._loop.call_soon_threadsafe(self._stopped.set)
            self._thread.join(timeout=5)
