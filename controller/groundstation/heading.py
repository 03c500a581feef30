"""Headings of automatic flight: PX4's ``MPC_YAW_MODE`` and its yaw-rate limit ``MPC_YAWRAUTO_MAX``.

Angles are headings ψ [rad] in the NED frame (0 north, π/2 east); positions NED [m].
:func:`auto_heading` is PX4's ``FlightTaskAuto::_set_heading_from_mode``: the heading a mode asks
for, or None to keep the present one (inside the acceptance radius of the waypoint, too slow to
have a direction, or mode 5). :func:`slew` moves a yaw set-point towards it at a limited rate.
"""

from __future__ import annotations

import math

import numpy as np

TOWARDS_WAYPOINT, TOWARDS_HOME, AWAY_FROM_HOME, ALONG_TRAJECTORY, YAW_FIRST, FIXED = range(6)
YAW_MODES = {
    TOWARDS_WAYPOINT: "towards waypoint",
    TOWARDS_HOME: "towards home",
    AWAY_FROM_HOME: "away from home",
    ALONG_TRAJECTORY: "along trajectory",
    YAW_FIRST: "towards waypoint (yaw first)",
    FIXED: "yaw fixed",
}
#: Horizontal speed under which the trajectory has no direction [m/s].
MIN_TRACK_SPEED = 0.3


def wrap(angle: float) -> float:
    """``angle`` [rad] wrapped to [−π, π)."""
    return (angle + math.pi) % math.tau - math.pi


def bearing(origin: np.ndarray, to: np.ndarray) -> float:
    """Heading [rad] from ``origin`` to ``to`` (their north/east components)."""
    return math.atan2(float(to[1] - origin[1]), float(to[0] - origin[0]))


def auto_heading(mode: int, position: np.ndarray, target: np.ndarray, home: np.ndarray, velocity: np.ndarray,
                 acceptance: float) -> float | None:  # fmt: skip
    """The heading [rad] ``MPC_YAW_MODE`` = ``mode`` asks for, or None to keep the present heading.

    Parameters
    ----------
    position, target, home : the vehicle, its waypoint and its home, NED [m]
    velocity : the vehicle's velocity NED [m/s] (mode 3)
    acceptance : radius [m] inside which the vector to the point gives no heading (PX4 locks the
        yaw there so that the vehicle does not spin over the waypoint)
    """
    if mode in (TOWARDS_WAYPOINT, YAW_FIRST):
        origin, to = position, target
    elif mode == TOWARDS_HOME:
        origin, to = position, home
    elif mode == AWAY_FROM_HOME:
        origin, to = home, position
    elif mode == ALONG_TRAJECTORY:
        speed = math.hypot(float(velocity[0]), float(velocity[1]))
        return math.atan2(float(velocity[1]), float(velocity[0])) if speed > MIN_TRACK_SPEED else None
    else:
        return None
    if math.hypot(float(to[0] - origin[0]), float(to[1] - origin[1])) <= acceptance:
        return None
    return bearing(origin, to)


def slew(current: float, desired: float, max_rate: float, dt: float) -> float:
    """Move ``current`` towards ``desired`` [rad] the short way round, at most ``max_rate`` [rad/s] for ``dt`` [s]."""
    error = wrap(desired - current)
    step = max_rate * dt
    if abs(error) <= step:
        return wrap(desired)
    return wrap(current + math.copysign(step, error))
