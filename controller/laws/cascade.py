"""One vehicle's full control cascade: outer loop → attitude reference → inner loop → mixer.

The inner loop is any ``AttitudeController`` (backstepping, ANFIS). The outer loop may run at
a divisor of the inner rate: with ``outer_divisor = n`` it runs on calls 0, n, 2n, … with step
n·dt and its thrust and attitude reference are held in between.

Fast path: a loop that offers its law on plain floats (``float_law()``, see
``FloatAttitudeController`` and :meth:`.PositionController.float_law`) is called so, without
building state and reference objects; the numbers are the same bit for bit. A loop that offers
none, or whose ``float_law()`` declines (e.g. a subclass of a shipped loop that overrides
``__call__``), is called through its checked ``__call__``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from quadcosim.controller.laws.anfis_controller import AnfisAttitudeController
from quadcosim.controller.laws.attitude import BacksteppingAttitude
from quadcosim.controller.laws.backstepping import shape_problem
from quadcosim.controller.laws.mixer import MixerOutput, mix, mix_plus_values
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.position import PositionController
from quadcosim.controller.laws.types import (
    AttitudeController,
    AttitudeReference,
    Commands,
    FloatAttitudeController,
    PositionReference,
    VehicleState,
)


@dataclass(frozen=True, slots=True)
class CascadeOutput:
    """What one cascade step commands.

    Attributes
    ----------
    commands : Commands
        Requested (U1, U2, U3 [N], U4 [N·m]) before the mixer's saturation.
    attitude_ref : AttitudeReference
        Desired (φ, θ, ψ) [rad] and rates [rad/s] the inner loop tracked.
    omega : ndarray (4,)
        Rotor speed commands Ω1…Ω4 [rad/s], in [0, omega_max].
    mixer : MixerOutput
        The mixer's result, with the achieved controls and the saturation flags.
    """

    commands: Commands
    attitude_ref: AttitudeReference
    omega: np.ndarray
    mixer: MixerOutput


class Cascade:
    """The control cascade of one vehicle.

    Parameters
    ----------
    params : NominalParams
        The controller's nominal vehicle (used by the mixer).
    position : PositionController
        Outer loop.
    attitude : AttitudeController
        Inner loop. If it has an attribute ``omega_r`` (the backstepping law's estimate of
        the residual rotor speed), it is set to that of the last commanded rotor speeds.
    outer_divisor : int
        Run the outer loop every this many steps (≥ 1; default 1 = every step).

    Examples
    --------
    >>> from quadcosim.controller.laws.attitude import BacksteppingAttitude
    >>> p = NominalParams()
    >>> c = Cascade(p, PositionController(p), BacksteppingAttitude(p))
    >>> s = VehicleState(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    >>> out = c.step(s, PositionReference(np.zeros(3)), 0.004)
    >>> round(out.commands.U1, 4) == round(p.m * p.g, 4)
    True
    """

    def __init__(
        self,
        params: NominalParams,
        position: PositionController,
        attitude: AttitudeController,
        outer_divisor: int = 1,
    ) -> None:
        if isinstance(outer_divisor, bool) or not isinstance(outer_divisor, int) or outer_divisor < 1:
            raise ValueError(f"outer_divisor must be an integer >= 1 (outer loop every n inner steps), got {outer_divisor!r}")
        self.params = params
        self.position = position
        self.attitude = attitude
        self.outer_divisor = outer_divisor
        self._feeds_omega_r = hasattr(attitude, "omega_r")
        # Loops that offer their law on plain floats (same results, no objects) are called so.
        outer_law = getattr(position, "float_law", None)
        self._outer_law = outer_law() if callable(outer_law) else None
        self._inner_law = attitude.float_law() if isinstance(attitude, FloatAttitudeController) else None
        self.reset()

    def reset(self) -> None:
        """Reset both loops and the outer-loop hold."""
        self.position.reset()
        self.attitude.reset()
        self._count = 0
        self._att_ref: AttitudeReference | None = None
        #: the outer loop's held output: (U1, φ_d, θ_d, ψ_d, φ̇_d, θ̇_d, ψ̇_d)
        self._held: tuple[float, float, float, float, float, float, float] | None = None

    def step(self, state: VehicleState, ref: PositionReference, dt: float) -> CascadeOutput:
        """One control step of length dt [s]: returns the commands (see :class:`CascadeOutput`).

        Raises
        ------
        ValueError
            If the state or reference is not finite (names the field) or dt is not > 0.
        """
        u1, u2, u3, u4 = self._controls(self._floats_of(state), self._ref_floats_of(ref), dt)
        out = mix(u1, u2, u3, u4, self.params)
        if self._feeds_omega_r:
            w = out.omega
            self.attitude.omega_r = float(w[1] + w[3] - w[0] - w[2])  # type: ignore[attr-defined]
        att_ref = self._att_ref
        if att_ref is None:
            _u1, phi_d, theta_d, psi_d, dphi_d, dtheta_d, dpsi_d = self._held  # type: ignore[misc]
            att_ref = self._att_ref = AttitudeReference(np.array((phi_d, theta_d, psi_d)), np.array((dphi_d, dtheta_d, dpsi_d)))
        return CascadeOutput(Commands(u1, u2, u3, u4), att_ref, out.omega, out)

    def step_values(self, state: VehicleState, ref: PositionReference, dt: float) -> tuple[float, ...]:
        """:meth:`step` on plain floats, for the team's hot path: the same numbers, no output objects.

        Returns
        -------
        tuple of 11 float
            (φ_d, θ_d, ψ_d [rad], U1, U2, U3 [N], U4 [N·m], Ω1, Ω2, Ω3, Ω4 [rad/s]) (the order
            of the control CSV's columns), equal to :meth:`step`'s ``attitude_ref.euler``,
            ``commands`` and ``omega``.

        Raises
        ------
        ValueError
            As :meth:`step`.
        """
        return self.step_floats(self._floats_of(state), self._ref_floats_of(ref), dt)

    def step_floats(self, s: Sequence[float], ref: Sequence[float], dt: float) -> tuple[float, ...]:
        """:meth:`step_values` of the state and the reference given as plain floats: the 13 of
        ``VehicleState.values()`` (t [s], position [m], velocity [m/s] NED, φ, θ, ψ [rad],
        p, q, r [rad/s]) and the 11 of ``PositionReference.values()``."""
        u1, u2, u3, u4 = self._controls(s, ref, dt)
        if not math.isfinite(u2 + u3 + u4):
            mix(u1, u2, u3, u4, self.params)  # raises, naming the control
        w1, w2, w3, w4, *_clips = mix_plus_values(u1, u2, u3, u4, self.params)
        if self._feeds_omega_r:
            self.attitude.omega_r = w2 + w4 - w1 - w3  # type: ignore[attr-defined]
        held = self._held
        return held[1], held[2], held[3], u1, u2, u3, u4, w1, w2, w3, w4  # type: ignore[index]

    @staticmethod
    def _floats_of(state: VehicleState) -> tuple[float, ...]:
        try:
            return state.values()
        except (TypeError, AttributeError, ValueError):
            raise ValueError(shape_problem(state=state)) from None

    @staticmethod
    def _ref_floats_of(ref: PositionReference) -> tuple[float, ...] | PositionReference:
        """The reference's floats; a malformed one is passed on whole, for the outer loop's own
        checks to name what is wrong."""
        try:
            return ref.values()
        except (TypeError, AttributeError, ValueError):
            return ref

    def _controls(self, s: Sequence[float], ref, dt: float) -> tuple[float, float, float, float]:
        """Outer loop (or its hold) and inner loop on the state's 13 floats: (U1, U2, U3 [N], U4 [N·m])."""
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite time step > 0 [s], got {dt!r}")
        t, x, y, z, vx, vy, vz, phi, theta, psi, p, q, r = s
        if not math.isfinite(x + y + z + vx + vy + vz + phi + theta + psi + p + q + r + t):
            VehicleState.from_values(s).check_finite()
        if self._count % self.outer_divisor == 0 or self._held is None:
            self._outer(s, ref, x, y, z, vx, vy, vz, phi, theta, dt * self.outer_divisor)
        self._count += 1
        u1, phi_d, theta_d, psi_d, dphi_d, dtheta_d, dpsi_d = self._held  # type: ignore[misc]
        law = self._inner_law
        if law is not None:
            u2, u3, u4 = law(phi, theta, psi, p, q, r, phi_d, theta_d, psi_d, dphi_d, dtheta_d, dpsi_d)
            return u1, u2, u3, u4
        att_ref = self._att_ref
        if att_ref is None:
            att_ref = self._att_ref = AttitudeReference(np.array((phi_d, theta_d, psi_d)), np.array((dphi_d, dtheta_d, dpsi_d)))
        u2, u3, u4 = self.attitude(VehicleState.from_values(s), att_ref, dt)
        return u1, float(u2), float(u3), float(u4)

    def _outer(self, s, ref, x, y, z, vx, vy, vz, phi, theta, dt) -> None:
        """Run the outer loop on the state's floats ``s`` and hold its output (with the loop's checks)."""
        pos = self.position
        if isinstance(ref, PositionReference):
            ref_ok = False  # malformed (see _ref_floats_of)
        else:
            xd, yd, zd, vxd, vyd, vzd, axd, ayd, azd, psi_d, dpsi_d = ref
            ref_ok = math.isfinite(xd + yd + zd + vxd + vyd + vzd + axd + ayd + azd + psi_d + dpsi_d)
        if ref_ok and self._outer_law is not None and math.isfinite(dt) and dt > 0.0:
            u1, phi_d, theta_d = self._outer_law(
                x, y, z, vx, vy, vz, phi, theta, xd, yd, zd, vxd, vyd, vzd, axd, ayd, azd, psi_d, dt
            )
            self._held = (u1, phi_d, theta_d, psi_d, 0.0, 0.0, dpsi_d)
            self._att_ref = None
            return
        # the checked path (it names what is wrong), or an outer loop of another kind
        if not isinstance(ref, PositionReference):
            ref = PositionReference.from_values(ref)
        u1, att = pos(VehicleState.from_values(s), ref, dt)
        self._held = (float(u1), *att.euler.tolist(), *att.euler_rates.tolist())
        self._att_ref = att


def make_cascade(
    params: NominalParams | None = None,
    attitude: AttitudeController | None = None,
    outer_divisor: int = 1,
) -> Cascade:
    """A cascade with the default outer loop and, unless given, the backstepping inner loop."""
    p = params if params is not None else NominalParams()
    inner = attitude if attitude is not None else BacksteppingAttitude(p)
    return Cascade(p, PositionController(p), inner, outer_divisor)


def inner_loops() -> dict[str, Callable[[NominalParams], AttitudeController]]:
    """Every ``AttitudeController`` implementation by name, as factories of the nominal parameters.

    ``"anfis"`` loads the shipped trained systems (``controller/data``); a missing file raises
    FileNotFoundError naming the command that trains it.
    """
    return {"backstepping": BacksteppingAttitude, "anfis": AnfisAttitudeController}
