"""The HIL link's hot paths: the compiled codec, or the Python reference it must equal.

:mod:`.framing` and :mod:`.messages` are the reference: MAVLink 2 in plain Python, checked
against pymavlink. The compiled codec (``quadcosim.core.link._codec``, C from
``native/hil_codec.c``) is built by ``pip install`` on the C headers that pymavlink's own
generator writes from the ``common.xml`` pymavlink ships (``setup.py``), and gives the same
bytes for the same values and the same parser counters for the same bytes (the tests check both
with fuzzed inputs). The gateway and the autopilot take the link's per-step work from here:
each name below is the compiled one when the codec is there and :data:`NATIVE_ENV` does not say
``0``, else the reference's own object.

``QUADCOSIM_NATIVE=0`` in the environment selects the reference in every process of a run (the
runner's processes inherit it): the way to fly the reference paths side by side with the
compiled ones (``bench/run.py`` does, and the tests that compare their telemetry and tlogs).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Sequence

import numpy as np

from quadcosim.core.link import framing, messages
from quadcosim.core.link.framing import FastPath, Frame, fast_path  # noqa: F401 (re-exported: one import for callers)

log = logging.getLogger(__name__)

#: environment variable: "0" selects the Python reference of every compiled path
NATIVE_ENV = "QUADCOSIM_NATIVE"


def native_wanted() -> bool:
    """True unless :data:`NATIVE_ENV` is ``0`` (the compiled paths are the default)."""
    return os.environ.get(NATIVE_ENV, "1").strip() != "0"


def load_native(module: str, what: str):
    """The compiled extension ``module`` (e.g. ``quadcosim.core.link._codec``), or None when
    :data:`NATIVE_ENV` says ``0`` or it is not built (a checkout without ``pip install -e .``:
    logged, and the Python reference runs). ``what`` names it in the message."""
    if not native_wanted():
        return None
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        log.warning("the compiled %s is not built (%s); the Python reference runs (pip install -e . builds it)", what, exc)
        return None


#: the compiled codec module, or None when the reference runs
codec = load_native("quadcosim.core.link._codec", "MAVLink codec")
#: True when the names below are the compiled ones
NATIVE = codec is not None

if codec is None:
    Encoder = framing.Encoder
    FrameParser = framing.FrameParser
    whole_frames = framing.whole_frames
    single_frame = framing.single_frame
    actuator_quad_reader = messages.actuator_quad_reader
    encode_hil_sensor_values = messages.encode_hil_sensor_values
    encode_hil_state_fields = messages.encode_hil_state_fields
    encode_odometry_fields = messages.encode_odometry_fields
    encode_hil_gps = messages.encode_hil_gps
    encode_heartbeat = messages.encode_heartbeat
    encode_hil_actuator_controls = messages.encode_hil_actuator_controls
    encode_hil_actuator_quad = messages.encode_hil_actuator_quad
    decode_hil_state_values = messages.decode_hil_state_values
    decode_odometry_values = messages.decode_odometry_values
    decode_hil_actuator_quad = messages.decode_hil_actuator_quad
    decode_hil_actuator_controls = messages.decode_hil_actuator_controls
    decode_hil_sensor = messages.decode_hil_sensor
    decode_hil_gps = messages.decode_hil_gps
    decode_heartbeat = messages.decode_heartbeat
else:
    #: packs frames for one source; ``seq`` as the reference's (``frame(msgid, payload)`` too)
    Encoder = codec.Encoder
    encode_hil_sensor_values = codec.encode_hil_sensor_values
    encode_hil_state_fields = codec.encode_hil_state_fields
    encode_odometry_fields = codec.encode_odometry_fields
    encode_hil_actuator_quad = codec.encode_hil_actuator_quad
    decode_hil_state_values = codec.decode_hil_state_values
    decode_odometry_values = codec.decode_odometry_values
    decode_hil_actuator_quad = codec.decode_hil_actuator_quad

    def whole_frames(data: bytes, fast: FastPath) -> list[tuple[int, bytes]] | None:
        """:func:`.framing.whole_frames`, compiled."""
        return codec.whole_frames(data, fast.sysid, fast.messages)

    def single_frame(data: bytes, fast: FastPath) -> tuple[int, bytes] | None:
        """:func:`.framing.single_frame`, compiled."""
        frames = codec.whole_frames(data, fast.sysid, fast.messages)
        return frames[0] if frames is not None and len(frames) == 1 else None

    class _ActuatorQuadReader:
        """:func:`.messages.actuator_quad_reader`'s reader, compiled: ``read(data)`` gives
        ``(time_usec, u0, u1, u2, u3, mode)`` of exactly one full-length answer, else None."""

        __slots__ = ("sysid", "read")

        def __init__(self, sysid: int) -> None:
            self.sysid = sysid
            read = codec.read_actuator_quad
            self.read = lambda data: read(data, sysid)

    def actuator_quad_reader(sysid: int) -> _ActuatorQuadReader:
        """:func:`.messages.actuator_quad_reader`, compiled."""
        return _ActuatorQuadReader(sysid)

    class FrameParser(framing.FrameParser):
        """:class:`.framing.FrameParser` whose :meth:`feed` runs compiled (the same frames, the
        same counters and ignored ids; the state between feeds is the reference's)."""

        def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
            buf = self.pending
            buf += data
            frames, consumed, self._bad_end, counts, ignored = codec.parse(buf, self._bad_end, self.accept_sysid,
                                                                           self.accept_msgids)  # fmt: skip
            c = self.counters
            c.frames += counts[0]
            c.bytes_skipped += counts[1]
            c.bad_crc += counts[2]
            c.truncated += counts[3]
            c.unknown_id += counts[4]
            c.bad_header += counts[5]
            c.wrong_sysid += counts[6]
            for msgid in ignored:
                self.ignored[msgid] = self.ignored.get(msgid, 0) + 1
            del buf[:consumed]
            return list(map(Frame._make, frames))

    def encode_hil_gps(enc: Encoder, g: messages.GpsSample) -> bytes:
        """:func:`.messages.encode_hil_gps`, compiled."""
        vn, ve, vd = g.velocity
        return codec.encode_hil_gps_values(enc, g.time_usec, g.lat, g.lon, g.alt, float(vn), float(ve), float(vd), g.eph,
                                           g.epv, g.cog, g.yaw, g.fix_type, g.satellites_visible, g.sensor_id)  # fmt: skip

    def encode_heartbeat(enc: Encoder, hb: messages.Heartbeat) -> bytes:
        """:func:`.messages.encode_heartbeat`, compiled."""
        return codec.encode_heartbeat_values(enc, hb.custom_mode, hb.type, hb.autopilot, hb.base_mode, hb.system_status,
                                             hb.mavlink_version)  # fmt: skip

    def encode_hil_actuator_controls(enc: Encoder, time_usec: int, controls: Sequence[float], armed: bool = True,
                                     lockstep: bool = True) -> bytes:  # fmt: skip
        """:func:`.messages.encode_hil_actuator_controls`, compiled."""
        mode = messages.MODE_FLAG_HIL_ENABLED | (messages.MODE_FLAG_SAFETY_ARMED if armed else 0)
        return codec.encode_hil_actuator_values(enc, int(time_usec), [float(c) for c in controls],
                                                messages.FLAG_LOCKSTEP if lockstep else 0, mode)  # fmt: skip

    def decode_hil_actuator_controls(payload: bytes) -> messages.ActuatorControls:
        """:func:`.messages.decode_hil_actuator_controls`, compiled."""
        return messages.ActuatorControls(*codec.decode_hil_actuator_values(payload))

    def decode_hil_sensor(payload: bytes) -> messages.SensorSample:
        """:func:`.messages.decode_hil_sensor`, compiled."""
        t, v, fields, sensor_id = codec.decode_hil_sensor_values(payload)
        return messages.SensorSample(t, np.array(v[0:3]), np.array(v[3:6]), np.array(v[6:9]), v[9], v[10], v[11], v[12],
                                     fields, sensor_id)  # fmt: skip

    def decode_hil_gps(payload: bytes) -> messages.GpsSample:
        """:func:`.messages.decode_hil_gps`, compiled."""
        t, lat, lon, alt, vn, ve, vd, eph, epv, cog, yaw, fix, sats, sensor_id = codec.decode_hil_gps_values(payload)
        return messages.GpsSample(t, lat, lon, alt, np.array([vn, ve, vd]), eph, epv, fix, sats, cog, yaw, sensor_id)

    def decode_heartbeat(payload: bytes) -> messages.Heartbeat:
        """:func:`.messages.decode_heartbeat`, compiled."""
        return messages.Heartbeat(*codec.decode_heartbeat_values(payload))
