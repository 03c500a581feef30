"""One vehicle's full control cascade: outer loop → attitude reference → inner loop → mixer.

The inner loop is any ``AttitudeController`` (backstepping, ANFIS). The outer loop may run at
a divisor of the inner rate: with ``outer_divisor = n`` it runs on calls 0, n, 2n, … with step
n·dt and its thrust and attitude reference are held in between.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .backstepping import shape_problem
from .mixer import MixerOutput, mix
from .params import NominalParams
from .position import PositionController
from .types import AttitudeController, AttitudeReference, Commands, PositionReference, VehicleState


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
    >>> from quadcosim.controller.attitude import BacksteppingAttitude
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
        self.reset()

    def reset(self) -> None:
        """Reset both loops and the outer-loop hold."""
        self.position.reset()
        self.attitude.reset()
        self._count = 0
        self._u1 = 0.0
        self._att_ref: AttitudeReference | None = None

    def step(self, state: VehicleState, ref: PositionReference, dt: float) -> CascadeOutput:
        """One control step of length dt [s]: returns the commands (see :class:`CascadeOutput`).

        Raises
        ------
        ValueError
            If the state or reference is not finite (names the field) or dt is not > 0.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite time step > 0 [s], got {dt!r}")
        try:
            finite = math.isfinite(
                sum(state.position.tolist()) + sum(state.velocity.tolist())
                + sum(state.euler.tolist()) + sum(state.rates.tolist()) + state.t
            )
        except (TypeError, AttributeError):
            raise ValueError(shape_problem(state=state)) from None
        if not finite:
            state.check_finite()
        if self._count % self.outer_divisor == 0 or self._att_ref is None:
            self._u1, self._att_ref = self.position(state, ref, dt * self.outer_divisor)
        self._count += 1
        att_ref = self._att_ref
        u2, u3, u4 = self.attitude(state, att_ref, dt)
        u1 = self._u1
        out = mix(u1, u2, u3, u4, self.params)
        if self._feeds_omega_r:
            w = out.omega
            self.attitude.omega_r = float(w[1] + w[3] - w[0] - w[2])  # type: ignore[attr-defined]
        return CascadeOutput(Commands(u1, float(u2), float(u3), float(u4)), att_ref, out.omega, out)


def make_cascade(
    params: NominalParams | None = None,
    attitude: AttitudeController | None = None,
    outer_divisor: int = 1,
) -> Cascade:
    """A cascade with the default outer loop and, unless given, the backstepping inner loop."""
    from .attitude import BacksteppingAttitude

    p = params if params is not None else NominalParams()
    inner = attitude if attitude is not None else BacksteppingAttitude(p)
    return Cascade(p, PositionController(p), inner, outer_divisor)


def inner_loops() -> dict[str, Callable[[NominalParams], AttitudeController]]:
    """Every available ``AttitudeController`` implementation by name, as factories of the nominal parameters.

    ``"backstepping"`` always; ``"anfis"`` when the ANFIS controller and its trained systems
    are installed.
    """
    from .attitude import BacksteppingAttitude

    loops: dict = {"backstepping": BacksteppingAttitude}
    try:
        from .anfis_controller import AnfisAttitudeController, default_paths
    except ImportError:
        return loops
    if all(path.exists() for path in default_paths()):
        loops["anfis"] = lambda params: AnfisAttitudeController(params)
    return loops
