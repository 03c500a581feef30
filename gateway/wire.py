"""The gateway's hot path on the wire: its per-step frames encoded, the usual answer decoded.

These are fast paths of :mod:`quadcosim.core.link.hil` for the two things the gateway does every step:

* :class:`FrameEncoder` packs ``HIL_SENSOR`` and ``HIL_STATE_QUATERNION`` (SI values from the
  plant's output list) into MAVLink 2 frames, byte for byte what
  :func:`quadcosim.core.link.hil.encode_hil_sensor_values` and :func:`quadcosim.core.link.hil.encode_hil_state_values`
  give (same float expressions, same rounding, same sequence numbers: it advances the
  vehicle's :class:`quadcosim.core.link.hil.Encoder`), without the intermediate tuples and calls;
* :func:`single_actuator_frame` recognises a received chunk that is exactly one valid
  ``HIL_ACTUATOR_CONTROLS`` frame from the expected system (what a lockstep autopilot sends
  each step), so it skips the general resynchronising parser; anything else returns None and
  goes through :class:`quadcosim.core.link.hil.FrameParser`;
* :class:`ActuatorReader` is the same check narrowed to the frame every armed autopilot sends
  (full length: ``mode`` is its last byte and is never zero with ``HIL_ENABLED`` set), and
  gives just the fields a quadrotor uses (time, the four rotor controls, mode) without
  building the payload or an :class:`quadcosim.core.link.hil.ActuatorControls`.

Units: SI in, MAVLink units only in the bytes (see :mod:`quadcosim.core.link.hil`). The tests check both
against :mod:`quadcosim.core.link.hil` (which is checked against pymavlink) over random and edge values.
"""

from __future__ import annotations

import binascii
import functools
import math
import struct
from collections.abc import Sequence

from quadcosim.core.link import hil
from quadcosim.core.geo import Home

from .plant import OUTPUT_INDEX

_I = OUTPUT_INDEX
#: The first 19 plant outputs, in the order FrameEncoder.state unpacks them.
_OUT_HEAD = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "p", "q", "r", "qw", "qx", "qy", "qz", "acc_x", "acc_y", "acc_z")
if tuple(sorted(_I, key=_I.get))[:19] != _OUT_HEAD:
    raise ImportError(f"plant outputs are not in the order FrameEncoder.state expects: {_OUT_HEAD}")

_REVERSE = hil.BIT_REVERSE
_HEADER = struct.Struct("<BBBBBBHB")  # header after the start byte: len, incompat, compat, seq, sys, comp, msgid
_SENSOR = hil.LAYOUTS[hil.MSG_HIL_SENSOR]
_STATE = hil.LAYOUTS[hil.MSG_HIL_STATE_QUATERNION]


def _crc_extra_byte(msgid: int) -> bytes:
    """The bit-reversed CRC-extra byte of ``msgid`` (CRC computed on bit-reversed bytes, see hil.x25_crc)."""
    from pymavlink.dialects.v20 import common

    extra = common.mavlink_map[msgid].crc_extra
    return _REVERSE[extra : extra + 1]


_CRC_BYTES = hil.CRC_WIRE
_EXTRA_SENSOR = _crc_extra_byte(hil.MSG_HIL_SENSOR)
_EXTRA_STATE = _crc_extra_byte(hil.MSG_HIL_STATE_QUATERNION)


_clamp_int = hil.clamp_int


_I32_LO, _I32_HI = -(2**31), 2**31 - 1
_MG_PER_MS2 = 1000.0 / hil.GRAVITY  # mG per m/s² (HIL_STATE_QUATERNION accelerations)


class FrameEncoder:
    """Encodes one vehicle's ``HIL_SENSOR`` and ``HIL_STATE_QUATERNION`` frames.

    Parameters
    ----------
    encoder : quadcosim.core.link.hil.Encoder
        The vehicle's simulator-side encoder (its ``seq`` is advanced per frame, so frames
        encoded here and by :mod:`quadcosim.core.link.hil` interleave in sequence).
    home : Home
        Geodetic origin of NED (position → lat/lon/alt).
    """

    __slots__ = ("enc", "prefix", "home_lat", "home_lon", "home_alt", "rn", "re")

    def __init__(self, encoder: hil.Encoder, home: Home) -> None:
        self.enc = encoder
        self.prefix = bytes((encoder.sysid, encoder.compid))
        self.home_lat = home.lat
        self.home_lon = home.lon
        self.home_alt = home.alt
        self.rn, self.re = home.metres_per_rad

    def _frame(self, msgid: int, extra: bytes, payload: bytes) -> bytes:
        enc = self.enc
        stripped = payload.rstrip(b"\x00") or payload[:1]
        seq = enc.seq
        enc.seq = (seq + 1) & 0xFF
        body = _HEADER.pack(len(stripped), 0, 0, seq, enc.sysid, enc.compid, msgid, 0) + stripped
        crc = binascii.crc_hqx(body.translate(_REVERSE) + extra, 0xFFFF)
        return b"\xfd" + body + _CRC_BYTES[2 * crc : 2 * crc + 2]

    def sensor(self, time_usec: int, v: Sequence[float], fields_updated: int) -> bytes:
        """``HIL_SENSOR`` from the 13 SI values of :meth:`quadcosim.gateway.sensors.SensorModel.sensor_values`."""
        gauss = hil.GAUSS
        payload = _SENSOR.pack(
            time_usec, v[0], v[1], v[2], v[3], v[4], v[5], v[6] / gauss, v[7] / gauss, v[8] / gauss,
            v[9] * 0.01, v[10] * 0.01, v[11], v[12] - hil.CELSIUS_ZERO, fields_updated, 0,
        )  # fmt: skip
        return self._frame(hil.MSG_HIL_SENSOR, _EXTRA_SENSOR, payload)

    def state(self, time_usec: int, out: Sequence[float]) -> bytes:
        """``HIL_STATE_QUATERNION`` (ground truth, airspeeds 0) from the plant's output list (SI)."""
        # one unpacking instead of sixteen look-ups (the order is checked at import, see _OUT_HEAD)
        x, y, z, vn, ve, vd, _phi, _theta, _psi, p, q, r, qw, qx, qy, qz, ax, ay, az = out[:19]
        # quadcosim.core.geo.ned_to_geodetic, expression for expression (same bytes)
        lon = self.home_lon + math.degrees(y / self.re)
        if not -180.0 <= lon < 180.0:
            lon = (lon + 180.0) % 360.0 - 180.0
        lat = self.home_lat + math.degrees(x / self.rn)
        alt = self.home_alt - z
        k = _MG_PER_MS2
        ci = _clamp_int
        # clamp_int(v, lo, hi) is round(v) when lo < v < hi (always, in flight): the call is
        # made only for the rest (out of range, NaN), so the bytes are clamp_int's.
        a, b, c = lat * 1e7, lon * 1e7, alt * 1e3
        lat_i = round(a) if _I32_LO < a < _I32_HI else ci(a, _I32_LO, _I32_HI)
        lon_i = round(b) if _I32_LO < b < _I32_HI else ci(b, _I32_LO, _I32_HI)
        alt_i = round(c) if _I32_LO < c < _I32_HI else ci(c, _I32_LO, _I32_HI)
        a, b, c = vn * 100.0, ve * 100.0, vd * 100.0
        vn_i = round(a) if -32768 < a < 32767 else ci(a, -32768, 32767)
        ve_i = round(b) if -32768 < b < 32767 else ci(b, -32768, 32767)
        vd_i = round(c) if -32768 < c < 32767 else ci(c, -32768, 32767)
        a, b, c = ax * k, ay * k, az * k
        ax_i = round(a) if -32768 < a < 32767 else ci(a, -32768, 32767)
        ay_i = round(b) if -32768 < b < 32767 else ci(b, -32768, 32767)
        az_i = round(c) if -32768 < c < 32767 else ci(c, -32768, 32767)
        payload = _STATE.pack(
            time_usec, qw, qx, qy, qz, p, q, r, lat_i, lon_i, alt_i, vn_i, ve_i, vd_i, 0, 0, ax_i, ay_i, az_i,
        )  # fmt: skip
        return self._frame(hil.MSG_HIL_STATE_QUATERNION, _EXTRA_STATE, payload)


@functools.lru_cache(maxsize=None)
def _actuator_path(sysid: int) -> hil.FastPath:
    return hil.fast_path(sysid, (hil.MSG_HIL_ACTUATOR_CONTROLS,))


def single_actuator_frame(data: bytes, sysid: int) -> bytes | None:
    """The zero-padded payload if ``data`` is exactly one valid, unsigned MAVLink 2
    ``HIL_ACTUATOR_CONTROLS`` frame from system ``sysid``; otherwise None (use the parser)."""
    frames = hil.whole_frames(data, _actuator_path(sysid))
    return frames[0][1] if frames is not None and len(frames) == 1 else None


_ACTUATOR_LAYOUT = hil.LAYOUTS[hil.MSG_HIL_ACTUATOR_CONTROLS]
#: A full-length HIL_ACTUATOR_CONTROLS frame [bytes]: 10 header + payload + 2 CRC.
_ACTUATOR_FRAME_LEN = 10 + _ACTUATOR_LAYOUT.size + 2
#: start byte, payload length, incompat flags 0 (unsigned) of such a frame
_ACTUATOR_START = bytes((0xFD, _ACTUATOR_LAYOUT.size, 0))
_ACTUATOR_MSGID = hil.MSG_HIL_ACTUATOR_CONTROLS.to_bytes(3, "little")
#: time_usec, controls[0..3], mode of the payload (flags and controls[4..15] skipped)
_ACTUATOR_QUAD = struct.Struct("<Q8x4f48xB")
assert _ACTUATOR_QUAD.size == _ACTUATOR_LAYOUT.size


class ActuatorReader:
    """Reads the usual answer of one system: a full-length ``HIL_ACTUATOR_CONTROLS`` frame.

    Parameters
    ----------
    sysid : int
        The vehicle's system id (the autopilot answers as that system).
    """

    __slots__ = ("sysid", "extra")

    def __init__(self, sysid: int) -> None:
        self.sysid = sysid
        self.extra = _actuator_path(sysid).messages[hil.MSG_HIL_ACTUATOR_CONTROLS][0]

    def quad(self, data: bytes) -> tuple[int, float, float, float, float, int] | None:
        """``(time_usec [µs], control 0..3 [-], mode)`` if ``data`` is exactly one valid,
        unsigned, full-length ``HIL_ACTUATOR_CONTROLS`` frame from this system; else None.

        Accepts a subset of what :func:`single_actuator_frame` accepts (same checks, plus the
        full length), so None only means "take the general path"."""
        if (
            len(data) == _ACTUATOR_FRAME_LEN
            and data[:3] == _ACTUATOR_START
            and data[5] == self.sysid
            and data[7:10] == _ACTUATOR_MSGID
        ):
            crc = binascii.crc_hqx(data[1:-2].translate(_REVERSE) + self.extra, 0xFFFF)
            if _CRC_BYTES[2 * crc : 2 * crc + 2] == data[-2:]:
                return _ACTUATOR_QUAD.unpack_from(data, 10)
        return None
