"""Offboard set-points and manual control from the wire, and their loss-of-stream failsafes.

``SET_POSITION_TARGET_LOCAL_NED`` / ``SET_POSITION_TARGET_GLOBAL_INT`` become an
:class:`OffboardSetpoint` in local NED; ``MANUAL_CONTROL`` becomes a :class:`ManualInput`.
Both failsafes run on the wall clock (a ground station streams in real time whatever the
simulation speed), as PX4 does:

- offboard: in OFFBOARD mode, no accepted set-point for ``loss_timeout`` (PX4's
  ``COM_OF_LOSS_T``) → hold (AUTO.LOITER); still holding ``land_delay`` later → land;
- manual control: no sample for ``loss_timeout`` (PX4's ``COM_RC_LOSS_T``) after a stream →
  the process is told the stream is lost (None), once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation.geodesy import geodetic_to_ned
from quadcosim.controller.groundstation.px4_modes import AutoSubMode, MainMode
from quadcosim.controller.groundstation.vehicle_api import ManualInput, OffboardSetpoint

POS_BITS = 0x7
VEL_BITS = 0x38
ACC_BITS = 0x1C0
FORCE_BIT = 0x200
YAW_BIT = 0x400
YAW_RATE_BIT = 0x800


class SetpointError(ValueError):
    """A set-point the vehicle refuses; the message says why."""


def _group(mask: int, bits: int, values: tuple[float, ...], what: str) -> np.ndarray | None:
    ignored = mask & bits
    if ignored == bits:
        return None
    if ignored:
        raise SetpointError(f"set-point {what}: give all three components or none (type_mask 0x{mask:x})")
    vec = np.array(values, dtype=float)
    if not np.all(np.isfinite(vec)):
        raise SetpointError(f"set-point {what} is not finite: {vec}")
    return vec


def _scalar(mask: int, bit: int, value: float, what: str) -> float | None:
    if mask & bit:
        return None
    if not math.isfinite(value):
        raise SetpointError(f"set-point {what} is not finite: {value}")
    return float(value)


def _common(msg: Any, position: np.ndarray | None, yaw_now: float, body: bool) -> OffboardSetpoint:
    mask = msg.type_mask
    velocity = _group(mask, VEL_BITS, (msg.vx, msg.vy, msg.vz), "velocity")
    acceleration = _group(mask, ACC_BITS, (msg.afx, msg.afy, msg.afz), "acceleration")
    if acceleration is not None and mask & FORCE_BIT:
        raise SetpointError("force set-points are not supported (clear type_mask bit 0x200)")
    if body:
        # MAV_FRAME_BODY_NED: position as LOCAL_NED, velocity/acceleration in the heading frame.
        c, s = math.cos(yaw_now), math.sin(yaw_now)
        rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        velocity = None if velocity is None else rot @ velocity
        acceleration = None if acceleration is None else rot @ acceleration
    yaw = _scalar(mask, YAW_BIT, msg.yaw, "yaw")
    yaw_rate = _scalar(mask, YAW_RATE_BIT, msg.yaw_rate, "yaw rate")
    if position is None and velocity is None and acceleration is None and yaw is None and yaw_rate is None:
        raise SetpointError(f"set-point commands nothing (type_mask 0x{mask:x})")
    return OffboardSetpoint(position, velocity, acceleration, yaw, yaw_rate)


def setpoint_from_local(msg: Any, yaw_now: float = 0.0) -> OffboardSetpoint:
    """Set-point of a ``SET_POSITION_TARGET_LOCAL_NED`` (frames LOCAL_NED and BODY_NED).

    Parameters
    ----------
    yaw_now : the vehicle's heading [rad], for BODY_NED velocities

    Raises
    ------
    SetpointError
        For another frame, a partial vector, a non-finite value or an empty set-point.
    """
    if msg.coordinate_frame not in (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED):
        raise SetpointError(f"set-point frame {msg.coordinate_frame} not supported: use LOCAL_NED (1) or BODY_NED (8)")
    position = _group(msg.type_mask, POS_BITS, (msg.x, msg.y, msg.z), "position")
    return _common(msg, position, yaw_now, msg.coordinate_frame == mavlink.MAV_FRAME_BODY_NED)


def setpoint_from_global(msg: Any, origin: tuple[float, float, float], home_alt: float) -> OffboardSetpoint:
    """Set-point of a ``SET_POSITION_TARGET_GLOBAL_INT``, converted to local NED about ``origin``.

    Parameters
    ----------
    origin : (lat [deg], lon [deg], alt AMSL [m]) of the local NED origin
    home_alt : home altitude AMSL [m], datum of the relative-altitude frame

    Raises
    ------
    SetpointError
        For a terrain frame, a partial vector, a non-finite value or an empty set-point.
    """
    frames = {
        mavlink.MAV_FRAME_GLOBAL: 0.0, mavlink.MAV_FRAME_GLOBAL_INT: 0.0,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: home_alt, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: home_alt,
    }
    if msg.coordinate_frame not in frames:
        raise SetpointError(
            f"set-point frame {msg.coordinate_frame} not supported: use GLOBAL_INT (5) or GLOBAL_RELATIVE_ALT_INT (6)")
    position = _group(msg.type_mask, POS_BITS, (msg.lat_int, msg.lon_int, msg.alt), "position")
    if position is not None:
        position = geodetic_to_ned(position[0] * 1e-7, position[1] * 1e-7,
                                   position[2] + frames[msg.coordinate_frame], origin)
    return _common(msg, position, 0.0, False)


def manual_from_message(msg: Any) -> tuple[ManualInput, bool]:
    """Normalised joystick input of a ``MANUAL_CONTROL``, and whether any axis was clamped.

    x, y, r in [−1000, 1000] → pitch, roll, yaw in [−1, 1]; z in [0, 1000] → throttle [0, 1]
    (PX4's convention); an axis at INT16_MAX ("invalid") is centred.
    """
    clamped = False

    def axis(value: int, low: float, neutral: float) -> float:
        nonlocal clamped
        if value == 32767:
            return neutral
        v = value / 1000.0
        if not low <= v <= 1.0:
            clamped = True
        return min(max(v, low), 1.0)

    manual = ManualInput(pitch=axis(msg.x, -1.0, 0.0), roll=axis(msg.y, -1.0, 0.0), throttle=axis(msg.z, 0.0, 0.5),
                         yaw=axis(msg.r, -1.0, 0.0), buttons=int(msg.buttons))
    return manual, clamped


@dataclass
class OffboardFailsafe:
    """Loss-of-stream watch of the offboard set-points (wall clock, seconds)."""

    loss_timeout: float = 1.0
    land_delay: float = 5.0
    last_setpoint: float = -math.inf
    holding_since: float | None = None
    landed: bool = False

    def on_setpoint(self, now: float) -> None:
        self.last_setpoint = now

    def stream_ok(self, now: float) -> bool:
        """A set-point arrived within the loss timeout (PX4 needs this before OFFBOARD)."""
        return now - self.last_setpoint <= self.loss_timeout

    def check(self, now: float, main_mode: int, sub_mode: int) -> str | None:
        """The action due now: "hold", "land" or None."""
        in_offboard = main_mode == MainMode.OFFBOARD
        loitering = main_mode == MainMode.AUTO and sub_mode == AutoSubMode.LOITER
        if self.holding_since is None:
            if in_offboard and not self.stream_ok(now):
                self.holding_since, self.landed = now, False
                return "hold"
            return None
        if in_offboard and self.last_setpoint > self.holding_since:
            self.holding_since = None  # offboard engaged again with a fresh stream
            return None
        if not (in_offboard or loitering):
            self.holding_since = None  # someone chose another mode; the failsafe is over
            return None
        if loitering and not self.landed and now - self.holding_since >= self.land_delay:
            self.landed = True
            return "land"
        return None


@dataclass
class ManualWatch:
    """Loss-of-stream watch of ``MANUAL_CONTROL`` (wall clock, seconds)."""

    loss_timeout: float = 0.5
    last: float | None = None

    def on_sample(self, now: float) -> None:
        self.last = now

    def lost(self, now: float) -> bool:
        """True once when an active stream has gone quiet."""
        if self.last is not None and now - self.last > self.loss_timeout:
            self.last = None
            return True
        return False
