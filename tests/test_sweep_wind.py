"""A steady wind as sweep keys (``wind.*``): it reaches the compiled flights through the plant vector.

Calm air is the sweep without the keys, bit for bit; a wind from the west pushes the vehicle east
while it tracks the mission; a bad direction is refused with its parameter named.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavquad.closed_loop import fly
from mavquad.models import kernels as mk
from mavquad.params import ParamsError
from mavquad.sweep.keys import KEYS, apply, base_setup, flight_config


def _fly(values: dict[str, float]):
    setup = apply(base_setup("full", "rtb_quadrotor"), values)
    cfg = flight_config(setup)
    summary = fly(cfg.model, cfg.controller, cfg.reference, cfg.x0, cfg.duration_s, dt_s=cfg.dt_s,
                  controller_rate_hz=cfg.controller_rate_hz, limits=cfg.limits, log_rate_hz=50.0)
    assert summary.trajectory is not None
    return cfg, summary.trajectory


def test_wind_keys_exist_with_units():
    names = KEYS
    assert {"wind.speed_m_s", "wind.from_deg", "wind.elevation_deg"} <= set(names)
    assert names["wind.speed_m_s"].unit == "m/s" and names["wind.from_deg"].unit == "deg"


def test_calm_is_the_sweep_without_wind_bit_for_bit_and_a_west_wind_blows_east():
    base_cfg, base = _fly({})
    calm_cfg, calm = _fly({"wind.speed_m_s": 0.0, "wind.from_deg": 90.0})
    assert np.array_equal(calm_cfg.model.plant, base_cfg.model.plant)
    assert np.array_equal(calm.x, base.x)
    windy_cfg, windy = _fly({"wind.speed_m_s": 6.0, "wind.from_deg": 270.0})
    air = windy_cfg.model.plant[mk.WIND:mk.WIND + 3]
    assert air == pytest.approx((0.0, 6.0, 0.0), abs=1e-9)  # from the west: the air moves east
    # the flapping drag pushes the vehicle downwind (east) against the position loop: the mean east error grows
    east_error = float(np.mean(windy.x[:, 1] - base.x[:, 1]))
    assert east_error > 0.01
    assert math.isfinite(float(windy.x[-1, 0]))


def test_a_bad_wind_is_refused_naming_the_parameter():
    with pytest.raises(ParamsError, match="SIM_WIND_DIR"):
        _fly({"wind.speed_m_s": 3.0, "wind.from_deg": 400.0})
