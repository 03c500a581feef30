"""The controller's own nominal vehicle parameters.

The autopilot never reads the plant; it holds nominal values, by default read from the same
vehicle definition as the plant (a scenario may perturb the plant's to study robustness).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields


@dataclass(frozen=True, slots=True)
class NominalParams:
    """Nominal rigid-body and rotor parameters, SI.

    Attributes
    ----------
    m : mass [kg]
    Ixx, Iyy, Izz : principal moments of inertia, body FRD [kg·m²]
    l : arm length, centre to rotor axis [m]
    b : thrust coefficient, T = b·Ω² [N·s²]
    d : drag-torque coefficient, Q = d·Ω² [N·m·s²]
    Jr : rotor inertia about its axis [kg·m²]
    g : gravitational acceleration [m/s²]
    omega_max : rotor speed limit [rad/s]
    """

    m: float = 0.53
    Ixx: float = 6.228e-3
    Iyy: float = 6.228e-3
    Izz: float = 1.121e-2
    l: float = 0.232
    b: float = 3.13e-5
    d: float = 7.5e-7
    Jr: float = 6.01e-5
    g: float = 9.81
    omega_max: float = 600.0

    @classmethod
    def from_mapping(cls, values: Mapping[str, float]) -> "NominalParams":
        """Take the fields of this class from a vehicle definition (FMU parameter names); others are ignored."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: float(v) for k, v in values.items() if k in names})

    @property
    def hover_omega(self) -> float:
        """Rotor speed at hover, sqrt(m·g / 4b) [rad/s]."""
        return (self.m * self.g / (4.0 * self.b)) ** 0.5
