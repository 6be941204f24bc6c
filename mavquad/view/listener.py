"""The live source: a pymavlink connection read by a background thread into the fleet.

The view is a ground station of its own (system 255, component 190, MAVLink 2): it sends only
the mission-protocol requests of :mod:`mavquad.view.mission_sync`, each to the address the target
vehicle was heard from, so several vehicles on one ``udpin`` port are each asked on their own.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from mavquad.view.mission_sync import Request
from mavquad.view.source import LiveSource

__all__ = ["MavlinkSource"]

SOURCE_SYSTEM, SOURCE_COMPONENT = 255, 190  # a ground station (MAV_COMP_ID_MISSIONPLANNER)
POLL_S = 0.05
MISSION_ACCEPTED = int(mavutil.mavlink.MAV_MISSION_ACCEPTED)


class MavlinkSource(LiveSource):
    """Any MAVLink vehicle(s) at a pymavlink address (see :func:`mavquad.view.address.to_pymavlink`)."""

    kind = "mavlink"

    def __init__(self, address: str) -> None:
        self.address = address
        self.conn = mavutil.mavlink_connection(address, source_system=SOURCE_SYSTEM,
                                               source_component=SOURCE_COMPONENT, dialect="common")
        self._peers: dict[int, object] = {}  # sysid -> the address it was last heard from (UDP)
        super().__init__("mavquad-view-mavlink")

    def status(self) -> dict[str, object]:
        return {"source": "mavlink", "address": self.address}

    def close(self) -> None:
        super().close()
        self.conn.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self.conn.recv_match(blocking=True, timeout=POLL_S)
            now = self.now()
            with self.lock:
                while msg is not None:
                    if msg.get_type() != "BAD_DATA":
                        if hasattr(self.conn, "last_address"):
                            self._peers[msg.get_srcSystem()] = self.conn.last_address
                        self.applier.apply(msg, now)
                    msg = self.conn.recv_match(blocking=False)
                for sysid, sync in self.applier.syncs.items():
                    request = sync.next_request(now)
                    if request is not None:
                        self.applier.requests.append((sysid, self.fleet.vehicles[sysid].compid, request))
                pending, self.applier.requests = self.applier.requests, []
            for sysid, compid, request in pending:
                self._send(sysid, compid, request)

    def _send(self, sysid: int, compid: int, request: Request) -> None:
        peer = self._peers.get(sysid)
        if peer is not None:
            self.conn.last_address = peer  # pymavlink's UDP link answers the last sender; aim it at this vehicle
        mav = self.conn.mav
        try:
            if request.kind == "list":
                mav.mission_request_list_send(sysid, compid, request.mission_type)
            elif request.kind == "item":
                mav.mission_request_int_send(sysid, compid, request.seq, request.mission_type)
            else:
                mav.mission_ack_send(sysid, compid, MISSION_ACCEPTED, request.mission_type)
        except OSError:  # the vehicle's address went away: the next heartbeat brings it back
            pass

