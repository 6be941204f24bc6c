"""Plot a telemetry log (log_telemetry.py / fly_mission.py --log) like the paper's Figs. 5-6.

Writes ``<prefix>_3d.png`` (the path in local metres with the mission's waypoints) and
``<prefix>_states.png`` (north, east, up and heading against time with each waypoint's target
while it is the current item).

    python plot_flight.py flight.csv --mission paper.plan --out flight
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
    MissionFileError,
    global_to_local,
    read_mission,
)


def read_log(path: Path) -> dict[str, list[float]]:
    """Numeric columns of a telemetry CSV (rows with missing values are skipped)."""
    cols: dict[str, list[float]] = {}
    with path.open(newline="") as fh:
        reader = csv.DictReader(fh)
        need = ("t_s", "t_vehicle_s", "north_m", "east_m", "down_m", "yaw_deg", "mission_current")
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


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("log", type=Path)
    ap.add_argument("--mission", type=Path, help="the mission file flown (.plan or WPL), for the waypoints")
    ap.add_argument("--out", type=Path, help="output prefix (default: the log's name without .csv)")
    ap.add_argument("--title", default="flight")
    args = ap.parse_args(argv)
    try:
        log = read_log(args.log)
        targets = waypoint_targets(args.mission) if args.mission else {}
    except (OSError, ValueError, MissionFileError) as exc:
        print(f"plot_flight: {exc}", file=sys.stderr)
        return 2
    paths = plot(log, targets, args.out or args.log.with_suffix(""), args.title)
    print("plot_flight: wrote " + ", ".join(str(p) for p in paths))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
