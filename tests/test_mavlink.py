"""The MAVLink vehicle over real loopback UDP with pymavlink as the peer: each protocol, failures included."""

from __future__ import annotations

import itertools
import math
import random
import struct
import time

import pytest

from mavquad.clock import LockstepClock
from mavquad.mavlink.link import mavlink2 as m

from .harness import InProcessVehicle, command, connect, gcs, wait_for

pytestmark = pytest.mark.timeout(60)

HOME = (47.397742, 8.545594, 488.0)


@pytest.fixture
def vehicle():
    with InProcessVehicle() as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        yield v, conn
        conn.close()


def test_identity_and_all_streams(vehicle):
    _v, conn = vehicle
    hb = wait_for(conn, "HEARTBEAT")
    assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
    assert (hb.type, hb.autopilot) == (m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4)
    assert hb.base_mode & m.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and not hb.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.custom_mode == (4 << 16 | 3 << 24)  # AUTO.LOITER = hold
    wanted = {"SYS_STATUS", "ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT",
              "GPS_RAW_INT", "EXTENDED_SYS_STATE", "BATTERY_STATUS", "HOME_POSITION", "VFR_HUD", "MISSION_CURRENT"}
    seen: dict[str, object] = {}
    end = time.monotonic() + 5
    while wanted - set(seen) and time.monotonic() < end:
        msg = conn.recv_match(blocking=True, timeout=0.5)
        if msg is not None:
            seen[msg.get_type()] = msg
    assert wanted <= set(seen), wanted - set(seen)
    gp = seen["GLOBAL_POSITION_INT"]
    assert gp.lat == round(HOME[0] * 1e7) and gp.lon == round(HOME[1] * 1e7) and gp.alt == 488000
    status = seen["SYS_STATUS"]
    assert status.onboard_control_sensors_health & m.MAV_SYS_STATUS_PREARM_CHECK
    assert seen["EXTENDED_SYS_STATE"].landed_state == m.MAV_LANDED_STATE_ON_GROUND
    q = seen["ATTITUDE_QUATERNION"]
    assert math.isclose(q.q1**2 + q.q2**2 + q.q3**2 + q.q4**2, 1.0, rel_tol=1e-6)


def test_unknown_command_unsupported_and_bad_params_denied(vehicle):
    _, conn = vehicle
    assert command(conn, 31337) == m.MAV_RESULT_UNSUPPORTED
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 7.0) == m.MAV_RESULT_DENIED
    assert command(conn, m.MAV_CMD_DO_SET_MODE, 1, 3, 0) == m.MAV_RESULT_DENIED  # POSCTL: no RC here
    assert command(conn, m.MAV_CMD_REQUEST_MESSAGE, 9999) == m.MAV_RESULT_DENIED
    assert command(conn, m.MAV_CMD_DO_CHANGE_SPEED, 1, 500.0) == m.MAV_RESULT_DENIED
    assert command(conn, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == m.MAV_RESULT_DENIED  # disarmed


def test_arm_takeoff_refuse_disarm_in_air_then_land_and_auto_disarm(vehicle):
    _v, conn = vehicle
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    wait_for(conn, "HEARTBEAT", cond=lambda h: h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)
    assert command(conn, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == m.MAV_RESULT_ACCEPTED  # NaN: MIS_TAKEOFF_ALT
    wait_for(conn, "GLOBAL_POSITION_INT", 10, lambda g: g.relative_alt > 2000)
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 0) == m.MAV_RESULT_DENIED
    text = wait_for(conn, "STATUSTEXT", cond=lambda s: "Disarming denied" in s.text)
    assert text.severity == m.MAV_SEVERITY_WARNING
    assert command(conn, m.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan) == m.MAV_RESULT_ACCEPTED
    wait_for(conn, "HEARTBEAT", 20, lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)  # auto-disarm
    assert wait_for(conn, "EXTENDED_SYS_STATE").landed_state == m.MAV_LANDED_STATE_ON_GROUND


def test_request_message_and_capabilities(vehicle):
    _, conn = vehicle
    assert command(conn, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == m.MAV_RESULT_ACCEPTED
    av = wait_for(conn, "AUTOPILOT_VERSION")
    assert av.capabilities & m.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert av.capabilities & m.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert command(conn, m.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == m.MAV_RESULT_ACCEPTED
    wait_for(conn, "AUTOPILOT_VERSION")
    assert command(conn, m.MAV_CMD_REQUEST_MESSAGE, m.MAVLINK_MSG_ID_HOME_POSITION) == m.MAV_RESULT_ACCEPTED
    assert wait_for(conn, "HOME_POSITION").altitude == 488000


def test_set_message_interval_changes_rate_on_sim_time(vehicle):
    _, conn = vehicle
    assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 10_000) == m.MAV_RESULT_ACCEPTED
    stamps = [wait_for(conn, "ATTITUDE").time_boot_ms for _ in range(30)]
    gaps = sorted(b - a for a, b in itertools.pairwise(stamps))
    assert 8 <= gaps[len(gaps) // 2] <= 12  # median 10 ms of simulated time: 100 Hz
    assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_VFR_HUD, -1) == m.MAV_RESULT_ACCEPTED
    conn.recv_match(type="VFR_HUD", blocking=True, timeout=0.3)  # one may be in flight
    assert conn.recv_match(type="VFR_HUD", blocking=True, timeout=1.0) is None
    assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1e6) == m.MAV_RESULT_DENIED
    assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_ATTITUDE, 10) == m.MAV_RESULT_DENIED


# ---------------------------------------------------------------------------------------------- missions
def _item(seq: int, n_m: float, e_m: float, up_m: float, command: int = m.MAV_CMD_NAV_WAYPOINT,
          frame: int = m.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, **kw: float) -> dict:
    lat = HOME[0] + math.degrees(n_m / 6_371_000)
    lon = HOME[1] + math.degrees(e_m / (6_371_000 * math.cos(math.radians(HOME[0]))))
    fields = {"seq": seq, "frame": frame, "command": command, "current": int(seq == 0), "autocontinue": 1,
              "param1": 0.0, "param2": 1.0, "param3": 0.0, "param4": math.nan,
              "x": round(lat * 1e7), "y": round(lon * 1e7), "z": up_m}
    fields.update(kw)
    return fields


def upload(conn, items: list[dict], mission_type: int = 0, stop_after: int | None = None) -> object:
    """Drive an upload as a GCS does; returns the final MISSION_ACK (or None if we stop answering)."""
    conn.mav.mission_count_send(1, 1, len(items), mission_type)
    sent = 0
    while True:
        msg = wait_for(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"])
        if msg.get_type() == "MISSION_ACK":
            return msg
        if stop_after is not None and sent >= stop_after:
            return None
        conn.mav.mission_item_int_send(1, 1, mission_type=mission_type, **items[msg.seq])
        sent += 1


def download(conn) -> list:
    conn.mav.mission_request_list_send(1, 1, 0)
    count = wait_for(conn, "MISSION_COUNT").count
    items = []
    for seq in range(count):
        conn.mav.mission_request_int_send(1, 1, seq, 0)
        items.append(wait_for(conn, "MISSION_ITEM_INT", cond=lambda i, s=seq: i.seq == s))
    conn.mav.mission_ack_send(1, 1, 0, 0)
    return items


GOOD = [_item(0, 0, 0, 3, m.MAV_CMD_NAV_TAKEOFF), _item(1, 5, 0, 3, param4=90.0), _item(2, 5, 5, 4),
        _item(3, 0, 0, 0, m.MAV_CMD_NAV_LAND)]


def test_mission_upload_download_round_trip_exact(vehicle):
    _, conn = vehicle
    assert upload(conn, GOOD).type == m.MAV_MISSION_ACCEPTED
    got = download(conn)
    assert [(i.seq, i.command, i.frame, i.x, i.y, i.z) for i in got] == \
        [(d["seq"], d["command"], d["frame"], d["x"], d["y"], pytest.approx(d["z"])) for d in GOOD]
    assert got[1].param4 == 90.0 and math.isnan(got[2].param4)


@pytest.mark.parametrize("bad,code", [
    ({"x": 950_000_000}, m.MAV_MISSION_INVALID_PARAM5_X),
    ({"y": -1_900_000_000}, m.MAV_MISSION_INVALID_PARAM6_Y),
    ({"z": math.nan}, m.MAV_MISSION_INVALID_PARAM7),
    ({"param1": -5.0}, m.MAV_MISSION_INVALID_PARAM1),
    ({"param2": math.inf}, m.MAV_MISSION_INVALID_PARAM2),
    ({"command": m.MAV_CMD_DO_SET_SERVO}, m.MAV_MISSION_UNSUPPORTED),
    ({"frame": m.MAV_FRAME_LOCAL_NED}, m.MAV_MISSION_UNSUPPORTED_FRAME),
])
def test_bad_item_rejected_with_precise_code_and_old_mission_kept(vehicle, bad, code):
    _, conn = vehicle
    assert upload(conn, GOOD).type == m.MAV_MISSION_ACCEPTED
    broken = [dict(i) for i in GOOD[:3]]
    broken[2].update(bad)
    assert upload(conn, broken).type == code
    assert [i.x for i in download(conn)] == [i["x"] for i in GOOD]  # previous mission intact


def test_abandoned_upload_times_out_and_old_mission_kept(vehicle):
    _, conn = vehicle
    assert upload(conn, GOOD).type == m.MAV_MISSION_ACCEPTED
    assert upload(conn, GOOD[:3], stop_after=1) is None
    ack = wait_for(conn, "MISSION_ACK", 6.0)  # 5 re-requests 0.5 s apart, then the vehicle gives up
    assert ack.type == m.MAV_MISSION_OPERATION_CANCELLED
    assert len(download(conn)) == len(GOOD)


def test_unknown_mission_type_unsupported_and_too_many_items(vehicle):
    _, conn = vehicle  # fence and rally uploads: tests/test_geofence.py
    conn.mav.mission_count_send(1, 1, 2, m.MAV_MISSION_TYPE_ALL)
    ack = wait_for(conn, "MISSION_ACK")
    assert (ack.type, ack.mission_type) == (m.MAV_MISSION_UNSUPPORTED, m.MAV_MISSION_TYPE_ALL)
    conn.mav.mission_count_send(1, 1, 60_000, 0)
    assert wait_for(conn, "MISSION_ACK").type == m.MAV_MISSION_NO_SPACE


def test_clear_and_set_current(vehicle):
    _, conn = vehicle
    assert upload(conn, GOOD).type == m.MAV_MISSION_ACCEPTED
    conn.mav.mission_set_current_send(1, 1, 2)
    assert wait_for(conn, "MISSION_CURRENT", cond=lambda c: c.seq == 2).total == len(GOOD)
    conn.mav.mission_set_current_send(1, 1, 99)
    assert wait_for(conn, "MISSION_ACK").type == m.MAV_MISSION_INVALID_SEQUENCE
    conn.mav.mission_clear_all_send(1, 1, 0)
    assert wait_for(conn, "MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    assert download(conn) == []


def test_mission_flown_with_progress_messages(vehicle):
    _, conn = vehicle
    assert upload(conn, GOOD).type == m.MAV_MISSION_ACCEPTED
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    assert command(conn, m.MAV_CMD_DO_SET_MODE, 1, 4, 4) == m.MAV_RESULT_ACCEPTED  # AUTO.MISSION
    reached = []
    end = time.monotonic() + 30
    while len(reached) < len(GOOD) and time.monotonic() < end:
        msg = conn.recv_match(type="MISSION_ITEM_REACHED", blocking=True, timeout=1)
        if msg is not None:
            reached.append(msg.seq)
    assert reached == [0, 1, 2, 3]
    final = wait_for(conn, "MISSION_CURRENT", 5, lambda c: c.mission_state == m.MISSION_STATE_COMPLETE)
    assert final.seq == 3
    wait_for(conn, "HEARTBEAT", 20, lambda h: not h.base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)


# ---------------------------------------------------------------------------------------------- params
def _as_float(i: int) -> float:
    return struct.unpack("<f", struct.pack("<i", i))[0]


def test_param_list_read_and_set(vehicle):
    v, conn = vehicle
    conn.mav.param_request_list_send(1, 1)
    first = wait_for(conn, "PARAM_VALUE")
    values = {first.param_id: first}
    while len(values) < first.param_count:
        p = wait_for(conn, "PARAM_VALUE")
        values[p.param_id] = p
    assert sorted(p.param_index for p in values.values()) == list(range(first.param_count))
    assert "PD_KP_Z" in values and "CAS_P_Z" not in values  # only the gains of the controller it runs
    conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 4.0, m.MAV_PARAM_TYPE_REAL32)
    assert wait_for(conn, "PARAM_VALUE", cond=lambda p: p.param_id == "MIS_TAKEOFF_ALT").param_value == 4.0
    conn.mav.param_set_send(1, 1, b"SIM_MODEL", _as_float(1), m.MAV_PARAM_TYPE_INT32)  # bytewise int
    echo = wait_for(conn, "PARAM_VALUE", cond=lambda p: p.param_id == "SIM_MODEL")
    assert echo.param_type == m.MAV_PARAM_TYPE_INT32 and echo.param_value == _as_float(1)
    assert v.ap.model.name == "simple"
    conn.mav.param_set_send(1, 1, b"SIM_MODEL", 2.0, m.MAV_PARAM_TYPE_REAL32)  # a whole number typed REAL32
    echo = wait_for(conn, "PARAM_VALUE", cond=lambda p: p.param_id == "SIM_MODEL")
    assert echo.param_type == m.MAV_PARAM_TYPE_INT32 and echo.param_value == _as_float(2)
    assert v.ap.model.name == "full"


@pytest.mark.parametrize("name,value,ptype,code", [
    (b"NO_SUCH_PARAM", 1.0, m.MAV_PARAM_TYPE_REAL32, m.MAV_PARAM_ERROR_DOES_NOT_EXIST),
    (b"MIS_TAKEOFF_ALT", 5000.0, m.MAV_PARAM_TYPE_REAL32, m.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
    (b"MIS_TAKEOFF_ALT", math.nan, m.MAV_PARAM_TYPE_REAL32, m.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
    (b"SIM_MODEL", 1.5, m.MAV_PARAM_TYPE_REAL32, 7),  # a fraction for an INT32 parameter: type mismatch
    (b"SIM_MODEL", _as_float(3), m.MAV_PARAM_TYPE_INT32, m.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE),
])
def test_bad_param_set_refused_and_old_value_stays(vehicle, name, value, ptype, code):
    v, conn = vehicle
    before = dict(v.ap.values)
    conn.mav.param_set_send(1, 1, name, value, ptype)
    err = wait_for(conn, "PARAM_ERROR")
    assert err.error == code
    if code != m.MAV_PARAM_ERROR_DOES_NOT_EXIST:
        echo = wait_for(conn, "PARAM_VALUE", cond=lambda p: p.param_id == name.decode())
        assert echo.param_value == pytest.approx(before[name.decode()]) or echo.param_type == m.MAV_PARAM_TYPE_INT32
    assert v.ap.values == before


def test_airframe_params_only_between_flights(vehicle):
    v, conn = vehicle
    assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
    conn.mav.param_set_send(1, 1, b"SIM_MASS_KG", 6.0, m.MAV_PARAM_TYPE_REAL32)
    assert wait_for(conn, "PARAM_ERROR").error == m.MAV_PARAM_ERROR_PERMISSION_DENIED
    assert v.ap.values["SIM_MASS_KG"] == 4.0
    conn.mav.param_set_send(1, 1, b"PD_KP_Z", 12.0, m.MAV_PARAM_TYPE_REAL32)  # gains: live
    assert wait_for(conn, "PARAM_VALUE", cond=lambda p: p.param_id == "PD_KP_Z").param_value == 12.0


# ---------------------------------------------------------------------------------------------- bad input
def test_fuzz_garbage_and_mutated_frames_never_stop_the_vehicle(vehicle):
    v, conn = vehicle
    rng = random.Random(1234)
    enc = m.MAVLink(None, srcSystem=250, srcComponent=190)
    good = [enc.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(enc),
            enc.param_set_encode(1, 1, b"MIS_TAKEOFF_ALT", 3.0, 9).pack(enc),
            enc.mission_count_encode(1, 1, 3, 0).pack(enc),
            enc.heartbeat_encode(6, 8, 0, 0, 0).pack(enc)]
    addr = ("127.0.0.1", v.link.port)
    sock = conn.port
    for i in range(4000):
        kind = i % 4
        if kind == 0:
            data = bytes(rng.getrandbits(8) for _ in range(rng.randint(0, 300)))
        elif kind == 1:
            frame = bytearray(rng.choice(good))
            for _ in range(rng.randint(1, 4)):
                frame[rng.randrange(len(frame))] = rng.getrandbits(8)
            data = bytes(frame)
        elif kind == 2:
            frame = rng.choice(good)
            data = frame[: rng.randrange(1, len(frame))]  # truncated
        else:
            data = bytes([0xFE, 9, 0, 250, 190, 0]) + bytes(11)  # MAVLink 1 framing
        sock.sendto(data, addr)
        if i % 100 == 99:
            time.sleep(0.005)  # stay within the kernel's receive buffer: the point is the parser, not drops
    end = time.monotonic() + 10
    while v.link.stats["rx_datagrams"] < 3900 and time.monotonic() < end:
        time.sleep(0.05)
    stats = v.link.stats
    assert stats["rx_datagrams"] >= 3000
    assert stats["rx_malformed"] + stats["rx_bad_data"] + stats["rx_mavlink1"] > 1000
    assert stats["handler_error"] == 0
    wait_for(conn, "HEARTBEAT", 3)
    assert command(conn, 31337) == m.MAV_RESULT_UNSUPPORTED  # still answering


def test_messages_for_another_system_are_ignored(vehicle):
    v, conn = vehicle
    conn.mav.command_long_send(42, 1, m.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert conn.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0) is None
    assert not v.ap.armed and v.link.stats["rx_other_system"] >= 1


def test_lockstep_clock_moves_sim_time_only_when_told():
    clock = LockstepClock()
    with InProcessVehicle(clock=clock) as v:
        conn = gcs(v.gcs_port)
        connect(conn)
        assert command(conn, 31337) == m.MAV_RESULT_UNSUPPORTED  # answers while time stands still
        t0 = wait_for(conn, "HEARTBEAT") and v.ap.t_s
        time.sleep(0.3)
        assert v.ap.t_s == t0
        clock.advance(2.0)
        deadline = time.monotonic() + 5
        while v.ap.t_s < t0 + 2.0 - 1e-9 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert v.ap.t_s == pytest.approx(t0 + 2.0, abs=0.005)
        conn.close()


def test_float_mission_items_accepted_and_served(vehicle):
    """MISSION_FLOAT capability: MISSION_ITEM (float lat/lon) uploads, MISSION_REQUEST downloads."""
    _, conn = vehicle
    conn.mav.mission_count_send(1, 1, 2, 0)
    for seq in range(2):
        req = wait_for(conn, "MISSION_REQUEST_INT")
        assert req.seq == seq
        conn.mav.mission_item_send(1, 1, seq, m.MAV_FRAME_GLOBAL_RELATIVE_ALT, m.MAV_CMD_NAV_WAYPOINT, int(seq == 0),
                                   1, 0, 1.0, 0, math.nan, HOME[0] + 1e-5 * seq, HOME[1], 5.0, 0)
    assert wait_for(conn, "MISSION_ACK").type == m.MAV_MISSION_ACCEPTED
    conn.mav.mission_request_send(1, 1, 1, 0)
    item = wait_for(conn, "MISSION_ITEM")
    f32 = struct.unpack("<f", struct.pack("<f", HOME[0] + 1e-5))[0]  # what a float field can carry
    assert item.x == pytest.approx(f32, abs=1e-9) and item.z == 5.0
    assert download(conn)[1].x == round(f32 * 1e7)
