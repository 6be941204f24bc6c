"""Attitude, body-rate and acceleration setpoints in both controllers (physics, no sockets).

Closed forms hold on Model 1 with the exact mixer: its angular equations are M / J on the Euler
angles and the mixer delivers the demand exactly, so each loop is the linear system its law says.
The controller is sampled every step and held (zero-order hold), which delays the loop by half a
step: the tolerances below are that delay's bound, computed from the step size.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from numba import njit

from mavquad.control import kernels as ck
from mavquad.control.controllers import build_controller
from mavquad.control.reference import AttitudeSetpoint, RateSetpoint, Setpoint
from mavquad.models import build_model
from mavquad.params import load_controller
from mavquad.simulate import Flight, simulate
from mavquad.state import hover_state

from .conftest import with_frame

CONTROLLERS = ("paper_pd", "rvc3_cascade")
MIRROR = np.array([1, -1, 1, -1, 1, -1, 1, -1, 1, -1, 1, -1.0])  # (x, z, pitch, ...) kept; (y, roll, yaw, ...) flipped


def _fly(model, ctrl, x0, sp, duration_s, dt_s=1e-3):
    """States at every step of ``duration_s`` towards one fixed setpoint; fails on any crash."""
    flight = Flight(model, ctrl, x0, dt_s)
    xs = [flight.x.copy()]
    for _ in range(round(duration_s / dt_s)):
        assert flight.tick(sp) is None, flight.end
        xs.append(flight.x.copy())
    return np.arange(len(xs)) * dt_s, np.array(xs)


def _weight(vehicle):
    return vehicle.mass_kg * vehicle.gravity_m_s2


def _second_order_step(t, step, wn, zeta):
    """Unit-gain step response of x'' = wn^2 (step - x) - 2 zeta wn x' from rest."""
    if abs(zeta - 1.0) < 1e-9:
        return step * (1 - (1 + wn * t) * np.exp(-wn * t))
    assert zeta < 1.0
    wd = wn * math.sqrt(1 - zeta * zeta)
    return step * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta * zeta) * np.sin(wd * t)))


@pytest.mark.parametrize("cname", CONTROLLERS)
@pytest.mark.parametrize("mname", ["simple", "full"])
@pytest.mark.parametrize("layout", ["x", "plus"])
def test_hover_attitude_with_weight_thrust_is_an_equilibrium(cname, mname, layout, paper_vehicle):
    """Level, heading held, thrust m g: the rotors get the hover speeds and the state stays put for 3 s."""
    v = with_frame(paper_vehicle, layout=layout)
    model, ctrl = build_model(mname, v), build_controller(load_controller(cname), v)
    x0 = hover_state((1.0, -2.0, -5.0), yaw_rad=0.3)
    sp = AttitudeSetpoint(0.0, 0.0, 0.3, _weight(v))
    np.testing.assert_allclose(ctrl(x0, sp), model.hover_speeds(), rtol=1e-12)
    _, xs = _fly(model, ctrl, x0, sp, 3.0)
    np.testing.assert_allclose(xs, np.broadcast_to(x0, xs.shape), rtol=0, atol=1e-9)


def _roll_loop(cname, ctrl, vehicle):
    """(wn, zeta) of the roll loop on Model 1: PD phi'' = kp e - kd phi'; cascade J phi'' = P e - P D phi'."""
    if cname == "paper_pd":
        wn2, two_zeta_wn = ctrl.gains.kp_att, ctrl.gains.kd_att
    else:
        jx = vehicle.inertia_kg_m2[0]
        wn2, two_zeta_wn = ctrl.gains.p_att / jx, ctrl.gains.p_att * ctrl.gains.d_att / jx
    wn = math.sqrt(wn2)
    return wn, two_zeta_wn / (2 * wn)


@pytest.mark.parametrize("cname", CONTROLLERS)
def test_roll_step_on_model1_is_the_closed_form_second_order_response(cname, paper_vehicle):
    """A 10 deg roll command: phi(t) is the law's second-order step response (paper PD: wn^2 = kp_att,
    2 zeta wn = kd_att, 10 rad/s, zeta 0.8; cascade on J_xx = 0.05: 20 rad/s, zeta 1) to the half-step
    hold delay, pitch and yaw stay zero, and the steady tilt is the command."""
    model, ctrl = build_model("simple", paper_vehicle), build_controller(load_controller(cname), paper_vehicle)
    assert ctrl.mixer.preset == "exact"
    step, dt = math.radians(10.0), 1e-4
    t, xs = _fly(model, ctrl, hover_state((0, 0, -50.0)), AttitudeSetpoint(step, 0.0, 0.0, _weight(paper_vehicle)),
                 3.0, dt)
    wn, zeta = _roll_loop(cname, ctrl, paper_vehicle)
    expected = _second_order_step(t, step, wn, zeta)
    hold_delay_bound = dt * np.abs(np.gradient(expected, t)).max()  # a delay of dt/2, bounded twice over
    np.testing.assert_allclose(xs[:, 3], expected, rtol=0, atol=hold_delay_bound)
    np.testing.assert_allclose(xs[:, 4:6], 0.0, atol=1e-12)
    assert xs[-1, 3] == pytest.approx(step, abs=1e-6) and abs(xs[-1, 9]) < 1e-6


def _yaw_rate_gain(cname, ctrl, vehicle):
    """1/s of the yaw-rate loop on Model 1: PD r' = kd_yaw (r_d - r); cascade J_zz r' = P_yaw D_yaw (r_d - r)."""
    if cname == "paper_pd":
        return ctrl.gains.kd_yaw
    return ctrl.gains.p_yaw * ctrl.gains.d_yaw / vehicle.inertia_kg_m2[2]


@pytest.mark.parametrize("cname,rate", [("paper_pd", 0.5), ("rvc3_cascade", 0.02)])
def test_yaw_rate_step_on_model1_is_first_order(cname, rate, paper_vehicle):
    """RateSetpoint r_d, Model 1 without drag: r(t) = r_d (1 - exp(-k t)), k = kd_yaw = 4 1/s (PD) or
    P_yaw D_yaw / J_zz = 100 1/s (cascade), to the hold's k dt / 2; the vehicle stays level and hovers.
    The cascade's command is small because its rate gain (10 N m s/rad) saturates the yaw authority
    (0.3 N m) at once for larger steps."""
    model, ctrl = build_model("simple", paper_vehicle), build_controller(load_controller(cname), paper_vehicle)
    assert np.allclose(paper_vehicle.drag.angular_n_m_s_per_rad, 0.0)
    dt = 1e-4
    x0 = hover_state((0, 0, -50.0))
    t, xs = _fly(model, ctrl, x0, RateSetpoint((0.0, 0.0, rate), _weight(paper_vehicle)), 2.0, dt)
    k = _yaw_rate_gain(cname, ctrl, paper_vehicle)
    np.testing.assert_allclose(xs[:, 11], rate * (1 - np.exp(-k * t)), rtol=0, atol=rate * k * dt / 2)
    assert xs[-1, 11] == pytest.approx(rate, rel=1e-3)  # reached: 1 - exp(-8) for the PD
    np.testing.assert_allclose(xs[:, 3:5], 0.0, atol=1e-12)
    np.testing.assert_allclose(xs[:, :3], np.broadcast_to(x0[:3], (len(t), 3)), atol=1e-9)


@pytest.mark.parametrize("cname,rate,reached", [("paper_pd", 0.5, 0.95), ("rvc3_cascade", 0.02, 0.99)])
def test_yaw_rate_on_model2_is_reached_but_for_the_flapping_yaw_drag(cname, rate, reached, paper_vehicle):
    """Model 2: the rotors' flapping in the edgewise flow of the yaw rotation is a yaw drag, which a
    rate loop without integral leaves as a steady deficit: 2.7 % for the PD's slow yaw loop, 0.1 % for
    the cascade; roll and pitch rates stay zero."""
    model, ctrl = build_model("full", paper_vehicle), build_controller(load_controller(cname), paper_vehicle)
    _, xs = _fly(model, ctrl, hover_state((0, 0, -50.0)), RateSetpoint((0.0, 0.0, rate), _weight(paper_vehicle)), 3.0)
    assert reached * rate < xs[-1, 11] < rate
    np.testing.assert_allclose(xs[:, 9:11], 0.0, atol=1e-12)


@pytest.mark.parametrize("cname", CONTROLLERS)
def test_body_rate_feed_forward_at_zero_attitude_error_is_the_rate_loop(cname, paper_vehicle):
    """Level, on the commanded attitude: the attitude law reduces to its damping, which is the rate law,
    M = J kd (w_d - w) (PD) and P D (w_d - w) (cascade), for any body rates and feed-forward."""
    ctrl = build_controller(load_controller(cname), paper_vehicle)
    rng = np.random.default_rng(3)
    for _ in range(50):
        x = hover_state((0, 0, -5.0), yaw_rad=float(rng.uniform(-3, 3)))
        x[9:12] = rng.uniform(-2, 2, 3)
        ff = tuple(rng.uniform(-2, 2, 3))
        m_att, t_att = ctrl.demand(x, AttitudeSetpoint(0.0, 0.0, float(x[5]), 30.0, ff))
        m_rate, t_rate = ctrl.demand(x, RateSetpoint(ff, 30.0))
        np.testing.assert_allclose(m_att, m_rate, rtol=1e-12, atol=1e-12)
        assert t_att == t_rate == 30.0


@pytest.mark.parametrize("cname", CONTROLLERS)
@pytest.mark.parametrize("mname", ["simple", "full"])
def test_level_thrust_command_gives_the_vertical_acceleration(cname, mname, paper_vehicle):
    """Level AttitudeSetpoint with thrust T: the vertical acceleration is T/m - g (up), i.e. z'' = g - T/m in NED,
    at the start on both models; on Model 1 it stays level and climbs (sinks) with exactly that acceleration."""
    model, ctrl = build_model(mname, paper_vehicle), build_controller(load_controller(cname), paper_vehicle)
    m, g = paper_vehicle.mass_kg, paper_vehicle.gravity_m_s2
    x0 = hover_state((0, 0, -50.0))
    for thrust in (0.6 * m * g, 1.3 * m * g):
        sp = AttitudeSetpoint(0.0, 0.0, 0.0, thrust)
        dx = model.derivative(x0, ctrl(x0, sp))
        assert dx[8] == pytest.approx(g - thrust / m, rel=1e-12)
        np.testing.assert_allclose(dx[[6, 7, 9, 10, 11]], 0.0, atol=1e-12)
        if mname == "simple":
            t, xs = _fly(model, ctrl, x0, sp, 1.0)
            np.testing.assert_allclose(xs[:, 8], (g - thrust / m) * t, rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(xs[:, 2], x0[2] + 0.5 * (g - thrust / m) * t**2, rtol=1e-12, atol=1e-9)


ACC_NED = np.array([1.0, -0.6, -0.5])  # m/s^2, climbing
P0_NED = np.array([0.0, 0.0, -20.0])
ACC_YAW = 0.4


def _accelerating(feed_forward: bool):
    """p = p0 + a t^2 / 2, v = a t, with or without acc_ned = a; heading held."""
    acc = tuple(ACC_NED) if feed_forward else (0.0, 0.0, 0.0)
    return lambda t: Setpoint(tuple(P0_NED + ACC_NED * t * t / 2), tuple(ACC_NED * t), ACC_YAW, acc_ned=acc)


def _tracking_error(model, ctrl, feed_forward: bool, duration_s: float = 8.0):
    """Position error (NED) over time against the accelerating reference."""
    ref = _accelerating(feed_forward)
    result = simulate(model, ctrl, ref, hover_state(tuple(P0_NED), ACC_YAW), duration_s)
    assert result.completed
    return result.t, result.x[:, :3] - (P0_NED + np.outer(result.t**2 / 2, ACC_NED)), result.x


@pytest.mark.parametrize("mname,min_ratio", [("simple", 20.0), ("full", 3.0)])
def test_paper_pd_tracks_a_constant_acceleration_with_feed_forward(mname, min_ratio, paper_vehicle):
    """Without acc_ned the PD needs an error a / kp to produce a (0.25, 0.15, 0.06 m on x, y, z); with it
    the error after t = 4 s drops 41-fold on Model 1 (7 mm left, on z: the paper's u1 is not divided by
    cos(tilt)) and 5-fold on Model 2 (its rotor drag at up to 8 m/s is not fed forward). Over the whole
    flight, the first second's attitude transient included, 5.7-fold on Model 1."""
    model = build_model(mname, paper_vehicle)
    ctrl = build_controller(load_controller("paper_pd"), paper_vehicle)
    errors = {}
    for ff in (False, True):
        t, e, _ = _tracking_error(model, ctrl, ff)
        errors[ff] = np.linalg.norm(e[t >= 4.0], axis=1).max()
    assert errors[False] > 0.25
    assert errors[False] / errors[True] > min_ratio, errors


def _body_velocity(x):
    """R^T v: the body-frame velocity the cascade's position law damps."""
    phi, the, psi = x[3:6]
    rz = np.array([[math.cos(psi), -math.sin(psi), 0], [math.sin(psi), math.cos(psi), 0], [0, 0, 1]])
    ry = np.array([[math.cos(the), 0, math.sin(the)], [0, 1, 0], [-math.sin(the), 0, math.cos(the)]])
    rx = np.array([[1, 0, 0], [0, math.cos(phi), -math.sin(phi)], [0, math.sin(phi), math.cos(phi)]])
    return (rz @ ry @ rx).T @ x[6:9]


@pytest.mark.parametrize("mname", ["simple", "full"])
def test_cascade_feed_forward_removes_the_acceleration_part_of_its_lag(mname, paper_vehicle):
    """The toolbox cascade damps the absolute velocity (it never reads vel_ned), so on a moving reference
    it lags by D_xy v_B whatever the feed-forward. What acc_ned removes is the extra a_B / (g P_xy) that
    its P term otherwise needs to tilt for a: the lag beyond D_xy v_B differs by (0.70, -0.96) m (heading
    frame) without and with it, to 2 % on both models from t = 6 s (Model 2's rotor drag grows with speed,
    alike in both runs). On Model 1 that lag drops 13-fold, to 9 cm and falling: the climb's extra thrust
    T0 (1 - a_d / g) tilts 5 % harder than a / g assumes, as PX4's decoupled tilt (MPC_ACC_DECOUPLE = 1).
    The total error hardly changes (15.1 -> 14.0 m at 8 s): it is the velocity lag."""
    model = build_model(mname, paper_vehicle)
    ctrl = build_controller(load_controller("rvc3_cascade"), paper_vehicle)
    gains, g = ctrl.gains, paper_vehicle.gravity_m_s2
    cs, ss = math.cos(ACC_YAW), math.sin(ACC_YAW)
    heading = np.array([[cs, ss], [-ss, cs]])  # world (N, E) -> heading frame, as the cascade's e_B

    def late(ff):
        """Heading-frame lag behind the reference beyond D_xy v_B, for t >= 6 s."""
        t, e, xs = _tracking_error(model, ctrl, ff)
        lag = -(heading @ e[t >= 6.0, :2].T).T
        v_body = np.array([_body_velocity(x)[:2] for x in xs[t >= 6.0]])
        return lag - gains.d_xy * v_body

    beyond_off, beyond_on = late(False), late(True)
    acc_part = heading @ ACC_NED[:2] / (g * gains.p_xy)
    np.testing.assert_allclose(beyond_off - beyond_on, np.broadcast_to(acc_part, beyond_on.shape), rtol=0.02)
    if mname == "simple":
        ratio = np.linalg.norm(beyond_off, axis=1).max() / np.linalg.norm(beyond_on, axis=1).max()
        assert ratio > 10.0, ratio


# The laws before the setpoint kinds were added, copied verbatim: with acc_ned = 0 the controllers
# must reproduce them bit for bit.
@njit(cache=False)
def _old_paper_pd(x, sp, k, mass, jx, jy, jz, g):
    phi, the, psi = x[3], -x[4], -x[5]
    droll, dpitch_ned, dyaw_ned = ck.euler_rates(x)
    dthe, dpsi = -dpitch_ned, -dyaw_ned
    ex, ey, ez = sp[0] - x[0], -(sp[1] - x[1]), -(sp[2] - x[2])
    evx, evy, evz = sp[3] - x[6], -(sp[4] - x[7]), -(sp[5] - x[8])
    u1 = k[ck.KP_Z] * ez + k[ck.KD_Z] * evz + g
    if k[ck.TILT_COMP] != 0.0:
        u1 /= max(math.cos(the) * math.cos(phi), 0.5)
    u1 = max(u1, 0.1 * g)
    ax = k[ck.KP_XY] * ex + k[ck.KD_XY] * evx
    ay = k[ck.KP_XY] * ey + k[ck.KD_XY] * evy
    smax = k[ck.MAX_TILT_SIN]
    s_psi, c_psi = math.sin(psi), math.cos(psi)
    phi_d = math.asin(min(max((ax * s_psi - ay * c_psi) / u1, -smax), smax))
    the_d = math.asin(min(max((ax * c_psi + ay * s_psi) / (u1 * math.cos(phi_d)), -smax), smax))
    u2 = k[ck.KP_ATT] * (the_d - the) - k[ck.KD_ATT] * dthe
    u3 = k[ck.KP_ATT] * (phi_d - phi) - k[ck.KD_ATT] * droll
    u4 = k[ck.KP_YAW] * ck.wrap_pi(-sp[6] - psi) + k[ck.KD_YAW] * (-sp[7] - dpsi)
    return jx * u3, -jy * u2, -jz * u4, mass * u1


@njit(cache=False)
def _old_cascade(x, sp, k):
    phi, the, psi = x[3], x[4], x[5]
    cs, ss = math.cos(psi), math.sin(psi)
    ex, ey = sp[0] - x[0], sp[1] - x[1]
    ebx, eby = cs * ex + ss * ey, -ss * ex + cs * ey
    cf, sf, ct, st = math.cos(phi), math.sin(phi), math.cos(the), math.sin(the)
    vx, vy, vz = x[6], x[7], x[8]
    vbx = ct * cs * vx + ct * ss * vy - st * vz
    vby = (sf * st * cs - cf * ss) * vx + (sf * st * ss + cf * cs) * vy + sf * ct * vz
    vbz = (cf * st * cs + sf * ss) * vx + (cf * st * ss - sf * cs) * vy + cf * ct * vz
    roll_d = k[ck.P_XY] * (eby - k[ck.D_XY] * vby)
    pitch_d = -k[ck.P_XY] * (ebx - k[ck.D_XY] * vbx)
    droll, dpitch, dyaw = ck.euler_rates(x)
    tau_roll = k[ck.P_ATT] * (roll_d - phi - k[ck.D_ATT] * droll)
    tau_pitch = k[ck.P_ATT] * (pitch_d - the - k[ck.D_ATT] * dpitch)
    tau_yaw = k[ck.P_YAW] * (ck.wrap_pi(sp[6] - psi) - k[ck.D_YAW] * dyaw)
    thrust = k[ck.T0] - k[ck.P_Z] * (sp[2] - x[2] - k[ck.D_Z] * vbz)
    return tau_roll, tau_pitch, tau_yaw, thrust


@pytest.mark.parametrize("cname", ["paper_pd", "rvc3_cascade", "sl_quadrotor_cascade"])
def test_position_setpoint_without_acceleration_is_bit_identical_to_the_old_law(cname, paper_vehicle, rtb_vehicle):
    """Random states and position setpoints (acc_ned = 0, default or explicit): the same moments, thrust and
    rotor speeds, to the bit, as the laws were before."""
    rng = np.random.default_rng(11)
    scale = np.array([5, 5, 5, 0.5, 0.5, 3, 3, 3, 3, 2, 2, 2.0])
    for v in (paper_vehicle, rtb_vehicle):
        ctrl = build_controller(load_controller(cname), v)
        m = ctrl.mixer
        for i in range(500):
            x = rng.normal(size=12) * scale
            pos, vel = tuple(rng.normal(size=3) * 5), tuple(rng.normal(size=3) * 2)
            yaw, yaw_rate = float(rng.normal() * 3), float(rng.normal())
            sp = Setpoint(pos, vel, yaw, yaw_rate) if i % 2 else Setpoint(pos, vel, yaw, yaw_rate, (0.0, 0.0, 0.0))
            vec = np.array([*pos, *vel, yaw, yaw_rate])
            if cname == "paper_pd":
                old = _old_paper_pd(x, vec, ctrl._k, v.mass_kg, *v.inertia_kg_m2, v.gravity_m_s2)
            else:
                old = _old_cascade(x, vec, ctrl._k)
            moment, thrust = ctrl.demand(x, sp)
            np.testing.assert_array_equal(np.array([*moment, thrust]).view(np.uint64), np.array(old).view(np.uint64))
            rotors = ck.mix(m.inverse, m.spins, m.w2_min, m.w2_max, *old)
            np.testing.assert_array_equal(ctrl(x, sp).view(np.uint64), rotors.view(np.uint64))


@pytest.mark.parametrize("cname", CONTROLLERS)
@pytest.mark.parametrize("mname", ["simple", "full"])
def test_mirrored_attitude_commands_give_mirrored_responses(cname, mname, paper_vehicle):
    """The X frame is its own mirror image (rotor 1 <-> 2, 3 <-> 4, opposite spins), so roll +/-0.2 rad
    (with pitch 0.05 rad, roll-rate feed-forward +/-0.1 rad/s, 5 % extra thrust) fly mirrored flights:
    y, roll, yaw and their rates flip, the rest is equal, to rounding, on both models."""
    v = paper_vehicle
    assert v.frame.layout == "x"
    model, ctrl = build_model(mname, v), build_controller(load_controller(cname), v)
    flights = [_fly(model, ctrl, hover_state((0, 0, -50.0)),
                    AttitudeSetpoint(s * 0.2, 0.05, 0.0, 1.05 * _weight(v), (s * 0.1, 0.0, 0.0)), 2.0)[1]
               for s in (1.0, -1.0)]
    assert flights[0][-1, 3] > 0.2 and flights[0][-1, 7] > 1.0  # rolled right, flying East
    np.testing.assert_allclose(flights[1], flights[0] * MIRROR, rtol=0, atol=1e-12)


@pytest.mark.parametrize("cname", CONTROLLERS)
def test_anything_else_is_not_a_setpoint(cname, paper_vehicle):
    ctrl = build_controller(load_controller(cname), paper_vehicle)
    with pytest.raises(TypeError, match="not a control setpoint"):
        ctrl(hover_state(), (0.0, 0.0, 0.0))
