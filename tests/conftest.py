"""Shared fixtures: vehicles and models built from the shipped params/."""

from __future__ import annotations

import dataclasses

import pytest

from mavquad.models import ModelOptions, build_model
from mavquad.params import VehicleParams, load_vehicle


def with_frame(v: VehicleParams, **changes: object) -> VehicleParams:
    """``v`` with its frame fields changed."""
    return dataclasses.replace(v, frame=dataclasses.replace(v.frame, **changes))


@pytest.fixture(scope="session")
def rtb_vehicle() -> VehicleParams:
    return load_vehicle("rtb_quadrotor")


@pytest.fixture(scope="session")
def paper_vehicle() -> VehicleParams:
    return load_vehicle("paper_l1")


@pytest.fixture(params=["simple", "full"])
def any_model(request: pytest.FixtureRequest, rtb_vehicle: VehicleParams):
    return build_model(request.param, rtb_vehicle, ModelOptions())
