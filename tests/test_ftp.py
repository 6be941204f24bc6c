"""MAVLink FTP: pymavlink byte by byte (every NAK), MAVSDK's Ftp plugin and MAVProxy's ``ftp`` and ``param ftp``.

The vehicle is an in-process server on real loopback sockets with a log directory the test fills
(``<date>/<time>.ulg``, as the flight logger writes it). Replies are decoded here with ``struct``,
independently of the server's own code; ``param.pck`` with MAVProxy's decoder.
"""

from __future__ import annotations

import asyncio
import math
import os
import random
import struct
import time
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from MAVProxy.modules.lib import param_ftp
from mavsdk.asyncio.plugins.ftp import FtpAsync
from mavsdk.plugins.ftp import FilesystemEntry, FtpError, FtpResult

from mavquad.autopilot.tunables import TUNABLES

from .harness import InProcessVehicle, connect, gcs, wait_for
from .mavsdk_client import session as _mavsdk
from .test_mavproxy import Console

pytestmark = pytest.mark.timeout(120)

HDR = struct.Struct("<HBBBBBBI")
ACK, NAK = 128, 129
OP = {"none": 0, "terminate": 1, "reset": 2, "list": 3, "open": 4, "read": 5, "create": 6, "write": 7,
      "remove": 8, "mkdir": 9, "rmdir": 10, "open_wo": 11, "truncate": 12, "rename": 13, "crc": 14, "burst": 15,
      "list_time": 16}
ERR = {"fail": 1, "errno": 2, "size": 3, "session": 4, "no_sessions": 5, "eof": 6, "unknown": 7, "exists": 8,
       "protected": 9, "not_found": 10}
DAY = "2024-05-01"
BIG = f"/fs/microsd/log/{DAY}/10_20_30.ulg"


@dataclass
class Reply:
    seq: int
    session: int
    opcode: int
    size: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes

    @property
    def error(self) -> int:
        assert self.opcode == NAK, f"expected a NAK, got {self}"
        return self.data[0]


def decode(msg) -> Reply:
    raw = bytes(msg.payload)
    seq, session, opcode, size, req, burst, _pad, offset = HDR.unpack_from(raw)
    return Reply(seq, session, opcode, size, req, burst, offset, raw[12:12 + size])


class RawFtp:
    """A byte-level FTP client on a pymavlink connection."""

    def __init__(self, conn) -> None:
        self.conn = conn
        self.seq = 100

    def send(self, opcode: int, data: bytes = b"", session: int = 0, offset: int = 0, size: int | None = None,
             seq: int | None = None) -> int:
        seq = self.seq if seq is None else seq
        self.seq = (seq + 1) & 0xFFFF
        payload = HDR.pack(seq, session, opcode, len(data) if size is None else size, 0, 0, 0, offset) + data
        self.conn.mav.file_transfer_protocol_send(0, 1, 1, list(payload.ljust(251, b"\0")))
        return seq

    def wait(self, seq: int, timeout_s: float = 3.0) -> Reply:
        msg = wait_for(self.conn, "FILE_TRANSFER_PROTOCOL", timeout_s,
                       lambda m: HDR.unpack_from(bytes(m.payload))[0] == (seq + 1) & 0xFFFF)
        assert msg.target_system == 250 and msg.target_component == 190  # type: ignore[attr-defined]
        return decode(msg)

    def call(self, op: str, data: bytes | str = b"", **kw: int) -> Reply:
        raw = data.encode() if isinstance(data, str) else data
        seq = self.send(OP[op], raw, **kw)
        reply = self.wait(seq)
        assert reply.req_opcode == OP[op]
        return reply

    def listing(self, path: str, op: str = "list") -> list[str]:
        entries: list[str] = []
        while True:
            r = self.call(op, path, offset=len(entries))
            if r.opcode == NAK:
                assert r.error == ERR["eof"]
                return entries
            entries += [e.decode() for e in r.data.split(b"\0") if e]

    def burst(self, session: int, offset: int = 0) -> tuple[bytes, list[Reply]]:
        """One burst: the data and its packets, up to the one marked burst_complete."""
        seq = self.send(OP["burst"], session=session, offset=offset, size=239)
        packets: list[Reply] = []
        end = time.monotonic() + 10
        while time.monotonic() < end:
            msg = self.conn.recv_match(type="FILE_TRANSFER_PROTOCOL", blocking=True, timeout=1)
            if msg is None:
                continue
            r = decode(msg)
            if r.req_opcode != OP["burst"]:
                continue
            assert r.seq == (seq + 1 + len(packets)) & 0xFFFF, "burst packets carry consecutive seq numbers"
            packets.append(r)
            if r.burst_complete:
                return b"".join(p.data for p in packets if p.opcode == ACK), packets
        raise AssertionError("burst never completed")


def ftp_crc(data: bytes) -> int:
    """MAVLink FTP's CRC32 written out bit by bit (seed 0, reflected 0xEDB88320, no final xor)."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


def bson_decode(blob: bytes) -> dict[str, float]:
    """The flat BSON documents PX4 writes (int32 0x10 and double 0x01 elements only)."""
    (length,) = struct.unpack_from("<i", blob)
    assert length == len(blob) and blob[-1] == 0
    out: dict[str, float] = {}
    i = 4
    while blob[i] != 0:
        kind = blob[i]
        end = blob.index(b"\0", i + 1)
        name = blob[i + 1:end].decode()
        i = end + 1
        if kind == 0x10:
            out[name] = struct.unpack_from("<i", blob, i)[0]
            i += 4
        else:
            assert kind == 0x01, f"unexpected BSON type {kind}"
            out[name] = struct.unpack_from("<d", blob, i)[0]
            i += 8
    assert i == len(blob) - 1
    return out


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("logs") / "log"
    (root / DAY).mkdir(parents=True)
    rng = random.Random(7)
    (root / DAY / "10_20_30.ulg").write_bytes(b"ULog\x01\x12\x35" + rng.randbytes(80_000))  # > two bursts
    (root / DAY / "11_00_00.ulg").write_bytes(b"ULog" + bytes(239 * 3 - 4))  # a multiple of the packet size
    (root / "2024-05-02").mkdir()
    (root / "link").symlink_to("/etc")  # never followed
    return root


@pytest.fixture(scope="module")
def vehicle(logs: Path) -> Iterator[InProcessVehicle]:
    v = InProcessVehicle()
    v.server.log_dir = logs
    with v:
        yield v


@pytest.fixture
def ftp(vehicle: InProcessVehicle) -> Iterator[RawFtp]:
    conn = gcs(vehicle.gcs_port)
    try:
        connect(conn)
        client = RawFtp(conn)
        client.call("reset")
        yield client
    finally:
        conn.close()


def _ftp_service(v: InProcessVehicle):
    return next(s for s in v.server.services if type(s).__name__ == "FtpServer")


# ---------------------------------------------------------------------------- pymavlink: the tree
def test_tree_listing_follows_px4s_layout(ftp: RawFtp, logs: Path):
    assert ftp.listing("/") == ["Dfs"]
    assert ftp.listing("fs") == ["Dmicrosd"]  # relative paths start at the root, as on PX4
    microsd = ftp.listing("/fs/microsd/")
    assert microsd[0] == "Dlog" and microsd[1].startswith("Fparams\t")
    assert ftp.listing("/fs/microsd/log") == [f"D{DAY}", "D2024-05-02", "S"]  # the symbolic link is skipped
    assert ftp.listing("@MAV_LOG") == ftp.listing("/fs/microsd/log")
    sizes = {p.name: p.stat().st_size for p in (logs / DAY).iterdir()}
    assert ftp.listing(f"/fs/microsd/log/{DAY}") == [f"F{name}\t{size}" for name, size in sorted(sizes.items())]
    with_time = ftp.listing(f"/fs/microsd/log/{DAY}", "list_time")
    mtime = int((logs / DAY / "10_20_30.ulg").stat().st_mtime)
    assert with_time[0] == f"F10_20_30.ulg\t{sizes['10_20_30.ulg']}\t{mtime}"
    r = ftp.call("list", "/fs/microsd/log/2024-05-02")
    assert r.opcode == NAK and r.error == ERR["eof"]  # an empty directory ends at once


def test_read_burst_and_crc_give_the_file_on_disk(ftp: RawFtp, logs: Path):
    blob = (logs / DAY / "10_20_30.ulg").read_bytes()
    opened = ftp.call("open", BIG, session=7)
    assert (opened.opcode, opened.session, opened.size) == (ACK, 7, 4)  # the id the client proposed
    assert struct.unpack("<I", opened.data)[0] == len(blob)
    chunk = ftp.call("read", session=7, offset=1000, size=239)
    assert chunk.opcode == ACK and chunk.offset == 1000 and chunk.data == blob[1000:1239]
    got = b""
    bursts = 0
    while True:
        data, packets = ftp.burst(7, len(got))
        bursts += 1
        assert all(p.opcode == ACK for p in packets[:-1]) and all(p.session == 7 for p in packets)
        got += data
        last = packets[-1]
        if last.opcode == NAK:  # the end of the file: NAK(EOF) closes the last burst
            assert last.error == ERR["eof"] and last.offset == len(blob)
            break
        assert len(data) >= 35_000  # a burst that stops before the end is a full chunk
    assert got == blob and bursts == 3
    assert ftp.call("terminate", session=7).opcode == ACK
    crc = ftp.call("crc", BIG)
    assert crc.opcode == ACK and struct.unpack("<I", crc.data)[0] == ftp_crc(blob)
    assert ftp_crc(blob) == zlib.crc32(blob, 0xFFFFFFFF) ^ 0xFFFFFFFF


def test_parameter_files_carry_the_vehicle_values(ftp: RawFtp, vehicle: InProcessVehicle):
    listed = {t.name: t for t in TUNABLES if not math.isnan(vehicle.ap.values[t.name])}

    def download(path: str) -> bytes:
        r = ftp.call("open", path, session=3)
        assert r.opcode == ACK, r
        size = struct.unpack("<I", r.data)[0]
        data = b""
        while len(data) < size:
            data += ftp.call("read", session=3, offset=len(data), size=239).data
        ftp.call("terminate", session=3)
        return data

    bson = bson_decode(download("/fs/microsd/params"))
    assert list(bson) == list(listed)
    for name, value in bson.items():
        assert value == pytest.approx(vehicle.ap.values[name], rel=1e-6)
    pck = param_ftp.ftp_param_decode(download("@PARAM/param.pck"))
    assert pck is not None and pck.defaults is None
    assert {n.decode(): v for n, v, _ in pck.params} == pytest.approx({n: vehicle.ap.values[n] for n in listed})
    assert {n.decode(): t for n, _, t in pck.params} == {n: 3 if t.is_int else 4 for n, t in listed.items()}
    with_defaults = param_ftp.ftp_param_decode(download("@PARAM/param.pck?withdefaults=1"))
    assert with_defaults is not None
    defaults = {n.decode(): v for n, v, _ in with_defaults.defaults}
    assert defaults["MPC_XY_CRUISE"] == pytest.approx(5.0)
    part = download("@PARAM/param.pck?start=2&count=3")
    assert struct.unpack_from("<HHH", part) == (0x671B, 3, len(listed))
    bad = ftp.call("open", "@PARAM/param.pck?start=9999", session=3)
    assert bad.opcode == NAK and list(bad.data) == [ERR["errno"], 22]  # EINVAL, as PX4


# ---------------------------------------------------------------------------- pymavlink: every NAK
def test_every_refusal_is_a_clean_nak(ftp: RawFtp, vehicle: InProcessVehicle):
    errors_before = vehicle.link.stats["handler_error"]
    assert ftp.call("open", "/fs/microsd/nothing").error == ERR["not_found"]
    assert ftp.call("list", "/nowhere").error == ERR["not_found"]
    assert ftp.call("list", f"/fs/microsd/log/{DAY}/10_20_30.ulg").error == ERR["not_found"]  # not a directory
    assert ftp.call("list", "/fs/microsd/log/link").error == ERR["not_found"]  # the link leads outside
    assert ftp.call("open", "/fs/microsd/log/../../../etc/passwd").error == ERR["protected"]
    isdir = ftp.call("open", "/fs/microsd/log")
    assert list(isdir.data) == [ERR["errno"], 21]  # EISDIR
    assert ftp.call("read", session=9, size=10).error == ERR["session"]
    assert ftp.call("burst", session=9).error == ERR["session"]
    assert ftp.call("terminate", session=9).error == ERR["session"]
    assert ftp.call("write", b"data", session=9).error == ERR["session"]
    assert ftp_unknown(ftp) == ERR["unknown"]
    assert ftp.call("open", BIG, session=1).opcode == ACK
    assert ftp.call("read", session=1, offset=80_007, size=10).error == ERR["eof"]
    assert ftp.call("read", session=1, size=0).error == ERR["size"]
    assert ftp.call("write", b"data", session=1).error == ERR["protected"]  # an open file stays read-only
    for op in ("create", "open_wo", "remove", "mkdir", "rmdir", "truncate"):
        assert ftp.call(op, f"/fs/microsd/log/{DAY}/new.ulg").error == ERR["protected"], op
    assert ftp.call("rename", BIG.encode() + b"\0/fs/microsd/x.ulg\0").error == ERR["protected"]
    assert list(ftp.call("rename", BIG).data) == [ERR["errno"], 22]  # no new name: EINVAL, as PX4
    too_big = ftp.wait(ftp.send(OP["list"], b"/", size=240))
    assert too_big.error == ERR["size"]
    assert ftp.call("open", BIG, session=2).opcode == ACK
    assert ftp.call("open", BIG, session=3).opcode == ACK
    assert ftp.call("open", BIG, session=4).error == ERR["no_sessions"]  # PX4 has three
    assert ftp.call("none").opcode == ACK
    assert ftp.call("reset").opcode == ACK and not _ftp_service(vehicle).sessions
    assert os.path.exists(vehicle.server.log_dir / DAY / "10_20_30.ulg")
    assert vehicle.link.stats["handler_error"] == errors_before


def ftp_unknown(ftp: RawFtp) -> int:
    reply = ftp.wait(ftp.send(200, b"x"))
    assert reply.req_opcode == 200
    return reply.error


def test_retransmissions_are_answered_from_the_last_reply(ftp: RawFtp, vehicle: InProcessVehicle):
    seq = ftp.send(OP["open"], BIG.encode(), session=5)
    first = ftp.wait(seq)
    ftp.send(OP["open"], BIG.encode(), session=5, seq=seq)  # the same request again: its ACK got lost
    again = ftp.wait(seq)
    assert again == first and first.opcode == ACK
    assert len(_ftp_service(vehicle).sessions) == 1  # opened once, not reopened
    seq = ftp.send(OP["terminate"], session=5)
    assert ftp.wait(seq).opcode == ACK
    ftp.send(OP["terminate"], session=5, seq=seq)
    assert ftp.wait(seq).opcode == ACK  # executed again it would be InvalidSession
    assert ftp.call("terminate", session=5).error == ERR["session"]  # a new request is executed


def test_truncated_and_random_payloads_never_stop_the_vehicle(ftp: RawFtp, vehicle: InProcessVehicle):
    errors_before = vehicle.link.stats["handler_error"]
    mav = ftp.conn.mav
    # MAVLink 2 drops trailing zeros: a frame cut after the path's first bytes is a valid, shorter payload
    msg = mav.file_transfer_protocol_encode(0, 1, 1, list(HDR.pack(500, 0, OP["open"], 30, 0, 0, 0, 0)
                                                          + b"/fs/m".ljust(239, b"\0")))
    frame = bytearray(msg.pack(mav))
    ftp.conn.write(bytes(frame))
    assert ftp.wait(500).error == ERR["not_found"]  # the path ends where the payload does
    ftp.conn.write(bytes(frame[:20]))  # cut mid-frame: a bad CRC, dropped by the link
    rng = random.Random(3)
    for _ in range(300):
        ftp.conn.mav.file_transfer_protocol_send(rng.randrange(256), 1, rng.choice([0, 1, 7]),
                                                  list(rng.randbytes(rng.randrange(1, 252)).ljust(251, b"\0")))
    assert ftp.call("list", "/").opcode == ACK
    assert vehicle.link.stats["handler_error"] == errors_before
    assert wait_for(ftp.conn, "HEARTBEAT", 3)


# ---------------------------------------------------------------------------- MAVSDK
def test_mavsdk_ftp_lists_downloads_compares_and_is_refused_writes(logs: Path, tmp_path: Path):
    v = InProcessVehicle()
    v.server.log_dir = logs
    local = logs / DAY / "10_20_30.ulg"

    async def body(drone) -> None:
        ftp = FtpAsync(drone)
        listing = await asyncio.wait_for(ftp.list_directory(f"/fs/microsd/log/{DAY}"), 15)
        files = {e.name: e.size_bytes for e in listing.entries if e.entry_type == FilesystemEntry.EntryType.FILE}
        assert files == {p.name: p.stat().st_size for p in (logs / DAY).iterdir()}
        for use_burst, folder in ((True, tmp_path / "burst"), (False, tmp_path / "read")):
            folder.mkdir()  # MAVSDK's burst download does not create it
            async def fetch(burst: bool = use_burst, into: Path = folder) -> None:
                async for _result, _progress in ftp.download(BIG, str(into), burst):
                    pass
            await asyncio.wait_for(fetch(), 30)
            assert (folder / local.name).read_bytes() == local.read_bytes(), f"burst={use_burst}"
        assert await asyncio.wait_for(ftp.are_files_identical(str(local), BIG), 15) is True
        changed = tmp_path / "changed.ulg"
        changed.write_bytes(local.read_bytes()[:-1] + b"\0")
        assert await asyncio.wait_for(ftp.are_files_identical(str(changed), BIG), 15) is False
        with pytest.raises(FtpError) as refused:
            async def put() -> None:
                async for _ in ftp.upload(str(changed), f"/fs/microsd/log/{DAY}"):
                    pass
            await asyncio.wait_for(put(), 15)
        assert refused.value.result == FtpResult.FILE_PROTECTED
        with pytest.raises(FtpError) as removed:
            await asyncio.wait_for(ftp.remove_file(BIG), 15)
        assert removed.value.result == FtpResult.FILE_PROTECTED
        assert local.exists() and not (logs / DAY / "changed.ulg").exists()

    with v:
        asyncio.run(_mavsdk(v.gcs_port, body))


# ---------------------------------------------------------------------------- MAVProxy
def test_mavproxy_downloads_parameters_lists_and_gets_a_log(logs: Path, tmp_path: Path):
    v = InProcessVehicle()
    v.server.log_dir = logs
    listed = sum(1 for t in TUNABLES if not math.isnan(v.ap.values[t.name]))
    with v:
        mp = Console(v.gcs_port, tmp_path)
        try:
            mp.expect(r"online system 1")
            mp.expect(rf"Received {listed} parameters \(ftp\)", 30)  # MAVProxy's default: param download by FTP
            mp.send(f"ftp list /fs/microsd/log/{DAY}")
            mp.expect(rf"10_20_30\.ulg\t{(logs / DAY / '10_20_30.ulg').stat().st_size}")
            mp.send(f"ftp get {BIG} {tmp_path / 'got.ulg'}")
            mp.expect(r"Wrote \d+ bytes to .*got\.ulg", 30)
        finally:
            mp.close()
    assert (tmp_path / "got.ulg").read_bytes() == (logs / DAY / "10_20_30.ulg").read_bytes()
