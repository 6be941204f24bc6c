"""MAVLink messages into the fleet: one small handler per message type, the same live and in a replay.

A system becomes a vehicle with its first HEARTBEAT from an autopilot (ground stations, MAVSDK and
the view itself are not drawn); other messages from unknown systems are ignored. Mission-protocol
messages belong to their sender if it is a vehicle, else to the vehicle they target (an upload
recorded in a tlog), and are assembled by that vehicle's :class:`MissionSync`.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from pymavlink import mavutil

from mavquad.geo import GeoOrigin
from mavquad.view.fleet import LOCAL_FRAMES, Fleet, Item, VehicleState
from mavquad.view.mission_sync import MissionSync, Request

__all__ = ["MavlinkApplier", "item_of"]

m = mavutil.mavlink
LANDED = {0: "?", 1: "on ground", 2: "in air", 3: "taking off", 4: "landing"}
AUTOPILOTS = {m.MAV_AUTOPILOT_PX4: "PX4", m.MAV_AUTOPILOT_ARDUPILOTMEGA: "ArduPilot",
              m.MAV_AUTOPILOT_GENERIC: "generic"}
NOT_VEHICLES = {m.MAV_TYPE_GCS, m.MAV_TYPE_ONBOARD_CONTROLLER, m.MAV_TYPE_GIMBAL, m.MAV_TYPE_ADSB,
                m.MAV_TYPE_CAMERA, m.MAV_TYPE_ANTENNA_TRACKER}
MISSION_STATE_COMPLETE = 5  # MISSION_CURRENT.mission_state (MAVLink MISSION_STATE)
MISSION_MSGS = {"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK", "MISSION_CLEAR_ALL"}

Handler = Callable[[VehicleState, object], None]


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def item_of(seq: int, command: int, frame: int, params: tuple[float, float, float, float], x: float, y: float,
            z: float, integer: bool) -> Item:
    """A mission item as the view keeps it; ``integer``: MISSION_ITEM_INT's x, y (degE7, or local metres x 1e4)."""
    scale = (1e4 if frame in LOCAL_FRAMES else 1e7) if integer else 1.0
    return Item(seq, command, frame, params, x / scale, y / scale, z)


class MavlinkApplier:
    """Applies messages to a :class:`Fleet`; ``requests`` collects what the mission downloads want sent."""

    def __init__(self, fleet: Fleet) -> None:
        self.fleet = fleet
        self.syncs: dict[int, MissionSync] = {}
        self.requests: list[tuple[int, int, Request]] = []  # (sysid, compid, request)
        self.handlers: dict[str, Handler] = {
            "ATTITUDE": self._attitude, "LOCAL_POSITION_NED": self._local_position,
            "SYS_STATUS": self._sys_status, "BATTERY_STATUS": self._battery, "GPS_RAW_INT": self._gps,
            "EXTENDED_SYS_STATE": self._extended, "HOME_POSITION": self._home, "MISSION_CURRENT": self._current,
            "MISSION_ITEM_REACHED": self._reached, "STATUSTEXT": self._text,
            "ACTUATOR_OUTPUT_STATUS": self._actuators}

    def reset(self) -> None:
        self.fleet.reset()
        self.syncs.clear()
        self.requests.clear()

    def apply(self, msg: object, now_s: float) -> None:
        """One message received (live) or read (replay) at source time ``now_s``."""
        kind = msg.get_type()  # type: ignore[attr-defined]
        src = msg.get_srcSystem()  # type: ignore[attr-defined]
        if kind == "HEARTBEAT":
            self._heartbeat(msg, src, now_s)
            return
        if kind in MISSION_MSGS:
            self._mission(kind, msg, src)
            return
        v = self.fleet.vehicles.get(src)
        handler = self.handlers.get(kind)
        if v is None or handler is None or msg.get_srcComponent() != v.compid:  # type: ignore[attr-defined]
            return
        v.last_seen_s = now_s
        handler(v, msg)

    # ---------------------------------------------------------------- identity
    def _heartbeat(self, msg: object, src: int, now_s: float) -> None:
        if msg.autopilot == m.MAV_AUTOPILOT_INVALID or msg.type in NOT_VEHICLES:  # type: ignore[attr-defined]
            return
        new = src not in self.fleet.vehicles
        v = self.fleet.vehicle(src)
        v.compid = msg.get_srcComponent()  # type: ignore[attr-defined]
        v.last_seen_s = now_s
        v.armed = bool(msg.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)  # type: ignore[attr-defined]
        v.flown = v.flown or v.armed
        v.mode = mavutil.mode_string_v10(msg)
        v.autopilot = AUTOPILOTS.get(msg.autopilot, str(msg.autopilot))  # type: ignore[attr-defined]
        if new:
            self.syncs.setdefault(src, MissionSync()).request_all()

    # ---------------------------------------------------------------- state
    def _attitude(self, v: VehicleState, msg: object) -> None:
        roll, pitch, yaw = msg.roll, msg.pitch, msg.yaw  # type: ignore[attr-defined]
        if _finite(roll, pitch, yaw):
            v.attitude = (roll, pitch, yaw)
            v.t_boot_s = msg.time_boot_ms / 1000.0  # type: ignore[attr-defined]

    def _local_position(self, v: VehicleState, msg: object) -> None:
        p = (msg.x, msg.y, msg.z)  # type: ignore[attr-defined]
        if _finite(*p):
            v.move_to(p)
            vel = (msg.vx, msg.vy, msg.vz)  # type: ignore[attr-defined]
            v.vel_ned = vel if _finite(*vel) else (0.0, 0.0, 0.0)

    def _sys_status(self, v: VehicleState, msg: object) -> None:
        if msg.battery_remaining >= 0:  # type: ignore[attr-defined]
            v.battery_pct = float(msg.battery_remaining)  # type: ignore[attr-defined]
        if 0 < msg.voltage_battery < 65535:  # type: ignore[attr-defined]
            v.battery_v = msg.voltage_battery / 1000.0  # type: ignore[attr-defined]

    def _battery(self, v: VehicleState, msg: object) -> None:
        if msg.battery_remaining >= 0:  # type: ignore[attr-defined]
            v.battery_pct = float(msg.battery_remaining)  # type: ignore[attr-defined]

    def _gps(self, v: VehicleState, msg: object) -> None:
        v.gps_fix = int(msg.fix_type)  # type: ignore[attr-defined]
        v.gps_sats = None if msg.satellites_visible == 255 else int(msg.satellites_visible)  # type: ignore[attr-defined]

    def _extended(self, v: VehicleState, msg: object) -> None:
        v.landed = LANDED.get(msg.landed_state, "?")  # type: ignore[attr-defined]

    def _home(self, v: VehicleState, msg: object) -> None:
        lat, lon, alt = msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0  # type: ignore[attr-defined]
        local = (msg.x, msg.y, msg.z)  # type: ignore[attr-defined]
        if _finite(lat, lon, alt) and abs(lat) <= 90 and abs(lon) <= 180:
            v.home_geo = GeoOrigin(lat, lon, alt)
        if _finite(*local):
            v.home_ned = local

    def _current(self, v: VehicleState, msg: object) -> None:
        v.mission_seq = int(msg.seq)  # type: ignore[attr-defined]
        total = getattr(msg, "total", 0xFFFF)
        v.mission_total = None if total == 0xFFFF else int(total)
        v.mission_state = getattr(msg, "mission_state", None)
        if v.mission_total is not None and v.mission_total != len(v.items[0]):
            sync = self.syncs.setdefault(v.sysid, MissionSync())
            if not sync.wanted:  # the mission changed on the vehicle: fetch it again
                sync.wanted = [0]
        if v.mission_state == MISSION_STATE_COMPLETE:  # every item done, also when no ITEM_REACHED was heard
            v.reached.update(it.seq for it in v.items[0])
        elif v.mission_seq == 0:
            v.reached.clear()

    def _reached(self, v: VehicleState, msg: object) -> None:
        v.reached.add(int(msg.seq))  # type: ignore[attr-defined]

    def _text(self, v: VehicleState, msg: object) -> None:
        text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")  # type: ignore[attr-defined]
        v.texts.append((v.t_boot_s, int(msg.severity), text.rstrip("\x00")))  # type: ignore[attr-defined]

    def _actuators(self, v: VehicleState, msg: object) -> None:
        n = min(int(msg.active), 4) or 4  # type: ignore[attr-defined]
        values = tuple(float(a) for a in msg.actuator[:n])  # type: ignore[attr-defined]
        if _finite(*values):
            v.rotors = values

    # ---------------------------------------------------------------- mission protocol
    def _mission(self, kind: str, msg: object, src: int) -> None:
        owner = src if src in self.fleet.vehicles else getattr(msg, "target_system", 0)
        v = self.fleet.vehicles.get(owner)
        if v is None:
            return
        sync = self.syncs.setdefault(owner, MissionSync())
        mission_type = int(getattr(msg, "mission_type", 0))
        done: Request | None = None
        if kind == "MISSION_COUNT":
            done = sync.on_count(mission_type, int(msg.count))  # type: ignore[attr-defined]
        elif kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            item = item_of(int(msg.seq), int(msg.command), int(msg.frame),  # type: ignore[attr-defined]
                           (msg.param1, msg.param2, msg.param3, msg.param4),  # type: ignore[attr-defined]
                           msg.x, msg.y, float(msg.z), kind == "MISSION_ITEM_INT")  # type: ignore[attr-defined]
            done = sync.on_item(mission_type, item)
        elif kind == "MISSION_ACK" and src == owner and msg.type != m.MAV_MISSION_ACCEPTED:  # type: ignore[attr-defined]
            sync.on_nack(mission_type)
        elif kind == "MISSION_CLEAR_ALL" and src != owner:
            sync.done[mission_type] = []
        if mission_type in sync.done:
            v.items[mission_type] = sync.done[mission_type]
        sync.nudge()
        if done is not None and src == owner:  # we downloaded it: close the transfer as the protocol says
            self.requests.append((owner, v.compid, done))
