"""MAV_CMD_PREFLIGHT_CALIBRATION: PX4's calibration sequences as STATUSTEXT, paced on wall time.

The command is ACKed at once (ACCEPTED) and the sequence that PX4's commander would print follows,
from :meth:`Calibration.tick`, over a second or two of wall time: ``[cal] calibration started: 2
<sensor>``, ``[cal] progress <N>`` steps and ``[cal] calibration done: <sensor>`` (the strings
QGroundControl and MAVSDK's calibration plugin parse). Gyro (param1 = 1), magnetometer (param2 = 1),
accelerometer (param5 = 1) and level horizon (param5 = 2) are served; the other sensors are
UNSUPPORTED. Accelerometer and magnetometer calibrations want the vehicle on all six sides: the
simulated vehicle is taken through them without being turned (down first, where it sits, then
PX4's order), each side "detected" at once and measured as ideal gravity. Level horizon fails as
PX4's does when the vehicle is tilted by more than 0.8 rad. As PX4: refused (TEMPORARILY_REJECTED)
while armed or while another calibration runs; all of params 1..6 zero cancels a running one
(``[cal] calibration cancelled``) and is otherwise a no-op; NaN counts as 0 (not asked), an infinity is
DENIED. Arming during a calibration fails it.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from typing import TYPE_CHECKING

from mavquad.mavlink.link import mavlink2 as m

if TYPE_CHECKING:
    from mavquad.mavlink.command_args import Command
    from mavquad.mavlink.server import Handler, VehicleServer

__all__ = ["Calibration", "preflight_calibration"]

ONE_G = 9.80665  # PX4's CONSTANTS_ONE_G, m/s^2
MAX_TILT_RAD = 0.8  # level horizon: larger mean roll or pitch fails (PX4 do_level_calibration)
STEP_S = 0.025  # wall time between two messages of a sequence
GYRO_STEP_S = 0.07  # 20 progress steps, about 1.4 s (PX4 reports every 5 %)
LEVEL_STEP_S = 0.1  # 0, 20 .. 100 %, about 0.6 s (PX4 measures for 0.5 s)
MEASURE_S = 0.1  # one side's measurement
SIDES = ("back", "front", "left", "right", "up", "down")  # PX4's orientation order
ORDER = ("down", "back", "front", "left", "right", "up")  # the vehicle sits on its "down" side
GRAVITY_FRD = {"back": (ONE_G, 0.0, 0.0), "front": (-ONE_G, 0.0, 0.0), "left": (0.0, ONE_G, 0.0),
               "right": (0.0, -ONE_G, 0.0), "up": (0.0, 0.0, ONE_G), "down": (0.0, 0.0, -ONE_G)}

Step = tuple[float, str, str]  # (wall time after the previous step, text, severity)


def _progress(percent: int, delay: float) -> Step:
    return delay, f"[cal] progress <{percent}>", "info"


def gyro_steps() -> list[Step]:
    return [(0.0, "[cal] calibration started: 2 gyro", "info"),
            *(_progress(p, GYRO_STEP_S) for p in range(5, 101, 5)),
            (STEP_S, "[cal] calibration done: gyro", "info")]


def level_steps(roll_rad: float, pitch_rad: float) -> list[Step]:
    steps = [(0.0, "[cal] calibration started: 2 level", "info"),
             *(_progress(p, LEVEL_STEP_S if p else 0.0) for p in range(0, 81, 20)), _progress(100, LEVEL_STEP_S)]
    excess = "roll" if abs(roll_rad) > MAX_TILT_RAD else "pitch" if abs(pitch_rad) > MAX_TILT_RAD else ""
    if excess:
        return [*steps, (STEP_S, f"excess {excess} angle", "critical"),
                (STEP_S, "[cal] calibration failed: level", "critical")]
    return [*steps, (STEP_S, "[cal] calibration done: level", "info")]


Measure = Callable[[str, int], list[Step]]  # (side, sides done including this one) -> steps


def _sided(sensor: str, measure: Measure, after: Measure | None = None) -> list[Step]:
    """The six-side routine (PX4 calibrate_from_orientation): ``measure`` a side, then ``after`` it is done."""
    steps: list[Step] = [(0.0, f"[cal] calibration started: 2 {sensor}", "info")]
    done: list[str] = []
    for n, side in enumerate(ORDER, 1):
        pending = " ".join(s for s in SIDES if s not in done)
        steps += [(STEP_S, f"[cal] pending: {pending}", "info"),
                  (STEP_S, "[cal] hold vehicle still on a pending side", "info"),
                  (STEP_S, f"[cal] {side} orientation detected", "info"),
                  *measure(side, n),
                  (STEP_S, f"[cal] {side} side done, rotate to a different side", "info"),
                  *(after(side, n) if after else ())]
        done.append(side)
    return [*steps, (STEP_S, f"[cal] calibration done: {sensor}", "info")]


def accel_steps() -> list[Step]:
    def measure(side: str, n: int) -> list[Step]:
        x, y, z = GRAVITY_FRD[side]
        return [(STEP_S, f"[cal] Hold still, measuring {side} side", "info"),
                (MEASURE_S, f"[cal] {side} side result: [{x:.3f} {y:.3f} {z:.3f}]", "info"),
                _progress(17 * n, STEP_S)]  # PX4 reports 17 % a side (102 after the sixth)
    return _sided("accel", measure)


def mag_steps() -> list[Step]:
    sides = len(ORDER)

    def measure(side: str, n: int) -> list[Step]:
        base = 100 * (n - 1) // sides
        return [(MEASURE_S / 3, f"[cal] {side} side calibration: progress <{base + k * 100 // (3 * sides)}>",
                 "info") for k in (1, 2, 3)]

    def after(side: str, n: int) -> list[Step]:
        return [_progress(100 * n // sides, STEP_S)]
    return _sided("mag", measure, after)


class Calibration:
    """The running calibration's remaining messages, sent from :meth:`tick` when due."""

    def __init__(self, srv: VehicleServer) -> None:
        self.srv = srv
        self.sensor: str | None = None  # the calibration running, None when idle
        self._due: deque[tuple[float, str, str]] = deque()  # (wall time, text, severity)
        self.handlers: dict[str, Handler] = {}

    @property
    def busy(self) -> bool:
        return self.sensor is not None

    def start(self, sensor: str, steps: list[Step]) -> None:
        t = self.srv.clock.wall_s()
        self.sensor = sensor
        for delay, text, severity in steps:
            t += delay
            self._due.append((t, text, severity))

    def stop(self, text: str) -> None:
        """End the running calibration with ``text`` (critical), sent at the next tick, after the ACK."""
        self.sensor = None
        self._due.clear()
        self._due.append((self.srv.clock.wall_s(), text, "critical"))

    def tick(self, wall_s: float) -> None:
        if not self._due:
            return
        if self.sensor is not None and self.srv.ap.armed:
            self.stop(f"[cal] calibration failed: {self.sensor}: armed")
        while self._due and self._due[0][0] <= wall_s:
            _, text, severity = self._due.popleft()
            self.srv.statustext(text, severity)
        if not self._due:
            self.sensor = None


def _service(srv: VehicleServer) -> Calibration:
    return next(s for s in srv.services if isinstance(s, Calibration))


def preflight_calibration(srv: VehicleServer, c: Command) -> tuple[int, str]:
    """MAV_CMD_PREFLIGHT_CALIBRATION (241), PX4's parameter meanings and refusals."""
    if any(math.isinf(v) for v in c.p):
        return m.MAV_RESULT_DENIED, "Calibration: parameters must be finite"
    p = [0 if math.isnan(v) else int(v) for v in c.p]  # NaN: not asked (MAVSDK leaves 6 and 7 so); PX4 truncates
    cal = _service(srv)
    if srv.ap.armed:
        return m.MAV_RESULT_TEMPORARILY_REJECTED, "Calibration denied: vehicle armed"
    if not any(p[:6]):
        if cal.busy:
            cal.stop("[cal] calibration cancelled")
        return m.MAV_RESULT_ACCEPTED, ""
    if cal.busy:
        return m.MAV_RESULT_TEMPORARILY_REJECTED, f"Calibration denied: {cal.sensor} calibration running"
    ap = srv.ap
    if p[0] == 1:
        cal.start("gyro", gyro_steps())
    elif p[1] == 1:
        cal.start("mag", mag_steps())
    elif p[4] == 1:
        cal.start("accel", accel_steps())
    elif p[4] == 2:
        cal.start("level", level_steps(float(ap.x[3]), float(ap.x[4])))
    else:
        return (m.MAV_RESULT_UNSUPPORTED,
                "Calibration: only gyro (p1=1), mag (p2=1), accel (p5=1), level (p5=2)")
    return m.MAV_RESULT_ACCEPTED, ""

