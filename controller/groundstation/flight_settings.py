"""The PX4 parameters a vehicle's mode logic and its ground-station link act on, in SI units.

One :class:`FlightSettings` is shared by the vehicle's mode logic
(:class:`~.commanded.CommandedVehicle`) and its :class:`~.link.GroundLink`, which shows every
field as a PX4 parameter (:mod:`.px4_params` maps names, types, units and ranges). The team's
links share the leader's: the team is flown as one, so every vehicle's table shows the same
values and a set through any of them acts on the team.

Defaults are PX4's (v1.15 parameter definitions) except where the team's planner gives the
vehicle's own limits (:class:`~.fleet.TeamCommander` fills the ``MPC_*`` speeds from it).
Angles are kept in PX4's units where PX4's parameter is in degrees (cone angle, yaw rate).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class FlightSettings:
    """PX4 parameter values of one vehicle (or of the team), SI units unless stated.

    Attributes (PX4 name in brackets)
    ----------
    takeoff_alt : default take-off height above home [m] (MIS_TAKEOFF_ALT)
    rtl_return_alt : return height above the destination [m] (RTL_RETURN_ALT)
    rtl_descend_alt : height above the destination to descend to before landing [m] (RTL_DESCEND_ALT)
    rtl_land_delay : hold at ``rtl_descend_alt`` before landing [s]; < 0 stays; 0 lands at
        once from the return height (RTL_LAND_DELAY)
    rtl_min_dist : radius about the destination inside which the cone sets the return height [m]
        (RTL_MIN_DIST)
    rtl_cone_ang : half-angle of the return-height cone [deg]; 0 no cone (RTL_CONE_ANG)
    yaw_mode : heading in automatic modes (MPC_YAW_MODE): 0 towards the waypoint, 1 towards
        home, 2 away from home, 3 along the trajectory, 4 towards the waypoint, turning first,
        5 fixed
    yaw_rate_auto : most yaw rate of automatic headings [deg/s] (MPC_YAWRAUTO_MAX)
    yaw_error : heading error under which a yaw-first turn (mode 4) starts moving [deg] (MIS_YAW_ERR)
    xy_cruise : horizontal speed of automatic flight [m/s] (MPC_XY_CRUISE)
    xy_vel_max : most horizontal speed [m/s] (MPC_XY_VEL_MAX)
    z_vel_max_up, z_vel_max_dn : most climb / descent speed [m/s] (MPC_Z_VEL_MAX_UP / _DN)
    acc_hor : horizontal acceleration of automatic flight [m/s²] (MPC_ACC_HOR)
    land_speed : descent speed of a landing below ``land_alt2`` [m/s] (MPC_LAND_SPEED)
    land_alt1, land_alt2 : heights above home where a landing starts slowing down and where it
        reaches ``land_speed`` [m] (MPC_LAND_ALT1 / _ALT2)
    disarm_land : disarm this long after landing [s, simulation time]; <= 0 never (COM_DISARM_LAND)
    gf_action : geofence breach action: 0 none, 1 warning, 2 hold, 3 return, 4 terminate, 5 land
        (GF_ACTION)
    gf_max_hor_dist, gf_max_ver_dist : most distance from home, horizontal / height above home
        [m]; 0 off (GF_MAX_HOR_DIST / GF_MAX_VER_DIST)
    rcl_action : manual control loss action: 1 hold, 2 return, 3 land, 5 terminate, 6 disarm,
        7 hold without failsafe (NAV_RCL_ACT)
    dll_action : ground-station link loss action: 0 off, 1 hold, 2 return, 3 land, 5 terminate,
        6 disarm (NAV_DLL_ACT)
    dl_loss_t : ground-station heartbeat loss time [s, wall clock] (COM_DL_LOSS_T)
    low_bat_action : battery action: 0 warning, 2 land at critical, 3 return at critical and land
        at emergency (COM_LOW_BAT_ACT)
    bat_low_thr, bat_crit_thr, bat_emergen_thr : state of charge of the low, critical and
        emergency battery levels, 0..1 (BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR)
    sys_autostart : airframe id (SYS_AUTOSTART); stored only
    xy_limit, z_limit : hard limits of the vehicle's speeds [m/s] (not parameters: the team's
        planner cannot fly faster); the ``MPC_*`` speeds are refused above them
    """

    takeoff_alt: float = 2.5
    rtl_return_alt: float = 60.0
    rtl_descend_alt: float = 30.0
    rtl_land_delay: float = 0.0
    rtl_min_dist: float = 10.0
    rtl_cone_ang: int = 45
    yaw_mode: int = 0
    yaw_rate_auto: float = 45.0
    yaw_error: float = 12.0
    xy_cruise: float = 5.0
    xy_vel_max: float = 12.0
    z_vel_max_up: float = 3.0
    z_vel_max_dn: float = 1.5
    acc_hor: float = 3.0
    land_speed: float = 0.7
    land_alt1: float = 10.0
    land_alt2: float = 5.0
    disarm_land: float = 2.0
    gf_action: int = 2
    gf_max_hor_dist: float = 0.0
    gf_max_ver_dist: float = 0.0
    rcl_action: int = 2
    dll_action: int = 0
    dl_loss_t: int = 10
    low_bat_action: int = 0
    bat_low_thr: float = 0.15
    bat_crit_thr: float = 0.07
    bat_emergen_thr: float = 0.05
    sys_autostart: int = 4001
    xy_limit: float = math.inf
    z_limit: float = math.inf

    def landing_speed(self, height: float) -> float:
        """Descent speed [m/s] of a landing at ``height`` [m] above home, as PX4's land task.

        ``z_vel_max_dn`` above ``land_alt1``, ``land_speed`` below ``land_alt2``, linear between.
        """
        fast, slow = self.z_vel_max_dn, min(self.land_speed, self.z_vel_max_dn)
        high, low = max(self.land_alt1, self.land_alt2), self.land_alt2
        if height <= low:
            return slow
        if height >= high or high <= low:
            return fast
        return slow + (fast - slow) * (height - low) / (high - low)
