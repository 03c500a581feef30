"""Ground stations command the team: PX4-like commands of each vehicle turned into planner commands.

:class:`TeamCommander` is shared by the team's ground-station links. The leader's link gets
:meth:`TeamCommander.leader_commands`, a :class:`~.vehicle_api.VehicleCommands` whose mode logic
is :class:`~.commanded.CommandedVehicle` (take-off, land, return, hold, offboard, joystick,
missions); each control step the process calls :meth:`TeamCommander.step` and the commanded
vehicle's position target becomes the planner's leader target
(:meth:`~quadcosim.controller.team.planner.TeamPlanner.set_leader_target`). The scenario's path flies
the leader until a ground station commands it; formation start (``MAV_CMD_USER_1``) flies it back
to its path. The followers keep the formation about the leader whoever flies it.

Decisions (PX4 semantics where the team allows them):

- **The team is armed as one.** Arming the leader arms every vehicle; a disarmed vehicle's
  rotors stop. Disarm is refused in flight unless forced (param2 = 21196). After a landing the
  leader disarms (``COM_DISARM_LAND`` after its touch-down), and each follower disarms once it
  rests on the ground. Each vehicle armed on the ground takes its home where it is (PX4's home
  on arming).
- **One set of PX4 parameters for the team** (:class:`~.flight_settings.FlightSettings`, shown by
  every vehicle's link): the leader's mode logic acts on them and each step the planner's
  limits of a commanded leader follow them (``MPC_XY_CRUISE``, ``MPC_XY_VEL_MAX``,
  ``MPC_Z_VEL_MAX_UP`` / ``_DN``, ``MPC_ACC_HOR``; a landing descends at ``MPC_LAND_SPEED``),
  never above the scenario's ``path.velocity_limit``.
- **Followers refuse flight commands** (arm, disarm, take-off, land, RTL, modes, reposition,
  offboard, joystick, missions) with ``MAV_RESULT_DENIED`` and the reason in ``STATUSTEXT``: a follower's
  flight is its slot about the leader. Arming a follower of an armed team is accepted (it
  is armed already, as PX4 answers). The formation commands (start, stop, shape) act on the
  team from any vehicle.
- While the scenario flies the leader, it reports PX4's AUTO.MISSION: the path's corners are
  the leader's mission (:func:`preload_path_mission`), which a ground station downloads and
  may replace; a mission started from a ground station is flown by the mode logic.

Units: local NED [m] in the team's world frame, times in simulation seconds.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation.commanded import CommandedVehicle
from quadcosim.controller.groundstation.flight_settings import FlightSettings
from quadcosim.controller.groundstation.geodesy import ned_to_geodetic
from quadcosim.controller.groundstation.mission import RawItem, to_mission_item
from quadcosim.controller.groundstation.params import Parameter, ParamKind
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.vehicle_api import LandedState, ManualInput, MissionItem, OffboardSetpoint, Outcome

#: Height above home [m] and vertical speed [m/s] below which a vehicle rests on the ground.
GROUND_HEIGHT, GROUND_SPEED = 0.1, 0.3
SHAPES = {0: "triangle", 1: "line"}


class TeamCommander:
    """Commands of the team's ground stations applied to its planner.

    Parameters
    ----------
    planner : TeamPlanner
        The process's planner (its command interface is what this drives).
    scenario : Scenario
        The run's scenario (team, start, formation).
    """

    def __init__(self, planner, scenario) -> None:
        self.planner = planner
        self.leader = planner.leader
        self.n = len(planner.team)
        self.homes = [np.array([v.position[0], v.position[1], 0.0]) for v in scenario.team]
        self.home_yaws = [float(v.yaw) for v in scenario.team]
        #: ground height under each vehicle (NED z [m]); homes move, the ground does not
        self.grounds = [float(h[2]) for h in self.homes]
        limit = float(planner.limit)
        self.settings = FlightSettings(
            xy_cruise=float(planner.command_speed), xy_vel_max=limit, xy_limit=limit, z_limit=limit,
            z_vel_max_up=float(planner.command_climb), z_vel_max_dn=float(planner.command_descent),
            acc_hor=float(planner.command_accel))
        start = np.array(scenario.team[self.leader].position, dtype=float)
        on_ground = scenario.start == "ground"
        self.pilot = CommandedVehicle(self.homes[self.leader], leader=True, on_ground=on_ground, position=start,
                                      manual_speed=planner.command_speed, settings=self.settings)
        self.pilot.home_yaw = self.home_yaws[self.leader]
        self.pilot.armed = True  # the process arms every vehicle at its first answer
        self.t = 0.0
        self.positions = [np.array(v.position, dtype=float) for v in scenario.team]
        self.velocities = [np.zeros(3) for _ in scenario.team]
        self.headings = [float(v.yaw) for v in scenario.team]
        self._disarm_followers = False
        #: ground speed of automatic flight asked by a mission, reposition or DO_CHANGE_SPEED [m/s]
        #: (None: MPC_XY_CRUISE)
        self.speed_override: float | None = None
        #: the leader's mission is the scenario's path (no ground station has replaced it)
        self.path_mission = False

    # --- state ----------------------------------------------------------------------------
    @property
    def commanded(self) -> bool:
        """A ground station flies the leader (else the scenario's path does)."""
        return self.planner.commanded

    def _on_ground(self, i: int) -> bool:
        p, v = self.positions[i], self.velocities[i]
        return p[2] > self.grounds[i] - GROUND_HEIGHT and abs(v[2]) < GROUND_SPEED

    def step(self, i: int, t: float, position: np.ndarray, velocity: np.ndarray, heading: float | None = None) -> None:
        """Vehicle ``i``'s state at simulation time ``t`` [s] (NED, heading ψ [rad]); for the leader, run its mode logic."""
        self.positions[i] = position
        self.velocities[i] = velocity
        if heading is not None:
            self.headings[i] = float(heading)
        if i != self.leader:
            if self._disarm_followers and self.planner.armed[i] and self._on_ground(i):
                self.planner.set_armed(False, i)
            return
        self.t = t
        pilot = self.pilot
        if not self.commanded:
            pilot.position, pilot.velocity = position.copy(), velocity.copy()
            pilot.landed = LandedState.ON_GROUND if self._on_ground(i) else LandedState.IN_AIR
            pilot.target = position.copy()
            pilot.heading = pilot.yaw_setpoint = self.headings[i]
            return
        was_armed = pilot.armed
        pilot.update(t, position, velocity, self.headings[i])
        if self.planner.armed[i]:
            self.planner.set_leader_target(t, pilot.setpoint, pilot.yaw_setpoint)
        if was_armed and not pilot.armed:  # landed: the leader disarms, the followers when down
            self.planner.set_armed(False, i)
            self._disarm_followers = True
        self._apply_limits()

    def _apply_limits(self) -> None:
        """The planner's limits of the commanded leader from the PX4 parameters and the pilot's requests."""
        pilot, s, planner = self.pilot, self.settings, self.planner
        if pilot.cruise_speed is not None:
            asked = pilot.cruise_speed
            self.speed_override = float(asked) if math.isfinite(asked) and asked > 0 else None
            pilot.cruise_speed = None
        speed = s.xy_cruise if self.speed_override is None else self.speed_override
        limit = float(planner.limit)
        planner.command_speed = min(speed, s.xy_vel_max, limit)
        planner.command_climb = min(s.z_vel_max_up, limit)
        descent = s.z_vel_max_dn if pilot.descent_limit is None else min(s.z_vel_max_dn, pilot.descent_limit)
        planner.command_descent = min(descent, limit)
        planner.command_accel = s.acc_hor

    def _command(self) -> None:
        """A ground station takes the leader: hold where its reference is until told more."""
        if not self.commanded:
            self.planner.hold(self.t)
            self.pilot._hold()

    def snapshot_fields(self, i: int) -> dict:
        """Armed state, PX4 mode, landed state and mission progress of vehicle ``i``."""
        armed = self.planner.armed[i]
        if self.commanded:
            main, sub = int(self.pilot.main), int(self.pilot.sub)
        else:
            main, sub = int(MainMode.AUTO), int(AutoSubMode.MISSION)
        if i == self.leader and self.commanded:
            landed = int(self.pilot.landed)
        else:
            landed = int(LandedState.ON_GROUND if (not armed or self._on_ground(i)) else LandedState.IN_AIR)
        home, home_yaw = self.homes[i], self.home_yaws[i]
        fields = dict(armed=armed, main_mode=main, sub_mode=sub, landed_state=landed)
        if i == self.leader:
            home, home_yaw = self.pilot.home, self.pilot.home_yaw
            fields["notices"], self.pilot.notices = tuple(self.pilot.notices), []
        fields.update(home_ned=home, home_yaw=home_yaw)
        if i == self.leader and self.commanded:
            fields.update(mission_current=self.pilot.mission_current, mission_reached=self.pilot.mission_reached)
        return fields

    def leader_commands(self) -> "LeaderCommands":
        return LeaderCommands(self)

    def follower_commands(self, sysid: int) -> "FollowerCommands":
        return FollowerCommands(self, sysid)

    # --- team-wide commands -----------------------------------------------------------------
    def formation_start(self) -> Outcome:
        if not self.planner.armed[self.leader]:
            return Outcome.denied("formation start refused: the team is disarmed; arm and take off first")
        if self.planner.resume_path(self.t):
            self.pilot.main, self.pilot.sub = MainMode.AUTO, AutoSubMode.MISSION
        return Outcome.ok()

    def formation_stop(self) -> Outcome:
        self.planner.hold(self.t)
        self.pilot._hold()
        return Outcome.ok()

    def formation_shape(self, shape: int, spacing: float) -> Outcome:
        name = SHAPES.get(int(shape))
        if name is None:
            return Outcome.denied(f"formation shape {shape} unknown: 0 triangle, 1 line")
        refused = self.planner.set_formation(self.t, name, None if math.isnan(spacing) else float(spacing))
        return Outcome.denied(refused) if refused else Outcome.ok()


class LeaderCommands:
    """The leader's :class:`~.vehicle_api.VehicleCommands`: its mode logic flies the planner's leader."""

    def __init__(self, team: TeamCommander) -> None:
        self.team = team
        self.pilot = team.pilot

    @property
    def settings(self) -> FlightSettings:
        """The team's PX4 parameters (its links show them)."""
        return self.team.settings

    def arm(self, force: bool) -> Outcome:
        team = self.team
        if self.pilot.armed and all(team.planner.armed):
            return Outcome.ok()
        team._command()
        team.pilot._hold()
        team.planner.set_leader_target(team.t, team.positions[team.leader])
        was_armed = list(team.planner.armed)
        team.planner.set_armed(True)
        team._disarm_followers = False
        for i in range(team.n):
            if not was_armed[i] and team._on_ground(i):  # PX4's home on arming
                team.homes[i], team.home_yaws[i] = team.positions[i].copy(), team.headings[i]
        outcome = self.pilot.arm(force)
        team.homes[team.leader], team.home_yaws[team.leader] = self.pilot.home.copy(), self.pilot.home_yaw
        return outcome

    def disarm(self, force: bool) -> Outcome:
        team = self.team
        if not team.commanded:
            team.pilot.landed = LandedState.ON_GROUND if team._on_ground(team.leader) else LandedState.IN_AIR
        outcome = self.pilot.disarm(force)
        if outcome.accepted:
            team._command()
            team.planner.set_armed(False)
        return outcome

    def _via_pilot(self, call, *args) -> Outcome:
        team = self.team
        if not team.commanded:
            # the pilot's state mirrors the scenario-flown leader until now
            team.pilot.landed = LandedState.ON_GROUND if team._on_ground(team.leader) else LandedState.IN_AIR
        main, sub, target = self.pilot.main, self.pilot.sub, self.pilot.target.copy()
        outcome = call(*args)
        if outcome.accepted:
            if not team.commanded:
                team.planner.hold(team.t)
            team.planner.set_leader_target(team.t, self.pilot.setpoint, self.pilot.yaw_setpoint)
        else:
            self.pilot.main, self.pilot.sub, self.pilot.target = main, sub, target
        return outcome

    def takeoff(self, altitude: float) -> Outcome:
        return self._via_pilot(self.pilot.takeoff, altitude)

    def land(self) -> Outcome:
        return self._via_pilot(self.pilot.land)

    def return_to_launch(self) -> Outcome:
        return self._via_pilot(self.pilot.return_to_launch)

    def reposition(self, position: np.ndarray, yaw: float | None, speed: float) -> Outcome:
        return self._via_pilot(self.pilot.reposition, position, yaw, speed)

    def set_mode(self, main: int, sub: int) -> Outcome:
        if main == MainMode.AUTO and sub == AutoSubMode.MISSION and (self.team.path_mission or not self.pilot.mission):
            # the scenario's path is the mission: flown already, or flown again from where it was left
            return self.team.formation_start() if self.team.commanded else Outcome.ok()
        return self._via_pilot(self.pilot.set_mode, main, sub)

    def formation_start(self) -> Outcome:
        return self.team.formation_start()

    def formation_stop(self) -> Outcome:
        return self.team.formation_stop()

    def formation_shape(self, shape: int, spacing: float) -> Outcome:
        return self.team.formation_shape(shape, spacing)

    def offboard_setpoint(self, setpoint: OffboardSetpoint) -> Outcome:
        outcome = self.pilot.offboard_setpoint(setpoint)
        if outcome.accepted and self.team.commanded and self.pilot.main == MainMode.OFFBOARD:
            if setpoint.yaw is not None:
                self.pilot.yaw_setpoint = setpoint.yaw
            self.team.planner.set_leader_target(self.team.t, self.pilot.setpoint, self.pilot.yaw_setpoint)
        return outcome

    def manual_input(self, manual: ManualInput | None) -> Outcome:
        return self.pilot.manual_input(manual)

    def mission_set(self, items: list[MissionItem]) -> Outcome:
        self.team.path_mission = False
        return self.pilot.mission_set(items)

    def mission_clear(self) -> Outcome:
        self.team.path_mission = False
        return self.pilot.mission_clear()

    def mission_set_current(self, seq: int) -> Outcome:
        return self.pilot.mission_set_current(seq)

    def land_start(self) -> Outcome:
        if self.team.path_mission:
            return Outcome.cancelled("planned mission landing not available")
        return self._via_pilot(self.pilot.land_start)

    def change_speed(self, speed: float) -> Outcome:
        return self.pilot.change_speed(speed)

    def set_home(self, position: np.ndarray | None) -> Outcome:
        outcome = self.pilot.set_home(position)
        if outcome.accepted:
            team = self.team
            team.homes[team.leader], team.home_yaws[team.leader] = self.pilot.home.copy(), self.pilot.home_yaw
        return outcome


class FollowerCommands:
    """A follower's :class:`~.vehicle_api.VehicleCommands`: flight commands refused, formation ones team-wide."""

    def __init__(self, team: TeamCommander, sysid: int) -> None:
        self.team = team
        # one STATUSTEXT chunk (50 characters)
        self.reason = f"sysid {sysid} is a follower: command sysid {team.leader + 1}"

    def arm(self, force: bool) -> Outcome:
        if all(self.team.planner.armed):
            return Outcome.ok()
        return Outcome.denied(f"arm: {self.reason}")

    def formation_start(self) -> Outcome:
        return self.team.formation_start()

    def formation_stop(self) -> Outcome:
        return self.team.formation_stop()

    def formation_shape(self, shape: int, spacing: float) -> Outcome:
        return self.team.formation_shape(shape, spacing)

    def manual_input(self, manual: ManualInput | None) -> Outcome:
        if manual is None:
            return Outcome.ok()  # a lost stream the follower never used
        return Outcome.denied(self.reason)

    def __getattr__(self, name: str):
        if name.startswith("_"):
            raise AttributeError(name)
        return lambda *_a, **_k: Outcome.denied(self.reason)


def team_parameters(planner, cascades) -> list[Parameter]:
    """Live parameters of the team (every vehicle's link shows the same table).

    Formation (``FORM_SHAPE`` 0 triangle / 1 line, ``FORM_SPACING`` [m]) and the outer loop's
    gains of every vehicle (``POS_XY_C1`` … [1/s], ``POS_XY_VMAX``, ``POS_Z_VMAX`` [m/s]). The
    PX4 parameters (speeds of a commanded leader, return, geofence, failsafes …) are the links'
    own (:mod:`.px4_params`) over the team's :class:`~.flight_settings.FlightSettings`.
    """

    def shape_set(value: float) -> None:
        refused = planner.set_formation(planner.last_time, SHAPES.get(int(value), str(value)))
        if refused:
            raise ValueError(refused)

    def spacing_set(value: float) -> None:
        refused = planner.set_formation(planner.last_time, None, float(value))
        if refused:
            raise ValueError(refused)

    rows = [
        Parameter("FORM_SHAPE", lambda: 1 if planner.shape == "line" else 0, shape_set, ParamKind.INT, 0, 1, "",
                  "formation shape: 0 triangle, 1 line"),
        Parameter("FORM_SPACING", lambda: planner.spacing, spacing_set, ParamKind.FLOAT, 1.0, 50.0, "m",
                  "formation spacing: slot distance from the leader (line: between vehicles)"),
    ]
    if cascades:
        def gain(axis: str, key: str):
            def get() -> float:
                return float(getattr(getattr(cascades[0].position.gains, axis), key))

            def set_(value: float) -> None:
                for c in cascades:
                    g = c.position.gains
                    c.position.gains = replace(g, **{axis: replace(getattr(g, axis), **{key: float(value)})})

            return get, set_

        for axis, label in (("xy", "XY"), ("z", "Z")):
            for key in ("c1", "c2"):
                get, set_ = gain(axis, key)
                rows.append(Parameter(f"POS_{label}_{key.upper()}", get, set_, ParamKind.FLOAT, 0.1, 20.0, "1/s",
                                      f"outer loop {axis} decay rate {key} of every vehicle"))

        def vmax(index: slice):
            def get() -> float:
                return float(cascades[0].position.gains.v_max[index][0])

            def set_(value: float) -> None:
                for c in cascades:
                    v = list(c.position.gains.v_max)
                    for k in range(3)[index]:
                        v[k] = float(value)
                    c.position.gains = replace(c.position.gains, v_max=tuple(v))

            return get, set_

        for name, index, what in (("POS_XY_VMAX", slice(0, 2), "horizontal"), ("POS_Z_VMAX", slice(2, 3), "vertical")):
            get, set_ = vmax(index)
            rows.append(Parameter(name, get, set_, ParamKind.FLOAT, 0.1, 10.0, "m/s",
                                  f"outer loop {what} velocity limit of every vehicle"))
    return rows


def preload_path_mission(link, team: TeamCommander, scenario) -> int:
    """Make the scenario path's corners the leader's mission (what a ground station downloads).

    Waypoints in ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` at the formation altitude above home;
    returns their number.
    """
    from quadcosim.controller.team.path import straight_points

    cfg = scenario.path
    start = scenario.team[team.leader].position[:2]
    points = straight_points(start, cfg.heading, cfg.length) if cfg.kind == "straight" else [tuple(start), *cfg.waypoints]
    origin = (scenario.home.lat, scenario.home.lon, scenario.home.alt)
    altitude = float(scenario.formation.altitude)
    raws = []
    for north, east in points:
        lat, lon, _ = ned_to_geodetic([float(north), float(east), 0.0], origin)
        raws.append(RawItem(len(raws), mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1,
                            0.0, 0.0, 0.0, math.nan, int(round(lat * 1e7)), int(round(lon * 1e7)), altitude))
    link.mission.items = raws
    link.mission.origin, link.mission.home_alt = origin, origin[2]
    team.pilot.mission = [to_mission_item(r, origin, origin[2]) for r in raws]
    team.path_mission = True
    return len(raws)
