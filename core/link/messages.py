"""The messages of PX4's simulator interface (and ``GLOBAL_POSITION_INT``) to and from SI values.

No sockets and no framing here: payloads are packed into frames by
:class:`quadcosim.core.link.framing.Encoder` and come out of the framing's readers zero-padded
to full length. Both ends of the link use this module — the gateway (simulator side) and the
controller's autopilot (autopilot side) — and so do the moving obstacles' position broadcasts.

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
  the autopilot; ``GLOBAL_POSITION_INT`` (33) from a moving obstacle to the team.

Units: SI in every Python value here (m, m/s, m/s², rad, rad/s, Pa, K, T); the MAVLink units
(hPa, °C, gauss, degE7, mm, cm/s, cdeg, mG, µs) appear only in the packed bytes. Body axes
are FRD, world axes NED, quaternions body→NED with the scalar first.

Fast paths
----------
Every message has one layout (:data:`LAYOUTS`, checked against pymavlink's). Where a hot path
needs a narrower form it is built here from that layout: :func:`encode_hil_state_fields` (the
state from plain floats, one pass), :func:`encode_hil_actuator_quad` (four rotor controls),
:func:`decode_hil_state_values` (the state as plain floats) and :func:`actuator_quad_reader` /
:func:`decode_hil_actuator_quad` (the four rotor controls of an answer). The general
``HIL_SENSOR`` and ``HIL_STATE_QUATERNION`` encoders call the fast ones, so their bytes are the
same by construction; the tests check every encoder byte for byte against pymavlink's (the quad
forms against the general ones too) and every decoder against pymavlink's parser.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
from pymavlink.dialects.v20 import common as _mavlink

from quadcosim.core.geo import DEFAULT_HOME, FlatEarth, Home, geodetic_to_ned, ned_to_geodetic
from quadcosim.core.link.framing import DIALECT, Encoder, FullFrameReader

# -- identifiers -------------------------------------------------------------------------------

AUTOPILOT_COMPONENT_ID = _mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
SIMULATOR_COMPONENT_ID = _mavlink.MAV_COMP_ID_IMU  # 200, as PX4's simulators send HIL

MSG_HEARTBEAT = 0
MSG_GLOBAL_POSITION_INT = 33
MSG_COMMAND_LONG = 76
MSG_HIL_ACTUATOR_CONTROLS = 93
MSG_HIL_SENSOR = 107
MSG_HIL_GPS = 113
MSG_HIL_STATE_QUATERNION = 115
MSG_ODOMETRY = 331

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

# -- layouts (field order on the wire: by type size, then as declared; extensions last) -------

_HIL_SENSOR = struct.Struct("<QfffffffffffffIB")
_HIL_GPS = struct.Struct("<QiiiHHHhhhHBBBH")
_HIL_STATE_QUATERNION = struct.Struct("<Q4ffffiiihhhHHhhh")
_HIL_ACTUATOR_CONTROLS = struct.Struct("<QQ16fB")  # time_usec, flags, controls[16], mode
_HEARTBEAT = struct.Struct("<IBBBBB")
_GLOBAL_POSITION_INT = struct.Struct("<IiiiihhhH")
_COMMAND_LONG = struct.Struct("<fffffffHBBB")  # param1..7, command, target_system, target_component, confirmation
#: time_usec, x, y, z, q[4], vx, vy, vz, roll/pitch/yaw speed, pose_covariance[21],
#: velocity_covariance[21], frame_id, child_frame_id, reset_counter, estimator_type, quality
_ODOMETRY = struct.Struct("<Qfff4fffffff21f21fBBBBb")

#: msgid -> the full-length payload layout of every message here.
LAYOUTS: dict[int, struct.Struct] = {
    MSG_HEARTBEAT: _HEARTBEAT,
    MSG_GLOBAL_POSITION_INT: _GLOBAL_POSITION_INT,
    MSG_COMMAND_LONG: _COMMAND_LONG,
    MSG_HIL_ACTUATOR_CONTROLS: _HIL_ACTUATOR_CONTROLS,
    MSG_HIL_SENSOR: _HIL_SENSOR,
    MSG_HIL_GPS: _HIL_GPS,
    MSG_HIL_STATE_QUATERNION: _HIL_STATE_QUATERNION,
    MSG_ODOMETRY: _ODOMETRY,
}
for _msgid, _layout in LAYOUTS.items():
    if _layout.size != DIALECT[_msgid].length:
        raise ImportError(f"layout of message {_msgid} is {_layout.size} bytes, the dialect says {DIALECT[_msgid].length}")

#: The view of ``HIL_ACTUATOR_CONTROLS`` a quadrotor reads: time_usec, controls[0..3], mode
#: (flags and controls[4..15] skipped as pad bytes).
_ACTUATOR_QUAD = struct.Struct("<Q8x4f" + f"{12 * 4}x" + "B")
assert _ACTUATOR_QUAD.size == _HIL_ACTUATOR_CONTROLS.size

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


_I32_LO, _I32_HI = -(2**31), 2**31 - 1
_MG_PER_MS2 = 1000.0 / GRAVITY  # mG per m/s² (HIL_STATE_QUATERNION accelerations)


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
    ax, ay, az, p, q, r, mx, my, mz, abs_pressure, diff_pressure, pressure_alt, temperature = v  # one unpacking, not 13 look-ups
    g = GAUSS
    payload = _HIL_SENSOR.pack(
        time_usec, ax, ay, az, p, q, r, mx / g, my / g, mz / g,
        abs_pressure * 0.01, diff_pressure * 0.01, pressure_alt, temperature - CELSIUS_ZERO, fields_updated, sensor_id,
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
        clamp_int(g.lat * 1e7, _I32_LO, _I32_HI),
        clamp_int(g.lon * 1e7, _I32_LO, _I32_HI),
        clamp_int(g.alt * 1e3, _I32_LO, _I32_HI),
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
        enc, s.time_usec, s.quaternion, s.rates, s.position, s.velocity, s.accel, home, s.ind_airspeed, s.true_airspeed
    )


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
    """``HIL_STATE_QUATERNION`` frame from SI vectors (see :func:`encode_hil_state_fields`).

    quaternion body→NED (w, x, y, z); rates body FRD [rad/s]; position NED [m] about ``home``;
    velocity NED [m/s]; accel specific force body FRD [m/s²]; airspeeds [m/s].
    """
    qw, qx, qy, qz = (float(v) for v in quaternion)
    return encode_hil_state_fields(
        enc, FlatEarth(home), time_usec, qw, qx, qy, qz, *_f3(rates), *_f3(position), *_f3(velocity),
        float(ind_airspeed), float(true_airspeed), *_f3(accel),
    )  # fmt: skip


def encode_hil_state_fields(
    enc: Encoder, geo: FlatEarth, time_usec: int,
    qw: float, qx: float, qy: float, qz: float, p: float, q: float, r: float,
    x: float, y: float, z: float, vn: float, ve: float, vd: float,
    ind_airspeed: float, true_airspeed: float, ax: float, ay: float, az: float,
) -> bytes:  # fmt: skip
    """``HIL_STATE_QUATERNION`` frame from plain floats, in the message's field order: the one
    packer of the message (the gateway's hot path; :func:`encode_hil_state_values` calls it).

    Parameters
    ----------
    geo : FlatEarth
        The conversion about the link's home (position NED → lat/lon/alt).
    qw, qx, qy, qz : float
        Attitude, body→NED quaternion.
    p, q, r : float
        Body rates, FRD [rad/s].
    x, y, z : float
        Position NED [m] (degE7 and mm AMSL on the wire).
    vn, ve, vd : float
        Velocity NED [m/s] (cm/s).
    ind_airspeed, true_airspeed : float
        [m/s] (cm/s).
    ax, ay, az : float
        Specific force, body FRD [m/s²] (mG).

    Integers are :func:`clamp_int` of the scaled values (nearest, saturated, NaN → 0); the
    call is made only out of range or for NaN, since in range it is ``round``.
    """
    lat, lon, alt = geo.to_geodetic(x, y, z)
    a, b, c = lat * 1e7, lon * 1e7, alt * 1e3
    lat_i = round(a) if -2147483648 < a < 2147483647 else clamp_int(a, _I32_LO, _I32_HI)
    lon_i = round(b) if -2147483648 < b < 2147483647 else clamp_int(b, _I32_LO, _I32_HI)
    alt_i = round(c) if -2147483648 < c < 2147483647 else clamp_int(c, _I32_LO, _I32_HI)
    a, b, c = vn * 100.0, ve * 100.0, vd * 100.0
    vn_i = round(a) if -32768 < a < 32767 else clamp_int(a, -32768, 32767)
    ve_i = round(b) if -32768 < b < 32767 else clamp_int(b, -32768, 32767)
    vd_i = round(c) if -32768 < c < 32767 else clamp_int(c, -32768, 32767)
    if ind_airspeed or true_airspeed:
        a, b = ind_airspeed * 100.0, true_airspeed * 100.0
        ias_i = round(a) if 0.0 <= a < 65535.0 else clamp_int(a, 0, 0xFFFF)  # round(0.0) is clamp_int's 0 too
        tas_i = round(b) if 0.0 <= b < 65535.0 else clamp_int(b, 0, 0xFFFF)
    else:  # both ±0 (a quadrotor has no airspeed sensor): clamp_int's 0
        ias_i = tas_i = 0
    k = _MG_PER_MS2
    a, b, c = ax * k, ay * k, az * k
    ax_i = round(a) if -32768 < a < 32767 else clamp_int(a, -32768, 32767)
    ay_i = round(b) if -32768 < b < 32767 else clamp_int(b, -32768, 32767)
    az_i = round(c) if -32768 < c < 32767 else clamp_int(c, -32768, 32767)
    payload = _HIL_STATE_QUATERNION.pack(
        time_usec, qw, qx, qy, qz, p, q, r, lat_i, lon_i, alt_i, vn_i, ve_i, vd_i, ias_i, tas_i, ax_i, ay_i, az_i,
    )  # fmt: skip
    return enc.frame(MSG_HIL_STATE_QUATERNION, payload)


#: ``ODOMETRY`` covariances: first element NaN = unknown (the message's convention), rest unused
_UNKNOWN_COVARIANCE = (math.nan,) + (0.0,) * 20
#: pose in local NED (``frame_id``), twist — velocity and rates — in body FRD (``child_frame_id``)
_ODOMETRY_TAIL = (*_UNKNOWN_COVARIANCE, *_UNKNOWN_COVARIANCE, _mavlink.MAV_FRAME_LOCAL_NED, _mavlink.MAV_FRAME_BODY_FRD,
                  0, _mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN, 100)  # fmt: skip


def _rotate(qw: float, qx: float, qy: float, qz: float, a: float, b: float, c: float,
            inverse: bool) -> tuple[float, float, float]:  # fmt: skip
    """``(a, b, c)`` rotated by the unit quaternion (body→NED), or by its inverse (NED→body)."""
    if inverse:
        qx, qy, qz = -qx, -qy, -qz
    # v' = v + 2w (u × v) + 2 u × (u × v), u = (qx, qy, qz)
    tx, ty, tz = 2.0 * (qy * c - qz * b), 2.0 * (qz * a - qx * c), 2.0 * (qx * b - qy * a)
    return (a + qw * tx + (qy * tz - qz * ty), b + qw * ty + (qz * tx - qx * tz), c + qw * tz + (qx * ty - qy * tx))


def encode_odometry_fields(
    enc: Encoder, time_usec: int, x: float, y: float, z: float, qw: float, qx: float, qy: float, qz: float,
    vn: float, ve: float, vd: float, p: float, q: float, r: float,
) -> bytes:  # fmt: skip
    """``ODOMETRY`` frame of the plant's exact state: position NED [m] (``frame_id``
    MAV_FRAME_LOCAL_NED), attitude body→NED quaternion, velocity NED [m/s] sent in body FRD
    and body rates FRD [rad/s] (``child_frame_id`` MAV_FRAME_BODY_FRD, as the message defines
    its twist); covariances unknown (NaN first elements), quality 100.

    The ground truth in float32 (about 1e-6 m at 10 m from home), where ``HIL_STATE_QUATERNION``
    quantises position to 1e-7° (about 1.1 cm) and velocity to 1 cm/s.
    """
    u, v, w = _rotate(qw, qx, qy, qz, vn, ve, vd, inverse=True)
    payload = _ODOMETRY.pack(time_usec, x, y, z, qw, qx, qy, qz, u, v, w, p, q, r, *_ODOMETRY_TAIL)
    return enc.frame(MSG_ODOMETRY, payload)


def decode_odometry_values(payload: bytes) -> tuple[float, ...]:
    """``(t [s], x, y, z [m NED], vx, vy, vz [m/s NED], φ, θ, ψ [rad], p, q, r [rad/s])`` of a
    (zero-padded) ``ODOMETRY`` payload with its twist in body FRD (as
    :func:`encode_odometry_fields` writes it), as plain floats: the same tuple as
    :func:`decode_hil_state_values`."""
    v = _ODOMETRY.unpack_from(payload)
    qw, qx, qy, qz = v[4], v[5], v[6], v[7]
    phi, theta, psi = euler_of_quaternion(qw, qx, qy, qz)
    vn, ve, vd = _rotate(qw, qx, qy, qz, v[8], v[9], v[10], inverse=False)
    return (v[0] * 1e-6, v[1], v[2], v[3], vn, ve, vd, phi, theta, psi, v[11], v[12], v[13])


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


def decode_hil_actuator_quad(payload: bytes) -> tuple[int, float, float, float, float, int]:
    """``(time_usec [µs], controls[0..3] [-], mode)`` of a (zero-padded) ``HIL_ACTUATOR_CONTROLS``
    payload: what a quadrotor's simulator reads of :func:`decode_hil_actuator_controls`."""
    return _ACTUATOR_QUAD.unpack(payload)


def actuator_quad_reader(sysid: int) -> FullFrameReader:
    """Reader of the usual answer of system ``sysid``: one full-length ``HIL_ACTUATOR_CONTROLS``
    frame, read as :func:`decode_hil_actuator_quad` reads its payload (every armed answer is
    full length: ``mode`` is the last byte and has ``HIL_ENABLED`` set)."""
    return FullFrameReader(sysid, MSG_HIL_ACTUATOR_CONTROLS, _ACTUATOR_QUAD)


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


def decode_hil_state_values(payload: bytes, geo: FlatEarth) -> tuple[float, ...]:
    """``(t [s], x, y, z [m NED], vx, vy, vz [m/s], φ, θ, ψ [rad], p, q, r [rad/s])`` of a
    (zero-padded) ``HIL_STATE_QUATERNION`` payload as plain floats, in one pass (the
    autopilot's hot path): the numbers :func:`decode_hil_state_quaternion` gives (tests check it).

    ``geo`` is the conversion about the link's home (lat/lon/alt → position NED).
    """
    v = _HIL_STATE_QUATERNION.unpack(payload)
    x, y, z = geo.to_ned(v[8] * 1e-7, v[9] * 1e-7, v[10] * 1e-3)
    phi, theta, psi = euler_of_quaternion(v[1], v[2], v[3], v[4])
    return (v[0] * 1e-6, x, y, z, v[11] * 0.01, v[12] * 0.01, v[13] * 0.01, phi, theta, psi, v[5], v[6], v[7])


def _actuator_mode(armed: bool) -> int:
    return MODE_FLAG_HIL_ENABLED | (MODE_FLAG_SAFETY_ARMED if armed else 0)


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
    payload = _HIL_ACTUATOR_CONTROLS.pack(int(time_usec), FLAG_LOCKSTEP if lockstep else 0, *values, _actuator_mode(armed))
    return enc.frame(MSG_HIL_ACTUATOR_CONTROLS, payload)


_TWELVE_ZEROS = (0.0,) * 12
_MODE_ARMED, _MODE_DISARMED = _actuator_mode(True), _actuator_mode(False)


def encode_hil_actuator_quad(
    enc: Encoder, time_usec: int, u1: float, u2: float, u3: float, u4: float, armed: bool = True, lockstep: bool = True
) -> bytes:
    """``HIL_ACTUATOR_CONTROLS`` of four rotor controls (floats): the bytes of
    ``encode_hil_actuator_controls(enc, time_usec, (u1, u2, u3, u4), armed, lockstep)``
    without the list (the autopilot's hot path)."""
    payload = _HIL_ACTUATOR_CONTROLS.pack(
        time_usec, FLAG_LOCKSTEP if lockstep else 0, u1, u2, u3, u4, *_TWELVE_ZEROS, _MODE_ARMED if armed else _MODE_DISARMED
    )
    return enc.frame(MSG_HIL_ACTUATOR_CONTROLS, payload)


def autopilot_heartbeat(armed: bool) -> Heartbeat:
    """Heartbeat of an autopilot (quadrotor, PX4-like), armed or not (``base_mode`` has
    ``HIL_ENABLED``, and ``SAFETY_ARMED`` when armed)."""
    return Heartbeat(_mavlink.MAV_TYPE_QUADROTOR, _mavlink.MAV_AUTOPILOT_PX4, _actuator_mode(armed), 0, _mavlink.MAV_STATE_ACTIVE)


# -- GLOBAL_POSITION_INT (the moving obstacles' broadcasts) -------------------------------------


def encode_global_position_int(
    enc: Encoder, time_usec: int, position: Sequence[float], velocity: Sequence[float], yaw: float, home: Home
) -> bytes:
    """``GLOBAL_POSITION_INT`` frame: position NED [m] about ``home``, velocity NED [m/s], yaw [rad].

    On the wire: ``time_boot_ms`` = time_usec // 1000, lat/lon [degE7], alt AMSL and
    relative_alt (above home) [mm], velocity [cm/s] (saturated), heading [cdeg] in [0, 36000).
    """
    lat, lon, alt = ned_to_geodetic(float(position[0]), float(position[1]), float(position[2]), home)
    hdg = int(round(math.degrees(yaw) * 100.0)) % 36000

    def clamp16(v: float) -> int:
        return max(-32768, min(32767, int(round(v * 100.0))))

    payload = _GLOBAL_POSITION_INT.pack(
        int(time_usec // 1000) & 0xFFFFFFFF,
        int(round(lat * 1e7)),
        int(round(lon * 1e7)),
        int(round(alt * 1e3)),
        int(round(-float(position[2]) * 1e3)),
        clamp16(velocity[0]),
        clamp16(velocity[1]),
        clamp16(velocity[2]),
        hdg,
    )
    return enc.frame(MSG_GLOBAL_POSITION_INT, payload)


def decode_global_position_int(payload: bytes, home: Home) -> tuple[int, np.ndarray, np.ndarray]:
    """(time_boot_ms, position NED [m] about ``home``, velocity NED [m/s]) of a padded payload."""
    ms, lat, lon, alt, _rel, vx, vy, vz, _hdg = _GLOBAL_POSITION_INT.unpack(payload)
    x, y, z = geodetic_to_ned(lat * 1e-7, lon * 1e-7, alt * 1e-3, home)
    return ms, np.array([x, y, z]), np.array([vx, vy, vz]) * 0.01


# -- COMMAND_LONG MAV_CMD_REQUEST_MESSAGE (the team asking an obstacle for a missed broadcast) ----

MAV_CMD_REQUEST_MESSAGE = _mavlink.MAV_CMD_REQUEST_MESSAGE


class CommandLong(NamedTuple):
    """Content of ``COMMAND_LONG``: ``params`` (param1 … param7), the command and its target."""

    params: tuple[float, float, float, float, float, float, float]
    command: int
    target_system: int
    target_component: int
    confirmation: int


def encode_request_message(enc: Encoder, target_system: int, msgid: int, param2: float = 0.0) -> bytes:
    """``COMMAND_LONG`` ``MAV_CMD_REQUEST_MESSAGE`` asking system ``target_system`` (component 1)
    for message ``msgid`` (param1), ``param2`` the message-specific argument."""
    payload = _COMMAND_LONG.pack(float(msgid), float(param2), 0.0, 0.0, 0.0, 0.0, 0.0, MAV_CMD_REQUEST_MESSAGE,
                                 target_system & 0xFF, 1, 0)  # fmt: skip
    return enc.frame(MSG_COMMAND_LONG, payload)


def decode_command_long(payload: bytes) -> CommandLong:
    """The :class:`CommandLong` of a (zero-padded) ``COMMAND_LONG`` payload."""
    v = _COMMAND_LONG.unpack(payload)
    return CommandLong(tuple(v[:7]), v[7], v[8], v[9], v[10])
