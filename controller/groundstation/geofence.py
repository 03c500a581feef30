"""Geofence geometry and its breach check, as PX4's navigator: polygons, circles and distance limits.

A fence (``MAV_MISSION_TYPE_FENCE``, stored by :mod:`.mission`) is a list of inclusion and
exclusion areas: polygons (``MAV_CMD_NAV_FENCE_POLYGON_VERTEX_*``, param1 = the polygon's vertex
count, its vertices consecutive items) and circles (``MAV_CMD_NAV_FENCE_CIRCLE_*``, param1 = the
radius [m]). Areas have no altitude limits (PX4 ignores the items' altitudes); the return point
is not used. PX4's rule (``Geofence::isInsidePolygonOrCircle``): a position is allowed when it is
inside at least one inclusion area (or there is none) and outside every exclusion area. On top
of the fence, ``GF_MAX_HOR_DIST`` and ``GF_MAX_VER_DIST`` bound the horizontal distance from home
and the height above home (0: no bound).

Coordinates are local north/east [m] about the NED origin (:mod:`.geodesy`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation.geodesy import geodetic_to_ned

POLYGON_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLYGON_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRCLE_INCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRCLE_EXCLUSION = mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RETURN_POINT = mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT
GLOBAL_FRAMES = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)

#: What was breached, with PX4's STATUSTEXT for it (HealthAndArmingChecks/geofenceCheck.cpp).
MESSAGES = {
    "distance": "Geofence violation: exceeding maximum distance to Home",
    "altitude": "Geofence violation: exceeding maximum altitude above Home",
    "fence": "Geofence violation: approaching or outside geofence",
}


@dataclass(frozen=True)
class Polygon:
    """A polygon's vertices, north/east [m], in order (either sense); ``inclusion`` or exclusion."""

    vertices: np.ndarray
    inclusion: bool

    def contains(self, north: float, east: float) -> bool:
        """Whether the point is inside (even-odd rule; a point on an edge may go either way)."""
        v = self.vertices
        inside = False
        n = len(v)
        for k in range(n):
            (x1, y1), (x2, y2) = v[k], v[(k + 1) % n]
            if (y1 > east) != (y2 > east):
                x_cross = x1 + (east - y1) * (x2 - x1) / (y2 - y1)
                if north < x_cross:
                    inside = not inside
        return inside


@dataclass(frozen=True)
class Circle:
    """A circle: centre north/east [m], radius [m]; ``inclusion`` or exclusion."""

    north: float
    east: float
    radius: float
    inclusion: bool

    def contains(self, north: float, east: float) -> bool:
        return math.hypot(north - self.north, east - self.east) <= self.radius


@dataclass(frozen=True)
class Fence:
    """The areas of one uploaded fence."""

    polygons: tuple[Polygon, ...] = ()
    circles: tuple[Circle, ...] = ()

    @property
    def areas(self) -> tuple:
        return (*self.polygons, *self.circles)

    def __bool__(self) -> bool:
        return bool(self.polygons or self.circles)

    def allows(self, north: float, east: float) -> bool:
        """PX4's rule: inside some inclusion area (if any) and outside every exclusion area."""
        had_inclusion = inside_inclusion = False
        for area in self.areas:
            inside = area.contains(north, east)
            if area.inclusion:
                had_inclusion = True
                inside_inclusion |= inside
            elif inside:
                return False
        return inside_inclusion or not had_inclusion


def _north_east(item, origin: tuple[float, float, float]) -> tuple[float, float]:
    if item.frame in GLOBAL_FRAMES:
        ned = geodetic_to_ned(item.x * 1e-7, item.y * 1e-7, origin[2], origin)
        return float(ned[0]), float(ned[1])
    if item.frame == mavlink.MAV_FRAME_LOCAL_NED:
        return item.x * 1e-4, item.y * 1e-4
    raise ValueError(f"geofence item {item.seq}: frame {item.frame} is not supported (use GLOBAL_INT)")


def parse_fence(items: Sequence, origin: tuple[float, float, float]) -> Fence:
    """The areas of stored fence items (:class:`~.mission.RawItem`) about ``origin`` (lat, lon, alt).

    Raises
    ------
    ValueError
        For a polygon whose vertex count (param1) is below 3 or does not match its consecutive
        vertices, or an item in an unsupported frame; the message names the item.
    """
    polygons: list[Polygon] = []
    circles: list[Circle] = []
    k = 0
    while k < len(items):
        item = items[k]
        if item.command in (POLYGON_INCLUSION, POLYGON_EXCLUSION):
            count = int(item.param1)
            if count < 3 or count != item.param1:
                raise ValueError(f"geofence item {item.seq}: a polygon needs a whole vertex count >= 3, got {item.param1}")
            group = items[k:k + count]
            if len(group) < count or any(g.command != item.command or g.param1 != item.param1 for g in group):
                raise ValueError(f"geofence item {item.seq}: polygon of {count} vertices is not {count} "
                                 "consecutive vertices of one kind")
            vertices = np.array([_north_east(g, origin) for g in group])
            polygons.append(Polygon(vertices, item.command == POLYGON_INCLUSION))
            k += count
            continue
        if item.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION):
            north, east = _north_east(item, origin)
            circles.append(Circle(north, east, float(item.param1), item.command == CIRCLE_INCLUSION))
        k += 1  # the return point is not used
    return Fence(tuple(polygons), tuple(circles))


def breach(position: np.ndarray, home: np.ndarray, fence: Fence, max_hor: float, max_ver: float) -> list[str]:
    """What the vehicle at ``position`` breaches (keys of :data:`MESSAGES`), in PX4's order.

    Parameters
    ----------
    position, home : NED [m]
    max_hor, max_ver : GF_MAX_HOR_DIST, GF_MAX_VER_DIST [m]; <= 0 no bound
    """
    out = []
    if max_hor > 0 and math.hypot(float(position[0] - home[0]), float(position[1] - home[1])) > max_hor:
        out.append("distance")
    if max_ver > 0 and float(home[2] - position[2]) > max_ver:
        out.append("altitude")
    if fence and not fence.allows(float(position[0]), float(position[1])):
        out.append("fence")
    return out


@dataclass
class BreachWatch:
    """Rising edges of breaches: an action is due once when a breach starts, again only after it ended."""

    active: set[str] = field(default_factory=set)

    def update(self, breaches: Sequence[str], armed: bool) -> list[str]:
        """The breaches that started now; none while disarmed (PX4 acts only when armed)."""
        now = set(breaches) if armed else set()
        started = [b for b in breaches if b in now and b not in self.active]
        self.active = now
        return started
