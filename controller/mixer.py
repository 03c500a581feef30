"""Mixer: the four virtual controls U1…U4 to rotor speeds Ω1…Ω4, and back.

Plus layout of DESIGN.md (rotor 1 front, 2 right, 3 rear, 4 left; 1 and 3 clockwise seen from
above)::

    U1 = b(w1 + w2 + w3 + w4)    U2 = b(w4 − w2)    U3 = b(w1 − w3)    U4 = d(w2 + w4 − w1 − w3)

with w_j = Ω_j². With S = U1/b, R = U2/b, P = U3/b, Y = U4/d the inverse is::

    w1 = (S − Y)/4 + P/2     w3 = (S − Y)/4 − P/2
    w2 = (S + Y)/4 − R/2     w4 = (S + Y)/4 + R/2

Saturation, 0 ≤ w_j ≤ W = Ω_max², with priority thrust, then roll and pitch, then yaw:

1. Thrust: S is clamped to [0, 4W].
2. Yaw moves the sums of the two rotor pairs against each other; for given S, R, P the yaw
   values that keep all four w_j in [0, W] form the interval
   I(R, P) = [max(S − 4W + 2|P|, 2|R| − S), min(S − 2|P|, 4W − S − 2|R|)].
   If I is not empty, R and P are kept exactly and Y is the request clamped to I (so yaw alone
   gives way, even to a yaw of the other sign if roll/pitch need it).
3. If I is empty, no yaw can make the requested roll and pitch fit. In the plus layout roll acts
   only on the pair (2, 4) and pitch only on (1, 3), so at Y = 0 each fits iff
   |R|/2 ≤ min(S/4, W − S/4) (same for P): each is clamped to that margin, keeping its sign,
   which makes I contain 0, and Y is clamped to the new I.

The result is exact whenever nothing clips; every clip is reported in :class:`MixerOutput`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .params import NominalParams
from .types import Commands


@dataclass(frozen=True, slots=True)
class MixerOutput:
    """Rotor speed commands and what the saturation changed.

    Attributes
    ----------
    omega : ndarray (4,)
        Rotor speeds Ω1…Ω4 [rad/s], each in [0, omega_max].
    achieved : Commands
        The (U1, U2, U3 [N], U4 [N·m]) these speeds produce (equal to the request if no flag).
    thrust_clipped, roll_clipped, pitch_clipped, yaw_clipped : bool
        Which requested control did not fit.
    """

    omega: np.ndarray
    achieved: Commands
    thrust_clipped: bool
    roll_clipped: bool
    pitch_clipped: bool
    yaw_clipped: bool

    @property
    def any_clipped(self) -> bool:
        return self.thrust_clipped or self.roll_clipped or self.pitch_clipped or self.yaw_clipped


def _clamp(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


def mix(u1: float, u2: float, u3: float, u4: float, params: NominalParams) -> MixerOutput:
    """Rotor speeds for the controls U1, U2, U3 [N] and U4 [N·m] (see module docstring).

    Raises
    ------
    ValueError
        If a control is not finite (names it).
    """
    if not math.isfinite(u1 + u2 + u3 + u4):
        for name, value in (("U1", u1), ("U2", u2), ("U3", u3), ("U4", u4)):
            if not math.isfinite(value):
                raise ValueError(f"mixer input {name} is not finite: {value!r}")
    b, d = params.b, params.d
    w_max = params.omega_max * params.omega_max
    s_req, r_req, p_req, y_req = u1 / b, u2 / b, u3 / b, u4 / d

    s = _clamp(s_req, 0.0, 4.0 * w_max)
    r, p = r_req, p_req
    y_low = max(s - 4.0 * w_max + 2.0 * abs(p), 2.0 * abs(r) - s)
    y_high = min(s - 2.0 * abs(p), 4.0 * w_max - s - 2.0 * abs(r))
    if y_low > y_high:
        margin = 2.0 * min(0.25 * s, w_max - 0.25 * s)  # largest |R|, |P| at Y = 0
        r = _clamp(r_req, -margin, margin)
        p = _clamp(p_req, -margin, margin)
        y_low = max(s - 4.0 * w_max + 2.0 * abs(p), 2.0 * abs(r) - s)
        y_high = min(s - 2.0 * abs(p), 4.0 * w_max - s - 2.0 * abs(r))
    y = _clamp(y_req, y_low, y_high)

    w1 = 0.25 * (s - y) + 0.5 * p
    w3 = 0.25 * (s - y) - 0.5 * p
    w2 = 0.25 * (s + y) - 0.5 * r
    w4 = 0.25 * (s + y) + 0.5 * r
    # Rounding can leave −1e-12 or W + 1e-9; the clamp only removes that.
    omega = np.array(
        (
            math.sqrt(_clamp(w1, 0.0, w_max)),
            math.sqrt(_clamp(w2, 0.0, w_max)),
            math.sqrt(_clamp(w3, 0.0, w_max)),
            math.sqrt(_clamp(w4, 0.0, w_max)),
        )
    )
    return MixerOutput(
        omega=omega,
        achieved=Commands(b * s, b * r, b * p, d * y),
        thrust_clipped=s != s_req,
        roll_clipped=r != r_req,
        pitch_clipped=p != p_req,
        yaw_clipped=y != y_req,
    )


def forward(omega: np.ndarray | tuple[float, ...], params: NominalParams) -> Commands:
    """The controls (U1, U2, U3 [N], U4 [N·m]) that rotor speeds Ω1…Ω4 [rad/s] produce (DESIGN.md mixer)."""
    w = np.asarray(omega, dtype=float)
    if w.shape != (4,):
        raise ValueError(f"omega must have shape (4,) (rotor speeds Ω1..Ω4 in rad/s), got shape {w.shape}")
    w1, w2, w3, w4 = (w * w).tolist()
    b, d = params.b, params.d
    return Commands(b * (w1 + w2 + w3 + w4), b * (w4 - w2), b * (w1 - w3), d * (w2 + w4 - w1 - w3))


def residual_speed(omega: np.ndarray | tuple[float, ...]) -> float:
    """Ω_r = Ω2 + Ω4 − Ω1 − Ω3 [rad/s], the gyroscopic residual rotor speed."""
    w1, w2, w3, w4 = (float(x) for x in omega)
    return w2 + w4 - w1 - w3
