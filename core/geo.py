"""Flat-earth NED ↔ geodetic conversion about a home point, and the ISA atmosphere.

Both sides of the HIL link use this module: the gateway turns the plant's NED position into
GPS-style latitude/longitude/altitude, the autopilot turns them back. The conversion is the
flat-earth (local tangent plane) approximation: north and east distances scale latitude and
longitude by the WGS-84 meridian and prime-vertical radii of curvature *at home*, and
altitude is ``home.alt - z``. It is exactly invertible (so a round trip returns the same
NED position to rounding) and accurate to better than 0.1 % of the distance within a few
kilometres of home, far more than a formation scenario covers.

Units: latitude and longitude in degrees, altitudes in metres above mean sea level, NED in
metres; pressure in pascal, temperature in kelvin (converters to hPa and °C are given,
because MAVLink carries those).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

#: WGS-84 semi-major axis [m] and first eccentricity squared.
WGS84_A = 6378137.0
WGS84_E2 = 6.69437999014e-3

#: ISA sea-level pressure [Pa], temperature [K], troposphere lapse rate [K/m].
ISA_P0 = 101325.0
ISA_T0 = 288.15
ISA_LAPSE = 0.0065
#: g0·M / (R·L) for the ISA troposphere (dimensionless): p = p0·(T/T0)^ISA_EXPONENT.
ISA_EXPONENT = 9.80665 * 0.0289644 / (8.3144598 * ISA_LAPSE)
#: Air density at ISA sea level [kg/m³].
ISA_RHO0 = 1.225


#: Where a home may be, [deg] and [m] AMSL: the flat-earth conversion is singular at the poles,
#: and the ISA troposphere model ends at 11 km. The scenario schema's ``[home]`` table uses these.
LAT_RANGE = (-89.0, 89.0)
LON_RANGE = (-180.0, 180.0)
ALT_RANGE = (-500.0, 9000.0)
#: The default home (DESIGN.md): lat [deg], lon [deg], alt [m] AMSL.
DEFAULT_LAT, DEFAULT_LON, DEFAULT_ALT = 47.397742, 8.545594, 488.0


@dataclass(frozen=True, slots=True)
class Home:
    """The geodetic origin of the NED frame.

    Attributes
    ----------
    lat, lon : float
        Latitude and longitude [deg], WGS-84.
    alt : float
        Altitude above mean sea level [m].
    """

    lat: float = DEFAULT_LAT
    lon: float = DEFAULT_LON
    alt: float = DEFAULT_ALT

    def __post_init__(self) -> None:
        for name, (lo, hi) in (("lat", LAT_RANGE), ("lon", LON_RANGE), ("alt", ALT_RANGE)):
            value = getattr(self, name)
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ValueError(f"home.{name} = {value!r} is outside [{lo:g}, {hi:g}]")

    @property
    def metres_per_rad(self) -> tuple[float, float]:
        """(north, east) metres per radian of latitude / longitude at home."""
        return _metres_per_rad(self.lat)


@functools.lru_cache(maxsize=64)
def _metres_per_rad(lat: float) -> tuple[float, float]:
    # WGS-84 meridian and prime-vertical radii of curvature at latitude ``lat`` [deg]
    phi = math.radians(lat)
    w = math.sqrt(1.0 - WGS84_E2 * math.sin(phi) ** 2)
    return WGS84_A * (1.0 - WGS84_E2) / (w * w * w), WGS84_A / w * math.cos(phi)


DEFAULT_HOME = Home()

#: Geomagnetic field near the default home (47.4° N, 8.5° E), NED [T]: total ≈ 48 µT,
#: inclination ≈ 63.5°, declination ≈ 2.5° (WMM, rounded). The simulator's magnetometer reads
#: it; an autopilot's estimator expects it.
MAG_FIELD_NED: tuple[float, float, float] = (2.14e-5, 0.09e-5, 4.30e-5)


def ned_to_geodetic(x: float, y: float, z: float, home: Home = DEFAULT_HOME) -> tuple[float, float, float]:
    """NED position [m] about ``home`` → (lat [deg], lon [deg], alt [m AMSL]).

    Examples
    --------
    >>> lat, lon, alt = ned_to_geodetic(0.0, 0.0, -10.0)
    >>> (lat, lon, alt) == (DEFAULT_HOME.lat, DEFAULT_HOME.lon, 498.0)
    True
    """
    rn, re = home.metres_per_rad
    lon = home.lon + math.degrees(y / re)
    if not -180.0 <= lon < 180.0:
        lon = (lon + 180.0) % 360.0 - 180.0
    return home.lat + math.degrees(x / rn), lon, home.alt - z


def geodetic_to_ned(lat: float, lon: float, alt: float, home: Home = DEFAULT_HOME) -> tuple[float, float, float]:
    """(lat [deg], lon [deg], alt [m AMSL]) → NED position [m] about ``home``; inverse of :func:`ned_to_geodetic`."""
    rn, re = home.metres_per_rad
    dlon = (lon - home.lon + 180.0) % 360.0 - 180.0
    return math.radians(lat - home.lat) * rn, math.radians(dlon) * re, home.alt - alt


class FlatEarth:
    """The flat-earth conversion about one home with its constants looked up once: the form
    both ends of the HIL link use on their hot paths (the gateway every step, from the plant's
    NED position to the lat/lon/alt of ``HIL_STATE_QUATERNION``; the autopilot every step, back).

    :meth:`to_geodetic` and :meth:`to_ned` are :func:`ned_to_geodetic` and
    :func:`geodetic_to_ned` expression for expression, so they give the same floats to the
    last bit (the tests check it); they only skip the per-call look-ups of ``home``.

    Parameters
    ----------
    home : Home
        The geodetic origin of NED.

    Examples
    --------
    >>> FlatEarth(DEFAULT_HOME).to_geodetic(3.0, -4.0, -10.0) == ned_to_geodetic(3.0, -4.0, -10.0)
    True
    """

    __slots__ = ("home", "lat", "lon", "alt", "rn", "re")

    def __init__(self, home: Home = DEFAULT_HOME) -> None:
        self.home = home
        self.lat, self.lon, self.alt = home.lat, home.lon, home.alt
        self.rn, self.re = home.metres_per_rad

    def to_geodetic(self, x: float, y: float, z: float, _degrees=math.degrees) -> tuple[float, float, float]:
        """NED position [m] → (lat [deg], lon [deg], alt [m AMSL]); :func:`ned_to_geodetic`."""
        lon = self.lon + _degrees(y / self.re)
        if not -180.0 <= lon < 180.0:
            lon = (lon + 180.0) % 360.0 - 180.0
        return self.lat + _degrees(x / self.rn), lon, self.alt - z

    def to_ned(self, lat: float, lon: float, alt: float, _radians=math.radians) -> tuple[float, float, float]:
        """(lat [deg], lon [deg], alt [m AMSL]) → NED position [m]; :func:`geodetic_to_ned`."""
        dlon = (lon - self.lon + 180.0) % 360.0 - 180.0
        return _radians(lat - self.lat) * self.rn, _radians(dlon) * self.re, self.alt - alt


_LAST_FLAT_EARTH = [FlatEarth(DEFAULT_HOME)]


def flat_earth(home: Home) -> FlatEarth:
    """The :class:`FlatEarth` of ``home``, reused while the same ``home`` object is asked for
    (the last one is kept), for callers that are handed a :class:`Home` every time."""
    geo = _LAST_FLAT_EARTH[0]
    if geo.home is not home:
        geo = _LAST_FLAT_EARTH[0] = FlatEarth(home)
    return geo


def isa_temperature(alt: float) -> float:
    """ISA temperature [K] at geometric altitude ``alt`` [m AMSL] (troposphere, below 11 km)."""
    return ISA_T0 - ISA_LAPSE * alt


def isa_pressure(alt: float) -> float:
    """ISA static pressure [Pa] at altitude ``alt`` [m AMSL] (troposphere, below 11 km).

    Examples
    --------
    >>> round(isa_pressure(0.0), 3), round(isa_pressure(1000.0))
    (101325.0, 89875)
    """
    return ISA_P0 * (isa_temperature(alt) / ISA_T0) ** ISA_EXPONENT


def isa_density(alt: float) -> float:
    """ISA air density [kg/m³] at altitude ``alt`` [m AMSL]."""
    return ISA_RHO0 * (isa_temperature(alt) / ISA_T0) ** (ISA_EXPONENT - 1.0)


def pressure_altitude(pressure: float) -> float:
    """Altitude [m AMSL] at which the ISA pressure is ``pressure`` [Pa]; inverse of :func:`isa_pressure`."""
    if not pressure > 0.0:
        raise ValueError(f"pressure must be positive, got {pressure!r} Pa")
    return (ISA_T0 / ISA_LAPSE) * (1.0 - (pressure / ISA_P0) ** (1.0 / ISA_EXPONENT))


def pa_to_hpa(pressure: float) -> float:
    """Pascal → hectopascal (the unit of HIL_SENSOR pressures)."""
    return pressure * 0.01


def kelvin_to_celsius(temperature: float) -> float:
    """Kelvin → degrees Celsius (the unit of HIL_SENSOR temperature)."""
    return temperature - 273.15
