"""Telemetry: one builder per message, the default stream rates, and the stream scheduler.

Streams run on simulation time (a 10 Hz stream at speedup 10 is 100 messages per wall second,
as PX4 SITL in lockstep). SET_MESSAGE_INTERVAL changes a stream for every peer; REQUEST_MESSAGE
sends one now. HEARTBEAT is scheduled separately by the server, on both clocks.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeAlias

import numpy as np

from mavquad.autopilot.battery import ChargeState
from mavquad.autopilot.failures import BatteryReading, Unit
from mavquad.autopilot.modes import Landed, Mode
from mavquad.autopilot.vehicle import Autopilot
from mavquad.mavlink import identity, offboard, sensor_telemetry
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.units import quaternion, time_boot_ms, time_usec

__all__ = ["BUILDERS", "DEFAULT_RATES_HZ", "GATES", "Streams", "build"]

Msg: TypeAlias = m.MAVLink_message
Builder: TypeAlias = Callable[[m.MAVLink, Autopilot], Msg]

VERSION = (0, 1, 0)
FIRMWARE_TYPE_ALPHA = 64


def _global(ap: Autopilot) -> tuple[int, int, int, int]:
    """lat, lon (degE7), alt AMSL and relative altitude (mm)."""
    x = ap.nav_state
    lat, lon = ap.home.to_global(x[0], x[1])
    return round(lat * 1e7), round(lon * 1e7), round((ap.home.alt_m - x[2]) * 1000), round(-x[2] * 1000)


def _heading_cdeg(yaw: float) -> int:
    return round(math.degrees(yaw) % 360.0 * 100) % 36000


def heartbeat(enc: m.MAVLink, ap: Autopilot) -> Msg:
    return enc.heartbeat_encode(m.MAV_TYPE_QUADROTOR, m.MAV_AUTOPILOT_PX4, identity.base_mode(ap),
                                identity.custom_mode(ap.mode), identity.system_status(ap))


def sys_status(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """Load, sensors and the battery as BATTERY_STATUS reports it (total voltage, current, remaining)."""
    b, r = ap.battery, ap.failures.battery(ap.battery)
    present = identity.sensors_present(ap)
    return enc.sys_status_encode(present, present, identity.sensor_health(ap), 100,
                                 min(UINT16_MAX - 1, round(r.voltage_v * 1000)), _centiamps(b.current_a),
                                 round(r.remaining * 100), 0, 0, 0, 0, 0, 0)


def attitude(enc: m.MAVLink, ap: Autopilot) -> Msg:
    x = ap.nav_state
    return enc.attitude_encode(time_boot_ms(ap.t_s), x[3], x[4], math.remainder(x[5], 2 * math.pi), x[9], x[10], x[11])


def attitude_quaternion(enc: m.MAVLink, ap: Autopilot) -> Msg:
    x = ap.nav_state
    return enc.attitude_quaternion_encode(time_boot_ms(ap.t_s), *quaternion(x[3], x[4], x[5]), x[9], x[10], x[11])


def local_position_ned(enc: m.MAVLink, ap: Autopilot) -> Msg:
    x = ap.nav_state
    return enc.local_position_ned_encode(time_boot_ms(ap.t_s), x[0], x[1], x[2], x[6], x[7], x[8])


def global_position_int(enc: m.MAVLink, ap: Autopilot) -> Msg:
    x = ap.nav_state
    lat, lon, alt, rel = _global(ap)
    return enc.global_position_int_encode(time_boot_ms(ap.t_s), lat, lon, alt, rel, round(x[6] * 100),
                                          round(x[7] * 100), round(x[8] * 100), _heading_cdeg(x[5]))


def _cog_cdeg(vn: float, ve: float) -> tuple[int, int]:
    """Ground speed (cm/s) and course over ground (cdeg; UINT16_MAX below 0.1 m/s, where it is meaningless)."""
    ground = math.hypot(vn, ve)
    return round(ground * 100), _heading_cdeg(math.atan2(ve, vn)) if ground > 0.1 else 65535


def gps_raw_int(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """The fix; with an injected GPS failure no fix, no satellites, unknown accuracy. With the estimator on,
    the noisy receiver's last fix: eph/epv = HDOP/VDOP x 100 (PX4), accuracies in the MAVLink 2 extensions."""
    est = ap.estimation
    fix = None if est is None else est.gps
    if ap.failures.off(Unit.GPS) or (est is not None and fix is None):
        return enc.gps_raw_int_encode(time_usec(ap.t_s), m.GPS_FIX_TYPE_NO_FIX, 0, 0, 0, UINT16_MAX, UINT16_MAX,
                                      0, UINT16_MAX, 0)
    if fix is not None:
        vel, cog = _cog_cdeg(fix.vel_ned_m_s[0], fix.vel_ned_m_s[1])
        return enc.gps_raw_int_encode(time_usec(fix.t_s), fix.fix_type, round(fix.lat_deg * 1e7),
                                      round(fix.lon_deg * 1e7), round(fix.alt_m * 1000), _dop(fix.hdop),
                                      _dop(fix.vdop), vel, cog, fix.satellites, 0, _milli(fix.h_acc_m),
                                      _milli(fix.v_acc_m), _milli(fix.s_acc_m_s))
    x = ap.nav_state
    lat, lon, alt, _ = _global(ap)
    vel, cog = _cog_cdeg(x[6], x[7])
    return enc.gps_raw_int_encode(time_usec(ap.t_s), m.GPS_FIX_TYPE_3D_FIX, lat, lon, alt, 80, 120, vel, cog, 12)


def _dop(dop: float) -> int:
    """A dilution of precision as GPS_RAW_INT's eph/epv (x 100, UINT16_MAX: unknown)."""
    return min(UINT16_MAX - 1, round(dop * 100))


def _milli(value: float) -> int:
    """An accuracy (m or m/s) in mm or mm/s for the uint32 extension fields."""
    return min(2**32 - 1, round(value * 1000))


_LANDED = {Landed.ON_GROUND: m.MAV_LANDED_STATE_ON_GROUND, Landed.IN_AIR: m.MAV_LANDED_STATE_IN_AIR,
           Landed.TAKEOFF: m.MAV_LANDED_STATE_TAKEOFF, Landed.LANDING: m.MAV_LANDED_STATE_LANDING}


def extended_sys_state(enc: m.MAVLink, ap: Autopilot) -> Msg:
    return enc.extended_sys_state_encode(m.MAV_VTOL_STATE_UNDEFINED, _LANDED[ap.landed])


INT16_MAX, UINT16_MAX = 32767, 65535
_CHARGE_STATE = {ChargeState.OK: m.MAV_BATTERY_CHARGE_STATE_OK, ChargeState.LOW: m.MAV_BATTERY_CHARGE_STATE_LOW,
                 ChargeState.CRITICAL: m.MAV_BATTERY_CHARGE_STATE_CRITICAL,
                 ChargeState.EMERGENCY: m.MAV_BATTERY_CHARGE_STATE_EMERGENCY}


def _centiamps(current_a: float) -> int:
    """Current in cA, held within int16 (a collapsing pack can exceed 327 A)."""
    return min(INT16_MAX, round(current_a * 100))


def _cell_voltages_mv(r: BatteryReading, n: int) -> tuple[list[int], list[int]]:
    """``voltages`` and ``voltages_ext`` (mV): each cell (all equal, as PX4 fills them) up to 14 cells,
    else the total in cell 0 and its excess over UINT16_MAX - 1 in cell 1 (the MAVLink rule)."""
    if n > 14:
        total = round(r.voltage_v * 1000)
        first = min(total, UINT16_MAX - 1)
        return [first, total - first if total > first else UINT16_MAX] + [UINT16_MAX] * 8, [0] * 4
    cell = max(1, min(UINT16_MAX - 1, round(r.voltage_v / n * 1000)))  # 0 is "not supported" in voltages_ext
    return [cell] * min(n, 10) + [UINT16_MAX] * (10 - min(n, 10)), [cell] * max(0, n - 10) + [0] * (14 - max(n, 10))


def battery_status(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """The pack (autopilot/battery.py): cells, current, consumed mAh and hJ, remaining, time left, charge state."""
    b, r = ap.battery, ap.failures.battery(ap.battery)
    voltages, ext = _cell_voltages_mv(r, b.params.cells)
    faults = ((m.MAV_BATTERY_FAULT_OVER_CURRENT if b.collapsing else 0)
              | (m.MAV_BATTERY_FAULT_DEEP_DISCHARGE if b.deep_discharge or r.remaining <= 0 else 0)
              | (m.MAV_BATTERY_FAULT_INCOMPATIBLE_VOLTAGE if r.voltage_v != b.voltage_v else 0))
    time_left = b.time_remaining_s * (r.remaining / b.remaining if b.remaining > 0 else 0.0)
    return enc.battery_status_encode(0, m.MAV_BATTERY_FUNCTION_ALL, m.MAV_BATTERY_TYPE_LIPO, INT16_MAX, voltages,
                                     _centiamps(b.current_a), round(b.consumed_mah), round(b.energy_j / 100),
                                     round(r.remaining * 100), min(2**31 - 1, round(time_left)),
                                     _CHARGE_STATE[r.charge_state], ext, m.MAV_BATTERY_MODE_UNKNOWN, faults)


def fence_status(enc: m.MAVLink, ap: Autopilot) -> Msg:
    """Breached now or not, how often, of what kind, when (time_boot_ms of the last breach)."""
    breach = ap.fence_breach
    kind = (m.FENCE_BREACH_NONE if breach is None
            else m.FENCE_BREACH_MAXALT if "altitude" in breach else m.FENCE_BREACH_BOUNDARY)
    mitigate = m.FENCE_MITIGATE_UNKNOWN if ap.values["GF_ACTION"] >= 2 else m.FENCE_MITIGATE_NONE  # no VEL_LIMIT
    return enc.fence_status_encode(0 if breach is None else 1, min(UINT16_MAX, ap.fence_breach_count), kind,
                                   time_boot_ms(ap.fence_breach_s) if ap.fence_breach_count else 0, mitigate)


def home_position(enc: m.MAVLink, ap: Autopilot) -> Msg:
    h = ap.home
    return enc.home_position_encode(round(h.lat_deg * 1e7), round(h.lon_deg * 1e7), round(h.alt_m * 1000),
                                    0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)


def vfr_hud(enc: m.MAVLink, ap: Autopilot) -> Msg:
    x = ap.nav_state
    ground = math.hypot(x[6], x[7])
    w_max = ap.controller.mixer.w2_max
    throttle = round(100 * float(np.mean(ap.flight.w**2)) / w_max) if w_max > 0 else 0
    return enc.vfr_hud_encode(ground, ground, _heading_cdeg(x[5]) // 100, min(100, throttle),
                              ap.home.alt_m - x[2], -x[8])


def mission_current(enc: m.MAVLink, ap: Autopilot) -> Msg:
    return enc.mission_current_encode(ap.mission_current, len(ap.mission), ap.mission_state.value,
                                      1 if ap.mode is Mode.MISSION else 0)


def autopilot_version(enc: m.MAVLink, ap: Autopilot) -> Msg:
    major, minor, patch = VERSION
    sw = major << 24 | minor << 16 | patch << 8 | FIRMWARE_TYPE_ALPHA
    return enc.autopilot_version_encode(identity.CAPABILITIES, sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                        0x6D61767175616400 | enc.srcSystem)


BUILDERS: dict[int, Builder] = {
    m.MAVLINK_MSG_ID_HEARTBEAT: heartbeat,
    m.MAVLINK_MSG_ID_SYS_STATUS: sys_status,
    m.MAVLINK_MSG_ID_ATTITUDE: attitude,
    m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: attitude_quaternion,
    m.MAVLINK_MSG_ID_LOCAL_POSITION_NED: local_position_ned,
    m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: global_position_int,
    m.MAVLINK_MSG_ID_GPS_RAW_INT: gps_raw_int,
    m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: extended_sys_state,
    m.MAVLINK_MSG_ID_BATTERY_STATUS: battery_status,
    m.MAVLINK_MSG_ID_HOME_POSITION: home_position,
    m.MAVLINK_MSG_ID_FENCE_STATUS: fence_status,
    m.MAVLINK_MSG_ID_VFR_HUD: vfr_hud,
    m.MAVLINK_MSG_ID_MISSION_CURRENT: mission_current,
    m.MAVLINK_MSG_ID_AUTOPILOT_VERSION: autopilot_version,
    **sensor_telemetry.BUILDERS,
    **offboard.BUILDERS,
}

# Hz on simulation time; between PX4's "normal" (GCS) and "onboard" (API) link rates
DEFAULT_RATES_HZ: dict[int, float] = {
    m.MAVLINK_MSG_ID_SYS_STATUS: 5.0,  # PX4 onboard rate: MAVSDK's health follows home within 0.2 s
    m.MAVLINK_MSG_ID_ATTITUDE: 20.0,
    m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 10.0,
    m.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 10.0,
    m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 10.0,
    m.MAVLINK_MSG_ID_GPS_RAW_INT: 5.0,
    m.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 2.0,
    m.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
    m.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    m.MAVLINK_MSG_ID_FENCE_STATUS: 1.0,
    m.MAVLINK_MSG_ID_VFR_HUD: 4.0,
    m.MAVLINK_MSG_ID_MISSION_CURRENT: 1.0,
    **sensor_telemetry.DEFAULT_RATES_HZ,
    **offboard.DEFAULT_RATES_HZ,
}
GATES: dict[int, Callable[[Autopilot], bool]] = sensor_telemetry.GATES  # streams sent only while their sensor is on


def build(msg_id: int, enc: m.MAVLink, ap: Autopilot) -> Msg:
    return BUILDERS[msg_id](enc, ap)


@dataclass
class _Stream:
    interval_s: float  # <= 0: off
    due_s: float = 0.0


class Streams:
    """Which messages stream at what interval; ``due(t)`` yields those to send now.

    A gated stream (:data:`GATES`) keeps its schedule but is sent only while its gate is open for
    ``ap``; without an autopilot to ask, gated streams stay shut.
    """

    def __init__(self, ap: Autopilot | None = None) -> None:
        self._ap = ap
        self._streams = {mid: _Stream(1.0 / hz) for mid, hz in DEFAULT_RATES_HZ.items()}
        self._next_s = 0.0  # earliest due time of any stream: one comparison per tick

    def stagger(self, phase: float) -> None:
        """Shift every stream by ``phase`` (0..1) of its period after its first message (sent at once, as now):
        the vehicles of a fleet then do not all send on the same tick."""
        for s in self._streams.values():
            if s.interval_s > 0:
                s.due_s = (phase - 1.0) * s.interval_s
        self._next_s = 0.0

    def available(self, msg_id: int) -> bool:
        """False for a gated message whose sensor is off (REQUEST_MESSAGE should then be DENIED)."""
        gate = GATES.get(msg_id)
        return gate is None or (self._ap is not None and gate(self._ap))

    @property
    def next_s(self) -> float:
        """The simulated time at which the next stream falls due."""
        return self._next_s

    def due(self, t_s: float) -> list[int]:
        if t_s < self._next_s:
            return []
        out = []
        next_s = math.inf
        for mid, s in self._streams.items():
            if s.interval_s <= 0:
                continue
            if t_s >= s.due_s:
                if mid not in GATES or self.available(mid):
                    out.append(mid)
                nxt = s.due_s + s.interval_s
                s.due_s = nxt if nxt > t_s else t_s + s.interval_s  # no burst after a jump
            next_s = min(next_s, s.due_s)
        self._next_s = next_s  # one pass: the scheduler runs whenever anything is due
        return out

    def set_interval(self, msg_id: int, interval_us: float, t_s: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: 0 default, -1 off, > 0 microseconds; False if not streamable."""
        if msg_id not in BUILDERS or msg_id == m.MAVLINK_MSG_ID_HEARTBEAT:
            return False
        if interval_us == 0:
            hz = DEFAULT_RATES_HZ.get(msg_id, 0.0)
            interval = 1.0 / hz if hz > 0 else -1.0
        elif interval_us < 0:
            interval = -1.0
        else:
            interval = interval_us * 1e-6
        self._streams[msg_id] = _Stream(interval, t_s)
        self._next_s = min(self._next_s, t_s)
        return True

    def interval_us(self, msg_id: int) -> int:
        s = self._streams.get(msg_id)
        return -1 if s is None or s.interval_s <= 0 else round(s.interval_s * 1e6)
