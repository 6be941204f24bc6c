"""``mavquad demo``: start a vehicle, fly the paper's mission with gcs_scripts/fly_mission.py, plot it.

The ground-station side runs as the scripts a user would run, in their own processes, over
loopback UDP on a free port; the vehicle is stopped at the end whatever happened. With ``--view``
the vehicle (and the view it serves) stays up after the flight, so the page keeps showing it, until
Ctrl-C; the demo says so in one line.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import subprocess
import sys
import threading
from pathlib import Path

from mavquad.params import load_vehicle
from mavquad.view import cli as view_cli

__all__ = ["add_parser", "gcs_scripts_dir", "run_demo"]


def gcs_scripts_dir() -> Path:
    """gcs_scripts/ as installed (mavquad/_gcs_scripts) or beside the source tree."""
    here = Path(__file__).resolve().parent
    for candidate in (here / "_gcs_scripts", here.parent / "gcs_scripts"):
        if (candidate / "fly_mission.py").exists():
            return candidate
    raise FileNotFoundError(f"gcs_scripts not found beside {here}")


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="start a vehicle and fly the paper's mission with the MAVSDK script")
    p.add_argument("--out", type=Path, default=Path("mavquad-out/demo"), help="folder for the CSV, PNGs, tlog")
    p.add_argument("--model", choices=("simple", "full"), default="full")
    p.add_argument("--params", default="rtb_quadrotor", help="vehicle file or name")
    p.add_argument("--speedup", type=float, default=1.0, help="simulated time per wall time (default 1)")
    p.add_argument("--mission", type=Path, help="fly this .plan/WPL file (relocated to home) instead")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.add_argument("--view", action="store_true", help="watch the flight in the browser (the vehicle's own view); "
                                                       "it stays up after the flight until Ctrl-C")
    view_cli.add_view_flags(p, prefix="view-")
    p.set_defaults(func=run_demo)


def run_demo(args: argparse.Namespace) -> int:
    if not args.speedup > 0:
        print("mavquad demo: --speedup must be positive", file=sys.stderr)
        return 2
    load_vehicle(args.params)  # a bad file fails here, in one line, before anything starts
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    scripts = gcs_scripts_dir()
    port = free_udp_port()
    vehicle = subprocess.Popen(
        [sys.executable, "-m", "mavquad", "sim", "--port", "0", "--out", f"127.0.0.1:{port}", "--model", args.model,
         "--params", str(args.params), "--speedup", str(args.speedup), "--tlog", str(out / "flight.tlog"),
         *(_view_flags(args) if args.view else [])],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert vehicle.stdout is not None
        started = vehicle.stdout.readline()  # "mavquad sim: sysid 1, ..." once it is up
        if not started.startswith("mavquad sim: sysid"):
            print(f"mavquad demo: the vehicle did not start: {started.strip() or 'no output'}", file=sys.stderr)
            return 2
        view_line = vehicle.stdout.readline().strip() if args.view else ""  # "mavquad sim: view on URL"
        if args.view and not view_line.startswith("mavquad sim: view on "):
            print(f"mavquad demo: the view did not start: {view_line or 'no output'}", file=sys.stderr)
            return 2
        if view_line:
            print(f"mavquad demo: {view_line.removeprefix('mavquad sim: ')}", flush=True)
        # keep the vehicle's pipe drained (its warnings would otherwise fill it and block it)
        threading.Thread(target=vehicle.stdout.read, daemon=True).start()
        fly = [sys.executable, str(scripts / "fly_mission.py"), "--url", f"udpin://127.0.0.1:{port}",
               "--log", str(out / "telemetry.csv"), "--summary", str(out / "summary.json"),
               "--save-mission", str(out / "mission.plan"), "--timeout", "20",
               "--rate", str(min(50.0, 10.0 * args.speedup))]  # about 10 rows per simulated second
        if args.mission is not None:
            fly += ["--mission", str(args.mission), "--relocate"]
        if args.quiet:
            fly.append("--quiet")
        print(f"mavquad demo: vehicle ({args.model} model, speedup {args.speedup:g}) -> udp 127.0.0.1:{port}; "
              f"flying with {scripts / 'fly_mission.py'}", flush=True)
        rc = subprocess.call(fly)
        if (out / "telemetry.csv").exists() and (out / "mission.plan").exists():
            subprocess.call([sys.executable, str(scripts / "plot_flight.py"), str(out / "telemetry.csv"),
                             "--mission", str(out / "mission.plan"), "--out", str(out / "flight"),
                             "--title", f"paper mission, {args.model} model"])
        _summary(out)
        if view_line:
            _linger(view_line.split()[-1])
    finally:
        vehicle.terminate()
        try:
            vehicle.wait(timeout=10)
        except subprocess.TimeoutExpired:
            vehicle.kill()
            vehicle.wait()
    return rc


def _view_flags(args: argparse.Namespace) -> list[str]:
    """The demo's view flags, passed on to ``mavquad sim`` (bind, port, ``--open``, tiles)."""
    flags = ["--view", "--view-bind", args.view_bind, "--view-port", str(args.view_port)]
    if args.open:
        flags.append("--open")
    if args.view_tiles is not None:
        flags += ["--view-tiles", args.view_tiles]
    return flags


def _summary(out: Path) -> None:
    if (out / "summary.json").exists():
        s = json.loads((out / "summary.json").read_text())
        reached = sum(w["reached"] for w in s["waypoints"])
        print(f"mavquad demo: {reached}/{len(s['waypoints'])} waypoints reached, final heading "
              f"{s['final_heading_deg']:.1f} deg, flight time {s['flight_time_s']:.1f} s; results in {out}", flush=True)


def _linger(url: str) -> None:
    """Keep the vehicle and its view up after the flight, so the page still shows it, until Ctrl-C (or SIGTERM)."""
    stop = {signal.SIGINT, signal.SIGTERM}
    signal.pthread_sigmask(signal.SIG_BLOCK, stop)  # taken by sigwait below, not by Python's handlers
    print(f"mavquad demo: finished; the view is still at {url}, Ctrl-C to quit", flush=True)
    signal.sigwait(stop)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, stop)

