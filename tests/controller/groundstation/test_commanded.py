"""CommandedVehicle's mode logic on the point-mass double, without sockets (simulation time only)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_double import KinematicVehicle
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.rtl import RtlPhase
from quadcosim.controller.groundstation.vehicle_api import LandedState, ManualInput, MissionCommand, MissionItem, OffboardSetpoint

NAN3 = np.full(3, np.nan)


def fly(veh: KinematicVehicle, seconds: float, until=None) -> float:
    """Step the double; return the simulation time when ``until`` became true (or at the end)."""
    for _ in range(int(round(seconds / 0.02))):
        veh.step()
        if until is not None and until(veh):
            return veh.t
    return veh.t


def airborne(at: float = -5.0) -> KinematicVehicle:
    veh = KinematicVehicle(1, start=(2.0, 3.0, 0.0))
    veh.arm(False)
    assert veh.takeoff(-at).accepted
    fly(veh, 10.0, until=lambda v: v.landed == LandedState.IN_AIR)
    assert (veh.main, veh.sub) == (MainMode.AUTO, AutoSubMode.LOITER)
    assert veh.position[2] == pytest.approx(at, abs=0.1)
    return veh


def test_takeoff_needs_arming_and_ends_in_hold():
    veh = KinematicVehicle(1)
    assert not veh.takeoff(3.0).accepted and "arm" in veh.takeoff(3.0).reason
    airborne()


def test_return_to_launch_flies_home_then_lands_and_disarms():
    veh = airborne()
    veh.settings.rtl_return_alt = 8.0  # PX4's 60 m would be a long climb for this test
    veh.target = np.array([12.0, -4.0, -5.0])
    fly(veh, 15.0)
    assert veh.return_to_launch().accepted and veh.rtl_phase == RtlPhase.CLIMB
    landed_at = fly(veh, 40.0, until=lambda v: v.landed == LandedState.ON_GROUND)
    assert veh.armed  # COM_DISARM_LAND: 2 s after the touch-down
    disarmed_at = fly(veh, 5.0, until=lambda v: not v.armed)
    assert disarmed_at - landed_at == pytest.approx(veh.settings.disarm_land, abs=0.03)
    assert veh.position == pytest.approx([2.0, 3.0, 0.0], abs=0.5)
    assert not veh.land().accepted  # already down
    assert "Return: start return at 8 m above home" in veh.snapshot_fields()["notices"]


def test_mission_items_in_order_with_hold_and_speed_change():
    veh = KinematicVehicle(1)
    items = [
        MissionItem(0, MissionCommand.TAKEOFF, np.array([np.nan, np.nan, -4.0])),
        MissionItem(1, MissionCommand.CHANGE_SPEED, NAN3, speed=1.5),
        MissionItem(2, MissionCommand.WAYPOINT, np.array([5.0, 0.0, -4.0]), hold_time=1.0),
        MissionItem(3, MissionCommand.LAND, NAN3),
    ]
    veh.mission_set(items)
    veh.arm(False)
    assert veh.set_mode(MainMode.AUTO, AutoSubMode.MISSION).accepted
    reached_at = {}
    near_waypoint = None
    for _ in range(2000):
        veh.step()
        reached_at.setdefault(veh.mission_reached, veh.t)
        if near_waypoint is None and np.linalg.norm(veh.position - [5.0, 0.0, -4.0]) < 0.5:
            near_waypoint = veh.t
        if not veh.armed:
            break
    assert veh.cruise_speed == 1.5
    assert [k for k in reached_at if k >= 0] == [0, 1, 2, 3]
    assert veh.landed == LandedState.ON_GROUND and veh.position[:2] == pytest.approx([5.0, 0.0], abs=0.5)
    # the waypoint's hold time: reached 1 s after the vehicle came within its 0.5 m radius
    assert reached_at[2] - near_waypoint == pytest.approx(1.0, abs=0.021)


def test_mission_mode_refused_without_mission_or_take_off():
    veh = KinematicVehicle(1)
    assert "no mission" in veh.set_mode(MainMode.AUTO, AutoSubMode.MISSION).reason
    veh.mission_set([MissionItem(0, MissionCommand.WAYPOINT, np.array([1.0, 0.0, -3.0]))])
    assert "take-off" in veh.set_mode(MainMode.AUTO, AutoSubMode.MISSION).reason


def test_offboard_position_and_velocity_setpoints():
    veh = airborne()
    veh.offboard_setpoint(OffboardSetpoint(position=np.array([6.0, 3.0, -5.0]), yaw=0.5))
    assert veh.set_mode(MainMode.OFFBOARD, 0).accepted and veh.yaw == 0.5
    fly(veh, 8.0)
    assert veh.position == pytest.approx([6.0, 3.0, -5.0], abs=0.05)
    veh.offboard_setpoint(OffboardSetpoint(velocity=np.array([0.0, 1.0, 0.0])))
    fly(veh, 2.0)  # the target moves at 1 m/s east
    assert veh.target == pytest.approx([6.0, 5.0, -5.0], abs=0.03)


def test_followers_refuse_offboard_and_joystick():
    veh = KinematicVehicle(2, leader=False)
    assert "formation" in veh.offboard_setpoint(OffboardSetpoint(position=np.zeros(3))).reason
    assert not veh.manual_input(ManualInput(1.0, 0.0, 0.5, 0.0)).accepted
    assert veh.manual_input(None).accepted  # loss of a stream never refused
    assert not veh.set_mode(MainMode.OFFBOARD, 0).accepted


def test_position_mode_sticks_move_the_target_in_the_heading_frame():
    veh = airborne()
    veh.yaw_setpoint = math.pi / 2  # facing east
    assert veh.set_mode(MainMode.POSCTL, 0).accepted
    start = veh.target.copy()
    veh.manual_input(ManualInput(pitch=1.0, roll=0.0, throttle=1.0, yaw=0.0))
    fly(veh, 1.0)
    # forward at 2 m/s is east, full throttle climbs at 2 m/s
    assert veh.target - start == pytest.approx([0.0, 2.0, -2.0], abs=0.05)
    assert "not available" in veh.set_mode(MainMode.ACRO, 0).reason
