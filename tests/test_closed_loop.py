"""The compiled closed loop (``mavquad.closed_loop.fly``) gives ``simulate``'s numbers, and its figures of merit."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from mavquad.batch import config_from_run
from mavquad.closed_loop import _contact_vector, fly
from mavquad.control.reference import Setpoint, WaypointReference, wrap_pi
from mavquad.experiment import paper_runs, run, study_runs
from mavquad.simulate import ContactLimits, EndReason, Flight

from .flights import (
    CONTROLLERS,
    MIXERS,
    TOL,
    assert_same_trajectory,
    fly_config,
    random_config,
    simulate_config,
)

RUNS = {s.name: s for s in paper_runs() + study_runs()}


@pytest.mark.parametrize("name", sorted(RUNS))
def test_paper_and_study_runs_fly_exactly_as_simulate(name):
    """Both models, both arms, the paper's controller set-ups (and the study's): the logged trajectory of
    ``fly`` is ``experiment.run``'s (``simulate``), end reason and end time included."""
    spec = RUNS[name]
    flown = fly_config(config_from_run(spec), log_rate_hz=100.0)
    assert flown.trajectory is not None
    assert_same_trajectory(flown.trajectory, run(spec))
    assert flown.outcome is flown.trajectory.end and flown.end_time_s == flown.trajectory.end_time_s


@pytest.mark.parametrize("model", ["simple", "full"])
@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("mixer", MIXERS)
def test_random_configurations_fly_exactly_as_simulate(model, controller, mixer):
    """Random vehicle, gains, step, controller rate, reference (profile, knots) and initial error, for every
    mixer and law on both models: the same trajectory, end and end time (several of them crash)."""
    rng = np.random.default_rng([model == "full", CONTROLLERS.index(controller), MIXERS.index(mixer)])
    for _ in range(3):
        c = random_config(rng, model, controller, mixer)
        log_hz = float(rng.choice([20.0, 100.0, 1000.0]))
        assert_same_trajectory(fly_config(c, log_rate_hz=log_hz).trajectory, simulate_config(c, log_hz))


def _impact(c):
    """Descending at 8 m/s 0.5 m above the ground: no controller stops that."""
    x0 = c.x0.copy()
    x0[2], x0[8] = -0.5, 8.0
    return dataclasses.replace(c, x0=x0)


def _attitude(c):
    """The toolbox cascade with Control Mixer 4 on the 1 m arm, sampled at 250 Hz: it tumbles."""
    return config_from_run(RUNS["model2_l2"], controller_rate_hz=250.0)


def _diverged(c):
    """Absurd body rates: the first step overflows."""
    x0 = c.x0.copy()
    x0[9:12] = 1e160
    return dataclasses.replace(c, x0=x0)


@pytest.mark.parametrize("make,reason", [(_impact, EndReason.CRASH_IMPACT), (_attitude, EndReason.CRASH_ATTITUDE),
                                         (_diverged, EndReason.DIVERGED)])
def test_a_crash_is_reported_with_simulates_type_and_time(make, reason):
    c = make(config_from_run(RUNS["model1_l1"]))
    reference = simulate_config(c, 1000.0)
    flown = fly_config(c, log_rate_hz=1000.0)
    assert reference.end is reason and flown.outcome is reason
    assert flown.end_time_s == reference.end_time_s < c.duration_s
    assert_same_trajectory(flown.trajectory, reference)
    if reason is EndReason.DIVERGED:
        assert all(math.isnan(getattr(flown, f)) for f in ("rms_error_m", "max_error_m", "final_error_m",
                                                          "final_heading_error_deg", "max_tilt_deg"))


def _numpy_summary(c, r):
    """The figures of merit from a ``simulate`` run logged once per controller sample, in numpy."""
    refs = [c.reference(t) for t in r.t]
    err = np.linalg.norm(r.x[:, :3] - np.array([s.pos_ned for s in refs]), axis=1)
    at = c.controller.mixer
    speed = np.abs(r.w[1:])
    saturated = np.any((speed <= math.sqrt(at.w2_min)) | (speed >= math.sqrt(at.w2_max)), axis=1)
    return {"end_time_s": r.end_time_s, "rms_error_m": np.sqrt(np.mean(err**2)), "max_error_m": err.max(),
            "final_error_m": err[-1],
            "final_heading_error_deg": math.degrees(abs(wrap_pi(r.x[-1, 5] - refs[-1].yaw_rad))),
            "max_tilt_deg": np.degrees(np.arccos(np.min(np.cos(r.x[:, 3]) * np.cos(r.x[:, 4])))),
            "saturated_s": float(np.sum(np.diff(r.t) * saturated))}


@pytest.mark.parametrize("name,rate_hz,changes", [
    ("model1_l1", None, {}),
    ("model2_l2", None, {}),  # the lost mission: rotors at their limits most of the flight
    ("m2_rvc3_l1", 250.0, {}),  # controller every 4 steps: the grid is the controller's
    ("model2_l2", 250.0, {}),  # crashes between two samples
    ("model1_l1", 100.0, {"profile": "step"}),
])
def test_summary_equals_numpy_metrics_of_a_logged_simulate_run(name, rate_hz, changes):
    spec = dataclasses.replace(RUNS[name], **changes)
    c = config_from_run(spec) if rate_hz is None else config_from_run(spec, controller_rate_hz=rate_hz)
    tick_hz = c.controller_rate_hz or 1.0 / c.dt_s
    r = simulate_config(c, tick_hz)  # one row per controller sample
    expected = _numpy_summary(c, r)
    flown = fly_config(c)
    assert flown.outcome is r.end and flown.trajectory is None
    for key, value in expected.items():
        assert getattr(flown, key) == pytest.approx(value, rel=TOL, abs=TOL), key
    if name == "model2_l2" and rate_hz is None:
        assert flown.saturated_s > 15.0 and flown.final_error_m > 3.0


def test_constant_reference_and_step_profile_are_the_python_references():
    """A one-knot reference holds; the step profile jumps at the knots (both equal ``simulate``'s runs)."""
    c = config_from_run(RUNS["model1_l1"], duration_s=3.0)
    for ref in (WaypointReference(((0.0, (1.5, 1.5, -1.5), 0.3),)),
                WaypointReference(((0.0, (1.5, 1.5, -1.5), 0.0), (0.5, (2.0, 1.0, -2.0), 1.0),
                                   (1.5, (2.0, 1.0, -2.0), 1.0)), "step")):
        cfg = dataclasses.replace(c, reference=ref)
        assert_same_trajectory(fly_config(cfg, log_rate_hz=1000.0).trajectory, simulate_config(cfg, 1000.0))


def test_contact_vector_is_the_one_flight_builds():
    x0 = np.zeros(12)
    for limits in (ContactLimits(), ContactLimits(ground=False, max_impact_speed_m_s=1.0, max_touchdown_tilt_deg=10.0,
                                                  max_tilt_deg=60.0)):
        flight = Flight(None, None, x0, limits=limits)  # type: ignore[arg-type]
        np.testing.assert_array_equal(_contact_vector(limits), flight._contact)


def test_fly_refuses_what_it_cannot_compile():
    c = config_from_run(RUNS["model1_l1"])
    args = (c.model, c.controller, c.reference, c.x0, 1.0)
    with pytest.raises(TypeError, match="PaperPD or Cascade"):
        fly(c.model, lambda x, sp: np.zeros(4), c.reference, c.x0, 1.0)
    with pytest.raises(TypeError, match="WaypointReference"):
        fly(c.model, c.controller, lambda t: Setpoint((0.0, 0.0, 0.0)), c.x0, 1.0)
    with pytest.raises(ValueError, match="x0"):
        fly(*args[:3], np.full(12, np.nan), 1.0)
    with pytest.raises(ValueError, match="x0"):
        fly(*args[:3], np.zeros(11), 1.0)
    for bad in ({"dt_s": 0.0}, {"dt_s": math.inf}, {"controller_rate_hz": -1.0}, {"log_rate_hz": 0.0},
                {"log_rate_hz": math.nan}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            fly(*args, **bad)
    with pytest.raises(ValueError, match="duration_s"):
        fly(*args[:4], -1.0)
    assert fly(*args[:4], 0.0).end_time_s == 0.0  # nothing to fly: the initial state is the summary


def test_simulate_and_fly_agree_on_a_flight_from_the_ground():
    """Take-off from rest on the ground, hover, land: contact handling is ``advance``'s in both."""
    c = config_from_run(RUNS["m2_paper_pd_l1"], duration_s=12.0, x0=np.zeros(12),
                        reference=WaypointReference(((0.0, (0.0, 0.0, 0.0), 0.0), (4.0, (0.0, 0.0, -2.0), 0.0),
                                                     (6.0, (0.0, 0.0, -2.0), 0.0), (10.0, (0.0, 0.0, 0.0), 0.0))))
    r = simulate_config(c, 100.0)
    flown = fly_config(c, log_rate_hz=100.0)
    assert r.completed and r.x[:, 2].max() <= 0.0 and r.x[:, 2].min() < -1.9
    assert_same_trajectory(flown.trajectory, r)
