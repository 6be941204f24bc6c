"""MAV_CMD_INJECT_FAILURE: param1 FAILURE_UNIT, param2 FAILURE_TYPE, param3 instance (0: all).

Enabled by SYS_FAILURE_EN = 1 (PX4's parameter; otherwise DENIED, as PX4). A unit or type this
vehicle cannot fail is UNSUPPORTED; a malformed parameter DENIED. The failures themselves live in
:mod:`mavquad.autopilot.failures`; docs/safety.md says what each one does.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mavquad.autopilot.failures import Kind, Unit
from mavquad.mavlink.command_args import Command, Result, denied, integer
from mavquad.mavlink.link import mavlink2 as m

if TYPE_CHECKING:
    from mavquad.mavlink.server import VehicleServer

__all__ = ["inject_failure"]

UNITS: dict[int, Unit] = {
    m.FAILURE_UNIT_SENSOR_GYRO: Unit.GYRO, m.FAILURE_UNIT_SENSOR_ACCEL: Unit.ACCEL,
    m.FAILURE_UNIT_SENSOR_GPS: Unit.GPS, m.FAILURE_UNIT_SYSTEM_BATTERY: Unit.BATTERY,
    m.FAILURE_UNIT_SYSTEM_MOTOR: Unit.MOTOR, m.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL: Unit.LINK,
}
KINDS: dict[int, Kind] = {
    m.FAILURE_TYPE_OK: Kind.OK, m.FAILURE_TYPE_OFF: Kind.OFF, m.FAILURE_TYPE_STUCK: Kind.STUCK,
    m.FAILURE_TYPE_GARBAGE: Kind.GARBAGE, m.FAILURE_TYPE_WRONG: Kind.WRONG, m.FAILURE_TYPE_SLOW: Kind.SLOW,
    m.FAILURE_TYPE_DELAYED: Kind.DELAYED, m.FAILURE_TYPE_INTERMITTENT: Kind.INTERMITTENT,
}


def inject_failure(srv: VehicleServer, c: Command) -> Result:
    unit_no = integer(c.p[0], "Inject failure: unit", 0, 255)
    kind_no = integer(c.p[1], "Inject failure: type", 0, 255)
    instance = integer(c.p[2], "Inject failure: instance", 0, 255)
    if srv.ap.values["SYS_FAILURE_EN"] != 1:
        return denied("Failure injection disabled (SYS_FAILURE_EN = 0)")
    unit, kind = UNITS.get(unit_no), KINDS.get(kind_no)
    if unit is None or kind is None:
        return m.MAV_RESULT_UNSUPPORTED, f"Failure unit {unit_no} type {kind_no} not supported"
    if unit is Unit.MOTOR and instance > srv.ap.failures.rotors:
        return denied(f"Inject failure: motor {instance} does not exist (1..{srv.ap.failures.rotors}, 0 all)")
    reason = srv.ap.failures.inject(unit, kind, instance)
    if reason is not None:
        return m.MAV_RESULT_UNSUPPORTED, reason
    which = f" {instance}" if instance else ""
    srv.ap.events.append(("warning" if kind is not Kind.OK else "info", f"Failure injected: {unit.value}{which} "
                                                                        f"{kind.value}"))
    return m.MAV_RESULT_ACCEPTED, ""
