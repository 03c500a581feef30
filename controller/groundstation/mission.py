"""The MAVLink mission protocol on the vehicle side: upload, download, clear, current, reached.

One mission (``MAV_MISSION_TYPE_MISSION``) is the leader's path. Geofences
(``MAV_MISSION_TYPE_FENCE``) and rally points (``MAV_MISSION_TYPE_RALLY``) are stored and
returned as PX4 does, so a ground station's plan survives a round trip. The geofence is
enforced by the link (:mod:`.geofence`: inclusion and exclusion polygons and circles, acted on
by ``GF_ACTION``); a fence upload whose polygons do not add up is refused with
``MAV_MISSION_INVALID``. Rally points are stored, not flown: a return goes home (the link says
so in a STATUSTEXT after each such upload). Fence and rally items are checked for a command of
their type (fence: ``MAV_CMD_NAV_FENCE_*`` 5000–5004, rally: ``MAV_CMD_NAV_RALLY_POINT`` 5100)
with finite coordinates.

Items are kept as received (the fields of ``MISSION_ITEM_INT``) so that a download returns
exactly what was uploaded; the process gets them converted to :class:`MissionItem` in local
NED. PX4 style: item 0 is the first item of the path, home is not part of the mission.
``DO_LAND_START`` marks where the mission's landing sequence begins (``MAV_CMD_DO_LAND_START``
jumps there); its coordinates are not flown.

Upload follows the protocol's sequence: ``MISSION_COUNT`` from the ground station, then the
vehicle asks for every item with ``MISSION_REQUEST_INT`` (re-asking on a wall-clock timeout),
and ends with ``MISSION_ACK``. Float ``MISSION_ITEM`` / ``MISSION_REQUEST`` (deprecated) are
accepted too.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from quadcosim.controller.groundstation.geodesy import DEFAULT_ORIGIN, geodetic_to_ned
from quadcosim.controller.groundstation.geofence import parse_fence
from quadcosim.controller.groundstation.vehicle_api import MissionCommand, MissionItem, Outcome

log = logging.getLogger(__name__)

MAX_ITEMS = 1000
#: Wall-clock time to wait for an item before asking again [s], and how often to ask.
ITEM_TIMEOUT = 0.5
ITEM_RETRIES = 5

GLOBAL_FRAMES = {
    mavlink.MAV_FRAME_GLOBAL: False,
    mavlink.MAV_FRAME_GLOBAL_INT: False,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: True,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: True,
}
LOCAL_FRAMES = {mavlink.MAV_FRAME_LOCAL_NED}
NO_POSITION_FRAMES = {mavlink.MAV_FRAME_MISSION}
MISSION, FENCE, RALLY = mavlink.MAV_MISSION_TYPE_MISSION, mavlink.MAV_MISSION_TYPE_FENCE, mavlink.MAV_MISSION_TYPE_RALLY
#: Commands allowed in each stored-only mission type.
STORED_COMMANDS = {
    FENCE: {mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT, mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
            mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION, mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
            mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION},
    RALLY: {mavlink.MAV_CMD_NAV_RALLY_POINT},
}
TYPE_NAMES = {MISSION: "mission", FENCE: "geofence", RALLY: "rally points"}


@dataclass(frozen=True, slots=True)
class RawItem:
    """One stored item, as ``MISSION_ITEM_INT`` carries it (x, y: degE7 or metres·1e4)."""

    seq: int
    frame: int
    command: int
    current: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_message(cls, msg: Any) -> "RawItem":
        """From ``MISSION_ITEM_INT`` or (float) ``MISSION_ITEM``, scaling x and y to the INT form."""
        x, y = msg.x, msg.y
        if msg.get_type() == "MISSION_ITEM":
            scale = 1e7 if msg.frame in GLOBAL_FRAMES else 1e4
            x, y = int(round(x * scale)), int(round(y * scale))
        return cls(msg.seq, msg.frame, msg.command, msg.current, msg.autocontinue,
                   msg.param1, msg.param2, msg.param3, msg.param4, int(x), int(y), float(msg.z))

    def to_int_message(self, target: tuple[int, int], mission_type: int = MISSION
                       ) -> mavlink.MAVLink_mission_item_int_message:  # fmt: skip
        return mavlink.MAVLink_mission_item_int_message(
            *target, self.seq, self.frame, self.command, self.current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z, mission_type)

    def to_float_message(self, target: tuple[int, int], mission_type: int = MISSION
                         ) -> mavlink.MAVLink_mission_item_message:  # fmt: skip
        scale = 1e7 if self.frame in GLOBAL_FRAMES else 1e4
        return mavlink.MAVLink_mission_item_message(
            *target, self.seq, self.frame, self.command, self.current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, self.x / scale, self.y / scale, self.z,
            mission_type)


class ItemError(ValueError):
    """An item the vehicle cannot fly; ``code`` is the ``MAV_MISSION_RESULT`` to answer."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


def _nan_if(value: float, default: float) -> float:
    return default if not math.isfinite(value) else value


def to_mission_item(raw: RawItem, origin: tuple[float, float, float], home_alt: float) -> MissionItem:
    """Convert a stored item to the project's :class:`MissionItem` (local NED, SI).

    Parameters
    ----------
    origin : (lat [deg], lon [deg], alt AMSL [m]) of the local NED origin
    home_alt : home altitude AMSL [m], the datum of relative-altitude frames

    Raises
    ------
    ItemError
        For a command or frame the vehicle does not fly, or a non-finite coordinate.
    """
    try:
        command = MissionCommand(raw.command)
    except ValueError:
        raise ItemError(mavlink.MAV_MISSION_UNSUPPORTED,
                        f"mission item {raw.seq}: command {raw.command} is not supported") from None
    nan3 = np.full(3, np.nan)
    if command in (MissionCommand.CHANGE_SPEED, MissionCommand.DELAY, MissionCommand.RETURN_TO_LAUNCH,
                   MissionCommand.LAND_START):
        position = nan3
    elif raw.frame in GLOBAL_FRAMES:
        if not math.isfinite(raw.z):
            raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM7, f"mission item {raw.seq}: altitude is not finite")
        lat, lon = raw.x * 1e-7, raw.y * 1e-7
        alt = raw.z + (home_alt if GLOBAL_FRAMES[raw.frame] else 0.0)
        position = geodetic_to_ned(lat, lon, alt, origin)
        if command in (MissionCommand.LAND, MissionCommand.TAKEOFF) and raw.x == 0 and raw.y == 0:
            position[:2] = np.nan  # 0, 0 means "here" for take-off and landing
        if command is MissionCommand.LAND:
            position[2] = np.nan
    elif raw.frame in LOCAL_FRAMES:
        position = np.array([raw.x * 1e-4, raw.y * 1e-4, raw.z])
    elif raw.frame in NO_POSITION_FRAMES and command in (MissionCommand.LAND, MissionCommand.LOITER_TIME):
        position = nan3
    else:
        raise ItemError(mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
                        f"mission item {raw.seq}: frame {raw.frame} is not supported for {command.name}")
    hold = 0.0
    if command in (MissionCommand.WAYPOINT, MissionCommand.LOITER_TIME, MissionCommand.DELAY):
        hold = _nan_if(raw.param1, 0.0)
        if hold < 0:
            raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM1, f"mission item {raw.seq}: hold time {hold} s < 0")
    radius = _nan_if(raw.param2, 0.0) if command is MissionCommand.WAYPOINT else 0.0
    yaw = math.radians(raw.param4) if command in (MissionCommand.WAYPOINT, MissionCommand.TAKEOFF,
                                                  MissionCommand.LAND) and math.isfinite(raw.param4) else math.nan
    speed = math.nan
    if command is MissionCommand.CHANGE_SPEED:
        speed = raw.param2
        if not (math.isfinite(speed) and speed > 0):
            raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM2, f"mission item {raw.seq}: speed {speed} must be > 0 m/s")
    return MissionItem(raw.seq, command, position, hold, abs(radius), yaw, speed, bool(raw.autocontinue))


def check_stored_item(raw: RawItem, mission_type: int) -> None:
    """Check a geofence or rally item of an upload.

    Raises
    ------
    ItemError
        For a command not of ``mission_type``, a fence vertex count / circle radius (param1)
        that is not > 0, or a rally altitude that is not finite.
    """
    name = TYPE_NAMES[mission_type]
    if raw.command not in STORED_COMMANDS[mission_type]:
        raise ItemError(mavlink.MAV_MISSION_UNSUPPORTED, f"{name} item {raw.seq}: command {raw.command} does not belong")
    if raw.command in STORED_COMMANDS[FENCE] - {mavlink.MAV_CMD_NAV_FENCE_RETURN_POINT} \
            and not (math.isfinite(raw.param1) and raw.param1 > 0):
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM1,
                        f"{name} item {raw.seq}: param1 (vertex count / radius) {raw.param1} must be > 0")
    if mission_type == RALLY and not math.isfinite(raw.z):
        raise ItemError(mavlink.MAV_MISSION_INVALID_PARAM7, f"{name} item {raw.seq}: altitude is not finite")


#: send(token, message): send a reply to the partner identified by ``token``.
Send = Callable[[Any, mavlink.MAVLink_message], None]


@dataclass
class _Upload:
    token: Any
    partner: tuple[int, int]
    count: int
    items: list[RawItem]
    asked_at: float
    tries: int = 1
    mission_type: int = MISSION


class MissionProtocol:
    """Mission protocol state of one vehicle (mission, geofence and rally point lists).

    Parameters
    ----------
    store : called with the converted items of a completed mission upload, returns an Outcome
    clear : called to forget the mission, returns an Outcome
    send : sends a reply to a partner token
    status : reports a refusal to the user (STATUSTEXT), with its reason
    notify : tells the user something about an accepted request (STATUSTEXT, INFO); default ``status``
    """

    def __init__(self, store: Callable[[list[MissionItem]], Outcome], clear: Callable[[], Outcome],
                 send: Send, status: Callable[[str], None], notify: Callable[[str], None] | None = None) -> None:
        self._store = store
        self._clear = clear
        self._send = send
        self._status = status
        self._notify = notify or status
        #: stored items by mission type; ``items`` is the mission's list
        self.stored: dict[int, list[RawItem]] = {MISSION: [], FENCE: [], RALLY: []}
        self._upload: _Upload | None = None
        self._reached = -1
        self.origin: tuple[float, float, float] = DEFAULT_ORIGIN  # of local NED; the link keeps it current
        self.home_alt = DEFAULT_ORIGIN[2]

    @property
    def items(self) -> list[RawItem]:
        return self.stored[MISSION]

    @items.setter
    def items(self, value: list[RawItem]) -> None:
        self.stored[MISSION] = list(value)

    @property
    def count(self) -> int:
        return len(self.items)

    def _ack(self, token: Any, partner: tuple[int, int], code: int, mission_type: int) -> None:
        self._send(token, mavlink.MAVLink_mission_ack_message(*partner, code, mission_type))

    # --- download -------------------------------------------------------------------------
    def on_request_list(self, token: Any, partner: tuple[int, int], msg: Any) -> None:
        mtype = msg.mission_type
        if mtype not in self.stored:
            self._ack(token, partner, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return
        self._send(token, mavlink.MAVLink_mission_count_message(*partner, len(self.stored[mtype]), mtype))

    def on_request(self, token: Any, partner: tuple[int, int], msg: Any) -> None:
        mtype = msg.mission_type
        if self._upload is not None and self._upload.token == token:
            return  # partner is uploading; a stray request is not an answer to anything
        if mtype not in self.stored:
            self._ack(token, partner, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return
        items = self.stored[mtype]
        if not 0 <= msg.seq < len(items):
            self._ack(token, partner, mavlink.MAV_MISSION_INVALID_SEQUENCE, mtype)
            return
        raw = items[msg.seq]
        if msg.get_type() == "MISSION_REQUEST":
            self._send(token, raw.to_float_message(partner, mtype))
        else:
            self._send(token, raw.to_int_message(partner, mtype))

    # --- upload ---------------------------------------------------------------------------
    def on_count(self, token: Any, partner: tuple[int, int], msg: Any, now: float) -> None:
        mtype = msg.mission_type
        if mtype not in self.stored:
            self._status(f"mission type {mtype} is not supported: 0 mission, 1 fence, 2 rally")
            self._ack(token, partner, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return
        self._upload = None
        if msg.count == 0:
            self._finish_clear(token, partner, mtype)
            return
        if msg.count > MAX_ITEMS:
            self._status(f"{TYPE_NAMES[mtype]} of {msg.count} items exceeds {MAX_ITEMS}")
            self._ack(token, partner, mavlink.MAV_MISSION_NO_SPACE, mtype)
            return
        self._upload = _Upload(token, partner, msg.count, [], now, mission_type=mtype)
        self._ask(self._upload)

    def _ask(self, up: _Upload) -> None:
        seq = len(up.items)
        self._send(up.token, mavlink.MAVLink_mission_request_int_message(*up.partner, seq, up.mission_type))

    def _check(self, raw: RawItem, mtype: int) -> None:
        if mtype == MISSION:
            to_mission_item(raw, self.origin, self.home_alt)
        else:
            check_stored_item(raw, mtype)

    def on_item(self, token: Any, partner: tuple[int, int], msg: Any, now: float) -> None:
        up = self._upload
        if up is None or up.token != token:
            log.debug("mission item %d outside an upload, dropped", msg.seq)
            return
        mtype = up.mission_type
        if msg.mission_type != mtype:
            self._upload = None
            self._status(f"{TYPE_NAMES[mtype]} upload got an item of mission type {msg.mission_type}: cancelled")
            self._ack(token, partner, mavlink.MAV_MISSION_INVALID, mtype)
            return
        if msg.seq != len(up.items):
            self._ask(up)  # out of order or repeated: ask again for the one expected
            up.asked_at = now
            return
        raw = RawItem.from_message(msg)
        try:
            self._check(raw, mtype)
        except ItemError as exc:
            self._upload = None
            self._status(str(exc))
            self._ack(token, partner, exc.code, mtype)
            return
        up.items.append(replace(raw, current=0))
        up.asked_at, up.tries = now, 1
        if len(up.items) < up.count:
            self._ask(up)
            return
        self._upload = None
        if mtype == FENCE:
            try:
                parse_fence(up.items, self.origin)
            except ValueError as exc:
                self._status(str(exc))
                self._ack(token, partner, mavlink.MAV_MISSION_INVALID, mtype)
                return
        if mtype != MISSION:
            self.stored[mtype] = up.items
            self._ack(token, partner, mavlink.MAV_MISSION_ACCEPTED, mtype)
            note = "" if mtype == FENCE else ", not flown"
            self._notify(f"{TYPE_NAMES[mtype]} stored ({len(up.items)} items){note}")
            return
        converted = [to_mission_item(r, self.origin, self.home_alt) for r in up.items]
        outcome = self._store(converted)
        if outcome.accepted:
            self.items = up.items
            self._reached = -1
            self._ack(token, partner, mavlink.MAV_MISSION_ACCEPTED, MISSION)
        else:
            self._status(f"mission refused: {outcome.reason}")
            self._ack(token, partner, mavlink.MAV_MISSION_DENIED, MISSION)

    def on_ack(self, token: Any, msg: Any) -> None:
        """A ground station's MISSION_ACK: ends a download; during an upload it cancels it."""
        if self._upload is not None and self._upload.token == token:
            log.info("mission upload cancelled by the ground station (result %d)", msg.type)
            self._upload = None

    def tick(self, now: float) -> None:
        """Re-ask for an overdue item; give up after a few tries (wall clock)."""
        up = self._upload
        if up is None or now - up.asked_at < ITEM_TIMEOUT:
            return
        if up.tries >= ITEM_RETRIES:
            self._upload = None
            self._status(f"{TYPE_NAMES[up.mission_type]} upload timed out waiting for item {len(up.items)}")
            self._ack(up.token, up.partner, mavlink.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            return
        up.tries += 1
        up.asked_at = now
        self._ask(up)

    @property
    def uploading(self) -> bool:
        return self._upload is not None

    # --- clear, current, reached -----------------------------------------------------------
    def _finish_clear(self, token: Any, partner: tuple[int, int], mtype: int) -> None:
        if mtype in (FENCE, RALLY):
            self.stored[mtype] = []
            self._ack(token, partner, mavlink.MAV_MISSION_ACCEPTED, mtype)
            return
        outcome = self._clear()
        if outcome.accepted:
            self.items = []
            self._reached = -1
            if mtype == mavlink.MAV_MISSION_TYPE_ALL:
                self.stored[FENCE], self.stored[RALLY] = [], []
            self._ack(token, partner, mavlink.MAV_MISSION_ACCEPTED, mtype)
        else:
            self._status(f"mission clear refused: {outcome.reason}")
            self._ack(token, partner, mavlink.MAV_MISSION_DENIED, mtype)

    def on_clear_all(self, token: Any, partner: tuple[int, int], msg: Any) -> None:
        mtype = msg.mission_type
        if mtype in self.stored or mtype == mavlink.MAV_MISSION_TYPE_ALL:
            if self._upload is not None and mtype in (self._upload.mission_type, mavlink.MAV_MISSION_TYPE_ALL):
                self._upload = None
            self._finish_clear(token, partner, mtype)
        else:
            self._ack(token, partner, mavlink.MAV_MISSION_UNSUPPORTED, mtype)

    def reached(self, seq: int) -> mavlink.MAVLink_message | None:
        """``MISSION_ITEM_REACHED`` when the snapshot's last reached item changed, else None."""
        if seq == self._reached:
            return None
        self._reached = seq
        if seq < 0:
            return None
        return mavlink.MAVLink_mission_item_reached_message(seq)
