"""Geodetic conversions in the tuple form the ground-station link uses.

The project has one flat-earth model, :mod:`quadcosim.core.geo` (WGS-84 radii of curvature at
home, DESIGN.md's default home); this module only adapts it to ``(lat, lon, alt)`` origins
and NED arrays, so a ground station sees exactly the positions the HIL GPS reports.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from quadcosim.core.geo import DEFAULT_HOME, Home
from quadcosim.core.geo import geodetic_to_ned as _geodetic_to_ned
from quadcosim.core.geo import ned_to_geodetic as _ned_to_geodetic

DEFAULT_ORIGIN = (DEFAULT_HOME.lat, DEFAULT_HOME.lon, DEFAULT_HOME.alt)


def ned_to_geodetic(ned: Sequence[float] | np.ndarray, origin: tuple[float, float, float]) -> tuple[float, float, float]:
    """(lat [deg], lon [deg], alt AMSL [m]) of a local NED point [m] about ``origin`` (lat, lon, alt)."""
    north, east, down = (float(v) for v in ned)
    return _ned_to_geodetic(north, east, down, Home(*origin))


def geodetic_to_ned(lat: float, lon: float, alt: float, origin: tuple[float, float, float]) -> np.ndarray:
    """Local NED [m] of (lat [deg], lon [deg], alt AMSL [m]) about ``origin``; inverse of :func:`ned_to_geodetic`."""
    return np.array(_geodetic_to_ned(lat, lon, alt, Home(*origin)))
