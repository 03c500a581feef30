"""Reference paths in the horizontal plane: geometry (lines and arcs) plus a smooth speed profile.

A path is a :class:`Geometry` — a chain of tangent-continuous :class:`Line` and :class:`Arc`
primitives parametrised by arc length s [m] — flown with a :class:`SpeedProfile` s(t) whose
speed ṡ and tangential acceleration s̈ are continuous (cubic smoothstep ramps of the speed, so the
jerk is bounded). :class:`PathReference` combines them into position, velocity and acceleration
references (NED [m, m/s, m/s²]) at a constant altitude.

Why this shape: the backstepping outer loop feeds forward the reference acceleration, so the
reference needs a continuous velocity and a bounded acceleration. Corners of a polyline are
rounded with arcs tangent to both legs, so the heading is continuous and the acceleration is
bounded by ṡ²/r + s̈. Every velocity component is bounded by the cruise speed, which the
scenario keeps ≤ the per-axis velocity limit.

Angles: arcs are described in the (x, y) plane with the mathematical angle from +x towards +y;
in NED (x north, y east) a positive sweep is a clockwise, i.e. right, turn seen from above.
The signed curvature κ = dθ/ds is positive for right turns, and the unit normal
N̂ = (−T_y, T_x) points to the right of the tangent T̂.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from quadcosim.core.schema.scenario import MovingObstacle, Scenario

_TWO_PI = 2.0 * math.pi


def right_normal(tangent: np.ndarray) -> np.ndarray:
    """Unit normal to the right of a horizontal unit tangent (x north, y east): (−t_y, t_x)."""
    return np.array([-tangent[1], tangent[0]])


@dataclass(frozen=True)
class Line:
    """Straight segment from ``start`` to ``end`` (x, y) [m]."""

    start: tuple[float, float]
    end: tuple[float, float]
    length: float = field(init=False, repr=False, compare=False)
    _unit: tuple[float, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        length = math.dist(self.start, self.end)
        object.__setattr__(self, "length", length)
        if length > 0:
            unit = ((self.end[0] - self.start[0]) / length, (self.end[1] - self.start[1]) / length)
        else:
            unit = (1.0, 0.0)
        object.__setattr__(self, "_unit", unit)

    def point(self, s: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(position (2,), unit tangent (2,), curvature κ [1/m]) at arc length s from the start."""
        ux, uy = self._unit
        return np.array([self.start[0] + s * ux, self.start[1] + s * uy]), np.array([ux, uy]), 0.0

    def point_xy(self, s: float) -> tuple[float, float, float, float, float]:
        """(x, y [m], unit tangent t_x, t_y, curvature κ [1/m]) at arc length s, as plain floats."""
        ux, uy = self._unit
        return self.start[0] + s * ux, self.start[1] + s * uy, ux, uy, 0.0


@dataclass(frozen=True)
class Arc:
    """Circular arc about ``center`` (x, y) [m] of ``radius`` [m], from angle ``theta0`` [rad]
    swept by ``sweep`` [rad] (positive: right turn in NED, see the module docstring)."""

    center: tuple[float, float]
    radius: float
    theta0: float
    sweep: float

    @property
    def length(self) -> float:
        return abs(self.sweep) * self.radius

    @property
    def start(self) -> tuple[float, float]:
        return self._xy(self.theta0)

    @property
    def end(self) -> tuple[float, float]:
        return self._xy(self.theta0 + self.sweep)

    def _xy(self, theta: float) -> tuple[float, float]:
        return (self.center[0] + self.radius * math.cos(theta), self.center[1] + self.radius * math.sin(theta))

    def point(self, s: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(position (2,), unit tangent (2,), curvature κ [1/m]) at arc length s from the start."""
        sign = 1.0 if self.sweep >= 0 else -1.0
        theta = self.theta0 + sign * s / self.radius
        pos = np.array(self._xy(theta))
        tangent = sign * np.array([-math.sin(theta), math.cos(theta)])
        return pos, tangent, sign / self.radius

    def point_xy(self, s: float) -> tuple[float, float, float, float, float]:
        """(x, y [m], unit tangent t_x, t_y, curvature κ [1/m]) at arc length s, as plain floats."""
        sign = 1.0 if self.sweep >= 0 else -1.0
        theta = self.theta0 + sign * s / self.radius
        c, sn = math.cos(theta), math.sin(theta)
        return (self.center[0] + self.radius * c, self.center[1] + self.radius * sn,
                sign * -sn, sign * c, sign / self.radius)


Primitive = Line | Arc


class Geometry:
    """Chain of primitives parametrised by arc length s ∈ [0, length] [m].

    Queries outside the range extrapolate along the first or last tangent, so points "behind"
    the start (followers in a line before the leader has flown their spacing) are defined.
    """

    def __init__(self, primitives: Sequence[Primitive]) -> None:
        prims = [p for p in primitives if p.length > 1e-9]
        if not prims:
            raise ValueError("Geometry needs at least one primitive of positive length")
        for a, b in zip(prims, prims[1:]):
            if math.dist(a.end, b.start) > 1e-6:
                raise ValueError(f"primitives do not join: {a.end} -> {b.start}")
        self.primitives: tuple[Primitive, ...] = tuple(prims)
        self.offsets = np.concatenate([[0.0], np.cumsum([p.length for p in prims])])
        self._offsets_list = [float(x) for x in self.offsets]

    @property
    def length(self) -> float:
        """Total arc length [m]."""
        return float(self.offsets[-1])

    def index_at(self, s: float) -> int:
        """Index of the primitive holding arc length s (clamped to the ends)."""
        i = bisect.bisect_right(self._offsets_list, s) - 1
        return min(max(i, 0), len(self.primitives) - 1)

    def point(self, s: float) -> tuple[np.ndarray, np.ndarray, float]:
        """(position (2,) [m], unit tangent (2,), curvature κ [1/m]) at arc length s."""
        if s < 0.0:
            pos, t, _ = self.primitives[0].point(0.0)
            return pos + s * t, t, 0.0
        if s > self.length:
            last = self.primitives[-1]
            pos, t, _ = last.point(last.length)
            return pos + (s - self.length) * t, t, 0.0
        i = self.index_at(s)
        return self.primitives[i].point(s - self._offsets_list[i])

    def point_xy(self, s: float) -> tuple[float, float, float, float, float]:
        """:meth:`point` as plain floats (x, y [m], t_x, t_y, κ [1/m]): the same numbers, no arrays."""
        if s < 0.0:
            x, y, tx, ty, _ = self.primitives[0].point_xy(0.0)
            return x + s * tx, y + s * ty, tx, ty, 0.0
        length = self._offsets_list[-1]
        if s > length:
            last = self.primitives[-1]
            x, y, tx, ty, _ = last.point_xy(last.length)
            return x + (s - length) * tx, y + (s - length) * ty, tx, ty, 0.0
        i = bisect.bisect_right(self._offsets_list, s) - 1
        i = min(max(i, 0), len(self.primitives) - 1)
        return self.primitives[i].point_xy(s - self._offsets_list[i])

    def remainder(self, s: float) -> list[Primitive]:
        """The primitives from arc length s to the end (the first one cut at s)."""
        s = min(max(s, 0.0), self.length)
        i = self.index_at(s)
        local = s - self.offsets[i]
        first = _cut(self.primitives[i], local, from_start=False)
        return ([first] if first is not None else []) + list(self.primitives[i + 1:])

    def head(self, s: float) -> list[Primitive]:
        """The primitives from the start to arc length s (the last one cut at s)."""
        s = min(max(s, 0.0), self.length)
        i = self.index_at(s)
        local = s - self.offsets[i]
        last = _cut(self.primitives[i], local, from_start=True)
        return list(self.primitives[:i]) + ([last] if last is not None else [])

    def splice(self, s: float, replacement: Sequence[Primitive], resume_s: float) -> "Geometry":
        """A new geometry: this one up to s, then ``replacement``, then this one from ``resume_s``.

        Arc length up to s is unchanged, so anything indexed by s before the splice (followers
        in a line behind the leader) keeps its place.
        """
        return Geometry(self.head(s) + list(replacement) + self.remainder(resume_s))


def _cut(p: Primitive, local: float, from_start: bool) -> Primitive | None:
    """The part of p before (from_start) or after local arc length ``local``; None if empty."""
    if from_start and local <= 1e-9:
        return None
    if not from_start and p.length - local <= 1e-9:
        return None
    if isinstance(p, Line):
        pos, _, _ = p.point(local)
        mid = (float(pos[0]), float(pos[1]))
        return Line(p.start, mid) if from_start else Line(mid, p.end)
    sign = 1.0 if p.sweep >= 0 else -1.0
    dtheta = sign * local / p.radius
    if from_start:
        return Arc(p.center, p.radius, p.theta0, dtheta)
    return Arc(p.center, p.radius, p.theta0 + dtheta, p.sweep - dtheta)


def polyline(points: Sequence[Sequence[float]], corner_radius: float) -> Geometry:
    """Polyline through ``points`` (x, y) [m] with each corner rounded by a tangent arc.

    The arc radius is ``corner_radius`` [m], reduced at a corner whose legs are too short to
    hold it (each arc takes at most half of each adjacent leg). Repeated points are dropped.
    """
    pts: list[np.ndarray] = []
    for p in points:
        q = np.asarray(p, dtype=float)[:2]
        if not pts or np.linalg.norm(q - pts[-1]) > 1e-9:
            pts.append(q)
    if len(pts) < 2:
        raise ValueError("a path needs at least two distinct points")
    prims: list[Primitive] = []
    cursor = pts[0]
    for k in range(1, len(pts) - 1):
        a, b, c = pts[k - 1], pts[k], pts[k + 1]
        t_in = (b - a) / np.linalg.norm(b - a)
        t_out = (c - b) / np.linalg.norm(c - b)
        turn = math.atan2(t_in[0] * t_out[1] - t_in[1] * t_out[0], float(t_in @ t_out))
        if abs(turn) < 1e-9:
            continue
        if abs(abs(turn) - math.pi) < 1e-9:
            raise ValueError(f"path reverses at point {k} {tuple(b)}: a U-turn has no tangent arc")
        half_in = np.linalg.norm(b - a) / 2 if k > 1 else np.linalg.norm(b - a)
        half_out = np.linalg.norm(c - b) / 2 if k < len(pts) - 2 else np.linalg.norm(c - b)
        tan_len = math.tan(abs(turn) / 2)
        r = min(corner_radius, half_in / tan_len, half_out / tan_len)
        d = r * tan_len
        p_in = b - d * t_in
        p_out = b + d * t_out
        sign = 1.0 if turn > 0 else -1.0
        center = p_in + sign * r * right_normal(t_in)
        theta0 = math.atan2(p_in[1] - center[1], p_in[0] - center[0])
        prims.append(Line(tuple(cursor), tuple(p_in)))
        prims.append(Arc((float(center[0]), float(center[1])), r, theta0, turn))
        cursor = p_out
    prims.append(Line(tuple(cursor), tuple(pts[-1])))
    return Geometry(prims)


@dataclass(frozen=True)
class SpeedProfile:
    """Arc length s(t) [m]: hold until ``t0``, ramp the speed from ``v0`` to ``cruise``, cruise,
    and ramp down to stop exactly at ``s_end``.

    Each speed ramp is a cubic smoothstep, ṡ = v_a + Δv·(3τ² − 2τ³), τ = (t − t_a)/T, lasting
    T = 1.5·|Δv| / a_peak so that the peak tangential acceleration is ``accel`` [m/s²]; the
    acceleration is continuous and zero at both ends of each ramp. If the distance is too short
    to reach ``cruise``, the cruise speed is lowered until the ramps fit.
    """

    t0: float
    s0: float
    v0: float
    cruise: float
    accel: float
    s_end: float

    @cached_property
    def _phases(self) -> tuple[float, float, float, float, float]:
        """(v_top, T_up, d_up, T_down, d_down)."""
        dist = max(self.s_end - self.s0, 0.0)

        def need(v: float) -> tuple[float, float, float, float]:
            t_up = 1.5 * abs(v - self.v0) / self.accel
            t_dn = 1.5 * v / self.accel
            return t_up, 0.5 * (self.v0 + v) * t_up, t_dn, 0.5 * v * t_dn

        v = self.cruise
        t_up, d_up, t_dn, d_dn = need(v)
        if d_up + d_dn > dist:
            lo, hi = 0.0, v
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                _, a, _, b = need(mid)
                lo, hi = (mid, hi) if a + b <= dist else (lo, mid)
            v = lo
            t_up, d_up, t_dn, d_dn = need(v)
        return v, t_up, d_up, t_dn, d_dn

    def end_time(self) -> float:
        """Time at which the path's end is reached and the speed is zero [s]."""
        v, t_up, d_up, t_dn, d_dn = self._phases
        cruise = (self.s_end - self.s0 - d_up - d_dn) / v if v > 0 else 0.0
        return self.t0 + t_up + max(cruise, 0.0) + t_dn

    def __call__(self, t: float) -> tuple[float, float, float]:
        """(s [m], ṡ [m/s], s̈ [m/s²]) at time t [s]."""
        v, t_up, d_up, t_dn, d_dn = self._phases
        if t <= self.t0:
            return self.s0 + self.v0 * (t - self.t0), self.v0, 0.0
        tau = t - self.t0
        if tau < t_up:
            s, sd, sdd = _ramp(self.v0, v, t_up, tau)
            return self.s0 + s, sd, sdd
        cruise_len = self.s_end - self.s0 - d_up - d_dn
        t_cruise = cruise_len / v if v > 0 else 0.0
        tau -= t_up
        if tau < t_cruise:
            return self.s0 + d_up + v * tau, v, 0.0
        tau -= t_cruise
        if tau < t_dn:
            s, sd, sdd = _ramp(v, 0.0, t_dn, tau)
            return self.s0 + d_up + cruise_len + s, sd, sdd
        return self.s_end, 0.0, 0.0


def _ramp(va: float, vb: float, duration: float, tau: float) -> tuple[float, float, float]:
    """Distance, speed and acceleration at tau into a smoothstep speed ramp va → vb."""
    x = tau / duration
    dv = vb - va
    s = va * tau + dv * duration * (x**3 - 0.5 * x**4)
    sd = va + dv * (3 * x**2 - 2 * x**3)
    sdd = dv * (6 * x - 6 * x**2) / duration
    return s, sd, sdd


@dataclass(frozen=True)
class PathSample:
    """Reference at one instant: position, velocity, acceleration NED (3,) [m, m/s, m/s²],
    arc length s [m] and its first two time derivatives [m/s, m/s²], unit tangent (2,) and
    curvature κ [1/m]."""

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    s: float
    s_dot: float
    tangent: np.ndarray
    curvature: float
    s_ddot: float = 0.0


class PathReference:
    """A geometry flown with a speed profile at constant height z = −altitude (NED).

    Parameters
    ----------
    geometry : Geometry
    profile : SpeedProfile
    altitude : float
        Height above home [m].
    """

    def __init__(self, geometry: Geometry, profile: SpeedProfile, altitude: float) -> None:
        self.geometry = geometry
        self.profile = profile
        self.altitude = float(altitude)
        self._cache: dict[float, PathSample] = {}
        self._last_t: float = math.nan  # the most recent query (most calls of a step share one t)
        self._last: PathSample | None = None

    def at_arc(self, s: float, s_dot: float = 0.0, s_ddot: float = 0.0) -> PathSample:
        """Reference at arc length s moving with ṡ, s̈ (used for followers trailing in line)."""
        # plain floats, in the order of the vector form a = T̂·s̈ + κ·ṡ²·N̂, N̂ = (−T_y, T_x)
        x, y, tx, ty, kappa = self.geometry.point_xy(s)
        k2 = kappa * s_dot**2
        pos = np.array([x, y, -self.altitude])
        vel = np.array([tx * s_dot, ty * s_dot, 0.0])
        acc = np.array([tx * s_ddot + k2 * -ty, ty * s_ddot + k2 * tx, 0.0])
        return PathSample(pos, vel, acc, s, s_dot, np.array([tx, ty]), kappa, s_ddot)

    def __call__(self, t: float) -> PathSample:
        """Reference at time t [s]. Its arrays are read-only (samples are cached per time)."""
        if t == self._last_t:
            return self._last  # type: ignore[return-value]
        sample = self._cache.get(t)
        if sample is None:
            s, sd, sdd = self.profile(t)
            sample = self.at_arc(s, sd, sdd)
            for a in (sample.position, sample.velocity, sample.acceleration, sample.tangent):
                a.flags.writeable = False
            if len(self._cache) >= 16:
                self._cache.clear()
            self._cache[t] = sample
        self._last_t, self._last = t, sample
        return sample

    @property
    def end_time(self) -> float:
        return self.profile.end_time()

    def replan(self, t: float, geometry: Geometry) -> "PathReference":
        """Continue from time t on a new geometry that agrees with this one up to the current s.

        The speed profile restarts from the current arc length and speed (continuous ṡ).
        """
        s, sd, _ = self.profile(t)
        p = self.profile
        start = max(t, p.t0)
        return PathReference(geometry, SpeedProfile(start, s, sd, p.cruise, p.accel, geometry.length), self.altitude)


def straight_points(start: Sequence[float], heading_deg: float, length: float) -> list[tuple[float, float]]:
    """Start and end (x, y) [m] of a straight path of ``length`` [m] along ``heading_deg``
    (degrees clockwise from north, x)."""
    h = math.radians(heading_deg)
    x0, y0 = float(start[0]), float(start[1])
    return [(x0, y0), (x0 + length * math.cos(h), y0 + length * math.sin(h))]


def leader_path(scenario: Scenario) -> PathReference:
    """The leader's reference path of a :class:`quadcosim.core.schema.scenario.Scenario`.

    The path starts at the leader's start position (a first waypoint equal to it is merged),
    at the formation altitude, and is flown with the scenario's speed and acceleration from
    ``path.start_time``.
    """
    sc = scenario
    leader = sc.team[sc.leader_index]
    cfg = sc.path
    start = leader.position[:2]
    if cfg.kind == "straight":
        pts = straight_points(start, cfg.heading, cfg.length)
    else:
        pts = [tuple(start), *cfg.waypoints]
    if len({(round(p[0], 9), round(p[1], 9)) for p in pts}) < 2:
        # a path that stays put: hold the start
        pts = [tuple(start), (start[0] + 1e-3, start[1])]
    geom = polyline(pts, cfg.corner_radius)
    profile = SpeedProfile(cfg.start_time, 0.0, 0.0, cfg.speed, cfg.acceleration, geom.length)
    return PathReference(geom, profile, sc.formation.altitude)


def obstacle_pilot_path(obstacle: MovingObstacle, corner_radius: float = 5.0, accel: float = 0.3) -> PathReference:
    """Scripted path of a moving obstacle (:class:`quadcosim.core.schema.scenario.MovingObstacle`).

    It hovers at its first waypoint until ``start_time``, then flies its polyline at ``speed``
    and stops at the last waypoint. The runner flies the obstacle UAV along it with the same
    per-vehicle cascade as the team.
    """
    ob = obstacle
    geom = polyline(ob.waypoints, corner_radius)
    profile = SpeedProfile(ob.start_time, 0.0, 0.0, ob.speed, accel, geom.length)
    return PathReference(geom, profile, ob.altitude)


ObstaclePilotPath = obstacle_pilot_path
