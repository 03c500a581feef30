"""The team's planner: leader path, formation, stationary-obstacle bypass and moving-obstacle evasion.

The runner calls :meth:`TeamPlanner.update` every control step with the team's states and the
latest position report of each moving obstacle; it returns one :class:`PositionReference` per
team vehicle, in scenario order, for the per-vehicle outer loops. The planner is deterministic:
the same sequence of calls gives the same references and events.

Modes (``TeamPlanner.mode``):

``formation``
    Cruise shape (triangle/custom rigid offsets, or line). Followers first join their slots
    from their start positions (a polar blend about the leader over ``formation.join_time``).
``line``
    A stationary obstacle was detected in the leader's safety zone and conflicts with the
    team's corridor: followers blend into single file, ``line_spacing`` apart along the path.
``bypass``
    The leader is on the detour around the obstacle (see :mod:`.avoidance`); followers trail it.
``resume``
    Every follower has passed the detour: the team blends back into its cruise shape.

``commanded``
    A ground station flies the leader (:meth:`TeamPlanner.set_leader_target`): the leader's
    reference goes to the commanded target at limited speed and acceleration, the path waits
    at the arc length where it was left, the followers keep their slots about the leader
    (rigid offsets; single file becomes a row behind the leader's heading at take-over) and
    the planner avoids no obstacle (the pilot does). :meth:`TeamPlanner.resume_path` flies
    the leader back to where the path was left and the path goes on from there.

Moving obstacles are handled in the path modes by a lateral offset of the whole team (see
:func:`.avoidance.evasion_offset`); ``TeamPlanner.evading`` tells whether one is active.

Command interface (what the ground-station layer calls; nothing else changes the planner, so
a run without commands is exactly the scenario's): :meth:`set_leader_target`,
:meth:`hold`, :meth:`resume_path`, :meth:`set_formation`, :meth:`set_armed` (read by the
process: a disarmed vehicle's rotors are stopped), and the limits ``command_speed``,
``command_climb``, ``command_descent`` [m/s] and ``command_accel`` [m/s²] of a commanded leader.

Yaw references are each vehicle's start yaw, except a commanded leader's, which follows
``set_leader_target``'s yaw (the paper holds ψ constant).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from quadcosim.controller.team.avoidance import (
    Bypass,
    ObstacleTrack,
    OffsetFilter,
    bypass_primitives,
    choose_side,
    circumscribed_circle,
    distance_to_rectangle,
    evasion_offset,
)
from quadcosim.controller.team.formation import Blend, Heading, RefFn, line_lags, rigid_slot, smoothstep5, trail_slot, transition_time
from quadcosim.controller.team.formation import hold as hold_point
from quadcosim.controller.team.path import Line, PathReference, SpeedProfile, leader_path, right_normal
from quadcosim.controller.laws.types import PositionReference, VehicleState
from quadcosim.core.schema.scenario import Scenario, StationaryObstacle

log = logging.getLogger(__name__)

MODES = ("formation", "line", "bypass", "resume", "commanded")


@dataclass(frozen=True)
class PlannerEvent:
    """Something the planner decided: time [s], kind, and a human-readable detail."""

    t: float
    kind: str
    detail: str


#: Period of the moving-obstacle conflict search [s] (obstacles broadcast at >= 10 Hz).
CONFLICT_CHECK_PERIOD = 0.1

#: Fraction of its cruise speed the leader flies at while the team re-forms after a bypass.
RESUME_SPEED_FACTOR = 0.5

#: Gain [1/s] of a commanded leader's approach to its target (velocity = gain · distance, limited).
COMMAND_GAIN = 1.0
#: A commanded leader is back on its path inside this distance [m] and below this speed [m/s].
REJOIN_DISTANCE, REJOIN_SPEED = 0.3, 0.3
#: Duration of the blend of a rejoining leader onto its path [s].
REJOIN_BLEND = 2.0

ZERO3 = np.zeros(3)
ZERO3.flags.writeable = False


class _FnTable(dict):
    """The followers' reference functions by team index; :attr:`version` counts the changes
    (the vectorised step keeps what it learnt of them until the next change)."""

    version = 0

    def __setitem__(self, key, value) -> None:
        super().__setitem__(key, value)
        self.version += 1


class _RigidSlot:
    """Reference function of follower ``k`` in its rigid slot about the leader
    (:func:`.formation.rigid_slot` with the planner's current offsets, frame and heading)."""

    __slots__ = ("planner", "k")

    def __init__(self, planner: "TeamPlanner", k: int) -> None:
        self.planner, self.k = planner, k

    def __call__(self, t: float):
        pl = self.planner
        return rigid_slot(pl._leader_fn(t), pl._offsets[self.k], pl.form.frame, pl._heading)


@dataclass
class _ActiveBypass:
    name: str
    bypass: Bypass | None
    center: tuple[float, float]
    keep_out: float  # R = R_c + δ_d [m]
    s_entry: float  # arc length where the leader leaves the straight path [m]
    s_arc_end: float  # arc length where the leader leaves the circle of radius R [m]
    s_exit: float  # arc length past which a trailing follower is back on the path [m]
    next_check: float = -math.inf


class TeamPlanner:
    """Team-level references for a :class:`quadcosim.core.schema.scenario.Scenario`.

    Parameters
    ----------
    scenario : Scenario
        The run's scenario (team, formation, path, obstacles, avoidance settings).

    Attributes
    ----------
    mode : str
        One of ``formation``, ``line``, ``bypass``, ``resume``.
    events : list of PlannerEvent
        Everything decided so far, in time order.
    path : PathReference
        The leader's current reference path (replanned for a bypass).
    """

    def __init__(self, scenario: Scenario) -> None:
        sc = scenario
        self.scenario = sc
        self.team = tuple(sc.team)
        self.leader = sc.leader_index
        self.followers = list(sc.follower_indices)
        self.form = sc.formation
        self.avoid = sc.avoidance
        self.limit = float(sc.path.velocity_limit)
        self.path: PathReference = leader_path(sc)
        self._cruise_speed = self.path.profile.cruise
        self.mode = "formation"
        self.events: list[PlannerEvent] = []
        self.obstacles = list(sc.obstacles)
        self._detected: set[str] = set()
        self._bypass: _ActiveBypass | None = None
        self._resume_end = math.inf
        tangent0 = self.path(0.0).tangent
        self._heading = Heading(math.atan2(tangent0[1], tangent0[0]))
        self._offsets = [np.asarray(o, dtype=float) for o in self.form.offsets]
        self._spacing_cache: tuple[list, float] | None = None
        self._lags = line_lags(len(self.followers), self.form.line_spacing)
        self._cruise_line = self.form.shape == "line"
        self.tracks: dict[str, ObstacleTrack] = {}
        self._accepted: dict[str, object] = {}  # per track: the position object of its last accepted report
        self._offset = OffsetFilter(self.avoid.offset_rate)
        self._target_offset = 0.0
        self._next_conflict_check = -math.inf
        self._t_prev: float | None = None
        self._yaw = [float(v.yaw) for v in self.team]
        #: per team vehicle: motors armed (the process stops a disarmed vehicle's rotors)
        self.armed = [True] * len(self.team)
        self.commanded = False
        self.command_speed = float(min(self._cruise_speed, self.limit)) if self._cruise_speed > 0 else self.limit
        self.command_climb = min(1.0, self.limit)
        self.command_descent = min(0.7, self.limit)
        self.command_accel = 1.0
        self._cmd: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._cmd_t = 0.0
        self._cmd_target = np.zeros(3)
        self._s_left = 0.0
        self._rejoining = False
        self._last_leader: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._leader_blend: Blend | None = None  # from a commanded leader's last point onto its path
        self._memo: dict = {}
        self._memo_key: tuple = (None, None, None, None)

        z_form = -self.form.altitude
        self._z_start = [float(v.position[2]) for v in self.team]
        dz = max(abs(z - z_form) for z in self._z_start)
        #: time of the vertical blend from the start heights to the formation altitude [s]
        self.climb_time = max(1.0, 1.875 * dz / (0.8 * self.limit)) if dz > 1e-9 else 0.0
        join_t0 = self.climb_time if sc.start == "ground" else 0.0
        self._fn: dict[int, RefFn] = _FnTable()
        self._rigid_cache: tuple = (None, None, None, None)
        leader0 = self._leader_fn(0.0)[0]
        about = self._leader_fn
        for k, i in enumerate(self.followers):
            # the start offset from the leader, carried along with it until the join blends it
            # into the slot (a world-fixed start would swing about the moving leader)
            rel = np.array([self.team[i].position[0], self.team[i].position[1], z_form]) - leader0
            start = self._carried_fn(rel)
            target = self._cruise_fn(k)
            if np.linalg.norm(start(join_t0)[0] - target(join_t0)[0]) < 1e-9:
                self._fn[i] = target  # already in its slot
                continue
            make = lambda T, start=start, target=target: Blend(start, target, join_t0, T, about=about)  # noqa: E731
            T = transition_time(make, join_t0, self.form.join_time, self.limit)
            self._fn[i] = make(T)
        self._event(0.0, "formation", f"{self.form.shape} formation, {len(self.followers)} follower(s) joining")

    # ---- reference functions ------------------------------------------------------------

    def _leader_fn(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        memo = self._leader_memo()
        hit = memo.get(t)
        if hit is not None:
            return hit
        if self._cmd is not None:
            # commanded: the state of this step, extrapolated at constant velocity for the
            # look-ahead of blends (the pilot's future is unknown)
            p, v, a = self._cmd
            dt = t - self._cmd_t
            out = (p, v, a) if abs(dt) < 1e-12 else (p + v * dt, v, ZERO3)
        elif self._leader_blend is not None:
            out = self._leader_blend(t)
        else:
            s = self.path(t)
            out = (s.position, s.velocity, s.acceleration)
        if len(memo) > 8:
            memo.clear()
        memo[t] = out
        return out

    def _leader_memo(self) -> dict:
        """The leader's reference by time, kept while what defines it stays the same object.

        Every follower's slot and blend asks for the leader's reference, and the leader's own
        reference is asked again: evaluating it once per time is the same numbers at a
        fraction of the cost. The memo holds only the returned
        values, which nobody modifies in place.
        """
        key = self._memo_key
        if key[0] is not self.path or key[1] is not self._cmd or key[2] is not self._leader_blend or key[3] != self._cmd_t:
            self._memo_key = (self.path, self._cmd, self._leader_blend, self._cmd_t)
            self._memo.clear()
        return self._memo

    def _path_fn(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s = self.path(t)
        return s.position, s.velocity, s.acceleration

    def _carried_fn(self, rel: np.ndarray) -> RefFn:
        return lambda t: rigid_slot(self._leader_fn(t), rel, "world")

    def _rigid_fn(self, k: int) -> RefFn:
        return _RigidSlot(self, k)

    def _trail_fn(self, k: int) -> RefFn:
        return lambda t: trail_slot(self.path, t, self._lags[k])

    def _cruise_fn(self, k: int) -> RefFn:
        if self._cmd is not None:
            return self._commanded_fn(k)
        return self._trail_fn(k) if self._cruise_line else self._rigid_fn(k)

    def _commanded_fn(self, k: int) -> RefFn:
        """Slot of follower k about a commanded leader: its offset, or a row behind in line."""
        if self._cruise_line:
            offset = np.array([-self._lags[k], 0.0, 0.0])
            return lambda t: rigid_slot(self._leader_fn(t), offset, "leader_heading", self._heading)
        return self._rigid_fn(k)

    def _transition_all(self, t: float, targets: list[RefFn], t_min: float) -> float:
        """Blend every follower from its current function to its target; common duration [s]."""
        current = [self._fn[i] for i in self.followers]

        def fastest(T: float) -> RefFn:
            # one function whose velocity carries the largest component over all followers,
            # so one search bounds them all
            blends = [Blend(c, g, t, T) for c, g in zip(current, targets)]
            zero = np.zeros(3)
            return lambda tt: (zero, np.array([max(float(np.abs(b(tt)[1]).max()) for b in blends), 0.0, 0.0]), zero)

        T = transition_time(fastest, t, t_min, self.limit)
        for i, c, g in zip(self.followers, current, targets):
            self._fn[i] = Blend(c, g, t, T)
        return T

    # ---- events ---------------------------------------------------------------------------

    def _event(self, t: float, kind: str, detail: str) -> None:
        self.events.append(PlannerEvent(float(t), kind, detail))
        log.info("t=%.3f %s: %s", t, kind, detail)

    def events_as_dicts(self) -> list[dict[str, object]]:
        """The events as plain data (for a results file): ``{"t": s, "kind": ..., "detail": ...}``."""
        return [{"t": e.t, "kind": e.kind, "detail": e.detail} for e in self.events]

    @property
    def senses_leader(self) -> bool:
        """True while the planner needs the leader's state: stationary obstacles are still to be
        detected around it (otherwise :meth:`update` may be given None for it)."""
        return len(self._detected) < len(self.obstacles)

    @property
    def evading(self) -> bool:
        """True while a moving-obstacle evasion offset is requested or still applied."""
        return abs(self._target_offset) > 0 or abs(self._offset.w) > 0.05

    @property
    def lateral_offset(self) -> float:
        """The team's current evasion offset along the leader path's right normal [m]."""
        return self._offset.w

    # ---- commands (ground stations) -----------------------------------------------------------

    def set_armed(self, armed: bool, index: int | None = None) -> None:
        """Arm or disarm vehicle ``index`` (scenario order), or every vehicle when None."""
        for i in range(len(self.team)) if index is None else (index,):
            self.armed[i] = bool(armed)

    def set_leader_target(self, t: float, position: Sequence[float], yaw: float | None = None) -> None:
        """Fly the leader to ``position`` (NED [m]); takes the leader off its path at time ``t`` [s].

        The reference approaches the target at ``COMMAND_GAIN`` · distance, limited to
        ``command_speed`` horizontally, ``command_climb`` / ``command_descent`` vertically and
        ``command_accel``; ``yaw`` [rad] replaces the leader's yaw reference when given.

        Raises
        ------
        ValueError
            If the position is not three finite numbers.
        """
        target = np.asarray(position, dtype=float).reshape(3)
        if not np.all(np.isfinite(target)):
            raise ValueError(f"leader target must be finite NED [m], got {target!r}")
        if self._cmd is None:
            self._take_over(t)
        self._rejoining = False
        self._cmd_target = target.copy()
        if yaw is not None and math.isfinite(yaw):
            self._yaw[self.leader] = float(yaw)

    def hold(self, t: float) -> None:
        """Hold the leader where its reference is now (takes it off its path); followers keep their slots."""
        p = self._cmd[0] if self._cmd is not None else (self._last_leader or self._leader_fn(t))[0]
        self.set_leader_target(t, p)

    def resume_path(self, t: float) -> bool:
        """Fly a commanded leader back to where it left its path; the path goes on from there.

        Returns False if the leader is not commanded (it is on its path already).
        """
        if self._cmd is None:
            return False
        self._cmd_target = self.path.at_arc(self._s_left).position.copy()
        self._rejoining = True
        self._event(t, "rejoin", f"leader flies back to its path at s = {self._s_left:.1f} m")
        return True

    @property
    def last_time(self) -> float:
        """Time [s] of the last :meth:`update` (0 before the first)."""
        return 0.0 if self._t_prev is None else self._t_prev

    @property
    def leader_target(self) -> np.ndarray | None:
        """Where a commanded leader is flying to (NED [m]; its path point when rejoining), else None."""
        return None if self._cmd is None else self._cmd_target.copy()

    @property
    def rejoining(self) -> bool:
        """A commanded leader is flying back to its path (:meth:`resume_path`)."""
        return self._rejoining

    @property
    def shape(self) -> str:
        """The cruise shape now: ``triangle`` (rigid offsets) or ``line``."""
        return "line" if self._cruise_line else "triangle"

    @property
    def spacing(self) -> float:
        """Formation spacing [m]: single-file distance in line, largest slot distance otherwise."""
        if self._cruise_line:
            return float(self.form.line_spacing if not self._lags else self._lags[0])
        # read by every ground-station link's parameter scan: computed once per set of offsets
        cached = self._spacing_cache
        if cached is None or cached[0] is not self._offsets:
            value = max((float(np.linalg.norm(o[:2])) for o in self._offsets), default=0.0)
            cached = self._spacing_cache = (self._offsets, value)
        return cached[1]

    def set_formation(self, t: float, shape: str | None = None, spacing: float | None = None) -> str | None:
        """Change the cruise shape (``triangle`` | ``line``) and/or the spacing [m] at time ``t`` [s].

        Followers blend into the new slots within the velocity limit. A triangle's custom
        offsets are scaled to the new spacing (their largest distance); a triangle chosen
        from a line uses :func:`.formation.triangle_offsets`.

        Returns None when done, else the reason it is refused (while avoiding an obstacle, or
        a bad value).
        """
        if shape is not None and shape not in ("triangle", "line"):
            return f"formation shape {shape!r} unknown: triangle or line"
        if spacing is not None and not (math.isfinite(spacing) and spacing > 0):
            return f"formation spacing {spacing!r} m must be > 0"
        if self.mode in ("line", "bypass", "resume"):
            return f"formation change refused: the team is avoiding an obstacle ({self.mode})"
        if not self.followers:
            return "formation change refused: the team has no follower"
        line = self._cruise_line if shape is None else shape == "line"
        new_spacing = self.spacing if spacing is None else float(spacing)
        if line:
            self._lags = line_lags(len(self.followers), new_spacing)
        elif self._offsets and not self._cruise_line:
            scale = new_spacing / max(self.spacing, 1e-9)
            self._offsets = [o * scale for o in self._offsets]
        else:
            from quadcosim.controller.team.formation import triangle_offsets

            self._offsets = [np.array([o[0], o[1], 0.0]) / math.sqrt(2.0)
                             for o in triangle_offsets(len(self.followers), new_spacing)]
        self._cruise_line = line
        T = self._transition_all(t, [self._cruise_fn(k) for k in range(len(self.followers))],
                                 self.form.transition_time)
        self._event(t, "formation_changed", f"{self.shape}, spacing {new_spacing:g} m, over {T:.1f} s")
        return None

    def _take_over(self, t: float) -> None:
        last = self._last_leader or self._leader_fn(t)
        self._s_left = float(self.path.profile(t)[0])
        self._cmd = (np.array(last[0], dtype=float), np.array(last[1], dtype=float), np.array(last[2], dtype=float))
        self._cmd_t = t
        self._bypass = None
        self._target_offset = 0.0
        self._offset = OffsetFilter(self.avoid.offset_rate)
        self.commanded = True
        self.mode = "commanded"
        if self.followers:
            self._transition_all(t, [self._cruise_fn(k) for k in range(len(self.followers))], 2.0)
        self._event(t, "commanded", f"a ground station flies the leader (path left at s = {self._s_left:.1f} m)")

    def _step_commanded(self, t: float) -> None:
        p, v, _ = self._cmd
        dt = t - self._cmd_t
        self._cmd_t = t
        if dt <= 0.0:
            return
        v_des = COMMAND_GAIN * (self._cmd_target - p)
        h = math.hypot(v_des[0], v_des[1])
        if h > self.command_speed:
            v_des[:2] *= self.command_speed / h
        v_des[2] = min(max(v_des[2], -self.command_climb), self.command_descent)
        dv = v_des - v
        n = float(np.linalg.norm(dv))
        if n > self.command_accel * dt:
            dv *= self.command_accel * dt / n
        v = v + dv
        p = p + v * dt
        self._cmd = (p, v, dv / dt)
        if self._rejoining and np.linalg.norm(p - self._cmd_target) < REJOIN_DISTANCE \
                and np.linalg.norm(v) < REJOIN_SPEED:
            self._rejoin(t)

    def _rejoin(self, t: float) -> None:
        prof = self.path.profile
        self.path = PathReference(self.path.geometry, SpeedProfile(t, self._s_left, 0.0, self._cruise_speed,
                                                                   prof.accel, prof.s_end), self.path.altitude)
        # the last few centimetres onto the path as a smooth blend, not a step
        self._leader_blend = Blend(hold_point(self._cmd[0]), self._path_fn, t, REJOIN_BLEND)
        self._cmd = None
        self._rejoining = False
        self.commanded = False
        self.mode = "formation"
        if self.followers:
            self._transition_all(t, [self._cruise_fn(k) for k in range(len(self.followers))], 2.0)
        self._event(t, "formation", f"leader back on its path at s = {self._s_left:.1f} m")

    # ---- stationary obstacles ---------------------------------------------------------------

    def _corridor_half_width(self, tangent: np.ndarray) -> float:
        """Largest lateral distance [m] of a follower slot from the leader's path (0 in line)."""
        if self._cruise_line or not self._offsets:
            return 0.0
        if self.form.frame == "leader_heading":
            return max(abs(float(o[1])) for o in self._offsets)
        n = right_normal(tangent)
        return max(abs(float(o[:2] @ n)) for o in self._offsets)

    def _check_stationary(self, t: float, leader_pos: np.ndarray) -> None:
        for ob in self.obstacles:
            if ob.name in self._detected:
                continue
            if distance_to_rectangle(leader_pos, ob.x_min, ob.x_max, ob.y_min, ob.y_max) > self.avoid.safety_radius:
                continue
            if self._bypass is not None or self.mode == "resume":
                continue  # one obstacle at a time; retried next step
            self._detected.add(ob.name)
            self._event(t, "obstacle_detected", f"{ob.name} entered the {self.avoid.safety_radius:g} m safety zone")
            if ob.height is not None and self.form.altitude > ob.height + self.avoid.safety_distance:
                self._event(t, "obstacle_ignored", f"{ob.name}: {ob.height:g} m high, the team flies over it")
                continue
            self._plan_bypass(t, ob)

    def _plan_bypass(self, t: float, ob: StationaryObstacle) -> None:
        now = self.path(t)
        circle = circumscribed_circle(ob.x_min, ob.x_max, ob.y_min, ob.y_max)
        name = ob.name
        prim_i = self.path.geometry.index_at(now.s)
        prim = self.path.geometry.primitives[prim_i]
        c = np.asarray(circle.center)
        p2 = now.position[:2]
        u_c = float((c - p2) @ now.tangent)
        lat = float((c - p2) @ right_normal(now.tangent))
        big = circle.radius + self.avoid.safety_distance
        if u_c < 0:
            self._event(t, "obstacle_ignored", f"{name} is behind the leader")
            return
        half = self._corridor_half_width(now.tangent)
        if abs(lat) >= big + half:
            self._event(t, "obstacle_clear", f"{name}: the team's corridor passes {abs(lat) - big:.1f} m clear of it")
            return
        bypass = None
        s_exit = now.s + u_c + big
        if abs(lat) < big:
            if not isinstance(prim, Line):
                self._event(t, "bypass_unavailable", f"{name}: the leader is on a turn; keeping the line formation")
            else:
                side = choose_side(lat, self.avoid.side_rule, self.avoid.tie_side)
                try:
                    bypass = bypass_primitives(p2, now.tangent, circle, self.avoid.safety_distance,
                                               self.scenario.path.corner_radius, side)
                except ValueError as exc:
                    self._event(t, "bypass_unavailable", f"{name}: {exc}")
                    bypass = None
                if bypass is not None:
                    rejoin = now.s + bypass.exit_u
                    line_end = self.path.geometry.offsets[prim_i + 1]
                    if rejoin > line_end + 1e-6:
                        self._event(t, "bypass_unavailable",
                                    f"{name}: the path turns within the detour; keeping the line formation")
                        bypass = None
                if bypass is not None:
                    geom = self.path.geometry.splice(now.s, bypass.primitives, now.s + bypass.exit_u)
                    self.path = self.path.replan(t, geom)
                    s_exit = now.s + bypass.length
                    self._event(t, "bypass_planned",
                                f"{name}: circle R_c {circle.radius:.2f} m + delta_d {self.avoid.safety_distance:g} m, "
                                f"{'right' if bypass.side > 0 else 'left'} side, fillet {bypass.fillet:.2f} m, "
                                f"detour {bypass.length - bypass.exit_u:.1f} m longer")
        s_entry = now.s + (bypass.entry_u if bypass else max(u_c - big, 0.0))
        s_arc_end = (now.s + sum(p.length for p in bypass.primitives[:3])) if bypass else now.s + u_c
        self._bypass = _ActiveBypass(name, bypass, circle.center, big, s_entry, s_arc_end, s_exit)
        if not self._cruise_line and self.followers:
            T = self._transition_all(t, [self._trail_fn(k) for k in range(len(self.followers))],
                                     self.form.transition_time)
            self._event(t, "line_formation", f"single file, {self.form.line_spacing:g} m apart, over {T:.1f} s")
        self.mode = "line"

    def _advance_modes(self, t: float) -> None:
        b = self._bypass
        if b is None and self.mode != "resume":
            return
        s_now = self.path(t).s
        if b is not None:
            if self.mode == "line" and s_now >= b.s_entry:
                self.mode = "bypass"
                self._event(t, "bypass_started", f"{b.name}: leader leaves the path")
            last_lag = self._lags[-1] if self._lags else 0.0
            if self.mode == "bypass" and s_now >= b.s_arc_end and t >= b.next_check:
                b.next_check = t + 1.0
                forced = s_now - last_lag >= b.s_exit
                if self._cruise_line or not self.followers:
                    if forced:
                        self._bypass = None
                        self.mode = "formation"
                        self._event(t, "formation", f"{b.name} cleared by every member")
                else:
                    self._try_resume(t, b, forced)
        if self.mode == "resume" and t >= self._resume_end:
            self.mode = "formation"
            self._restore_speed(t)
            self._event(t, "formation", f"{self.form.shape} formation again")

    def _try_resume(self, t: float, b: _ActiveBypass, forced: bool) -> bool:
        """Start re-forming the cruise shape if no follower's blend comes within R of the obstacle.

        The leader flies at ``RESUME_SPEED_FACTOR`` of its cruise speed meanwhile, which leaves
        the followers that must catch up room within the velocity limit.
        """
        old_path, old_fn = self.path, _FnTable(self._fn)
        cfg = self.path.profile
        s, sd, _ = cfg(t)
        self.path = PathReference(self.path.geometry,
                                  SpeedProfile(t, s, sd, RESUME_SPEED_FACTOR * cfg.cruise, cfg.accel, cfg.s_end),
                                  self.path.altitude)
        T = self._transition_all(t, [self._rigid_fn(k) for k in range(len(self.followers))],
                                 self.form.transition_time)
        c = np.asarray(b.center)
        clear = True
        for tt in t + np.linspace(0.0, T, 40):
            for i in self.followers:
                if np.hypot(*(self._fn[i](float(tt))[0][:2] - c)) < b.keep_out - 1e-6:
                    clear = False
                    break
            if not clear:
                break
        if not clear and not forced:
            self.path, self._fn = old_path, old_fn
            return False
        self._bypass = None
        self._resume_end = t + T
        self.mode = "resume"
        self._event(t, "resume", f"{b.name} cleared by every member; back to {self.form.shape} over {T:.1f} s, "
                                 f"leader at {RESUME_SPEED_FACTOR:g} x speed meanwhile")
        return True

    def _restore_speed(self, t: float) -> None:
        cfg = self.path.profile
        if cfg.cruise < self._cruise_speed:
            s, sd, _ = cfg(t)
            self.path = PathReference(self.path.geometry,
                                      SpeedProfile(t, s, sd, self._cruise_speed, cfg.accel, cfg.s_end),
                                      self.path.altitude)

    # ---- heading of the formation frame -------------------------------------------------------

    def _update_heading(self, t: float, dt: float) -> None:
        if self.form.frame != "leader_heading":
            return
        tangent = self.path(t).tangent
        target = math.atan2(tangent[1], tangent[0])
        h = self._heading
        err = (target - h.psi + math.pi) % (2 * math.pi) - math.pi
        omega = 1.0  # [rad/s]: critically damped second-order filter of the path heading
        acc = omega**2 * err - 2 * omega * h.rate
        rate = h.rate + acc * dt
        self._heading = Heading(h.psi + rate * dt, rate, acc)

    # ---- moving obstacles ---------------------------------------------------------------------

    def _ingest(self, obstacle_tracks: Mapping[str, tuple[float, Sequence[float]]] | None) -> None:
        if not obstacle_tracks:
            return
        for name, report in obstacle_tracks.items():
            track = self.tracks.get(name)
            if track is None:
                track = self.tracks[name] = ObstacleTrack()
                self._event(report[0], "track_started", f"moving obstacle {name}")
            elif self._accepted.get(name) is report[1] and float(report[0]) == track.last_time:
                continue  # the report already taken (broadcasts are slower than control steps)
            if track.add(float(report[0]), report[1]):
                self._accepted[name] = report[1]

    def _evasion(self, t: float, dt: float, refs: list[list[np.ndarray]]) -> None:
        live = [tr for tr in self.tracks.values() if not tr.empty]
        if not live and self._target_offset == 0.0 and self._offset.w == 0.0 and self._offset.w_dot == 0.0:
            return
        normal = np.zeros(3)
        now = self.path(t)
        normal[:2] = right_normal(now.tangent)
        if live and t < self._next_conflict_check:
            target = self._target_offset  # new reports arrive at ~10 Hz; search at that rate
        elif live:
            self._next_conflict_check = t + CONFLICT_CHECK_PERIOD
            pos = np.array([r[0] for r in refs])
            vel = np.array([r[1] for r in refs])
            opos = np.array([tr.predict(t) for tr in live])
            ovel = np.array([tr.velocity() for tr in live])
            clearance = self.avoid.protected_distance + self.avoid.margin
            target = evasion_offset(pos, vel, opos, ovel, normal, self._offset.w, clearance,
                                    self.avoid.horizon, self.avoid.max_offset, self.avoid.tie_side)
        else:
            target = 0.0
        if (target != 0.0) != (self._target_offset != 0.0):
            names = ", ".join(sorted(self.tracks))
            self._event(t, "evasion_started" if target else "evasion_ended",
                        f"lateral offset {target:+.2f} m ({names})" if target else "offset returns to 0")
        self._target_offset = target
        w, wd, wdd = self._offset.step(target, dt)
        if w == 0.0 and wd == 0.0:
            return
        # p += w·n̂, v += ẇ·n̂ + w·dn̂/dt, a += ẅ·n̂ + 2ẇ·dn̂/dt + w·d²n̂/dt² with dn̂/dt = −κṡ·T̂,
        # d²n̂/dt² = −κs̈·T̂ − κ²ṡ²·n̂; in plain floats per axis (z: T̂ and n̂ are horizontal)
        tx, ty = now.tangent.tolist()
        nx, ny = -ty, tx
        kappa, sd, sdd = now.curvature, now.s_dot, now.s_ddot
        c1 = -kappa * sd
        c2, c3 = -kappa * sdd, kappa**2 * sd**2
        n = ((nx, c1 * tx, c2 * tx - c3 * nx), (ny, c1 * ty, c2 * ty - c3 * ny), (0.0, c1 * 0.0, c2 * 0.0 - c3 * 0.0))
        wd2 = 2 * wd
        for r in refs:
            p, v, a = r[0].tolist(), r[1].tolist(), r[2].tolist()
            r[0] = [p[j] + w * n[j][0] for j in range(3)]
            r[1] = [v[j] + wd * n[j][0] + w * n[j][1] for j in range(3)]
            r[2] = [a[j] + wdd * n[j][0] + wd2 * n[j][1] + w * n[j][2] for j in range(3)]

    # ---- the step -------------------------------------------------------------------------------

    def _references(
        self,
        t: float,
        team_states: Sequence[VehicleState | None],
        obstacle_tracks: Mapping[str, tuple[float, Sequence[float]]] | None,
        rows: np.ndarray | None = None,
    ) -> list[list] | None:
        """One step of the planner: every vehicle's (p, v, a) at time t (see :meth:`update`);
        with ``rows`` (an (n, ≥ 9) array) written there when nothing but the slots shapes them
        (then None is returned), else returned as lists."""
        if not math.isfinite(t):
            raise ValueError(f"t must be finite, got {t!r}")
        if len(team_states) != len(self.team):
            raise ValueError(f"team_states has {len(team_states)} states; the scenario's team has {len(self.team)}")
        if self._t_prev is not None and t < self._t_prev - 1e-12:
            raise ValueError(f"time went back from {self._t_prev!r} to {t!r} s")
        dt = 0.0 if self._t_prev is None else t - self._t_prev
        self._t_prev = t

        self._ingest(obstacle_tracks)
        commanded = self._cmd is not None
        if self._leader_blend is not None and t >= self._leader_blend.t_end:
            self._leader_blend = None
        if commanded:
            self._step_commanded(t)
        else:
            if len(self._detected) < len(self.obstacles):
                self._check_stationary(t, self._sensed_leader(t, team_states[self.leader]))
            self._advance_modes(t)
            self._update_heading(t, dt)

        if rows is not None and (commanded or self._climb_done(t) and self._evasion_idle()):
            # nothing moves the rows after the slots: the slots straight into the array
            self._rows_into(t, rows)
            if not commanded:
                self._last_leader = self._leader_fn(t)
            return None
        refs: list[list[np.ndarray]] = [None] * len(self.team)  # type: ignore[list-item]
        refs[self.leader] = list(self._leader_fn(t))
        for i in self.followers:
            refs[i] = list(self._fn[i](t))
        if not commanded:
            self._climb(t, refs)
            self._evasion(t, dt, refs)
            self._last_leader = (refs[self.leader][0], refs[self.leader][1], refs[self.leader][2])
        return refs

    def _climb_done(self, t: float) -> bool:
        """:meth:`_climb` changes nothing at ``t``."""
        return self.climb_time <= 0.0 or t / self.climb_time >= 1.0

    def _evasion_idle(self) -> bool:
        """:meth:`_evasion` changes nothing (and keeps no state) at this step."""
        return (self._target_offset == 0.0 and self._offset.w == 0.0 and self._offset.w_dot == 0.0
                and all(tr.empty for tr in self.tracks.values()))  # fmt: skip

    def _rigid_followers(self, t: float) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """The followers whose reference at ``t`` is their rigid slot (an ended blend's target
        counts: a blend past its end is its target, and time does not go back) as team indices
        and slot numbers, and the other followers."""
        fn = self._fn
        version, idx, ks, others = self._rigid_cache
        if version != fn.version or others:
            idx_l, ks_l, others = [], [], []
            for i in self.followers:
                f = fn[i]
                while isinstance(f, Blend) and (t - f.t0) / f.duration >= 1.0:
                    f = f.b
                if isinstance(f, _RigidSlot) and f.planner is self:
                    idx_l.append(i)
                    ks_l.append(f.k)
                else:
                    others.append(i)
            idx, ks = np.array(idx_l, dtype=np.intp), np.array(ks_l, dtype=np.intp)
            self._rigid_cache = (fn.version, idx, ks, others)
        return idx, ks, others

    def _offset_array(self) -> np.ndarray:
        """The slot offsets as an (n_followers, 3) array (rebuilt when they are replaced)."""
        cached = getattr(self, "_offsets_cache", None)
        if cached is None or cached[0] is not self._offsets:
            arr = np.array([np.asarray(o, dtype=float) for o in self._offsets], dtype=float).reshape(len(self._offsets), 3)
            cached = self._offsets_cache = (self._offsets, arr)
        return cached[1]

    def _rows_into(self, t: float, rows: np.ndarray) -> None:
        """Every vehicle's (p, v, a) at ``t`` into ``rows[:, 0:9]``: the rigid slots for all
        followers at once (the same operations as :func:`.formation.rigid_slot`, element by
        element), the others as :meth:`_references` evaluates them."""
        lp, lv, la = self._leader_fn(t)
        rows[self.leader, 0:3] = lp
        rows[self.leader, 3:6] = lv
        rows[self.leader, 6:9] = la
        idx, ks, others = self._rigid_followers(t)
        if len(idx):
            o = self._offset_array()[ks]
            if self.form.frame == "world":
                rows[idx, 0:3] = lp + o
                rows[idx, 3:6] = lv
                rows[idx, 6:9] = la
            elif self.form.frame == "leader_heading":
                h = self._heading
                c, s = math.cos(h.psi), math.sin(h.psi)
                ro = np.empty_like(o)
                ro[:, 0] = c * o[:, 0] - s * o[:, 1]
                ro[:, 1] = s * o[:, 0] + c * o[:, 1]
                ro[:, 2] = o[:, 2]
                dro = np.empty_like(o)
                dro[:, 0] = -s * o[:, 0] - c * o[:, 1]
                dro[:, 1] = c * o[:, 0] - s * o[:, 1]
                dro[:, 2] = 0.0
                flat = ro.copy()
                flat[:, 2] = 0.0
                rows[idx, 0:3] = lp + ro
                rows[idx, 3:6] = lv + h.rate * dro
                rows[idx, 6:9] = la + h.accel * dro - h.rate**2 * flat
            else:
                raise ValueError(f"frame {self.form.frame!r}: allowed 'world', 'leader_heading'")
        for i in others:
            p, v, a = self._fn[i](t)
            rows[i, 0:3] = p
            rows[i, 3:6] = v
            rows[i, 6:9] = a

    def update(
        self,
        t: float,
        team_states: Sequence[VehicleState | None],
        obstacle_tracks: Mapping[str, tuple[float, Sequence[float]]] | None = None,
    ) -> list[PositionReference]:
        """References for every team vehicle at time t.

        Parameters
        ----------
        t : float
            Simulation time [s]; calls must not go back in time.
        team_states : sequence of VehicleState (or None where none has arrived yet)
            One per team vehicle, in scenario order. Only the leader's position is used: it
            drives the detection of stationary obstacles (its reference stands in while it is
            missing or not finite).
        obstacle_tracks : mapping name -> (t_report [s], position NED (3,) [m]), optional
            The latest decoded position report of each moving obstacle (e.g. from its
            GLOBAL_POSITION_INT). A report older than or equal to the last one seen is ignored.

        Returns
        -------
        list of PositionReference
            In scenario order; yaw is each vehicle's start yaw.
        """
        # one fresh array for all: every reference owns its rows, nothing aliases planner state
        rows = np.array(self._references(t, team_states, obstacle_tracks), dtype=float)
        yaw = self._yaw
        return [PositionReference(row[0], row[1], row[2], yaw[i], 0.0) for i, row in enumerate(rows)]

    def update_values(
        self,
        t: float,
        team_states: Sequence[VehicleState | None],
        obstacle_tracks: Mapping[str, tuple[float, Sequence[float]]] | None = None,
    ) -> list[tuple[float, ...]]:
        """:meth:`update` as plain floats, for the team's hot path: per vehicle the 11 floats
        of ``PositionReference.values()`` (the same numbers)."""
        refs = self._references(t, team_states, obstacle_tracks)
        rows = np.array(refs, dtype=float).reshape(len(refs), 9).tolist()
        yaw = self._yaw
        return [(*row, yaw[i], 0.0) for i, row in enumerate(rows)]

    def update_array(
        self,
        t: float,
        team_states: Sequence[VehicleState | None],
        obstacle_tracks: Mapping[str, tuple[float, Sequence[float]]] | None = None,
    ) -> np.ndarray:
        """:meth:`update_values` as one (n, 11) float64 array (row ``i``: vehicle ``i``'s 11
        floats, the same numbers), the team's rigid slots computed for all followers at once."""
        n = len(self.team)
        rows = np.empty((n, 11))
        refs = self._references(t, team_states, obstacle_tracks, rows)
        if refs is not None:
            rows[:, 0:9] = np.array(refs, dtype=float).reshape(n, 9)
        rows[:, 9] = self._yaw
        rows[:, 10] = 0.0
        return rows

    def _sensed_leader(self, t: float, state: VehicleState | None) -> Sequence[float]:
        """The leader's position NED [m]: its state, or its reference when the state is missing or bad."""
        pos = state.position if state is not None else None
        if isinstance(pos, np.ndarray) and pos.shape == (3,) and pos.dtype == np.float64:
            xyz = pos.tolist()
        else:
            arr = np.asarray(pos if pos is not None else (math.nan,) * 3, dtype=float)
            xyz = arr.tolist() if arr.shape == (3,) else [math.nan] * 3
        if not all(math.isfinite(v) for v in xyz):
            return self.path(t).position  # sense with the reference when the state is bad
        return xyz

    def _climb(self, t: float, refs: list[list[np.ndarray]]) -> None:
        if self.climb_time <= 0.0:
            return
        lam, d1, d2 = smoothstep5(t / self.climb_time)
        if lam >= 1.0:
            return
        d1 /= self.climb_time
        d2 /= self.climb_time**2
        for i, r in enumerate(refs):
            z0 = self._z_start[i]
            zf, vzf, azf = r[0][2], r[1][2], r[2][2]
            r[0] = r[0].copy()
            r[1] = r[1].copy()
            r[2] = r[2].copy()
            r[0][2] = z0 + lam * (zf - z0)
            r[1][2] = lam * vzf + d1 * (zf - z0)
            r[2][2] = lam * azf + 2 * d1 * vzf + d2 * (zf - z0)
