"""Injected failures as data (MAV_CMD_INJECT_FAILURE, PX4's ``failure`` command), and what each one does.

A failure is a (unit, instance) with a kind; :class:`Failures` holds the active ones and answers
the questions the vehicle asks: which rotors are dead (their command is forced to 0 before the
physics), whether GPS, gyro, accelerometer or the link are off, and what the battery reports. See
docs/safety.md for the effect of each. Kinds mirror MAVLink's FAILURE_TYPE (without its numbers).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from mavquad.autopilot.battery import Battery, ChargeState
from mavquad.state import FloatArray

__all__ = ["SUPPORTED", "BatteryReading", "Failures", "Kind", "Unit"]


class Unit(enum.Enum):
    GYRO = "gyro"
    ACCEL = "accel"
    GPS = "gps"
    BATTERY = "battery"
    MOTOR = "motor"
    LINK = "mavlink_signal"


class Kind(enum.Enum):
    OK = "ok"
    OFF = "off"
    STUCK = "stuck"
    GARBAGE = "garbage"
    WRONG = "wrong"
    SLOW = "slow"
    DELAYED = "delayed"
    INTERMITTENT = "intermittent"


# what can be injected: battery OFF = empty (PX4's simulated battery), STUCK = stuck at LOW, WRONG = wrong voltage
SUPPORTED: dict[Unit, frozenset[Kind]] = {
    Unit.GYRO: frozenset({Kind.OK, Kind.OFF}), Unit.ACCEL: frozenset({Kind.OK, Kind.OFF}),
    Unit.GPS: frozenset({Kind.OK, Kind.OFF}), Unit.MOTOR: frozenset({Kind.OK, Kind.OFF}),
    Unit.LINK: frozenset({Kind.OK, Kind.OFF}),
    Unit.BATTERY: frozenset({Kind.OK, Kind.OFF, Kind.STUCK, Kind.WRONG}),
}
WRONG_VOLTAGE_FACTOR = 0.5  # a battery with a WRONG failure reports this fraction of its voltage


@dataclass(frozen=True, slots=True)
class BatteryReading:
    """What the battery monitor reports (may differ from the pack under an injected failure)."""

    voltage_v: float
    remaining: float
    charge_state: ChargeState
    healthy: bool


@dataclass
class Failures:
    """The active failures; ``instance`` 0 means every instance of the unit (MAVLink's convention)."""

    rotors: int = 4
    active: dict[tuple[Unit, int], Kind] = field(default_factory=dict)
    motor_mask: FloatArray | None = None  # 1 for a working rotor, 0 for a dead one; None: all work
    link_off: bool = False  # the MAVLink link failed: kept with the mask, read for every message sent

    def inject(self, unit: Unit, kind: Kind, instance: int) -> str | None:
        """Apply one failure (OK restores the unit; a motor ``instance`` is 1..rotors); the reason when
        this kind cannot be injected into this unit, else None."""
        if kind not in SUPPORTED[unit]:
            return f"Failure {unit.value} {kind.value} not supported"
        if kind is Kind.OK:
            for key in [k for k in self.active if k[0] is unit and (instance == 0 or k[1] in (0, instance))]:
                del self.active[key]
        else:
            self.active[(unit, instance)] = kind
        self._update_derived()
        return None

    def clear(self) -> None:
        self.active.clear()
        self._update_derived()

    def _update_derived(self) -> None:
        """The link flag and the motor mask, recomputed when the failures change (not per tick or message)."""
        self.link_off = self.off(Unit.LINK)
        dead = {i for (u, i), k in self.active.items() if u is Unit.MOTOR and k is Kind.OFF}
        if not dead:
            self.motor_mask = None
            return
        mask = np.ones(self.rotors)
        for i in dead:
            if i == 0:
                mask[:] = 0.0
            elif i <= self.rotors:
                mask[i - 1] = 0.0
        self.motor_mask = mask

    def kind(self, unit: Unit) -> Kind | None:
        """The failure of ``unit`` (any instance), None when it works."""
        for (u, _), k in self.active.items():
            if u is unit:
                return k
        return None

    def off(self, unit: Unit) -> bool:
        return self.kind(unit) is Kind.OFF

    def battery(self, b: Battery) -> BatteryReading:
        """The battery as its monitor reports it: the pack itself unless a battery failure is injected."""
        kind = self.kind(Unit.BATTERY)
        if kind is Kind.OFF:
            return BatteryReading(b.voltage_v, 0.0, ChargeState.EMERGENCY, False)
        if kind is Kind.STUCK:
            p = b.params
            return BatteryReading(b.voltage_v, 0.5 * (p.low_thr + p.crit_thr), ChargeState.LOW, b.healthy)
        if kind is Kind.WRONG:
            return BatteryReading(b.voltage_v * WRONG_VOLTAGE_FACTOR, b.remaining, b.charge_state, False)
        return BatteryReading(b.voltage_v, b.remaining, b.charge_state, b.healthy)
