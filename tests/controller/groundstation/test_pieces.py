"""The ground-station pieces without sockets: encodings, the energy model, schedules, failsafes."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation import commands, mission, offboard, params, px4_modes, telemetry_streams
from quadcosim.controller.groundstation.auto_disarm import AutoDisarm
from quadcosim.controller.groundstation.battery import Battery, BatteryParams, electrical_power, terminal_current
from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN, geodetic_to_ned, ned_to_geodetic
from quadcosim.controller.groundstation.vehicle_api import (
    LandedState, MissionCommand, Outcome, VehicleSnapshot, euler_to_quaternion, snapshot_from_state)
from quadcosim.controller.laws.types import VehicleState

from gcs_double import KinematicVehicle


# --- PX4 modes -------------------------------------------------------------------------------
def test_px4_custom_mode_matches_px4_values():
    # PX4's px4_custom_mode.h: main mode in byte 2, sub mode in byte 3.
    assert px4_modes.encode_custom_mode(px4_modes.MainMode.OFFBOARD) == 0x0006_0000
    assert px4_modes.encode_custom_mode(px4_modes.MainMode.AUTO, px4_modes.AutoSubMode.MISSION) == 0x0404_0000
    assert px4_modes.decode_custom_mode(0x0304_0000) == (4, 3)
    for main in px4_modes.MainMode:
        for sub in (0, *px4_modes.AutoSubMode):
            assert px4_modes.decode_custom_mode(px4_modes.encode_custom_mode(main, sub)) == (main, sub)
    with pytest.raises(ValueError, match="main=256"):
        px4_modes.encode_custom_mode(256)


def test_base_mode_has_custom_and_armed_flags():
    flags = px4_modes.base_mode_flags(px4_modes.MainMode.OFFBOARD, armed=True)
    assert flags & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert flags & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert flags & mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    assert not px4_modes.base_mode_flags(px4_modes.MainMode.POSCTL, armed=False) & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert px4_modes.mode_name(4, 4) == "AUTO.MISSION"


# --- geodesy ---------------------------------------------------------------------------------
def test_flat_earth_round_trip_and_scale():
    # The meridian arc of 1 mdeg of latitude at 47.4° N is 111.18 m on WGS-84.
    lat, lon, alt = ned_to_geodetic(np.array([111.18, 0.0, -10.0]), DEFAULT_ORIGIN)
    assert lat - DEFAULT_ORIGIN[0] == pytest.approx(1e-3, rel=2e-4)
    assert lon == DEFAULT_ORIGIN[1] and alt == pytest.approx(498.0)
    point = np.array([-37.5, 212.25, 3.0])
    np.testing.assert_allclose(geodetic_to_ned(*ned_to_geodetic(point, DEFAULT_ORIGIN), DEFAULT_ORIGIN), point, atol=1e-9)


# --- battery ---------------------------------------------------------------------------------
def test_battery_power_is_rotor_drag_power_over_efficiency():
    p = BatteryParams()
    omega = np.full(4, 204.0)
    expected = 4 * p.d * 204.0**3 / p.efficiency + p.avionics_power
    assert electrical_power(omega, p) == pytest.approx(expected)
    assert electrical_power(np.zeros(4), p) == pytest.approx(p.avionics_power)


def test_terminal_current_solves_power_balance():
    i = terminal_current(40.0, 12.6, 0.05)
    assert (12.6 - 0.05 * i) * i == pytest.approx(40.0)
    assert terminal_current(1e6, 12.6, 0.05) == pytest.approx(12.6 / 0.1)  # beyond the maximum power


def test_battery_drains_by_current_times_time():
    bat = Battery(BatteryParams(resistance=0.0))
    omega = np.full(4, 204.0)
    first = bat.update(0.0, omega)
    assert first.remaining == 1.0 and first.consumed == 0.0
    later = bat.update(60.0, omega)
    assert later.consumed == pytest.approx(first.current * 60.0 / 3600.0)
    assert later.remaining == pytest.approx(1.0 - later.consumed / 2.2)
    assert later.voltage < first.voltage  # open-circuit voltage falls with the charge
    assert bat.update(30.0, omega).consumed == later.consumed  # time went back: no drain


def test_battery_rejects_bad_parameters():
    with pytest.raises(ValueError, match="efficiency"):
        BatteryParams(efficiency=0.0)
    with pytest.raises(ValueError, match="charge"):
        Battery(charge=1.5)


# --- parameters ------------------------------------------------------------------------------
def test_int_parameters_travel_bytewise():
    wire = params.encode_value(7, params.ParamKind.INT)
    assert struct.pack("<f", wire) == struct.pack("<i", 7)
    assert params.decode_value(wire, mavlink.MAV_PARAM_TYPE_INT32) == 7
    assert params.decode_value(2.5, mavlink.MAV_PARAM_TYPE_REAL32) == 2.5
    with pytest.raises(ValueError, match="param_type 10"):
        params.decode_value(1.0, mavlink.MAV_PARAM_TYPE_REAL64)


def test_param_table_refuses_with_reasons():
    box = {"kp": 1.0}
    table = params.ParamTable()
    table.register(params.Parameter("KP", lambda: box["kp"], lambda v: box.__setitem__("kp", v), minimum=0.0, maximum=5.0))
    table.register(params.Parameter("RO", lambda: 3.0))
    assert table.set_value("KP", 2.0) == 2.0 and box["kp"] == 2.0
    for name, value, reason in (("KP", 9.0, "out of range"), ("KP", math.nan, "not finite"), ("RO", 1.0, "read-only")):
        with pytest.raises(ValueError, match=reason):
            table.set_value(name, value)
    with pytest.raises(ValueError, match="1..16"):
        table.register(params.Parameter("A_NAME_TOO_LONG_X", lambda: 0.0))
    with pytest.raises(ValueError, match="already"):
        table.register(params.Parameter("KP", lambda: 0.0))


# --- stream schedule -------------------------------------------------------------------------
def test_schedule_sends_each_stream_at_its_interval():
    hb = mavlink.MAVLINK_MSG_ID_HEARTBEAT
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    sched = telemetry_streams.Schedule({hb: 1.0, att: 0.1}, now=0.0)
    counts = {hb: 0, att: 0}
    for k in range(300):  # 3 s of 100 Hz publish calls on a fake wall clock
        for msg_id in sched.due(k * 0.01 + 1e-9):
            counts[msg_id] += 1
    assert counts == {hb: 3, att: 30}
    assert sched.set_interval(att, 20_000, now=3.0) == pytest.approx(0.02)
    assert sched.set_interval(att, 10, now=3.0) == telemetry_streams.MIN_INTERVAL  # clamped to 200 Hz
    assert sched.set_interval(att, -1, now=3.0) == -1.0 and sched.interval(att) == -1.0
    assert sched.set_interval(att, 0, now=3.0) == pytest.approx(0.1)
    with pytest.raises(KeyError):
        sched.set_interval(12345, 0, now=3.0)
    with pytest.raises(ValueError, match="µs"):
        sched.set_interval(att, math.nan, now=3.0)


def _snap(**kw) -> VehicleSnapshot:
    base = dict(sysid=2, t_sim=12.5, position=[10.0, -5.0, -20.0], velocity=[1.0, 2.0, -0.5],
                euler=[0.1, -0.2, math.pi / 2], quaternion=[1.0, 0.0, 0.0, 0.0], rates=[0.0, 0.0, 0.0])
    base.update(kw)
    return VehicleSnapshot(**base)


def test_telemetry_fields_are_in_mavlink_units():
    bat = Battery().update(0.0, np.zeros(4))
    f = telemetry_streams.Frame(_snap(), bat)
    gpi = telemetry_streams.global_position_int(f)
    assert gpi.time_boot_ms == 12500 and gpi.relative_alt == 20000 and gpi.alt == 508000
    assert (gpi.vx, gpi.vy, gpi.vz) == (100, 200, -50) and gpi.hdg == 9000
    lat, lon, _ = ned_to_geodetic(np.array([10.0, -5.0, -20.0]), DEFAULT_ORIGIN)
    assert gpi.lat == round(lat * 1e7) and gpi.lon == round(lon * 1e7)
    gps = telemetry_streams.gps_raw_int(f)
    assert gps.fix_type == mavlink.GPS_FIX_TYPE_3D_FIX and gps.satellites_visible >= 6
    sys_status = telemetry_streams.sys_status(f)
    for bit in (mavlink.MAV_SYS_STATUS_SENSOR_GPS, mavlink.MAV_SYS_STATUS_PREARM_CHECK):
        assert sys_status.onboard_control_sensors_present & bit
        assert sys_status.onboard_control_sensors_enabled & bit
        assert sys_status.onboard_control_sensors_health & bit
    hud = telemetry_streams.vfr_hud(f)
    assert hud.heading == 90 and hud.climb == pytest.approx(0.5) and hud.groundspeed == pytest.approx(math.sqrt(5))
    with pytest.raises(ValueError, match="position"):
        _snap(position=[0.0, math.nan, 0.0])


# --- offboard --------------------------------------------------------------------------------
def _local(mask: int, frame: int = mavlink.MAV_FRAME_LOCAL_NED, **kw):
    values = dict(x=1.0, y=2.0, z=-3.0, vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=0.5, yaw_rate=0.0)
    values.update(kw)
    return mavlink.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, frame, mask, *(values[k] for k in ("x", "y", "z", "vx", "vy", "vz", "afx", "afy", "afz", "yaw", "yaw_rate")))


def test_offboard_setpoint_masks_and_refusals():
    pos_yaw = offboard.VEL_BITS | offboard.ACC_BITS | offboard.YAW_RATE_BIT
    sp = offboard.setpoint_from_local(_local(pos_yaw))
    np.testing.assert_array_equal(sp.position, [1.0, 2.0, -3.0])
    assert sp.yaw == 0.5 and sp.velocity is None and sp.yaw_rate is None
    body = offboard.setpoint_from_local(
        _local(offboard.POS_BITS | offboard.ACC_BITS | offboard.YAW_BIT, mavlink.MAV_FRAME_BODY_NED, vx=1.0), yaw_now=math.pi / 2)
    np.testing.assert_allclose(body.velocity, [0.0, 1.0, 0.0], atol=1e-12)  # forward while facing east
    for msg, reason in (
        (_local(0x1 | offboard.VEL_BITS | offboard.ACC_BITS), "all three"),
        (_local(pos_yaw, x=math.nan), "not finite"),
        (_local(0xFFF), "nothing"),
        (_local(pos_yaw, frame=mavlink.MAV_FRAME_LOCAL_OFFSET_NED), "frame 7"),
    ):
        with pytest.raises(offboard.SetpointError, match=reason):
            offboard.setpoint_from_local(msg)


def test_offboard_failsafe_holds_then_lands_on_wall_clock():
    fs = offboard.OffboardFailsafe(loss_timeout=1.0, land_delay=5.0)
    off, loiter = (px4_modes.MainMode.OFFBOARD, 0), (px4_modes.MainMode.AUTO, px4_modes.AutoSubMode.LOITER)
    fs.on_setpoint(0.0)
    assert fs.check(0.9, *off) is None
    assert fs.check(1.1, *off) == "hold"
    assert fs.check(1.2, *off) is None  # the hold is being applied
    assert fs.check(5.0, *loiter) is None
    assert fs.check(6.2, *loiter) == "land"
    assert fs.check(7.0, *loiter) is None  # once
    fs2 = offboard.OffboardFailsafe(loss_timeout=1.0, land_delay=5.0)
    fs2.on_setpoint(0.0)
    assert fs2.check(1.5, *off) == "hold"
    assert fs2.check(2.0, px4_modes.MainMode.POSCTL, 0) is None and fs2.holding_since is None  # pilot took over


def test_manual_control_normalised_and_clamped():
    msg = mavlink.MAVLink_manual_control_message(1, 500, -1000, 750, 2000, 3)
    manual, clamped = offboard.manual_from_message(msg)
    assert (manual.pitch, manual.roll, manual.throttle, manual.yaw, manual.buttons) == (0.5, -1.0, 0.75, 1.0, 3)
    assert clamped


# --- mission items ---------------------------------------------------------------------------
def test_mission_item_conversion_to_local_ned():
    origin = DEFAULT_ORIGIN
    lat, lon, _ = ned_to_geodetic(np.array([30.0, -4.0, 0.0]), origin)
    raw = mission.RawItem(0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
                          2.0, 0.7, 0.0, 90.0, round(lat * 1e7), round(lon * 1e7), 5.0)
    item = mission.to_mission_item(raw, origin, home_alt=origin[2])
    assert item.command is MissionCommand.WAYPOINT and item.hold_time == 2.0 and item.acceptance_radius == 0.7
    np.testing.assert_allclose(item.position, [30.0, -4.0, -5.0], atol=0.01)  # degE7 resolution ≈ 1 cm
    assert item.yaw == pytest.approx(math.pi / 2)
    local = mission.RawItem(1, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, math.nan,
                            125000, -20000, -4.0)
    np.testing.assert_allclose(mission.to_mission_item(local, origin, origin[2]).position, [12.5, -2.0, -4.0])
    bad = mission.RawItem(2, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_SET_SERVO, 0, 1, 0, 0, 0, 0, 0, 0, 0)
    with pytest.raises(mission.ItemError) as err:
        mission.to_mission_item(bad, origin, origin[2])
    assert err.value.code == mavlink.MAV_MISSION_UNSUPPORTED


# --- commands --------------------------------------------------------------------------------
class _Link:
    def __init__(self, stream_ok: bool = False) -> None:
        self.stream = stream_ok
        self.notes: list[str] = []

    def notify(self, text: str) -> None:
        self.notes.append(text)

    def home_altitude(self) -> float:
        return 488.0

    def origin(self) -> tuple[float, float, float]:
        return (DEFAULT_ORIGIN[0], DEFAULT_ORIGIN[1], 490.0)

    def heading(self) -> float:
        return 1.0

    def takeoff_altitude(self) -> float:
        return 2.5

    def offboard_stream_ok(self) -> bool:
        return self.stream

    def set_message_interval(self, msg_id, interval_us):
        return Outcome.ok()

    def send_message_interval(self, msg_id):
        return Outcome.ok()

    def request_message(self, msg_id, param2):
        return Outcome.ok()


def _long(command: int, *p: float) -> commands.CommandRequest:
    full = list(p) + [0.0] * (7 - len(p))
    return commands.CommandRequest(command, tuple(full))


def test_commands_map_to_vehicle_requests():
    v = KinematicVehicle(1)
    link = _Link()
    assert commands.dispatch(_long(400, 1.0), v, link).accepted and v.armed
    nan = math.nan
    commands.dispatch(_long(22, nan, nan, nan, nan, nan, nan, 493.0), v, link)
    assert v.calls[-1] == ("takeoff", 5.0)  # param7 is AMSL: 493 m − home 488 m
    commands.dispatch(_long(22, nan, nan, nan, nan, nan, nan, nan), v, link)
    assert v.calls[-1] == ("takeoff", 2.5)  # NaN: MIS_TAKEOFF_ALT
    assert commands.dispatch(_long(22, 0, 0, 0, 0, 0, 0, 5.0), v, link).accepted  # 5 m AMSL: below home
    assert v.calls[-1] == ("takeoff", 2.5) and "using 2.5 m" in link.notes[-1]
    assert commands.dispatch(_long(400, 0.5), v, link).result == mavlink.MAV_RESULT_DENIED
    assert commands.dispatch(_long(176, 0.0, 4.0, 3.0), v, link).result == mavlink.MAV_RESULT_DENIED
    off = commands.dispatch(_long(176, 1.0, 6.0, 0.0), v, link)
    assert off.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and "set-point" in off.reason
    assert commands.dispatch(_long(176, 1.0, 6.0, 0.0), v, _Link(stream_ok=True)).accepted
    assert commands.dispatch(_long(176, 1.0, 4.0, 5.0), v, link).accepted and v.calls[-1] == ("rtl",)
    assert commands.dispatch(_long(176, 1.0, 4.0, 6.0), v, link).accepted and v.calls[-1] == ("land",)
    assert commands.dispatch(_long(commands.CMD_FORMATION_SHAPE, 1.0, 8.0), v, link).accepted
    assert v.formation == {"flying": False, "shape": 1, "spacing": 8.0}
    assert commands.dispatch(_long(commands.CMD_FORMATION_SHAPE, 5.0), v, link).result == mavlink.MAV_RESULT_DENIED
    assert commands.dispatch(_long(42424), v, link).result == mavlink.MAV_RESULT_UNSUPPORTED


def test_snapshot_from_controller_state():
    q = euler_to_quaternion(np.array([0.0, 0.0, math.pi / 2]))
    np.testing.assert_allclose(q, [math.cos(math.pi / 4), 0.0, 0.0, math.sin(math.pi / 4)])
    phi, theta, psi = 0.3, -0.2, 1.1  # rotating body x by q must give R = Rz Ry Rx's first column
    w, x, y, z = euler_to_quaternion(np.array([phi, theta, psi]))
    first_column = [1 - 2 * (y * y + z * z), 2 * (x * y + w * z), 2 * (x * z - w * y)]
    np.testing.assert_allclose(first_column, [math.cos(psi) * math.cos(theta), math.sin(psi) * math.cos(theta),
                                              -math.sin(theta)], atol=1e-12)
    state = VehicleState(t=3.0, position=np.array([1.0, 2.0, -3.0]), velocity=np.zeros(3),
                         euler=np.array([phi, theta, psi]), rates=np.zeros(3))
    snap = snapshot_from_state(4, state, armed=True)
    assert snap.sysid == 4 and snap.t_sim == 3.0 and snap.armed
    np.testing.assert_allclose(snap.quaternion, [w, x, y, z])


def test_reposition_converts_global_to_local_and_keeps_nan_fields():
    v = KinematicVehicle(1)
    link = _Link()
    lat, lon, _ = ned_to_geodetic(np.array([6.0, -2.0, 0.0]), link.origin())
    nan = math.nan
    assert commands.dispatch(_long(192, -1, 1, 0, nan, lat, lon, 495.0), v, link).result == mavlink.MAV_RESULT_DENIED
    v.armed, v.landed, v.position = True, LandedState.IN_AIR, np.array([1.0, 1.0, -3.0])
    v.target = v.position.copy()
    assert commands.dispatch(_long(192, -1, 1, 0, nan, lat, lon, 495.0), v, link).accepted
    np.testing.assert_allclose(v.target, [6.0, -2.0, -5.0], atol=1e-6)  # origin 490 m AMSL: 495 m is 5 m up
    assert (v.main, v.sub) == (px4_modes.MainMode.AUTO, px4_modes.AutoSubMode.LOITER) and v.yaw is None
    req = commands.CommandRequest(192, (2.0, 0, 0, 0.5, nan, nan, 10.0), mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    assert commands.dispatch(req, v, link).accepted
    np.testing.assert_allclose(v.target, [6.0, -2.0, -8.0])  # 10 m above home (488 m) is 8 m above the origin
    assert v.yaw == 0.5 and v.cruise_speed == 2.0
    assert commands.dispatch(_long(192, -1, 2, 0, 0.25, nan, nan, nan), v, link).accepted  # relative yaw
    assert v.yaw == pytest.approx(1.25)
    assert commands.dispatch(_long(192, -1, 0, 0, nan, 95.0, lon, nan), v, link).result == mavlink.MAV_RESULT_DENIED
    np.testing.assert_allclose(v.target, [6.0, -2.0, -8.0])
    msg = mavlink.MAVLink_command_int_message(1, 1, mavlink.MAV_FRAME_GLOBAL_INT, 192, 0, 0, -1, 0, 0, nan,
                                              commands.INT_UNSET, commands.INT_UNSET, 491.0)
    req = commands.CommandRequest.from_message(msg)
    assert math.isnan(req.params[4]) and math.isnan(req.params[5])
    assert commands.dispatch(req, v, link).accepted
    np.testing.assert_allclose(v.target, [6.0, -2.0, -1.0])


def test_auto_disarm_counts_idle_time_on_the_ground():
    ad = AutoDisarm(timeout=10.0)
    ground, air = LandedState.ON_GROUND, LandedState.IN_AIR
    assert not ad.check(0.0, True, ground) and not ad.check(9.9, True, ground)
    assert ad.check(10.0, True, ground)
    assert not ad.check(10.1, True, ground)  # once, then counting again
    assert not ad.check(15.0, True, LandedState.TAKEOFF) and not ad.check(30.0, True, air)
    # landed after a flight: COM_DISARM_LAND's business, not the pre-flight timeout's
    assert not ad.check(31.0, True, ground) and not ad.check(60.0, True, ground)
    assert not ad.check(61.0, False, ground)  # disarmed: the next arming counts again
    assert not ad.check(70.0, True, ground) and not ad.check(79.9, True, ground) and ad.check(80.0, True, ground)
    off = AutoDisarm(timeout=0.0)
    assert not any(off.check(t, True, ground) for t in (0.0, 100.0, 1000.0))


def test_stored_fence_and_rally_items_checked():
    fence = mission.RawItem(0, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0, 1,
                            20.0, 0, 0, 0, 473977420, 85455940, 0.0)
    mission.check_stored_item(fence, mission.FENCE)
    with pytest.raises(mission.ItemError) as err:
        mission.check_stored_item(fence, mission.RALLY)
    assert err.value.code == mavlink.MAV_MISSION_UNSUPPORTED
    from dataclasses import replace

    with pytest.raises(mission.ItemError) as err:
        mission.check_stored_item(replace(fence, param1=0.0), mission.FENCE)
    assert err.value.code == mavlink.MAV_MISSION_INVALID_PARAM1
    rally = replace(fence, command=mavlink.MAV_CMD_NAV_RALLY_POINT, z=math.nan)
    with pytest.raises(mission.ItemError) as err:
        mission.check_stored_item(rally, mission.RALLY)
    assert err.value.code == mavlink.MAV_MISSION_INVALID_PARAM7
