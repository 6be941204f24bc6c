"""MAVLink FTP server (FILE_TRANSFER_PROTOCOL) over the read-only tree of :mod:`mavquad.mavlink.ftp_tree`.

Payload: a 12-byte little-endian header, then ``data[239]``::

    seq u16 | session u8 | opcode u8 | size u8 | req_opcode u8 | burst_complete u8 | padding u8 | offset u32

Every request gets one reply (bursts excepted): ``seq + 1``, the request's opcode in ``req_opcode``,
ACK (128) or NAK (129); a NAK's data is the MAV_FTP_ERR code, plus the errno after FailErrno. As
PX4's ``mavlink_ftp.cpp``: up to 3 sessions, each owned by the client (system, component) that
opened it; sessions idle for 30 s of wall time are closed; a request repeated byte for byte (a
retransmission: same seq) is answered from the last reply instead of being executed again
(NoSessionsAvailable excepted, so that a retry can open). Unlike PX4, a session's id is the one the
client proposed in OpenFileRO (ArduPilot's rule; MAVProxy routes replies by the id it chose, MAVSDK
always uses 0). BurstReadFile streams the file from :meth:`FtpServer.tick`, paced on wall time; a
burst ends after ``BURST_CHUNK`` bytes (``burst_complete`` set on its last packet) or at the end of
the file with NAK(EOF), ``burst_complete`` set. Everything that would write is FileProtected.
"""

from __future__ import annotations

import errno
import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING

from mavquad.mavlink.ftp_tree import Entry, FtpError, Source, Tree, crc32
from mavquad.mavlink.link import Address
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.param_formats import vehicle_params

if TYPE_CHECKING:
    from collections.abc import Callable

    from mavquad.mavlink.server import Handler, VehicleServer

__all__ = ["FtpServer", "Request"]

HEADER = struct.Struct("<HBBBBBBI")
PAYLOAD_LEN = 251
DATA_LEN = PAYLOAD_LEN - HEADER.size  # 239
ACK, NAK = m.MAV_FTP_OPCODE_ACK, m.MAV_FTP_OPCODE_NAK
OP_LIST_WITH_TIME = 16  # ListDirectoryWithTime (PX4, ArduPilot, MAVProxy; not in pymavlink 2.4.50's enum)
MAX_SESSIONS = 3  # PX4's kMaxSessions
SESSION_IDLE_S = 30.0  # wall time without a request before every session is closed (PX4)
BURST_CHUNK = 35_000  # bytes per burst before burst_complete (PX4's empirical chunk)
BURST_PACKETS_PER_S = 4000.0  # ~1 MB/s of wall time
BURST_PACKETS_MAX = 32  # per tick, and the credit an idle link can bank
CACHE_MAX = 16  # remembered last replies, one per (client, session byte)
WRITE_OPS = (m.MAV_FTP_OPCODE_CREATEFILE, m.MAV_FTP_OPCODE_REMOVEFILE, m.MAV_FTP_OPCODE_CREATEDIRECTORY,
             m.MAV_FTP_OPCODE_REMOVEDIRECTORY, m.MAV_FTP_OPCODE_OPENFILEWO, m.MAV_FTP_OPCODE_TRUNCATEFILE)

Client = tuple[int, int]  # (system id, component id)
SessionKey = tuple[int, int, int]  # (system id, component id, session id)


@dataclass(frozen=True, slots=True)
class Request:
    """A decoded FTP payload; ``data`` is the ``size`` bytes the header announces (at most DATA_LEN)."""

    seq: int
    session: int
    opcode: int
    size: int
    offset: int
    data: bytes
    raw: bytes  # header and data: what a retransmission repeats

    @classmethod
    def parse(cls, payload: bytes) -> Request:
        """Always succeeds: a short payload is zero-filled as MAVLink 2 trims trailing zeros."""
        payload = payload[:PAYLOAD_LEN].ljust(PAYLOAD_LEN, b"\0")
        seq, session, opcode, size, _req, _burst, _pad, offset = HEADER.unpack_from(payload)
        n = min(size, DATA_LEN)
        return cls(seq, session, opcode, size, offset, payload[HEADER.size:HEADER.size + n],
                   payload[:HEADER.size + n])

    @property
    def path(self) -> str:
        """The data as a C string (bytes past a NUL ignored; undecodable bytes kept, they match nothing)."""
        return self.data.split(b"\0", 1)[0].decode("utf-8", "surrogateescape")


def pack(seq: int, session: int, opcode: int, req_opcode: int, offset: int, data: bytes = b"",
         burst_complete: bool = False) -> bytes:
    """A 251-byte payload."""
    head = HEADER.pack(seq & 0xFFFF, session, opcode, len(data), req_opcode, int(burst_complete), 0, offset)
    return (head + data).ljust(PAYLOAD_LEN, b"\0")


def nak_data(exc: FtpError) -> bytes:
    return bytes([exc.code, exc.errno_ & 0xFF]) if exc.code == m.MAV_FTP_ERR_FAILERRNO else bytes([exc.code])


def list_data(entries: list[Entry], offset: int, with_time: bool) -> bytes:
    """Entries from ``offset`` as PX4 packs them (``F<name>\\t<size>``, ``D<name>``, ``S``), NUL-terminated."""
    out = bytearray()
    for e in entries[offset:]:
        if e.kind == "S":
            text = "S"
        elif with_time:
            text = f"{e.kind}{e.name}\t{e.size}\t{e.mtime}"
        else:
            text = f"F{e.name}\t{e.size}" if e.kind == "F" else f"D{e.name}"
        raw = text.encode("utf-8", "surrogateescape") + b"\0"
        if len(raw) > DATA_LEN:
            raw = b"S\0"  # an entry that can never fit a packet is skipped rather than stalling the listing
        if len(out) + len(raw) > DATA_LEN:
            break
        out += raw
    return bytes(out)


@dataclass(slots=True)
class _Session:
    source: Source
    addr: Address
    streaming: bool = False
    stream_offset: int = 0
    stream_seq: int = 0
    stream_size: int = DATA_LEN
    stream_sent: int = 0


class FtpServer:
    """FILE_TRANSFER_PROTOCOL against :class:`Tree` (flight logs, parameters)."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.tree = Tree(lambda: srv.log_dir, lambda: vehicle_params(srv.ap.values))
        self.sessions: dict[SessionKey, _Session] = {}
        self._cache: dict[SessionKey, tuple[bytes, bytes]] = {}  # (request, reply)
        self._last_request = 0.0
        self._last_tick = 0.0
        self._credit = 0.0
        self.handlers: dict[str, Handler] = {"FILE_TRANSFER_PROTOCOL": self.on_message}
        self._ops: dict[int, Callable[[Request, Client, Address], bytes | None]] = {
            m.MAV_FTP_OPCODE_NONE: lambda r, c, a: self._ack(r),
            m.MAV_FTP_OPCODE_TERMINATESESSION: self._terminate,
            m.MAV_FTP_OPCODE_RESETSESSION: self._reset,
            m.MAV_FTP_OPCODE_LISTDIRECTORY: self._list,
            OP_LIST_WITH_TIME: self._list,
            m.MAV_FTP_OPCODE_OPENFILERO: self._open,
            m.MAV_FTP_OPCODE_READFILE: self._read,
            m.MAV_FTP_OPCODE_BURSTREADFILE: self._burst,
            m.MAV_FTP_OPCODE_CALCFILECRC: self._crc,
            m.MAV_FTP_OPCODE_WRITEFILE: self._write,
            m.MAV_FTP_OPCODE_RENAME: self._rename,
            **{op: self._protected for op in WRITE_OPS},
        }

    # ---------------------------------------------------------------- receiving
    def on_message(self, msg: m.MAVLink_message, addr: Address) -> None:
        if msg.target_component not in (0, self.srv.link.compid):
            return
        req = Request.parse(bytes(msg.payload))
        client = (msg.get_srcSystem(), msg.get_srcComponent())
        self._last_request = self.srv.clock.wall_s()
        key = (*client, req.session)
        cached = self._cache.get(key)
        if cached is not None and cached[0] == req.raw:
            self._send(cached[1], client, addr)
            return
        cacheable = True
        try:
            if req.size > DATA_LEN:
                raise FtpError(m.MAV_FTP_ERR_INVALIDDATASIZE)
            op = self._ops.get(req.opcode)
            if op is None:
                raise FtpError(m.MAV_FTP_ERR_UNKNOWNCOMMAND)
            reply = op(req, client, addr)
        except FtpError as exc:
            reply = pack(req.seq + 1, req.session, NAK, req.opcode, req.offset, nak_data(exc))
            cacheable = exc.code != m.MAV_FTP_ERR_NOSESSIONSAVAILABLE  # a retry must be able to open
        if reply is None:  # a burst: its packets come from tick()
            return
        if cacheable:
            self._remember(key, req.raw, reply)
        self._send(reply, client, addr)

    def _remember(self, key: SessionKey, request: bytes, reply: bytes) -> None:
        self._cache.pop(key, None)
        if len(self._cache) >= CACHE_MAX:
            del self._cache[next(iter(self._cache))]
        self._cache[key] = (request, reply)

    def _send(self, payload: bytes, client: Client, addr: Address) -> None:
        self.srv.send(self.srv.link.encoder.file_transfer_protocol_encode(0, client[0], client[1], payload), addr)

    @staticmethod
    def _ack(req: Request, data: bytes = b"") -> bytes:
        return pack(req.seq + 1, req.session, ACK, req.opcode, req.offset, data)

    def _session(self, req: Request, client: Client) -> _Session:
        session = self.sessions.get((*client, req.session))
        if session is None:
            raise FtpError(m.MAV_FTP_ERR_INVALIDSESSION)
        return session

    def _close(self, key: SessionKey) -> None:
        """Close a session and forget its last reply (a retransmitted open must not find it open)."""
        self.sessions.pop(key).source.close()
        self._cache.pop(key, None)

    # ---------------------------------------------------------------- opcodes
    def _terminate(self, req: Request, client: Client, addr: Address) -> bytes:
        self._session(req, client)
        self._close((*client, req.session))
        return self._ack(req)

    def _reset(self, req: Request, client: Client, addr: Address) -> bytes:
        for key in list(self.sessions):  # every client's, as the protocol says
            self._close(key)
        return self._ack(req)

    def _list(self, req: Request, client: Client, addr: Address) -> bytes:
        data = list_data(self.tree.list(req.path), req.offset, req.opcode == OP_LIST_WITH_TIME)
        if not data:
            raise FtpError(m.MAV_FTP_ERR_EOF)
        return self._ack(req, data)

    def _open(self, req: Request, client: Client, addr: Address) -> bytes:
        key = (*client, req.session)
        if key in self.sessions:  # the client reopens an id it never terminated: it has lost that session
            self._close(key)
        if len(self.sessions) >= MAX_SESSIONS:
            raise FtpError(m.MAV_FTP_ERR_NOSESSIONSAVAILABLE)
        source = self.tree.open(req.path)
        self.sessions[key] = _Session(source, addr)
        return self._ack(req, struct.pack("<I", source.size))

    def _read(self, req: Request, client: Client, addr: Address) -> bytes:
        session = self._session(req, client)
        session.addr = addr
        if req.size == 0:
            raise FtpError(m.MAV_FTP_ERR_INVALIDDATASIZE)
        if req.offset >= session.source.size:
            raise FtpError(m.MAV_FTP_ERR_EOF)
        return self._ack(req, self._read_source(session, req.offset, req.size))

    @staticmethod
    def _read_source(session: _Session, offset: int, count: int) -> bytes:
        try:
            return session.source.read(offset, count)
        except OSError as exc:
            raise FtpError(m.MAV_FTP_ERR_FAILERRNO, exc.errno or errno.EIO) from None

    def _burst(self, req: Request, client: Client, addr: Address) -> None:
        session = self._session(req, client)
        if not any(s.streaming for s in self.sessions.values()):
            self._credit = max(self._credit, 1.0)  # the first packet of a burst on an idle link goes at once
        session.addr = addr
        session.streaming = True
        session.stream_offset = req.offset
        session.stream_seq = req.seq + 1
        session.stream_size = req.size or DATA_LEN  # 0: as much as fits (PX4, ArduPilot)
        session.stream_sent = 0

    def _crc(self, req: Request, client: Client, addr: Address) -> bytes:
        source = self.tree.open(req.path)
        try:
            value = crc32(source)
        except OSError as exc:
            raise FtpError(m.MAV_FTP_ERR_FAILERRNO, exc.errno or errno.EIO) from None
        finally:
            source.close()
        return self._ack(req, struct.pack("<I", value))

    def _write(self, req: Request, client: Client, addr: Address) -> bytes:
        self._session(req, client)  # no session: InvalidSession, as PX4; an open one is read-only
        raise FtpError(m.MAV_FTP_ERR_FILEPROTECTED)

    def _rename(self, req: Request, client: Client, addr: Address) -> bytes:
        if len(req.data.rstrip(b"\0").split(b"\0")) < 2:
            raise FtpError(m.MAV_FTP_ERR_FAILERRNO, errno.EINVAL)  # no new path (PX4)
        raise FtpError(m.MAV_FTP_ERR_FILEPROTECTED)

    def _protected(self, req: Request, client: Client, addr: Address) -> bytes:
        raise FtpError(m.MAV_FTP_ERR_FILEPROTECTED)

    # ---------------------------------------------------------------- bursts and timeouts
    def tick(self, wall_s: float) -> None:
        """Idle sessions out; burst packets as the wall-time credit allows."""
        elapsed, self._last_tick = wall_s - self._last_tick, wall_s
        if not self.sessions:
            return
        if wall_s - self._last_request > SESSION_IDLE_S:
            for key in list(self.sessions):
                self._close(key)
            self._cache.clear()
            return
        streams = [(key, s) for key, s in self.sessions.items() if s.streaming]
        if not streams:
            return
        self._credit = min(BURST_PACKETS_MAX, self._credit + elapsed * BURST_PACKETS_PER_S)
        while self._credit >= 1.0 and streams:
            for key, session in list(streams):
                self._credit -= 1.0
                self._burst_packet(key, session)
                self._last_request = wall_s  # a running burst is activity
                if not session.streaming:
                    streams.remove((key, session))
                if self._credit < 1.0:
                    break

    def _burst_packet(self, key: SessionKey, s: _Session) -> None:
        client = (key[0], key[1])
        offset, seq = s.stream_offset, s.stream_seq
        s.stream_seq = (s.stream_seq + 1) & 0xFFFF
        try:
            if offset >= s.source.size:
                raise FtpError(m.MAV_FTP_ERR_EOF)
            data = self._read_source(s, offset, s.stream_size)
        except FtpError as exc:
            s.streaming = False
            self._send(pack(seq, key[2], NAK, m.MAV_FTP_OPCODE_BURSTREADFILE, offset, nak_data(exc), True),
                       client, s.addr)
            return
        s.stream_offset += len(data)
        s.stream_sent += len(data)
        done = s.stream_sent >= BURST_CHUNK
        s.streaming = not done
        self._send(pack(seq, key[2], ACK, m.MAV_FTP_OPCODE_BURSTREADFILE, offset, data, done), client, s.addr)
