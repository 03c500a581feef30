"""Backstepping building blocks, derived in NED: the integral-backstepping (PID-like) law of one
translational axis and the reduced attitude model of Bouabdallah & Siegwart.

Everything here is scalar float math (no numpy in the hot path) and has no state; the
controllers in :mod:`.position` and :mod:`.attitude` keep the state.

Translational axis, integral backstepping (paper eqs. 8–24, NED)
----------------------------------------------------------------
For one axis with position ``s`` (x, y or z of NED), reference ``s_d`` and the tracking error
``e = s − s_d`` (eq. 8), the first error variable carries the integral (eq. 9)::

    g1 = k1·e + k2·∫e dt,              V1 = ½·g1²,        ġ1 = k1·ė + k2·e

The velocity ``ṡ`` is the virtual control; the one that makes ġ1 = −c1·g1 is (eq. 12)::

    v_c = ṡ_d − (k2/k1)·e − (c1/k1)·g1

and the second error is its tracking error (eqs. 13–18)::

    g2 = ṡ − v_c = ė + (k2/k1)·e + (c1/k1)·g1 = (ġ1 + c1·g1)/k1

so that ġ1 = k1·g2 − c1·g1. With V2 = ½(g1² + g2²) (eq. 19)::

    V̇2 = −c1·g1² + g2·(k1·g1 + ġ2)

and choosing ġ2 = −k1·g1 − c2·g2 gives V̇2 = −c1·g1² − c2·g2² < 0. Since
``ġ2 = ë + (c1 + k2/k1)·ė + (c1·k2/k1)·e``, the acceleration that does it is::

    ë* = −(k1² + c1·k2/k1 + c1·c2 + c2·k2/k1)·e − (c1 + c2 + k2/k1)·ė − (k1·k2 + c1·c2·k2/k1)·∫e

which is the bracket of eq. 24 with its two misprints corrected: the second term multiplies ė
(not e) and the reference term is the reference *acceleration* s̈_d (not ż_d); the vehicle
must accelerate at ``s̈* = s̈_d + ë*``. Eq. 24 then solves the z-line of the dynamics for U1.
In NED (z down) that line is ``m·z̈ = m·g − cφ·cθ·U1`` (eq. 7 corrected: cφ·cθ, not cφ·cψ), so::

    U1 = m·(g − z̈*) / (cφ·cθ)

The paper's z-up form ``m·(g + z̈*)/(cφcθ)`` flips the sign of the acceleration term; the gains
keep their signs because e flips with the axis. In error coordinates (∫e, g1, g2) the closed
loop is ``d/dt ∫e = −(k2/k1)·∫e + g1/k1`` together with ġ1 = −c1·g1 + k1·g2,
ġ2 = −k1·g1 − c2·g2: its poles are −k2/k1 and the roots of λ² + (c1+c2)·λ + c1·c2 + k1²
(see :meth:`AxisGains.poles`).

Eq. 25's x/y laws are Bouabdallah's (z9 = x_d − x, z10 = ẋ − ẋ_d − α9·z9), the case k1 = 1,
k2 = 0, c1 = α9, c2 = α10 of the law above; here they get the same integral extension.

Reduced attitude model (paper eqs. 50–52, Bouabdallah & Siegwart 2007)
----------------------------------------------------------------------
In body FRD with rotors 1, 3 clockwise seen from above, the rotors' angular momentum is
``h_r = −Jr·Ω_r·e_z`` (Ω_r = Ω2 + Ω4 − Ω1 − Ω3), and ``I·ω̇ = τ − ω×Iω − ω×h_r − ḣ_r`` gives::

    φ̈ = a1·θ̇ψ̇ + a2·θ̇·Ω_r + b1·U2
    θ̈ = a3·φ̇ψ̇ − a4·φ̇·Ω_r + b2·U3
    ψ̈ = a5·φ̇θ̇ + b3·U4

with a1 = (Iyy−Izz)/Ixx, a2 = Jr/Ixx, a3 = (Izz−Ixx)/Iyy, a4 = Jr/Iyy, a5 = (Ixx−Iyy)/Izz,
b1 = l/Ixx, b2 = l/Iyy, b3 = 1/Izz (DESIGN.md's corrections of eq. 51: b1, b2 carry l; the
pitch gyroscopic term has the opposite sign of the roll one). The model identifies Euler rates
with body rates (near hover) and omits the rotor-acceleration yaw torque Jr·Ω̇_r.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadcosim.controller.laws.params import NominalParams


@dataclass(frozen=True, slots=True)
class AxisGains:
    """Gains of the integral-backstepping law of one translational axis.

    Attributes
    ----------
    k1 : float
        Weight of the position error in g1 [-] (> 0).
    k2 : float
        Weight of the integral of the error in g1 [1/s] (≥ 0; 0 removes the integral action).
    c1 : float
        Decay rate of g1 under the virtual control [1/s] (> 0).
    c2 : float
        Decay rate of the velocity error g2 [1/s] (> 0).
    """

    k1: float = 1.0
    k2: float = 0.3
    c1: float = 2.0
    c2: float = 2.5

    def __post_init__(self) -> None:
        for name, low, strict in (("k1", 0.0, True), ("k2", 0.0, False), ("c1", 0.0, True), ("c2", 0.0, True)):
            value = getattr(self, name)
            if not math.isfinite(value) or value < low or (strict and value == low):
                need = "> 0" if strict else ">= 0"
                raise ValueError(f"AxisGains.{name} must be finite and {need}, got {value!r}")

    @property
    def coefficients(self) -> tuple[float, float, float]:
        """(K_e [1/s²], K_ė [1/s], K_∫ [1/s³]) of ë* = −K_e·e − K_ė·ė − K_∫·∫e (eq. 24 corrected)."""
        k1, k2, c1, c2 = self.k1, self.k2, self.c1, self.c2
        return (
            k1 * k1 + c1 * k2 / k1 + c1 * c2 + c2 * k2 / k1,
            c1 + c2 + k2 / k1,
            k1 * k2 + c1 * c2 * k2 / k1,
        )

    def poles(self) -> tuple[complex, complex, complex]:
        """Closed-loop poles [1/s]: −k2/k1 and the roots of λ² + (c1+c2)λ + c1c2 + k1²."""
        s = self.c1 + self.c2
        p = self.c1 * self.c2 + self.k1 * self.k1
        root = complex(s * s - 4.0 * p) ** 0.5
        return (complex(-self.k2 / self.k1), (-s + root) / 2.0, (-s - root) / 2.0)


def axis_errors(e: float, e_dot: float, e_int: float, gains: AxisGains) -> tuple[float, float]:
    """The backstepping errors (g1, g2) of eqs. 9 and 15.

    Parameters
    ----------
    e, e_dot, e_int : float
        Position error s − s_d [m], its rate [m/s] and its integral [m·s].
    gains : AxisGains

    Returns
    -------
    g1 : float
        k1·e + k2·∫e [m].
    g2 : float
        ė + (k2/k1)·e + (c1/k1)·g1 [m/s], the error of the virtual velocity.
    """
    g1 = gains.k1 * e + gains.k2 * e_int
    return g1, e_dot + (gains.k2 * e + gains.c1 * g1) / gains.k1


def axis_lyapunov(g1: float, g2: float) -> float:
    """V2 = ½(g1² + g2²) of eq. 19."""
    return 0.5 * (g1 * g1 + g2 * g2)


def axis_acceleration(e: float, e_dot: float, e_int: float, gains: AxisGains) -> float:
    """Error acceleration ë* [m/s²] of the corrected eq. 24 (add s̈_d for the vehicle's).

    Makes V̇2 = −c1·g1² − c2·g2² exactly when the axis follows s̈ = s̈_d + ë*.
    """
    k_e, k_v, k_i = gains.coefficients
    return -k_e * e - k_v * e_dot - k_i * e_int


def virtual_velocity(v_ref: float, e: float, e_int: float, gains: AxisGains) -> float:
    """The virtual control v_c = ṡ_d − (k2/k1)·e − (c1/k1)·g1 of eq. 12 [m/s]."""
    g1 = gains.k1 * e + gains.k2 * e_int
    return v_ref - (gains.k2 * e + gains.c1 * g1) / gains.k1


def altitude_thrust(m: float, g: float, z_acc: float, phi: float, theta: float) -> float:
    """U1 [N] that gives the NED vertical acceleration z_acc [m/s²] at attitude (φ, θ) [rad].

    Solves m·z̈ = m·g − cφ·cθ·U1 (eq. 7's z-line, NED). The caller bounds the tilt.
    """
    return m * (g - z_acc) / (math.cos(phi) * math.cos(theta))


@dataclass(frozen=True, slots=True)
class ReducedModel:
    """Coefficients of the reduced attitude model (module docstring; eq. 51 corrected).

    Attributes
    ----------
    a1, a3, a5 : float
        Inertia-coupling coefficients [-].
    a2, a4 : float
        Gyroscopic coefficients Jr/Ixx, Jr/Iyy [s·rad⁻¹·…], multiplied by Ω_r [rad/s].
    b1, b2 : float
        l/Ixx, l/Iyy [1/(kg·m)]: angular acceleration per newton of U2, U3.
    b3 : float
        1/Izz [1/(kg·m²)]: angular acceleration per N·m of U4.
    """

    a1: float
    a2: float
    a3: float
    a4: float
    a5: float
    b1: float
    b2: float
    b3: float

    @classmethod
    def from_params(cls, params: NominalParams) -> "ReducedModel":
        """Build the coefficients from nominal vehicle parameters."""
        ixx, iyy, izz = params.Ixx, params.Iyy, params.Izz
        return cls(
            a1=(iyy - izz) / ixx,
            a2=params.Jr / ixx,
            a3=(izz - ixx) / iyy,
            a4=params.Jr / iyy,
            a5=(ixx - iyy) / izz,
            b1=params.l / ixx,
            b2=params.l / iyy,
            b3=1.0 / izz,
        )

    def accelerations(
        self, rates: tuple[float, float, float], u: tuple[float, float, float], omega_r: float = 0.0
    ) -> tuple[float, float, float]:
        """(φ̈, θ̈, ψ̈) [rad/s²] for Euler rates ``rates`` [rad/s], controls (U2 [N], U3 [N], U4 [N·m])."""
        dphi, dtheta, dpsi = rates
        u2, u3, u4 = u
        return (
            self.a1 * dtheta * dpsi + self.a2 * dtheta * omega_r + self.b1 * u2,
            self.a3 * dphi * dpsi - self.a4 * dphi * omega_r + self.b2 * u3,
            self.a5 * dphi * dtheta + self.b3 * u4,
        )


def wrap_angle(angle: float) -> float:
    """Angle wrapped to [−π, π) [rad]."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


_FIELDS = {
    "state": ("VehicleState", ("position", "velocity", "euler", "rates")),
    "position_ref": ("PositionReference", ("position", "velocity", "acceleration")),
    "attitude_ref": ("AttitudeReference", ("euler", "euler_rates")),
}


def shape_problem(**objects: object) -> str:
    """Describe the first vector field of a state or reference that is not 3 numbers.

    Keyword names are ``state``, ``position_ref``, ``attitude_ref``; used to turn an unpacking
    error of the hot path into a message naming the field.
    """
    import numpy as np

    for key, obj in objects.items():
        cls, names = _FIELDS[key]
        for name in names:
            value = getattr(obj, name, None)
            try:
                shape = np.shape(value)
            except Exception:  # noqa: BLE001 (ragged input)
                shape = None
            if value is None or shape != (3,):
                return f"{cls}.{name} must be 3 numbers (shape (3,)), got {value!r}"
    return "state or reference has a field that is not 3 numbers"


def rate_feedback(
    rates: tuple[float, float, float],
    betas: tuple[float, float, float],
    model: ReducedModel,
    omega_r: float = 0.0,
) -> tuple[float, float, float]:
    """Feedback linearisation of the rate subsystem, paper eqs. 54–55 (η* = 0).

    Returns (U2 [N], U3 [N], U4 [N·m]) that turn eq. 52 into ẋ_k = β_k·x_k for the Euler rates
    x = (φ̇, θ̇, ψ̇) [rad/s] and rates β [1/s]. With ``omega_r`` = 0 this is eq. 55 exactly (it
    ignores the gyroscopic terms, as eq. 53 does); a non-zero value also cancels them.
    Note eq. 56 prints (1/b)·η*; substituting eq. 55 into eq. 52 gives b·η*.
    """
    x2, x4, x6 = rates
    b2_, b3_, b4_ = betas
    m = model
    return (
        (b2_ * x2 - m.a1 * x4 * x6 - m.a2 * x4 * omega_r) / m.b1,
        (b3_ * x4 - m.a3 * x2 * x6 + m.a4 * x2 * omega_r) / m.b2,
        (b4_ * x6 - m.a5 * x2 * x4) / m.b3,
    )


def quartic_lyapunov(rates: tuple[float, float, float]) -> float:
    """Eq. 57: V = ¼(x2⁴ + x4⁴ + x6⁴) of the Euler rates [rad⁴/s⁴]; V̇ = Σ x³·ẋ (eq. 58 corrected)."""
    return 0.25 * sum(x**4 for x in rates)
