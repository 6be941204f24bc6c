"""Controllers, mixers, closed-loop responses, ground contact and the paper's flights."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavquad.control.controllers import build_controller
from mavquad.control.mixer import build_mixer
from mavquad.control.reference import Setpoint, WaypointReference, paper_reference, wrap_pi
from mavquad.experiment import paper_runs, run, study_runs
from mavquad.models import ModelOptions, build_model
from mavquad.params import load_controller
from mavquad.simulate import EndReason, Flight, simulate
from mavquad.state import hover_state

from .conftest import with_frame


@pytest.mark.parametrize("layout", ["x", "plus"])
def test_exact_mixer_delivers_the_demanded_wrench(layout, rtb_vehicle):
    """Allocation(mixer(M, T)) == (M, T) when no rotor saturates; the presets scale it as documented."""
    v = with_frame(rtb_vehicle, layout=layout)
    model = build_model("simple", v)
    x = hover_state((0, 0, -5))
    for preset, lever_gain, yaw_gain in (("exact", 1.0, 1.0), ("paper_eq3", None, 1.0), ("matlab_cm4", None, None)):
        mixer = build_mixer(preset, v, 1.0, 3000.0)
        demand = np.array([0.3, -0.2, 0.05])
        w = mixer(demand, 40.0)
        d = model.derivative(x, w)  # level and at rest: Model 1's angular accelerations are M / J
        moment = d[9:12] * np.array(v.inertia_kg_m2)
        thrust = (v.gravity_m_s2 - d[8]) * v.mass_kg
        assert thrust == pytest.approx(40.0, rel=1e-12)
        lever = max(abs(p) for p in (v.frame.arm_length_m / math.sqrt(2) if layout == "x" else v.frame.arm_length_m,))
        expected_lever = {"exact": 1.0, "paper_eq3": lever, "matlab_cm4": 2 * lever}[preset]
        expected_yaw = {"exact": 1.0, "paper_eq3": 1.0,
                        "matlab_cm4": 4 * v.rotor.torque_factor / v.rotor.thrust_factor}[preset]
        np.testing.assert_allclose(moment[:2], expected_lever * demand[:2], rtol=1e-9)
        assert moment[2] == pytest.approx(expected_yaw * demand[2], rel=1e-9)
        assert (lever_gain, yaw_gain) != (0, 0)


def test_mixer_clips_rotor_speed(rtb_vehicle):
    mixer = build_mixer("exact", rtb_vehicle, 100.0, 900.0)
    w = mixer(np.array([50.0, 0, 0]), 200.0)
    assert np.all(np.abs(w) <= 900.0 + 1e-9) and np.all(np.abs(w) >= 100.0 - 1e-9)
    np.testing.assert_array_equal(np.sign(w), mixer.spins)


def _paper_pd(vehicle, **gains):
    params = load_controller("paper_pd")
    params = dataclasses.replace(params, paper_pd=dataclasses.replace(params.paper_pd, **gains))
    return build_controller(params, vehicle)


def test_paper_pd_altitude_step_is_the_designed_second_order_response(paper_vehicle):
    """Model 1, exact mixer, level flight: z'' = kp e - kd z', so a 1 m step follows the closed form."""
    model = build_model("simple", paper_vehicle)
    ctrl = _paper_pd(paper_vehicle, kp_z=4.0, kd_z=4.0)  # critically damped, wn = 2 rad/s
    x0 = hover_state((0, 0, -2.0))
    result = simulate(model, ctrl, lambda t: Setpoint((0.0, 0.0, -3.0)), x0, 4.0)
    wn = 2.0
    t = result.t
    expected_up = 3.0 - (1 + wn * t) * np.exp(-wn * t)
    np.testing.assert_allclose(-result.x[:, 2], expected_up, atol=2e-3)
    np.testing.assert_allclose(result.x[:, :2], 0.0, atol=1e-9)


def test_paper_pd_small_yaw_step_closed_form(paper_vehicle):
    """Yaw 10 deg step, Model 1: psi'' = kp (psi_d - psi) - kd psi', critically damped."""
    model = build_model("simple", paper_vehicle)
    ctrl = _paper_pd(paper_vehicle, kp_yaw=4.0, kd_yaw=4.0)
    target = math.radians(10)
    result = simulate(model, ctrl, lambda t: Setpoint((0.0, 0.0, -2.0), yaw_rad=target),
                      hover_state((0, 0, -2.0)), 4.0)
    t = result.t
    expected = target * (1 - (1 + 2 * t) * np.exp(-2 * t))
    np.testing.assert_allclose(result.x[:, 5], expected, atol=2e-4)


def test_cascade_holds_hover_and_rejects_a_lateral_offset(rtb_vehicle):
    """The toolbox cascade on Model 2 brings a 1 m East offset back, without crashing."""
    model = build_model("full", rtb_vehicle)
    ctrl = build_controller(load_controller("rvc3_cascade"), rtb_vehicle)
    result = simulate(model, ctrl, lambda t: Setpoint((0.0, 0.0, -3.0)), hover_state((0, 1.0, -3.0)), 30.0)
    assert result.completed
    assert abs(result.x[-1, 1]) < 0.1 and abs(result.x[-1, 2] + 3.0) < 0.1


def test_controller_at_its_own_rate_holds_commands_between_samples(paper_vehicle):
    """controller_every = 20: one controller sample, then 20 physics steps with that command held,
    which is exactly 20 RK4 steps of the model with constant rotor speeds."""
    model = build_model("simple", paper_vehicle)
    ctrl = build_controller(load_controller("paper_pd"), paper_vehicle)
    x0 = hover_state((0, 0, -2.0))
    flight = Flight(model, ctrl, x0, 1e-3, controller_every=20)
    sp = Setpoint((1.0, 0.0, -2.5))
    flight.tick(sp)
    assert flight.steps == 20 and flight.t_s == pytest.approx(0.02)
    x = x0.copy()
    for _ in range(20):
        x = model.step(x, ctrl(x0, sp), 1e-3)
    np.testing.assert_allclose(flight.x, x, rtol=0, atol=1e-15)


def test_ground_rest_takeoff_and_gentle_landing(paper_vehicle):
    """On the ground: no sinking, no NaN; climbs when thrust exceeds weight; lands softly, stays."""
    vehicle = with_frame(paper_vehicle, layout="plus")
    model = build_model("full", vehicle)
    ctrl = build_controller(load_controller("paper_pd"), vehicle)
    # rotors commanded to idle: rests at z = 0
    flight = Flight(model, lambda x, sp: model.spins * 100.0, hover_state((0, 0, 0.0)))
    for _ in range(2000):
        assert flight.tick(Setpoint((0, 0, 0))) is None
    assert flight.on_ground and flight.x[2] == 0.0 and np.all(np.isfinite(flight.x))
    ref = WaypointReference(((0.0, (0.0, 0.0, 0.0), 0.0), (5.0, (0.0, 0.0, -2.0), 0.0),
                             (8.0, (0.0, 0.0, -2.0), 0.0), (13.0, (0.0, 0.0, 0.0), 0.0)))
    result = simulate(model, ctrl, ref, hover_state(), 16.0)
    assert result.completed
    assert result.x[:, 2].max() <= 0.0 and result.x[:, 2].min() < -1.9  # never below ground; reached ~2 m
    assert abs(result.x[-1, 2]) < 1e-3 and np.all(np.abs(result.x[-1, 6:]) < 1e-2)  # down, at rest


def test_hard_impact_and_loss_of_control_are_crashes(paper_vehicle):
    model = build_model("simple", paper_vehicle)
    falling = Flight(model, lambda x, sp: np.zeros(4), hover_state((0, 0, -5.0)))
    while falling.tick(Setpoint((0, 0, 0))) is None:
        pass
    assert falling.end is EndReason.CRASH_IMPACT and falling.t_s == pytest.approx(1.01, abs=0.01)
    spin = model.spins * np.array([900.0, 700.0, 700.0, 900.0])  # x frame: strong roll moment
    tumbling = Flight(model, lambda x, sp: spin, hover_state((0, 0, -50.0)))
    while tumbling.tick(Setpoint((0, 0, 0))) is None:
        pass
    assert tumbling.end is EndReason.CRASH_ATTITUDE


def test_wrap_pi():
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(-math.pi / 4) == pytest.approx(-math.pi / 4)


def test_paper_reference_passes_its_waypoints():
    ref = paper_reference()
    assert ref(0.0).pos_ned == (1.5, 1.5, -1.5)
    assert ref(8.0).pos_ned == pytest.approx((5.0, -3.0, -3.0))
    assert math.degrees(ref(8.0).yaw_rad) == pytest.approx(45.0)
    assert ref(20.0).pos_ned == (0.0, 0.0, 0.0) and math.degrees(ref(20.0).yaw_rad) == pytest.approx(90.0)
    assert ref(4.5).vel_ned[0] > 0  # moving between knots


PAPER_L1 = {s.name: s for s in paper_runs() if s.vehicle == "paper_l1"}
SAME_PD = {s.name: s for s in study_runs() if s.name == "m2_paper_pd_l1"}


@pytest.mark.parametrize("name,tol_m,tol_deg,tol_up_m", [
    ("model1_l1", 0.15, 2.0, 1e-3),
    ("m2_paper_pd_l1", 0.15, 2.0, 1e-3),
    ("model2_l1", 0.5, 3.0, 0.25),
])
def test_paper_flight_with_l1_ends_at_origin_heading_90(name, tol_m, tol_deg, tol_up_m):
    """Arm l1: both models complete the mission and end at (0, 0, 0) with heading 90 deg.

    Paper PD (Model 1, and Model 2 with the same PD): within 0.15 m and 2 deg: the PD has no integral
    and lands (z converges first, 3 vs 2 rad/s) with ~8 cm of horizontal lag left, and friction
    stops the yaw loop's last degree at touchdown. Model 2 in the toolbox's sl_quadrotor loop:
    within 0.5 m and 3 deg, hovering 0.25 m up at most: its position loop is slow (P_xy = 0.1 rad/m)
    and still converging at t_f = 20 s, and with no integral its thrust feed-forward T0 = 40 N against
    a 39.24 N weight holds it (T0 - mg) / P_z = 0.19 m above the target.
    """
    result = run({**PAPER_L1, **SAME_PD}[name])
    assert result.end is EndReason.COMPLETED
    assert np.linalg.norm(result.x[-1, :3]) < tol_m
    assert math.degrees(result.x[-1, 5]) == pytest.approx(90.0, abs=tol_deg)
    assert -tol_up_m <= -result.x[-1, 2] <= tol_up_m


def test_model2_in_sl_quadrotor_loses_the_mission_with_l2_only_at_the_1ms_step():
    """The paper's finding (b), and its cause: Control Mixer 4 ignores d, so with l2 the attitude
    loop's fast pole (-4000 1/s) times the 1 ms step exceeds the stability limit; a 0.2 ms step or
    the exact mixer (which compensates d) flies the mission as with l1."""
    l2 = {s.name: s for s in paper_runs() + study_runs()}
    lost = run(l2["model2_l2"])
    assert np.linalg.norm(lost.x[-1, :3]) > 3.0  # never followed: climbed away, min-thrust clip
    for name in ("m2_sl_cm4_dt0.2ms_l2", "m2_sl_exact_l2"):
        assert np.linalg.norm(run(l2[name]).x[-1, :3]) < 0.5, name


def test_autopilot_model_options_reach_the_model(rtb_vehicle):
    """Options given to the autopilot are its tunables' starting values and reach the built model."""
    from mavquad.autopilot.vehicle import Autopilot

    ap = Autopilot(rtb_vehicle, load_controller("paper_pd"), "full",
                   options=ModelOptions(flapping=False, hub_velocity="body"))
    assert ap.values["SIM_FLAPPING"] == 0 and ap.values["SIM_HUB_VEL"] == 1
    assert ap.model.options == ModelOptions(flapping=False, gyroscopic=True, hub_velocity="body")
    default = Autopilot(rtb_vehicle, load_controller("paper_pd"), "simple")
    assert default.model.name == "simple" and default.model.vehicle == rtb_vehicle  # defaults round-trip
