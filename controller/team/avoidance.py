"""Obstacle avoidance laws: stationary rectangles (circumscribed-circle bypass) and moving UAVs.

Stationary obstacles (the paper's section 4, eqs. 42–46)
--------------------------------------------------------
A rectangle x_min..x_max, y_min..y_max [m] is replaced by its circumscribed circle, centre
(eqs. 42, 43) x_c = (x_min + x_max)/2, y_c = (y_min + y_max)/2 and radius (eq. 44)
R_c = ½·√((x_max − x_min)² + (y_max − y_min)²). It is detected when it enters the leader's
safety zone (distance from the leader to the rectangle ≤ the safety radius, 20 m).

The paper maps the path point by point, X_n = X_c + (X − X_c)·R_c/δ_d (eqs. 45, 46). As printed
this is wrong: for δ_d > R_c it pulls the path *towards* the centre, and a radial projection
fails for a path through the centre (every point there maps to one spot). What the text
describes, and what :func:`bypass_primitives` builds, is a detour on a circle of radius
R = R_c + δ_d about the centre, joined to the path tangentially: an entry fillet of radius r
(tangent to the path and externally tangent to the circle), an arc of the circle — a half
circle in the limit r → 0 — and a mirror-image exit fillet back onto the path. Velocity is
continuous everywhere; the minimum distance of the detour from the centre is exactly R, reached
on the circle (the fillets touch it from outside, and the straight parts stay farther).

Side rule (``side_rule = "away"``): pass on the side of the path away from the centre, which
is the shorter detour; when the path runs through the centre (lateral offset below 1 mm) take
``tie_side`` (default right, as two aircraft meeting head-on both turn right). ``"left"`` or
``"right"`` force a side.

Moving obstacles
----------------
They are seen only through time-stamped position reports. :class:`ObstacleTrack` estimates
each one's velocity by a least-squares line fit over a short window of reports.
:func:`evasion_offset` then chooses a lateral offset w [m] of the whole team (along the right
normal of the leader's path): with constant-velocity prediction over a horizon H, the smallest
|w| (keeping the side already taken) for which the closest point of approach of every member
to every obstacle within [0, H] is at least protected distance + margin. The planner moves the
team's offset towards w smoothly (rate- and acceleration-limited, so references stay C¹).

Guarantee (checked in tests on a kinematic team that tracks its references perfectly). Let
D = protected distance + margin, and assume the obstacle keeps a constant velocity and its
track is within ``margin`` of the truth. Suppose a conflict is first predicted at t_c (closest
approach within the horizon H), the chosen offset is w*, and the offset filter needs t_r to
settle on it (about |w*|/rate + 2/gain + rate/accel: 20.5 s for the 16.5 m that the paper's
triangle needs against an obstacle on its path). If every member is then farther than
D + v_c·t_r from the obstacle (v_c the closing speed), no member comes within the protected
distance: until t_c + t_r by that range bound, and afterwards because w* clears the predicted
closest approach. A conflict with closing speed v_c is first seen at a range of about v_c·H,
so the condition holds whenever H > t_r + D/v_c (H = 40 s covers the paper's encounters).
Shifting all members by one vector leaves the distances between members unchanged, so the
formation's own spacing (validated ≥ member_distance) is kept. Nothing is guaranteed against
an obstacle that manoeuvres by more than ``margin`` within t_r.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from quadcosim.controller.team.path import Arc, Line, Primitive, right_normal


# ---------------------------------------------------------------------------------------------
# Stationary obstacles
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Circle:
    """Circle in the horizontal plane: centre (x, y) [m] and radius [m]."""

    center: tuple[float, float]
    radius: float


def circumscribed_circle(x_min: float, x_max: float, y_min: float, y_max: float) -> Circle:
    """The rectangle's circumscribed circle (the paper's eqs. 42–44), NED [m]."""
    xc = 0.5 * (x_min + x_max)
    yc = 0.5 * (y_min + y_max)
    rc = 0.5 * math.hypot(x_max - x_min, y_max - y_min)
    return Circle((xc, yc), rc)


def distance_to_rectangle(point: Sequence[float], x_min: float, x_max: float, y_min: float, y_max: float) -> float:
    """Horizontal distance [m] from a point (x, y, …) to the rectangle (0 inside)."""
    dx = max(x_min - point[0], 0.0, point[0] - x_max)
    dy = max(y_min - point[1], 0.0, point[1] - y_max)
    return math.hypot(dx, dy)


def choose_side(lateral: float, side_rule: str = "away", tie_side: str = "right", tol: float = 1e-3) -> int:
    """Bypass side σ: +1 right, −1 left (seen along the path).

    Parameters
    ----------
    lateral : float
        Signed offset of the obstacle's centre from the path [m], positive to the right.
    side_rule : {"away", "left", "right"}
        ``away``: the side opposite the centre; ``left``/``right``: that side.
    tie_side : {"left", "right"}
        With ``away``, the side when |lateral| < tol (path through the centre).
    """
    if side_rule == "right":
        return 1
    if side_rule == "left":
        return -1
    if side_rule != "away":
        raise ValueError(f"side_rule {side_rule!r}: allowed 'away', 'left', 'right'")
    if abs(lateral) < tol:
        if tie_side not in ("left", "right"):
            raise ValueError(f"tie_side {tie_side!r}: allowed 'left', 'right'")
        return 1 if tie_side == "right" else -1
    return -1 if lateral > 0 else 1


@dataclass(frozen=True)
class Bypass:
    """A planned detour along a straight stretch of path.

    Attributes
    ----------
    primitives : list of Line/Arc
        From the current point to the point where the path is rejoined.
    entry_u, exit_u : float
        Along-path distances [m] from the current point to where the detour leaves and
        rejoins the original straight line.
    side : int
        +1 right, −1 left.
    radius : float
        R = R_c + δ_d [m].
    circle : Circle
        The obstacle's circumscribed circle.
    fillet : float
        Radius of the joining fillets [m].
    """

    primitives: tuple[Primitive, ...]
    entry_u: float
    exit_u: float
    side: int
    radius: float
    circle: Circle
    fillet: float

    @property
    def length(self) -> float:
        return float(sum(p.length for p in self.primitives))


def _angle(v: np.ndarray) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def _sweep(a_from: float, a_to: float, sign: int) -> float:
    """Signed sweep from angle a_from to a_to going in direction sign (+ or −), in (0, 2π)·sign."""
    d = (a_to - a_from) % (2 * math.pi)
    if sign < 0:
        d = d - 2 * math.pi if d > 0 else d
    return d


def bypass_primitives(
    start: Sequence[float],
    tangent: Sequence[float],
    circle: Circle,
    safety_distance: float,
    fillet: float,
    side: int,
) -> Bypass:
    """The detour around ``circle`` enlarged by δ_d, from ``start`` on a straight path along ``tangent``.

    Parameters
    ----------
    start : (x, y)
        Current point on the path [m]; the path runs straight from here along ``tangent``.
    tangent : (x, y)
        Unit direction of the path.
    circle : Circle
        The obstacle's circumscribed circle (R_c).
    safety_distance : float
        δ_d [m]; the detour keeps R = R_c + δ_d from the centre.
    fillet : float
        Radius r of the joining arcs [m]; reduced if the entry would lie behind ``start``.
    side : int
        +1 right, −1 left (see :func:`choose_side`).

    Returns
    -------
    Bypass
        Primitives: straight run-in, entry fillet, arc of radius R, exit fillet. The path is
        rejoined at ``start + exit_u·tangent``.

    Raises
    ------
    ValueError
        If the centre is behind ``start`` or too close to fit an entry fillet.
    """
    p0 = np.asarray(start, dtype=float)[:2]
    t = np.asarray(tangent, dtype=float)[:2]
    t = t / np.linalg.norm(t)
    n = right_normal(t)
    c = np.asarray(circle.center, dtype=float)
    u_c = float((c - p0) @ t)
    lat = float((c - p0) @ n)
    big = circle.radius + safety_distance
    sigma = 1 if side > 0 else -1

    def entry(r: float) -> float:
        q = (big + r) ** 2 - (sigma * r - lat) ** 2
        return math.sqrt(max(q, 0.0))

    r = float(fillet)
    if u_c - entry(r) < 0.0:
        lo, hi = 0.0, r  # largest fillet whose entry is still ahead of the start point
        if u_c - entry(0.0) < 0.0:
            raise ValueError(
                f"obstacle centre {tuple(c)} is {u_c:.2f} m ahead: too close to bypass with R = {big:.2f} m")
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if u_c - entry(mid) >= 0.0 else (lo, mid)
        r = lo
    if r < 1e-3:
        raise ValueError(f"no room for an entry fillet before the obstacle at {tuple(c)}")
    u_f = entry(r)
    q1 = p0 + (u_c - u_f) * t
    q2 = p0 + (u_c + u_f) * t
    f1 = q1 + sigma * r * n
    f2 = q2 + sigma * r * n
    j1 = c + big * (f1 - c) / np.linalg.norm(f1 - c)
    j2 = c + big * (f2 - c) / np.linalg.norm(f2 - c)
    # turning towards the side σ is a sweep of sign σ (right turn = positive, see path.py)
    a1_0, a1_1 = _angle(q1 - f1), _angle(j1 - f1)
    fil1 = Arc((float(f1[0]), float(f1[1])), r, a1_0, _sweep(a1_0, a1_1, sigma))
    b0, b1 = _angle(j1 - c), _angle(j2 - c)
    arc = Arc((float(c[0]), float(c[1])), big, b0, _sweep(b0, b1, -sigma))
    a2_0, a2_1 = _angle(j2 - f2), _angle(q2 - f2)
    fil2 = Arc((float(f2[0]), float(f2[1])), r, a2_0, _sweep(a2_0, a2_1, sigma))
    run_in = Line((float(p0[0]), float(p0[1])), (float(q1[0]), float(q1[1])))
    return Bypass((run_in, fil1, arc, fil2), u_c - u_f, u_c + u_f, sigma, big, circle, r)


# ---------------------------------------------------------------------------------------------
# Moving obstacles
# ---------------------------------------------------------------------------------------------


class ObstacleTrack:
    """Position reports of one moving obstacle and its estimated velocity.

    Velocity is the slope of a least-squares line through the reports of the last ``window``
    seconds (at least two reports); with one report it is zero. Reports with a time not after
    the last one are ignored (repeats of the same broadcast).

    Parameters
    ----------
    window : float
        Length of the fit window [s] (0.5 s = 5 reports at the 10 Hz broadcast rate).
    """

    def __init__(self, window: float = 0.5) -> None:
        if not window > 0:
            raise ValueError(f"window must be > 0 s, got {window!r}")
        self.window = float(window)
        self._t: deque[float] = deque()
        self._p: deque[np.ndarray] = deque()
        self.rejected = 0

    def add(self, t: float, position: Sequence[float]) -> bool:
        """Add a report at time t [s] of position NED (3,) [m]; returns False if ignored."""
        try:
            p = np.asarray(position, dtype=float).reshape(3)
            t = float(t)
        except (TypeError, ValueError):
            self.rejected += 1
            return False
        if not (math.isfinite(t) and np.all(np.isfinite(p))):
            self.rejected += 1
            return False
        if self._t and t <= self._t[-1]:
            return False
        self._t.append(float(t))
        self._p.append(p)
        while len(self._t) > 2 and self._t[-1] - self._t[0] > self.window + 1e-9:
            self._t.popleft()
            self._p.popleft()
        return True

    @property
    def empty(self) -> bool:
        return not self._t

    @property
    def last_time(self) -> float:
        return self._t[-1]

    def velocity(self) -> np.ndarray:
        """Estimated velocity NED (3,) [m/s]."""
        if len(self._t) < 2:
            return np.zeros(3)
        t = np.asarray(self._t)
        p = np.asarray(self._p)
        tc = t - t.mean()
        return (tc @ (p - p.mean(axis=0))) / float(tc @ tc)

    def predict(self, t: float) -> np.ndarray:
        """Position NED (3,) [m] extrapolated to time t with the estimated velocity."""
        if self.empty:
            raise ValueError("no reports yet")
        t_arr = np.asarray(self._t)
        p = np.asarray(self._p)
        v = self.velocity()
        # the fitted line's value at the newest report, then forward
        p_fit = p.mean(axis=0) + v * (t_arr[-1] - t_arr.mean()) if len(t_arr) > 1 else p[-1]
        return p_fit + v * (t - t_arr[-1])


def cpa_distance(rel_pos: np.ndarray, rel_vel: np.ndarray, horizon: float) -> np.ndarray:
    """Closest distance within [0, horizon] of relative motion r(τ) = rel_pos + rel_vel·τ.

    Broadcasts over leading axes; the last axis is the vector (length 2 or 3).
    """
    vv = np.sum(rel_vel * rel_vel, axis=-1)
    tau = np.where(vv > 1e-12, -np.sum(rel_pos * rel_vel, axis=-1) / np.maximum(vv, 1e-12), 0.0)
    tau = np.clip(tau, 0.0, horizon)
    return np.linalg.norm(rel_pos + rel_vel * tau[..., None], axis=-1)


def evasion_offset(
    members_pos: np.ndarray,
    members_vel: np.ndarray,
    obstacles_pos: np.ndarray,
    obstacles_vel: np.ndarray,
    normal: np.ndarray,
    current: float,
    clearance: float,
    horizon: float,
    max_offset: float,
    tie_side: str = "right",
    step: float = 0.25,
) -> float:
    """Lateral team offset w [m] along ``normal`` that clears every predicted conflict.

    Parameters
    ----------
    members_pos, members_vel : (n, 3)
        Team members' nominal (un-offset) reference positions [m] and velocities [m/s], NED.
    obstacles_pos, obstacles_vel : (k, 3)
        Obstacles' estimated positions [m] and velocities [m/s], NED.
    normal : (3,)
        Unit direction of the offset (the right normal of the leader's path).
    current : float
        The offset now [m]; a side once taken is kept while it still works.
    clearance : float
        Required closest-approach distance [m] (protected distance + margin).
    horizon : float
        Prediction horizon [s].
    max_offset : float
        Candidates are searched in [−max_offset, max_offset] [m].
    tie_side : {"left", "right"}
        Preferred side among equally small offsets.
    step : float
        Candidate spacing [m].

    Returns
    -------
    float
        The chosen offset [m]; the one with the largest clearance if none is feasible.
    """
    k = len(obstacles_pos)
    if k == 0:
        return 0.0
    cand = np.arange(-max_offset, max_offset + step / 2, step)
    # (c, n, k, 3): candidate, member, obstacle
    rel_pos = (members_pos[None, :, None, :] + cand[:, None, None, None] * normal[None, None, None, :]
               - obstacles_pos[None, None, :, :])
    rel_vel = np.broadcast_to(members_vel[:, None, :] - obstacles_vel[None, :, :], rel_pos.shape[1:])
    dmin = cpa_distance(rel_pos, rel_vel[None], horizon).min(axis=(1, 2))
    feasible = dmin >= clearance
    if not feasible.any():
        return float(cand[int(np.argmax(dmin))])
    prefer = 1.0 if tie_side == "right" else -1.0
    side_now = math.copysign(1.0, current) if abs(current) > 0.5 else 0.0
    keep = feasible & ((np.sign(cand) == side_now) | (np.abs(cand) < 1e-9)) if side_now else feasible
    pool = keep if keep.any() else feasible
    # smallest |w|, then the preferred side
    score = np.abs(cand) - 1e-6 * prefer * np.sign(cand)
    score = np.where(pool, score, np.inf)
    return float(cand[int(np.argmin(score))])


def _clip(x: float, bound: float) -> float:
    return bound if x > bound else -bound if x < -bound else x


class OffsetFilter:
    """Second-order, rate- and acceleration-limited follower of a target offset [m].

    ẇ_des = clip(gain·(w* − w), ±rate); ẅ = clip((ẇ_des − ẇ)/tau, ±accel). The result has a
    continuous rate and bounded acceleration, so adding w·n̂ keeps references smooth.
    """

    def __init__(self, rate: float, accel: float = 0.5, gain: float = 0.5, tau: float = 0.5) -> None:
        self.rate, self.accel, self.gain, self.tau = float(rate), float(accel), float(gain), float(tau)
        self.w = 0.0
        self.w_dot = 0.0
        self.w_ddot = 0.0

    def step(self, target: float, dt: float) -> tuple[float, float, float]:
        """Advance by dt [s] towards ``target``; return (w [m], ẇ [m/s], ẅ [m/s²])."""
        if dt <= 0:
            return self.w, self.w_dot, self.w_ddot
        err = target - self.w
        # the rate that still stops at the target with the acceleration limit (no overshoot)
        brake = 0.9 * math.sqrt(2.0 * self.accel * abs(err))
        cap = min(self.rate, brake)
        wd_des = _clip(self.gain * err, cap)
        self.w_ddot = _clip((wd_des - self.w_dot) / self.tau, self.accel)
        self.w_dot += self.w_ddot * dt
        self.w += self.w_dot * dt
        return self.w, self.w_dot, self.w_ddot
