"""Formation shapes and follower references from the leader's.

A *reference function* maps time t [s] to (position, velocity, acceleration), each NED (3,)
[m, m/s, m/s²]. Followers get theirs from the leader's path in one of two ways:

- **rigid slot** (triangle, custom): leader reference plus a fixed offset, in the world frame
  (the paper's choice) or in the leader's heading frame (x along the heading, y to its right);
- **trail slot** (single-file line): the point of the leader's own path a fixed arc length
  behind the leader, so every follower flies exactly the leader's track, detours included.

Changes of shape are :class:`Blend` objects: a quintic smoothstep λ(t) from one reference
function to another, so position, velocity and acceleration stay continuous (no reference
jumps). :func:`transition_time` lengthens a blend until every velocity component stays within
the limit over the planned future.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from quadcosim.controller.team.path import PathReference, PathSample

Triple = tuple[np.ndarray, np.ndarray, np.ndarray]
RefFn = Callable[[float], Triple]


def triangle_offsets(n_followers: int, spacing: float = 5.0) -> list[np.ndarray]:
    """Offsets (3,) [m] of a V behind the leader: follower k at (−a, ±a, 0), a = spacing·(k//2 + 1).

    Even k to the right (+y in the world frame), odd k to the left: with two followers and
    spacing 5 m, the paper's (−5, +5) and (−5, −5), 10 m apart.
    """
    out = []
    for k in range(n_followers):
        a = spacing * (k // 2 + 1)
        out.append(np.array([-a, a if k % 2 == 0 else -a, 0.0]))
    return out


def line_lags(n_followers: int, spacing: float = 10.0) -> list[float]:
    """Arc-length lags [m] behind the leader of the followers in single file: (k + 1)·spacing."""
    return [(k + 1) * spacing for k in range(n_followers)]


@dataclass(frozen=True)
class Heading:
    """Heading ψ [rad] of a formation frame and its first two derivatives [rad/s, rad/s²]."""

    psi: float = 0.0
    rate: float = 0.0
    accel: float = 0.0


def rigid_slot(leader: Triple, offset: Sequence[float], frame: str = "world", heading: Heading = Heading()) -> Triple:
    """Reference of a follower at a fixed offset from the leader.

    Parameters
    ----------
    leader : (p, v, a)
        Leader reference, NED [m, m/s, m/s²].
    offset : (3,)
        Offset [m]: NED for ``frame = "world"``; (forward, right, down) of the heading frame
        for ``"leader_heading"``.
    frame : {"world", "leader_heading"}
    heading : Heading
        ψ, ψ̇, ψ̈ of the heading frame (ignored in the world frame).

    Returns
    -------
    (p, v, a)
        p = p_L + R(ψ)·o, v = v_L + ψ̇·R'(ψ)·o, a = a_L + ψ̈·R'(ψ)·o − ψ̇²·R(ψ)·o, with R the
        rotation about the down axis (exact: o is constant in the rotating frame).
    """
    p, v, a = leader
    o = np.asarray(offset, dtype=float)
    if frame == "world":
        return p + o, v.copy(), a.copy()
    if frame != "leader_heading":
        raise ValueError(f"frame {frame!r}: allowed 'world', 'leader_heading'")
    c, s = math.cos(heading.psi), math.sin(heading.psi)
    ro = np.array([c * o[0] - s * o[1], s * o[0] + c * o[1], o[2]])
    dro = np.array([-s * o[0] - c * o[1], c * o[0] - s * o[1], 0.0])
    return (p + ro, v + heading.rate * dro,
            a + heading.accel * dro - heading.rate**2 * np.array([ro[0], ro[1], 0.0]))


def trail_slot(path: PathReference, t: float, lag: float) -> Triple:
    """Reference of a follower ``lag`` metres of arc length behind the leader on its path."""
    now: PathSample = path(t)
    back = path.at_arc(now.s - lag, now.s_dot, now.s_ddot)
    return back.position, back.velocity, back.acceleration


def smoothstep5(tau: float) -> tuple[float, float, float]:
    """Quintic smoothstep λ(τ) = 10τ³ − 15τ⁴ + 6τ⁵ on [0, 1] and its first two derivatives in τ."""
    if tau <= 0.0:
        return 0.0, 0.0, 0.0
    if tau >= 1.0:
        return 1.0, 0.0, 0.0
    lam = tau**3 * (10 - 15 * tau + 6 * tau**2)
    d1 = 30 * tau**2 * (1 - tau) ** 2
    d2 = 60 * tau * (1 - tau) * (1 - 2 * tau)
    return lam, d1, d2


class Blend:
    """Smooth transition from reference function ``a`` to ``b`` over [t0, t0 + duration].

    Cartesian blend: p = (1 − λ)·p_a + λ·p_b with λ quintic, differentiated exactly. With
    ``about`` (a reference function, the leader's), the blend is polar about it: the radius
    and the angle of the horizontal offset from ``about`` are interpolated, so the distance to
    that vehicle stays between its start and end values (used for joining the formation, where
    a straight blend could pass close to the leader); velocity and acceleration are the exact
    derivatives of that blend (see :meth:`_polar_triple`).
    """

    def __init__(self, a: RefFn, b: RefFn, t0: float, duration: float, about: RefFn | None = None) -> None:
        if not duration > 0:
            raise ValueError(f"blend duration must be > 0 s, got {duration!r}")
        self.a, self.b, self.t0, self.duration, self.about = a, b, float(t0), float(duration), about

    @property
    def t_end(self) -> float:
        return self.t0 + self.duration

    def __call__(self, t: float) -> Triple:
        tau = (t - self.t0) / self.duration
        if tau >= 1.0:
            return self.b(t)
        if tau <= 0.0:
            return self.a(t)
        if self.about is None:
            lam, d1, d2 = smoothstep5(tau)
            d1 /= self.duration
            d2 /= self.duration**2
            pa, va, aa = self.a(t)
            pb, vb, ab = self.b(t)
            dp = pb - pa
            p = pa + lam * dp
            v = va + lam * (vb - va) + d1 * dp
            a = aa + lam * (ab - aa) + 2 * d1 * (vb - va) + d2 * dp
            return p, v, a
        return self._polar_triple(t, tau)

    def _polar_triple(self, t: float, tau: float) -> Triple:
        """The polar blend and its exact first and second derivatives at ``t``.

        With r = p − p_about (horizontal) for each end: ρ = |r|, ρ̇ = r·ṙ/ρ,
        ρ̈ = (|ṙ|² + r·r̈ − ρ̇²)/ρ, α = atan2(r_y, r_x), α̇ = (r × ṙ)/ρ², α̈ = (r × r̈)/ρ² − 2α̇ρ̇/ρ;
        ρ and α are blended with λ (ρ = ρ_a + λ(ρ_b − ρ_a), differentiated by the product rule)
        and p = p_about + ρ(cos α, sin α), v and a by the chain rule; z is blended linearly.
        """
        lam, d1, d2 = smoothstep5(tau)
        d1 /= self.duration
        d2 /= self.duration**2
        (pax, pay, paz), (vax, vay, vaz), (aax, aay, aaz) = (x.tolist() for x in self.a(t))
        (pbx, pby, pbz), (vbx, vby, vbz), (abx, aby, abz) = (x.tolist() for x in self.b(t))
        (pcx, pcy, _), (vcx, vcy, _), (acx, acy, _) = (x.tolist() for x in self.about(t))  # type: ignore[misc]
        z = paz + lam * (pbz - paz)
        vz = vaz + lam * (vbz - vaz) + d1 * (pbz - paz)
        az = aaz + lam * (abz - aaz) + 2 * d1 * (vbz - vaz) + d2 * (pbz - paz)
        ra, rb = _polar_of(pax - pcx, pay - pcy, vax - vcx, vay - vcy, aax - acx, aay - acy), \
            _polar_of(pbx - pcx, pby - pcy, vbx - vcx, vby - vcy, abx - acx, aby - acy)  # fmt: skip
        if ra is None or rb is None:
            # an end at the centre has no angle: blend that pair of axes straight
            x, y = pax + lam * (pbx - pax), pay + lam * (pby - pay)
            vx = vax + lam * (vbx - vax) + d1 * (pbx - pax)
            vy = vay + lam * (vby - vay) + d1 * (pby - pay)
            ax = aax + lam * (abx - aax) + 2 * d1 * (vbx - vax) + d2 * (pbx - pax)
            ay = aay + lam * (aby - aay) + 2 * d1 * (vby - vay) + d2 * (pby - pay)
            return np.array([x, y, z]), np.array([vx, vy, vz]), np.array([ax, ay, az])
        rho_a, drho_a, ddrho_a, ang_a, dang_a, ddang_a = ra
        rho_b, drho_b, ddrho_b, ang_b, dang_b, ddang_b = rb
        dang = (ang_b - ang_a + math.pi) % (2 * math.pi) - math.pi
        rho = rho_a + lam * (rho_b - rho_a)
        drho = drho_a + lam * (drho_b - drho_a) + d1 * (rho_b - rho_a)
        ddrho = ddrho_a + lam * (ddrho_b - ddrho_a) + 2 * d1 * (drho_b - drho_a) + d2 * (rho_b - rho_a)
        ang = ang_a + lam * dang
        w = dang_a + lam * (dang_b - dang_a) + d1 * dang
        dw = ddang_a + lam * (ddang_b - ddang_a) + 2 * d1 * (dang_b - dang_a) + d2 * dang
        c, s = math.cos(ang), math.sin(ang)
        radial, tangential = ddrho - rho * w * w, 2 * drho * w + rho * dw
        return (np.array([pcx + rho * c, pcy + rho * s, z]),
                np.array([vcx + drho * c - rho * w * s, vcy + drho * s + rho * w * c, vz]),
                np.array([acx + radial * c - tangential * s, acy + radial * s + tangential * c, az]))


def _polar_of(rx: float, ry: float, vx: float, vy: float, ax: float, ay: float) -> tuple[float, ...] | None:
    """(ρ, ρ̇, ρ̈, α, α̇, α̈) of a horizontal offset r with rates ṙ = v, r̈ = a [m, m/s, m/s²];
    None when r is too short to have an angle (< 1 µm)."""
    rho = math.hypot(rx, ry)
    if rho < 1e-6:
        return None
    drho = (rx * vx + ry * vy) / rho
    ddrho = (vx * vx + vy * vy + rx * ax + ry * ay - drho * drho) / rho
    rr = rho * rho
    dang = (rx * vy - ry * vx) / rr
    ddang = (rx * ay - ry * ax) / rr - 2.0 * dang * drho / rho
    return rho, drho, ddrho, math.atan2(ry, rx), dang, ddang


def hold(point: Sequence[float]) -> RefFn:
    """Reference function that holds a fixed point (zero velocity and acceleration)."""
    p = np.asarray(point, dtype=float).reshape(3)
    zero = np.zeros(3)
    return lambda _t: (p.copy(), zero.copy(), zero.copy())


def transition_time(
    make: Callable[[float], RefFn],
    t0: float,
    t_min: float,
    limit: float,
    t_max: float = 120.0,
    samples: int = 60,
) -> float:
    """Shortest blend duration T ≥ t_min whose velocity stays within ``limit`` per axis.

    Parameters
    ----------
    make : callable
        ``make(T)`` returns the blended reference function of duration T.
    t0 : float
        Start of the blend [s].
    t_min, t_max : float
        Search range [s]; T grows by 10 % per try, and t_max is returned if nothing fits.
    limit : float
        Per-axis speed limit [m/s] (the check uses 95 % of it, for the margin of sampling).
    """
    T = float(t_min)
    while T < t_max:
        fn = make(T)
        ts = t0 + np.linspace(0.0, T, samples)
        peak = max(float(np.max(np.abs(fn(float(t))[1]))) for t in ts)
        if peak <= 0.95 * limit:
            return T
        T *= 1.1
    return float(t_max)
