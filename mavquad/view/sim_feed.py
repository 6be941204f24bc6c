"""``mavquad sim --view``: the simulation itself as the view's source, sampled by a thread of the view.

Each sample builds every vehicle's own telemetry messages from its autopilot (the builders of
:mod:`mavquad.mavlink.telemetry`, packed by an encoder of the view's, never the link's) and applies
them as the live view would, then adds what only the simulator knows: the mission as the
autopilot holds it (local NED, no download), the fence and rally points as the vehicle's mission
server stores them, the signed rotor speeds, the model and airframe, the wind, and, when the
vehicle flies on its estimate (noisy sensors), the true state and the estimate's error. A fleet
(``sim --count N``) is N servers, each its own system id (so its own colour) and HOME_POSITION (so
the page places it by its home, as for any MAVLink fleet). The vehicle loop does no work for the
view: the sampler reads the autopilots between their ticks (reads only; a sample may mix two
adjacent ticks, which a picture does not show).
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Sequence

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from mavquad.autopilot.mission import MissionItem
from mavquad.mavlink import telemetry
from mavquad.mavlink.mission import MissionProtocol
from mavquad.mavlink.mission_items import RawItem
from mavquad.mavlink.server import VehicleServer
from mavquad.mavlink.units import quaternion
from mavquad.view.fleet import Item, Truth, VehicleState
from mavquad.view.mavlink_apply import MavlinkApplier, item_of
from mavquad.view.source import LiveSource
from mavquad.view.web import BIG_FLEET, BIG_FLEET_RATE_HZ, RATE_HZ

__all__ = ["SimSource", "attitude_error_deg"]

m = mavutil.mavlink
MESSAGES = (m.MAVLINK_MSG_ID_HEARTBEAT, m.MAVLINK_MSG_ID_ATTITUDE, m.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
            m.MAVLINK_MSG_ID_SYS_STATUS, m.MAVLINK_MSG_ID_GPS_RAW_INT, m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
            m.MAVLINK_MSG_ID_HOME_POSITION, m.MAVLINK_MSG_ID_MISSION_CURRENT, m.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS)
_SEVERITY = {"emergency": 0, "critical": 2, "warning": 4, "notice": 5, "info": 6}
FRAME_LOCAL_NED = 1


def _item(it: MissionItem) -> Item:
    """The autopilot's item in the view's form: local NED (frame LOCAL_NED), or no position."""
    n, e, d = it.target_ned if it.target_ned is not None else (math.nan, math.nan, math.nan)
    command = {"waypoint": 16, "takeoff": 22, "land": 21, "rtl": 20, "loiter_time": 19, "delay": 93,
               "change_speed": 178}[it.nav.value]
    return Item(it.seq, command, FRAME_LOCAL_NED, (it.hold_s, it.acceptance_radius_m, 0.0, it.yaw_rad), n, e, d)


def attitude_error_deg(a: Sequence[float], b: Sequence[float]) -> float:
    """The angle (deg) of the rotation between two attitudes given as ZYX Euler angles (rad)."""
    dot = abs(sum(p * q for p, q in zip(quaternion(*a), quaternion(*b), strict=True)))
    return math.degrees(2.0 * math.acos(min(1.0, dot)))


class _VehicleFeed:
    """One vehicle of the process: its encoder (its system id), its STATUSTEXTs and what was last taken of it."""

    def __init__(self, server: VehicleServer) -> None:
        self.server = server
        self.sysid = server.link.sysid
        self.encoder = m.MAVLink(None, srcSystem=server.link.sysid, srcComponent=server.link.compid)
        self.texts: deque[tuple[str, str]] = deque(maxlen=64)
        server.text_listeners.append(lambda text, severity: self.texts.append((text, severity)))
        self._mission: list[MissionItem] | None = None
        self._plans = next((s for s in server.services if isinstance(s, MissionProtocol)), None)
        self._stored: dict[int, list[RawItem]] = {}  # fence and rally lists already taken

    def messages(self) -> list[object]:
        """The vehicle's telemetry now, packed (the header carries the system id the applier reads)."""
        ap, enc = self.server.ap, self.encoder
        msgs = []
        for msg_id in MESSAGES:
            msg = telemetry.build(msg_id, enc, ap)
            msg.pack(enc)
            msgs.append(msg)
        return msgs

    def apply(self, applier: MavlinkApplier, msgs: list[object], now_s: float) -> None:
        """``msgs`` and what only the simulator knows into the fleet (under the source's lock)."""
        for msg in msgs:
            applier.apply(msg, now_s)
        v = applier.fleet.vehicle(self.sysid)
        while self.texts:
            text, severity = self.texts.popleft()
            v.texts.append((v.t_boot_s, _SEVERITY.get(severity, 6), text))
        ap = self.server.ap
        if ap.mission is not self._mission:  # a new list: the autopilot replaces it whole
            self._mission = ap.mission
            v.items[0] = [_item(it) for it in ap.mission]
        v.reached.update(range(ap.mission_current))  # the items before the current one are done
        for mission_type in (1, 2):  # MAV_MISSION_TYPE_FENCE, _RALLY: replaced whole on each upload
            raw = self._plans.stored.get(mission_type, []) if self._plans is not None else []
            if raw is not self._stored.get(mission_type):
                self._stored[mission_type] = raw
                v.items[mission_type] = [item_of(r.seq, r.command, r.frame, (r.p1, r.p2, r.p3, r.p4), r.x, r.y,
                                                 r.z, True) for r in raw]
        self._truth(v)
        v.extra = {"sim": True, "model": ap.model.name, "airframe": ap.model.vehicle.name,
                   "rotor_rad_s": [round(float(x), 1) for x in ap.flight.w], "t_sim_s": round(ap.t_s, 2),
                   "wind_m_s": [round(float(w), 2) for w in ap.wind_ned]}

    def _truth(self, v: VehicleState) -> None:
        """The true state beside the estimate, when the vehicle flies on an estimate (else nothing)."""
        ap = self.server.ap
        if ap.estimation is None:  # exact sensors: what it knows is the truth
            v.truth = None
            return
        est, tru = ap.x.tolist(), ap.truth.tolist()
        t = v.truth = v.truth or Truth()
        t.ned, t.attitude = (tru[0], tru[1], tru[2]), (tru[3], tru[4], tru[5])
        t.pos_err_m = math.dist(est[0:3], tru[0:3])
        t.vel_err_m_s = math.dist(est[6:9], tru[6:9])
        t.att_err_deg = attitude_error_deg(est[3:6], tru[3:6])
        t.trail.add(t.ned)


class SimSource(LiveSource):
    """The vehicles of ``servers`` (one, or all of a fleet) as a view source; ``start`` samples, ``close`` ends."""

    kind = "sim"

    def __init__(self, servers: Sequence[VehicleServer], speedup: float) -> None:
        self.servers = list(servers)
        self.speedup = speedup
        super().__init__("mavquad-view-sim")
        self.feeds = [_VehicleFeed(s) for s in self.servers]
        # a big fleet is drawn 10 times a second (web.BIG_FLEET_RATE_HZ): sampling it faster would only cost
        self.period_s = 1.0 / (BIG_FLEET_RATE_HZ if len(self.feeds) > BIG_FLEET else RATE_HZ)

    def status(self) -> dict[str, object]:
        return {"source": "sim", "speedup": self.speedup}

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self.sample()

    def sample(self) -> None:
        """One look at every autopilot, applied to the fleet."""
        batches = [feed.messages() for feed in self.feeds]  # built outside the lock: the page is not held up
        now = self.now()
        with self.lock:
            for feed, msgs in zip(self.feeds, batches, strict=True):
                feed.apply(self.applier, msgs, now)
            self.applier.syncs.clear()  # nothing to download: the mission is read from the autopilot
