"""Hold, pause and LOITER while moving brake at the acceleration limit and hold where they stop (PX4).

Before the fix the setpoint stopped dead: the vehicle overshot by about 2 m and flew back at
1.6-1.8 m/s. Each entry point (action hold, mission pause, DO_SET_MODE LOITER) is flown at a
cruise of 3.5 m/s on Model 2 and measured: the overshoot past the final rest point and the
speed of any flight back against the direction of travel.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavquad.autopilot.mission import MissionItem, Nav
from mavquad.autopilot.modes import Mode
from mavquad.autopilot.vehicle import Autopilot
from mavquad.params import load_controller, load_vehicle

CRUISE = 3.5


def _cruising(entry: str) -> Autopilot:
    import dataclasses

    ap = Autopilot(load_vehicle("rtb_quadrotor"), dataclasses.replace(load_controller("paper_pd"), rate_hz=250.0))
    ap.set_param("MPC_XY_CRUISE", CRUISE)
    assert ap.arm().ok and ap.takeoff(5.0).ok
    while ap.mode is Mode.TAKEOFF:
        ap.tick()
    for _ in range(750):  # settle at 5 m (the follower shares one acceleration budget between axes)
        ap.tick()
    if entry == "pause":
        far = MissionItem(seq=0, nav=Nav.WAYPOINT, target_ned=(200.0, 0.0, -5.0), yaw_rad=0.0)
        ap.set_mission([far])
        assert ap.start_mission().ok
    else:
        assert ap.goto(200.0, 0.0, -5.0, 0.0).ok
    while ap.x[6] < CRUISE - 0.02:  # until at cruise speed, heading north
        ap.tick()
    for _ in range(1000):  # four more seconds: settled at cruise
        ap.tick()
    return ap


@pytest.mark.parametrize("entry", ["hold", "pause", "loiter"])
def test_hold_at_cruise_brakes_and_does_not_fly_back(entry):
    ap = _cruising(entry)
    v0, n0 = ap.x[6], ap.x[0]
    assert v0 == pytest.approx(CRUISE, abs=0.1)
    outcome = {"hold": ap.hold, "pause": ap.hold, "loiter": lambda: ap.set_mode(Mode.HOLD)}[entry]()
    assert outcome.ok and ap.mode is Mode.HOLD
    north, vel = [], []
    for _ in range(round(12.0 / ap.tick_s)):
        ap.tick()
        north.append(ap.x[0])
        vel.append(ap.x[6])
    north_a, vel_a = np.array(north), np.array(vel)
    rest = north_a[-1]
    overshoot = north_a.max() - rest
    back_speed = max(0.0, -vel_a.min())
    accel = ap.values["MPC_ACC_HOR"]
    # the setpoint stops at v^2 / (2 a) ahead; the vehicle rests there to within its tracking lag
    assert rest - n0 == pytest.approx(v0 * v0 / (2 * accel), abs=0.6)
    assert overshoot < 0.15, f"overshoot {overshoot:.2f} m"  # was about 2 m
    assert back_speed < 0.25, f"flew back at {back_speed:.2f} m/s"  # was 1.6-1.8 m/s
    assert abs(vel_a[-1]) < 0.02 and math.isclose(ap.x[2], -5.0, abs_tol=0.1)
