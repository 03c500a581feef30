"""The vehicle's parameter table and the MAVLink parameter protocol over it.

The process registers its live settings (controller gains, limits, formation spacing …) as
:class:`Parameter` rows: a name of at most 16 characters, a getter and a setter in SI units,
a type, a range and, for enumerations, the allowed values. ``PARAM_REQUEST_LIST``,
``PARAM_REQUEST_READ`` and ``PARAM_SET`` are answered with ``PARAM_VALUE`` as the MAVLink
parameter protocol says; a refused set is answered with the value still in force and a reason
in ``STATUSTEXT``. What PX4 (v1.15, ``mavlink_parameters.cpp``) does with requests it cannot
serve is done the same way:

- ``PARAM_REQUEST_READ`` of an unknown name: no answer at all;
- ``PARAM_REQUEST_READ`` of an index out of range: ``STATUSTEXT`` (INFO) ``[pm] unknown param ID: N``;
- ``PARAM_SET`` of an unknown name: ``STATUSTEXT`` (INFO) ``[pm] unknown param: NAME``, no ``PARAM_VALUE``;
- ``PARAM_SET`` whose type is not the parameter's (INT32 for integers, REAL32 for floats):
  ``STATUSTEXT`` (INFO) ``[pm] param types mismatch param: NAME``, nothing set.

PX4 broadcasts ``PARAM_VALUE`` on every link whenever a value changes, by whatever route (a
``PARAM_SET``, a command, the vehicle itself); :class:`ChangeWatch` finds the changed rows.

Integer parameters travel *bytewise* in the float ``param_value`` field (the int32 bits
reinterpreted as a float32), as PX4 does and as its capability bit
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE`` announces; QGroundControl and MAVSDK
decode PX4 parameters this way.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

MAX_NAME = 16


class ParamKind(Enum):
    """Type of a parameter on the wire."""

    FLOAT = mavlink.MAV_PARAM_TYPE_REAL32
    INT = mavlink.MAV_PARAM_TYPE_INT32


@dataclass(frozen=True, slots=True)
class Parameter:
    """One row of the parameter table.

    Attributes
    ----------
    name : at most 16 characters of ``[A-Z0-9_]`` (PX4 style)
    get : returns the value in force, SI units
    set : applies a new value (may raise ValueError to refuse it); None for read-only
    kind : FLOAT or INT
    minimum, maximum : allowed range, inclusive, SI units
    unit, description : for people
    values : for an enumeration, the allowed values (None: any in range)
    """

    name: str
    get: Callable[[], float]
    set: Callable[[float], None] | None = None
    kind: ParamKind = ParamKind.FLOAT
    minimum: float = -math.inf
    maximum: float = math.inf
    unit: str = ""
    description: str = ""
    values: frozenset[int] | None = None


def encode_value(value: float, kind: ParamKind) -> float:
    """``param_value`` for ``value``: a float32, or an int32's bits as a float32 (bytewise)."""
    if kind is ParamKind.INT:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_value(param_value: float, param_type: int) -> float:
    """The value a ``PARAM_SET`` / ``PARAM_VALUE`` carries, decoding integer types bytewise.

    Raises
    ------
    ValueError
        For a parameter type the vehicle does not use (only REAL32 and the integer types).
    """
    raw = struct.pack("<f", param_value)
    formats = {
        mavlink.MAV_PARAM_TYPE_REAL32: "<f",
        mavlink.MAV_PARAM_TYPE_INT32: "<i",
        mavlink.MAV_PARAM_TYPE_UINT32: "<I",
        mavlink.MAV_PARAM_TYPE_INT16: "<hxx",
        mavlink.MAV_PARAM_TYPE_UINT16: "<Hxx",
        mavlink.MAV_PARAM_TYPE_INT8: "<bxxx",
        mavlink.MAV_PARAM_TYPE_UINT8: "<Bxxx",
    }
    if param_type not in formats:
        raise ValueError(f"param_type {param_type} is not supported: use REAL32 (9) or INT32 (6)")
    return float(struct.unpack(formats[param_type], raw)[0])


class ParamTable:
    """The ordered, live parameter table of one vehicle."""

    def __init__(self) -> None:
        self._rows: dict[str, Parameter] = {}

    def register(self, param: Parameter) -> None:
        """Add a row (its index is the registration order).

        Raises
        ------
        ValueError
            If the name is empty, longer than 16 characters, not ASCII, or already taken,
            or if the range is empty.
        """
        name = param.name
        if not name or len(name) > MAX_NAME or not name.isascii() or "\0" in name:
            raise ValueError(f"parameter name {name!r}: must be 1..16 ASCII characters")
        if name in self._rows:
            raise ValueError(f"parameter {name!r} is already registered")
        if not param.minimum <= param.maximum:
            raise ValueError(f"parameter {name!r}: minimum {param.minimum} > maximum {param.maximum}")
        self._rows[name] = param

    def __len__(self) -> int:
        return len(self._rows)

    def __contains__(self, name: object) -> bool:
        return name in self._rows

    def names(self) -> list[str]:
        return list(self._rows)

    def index(self, name: str) -> int:
        return list(self._rows).index(name)

    def by_index(self, index: int) -> Parameter:
        return list(self._rows.values())[index]

    def get(self, name: str) -> Parameter:
        """The row ``name``; KeyError if there is none."""
        return self._rows[name]

    def value(self, name: str) -> float:
        return float(self._rows[name].get())

    def set_value(self, name: str, value: float) -> float:
        """Set ``name`` to ``value`` (SI); return the value in force afterwards.

        Raises
        ------
        KeyError
            If there is no such parameter.
        ValueError
            If the parameter is read-only, the value not finite, out of range, not an
            integer for an INT parameter, or refused by its setter; the message says why.
        """
        row = self._rows[name]
        if row.set is None:
            raise ValueError(f"{name} is read-only")
        if not math.isfinite(value):
            raise ValueError(f"{name}: value {value!r} is not finite")
        if row.kind is ParamKind.INT and value != int(value):
            raise ValueError(f"{name} is an integer, got {value!r}")
        if not row.minimum <= value <= row.maximum:
            raise ValueError(f"{name} = {value:g} out of range [{row.minimum:g}, {row.maximum:g}]")
        if row.values is not None and int(value) not in row.values:
            allowed = ", ".join(str(v) for v in sorted(row.values))
            raise ValueError(f"{name} = {value:g} is not one of {allowed}")
        row.set(int(value) if row.kind is ParamKind.INT else float(value))
        return self.value(name)


def param_value_message(table: ParamTable, name: str) -> mavlink.MAVLink_param_value_message:
    """``PARAM_VALUE`` of one row."""
    row = table.get(name)
    return mavlink.MAVLink_param_value_message(
        name.encode("ascii"), encode_value(row.get(), row.kind), row.kind.value, len(table), table.index(name)
    )


def param_id(raw: bytes | str) -> str:
    """The name in a ``param_id`` field (NUL-padded to 16 bytes, not terminated when 16 long)."""
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", errors="replace")
    return raw.split("\0", 1)[0]


def handle_request_list(table: ParamTable) -> list[mavlink.MAVLink_message]:
    """Answer ``PARAM_REQUEST_LIST``: every row, in index order."""
    return [param_value_message(table, name) for name in table.names()]


#: STATUSTEXT severity of PX4's parameter-protocol notes
NOTE = mavlink.MAV_SEVERITY_INFO
#: param_type a PARAM_SET must carry for each kind (PX4 refuses others)
WIRE_TYPES = {ParamKind.FLOAT: mavlink.MAV_PARAM_TYPE_REAL32, ParamKind.INT: mavlink.MAV_PARAM_TYPE_INT32}


@dataclass(frozen=True, slots=True)
class Answer:
    """What to send for one parameter request: replies to the sender, and a STATUSTEXT if any."""

    replies: tuple = ()
    text: str = ""
    severity: int = NOTE


def handle_request_read(table: ParamTable, msg: mavlink.MAVLink_message) -> Answer:
    """Answer ``PARAM_REQUEST_READ`` by index (≥ 0) or by name (index −1), as PX4."""
    if msg.param_index >= 0:
        if msg.param_index >= len(table):
            return Answer(text=f"[pm] unknown param ID: {msg.param_index}")
        name = table.names()[msg.param_index]
    else:
        name = param_id(msg.param_id)
        if name not in table:
            return Answer()  # PX4 sends nothing for an unknown name
    return Answer((param_value_message(table, name),))


def handle_set(table: ParamTable, msg: mavlink.MAVLink_message) -> Answer:
    """Apply ``PARAM_SET``; answer with ``PARAM_VALUE`` of the value in force.

    A set this vehicle refuses (read-only, out of range, not an allowed value, refused by its
    setter) is answered with the value still in force and the reason (WARNING); PX4's own
    refusals (unknown name, wrong type) get PX4's note and no ``PARAM_VALUE``.
    """
    name = param_id(msg.param_id)
    if name not in table:
        return Answer(text=f"[pm] unknown param: {name}")
    if msg.param_type != WIRE_TYPES[table.get(name).kind]:
        return Answer(text=f"[pm] param types mismatch param: {name}")
    error = ""
    try:
        table.set_value(name, decode_value(msg.param_value, msg.param_type))
    except ValueError as exc:
        error = f"param {exc}"
    return Answer((param_value_message(table, name),), error, mavlink.MAV_SEVERITY_WARNING)


class ChangeWatch:
    """Rows whose value on the wire changed since they were last reported.

    A row seen for the first time is remembered, not reported (its registration is no change).
    """

    def __init__(self, table: ParamTable) -> None:
        self.table = table
        self._last: dict[str, bytes] = {}
        #: the value each row's getter gave at the last call, by name (see changed)
        self._values: dict[str, object] = {}

    @staticmethod
    def _wire(row: Parameter) -> bytes:
        return ChangeWatch._pack(row, row.get())

    @staticmethod
    def _pack(row: Parameter, value) -> bytes:  # noqa: ANN001
        return struct.pack("<i", int(value)) if row.kind is ParamKind.INT else struct.pack("<f", float(value))

    def changed(self) -> list[str]:
        """Names of the rows changed since the last call, in index order.

        A getter that gives an int, bool or float equal to the one it gave last time (a float of
        the same sign: -0.0 and 0.0 differ on the wire) has the same bytes on the wire: only the
        others are packed and compared (the scan runs every PARAM_SCAN_PERIOD on every link)."""
        out = []
        last_wire, last_values = self._last, self._values
        for name, row in self.table._rows.items():
            value = row.get()
            prev = last_values.get(name, _UNSEEN)
            kind = type(value)
            if type(prev) is kind and prev == value and (kind is int or kind is bool or (
                    kind is float and math.copysign(1.0, prev) == math.copysign(1.0, value))):  # fmt: skip
                continue
            wire = self._pack(row, value)
            last_values[name] = value
            last = last_wire.get(name)
            if last is not None and last != wire:
                out.append(name)
            last_wire[name] = wire
        return out


_UNSEEN = object()
