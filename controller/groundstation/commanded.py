"""PX4-like mode logic of one commanded vehicle: a ready :class:`VehicleCommands`, no physics.

:class:`CommandedVehicle` takes what ground stations ask (arm, take off, land, return, modes,
offboard set-points, joystick, missions, formation requests) and turns it into a position
target that the controller process flies with its own outer and inner loops. Each control
step the process calls :meth:`CommandedVehicle.update` with the vehicle's state and reads
:attr:`target` / :meth:`reference`, then passes :meth:`snapshot_fields` into the vehicle's
snapshot. The process keeps the rest of its job: followers fly the formation about the
leader (their ``offboard_setpoint`` and ``manual_input`` are refused), speeds are limited by
its planner, the formation requests are read from :attr:`formation`.

Mode behaviour (PX4's, simplified to position targets, local NED [m]):

===============  ==========================================================================
mode             target
===============  ==========================================================================
AUTO.TAKEOFF     straight up to the take-off altitude above home; then AUTO.LOITER
AUTO.LOITER      hold where the mode was entered, or at a reposition's target (DO_REPOSITION,
                 "go to location"; refused on the ground: take off first)
AUTO.MISSION     the current item; an item is reached inside its acceptance radius
                 (default 0.5 m) once its hold time has passed; after the last item, hold
AUTO.RTL         home's north/east at the present altitude, then land at home
AUTO.LAND        straight down to home's altitude; on the ground the vehicle disarms
OFFBOARD         the last set-point's position (a velocity-only set-point moves the target)
POSCTL           the sticks move the target: pitch → forward, roll → right, throttle
                 above/below 0.5 → up/down, at up to ``manual_speed``
===============  ==========================================================================
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadcosim.controller.laws.types import PositionReference
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.vehicle_api import LandedState, ManualInput, MissionCommand, MissionItem, OffboardSetpoint, Outcome

#: Vertical distance to the take-off target at which the take-off is complete [m].
TAKEOFF_TOLERANCE = 0.1
#: Height above home and vertical speed below which a landing vehicle is on the ground [m], [m/s].
LANDED_HEIGHT, LANDED_SPEED = 0.05, 0.2
DEFAULT_ACCEPTANCE = 0.5


class CommandedVehicle:
    """Mode logic of one vehicle (implements ``VehicleCommands``).

    Parameters
    ----------
    home : the vehicle's home in local NED [m] (launch point, RTL target, ground altitude)
    leader : whether the vehicle accepts offboard set-points and the joystick
    on_ground : starts on the ground (else hovering at its start position)
    position : start position NED [m], default ``home``
    manual_speed : target speed at full stick in POSCTL [m/s]
    """

    def __init__(self, home: np.ndarray, leader: bool = True, on_ground: bool = True,
                 position: np.ndarray | None = None, manual_speed: float = 2.0) -> None:
        self.home = np.asarray(home, dtype=float).reshape(3).copy()
        self.leader = leader
        self.position = self.home.copy() if position is None else np.asarray(position, dtype=float).reshape(3).copy()
        self.velocity = np.zeros(3)
        self.target = self.position.copy()
        self.yaw: float | None = None
        self.armed = not on_ground
        self.main, self.sub = MainMode.AUTO, AutoSubMode.LOITER
        self.landed = LandedState.ON_GROUND if on_ground else LandedState.IN_AIR
        self.mission: list[MissionItem] = []
        self.mission_current = 0
        self.mission_reached = -1
        self.cruise_speed: float | None = None
        self.formation: dict[str, Any] = {"flying": False, "shape": 0, "spacing": math.nan}
        self.manual: ManualInput | None = None
        self.manual_speed = manual_speed
        self._setpoint: OffboardSetpoint | None = None
        self._t: float | None = None
        self._item_since: float | None = None
        self._rtl_landing = False

    @property
    def in_air(self) -> bool:
        return self.landed != LandedState.ON_GROUND

    def _hold(self) -> None:
        self.main, self.sub = MainMode.AUTO, AutoSubMode.LOITER
        self.target = self.position.copy()

    # --- VehicleCommands ---------------------------------------------------------------------
    def arm(self, force: bool) -> Outcome:
        self.armed = True
        return Outcome.ok()

    def disarm(self, force: bool) -> Outcome:
        if self.in_air and not force:
            return Outcome.denied("disarm refused: vehicle in air (force with param2 = 21196)")
        self.armed = False
        return Outcome.ok()

    def takeoff(self, altitude: float) -> Outcome:
        if not self.armed:
            return Outcome.denied("takeoff refused: arm first")
        if not math.isfinite(altitude) or altitude <= 0:
            return Outcome.denied(f"takeoff refused: altitude {altitude} m above home must be > 0")
        self.target = np.array([self.position[0], self.position[1], self.home[2] - altitude])
        self.main, self.sub = MainMode.AUTO, AutoSubMode.TAKEOFF
        if not self.in_air:
            self.landed = LandedState.TAKEOFF
        return Outcome.ok()

    def land(self) -> Outcome:
        if not self.in_air:
            return Outcome.denied("land refused: already on the ground")
        self.target = np.array([self.position[0], self.position[1], self.home[2]])
        self.main, self.sub = MainMode.AUTO, AutoSubMode.LAND
        self.landed = LandedState.LANDING
        return Outcome.ok()

    def return_to_launch(self) -> Outcome:
        if not self.in_air:
            return Outcome.denied("return refused: on the ground")
        self.target = np.array([self.home[0], self.home[1], self.position[2]])
        self.main, self.sub = MainMode.AUTO, AutoSubMode.RTL
        self._rtl_landing = False
        return Outcome.ok()

    def set_mode(self, main: int, sub: int) -> Outcome:
        if main == MainMode.AUTO and sub == AutoSubMode.LOITER:
            self._hold()
        elif main == MainMode.AUTO and sub == AutoSubMode.MISSION:
            if not self.mission:
                return Outcome.denied("mission mode refused: no mission uploaded")
            if not self.in_air and self.mission[min(self.mission_current, len(self.mission) - 1)].command \
                    != MissionCommand.TAKEOFF:
                return Outcome.denied("mission mode refused: on the ground and the next item is no take-off")
            self.main, self.sub = MainMode.AUTO, AutoSubMode.MISSION
            self._item_since = None
        elif main == MainMode.OFFBOARD:
            if not self.leader:
                return Outcome.denied("offboard refused: a follower keeps the formation")
            self.main, self.sub = MainMode.OFFBOARD, 0
            self._apply_setpoint()
        elif main == MainMode.POSCTL:
            if not self.leader:
                return Outcome.denied("position mode refused: a follower keeps the formation")
            self.main, self.sub = MainMode.POSCTL, 0
            self.target = self.position.copy()
        else:
            return Outcome.denied(f"mode {main}.{sub} is not available: the vehicle flies position targets")
        return Outcome.ok()

    def reposition(self, position: np.ndarray, yaw: float | None, speed: float) -> Outcome:
        if not self.armed or not self.in_air:
            return Outcome.denied("reposition refused: on the ground; take off first")
        goal = np.asarray(position, dtype=float).reshape(3)
        base = self.target if (self.main, self.sub) == (MainMode.AUTO, AutoSubMode.LOITER) else self.position
        goal = np.where(np.isnan(goal), base, goal)
        if goal[2] > self.home[2]:
            return Outcome.denied(f"reposition refused: {self.home[2] - goal[2]:.1f} m is below home")
        self.main, self.sub = MainMode.AUTO, AutoSubMode.LOITER
        self.target = goal
        if yaw is not None:
            self.yaw = float(yaw)
        if math.isfinite(speed) and speed > 0:
            self.cruise_speed = float(speed)
        return Outcome.ok()

    def formation_start(self) -> Outcome:
        self.formation["flying"] = True
        return Outcome.ok()

    def formation_stop(self) -> Outcome:
        self.formation["flying"] = False
        if self.in_air:
            self._hold()
        return Outcome.ok()

    def formation_shape(self, shape: int, spacing: float) -> Outcome:
        self.formation["shape"] = shape
        if math.isfinite(spacing):
            self.formation["spacing"] = spacing
        return Outcome.ok()

    def offboard_setpoint(self, setpoint: OffboardSetpoint) -> Outcome:
        if not self.leader:
            return Outcome.denied("follower keeps the formation")
        self._setpoint = setpoint
        if self.main == MainMode.OFFBOARD:
            self._apply_setpoint()
        return Outcome.ok()

    def manual_input(self, manual: ManualInput | None) -> Outcome:
        if not self.leader and manual is not None:
            return Outcome.denied("follower keeps the formation")
        self.manual = manual
        return Outcome.ok()

    def mission_set(self, items: list[MissionItem]) -> Outcome:
        self.mission = list(items)
        self.mission_current, self.mission_reached = 0, -1
        self._item_since = None
        return Outcome.ok()

    def mission_clear(self) -> Outcome:
        if self.main == MainMode.AUTO and self.sub == AutoSubMode.MISSION:
            self._hold()
        self.mission = []
        self.mission_current, self.mission_reached = 0, -1
        return Outcome.ok()

    def mission_set_current(self, seq: int) -> Outcome:
        if not 0 <= seq < len(self.mission):
            return Outcome.denied(f"mission item {seq} does not exist ({len(self.mission)} items)")
        self.mission_current = seq
        self._item_since = None
        return Outcome.ok()

    # --- each control step ---------------------------------------------------------------------
    def _apply_setpoint(self) -> None:
        sp = self._setpoint
        if sp is None:
            return
        if sp.position is not None:
            self.target = sp.position.copy()
        if sp.yaw is not None:
            self.yaw = sp.yaw

    def _fly_mission(self, t: float) -> None:
        if self.mission_current >= len(self.mission):
            return
        item = self.mission[self.mission_current]
        if item.command == MissionCommand.CHANGE_SPEED:
            self.cruise_speed = item.speed
            self._advance()
            return
        if item.command == MissionCommand.RETURN_TO_LAUNCH:
            self._advance()
            self.return_to_launch()
            return
        if item.command == MissionCommand.LAND:
            goal = np.where(np.isnan(item.position), self.position, item.position)
            self.target = np.array([goal[0], goal[1], self.position[2]])
            if np.hypot(*(self.position[:2] - goal[:2])) < (item.acceptance_radius or DEFAULT_ACCEPTANCE):
                self._advance()
                self.land()
            return
        goal = np.where(np.isnan(item.position), self.target if item.command == MissionCommand.DELAY else self.position,
                        item.position)
        if item.command == MissionCommand.TAKEOFF and not self.in_air and self.armed:
            self.landed = LandedState.TAKEOFF
        self.target = goal
        if not math.isnan(item.yaw):
            self.yaw = item.yaw
        radius = item.acceptance_radius or DEFAULT_ACCEPTANCE
        if item.command == MissionCommand.TAKEOFF:
            inside = abs(self.position[2] - goal[2]) < TAKEOFF_TOLERANCE
        else:
            inside = item.command == MissionCommand.DELAY or np.linalg.norm(self.position - goal) < radius
        if not inside:
            self._item_since = None
            return
        if self._item_since is None:
            self._item_since = t
        if t - self._item_since >= item.hold_time:
            self._advance()

    def _advance(self) -> None:
        self.mission_reached = self.mission_current
        self.mission_current += 1
        self._item_since = None

    def update(self, t: float, position: np.ndarray, velocity: np.ndarray) -> None:
        """Advance the mode logic to simulation time ``t`` [s] with the vehicle's state (NED)."""
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        self.position = np.asarray(position, dtype=float).reshape(3).copy()
        self.velocity = np.asarray(velocity, dtype=float).reshape(3).copy()
        if self.main == MainMode.AUTO and self.sub == AutoSubMode.MISSION:
            self._fly_mission(t)
        elif self.main == MainMode.AUTO and self.sub == AutoSubMode.RTL and not self._rtl_landing:
            if np.hypot(*(self.position[:2] - self.home[:2])) < DEFAULT_ACCEPTANCE:
                self._rtl_landing = True
                self.land()
        elif self.main == MainMode.OFFBOARD and self._setpoint is not None:
            if self._setpoint.position is None and self._setpoint.velocity is not None:
                self.target = self.target + self._setpoint.velocity * dt
        elif self.main == MainMode.POSCTL and self.manual is not None:
            psi = self.yaw or 0.0
            fwd, right = self.manual.pitch, self.manual.roll
            climb = 2.0 * (self.manual.throttle - 0.5)
            step = self.manual_speed * dt
            self.target = self.target + step * np.array([
                fwd * math.cos(psi) - right * math.sin(psi), fwd * math.sin(psi) + right * math.cos(psi), -climb])
        if abs(self.position[2] - self.target[2]) < TAKEOFF_TOLERANCE:
            if self.landed == LandedState.TAKEOFF:
                self.landed = LandedState.IN_AIR
            if (self.main, self.sub) == (MainMode.AUTO, AutoSubMode.TAKEOFF):
                self._hold()  # also a take-off commanded in the air ends at its altitude
        if self.landed == LandedState.LANDING and self.position[2] > self.home[2] - LANDED_HEIGHT \
                and abs(self.velocity[2]) < LANDED_SPEED:
            self.landed = LandedState.ON_GROUND
            self.armed = False
            self._hold()

    def reference(self) -> PositionReference:
        """The position target as the outer loop's reference (yaw 0 unless commanded)."""
        return PositionReference(position=self.target.copy(), yaw=self.yaw or 0.0)

    def snapshot_fields(self) -> dict[str, Any]:
        """The :class:`VehicleSnapshot` fields this logic owns."""
        return dict(armed=self.armed, main_mode=int(self.main), sub_mode=int(self.sub),
                    landed_state=int(self.landed), mission_current=self.mission_current,
                    mission_reached=self.mission_reached, home_ned=self.home)
