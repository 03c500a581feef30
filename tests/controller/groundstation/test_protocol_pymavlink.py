"""Every ground-station protocol over real UDP, with pymavlink as the ground station.

The vehicle is the in-memory double of gcs_double.py behind a real GroundLink (see there).
"""

from __future__ import annotations

import hashlib
import math
import os
import socket
import struct
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from gcs_double import start_vehicle, wait_for
from quadcosim.controller.groundstation import commands, px4_modes
from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN, geodetic_to_ned, ned_to_geodetic
from quadcosim.controller.groundstation.vehicle_api import LandedState, MissionCommand
from quadcosim.controller.groundstation.link import CAPABILITIES
from quadcosim.core.ports import OFFBOARD_EXTRA_LOCAL_SHIFT

NAN = math.nan


def connect(gcs):
    """Wait for the vehicle's heartbeat (so the GCS socket knows where to answer)."""
    hb = wait_for(gcs, "HEARTBEAT", condition=lambda m: m.get_srcSystem() == 1)
    assert hb is not None, "no heartbeat from sysid 1"
    return hb


def command(gcs, cmd: int, *p: float, target: int = 1, timeout: float = 3.0):
    full = list(p) + [0.0] * (7 - len(p))
    gcs.mav.command_long_send(target, 1, cmd, 0, *full)
    return wait_for(gcs, "COMMAND_ACK", timeout, condition=lambda m: m.command == cmd)


def statustext(gcs, fragment: str, timeout: float = 3.0):
    return wait_for(gcs, "STATUSTEXT", timeout, condition=lambda m: fragment in m.text)


def test_connect_checks_ground_stations_make(vehicle, gcs):
    link, veh, _ = vehicle
    hb = connect(gcs)
    assert hb.get_srcComponent() == 1
    assert hb.type == mavlink.MAV_TYPE_QUADROTOR and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert px4_modes.decode_custom_mode(hb.custom_mode) == (px4_modes.MainMode.AUTO, px4_modes.AutoSubMode.LOITER)
    status = wait_for(gcs, "SYS_STATUS")
    for bit in (mavlink.MAV_SYS_STATUS_SENSOR_GPS, mavlink.MAV_SYS_STATUS_PREARM_CHECK):
        assert status.onboard_control_sensors_present & status.onboard_control_sensors_enabled \
            & status.onboard_control_sensors_health & bit
    assert wait_for(gcs, "GPS_RAW_INT").fix_type == mavlink.GPS_FIX_TYPE_3D_FIX
    ack = command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    home = wait_for(gcs, "HOME_POSITION")
    assert (home.latitude, home.longitude, home.altitude) == (
        round(DEFAULT_ORIGIN[0] * 1e7), round(DEFAULT_ORIGIN[1] * 1e7), round(DEFAULT_ORIGIN[2] * 1e3))
    assert command(gcs, mavlink.MAV_CMD_GET_HOME_POSITION).result == mavlink.MAV_RESULT_ACCEPTED
    assert wait_for(gcs, "HOME_POSITION") is not None
    assert command(gcs, mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION).result == 0
    version = wait_for(gcs, "AUTOPILOT_VERSION")
    assert version.capabilities == CAPABILITIES
    fence_rally = mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    assert version.capabilities & fence_rally == fence_rally  # fences enforced, rally points stored
    assert not version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP
    for mission_type in (mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY):
        gcs.mav.mission_request_list_send(1, 1, mission_type)
        count = wait_for(gcs, "MISSION_COUNT", condition=lambda m, t=mission_type: m.mission_type == t)
        assert count is not None and count.count == 0
    streams = {"ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "EXTENDED_SYS_STATE",
               "BATTERY_STATUS", "ALTITUDE", "VFR_HUD", "MISSION_CURRENT"}
    seen = set()
    deadline = time.monotonic() + 3.0
    while streams - seen and time.monotonic() < deadline:
        msg = gcs.recv_match(blocking=True, timeout=0.1)
        if msg is not None:
            seen.add(msg.get_type())
    assert streams <= seen


def test_arm_takeoff_land_and_refusals(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    idle = link.battery.state.current  # disarmed: avionics only
    assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
    assert wait_for(gcs, "HEARTBEAT", condition=lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    ack = command(gcs, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, DEFAULT_ORIGIN[2] + 4.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert ("takeoff", pytest.approx(4.0)) in veh.calls
    assert wait_for(gcs, "EXTENDED_SYS_STATE", 8.0, lambda m: m.landed_state == LandedState.IN_AIR)
    flying = wait_for(gcs, "BATTERY_STATUS", 3.0, lambda m: m.current_battery > 200)  # hover ≈ 3.2 A, in cA
    assert flying is not None and link.battery.state.current > 10 * idle
    assert link.battery.state.consumed > 0 and link.battery.state.remaining < 1.0
    ack = command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert statustext(gcs, "in air") is not None
    ack = command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.5)  # malformed: neither 0 nor 1
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert statustext(gcs, "0 or 1") is not None
    assert command(gcs, 42424).result == mavlink.MAV_RESULT_UNSUPPORTED
    # COMMAND_INT take-off in the relative frame and DO_SET_MODE to PX4 modes
    gcs.mav.command_int_send(1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0,
                             NAN, NAN, NAN, NAN, 0, 0, 6.0)
    assert wait_for(gcs, "COMMAND_ACK", condition=lambda m: m.command == mavlink.MAV_CMD_NAV_TAKEOFF).result == 0
    assert veh.calls[-1] == ("takeoff", 6.0)
    assert command(gcs, mavlink.MAV_CMD_DO_SET_MODE, 1, px4_modes.MainMode.AUTO, 99).result == mavlink.MAV_RESULT_DENIED
    assert command(gcs, mavlink.MAV_CMD_NAV_LAND).result == mavlink.MAV_RESULT_ACCEPTED
    assert wait_for(gcs, "HEARTBEAT", 12.0, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert wait_for(gcs, "EXTENDED_SYS_STATE", 3.0, lambda m: m.landed_state == LandedState.ON_GROUND)


def test_formation_commands(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    assert command(gcs, commands.CMD_FORMATION_START).result == 0 and veh.formation["flying"]
    assert command(gcs, commands.CMD_FORMATION_SHAPE, 1, 12.0).result == 0
    assert veh.formation == {"flying": True, "shape": 1, "spacing": 12.0}
    assert command(gcs, commands.CMD_FORMATION_SHAPE, 0, -3.0).result == mavlink.MAV_RESULT_DENIED
    assert statustext(gcs, "spacing") is not None
    assert command(gcs, commands.CMD_FORMATION_STOP).result == 0 and not veh.formation["flying"]


def test_message_intervals_timesync_ping(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert command(gcs, mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_HEARTBEAT).result == 0
    assert wait_for(gcs, "MESSAGE_INTERVAL", condition=lambda m: m.message_id == 0).interval_us == 1_000_000
    assert command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 40_000).result == 0
    assert wait_for(gcs, "MESSAGE_INTERVAL", condition=lambda m: m.message_id == att).interval_us == 40_000
    assert command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, -1).result == 0
    assert wait_for(gcs, "MESSAGE_INTERVAL", condition=lambda m: m.message_id == att).interval_us == -1
    time.sleep(0.3)
    while gcs.recv_match(blocking=False) is not None:
        pass
    assert wait_for(gcs, "ATTITUDE", 1.0) is None  # disabled
    assert command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1000).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert command(gcs, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, att, 0).result == 0
    assert wait_for(gcs, "ATTITUDE") is not None
    gcs.mav.timesync_send(0, 123456789)
    sync = wait_for(gcs, "TIMESYNC", condition=lambda m: m.ts1 == 123456789)
    assert sync is not None and sync.tc1 > 0
    request = struct.pack("<HBBBBBBI", 5, 0, 4, 0, 0, 0, 0, 0) + b"@PARAM/param.pck"  # FTP OpenFileRO
    gcs.mav.file_transfer_protocol_send(0, 1, 1, list(request.ljust(251, b"\0")))
    nak = wait_for(gcs, "FILE_TRANSFER_PROTOCOL")
    seq, _, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(nak.payload))
    assert (seq, opcode, size, req_opcode, nak.payload[12]) == (6, 129, 1, 4, 7)  # NAK: unknown command
    gcs.mav.ping_send(42, 7, 0, 0)
    pong = wait_for(gcs, "PING", condition=lambda m: m.seq == 7)
    assert pong.time_usec == 42 and (pong.target_system, pong.target_component) == (255, 190)


def _param(gcs, name: str):
    return wait_for(gcs, "PARAM_VALUE", condition=lambda m: m.param_id == name)


def test_parameters_live(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    gcs.mav.param_request_list_send(1, 1)
    names = set()
    first = wait_for(gcs, "PARAM_VALUE")
    names.add(first.param_id)
    while len(names) < first.param_count:
        msg = wait_for(gcs, "PARAM_VALUE")
        assert msg is not None, f"only {sorted(names)} of {first.param_count}"
        names.add(msg.param_id)
    assert {"FORM_KP", "FORM_SHAPE", "MIS_TAKEOFF_ALT", "COM_OF_LOSS_T", "RTL_RETURN_ALT", "GF_ACTION", "MPC_YAW_MODE",
            "NAV_RCL_ACT", "NAV_DLL_ACT", "COM_DL_LOSS_T", "BAT1_N_CELLS", "SYS_AUTOSTART", "MAV_TYPE"} <= names
    gcs.mav.param_set_send(1, 1, b"FORM_KP", 2.5, mavlink.MAV_PARAM_TYPE_REAL32)
    assert _param(gcs, "FORM_KP").param_value == 2.5 and veh.gain == 2.5
    gcs.mav.param_set_send(1, 1, b"FORM_KP", 99.0, mavlink.MAV_PARAM_TYPE_REAL32)  # out of range
    assert _param(gcs, "FORM_KP").param_value == 2.5 and veh.gain == 2.5
    assert statustext(gcs, "out of range") is not None
    one = struct.unpack("<f", struct.pack("<i", 1))[0]  # PX4 bytewise int encoding
    gcs.mav.param_set_send(1, 1, b"FORM_SHAPE", one, mavlink.MAV_PARAM_TYPE_INT32)
    echo = _param(gcs, "FORM_SHAPE")
    assert echo.param_type == mavlink.MAV_PARAM_TYPE_INT32 and struct.unpack("<i", struct.pack("<f", echo.param_value))[0] == 1
    assert veh.formation["shape"] == 1
    gcs.mav.param_request_read_send(1, 1, b"", link.params.index("MIS_TAKEOFF_ALT"))
    assert _param(gcs, "MIS_TAKEOFF_ALT").param_value == 2.5
    # PX4's answers to what it cannot serve (mavlink_parameters.cpp)
    gcs.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    text = statustext(gcs, "[pm] unknown param: NO_SUCH_PARAM")
    assert text is not None and text.severity == mavlink.MAV_SEVERITY_INFO
    gcs.mav.param_request_read_send(1, 1, b"NO_SUCH_PARAM", -1)
    assert wait_for(gcs, "PARAM_VALUE", 1.0, lambda m: m.param_id == "NO_SUCH_PARAM") is None  # no answer at all
    gcs.mav.param_request_read_send(1, 1, b"", len(link.params) + 5)
    assert statustext(gcs, f"[pm] unknown param ID: {len(link.params) + 5}") is not None
    gcs.mav.param_set_send(1, 1, b"FORM_SHAPE", 0.0, mavlink.MAV_PARAM_TYPE_REAL32)  # an INT32 parameter
    assert statustext(gcs, "[pm] param types mismatch param: FORM_SHAPE") is not None and veh.formation["shape"] == 1
    gcs.mav.param_set_send(1, 1, b"NAV_RCL_ACT", struct.unpack("<f", struct.pack("<i", 4))[0], mavlink.MAV_PARAM_TYPE_INT32)
    assert statustext(gcs, "NAV_RCL_ACT = 4 is not one of 1, 2, 3") is not None and link.settings.rcl_action == 2


def _upload(gcs, items: list[tuple], mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> int:
    gcs.mav.mission_count_send(1, 1, len(items), mission_type)
    while True:
        msg = wait_for(gcs, ["MISSION_REQUEST_INT", "MISSION_ACK"])
        assert msg is not None, "vehicle stopped asking for items"
        assert msg.mission_type == mission_type
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        frame, cmd, p1, p2, x, y, z = items[msg.seq]
        gcs.mav.mission_item_int_send(1, 1, msg.seq, frame, cmd, 0, 1, p1, p2, 0, NAN, x, y, z, mission_type)


#: a download's request unanswered for this long [s wall] is sent again, at most REQUEST_TRIES times
REQUEST_TIMEOUT = 1.0
REQUEST_TRIES = 5


def _request(gcs, send, kind: str, condition):
    """``send()`` a request and wait for its answer, sending it again when none comes within
    REQUEST_TIMEOUT, as ground stations do in the mission protocol: an answer can be lost (UDP:
    on a loaded machine the test's socket buffer overflows with telemetry while the test is
    descheduled). A repeated answer that comes late is skipped by the next wait's condition."""
    for _ in range(REQUEST_TRIES):
        send()
        msg = wait_for(gcs, kind, REQUEST_TIMEOUT, condition)
        if msg is not None:
            return msg
    return None


def _download(gcs, mission_type: int) -> list:
    count = _request(gcs, lambda: gcs.mav.mission_request_list_send(1, 1, mission_type), "MISSION_COUNT",
                     lambda m: m.mission_type == mission_type)  # fmt: skip
    assert count is not None, f"no MISSION_COUNT for mission type {mission_type}"
    got = []
    for seq in range(count.count):
        item = _request(gcs, lambda s=seq: gcs.mav.mission_request_int_send(1, 1, s, mission_type), "MISSION_ITEM_INT",
                        lambda m, s=seq: m.seq == s)  # fmt: skip
        assert item is not None and item.mission_type == mission_type
        got.append(item)
    gcs.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_ACCEPTED, mission_type)
    return got


def test_mission_upload_download_fly_clear(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    lat, lon, _ = ned_to_geodetic([3.0, 1.0, 0.0], DEFAULT_ORIGIN)
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [
        (rel, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 3.0),
        (rel, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 0.3, round(lat * 1e7), round(lon * 1e7), 3.0),
        (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 0.3, 0, 20000, -3.0),
    ]
    assert _upload(gcs, items) == mavlink.MAV_MISSION_ACCEPTED
    flown = veh.mission
    assert [i.command for i in flown] == [MissionCommand.TAKEOFF, MissionCommand.WAYPOINT, MissionCommand.WAYPOINT]
    assert flown[1].position == pytest.approx([3.0, 1.0, -3.0], abs=0.02)
    assert flown[2].position == pytest.approx([0.0, 2.0, -3.0])
    gcs.mav.mission_request_list_send(1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    assert wait_for(gcs, "MISSION_COUNT").count == 3
    for seq, (frame, cmd, _, _, x, y, z) in enumerate(items):
        gcs.mav.mission_request_int_send(1, 1, seq, mavlink.MAV_MISSION_TYPE_MISSION)
        got = wait_for(gcs, "MISSION_ITEM_INT", condition=lambda m, s=seq: m.seq == s)
        assert (got.frame, got.command, got.x, got.y, got.z) == (frame, cmd, x, y, z)
    gcs.mav.mission_ack_send(1, 1, mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_TYPE_MISSION)
    gcs.mav.mission_request_int_send(1, 1, 7, mavlink.MAV_MISSION_TYPE_MISSION)
    assert wait_for(gcs, "MISSION_ACK").type == mavlink.MAV_MISSION_INVALID_SEQUENCE
    # fly it: arm, mission mode; the vehicle reports each item reached
    veh.position[2] = -3.0  # start hovering so the double flies the path at once
    veh.landed = LandedState.IN_AIR
    assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert command(gcs, mavlink.MAV_CMD_MISSION_START).result == 0
    reached = set()
    deadline = time.monotonic() + 15.0
    while reached != {0, 1, 2} and time.monotonic() < deadline:
        msg = wait_for(gcs, "MISSION_ITEM_REACHED", 1.0)
        if msg is not None:
            reached.add(msg.seq)
    assert reached == {0, 1, 2}
    assert wait_for(gcs, "MISSION_CURRENT", condition=lambda m: m.mission_state == mavlink.MISSION_STATE_COMPLETE)
    # a bad item is refused with its reason, clear empties the mission
    assert _upload(gcs, [(mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_SET_SERVO, 1, 1500, 0, 0, 0)]) \
        == mavlink.MAV_MISSION_UNSUPPORTED
    assert len(veh.mission) == 3
    gcs.mav.mission_clear_all_send(1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
    assert wait_for(gcs, "MISSION_ACK").type == mavlink.MAV_MISSION_ACCEPTED
    assert veh.mission == [] and link.mission.count == 0


def _setpoint(gcs, x: float, y: float, z: float) -> None:
    mask = 0xFF8 & ~0x400  # position and yaw
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, x, y, z,
                                               0, 0, 0, 0, 0, 0, 0.0, 0)


def test_offboard_and_loss_failsafe(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    for name, value in ((b"COM_OF_LOSS_T", 0.3), (b"COM_OBL_LAND_T", 0.5)):
        gcs.mav.param_set_send(1, 1, name, value, mavlink.MAV_PARAM_TYPE_REAL32)
        assert _param(gcs, name.decode()).param_value == pytest.approx(value)
    veh.position[2] = -3.0
    veh.landed = LandedState.IN_AIR
    assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    ack = command(gcs, mavlink.MAV_CMD_DO_SET_MODE, 1, px4_modes.MainMode.OFFBOARD, 0)
    assert ack.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED  # no set-point stream yet
    _setpoint(gcs, 2.0, 0.0, -3.0)
    gcs.set_mode("OFFBOARD")  # pymavlink's own PX4 mode table (what MAVProxy uses)
    ack = wait_for(gcs, "COMMAND_ACK", condition=lambda m: m.command == mavlink.MAV_CMD_DO_SET_MODE)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    modes = set()
    deadline = time.monotonic() + 8.0
    while (abs(veh.position[0] - 2.0) > 0.05 or "OFFBOARD" not in modes) and time.monotonic() < deadline:
        _setpoint(gcs, 2.0, 0.0, -3.0)
        hb = wait_for(gcs, "HEARTBEAT", 0.05)
        if hb is not None:
            modes.add(mavutil.mode_string_v10(hb))
    assert veh.position[0] == pytest.approx(2.0, abs=0.05)
    assert "OFFBOARD" in modes  # pymavlink decodes the PX4 custom mode
    # the stream stops: hold, then land
    assert statustext(gcs, "lost: holding") is not None
    assert statustext(gcs, "lost: landing") is not None
    modes = [c for c in veh.calls if c[0] in ("set_mode", "land")]
    assert modes[-2:] == [("set_mode", px4_modes.MainMode.AUTO, px4_modes.AutoSubMode.LOITER), ("land",)]
    # a malformed set-point is refused with a reason and counted
    before = link.stats["setpoints_refused"]
    gcs.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0xFF8 & ~0x400,
                                               NAN, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert statustext(gcs, "not finite") is not None
    assert link.stats["setpoints_refused"] == before + 1


def test_global_setpoint_converted_to_local(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    lat, lon, _ = ned_to_geodetic([4.0, -2.0, 0.0], DEFAULT_ORIGIN)
    gcs.mav.set_position_target_global_int_send(0, 1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0xFF8 & ~0x400,
                                                round(lat * 1e7), round(lon * 1e7), 5.0, 0, 0, 0, 0, 0, 0, 0.0, 0)
    deadline = time.monotonic() + 3.0
    while not any(c[0] == "setpoint" for c in veh.calls) and time.monotonic() < deadline:
        time.sleep(0.02)
    sp = next(c[1] for c in veh.calls if c[0] == "setpoint")
    assert sp.position == pytest.approx([4.0, -2.0, -5.0], abs=0.02)


def test_manual_control_and_its_loss(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    gcs.mav.manual_control_send(1, 300, -200, 800, 1500, 0)
    assert statustext(gcs, "clamped") is not None
    manual = next(c[1] for c in veh.calls if c[0] == "manual")
    assert (manual.pitch, manual.roll, manual.throttle, manual.yaw) == (0.3, -0.2, 0.8, 1.0)
    assert link.stats["manual_clamped"] == 1
    gcs.mav.manual_control_send(2, 1000, 0, 500, 0, 0)  # for another vehicle: not ours
    assert statustext(gcs, "manual control lost") is not None
    assert veh.calls[-1] == ("manual", None)
    assert sum(1 for c in veh.calls if c[0] == "manual") == 2


def test_garbage_is_counted_and_dropped(vehicle, gcs, port_offset):
    link, veh, _ = vehicle
    connect(gcs)
    rogue = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target = ("127.0.0.1", 18570 + port_offset)
    good = mavlink.MAVLink(None, 255, 190)
    packet = bytearray(mavlink.MAVLink_ping_message(1, 99, 0, 0).pack(good))
    corrupt = bytearray(packet)
    corrupt[-1] ^= 0xFF  # bad CRC
    for data in (os.urandom(40), b"\xfd\x09", bytes(corrupt), b"\xfe" * 300, packet[:-3]):
        rogue.sendto(bytes(data), target)
    rogue.sendto(bytes(packet), target)
    rogue.settimeout(3.0)
    got = None
    while got is None:
        reply, _ = rogue.recvfrom(2048)
        for msg in good.parse_buffer(reply) or []:
            if msg.get_type() == "PING" and msg.seq == 99:
                got = msg
    assert got.time_usec == 1
    assert link.stats["garbage"] >= 4
    assert link.stats["handler_errors"] == 0
    rogue.close()
    # a command for another system is not answered
    gcs.mav.command_long_send(7, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    assert wait_for(gcs, "COMMAND_ACK", 1.0) is None and link.stats["not_for_us"] >= 1 and not veh.armed


def test_several_vehicles_ports_and_partner_replies(port_offset, gcs):
    started = [start_vehicle(sysid, port_offset) for sysid in (1, 2, 3)]
    try:
        for link, veh, _ in started:
            veh.position[:] = [float(link.sysid), 0.0, 0.0]
        positions = {}
        deadline = time.monotonic() + 5.0
        while positions != {1: 1.0, 2: 2.0, 3: 3.0} and time.monotonic() < deadline:
            msg = wait_for(gcs, "LOCAL_POSITION_NED", 1.0)
            if msg is not None:
                positions[msg.get_srcSystem()] = msg.x
        assert positions == {1: 1.0, 2: 2.0, 3: 3.0}
        for i in range(3):  # offboard API ports: 14540 + i carry vehicle i + 1 only
            api = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + i + port_offset}", source_system=254)
            try:
                hb = wait_for(api, "HEARTBEAT")
                assert hb.get_srcSystem() == i + 1
            finally:
                api.close()
        # a ground station on another port (MAVProxy's udpout) is answered where it writes from
        out = mavutil.mavlink_connection(f"udpout:127.0.0.1:{18571 + port_offset}", source_system=253)
        try:
            out.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            att = wait_for(out, "ATTITUDE")
            assert att is not None and att.get_srcSystem() == 2
        finally:
            out.close()
    finally:
        for link, _, loop in started:
            loop.stop()
            link.close()


def test_signing_required(port_offset, gcs):
    link, veh, loop = start_vehicle(1, port_offset, signing_key="quadcosim test passphrase", require_signing=True)
    try:
        connect(gcs)  # heartbeats are signed; an unsigned ground station still reads them
        ack = command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_DENIED and not veh.armed
        assert statustext(gcs, "signing is required") is not None
        gcs.mav.param_set_send(1, 1, b"FORM_KP", 3.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert statustext(gcs, "refused unsigned PARAM_SET") is not None and veh.gain == 1.5
        gcs.setup_signing(hashlib.sha256(b"not the key").digest(), sign_outgoing=True,
                          allow_unsigned_callback=lambda *_: True)
        assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_DENIED
        gcs.setup_signing(hashlib.sha256(b"quadcosim test passphrase").digest(), sign_outgoing=True)
        ack = command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and veh.armed
        assert ack._signed  # the vehicle's answer is signed with the same key
        assert link.stats["refused_unsigned"] >= 3
    finally:
        loop.stop()
        link.close()


def test_signing_optional_accepts_unsigned(port_offset, gcs):
    link, veh, loop = start_vehicle(1, port_offset, signing_key=bytes(range(32)))
    try:
        connect(gcs)
        assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == mavlink.MAV_RESULT_ACCEPTED
        assert veh.armed
    finally:
        loop.stop()
        link.close()
    with pytest.raises(ValueError, match="needs a signing_key"):
        start_vehicle(1, port_offset, require_signing=True)


def test_set_mode_message_and_long_statustext(vehicle, gcs):
    link, veh, loop = vehicle
    connect(gcs)
    gcs.mav.set_mode_send(1, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                          px4_modes.encode_custom_mode(px4_modes.MainMode.POSCTL))
    assert wait_for(gcs, "HEARTBEAT", 3.0, lambda m: mavutil.mode_string_v10(m) == "POSCTL")
    text = "obstacle ahead: the team reconfigures to a single-file line and detours around it"
    with loop.lock:
        link.statustext(text)
    chunks = {}
    while len(chunks) < 2:
        msg = wait_for(gcs, "STATUSTEXT", condition=lambda m: m.id != 0)
        assert msg is not None
        chunks[msg.chunk_seq] = msg.text
    assert chunks[0] + chunks[1] == text


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_streams_follow_the_wall_clock_not_simulation_time(port_offset, gcs):
    from gcs_double import KinematicVehicle
    from quadcosim.controller.groundstation.link import GroundLink

    clock = FakeClock()
    veh = KinematicVehicle(1)
    with GroundLink(1, veh, offset=port_offset, clock=clock) as link:
        for _ in range(1000):  # 20 s of simulation at 50x real time: 0.4 s of wall clock
            veh.step()
            link.publish(veh.snapshot())
            clock.now += 0.0004
        heartbeats = 0
        while (msg := wait_for(gcs, "HEARTBEAT", 0.5)) is not None:
            heartbeats += 1
            assert msg.get_srcSystem() == 1
        assert heartbeats == 1
        assert veh.t == pytest.approx(20.0)
        assert not link.due()
        clock.now += 1.0
        assert link.due()


def test_port_layout_and_bind_errors(port_offset):
    from gcs_double import KinematicVehicle
    from quadcosim.controller.groundstation.link import GroundLink

    with GroundLink(2, KinematicVehicle(2), offset=port_offset) as link:
        assert link.local_ports == {"gcs": 18571 + port_offset, "offboard": 14581 + port_offset}
        with pytest.raises(OSError, match="port offset"):
            GroundLink(2, KinematicVehicle(2), offset=port_offset)
    base = 20000  # a configurable base beyond the tenth vehicle
    with GroundLink(12, KinematicVehicle(12), offset=port_offset, offboard_base=base) as link:
        assert link.local_ports == {"gcs": 18581 + port_offset, "offboard": base + OFFBOARD_EXTRA_LOCAL_SHIFT + 11 + port_offset}
    with pytest.raises(ValueError, match="sysid"):
        GroundLink(0, KinematicVehicle(1), offset=port_offset)


def test_geofence_and_rally_points_stored_and_returned(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    fence_type, rally_type = mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY
    glob = mavlink.MAV_FRAME_GLOBAL_INT
    corners = [ned_to_geodetic([n, e, 0.0], DEFAULT_ORIGIN) for n, e in ((50, -50), (50, 50), (-50, 50), (-50, -50))]
    fence = [(glob, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4, 0, round(lat * 1e7), round(lon * 1e7), 0.0)
             for lat, lon, _ in corners]
    fence.append((glob, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 7.5, 0, round(corners[0][0] * 1e7),
                  round(corners[2][1] * 1e7), 0.0))
    assert _upload(gcs, fence, fence_type) == mavlink.MAV_MISSION_ACCEPTED
    assert statustext(gcs, "geofence stored (5 items)") is not None
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    rally = [(rel, mavlink.MAV_CMD_NAV_RALLY_POINT, 0, 0, round(corners[1][0] * 1e7), round(corners[1][1] * 1e7), 12.0)]
    assert _upload(gcs, rally, rally_type) == mavlink.MAV_MISSION_ACCEPTED
    assert veh.mission == [] and link.mission.count == 0  # the flown mission is untouched
    for sent, got in zip(fence, _download(gcs, fence_type), strict=True):
        assert (got.frame, got.command, got.param1, got.x, got.y) == (sent[0], sent[1], sent[2], sent[4], sent[5])
    (got,) = _download(gcs, rally_type)
    assert (got.frame, got.command, got.x, got.y, got.z) == (rel, mavlink.MAV_CMD_NAV_RALLY_POINT, *rally[0][4:])
    assert len(_download(gcs, mavlink.MAV_MISSION_TYPE_MISSION)) == 0
    # items of the wrong kind and malformed ones are refused with the result code; the stored list stays
    assert _upload(gcs, [(rel, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, 5.0)], fence_type) \
        == mavlink.MAV_MISSION_UNSUPPORTED
    assert _upload(gcs, [(glob, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, NAN, 0, 0, 0, 0.0)], fence_type) \
        == mavlink.MAV_MISSION_INVALID_PARAM1
    assert _upload(gcs, [(rel, mavlink.MAV_CMD_NAV_RALLY_POINT, 0, 0, 0, 0, NAN)], rally_type) \
        == mavlink.MAV_MISSION_INVALID_PARAM7
    assert _upload(gcs, fence[:3], fence_type) == mavlink.MAV_MISSION_INVALID  # 3 of a 4-vertex polygon
    assert len(link.mission.stored[fence_type]) == 5 and len(link.mission.stored[rally_type]) == 1
    # clear one type, then all
    # (each request below may be sent again if its answer is lost, see _request: all are idempotent)
    ack = _request(gcs, lambda: gcs.mav.mission_clear_all_send(1, 1, rally_type), "MISSION_ACK",
                   lambda m: m.mission_type == rally_type)  # fmt: skip
    assert ack.type == 0
    assert len(_download(gcs, rally_type)) == 0 and len(_download(gcs, fence_type)) == 5
    every = mavlink.MAV_MISSION_TYPE_ALL
    ack = _request(gcs, lambda: gcs.mav.mission_clear_all_send(1, 1, every), "MISSION_ACK", lambda m: m.mission_type == every)
    assert ack.type == 0
    assert len(_download(gcs, fence_type)) == 0
    ack = _request(gcs, lambda: gcs.mav.mission_count_send(1, 1, 1, 7), "MISSION_ACK",  # no such mission type
                   lambda m: m.mission_type == 7)  # fmt: skip
    assert ack.type == mavlink.MAV_MISSION_UNSUPPORTED


def test_reposition_flies_the_leader_to_a_global_position(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    lat, lon, _ = ned_to_geodetic([4.0, -3.0, 0.0], DEFAULT_ORIGIN)
    refused = command(gcs, mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, lat, lon, DEFAULT_ORIGIN[2] + 3.0)
    assert refused.result == mavlink.MAV_RESULT_DENIED  # on the ground
    assert statustext(gcs, "take off first") is not None
    assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert command(gcs, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, DEFAULT_ORIGIN[2] + 2.0).result == 0
    assert wait_for(gcs, "EXTENDED_SYS_STATE", 8.0, lambda m: m.landed_state == LandedState.IN_AIR)
    # COMMAND_LONG: degrees and metres AMSL, yaw π/2 rad; its float32 fields hold latitude to ~0.5 m only
    ack = command(gcs, mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, math.pi / 2, lat, lon, DEFAULT_ORIGIN[2] + 3.0)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    lat32, lon32 = (struct.unpack("<f", struct.pack("<f", v))[0] for v in (lat, lon))
    expected = geodetic_to_ned(lat32, lon32, DEFAULT_ORIGIN[2] + 3.0, DEFAULT_ORIGIN)
    assert veh.target == pytest.approx(expected, abs=1e-6) and veh.yaw == pytest.approx(math.pi / 2)
    assert expected == pytest.approx([4.0, -3.0, -3.0], abs=0.5)
    # COMMAND_INT: degE7, to the centimetre
    gcs.mav.command_int_send(1, 1, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
                             -1, 1, 0, math.pi / 2, round(lat * 1e7), round(lon * 1e7), DEFAULT_ORIGIN[2] + 3.0)
    ack = wait_for(gcs, "COMMAND_ACK", condition=lambda m: m.command == mavlink.MAV_CMD_DO_REPOSITION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert veh.target == pytest.approx([4.0, -3.0, -3.0], abs=0.02)
    hb = wait_for(gcs, "HEARTBEAT", condition=lambda m: m.get_srcSystem() == 1)
    assert px4_modes.decode_custom_mode(hb.custom_mode) == (px4_modes.MainMode.AUTO, px4_modes.AutoSubMode.LOITER)
    there = wait_for(gcs, "LOCAL_POSITION_NED", 10.0,
                     lambda m: math.dist((m.x, m.y, m.z), (4.0, -3.0, -3.0)) < 0.1)
    assert there is not None
    # COMMAND_INT in the relative frame, horizontal fields unset (INT32_MAX) and yaw NaN: only the altitude moves
    gcs.mav.command_int_send(1, 1, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
                             -1, 1, 0, NAN, commands.INT_UNSET, commands.INT_UNSET, 5.0)
    ack = wait_for(gcs, "COMMAND_ACK", condition=lambda m: m.command == mavlink.MAV_CMD_DO_REPOSITION)
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    # no yaw: MPC_YAW_MODE 0 (towards the waypoint), which is straight up here: the heading stays
    assert veh.target == pytest.approx([4.0, -3.0, -5.0], abs=0.02) and veh.yaw is None
    assert wait_for(gcs, "LOCAL_POSITION_NED", 5.0, lambda m: abs(m.z + 5.0) < 0.05) is not None
    assert veh.yaw_setpoint == pytest.approx(math.pi / 2)
    # NaN altitude keeps it; a new north/east and a speed
    lat2, lon2, _ = ned_to_geodetic([-2.0, 1.0, 0.0], DEFAULT_ORIGIN)
    gcs.mav.command_int_send(1, 1, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
                             1.5, 1, 0, NAN, round(lat2 * 1e7), round(lon2 * 1e7), NAN)
    assert wait_for(gcs, "COMMAND_ACK", condition=lambda m: m.command == mavlink.MAV_CMD_DO_REPOSITION).result == 0
    assert veh.target == pytest.approx([-2.0, 1.0, -5.0], abs=0.02)
    name, position, yaw, speed = [c for c in veh.calls if c[0] == "reposition"][-1]
    assert position[:2] == pytest.approx([-2.0, 1.0], abs=0.02) and math.isnan(position[2])
    assert (name, yaw, speed) == ("reposition", None, 1.5)
    # the nose turns towards the new waypoint (north-west of the vehicle), at MPC_YAWRAUTO_MAX
    assert wait_for(gcs, "ATTITUDE", 5.0, lambda m: m.yaw > 2.0) is not None
    assert wait_for(gcs, "LOCAL_POSITION_NED", 10.0, lambda m: math.dist((m.x, m.y), (-2.0, 1.0)) < 0.05) is not None
    time.sleep(0.1)
    here = veh.yaw_setpoint  # locked inside the waypoint's acceptance radius
    relative = mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE | mavlink.MAV_DO_REPOSITION_FLAGS_RELATIVE_YAW
    assert command(gcs, mavlink.MAV_CMD_DO_REPOSITION, -1, relative, 0, math.pi, NAN, NAN, NAN).result == 0
    assert veh.yaw == pytest.approx(math.remainder(here + math.pi, math.tau), abs=1e-3)  # wrapped to (−π, π]
    assert veh.target == pytest.approx([-2.0, 1.0, -5.0], abs=0.02)
    # malformed or unsafe: DENIED with a reason
    bad_lat = command(gcs, mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, 123.0, lon, NAN)
    assert bad_lat.result == mavlink.MAV_RESULT_DENIED
    assert statustext(gcs, "out of range") is not None
    below = command(gcs, mavlink.MAV_CMD_DO_REPOSITION, -1, 1, 0, NAN, NAN, NAN, DEFAULT_ORIGIN[2] - 5.0)
    assert below.result == mavlink.MAV_RESULT_DENIED and statustext(gcs, "below home") is not None
    gcs.mav.command_int_send(1, 1, mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_CMD_DO_REPOSITION, 0, 0,
                             -1, 1, 0, NAN, 0, 0, -3.0)
    ack = wait_for(gcs, "COMMAND_ACK", condition=lambda m: m.command == mavlink.MAV_CMD_DO_REPOSITION)
    assert ack.result == mavlink.MAV_RESULT_DENIED
    assert veh.target == pytest.approx([-2.0, 1.0, -5.0], abs=0.02)  # refusals changed nothing


def test_auto_disarm_when_armed_idle_on_the_ground(vehicle, gcs):
    link, veh, _ = vehicle
    connect(gcs)
    assert link.params.value("COM_DISARM_PRFLT") == 10.0  # PX4's default [s]
    gcs.mav.param_set_send(1, 1, b"COM_DISARM_PRFLT", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert wait_for(gcs, "PARAM_VALUE", condition=lambda m: m.param_id == "COM_DISARM_PRFLT").param_value == 1.0
    assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    armed_at = veh.t
    text = statustext(gcs, "auto-disarm", 5.0)
    assert text is not None and "COM_DISARM_PRFLT" in text.text and text.severity == mavlink.MAV_SEVERITY_WARNING
    assert not veh.armed and veh.t - armed_at >= 1.0  # simulation seconds
    assert wait_for(gcs, "HEARTBEAT", condition=lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    # a take-off in time keeps it armed; in the air there is no auto-disarm
    assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert command(gcs, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, DEFAULT_ORIGIN[2] + 2.0).result == 0
    assert wait_for(gcs, "EXTENDED_SYS_STATE", 8.0, lambda m: m.landed_state == LandedState.IN_AIR)
    assert statustext(gcs, "auto-disarm", 1.5) is None and veh.armed
    # off (<= 0): armed on the ground stays armed
    gcs.mav.param_set_send(1, 1, b"COM_DISARM_PRFLT", -1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    assert wait_for(gcs, "PARAM_VALUE", condition=lambda m: m.param_id == "COM_DISARM_PRFLT").param_value == -1.0
    assert command(gcs, mavlink.MAV_CMD_NAV_LAND).result == 0
    assert wait_for(gcs, "EXTENDED_SYS_STATE", 10.0, lambda m: m.landed_state == LandedState.ON_GROUND)
    assert command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
    assert statustext(gcs, "auto-disarm", 1.5) is None and veh.armed
