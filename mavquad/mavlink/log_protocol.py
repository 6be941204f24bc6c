"""The MAVLink log protocol (LOG_REQUEST_LIST / LOG_ENTRY / LOG_REQUEST_DATA / LOG_DATA / LOG_ERASE /
LOG_REQUEST_END) over the flight logs in a :class:`LogStore`, answered as PX4's ``MavlinkLogHandler`` does.

- LOG_REQUEST_LIST(start, end) lists the finished logs oldest first, ids 0..n-1, clamping ``start``
  and ``end`` to the last id; ``last_log_num`` is the last id listed. With no logs it answers one
  LOG_ENTRY with id 0 and ``num_logs`` 0.
- LOG_REQUEST_DATA(id, ofs, count) streams LOG_DATA of 90 bytes from ``ofs`` (``count`` 0xFFFFFFFF: to
  the end); a new request replaces the one in progress. An offset at or past the end (or count 0)
  gets one LOG_DATA with ``count`` 0; an id that is not listed gets no answer (PX4 ignores it).
- LOG_ERASE deletes every finished log; LOG_REQUEST_END stops listing and sending.

Entries and data are paced from :meth:`LogProtocol.tick` on wall time: at most ``BURST`` messages
per loop iteration and ``RATE_HZ`` per second, so a client's UDP buffer does not overflow.
"""

from __future__ import annotations

import calendar
import logging
import time
from collections import deque
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

from mavquad.mavlink.link import Address
from mavquad.mavlink.link import mavlink2 as m

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["BURST", "CHUNK", "RATE_HZ", "LogEntry", "LogProtocol", "LogStore"]

log = logging.getLogger("mavquad.vehicle")

CHUNK = 90  # LOG_DATA.data
TO_THE_END = 0xFFFFFFFF
MAX_ENTRIES = 0xFFFF  # ids are uint16
BURST = 128  # messages per loop iteration (a client's default 208 KB UDP buffer holds about 200)
RATE_HZ = 40_000.0  # messages per wall second, about 3.6 MB/s of log data
_DATE, _TIME = "%Y-%m-%d", "%H_%M_%S"


@dataclass(frozen=True, slots=True)
class LogEntry:
    """A finished log: its file, size (bytes) and start time (Unix s, UTC, from its name)."""

    path: Path
    size: int
    time_utc: int


class LogStore:
    """The log directory in PX4's layout, ``<root>/<YYYY-MM-DD>/<HH_MM_SS>.ulg`` in UTC.

    ``active`` is the log being written; it is not listed, served or erased until it is closed.
    """

    def __init__(self, root: Path) -> None:
        self.root = root
        self.active: Path | None = None

    def new_path(self, unix_s: float) -> Path:
        """A new file name for a log starting at ``unix_s``; its date folder is created."""
        when = time.gmtime(unix_s)
        folder = self.root / time.strftime(_DATE, when)
        folder.mkdir(parents=True, exist_ok=True)
        stem = time.strftime(_TIME, when)
        path, n = folder / f"{stem}.ulg", 0
        while path.exists():  # two flights within one second
            n += 1
            path = folder / f"{stem}_{n}.ulg"
        return path

    def finished(self) -> list[LogEntry]:
        """The finished logs, oldest first (names sort by date and time)."""
        paths = sorted((p for p in self.root.glob("*/*.ulg") if p != self.active),
                       key=lambda p: (p.parent.name, p.name))
        entries = []
        for p in paths[:MAX_ENTRIES]:
            try:
                stat = p.stat()
            except OSError:  # erased under us
                continue
            entries.append(LogEntry(p, stat.st_size, _time_utc(p, stat.st_mtime)))
        return entries

    def erase(self) -> int:
        """Delete every finished log and the date folders left empty; the number deleted."""
        n = 0
        if not self.root.is_dir():
            return n
        for entry in self.finished():
            try:
                entry.path.unlink()
                n += 1
            except OSError as exc:
                log.warning("cannot erase %s: %s", entry.path, exc)
        for folder in self.root.iterdir():
            if folder.is_dir() and not any(folder.iterdir()):
                folder.rmdir()
        return n


def _time_utc(path: Path, mtime: float) -> int:
    """Start time from ``<date>/<time>[_n].ulg``; the file's mtime if the name says otherwise (PX4 uses mtime)."""
    try:
        when = time.strptime(f"{path.parent.name} {path.stem[:8]}", f"{_DATE} {_TIME}")
    except ValueError:
        return int(mtime)
    return calendar.timegm(when)


@dataclass
class _Transfer:
    """LOG_DATA still to send: [ofs, end) of one log, to one client."""

    log_id: int
    file: BinaryIO
    ofs: int
    end: int
    to: Address


class LogProtocol:
    """The LOG_* messages; ``store`` None (logging off) has no logs."""

    def __init__(self, srv: VehicleServer, store: LogStore | None) -> None:
        self.srv = srv
        self.store = store
        self.handlers = {"LOG_REQUEST_LIST": self.on_list, "LOG_REQUEST_DATA": self.on_data,
                         "LOG_ERASE": self.on_erase, "LOG_REQUEST_END": self.on_end}
        self._entries: list[LogEntry] | None = None  # the last listing: ids index it
        self._listing: deque[int] = deque()
        self._list_last = 0
        self._list_to: Address | None = None
        self._transfer: _Transfer | None = None
        self._tokens = float(BURST)
        self._wall = 0.0

    def _for_us(self, msg: m.MAVLink_message) -> bool:
        return bool(msg.target_component in (0, self.srv.link.compid))

    def _scan(self) -> list[LogEntry]:
        self._entries = self.store.finished() if self.store is not None else []
        return self._entries

    def _stop(self) -> None:
        self._listing.clear()
        if self._transfer is not None:
            self._transfer.file.close()
            self._transfer = None

    # ------------------------------------------------------------------ handlers
    def on_list(self, msg: m.MAVLink_message, addr: Address) -> None:
        if not self._for_us(msg):
            return
        self._stop()
        entries = self._scan()
        self._list_to = addr
        if not entries:
            self._listing.append(-1)  # "no logs": one entry, id 0, num_logs 0
            return
        first, last = min(msg.start, len(entries) - 1), min(msg.end, len(entries) - 1)
        self._listing.extend(range(first, last + 1))  # empty if start > end: nothing to list
        self._list_last = last

    def on_data(self, msg: m.MAVLink_message, addr: Address) -> None:
        if not self._for_us(msg):
            return
        entries = self._entries if self._entries is not None else self._scan()
        if msg.id >= len(entries):
            log.info("LOG_REQUEST_DATA for log %d: only %d listed", msg.id, len(entries))
            return
        entry = entries[msg.id]
        if self._transfer is not None and self._transfer.log_id == msg.id:
            file = self._transfer.file  # same log: keep it open
            self._transfer = None
        else:
            self._stop()
            try:
                file = entry.path.open("rb")
            except OSError as exc:
                log.warning("cannot open log %s: %s", entry.path, exc)
                return
        self._listing.clear()
        end = entry.size if msg.count == TO_THE_END else min(entry.size, msg.ofs + msg.count)
        file.seek(min(msg.ofs, entry.size))
        self._transfer = _Transfer(msg.id, file, msg.ofs, max(end, msg.ofs), addr)

    def on_erase(self, msg: m.MAVLink_message, addr: Address) -> None:
        if not self._for_us(msg):
            return
        self._stop()
        self._entries = None
        if self.store is not None:
            log.info("LOG_ERASE: %d logs deleted", self.store.erase())

    def on_end(self, msg: m.MAVLink_message, addr: Address) -> None:
        if self._for_us(msg):
            self._stop()
            self._entries = None

    # ------------------------------------------------------------------ pacing
    def tick(self, wall_s: float) -> None:
        """Send what is due: LOG_ENTRY first, then LOG_DATA, within the burst and rate budget."""
        if not self._listing and self._transfer is None:
            self._wall = wall_s
            self._tokens = float(BURST)
            return
        self._tokens = min(float(BURST), self._tokens + (wall_s - self._wall) * RATE_HZ)
        self._wall = wall_s
        while self._tokens >= 1.0 and self._listing:
            self._send_entry(self._listing.popleft())
            self._tokens -= 1.0
        while self._tokens >= 1.0 and self._transfer is not None:
            self._send_data(self._transfer)
            self._tokens -= 1.0

    def _send_entry(self, log_id: int) -> None:
        enc = self.srv.link.encoder
        if log_id < 0 or self._entries is None:
            msg = enc.log_entry_encode(0, 0, 0, 0, 0)
        else:
            e = self._entries[log_id]
            msg = enc.log_entry_encode(log_id, len(self._entries), self._list_last, e.time_utc, e.size)
        self.srv.send(msg, self._list_to)

    def _send_data(self, t: _Transfer) -> None:
        data = t.file.read(min(CHUNK, t.end - t.ofs)) if t.ofs < t.end else b""
        self.srv.send(self.srv.link.encoder.log_data_encode(t.log_id, t.ofs, len(data), data.ljust(CHUNK, b"\0")),
                      t.to)
        t.ofs += len(data)
        if len(data) < CHUNK or t.ofs >= t.end:
            t.file.close()
            self._transfer = None
