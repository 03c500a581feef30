"""Outer loop: integral-backstepping position and altitude control in NED, with limits.

Each NED axis runs the law of :mod:`.backstepping` (eq. 24 corrected for z, eq. 25 with the
same integral extension for x and y) and yields a desired acceleration s̈*. Then:

* Thrust (eq. 24, NED): U1 = m·(g − z̈*)/(cφ·cθ) at the *measured* attitude, clamped to
  [thrust_min, thrust_max]; cφ·cθ is floored at cos(tilt_max) so a large tilt cannot blow U1 up.
* Horizontal virtual controls (eq. 25, NED): from m·ẍ = u_x·U1 and m·ÿ = u_y·U1 with
  ``u_x = −(cψ·sθ·cφ + sψ·sφ)`` and ``u_y = −(sψ·sθ·cφ − cψ·sφ)`` (eq. 7 corrected for NED),
  u_x = m·ẍ*/U1, u_y = m·ÿ*/U1. (u_x, u_y) are the horizontal components of the thrust axis
  −R·e_z, so the tilt of the thrust axis is asin(|u|): the tilt limit scales (u_x, u_y) to
  |u| ≤ sin(tilt_max), keeping its direction.
* Desired roll and pitch for the desired yaw ψ_d, exact (:func:`tilt_from_virtual`): rotating
  by ψ, cψ·u_x + sψ·u_y = −sθ·cφ and sψ·u_x − cψ·u_y = −sφ, so
  φ_d = asin(cψ·u_y − sψ·u_x), θ_d = asin(−(cψ·u_x + sψ·u_y)/cφ_d).

Velocity limit (per axis, |v| ≤ v_max): the backstepping virtual control of the axis, the
velocity v_c = ṡ_d − (k2/k1)·e − (c1/k1)·g1 the design asks the vehicle to fly at, is clamped
to ±v_max. While it is clamped the axis is a pure velocity loop, s̈* = −c2·(ṡ − v_c): the
velocity settles at the limit without overshoot (first order, rate c2), and the position loop
takes over once the clamp releases. Unclamped, the law is exactly eq. 24's.

Anti-windup: an axis integrates its error only while neither its virtual velocity nor its
output (thrust for z, tilt for x/y) is saturated, and the integral is bounded by
``integral_limit`` (conditional integration).

Desired roll/pitch rates are given as zero (the reference is not differentiated, which would
kick at steps); the yaw rate is the reference's.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from quadcosim.controller.laws.backstepping import AxisGains, shape_problem
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.types import AttitudeReference, PositionReference, VehicleState, law_unless_overridden


def _xy_gains() -> AxisGains:
    return AxisGains(k1=1.0, k2=0.15, c1=2.0, c2=2.0)


def _z_gains() -> AxisGains:
    return AxisGains(k1=1.0, k2=0.3, c1=2.0, c2=2.5)


@dataclass(frozen=True, slots=True)
class PositionGains:
    """Gains and limits of the outer loop.

    Attributes
    ----------
    xy : AxisGains
        Law of the north and east axes (eq. 25 with integral extension).
    z : AxisGains
        Law of the down axis (eq. 24).
    v_max : tuple of 3 floats
        Velocity limit per NED axis [m/s] (the paper flies with |v| ≤ 2 m/s).
    tilt_max : float
        Largest tilt of the thrust axis from the vertical [rad] (default 30°).
    thrust_min_fraction, thrust_max_fraction : float
        U1 limits as fractions of the hover thrust m·g [-] and of the rotors' full thrust
        4·b·Ω_max² [-]; the margins keep room for the moments in the mixer.
    integral_limit : float
        Bound of each axis' error integral [m·s].
    """

    xy: AxisGains = field(default_factory=_xy_gains)
    z: AxisGains = field(default_factory=_z_gains)
    v_max: tuple[float, float, float] = (2.0, 2.0, 2.0)
    tilt_max: float = math.radians(30.0)
    thrust_min_fraction: float = 0.2
    thrust_max_fraction: float = 0.8
    integral_limit: float = 2.0

    def __post_init__(self) -> None:
        if len(self.v_max) != 3 or not all(math.isfinite(v) and v > 0 for v in self.v_max):
            raise ValueError(f"PositionGains.v_max must be three finite speeds > 0 [m/s], got {self.v_max!r}")
        if not (0.0 < self.tilt_max < math.radians(80.0)):
            raise ValueError(f"PositionGains.tilt_max must be in (0, 80°) [rad], got {self.tilt_max!r}")
        if not (0.0 <= self.thrust_min_fraction < 1.0):
            raise ValueError(f"PositionGains.thrust_min_fraction must be in [0, 1), got {self.thrust_min_fraction!r}")
        if not (0.0 < self.thrust_max_fraction <= 1.0):
            raise ValueError(f"PositionGains.thrust_max_fraction must be in (0, 1], got {self.thrust_max_fraction!r}")
        if not (math.isfinite(self.integral_limit) and self.integral_limit >= 0.0):
            raise ValueError(f"PositionGains.integral_limit must be finite and >= 0 [m·s], got {self.integral_limit!r}")


def tilt_from_virtual(u_x: float, u_y: float, psi: float) -> tuple[float, float]:
    """Desired (φ, θ) [rad] for virtual controls (u_x, u_y) [-] at yaw ψ [rad], exact.

    Inverts u_x = −(cψ·sθ·cφ + sψ·sφ), u_y = −(sψ·sθ·cφ − cψ·sφ) (NED, thrust along −z body).
    Needs u_x² + u_y² < 1 (a thrust axis below the horizon); the outer loop's tilt limit ensures it.
    """
    c, s = math.cos(psi), math.sin(psi)
    sphi = c * u_y - s * u_x
    phi = math.asin(max(-1.0, min(1.0, sphi)))
    stheta = -(c * u_x + s * u_y) / math.cos(phi)
    return phi, math.asin(max(-1.0, min(1.0, stheta)))


def virtual_from_tilt(phi: float, theta: float, psi: float) -> tuple[float, float]:
    """(u_x, u_y) [-] of attitude (φ, θ, ψ) [rad]: the NED x/y components of −R·e_z."""
    cphi, sphi = math.cos(phi), math.sin(phi)
    sth = math.sin(theta)
    c, s = math.cos(psi), math.sin(psi)
    return -(c * sth * cphi + s * sphi), -(s * sth * cphi - c * sphi)


class PositionController:
    """Backstepping-based PID outer loop of one vehicle (see module docstring).

    Parameters
    ----------
    params : NominalParams
        The controller's nominal vehicle (m, g, b, omega_max).
    gains : PositionGains, optional

    Attributes
    ----------
    integral : list of 3 floats
        Error integrals ∫(s − s_d) dt per NED axis [m·s].
    saturated : dict
        Which limits were active at the last call: ``velocity`` (3 bools), ``thrust``, ``tilt``.
    """

    def __init__(self, params: NominalParams, gains: PositionGains | None = None) -> None:
        self.params = params
        self.gains = gains if gains is not None else PositionGains()
        full = 4.0 * params.b * params.omega_max**2
        hover = params.m * params.g
        self.thrust_min = self.gains.thrust_min_fraction * hover
        self.thrust_max = self.gains.thrust_max_fraction * full
        if self.thrust_max <= hover:
            raise ValueError(
                f"thrust_max {self.thrust_max:.3g} N (thrust_max_fraction × 4·b·omega_max²) cannot hover "
                f"m·g = {hover:.3g} N: raise omega_max or thrust_max_fraction"
            )
        self.reset()

    @property
    def gains(self) -> PositionGains:
        return self._gains

    @gains.setter
    def gains(self, gains: PositionGains) -> None:
        # The per-axis constants of the law, unpacked once into plain floats (hot path).
        self._gains = gains
        self._sin_tilt = math.sin(gains.tilt_max)
        self._cos_tilt = math.cos(gains.tilt_max)
        self._consts = tuple(
            (ax.k1, ax.k2, ax.c1, ax.c2, *ax.coefficients, float(v_max))
            for ax, v_max in zip((gains.xy, gains.xy, gains.z), gains.v_max)
        )

    def reset(self) -> None:
        """Zero the integrators and the saturation flags."""
        self.integral = [0.0, 0.0, 0.0]
        self._sat = (False, False, False, False, False)

    @property
    def saturated(self) -> dict:
        """Which limits were active at the last call: ``velocity`` (3 bools), ``thrust``, ``tilt``."""
        sx, sy, sz, thrust, tilt = self._sat
        return {"velocity": [sx, sy, sz], "thrust": thrust, "tilt": tilt}

    def __call__(self, state: VehicleState, ref: PositionReference, dt: float) -> tuple[float, AttitudeReference]:
        """One outer-loop step.

        Parameters
        ----------
        state : VehicleState
        ref : PositionReference
            Desired NED position [m], velocity [m/s], acceleration [m/s²], yaw [rad], yaw rate [rad/s].
        dt : float
            Time since the last call [s] (integration step of the error integrals).

        Returns
        -------
        U1 : float
            Total thrust [N].
        attitude : AttitudeReference
            (φ_d, θ_d, ψ_d) [rad] and rates (0, 0, ψ̇_d) [rad/s].
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite time step > 0 [s], got {dt!r}")
        try:
            x, y, z = state.position.tolist()
            vx, vy, vz = state.velocity.tolist()
            phi, theta, _psi = state.euler.tolist()
            xd, yd, zd = ref.position.tolist()
            vxd, vyd, vzd = ref.velocity.tolist()
            axd, ayd, azd = ref.acceleration.tolist()
            psi_d, dpsi_d = float(ref.yaw), float(ref.yaw_rate)
            state_ok = math.isfinite(x + y + z + vx + vy + vz + phi + theta + _psi)
            ref_ok = math.isfinite(xd + yd + zd + vxd + vyd + vzd + axd + ayd + azd + psi_d + dpsi_d)
        except (ValueError, TypeError, AttributeError):
            raise ValueError(shape_problem(state=state, position_ref=ref)) from None
        if not state_ok:
            state.check_finite()
        if not ref_ok:
            _check_reference(ref)
        u1, phi_d, theta_d = self.law(x, y, z, vx, vy, vz, phi, theta, xd, yd, zd, vxd, vyd, vzd, axd, ayd, azd, psi_d, dt)
        return u1, AttitudeReference(np.array((phi_d, theta_d, psi_d)), np.array((0.0, 0.0, dpsi_d)))

    def float_law(self) -> Callable[..., tuple[float, float, float]] | None:
        """:meth:`law` for the cascade's fast path (see :func:`~.types.law_unless_overridden`).

        For finite inputs and dt > 0 the law gives what :meth:`__call__` gives: U1 and the
        (φ_d, θ_d) of an attitude reference whose ψ is ψ_d and whose rates are (0, 0, ψ̇_d).
        """
        return law_unless_overridden(self, PositionController)

    def law(
        self,
        x: float, y: float, z: float, vx: float, vy: float, vz: float, phi: float, theta: float,
        xd: float, yd: float, zd: float, vxd: float, vyd: float, vzd: float, axd: float, ayd: float, azd: float,
        psi_d: float, dt: float,
    ) -> tuple[float, float, float]:  # fmt: skip
        """The law on plain floats (NED m, m/s, m/s², rad; dt in s): (U1 [N], φ_d [rad], θ_d [rad]).

        No checks (the caller has checked that everything is finite and dt > 0); updates the
        integrals and the saturation flags as :meth:`__call__` does.
        """
        integ = self.integral
        (k1x, k2x, c1x, c2x, kex, kvx, kix, vmx), (k1y, k2y, c1y, c2y, key, kvy, kiy, vmy), \
            (k1z, k2z, c1z, c2z, kez, kvz, kiz, vmz) = self._consts  # fmt: skip
        ix, iy, iz = integ
        # Each axis written out (a call per axis costs more than its arithmetic): e = s − s_d,
        # the virtual velocity v_c of backstepping.virtual_velocity; unclamped, s̈* = s̈_d + the
        # ë* of backstepping.axis_acceleration (eq. 24); clamped to ±v_max, the velocity loop
        # s̈* = −c2·(ṡ − v_c) (see the module docstring).
        ex = x - xd
        v_c = vxd - (k2x * ex + c1x * (k1x * ex + k2x * ix)) / k1x
        if -vmx <= v_c <= vmx:
            ax = axd - kex * ex - kvx * (vx - vxd) - kix * ix
            sat_x = False
        else:
            ax = -c2x * (vx - (vmx if v_c > 0.0 else -vmx))
            sat_x = True
        ey = y - yd
        v_c = vyd - (k2y * ey + c1y * (k1y * ey + k2y * iy)) / k1y
        if -vmy <= v_c <= vmy:
            ay = ayd - key * ey - kvy * (vy - vyd) - kiy * iy
            sat_y = False
        else:
            ay = -c2y * (vy - (vmy if v_c > 0.0 else -vmy))
            sat_y = True
        ez = z - zd
        v_c = vzd - (k2z * ez + c1z * (k1z * ez + k2z * iz)) / k1z
        if -vmz <= v_c <= vmz:
            az = azd - kez * ez - kvz * (vz - vzd) - kiz * iz
            sat_z = False
        else:
            az = -c2z * (vz - (vmz if v_c > 0.0 else -vmz))
            sat_z = True

        m = self.params.m
        cc = max(math.cos(phi) * math.cos(theta), self._cos_tilt)
        u1_req = m * (self.params.g - az) / cc
        u1 = min(max(u1_req, self.thrust_min), self.thrust_max)
        thrust_sat = u1 != u1_req

        u_x, u_y = m * ax / u1, m * ay / u1
        h = math.hypot(u_x, u_y)
        tilt_sat = h > self._sin_tilt
        if tilt_sat:
            scale = self._sin_tilt / h
            u_x *= scale
            u_y *= scale
        phi_d, theta_d = tilt_from_virtual(u_x, u_y, psi_d)

        lim = self.gains.integral_limit
        if not (sat_x or tilt_sat):
            integ[0] = min(max(ix + ex * dt, -lim), lim)
        if not (sat_y or tilt_sat):
            integ[1] = min(max(iy + ey * dt, -lim), lim)
        if not (sat_z or thrust_sat):
            integ[2] = min(max(iz + ez * dt, -lim), lim)
        self._sat = (sat_x, sat_y, sat_z, thrust_sat, tilt_sat)
        return u1, phi_d, theta_d


def _check_reference(ref: PositionReference) -> None:
    for name in ("position", "velocity", "acceleration", "yaw", "yaw_rate"):
        if not np.all(np.isfinite(getattr(ref, name))):
            raise ValueError(f"PositionReference.{name} is not finite: {getattr(ref, name)!r}")
