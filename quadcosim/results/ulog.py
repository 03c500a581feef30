"""PX4 ULog (``.ulg``) file of one vehicle's telemetry, for Flight Review, PlotJuggler and pyulog.

The file follows PX4's ULog specification (``docs.px4.io``, "ULog File Format"): the 16-byte
header (magic, version 1, start timestamp), the flag-bits message first, then the definitions
(``F`` formats, ``I`` information, ``P`` parameters) and the data section (``A`` subscriptions,
``D`` data, ``L`` logged strings, ``S`` sync markers). Everything is little-endian.

Topics carry PX4's uORB topic and field names and types (PX4-Autopilot ``msg/*.msg``), with the
fields the telemetry can fill (``timestamp`` first). Fields are laid out the way PX4's message
generator lays out its structs, sorted by element size, largest first, with the padding to the
struct's 8-byte alignment as a trailing ``_padding0`` field in the format; like PX4's logger, the
data messages leave that trailing padding out, and there is no padding anywhere else.

Clock: ``timestamp`` is simulation time in microseconds, the autopilot's boot clock (the
``time_usec`` of the HIL link), so the file lines up with the tlogs. PX4 reads a timestamp of 0
as "never published" (pyulog's ``list_value_changes`` and Flight Review skip such samples), so a
sample at t = 0 is stamped 1 µs. Rows whose time does not advance are left out, so every
topic's timestamps increase strictly.

Rates: PX4's logger logs each topic at most once per interval (``logged_topics.cpp``); here

- every 4 ms (250 Hz; every row of a 250 Hz telemetry): ``sensor_combined``,
  ``vehicle_attitude``, ``vehicle_angular_velocity`` (PX4's high-rate profile logs them at full rate);
- every 20 ms (50 Hz): ``vehicle_local_position``, ``vehicle_local_position_setpoint``,
  ``vehicle_attitude_setpoint``, ``actuator_outputs`` and the ``*_groundtruth`` topics
  (PX4: 100, 100, 50, 100 ms);
- every 100 ms: ``vehicle_global_position``, ``vehicle_gps_position`` (PX4: 200, 100 ms);
- every second: ``battery_status`` (PX4: 200 ms; the model is stepped once per sample, and a
  battery changes slowly); ``vehicle_status``, and at every change of its arming or navigation
  state.

Records go in time order, each topic's after the fast topics' of the same row.

A vehicle that flew on its own estimate (``x_est`` … ``psi_est`` columns) logs that estimate in
``vehicle_local_position``, ``vehicle_attitude`` and ``vehicle_global_position`` and the plant's
state in the ``*_groundtruth`` topics, as PX4 does in simulation; otherwise the autopilot flew
on the ground truth and those three topics hold it.

Values are the telemetry's, with no sensor noise added (the telemetry holds the plant's state):
``sensor_combined`` is the plant's body rates and specific force, ``vehicle_gps_position`` the
true position. ``actuator_outputs.output[0..3]`` are the controller's rotor-speed commands in
rad/s (PX4's "natural output units"; the project's rotor order, ``noutputs`` = 4). There is no
battery column: ``battery_status`` is the ground-station link's battery model
(:mod:`quadcosim.controller.groundstation.battery`, the one behind its ``BATTERY_STATUS``)
drained by the plant's rotor speeds, averaged over each logging interval.
"""

from __future__ import annotations

import functools
import math
import logging
import struct
import uuid
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from quadcosim.controller.autopilot.control_log import ESTIMATE_COLUMNS
from quadcosim.core import geo
from quadcosim.core.schema.scenario import Scenario
from quadcosim.results.load import VehicleRun

log = logging.getLogger(__name__)

# --------------------------------------------------------------------------------------------
# the ULog encoding

#: file magic ("ULog" 0x01 0x12 0x35) and format version
MAGIC = b"ULog\x01\x12\x35"
VERSION = 1
#: payload of a sync message (lets a reader find the next message after corruption)
SYNC_MAGIC = b"\x2f\x73\x13\x20\x25\x0c\xbb\x12"

#: ULog type → (numpy type, size [bytes])
_TYPES: dict[str, tuple[str, int]] = {
    "int8_t": ("i1", 1), "uint8_t": ("u1", 1), "int16_t": ("<i2", 2), "uint16_t": ("<u2", 2),
    "int32_t": ("<i4", 4), "uint32_t": ("<u4", 4), "int64_t": ("<i8", 8), "uint64_t": ("<u8", 8),
    "float": ("<f4", 4), "double": ("<f8", 8), "bool": ("?", 1), "char": ("S1", 1),
}  # fmt: skip

#: ``L`` message levels: PX4 writes the syslog level as an ASCII digit
LOG_WARNING, LOG_NOTICE, LOG_INFO = ord("4"), ord("5"), ord("6")

#: header of a ``D`` message as numpy fields: message size and type, then the subscription id
_DATA_HEADER = [("_msg_size", "<u2"), ("_msg_type", "u1"), ("_msg_id", "<u2")]


def message(kind: str, payload: bytes) -> bytes:
    """One ULog message: ``uint16 msg_size``, ``uint8 msg_type``, then the payload."""
    if len(payload) > 0xFFFF:
        raise ValueError(f"ULog {kind!r} message of {len(payload)} bytes exceeds 65535")
    return struct.pack("<HB", len(payload), ord(kind)) + payload


def file_header(timestamp_us: int) -> bytes:
    """The 16-byte file header: magic, version, and the start of logging [µs]."""
    return MAGIC + bytes([VERSION]) + struct.pack("<Q", timestamp_us)


def flag_bits() -> bytes:
    """``B``: no compatible or incompatible flags (no appended data), no appended offsets."""
    return message("B", bytes(8) + bytes(8) + struct.pack("<3Q", 0, 0, 0))


def _key_value(type_name: str, key: str, value: bytes) -> bytes:
    k = f"{type_name} {key}".encode()
    if len(k) > 255:
        raise ValueError(f"ULog key {key!r} is too long")
    return bytes([len(k)]) + k + value


def _typed(value: str | float) -> tuple[str, bytes]:
    if isinstance(value, str):
        raw = value.encode()
        return f"char[{len(raw)}]", raw
    if isinstance(value, int):  # bool too
        return "int32_t", struct.pack("<i", int(value))
    return "float", struct.pack("<f", float(value))


def info(key: str, value: str | float) -> bytes:
    """``I``: a string (``char[n]``), ``int32_t`` or ``float`` information."""
    type_name, raw = _typed(value)
    return message("I", _key_value(type_name, key, raw))


def parameter(name: str, value: float) -> bytes:
    """``P``: a parameter; ULog parameters are ``int32_t`` (a Python int) or ``float``."""
    if isinstance(value, str):
        raise TypeError(f"parameter {name}: ULog parameters are int32_t or float, not text")
    type_name, raw = _typed(value)
    return message("P", _key_value(type_name, name, raw))


def subscription(msg_id: int, topic: str, multi_id: int = 0) -> bytes:
    """``A``: data messages of ``msg_id`` are instance ``multi_id`` of ``topic``."""
    return message("A", struct.pack("<BH", multi_id, msg_id) + topic.encode())


def logged_string(timestamp_us: int, text: str, level: int = LOG_INFO) -> bytes:
    """``L``: a logged string at ``timestamp_us``, ``level`` an ASCII syslog digit."""
    return message("L", struct.pack("<BQ", level, timestamp_us) + text.encode())


def sync() -> bytes:
    """``S``: the sync marker."""
    return message("S", SYNC_MAGIC)


# --------------------------------------------------------------------------------------------
# topic layouts

#: one field as a msg file declares it: ULog type, name, array length (0: a scalar)
Field = tuple[str, str, int]


@dataclass(frozen=True)
class TopicLayout:
    """A topic's fields in PX4's struct order, its ``F`` format and its ``D`` record dtype."""

    name: str
    fields: tuple[Field, ...]
    padding: int

    @classmethod
    def of(cls, name: str, fields: tuple[Field, ...]) -> TopicLayout:
        # PX4's generator sorts by element size, largest first (a stable sort: declaration order
        # within a size), so only the struct's tail needs padding to its 8-byte alignment
        ordered = tuple(sorted(fields, key=lambda f: -_TYPES[f[0]][1]))
        size = sum(_TYPES[t][1] * max(n, 1) for t, _, n in ordered)
        return cls(name, ordered, (-size) % 8)

    def format(self) -> bytes:
        """The ``F`` message: ``name:type field;…``, the trailing padding field included."""
        parts = [f"{t}[{n}] {f};" if n else f"{t} {f};" for t, f, n in self.fields]
        if self.padding:
            parts.append(f"uint8_t[{self.padding}] _padding0;")
        return message("F", f"{self.name}:{''.join(parts)}".encode())

    def dtype(self) -> np.dtype:
        """A packed record of one ``D`` message: the message header, then the fields (no padding)."""
        return np.dtype(_DATA_HEADER + [(f, _TYPES[t][0], (n,)) if n else (f, _TYPES[t][0]) for t, f, n in self.fields])


def _fields(spec: str) -> tuple[Field, ...]:
    """Fields from ``"uint64_t timestamp; float[3] xyz; …"``."""
    out = []
    for item in filter(None, (s.strip() for s in spec.split(";"))):
        type_name, name = item.split()
        n = 0
        if "[" in type_name:
            type_name, n_text = type_name[:-1].split("[")
            n = int(n_text)
        if type_name not in _TYPES:
            raise ValueError(f"unknown ULog type {type_name!r} in {item!r}")
        out.append((type_name, name, n))
    return tuple(out)


# PX4 msg definitions, the fields the telemetry fills, in msg-file order (TopicLayout sorts them)
SENSOR_COMBINED = _fields(
    "uint64_t timestamp; float[3] gyro_rad; uint32_t gyro_integral_dt; int32_t accelerometer_timestamp_relative;"
    "float[3] accelerometer_m_s2; uint32_t accelerometer_integral_dt; uint8_t accelerometer_clipping;"
    "uint8_t gyro_clipping; uint8_t accel_calibration_count; uint8_t gyro_calibration_count")
VEHICLE_ATTITUDE = _fields("uint64_t timestamp; uint64_t timestamp_sample; float[4] q; uint8_t quat_reset_counter")
VEHICLE_ANGULAR_VELOCITY = _fields(
    "uint64_t timestamp; uint64_t timestamp_sample; float[3] xyz; float[3] xyz_derivative")
VEHICLE_LOCAL_POSITION = _fields(
    "uint64_t timestamp; uint64_t timestamp_sample; bool xy_valid; bool z_valid; bool v_xy_valid; bool v_z_valid;"
    "float x; float y; float z; float vx; float vy; float vz; float z_deriv; float ax; float ay; float az;"
    "float heading; bool heading_good_for_control; bool xy_global; bool z_global; uint64_t ref_timestamp;"
    "double ref_lat; double ref_lon; float ref_alt; float dist_bottom; bool dist_bottom_valid")
VEHICLE_GLOBAL_POSITION = _fields(
    "uint64_t timestamp; uint64_t timestamp_sample; double lat; double lon; float alt; bool lat_lon_valid;"
    "bool alt_valid; float terrain_alt; bool terrain_alt_valid")
VEHICLE_GPS_POSITION = _fields(
    "uint64_t timestamp; uint64_t timestamp_sample; double latitude_deg; double longitude_deg;"
    "double altitude_msl_m; uint8_t fix_type; float vel_m_s; float vel_n_m_s; float vel_e_m_s; float vel_d_m_s;"
    "float cog_rad; bool vel_ned_valid; int32_t timestamp_time_relative; uint64_t time_utc_usec; float heading")
VEHICLE_STATUS = _fields(
    "uint64_t timestamp; uint64_t armed_time; uint64_t takeoff_time; uint8_t arming_state;"
    "uint64_t nav_state_timestamp; uint8_t nav_state_user_intention; uint8_t nav_state; uint8_t hil_state;"
    "uint8_t vehicle_type; bool failsafe; uint8_t system_type; uint8_t system_id; uint8_t component_id;"
    "bool pre_flight_checks_pass")
ACTUATOR_OUTPUTS = _fields("uint64_t timestamp; uint8_t noutputs; float[16] output")
BATTERY_STATUS = _fields(
    "uint64_t timestamp; bool connected; float voltage_v; float voltage_filtered_v; float current_a;"
    "float current_filtered_a; float current_average_a; float discharged_mah; float remaining;"
    "float time_remaining_s; float temperature; uint8_t cell_count; uint8_t source; uint16_t capacity; uint8_t id;"
    "float[14] voltage_cell_v; uint8_t warning")
VEHICLE_LOCAL_POSITION_SETPOINT = _fields(
    "uint64_t timestamp; float x; float y; float z; float yaw; float vx; float vy; float vz")
VEHICLE_ATTITUDE_SETPOINT = _fields(
    "uint64_t timestamp; float roll_body; float pitch_body; float yaw_body; float[4] q_d; float[3] thrust_body")

#: ``vehicle_status`` constants (PX4 ``msg/VehicleStatus.msg``)
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
NAVIGATION_STATE_AUTO_MISSION = 3
NAVIGATION_STATE_AUTO_LOITER = 4
NAVIGATION_STATE_AUTO_TAKEOFF = 17
HIL_STATE_ON = 1
VEHICLE_TYPE_ROTARY_WING = 1
MAV_TYPE_QUADROTOR = 2
#: ``battery_status.warning`` levels and PX4's default thresholds on ``remaining``
#: (``BAT_LOW_THR``, ``BAT_CRIT_THR``, ``BAT_EMERGEN_THR``)
BATTERY_THRESHOLDS = ((0.15, 1), (0.07, 2), (0.05, 3))

#: Planner mode → PX4 ``nav_state``. The run's vehicles fly the scenario on their own, the way
#: PX4 flies a mission, and the ground-station link reports them in AUTO.MISSION
#: (controller/groundstation/fleet.py); formation, line, bypass and resume are the planner's
#: phases inside that mission, which PX4 has no modes for (the ``L`` messages name them).
#: The climb of a ground start is PX4's AUTO_TAKEOFF. A commanded leader is the ground
#: station's: it starts by holding where it is, PX4's AUTO_LOITER (also the state of
#: PX4's "go to" reposition); which command it flies after that is not in the telemetry.
#: Any other mode (or a vehicle without a mode column, e.g. a scripted obstacle) is AUTO_MISSION.
NAV_STATES: Mapping[str, int] = {
    "takeoff": NAVIGATION_STATE_AUTO_TAKEOFF,
    "formation": NAVIGATION_STATE_AUTO_MISSION,
    "line": NAVIGATION_STATE_AUTO_MISSION,
    "bypass": NAVIGATION_STATE_AUTO_MISSION,
    "resume": NAVIGATION_STATE_AUTO_MISSION,
    "commanded": NAVIGATION_STATE_AUTO_LOITER,
}

#: fastest logging interval [µs]: 250 Hz
FAST_INTERVAL_US = 4_000
#: vehicle_status heartbeat [µs] (it is also logged at every change)
STATUS_INTERVAL_US = 1_000_000
#: sync marker interval [µs]
SYNC_INTERVAL_US = 1_000_000
#: rotors slower than this [rad/s] on the ground count as stopped (disarmed)
ROTORS_STOPPED = 1.0

# --------------------------------------------------------------------------------------------
# the flight, block by block
#
# The file is written from blocks of telemetry rows (Parquet row groups), so that what it holds
# is a block, never the flight. What a row's records depend on beyond its own block is carried
# from one block to the next (:class:`_Carry`): the held values of the control columns, the
# neighbour rows of the time derivatives, the arming, take-off and mode stretches, the battery's
# integrals, the decimation slots and the inserts that fall at a block's edge. What depends on
# the whole flight comes from one pass over its time column first (:class:`_Timeline`).


def _ffill(a: np.ndarray, last: float = math.nan) -> np.ndarray:
    """NaN entries replaced by the last non-NaN value before them (``last``: the one before the
    block; leading NaNs stay when it is NaN)."""
    bad = np.isnan(a)
    if not bad.any():
        return a
    if not math.isnan(last):
        return _ffill(np.r_[last, a])[1:]
    idx = np.where(bad, 0, np.arange(a.size))
    np.maximum.accumulate(idx, out=idx)
    return a[idx]


def _last_value(a: np.ndarray, before: float) -> float:
    """The last non-NaN value of ``a`` (``before`` when it has none)."""
    good = np.flatnonzero(~np.isnan(a))
    return float(a[good[-1]]) if good.size else before


def _rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Vectors ``v`` (N, 3) rotated by unit quaternions ``q`` (N, 4) = (w, x, y, z):
    v + 2w(u × v) + 2u × (u × v), u the vector part."""
    w, x, y, z = q.T
    a, b, c = v.T
    tx, ty, tz = 2.0 * (y * c - z * b), 2.0 * (z * a - x * c), 2.0 * (x * b - y * a)
    return np.column_stack([a + w * tx + y * tz - z * ty, b + w * ty + z * tx - x * tz, c + w * tz + x * ty - y * tx])


def _euler_quaternion(phi: np.ndarray, theta: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """(N, 4) body→NED quaternions (w, x, y, z) of ZYX Euler angles [rad]."""
    cr, sr = np.cos(phi / 2), np.sin(phi / 2)
    cp, sp = np.cos(theta / 2), np.sin(theta / 2)
    cy, sy = np.cos(psi / 2), np.sin(psi / 2)
    return np.column_stack([cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
                            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy])  # fmt: skip


def geodetic(home: geo.FlatEarth, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> tuple[np.ndarray, ...]:
    """NED [m] → (lat [deg], lon [deg], alt [m AMSL]), :meth:`quadcosim.core.geo.FlatEarth.to_geodetic`
    expression for expression on arrays (the same floats)."""
    lon = home.lon + np.degrees(y / home.re)
    lon = np.where((lon >= -180.0) & (lon < 180.0), lon, (lon + 180.0) % 360.0 - 180.0)
    return home.lat + np.degrees(x / home.rn), lon, home.alt - z


def _gradient(f: np.ndarray, t: np.ndarray, prev: tuple[float, np.ndarray] | None,
              nxt: tuple[float, np.ndarray] | None, dx: float | None) -> np.ndarray:  # fmt: skip
    """:func:`numpy.gradient` of ``f`` (N, k) over ``t`` along the rows, as the whole flight's
    gives it at these rows: ``prev``/``nxt`` the (time, values) of the rows around the block
    (None at the flight's ends), ``dx`` the flight's step when it is uniform (numpy's scalar
    case), else None. The same expressions as numpy's, so the same floats."""
    ff, tt, at = f, t, 0
    if prev is not None:
        ff, tt, at = np.vstack([prev[1][None, :], ff]), np.r_[prev[0], tt], 1
    if nxt is not None:
        ff, tt = np.vstack([ff, nxt[1][None, :]]), np.r_[tt, nxt[0]]
    out = np.empty_like(ff)
    d = np.diff(tt)
    if dx is not None:
        out[1:-1] = (ff[2:] - ff[:-2]) / (2.0 * dx)
    else:
        dx1, dx2 = d[0:-1], d[1:]
        a = (-(dx2) / (dx1 * (dx1 + dx2)))[:, None]
        b = ((dx2 - dx1) / (dx1 * dx2))[:, None]
        c = (dx1 / (dx2 * (dx1 + dx2)))[:, None]
        out[1:-1] = a * ff[:-2] + b * ff[1:-1] + c * ff[2:]
    if prev is None:
        out[0] = (ff[1] - ff[0]) / (dx if dx is not None else d[0])
    if nxt is None:
        out[-1] = (ff[-1] - ff[-2]) / (dx if dx is not None else d[-1])
    return out[at : at + len(t)]


def _keys(t: np.ndarray) -> np.ndarray:
    """A row's timestamp [µs]: round(t · 1e6), at least 1 (PX4 reads 0 as never published)."""
    return np.maximum(np.round(t * 1e6).astype(np.int64), 1)


def _advancing(ts: np.ndarray, before: int) -> np.ndarray:
    """Rows whose timestamp is after every earlier one's (``before``: the latest before the block)."""
    return ts > np.maximum.accumulate(np.r_[before, ts])[:-1]


@dataclass(frozen=True)
class _Timeline:
    """The whole flight's time column in brief, from one pass over it before the records.

    Attributes
    ----------
    n : rows kept (those whose time advances)
    dropped : rows left out
    ts0, ts_last : first and last timestamp [µs]
    dt_us : median step [µs] (``gyro_integral_dt``)
    dx : the step [s] when every step of the kept times is the same float, else None
    """

    n: int
    dropped: int
    ts0: int
    ts_last: int
    dt_us: int
    dx: float | None


def _timeline(times) -> _Timeline:
    """The :class:`_Timeline` of consecutive blocks of the time column ``times``."""
    from quadcosim.results.blocks import _median

    n = dropped = 0
    before = np.iinfo(np.int64).min
    ts0 = ts_last = 0
    steps: dict[int, int] = {}
    t_last: float | None = None
    d0: float | None = None
    uniform = True
    for t in times:
        if not np.isfinite(t).all():
            raise ValueError("the time column is not finite")
        if not t.size:
            continue
        ts = _keys(t)
        keep = _advancing(ts, before)
        before = max(before, int(ts.max()))
        ts, t = ts[keep], t[keep]
        dropped += int((~keep).sum())
        if not ts.size:
            continue
        if n == 0:
            ts0 = int(ts[0])
        tk = np.r_[ts_last, ts] if n else ts
        for step, count in zip(*(a.tolist() for a in np.unique(np.diff(tk), return_counts=True))):
            steps[step] = steps.get(step, 0) + count
        d = np.diff(t if t_last is None else np.r_[t_last, t])
        if d.size:
            d0 = float(d[0]) if d0 is None else d0
            uniform = uniform and bool((d == d0).all())
        n += ts.size
        ts_last, t_last = int(ts[-1]), float(t[-1])
    if n == 0:
        raise ValueError("the time column is empty")
    dt_us = _median(steps) if n > 1 else FAST_INTERVAL_US
    return _Timeline(n, dropped, ts0, ts_last, dt_us, d0 if (uniform and d0 is not None) else None)


@dataclass
class _State:
    """The state an autopilot flies on: position and velocity NED, attitude, heading."""

    pos: np.ndarray  # (N, 3) [m]
    vel: np.ndarray  # (N, 3) [m/s]
    q: np.ndarray  # (N, 4)
    heading: np.ndarray  # (N,) [rad]


class _Vehicle:
    """What the ULog of one vehicle takes from the whole flight: the vehicle, its scenario, its
    columns (names only), the home, the nominal parameters and the :class:`_Timeline`."""

    def __init__(self, vehicle: VehicleRun, scenario: Scenario | None, timeline: _Timeline) -> None:
        self.vehicle, self.scenario, self.timeline = vehicle, scenario, timeline
        self.names = set(vehicle.data)
        self.modes = "mode" in vehicle.text
        home = scenario.home.geo() if scenario is not None else geo.DEFAULT_HOME
        self.geo = geo.FlatEarth(home)
        self.params = self._nominal()
        self.estimated = self.has(*ESTIMATE_COLUMNS)
        self.rotor_prefix = self._rotor_prefix(("omega_", "omega_applied_", "omega_cmd_"))
        self.command_prefix = self._rotor_prefix(("omega_cmd_", "omega_applied_", "omega_"))
        if not (self.has("qw", "qx", "qy", "qz") or self.has("phi", "theta", "psi")):
            raise ValueError(f"vehicle {vehicle.name}: no attitude columns (qw..qz or phi, theta, psi)")

    def has(self, *names: str) -> bool:
        return all(n in self.names for n in names)

    def _rotor_prefix(self, prefixes: tuple[str, ...]) -> str | None:
        return next((p for p in prefixes if self.has(*(f"{p}{j}" for j in range(1, 5)))), None)

    def _nominal(self):
        from quadcosim.controller.autopilot.cascades import nominal_params
        from quadcosim.controller.laws.params import NominalParams
        from quadcosim.core.vehicle import VehicleError

        definition = self.vehicle_definition()
        if definition is None:
            return NominalParams()
        try:
            return nominal_params(definition)
        except (VehicleError, OSError, ValueError) as exc:  # it only costs the thrust normalisation
            log.warning("vehicle %s: definition %r not readable (%s); nominal OS4 parameters used",
                        self.vehicle.name, definition, exc)
            return NominalParams()

    def vehicle_definition(self) -> str | None:
        """The scenario's vehicle definition of this vehicle (name or file), None without one."""
        if self.scenario is None:
            return None
        found = [v for v in self.scenario.vehicles if v.name == self.vehicle.name]
        return found[0].vehicle if found else None


class _Carry:
    """What one block hands the next (see the section's comment)."""

    def __init__(self) -> None:
        self.before = np.iinfo(np.int64).min  # the latest timestamp so far [µs]
        self.last: dict[str, float] | None = None  # the last kept row, raw
        self.held: dict[str, float] = {}  # column → its last non-NaN value
        self.slots: dict[object, int] = {}  # decimation → slot of the last row it took
        self.mode: str | None = None  # the planner's mode so far
        self.nav: int | None = None  # nav_state and arming_state of the last row
        self.arming: int | None = None
        self.since: dict[str, tuple[bool, int]] = {}  # stretch → (last row's flag, its start [µs])
        self.battery: object | None = None  # the battery model
        self.work: tuple[float, float, float] | None = None  # (∫ΣΩ³dt, ΣΩ³, t) at the last row
        self.battery_row: tuple[float, float] | None = None  # (t, ∫ΣΩ³dt) at the last battery record
        self.rows = 0  # kept rows before the block
        self.changes = 0  # mode changes before the block


class _Flight:
    """One block of a vehicle's kept telemetry rows prepared for the topics: strictly increasing
    µs timestamps, control columns held over the rows the controller did not answer (from the
    value before the block on), and what the rows' records take from beyond the block."""

    def __init__(self, v: _Vehicle, block: dict[str, np.ndarray], carry: _Carry,
                 prev: dict[str, float] | None, nxt: dict[str, float] | None) -> None:  # fmt: skip
        self.v, self.vehicle, self.scenario, self.geo, self.params = v, v.vehicle, v.scenario, v.geo, v.params
        self._data, self._carry, self._prev, self._next = block, carry, prev, nxt
        self.t = block["t"]
        self.ts = _keys(self.t).astype(np.uint64)
        self.n = self.ts.size
        self.ts0 = np.uint64(v.timeline.ts0)
        self.dt_us = v.timeline.dt_us
        self._held: dict[str, np.ndarray] = {}

    # --- columns ---------------------------------------------------------------------------
    def has(self, *names: str) -> bool:
        return self.v.has(*names)

    def col(self, name: str, hold: bool = False) -> np.ndarray:
        if not hold:
            return self._data[name]
        if name not in self._held:
            self._held[name] = _ffill(self._data[name], self._carry.held.get(name, math.nan))
        return self._held[name]

    def cols(self, names, hold: bool = False) -> np.ndarray:
        return np.column_stack([self.col(n, hold) for n in names])

    def _around(self, names) -> tuple[tuple[float, np.ndarray] | None, tuple[float, np.ndarray] | None]:
        def row(r):
            return None if r is None else (r["t"], np.array([r[n] for n in names]))

        return row(self._prev), row(self._next)

    def _state(self, suffix: str, fallback: _State | None = None) -> _State:
        def c(name: str) -> np.ndarray:
            return self.col(name + suffix, hold=fallback is not None)

        pos = np.column_stack([c("x"), c("y"), c("z")])
        vel = np.column_stack([c("vx"), c("vy"), c("vz")])
        euler = (c("phi"), c("theta"), c("psi")) if self.has(*(e + suffix for e in ("phi", "theta", "psi"))) else None
        if suffix == "" and self.has("qw", "qx", "qy", "qz"):
            q = self.cols(("qw", "qx", "qy", "qz"))
        elif euler is not None:
            q = _euler_quaternion(*euler)
        else:
            raise ValueError(f"vehicle {self.vehicle.name}: no attitude columns (qw..qz or phi, theta, psi)")
        if euler is not None:
            heading = euler[2].copy()
        else:  # ZYX yaw of the quaternion
            w, x, y, z = q.T
            heading = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
        state = _State(pos, vel, q, heading)
        if fallback is not None:
            # before the estimator's first fix the autopilot flew on the ground truth
            for name in ("pos", "vel", "q", "heading"):
                mine, truth = getattr(state, name), getattr(fallback, name)
                np.copyto(mine, truth, where=np.isnan(mine))
        return state

    @functools.cached_property
    def truth(self) -> _State:
        return self._state("")

    @functools.cached_property
    def flown(self) -> _State | None:
        return self._state("_est", fallback=self.truth) if self.v.estimated else None

    # --- derived quantities ----------------------------------------------------------------
    def _derivative(self, names: tuple[str, ...], values: np.ndarray) -> np.ndarray:
        if self.v.timeline.n < 2:
            return np.zeros_like(values)
        prev, nxt = self._around(names)
        return _gradient(values, self.t, prev, nxt, self.v.timeline.dx)

    @functools.cached_property
    def accel_ned(self) -> np.ndarray:
        """(N, 3) acceleration NED [m/s²]: the specific force rotated to NED plus gravity, or the
        velocity's time derivative without specific-force columns."""
        if self.has("acc_x", "acc_y", "acc_z"):
            f = self.cols(("acc_x", "acc_y", "acc_z"))
            return _rotate(self.truth.q, f) + np.array([0.0, 0.0, self.params.g])
        return self._derivative(("vx", "vy", "vz"), self.truth.vel)

    def on_ground(self) -> np.ndarray:
        return self.col("on_ground") > 0.5 if self.has("on_ground") else np.zeros(self.n, dtype=bool)

    def _rotors(self, prefix: str | None) -> np.ndarray | None:
        if prefix is None:
            return None
        return np.nan_to_num(self.cols([f"{prefix}{j}" for j in range(1, 5)], hold=True))

    @functools.cached_property
    def rotor_speeds(self) -> np.ndarray | None:
        """(N, 4) rotor speeds of the plant [rad/s], else the applied or commanded ones."""
        return self._rotors(self.v.rotor_prefix)

    @functools.cached_property
    def rotor_commands(self) -> np.ndarray | None:
        """(N, 4) the controller's rotor-speed commands [rad/s] (held over rows it did not
        answer), else the gateway's applied ones, else the plant's rotor speeds."""
        return self._rotors(self.v.command_prefix)

    @functools.cached_property
    def nav_states(self) -> tuple[np.ndarray, list[tuple[int, str]], str | None]:
        """(N,) nav_state per row, (row, mode) at each change of the mode text, and the mode at
        the block's end."""
        current = self._carry.mode
        if not self.v.modes:
            return np.full(self.n, NAVIGATION_STATE_AUTO_MISSION, dtype=np.uint8), [], current
        arr = self._data["mode"]
        # the mode changes rarely: work on its runs
        starts = np.r_[0, np.flatnonzero(arr[1:] != arr[:-1]) + 1]
        lengths = np.diff(np.r_[starts, self.n])
        run_modes, changes = [], []
        for row, mode in zip(starts.tolist(), arr[starts].tolist()):
            if mode not in ("", "nan") and mode != current:  # a row the controller did not answer keeps the mode
                current = mode
                changes.append((row, mode))
            run_modes.append(current)
        table = np.array([NAV_STATES.get(m, NAVIGATION_STATE_AUTO_MISSION) if m else NAVIGATION_STATE_AUTO_MISSION
                          for m in run_modes], dtype=np.uint8)  # fmt: skip
        return np.repeat(table, lengths), changes, current

    @functools.cached_property
    def rates(self) -> np.ndarray:
        """(N, 3) body rates p, q, r [rad/s]."""
        return self.cols(("p", "q", "r"))

    @functools.cached_property
    def rates_derivative(self) -> np.ndarray:
        """(N, 3) the body rates' time derivative [rad/s²] (:func:`numpy.gradient` over the flight)."""
        return self._derivative(("p", "q", "r"), self.rates)

    def _since(self, key: str, flags: np.ndarray, starts: np.ndarray | None = None) -> tuple[np.ndarray, tuple[bool, int]]:
        """Per row, the timestamp of the last start of a stretch where ``flags`` holds (0 outside
        them); stretches start where ``flags`` turns true, or at ``starts``. Also what the next
        block needs (the last flag, the last start)."""
        prev, start = self._carry.since.get(key, (False, int(self.ts0)))
        if starts is None:
            starts = flags & ~np.r_[prev, flags[:-1]]
        idx = np.where(starts, np.arange(flags.size), -1)
        np.maximum.accumulate(idx, out=idx)
        at = np.where(idx >= 0, self.ts[np.maximum(idx, 0)], np.uint64(start))
        last = (bool(flags[-1]), int(at[-1]))
        return np.where(flags, at, 0).astype(np.uint64), last

    @functools.cached_property
    def status(self) -> dict[str, object]:
        """``vehicle_status`` fields on every row: armed unless on the ground with the
        autopilot's outputs at rest (the plant's rotors still spin up for a few steps after
        arming), nav_state from the planner mode."""
        ground = self.on_ground()
        omega = self.rotor_commands
        stopped = np.zeros(self.n, dtype=bool) if omega is None else (np.abs(omega).max(axis=1) < ROTORS_STOPPED)
        armed = ~(ground & stopped)
        nav = self.nav_states[0]
        first = self._carry.nav is None or nav[0] != self._carry.nav
        armed_time, self._since_armed = self._since("armed", armed)
        takeoff_time, self._since_takeoff = self._since("takeoff", ~ground)
        nav_time, self._since_nav = self._since("nav", np.ones(self.n, dtype=bool), np.r_[first, nav[1:] != nav[:-1]])
        return {
            "timestamp": self.ts, "armed_time": armed_time, "takeoff_time": takeoff_time,
            "arming_state": np.where(armed, ARMING_STATE_ARMED, ARMING_STATE_DISARMED).astype(np.uint8),
            "nav_state": nav, "nav_state_user_intention": nav, "nav_state_timestamp": nav_time,
            "hil_state": HIL_STATE_ON, "vehicle_type": VEHICLE_TYPE_ROTARY_WING, "system_type": MAV_TYPE_QUADROTOR,
            "system_id": self.vehicle.sysid, "component_id": 1, "pre_flight_checks_pass": True,
        }  # fmt: skip

    @functools.cached_property
    def work(self) -> tuple[np.ndarray, np.ndarray]:
        """(ΣΩ³ per row, ∫ΣΩ³ dt from the flight's start to each row), the trapezoidal integral
        summed in the flight's order (numpy's cumulative sum, continued from the last block)."""
        cube = np.sum(np.abs(self.rotor_speeds) ** 3, axis=1)
        w = self._carry.work
        if w is None:
            return cube, np.r_[0.0, np.cumsum(0.5 * (cube[1:] + cube[:-1]) * np.diff(self.t))]
        c, t = np.r_[w[1], cube], np.r_[w[2], self.t]
        return cube, np.cumsum(np.r_[w[0], 0.5 * (c[1:] + c[:-1]) * np.diff(t)])[1:]

    def close(self) -> None:
        """Hand the carry what the next block needs (call once its records are built)."""
        c = self._carry
        for name, a in self._data.items():
            if a.dtype.kind == "f":
                c.held[name] = _last_value(a, c.held.get(name, math.nan))
        c.last = {k: float(a[-1]) for k, a in self._data.items() if a.dtype.kind == "f"}
        self.status  # noqa: B018 - computes the stretches' carry
        c.since = {"armed": self._since_armed, "takeoff": self._since_takeoff, "nav": self._since_nav}
        nav, changes, c.mode = self.nav_states
        c.nav, c.arming = int(nav[-1]), int(self.status["arming_state"][-1])
        c.changes += len(changes)
        if self.rotor_speeds is not None:
            cube, acc = self.work
            c.work = (float(acc[-1]), float(cube[-1]), float(self.t[-1]))
        c.rows += self.n


# --------------------------------------------------------------------------------------------
# topic contents: field → values at the selected rows (scalars broadcast; absent fields are 0)

Values = dict[str, object]


def _sensor_combined(f: _Flight, rows: np.ndarray) -> Values:
    return {"timestamp": f.ts[rows], "gyro_rad": f.rates[rows], "gyro_integral_dt": f.dt_us,
            "accelerometer_m_s2": f.cols(("acc_x", "acc_y", "acc_z"))[rows], "accelerometer_integral_dt": f.dt_us,
            "accelerometer_timestamp_relative": 0}  # fmt: skip


def _attitude(state: Callable[[_Flight], _State]):
    def build(f: _Flight, rows: np.ndarray) -> Values:
        return {"timestamp": f.ts[rows], "timestamp_sample": f.ts[rows], "q": state(f).q[rows]}

    return build


def _angular_velocity(f: _Flight, rows: np.ndarray) -> Values:
    return {"timestamp": f.ts[rows], "timestamp_sample": f.ts[rows], "xyz": f.rates[rows],
            "xyz_derivative": f.rates_derivative[rows]}  # fmt: skip


def _local_position(state: Callable[[_Flight], _State]):
    def build(f: _Flight, rows: np.ndarray) -> Values:
        s = state(f)
        pos, vel, acc = s.pos[rows], s.vel[rows], f.accel_ned[rows]
        return {
            "timestamp": f.ts[rows], "timestamp_sample": f.ts[rows], "ref_timestamp": f.ts0,
            "xy_valid": True, "z_valid": True, "v_xy_valid": True, "v_z_valid": True,
            "x": pos[:, 0], "y": pos[:, 1], "z": pos[:, 2], "vx": vel[:, 0], "vy": vel[:, 1], "vz": vel[:, 2],
            "z_deriv": vel[:, 2], "ax": acc[:, 0], "ay": acc[:, 1], "az": acc[:, 2],
            "heading": s.heading[rows], "heading_good_for_control": True, "xy_global": True, "z_global": True,
            "ref_lat": f.geo.lat, "ref_lon": f.geo.lon, "ref_alt": f.geo.alt,
            # the ground is flat at home's altitude
            "dist_bottom": np.maximum(-pos[:, 2], 0.0), "dist_bottom_valid": True,
        }  # fmt: skip

    return build


def _global_position(state: Callable[[_Flight], _State]):
    def build(f: _Flight, rows: np.ndarray) -> Values:
        pos = state(f).pos[rows]
        lat, lon, alt = geodetic(f.geo, pos[:, 0], pos[:, 1], pos[:, 2])
        return {"timestamp": f.ts[rows], "timestamp_sample": f.ts[rows], "lat": lat, "lon": lon, "alt": alt,
                "lat_lon_valid": True, "alt_valid": True, "terrain_alt": f.geo.alt, "terrain_alt_valid": True}

    return build


def _gps_position(f: _Flight, rows: np.ndarray) -> Values:
    pos, vel = f.truth.pos[rows], f.truth.vel[rows]
    lat, lon, alt = geodetic(f.geo, pos[:, 0], pos[:, 1], pos[:, 2])
    utc = 0  # PX4: 0 while the UTC time is not known
    if f.scenario is not None:
        utc = f.ts[rows] + np.uint64(round(f.scenario.epoch_unix * 1e6))
    return {
        "timestamp": f.ts[rows], "timestamp_sample": f.ts[rows], "latitude_deg": lat, "longitude_deg": lon,
        "altitude_msl_m": alt, "fix_type": 3, "vel_m_s": np.hypot(vel[:, 0], vel[:, 1]), "vel_n_m_s": vel[:, 0],
        "vel_e_m_s": vel[:, 1], "vel_d_m_s": vel[:, 2], "cog_rad": np.arctan2(vel[:, 1], vel[:, 0]),
        "vel_ned_valid": True, "time_utc_usec": utc, "heading": np.nan,
    }  # fmt: skip


def _status_rows(f: _Flight, slots: dict[object, int]) -> np.ndarray:
    """Rows where the arming or navigation state changes, plus one a second (``slots``: the
    decimation slots so far, updated)."""
    s, c = f.status, f._carry
    first = c.nav is None or s["nav_state"][0] != c.nav or s["arming_state"][0] != c.arming
    change = np.r_[first, (s["nav_state"][1:] != s["nav_state"][:-1])
                   | (s["arming_state"][1:] != s["arming_state"][:-1])]  # fmt: skip
    return np.union1d(np.flatnonzero(change), _decimate(f.ts, np.arange(f.n), STATUS_INTERVAL_US, slots, "status"))


def _vehicle_status(f: _Flight, rows: np.ndarray) -> Values:
    return {k: (v[rows] if isinstance(v, np.ndarray) else v) for k, v in f.status.items()}


def _actuator_outputs(f: _Flight, rows: np.ndarray) -> Values:
    out = np.zeros((rows.size, 16))
    out[:, :4] = f.rotor_commands[rows]
    return {"timestamp": f.ts[rows], "noutputs": 4, "output": out}


def _battery_status(f: _Flight, rows: np.ndarray) -> Values:
    from quadcosim.controller.groundstation.battery import Battery

    c = f._carry
    if c.battery is None:
        c.battery = Battery()
    battery = c.battery
    p = battery.params
    # Σ Ω³ integrated over time, so each update drains at the interval's mean shaft power
    cube, integral = f.work
    t, acc = f.t[rows], integral[rows]
    if c.battery_row is None:
        mean = np.r_[cube[rows[0]], np.diff(acc) / np.maximum(np.diff(t), 1e-12)]
    else:
        mean = np.diff(np.r_[c.battery_row[1], acc]) / np.maximum(np.diff(np.r_[c.battery_row[0], t]), 1e-12)
    c.battery_row = (float(t[-1]), float(acc[-1]))
    n = rows.size
    volt, curr, used, left, t_left = (np.empty(n) for _ in range(5))
    for k in range(n):
        s = battery.update(float(t[k]), np.full(4, (mean[k] / 4.0) ** (1.0 / 3.0)))
        volt[k], curr[k], used[k], left[k], t_left[k] = s.voltage, s.current, s.consumed, s.remaining, s.time_remaining
    warning = np.zeros(n, dtype=np.uint8)
    for threshold, level in BATTERY_THRESHOLDS:
        warning[left < threshold] = level
    cells = np.zeros((n, 14))
    cells[:, : p.cells] = (volt / p.cells)[:, None]
    return {
        "timestamp": f.ts[rows], "connected": True, "voltage_v": volt, "voltage_filtered_v": volt,
        "current_a": curr, "current_filtered_a": curr, "current_average_a": curr, "discharged_mah": used * 1000.0,
        "remaining": left, "time_remaining_s": np.where(np.isfinite(t_left), t_left, np.nan),
        "temperature": np.nan, "cell_count": p.cells, "capacity": round(p.capacity * 1000.0), "id": 1,
        "voltage_cell_v": cells, "warning": warning,
    }  # fmt: skip


def _position_setpoint(f: _Flight, rows: np.ndarray) -> Values:
    ref = f.cols(("x_ref", "y_ref", "z_ref", "psi_ref"), hold=True)[rows]
    out: Values = {"timestamp": f.ts[rows], "x": ref[:, 0], "y": ref[:, 1], "z": ref[:, 2], "yaw": ref[:, 3]}
    for axis in ("vx", "vy", "vz"):
        # PX4: NaN where the axis is not controlled in velocity
        out[axis] = f.col(f"{axis}_ref", hold=True)[rows] if f.has(f"{axis}_ref") else np.nan
    return out


def _attitude_setpoint(f: _Flight, rows: np.ndarray) -> Values:
    ref = f.cols(("phi_ref", "theta_ref", "psi_ref"), hold=True)[rows]
    out: Values = {"timestamp": f.ts[rows], "roll_body": ref[:, 0], "pitch_body": ref[:, 1], "yaw_body": ref[:, 2],
                   "q_d": _euler_quaternion(ref[:, 0], ref[:, 1], ref[:, 2])}
    if f.has("U1"):
        # collective thrust normalised by the four rotors' maximum, b·Ω_max² each; body z is down
        thrust = np.zeros((rows.size, 3))
        thrust[:, 2] = -f.col("U1", hold=True)[rows] / (4.0 * f.params.b * f.params.omega_max**2)
        out["thrust_body"] = thrust
    return out


@dataclass(frozen=True)
class _Topic:
    """A logged topic: its layout, logging interval [µs], contents, the columns it needs,
    (vehicle_status) its own rows instead of the interval's, and whether the vehicle logs it."""

    layout: TopicLayout
    interval_us: int
    build: Callable[[_Flight, np.ndarray], Values]
    needs: tuple[str, ...] = ()
    rows: Callable[[_Flight, dict], np.ndarray] | None = None
    when: Callable[[_Vehicle], bool] = lambda v: True


def _flown(f: _Flight) -> _State:
    return f.flown if f.flown is not None else f.truth


def _truth(f: _Flight) -> _State:
    return f.truth


def _estimated(v: _Vehicle) -> bool:
    return v.estimated


def _has_rotors(v: _Vehicle) -> bool:
    return v.rotor_prefix is not None


TOPICS: tuple[_Topic, ...] = (
    _Topic(TopicLayout.of("sensor_combined", SENSOR_COMBINED), FAST_INTERVAL_US, _sensor_combined,
           ("p", "q", "r", "acc_x", "acc_y", "acc_z")),
    _Topic(TopicLayout.of("vehicle_attitude", VEHICLE_ATTITUDE), FAST_INTERVAL_US, _attitude(_flown)),
    _Topic(TopicLayout.of("vehicle_angular_velocity", VEHICLE_ANGULAR_VELOCITY), FAST_INTERVAL_US, _angular_velocity,
           ("p", "q", "r")),
    _Topic(TopicLayout.of("vehicle_local_position", VEHICLE_LOCAL_POSITION), 20_000, _local_position(_flown)),
    _Topic(TopicLayout.of("vehicle_local_position_setpoint", VEHICLE_LOCAL_POSITION_SETPOINT), 20_000,
           _position_setpoint, ("x_ref", "y_ref", "z_ref", "psi_ref")),
    _Topic(TopicLayout.of("vehicle_attitude_setpoint", VEHICLE_ATTITUDE_SETPOINT), 20_000, _attitude_setpoint,
           ("phi_ref", "theta_ref", "psi_ref")),
    _Topic(TopicLayout.of("actuator_outputs", ACTUATOR_OUTPUTS), 20_000, _actuator_outputs, when=_has_rotors),
    _Topic(TopicLayout.of("vehicle_attitude_groundtruth", VEHICLE_ATTITUDE), 20_000, _attitude(_truth),
           when=_estimated),
    _Topic(TopicLayout.of("vehicle_local_position_groundtruth", VEHICLE_LOCAL_POSITION), 20_000,
           _local_position(_truth), when=_estimated),
    _Topic(TopicLayout.of("vehicle_global_position", VEHICLE_GLOBAL_POSITION), 100_000, _global_position(_flown)),
    _Topic(TopicLayout.of("vehicle_global_position_groundtruth", VEHICLE_GLOBAL_POSITION), 100_000,
           _global_position(_truth), when=_estimated),
    _Topic(TopicLayout.of("vehicle_gps_position", VEHICLE_GPS_POSITION), 100_000, _gps_position),
    _Topic(TopicLayout.of("battery_status", BATTERY_STATUS), 1_000_000, _battery_status, when=_has_rotors),
    _Topic(TopicLayout.of("vehicle_status", VEHICLE_STATUS), STATUS_INTERVAL_US, _vehicle_status, rows=_status_rows),
)  # fmt: skip


# --------------------------------------------------------------------------------------------
# writing


def _decimate(ts: np.ndarray, rows: np.ndarray, interval_us: int, slots: dict[object, int], key: object) -> np.ndarray:
    """The rows of ``rows`` that open a new ``interval_us`` slot of their timestamps
    (``slots[key]``: the slot of the row before them, updated)."""
    if not rows.size:
        return rows
    slot = ts[rows] // np.uint64(interval_us)
    prev = slots.get(key)
    opens = np.r_[prev is None or int(slot[0]) != prev, slot[1:] != slot[:-1]]
    slots[key] = int(slot[-1])
    return rows[opens]


def _records(topics: list[tuple[int, _Topic]], f: _Flight, rows: np.ndarray) -> np.ndarray:
    """One packed record per row holding a ``D`` message of each topic (same rows, one after another)."""
    dtype = np.dtype([(t.layout.name, t.layout.dtype()) for _, t in topics])
    out = np.zeros(rows.size, dtype=dtype)
    for msg_id, t in topics:
        sub = out[t.layout.name]
        sub["_msg_size"] = sub.dtype.itemsize - 3
        sub["_msg_type"] = ord("D")
        sub["_msg_id"] = msg_id
        for name, value in t.build(f, rows).items():
            sub[name] = value
    return out


def _parameters(v: _Vehicle) -> list[bytes]:
    from quadcosim.controller.groundstation.battery import BatteryParams

    bat = BatteryParams()
    params: list[tuple[str, int | float]] = [
        ("MAV_SYS_ID", v.vehicle.sysid), ("MAV_TYPE", MAV_TYPE_QUADROTOR), ("SYS_HITL", 1),
        ("SDLOG_UTC_OFFSET", 0), ("BAT1_N_CELLS", bat.cells), ("BAT1_CAPACITY", bat.capacity * 1000.0),
        ("BAT1_V_CHARGED", bat.v_full), ("BAT1_V_EMPTY", bat.v_empty),
    ]  # fmt: skip
    s = v.scenario
    if s is not None:
        # the co-simulation's own settings (not PX4 parameters): QCS_ prefix
        params += [("QCS_DT", float(s.dt)), ("QCS_DECIMATION", int(s.results.decimation))]
        if s.seed < 2**31:  # a ULog parameter is an int32; the INFO message "seed" holds any seed
            params.append(("QCS_SEED", int(s.seed)))
        if v.vehicle.role != "obstacle":
            params += [("MPC_XY_CRUISE", float(s.path.speed)), ("MPC_XY_VEL_MAX", float(s.path.velocity_limit))]
    return [parameter(name, value) for name, value in params]


def _infos(v: _Vehicle) -> list[bytes]:
    veh, s = v.vehicle, v.scenario
    definition = v.vehicle_definition()
    run = s.name if s is not None else "unknown"
    items: list[tuple[str, str | int | float]] = [
        ("sys_name", "quadcosim"),
        ("ver_hw", Path(definition).stem if definition else "unknown"),
        ("ver_sw", _version()),
        ("sys_uuid", uuid.uuid5(uuid.NAMESPACE_URL, f"quadcosim:{run}:{veh.sysid}:{veh.name}").hex),
        ("time_ref_utc", 0),  # PX4: the UTC offset [s] of the local time; the clock is UTC
        ("vehicle_name", veh.name), ("vehicle_role", veh.role), ("scenario", run),
    ]  # fmt: skip
    if s is not None:
        items += [("sim_epoch_utc", s.epoch.isoformat()), ("seed", str(s.seed))]
    return [info(k, val) for k, val in items]


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("quadcosim")
    except PackageNotFoundError:
        return "unknown"


def _disturbances(v: _Vehicle) -> list[tuple[int, bytes]]:
    """(timestamp, ``L`` message) of the disturbances on this vehicle, in the scenario's order."""
    out = []
    if v.scenario is not None:
        for d in v.scenario.disturbances:
            if d.vehicle != v.vehicle.name:
                continue
            ts = max(round(d.time * 1e6), 1)
            text = (f"disturbance: {d.kind}, force {list(d.force)} N (NED), torque {list(d.torque)} N*m (body), "
                    f"for {d.duration:g} s")
            out.append((ts, logged_string(ts, text, LOG_WARNING)))
    return out


@dataclass
class _Part:
    """Messages that go in between the base records: ``pos`` the number of base records before
    each (over the whole file), ``rank`` the order of parts at one place, ``seq`` the order
    within the part, ``recs`` a packed record array or a list of messages."""

    pos: np.ndarray
    rank: int
    seq: np.ndarray
    recs: np.ndarray | list[bytes]

    def take(self, sel: np.ndarray) -> _Part:
        recs = self.recs[sel] if isinstance(self.recs, np.ndarray) else [self.recs[i] for i in np.flatnonzero(sel)]
        return _Part(self.pos[sel], self.rank, self.seq[sel], recs)

    def join(self, other: _Part) -> _Part:
        recs = (np.concatenate((self.recs, other.recs)) if isinstance(self.recs, np.ndarray)
                else [*self.recs, *other.recs])  # fmt: skip
        return _Part(np.r_[self.pos, other.pos], self.rank, np.r_[self.seq, other.seq], recs)


def _fold(base: np.ndarray, recs: np.ndarray, p0: int, k: int) -> tuple[np.ndarray, Callable[[np.ndarray], np.ndarray]]:
    """The base records with ``recs`` before base records p0, p0 + k, … (after every k-th from
    p0 on), as bytes (block copies); and the byte offset of the point before base record p
    after the folded records there, for the other inserts."""
    n, f_size, g_size, m = base.size, base.dtype.itemsize, recs.dtype.itemsize, recs.size
    # opaque records: a copy is one memcpy per record, not one per field
    b = base.view(f"V{f_size}")[:, None].view(np.uint8) if n else np.zeros((0, f_size), np.uint8)
    r = recs.view(f"V{g_size}")[:, None].view(np.uint8)
    out = np.empty(n * f_size + m * g_size, dtype=np.uint8)
    head = p0 * f_size
    out[:head] = b[:p0].ravel()
    full, block = m - 1, g_size + k * f_size
    blocks = out[head : head + full * block].reshape(full, block)
    blocks[:, :g_size] = r[:full]
    blocks[:, g_size:] = b[p0 : p0 + full * k].reshape(full, k * f_size)
    at = head + full * block
    out[at : at + g_size] = r[full]
    out[at + g_size :] = b[p0 + full * k :].ravel()

    def offset(p: np.ndarray) -> np.ndarray:
        p = p.astype(np.int64)
        return p * f_size + np.clip(np.floor_divide(p - p0, k) + 1, 0, m) * g_size

    return out, offset


def _interleave(base: np.ndarray, parts: list[_Part], b0: int) -> list[bytes | memoryview]:
    """The base records (``b0`` before them in the file) with the parts' messages at their places
    (all before or right after these base records): at one place the parts in rank order, within
    a part in ``seq`` order. The part of rank 0, when its places are evenly spaced, is folded in
    by block copies (it comes first at its places); the others go in one by one."""
    parts = [p for p in parts if p.pos.size]
    fold = next((p for p in parts if p.rank == 0 and isinstance(p.recs, np.ndarray)), None)
    if fold is not None:
        local = fold.pos - b0
        k = int(local[1] - local[0]) if local.size > 1 else 1
        if k < 1 or (local.size > 2 and np.any(np.diff(local) != k)):
            fold = None
    if fold is not None:
        parts = [p for p in parts if p is not fold]
        stream, offset = _fold(base, fold.recs, int(local[0]), k)
    else:
        stream, size = base.view(np.uint8) if base.size else np.zeros(0, np.uint8), base.dtype.itemsize

        def offset(p: np.ndarray) -> np.ndarray:
            return p.astype(np.int64) * size

    if not parts:
        return [memoryview(stream)]
    where = np.concatenate([offset(p.pos - b0) for p in parts])
    rank = np.concatenate([np.full(p.pos.size, p.rank) for p in parts])
    seq = np.concatenate([p.seq for p in parts])
    which = np.concatenate([np.full(p.pos.size, g) for g, p in enumerate(parts)])
    index = np.concatenate([np.arange(p.pos.size) for p in parts])
    order = np.lexsort((seq, rank, where))
    blobs = [(p.recs.tobytes(), p.recs.dtype.itemsize) if isinstance(p.recs, np.ndarray) else (p.recs, 0) for p in parts]
    view = memoryview(stream)
    chunks: list[bytes | memoryview] = []
    done = 0
    for at, g, j in zip(where[order].tolist(), which[order].tolist(), index[order].tolist()):
        if at > done:
            chunks.append(view[done:at])
            done = at
        blob, size = blobs[g]
        chunks.append(blob[j * size : (j + 1) * size] if size else blob[j])
    chunks.append(view[done:])
    return chunks


class _Regularity:
    """Whether a part's places over the whole file are one after every k-th base record from the
    first on (1, 1 + k, …, as a decimated topic group of uniformly sampled telemetry gives), and
    how many there are; the data section folds the biggest such part first at its places."""

    def __init__(self) -> None:
        self.count = 0
        self.first = self.second = self.last = None
        self.even = True

    def add(self, pos: np.ndarray) -> None:
        if not pos.size:
            return
        p = pos.tolist()
        if self.first is None:
            self.first = p[0]
        seq = ([self.last] if self.last is not None else []) + p
        if self.second is None and len(seq) > 1:
            self.second = seq[1]
        if self.second is not None and len(seq) > 1:
            self.even = self.even and bool(np.all(np.diff(seq) == self.second - self.first))
        self.count += len(p)
        self.last = p[-1]

    def stride(self, n: int) -> int | None:
        if self.count == 0 or self.first != 1:
            return None
        k = self.second - self.first if self.count > 1 else max(n, 1)
        if k < 1 or self.count != -(-n // k) or (self.count > 1 and not self.even):
            return None
        return k


def _data_section(fh, v: _Vehicle, blocks, topics: list[tuple[int, _Topic]], first: int | None) -> int | None:
    """Write the data section of the vehicle's blocks of telemetry rows to ``fh``; return the
    group that comes first at its places over the whole file (see :class:`_Regularity`).

    The base records (the fast topics, one per row of a 4 ms slot) go in order; every other
    topic goes in after the base record of the row it belongs to, topics of one interval sampled
    on the same rows together, then the mode strings and the disturbances, then the sync
    markers. At one place: the group ``first`` (None: the first group), then the groups in
    :data:`TOPICS` order. What falls at the edge of a block waits for the next one, whose
    messages may go there before it."""
    fast = [(i, t) for i, t in topics if t.interval_us == FAST_INTERVAL_US and t.rows is None]
    in_base = {i for i, _ in fast}
    groups: dict[object, list[tuple[int, _Topic]]] = {}
    for i, t in topics:
        if i not in in_base:
            groups.setdefault(t.rows if t.rows is not None else t.interval_us, []).append((i, t))
    keys = list(groups)
    order = list(range(len(keys)))
    if first is not None:
        order = [first, *(g for g in order if g != first)]
    rank = {g: r for r, g in enumerate(order)}
    strings_rank, syncs_rank = len(keys), len(keys) + 1
    regular = [_Regularity() for _ in keys]
    counts = [0] * len(keys)
    disturbances = _disturbances(v)
    waiting = [(ts, 2**62 + i, msg) for i, (ts, msg) in enumerate(disturbances)]  # (stamp, seq, message)
    next_sync = SYNC_INTERVAL_US
    held: dict[int, _Part] = {}
    carry = _Carry()
    nbase = 0

    def emit(f: _Flight) -> None:
        nonlocal nbase, next_sync, waiting
        slots = carry.slots
        base_rows = _decimate(f.ts, np.arange(f.n), FAST_INTERVAL_US, slots, "base")
        base = _records(fast, f, base_rows)
        base_ts = f.ts[base_rows]
        b0 = nbase
        parts: list[_Part] = []
        for g, key in enumerate(keys):
            rows = key(f, slots) if callable(key) else _decimate(f.ts, base_rows, key, slots, key)
            if not rows.size:
                continue
            pos = b0 + np.searchsorted(base_ts, f.ts[rows], side="right")
            regular[g].add(pos)
            parts.append(_Part(pos, rank[g], counts[g] + np.arange(rows.size), _records(groups[key], f, rows)))
            counts[g] += rows.size
        changes = f.nav_states[1]
        if changes:
            stamps = np.array([int(f.ts[r]) for r, _ in changes], dtype=np.uint64)
            msgs = [logged_string(int(f.ts[r]), f"mode: {mode}") for r, mode in changes]
            parts.append(_Part(b0 + np.searchsorted(base_ts, stamps, side="right"), strings_rank,
                               carry.changes + np.arange(len(changes)), msgs))  # fmt: skip
        if base_ts.size:
            last = int(base_ts[-1])
            due = [w for w in waiting if w[0] < last]  # placed: a base record after them is here
            waiting = [w for w in waiting if w[0] >= last]
            if due:
                stamps = np.array([w[0] for w in due], dtype=np.uint64)
                parts.append(_Part(b0 + np.searchsorted(base_ts, stamps, side="right"), strings_rank,
                                   np.array([w[1] for w in due]), [w[2] for w in due]))  # fmt: skip
            if next_sync <= last:
                syncs = np.arange(next_sync, last + 1, SYNC_INTERVAL_US, dtype=np.uint64)
                next_sync = int(syncs[-1]) + SYNC_INTERVAL_US
                parts.append(_Part(b0 + np.searchsorted(base_ts, syncs, side="left"), syncs_rank,
                                   syncs.astype(np.int64), [sync()] * syncs.size))  # fmt: skip
        f.close()
        nbase = b1 = b0 + base_rows.size
        parts = _merge([*held.values(), *parts])
        held.clear()
        now = []
        for p in parts:  # what goes after this block's last base record may be joined by the next block's
            edge = p.pos == b1
            if edge.any():
                held[p.rank] = p.take(edge)
            now.append(p.take(~edge) if edge.any() else p)
        fh.writelines(_interleave(base, now, b0))

    pending: dict[str, np.ndarray] | None = None
    prev: dict[str, float] | None = None
    for block in blocks:
        if not len(block["t"]):
            continue
        ts = _keys(block["t"])
        keep = _advancing(ts, carry.before)
        carry.before = max(carry.before, int(ts.max()))
        if not keep.all():
            block = {k: a[keep] for k, a in block.items()}
            if not len(block["t"]):
                continue
        if pending is not None:
            emit(_Flight(v, pending, carry, prev, {k: a[0] for k, a in block.items() if a.dtype.kind == "f"}))
            prev = carry.last
        pending = block
    emit(_Flight(v, pending, carry, prev, None))
    # the end: what waited for a later base record, then the sync markers up to the last row
    tail = list(held.values())
    if waiting:
        tail.append(_Part(np.full(len(waiting), nbase), strings_rank, np.array([w[1] for w in waiting]),
                          [w[2] for w in waiting]))  # fmt: skip
    syncs = np.arange(next_sync, v.timeline.ts_last + 1, SYNC_INTERVAL_US, dtype=np.uint64)
    if syncs.size:
        tail.append(_Part(np.full(syncs.size, nbase), syncs_rank, syncs.astype(np.int64), [sync()] * syncs.size))
    fh.writelines(_interleave(np.zeros(0, dtype=[("_", "u1")]), _merge(tail), nbase))
    strides = {g: r.stride(nbase) for g, r in enumerate(regular)}
    candidates = [g for g, k in strides.items() if k is not None]
    return max(candidates, key=lambda g: counts[g]) if candidates else None


def _merge(parts: list[_Part]) -> list[_Part]:
    """Parts of one rank joined (held ones first: they come earlier)."""
    out: dict[int, _Part] = {}
    for p in parts:
        out[p.rank] = out[p.rank].join(p) if p.rank in out else p
    return list(out.values())


#: the numeric columns a ULog reads (those the vehicle has), and its text column
def _columns(vehicle: VehicleRun) -> list[str]:
    return [*vehicle.data, *(["mode"] if "mode" in vehicle.text else [])]


def write_ulog(path: str | Path, vehicle: VehicleRun, scenario: Scenario | None, block_rows: int | None = None) -> Path:
    """Write the PX4 ULog of ``vehicle`` to ``path`` (its folder is created); returns the path.

    ``scenario`` gives the home of the NED frame (the default home without one), the vehicle
    definition, the UTC date of simulation time 0 and the parameters; see the module docstring
    for the topics, rates and clock. The telemetry is read block by block (READ_ROWS rows of a
    Parquet row group, or ``block_rows`` rows, at a time) after one pass over its time column, so the
    writer's memory does not grow with the flight.

    Raises
    ------
    ValueError
        The telemetry has no time, position, velocity or attitude columns, or its time is not finite.
    """
    from quadcosim.results.blocks import vehicle_blocks

    path = Path(path)
    missing = [c for c in ("t", "x", "y", "z", "vx", "vy", "vz") if c not in vehicle.data]
    if missing:
        raise ValueError(f"vehicle {vehicle.name}: telemetry lacks {', '.join(missing)}, a ULog needs them")
    try:
        timeline = _timeline(b["t"] for b in vehicle_blocks(vehicle, ["t"], block_rows))
    except ValueError as exc:
        raise ValueError(f"vehicle {vehicle.name}: {exc}") from None
    if timeline.dropped:
        log.warning("vehicle %s: %d telemetry rows whose time does not advance are left out of the ULog",
                    vehicle.name, timeline.dropped)
    v = _Vehicle(vehicle, scenario, timeline)
    topics = [t for t in TOPICS if v.has(*t.needs) and t.when(v)]
    ids = list(enumerate(topics))
    head = [file_header(timeline.ts0), flag_bits(), *(t.layout.format() for t in topics), *_infos(v), *_parameters(v),
            *(subscription(i, t.layout.name) for i, t in ids)]  # fmt: skip
    path.parent.mkdir(parents=True, exist_ok=True)
    first = None
    while True:
        with open(path, "wb") as fh:
            fh.write(b"".join(head))
            found = _data_section(fh, v, vehicle_blocks(vehicle, _columns(vehicle), block_rows), ids, first)
        if found in (first, None) or (first is None and found == 0):
            return path
        first = found  # another group comes first at its places (irregular telemetry): write again
