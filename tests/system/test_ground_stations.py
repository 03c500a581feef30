"""Ground stations command the real fleet: ``quadcosim run --ground-links`` (FMU plants, gateway,
controller process) driven over real UDP by MAVSDK (the C++ library, PyPI ``mavsdk``) and pymavlink.

The fleet runs in lockstep (as fast as the machine goes, deterministic plant and control); the
ground stations act on the wall clock, so every wait below is "until it happened" with a
generous limit, never a timing assertion.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # pymavlink's mavutil picks the MAVLink 2 dialect from this

import hashlib
import math
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.plugins.action import Action
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan
from mavsdk.plugins.offboard import Offboard, PositionNedYaw
from mavsdk.plugins.param import Param
from mavsdk.plugins.telemetry import LandedState, Telemetry
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN, ned_to_geodetic
from quadcosim.core.ports import free_offset

FLEET = """
name = "gcs_fleet"
description = "Three vehicles in a small triangle for the ground-station tests."
duration = {duration}
dt = 0.004
mode = "lockstep"
controller = "backstepping"
seed = 1
start = "hover"

[formation]
shape = "triangle"
offsets = [[-3.0, 3.0], [-3.0, -3.0]]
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
name = "follower1"
role = "follower"
position = [-3.0, 3.0]

[[team]]
name = "follower2"
role = "follower"
position = [-3.0, -3.0]
"""


def eventually(predicate, timeout: float, what: str):
    """Poll ``predicate`` (wall clock) until it returns something true; fail naming ``what``."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    pytest.fail(f"timed out after {timeout:g} s waiting for {what}")


class Fleet:
    """``quadcosim run`` of the test scenario as a child process (the README's command)."""

    def __init__(self, tmp: Path, duration: float, *extra: str) -> None:
        self.offset = free_offset(8)
        scenario = tmp / "gcs_fleet.toml"
        scenario.write_text(FLEET.format(duration=duration), encoding="utf-8")
        self.out = tmp / "results"
        self.log = open(tmp / "run.log", "w+", encoding="utf-8")  # noqa: SIM115
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "quadcosim.cli", "run", str(scenario), "--ground-links", "--no-progress",
             "--no-figures", "--port-offset", str(self.offset), "--out", str(self.out), *extra],
            stdout=self.log, stderr=subprocess.STDOUT)  # fmt: skip

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(180)  # the results of a long flight are written after the signal
        finally:
            self.log.close()

    def output(self) -> str:
        self.log.flush()
        return Path(self.log.name).read_text(encoding="utf-8")


def pymav(port: int, **kwargs) -> mavutil.mavfile:
    """A pymavlink ground station listening on ``port`` (where a vehicle's offboard stream goes)."""
    return mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=245, source_component=190,
                                      dialect="common", **kwargs)  # fmt: skip


def wait_msg(conn: mavutil.mavfile, kind: str, timeout: float, cond=lambda m: True, sysid: int | None = None):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if msg is not None and (sysid is None or msg.get_srcSystem() == sysid) and cond(msg):
            return msg
    pytest.fail(f"no {kind} within {timeout:g} s")


def command(conn: mavutil.mavfile, sysid: int, cmd: int, *params: float, timeout: float = 10.0):
    """Send COMMAND_LONG ``cmd`` to ``sysid`` and return its COMMAND_ACK."""
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(sysid, 1, cmd, 0, *p)
    return wait_msg(conn, "COMMAND_ACK", timeout, lambda m: m.command == cmd, sysid)


def ned(telemetry: Telemetry) -> tuple[float, float, float]:
    p = telemetry.position_velocity_ned().position
    return p.north_m, p.east_m, p.down_m


def offsets_from_leader(tels: dict[int, Telemetry]) -> list[tuple[float, float]]:
    lead = ned(tels[1])
    return [(ned(tels[s])[0] - lead[0], ned(tels[s])[1] - lead[1]) for s in (2, 3)]


def in_formation(tels: dict[int, Telemetry], slots: list[tuple[float, float]], tol: float) -> bool:
    got = offsets_from_leader(tels)
    return all(math.hypot(g[0] - s[0], g[1] - s[1]) < tol for g, s in zip(got, slots))


@pytest.fixture
def sdk():
    instance = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    yield instance
    instance.destroy()


def test_ground_stations_fly_the_fleet(tmp_path, sdk):
    # a long flight: the steps below take wall time, and the fleet flies many times faster
    fleet = Fleet(tmp_path, 3600.0)
    lead_pm = f1_pm = None
    try:
        off = fleet.offset
        sdk.add_any_connection(f"udpin://127.0.0.1:{14550 + off}")
        lead_pm, f1_pm = pymav(14540 + off), pymav(14541 + off)
        eventually(lambda: len(sdk.get_systems()) == 3 or fleet.proc.poll() is not None, 60.0,
                   f"three vehicles on UDP {14550 + off}")
        assert fleet.proc.poll() is None, fleet.output()
        systems = {s.get_system_id(): s for s in sdk.get_systems()}
        assert sorted(systems) == [1, 2, 3]
        tels = {k: Telemetry(s) for k, s in systems.items()}
        # every vehicle with its position: at 3 m in the triangle about the leader
        for k, tel in tels.items():
            eventually(lambda tel=tel: abs(ned(tel)[2] + 3.0) < 0.3, 20.0, f"position of vehicle {k}")
            eventually(lambda tel=tel: tel.armed() and tel.in_air(), 10.0, f"vehicle {k} armed in air")
        lat, lon, _ = ned_to_geodetic(list(ned(tels[2])), DEFAULT_ORIGIN)
        assert tels[2].position().latitude_deg == pytest.approx(lat, abs=2e-6)
        # each vehicle's telemetry is its own snapshot, taken while the team may still be converging
        eventually(lambda: in_formation(tels, [(-3.0, 3.0), (-3.0, -3.0)], 0.5), 20.0,
                   "triangle about the leader")

        # refused and malformed commands, over pymavlink (the leader's and follower 1's offboard ports)
        wait_msg(f1_pm, "HEARTBEAT", 10.0, sysid=2)
        ack = command(f1_pm, 2, mavlink.MAV_CMD_NAV_TAKEOFF, *[math.nan] * 7)
        assert ack.result == mavlink.MAV_RESULT_DENIED
        text = wait_msg(f1_pm, "STATUSTEXT", 5.0, lambda m: "follower" in m.text, sysid=2)
        assert "command sysid 1" in text.text
        wait_msg(lead_pm, "HEARTBEAT", 10.0, sysid=1)
        garbage = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        garbage.sendto(b"\xfd\x09\x00\x00garbage that is no MAVLink" * 3, ("127.0.0.1", 14580 + off))
        garbage.close()
        assert command(lead_pm, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 5.0).result == mavlink.MAV_RESULT_DENIED
        assert command(lead_pm, 1, 31999).result == mavlink.MAV_RESULT_UNSUPPORTED
        assert command(lead_pm, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0.0).result == mavlink.MAV_RESULT_DENIED  # in air

        leader = systems[1]
        action, tel = Action(leader), tels[1]
        # land: the team comes down, the leader disarms, the followers once down
        action.land()
        for k in (1, 2, 3):
            eventually(lambda k=k: tels[k].landed_state() == LandedState.ON_GROUND and not tels[k].armed(), 60.0,
                       f"vehicle {k} landed and disarmed")
        time.sleep(0.5)
        assert all(abs(ned(t)[2]) < 0.15 for t in tels.values())  # rotors stopped: they stay down

        # arm and take off: the followers climb with the leader. COM_DISARM_PRFLT counts simulation
        # time, which runs many times faster than this wall-clock ground station: off, so that the
        # steps between arming and take-off do not race the pre-flight disarm
        param = Param(leader)
        param.set_param_float("COM_DISARM_PRFLT", -1.0)
        action.arm()
        eventually(lambda: all(t.armed() for t in tels.values()), 10.0, "team armed")
        action.set_takeoff_altitude(3.0)
        action.takeoff()
        eventually(lambda: tel.landed_state() == LandedState.IN_AIR and abs(ned(tel)[2] + 3.0) < 0.15, 60.0,
                   "leader at 3 m")
        eventually(lambda: all(abs(ned(tels[k])[2] + 3.0) < 0.3 for k in (2, 3)), 30.0, "followers at 3 m")

        # offboard set-point: the leader gets there, the followers keep the triangle
        n0, e0, _ = ned(tel)
        offboard = Offboard(leader)
        offboard.set_position_ned(PositionNedYaw(north_m=n0 + 4.0, east_m=e0 - 1.0, down_m=-3.5, yaw_deg=0.0))
        offboard.start()
        eventually(lambda: math.dist(ned(tel), (n0 + 4.0, e0 - 1.0, -3.5)) < 0.2, 60.0, "offboard set-point")
        eventually(lambda: in_formation(tels, [(-3.0, 3.0), (-3.0, -3.0)], 0.3), 30.0, "triangle kept")
        offboard.stop()

        # a parameter, live: a wider triangle
        assert param.get_param_float("FORM_SPACING") == pytest.approx(math.hypot(3.0, 3.0), abs=1e-3)
        param.set_param_float("FORM_SPACING", 6.0)
        assert param.get_param_float("FORM_SPACING") == pytest.approx(6.0)
        a = 6.0 / math.sqrt(2.0)
        eventually(lambda: in_formation(tels, [(-a, a), (-a, -a)], 0.3), 60.0, f"triangle of spacing 6 m {offsets_from_leader(tels)}")

        # a mission, uploaded and flown
        n1, e1, _ = ned(tel)
        goals = [(n1 + 3.0, e1), (n1 + 3.0, e1 + 3.0)]
        items = []
        for gn, ge in goals:
            glat, glon, _ = ned_to_geodetic([gn, ge, 0.0], DEFAULT_ORIGIN)
            items.append(MissionItem(latitude_deg=glat, longitude_deg=glon, relative_altitude_m=3.0, speed_m_s=1.5,
                                     is_fly_through=True, acceptance_radius_m=0.3, yaw_deg=0.0))  # fmt: skip
        mission = Mission(leader)
        path = mission.download_mission().mission_items  # the scenario's path is the mission at first
        assert [round(i.relative_altitude_m, 3) for i in path] == [3.0, 3.0]
        assert path[1].latitude_deg == pytest.approx(ned_to_geodetic([200.0, 0.0, 0.0], DEFAULT_ORIGIN)[0], abs=1e-7)
        mission.upload_mission(MissionPlan(items))
        assert len(mission.download_mission().mission_items) == 2
        mission.start_mission()
        reached = wait_msg(lead_pm, "MISSION_ITEM_REACHED", 60.0, sysid=1)
        assert reached.seq >= 0
        eventually(mission.is_mission_finished, 60.0, "mission finished")
        assert math.dist(ned(tel)[:2], goals[-1]) < 0.35
        eventually(lambda: in_formation(tels, [(-a, a), (-a, -a)], 0.5), 30.0, "triangle after the mission")

        # the joystick flies the leader (position mode); the followers keep the triangle. When the
        # stream ends, hold (NAV_RCL_ACT 1) rather than PX4's default return (2)
        param.set_param_int("NAV_RCL_ACT", 1)
        assert command(lead_pm, 1, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 3.0, 0.0).result == mavlink.MAV_RESULT_ACCEPTED
        n2 = ned(tel)[0]
        stick_end = time.monotonic() + 2.0
        while time.monotonic() < stick_end:
            lead_pm.mav.manual_control_send(1, 800, 0, 500, 0, 0)  # forward stick, throttle centred
            time.sleep(0.05)
        wait_msg(lead_pm, "STATUSTEXT", 5.0, lambda m: "manual control lost" in m.text, sysid=1)
        eventually(lambda: ned(tel)[0] > n2 + 1.0, 30.0, "joystick flight north")
        assert abs(ned(tel)[2] + 3.0) < 0.3
        eventually(lambda: in_formation(tels, [(-a, a), (-a, -a)], 0.5), 30.0, "triangle after the joystick")

        # offboard from pymavlink, then the stream stops: hold, then land (COM_OBL_LAND_T shortened)
        lead_pm.mav.param_set_send(1, 1, b"COM_OBL_LAND_T", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
        assert wait_msg(lead_pm, "PARAM_VALUE", 5.0, lambda m: m.param_id == "COM_OBL_LAND_T", 1).param_value == 1.0
        goal = ned(tel)

        def stream(seconds: float) -> None:
            end = time.monotonic() + seconds
            while time.monotonic() < end:
                lead_pm.mav.set_position_target_local_ned_send(0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0xDF8,
                                                               goal[0] + 1.0, goal[1], goal[2], 0, 0, 0, 0, 0, 0, 0, 0)
                time.sleep(0.05)

        stream(0.5)
        assert command(lead_pm, 1, mavlink.MAV_CMD_DO_SET_MODE, 1.0, 6.0, 0.0).result == mavlink.MAV_RESULT_ACCEPTED
        stream(1.0)
        wait_msg(lead_pm, "STATUSTEXT", 10.0, lambda m: "lost: holding" in m.text, sysid=1)
        wait_msg(lead_pm, "STATUSTEXT", 10.0, lambda m: "lost: landing" in m.text, sysid=1)
        # landed state on the ground, and disarmed
        eventually(lambda: tel.landed_state() == LandedState.ON_GROUND and not tel.armed(), 60.0, "leader landed")
        assert fleet.proc.poll() is None, fleet.output()  # the run survived all of it
    finally:
        for conn in (lead_pm, f1_pm):
            if conn is not None:
                conn.close()
        status = fleet.stop()
    assert status == 130, fleet.output()  # interrupted by the test; the folder holds the flight
    folders = list(fleet.out.iterdir())
    assert len(folders) == 1 and (folders[0] / "telemetry").is_dir()


def test_signing_required(tmp_path):
    passphrase = "fleet passphrase"
    fleet = Fleet(tmp_path, 3600.0, "--signing-key", passphrase, "--require-signing")
    conn = None
    try:
        conn = pymav(14540 + fleet.offset)
        eventually(lambda: conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2) or fleet.proc.poll() is not None,
                   60.0, "first heartbeat")
        assert fleet.proc.poll() is None, fleet.output()
        beat = wait_msg(conn, "HEARTBEAT", 10.0, sysid=1)
        assert beat.get_header().incompat_flags & mavlink.MAVLINK_IFLAG_SIGNED  # telemetry is signed
        ack = command(conn, 1, mavlink.MAV_CMD_NAV_LAND)
        assert ack.result == mavlink.MAV_RESULT_DENIED  # unsigned: refused
        wait_msg(conn, "STATUSTEXT", 5.0, lambda m: "signing" in m.text, sysid=1)
        conn.setup_signing(hashlib.sha256(passphrase.encode()).digest(), sign_outgoing=True)
        assert command(conn, 1, mavlink.MAV_CMD_NAV_LAND).result == mavlink.MAV_RESULT_ACCEPTED
        # landing, or down already: at tens of times real time the landing may last less than
        # the stream's interval of wall clock
        wait_msg(conn, "EXTENDED_SYS_STATE", 30.0, lambda m: m.landed_state in (mavlink.MAV_LANDED_STATE_LANDING,
                                                                                mavlink.MAV_LANDED_STATE_ON_GROUND), sysid=1)
        wrong = pymav(14541 + fleet.offset)
        try:
            # signs with another key; reads the vehicle's messages without checking them
            wrong.setup_signing(hashlib.sha256(b"another passphrase").digest(), sign_outgoing=True,
                                allow_unsigned_callback=lambda *_: True)
            wait_msg(wrong, "HEARTBEAT", 10.0, sysid=2)
            assert command(wrong, 2, mavlink.MAV_CMD_USER_2).result == mavlink.MAV_RESULT_DENIED
        finally:
            wrong.close()
    finally:
        if conn is not None:
            conn.close()
        status = fleet.stop()
    assert status == 130, fleet.output()


def test_signing_options_are_checked(tmp_path):
    base = [sys.executable, "-m", "quadcosim.cli", "run", "scenarios/takeoff.toml", "--out", str(tmp_path)]
    root = Path(__file__).resolve().parents[2]
    for extra, words in ((["--require-signing", "--ground-links"], "--signing-key"),
                         (["--signing-key", "k"], "--ground-links")):
        proc = subprocess.run(base + extra, capture_output=True, text=True, timeout=60, cwd=root)
        assert proc.returncode == 2 and words in proc.stderr, proc.stderr
    assert not any(tmp_path.iterdir())
