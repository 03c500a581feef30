"""Leader path references: geometry, corner arcs, speed profile, limits and continuity."""

from __future__ import annotations

import math

import numpy as np
import pytest

from quadcosim.controller.team.path import (
    Arc,
    Geometry,
    Line,
    PathReference,
    SpeedProfile,
    leader_path,
    obstacle_pilot_path,
    polyline,
)
from quadcosim.core.schema.scenario import parse_scenario

DT = 0.01


def sample(ref: PathReference, t_end: float, dt: float = DT) -> tuple[np.ndarray, ...]:
    ts = np.arange(0.0, t_end, dt)
    samples = [ref(float(t)) for t in ts]
    return (ts, np.array([s.position for s in samples]), np.array([s.velocity for s in samples]),
            np.array([s.acceleration for s in samples]))


def test_line_and_arc_points() -> None:
    line = Line((1.0, 2.0), (4.0, 6.0))
    assert line.length == 5.0
    p, t, k = line.point(2.5)
    np.testing.assert_allclose(p, [2.5, 4.0])
    np.testing.assert_allclose(t, [0.6, 0.8])
    assert k == 0.0
    arc = Arc((0.0, 0.0), 2.0, 0.0, math.pi / 2)  # from (2, 0) to (0, 2): a right turn in NED
    assert arc.length == pytest.approx(math.pi)
    p, t, k = arc.point(arc.length)
    np.testing.assert_allclose(p, [0.0, 2.0], atol=1e-12)
    np.testing.assert_allclose(t, [-1.0, 0.0], atol=1e-12)
    assert k == 0.5


def test_geometry_rejects_gaps() -> None:
    with pytest.raises(ValueError, match="do not join"):
        Geometry([Line((0, 0), (1, 0)), Line((2, 0), (3, 0))])


def test_polyline_corner_is_a_tangent_arc_of_the_corner_radius() -> None:
    g = polyline([(0, 0), (20, 0), (20, 20)], corner_radius=5.0)
    kinds = [type(p).__name__ for p in g.primitives]
    assert kinds == ["Line", "Arc", "Line"]
    arc = g.primitives[1]
    assert arc.radius == 5.0
    np.testing.assert_allclose(arc.center, (15.0, 5.0))
    # length: two legs shortened by r plus a quarter circle
    assert g.length == pytest.approx(2 * 15.0 + math.pi * 5.0 / 2)
    # the tangent is continuous along the whole path
    ss = np.linspace(0.0, g.length, 4001)
    tangents = np.array([g.point(float(s))[1] for s in ss])
    assert np.max(np.linalg.norm(np.diff(tangents, axis=0), axis=1)) < 2 * (ss[1] - ss[0]) / 5.0


def test_polyline_shrinks_a_corner_radius_that_does_not_fit() -> None:
    g = polyline([(0, 0), (4, 0), (4, 4), (8, 4)], corner_radius=10.0)
    radii = [p.radius for p in g.primitives if isinstance(p, Arc)]
    assert all(r == pytest.approx(2.0) for r in radii)  # half of the 4 m middle leg per corner


def test_speed_profile_ramps_cruises_and_stops_exactly() -> None:
    prof = SpeedProfile(t0=2.0, s0=0.0, v0=0.0, cruise=1.5, accel=0.3, s_end=60.0)
    assert prof(0.0) == (0.0, 0.0, 0.0)  # holds before t0
    t_up = 1.5 * 1.5 / 0.3
    s, sd, sdd = prof(2.0 + t_up / 2)
    assert sd == pytest.approx(0.75) and sdd == pytest.approx(0.3)  # peak acceleration mid-ramp
    assert prof(2.0 + t_up)[1] == pytest.approx(1.5)
    t_end = prof.end_time()
    assert prof(t_end + 1.0) == (60.0, 0.0, 0.0)
    assert prof(t_end - 1e-9)[0] == pytest.approx(60.0, abs=1e-6)
    # travelled distance = speed integrated
    ts = np.linspace(0.0, t_end + 1, 20001)
    sds = np.array([prof(float(t))[1] for t in ts])
    assert np.trapezoid(sds, ts) == pytest.approx(60.0, rel=1e-4)


def test_short_path_lowers_the_cruise_speed() -> None:
    prof = SpeedProfile(0.0, 0.0, 0.0, cruise=2.0, accel=0.3, s_end=4.0)
    peak = max(prof(float(t))[1] for t in np.linspace(0, prof.end_time(), 2001))
    assert peak < 2.0
    assert prof(prof.end_time())[0] == pytest.approx(4.0)


def test_velocity_per_axis_within_limit_and_references_continuous() -> None:
    g = polyline([(0, 0), (30, 0), (40, 25), (10, 40)], corner_radius=5.0)
    prof = SpeedProfile(1.0, 0.0, 0.0, 1.8, 0.4, g.length)
    ref = PathReference(g, prof, altitude=10.0)
    ts, P, V, A = sample(ref, prof.end_time() + 2.0)
    assert np.all(np.abs(V) <= 1.8 + 1e-9)
    assert np.all(P[:, 2] == -10.0) and np.all(V[:, 2] == 0.0)
    # velocity is the derivative of position (no jumps), acceleration bounded by a + v²/r
    fd = np.diff(P, axis=0) / DT
    np.testing.assert_allclose(fd, 0.5 * (V[1:] + V[:-1]), atol=2e-3)
    assert np.max(np.linalg.norm(np.diff(V, axis=0), axis=1)) < (0.4 + 1.8**2 / 5.0) * DT * 1.01
    assert np.max(np.linalg.norm(A, axis=1)) <= math.hypot(0.4, 1.8**2 / 5.0) + 1e-9
    np.testing.assert_allclose(P[-1, :2], [10.0, 40.0], atol=1e-9)


def test_replan_keeps_position_and_velocity_continuous() -> None:
    g = polyline([(0, 0), (100, 0)], 5.0)
    ref = PathReference(g, SpeedProfile(0.0, 0.0, 0.0, 1.5, 0.3, g.length), 10.0)
    t = 20.0
    now = ref(t)
    detour = [Line((now.position[0], 0.0), (now.position[0] + 10.0, 0.0)),
              Arc((now.position[0] + 10.0, 5.0), 5.0, -math.pi / 2, math.pi / 2)]
    geom = g.splice(now.s, detour, g.length)
    new = ref.replan(t, geom)
    after = new(t)
    np.testing.assert_allclose(after.position, now.position)
    np.testing.assert_allclose(after.velocity, now.velocity)
    # arc length before the splice is unchanged
    np.testing.assert_allclose(new.geometry.point(now.s - 7.0)[0], g.point(now.s - 7.0)[0])


def test_points_behind_the_start_extend_the_first_leg() -> None:
    g = polyline([(0, 0), (0, 10)], 5.0)  # due east
    np.testing.assert_allclose(g.point(-4.0)[0], [0.0, -4.0])
    np.testing.assert_allclose(g.point(14.0)[0], [0.0, 14.0])


def test_leader_path_of_a_scenario_starts_at_the_leader() -> None:
    sc = parse_scenario({
        "name": "p", "duration": 60.0,
        "path": {"kind": "waypoints", "waypoints": [[30.0, 0.0], [30.0, 30.0]], "speed": 1.0, "start_time": 3.0},
        "team": [{"name": "l", "role": "leader", "position": [2.0, 1.0]}],
    })
    ref = leader_path(sc)
    np.testing.assert_allclose(ref(0.0).position, [2.0, 1.0, -10.0])
    np.testing.assert_allclose(ref(3.0).position, [2.0, 1.0, -10.0])  # holds until start_time
    assert ref(4.0).position[0] > 2.0


def test_obstacle_pilot_path_hovers_then_flies_its_waypoints() -> None:
    sc = parse_scenario({
        "name": "p", "duration": 60.0,
        "team": [{"name": "l", "role": "leader", "position": [0.0, 0.0]}],
        "path": {"waypoints": [[10.0, 0.0]]},
        "moving_obstacles": [{"name": "u", "waypoints": [[50.0, 0.0], [0.0, 0.0]], "speed": 1.0,
                              "start_time": 5.0, "altitude": 12.0}],
    })
    ref = obstacle_pilot_path(sc.moving_obstacles[0])
    np.testing.assert_allclose(ref(4.0).position, [50.0, 0.0, -12.0])
    ts, P, V, _ = sample(ref, ref.end_time + 1.0, dt=0.05)
    assert np.all(np.abs(V) <= 1.0 + 1e-9)
    np.testing.assert_allclose(P[-1], [0.0, 0.0, -12.0], atol=1e-9)
