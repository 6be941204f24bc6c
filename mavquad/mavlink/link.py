"""The vehicle's one UDP socket: MAVLink 2 codec, peers, inbound filtering, tlog.

Every datagram is parsed on its own (a truncated or corrupted one cannot poison the next).
What is not a valid MAVLink 2 message addressed to us is counted and dropped: bad CRC or
framing, MAVLink 1 frames, messages targeted at another system and, with a signing key, frames not
correctly signed with it (``signing.py``). Peers are the ``--out``
addresses plus every address that sent a valid message (MAVSDK ``udpout://``, MAVProxy, a second
GCS); a learned peer silent for ``PEER_TIMEOUT_S`` of wall time is dropped. Outbound messages are
packed once (``fastpack``: pymavlink's bytes and sequence numbers, without its per-message Python)
and sent to every peer. The pymavlink encoder builds the messages and keeps the sequence number
and the signing state; it never writes a frame itself.
"""

from __future__ import annotations

import contextlib
import select
import socket
import struct
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from pymavlink.dialects.v20 import common as mavlink2

from mavquad.mavlink import fastpack
from mavquad.mavlink.signing import REJECTED_REASON, Signing, SigningParser

__all__ = ["Address", "Handler", "Inbound", "MavLink", "mavlink2"]

Address = tuple[str, int]
Handler = Callable[[mavlink2.MAVLink_message, Address], None]  # what a service registers per message type
PEER_TIMEOUT_S = 10.0
MAX_DATAGRAMS_PER_POLL = 2000
_TLOG_TIME = struct.Struct(">Q")  # a tlog record: wall time in µs since the Unix epoch, then the frame


@dataclass(frozen=True, slots=True)
class Inbound:
    """A decoded message and who sent it."""

    msg: mavlink2.MAVLink_message
    addr: Address


@dataclass
class MavLink:
    """A bound UDP socket speaking MAVLink 2 as (sysid, compid)."""

    port: int
    outs: list[Address]
    sysid: int = 1
    compid: int = 1
    bind_host: str = "127.0.0.1"
    tlog: Path | None = None
    stats: Counter[str] = field(default_factory=Counter)
    signing_key: bytes | None = None  # MAVLink 2 signing from the start (else off until SETUP_SIGNING)

    def __post_init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((self.bind_host, self.port))
        self.sock.setblocking(False)
        self.port = self.sock.getsockname()[1]
        self.encoder = mavlink2.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)  # fastpack sends
        self._parser = SigningParser(None, srcSystem=self.sysid, srcComponent=self.compid)
        self._parser.robust_parsing = True
        self.signing = Signing(self.encoder, self._parser, self.stats)
        if self.signing_key is not None:
            self.signing.enable(self.signing_key)
        self._learned: dict[Address, float] = {}
        self._peers: list[Address] | None = None
        self._tlog: BinaryIO | None = self.tlog.open("ab") if self.tlog is not None else None

    # ------------------------------------------------------------------ peers
    @property
    def peers(self) -> list[Address]:
        """The ``--out`` addresses and every learned one, each once (rebuilt only when a peer comes or goes)."""
        if self._peers is None:
            self._peers = list(dict.fromkeys([*self.outs, *self._learned]))
        return self._peers

    def prune(self, wall_s: float) -> None:
        """Forget learned peers that have been silent too long."""
        for addr, last in list(self._learned.items()):
            if wall_s - last > PEER_TIMEOUT_S and addr not in self.outs:
                del self._learned[addr]
                self._peers = None

    # ------------------------------------------------------------------ sending
    def send(self, msg: mavlink2.MAVLink_message, to: Address | None = None, wall_unix_s: float = 0.0) -> None:
        """Pack ``msg`` once (signed, with a key) and send it to ``to`` or to every peer."""
        if self.signing.active:
            self.signing.stamp(wall_unix_s)
        frame = fastpack.frame(msg, self.encoder)
        self.stats["tx"] += 1
        sendto = self.sock.sendto
        for addr in self.peers if to is None else (to,):
            try:
                sendto(frame, addr)
            except OSError:
                self.stats["tx_error"] += 1
        if self._tlog is not None:
            self._log(frame, wall_unix_s)

    def _log(self, frame: bytes, wall_unix_s: float) -> None:
        if self._tlog is not None:
            self._tlog.write(_TLOG_TIME.pack(int(wall_unix_s * 1e6)) + frame)

    # ------------------------------------------------------------------ receiving
    def _reset_parser(self) -> None:
        p = self._parser
        p.buf = bytearray()
        p.buf_index = 0
        p.expected_length = mavlink2.HEADER_LEN_V1 + 2
        p.have_prefix_error = False

    def poll(self, wall_s: float, wall_unix_s: float = 0.0) -> list[Inbound]:
        """Drain the socket; valid MAVLink 2 messages for us (or broadcast), oldest first."""
        out: list[Inbound] = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                self.stats["rx_error"] += 1
                continue
            self.stats["rx_datagrams"] += 1
            self._reset_parser()
            try:
                msgs = self._parser.parse_buffer(data) or []
            except Exception:  # pymavlink raises assorted errors on malformed input
                self.stats["rx_malformed"] += 1
                continue
            for msg in msgs:
                if self._accept(msg):
                    if addr not in self._learned:
                        self._peers = None
                    self._learned[addr] = wall_s
                    self._log(bytes(msg.get_msgbuf()), wall_unix_s)
                    out.append(Inbound(msg, addr))
        return out

    def _accept(self, msg: mavlink2.MAVLink_message) -> bool:
        if msg.get_type() == "BAD_DATA":
            if not (self.signing.active and msg.reason == REJECTED_REASON):  # the signing policy counted those
                self.stats["rx_bad_data"] += 1
            return False
        buf = msg.get_msgbuf()
        if not buf or buf[0] != mavlink2.PROTOCOL_MARKER_V2:
            self.stats["rx_mavlink1"] += 1
            return False
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid:
            self.stats["rx_own_echo"] += 1
            return False
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.sysid):
            self.stats["rx_other_system"] += 1
            return False
        self.stats["rx_ok"] += 1
        return True

    def wait(self, timeout_s: float) -> None:
        """Block until a datagram arrives or ``timeout_s`` passes."""
        with contextlib.suppress(OSError, ValueError):  # closed under us (shutdown)
            select.select([self.sock], [], [], timeout_s)

    def close(self) -> None:
        self.sock.close()
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
