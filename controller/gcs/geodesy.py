"""Flat-earth conversion between local NED [m] and WGS-84 latitude, longitude, altitude.

DESIGN.md fixes a flat-earth approximation about a geodetic origin (a scenario setting; by
default lat 47.397742°, lon 8.545594°, alt 488.0 m AMSL). Errors stay below a centimetre
within a few hundred metres of the origin, which is all a formation flight covers.
"""

from __future__ import annotations

import math

import numpy as np

#: Earth radius used by the flat-earth approximation (WGS-84 equatorial) [m].
EARTH_RADIUS = 6378137.0
DEFAULT_ORIGIN = (47.397742, 8.545594, 488.0)


def ned_to_geodetic(ned: np.ndarray, origin: tuple[float, float, float]) -> tuple[float, float, float]:
    """(lat [deg], lon [deg], alt AMSL [m]) of a local NED point [m] about ``origin``."""
    lat0, lon0, alt0 = origin
    north, east, down = (float(v) for v in ned)
    lat = lat0 + math.degrees(north / EARTH_RADIUS)
    lon = lon0 + math.degrees(east / (EARTH_RADIUS * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - down


def geodetic_to_ned(lat: float, lon: float, alt: float, origin: tuple[float, float, float]) -> np.ndarray:
    """Local NED [m] of (lat [deg], lon [deg], alt AMSL [m]) about ``origin``; inverse of :func:`ned_to_geodetic`."""
    lat0, lon0, alt0 = origin
    north = math.radians(lat - lat0) * EARTH_RADIUS
    east = math.radians(lon - lon0) * EARTH_RADIUS * math.cos(math.radians(lat0))
    return np.array([north, east, alt0 - alt])
