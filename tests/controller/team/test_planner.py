"""The team planner on a kinematic team that tracks its references perfectly.

Every vehicle sits exactly on its position reference each step, so what is checked is the
planner's own guarantee: velocity limits, separation between members and from obstacles,
clearance of stationary obstacles, the return to the triangle, determinism.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

from quadcosim.controller.team.avoidance import circumscribed_circle, distance_to_rectangle
from quadcosim.controller.team.path import obstacle_pilot_path
from quadcosim.controller.team.planner import TeamPlanner
from quadcosim.controller.laws.types import VehicleState
from quadcosim.core.schema.scenario import Scenario, load_scenario, parse_scenario

SCENARIOS = Path(__file__).resolve().parents[3] / "scenarios"
DT = 0.02  # s; the planner's laws do not depend on the step, only its filters are integrated


@dataclass
class Flight:
    t: np.ndarray  # (k,)
    pos: np.ndarray  # (k, n, 3)
    vel: np.ndarray  # (k, n, 3)
    obstacles: np.ndarray  # (k, m, 3) true positions of moving obstacles
    modes: list[str]
    planner: TeamPlanner


def fly(sc: Scenario, dt: float = DT, report_period: float = 0.1, duration: float | None = None) -> Flight:
    planner = TeamPlanner(sc)
    pilots = [obstacle_pilot_path(m) for m in sc.moving_obstacles]
    pos = np.array([v.position for v in sc.team], dtype=float)
    every = max(1, round(report_period / dt))
    T, P, V, O, modes = [], [], [], [], []
    steps = int(round((duration or sc.duration) / dt)) + 1
    for k in range(steps):
        t = k * dt
        states = [VehicleState(t, pos[i], np.zeros(3), np.zeros(3), np.zeros(3)) for i in range(len(sc.team))]
        truth = [p(t).position for p in pilots]
        reports = {m.name: (t, truth[j]) for j, m in enumerate(sc.moving_obstacles)} if k % every == 0 else {}
        refs = planner.update(t, states, reports)
        pos = np.array([r.position for r in refs])
        T.append(t)
        P.append(pos)
        V.append([r.velocity for r in refs])
        O.append(truth)
        modes.append(planner.mode)
    return Flight(np.array(T), np.array(P), np.array(V), np.array(O).reshape(len(T), len(pilots), 3), modes, planner)


def min_member_distance(f: Flight) -> float:
    n = f.pos.shape[1]
    return min(float(np.linalg.norm(f.pos[:, i] - f.pos[:, j], axis=1).min()) for i in range(n) for j in range(i + 1, n))


def check_smooth_and_limited(f: Flight, sc: Scenario) -> None:
    limit = sc.path.velocity_limit
    assert np.abs(f.vel).max() <= limit + 1e-6
    # no reference jumps: each step moves at most limit·dt per axis (plus rounding)
    assert np.abs(np.diff(f.pos, axis=0)).max() <= limit * DT * 1.05
    # velocity continuous: bounded change per step
    assert np.abs(np.diff(f.vel, axis=0)).max() < 0.05


def compressed(modes: list[str]) -> list[str]:
    out: list[str] = []
    for m in modes:
        if not out or out[-1] != m:
            out.append(m)
    return out


def test_scenario1_converges_to_the_paper_triangle() -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario1.toml")
    f = fly(sc)
    check_smooth_and_limited(f, sc)
    leader, f1, f2 = f.pos[-1]
    np.testing.assert_allclose(f1 - leader, [-5.0, 5.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(f2 - leader, [-5.0, -5.0, 0.0], atol=1e-9)
    assert np.linalg.norm(f1 - f2) == pytest.approx(10.0)
    np.testing.assert_allclose(leader, [75.0, 0.0, -10.0], atol=1e-9)
    np.testing.assert_allclose(f.pos[:, :, 2], -10.0)  # constant altitude
    assert min_member_distance(f) >= sc.avoidance.member_distance
    assert compressed(f.modes) == ["formation"]


def test_static_obstacle_line_bypass_and_back_to_triangle() -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario2_static.toml")
    f = fly(sc)
    check_smooth_and_limited(f, sc)
    assert compressed(f.modes) == ["formation", "line", "bypass", "resume", "formation"]
    kinds = [e.kind for e in f.planner.events]
    assert kinds[:5] == ["formation", "obstacle_detected", "bypass_planned", "line_formation", "bypass_started"]
    ob = sc.obstacles[0]
    detected = next(e for e in f.planner.events if e.kind == "obstacle_detected")
    k = int(round(detected.t / DT))
    # detected when the obstacle entered the leader's 20 m safety zone (not before); the state
    # the planner sees at step k is where the vehicle went at step k − 1
    d_at = distance_to_rectangle(f.pos[k - 1, 0], ob.x_min, ob.x_max, ob.y_min, ob.y_max)
    d_before = distance_to_rectangle(f.pos[k - 2, 0], ob.x_min, ob.x_max, ob.y_min, ob.y_max)
    assert d_at <= 20.0 < d_before
    # every member stays outside the circle of radius R_c + δ_d (so δ_d off the rectangle)
    circle = circumscribed_circle(ob.x_min, ob.x_max, ob.y_min, ob.y_max)
    R = circle.radius + sc.avoidance.safety_distance
    centre_dist = np.linalg.norm(f.pos[:, :, :2] - np.asarray(circle.center), axis=2)
    assert centre_dist.min() >= R * (1 - 1e-9)
    assert centre_dist[:, 0].min() == pytest.approx(R, rel=1e-3)  # the leader flies the arc
    for i in range(3):
        rect = min(distance_to_rectangle(p, ob.x_min, ob.x_max, ob.y_min, ob.y_max) for p in f.pos[:, i])
        assert rect >= sc.avoidance.safety_distance - 1e-6
    # the bypass goes on the side away from the centre (centre at y = -1: left, so pass right)
    assert f.pos[:, 0, 1].max() > 5.0 and f.pos[:, 0, 1].min() >= -1e-9
    # in line: single file 10 m apart along the path, before the bypass starts
    k_line = f.modes.index("bypass")
    leader, f1, f2 = f.pos[k_line]
    assert np.linalg.norm(f1 - leader) == pytest.approx(10.0, abs=1e-6)
    assert np.linalg.norm(f2 - leader) == pytest.approx(20.0, abs=1e-6)
    # back in the triangle at the end
    leader, f1, f2 = f.pos[-1]
    np.testing.assert_allclose(f1 - leader, [-5.0, 5.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(f2 - leader, [-5.0, -5.0, 0.0], atol=1e-6)
    assert min_member_distance(f) >= sc.avoidance.member_distance


@pytest.mark.parametrize("tie_side, sign", [("right", 1.0), ("left", -1.0)])
def test_path_through_the_centre_takes_the_tie_side(tie_side: str, sign: float) -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario2_static.toml")
    data = copy.deepcopy(_as_dict(sc))
    data["obstacles"][0].update(y_min=-2.0, y_max=2.0)
    data["avoidance"]["tie_side"] = tie_side
    sc2 = parse_scenario(data)
    f = fly(sc2, duration=60.0)
    lateral = f.pos[:, 0, 1]
    assert (lateral * sign).max() > 10.0 and (lateral * sign).min() >= -1e-9
    circle = circumscribed_circle(30.0, 40.0, -2.0, 2.0)
    d = np.linalg.norm(f.pos[:, :, :2] - np.asarray(circle.center), axis=2)
    assert d.min() >= (circle.radius + sc2.avoidance.safety_distance) * (1 - 1e-9)


def test_obstacle_beside_the_corridor_is_left_alone() -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario2_static.toml")
    data = _as_dict(sc)
    # 15 m off the path: inside the 20 m safety zone, but the enlarged circle (R = 10.4 m)
    # misses the triangle's 5 m half-width
    data["obstacles"][0].update(y_min=15.0, y_max=19.0)
    f = fly(parse_scenario(data), duration=40.0)
    assert set(f.modes) == {"formation"}
    assert [e.kind for e in f.planner.events][-1] == "obstacle_clear"


def test_obstacle_clear_of_the_leader_but_not_of_the_triangle_gives_a_line_without_detour() -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario2_static.toml")
    data = _as_dict(sc)
    # centre 11 m to the right: the leader's path misses R = 10.4 m, the +5 m follower would not
    data["obstacles"][0].update(y_min=9.0, y_max=13.0)
    sc2 = parse_scenario(data)
    f = fly(sc2)
    kinds = [e.kind for e in f.planner.events]
    assert "line_formation" in kinds and "bypass_planned" not in kinds
    np.testing.assert_allclose(f.pos[:, 0, 1], 0.0, atol=1e-9)  # the leader keeps its path
    circle = circumscribed_circle(30.0, 40.0, 9.0, 13.0)
    d = np.linalg.norm(f.pos[:, :, :2] - np.asarray(circle.center), axis=2)
    assert d.min() >= circle.radius + sc2.avoidance.safety_distance - 1e-9
    leader, f1, f2 = f.pos[-1]
    np.testing.assert_allclose(f1 - leader, [-5.0, 5.0, 0.0], atol=1e-6)


def test_moving_obstacles_keep_the_protected_distance() -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario2_moving.toml")
    f = fly(sc)
    check_smooth_and_limited(f, sc)
    d = np.linalg.norm(f.pos[:, :, None, :] - f.obstacles[:, None, :, :], axis=3)
    assert d.min() >= sc.avoidance.protected_distance
    # without avoidance the team would have hit both
    ref_only = fly(_without_tracks(sc), duration=sc.duration)
    d0 = np.linalg.norm(ref_only.pos[:, :, None, :] - f.obstacles[:, None, :, :], axis=3)
    assert d0[:, :, 0].min() < 1.0 and d0[:, :, 1].min() < 1.0
    assert min_member_distance(f) >= sc.avoidance.member_distance
    assert "evasion_started" in [e.kind for e in f.planner.events]
    # the lateral offset is bounded and applied to the whole team (shape unchanged)
    k = int(np.argmax(np.abs(f.pos[:, 0, 1])))
    np.testing.assert_allclose(f.pos[k, 1] - f.pos[k, 0], [-5.0, 5.0, 0.0], atol=1e-6)
    assert np.abs(f.pos[:, 0, 1]).max() <= sc.avoidance.max_offset


def test_planner_is_deterministic() -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario2_moving.toml")
    a = fly(sc, duration=30.0)
    b = fly(sc, duration=30.0)
    assert np.array_equal(a.pos, b.pos) and np.array_equal(a.vel, b.vel)
    assert a.planner.events == b.planner.events


def test_takeoff_climbs_smoothly_then_flies_the_triangle() -> None:
    sc = load_scenario(SCENARIOS / "takeoff.toml")
    f = fly(sc)
    check_smooth_and_limited(f, sc)
    np.testing.assert_allclose(f.pos[0, :, 2], 0.0)
    np.testing.assert_allclose(f.pos[-1, :, 2], -10.0)
    k_climb = int(round(f.planner.climb_time / DT))
    # no horizontal motion of the followers while they climb
    np.testing.assert_allclose(f.pos[:k_climb, 1:, :2], f.pos[:1, 1:, :2].repeat(k_climb, axis=0), atol=1e-9)
    leader, f1, f2 = f.pos[-1]
    np.testing.assert_allclose(f1 - leader, [-5.0, 5.0, 0.0], atol=1e-9)


def test_leader_heading_frame_turns_the_formation_with_the_path() -> None:
    data = {
        "name": "turn", "duration": 90.0,
        "formation": {"frame": "leader_heading"},
        "path": {"kind": "waypoints", "waypoints": [[40.0, 0.0], [40.0, 60.0]], "speed": 1.0},
        "team": [
            {"name": "leader", "role": "leader", "position": [0.0, 0.0]},
            {"name": "f1", "role": "follower", "position": [-5.0, 5.0]},
            {"name": "f2", "role": "follower", "position": [-5.0, -5.0]},
        ],
    }
    sc = parse_scenario(data)
    f = fly(sc)
    check_smooth_and_limited(f, sc)
    leader, f1, f2 = f.pos[-1]  # heading east at the end: behind is west (−y), right is south (−x)
    np.testing.assert_allclose(f1 - leader, [-5.0, -5.0, 0.0], atol=1e-3)
    np.testing.assert_allclose(f2 - leader, [5.0, -5.0, 0.0], atol=1e-3)


def test_bad_calls_raise_clear_errors() -> None:
    sc = load_scenario(SCENARIOS / "paper_scenario1.toml")
    planner = TeamPlanner(sc)
    state = VehicleState(0.0, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3))
    with pytest.raises(ValueError, match="team_states has 1 states; the scenario's team has 3"):
        planner.update(0.0, [state], {})
    planner.update(1.0, [state] * 3, {})
    with pytest.raises(ValueError, match="time went back"):
        planner.update(0.5, [state] * 3, {})
    with pytest.raises(ValueError, match="t must be finite"):
        planner.update(math.nan, [state] * 3, {})
    bad = VehicleState(1.1, np.full(3, math.nan), np.zeros(3), np.zeros(3), np.zeros(3))
    refs = planner.update(1.1, [bad, state, state], {"u": (1.1, [math.nan, 0.0, 0.0])})
    refs += planner.update(1.2, [None, state, state], {"u": (1.2, "garbage")})  # type: ignore[list-item]
    assert all(np.all(np.isfinite(r.position)) for r in refs)


def _as_dict(sc: Scenario) -> dict:
    from quadcosim.core.schema.scenario import scenario_to_dict

    return copy.deepcopy(scenario_to_dict(sc))


def _without_tracks(sc: Scenario) -> Scenario:
    data = _as_dict(sc)
    data["moving_obstacles"] = []
    return parse_scenario(data)


# -- the vectorised step ------------------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper_scenario1", "paper_scenario2_static", "takeoff", "paper_disturbance"])
def test_update_array_equals_update_values_bit_for_bit(name):
    """The team's references as one array (rigid slots of all followers at once) are the
    numbers of update_values, through joins, climbs, line formation and bypasses."""
    from pathlib import Path

    from quadcosim.core.schema.scenario import load_scenario

    sc = load_scenario(Path(__file__).resolve().parents[3] / "scenarios" / f"{name}.toml")
    a, b = TeamPlanner(sc), TeamPlanner(sc)
    states = [None] * len(sc.team)
    for k in range(0, sc.steps, 3):
        t = k * sc.dt
        assert [tuple(r) for r in b.update_array(t, states).tolist()] == a.update_values(t, states), t
    assert a.mode == b.mode and a.events == b.events


def test_update_array_equals_update_values_for_a_large_heading_frame_team_and_commands():
    """A 30-vehicle team in the leader's heading frame on a turning path, with a ground
    station's leader target and formation change: the same numbers either way."""
    from quadcosim.core.schema.scenario import default_triangle_offsets, load_scenario, parse_scenario, scenario_to_dict
    from pathlib import Path

    base = load_scenario(Path(__file__).resolve().parents[3] / "scenarios" / "paper_scenario1.toml")
    data = scenario_to_dict(base)
    offsets = default_triangle_offsets(29, 5.0)
    data["formation"]["offsets"] = [list(o[:2]) for o in offsets]
    data["formation"]["frame"] = "leader_heading"
    data["team"] = [{"name": "leader", "role": "leader", "position": [0.0, 0.0]}] + [
        {"name": f"f{k}", "role": "follower", "position": [o[0] + 0.5, o[1]]} for k, o in enumerate(offsets)]
    sc = parse_scenario(data, "team of 30")
    a, b = TeamPlanner(sc), TeamPlanner(sc)
    states = [None] * len(sc.team)
    for k in range(0, 6000, 2):
        t = k * sc.dt
        if k == 3000:
            for p in (a, b):
                p.set_leader_target(t, (40.0, 10.0, -12.0), yaw=0.3)
        if k == 4000:
            for p in (a, b):
                assert p.set_formation(t, spacing=7.0) is None
        assert [tuple(r) for r in b.update_array(t, states).tolist()] == a.update_values(t, states), t
