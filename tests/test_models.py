"""Physics of both models: toolbox equality, equilibria, closed-form motions, symmetry, conservation."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from mavquad.control.mixer import build_mixer
from mavquad.models import ModelOptions, build_model
from mavquad.state import from_rtb, hover_state, to_rtb

from .conftest import with_frame

VECTORS = json.loads((Path(__file__).parent / "data" / "rtb_vectors.json").read_text())


def _vehicle_for(base, overrides):
    v = base
    if "J" in overrides:
        v = dataclasses.replace(v, inertia_kg_m2=tuple(overrides["J"]))
    if "d" in overrides:
        v = with_frame(v, arm_length_m=overrides["d"])
    return v


@pytest.mark.parametrize("set_name", sorted(VECTORS["sets"]))
def test_model2_equals_robotics_toolbox_multirotor(set_name, rtb_vehicle):
    """Toolbox-compatible Model 2 == RTB-python MultiRotor.deriv for every recorded vector."""
    s = VECTORS["sets"][set_name]
    model = build_model("full", _vehicle_for(rtb_vehicle, s["overrides"]))
    assert len(s["deriv"]) >= 100
    for e in s["deriv"]:
        dx = to_rtb(model.derivative(from_rtb(np.array(e["x"])), np.array(e["w"])))
        np.testing.assert_allclose(dx, e["dx"], rtol=1e-11, atol=1e-11)


@pytest.mark.parametrize("set_name", sorted(VECTORS["sets"]))
def test_exact_mixer_equals_robotics_toolbox_mixer(set_name, rtb_vehicle):
    """The exact mixer on the plus frame == RTB-python MultiRotorMixer (inputs tau_r, tau_p, tau_y, T<0)."""
    s = VECTORS["sets"][set_name]
    v = _vehicle_for(rtb_vehicle, s["overrides"])
    for e in s["mixer"]:
        mixer = build_mixer("exact", v, e["wmin"], e["wmax"])
        tau = e["tau"]
        w = mixer(np.array(tau[:3]), -tau[3])
        np.testing.assert_allclose(w, e["w"], rtol=1e-10, atol=1e-9)


def test_body_hub_velocity_differs_from_toolbox_only_when_heading_is_not_north(rtb_vehicle):
    """Quirk 1: the toolbox adds world velocity to body vectors; the "body" option rotates it first."""
    tb = build_model("full", rtb_vehicle, ModelOptions(hub_velocity="toolbox"))
    body = build_model("full", rtb_vehicle, ModelOptions(hub_velocity="body"))
    w = tb.hover_speeds()
    x = hover_state((0, 0, -5))
    x[6] = 3.0  # flying North at 3 m/s
    np.testing.assert_allclose(tb.derivative(x, w), body.derivative(x, w), atol=1e-12)
    x[5] = math.pi / 2  # nose East, still flying North: a sideways wind for the rotor
    d_tb, d_body = tb.derivative(x, w), body.derivative(x, w)
    # toolbox: flap as if flying nose-first, drag along -x_body = -East; body form: drag along -North
    assert d_tb[7] < -0.01 and abs(d_tb[6]) < 1e-6
    assert d_body[6] < -0.01 and abs(d_body[7]) < 1e-6
    assert d_tb[7] == pytest.approx(d_body[6], rel=1e-9)


def test_hover_is_an_equilibrium(any_model):
    """At the hover rotor speed, level and at rest, the state does not move (both models)."""
    x0 = hover_state((1.0, -2.0, -3.0), 0.7)
    w = any_model.hover_speeds()
    assert np.max(np.abs(any_model.derivative(x0, w))) < 1e-12
    x = x0.copy()
    for _ in range(5000):
        x = any_model.step(x, w, 1e-3)
    np.testing.assert_allclose(x, x0, atol=1e-9)


def test_free_fall_is_exact_parabola(any_model):
    """Rotors stopped: z = z0 + g t^2 / 2 and RK4 integrates a quadratic exactly."""
    x = hover_state((0, 0, -100.0))
    x[6] = 1.5  # and a horizontal velocity that stays constant
    for _ in range(2000):
        x = any_model.step(x, np.zeros(4), 1e-3)
    g = any_model.vehicle.gravity_m_s2
    assert x[2] == pytest.approx(-100.0 + 0.5 * g * 2.0**2, abs=1e-9)
    assert x[8] == pytest.approx(g * 2.0, abs=1e-9)
    assert x[0] == pytest.approx(3.0, abs=1e-12)
    np.testing.assert_allclose(x[3:6], 0.0, atol=1e-15)


@pytest.mark.parametrize("name,options", [("simple", ModelOptions()), ("full", ModelOptions(flapping=False))])
def test_yaw_from_rotor_drag_imbalance_alone(name, options, rtb_vehicle):
    """Co-rotating pairs sped up/slowed with total thrust kept: psi = a t^2 / 2, a = 2k(wa^2 - wb^2)/Jzz."""
    model = build_model(name, rtb_vehicle, options)
    wh = rtb_vehicle.hover_rotor_speed_rad_s()
    wa = wh * 1.02
    wb = math.sqrt(2 * wh**2 - wa**2)
    w = model.spins * np.array([wa, wb, wa, wb])  # plus frame: rotors 0, 2 spin +
    alpha = 2 * rtb_vehicle.rotor.torque_factor * (wa**2 - wb**2) / rtb_vehicle.inertia_kg_m2[2]
    x = hover_state((0, 0, -10))
    t = 3.0
    for _ in range(3000):
        x = model.step(x, w, 1e-3)
    assert x[5] == pytest.approx(0.5 * alpha * t**2, rel=1e-9)
    assert x[11] == pytest.approx(alpha * t, rel=1e-9)
    np.testing.assert_allclose(x[:5], hover_state((0, 0, -10))[:5], atol=1e-9)


def test_flapping_damps_the_drag_driven_yaw(rtb_vehicle):
    """With flapping, yaw rate moves the hubs through the air: same initial yaw acceleration, less later."""
    flap = build_model("full", rtb_vehicle)
    noflap = build_model("full", rtb_vehicle, ModelOptions(flapping=False))
    wh = rtb_vehicle.hover_rotor_speed_rad_s()
    wa = wh * 1.02
    w = flap.spins * np.array([wa, math.sqrt(2 * wh**2 - wa**2)] * 2)
    x = hover_state((0, 0, -10))
    assert flap.derivative(x, w)[11] == pytest.approx(noflap.derivative(x, w)[11], rel=1e-12)
    xf, xn = x.copy(), x.copy()
    for _ in range(3000):
        xf, xn = flap.step(xf, w, 1e-3), noflap.step(xn, w, 1e-3)
    assert 0 < xf[11] < 0.9 * xn[11]


def _mirror_state(x):
    """Reflection y -> -y: y, vy, roll, yaw, p, r change sign."""
    return x * np.array([1, -1, 1, -1, 1, -1, 1, -1, 1, -1, 1, -1.0])


@pytest.mark.parametrize("name,layout,perm", [("simple", "x", [1, 0, 3, 2]), ("full", "plus", [0, 3, 2, 1]),
                                              ("simple", "plus", [0, 3, 2, 1])])
def test_mirror_symmetry(name, layout, perm, rtb_vehicle):
    """Mirroring the state and the rotors (mirror-image rotor, opposite spin) mirrors the derivative."""
    model = build_model(name, with_frame(rtb_vehicle, layout=layout))
    rng = np.random.default_rng(7)
    for _ in range(50):
        x = np.r_[rng.uniform(-5, 5, 3), rng.uniform(-0.8, 0.8, 3), rng.uniform(-4, 4, 3), rng.uniform(-2, 2, 3)]
        w = model.spins * rng.uniform(500, 1200, 4)
        dx = model.derivative(x, w)
        dxm = model.derivative(_mirror_state(x), -w[perm])
        np.testing.assert_allclose(dxm, _mirror_state(dx), rtol=1e-10, atol=1e-10)


def test_angular_momentum_and_energy_conserved_without_torques(rtb_vehicle):
    """Rotors stopped, tumbling: world angular momentum R J w and rotational energy are constant."""
    model = build_model("full", rtb_vehicle)
    jdiag = np.array(rtb_vehicle.inertia_kg_m2)
    x = hover_state((0, 0, -1000))
    x[9:12] = [0.3, 1.1, -0.7]

    def invariants(s):
        phi, the, psi = s[3:6]
        rz = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
        ry = np.array([[math.cos(the), 0, math.sin(the)], [0, 1, 0], [-math.sin(the), 0, math.cos(the)]])
        rx = np.array([[1, 0, 0], [0, math.cos(phi), -math.sin(phi)], [0, math.sin(phi), math.cos(phi)]])
        return rz @ ry @ rx @ (jdiag * s[9:12]), 0.5 * np.sum(jdiag * s[9:12] ** 2)

    h0, e0 = invariants(x)
    for _ in range(1000):
        x = model.step(x, np.zeros(4), 1e-3)
    h1, e1 = invariants(x)
    assert abs(x[4]) < 1.4  # stayed clear of the Euler singularity
    np.testing.assert_allclose(h1, h0, rtol=1e-9, atol=1e-11)
    assert e1 == pytest.approx(e0, rel=1e-9)


@pytest.mark.parametrize("name", ["simple", "full"])
def test_rk4_converges_with_order_four(name, rtb_vehicle):
    """Error against solve_ivp (DOP853, tight tolerances) falls 16-fold per halving of the step."""
    model = build_model(name, rtb_vehicle)
    x0 = hover_state((0, 0, -50))
    x0[6:12] = [2.0, -1.0, 0.5, 0.4, -0.3, 0.2]
    w = model.spins * np.array([880.0, 850.0, 845.0, 870.0])
    t_end = 1.0
    ref = solve_ivp(lambda t, y: model.derivative(y, w), (0, t_end), x0, method="DOP853",
                    rtol=1e-13, atol=1e-13).y[:, -1]
    errors = []
    for dt in (0.04, 0.02, 0.01):
        x = x0.copy()
        for _ in range(round(t_end / dt)):
            x = model.step(x, w, dt)
        errors.append(np.max(np.abs(x - ref)))
    ratios = [errors[i] / errors[i + 1] for i in range(2)]
    assert all(12 < r < 20 for r in ratios), (errors, ratios)


def test_model2_reduces_to_model1_with_its_extra_physics_off(rtb_vehicle):
    """No flapping, no -w x Jw, rotor plane at the CoG: Model 2 equals Model 1 at level attitude and
    for single-axis rotation; otherwise they differ only by the Euler-rate map, a second-order term."""
    v = with_frame(rtb_vehicle, rotor_height_m=0.0)
    m1 = build_model("simple", v)
    m2 = build_model("full", v, ModelOptions(flapping=False, gyroscopic=False))
    rng = np.random.default_rng(3)
    w = m1.spins * rng.uniform(700, 1000, 4)
    level = hover_state((1, 2, -3), 0.4)
    level[6:9] = [1.0, -2.0, 0.5]
    np.testing.assert_allclose(m2.derivative(level, w), m1.derivative(level, w), rtol=1e-12, atol=1e-12)
    roll_only = level.copy()
    roll_only[3], roll_only[9] = 0.3, 0.8
    w_roll = m1.spins * np.array([860.0, 900.0, 860.0, math.sqrt(2 * 860.0**2 - 900.0**2)])  # roll moment only
    np.testing.assert_allclose(m2.derivative(roll_only, w_roll), m1.derivative(roll_only, w_roll),
                               rtol=1e-12, atol=1e-12)

    def gap(scale, rotors):
        x = level.copy()
        x[3:5] = scale * np.array([0.3, -0.2])
        x[9:12] = scale * np.array([0.5, 0.4, -0.6])
        return np.max(np.abs(m2.derivative(x, rotors)[9:12] - m1.derivative(x, rotors)[9:12]))

    # the gap is W(eta) eta'' + W' eta' - eta'': O(angle x moment) + O(rate^2)
    assert gap(0.1, m1.hover_speeds()) / gap(0.05, m1.hover_speeds()) == pytest.approx(4.0, rel=0.1)
    assert gap(0.01, w) / gap(0.005, w) == pytest.approx(2.0, rel=0.1)
