"""``mavquad sim --view``: the simulation itself as the view's source, sampled by a thread of the view.

Each sample builds the vehicle's own telemetry messages from the autopilot (the builders of
:mod:`mavquad.mavlink.telemetry`, packed by an encoder of the view's, never the link's) and applies
them as the live view would, then adds what only the simulator knows: the mission as the
autopilot holds it (local NED, no download), the signed rotor speeds, the model and airframe. The
vehicle loop does no work for the view: the sampler reads the autopilot between its ticks (reads
only; a sample may mix two adjacent ticks, which a picture does not show).
"""

from __future__ import annotations

import math
import os
from collections import deque

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from mavquad.autopilot.mission import MissionItem
from mavquad.mavlink import telemetry
from mavquad.mavlink.server import VehicleServer
from mavquad.view.fleet import Item
from mavquad.view.source import LiveSource

__all__ = ["SimSource"]

m = mavutil.mavlink
SAMPLE_HZ = 20.0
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


class SimSource(LiveSource):
    """The vehicle of ``server`` as a view source; ``start`` begins sampling, ``close`` ends it."""

    kind = "sim"

    def __init__(self, server: VehicleServer, speedup: float) -> None:
        self.server = server
        self.speedup = speedup
        super().__init__("mavquad-view-sim")
        self.encoder = m.MAVLink(None, srcSystem=server.link.sysid, srcComponent=server.link.compid)
        self._texts: deque[tuple[str, str]] = deque(maxlen=64)
        server.text_listeners.append(lambda text, severity: self._texts.append((text, severity)))
        self._mission: list[MissionItem] | None = None

    def status(self) -> dict[str, object]:
        return {"source": "sim", "speedup": self.speedup}

    def _run(self) -> None:
        while not self._stop.wait(1.0 / SAMPLE_HZ):
            self.sample()

    def sample(self) -> None:
        """One look at the autopilot, applied to the fleet."""
        ap = self.server.ap
        msgs = []
        for msg_id in MESSAGES:
            msg = telemetry.build(msg_id, self.encoder, ap)
            msg.pack(self.encoder)  # sets the header (system id) the applier reads
            msgs.append(msg)
        texts = []
        while self._texts:
            texts.append(self._texts.popleft())
        now = self.now()
        with self.lock:
            for msg in msgs:
                self.applier.apply(msg, now)
            v = self.fleet.vehicle(self.server.link.sysid)
            for text, severity in texts:
                v.texts.append((v.t_boot_s, _SEVERITY.get(severity, 6), text))
            if ap.mission is not self._mission:  # a new list: the autopilot replaces it whole
                self._mission = ap.mission
                v.items[0] = [_item(it) for it in ap.mission]
            self.applier.syncs.clear()  # nothing to download: the mission is read above
            w = ap.flight.w
            v.extra = {"truth": True, "model": ap.model.name, "airframe": ap.model.vehicle.name,
                       "rotor_rad_s": [round(float(x), 1) for x in w], "t_sim_s": round(ap.t_s, 2),
                       "speedup": self.speedup, "wind_m_s": [0.0, 0.0, 0.0]}
