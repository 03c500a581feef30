"""The boundary between a vehicle's ground-station link and the controller process.

Each control step the process fills a :class:`VehicleSnapshot` of the vehicle and hands it to
``GroundLink.publish``; what ground stations ask of the vehicle reaches the process through
the :class:`VehicleCommands` it implements. Every command returns an :class:`Outcome` whose
``result`` is a ``MAV_RESULT`` and whose ``reason`` is shown to the user when refused.

Frames and units: local NED [m, m/s] in the team's one world frame (all vehicles share its
origin, unlike PX4 where each vehicle's local frame starts at its own home); body FRD; Euler
ZYX (φ, θ, ψ) [rad]; quaternion body→NED, scalar first; geodetic degrees and metres AMSL.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import IntEnum
from typing import Protocol

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.laws.types import VehicleState
from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN


#: MAV_RESULT_CANCELLED of the MAVLink common set (newer than some pymavlink releases' enum names)
MAV_RESULT_CANCELLED = getattr(mavlink, "MAV_RESULT_CANCELLED", 6)


def _vec(values: object, n: int = 3) -> np.ndarray:
    return np.asarray(values, dtype=float).reshape(n)


class LandedState(IntEnum):
    """``MAV_LANDED_STATE`` values."""

    UNDEFINED = mavlink.MAV_LANDED_STATE_UNDEFINED
    ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
    IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
    TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
    LANDING = mavlink.MAV_LANDED_STATE_LANDING


@dataclass(frozen=True, slots=True)
class BatteryState:
    """Battery as reported in ``BATTERY_STATUS`` / ``SYS_STATUS``.

    Attributes
    ----------
    voltage : terminal voltage [V]
    current : current drawn [A] (positive when discharging)
    consumed : charge drawn since start [A·h]
    energy : energy drawn since start [J]
    remaining : state of charge, 0..1
    time_remaining : time to empty at the present current [s]
    cells : number of series cells
    """

    voltage: float
    current: float
    consumed: float
    energy: float
    remaining: float
    time_remaining: float
    cells: int = 3


@dataclass(frozen=True, slots=True)
class VehicleSnapshot:
    """What ground stations may know about one vehicle at one control step.

    Attributes
    ----------
    sysid : MAVLink system id (vehicle index + 1)
    t_sim : simulation time [s]; the vehicle's boot clock in every timestamp sent
    position, velocity : NED [m], [m/s]
    euler : (φ, θ, ψ) ZYX [rad]
    quaternion : (w, x, y, z) body→NED
    rates : body rates (p, q, r) FRD [rad/s]
    t_wall : wall-clock time of the snapshot [s] (``time.monotonic`` of the process); informative
    home : (lat [deg], lon [deg], alt AMSL [m]) of the local NED origin, DESIGN.md's geodetic home
    home_ned : the vehicle's home (launch, RTL target) in local NED [m]; PX4 sets it where the
        vehicle arms on the ground
    home_yaw : the vehicle's heading when home was set [rad] (HOME_POSITION's attitude)
    armed : motors armed
    main_mode, sub_mode : PX4 mode (see :mod:`.px4_modes`)
    landed_state : ``MAV_LANDED_STATE``
    rotor_speeds : actual rotor speeds Ω1..Ω4 [rad/s], input of the energy model
    battery : the battery, or None to let the link's own energy model (:mod:`.battery`) run
    mission_current : index of the mission item being flown (0 when none)
    mission_reached : index of the last mission item reached, −1 if none yet
    airspeed : airspeed [m/s], or None for the ground speed (no wind model in the link)
    throttle : collective thrust as a fraction of the maximum, 0..1
    notices : messages of the vehicle for its ground stations since the last snapshot
        (STATUSTEXT, INFO), e.g. the return height of a return
    """

    sysid: int
    t_sim: float
    position: np.ndarray
    velocity: np.ndarray
    euler: np.ndarray
    quaternion: np.ndarray
    rates: np.ndarray
    t_wall: float = 0.0
    home: tuple[float, float, float] = DEFAULT_ORIGIN
    home_ned: np.ndarray = field(default_factory=lambda: np.zeros(3))
    armed: bool = False
    main_mode: int = 4
    sub_mode: int = 3
    landed_state: int = LandedState.ON_GROUND
    rotor_speeds: np.ndarray = field(default_factory=lambda: np.zeros(4))
    battery: BatteryState | None = None
    mission_current: int = 0
    mission_reached: int = -1
    airspeed: float | None = None
    throttle: float = 0.0
    home_yaw: float = 0.0
    notices: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for name, n in (("position", 3), ("velocity", 3), ("euler", 3), ("quaternion", 4), ("rates", 3),
                        ("home_ned", 3), ("rotor_speeds", 4)):
            try:
                value = _vec(getattr(self, name), n)
            except ValueError as exc:
                raise ValueError(f"VehicleSnapshot.{name} must have {n} components: {exc}") from None
            if not np.isfinite(value).all():
                raise ValueError(f"VehicleSnapshot.{name} is not finite: {value!r}")
            object.__setattr__(self, name, value)
        if not 1 <= int(self.sysid) <= 255:
            raise ValueError(f"VehicleSnapshot.sysid must be in 1..255, got {self.sysid}")
        if not np.isfinite(self.home_yaw):
            raise ValueError(f"VehicleSnapshot.home_yaw is not finite: {self.home_yaw!r}")
        if not np.isfinite(self.t_sim) or self.t_sim < 0:
            raise ValueError(f"VehicleSnapshot.t_sim must be finite and >= 0 s, got {self.t_sim}")


def euler_to_quaternion(euler: np.ndarray) -> np.ndarray:
    """(w, x, y, z) body→NED of ZYX Euler angles (φ, θ, ψ) [rad], R = Rz(ψ)·Ry(θ)·Rx(φ)."""
    half = 0.5 * np.asarray(euler, dtype=float)
    cr, cp, cy = np.cos(half)
    sr, sp, sy = np.sin(half)
    return np.array([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ])


def snapshot_from_state(sysid: int, state: VehicleState, **fields: object) -> VehicleSnapshot:
    """A snapshot from the controller's :class:`~quadcosim.controller.laws.types.VehicleState`.

    ``fields`` are the other :class:`VehicleSnapshot` attributes (armed, modes, rotor speeds …);
    the quaternion follows from the Euler angles unless given.
    """
    fields.setdefault("quaternion", euler_to_quaternion(state.euler))
    return VehicleSnapshot(sysid=sysid, t_sim=state.t, position=state.position, velocity=state.velocity,
                           euler=state.euler, rates=state.rates, **fields)


@dataclass(frozen=True, slots=True)
class Outcome:
    """Answer of the process to a command: a ``MAV_RESULT`` and, when refused, why."""

    result: int = mavlink.MAV_RESULT_ACCEPTED
    reason: str = ""

    @property
    def accepted(self) -> bool:
        return self.result in (mavlink.MAV_RESULT_ACCEPTED, mavlink.MAV_RESULT_IN_PROGRESS)

    @classmethod
    def ok(cls) -> "Outcome":
        return cls(mavlink.MAV_RESULT_ACCEPTED)

    @classmethod
    def denied(cls, reason: str) -> "Outcome":
        """Refused in the vehicle's present state or for invalid parameters."""
        return cls(mavlink.MAV_RESULT_DENIED, reason)

    @classmethod
    def temporarily_rejected(cls, reason: str) -> "Outcome":
        """Refused now, may succeed later (e.g. not yet ready)."""
        return cls(mavlink.MAV_RESULT_TEMPORARILY_REJECTED, reason)

    @classmethod
    def unsupported(cls, reason: str) -> "Outcome":
        return cls(mavlink.MAV_RESULT_UNSUPPORTED, reason)

    @classmethod
    def failed(cls, reason: str) -> "Outcome":
        return cls(mavlink.MAV_RESULT_FAILED, reason)

    @classmethod
    def cancelled(cls, reason: str) -> "Outcome":
        """Nothing to do (PX4's answer to a landing sequence that the mission does not have)."""
        return cls(MAV_RESULT_CANCELLED, reason)


@dataclass(frozen=True, slots=True)
class OffboardSetpoint:
    """One offboard set-point in local NED; a part left as None is not commanded.

    Attributes
    ----------
    position : NED [m]
    velocity : NED [m/s] (feed-forward when a position is given)
    acceleration : NED [m/s²]
    yaw : heading ψ [rad]
    yaw_rate : ψ̇ [rad/s]
    """

    position: np.ndarray | None = None
    velocity: np.ndarray | None = None
    acceleration: np.ndarray | None = None
    yaw: float | None = None
    yaw_rate: float | None = None


@dataclass(frozen=True, slots=True)
class ManualInput:
    """Normalised joystick input from ``MANUAL_CONTROL`` (PX4's axes).

    Attributes
    ----------
    pitch : forward stick, −1 (back) .. +1 (forward)
    roll : right stick, −1 (left) .. +1 (right)
    throttle : 0 (down) .. 1 (up); 0.5 holds altitude in position-style modes
    yaw : −1 (counter-clockwise) .. +1 (clockwise)
    buttons : button bit field
    """

    pitch: float
    roll: float
    throttle: float
    yaw: float
    buttons: int = 0


class MissionCommand(IntEnum):
    """Mission item commands the vehicle flies (``MAV_CMD`` ids)."""

    WAYPOINT = mavlink.MAV_CMD_NAV_WAYPOINT
    LOITER_TIME = mavlink.MAV_CMD_NAV_LOITER_TIME
    RETURN_TO_LAUNCH = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
    LAND = mavlink.MAV_CMD_NAV_LAND
    TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
    DELAY = mavlink.MAV_CMD_NAV_DELAY
    CHANGE_SPEED = mavlink.MAV_CMD_DO_CHANGE_SPEED
    LAND_START = mavlink.MAV_CMD_DO_LAND_START


@dataclass(frozen=True, slots=True)
class MissionItem:
    """One item of the leader's path, in the project's terms.

    Attributes
    ----------
    seq : index in the mission
    command : :class:`MissionCommand`
    position : NED [m] of the item (NaN components where the item gives none, e.g. RTL)
    hold_time : time to stay at the item [s] (waypoint param1, loiter time, delay)
    acceptance_radius : radius within which the item counts as reached [m] (0 = vehicle default)
    yaw : heading at the item [rad], NaN to keep the vehicle's choice
    speed : for CHANGE_SPEED, the new ground speed [m/s]; NaN otherwise
    autocontinue : go on to the next item when reached
    """

    seq: int
    command: MissionCommand
    position: np.ndarray
    hold_time: float = 0.0
    acceptance_radius: float = 0.0
    yaw: float = float("nan")
    speed: float = float("nan")
    autocontinue: bool = True


class VehicleCommands(Protocol):
    """What a ground station may ask of a vehicle; implemented by the controller process.

    Every method returns at once (it may start something that takes time, e.g. a take-off)
    and reports with an :class:`Outcome`. The process applies the request at its next
    control step; modes and arming show in later snapshots.
    """

    def arm(self, force: bool) -> Outcome:
        """Arm the motors (``force``: skip the pre-arm checks)."""
        ...

    def disarm(self, force: bool) -> Outcome:
        """Disarm (``force``: also in flight)."""
        ...

    def takeoff(self, altitude: float) -> Outcome:
        """Climb to ``altitude`` [m] above home (positive up) and hold there."""
        ...

    def land(self) -> Outcome:
        """Land where the vehicle is."""
        ...

    def return_to_launch(self) -> Outcome:
        """Return to ``home_ned`` and land, as PX4's RTL (``RTL_*`` parameters; see :mod:`.rtl`)."""
        ...

    def set_mode(self, main: int, sub: int) -> Outcome:
        """Switch to PX4 mode (main, sub); see :mod:`.px4_modes`.

        AUTO.LAND, AUTO.RTL and AUTO.TAKEOFF never arrive here: the link calls
        :meth:`land`, :meth:`return_to_launch` and :meth:`takeoff` for them. OFFBOARD arrives
        only while a set-point stream is present.
        """
        ...

    def reposition(self, position: np.ndarray, yaw: float | None, speed: float) -> Outcome:
        """Fly to ``position`` NED [m] and hold there (AUTO.LOITER); a NaN component keeps the present one.

        ``yaw`` [rad] or None to keep the heading; ``speed`` ground speed [m/s], NaN to keep it.
        """
        ...

    def formation_start(self) -> Outcome:
        """Start (or resume) the team's formation flight along the leader's path."""
        ...

    def formation_stop(self) -> Outcome:
        """Stop the formation: every vehicle holds where it is."""
        ...

    def formation_shape(self, shape: int, spacing: float) -> Outcome:
        """Change the formation to ``shape`` (0 triangle, 1 line) with ``spacing`` [m] (NaN: keep)."""
        ...

    def offboard_setpoint(self, setpoint: OffboardSetpoint) -> Outcome:
        """A new offboard set-point for the leader (followers keep the formation)."""
        ...

    def manual_input(self, manual: ManualInput | None) -> Outcome:
        """A joystick sample for the leader; None when the stream is lost (centre the sticks)."""
        ...

    def mission_set(self, items: list[MissionItem]) -> Outcome:
        """Replace the leader's mission (the path) by ``items`` (never empty: see :meth:`mission_clear`)."""
        ...

    def mission_clear(self) -> Outcome:
        """Forget the leader's mission."""
        ...

    def mission_set_current(self, seq: int) -> Outcome:
        """Fly mission item ``seq`` next."""
        ...

    def land_start(self) -> Outcome:
        """Fly the mission's landing sequence: from its ``DO_LAND_START`` item on (AUTO.MISSION).

        CANCELLED when the mission has none (PX4's answer to ``MAV_CMD_DO_LAND_START``).
        """
        ...

    def change_speed(self, speed: float) -> Outcome:
        """Fly automatic modes at ground speed ``speed`` [m/s]; NaN: back to ``MPC_XY_CRUISE``."""
        ...

    def set_home(self, position: np.ndarray | None) -> Outcome:
        """Move home to ``position`` NED [m], or to where the vehicle is when None."""
        ...
