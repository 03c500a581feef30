"""The team's command interface: planner commands (leader target, hold, formation, path resume)
and the ground-station commands of the leader and the followers (TeamCommander)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation.fleet import TeamCommander
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.vehicle_api import LandedState, ManualInput, OffboardSetpoint
from quadcosim.controller.team.planner import TeamPlanner
from quadcosim.core.schema.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[3] / "scenarios" / "paper_scenario1.toml"
DT = 0.004


@pytest.fixture
def scenario():
    return load_scenario(SCENARIO)


def run(planner: TeamPlanner, t0: float, t1: float, every=None):
    """Step the planner from t0 to t1; return the last references and the leader's (t, p, v, a)."""
    trace = []
    refs = None
    for k in range(int(round((t1 - t0) / DT)) + 1):
        t = t0 + k * DT
        refs = planner.update(t, [None] * len(planner.team))
        r = refs[planner.leader]
        trace.append((t, r.position.copy(), r.velocity.copy(), r.acceleration.copy()))
        if every is not None:
            every(t, refs)
    return refs, trace


def test_commanded_leader_flies_to_its_target_within_the_limits(scenario):
    planner = TeamPlanner(scenario)
    run(planner, 0.0, 20.0)  # the followers have joined (join_time 15 s)
    target = np.array([40.0, -6.0, -12.0])
    planner.set_leader_target(20.0 + DT, target)
    assert planner.commanded and planner.mode == "commanded"
    refs, trace = run(planner, 20.0 + DT, 60.0)
    v = np.array([tr[2] for tr in trace])
    assert np.hypot(v[:, 0], v[:, 1]).max() <= planner.command_speed + 1e-9
    assert v[:, 2].min() >= -planner.command_climb - 1e-9
    dv = np.linalg.norm(np.diff(v, axis=0), axis=1)
    assert dv.max() <= planner.command_accel * DT + 1e-9
    lead = refs[planner.leader].position
    assert lead == pytest.approx(target, abs=1e-3)
    for i, offset in zip(planner.followers, ([-5.0, 5.0, 0.0], [-5.0, -5.0, 0.0])):
        assert refs[i].position - lead == pytest.approx(offset, abs=1e-9)  # the triangle about the leader


def test_hold_and_resume_return_to_the_path_where_it_was_left(scenario):
    planner = TeamPlanner(scenario)
    run(planner, 0.0, 10.0)
    s_left = planner.path.profile(10.0 + DT)[0]
    planner.set_leader_target(10.0 + DT, [5.0, 8.0, -10.0])
    run(planner, 10.0 + DT, 30.0)
    planner.hold(30.0 + DT)
    _, held = run(planner, 30.0 + DT, 32.0)
    assert np.linalg.norm(held[-1][1] - held[0][1]) < 0.3  # stops within its braking distance
    assert planner.resume_path(32.0 + DT)
    _, back = run(planner, 32.0 + DT, 60.0)
    assert not planner.commanded and planner.mode == "formation"
    rejoined = planner.events[-1]
    assert rejoined.kind == "formation" and f"s = {s_left:.1f} m" in rejoined.detail
    steps = np.array([np.linalg.norm(b[1] - a[1]) for a, b in zip(back, back[1:])])
    assert steps.max() < 2.0 * DT * 1.01  # no jump: at most the velocity limit per step
    assert back[-1][1][0] > planner.path.at_arc(s_left).position[0] + 5.0  # on along the path
    assert not planner.resume_path(60.0 + DT)  # not commanded any more


def test_formation_changes_spacing_and_shape(scenario):
    planner = TeamPlanner(scenario)
    run(planner, 0.0, 20.0)
    assert planner.spacing == pytest.approx(math.hypot(5.0, 5.0))
    assert planner.set_formation(20.0 + DT, None, 10.0) is None
    refs, _ = run(planner, 20.0 + DT, 50.0)
    lead = refs[planner.leader].position
    k = 10.0 / math.hypot(5.0, 5.0)
    assert refs[1].position - lead == pytest.approx([-5.0 * k, 5.0 * k, 0.0], abs=1e-6)
    planner.set_leader_target(50.0 + DT, lead)
    assert planner.set_formation(50.0 + 2 * DT, "line", 4.0) is None
    refs, _ = run(planner, 50.0 + 2 * DT, 80.0)
    lead = refs[planner.leader].position
    # a commanded single file is a row behind the leader's heading (north here)
    assert refs[1].position - lead == pytest.approx([-4.0, 0.0, 0.0], abs=1e-6)
    assert refs[2].position - lead == pytest.approx([-8.0, 0.0, 0.0], abs=1e-6)
    assert planner.shape == "line" and planner.spacing == 4.0
    assert "must be > 0" in planner.set_formation(80.0, None, -1.0)
    assert "unknown" in planner.set_formation(80.0, "circle")
    with pytest.raises(ValueError, match="finite"):
        planner.set_leader_target(80.0, [math.nan, 0.0, 0.0])


def _team(scenario):
    planner = TeamPlanner(scenario)
    team = TeamCommander(planner, scenario)
    return planner, team, team.leader_commands(), team.follower_commands(2)


def _fly(planner, team, t0, t1, states):
    """Step planner and commander with the given states function ``states(t, refs) -> positions``."""
    positions = [np.array(v.position, dtype=float) for v in planner.team]
    for k in range(int(round((t1 - t0) / DT)) + 1):
        t = t0 + k * DT
        refs = planner.update(t, [None] * len(planner.team))
        positions = states(t, refs, positions)
        for i, p in enumerate(positions):
            team.step(i, t, p, np.zeros(3))
    return t1


def test_followers_refuse_flight_commands_and_pass_formation_ones(scenario):
    planner, team, leader, follower = _team(scenario)
    for outcome in (follower.takeoff(5.0), follower.land(), follower.disarm(False), follower.set_mode(4, 3),
                    follower.offboard_setpoint(OffboardSetpoint(position=np.zeros(3))),
                    follower.manual_input(ManualInput(0.5, 0.0, 0.5, 0.0)), follower.mission_set_current(0)):
        assert outcome.result == mavlink.MAV_RESULT_DENIED and "sysid 2 is a follower: command sysid 1" == outcome.reason
    assert follower.arm(False).accepted  # the team is armed already
    assert follower.formation_shape(1, 6.0).accepted and planner.shape == "line" and planner.spacing == 6.0
    assert follower.formation_stop().accepted and planner.commanded
    assert not planner.set_formation(0.0, "circle") is None
    assert team.formation_shape(7, math.nan).result == mavlink.MAV_RESULT_DENIED


def test_land_disarms_the_leader_then_each_follower_on_the_ground(scenario):
    planner, team, leader, _ = _team(scenario)
    t = _fly(planner, team, 0.0, 1.0, lambda t, refs, ps: [r.position.copy() for r in refs])
    assert leader.disarm(False).result == mavlink.MAV_RESULT_DENIED  # in air
    assert leader.land().accepted and planner.commanded
    assert team.snapshot_fields(0)["landed_state"] == LandedState.LANDING
    assert planner.leader_target[2] == 0.0  # down to the ground under the leader

    def down(t, refs, ps):  # the leader is on the ground at once, the followers 4 s later
        out = [r.position.copy() for r in refs]
        out[0][2] = 0.0
        if t > 5.0:
            out[1][2] = out[2][2] = 0.0
        return out

    _fly(planner, team, t + DT, 2.0, down)
    assert planner.armed == [True, True, True]  # on the ground, disarming COM_DISARM_LAND (2 s) later
    _fly(planner, team, 2.0 + DT, 4.0, down)
    assert planner.armed == [False, True, True]
    _fly(planner, team, 4.0 + DT, 6.0, down)
    assert planner.armed == [False, False, False]
    assert [team.snapshot_fields(i)["landed_state"] for i in range(3)] == [LandedState.ON_GROUND] * 3
    assert leader.arm(False).accepted and planner.armed == [True, True, True]
    assert leader.takeoff(4.0).accepted
    assert planner.leader_target[2] == pytest.approx(-4.0)
    assert leader.disarm(True).accepted and planner.armed == [False] * 3  # forced, as PX4 param2 21196


def test_joystick_moves_the_leader_target(scenario):
    planner, team, leader, _ = _team(scenario)
    t = _fly(planner, team, 0.0, 0.5, lambda t, refs, ps: [r.position.copy() for r in refs])
    assert leader.set_mode(MainMode.POSCTL, 0).accepted
    start = planner.leader_target.copy()
    assert leader.manual_input(ManualInput(pitch=1.0, roll=0.0, throttle=0.5, yaw=0.0)).accepted
    _fly(planner, team, t + DT, t + 1.0, lambda t, refs, ps: ps)
    moved = planner.leader_target - start
    assert moved[0] == pytest.approx(team.pilot.manual_speed * 1.0, rel=0.02) and abs(moved[1]) < 1e-9
    assert team.snapshot_fields(1)["main_mode"] == MainMode.POSCTL  # followers show the team's mode
    assert leader.set_mode(MainMode.AUTO, AutoSubMode.LOITER).accepted


def test_scenario_flies_until_a_command(scenario):
    planner, team, leader, _ = _team(scenario)
    fields = team.snapshot_fields(0)
    assert (fields["main_mode"], fields["sub_mode"]) == (MainMode.AUTO, AutoSubMode.MISSION) and fields["armed"]
    assert leader.set_mode(MainMode.AUTO, AutoSubMode.MISSION).accepted and not planner.commanded
    assert leader.arm(False).accepted and not planner.commanded  # armed already: nothing changes
    assert leader.formation_start().accepted and not planner.commanded


def test_the_path_is_the_leaders_mission(scenario, port_offset):
    from quadcosim.controller.groundstation.fleet import preload_path_mission
    from quadcosim.controller.groundstation.link import GroundLink

    planner, team, leader, _ = _team(scenario)
    with GroundLink(1, leader, port_offset) as link:
        assert preload_path_mission(link, team, scenario) == 2 and link.mission.count == 2
        assert team.pilot.mission[1].position == pytest.approx([75.0, 0.0, -10.0], abs=0.02)  # 75 m north at 10 m
        assert leader.set_mode(MainMode.AUTO, AutoSubMode.MISSION).accepted and not planner.commanded
        assert leader.land().accepted and planner.commanded
        assert leader.set_mode(MainMode.AUTO, AutoSubMode.MISSION).accepted  # back to the path
        assert planner.rejoining and team.pilot.sub == AutoSubMode.MISSION


def test_takeoff_in_the_air_climbs_then_holds(scenario):
    planner, team, leader, _ = _team(scenario)
    t = _fly(planner, team, 0.0, 0.5, lambda t, refs, ps: [r.position.copy() for r in refs])
    assert leader.takeoff(12.0).accepted and team.pilot.sub == AutoSubMode.TAKEOFF
    assert planner.leader_target[2] == pytest.approx(-12.0)
    _fly(planner, team, t + DT, t + 6.0, lambda t, refs, ps: [r.position.copy() for r in refs])
    assert team.snapshot_fields(0)["sub_mode"] == AutoSubMode.LOITER and planner.leader_target[2] == pytest.approx(-12.0, abs=0.1)


def test_reposition_takes_the_leader_from_its_path_and_followers_refuse(scenario):
    planner, team, leader, follower = _team(scenario)
    t = _fly(planner, team, 0.0, 0.5, lambda t, refs, ps: [r.position.copy() for r in refs])
    assert not planner.commanded
    here = team.positions[0].copy()
    assert leader.reposition(np.array([20.0, 5.0, np.nan]), 0.5, 1.5).accepted
    assert planner.commanded and planner.leader_target == pytest.approx([20.0, 5.0, here[2]], abs=0.05)
    fields = team.snapshot_fields(0)
    assert (fields["main_mode"], fields["sub_mode"]) == (MainMode.AUTO, AutoSubMode.LOITER)
    _fly(planner, team, t + DT, t + 0.1, lambda t, refs, ps: [r.position.copy() for r in refs])
    assert planner.command_speed == 1.5  # the reposition's ground speed (within the limit)
    below = leader.reposition(np.array([np.nan, np.nan, 1.0]), None, math.nan)
    assert below.result == mavlink.MAV_RESULT_DENIED and "below home" in below.reason
    assert planner.leader_target[:2] == pytest.approx([20.0, 5.0], abs=0.05)  # a refusal changes nothing
    refused = follower.reposition(np.zeros(3), None, math.nan)
    assert refused.result == mavlink.MAV_RESULT_DENIED and "follower" in refused.reason
