"""``mavquad sim``: start one simulated vehicle, or ``--count N`` in one process, on UDP (the composition root).

Vehicle i (0-based) of a fleet follows PX4's multi-vehicle SITL: system id ``--sysid`` + i, local
port ``--port`` + i, sending to every ``--out`` HOST:PORT + i and to every ``--gcs-out`` unshifted;
its home is ``--home`` shifted on a grid of ``--spacing`` m (or line i of ``--homes``). docs/fleet.md.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import logging
import math
import signal
import sys
import tempfile
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from mavquad.autopilot.tunables import TunableError
from mavquad.autopilot.vehicle import Autopilot
from mavquad.clock import PacedClock
from mavquad.geo import GeoOrigin
from mavquad.params import ParamsError, load_controller, load_vehicle
from mavquad.view import cli as view_cli

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["add_parser", "run_vehicle", "seed_arg", "wind_arg"]

DEFAULT_OUT = "127.0.0.1:14540"  # vehicle i sends to port + i (PX4's API/offboard port of instance i)
DEFAULT_GCS_OUT = "127.0.0.1:14550"  # every vehicle, unshifted: one ground station sees all by system id
MAX_COUNT = 254  # MAVLink system ids 1..254; 255 stays for ground stations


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


def _count(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= MAX_COUNT:
        raise argparse.ArgumentTypeError(f"count must be 1..{MAX_COUNT}, got {text!r}")
    return int(text)


def wind_arg(text: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected SPEED,FROM_DEG[,TURB], got {text!r}") from None
    if len(values) not in (2, 3):
        raise argparse.ArgumentTypeError(f"expected SPEED,FROM_DEG[,TURB], got {text!r}")
    return values


def seed_arg(text: str) -> int:
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"seed must be a non-negative integer, got {text!r}")
    return int(text)


def _gcs_out(text: str) -> tuple[str, int] | None:
    return None if text == "none" else _address(text)


class FleetError(ValueError):
    """A fleet's flags do not fit together (ports past 65535, too few homes): one line, exit 2."""


def _fleet_plan(args: argparse.Namespace) -> tuple[list[GeoOrigin], list[tuple[float, float, float]]]:
    """Each vehicle's home and its offset (m, NED) from vehicle 0's home; raises FleetError."""
    n = args.count
    if args.sysid + n - 1 > MAX_COUNT:
        raise FleetError(f"--sysid {args.sysid} with --count {n} runs past system id {MAX_COUNT}")
    if args.port != 0 and args.port + n - 1 > 65535:
        raise FleetError(f"--port {args.port} with --count {n} runs past port 65535")
    for host, port in args.out or []:
        if port + n - 1 > 65535:
            raise FleetError(f"--out {host}:{port} with --count {n} runs past port 65535")
    if args.homes is not None:
        homes = _read_homes(args.homes, n)
        h0 = homes[0]
        offsets = [(*h0.to_local(h.lat_deg, h.lon_deg), h0.alt_m - h.alt_m) for h in homes]
        return homes, offsets
    cols = math.ceil(math.sqrt(n))
    offsets = [((i // cols) * args.spacing, (i % cols) * args.spacing, 0.0) for i in range(n)]
    return [_shifted(args.home, dn, de) for dn, de, _ in offsets], offsets


def _shifted(home: GeoOrigin, north_m: float, east_m: float) -> GeoOrigin:
    lat, lon = home.to_global(north_m, east_m)
    return GeoOrigin(lat, lon, home.alt_m)


def _read_homes(path: Path, n: int) -> list[GeoOrigin]:
    try:
        lines = [ln.strip() for ln in path.read_text().splitlines()]
    except (OSError, UnicodeDecodeError) as exc:
        raise FleetError(f"cannot read --homes {path}: {getattr(exc, 'strerror', None) or exc}") from None
    lines = [ln for ln in lines if ln and not ln.startswith("#")]
    if len(lines) < n:
        raise FleetError(f"--homes {path} has {len(lines)} homes for --count {n}")
    homes = []
    for k, line in enumerate(lines[:n], 1):
        try:
            homes.append(_home(line))
        except argparse.ArgumentTypeError as exc:
            raise FleetError(f"--homes {path}: home {k}: {exc}") from None
    return homes


def _indexed(path: Path | None, i: int, n: int) -> Path | None:
    """``path`` for vehicle ``i``: unchanged for one vehicle, ``<stem>-<i><suffix>`` in a fleet."""
    return path if path is None or n == 1 else path.with_name(f"{path.stem}-{i}{path.suffix}")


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


def _start_view(servers: Sequence[VehicleServer], args: argparse.Namespace) -> Callable[[], None]:
    """The browser view fed by this process's simulation (a thread of its own); returns its stop."""
    from mavquad.view.sim_feed import SimSource

    source = SimSource(servers, args.speedup)
    web = view_cli.start_view(source, args.view_bind, args.view_port, args.open, "mavquad sim", tiles=args.view_tiles)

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
    p.add_argument("--count", type=_count, default=1, metavar="N",
                   help="N vehicles in this process, on one clock (default 1; docs/fleet.md)")
    p.add_argument("--out", type=_address, action="append", metavar="HOST:PORT",
                   help=f"vehicle i sends to HOST:PORT+i (repeatable; default {DEFAULT_OUT}, and --gcs-out)")
    p.add_argument("--gcs-out", type=_gcs_out, action="append", metavar="HOST:PORT",
                   help=f"every vehicle also sends here, unshifted (repeatable; 'none': off; default {DEFAULT_GCS_OUT} "
                        "unless --out is given)")
    p.add_argument("--port", type=_port, default=14580, help="local UDP port of vehicle 0, i at +i (default 14580; "
                                                             "0 = any free)")
    p.add_argument("--bind", default="127.0.0.1", help="local address to bind (default 127.0.0.1)")
    p.add_argument("--sysid", type=_sysid, default=1, help="MAVLink system id (default 1)")
    p.add_argument("--home", type=_home, default=GeoOrigin(47.397742, 8.545594, 488.0), metavar="LAT,LON,ALT",
                   help="home position (default PX4 SITL's 47.397742,8.545594,488)")
    p.add_argument("--spacing", type=_positive, default=3.0, metavar="M",
                   help="a fleet's homes: a square grid this many metres apart, rows north (default 3)")
    p.add_argument("--homes", type=Path, metavar="FILE", help="a fleet's homes: one LAT,LON,ALT line per vehicle")
    p.add_argument("--collide", action="store_true",
                   help="vehicles that touch (a sphere of the rotor span each) crash (default off)")
    p.add_argument("--wind", type=wind_arg, metavar="SPEED,FROM_DEG[,TURB]",
                   help="steady wind (m/s, the direction it comes from) and Dryden turbulence (m/s at 20 ft): "
                        "SIM_WIND_SPD, SIM_WIND_DIR, SIM_WIND_TURB (docs/realism.md)")
    p.add_argument("--noise", choices=("on", "off"), default="off",
                   help="on: seeded noisy sensors and the estimator the autopilot flies on (docs/realism.md); "
                        "off: exact sensors, the truth (default)")
    p.add_argument("--seed", type=seed_arg, default=0,
                   help="random seed of the wind and the sensors (vehicle i: seed + i; default 0)")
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


def _bases(args: argparse.Namespace) -> tuple[list[tuple[str, int]], list[tuple[str, int]]]:
    """The --out addresses (shifted per vehicle) and the --gcs-out ones (shared); --out alone means only those."""
    gcs = args.gcs_out if args.gcs_out is not None else ([] if args.out else [_address(DEFAULT_GCS_OUT)])
    return args.out or [_address(DEFAULT_OUT)], [a for a in gcs if a is not None]


def _outs(args: argparse.Namespace, i: int) -> list[tuple[str, int]]:
    """Vehicle ``i``'s destinations: every --out shifted by i, then every --gcs-out as it is."""
    shifted, shared = _bases(args)
    return [(h, p + i) for h, p in shifted] + shared


def _autopilot(args: argparse.Namespace, home: GeoOrigin, i: int) -> Autopilot:
    from mavquad.param_file import read_param_file

    vehicle = load_vehicle(args.params)
    controller = dataclasses.replace(load_controller(args.controller), rate_hz=args.controller_rate)
    ap = Autopilot(vehicle, controller, args.model, home, dt_s=1.0 / args.physics_rate, seed=args.seed + i,
                   estimation=args.noise == "on")
    if args.param_file is not None:
        for name, value in read_param_file(args.param_file).items():
            try:
                ap.set_param(name, value)
            except TunableError as exc:
                raise ParamsError(f"{args.param_file}: {exc}") from None
    for name, value in zip(("SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB"), args.wind or (), strict=False):
        try:
            ap.set_param(name, value)
        except TunableError as exc:
            raise ParamsError(f"--wind: {exc}") from None
    return ap


def _span(values: list[int]) -> str:
    return str(values[0]) if len(values) == 1 else f"{values[0]}-{values[-1]}"


def run_vehicle(args: argparse.Namespace) -> int:
    from mavquad.autopilot.fleet import Fleet
    from mavquad.mavlink.link import MavLink
    from mavquad.mavlink.loop import FleetLoop
    from mavquad.mavlink.server import VehicleServer
    from mavquad.mavlink.signing import SigningKeyError, load_key
    from mavquad.param_file import write_param_file

    logging.basicConfig(level=logging.INFO if args.verbose else logging.WARNING, format="mavquad: %(message)s")
    n = args.count
    try:
        homes, offsets = _fleet_plan(args)
    except FleetError as exc:
        print(f"mavquad sim: {exc}", file=sys.stderr)
        return 2
    aps = [_autopilot(args, home, i) for i, home in enumerate(homes)]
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
    links: list[MavLink] = []
    for i in range(n):
        port = 0 if args.port == 0 else args.port + i
        try:
            links.append(MavLink(port, _outs(args, i), sysid=args.sysid + i, bind_host=args.bind,
                                 tlog=_indexed(args.tlog, i, n), signing_key=key))
        except OSError as exc:
            for link in links:
                link.close()
            print(f"mavquad sim: cannot use UDP {args.bind}:{port}: {exc.strerror}", file=sys.stderr)
            return 2
    clock = PacedClock(args.speedup)
    servers = [VehicleServer(ap, link, clock, save_params_to=_indexed(args.save_params, i, n),
                             log_dir=log_dir if log_dir is None or n == 1 else log_dir / f"instance_{i}")
               for i, (ap, link) in enumerate(zip(aps, links, strict=True))]
    fleet = Fleet(aps, offsets, collide=args.collide)
    loop = FleetLoop(servers, clock, fleet)
    stop = {"now": False}

    def _stop(_signum: int, _frame: object) -> None:
        stop["now"] = True

    signal.signal(signal.SIGINT, _stop)
    signal.signal(signal.SIGTERM, _stop)
    ap0 = aps[0]
    shifted, shared = _bases(args)
    dests = ", ".join([f"{h}:{p}{'+i' if n > 1 else ''}" for h, p in shifted] + [f"{h}:{p}" for h, p in shared])
    who = f"sysid {args.sysid}" if n == 1 else f"{n} vehicles, sysid {_span([args.sysid, args.sysid + n - 1])}"
    ports = _span([link.port for link in links]) if args.port != 0 else ",".join(str(link.port) for link in links)
    print(f"mavquad sim: {who}, {args.model} model, {ap0.model.vehicle.name}, speedup {args.speedup:g}; "
          f"udp {args.bind}:{ports} -> {dests}; logs {log_dir if log_dir is not None else 'off'}"
          + ("; collisions on" if args.collide else ""), flush=True)
    try:
        view = _start_view(servers, args) if args.view else None
    except OSError as exc:
        print(f"mavquad sim: cannot serve the view on {args.view_bind}:{args.view_port}: {exc.strerror or exc}",
              file=sys.stderr)
        for link in links:
            link.close()
        return 2
    try:
        loop.serve(lambda: stop["now"], args.duration or math.inf)
    finally:
        if view is not None:
            view()
        for i, ap in enumerate(aps):
            saved = _indexed(args.save_params, i, n)
            if saved is not None:
                write_param_file(saved, ap.values)
        loop.close()
        for link in links:
            link.close()
        if args.log_dir is None and log_dir is not None:  # a default temp folder that got no flight: no litter
            for folder in [*(log_dir / f"instance_{i}" for i in range(n) if n > 1), log_dir]:
                with contextlib.suppress(OSError):
                    folder.rmdir()
    total: Counter[str] = Counter()
    for link in links:
        total.update(link.stats)
    stats = ", ".join(f"{k} {v}" for k, v in sorted(total.items()))
    print(f"mavquad sim: stopped at t = {ap0.t_s:.1f} s ({stats})", flush=True)
    for i, j, t in fleet.collisions:
        print(f"mavquad sim: collision: vehicles {args.sysid + i} and {args.sysid + j} at t = {t:.2f} s "
              "(both crashed)", flush=True)
    for i, ap in enumerate(aps):
        if ap.crashed is not None and n > 1:
            print(f"mavquad sim: vehicle {args.sysid + i} crashed: {ap.crashed.value}", flush=True)
    return 0
