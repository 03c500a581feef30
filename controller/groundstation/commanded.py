"""PX4-like mode logic of one commanded vehicle: a ready :class:`VehicleCommands`, no physics.

:class:`CommandedVehicle` takes what ground stations ask (arm, take off, land, return, modes,
offboard set-points, joystick, missions, formation requests) and turns it into a position
set-point and a heading that the controller process flies with its own outer and inner loops.
Each control step the process calls :meth:`CommandedVehicle.update` with the vehicle's state
and reads :attr:`setpoint` and :attr:`yaw_setpoint` (or :meth:`reference`), then passes
:meth:`snapshot_fields` into the vehicle's snapshot. The process keeps the rest of its job:
followers fly the formation about the leader (their ``offboard_setpoint`` and ``manual_input``
are refused), speeds are limited by its planner, the formation requests are read from
:attr:`formation`. The PX4 parameters the logic acts on are its :class:`.FlightSettings`.

Mode behaviour (PX4's, simplified to position set-points, local NED [m]):

===============  ==========================================================================
mode             set-point
===============  ==========================================================================
AUTO.TAKEOFF     straight up to the take-off height above home; then AUTO.LOITER
AUTO.LOITER      hold where the mode was entered, or at a reposition's target (DO_REPOSITION,
                 "go to location"; refused on the ground: take off first)
AUTO.MISSION     the current item; an item is reached inside its acceptance radius
                 (default 0.5 m) once its hold time has passed; after the last item, hold;
                 a LAND item lands in this mode; DO_LAND_START marks the landing sequence
                 that MAV_CMD_DO_LAND_START jumps to
AUTO.RTL         PX4's return (:mod:`.rtl`): climb to the return height, fly over home,
                 descend to RTL_DESCEND_ALT and wait RTL_LAND_DELAY (or land at once when it
                 is 0), land at home
AUTO.LAND        straight down to the ground; disarms COM_DISARM_LAND seconds after touch-down
OFFBOARD         the last set-point's position (a velocity-only set-point moves the target)
POSCTL           the sticks move the target: pitch → forward, roll → right, throttle
                 above/below 0.5 → up/down, at up to ``manual_speed``
===============  ==========================================================================

Home is where the vehicle arms on the ground (PX4's home on arming), or where DO_SET_HOME puts
it. Headings: an explicit one (mission item param4, reposition yaw, offboard yaw) is flown;
without, AUTO.MISSION, AUTO.LOITER and the climb and return of AUTO.RTL follow ``MPC_YAW_MODE``
(:mod:`.heading`; 0 towards the waypoint by default), the descent and landing of a return turn
to home's heading, take-off and landing keep theirs. Automatic headings turn at no more than
``MPC_YAWRAUTO_MAX``; with ``MPC_YAW_MODE`` 4 the vehicle stops and turns until within
``MIS_YAW_ERR`` before it moves on.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from quadcosim.controller.laws.types import PositionReference
from quadcosim.controller.groundstation import heading as hdg
from quadcosim.controller.groundstation.flight_settings import FlightSettings
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.rtl import ReturnToLaunch, RtlPhase
from quadcosim.controller.groundstation.vehicle_api import LandedState, ManualInput, MissionCommand, MissionItem, OffboardSetpoint, Outcome

#: Vertical distance to the take-off target at which the take-off is complete [m].
TAKEOFF_TOLERANCE = 0.1
#: Height above ground and vertical speed below which a landing vehicle is on the ground [m], [m/s].
LANDED_HEIGHT, LANDED_SPEED = 0.05, 0.2
DEFAULT_ACCEPTANCE = 0.5
#: Modes whose heading follows MPC_YAW_MODE when none is commanded.
HEADING_MODES = (AutoSubMode.MISSION, AutoSubMode.LOITER, AutoSubMode.RTL)


class CommandedVehicle:
    """Mode logic of one vehicle (implements ``VehicleCommands``).

    Parameters
    ----------
    home : the vehicle's home in local NED [m] (launch point, RTL target); its ``z`` is the ground
    leader : whether the vehicle accepts offboard set-points and the joystick
    on_ground : starts on the ground (else hovering at its start position)
    position : start position NED [m], default ``home``
    manual_speed : target speed at full stick in POSCTL [m/s]
    settings : the PX4 parameters it acts on (default: PX4's defaults)
    """

    def __init__(self, home: np.ndarray, leader: bool = True, on_ground: bool = True,
                 position: np.ndarray | None = None, manual_speed: float = 2.0,
                 settings: FlightSettings | None = None) -> None:  # fmt: skip
        self.home = np.asarray(home, dtype=float).reshape(3).copy()
        self.home_yaw = 0.0
        #: ground height of the flat world (NED z [m]): where landings end
        self.ground = float(self.home[2])
        self.leader = leader
        self.settings = settings if settings is not None else FlightSettings()
        self.position = self.home.copy() if position is None else np.asarray(position, dtype=float).reshape(3).copy()
        self.velocity = np.zeros(3)
        self.heading = 0.0
        self.target = self.position.copy()
        #: the commanded heading [rad] (None: the mode's own choice)
        self.yaw: float | None = None
        #: the heading flown [rad], rate-limited in automatic modes; None before the first update
        self.yaw_setpoint: float | None = None
        self.armed = not on_ground
        self.main, self.sub = MainMode.AUTO, AutoSubMode.LOITER
        self.landed = LandedState.ON_GROUND if on_ground else LandedState.IN_AIR
        self.mission: list[MissionItem] = []
        self.mission_current = 0
        self.mission_reached = -1
        #: speed request for the process: a ground speed [m/s], NaN for MPC_XY_CRUISE, None for none
        self.cruise_speed: float | None = None
        self.formation: dict[str, Any] = {"flying": False, "shape": 0, "spacing": math.nan}
        self.manual: ManualInput | None = None
        self.manual_speed = manual_speed
        self.notices: list[str] = []
        self._setpoint: OffboardSetpoint | None = None
        self._t: float | None = None
        self._item_since: float | None = None
        self._rtl: ReturnToLaunch | None = None
        self._landed_at: float | None = None
        self._turn_hold: np.ndarray | None = None

    @property
    def in_air(self) -> bool:
        return self.landed != LandedState.ON_GROUND

    @property
    def rtl_phase(self) -> RtlPhase | None:
        """The phase of the return being flown, else None."""
        if self._rtl is None or (self.main, self.sub) != (MainMode.AUTO, AutoSubMode.RTL):
            return None
        return self._rtl.phase

    @property
    def setpoint(self) -> np.ndarray:
        """The position set-point flown now, NED [m]: the target, or where a yaw-first turn stopped."""
        if self._turn_hold is None:
            return self.target.copy()
        return np.array([self._turn_hold[0], self._turn_hold[1], self.target[2]])

    @property
    def descent_limit(self) -> float | None:
        """Descent speed [m/s] a landing asks for now (MPC_LAND_SPEED profile), else None."""
        if self.landed != LandedState.LANDING:
            return None
        return self.settings.landing_speed(self.ground - float(self.position[2]))

    def _hold(self) -> None:
        self.main, self.sub = MainMode.AUTO, AutoSubMode.LOITER
        self.target = self.position.copy()
        self.yaw = None

    # --- VehicleCommands ---------------------------------------------------------------------
    def arm(self, force: bool) -> Outcome:
        if not self.armed and not self.in_air:
            # PX4 sets home where the vehicle arms on the ground
            self.home, self.home_yaw = self.position.copy(), float(self.heading)
        self.armed = True
        self._landed_at = None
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
        self.yaw = None
        if not self.in_air:
            self.landed = LandedState.TAKEOFF
        return Outcome.ok()

    def land(self) -> Outcome:
        if not self.in_air:
            return Outcome.denied("land refused: already on the ground")
        self.target = np.array([self.position[0], self.position[1], self.ground])
        self.main, self.sub = MainMode.AUTO, AutoSubMode.LAND
        self.yaw = None
        self.landed = LandedState.LANDING
        return Outcome.ok()

    def return_to_launch(self) -> Outcome:
        if not self.in_air:
            return Outcome.denied("return refused: on the ground")
        destination = np.array([self.home[0], self.home[1], self.ground])
        self._rtl = ReturnToLaunch.start(destination, self.position, self.settings, DEFAULT_ACCEPTANCE)
        self.target = self._rtl.target.copy()
        self.main, self.sub = MainMode.AUTO, AutoSubMode.RTL
        self.yaw = None
        self.cruise_speed = math.nan  # PX4 returns at the default cruise speed
        self.notices.append(f"Return: start return at {math.ceil(self._rtl.height - 1e-6):d} m above home")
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
            self.yaw = None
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
            self.yaw = None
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
        self.yaw = None if yaw is None else float(yaw)  # none: MPC_YAW_MODE, as PX4's NaN yaw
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

    def land_start(self) -> Outcome:
        start = next((k for k, item in enumerate(self.mission) if item.command == MissionCommand.LAND_START), None)
        if start is None:
            return Outcome.cancelled("planned mission landing not available")
        if not self.armed or not self.in_air:
            return Outcome.denied("mission landing refused: on the ground")
        self.mission_current = start
        self._item_since = None
        self.main, self.sub = MainMode.AUTO, AutoSubMode.MISSION
        self.yaw = None
        return Outcome.ok()

    def change_speed(self, speed: float) -> Outcome:
        if not (math.isnan(speed) or (math.isfinite(speed) and speed > 0)):
            return Outcome.denied(f"change speed: {speed} m/s must be > 0 (or default)")
        self.cruise_speed = float(speed)
        return Outcome.ok()

    def set_home(self, position: np.ndarray | None) -> Outcome:
        if position is None:
            self.home = self.position.copy()
        else:
            goal = np.asarray(position, dtype=float).reshape(3)
            if not np.all(np.isfinite(goal)):
                return Outcome.denied("set home: position is not finite")
            self.home = goal.copy()
        self.home_yaw = float(self.heading)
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
        if item.command in (MissionCommand.CHANGE_SPEED, MissionCommand.LAND_START):
            if item.command == MissionCommand.CHANGE_SPEED:
                self.cruise_speed = item.speed
            self._advance()
            return
        if item.command == MissionCommand.RETURN_TO_LAUNCH:
            self._advance()
            self.return_to_launch()
            return
        self.yaw = None if math.isnan(item.yaw) else item.yaw
        if item.command == MissionCommand.LAND:
            goal = np.where(np.isnan(item.position), self.position, item.position)
            self.target = np.array([goal[0], goal[1], self.position[2]])
            if np.hypot(*(self.position[:2] - goal[:2])) < (item.acceptance_radius or DEFAULT_ACCEPTANCE):
                self._advance()
                # a mission's landing stays in AUTO.MISSION, as PX4's
                self.target = np.array([goal[0], goal[1], self.ground])
                self.landed = LandedState.LANDING
            return
        goal = np.where(np.isnan(item.position), self.target if item.command == MissionCommand.DELAY else self.position,
                        item.position)
        if item.command == MissionCommand.TAKEOFF and not self.in_air and self.armed:
            self.landed = LandedState.TAKEOFF
        self.target = goal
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

    def _fly_rtl(self, t: float) -> None:
        rtl = self._rtl
        before = rtl.phase
        phase = rtl.update(t, self.position)
        self.target = rtl.target.copy()
        if phase is before:
            return
        if phase is RtlPhase.LOITER and self.settings.rtl_land_delay < 0:
            self.notices.append("Return: completed, loitering")
        if phase is RtlPhase.LAND:
            self.landed = LandedState.LANDING
            self.notices.append("Return: land at destination")

    def _desired_heading(self) -> float | None:
        """The heading asked for now [rad], or None to keep the set-point's."""
        if self.yaw is not None:
            return self.yaw
        if self.main != MainMode.AUTO or self.sub not in HEADING_MODES:
            return None
        if self.rtl_phase is not None and self._rtl.over_destination:
            return self.home_yaw  # PX4 turns to home's heading for the descent and landing
        return hdg.auto_heading(self.settings.yaw_mode, self.position, self.target, self.home, self.velocity,
                                DEFAULT_ACCEPTANCE)

    def _steer(self, dt: float) -> None:
        """Heading set-point of this step, and whether a yaw-first turn holds the vehicle."""
        desired = self._desired_heading()
        automatic = self.main == MainMode.AUTO
        if desired is not None:
            if automatic:
                rate = math.radians(self.settings.yaw_rate_auto)
                self.yaw_setpoint = hdg.slew(self.yaw_setpoint, desired, rate, dt)
            else:
                self.yaw_setpoint = float(desired)
        turning = (automatic and self.yaw is None and self.settings.yaw_mode == hdg.YAW_FIRST and desired is not None
                   and abs(hdg.wrap(desired - self.heading)) > math.radians(self.settings.yaw_error))
        if turning:
            if self._turn_hold is None:
                self._turn_hold = self.position[:2].copy()
        else:
            self._turn_hold = None

    def update(self, t: float, position: np.ndarray, velocity: np.ndarray, heading: float | None = None) -> None:
        """Advance the mode logic to simulation time ``t`` [s] with the vehicle's state (NED, heading ψ [rad])."""
        dt = 0.0 if self._t is None else max(t - self._t, 0.0)
        self._t = t
        self.position = np.asarray(position, dtype=float).reshape(3).copy()
        self.velocity = np.asarray(velocity, dtype=float).reshape(3).copy()
        if heading is not None:
            self.heading = float(heading)
        if self.yaw_setpoint is None:
            self.yaw_setpoint = self.heading
        if self.main == MainMode.AUTO and self.sub == AutoSubMode.MISSION:
            self._fly_mission(t)
        elif self.main == MainMode.AUTO and self.sub == AutoSubMode.RTL and self._rtl is not None:
            self._fly_rtl(t)
        elif self.main == MainMode.OFFBOARD and self._setpoint is not None:
            if self._setpoint.position is None and self._setpoint.velocity is not None:
                self.target = self.target + self._setpoint.velocity * dt
        elif self.main == MainMode.POSCTL and self.manual is not None:
            psi = self.yaw_setpoint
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
        if self.landed == LandedState.LANDING and self.position[2] > self.ground - LANDED_HEIGHT \
                and abs(self.velocity[2]) < LANDED_SPEED:
            self.landed = LandedState.ON_GROUND
            self._landed_at = t
            self._rtl = None
            self._hold()
        self._steer(dt)
        if self.in_air:
            self._landed_at = None
        delay = self.settings.disarm_land
        if self._landed_at is not None and self.armed and delay > 0 and t - self._landed_at >= delay:
            self.armed = False  # COM_DISARM_LAND after the touch-down

    def reference(self) -> PositionReference:
        """The set-point as the outer loop's reference (yaw: the heading set-point)."""
        return PositionReference(position=self.setpoint, yaw=self.yaw_setpoint or 0.0)

    def snapshot_fields(self) -> dict[str, Any]:
        """The :class:`VehicleSnapshot` fields this logic owns (drains :attr:`notices`)."""
        notices, self.notices = tuple(self.notices), []
        return dict(armed=self.armed, main_mode=int(self.main), sub_mode=int(self.sub),
                    landed_state=int(self.landed), mission_current=self.mission_current,
                    mission_reached=self.mission_reached, home_ned=self.home, home_yaw=self.home_yaw,
                    notices=notices)
