"""Wind on the flying vehicle: parameters over MAVLink, the hover tilt into a steady wind, WIND_COV, calm = exact.

The numerics of the wind (Dryden spectra, the kernels' closed forms) are tests/test_wind.py; these
check that the autopilot feeds the wind to the physics and reports it.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavquad.autopilot.tunables import TunableError
from mavquad.autopilot.vehicle import Autopilot
from mavquad.mavlink.link import mavlink2 as m
from mavquad.models import rotor_drag_n_s_per_m
from mavquad.params import load_controller, load_vehicle
from tests.harness import InProcessVehicle, command, gcs, wait_for


def _autopilot(model: str = "full") -> Autopilot:
    return Autopilot(load_vehicle("rtb_quadrotor"), dataclasses.replace(load_controller("paper_pd"), rate_hz=250.0),
                     model)


def _hover(ap: Autopilot, seconds: float) -> None:
    ap.arm()
    assert ap.takeoff(5.0).ok
    for _ in range(round(seconds / ap.tick_s)):
        ap.tick()


@pytest.mark.parametrize("from_deg", [270.0, 0.0, 135.0])
def test_hovering_in_steady_wind_tilts_into_it_by_the_rotor_drag_angle(from_deg):
    """Model 2 in a 5 m/s wind: the thrust tilts upwind by atan(D V / m g), D its linearised rotor drag,
    and the position loop holds the vehicle over its takeoff point."""
    ap = _autopilot()
    speed = 5.0
    ap.set_param("SIM_WIND_SPD", speed)
    ap.set_param("SIM_WIND_DIR", from_deg)
    _hover(ap, 25.0)
    v = ap.model.vehicle
    tilt = math.atan(rotor_drag_n_s_per_m(v) * speed / (v.mass_kg * v.gravity_m_s2))
    to = math.radians(from_deg + 180.0)  # the wind blows towards here
    assert ap.wind_ned[:2] == pytest.approx((speed * math.cos(to), speed * math.sin(to)), abs=1e-9)
    x = ap.x
    # the body z axis (thrust) leans into the wind: its horizontal part points upwind
    cr, sr, cp, sp, cy, sy = (math.cos(x[3]), math.sin(x[3]), math.cos(x[4]), math.sin(x[4]), math.cos(x[5]),
                              math.sin(x[5]))
    up_n, up_e = -(cr * sp * cy + sr * sy), -(cr * sp * sy - sr * cy)  # -(R e_z): the thrust direction, N and E
    lean = math.atan2(math.hypot(up_n, up_e), cr * cp)
    assert lean == pytest.approx(tilt, rel=0.03)
    assert math.atan2(up_e, up_n) == pytest.approx(math.remainder(to + math.pi, 2 * math.pi), abs=0.02)
    assert math.hypot(x[0], x[1]) < 0.1 and abs(x[2] + 5.0) < 0.05  # holds position
    assert np.linalg.norm(x[6:9]) < 0.01  # at rest


def test_calm_air_is_bit_for_bit_the_vehicle_without_wind():
    """Wind parameters set and then back to calm give the same flight as never touching them."""
    a, b = _autopilot(), _autopilot()
    b.set_param("SIM_WIND_SPD", 3.0)
    b.set_param("SIM_WIND_SPD", 0.0)
    for ap in (a, b):
        _hover(ap, 4.0)
        assert ap.goto(3.0, -2.0, -4.0, 1.0).ok
        for _ in range(500):
            ap.tick()
    assert np.array_equal(a.x, b.x) and a.wind_ned == b.wind_ned == (0.0, 0.0, 0.0)


def test_turbulence_moves_the_vehicle_and_a_seed_repeats_it():
    runs = []
    for seed in (7, 7, 8):
        ap = Autopilot(load_vehicle("rtb_quadrotor"), dataclasses.replace(load_controller("paper_pd"), rate_hz=250.0),
                       "full", seed=seed)
        ap.set_param("SIM_WIND_TURB", 3.0)
        _hover(ap, 10.0)
        runs.append(ap.x.copy())
    assert np.array_equal(runs[0], runs[1]) and not np.array_equal(runs[0], runs[2])
    assert np.linalg.norm(runs[0][6:8]) > 1e-3  # the air is moving it


def test_bad_wind_values_are_refused_and_the_old_ones_stay():
    ap = _autopilot()
    ap.set_param("SIM_WIND_SPD", 4.0)
    for value in (math.nan, math.inf, -1.0, 51.0):
        with pytest.raises(TunableError):
            ap.set_param("SIM_WIND_SPD", value)
    assert ap.values["SIM_WIND_SPD"] == 4.0


def test_wind_over_mavlink_param_set_and_wind_cov():
    with InProcessVehicle() as v:
        conn = gcs(v.gcs_port)
        try:
            wait_for(conn, "HEARTBEAT", 5)
            for value in (math.nan, -2.0):
                conn.mav.param_set_send(1, 1, b"SIM_WIND_SPD", value, m.MAV_PARAM_TYPE_REAL32)
                err = wait_for(conn, "PARAM_ERROR", 3, lambda e: e.param_id == "SIM_WIND_SPD")
                assert err.error == m.MAV_PARAM_ERROR_VALUE_OUT_OF_RANGE  # type: ignore[attr-defined]
            for name, value in ((b"SIM_WIND_SPD", 6.0), (b"SIM_WIND_DIR", 0.0)):  # from the north: blows south
                conn.mav.param_set_send(1, 1, name, value, m.MAV_PARAM_TYPE_REAL32)
                wait_for(conn, "PARAM_VALUE", 3, lambda p, n=name: p.param_id == n.decode())
            assert command(conn, m.MAV_CMD_COMPONENT_ARM_DISARM, 1) == m.MAV_RESULT_ACCEPTED
            assert command(conn, m.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7) == m.MAV_RESULT_ACCEPTED
            cov = wait_for(conn, "WIND_COV", 10, lambda w: abs(w.wind_x + 6.0) < 1e-3)
            assert abs(cov.wind_y) < 1e-3 and cov.wind_z == 0.0  # type: ignore[attr-defined]
            # in the air the vehicle leans north, into the wind: nose down (negative pitch), ~atan(D V / m g)
            steady = math.radians(-0.985)
            wait_for(conn, "ATTITUDE", 20, lambda a: v.ap.in_air and abs(a.pitch - steady) < math.radians(0.05)
                     and abs(a.pitchspeed) < 1e-3)
        finally:
            conn.close()
