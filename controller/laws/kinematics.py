"""Rotational kinematics of the ZYX (yaw–pitch–roll) Euler angles, on plain floats.

Angles (φ roll, θ pitch, ψ yaw) [rad] of the body FRD frame relative to NED; body rates
(p, q, r) [rad/s] about the body axes. The maps are singular only at θ = ±90°.
"""

from __future__ import annotations

import math


def euler_rates(phi: float, theta: float, p: float, q: float, r: float) -> tuple[float, float, float]:
    """(φ̇, θ̇, ψ̇) [rad/s] from body rates (p, q, r) [rad/s] at roll φ and pitch θ [rad]."""
    sphi, cphi = math.sin(phi), math.cos(phi)
    ctheta = math.cos(theta)
    tq = q * sphi + r * cphi
    return p + tq * math.tan(theta), q * cphi - r * sphi, tq / ctheta


def body_rates(phi: float, theta: float, dphi: float, dtheta: float, dpsi: float) -> tuple[float, float, float]:
    """(p, q, r) [rad/s] from Euler rates [rad/s], the inverse of :func:`euler_rates`."""
    sphi, cphi = math.sin(phi), math.cos(phi)
    stheta, ctheta = math.sin(theta), math.cos(theta)
    return (
        dphi - stheta * dpsi,
        cphi * dtheta + sphi * ctheta * dpsi,
        -sphi * dtheta + cphi * ctheta * dpsi,
    )
