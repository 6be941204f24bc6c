"""The read-only file tree the MAVLink FTP server shows: PX4's SD-card layout over the vehicle's own data.

::

    /fs/microsd/log/<YYYY-MM-DD>/<HH_MM_SS>.ulg   the flight logs in the server's log_dir (empty without one)
    /fs/microsd/params                            the parameters as PX4 stores them (BSON)
    @MAV_LOG[/...]                                the log directory (the MAVLink FTP specification's alias)
    @PARAM/param.pck[?withdefaults=1&start=N&count=N]   every parameter, packed (not listed, as on PX4)

Paths are resolved here, never handed to the OS as given: a ``..`` component is refused with
FileProtected (PX4's ``_validatePath``), and nothing outside the log directory can be reached (symbolic
links are listed as skipped, and none is followed out of it). Failures raise :class:`FtpError` carrying the
MAV_FTP_ERR code (and errno) the server answers with.
"""

from __future__ import annotations

import errno
import os
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO, Protocol

from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.param_formats import ParamEntry, bson_file, param_pck

__all__ = ["Entry", "FtpError", "Source", "Tree", "crc32"]

LOG = ("fs", "microsd", "log")
PARAMS = ("fs", "microsd", "params")
MAV_LOG = "@MAV_LOG"
PARAM_PCK = "@PARAM/param.pck"
_VIRTUAL_DIRS: dict[tuple[str, ...], tuple[str, ...]] = {(): ("fs",), ("fs",): ("microsd",),
                                                          ("fs", "microsd"): ("log", "params")}
CRC_CHUNK = 4096


class FtpError(Exception):
    """A refused request: ``code`` is a MAV_FTP_ERR value, ``errno_`` the errno sent after FailErrno."""

    def __init__(self, code: int, errno_: int = 0) -> None:
        super().__init__(code, errno_)
        self.code = code
        self.errno_ = errno_


@dataclass(frozen=True, slots=True)
class Entry:
    """A directory entry: kind ``F`` (file), ``D`` (directory) or ``S`` (skipped), size and mtime (Unix s)."""

    kind: str
    name: str
    size: int = 0
    mtime: int = 0


class Source(Protocol):
    """An open file: its size at opening, reads within that size."""

    size: int

    def read(self, offset: int, count: int) -> bytes: ...

    def close(self) -> None: ...


class _Snapshot:
    """A generated file, fixed when opened (a parameter change cannot splice two versions)."""

    def __init__(self, data: bytes) -> None:
        self.data = data
        self.size = len(data)

    def read(self, offset: int, count: int) -> bytes:
        return self.data[offset:offset + count]

    def close(self) -> None:
        """Nothing to release."""


class _RealFile:
    """A file of the log directory; reads stop at the size it had when opened (a log may still grow)."""

    def __init__(self, path: Path) -> None:
        self.fh: BinaryIO = path.open("rb")
        self.size = os.fstat(self.fh.fileno()).st_size

    def read(self, offset: int, count: int) -> bytes:
        self.fh.seek(offset)
        return self.fh.read(max(0, min(count, self.size - offset)))

    def close(self) -> None:
        self.fh.close()


def crc32(source: Source) -> int:
    """MAVLink FTP's CRC32 (PX4/ArduPilot ``crc32part``): reflected 0xEDB88320, seed 0, no final inversion."""
    crc = 0xFFFFFFFF  # zlib inverts on entry and exit; starting from ~0 and inverting back cancels both
    for offset in range(0, source.size, CRC_CHUNK):
        crc = zlib.crc32(source.read(offset, CRC_CHUNK), crc)
    return crc ^ 0xFFFFFFFF


def _parts(path: str) -> tuple[str, ...]:
    """Path components, ``@MAV_LOG`` expanded; FileProtected for ``..`` (relative paths are from the root)."""
    if path == MAV_LOG or path.startswith(MAV_LOG + "/"):
        path = "/".join(LOG) + path[len(MAV_LOG):]
    parts = tuple(p for p in path.split("/") if p not in ("", "."))
    if ".." in parts:
        raise FtpError(m.MAV_FTP_ERR_FILEPROTECTED)
    return parts


def _pck_query(path: str) -> tuple[int, int, bool] | None:
    """(start, count, with_defaults) for ``@PARAM/param.pck[?...]``, None for any other path."""
    base, sep, query = path.partition("?")
    if base != PARAM_PCK:
        return None
    fields = {"start": 0, "count": 0, "withdefaults": 0}
    for item in query.split("&") if sep else ():
        key, _, value = item.partition("=")
        if key in fields:
            digits = value[:len(value) - len(value.lstrip("0123456789"))] or "0"  # strtoul: leading digits
            fields[key] = int(digits)
    if fields["withdefaults"] > 1 or fields["count"] >= 0xFFFF:
        raise FtpError(m.MAV_FTP_ERR_FAILERRNO, errno.EINVAL)
    return fields["start"], fields["count"], fields["withdefaults"] == 1


class Tree:
    """The tree over a log directory and the parameters, both read when asked (they change while running)."""

    def __init__(self, log_dir: Callable[[], Path | None], params: Callable[[], Sequence[ParamEntry]]) -> None:
        self.log_dir = log_dir
        self.params = params

    # ---------------------------------------------------------------- listing
    def list(self, path: str) -> list[Entry]:
        """The entries of directory ``path`` in name order; FileNotFound if it is not a directory."""
        parts = _parts(path)
        if parts in _VIRTUAL_DIRS:
            return [self._virtual_entry((*parts, name)) for name in _VIRTUAL_DIRS[parts]]
        if parts[:len(LOG)] != LOG:
            raise FtpError(m.MAV_FTP_ERR_FILENOTFOUND)
        root = self._log_root()
        if root is None:
            if parts == LOG:
                return []  # no logs (yet): the directory is empty
            raise FtpError(m.MAV_FTP_ERR_FILENOTFOUND)
        target = self._inside(root, parts[len(LOG):])
        try:
            with os.scandir(target) as it:
                return [_entry(e) for e in sorted(it, key=lambda e: e.name)]
        except OSError:
            raise FtpError(m.MAV_FTP_ERR_FILENOTFOUND) from None

    def _virtual_entry(self, parts: tuple[str, ...]) -> Entry:
        if parts == PARAMS:
            return Entry("F", parts[-1], len(bson_file(self.params())))
        return Entry("D", parts[-1])

    # ---------------------------------------------------------------- opening
    def open(self, path: str) -> Source:
        """``path`` opened for reading; FileNotFound, FailErrno(EISDIR) for a directory, EINVAL for a bad query."""
        query = _pck_query(path)
        if query is not None:
            start, count, with_defaults = query
            try:
                return _Snapshot(param_pck(self.params(), start=start, count=count, with_defaults=with_defaults))
            except ValueError:
                raise FtpError(m.MAV_FTP_ERR_FAILERRNO, errno.EINVAL) from None
        parts = _parts(path)
        if parts == PARAMS:
            return _Snapshot(bson_file(self.params()))
        if parts in _VIRTUAL_DIRS or parts == LOG:
            raise FtpError(m.MAV_FTP_ERR_FAILERRNO, errno.EISDIR)
        root = self._log_root() if parts[:len(LOG)] == LOG else None
        if root is None:
            raise FtpError(m.MAV_FTP_ERR_FILENOTFOUND)
        target = self._inside(root, parts[len(LOG):])
        try:
            if target.is_dir():
                raise FtpError(m.MAV_FTP_ERR_FAILERRNO, errno.EISDIR)
            return _RealFile(target)
        except OSError as exc:
            code = m.MAV_FTP_ERR_FILENOTFOUND if exc.errno == errno.ENOENT else m.MAV_FTP_ERR_FAILERRNO
            raise FtpError(code, exc.errno or errno.EIO) from None

    # ---------------------------------------------------------------- the real directory
    def _log_root(self) -> Path | None:
        root = self.log_dir()
        try:
            return root if root is not None and root.is_dir() else None
        except OSError:
            return None

    @staticmethod
    def _inside(root: Path, rest: tuple[str, ...]) -> Path:
        """``root/rest``, FileNotFound if a link takes it outside ``root``."""
        target = root.joinpath(*rest)
        real_root = os.path.realpath(root)
        real = os.path.realpath(target)
        if real != real_root and not real.startswith(real_root + os.sep):
            raise FtpError(m.MAV_FTP_ERR_FILENOTFOUND)
        return target


def _entry(e: os.DirEntry[str]) -> Entry:
    try:
        if e.is_symlink():
            return Entry("S", e.name)
        st = e.stat(follow_symlinks=False)
        if e.is_dir(follow_symlinks=False):
            return Entry("D", e.name, 0, int(st.st_mtime))
        if e.is_file(follow_symlinks=False):
            return Entry("F", e.name, st.st_size, int(st.st_mtime))
    except OSError:
        pass
    return Entry("S", e.name)
