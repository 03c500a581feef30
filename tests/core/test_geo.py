"""The hot paths' flat-earth conversion (FlatEarth) gives the reference functions' floats, bit for bit."""

from __future__ import annotations

import struct

from hypothesis import given, settings
from hypothesis import strategies as st

from quadcosim.core.geo import DEFAULT_HOME, FlatEarth, Home, geodetic_to_ned, ned_to_geodetic

_homes = st.sampled_from([DEFAULT_HOME, Home(47.0, 179.9999, 400.0), Home(-89.0, -180.0, 0.0), Home(0.0, 180.0, -10.0)]) | st.builds(
    Home, st.floats(-89.0, 89.0), st.floats(-180.0, 180.0), st.floats(-500.0, 9000.0)
)
_any = st.floats(allow_nan=True, allow_infinity=True) | st.floats(-1e5, 1e5) | st.sampled_from([0.0, -0.0, 1e300])


def _bits(v: tuple[float, float, float]) -> bytes:
    return struct.pack("<3d", *v)  # NaN payloads and signed zeros compared too


@settings(max_examples=500, deadline=None)
@given(_homes, _any, _any, _any)
def test_to_geodetic_is_ned_to_geodetic_bit_for_bit(home, x, y, z):
    assert _bits(FlatEarth(home).to_geodetic(x, y, z)) == _bits(ned_to_geodetic(x, y, z, home))


@settings(max_examples=500, deadline=None)
@given(_homes, st.floats(-90.0, 90.0) | _any, st.floats(-180.0, 180.0) | _any, _any)
def test_to_ned_is_geodetic_to_ned_bit_for_bit(home, lat, lon, alt):
    assert _bits(FlatEarth(home).to_ned(lat, lon, alt)) == _bits(geodetic_to_ned(lat, lon, alt, home))


def test_flat_earth_keeps_its_home():
    geo = FlatEarth(Home(10.0, 20.0, 30.0))
    assert (geo.home, geo.lat, geo.lon, geo.alt, (geo.rn, geo.re)) == (Home(10.0, 20.0, 30.0), 10.0, 20.0, 30.0, geo.home.metres_per_rad)
    assert FlatEarth().home == DEFAULT_HOME
