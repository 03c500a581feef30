"""An independent MAVLink client library against the link: MAVSDK (PyPI ``mavsdk``, the C++ library).

``mavsdk`` ≥ 4 binds the C++ library directly (no ``mavsdk_server`` process); its synchronous
API is used here. The vehicle is the in-memory double of gcs_double.py behind a real
GroundLink; the full fleet with FMU plants comes with the runner's tests.
"""

from __future__ import annotations

import math
import time

import pytest
from gcs_double import start_vehicle
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action, ActionError, ActionResult
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.offboard import Offboard, PositionNedYaw
from mavsdk.plugins.param import Param, ParamError
from mavsdk.plugins.telemetry import FlightMode, Telemetry
from mavsdk.plugins.telemetry import LandedState as SdkLandedState

from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN, ned_to_geodetic
from quadcosim.controller.groundstation.vehicle_api import LandedState



def eventually(predicate, timeout: float = 10.0, what: str = "condition"):
    """Poll ``predicate`` until true (wall clock); fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    pytest.fail(f"timed out waiting for {what}")


@pytest.fixture
def sdk():
    instance = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    yield instance
    instance.destroy()


def _item(north: float, east: float, alt: float) -> MissionItem:
    lat, lon, _ = ned_to_geodetic([north, east, 0.0], DEFAULT_ORIGIN)
    return MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=alt, speed_m_s=2.0,
                       is_fly_through=True, acceptance_radius_m=0.3)


def test_mavsdk_flies_a_vehicle(port_offset, sdk):
    link, veh, loop = start_vehicle(1, port_offset)
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{14540 + port_offset}")
        system = sdk.first_autopilot(10.0)
        assert system is not None and system.get_system_id() == 1
        telemetry, action = Telemetry(system), Action(system)
        # MAVSDK sets each health flag when the first matching message arrives: wait for all of them
        health = eventually(lambda: (h := telemetry.health()).is_armable and h.is_global_position_ok and h.is_home_position_ok and h, 10.0, "health")
        assert health.is_home_position_ok and health.is_gyrometer_calibration_ok
        assert telemetry.position().latitude_deg == pytest.approx(DEFAULT_ORIGIN[0], abs=1e-7)
        battery = eventually(lambda: (b := telemetry.battery()).voltage_v > 0 and b, 5.0, "battery")
        assert battery.remaining_percent == pytest.approx(100.0, abs=1.0)  # a full pack at start
        assert 3 * 3.5 < battery.voltage_v <= 3 * 4.2

        action.arm()
        eventually(telemetry.armed, 5.0, "armed")
        action.set_takeoff_altitude(3.0)
        assert link.params.value("MIS_TAKEOFF_ALT") == 3.0
        action.takeoff()
        eventually(lambda: telemetry.landed_state() == SdkLandedState.IN_AIR, 15.0, "take-off done")
        assert telemetry.position().relative_altitude_m == pytest.approx(3.0, abs=0.15)
        with pytest.raises(ActionError) as refused:  # disarm in flight is refused with a reason
            action.disarm()
        assert refused.value.result == ActionResult.COMMAND_DENIED

        param = Param(system)
        assert param.get_param_float("FORM_KP") == pytest.approx(1.5)
        param.set_param_float("FORM_KP", 2.0)
        assert veh.gain == 2.0
        param.set_param_int("FORM_SHAPE", 1)
        assert veh.formation["shape"] == 1 and param.get_param_int("FORM_SHAPE") == 1
        with pytest.raises(ParamError):  # out of range: the vehicle keeps its value
            param.set_param_float("FORM_KP", 99.0)
        assert veh.gain == 2.0
        with pytest.raises(ActionError) as refused:
            action.set_takeoff_altitude(-5.0)
        assert refused.value.result == ActionResult.PARAMETER_ERROR and link.params.value("MIS_TAKEOFF_ALT") == 3.0
        lat, lon, _ = ned_to_geodetic([-2.0, 3.0, 0.0], DEFAULT_ORIGIN)  # "go to location": DO_REPOSITION
        action.goto_location(lat, lon, DEFAULT_ORIGIN[2] + 4.0, 90.0)
        assert veh.target == pytest.approx([-2.0, 3.0, -4.0], abs=0.02) and veh.yaw == pytest.approx(math.pi / 2)
        eventually(lambda: telemetry.flight_mode() == FlightMode.HOLD, 5.0, "HOLD mode")
        eventually(lambda: math.dist(veh.position, (-2.0, 3.0, -4.0)) < 0.1, 10.0, "reposition reached")
        assert telemetry.position().relative_altitude_m == pytest.approx(4.0, abs=0.15)

        offboard = Offboard(system)
        offboard.set_position_ned(PositionNedYaw(north_m=3.0, east_m=0.0, down_m=-3.0, yaw_deg=0.0))
        offboard.start()
        eventually(lambda: telemetry.flight_mode() == FlightMode.OFFBOARD, 5.0, "OFFBOARD mode")
        eventually(lambda: abs(telemetry.position_velocity_ned().position.north_m - 3.0) < 0.1, 10.0, "set-point")
        offboard.stop()

        mission = Mission(system)
        plan = MissionPlan([_item(3.0, 2.0, 3.0), _item(1.0, 2.0, 3.0)])
        mission.upload_mission(plan)
        assert len(veh.mission) == link.mission.count >= 2
        back = mission.download_mission().mission_items
        assert len(back) == 2
        for sent, got in zip(plan.mission_items, back):
            assert got.latitude_deg == pytest.approx(sent.latitude_deg, abs=1e-7)
            assert got.longitude_deg == pytest.approx(sent.longitude_deg, abs=1e-7)
            assert got.relative_altitude_m == pytest.approx(sent.relative_altitude_m, abs=1e-3)
        mission.start_mission()
        eventually(mission.is_mission_finished, 20.0, "mission finished")
        assert veh.position[:2] == pytest.approx([1.0, 2.0], abs=0.35)

        action.land()
        eventually(lambda: not telemetry.in_air() and not telemetry.armed(), 15.0, "landed and disarmed")
        assert veh.landed == LandedState.ON_GROUND
        assert link.stats["handler_errors"] == 0 and link.stats["garbage"] == 0
    finally:
        loop.stop()
        link.close()


def test_mavsdk_sees_every_vehicle_on_the_gcs_port(port_offset, sdk):
    started = [start_vehicle(sysid, port_offset) for sysid in (1, 2, 3)]
    try:
        for link, veh, _ in started:
            veh.position[:] = [10.0 * link.sysid, -5.0, 0.0]
        sdk.add_any_connection(f"udpin://127.0.0.1:{14550 + port_offset}")
        eventually(lambda: len(sdk.get_systems()) == 3, 10.0, "three systems")
        for system in sdk.get_systems():
            sysid = system.get_system_id()
            lat, lon, _ = ned_to_geodetic([10.0 * sysid, -5.0, 0.0], DEFAULT_ORIGIN)
            telemetry = Telemetry(system)
            eventually(lambda: abs(telemetry.position().latitude_deg - lat) < 1e-7, 5.0, f"position of {sysid}")
            assert telemetry.position().longitude_deg == pytest.approx(lon, abs=1e-7)
    finally:
        for link, _, loop in started:
            loop.stop()
            link.close()


def test_mavsdk_unsigned_commands_refused_when_signing_required(port_offset, sdk):
    link, veh, loop = start_vehicle(1, port_offset, signing_key="fleet key", require_signing=True)
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{14540 + port_offset}")
        system = sdk.first_autopilot(10.0)
        assert system is not None  # signed telemetry is still readable
        telemetry, action = Telemetry(system), Action(system)
        eventually(lambda: not math.isnan(telemetry.position().latitude_deg), 5.0, "position")
        with pytest.raises(ActionError) as refused:
            action.arm()
        assert refused.value.result == ActionResult.COMMAND_DENIED
        assert not veh.armed and link.stats["refused_unsigned"] >= 1
    finally:
        loop.stop()
        link.close()
