"""Flight logs: one ULog per flight, from arming to disarming (PX4's ``SDLOG_MODE`` 0), and the log protocol.

On arming the service opens ``<log_dir>/<YYYY-MM-DD>/<HH_MM_SS>.ulg`` (PX4's layout, UTC from the
simulated clock: ``ap.epoch_unix_s + ap.t_s``) and records PX4's topics, with PX4's field names and
types, at PX4's logger intervals (:data:`SCHEDULE`), plus every STATUSTEXT as a logged string. On
disarming (a crash disarms too) it writes a last ``vehicle_status`` and closes the file after the
loop iteration, so the closing STATUSTEXTs are in it; a file still open when the process exits is
flushed and closed then. Logs are served by :class:`mavquad.mavlink.log_protocol.LogProtocol`.

The per-tick cost is one comparison: :meth:`FlightLog.on_sim_tick` returns unless simulated time has
reached the next due sample (or, while not logging, the next look at the arming state, at 50 Hz).
The recorded state is what the autopilot knows (``ap.x``): its estimate when it flies on the
estimator (``mavquad sim --noise on``), with the valid flags of the estimate's health, and then the
truth beside it in PX4 SITL's ``*_groundtruth`` topics (same layouts, same intervals); with exact
sensors the state is the truth, every valid flag is set and no groundtruth topic is written.
"""

from __future__ import annotations

import atexit
import contextlib
import logging
import math
import platform
from collections.abc import Callable
from typing import TYPE_CHECKING, BinaryIO

import mavquad
from mavquad.autopilot.modes import Mode
from mavquad.autopilot.tunables import TUNABLES
from mavquad.autopilot.vehicle import Autopilot
from mavquad.control.reference import AttitudeSetpoint, Setpoint
from mavquad.mavlink.link import Address
from mavquad.mavlink.link import mavlink2 as m
from mavquad.mavlink.log_protocol import LogProtocol, LogStore
from mavquad.mavlink.telemetry import FIRMWARE_TYPE_ALPHA, VERSION
from mavquad.mavlink.units import quaternion, time_usec
from mavquad.ulog import Topic, ULogWriter

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["GROUNDTRUTH", "NAV_STATE", "SCHEDULE", "TOPICS", "FlightLog"]

log = logging.getLogger("mavquad.vehicle")

ARM_CHECK_S = 0.02  # simulated seconds between looks at the arming state while not logging
FLUSH_S = 1.0  # wall seconds between flushes to disk
ARMED, DISARMED = 2, 1  # vehicle_status.arming_state
ROTARY_WING = 1  # vehicle_status.vehicle_type
BUFFER_BYTES = 1 << 16
_LEVEL = {"emergency": 0, "alert": 1, "critical": 2, "error": 3, "warning": 4, "notice": 5, "info": 6, "debug": 7}

# vehicle_status.nav_state (PX4's NAVIGATION_STATE_*) of each mode
NAV_STATE: dict[Mode, int] = {
    Mode.ALTCTL: 1, Mode.POSCTL: 2, Mode.MISSION: 3, Mode.HOLD: 4, Mode.RTL: 5, Mode.OFFBOARD: 14,
    Mode.STABILIZED: 15, Mode.TAKEOFF: 17, Mode.LAND: 18, Mode.FOLLOW_ME: 19, Mode.ORBIT: 21,
}

# PX4's msg/*.msg fields that this vehicle has, in .msg order (mavquad.ulog lays them out as PX4 does)
_LOCAL_POSITION_FIELDS = (
    ("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"),
    ("bool", "xy_valid"), ("bool", "z_valid"), ("bool", "v_xy_valid"), ("bool", "v_z_valid"),
    ("float", "x"), ("float", "y"), ("float", "z"),
    ("float", "vx"), ("float", "vy"), ("float", "vz"), ("float", "z_deriv"),
    ("float", "ax"), ("float", "ay"), ("float", "az"),
    ("float", "heading"), ("bool", "heading_good_for_control"),
    ("bool", "xy_global"), ("bool", "z_global"), ("uint64_t", "ref_timestamp"),
    ("double", "ref_lat"), ("double", "ref_lon"), ("float", "ref_alt"))
LOCAL_POSITION = Topic("vehicle_local_position", _LOCAL_POSITION_FIELDS)
_GLOBAL_POSITION_FIELDS = (
    ("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("double", "lat"), ("double", "lon"),
    ("float", "alt"), ("bool", "lat_lon_valid"), ("bool", "alt_valid"))
GLOBAL_POSITION = Topic("vehicle_global_position", _GLOBAL_POSITION_FIELDS)
_ATTITUDE_FIELDS = (("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[4]", "q"))
ATTITUDE = Topic("vehicle_attitude", _ATTITUDE_FIELDS)
_ANGULAR_VELOCITY_FIELDS = (("uint64_t", "timestamp"), ("uint64_t", "timestamp_sample"), ("float[3]", "xyz"))
ANGULAR_VELOCITY = Topic("vehicle_angular_velocity", _ANGULAR_VELOCITY_FIELDS)
ACTUATOR_OUTPUTS = Topic("actuator_outputs", (
    ("uint64_t", "timestamp"), ("uint32_t", "noutputs"), ("float[16]", "output")))
BATTERY_STATUS = Topic("battery_status", (
    ("uint64_t", "timestamp"), ("uint8_t", "id"), ("bool", "connected"), ("float", "voltage_v"),
    ("float", "current_a"), ("float", "discharged_mah"), ("float", "remaining"), ("uint8_t", "cell_count")))
VEHICLE_STATUS = Topic("vehicle_status", (
    ("uint64_t", "timestamp"), ("uint64_t", "armed_time"), ("uint64_t", "takeoff_time"), ("uint8_t", "arming_state"),
    ("uint64_t", "nav_state_timestamp"), ("uint8_t", "nav_state"), ("uint8_t", "vehicle_type"), ("bool", "is_vtol"),
    ("uint8_t", "system_type"), ("uint8_t", "system_id"), ("uint8_t", "component_id")))
LOCAL_POSITION_SETPOINT = Topic("vehicle_local_position_setpoint", (
    ("uint64_t", "timestamp"), ("float", "x"), ("float", "y"), ("float", "z"), ("float", "yaw"),
    ("float", "vx"), ("float", "vy"), ("float", "vz")))
TOPICS = (LOCAL_POSITION, GLOBAL_POSITION, ATTITUDE, ANGULAR_VELOCITY, ACTUATOR_OUTPUTS, BATTERY_STATUS,
          VEHICLE_STATUS, LOCAL_POSITION_SETPOINT)
# the truth beside the estimate (PX4 SITL's names): estimate topic -> its groundtruth twin
GROUNDTRUTH: dict[str, Topic] = {
    t.name: Topic(f"{t.name}_groundtruth", fields) for t, fields in (
        (LOCAL_POSITION, _LOCAL_POSITION_FIELDS), (GLOBAL_POSITION, _GLOBAL_POSITION_FIELDS),
        (ATTITUDE, _ATTITUDE_FIELDS), (ANGULAR_VELOCITY, _ANGULAR_VELOCITY_FIELDS))}

# simulated milliseconds between samples: PX4's default logger intervals (logged_topics.cpp), but angular
# velocity with the attitude (PX4: 20 ms), which keeps every sample on a 50 ms grid and logging at a few
# per cent of a controller tick; vehicle_status also on every arming or mode change
SCHEDULE: dict[str, int] = {
    "vehicle_local_position": 100, "vehicle_global_position": 200, "vehicle_attitude": 50,
    "vehicle_angular_velocity": 50, "actuator_outputs": 100, "battery_status": 200, "vehicle_status": 500,
    "vehicle_local_position_setpoint": 100,
}
STEP_MS = math.gcd(*SCHEDULE.values())
_STATUS_ID = TOPICS.index(VEHICLE_STATUS)


def _cycle() -> tuple[tuple[tuple[int, ...], int], ...]:
    """For each step of STEP_MS in one cycle: the topics due then, and the steps to the next one with any."""
    steps = [SCHEDULE[t.name] // STEP_MS for t in TOPICS]
    n = math.lcm(*steps)
    due = [tuple(i for i, s in enumerate(steps) if k % s == 0) for k in range(n)]
    return tuple((due[k], next(j for j in range(1, n + 1) if due[(k + j) % n])) for k in range(n))


CYCLE = _cycle()  # step 0 of each cycle (1 s) also writes a sync message


def _us(t_s: float | None) -> int:
    return 0 if t_s is None else time_usec(t_s)


class _Recorder:
    """One open log: the writer, where it is in the schedule, and the little state some samples need."""

    def __init__(self, srv: VehicleServer, file: BinaryIO) -> None:
        self.ap: Autopilot = srv.ap
        self.file = file
        self.sysid, self.compid = srv.link.sysid, srv.link.compid
        ap = self.ap
        t = ap.t_s
        truth = ap.estimation is not None  # flying on the estimate: the truth goes beside it
        topics = TOPICS + tuple(GROUNDTRUTH.values()) if truth else TOPICS
        self.writer = ULogWriter(file, time_usec(t), topics, _info(), _params(ap))
        self.finished = False
        build: dict[str, Callable[[int, list[float]], tuple[object, ...]]] = {
            "vehicle_local_position": self._local_position, "vehicle_global_position": self._global_position,
            "vehicle_attitude": self._attitude, "vehicle_angular_velocity": self._angular_velocity,
            "actuator_outputs": self._actuator_outputs, "battery_status": self._battery_status,
            "vehicle_status": self._vehicle_status, "vehicle_local_position_setpoint": self._setpoint}
        self._build = [build[topic.name] for topic in TOPICS]
        self._emit = [self.writer.emitter(i) for i in range(len(topics))]
        truth_build: dict[str, Callable[[int, list[float]], tuple[object, ...]]] = {
            "vehicle_local_position": self._true_local_position, "vehicle_global_position": self._true_global_position,
            "vehicle_attitude": self._attitude, "vehicle_angular_velocity": self._angular_velocity}
        # estimate topic index -> (its groundtruth topic index, builder)
        names = [t.name for t in TOPICS]
        self._truth = {names.index(name): (len(TOPICS) + k, truth_build[name])
                       for k, name in enumerate(GROUNDTRUTH)} if truth else {}
        self._t0 = t
        self._step = 0  # of STEP_MS since the log opened: CYCLE[self._step % len(CYCLE)] is due next
        self._armed, self._mode = ap.armed, ap.mode
        self._mode_since_us = time_usec(t)
        # (t, vx, vy, vz) of the last local position sample: of the estimate [0] and of the truth [1]
        self._last_vel = [(t, float(x[6]), float(x[7]), float(x[8])) for x in (ap.x, ap.truth)]

    # ------------------------------------------------------------------ samples (values in .msg order)
    def _valid(self) -> tuple[bool, bool]:
        """(horizontal, vertical) validity of the known state: a diverged estimate has neither, one without
        GPS no horizontal position or velocity (PX4's xy_valid / v_xy_valid); the truth has both."""
        est = self.ap.estimation
        if est is None:
            return True, True
        h = est.health
        return not (h.diverged or h.no_gps), not h.diverged

    def _local_position(self, t_us: int, x: list[float], source: int = 0,
                        valid: tuple[bool, bool] | None = None) -> tuple[object, ...]:
        """``source`` 0: the estimate, 1: the truth (each keeps its own last velocity for the acceleration)."""
        ap = self.ap
        t, vx, vy, vz = ap.t_s, x[6], x[7], x[8]
        t0, vx0, vy0, vz0 = self._last_vel[source]
        dt = t - t0
        ax, ay, az = ((vx - vx0) / dt, (vy - vy0) / dt, (vz - vz0) / dt) if dt > 0 else (0.0, 0.0, 0.0)
        self._last_vel[source] = (t, vx, vy, vz)
        home = ap.home
        xy, z = self._valid() if valid is None else valid
        return (t_us, t_us, xy, z, xy, z, x[0], x[1], x[2], vx, vy, vz, vz, ax, ay, az,
                math.remainder(x[5], 2 * math.pi), z, xy, z, 0, home.lat_deg, home.lon_deg, home.alt_m)

    def _true_local_position(self, t_us: int, x: list[float]) -> tuple[object, ...]:
        return self._local_position(t_us, x, 1, (True, True))

    def _global_position(self, t_us: int, x: list[float], valid: tuple[bool, bool] | None = None) -> tuple[object, ...]:
        ap = self.ap
        lat, lon = ap.home.to_global(x[0], x[1])
        xy, z = self._valid() if valid is None else valid
        return (t_us, t_us, lat, lon, ap.home.alt_m - x[2], xy, z)

    def _true_global_position(self, t_us: int, x: list[float]) -> tuple[object, ...]:
        return self._global_position(t_us, x, (True, True))

    def _attitude(self, t_us: int, x: list[float]) -> tuple[object, ...]:
        return (t_us, t_us, *quaternion(x[3], x[4], x[5]))

    def _angular_velocity(self, t_us: int, x: list[float]) -> tuple[object, ...]:
        return (t_us, t_us, x[9], x[10], x[11])

    def _actuator_outputs(self, t_us: int, x: list[float]) -> tuple[object, ...]:
        w = self.ap.flight.w  # signed rotor speeds, rad/s (the toolbox's convention)
        return (t_us, 4, w[0], w[1], w[2], w[3], *_UNUSED_OUTPUTS)

    def _battery_status(self, t_us: int, x: list[float]) -> tuple[object, ...]:
        b = self.ap.battery
        return (t_us, 1, True, b.voltage_v, b.current_a, b.consumed_mah, b.remaining, b.params.cells)

    def _vehicle_status(self, t_us: int, x: list[float] | None = None) -> tuple[object, ...]:
        ap = self.ap
        return (t_us, _us(ap.armed_at_s), _us(ap.takeoff_at_s), ARMED if ap.armed else DISARMED,
                self._mode_since_us, NAV_STATE[ap.mode], ROTARY_WING, False, m.MAV_TYPE_QUADROTOR,
                self.sysid, self.compid)

    def _setpoint(self, t_us: int, x: list[float]) -> tuple[object, ...]:
        sp = self.ap.setpoint  # NaN where the controller tracks an attitude or rates (PX4: unset)
        if isinstance(sp, Setpoint):
            (n, e, d), (vn, ve, vd) = sp.pos_ned, sp.vel_ned
            return (t_us, n, e, d, sp.yaw_rad, vn, ve, vd)
        yaw = sp.yaw_rad if isinstance(sp, AttitudeSetpoint) else math.nan
        return (t_us, math.nan, math.nan, math.nan, yaw, math.nan, math.nan, math.nan)

    # ------------------------------------------------------------------ writing
    def write_due(self) -> float:
        """Write the topics due now (and vehicle_status on a change); the simulated time of the next step."""
        ap = self.ap
        t = ap.t_s
        n, t0, step_s = len(CYCLE), self._t0, STEP_MS / 1000
        step = self._step
        topics, gap = CYCLE[step % n]
        sync = step % n == 0
        step += gap
        if t0 + step * step_s <= t:  # a tick longer than a step (a low controller rate): each topic once
            due = set(topics)
            while t0 + step * step_s <= t:
                more, gap = CYCLE[step % n]
                due.update(more)
                sync = sync or step % n == 0
                step += gap
            topics = tuple(sorted(due))
        self._step = step
        t_us = time_usec(t)
        if ap.mode is not self._mode or ap.armed is not self._armed:
            if ap.mode is not self._mode:
                self._mode, self._mode_since_us = ap.mode, t_us
            self._armed = ap.armed
            if _STATUS_ID not in topics:
                topics = (*topics, _STATUS_ID)
        x, emit, build, truth = ap.x.tolist(), self._emit, self._build, self._truth
        true_x = ap.truth.tolist() if truth else x
        for i in topics:
            emit[i](build[i](t_us, x))
            twin = truth.get(i)
            if twin is not None:
                emit[twin[0]](twin[1](t_us, true_x))
        if sync:
            self.writer.sync()
        return t0 + step * step_s

    def finish(self) -> None:
        """The vehicle disarmed: a last vehicle_status, then nothing more but STATUSTEXTs."""
        t_us = time_usec(self.ap.t_s)
        if self.ap.mode is not self._mode:
            self._mode_since_us = t_us
        self.writer.data(_STATUS_ID, self._vehicle_status(t_us))
        self.finished = True

    def text(self, text: str, severity: str) -> None:
        self.writer.text(_LEVEL.get(severity, 6), time_usec(self.ap.t_s), text)


_UNUSED_OUTPUTS = (0.0,) * 12


def _info() -> dict[str, str | tuple[str, int]]:
    """The information messages PX4 writes that describe this vehicle (Flight Review reads them)."""
    major, minor, patch = VERSION
    return {"sys_name": "mavquad", "ver_sw": mavquad.__version__,
            "ver_sw_release": ("uint32_t", major << 24 | minor << 16 | patch << 8 | FIRMWARE_TYPE_ALPHA),
            "ver_hw": "SITL", "sys_os_name": platform.system(), "sys_toolchain": platform.python_implementation(),
            "sys_toolchain_ver": platform.python_version(), "time_ref_utc": ("int32_t", 0)}


def _params(ap: Autopilot) -> dict[str, int | float]:
    """The tunables the vehicle has (as the parameter protocol lists them), and MAV_TYPE for Flight Review."""
    values: dict[str, int | float] = {"MAV_TYPE": m.MAV_TYPE_QUADROTOR}
    for t in TUNABLES:
        v = ap.values[t.name]
        if not math.isnan(v):
            values[t.name] = int(v) if t.is_int else float(v)
    return values


class FlightLog:
    """The flight logger and the log protocol: one microservice (``SERVICES``)."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.ap = srv.ap
        self.store = LogStore(srv.log_dir) if srv.log_dir is not None else None
        self.protocol = LogProtocol(srv, self.store)
        self.handlers: dict[str, Callable[[m.MAVLink_message, Address], None]] = dict(self.protocol.handlers)
        self._rec: _Recorder | None = None
        self._next_s = 0.0 if self.store is not None else math.inf
        self._flush_wall = 0.0
        self._skip_flight = -1  # a flight whose log failed: not retried
        srv.text_listeners.append(self.on_text)

    @property
    def recording(self) -> bool:
        return self._rec is not None

    # ------------------------------------------------------------------ hooks
    def on_sim_tick(self) -> None:
        """After every simulation tick: one comparison unless something is due."""
        if self.ap.flight.t_s < self._next_s:  # ap.t_s without the property call
            return
        self._guard(self._step)

    def on_text(self, text: str, severity: str) -> None:
        """Every STATUSTEXT: a logged string (and the arming one opens the log at once)."""
        if self.store is not None:
            self._guard(lambda: self._on_text(text, severity))

    def tick(self, wall_s: float) -> None:
        """Once per loop iteration: close a finished log, flush now and then, serve the log protocol."""
        rec = self._rec
        if rec is not None:
            if rec.finished:
                self._guard(self.close)
                self._next_s = self.ap.t_s + ARM_CHECK_S
            elif wall_s >= self._flush_wall:
                self._guard(rec.file.flush)
                self._flush_wall = wall_s + FLUSH_S
        self.protocol.tick(wall_s)

    # ------------------------------------------------------------------ state
    def _step(self) -> None:
        ap, rec = self.ap, self._rec
        if rec is None:
            if ap.armed:
                self._open()
            self._next_s = self._rec.write_due() if self._rec is not None else ap.t_s + ARM_CHECK_S
        elif ap.armed:
            self._next_s = rec.write_due()
        else:
            rec.finish()
            self._next_s = math.inf  # closed in tick(), after this iteration's STATUSTEXTs

    def _on_text(self, text: str, severity: str) -> None:
        if self._rec is None and self.ap.armed:
            self._open()
            if self._rec is not None:
                self._next_s = self.ap.t_s  # first samples on the next tick
        if self._rec is not None:
            self._rec.text(text, severity)

    def _open(self) -> None:
        ap, store = self.ap, self.store
        if store is None or ap.values["SDLOG_MODE"] < 0 or ap.flight_number == self._skip_flight:
            return
        self._skip_flight = ap.flight_number  # one attempt per flight
        path = store.new_path(ap.epoch_unix_s + ap.t_s)
        file = path.open("wb", buffering=BUFFER_BYTES)
        try:
            self._rec = _Recorder(self.srv, file)
        except Exception:
            file.close()
            path.unlink(missing_ok=True)
            raise
        store.active = path
        atexit.register(self.close)
        log.info("logging to %s", path)

    def close(self) -> None:
        """Flush and close the log being written (disarmed, or the process is ending)."""
        rec, self._rec = self._rec, None
        if rec is None:
            return
        atexit.unregister(self.close)
        if self.store is not None:
            self.store.active = None
        rec.file.close()

    def _guard(self, action: Callable[[], object]) -> None:
        """Logging never stops the vehicle: a failure ends this flight's log, says so once, and flying goes on."""
        try:
            action()
        except Exception as exc:
            if isinstance(exc, OSError):  # the disk: a line, not a traceback
                log.warning("flight log failed: %s", exc)
            else:
                log.exception("flight log failed")
            with contextlib.suppress(OSError):
                self.close()
            self._next_s = self.ap.t_s + ARM_CHECK_S
            self.srv.statustext(f"Logging failed: {exc}", "warning")
