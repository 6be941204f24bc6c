"""Geodesy: the vehicle's lat/lon agree with an independent exact WGS-84 ENU conversion (pymap3d)."""

from __future__ import annotations

import math

import pymap3d
import pytest

from mavquad.geo import GeoOrigin

HOMES = [GeoOrigin(47.397742, 8.545594, 488.0), GeoOrigin(-33.9, 151.2, 20.0), GeoOrigin(0.0, 179.9995, 0.0)]


@pytest.mark.parametrize("home", HOMES, ids=str)
@pytest.mark.parametrize("north,east", [(5.0, -3.0), (100.0, 100.0), (-700.0, 700.0)])
def test_agrees_with_pymap3d_to_a_millimetre(home, north, east):
    lat, lon = home.to_global(north, east)
    ref_lat, ref_lon, _ = pymap3d.enu2geodetic(east, north, 0.0, home.lat_deg, home.lon_deg, home.alt_m)
    assert lat == pytest.approx(float(ref_lat), abs=1e-10)  # 1e-10 deg: 0.01 mm
    assert lon == pytest.approx(float(ref_lon), abs=1e-10)
    n2, e2 = home.to_local(float(ref_lat), float(ref_lon))
    assert math.hypot(n2 - north, e2 - east) < 1e-3


@pytest.mark.parametrize("home", HOMES, ids=str)
def test_round_trip(home):
    """Exact near home; 3 km out the plane is 0.7 m above the ellipsoid and the round trip moves 0.3 mm."""
    for north, east, tol in [(0.0, 0.0, 1e-9), (1.5, 1.5, 1e-6), (-250.0, 3000.0, 1e-3)]:
        n, e = home.to_local(*home.to_global(north, east))
        assert math.hypot(n - north, e - east) < tol
