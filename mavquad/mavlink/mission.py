"""The mission protocol for all three mission types (the ``_INT`` messages): upload, download, clear, set current.

One state machine serves MAV_MISSION_TYPE_MISSION, _FENCE and _RALLY; what differs per type is a
builder (:data:`BUILDERS`): its item rules and what a complete upload installs on the autopilot.
Upload is vehicle-driven: MISSION_COUNT -> MISSION_REQUEST_INT(0..n-1) -> MISSION_ITEM_INT ->
MISSION_ACK. Every item is validated as it arrives; the first bad one ends the upload with the
precise MAV_MISSION_* code. The new list replaces the old one only when the last item has arrived
and the whole list passed, so a failed, abandoned or timed-out upload leaves the old one intact.
One upload at a time, as PX4: a MISSION_COUNT from another partner or for another type while one
runs is refused with MAV_MISSION_ERROR (the same partner and type restarts it). Requests are resent
every ``RETRY_S`` of wall time, ``RETRIES`` times (MAVSDK's own 0.5 s x 5). Items are stored as
received and served back verbatim on download; MISSION_CLEAR_ALL clears one type or, with
MAV_MISSION_TYPE_ALL, all three.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

from mavquad.autopilot.geofence import mission_violation
from mavquad.autopilot.mission import MissionItem, Nav
from mavquad.mavlink.fence_rally import FenceBuilder, RallyBuilder
from mavquad.mavlink.link import Address, Handler
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.mission_items import RawItem, param_error, position_error

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["BUILDERS", "MAX_ITEMS", "MissionProtocol", "RawItem", "validate"]

MAX_ITEMS = 2000
RETRY_S = 0.5
RETRIES = 5
_NAV = {m.MAV_CMD_NAV_WAYPOINT: Nav.WAYPOINT, m.MAV_CMD_NAV_TAKEOFF: Nav.TAKEOFF, m.MAV_CMD_NAV_LAND: Nav.LAND,
        m.MAV_CMD_NAV_RETURN_TO_LAUNCH: Nav.RETURN_TO_LAUNCH, m.MAV_CMD_NAV_LOITER_TIME: Nav.LOITER_TIME,
        m.MAV_CMD_NAV_DELAY: Nav.DELAY, m.MAV_CMD_DO_CHANGE_SPEED: Nav.CHANGE_SPEED}
_NAMES = {m.MAV_MISSION_TYPE_MISSION: "Mission", m.MAV_MISSION_TYPE_FENCE: "Fence", m.MAV_MISSION_TYPE_RALLY: "Rally"}


def validate(raw: RawItem, home_alt_m: float,
             to_local: Callable[[float, float], tuple[float, float]]) -> MissionItem | int:
    """The autopilot's item for ``raw``, or the MAV_MISSION_* error code that rejects it."""
    nav = _NAV.get(raw.command)
    if nav is None:
        return m.MAV_MISSION_UNSUPPORTED
    err = param_error(raw)
    if err is not None:
        return err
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
    err = position_error(raw)
    if err is not None:
        return err
    yaw = math.radians(raw.p4) if nav is not Nav.TAKEOFF and math.isfinite(raw.p4) else math.nan
    up = raw.up_m(home_alt_m)
    if nav is Nav.LAND and raw.x == 0 and raw.y == 0:
        target = None
    else:
        north, east = to_local(raw.x * 1e-7, raw.y * 1e-7)
        target = (north, east, -up)
    if nav is Nav.TAKEOFF and up < 0.5:
        return m.MAV_MISSION_INVALID_PARAM7
    return MissionItem(seq=raw.seq, nav=nav, target_ned=target, hold_s=hold, acceptance_radius_m=radius, yaw_rad=yaw)


class Builder(Protocol):
    """One upload of one mission type: item rules, a whole-list check, and installing the result."""

    def add(self, raw: RawItem) -> int | None: ...  # None, or the MAV_MISSION_* code refusing the item

    def finish(self) -> int | None: ...  # the whole list's check, once the last item is in

    def commit(self) -> None: ...  # install on the autopilot (only after every check passed)


class MissionBuilder:
    """Mission items; installs the mission and warns, as PX4's feasibility check, about waypoints outside the fence."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self._items: list[MissionItem] = []

    def add(self, raw: RawItem) -> int | None:
        item = validate(raw, self.srv.ap.home.alt_m, self.srv.ap.home.to_local)
        if isinstance(item, int):
            return item
        self._items.append(item)
        return None

    def finish(self) -> int | None:
        return None

    def commit(self) -> None:
        ap = self.srv.ap
        ap.set_mission(self._items)
        problem = mission_violation(ap.geofence, [(i.seq, i.target_ned) for i in self._items], ap.values)
        if problem is not None:
            self.srv.statustext(problem, "critical")


BUILDERS: dict[int, Callable[[VehicleServer], Builder]] = {
    m.MAV_MISSION_TYPE_MISSION: MissionBuilder, m.MAV_MISSION_TYPE_FENCE: FenceBuilder,
    m.MAV_MISSION_TYPE_RALLY: RallyBuilder,
}


@dataclass
class _Upload:
    partner: tuple[int, int]
    addr: Address
    mission_type: int
    count: int
    builder: Builder
    items: list[RawItem]
    last_request_wall_s: float
    retries: int = 0


class MissionProtocol:
    """The mission server of one vehicle: missions, fences and rally points."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.stored: dict[int, list[RawItem]] = {t: [] for t in BUILDERS}  # as uploaded, per mission type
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

    def _known_type(self, msg: m.MAVLink_message, addr: Address) -> int | None:
        """The message's mission type, or None after answering MAV_MISSION_UNSUPPORTED."""
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type not in BUILDERS:
            self._ack(msg, addr, m.MAV_MISSION_UNSUPPORTED, mission_type)
            return None
        return int(mission_type)

    def _request(self, up: _Upload, seq: int) -> None:
        self.srv.send(self.srv.link.encoder.mission_request_int_encode(
            up.partner[0], up.partner[1], seq, up.mission_type), up.addr)
        up.last_request_wall_s = self.srv.clock.wall_s()

    def _commit(self, mission_type: int, builder: Builder, raw: list[RawItem]) -> None:
        self.stored[mission_type] = list(raw)
        builder.commit()

    def _clear(self, mission_type: int) -> None:
        if self.upload is not None and self.upload.mission_type == mission_type:
            self.upload = None
        self._commit(mission_type, BUILDERS[mission_type](self.srv), [])

    # ------------------------------------------------------------------ upload
    def on_count(self, msg: m.MAVLink_message, addr: Address) -> None:
        mission_type = self._known_type(msg, addr)
        if mission_type is None:
            return
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        up = self.upload
        if up is not None and (up.partner, up.mission_type) != (partner, mission_type):
            self._ack(msg, addr, m.MAV_MISSION_ERROR, mission_type)  # busy with another upload (PX4)
            return
        if msg.count > MAX_ITEMS:
            self._ack(msg, addr, m.MAV_MISSION_NO_SPACE, mission_type)
            return
        if msg.count == 0:
            self._clear(mission_type)
            self._ack(msg, addr, m.MAV_MISSION_ACCEPTED, mission_type)
            return
        self.upload = _Upload(partner, addr, mission_type, msg.count, BUILDERS[mission_type](self.srv), [], 0.0)
        self._request(self.upload, 0)

    def on_item(self, msg: m.MAVLink_message, addr: Address) -> None:
        up = self.upload
        if up is None or (msg.get_srcSystem(), msg.get_srcComponent()) != up.partner:
            return  # not in an upload with this sender: nothing to do (PX4 ignores it too)
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type != up.mission_type:
            self.upload = None  # an item of another type: the upload ends, the old list stays
            self._ack(msg, addr, m.MAV_MISSION_ERROR, up.mission_type)
            return
        expected = len(up.items)
        if msg.seq != expected:
            self._request(up, expected)  # duplicate or out of order: ask again for the one we need
            return
        raw = RawItem.from_msg(msg)
        code = up.builder.add(raw)
        if code is None and len(up.items) + 1 == up.count:
            code = up.builder.finish()
        name = _NAMES[up.mission_type]
        if code is not None:
            self.upload = None
            self._ack(msg, addr, code, up.mission_type)
            self.srv.statustext(f"{name} rejected: item {raw.seq} (command {raw.command}) error {code}", "warning")
            return
        up.items.append(raw)
        up.retries = 0
        if len(up.items) < up.count:
            self._request(up, len(up.items))
            return
        self.upload = None
        self._commit(up.mission_type, up.builder, up.items)
        self._ack(msg, addr, m.MAV_MISSION_ACCEPTED, up.mission_type)
        self.srv.statustext(f"{name} accepted: {len(up.items)} items")

    def tick(self, wall_s: float) -> None:
        """Resend the pending request; give up after RETRIES, keeping the old list."""
        up = self.upload
        if up is None or wall_s - up.last_request_wall_s < RETRY_S:
            return
        if up.retries >= RETRIES:
            self.upload = None
            self.srv.send(self.srv.link.encoder.mission_ack_encode(
                up.partner[0], up.partner[1], m.MAV_MISSION_OPERATION_CANCELLED, up.mission_type), up.addr)
            self.srv.statustext(f"{_NAMES[up.mission_type]} upload timed out; previous one kept", "warning")
            return
        up.retries += 1
        self._request(up, len(up.items))

    # ------------------------------------------------------------------ download, clear, current
    def on_request_list(self, msg: m.MAVLink_message, addr: Address) -> None:
        mission_type = self._known_type(msg, addr)
        if mission_type is None:
            return
        self.srv.send(self.srv.link.encoder.mission_count_encode(
            msg.get_srcSystem(), msg.get_srcComponent(), len(self.stored[mission_type]), mission_type), addr)

    def on_request(self, msg: m.MAVLink_message, addr: Address) -> None:
        mission_type = self._known_type(msg, addr)
        if mission_type is None:
            return
        items = self.stored[mission_type]
        if not 0 <= msg.seq < len(items):
            self._ack(msg, addr, m.MAV_MISSION_INVALID_SEQUENCE, mission_type)
            return
        r = items[msg.seq]
        enc = self.srv.link.encoder
        sysid, compid = msg.get_srcSystem(), msg.get_srcComponent()
        if msg.get_type() == "MISSION_REQUEST":
            out = enc.mission_item_encode(sysid, compid, r.seq, r.frame, r.command, r.current, r.autocontinue,
                                          r.p1, r.p2, r.p3, r.p4, r.x * 1e-7, r.y * 1e-7, r.z, mission_type)
        else:
            out = enc.mission_item_int_encode(sysid, compid, r.seq, r.frame, r.command, r.current, r.autocontinue,
                                              r.p1, r.p2, r.p3, r.p4, r.x, r.y, r.z, mission_type)
        self.srv.send(out, addr)

    def on_ack(self, msg: m.MAVLink_message, addr: Address) -> None:
        """The GCS's ACK that ends a download; nothing to do."""

    def on_clear(self, msg: m.MAVLink_message, addr: Address) -> None:
        mission_type = getattr(msg, "mission_type", 0)
        if mission_type == m.MAV_MISSION_TYPE_ALL:
            for t in BUILDERS:
                self._clear(t)
        elif self._known_type(msg, addr) is None:
            return
        else:
            self._clear(mission_type)
        self._ack(msg, addr, m.MAV_MISSION_ACCEPTED, mission_type)

    def on_set_current(self, msg: m.MAVLink_message, addr: Address) -> None:
        out = self.srv.set_mission_current(msg.seq)
        if not out.ok:
            self._ack(msg, addr, m.MAV_MISSION_INVALID_SEQUENCE)
