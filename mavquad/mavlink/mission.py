"""The mission protocol (mission type 0, the ``_INT`` messages): upload, download, clear, set current.

Upload is vehicle-driven: MISSION_COUNT -> MISSION_REQUEST_INT(0..n-1) -> MISSION_ITEM_INT ->
MISSION_ACK. Every item is validated as it arrives; the first bad one ends the upload with the
precise MAV_MISSION_* code. The new mission replaces the old one only when the last item has
arrived and passed, so a failed, abandoned or timed-out upload leaves the old mission intact.
Requests are resent every ``RETRY_S`` of wall time, ``RETRIES`` times (MAVSDK's own 0.5 s x 5).
Items are stored as received and served back verbatim on download. Fence and rally missions
are answered MAV_MISSION_UNSUPPORTED.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mavquad.autopilot.mission import MissionItem, Nav
from mavquad.mavlink.link import Address, Handler
from mavquad.mavlink.link import mavlink2 as m

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["MAX_ITEMS", "MissionProtocol", "RawItem", "validate"]

MAX_ITEMS = 2000
RETRY_S = 0.5
RETRIES = 5
_NAV = {m.MAV_CMD_NAV_WAYPOINT: Nav.WAYPOINT, m.MAV_CMD_NAV_TAKEOFF: Nav.TAKEOFF, m.MAV_CMD_NAV_LAND: Nav.LAND,
        m.MAV_CMD_NAV_RETURN_TO_LAUNCH: Nav.RETURN_TO_LAUNCH, m.MAV_CMD_NAV_LOITER_TIME: Nav.LOITER_TIME,
        m.MAV_CMD_NAV_DELAY: Nav.DELAY, m.MAV_CMD_DO_CHANGE_SPEED: Nav.CHANGE_SPEED}
_POSITION_FRAMES = {m.MAV_FRAME_GLOBAL: False, m.MAV_FRAME_GLOBAL_INT: False,
                    m.MAV_FRAME_GLOBAL_RELATIVE_ALT: True, m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: True}
_PARAM_ERRORS = (m.MAV_MISSION_INVALID_PARAM1, m.MAV_MISSION_INVALID_PARAM2, m.MAV_MISSION_INVALID_PARAM3,
                 m.MAV_MISSION_INVALID_PARAM4)


@dataclass(frozen=True, slots=True)
class RawItem:
    """A MISSION_ITEM_INT as received (x, y in degE7)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    p1: float
    p2: float
    p3: float
    p4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_msg(cls, msg: m.MAVLink_message) -> RawItem:
        if msg.get_type() == "MISSION_ITEM":  # float lat/lon: convert to degE7
            x, y = _to_int_deg(msg.x), _to_int_deg(msg.y)
        else:
            x, y = msg.x, msg.y
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                   msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z)


def _to_int_deg(v: float) -> int:
    if not math.isfinite(v) or abs(v) > 214:
        return 0x7FFFFFFF  # out of range for degE7: rejected by validate()
    return round(v * 1e7)


def validate(raw: RawItem, home_alt_m: float,
             to_local: Callable[[float, float], tuple[float, float]]) -> MissionItem | int:
    """The autopilot's item for ``raw``, or the MAV_MISSION_* error code that rejects it."""
    nav = _NAV.get(raw.command)
    if nav is None:
        return m.MAV_MISSION_UNSUPPORTED
    params = (raw.p1, raw.p2, raw.p3, raw.p4)
    for i, v in enumerate(params):
        if math.isinf(v):
            return _PARAM_ERRORS[i]
    if nav is Nav.CHANGE_SPEED:
        speed = raw.p2
        if not (speed in (-1.0, -2.0) or math.isnan(speed) or 0.0 < speed <= 20.0):
            return m.MAV_MISSION_INVALID_PARAM2
        return MissionItem(seq=raw.seq, nav=nav, speed_m_s=speed if speed > 0 else math.nan)
    hold = 0.0
    if nav in (Nav.WAYPOINT, Nav.LOITER_TIME, Nav.DELAY):
        hold = 0.0 if math.isnan(raw.p1) else raw.p1
        if not 0.0 <= hold <= 3600.0:
            return m.MAV_MISSION_INVALID_PARAM1
    if nav is Nav.DELAY:
        return MissionItem(seq=raw.seq, nav=nav, hold_s=hold)
    if nav is Nav.RETURN_TO_LAUNCH:
        return MissionItem(seq=raw.seq, nav=nav)
    radius = 0.0
    if nav is Nav.WAYPOINT:
        radius = 0.0 if math.isnan(raw.p2) else raw.p2
        if not 0.0 <= radius <= 1000.0:
            return m.MAV_MISSION_INVALID_PARAM2
    relative = _POSITION_FRAMES.get(raw.frame)
    if relative is None:
        return m.MAV_MISSION_UNSUPPORTED_FRAME
    if not -900_000_000 <= raw.x <= 900_000_000:
        return m.MAV_MISSION_INVALID_PARAM5_X
    if not -1_800_000_000 <= raw.y <= 1_800_000_000:
        return m.MAV_MISSION_INVALID_PARAM6_Y
    if not math.isfinite(raw.z) or abs(raw.z) > 100_000:
        return m.MAV_MISSION_INVALID_PARAM7
    yaw = math.radians(raw.p4) if nav is not Nav.TAKEOFF and math.isfinite(raw.p4) else math.nan
    up = raw.z if relative else raw.z - home_alt_m
    if nav is Nav.LAND and raw.x == 0 and raw.y == 0:
        target = None
    else:
        north, east = to_local(raw.x * 1e-7, raw.y * 1e-7)
        target = (north, east, -up)
    if nav is Nav.TAKEOFF and up < 0.5:
        return m.MAV_MISSION_INVALID_PARAM7
    return MissionItem(seq=raw.seq, nav=nav, target_ned=target, hold_s=hold, acceptance_radius_m=radius, yaw_rad=yaw)


@dataclass
class _Upload:
    partner: tuple[int, int]
    addr: Address
    count: int
    items: list[RawItem]
    converted: list[MissionItem]
    last_request_wall_s: float
    retries: int = 0


class MissionProtocol:
    """The mission server of one vehicle."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.items: list[RawItem] = []
        self.upload: _Upload | None = None
        self.handlers: dict[str, Handler] = {
            "MISSION_COUNT": self.on_count, "MISSION_ITEM_INT": self.on_item, "MISSION_ITEM": self.on_item,
            "MISSION_REQUEST_LIST": self.on_request_list, "MISSION_REQUEST_INT": self.on_request,
            "MISSION_REQUEST": self.on_request, "MISSION_CLEAR_ALL": self.on_clear,
            "MISSION_SET_CURRENT": self.on_set_current, "MISSION_ACK": self.on_ack,
        }

    # ------------------------------------------------------------------ helpers
    def _ack(self, msg: m.MAVLink_message, addr: Address, code: int, mission_type: int = 0) -> None:
        self.srv.send(self.srv.link.encoder.mission_ack_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), code, mission_type), addr)

    def _wrong_type(self, msg: m.MAVLink_message, addr: Address) -> bool:
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type != m.MAV_MISSION_TYPE_MISSION:
            self._ack(msg, addr, m.MAV_MISSION_UNSUPPORTED, mission_type)
            return True
        return False

    def _request(self, up: _Upload, seq: int) -> None:
        self.srv.send(self.srv.link.encoder.mission_request_int_encode(up.partner[0], up.partner[1], seq, 0),
                      up.addr)
        up.last_request_wall_s = self.srv.clock.wall_s()

    # ------------------------------------------------------------------ upload
    def on_count(self, msg: m.MAVLink_message, addr: Address) -> None:
        if self._wrong_type(msg, addr):
            return
        if msg.count > MAX_ITEMS:
            self._ack(msg, addr, m.MAV_MISSION_NO_SPACE)
            return
        if msg.count == 0:
            self.upload = None
            self._commit([], [])
            self._ack(msg, addr, m.MAV_MISSION_ACCEPTED)
            return
        self.upload = _Upload((msg.get_srcSystem(), msg.get_srcComponent()), addr, msg.count, [], [], 0.0)
        self._request(self.upload, 0)

    def on_item(self, msg: m.MAVLink_message, addr: Address) -> None:
        if self._wrong_type(msg, addr):
            return
        up = self.upload
        if up is None or (msg.get_srcSystem(), msg.get_srcComponent()) != up.partner:
            return  # not in an upload with this sender: nothing to do (PX4 ignores it too)
        expected = len(up.items)
        if msg.seq != expected:
            self._request(up, expected)  # duplicate or out of order: ask again for the one we need
            return
        raw = RawItem.from_msg(msg)
        item = validate(raw, self.srv.ap.home.alt_m, self.srv.ap.home.to_local)
        if isinstance(item, int):
            self.upload = None
            self._ack(msg, addr, item)
            self.srv.statustext(f"Mission rejected: item {raw.seq} (command {raw.command}) error {item}", "warning")
            return
        up.items.append(raw)
        up.converted.append(item)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up, len(up.items))
            return
        self.upload = None
        self._commit(up.items, up.converted)
        self._ack(msg, addr, m.MAV_MISSION_ACCEPTED)
        self.srv.statustext(f"Mission accepted: {len(up.items)} items")

    def _commit(self, raw: list[RawItem], items: list[MissionItem]) -> None:
        self.items = list(raw)
        self.srv.ap.set_mission(items)

    def tick(self, wall_s: float) -> None:
        """Resend the pending request; give up after RETRIES, keeping the old mission."""
        up = self.upload
        if up is None or wall_s - up.last_request_wall_s < RETRY_S:
            return
        if up.retries >= RETRIES:
            self.upload = None
            self.srv.send(self.srv.link.encoder.mission_ack_encode(
                up.partner[0], up.partner[1], m.MAV_MISSION_OPERATION_CANCELLED, 0), up.addr)
            self.srv.statustext("Mission upload timed out; previous mission kept", "warning")
            return
        up.retries += 1
        self._request(up, len(up.items))

    # ------------------------------------------------------------------ download, clear, current
    def on_request_list(self, msg: m.MAVLink_message, addr: Address) -> None:
        if self._wrong_type(msg, addr):
            return
        self.srv.send(self.srv.link.encoder.mission_count_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), len(self.items), 0), addr)

    def on_request(self, msg: m.MAVLink_message, addr: Address) -> None:
        if self._wrong_type(msg, addr):
            return
        if not 0 <= msg.seq < len(self.items):
            self._ack(msg, addr, m.MAV_MISSION_INVALID_SEQUENCE)
            return
        r = self.items[msg.seq]
        enc = self.srv.link.encoder
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.get_type() == "MISSION_REQUEST":
            out = enc.mission_item_encode(sysid, compid, r.seq, r.frame, r.command, r.current, r.autocontinue,
                                          r.p1, r.p2, r.p3, r.p4, r.x * 1e-7, r.y * 1e-7, r.z, 0)
        else:
            out = enc.mission_item_int_encode(sysid, compid, r.seq, r.frame, r.command, r.current, r.autocontinue,
                                              r.p1, r.p2, r.p3, r.p4, r.x, r.y, r.z, 0)
        self.srv.send(out, addr)

    def on_ack(self, msg: m.MAVLink_message, addr: Address) -> None:
        """The GCS's ACK that ends a download; nothing to do."""

    def on_clear(self, msg: m.MAVLink_message, addr: Address) -> None:
        if self._wrong_type(msg, addr):
            return
        self.upload = None
        self._commit([], [])
        self._ack(msg, addr, m.MAV_MISSION_ACCEPTED)

    def on_set_current(self, msg: m.MAVLink_message, addr: Address) -> None:
        out = self.srv.set_mission_current(msg.seq)
        if not out.ok:
            self._ack(msg, addr, m.MAV_MISSION_INVALID_SEQUENCE)
