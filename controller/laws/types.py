"""The small shared vocabulary of the control laws: state in, references, commands out.

Frames and units (see the project's DESIGN conventions): world NED [m, m/s, m/s²]; body FRD;
Euler angles ZYX (yaw ψ, pitch θ, roll φ) [rad]; body rates (p, q, r) [rad/s].

Commands use the paper's four virtual controls with the mixer of DESIGN.md::

    U1 = b(Ω1² + Ω2² + Ω3² + Ω4²)   total thrust                 [N]
    U2 = b(Ω4² − Ω2²)               roll force pair, τx = l·U2   [N]
    U3 = b(Ω1² − Ω3²)               pitch force pair, τy = l·U3  [N]
    U4 = d(Ω2² + Ω4² − Ω1² − Ω3²)   yaw moment, τz = U4          [N·m]

Every control law takes and returns these types, so inner loops (backstepping, ANFIS) and
outer loops are interchangeable and testable with one conformance test.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np

from quadcosim.controller.laws.kinematics import euler_rates


def _vec3(values: object = (0.0, 0.0, 0.0)) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(3)


@dataclass(frozen=True, slots=True)
class VehicleState:
    """Full state of one vehicle as its autopilot sees it.

    Attributes
    ----------
    t : float
        Simulation time [s].
    position : ndarray (3,)
        Position of the centre of mass, NED [m].
    velocity : ndarray (3,)
        Velocity, NED [m/s].
    euler : ndarray (3,)
        (φ, θ, ψ) roll, pitch, yaw, ZYX convention [rad].
    rates : ndarray (3,)
        Body angular rates (p, q, r), FRD [rad/s].
    """

    t: float
    position: np.ndarray
    velocity: np.ndarray
    euler: np.ndarray
    rates: np.ndarray

    @classmethod
    def from_values(cls, s: tuple[float, ...] | list[float]) -> VehicleState:
        """The state of 13 floats ``(t, x, y, z, vx, vy, vz, φ, θ, ψ, p, q, r)`` (see :meth:`values`)."""
        return cls(s[0], np.array(s[1:4]), np.array(s[4:7]), np.array(s[7:10]), np.array(s[10:13]))

    def values(self) -> tuple[float, ...]:
        """The state as 13 plain floats ``(t [s], x, y, z [m], vx, vy, vz [m/s], φ, θ, ψ [rad],
        p, q, r [rad/s])``, the form the team's hot path carries. A field that is not an array
        of three numbers raises TypeError, AttributeError or ValueError.
        """
        x, y, z = self.position.tolist()
        vx, vy, vz = self.velocity.tolist()
        phi, theta, psi = self.euler.tolist()
        p, q, r = self.rates.tolist()
        return (float(self.t), x, y, z, vx, vy, vz, phi, theta, psi, p, q, r)

    def euler_rates(self) -> np.ndarray:
        """(φ̇, θ̇, ψ̇) [rad/s] from the body rates (ZYX kinematics; singular only at θ = ±90°)."""
        phi, theta, _ = self.euler.tolist()
        p, q, r = self.rates.tolist()
        return np.array(euler_rates(phi, theta, p, q, r))

    def check_finite(self) -> None:
        """Raise ValueError naming the first non-finite field."""
        for name in ("position", "velocity", "euler", "rates"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"VehicleState.{name} is not finite: {getattr(self, name)!r}")
        if not np.isfinite(self.t):
            raise ValueError(f"VehicleState.t is not finite: {self.t!r}")


@dataclass(frozen=True, slots=True)
class PositionReference:
    """What the outer loop tracks.

    Attributes
    ----------
    position, velocity, acceleration : ndarray (3,)
        Desired position [m], velocity [m/s] and acceleration [m/s²], NED.
    yaw : float
        Desired heading ψ_d [rad].
    yaw_rate : float
        Desired ψ̇_d [rad/s].
    """

    position: np.ndarray
    velocity: np.ndarray = field(default_factory=_vec3)
    acceleration: np.ndarray = field(default_factory=_vec3)
    yaw: float = 0.0
    yaw_rate: float = 0.0

    @classmethod
    def from_values(cls, r: tuple[float, ...] | list[float]) -> PositionReference:
        """The reference of 11 floats (see :meth:`values`)."""
        return cls(np.array(r[0:3]), np.array(r[3:6]), np.array(r[6:9]), r[9], r[10])

    def values(self) -> tuple[float, ...]:
        """The reference as 11 plain floats ``(x, y, z [m], vx, vy, vz [m/s], ax, ay, az [m/s²],
        ψ_d [rad], ψ̇_d [rad/s])``, the form the team's hot path carries. A vector that is not
        three numbers raises TypeError, AttributeError or ValueError."""
        x, y, z = self.position.tolist()
        vx, vy, vz = self.velocity.tolist()
        ax, ay, az = self.acceleration.tolist()
        return (x, y, z, vx, vy, vz, ax, ay, az, float(self.yaw), float(self.yaw_rate))


@dataclass(frozen=True, slots=True)
class AttitudeReference:
    """What the inner loop tracks: desired (φ_d, θ_d, ψ_d) [rad] and their rates [rad/s]."""

    euler: np.ndarray
    euler_rates: np.ndarray = field(default_factory=_vec3)


@dataclass(frozen=True, slots=True)
class Commands:
    """The four virtual controls (see module docstring): U1, U2, U3 [N], U4 [N·m]."""

    U1: float
    U2: float
    U3: float
    U4: float

    def as_array(self) -> np.ndarray:
        return np.array([self.U1, self.U2, self.U3, self.U4])


class AttitudeController(Protocol):
    """An inner loop: desired attitude in, the three moment controls out.

    Implementations: the backstepping attitude law and the ANFIS controller. An inner loop may
    also offer its law on plain floats for the cascade's hot path (:class:`FloatAttitudeController`);
    the cascade calls the checked ``__call__`` of every loop that offers none.
    """

    def reset(self) -> None:
        """Forget internal state (integrators, filters)."""

    def __call__(self, state: VehicleState, ref: AttitudeReference, dt: float) -> tuple[float, float, float]:
        """Return (U2 [N], U3 [N], U4 [N·m]) for this control step of length dt [s]."""
        ...


class AttitudeLaw(Protocol):
    """An inner loop's law on plain floats: (φ, θ, ψ [rad], p, q, r [rad/s], φ_d, θ_d, ψ_d [rad],
    φ̇_d, θ̇_d, ψ̇_d [rad/s]) in, (U2 [N], U3 [N], U4 [N·m]) out; the inputs are finite (the
    caller has checked them)."""

    def __call__(
        self,
        phi: float, theta: float, psi: float,
        p: float, q: float, r: float,
        phi_d: float, theta_d: float, psi_d: float,
        dphi_d: float, dtheta_d: float, dpsi_d: float,
        /,
    ) -> tuple[float, float, float]:  # fmt: skip
        ...


@runtime_checkable
class FloatAttitudeController(AttitudeController, Protocol):
    """An inner loop that offers its law on plain floats (the cascade's fast path).

    ``float_law()`` returns an :class:`AttitudeLaw` that gives, for finite inputs, bit for bit
    what ``__call__`` gives for the same state and reference (with the same side effects), or
    None when it cannot promise that: e.g. the shipped loops return None for a subclass that
    overrides ``__call__`` (such a subclass overrides ``float_law`` too to keep the fast path).
    The cascade asks once, when it is built.
    """

    def float_law(self) -> AttitudeLaw | None:
        """The law on plain floats equal to ``__call__``, or None (then ``__call__`` is used)."""
        ...


def law_unless_overridden(loop: object, base: type) -> Callable[..., tuple[float, float, float]] | None:
    """``loop.law`` when ``loop``'s class keeps ``base.__call__`` (so the law gives, for finite
    inputs, what ``__call__`` gives), else None: a subclass that overrides ``__call__`` is flown
    through it (it may override ``float_law`` too to keep the fast path)."""
    return loop.law if type(loop).__call__ is base.__call__ else None
