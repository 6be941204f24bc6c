"""MAVLink 2 signing against real pymavlink peers: signed traffic works, the rest does nothing and is counted.

A frame the vehicle drops gets no answer; each check sends it, then a correctly signed "sentinel"
command, and looks at everything that arrived before the sentinel's ACK (the vehicle handles one
socket's datagrams in order), so no test waits for a timeout to prove an absence.
"""

from __future__ import annotations

import hashlib
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink import mavutil

from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.signing import timestamp_units

from .harness import ROOT, InProcessVehicle, command, connect, gcs, vehicle_process, wait_for

pytestmark = pytest.mark.timeout(90)

KEY = hashlib.sha256(b"mavquad signing test").digest()  # what MAVProxy's `signing key "mavquad signing test"` uses
OTHER_KEY = hashlib.sha256(b"somebody else").digest()
GCS_LINK = 1  # the pymavlink connection's own signing link id
RAW_LINK = 2  # frames crafted byte by byte below
SENTINEL = m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES


def signed_gcs(port: int, key: bytes = KEY) -> mavutil.mavfile:
    """A ground station that signs with ``key`` and accepts only frames signed with it."""
    conn = gcs(port)
    conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=None, link_id=GCS_LINK)
    return conn


def frame(build, *, key: bytes | None = None, timestamp: int | None = None, link_id: int = RAW_LINK) -> bytes:
    """The bytes of one message from the GCS's ids, signed with ``key`` at ``timestamp`` (default: now)."""
    mav = m.MAVLink(None, srcSystem=250, srcComponent=190)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing, mav.signing.link_id = key, True, link_id
        mav.signing.timestamp = timestamp_units(time.time()) if timestamp is None else timestamp
    return build(mav).pack(mav)


def arm_frame(arm: bool = True, **kw) -> bytes:
    return frame(lambda mav: mav.command_long_encode(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                                     float(arm), 0, 0, 0, 0, 0, 0), **kw)


def until_sentinel(conn: mavutil.mavfile, timeout_s: float = 5.0) -> list:
    """Send the signed sentinel command; every message that arrived before its ACK."""
    conn.mav.command_long_send(1, 1, SENTINEL, 0, 1, 0, 0, 0, 0, 0, 0)
    seen = []
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        msg = conn.recv_match(blocking=True, timeout=0.2)
        if msg is None:
            continue
        if msg.get_type() == "COMMAND_ACK" and msg.command == SENTINEL:
            return seen
        seen.append(msg)
    raise AssertionError("no ACK for the signed sentinel command")


def acks(seen: list) -> list[int]:
    return [msg.command for msg in seen if msg.get_type() == "COMMAND_ACK"]


def signature_block(msg) -> tuple[int, int]:
    """(link id, timestamp) of a signed frame."""
    buf = bytes(msg.get_msgbuf())
    return buf[-13], int.from_bytes(buf[-12:-6], "little")


@pytest.fixture
def signed():
    with InProcessVehicle(signing_key=KEY) as v:
        conn = signed_gcs(v.gcs_port)
        connect(conn)
        yield v, conn
        conn.close()


def test_signed_command_arms_and_every_reply_is_signed(signed):
    v, conn = signed
    conn.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    ack = wait_for(conn, "COMMAND_ACK", 3.0, lambda a: a.command == m.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack.result == m.MAV_RESULT_ACCEPTED and ack.get_signed()
    assert v.ap.armed
    assert wait_for(conn, "HEARTBEAT", 3.0, lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED).get_signed()
    assert v.link.stats["rx_bad_signature"] == v.link.stats["rx_unsigned"] == v.link.stats["rx_replay"] == 0


def test_everything_the_vehicle_sends_is_signed_with_the_key(signed):
    _v, conn = signed
    kinds: set[str] = set()
    for _ in range(300):
        msg = conn.recv_match(blocking=True, timeout=2.0)
        assert msg is not None and msg.get_type() != "BAD_DATA", msg
        assert msg.get_signed()
        kinds.add(msg.get_type())
        link_id, stamp = signature_block(msg)
        assert link_id == 0
        assert abs(stamp - timestamp_units(time.time())) < 10 * 100_000  # from the wall clock (10 µs since 2015)
    assert {"HEARTBEAT", "ATTITUDE", "SYS_STATUS", "GLOBAL_POSITION_INT"} <= kinds
    sig = conn.mav.signing
    assert sig.badsig_count == 0 and sig.reject_count == 0 and sig.goodsig_count >= 300


def test_unsigned_and_wrongly_keyed_commands_do_nothing(signed):
    v, conn = signed
    conn.write(arm_frame())  # unsigned
    conn.write(arm_frame(key=OTHER_KEY))  # signed, with the wrong key
    conn.mav.signing.sign_outgoing = False
    conn.mav.command_long_send(1, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)  # pymavlink, unsigned
    conn.mav.signing.sign_outgoing = True
    assert acks(until_sentinel(conn)) == []
    assert not v.ap.armed
    assert v.link.stats["rx_unsigned"] == 2 and v.link.stats["rx_bad_signature"] == 1
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == m.MAV_RESULT_ACCEPTED  # the key holder still can


def test_replayed_and_old_frames_do_nothing(signed):
    v, conn = signed
    arm = arm_frame(key=KEY)
    conn.write(arm)
    assert m.MAV_CMD_COMPONENT_ARM_DISARM in acks(until_sentinel(conn)) and v.ap.armed
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) == m.MAV_RESULT_ACCEPTED and not v.ap.armed
    _, stamp = signature_block(m.MAVLink(None).parse_buffer(arm)[0])
    conn.write(arm)  # the same bytes again
    conn.write(arm_frame(key=KEY, timestamp=stamp - 100))  # same stream, an older timestamp
    conn.write(arm_frame(key=KEY, timestamp=timestamp_units(time.time() - 120), link_id=RAW_LINK + 1))  # new, stale
    assert acks(until_sentinel(conn)) == []
    assert not v.ap.armed
    assert v.link.stats["rx_replay"] == 3 and v.link.stats["rx_bad_signature"] == 0


def test_forged_frame_cannot_block_the_key_holder(signed):
    """A wrong signature with a far-future timestamp must not move the stream's timestamp (pymavlink would)."""
    v, conn = signed
    future = timestamp_units(time.time() + 3600)
    conn.write(arm_frame(key=OTHER_KEY, timestamp=future))
    conn.write(arm_frame(key=KEY))  # same stream (link 2, 250/190), a current timestamp
    assert m.MAV_CMD_COMPONENT_ARM_DISARM in acks(until_sentinel(conn))
    assert v.ap.armed and v.link.stats["rx_bad_signature"] == 1


def test_unsigned_param_set_and_mission_upload_do_nothing(signed):
    v, conn = signed
    before = v.ap.values["MIS_TAKEOFF_ALT"]
    conn.write(frame(lambda mav: mav.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 7.5, m.MAV_PARAM_TYPE_REAL32)))
    conn.write(frame(lambda mav: mav.mission_count_encode(1, 1, 1, m.MAV_MISSION_TYPE_MISSION)))
    seen = until_sentinel(conn)
    assert not [s for s in seen if s.get_type() in ("PARAM_VALUE", "PARAM_ERROR", "MISSION_REQUEST_INT",
                                                     "MISSION_REQUEST", "MISSION_ACK")]
    assert v.ap.values["MIS_TAKEOFF_ALT"] == before
    assert v.link.stats["rx_unsigned"] == 2
    conn.mav.mission_request_list_send(1, 1, m.MAV_MISSION_TYPE_MISSION)
    assert wait_for(conn, "MISSION_COUNT", 3.0).count == 0
    conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 7.5, m.MAV_PARAM_TYPE_REAL32)  # signed: applies
    value = wait_for(conn, "PARAM_VALUE", 3.0, lambda p: p.param_id == "MIS_TAKEOFF_ALT")
    assert value.param_value == 7.5 and value.get_signed() and v.ap.values["MIS_TAKEOFF_ALT"] == 7.5


def test_unsigned_heartbeat_is_accepted_as_px4_does(signed):
    v, conn = signed
    conn.write(frame(lambda mav: mav.heartbeat_encode(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)))
    until_sentinel(conn)
    assert v.link.stats["rx_unsigned_allowed"] == 1 and v.link.stats["rx_unsigned"] == 0


def test_tlog_of_a_signed_flight_verifies_with_the_key(tmp_path):
    tlog = tmp_path / "flight.tlog"
    with InProcessVehicle(signing_key=KEY, tlog=tlog) as v:
        conn = signed_gcs(v.gcs_port)
        connect(conn)
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == m.MAV_RESULT_ACCEPTED
        assert command(conn, m.MAV_CMD_NAV_TAKEOFF, *[float("nan")] * 7) == m.MAV_RESULT_ACCEPTED
        wait_for(conn, "GLOBAL_POSITION_INT", 20.0, lambda g: g.relative_alt > 2000)
        conn.close()
    data = tlog.read_bytes()
    frames, at = 0, 0
    while at < len(data):  # 8-byte timestamp, then one MAVLink 2 frame
        assert data[at + 8] == m.PROTOCOL_MARKER_V2
        at += 8 + 12 + data[at + 9] + (13 if data[at + 10] & m.MAVLINK_IFLAG_SIGNED else 0)
        frames += 1
    assert at == len(data) and frames > 100
    reader = mavutil.mavlink_connection(str(tlog), dialect="common")
    reader.setup_signing(KEY, sign_outgoing=False, allow_unsigned_callback=None)
    msgs = []
    while (msg := reader.recv_msg()) is not None:
        msgs.append(msg)
    reader.close()
    assert len(msgs) == frames
    assert all(msg.get_type() != "BAD_DATA" and msg.get_signed() for msg in msgs)
    assert {msg.get_srcSystem() for msg in msgs} == {1, 250}  # ours and the GCS's, both signed
    assert reader.mav.signing.badsig_count == 0


def test_without_a_key_nothing_changes():
    with InProcessVehicle() as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        hb = wait_for(conn, "HEARTBEAT")
        assert not hb.get_signed() and not hb.get_msgbuf()[2] & m.MAVLINK_IFLAG_SIGNED
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == m.MAV_RESULT_ACCEPTED and v.ap.armed
        conn.write(arm_frame(False, key=OTHER_KEY))  # signed frames are accepted unchecked, as PX4 does
        assert m.MAV_CMD_COMPONENT_ARM_DISARM in acks(until_sentinel(conn)) and not v.ap.armed
        assert not {"rx_unsigned", "rx_bad_signature", "rx_replay"} & set(v.link.stats)
        conn.close()


def test_setup_signing_turns_it_on_and_only_the_key_holder_turns_it_off():
    with InProcessVehicle() as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        conn.mav.setup_signing_send(1, 1, list(KEY), timestamp_units(time.time()))  # unsigned: signing is off
        conn.setup_signing(KEY, sign_outgoing=True, allow_unsigned_callback=None, link_id=GCS_LINK)
        text = wait_for(conn, "STATUSTEXT", 3.0, lambda t: "Signing" in t.text)
        assert text.text == "Signing enabled" and text.get_signed()
        conn.write(arm_frame())
        conn.write(frame(lambda mav: mav.setup_signing_encode(1, 1, [0] * 32, 0)))  # unsigned removal: dropped
        assert acks(until_sentinel(conn)) == [] and not v.ap.armed
        assert v.link.signing.active and v.link.stats["rx_unsigned"] == 2
        conn.mav.setup_signing_send(0, 1, [0] * 32, 0)  # not naming us (broadcast): ignored
        conn.mav.setup_signing_send(1, 1, [0] * 32, 5)  # all-zero key with a timestamp: refused
        assert wait_for(conn, "STATUSTEXT", 3.0, lambda t: "SETUP_SIGNING" in t.text).text.startswith(
            "SETUP_SIGNING refused")
        assert v.link.signing.active and v.link.stats["rx_setup_signing_refused"] == 2
        conn.mav.setup_signing_send(1, 0, [0] * 32, 0)  # signed removal by the key holder
        conn.disable_signing()
        text = wait_for(conn, "STATUSTEXT", 3.0, lambda t: "Signing" in t.text)
        assert text.text == "Signing disabled" and not text.get_signed() and not v.link.signing.active
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == m.MAV_RESULT_ACCEPTED  # unsigned works again
        conn.close()


def test_setup_signing_changes_the_key_only_when_signed_with_the_current_one(signed):
    v, conn = signed
    conn.write(frame(lambda mav: mav.setup_signing_encode(1, 1, list(OTHER_KEY), 0)))  # unsigned
    conn.write(frame(lambda mav: mav.setup_signing_encode(1, 1, list(OTHER_KEY), 0), key=OTHER_KEY))  # wrong key
    until_sentinel(conn)
    assert v.link.stats["rx_unsigned"] == 1 and v.link.stats["rx_bad_signature"] == 1
    conn.mav.setup_signing_send(1, 1, list(OTHER_KEY), 0)  # signed with KEY: the key changes
    conn.setup_signing(OTHER_KEY, sign_outgoing=True, allow_unsigned_callback=None, link_id=GCS_LINK)
    assert wait_for(conn, "STATUSTEXT", 3.0, lambda t: t.text == "Signing enabled").get_signed()
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == m.MAV_RESULT_ACCEPTED and v.ap.armed


# ---------------------------------------------------------------------- mavquad sim --signing-key


def _sim(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mavquad", "sim", "--no-log", "--port", "0", "--duration", "1",
                           *args], capture_output=True, text=True, timeout=60, cwd=ROOT)


@pytest.mark.parametrize("content", ["", "ab" * 31, "zz" * 32, "00" * 32, KEY.hex() + "00", KEY.hex()[:-1] + " 1"])
def test_bad_key_file_one_line_exit_2(tmp_path, content):
    path = tmp_path / "key.hex"
    path.write_text(content)
    res = _sim("--signing-key", str(path))
    assert res.returncode == 2 and res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("mavquad sim: signing key") and "Traceback" not in res.stderr


def test_missing_key_file_one_line_exit_2(tmp_path):
    res = _sim("--signing-key", str(tmp_path / "absent.hex"))
    assert res.returncode == 2 and len(res.stderr.strip().splitlines()) == 1 and "cannot read" in res.stderr


def test_sim_with_signing_key_file(tmp_path: Path):
    path = tmp_path / "key.hex"
    path.write_text(f"\n  {KEY.hex().upper()}  \n")  # whitespace around it, either case
    with vehicle_process("--signing-key", str(path)) as (_proc, _port, gcs_port):
        conn = signed_gcs(gcs_port)
        connect(conn, 10.0)
        assert wait_for(conn, "HEARTBEAT").get_signed()
        conn.write(arm_frame())
        assert acks(until_sentinel(conn)) == []
        assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == m.MAV_RESULT_ACCEPTED
        assert wait_for(conn, "HEARTBEAT", 3.0, lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
        conn.close()
        _proc.terminate()
        _proc.wait(timeout=30)
        _proc.drain.join(timeout=10)
        closing = "".join(_proc.output)
    assert "rx_unsigned 1" in closing
