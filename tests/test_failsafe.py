"""Failsafes: the pure arbitration (autopilot.failsafe), then end to end on real sockets: data-link loss,
battery, geofence breach (pymavlink GCS against an in-process vehicle), and a flood during a failsafe."""

from __future__ import annotations

import math
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as m

from mavquad.autopilot.failsafe import Action, Failsafe
from mavquad.autopilot.geofence import FenceCircle, Geofence
from mavquad.autopilot.modes import Mode
from mavquad.mavlink.identity import custom_mode

from .harness import InProcessVehicle, command, connect, gcs, wait_for

pytestmark = pytest.mark.timeout(60)
VALUES = {"NAV_DLL_ACT": 2, "NAV_RCL_ACT": 2, "COM_OBL_RC_ACT": 5, "GF_ACTION": 2, "COM_LOW_BAT_ACT": 3,
          "COM_FAIL_ACT_T": 0.0, "COM_RCL_EXCEPT": 0, "COM_DLL_EXCEPT": 0}  # no Hold delay unless a test asks


def _step(fs: Failsafe, failing: dict[str, str], *, changed: bool = False, armed: bool = True,
          mode: Mode = Mode.MISSION, t: float = 0.0, **values: float):
    return fs.update(failing, {**VALUES, **values}, t_s=t, armed=armed, mode_changed=changed, user_mode=mode)


def _armed() -> Failsafe:
    """A failsafe that has seen the vehicle arm with nothing failing."""
    fs = Failsafe()
    _step(fs, {})
    return fs


# ------------------------------------------------------------------------------------------ the pure framework
def test_most_severe_action_wins_and_each_is_announced_once():
    fs = _armed()
    sel = _step(fs, {"battery_low": ""})
    assert sel.action is Action.WARN and sel.notices == (("warning", "Low battery level, return advised"),)
    sel = _step(fs, {"battery_low": "", "gcs_connection_lost": ""})
    assert sel.action is Action.RTL and sel.cause == "gcs_connection_lost"
    assert sel.notices == (("critical", "Data link lost: switching to Return"),)
    assert _step(fs, {"battery_low": "", "gcs_connection_lost": ""}).notices == ()  # nothing new: silent
    sel = _step(fs, {"battery_emergency": "", "gcs_connection_lost": ""})  # Land beats Return
    assert sel.action is Action.LAND and sel.notices[0][1].startswith("Emergency battery level")
    sel = _step(fs, {"battery_emergency": "", "gcs_connection_lost": "", "attitude_invalid": ""})
    assert sel.action is Action.TERMINATE
    assert _step(fs, {}).action is Action.TERMINATE  # termination never clears
    fs.reset()
    assert _step(fs, {}).action is Action.NONE


def test_regained_is_reported_and_clear_conditions_hold():
    fs = _armed()
    assert _step(fs, {"gcs_connection_lost": ""}, NAV_DLL_ACT=1).action is Action.HOLD
    sel = _step(fs, {}, NAV_DLL_ACT=1)  # Hold clears with its condition
    assert sel.action is Action.NONE and ("info", "Data link regained") in sel.notices
    assert _step(fs, {"gcs_connection_lost": ""}).action is Action.RTL
    sel = _step(fs, {})  # Return stays until the operator changes mode (or disarms)
    assert sel.action is Action.RTL and ("info", "Data link regained") in sel.notices
    assert _step(fs, {}, changed=True).action is Action.NONE


def test_operator_takes_over_unless_the_action_forbids_it():
    fs = _armed()
    _step(fs, {"geofence_breached": "Geofence: vehicle outside the fence"})
    sel = _step(fs, {"geofence_breached": "x"}, changed=True, mode=Mode.POSCTL)
    assert sel.action is Action.WARN and fs.user_takeover and ("info", "Failsafe: operator took over") in sel.notices
    assert _step(fs, {"geofence_breached": "x", "gcs_connection_lost": ""}).action is Action.RTL  # a new one: acts
    fs = _armed()
    _step(fs, {"position_invalid": ""})  # Descend: only a mode without position ends it (the condition clears)
    assert _step(fs, {"position_invalid": ""}, changed=True).action is Action.DESCEND
    assert _step(fs, {}, changed=True, mode=Mode.ALTCTL).action is Action.NONE


def test_disarmed_no_action_and_px4_ux_rules():
    fs = Failsafe()
    assert _step(fs, {"gcs_connection_lost": ""}, armed=False).action is Action.NONE
    _step(fs, {})  # arms with nothing failing
    assert _step(fs, {"battery_critical": ""}, mode=Mode.RTL).action is Action.WARN  # already returning
    assert _step(fs, {"battery_critical": ""}, mode=Mode.LAND).action is Action.WARN  # already landing
    assert _step(_armed(), {"manual_control_lost": ""}, NAV_RCL_ACT=0).action is Action.RTL  # mode fallback
    assert _step(_armed(), {"offboard_lost": ""}, COM_OBL_RC_ACT=0).action is Action.FALLBACK_POSCTL
    assert _step(_armed(), {"geofence_breached": "x"}, GF_ACTION=0).action is Action.NONE
    assert _step(_armed(), {"battery_emergency": ""}, COM_LOW_BAT_ACT=0).action is Action.WARN


DELAY = {"COM_FAIL_ACT_T": 5.0}  # PX4's default


def test_hold_delay_then_the_action_and_no_second_delay_once_acting():
    fs = _armed()
    sel = _step(fs, {"gcs_connection_lost": ""}, t=1.0, **DELAY)
    assert sel.action is Action.HOLD and sel.delayed is Action.RTL
    assert sel.notices == (("critical", "Data link lost: switching to Return in 5 seconds"),)
    assert _step(fs, {"gcs_connection_lost": ""}, t=5.9, **DELAY).action is Action.HOLD
    sel = _step(fs, {"gcs_connection_lost": ""}, t=6.1, **DELAY)
    assert sel.action is Action.RTL and sel.notices == (("critical", "Data link lost: switching to Return"),)
    sel = _step(fs, {"gcs_connection_lost": "", "battery_emergency": ""}, t=6.2, **DELAY)
    assert sel.action is Action.LAND and sel.delayed is Action.NONE  # escalation while acting: at once


def test_no_delay_for_hold_disarm_terminate_mode_fallbacks_and_lost_position():
    for failing, values, action in (({"gcs_connection_lost": ""}, {"NAV_DLL_ACT": 1}, Action.HOLD),
                                    ({"gcs_connection_lost": ""}, {"NAV_DLL_ACT": 6}, Action.DISARM),
                                    ({"attitude_invalid": ""}, {}, Action.TERMINATE),
                                    ({"offboard_lost": ""}, {"COM_OBL_RC_ACT": 4}, Action.LAND),
                                    ({"position_invalid": ""}, {}, Action.DESCEND),
                                    ({"geofence_breached": "x"}, {"GF_ACTION": 2}, Action.HOLD)):
        sel = _step(_armed(), failing, t=1.0, **DELAY, **values)
        assert sel.action is action and sel.delayed is Action.NONE, failing


def test_mode_change_during_the_delay_is_a_takeover():
    fs = _armed()
    assert _step(fs, {"battery_critical": ""}, t=1.0, **DELAY).delayed is Action.RTL
    sel = _step(fs, {"battery_critical": ""}, t=2.0, changed=True, mode=Mode.POSCTL, **DELAY)
    assert sel.action is Action.WARN and fs.user_takeover and ("info", "Failsafe: operator took over") in sel.notices
    assert _step(fs, {"battery_critical": ""}, t=20.0, mode=Mode.POSCTL, **DELAY).action is Action.WARN


def test_com_rcl_except_and_com_dll_except_ignore_the_loss_in_their_modes():
    rc, dl = {"manual_control_lost": ""}, {"gcs_connection_lost": ""}
    for mask, mode in ((1, Mode.MISSION), (2, Mode.HOLD), (2, Mode.RTL), (4, Mode.OFFBOARD)):
        assert _step(_armed(), rc, mode=mode, COM_RCL_EXCEPT=mask).action is Action.NONE, (mask, mode)
        assert _step(_armed(), dl, mode=mode, COM_DLL_EXCEPT=mask).action is Action.NONE, (mask, mode)
        other = Mode.HOLD if mode is Mode.MISSION else Mode.MISSION
        assert _step(_armed(), rc, mode=other, COM_RCL_EXCEPT=mask).action is Action.RTL, (mask, other)
    assert _step(_armed(), rc, mode=Mode.POSCTL, COM_RCL_EXCEPT=7).action is Action.RTL  # stick modes: never
    assert _step(_armed(), dl, mode=Mode.LAND).action is Action.NONE  # landing: the link is always ignored


def test_what_failed_at_arming_acts_only_when_it_gets_worse_or_comes_back():
    fs = Failsafe()
    sel = _step(fs, {"battery_critical": "", "manual_control_lost": ""})  # arms with both (forced)
    assert sel.action is Action.WARN and ("warning", "Critical battery level, land now") in sel.notices
    assert _step(fs, {"battery_critical": "", "manual_control_lost": ""}).action is Action.WARN
    assert _step(fs, {"battery_emergency": "", "manual_control_lost": ""}).action is Action.LAND  # worse: acts
    fs = Failsafe()
    _step(fs, {"manual_control_lost": ""})
    assert _step(fs, {}).action is Action.NONE  # the sticks came
    assert _step(fs, {"manual_control_lost": ""}).action is Action.RTL  # ... and went: now it counts


# ------------------------------------------------------------------------------------------ end to end (pymavlink)
class Gcs:
    """A pymavlink ground station that tracks the latest of each message and every STATUSTEXT."""

    def __init__(self, v: InProcessVehicle) -> None:
        self.v, self.conn = v, gcs(v.gcs_port)
        connect(self.conn)
        self.texts: list[str] = []
        self.latest: dict[str, object] = {}
        self.beating = True

    def pump(self, seconds: float, until=None) -> bool:
        """Read for ``seconds`` of wall time (sending GCS heartbeats while ``beating``); True once ``until()``."""
        end, next_hb = time.monotonic() + seconds, 0.0
        while time.monotonic() < end:
            if self.beating and time.monotonic() >= next_hb:
                self.conn.mav.heartbeat_send(m.MAV_TYPE_GCS, m.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                next_hb = time.monotonic() + 0.05
            msg = self.conn.recv_match(blocking=True, timeout=0.02)
            if msg is not None:
                self.latest[msg.get_type()] = msg
                if msg.get_type() == "STATUSTEXT":  # chunks of one long text share a non-zero id
                    if msg.id and msg.chunk_seq > 0 and self.texts:
                        self.texts[-1] += msg.text
                    else:
                        self.texts.append(msg.text)
            if until is not None and until():
                return True
        return False

    def said(self, text: str) -> int:
        return sum(text in t for t in self.texts)

    def mode(self) -> int:
        return self.latest["HEARTBEAT"].custom_mode  # type: ignore[attr-defined]

    def armed(self) -> bool:
        return bool(self.latest["HEARTBEAT"].base_mode & m.MAV_MODE_FLAG_SAFETY_ARMED)  # type: ignore[attr-defined]

    def set_param(self, name: str, value: float, is_int: bool = False) -> None:
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if is_int else value
        self.conn.mav.param_set_send(1, 1, name.encode(), wire,
                                     m.MAV_PARAM_TYPE_INT32 if is_int else m.MAV_PARAM_TYPE_REAL32)
        wait_for(self.conn, "PARAM_VALUE", 3, lambda p: p.param_id == name)

    def take_off(self) -> None:
        assert command(self.conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
        assert command(self.conn, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == m.MAV_RESULT_ACCEPTED
        assert self.pump(10, lambda: "HEARTBEAT" in self.latest and self.mode() == custom_mode(Mode.HOLD)
                         and self.v.ap.in_air)

    def landed_disarmed(self) -> bool:
        return "HEARTBEAT" in self.latest and not self.armed() and not self.v.ap.in_air


@pytest.fixture
def station():
    with InProcessVehicle() as v:
        g = Gcs(v)
        try:
            yield g
        finally:
            g.conn.close()


def test_data_link_loss_returns_and_lands_and_regain_is_reported(station):
    g = station
    g.set_param("NAV_DLL_ACT", 2, is_int=True)
    g.set_param("COM_DL_LOSS_T", 5.0)  # COM_FAIL_ACT_T stays PX4's 5 s: Hold first, then Return
    g.take_off()
    g.pump(0.3)
    assert g.said("Data link lost") == 0  # heartbeats keep it alive
    g.beating = False
    assert g.pump(5, lambda: g.said("Data link lost: switching to Return in 5 seconds"))
    assert g.v.ap.t_s - g.v.ap.gcs_heartbeat_s >= 5.0  # COM_DL_LOSS_T in simulated time
    lost_s = g.v.ap.t_s
    assert g.pump(2, lambda: g.mode() == custom_mode(Mode.HOLD))
    assert g.pump(5, lambda: "Data link lost: switching to Return" in g.texts)
    assert g.v.ap.t_s - lost_s >= 4.8  # COM_FAIL_ACT_T of Hold (simulated), within one failsafe period
    assert g.pump(2, lambda: g.mode() == custom_mode(Mode.RTL))
    g.beating = True
    assert g.pump(3, lambda: g.said("Data link regained"))
    assert g.mode() in (custom_mode(Mode.RTL), custom_mode(Mode.HOLD))  # Return continues until a mode change
    assert g.pump(30, g.landed_disarmed)
    assert g.said("Data link lost") == 2 and g.said("Data link regained") == 1  # the delay, then the action


def test_data_link_hold_then_mission_resumes(station):
    g = station
    g.set_param("NAV_DLL_ACT", 1, is_int=True)
    g.set_param("COM_DL_LOSS_T", 5.0)
    g.take_off()
    assert command(g.conn, m.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, *[math.nan] * 3) == m.MAV_RESULT_ACCEPTED
    g.beating = False
    assert g.pump(5, lambda: g.said("Data link lost: switching to Hold"))
    assert g.v.ap.mode is Mode.HOLD
    g.beating = True
    assert g.pump(3, lambda: g.said("Data link regained"))
    assert g.v.ap.mode is Mode.HOLD  # the operator flew Hold: back to it


def test_battery_critical_returns_then_emergency_lands(station):
    g = station
    g.set_param("BAT1_CAPACITY", 150.0)  # between flights: a new, small pack
    g.set_param("COM_LOW_BAT_ACT", 3, is_int=True)
    g.set_param("COM_FAIL_ACT_T", 0.0)  # act at once
    g.set_param("RTL_RETURN_ALT", 30.0)  # a long climb: the emergency level comes during the return
    g.take_off()
    assert g.pump(20, lambda: g.said("Critical battery level, land now: switching to Return"))
    assert g.said("Low battery level, return advised") == 1
    assert g.pump(5, lambda: g.mode() == custom_mode(Mode.RTL))
    assert g.pump(20, lambda: g.said("Emergency battery level, land immediately: switching to Land"))
    assert g.pump(5, lambda: g.mode() == custom_mode(Mode.LAND))
    assert g.pump(40, g.landed_disarmed)
    bat = g.latest["BATTERY_STATUS"]
    assert bat.charge_state == m.MAV_BATTERY_CHARGE_STATE_EMERGENCY  # type: ignore[attr-defined]


def test_geofence_breach_holds_and_fence_status_reports_it(station):
    g = station
    g.take_off()
    assert g.v.ap.goto(20.0, 0.0, -2.5, None).ok  # on its way out, then the fence comes (a gust would do the same)
    g.v.ap.geofence = Geofence((), (FenceCircle((0.0, 0.0), 8.0, True),))  # as an upload sets it (mavlink.mission)
    g.set_param("GF_ACTION", 3, is_int=True)  # Return
    g.set_param("COM_FAIL_ACT_T", 0.0)  # at once
    assert command(g.conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_FENCE_STATUS, 100_000) == 0
    assert g.pump(10, lambda: g.said("outside the fence: switching to Return")), g.texts
    status = wait_for(g.conn, "FENCE_STATUS", 3, lambda s: s.breach_status == 1)
    assert status.breach_type == m.FENCE_BREACH_BOUNDARY and status.breach_count == 1 and status.breach_time > 0
    assert g.pump(30, g.landed_disarmed)
    assert wait_for(g.conn, "FENCE_STATUS", 3).breach_status == 0


def test_flood_during_failsafe_does_not_stop_the_action(station):
    g = station
    g.set_param("NAV_DLL_ACT", 3, is_int=True)  # Land
    g.set_param("COM_DL_LOSS_T", 5.0)
    g.set_param("COM_FAIL_ACT_T", 0.0)  # at once
    g.take_off()
    g.beating = False
    assert g.pump(5, lambda: g.said("Data link lost: switching to Land"))
    before = g.v.link.stats["rx_ok"]
    end = time.monotonic() + 5.0
    sent = 0
    while sent < 6000 and time.monotonic() < end:  # bounded in count and time; junk the vehicle must weather
        g.conn.mav.command_long_send(1, 1, 31999, 0, math.nan, math.inf, -math.inf, 0, 0, 0, 0)
        g.conn.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
        g.conn.mav.manual_control_send(1, 5000, -5000, 5000, 0, 0)
        sent += 3
    assert g.pump(30, g.landed_disarmed)
    assert g.v.link.stats["rx_ok"] - before > sent // 2  # the vehicle read most of it...
    assert g.v.ap.crashed is None and g.said("Landing detected")  # ...and landed anyway
