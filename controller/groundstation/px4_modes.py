"""PX4's flight modes and their encoding in ``HEARTBEAT.custom_mode``.

QGroundControl and MAVSDK show and set modes of a PX4 vehicle (``HEARTBEAT.autopilot ==
MAV_AUTOPILOT_PX4``) through PX4's own encoding of the 32-bit ``custom_mode`` field
(PX4-Autopilot ``src/modules/commander/px4_custom_mode.h``)::

    bits  0..15   reserved, 0
    bits 16..23   main mode   (MANUAL 1, ALTCTL 2, POSCTL 3, AUTO 4, ACRO 5, OFFBOARD 6,
                               STABILIZED 7)
    bits 24..31   sub mode    (only for AUTO: READY 1, TAKEOFF 2, LOITER 3, MISSION 4,
                               RTL 5, LAND 6, FOLLOW_TARGET 8, PRECLAND 9)

``MAV_CMD_DO_SET_MODE`` carries the same pair: param1 = base mode with
``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED`` set, param2 = main mode, param3 = sub mode.
"""

from __future__ import annotations

from enum import IntEnum

from pymavlink.dialects.v20 import common as mavlink


class MainMode(IntEnum):
    """PX4 main modes (``PX4_CUSTOM_MAIN_MODE_*``)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7


class AutoSubMode(IntEnum):
    """PX4 sub modes of AUTO (``PX4_CUSTOM_SUB_MODE_AUTO_*``)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6
    FOLLOW_TARGET = 8
    PRECLAND = 9


def encode_custom_mode(main: int, sub: int = 0) -> int:
    """Pack a PX4 (main, sub) mode into ``HEARTBEAT.custom_mode``.

    Raises
    ------
    ValueError
        If ``main`` or ``sub`` does not fit a byte.
    """
    if not (0 <= int(main) <= 255 and 0 <= int(sub) <= 255):
        raise ValueError(f"PX4 mode (main={main}, sub={sub}): each must be in 0..255")
    return (int(main) << 16) | (int(sub) << 24)


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """Unpack ``HEARTBEAT.custom_mode`` into PX4's (main, sub) mode."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def base_mode_flags(main: int, armed: bool) -> int:
    """``HEARTBEAT.base_mode`` as PX4 fills it for a multicopter in mode ``main``.

    Always ``MAV_MODE_FLAG_CUSTOM_MODE_ENABLED``; ``SAFETY_ARMED`` when armed; the
    manual-input / stabilize / guided / auto flags that PX4 derives from the mode.
    """
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if main in (MainMode.MANUAL, MainMode.ACRO):
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    elif main in (MainMode.ALTCTL, MainMode.POSCTL, MainMode.STABILIZED):
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    elif main in (MainMode.AUTO, MainMode.OFFBOARD):
        flags |= (
            mavlink.MAV_MODE_FLAG_AUTO_ENABLED
            | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
            | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        )
    return flags


def mode_name(main: int, sub: int = 0) -> str:
    """A readable name such as ``"AUTO.MISSION"`` or ``"OFFBOARD"`` (unknown values as numbers)."""
    try:
        main_name = MainMode(main).name
    except ValueError:
        return f"MODE({main},{sub})"
    if main == MainMode.AUTO:
        try:
            return f"AUTO.{AutoSubMode(sub).name}"
        except ValueError:
            return f"AUTO({sub})"
    return main_name
