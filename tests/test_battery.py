"""The battery model (autopilot/battery.py): OCV curve, sag, collapse, coulomb counting, charge states,
parameters, the hover endurance against the model's closed form, and BATTERY_STATUS over pymavlink."""

from __future__ import annotations

import dataclasses
import itertools
import math
import re

import numpy as np
import pytest

from mavquad.autopilot.battery import OCV_CELL_V, Battery, BatteryParams, ChargeState
from mavquad.autopilot.modes import Mode
from mavquad.autopilot.tunables import TunableError
from mavquad.autopilot.vehicle import Autopilot
from mavquad.mavlink.link import mavlink2 as m
from mavquad.params import load_controller, load_vehicle

from .harness import ROOT, InProcessVehicle, command, connect, gcs, wait_for

pytestmark = pytest.mark.timeout(120)


def _autopilot() -> Autopilot:
    return Autopilot(load_vehicle("rtb_quadrotor"), dataclasses.replace(load_controller("paper_pd"), rate_hz=250.0))


def _fly_until(ap: Autopilot, done, limit_s: float = 120.0) -> None:
    end = ap.t_s + limit_s
    while not done() and ap.t_s < end:
        ap.tick()
    assert done(), f"not reached within {limit_s} s"


def _take_off(ap: Autopilot, alt_m: float = 2.5) -> None:
    assert ap.arm().ok and ap.takeoff(alt_m).ok
    _fly_until(ap, lambda: ap.mode is Mode.HOLD)
    _hold(ap, 3.0)


def _hold(ap: Autopilot, seconds: float) -> None:
    end = ap.t_s + seconds
    while ap.t_s < end:
        ap.tick()


# ---------------------------------------------------------------------------------------------- the cell
def test_ocv_curve_monotonic_and_spans_the_parameters():
    assert all(b > a for a, b in itertools.pairwise(OCV_CELL_V))
    for params in (BatteryParams(), BatteryParams(cells=6, v_charged=4.35, v_empty=3.3)):
        b = Battery(params)
        v = [b.open_circuit_at(s) for s in np.linspace(0.0, 1.0, 2001)]
        assert all(y > x for x, y in itertools.pairwise(v))
        assert v[0] == pytest.approx(params.cells * params.v_empty)
        assert v[-1] == pytest.approx(params.cells * params.v_charged)
        assert b.open_circuit_at(-1.0) == v[0] and b.open_circuit_at(2.0) == v[-1]  # clamped
    b = Battery()
    assert b.open_circuit_at(0.5) == pytest.approx(4 * OCV_CELL_V[10])  # the defaults reproduce the table
    assert b.voltage_v == pytest.approx(16.8) and b.remaining == 1.0 and b.charge_state is ChargeState.OK


def test_sag_is_r_times_current_and_power_is_delivered():
    b = Battery()
    p = b.params
    voc = b.open_circuit_v
    sags = []
    for shaft_w in (50.0, 300.0, 1000.0, 2000.0):
        b.drain(shaft_w, 1e-6)
        demand = shaft_w / p.efficiency + p.avionics_w
        assert not b.collapsing and b.healthy
        assert b.voltage_v * b.current_a == pytest.approx(demand, rel=1e-9)  # P = V_oc I - R I^2
        assert voc - b.voltage_v == pytest.approx(b.pack_resistance_ohm * b.current_a, rel=1e-9)
        sags.append((b.current_a, voc - b.voltage_v))
    (i0, s0), (i1, s1) = sags[0], sags[-1]
    assert s1 / s0 == pytest.approx(i1 / i0, rel=1e-6) and s1 > 10 * s0
    assert b.pack_resistance_ohm == pytest.approx(p.cells * p.r_internal_ohm)


def test_demand_beyond_max_power_collapses_clamped_and_reported():
    b = Battery()
    voc, r = b.open_circuit_v, b.pack_resistance_ohm
    b.drain(1.1 * voc**2 / (4 * r) * b.params.efficiency, 1e-6)
    assert b.collapsing and not b.healthy
    assert b.current_a == pytest.approx(voc / (2 * r)) and b.voltage_v == pytest.approx(voc / 2)
    b.drain(100.0, 1e-6)
    assert not b.collapsing and b.healthy and b.voltage_v > 0.95 * voc


def test_no_resistance_means_no_sag():
    b = Battery(BatteryParams(r_internal_ohm=0.0))
    b.drain(700.0, 1e-3)
    assert b.voltage_v == b.open_circuit_v and b.current_a == pytest.approx((1000.0 + 5.0) / b.voltage_v)


@pytest.mark.parametrize("thr,below,at", [("low_thr", ChargeState.LOW, ChargeState.OK),
                                          ("crit_thr", ChargeState.CRITICAL, ChargeState.LOW),
                                          ("emergen_thr", ChargeState.EMERGENCY, ChargeState.CRITICAL)])
def test_charge_states_at_the_thresholds(thr, below, at):
    b = Battery()
    level = getattr(b.params, thr)
    b.consumed_mah = b.params.capacity_mah * (1 - level) - 1e-6  # just above: PX4 compares remaining < thr
    assert b.remaining > level and b.charge_state is at
    b.consumed_mah = b.params.capacity_mah * (1 - level) + 1e-6
    assert b.remaining < level and b.charge_state is below


def test_time_remaining_from_the_average_current_as_px4():
    b = Battery()
    assert b.time_remaining_s == pytest.approx(5000 * 3.6 / 15.0)  # BAT_AVRG_CURRENT before any flight
    for _ in range(1000):
        b.drain(0.0, 0.1)  # disarmed: the average does not follow
    assert b.current_average_a == 15.0
    for _ in range(3000):  # 300 s at a constant load: the 50 s average converges to it
        b.drain(280.0, 0.1)
    assert b.current_average_a == pytest.approx(b.current_a, rel=0.02)  # lags the current rising with the sag
    assert b.time_remaining_s == pytest.approx(b.remaining * 5000 * 3.6 / b.current_average_a)


# ---------------------------------------------------------------------------------------------- in flight
def test_climb_and_manoeuvre_sag_more_than_hover():
    ap = _autopilot()
    _take_off(ap)
    b = ap.battery
    hover_i, hover_sag = b.current_a, b.open_circuit_v - b.voltage_v
    assert ap.goto(0.0, 0.0, -30.0, None).ok  # climb at MPC_Z_VEL_MAX_UP
    _fly_until(ap, lambda: ap.x[8] < -1.5)
    climb_i, climb_sag = b.current_a, b.open_circuit_v - b.voltage_v
    _fly_until(ap, lambda: ap.x[2] < -29.0)
    _hold(ap, 3.0)
    assert ap.goto(60.0, 0.0, -30.0, None).ok  # horizontal acceleration: tilted, more thrust
    peak_i = 0.0
    for _ in range(int(3.0 / ap.tick_s)):
        ap.tick()
        peak_i = max(peak_i, b.current_a)
    assert climb_i > 1.05 * hover_i and climb_sag > 1.05 * hover_sag
    assert peak_i > 1.02 * hover_i
    assert hover_sag == pytest.approx(b.pack_resistance_ohm * hover_i, rel=1e-9)


def test_coulomb_counting_is_the_integral_of_the_current():
    ap = _autopilot()
    b = ap.battery
    charge_as = energy_j = 0.0
    assert ap.arm().ok and ap.takeoff(10.0).ok
    for step in range(int(40.0 / ap.tick_s)):
        if step == int(15.0 / ap.tick_s):
            assert ap.goto(20.0, 10.0, -5.0, None).ok
        ap.tick()
        charge_as += b.current_a * ap.tick_s
        energy_j += b.voltage_v * b.current_a * ap.tick_s
    assert b.consumed_mah == pytest.approx(charge_as / 3.6, rel=1e-9)
    assert b.energy_j == pytest.approx(energy_j, rel=1e-9)
    assert b.remaining == pytest.approx(1 - b.consumed_mah / 5000.0)
    assert 0.9 < b.remaining < 0.99


def _closed_form_hover_s(params: BatteryParams, soc0: float) -> float:
    """Seconds of hover from ``soc0`` to empty: C ∫ ds / I(P, V_oc(s)), P the model's hover power."""
    v = load_vehicle("rtb_quadrotor")
    power = 4 * v.rotor.torque_factor * v.hover_rotor_speed_rad_s() ** 3 / params.efficiency + params.avionics_w
    s = np.linspace(0.0, soc0, 200_001)
    shape = (np.array(OCV_CELL_V) - OCV_CELL_V[0]) / (OCV_CELL_V[-1] - OCV_CELL_V[0])
    voc = params.cells * (params.v_empty + (params.v_charged - params.v_empty) * np.interp(s, np.linspace(0, 1, 21),
                                                                                          shape))
    r = params.cells * params.r_internal_ohm
    current = (voc - np.sqrt(voc**2 - 4 * r * power)) / (2 * r)  # the small root of P = V_oc I - R I^2
    return float(params.capacity_mah * 3.6 * np.trapezoid(1.0 / current, s))


def test_hover_endurance_matches_the_closed_form_and_the_docs():
    full_s = _closed_form_hover_s(BatteryParams(), 1.0)
    docs = (ROOT / "docs/battery.md").read_text("utf-8")
    stated = re.search(r"Hover endurance of a full pack: \*\*(\d+) s\*\*", docs)
    assert stated and abs(int(stated.group(1)) - full_s) <= 1.0
    ap = _autopilot()
    _take_off(ap)
    b = ap.battery
    soc0, t0 = b.remaining, ap.t_s
    predicted = None
    while not b.deep_discharge and ap.t_s < t0 + 1000.0:
        ap.tick()
        if predicted is None and ap.t_s >= t0 + 300.0:
            predicted = (b.time_remaining_s, _closed_form_hover_s(b.params, b.remaining))
    hovered = ap.t_s - t0
    assert hovered == pytest.approx(_closed_form_hover_s(b.params, soc0), rel=0.005)
    assert abs(ap.x[2] + 2.5) < 0.1 and ap.crashed is None  # still hovering: the rotors are not voltage-limited
    assert predicted is not None and predicted[0] == pytest.approx(predicted[1], rel=0.05)  # PX4's estimate
    assert b.charge_state is ChargeState.EMERGENCY and not b.healthy


# ---------------------------------------------------------------------------------------------- parameters
@pytest.mark.parametrize("name,value,code", [
    ("BAT1_CAPACITY", 0.0, "range"), ("BAT1_CAPACITY", math.nan, "range"), ("BAT1_CAPACITY", math.inf, "range"),
    ("BAT1_N_CELLS", 2.5, "type"), ("BAT1_N_CELLS", 0, "range"), ("BAT1_N_CELLS", 17, "range"),
    ("BAT1_V_CHARGED", 3.6, "range"), ("BAT1_V_EMPTY", 3.7, "range"), ("BAT1_R_INTERNAL", -1.0, "range"),
    ("BAT_LOW_THR", 0.6, "range"), ("BAT_CRIT_THR", 0.01, "range"), ("BAT_EMERGEN_THR", -math.inf, "range"),
    ("BAT_AVRG_CURRENT", -1.0, "range"),
])
def test_bad_battery_parameters_refused_and_battery_unchanged(name, value, code):
    ap = _autopilot()
    before, battery = dict(ap.values), ap.battery
    with pytest.raises(TunableError) as err:
        ap.set_param(name, value)
    assert err.value.code == code and ap.values == before and ap.battery is battery


def test_pack_changes_between_flights_estimator_live():
    ap = _autopilot()
    assert ap.set_param("BAT1_N_CELLS", 6) == 6 and ap.battery.voltage_v == pytest.approx(6 * 4.2)
    assert ap.set_param("BAT1_CAPACITY", 8000.0) == 8000.0 and ap.battery.params.capacity_mah == 8000.0
    _take_off(ap)
    consumed = ap.battery.consumed_mah
    assert consumed > 0
    for name, value in (("BAT1_CAPACITY", 100.0), ("BAT1_N_CELLS", 3), ("BAT1_R_INTERNAL", 0.01)):
        with pytest.raises(TunableError) as err:
            ap.set_param(name, value)
        assert err.value.code == "busy"
    assert ap.battery.params.capacity_mah == 8000.0 and ap.values["BAT1_CAPACITY"] == 8000.0
    assert ap.battery.charge_state is ChargeState.OK
    ap.set_param("BAT_LOW_THR", 0.5)  # live, the charge drawn so far stays
    ap.battery.consumed_mah = 0.6 * 8000.0
    assert ap.battery.charge_state is ChargeState.LOW and ap.battery.params.low_thr == 0.5
    ap.set_param("BAT_LOW_THR", 0.15)
    assert ap.battery.charge_state is ChargeState.OK and ap.battery.consumed_mah == 0.6 * 8000.0


# ---------------------------------------------------------------------------------------------- over MAVLink
def test_battery_status_consistent_and_climb_sags_more_than_hover():
    with InProcessVehicle() as v:
        conn = gcs(v.gcs_port)
        try:
            connect(conn)
            assert command(conn, m.MAV_CMD_SET_MESSAGE_INTERVAL, m.MAVLINK_MSG_ID_BATTERY_STATUS, 100_000) == 0
            bat = wait_for(conn, "BATTERY_STATUS")
            sys = wait_for(conn, "SYS_STATUS")
            cells = bat.voltages[:4]
            assert len(set(cells)) == 1 and bat.voltages[4:] == [65535] * 6 and list(bat.voltages_ext) == [0] * 4
            assert sum(cells) == pytest.approx(sys.voltage_battery, abs=4) and sum(cells) == pytest.approx(16800, abs=8)
            assert bat.temperature == 32767 and bat.type == m.MAV_BATTERY_TYPE_LIPO
            assert bat.battery_remaining == sys.battery_remaining == 100
            assert bat.charge_state == m.MAV_BATTERY_CHARGE_STATE_OK and bat.fault_bitmask == 0
            assert bat.time_remaining == 1200  # 5000 mAh at BAT_AVRG_CURRENT 15 A
            assert sys.onboard_control_sensors_health & m.MAV_SYS_STATUS_SENSOR_BATTERY
            conn.mav.param_set_send(1, 1, b"MIS_TAKEOFF_ALT", 30.0, m.MAV_PARAM_TYPE_REAL32)
            wait_for(conn, "PARAM_VALUE", cond=lambda p: p.param_id == "MIS_TAKEOFF_ALT")
            assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
            assert command(conn, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == m.MAV_RESULT_ACCEPTED
            climbing = []  # BATTERY_STATUS from the takeoff command to 29.5 m
            while not climbing or climbing[-1].get_type() != "GLOBAL_POSITION_INT":
                msg = wait_for(conn, ["BATTERY_STATUS", "GLOBAL_POSITION_INT"], 10)
                if msg.get_type() == "BATTERY_STATUS" or msg.relative_alt > 29500:
                    climbing.append(msg)
            climb = max(climbing[:-1], key=lambda b: b.current_battery)  # accelerating upwards: the most thrust
            wait_for(conn, "HEARTBEAT", 10, lambda h: h.custom_mode == 4 << 16 | 3 << 24)  # takeoff done: Hold
            for _ in range(30):  # 3 s of simulated hover at 10 Hz
                hover = wait_for(conn, "BATTERY_STATUS")
            r = v.ap.battery.pack_resistance_ohm
            climb_v, hover_v = sum(climb.voltages[:4]) / 1000, sum(hover.voltages[:4]) / 1000
            assert climb.current_battery > 1.05 * hover.current_battery and climb_v < hover_v
            for msg in (climb, hover):  # each report is the model: V = V_oc(consumed charge) - R I
                ocv = v.ap.battery.open_circuit_at(1 - msg.current_consumed / 5000)
                assert sum(msg.voltages[:4]) / 1000 == pytest.approx(ocv - r * msg.current_battery / 100, abs=0.01)
            assert hover.current_consumed > climb.current_consumed >= 0
            energy_bounds = (3.6 * hover.current_consumed * v / 100 for v in (hover_v, 16.8))  # hJ: ∫ V I dt
            assert next(energy_bounds) - 1 <= hover.energy_consumed <= next(energy_bounds) + 1
            assert hover.battery_remaining <= 100 and hover.time_remaining > 0
        finally:
            conn.close()
