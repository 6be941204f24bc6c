"""``mavquad sim``: start one simulated vehicle on UDP (the composition root of the vehicle)."""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import math
import signal
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

from mavquad.autopilot.tunables import TunableError
from mavquad.autopilot.vehicle import Autopilot
from mavquad.clock import PacedClock
from mavquad.geo import GeoOrigin
from mavquad.params import ParamsError, load_controller, load_vehicle
from mavquad.view import cli as view_cli

__all__ = ["add_parser", "run_vehicle"]

DEFAULT_OUTS = ("127.0.0.1:14540", "127.0.0.1:14550")


def _address(text: str) -> tuple[str, int]:
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise argparse.ArgumentTypeError(f"expected HOST:PORT, got {text!r}")
    return host, int(port)


def _home(text: str) -> GeoOrigin:
    try:
        lat, lon, alt = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LAT,LON,ALT, got {text!r}") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise argparse.ArgumentTypeError(f"home out of range: {text!r}")
    return GeoOrigin(lat, lon, alt)


def _positive(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not v > 0:
        raise argparse.ArgumentTypeError(f"must be positive, got {text!r}")
    return v


def _sysid(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 254 or int(text) == 245:
        raise argparse.ArgumentTypeError(f"sysid must be 1..254 and not 245 (MAVSDK's own), got {text!r}")
    return int(text)


def _port(text: str) -> int:
    if not text.isdigit() or not 0 <= int(text) < 65536:
        raise argparse.ArgumentTypeError(f"port must be 0..65535, got {text!r}")
    return int(text)


def _log_dir(args: argparse.Namespace) -> Path | None:
    """The flight-log folder: ``--log-dir`` (created if missing, and proven writable), a new temp folder, or None."""
    if args.no_log:
        return None
    if args.log_dir is None:
        return Path(tempfile.mkdtemp(prefix="mavquad-log-"))
    path: Path = args.log_dir
    path.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryFile(dir=path):  # permissions, read-only file systems, a file in the way
        pass
    return path


def _start_view(server: object, args: argparse.Namespace) -> Callable[[], None]:
    """The browser view fed by this process's simulation (a thread of its own); returns its stop."""
    from mavquad.view.sim_feed import SimSource

    source = SimSource(server, args.speedup)  # type: ignore[arg-type]
    web = view_cli.start_view(source, args.view_bind, args.view_port, args.open, "mavquad sim")

    def stop() -> None:
        source.close()
        web.stop_thread()  # type: ignore[attr-defined]
    return stop


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("sim", help="run a simulated MAVLink 2 quadrotor on UDP")
    p.add_argument("--model", choices=("simple", "full"), default="full", help="Model 1 (simple) or Model 2 (full)")
    p.add_argument("--params", default="rtb_quadrotor", help="vehicle file or name in params/vehicles")
    p.add_argument("--controller", default="paper_pd", help="controller file or name in params/controllers")
    p.add_argument("--controller-rate", type=_positive, default=250.0, metavar="HZ",
                   help="controller sample rate (default 250 Hz; physics runs at --physics-rate)")
    p.add_argument("--physics-rate", type=_positive, default=1000.0, metavar="HZ", help="RK4 rate (default 1000)")
    p.add_argument("--out", type=_address, action="append", metavar="HOST:PORT",
                   help=f"send to this address (repeatable; default {' and '.join(DEFAULT_OUTS)})")
    p.add_argument("--port", type=_port, default=14580, help="local UDP port (default 14580; 0 = any free)")
    p.add_argument("--bind", default="127.0.0.1", help="local address to bind (default 127.0.0.1)")
    p.add_argument("--sysid", type=_sysid, default=1, help="MAVLink system id (default 1)")
    p.add_argument("--home", type=_home, default=GeoOrigin(47.397742, 8.545594, 488.0), metavar="LAT,LON,ALT",
                   help="home position (default PX4 SITL's 47.397742,8.545594,488)")
    p.add_argument("--speedup", type=_positive, default=1.0, help="simulated time per wall time (default 1)")
    p.add_argument("--tlog", type=Path, help="record every MAVLink message in and out (tlog format)")
    p.add_argument("--signing-key", type=Path, metavar="FILE",
                   help="MAVLink 2 signing: the 32-byte secret as 64 hex characters (docs/signing.md)")
    p.add_argument("--param-file", type=Path, help="tunable parameters to load at start (NAME VALUE lines)")
    p.add_argument("--save-params", type=Path, help="file that PREFLIGHT_STORAGE and exit write the parameters to")
    p.add_argument("--duration", type=_positive, help="stop after this many simulated seconds")
    p.add_argument("--verbose", action="store_true", help="log STATUSTEXT and errors to stderr")
    logs = p.add_mutually_exclusive_group()
    logs.add_argument("--log-dir", type=Path, metavar="DIR",
                      help="flight logs (ULog, one per flight) go here (default: a new mavquad-log-* temp folder)")
    logs.add_argument("--no-log", action="store_true", help="write no flight logs")
    p.add_argument("--view", action="store_true", help="serve the browser view of this vehicle (docs/view.md)")
    view_cli.add_view_flags(p, prefix="view-")
    p.set_defaults(func=run_vehicle)


def run_vehicle(args: argparse.Namespace) -> int:
    from mavquad.mavlink.link import MavLink
    from mavquad.mavlink.server import VehicleServer
    from mavquad.mavlink.signing import SigningKeyError, load_key
    from mavquad.param_file import read_param_file, write_param_file

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="mavquad: %(message)s")
    vehicle = load_vehicle(args.params)
    controller = dataclasses.replace(load_controller(args.controller), rate_hz=args.controller_rate)
    ap = Autopilot(vehicle, controller, args.model, args.home, dt_s=1.0 / args.physics_rate)
    if args.param_file is not None:
        for name, value in read_param_file(args.param_file).items():
            try:
                ap.set_param(name, value)
            except TunableError as exc:
                raise ParamsError(f"{args.param_file}: {exc}") from None
    try:
        key = load_key(args.signing_key) if args.signing_key is not None else None
    except SigningKeyError as exc:
        print(f"mavquad sim: {exc}", file=sys.stderr)
        return 2
    try:
        log_dir = _log_dir(args)
    except OSError as exc:
        print(f"mavquad sim: cannot write flight logs to {args.log_dir}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    outs = args.out or [_address(a) for a in DEFAULT_OUTS]
    try:
        link = MavLink(args.port, outs, sysid=args.sysid, bind_host=args.bind, tlog=args.tlog, signing_key=key)
    except OSError as exc:
        print(f"mavquad sim: cannot use UDP {args.bind}:{args.port}: {exc.strerror}", file=sys.stderr)
        return 2
    server = VehicleServer(ap, link, PacedClock(args.speedup), save_params_to=args.save_params, log_dir=log_dir)
    stop = {"now": False}

    def _stop(_signum: int, _frame: object) -> None:
        stop["now"] = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    print(f"mavquad sim: sysid {args.sysid}, {args.model} model, {vehicle.name}, speedup {args.speedup:g}; "
          f"udp {args.bind}:{link.port} -> {', '.join(f'{h}:{p}' for h, p in outs)}; "
          f"logs {log_dir if log_dir is not None else 'off'}", flush=True)
    try:
        view = _start_view(server, args) if args.view else None
    except OSError as exc:
        print(f"mavquad sim: cannot serve the view on {args.view_bind}:{args.view_port}: {exc.strerror or exc}",
              file=sys.stderr)
        link.close()
        return 2
    try:
        server.serve(lambda: stop["now"], args.duration or math.inf)
    finally:
        if view is not None:
            view()
        if args.save_params is not None:
            write_param_file(args.save_params, ap.values)
        link.close()
        if args.log_dir is None and log_dir is not None:  # a default temp folder that got no flight: no litter
            with contextlib.suppress(OSError):
                log_dir.rmdir()
    stats = ", ".join(f"{k} {v}" for k, v in sorted(link.stats.items()))
    print(f"mavquad sim: stopped at t = {ap.t_s:.1f} s ({stats})", flush=True)
    return 0
