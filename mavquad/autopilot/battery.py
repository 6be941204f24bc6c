"""A LiPo pack: open-circuit voltage over state of charge, internal resistance, coulomb counting.

Electrical power is rotor shaft power (k |w|^3 per rotor, the toolbox's Q = k w^2) divided by a
motor/ESC efficiency, plus a constant avionics load. The pack delivers it at its terminals:
P = V_oc I - R I^2, so I = 2 P / (V_oc + sqrt(V_oc^2 - 4 R P)) (the small root, stable for R -> 0)
and the terminal voltage V_oc - R I sags with the current the rotors really draw. Beyond the
pack's maximum power V_oc^2 / 4R the pack is *collapsing*: the current is clamped at V_oc / 2R,
the terminal voltage at V_oc / 2, and :attr:`Battery.collapsing` says so.

State of charge is coulomb counted (consumed mAh against BAT1_CAPACITY); the open-circuit voltage
is looked up from it every :data:`OCV_PERIOD_S` of simulated time, so a drain is a few float
operations. Charge state, time remaining and the average current follow PX4's battery library
(src/lib/battery): thresholds BAT_LOW_THR / BAT_CRIT_THR / BAT_EMERGEN_THR on the remaining
charge, and a 50 s low-pass of the current, started at BAT_AVRG_CURRENT and updated while armed.
See docs/battery.md.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields
from enum import Enum

from mavquad.autopilot.tunables import TUNABLES

__all__ = ["BATTERY_GROUPS", "OCV_CELL_V", "OCV_PERIOD_S", "Battery", "BatteryParams", "ChargeState"]

# Resting (open-circuit) voltage of one LiPo cell at 0 %, 5 %, ... 100 % state of charge: the
# typical curve of the RC-hobby LiPo voltage charts, its 0 % put at 3.50 V (PX4's BAT1_V_EMPTY
# default, the knee before the steep drop-off). Only its shape is used: it is stretched
# linearly onto [BAT1_V_EMPTY, BAT1_V_CHARGED], which reproduces these numbers at the defaults.
OCV_CELL_V: tuple[float, ...] = (3.50, 3.61, 3.69, 3.71, 3.73, 3.75, 3.77, 3.79, 3.80, 3.82, 3.84,
                                 3.85, 3.87, 3.91, 3.95, 3.98, 4.02, 4.08, 4.11, 4.15, 4.20)
_STEPS = len(OCV_CELL_V) - 1
_SHAPE = tuple((v - OCV_CELL_V[0]) / (OCV_CELL_V[-1] - OCV_CELL_V[0]) for v in OCV_CELL_V)
OCV_PERIOD_S = 0.02  # open-circuit voltage refresh period, simulated s
CURRENT_AVERAGE_TAU_S = 50.0  # PX4's _current_average_filter_a time constant
PACK, ESTIMATOR = "battery_pack", "battery_est"  # tunable groups: the pack (between flights), the estimator (live)
BATTERY_GROUPS = (PACK, ESTIMATOR)


class ChargeState(Enum):
    """MAV_BATTERY_CHARGE_STATE without the protocol numbers (PX4's battery warning)."""

    OK = "ok"
    LOW = "low"
    CRITICAL = "critical"
    EMERGENCY = "emergency"


@dataclass(frozen=True, slots=True, kw_only=True)
class BatteryParams:
    """The pack and its estimator; field names are the battery tunables' ``field`` (PX4 names in comments)."""

    capacity_mah: float = 5000.0  # BAT1_CAPACITY, mAh
    cells: int = 4  # BAT1_N_CELLS
    v_charged: float = 4.2  # BAT1_V_CHARGED: resting cell voltage when full, V
    v_empty: float = 3.5  # BAT1_V_EMPTY: resting cell voltage when empty, V
    r_internal_ohm: float = 0.005  # BAT1_R_INTERNAL: per cell, Ohm
    low_thr: float = 0.15  # BAT_LOW_THR, 0..1
    crit_thr: float = 0.07  # BAT_CRIT_THR, 0..1
    emergen_thr: float = 0.05  # BAT_EMERGEN_THR, 0..1
    avrg_current_a: float = 15.0  # BAT_AVRG_CURRENT: start of the in-flight average, A
    efficiency: float = 0.7  # shaft power / electrical power (motors and ESCs)
    avionics_w: float = 5.0  # constant load, W

    def __post_init__(self) -> None:
        if not (self.capacity_mah > 0 and self.cells >= 1 and self.v_charged > self.v_empty > 0
                and self.r_internal_ohm >= 0 and 0 < self.efficiency <= 1 and self.avionics_w >= 0
                and self.avrg_current_a >= 0):
            raise ValueError(f"inconsistent battery parameters: {self}")

    @classmethod
    def from_values(cls, values: Mapping[str, float]) -> BatteryParams:
        """The parameters the battery tunables in ``values`` describe (the rest at their defaults)."""
        kw: dict[str, float | int] = {t.field: int(values[t.name]) if t.is_int else values[t.name]
                                      for t in TUNABLES if t.group in BATTERY_GROUPS}
        return cls(**kw)  # type: ignore[arg-type]


_FIELDS = {f.name for f in fields(BatteryParams)}
assert {t.field for t in TUNABLES if t.group in BATTERY_GROUPS} <= _FIELDS


class Battery:
    """One pack, drained once per controller tick; read by telemetry and (later) the failsafes."""

    def __init__(self, params: BatteryParams | None = None) -> None:
        self.consumed_mah = 0.0  # coulomb counter: integral of the current, mAh
        self.energy_j = 0.0  # integral of terminal voltage x current, J
        self.collapsing = False  # the last demand exceeded the pack's maximum power V_oc^2 / 4R
        self._dt_s = math.nan  # tick the filter constant was computed for
        self._alpha = 0.0
        self.retune(params or BatteryParams())
        self.current_average_a = self.params.avrg_current_a  # PX4: the filter starts at BAT_AVRG_CURRENT
        self.current_a = 0.0
        self.voltage_v = self.open_circuit_v

    def retune(self, params: BatteryParams) -> None:
        """Take new parameters, keeping the charge drawn so far (estimator parameters change live)."""
        self.params = params
        self._v_span = params.cells * (params.v_charged - params.v_empty)
        self._v_floor = params.cells * params.v_empty
        self._r_ohm = params.cells * params.r_internal_ohm
        self._inv_eff = 1.0 / params.efficiency
        self._ocv_age_s = 0.0
        self.open_circuit_v = self.open_circuit_at(self.remaining)

    def retuned(self, values: Mapping[str, float], pack_changed: bool) -> Battery:
        """This battery under the tunables in ``values``: a fresh full pack if the pack itself changed."""
        params = BatteryParams.from_values(values)
        if pack_changed:
            return Battery(params)
        self.retune(params)
        return self

    # ----------------------------------------------------------------- model
    @property
    def pack_resistance_ohm(self) -> float:
        """BAT1_N_CELLS x BAT1_R_INTERNAL (Ohm)."""
        return self._r_ohm

    def open_circuit_at(self, soc: float) -> float:
        """Pack open-circuit voltage (V) at state of charge ``soc`` (0..1, clamped)."""
        x = min(1.0, max(0.0, soc)) * _STEPS
        i = min(int(x), _STEPS - 1)
        shape = _SHAPE[i] + (_SHAPE[i + 1] - _SHAPE[i]) * (x - i)
        return self._v_floor + self._v_span * shape

    def drain(self, shaft_power_w: float, dt_s: float) -> None:
        """Deliver the electrical power behind ``shaft_power_w`` for ``dt_s`` seconds.

        ``shaft_power_w`` > 0 means the rotors turn (armed): only then does the average current
        follow, as PX4 updates it only while armed."""
        self._ocv_age_s += dt_s
        if self._ocv_age_s >= OCV_PERIOD_S:  # before the drain: voltage_v = open_circuit_v - R current_a holds
            self._ocv_age_s = 0.0
            self.open_circuit_v = self.open_circuit_at(self.remaining)
        power = shaft_power_w * self._inv_eff + self.params.avionics_w
        voc = self.open_circuit_v
        disc = voc * voc - 4.0 * self._r_ohm * power
        self.collapsing = disc < 0.0
        i = voc / (2.0 * self._r_ohm) if self.collapsing else 2.0 * power / (voc + math.sqrt(disc))
        self.current_a = i
        self.voltage_v = voc - self._r_ohm * i
        self.consumed_mah += i * dt_s / 3.6
        self.energy_j += self.voltage_v * i * dt_s
        if shaft_power_w > 0.0:
            if dt_s != self._dt_s:
                self._dt_s, self._alpha = dt_s, dt_s / (CURRENT_AVERAGE_TAU_S + dt_s)
            self.current_average_a += self._alpha * (i - self.current_average_a)

    # ----------------------------------------------------------------- what it reports
    @property
    def remaining(self) -> float:
        """State of charge, 0..1: 1 - consumed / BAT1_CAPACITY (PX4's estimate with a known capacity)."""
        return max(0.0, 1.0 - self.consumed_mah / self.params.capacity_mah)

    @property
    def cell_voltage_v(self) -> float:
        """Terminal voltage of one cell (all cells equal), V."""
        return self.voltage_v / self.params.cells

    @property
    def time_remaining_s(self) -> float:
        """Remaining charge over the average current (PX4's computeRemainingTime), s."""
        p = self.params
        return self.remaining * p.capacity_mah * 3.6 / max(self.current_average_a, 1e-6)

    @property
    def deep_discharge(self) -> bool:
        """Nothing left of BAT1_CAPACITY (MAV_BATTERY_FAULT_DEEP_DISCHARGE)."""
        return self.consumed_mah >= self.params.capacity_mah

    @property
    def healthy(self) -> bool:
        """No fault: neither collapsing (over-current) nor deeply discharged (PX4's battery health)."""
        return not (self.collapsing or self.deep_discharge)

    @property
    def charge_state(self) -> ChargeState:
        """PX4's battery warning: the first threshold the remaining charge is below, most severe first."""
        soc, p = self.remaining, self.params
        if soc < p.emergen_thr:
            return ChargeState.EMERGENCY
        if soc < p.crit_thr:
            return ChargeState.CRITICAL
        if soc < p.low_thr:
            return ChargeState.LOW
        return ChargeState.OK
