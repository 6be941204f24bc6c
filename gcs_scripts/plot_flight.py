"""Plot a telemetry log (log_telemetry.py / fly_mission.py --log) like the paper's Figs. 5-6, or a swarm's logs.

One log: ``<prefix>_3d.png`` (the path in local metres with the mission's waypoints) and
``<prefix>_states.png`` (north, east, up and heading against time with each waypoint's target
while it is the current item). Several logs, or a directory of them (fly_swarm.py --log-dir):
``<prefix>_3d.png`` with every vehicle's path in one frame (one colour per vehicle, legend by
system id) and ``<prefix>_top.png``, the same seen from above.

    python plot_flight.py flight.csv --mission paper.plan --out flight
    python plot_flight.py swarm_logs/ --out swarm
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from mission_files import (
    FRAME_GLOBAL,
    NAV_LAND,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    Home,
    MissionFileError,
    global_to_local,
    read_mission,
)

FLIGHT_COLUMNS = ("t_s", "t_vehicle_s", "north_m", "east_m", "down_m", "yaw_deg", "mission_current")
GLOBAL_COLUMNS = ("t_s", "lat_deg", "lon_deg", "abs_alt_m")
HOMED_COLUMNS = ("t_s", "north_m", "east_m", "down_m", "home_lat_deg", "home_lon_deg", "home_alt_m")  # fly_swarm.py
Track = tuple[Home, list[float], list[float], list[float]]  # home; north, east, up (m) from it


def read_log(path: Path, need: tuple[str, ...] = FLIGHT_COLUMNS) -> dict[str, list[float]]:
    """Numeric columns ``need`` of a telemetry CSV (rows with missing values are skipped)."""
    cols: dict[str, list[float]] = {}
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames is None or any(c not in reader.fieldnames for c in need):
            raise ValueError(f"{path}: not a telemetry log (needs columns {', '.join(need)})")
        for row in reader:
            try:
                vals = {c: float(row[c]) for c in need}
            except (TypeError, ValueError):
                continue
            if all(math.isfinite(v) for v in vals.values()):
                for c, v in vals.items():
                    cols.setdefault(c, []).append(v)
    if not cols:
        raise ValueError(f"{path}: no complete rows")
    return cols


def waypoint_targets(mission: Path) -> dict[int, tuple[float, float, float, float]]:
    """seq -> (north, east, up, heading deg) of each position item, around the file's home."""
    home, items = read_mission(mission)
    out = {}
    for seq, it in enumerate(items):
        if it.command in (NAV_WAYPOINT, NAV_TAKEOFF, NAV_LAND):
            n, e = (0.0, 0.0) if it.command == NAV_TAKEOFF else global_to_local(home, it.lat_deg, it.lon_deg)
            up = it.alt_m - home.alt_m if it.frame == FRAME_GLOBAL else it.alt_m
            out[seq] = (n, e, up, it.params[3])
    return out


def plot(log: dict[str, list[float]], targets: dict[int, tuple[float, float, float, float]], prefix: Path,
         title: str) -> list[Path]:
    t = [v - log["t_vehicle_s"][0] for v in log["t_vehicle_s"]]
    n, e, up = log["north_m"], log["east_m"], [-d for d in log["down_m"]]
    heading = list(np.degrees(np.unwrap(np.radians(log["yaw_deg"]))))
    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ax.plot(n, e, up, lw=1.8, label="flown")
    if targets:
        wp = list(targets.values())
        ax.plot([w[0] for w in wp], [w[1] for w in wp], [w[2] for w in wp], "k--", lw=1, label="mission legs")
        ax.scatter([w[0] for w in wp], [w[1] for w in wp], [w[2] for w in wp], c="r", s=30, label="waypoints")
    ax.set_xlabel("North (m)")
    ax.set_ylabel("East (m)")
    ax.set_zlabel("Up (m)")
    ax.set_title(f"{title}: 3-D path")
    ax.legend(fontsize=8)
    fig.tight_layout()
    p3d = prefix.with_name(prefix.name + "_3d.png")
    fig.savefig(p3d, dpi=110)
    plt.close(fig)

    fig, axes = plt.subplots(4, 1, figsize=(8, 9), sharex=True)
    series = [(n, "North (m)", 0), (e, "East (m)", 1), (up, "Up (m)", 2), (heading, "heading (deg)", 3)]
    current = [int(c) for c in log["mission_current"]]
    for ax, (values, label, k) in zip(axes, series, strict=True):
        ax.plot(t, values, lw=1.5, label="flown")
        if targets:
            ref = [targets[c][k] if c in targets and not math.isnan(targets[c][k]) else math.nan for c in current]
            ax.plot(t, ref, "k--", lw=1, label="current waypoint target")
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time since start of log (s, vehicle clock)")
    fig.suptitle(f"{title}: position and heading")
    fig.tight_layout()
    pst = prefix.with_name(prefix.name + "_states.png")
    fig.savefig(pst, dpi=110)
    plt.close(fig)
    return [p3d, pst]


def sysid_of(path: Path) -> str:
    """The ``sysid`` column of a log's first row (fly_swarm.py's logs), else the file's name."""
    with path.open(newline="") as fh:
        row = next(csv.DictReader(fh), None)
    return f"sysid {row['sysid']}" if row is not None and row.get("sysid") else path.stem


def swarm_logs(paths: list[Path]) -> list[Path]:
    """The CSVs named, a directory standing for the ``*.csv`` in it, in system-id order."""
    out: list[Path] = []
    for p in paths:
        out += sorted(p.glob("*.csv")) if p.is_dir() else [p]
    if not out:
        raise ValueError(f"no .csv logs in {', '.join(map(str, paths))}")
    return sorted(out, key=lambda p: (len(sysid_of(p)), sysid_of(p)))


def track(path: Path) -> Track:
    """A log's path around its home. fly_swarm.py's logs carry the home exactly (local metres from it are
    millimetre-exact); other logs take their first position as home and lat/lon as logged."""
    with path.open(newline="") as fh:
        fields = csv.DictReader(fh).fieldnames or []
    if all(c in fields for c in HOMED_COLUMNS):
        log = read_log(path, HOMED_COLUMNS)
        home = Home(log["home_lat_deg"][0], log["home_lon_deg"][0], log["home_alt_m"][0])
        return home, log["north_m"], log["east_m"], [-d for d in log["down_m"]]
    log = read_log(path, GLOBAL_COLUMNS)
    home = Home(log["lat_deg"][0], log["lon_deg"][0], log["abs_alt_m"][0])
    ne = [global_to_local(home, lat, lon) for lat, lon in zip(log["lat_deg"], log["lon_deg"], strict=True)]
    return home, [p[0] for p in ne], [p[1] for p in ne], [a - home.alt_m for a in log["abs_alt_m"]]


def plot_swarm(tracks: dict[str, Track], prefix: Path, title: str) -> list[Path]:
    """Every vehicle's path around the first one's home: a 3-D view and a top view."""
    origin = next(iter(tracks.values()))[0]
    cmap = plt.get_cmap("tab10" if len(tracks) <= 10 else "turbo")
    fig3 = plt.figure(figsize=(8, 7))
    ax3 = fig3.add_subplot(projection="3d")
    figt, axt = plt.subplots(figsize=(7, 7))
    for k, (name, (home, north, east, up_home)) in enumerate(tracks.items()):
        colour = cmap(k % 10 if len(tracks) <= 10 else k / max(1, len(tracks) - 1))
        n0, e0 = global_to_local(origin, home.lat_deg, home.lon_deg)
        n, e = [v + n0 for v in north], [v + e0 for v in east]
        up = [v + home.alt_m - origin.alt_m for v in up_home]
        ax3.plot(n, e, up, lw=1.5, color=colour, label=name)
        axt.plot(e, n, lw=1.5, color=colour, label=name)
        axt.plot(e[0], n[0], "o", color=colour, ms=5)
        axt.plot(e[-1], n[-1], "x", color=colour, ms=7)
    ax3.set_xlabel("North (m)")
    ax3.set_ylabel("East (m)")
    ax3.set_zlabel("Up (m)")
    ax3.set_title(f"{title}: {len(tracks)} vehicles, 3-D paths")
    axt.set_xlabel("East (m)")
    axt.set_ylabel("North (m)")
    axt.set_aspect("equal", adjustable="datalim")
    axt.grid(alpha=0.3)
    axt.set_title(f"{title}: top view (o start, x end)")
    out = []
    for fig, ax, suffix in ((fig3, ax3, "_3d.png"), (figt, axt, "_top.png")):
        ax.legend(fontsize=7, ncol=max(1, len(tracks) // 12))
        fig.tight_layout()
        path = prefix.with_name(prefix.name + suffix)
        fig.savefig(path, dpi=110)
        plt.close(fig)
        out.append(path)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", type=Path, nargs="+", help="one log, or several / a directory of them (a swarm)")
    ap.add_argument("--mission", type=Path, help="the mission file flown (.plan or WPL), for one log's waypoints")
    ap.add_argument("--out", type=Path, help="output prefix (default: the log's name without .csv; swarm: 'swarm' "
                                             "next to the first log)")
    ap.add_argument("--title", default="flight")
    args = ap.parse_args(argv)
    single = len(args.log) == 1 and not args.log[0].is_dir()
    try:
        if single:
            log = read_log(args.log[0])
            targets = waypoint_targets(args.mission) if args.mission else {}
        else:
            if args.mission is not None:
                raise ValueError("--mission draws one flight's waypoints: give one log")
            paths = swarm_logs(args.log)
            tracks = {sysid_of(p): track(p) for p in paths}
    except (OSError, ValueError, MissionFileError) as exc:
        print(f"plot_flight: {exc}", file=sys.stderr)
        return 2
    if single:
        written = plot(log, targets, args.out or args.log[0].with_suffix(""), args.title)
    else:
        written = plot_swarm(tracks, args.out or paths[0].with_name("swarm"), args.title)
    print("plot_flight: wrote " + ", ".join(str(p) for p in written))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
