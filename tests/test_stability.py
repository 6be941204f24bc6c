"""Linear stability at hover (``mavquad.stability``): the trim is an equilibrium, the Jacobians agree with a
second method, Model 1 + paper PD has its closed-form poles, and the predicted boundary on the arm-length x
controller-rate map is where simulated flights stop holding (``mavquad.stability_map``, flown with
``mavquad.batch``); ``mavquad stability`` prints it and refuses bad input in one line."""

from __future__ import annotations

import numpy as np
import pytest

from mavquad import cli
from mavquad.control.reference import AttitudeSetpoint
from mavquad.models import kernels as mk
from mavquad.params import load_controller
from mavquad.stability import TRIM_TOL, analyse, jacobian, linearize, rk4_map, trim, zoh_map
from mavquad.stability_map import HOVER_SETPOINT, build_loop, stability_map

# (model, vehicle, controller, layout, mixer): Model 1 with the paper PD, Model 2 in the toolbox's loop
LOOPS = [("simple", "paper_l1", "paper_pd", None, None),
         ("full", "paper_l1", "sl_quadrotor_cascade", "plus", None),
         ("full", "paper_l2", "sl_quadrotor_cascade", "plus", None),
         ("full", "paper_l2", "sl_quadrotor_cascade", "plus", "exact"),
         ("full", "rtb_quadrotor", "rvc3_cascade", None, None)]
RATES = [100.0, 250.0, 500.0, 1000.0, 2000.0, 0.0]  # 0: every step (4 kHz at the map's 0.25 ms)
ARMS = [0.2, 0.25, 0.315, 0.4, 0.5, 0.6, 0.7, 0.8, 1.0, 1.2, 1.5]


def _loop(model, vehicle, controller, layout=None, mixer=None, arm=None):
    return build_loop(model, vehicle, controller, layout=layout, mixer=mixer, arm_m=arm)


@pytest.mark.parametrize("spec", LOOPS, ids=lambda s: "-".join(str(p) for p in s if p))
def test_trim_is_an_equilibrium_inside_the_mixer_limits(spec):
    """f(x*, c(x*)) = 0 to 1e-9 recomputed from the model; the rotors are inside the clip; the cascade hovers
    where its thrust T0 - P_z (z* - z) equals the weight (T0 = 40 N > m g = 39.24 N: 0.19 m high)."""
    model, controller = _loop(*spec)
    t = trim(model, controller, HOVER_SETPOINT)
    assert np.abs(model.derivative(t.x, controller(t.x, HOVER_SETPOINT))).max() <= TRIM_TOL
    assert t.residual <= TRIM_TOL and not t.saturated and t.margin_rad_s > 100.0
    np.testing.assert_allclose(np.abs(t.w), model.vehicle.hover_rotor_speed_rad_s(), rtol=1e-9)
    weight = model.vehicle.mass_kg * model.vehicle.gravity_m_s2
    assert t.thrust_n == pytest.approx(weight, rel=1e-12)
    cparams = load_controller(spec[2])
    if cparams.cascade is not None:
        offset = (cparams.cascade.thrust_ff_n - weight) / cparams.cascade.p_z
        assert t.x[2] == pytest.approx(HOVER_SETPOINT.pos_ned[2] - offset, abs=1e-9)
    else:
        np.testing.assert_allclose(t.x[:3], HOVER_SETPOINT.pos_ned, atol=1e-12)
    np.testing.assert_allclose(t.x[3:], 0.0, atol=1e-12)


def test_a_hover_the_rotors_cannot_reach_is_refused():
    """With the clip below the hover speed there is no equilibrium: ``trim`` says so instead of linearising."""
    import dataclasses

    from mavquad.control.controllers import build_controller
    from mavquad.models import build_model
    from mavquad.params import load_vehicle

    v = load_vehicle("paper_l1")
    c = dataclasses.replace(load_controller("paper_pd"), rotor_speed_max_rad_s=800.0)
    with pytest.raises(ValueError, match="no hover equilibrium"):
        trim(build_model("simple", v), build_controller(c, v), HOVER_SETPOINT)


def test_jacobian_method_on_an_analytic_case():
    """Model 1's rotor Jacobian B at hover is analytic: dF_i/dw_i = 2 b w_i enters vd' (-1/m), p' (-y_i / Jx),
    q' (x_i / Jy) and r' (2 k |w_i| / Jz). The difference + Richardson Jacobian matches it to 1e-9 relative and
    its (truncation) error estimate bounds the actual error up to rounding (1e-11 of the largest entry)."""
    model, controller = _loop("simple", "paper_l1", "paper_pd")
    lin = linearize(model, controller, HOVER_SETPOINT)
    w, p = lin.trim.w, model.plant
    pos = p[mk.POS:mk.POS + 12].reshape(4, 3)
    exact = np.zeros((12, 4))
    df = 2 * p[mk.B] * w
    exact[8] = -df / p[mk.MASS]
    exact[9] = -pos[:, 1] * df / p[mk.JX]
    exact[10] = pos[:, 0] * df / p[mk.JY]
    exact[11] = 2 * p[mk.KQ] * np.abs(w) / p[mk.JZ]
    scale = np.abs(exact).max()
    np.testing.assert_allclose(lin.b, exact, rtol=0, atol=1e-9 * scale)
    b, err = jacobian(lambda ww: model.derivative(lin.trim.x, ww), w)
    assert np.all(np.abs(b - exact) <= err + 1e-11 * scale)


@pytest.mark.parametrize("rate_hz", [0.0, 250.0])
@pytest.mark.parametrize("mixer", ["matlab_cm4", "exact"])
def test_rk4_map_equals_the_flown_tick_differenced(mixer, rate_hz):
    """A second method for the whole chain: the map built from A, B, K and the RK4 polynomials equals the
    Jacobian (central differences) of the real nonlinear tick: compiled law and mixer once, then
    ``models.kernels.advance`` over the held steps, as ``simulate`` flies it. Model 2, toolbox cascade, l1."""
    model, controller = _loop("full", "paper_l1", "sl_quadrotor_cascade", "plus", mixer)
    dt = 1e-3
    report = analyse(model, controller, HOVER_SETPOINT, dt_s=dt, controller_rate_hz=rate_hz)
    contact = np.array([0.0, 2.0, 0.5, 0.0])  # no ground, no tilt limit

    def tick(x):
        w = controller(x, HOVER_SETPOINT)
        return mk.advance(model.kind, x, w, model.plant, dt, report.every, False, contact)[0]

    flown, _ = jacobian(tick, report.linearization.trim.x)
    predicted = rk4_map(report.linearization, dt, report.every)
    np.testing.assert_allclose(predicted, flown, rtol=0, atol=1e-6 * np.abs(flown).max())
    # the closed loop differenced directly agrees with A + B K
    direct, _ = jacobian(lambda x: model.derivative(x, controller(x, HOVER_SETPOINT)), report.linearization.trim.x)
    a_cl = report.linearization.a_cl
    np.testing.assert_allclose(a_cl, direct, rtol=0, atol=1e-7 * np.abs(a_cl).max())
    assert report.linearization.error.max() < 1e-7 * np.abs(a_cl).max()


def test_zoh_map_of_a_pure_integrator_chain_is_its_taylor_series():
    """Phi + Gamma K against a hand-built ZOH: for the attitude rate, whose plant is an integrator of the input,
    the ZOH and RK4 maps agree (the RK4 polynomials are exact on it) and the critical multiplier is 1 + lambda T."""
    model, controller = _loop("full", "paper_l2", "sl_quadrotor_cascade", "plus")
    lin = linearize(model, controller, HOVER_SETPOINT)
    for every in (1, 4):
        np.testing.assert_allclose(zoh_map(lin, every * 1e-3), rk4_map(lin, 1e-3, every), rtol=0, atol=1e-6)
    report = analyse(model, controller, HOVER_SETPOINT, dt_s=1e-3, lin=lin)
    assert report.rk4.critical.real == pytest.approx(1 + report.rk4.lam.real * 1e-3, abs=2e-3)


def _assert_loop(values, poly, copies):
    """The ``2 copies`` eigenvalues nearest the roots of quadratic ``poly`` have poly^copies as their polynomial
    (symmetric functions: well conditioned even for the double roots of a critically damped loop)."""
    roots = np.roots(poly)
    near = np.argsort([min(abs(v - r) for r in roots) for v in values])[:2 * copies]
    got = np.real_if_close(np.poly(values[near]), tol=1e6)
    want = np.poly(np.tile(roots, copies))
    np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-7 * np.abs(want).max())


def test_model1_paper_pd_has_its_closed_form_poles():
    """Model 1 + paper PD + exact mixer (params/controllers/paper_pd.toml): the altitude and yaw loops are
    s^2 + kd s + kp; the attitude loops (attitude setpoint) s^2 + kd_att s + kp_att, twice; with the position
    loop closed, x-theta and y-phi are s^2 (s^2 + kd_att s + kp_att) + kp_att (kd_xy s + kp_xy), and the
    whole characteristic polynomial is the product of the loops' polynomials."""
    g = load_controller("paper_pd").paper_pd
    model, controller = _loop("simple", "paper_l1", "paper_pd")
    pos = analyse(model, controller, HOVER_SETPOINT).continuous.values
    _assert_loop(pos, [1, g.kd_z, g.kp_z], 1)
    _assert_loop(pos, [1, g.kd_yaw, g.kp_yaw], 1)
    horizontal = np.polyadd(np.polymul([1, 0, 0], [1, g.kd_att, g.kp_att]), [g.kp_att * g.kd_xy, g.kp_att * g.kp_xy])
    whole = np.polymul(np.polymul([1, g.kd_z, g.kp_z], [1, g.kd_yaw, g.kp_yaw]), np.polymul(horizontal, horizontal))
    np.testing.assert_allclose(np.real(np.poly(pos)), whole, rtol=1e-7)
    weight = model.vehicle.mass_kg * model.vehicle.gravity_m_s2
    att = analyse(model, controller, AttitudeSetpoint(0.0, 0.0, 0.0, weight)).continuous.values
    moving = att[np.abs(att) > 1e-6]
    assert len(moving) == 6  # n, e, d and their rates are free: an attitude setpoint holds no position
    _assert_loop(moving, [1, g.kd_att, g.kp_att], 2)
    _assert_loop(moving, [1, g.kd_yaw, g.kp_yaw], 1)


def test_the_papers_two_runs_at_the_1ms_step():
    """Model 2 in sl_quadrotor (CM4), controller every 1 ms RK4 step, as the paper's runs: l1 is predicted stable
    and holds, l2 unstable (mode p/q, lambda T = -4: the CM4 attitude pole -2 d P_att D_att / J) and does not;
    the exact mixer at l2 is (just) stable and holds."""
    for mixer, arm, stable, lam in (("matlab_cm4", 0.315, True, -1260.0), ("matlab_cm4", 1.0, False, -4000.0),
                                    ("exact", 1.0, True, -2000.0)):
        [p] = stability_map([arm], [0.0], mixer=mixer, dt_s=1e-3)
        assert p.predicted_stable is stable and p.held is stable, (mixer, arm)
        model, controller = _loop("full", "paper_l1", "sl_quadrotor_cascade", "plus", mixer, arm)
        r = analyse(model, controller, HOVER_SETPOINT, dt_s=1e-3)
        assert r.continuous.values.real.min() == pytest.approx(lam, rel=2e-3)
        if not stable:
            assert r.rk4.lam.real == pytest.approx(lam, rel=2e-3) and set(r.rk4.mode) <= {"p", "q"}
        assert r.continuous.stable  # the loop itself is stable: the step makes the difference


def _check_map(points):
    """Outside the band near the boundary every flight does what the linear prediction says."""
    disagree = [p for p in points if p.held != p.predicted_stable]
    assert all(p.near_boundary for p in disagree), disagree
    assert sum(p.near_boundary for p in points) <= 0.2 * len(points)


def test_predicted_boundary_matches_the_flights_cm4():
    """Model 2, sl_quadrotor cascade, Control Mixer 4, physics at 0.25 ms: the map of arm length x controller rate.
    Flights (1 cm / 1 mrad / 1 mrad/s off the trim, 4 s) hold exactly where the RK4 map's |z| < 1, except within
    the band where a 5 % change of arm or step flips the verdict. The boundary moves with the rate: at each of
    500, 1000 and 2000 Hz short arms hold and long arms do not (CM4's attitude pole grows as 2 d)."""
    points = stability_map(ARMS, RATES, mixer="matlab_cm4")
    _check_map(points)
    by_rate = {rate: [p for p in points if p.rate_hz == rate] for rate in RATES}
    for rate in (100.0, 250.0):
        assert not any(p.predicted_stable or p.held for p in by_rate[rate])
    assert all(p.predicted_stable and p.held for p in by_rate[0.0])
    for rate in (500.0, 1000.0, 2000.0):
        verdicts = [p.predicted_stable for p in by_rate[rate]]
        assert verdicts[0] and not verdicts[-1] and verdicts == sorted(verdicts, reverse=True), rate
        assert all(set(p.mode) <= {"p", "q"} for p in by_rate[rate] if not p.predicted_stable)


def test_the_exact_mixer_has_no_arm_length_boundary():
    """The same map with the exact mixer: the attitude pole is -P_att D_att / J whatever d, so at every rate the
    verdict is the same for all arm lengths (no boundary in 0.2-1.5 m), and every flight agrees with it outside
    the band. At 2 kHz and every step all are stable and hold; at 1 kHz all sit on the boundary (|z| = 1 - 3e-7)
    and hold; at 500 Hz and below this cascade's attitude gain is too fast for the sample whatever the mixer."""
    points = stability_map(ARMS, RATES, mixer="exact")
    _check_map(points)
    for rate in RATES:
        row = [p for p in points if p.rate_hz == rate]
        assert len({p.predicted_stable for p in row}) == 1, rate
        radii = [p.radius for p in row]
        assert max(radii) - min(radii) <= 0.01 * max(radii), rate
    assert all(p.predicted_stable and p.held for p in points if p.rate_hz in (0.0, 2000.0, 1000.0))
    assert not any(p.predicted_stable or p.held for p in points if p.rate_hz in (100.0, 250.0, 500.0))


def test_cli_prints_the_three_sets_and_the_verdict(capsys):
    """``mavquad stability`` for the paper's l2 run: the trim, 12 eigenvalues per set and the verdict."""
    assert cli.main(["stability", "--vehicle", "paper_l2", "--layout", "plus"]) == 0
    out = capsys.readouterr().out
    assert "max |f(x*, w*)| = " in out and "inside, margin 246.3 rad/s" in out
    assert "-3999.05" in out and "lambda T = -4" in out
    for name in ("continuous", "ZOH", "RK4", "RK4, law in stages"):
        assert f"\n  {name} " in out
    assert "verdict (as simulate flies it: RK4, law held over its period): UNSTABLE" in out
    assert cli.main(["stability", "--set", "vehicle.frame.arm_length_m=0.315", "--layout", "plus",
                     "--set", "controller.cascade.p_att=100", "--rate", "500", "--dt", "0.00025"]) == 0
    out = capsys.readouterr().out
    assert "controller every 8 steps (T = 2 ms, 500 Hz" in out and ": UNSTABLE" in out
    assert cli.main(["stability", "--model", "simple", "--controller", "paper_pd"]) == 0
    assert "): STABLE" in capsys.readouterr().out


@pytest.mark.parametrize("argv", [
    ["--dt", "0"], ["--dt", "nan"], ["--rate", "-5"], ["--rate", "inf"], ["--model", "nope"],
    ["--set", "vehicle.frame.arm_length_m"], ["--set", "vehicle.frame.nope=1"], ["--set", "wind.speed=3"],
    ["--set", "vehicle.frame.arm_length_m=-1"], ["--set", "vehicle.frame.arm_length_m=abc"],
    ["--set", "vehicle.frame=1"], ["--set", "controller.mixer=foo"], ["--vehicle", "no_such_vehicle"],
    ["--set", "controller.rotor_speed_max_rad_s=800", "--model", "simple", "--controller", "paper_pd"],
])
def test_cli_bad_input_is_one_line_and_exit_2(argv, capsys):
    try:
        code = cli.main(["stability", *argv])
    except SystemExit as exc:
        code = exc.code
    assert code == 2
    captured = capsys.readouterr()
    assert captured.out == "" and len(captured.err.strip().splitlines()) == 1
