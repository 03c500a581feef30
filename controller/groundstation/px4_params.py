"""The vehicle's PX4 parameters: PX4's names, types, units and meanings over :class:`.FlightSettings`.

Every row acts as it does in PX4 except where its description says "stored only" (the vehicle
has no such behaviour: the value is kept and returned) or "read-only". Defaults are PX4's
(v1.15) unless the description names the vehicle's own value (speeds and limits of the team's
planner, the simulated battery pack). Times are simulation seconds for vehicle behaviour (RTL
delay, disarm after landing, pre-flight disarm) and wall-clock seconds for link timeouts (set-point,
joystick and ground-station losses), as the ground stations live on the wall clock.

The rows that the team adds (formation, outer-loop gains) come from
:func:`~.fleet.team_parameters`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation.auto_disarm import AutoDisarm
from quadcosim.controller.groundstation.battery import Battery
from quadcosim.controller.groundstation.flight_settings import FlightSettings
from quadcosim.controller.groundstation.offboard import ManualWatch, OffboardFailsafe
from quadcosim.controller.groundstation.params import Parameter, ParamKind

F, I = ParamKind.FLOAT, ParamKind.INT
GF_ACTIONS = frozenset({0, 1, 2, 3, 4, 5})
RCL_ACTIONS = frozenset({1, 2, 3, 5, 6, 7})
DLL_ACTIONS = frozenset({0, 1, 2, 3, 5, 6})
LOW_BAT_ACTIONS = frozenset({0, 2, 3})
CONE_ANGLES = frozenset({0, 25, 45, 65, 80, 90})


def _attr(obj: Any, name: str, cast: type = float) -> tuple[Callable[[], float], Callable[[float], None]]:
    return (lambda: getattr(obj, name)), (lambda v: setattr(obj, name, cast(v)))


def _limited(settings: FlightSettings, name: str, limit: str) -> tuple[Callable[[], float], Callable[[float], None]]:
    """A speed no higher than the vehicle's hard limit ``settings.<limit>``."""

    def set_(v: float) -> None:
        top = getattr(settings, limit)
        if v > top:
            raise ValueError(f"= {v:g} m/s exceeds this vehicle's limit {top:g} m/s (the scenario's path.velocity_limit)")
        setattr(settings, name, float(v))

    return (lambda: getattr(settings, name)), set_


def _battery(battery: Battery, field: str, scale: float = 1.0, cast: type = float):
    def get() -> float:
        return getattr(battery.params, field) * scale

    def set_(v: float) -> None:
        battery.params = replace(battery.params, **{field: cast(v / scale)})  # BatteryParams checks the values

    return get, set_


def px4_parameters(settings: FlightSettings, *, sysid: int, offboard_failsafe: OffboardFailsafe,
                   manual_watch: ManualWatch, auto_disarm: AutoDisarm, battery: Battery) -> list[Parameter]:  # fmt: skip
    """The PX4 rows of one vehicle's table, bound to the objects that act on them."""
    s = settings
    fs, mw = offboard_failsafe, manual_watch

    def row(name, getset, kind, lo, hi, unit, text, values=None) -> Parameter:
        get, set_ = getset if isinstance(getset, tuple) else _attr(s, getset, int if kind is I else float)
        return Parameter(name, get, set_, kind, lo, hi, unit, text, values)

    def read_only(name, get, text) -> Parameter:
        return Parameter(name, get, None, I, -math.inf, math.inf, "", text)

    return [
        # --- take-off, landing, disarm -------------------------------------------------------
        row("MIS_TAKEOFF_ALT", "takeoff_alt", F, 0.5, 100.0, "m", "take-off height above home (take-off without altitude)"),
        row("MPC_LAND_SPEED", "land_speed", F, 0.1, 10.0, "m/s", "landing descent speed below MPC_LAND_ALT2"),
        row("MPC_LAND_ALT1", "land_alt1", F, 0.0, 122.0, "m", "height above home where a landing starts slowing down"),
        row("MPC_LAND_ALT2", "land_alt2", F, 0.0, 122.0, "m", "height above home below which a landing descends at MPC_LAND_SPEED"),
        row("COM_DISARM_LAND", "disarm_land", F, -1.0, 60.0, "s", "disarm this long after landing (simulation time); <= 0 never"),
        row("COM_DISARM_PRFLT", _attr(auto_disarm, "timeout"), F, -1.0, 300.0, "s",
            "disarm when armed this long on the ground without taking off (simulation time); <= 0 off"),
        # --- return ----------------------------------------------------------------------
        row("RTL_RETURN_ALT", "rtl_return_alt", F, 0.0, 1000.0, "m", "return height above home (climbs to it first)"),
        row("RTL_DESCEND_ALT", "rtl_descend_alt", F, 0.0, 1000.0, "m", "height above home to descend to before landing"),
        row("RTL_LAND_DELAY", "rtl_land_delay", F, -1.0, 300.0, "s",
            "hold at RTL_DESCEND_ALT before landing (simulation time); -1 stay; 0 land at once"),
        row("RTL_MIN_DIST", "rtl_min_dist", F, 0.5, 100.0, "m", "radius about home inside which RTL_CONE_ANG sets the return height"),
        row("RTL_CONE_ANG", "rtl_cone_ang", I, 0, 90, "deg", "half-angle of the return-height cone; 0 none, 90 no climb",
            CONE_ANGLES),
        # --- heading and speeds of automatic flight ------------------------------------------
        row("MPC_YAW_MODE", "yaw_mode", I, 0, 5, "",
            "heading in automatic modes: 0 towards waypoint, 1 towards home, 2 away from home, 3 along trajectory, "
            "4 towards waypoint (yaw first), 5 yaw fixed"),
        row("MPC_YAWRAUTO_MAX", "yaw_rate_auto", F, 5.0, 360.0, "deg/s", "most yaw rate in automatic modes"),
        row("MIS_YAW_ERR", "yaw_error", F, 0.0, 90.0, "deg", "heading error under which a yaw-first turn (MPC_YAW_MODE 4) moves on"),
        row("MPC_XY_CRUISE", _limited(s, "xy_cruise", "xy_limit"), F, 0.1, 20.0, "m/s",
            "horizontal speed of automatic flight (default: the scenario's path speed)"),
        row("MPC_XY_VEL_MAX", _limited(s, "xy_vel_max", "xy_limit"), F, 0.1, 20.0, "m/s",
            "most horizontal speed of a commanded leader (default: the scenario's path.velocity_limit)"),
        row("MPC_Z_VEL_MAX_UP", _limited(s, "z_vel_max_up", "z_limit"), F, 0.1, 8.0, "m/s", "most climb speed of a commanded leader"),
        row("MPC_Z_VEL_MAX_DN", _limited(s, "z_vel_max_dn", "z_limit"), F, 0.1, 4.0, "m/s", "most descent speed of a commanded leader"),
        row("MPC_ACC_HOR", "acc_hor", F, 0.1, 15.0, "m/s^2", "horizontal acceleration of a commanded leader"),
        # --- geofence ------------------------------------------------------------------------
        row("GF_ACTION", "gf_action", I, 0, 5, "", "geofence breach action: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land",
            GF_ACTIONS),
        row("GF_MAX_HOR_DIST", "gf_max_hor_dist", F, 0.0, 10000.0, "m", "most horizontal distance from home; 0 off"),
        row("GF_MAX_VER_DIST", "gf_max_ver_dist", F, 0.0, 10000.0, "m", "most height above home; 0 off"),
        # --- failsafes -----------------------------------------------------------------------
        row("COM_RC_LOSS_T", _attr(mw, "loss_timeout"), F, 0.1, 35.0, "s", "manual control (joystick) loss time (wall clock)"),
        row("NAV_RCL_ACT", "rcl_action", I, 1, 7, "",
            "manual control loss action: 1 hold, 2 return, 3 land, 5 terminate, 6 disarm, 7 hold (no failsafe)", RCL_ACTIONS),
        row("COM_DL_LOSS_T", "dl_loss_t", I, 5, 300, "s", "ground-station heartbeat loss time (wall clock)"),
        row("NAV_DLL_ACT", "dll_action", I, 0, 6, "",
            "ground-station link loss action: 0 off, 1 hold, 2 return, 3 land, 5 terminate, 6 disarm", DLL_ACTIONS),
        row("COM_OF_LOSS_T", _attr(fs, "loss_timeout"), F, 0.1, 60.0, "s", "offboard set-point loss time before holding (wall clock)"),
        row("COM_OBL_LAND_T", _attr(fs, "land_delay"), F, 0.0, 600.0, "s",
            "hold time after offboard loss before landing (wall clock)"),
        row("COM_LOW_BAT_ACT", "low_bat_action", I, 0, 3, "",
            "battery action: 0 warning, 2 land at critical, 3 return at critical and land at emergency", LOW_BAT_ACTIONS),
        # --- battery ---------------------------------------------------------------------------
        row("BAT_LOW_THR", "bat_low_thr", F, 0.12, 0.5, "", "state of charge of the low battery level"),
        row("BAT_CRIT_THR", "bat_crit_thr", F, 0.05, 0.25, "", "state of charge of the critical battery level"),
        row("BAT_EMERGEN_THR", "bat_emergen_thr", F, 0.03, 0.1, "", "state of charge of the emergency battery level"),
        row("BAT1_N_CELLS", _battery(battery, "cells", cast=int), I, 1, 16, "", "series cells of the simulated pack"),
        row("BAT1_CAPACITY", _battery(battery, "capacity", 1000.0), F, 1.0, 100000.0, "mAh", "capacity of the simulated pack"),
        row("BAT1_V_CHARGED", _battery(battery, "v_full"), F, 3.0, 5.0, "V", "full cell voltage of the simulated pack"),
        row("BAT1_V_EMPTY", _battery(battery, "v_empty"), F, 2.5, 4.5, "V", "empty cell voltage of the simulated pack"),
        row("BAT1_R_INTERNAL", _battery(battery, "resistance"), F, 0.0, 0.2, "Ohm", "internal resistance of the simulated pack"),
        # --- system ------------------------------------------------------------------------------
        row("SYS_AUTOSTART", "sys_autostart", I, 0, 9999999, "", "airframe id (4001 generic quadcopter); stored only"),
        read_only("MAV_TYPE", lambda: mavlink.MAV_TYPE_QUADROTOR, "vehicle type of HEARTBEAT (2 quadrotor); read-only"),
        read_only("MAV_SYS_ID", lambda: sysid, "system id (vehicle index + 1); read-only"),
    ]
