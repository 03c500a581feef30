"""The gateway's hot path on the wire: its per-step frames encoded, the usual answer decoded.

These are fast paths of :mod:`quadcosim.hil` for the two things the gateway does every step:

* :class:`FrameEncoder` packs ``HIL_SENSOR`` and ``HIL_STATE_QUATERNION`` (SI values from the
  plant's output list) into MAVLink 2 frames, byte for byte what
  :func:`quadcosim.hil.encode_hil_sensor_values` and :func:`quadcosim.hil.encode_hil_state_values`
  give (same float expressions, same rounding, same sequence numbers: it advances the
  vehicle's :class:`quadcosim.hil.Encoder`), without the intermediate tuples and calls;
* :func:`single_actuator_frame` recognises a received chunk that is exactly one valid
  ``HIL_ACTUATOR_CONTROLS`` frame from the expected system (what a lockstep autopilot sends
  each step), so it skips the general resynchronising parser; anything else returns None and
  goes through :class:`quadcosim.hil.FrameParser`.

Units: SI in, MAVLink units only in the bytes (see :mod:`quadcosim.hil`). The tests check both
against :mod:`quadcosim.hil` (which is checked against pymavlink) over random and edge values.
"""

from __future__ import annotations

import binascii
import functools
import math
import struct
from collections.abc import Sequence

from quadcosim import hil
from quadcosim.geo import Home

from .plant import OUTPUT_INDEX

_I = OUTPUT_INDEX
# The plant's output order is fixed by its contract; unpacking by position needs these.
_IDX = (
    _I["qw"], _I["qx"], _I["qy"], _I["qz"], _I["p"], _I["q"], _I["r"],
    _I["x"], _I["y"], _I["z"], _I["vx"], _I["vy"], _I["vz"], _I["acc_x"], _I["acc_y"], _I["acc_z"],
)  # fmt: skip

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


class FrameEncoder:
    """Encodes one vehicle's ``HIL_SENSOR`` and ``HIL_STATE_QUATERNION`` frames.

    Parameters
    ----------
    encoder : quadcosim.hil.Encoder
        The vehicle's simulator-side encoder (its ``seq`` is advanced per frame, so frames
        encoded here and by :mod:`quadcosim.hil` interleave in sequence).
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
        i = _IDX
        x, y, z = out[i[7]], out[i[8]], out[i[9]]
        # quadcosim.geo.ned_to_geodetic, expression for expression (same bytes)
        lon = self.home_lon + math.degrees(y / self.re)
        if not -180.0 <= lon < 180.0:
            lon = (lon + 180.0) % 360.0 - 180.0
        lat = self.home_lat + math.degrees(x / self.rn)
        alt = self.home_alt - z
        k = 1000.0 / hil.GRAVITY
        ci = _clamp_int
        payload = _STATE.pack(
            time_usec, out[i[0]], out[i[1]], out[i[2]], out[i[3]], out[i[4]], out[i[5]], out[i[6]],
            ci(lat * 1e7, _I32_LO, _I32_HI), ci(lon * 1e7, _I32_LO, _I32_HI), ci(alt * 1e3, _I32_LO, _I32_HI),
            ci(out[i[10]] * 100.0, -32768, 32767), ci(out[i[11]] * 100.0, -32768, 32767),
            ci(out[i[12]] * 100.0, -32768, 32767), 0, 0,
            ci(out[i[13]] * k, -32768, 32767), ci(out[i[14]] * k, -32768, 32767), ci(out[i[15]] * k, -32768, 32767),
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
