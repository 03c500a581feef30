"""PX4 behaviours of the real fleet's ground-station face: ``quadcosim run --ground-links`` (FMU
plants, gateway, controller process) driven over real UDP by pymavlink and MAVSDK as a ground
station would, against PX4's parameters:

- parameters: PX4's set, answers to unknown names as PX4's, ``PARAM_VALUE`` broadcast when a
  command changes one (``MAV_CMD_USER_3`` → ``FORM_SHAPE``);
- missions turn the nose towards the next waypoint (``MPC_YAW_MODE`` 0);
- home is where the vehicle arms, sent at once in ``HOME_POSITION``;
- return: climb to ``RTL_RETURN_ALT``, fly home, descend to ``RTL_DESCEND_ALT``, wait
  ``RTL_LAND_DELAY``, land;
- geofence breach → PX4's STATUSTEXT and ``GF_ACTION`` (hold);
- ``MAV_CMD_DO_LAND_START`` (MAVProxy's ``land``): CANCELLED without a landing sequence, else the
  mission from its ``DO_LAND_START`` item.

The fleet runs in lockstep, faster than real time; every wait is "until it happened" with a
bounded limit. Times inside the flight are read from the vehicle's own clock (``time_boot_ms``).
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # pymavlink's mavutil picks the MAVLink 2 dialect from this

import math
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation import px4_modes
from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN, geodetic_to_ned, ned_to_geodetic
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.vehicle_api import MAV_RESULT_CANCELLED

NAN = math.nan
ALT = DEFAULT_ORIGIN[2]
#: MAVSDK's System.autopilot_type() of a PX4 autopilot
PX4_AUTOPILOT = 1
SCENARIO = """
name = "px4_behaviours"
description = "A leader and one follower at 3 m for the PX4 behaviour tests."
duration = 7200.0
dt = 0.004
mode = "lockstep"
controller = "backstepping"
seed = 1
start = "hover"

[formation]
shape = "triangle"
offsets = [[-3.0, 3.0]]
frame = "world"
altitude = 3.0
join_time = 5.0
transition_time = 3.0

[avoidance]
member_distance = 2.0

[path]
kind = "straight"
heading = 0.0
length = 200.0
speed = 1.0
velocity_limit = 2.0

[[team]]
name = "leader"
role = "leader"
position = [0.0, 0.0]

[[team]]
name = "follower"
role = "follower"
position = [-3.0, 3.0]
"""


class Fleet:
    """``quadcosim run --ground-links`` of the two-vehicle scenario as a child process."""

    def __init__(self, tmp: Path, offset: int) -> None:
        self.offset = offset
        scenario = tmp / "px4_behaviours.toml"
        scenario.write_text(SCENARIO, encoding="utf-8")
        self.log = open(tmp / "run.log", "w+", encoding="utf-8")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "quadcosim.cli", "run", str(scenario), "--ground-links", "--no-progress",
             "--no-figures", "--port-offset", str(offset), "--out", str(tmp / "results")],
            stdout=self.log, stderr=subprocess.STDOUT)  # fmt: skip

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(60)
        finally:
            self.log.close()

    def output(self) -> str:
        return Path(self.log.name).read_text(encoding="utf-8")


@pytest.fixture
def fleet(tmp_path, port_offset):
    run = Fleet(tmp_path, port_offset)
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{14540 + port_offset}", source_system=245,
                                      source_component=190, dialect="common")  # fmt: skip
    try:
        deadline = time.monotonic() + 60.0
        while conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2) is None:
            assert run.proc.poll() is None and time.monotonic() < deadline, run.output()
        yield run, conn
        assert run.proc.poll() is None, run.output()  # the run survived the test
    finally:
        conn.close()
        status = run.stop()
    assert status == 130, run.output()  # interrupted by the test


def wait_msg(conn, kind: str | list[str], timeout: float, cond=lambda m: True, sysid: int = 1):
    """The next ``kind`` from ``sysid`` satisfying ``cond`` within ``timeout`` wall seconds, else None."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.1)
        if msg is not None and msg.get_srcSystem() == sysid and cond(msg):
            return msg
    return None


def need(conn, kind, timeout: float, cond=lambda m: True, what: str = "", sysid: int = 1):
    msg = wait_msg(conn, kind, timeout, cond, sysid)
    assert msg is not None, f"no {kind} ({what}) within {timeout:g} s"
    return msg


def command(conn, cmd: int, *p: float, timeout: float = 5.0) -> int:
    conn.mav.command_long_send(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
    return need(conn, "COMMAND_ACK", timeout, lambda m: m.command == cmd, f"ack of {cmd}").result


def set_param(conn, name: str, value: float, integer: bool = False) -> None:
    wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if integer else float(value)
    conn.mav.param_set_send(1, 1, name.encode(), wire, mavlink.MAV_PARAM_TYPE_INT32 if integer else mavlink.MAV_PARAM_TYPE_REAL32)
    need(conn, "PARAM_VALUE", 5.0, lambda m: m.param_id == name, f"echo of {name}")


def position(conn) -> tuple[float, float, float]:
    p = need(conn, "LOCAL_POSITION_NED", 5.0, what="leader position")
    return p.x, p.y, p.z


def latlon(north: float, east: float) -> tuple[int, int]:
    lat, lon, _ = ned_to_geodetic([north, east, 0.0], DEFAULT_ORIGIN)
    return round(lat * 1e7), round(lon * 1e7)


def upload(conn, items: list[tuple], mission_type: int = mavlink.MAV_MISSION_TYPE_MISSION) -> int:
    conn.mav.mission_count_send(1, 1, len(items), mission_type)
    while True:
        msg = need(conn, ["MISSION_REQUEST_INT", "MISSION_ACK"], 5.0, what="mission upload")
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        frame, cmd, p1, x, y, z = items[msg.seq]
        conn.mav.mission_item_int_send(1, 1, msg.seq, frame, cmd, 0, 1, p1, 0, 0, NAN, x, y, z, mission_type)


def goto(conn, north: float, east: float, height: float) -> None:
    x, y = latlon(north, east)
    conn.mav.command_int_send(1, 1, mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_DO_REPOSITION, 0, 0, -1, 1, 0, NAN,
                              x, y, ALT + height)
    assert need(conn, "COMMAND_ACK", 5.0, lambda m: m.command == mavlink.MAV_CMD_DO_REPOSITION).result == 0


def track(conn, until, timeout: float, what: str) -> list:
    """LOCAL_POSITION_NED of the leader until ``until(samples)`` holds; the samples."""
    samples = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.1)
        if msg is None or msg.get_srcSystem() != 1:
            continue
        samples.append((msg.time_boot_ms * 1e-3, msg.x, msg.y, msg.z))
        if until(samples):
            return samples
    pytest.fail(f"timed out after {timeout:g} s waiting for {what}")


def landed(conn, timeout: float = 30.0) -> None:
    need(conn, "EXTENDED_SYS_STATE", timeout, lambda m: m.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND, "on ground")


def take_off(conn, height: float = 3.0) -> None:
    assert command(conn, mavlink.MAV_CMD_NAV_TAKEOFF, NAN, NAN, NAN, NAN, NAN, NAN, ALT + height) == 0
    track(conn, lambda s: abs(s[-1][3] + height) < 0.15, 30.0, f"take-off to {height} m")


def test_parameters_as_px4(fleet):
    run, conn = fleet
    conn.mav.param_request_read_send(1, 1, b"RTL_RETURN_ALT", -1)
    assert need(conn, "PARAM_VALUE", 5.0, lambda m: m.param_id == "RTL_RETURN_ALT").param_value == 60.0
    conn.mav.param_request_read_send(1, 1, b"GF_ACTION", -1)
    gf = need(conn, "PARAM_VALUE", 5.0, lambda m: m.param_id == "GF_ACTION")
    assert gf.param_type == mavlink.MAV_PARAM_TYPE_INT32 and struct.unpack("<i", struct.pack("<f", gf.param_value))[0] == 2
    conn.mav.param_request_read_send(1, 1, b"NOT_A_PX4_PARAM", -1)
    assert wait_msg(conn, "PARAM_VALUE", 1.0, lambda m: m.param_id == "NOT_A_PX4_PARAM") is None  # PX4: no answer
    conn.mav.param_set_send(1, 1, b"NOT_A_PX4_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    note = need(conn, "STATUSTEXT", 5.0, lambda m: "[pm] unknown param: NOT_A_PX4_PARAM" in m.text)
    assert note.severity == mavlink.MAV_SEVERITY_INFO
    # a command changes a parameter: every partner gets PARAM_VALUE, unasked
    assert command(conn, mavlink.MAV_CMD_USER_3, 1, NAN) == mavlink.MAV_RESULT_ACCEPTED
    shape = need(conn, "PARAM_VALUE", 5.0, lambda m: m.param_id == "FORM_SHAPE", "FORM_SHAPE broadcast")
    assert struct.unpack("<i", struct.pack("<f", shape.param_value))[0] == 1
    # MAVSDK reads and writes the return altitude through RTL_RETURN_ALT
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    try:
        sdk.add_any_connection(f"udpin://127.0.0.1:{14550 + run.offset}")
        deadline = time.monotonic() + 20.0
        # MAVSDK answers PX4's way once it knows the autopilot is PX4 (HEARTBEAT.autopilot)
        while time.monotonic() < deadline and not (
                len(systems := sdk.get_systems()) == 2 and all(s.autopilot_type() == PX4_AUTOPILOT for s in systems)):
            time.sleep(0.05)
        leader = {s.get_system_id(): s for s in sdk.get_systems()}[1]
        action = Action(leader)
        assert action.get_return_to_launch_altitude() == pytest.approx(60.0)
        action.set_return_to_launch_altitude(7.5)
        assert action.get_return_to_launch_altitude() == pytest.approx(7.5)
    finally:
        sdk.destroy()
    echo = need(conn, "PARAM_VALUE", 5.0, lambda m: m.param_id == "RTL_RETURN_ALT", "broadcast of MAVSDK's set")
    assert echo.param_value == 7.5


def test_mission_heading_home_on_arming_and_return(fleet):
    _, conn = fleet
    set_param(conn, "MPC_XY_CRUISE", 2.0)
    # hold, then a waypoint due east: the nose turns east (MPC_YAW_MODE 0), no faster than MPC_YAWRAUTO_MAX
    assert command(conn, mavlink.MAV_CMD_DO_SET_MODE, 1, MainMode.AUTO, AutoSubMode.LOITER) == 0
    track(conn, lambda s: len(s) > 20 and math.dist(s[-1][1:], s[-20][1:]) < 0.02, 30.0, "the hold")
    n0, e0, _ = position(conn)
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    assert upload(conn, [(rel, mavlink.MAV_CMD_NAV_WAYPOINT, 0, *latlon(n0, e0 + 8.0), 3.0)]) == 0
    assert command(conn, mavlink.MAV_CMD_MISSION_START) == mavlink.MAV_RESULT_ACCEPTED
    first = need(conn, "ATTITUDE", 5.0)
    turned = need(conn, "ATTITUDE", 20.0, lambda m: abs(m.yaw - math.pi / 2) < 0.05, "heading east")
    assert turned.time_boot_ms - first.time_boot_ms >= 0.9 * (math.pi / 2 - abs(first.yaw)) / math.radians(45.0) * 1e3
    need(conn, "MISSION_ITEM_REACHED", 30.0, lambda m: m.seq == 0, "waypoint reached")
    assert abs(need(conn, "ATTITUDE", 2.0).yaw - math.pi / 2) < 0.1
    # land there, arm: home moves to where the vehicle armed, and HOME_POSITION says so at once
    assert command(conn, mavlink.MAV_CMD_NAV_LAND) == 0
    landed(conn)
    need(conn, "HEARTBEAT", 20.0, lambda m: not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, "disarmed")
    pn, pe, _ = position(conn)
    assert math.hypot(pn - n0, pe - e0 - 8.0) < 0.5
    while conn.recv_match(blocking=False) is not None:
        pass  # from here on, only fresh messages
    old = need(conn, "HOME_POSITION", 10.0, what="the 5 s stream")  # the old home; the next one is 5 s away
    assert math.hypot(old.x - pn, old.y - pe) > 5.0
    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    sent = time.monotonic()
    home = need(conn, "HOME_POSITION", 2.0, lambda m: math.hypot(m.x - pn, m.y - pe) < 0.3, "new home")
    assert time.monotonic() - sent < 2.0  # not the 5 s stream: sent when home moved
    hn, he, _ = geodetic_to_ned(home.latitude * 1e-7, home.longitude * 1e-7, home.altitude * 1e-3, DEFAULT_ORIGIN)
    assert math.hypot(hn - pn, he - pe) < 0.3
    assert abs(2.0 * math.atan2(home.q[3], home.q[0]) - math.pi / 2) < 0.15  # home's heading: east
    take_off(conn)
    goto(conn, pn - 6.0, pe, 3.0)
    track(conn, lambda s: math.dist(s[-1][1:], (pn - 6.0, pe, -3.0)) < 0.3, 40.0, "reposition")
    track(conn, lambda s: len(s) > 20 and math.dist(s[-1][1:], s[-20][1:]) < 0.02, 30.0, "a standstill")
    # return: climb to RTL_RETURN_ALT first, fly to the new home, descend to RTL_DESCEND_ALT, wait, land
    assert command(conn, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10000) == 0
    for name, value in (("RTL_RETURN_ALT", 6.0), ("RTL_DESCEND_ALT", 4.0), ("RTL_LAND_DELAY", 3.0)):
        set_param(conn, name, value)
    set_param(conn, "RTL_CONE_ANG", 0, integer=True)
    assert command(conn, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH) == 0
    need(conn, "STATUSTEXT", 5.0, lambda m: "Return: start return at 6 m" in m.text, "return notice")
    samples = track(conn, lambda s: s[-1][3] > -0.2 and math.hypot(s[-1][1] - pn, s[-1][2] - pe) < 0.5, 90.0,
                    "return and landing at the new home")
    start = samples[0]
    climbed = next(k for k, s in enumerate(samples) if s[3] < -5.7)
    assert all(math.hypot(s[1] - start[1], s[2] - start[2]) < 0.3 for s in samples[:climbed])  # up before over
    over = next(k for k, s in enumerate(samples) if math.hypot(s[1] - pn, s[2] - pe) < 0.5)
    assert min(s[3] for s in samples[climbed:over]) > -6.5 and max(s[3] for s in samples[climbed:over]) < -5.4
    hold = [s for s in samples[over:] if abs(s[3] + 4.0) < 0.3]
    assert hold and hold[-1][0] - hold[0][0] >= 2.5  # RTL_LAND_DELAY (3 s) at RTL_DESCEND_ALT (vehicle clock)
    assert min(s[3] for s in samples[over:]) > -6.5  # no climb back over home
    landed(conn)


def test_geofence_breach_and_landing_sequence(fleet):
    _, conn = fleet
    set_param(conn, "MPC_XY_CRUISE", 2.0)
    hn, he, _ = position(conn)
    hn, he = round(hn, 2), round(he, 2)
    # no landing sequence in the mission (the scenario's path): PX4 answers CANCELLED
    assert command(conn, mavlink.MAV_CMD_DO_LAND_START) == MAV_RESULT_CANCELLED
    fence = [(mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 5.0, *latlon(hn, he), 0.0)]
    assert upload(conn, fence, mavlink.MAV_MISSION_TYPE_FENCE) == mavlink.MAV_MISSION_ACCEPTED
    goto(conn, hn, he + 12.0, 3.0)  # GF_ACTION 2 (PX4's default): hold at the breach
    text = need(conn, "STATUSTEXT", 30.0, lambda m: m.text.startswith("Geofence violation"), "breach")
    assert text.severity == mavlink.MAV_SEVERITY_CRITICAL and "approaching or outside" in text.text
    need(conn, "STATUSTEXT", 5.0, lambda m: "geofence breached, hold" in m.text, "hold")
    samples = track(conn, lambda s: len(s) > 30 and math.dist(s[-1][1:3], s[-30][1:3]) < 0.02, 30.0, "stopped")
    assert 5.0 < math.hypot(samples[-1][1] - hn, samples[-1][2] - he) < 7.5  # stopped at the fence, not 12 m out
    # MAVProxy's "land": the mission's landing sequence from its DO_LAND_START item
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    items = [(rel, mavlink.MAV_CMD_NAV_WAYPOINT, 0, *latlon(hn + 40.0, he), 3.0),
             (rel, mavlink.MAV_CMD_DO_LAND_START, 0, 0, 0, 0.0),
             (rel, mavlink.MAV_CMD_NAV_WAYPOINT, 0, *latlon(hn + 1.0, he + 1.0), 3.0),
             (rel, mavlink.MAV_CMD_NAV_LAND, 0, *latlon(hn + 1.0, he + 1.0), 0.0)]
    assert upload(conn, items) == mavlink.MAV_MISSION_ACCEPTED
    conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_DO_LAND_START, 0, 0, 0, 0, 0, 0, 0, 0)
    acks, reached, modes = {}, [], []
    deadline = time.monotonic() + 40.0
    while not (reached and reached[-1] == 3 and modes):
        assert time.monotonic() < deadline, f"landing sequence: acks {acks}, reached {reached}, modes {modes}"
        msg = wait_msg(conn, ["COMMAND_ACK", "MISSION_ITEM_REACHED", "HEARTBEAT"], 1.0)
        if msg is None:
            continue
        if msg.get_type() == "COMMAND_ACK":
            acks[msg.command] = msg.result
            if msg.command == mavlink.MAV_CMD_DO_LAND_START:
                time.sleep(0.2)  # a state published since the command: then ask for a heartbeat
                conn.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                           mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0)
        elif msg.get_type() == "MISSION_ITEM_REACHED":
            reached.append(msg.seq)
        elif mavlink.MAV_CMD_REQUEST_MESSAGE in acks:
            modes.append(px4_modes.decode_custom_mode(msg.custom_mode))
    assert acks[mavlink.MAV_CMD_DO_LAND_START] == mavlink.MAV_RESULT_ACCEPTED
    assert 0 not in reached and reached[:1] == [1]  # from DO_LAND_START on: the 40 m waypoint never flown
    assert modes[0] == (MainMode.AUTO, AutoSubMode.MISSION)
    landed(conn)
    n, e, _ = position(conn)
    assert math.hypot(n - hn - 1.0, e - he - 1.0) < 0.5
