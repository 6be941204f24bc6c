"""fastpack writes pymavlink's frames byte for byte, and the link built on it stays a correct MAVLink 2 link.

Every comparison packs the same message object twice: with :func:`fastpack.frame` on one encoder
and with pymavlink's own ``MAVLink.send`` on a twin encoder in the same state (sequence number,
ids, signing), and asserts equal bytes and equal state afterwards. The link tests use real loopback
sockets and pymavlink as the receiver and as the tlog reader.
"""

from __future__ import annotations

import itertools
import os
import random
import struct
import time

import pytest
from pymavlink import mavutil

from mavquad.autopilot.vehicle import Autopilot
from mavquad.mavlink import fastpack, telemetry
from mavquad.mavlink.link import MavLink
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.signing import timestamp_units

from .harness import InProcessVehicle, free_udp_port, gcs
from .test_signing import KEY, signed_gcs

pytestmark = pytest.mark.timeout(60)

SPECIAL_FLOATS = (0.0, -0.0, float("nan"), float("inf"), float("-inf"), 1e-45, 3.4e38, -1.5)
INT_RANGES = {"int8_t": (-2**7, 2**7 - 1), "uint8_t": (0, 2**8 - 1), "int16_t": (-2**15, 2**15 - 1),
              "uint16_t": (0, 2**16 - 1), "int32_t": (-2**31, 2**31 - 1), "uint32_t": (0, 2**32 - 1),
              "int64_t": (-2**63, 2**63 - 1), "uint64_t": (0, 2**64 - 1)}


class Sink:
    """pymavlink's encoder writes its frame here."""

    frame = b""

    def write(self, data: bytes) -> None:
        self.frame = bytes(data)


def twins(seq: int = 0, sysid: int = 1, compid: int = 1, key: bytes | None = None,
          link_id: int = 0, timestamp: int = 0) -> tuple[m.MAVLink, m.MAVLink, Sink]:
    """Two encoders in the same state: one for fastpack, one that pymavlink sends with into a sink."""
    sink = Sink()
    encoders = (m.MAVLink(None, srcSystem=sysid, srcComponent=compid),
                m.MAVLink(sink, srcSystem=sysid, srcComponent=compid))
    for enc in encoders:
        enc.seq = seq
        if key is not None:
            enc.signing.secret_key, enc.signing.sign_outgoing = key, True
            enc.signing.link_id, enc.signing.timestamp = link_id, timestamp
    return encoders[0], encoders[1], sink


def assert_same_frame(msg: m.MAVLink_message, fast: m.MAVLink, ref: m.MAVLink, sink: Sink) -> bytes:
    """fastpack's frame of ``msg`` equals pymavlink's, and both encoders moved on alike."""
    frame = fastpack.frame(msg, fast)  # first: pymavlink's pack rewrites the message's header
    ref.send(msg)
    assert frame == sink.frame, msg.get_type()
    assert (fast.seq, fast.signing.timestamp) == (ref.seq, ref.signing.timestamp)
    return frame


# ---------------------------------------------------------------------------------------------- the CRC
def test_crc_equals_pymavlink_x25crc_on_random_data():
    rng = random.Random(7)
    for n in [0, 1, 2, 3, 255, 256, 300, *(rng.randrange(600) for _ in range(300))]:
        data = rng.randbytes(n)
        start = rng.choice([0xFFFF, 0, rng.randrange(1 << 16)])
        ref = m._x25crc_slow()  # pymavlink's reference implementation
        ref.crc = start
        ref.accumulate(data)
        assert fastpack.crc16_hqx(data, start) == ref.crc == fastpack.crc16(data, start), (n, start)
    assert fastpack.crc16_hqx(b"123456789") == 0x6F91  # CRC-16/MCRF4XX check value


# ------------------------------------------------------------------------------ every telemetry builder
def _vehicle_states():
    """The autopilot on the ground (zeros: truncated payloads) and in a climb (every field moving)."""
    v = InProcessVehicle()  # its thread is never started: the autopilot is driven here
    try:
        ap: Autopilot = v.ap
        for _ in range(50):
            ap.tick()
        yield "ground", ap
        assert ap.arm().ok and ap.takeoff(10.0).ok
        for _ in range(1500):
            ap.tick()
        assert -ap.x[2] > 1.0  # airborne
        yield "air", ap
    finally:
        v.link.close()


@pytest.mark.parametrize("signed", [False, True])
def test_every_builder_message_is_byte_identical(signed):
    fast, ref, sink = twins(seq=250, key=KEY if signed else None, timestamp=timestamp_units(time.time()))
    sent = 0
    for _state, ap in _vehicle_states():
        for builder in telemetry.BUILDERS.values():
            frame = assert_same_frame(builder(fast, ap), fast, ref, sink)
            assert bool(frame[2] & m.MAVLINK_IFLAG_SIGNED) is signed
            sent += 1
    assert sent == 2 * len(telemetry.BUILDERS) and fast.seq == (250 + sent) % 256  # wrapped past 255


# ---------------------------------------------------------------------------- every message of the dialect
def _random_field(rng: random.Random, ftype: str, n: int, zero: bool) -> object:
    """A value pymavlink accepts for a field of type ``ftype`` (an array of ``n`` when n > 0)."""
    if ftype == "char":
        if zero:
            return b""
        return bytes(rng.randrange(32, 127) for _ in range(rng.choice([0, 1, n // 2, n])))
    count = n or 1
    if ftype in ("float", "double"):
        values: list[object] = [0.0 if zero else rng.choice([*SPECIAL_FLOATS, rng.uniform(-1e6, 1e6)])
                                for _ in range(count)]
    else:
        lo, hi = INT_RANGES[ftype]
        values = [0 if zero else rng.choice([lo, hi, 0, rng.randint(lo, hi)]) for _ in range(count)]
    return values if n else values[0]


def _random_message(rng: random.Random, cls: type[m.MAVLink_message], zero: bool = False) -> m.MAVLink_message:
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    return cls(*(_random_field(rng, t, lengths[f], zero) for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True)))


def test_every_common_message_with_random_fields_is_byte_identical():
    rng = random.Random(9)
    classes = list(m.mavlink_map.values())
    assert len(classes) > 200
    for signed in (False, True):
        key = os.urandom(32) if signed else None
        fast, ref, sink = twins(rng.randrange(256), rng.randrange(1, 256), rng.randrange(256), key,
                                rng.randrange(256), rng.randrange(1 << 47))
        for cls in classes:
            for _ in range(6):
                assert_same_frame(_random_message(rng, cls), fast, ref, sink)
            frame = assert_same_frame(_random_message(rng, cls, zero=True), fast, ref, sink)
            assert frame[1] == 1 and frame[10] == 0  # an all-zero payload truncates to one byte


def test_arrays_as_bytes_or_too_long_and_out_of_range_values():
    fast, ref, sink = twins()
    data = bytes(range(90))
    assert_same_frame(m.MAVLink_log_data_message(3, 900, 90, data), fast, ref, sink)
    assert_same_frame(m.MAVLink_log_data_message(3, 900, 4, data[:4] + bytes(86)), fast, ref, sink)
    long_q = [0.5, 0.5, 0.5, 0.5, 9.0, 9.0]  # pymavlink packs the first four
    assert_same_frame(m.MAVLink_attitude_quaternion_message(1, 1, 0, 0, 0, 0, 0, 0, long_q), fast, ref, sink)
    seq = fast.seq
    with pytest.raises(struct.error):  # pymavlink raises too: a bad builder fails loudly, nothing is sent
        fastpack.frame(m.MAVLink_attitude_message(-1, 0, 0, 0, 0, 0, 0), fast)
    assert fast.seq == seq


def test_interleaved_with_pymavlink_send_on_one_encoder_sequence_is_consecutive():
    sink = Sink()
    enc = m.MAVLink(sink, srcSystem=7, srcComponent=1)
    frames = []
    for i in range(600):
        msg = enc.attitude_encode(i, 0.1 * i, 0.0, 0.0, 0.0, 0.0, 0.0)
        if i % 3:
            frames.append(fastpack.frame(msg, enc))
        else:
            enc.send(msg)
            frames.append(sink.frame)
    parser = m.MAVLink(None)
    msgs = [parser.parse_char(f) for f in frames]
    assert [x.get_seq() for x in msgs] == [i % 256 for i in range(600)]
    assert [x.time_boot_ms for x in msgs] == list(range(600)) and parser.total_receive_errors == 0


# -------------------------------------------------------------------------------------------- the link
def _send_round(link: MavLink, ap: Autopilot, unix_s: float) -> None:
    """Every builder's message once through the link, at wall time ``unix_s``."""
    for builder in telemetry.BUILDERS.values():
        msg = builder(link.encoder, ap)
        link.send(msg, None, unix_s)
        assert not msg.get_msgbuf()  # fastpack packed it: pymavlink's pack never ran


def _receive(conn: mavutil.mavfile, count: int, timeout_s: float = 10.0) -> list[m.MAVLink_message]:
    out = []
    end = time.monotonic() + timeout_s
    while len(out) < count and time.monotonic() < end:
        msg = conn.recv_match(blocking=True, timeout=0.5)
        if msg is not None:
            out.append(msg)
    return out


def _replay(path) -> list[m.MAVLink_message]:
    log = mavutil.mavlink_connection(str(path), dialect="common")
    out = []
    while (msg := log.recv_match()) is not None:
        out.append(msg)
    log.close()
    return out


@pytest.mark.parametrize("signed", [False, True])
def test_link_stream_parses_with_consecutive_sequence_and_tlog_replays(tmp_path, signed):
    port = free_udp_port()
    conn = signed_gcs(port) if signed else gcs(port)
    link = MavLink(0, [("127.0.0.1", port)], tlog=tmp_path / "out.tlog", signing_key=KEY if signed else None)
    v = InProcessVehicle()
    try:
        unix_s = time.time()
        got = []
        for r in range(12):  # a round at a time: a burst of hundreds would overflow the receiver's socket buffer
            _send_round(link, v.ap, unix_s + r)
            got += _receive(conn, len(telemetry.BUILDERS))
        sent = link.stats["tx"]
        assert sent == 12 * len(telemetry.BUILDERS) > 256
    finally:
        link.close()
        v.link.close()
        conn.close()
    assert len(got) == sent
    assert not [x for x in got if x.get_type() == "BAD_DATA"]
    assert [x.get_seq() for x in got] == [i % 256 for i in range(sent)] and conn.mav_loss == 0
    assert {x.get_srcSystem() for x in got} == {1} and all(x.get_signed() is signed for x in got)
    if signed:
        assert conn.mav.signing.goodsig_count == sent and conn.mav.signing.badsig_count == 0
    names = [m.mavlink_map[mid].msgname for mid in telemetry.BUILDERS]
    assert [x.get_type() for x in got[:len(names)]] == names
    logged = _replay(tmp_path / "out.tlog")
    assert [bytes(x.get_msgbuf()) for x in logged] == [bytes(x.get_msgbuf()) for x in got]
    assert [round(x._timestamp - unix_s) for x in logged] == [i // len(names) for i in range(sent)]


def test_running_vehicle_streams_clean_frames_and_its_tlog_matches(tmp_path):
    with InProcessVehicle(tlog=tmp_path / "vehicle.tlog") as v:
        conn = gcs(v.gcs_port)
        got = _receive(conn, 400)
    conn.close()
    assert len(got) == 400
    assert not [x for x in got if x.get_type() == "BAD_DATA"] and conn.mav_loss == 0
    seqs = [x.get_seq() for x in got]
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs))
    assert {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT", "HIGHRES_IMU", "BATTERY_STATUS"} <= {
        x.get_type() for x in got}
    logged = [bytes(x.get_msgbuf()) for x in _replay(tmp_path / "vehicle.tlog") if x.get_srcSystem() == 1]
    frames = [bytes(x.get_msgbuf()) for x in got]
    start = logged.index(frames[0])  # the receiver may have bound after the first frames went out
    assert logged[start:start + len(frames)] == frames
