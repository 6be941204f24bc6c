"""The live source: a pymavlink connection read by a background thread into the fleet.

The view is a ground station of its own (system 255, component 190, MAVLink 2): it sends only
the mission-protocol requests of :mod:`mavquad.view.mission_sync`, each to the address the target
vehicle was heard from, so several vehicles on one ``udpin`` port are each asked on their own.

On a ``udpin`` port (where a fleet sends: 50 vehicles are ~4000 datagrams a second at 1x) the
thread reads the socket itself: it walks the MAVLink frames of each datagram by their headers and
hands pymavlink only the message types the view draws (about half of what a PX4 or mavquad vehicle
sends), so the rest costs no decoding. Other links (TCP, serial, ``udpout``) go through pymavlink.
"""

from __future__ import annotations

import os
import select
from typing import Any

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil

from mavquad.view.mavlink_apply import MISSION_MSGS
from mavquad.view.mission_sync import Request
from mavquad.view.source import LiveSource

__all__ = ["MavlinkSource", "wanted_frames"]

m = mavutil.mavlink
SOURCE_SYSTEM, SOURCE_COMPONENT = 255, 190  # a ground station (MAV_COMP_ID_MISSIONPLANNER)
POLL_S = 0.05
DRAIN_MAX = 512  # datagrams read in one go before the fleet is updated
MISSION_ACCEPTED = int(m.MAV_MISSION_ACCEPTED)
V1, V2, SIGNED = 0xFE, 0xFD, 0x01  # start markers; MAVLINK_IFLAG_SIGNED
Batch = list[tuple[Any, object]]  # (pymavlink message, the address it came from or None)


def wanted_frames(data: bytes, wanted: frozenset[int]) -> bytes:
    """The frames of ``data`` (one datagram) whose message id is in ``wanted``; all of it if it is not frames."""
    kept = []
    i, n = 0, len(data)
    while i < n:
        if data[i] == V2 and i + 10 <= n:
            size = 12 + data[i + 1] + (13 if data[i + 2] & SIGNED else 0)
            msgid = data[i + 7] | data[i + 8] << 8 | data[i + 9] << 16
        elif data[i] == V1 and i + 6 <= n:
            size, msgid = 8 + data[i + 1], data[i + 5]
        else:
            return data  # not a run of whole frames: pymavlink sorts it out
        if msgid in wanted:
            kept.append(data[i:i + size])
        i += size
    return kept[0] if len(kept) == 1 else b"".join(kept)


class MavlinkSource(LiveSource):
    """Any MAVLink vehicle(s) at a pymavlink address (see :func:`mavquad.view.address.to_pymavlink`)."""

    kind = "mavlink"

    def __init__(self, address: str) -> None:
        self.address = address
        self.conn = mavutil.mavlink_connection(address, source_system=SOURCE_SYSTEM,
                                               source_component=SOURCE_COMPONENT, dialect="common")
        self._peers: dict[int, object] = {}  # sysid -> the address it was last heard from (UDP)
        super().__init__("mavquad-view-mavlink")
        names = {"HEARTBEAT", *self.applier.handlers, *MISSION_MSGS}
        self._wanted = frozenset(int(getattr(m, f"MAVLINK_MSG_ID_{name}")) for name in names)
        self._udp_server = isinstance(self.conn, mavutil.mavudp) and self.conn.udp_server

    def status(self) -> dict[str, object]:
        return {"source": "mavlink", "address": self.address}

    def close(self) -> None:
        super().close()
        self.conn.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            batch = self._read_udp() if self._udp_server else self._read_link()
            now = self.now()
            with self.lock:
                for msg, addr in batch:
                    if msg.get_type() != "BAD_DATA":
                        if addr is not None:
                            self._peers[msg.get_srcSystem()] = addr
                        self.applier.apply(msg, now)
                self._plan_requests(now)
                pending, self.applier.requests = self.applier.requests, []
            for sysid, compid, request in pending:
                self._send(sysid, compid, request)

    def _read_link(self) -> Batch:
        """Whatever pymavlink has (waiting up to POLL_S for the first message)."""
        batch: Batch = []
        msg = self.conn.recv_match(blocking=True, timeout=POLL_S)
        while msg is not None:
            batch.append((msg, getattr(self.conn, "last_address", None)))
            msg = self.conn.recv_match(blocking=False)
        return batch

    def _read_udp(self) -> Batch:
        """The datagrams waiting on the udpin socket (up to POLL_S for the first), only the frames drawn decoded."""
        sock, mav = self.conn.port, self.conn.mav
        batch: Batch = []
        if not select.select([sock], [], [], POLL_S)[0]:
            return batch
        for _ in range(DRAIN_MAX):
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except ConnectionRefusedError:  # an ICMP error for something we sent: not data
                continue
            kept = wanted_frames(data, self._wanted)
            if not kept:
                continue
            try:
                msgs = mav.parse_buffer(kept) or []
            except m.MAVError:  # a damaged frame: the next datagram starts afresh
                mav.buf, mav.buf_index = bytearray(), 0
                continue
            batch.extend((msg, addr) for msg in msgs)
        return batch

    def _plan_requests(self, now: float) -> None:
        """The next mission-protocol request of each vehicle's download, queued in ``applier.requests``."""
        for sysid, sync in self.applier.syncs.items():
            request = sync.next_request(now)
            if request is not None:
                self.applier.requests.append((sysid, self.fleet.vehicles[sysid].compid, request))

    def _send(self, sysid: int, compid: int, request: Request) -> None:
        """``request`` to that vehicle only: on a udpin port to the address it was heard from (pymavlink's
        own write would go to every address that ever sent to the port)."""
        mav = self.conn.mav
        if request.kind == "list":
            msg = mav.mission_request_list_encode(sysid, compid, request.mission_type)
        elif request.kind == "item":
            msg = mav.mission_request_int_encode(sysid, compid, request.seq, request.mission_type)
        else:
            msg = mav.mission_ack_encode(sysid, compid, MISSION_ACCEPTED, request.mission_type)
        peer = self._peers.get(sysid)
        try:
            if self._udp_server and peer is not None:
                self.conn.port.sendto(msg.pack(mav), peer)
                mav.seq = (mav.seq + 1) % 256
            else:
                mav.send(msg)
        except OSError:  # the vehicle's address went away: the next heartbeat brings it back
            pass

