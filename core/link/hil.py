"""The HIL link codec: PX4's simulator ↔ autopilot MAVLink messages to and from SI values.

No sockets here: bytes in, SI values out, and back. Both ends of the link use this module —
the gateway (simulator side) and the controller's autopilot (autopilot side).

Wire conventions (MAVLink 2, ``common`` dialect)
-----------------------------------------------
* The autopilot of vehicle ``i`` sends as system ``i + 1``, component 1
  (:data:`AUTOPILOT_COMPONENT_ID`).
* The simulator of vehicle ``i`` sends as system ``i + 1``, component 200
  (:data:`SIMULATOR_COMPONENT_ID`, ``MAV_COMP_ID_IMU``): PX4's own simulators (the Gazebo
  MAVLink plugin, jMAVSim) send their HIL messages as component 200, so a real PX4 sees the
  same source it sees from them. Using the vehicle's system id (PX4's plugins use 1) lets one
  capture tell several vehicles apart.
* Messages: ``HIL_SENSOR`` (107), ``HIL_GPS`` (113), ``HIL_STATE_QUATERNION`` (115) and
  ``HEARTBEAT`` (0) from the simulator; ``HIL_ACTUATOR_CONTROLS`` (93) and ``HEARTBEAT`` from
  the autopilot.

Units: SI in every Python value here (m, m/s, m/s², rad, rad/s, Pa, K, T); the MAVLink units
(hPa, °C, gauss, degE7, mm, cm/s, cdeg, mG, µs) appear only in the packed bytes. Body axes
are FRD, world axes NED, quaternions body→NED with the scalar first.

Fast path
---------
Messages are packed and unpacked with precompiled :mod:`struct` layouts and the CRC is
computed with :func:`binascii.crc_hqx` on bit-reversed bytes (CRC-16/MCRF4XX is the
bit-reflected form of the CRC-CCITT that ``crc_hqx`` computes); the tests check every
encoder byte for byte against pymavlink's and every decoder against pymavlink's parser.
The dialect table (CRC extra byte and payload length of every ``common`` message) is taken
from pymavlink, so frames of messages we do not use are still validated and counted.
"""

from __future__ import annotations

import binascii
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pymavlink.dialects.v20 import common as _mavlink

from quadcosim.core.geo import DEFAULT_HOME, Home, geodetic_to_ned, ned_to_geodetic

# -- identifiers -------------------------------------------------------------------------------

AUTOPILOT_COMPONENT_ID = _mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
SIMULATOR_COMPONENT_ID = _mavlink.MAV_COMP_ID_IMU  # 200, as PX4's simulators send HIL

MSG_HEARTBEAT = 0
MSG_HIL_ACTUATOR_CONTROLS = 93
MSG_HIL_SENSOR = 107
MSG_HIL_GPS = 113
MSG_HIL_STATE_QUATERNION = 115

#: ``HIL_SENSOR.fields_updated`` groups as PX4 reads them.
FIELDS_ACCEL = 0x7
FIELDS_GYRO = 0x38
FIELDS_MAG = 0x1C0
FIELDS_BARO = 0x1A00  # abs_pressure | pressure_alt | temperature
FIELDS_DIFF_PRESSURE = 0x400
FIELDS_ALL = FIELDS_ACCEL | FIELDS_GYRO | FIELDS_MAG | FIELDS_BARO | FIELDS_DIFF_PRESSURE

#: ``HIL_ACTUATOR_CONTROLS.flags`` bit 0: the autopilot runs in lockstep.
FLAG_LOCKSTEP = _mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
MODE_FLAG_SAFETY_ARMED = _mavlink.MAV_MODE_FLAG_SAFETY_ARMED
MODE_FLAG_HIL_ENABLED = _mavlink.MAV_MODE_FLAG_HIL_ENABLED

GRAVITY = 9.80665  # m/s² per g (the "G" of the mG unit)
GAUSS = 1e-4  # T per gauss
CELSIUS_ZERO = 273.15  # K

_STX_V2 = 0xFD
_IFLAG_SIGNED = 0x01
_SIGNATURE_LEN = 13

# -- CRC-16/MCRF4XX at C speed ------------------------------------------------------------------

#: every byte value with its bits in reverse order (a translation table)
BIT_REVERSE = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))


def x25_crc(data: bytes | bytearray | memoryview, extra: int | None = None) -> int:
    """MAVLink's CRC-16/MCRF4XX of ``data`` (and the CRC-extra byte if given).

    The reflected CRC equals the bit-reversal of the plain CCITT CRC (poly 0x1021) computed on
    bit-reversed bytes with the (bit-reversed, hence unchanged) seed 0xFFFF.
    """
    crc = binascii.crc_hqx(bytes(data).translate(BIT_REVERSE), 0xFFFF)
    if extra is not None:
        crc = binascii.crc_hqx(BIT_REVERSE[extra : extra + 1], crc)
    return (BIT_REVERSE[crc & 0xFF] << 8) | BIT_REVERSE[crc >> 8]


def _crc_wire_table() -> bytes:
    """Wire bytes (little-endian) of the MAVLink CRC for every value of the plain CCITT CRC of
    the bit-reversed bytes: ``CRC_WIRE[2c : 2c + 2]`` is what follows a frame whose
    ``crc_hqx`` is ``c`` (2 bytes per entry, 128 KiB)."""
    rev = BIT_REVERSE
    out = bytearray(2 * 65536)
    for c in range(65536):
        r = (rev[c & 0xFF] << 8) | rev[c >> 8]
        out[2 * c] = r & 0xFF
        out[2 * c + 1] = r >> 8
    return bytes(out)


CRC_WIRE = _crc_wire_table()


# -- the dialect table ------------------------------------------------------------------------


class _MessageInfo(NamedTuple):
    crc_extra: int
    length: int  # full MAVLink 2 payload length, extensions included


def _dialect_table() -> dict[int, _MessageInfo]:
    return {msgid: _MessageInfo(cls.crc_extra, cls.unpacker.size) for msgid, cls in _mavlink.mavlink_map.items()}


_DIALECT = _dialect_table()

# -- frames -------------------------------------------------------------------------------------


class Frame(NamedTuple):
    """One validated MAVLink frame.

    ``payload`` is zero-padded to the message's full length (MAVLink 2 strips trailing zeros),
    so it can be unpacked with the message's fixed layout. ``raw`` is the frame as received.
    """

    msgid: int
    sysid: int
    compid: int
    seq: int
    payload: bytes
    raw: bytes


_HEADER_V2 = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


class Encoder:
    """Packs MAVLink 2 frames for one source (system, component), numbering them in sequence.

    Parameters
    ----------
    sysid : int
        Source system id (vehicle ``i`` is ``i + 1``), 1..255.
    compid : int
        Source component id (:data:`SIMULATOR_COMPONENT_ID` or :data:`AUTOPILOT_COMPONENT_ID`).
    """

    def __init__(self, sysid: int, compid: int) -> None:
        if not 1 <= int(sysid) <= 255:
            raise ValueError(f"sysid must be in 1..255, got {sysid!r}")
        if not 0 <= int(compid) <= 255:
            raise ValueError(f"compid must be in 0..255, got {compid!r}")
        self.sysid = int(sysid)
        self.compid = int(compid)
        self.seq = 0

    def frame(self, msgid: int, payload: bytes) -> bytes:
        """Wrap a full-length ``payload`` of message ``msgid`` in a MAVLink 2 frame."""
        stripped = payload.rstrip(b"\x00") or payload[:1]
        header = _HEADER_V2.pack(_STX_V2, len(stripped), 0, 0, self.seq, self.sysid, self.compid, msgid & 0xFFFF, msgid >> 16)
        self.seq = (self.seq + 1) & 0xFF
        body = header[1:] + stripped
        crc = binascii.crc_hqx(body.translate(BIT_REVERSE) + BIT_REVERSE[_DIALECT[msgid].crc_extra : _DIALECT[msgid].crc_extra + 1], 0xFFFF)
        return header[:1] + body + _CRC.pack((BIT_REVERSE[crc & 0xFF] << 8) | BIT_REVERSE[crc >> 8])


# -- SI messages ----------------------------------------------------------------------------------


def _f3(v: Sequence[float] | np.ndarray) -> tuple[float, float, float]:
    a, b, c = v
    return float(a), float(b), float(c)


@dataclass(frozen=True, slots=True)
class SensorSample:
    """Content of ``HIL_SENSOR`` in SI.

    Attributes
    ----------
    time_usec : int
        Simulation time stamp [µs].
    accel : ndarray (3,)
        Specific force, body FRD [m/s²] (what an accelerometer reads: −g·ẑ_body at rest).
    gyro : ndarray (3,)
        Body rates, FRD [rad/s].
    mag : ndarray (3,)
        Magnetic field, body FRD [T] (gauss on the wire).
    abs_pressure : float
        Static pressure [Pa] (hPa on the wire).
    diff_pressure : float
        Differential (pitot) pressure [Pa] (hPa on the wire).
    pressure_alt : float
        Barometric altitude [m AMSL].
    temperature : float
        Air temperature [K] (°C on the wire).
    fields_updated : int
        Bit mask of fields that hold new readings (see ``FIELDS_*``).
    sensor_id : int
        Sensor instance (0 = the first).
    """

    time_usec: int
    accel: np.ndarray
    gyro: np.ndarray
    mag: np.ndarray
    abs_pressure: float
    diff_pressure: float
    pressure_alt: float
    temperature: float
    fields_updated: int = FIELDS_ALL
    sensor_id: int = 0


@dataclass(frozen=True, slots=True)
class GpsSample:
    """Content of ``HIL_GPS`` in SI.

    Attributes
    ----------
    time_usec : int
        Time stamp [µs].
    lat, lon : float
        Position [deg] (degE7 on the wire, about 1.1 cm of resolution).
    alt : float
        Altitude [m AMSL] (mm on the wire).
    velocity : ndarray (3,)
        Ground velocity NED [m/s] (cm/s on the wire).
    eph, epv : float
        Horizontal / vertical dilution of precision [-] (×100 on the wire; NaN = unknown).
    fix_type : int
        0–1 no fix, 2 = 2D, 3 = 3D.
    satellites_visible : int
        255 = unknown.
    cog : float
        Course over ground [rad] from north, in [0, 2π) (cdeg on the wire; NaN = unknown).
    yaw : float
        Vehicle heading [rad] from north (NaN = not available, sent as 0).
    sensor_id : int
        GPS instance.
    """

    time_usec: int
    lat: float
    lon: float
    alt: float
    velocity: np.ndarray
    eph: float = 1.0
    epv: float = 1.0
    fix_type: int = 3
    satellites_visible: int = 10
    cog: float = float("nan")
    yaw: float = float("nan")
    sensor_id: int = 0

    def position_ned(self, home: Home = DEFAULT_HOME) -> np.ndarray:
        """Position NED [m] about ``home`` (flat earth)."""
        return np.array(geodetic_to_ned(self.lat, self.lon, self.alt, home))


@dataclass(frozen=True, slots=True)
class StateSample:
    """Content of ``HIL_STATE_QUATERNION`` (ground truth) in SI.

    The wire quantises position to 1e-7 deg (≈1.1 cm north, ≈0.75 cm east at 47°) and 1 mm
    in altitude, velocity to 1 cm/s, acceleration to 1 mG; attitude and rates are floats.

    Attributes
    ----------
    time_usec : int
        Simulation time stamp [µs].
    quaternion : ndarray (4,)
        Attitude, body→NED, (w, x, y, z).
    rates : ndarray (3,)
        Body rates (p, q, r), FRD [rad/s].
    position : ndarray (3,)
        Position NED [m] about the link's home (lat/lon/alt on the wire).
    velocity : ndarray (3,)
        Velocity NED [m/s].
    accel : ndarray (3,)
        Specific force, body FRD [m/s²] (mG on the wire).
    ind_airspeed, true_airspeed : float
        Airspeeds [m/s].
    """

    time_usec: int
    quaternion: np.ndarray
    rates: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    accel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    ind_airspeed: float = 0.0
    true_airspeed: float = 0.0

    @property
    def t(self) -> float:
        """Time stamp [s]."""
        return self.time_usec * 1e-6

    @property
    def euler(self) -> np.ndarray:
        """(φ, θ, ψ) ZYX Euler angles [rad] of :attr:`quaternion`."""
        return quaternion_to_euler(self.quaternion)


class ActuatorControls(NamedTuple):
    """Content of ``HIL_ACTUATOR_CONTROLS`` (a NamedTuple: decoded once per lockstep step).

    Attributes
    ----------
    time_usec : int
        Time stamp of the sensor frame this answers [µs].
    controls : tuple of 16 float
        Normalised actuator outputs; for a quadrotor 0..3 are rotors 1..4 in [0, 1]
        (rotor speed command = control · omega_max).
    mode : int
        ``MAV_MODE_FLAG`` bits; ``MODE_FLAG_SAFETY_ARMED`` set when armed.
    flags : int
        Bit 0 (:data:`FLAG_LOCKSTEP`) when the autopilot runs in lockstep.
    """

    time_usec: int
    controls: tuple[float, ...]
    mode: int
    flags: int

    @property
    def armed(self) -> bool:
        return bool(self.mode & MODE_FLAG_SAFETY_ARMED)

    @property
    def lockstep(self) -> bool:
        return bool(self.flags & FLAG_LOCKSTEP)


@dataclass(frozen=True, slots=True)
class Heartbeat:
    """Content of ``HEARTBEAT`` (MAV_TYPE, MAV_AUTOPILOT, MAV_MODE_FLAG, custom mode, MAV_STATE)."""

    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    mavlink_version: int = 3


# -- conversions ----------------------------------------------------------------------------------


def euler_of_quaternion(w: float, x: float, y: float, z: float) -> tuple[float, float, float]:
    """(φ, θ, ψ) ZYX Euler angles [rad] of the body→NED quaternion (w, x, y, z), on plain floats."""
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return phi, theta, psi


def quaternion_to_euler(q: Sequence[float] | np.ndarray) -> np.ndarray:
    """(φ, θ, ψ) ZYX Euler angles [rad] of the body→NED quaternion ``q`` = (w, x, y, z)."""
    w, x, y, z = (float(v) for v in q)
    return np.array(euler_of_quaternion(w, x, y, z))


def euler_to_quaternion(phi: float, theta: float, psi: float) -> np.ndarray:
    """Body→NED quaternion (w, x, y, z) of ZYX Euler angles (φ roll, θ pitch, ψ yaw) [rad]."""
    cr, sr = math.cos(phi / 2), math.sin(phi / 2)
    cp, sp = math.cos(theta / 2), math.sin(theta / 2)
    cy, sy = math.cos(psi / 2), math.sin(psi / 2)
    return np.array(
        [
            cr * cp * cy + sr * sp * sy,
            sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy,
            cr * cp * sy - sr * sp * cy,
        ]
    )


def clamp_int(value: float, lo: int, hi: int) -> int:
    """Nearest integer of ``value`` within [lo, hi] (NaN → 0)."""
    if lo < value < hi:
        return round(value)
    if value != value:
        return 0
    return hi if value >= hi else lo


def _u16_or_unknown(value: float, scale: float) -> int:
    if not math.isfinite(value) or value < 0:
        return 0xFFFF
    return min(int(round(value * scale)), 0xFFFE)


# -- layouts (field order on the wire: by type size, then as declared; extensions last) -------

_HIL_SENSOR = struct.Struct("<QfffffffffffffIB")
_HIL_GPS = struct.Struct("<QiiiHHHhhhHBBBH")
_HIL_STATE_QUATERNION = struct.Struct("<Q4ffffiiihhhHHhhh")
_HIL_ACTUATOR_CONTROLS = struct.Struct("<QQ16fB")
_HEARTBEAT = struct.Struct("<IBBBBB")

LAYOUTS: dict[int, struct.Struct] = {
    MSG_HEARTBEAT: _HEARTBEAT,
    MSG_HIL_ACTUATOR_CONTROLS: _HIL_ACTUATOR_CONTROLS,
    MSG_HIL_SENSOR: _HIL_SENSOR,
    MSG_HIL_GPS: _HIL_GPS,
    MSG_HIL_STATE_QUATERNION: _HIL_STATE_QUATERNION,
}


# -- simulator side: encode -------------------------------------------------------------------


def encode_hil_sensor(enc: Encoder, s: SensorSample) -> bytes:
    """``HIL_SENSOR`` frame of an SI sensor sample."""
    values = [*_f3(s.accel), *_f3(s.gyro), *_f3(s.mag), s.abs_pressure, s.diff_pressure, s.pressure_alt, s.temperature]
    return encode_hil_sensor_values(enc, s.time_usec, values, s.fields_updated, s.sensor_id)


def encode_hil_sensor_values(enc: Encoder, time_usec: int, v: Sequence[float], fields_updated: int, sensor_id: int = 0) -> bytes:
    """``HIL_SENSOR`` frame from 13 SI values (the fast path of :func:`encode_hil_sensor`).

    ``v`` = accel (3) [m/s²], gyro (3) [rad/s], mag (3) [T], all body FRD; abs_pressure [Pa],
    diff_pressure [Pa], pressure_alt [m], temperature [K].
    """
    payload = _HIL_SENSOR.pack(
        time_usec, v[0], v[1], v[2], v[3], v[4], v[5], v[6] / GAUSS, v[7] / GAUSS, v[8] / GAUSS,
        v[9] * 0.01, v[10] * 0.01, v[11], v[12] - CELSIUS_ZERO, fields_updated, sensor_id,
    )  # fmt: skip
    return enc.frame(MSG_HIL_SENSOR, payload)


def encode_hil_gps(enc: Encoder, g: GpsSample) -> bytes:
    """``HIL_GPS`` frame of an SI GPS sample."""
    vn, ve, vd = _f3(g.velocity)
    ground_speed = math.hypot(vn, ve)
    if math.isfinite(g.cog):
        cog = int(round(math.degrees(g.cog) * 100.0)) % 36000
    else:
        cog = 0xFFFF
    if math.isfinite(g.yaw):
        yaw = int(round(math.degrees(g.yaw) * 100.0)) % 36000 or 36000  # 0 means "not available"
    else:
        yaw = 0
    payload = _HIL_GPS.pack(
        g.time_usec,
        clamp_int(g.lat * 1e7, -(2**31), 2**31 - 1),
        clamp_int(g.lon * 1e7, -(2**31), 2**31 - 1),
        clamp_int(g.alt * 1e3, -(2**31), 2**31 - 1),
        _u16_or_unknown(g.eph, 100.0),
        _u16_or_unknown(g.epv, 100.0),
        _u16_or_unknown(ground_speed, 100.0),
        clamp_int(vn * 100.0, -32768, 32767),
        clamp_int(ve * 100.0, -32768, 32767),
        clamp_int(vd * 100.0, -32768, 32767),
        cog,
        g.fix_type,
        g.satellites_visible,
        g.sensor_id,
        yaw,
    )
    return enc.frame(MSG_HIL_GPS, payload)


def encode_hil_state_quaternion(enc: Encoder, s: StateSample, home: Home = DEFAULT_HOME) -> bytes:
    """``HIL_STATE_QUATERNION`` frame of an SI ground-truth sample (position NED about ``home``)."""
    return encode_hil_state_values(
        enc, s.time_usec, [float(v) for v in s.quaternion], _f3(s.rates), _f3(s.position), _f3(s.velocity),
        _f3(s.accel), home, s.ind_airspeed, s.true_airspeed,
    )  # fmt: skip


def encode_hil_state_values(
    enc: Encoder,
    time_usec: int,
    quaternion: Sequence[float],
    rates: Sequence[float],
    position: Sequence[float],
    velocity: Sequence[float],
    accel: Sequence[float],
    home: Home = DEFAULT_HOME,
    ind_airspeed: float = 0.0,
    true_airspeed: float = 0.0,
) -> bytes:
    """``HIL_STATE_QUATERNION`` frame from SI values (the fast path of :func:`encode_hil_state_quaternion`).

    quaternion body→NED (w, x, y, z); rates body FRD [rad/s]; position NED [m] about ``home``;
    velocity NED [m/s]; accel specific force body FRD [m/s²]; airspeeds [m/s].
    """
    qw, qx, qy, qz = quaternion
    lat, lon, alt = ned_to_geodetic(position[0], position[1], position[2], home)
    k = 1000.0 / GRAVITY
    payload = _HIL_STATE_QUATERNION.pack(
        time_usec, qw, qx, qy, qz, rates[0], rates[1], rates[2],
        clamp_int(lat * 1e7, -(2**31), 2**31 - 1),
        clamp_int(lon * 1e7, -(2**31), 2**31 - 1),
        clamp_int(alt * 1e3, -(2**31), 2**31 - 1),
        clamp_int(velocity[0] * 100.0, -32768, 32767),
        clamp_int(velocity[1] * 100.0, -32768, 32767),
        clamp_int(velocity[2] * 100.0, -32768, 32767),
        clamp_int(ind_airspeed * 100.0, 0, 0xFFFF),
        clamp_int(true_airspeed * 100.0, 0, 0xFFFF),
        clamp_int(accel[0] * k, -32768, 32767),
        clamp_int(accel[1] * k, -32768, 32767),
        clamp_int(accel[2] * k, -32768, 32767),
    )  # fmt: skip
    return enc.frame(MSG_HIL_STATE_QUATERNION, payload)


def encode_heartbeat(enc: Encoder, hb: Heartbeat) -> bytes:
    """``HEARTBEAT`` frame."""
    payload = _HEARTBEAT.pack(hb.custom_mode, hb.type, hb.autopilot, hb.base_mode, hb.system_status, hb.mavlink_version)
    return enc.frame(MSG_HEARTBEAT, payload)


#: The simulator's heartbeat: a quadrotor without an autopilot of its own, active.
SIMULATOR_HEARTBEAT = Heartbeat(
    type=_mavlink.MAV_TYPE_QUADROTOR,
    autopilot=_mavlink.MAV_AUTOPILOT_INVALID,
    base_mode=0,
    custom_mode=0,
    system_status=_mavlink.MAV_STATE_ACTIVE,
)


def decode_hil_actuator_controls(payload: bytes) -> ActuatorControls:
    """SI content of a (zero-padded) ``HIL_ACTUATOR_CONTROLS`` payload."""
    values = _HIL_ACTUATOR_CONTROLS.unpack(payload)
    return ActuatorControls(time_usec=values[0], controls=values[2:18], mode=values[18], flags=values[1])


def decode_heartbeat(payload: bytes) -> Heartbeat:
    """Content of a (zero-padded) ``HEARTBEAT`` payload."""
    custom_mode, type_, autopilot, base_mode, status, version = _HEARTBEAT.unpack(payload)
    return Heartbeat(type_, autopilot, base_mode, custom_mode, status, version)


# -- autopilot side: decode and answer ----------------------------------------------------------


def decode_hil_sensor(payload: bytes) -> SensorSample:
    """SI content of a (zero-padded) ``HIL_SENSOR`` payload."""
    v = _HIL_SENSOR.unpack(payload)
    return SensorSample(
        time_usec=v[0],
        accel=np.array(v[1:4]),
        gyro=np.array(v[4:7]),
        mag=np.array(v[7:10]) * GAUSS,
        abs_pressure=v[10] * 100.0,
        diff_pressure=v[11] * 100.0,
        pressure_alt=v[12],
        temperature=v[13] + CELSIUS_ZERO,
        fields_updated=v[14],
        sensor_id=v[15],
    )


def decode_hil_gps(payload: bytes) -> GpsSample:
    """SI content of a (zero-padded) ``HIL_GPS`` payload."""
    t, lat, lon, alt, eph, epv, _vel, vn, ve, vd, cog, fix, sats, sid, yaw = _HIL_GPS.unpack(payload)
    return GpsSample(
        time_usec=t,
        lat=lat * 1e-7,
        lon=lon * 1e-7,
        alt=alt * 1e-3,
        velocity=np.array([vn, ve, vd]) * 0.01,
        eph=float("nan") if eph == 0xFFFF else eph * 0.01,
        epv=float("nan") if epv == 0xFFFF else epv * 0.01,
        fix_type=fix,
        satellites_visible=sats,
        cog=float("nan") if cog == 0xFFFF else math.radians(cog * 0.01),
        yaw=float("nan") if yaw == 0 else math.radians((yaw % 36000) * 0.01),
        sensor_id=sid,
    )


def decode_hil_state_quaternion(payload: bytes, home: Home = DEFAULT_HOME) -> StateSample:
    """SI content of a (zero-padded) ``HIL_STATE_QUATERNION`` payload; position NED about ``home``."""
    v = _HIL_STATE_QUATERNION.unpack(payload)
    x, y, z = geodetic_to_ned(v[8] * 1e-7, v[9] * 1e-7, v[10] * 1e-3, home)
    g = GRAVITY * 1e-3
    return StateSample(
        time_usec=v[0],
        quaternion=np.array(v[1:5]),
        rates=np.array(v[5:8]),
        position=np.array([x, y, z]),
        velocity=np.array(v[11:14]) * 0.01,
        accel=np.array(v[16:19]) * g,
        ind_airspeed=v[14] * 0.01,
        true_airspeed=v[15] * 0.01,
    )


def encode_hil_actuator_controls(
    enc: Encoder, time_usec: int, controls: Sequence[float], armed: bool = True, lockstep: bool = True
) -> bytes:
    """``HIL_ACTUATOR_CONTROLS`` frame answering the sensor frame stamped ``time_usec`` [µs].

    Parameters
    ----------
    controls : sequence of up to 16 float
        Normalised outputs; for a quadrotor the four rotors in [0, 1] (the gateway clamps).
    armed : bool
        Sets ``MAV_MODE_FLAG_SAFETY_ARMED`` in ``mode`` (``HIL_ENABLED`` is always set).
    lockstep : bool
        Sets ``flags`` bit 0.
    """
    n = len(controls)
    if n > 16:
        raise ValueError(f"at most 16 controls, got {n}")
    values = [float(c) for c in controls] + [0.0] * (16 - n)
    mode = MODE_FLAG_HIL_ENABLED | (MODE_FLAG_SAFETY_ARMED if armed else 0)
    payload = _HIL_ACTUATOR_CONTROLS.pack(int(time_usec), FLAG_LOCKSTEP if lockstep else 0, *values, mode)
    return enc.frame(MSG_HIL_ACTUATOR_CONTROLS, payload)


#: The autopilot's heartbeat (PX4 identifies itself so; ``base_mode`` set by the caller).
def autopilot_heartbeat(armed: bool) -> Heartbeat:
    """Heartbeat of an autopilot (quadrotor, PX4-like), armed or not."""
    base = MODE_FLAG_HIL_ENABLED | (MODE_FLAG_SAFETY_ARMED if armed else 0)
    return Heartbeat(_mavlink.MAV_TYPE_QUADROTOR, _mavlink.MAV_AUTOPILOT_PX4, base, 0, _mavlink.MAV_STATE_ACTIVE)


# -- the streaming parser -----------------------------------------------------------------------


@dataclass
class ParserCounters:
    """What a :class:`FrameParser` has seen.

    Attributes
    ----------
    frames : int
        Valid frames delivered.
    bytes_skipped : int
        Bytes discarded between frames while resynchronising (random bytes).
    bad_crc : int
        Frame candidates of full length whose checksum failed.
    truncated : int
        Frame candidates cut short by the start of a valid frame inside them.
    unknown_id : int
        Candidates whose message id is not in the ``common`` dialect.
    bad_header : int
        Candidates with impossible header fields (unknown incompat flags, length too long).
    wrong_sysid : int
        Valid frames from another system id (dropped).
    """

    frames: int = 0
    bytes_skipped: int = 0
    bad_crc: int = 0
    truncated: int = 0
    unknown_id: int = 0
    bad_header: int = 0
    wrong_sysid: int = 0

    def errors(self) -> int:
        """Every rejected candidate or frame (skipped bytes not included)."""
        return self.bad_crc + self.truncated + self.unknown_id + self.bad_header + self.wrong_sysid

    def as_dict(self) -> dict[str, int]:
        return {k: getattr(self, k) for k in self.__dataclass_fields__}


_OK, _NEED_MORE, _BAD_CRC, _BAD_ID, _BAD_HEADER = range(5)


class FastPath(NamedTuple):
    """What :func:`whole_frames` accepts: one system's frames of a few message ids."""

    sysid: int
    #: msgid -> (bit-reversed CRC-extra byte, full payload length)
    messages: dict[int, tuple[bytes, int]]


def fast_path(sysid: int, msgids: Sequence[int]) -> FastPath:
    """The :class:`FastPath` of system ``sysid`` and message ids ``msgids`` (common dialect)."""
    return FastPath(sysid, {m: (BIT_REVERSE[_DIALECT[m].crc_extra : _DIALECT[m].crc_extra + 1], _DIALECT[m].length) for m in msgids})


def whole_frames(data: bytes, fast: FastPath) -> list[tuple[int, bytes]] | None:
    """``(msgid, zero-padded payload)`` of every frame in ``data`` if it is exactly a run of
    valid, unsigned MAVLink 2 frames of ``fast``'s system and messages; otherwise None.

    The lockstep links carry just that (a chunk per step), so this skips the resynchronising
    :class:`FrameParser`; anything else (garbage, a split frame, another system or message, a
    signed frame) returns None and the caller feeds the parser, which counts and drops it.
    """
    n = len(data)
    i = 0
    out = []
    messages = fast.messages
    sysid = fast.sysid
    rev = BIT_REVERSE
    crc_hqx = binascii.crc_hqx
    while i < n:
        if n - i < 12 or data[i] != 0xFD or data[i + 2] != 0 or data[i + 5] != sysid:
            return None
        msgid = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
        info = messages.get(msgid)
        if info is None:
            return None
        plen = data[i + 1]
        end = i + 10 + plen
        if plen > info[1] or end + 2 > n:
            return None
        c = crc_hqx(data[i + 1 : end].translate(rev) + info[0], 0xFFFF)
        if CRC_WIRE[2 * c : 2 * c + 2] != data[end : end + 2]:
            return None
        payload = data[i + 10 : end]
        if plen < info[1]:
            payload += bytes(info[1] - plen)
        out.append((msgid, payload))
        i = end + 2
    return out


class FrameParser:
    """Streaming MAVLink 2 frame parser that resynchronises after garbage.

    Feed it bytes as they arrive; it returns the valid frames they complete. A candidate frame
    is checked as early as possible: start byte 0xFD, incompat flags, message id (must be in
    the ``common`` dialect), length (at most the message's full length), then the CRC with the
    message's CRC extra. On any failure the search resumes one byte after the bad start, so a
    good frame behind garbage is still found. A stray start byte that announces a frame longer
    than the bytes received so far would hold up the good frames behind it; so the parser
    looks ahead for a complete valid frame inside the pending bytes and, if it finds one,
    drops the pending candidate as truncated. MAVLink 1 frames are not part of the link and
    count as skipped bytes. Signed frames are accepted (the signature is not checked).

    Parameters
    ----------
    accept_sysid : int, optional
        Only frames from this system id are delivered; others are counted and dropped.
    accept_msgids : collection of int, optional
        Only these message ids are delivered; other valid frames are counted per id in
        :attr:`ignored` and dropped.
    """

    def __init__(self, accept_sysid: int | None = None, accept_msgids: Sequence[int] | None = None) -> None:
        self.accept_sysid = accept_sysid
        self.accept_msgids = None if accept_msgids is None else frozenset(accept_msgids)
        self.counters = ParserCounters()
        self.ignored: dict[int, int] = {}
        self._buf = bytearray()
        # End (index into the buffer) of a bad-CRC candidate not yet counted: a valid frame
        # starting before it proves the candidate was a truncated frame, not a corrupted one.
        self._bad_end = -1

    def reset(self) -> None:
        """Forget buffered bytes (after a reconnect); counters are kept."""
        self._settle_bad()
        self._buf.clear()

    @property
    def buffered(self) -> int:
        """Bytes held waiting for the rest of a frame."""
        return len(self._buf)

    def _settle_bad(self, at: int | None = None) -> None:
        if self._bad_end >= 0:
            if at is not None and at < self._bad_end:
                self.counters.truncated += 1
            else:
                self.counters.bad_crc += 1
            self._bad_end = -1

    def _check(self, buf: bytearray, i: int, n: int) -> tuple[int, int]:
        """Status of the candidate at ``buf[i]`` (a 0xFD byte) and its total length when known."""
        if n - i < 10:
            return _NEED_MORE, 0
        plen = buf[i + 1]
        iflags = buf[i + 2]
        if iflags & ~_IFLAG_SIGNED:
            return _BAD_HEADER, 0
        info = _DIALECT.get(buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16))
        if info is None:
            return _BAD_ID, 0
        if plen > info.length:
            return _BAD_HEADER, 0
        total = 12 + plen + (_SIGNATURE_LEN if iflags & _IFLAG_SIGNED else 0)
        if n - i < total:
            return _NEED_MORE, total
        end = i + 10 + plen
        extra = info.crc_extra
        crc = binascii.crc_hqx(buf[i + 1 : end].translate(BIT_REVERSE) + BIT_REVERSE[extra : extra + 1], 0xFFFF)
        if (BIT_REVERSE[crc & 0xFF] << 8) | BIT_REVERSE[crc >> 8] != buf[end] | (buf[end + 1] << 8):
            return _BAD_CRC, total
        return _OK, total

    def _emit(self, buf: bytearray, i: int, total: int, out: list[Frame]) -> None:
        self._settle_bad(i)
        c = self.counters
        plen = buf[i + 1]
        sysid = buf[i + 5]
        msgid = buf[i + 7] | (buf[i + 8] << 8) | (buf[i + 9] << 16)
        if self.accept_sysid is not None and sysid != self.accept_sysid:
            c.wrong_sysid += 1
            return
        if self.accept_msgids is not None and msgid not in self.accept_msgids:
            self.ignored[msgid] = self.ignored.get(msgid, 0) + 1
            return
        payload = bytes(buf[i + 10 : i + 10 + plen])
        full = _DIALECT[msgid].length
        if plen < full:
            payload += bytes(full - plen)
        c.frames += 1
        out.append(Frame(msgid, sysid, buf[i + 6], buf[i + 4], payload, bytes(buf[i : i + total])))

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Add received bytes; return the valid, accepted frames they complete, in order."""
        buf = self._buf
        buf += data
        out: list[Frame] = []
        c = self.counters
        n = len(buf)
        i = 0
        while i < n:
            j = buf.find(b"\xfd", i)
            if j < 0:
                j = n
            if j > i:
                if j > self._bad_end:
                    c.bytes_skipped += j - max(i, self._bad_end)
                i = j
                if i >= n:
                    break
            status, total = self._check(buf, i, n)
            if status == _OK:
                self._emit(buf, i, total, out)
                i += total
                continue
            inside = i < self._bad_end
            if status == _NEED_MORE:
                k = self._lookahead(buf, i + 1, n)
                if k < 0:
                    break  # wait for more bytes
                if not inside:
                    c.truncated += 1
                i = k
            elif status == _BAD_CRC:
                if not inside:
                    self._settle_bad()
                    self._bad_end = i + total
                i += 1
            else:
                if not inside:
                    c.unknown_id += status == _BAD_ID
                    c.bad_header += status == _BAD_HEADER
                i += 1
        if self._bad_end >= 0:
            if self._bad_end <= i:
                self._settle_bad()
            else:
                self._bad_end -= i
        del buf[:i]
        return out

    def _lookahead(self, buf: bytearray, start: int, n: int) -> int:
        k = buf.find(b"\xfd", start)
        while k >= 0:
            if self._check(buf, k, n)[0] == _OK:
                return k
            k = buf.find(b"\xfd", k + 1)
        return -1
