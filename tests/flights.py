"""Flights for the compiled-loop and batch tests: random configurations and trajectory comparison."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from mavquad.batch import FlightConfig
from mavquad.closed_loop import SUMMARY_FIELDS, FlightSummary, fly
from mavquad.control.controllers import build_controller
from mavquad.control.reference import WaypointReference
from mavquad.models import ModelOptions, build_model
from mavquad.params import load_controller, load_vehicle
from mavquad.simulate import SimResult, simulate

from .conftest import with_frame

TOL = 1e-12  # what "the same numbers" means in these tests (they are in fact bit-identical)
CONTROLLERS = ("paper_pd", "rvc3_cascade", "sl_quadrotor_cascade")
MIXERS = ("exact", "paper_eq3", "matlab_cm4")


def random_config(rng: np.random.Generator, model: str, controller: str, mixer: str,
                  duration_s: float = 3.0) -> FlightConfig:
    """A flight with random vehicle, gains, rates, step, reference and initial error (some of them crash)."""
    v = load_vehicle("paper_l1")
    v = dataclasses.replace(with_frame(v, layout=str(rng.choice(["x", "plus"])), arm_length_m=rng.uniform(0.2, 1.2)),
                            mass_kg=v.mass_kg * rng.uniform(0.8, 1.2))
    c = load_controller(controller)
    if c.paper_pd is not None:
        pd = dataclasses.replace(c.paper_pd, kp_att=c.paper_pd.kp_att * rng.uniform(0.5, 2),
                                 tilt_compensation=bool(rng.integers(2)))
        c = dataclasses.replace(c, paper_pd=pd)
    else:
        assert c.cascade is not None
        c = dataclasses.replace(c, cascade=dataclasses.replace(c.cascade, p_att=c.cascade.p_att * rng.uniform(0.5, 2)))
    c = dataclasses.replace(c, mixer=mixer)
    t, knots = 0.0, []
    for _ in range(int(rng.integers(1, 5))):
        pos = tuple(float(p) for p in rng.uniform(-3, 3, 3) - (0, 0, 3))
        knots.append((t, pos, float(rng.uniform(-math.pi, math.pi))))
        t += float(rng.uniform(0.3, 1.5))
    x0 = np.zeros(12)
    x0[:3] = np.array(knots[0][1]) + rng.normal(0, 0.3, 3)
    x0[3:6] = rng.normal(0, 0.1, 3)
    x0[6:9] = rng.normal(0, 0.5, 3)
    options = ModelOptions(flapping=bool(rng.integers(2)), hub_velocity=str(rng.choice(["toolbox", "body"])))
    return FlightConfig(model=build_model(model, v, options), controller=build_controller(c, v),
                        reference=WaypointReference(tuple(knots), str(rng.choice(["minjerk", "step"]))), x0=x0,
                        duration_s=duration_s, dt_s=float(rng.choice([5e-4, 1e-3, 2e-3])),
                        controller_rate_hz=float(rng.choice([0.0, 100.0, 250.0, 400.0])))


def fly_config(c: FlightConfig, **changes: object) -> FlightSummary:
    """``closed_loop.fly`` on a config."""
    c = dataclasses.replace(c, **changes)  # type: ignore[arg-type]
    return fly(c.model, c.controller, c.reference, c.x0, c.duration_s, dt_s=c.dt_s,
               controller_rate_hz=c.controller_rate_hz, limits=c.limits, log_rate_hz=c.log_rate_hz)


def simulate_config(c: FlightConfig, log_rate_hz: float) -> SimResult:
    """``simulate`` on a config."""
    return simulate(c.model, c.controller, c.reference, c.x0, c.duration_s, dt_s=c.dt_s,
                    controller_rate_hz=c.controller_rate_hz, limits=c.limits, log_rate_hz=log_rate_hz)


def assert_same_trajectory(a: SimResult, b: SimResult) -> None:
    """Same end, end time and every logged array, to TOL."""
    assert a.end is b.end and a.end_time_s == b.end_time_s
    for name in ("t", "x", "w", "ref_pos_ned", "ref_yaw"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.shape == y.shape, name
        np.testing.assert_allclose(x, y, rtol=TOL, atol=TOL, err_msg=name)


def assert_same_summary(a: FlightSummary, b: FlightSummary) -> None:
    """Same outcome and every figure of merit, to TOL (NaN equals NaN)."""
    assert a.outcome is b.outcome
    for name in SUMMARY_FIELDS[1:]:
        np.testing.assert_allclose(getattr(a, name), getattr(b, name), rtol=TOL, atol=TOL, err_msg=name)
