"""``mavquad view``: the browser view of MAVLink vehicles (``--mavlink ADDR``) or of a log (``--replay FILE``).

Bad addresses, files, ports and tile URLs end with one line on stderr and exit code 2.
"""

from __future__ import annotations

import argparse
import asyncio
import signal
import sys
import webbrowser
from pathlib import Path

from mavquad.view.tiles import tile_template

__all__ = ["add_parser", "add_view_flags", "run_view", "start_view"]

DEFAULT_ADDRESS = "udpin:0.0.0.0:14550"


def _port(text: str) -> int:
    if not text.isdigit() or not 0 <= int(text) < 65536:
        raise argparse.ArgumentTypeError(f"port must be 0..65535, got {text!r}")
    return int(text)


def add_view_flags(p: argparse.ArgumentParser, prefix: str = "") -> None:
    """The web server's flags (``sim --view`` and ``demo --view`` take them as ``--view-port`` etc.)."""
    p.add_argument(f"--{prefix}bind", default="127.0.0.1", help="address the web page is served on (default 127.0.0.1)")
    p.add_argument(f"--{prefix}port", type=_port, default=0, help="web port (default: a free one, printed on start)")
    p.add_argument("--open", action="store_true", help="open the page in the default browser")
    p.add_argument(f"--{prefix}tiles", type=tile_template, metavar="URL", default=None,
                   help="an online map under the plan view, e.g. 'https://tile.openstreetmap.org/{z}/{x}/{y}.png' "
                        "(default: none; the page then fetches nothing from beyond this machine)")


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("view", help="watch MAVLink vehicles or a replayed log in the browser")
    src = p.add_mutually_exclusive_group()
    src.add_argument("--mavlink", metavar="ADDR", default=None,
                     help=f"listen here (pymavlink or MAVSDK style; default {DEFAULT_ADDRESS})")
    src.add_argument("--replay", type=Path, metavar="FILE", help="play a tlog or a ULog")
    add_view_flags(p)
    p.set_defaults(func=run_view)


def start_view(source: object, bind: str, port: int, open_browser: bool, who: str,
               tiles: str | None = None) -> object:
    """Start ``source`` and its web server on a thread; print the URL. Returns the server (``stop_thread``)."""
    from mavquad.view.web import ViewServer

    server = ViewServer(source, bind, port, tiles=tiles)  # type: ignore[arg-type]
    server.start_in_thread()
    source.start()  # type: ignore[attr-defined]
    print(f"{who}: view on {server.url}", flush=True)
    if open_browser:
        webbrowser.open(server.url)
    return server


def run_view(args: argparse.Namespace) -> int:
    from mavquad.view.address import AddressError, to_pymavlink
    from mavquad.view.replay import ReplayError, ReplaySource
    from mavquad.view.web import ViewServer

    try:
        if args.replay is not None:
            source: object = ReplaySource(args.replay)
            what = f"replay of {args.replay}"
        else:
            from mavquad.view.listener import MavlinkSource

            address = to_pymavlink(args.mavlink or DEFAULT_ADDRESS)
            source = MavlinkSource(address)
            what = f"MAVLink on {args.mavlink or DEFAULT_ADDRESS}"
    except (AddressError, ReplayError) as exc:
        print(f"mavquad view: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:
        print(f"mavquad view: cannot open {args.mavlink}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    server = ViewServer(source, args.bind, args.port, tiles=args.tiles)  # type: ignore[arg-type]

    async def main() -> None:
        stop = asyncio.Event()
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, stop.set)
        await server.start()
        try:
            source.start()  # type: ignore[attr-defined]
            print(f"mavquad view: {what}; open {server.url}", flush=True)
            if args.open:
                webbrowser.open(server.url)
            await stop.wait()
        finally:
            await server.cleanup()

    try:
        asyncio.run(main())
    except OSError as exc:
        print(f"mavquad view: cannot serve on {args.bind}:{args.port}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    finally:
        source.close()  # type: ignore[attr-defined]
    print("mavquad view: stopped", flush=True)
    return 0
