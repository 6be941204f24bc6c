"""Replays: a tlog (pymavlink reads it) or a ULog (pyulog) as a timeline the page plays, pauses and seeks.

A tlog's messages go through the same :class:`MavlinkApplier` as live ones, on the log's own clock,
so a replay shows what the live view showed (a vehicle that went silent in the log shows as lost).
A ULog gives ``vehicle_local_position``, ``vehicle_attitude`` and, when present, ``vehicle_status``,
``battery_status`` and ``actuator_outputs`` of one vehicle. Seeking backwards rebuilds the fleet from
the start (a few hundred thousand messages per second).
"""

from __future__ import annotations

import math
import os
import threading
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from mavquad.view.fleet import Fleet, VehicleState
from mavquad.view.mavlink_apply import MavlinkApplier

__all__ = ["ReplayError", "ReplaySource", "load"]

ULOG_MAGIC = b"ULog\x01\x12\x35"
TICK_S = 0.02
SPEEDS = (0.25, 0.5, 1.0, 2.0, 5.0, 10.0, 50.0)
# PX4 vehicle_status.nav_state -> the mode names pymavlink gives PX4's HEARTBEAT
NAV_STATE = {0: "MANUAL", 1: "ALTCTL", 2: "POSCTL", 3: "MISSION", 4: "LOITER", 5: "RTL", 10: "ACRO", 12: "DESCEND",
             14: "OFFBOARD", 15: "STABILIZED", 17: "TAKEOFF", 18: "LAND", 19: "FOLLOWME", 21: "ORBIT"}

Event = tuple[float, Callable[[float], None]]  # (log time s, apply at that time)


class ReplayError(ValueError):
    """A file that is not a log the view can play."""


def load(path: Path, applier: MavlinkApplier) -> list[Event]:
    """The file's timeline, sorted by time; ReplayError if it is no tlog or ULog."""
    try:
        with path.open("rb") as f:
            head = f.read(len(ULOG_MAGIC))
    except OSError as exc:
        raise ReplayError(f"cannot read {path}: {exc.strerror or exc}") from None
    events = _ulog(path, applier.fleet) if head == ULOG_MAGIC else _tlog(path, applier)
    if not events:
        raise ReplayError(f"{path}: not a MAVLink tlog or a ULog (no message read)")
    events.sort(key=lambda e: e[0])
    return events


def _tlog(path: Path, applier: MavlinkApplier) -> list[Event]:
    log = mavutil.mavlink_connection(str(path), dialect="common", robust_parsing=True)
    events: list[Event] = []
    known = set(applier.handlers) | {"HEARTBEAT", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK",
                                     "MISSION_CLEAR_ALL"}
    try:
        while True:
            try:
                msg = log.recv_msg()
            except Exception:  # pymavlink raises on some garbage: the rest of the file is not a log either
                break
            if msg is None:
                break
            t = getattr(msg, "_timestamp", math.nan)
            if msg.get_type() in known and math.isfinite(t) and 0 < t < 4e9:
                events.append((t, partial(applier.apply, msg)))
    finally:
        log.close()
    return events


def _ulog(path: Path, fleet: Fleet) -> list[Event]:
    from pyulog import ULog

    topics = ["vehicle_local_position", "vehicle_attitude", "vehicle_status", "battery_status", "actuator_outputs"]
    try:
        ulog = ULog(str(path), topics)
    except Exception as exc:  # pyulog raises plain exceptions on a damaged file
        raise ReplayError(f"{path}: not a readable ULog ({exc})") from None
    data = {d.name: d.data for d in ulog.data_list if d.multi_id == 0}
    if "vehicle_local_position" not in data:
        raise ReplayError(f"{path}: this ULog has no vehicle_local_position")
    events: list[Event] = []

    def add(topic: str, apply: Callable[[VehicleState, dict[str, float]], None]) -> None:
        d = data.get(topic)
        if d is None:
            return
        names = [k for k in d if k != "timestamp"]
        for i, t_us in enumerate(d["timestamp"]):
            events.append((t_us / 1e6, partial(_seen, row={k: float(d[k][i]) for k in names}, apply=apply)))

    def _seen(now: float, row: dict[str, float], apply: Callable[[VehicleState, dict[str, float]], None]) -> None:
        v = fleet.vehicle(1)  # looked up each time: a seek back rebuilds the fleet
        v.autopilot, v.last_seen_s = "ULog", now
        apply(v, row)

    def position(v: VehicleState, r: dict[str, float]) -> None:
        v.move_to((r["x"], r["y"], r["z"]))
        v.vel_ned = (r["vx"], r["vy"], r["vz"])

    def attitude(v: VehicleState, r: dict[str, float]) -> None:
        w, x, y, z = r["q[0]"], r["q[1]"], r["q[2]"], r["q[3]"]
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        v.attitude = (roll, pitch, yaw)

    def status(v: VehicleState, r: dict[str, float]) -> None:
        v.armed = int(r["arming_state"]) == 2
        v.flown = v.flown or v.armed
        v.mode = NAV_STATE.get(int(r["nav_state"]), str(int(r["nav_state"])))

    def battery(v: VehicleState, r: dict[str, float]) -> None:
        v.battery_pct, v.battery_v = round(100 * r["remaining"]), r["voltage_v"]

    def outputs(v: VehicleState, r: dict[str, float]) -> None:
        v.rotors = tuple(r[f"output[{i}]"] for i in range(min(4, int(r.get("noutputs", 4)) or 4)))

    add("vehicle_local_position", position)
    add("vehicle_attitude", attitude)
    add("vehicle_status", status)
    add("battery_status", battery)
    add("actuator_outputs", outputs)
    return events


class ReplaySource:
    """A log played on a background thread: ``control`` takes play, pause, speed and seek from the page."""

    kind = "replay"

    def __init__(self, path: Path) -> None:
        self.path = path
        self.fleet = Fleet()
        self.lock = threading.Lock()
        self.applier = MavlinkApplier(self.fleet)
        self.events = load(path, self.applier)
        self.t0 = self.events[0][0]
        self.duration_s = self.events[-1][0] - self.t0
        self.position_s = 0.0
        self.speed = 1.0
        self.playing = True
        self._next = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="mavquad-view-replay", daemon=True)

    def now(self) -> float:
        return self.t0 + self.position_s

    def status(self) -> dict[str, object]:
        return {"source": "replay", "file": self.path.name, "position_s": round(self.position_s, 2),
                "duration_s": round(self.duration_s, 2), "playing": self.playing, "speed": self.speed,
                "ended": self._next >= len(self.events), "speeds": SPEEDS}

    def control(self, cmd: dict[str, object]) -> None:
        """``{"play": bool}``, ``{"speed": x}``, ``{"seek": seconds from the start}``; anything else ignored."""
        with self.lock:
            if isinstance(cmd.get("play"), bool):
                self.playing = bool(cmd["play"])
                if self.playing and self._next >= len(self.events):
                    self._seek(0.0)  # play at the end starts again
            speed = cmd.get("speed")
            if isinstance(speed, int | float) and math.isfinite(speed) and 0.01 <= speed <= 1000:
                self.speed = float(speed)
            seek = cmd.get("seek")
            if isinstance(seek, int | float) and math.isfinite(seek):
                self._seek(min(max(0.0, float(seek)), self.duration_s))

    def _seek(self, position_s: float) -> None:
        if position_s < self.position_s or position_s == 0.0:
            self.applier.reset()
            self._next = 0
        self.position_s = position_s
        self._advance()

    def _advance(self) -> None:
        until = self.t0 + self.position_s
        events, i = self.events, self._next
        while i < len(events) and events[i][0] <= until:
            events[i][1](events[i][0])
            i += 1
        self._next = i
        if i >= len(events):
            self.playing = False

    def start(self) -> None:
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)

    def _run(self) -> None:
        last = time.monotonic()
        while not self._stop.wait(TICK_S):
            now = time.monotonic()
            with self.lock:
                if self.playing:
                    self.position_s = min(self.duration_s, self.position_s + (now - last) * self.speed)
                    self._advance()
            last = now
