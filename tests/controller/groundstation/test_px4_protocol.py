"""The PX4 behaviours over real UDP, with pymavlink and MAVSDK as the clients: home on arming,
parameter broadcasts, geofence actions, the landing sequence, manual-control / ground-station /
battery failsafes, speed and home commands.

The vehicle is the in-memory double of gcs_double.py behind a real GroundLink; the full fleet is
tested in tests/system/test_px4_behaviours.py.
"""

from __future__ import annotations

import math
import struct
import time

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.geofence import Circle, FenceType, Geofence, GeofenceData, Point
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import FlightMode, Telemetry
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from gcs_double import start_vehicle, wait_for
from quadcosim.controller.groundstation import px4_modes
from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN, geodetic_to_ned, ned_to_geodetic
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.vehicle_api import MAV_RESULT_CANCELLED, LandedState

NAN = math.nan
ALT = DEFAULT_ORIGIN[2]
#: simulation steps per wall-clock tick of the double: flights here run 3× faster than real time
SPEED = 3


@pytest.fixture
def vehicle(port_offset: int):
    """Vehicle sysid 1 (the double, 3× real time) with its GroundLink under the test's port offset."""
    link, veh, loop = start_vehicle(1, port_offset, speed=SPEED)
    yield link, veh, loop
    loop.stop()
    link.close()
    assert loop.error is None, loop.error


def connect(gcs):
    assert wait_for(gcs, "HEARTBEAT", condition=lambda m: m.get_srcSystem() == 1) is not None


def command(gcs, cmd: int, *p: float, timeout: float = 3.0):
    gcs.mav.command_long_send(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
    return wait_for(gcs, "COMMAND_ACK", timeout, condition=lambda m: m.command == cmd)


def set_param(gcs, name: str, value: float, integer: bool = False):
    wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if integer else value
    kind = mavlink.MAV_PARAM_TYPE_INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32
    gcs.mav.param_set_send(1, 1, name.encode(), wire, kind)
    assert wait_for(gcs, "PARAM_VALUE", condition=lambda m: m.param_id == name) is not None


def mode(gcs, timeout: float = 5.0, want: tuple[int, int] | None = None):
    """The vehicle's PX4 mode from its next HEARTBEAT (or the first showing ``want``)."""
    hb = wait_for(gcs, "HEARTBEAT", timeout, lambda m: m.get_srcSystem() == 1 and (
        want is None or px4_modes.decode_custom_mode(m.custom_mode) == want))
    assert hb is not None, f"no heartbeat in mode {want}"
    return px4_modes.decode_custom_mode(hb.custom_mode)


def take_off(gcs, height: float = 3.0) -> None:
    assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert command(gcs, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, ALT + height).result == 0
    assert wait_for(gcs, "EXTENDED_SYS_STATE", 8.0, lambda m: m.landed_state == LandedState.IN_AIR) is not None


def goto(gcs, north: float, east: float, height: float, timeout: float = 10.0, wait: bool = True):
    lat, lon, _ = ned_to_geodetic([north, east, 0.0], DEFAULT_ORIGIN)
    gcs.mav.command_int_send(1, 1, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, NAN,
                             round(lat * 1e7), round(lon * 1e7), ALT + height)
    assert wait_for(gcs, "COMMAND_ACK", condition=lambda m: m.command == mavlink.MAV_CMD_DO_REPOSITION).result == 0
    if wait:
        there = wait_for(gcs, "LOCAL_POSITION_NED", timeout,
                         lambda m: math.dist((m.x, m.y, m.z), (north, east, -height)) < 0.05)
        assert there is not None, f"did not reach {north, east, height}"


def upload(gcs, items: list[tuple], mission_type: int) -> int:
    gcs.mav.mission_count_send(1, 1, len(items), mission_type)
    while True:
        msg = wait_for(gcs, ["MISSION_REQUEST_INT", "MISSION_ACK"])
        assert msg is not None, "vehicle stopped asking for items"
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        frame, cmd, p1, x, y, z = items[msg.seq]
        gcs.mav.mission_item_int_send(1, 1, msg.seq, frame, cmd, 0, 1, p1, 0, 0, NAN, x, y, z, mission_type)


def latlon(north: float, east: float) -> tuple[int, int]:
    lat, lon, _ = ned_to_geodetic([north, east, 0.0], DEFAULT_ORIGIN)
    return round(lat * 1e7), round(lon * 1e7)


def test_home_position_is_sent_when_the_vehicle_arms_elsewhere(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    take_off(gcs)
    goto(gcs, 5.0, -3.0, 3.0)
    assert command(gcs, mavlink.MAV_CMD_NAV_LAND).result == 0
    assert wait_for(gcs, "HEARTBEAT", 15.0, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) is not None
    gcs.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    armed_at = time.monotonic()
    home = wait_for(gcs, "HOME_POSITION", 1.0, lambda m: abs(m.x) > 1.0)  # at once, not with the 5 s stream
    assert home is not None and time.monotonic() - armed_at < 1.0
    north, east, _ = geodetic_to_ned(home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3, DEFAULT_ORIGIN)
    assert (north, east) == pytest.approx((5.0, -3.0), abs=0.06) and (home.x, home.y) == pytest.approx((5.0, -3.0), abs=0.06)
    # set home here (DO_SET_HOME p1 = 1) in the air: sent at once too
    assert command(gcs, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, ALT + 3.0).result == 0
    goto(gcs, 1.0, 1.0, 3.0)
    assert command(gcs, mavlink.MAV_CMD_DO_SET_HOME, 1).result == 0
    home = wait_for(gcs, "HOME_POSITION", 1.0, lambda m: abs(m.x - 1.0) < 0.1)
    assert home is not None and (home.x, home.y) == pytest.approx((1.0, 1.0), abs=0.06)


def test_every_parameter_change_is_broadcast(vehicle, gcs, port_offset):
    link, veh, loop = vehicle
    connect(gcs)
    # a command changes FORM_SHAPE: PARAM_VALUE follows without any request
    assert command(gcs, mavlink.MAV_CMD_USER_3, 1, NAN).result == 0
    shape = wait_for(gcs, "PARAM_VALUE", 2.0, lambda m: m.param_id == "FORM_SHAPE")
    assert shape is not None and struct.unpack("<i", struct.pack("<f", shape.param_value))[0] == 1
    # the process changes a value itself
    with loop.lock:
        veh.gain = 3.25
    kp = wait_for(gcs, "PARAM_VALUE", 2.0, lambda m: m.param_id == "FORM_KP")
    assert kp is not None and kp.param_value == 3.25
    # a PARAM_SET from another partner (the offboard port) reaches the ground station too
    other = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + port_offset}", source_system=200, dialect="common")
    try:
        assert wait_for(other, "HEARTBEAT", 5.0) is not None
        other.mav.param_set_send(1, 1, b"RTL_RETURN_ALT", 15.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert wait_for(other, "PARAM_VALUE", 2.0, lambda m: m.param_id == "RTL_RETURN_ALT").param_value == 15.0
        seen = wait_for(gcs, "PARAM_VALUE", 2.0, lambda m: m.param_id == "RTL_RETURN_ALT")
        assert seen is not None and seen.param_value == 15.0
    finally:
        other.close()
    # an unchanged value is not repeated
    assert wait_for(gcs, "PARAM_VALUE", 0.5) is None


def test_geofence_breach_triggers_gf_action(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    x, y = latlon(0.0, 0.0)
    circle = [(mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 6.0, x, y, 0.0)]
    assert upload(gcs, circle, mavlink.MAV_MISSION_TYPE_FENCE) == mavlink.MAV_MISSION_ACCEPTED
    take_off(gcs)
    status = wait_for(gcs, "SYS_STATUS")
    assert status.onboard_control_sensors_enabled & status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_GEOFENCE
    # GF_ACTION 2 (PX4's default): hold where the breach is seen
    goto(gcs, 12.0, 0.0, 3.0, wait=False)
    text = wait_for(gcs, "STATUSTEXT", 10.0, lambda m: m.text.startswith("Geofence violation"))
    assert text is not None and text.severity == mavlink.MAV_SEVERITY_CRITICAL and "approaching or outside" in text.text
    assert wait_for(gcs, "STATUSTEXT", 3.0, lambda m: "Failsafe: geofence breached, hold" in m.text) is not None
    assert ("set_mode", MainMode.AUTO, AutoSubMode.LOITER) in veh.calls
    time.sleep(1.0)
    assert 6.0 < veh.position[0] < 6.5  # stopped at the fence, not at the 12 m target
    status = wait_for(gcs, "SYS_STATUS")
    assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_GEOFENCE  # breached
    # GF_ACTION 3: return, on the next breach (back inside first)
    goto(gcs, 2.0, 0.0, 3.0)
    set_param(gcs, "GF_ACTION", 3, integer=True)
    set_param(gcs, "RTL_RETURN_ALT", 4.0)
    goto(gcs, 0.0, -12.0, 3.0, wait=False)
    assert wait_for(gcs, "STATUSTEXT", 10.0, lambda m: "geofence breached, return" in m.text) is not None
    assert mode(gcs, 3.0, want=(MainMode.AUTO, AutoSubMode.RTL)) == (MainMode.AUTO, AutoSubMode.RTL)
    assert wait_for(gcs, "EXTENDED_SYS_STATE", 30.0, lambda m: m.landed_state == LandedState.ON_GROUND) is not None
    assert math.hypot(*veh.position[:2]) < 0.5  # landed at home
    # GF_MAX_VER_DIST with GF_ACTION 5: land when above 5 m
    set_param(gcs, "GF_MAX_VER_DIST", 5.0)
    set_param(gcs, "GF_ACTION", 5, integer=True)
    take_off(gcs)
    goto(gcs, 0.0, 0.0, 7.0, wait=False)
    text = wait_for(gcs, "STATUSTEXT", 10.0, lambda m: "maximum altitude" in m.text)
    assert text is not None and text.text.startswith("Geofence violation: exceeding maximum altitude")
    assert wait_for(gcs, "STATUSTEXT", 3.0, lambda m: "geofence breached, land" in m.text) is not None
    assert veh.calls[-1][0] == "land" and veh.position[2] > -6.0


def test_land_start_jumps_to_the_missions_landing_or_is_cancelled(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    take_off(gcs)
    assert command(gcs, mavlink.MAV_CMD_DO_LAND_START).result == MAV_RESULT_CANCELLED  # no mission: PX4's answer
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [(rel, mavlink.MAV_CMD_NAV_WAYPOINT, 0, *latlon(30.0, 0.0), 3.0),
             (rel, mavlink.MAV_CMD_DO_LAND_START, 0, 0, 0, 0.0),
             (rel, mavlink.MAV_CMD_NAV_WAYPOINT, 0, *latlon(-2.0, 2.0), 3.0),
             (rel, mavlink.MAV_CMD_NAV_LAND, 0, *latlon(-2.0, 2.0), 0.0)]
    assert upload(gcs, items, mavlink.MAV_MISSION_TYPE_MISSION) == mavlink.MAV_MISSION_ACCEPTED
    assert command(gcs, mavlink.MAV_CMD_DO_LAND_START).result == mavlink.MAV_RESULT_ACCEPTED
    reached = []
    while (msg := wait_for(gcs, "MISSION_ITEM_REACHED", 10.0)) is not None and msg.seq < 3:
        reached.append(msg.seq)
    assert msg is not None and 0 not in reached  # from the DO_LAND_START item on: 1, 2, then the landing 3
    assert wait_for(gcs, "EXTENDED_SYS_STATE", 20.0, lambda m: m.landed_state == LandedState.ON_GROUND) is not None
    assert veh.position[:2] == pytest.approx([-2.0, 2.0], abs=0.5) and veh.mission_reached == 3
    assert max(abs(p) for p in veh.position[:2]) < 5.0 and ("land_start",) in veh.calls  # never went 30 m north


def test_manual_control_loss_triggers_nav_rcl_act(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    take_off(gcs)
    assert link.settings.rcl_action == 2  # PX4's default: return

    def sticks(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            gcs.mav.manual_control_send(1, 300, 0, 500, 0, 0)
            time.sleep(0.05)

    set_param(gcs, "RTL_RETURN_ALT", 4.0)
    assert command(gcs, mavlink.MAV_CMD_DO_SET_MODE, 1, MainMode.POSCTL, 0).result == 0
    sticks(0.6)
    assert wait_for(gcs, "STATUSTEXT", 3.0, lambda m: "manual control lost" in m.text) is not None
    text = wait_for(gcs, "STATUSTEXT", 3.0, lambda m: "Failsafe: manual control lost, return" in m.text)
    assert text is not None and text.severity == mavlink.MAV_SEVERITY_CRITICAL and ("rtl",) in veh.calls
    assert wait_for(gcs, "EXTENDED_SYS_STATE", 15.0, lambda m: m.landed_state == LandedState.ON_GROUND) is not None
    take_off(gcs)
    # 7: hold, without failsafe, only out of a manual mode
    assert command(gcs, mavlink.MAV_CMD_DO_SET_MODE, 1, MainMode.AUTO, AutoSubMode.LOITER).result == 0
    set_param(gcs, "NAV_RCL_ACT", 7, integer=True)
    assert command(gcs, mavlink.MAV_CMD_DO_SET_MODE, 1, MainMode.POSCTL, 0).result == 0
    sticks(0.6)
    assert mode(gcs, want=(MainMode.AUTO, AutoSubMode.LOITER)) == (MainMode.AUTO, AutoSubMode.LOITER)
    assert wait_for(gcs, "STATUSTEXT", 1.0, lambda m: "Failsafe" in m.text) is None


def test_ground_station_loss_triggers_nav_dll_act(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    take_off(gcs)
    set_param(gcs, "COM_DL_LOSS_T", 5, integer=True)  # PX4's shortest
    set_param(gcs, "NAV_DLL_ACT", 3, integer=True)  # land
    for _ in range(5):
        gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        time.sleep(0.2)
    quiet = time.monotonic()
    text = wait_for(gcs, "STATUSTEXT", 8.0, lambda m: "ground station lost" in m.text)
    assert text is not None and time.monotonic() - quiet >= 4.5
    assert wait_for(gcs, "STATUSTEXT", 3.0, lambda m: "Failsafe: ground station lost, land" in m.text) is not None
    assert ("land",) in veh.calls
    gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert wait_for(gcs, "STATUSTEXT", 3.0, lambda m: "Data link regained" in m.text) is not None


def test_low_battery_warns_and_com_low_bat_act_lands(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    set_param(gcs, "COM_LOW_BAT_ACT", 2, integer=True)
    take_off(gcs)
    set_param(gcs, "BAT1_CAPACITY", 5.0)  # mAh: the hovering double drains it in a few seconds
    assert wait_for(gcs, "STATUSTEXT", 10.0, lambda m: "Low battery level" in m.text) is not None
    assert wait_for(gcs, "STATUSTEXT", 10.0, lambda m: "Critical battery level" in m.text) is not None
    assert wait_for(gcs, "STATUSTEXT", 3.0, lambda m: "Failsafe: battery critical, land" in m.text) is not None
    assert ("land",) in veh.calls
    battery = wait_for(gcs, "BATTERY_STATUS", 3.0)
    assert battery.charge_state >= mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL


def test_change_speed_command(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    assert command(gcs, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, 1.25, -1).result == 0
    assert veh.cruise_speed == 1.25
    assert command(gcs, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1, -2, -1).result == 0  # back to MPC_XY_CRUISE
    assert math.isnan(veh.cruise_speed)


@pytest.fixture
def sdk():
    instance = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    yield instance
    instance.destroy()


def test_mavsdk_geofence_return_altitude_and_home(port_offset, sdk):
    link, veh, loop = start_vehicle(1, port_offset, speed=SPEED)
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{14540 + port_offset}")
        system = sdk.first_autopilot(10.0)
        assert system is not None
        action, telemetry, param = Action(system), Telemetry(system), Param(system)
        action.set_return_to_launch_altitude(5.0)  # writes RTL_RETURN_ALT
        assert link.settings.rtl_return_alt == 5.0 and action.get_return_to_launch_altitude() == pytest.approx(5.0)
        lat, lon, _ = ned_to_geodetic([0.0, 0.0, 0.0], DEFAULT_ORIGIN)
        Geofence(system).upload_geofence(GeofenceData([], [Circle(Point(lat, lon), 8.0, FenceType.INCLUSION)]))
        assert len(link.mission.stored[mavlink.MAV_MISSION_TYPE_FENCE]) == 1
        param.set_param_int("GF_ACTION", 3)
        assert link.settings.gf_action == 3
        action.arm()
        action.set_takeoff_altitude(3.0)
        action.takeoff()
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and telemetry.landed_state().name != "IN_AIR":
            time.sleep(0.05)
        out_lat, out_lon, _ = ned_to_geodetic([0.0, 15.0, 0.0], DEFAULT_ORIGIN)
        action.goto_location(out_lat, out_lon, ALT + 3.0, float("nan"))
        deadline = time.monotonic() + 15.0
        while time.monotonic() < deadline and telemetry.flight_mode() != FlightMode.RETURN_TO_LAUNCH:
            time.sleep(0.05)
        assert telemetry.flight_mode() == FlightMode.RETURN_TO_LAUNCH  # GF_ACTION 3: return
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and telemetry.armed():
            time.sleep(0.1)
        assert not telemetry.armed() and math.hypot(*veh.position[:2]) < 0.5  # home, landed, disarmed
        assert telemetry.home().latitude_deg == pytest.approx(lat, abs=1e-7)
    finally:
        loop.stop()
        link.close()
