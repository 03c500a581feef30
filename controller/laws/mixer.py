"""Mixer: the four virtual controls U1…U4 to rotor speeds Ω1…Ω4, and back.

Plus layout of DESIGN.md (rotor 1 front, 2 right, 3 rear, 4 left; 1 and 3 clockwise seen from
above)::

    U1 = b(w1 + w2 + w3 + w4)    U2 = b(w4 − w2)    U3 = b(w1 − w3)    U4 = d(w2 + w4 − w1 − w3)

with w_j = Ω_j². With S = U1/b, R = U2/b, P = U3/b, Y = U4/d the inverse is::

    w1 = (S − Y)/4 + P/2     w3 = (S − Y)/4 − P/2
    w2 = (S + Y)/4 − R/2     w4 = (S + Y)/4 + R/2

PX4 quad-X layout (the plant's ``layout = 1``): rotor 1 front-right and 2 rear-left spin
counter-clockwise seen from above, 3 front-left and 4 rear-right clockwise, each at (±l/√2, ±l/√2)
in body FRD. The controls keep their meaning (τx = l·U2, τy = l·U3, τz = U4), so every control
law works unchanged with either layout. From τ = Σ r_j × (−b·w_j·e_z) and the drag torques::

    U1 = b(w1 + w2 + w3 + w4)               U2 = (b/√2)(w2 + w3 − w1 − w4)
    U3 = (b/√2)(w1 + w3 − w2 − w4)          U4 = d(w1 + w2 − w3 − w4)

and with R' = √2·U2/b, P' = √2·U3/b::

    w1 = (S − R' + P' + Y)/4    w2 = (S + R' − P' + Y)/4
    w3 = (S + R' + P' − Y)/4    w4 = (S − R' − P' − Y)/4

Either layout writes w_j = c_j + e_j·Y/4 with c_j = S/4 + m_j (m_j the roll/pitch part) and
e_j = ±1 the rotor's yaw sign (+1 for counter-clockwise rotors).

Saturation, 0 ≤ w_j ≤ W = Ω_max², with priority thrust, then roll and pitch, then yaw:

1. Thrust: S is clamped to [0, 4W].
2. Yaw moves the rotor means against each other; for given S and roll/pitch the yaw values that
   keep all four w_j in [0, W] form an interval I (the intersection of the four rotors' ranges
   [−4c_j, 4(W − c_j)] for e_j = +1 and [4(c_j − W), 4c_j] for e_j = −1; in the plus layout
   I(R, P) = [max(S − 4W + 2|P|, 2|R| − S), min(S − 2|P|, 4W − S − 2|R|)]).
   If I is not empty, roll and pitch are kept exactly and Y is the request clamped to I (so yaw
   alone gives way, even to a yaw of the other sign if roll/pitch need it).
3. If I is empty, no yaw can make the requested roll and pitch fit. Roll and pitch are scaled
   by the one factor k < 1 that is the largest for which some yaw fits (this keeps the direction
   of the requested moment, i.e. the axis the vehicle tilts about), and Y is clamped to the
   (single-point) I of the scaled moments. The largest k is found exactly: I(k) is not empty iff
   every lower bound of a rotor is ≤ every upper bound of another, each a linear condition on k.
   This joins step 2 continuously: the moments achieved never drop as a request grows.

The result is exact whenever nothing clips; every clip is reported in :class:`MixerOutput`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from quadcosim.controller.laws.params import NominalParams
from quadcosim.controller.laws.types import Commands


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


#: per layout and rotor: yaw sign e_j (+1 counter-clockwise seen from above: faster yaws right)
_YAW_SIGN = {"plus": (-1.0, 1.0, -1.0, 1.0), "quad_x": (1.0, 1.0, -1.0, -1.0)}


def _roll_pitch_parts(layout: str, r: float, p: float) -> tuple[float, float, float, float]:
    """m_j of each rotor for roll and pitch in the layout's own units (R, P or R', P')."""
    if layout == "plus":
        return 0.5 * p, -0.5 * r, -0.5 * p, 0.5 * r
    return 0.25 * (p - r), 0.25 * (r - p), 0.25 * (r + p), -0.25 * (r + p)


def _yaw_bounds(c: tuple[float, ...], e: tuple[float, ...], w_max: float) -> tuple[list[float], list[float]]:
    """Per rotor, the lower and upper bounds on Y that keep c_j + e_j·Y/4 in [0, W]."""
    lows, highs = [], []
    for cj, ej in zip(c, e):
        if ej > 0.0:
            lows.append(-4.0 * cj)
            highs.append(4.0 * (w_max - cj))
        else:
            lows.append(4.0 * (cj - w_max))
            highs.append(4.0 * cj)
    return lows, highs


def _largest_scale(s: float, r: float, p: float, layout: str, w_max: float) -> float:
    """Largest k in [0, 1] for which the moments (k·r, k·p) fit with some yaw at thrust s."""
    e = _YAW_SIGN[layout]
    m = _roll_pitch_parts(layout, r, p)
    lo0, hi0 = _yaw_bounds([0.25 * s] * 4, e, w_max)
    lo1, hi1 = _yaw_bounds([0.25 * s + mj for mj in m], e, w_max)
    k = 1.0
    for i in range(4):
        for j in range(4):
            alpha = lo0[i] - hi0[j]  # <= 0: at k = 0 every rotor sits at S/4 in [0, W]
            beta = (lo1[i] - hi1[j]) - alpha
            if alpha + beta > 0.0 and beta > 0.0:
                k = min(k, max(0.0, -alpha / beta))
    return k


def _mix(u1: float, u2: float, u3: float, u4: float, params: NominalParams, layout: str) -> MixerOutput:
    if not math.isfinite(u1 + u2 + u3 + u4):
        for name, value in (("U1", u1), ("U2", u2), ("U3", u3), ("U4", u4)):
            if not math.isfinite(value):
                raise ValueError(f"mixer input {name} is not finite: {value!r}")
    b, d = params.b, params.d
    w_max = params.omega_max * params.omega_max
    per_moment = b if layout == "plus" else b / math.sqrt(2.0)  # U2 = per_moment · R
    s_req, r_req, p_req, y_req = u1 / b, u2 / per_moment, u3 / per_moment, u4 / d
    e = _YAW_SIGN[layout]

    s = _clamp(s_req, 0.0, 4.0 * w_max)
    r, p = r_req, p_req
    c = [0.25 * s + mj for mj in _roll_pitch_parts(layout, r, p)]
    lows, highs = _yaw_bounds(c, e, w_max)
    if max(lows) > min(highs):
        k = _largest_scale(s, r_req, p_req, layout, w_max)
        r, p = k * r_req, k * p_req
        c = [0.25 * s + mj for mj in _roll_pitch_parts(layout, r, p)]
        lows, highs = _yaw_bounds(c, e, w_max)
    y_low, y_high = max(lows), min(highs)
    # at the largest scale I is one point, which rounding may invert by an ulp
    y = _clamp(y_req, y_low, y_high) if y_low <= y_high else 0.5 * (y_low + y_high)

    # Rounding can leave −1e-12 or W + 1e-9; the clamp only removes that.
    omega = np.array([math.sqrt(_clamp(cj + 0.25 * ej * y, 0.0, w_max)) for cj, ej in zip(c, e)])
    return MixerOutput(
        omega=omega,
        achieved=Commands(b * s, per_moment * r, per_moment * p, d * y),
        thrust_clipped=s != s_req,
        roll_clipped=r != r_req,
        pitch_clipped=p != p_req,
        yaw_clipped=y != y_req,
    )


def mix_plus_values(
    u1: float, u2: float, u3: float, u4: float, params: NominalParams
) -> tuple[float, float, float, float, bool, bool, bool, bool]:
    """:func:`mix` on plain floats: (Ω1…Ω4 [rad/s], thrust, roll, pitch, yaw clipped).

    The same operations in the same order as :func:`mix`, so the same bits, without its output
    objects; the rare case where roll and pitch must be scaled is left to :func:`mix`. The
    controls must be finite (not checked).
    """
    b, d = params.b, params.d
    w_max = params.omega_max * params.omega_max
    s_req, r_req, p_req, y_req = u1 / b, u2 / b, u3 / b, u4 / d
    top = 4.0 * w_max
    s = 0.0 if s_req < 0.0 else top if s_req > top else s_req
    q = 0.25 * s
    c1, c2, c3, c4 = q + 0.5 * p_req, q + -0.5 * r_req, q + -0.5 * p_req, q + 0.5 * r_req
    # yaw signs (−1, +1, −1, +1): bounds 4(c − W) ≤ Y ≤ 4c and −4c ≤ Y ≤ 4(W − c)
    y_low = max(4.0 * (c1 - w_max), -4.0 * c2, 4.0 * (c3 - w_max), -4.0 * c4)
    y_high = min(4.0 * c1, 4.0 * (w_max - c2), 4.0 * c3, 4.0 * (w_max - c4))
    if y_low > y_high:
        out = _mix(u1, u2, u3, u4, params, "plus")
        w1, w2, w3, w4 = out.omega.tolist()
        return w1, w2, w3, w4, out.thrust_clipped, out.roll_clipped, out.pitch_clipped, out.yaw_clipped
    y = y_low if y_req < y_low else y_high if y_req > y_high else y_req
    qy = 0.25 * y
    ny = 0.25 * -1.0 * y
    v1, v2, v3, v4 = c1 + ny, c2 + qy, c3 + ny, c4 + qy
    sqrt = math.sqrt
    return (
        sqrt(0.0 if v1 < 0.0 else w_max if v1 > w_max else v1),
        sqrt(0.0 if v2 < 0.0 else w_max if v2 > w_max else v2),
        sqrt(0.0 if v3 < 0.0 else w_max if v3 > w_max else v3),
        sqrt(0.0 if v4 < 0.0 else w_max if v4 > w_max else v4),
        s != s_req, False, False, y != y_req,
    )


def mix(u1: float, u2: float, u3: float, u4: float, params: NominalParams) -> MixerOutput:
    """Rotor speeds of the plus layout for the controls U1, U2, U3 [N] and U4 [N·m] (see module docstring).

    Raises
    ------
    ValueError
        If a control is not finite (names it).
    """
    return _mix(u1, u2, u3, u4, params, "plus")


def mix_quad_x(u1: float, u2: float, u3: float, u4: float, params: NominalParams) -> MixerOutput:
    """Rotor speeds of the PX4 quad-X layout (plant ``layout = 1``) for U1, U2, U3 [N], U4 [N·m].

    The controls mean what they mean for :func:`mix` (τx = l·U2, τy = l·U3, τz = U4); the
    saturation priority is the same (module docstring).

    Raises
    ------
    ValueError
        If a control is not finite (names it).
    """
    return _mix(u1, u2, u3, u4, params, "quad_x")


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


def forward_quad_x(omega: np.ndarray | tuple[float, ...], params: NominalParams) -> Commands:
    """The controls (U1, U2, U3 [N], U4 [N·m]) that rotor speeds Ω1…Ω4 [rad/s] produce in the PX4 quad-X layout."""
    w = np.asarray(omega, dtype=float)
    if w.shape != (4,):
        raise ValueError(f"omega must have shape (4,) (rotor speeds Ω1..Ω4 in rad/s), got shape {w.shape}")
    w1, w2, w3, w4 = (w * w).tolist()
    b, d = params.b, params.d
    k = b / math.sqrt(2.0)
    return Commands(b * (w1 + w2 + w3 + w4), k * (w2 + w3 - w1 - w4), k * (w1 + w3 - w2 - w4), d * (w1 + w2 - w3 - w4))


def residual_speed_quad_x(omega: np.ndarray | tuple[float, ...]) -> float:
    """Ω_r = Ω1 + Ω2 − Ω3 − Ω4 [rad/s] of the PX4 quad-X layout (counter-clockwise minus clockwise rotors).

    The rotors' angular momentum is −Jr·Ω_r·e_z as in the plus layout, so the attitude law's
    gyroscopic term takes this value unchanged.
    """
    w1, w2, w3, w4 = (float(x) for x in omega)
    return w1 + w2 - w3 - w4
