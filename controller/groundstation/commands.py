"""``COMMAND_LONG`` / ``COMMAND_INT`` handling: every command gets an :class:`Outcome`.

Commands understood (``MAV_CMD`` ids of the common dialect; formation commands use the
dialect's user-defined ids ``MAV_CMD_USER_1..3``, which need no position fields):

=====================================  ================================================
command                                parameters
=====================================  ================================================
COMPONENT_ARM_DISARM (400)             p1 1 arm / 0 disarm; p2 21196 force
NAV_TAKEOFF (22)                       p7 altitude AMSL [m] (COMMAND_INT: z in its frame);
                                       NaN or below home + ``MIS_TAKEOFF_ALT`` → that
                                       parameter above home (as PX4)
NAV_LAND (21), NAV_RETURN_TO_LAUNCH    —
DO_SET_MODE (176)                      p1 base mode with CUSTOM_MODE_ENABLED, p2 PX4 main
                                       mode, p3 PX4 sub mode (see px4_modes); AUTO.LAND,
                                       AUTO.RTL, AUTO.TAKEOFF go to land / RTL / takeoff
MISSION_START (300)                    p1 first item (optional)
DO_LAND_START (189)                    fly the mission from its DO_LAND_START item (AUTO.MISSION);
                                       CANCELLED when it has none (PX4)
DO_CHANGE_SPEED (178)                  p2 ground speed [m/s] of automatic flight; <= 0
                                       back to MPC_XY_CRUISE (PX4 does not tell p1's speed
                                       types apart for a multicopter, neither does this)
DO_SET_HOME (179)                      p1 1: home here; 0: p5/p6 (x/y) latitude and
                                       longitude, p7 (z) altitude AMSL (above home in
                                       GLOBAL_RELATIVE_ALT frames)
DO_SET_MISSION_CURRENT (224)           p1 item index
DO_REPOSITION (192)                    p1 ground speed [m/s] (−1 or NaN: keep), p2 flags
                                       (RELATIVE_YAW: p4 from the present heading), p4 yaw
                                       [rad] (NaN keep; radians as PX4 reads it and MAVSDK's
                                       goto_location sends it), p5/p6 (COMMAND_INT x/y) latitude and
                                       longitude, p7 (z) altitude: AMSL, or above home in
                                       GLOBAL_RELATIVE_ALT frames; a NaN (COMMAND_INT:
                                       INT32_MAX) field keeps the present value, as PX4.
                                       The vehicle holds (AUTO.LOITER) at the new position
                                       whatever p2's CHANGE_MODE flag says: the hold is
                                       where PX4 flies a reposition too
SET_MESSAGE_INTERVAL (511)             p1 message id, p2 interval [µs] (−1 off, 0 default)
GET_MESSAGE_INTERVAL (510)             p1 message id → MESSAGE_INTERVAL
REQUEST_MESSAGE (512)                  p1 message id → that message once
REQUEST_AUTOPILOT_CAPABILITIES (520)   → AUTOPILOT_VERSION
GET_HOME_POSITION (410)                → HOME_POSITION
USER_1 (31010) formation start         —
USER_2 (31011) formation stop          —
USER_3 (31012) formation shape         p1 shape (0 triangle, 1 line), p2 spacing [m] (NaN keep)
=====================================  ================================================

Anything else is answered ``MAV_RESULT_UNSUPPORTED``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation.geodesy import geodetic_to_ned
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.vehicle_api import Outcome, VehicleCommands

CMD_FORMATION_START = mavlink.MAV_CMD_USER_1
CMD_FORMATION_STOP = mavlink.MAV_CMD_USER_2
CMD_FORMATION_SHAPE = mavlink.MAV_CMD_USER_3
FORMATION_SHAPES = {0: "triangle", 1: "line"}
FORCE_MAGIC = 21196
#: COMMAND_INT's x / y value for "not given" (the MAVLink spec's INT32_MAX).
INT_UNSET = 2**31 - 1
GLOBAL_CMD_FRAMES = (mavlink.MAV_FRAME_GLOBAL_INT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                     mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT)
RELATIVE_CMD_FRAMES = (mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)


@dataclass(frozen=True, slots=True)
class CommandRequest:
    """A command from either message, normalised.

    Attributes
    ----------
    command : MAV_CMD id
    params : p1..p7 as floats (COMMAND_INT's x, y scaled from degE7 to degrees for global frames)
    frame : MAV_FRAME of COMMAND_INT, None for COMMAND_LONG; x or y of INT32_MAX becomes NaN
    """

    command: int
    params: tuple[float, float, float, float, float, float, float]
    frame: int | None = None

    @classmethod
    def from_message(cls, msg: Any) -> "CommandRequest":
        if msg.get_type() == "COMMAND_INT":
            scale = 1e-7 if msg.frame in GLOBAL_CMD_FRAMES else 1.0
            x = math.nan if msg.x == INT_UNSET else msg.x * scale
            y = math.nan if msg.y == INT_UNSET else msg.y * scale
            return cls(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4, x, y, msg.z), msg.frame)
        return cls(msg.command, (msg.param1, msg.param2, msg.param3, msg.param4,
                                 msg.param5, msg.param6, msg.param7))


class LinkServices(Protocol):
    """What command handling needs from the link itself."""

    def home_altitude(self) -> float:
        """Home altitude AMSL [m]."""
        ...

    def origin(self) -> tuple[float, float, float]:
        """(lat [deg], lon [deg], alt AMSL [m]) of the local NED origin."""
        ...

    def heading(self) -> float:
        """The vehicle's present heading ψ [rad]."""
        ...

    def takeoff_altitude(self) -> float:
        """Default take-off altitude above home [m] (``MIS_TAKEOFF_ALT``)."""
        ...

    def offboard_stream_ok(self) -> bool:
        """A set-point stream is present (needed to enter OFFBOARD)."""
        ...

    def notify(self, text: str) -> None:
        """Tell the user something about an accepted command (STATUSTEXT, INFO)."""
        ...

    def set_message_interval(self, msg_id: int, interval_us: float) -> Outcome:
        ...

    def send_message_interval(self, msg_id: int) -> Outcome:
        ...

    def request_message(self, msg_id: int, param2: float) -> Outcome:
        ...


def _flag(value: float, name: str) -> bool:
    if value not in (0.0, 1.0):
        raise ValueError(f"{name} must be 0 or 1, got {value}")
    return value == 1.0


def _index(value: float, name: str) -> int:
    if not math.isfinite(value) or value < 0 or value != int(value):
        raise ValueError(f"{name} must be a whole number >= 0, got {value}")
    return int(value)


def _arm(req: CommandRequest, v: VehicleCommands, link: LinkServices) -> Outcome:
    arm = _flag(req.params[0], "arm (param1)")
    force = req.params[1] == FORCE_MAGIC
    return v.arm(force) if arm else v.disarm(force)


def _takeoff(req: CommandRequest, v: VehicleCommands, link: LinkServices) -> Outcome:
    alt = req.params[6]
    if not math.isfinite(alt):
        return v.takeoff(link.takeoff_altitude())
    above_home = alt if req.frame in RELATIVE_CMD_FRAMES else alt - link.home_altitude()
    minimum = link.takeoff_altitude()
    if above_home < minimum:
        # As PX4: a target below home + MIS_TAKEOFF_ALT (e.g. a relative altitude sent where
        # PX4 wants AMSL) climbs to MIS_TAKEOFF_ALT instead, and says so.
        link.notify(f"takeoff to {above_home:.1f} m above home is below MIS_TAKEOFF_ALT: using {minimum:.1f} m")
        above_home = minimum
    return v.takeoff(above_home)


def _set_mode(req: CommandRequest, v: VehicleCommands, link: LinkServices) -> Outcome:
    base, main, sub = req.params[0], req.params[1], req.params[2]
    if not math.isfinite(base) or not int(base) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return Outcome.denied("set mode: set base mode flag CUSTOM_MODE_ENABLED (1) and a PX4 main/sub mode")
    main_i = _index(main, "main mode (param2)")
    sub_i = _index(sub, "sub mode (param3)") if math.isfinite(sub) else 0
    if main_i not in MainMode.__members__.values():
        return Outcome.denied(f"set mode: unknown PX4 main mode {main_i}")
    if main_i == MainMode.AUTO and sub_i not in AutoSubMode.__members__.values():
        return Outcome.denied(f"set mode: unknown PX4 AUTO sub mode {sub_i}")
    if main_i == MainMode.OFFBOARD and not link.offboard_stream_ok():
        return Outcome.temporarily_rejected("offboard: no set-point stream; send set-points first")
    # QGroundControl takes off, lands and returns by mode: route them to the one command each.
    if main_i == MainMode.AUTO and sub_i == AutoSubMode.LAND:
        return v.land()
    if main_i == MainMode.AUTO and sub_i == AutoSubMode.RTL:
        return v.return_to_launch()
    if main_i == MainMode.AUTO and sub_i == AutoSubMode.TAKEOFF:
        return v.takeoff(link.takeoff_altitude())
    return v.set_mode(main_i, sub_i)


def _mission_start(req: CommandRequest, v: VehicleCommands, link: LinkServices) -> Outcome:
    first = req.params[0]
    if math.isfinite(first) and first > 0:
        outcome = v.mission_set_current(_index(first, "first item (param1)"))
        if not outcome.accepted:
            return outcome
    return v.set_mode(MainMode.AUTO, AutoSubMode.MISSION)


def _reposition(req: CommandRequest, v: VehicleCommands, link: LinkServices) -> Outcome:
    if req.frame is not None and req.frame not in GLOBAL_CMD_FRAMES:
        return Outcome.denied(f"reposition: frame {req.frame} unsupported; use GLOBAL_INT or GLOBAL_RELATIVE_ALT_INT")
    speed, yaw_rad, lat, lon, alt = req.params[0], req.params[3], req.params[4], req.params[5], req.params[6]
    origin = link.origin()
    target = [math.nan, math.nan, math.nan]
    if math.isfinite(lat) and math.isfinite(lon):  # PX4 moves horizontally only with both
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return Outcome.denied(f"reposition: latitude {lat} / longitude {lon} deg out of range")
        target[0], target[1], _ = geodetic_to_ned(lat, lon, origin[2], origin)
    if math.isfinite(alt):
        amsl = alt + link.home_altitude() if req.frame in RELATIVE_CMD_FRAMES else alt
        target[2] = origin[2] - amsl
    flags = int(req.params[1]) if math.isfinite(req.params[1]) and req.params[1] >= 0 else 0
    yaw = None
    if math.isfinite(yaw_rad):
        yaw = yaw_rad + (link.heading() if flags & mavlink.MAV_DO_REPOSITION_FLAGS_RELATIVE_YAW else 0.0)
        yaw = math.remainder(yaw, math.tau)
    return v.reposition(np.array(target), yaw, speed if math.isfinite(speed) and speed > 0 else math.nan)


def _change_speed(req: CommandRequest, v: VehicleCommands, link: LinkServices) -> Outcome:
    speed = req.params[1]
    return v.change_speed(float(speed) if math.isfinite(speed) and speed > 0 else math.nan)


def _set_home(req: CommandRequest, v: VehicleCommands, link: LinkServices) -> Outcome:
    if req.params[0] == 1.0:
        return v.set_home(None)
    if req.frame is not None and req.frame not in GLOBAL_CMD_FRAMES:
        return Outcome.denied(f"set home: frame {req.frame} unsupported; use GLOBAL_INT")
    lat, lon, alt = req.params[4], req.params[5], req.params[6]
    if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)):
        return Outcome.denied("set home: give latitude, longitude and altitude (or param1 = 1: here)")
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        return Outcome.denied(f"set home: latitude {lat} / longitude {lon} deg out of range")
    amsl = alt + link.home_altitude() if req.frame in RELATIVE_CMD_FRAMES else alt
    return v.set_home(geodetic_to_ned(lat, lon, amsl, link.origin()))


def _shape(req: CommandRequest, v: VehicleCommands, link: LinkServices) -> Outcome:
    shape = _index(req.params[0], "formation shape (param1)")
    if shape not in FORMATION_SHAPES:
        return Outcome.denied(f"formation shape {shape} unknown: 0 triangle, 1 line")
    spacing = req.params[1]
    if math.isfinite(spacing) and spacing <= 0:
        return Outcome.denied(f"formation spacing {spacing} m: must be > 0 (NaN keeps it)")
    return v.formation_shape(shape, spacing if math.isfinite(spacing) else math.nan)


def _msg_id(value: float) -> int:
    return _index(value, "message id (param1)")


Handler = Callable[[CommandRequest, VehicleCommands, LinkServices], Outcome]

HANDLERS: dict[int, Handler] = {
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: _arm,
    mavlink.MAV_CMD_NAV_TAKEOFF: _takeoff,
    mavlink.MAV_CMD_NAV_LAND: lambda r, v, link: v.land(),
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: lambda r, v, link: v.return_to_launch(),
    mavlink.MAV_CMD_DO_SET_MODE: _set_mode,
    mavlink.MAV_CMD_MISSION_START: _mission_start,
    mavlink.MAV_CMD_DO_LAND_START: lambda r, v, link: v.land_start(),
    mavlink.MAV_CMD_DO_CHANGE_SPEED: _change_speed,
    mavlink.MAV_CMD_DO_SET_HOME: _set_home,
    mavlink.MAV_CMD_DO_REPOSITION: _reposition,
    mavlink.MAV_CMD_DO_SET_MISSION_CURRENT: lambda r, v, link: v.mission_set_current(_index(r.params[0], "item (param1)")),
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: lambda r, v, link: link.set_message_interval(_msg_id(r.params[0]), r.params[1]),
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: lambda r, v, link: link.send_message_interval(_msg_id(r.params[0])),
    mavlink.MAV_CMD_REQUEST_MESSAGE: lambda r, v, link: link.request_message(_msg_id(r.params[0]), r.params[1]),
    mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
        lambda r, v, link: link.request_message(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0.0),
    mavlink.MAV_CMD_GET_HOME_POSITION:
        lambda r, v, link: link.request_message(mavlink.MAVLINK_MSG_ID_HOME_POSITION, 0.0),
    CMD_FORMATION_START: lambda r, v, link: v.formation_start(),
    CMD_FORMATION_STOP: lambda r, v, link: v.formation_stop(),
    CMD_FORMATION_SHAPE: _shape,
}


def dispatch(req: CommandRequest, vehicle: VehicleCommands, link: LinkServices) -> Outcome:
    """Run one command; invalid parameters become DENIED with the reason, never an exception."""
    handler = HANDLERS.get(req.command)
    if handler is None:
        return Outcome.unsupported(f"command {req.command} is not supported")
    try:
        return handler(req, vehicle, link)
    except ValueError as exc:
        return Outcome.denied(f"command {req.command}: {exc}")
