"""Wind: Dryden spectra and intensities, seeding, the steady/gust/profile conventions, parameter
validation, and the wind through both models' kernels (closed forms, Galilean invariance, and zero
wind bit for bit the still-air results recorded before the wind existed)."""

from __future__ import annotations

import dataclasses
import itertools
import math
from pathlib import Path

import numpy as np
import pytest
from scipy.signal import welch

from mavquad.autopilot.tunables import TUNABLES
from mavquad.models import ModelOptions, build_model, kernels, rotor_drag_n_s_per_m
from mavquad.params import ParamsError, load_vehicle, validate_vehicle
from mavquad.state import hover_state
from mavquad.wind import BOUNDS, FT_M, WindField, WindParams, dryden_scales, param_name

REFERENCE = Path(__file__).parent / "data" / "wind0_reference.npy"
W = slice(kernels.WIND, kernels.WIND + 3)


def _series(params: WindParams, n: int, fs: float, h_m: float, airspeed: float, seed: int = 0) -> np.ndarray:
    """``n`` samples at ``fs`` Hz, the vehicle flying North at ``airspeed`` through calm mean air at ``h_m``."""
    field = WindField(params, seed=seed)
    pos, vel = (0.0, 0.0, -h_m), (airspeed, 0.0, 0.0)
    return np.array([field.sample(i / fs, pos, vel, 1.0 / fs) for i in range(n)])


# ---------------------------------------------------------------- Dryden turbulence
def _phi_u(omega, sigma, scale, v):
    """Dryden longitudinal PSD, one-sided in omega (rad/s): integral over [0, inf) = sigma^2."""
    return sigma**2 * 2 * scale / (math.pi * v) / (1 + (scale * omega / v) ** 2)


def _phi_vw(omega, sigma, scale, v):
    """Dryden lateral / vertical PSD, one-sided in omega (rad/s)."""
    k = (scale * omega / v) ** 2
    return sigma**2 * scale / (math.pi * v) * (1 + 3 * k) / (1 + k) ** 2


def test_dryden_spectra_and_intensities_match_the_transfer_functions():
    """2^18 samples at 100 Hz, 10 ft, 30 m/s: Welch PSDs of u, v, w against the analytic Dryden PSDs
    (folded at the sampling rate, as any sampled process is) in 10 log-spaced bands from 0.2 to 40 Hz
    (corners: 0.21 Hz for u and v, 1.6 Hz for w), and each variance against sigma^2."""
    fs, n, airspeed, h_ft, turb = 100.0, 2**18, 30.0, 10.0, 2.0
    s = _series(WindParams(wind_turb=turb), n, fs, h_ft * FT_M, airspeed, seed=3)
    sigma_uv, sigma_w, l_uv, l_w = dryden_scales(h_ft, turb)
    assert math.isclose(sigma_uv, turb * ((0.177 + 0.000823 * 20) / (0.177 + 0.000823 * 10)) ** 0.4)
    assert math.isclose(l_w, 10 * FT_M) and math.isclose(l_uv, 10 / (0.177 + 0.00823) ** 1.2 * FT_M)
    f, psd = welch(s, fs=fs, nperseg=4096, axis=0)  # one-sided, per Hz
    edges = np.geomspace(0.2, 40.0, 11)
    for axis, (phi, sigma, scale) in enumerate(((_phi_u, sigma_uv, l_uv), (_phi_vw, sigma_uv, l_uv),
                                                (_phi_vw, sigma_w, l_w))):
        # the sampled process's PSD: the continuous one folded at fs; per Hz = 2 pi per rad/s
        ref = sum(2 * math.pi * phi(2 * math.pi * np.abs(f + k * fs), sigma, scale, airspeed) for k in range(-300, 301))
        ratios = [np.exp(np.mean(np.log(psd[m, axis] / ref[m])))
                  for lo, hi in itertools.pairwise(edges) if (m := (f >= lo) & (f < hi)).sum()]
        assert len(ratios) == 10
        np.testing.assert_allclose(ratios, 1.0, atol=0.15, err_msg=f"axis {axis}")  # a band's error: 3-5 %
        assert abs(np.mean(np.log(ratios))) < 0.03
        # standard error of the variance ~ sqrt(2 T / duration): 2.4 % for u (T = L/V = 0.77 s), 0.9 % for w
        assert s[:, axis].var() == pytest.approx(sigma**2, rel=0.08 if axis < 2 else 0.03)
        assert abs(s[:, axis].mean()) < 0.05 * sigma


def test_turbulence_scales_follow_altitude_and_clamp_to_the_model_range():
    """sigma_w is constant (0.1 W20), sigma_u falls to sigma_w and L_u rises to 1000 ft at 1000 ft; clamped outside."""
    su_lo, sw_lo, _, _ = dryden_scales(10.0, 1.0)
    su_hi, sw_hi, lu_hi, lw_hi = dryden_scales(1000.0, 1.0)
    assert su_lo > su_hi and sw_lo == sw_hi
    assert su_hi == pytest.approx(sw_hi) and lu_hi == pytest.approx(1000 * FT_M) and lw_hi == pytest.approx(1000 * FT_M)
    assert dryden_scales(20.0, 1.0)[0] == pytest.approx(1.0)  # SIM_WIND_TURB is sigma_u at 20 ft
    assert dryden_scales(-5.0, 1.0) == dryden_scales(10.0, 1.0)
    assert dryden_scales(5000.0, 1.0) == dryden_scales(1000.0, 1.0)


def test_same_seed_same_wind_different_seed_different():
    p = WindParams(wind_spd=3.0, wind_dir=45.0, wind_turb=1.0, seed=7)
    a = _series(p, 3000, 125.0, 20.0, 5.0, seed=None)  # type: ignore[arg-type]
    b = _series(p, 3000, 125.0, 20.0, 5.0, seed=None)  # type: ignore[arg-type]
    c = _series(p, 3000, 125.0, 20.0, 5.0, seed=8)
    d = _series(dataclasses.replace(p, seed=8), 3000, 125.0, 20.0, 5.0, seed=None)  # type: ignore[arg-type]
    assert np.array_equal(a, b)
    assert np.array_equal(c, d)  # the constructor's seed overrides params.seed
    assert not np.allclose(a, c)


# ---------------------------------------------------------------- steady wind, profiles, gust
def test_calm_air_is_exactly_zero():
    field = WindField(WindParams(wind_dir=33.0, wind_dir_z=10.0))
    for t in (0.0, 1.0, 100.0):
        out = field.sample(t, (1.0, 2.0, -30.0), (5.0, -3.0, 1.0), 0.008)
        assert out == (0.0, 0.0, 0.0) and all(math.copysign(1.0, c) == 1.0 for c in out)  # +0.0, never -0.0


def test_steady_wind_conventions_and_profiles():
    """DIR is where it comes FROM (270: from the West, blowing East), DIR_Z = +90 an updraft; ArduPilot's profiles."""
    here, still = (0.0, 0.0, -15.0), (0.0, 0.0, 0.0)
    np.testing.assert_allclose(WindField(WindParams(wind_spd=5.0, wind_dir=270.0)).sample(0, here, still, 0.01),
                               (0.0, 5.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(WindField(WindParams(wind_spd=4.0, wind_dir=0.0)).sample(0, here, still, 0.01),
                               (-4.0, 0.0, 0.0), atol=1e-12)
    np.testing.assert_allclose(WindField(WindParams(wind_spd=2.0, wind_dir_z=90.0)).sample(0, here, still, 0.01),
                               (0.0, 0.0, -2.0), atol=1e-12)
    sqrt_law = WindField(WindParams(wind_spd=8.0, wind_dir=180.0, wind_t=0, wind_t_alt=60.0))
    assert sqrt_law.sample(0, here, still, 0.01)[0] == pytest.approx(8.0 * math.sqrt(15 / 60))
    assert sqrt_law.sample(0, (0, 0, -90.0), still, 0.01)[0] == pytest.approx(8.0)
    assert sqrt_law.sample(0, (0, 0, 0.5), still, 0.01)[0] == 0.0  # below home: no wind, not NaN
    linear = WindField(WindParams(wind_spd=8.0, wind_dir=180.0, wind_t=2, wind_t_alt=60.0, wind_t_coef=0.05))
    assert linear.sample(0, here, still, 0.01)[0] == pytest.approx(8.0 + (15 - 60) * 0.05)
    assert linear.sample(0, (0, 0, 100.0), still, 0.01)[0] == 0.0  # never negative


def test_one_cosine_gust():
    """0.5 G (1 - cos(2 pi (t - t0) / T)) from the gust direction, only within [t0, t0 + T]."""
    field = WindField(WindParams(wind_g_spd=6.0, wind_g_dir=90.0, wind_g_t0=10.0, wind_g_dur=4.0))
    at = [field.sample(t, (0, 0, -10.0), (0, 0, 0), 0.01) for t in (9.99, 10.0, 11.0, 12.0, 14.0, 14.01)]
    np.testing.assert_allclose([a[1] for a in at], [0.0, 0.0, -3.0, -6.0, 0.0, 0.0], atol=1e-12)  # from East
    assert all(abs(a[0]) < 1e-12 and a[2] == 0.0 for a in at)


# ---------------------------------------------------------------- parameters
@pytest.mark.parametrize(("field", "value"), [
    ("wind_spd", math.nan), ("wind_spd", -1.0), ("wind_spd", math.inf), ("wind_turb", -0.1), ("wind_turb", math.nan),
    ("wind_dir", 361.0), ("wind_dir", -1.0), ("wind_dir_z", 91.0), ("wind_t", 1.5), ("wind_t", 3),
    ("wind_g_dur", 0.0), ("wind_g_spd", -math.inf), ("wind_t_alt", math.nan), ("wind_spd", "5"), ("wind_turb", True),
])
def test_bad_parameters_are_refused_naming_the_parameter(field, value):
    with pytest.raises(ValueError, match=param_name(field)):
        WindParams(**{field: value})


def test_bad_seed_is_refused():
    with pytest.raises(ValueError, match="seed"):
        WindParams(seed=-1)


def test_wind_tunables_have_the_parameters_bounds():
    """Every wind parameter is a tunable of group "wind" with the same bounds and default; nothing else is."""
    tunables = {t.name: t for t in TUNABLES if t.group == "wind"}
    assert set(tunables) == {param_name(f) for f in BOUNDS}
    defaults = WindParams()
    for f, (lo, hi, integer) in BOUNDS.items():
        t = tunables[param_name(f)]
        assert (t.field, t.lo, t.hi, t.is_int) == (f, lo, hi, integer)
        assert t.default == getattr(defaults, f)
        WindParams(**{f: t.check(lo)})
        WindParams(**{f: t.check(hi)})


# ---------------------------------------------------------------- the wind in the kernels
def _reference_models():
    """The six cases recorded in wind0_reference.npy (before the wind slots existed)."""
    out = []
    for name in ("rtb_quadrotor", "paper_l1"):
        v = load_vehicle(name)
        v = dataclasses.replace(v, drag=dataclasses.replace(v.drag, linear_n_s_per_m=(0.3, 0.4, 0.5),
                                                             angular_n_m_s_per_rad=(0.01, 0.02, 0.03)))
        out += [build_model("simple", v), build_model("full", v),
                build_model("full", v, ModelOptions(hub_velocity="body"))]
    return out


def test_zero_wind_is_bit_identical_to_still_air():
    """300 RK4 steps of both models (Model 1 with K1..K6 non-zero, Model 2 both hub velocities, two frames),
    states and derivatives every 20 steps, equal bit for bit to those the code gave before the wind existed."""
    ref = np.load(REFERENCE)
    x0 = np.array([1.0, -2.0, -5.0, 0.1, -0.05, 0.3, 2.0, -1.0, 0.5, 0.2, -0.1, 0.05])
    for model, expected in zip(_reference_models(), ref, strict=True):
        assert np.array_equal(model.plant[W], np.zeros(3)) and model.plant[kernels.BODY_DRAG] == 0.0
        model.plant[W] = 0.0  # as a clock writes calm air
        w = model.hover_speeds() * np.array([1.01, 0.99, 1.02, 0.98])
        x, rows = x0.copy(), []
        for i in range(301):
            if i % 20 == 0:
                rows.append(np.concatenate([x, model.derivative(x, w)]))
            x = model.step(x, w, 1e-3)
        assert np.array_equal(np.array(rows), expected), model.name


def _hover_in_wind(model, wind):
    model.plant[W] = wind
    return model.derivative(hover_state((0, 0, -10)), model.hover_speeds())


@pytest.mark.parametrize("hub_velocity", ["toolbox", "body"])
def test_model2_hover_in_steady_wind_gives_the_flapping_force(rtb_vehicle, hub_velocity):
    """Level, at rest, air moving North at 5 m/s: every hub sees -5 m/s. Closed form from the flapping equations:
    mu = 5/(w_h r), j = atan2(0, -5) = pi, beta = (8/3 th0 + 2 th1) mu / (1 - mu^2/2), a1s = -beta,
    b1s = -sin(pi) beta; a = g (cos b1s sin beta, sin b1s, 1 - cos beta cos b1s); pitch moment 4 h T_x."""
    model = build_model("full", rtb_vehicle, ModelOptions(hub_velocity=hub_velocity))
    d = _hover_in_wind(model, (5.0, 0.0, 0.0))
    r = rtb_vehicle.rotor
    w_h, g, m = rtb_vehicle.hover_rotor_speed_rad_s(), rtb_vehicle.gravity_m_s2, rtb_vehicle.mass_kg
    mu = 5.0 / (w_h * r.radius_m)
    beta = (8 / 3 * r.theta0_rad + 2 * r.theta1_rad) * mu / (1 - mu**2 / 2)
    a1s, b1s = math.cos(math.pi) * beta, -math.sin(math.pi) * beta
    t = r.thrust_factor * w_h**2
    fx, fy, fz = 4 * t * -math.cos(b1s) * math.sin(a1s), 4 * t * math.sin(b1s), 4 * t * -math.cos(a1s) * math.cos(b1s)
    h = rtb_vehicle.frame.rotor_height_m
    np.testing.assert_allclose(d[:6], 0.0, atol=1e-15)
    np.testing.assert_allclose(d[6:9], (fx / m, fy / m, g + fz / m), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(d[9:], (-h * fy / rtb_vehicle.inertia_kg_m2[0], h * fx / rtb_vehicle.inertia_kg_m2[1],
                                       0.0), rtol=1e-9, atol=1e-12)
    assert d[6] == pytest.approx(g * math.sin(beta), rel=1e-12) and d[6] > 0.1  # pushed downwind, 0.14 m/s^2
    assert d[6] == pytest.approx(rotor_drag_n_s_per_m(rtb_vehicle) * 5.0 / m, rel=0.01)  # the linearised drag


def test_model2_body_drag_acts_on_the_air_velocity(rtb_vehicle):
    """Frame drag only (no flapping): a = -0.5 rho Cd A |v_air| v_air / m, along the air-relative velocity."""
    v = dataclasses.replace(rtb_vehicle, drag=dataclasses.replace(rtb_vehicle.drag, body_cd_area_m2=0.1))
    model = build_model("full", v, ModelOptions(flapping=False))
    d = _hover_in_wind(model, (3.0, -4.0, 0.0))
    c = 0.5 * v.rotor.air_density_kg_m3 * 0.1 / v.mass_kg
    np.testing.assert_allclose(d[6:9], (c * 5.0 * 3.0, c * 5.0 * -4.0, 0.0), rtol=1e-12, atol=1e-12)
    with pytest.raises(ParamsError, match="body_cd_area_m2"):
        validate_vehicle(dataclasses.replace(v, drag=dataclasses.replace(v.drag, body_cd_area_m2=-0.1)))


def _drag_vehicle(base):
    return dataclasses.replace(base, drag=dataclasses.replace(base.drag, linear_n_s_per_m=(0.3, 0.4, 0.5),
                                                              angular_n_m_s_per_rad=(0.01, 0.02, 0.03),
                                                              body_cd_area_m2=0.05))


@pytest.mark.parametrize(("name", "options"), [
    ("simple", ModelOptions()), ("full", ModelOptions()), ("full", ModelOptions(hub_velocity="body")),
])
def test_galilean_invariance(rtb_vehicle, name, options):
    """Flying with the air (v = wind) is still air at rest: every derivative but dpos/dt equal, bit for bit;
    and in general the dynamics depend on v - wind only."""
    model = build_model(name, _drag_vehicle(rtb_vehicle), options)
    rng = np.random.default_rng(11)
    for _ in range(50):
        x = np.concatenate([rng.uniform(-5, 5, 3), rng.uniform(-0.5, 0.5, 3), np.zeros(3), rng.uniform(-1, 1, 3)])
        w = model.hover_speeds() * rng.uniform(0.8, 1.2, 4)
        wind, v = rng.uniform(-8, 8, 3), rng.uniform(-8, 8, 3)
        model.plant[W] = 0.0
        still = model.derivative(x, w)
        moving = x.copy()
        moving[6:9] = wind
        model.plant[W] = wind
        assert np.array_equal(model.derivative(moving, w)[3:], still[3:])
        moving[6:9] = v  # v in wind w == v - w in still air, up to the rounding of v - w
        with_wind = model.derivative(moving, w)
        moving[6:9] = v - wind
        model.plant[W] = 0.0
        np.testing.assert_allclose(with_wind[3:], model.derivative(moving, w)[3:], rtol=1e-12, atol=1e-12)


def test_model1_drag_acts_on_the_air_velocity(rtb_vehicle):
    """Model 1: a(v, wind) == a(v - wind, 0) exactly, and at hover a_x = K1 wind_x / m."""
    model = build_model("simple", _drag_vehicle(rtb_vehicle))
    x = hover_state((0, 0, -10))
    x[6:9] = (1.0, -2.0, 0.5)
    wind = np.array([4.0, 1.0, -0.5])
    model.plant[W] = wind
    a = model.derivative(x, model.hover_speeds())
    x[6:9] -= wind
    model.plant[W] = 0.0
    assert np.array_equal(model.derivative(x, model.hover_speeds())[3:], a[3:])
    d = _hover_in_wind(model, (5.0, 0.0, 0.0))
    assert d[6] == pytest.approx(0.3 * 5.0 / rtb_vehicle.mass_kg, rel=1e-12)
    assert build_model("simple", rtb_vehicle).plant[kernels.KLIN] == 0.0  # the paper's K1..K6 = 0: no wind force


def test_model1_rotor_drag_option_matches_model2_in_steady_wind(rtb_vehicle):
    """ModelOptions(model1_rotor_drag=True) gives Model 1 Model 2's hover rotor drag: the same push in 5 m/s wind."""
    m1 = build_model("simple", rtb_vehicle, ModelOptions(model1_rotor_drag=True))
    np.testing.assert_allclose(m1.plant[kernels.KLIN:kernels.KLIN + 3], (0.1125, 0.1125, 0.0), atol=1e-4)
    m2 = build_model("full", rtb_vehicle)
    for wind in ((5.0, 0.0, 0.0), (0.0, -3.0, 0.0)):
        np.testing.assert_allclose(_hover_in_wind(m1, wind)[6:8], _hover_in_wind(m2, wind)[6:8], rtol=0.01, atol=1e-6)
