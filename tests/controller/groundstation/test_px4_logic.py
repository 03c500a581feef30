"""The pure parts of the PX4 behaviours: return phases and height, headings, geofence geometry,
home on arming, landing sequence, parameter changes; the mode logic on the point-mass double
(simulation time only, no sockets)."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from gcs_double import KinematicVehicle
from quadcosim.controller.groundstation import geofence as gf
from quadcosim.controller.groundstation import heading as hdg
from quadcosim.controller.groundstation import params
from quadcosim.controller.groundstation.auto_disarm import AutoDisarm
from quadcosim.controller.groundstation.battery import Battery
from quadcosim.controller.groundstation.flight_settings import FlightSettings
from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN, ned_to_geodetic
from quadcosim.controller.groundstation.mission import RawItem
from quadcosim.controller.groundstation.offboard import ManualWatch, OffboardFailsafe
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.px4_params import px4_parameters
from quadcosim.controller.groundstation.rtl import ReturnToLaunch, RtlPhase, return_height
from quadcosim.controller.groundstation.vehicle_api import MAV_RESULT_CANCELLED, LandedState, MissionCommand, MissionItem

DT = 0.02
NAN3 = np.full(3, np.nan)


def fly(veh: KinematicVehicle, seconds: float, until=None, every=None) -> float:
    for _ in range(int(round(seconds / DT))):
        veh.step()
        if every is not None:
            every(veh)
        if until is not None and until(veh):
            return veh.t
    return veh.t


def airborne(home=(0.0, 0.0, 0.0), at: float = 4.0, **settings) -> KinematicVehicle:
    veh = KinematicVehicle(1, start=home)
    for name, value in settings.items():
        setattr(veh.settings, name, value)
    veh.arm(False)
    assert veh.takeoff(at).accepted
    fly(veh, 15.0, until=lambda v: v.landed == LandedState.IN_AIR and v.sub == AutoSubMode.LOITER)
    return veh


# --- return ---------------------------------------------------------------------------------------
def test_return_height_follows_px4s_cone():
    s = FlightSettings()  # RTL_RETURN_ALT 60, RTL_CONE_ANG 45, RTL_MIN_DIST 10
    assert return_height(25.0, 3.0, s, 0.5) == 60.0  # outside RTL_MIN_DIST: the full return height
    assert return_height(6.0, 3.0, s, 0.5) == pytest.approx(6.0)  # inside: the 45° cone, dist / tan 45°
    assert return_height(6.0, 8.0, s, 0.5) == 8.0  # never descends to return
    assert return_height(0.3, 0.2, s, 0.5) == pytest.approx(0.6)  # within the acceptance radius: 2 · dist
    assert return_height(0.8, 0.0, s, 0.5) == pytest.approx(1.0)  # at least twice the acceptance radius
    s.rtl_cone_ang = 0  # no cone: climb to RTL_RETURN_ALT wherever the vehicle is
    assert return_height(0.3, 3.0, s, 0.5) == 60.0 and return_height(2.0, 70.0, s, 0.5) == 70.0
    s.rtl_cone_ang = 90  # the widest cone: no climb near home
    assert return_height(6.0, 3.0, s, 0.5) == 3.0


def test_return_phases_climb_return_descend_wait_land():
    s = FlightSettings(rtl_return_alt=8.0, rtl_descend_alt=3.0, rtl_land_delay=2.0, rtl_cone_ang=0)
    rtl = ReturnToLaunch.start(np.array([0.0, 0.0, 0.0]), np.array([10.0, 5.0, -4.0]), s, 0.5)
    assert rtl.phase is RtlPhase.CLIMB and rtl.height == 8.0
    assert rtl.target == pytest.approx([10.0, 5.0, -8.0])  # straight up first
    assert rtl.update(0.0, [10.0, 5.0, -7.8]) is RtlPhase.RETURN and rtl.target == pytest.approx([0.0, 0.0, -8.0])
    assert rtl.update(1.0, [3.0, 1.0, -8.0]) is RtlPhase.RETURN  # not there yet
    assert rtl.update(2.0, [0.1, 0.1, -8.0]) is RtlPhase.DESCEND and rtl.target == pytest.approx([0.0, 0.0, -3.0])
    assert rtl.update(3.0, [0.0, 0.0, -3.1]) is RtlPhase.LOITER
    assert rtl.update(4.9, [0.0, 0.0, -3.0]) is RtlPhase.LOITER  # RTL_LAND_DELAY 2 s
    assert rtl.update(5.0, [0.0, 0.0, -3.0]) is RtlPhase.LAND and rtl.target == pytest.approx([0.0, 0.0, 0.0])


def test_return_without_delay_lands_from_the_return_height_and_negative_delay_stays():
    s = FlightSettings(rtl_return_alt=8.0, rtl_descend_alt=3.0, rtl_land_delay=0.0, rtl_cone_ang=0)
    rtl = ReturnToLaunch.start(np.zeros(3), np.array([4.0, 0.0, -9.0]), s, 0.5)
    assert rtl.phase is RtlPhase.RETURN and rtl.height == 9.0  # above the return height: no climb
    assert rtl.update(0.0, [0.0, 0.0, -9.0]) is RtlPhase.LAND  # a multicopter with no delay lands at once
    s.rtl_land_delay = -1.0
    rtl = ReturnToLaunch.start(np.zeros(3), np.array([4.0, 0.0, -9.0]), s, 0.5)
    rtl.update(0.0, [0.0, 0.0, -9.0])
    assert rtl.phase is RtlPhase.DESCEND and rtl.target[2] == -3.0
    rtl.update(1.0, [0.0, 0.0, -3.0])
    assert rtl.update(1000.0, [0.0, 0.0, -3.0]) is RtlPhase.LOITER  # -1: loiters until told more


def test_return_flown_by_the_mode_logic():
    veh = airborne(home=(2.0, 3.0, 0.0), rtl_return_alt=7.0, rtl_descend_alt=3.0, rtl_land_delay=1.0, rtl_cone_ang=0)
    assert veh.reposition(np.array([12.0, -4.0, -4.0]), None, math.nan).accepted
    fly(veh, 15.0, until=lambda v: np.linalg.norm(v.position - [12.0, -4.0, -4.0]) < 0.02)
    start = veh.position.copy()
    assert veh.return_to_launch().accepted
    trace = []
    fly(veh, 60.0, until=lambda v: not v.armed, every=lambda v: trace.append((v.t, v.rtl_phase, v.position.copy(),
                                                                               v.landed)))
    phases = [p for _, p, _, _ in trace]
    order = [p for k, p in enumerate(phases) if p is not None and (k == 0 or phases[k - 1] is not p)]
    assert order == [RtlPhase.CLIMB, RtlPhase.RETURN, RtlPhase.DESCEND, RtlPhase.LOITER, RtlPhase.LAND]
    climb = [pos for _, p, pos, _ in trace if p is RtlPhase.CLIMB]
    assert all(np.hypot(*(c[:2] - start[:2])) < 1e-3 for c in climb)  # straight up before moving
    ret = [pos for _, p, pos, _ in trace if p is RtlPhase.RETURN]
    assert min(r[2] for r in ret) == pytest.approx(-7.0, abs=0.31) and max(r[2] for r in ret) < -6.6
    hold = [t for t, p, _, _ in trace if p is RtlPhase.LOITER]
    assert hold[-1] - hold[0] == pytest.approx(1.0, abs=0.05)
    assert all(abs(pos[2] + 3.0) < 0.31 for _, p, pos, _ in trace if p is RtlPhase.LOITER)
    assert veh.landed == LandedState.ON_GROUND and veh.position == pytest.approx([2.0, 3.0, 0.0], abs=0.5)
    assert (veh.main, veh.sub) == (MainMode.AUTO, AutoSubMode.LOITER)  # landed: hold on the ground
    assert not veh.return_to_launch().accepted  # on the ground


# --- home, landing, disarm -----------------------------------------------------------------------------
def test_home_is_set_where_the_vehicle_arms():
    veh = airborne(home=(0.0, 0.0, 0.0), rtl_return_alt=5.0, rtl_cone_ang=0)
    assert veh.reposition(np.array([6.0, -2.0, -4.0]), 0.7, math.nan).accepted
    fly(veh, 10.0, until=lambda v: np.linalg.norm(v.position - [6.0, -2.0, -4.0]) < 0.02)
    assert veh.land().accepted
    fly(veh, 15.0, until=lambda v: not v.armed)
    assert veh.home == pytest.approx([0.0, 0.0, 0.0])  # landing elsewhere does not move home
    veh.arm(False)
    assert veh.home == pytest.approx([6.0, -2.0, 0.0], abs=0.06) and veh.home_yaw == pytest.approx(0.7)
    fields = veh.snapshot_fields()
    assert fields["home_ned"] == pytest.approx(veh.home) and fields["home_yaw"] == pytest.approx(0.7)
    veh.arm(False)  # armed already: home stays
    assert veh.home == pytest.approx([6.0, -2.0, 0.0], abs=0.06)
    assert veh.set_home(np.array([1.0, 1.0, 0.0])).accepted and veh.home == pytest.approx([1.0, 1.0, 0.0])


def test_disarm_after_landing_waits_com_disarm_land():
    veh = airborne(disarm_land=0.0)  # <= 0: never disarms after landing
    assert veh.land().accepted
    fly(veh, 15.0, until=lambda v: v.landed == LandedState.ON_GROUND)
    fly(veh, 5.0)
    assert veh.armed and veh.landed == LandedState.ON_GROUND
    ad = AutoDisarm(timeout=1.0)  # nor does the pre-flight timeout: it has flown since arming
    assert not ad.check(0.0, True, LandedState.IN_AIR) and not ad.check(5.0, True, LandedState.ON_GROUND)


def test_land_start_jumps_to_the_landing_sequence():
    veh = airborne()
    assert veh.land_start().result == MAV_RESULT_CANCELLED  # no mission
    items = [MissionItem(0, MissionCommand.WAYPOINT, np.array([20.0, 0.0, -4.0])),
             MissionItem(1, MissionCommand.LAND_START, NAN3),
             MissionItem(2, MissionCommand.WAYPOINT, np.array([0.0, 3.0, -4.0])),
             MissionItem(3, MissionCommand.LAND, np.array([0.0, 3.0, np.nan]))]
    veh.mission_set(items[:1])
    assert "not available" in veh.land_start().reason  # a mission without a landing sequence
    veh.mission_set(items)
    assert veh.land_start().accepted and (veh.main, veh.sub, veh.mission_current) == (MainMode.AUTO, AutoSubMode.MISSION, 1)
    fly(veh, 40.0, until=lambda v: not v.armed)
    assert veh.mission_reached == 3 and veh.landed == LandedState.ON_GROUND
    assert veh.position[:2] == pytest.approx([0.0, 3.0], abs=0.5)  # never went to the first waypoint
    ground = KinematicVehicle(1)
    ground.mission_set(items)
    assert ground.land_start().result == mavlink.MAV_RESULT_DENIED


# --- headings ---------------------------------------------------------------------------------------
def test_auto_heading_modes():
    pos, home, wp = np.array([0.0, 0.0, -3.0]), np.array([-5.0, 0.0, 0.0]), np.array([0.0, 10.0, -3.0])
    v = np.array([3.0, 3.0, 0.0])
    assert hdg.auto_heading(0, pos, wp, home, v, 0.5) == pytest.approx(math.pi / 2)
    assert hdg.auto_heading(4, pos, wp, home, v, 0.5) == pytest.approx(math.pi / 2)
    assert hdg.auto_heading(1, pos, wp, home, v, 0.5) == pytest.approx(math.pi)  # home is south
    assert hdg.auto_heading(2, pos, wp, home, v, 0.5) == pytest.approx(0.0)
    assert hdg.auto_heading(3, pos, wp, home, v, 0.5) == pytest.approx(math.pi / 4)
    assert hdg.auto_heading(3, pos, wp, home, np.array([0.1, 0.0, 0.0]), 0.5) is None  # too slow for a track
    assert hdg.auto_heading(5, pos, wp, home, v, 0.5) is None
    assert hdg.auto_heading(0, pos, pos + [0.3, 0.0, -5.0], home, v, 0.5) is None  # inside the radius: keep
    assert hdg.slew(0.0, math.pi / 2, math.radians(45.0), 1.0) == pytest.approx(math.pi / 4)
    assert hdg.slew(3.0, -3.0, 1.0, 0.1) == pytest.approx(3.1)  # the short way, across ±π
    assert hdg.slew(0.0, 0.2, 1.0, 1.0) == pytest.approx(0.2)


def test_mission_turns_towards_each_waypoint_at_the_yaw_rate_limit():
    veh = airborne()
    veh.mission_set([MissionItem(0, MissionCommand.WAYPOINT, np.array([0.0, 8.0, -4.0])),
                     MissionItem(1, MissionCommand.WAYPOINT, np.array([-6.0, 8.0, -4.0]), yaw=0.3)])
    assert veh.set_mode(MainMode.AUTO, AutoSubMode.MISSION).accepted
    yaws = []
    fly(veh, 1.0, every=lambda v: yaws.append(v.yaw_setpoint))
    rate = np.abs(np.diff(yaws)) / DT
    assert rate.max() <= math.radians(45.0) * 1.001  # MPC_YAWRAUTO_MAX
    fly(veh, 20.0, until=lambda v: v.mission_current == 1)
    assert veh.yaw_setpoint == pytest.approx(math.pi / 2, abs=1e-6)  # faced east, towards waypoint 0
    fly(veh, 20.0, until=lambda v: v.mission_current == 2)
    assert veh.yaw_setpoint == pytest.approx(0.3, abs=1e-6)  # the item's own yaw (param4) wins


def test_yaw_first_turns_before_moving_and_fixed_yaw_keeps_the_heading():
    veh = airborne(yaw_mode=4)
    assert veh.reposition(np.array([-6.0, 0.0, -4.0]), None, math.nan).accepted  # behind the vehicle
    start = veh.position.copy()
    moved_at = fly(veh, 10.0, until=lambda v: np.hypot(*(v.position[:2] - start[:2])) > 0.05)
    assert abs(hdg.wrap(veh.yaw_setpoint - math.pi)) <= math.radians(veh.settings.yaw_error) + 0.02
    assert moved_at >= (math.pi - math.radians(12.0)) / math.radians(45.0) - DT
    fixed = airborne(yaw_mode=5)
    assert fixed.reposition(np.array([0.0, 6.0, -4.0]), None, math.nan).accepted
    fly(fixed, 8.0)
    assert fixed.yaw_setpoint == pytest.approx(0.0) and fixed.position[1] == pytest.approx(6.0, abs=0.05)


def test_return_faces_home_then_turns_to_homes_heading():
    veh = airborne(rtl_return_alt=4.0, rtl_land_delay=1.0, rtl_descend_alt=2.0, rtl_cone_ang=0)
    veh.home_yaw = -1.0
    assert veh.reposition(np.array([0.0, 20.0, -4.0]), math.pi / 2, math.nan).accepted
    fly(veh, 15.0, until=lambda v: np.linalg.norm(v.position - [0.0, 20.0, -4.0]) < 0.02)
    assert veh.return_to_launch().accepted
    fly(veh, 10.0, until=lambda v: abs(v.yaw_setpoint + math.pi / 2) < 1e-6)  # nose towards home (west)
    assert veh.rtl_phase is RtlPhase.RETURN and veh.position[1] > 5.0  # turned on the way
    fly(veh, 20.0, until=lambda v: v.rtl_phase is RtlPhase.LOITER)
    fly(veh, 0.5)
    assert veh.yaw_setpoint == pytest.approx(-1.0, abs=0.05)


# --- geofence ----------------------------------------------------------------------------------------
def _item(seq, cmd, p1, north, east, frame=mavlink.MAV_FRAME_GLOBAL_INT):
    lat, lon, _ = ned_to_geodetic([north, east, 0.0], DEFAULT_ORIGIN)
    return RawItem(seq, frame, cmd, 0, 1, p1, 0.0, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7), 0.0)


def test_polygons_and_circles_and_pxs_union_rule():
    square = gf.Polygon(np.array([[10, -10], [10, 10], [-10, 10], [-10, -10]], dtype=float), True)
    ell = gf.Polygon(np.array([[0, 0], [0, 10], [5, 10], [5, 5], [10, 5], [10, 0]], dtype=float), True)
    assert square.contains(0.0, 0.0) and not square.contains(11.0, 0.0)
    assert ell.contains(2.0, 8.0) and ell.contains(8.0, 2.0) and not ell.contains(8.0, 8.0)  # concave
    hole = gf.Circle(5.0, 5.0, 2.0, False)
    fence = gf.Fence((square,), (hole,))
    assert fence.allows(0.0, 0.0) and not fence.allows(5.5, 5.5) and not fence.allows(12.0, 0.0)
    two = gf.Fence((), (gf.Circle(0.0, 0.0, 3.0, True), gf.Circle(10.0, 0.0, 3.0, True)))
    assert two.allows(1.0, 0.0) and two.allows(11.0, 0.0) and not two.allows(5.0, 0.0)  # inside any inclusion
    assert gf.Fence((), (hole,)).allows(0.0, 0.0)  # exclusions only: everywhere else is allowed
    assert gf.Fence().allows(1e6, 1e6)


def test_fence_items_parsed_and_malformed_polygons_refused():
    inc = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    corners = ((20, -20), (20, 20), (-20, 20), (-20, -20))
    items = [_item(k, inc, 4, n, e) for k, (n, e) in enumerate(corners)]
    items.append(_item(4, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 3.0, 10.0, 10.0))
    items.append(_item(5, mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT, 0.0, 0.0, 0.0))
    fence = gf.parse_fence(items, DEFAULT_ORIGIN)
    assert len(fence.polygons) == 1 and len(fence.circles) == 1
    assert fence.polygons[0].vertices == pytest.approx(np.array(corners, dtype=float), abs=0.01)
    assert fence.circles[0].radius == 3.0 and not fence.circles[0].inclusion
    assert fence.allows(0.0, 0.0) and not fence.allows(10.5, 10.5) and not fence.allows(25.0, 0.0)
    with pytest.raises(ValueError, match="polygon of 4 vertices"):
        gf.parse_fence(items[:3], DEFAULT_ORIGIN)
    with pytest.raises(ValueError, match=">= 3"):
        gf.parse_fence([_item(0, inc, 2, 0, 0), _item(1, inc, 2, 1, 1)], DEFAULT_ORIGIN)


def test_breach_kinds_and_their_rising_edges():
    home = np.array([0.0, 0.0, 0.0])
    fence = gf.Fence((), (gf.Circle(0.0, 0.0, 10.0, True),))
    assert gf.breach(np.array([3.0, 0.0, -2.0]), home, fence, 5.0, 4.0) == []
    assert gf.breach(np.array([6.0, 0.0, -2.0]), home, fence, 5.0, 4.0) == ["distance"]
    assert gf.breach(np.array([3.0, 0.0, -5.0]), home, fence, 0.0, 4.0) == ["altitude"]
    assert gf.breach(np.array([11.0, 0.0, -5.0]), home, fence, 0.0, 0.0) == ["fence"]
    watch = gf.BreachWatch()
    assert watch.update(["fence"], armed=False) == []  # disarmed: nothing to act on
    assert watch.update(["fence"], armed=True) == ["fence"]
    assert watch.update(["fence", "altitude"], armed=True) == ["altitude"]  # once per breach
    assert watch.update([], armed=True) == [] and watch.update(["fence"], armed=True) == ["fence"]
    assert gf.MESSAGES["fence"] == "Geofence violation: approaching or outside geofence"


# --- parameters ---------------------------------------------------------------------------------------
def test_px4_parameter_set_has_px4s_defaults_and_kinds():
    s = FlightSettings()
    rows = px4_parameters(s, sysid=3, offboard_failsafe=OffboardFailsafe(), manual_watch=ManualWatch(),
                          auto_disarm=AutoDisarm(), battery=Battery())
    table = params.ParamTable()
    for row in rows:
        table.register(row)
    expected = {"MIS_TAKEOFF_ALT": 2.5, "RTL_RETURN_ALT": 60.0, "RTL_DESCEND_ALT": 30.0, "RTL_LAND_DELAY": 0.0,
                "RTL_MIN_DIST": 10.0, "RTL_CONE_ANG": 45, "GF_ACTION": 2, "GF_MAX_HOR_DIST": 0.0, "GF_MAX_VER_DIST": 0.0,
                "COM_RC_LOSS_T": 0.5, "NAV_RCL_ACT": 2, "NAV_DLL_ACT": 0, "COM_DL_LOSS_T": 10, "MPC_XY_VEL_MAX": 12.0,
                "MPC_Z_VEL_MAX_UP": 3.0, "MPC_Z_VEL_MAX_DN": 1.5, "MPC_XY_CRUISE": 5.0, "MPC_YAW_MODE": 0,
                "MPC_LAND_SPEED": 0.7, "COM_DISARM_LAND": 2.0, "COM_DISARM_PRFLT": 10.0, "COM_OF_LOSS_T": 1.0,
                "BAT_LOW_THR": 0.15, "BAT_CRIT_THR": 0.07, "BAT_EMERGEN_THR": 0.05, "MAV_TYPE": 2, "MAV_SYS_ID": 3,
                "MPC_YAWRAUTO_MAX": 45.0, "MIS_YAW_ERR": 12.0, "COM_LOW_BAT_ACT": 0, "SYS_AUTOSTART": 4001}
    for name, value in expected.items():
        assert table.value(name) == pytest.approx(value), name
    ints = {n for n in table.names() if table.get(n).kind is params.ParamKind.INT}
    assert {"RTL_CONE_ANG", "GF_ACTION", "NAV_RCL_ACT", "NAV_DLL_ACT", "COM_DL_LOSS_T", "MPC_YAW_MODE",
            "BAT1_N_CELLS", "SYS_AUTOSTART", "MAV_TYPE", "MAV_SYS_ID", "COM_LOW_BAT_ACT"} == ints
    assert table.set_value("RTL_RETURN_ALT", 12.0) == 12.0 and s.rtl_return_alt == 12.0
    with pytest.raises(ValueError, match="not one of"):
        table.set_value("RTL_CONE_ANG", 30)
    with pytest.raises(ValueError, match="read-only"):
        table.set_value("MAV_TYPE", 1)
    s.xy_limit = 2.0  # the team's planner cannot go faster
    with pytest.raises(ValueError, match="limit 2"):
        table.set_value("MPC_XY_VEL_MAX", 3.0)
    assert table.set_value("BAT1_CAPACITY", 5000.0) == pytest.approx(5000.0)  # mAh on the wire, A·h in the model
    with pytest.raises(ValueError, match="v_empty"):
        table.set_value("BAT1_V_EMPTY", 4.4)  # above the full-cell voltage: the battery model refuses


def test_change_watch_reports_each_change_once():
    box = {"v": 1.0, "n": 2}
    table = params.ParamTable()
    table.register(params.Parameter("A_FLOAT", lambda: box["v"]))
    table.register(params.Parameter("B_INT", lambda: box["n"], kind=params.ParamKind.INT))
    watch = params.ChangeWatch(table)
    assert watch.changed() == []  # first sight is no change
    box["v"], box["n"] = 1.5, 3
    assert watch.changed() == ["A_FLOAT", "B_INT"] and watch.changed() == []
    table.register(params.Parameter("C_NEW", lambda: 7.0))
    assert watch.changed() == []


def test_landing_speed_profile():
    s = FlightSettings(z_vel_max_dn=1.5, land_speed=0.7, land_alt1=10.0, land_alt2=5.0)
    assert s.landing_speed(20.0) == 1.5 and s.landing_speed(3.0) == 0.7
    assert s.landing_speed(7.5) == pytest.approx(1.1)


class _ScanAll:
    """The reference of ChangeWatch.changed: every row's wire bytes packed and compared each scan."""

    def __init__(self, table) -> None:
        self.table, self.last = table, {}

    def changed(self) -> list[str]:
        out = []
        for name in self.table.names():
            wire = params.ChangeWatch._wire(self.table.get(name))
            if self.last.get(name) is not None and self.last[name] != wire:
                out.append(name)
            self.last[name] = wire
        return out


_WATCHED = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.0, 1.0, 1.0 + 2**-30]),
                     st.integers(-(2**31), 2**31 - 1), st.booleans())  # fmt: skip


@settings(max_examples=300, deadline=None)
@given(values=st.lists(st.tuples(_WATCHED, _WATCHED), min_size=1, max_size=12))
def test_change_watch_reports_what_a_scan_of_every_row_reports(values):
    """The watch skips packing a row whose getter gave an equal value of the same type (same
    sign for floats): it reports exactly what packing every row every time reports, errors too."""
    box = {"f": values[0][0], "i": values[0][1]}
    table = params.ParamTable()
    table.register(params.Parameter("A_FLOAT", lambda: box["f"]))
    table.register(params.Parameter("B_INT", lambda: box["i"], kind=params.ParamKind.INT))
    watch, ref = params.ChangeWatch(table), _ScanAll(table)
    for f, i in values:
        box["f"], box["i"] = f, i
        outcomes = []
        for w in (watch, ref):
            try:
                outcomes.append(w.changed())
            except (ValueError, OverflowError, struct.error) as exc:
                outcomes.append(type(exc))
        assert outcomes[0] == outcomes[1]
