"""Baseline inner loop: Bouabdallah & Siegwart's full-state backstepping attitude controller.

Derivation (roll shown; pitch and yaw are the same with their own model terms). With
x1 = φ, x2 = φ̇ and the reduced model φ̈ = a1·θ̇ψ̇ + a2·θ̇·Ω_r + b1·U2 (:mod:`.backstepping`)::

    z1 = φ_d − φ                    V1 = ½·z1²          ż1 = φ̇_d − x2
    virtual control  x2 = φ̇_d + α1·z1   (makes ż1 = −α1·z1)
    z2 = x2 − φ̇_d − α1·z1           ż1 = −z2 − α1·z1
    V2 = ½(z1² + z2²),  want ż2 = z1 − α2·z2  ⇒  V̇2 = −α1·z1² − α2·z2²

    ż2 = φ̈ − φ̈_d − α1·ż1   ⇒   U2 = (z1 − a1·θ̇ψ̇ − a2·θ̇·Ω_r + φ̈_d − α1(z2 + α1·z1) − α2·z2) / b1

which is Bouabdallah & Siegwart's U2 (2005/2007) with b1 = l/Ixx (U2 is a force pair in N,
τx = l·U2). Pitch: z3 = θ_d − θ, z4 = θ̇ − θ̇_d − α3·z3 and U3 = (z3 − a3·φ̇ψ̇ + a4·φ̇·Ω_r − …)/b2.
Yaw: z5 = ψ_d − ψ (wrapped to ±π), z6 = ψ̇ − ψ̇_d − α5·z5, U4 = (z5 − a5·φ̇θ̇ − …)/b3 in N·m.
The closed loop of each channel is linear in its errors: ż_odd = −α·z_odd − z_even,
ż_even = z_odd − α'·z_even, with characteristic polynomial λ² + (α+α')λ + αα' + 1.

Choices where the printed law leaves something open:

* Rates: x2, x4, x6 are the Euler-angle rates computed from the measured body rates by the
  exact ZYX kinematics (the model of eq. 50 is written in Euler rates).
* Reference accelerations φ̈_d, θ̈_d, ψ̈_d are taken as zero (the outer loop provides angles and
  rates only, as in Bouabdallah's implementation).
* Gyroscopic term: the controller does not measure rotor speeds. It uses an *estimate* Ω̂_r,
  by default the residual speed of the rotor speeds it commanded last (the cascade sets
  :attr:`BacksteppingAttitude.omega_r` after mixing; with a motor lag the real one trails it).
  The term is small (Jr·Ω_r·θ̇/Ixx ≲ 1 rad/s² against ≈ 400 rad/s² of roll authority for the
  OS4), so a stale estimate costs nothing measurable; setting ``gyro_compensation=False``
  drops it as eq. 53 does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from quadcosim.controller.laws.backstepping import ReducedModel, shape_problem, wrap_angle
from quadcosim.controller.laws.kinematics import euler_rates
from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.types import AttitudeLaw, AttitudeReference, VehicleState, law_unless_overridden


@dataclass(frozen=True, slots=True)
class AttitudeGains:
    """Backstepping gains α1…α6 [1/s] (all > 0): (α1, α2) roll, (α3, α4) pitch, (α5, α6) yaw.

    α_odd is the decay rate of the angle error under the virtual rate, α_even that of the rate
    error. Defaults give each roll/pitch channel poles at ≈ −12.0 ± 1 j (critically damped,
    about 8× the outer position loop) and yaw at ≈ −5 ± 1 j.
    """

    alpha1: float = 12.0
    alpha2: float = 12.0
    alpha3: float = 12.0
    alpha4: float = 12.0
    alpha5: float = 5.0
    alpha6: float = 5.0

    def __post_init__(self) -> None:
        for name in ("alpha1", "alpha2", "alpha3", "alpha4", "alpha5", "alpha6"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"AttitudeGains.{name} must be finite and > 0 [1/s], got {value!r}")


def attitude_errors(
    state: VehicleState, ref: AttitudeReference, gains: AttitudeGains
) -> tuple[float, float, float, float, float, float]:
    """Bouabdallah's tracking errors (z1 … z6) [rad, rad/s] for a state and an attitude reference."""
    phi, theta, psi = state.euler.tolist()
    p, q, r = state.rates.tolist()
    phi_d, theta_d, psi_d = ref.euler.tolist()
    dphi_d, dtheta_d, dpsi_d = ref.euler_rates.tolist()
    dphi, dtheta, dpsi = euler_rates(phi, theta, p, q, r)
    z1 = phi_d - phi
    z3 = theta_d - theta
    z5 = wrap_angle(psi_d - psi)
    return (
        z1,
        dphi - dphi_d - gains.alpha1 * z1,
        z3,
        dtheta - dtheta_d - gains.alpha3 * z3,
        z5,
        dpsi - dpsi_d - gains.alpha5 * z5,
    )


def attitude_lyapunov(z: tuple[float, ...]) -> float:
    """The design's Lyapunov function V = ½·Σ z_i² of the six attitude errors."""
    return 0.5 * sum(zi * zi for zi in z)


class BacksteppingAttitude:
    """Full-state backstepping attitude controller (implements ``AttitudeController``).

    Parameters
    ----------
    params : NominalParams
        The controller's nominal vehicle (inertia, arm, Jr).
    gains : AttitudeGains, optional
    gyro_compensation : bool
        Compensate the gyroscopic term with the estimate :attr:`omega_r` (default True).

    Attributes
    ----------
    omega_r : float
        Estimate of the residual rotor speed Ω_r = Ω2 + Ω4 − Ω1 − Ω3 [rad/s] used for the
        gyroscopic term; the cascade sets it from the last commanded rotor speeds.
    """

    def __init__(
        self, params: NominalParams, gains: AttitudeGains | None = None, gyro_compensation: bool = True
    ) -> None:
        self.params = params
        self.gains = gains if gains is not None else AttitudeGains()
        self.model = ReducedModel.from_params(params)
        self.gyro_compensation = bool(gyro_compensation)
        self.omega_r = 0.0

    def reset(self) -> None:
        """Forget the gyroscopic estimate (the law itself has no memory)."""
        self.omega_r = 0.0

    def __call__(self, state: VehicleState, ref: AttitudeReference, dt: float) -> tuple[float, float, float]:
        """Return (U2 [N], U3 [N], U4 [N·m]) for the state and desired attitude.

        ``dt`` [s] is unused (the law is static) but checked, as for every inner loop.
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError(f"dt must be a finite time step > 0 [s], got {dt!r}")
        try:
            phi, theta, psi = state.euler.tolist()
            p, q, r = state.rates.tolist()
            phi_d, theta_d, psi_d = ref.euler.tolist()
            dphi_d, dtheta_d, dpsi_d = ref.euler_rates.tolist()
            state_ok = math.isfinite(phi + theta + psi + p + q + r)
            ref_ok = math.isfinite(phi_d + theta_d + psi_d + dphi_d + dtheta_d + dpsi_d)
        except (ValueError, TypeError, AttributeError):
            raise ValueError(shape_problem(state=state, attitude_ref=ref)) from None
        if not state_ok:
            state.check_finite()
        if not ref_ok:
            raise ValueError(f"AttitudeReference is not finite: euler={ref.euler!r}, euler_rates={ref.euler_rates!r}")
        return self.law(phi, theta, psi, p, q, r, phi_d, theta_d, psi_d, dphi_d, dtheta_d, dpsi_d)

    def float_law(self) -> AttitudeLaw | None:
        """:meth:`law` for the cascade's fast path (see :func:`~.types.law_unless_overridden`)."""
        return law_unless_overridden(self, BacksteppingAttitude)

    def law(
        self,
        phi: float, theta: float, psi: float,
        p: float, q: float, r: float,
        phi_d: float, theta_d: float, psi_d: float,
        dphi_d: float, dtheta_d: float, dpsi_d: float,
    ) -> tuple[float, float, float]:  # fmt: skip
        """The law on plain floats (rad, rad/s): (U2 [N], U3 [N], U4 [N·m]). No checks."""
        g = self.gains
        mdl = self.model
        om = self.omega_r if self.gyro_compensation else 0.0
        dphi, dtheta, dpsi = euler_rates(phi, theta, p, q, r)
        z1 = phi_d - phi
        z2 = dphi - dphi_d - g.alpha1 * z1
        z3 = theta_d - theta
        z4 = dtheta - dtheta_d - g.alpha3 * z3
        z5 = wrap_angle(psi_d - psi)
        z6 = dpsi - dpsi_d - g.alpha5 * z5
        u2 = (z1 - mdl.a1 * dtheta * dpsi - mdl.a2 * dtheta * om - g.alpha1 * (z2 + g.alpha1 * z1) - g.alpha2 * z2) / mdl.b1
        u3 = (z3 - mdl.a3 * dphi * dpsi + mdl.a4 * dphi * om - g.alpha3 * (z4 + g.alpha3 * z3) - g.alpha4 * z4) / mdl.b2
        u4 = (z5 - mdl.a5 * dphi * dtheta - g.alpha5 * (z6 + g.alpha5 * z5) - g.alpha6 * z6) / mdl.b3
        return u2, u3, u4
